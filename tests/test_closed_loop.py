"""Closed-loop fine-tuning batches (``stage.closed_loop_every``) on real cached SUMO samples and on a hand-made log:
the CAT-K choice, the recovery targets, the rolled-out batch and a closed-loop training step."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from pytorch_optimizer import Adan

from arma.kinematics import ActionVocab, tokens_config
from arma.preprocess.cache import cache_dir
from arma.rollout import RolloutConfig, ctra_step_fn
from arma.rollout.engine import RolloutEngine
from arma.rollout.meta_source import MetaSource
from arma.rollout.sampling import SamplingConfig
from arma.training.closed_loop import ClosestAmongTopK, closed_loop_batch
from arma.training.collate import TrainBatch, collate_samples
from arma.training.dataset import CacheDataset
from arma.training.stages.meta import MetaStage, frame_meta_target

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(d_model=16, num_heads=2, num_env_layers=1, num_time_layers=2, num_meta_layers=1, d_a=825,
            map_points=10, dropout=0.0, env_frame_chunk=0)
DT = 0.1


def _cfg(*overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("train", overrides=["experiment=tiny", *overrides])


@pytest.fixture(scope="module")
def batch(sumo_tiny_root: Path) -> TrainBatch:
    data = CacheDataset(cache_dir(sumo_tiny_root / "sumo_tiny" / "val", _cfg(f"paths.data_dir={sumo_tiny_root}")))
    return collate_samples([data[0], data[1]])


@pytest.fixture(scope="module")
def vocab() -> ActionVocab:
    return ActionVocab.from_config(tokens_config(_cfg().tokens).vocab)


def _stage(**kwargs: object) -> MetaStage:
    torch.manual_seed(0)
    stage = MetaStage(model=TINY, optimizer=lambda params: Adan(params, lr=1e-2), **kwargs)
    with torch.no_grad():
        for table in stage.injector.tables:
            table.weight.normal_(0.0, 0.5)
    return stage


def _straight_log(vocab: ActionVocab, agents: int, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """One scene of ``agents`` driving along +x at 10 m/s: states [1, A, T, 4], tokens [1, A, T] (keep speed)."""
    t = torch.arange(frames, dtype=torch.float32) * DT
    state = torch.stack((10.0 * t, torch.zeros_like(t), torch.zeros_like(t), torch.full_like(t, 10.0)), -1)
    tokens = torch.full((1, agents, frames), vocab.zero_token)
    return state.expand(1, agents, -1, -1).clone(), tokens


def test_recovery_targets_steer_back_to_the_log(vocab: ActionVocab) -> None:
    """On the log the target is the logged token; left of the log it turns right, behind it it speeds up, both
    gently (a correction held for 2 s); the choice takes the model's top-k token nearest the recovery control."""
    goal, tokens = _straight_log(vocab, 3, 30)
    choose = ClosestAmongTopK(vocab, DT, goal, torch.ones(goal.shape[:3], dtype=bool), tokens,
                              torch.full((1, 3), 2.0), top_k=2, lookahead=20)
    state = goal[:, :, 0].clone()  # [1, 3, 4]
    state[0, 1, 1] += 0.5  # half a metre left of the log
    state[0, 2, 0] -= 3.0  # 3 m behind it
    control, known = choose.recovery(state, 0)
    assert known.all() and torch.allclose(control[0, 0], torch.zeros(2), atol=1e-4)
    assert -0.2 < float(control[0, 1, 1]) < 0 and abs(float(control[0, 1, 0])) < 0.1  # turn right, softly
    assert 0 < float(control[0, 2, 0]) < 2.0 and abs(float(control[0, 2, 1])) < 1e-3  # speed up, straight on
    target = vocab.encode_controls(control)[0]  # [3]
    far = int(vocab.encode(torch.tensor(-4.0), torch.tensor(1.5)))  # the model prefers a hard left, then the target
    logits = torch.zeros(1, 3, vocab.size)
    logits[0, 1, far], logits[0, 1, int(target[1])] = 10.0, 5.0
    assert int(choose(logits, state, 0)[0, 1]) == int(target[1])
    assert torch.equal(choose.targets[0, :, 0], target)  # recorded for the frame
    assert int(target[0]) == vocab.zero_token
    choose.top_k = 1
    assert int(choose(logits, state, 0)[0, 1]) == far
    choose(logits, state, 15)  # 15 + 20 > the last frame: the lookahead no longer fits, no target
    assert (choose.targets[0, :, 15] == -1).all()


def test_with_every_token_a_candidate_the_rollout_replays_the_log(batch: TrainBatch) -> None:
    """top_k = d_a: on the log the recovery control is the logged one, so every step takes the logged token and
    the rollout is the log (token-reconstructed states), its targets the logged tokens; the history is untouched."""
    stage = _stage()
    rolled = closed_loop_batch(stage.foundation, stage.injector, batch, frame_meta_target(batch), 825, 20)
    now = batch.current_index
    both = rolled.inputs.agent_valid & batch.inputs.agent_valid  # [B, N, T]
    gap = (rolled.inputs.agent_state[..., :2] - batch.inputs.agent_state[..., :2]).norm(dim=-1)
    assert float(gap[both].max()) < 1e-3 and int(both[:, :, now + 1:].sum()) > 100
    known = rolled.tokens[:, :, now:] >= 0
    assert int(known.sum()) > 100
    assert torch.equal(rolled.tokens[:, :, now:][known], batch.tokens[:, :, now:][known])
    assert torch.equal(rolled.tokens[:, :, :now], batch.tokens[:, :, :now]) and rolled.env is None
    assert torch.equal(rolled.inputs.agent_state[:, :, :now + 1], batch.inputs.agent_state[:, :, :now + 1])


def test_with_one_candidate_the_rollout_is_the_models_greedy_one(batch: TrainBatch, vocab: ActionVocab) -> None:
    """top_k = 1: the engine's greedy rollout with the same meta-actions injected; agents not simulated have no
    future frames and no targets there; targets name only valid frames."""
    stage = _stage()
    meta = frame_meta_target(batch)
    rolled = closed_loop_batch(stage.foundation, stage.injector, batch, meta, 1, 20)
    now, frames = batch.current_index, batch.inputs.num_frames
    engine = RolloutEngine(stage.foundation, ctra_step_fn(vocab, DT),
                           RolloutConfig(num_rollouts=1, num_steps=frames - 1 - now, current_index=now,
                                         sampling=SamplingConfig(temperature=0.0)), injector=stage.injector)
    given = torch.full_like(batch.inputs.agent_type, int(MetaSource.GIVEN))
    greedy = engine.run(batch.inputs, meta_actions=meta, meta_source=given)
    assert torch.allclose(rolled.inputs.agent_state, greedy.states[:, 0])
    gap = (rolled.inputs.agent_state[..., :2] - batch.inputs.agent_state[..., :2]).norm(dim=-1)
    assert float(gap[rolled.inputs.agent_valid & batch.inputs.agent_valid].max()) > 1.0  # not the log
    idle = ~batch.agent_sim
    assert not rolled.inputs.agent_valid[:, :, now + 1:][idle].any()
    assert (rolled.tokens[:, :, now:][idle] == -1).all()
    assert not (rolled.tokens >= 0)[~rolled.inputs.agent_valid].any()


def test_a_closed_loop_step_trains_on_its_own_rollout(batch: TrainBatch) -> None:
    """In training, step 0 of stage.closed_loop_every=N rolls out (another loss than teacher forcing, gradients
    reaching the injector); validation never does."""
    losses = {}
    for every in (0, 3):
        stage = _stage(closed_loop_every=every).train()
        assert stage.rolls_out() == (every > 0)
        out = stage.compute(batch)
        out.losses["loss"].backward()
        assert float(stage.injector.tables[0].weight.grad.abs().sum()) > 0
        losses[every] = float(out.losses["action_loss"].detach())
        assert not stage.eval().rolls_out()
    assert losses[3] != pytest.approx(losses[0], rel=1e-3)
    with pytest.raises(ValueError, match=r"stage\.closed_loop_top_k=0"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), closed_loop_top_k=0)
    with pytest.raises(ValueError, match=r"stage\.closed_loop_every=True"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), closed_loop_every=True)


def test_the_rollouts_t_env_is_the_teacher_forced_one_of_its_states(batch: TrainBatch) -> None:
    """keep_env: the T_env the rollout computed frame by frame equals a whole-window pass over the rolled-out
    states (so a frozen encoder's closed-loop step needs no second pass); without it the batch has none."""
    stage = _stage()
    rolled = closed_loop_batch(stage.foundation, stage.injector, batch, frame_meta_target(batch), 5, 20,
                               keep_env=True)
    with torch.no_grad():
        env = stage.foundation.encode_env(rolled.inputs)
    keys = rolled.inputs.agent_keys()
    assert rolled.env is not None and rolled.env.shape == env.shape
    assert torch.allclose(rolled.env[keys], env[keys], atol=1e-4)
    assert not torch.allclose(env[keys], stage.foundation.encode_env(batch.inputs).detach()[keys], atol=1e-2)
