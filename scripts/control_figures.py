"""Figures of the decision benchmark's control measurements.

    python scripts/control_figures.py bars docs/images/control_rows.png EVAL_RUN [EVAL_RUN ...]
        the follow rate per class of each eval=decision run: injected, without injection, counterfactual
    python scripts/control_figures.py pairs CKPT [--out docs/images] [--data sumo]
        per benchmark class, the first scene of the decision list with that target: the ego's 10 samples with the
        target injected (paper protocol) beside the same seeds with no injection (generate.py compare=true)
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from arma.evaluation.decision_list import list_name, read_list  # noqa: E402
from arma.evaluation.generate import COMPARE_PNG_NAME  # noqa: E402
from arma.labels.meta_action import META_ACTION_NAMES  # noqa: E402
from arma.metrics.decision import DECISION_CLASSES  # noqa: E402
from arma.viz.render import save_figure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SERIES = (("sample_follow_rate", "injected"), ("free_follow_rate", "no injection"),
          ("counterfactual/sample_follow_rate", "counterfactual"))


def _label(run: Path) -> str:
    identity = json.loads((run / "eval_identity.json").read_text())
    return identity["ckpt"] if identity["ckpt"] == identity["stage"] else f"{identity['stage']} ({run.name})"


def bars(out: Path, runs: list[Path]) -> Path:
    """Grouped bars: per run and class, the follow rate of each series (a missing one is left out)."""
    classes = [META_ACTION_NAMES[int(c)] for c in DECISION_CLASSES]
    fig, axes = plt.subplots(1, len(SERIES), figsize=(5 * len(SERIES), 4), dpi=110, sharey=True)
    width = 0.8 / max(len(runs), 1)
    for ax, (key, title) in zip(axes, SERIES, strict=True):
        for i, run in enumerate(runs):
            metrics = json.loads((run / "metrics.json").read_text())
            values = [metrics.get(f"{key}/{c}", np.nan) for c in classes]
            ax.bar(np.arange(len(classes)) + i * width, values, width, label=_label(run))
        ax.set_xticks(np.arange(len(classes)) + width * (len(runs) - 1) / 2,
                      [c.replace("_", "\n") for c in classes], fontsize=7)
        ax.set_title(f"follow rate: {title}", fontsize=9)
        ax.set_ylim(0, 1)
    axes[0].legend(fontsize=7)
    return save_figure(fig, out)


def pairs(ckpt: str, out: Path, data: str) -> list[Path]:
    """One PNG per benchmark class (``control_<class>.png``): generate.py's own ``compare=true`` picture."""
    listed = read_list(ROOT / "lists" / list_name(data, "val"))
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        for target in (int(c) for c in DECISION_CLASSES):
            name = META_ACTION_NAMES[target]
            scene_id = next(c.scenario_id for c in listed if c.target == target)
            run = Path(tmp) / name
            inject = f"inject=[{{agent: ego, frame: 10, action: {name}, frames: 1}}]"
            subprocess.run([sys.executable, str(ROOT / "generate.py"), f"data={data}", f"ckpt={ckpt}",
                            f"scene=val/{scene_id}", inject, "num_rollouts=10", "compare=true",
                            f"hydra.run.dir={run}"], cwd=ROOT, check=True)
            written.append(Path(shutil.copyfile(run / COMPARE_PNG_NAME, out / f"control_{name}.png")))
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="kind", required=True)
    b = sub.add_parser("bars")
    b.add_argument("out", type=Path)
    b.add_argument("runs", type=Path, nargs="+")
    p = sub.add_parser("pairs")
    p.add_argument("ckpt")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    p.add_argument("--data", default="sumo")
    args = parser.parse_args()
    print(bars(args.out, args.runs) if args.kind == "bars" else pairs(args.ckpt, args.out, args.data))


if __name__ == "__main__":
    main()
