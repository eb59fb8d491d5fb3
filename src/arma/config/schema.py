"""The schema of every entry point's composed config: one entry of :data:`APPS` per ``conf/<app>.yaml``.

Groups whose package already has a typed config use it (``ModelConfig``, ``TokensConfig``, ``LabelConfig``,
``EvalConfig``, ``SamplingConfig``, ``MapTokenConfig``, ``SpeedConfig``, the SUMO ``WindowConfig``); the others are
TypedDicts here, without defaults: the YAML files under ``conf/`` hold every default. ``Target`` nodes (callbacks,
loggers, optimizers, schedulers, trainer plugins) are checked against the signature of their ``_target_``.
"""

# No `from __future__ import annotations`: Python 3.11 reads TypedDict NotRequired keys only from evaluated hints.

from typing import Annotated, Any, Literal, NotRequired, Required, TypedDict

from arma.config.validate import Derived, Target
from arma.data.sumo.convert import WindowConfig
from arma.evaluation.config import EvalConfig
from arma.kinematics.config import TokensConfig
from arma.labels.config import LabelConfig
from arma.models.config import ModelConfig
from arma.models.fast import SpeedConfig
from arma.preprocess.map_tokens import MapTokenConfig
from arma.rollout.sampling import SamplingConfig

# -- shared groups --------------------------------------------------------------------------------------------------


class Paths(TypedDict):
    root_dir: str
    data_dir: str
    log_dir: str
    output_dir: str


class Preprocess(TypedDict):
    enabled: bool
    max_agents: int
    batch_scenes: int
    map: MapTokenConfig


# -- data (data.source picks the schema) ----------------------------------------------------------------------------


class SumoSplit(TypedDict):
    networks: int
    sims_per_network: int


class SumoNetwork(TypedDict):
    kinds: list[str]
    lanes: tuple[int, int]
    random_lanes_prob: float
    grid_junctions: tuple[int, int]
    grid_length: tuple[float, float]
    rand_iterations: tuple[int, int]
    rand_distance: tuple[float, float]
    junction_type: str
    tls_guess_threshold: float
    turnarounds: bool


class SumoVehicleType(TypedDict):
    id: str
    vclass: str
    length: float
    width: float
    height: float
    weight: float


class SumoPedestrian(TypedDict):
    length: float
    width: float
    height: float


class SumoDemand(TypedDict):
    vehicle_period: float
    pedestrian_period: float
    uturn_fraction: float
    vehicle_types: list[SumoVehicleType]
    pedestrian: SumoPedestrian


class SumoSim(TypedDict):
    duration: float
    step_length: float
    lateral_resolution: float


class SumoMap(TypedDict):
    resample_spacing: float


class SumoData(TypedDict):
    source: Literal["sumo"]
    name: str
    splits: dict[str, SumoSplit]
    network: SumoNetwork
    demand: SumoDemand
    sim: SumoSim
    window: WindowConfig
    map: SumoMap


class WomdSplit(TypedDict):
    pattern: str


class WomdData(TypedDict):
    source: Literal["womd"]
    name: str
    raw_dir: str
    splits: dict[str, WomdSplit]
    shard: str
    on_error: Literal["raise", "skip"]


Data = SumoData | WomdData

# -- training -------------------------------------------------------------------------------------------------------


class Trainer(TypedDict, total=False):
    """The ``lightning.pytorch.Trainer`` arguments this project uses (conf/trainer/*, the debug presets, the
    benchmarks' ``+trainer.<key>``), all optional but ``_target_``; add a key here to allow another."""

    _target_: Required[Literal["lightning.pytorch.Trainer"]]
    default_root_dir: str | None
    accelerator: str
    devices: int | str | list[int]
    max_epochs: int | None
    max_steps: int
    gradient_clip_val: float | None
    deterministic: bool | Literal["warn"] | None
    log_every_n_steps: int
    num_sanity_val_steps: int
    use_distributed_sampler: bool
    plugins: list[Target] | None
    limit_train_batches: int | float | None
    limit_val_batches: int | float | None
    limit_test_batches: int | float | None
    num_nodes: int
    strategy: str
    precision: int | str | None
    fast_dev_run: bool | int
    overfit_batches: int | float
    profiler: str | None
    max_time: str | dict[str, int] | None
    val_check_interval: int | float | None
    check_val_every_n_epoch: int | None
    accumulate_grad_batches: int
    enable_checkpointing: bool | None
    enable_progress_bar: bool | None
    enable_model_summary: bool | None


class LimitScenes(TypedDict):
    train: int | None
    val: int | None
    test: int | None


class Loader(TypedDict):
    batch_size: int
    num_workers: int
    bucket_batches: int
    limit_scenes: LimitScenes


class StageInit(TypedDict):
    ckpt: str | None
    required: NotRequired[bool]
    new: NotRequired[list[str]]


class Stage(TypedDict):
    """Keyword arguments of the stage's LightningModule (``_target_``); ``init.required`` is read by train.py."""

    name: str
    _target_: str
    optimizer: Target
    scheduler: Target | None
    scheduler_interval: Literal["step", "epoch"]
    init: StageInit | None
    freeze: list[str]
    action_loss_weight: NotRequired[float]
    env_cache: NotRequired[bool]
    onset_weight: NotRequired[float]
    onset_advance: NotRequired[int]
    contrast_weight: NotRequired[float]
    closed_loop_every: NotRequired[int]
    closed_loop_top_k: NotRequired[int]
    closed_loop_lookahead: NotRequired[int]


Instances = dict[str, Target | None]  # callbacks / loggers by name; null drops one

# -- entry points ---------------------------------------------------------------------------------------------------


class Common(TypedDict):
    paths: Paths
    data: Data
    tokens: TokensConfig
    labels: LabelConfig
    preprocess: Preprocess


class TrainApp(Common):
    task_name: str
    seed: int
    ckpt_path: str | None
    foundation_ckpt: str | None
    train: bool
    test: bool
    speed: SpeedConfig
    loader: Loader
    model: Annotated[ModelConfig, Derived("d_a", "d_c", "acc_bins", "yaw_bins")]
    stage: Stage
    trainer: Trainer
    logger: NotRequired[Instances | None]
    callbacks: NotRequired[Instances | None]


class EvaluateApp(Common):
    task_name: str
    ckpt: str | None
    seed: int
    speed: SpeedConfig
    trainer: Trainer
    logger: NotRequired[Instances | None]
    eval: EvalConfig


class GenerateApp(Common):
    task_name: str
    ckpt: str
    scene: str
    inject: list[dict[str, Any]]
    num_rollouts: int
    num_steps: int
    ego: str
    others: str
    seed: int
    viewer: NotRequired[bool]
    compare: NotRequired[bool]
    sampling: SamplingConfig
    speed: SpeedConfig
    device: str


class PrepareApp(Common):
    seed: int
    num_workers: int
    overwrite: bool


APPS: dict[str, type] = {"train": TrainApp, "evaluate": EvaluateApp, "generate": GenerateApp, "prepare": PrepareApp}
