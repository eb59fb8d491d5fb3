"""CTRA kinematics, the discrete action vocabulary and action-token inference from logged tracks."""

from arma.kinematics.config import InferenceConfig, TokensConfig, VocabConfig, tokens_config
from arma.kinematics.ctra import ACC, THETA, YAW, V, X, Y, rollout, rollout_jacobian, step, wrap_angle
from arma.kinematics.inference import NO_TOKEN, ActionLabels, infer_actions
from arma.kinematics.tracks import AgentTracks
from arma.kinematics.vocab import ActionVocab, axis_bins

__all__ = [
    "X", "Y", "THETA", "V", "ACC", "YAW", "step", "rollout_jacobian", "rollout", "wrap_angle",
    "ActionVocab", "axis_bins", "VocabConfig", "InferenceConfig", "TokensConfig", "tokens_config",
    "AgentTracks", "ActionLabels", "NO_TOKEN", "infer_actions",
]
