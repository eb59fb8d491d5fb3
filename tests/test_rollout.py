"""Closed-loop rollouts: cached == full recompute, sampling rules, integration, meta-action sources."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from helpers import random_injector

from arma.labels.meta_action import MetaAction
from arma.models import FoundationModel, MetaActionInjector, MetaActionPredictor, ModelBatch, ModelConfig
from arma.models.encoders import agent_features
from arma.models.random_batch import RandomSceneSizes, random_batch
from arma.rollout import MetaSource, RolloutConfig, RolloutEngine, SamplingConfig, filter_logits, sample_tokens
from arma.rollout.euler import control_table, euler_step_fn

CURRENT, STEPS, ROLLOUTS = 10, 4, 3
N_ACC, N_YAW = 3, 3
SIZES = RandomSceneSizes(scenes=2, agents=3, frames=CURRENT + 1 + STEPS, polylines=4, points=4, attr_dim=1,
                         valid_share=0.8)
CFG = ModelConfig(d_model=16, num_heads=2, num_env_layers=1, num_time_layers=2, num_meta_layers=1,
                  d_a=N_ACC * N_YAW, map_points=SIZES.points, map_attr_dim=SIZES.attr_dim, dropout=0.0,
                  max_frames=CURRENT + 1 + STEPS, env_frame_chunk=4, prev_token=False)
STEP_FN = euler_step_fn(control_table(N_ACC, N_YAW, acc_max=3.0, yaw_max=0.5), dt=CFG.dt)


@pytest.fixture(scope="module")
def nets() -> tuple[FoundationModel, MetaActionPredictor, MetaActionInjector]:
    torch.manual_seed(0)
    return FoundationModel(CFG), MetaActionPredictor(CFG), random_injector(CFG)


# model.prev_token on the grid of STEP_FN's control table
PREV_TOKEN = dict(prev_token=True, acc_bins=(-3.0, 0.0, 3.0), yaw_bins=(-0.5, 0.0, 0.5))


@pytest.fixture(scope="module", params=[0, 2], ids=["all_map", "map_neighbors_2"])
def any_nets(request: pytest.FixtureRequest) -> tuple[FoundationModel, MetaActionPredictor, MetaActionInjector]:
    """The rollout nets attending to all map tokens, and to each agent-frame's 2 nearest (of 4)."""
    cfg = dataclasses.replace(CFG, map_neighbors=request.param)
    torch.manual_seed(0)
    return FoundationModel(cfg), MetaActionPredictor(cfg), random_injector(cfg)


@pytest.fixture(scope="module")
def batch() -> ModelBatch:
    scene = random_batch(SIZES, seed=2)
    scene.agent_valid[0, 0, CURRENT] = False  # one agent not simulated
    return scene


def rollout(nets: tuple, batch: ModelBatch, full: bool, source: MetaSource = MetaSource.NONE,
            seed: int = 7, forced: torch.Tensor | None = None, horizon: str = "frame", **sampling: float) -> object:
    found, pred, inj = nets
    cfg = RolloutConfig(num_rollouts=ROLLOUTS, num_steps=STEPS, current_index=CURRENT, full_recompute=full,
                        keep_logits=True, meta_horizon=horizon, sampling=SamplingConfig(**sampling))
    engine = RolloutEngine(found, STEP_FN, cfg, predictor=pred, injector=inj)
    meta = torch.randint(0, CFG.d_c, batch.agent_valid.shape, generator=torch.Generator().manual_seed(4))
    sources = torch.full(batch.agent_type.shape, int(source))
    return engine.run(batch, meta, sources, generator=torch.Generator().manual_seed(seed), forced=forced)


def schedule(batch: ModelBatch, agent: int, start: int, frames: int, action: int) -> torch.Tensor:
    """[B, N, T] injection of ``action`` for ``agent`` over [start, start + frames), -1 elsewhere."""
    forced = torch.full(batch.agent_valid.shape, -1, dtype=torch.long)
    forced[:, agent, start:start + frames] = action
    return forced


@pytest.mark.parametrize("source", list(MetaSource))
def test_cached_matches_full_recompute(any_nets: tuple, batch: ModelBatch, source: MetaSource, kernels: str) -> None:
    cached = rollout(any_nets, batch, full=False, source=source)
    full = rollout(any_nets, batch, full=True, source=source)
    torch.testing.assert_close(cached.logits, full.logits, atol=1e-4, rtol=0)
    assert torch.equal(cached.tokens, full.tokens)
    assert torch.equal(cached.meta_actions, full.meta_actions)
    torch.testing.assert_close(cached.states, full.states)


@pytest.mark.parametrize("horizon", ["frame", "interval"])
@pytest.mark.parametrize("source", [MetaSource.PREDICTED, MetaSource.GIVEN, MetaSource.NONE])
def test_cached_matches_full_recompute_with_injections(any_nets: tuple, batch: ModelBatch, source: MetaSource,
                                                       horizon: str) -> None:
    forced = schedule(batch, agent=1, start=CURRENT + 1, frames=2, action=5)
    cached = rollout(any_nets, batch, full=False, source=source, forced=forced, horizon=horizon)
    full = rollout(any_nets, batch, full=True, source=source, forced=forced, horizon=horizon)
    torch.testing.assert_close(cached.logits, full.logits, atol=1e-4, rtol=0)
    assert torch.equal(cached.tokens, full.tokens) and torch.equal(cached.meta_actions, full.meta_actions)


@pytest.mark.parametrize("lags", [1, 2])
def test_previous_token_input_reads_the_sampled_tokens(batch: ModelBatch, lags: int) -> None:
    """With ``model.prev_token`` the token read off frame t + 1 of a rollout is the one sampled at t, and the
    cached rollout (injected, predicted meta-actions) is still the full recompute (also with earlier tokens)."""
    cfg = dataclasses.replace(CFG, **PREV_TOKEN, prev_token_lags=lags)
    torch.manual_seed(0)
    found = FoundationModel(cfg)
    nets = (found, MetaActionPredictor(cfg), random_injector(cfg))
    forced = schedule(batch, agent=1, start=CURRENT + 1, frames=2, action=5)
    out = rollout(nets, batch, full=False, source=MetaSource.PREDICTED, forced=forced)
    full = rollout(nets, batch, full=True, source=MetaSource.PREDICTED, forced=forced)
    torch.testing.assert_close(out.logits, full.logits, atol=1e-4, rtol=0)
    assert torch.equal(out.tokens, full.tokens) and torch.equal(out.meta_actions, full.meta_actions)
    flat = out.states[..., CURRENT:, :].flatten(0, 2)[:, None]  # [B·R·N, 1, STEPS + 1, 4] current + rolled out
    size = batch.agent_size[:, None].expand(-1, ROLLOUTS, -1, -1).flatten(0, 2)[:, None]  # [B·R·N, 1, 3]
    read = found.agent_encoder.previous.tokens(agent_features(flat, size, torch.ones(flat.shape[:3], dtype=bool),
                                                              cfg.dt))[:, 0, 1:]  # [B·R·N, STEPS]
    sampled = out.tokens.flatten(0, 2)
    moving = (flat[:, 0, 1:, 3] > 0) & (sampled >= 0)
    assert moving.sum() > 10 and torch.equal(read[moving], sampled[moving])


def test_injection_schedule_is_in_force_then_hands_back(nets: tuple, batch: ModelBatch) -> None:
    """Frames [11, 13) of agent 1 carry the injected class; before and after, its own predictions; the
    injection changes its logits and leaves agent 2's (meta-actions are private) until the agents interact."""
    forced = schedule(batch, agent=1, start=CURRENT + 1, frames=2, action=5)
    free = rollout(nets, batch, full=False, source=MetaSource.PREDICTED, temperature=0.0)
    out = rollout(nets, batch, full=False, source=MetaSource.PREDICTED, forced=forced, temperature=0.0)
    steps = out.meta_actions[:, :, 1]  # [B, R, S] of agent 1
    assert (steps[..., 1:3] == 5).all()
    assert torch.equal(steps[..., 0], free.meta_actions[:, :, 1, 0])  # before the injection: untouched
    assert (steps[..., 3] != 5).any() or (free.meta_actions[:, :, 1, 3] == 5).all()  # handed back to the predictor
    assert (out.logits[:, :, 1, 1] - free.logits[:, :, 1, 1]).abs().max() > 1e-3
    torch.testing.assert_close(out.logits[:, :, 2, :2], free.logits[:, :, 2, :2], atol=1e-5, rtol=0)


@pytest.mark.parametrize("source", [MetaSource.PREDICTED, MetaSource.GIVEN])
def test_guided_cached_matches_full_recompute(any_nets: tuple, batch: ModelBatch, source: MetaSource) -> None:
    """Meta-action guidance keeps its keep-lane decode's caches apart: cached = full recompute."""
    forced = schedule(batch, agent=1, start=CURRENT + 1, frames=2, action=5)
    cached = rollout(any_nets, batch, full=False, source=source, forced=forced, guidance=2.0)
    full = rollout(any_nets, batch, full=True, source=source, forced=forced, guidance=2.0)
    torch.testing.assert_close(cached.logits, full.logits, atol=1e-4, rtol=0)
    assert torch.equal(cached.tokens, full.tokens) and torch.equal(cached.meta_actions, full.meta_actions)


def test_guidance_pushes_logits_away_from_keep_lane(nets: tuple, batch: ModelBatch) -> None:
    """At the first step (same history in every run), guided logits are l + w (l - l_keep_lane) for an agent
    injected with a maneuver, and unchanged for one injected with keep lane or with no meta-action at all."""
    w, turn, keep = 1.5, int(MetaAction.TURN_RIGHT), int(MetaAction.KEEP_LANE)
    forced = schedule(batch, agent=1, start=CURRENT, frames=1, action=turn)
    forced[:, 2, CURRENT] = keep
    plain = rollout(nets, batch, full=False, source=MetaSource.NONE, forced=forced).logits[..., 0, :]
    guided = rollout(nets, batch, full=False, source=MetaSource.NONE, forced=forced, guidance=w).logits[..., 0, :]
    as_keep = forced.clone()
    as_keep[:, 1, CURRENT] = keep
    reference = rollout(nets, batch, full=False, source=MetaSource.NONE, forced=as_keep).logits[..., 0, :]
    torch.testing.assert_close(guided[:, :, 1], plain[:, :, 1] + w * (plain[:, :, 1] - reference[:, :, 1]),
                               atol=1e-5, rtol=0)
    assert (guided[:, :, 1] - plain[:, :, 1]).abs().max() > 1e-3  # the maneuver's logits did move
    torch.testing.assert_close(guided[:, :, 0], plain[:, :, 0], atol=1e-6, rtol=0)  # no meta-action
    torch.testing.assert_close(guided[:, :, 2], plain[:, :, 2], atol=1e-6, rtol=0)  # keep lane


def test_interval_horizon_holds_the_first_sampled_meta_action(nets: tuple, batch: ModelBatch) -> None:
    out = rollout(nets, batch, full=False, source=MetaSource.PREDICTED, horizon="interval", seed=3)
    meta = out.meta_actions  # [B, R, N, S]
    assert (meta >= 0).all() and (meta == meta[..., :1]).all()
    frame = rollout(nets, batch, full=False, source=MetaSource.PREDICTED, horizon="frame", seed=3).meta_actions
    assert not (frame == frame[..., :1]).all()  # guard: per-frame sampling does change over the steps


def test_rollouts_are_seeded_and_diverse(nets: tuple, batch: ModelBatch) -> None:
    a, b = rollout(nets, batch, full=False, seed=1), rollout(nets, batch, full=False, seed=1)
    c = rollout(nets, batch, full=False, seed=2)
    assert torch.equal(a.tokens, b.tokens)
    assert not torch.equal(a.tokens, c.tokens)
    assert not torch.equal(a.tokens[:, 0], a.tokens[:, 1])  # R rollouts of one scene differ


def test_states_follow_the_step_function(nets: tuple, batch: ModelBatch) -> None:
    out = rollout(nets, batch, full=False)
    states, tokens, valid = out.states, out.tokens, out.valid  # [B, R, N, T, 4], [B, R, N, S]
    simulated = batch.agent_mask & batch.agent_valid[:, :, CURRENT]  # [B, N]
    sim = simulated[:, None].expand_as(tokens[..., 0])
    for s in range(STEPS):
        t = CURRENT + s
        expected = STEP_FN(states[..., t, :], tokens[..., s])
        torch.testing.assert_close(states[..., t + 1, :][sim], expected[sim])
    assert (tokens[~sim] == -1).all() and not valid[..., CURRENT + 1:][~sim].any()
    assert valid[..., CURRENT + 1:][sim].all()
    torch.testing.assert_close(states[:, 0, :, :CURRENT + 1], batch.agent_state[:, :, :CURRENT + 1])


def test_logged_future_is_not_read(nets: tuple, batch: ModelBatch) -> None:
    ref = rollout(nets, batch, full=False)
    state = batch.agent_state.clone()
    state[:, :, CURRENT + 1:] += 100.0
    out = rollout(nets, dataclasses.replace(batch, agent_state=state), full=False)
    assert torch.equal(out.tokens, ref.tokens)


def test_given_meta_actions_are_injected(nets: tuple, batch: ModelBatch) -> None:
    found, pred, inj = nets
    with torch.no_grad():
        for table in inj.tables:
            table.weight[:CFG.d_c].normal_()
    none = rollout(nets, batch, full=False, source=MetaSource.NONE)
    given = rollout(nets, batch, full=False, source=MetaSource.GIVEN)
    assert (none.meta_actions == -1).all() and (given.meta_actions >= 0).all()
    assert (given.logits - none.logits).abs().max() > 1e-3


def test_greedy_and_filters() -> None:
    logits = torch.tensor([[0.0, 2.0, 1.0, -1.0], [3.0, 0.0, 0.0, 2.9]])
    u = torch.tensor([0.999, 0.999], dtype=torch.float64)
    greedy = logits.argmax(-1)
    assert torch.equal(sample_tokens(logits, SamplingConfig(temperature=0.0), u), greedy)
    assert torch.equal(sample_tokens(logits, SamplingConfig(top_k=1), u), greedy)
    assert torch.equal(sample_tokens(logits, SamplingConfig(top_p=1e-3), u), greedy)
    kept = torch.isfinite(filter_logits(logits, SamplingConfig(top_k=2)))
    assert kept.sum(-1).tolist() == [2, 2] and kept[1, 3]
    nucleus = torch.isfinite(filter_logits(logits, SamplingConfig(top_p=0.6)))
    assert nucleus[1].tolist() == [True, False, False, True]  # 3.0 alone holds < 0.6
    with pytest.raises(ValueError, match=r"sampling\.top_p"):
        SamplingConfig(top_p=0.0)


def test_sampling_frequencies_match_probabilities() -> None:
    logits = torch.log(torch.tensor([0.1, 0.6, 0.3]))
    u = torch.rand(20000, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    counts = torch.bincount(sample_tokens(logits.expand(20000, 3), SamplingConfig(), u), minlength=3) / 20000
    torch.testing.assert_close(counts, torch.tensor([0.1, 0.6, 0.3]), atol=0.02, rtol=0)


def test_missing_modules_and_capacity_fail_early(nets: tuple, batch: ModelBatch) -> None:
    found = nets[0]
    engine = RolloutEngine(found, STEP_FN, RolloutConfig(num_rollouts=1, num_steps=STEPS, current_index=CURRENT))
    with pytest.raises(ValueError, match="MetaActionInjector"):
        engine.run(batch, torch.zeros_like(batch.agent_valid, dtype=torch.long),
                   torch.full(batch.agent_type.shape, int(MetaSource.GIVEN)))
    with pytest.raises(ValueError, match="meta_actions"):
        RolloutEngine(found, STEP_FN, RolloutConfig(num_steps=STEPS, current_index=CURRENT),
                      injector=nets[2]).run(batch, None, torch.full(batch.agent_type.shape, int(MetaSource.GIVEN)))
    with pytest.raises(ValueError, match=r"model\.max_frames"):
        RolloutEngine(found, STEP_FN, RolloutConfig(num_steps=STEPS + 1, current_index=CURRENT))
