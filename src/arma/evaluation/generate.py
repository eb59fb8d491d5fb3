"""`python generate.py ckpt=<run>/checkpoints/last.ckpt scene=val/3 'inject=[{agent: ego, frame: 10, ...}]'`:
R rollouts of one cached scene under a meta-action plan, saved as ``rollouts.npz`` and drawn as ``rollouts.png``;
``viewer=true`` adds ``viewer.html`` (with injections next to the same rollouts without them, ``rollouts_sampled.npz``,
and the judge's verdict on the ego per sample); ``compare=true`` with injections draws both side by side as
``rollouts_compare.png`` framed on the ego, each panel titled with how many samples the judge finds performing the
injected class.

Every checkpoint kind works: a foundation generates without meta-actions (and refuses injections), the meta-action
kinds sample, replay (``log``) or take injected meta-actions, the regression baseline samples its commands.
Bad values fail before any rollout with a message naming the key.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from arma.data.scene import Scene
from arma.evaluation.judge import Bounds, Judgement, judge_scene
from arma.kinematics import ActionVocab, tokens_config
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction
from arma.models.checkpoint import TrainedNetworks, load_trained
from arma.models.fast import configure_speed
from arma.preprocess.cache import load_sample, prepared_cache, sample_files
from arma.preprocess.versions import data_versions, version_mismatch
from arma.rollout import RolloutConfig, RolloutResult, SamplingConfig, StepFn, ctra_step_fn
from arma.rollout.buffers import simulated_agents
from arma.rollout.plan import SOURCES, Injection, MetaPlan, build_plan, parse_injections
from arma.rollout.policy import Policy
from arma.training.collate import TrainBatch, collate_samples
from arma.utils.atomic import write_npz_atomic
from arma.utils.errors import MissingInputError, UserError
from arma.viz.rollouts import render_rollout_pair, render_rollouts
from arma.viz.viewer import RolloutSet, write_viewer

log = logging.getLogger(__name__)

NPZ_NAME = "rollouts.npz"
PNG_NAME = "rollouts.png"
SAMPLED_NPZ_NAME = "rollouts_sampled.npz"  # viewer / compare with injections: the same rollouts without them
COMPARE_PNG_NAME = "rollouts_compare.png"  # compare=true with injections: injected beside the same seeds without
VIEWER_NAME = "viewer.html"
FOUNDATION = "foundation"


@dataclass(frozen=True)
class GenerateOptions:
    """The validated values of conf/generate.yaml."""

    ckpt: Path
    split: str
    scene: str  # an index into the split's cache, or a scenario id
    inject: list[dict[str, Any]]  # as given
    injections: list[Injection]
    num_rollouts: int
    num_steps: int
    ego: str
    others: str
    seed: int
    sampling: SamplingConfig
    device: torch.device
    viewer: bool = False
    compare: bool = False


@dataclass(frozen=True)
class GenerateOutput:
    npz: Path
    png: Path
    viewer: Path | None = None
    sampled_npz: Path | None = None
    compare_png: Path | None = None


def _positive_int(value: Any, key: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise UserError(f"{key}={value!r}: must be an integer >= {minimum}")
    return value


def parse_scene(value: Any) -> tuple[str, str]:
    """``"val/3"`` or ``"val/<scenario_id>"`` -> (split, index or id)."""
    split, _, ref = str(value).partition("/")
    if not split or not ref:
        raise UserError(f"scene={value!r}: must be <split>/<index> or <split>/<scenario_id>, e.g. val/0")
    return split, ref


def parse_device(value: Any) -> torch.device:
    try:
        device = torch.device(str(value))
    except RuntimeError as err:
        raise UserError(f"device={value!r}: not a torch device ({err})") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"device={value!r}: CUDA is not available on this machine (use device=cpu)")
    return device


def _source(value: Any, key: str) -> str:
    if value not in SOURCES:
        raise UserError(f"{key}={value!r}: must be one of {list(SOURCES)}")
    return str(value)


def _inject_items(value: Any) -> list[dict[str, Any]]:
    items = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
    if not isinstance(items, list) or not all(isinstance(item, Mapping) for item in items):
        raise UserError(f"inject={items!r}: must be a list like [{{agent: ego, frame: 10, "
                        "action: left_lane_change, frames: 40}]")
    return [dict(item) for item in items]


def _sampling(value: Any) -> SamplingConfig:
    values = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
    if not isinstance(values, Mapping):
        raise UserError(f"sampling={values!r}: must be a mapping of temperature, top_k, top_p")
    for name, number in values.items():
        if isinstance(number, bool) or not isinstance(number, int | float):
            raise UserError(f"sampling.{name}={number!r}: must be a number")
    return SamplingConfig.from_mapping(values)


def parse_options(cfg: DictConfig) -> GenerateOptions:
    """Check every value of the config (no file is read); errors name the key."""
    split, ref = parse_scene(cfg.scene)
    inject = _inject_items(cfg.inject)
    seed = cfg.seed
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise UserError(f"seed={seed!r}: must be an integer")
    viewer, compare = _flag(cfg, "viewer"), _flag(cfg, "compare")
    return GenerateOptions(
        ckpt=Path(str(cfg.ckpt)), split=split, scene=ref, inject=inject, injections=parse_injections(inject),
        num_rollouts=_positive_int(cfg.num_rollouts, "num_rollouts"),
        num_steps=_positive_int(cfg.num_steps, "num_steps"),
        ego=_source(cfg.ego, "ego"), others=_source(cfg.others, "others"), seed=seed,
        sampling=_sampling(cfg.sampling), device=parse_device(cfg.device), viewer=viewer, compare=compare)


def _flag(cfg: DictConfig, key: str) -> bool:
    value = cfg.get(key, False)
    if not isinstance(value, bool):
        raise UserError(f"{key}={value!r}: must be true or false")
    return value


def split_cache(cfg: DictConfig, split: str) -> Path:
    """The preprocessing cache of one split of ``cfg.data`` (unknown splits fail naming ``scene``)."""
    splits = list(cfg.data.splits)
    if split not in splits:
        raise UserError(f"scene={cfg.scene}: data={cfg.data.name} has no split {split!r} (splits: {splits})")
    return prepared_cache(cfg, split)


def find_sample(cache: Path, ref: str, scene: str) -> Path:
    """The cached sample file ``ref`` names: an index in the cache's order, else a scenario id."""
    files = sample_files(cache)
    if ref.isdigit() and int(ref) < len(files):
        return files[int(ref)]
    for path in files:
        if path.stem.partition("-")[2] == ref and str(load_sample(path)["scenario_id"]) == ref:
            return path
    raise UserError(f"scene={scene}: no scene {ref!r} in {cache} (it holds {len(files)} scenes: an index in "
                    f"[0, {len(files)}) or a scenario id such as {files[0].stem.partition('-')[2]!r})")


def scene_file(sample_path: Path) -> Path:
    """The scene behind a cached sample: ``<split>/cache-<key>/shard-X/<name>`` -> ``<split>/shard-X/<name>``."""
    return sample_path.parents[2] / sample_path.parent.name / sample_path.name


def load_scene(sample_path: Path, scenario_id: str, scene: str) -> Scene:
    path = scene_file(sample_path)
    if not path.is_file():
        raise MissingInputError(f"scene={scene}: the cached sample {sample_path} has no scene file {path}")
    loaded = Scene.load(path)
    if loaded.scenario_id != scenario_id:
        raise UserError(f"scene={scene}: {path} holds scene {loaded.scenario_id!r}, its cached sample "
                        f"{scenario_id!r} (rebuild the cache with prepare.py)")
    return loaded


def meta_sources(nets: TrainedNetworks, options: GenerateOptions) -> tuple[str, str]:
    """(ego, others) sources for this checkpoint: a foundation takes none, so it refuses injections."""
    if nets.stage != FOUNDATION:
        return options.ego, options.others
    if options.injections:
        raise UserError(f"inject: ckpt={nets.path} is a foundation checkpoint, which takes no meta-actions; "
                        "inject needs a meta / joint / long_interval / regression checkpoint (or use inject=[])")
    if (options.ego, options.others) != (FOUNDATION, FOUNDATION):
        log.info("ckpt is a foundation checkpoint: ego and others run as foundation (no meta-actions)")
    return FOUNDATION, FOUNDATION


def check_frames(nets: TrainedNetworks, num_steps: int, current: int, key: str = "num_steps") -> None:
    """The rollout fits the model: frames within model.max_frames, the regression model's fixed future (errors
    name ``key``)."""
    frames = current + 1 + num_steps
    if frames > nets.cfg.max_frames:
        raise UserError(f"{key}={num_steps}: {frames} frames (current frame {current} + 1 + {key}) exceed "
                        f"the checkpoint's model.max_frames={nets.cfg.max_frames}")
    if nets.regression is not None and num_steps != nets.cfg.future_frames:
        raise UserError(f"{key}={num_steps}: the regression checkpoint predicts model.future_frames="
                        f"{nets.cfg.future_frames} frames")


def step_function(cfg: DictConfig, nets: TrainedNetworks) -> StepFn:
    """CTRA step with the vocabulary of ``cfg.tokens``, which must match the checkpoint's token classes."""
    tokens = tokens_config(cfg.tokens)
    vocab = ActionVocab.from_config(tokens.vocab)
    if nets.foundation is not None and vocab.size != nets.cfg.d_a:
        raise UserError(f"tokens.vocab: {vocab.size} tokens (n_acc * n_yaw) but the checkpoint has model.d_a="
                        f"{nets.cfg.d_a}; use the tokens.* config it was trained with")
    return ctra_step_fn(vocab, tokens.dt)


def warn_other_data(cfg: DictConfig, ckpt: Path) -> None:
    """Log when the checkpoint's run (``<run>/config_resolved.yaml``) was trained on another dataset."""
    run_cfg = ckpt.parent.parent / "config_resolved.yaml"
    if not run_cfg.is_file():
        return
    trained_on = OmegaConf.select(OmegaConf.load(run_cfg), "data.name")
    if trained_on is not None and trained_on != cfg.data.name:
        log.warning("ckpt was trained on data=%s, generating on data=%s", trained_on, cfg.data.name)


def warn_release_versions(cfg: DictConfig, nets: TrainedNetworks) -> list[str]:
    """Log (and return) where the data a release checkpoint was trained on differs from the prepared data."""
    if not nets.trained_on:
        return []
    differ = version_mismatch(nets.trained_on, data_versions(cfg))
    if differ:
        log.warning("ckpt=%s was trained on other data than the prepared data: %s", nets.path, "; ".join(differ))
    return differ


def make_plan(batch: TrainBatch, agent_id: np.ndarray, options: GenerateOptions, sources: tuple[str, str],
              horizon: str) -> MetaPlan:
    """The meta-action plan of one scene (wrong agents or frames fail naming inject[i].*). agent_id [N]."""
    simulated = simulated_agents(batch.inputs, batch.current_index)
    plan = build_plan(batch.meta_action, batch.long_label, simulated, batch.ego_index,
                      torch.from_numpy(agent_id.astype(np.int64))[None], batch.current_index, options.num_steps,
                      horizon, ego=sources[0], others=sources[1], injections=options.injections)
    return plan.to(options.device)


def rollout_arrays(result: RolloutResult, plan: MetaPlan, batch: TrainBatch, sample: Mapping[str, np.ndarray],
                   options: GenerateOptions, nets: TrainedNetworks, sources: tuple[str, str]) -> dict[str, np.ndarray]:
    """The contents of rollouts.npz (the one scene's B axis dropped)."""
    current, steps = batch.current_index, options.num_steps
    forced = plan.forced[0, :, current:current + steps] if plan.forced is not None else None  # [N, S]
    injected = forced.cpu().numpy() if forced is not None else np.full(result.tokens.shape[2:], -1)
    return {
        "states": result.states[0].float().cpu().numpy(),  # [R, N, T, 4] x, y, heading, speed
        "valid": result.valid[0].cpu().numpy(),  # [R, N, T]
        "tokens": result.tokens[0].cpu().numpy(),  # [R, N, S] control tokens, -1 = not simulated
        "meta_actions": result.meta_actions[0].cpu().numpy(),  # [R, N, S] class in force at each step, -1 = none
        "injected_action": injected.astype(np.int64),  # [N, S] the injected class per step, -1 = none
        "step_frame": np.arange(current, current + steps),  # [S] the frame each step starts from
        "current_index": np.asarray(current),
        "agent_id": sample["agent_id"],  # [N]
        "agent_index": sample["agent_index"],  # [N] row of each agent in the scene file
        "simulated": simulated_agents(batch.inputs, current)[0].numpy(),  # [N]
        "ego_index": np.asarray(int(batch.ego_index[0])),
        "scenario_id": np.asarray(str(sample["scenario_id"])),
        "inject": np.asarray(json.dumps(options.inject)),  # the injections as given
        "ego_source": np.asarray(sources[0]),
        "others_source": np.asarray(sources[1]),
        "ckpt": np.asarray(str(options.ckpt)),
        "stage": np.asarray(nets.stage),
        "meta_action_names": np.asarray(META_ACTION_NAMES),
    }


def generate_arrays(policy: Policy, batch: TrainBatch, sample: Mapping[str, np.ndarray], options: GenerateOptions,
                    nets: TrainedNetworks, sources: tuple[str, str]) -> dict[str, np.ndarray]:
    """One seeded run of the scene under the plan of ``options``: the contents of rollouts.npz."""
    plan = make_plan(batch, sample["agent_id"], options, sources, policy.horizon)
    generator = torch.Generator(device=options.device).manual_seed(options.seed)
    result = policy.run(batch.inputs.to(options.device), plan, generator)
    return rollout_arrays(result, plan, batch, sample, options, nets, sources)


def _title(scenario_id: str, nets: TrainedNetworks, options: GenerateOptions) -> str:
    injected = "; ".join(f"{inj.agent} {META_ACTION_NAMES[inj.action]} frames {inj.frame}..{inj.frame + inj.frames - 1}"
                         for inj in options.injections)
    return (f"{scenario_id}  |  {nets.stage}  |  {options.num_rollouts} rollouts x {options.num_steps} steps"
            + (f"\ninjected: {injected}" if injected else ""))


def token_bounds(cfg: DictConfig) -> Bounds:
    """The kinematic range of the ``cfg.tokens`` grid (the judge's feasibility bounds)."""
    tokens = tokens_config(cfg.tokens)
    return Bounds(max_acc=float(max(abs(v) for v in tokens.vocab.acc_range)),
                  max_yaw_rate=float(max(abs(v) for v in tokens.vocab.yaw_range)), dt=float(tokens.dt))


def scene_upto(scene: Scene, frames: int) -> Scene:
    """The first ``frames`` frames of ``scene``, so that a rollout shorter than the log is judged without the log
    after it."""
    return dataclasses.replace(scene, timestamps=scene.timestamps[:frames], agent_state=scene.agent_state[:, :frames],
                               agent_valid=scene.agent_valid[:, :frames], signal_state=scene.signal_state[:frames])


def ego_target(arrays: Mapping[str, np.ndarray]) -> int | None:
    """The first meta-action injected on the ego (in step order) of rollouts.npz contents, None without one."""
    forced = arrays["injected_action"][int(arrays["ego_index"])]  # [S]
    return int(forced[forced >= 0][0]) if (forced >= 0).any() else None


def label_runs(labels: np.ndarray, first_frame: int) -> str:
    """``keep_lane 11-18, left_lane_change 19-30``: the classes of one sample's labels [S], labels[0] at
    ``first_frame``."""
    names = {int(c): c.name.lower() for c in MetaAction}
    runs, start = [], 0
    for k in range(1, labels.shape[0] + 1):
        if k == labels.shape[0] or labels[k] != labels[start]:
            runs.append(f"{names[int(labels[start])]} {first_frame + start}-{first_frame + k - 1}")
            start = k
    return ", ".join(runs)


def ego_verdicts(judgement: Judgement, target: int | None, first_frame: int) -> list[dict[str, Any]]:
    """The judge's verdict on the ego per sample: against ``target`` (performed, reasonable, other maneuver) when
    there is one, and always collision, off-road, feasibility and the labeler's classes of the generated future
    (its first frame ``first_frame``)."""
    verdicts = []
    for r in range(judgement.labels.shape[0]):
        verdict: dict[str, Any] = {}
        if target is not None:
            verdict.update(target=META_ACTION_NAMES[target], performed=bool(judgement.performed[r]),
                           reasonable=bool(judgement.reasonable[r]),
                           other_maneuver=bool(judgement.other_maneuver[r]))
        verdict.update(collision=bool(judgement.collision[r]), offroad=bool(judgement.offroad[r]),
                       feasible=bool(judgement.feasible[r]), labels=label_runs(judgement.labels[r], first_frame))
        verdicts.append(verdict)
    return verdicts


def judge_rollouts(cfg: DictConfig, scene: Scene, arrays: Mapping[str, np.ndarray], target: int | None) -> Judgement:
    """The judge on the ego's samples of rollouts.npz contents (without a target, performed and other_maneuver are
    those of keep lane and mean nothing)."""
    steps, current = arrays["meta_actions"].shape[2], int(arrays["current_index"])
    return judge_scene(scene_upto(scene, current + 1 + steps), arrays["states"], arrays["agent_index"],
                       arrays["simulated"], int(MetaAction.KEEP_LANE) if target is None else target, steps,
                       token_bounds(cfg), OmegaConf.to_container(cfg.labels, resolve=True))


def write_rollout_viewer(cfg: DictConfig, scene: Scene, runs: Mapping[str, Mapping[str, np.ndarray]], out: Path,
                         title: str) -> Path:
    """viewer.html of named rollouts.npz contents (same scene, agents and frames) over ``scene``, with the ego's
    verdict per sample against the meta-action injected on it in any of them."""
    targets = [t for t in map(ego_target, runs.values()) if t is not None]
    target = targets[0] if targets else None
    sets = []
    for name, arrays in runs.items():
        current = int(arrays["current_index"])
        verdicts = ego_verdicts(judge_rollouts(cfg, scene, arrays, target), target, current + 1)
        sets.append(RolloutSet.from_steps(name, arrays["states"], arrays["valid"], arrays["meta_actions"],
                                          arrays["injected_action"] >= 0, current, verdicts))
    return write_viewer(scene, next(iter(runs.values()))["agent_index"], sets, out, title)


def run_generate(cfg: DictConfig) -> GenerateOutput:
    """Generate rollouts of ``cfg.scene`` with ``cfg.ckpt``; write rollouts.npz and rollouts.png to the run dir, with
    ``viewer=true`` also viewer.html (and, with injections, rollouts_sampled.npz: the same run without them)."""
    options = parse_options(cfg)
    configure_speed(cfg.get("speed"))
    sample_path = find_sample(split_cache(cfg, options.split), options.scene, str(cfg.scene))
    sample = load_sample(sample_path)
    scene = load_scene(sample_path, str(sample["scenario_id"]), str(cfg.scene))
    batch = collate_samples([sample])
    warn_other_data(cfg, options.ckpt)
    nets = load_trained(options.ckpt, options.device)
    warn_release_versions(cfg, nets)
    sources = meta_sources(nets, options)
    check_frames(nets, options.num_steps, batch.current_index)
    policy = Policy(nets, step_function(cfg, nets), RolloutConfig(
        num_rollouts=options.num_rollouts, num_steps=options.num_steps, current_index=batch.current_index,
        sampling=options.sampling))
    arrays = generate_arrays(policy, batch, sample, options, nets, sources)
    out = Path(cfg.paths.output_dir)
    npz = out / NPZ_NAME
    write_npz_atomic(npz, arrays)
    title = _title(scene.scenario_id, nets, options)
    png = render_rollouts(scene, arrays["states"], arrays["valid"], arrays["meta_actions"],
                          arrays["injected_action"] >= 0, arrays["agent_index"], batch.current_index,
                          out / PNG_NAME, title)
    log.info("rollouts: %s", npz)
    log.info("picture: %s", png)
    runs, sampled_npz, compare_png = {"sampled": arrays}, None, None
    if options.injections and (options.viewer or options.compare):
        sampled = generate_arrays(policy, batch, sample, dataclasses.replace(options, inject=[], injections=[]), nets,
                                  sources)
        sampled_npz = out / SAMPLED_NPZ_NAME
        write_npz_atomic(sampled_npz, sampled)
        runs = {"injected": arrays, "sampled": sampled}
        log.info("rollouts without the injections: %s", sampled_npz)
    if options.compare and sampled_npz is not None:
        panels = comparison_panels(cfg, scene, runs)
        compare_png = render_rollout_pair(scene, panels, batch.current_index, out / COMPARE_PNG_NAME,
                                          focus=int(arrays["ego_index"]))
        log.info("injected beside the same seeds without: %s (%s)", compare_png, " | ".join(panels))
    elif options.compare:
        log.warning("compare=true draws nothing without an inject: there is no run to compare with")
    viewer = write_rollout_viewer(cfg, scene, runs, out / VIEWER_NAME, title) if options.viewer else None
    if viewer is not None:
        log.info("viewer: %s", viewer)
    return GenerateOutput(npz=npz, png=png, viewer=viewer, sampled_npz=sampled_npz, compare_png=compare_png)


def comparison_panels(cfg: DictConfig, scene: Scene, runs: Mapping[str, Mapping[str, np.ndarray]]
                      ) -> dict[str, Mapping[str, np.ndarray]]:
    """The injected and the plain run keyed by their panel titles: what was injected, and in how many samples the
    judge finds the ego performing the injected class (the first one injected on it) in each run."""
    injected, sampled = runs["injected"], runs["sampled"]
    target = ego_target(injected)
    if target is None:
        return {"injected (not on the ego)": injected, "same seeds, no injection": sampled}
    name, current = META_ACTION_NAMES[target], int(injected["current_index"])
    forced = np.flatnonzero(injected["injected_action"][int(injected["ego_index"])] == target)
    span = f"frames {current + forced[0]}..{current + forced[-1]}"

    def performed(arrays: Mapping[str, np.ndarray]) -> str:
        done = judge_rollouts(cfg, scene, arrays, target).performed
        return f"ego performs {name} in {int(done.sum())}/{done.shape[0]} samples"

    return {f"{name} injected into the ego, {span}: {performed(injected)}": injected,
            f"same seeds, no injection: {performed(sampled)}": sampled}
