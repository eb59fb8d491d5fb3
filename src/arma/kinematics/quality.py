"""Round-trip quality of the tokens: reconstructed vs logged tracks over the future horizon.

Tokens are inferred for whole tracks (history included) and the reconstructed
states are compared with the log on the future frames (current index + 1 to the
end): ADE (mean position error per agent, then averaged over agents), FDE
(error at each agent's last valid future frame) and the mean absolute heading
error, per agent type. Agents without a valid future frame are skipped.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from arma.data.codes import AgentType
from arma.data.scene import HEADING, Scene, X, Y
from arma.kinematics.ctra import THETA
from arma.kinematics.inference import infer_actions
from arma.kinematics.vocab import ActionVocab


def agent_errors(scene: Scene, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per agent with a valid future: (type, ADE, FDE, mean |heading error|), each [M]."""
    future = slice(scene.current_index + 1, scene.num_steps)
    valid = scene.agent_valid[:, future]  # [N, F]
    logged = scene.agent_state[:, future].astype(np.float64)  # [N, F, 9]
    recon = states[:, future].astype(np.float64)  # [N, F, 4]
    dist = np.hypot(recon[..., 0] - logged[..., X], recon[..., 1] - logged[..., Y])  # [N, F]
    dh = np.abs(np.remainder(recon[..., THETA] - logged[..., HEADING] + np.pi, 2 * np.pi) - np.pi)  # [N, F]
    count = valid.sum(1)  # [N]
    keep = count > 0
    last = valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1)  # [N]
    ade = np.where(valid, dist, 0.0).sum(1) / np.maximum(count, 1)
    fde = dist[np.arange(dist.shape[0]), last]
    heading = np.where(valid, dh, 0.0).sum(1) / np.maximum(count, 1)
    return scene.agent_type[keep].astype(int), ade[keep], fde[keep], heading[keep]


def roundtrip_errors(scenes: Iterable[Scene], vocab: ActionVocab, cfg: Any = None) -> dict[str, dict[str, float]]:
    """Per agent type name: ``agents``, ``ade``, ``fde`` (m), ``heading`` (rad), and ``fde_p95`` (m)."""
    parts = []
    for scene in scenes:
        labels = infer_actions(scene, vocab, cfg)
        parts.append(agent_errors(scene, labels.states))
    types, ade, fde, heading = (np.concatenate([p[i] for p in parts]) for i in range(4))
    out: dict[str, dict[str, float]] = {}
    for code in np.unique(types):
        sel = types == code
        out[AgentType(int(code)).name.lower()] = {
            "agents": int(sel.sum()), "ade": float(ade[sel].mean()), "fde": float(fde[sel].mean()),
            "heading": float(heading[sel].mean()), "fde_p95": float(np.percentile(fde[sel], 95.0)),
        }
    return out
