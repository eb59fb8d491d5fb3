"""Run artefacts -> the rollouts the paper's figures draw (notebooks/fig*.ipynb): checkpoints of the four model
kinds and a prepared data dir in, :class:`arma.viz.figure_data.SceneRollouts` of one scene per figure panel out,
through the same path as ``generate.py`` (:mod:`arma.evaluation.generate`), with the per-step meta-action and
control-token distributions kept. :mod:`arma.viz.figures` draws them.
"""

from __future__ import annotations

import dataclasses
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
from arma.evaluation.poses import R_THETA, R_V, scene_with_future
from arma.kinematics import ActionVocab, tokens_config
from arma.labels.meta_action import META_ACTION_NAMES
from arma.models.checkpoint import load_trained
from arma.models.fast import configure_speed
from arma.preprocess.cache import load_sample
from arma.rollout import RolloutConfig
from arma.rollout.policy import Policy
from arma.training.collate import collate_samples
from arma.viz.figure_data import MODEL_KINDS, Case, DecisionPanel, Missing, SceneRollouts

ROOT = Path(__file__).resolve().parents[3]  # the project root (editable install: src/arma/evaluation/ -> root)
RUN_SUFFIX = "-s0"  # the make-paper chain names its runs <variant>-s<seed>
DEFAULT_RUNS = "outputs/paper/cpu/train"
DEFAULT_FIG_DIR = "outputs/figures"
RELEASE_DIR = "release"  # the shipped models, release/<kind>.ckpt (docs/release.md)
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
        e.g. ARMA_CKPT_META); relative paths are taken from the project root. A kind's checkpoint is
        ARMA_CKPT_<KIND>, else its run under ARMA_RUNS when that is set, else the released model
        (``release/<kind>.ckpt``) when there is one, else its run under the default runs folder."""
        env = os.environ if environ is None else environ
        path = lambda key, default: root / Path(env.get(key) or default)  # noqa: E731
        runs = path("ARMA_RUNS", DEFAULT_RUNS)

        def default(kind: str) -> Path:
            released = root / RELEASE_DIR / f"{kind}.ckpt"
            run = runs / f"{kind}{RUN_SUFFIX}" / "checkpoints" / "last.ckpt"
            return released if not env.get("ARMA_RUNS") and released.is_file() else run

        checkpoints = {kind: path(f"ARMA_CKPT_{kind.upper()}", default(kind)) for kind in MODEL_KINDS}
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


def ego_injection(action: str | None, current: int, frames: int) -> list[dict[str, Any]]:
    """The ``inject`` list forcing ``action`` on the ego from the current frame for ``frames`` frames."""
    return [] if action is None else [{"agent": "ego", "frame": current, "action": action, "frames": frames}]


def rolled_scene(scene: Scene, arrays: Mapping[str, np.ndarray], rollout: int) -> Scene:
    """``scene`` with rollout ``rollout``'s simulated agents on their generated futures; the scene agents outside
    the rollout end at the current frame."""
    t, steps = int(arrays["current_index"]), int(arrays["meta_actions"].shape[-1])
    sim = arrays["simulated"]  # [N]
    future = arrays["states"][rollout, sim, t + 1:t + 1 + steps]  # [A, S, 4]
    rows = arrays["agent_index"][sim]
    rolled = scene_with_future(scene, rows, future[..., :R_THETA + 1], future[..., R_V])
    valid = rolled.agent_valid.copy()  # [N_scene, T]
    others = np.ones(rolled.num_agents, bool)
    others[rows] = False
    valid[others, t + 1:] = False
    return dataclasses.replace(rolled, agent_valid=valid)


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
    logged = load_scene(sample_path, str(sample["scenario_id"]), scene)
    arrays = rollout_arrays(result, plan, batch, sample, options, nets, sources)
    vocab = ActionVocab.from_config(tokens_config(run_cfg.tokens).vocab)
    return SceneRollouts(
        kind=kind, scene=logged, rolled=[rolled_scene(logged, arrays, r) for r in range(arrays["states"].shape[0])],
        arrays=arrays, token_logits=None if result.logits is None else result.logits[0].float().numpy(),
        meta_logits=result.meta_logits[0].float().numpy() if frame_meta else None,
        acc_bins=vocab.acc_bins.numpy(), yaw_bins=vocab.yaw_bins.numpy())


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


def closed_loop_cases(art: Artefacts, cases: Sequence[Case], kind: str = "meta", num_rollouts: int = 1,
                      num_steps: int = 80, inject_frames: int = 1, seed: int = 0
                      ) -> list[tuple[Case, SceneRollouts | Missing]]:
    """Paper Fig. 5 / Figs. 7–10: rollouts of one model kind per case (the other agents on the foundation)."""
    cfg = art.config()
    return [(case, rollout_scene(cfg, kind, art.checkpoints[kind], case.scene, case.action, inject_frames,
                                 num_rollouts, num_steps, seed)) for case in cases]
