"""The figure notebooks (notebooks/fig*.ipynb) run as a user runs them, on the session's tiny dataset and tiny
checkpoints laid out as the make-paper chain lays its runs: the PNGs are written, and the data behind each figure
is checked inside the executed kernel. Plus: missing checkpoints are shown as missing, and notebooks in git carry
no outputs."""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import nbformat
import numpy as np
import pytest
import torch
from nbclient import NotebookClient
from nbformat.v4 import new_code_cell

from arma.data.scene import Scene
from arma.evaluation.figure_rollouts import SUMO_MANEUVERS, Artefacts, decision_following, rollout_scene
from arma.evaluation.generate import scene_file
from arma.labels.meta_action import MetaAction
from arma.models.checkpoint import load_trained
from arma.preprocess.cache import load_sample, sample_files
from arma.training.collate import collate_samples
from arma.viz.figure_data import MODEL_KINDS, Case, DecisionPanel, Missing, SceneRollouts
from arma.viz.figures import plot_closed_loop, plot_decision_following, plot_intent

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
STEPS, INJECT_FRAMES = 12, 3  # short rollouts for the tests; the notebooks' defaults are 80 and 1
PARAMETERS = f"NUM_STEPS = {STEPS}\nINJECT_FRAMES = {INJECT_FRAMES}\n"
SNAPSHOTS = (0, STEPS - 1)  # Figs. 7-10: two BEV rows instead of four
LLC, TL = int(MetaAction.LEFT_LANE_CHANGE), int(MetaAction.TURN_LEFT)
REGRESSION_STEPS = 80  # model.future_frames of the session's tiny regression checkpoint
MIN_PNG_BYTES = 20_000


@pytest.fixture(scope="module")
def runs(tiny_checkpoints: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny runs as ``<runs>/<kind>-s0/checkpoints/last.ckpt`` (the notebooks' default layout)."""
    runs = tmp_path_factory.mktemp("paper_runs")
    for kind, ckpt in tiny_checkpoints.items():
        (runs / f"{kind}-s0").symlink_to(ckpt.parents[1], target_is_directory=True)
    return runs


@pytest.fixture
def fig_dir(monkeypatch: pytest.MonkeyPatch, sumo_tiny_root: Path, runs: Path, tmp_path: Path) -> Path:
    """The notebooks' environment: tiny runs and data; returns where the figures go."""
    monkeypatch.setenv("ARMA_RUNS", str(runs))
    monkeypatch.setenv("ARMA_DATA_DIR", str(sumo_tiny_root))
    monkeypatch.setenv("ARMA_DATA", "sumo_tiny")
    monkeypatch.setenv("ARMA_FIG_DIR", str(tmp_path / "figures"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # tiny models on shared cores: one thread runs them several times faster
    for key in ("ARMA_SCENE", *(f"ARMA_CKPT_{kind.upper()}" for kind in MODEL_KINDS)):
        monkeypatch.delenv(key, raising=False)
    return tmp_path / "figures"


def execute(name: str, probe: str, parameters: str = "") -> Any:
    """Run notebook ``name`` with the test parameters (and ``parameters``) injected after its parameters cell and
    ``probe`` appended as a last cell; returns the JSON the probe prints."""
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    index = next(i for i, cell in enumerate(nb.cells) if "parameters" in cell.metadata.get("tags", []))
    nb.cells.insert(index + 1, new_code_cell(PARAMETERS + parameters))
    nb.cells.append(new_code_cell("import json\n\nimport numpy as np\n\n" + probe))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    return json.loads("".join(out.get("text", "") for out in nb.cells[-1].outputs if out.get("name") == "stdout"))


def check_png(path: Path) -> None:
    assert path.is_file(), f"{path} was not written"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > MIN_PNG_BYTES
    image = mpimg.imread(path)  # [H, W, 4]
    assert image.shape[0] > 400 and image.shape[1] > 400 and image[..., :3].std() > 0.05


def val_scenes(root: Path) -> list[Scene]:
    """The sumo_tiny val scenes in cache order."""
    return [Scene.load(scene_file(p)) for p in sample_files(sorted((root / "sumo_tiny" / "val").glob("cache-*"))[0])]


def expected_scene(scenes: list[Scene], action: str) -> str:
    """The scenario id a figure should pick on sumo_tiny (no decision list): the first val scene whose SUMO
    maneuver performs ``action``, else the first val scene."""
    first = {str(s.extras["sumo_ego_maneuver"]): s.scenario_id for s in reversed(scenes)}
    return first.get(SUMO_MANEUVERS[action], scenes[0].scenario_id)


FIG3_PROBE = """print(json.dumps({kind: {
    "title": getattr(p, "title", None),
    "futures": p.rollouts.ego_future().tolist() if hasattr(p, "rollouts") else None,
    "performed": p.performed.tolist() if hasattr(p, "rollouts") else None,
    "meta": p.rollouts.arrays["meta_actions"][:, p.rollouts.ego].tolist() if hasattr(p, "rollouts") else None,
    "injected": p.rollouts.arrays["injected_action"][p.rollouts.ego].tolist() if hasattr(p, "rollouts") else None,
    "stage": str(p.rollouts.arrays["stage"]) if hasattr(p, "rollouts") else None,
    "ckpt": str(p.rollouts.arrays["ckpt"]) if hasattr(p, "rollouts") else None,
} for kind, p in panels.items()} | {"scene": panels["meta"].rollouts.scene.scenario_id, "png": str(fig3)}))"""


def test_fig3_ten_ego_futures_per_model_kind_under_the_injected_lane_change(fig_dir: Path, runs: Path,
                                                                           sumo_tiny_root: Path) -> None:
    got = execute("fig3_decision_following", FIG3_PROBE)
    check_png(fig_dir / "fig3_decision_following.png")
    assert got.pop("png") == str(fig_dir / "fig3_decision_following.png")
    assert got.pop("scene") == expected_scene(val_scenes(sumo_tiny_root), "left_lane_change")
    assert list(got) == ["regression", "long_interval", "meta", "foundation"]
    for kind, panel in got.items():
        steps = REGRESSION_STEPS if kind == "regression" else STEPS
        futures = np.asarray(panel["futures"])  # [R, S + 1, 4]
        assert futures.shape == (10, steps + 1, 4) and np.isfinite(futures).all(), kind
        assert np.allclose(futures[:, 0], futures[0, 0]), kind  # every sample starts at the ego's current state
        assert futures[:, -1, :2].std(axis=0).max() > 1e-3, kind  # ten different samples
        assert panel["stage"] == kind and Path(panel["ckpt"]) == runs / f"{kind}-s0" / "checkpoints" / "last.ckpt"
        assert len(panel["performed"]) == 10 and all(isinstance(v, bool) for v in panel["performed"])
        meta, injected = np.asarray(panel["meta"]), np.asarray(panel["injected"])  # [R, S], [S]
        if kind == "foundation":
            assert (meta == -1).all() and (injected == -1).all()
        elif kind == "meta":
            np.testing.assert_array_equal(injected, [LLC] * INJECT_FRAMES + [-1] * (steps - INJECT_FRAMES))
            assert (meta[:, :INJECT_FRAMES] == LLC).all() and (meta >= 0).all()
        else:  # long-interval kinds hold the injected command over the whole future
            assert (injected == LLC).all() and (meta == LLC).all(), kind


FIG5_PROBE = """print(json.dumps([{
    "title": case.title, "scene": case.scene, "scenario_id": r.scene.scenario_id,
    "meta": r.arrays["meta_actions"][0, r.ego].tolist(), "injected": r.arrays["injected_action"][r.ego].tolist(),
    "xy": r.arrays["states"][0, r.ego, :, :2].tolist(), "stage": str(r.arrays["stage"]),
} for case, r in rollouts]))"""


def test_fig5_closed_loop_cases_sampled_and_injected(fig_dir: Path, sumo_tiny_root: Path) -> None:
    got = execute("fig5_closed_loop_meta_actions", FIG5_PROBE)
    check_png(fig_dir / "fig5_closed_loop_meta_actions.png")
    scenes = val_scenes(sumo_tiny_root)
    maneuvers = {str(s.extras["sumo_ego_maneuver"]) for s in scenes}
    assert {"keep_lane", "turn_left", "u_turn"} <= maneuvers  # so three panels pick by the SUMO maneuver
    assert len(got) == 4
    for case, action in zip(got, ("keep_lane", "left_lane_change", "turn_left", "left_u_turn"), strict=True):
        assert case["scenario_id"] == expected_scene(scenes, action)
        assert case["stage"] == "meta"
        assert np.asarray(case["xy"]).shape == (11 + STEPS, 2)
        meta, injected = np.asarray(case["meta"]), np.asarray(case["injected"])  # [S], [S]
        assert meta.shape == injected.shape == (STEPS,) and (meta >= 0).all()
        if action in ("left_lane_change", "turn_left"):
            code = LLC if action == "left_lane_change" else TL
            np.testing.assert_array_equal(injected, [code] * INJECT_FRAMES + [-1] * (STEPS - INJECT_FRAMES))
            assert (meta[:INJECT_FRAMES] == code).all()
        else:
            assert (injected == -1).all()


FIG7_PROBE = """traces = {name: intent_trace(r, k) for name, (r, k, _) in FIGURES.items()}
print(json.dumps({name: {
    "meta_probs": t.meta_probs.tolist(), "acc_probs": t.acc_probs.tolist(), "yaw_probs": t.yaw_probs.tolist(),
    "meta_actions": t.meta_actions.tolist(), "injected": t.injected.tolist(), "frames": t.frames.tolist(),
    "n_bins": [t.acc_bins.size, t.yaw_bins.size], "png": str(pngs[name]),
} for name, t in traces.items()}))"""


def test_fig7_per_frame_probabilities_beside_the_bev(fig_dir: Path) -> None:
    got = execute("fig7_intent_distributions", "from arma.viz.figure_data import intent_trace\n\n" + FIG7_PROBE,
                  f"SNAPSHOTS = {list(SNAPSHOTS)}\n")
    assert list(got) == ["fig7_sampled", "fig8_left_lane_change_injected", "fig9_uturn_rollout0",
                         "fig10_uturn_rollout1"]
    for name, trace in got.items():
        check_png(fig_dir / f"{name}.png")
        assert trace["png"] == str(fig_dir / f"{name}.png")
        np.testing.assert_array_equal(trace["frames"], np.arange(10, 10 + STEPS))
        for key, width in (("meta_probs", 8), ("acc_probs", trace["n_bins"][0]), ("yaw_probs", trace["n_bins"][1])):
            probs = np.asarray(trace[key])
            assert probs.shape == (STEPS, width) and (probs >= 0).all(), (name, key)
            np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-9, err_msg=f"{name} {key}")
        meta, injected = np.asarray(trace["meta_actions"]), np.asarray(trace["injected"])
        assert (meta >= 0).all()
        if name == "fig8_left_lane_change_injected":
            assert injected[:INJECT_FRAMES].all() and not injected[INJECT_FRAMES:].any()
            assert (meta[:INJECT_FRAMES] == LLC).all()
        else:
            assert not injected.any()
    rollout0, rollout1 = got["fig9_uturn_rollout0"], got["fig10_uturn_rollout1"]
    assert rollout0["meta_probs"][0] == rollout1["meta_probs"][0]  # one scene: the same first step
    assert rollout0["meta_probs"] != rollout1["meta_probs"]  # two samples of it


def test_kept_logits_are_the_teacher_forced_ones_of_each_generated_frame(sumo_tiny_root: Path,
                                                                           tiny_checkpoints: dict[str, Path]) -> None:
    """The model is causal, so one teacher-forced pass over a generated rollout (its states and the meta-actions
    in force) gives, frame by frame, the meta-action and token logits the rollout kept: the probabilities a figure
    draws at a step are the ones that step was sampled from."""
    art = Artefacts.from_env({"ARMA_DATA_DIR": str(sumo_tiny_root), "ARMA_DATA": "sumo_tiny"})
    ckpt = tiny_checkpoints["meta"]
    r = rollout_scene(art.config(), "meta", ckpt, "val/1", "left_lane_change", INJECT_FRAMES, 2, STEPS)
    assert isinstance(r, SceneRollouts) and r.meta_logits is not None and r.token_logits is not None
    batch = collate_samples([load_sample(sample_files(sorted((sumo_tiny_root / "sumo_tiny" / "val").glob(
        "cache-*"))[0])[1])])
    t, ego, frames = batch.current_index, r.ego, batch.current_index + 1 + STEPS
    inputs = dataclasses.replace(batch.inputs.head_frames(frames).repeat_scenes(2),
                                 agent_state=torch.from_numpy(r.arrays["states"]),
                                 agent_valid=torch.from_numpy(r.arrays["valid"]))  # [R, N, T, ...]
    meta = torch.full(inputs.agent_valid.shape, -1, dtype=torch.long)  # [R, N, T]: c_t in force
    meta[:, ego, :t] = batch.meta_action[0, ego, :t]  # the ego's logged history, as the rollout starts from
    meta[:, :, t:t + STEPS] = torch.from_numpy(r.arrays["meta_actions"])
    nets = load_trained(ckpt)
    assert nets.foundation is not None and nets.predictor is not None and nets.injector is not None
    with torch.inference_mode():
        env = nets.foundation.encode_frames(inputs, 0, frames)  # [R, N, T, D]
        keys = inputs.agent_keys()
        meta_logits = nets.predictor(env, meta, keys)[:, ego, t:t + STEPS]  # [R, S, d_c]
        token_logits = nets.foundation.decode_history(env, nets.injector(meta), keys)[:, ego, t:t + STEPS]
    np.testing.assert_allclose(r.meta_logits[:, ego], meta_logits.numpy(), atol=1e-4)
    np.testing.assert_allclose(r.token_logits[:, ego], token_logits.numpy(), atol=1e-4)
    assert np.abs(np.diff(r.meta_logits[0, ego], axis=0)).max() > 1e-3  # the logits change from step to step


def test_missing_checkpoints_are_shown_as_missing(sumo_tiny_root: Path, runs: Path, tmp_path: Path) -> None:
    partial = tmp_path / "runs"
    partial.mkdir()
    (partial / "regression-s0").symlink_to(runs / "regression-s0", target_is_directory=True)
    art = Artefacts.from_env({"ARMA_RUNS": str(partial), "ARMA_DATA_DIR": str(sumo_tiny_root),
                              "ARMA_DATA": "sumo_tiny"})
    panels = decision_following(art, "val/0", num_rollouts=2, kinds=("regression", "long_interval"))
    assert isinstance(panels["regression"], DecisionPanel)
    absent = partial / "long_interval-s0" / "checkpoints" / "last.ckpt"
    assert panels["long_interval"] == Missing("long_interval", absent)
    titles = [ax.get_title() for ax in plot_decision_following(panels).axes]
    assert titles[0].startswith("(a) Reg + LI: ") and "/2 follow left lane change" in titles[0]
    assert titles[1] == f"(b) AR + LI: missing checkpoint\n{absent}"
    assert "missing checkpoint" in plot_decision_following({"meta": Missing("meta", absent)}).axes[0].get_title()
    cases = [(Case("sampled", "val/0", None), Missing("meta", absent))]
    assert "missing checkpoint" in plot_closed_loop(cases).axes[0].get_title()
    assert "missing checkpoint" in plot_intent(Missing("meta", absent), title="Fig. 7").axes[0].get_title()


def test_notebooks_in_git_carry_no_outputs() -> None:
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", "*.ipynb"],
                            cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    assert {"notebooks/explore_scene.ipynb", "notebooks/fig3_decision_following.ipynb",
            "notebooks/fig5_closed_loop_meta_actions.ipynb", "notebooks/fig7_intent_distributions.ipynb"} <= set(listed)
    for name in listed:
        nb = nbformat.read(ROOT / name, as_version=4)
        nbformat.validate(nb)
        for i, cell in enumerate(nb.cells):
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None, f"{name} cell {i} has outputs"


def test_figures_default_to_the_released_models(tmp_path: Path) -> None:
    """Without ARMA_RUNS a figure reads release/<kind>.ckpt where it is released, else the make-paper run; with
    ARMA_RUNS the runs there; ARMA_CKPT_<KIND> wins over both."""
    (tmp_path / "release").mkdir()
    (tmp_path / "release" / "meta.ckpt").write_bytes(b"")
    art = Artefacts.from_env({}, root=tmp_path)
    assert art.checkpoints["meta"] == tmp_path / "release" / "meta.ckpt"
    assert art.checkpoints["regression"] == tmp_path / "outputs/paper/cpu/train/regression-s0/checkpoints/last.ckpt"
    runs = Artefacts.from_env({"ARMA_RUNS": "runs"}, root=tmp_path)
    assert runs.checkpoints["meta"] == tmp_path / "runs" / "meta-s0" / "checkpoints" / "last.ckpt"
    one = Artefacts.from_env({"ARMA_CKPT_META": "x.ckpt"}, root=tmp_path)
    assert one.checkpoints["meta"] == tmp_path / "x.ckpt"
