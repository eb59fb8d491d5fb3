"""Bird's-eye PNG of generated rollouts: the scene's map and signals, the agents at the current frame, and every
rollout's future coloured by the meta-action in force (injected stretches thick and solid, sampled ones thin and
dashed), with a legend of the meta-action colours."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from arma.data.scene import Scene, X, Y  # noqa: E402
from arma.labels.meta_action import META_ACTION_NAMES, MetaAction  # noqa: E402
from arma.viz.render import draw_agents, draw_map, draw_signals, save_figure  # noqa: E402

META_ACTION_COLORS: dict[int, str] = {
    MetaAction.STATIONARY: "tab:brown", MetaAction.KEEP_LANE: "tab:blue",
    MetaAction.LEFT_LANE_CHANGE: "tab:orange", MetaAction.RIGHT_LANE_CHANGE: "tab:green",
    MetaAction.TURN_LEFT: "tab:purple", MetaAction.TURN_RIGHT: "tab:olive",
    MetaAction.LEFT_U_TURN: "tab:pink", MetaAction.RIGHT_U_TURN: "tab:cyan",
}
NO_META_COLOR = "0.25"  # agents without a meta-action (foundation source, regression without command)
INJECTED_STYLE = {"linewidths": 2.6, "linestyles": "solid", "alpha": 1.0}
SAMPLED_STYLE = {"linewidths": 0.9, "linestyles": (0, (3, 2)), "alpha": 0.8}


@dataclass(frozen=True)
class Run:
    """Consecutive generated steps of one agent in one rollout under one meta-action, injected or not."""

    points: np.ndarray  # [L + 1, 2] x, y from the first step's frame to the frame after the last step
    action: int  # MetaAction code, -1 = none
    injected: bool


def meta_action_runs(xy: np.ndarray, actions: np.ndarray, injected: np.ndarray) -> list[Run]:
    """Split one future into runs. xy [S + 1, 2] (current frame first), actions [S], injected [S] bool."""
    runs, start = [], 0
    steps = actions.shape[0]
    for k in range(1, steps + 1):
        if k == steps or actions[k] != actions[start] or injected[k] != injected[start]:
            runs.append(Run(points=xy[start:k + 1], action=int(actions[start]), injected=bool(injected[start])))
            start = k
    return runs


def meta_action_color(action: int) -> str:
    return META_ACTION_COLORS.get(action, NO_META_COLOR)


def rollout_runs(states: np.ndarray, valid: np.ndarray, meta_actions: np.ndarray, injected: np.ndarray,
                 current: int) -> list[Run]:
    """Runs of every rollout of every agent valid at the current frame.

    states [R, N, T, 4], valid [R, N, T], meta_actions [R, N, S], injected [N, S] bool (T = current + 1 + S)."""
    rollouts, agents, steps = meta_actions.shape
    runs = []
    for r in range(rollouts):
        for n in range(agents):
            if valid[r, n, current]:
                xy = states[r, n, current:current + steps + 1, :2]  # [S + 1, 2]
                runs.extend(meta_action_runs(xy, meta_actions[r, n], injected[n]))
    return runs


def _draw_runs(ax: plt.Axes, runs: list[Run]) -> None:
    for injected, style, zorder in ((False, SAMPLED_STYLE, 7), (True, INJECTED_STYLE, 8)):
        chosen = [run for run in runs if run.injected == injected]
        if chosen:
            ax.add_collection(LineCollection([run.points for run in chosen], zorder=zorder,
                                             colors=[meta_action_color(run.action) for run in chosen], **style))


def _legend(ax: plt.Axes) -> None:
    handles = [Line2D([], [], color=META_ACTION_COLORS[c], lw=2.5, label=name)
               for c, name in enumerate(META_ACTION_NAMES)]
    handles.append(Line2D([], [], color=NO_META_COLOR, lw=2.5, label="none"))
    handles.append(Line2D([], [], color="black", lw=INJECTED_STYLE["linewidths"], label="injected"))
    handles.append(Line2D([], [], color="black", lw=SAMPLED_STYLE["linewidths"], ls=SAMPLED_STYLE["linestyles"],
                          label="sampled"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False,
              title="meta-action", title_fontsize=7)


def _frame(ax: plt.Axes, runs: list[Run], history: np.ndarray, margin: float) -> None:
    """Square view around every drawn point. history [M, 2]."""
    square_view(ax, np.concatenate([history, *(run.points for run in runs)], axis=0), margin)


def square_view(ax: plt.Axes, points: np.ndarray, margin: float) -> None:
    """A square, equal-aspect view around ``points`` [M, 2] (non-finite rows ignored)."""
    points = points[np.isfinite(points).all(axis=1)]
    lo, hi = points.min(axis=0), points.max(axis=0)
    (cx, cy), half = (lo + hi) / 2, (hi - lo).max() / 2 + margin
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")


def draw_rollouts(ax: plt.Axes, scene: Scene, states: np.ndarray, valid: np.ndarray, meta_actions: np.ndarray,
                  injected: np.ndarray, agent_index: np.ndarray, current: int, title: str = "",
                  margin: float = 15.0) -> None:
    """Draw R rollouts of the sample's agents over ``scene`` into ``ax`` (arrays as :func:`render_rollouts`)."""
    runs = rollout_runs(states, valid, meta_actions, injected, current)
    past = np.arange(scene.num_steps) <= current
    history = dataclasses.replace(scene, agent_valid=scene.agent_valid & past)  # logged tracks up to now
    rows = agent_index[valid[0, :, current]]
    draw_map(ax, scene)
    draw_signals(ax, scene, current)
    draw_agents(ax, history, current)
    _draw_runs(ax, runs)
    _legend(ax)
    _frame(ax, runs, scene.agent_state[rows, current, X:Y + 1], margin)
    ax.set_title(title or f"{scene.scenario_id}: {states.shape[0]} rollouts", fontsize=8)
    ax.tick_params(labelsize=6)


def render_rollouts(scene: Scene, states: np.ndarray, valid: np.ndarray, meta_actions: np.ndarray,
                    injected: np.ndarray, agent_index: np.ndarray, current: int, out: str | Path, title: str = "",
                    margin: float = 15.0) -> Path:
    """Draw R rollouts of the sample's agents over ``scene``; returns the PNG path.

    states [R, N, T, 4], valid [R, N, T], meta_actions [R, N, S], injected [N, S] bool, agent_index [N]
    (the scene row of each rollout agent row)."""
    fig, ax = plt.subplots(figsize=(8, 7), dpi=130)
    draw_rollouts(ax, scene, states, valid, meta_actions, injected, agent_index, current, title, margin)
    return save_figure(fig, out)


def focus_points(runs: Mapping[str, Mapping[str, np.ndarray]], row: int, current: int) -> np.ndarray:
    """Every valid position of agent ``row`` from the current frame on, over all samples of all runs: [M, 2]."""
    return np.concatenate([arrays["states"][:, row, current:, :2][arrays["valid"][:, row, current:]]
                           for arrays in runs.values()], axis=0)


def render_rollout_pair(scene: Scene, runs: Mapping[str, Mapping[str, np.ndarray]], current: int, out: str | Path,
                        margin: float = 15.0, focus: int | None = None) -> Path:
    """Side-by-side panels of the same scene's rollouts, one per run (e.g. the target injected, and the same seed
    without it); each run holds generate.py's arrays (states, valid, meta_actions, injected_action,
    agent_index). ``focus``: an agent row whose samples (of every run) all panels frame alike, instead of
    every agent's."""
    fig, axes = plt.subplots(1, len(runs), figsize=(7 * len(runs), 6.5), dpi=110, squeeze=False)
    for ax, (title, arrays) in zip(axes[0], runs.items(), strict=True):
        draw_rollouts(ax, scene, arrays["states"], arrays["valid"], arrays["meta_actions"],
                      arrays["injected_action"] >= 0, arrays["agent_index"], current, title, margin)
        if focus is not None:
            square_view(ax, focus_points(runs, focus, current), margin)
    return save_figure(fig, out)
