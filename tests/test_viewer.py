"""`generate.py ... viewer=true`: the self-contained HTML viewer, its payload against the saved rollouts, and the page
itself in a headless Chromium (skipped, saying why, where no browser or no playwright is installed)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import shutil
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import numpy as np
import pytest
from helpers import ROOT, run_script
from hydra import compose, initialize_config_dir
from matplotlib.colors import to_hex

from arma.evaluation.generate import comparison_panels, load_scene
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction
from arma.preprocess.cache import sample_files
from arma.viz.rollouts import META_ACTION_COLORS, focus_points
from arma.viz.viewer import DECIMALS, PAYLOAD_ID

pytestmark = pytest.mark.slow

ROLLOUTS, STEPS = 2, 20
CURRENT = 10  # the SUMO scenes' current frame
INJECT_FRAME, INJECT_FRAMES = 12, 5  # steps 2..6, which yield frames 13..17
LANE_CHANGE = int(MetaAction.LEFT_LANE_CHANGE)
TOLERANCE = 0.5 * 10 ** -DECIMALS + 1e-6
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
VERDICT_KEYS = ["target", "performed", "reasonable", "other_maneuver", "collision", "offroad", "feasible", "labels"]


def _generate(root: Path, ckpt: Path, out: Path, *overrides: str) -> Path:
    run_script("generate.py", f"ckpt={ckpt}", "data=sumo_tiny", f"paths.data_dir={root}", f"hydra.run.dir={out}",
               f"num_rollouts={ROLLOUTS}", f"num_steps={STEPS}", "scene=val/0", "viewer=true", *overrides)
    return out


def _payload(page: str) -> dict[str, Any]:
    found = re.search(rf'<script type="application/json" id="{PAYLOAD_ID}">(.*?)</script>', page, re.S)
    assert found, "no payload script in the page"
    return json.loads(found.group(1).replace("<\\/", "</"))


@pytest.fixture(scope="module")
def injected_run(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                 tmp_path_factory: pytest.TempPathFactory) -> Path:
    """generate.py viewer=true compare=true with a left lane change injected on the ego (the session's tiny meta
    checkpoint)."""
    inject = (f"inject=[{{agent: ego, frame: {INJECT_FRAME}, action: left_lane_change, "
              f"frames: {INJECT_FRAMES}}}]")
    return _generate(sumo_tiny_root, tiny_checkpoints["meta"], tmp_path_factory.mktemp("viewer"), inject,
                     "compare=true")


def _check_set(view: dict[str, Any], z: np.lib.npyio.NpzFile) -> None:
    """The viewer's rollout set holds the numbers of its rollouts.npz, per frame."""
    states, valid = z["states"], z["valid"]  # [R, N, T, 4], [R, N, T]
    for key, channel in (("x", 0), ("y", 1), ("h", 2)):
        values = np.array(view[key], dtype=object)  # [R, N, T], None where not valid
        assert values.shape == valid.shape
        assert ((values == None) == ~valid).all()  # noqa: E711
        np.testing.assert_allclose(values[valid].astype(float), states[..., channel][valid], atol=TOLERANCE, rtol=0)
    meta = np.asarray(view["meta"])  # [R, N, T]
    assert (meta[..., :CURRENT + 1] == -1).all()
    np.testing.assert_array_equal(meta[..., CURRENT + 1:], z["meta_actions"])
    injected = np.asarray(view["injected"], bool)  # [R, N, T]
    np.testing.assert_array_equal(injected[..., CURRENT + 1:], np.broadcast_to(z["injected_action"] >= 0,
                                                                               injected[..., CURRENT + 1:].shape))
    assert not injected[..., :CURRENT + 1].any()


def _check_verdicts(verdicts: list[dict[str, Any]]) -> None:
    assert len(verdicts) == ROLLOUTS
    for verdict in verdicts:
        assert list(verdict) == VERDICT_KEYS and verdict["target"] == "left_lane_change"
        assert all(isinstance(verdict[k], bool) for k in VERDICT_KEYS[1:-1])
        classes = [run.split(" ")[0] for run in verdict["labels"].split(", ")]
        assert verdict["performed"] == ("left_lane_change" in classes)
        assert verdict["reasonable"] == (verdict["performed"] and verdict["feasible"] and not (
            verdict["collision"] or verdict["offroad"] or verdict["other_maneuver"]))
        spans = re.findall(r"(\d+)-(\d+)", verdict["labels"])  # the labels cover the generated frames, no more
        assert int(spans[0][0]) == CURRENT + 1 and int(spans[-1][1]) == CURRENT + STEPS


def test_viewer_embeds_the_injected_and_the_sampled_rollouts(injected_run: Path) -> None:
    page = (injected_run / "viewer.html").read_text(encoding="utf-8")
    for remote in ("http://", "https://", "//cdn", "<link", "<script src", "<img", "@import", "url("):
        assert remote not in page, f"the viewer references {remote!r}: it must stand alone"
    payload = _payload(page)
    z = np.load(injected_run / "rollouts.npz")
    sampled = np.load(injected_run / "rollouts_sampled.npz")
    agents = z["agent_id"].shape[0]
    assert payload["frames"] == CURRENT + 1 + STEPS and payload["current"] == CURRENT
    assert payload["scenario_id"] == str(z["scenario_id"])
    assert [s["name"] for s in payload["sets"]] == ["injected", "sampled"]
    assert payload["agents"]["id"] == z["agent_id"].tolist() and payload["agents"]["ego"] == int(z["ego_index"])
    assert len(payload["agents"]["size"]) == agents and (np.asarray(payload["agents"]["size"]) > 0).all()
    assert all(len(s["x"]) == ROLLOUTS for s in payload["sets"])
    _check_set(payload["sets"][0], z)
    _check_set(payload["sets"][1], sampled)

    ego = int(z["ego_index"])
    injected = np.asarray(payload["sets"][0]["injected"])  # [R, N, T]
    frames = np.arange(INJECT_FRAME + 1, INJECT_FRAME + 1 + INJECT_FRAMES)
    assert (np.flatnonzero(injected[0, ego]) == frames).all() and injected.sum() == ROLLOUTS * INJECT_FRAMES
    assert (np.asarray(payload["sets"][0]["meta"])[:, ego, frames] == LANE_CHANGE).all()
    assert (sampled["injected_action"] == -1).all() and not np.asarray(payload["sets"][1]["injected"]).any()
    # same seed: the two sets agree until the injection starts
    np.testing.assert_array_equal(z["states"][:, :, :INJECT_FRAME + 1], sampled["states"][:, :, :INJECT_FRAME + 1])
    for s in payload["sets"]:
        _check_verdicts(s["verdicts"])

    colors = [to_hex(META_ACTION_COLORS[c]) for c in range(len(META_ACTION_NAMES))]
    assert payload["meta_colors"] == colors and payload["meta_names"] == list(META_ACTION_NAMES)
    assert colors[LANE_CHANGE] in page
    assert payload["map"]["lane"] and payload["map"]["edge"]
    assert all(len(line) % 2 == 0 and len(line) >= 2 for lines in payload["map"].values() for line in lines)


def test_compare_picture_puts_the_injected_run_beside_the_same_seeds_with_the_judged_counts(
        injected_run: Path) -> None:
    image = mpimg.imread(injected_run / "rollouts_compare.png")  # [H, W, 4]
    assert image.shape[1] > 1.8 * image.shape[0] and image[..., :3].std() > 0.05  # two panels, drawn
    performed = [sum(v["performed"] for v in s["verdicts"]) for s in _payload(
        (injected_run / "viewer.html").read_text(encoding="utf-8"))["sets"]]  # [injected, sampled]
    titles = (f"left_lane_change injected into the ego, frames {INJECT_FRAME}..{INJECT_FRAME + INJECT_FRAMES - 1}: "
              f"ego performs left_lane_change in {performed[0]}/{ROLLOUTS} samples | same seeds, no injection: "
              f"ego performs left_lane_change in {performed[1]}/{ROLLOUTS} samples")
    assert f"rollouts_compare.png ({titles})" in (injected_run / "generate.log").read_text(encoding="utf-8")


def test_compare_frames_the_ego_s_samples_of_both_runs(injected_run: Path) -> None:
    runs = {name: np.load(injected_run / f) for name, f in (("injected", "rollouts.npz"),
                                                            ("sampled", "rollouts_sampled.npz"))}
    ego = int(runs["injected"]["ego_index"])
    points = focus_points(runs, ego, CURRENT)  # [M, 2]
    assert points.shape == (2 * ROLLOUTS * (STEPS + 1), 2)  # the ego's alone, valid over the whole rollout
    for arrays in runs.values():
        future = arrays["states"][:, ego, CURRENT:, :2].reshape(-1, 2)
        assert {tuple(p) for p in future} <= {tuple(p) for p in points}


def test_compare_titles_count_each_panel_on_its_own_run(sumo_tiny_root: Path, injected_run: Path) -> None:
    """Each title counts the samples of the run drawn under it: here the plain run keeps its first sample only."""
    injected = dict(np.load(injected_run / "rollouts.npz"))
    plain = {k: v[:1] if k in ("states", "valid", "tokens", "meta_actions") else v
             for k, v in np.load(injected_run / "rollouts_sampled.npz").items()}
    verdicts = [s["verdicts"] for s in _payload((injected_run / "viewer.html").read_text(encoding="utf-8"))["sets"]]
    sample_path = sample_files(sorted((sumo_tiny_root / "sumo_tiny" / "val").glob("cache-*"))[0])[0]
    scene = load_scene(sample_path, str(injected["scenario_id"]), "val/0")
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("generate", overrides=["data=sumo_tiny", f"paths.data_dir={sumo_tiny_root}", "ckpt=none"])
    titles = list(comparison_panels(cfg, scene, {"injected": injected, "sampled": plain}))
    assert titles[0].endswith(f": ego performs left_lane_change in {sum(v['performed'] for v in verdicts[0])}/"
                              f"{ROLLOUTS} samples")
    first = int(verdicts[1][0]["performed"])
    assert titles[1] == f"same seeds, no injection: ego performs left_lane_change in {first}/1 samples"


def test_compare_without_an_injection_draws_no_pair(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                                    tmp_path: Path) -> None:
    out = tmp_path / "plain"
    run_script("generate.py", f"ckpt={tiny_checkpoints['meta']}", "data=sumo_tiny", f"paths.data_dir={sumo_tiny_root}",
               f"hydra.run.dir={out}", f"num_rollouts={ROLLOUTS}", f"num_steps={STEPS}", "scene=val/0", "compare=true")
    assert (out / "rollouts.png").is_file() and not (out / "rollouts_compare.png").exists()
    assert "compare=true draws nothing without an inject" in (out / "generate.log").read_text(encoding="utf-8")


def test_viewer_of_a_foundation_run_has_one_set_and_verdicts_without_target(
        sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path], tmp_path: Path) -> None:
    out = _generate(sumo_tiny_root, tiny_checkpoints["foundation"], tmp_path / "foundation")
    assert not (out / "rollouts_sampled.npz").exists()
    payload = _payload((out / "viewer.html").read_text(encoding="utf-8"))
    assert [s["name"] for s in payload["sets"]] == ["sampled"]
    _check_set(payload["sets"][0], np.load(out / "rollouts.npz"))
    verdicts = payload["sets"][0]["verdicts"]
    assert len(verdicts) == ROLLOUTS and all(list(v) == VERDICT_KEYS[4:] for v in verdicts)


def _browser() -> str:
    """The system Chromium for playwright, or a skip saying what is missing and how to install it."""
    if importlib.util.find_spec("playwright") is None:
        pytest.skip("playwright is not installed: pip install -e '.[test]' (it drives the system Chromium; no "
                    "`playwright install` needed)")
    for name in BROWSERS:
        if shutil.which(name):
            return str(shutil.which(name))
    pytest.skip(f"no Chromium executable on PATH (looked for {', '.join(BROWSERS)}): apt-get install -y chromium")


def test_viewer_page_redraws_when_the_slider_moves_and_plays(injected_run: Path) -> None:
    executable = _browser()
    from playwright.sync_api import sync_playwright

    def drawn() -> list[str]:  # a hash of each canvas's pixels
        urls = page.eval_on_selector_all("canvas", "cs => cs.map(c => c.toDataURL())")
        return [hashlib.sha256(url.encode()).hexdigest() for url in urls]

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable)
        try:
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto((injected_run / "viewer.html").resolve().as_uri())
            label = page.locator("#frame")
            assert label.text_content().startswith(f"frame 0 / {CURRENT + STEPS} ")
            start = drawn()
            assert len(start) == 2
            page.locator("#slider").fill(str(CURRENT + 8))
            assert label.text_content().startswith(f"frame {CURRENT + 8} / {CURRENT + STEPS} ")
            moved = drawn()
            assert all(a != b for a, b in zip(start, moved, strict=True))
            assert "sample 0" in page.locator("#verdict-0").text_content()

            page.locator("#sample").select_option("1")
            assert "sample 1" in page.locator("#verdict-0").text_content()
            page.locator("#slider").fill(str(CURRENT + STEPS))
            last_1 = drawn()
            page.locator("#sample").select_option("0")
            assert drawn() != last_1  # the two samples end in different places

            page.locator("#slider").fill("0")
            play = page.locator("#play")
            play.click()
            assert play.text_content() == "pause"
            page.wait_for_function("Number(document.getElementById('slider').value) >= 3", timeout=10_000)
            play.click()
            assert play.text_content() == "play"
            paused = int(page.locator("#slider").input_value())
            assert paused >= 3 and label.text_content().startswith(f"frame {paused} / {CURRENT + STEPS} ")
            assert drawn() != start
            page.wait_for_timeout(400)
            assert int(page.locator("#slider").input_value()) == paused
            assert errors == []
        finally:
            browser.close()
