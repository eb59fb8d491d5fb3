"""Dataset statistics of a preprocessing cache: class frequencies, token usage, label durations.

``python -m arma.preprocess.stats data/sumo/train/cache-<key> --out outputs/stats/train``
writes ``stats.json`` and ``stats.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from arma.kinematics import ActionVocab, tokens_config  # noqa: E402
from arma.labels import META_ACTION_NAMES, NUM_META_ACTIONS  # noqa: E402
from arma.labels.runs import find_runs  # noqa: E402
from arma.preprocess.cache import iter_samples  # noqa: E402

DURATION_BINS = np.array([1, 5, 10, 20, 30, 50, 80, 92])  # frames


def vocab_size(cache: Path) -> int:
    """d_a of the vocabulary the cache was built with (from its saved config)."""
    cfg = OmegaConf.load(cache / "config.yaml")
    return ActionVocab.from_config(tokens_config(cfg.tokens).vocab).size


def dataset_statistics(cache: str | Path) -> dict[str, Any]:
    cache = Path(cache)
    d_a = vocab_size(cache)
    frames = np.zeros(NUM_META_ACTIONS, np.int64)
    scenes = np.zeros(NUM_META_ACTIONS, np.int64)
    long = np.zeros(NUM_META_ACTIONS, np.int64)
    token_counts = np.zeros(d_a, np.int64)
    durations: list[list[int]] = [[] for _ in range(NUM_META_ACTIONS)]
    n_samples = ignored = 0
    for s in iter_samples(cache):
        n_samples += 1
        labels = s["meta_action"]
        per_class = np.bincount(labels[labels >= 0], minlength=NUM_META_ACTIONS)
        frames += per_class
        scenes += per_class > 0
        ignored += int((labels < 0).sum())
        li = s["long_label"]
        long += np.bincount(li[li >= 0], minlength=NUM_META_ACTIONS)
        tok = s["tokens"]
        token_counts += np.bincount(tok[tok >= 0].astype(np.int64), minlength=d_a)
        runs = find_runs(labels)
        for value, length in zip(runs.value.tolist(), (runs.end - runs.start + 1).tolist(), strict=True):
            if value >= 0:
                durations[value].append(length)
    names = list(META_ACTION_NAMES)
    return {
        "samples": n_samples,
        "frames_per_class": dict(zip(names, frames.tolist(), strict=True)),
        "ignored_frames": ignored,
        "scenes_with_class": dict(zip(names, scenes.tolist(), strict=True)),
        "long_interval_labels": dict(zip(names, long.tolist(), strict=True)),
        "tokens": {"vocab_size": d_a, "used": int((token_counts > 0).sum()),
                   "never_used": int((token_counts == 0).sum()), "total": int(token_counts.sum()),
                   "top10": [[int(i), int(token_counts[i])] for i in np.argsort(-token_counts)[:10]],
                   "counts": token_counts.tolist()},
        "duration_bins_frames": DURATION_BINS.tolist(),
        "duration_histogram": {n: np.histogram(durations[c], DURATION_BINS)[0].tolist()
                               for c, n in enumerate(names)},
        "mean_duration_frames": {n: round(float(np.mean(durations[c])), 2) if durations[c] else None
                                 for c, n in enumerate(names)},
    }


def plot_statistics(stats: dict[str, Any], out: Path) -> None:
    names = list(stats["frames_per_class"])
    fig, ax = plt.subplots(1, 3, figsize=(15, 4), dpi=110)
    ax[0].bar(names, list(stats["frames_per_class"].values()))
    ax[0].set_yscale("log")
    ax[0].set_title("frames per meta-action")
    ax[0].tick_params(axis="x", rotation=60, labelsize=7)
    counts = np.array(stats["tokens"]["counts"])
    ax[1].semilogy(np.sort(counts)[::-1] + 1)
    ax[1].set_title(f"token usage (sorted); {stats['tokens']['never_used']} of "
                    f"{stats['tokens']['vocab_size']} never used")
    edges = stats["duration_bins_frames"]
    for n in names:
        ax[2].plot(edges[:-1], stats["duration_histogram"][n], marker="o", label=n)
    ax[2].set_xscale("log")
    ax[2].set_title("label run durations (frames)")
    ax[2].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cache_dir")
    p.add_argument("--out", default="outputs/stats")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stats = dataset_statistics(args.cache_dir)
    (out / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    plot_statistics(stats, out / "stats.png")
    summary = {k: stats[k] for k in ("samples", "frames_per_class", "scenes_with_class")}
    summary["tokens"] = {k: v for k, v in stats["tokens"].items() if k != "counts"}
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
