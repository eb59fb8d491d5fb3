"""Sim-agents submission export: shard names, metadata, exact read-back, refused inputs."""

from __future__ import annotations

import tarfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from arma.data.scene import Scene
from arma.data.womd.fixtures import womd_scene
from arma.data.womd.proto import sim_agents_submission_pb2 as pb
from arma.data.womd.submission import (
    Rollouts,
    SubmissionMetadata,
    check_submission,
    package_submission,
    read_rollouts,
    read_submission,
    submission_object_ids,
    write_submission,
)

META = SubmissionMetadata(account_name="me@example.com", unique_method_name="arma", authors=("A. Author",),
                          affiliation="Lab", description="ARMA rollouts", method_link="https://example.com",
                          num_model_parameters="7M", acknowledge_complies_with_closed_loop_requirement=True)


def _rollouts(seed: int, num_rollouts: int = 4, num_objects: int = 3) -> Rollouts:
    rng = np.random.default_rng(seed)
    x, y, z, h = rng.normal(size=(4, num_rollouts, num_objects, 80)).astype(np.float32)
    return Rollouts(f"scen{seed}", np.arange(num_objects, dtype=np.int64) * 10 + seed, x, y, z, h)


def test_sharded_submission_round_trip(tmp_path: Path) -> None:
    items = [_rollouts(seed) for seed in range(5)]
    paths = write_submission(tmp_path / "out" / "submission", items, META, num_shards=2)
    assert [p.name for p in paths] == [f"submission.binproto-0000{i}-of-00002" for i in (0, 1)]
    shard = read_submission(paths[1])
    assert shard.submission_type == pb.SimAgentsChallengeSubmission.SIM_AGENTS_SUBMISSION
    assert (shard.account_name, shard.unique_method_name, list(shard.authors)) == ("me@example.com", "arma",
                                                                                  ["A. Author"])
    assert shard.num_model_parameters == "7M" and shard.acknowledge_complies_with_closed_loop_requirement
    assert shard.HasField("uses_lidar_data") and not shard.uses_lidar_data
    assert [r.scenario_id for r in shard.scenario_rollouts] == ["scen2", "scen3", "scen4"]
    traj = shard.scenario_rollouts[0].joint_scenes[1].simulated_trajectories[2]
    assert traj.object_id == 22 and len(traj.center_x) == 80
    assert traj.heading[7] == items[2].heading[1, 2, 7]
    back = list(read_rollouts(paths))
    assert [b.scenario_id for b in back] == [i.scenario_id for i in items]
    for got, want in zip(back, items, strict=True):
        np.testing.assert_array_equal(got.object_id, want.object_id)
        for name in ("x", "y", "z", "heading"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))


def test_streamed_shard_equals_the_whole_message(tmp_path: Path) -> None:
    items = [_rollouts(seed) for seed in range(2)]
    (path,) = write_submission(tmp_path / "s", items, META)
    whole = META.to_proto()
    whole.scenario_rollouts.extend([i.to_proto() for i in items])
    assert read_submission(path) == whole


def test_object_ids_are_the_agents_valid_now() -> None:
    scene = womd_scene(0, num_agents=10)
    scene.agent_valid[4, scene.current_index] = False
    ids = submission_object_ids(scene)
    assert 4 * 7 + 1 not in ids.tolist() and ids.size == 9


@pytest.mark.parametrize(("change", "match"), [
    ({"x": np.zeros((4, 3, 79), np.float32)}, "field 'x': shape"),
    ({"object_id": np.array([1, 1, 2])}, "unique"),
    ({"heading": np.full((4, 3, 80), np.nan, np.float32)}, "NaN"),
    ({"z": np.zeros((2, 3, 80), np.float32)}, "2 rollouts"),
])
def test_bad_rollouts_are_refused(tmp_path: Path, change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_submission(tmp_path / "s", [replace(_rollouts(0), **change)], META)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("change", "match"), [
    ({"account_name": ""}, "account_name"),
    ({"num_model_parameters": "seven"}, "num_model_parameters"),
    ({"acknowledge_complies_with_closed_loop_requirement": False}, "closed_loop"),
])
def test_bad_metadata_is_refused(tmp_path: Path, change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_submission(tmp_path / "s", [_rollouts(0)], replace(META, **change))


def test_package(tmp_path: Path) -> None:
    paths = write_submission(tmp_path / "submission", [_rollouts(s) for s in range(3)], META, num_shards=3)
    tar = package_submission(paths, tmp_path / "submission.tar.gz")
    with tarfile.open(tar) as t:
        assert sorted(t.getnames()) == [p.name for p in paths]


def _scene_rollouts(scene_seed: int, num_rollouts: int = 32) -> tuple[Scene, Rollouts]:
    scene = womd_scene(scene_seed)
    ids = submission_object_ids(scene)
    x, y, z, h = np.zeros((4, num_rollouts, ids.size, 80), np.float32)
    return scene, Rollouts(scene.scenario_id, ids[::-1].copy(), x, y, z, h)


def test_check_submission_accepts_a_sound_one_and_names_each_fault(tmp_path: Path) -> None:
    (a, ra), (b, rb) = _scene_rollouts(1), _scene_rollouts(2)
    scenes = {s.scenario_id: s for s in (a, b)}
    paths = write_submission(tmp_path / "ok" / "arma", [ra, rb], META, num_shards=2)
    assert check_submission(paths, scenes) == 2
    assert check_submission(paths[:1], scenes) == 1
    faults = {
        "twice": ([ra, ra], f"scenario {a.scenario_id!r} twice"),
        "unknown": ([replace(ra, scenario_id="other")], "scenario 'other' is not in the split"),
        "objects": ([replace(ra, object_id=ra.object_id + 10_000)], "are not those valid at the current frame"),
        "rollouts": ([_scene_rollouts(1, num_rollouts=8)[1]], "8 rollouts, expected 32"),
    }
    for name, (items, match) in faults.items():
        bad = write_submission(tmp_path / name / "arma", items, META)
        with pytest.raises(ValueError, match=match) as err:
            check_submission(bad, scenes)
        assert str(err.value).startswith(f"{bad[0]}: ")
    shard = read_submission(paths[0])
    shard.account_name = ""
    (tmp_path / "meta.binproto").write_bytes(shard.SerializeToString())
    with pytest.raises(ValueError, match="account_name is required"):
        check_submission([tmp_path / "meta.binproto"], scenes)
