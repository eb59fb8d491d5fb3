"""Meta-action stages (paper §4.2-4.3, Eqs. 4-5): `stage=meta` (staged), `stage=joint`, `stage=long_interval`.

The network is the foundation plus a meta-action predictor and injector; the loss is CE(Ĉ, C) + λ·CE(Â, A).
Teacher forcing: the predictor at frame t reads C_<t (the shift inside the predictor), the injector feeds C_t
into the action at t.

The frame-level stages also log, at every validation, the *teacher-forced control signal*: the val token CE with
the true meta-actions injected against the same batch with every agent's meta-actions replaced by keep lane
(``control/ce_keep_lane``) and by another agent's (``control/ce_shuffled``: each agent gets the meta-actions of the
next agent of its scene), overall and on the frames within ±``CONTROL_WINDOW`` frames of a maneuver's start
(``control/onset/...``). ``control/gain_*`` = replaced CE − true CE: how much the model reads C_t; it must grow as
a controllable model trains.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from arma.labels.meta_action import MetaAction
from arma.metrics.decision import MANEUVERS
from arma.models.config import ModelConfigError
from arma.models.foundation import ENV_MODULES, FoundationModel
from arma.models.meta_action import MetaActionInjector, MetaActionPredictor, as_keep_lane, interval_injection
from arma.training.closed_loop import closed_loop_batch
from arma.training.collate import TrainBatch
from arma.training.env_cache import build_env_cache, env_digest, env_folder
from arma.training.metrics import StepOutput, masked_cross_entropy
from arma.training.stages.base import StageBase
from arma.training.stages.foundation import token_target
from arma.utils.errors import UserError

CONTROL_WINDOW = 10  # frames (±1 s) around a maneuver's start for the onset part of the control signal


def frame_meta_target(batch: TrainBatch) -> Tensor:
    """[B, N, T] frame-level meta-actions of real agents (-1 ignore)."""
    return torch.where(batch.inputs.agent_mask[..., None], batch.meta_action, -1)


def is_maneuver(meta: Tensor) -> Tensor:
    """bool [...]: frames labelled a lane change, turn or U-turn. meta [...] long (-1 ignore)."""
    return torch.isin(meta, torch.tensor(sorted(int(c) for c in MANEUVERS), device=meta.device))


def maneuver_starts(meta: Tensor) -> Tensor:
    """bool [B, N, T]: frames where a lane change, turn or U-turn starts (its class differs from the previous
    frame's). meta [B, N, T] long (-1 ignore)."""
    return is_maneuver(meta) & (meta != F.pad(meta, (1, 0), value=-1)[..., :-1])


def near_maneuver_onsets(meta: Tensor, window: int) -> Tensor:
    """bool [B, N, T]: frames within ±``window`` of a maneuver start (:func:`maneuver_starts`)."""
    start = maneuver_starts(meta)
    b, n, t = meta.shape
    near = F.max_pool1d(start.reshape(b * n, 1, t).float(), 2 * window + 1, stride=1, padding=window)
    return near.reshape(b, n, t) > 0


def advance_onsets(meta: Tensor, max_frames: int, generator: torch.Generator | None = None) -> Tensor:
    """Training augmentation (``stage.onset_advance``): each agent's maneuvers are labelled from up to ``max_frames``
    frames before their start (one draw per agent, uniform in 0 .. max_frames), over the keep-lane frames right
    before it only. So the predictor and the injector see a maneuver's label before its motion shows, as after
    an injection. meta [B, N, T] long (-1 ignore) -> [B, N, T]."""
    start = maneuver_starts(meta)  # [B, N, T]
    keep = meta == int(MetaAction.KEEP_LANE)
    draw = torch.randint(0, max_frames + 1, meta.shape[:2], generator=generator, device=meta.device)  # [B, N]
    out, clear = meta.clone(), keep  # clear: frames t .. t + k - 1 all keep lane
    for k in range(1, min(max_frames, meta.shape[-1] - 1) + 1):
        ahead = F.pad(start[..., k:], (0, k), value=False)  # a maneuver starts at t + k
        take = clear & ahead & (draw[..., None] >= k) & (out == meta)  # the nearest start wins
        out = torch.where(take, F.pad(meta[..., k:], (0, k), value=-1), out)
        clear = clear & F.pad(keep[..., k:], (0, k), value=False)
    return out


def weighted_cross_entropy(logits: Tensor, target: Tensor, weight: Tensor) -> Tensor:
    """Σ w·CE / Σ w over entries with ``target >= 0``. logits [..., C], target and weight [...]."""
    keep = target >= 0
    if not keep.any():
        return logits.sum() * 0.0
    ce = F.cross_entropy(logits[keep], target[keep], reduction="none")  # [M]
    return (weight[keep] * ce).sum() / weight[keep].sum()


def contrast_loss(logits: Tensor, plain: Tensor, target: Tensor, frames: Tensor) -> Tensor:
    """Mean over ``frames`` of softplus(CE(logits) - CE(plain)) = -log p(a | C) / (p(a | C) + p(a | keep lane)):
    the logged token must be likelier under the agent's meta-action than under keep lane (bounded: 0 once it is
    much likelier). logits, plain [B, N, T, d_a], target [B, N, T] (-1 ignore), frames bool [B, N, T]."""
    keep = frames & (target >= 0)
    if not keep.any():
        return logits.sum() * 0.0
    true = F.cross_entropy(logits[keep], target[keep], reduction="none")  # [M]
    other = F.cross_entropy(plain[keep], target[keep], reduction="none")
    return F.softplus(true - other).mean()


def replaced_meta_actions(meta: Tensor) -> dict[str, Tensor]:
    """The counterfactual meta-actions of the control signal: every labelled frame keep lane, and each agent's
    sequence taken from the next agent of its scene (agents rolled by one; keep lane where that one has none).
    meta [B, N, T] -> name -> [B, N, T]."""
    keep = as_keep_lane(meta)
    rolled = meta.roll(1, dims=1)
    shuffled = torch.where(meta >= 0, torch.where(rolled >= 0, rolled, keep), meta)
    return {"keep_lane": keep, "shuffled": shuffled}


class MetaStage(StageBase):
    """Foundation + predictor + injector. Staged (`stage=meta`): init from a foundation, foundation frozen.
    Joint (`stage=joint`): the same network, all of it trained from scratch."""

    control_signal = True  # frame-level injection: log the teacher-forced control signal at validation

    def __init__(self, model: Mapping[str, Any], optimizer: Callable[..., torch.optim.Optimizer],
                 action_loss_weight: float = 1.0, scheduler: Callable[..., Any] | None = None,
                 scheduler_interval: str = "step", init: Mapping[str, Any] | None = None,
                 freeze: Sequence[str] = (), name: str = "", env_cache: bool = False,
                 onset_weight: float = 1.0, onset_advance: int = 0, contrast_weight: float = 0.0,
                 closed_loop_every: int = 0, closed_loop_top_k: int = 5, closed_loop_lookahead: int = 20) -> None:
        self.env_cache = bool(env_cache)
        whole = {"onset_advance": (onset_advance, 0), "closed_loop_every": (closed_loop_every, 0),
                 "closed_loop_top_k": (closed_loop_top_k, 1), "closed_loop_lookahead": (closed_loop_lookahead, 1)}
        for key, (value, least) in whole.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise UserError(f"stage.{key}={value!r}: must be a whole number >= {least}")
        self.closed_loop_every, self.closed_loop_top_k = closed_loop_every, closed_loop_top_k
        self.closed_loop_lookahead = closed_loop_lookahead
        if not isinstance(contrast_weight, (int, float)) or contrast_weight < 0:
            raise UserError(f"stage.contrast_weight={contrast_weight!r}: must be a number >= 0 (0: no contrast loss)")
        self.contrast_weight = float(contrast_weight)
        self.onset_advance = onset_advance
        if not isinstance(action_loss_weight, (int, float)) or action_loss_weight < 0:
            raise UserError(f"stage.action_loss_weight={action_loss_weight!r}: must be a number >= 0 (λ)")
        if not isinstance(onset_weight, (int, float)) or onset_weight < 1:
            raise UserError(f"stage.onset_weight={onset_weight!r}: must be a number >= 1 (1: every frame alike)")
        self.action_loss_weight = float(action_loss_weight)
        self.onset_weight = float(onset_weight)
        super().__init__(model, optimizer, scheduler, scheduler_interval, init, freeze, name)

    def build(self) -> None:
        self.foundation = FoundationModel(self.cfg)
        self.predictor = MetaActionPredictor(self.cfg)
        self.injector = MetaActionInjector(self.cfg)

    @property
    def env_frozen(self) -> bool:
        """Whether nothing before the temporal layers trains (then T_env is computed without autograd)."""
        return not any(p.requires_grad for m in self.foundation.env_modules() for p in m.parameters())

    def encode_env(self, batch: TrainBatch) -> Tensor:
        """T_env [B, N, T, D]: read from the batch when a T_env cache supplies it, else computed (without autograd
        when the environment encoder is frozen)."""
        if batch.env is not None:
            return batch.env
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.env_frozen):
            return self.foundation.encode_env(batch.inputs)

    def on_fit_start(self) -> None:
        """``stage.env_cache=true``: build (or find) the T_env cache of the fit's splits, and read from it."""
        if not self.env_cache:
            return
        if not self.env_frozen:  # stage.freeze is what freezes (and puts in eval mode) a submodule
            raise ModelConfigError("stage.env_cache=true needs a frozen environment encoder (stage=meta: freeze: "
                                   f"[foundation], or {['foundation.' + n for n in ENV_MODULES]}); a trained "
                                   "environment encoder changes T_env at every step")
        datasets = getattr(self.trainer.datamodule, "datasets", {})
        digest = env_digest(self.foundation)
        for dataset in datasets.values():
            folder = env_folder(dataset, digest)
            build_env_cache(self.foundation, dataset, folder, self.global_rank, self.trainer.world_size)
            self.trainer.strategy.barrier()
            dataset.env_dir = folder

    def meta_inputs(self, batch: TrainBatch) -> tuple[Tensor, Tensor]:
        """(history fed to the predictor [B, N, T], meta-actions injected [B, N, T]); here both are C (in training
        with its maneuvers' starts moved earlier when ``stage.onset_advance`` > 0)."""
        meta = frame_meta_target(batch)
        if self.training and self.onset_advance:
            meta = advance_onsets(meta, self.onset_advance)
        return meta, meta

    def predict_meta(self, env: Tensor, history: Tensor, keys: Tensor, batch: TrainBatch) -> tuple[Tensor, Tensor]:
        """(meta logits, their targets): every frame, predictor reading C_<t. -> [B, N, T, d_c], [B, N, T]."""
        return self.predictor(env, history, keys), history

    def rolls_out(self) -> bool:
        """Whether this training step is a closed-loop one (every ``stage.closed_loop_every``-th, from step 0)."""
        return self.training and self.closed_loop_every > 0 and self.global_step % self.closed_loop_every == 0

    def compute(self, batch: TrainBatch) -> StepOutput:
        history, injected = self.meta_inputs(batch)
        if self.rolls_out():
            batch = closed_loop_batch(self.foundation, self.injector, batch, injected, self.closed_loop_top_k,
                                      self.closed_loop_lookahead, keep_env=self.env_frozen)
        keys = batch.inputs.agent_keys()  # [B, N, T]
        env = self.encode_env(batch)
        meta_logits, meta_target = self.predict_meta(env, history, keys, batch)
        token_logits = self.foundation.decode_history(env, self.injector(injected), keys)  # [B, N, T, d_a]
        tokens = token_target(batch)
        action_loss, count = masked_cross_entropy(token_logits, tokens)
        meta_loss, _ = masked_cross_entropy(meta_logits, meta_target)
        fitted = action_loss
        if self.onset_weight != 1.0:
            weight = 1.0 + (self.onset_weight - 1.0) * near_maneuver_onsets(injected, CONTROL_WINDOW).float()
            fitted = weighted_cross_entropy(token_logits, tokens, weight)
        loss = meta_loss + self.action_loss_weight * fitted
        losses = {"action_loss": action_loss, "meta_loss": meta_loss}
        if self.training and self.contrast_weight > 0:
            losses["contrast_loss"] = self.contrast(env, injected, keys, token_logits, tokens, batch)
            loss = loss + self.contrast_weight * losses["contrast_loss"]
        return StepOutput(losses={"loss": loss, **losses},
                          agent_frames=int(count), token_logits=token_logits, token_target=tokens,
                          meta_logits=meta_logits, meta_target=meta_target, env=env)

    def contrast(self, env: Tensor, injected: Tensor, keys: Tensor, token_logits: Tensor, tokens: Tensor,
                 batch: TrainBatch) -> Tensor:
        """``stage.contrast_weight``'s loss: on the frames within ±1 s of a maneuver's start where the agent's
        own (not advanced) label is that maneuver, the logged token against the same network with keep lane
        injected in place of the agent's meta-actions (:func:`contrast_loss`)."""
        plain = self.foundation.decode_history(env, self.injector(as_keep_lane(injected)), keys)
        own = frame_meta_target(batch)
        frames = near_maneuver_onsets(own, CONTROL_WINDOW) & is_maneuver(own)
        return contrast_loss(token_logits, plain, tokens, frames)

    def eval_extras(self, batch: TrainBatch, out: StepOutput) -> dict[str, tuple[Tensor, int]]:
        """The teacher-forced control signal of the batch (module docstring), from its T_env."""
        if not self.control_signal or out.env is None or out.token_logits is None:
            return {}
        keys, tokens = batch.inputs.agent_keys(), out.token_target
        _, injected = self.meta_inputs(batch)
        near = near_maneuver_onsets(injected, CONTROL_WINDOW)
        parts = {"": tokens, "onset/": torch.where(near, tokens, -1)}
        ce = {part: masked_cross_entropy(out.token_logits, target) for part, target in parts.items()}
        extras = {f"control/{part}ce_true": (loss, int(count)) for part, (loss, count) in ce.items() if count}
        for name, meta in replaced_meta_actions(injected).items():
            logits = self.foundation.decode_history(out.env, self.injector(meta), keys)
            for part, target in parts.items():
                loss, count = masked_cross_entropy(logits, target)
                if count:
                    extras[f"control/{part}ce_{name}"] = (loss, int(count))
                    extras[f"control/{part}gain_{name}"] = (loss - ce[part][0], int(count))
        return extras


class LongIntervalStage(MetaStage):
    """Eq. 4 baseline: one meta-action per agent for the whole future, predicted once at the current frame from
    the history alone and injected unchanged at every frame from the current one on."""

    control_signal = False  # the injection is one label per interval, not frame-level meta-actions

    def __init__(self, model: Mapping[str, Any], *args: Any, **kwargs: Any) -> None:
        if dict(model).get("hist_ma", True):
            raise ModelConfigError("model.hist_ma=true: stage=long_interval predicts one meta-action per interval "
                                   "from the state history alone (no meta-action history); use model.hist_ma=false "
                                   "(what conf/stage/long_interval.yaml sets)")
        super().__init__(model, *args, **kwargs)

    def meta_inputs(self, batch: TrainBatch) -> tuple[Tensor, Tensor]:
        label = torch.where(batch.inputs.agent_mask, batch.long_label, -1)  # [B, N]
        return label, interval_injection(label, batch.inputs.num_frames, batch.current_index)

    def predict_meta(self, env: Tensor, history: Tensor, keys: Tensor, batch: TrainBatch) -> tuple[Tensor, Tensor]:
        """Logits at the current frame [B, N, d_c] from frames <= current; target the long label [B, N]."""
        now = batch.current_index + 1
        return self.predictor(env[:, :, :now], None, keys[:, :, :now])[:, :, -1], history
