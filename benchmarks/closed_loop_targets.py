"""Scoring every token of a closed-loop fine-tuning step: the end poses of each of the 825 tokens followed by the
log's next 4 controls (random; a quarter of the agents at rest, their logs staying there), for one frame of a
release-sized batch (4 scenes × 64 agents), by the fast path
(``arma.kinematics.candidates``) vs ``rollout()`` of the whole sequence, side by side in this run.

    python benchmarks/closed_loop_targets.py [repeats]
"""

from __future__ import annotations

import sys

import torch
from _record import write_record
from _timing import best_seconds

from arma.kinematics import ActionVocab, VocabConfig, rollout
from arma.kinematics.candidates import token_end_poses

AGENTS, FOLLOW, DT = 4 * 64, 4, 0.1


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    vocab = ActionVocab.from_config(VocabConfig())
    gen = torch.Generator().manual_seed(0)
    state = torch.randn(AGENTS, 4, generator=gen)
    state[:, 3] = torch.rand(AGENTS, generator=gen) * 15.0
    state[: AGENTS // 4, 3] = 0.0  # a quarter at rest, as in queues at lights
    then = vocab.decode_controls(torch.randint(0, vocab.size, (AGENTS, FOLLOW), generator=gen))
    then[: AGENTS // 4] = vocab.decode_controls(torch.tensor(vocab.zero_token))  # and their logs stay there
    first = vocab.decode_controls(torch.arange(vocab.size))[None, :, None].expand(AGENTS, -1, -1, -1)
    controls = torch.cat((first, then[:, None].expand(-1, vocab.size, -1, -1)), dim=2)  # [M, d_a, 5, 2]
    starts = state[:, None].expand(-1, vocab.size, -1)
    exact = best_seconds(lambda: rollout(starts, controls, DT), repeats, warmup=True)
    fast = best_seconds(lambda: token_end_poses(state, vocab, then, DT), repeats, warmup=True)
    print(f"{AGENTS} agents × {vocab.size} tokens × (1 + {FOLLOW}) steps, {torch.get_num_threads()} threads: "
          f"rollout() {exact * 1e3:.1f} ms, fast path {fast * 1e3:.1f} ms, {exact / fast:.1f}× faster")
    write_record("closed_loop_targets", {"rollout (ms)": exact * 1e3, "fast path (ms)": fast * 1e3,
                                         "speed-up": exact / fast})


if __name__ == "__main__":
    main()
