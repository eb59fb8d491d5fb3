"""Closed-loop rollout of the foundation model on real cached SUMO samples with the CTRA step function."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from arma.kinematics import ActionVocab, step, tokens_config
from arma.models import FoundationModel
from arma.rollout import RolloutConfig, RolloutEngine, ctra_step_fn
from arma.training.collate import collate_samples
from arma.training.dataset import CacheDataset

pytestmark = pytest.mark.slow


def test_rollout_integrates_sampled_tokens_with_ctra(sumo_tiny_val: Path) -> None:
    torch.manual_seed(0)
    vocab = ActionVocab.from_config(tokens_config(None).vocab)
    cache = sorted(sumo_tiny_val.glob("cache-*"))[0]
    batch = collate_samples([CacheDataset(cache)[i] for i in range(2)])
    model = FoundationModel(dict(d_model=16, num_heads=2, num_env_layers=1, num_time_layers=1,
                                 num_meta_layers=1, d_a=vocab.size, map_points=10))
    cfg = RolloutConfig(num_rollouts=3, num_steps=20, current_index=batch.current_index)
    engine = RolloutEngine(model, ctra_step_fn(vocab, 0.1), cfg)
    out = engine.run(batch.inputs, generator=torch.Generator().manual_seed(1))
    again = engine.run(batch.inputs, generator=torch.Generator().manual_seed(1))
    t0 = batch.current_index
    assert out.states.shape[:4] == (2, 3, batch.inputs.agent_state.shape[1], t0 + 1 + 20)
    assert torch.equal(out.tokens, again.tokens)
    sim = batch.agent_sim[:, None].expand(-1, 3, -1)  # [B, R, N]
    assert torch.all((out.tokens >= 0) == sim[..., None])
    hist = batch.inputs.agent_state[:, None, :, :t0 + 1].expand(-1, 3, -1, -1, -1)
    assert torch.allclose(out.states[..., :t0 + 1, :][sim], hist[sim])
    for k in range(20):
        control = vocab.decode_controls(out.tokens[..., k].clamp_min(0))
        expected = step(out.states[..., t0 + k, :], control, 0.1)
        assert torch.allclose(out.states[..., t0 + k + 1, :][sim], expected[sim], atol=1e-5)
    assert out.tokens[sim].unique().numel() > 1
