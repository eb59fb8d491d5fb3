"""One cached training sample per scene: agent selection, action tokens, labels, map tokens.

The sample is a flat mapping of numpy arrays (the on-disk form, see README
"Preprocessing cache"). Agents are selected nearest to the ego at the current
frame (ego first) among those with any valid frame, at most ``max_agents``;
all of them are trained (teacher forcing), those valid at the current frame
are simulated in rollouts (``agent_sim``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arma.data.scene import HEADING, HEIGHT, LENGTH, VX, VY, Scene, X, Y
from arma.kinematics import ActionVocab, TokensConfig, infer_actions
from arma.labels import LabelConfig, label_meta_actions, long_interval_labels
from arma.preprocess.map_tokens import MapTokenConfig, map_tokens
from arma.utils.errors import UserError

# Channels of ``log_state`` [N, T, 5].
LOG_CHANNELS = ("x", "y", "heading", "vx", "vy")


@dataclass(frozen=True)
class SelectionConfig:
    max_agents: int = 64

    def __post_init__(self) -> None:
        if self.max_agents < 1:
            raise UserError(f"preprocess.max_agents={self.max_agents} must be >= 1")


def select_agents(scene: Scene, cfg: SelectionConfig) -> np.ndarray:
    """Indices of the trained / simulated agents: nearest to the ego at the current frame, ego first."""
    t = scene.current_index
    ego_xy = scene.agent_state[scene.ego_index, t, X:Y + 1]
    # Distance at the current frame, else the closest valid frame's distance for agents appearing later.
    d = np.linalg.norm(scene.agent_state[:, :, X:Y + 1] - ego_xy, axis=-1)  # [N, T]
    d_any = np.where(scene.agent_valid, d, np.inf).min(axis=1)
    dist = np.where(scene.agent_valid[:, t], d[:, t], d_any)
    dist[scene.ego_index] = -1.0
    candidates = np.flatnonzero(np.isfinite(dist))
    return candidates[np.argsort(dist[candidates], kind="stable")][:cfg.max_agents]


def subset_agents(scene: Scene, index: np.ndarray) -> Scene:
    """The scene restricted to agents ``index`` (ego first); predict / interest indices remapped."""
    remap = np.full(scene.num_agents, -1, np.int64)
    remap[index] = np.arange(index.shape[0])
    keep = lambda idx: remap[idx][remap[idx] >= 0]  # noqa: E731
    per_agent = {k: v[index] for k, v in scene.extras.items() if v.ndim >= 1 and v.shape[0] == scene.num_agents}
    return dataclasses.replace(
        scene, agent_id=scene.agent_id[index], agent_type=scene.agent_type[index],
        agent_state=scene.agent_state[index], agent_valid=scene.agent_valid[index],
        ego_index=int(remap[scene.ego_index]), predict_index=keep(scene.predict_index),
        interest_index=keep(scene.interest_index), extras={**scene.extras, **per_agent})


def build_samples(scenes: Sequence[Scene], vocab: ActionVocab, tokens_cfg: TokensConfig,
                  labels_cfg: LabelConfig, map_cfg: MapTokenConfig,
                  selection: SelectionConfig) -> list[dict[str, np.ndarray]]:
    """Samples of a batch of scenes (tokens are inferred for the whole batch at once)."""
    selected = [select_agents(s, selection) for s in scenes]
    subsets = [subset_agents(s, idx) for s, idx in zip(scenes, selected, strict=True)]
    actions = infer_actions(subsets, vocab, tokens_cfg)  # [B, N_max, T]
    out = []
    for b, (scene, sub, index) in enumerate(zip(scenes, subsets, selected, strict=True)):
        n = sub.num_agents
        frame_labels = label_meta_actions(sub, labels_cfg)  # int8 [n, T]
        tokens = map_tokens(sub, map_cfg)
        predict = np.zeros(n, bool)
        predict[sub.predict_index] = True
        st = sub.agent_state
        out.append({
            "scenario_id": np.asarray(scene.scenario_id, np.str_),
            "agent_index": index.astype(np.int64),
            "agent_id": sub.agent_id,
            "agent_type": sub.agent_type,
            "agent_size": st[np.arange(n), np.argmax(sub.agent_valid, axis=1), LENGTH:HEIGHT + 1],
            "agent_valid": sub.agent_valid,
            "agent_sim": sub.agent_valid[:, sub.current_index].copy(),
            "predict_mask": predict,
            "ego_index": np.asarray(sub.ego_index, np.int64),
            "current_index": np.asarray(sub.current_index, np.int64),
            "log_state": st[..., [X, Y, HEADING, VX, VY]],
            "tokens": actions.tokens[b, :n].astype(np.int16),
            "recon_state": actions.states[b, :n],
            "recon_valid": actions.valid[b, :n],
            "meta_action": frame_labels,
            "long_label": long_interval_labels(frame_labels, labels_cfg),
            "map_points": tokens.points,
            "map_pose": tokens.pose,
            "map_type": tokens.type,
            "map_attr": tokens.attr,
            "map_signal": tokens.signal,
        })
    return out
