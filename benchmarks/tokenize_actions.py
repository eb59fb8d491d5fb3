"""Throughput of action-token inference on one core: 64-agent, 91-frame synthetic scenes.

Prints ms/scene and scenes/s for one scene per call and for batches of scenes,
and, measured in the same run, the ratio to a naive baseline running the same
algorithm agent by agent. Goal: <= 50 ms per scene.
"""

from __future__ import annotations

import argparse

import torch
from _record import write_record
from _timing import best_seconds

from arma.data.synthetic import make_scene
from arma.kinematics import ActionVocab, AgentTracks, infer_actions, tokens_config

NUM_AGENTS = 64
GOAL_MS = 50.0


def per_agent_tracks(tracks: AgentTracks) -> list[AgentTracks]:
    """One single-agent AgentTracks per agent (the naive baseline's unit of work)."""
    return [AgentTracks(position=tracks.position[i:i + 1], heading=tracks.heading[i:i + 1],
                        speed=tracks.speed[i:i + 1], valid=tracks.valid[i:i + 1],
                        agent_type=tracks.agent_type[i:i + 1]) for i in range(tracks.valid.shape[0])]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=8, help="scenes per call in the batched run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = tokens_config()
    vocab = ActionVocab.from_config(cfg.vocab)
    scenes = [make_scene(NUM_AGENTS, seed=i) for i in range(args.batch)]
    agents = per_agent_tracks(AgentTracks.from_scene(scenes[0]))

    single = best_seconds(lambda: infer_actions(scenes[0], vocab, cfg), args.repeats, warmup=True)
    batched = best_seconds(lambda: infer_actions(scenes, vocab, cfg), args.repeats, warmup=True) / len(scenes)
    naive = best_seconds(lambda: [infer_actions(a, vocab, cfg) for a in agents], 1, warmup=True)

    print(f"tokenize_actions: {NUM_AGENTS} agents x {scenes[0].num_steps} frames, horizon "
          f"{cfg.inference.horizon}, {cfg.inference.iterations} GN iteration(s), d_a = {vocab.size}, 1 thread")
    for name, sec in (("one scene per call", single), (f"batches of {len(scenes)}", batched),
                      ("naive per-agent loop", naive)):
        print(f"  {name:22s} {sec * 1e3:8.1f} ms/scene  {1.0 / sec:7.1f} scenes/s")
    print(f"  speed-up over naive: {naive / single:.1f}x (one scene), {naive / batched:.1f}x (batched)")
    best = min(single, batched) * 1e3
    print(f"  goal <= {GOAL_MS:.0f} ms/scene: {'met' if best <= GOAL_MS else 'NOT met'} ({best:.1f} ms)")
    write_record("tokenize_actions", {"one scene per call (ms/scene)": single * 1e3,
                                      f"batches of {len(scenes)} (ms/scene)": batched * 1e3,
                                      "speed-up over a per-agent loop": naive / batched})


if __name__ == "__main__":
    main()
