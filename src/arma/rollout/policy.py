"""One rollout call for every trained model kind: AR foundation, AR + frame-level or long-interval meta-actions,
and the regression baseline (sampled from its mode distribution)."""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from arma.models.batch import ModelBatch
from arma.models.checkpoint import TrainedNetworks
from arma.models.regression import SAMPLE_COMMAND
from arma.rollout.buffers import simulated_agents
from arma.rollout.engine import RolloutConfig, RolloutEngine, RolloutResult, StepFn
from arma.rollout.meta_source import MetaSource
from arma.rollout.plan import MetaPlan
from arma.utils.errors import UserError


class Policy:
    """A trained model run closed loop (AR kinds) or sampled one-shot (regression) under a :class:`MetaPlan`."""

    def __init__(self, nets: TrainedNetworks, step_fn: StepFn, cfg: RolloutConfig | None = None) -> None:
        self.nets = nets
        self.cfg = dataclasses.replace(cfg or RolloutConfig(), meta_horizon=nets.meta_horizon or "frame")
        self.engine = None
        if nets.foundation is not None:
            self.engine = RolloutEngine(nets.foundation, step_fn, self.cfg, nets.predictor, nets.injector)

    @property
    def horizon(self) -> str:
        """How the model's meta-actions are laid out in time: "frame" or "interval"."""
        return self.cfg.meta_horizon

    def run(self, batch: ModelBatch, plan: MetaPlan, generator: torch.Generator | None = None) -> RolloutResult:
        """R rollouts of B scenes: states [B, R, N, T, 4], tokens and meta-actions [B, R, N, steps]."""
        takes_meta = self.nets.stage != "foundation"
        if not takes_meta and ((plan.source != MetaSource.NONE).any() or
                               (plan.forced is not None and (plan.forced >= 0).any())):
            raise UserError(f"{self.nets.path} is a foundation model: it takes no meta-actions (use ego=foundation, "
                            "others=foundation and no inject)")
        if self.engine is not None:
            return self.engine.run(batch, plan.meta, plan.source, generator, plan.forced)
        return self._run_regression(batch, plan, generator)

    def _run_regression(self, batch: ModelBatch, plan: MetaPlan, generator: torch.Generator | None) -> RolloutResult:
        """Commands: injected or logged where the plan says so, else sampled from the command classifier."""
        model, cfg = self.nets.regression, self.cfg
        assert model is not None
        current, steps, rollouts = cfg.current_index, cfg.num_steps, cfg.num_rollouts
        if steps != model.cfg.future_frames:
            raise UserError(f"rollout.num_steps={steps}: the regression model predicts model.future_frames="
                            f"{model.cfg.future_frames} frames")
        given = _regression_commands(plan, current)  # [B, N]
        with torch.inference_mode():
            future, commands = model.sample(batch, given, rollouts, current, generator,
                                            temperature=cfg.sampling.temperature)  # [B, R, N, F, 4], [B, R, N]
        simulated = simulated_agents(batch, current)  # [B, N]
        history = batch.agent_state[:, None, :, :current + 1].expand(-1, rollouts, -1, -1, -1)
        states = torch.cat((history, future.to(history.dtype)), dim=3)  # [B, R, N, T, 4]
        sim = simulated[:, None].expand(-1, rollouts, -1)  # [B, R, N]
        valid = torch.cat((batch.agent_valid[:, None, :, :current + 1].expand(-1, rollouts, -1, -1),
                           sim[..., None].expand(-1, -1, -1, steps)), dim=3)
        meta = torch.where(sim, commands, torch.full_like(commands, -1))[..., None].expand(-1, -1, -1, steps)
        tokens = torch.full_like(meta, -1)
        return RolloutResult(states=states, valid=valid, tokens=tokens, meta_actions=meta.contiguous(), logits=None)


def _regression_commands(plan: MetaPlan, current: int) -> Tensor:
    """[B, N] command per agent: the injection at the current frame, else the logged label for ``log`` agents,
    SAMPLE_COMMAND (drawn from the command classifier) for ``sampled`` ones, -1 (no command) for the rest."""
    given = torch.where(plan.source == MetaSource.PREDICTED, SAMPLE_COMMAND, -1)
    if plan.meta is not None:
        logged = plan.meta[:, :, current]
        given = torch.where(plan.source == MetaSource.GIVEN, logged, given)
    if plan.forced is not None:
        forced = plan.forced[:, :, current]
        given = torch.where(forced >= 0, forced, given)
    return given
