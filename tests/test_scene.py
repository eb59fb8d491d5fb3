"""Scene schema: every SceneError case, lossless save / load, deterministic bytes."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from arma.data import IdLists, Scene, SceneError
from arma.data.scene import HEADING, X
from arma.data.synthetic import make_scene


def test_synthetic_scene_is_valid() -> None:
    scene = make_scene(num_agents=10, num_map_features=30)
    assert scene.validate() is scene
    assert scene.agent_state.shape == (10, 91, 9)


def _set(name: str, value: object) -> Callable[[Scene], None]:
    return lambda s: setattr(s, name, value)


def _nan_state(s: Scene) -> None:
    s.agent_state[1, 5, X] = np.nan
    s.agent_valid[1, 5] = True


def _heading(s: Scene) -> None:
    s.agent_state[0, 3, HEADING] = 4.0


def _dangling(s: Scene) -> None:
    lists = s.map_exit.to_lists()
    lists[0].append(99999)
    s.map_exit = IdLists.from_lists(lists)


def _ego_invalid(s: Scene) -> None:
    s.agent_valid[s.ego_index, s.current_index] = False


def _bad_offsets(s: Scene) -> None:
    s.map_offsets = s.map_offsets.copy()
    s.map_offsets[-1] += 1


CASES = [
    ("agent_state", "dtype", _set("agent_state", np.zeros((8, 91, 9), np.float64))),
    ("agent_state", "NaN", _nan_state),
    ("agent_state", "heading", _heading),
    ("agent_state", "shape", lambda s: setattr(s, "agent_state", s.agent_state[:, :50])),
    ("agent_valid", "shape", lambda s: setattr(s, "agent_valid", s.agent_valid[:, :50])),
    ("agent_type", "unknown codes", lambda s: s.agent_type.__setitem__(0, 9)),
    ("agent_id", "no agents", lambda s: (setattr(s, "agent_id", np.zeros(0, np.int64)))),
    ("agent_id", "not unique", lambda s: s.agent_id.__setitem__(1, s.agent_id[0])),
    ("map_type", "unknown codes", lambda s: s.map_type.__setitem__(0, 4)),
    ("map_exit", "dangling", _dangling),
    ("map_offsets", "K+1", _bad_offsets),
    ("map_points", "NaN", lambda s: s.map_points.__setitem__((0, 0), np.inf)),
    ("map_id", "not unique", lambda s: s.map_id.__setitem__(1, s.map_id[0])),
    ("signal_state", "unknown codes", lambda s: s.signal_state.__setitem__((0, 0), 12)),
    ("signal_lane_id", "dangling", lambda s: s.signal_lane_id.__setitem__(0, -5)),
    ("ego_index", "not valid at the current frame", _ego_invalid),
    ("ego_index", "outside", _set("ego_index", 100)),
    ("predict_index", "agent indices", _set("predict_index", np.array([0, 0], np.int64))),
    ("timestamps", "increasing", lambda s: s.timestamps.__setitem__(5, 0.0)),
    ("current_index", "outside", _set("current_index", 91)),
    ("scenario_id", "non-empty", _set("scenario_id", "")),
    ("extras.bad", "extras", lambda s: s.extras.__setitem__("bad", np.array([object()], dtype=object))),
]


@pytest.mark.parametrize(("field", "words", "corrupt"), CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_scene_error_names_scene_and_field(field: str, words: str, corrupt: Callable[[Scene], None]) -> None:
    scene = make_scene(scenario_id="sc-42")
    corrupt(scene)
    with pytest.raises(SceneError) as err:
        scene.validate(source="file.npz")
    assert err.value.field == field
    assert words in err.value.reason
    assert f"scene {scene.scenario_id!r}" in str(err.value) and "file.npz" in str(err.value)


def test_predict_track_invalid_at_current_frame_is_refused() -> None:
    scene = make_scene()
    scene.agent_valid[scene.predict_index[-1], scene.current_index] = False
    with pytest.raises(SceneError, match="tracks to predict"):
        scene.validate()


def test_save_load_round_trip_is_lossless(tmp_path: Path) -> None:
    scene = make_scene(num_agents=12, num_map_features=40, seed=3)
    scene.extras["note"] = np.array(["a", "bc"])
    scene.extras["lanes"] = np.arange(6, dtype=np.int64).reshape(2, 3)
    scene.save(tmp_path / "s.npz")
    loaded = Scene.load(tmp_path / "s.npz").validate()
    assert loaded.equals(scene)
    assert loaded.map_entry.to_lists() == scene.map_entry.to_lists()
    assert loaded.extras["note"].tolist() == ["a", "bc"]
    assert isinstance(loaded.current_index, int) and isinstance(loaded.scenario_id, str)


def test_save_is_byte_deterministic_and_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Equal scenes give equal bytes (every zip member stamped 1980-01-01, not the clock); a save that fails
    halfway leaves the old file whole."""
    scene = make_scene(seed=5)
    scene.save(tmp_path / "a.npz")
    scene.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]
    with zipfile.ZipFile(tmp_path / "a.npz") as zf:
        members = zf.infolist()
    assert len(members) == len(scene.to_arrays())
    assert {m.date_time for m in members} == {(1980, 1, 1, 0, 0, 0)}
    assert {m.compress_type for m in members} == {zipfile.ZIP_STORED}

    old = (tmp_path / "a.npz").read_bytes()
    real_writestr, written = zipfile.ZipFile.writestr, []

    def fail_after_three(self: zipfile.ZipFile, info: zipfile.ZipInfo, data: bytes) -> None:
        if len(written) == 3:
            raise OSError("disk full")
        real_writestr(self, info, data)
        written.append(info)

    monkeypatch.setattr(zipfile.ZipFile, "writestr", fail_after_three)
    with pytest.raises(OSError, match="disk full"):
        make_scene(seed=6).save(tmp_path / "a.npz")
    assert len(written) == 3  # the new content was partly written before the failure
    assert (tmp_path / "a.npz").read_bytes() == old
    assert Scene.load(tmp_path / "a.npz").equals(scene)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temp file left behind


def test_equals_detects_a_changed_value() -> None:
    a, b = make_scene(seed=1), make_scene(seed=1)
    assert a.equals(b)
    b.agent_state[0, 0, X] += 1e-3
    assert not a.equals(b)


def test_shard_file_names_are_safe(tmp_path: Path) -> None:
    from arma.data.split import ShardWriter, iter_scenes

    writer = ShardWriter(tmp_path / "split" / "shard-00000")
    writer.write(make_scene(scenario_id="../../escape/me"))
    writer.commit({})
    assert [p.parent for p in (tmp_path / "split").rglob("*.npz")] == [tmp_path / "split" / "shard-00000"]
    assert [s.scenario_id for s in iter_scenes(tmp_path / "split")] == ["../../escape/me"]
