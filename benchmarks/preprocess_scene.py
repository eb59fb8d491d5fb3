"""Preprocessing speed (tokens + labels) of a 64-agent, 91-frame scene on one core, and cache read throughput.

Prints ms/scene and scenes/s for action tokens (batched as prepare.py does), frame-level labels and the
two together against the 50 ms goal, then samples/s read from a cache against reading the scenes.
Run: `python benchmarks/preprocess_scene.py [split_dir]` (default data/sumo_tiny/val, made by
`python prepare.py data=sumo_tiny`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from _record import write_record
from _timing import best_seconds

from arma.data import Scene, scene_files
from arma.data.synthetic import make_scene
from arma.kinematics import ActionVocab, infer_actions, tokens_config
from arma.labels import label_config, label_meta_actions
from arma.preprocess.cache import load_sample, sample_files
from arma.preprocess.map_tokens import MapTokenConfig, map_tokens
from arma.preprocess.sample import SelectionConfig, select_agents, subset_agents

GOAL_MS = 50.0
BATCH = 16
REPEATS = 3


def sumo_like_scenes(split_dir: Path, n: int) -> list[Scene]:
    """Scenes of a prepared split with 64 agents (the densest, topped up with synthetic agents if needed)."""
    scenes = [Scene.load(p) for p in scene_files(split_dir)[:n]]
    return [subset_agents(s, select_agents(s, SelectionConfig(64))) for s in scenes]


def main() -> None:
    torch.set_num_threads(1)
    split = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("data/sumo_tiny/val")
    tcfg, lcfg = tokens_config(None), label_config(None)
    vocab = ActionVocab.from_config(tcfg.vocab)
    scenes = [make_scene(num_agents=64, num_map_features=300, points_per_feature=60, seed=i) for i in range(BATCH)]
    real = sumo_like_scenes(split, BATCH) if split.is_dir() else []
    figures: dict[str, float | str] = {"split": str(split)}
    for name, batch in (("synthetic 64 agents", scenes), (f"{split} ({len(real)} scenes)", real)):
        if not batch:
            continue
        n = len(batch)
        agents = sum(s.num_agents for s in batch) / n
        t_tok = best_seconds(lambda b=batch: infer_actions(b, vocab, tcfg), REPEATS) / n * 1e3
        t_lab = best_seconds(lambda b=batch: [label_meta_actions(s, lcfg) for s in b], REPEATS) / n * 1e3
        t_map = best_seconds(lambda b=batch: [map_tokens(s, MapTokenConfig()) for s in b], REPEATS) / n * 1e3
        total = t_tok + t_lab
        figures |= {f"{name}: tokens (ms/scene)": t_tok, f"{name}: labels (ms/scene)": t_lab,
                    f"{name}: map tokens (ms/scene)": t_map}
        print(f"{name}, {agents:.0f} agents/scene: tokens {t_tok:.1f} ms + labels {t_lab:.1f} ms = {total:.1f} ms "
              f"({1e3 / total:.1f} scenes/s); goal {GOAL_MS:.0f} ms: {GOAL_MS / total:.2f}x; map tokens {t_map:.1f} ms")
    caches = sorted(split.glob("cache-*")) if split.is_dir() else []
    if caches:
        samples, scenes_ = sample_files(caches[-1]), scene_files(split)
        t_s = best_seconds(lambda: [load_sample(p) for p in samples], REPEATS) / len(samples)
        t_c = best_seconds(lambda: [Scene.load(p) for p in scenes_], REPEATS) / len(scenes_)
        print(f"cache read: {1 / t_s:.0f} samples/s per process ({t_s * 1e3:.2f} ms each); "
              f"scene read {1 / t_c:.0f}/s; sample vs scene: {t_c / t_s:.2f}x")
        figures |= {"cache read (samples/s)": 1 / t_s, "sample vs scene read": t_c / t_s}
    write_record("preprocess_scene", figures)


if __name__ == "__main__":
    main()
