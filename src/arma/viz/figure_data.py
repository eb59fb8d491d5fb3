"""Run artefacts -> the arrays the paper's figures draw (notebooks/fig*.ipynb): checkpoints of the four model kinds
and a prepared data dir in, rollouts of one scene per figure panel out, through the same path as ``generate.py``
(:mod:`arma.evaluation.generate`), with the per-step meta-action and control-token distributions kept.

A model kind whose checkpoint is missing yields a :class:`Missing` instead of rollouts, so a figure can show the
gap rather than fail.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from arma.data.scene import Scene
from arma.data.split import scene_files
from arma.evaluation.decision_list import list_name
from arma.evaluation.generate import (
    FOUNDATION,
    check_frames,
    find_sample,
    judge_rollouts,
    load_scene,
    make_plan,
    meta_sources,
    parse_options,
    parse_scene,
    rollout_arrays,
    split_cache,
    step_function,
)
from arma.kinematics import ActionVocab, tokens_config
from arma.labels.meta_action import META_ACTION_NAMES
from arma.models.checkpoint import load_trained
from arma.models.fast import configure_speed
from arma.preprocess.cache import load_sample
from arma.rollout import RolloutConfig
from arma.rollout.policy import Policy
from arma.training.collate import collate_samples

ROOT = Path(__file__).resolve().parents[3]  # the project root (editable install: src/arma/viz/ -> root)
# model kind (the run's stage) -> its name in the paper's figures
MODEL_KINDS: dict[str, str] = {"regression": "Reg + LI", "long_interval": "AR + LI", "meta": "AR + AR",
                               "foundation": "Foundation"}
RUN_SUFFIX = "-s0"  # the make-paper chain names its runs <variant>-s<seed>
DEFAULT_RUNS = "outputs/paper/cpu/train"
DEFAULT_FIG_DIR = "outputs/figures"
# meta-action name -> the SUMO ego maneuver (scene.extras["sumo_ego_maneuver"]) that performs it
SUMO_MANEUVERS = {"keep_lane": "keep_lane", "left_lane_change": "lane_change_left",
                  "right_lane_change": "lane_change_right", "turn_left": "turn_left", "turn_right": "turn_right",
                  "left_u_turn": "u_turn", "stationary": "stationary"}


@dataclass(frozen=True)
class Artefacts:
    """Where the figures read runs and data, and where they write their PNGs."""

    runs: Path  # <runs>/<kind>-s0/checkpoints/last.ckpt
    data_dir: Path  # paths.data_dir: <data_dir>/<data>/<split>/cache-*
    data: str  # the data config (sumo, sumo_tiny, womd)
    fig_dir: Path
    scene: str | None  # <split>/<index or scenario id> for every panel; None: each figure picks its scenes
    checkpoints: Mapping[str, Path]  # kind -> checkpoint, for every kind of MODEL_KINDS

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, root: Path = ROOT) -> Artefacts:
        """ARMA_RUNS, ARMA_DATA_DIR, ARMA_DATA, ARMA_FIG_DIR, ARMA_SCENE and ARMA_CKPT_<KIND> (one checkpoint,
        e.g. ARMA_CKPT_META); relative paths are taken from the project root."""
        env = os.environ if environ is None else environ
        path = lambda key, default: root / Path(env.get(key) or default)  # noqa: E731
        runs = path("ARMA_RUNS", DEFAULT_RUNS)
        checkpoints = {kind: path(f"ARMA_CKPT_{kind.upper()}", runs / f"{kind}{RUN_SUFFIX}" / "checkpoints" /
                                  "last.ckpt") for kind in MODEL_KINDS}
        return cls(runs=runs, data_dir=path("ARMA_DATA_DIR", "data"), data=env.get("ARMA_DATA") or "sumo",
                   fig_dir=path("ARMA_FIG_DIR", DEFAULT_FIG_DIR), scene=env.get("ARMA_SCENE") or None,
                   checkpoints=checkpoints)

    def config(self, overrides: Sequence[str] = ()) -> DictConfig:
        """conf/generate.yaml for this data (``ckpt`` left to each run); ``overrides`` as on the command line."""
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            return compose("generate", overrides=[f"data={self.data}", f"paths.root_dir={ROOT}",
                                                  f"paths.data_dir={self.data_dir}", *overrides])

    def decision_list(self, split: str = "val") -> Path:
        """The decision benchmark's scene list of this data (as conf/eval/decision.yaml names it)."""
        return ROOT / "lists" / list_name(self.data, split)

    def pick_scene(self, action: str, split: str = "val") -> str:
        """ARMA_SCENE when set, else the first scene of the decision list whose ego performs ``action`` (a
        meta-action name), else the first scene whose SUMO ego maneuver is that action, else ``<split>/0``."""
        if self.scene is not None:
            return self.scene
        listed = self.decision_list(split)
        if listed.is_file():
            for item in json.loads(listed.read_text())["scenes"]:
                if item["target"] == action:
                    return f"{split}/{item['scenario_id']}"
        maneuver = SUMO_MANEUVERS.get(action)
        for path in scene_files(self.data_dir / self.data / split) if maneuver else []:
            with np.load(path) as arrays:
                if "extras.sumo_ego_maneuver" in arrays and str(arrays["extras.sumo_ego_maneuver"]) == maneuver:
                    return f"{split}/{arrays['scenario_id']}"
        return f"{split}/0"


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
    arrays: dict[str, np.ndarray]  # the rollouts.npz layout (arma.evaluation.generate.rollout_arrays)
    token_logits: np.ndarray | None  # [R, N, S, d_a] control-token logits of every step (AR kinds)
    meta_logits: np.ndarray | None  # [R, N, S, d_c] meta-action logits of every step (frame-level kinds)
    vocab: ActionVocab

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


def ego_injection(action: str | None, current: int, frames: int) -> list[dict[str, Any]]:
    """The ``inject`` list forcing ``action`` on the ego from the current frame for ``frames`` frames."""
    return [] if action is None else [{"agent": "ego", "frame": current, "action": action, "frames": frames}]


def rollout_scene(cfg: DictConfig, kind: str, ckpt: Path, scene: str, action: str | None, inject_frames: int,
                  num_rollouts: int, num_steps: int, seed: int = 0) -> SceneRollouts | Missing:
    """R rollouts of ``scene`` by ``ckpt``, the ego under ``action`` injected at the current frame (``None``:
    sampled). A frame-level kind holds it ``inject_frames`` frames, a long-interval kind the whole future, the
    foundation takes none; the regression baseline always predicts its own ``model.future_frames``."""
    if not ckpt.is_file():
        return Missing(kind, ckpt)
    configure_speed(cfg.get("speed"))
    nets = load_trained(ckpt, "cpu")
    if nets.regression is not None:
        num_steps = nets.cfg.future_frames
    horizon = nets.meta_horizon
    frames = num_steps if horizon == "interval" else inject_frames
    split, ref = parse_scene(scene)
    sample_path = find_sample(split_cache(cfg, split), ref, scene)
    sample = load_sample(sample_path)
    batch = collate_samples([sample])
    inject = [] if nets.stage == FOUNDATION else ego_injection(action, batch.current_index, frames)
    run_cfg = OmegaConf.merge(cfg, {"ckpt": str(ckpt), "scene": scene, "inject": inject, "seed": seed,
                                    "num_rollouts": num_rollouts, "num_steps": num_steps})
    options = parse_options(run_cfg)
    sources = meta_sources(nets, options)
    check_frames(nets, num_steps, batch.current_index)
    policy = Policy(nets, step_function(run_cfg, nets), RolloutConfig(
        num_rollouts=num_rollouts, num_steps=num_steps, current_index=batch.current_index,
        keep_logits=nets.foundation is not None, sampling=options.sampling))
    plan = make_plan(batch, sample["agent_id"], options, sources, policy.horizon)
    result = policy.run(batch.inputs, plan, torch.Generator().manual_seed(seed))
    frame_meta = result.meta_logits is not None and horizon == "frame"
    return SceneRollouts(
        kind=kind, scene=load_scene(sample_path, str(sample["scenario_id"]), scene),
        arrays=rollout_arrays(result, plan, batch, sample, options, nets, sources),
        token_logits=None if result.logits is None else result.logits[0].float().numpy(),
        meta_logits=result.meta_logits[0].float().numpy() if frame_meta else None,
        vocab=ActionVocab.from_config(tokens_config(run_cfg.tokens).vocab))


@dataclass
class DecisionPanel:
    """One model kind's samples under an injected decision, judged by the labeler."""

    rollouts: SceneRollouts
    target: int  # MetaAction code injected
    performed: np.ndarray  # bool [R]: the labeler finds the target in the sample's generated future


def performed(cfg: DictConfig, rollouts: SceneRollouts, target: int) -> np.ndarray:
    """Whether each sampled ego future performs ``target`` by the labeler (the judge of ``eval=decision`` and the
    viewer, over the generated frames only). -> bool [R]."""
    return judge_rollouts(cfg, rollouts.scene, rollouts.arrays, target).performed


def decision_following(art: Artefacts, scene: str, action: str = "left_lane_change", num_rollouts: int = 10,
                       num_steps: int = 80, inject_frames: int = 1, seed: int = 0,
                       kinds: Sequence[str] = tuple(MODEL_KINDS)) -> dict[str, DecisionPanel | Missing]:
    """Paper Fig. 3: ``num_rollouts`` ego futures per model kind with ``action`` injected at the current frame
    (the foundation samples freely), each judged by the labeler."""
    cfg = art.config()
    target = META_ACTION_NAMES.index(action)
    panels: dict[str, DecisionPanel | Missing] = {}
    for kind in kinds:
        got = rollout_scene(cfg, kind, art.checkpoints[kind], scene, action, inject_frames, num_rollouts, num_steps,
                            seed)
        panels[kind] = got if isinstance(got, Missing) else DecisionPanel(got, target, performed(cfg, got, target))
    return panels


@dataclass(frozen=True)
class Case:
    """One closed-loop panel: a scene and the ego's meta-action source."""

    title: str
    scene: str
    action: str | None  # injected at the current frame; None = sampled from the predictor


def closed_loop_cases(art: Artefacts, cases: Sequence[Case], kind: str = "meta", num_rollouts: int = 1,
                      num_steps: int = 80, inject_frames: int = 1, seed: int = 0
                      ) -> list[tuple[Case, SceneRollouts | Missing]]:
    """Paper Fig. 5 / Figs. 7–10: rollouts of one model kind per case (the other agents on the foundation)."""
    cfg = art.config()
    return [(case, rollout_scene(cfg, kind, art.checkpoints[kind], case.scene, case.action, inject_frames,
                                 num_rollouts, num_steps, seed)) for case in cases]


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
    vocab, ego = rollouts.vocab, rollouts.ego
    tokens = _softmax(rollouts.token_logits[rollout, ego].astype(np.float64))  # [S, d_a]
    grid = tokens.reshape(-1, vocab.n_acc, vocab.n_yaw)  # token = i_acc * n_yaw + i_yaw
    arrays = rollouts.arrays
    return IntentTrace(
        frames=arrays["step_frame"], meta_probs=_softmax(rollouts.meta_logits[rollout, ego].astype(np.float64)),
        meta_actions=arrays["meta_actions"][rollout, ego], injected=arrays["injected_action"][ego] >= 0,
        acc_probs=grid.sum(axis=2), yaw_probs=grid.sum(axis=1), acc_bins=vocab.acc_bins.numpy(),
        yaw_bins=vocab.yaw_bins.numpy())
