"""A self-contained HTML viewer of rollouts: one file (inline JSON payload, inline JS on ``<canvas>``, no server,
no network) with the scene's map and signals, every agent's box per frame coloured by the meta-action in force,
a frame slider with play / pause, a sample selector, one canvas per named rollout set side by side (e.g.
``injected`` next to ``sampled``), a legend of the meta-action colours and the ego's verdict per sample."""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import to_hex

from arma.data.codes import POLYGON_TYPES, MapType, SignalState, is_lane, is_road_edge, is_road_line
from arma.data.scene import HEADING, LENGTH, WIDTH, Scene, X, Y
from arma.labels.meta_action import META_ACTION_NAMES
from arma.viz.render import _SIGNAL_COLORS
from arma.viz.rollouts import NO_META_COLOR, meta_action_color

DECIMALS = 2  # of every coordinate and heading in the payload
PAYLOAD_ID = "payload"
_BROKEN_LINES = frozenset({MapType.ROAD_LINE_BROKEN_SINGLE_WHITE, MapType.ROAD_LINE_BROKEN_SINGLE_YELLOW,
                           MapType.ROAD_LINE_BROKEN_DOUBLE_YELLOW})
_YELLOW_LINES = frozenset(range(MapType.ROAD_LINE_BROKEN_SINGLE_YELLOW, MapType.ROAD_LINE_PASSING_DOUBLE_YELLOW + 1))

Verdict = str | Mapping[str, Any]


@dataclass(frozen=True)
class RolloutSet:
    """R rollouts of the viewer's A agents over T frames, under one name."""

    name: str
    x: np.ndarray  # float [R, A, T]
    y: np.ndarray  # float [R, A, T]
    heading: np.ndarray  # float [R, A, T] rad, CCW from +x
    valid: np.ndarray  # bool [R, A, T]
    meta_action: np.ndarray  # int [R, A, T] MetaAction in force at each frame, -1 = none (history, foundation)
    injected: np.ndarray  # bool [R, A, T] that meta-action was injected
    verdicts: Sequence[Verdict] | None = None  # [R] the ego's verdict per sample

    @classmethod
    def from_steps(cls, name: str, states: np.ndarray, valid: np.ndarray, meta_actions: np.ndarray,
                   injected: np.ndarray, current: int, verdicts: Sequence[Verdict] | None = None) -> RolloutSet:
        """From the rollout layout: states [R, A, T, 4] (x, y, θ, v), valid [R, A, T], meta_actions [R, A, S] and
        injected [A, S] bool per step, T = current + 1 + S. Step k yields frame current + 1 + k."""
        r, a, t = valid.shape
        steps = meta_actions.shape[2]
        if t != current + 1 + steps or states.shape[:3] != (r, a, t) or injected.shape != (a, steps):
            raise ValueError(f"rollout set {name!r}: states {states.shape}, valid {valid.shape}, meta_actions "
                             f"{meta_actions.shape}, injected {injected.shape} do not fit current={current}")
        meta = np.full((r, a, t), -1, np.int64)
        meta[..., current + 1:] = meta_actions
        forced = np.zeros((r, a, t), bool)
        forced[..., current + 1:] = injected[None]
        return cls(name=name, x=states[..., 0], y=states[..., 1], heading=states[..., 2], valid=valid.astype(bool),
                   meta_action=meta, injected=forced & (meta >= 0), verdicts=verdicts)


def _rounded(values: np.ndarray, valid: np.ndarray) -> list[Any]:
    """Nested lists of ``values`` rounded to DECIMALS, None where not ``valid`` (same shape)."""
    out = np.round(values.astype(np.float64), DECIMALS).astype(object)
    out[~valid] = None
    return out.tolist()


def _flat(points: np.ndarray) -> list[float]:
    """[n, 2+] points -> [x0, y0, x1, y1, ...] rounded."""
    return np.round(points[:, :2].astype(np.float64), DECIMALS).ravel().tolist()


def _view(sets: Sequence[RolloutSet], extra: np.ndarray, margin: float) -> list[float]:
    """Square [x0, y0, x1, y1] around every valid rollout point and ``extra`` [M, 2]."""
    points = [np.stack((s.x[s.valid], s.y[s.valid]), axis=-1) for s in sets] + [extra]
    xy = np.concatenate(points, axis=0).astype(np.float64)
    xy = xy[np.isfinite(xy).all(axis=1)]
    centre, half = (xy.min(axis=0) + xy.max(axis=0)) / 2, (xy.max(axis=0) - xy.min(axis=0)).max() / 2 + margin
    return np.round(np.concatenate((centre - half, centre + half)), DECIMALS).tolist()


def _map_kind(code: int, lane: bool, edge: bool, line: bool) -> str | None:
    if lane:
        return "lane"
    if edge:
        return "edge"
    if line:
        return ("yellow" if code in _YELLOW_LINES else "white") + ("_broken" if code in _BROKEN_LINES else "")
    if code in POLYGON_TYPES:
        return "polygon"
    if code == MapType.STOP_SIGN:
        return "stop_sign"
    return None


def map_payload(scene: Scene, view: Sequence[float]) -> dict[str, list[list[float]]]:
    """Map features touching ``view`` [x0, y0, x1, y1], flat point lists by kind (lane, edge, white, white_broken,
    yellow, yellow_broken, polygon, stop_sign)."""
    x0, y0, x1, y1 = view
    lane, edge, line = is_lane(scene.map_type), is_road_edge(scene.map_type), is_road_line(scene.map_type)
    out: dict[str, list[list[float]]] = {}
    for k in range(scene.num_map_features):
        kind = _map_kind(int(scene.map_type[k]), bool(lane[k]), bool(edge[k]), bool(line[k]))
        pts = scene.polyline(k)
        inside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
        if kind is not None and inside.any():
            out.setdefault(kind, []).append(_flat(pts))
    return out


def _agent_sizes(scene: Scene, rows: np.ndarray) -> np.ndarray:
    """[len(rows), 2] length, width at the current frame, else at the row's first valid frame."""
    valid = scene.agent_valid[rows]  # [A, T]
    frame = np.where(valid[:, scene.current_index], scene.current_index, valid.argmax(axis=1))
    sizes = scene.agent_state[rows, frame][:, [LENGTH, WIDTH]]
    return np.round(np.nan_to_num(sizes.astype(np.float64)), DECIMALS)


def _set_payload(s: RolloutSet) -> dict[str, Any]:
    if s.verdicts is not None and len(s.verdicts) != s.valid.shape[0]:
        raise ValueError(f"rollout set {s.name!r}: {len(s.verdicts)} verdicts for {s.valid.shape[0]} samples")
    return {"name": s.name, "x": _rounded(s.x, s.valid), "y": _rounded(s.y, s.valid),
            "h": _rounded(s.heading, s.valid), "meta": s.meta_action.astype(int).tolist(),
            "injected": s.injected.astype(int).tolist(),
            "verdicts": None if s.verdicts is None else [v if isinstance(v, str) else dict(v) for v in s.verdicts]}


def viewer_payload(scene: Scene, agent_index: np.ndarray, sets: Sequence[RolloutSet], title: str = "",
                   margin: float = 15.0) -> dict[str, Any]:
    """Everything the viewer draws, as JSON-ready values. agent_index [A]: the scene row of each rollout agent."""
    if not sets:
        raise ValueError("the viewer needs at least one rollout set")
    shapes = {s.valid.shape for s in sets}
    if len(shapes) != 1 or next(iter(shapes))[1] != agent_index.shape[0]:
        raise ValueError(f"rollout sets of shapes {sorted(shapes)} for {agent_index.shape[0]} agents: every set "
                         "needs [R, A, T] with A = len(agent_index)")
    frames = next(iter(shapes))[2]
    if frames > scene.num_steps:
        raise ValueError(f"rollouts of {frames} frames exceed the scene's {scene.num_steps}")
    ego = scene.ego_index
    ego_log = scene.agent_state[ego, :frames][scene.agent_valid[ego, :frames]][:, [X, Y]]  # [V, 2]
    view = _view(sets, ego_log, margin)
    others = np.setdiff1d(np.arange(scene.num_agents), agent_index)
    others = others[scene.agent_valid[others, :frames].any(axis=1)]  # scene agents outside the rollouts, logged
    log_valid = scene.agent_valid[others, :frames]
    log_state = scene.agent_state[others, :frames]  # [B, T, 9]
    signals = scene.signal_stop_point[:, :2]
    codes = sorted(int(s) for s in SignalState)
    return {
        "title": title or scene.scenario_id, "scenario_id": scene.scenario_id, "frames": frames,
        "current": scene.current_index, "dt": round(float(np.median(np.diff(scene.timestamps))), 3),
        "view": view, "map": map_payload(scene, view),
        "signals": {"xy": np.round(signals.astype(np.float64), DECIMALS).tolist(),
                    "state": scene.signal_state[:frames].astype(int).tolist(),
                    "colors": {str(c): to_hex(_SIGNAL_COLORS[SignalState(c)]) for c in codes}},
        "agents": {"size": _agent_sizes(scene, agent_index).tolist(), "id": scene.agent_id[agent_index].tolist(),
                   "type": scene.agent_type[agent_index].astype(int).tolist(),
                   "ego": int(np.flatnonzero(agent_index == ego)[0]) if (agent_index == ego).any() else -1},
        "log": {"size": _agent_sizes(scene, others).tolist(), "x": _rounded(log_state[..., X], log_valid),
                "y": _rounded(log_state[..., Y], log_valid), "h": _rounded(log_state[..., HEADING], log_valid)},
        "ego_log": _flat(ego_log),
        "meta_names": list(META_ACTION_NAMES),
        "meta_colors": [to_hex(meta_action_color(c)) for c in range(len(META_ACTION_NAMES))],
        "none_color": to_hex(NO_META_COLOR),
        "sets": [_set_payload(s) for s in sets],
    }


def write_viewer(scene: Scene, agent_index: np.ndarray, sets: Sequence[RolloutSet], out: str | Path,
                 title: str = "", margin: float = 15.0) -> Path:
    """Write the viewer of ``sets`` over ``scene`` as one HTML file at ``out``; returns its path.
    agent_index [A]: the scene row of each rollout agent (the scene's other agents are drawn from the log)."""
    payload = viewer_payload(scene, agent_index, sets, title, margin)
    data = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    page = _PAGE.replace("__TITLE__", html.escape(payload["title"])).replace("__PAYLOAD__", data)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>__TITLE__</title>
<style>
body { font-family: sans-serif; font-size: 13px; margin: 12px; color: #222; }
h1 { font-size: 14px; white-space: pre-line; margin: 0 0 8px; }
#controls { display: flex; gap: 10px; align-items: center; margin-bottom: 8px; }
#slider { width: 420px; }
#sets { display: flex; flex-wrap: wrap; gap: 12px; }
figure { margin: 0; }
figcaption { font-weight: bold; margin-bottom: 4px; }
canvas { border: 1px solid #999; background: #fff; }
.verdict { max-width: 600px; margin-top: 4px; font-family: monospace; white-space: pre-wrap; }
#legend { display: flex; flex-wrap: wrap; gap: 10px; margin-top: 8px; }
.swatch { display: inline-block; width: 12px; height: 12px; margin-right: 4px; vertical-align: middle; }
</style>
</head>
<body>
<h1 id="title">__TITLE__</h1>
<div id="controls">
<button id="play" type="button">play</button>
<input id="slider" type="range" min="0" value="0" step="1">
<span id="frame"></span>
<label>sample <select id="sample"></select></label>
<label>zoom <input id="zoom" type="range" min="1" max="8" step="0.5" value="1"></label>
<label><input id="follow" type="checkbox"> follow the ego</label>
</div>
<div id="sets"></div>
<div id="legend"></div>
<script type="application/json" id="payload">__PAYLOAD__</script>
<script>
"use strict";
const P = JSON.parse(document.getElementById("payload").textContent);
const SIZE = 600;
const slider = document.getElementById("slider");
const frameLabel = document.getElementById("frame");
const sampleSelect = document.getElementById("sample");
const playButton = document.getElementById("play");
const zoomInput = document.getElementById("zoom");
const followBox = document.getElementById("follow");
const MAP_STYLE = {
  lane: ["#bfbfbf", 1, []], edge: ["#000000", 1.5, []], white: ["#8c8c8c", 1, []],
  white_broken: ["#8c8c8c", 1, [6, 6]], yellow: ["#daa520", 1, []], yellow_broken: ["#daa520", 1, [6, 6]],
  polygon: ["#999999", 1, [2, 2]],
};
const LOG_COLOR = "#d0d0d0";
const EGO_COLOR = "#dc143c";

const [vx0, vy0, vx1, vy1] = P.view;
let cx = (vx0 + vx1) / 2, cy = (vy0 + vy1) / 2, scale = SIZE / (vx1 - vx0);  // set per canvas by setView
const px = (x) => SIZE / 2 + (x - cx) * scale;
const py = (y) => SIZE / 2 - (y - cy) * scale;

function setView(set, frame, r) {
  const ego = P.agents.ego, x = ego >= 0 ? set.x[r][ego][frame] : null;
  const follow = followBox.checked && x !== null;
  cx = follow ? x : (vx0 + vx1) / 2;
  cy = follow ? set.y[r][ego][frame] : (vy0 + vy1) / 2;
  scale = Number(zoomInput.value) * SIZE / (vx1 - vx0);
}

function polyline(ctx, flat, closed) {
  ctx.beginPath();
  for (let i = 0; i < flat.length; i += 2) {
    if (i === 0) ctx.moveTo(px(flat[i]), py(flat[i + 1])); else ctx.lineTo(px(flat[i]), py(flat[i + 1]));
  }
  if (closed) ctx.closePath();
  ctx.stroke();
}

function drawMap(ctx, frame) {
  for (const [kind, lines] of Object.entries(P.map)) {
    if (kind === "stop_sign") continue;
    const [color, width, dash] = MAP_STYLE[kind];
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash);
    for (const flat of lines) polyline(ctx, flat, kind === "polygon");
  }
  ctx.setLineDash([]);
  ctx.fillStyle = "#8b0000";
  for (const flat of P.map.stop_sign || []) {
    ctx.beginPath(); ctx.arc(px(flat[0]), py(flat[1]), 4, 0, 2 * Math.PI); ctx.fill();
  }
  P.signals.xy.forEach(([x, y], i) => {
    ctx.fillStyle = P.signals.colors[P.signals.state[frame][i]];
    ctx.fillRect(px(x) - 3, py(y) - 3, 6, 6);
  });
}

function drawBox(ctx, x, y, h, size, fill, stroke, width) {
  const [l, w] = size;
  const c = Math.cos(h), s = Math.sin(h);
  const corners = [[l / 2, w / 2], [-l / 2, w / 2], [-l / 2, -w / 2], [l / 2, -w / 2]];
  ctx.beginPath();
  corners.forEach(([a, b], i) => {
    const X = px(x + a * c - b * s), Y = py(y + a * s + b * c);
    if (i === 0) ctx.moveTo(X, Y); else ctx.lineTo(X, Y);
  });
  ctx.closePath();
  ctx.fillStyle = fill; ctx.fill();
  ctx.strokeStyle = stroke; ctx.lineWidth = width; ctx.stroke();
  ctx.beginPath(); ctx.moveTo(px(x), py(y)); ctx.lineTo(px(x + l / 2 * c), py(y + l / 2 * s)); ctx.stroke();
}

const metaColor = (code) => (code >= 0 ? P.meta_colors[code] : P.none_color);

function drawPaths(ctx, set, r) {
  ctx.lineWidth = 1.2; ctx.globalAlpha = 0.6;
  set.x[r].forEach((xs, a) => {
    for (let f = P.current + 1; f < P.frames; f++) {
      if (xs[f] === null || xs[f - 1] === null) continue;
      ctx.strokeStyle = metaColor(set.meta[r][a][f]);
      ctx.beginPath(); ctx.moveTo(px(xs[f - 1]), py(set.y[r][a][f - 1])); ctx.lineTo(px(xs[f]), py(set.y[r][a][f]));
      ctx.stroke();
    }
  });
  ctx.globalAlpha = 1;
}

function drawSet(canvas, set, frame, r) {
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, SIZE, SIZE);
  setView(set, frame, r);
  drawMap(ctx, frame);
  ctx.strokeStyle = EGO_COLOR; ctx.lineWidth = 1; ctx.setLineDash([3, 3]);
  polyline(ctx, P.ego_log, false);
  ctx.setLineDash([]);
  P.log.x.forEach((xs, b) => {
    if (xs[frame] === null) return;
    drawBox(ctx, xs[frame], P.log.y[b][frame], P.log.h[b][frame], P.log.size[b], LOG_COLOR, "#888", 0.5);
  });
  drawPaths(ctx, set, r);
  set.x[r].forEach((xs, a) => {
    if (xs[frame] === null) return;
    const injected = set.injected[r][a][frame] === 1, ego = a === P.agents.ego;
    const [x, y] = [xs[frame], set.y[r][a][frame]];
    drawBox(ctx, x, y, set.h[r][a][frame], P.agents.size[a], metaColor(set.meta[r][a][frame]),
            injected || !ego ? "#000" : EGO_COLOR, injected ? 3 : ego ? 2 : 0.7);
    if (ego) { ctx.fillStyle = EGO_COLOR; ctx.fillText("ego", px(x) + 8, py(y) - 8); }
  });
}

function verdictText(v) {
  if (v === null || v === undefined) return "";
  if (typeof v === "string") return v;
  return Object.entries(v).map(([k, x]) => k + ": " + (x === true ? "yes" : x === false ? "no" : x)).join("\\n");
}

const figures = P.sets.map((set, i) => {
  const fig = document.createElement("figure");
  fig.innerHTML = '<figcaption></figcaption><canvas width="' + SIZE + '" height="' + SIZE + '"></canvas>' +
    '<div class="verdict"></div>';
  fig.querySelector("figcaption").textContent = set.name;
  fig.querySelector("canvas").id = "canvas-" + i;
  fig.querySelector(".verdict").id = "verdict-" + i;
  document.getElementById("sets").appendChild(fig);
  return fig;
});

function draw() {
  const frame = Number(slider.value), r = Number(sampleSelect.value);
  const phase = frame <= P.current ? "logged history" : "generated";
  const time = (frame * P.dt).toFixed(1);
  frameLabel.textContent = "frame " + frame + " / " + (P.frames - 1) + "  t = " + time + " s  " + phase;
  P.sets.forEach((set, i) => {
    drawSet(figures[i].querySelector("canvas"), set, frame, r);
    const verdict = set.verdicts ? "ego verdict, sample " + r + ":\\n" + verdictText(set.verdicts[r]) : "";
    figures[i].querySelector(".verdict").textContent = verdict;
  });
}

function legend() {
  const items = P.meta_names.map((name, c) => [P.meta_colors[c], name]);
  items.push([P.none_color, "no meta-action / history"], [LOG_COLOR, "logged agent (not simulated)"]);
  const box = document.getElementById("legend");
  for (const [color, name] of items) {
    const span = document.createElement("span");
    span.innerHTML = '<span class="swatch"></span>';
    span.firstChild.style.background = color;
    span.appendChild(document.createTextNode(name));
    box.appendChild(span);
  }
  box.appendChild(document.createTextNode("thick black outline: injected meta-action; red outline and label: ego; " +
                                          "dashed red: the ego's logged track"));
}

let timer = null;
function stop() { clearInterval(timer); timer = null; playButton.textContent = "play"; }
playButton.addEventListener("click", () => {
  if (timer !== null) { stop(); return; }
  if (Number(slider.value) >= P.frames - 1) slider.value = 0;
  playButton.textContent = "pause";
  timer = setInterval(() => {
    if (Number(slider.value) >= P.frames - 1) { stop(); return; }
    slider.value = Number(slider.value) + 1;
    draw();
  }, P.dt * 1000);
});

slider.max = P.frames - 1;
for (let r = 0; r < P.sets[0].x.length; r++) sampleSelect.add(new Option("sample " + r, String(r)));
slider.addEventListener("input", draw);
sampleSelect.addEventListener("change", draw);
zoomInput.addEventListener("input", draw);
followBox.addEventListener("change", draw);
legend();
draw();
</script>
</body>
</html>
"""
