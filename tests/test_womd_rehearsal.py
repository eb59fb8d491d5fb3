"""The WOMD rehearsal: SUMO scenes written as WOMD-shaped Scenario TFRecords, a smaller form of
``make paper PROFILE=womd_rehearsal`` on them (prepare.py data=womd, a list mined by the labeler alone, decision and
realism with the submission export, tables.py), its submission read back and validated, and bad WOMD input refused
at start from pipeline.py."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from arma.data.scene import HEADING
from arma.data.split import iter_scenes
from arma.data.womd.from_proto import DIFFICULTY_KEY
from arma.data.womd.reader import read_scenarios
from arma.data.womd.rehearsal import SPLITS, file_name, write_rehearsal
from arma.data.womd.submission import check_submission
from arma.experiments.pipeline import chain
from arma.experiments.plan import profile_from, variants_from
from arma.utils.env import without_ddp_env
from tests.helpers import ROOT, run_script

# profile.evaluate.realism of womd_rehearsal with 4 rollouts (the profile's: 32).
REALISM = ("trainer=ddp_cpu", "eval.num_rollouts=4", "eval.limit_scenes=2", "eval.export=true",
           "eval.submission.account_name=me@example.com", "eval.submission.authors=[A. Author]",
           "eval.submission.affiliation=Lab", "eval.submission.method_link=https://example.com")


@pytest.fixture(scope="module")
def rehearsal(sumo_tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rehearsal files of sumo_tiny: ``<tmp>/scenario/{training,validation,testing}``."""
    scenario = tmp_path_factory.mktemp("rehearsal") / "scenario"
    write_rehearsal(sumo_tiny_root / "sumo_tiny", scenario)
    return scenario


def test_rehearsal_files_are_laid_out_and_named_as_womd(rehearsal: Path, sumo_tiny_root: Path) -> None:
    for split, (folder, count) in SPLITS.items():
        files = sorted((rehearsal / folder).iterdir())
        assert [p.name for p in files] == [file_name(folder, i, count) for i in range(count)]
        assert [p.read_bytes()[:2] == b"\x1f\x8b" for p in files] == [i % 2 == 1 for i in range(count)]
        source = list(iter_scenes(sumo_tiny_root / "sumo_tiny" / split))
        scenes = [s for p in files for s in read_scenarios(p)]
        assert len(scenes) == len(source) > 0
        for scene, sumo in zip(scenes, source, strict=True):
            assert re.fullmatch(r"[0-9a-f]{16}", scene.scenario_id) and set(scene.extras) == {DIFFICULTY_KEY}
            assert np.unique(scene.agent_id).size == scene.num_agents
            assert scene.agent_id.min() >= 1 and scene.agent_id.max() < 4000
            assert not np.array_equal(scene.agent_id, sumo.agent_id)
            end = sumo.current_index + 1 if folder == "testing" else sumo.num_steps  # testing: history only
            assert scene.num_steps == end and scene.current_index == sumo.current_index
            state = sumo.agent_state[:, :end]
            other = np.arange(state.shape[-1]) != HEADING  # the reader wraps a heading of float32 -pi to +pi
            assert np.array_equal(scene.agent_state[..., other], state[..., other])
            assert scene.ego_index == sumo.ego_index
            turn = np.angle(np.exp(1j * (scene.agent_state[..., HEADING] - state[..., HEADING])))
            assert np.abs(turn).max() < 1e-6
        assert len({s.scenario_id for s in scenes}) == len(scenes)


def test_script_refuses_a_folder_inside_the_project() -> None:
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_womd_rehearsal.py"), str(ROOT / "rehearsal")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "inside the project" in run.stderr
    assert not (ROOT / "rehearsal").exists()


def _pipeline(raw_parent: Path, data: Path, logs: Path, *extra: str, check: bool = True,
              profile: str = "womd_rehearsal", in_process: bool = False) -> subprocess.CompletedProcess[str]:
    """pipeline.py in a process of its own, its jobs too; ``in_process``: the pipeline and its jobs in this one."""
    args = (f"profile={profile}", f"paths.data_dir={data}", f"paths.log_dir={logs}", f"hydra.run.dir={logs / 'hydra'}",
            *extra, *(("in_process=true",) if in_process else ()))
    return run_script("pipeline.py", *args, check=check, isolated=not in_process, full_error=False,
                      ARMA_WOMD_REHEARSAL=str(raw_parent))


@pytest.mark.slow
def test_rehearsal_chain_ends_with_womd_tables_and_a_valid_submission(rehearsal: Path, tmp_path: Path) -> None:
    """The foundation cell of Table 3 and the control table on the rehearsal data, under ddp_cpu: every record says
    data womd, the list is mined by the labeler alone with the onset rule, the submission reads back valid."""
    data, logs = tmp_path / "data", tmp_path / "outputs"
    realism = "profile.evaluate.realism=[" + ",".join(f"'{o}'" for o in REALISM) + "]"
    _pipeline(rehearsal.parent, data, logs, "variant=foundation", "evals=[decision,realism]", realism)
    root = logs / "paper" / "womd_rehearsal"
    assert json.loads((data / "womd" / "val" / "summary.json").read_text())["source"] == "womd"
    mined = json.loads((root / "lists" / "decision-womd-val-v2.json").read_text())
    assert mined["data"] == "womd" and mined["scenes"]
    assert {item["confirmed_by"] for item in mined["scenes"]} == {"labeler"}
    assert "onset_margin_s" in mined["rules"]["onset"]
    identities = [json.loads(p.read_text()) for p in root.rglob("eval_identity.json")]
    assert sorted(i["eval.name"] for i in identities) == ["decision", "realism"]
    assert {i["data"] for i in identities} == {"womd"}
    train = json.loads((root / "train" / "foundation-s0" / "metrics.json").read_text())
    assert train["world_size"] == 2 and train["global_step"] == 2

    run_script("tables.py", "profile=womd_rehearsal", f"paths.log_dir={logs}", f"hydra.run.dir={logs / 'tables'}")
    tables = {t["name"]: t for t in json.loads((root / "tables" / "tables.json").read_text())}
    assert {t["data"] for t in tables.values()} == {"womd"} and len(tables) == 5
    assert (root / "tables" / "tables.md").read_text().startswith(f"# Tables from the `womd` runs under `{root}`")
    fm = next(r for r in tables["table3"]["rows"] if r["label"][0].startswith("FM"))
    assert fm["sources"] == [str(root / "eval" / "realism" / "foundation-s0")]
    assert all(c["runs"] == 1 and c["scenes"] == 2 for c in fm["cells"].values() if c["mean"] is not None)
    control = {r["label"][0]: r for r in tables["control"]["rows"]}
    assert [s for r in control.values() for s in r["sources"]] == [str(root / "eval" / "decision" / "foundation-s0")]

    shards = sorted((root / "eval" / "realism" / "foundation-s0" / "submission").glob("arma.binproto-*"))
    scenes = {s.scenario_id: s for p in sorted((rehearsal / "validation").iterdir()) for s in read_scenarios(p)}
    assert check_submission(shards, scenes, num_rollouts=4) == 2
    with pytest.raises(ValueError, match="4 rollouts, expected 32"):
        check_submission(shards, scenes)


def test_pipeline_refuses_bad_womd_input_at_start(rehearsal: Path, tmp_path: Path) -> None:
    """pipeline.py names the key or the file and stops before any training: no raw_dir (profile=gpu), a raw_dir
    without the split files, a file in a split that is not a Scenario TFRecord."""
    data, logs = tmp_path / "data", tmp_path / "outputs"
    cell = ("variant=foundation", "evals=[]")
    gpu = _pipeline(tmp_path, data, logs, *cell, profile="gpu", check=False, in_process=True)
    assert gpu.returncode == 2 and "error: data.raw_dir is not set" in gpu.stderr

    empty = tmp_path / "empty"
    (empty / "scenario").mkdir(parents=True)
    run = _pipeline(empty, data, logs, *cell, check=False, in_process=True)
    assert run.returncode == 2
    assert "error: data.splits.train.pattern='training/training.tfrecord*' matches no file" in run.stderr

    keep_test = f"profile.prepare=['data=womd','data.raw_dir={rehearsal}']"  # testing (history only) kept, cache on
    history = _pipeline(rehearsal.parent, data, logs, *cell, keep_test, check=False, in_process=True)
    assert history.returncode == 2 and "error: data.splits.test: " in history.stderr
    assert "holds no frame after the current one" in history.stderr

    bad = tmp_path / "bad" / "scenario"
    for split in ("training", "validation", "testing"):
        (bad / split).mkdir(parents=True)
        (bad / split / f"{split}.tfrecord-00000-of-00001").symlink_to(next((rehearsal / split).iterdir()))
    text = bad / "validation" / "validation.tfrecord-00001-of-00001"
    text.write_text("scenario_id,x,y\n")  # e.g. a CSV export saved under the pattern
    run = _pipeline(bad.parent, data, logs, *cell, check=False, in_process=True)
    assert run.returncode == 2
    assert f"error: {text}: not a Scenario TFRecord file (length CRC mismatch" in run.stderr
    assert not (logs / "paper" / "womd_rehearsal" / "train").exists() and not (data / "womd").exists()


@pytest.mark.parametrize("profile", ["gpu", "womd_rehearsal", "cpu", "tiny"])
def test_every_staged_variant_starts_from_a_foundation(profile: str) -> None:
    """A variant whose stage loads a foundation checkpoint (``stage.init.required``) gets the chain's foundation:
    under profile=gpu, long_interval (a stage=meta-like staged run) had no ``needs`` and failed at its training."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        pipeline = compose("pipeline", overrides=[f"profile={profile}"])
        variants = variants_from(OmegaConf.to_container(pipeline.variants, resolve=True))
        plan = profile_from(OmegaConf.to_container(pipeline.profile, resolve=True), variants)
        staged = []
        for variant in plan.variants(variants).values():
            if variant.replay is not None:
                continue
            train = compose("train", overrides=[*plan.train, *variant.train, *plan.variant_train.get(variant.name, ())])
            init = train.stage.get("init") or {}
            if init.get("required"):
                staged.append(variant.name)
                assert [v.name for v in chain(plan.variants(variants), variant.name)] == ["foundation", variant.name]
    assert set(staged) >= {"meta", "meta_nohist", "long_interval"}


def test_gpu_smoke_fails_clearly_without_a_gpu(tmp_path: Path) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA GPU is visible: run scripts/gpu_smoke.sh itself")
    run = subprocess.run(["bash", str(ROOT / "scripts" / "gpu_smoke.sh"), str(tmp_path / "smoke")],
                         capture_output=True, text=True, timeout=120, env=without_ddp_env())
    assert run.returncode == 1 and run.stderr.startswith("error: no CUDA GPU visible")
    assert run.stdout == "" and not (tmp_path / "smoke").exists()
