"""Per-agent meta-action plans of a controllable rollout: a source per agent plus injection schedules.

Sources: ``sampled`` (predicted and sampled every frame, or once per interval), ``log`` (the labels of the logged
future), ``foundation`` (no meta-action: the foundation alone). An :class:`Injection` forces a class on one agent
from a frame on for a number of frames; after it the agent returns to its own source.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from arma.labels.meta_action import META_ACTION_NAMES
from arma.models.meta_action import interval_injection
from arma.rollout.meta_source import MetaSource
from arma.utils.errors import UserError

SOURCES = {"sampled": MetaSource.PREDICTED, "log": MetaSource.GIVEN, "foundation": MetaSource.NONE}
INJECTION_KEYS = ("agent", "frame", "action", "frames")


@dataclass(frozen=True)
class Injection:
    """``action`` in force for ``agent`` over frames [frame, frame + frames) (cut at the rollout's end)."""

    agent: str | int  # "ego", a row of the sample's agents (0 = nearest to the ego = the ego), or "id:<agent id>"
    frame: int
    action: int  # MetaAction code
    frames: int


@dataclass
class MetaPlan:
    """Inputs of :meth:`RolloutEngine.run`: source [B, N], labels [B, N, T], injections [B, N, T] (-1 = none)."""

    source: Tensor
    meta: Tensor | None
    forced: Tensor | None

    def to(self, device: torch.device | str) -> MetaPlan:
        """A copy with every tensor on ``device``."""
        move = lambda t: None if t is None else t.to(device)  # noqa: E731
        return MetaPlan(source=move(self.source), meta=move(self.meta), forced=move(self.forced))


def parse_action(value: str | int, key: str) -> int:
    """A meta-action name (``left_lane_change``) or code -> code; unknown values fail naming ``key``."""
    if isinstance(value, int) and 0 <= value < len(META_ACTION_NAMES):
        return value
    name = str(value).lower()
    if name in META_ACTION_NAMES:
        return META_ACTION_NAMES.index(name)
    raise UserError(f"{key}={value!r}: unknown meta-action (one of {list(META_ACTION_NAMES)})")


def parse_injections(items: Sequence[Mapping[str, Any]], key: str = "inject") -> list[Injection]:
    """``[{agent: ego, frame: 10, action: left_lane_change, frames: 40}, ...]`` -> injections (errors name the key)."""
    out = []
    for i, item in enumerate(items):
        item = dict(item)
        unknown = sorted(set(item) - set(INJECTION_KEYS))
        missing = [k for k in INJECTION_KEYS if k not in item]
        if unknown or missing:
            raise UserError(f"{key}[{i}]: " + (f"unknown key {unknown[0]!r}" if unknown else f"missing {missing}")
                            + f" (keys: {list(INJECTION_KEYS)})")
        frames = item["frames"]
        if not isinstance(frames, int) or frames < 1:
            raise UserError(f"{key}[{i}].frames={frames!r}: must be a positive number of frames")
        if not isinstance(item["frame"], int):
            raise UserError(f"{key}[{i}].frame={item['frame']!r}: must be a frame index")
        out.append(Injection(agent=item["agent"], frame=item["frame"],
                             action=parse_action(item["action"], f"{key}[{i}].action"), frames=frames))
    return out


def resolve_agent(agent: str | int, ego_row: int, agent_id: Tensor, simulated: Tensor, key: str) -> int:
    """Row of ``agent`` in one scene. agent_id [N], simulated [N] bool; a non-simulated agent fails listing those."""
    rows = [int(r) for r in torch.nonzero(simulated).flatten()]
    listing = ", ".join(f"{r} (id {int(agent_id[r])})" for r in rows)
    if agent == "ego":
        row = ego_row
    elif isinstance(agent, int):
        row = agent
    elif isinstance(agent, str) and agent.startswith("id:") and agent[3:].lstrip("-").isdigit():
        matches = torch.nonzero(agent_id == int(agent[3:])).flatten()
        row = int(matches[0]) if len(matches) else -1
    else:
        raise UserError(f"{key}={agent!r}: name an agent as 'ego', a row number or 'id:<agent id>'")
    if not 0 <= row < simulated.shape[0] or not bool(simulated[row]):
        raise UserError(f"{key}={agent!r} is not a simulated agent of this scene; simulated rows: {listing}")
    return row


def build_plan(meta_action: Tensor, long_label: Tensor, simulated: Tensor, ego_index: Tensor, agent_id: Tensor,
               current: int, num_steps: int, horizon: str, ego: str = "sampled", others: str = "foundation",
               injections: Sequence[Injection] = ()) -> MetaPlan:
    """The plan of B scenes. meta_action [B, N, T], long_label [B, N], simulated [B, N] (the rollout's
    :func:`~arma.rollout.buffers.simulated_agents`), ego_index [B], agent_id [B, N]; ``horizon`` "frame" or
    "interval" (the model's meta-action kind)."""
    for name, value in (("ego", ego), ("others", others)):
        if value not in SOURCES:
            raise UserError(f"{name}={value!r}: must be one of {list(SOURCES)}")
    scenes, agents = simulated.shape
    frames = current + 1 + num_steps
    source = torch.full((scenes, agents), int(SOURCES[others]), dtype=torch.long)
    source[torch.arange(scenes), ego_index] = int(SOURCES[ego])
    labels = meta_action.long() if horizon == "frame" else interval_injection(long_label.long(), frames, current)
    forced = torch.full((scenes, agents, frames), -1, dtype=torch.long)
    for i, inj in enumerate(injections):
        if not current <= inj.frame < current + num_steps:
            raise UserError(f"inject[{i}].frame={inj.frame}: must lie in the generated future "
                            f"[{current}, {current + num_steps - 1}] (frame {current} is the current one)")
        if horizon == "interval" and (inj.frame != current or inj.frames < num_steps):
            raise UserError(f"inject[{i}]: this model takes one meta-action for the whole future interval: inject "
                            f"it at frame {current} (the current one) for frames >= {num_steps}, not frame="
                            f"{inj.frame}, frames={inj.frames}")
        for b in range(scenes):
            row = resolve_agent(inj.agent, int(ego_index[b]), agent_id[b], simulated[b], f"inject[{i}].agent")
            forced[b, row, inj.frame:inj.frame + inj.frames] = inj.action
    return MetaPlan(source=source, meta=labels, forced=forced)
