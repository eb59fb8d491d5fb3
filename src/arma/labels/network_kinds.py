"""SUMO networks of kinds the default dataset does not use, to validate the labeler beyond its tuning geometry.

The default dataset (``conf/data/sumo.yaml``) draws square grids (3-5 junctions, 120-220 m blocks) and random
networks with junction angles >= 60 deg and 90-220 m edges. The kinds here change the geometry the labeler sees:

- ``spider``: radial networks with 6 arms (60 / 120 deg junctions) and 3 rings, 80-130 m apart, 2 lanes;
- ``rand_wide``: randomly grown networks with junction angles from 30 deg, 50-280 m edges, 2-3 lanes;
- ``grid_blocks``: rectangular grids of 60-90 m by 240-320 m blocks (short and long blocks), 2-3 lanes;
- ``roundabout``: a 5-arm spider without its centre, whose inner ring SUMO makes a roundabout.

Each network is simulated with the default demand, simulation and window settings (``conf/data/sumo.yaml``) and
cut into scenes whose ``extras`` hold SUMO's own lanes, lane changes and connection directions
(:mod:`arma.data.sumo.convert`), so the labeler can be scored with :func:`arma.labels.validation.compare`.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from arma.data.parallel import run_jobs
from arma.data.split import read_shard_summary, shard_dir, shard_done
from arma.data.sumo.network import netgenerate
from arma.data.sumo.prepare import simulate_network

_SIGNALS = ["--default-junction-type", "allway_stop", "--tls.guess", "--tls.guess.threshold", "40"]


def _spider(rng: np.random.Generator) -> list[str]:
    return ["--spider", "--spider.arm-number", "6", "--spider.circle-number", "3", "--spider.space-radius",
            f"{rng.uniform(80, 130):.0f}", "--spider.attach-length", "80", *_SIGNALS]


def _rand_wide(rng: np.random.Generator) -> list[str]:
    return ["--rand", "--rand.iterations", str(int(rng.integers(30, 46))), "--rand.min-distance", "50",
            "--rand.max-distance", "280", "--rand.min-angle", "30", *_SIGNALS]


def _grid_blocks(rng: np.random.Generator) -> list[str]:
    return ["--grid", "--grid.x-number", "5", "--grid.y-number", "3", "--grid.x-length", f"{rng.uniform(60, 90):.0f}",
            "--grid.y-length", f"{rng.uniform(240, 320):.0f}", "--grid.attach-length", "80", "-j", "traffic_light"]


def _roundabout(rng: np.random.Generator) -> list[str]:
    return ["--spider", "--spider.arm-number", "5", "--spider.circle-number", "2", "--spider.space-radius",
            f"{rng.uniform(30, 40):.0f}", "--spider.omit-center", "--spider.attach-length", "100",
            "--roundabouts.guess", "--default-junction-type", "priority"]


@dataclass(frozen=True)
class NetworkKind:
    """A network kind: netgenerate options drawn per network, lanes per direction drawn in ``lanes``."""

    name: str
    options: Callable[[np.random.Generator], list[str]]
    lanes: tuple[int, int] = (1, 3)


# Two or more lanes where lane changes are wanted (single-lane roads are the default dataset's too).
KINDS = {k.name: k for k in (NetworkKind("spider", _spider, (2, 2)), NetworkKind("rand_wide", _rand_wide, (2, 3)),
                             NetworkKind("grid_blocks", _grid_blocks, (2, 3)),
                             NetworkKind("roundabout", _roundabout, (1, 2)))}


@dataclass(frozen=True)
class KindJob:
    kind: str
    index: int
    split_dir: str
    seed: int
    cfg_yaml: str


def default_data_config() -> DictConfig:
    """``conf/data/sumo.yaml`` of this checkout (demand, simulation and window settings of the default dataset)."""
    path = Path(__file__).resolve().parents[3] / "conf" / "data" / "sumo.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the default SUMO data config is needed to generate validation networks "
                                "(run from a checkout of the repository, or pass --data-config)")
    return OmegaConf.load(path)


def run_kind_job(job: KindJob) -> dict[str, Any]:
    """One network of ``job.kind``, one simulation, its scenes as shard ``job.index`` (reused when complete)."""
    out = shard_dir(job.split_dir, job.index)
    if shard_done(out):
        stats = read_shard_summary(out)["stats"]
        if stats.get("kind_seed") == job.seed and stats.get("data_config") == job.cfg_yaml:
            return {**stats, "reused": True}
    kind, d = KINDS[job.kind], OmegaConf.create(job.cfg_yaml)
    rng = np.random.default_rng(job.seed)
    lanes = int(rng.integers(kind.lanes[0], kind.lanes[1] + 1))
    random_lanes = bool(rng.random() < d.network.random_lanes_prob)
    options = kind.options(rng)
    work_root = Path(job.split_dir) / ".work"
    work_root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    name = f"{job.kind}-net{job.index:03d}"
    with tempfile.TemporaryDirectory(dir=work_root, prefix=f"shard-{job.index:05d}-") as tmp:
        work = Path(tmp)
        net_path = netgenerate(work / "net.net.xml", options, lanes, random_lanes, int(rng.integers(1, 2**31 - 1)),
                               bool(d.network.turnarounds), work)
        stats, timing = simulate_network(
            net_path, d, int(rng.integers(1, 2**31 - 1)), work, out, f"sumo-{job.kind}-{job.index:05d}", name,
            {"kind": job.kind, "kind_seed": job.seed, "netgenerate": options, "lanes": lanes,
             "random_lanes": random_lanes, "data_config": job.cfg_yaml})
    return {**stats, "timing": {**timing, "total_seconds": round(time.perf_counter() - t0, 2)}}


def generate_kind(kind: str, split_dir: str | Path, networks: int, seed: int = 0, duration: float | None = None,
                  workers: int = 1, data_cfg: DictConfig | None = None) -> list[dict[str, Any]]:
    """Generate (or resume) ``networks`` networks of ``kind`` into ``split_dir`` (one shard each); ``duration``
    overrides ``sim.duration`` [s]. Returns the shard statistics."""
    if kind not in KINDS:
        raise ValueError(f"unknown validation network kind {kind!r}; choose from {sorted(KINDS)}")
    d = OmegaConf.create(OmegaConf.to_container(data_cfg if data_cfg is not None else default_data_config(),
                                                resolve=True))
    if duration is not None:
        d.sim.duration = float(duration)
    cfg_yaml = OmegaConf.to_yaml(OmegaConf.create({k: v for k, v in d.items() if k not in ("splits", "name")}))
    base = int(np.random.default_rng([seed, sorted(KINDS).index(kind)]).integers(1, 2**31 - 1))
    jobs = [KindJob(kind, i, str(Path(split_dir).resolve()), base + 7919 * i, cfg_yaml) for i in range(networks)]
    return run_jobs(run_kind_job, jobs, workers, desc=f"validation/{kind}")
