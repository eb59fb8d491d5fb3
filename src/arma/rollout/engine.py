"""Closed-loop generation: sample every agent's control token, integrate, feed the new state back.

Cached mode encodes the map (and its map↔map fusion) and the history frames' environment fusion once per scene
(the R rollouts of a scene share both) and keeps the temporal layers' keys / values, so one step costs one frame
of environment fusion plus one temporal query per agent.
``full_recompute`` re-runs the whole model over frames 0..t at every step: the reference.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn

from arma.models.batch import ModelBatch
from arma.models.cache import KVCache
from arma.models.foundation import FoundationModel
from arma.models.fusion import MapContext
from arma.models.meta_action import MetaActionInjector, MetaActionPredictor, as_keep_lane
from arma.rollout.buffers import RolloutBuffers, make_buffers
from arma.rollout.meta_source import MetaSource
from arma.rollout.sampling import SamplingConfig, draw_uniform, sample_tokens
from arma.utils.errors import UserError

StepFn = Callable[[Tensor, Tensor], Tensor]  # (state [..., 4], token [...]) -> next state [..., 4]
# (logits [B*R, N, d_a], states [B*R, N, 4] at the frame, frame) -> tokens [B*R, N]: in place of sampling
TokenChooser = Callable[[Tensor, Tensor, int], Tensor]
META_HORIZONS = ("frame", "interval")


@dataclass(frozen=True)
class RolloutConfig:
    """R rollouts of ``num_steps`` frames after ``current_index``."""

    num_rollouts: int = 32
    num_steps: int = 80
    current_index: int = 10
    full_recompute: bool = False
    keep_logits: bool = False
    keep_env: bool = False  # cached mode: return T_env of every frame (what a teacher-forced pass would compute)
    share_history: bool = True  # cached mode: fuse the history frames once per scene, not once per rollout
    meta_horizon: str = "frame"  # "frame": c_t sampled every frame; "interval": once at the current frame, then held
    sampling: SamplingConfig = field(default_factory=SamplingConfig)

    def __post_init__(self) -> None:
        if self.keep_env and self.full_recompute:
            raise UserError("rollout.keep_env needs the cached mode (rollout.full_recompute=false)")
        if self.meta_horizon not in META_HORIZONS:
            raise UserError(f"rollout.meta_horizon={self.meta_horizon!r}: must be one of {list(META_HORIZONS)}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> RolloutConfig:
        """From a config dict with an optional ``sampling`` sub-dict."""
        values = dict(values)
        sampling = SamplingConfig.from_mapping(values.pop("sampling", None))
        return cls(**values, sampling=sampling)


@dataclass
class RolloutResult:
    """Generated frames of B scenes × R rollouts (history frames 0..current included)."""

    states: Tensor  # [B, R, N, current + 1 + S, 4]
    valid: Tensor  # [B, R, N, current + 1 + S] bool
    tokens: Tensor  # [B, R, N, S] long, -1 for agents not simulated
    meta_actions: Tensor  # [B, R, N, S] long, c_t fed at each generated step (-1 = none)
    logits: Tensor | None  # [B, R, N, S, d_a] when keep_logits
    # [B, R, N, S_m, d_c] predictor logits of every step it ran, when keep_logits (S_m = S at meta_horizon=frame,
    # 1 at interval); None when no agent samples its meta-action
    meta_logits: Tensor | None = None
    env: Tensor | None = None  # [B, R, N, current + 1 + S, D] T_env of every frame, when keep_env


@dataclass
class _Caches:
    """Per-run incremental state of cached mode."""

    map_ctx: MapContext
    history: list[KVCache]
    meta: list[KVCache] | None
    reference: list[KVCache] | None = None  # the temporal layers' caches of the keep-lane decode (guidance)
    history_env: Tensor | None = None  # [B*R, N, current + 1, D] T_env of the history frames, until the first step
    kept_env: list[Tensor] | None = None  # keep_env: T_env of the frames decoded so far, [B*R, N, F, D] each


def _free(buf: RolloutBuffers, frame: int) -> Tensor:
    """[B*R, N] agents whose meta-action at ``frame`` is the model's own (PREDICTED and not injected there)."""
    return (buf.source == MetaSource.PREDICTED) & (buf.forced[:, :, frame] < 0)


@contextmanager
def _eval_mode(modules: list[nn.Module]) -> Iterator[None]:
    """Modules in eval mode and no autograd inside; training flags restored after."""
    flags = [m.training for m in modules]
    for m in modules:
        m.eval()
    try:
        with torch.inference_mode():
            yield
    finally:
        for m, flag in zip(modules, flags, strict=True):
            m.train(flag)


class RolloutEngine:
    """Runs the foundation (plus optional meta-action modules) closed loop."""

    def __init__(self, foundation: FoundationModel, step_fn: StepFn, cfg: RolloutConfig | None = None,
                 predictor: MetaActionPredictor | None = None, injector: MetaActionInjector | None = None,
                 choose: TokenChooser | None = None) -> None:
        """``choose`` picks each step's tokens instead of ``cfg.sampling`` (closed-loop fine-tuning's CAT-K)."""
        self.foundation, self.step_fn, self.cfg = foundation, step_fn, cfg or RolloutConfig()
        self.predictor, self.injector, self.choose = predictor, injector, choose
        frames = self.cfg.current_index + 1 + self.cfg.num_steps
        if frames > foundation.cfg.max_frames:
            raise UserError(f"rollout needs {frames} frames > model.max_frames={foundation.cfg.max_frames}")

    def run(self, batch: ModelBatch, meta_actions: Tensor | None = None, meta_source: Tensor | None = None,
            generator: torch.Generator | None = None, forced: Tensor | None = None) -> RolloutResult:
        """Generate. meta_actions [B, N, T] labels (history, or all frames for GIVEN), meta_source [B, N],
        forced [B, N, T] injection schedule (-1 = none) that overrides every source at the frames it names."""
        cfg = self.cfg
        buf = make_buffers(batch, cfg.num_rollouts, cfg.current_index, cfg.num_steps, meta_actions, meta_source,
                           forced)
        self._check_sources(buf.source, buf.forced)
        modules = [m for m in (self.foundation, self.predictor, self.injector) if m is not None]
        tokens: list[Tensor] = []
        logits: list[Tensor] = []
        meta_logits: list[Tensor] | None = [] if cfg.keep_logits else None
        with _eval_mode(modules):
            caches = None if cfg.full_recompute else self._new_caches(batch, buf)
            for frame in range(cfg.current_index, cfg.current_index + cfg.num_steps):
                step_logits = self._step(buf, frame, caches, generator, meta_logits)
                tokens.append(self._advance(buf, frame, step_logits, generator))
                if cfg.keep_logits:
                    logits.append(step_logits)
            env = self._frames_env(buf, caches) if cfg.keep_env else None
        return self._result(batch.agent_state.shape[0], buf, tokens, logits, meta_logits, env)

    def _frames_env(self, buf: RolloutBuffers, caches: _Caches | None) -> Tensor:
        """keep_env: T_env of every frame [B*R, N, T, D], the last (generated, never decoded) one encoded now."""
        assert caches is not None and caches.kept_env is not None
        last = buf.batch.num_frames - 1
        caches.kept_env.append(self.foundation.encode_frames(buf.batch, last, last + 1, caches.map_ctx))
        return torch.cat(caches.kept_env, dim=2)

    def _check_sources(self, source: Tensor, forced: Tensor) -> None:
        """Fail early when a meta-action source has no module to serve it."""
        if ((source != MetaSource.NONE).any() or (forced >= 0).any()) and self.injector is None:
            raise ValueError("meta_source GIVEN / PREDICTED needs a MetaActionInjector")
        if (source == MetaSource.PREDICTED).any() and self.predictor is None:
            raise ValueError("meta_source PREDICTED needs a MetaActionPredictor")

    def _uses_predictor(self, buf: RolloutBuffers) -> bool:
        """Whether some agent samples its meta-action from the predictor."""
        return self.predictor is not None and bool((buf.source == MetaSource.PREDICTED).any())

    def _caches_predictor(self, buf: RolloutBuffers) -> bool:
        """Whether the predictor runs at every frame (and so keeps a KV cache)."""
        return self._uses_predictor(buf) and self.cfg.meta_horizon == "frame"

    def _new_caches(self, batch: ModelBatch, buf: RolloutBuffers) -> _Caches:
        """Map context (and, with ``share_history``, the history frames' T_env) encoded once per scene, then shared
        by its R rollouts; empty KV caches."""
        scene_ctx = self.foundation.encode_map(batch)
        history_env = None
        if self.cfg.share_history:  # frames 0..current are the same in every rollout of a scene
            history_env = self.foundation.encode_frames(batch, 0, self.cfg.current_index + 1, scene_ctx)
            history_env = history_env.repeat_interleave(self.cfg.num_rollouts, dim=0)  # [B*R, N, current + 1, D]
        rows, agents = buf.batch.agent_type.shape
        like = buf.batch.agent_state
        meta = self.predictor.new_cache(rows, agents, like) if self._caches_predictor(buf) else None
        reference = self.foundation.new_cache(rows, agents, like) if self._guided() else None
        return _Caches(map_ctx=scene_ctx.repeat_scenes(self.cfg.num_rollouts),
                       history=self.foundation.new_cache(rows, agents, like), meta=meta, history_env=history_env,
                       reference=reference, kept_env=[] if self.cfg.keep_env else None)

    def _guided(self) -> bool:
        """Whether token logits take meta-action guidance (``sampling.guidance`` > 0 and an injector)."""
        return self.injector is not None and self.cfg.sampling.guidance > 0

    def _step(self, buf: RolloutBuffers, frame: int, caches: _Caches | None, generator: torch.Generator | None,
              kept_meta: list[Tensor] | None = None) -> Tensor:
        """Token logits of ``frame`` [B*R, N, d_a]; samples c_frame first for PREDICTED agents (their logits
        [B*R, N, d_c] appended to ``kept_meta`` when given)."""
        incremental = caches is not None and frame > self.cfg.current_index
        first = frame if incremental else 0
        if caches is not None and caches.history_env is not None and not incremental:
            env, caches.history_env = caches.history_env, None  # the first step: the shared history
        else:
            work = buf.batch if caches is not None else buf.batch.head_frames(frame + 1)
            env = self.foundation.encode_frames(work, first, frame + 1, None if caches is None else caches.map_ctx)
        if caches is not None and caches.kept_env is not None:
            caches.kept_env.append(env)
        keys = buf.batch.agent_keys()[:, :, first:frame + 1]  # [B*R, N, F]
        if self._uses_predictor(buf) and (self.cfg.meta_horizon == "frame" or frame == self.cfg.current_index):
            meta_logits = self._meta_logits(buf, env, keys, frame, caches, incremental)
            if kept_meta is not None:
                kept_meta.append(meta_logits)
            self._sample_meta(buf, frame, meta_logits, generator)
        elif self._uses_predictor(buf):
            self._hold_meta(buf, frame)
        meta = buf.meta[:, :, first:frame + 1]  # [B*R, N, F]
        injections = None if self.injector is None else self.injector(meta)
        history = None if caches is None else caches.history
        logits = self.foundation.decode_history(env, injections, keys, history, last=True)[:, :, -1]
        if not self._guided():
            return logits
        assert self.injector is not None
        reference = None if caches is None else caches.reference
        plain = self.foundation.decode_history(env, self.injector(as_keep_lane(meta)), keys, reference,
                                               last=True)[:, :, -1]
        return logits + self.cfg.sampling.guidance * (logits - plain)  # [B*R, N, d_a]

    def _meta_logits(self, buf: RolloutBuffers, env: Tensor, keys: Tensor, frame: int, caches: _Caches | None,
                     incremental: bool) -> Tensor:
        """Meta-action logits of ``frame`` [B*R, N, d_c] (env holds frame alone when incremental, else 0..frame)."""
        assert self.predictor is not None
        if incremental:
            assert caches is not None and caches.meta is not None
            return self.predictor.step(env, buf.meta[:, :, frame - 1], keys, caches.meta)[:, :, -1]
        meta_cache = None if caches is None else caches.meta
        return self.predictor(env, buf.meta[:, :, :frame + 1], keys, meta_cache)[:, :, -1]

    def _sample_meta(self, buf: RolloutBuffers, frame: int, logits: Tensor, generator: torch.Generator | None) -> None:
        """Write sampled c_frame for PREDICTED agents into the meta buffer."""
        uniform = draw_uniform(tuple(logits.shape[:2]), generator, logits.device)
        sampled = sample_tokens(logits, self.cfg.sampling, uniform)  # [B*R, N]
        buf.meta[:, :, frame] = torch.where(_free(buf, frame), sampled, buf.meta[:, :, frame])

    def _hold_meta(self, buf: RolloutBuffers, frame: int) -> None:
        """meta_horizon=interval: PREDICTED agents keep the meta-action sampled at the current frame."""
        held = buf.meta[:, :, self.cfg.current_index]
        buf.meta[:, :, frame] = torch.where(_free(buf, frame), held, buf.meta[:, :, frame])

    def _advance(self, buf: RolloutBuffers, frame: int, logits: Tensor, generator: torch.Generator | None) -> Tensor:
        """Sample (or choose) tokens of ``frame``, integrate simulated agents into ``frame + 1``. Returns [B*R, N]."""
        state = buf.batch.agent_state
        if self.choose is not None:
            tokens = self.choose(logits, state[:, :, frame], frame)  # [B*R, N]
        else:
            tokens = sample_tokens(logits, self.cfg.sampling, draw_uniform(tuple(logits.shape[:2]), generator,
                                                                         logits.device))
        nxt = self.step_fn(state[:, :, frame], tokens)  # [B*R, N, 4]
        state[:, :, frame + 1] = torch.where(buf.simulated[..., None], nxt.to(state.dtype), state[:, :, frame + 1])
        return torch.where(buf.simulated, tokens, torch.full_like(tokens, -1))

    def _result(self, scenes: int, buf: RolloutBuffers, tokens: list[Tensor], logits: list[Tensor],
                meta_logits: list[Tensor] | None = None, env: Tensor | None = None) -> RolloutResult:
        """Stack the steps and split B*R into [B, R]."""
        split = (scenes, self.cfg.num_rollouts)
        start = self.cfg.current_index
        kept = torch.stack(logits, dim=2).unflatten(0, split) if logits else None
        return RolloutResult(states=buf.batch.agent_state.unflatten(0, split),
                             valid=buf.batch.agent_valid.unflatten(0, split),
                             tokens=torch.stack(tokens, dim=2).unflatten(0, split),
                             meta_actions=buf.meta[:, :, start:start + self.cfg.num_steps].unflatten(0, split),
                             logits=kept,
                             meta_logits=torch.stack(meta_logits, dim=2).unflatten(0, split) if meta_logits else None,
                             env=None if env is None else env.unflatten(0, split))
