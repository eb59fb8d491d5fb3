"""Typed, validated sizes of the ARMA model (paper App. D.3: D = 64, 3 fusion and 3 temporal layers).

The defaults are those of ``conf/model/arma.yaml`` (``d_a`` / ``d_c`` as train.py derives them; a test keeps them
equal), so ``FoundationModel(ModelConfig())`` is the network ``python train.py`` builds.

:func:`model_config` builds a :class:`ModelConfig` from a Hydra/OmegaConf node or any mapping;
every check fails at construction with a :class:`ModelConfigError` that names the key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from omegaconf import OmegaConf

from arma.data.codes import AgentType, MapType, SignalState
from arma.data.scene import DT
from arma.kinematics.config import VocabConfig
from arma.kinematics.vocab import ActionVocab
from arma.labels.meta_action import NUM_META_ACTIONS
from arma.utils.errors import UserError

ROPE_2D_BLOCK = 4  # dims per (x, y) frequency: one rotated pair for x, one for y
KEY_PREFIX = "model"
MODEL_KINDS = ("arma", "regression")
# model.* keys added after the first checkpoints: what a run saved without them was built with
LEGACY_DEFAULTS: dict[str, Any] = {"agent_feature_frequencies": 0, "prev_token": False, "prev_token_lags": 1,
                                   "leader_features": False}


def _default_bins(axis: str) -> tuple[float, ...]:
    """Bin centres of one axis of the default token vocabulary (``tokens.vocab``), as ActionVocab holds them."""
    return tuple(getattr(ActionVocab.from_config(VocabConfig()), f"{axis}_bins").tolist())


class ModelConfigError(UserError):
    """An invalid model size; the message starts with the offending key (``model.<name>``)."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and switches of the foundation, meta-action prediction and injection modules."""

    d_model: int = 64  # D, token width
    num_heads: int = 4
    position_head_ratio: float = 0.5  # share of heads rotated by 2D position; the rest by heading
    num_env_layers: int = 3  # L_env, environment fusion repeats
    num_time_layers: int = 3  # L_time, Attn4 causal temporal layers
    num_meta_layers: int = 3  # Attn5 causal temporal layers of the meta-action predictor
    d_a: int = 825  # control-token classes (tokens.vocab n_acc * n_yaw)
    d_c: int = NUM_META_ACTIONS  # frame-level meta-action classes
    hist_ma: bool = True  # feed shifted past meta-actions to the predictor
    map_points: int = 10  # P, points per map token (preprocess.map.num_points)
    map_attr_dim: int = 2  # A, scalar attributes per polyline
    map_subgraph_layers: int = 2  # VectorNet subgraph depth
    num_agent_types: int = len(AgentType)
    num_map_types: int = max(MapType) + 1
    num_signal_states: int = len(SignalState)
    ffn_mult: int = 4  # FFN hidden width = ffn_mult * d_model
    dropout: float = 0.0  # the CPU default; the paper's 0.1 in experiment=paper
    agent_feature_frequencies: int = 8  # sin / cos octaves of each agent feature fed beside it; 0 = raw features
    prev_token: bool = True  # embed the control token between the previous and the current frame as an input
    prev_token_lags: int = 8  # with prev_token: the tokens of the last prev_token_lags frames, one table each
    leader_features: bool = True  # the nearest agent ahead (gap, closing speed, its acceleration) as agent features
    acc_bins: tuple[float, ...] = dataclasses.field(default_factory=lambda: _default_bins("acc"))  # token grid
    yaw_bins: tuple[float, ...] = dataclasses.field(default_factory=lambda: _default_bins("yaw"))  # (m/s², rad/s)
    rope_position_base: float = 100.0  # θ_i = base^(-2i/d) of the 2D position RoPE (m⁻¹)
    rope_time_base: float = 100.0  # θ_i = base^(-2i/d) of the 1D time RoPE (frame⁻¹)
    dt: float = DT  # s, frame period (agent encoder's finite differences)
    max_frames: int = 91  # KV-cache capacity (frames per scene window)
    env_frame_chunk: int = 8  # frames fused at once (bounds memory); 0 = all frames together
    map_neighbors: int = 32  # agent→map keys per (agent, frame): its k nearest real map tokens; 0 = all
    kind: str = "arma"  # network: "arma" (AR foundation + meta-action modules) or "regression" (Eq. 3 baseline)
    num_modes: int = 6  # K, trajectories the regression baseline predicts per agent
    future_frames: int = 80  # frames the regression baseline regresses after the current one

    def __post_init__(self) -> None:
        for name in ("acc_bins", "yaw_bins"):
            object.__setattr__(self, name, tuple(float(b) for b in getattr(self, name)))
        for name in ("d_model", "num_heads", "num_env_layers", "num_time_layers", "num_meta_layers", "d_a",
                     "d_c", "map_points", "map_subgraph_layers", "num_agent_types", "num_map_types",
                     "num_signal_states", "ffn_mult", "max_frames"):
            _require(name, getattr(self, name), getattr(self, name) >= 1, "must be a positive integer")
        _require("map_points", self.map_points, self.map_points >= 2, "a polyline needs at least 2 points")
        _require("map_attr_dim", self.map_attr_dim, self.map_attr_dim >= 0, "must be >= 0")
        _require("env_frame_chunk", self.env_frame_chunk, self.env_frame_chunk >= 0, "must be >= 0")
        _require("map_neighbors", self.map_neighbors, self.map_neighbors >= 0, "must be >= 0")
        _require("agent_feature_frequencies", self.agent_feature_frequencies, self.agent_feature_frequencies >= 0,
                 "must be >= 0")
        _require("prev_token_lags", self.prev_token_lags, self.prev_token_lags >= 1, "must be a positive integer")
        _require("kind", self.kind, self.kind in MODEL_KINDS, f"must be one of {list(MODEL_KINDS)}")
        _require("num_modes", self.num_modes, self.num_modes >= 1, "must be a positive integer")
        _require("future_frames", self.future_frames,
                 self.future_frames >= 1 and (self.kind != "regression" or self.future_frames < self.max_frames),
                 f"must be a positive integer (< model.max_frames={self.max_frames} for model.kind=regression)")
        _require("num_heads", self.num_heads, self.d_model % self.num_heads == 0,
                 f"must divide model.d_model={self.d_model}")
        _require("d_model", self.d_model, self.head_dim % ROPE_2D_BLOCK == 0,
                 f"head width d_model / num_heads = {self.head_dim} must be a multiple of {ROPE_2D_BLOCK} "
                 "for 2D RoPE")
        position_heads = self.position_head_ratio * self.num_heads
        _require("position_head_ratio", self.position_head_ratio,
                 0.0 <= self.position_head_ratio <= 1.0 and abs(position_heads - round(position_heads)) < 1e-9,
                 f"must be in [0, 1] and times model.num_heads={self.num_heads} give a whole number of heads")
        _require("dropout", self.dropout, 0.0 <= self.dropout < 1.0, "must be in [0, 1)")
        _require("rope_position_base", self.rope_position_base, self.rope_position_base > 1.0, "must be > 1")
        _require("rope_time_base", self.rope_time_base, self.rope_time_base > 1.0, "must be > 1")
        _require("dt", self.dt, self.dt > 0.0, "must be > 0")
        for name in ("acc_bins", "yaw_bins"):
            bins = getattr(self, name)
            _require(name, bins, len(bins) >= 1 and all(a < b for a, b in zip(bins, bins[1:], strict=False)),
                     "must be a non-empty ascending list of bin centres")
        _require("prev_token", self.prev_token,
                 not self.prev_token or len(self.acc_bins) * len(self.yaw_bins) == self.d_a,
                 f"needs len(model.acc_bins) * len(model.yaw_bins) = model.d_a={self.d_a} "
                 f"(got {len(self.acc_bins)} * {len(self.yaw_bins)})")

    @property
    def frames_before(self) -> int:
        """Frames before the first encoded one that the agent encoder reads (finite differences, earlier tokens)."""
        return self.prev_token_lags if self.prev_token else 1

    @property
    def head_dim(self) -> int:
        """Width of one attention head."""
        return self.d_model // self.num_heads

    @property
    def num_position_heads(self) -> int:
        """Heads whose keys are rotated by 2D position (the others by heading, DRoPE)."""
        return round(self.position_head_ratio * self.num_heads)


def _require(name: str, value: Any, ok: bool, why: str) -> None:
    """Raise :class:`ModelConfigError` naming ``model.<name>`` unless ``ok``."""
    if not ok:
        raise ModelConfigError(f"{KEY_PREFIX}.{name}={value!r}: {why}")


def model_config(cfg: ModelConfig | Mapping[str, Any] | Any | None = None) -> ModelConfig:
    """Typed model config from a ModelConfig, a mapping, a DictConfig or None (defaults)."""
    if isinstance(cfg, ModelConfig):
        return cfg
    if cfg is None:
        return ModelConfig()
    values = dict(OmegaConf.to_container(cfg, resolve=True)) if OmegaConf.is_config(cfg) else dict(cfg)
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ModelConfigError(f"{KEY_PREFIX}.{unknown[0]}: unknown key (known: {sorted(names)})")
    return ModelConfig(**values)
