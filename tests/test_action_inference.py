"""Action vocabulary, token inference (exact recovery, gaps, late agents, standstill, noisy pedestrians),
batching, statistics and round-trip quality."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from arma.data.codes import AgentType
from arma.data.scene import DT, HEADING, VX, VY, Scene, X, Y
from arma.data.synthetic import make_scene
from arma.kinematics import (
    NO_TOKEN,
    ActionVocab,
    AgentTracks,
    TokensConfig,
    VocabConfig,
    axis_bins,
    infer_actions,
    rollout,
    tokens_config,
)
from arma.kinematics.quality import roundtrip_errors
from arma.kinematics.stats import ACC_OUTLIER, PERCENTILES, action_statistics

CONFIG = Path(__file__).resolve().parents[1] / "conf" / "tokens" / "ctra.yaml"
CFG = tokens_config()
VOCAB = ActionVocab.from_config(CFG.vocab)
T = 91


def write_track(scene: Scene, i: int, states: np.ndarray, valid: np.ndarray, kind: AgentType) -> None:
    """Overwrite agent i of ``scene`` with (x, y, θ, v) states [T, 4]."""
    s = scene.agent_state[i]
    s[:, X], s[:, Y] = states[:, 0], states[:, 1]
    s[:, HEADING] = np.remainder(states[:, 2] + np.pi, 2 * np.pi) - np.pi
    s[:, VX], s[:, VY] = states[:, 3] * np.cos(states[:, 2]), states[:, 3] * np.sin(states[:, 2])
    s[~valid] = 0.0
    scene.agent_valid[i] = valid
    scene.agent_type[i] = kind


def random_tokens(rng: np.random.Generator, v0: float, steps: int) -> np.ndarray:
    """A plausible token sequence [steps]: acceleration and yaw-rate bins random-walk, speed kept in [2, 20]."""
    acc_bins, n_yaw = VOCAB.acc_bins.double().numpy(), VOCAB.n_yaw
    ia, iw, v = int(np.argmin(np.abs(acc_bins))), n_yaw // 2, v0
    out = []
    for _ in range(steps):
        ia = int(np.clip(ia + rng.integers(-2, 3), 0, VOCAB.n_acc - 1))
        if v + acc_bins[ia] * DT < 2.0:
            ia = max(ia, int(np.searchsorted(acc_bins, 1.0)))
        if v + acc_bins[ia] * DT > 20.0:
            ia = min(ia, int(np.searchsorted(acc_bins, -1.0)))
        iw = int(np.clip(iw + rng.integers(-2, 3), 4, n_yaw - 5))
        out.append(ia * n_yaw + iw)
        v = max(v + acc_bins[ia] * DT, 0.0)
    return np.asarray(out, np.int64)


def integrate(start: np.ndarray, tokens: np.ndarray) -> np.ndarray:
    """States [len(tokens) + 1, 4] from a start state [4] under ``tokens``."""
    controls = VOCAB.decode_controls(torch.from_numpy(tokens)).double()
    states = rollout(torch.from_numpy(start), controls, DT).numpy()
    return np.concatenate([start[None], states])


def token_scene(num_agents: int, seed: int) -> tuple[Scene, np.ndarray]:
    """Vehicles driving known tokens; agent 1 appears late (frame 30), agent 2 has a gap (frames 40-44)."""
    rng = np.random.default_rng(seed)
    scene = make_scene(num_agents, seed=seed)
    truth = np.full((num_agents, T), NO_TOKEN, np.int64)
    for i in range(num_agents):
        first = 30 if i == 1 else 0
        start = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-np.pi, np.pi),
                          rng.uniform(4.0, 14.0)])
        tokens = random_tokens(rng, start[3], T - 1 - first)
        states = np.zeros((T, 4))
        states[first:] = integrate(start, tokens)
        valid = np.arange(T) >= first
        if i == 2:
            valid[40:45] = False
        write_track(scene, i, states, valid, AgentType.VEHICLE)
        truth[i, first:T - 1] = tokens
    pair = scene.agent_valid[:, :-1] & scene.agent_valid[:, 1:]
    truth[:, :-1][~pair] = NO_TOKEN
    return scene, truth


def logged_states(scene: Scene) -> np.ndarray:
    """(x, y, θ, v) [N, T, 4] of the log."""
    s = scene.agent_state
    return np.stack([s[..., X], s[..., Y], s[..., HEADING], np.hypot(s[..., VX], s[..., VY])], -1)


# --- configuration and vocabulary -------------------------------------------------------------------


def test_yaml_matches_defaults() -> None:
    assert tokens_config(OmegaConf.load(CONFIG)) == TokensConfig()
    with pytest.raises(KeyError):
        tokens_config({"vocab": {"n_bins": 3}})


def test_axis_bins() -> None:
    uniform = axis_bins(-2.0, 2.0, 5, 1.0)
    assert uniform.tolist() == [-2.0, -1.0, 0.0, 1.0, 2.0]
    dense = axis_bins(-1.6, 1.6, 33, 2.0)
    assert dense[16].item() == 0.0 and dense[17].item() == pytest.approx(1.6 / 256)
    torch.testing.assert_close(dense, -dense.flip(0))
    lopsided = axis_bins(-6.0, 3.0, 10, 1.0)
    assert 0.0 in lopsided.tolist() and lopsided[0].item() == -6.0 and lopsided[-1].item() == 3.0
    assert torch.all(torch.diff(lopsided) > 0)
    with pytest.raises(ValueError):
        axis_bins(0.5, 2.0, 5, 1.0)


def test_vocab_round_trips_and_nearest_bin() -> None:
    tokens = torch.arange(VOCAB.size)
    acc, yaw = VOCAB.decode(tokens)
    assert torch.equal(VOCAB.encode(acc, yaw), tokens)
    assert torch.equal(VOCAB.encode_controls(VOCAB.decode_controls(tokens).double()), tokens)
    assert VOCAB.size == CFG.vocab.n_acc * CFG.vocab.n_yaw == 825
    assert VOCAB.decode_controls(torch.tensor(VOCAB.zero_token)).tolist() == [0.0, 0.0]
    gen = torch.Generator().manual_seed(0)
    values = (torch.rand(500, 2, generator=gen, dtype=torch.float64) - 0.5) * torch.tensor([16.0, 4.0])
    got = VOCAB.decode_controls(VOCAB.encode_controls(values)).double()
    brute_acc = VOCAB.acc_bins.double()[torch.argmin((values[:, :1] - VOCAB.acc_bins.double()).abs(), 1)]
    brute_yaw = VOCAB.yaw_bins.double()[torch.argmin((values[:, 1:] - VOCAB.yaw_bins.double()).abs(), 1)]
    torch.testing.assert_close(got, torch.stack([brute_acc, brute_yaw], -1))
    assert VOCAB.encode(torch.tensor(100.0), torch.tensor(-100.0)).item() == (VOCAB.n_acc - 1) * VOCAB.n_yaw


def test_vocab_is_deterministic_and_buffers_only() -> None:
    again = ActionVocab.from_config(VocabConfig())
    assert all(torch.equal(a, b) for a, b in zip(VOCAB.buffers(), again.buffers(), strict=True))
    assert list(VOCAB.parameters()) == [] and set(VOCAB.state_dict()) == {"acc_bins", "yaw_bins"}


# --- inference --------------------------------------------------------------------------------------


def test_recovers_known_tokens_exactly() -> None:
    scene, truth = token_scene(12, seed=3)
    labels = infer_actions(scene, VOCAB, CFG)
    assert labels.tokens.dtype == np.int64 and labels.tokens.shape == (12, T)
    assert labels.states.dtype == np.float32 and labels.states.shape == (12, T, 4)
    np.testing.assert_array_equal(labels.tokens, truth)
    np.testing.assert_array_equal(labels.valid, scene.agent_valid)
    log = logged_states(scene)
    err = np.abs(labels.states - log)[scene.agent_valid]
    err[:, 2] = np.abs(np.remainder(err[:, 2] + np.pi, 2 * np.pi) - np.pi)
    assert err.max() < 1e-4


def test_late_agent_and_gap() -> None:
    scene, _ = token_scene(4, seed=5)
    labels = infer_actions(scene, VOCAB, CFG)
    log = logged_states(scene)
    late, gap = 1, 2
    assert np.all(labels.tokens[late, :30] == NO_TOKEN) and np.all(labels.tokens[late, 30:90] >= 0)
    assert np.all(labels.states[late, :30] == 0.0) and not labels.valid[late, :30].any()
    np.testing.assert_array_equal(labels.states[late, 30], log[late, 30])  # starts from the log
    assert np.all(labels.tokens[gap, 39:45] == NO_TOKEN) and labels.tokens[gap, 45] >= 0
    np.testing.assert_array_equal(labels.states[gap, 45], log[gap, 45])  # re-initialised after the gap
    assert np.all(labels.tokens[:, -1] == NO_TOKEN)


def test_stationary_vehicle_keeps_zero_token_and_heading() -> None:
    scene = make_scene(2, seed=0)
    still = np.zeros((T, 4))
    still[:, :3] = [10.0, -4.0, 2.5]
    write_track(scene, 0, still, np.ones(T, bool), AgentType.VEHICLE)
    rng = np.random.default_rng(0)
    jitter = still.copy()
    jitter[:, :2] += rng.normal(0.0, 0.01, (T, 2))  # 1 cm tracking noise
    write_track(scene, 1, jitter, np.ones(T, bool), AgentType.VEHICLE)
    labels = infer_actions(scene, VOCAB, CFG)
    assert np.all(labels.tokens[0, :-1] == VOCAB.zero_token)
    np.testing.assert_allclose(labels.states[0], np.broadcast_to(still, (T, 4)), atol=1e-6)
    assert np.abs(labels.states[1, :, 2] - 2.5).max() < 0.02  # heading stays put
    assert labels.states[1, :, 3].max() < 0.1
    assert np.linalg.norm(labels.states[1, :, :2] - still[:, :2], axis=-1).max() < 0.05


def test_noisy_pedestrian_follows_its_path_not_its_heading() -> None:
    rng = np.random.default_rng(1)
    scene = make_scene(2, seed=0)
    walk = np.zeros((T, 4))
    direction = 0.8
    t = np.arange(T) * DT
    walk[:, 0], walk[:, 1] = 1.4 * t * math.cos(direction), 1.4 * t * math.sin(direction)
    walk[:, 2], walk[:, 3] = direction, 1.4
    noisy = walk.copy()
    noisy[:, :2] += rng.normal(0.0, 0.03, (T, 2))
    noisy[:, 2] += rng.normal(0.0, 0.5, T)  # heading noise of a pedestrian tracker
    noisy[:, 3] += rng.normal(0.0, 0.3, T)
    write_track(scene, 0, noisy, np.ones(T, bool), AgentType.PEDESTRIAN)
    standing = np.zeros((T, 4))
    standing[:, 2] = 1.0 + rng.normal(0.0, 0.5, T)
    write_track(scene, 1, standing, np.ones(T, bool), AgentType.PEDESTRIAN)
    labels = infer_actions(scene, VOCAB, CFG)
    rec = labels.states[0]
    assert np.linalg.norm(rec[:, :2] - walk[:, :2], axis=-1).mean() < 0.05
    assert np.abs(rec[:, 2] - direction).mean() < 0.05
    assert np.abs(rec[:, 3] - 1.4).mean() < 0.15
    yaw = VOCAB.decode(torch.from_numpy(labels.tokens[0, :-1]))[1].numpy()
    assert np.median(np.abs(yaw)) < 0.4  # the raw headings would need ~1 rad/s of jitter
    assert np.all(labels.states[1, :, 2] == labels.states[1, 0, 2])  # a standing pedestrian does not spin
    assert np.all(labels.states[1, :, :2] == 0.0)


def test_batch_of_scenes_matches_single_scenes() -> None:
    first, _ = token_scene(5, seed=7)
    second = make_scene(8, seed=8)
    batch = infer_actions([first, second], VOCAB, CFG)
    assert batch.tokens.shape == (2, 8, T) and batch.states.shape == (2, 8, T, 4)
    for b, scene in enumerate((first, second)):
        single = infer_actions(scene, VOCAB, CFG)
        n = scene.num_agents
        np.testing.assert_array_equal(batch.tokens[b, :n], single.tokens)
        np.testing.assert_allclose(batch.states[b, :n], single.states, atol=1e-5)
    assert np.all(batch.tokens[0, 5:] == NO_TOKEN) and not batch.valid[0, 5:].any()
    stacked = AgentTracks.from_scenes([first, second])
    np.testing.assert_array_equal(infer_actions(stacked, VOCAB, CFG).tokens, batch.tokens)


def test_frame_period_must_match_the_config() -> None:
    scene = make_scene(2, seed=0)
    scene.timestamps = scene.timestamps * 2.0
    with pytest.raises(ValueError, match="frame period"):
        infer_actions(scene, VOCAB, CFG)


# --- statistics and round-trip quality ----------------------------------------------------------------


def test_action_statistics_of_token_tracks() -> None:
    """Percentiles of tracks driven by known tokens are the percentiles of those tokens' controls."""
    scene, truth = token_scene(6, seed=11)
    acc, yaw = (c.double().numpy() for c in VOCAB.decode(torch.from_numpy(truth[truth >= 0])))
    vehicle = action_statistics([scene])["vehicle"]
    assert (vehicle["count"], vehicle["moving"]) == (acc.size, acc.size)  # speeds stay in [2, 20] m/s
    for name, controls in (("acc", acc), ("yaw", yaw)):
        assert list(vehicle[name]) == ["p0.1", "p1", "p50", "p99", "p99.9"]
        np.testing.assert_allclose(list(vehicle[name].values()), np.percentile(controls, PERCENTILES), atol=1e-4,
                                   err_msg=name)
    assert vehicle["acc_outliers"] == pytest.approx(np.mean(np.abs(acc) > ACC_OUTLIER))
    stats = action_statistics([scene, make_scene(8, seed=1)])
    assert stats["vehicle"]["count"] > acc.size
    assert stats["pedestrian"]["acc"]["p50"] == 0.0  # make_scene pedestrians walk at constant speed


def test_roundtrip_errors_bounds() -> None:
    scenes = [make_scene(16, seed=s) for s in range(2)]
    errors = roundtrip_errors(scenes, VOCAB, CFG)
    assert set(errors) == {"vehicle", "pedestrian", "cyclist"}
    for kind in errors.values():
        assert kind["ade"] < 0.01 and kind["fde"] < 0.02 and kind["heading"] < 0.005
    token_errors = roundtrip_errors([token_scene(6, seed=13)[0]], VOCAB, CFG)
    assert token_errors["vehicle"]["fde"] < 1e-4
