"""Bird's-eye PNG of one scene: map, signals by state, agent boxes, the ego's 9 s track.

``python -m arma.viz.render data/sumo/val --index 0 --out scene.png``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from arma.data.codes import POLYGON_TYPES, AgentType, MapType, SignalState, is_lane, is_road_edge, is_road_line  # noqa: E402
from arma.data.scene import HEADING, LENGTH, WIDTH, Scene, X, Y  # noqa: E402
from arma.data.split import scene_files  # noqa: E402
from arma.geometry.boxes import box_corners  # noqa: E402

_SIGNAL_COLORS = {
    SignalState.STOP: "red", SignalState.ARROW_STOP: "red", SignalState.FLASHING_STOP: "red",
    SignalState.CAUTION: "gold", SignalState.ARROW_CAUTION: "gold", SignalState.FLASHING_CAUTION: "gold",
    SignalState.GO: "limegreen", SignalState.ARROW_GO: "limegreen", SignalState.UNKNOWN: "grey",
}
_AGENT_COLORS = {AgentType.VEHICLE: "tab:blue", AgentType.PEDESTRIAN: "tab:green",
                 AgentType.CYCLIST: "tab:orange", AgentType.OTHER: "tab:purple", AgentType.UNSET: "grey"}
_YELLOW_LINES = frozenset(range(MapType.ROAD_LINE_BROKEN_SINGLE_YELLOW, MapType.ROAD_LINE_PASSING_DOUBLE_YELLOW + 1))


def draw_map(ax: plt.Axes, scene: Scene) -> None:
    lane, edge, line = is_lane(scene.map_type), is_road_edge(scene.map_type), is_road_line(scene.map_type)
    for k in range(scene.num_map_features):
        pts, kind = scene.polyline(k)[:, :2], int(scene.map_type[k])
        if lane[k]:
            ax.plot(pts[:, 0], pts[:, 1], color="0.75", lw=0.6, zorder=1)
        elif edge[k]:
            ax.plot(pts[:, 0], pts[:, 1], color="black", lw=1.2, zorder=2)
        elif line[k]:
            yellow = kind in _YELLOW_LINES
            ax.plot(pts[:, 0], pts[:, 1], color="goldenrod" if yellow else "0.55", lw=0.8,
                    ls="-" if yellow else (0, (4, 4)), zorder=2)
        elif kind in POLYGON_TYPES:
            ax.add_patch(Polygon(pts, closed=True, fill=False, hatch="///", ec="0.6", lw=0.5, zorder=1))
        elif kind == MapType.STOP_SIGN:
            ax.plot(pts[0, 0], pts[0, 1], marker="8", color="darkred", ms=5, zorder=3)


def draw_signals(ax: plt.Axes, scene: Scene, frame: int) -> None:
    if scene.signal_lane_id.size:
        colors = [_SIGNAL_COLORS[SignalState(int(s))] for s in scene.signal_state[frame]]
        ax.scatter(scene.signal_stop_point[:, 0], scene.signal_stop_point[:, 1], c=colors, s=14,
                   marker="s", edgecolors="black", linewidths=0.3, zorder=4)


def draw_agents(ax: plt.Axes, scene: Scene, frame: int) -> None:
    st, valid = scene.agent_state, scene.agent_valid
    for i in range(scene.num_agents):
        track = st[i, valid[i], X:Y + 1]
        ego = i == scene.ego_index
        if track.shape[0] > 1:
            ax.plot(track[:, 0], track[:, 1], color="crimson" if ego else "0.4", lw=1.6 if ego else 0.5,
                    alpha=1.0 if ego else 0.5, zorder=5 if ego else 3)
        if valid[i, frame]:
            s = st[i, frame]
            color = "crimson" if ego else _AGENT_COLORS[AgentType(int(scene.agent_type[i]))]
            ax.add_patch(Polygon(box_corners(*(np.asarray(s[c]) for c in (X, Y, HEADING, LENGTH, WIDTH))), closed=True,
                                 fc=color, ec="black", lw=0.4, alpha=0.9, zorder=6))


def render_scene(scene: Scene, out: str | Path, frame: int | None = None, margin: float = 25.0) -> Path:
    """Draw ``scene`` at ``frame`` (default: current) framing the ego's track; returns the PNG path."""
    frame = scene.current_index if frame is None else frame
    fig, ax = plt.subplots(figsize=(7, 7), dpi=130)
    draw_map(ax, scene)
    draw_signals(ax, scene, frame)
    draw_agents(ax, scene, frame)
    track = scene.agent_state[scene.ego_index, scene.agent_valid[scene.ego_index], X:Y + 1]  # [V, 2]
    (cx, cy), half = (track.min(0) + track.max(0)) / 2, (track.max(0) - track.min(0)).max() / 2 + margin
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.set_title(f"{scene.scenario_id}  (frame {frame}, t = {scene.timestamps[frame]:.1f} s)", fontsize=8)
    ax.tick_params(labelsize=6)
    return save_figure(fig, out)


def save_figure(fig: plt.Figure, out: str | Path) -> Path:
    """Write ``fig`` as a PNG at ``out`` (folders created) and close it."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("split_dir", help="a prepared split folder, e.g. data/sumo/val")
    p.add_argument("--index", type=int, default=0, help="scene index in the split")
    p.add_argument("--frame", type=int, default=None, help="frame to draw (default: current)")
    p.add_argument("--out", default="scene.png")
    args = p.parse_args(argv)
    files = scene_files(args.split_dir)
    if not 0 <= args.index < len(files):
        raise SystemExit(f"{args.split_dir}: --index {args.index} outside [0, {len(files)})")
    print(render_scene(Scene.load(files[args.index]), args.out, args.frame))


if __name__ == "__main__":
    main()
