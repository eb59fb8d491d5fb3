"""How much a staged meta model reads the injected meta-action: the teacher-forced control signal of several meta
stage settings ("arms") trained for the same steps on the same foundation, data and seed.

The onset gain of an ``onset_advance`` arm reads labels moved earlier in training only; its validation, like every
arm's, reads the labels as they are.

Each arm is one ``train.py experiment=release_meta`` run with the arm's overrides; at every validation it logs
``val/control/*`` (``arma.training.stages.meta``): the val token CE with the true meta-actions against the same
batch with keep lane / another agent's meta-actions injected, overall and within ±1 s of maneuver starts. Printed:
per arm and validation step, the onset gain (keep lane), the overall gain and the val token CE, and each arm's
final onset gain as a ratio to the paper arm's (frozen foundation, plain CE), measured side by side in this run.

    python benchmarks/meta_control.py [FOUNDATION_CKPT] [--steps 400] [--val-every 100] [--train-scenes 800]
    python benchmarks/meta_control.py --from-runs RUN_DIR ...     # the table of finished arm runs (run name = arm)

The foundation defaults to release/foundation.ckpt, else the release run in progress
(release/resume/foundation-last.ckpt). About two hours on 2 cores (the T_env cache of the arms' scenes is built once
and shared: the arms freeze the same encoder); not part of ``make bench``.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

import torch
from _record import write_record
from omegaconf import OmegaConf

from arma.utils.env import without_ddp_env

ROOT = Path(__file__).resolve().parents[1]
ENV = "[foundation.agent_encoder,foundation.map_encoder,foundation.fusion]"  # the T_env encoder only
# The paper's staged stage, whatever experiment=release_meta switches on: every arm starts from it.
PAPER_STAGE = ["stage.freeze=[foundation]", "stage.onset_weight=1.0", "stage.onset_advance=0",
               "stage.contrast_weight=0.0"]
RELEASE = [f"stage.freeze={ENV}", "stage.onset_weight=5.0", "stage.onset_advance=10"]  # experiment=release_meta's
ARMS = {  # name -> overrides of experiment=release_meta, after PAPER_STAGE
    "paper": [],
    "onset5": ["stage.onset_weight=5.0"],
    "temporal": [f"stage.freeze={ENV}"],
    "temporal_onset5": [f"stage.freeze={ENV}", "stage.onset_weight=5.0"],
    "temporal_onset5_advance10": RELEASE,
    "release_advance30": [*RELEASE, "stage.onset_advance=30"],
    "release_contrast1": [*RELEASE, "stage.contrast_weight=1.0"],
}
PAPER = "paper"
DEFAULT_FOUNDATIONS = (ROOT / "release" / "foundation.ckpt", ROOT / "release" / "resume" / "foundation-last.ckpt")
COLUMNS = {"onset gain": "val/control/onset/gain_keep_lane", "gain": "val/control/gain_keep_lane",
           "onset CE": "val/control/onset/ce_true", "val CE": "val/action_loss"}


def train_arm(name: str, overrides: list[str], foundation: Path, args: argparse.Namespace, out: Path) -> Path:
    """One arm's run (skipped when its metrics.json exists: an interrupted benchmark resumes by arm)."""
    run = out / name
    if (run / "metrics.json").is_file():
        return run
    cmd = [sys.executable, str(ROOT / "train.py"), "experiment=release_meta", f"foundation_ckpt={foundation}",
           f"trainer.max_steps={args.steps}", f"trainer.val_check_interval={args.val_every}",
           f"loader.limit_scenes.train={args.train_scenes}",
           f"callbacks.step_checkpoint.every_n_train_steps={args.val_every}", *PAPER_STAGE, *overrides,
           f"hydra.run.dir={run}"]
    proc = subprocess.run(cmd, cwd=ROOT, env=without_ddp_env(), capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"arm {name}: train.py failed\n{proc.stderr[-4000:]}")
    return run


def control_curve(run: Path) -> list[dict[str, float]]:
    """The validations of a run: step and the COLUMNS figures, in step order."""
    rows = [r for r in csv.DictReader((run / "csv" / "metrics.csv").open()) if r.get(COLUMNS["onset gain"])]
    if not rows:
        raise SystemExit(f"error: {run / 'csv' / 'metrics.csv'}: no validation logged val/control/*")
    return [{"step": float(r["step"]), **{k: float(r[c]) for k, c in COLUMNS.items()}} for r in rows]


def run_setting(run: Path) -> dict[str, float | str]:
    """The foundation an arm started from (its optimizer step) and its train scenes, from the run's config."""
    cfg = OmegaConf.load(run / "config_resolved.yaml")
    ckpt = torch.load(cfg.foundation_ckpt, map_location="cpu", weights_only=False)
    return {"foundation step": int(ckpt.get("global_step", -1)),
            "train scenes": int(cfg.loader.limit_scenes.train or -1), "batch": int(cfg.loader.batch_size)}


def report(runs: dict[str, Path]) -> dict[str, float | str]:
    """Print the curves and the final ratios; return the record's figures."""
    curves = {name: control_curve(run) for name, run in runs.items()}
    print(f"{'arm':<18}{'step':>6}" + "".join(f"{k:>12}" for k in COLUMNS))
    for name, curve in curves.items():
        for row in curve:
            print(f"{name:<18}{int(row['step']):>6}" + "".join(f"{row[k]:>12.4f}" for k in COLUMNS))
    figures: dict[str, float | str] = {"steps": int(next(iter(curves.values()))[-1]["step"]) + 1,
                                       **run_setting(next(iter(runs.values())))}
    base = curves.get(PAPER, [{}])[-1].get("onset gain")
    for name, curve in curves.items():
        last = curve[-1]
        figures[f"{name}: onset gain"] = last["onset gain"]
        figures[f"{name}: val CE"] = last["val CE"]
        if base:
            figures[f"{name}: onset gain / paper's"] = last["onset gain"] / base
            print(f"{name}: onset gain {last['onset gain']:.4f} = {last['onset gain'] / base:.2f}x the paper arm's")
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("foundation", type=Path, nargs="?")
    parser.add_argument("--from-runs", type=Path, nargs="+", default=None)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--val-every", type=int, default=100)
    parser.add_argument("--train-scenes", type=int, default=800)
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "benchmarks" / "meta_control")
    args = parser.parse_args()
    if args.from_runs:
        runs = {run.name: run for run in args.from_runs}
    else:
        foundation = args.foundation or next((p for p in DEFAULT_FOUNDATIONS if p.is_file()), None)
        if foundation is None:
            raise SystemExit(f"error: no foundation checkpoint: give one, or make one of {DEFAULT_FOUNDATIONS}")
        runs = {name: train_arm(name, extra, foundation, args, args.out) for name, extra in ARMS.items()}
    write_record("meta_control", report(runs))


if __name__ == "__main__":
    main()
