"""Preprocessing cache: built by prepare.py, one sample per scene, consistent with the scenes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import run_script
from omegaconf import OmegaConf

from arma.data import iter_scenes
from arma.data.codes import POLYGON_TYPES, AgentType, SignalState
from arma.data.scene import DT
from arma.data.synthetic import make_scene
from arma.labels import META_ACTION_NAMES, NUM_META_ACTIONS, MetaAction, label_config, long_interval_labels
from arma.models import ModelConfig
from arma.models.encoders import PreviousToken, agent_features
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
    """Tokens, recon, labels and map inputs agree with each other and with the scene they were cut from."""
    cache = _cache(sumo_tiny_val)
    cfg = OmegaConf.load(cache / "config.yaml")
    labels_cfg = label_config(OmegaConf.to_container(cfg.labels))
    map_cfg = MapTokenConfig(**cfg.preprocess.map)
    long_seen, signalled_tokens, lit = set(), 0, 0
    for scene, path in zip(iter_scenes(sumo_tiny_val), sample_files(cache), strict=True):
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
            np.testing.assert_array_equal(s["long_label"], long_interval_labels(labels, labels_cfg))
            long_seen.update(s["long_label"].tolist())
            k = s["map_type"].shape[0]
            assert s["map_points"].shape == (k, 10, 2) and s["map_signal"].shape == (t, k)
            assert np.allclose(s["map_points"][:, 5], 0.0)
            # Which feature each token was cut from (not stored): recompute, check it is the same token set.
            tok = map_tokens(scene, map_cfg)
            np.testing.assert_array_equal(tok.pose, s["map_pose"])
            # Every piece of a signalled lane carries that lane's state per frame; every other token UNKNOWN.
            column = {int(lane): j for j, lane in enumerate(scene.signal_lane_id)}
            want = np.full((t, k), SignalState.UNKNOWN, np.int8)
            for i, f in enumerate(tok.feature):
                if int(scene.map_id[f]) in column:
                    want[:, i] = scene.signal_state[:, column[int(scene.map_id[f])]]
                    signalled_tokens += 1
            np.testing.assert_array_equal(s["map_signal"], want)
            lit += int((want != SignalState.UNKNOWN).sum())
    assert signalled_tokens > 0 and lit > 0  # the data exercises signals
    assert len(long_seen - {MetaAction.IGNORE}) >= 2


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
    """Mapped back with their poses, a feature's pieces lie on it, chain end to end and cover its whole length."""
    scene = make_scene(num_map_features=24, points_per_feature=40, seed=2)
    tok = map_tokens(scene, MapTokenConfig(num_points=8, segment_length=15.0))
    c, s = np.cos(tok.pose[:, 2]), np.sin(tok.pose[:, 2])
    world_x = tok.pose[:, None, 0] + c[:, None] * tok.points[..., 0] - s[:, None] * tok.points[..., 1]
    world_y = tok.pose[:, None, 1] + s[:, None] * tok.points[..., 0] + c[:, None] * tok.points[..., 1]
    world = np.stack([world_x, world_y], axis=-1)  # [K, P, 2]
    for k in range(tok.feature.shape[0]):
        poly = scene.polyline(int(tok.feature[k]))[:, :2]
        closed = int(tok.type[k]) in POLYGON_TYPES
        assert _distance_to_polyline(world[k], poly, closed).max() < 1e-3
    lengths = tok.attr[:, 1]
    assert lengths.max() <= 15.0 + 1e-3
    assert np.all(np.abs(tok.points[:, 4]) < 1e-5)  # origin at the midpoint (index P // 2)
    assert np.array_equal(np.unique(tok.feature), np.arange(scene.map_type.shape[0]))
    for f in range(scene.map_type.shape[0]):
        poly = scene.polyline(f)[:, :2].astype(np.float64)
        if int(scene.map_type[f]) in POLYGON_TYPES and poly.shape[0] > 2:
            poly = np.concatenate([poly, poly[:1]])  # walked closed
        pieces = np.flatnonzero(tok.feature == f)
        assert np.all(np.diff(pieces) == 1)  # in order along the feature
        np.testing.assert_allclose(world[pieces[0], 0], poly[0], atol=1e-3)
        np.testing.assert_allclose(world[pieces[-1], -1], poly[-1], atol=1e-3)
        np.testing.assert_allclose(world[pieces[1:], 0], world[pieces[:-1], -1], atol=1e-3)
        length = np.linalg.norm(np.diff(poly, axis=0), axis=1).sum()
        assert abs(lengths[pieces].sum() - length) < 1e-3 * max(length, 1.0)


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
    """Per-class frame, scene and long-interval counts and token counts match the cached samples, class by class."""
    cache = _cache(sumo_tiny_val)
    stats = dataset_statistics(cache)
    frames, scenes, long = (np.zeros(NUM_META_ACTIONS, np.int64) for _ in range(3))
    tokens = np.zeros(stats["tokens"]["vocab_size"], np.int64)
    total = 0
    for path in sample_files(cache):
        with np.load(path) as s:
            labels, li, tok = s["meta_action"], s["long_label"], s["tokens"]
            total += labels.size
            per_class = np.bincount(labels[labels >= 0], minlength=NUM_META_ACTIONS)
            frames += per_class
            scenes += per_class > 0
            long += np.bincount(li[li >= 0], minlength=NUM_META_ACTIONS)
            tokens += np.bincount(tok[tok >= 0].astype(np.int64), minlength=tokens.size)
    by_name = lambda counts: dict(zip(META_ACTION_NAMES, counts.tolist(), strict=True))  # noqa: E731
    assert stats["frames_per_class"] == by_name(frames)
    assert stats["scenes_with_class"] == by_name(scenes)
    assert stats["long_interval_labels"] == by_name(long)
    assert int(frames.sum()) + stats["ignored_frames"] == total
    assert stats["tokens"]["counts"] == tokens.tolist() and stats["tokens"]["total"] == int(tokens.sum())
    assert stats["tokens"]["used"] == int((tokens > 0).sum())
    assert stats["tokens"]["used"] + stats["tokens"]["never_used"] == stats["tokens"]["vocab_size"]
    assert stats["frames_per_class"]["keep_lane"] > 0 and stats["frames_per_class"]["stationary"] > 0
    assert len(set(frames.tolist())) > 2  # distinct counts, so a permutation of the names would show


def test_cache_is_byte_identical_across_runs(tmp_path: Path) -> None:
    """Two prepare.py runs with the same config into fresh folders write the same cache, byte for byte.

    Every file under ``cache-<key>`` is compared, markers included: the shard markers hold only the member
    list and sample counts, no timing (the wall-clock seconds are in ``<split>/summary.json``, outside).
    """
    caches = []
    for run in ("a", "b"):
        root = tmp_path / run
        run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={root}", "~data.splits.train",
                   "~data.splits.test", f"hydra.run.dir={root}/hydra")
        caches.append(_cache(root / "sumo_tiny" / "val"))
    assert caches[0].name == caches[1].name
    files = [sorted(p.relative_to(cache) for p in cache.rglob("*") if p.is_file()) for cache in caches]
    assert files[0] == files[1]
    assert sum(p.suffix == ".npz" for p in files[0]) == len(sample_files(caches[0])) > 0
    for rel in files[0]:
        assert (caches[0] / rel).read_bytes() == (caches[1] / rel).read_bytes(), rel


def test_previous_token_input_is_the_token_the_states_were_built_from(sumo_tiny_val: Path) -> None:
    """``model.prev_token`` reads the token of step t-1 -> t off the reconstructed states; on real samples it is the
    cached token wherever the speed was not clamped at 0 within the step (then the visible deceleration is smaller)."""
    encoder = PreviousToken(ModelConfig(prev_token=True))
    compared = 0
    for path in sample_files(_cache(sumo_tiny_val)):
        with np.load(path) as s:
            state, valid = torch.from_numpy(s["recon_state"])[None], torch.from_numpy(s["recon_valid"])[None]
            size = torch.from_numpy(s["agent_size"].astype(np.float32))[None]
            read = encoder.tokens(agent_features(state, size, valid, DT))[0]  # [N, T]
            tokens = torch.from_numpy(s["tokens"].astype(np.int64))
        has_previous = torch.cat((torch.zeros_like(valid[0, :, :1]), valid[0, :, :-1]), 1) & valid[0]
        assert torch.equal(read == encoder.none, ~has_previous)
        step = (tokens[:, :-1] >= 0) & valid[0, :, 1:] & valid[0, :, :-1] & (state[0, :, 1:, 3] > 0.0)
        assert torch.equal(read[:, 1:][step], tokens[:, :-1][step])
        compared += int(step.sum())
    assert compared > 5_000


def test_a_regenerated_scene_shard_gets_a_new_cache(sumo_tiny_root: Path, tmp_path: Path) -> None:
    """Scenes rewritten under another data config (same cache key) are cached again, not served from the old cache."""
    import shutil

    root = tmp_path / "data"
    shutil.copytree(sumo_tiny_root / "sumo_tiny", root / "sumo_tiny")
    val = root / "sumo_tiny" / "val"
    before = len(sample_files(_cache(val)))
    run_script("prepare.py", "data=sumo_tiny", f"paths.data_dir={root}", "data.window.egos_per_window=1",
               "~data.splits.train", "~data.splits.test", f"hydra.run.dir={tmp_path}/hydra")
    scenes = [s.scenario_id for s in iter_scenes(val)]
    samples = [str(np.load(p)["scenario_id"]) for p in sample_files(_cache(val))]
    assert samples == scenes and len(scenes) < before
    summary = json.loads((val / "summary.json").read_text())
    assert summary["cache"]["skipped_shards"] == 0
