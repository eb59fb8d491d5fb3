"""Markdown tables of the labeler validation (README, "Frame-level meta-action labels"), from report JSONs.

Reports are what ``python -m arma.labels.validation ... --out report.json`` writes. ``--before`` may be a
report of another labeler scored against this checkout's ground truth: ``--before-src DIR`` makes one by
labelling the same splits with the ``arma`` package importable from ``DIR`` (e.g. the ``src`` of a
``git worktree`` at an older commit) in a subprocess, then scoring here::

    git worktree add /tmp/labeler-v1 e837f7d
    python scripts/label_validation_tables.py docs/labels/validation_v3.json \\
        --before-src /tmp/labeler-v1/src --before-out docs/labels/validation_v1.json
    python scripts/label_validation_tables.py docs/labels/validation_v3.json --before docs/labels/validation_v1.json
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

_LABEL_SNIPPET = """
import pickle, sys
from arma.data.split import iter_scenes
from arma.labels import label_meta_actions
pickle.dump({s.scenario_id: label_meta_actions(s) for s in iter_scenes(sys.argv[1])}, open(sys.argv[2], "wb"))
"""


def split_path(name: str, kinds_root: Path) -> Path:
    """A report's split name as a folder: a path as given, a generated kind under ``kinds_root``."""
    return Path(name) if "/" in name else kinds_root / name


def score_other_labeler(after: dict[str, Any], src: Path, kinds_root: Path) -> dict[str, Any]:
    """Label every split of ``after`` with the labeler under ``src``; score against this checkout's GT."""
    from arma.data.split import iter_scenes
    from arma.labels.config import label_config
    from arma.labels.validation import compare_labels, ground_truth_labels

    cfg = label_config()
    out: dict[str, Any] = {}
    everything: tuple[list[Any], list[Any]] = ([], [])
    for name in (n for n in after if n != "overall"):
        with tempfile.TemporaryDirectory() as tmp:
            dump = Path(tmp) / "preds.pkl"
            env = {**os.environ, "PYTHONPATH": str(src)}
            subprocess.run([sys.executable, "-c", _LABEL_SNIPPET, str(split_path(name, kinds_root)), str(dump)],
                           check=True, env=env)
            preds = pickle.loads(dump.read_bytes())
        scenes = list(iter_scenes(split_path(name, kinds_root)))
        pred = [preds[s.scenario_id] for s in scenes]
        gt = [ground_truth_labels(s, cfg) for s in scenes]
        out[name] = {**compare_labels(pred, gt, cfg.validation.min_overlap_frames, cfg.validation.bridge_stationary),
                     "scenes": len(scenes)}
        everything[0].extend(pred)
        everything[1].extend(gt)
    out["overall"] = {**compare_labels(*everything, cfg.validation.min_overlap_frames,
                                       cfg.validation.bridge_stationary), "scenes": len(everything[0])}
    return out


def _fmt(x: float | None, bold_under: float | None = 0.9) -> str:
    if x is None:
        return "–"
    text = f"{x:.3f}"
    return f"**{text}**" if bold_under is not None and x < bold_under else text


def table(name: str, after: dict[str, Any], before: dict[str, Any] | None) -> str:
    """One split's table: GT events, precision and recall (before / after)."""
    acc = f"frame accuracy {after['frame_accuracy']:.3f}"
    if before is not None:
        acc = f"frame accuracy {before['frame_accuracy']:.3f} → {after['frame_accuracy']:.3f}"
    head = "| class | GT events | " + ("precision before | recall before | " if before else "") + \
        "precision | recall |"
    lines = [f"**{name}** ({after['scenes']} scenes; {acc})", "", head, "|" + "---|" * (head.count("|") - 1)]
    for cls, e in after["events"].items():
        b = before["events"][cls] if before else None
        if not e["gt_events"] and not e["pred_events"] and not (b and b["pred_events"]):
            continue

        def pr(ev: dict[str, Any]) -> str:
            p = _fmt(ev["precision"])
            if not ev["gt_events"] and ev["pred_events"]:  # a class without GT events: how many were predicted
                p = f"{_fmt(ev['precision'], None)} ({ev['pred_events']} predicted)"
            return f"{p} | {_fmt(ev['recall'])}"

        row = f"| {cls.replace('_', ' ')} | {e['gt_events']} | " + (f"{pr(b)} | " if b else "") + f"{pr(e)} |"
        lines.append(row)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("after", help="report JSON of the labeler of this checkout")
    parser.add_argument("--before", help="report JSON to compare with (same splits)")
    parser.add_argument("--before-src", help="score the labeler importable from this folder instead")
    parser.add_argument("--before-out", help="write the --before-src report here")
    parser.add_argument("--kinds-root", default="data-validation/kinds", help="folder of the generated kinds")
    args = parser.parse_args(argv)
    after = json.loads(Path(args.after).read_text())
    before = json.loads(Path(args.before).read_text()) if args.before else None
    if args.before_src:
        before = score_other_labeler(after, Path(args.before_src), Path(args.kinds_root))
        if args.before_out:
            Path(args.before_out).write_text(json.dumps(before, indent=2))
    names = {n: ("default" if "/" in n else n) for n in after}
    for name, label in names.items():
        print(table(label, after[name], before[name] if before else None) + "\n")


if __name__ == "__main__":
    main()
