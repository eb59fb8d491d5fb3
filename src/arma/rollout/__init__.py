"""Closed-loop rollouts of the ARMA model: cached incremental generation and a full-recompute reference."""

from arma.rollout.ctra_step import ctra_step_fn
from arma.rollout.engine import RolloutConfig, RolloutEngine, RolloutResult, StepFn
from arma.rollout.meta_source import MetaSource
from arma.rollout.sampling import SamplingConfig, draw_uniform, filter_logits, sample_tokens

__all__ = ["ctra_step_fn", "MetaSource", "RolloutConfig", "RolloutEngine", "RolloutResult", "SamplingConfig", "StepFn",
           "draw_uniform", "filter_logits", "sample_tokens"]
