"""Release models: a finished run becomes a weights-only checkpoint and a model card that every loader accepts;
names, truncated files and data-version mismatches are reported naming the file."""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from arma.evaluation.generate import warn_release_versions
from arma.models.checkpoint import RELEASE_KEY, CheckpointError, load_trained
from arma.preprocess.versions import data_versions, version_mismatch
from arma.training.release import release_run
from tests.helpers import ROOT

pytestmark = pytest.mark.slow


def _release(ckpt: Path, out: Path, name: str = "foundation") -> tuple[Path, Path]:
    return release_run(ckpt.parent.parent, name, out, "python train.py experiment=tiny")


def test_a_run_becomes_a_weights_only_checkpoint_with_its_card(tiny_checkpoints: dict[str, Path],
                                                             tmp_path: Path) -> None:
    run_ckpt = tiny_checkpoints["meta"]
    ckpt, card_path = _release(run_ckpt, tmp_path / "release", "meta")
    saved = torch.load(ckpt, map_location="cpu", weights_only=False)
    assert set(saved) == {"state_dict", "hyper_parameters", RELEASE_KEY}  # no optimizer, no loop state
    assert ckpt.stat().st_size < run_ckpt.stat().st_size
    original, released = load_trained(run_ckpt), load_trained(ckpt)
    assert released.stage == "meta" and released.trained_on == saved[RELEASE_KEY]
    for name in ("foundation", "predictor", "injector"):
        a, b = getattr(original, name).state_dict(), getattr(released, name).state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a)
    card = json.loads(card_path.read_text())
    run = run_ckpt.parent.parent
    metrics = json.loads((run / "metrics.json").read_text())
    assert card["sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest() and card["bytes"] == ckpt.stat().st_size
    assert card["steps"] == metrics["global_step"] > 0
    batch = OmegaConf.load(run / "config_resolved.yaml").loader.batch_size
    assert card["samples_seen"] == metrics["global_step"] * batch
    assert card["trained_on"] == data_versions(OmegaConf.load(run / "config_resolved.yaml"))
    assert card["trained_on"]["data"] == "sumo_tiny" and card["stage"] == "meta"
    assert card["fit_seconds"] > 0 and card["machine"]["cores"] >= 1 and card["reproduce"].startswith("python")
    assert all(k.startswith("val/") for k in card["val"]) and card["val"]


def test_a_card_counts_the_steps_of_its_weights_and_notes_a_run_that_went_on(tiny_checkpoints: dict[str, Path],
                                                                            tmp_path: Path) -> None:
    """A last.ckpt short of the run's end (metrics.json) is what the card describes: its steps, and a note."""
    run = tmp_path / "run"
    shutil.copytree(tiny_checkpoints["foundation"].parent.parent, run)
    state = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    ended = json.loads((run / "metrics.json").read_text())["global_step"]
    state["global_step"] = ended - 1
    torch.save(state, run / "checkpoints" / "last.ckpt")
    card = json.loads(release_run(run, "foundation", tmp_path / "release", "python train.py")[1].read_text())
    assert card["steps"] == ended - 1
    assert card["notes"] == [f"The run ended at step {ended}, its last.ckpt (these weights) at step {ended - 1}: the "
                             f"val metrics are the run's last validation, at step {ended}, and the fit seconds those "
                             "of the whole run."]


def test_release_names_and_unreadable_files(tiny_checkpoints: dict[str, Path], tmp_path: Path) -> None:
    release = tmp_path / "release"
    ckpt, _ = _release(tiny_checkpoints["foundation"], release)
    assert load_trained(release / "foundation").path == ckpt  # ckpt=release/<name> without the suffix
    with pytest.raises(CheckpointError, match=r"release/metta: no such checkpoint; .* holds: foundation"):
        load_trained(release / "metta")
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=r"truncated.ckpt: not a readable checkpoint"):
        load_trained(truncated)
    text = tmp_path / "notes.ckpt"
    torch.save({"weights": 1}, text)
    with pytest.raises(CheckpointError, match=r"notes.ckpt: not a checkpoint of arma's train.py"):
        load_trained(text)


def test_loading_on_other_data_warns_naming_both_versions(tiny_checkpoints: dict[str, Path], tmp_path: Path,
                                                          caplog: pytest.LogCaptureFixture) -> None:
    ckpt, _ = _release(tiny_checkpoints["foundation"], tmp_path / "release")
    nets = load_trained(ckpt)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        same = compose("generate", overrides=["data=sumo_tiny"])
        other = compose("generate", overrides=["data=sumo_tiny", "labels.min_duration_frames=7"])
    trained = nets.trained_on
    assert version_mismatch(trained, data_versions(same)) == []
    with caplog.at_level(logging.WARNING):
        differ = warn_release_versions(other, nets)
    assert len(differ) == 1 and differ[0].startswith("cache_key: trained on ")
    assert trained["cache_key"] in caplog.text and data_versions(other)["cache_key"] in caplog.text


def test_the_learning_curve_of_a_resumed_run_keeps_every_session(tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("snapshot", ROOT / "scripts" / "snapshot_release_run.py")
    snapshot = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(snapshot)
    old, new = tmp_path / "old.csv", tmp_path / "new.csv"
    old.write_text("step,train/loss,val/loss\n24,3.0,\n249,,1.76\n")
    new.write_text("step,train/loss,val/loss\n249,,1.75\n274,1.5,\n")  # the resumed session re-logged step 249
    rows = snapshot.merged_rows(old, new)
    assert [(r["step"], r.get("val/loss"), r.get("train/loss")) for r in rows] == [
        ("24", None, "3.0"), ("249", "1.75", None), ("274", None, "1.5")]


def test_the_release_curve_extrapolates_a_log_linear_rise_and_draws_it(tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("curve", ROOT / "scripts" / "release_curve.py")
    curve = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(curve)
    steps = [249, 499, 999, 1999]
    csv_path = tmp_path / "run-metrics.csv"
    csv_path.write_text("step,time/elapsed_s,train/loss,val/token_acc\n24,,3.0,\n" + "".join(
        f"{s},{s * 2.0},,{0.4 + 0.02 * np.log(s)}\n" for s in steps))
    got, values, elapsed = curve.read_curve(csv_path, "val/token_acc")
    assert got.tolist() == steps and elapsed.tolist() == [s * 2.0 for s in steps]  # the train-only row left out
    a, b = curve.log_fit(got, values, 5)
    assert a == pytest.approx(0.4) and b == pytest.approx(0.02)
    assert curve.log_fit(np.array([0, *got]), np.array([0.0, *values]), 5) == pytest.approx((a, b))  # step 0 left out
    assert curve.log_fit(np.array([0, 1500, 2975]), np.array([0.0, 0.1, 0.2]), 5) is None  # two points past 0
    lines = curve.draw(tmp_path / "c.png", [csv_path], ["val/token_acc"], {"val/token_acc": 0.6}, 8000, 2, 5)
    assert (tmp_path / "c.png").stat().st_size > 0
    assert f"{0.4 + 0.02 * np.log(8000):.4f}" in lines[1] and "2.22 core-hours" in lines[0]  # 3998 s × 2 cores
    with pytest.raises(SystemExit, match="no row logs 'val/x'"):
        curve.read_curve(csv_path, "val/x")


def test_a_release_foundation_starts_a_staged_run_and_a_wrong_size_lists_the_keys(
        sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path], tmp_path: Path) -> None:
    from tests.helpers import run_script

    ckpt, _ = _release(tiny_checkpoints["foundation"], tmp_path / "release")
    args = ("experiment=tiny", f"paths.data_dir={sumo_tiny_root}", "stage=meta", f"foundation_ckpt={ckpt}",
            "trainer.limit_train_batches=1", "trainer.limit_val_batches=1", "loader.limit_scenes.val=2")
    run_script("train.py", *args, f"hydra.run.dir={tmp_path / 'meta'}")
    assert json.loads((tmp_path / "meta" / "metrics.json").read_text())["init_checkpoint"] == str(ckpt)
    proc = run_script("train.py", *args, "model.d_model=32", f"hydra.run.dir={tmp_path / 'big'}", check=False)
    assert proc.returncode != 0 and str(ckpt) in proc.stderr and "shape mismatch foundation." in proc.stderr


def test_closed_loop_points_become_a_curve_with_the_run_s_core_hours(tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("points", ROOT / "scripts" / "closed_loop_points.py")
    points = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(points)
    folder = tmp_path / "closed_loop"
    folder.mkdir()
    for step, rate in ((1000, 0.4), (250, 0.5)):
        (folder / f"run-step{step:05d}.json").write_text(json.dumps(
            {"step": step, "metrics": {"collision_rate": rate, "eval_scenes_this_run": 40, "flag": True}}))
    (folder / "log.json").write_text(json.dumps({"step": None, "metrics": {"collision_rate": 0.0}}))
    (folder / "other-step00250.json").write_text(json.dumps({"step": 250, "metrics": {"collision_rate": 1.0}}))
    metrics_csv = tmp_path / "run-metrics.csv"
    metrics_csv.write_text("step,time/elapsed_s,val/loss\n24,,\n500,1000.0,1.5\n1500,3000.0,1.4\n")  # 2 s a step
    out = tmp_path / "run-closed_loop.csv"
    assert points.points_csv(folder, "run", metrics_csv, out) == 2
    assert out.read_text().splitlines() == ["step,time/elapsed_s,collision_rate,eval_scenes_this_run",
                                            "250,500.0,0.5,40.0", "1000,2000.0,0.4,40.0"]
    spec = importlib.util.spec_from_file_location("curve", ROOT / "scripts" / "release_curve.py")
    curve = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(curve)
    steps, values, elapsed = curve.read_curve(out, "collision_rate")
    assert steps.tolist() == [250, 1000] and values.tolist() == [0.5, 0.4] and elapsed.tolist() == [500.0, 2000.0]
    with pytest.raises(SystemExit, match="no missing-step<N>.json"):
        points.points_csv(folder, "missing", metrics_csv, out)
    run = tmp_path / "eval"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({"collision_rate": 0.3}))
    (run / "eval_identity.json").write_text(json.dumps({"data": "sumo", "stage": "foundation"}))
    from arma.data.sumo.map_build import MAP_VERSION

    record = json.loads(points.add_point(folder, "run", 1500, run).read_text())
    assert record["map_version"] == MAP_VERSION and record["eval_identity"]["stage"] == "foundation"
    assert [p[0] for p in points.read_points(folder, "run")] == [250, 1000, 1500]


def _render_cards():  # noqa: ANN202
    import importlib.util

    spec = importlib.util.spec_from_file_location("render_cards", ROOT / "scripts" / "render_cards.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_card_judges_its_gates_on_real_evaluations(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                                       decision_list: Path, tmp_path: Path) -> None:
    import importlib.util

    from arma.training.release_gates import GATES, judge_gates
    from tests.helpers import run_script

    spec = importlib.util.spec_from_file_location("make_release", ROOT / "scripts" / "make_release.py")
    make_release = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_release)
    runs = {}
    for row, ckpt, extra in (("decision", tiny_checkpoints["foundation"], ()), ("log", "log", ()),
                             ("hold", tiny_checkpoints["meta"], ("eval.protocol=hold",))):
        out = tmp_path / "eval" / row
        run_script("evaluate.py", "data=sumo_tiny", f"paths.data_dir={sumo_tiny_root}", "eval=decision",
                   f"ckpt={ckpt}", f"eval.list={decision_list}", "eval.num_rollouts=1",
                   "eval.inject_counterfactuals=false", *extra, f"hydra.run.dir={out}")
        runs[row] = out.rename(out.with_name(f"{row}=x"))  # a multirun folder name holds '=' 
    rows = dict(make_release.benchmark_row(f"{row}={runs[row] / 'metrics.json'}") for row in ("decision", "log"))
    assert make_release.benchmark_row(str(runs["log"] / "metrics.json"))[0] == "log=x"  # the folder's name
    _, card_path = release_run(tiny_checkpoints["foundation"].parent.parent, "foundation", tmp_path / "release",
                               "python train.py experiment=tiny", rows)
    card = json.loads(card_path.read_text())
    gates = {g["gate"]: g for g in card["gates"]}
    assert set(gates) == {"val val/token_acc >= 0.55", "decision collision_rate <= 0.1",
                          "decision offroad_rate <= log's + 0.05"}
    ours, log = rows["decision"]["metrics"], rows["log"]["metrics"]
    offroad = gates["decision offroad_rate <= log's + 0.05"]
    assert offroad["value"] == ours["offroad_rate"] and offroad["bound"] == pytest.approx(log["offroad_rate"] + 0.05)
    assert offroad["met"] == (ours["offroad_rate"] <= log["offroad_rate"] + 0.05)
    assert gates["val val/token_acc >= 0.55"]["value"] == card["val"]["val/token_acc"]
    assert card["gates_met"] == all(g["met"] for g in card["gates"])
    section = "\n".join(_render_cards().render_card(card))  # the docs page shows the card's own figures
    assert card["sha256"] in section and f"| {offroad['gate']} | {offroad['value']:.4g} |" in section
    assert f"| collision_rate | {ours['collision_rate']:.4g} |" in section and "Row `log`:" in section
    held = dict([make_release.benchmark_row(f"decision={runs['hold'] / 'metrics.json'}")])
    meta = judge_gates("meta", card["val"], held)
    assert all(g["met"] is None and "eval.protocol='hold'" in g["why"] for g in meta)  # not the paper protocol
    paper = judge_gates("meta", card["val"], {"decision": rows["decision"]})  # no counterfactuals evaluated
    for gate, verdict in zip(GATES["meta"], paper, strict=True):
        assert (verdict["met"] is None) == (gate.metric not in ours), gate
    assert paper[-2]["why"] == "row 'decision' has no 'counterfactual/sample_follow_rate'"
    assert judge_gates("foundation", card["val"], {})[1]["why"] == "no 'decision' row on the card"


def test_notes_on_a_run_s_history_survive_snapshots_and_reach_the_card(tiny_checkpoints: dict[str, Path],
                                                                       tmp_path: Path) -> None:
    import subprocess
    import sys

    run, out = tiny_checkpoints["foundation"].parent.parent, tmp_path / "resume"

    def snapshot(*notes: str) -> dict:
        subprocess.run([sys.executable, str(ROOT / "scripts" / "snapshot_release_run.py"), str(run), "foundation",
                        "--resume", "python train.py experiment=tiny", "--out", str(out),
                        *(a for n in notes for a in ("--note", n))], check=True, capture_output=True, cwd=ROOT)
        return json.loads((out / "foundation.json").read_text())

    assert snapshot("steps 0-4 on maps v1")["notes"] == ["steps 0-4 on maps v1"]
    status = snapshot("then v2", "steps 0-4 on maps v1")  # a later snapshot adds its note, none twice
    assert status["notes"] == ["steps 0-4 on maps v1", "then v2"]
    assert status["resume"].endswith(f"ckpt_path={out / 'foundation-last.ckpt'}")
    twice = subprocess.run([sys.executable, str(ROOT / "scripts" / "snapshot_release_run.py"), str(run), "foundation",
                            "--resume", "python train.py ckpt_path=x.ckpt", "--out", str(out)],
                           capture_output=True, text=True, cwd=ROOT)
    assert twice.returncode == 2 and "without ckpt_path=" in twice.stderr
    assert json.loads((out / "foundation.json").read_text()) == status  # refused before writing anything
    curve = out / "foundation-metrics.csv"  # the learning curve the snapshots merged, named on the card
    release = [sys.executable, str(ROOT / "scripts" / "make_release.py"), str(run), "foundation", "--reproduce",
               "python train.py experiment=tiny", "--notes-from", str(out / "foundation.json"), "--out",
               str(tmp_path / "release"), "--curves", str(curve)]
    subprocess.run(release, check=True, capture_output=True, cwd=ROOT)
    card = json.loads((tmp_path / "release" / "foundation.json").read_text())
    assert card["notes"] == status["notes"] and card["curves"] == [str(curve)]
    assert f"Learning curves: `{curve}`." in _render_cards().render_card(card)
    missing = subprocess.run([*release[:-1], str(tmp_path / "none.csv")], capture_output=True, text=True, cwd=ROOT)
    assert missing.returncode != 0 and f"--curves: no file {tmp_path / 'none.csv'}" in missing.stderr
