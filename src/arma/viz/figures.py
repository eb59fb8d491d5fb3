"""The paper's rollout figures, drawn from the arrays of :mod:`arma.viz.figure_data` (scenes and rollouts only,
no model): decision following per model kind (Fig. 3), closed-loop rollouts coloured frame by frame by meta-action
(Fig. 5), and per-frame meta-action probabilities with the acceleration and yaw-rate distributions beside the BEV
(Figs. 7–10). Each function returns the figure; a model kind whose checkpoint is missing gets an empty panel that
says so in its title."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from arma.data.scene import Scene  # noqa: E402
from arma.labels.meta_action import META_ACTION_NAMES  # noqa: E402
from arma.viz.figure_data import Case, DecisionPanel, IntentTrace, Missing, SceneRollouts, intent_trace  # noqa: E402
from arma.viz.render import draw_agents, draw_map, draw_signals  # noqa: E402
from arma.viz.rollouts import META_ACTION_COLORS, NO_META_COLOR, meta_action_color, square_view  # noqa: E402

META_ACTION_SHORT = ("ST", "KL", "LLC", "RLC", "TL", "TR", "LU", "RU")  # META_ACTION_NAMES abbreviated
NOT_FOLLOWED_COLOR = "0.35"
PANEL_LETTERS = "abcdefghij"


def short_name(action: int) -> str:
    """The abbreviation of a MetaAction code ("none" for -1)."""
    return META_ACTION_SHORT[action] if 0 <= action < len(META_ACTION_SHORT) else "none"


def scene_at(rollouts: SceneRollouts, rollout: int, frame: int) -> Scene:
    """Rollout ``rollout``'s scene (its agents on their generated futures) with every track cut after ``frame``."""
    rolled = rollouts.rolled[rollout]
    valid = rolled.agent_valid & (np.arange(rolled.num_steps) <= frame)[None]  # [N_scene, T]
    return dataclasses.replace(rolled, agent_valid=valid)


def draw_bev(ax: plt.Axes, scene: Scene, frame: int) -> None:
    """Map, signals and agent boxes (with their tracks up to ``frame``) of ``scene`` at ``frame``."""
    draw_map(ax, scene)
    draw_signals(ax, scene, frame)
    draw_agents(ax, scene, frame)


def frame_view(ax: plt.Axes, points: np.ndarray, margin: float) -> None:
    """A square view around ``points`` [M, 2] (non-finite rows ignored), with small tick labels."""
    square_view(ax, points, margin)
    ax.tick_params(labelsize=6)


def _missing_panel(ax: plt.Axes, missing: Missing, letter: str) -> None:
    ax.set_title(f"({letter}) {missing.title}", fontsize=7, color="darkred")
    ax.text(0.5, 0.5, "missing", ha="center", va="center", fontsize=14, color="darkred", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _ego_history(rollouts: SceneRollouts) -> np.ndarray:
    """[current + 1, 2] the ego's logged track up to the current frame."""
    return rollouts.arrays["states"][0, rollouts.ego, :rollouts.current + 1, :2]


def plot_decision_following(panels: Mapping[str, DecisionPanel | Missing], margin: float = 12.0) -> plt.Figure:
    """Paper Fig. 3: each model kind's sampled ego futures under the injected decision, those the labeler finds
    performing it in the decision's colour, the others grey; one shared view."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.6), dpi=130, squeeze=False)
    present = [p for p in panels.values() if isinstance(p, DecisionPanel)]
    points = np.concatenate([np.zeros((0, 2)), *(np.concatenate([p.rollouts.ego_future()[..., :2].reshape(-1, 2),
                                                                  _ego_history(p.rollouts)]) for p in present)])
    target = present[0].target if present else None
    for ax, letter, (kind, panel) in zip(axes[0], PANEL_LETTERS, panels.items(), strict=False):
        if isinstance(panel, Missing):
            _missing_panel(ax, panel, letter)
            continue
        r = panel.rollouts
        draw_bev(ax, scene_at(r, 0, r.current), r.current)
        futures = r.ego_future()[..., :2]  # [R, S + 1, 2]
        for xy, ok in zip(futures, panel.performed, strict=True):
            ax.plot(xy[:, 0], xy[:, 1], lw=1.3 if ok else 1.0, zorder=8, alpha=0.9,
                    color=META_ACTION_COLORS[panel.target] if ok else NOT_FOLLOWED_COLOR, ls="-" if ok else "--")
        action = META_ACTION_NAMES[panel.target].replace("_", " ")
        follows = f"{int(panel.performed.sum())}/{panel.performed.size} follow {action}"
        injected = "not injected" if kind == "foundation" else f"{action} injected"
        ax.set_title(f"({letter}) {r.title}: {follows}\n({injected}, {r.num_steps} steps)", fontsize=7)
        frame_view(ax, points, margin)
    if target is not None:
        fig.legend(handles=[Line2D([], [], color=META_ACTION_COLORS[target], lw=1.5, label="follows (labeler)"),
                            Line2D([], [], color=NOT_FOLLOWED_COLOR, lw=1.0, ls="--", label="does not follow")],
                   loc="lower center", ncol=2, fontsize=7, frameon=False)
    scenes = {p.rollouts.scene.scenario_id for p in present}
    fig.suptitle(f"Decision following: {', '.join(sorted(scenes)) or 'no model'}", fontsize=9)
    return fig


def _meta_legend(fig: plt.Figure) -> None:
    handles = [Line2D([], [], ls="", marker="o", color=META_ACTION_COLORS[c], label=META_ACTION_SHORT[c])
               for c in range(len(META_ACTION_NAMES))]
    handles.append(Line2D([], [], ls="", marker="o", color=NO_META_COLOR, label="none"))
    handles.append(Line2D([], [], ls="", marker="o", mfc="white", mec="black", mew=1.2, label="injected"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7, frameon=False)


def draw_meta_dots(ax: plt.Axes, xy: np.ndarray, actions: np.ndarray, injected: np.ndarray, size: float = 9.0,
                   alpha: float = 1.0) -> None:
    """The ego's states as dots coloured by the meta-action in force. xy [S, 2], actions [S], injected [S]."""
    colors = [meta_action_color(int(a)) for a in actions]
    ax.scatter(xy[:, 0], xy[:, 1], c=colors, s=size, zorder=9, alpha=alpha, linewidths=0.0)
    if injected.any():
        ax.scatter(xy[injected, 0], xy[injected, 1], s=size * 2.2, facecolors="none", edgecolors="black",
                   linewidths=0.8, zorder=10, alpha=alpha)


def _case_title(case: Case, rollouts: SceneRollouts) -> str:
    injected = rollouts.arrays["injected_action"][rollouts.ego] >= 0
    how = "sampled meta-actions" if case.action is None else (
        f"{case.action.replace('_', ' ')} injected at frame {rollouts.current} "
        f"({int(injected.sum())} frame{'' if injected.sum() == 1 else 's'})")
    return f"{case.title}\n{rollouts.scene.scenario_id}\n{how}"


def plot_closed_loop(cases: Sequence[tuple[Case, SceneRollouts | Missing]], rollout: int = 0,
                     margin: float = 10.0) -> plt.Figure:
    """Paper Fig. 5: one closed-loop rollout per case, the ego's state at every generated frame as a dot in the
    colour of the meta-action in force (injected frames ringed), the other agents' generated futures grey."""
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 4.8), dpi=130, squeeze=False)
    for ax, letter, (case, r) in zip(axes[0], PANEL_LETTERS, cases, strict=False):
        if isinstance(r, Missing):
            _missing_panel(ax, r, letter)
            continue
        t, steps = r.current, r.num_steps
        draw_bev(ax, scene_at(r, rollout, t), t)
        states, sim = r.arrays["states"][rollout], r.arrays["simulated"]  # [N, T, 4], [N]
        for n in np.flatnonzero(sim):
            if n != r.ego:
                ax.plot(states[n, t:t + steps + 1, 0], states[n, t:t + steps + 1, 1], color="0.55", lw=0.6,
                        zorder=7)
        xy = states[r.ego, t + 1:t + steps + 1, :2]  # [S, 2] the frame each step generates
        draw_meta_dots(ax, xy, r.arrays["meta_actions"][rollout, r.ego], r.arrays["injected_action"][r.ego] >= 0)
        ax.set_title(f"({letter}) {_case_title(case, r)}", fontsize=7)
        frame_view(ax, np.concatenate([xy, _ego_history(r)]), margin)
    _meta_legend(fig)
    fig.suptitle("Closed-loop rollouts, ego coloured frame by frame by meta-action", fontsize=9)
    return fig


def snapshot_steps(steps: int, count: int = 4) -> list[int]:
    """``count`` evenly spread step indices in [0, steps)."""
    return sorted({int(s) for s in np.linspace(0, steps - 1, count).round()})


def _bars(ax: plt.Axes, bins: np.ndarray, p: np.ndarray, title: str, xlabel: str, unit: str) -> None:
    """A distribution over sorted bins [n] drawn bin by bin (the grid is denser near 0), the likeliest bin red;
    ticks at the extremes and at 0."""
    x = np.arange(bins.size)
    ax.bar(x, p, width=0.85, color="tab:gray")
    ax.bar(x[int(np.argmax(p))], p.max(), width=0.85, color="tab:red")
    ticks = sorted({0, int(np.argmin(np.abs(bins))), bins.size - 1})
    ax.set_xticks(ticks, [f"{bins[i]:+.2g}" for i in ticks])
    ax.set_ylim(0, max(0.05, 1.15 * float(p.max())))
    ax.set_title(title, fontsize=7)
    ax.set_xlabel(f"{xlabel} ({unit})", fontsize=6)
    ax.tick_params(labelsize=5)


def _missing_figure(missing: Missing, title: str) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    _missing_panel(ax, missing, "a")
    fig.suptitle(title, fontsize=9)
    return fig


def plot_intent(rollouts: SceneRollouts | Missing, rollout: int = 0, snapshots: Sequence[int] | None = None,
                title: str = "", margin: float = 8.0) -> plt.Figure:
    """Paper Figs. 7–10: the ego's meta-action probabilities over every frame of ``rollout`` (top, the class in
    force dotted, injected frames shaded), then per snapshot step the BEV at that frame beside p(c_t), the
    acceleration and the yaw-rate distributions of the control token drawn there."""
    if isinstance(rollouts, Missing):
        return _missing_figure(rollouts, title)
    trace = intent_trace(rollouts, rollout)
    steps = snapshot_steps(trace.frames.size) if snapshots is None else list(snapshots)
    fig = plt.figure(figsize=(11, 2.6 + 2.5 * len(steps)), dpi=120)
    grid = fig.add_gridspec(1 + len(steps), 4, width_ratios=(1.6, 1, 1, 1), height_ratios=(0.8, *[1.0] * len(steps)),
                            hspace=0.6, wspace=0.3)
    _timeline(fig.add_subplot(grid[0, :]), trace, steps)
    t, ego = rollouts.current, rollouts.ego
    xy = rollouts.arrays["states"][rollout, ego, t + 1:t + 1 + trace.frames.size, :2]  # [S, 2]
    view = np.concatenate([xy, _ego_history(rollouts)])
    dc = trace.meta_probs.shape[1]
    for row, step in enumerate(steps, start=1):
        frame = int(trace.frames[step])
        ax = fig.add_subplot(grid[row, 0])
        draw_bev(ax, scene_at(rollouts, rollout, frame), frame)
        draw_meta_dots(ax, xy[:step], trace.meta_actions[:step], trace.injected[:step])
        draw_meta_dots(ax, xy[step:], trace.meta_actions[step:], trace.injected[step:], alpha=0.25)
        frame_view(ax, view, margin)
        ax.set_title(f"frame {frame}: {short_name(int(trace.meta_actions[step]))} in force"
                     + (" (injected)" if trace.injected[step] else ""), fontsize=7)
        meta_ax = fig.add_subplot(grid[row, 1])
        meta_ax.bar(np.arange(dc), trace.meta_probs[step], color=[META_ACTION_COLORS[c] for c in range(dc)],
                    edgecolor=["black" if c == trace.meta_actions[step] else "none" for c in range(dc)])
        meta_ax.set_xticks(np.arange(dc), META_ACTION_SHORT[:dc])
        meta_ax.set_ylim(0, 1)
        meta_ax.set_title("meta-action probability (outlined: in force)", fontsize=7)
        meta_ax.tick_params(labelsize=5)
        _bars(fig.add_subplot(grid[row, 2]), trace.acc_bins, trace.acc_probs[step], "acceleration",
              "decelerate ← → accelerate", "m/s²")
        yaw_ax = fig.add_subplot(grid[row, 3])
        _bars(yaw_ax, trace.yaw_bins, trace.yaw_probs[step], "yaw rate", "left ← → right", "rad/s")
        yaw_ax.invert_xaxis()
    _meta_legend(fig)
    which = f"{rollouts.scene.scenario_id}: {rollouts.title}, rollout {rollout}"
    fig.suptitle(f"{title}\n{which}" if title else which, fontsize=9)
    return fig


def _timeline(ax: plt.Axes, trace: IntentTrace, steps: Sequence[int]) -> None:
    """p(c_t) per frame as an image [d_c, S], the class in force as dots, injected frames shaded."""
    frames, dc = trace.frames, trace.meta_probs.shape[1]
    ax.imshow(trace.meta_probs.T, aspect="auto", origin="lower", cmap="Greys", vmin=0.0, vmax=1.0,
              extent=(frames[0] - 0.5, frames[-1] + 0.5, -0.5, dc - 0.5), interpolation="nearest")
    ax.scatter(frames, trace.meta_actions, c=[meta_action_color(int(a)) for a in trace.meta_actions], s=8, zorder=3)
    if trace.injected.any():
        ax.axvspan(frames[trace.injected].min() - 0.5, frames[trace.injected].max() + 0.5, color="gold", alpha=0.25,
                   zorder=1, label="injected")
        ax.legend(loc="upper right", fontsize=6, frameon=False)
    for step in steps:
        ax.axvline(frames[step], color="tab:red", lw=0.6, ls=":")
    ax.set_yticks(np.arange(dc), META_ACTION_SHORT[:dc])
    ax.set_xlabel("frame", fontsize=6)
    ax.set_title("per-frame meta-action probabilities (dark = likely; dots: class in force)", fontsize=7)
    ax.tick_params(labelsize=6)

