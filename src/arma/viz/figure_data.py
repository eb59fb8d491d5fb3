"""The arrays the paper's rollout figures draw (:mod:`arma.viz.figures`), as
:mod:`arma.evaluation.figure_rollouts` makes them from run artefacts: one scene's rollouts per panel, with the
per-step meta-action and control-token distributions kept.

A model kind whose checkpoint is missing is a :class:`Missing` instead of rollouts, so a figure can show the gap
rather than fail.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arma.data.scene import Scene

# model kind (the run's stage) -> its name in the paper's figures
MODEL_KINDS: dict[str, str] = {"regression": "Reg + LI", "long_interval": "AR + LI", "meta": "AR + AR",
                               "foundation": "Foundation"}


@dataclass(frozen=True)
class Missing:
    """A model kind whose checkpoint is not there."""

    kind: str
    path: Path

    @property
    def title(self) -> str:
        return f"{MODEL_KINDS.get(self.kind, self.kind)}: missing checkpoint\n{self.path}"


@dataclass
class SceneRollouts:
    """R rollouts of one scene by one checkpoint, as ``generate.py`` saves them, plus the step distributions."""

    kind: str  # model kind (MODEL_KINDS key)
    scene: Scene
    rolled: list[Scene]  # [R] each rollout's scene: its agents on their futures, the others end at the current frame
    arrays: dict[str, np.ndarray]  # the rollouts.npz layout (arma.evaluation.generate.rollout_arrays)
    token_logits: np.ndarray | None  # [R, N, S, d_a] control-token logits of every step (AR kinds)
    meta_logits: np.ndarray | None  # [R, N, S, d_c] meta-action logits of every step (frame-level kinds)
    acc_bins: np.ndarray  # [n_acc] m/s², the token vocabulary's acceleration bins (token = i_acc * n_yaw + i_yaw)
    yaw_bins: np.ndarray  # [n_yaw] rad/s, > 0 = to the left

    @property
    def title(self) -> str:
        return MODEL_KINDS.get(self.kind, self.kind)

    @property
    def current(self) -> int:
        return int(self.arrays["current_index"])

    @property
    def ego(self) -> int:
        """The ego's row among the rollout agents."""
        return int(self.arrays["ego_index"])

    @property
    def num_steps(self) -> int:
        return int(self.arrays["meta_actions"].shape[-1])

    def ego_future(self) -> np.ndarray:
        """[R, S + 1, 4] x, y, θ, v of the ego from the current frame to the last generated one."""
        return self.arrays["states"][:, self.ego, self.current:self.current + self.num_steps + 1]


@dataclass
class DecisionPanel:
    """One model kind's samples under an injected decision, judged by the labeler."""

    rollouts: SceneRollouts
    target: int  # MetaAction code injected
    performed: np.ndarray  # bool [R]: the labeler finds the target in the sample's generated future


@dataclass(frozen=True)
class Case:
    """One closed-loop panel: a scene and the ego's meta-action source."""

    title: str
    scene: str
    action: str | None  # injected at the current frame; None = sampled from the predictor


@dataclass
class IntentTrace:
    """The ego's per-step distributions in one rollout (paper Figs. 7–10)."""

    frames: np.ndarray  # [S] the frame each step starts from
    meta_probs: np.ndarray  # [S, d_c] p(c_t) from the predictor (rows sum to 1)
    meta_actions: np.ndarray  # [S] the class in force (sampled or injected)
    injected: np.ndarray  # [S] bool
    acc_probs: np.ndarray  # [S, n_acc] p(acceleration bin), the token distribution summed over yaw rates
    yaw_probs: np.ndarray  # [S, n_yaw] p(yaw-rate bin), summed over accelerations
    acc_bins: np.ndarray  # [n_acc] m/s²
    yaw_bins: np.ndarray  # [n_yaw] rad/s, > 0 = to the left


def _softmax(logits: np.ndarray) -> np.ndarray:
    z = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return z / z.sum(axis=-1, keepdims=True)


def intent_trace(rollouts: SceneRollouts, rollout: int = 0) -> IntentTrace:
    """The ego's meta-action and control distributions at every step of ``rollout``."""
    if rollouts.meta_logits is None or rollouts.token_logits is None:
        raise ValueError(f"{rollouts.kind}: no per-frame meta-action logits (needs a frame-level meta checkpoint)")
    ego = rollouts.ego
    tokens = _softmax(rollouts.token_logits[rollout, ego].astype(np.float64))  # [S, d_a]
    grid = tokens.reshape(-1, rollouts.acc_bins.size, rollouts.yaw_bins.size)  # token = i_acc * n_yaw + i_yaw
    arrays = rollouts.arrays
    return IntentTrace(
        frames=arrays["step_frame"], meta_probs=_softmax(rollouts.meta_logits[rollout, ego].astype(np.float64)),
        meta_actions=arrays["meta_actions"][rollout, ego], injected=arrays["injected_action"][ego] >= 0,
        acc_probs=grid.sum(axis=2), yaw_probs=grid.sum(axis=1), acc_bins=rollouts.acc_bins,
        yaw_bins=rollouts.yaw_bins)
