"""Frame-level labeler speed on one core: 64 agents x 91 frames, a few hundred map polylines.

Prints ms/scene and scenes/s (CPU time of this process, best of several repeats, so other load
on the machine does not count) for two scenes: the synthetic fixture scene with its mix of agent
types, and the same scene with every agent a vehicle (the worst case: all are labeled).
Budget: <= 25 ms/scene.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from _record import write_record

from arma.data.codes import AgentType, is_lane  # noqa: E402
from arma.data.synthetic import make_scene  # noqa: E402
from arma.labels import label_meta_actions  # noqa: E402

BUDGET_MS = 25.0


def cpu_ms(fn, repeats: int = 7, inner: int = 5) -> float:
    """Best-of-``repeats`` CPU milliseconds per call."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(inner):
            fn()
        best = min(best, (time.process_time() - t0) / inner)
    return best * 1e3


def main() -> None:
    scene = make_scene(num_agents=64, num_map_features=300, points_per_feature=20, seed=0)
    all_vehicles = make_scene(num_agents=64, num_map_features=300, points_per_feature=20, seed=0)
    all_vehicles.agent_type[:] = AgentType.VEHICLE
    figures: dict[str, float] = {}
    for name, s in (("mixed agent types", scene), ("all vehicles", all_vehicles)):
        vehicles = int((s.agent_type == AgentType.VEHICLE).sum())
        ms = figures[f"{name} (ms/scene)"] = cpu_ms(lambda s=s: label_meta_actions(s))
        print(f"{name:18s}: {s.num_agents} agents ({vehicles} vehicles) x {s.num_steps} frames, "
              f"{s.num_map_features} polylines ({int(is_lane(s.map_type).sum())} lanes): "
              f"{ms:6.2f} ms/scene, {1e3 / ms:6.1f} scenes/s, budget {BUDGET_MS:.0f} ms "
              f"({'ok' if ms <= BUDGET_MS else 'OVER'}, {ms / BUDGET_MS:.2f}x)")
    write_record("label_meta_actions", figures)


if __name__ == "__main__":
    main()
