"""`pipeline.py` builds a table cell's chain (foundation -> staged variant -> evaluation) in fixed run folders,
skips finished runs, resumes an unfinished one, refuses a folder of other overrides; the table sweeps compose."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from arma.experiments.pipeline import chain, eval_job, train_dir
from arma.experiments.plan import profile_from, variants_from
from arma.experiments.runs import STAMP, Job, RunConflictError, check_stamp, is_finished
from tests.helpers import ROOT, run_script


def _cell(data: Path, logs: Path, *extra: str, check: bool = True):
    """One cell of the tiny profile, its jobs in this process (``in_process=true``; the WOMD rehearsal's chain runs
    them as processes)."""
    return run_script("pipeline.py", "profile=tiny", "variant=meta", "evals=[decision]", "prepare=false",
                      "in_process=true", f"paths.data_dir={data}", f"paths.log_dir={logs}",
                      f"hydra.run.dir={logs / 'hydra'}", *extra, check=check)


@pytest.mark.slow
def test_chain_builds_skips_and_resumes(sumo_tiny_root: Path, tmp_path: Path) -> None:
    logs = tmp_path / "outputs"
    _cell(sumo_tiny_root, logs)
    root = logs / "paper" / "tiny"
    foundation, meta = root / "train" / "foundation-s0", root / "train" / "meta-s0"
    evaluation = root / "eval" / "decision" / "meta-s0"
    for run in (foundation, meta):
        assert "fit" in json.loads((run / "metrics.json").read_text())
    config = (meta / "config_resolved.yaml").read_text()
    assert f"ckpt: {foundation / 'checkpoints' / 'last.ckpt'}" in config and "name: meta" in config
    summary = json.loads((evaluation / "metrics.json").read_text())
    items = summary["scenes"] + summary.get("counterfactual/scenes", 0)  # a counterfactual injection: an item
    assert summary["scenes"] == 2 and summary["eval_scenes_this_run"] == items and 0.0 <= summary["map"] <= 1.0
    assert (root / "lists" / "decision-sumo_tiny-val-v2.json").is_file()
    stamps = {p: (p / STAMP).stat().st_mtime_ns for p in (foundation, meta, evaluation)}

    again = _cell(sumo_tiny_root, logs)
    assert (again.stdout + again.stderr).count("finished, skipped") == 3
    assert all((p / STAMP).stat().st_mtime_ns == t for p, t in stamps.items())

    (meta / "metrics.json").unlink()          # an interrupted training: its last.ckpt is there
    (evaluation / "metrics.json").unlink()    # and an evaluation whose scenes are all recorded
    resumed = _cell(sumo_tiny_root, logs)
    log = resumed.stdout + resumed.stderr
    assert "resuming:" in log and "ckpt_path=last" in log
    assert "fit" in json.loads((meta / "metrics.json").read_text())
    assert json.loads((evaluation / "metrics.json").read_text())["eval_scenes_resumed"] == items

    conflict = _cell(sumo_tiny_root, logs, "profile.evaluate.decision=['eval.limit_scenes=1']", check=False)
    assert conflict.returncode != 0 and f"{evaluation} holds a run of other overrides" in conflict.stderr

    second = _cell(sumo_tiny_root, logs, "seed=1")    # the tiny profile shares its foundation between seeds
    assert not (root / "train" / "foundation-s1").exists()
    assert f"ckpt: {foundation / 'checkpoints' / 'last.ckpt'}" in (root / "train" / "meta-s1" /
                                                                   "config_resolved.yaml").read_text()
    assert "finished, skipped" in second.stdout + second.stderr

    _cell(sumo_tiny_root, logs, "variant=momentum")    # a control row: nothing to train, scored as ckpt=momentum
    assert not (root / "train" / "momentum-s0").exists()
    control = root / "eval" / "decision" / "momentum-s0"
    assert json.loads((control / "eval_identity.json").read_text())["ckpt"] == "momentum"
    assert json.loads((control / "metrics.json").read_text())["injection_gain"] == 0.0

    tables = run_script("tables.py", "profile=tiny", f"paths.log_dir={logs}", f"hydra.run.dir={logs / 'h'}")
    row = next(line for line in tables.stdout.splitlines() if line.startswith("| ✓ | ✓ |"))
    assert "missing" not in row.split("|")[3] and str(evaluation) in tables.stdout
    assert " ± " in row  # two seeds: mean ± std


def test_stamp_and_finish_rules(tmp_path: Path) -> None:
    job = Job("train.py", tmp_path / "run", ("stage=meta", "seed=0"), finished_key="fit")
    assert not is_finished(job)
    (job.run_dir).mkdir()
    (job.run_dir / STAMP).write_text(json.dumps({"fingerprint": job.fingerprint, "overrides": list(job.overrides)}))
    (job.run_dir / "metrics.json").write_text(json.dumps({"test": {}}))
    assert not is_finished(job)                      # no fit section: training did not finish
    (job.run_dir / "metrics.json").write_text(json.dumps({"fit": {}}))
    assert is_finished(job)
    other = Job("train.py", job.run_dir, ("stage=meta", "seed=1"), finished_key="fit")
    with pytest.raises(RunConflictError, match=r"differing: \['seed=0', 'seed=1'\]"):
        check_stamp(other)


def test_variants_and_profiles_are_checked() -> None:
    variants = variants_from({"foundation": {"train": ["stage=foundation"]},
                              "meta": {"train": ["stage=meta"], "needs": "foundation"}})
    assert [v.name for v in chain(variants, "meta")] == ["foundation", "meta"]
    with pytest.raises(ValueError, match="variants.meta.needs='nothing'"):
        variants_from({"meta": {"train": [], "needs": "nothing"}})
    with pytest.raises(ValueError, match="variants.meta.steps: unknown key"):
        variants_from({"meta": {"train": [], "steps": 3}})
    with pytest.raises(ValueError, match="variants.cv.replay='straight'"):
        variants_from({"cv": {"replay": "straight"}})
    with pytest.raises(ValueError, match="variants.cv.replay='momentum': one of"):
        variants_from({"cv": {"replay": "momentum", "train": ["stage=meta"]}})
    assert variants_from({"cv": {"replay": "momentum"}})["cv"].replay == "momentum"
    with pytest.raises(ValueError, match="profile.evaluate.realsim: no such evaluation"):
        profile_from({"name": "x", "data": "sumo", "evaluate": {"realsim": []}}, variants)
    with pytest.raises(ValueError, match="profile.train: expected a list of override strings"):
        profile_from({"name": "x", "data": "sumo", "train": "stage=meta"}, variants)
    with pytest.raises(ValueError, match="profile.shared: 'fundation' is no variant"):
        profile_from({"name": "x", "data": "sumo", "shared": ["fundation"]}, variants)
    shared = profile_from({"name": "x", "data": "sumo", "shared": ["foundation"]}, variants)
    assert (shared.train_seed("foundation", 3), shared.train_seed("meta", 3)) == (0, 3)
    with pytest.raises(ValueError, match="variant='metta'"):
        chain(variants, "metta")
    assert train_dir(Path("/o"), "meta", 2) == Path("/o/train/meta-s2")
    fixed = profile_from({"name": "x", "data": "sumo", "checkpoints": {"meta": "release/meta.ckpt"}}, variants)
    assert fixed.fixed_checkpoint("meta") == "release/meta.ckpt" and fixed.fixed_checkpoint("foundation") is None
    job = eval_job(Path("/o"), fixed, "decision", variants["meta"], 0, ())
    assert "ckpt=release/meta.ckpt" in job.overrides and job.run_dir == Path("/o/eval/decision/meta-s0")
    with pytest.raises(ValueError, match=r"profile.checkpoints.metta='m.ckpt': a variant"):
        profile_from({"name": "x", "data": "sumo", "checkpoints": {"metta": "m.ckpt"}}, variants)


@pytest.mark.parametrize("table", sorted(p.stem for p in (ROOT / "sweeps" / "table").glob("*.yaml")))
def test_table_sweeps_compose(table: str) -> None:
    """Every table sweep composes with every profile, and its variants exist."""
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        for profile in sorted(p.stem for p in (ROOT / "conf" / "profile").glob("*.yaml")):
            cfg = compose("pipeline", [f"+table={table}", f"profile={profile}",
                                       f"hydra.searchpath=[file://{ROOT / 'sweeps'}]"], return_hydra_config=True)
            variants = variants_from(OmegaConf.to_container(cfg.variants, resolve=True))
            profile_from(OmegaConf.to_container(cfg.profile, resolve=True), variants)
            for name in str(cfg.hydra.sweeper.params.variant).split(","):
                assert chain(variants, name)[-1].name == name
            assert set(cfg.evals) <= {"decision", "realism", "intent"}
