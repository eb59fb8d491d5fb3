"""The paper's four tables: their rows (which model kind), columns (which metric) and the paper's numbers.

The paper's numbers are printed beside ours; they are the values of the paper's tables (§5.1, §5.2, §5.3,
App. E Table "wohistma"), never used to compute anything.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from arma.experiments.records import ModelKind


@dataclass(frozen=True)
class Column:
    key: str                      # metrics.json key, or "hours_per_epoch" (the training run's)
    header: str
    digits: int = 3


@dataclass(frozen=True)
class Row:
    label: tuple[str, ...]        # the paper's first columns (e.g. meta-action formulation, base model)
    kind: ModelKind
    paper: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Table:
    name: str
    title: str
    task: str                     # the evaluation the cells come from
    label_headers: tuple[str, ...]
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]


@dataclass(frozen=True)
class PerClassTable:
    """Rows are benchmark classes; two model kinds side by side and their difference (paper's Table 4)."""

    name: str
    title: str
    with_kind: ModelKind
    without_kind: ModelKind
    classes: tuple[tuple[str, str], ...]          # (class name in the metrics, the paper's label)
    paper: Mapping[str, tuple[float, float]]      # class -> (with, without)


DECISION = (Column("recall", "Recall"), Column("precision", "Precision"), Column("map", "mAP"))
AR_AR = ModelKind("joint", True)

TABLE1 = Table(
    "table1", "Meta-action formulation (paper §5.1): decision following", "decision",
    ("MetaAction", "Base Model"), DECISION,
    (Row(("LongInterval", "Regression"), ModelKind("regression"),
         {"recall": 0.641, "precision": 0.493, "map": 0.567}),
     Row(("LongInterval", "AutoRegressive"), ModelKind("long_interval"),
         {"recall": 0.734, "precision": 0.537, "map": 0.635}),
     Row(("AutoRegressive", "AutoRegressive"), AR_AR, {"recall": 0.830, "precision": 0.607, "map": 0.718})))

TABLE2 = Table(
    "table2", "HistMA and staged fine-tuning (paper §5.2)", "decision", ("HistMA", "Finetuning"),
    (*DECISION, Column("hours_per_epoch", "Training Time (hour/epoch)", 4)),
    (Row(("✗", "✗"), ModelKind("joint", False),
         {"recall": 0.815, "precision": 0.587, "map": 0.701, "hours_per_epoch": 0.9}),
     Row(("✓", "✗"), AR_AR, {"recall": 0.830, "precision": 0.607, "map": 0.718, "hours_per_epoch": 0.9}),
     Row(("✓", "✓"), ModelKind("meta", True),
         {"recall": 0.838, "precision": 0.593, "map": 0.716, "hours_per_epoch": 0.4})))

TABLE3 = Table(
    "table3", "Foundation vs controllable model: Waymo sim-agents metrics (paper §5.3)", "realism", ("",),
    (Column("realism_meta_metric", "REALISM", 4), Column("kinematic_metrics", "Kinematic metrics", 4),
     Column("interactive_metrics", "Interactive metrics", 4), Column("map_based_metrics", "Map-based metrics", 4),
     Column("min_ade", "minADE", 4)),
    (Row(("FM",), ModelKind("foundation"), {"realism_meta_metric": 0.7514, "kinematic_metrics": 0.4531,
                                             "interactive_metrics": 0.7992, "map_based_metrics": 0.8604,
                                             "min_ade": 1.3394}),
     Row(("CM",), ModelKind("meta", True), {"realism_meta_metric": 0.7518, "kinematic_metrics": 0.4530,
                                            "interactive_metrics": 0.8002, "map_based_metrics": 0.8604,
                                            "min_ade": 1.3341})))

TABLE4 = PerClassTable(
    "table4", "Per-class mAP with and without HistMA (paper App. E)", AR_AR, ModelKind("joint", False),
    (("keep_lane", "Keep Lane"), ("left_lane_change", "Left Lane Change"),
     ("right_lane_change", "Right Lane Change"), ("turn_left", "Turn Left"), ("turn_right", "Turn Right")),
    {"keep_lane": (0.794, 0.789), "left_lane_change": (0.489, 0.441), "right_lane_change": (0.781, 0.656),
     "turn_left": (0.809, 0.791), "turn_right": (0.652, 0.683)})

CONTROL = Table(
    "control", "Control rows of decision following: does the model do what it is told, or what its momentum does?",
    "decision", ("Model",),
    (Column("sample_follow_rate", "Follow (injected)"), Column("free_follow_rate", "Follow (no injection)"),
     Column("injection_gain", "Injection gain"), Column("counterfactual/sample_follow_rate", "Counterfactual follow"),
     Column("counterfactual/injection_gain", "Counterfactual gain"), *DECISION,
     Column("collision_rate", "Collision"), Column("offroad_rate", "Off-road")),
    (Row(("Logged futures",), ModelKind("log")), Row(("Constant velocity",), ModelKind("constant_velocity")),
     Row(("Constant speed + yaw rate",), ModelKind("momentum")), Row(("Foundation (no input)",),
                                                                      ModelKind("foundation")),
     Row(("AR + AR staged (HistMA)",), ModelKind("meta", True)), Row(("AR + AR joint (HistMA)",), AR_AR),
     Row(("AR + LI",), ModelKind("long_interval")), Row(("Reg + LI",), ModelKind("regression"))))

TABLES: tuple[Table | PerClassTable, ...] = (TABLE1, TABLE2, TABLE3, TABLE4, CONTROL)
