"""`evaluate.py` as a user runs it: the benchmark list, decision following and intent for every model kind,
resume, DDP, and the errors for bad input."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import run_script

from arma.data.scene import HEADING, VX, VY, Scene, X, Y
from arma.data.womd.submission import read_rollouts
from arma.evaluation.config import eval_config
from arma.evaluation.decision import VIEWER_DIR
from arma.evaluation.decision_list import build_list, ego_target, read_list, sumo_confirms
from arma.evaluation.decision_onset import momentum_labels
from arma.evaluation.generate import scene_file
from arma.evaluation.judge import Bounds, judge_scene
from arma.evaluation.results import PER_SCENE_DIR
from arma.evaluation.scenes import cache_index
from arma.labels import label_meta_actions
from arma.labels.config import label_config
from arma.labels.meta_action import META_ACTION_NAMES
from arma.metrics.realism import aggregate, score_scenario
from arma.metrics.realism.score import SCENARIO_FIELDS
from arma.preprocess.cache import load_sample
from arma.viz.viewer import PAYLOAD_ID

pytestmark = pytest.mark.slow

ROLLOUTS = 2
BOUNDS = Bounds(max_acc=6.0, max_yaw_rate=1.6, dt=0.1)


def _evaluate(root: Path, out: Path, *overrides: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return run_script("evaluate.py", "data=sumo_tiny", f"paths.data_dir={root}", f"hydra.run.dir={out}", *overrides,
                      check=check)


def _error(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode != 0
    return proc.stderr.strip().splitlines()[-1]


def _cache(root: Path) -> Path:
    return sorted((root / "sumo_tiny" / "val").glob("cache-*"))[0]


def _listed(root: Path, path: Path) -> list[tuple[int, dict[str, np.ndarray], Scene]]:
    index = cache_index(_cache(root))
    out = []
    for c in read_list(path):
        sample = load_sample(index[c.scenario_id])
        out.append((c.target, sample, Scene.load(scene_file(index[c.scenario_id]))))
    return out


def test_list_is_deterministic_balanced_and_confirmed(sumo_tiny_root: Path, decision_list: Path) -> None:
    doc = json.loads(decision_list.read_text())
    again = build_list(sumo_tiny_root / "sumo_tiny" / "val", None, 150, "sumo_tiny")
    assert again == doc  # same rules, same scenes, same order
    assert sum(doc["counts"].values()) == len(doc["scenes"]) > 0
    assert len(doc["counts"]) == 5 and sum(v >= 1 for v in doc["counts"].values()) >= 2  # a mix of classes
    assert sum(doc["skipped"].values()) + len(doc["scenes"]) == 10  # every val scene accounted for
    allowed = sum(len(s["counterfactuals"]) for s in doc["scenes"])
    assert allowed == sum(doc["counterfactual_counts"].values())
    assert allowed + sum(doc["skipped_counterfactuals"].values()) == 4 * len(doc["scenes"])  # every other class
    for target, _, scene in _listed(sumo_tiny_root, decision_list):
        assert sumo_confirms(scene, target) is True
        assert ego_target(scene, label_meta_actions(scene)) == target
    capped = build_list(sumo_tiny_root / "sumo_tiny" / "val", None, 1, "sumo_tiny")
    assert capped["counts"] == {k: min(v, 1) for k, v in doc["counts"].items()}


def _log_states(sample: dict[str, np.ndarray], scene: Scene) -> np.ndarray:
    """The logged states of the sample's agents as one rollout [1, n, T, 4] (x, y, θ, v)."""
    st = scene.agent_state[sample["agent_index"]].astype(np.float64)  # [n, T, 9]
    speed = np.hypot(st[..., VX], st[..., VY])
    return np.stack([st[..., X], st[..., Y], st[..., HEADING], speed], axis=-1)[None]


def test_logged_futures_pass_the_judge_and_a_frozen_ego_fails(sumo_tiny_root: Path, decision_list: Path) -> None:
    for target, sample, scene in _listed(sumo_tiny_root, decision_list):
        states = _log_states(sample, scene)
        verdict = judge_scene(scene, states, sample["agent_index"], sample["agent_sim"], target, 80, BOUNDS, None)
        assert verdict.performed.tolist() == [True], scene.scenario_id
        assert not verdict.collision.any() and not verdict.other_maneuver.any()
        frozen = states.copy()
        frozen[:, 0, 11:] = frozen[:, 0, 10:11]  # the ego stays where it is
        frozen[:, 0, 11:, 3] = 0.0
        stuck = judge_scene(scene, frozen, sample["agent_index"], sample["agent_sim"], target, 80, BOUNDS, None)
        assert stuck.performed.tolist() == [False], scene.scenario_id


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for path in sorted((out / PER_SCENE_DIR).iterdir())
            for line in path.read_text().splitlines()]


def _check_decision_run(out: Path, decision_list: Path) -> dict:
    """metrics.json, per_scene.csv and the per-scene records of a finished eval=decision run agree."""
    m = _metrics(out)
    listed = len(read_list(decision_list))
    items = listed + sum(len(c.counterfactuals) for c in read_list(decision_list))
    assert m["scenes"] == listed
    for key in ("recall", "precision", "map"):
        assert 0.0 <= m[key] <= 1.0
    assert m["map"] == pytest.approx((m["recall"] + m["precision"]) / 2)
    rows = (out / "per_scene.csv").read_text().strip().splitlines()
    assert len(rows) == items + 1
    records = [r for r in _records(out) if not r["part"]]  # the logged targets (the counterfactuals: their own rows)
    assert all(r["samples"] == ROLLOUTS and 0 <= r["reasonable"] <= r["performed"] <= ROLLOUTS for r in records)
    assert all(np.asarray(r["ego_labels"]).shape == (ROLLOUTS, 80) for r in records)
    recall = np.mean([r["performed"] == r["samples"] for r in records])
    precision = np.mean([r["reasonable"] / r["samples"] for r in records])
    assert m["recall"] == pytest.approx(recall) and m["precision"] == pytest.approx(precision)
    assert (out / "csv" / "metrics.csv").is_file()
    return m


@pytest.mark.parametrize("kind", ["foundation", "long_interval", "regression", "log"])
def test_decision_for_every_model_kind(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                       decision_list: Path, tmp_path: Path, kind: str) -> None:
    """(The meta kind runs in the resume test; ``ckpt=log`` replays the logged futures, which the list's rules
    picked for performing their target, so all of them do.)"""
    out = tmp_path / kind
    ckpt = "log" if kind == "log" else tiny_checkpoints[kind]
    chosen = read_list(decision_list)[-1].scenario_id
    _evaluate(sumo_tiny_root, out, "eval=decision", f"ckpt={ckpt}", f"eval.list={decision_list}",
              f"eval.num_rollouts={ROLLOUTS}", f"eval.viewer_scenes=[{chosen}]")
    m = _check_decision_run(out, decision_list)
    assert m["eval_scenes_this_run"] == len(read_list(decision_list)) + sum(
        len(c.counterfactuals) for c in read_list(decision_list))
    assert [p.name for p in (out / VIEWER_DIR).iterdir()] == [f"{chosen}.html"]   # the chosen scene only
    page = (out / VIEWER_DIR / f"{chosen}.html").read_text()
    payload = json.loads(re.search(rf'id="{PAYLOAD_ID}">(.*?)</script>', page, re.S).group(1))
    record = next(r for path in (out / PER_SCENE_DIR).iterdir() for line in path.read_text().splitlines()
                  for r in [json.loads(line)] if r["scenario_id"] == chosen)
    verdicts = payload["sets"][0]["verdicts"]
    assert len(verdicts) == ROLLOUTS and all(v["target"] == record["target"] for v in verdicts)
    assert sum(v["performed"] for v in verdicts) == record["performed"]
    assert sum(v["collision"] for v in verdicts) == record["collision"]
    injected = np.asarray(payload["sets"][0]["injected"])  # [R, A, T] the ego first
    forced = {"foundation": 0, "log": 0, "long_interval": 80, "regression": 80}[kind]  # interval: the whole future
    assert (injected[:, 0].sum(axis=1) == forced).all() and not injected[:, 1:].any()
    if kind == "log":
        assert m["recall"] == 1.0 and m["sample_follow_rate"] == 1.0


def test_momentum_rows_are_the_extrapolations_the_list_was_mined_against(
        sumo_tiny_root: Path, decision_list: Path, tmp_path: Path) -> None:
    """ckpt=momentum / constant_velocity extrapolate the ego from the cached batch; the list's onset rule does it
    from the scene: the two give the same labels, so neither momentum row performs a listed maneuver target; a
    replay has no control input and is its own no-injection row."""
    scenes = {s.scenario_id: s for _, _, s in _listed(sumo_tiny_root, decision_list)}
    for row, kind in enumerate(("constant_velocity", "momentum")):
        out = tmp_path / kind
        _evaluate(sumo_tiny_root, out, "eval=decision", f"ckpt={kind}", f"eval.list={decision_list}",
                  "eval.num_rollouts=1")
        m = _metrics(out)
        for record in _records(out):
            scene = scenes[record["scenario_id"]]
            expected = momentum_labels(scene, label_config(None), 0.1)[row]
            assert record["ego_labels"] == [expected.tolist()], (kind, record["scenario_id"])
            assert record["free_performed"] == record["performed"]
            if not record["part"] and record["target"] != "keep_lane":
                assert record["performed"] == 0, (kind, record["scenario_id"])
        assert m["injection_gain"] == 0.0 and m["scenes"] == len(read_list(decision_list))
    proc = _evaluate(sumo_tiny_root, tmp_path / "hold", "eval=decision", "ckpt=momentum",
                     f"eval.list={decision_list}", "eval.protocol=hold", check=False)
    assert "eval.protocol='hold'" in _error(proc) and "no control input" in _error(proc)


def test_resume_ddp_and_seeds(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path], decision_list: Path,
                              tmp_path: Path) -> None:
    """An interrupted run resumes to the same result; two processes give what one gives; a run directory refuses
    another seed."""
    args = ("eval=decision", f"ckpt={tiny_checkpoints['meta']}", f"eval.list={decision_list}",
            f"eval.num_rollouts={ROLLOUTS}")
    full = tmp_path / "full"
    _evaluate(sumo_tiny_root, full, *args)
    first = _check_decision_run(full, decision_list)
    records = _records(full)
    counterfactual = [r for r in records if r["part"]]
    assert len(counterfactual) == sum(len(c.counterfactuals) for c in read_list(decision_list))
    assert all(0 <= r["free_performed"] <= r["samples"] for r in records)  # the no-injection row, same scenes
    for r in records:  # the frames each sample kept the target in force, from its recorded meta-actions
        target = META_ACTION_NAMES.index(r["target"])
        runs = [next((i for i, c in enumerate(s) if c != target), len(s)) for s in r["ego_meta_actions"]]
        assert r["held"] == sum(runs)
    assert first["target_held_frames"] >= 1  # the paper protocol injects the first frame
    assert first["injection_gain"] == pytest.approx(first["sample_follow_rate"] - first["free_follow_rate"])
    log = full / PER_SCENE_DIR / "rank-0.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines[:2]) + lines[2][:25])  # two scenes done, the third torn mid-write
    (full / "metrics.json").unlink()
    _evaluate(sumo_tiny_root, full, *args)
    resumed = _check_decision_run(full, decision_list)
    assert resumed["eval_scenes_resumed"] == 2 and resumed["eval_scenes_this_run"] == len(lines) - 2
    drop = ("eval_scenes_resumed", "eval_scenes_this_run", "seconds_per_scene")
    assert {k: v for k, v in resumed.items() if k not in drop} == {k: v for k, v in first.items() if k not in drop}
    ddp = tmp_path / "ddp"
    _evaluate(sumo_tiny_root, ddp, *args, "trainer=ddp_cpu")
    assert sorted(p.name for p in (ddp / PER_SCENE_DIR).iterdir()) == ["rank-0.jsonl", "rank-1.jsonl"]
    assert {k: v for k, v in _check_decision_run(ddp, decision_list).items() if k not in drop} == \
        {k: v for k, v in first.items() if k not in drop}
    proc = _evaluate(sumo_tiny_root, full, *args, "seed=1", check=False)  # another seed: refuses this run dir
    assert "seed" in _error(proc) and "hydra.run.dir" in _error(proc)


def test_intent_matches_the_training_metric(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                           decision_list: Path, tmp_path: Path) -> None:
    ckpt = tiny_checkpoints["meta"]
    out = tmp_path / "intent"
    _evaluate(sumo_tiny_root, out, "eval=intent", f"ckpt={ckpt}", f"eval.list={decision_list}",
              "eval.limit_scenes=2", f"eval.num_rollouts={ROLLOUTS}", "eval.batch_size=3")
    m = _metrics(out)
    trained = json.loads((ckpt.parents[1] / "metrics.json").read_text())["fit"]
    assert m["meta_acc"] == pytest.approx(trained["val/meta_acc"], abs=1e-6)  # the same 2 val scenes, same labels
    cm = np.asarray(m["confusion"])
    assert cm.shape == (8, 8) and cm.sum() == m["frames"] and np.trace(cm) / cm.sum() == pytest.approx(m["meta_acc"])
    assert 0 <= m["maneuvers_finished"] <= 2 * ROLLOUTS
    li = tmp_path / "intent_li"
    _evaluate(sumo_tiny_root, li, "eval=intent", f"ckpt={tiny_checkpoints['long_interval']}",
              f"eval.list={decision_list}", "eval.limit_scenes=2", f"eval.num_rollouts={ROLLOUTS}")
    assert _metrics(li)["return_rate"] is None and 0 <= _metrics(li)["meta_acc"] <= 1
    proc = _evaluate(sumo_tiny_root, tmp_path / "intent_f", "eval=intent", f"ckpt={tiny_checkpoints['foundation']}",
                     f"eval.list={decision_list}", check=False)
    assert "foundation checkpoint" in _error(proc) and not (tmp_path / "intent_f" / "metrics.json").exists()


def test_config_schema_names_the_key() -> None:
    base = {"name": "decision", "list": "x.json"}
    cases = {"num_rollouts": (0, "eval.num_rollouts=0"), "rollouts": (3, "eval.rollouts: unknown key"),
             "others": ("nobody", "eval.others='nobody'"), "batch_size": ("two", "eval.batch_size='two'"),
             "config": ("2023", "eval.config='2023'"), "limit_scenes": (1.5, "eval.limit_scenes=1.5")}
    for key, (value, expected) in cases.items():
        with pytest.raises(ValueError, match=re.escape(expected)):
            eval_config({**base, key: value})
    with pytest.raises(ValueError, match=re.escape("eval.sampling.top_p=2.0")):
        eval_config({**base, "sampling": {"top_p": 2.0}})
    assert eval_config({**base, "limit_scenes": None, "sampling": {"temperature": 0}}).sampling.temperature == 0


def test_bad_input_fails_naming_the_key(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                        decision_list: Path, tmp_path: Path) -> None:
    base = ("eval=decision", f"ckpt={tiny_checkpoints['meta']}", f"eval.list={decision_list}")
    proc = _evaluate(sumo_tiny_root, tmp_path / "typo", *base, "+eval.rollouts=3", check=False)
    assert "eval.rollouts: unknown key" in _error(proc) and not (tmp_path / "typo" / "metrics.json").exists()
    ckpt = torch.load(tiny_checkpoints["meta"], map_location="cpu", weights_only=False)
    ckpt["hyper_parameters"]["name"] = "mystery"
    bad = tmp_path / "mystery.ckpt"
    torch.save(ckpt, bad)
    proc = _evaluate(sumo_tiny_root, tmp_path / "mystery", *base, f"ckpt={bad}", check=False)
    assert "mystery.ckpt" in _error(proc) and "hyper_parameters.name='mystery'" in _error(proc)
    other = json.loads(decision_list.read_text())
    other["scenes"][0]["scenario_id"] = "not-a-scene"
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(other))
    proc = _evaluate(sumo_tiny_root, tmp_path / "wrong", *base, f"eval.list={wrong}", check=False)
    assert "not-a-scene" in _error(proc) and "wrong.json" in _error(proc)
    assert not (tmp_path / "wrong" / "metrics.json").exists()
    proc = _evaluate(sumo_tiny_root, tmp_path / "unlisted", *base, "eval.viewer_scenes=[nowhere]", check=False)
    assert "eval.viewer_scenes: 'nowhere' is not among the" in _error(proc)
    assert not (tmp_path / "unlisted" / "metrics.json").exists()
    with pytest.raises(FileNotFoundError, match="eval=decision_list"):
        read_list(tmp_path / "missing.json")


SUBMISSION = ("eval.submission.account_name=me@example.com", "eval.submission.authors=[A. Author]",
              "eval.submission.affiliation=Lab", "eval.submission.method_link=https://example.com")


def test_realism_for_foundation_and_controllable_and_export(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                                            tmp_path: Path) -> None:
    """Table 3's pair on the same scenes; the exported submission holds exactly the scored rollouts."""
    args = ("eval=realism", f"eval.num_rollouts={ROLLOUTS}", "eval.limit_scenes=3")
    runs = {}
    for kind, extra in (("foundation", ()), ("meta", ("eval.export=true", *SUBMISSION))):
        runs[kind] = tmp_path / kind
        _evaluate(sumo_tiny_root, runs[kind], *args, f"ckpt={tiny_checkpoints[kind]}", *extra)
    records = {kind: [json.loads(x) for x in (out / PER_SCENE_DIR / "rank-0.jsonl").read_text().splitlines()]
               for kind, out in runs.items()}
    assert [r["scenario_id"] for r in records["foundation"]] == [r["scenario_id"] for r in records["meta"]]
    m = _metrics(runs["meta"])
    official_mean = aggregate([{k: r[k] for k in SCENARIO_FIELDS} for r in records["meta"]])
    assert all(m[k] == pytest.approx(v) for k, v in official_mean.items())
    assert 0 < m["realism_meta_metric"] <= 1 and m["min_ade"] > 0
    shards = sorted((runs["meta"] / "submission").glob("arma.binproto-*"))
    assert len(shards) == 1 and (runs["meta"] / "submission" / "submission.tar.gz").is_file()
    index = cache_index(_cache(sumo_tiny_root))
    by_id = {r["scenario_id"]: r for r in records["meta"]}
    exported = list(read_rollouts(shards))
    assert sorted(r.scenario_id for r in exported) == sorted(by_id)
    for rollouts in exported:
        scene = Scene.load(scene_file(index[rollouts.scenario_id]))
        assert rollouts.num_rollouts == ROLLOUTS
        assert sorted(rollouts.object_id.tolist()) == sorted(scene.agent_id[scene.agent_valid[:, 10]].tolist())
        rows = [int(np.flatnonzero(scene.agent_id == i)[0]) for i in rollouts.object_id]
        assert np.array_equal(rollouts.z, np.broadcast_to(scene.agent_state[rows, 10, 2][None, :, None],
                                                          rollouts.z.shape))  # z: logged at the current frame
        scores = score_scenario(scene, rollouts.object_id, rollouts.x, rollouts.y, rollouts.z, rollouts.heading)
        assert scores["metametric"] == by_id[rollouts.scenario_id]["metametric"]
    proc = _evaluate(sumo_tiny_root, tmp_path / "anonymous", *args, f"ckpt={tiny_checkpoints['meta']}",
                     "eval.export=true", check=False)
    assert "eval.submission" in _error(proc) and "account_name" in _error(proc)
