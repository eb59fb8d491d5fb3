"""Learning curve of the foundation under a wall-clock budget, against the trivial baselines.

Trains `train.py` (foundation, the given overrides) as its settings make it (its epochs; pass e.g.
``trainer.max_epochs=4`` for a longer run), stopped after ``minutes`` of wall time if not over by then, validating every
``val_every`` optimizer steps on the run's val scenes; prints val token accuracy, CE and top-5 over time
beside the trivial next-token predictors on the same val scenes (most frequent token, repeat the previous
token, the token of the last two frames' acceleration and yaw rate), then the closed-loop minADE of a few
rollouts of the best checkpoint against a constant-velocity rollout, and draws the curve as a PNG.
Run: `python benchmarks/learning_curve.py [override ...] [minutes] [--out curve.png]` after `make demo`.

``--steps N --reference`` checks the fast path instead: it trains N optimizer steps with the given overrides and
again with ``speed.compile=false`` (the eager reference), validating at the same steps, and prints both val CE
curves and their relative difference at step N (goal: within 2 %). ``--steps N --against OVERRIDE`` (repeatable)
compares the given overrides with the same plus ``OVERRIDE`` the same way (e.g. a learning-rate schedule).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from _record import write_record
from omegaconf import OmegaConf  # noqa: E402

from arma.kinematics import ActionVocab, tokens_config  # noqa: E402
from arma.kinematics.baselines import trivial_token_accuracy  # noqa: E402
from arma.metrics.displacement import constant_velocity, min_ade  # noqa: E402
from arma.models.checkpoint import load_trained  # noqa: E402
from arma.preprocess.cache import cache_dir  # noqa: E402
from arma.rollout import RolloutConfig, ctra_step_fn  # noqa: E402
from arma.rollout.buffers import simulated_agents  # noqa: E402
from arma.rollout.plan import build_plan  # noqa: E402
from arma.rollout.policy import Policy  # noqa: E402
from arma.training.collate import collate_samples  # noqa: E402
from arma.training.dataset import CacheDataset  # noqa: E402
from arma.utils.env import without_ddp_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def train(overrides: list[str], minutes: float, val_every: int, out: Path, steps: int | None = None) -> None:
    """One foundation run: as long as train.py's own settings (its epochs, and the schedule spanning them) make
    it, stopped by ``trainer.max_time`` at ``minutes`` if it is not over by then; or exactly ``steps`` optimizer
    steps."""
    seconds = int(minutes * 60)
    limit = f"{seconds // 86400:02d}:{seconds % 86400 // 3600:02d}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"
    length = [] if steps is None else [f"trainer.max_steps={steps}", "trainer.max_epochs=100000"]
    cmd = [sys.executable, str(ROOT / "train.py"), *overrides, "stage=foundation", f"hydra.run.dir={out}",
           f"+trainer.max_time={limit}", *length, f"+trainer.val_check_interval={val_every}",
           "trainer.check_val_every_n_epoch=null", "~callbacks.rich_progress_bar", "logger=csv"]
    proc = subprocess.run(cmd, cwd=ROOT, env=without_ddp_env(), capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-4000:])


def curve(run: Path) -> list[dict[str, float]]:
    """(elapsed s, step, val CE, accuracy, top-5) at each validation of the run."""
    rows = list(csv.DictReader((run / "csv" / "metrics.csv").open()))
    return [{"minutes": float(r["time/elapsed_s"]) / 60, "step": int(r["step"]), "ce": float(r["val/loss"]),
             "acc": float(r["val/token_acc"]), "top5": float(r["val/token_top5"])}
            for r in rows if r.get("val/loss") and r.get("time/elapsed_s")]


def closed_loop(ckpt: Path, samples: list[dict], vocab: ActionVocab, dt: float, rollouts: int) -> dict[str, float]:
    """Mean minADE (m) over simulated vehicles of the model's rollouts and of constant velocity."""
    nets = load_trained(ckpt)
    model_ade, cv_ade = [], []
    for sample in samples:
        batch = collate_samples([sample])
        current, steps = batch.current_index, batch.inputs.num_frames - batch.current_index - 1
        policy = Policy(nets, ctra_step_fn(vocab, dt), RolloutConfig(num_rollouts=rollouts, num_steps=steps,
                                                                      current_index=current))
        simulated = simulated_agents(batch.inputs, current)
        plan = build_plan(batch.meta_action, batch.long_label, simulated, batch.ego_index,
                          torch.zeros_like(batch.long_label), current, steps, policy.horizon, "foundation",
                          "foundation")
        out = policy.run(batch.inputs, plan, torch.Generator().manual_seed(0))
        future = batch.log_state[0, :, current + 1:, :2]  # [N, F, 2]
        valid = batch.log_valid[0, :, current + 1:] & simulated[0, :, None]
        vehicles = batch.inputs.agent_type[0] == 1
        pred = out.states[0, :, :, current + 1:, :2]  # [R, N, F, 2]
        cv = constant_velocity(batch.log_state[0, :, current, :2], batch.log_state[0, :, current, 3:5], steps, dt)
        keep = vehicles & valid.any(-1)
        model_ade.append(min_ade(pred, future, valid)[keep])
        cv_ade.append(min_ade(cv[None], future, valid)[keep])
    return {"model": float(torch.cat(model_ade).mean()), "constant_velocity": float(torch.cat(cv_ade).mean())}


def plot(points: list[dict[str, float]], baselines: dict[str, float], out: Path, title: str) -> None:
    fig, (ax_acc, ax_ce) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120)
    minutes = [p["minutes"] for p in points]
    ax_acc.plot(minutes, [p["acc"] for p in points], "o-", label="model, val token accuracy")
    for (name, value), style in zip(baselines.items(), (":", "--", "-."), strict=True):
        ax_acc.axhline(value, ls=style, color="0.4", label=f"{name} ({value:.3f})")
    ax_acc.set(xlabel="wall-clock minutes", ylabel="val token accuracy")
    ax_acc.legend(fontsize=7)
    ax_ce.plot(minutes, [p["ce"] for p in points], "o-", color="tab:red")
    ax_ce.set(xlabel="wall-clock minutes", ylabel="val token CE")
    fig.suptitle(title, fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)


def run_folder(keep: str | None) -> contextlib.AbstractContextManager[str]:
    """Where the runs go: ``keep`` (kept) when given, else a temporary folder."""
    return contextlib.nullcontext(keep) if keep else tempfile.TemporaryDirectory(prefix="arma-curve-")


def same_steps(overrides: list[str], steps: int, val_every: int, against: list[str], name: str,
               keep: str | None = None) -> None:
    """Val CE and accuracy after the same optimizer steps: the overrides (``base``) against the overrides plus
    ``against`` (``name``); the two run directories go under ``keep`` when given (else a temporary folder)."""
    with run_folder(keep) as tmp:
        runs = {"base": overrides, name: [*overrides, *against]}
        for key, o in runs.items():
            train(o, 24 * 60, val_every, Path(tmp) / key, steps)
        curves = {key: {q["step"]: q for q in curve(Path(tmp) / key)} for key in runs}
    print(f"base: {' '.join(overrides) or '(defaults)'}; {name}: + {' '.join(against)}")
    print(f"{'step':>6} {'base CE':>9} {name + ' CE':>14} {'base acc':>9} {name + ' acc':>14} {'base min':>9} "
          f"{name + ' min':>14}")
    for step in sorted(curves["base"]):
        b, o = curves["base"][step], curves[name].get(step)
        if o is not None:
            print(f"{step:6d} {b['ce']:9.4f} {o['ce']:14.4f} {b['acc']:9.4f} {o['acc']:14.4f} {b['minutes']:9.1f} "
                  f"{o['minutes']:14.1f}")
    last = max(set(curves["base"]) & set(curves[name]))
    gap = curves[name][last]["ce"] / curves["base"][last]["ce"] - 1
    print(f"val CE at step {last}: {name} / base - 1 = {100 * gap:+.2f} %; val accuracy "
          f"{curves[name][last]['acc'] - curves['base'][last]['acc']:+.4f}"
          + (" (the fast path's goal: CE within 2 %)" if name == "reference" else ""))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("args", nargs="*", help="train.py overrides (key=value) and the budget in minutes")
    p.add_argument("--val-every", type=int, default=16, help="optimizer steps between validations")
    p.add_argument("--rollouts", type=int, default=4, help="rollouts per scene for minADE")
    p.add_argument("--rollout-scenes", type=int, default=8)
    p.add_argument("--steps", type=int, default=None, help="optimizer steps (with --reference / --against)")
    p.add_argument("--reference", action="store_true", help="fast path vs speed.compile=false at the same steps")
    p.add_argument("--against", action="append", default=[], help="override compared at the same steps (with --steps)")
    p.add_argument("--keep", default=None, help="folder for the runs (kept: a temporary one by default)")
    p.add_argument("--out", default=str(ROOT / "outputs" / "benchmarks" / "learning_curve.png"))
    args = p.parse_args()
    overrides = [a for a in args.args if "=" in a]
    minutes = float(next((a for a in args.args if "=" not in a), "20"))
    if args.reference or args.against:
        if args.steps is None:
            raise SystemExit("--reference / --against need --steps N")
        against, name = (["speed.compile=false"], "reference") if args.reference else (args.against, "other")
        same_steps(overrides, args.steps, args.val_every, against, name, args.keep)
        return
    with run_folder(args.keep) as tmp:
        run = Path(tmp) / "run"
        train(overrides, minutes, args.val_every, run)
        cfg = OmegaConf.load(run / "config_resolved.yaml")
        points = curve(run)
        tokens = tokens_config(cfg.tokens)
        vocab = ActionVocab.from_config(tokens.vocab)
        val = CacheDataset(cache_dir(Path(cfg.paths.data_dir) / cfg.data.name / "val", cfg),
                           cfg.loader.limit_scenes.val)
        samples = [val[i] for i in range(len(val))]
        baselines = trivial_token_accuracy(samples, vocab, tokens.dt)
        best = Path(json.loads((run / "metrics.json").read_text())["best_checkpoint"])
        loop = closed_loop(best, samples[:args.rollout_scenes], vocab, tokens.dt, args.rollouts)
    print(f"{'minutes':>8} {'step':>6} {'val CE':>8} {'val acc':>8} {'top-5':>7}")
    for q in points:
        print(f"{q['minutes']:8.1f} {q['step']:6d} {q['ce']:8.3f} {q['acc']:8.3f} {q['top5']:7.3f}")
    print("trivial baselines on the same val scenes: "
          + ", ".join(f"{name} {value:.3f}" for name, value in baselines.items()))
    best_base = max(baselines.values())
    print(f"final val accuracy - best baseline: {points[-1]['acc'] - best_base:+.3f} (goal >= +0.10)")
    print(f"closed-loop minADE over {args.rollout_scenes} scenes x {args.rollouts} rollouts (vehicles): model "
          f"{loop['model']:.2f} m vs constant velocity {loop['constant_velocity']:.2f} m "
          f"({loop['constant_velocity'] / loop['model']:.2f}x)")
    plot(points, baselines, Path(args.out), f"train.py {' '.join(overrides)} ({minutes:g} min, {len(val)} val scenes)")
    print(f"curve: {args.out}")
    write_record("learning_curve", {"overrides": " ".join(overrides), "minutes": minutes, "steps": points[-1]["step"],
                                    "val CE": points[-1]["ce"], "val accuracy": points[-1]["acc"],
                                    "over the best trivial baseline": points[-1]["acc"] - best_base,
                                    "minADE model (m)": loop["model"],
                                    "minADE constant velocity (m)": loop["constant_velocity"]})


if __name__ == "__main__":
    main()
