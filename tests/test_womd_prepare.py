"""`prepare.py data=womd`: shards per file, machine sharding, idempotence, resume, refused records."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import DictConfig, OmegaConf

from arma.data.scene import Scene
from arma.data.split import SUCCESS, iter_scenes, read_shard_summary, shard_dir
from arma.data.womd import write_scenarios
from arma.data.womd.fixtures import womd_scene
from arma.data.womd.prepare import check_config, prepare_split
from arma.data.womd.proto import scenario_pb2
from arma.data.womd.reader import check_scenario_file
from arma.data.womd.rehearsal import history_only
from arma.data.womd.tfrecord import write_records
from arma.data.womd.to_proto import scene_to_scenario
from arma.utils.env import without_ddp_env
from arma.utils.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf" / "data" / "womd.yaml"


def _train_scenes() -> list[list[Scene]]:
    return [[womd_scene(10 * i + j, num_agents=6, num_map_features=24) for j in range(2)] for i in range(3)]


@pytest.fixture
def raw_dir(tmp_path: Path) -> Path:
    raw = tmp_path / "raw"
    for i, scenes in enumerate(_train_scenes()):
        write_scenarios(raw / "training" / f"training.tfrecord-{i:05d}-of-00003", scenes, gzip=i == 1)
    write_scenarios(raw / "validation" / "validation.tfrecord-00000-of-00001", [womd_scene(100)])
    write_scenarios(raw / "testing" / "testing.tfrecord-00000-of-00001", [womd_scene(200)])
    return raw


def _cfg(raw: Path | None, tmp_path: Path, **data: object) -> DictConfig:
    cfg = OmegaConf.create({"data": OmegaConf.load(CONF), "paths": {"data_dir": str(tmp_path / "data")},
                            "num_workers": 2, "overwrite": False, "seed": 0})
    if raw is not None:
        cfg.data.raw_dir = str(raw)
    for key, value in data.items():
        cfg.data[key] = value
    return cfg


def _prepare(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, str(ROOT / "prepare.py"), "data=womd", f"paths.root_dir={tmp_path}",
           f"paths.data_dir={tmp_path / 'data'}", *overrides]
    return subprocess.run(cmd, cwd=tmp_path, env=without_ddp_env(), capture_output=True, text=True, timeout=120)


def test_prepare_command_converts_every_split(tmp_path: Path, raw_dir: Path) -> None:
    run = _prepare(tmp_path, f"data.raw_dir={raw_dir}", "num_workers=2")
    assert run.returncode == 0, run.stderr
    train = tmp_path / "data" / "womd" / "train"
    summary = json.loads((train / "summary.json").read_text())
    assert {k: summary[k] for k in ("files", "shards", "skipped_shards", "records", "scenes", "refused")} == \
        {"files": 3, "shards": 3, "skipped_shards": 0, "records": 6, "scenes": 6, "refused": 0}
    assert summary["scenes_per_second"] > 0 and set(summary["dangling"].values()) == {0}
    expected = [s for scenes in _train_scenes() for s in scenes]
    assert all(a.equals(b) for a, b in zip(iter_scenes(train, validate=True), expected, strict=True))
    assert read_shard_summary(shard_dir(train, 1))["stats"]["file"] == "training.tfrecord-00001-of-00003"
    for split in ("val", "test"):
        assert json.loads((tmp_path / "data" / "womd" / split / "summary.json").read_text())["scenes"] == 1


def test_missing_raw_dir_fails_at_start(tmp_path: Path) -> None:
    run = _prepare(tmp_path)
    assert run.returncode == 2 and run.stderr.startswith("error: data.raw_dir is not set")
    assert len(run.stderr.strip().splitlines()) == 1 and not (tmp_path / "data").exists()


def test_a_file_that_is_not_a_scenario_tfrecord_fails_at_start(tmp_path: Path, raw_dir: Path) -> None:
    """prepare.py reads the first record of every split file before converting any: a text file under the
    pattern is named in one line, and nothing is written."""
    text = raw_dir / "validation" / "validation.tfrecord-00001-of-00002"
    text.write_text("scenario_id,x,y\n")
    run = _prepare(tmp_path, f"data.raw_dir={raw_dir}")
    assert run.returncode == 2 and not (tmp_path / "data").exists()
    assert run.stderr.strip() == f"error: {text}: not a Scenario TFRecord file (length CRC mismatch (corrupt header))"


@pytest.mark.parametrize(("records", "reason"), [
    ([], "no record (empty file)"),
    ([scenario_pb2.Scenario(current_time_index=10, sdc_track_index=0).SerializeToString()],
     "no scenario_id (not a Scenario?)"),
    ([scenario_pb2.Scenario(scenario_id="a", current_time_index=10, sdc_track_index=0).SerializeToString()],
     "no timestamps_seconds (not a Scenario?)"),
    ([b"\x0a\x03abc"], "not a Scenario proto"),
])
def test_check_scenario_file_names_the_file_and_the_reason(tmp_path: Path, records: list[bytes],
                                                           reason: str) -> None:
    path = tmp_path / "training.tfrecord-00000-of-00001"
    write_records(path, records, gzip=True)
    expected = f"{path}: not a Scenario TFRecord file ({reason}"
    with pytest.raises(UserError, match=f"^{re.escape(expected)}"):
        check_scenario_file(path)
    write_scenarios(path, [womd_scene(1)], gzip=True)
    check_scenario_file(path)


def test_a_history_only_split_is_refused_while_the_cache_is_built(tmp_path: Path, raw_dir: Path) -> None:
    """WOMD's testing files end at the current frame: the training cache cannot label them, so check_config names
    the split and the file at start; without the cache they convert."""
    test = raw_dir / "testing" / "testing.tfrecord-00000-of-00001"
    write_scenarios(test, [history_only(womd_scene(200))])
    cfg = _cfg(raw_dir, tmp_path)
    cfg.preprocess = {"enabled": True}
    with pytest.raises(UserError, match=f"^data.splits.test: {re.escape(str(test))} holds no frame after the current"):
        check_config(cfg)
    cfg.preprocess.enabled = False
    check_config(cfg)
    out = tmp_path / "data" / "womd" / "test"
    assert prepare_split(cfg, "test", out)["scenes"] == 1
    assert next(iter_scenes(out, validate=True)).num_steps == womd_scene(200).current_index + 1


def test_check_config_names_the_bad_key(tmp_path: Path, raw_dir: Path) -> None:
    check_config(_cfg(raw_dir, tmp_path))
    with pytest.raises(UserError, match="data.raw_dir is not set"):
        check_config(_cfg(None, tmp_path))
    with pytest.raises(UserError, match="data.raw_dir=.* is not a directory"):
        check_config(_cfg(tmp_path / "nope", tmp_path))
    for shard in ("2/2", "1", "a/b", "-1/3"):
        with pytest.raises(UserError, match="data.shard="):
            check_config(_cfg(raw_dir, tmp_path, shard=shard))
    with pytest.raises(UserError, match="data.on_error='ignore'"):
        check_config(_cfg(raw_dir, tmp_path, on_error="ignore"))
    cfg = _cfg(raw_dir, tmp_path)
    cfg.data.splits.train.pattern = "training/none*"
    with pytest.raises(UserError, match="data.splits.train.pattern='training/none\\*' matches no file"):
        check_config(cfg)


def test_machine_shards_take_disjoint_files(tmp_path: Path, raw_dir: Path) -> None:
    out = tmp_path / "data" / "womd" / "train"
    second = prepare_split(_cfg(raw_dir, tmp_path, shard="1/2"), "train", out)
    assert sorted(p.name for p in out.iterdir()) == ["shard-00001"]
    first = prepare_split(_cfg(raw_dir, tmp_path, shard="0/2"), "train", out)
    assert sorted(p.name for p in out.iterdir()) == ["shard-00000", "shard-00001", "shard-00002"]
    assert (first["shards"], second["shards"], first["scenes"] + second["scenes"]) == (2, 1, 6)


def test_rerun_skips_done_shards_and_redoes_half_written_ones(tmp_path: Path, raw_dir: Path) -> None:
    out = tmp_path / "data" / "womd" / "train"
    cfg = _cfg(raw_dir, tmp_path)
    prepare_split(cfg, "train", out)
    again = prepare_split(cfg, "train", out)
    assert (again["skipped_shards"], again["scenes"]) == (3, 6)
    (shard_dir(out, 1) / SUCCESS).unlink()
    (shard_dir(out, 1) / "junk.npz").write_bytes(b"half-written")
    resumed = prepare_split(cfg, "train", out)
    assert (resumed["skipped_shards"], resumed["scenes"]) == (2, 6)
    assert not (shard_dir(out, 1) / "junk.npz").exists()
    cfg.overwrite = True
    assert prepare_split(cfg, "train", out)["skipped_shards"] == 0


def test_bad_records_skip_lists_them_and_raise_names_them(tmp_path: Path, raw_dir: Path) -> None:
    bad = raw_dir / "training" / "training.tfrecord-00003-of-00004"
    invalid = womd_scene(50)
    invalid.agent_valid[invalid.predict_index[1], invalid.current_index] = False
    write_records(bad, [scene_to_scenario(s).SerializeToString() for s in (womd_scene(40), invalid)] + [b""])
    out = tmp_path / "data" / "womd" / "train"
    summary = prepare_split(_cfg(raw_dir, tmp_path, on_error="skip"), "train", out)
    assert (summary["records"], summary["scenes"], summary["refused"]) == (9, 7, 2)
    assert [(r["file"], r["record"], r["field"]) for r in summary["refused_records"]] == \
        [(str(bad), 1, "predict_index"), (str(bad), 2, None)]
    assert "zero-length record" in summary["refused_records"][1]["reason"]
    run = _prepare(tmp_path, f"data.raw_dir={raw_dir}", "overwrite=true", "~data.splits.val",
                   "~data.splits.test")
    assert run.returncode != 0
    assert f"{bad}: record 1, field 'predict_index'" in run.stderr
    assert not (shard_dir(out, 3) / SUCCESS).exists()


def test_sharded_runs_write_one_summary_per_machine(tmp_path: Path, raw_dir: Path) -> None:
    """`data.shard=i/n` writes summary-<i>-of-<n>.json (never summary.json); machines 0/2 and 1/2 together
    convert every file of every split exactly once."""
    data = tmp_path / "data" / "womd"
    files = {"train": sorted(p.name for p in (raw_dir / "training").iterdir()),
             "val": ["validation.tfrecord-00000-of-00001"], "test": ["testing.tfrecord-00000-of-00001"]}
    converted: dict[str, list[str]] = {split: [] for split in files}
    for i in range(2):
        run = _prepare(tmp_path, f"data.raw_dir={raw_dir}", f"data.shard={i}/2", "num_workers=1")
        assert run.returncode == 0, run.stderr
        for split, names in files.items():
            assert sorted(p.name for p in (data / split).glob("summary*.json")) == \
                [f"summary-{j}-of-2.json" for j in range(i + 1)], split
            summary = json.loads((data / split / f"summary-{i}-of-2.json").read_text())
            mine = [n for k, n in enumerate(names) if k % 2 == i]
            assert (summary["shard"], summary["files"], summary["shards"]) == (f"{i}/2", len(names), len(mine))
            done = sorted(read_shard_summary(d)["stats"]["file"] for d in (data / split).glob("shard-*"))
            new = [n for n in done if n not in converted[split]]
            assert new == mine and summary["skipped_shards"] == 0, split
            converted[split] += new
    assert {split: sorted(names) for split, names in converted.items()} == files
