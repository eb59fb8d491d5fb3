"""Model invariants: SE(2) invariance, causality, padding, config validation, hist_ma, RoPE relativity."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch
from helpers import random_injector

from arma.models import (
    FoundationModel,
    MetaActionInjector,
    MetaActionPredictor,
    ModelBatch,
    ModelConfig,
    ModelConfigError,
    model_config,
)
from arma.models.checkpoint import load_trained
from arma.models.encoders import LEADER_RANGE, agent_features, leader_features
from arma.models.fusion import nearest_map_tokens
from arma.models.random_batch import RandomSceneSizes, random_batch
from arma.models.rope import pair_geometry, pose_scores, rope_1d, rope_2d

SIZES = RandomSceneSizes(scenes=2, agents=4, frames=8, polylines=5, points=4, attr_dim=2)
NEIGHBORS = 4  # map_neighbors < SIZES.polylines: each agent-frame reads a strict subset of the map
TINY = dict(d_model=16, num_heads=2, num_env_layers=2, num_time_layers=2, num_meta_layers=2, d_a=11,
            map_points=SIZES.points, map_attr_dim=SIZES.attr_dim, dropout=0.0, max_frames=16, env_frame_chunk=3,
            agent_feature_frequencies=2, prev_token=False)


# model.prev_token on a 3 x 4 grid wide enough for the random scenes' accelerations and yaw rates
PREV_TOKEN = dict(prev_token=True, d_a=12, acc_bins=(-20.0, 0.0, 20.0), yaw_bins=(-8.0, -1.0, 1.0, 8.0))


def tiny_cfg(**overrides: object) -> ModelConfig:
    return ModelConfig(**{**TINY, **overrides})


def models(cfg: ModelConfig, seed: int = 0) -> tuple[FoundationModel, MetaActionPredictor, MetaActionInjector]:
    torch.manual_seed(seed)
    return (FoundationModel(cfg).double().eval(), MetaActionPredictor(cfg).double().eval(),
            random_injector(cfg).double().eval())


def meta_labels(batch: ModelBatch, d_c: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(-1, d_c, batch.agent_valid.shape, generator=g)


def all_outputs(found: FoundationModel, pred: MetaActionPredictor, inj: MetaActionInjector, batch: ModelBatch,
                meta: torch.Tensor) -> dict[str, torch.Tensor]:
    """Foundation logits, injected logits and meta-action logits of a batch."""
    with torch.no_grad():
        env = found.encode_env(batch)
        keys = batch.agent_keys()
        return {"found": found.decode_history(env, None, keys),
                "inject": found.decode_history(env, inj(meta), keys),
                "meta": pred(env, meta, keys)}


def se2(batch: ModelBatch, angle: float, shift: tuple[float, float]) -> ModelBatch:
    """The whole scene rotated by ``angle`` about the origin, then translated by ``shift``."""
    c, s = math.cos(angle), math.sin(angle)

    def move(pose: torch.Tensor) -> torch.Tensor:
        x, y, h = pose[..., 0], pose[..., 1], pose[..., 2]
        return torch.stack((c * x - s * y + shift[0], s * x + c * y + shift[1], h + angle), dim=-1)

    state = torch.cat((move(batch.agent_state[..., :3]), batch.agent_state[..., 3:]), dim=-1)
    return dataclasses.replace(batch, agent_state=state, map_pose=move(batch.map_pose))


@pytest.fixture
def scene() -> tuple[ModelConfig, ModelBatch]:
    cfg = tiny_cfg()
    return cfg, random_batch(SIZES, seed=3).cast(torch.float64)


def test_logits_shapes(scene: tuple[ModelConfig, ModelBatch]) -> None:
    cfg, batch = scene
    out = all_outputs(*models(cfg), batch, meta_labels(batch, cfg.d_c))
    b, n, t = batch.agent_valid.shape
    assert out["found"].shape == (b, n, t, cfg.d_a) and out["meta"].shape == (b, n, t, cfg.d_c)
    assert all(torch.isfinite(v).all() for v in out.values())


@pytest.mark.parametrize(("dtype", "atol"), [(torch.float64, 1e-12), (torch.float32, 5e-6)])
@pytest.mark.parametrize("neighbors", [0, NEIGHBORS])
@pytest.mark.parametrize(("kernels", "ratio"), [("reference", 0.0), ("reference", 0.5), ("reference", 1.0),
                                                ("compiled", 0.5)], indirect=["kernels"])
def test_se2_invariance(ratio: float, neighbors: int, dtype: torch.dtype, atol: float, kernels: str) -> None:
    """Moving the whole scene leaves every logit unchanged: to 1e-12 in float64 (seen 6e-16; float32 poses
    give 1e-7), to 5e-6 in float32 (seen 4e-7; a 1e-5·x leak into the relative pose gives 2e-5). The compiled
    kernels run at ratio 0.5, which has heads of both kinds (each other ratio is one more compilation)."""
    cfg = tiny_cfg(position_head_ratio=ratio, map_neighbors=neighbors)
    batch = random_batch(SIZES, seed=3).cast(dtype)
    nets, meta = [net.to(dtype) for net in models(cfg)], meta_labels(batch, cfg.d_c)
    ref = all_outputs(*nets, batch, meta)
    moved = all_outputs(*nets, se2(batch, angle=2.1, shift=(130.0, -57.0)), meta)
    keys = batch.agent_keys()  # outputs at invalid frames are never read
    for name in ref:
        assert ref[name].dtype == dtype
        torch.testing.assert_close(moved[name][keys], ref[name][keys], atol=atol, rtol=0, msg=name)


def test_relative_pose_matters(scene: tuple[ModelConfig, ModelBatch]) -> None:
    """Guard for the invariance test: moving one agent / one polyline does change the others' logits."""
    cfg, batch = scene
    found = models(cfg)[0]
    ref = all_outputs(*models(cfg), batch, meta_labels(batch, cfg.d_c))["found"]
    state = batch.agent_state.clone()
    state[:, 0, :, :2] += 7.0
    moved_agent = found(dataclasses.replace(batch, agent_state=state))
    pose = batch.map_pose.clone()
    pose[:, 0, 2] += 1.0
    turned_map = found(dataclasses.replace(batch, map_pose=pose))
    assert (moved_agent[:, 1:] - ref[:, 1:]).abs().max() > 1e-3
    assert (turned_map - ref).abs().max() > 1e-3


@pytest.mark.parametrize("neighbors", [0, NEIGHBORS])
@pytest.mark.parametrize("t", [0, 3, 6])
def test_causality(scene: tuple[ModelConfig, ModelBatch], t: int, neighbors: int, kernels: str) -> None:
    assert_causal(tiny_cfg(map_neighbors=neighbors), scene[1], t)


def test_last_frame_logits_are_the_windows_last(scene: tuple[ModelConfig, ModelBatch]) -> None:
    """``decode_history(last=True)`` (the rollout's step) gives the last frame of the whole window's logits."""
    cfg, batch = scene
    model = FoundationModel(cfg).double().eval()
    env = model.encode_env(batch)
    full = model.decode_history(env, None, batch.agent_keys())
    last = model.decode_history(env, None, batch.agent_keys(), last=True)
    assert last.shape == (*full.shape[:2], 1, full.shape[-1])
    torch.testing.assert_close(last, full[:, :, -1:], atol=1e-12, rtol=0)


def assert_causal(cfg: ModelConfig, batch: ModelBatch, t: int) -> None:
    """Outputs at frames <= t ignore every input after t (states, validity, signals, meta-actions); later ones
    read them."""
    meta = meta_labels(batch, cfg.d_c)
    nets = models(cfg)
    ref = all_outputs(*nets, batch, meta)
    g = torch.Generator().manual_seed(9)
    future = torch.arange(batch.num_frames) > t
    state = torch.where(future[None, None, :, None], torch.randn(batch.agent_state.shape, generator=g,
                                                                 dtype=torch.float64) * 20, batch.agent_state)
    valid = torch.where(future[None, None, :], ~batch.agent_valid, batch.agent_valid)
    signal = torch.where(future[None, :, None], (batch.map_signal + 1) % 9, batch.map_signal)
    changed_meta = torch.where(future[None, None, :], (meta + 2) % cfg.d_c, meta)
    changed = dataclasses.replace(batch, agent_state=state, agent_valid=valid, map_signal=signal)
    out = all_outputs(*nets, changed, changed_meta)
    for name in ref:
        torch.testing.assert_close(out[name][:, :, :t + 1], ref[name][:, :, :t + 1], atol=1e-9, rtol=0, msg=name)
        assert (out[name][:, :, t + 1:] - ref[name][:, :, t + 1:]).abs().max() > 1e-4, name


@pytest.mark.parametrize("lags", [1, 2])
def test_previous_token_input_keeps_invariance_and_causality(scene: tuple[ModelConfig, ModelBatch], lags: int) -> None:
    """``model.prev_token`` (and ``prev_token_lags``): still SE(2)-invariant and causal, and the embeddings are read."""
    cfg, batch = tiny_cfg(**PREV_TOKEN, prev_token_lags=lags), scene[1]
    nets, meta = models(cfg), meta_labels(batch, cfg.d_c)
    ref = all_outputs(*nets, batch, meta)
    moved = all_outputs(*nets, se2(batch, angle=-0.7, shift=(-40.0, 95.0)), meta)
    keys = batch.agent_keys()
    for name in ref:
        torch.testing.assert_close(moved[name][keys], ref[name][keys], atol=1e-12, rtol=0, msg=name)
    assert_causal(cfg, batch, t=3)
    read = nets[0].agent_encoder.previous.tokens(agent_features(batch.agent_state, batch.agent_size,
                                                                batch.agent_valid, cfg.dt))
    assert len(read[keys].unique()) >= 6  # the random scene reaches many of the 13 rows
    for table in (nets[0].agent_encoder.previous.embed, *nets[0].agent_encoder.previous.earlier):
        with torch.no_grad():
            table.weight.zero_()
        out = all_outputs(*nets, batch, meta)["found"]
        assert (out - ref["found"]).abs().max() > 1e-3
        ref["found"] = out


def _line_scene(angle: float, shift: tuple[float, float]) -> tuple[torch.Tensor, torch.Tensor]:
    """One frame: agent 0 heading along +x at 10 m/s; 1 ahead in its lane, 2 nearer but a lane over, 3 behind,
    4 nearer still in the lane but facing it; the whole placed at ``angle`` and ``shift``. -> state, size."""
    c, s = math.cos(angle), math.sin(angle)
    local = torch.tensor([[0.0, 0.0, 0.0, 10.0], [20.0, 0.4, 0.1, 8.0], [10.0, 3.5, 0.0, 9.0],
                          [-10.0, 0.0, 0.0, 10.0], [8.0, -0.2, math.pi, 5.0]], dtype=torch.float64)
    x = c * local[:, 0] - s * local[:, 1] + shift[0]
    y = s * local[:, 0] + c * local[:, 1] + shift[1]
    state = torch.stack((x, y, local[:, 2] + angle, local[:, 3]), dim=-1)[None, :, None]  # [1, 5, 1, 4]
    size = torch.tensor([[4.5, 1.8, 1.5]] * 5, dtype=torch.float64)[None]
    return state, size


@pytest.mark.parametrize(("angle", "shift"), [(0.0, (0.0, 0.0)), (2.4, (-30.0, 55.0))])
def test_leader_is_the_nearest_laterally_overlapping_agent_ahead(angle: float, shift: tuple[float, float]) -> None:
    state, size = _line_scene(angle, shift)
    valid = torch.ones(1, 5, 1, dtype=torch.bool)
    acceleration = torch.tensor([0.0, -2.0, 1.0, 0.0, 0.0], dtype=torch.float64)[None, :, None]
    out = leader_features(state, size, valid, acceleration)[0, :, 0]  # [5, 4]
    gap = 20.0 - 4.5  # bumper to bumper
    torch.testing.assert_close(out[0], torch.tensor([gap, 10.0 - 8.0 * math.cos(0.1), -2.0, 1.0],
                                                    dtype=torch.float64))
    assert out[3, 3] == 1.0 and abs(out[3, 0] - (10.0 - 4.5)) < 1e-9  # agent 3 follows agent 0
    assert out[1, 3] == 0.0 and out[1, 0] == LEADER_RANGE  # nobody ahead of agent 1
    valid[0, 1, 0] = False  # the leader leaves: none is left in the lane ahead
    torch.testing.assert_close(leader_features(state, size, valid, acceleration)[0, 0, 0],
                               torch.tensor([LEADER_RANGE, 0.0, 0.0, 0.0], dtype=torch.float64))


def test_leader_features_are_se2_invariant_and_found_in_a_dense_scene() -> None:
    batch = random_batch(RandomSceneSizes(scenes=2, agents=16, frames=6, extent=12.0), seed=5).cast(torch.float64)
    moved = se2(batch, angle=1.3, shift=(70.0, -20.0))
    acceleration = torch.randn(batch.agent_valid.shape, dtype=torch.float64)
    ref = leader_features(batch.agent_state, batch.agent_size, batch.agent_valid, acceleration)
    out = leader_features(moved.agent_state, moved.agent_size, moved.agent_valid, acceleration)
    keys = batch.agent_valid
    assert ref[..., 3][keys].mean() > 0.2  # many agent-frames have a leader
    torch.testing.assert_close(out[keys], ref[keys], atol=1e-9, rtol=0)


def test_meta_prediction_reads_only_past_labels(scene: tuple[ModelConfig, ModelBatch]) -> None:
    """The shift: c_t itself must not reach the meta logits of frame t, c_{t-1} must."""
    cfg, batch = scene
    found, pred, _ = models(cfg)
    meta = meta_labels(batch, cfg.d_c)
    env, keys = found.encode_env(batch), batch.agent_keys()
    ref = pred(env, meta, keys)
    t = 4
    bumped = meta.clone()
    bumped[:, :, t] = (meta[:, :, t] + 1) % cfg.d_c
    out = pred(env, bumped, keys)
    torch.testing.assert_close(out[:, :, :t + 1], ref[:, :, :t + 1], atol=1e-12, rtol=0)
    assert (out[:, :, t + 1] - ref[:, :, t + 1]).abs().max() > 1e-4


def pad(batch: ModelBatch, extra_agents: int, extra_polylines: int, seed: int = 5) -> ModelBatch:
    """Append junk agents / polylines with mask False (valid flags left True, NaN coordinates, to catch leaks)."""
    junk = random_batch(dataclasses.replace(SIZES, agents=extra_agents, polylines=extra_polylines), seed=seed)
    junk = junk.cast(batch.agent_state.dtype)
    junk.agent_state[:, :, ::2, 0] = float("nan")
    junk.map_points[:, ::2, 1] = float("nan")
    cat = torch.cat
    return ModelBatch(
        agent_state=cat((batch.agent_state, junk.agent_state * 3), 1),
        agent_size=cat((batch.agent_size, junk.agent_size), 1),
        agent_type=cat((batch.agent_type, junk.agent_type), 1),
        agent_valid=cat((batch.agent_valid, torch.ones_like(junk.agent_valid)), 1),
        agent_mask=cat((batch.agent_mask, torch.zeros_like(junk.agent_mask)), 1),
        map_points=cat((batch.map_points, junk.map_points), 1),
        map_pose=cat((batch.map_pose, junk.map_pose), 1),
        map_type=cat((batch.map_type, junk.map_type), 1),
        map_attr=cat((batch.map_attr, junk.map_attr), 1),
        map_mask=cat((batch.map_mask, torch.zeros_like(junk.map_mask)), 1),
        map_signal=cat((batch.map_signal, junk.map_signal), 2),
    )


@pytest.mark.parametrize("neighbors", [0, NEIGHBORS, SIZES.polylines + 2])  # the last pads with masked slots
def test_padding_changes_nothing(scene: tuple[ModelConfig, ModelBatch], neighbors: int) -> None:
    _, batch = scene
    cfg = tiny_cfg(map_neighbors=neighbors)
    meta = meta_labels(batch, cfg.d_c)
    nets = models(cfg)
    ref = all_outputs(*nets, batch, meta)
    padded = pad(batch, extra_agents=3, extra_polylines=4)
    out = all_outputs(*nets, padded, torch.cat((meta, torch.randint(0, cfg.d_c, (2, 3, batch.num_frames))), 1))
    n = batch.agent_mask.shape[1]
    for name in ref:
        torch.testing.assert_close(out[name][:, :n], ref[name], atol=1e-9, rtol=0, msg=name)


def test_invalid_frames_may_hold_nan(scene: tuple[ModelConfig, ModelBatch]) -> None:
    cfg, batch = scene
    found = models(cfg)[0]
    state = batch.agent_state.clone()
    state[~batch.agent_valid] = float("nan")
    out = found(dataclasses.replace(batch, agent_state=state))
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, found(batch), atol=1e-9, rtol=0)


def test_padding_guard_real_agents_are_read(scene: tuple[ModelConfig, ModelBatch]) -> None:
    """Guard for the padding test: the same extra agents, unmasked, do change the real agents' logits."""
    cfg, batch = scene
    found = models(cfg)[0]
    padded = pad(batch, extra_agents=3, extra_polylines=0)
    n = batch.agent_mask.shape[1]
    unmasked = dataclasses.replace(padded, agent_mask=torch.ones_like(padded.agent_mask),
                                   agent_state=padded.agent_state.nan_to_num())
    assert (found(unmasked)[:, :n] - found(batch)).abs().max() > 1e-4


def test_hist_ma_false_drops_past_meta_actions(scene: tuple[ModelConfig, ModelBatch]) -> None:
    _, batch = scene
    for hist_ma in (True, False):
        cfg = tiny_cfg(hist_ma=hist_ma)
        found, pred, _ = models(cfg)
        env, keys = found.encode_env(batch), batch.agent_keys()
        meta = meta_labels(batch, cfg.d_c)
        delta = (pred(env, (meta + 3) % cfg.d_c, keys) - pred(env, meta, keys)).abs().max()
        if hist_ma:
            assert delta > 1e-4
        else:
            assert delta == 0
            assert pred.embed is None
            torch.testing.assert_close(pred(env, None, keys), pred(env, meta, keys), atol=0, rtol=0)


def test_injection_of_no_meta_action_is_the_foundation(scene: tuple[ModelConfig, ModelBatch]) -> None:
    cfg, batch = scene
    found, _, inj = models(cfg)
    for table in inj.tables:
        torch.nn.init.normal_(table.weight)
    with torch.no_grad():
        for table in inj.tables:
            table.weight[cfg.d_c].zero_()
    env, keys = found.encode_env(batch), batch.agent_keys()
    none = torch.full(batch.agent_valid.shape, -1)
    assert len(inj(none)) == cfg.num_time_layers + 1
    torch.testing.assert_close(found.decode_history(env, inj(none), keys), found.decode_history(env, None, keys))
    some = found.decode_history(env, inj(meta_labels(batch, cfg.d_c)), keys)
    assert (some - found.decode_history(env, None, keys)).abs().max() > 1e-4


def test_env_frame_chunking_is_exact(scene: tuple[ModelConfig, ModelBatch]) -> None:
    _, batch = scene
    torch.manual_seed(0)
    chunked = FoundationModel(tiny_cfg(env_frame_chunk=3)).double().eval()
    whole = FoundationModel(tiny_cfg(env_frame_chunk=0)).double().eval()
    whole.load_state_dict(chunked.state_dict())
    torch.testing.assert_close(chunked(batch), whole(batch), atol=1e-12, rtol=0)


@pytest.mark.parametrize("neighbors", [SIZES.polylines, 3 * SIZES.polylines])
@pytest.mark.parametrize("ratio", [0.0, 0.5, 1.0])
def test_all_map_neighbors_equal_full_map_attention(ratio: float, neighbors: int) -> None:
    """map_neighbors >= K gathers every map token, which is the all-token attention (map_neighbors=0)."""
    batch = random_batch(SIZES, seed=3).cast(torch.float64)
    meta = meta_labels(batch, ModelConfig.d_c)
    full = all_outputs(*models(tiny_cfg(position_head_ratio=ratio)), batch, meta)
    near = all_outputs(*models(tiny_cfg(position_head_ratio=ratio, map_neighbors=neighbors)), batch, meta)
    for name in full:
        torch.testing.assert_close(near[name], full[name], atol=1e-5, rtol=0, msg=name)


def test_nearest_map_tokens_are_the_k_nearest_real_ones() -> None:
    g = torch.Generator().manual_seed(2)
    agents, poses = torch.randn(3, 4, 3, generator=g) * 10, torch.randn(3, 6, 3, generator=g) * 10
    real = torch.ones(3, 6, dtype=torch.bool)
    real[1, ::2] = False  # 3 real tokens
    real[2, 1:] = False  # 1 real token
    index, mask = nearest_map_tokens(agents, poses, real, 2)
    assert index.shape == mask.shape == (3, 4, 2)
    assert mask[:2].all() and mask[2, :, 0].all() and not mask[2, :, 1].any()
    dist = torch.cdist(agents[..., :2], poses[..., :2]).masked_fill(~real[:, None], float("inf"))
    expected = dist.argsort(dim=-1)[..., :2]
    assert torch.equal(index[mask], expected[mask])
    assert real.gather(1, index.flatten(1)).reshape(mask.shape)[mask].all()


def test_rope_scores_are_relative() -> None:
    g = torch.Generator().manual_seed(0)
    q, k = torch.randn(3, 2, 4, 8, generator=g, dtype=torch.float64), torch.randn(3, 2, 6, 8, generator=g,
                                                                                     dtype=torch.float64)
    pq = torch.randn(3, 4, 3, generator=g, dtype=torch.float64) * 10
    pk = torch.randn(3, 6, 3, generator=g, dtype=torch.float64) * 10
    ref = pose_scores(q, k, pair_geometry(pq, pk, 8, 100.0, 1), position_heads=1)
    moved = pose_scores(q, k, pair_geometry(se2_pose(pq), se2_pose(pk), 8, 100.0, 1), position_heads=1)
    torch.testing.assert_close(moved, ref, atol=1e-10, rtol=0)
    frames = torch.arange(4, dtype=torch.float64)
    s1 = rope_1d(q, frames, 100.0) @ rope_1d(k[..., :4, :], frames, 100.0).transpose(-1, -2)
    s2 = rope_1d(q, frames + 17, 100.0) @ rope_1d(k[..., :4, :], frames + 17, 100.0).transpose(-1, -2)
    torch.testing.assert_close(s1, s2, atol=1e-10, rtol=0)


def se2_pose(pose: torch.Tensor, angle: float = -0.7, shift: tuple[float, float] = (5.0, 11.0)) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    x, y = pose[..., 0], pose[..., 1]
    return torch.stack((c * x - s * y + shift[0], s * x + c * y + shift[1], pose[..., 2] + angle), dim=-1)


@pytest.mark.parametrize(("overrides", "key"), [
    ({"d_model": 18, "num_heads": 4}, "model.num_heads"),
    ({"d_model": 24, "num_heads": 4}, "model.d_model"),
    ({"position_head_ratio": 0.3}, "model.position_head_ratio"),
    ({"dropout": 1.0}, "model.dropout"),
    ({"num_time_layers": 0}, "model.num_time_layers"),
    ({"map_points": 1}, "model.map_points"),
    ({"map_neighbors": -1}, "model.map_neighbors"),
    ({"prev_token": True, "d_a": 11}, "model.prev_token"),
    ({"acc_bins": (1.0, 0.5)}, "model.acc_bins"),
    ({"yaw_bins": ()}, "model.yaw_bins"),
])
def test_config_errors_name_the_key(overrides: dict[str, object], key: str) -> None:
    with pytest.raises(ModelConfigError, match=key.replace(".", r"\.")):
        ModelConfig(**overrides)


def test_config_from_mapping_rejects_unknown_key() -> None:
    assert model_config({"d_model": 32, "num_heads": 2}).head_dim == 16
    with pytest.raises(ModelConfigError, match=r"model\.d_modle"):
        model_config({"d_modle": 32})


def test_pairwise_position_heads_equal_factorised_rope_2d_for_unrotated_queries() -> None:
    """With query headings 0, the query-frame logits are the plain factorised 2D RoPE ones."""
    g = torch.Generator().manual_seed(1)
    q, k = torch.randn(1, 3, 8, generator=g, dtype=torch.float64), torch.randn(1, 5, 8, generator=g,
                                                                                 dtype=torch.float64)
    pq, pk = torch.randn(3, 3, generator=g, dtype=torch.float64) * 20, torch.randn(5, 3, generator=g,
                                                                                   dtype=torch.float64) * 20
    pq[:, 2] = 0.0
    pairwise = pose_scores(q, k, pair_geometry(pq, pk, 8, 100.0, 1), position_heads=1)
    factorised = rope_2d(q, pq[:, :2], 100.0) @ rope_2d(k, pk[:, :2], 100.0).transpose(-1, -2)
    torch.testing.assert_close(pairwise, factorised, atol=1e-10, rtol=0)


def test_checkpoint_saved_before_prev_token_loads_without_it(tmp_path: Path) -> None:
    """A checkpoint whose model config predates ``model.prev_token`` and ``model.leader_features`` is rebuilt as it
    was trained (no embedding, no leader features)."""
    cfg = tiny_cfg(leader_features=False)
    torch.manual_seed(0)
    model = FoundationModel(cfg).eval()
    saved = {k: v for k, v in dataclasses.asdict(cfg).items()
             if k not in ("prev_token", "leader_features", "acc_bins", "yaw_bins")}
    path = tmp_path / "old.ckpt"
    torch.save({"hyper_parameters": {"name": "foundation", "model": saved},
                "state_dict": {f"foundation.{k}": v for k, v in model.state_dict().items()}}, path)
    nets = load_trained(path)
    batch = random_batch(SIZES, seed=3)
    assert not nets.cfg.prev_token and nets.foundation.agent_encoder.previous is None
    assert not nets.cfg.leader_features
    with torch.no_grad():
        torch.testing.assert_close(nets.foundation(batch), model(batch), atol=0, rtol=0)


def test_nearest_map_tokens_break_ties_by_token_order() -> None:
    """Map tokens at exactly the same distance are taken in token order, however far the map is padded (topk alone
    picks among ties by the padded size, so a padded batch read other tokens than the scene alone)."""
    from arma.models.fusion import nearest_map_tokens

    agent = torch.zeros(1, 1, 3)
    xy = torch.tensor([(5.0, 0.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (3.0, 3.0)])  # 1-4 tie at 1 m
    for pad in (0, 1, 7, 90, 300):
        pose = torch.zeros(1, len(xy) + pad, 3)
        pose[0, :len(xy), :2] = xy
        keys = torch.arange(len(xy) + pad)[None] < len(xy)
        for count, expected in ((2, [1, 2]), (3, [1, 2, 3]), (5, [1, 2, 3, 4, 5])):
            index, real = nearest_map_tokens(agent, pose, keys, count)
            assert index[0, 0].tolist() == expected and real.all(), (pad, count)
