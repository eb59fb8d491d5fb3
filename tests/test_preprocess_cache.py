"""Preprocessing cache: built by prepare.py, one sample per scene, consistent with the scenes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import run_script

from arma.data import iter_scenes
from arma.data.codes import POLYGON_TYPES, AgentType
from arma.data.synthetic import make_scene
from arma.labels import MetaAction
from arma.preprocess.cache import sample_files
from arma.preprocess.map_tokens import MapTokenConfig, map_tokens
from arma.preprocess.stats import dataset_statistics

pytestmark = pytest.mark.slow


def _cache(split_dir: Path) -> Path:
    caches = sorted(split_dir.glob("cache-*"))
    assert len(caches) == 1, caches
    return caches[0]


def test_one_sample_per_scene_in_scene_order(sumo_tiny_val: Path) -> None:
    scenes = list(iter_scenes(sumo_tiny_val))
    files = sample_files(_cache(sumo_tiny_val))
    assert len(files) == len(scenes)
    summary = json.loads((sumo_tiny_val / "summary.json").read_text())
    assert summary["cache"]["samples"] == len(scenes)
    for scene, path in zip(scenes, files, strict=True):
        with np.load(path) as s:
            assert str(s["scenario_id"]) == scene.scenario_id
            assert int(s["agent_index"][0]) == scene.ego_index and int(s["ego_index"]) == 0


def test_sample_contents_are_consistent(sumo_tiny_val: Path) -> None:
    for path in sample_files(_cache(sumo_tiny_val)):
        with np.load(path) as s:
            n, t = s["agent_valid"].shape
            assert t == 91 and n <= 64 and s["tokens"].shape == (n, t)
            pair = s["agent_valid"][:, 1:] & s["agent_valid"][:, :-1]
            assert np.all((s["tokens"][:, :-1] >= 0) == pair)
            err = np.linalg.norm(s["recon_state"][..., :2] - s["log_state"][..., :2], axis=-1)[s["recon_valid"]]
            assert np.median(err) < 0.05
            labels = s["meta_action"]
            vehicle = s["agent_type"] == AgentType.VEHICLE
            assert np.all(labels[~vehicle] == MetaAction.IGNORE)
            assert np.all(labels[~s["agent_valid"]] == MetaAction.IGNORE)
            assert np.all(labels[vehicle][s["agent_valid"][vehicle]] >= 0)
            assert s["long_label"].shape == (n,)
            k = s["map_type"].shape[0]
            assert s["map_points"].shape == (k, 10, 2) and s["map_signal"].shape == (t, k)
            assert np.allclose(s["map_points"][:, 5], 0.0)


def _distance_to_polyline(pts: np.ndarray, poly: np.ndarray, closed: bool) -> np.ndarray:
    """Distance of points [n, 2] to a polyline [m, 2] (its segments). → [n]."""
    if closed:
        poly = np.concatenate([poly, poly[:1]])
    if poly.shape[0] == 1:
        return np.linalg.norm(pts - poly[0], axis=1)
    a, b = poly[:-1], poly[1:]
    ab = b - a
    u = np.clip(np.einsum("nmd,md->nm", pts[:, None] - a[None], ab) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
    return np.linalg.norm(pts[:, None] - (a[None] + u[..., None] * ab[None]), axis=-1).min(axis=1)


def test_map_tokens_reconstruct_the_polylines() -> None:
    scene = make_scene(num_map_features=24, points_per_feature=40, seed=2)
    tok = map_tokens(scene, MapTokenConfig(num_points=8, segment_length=15.0))
    c, s = np.cos(tok.pose[:, 2]), np.sin(tok.pose[:, 2])
    world_x = tok.pose[:, None, 0] + c[:, None] * tok.points[..., 0] - s[:, None] * tok.points[..., 1]
    world_y = tok.pose[:, None, 1] + s[:, None] * tok.points[..., 0] + c[:, None] * tok.points[..., 1]
    for k in range(tok.feature.shape[0]):
        poly = scene.polyline(int(tok.feature[k]))[:, :2]
        pts = np.stack([world_x[k], world_y[k]], axis=1)
        closed = int(tok.type[k]) in POLYGON_TYPES
        assert _distance_to_polyline(pts, poly, closed).max() < 1e-3
    lengths = tok.attr[:, 1]
    assert lengths.max() <= 15.0 + 1e-3
    assert np.all(np.abs(tok.points[:, 4]) < 1e-5)  # origin at the midpoint (index P // 2)


def test_changed_config_writes_a_new_cache(sumo_tiny_root: Path, tmp_path: Path) -> None:
    import shutil

    root = tmp_path / "data"
    shutil.copytree(sumo_tiny_root / "sumo_tiny", root / "sumo_tiny")
    run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={root}", "preprocess.max_agents=5",
               f"hydra.run.dir={tmp_path}/hydra")
    val = root / "sumo_tiny" / "val"
    caches = sorted(val.glob("cache-*"))
    assert len(caches) == 2
    new = [c for c in caches if "max_agents: 5" in (c / "config.yaml").read_text()]
    assert len(new) == 1
    for path in sample_files(new[0]):
        with np.load(path) as s:
            assert s["agent_valid"].shape[0] <= 5


def test_dataset_statistics_add_up(sumo_tiny_val: Path) -> None:
    cache = _cache(sumo_tiny_val)
    stats = dataset_statistics(cache)
    frames = total = tokens = 0
    for path in sample_files(cache):
        with np.load(path) as s:
            total += s["meta_action"].size
            frames += int((s["meta_action"] >= 0).sum())
            tokens += int((s["tokens"] >= 0).sum())
    assert sum(stats["frames_per_class"].values()) == frames
    assert frames + stats["ignored_frames"] == total
    assert stats["tokens"]["total"] == tokens
    assert stats["tokens"]["used"] + stats["tokens"]["never_used"] == stats["tokens"]["vocab_size"]
    assert stats["frames_per_class"]["keep_lane"] > 0 and stats["frames_per_class"]["stationary"] > 0
