"""`tables.py` on synthetic run directories: cells from metrics.json and per-scene records, seeds, the bootstrap
interval, missing and duplicated runs, Markdown / LaTeX / JSON."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from arma.evaluation.results import IDENTITY_FILE
from arma.experiments.bootstrap import decision_interval, decision_point, scene_columns
from arma.experiments.records import find_runs
from arma.experiments.table_specs import TABLE1, TABLE2, TABLE4
from arma.experiments.tables import MISSING, build_tables, latex, markdown, write_tables
from arma.labels.meta_action import META_ACTION_NAMES
from arma.metrics.decision import DecisionFollowing
from tests.helpers import run_script

CLASSES = ("keep_lane", "left_lane_change", "right_lane_change", "turn_left", "turn_right")


def _records(rng: np.random.Generator, scenes: int, skill: float) -> list[dict]:
    out = []
    for i in range(scenes):
        performed = int(rng.binomial(10, skill))
        out.append({"key": f"val/{i:04d}", "scenario_id": f"s{i}", "target": CLASSES[i % 5], "samples": 10,
                    "performed": performed, "reasonable": int(rng.binomial(performed, 0.8))})
    return out


def _summary(records: list[dict]) -> dict[str, float]:
    """What evaluate.py's metrics.json holds: the real torchmetrics metric over the records."""
    metric = DecisionFollowing()
    code = {n: i for i, n in enumerate(META_ACTION_NAMES)}
    col = lambda k: torch.tensor([r[k] for r in records])  # noqa: E731
    metric.update(torch.tensor([code[r["target"]] for r in records]), col("performed"), col("reasonable"),
                  col("samples"))
    out = {k: float(v) for k, v in metric.compute().items()}
    out.update(eval_scenes_this_run=len(records), eval_scenes_resumed=0)
    return out


def _write_run(root: Path, name: str, stage: str, hist: bool, seed: int, records: list[dict],
               epoch_seconds: float = 1800.0, data: str = "sumo") -> Path:
    train = root / "train" / name
    (train / "checkpoints").mkdir(parents=True)
    (train / "config_resolved.yaml").write_text(f"model:\n  hist_ma: {str(hist).lower()}\nstage:\n  name: {stage}\n")
    (train / "metrics.json").write_text(json.dumps({"fit": {"train/epoch_seconds": epoch_seconds}}))
    run = root / "eval" / name
    (run / "per_scene").mkdir(parents=True)
    (run / IDENTITY_FILE).write_text(json.dumps({"ckpt": str(train / "checkpoints" / "last.ckpt"), "stage": stage,
                                                 "data": data, "seed": seed, "eval.name": "decision"}))
    (run / "per_scene" / "rank-0.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    (run / "metrics.json").write_text(json.dumps(_summary(records)))
    return run


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    """Table 1 and 2 runs with two seeds each, the regression baseline missing, one run duplicated."""
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        _write_run(tmp_path, f"joint-s{seed}", "joint", True, seed, _records(rng, 40, 0.9))
        _write_run(tmp_path, f"joint_nohist-s{seed}", "joint", False, seed, _records(rng, 40, 0.6))
        _write_run(tmp_path, f"long_interval-s{seed}", "long_interval", False, seed, _records(rng, 40, 0.5))
        _write_run(tmp_path, f"meta-s{seed}", "meta", True, seed, _records(rng, 40, 0.85), epoch_seconds=900.0)
    old = _write_run(tmp_path, "joint-s0-old", "joint", True, 0, _records(rng, 40, 0.1))
    os.utime(old / "metrics.json", (1, 1))  # older than joint-s0: the duplicate to ignore
    _write_run(tmp_path, "joint-s0-other-data", "joint", True, 0, _records(rng, 40, 0.1), data="womd")
    return tmp_path


def test_cells_come_from_the_runs(runs: Path) -> None:
    found = find_runs(runs)
    assert len(found.runs) == 9 and len(found.duplicates) == 1
    assert found.duplicates[0][0].path.name == "joint-s0-old"
    table1, table2, table4 = build_tables([TABLE1, TABLE2, TABLE4], found, "sumo")
    reg, li, ar = table1.rows
    assert all(c.mean is None and c.text(3) == MISSING for c in reg.cells.values()) and reg.sources == []
    per_seed = [json.loads((runs / "eval" / f"joint-s{s}" / "metrics.json").read_text()) for s in (0, 1)]
    for key in ("recall", "precision", "map"):
        values = [m[key] for m in per_seed]
        assert ar.cells[key].mean == pytest.approx(np.mean(values))
        assert ar.cells[key].std == pytest.approx(np.std(values, ddof=1))
        assert ar.cells[key].runs == 2 and ar.cells[key].scenes == 40
        low, high = ar.cells[key].interval.low, ar.cells[key].interval.high
        assert low < ar.cells[key].mean < high
    assert li.cells["map"].mean < ar.cells["map"].mean
    assert sorted(Path(s).name for s in ar.sources) == ["joint-s0", "joint-s1"]
    assert table2.rows[2].cells["hours_per_epoch"].mean == pytest.approx(0.25)
    assert table2.rows[0].cells["map"].mean < table2.rows[1].cells["map"].mean
    keep = table4.rows[0]
    with_map = np.mean([m["map/keep_lane"] for m in per_seed])
    assert keep.cells["with"].mean == pytest.approx(with_map)
    assert keep.cells["delta"].mean == pytest.approx(keep.cells["without"].mean - with_map)
    assert keep.paper["delta"] == pytest.approx(-0.005) and keep.cells["with"].scenes == 8


def test_bootstrap_agrees_with_the_metric() -> None:
    """The bootstrap's point estimate is the torchmetrics metric; its interval narrows with more scenes."""
    rng = np.random.default_rng(1)
    small, large = _records(rng, 20, 0.7), _records(rng, 400, 0.7)
    point = decision_point([scene_columns(small)])
    summary = _summary(small)
    for key in ("recall", "precision", "map"):
        assert point[key] == pytest.approx(summary[key])
    width = lambda recs: (lambda i: i.high - i.low)(decision_interval([scene_columns(recs)])["map"])  # noqa: E731
    assert width(large) < width(small) / 2
    shifted = [dict(r, key=f"other/{i}") for i, r in enumerate(small)]
    assert decision_interval([scene_columns(small), scene_columns(shifted)]) is None


def test_written_tables(runs: Path, tmp_path: Path) -> None:
    tables = build_tables([TABLE1, TABLE2], find_runs(runs), "sumo")
    md = markdown(tables[0])
    assert "| LongInterval | Regression | missing | missing | missing | 0.641 | 0.493 | 0.567 | 0 | 0 |" in md
    assert "joint-s0-old" in md and "duplicate ignored" in md
    tex = latex(tables[1])
    assert r"\ding{55} & \ding{55} &" in tex and r"$\pm$" in tex and "(0.718)" in tex
    paths = write_tables(tables, tmp_path / "out", runs)
    doc = json.loads(paths["json"].read_text())
    assert doc[0]["rows"][0]["cells"]["map"]["mean"] is None
    assert doc[1]["rows"][2]["cells"]["hours_per_epoch"]["mean"] == pytest.approx(0.25)


def test_tables_entry_point(runs: Path, tmp_path: Path) -> None:
    proc = run_script("tables.py", f"root={runs}", "dataset=sumo", f"out={tmp_path / 'tables'}",
                      f"hydra.run.dir={tmp_path / 'hydra'}", 'caption="a smoke run; it measures nothing"')
    assert "### table3" in proc.stdout and (tmp_path / "tables" / "tables.tex").is_file()
    assert "**a smoke run; it measures nothing**" in (tmp_path / "tables" / "tables.md").read_text()
    assert "### control" in proc.stdout  # the control rows are one of the default tables
    bad = run_script("tables.py", f"root={runs}", "tables=[table9]", f"hydra.run.dir={tmp_path / 'h2'}",
                     check=False)
    assert bad.returncode != 0 and "table9" in bad.stderr


@pytest.mark.slow
def test_wandb_runs_are_a_source(tiny_checkpoints: dict[str, Path], sumo_tiny_root: Path, decision_list: Path,
                                 tmp_path: Path) -> None:
    """An evaluate.py run logged to wandb offline fills its cell from the run file alone; beside its run
    directory, the directory is used and the wandb run listed as a duplicate."""
    import shutil

    run = tmp_path / "evals" / "meta"
    run_script("evaluate.py", "data=sumo_tiny", f"paths.data_dir={sumo_tiny_root}", f"hydra.run.dir={run}",
               "eval=decision", f"eval.list={decision_list}", "eval.limit_scenes=2", "eval.num_rollouts=2",
               "eval.num_steps=10", "logger=wandb", f"ckpt={tiny_checkpoints['meta']}")
    summary = json.loads((run / "metrics.json").read_text())
    only_wandb = tmp_path / "only_wandb"
    shutil.copytree(run / "wandb", only_wandb / "wandb")
    found = find_runs(only_wandb)
    assert len(found.runs) == 1 and found.runs[0].source == "wandb"
    got = found.runs[0]
    assert (got.task, got.stage, got.hist_ma, got.data) == ("decision", "meta", True, "sumo_tiny")
    assert got.metrics["map"] == pytest.approx(summary["map"])
    both = find_runs(tmp_path / "evals")
    assert [r.source for r in both.runs] == ["metrics.json"] and both.duplicates[0][0].source == "wandb"
