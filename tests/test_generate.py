"""`generate.py` as a user runs it: rollouts of a cached scene under injected meta-actions, the picture, errors."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from helpers import run_script
from matplotlib.colors import to_rgb

from arma.data.scene import Scene
from arma.evaluation.generate import scene_file
from arma.labels.meta_action import MetaAction
from arma.preprocess.cache import load_sample, sample_files
from arma.viz.rollouts import META_ACTION_COLORS, meta_action_runs, render_rollouts

pytestmark = pytest.mark.slow

ROLLOUTS, STEPS = 2, 20
CURRENT = 10  # the SUMO scenes' current frame
INJECT_FRAME, INJECT_FRAMES = 12, 5  # generated steps 2..6
LANE_CHANGE = int(MetaAction.LEFT_LANE_CHANGE)


@pytest.fixture(scope="module")
def checkpoints(tiny_checkpoints: dict[str, Path]) -> dict[str, Path]:
    """A foundation and a meta checkpoint staged on it (the session's tiny checkpoints)."""
    return {"foundation": tiny_checkpoints["foundation"], "meta": tiny_checkpoints["meta"]}


def _val_samples(root: Path) -> list[Path]:
    return sample_files(sorted((root / "sumo_tiny" / "val").glob("cache-*"))[0])


def _unsimulated_agent(root: Path) -> tuple[int, int]:
    """(scene index, agent row) of an agent of a val scene that is not valid at the current frame."""
    for index, path in enumerate(_val_samples(root)):
        rows = np.flatnonzero(~load_sample(path)["agent_sim"])
        if rows.size:
            return index, int(rows[0])
    raise AssertionError("no val scene has an agent that is not simulated")


def _generate(root: Path, ckpt: Path, out: Path, *overrides: str, check: bool = True):
    return run_script("generate.py", f"ckpt={ckpt}", "data=sumo_tiny", f"paths.data_dir={root}",
                      f"hydra.run.dir={out}", f"num_rollouts={ROLLOUTS}", f"num_steps={STEPS}", *overrides, check=check)


def _inject(agent: str | int = "ego", frame: int = INJECT_FRAME, action: str = "left_lane_change",
            frames: int = INJECT_FRAMES) -> str:
    return f"inject=[{{agent: {agent}, frame: {frame}, action: {action}, frames: {frames}}}]"


def _error(proc: subprocess.CompletedProcess[str]) -> str:
    """The exception line a failed run ends with (the overrides Hydra echoes above it name every key)."""
    assert proc.returncode != 0
    return proc.stderr.strip().splitlines()[-1]


def _check_png(path: Path) -> np.ndarray:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = mpimg.imread(path)  # [H, W, 4]
    assert image.shape[0] > 300 and image.shape[1] > 300
    assert image[..., :3].std() > 0.05  # not a blank canvas
    return image


def test_meta_checkpoint_holds_the_injection_then_samples_again(sumo_tiny_root: Path, checkpoints: dict[str, Path],
                                                                tmp_path: Path) -> None:
    out = tmp_path / "meta"
    _generate(sumo_tiny_root, checkpoints["meta"], out, "scene=val/0", _inject())
    sample = load_sample(_val_samples(sumo_tiny_root)[0])
    z = np.load(out / "rollouts.npz")
    agents, frames = sample["agent_id"].shape[0], CURRENT + 1 + STEPS
    assert z["states"].shape == (ROLLOUTS, agents, frames, 4) and z["valid"].shape == (ROLLOUTS, agents, frames)
    assert z["tokens"].shape == z["meta_actions"].shape == (ROLLOUTS, agents, STEPS)
    assert str(z["scenario_id"]) == str(sample["scenario_id"])
    np.testing.assert_array_equal(z["agent_index"], sample["agent_index"])
    sim = sample["agent_sim"]
    np.testing.assert_allclose(z["states"][:, sim, :CURRENT + 1], np.broadcast_to(
        sample["recon_state"][sim, :CURRENT + 1], (ROLLOUTS, sim.sum(), CURRENT + 1, 4)))
    assert ((z["tokens"] >= 0) == sim[None, :, None]).all()

    ego, meta = int(z["ego_index"]), z["meta_actions"]  # [R, N, S]
    start = INJECT_FRAME - CURRENT
    window = slice(start, start + INJECT_FRAMES)
    assert (meta[:, ego, window] == LANE_CHANGE).all()
    assert (meta[:, ego, :start] >= 0).all() and (meta[:, ego, window.stop:] >= 0).all()  # sampled around it
    assert (meta[:, ego, window.stop:] != LANE_CHANGE).any()  # handed back to the predictor
    others = np.flatnonzero(sim & (np.arange(agents) != ego))
    assert others.size and (meta[:, others] == -1).all()  # others=foundation: no meta-action
    expected = np.full((agents, STEPS), -1)
    expected[ego, window] = LANE_CHANGE
    np.testing.assert_array_equal(z["injected_action"], expected)
    assert json.loads(str(z["inject"])) == [{"agent": "ego", "frame": INJECT_FRAME, "action": "left_lane_change",
                                             "frames": INJECT_FRAMES}]
    _check_png(out / "rollouts.png")


def test_foundation_checkpoint_generates_without_meta_actions_and_refuses_injection(
        sumo_tiny_root: Path, checkpoints: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "foundation"
    _generate(sumo_tiny_root, checkpoints["foundation"], out, "scene=val/0")
    z = np.load(out / "rollouts.npz")
    assert (z["meta_actions"] == -1).all() and (z["tokens"][:, z["simulated"]] >= 0).all()
    assert str(z["ego_source"]) == str(z["others_source"]) == "foundation"
    _check_png(out / "rollouts.png")
    proc = _generate(sumo_tiny_root, checkpoints["foundation"], tmp_path / "refused", "scene=val/0", _inject(),
                     check=False)
    assert _error(proc).startswith("arma.utils.errors.UserError: inject: ") and "foundation checkpoint" in _error(proc)
    assert not (tmp_path / "refused" / "rollouts.npz").exists()


ERRORS = {
    "unknown action": (lambda scene, row: ("scene=val/0", _inject(action="fly")), "inject[0].action='fly'"),
    "unsimulated agent": (lambda scene, row: (f"scene=val/{scene}", _inject(agent=row)), "inject[0].agent="),
    "frame after the future": (lambda scene, row: ("scene=val/0", _inject(frame=CURRENT + STEPS)),
                               f"inject[0].frame={CURRENT + STEPS}"),
    "scene index": (lambda scene, row: ("scene=val/999",), "scene=val/999"),
    "unknown split": (lambda scene, row: ("scene=nope/0",), "scene=nope/0"),
}


@pytest.mark.parametrize("case", list(ERRORS))
def test_bad_values_fail_naming_the_key(sumo_tiny_root: Path, checkpoints: dict[str, Path], tmp_path: Path,
                                        case: str) -> None:
    overrides, key = ERRORS[case]
    proc = _generate(sumo_tiny_root, checkpoints["meta"], tmp_path / "bad",
                     *overrides(*_unsimulated_agent(sumo_tiny_root)), check=False)
    assert key in _error(proc), proc.stderr[-2000:]
    assert not (tmp_path / "bad" / "rollouts.npz").exists()


def test_runs_split_where_the_meta_action_or_the_injection_changes() -> None:
    xy = np.stack([np.arange(7.0), np.zeros(7)], axis=1)  # [S + 1, 2]
    runs = meta_action_runs(xy, np.array([1, 1, 2, 2, 2, 2]), np.array([0, 0, 0, 1, 1, 0], bool))
    assert [(r.action, r.injected, r.points[:, 0].tolist()) for r in runs] == [
        (1, False, [0, 1, 2]), (2, False, [2, 3]), (2, True, [3, 4, 5]), (2, False, [5, 6])]


def _color_pixels(image: np.ndarray, color: str) -> int:
    return int((np.abs(image[..., :3] - np.asarray(to_rgb(color))).max(axis=-1) < 0.03).sum())


def test_picture_draws_injected_stretches_thick_in_the_meta_action_colour(sumo_tiny_root: Path,
                                                                           tmp_path: Path) -> None:
    path = _val_samples(sumo_tiny_root)[0]
    sample, scene = load_sample(path), Scene.load(scene_file(path))
    agents = sample["agent_id"].shape[0]
    states = np.zeros((1, agents, CURRENT + 1 + STEPS, 4), np.float32)  # [R, N, T, 4]: 2 m per frame along x
    now = scene.agent_state[sample["agent_index"], CURRENT, :2]  # [N, 2]
    states[..., 0] = now[:, :1] + 2.0 * np.arange(-CURRENT, STEPS + 1)
    states[..., 1] = now[:, 1:]
    valid = np.ones(states.shape[:3], bool)
    meta = np.full((1, agents, STEPS), int(MetaAction.KEEP_LANE))
    meta[0, 0, 5:15] = LANE_CHANGE
    injected = np.zeros((agents, STEPS), bool)
    injected[0, 5:15] = True
    counts = {}
    for name, mask in (("sampled", np.zeros_like(injected)), ("injected", injected)):
        png = render_rollouts(scene, states, valid, meta, mask, sample["agent_index"], CURRENT,
                              tmp_path / f"{name}.png")
        counts[name] = _color_pixels(_check_png(png), META_ACTION_COLORS[LANE_CHANGE])
    assert counts["sampled"] > 0 and counts["injected"] > 2 * counts["sampled"]
