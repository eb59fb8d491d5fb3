"""`python prepare.py data=sumo`: simulate networks and write Waymo-like scene splits.

Each split is a list of shard jobs; a job generates one network, its demand,
one simulation, and the scenes cut from it. The plan of every split is drawn
from the config alone, so preparing one split gives the same files as
preparing all, and no network of one split appears in another.
"""

from __future__ import annotations

import shutil
import tempfile
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from arma.data.parallel import run_jobs
from arma.data.scene import DT, NUM_STEPS
from arma.data.split import ShardWriter, read_shard_summary, shard_dir, shard_done
from arma.data.sumo.convert import MANEUVERS, SceneBuilder, WindowConfig
from arma.data.sumo.demand import VehicleType, vehicle_types, write_routes
from arma.data.sumo.map_build import MAP_VERSION, build_net_map
from arma.data.sumo.network import SumoNet, generate_net, parse_net, randomize_tls_offsets
from arma.data.sumo.simulate import run_simulation

NETWORK_KINDS = ("grid", "rand")


@dataclass(frozen=True)
class NetworkSpec:
    name: str
    kind: str
    lanes: int
    random_lanes: bool
    seed: int
    grid_junctions: int
    grid_length: float
    rand_iterations: int
    rand_min_distance: float
    rand_max_distance: float

    def signature(self) -> tuple[Any, ...]:
        """What makes two networks identical (grid geometry ignores the seed unless lanes are random)."""
        if self.kind == "grid":
            return ("grid", self.lanes, self.random_lanes, self.grid_junctions, self.grid_length,
                    self.seed if self.random_lanes else None)
        return ("rand", self.lanes, self.random_lanes, self.seed)


@dataclass(frozen=True)
class ShardJob:
    split: str
    index: int
    out_dir: str
    network: NetworkSpec
    sim_seed: int
    cfg_yaml: str
    overwrite: bool


def _fail(key: str, reason: str) -> None:
    raise ValueError(f"{key}: {reason}")


def check_config(cfg: DictConfig) -> None:
    """Reject configs that cannot work, naming the key."""
    d = cfg.data
    for kind in d.network.kinds:
        if kind not in NETWORK_KINDS:
            _fail("data.network.kinds", f"unknown network type {kind!r} (choose from {list(NETWORK_KINDS)})")
    lo, hi = d.network.lanes
    if lo < 1 or hi < lo:
        _fail("data.network.lanes", f"[{lo}, {hi}] must satisfy 1 <= min <= max")
    w = d.window
    if w.agent_radius <= 0:
        _fail("data.window.agent_radius", f"{w.agent_radius} leaves no agents around the ego (must be > 0)")
    if w.map_radius <= 0:
        _fail("data.window.map_radius", f"{w.map_radius} must be > 0")
    if w.max_agents < 1 or w.egos_per_window < 1 or w.num_predict < 1:
        _fail("data.window", "max_agents, egos_per_window and num_predict must be >= 1")
    if d.sim.step_length != DT:
        _fail("data.sim.step_length", f"must be {DT} s (WOMD frame rate)")
    if d.sim.duration - w.warmup < NUM_STEPS * DT:
        _fail("data.sim.duration", f"{d.sim.duration} s leaves no {NUM_STEPS}-frame window after the "
                                   f"{w.warmup} s warm-up")
    if not d.demand.vehicle_types:
        _fail("data.demand.vehicle_types", "needs at least one vehicle type")
    for split, spec in d.splits.items():
        if spec.networks < 1 or spec.sims_per_network < 1:
            _fail(f"data.splits.{split}", "networks and sims_per_network must be >= 1")


_SPLIT_RESIDUE = {"train": 0, "val": 1, "test": 2}


def _split_residue(split: str) -> int:
    return _SPLIT_RESIDUE.get(split, zlib.crc32(split.encode()) % len(_SPLIT_RESIDUE))


def plan_networks(cfg: DictConfig) -> dict[str, list[NetworkSpec]]:
    """Networks of every split, drawn from the config and the split's name alone (so preparing one split gives
    the files of preparing all). Random networks differ by seed; grids, whose geometry ignores the seed, draw
    their junction spacing from a 10 m grid value per split (``length / 10 % 3``), so no split shares one."""
    n = cfg.data.network
    lengths_all = np.arange(n.grid_length[0] // 10, n.grid_length[1] // 10 + 1) * 10
    plan: dict[str, list[NetworkSpec]] = {}
    for split, spec in cfg.data.splits.items():
        rng = np.random.default_rng([int(cfg.seed), zlib.crc32(split.encode()), 7919])
        lengths = lengths_all[(lengths_all // 10) % len(_SPLIT_RESIDUE) == _split_residue(split)]
        if lengths.size == 0:
            lengths = lengths_all
        seen: set[tuple[Any, ...]] = set()
        nets: list[NetworkSpec] = []
        for _ in range(1000 * spec.networks):
            if len(nets) == spec.networks:
                break
            kind = n.kinds[len(nets) % len(n.kinds)]
            net = NetworkSpec(
                name=f"{split}-net{len(nets):03d}", kind=kind,
                lanes=int(rng.integers(n.lanes[0], n.lanes[1] + 1)),
                random_lanes=bool(rng.random() < n.random_lanes_prob), seed=int(rng.integers(1, 2**31 - 1)),
                grid_junctions=int(rng.integers(n.grid_junctions[0], n.grid_junctions[1] + 1)),
                grid_length=float(lengths[int(rng.integers(lengths.size))]),
                rand_iterations=int(rng.integers(n.rand_iterations[0], n.rand_iterations[1] + 1)),
                rand_min_distance=float(n.rand_distance[0]), rand_max_distance=float(n.rand_distance[1]))
            if net.signature() not in seen:
                seen.add(net.signature())
                nets.append(net)
        if len(nets) < spec.networks:
            _fail(f"data.splits.{split}.networks", f"{spec.networks} distinct networks cannot be drawn from "
                                                    "data.network's ranges; widen them or ask for fewer")
        plan[split] = nets
    return plan


def shard_jobs(cfg: DictConfig, split: str, out_dir: Path) -> list[ShardJob]:
    """One job per (simulation, network) of ``split``, the first simulation of every network first: a split
    prepared with fewer ``sims_per_network`` is the first shards of the full one, which can extend it."""
    spec = cfg.data.splits[split]
    shard_cfg = {k: v for k, v in OmegaConf.to_container(cfg.data, resolve=True).items()
                 if k not in ("splits", "name")}  # what a shard's content depends on
    cfg_yaml = OmegaConf.to_yaml(OmegaConf.create(shard_cfg))
    nets = plan_networks(cfg)[split]
    jobs = []
    for rep in range(spec.sims_per_network):  # simulation-major: k sims per network are a prefix of k + 1
        for net in nets:
            jobs.append(ShardJob(split, len(jobs), str(out_dir), net, net.seed + 1000 * (rep + 1), cfg_yaml,
                                 bool(cfg.overwrite)))
    return jobs


def planned_shards(cfg: DictConfig, split: str) -> int:
    """Shards of ``split`` in the data config's plan: one per (simulation, network)."""
    spec = cfg.data.splits[split]
    return int(spec.networks) * int(spec.sims_per_network)


def prepare_split(cfg: DictConfig, split: str, out_dir: Path) -> dict[str, Any]:
    """Generate (or resume) every shard of ``split``; returns the split summary."""
    start = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = shard_jobs(cfg, split, out_dir)
    results = run_jobs(run_shard, jobs, int(cfg.num_workers), desc=f"sumo/{split}")
    seconds = time.perf_counter() - start
    generated = [r for r in results if not r.get("reused")]
    maneuvers = {m: sum(r["maneuvers"][m] for r in results) for m in MANEUVERS}
    scenes = sum(r["scenes"] for r in results)
    new_scenes = sum(r["scenes"] for r in generated)
    timing = [r["timing"] for r in generated]
    return {
        "sim_seconds": round(sum(t["sim_seconds"] for t in timing), 2),
        "convert_seconds": round(sum(t["convert_seconds"] for t in timing), 2),
        "scenes": scenes, "shards": len(results), "skipped_shards": len(results) - len(generated),
        "maneuvers": maneuvers, "seconds": round(seconds, 2),
        "scenes_per_second": round(new_scenes / seconds, 2) if generated else None,
        "agents_per_scene": round(sum(r["agents_total"] for r in results) / max(scenes, 1), 2),
        "networks": sorted({r["network"] for r in results}),
    }


def run_shard(job: ShardJob) -> dict[str, Any]:
    """One network + simulation → one shard of scenes (reused when already complete)."""
    out = shard_dir(job.out_dir, job.index)
    if shard_done(out) and not job.overwrite:
        stats = read_shard_summary(out)["stats"]
        if stats.get("network_spec") == asdict(job.network) and stats.get("sim_seed") == job.sim_seed \
                and stats.get("data_config") == job.cfg_yaml and stats.get("map_version", 1) == MAP_VERSION:
            return {**stats, "reused": True}
    d = OmegaConf.create(job.cfg_yaml)
    work_root = Path(job.out_dir) / ".work"
    work_root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=work_root, prefix=f"shard-{job.index:05d}-") as tmp:
        work = Path(tmp)
        net_path = build_network(job.network, d, work)
        stats, timing = simulate_network(
            net_path, d, job.sim_seed, work, out, f"sumo-{job.split}-{job.index:05d}", job.network.name,
            {"network_spec": asdict(job.network), "data_config": job.cfg_yaml, "map_version": MAP_VERSION})
    timing["total_seconds"] = round(time.perf_counter() - t0, 2)
    return {**stats, "timing": timing}


def build_network(spec: NetworkSpec, d: DictConfig, work: Path) -> Path:
    """The network of ``spec`` (data config ``d``) generated in ``work``; returns its path."""
    return generate_net(work / "net.net.xml", spec.kind, spec.lanes, spec.random_lanes, spec.seed,
                        spec.grid_junctions, spec.grid_length, spec.rand_iterations, spec.rand_min_distance,
                        spec.rand_max_distance, d.network.junction_type, d.network.tls_guess_threshold,
                        d.network.turnarounds, work)


def network_demand(net_path: Path, d: DictConfig, sim_seed: int, work: Path
                   ) -> tuple[SumoNet, list[VehicleType], dict[str, int], np.random.Generator]:
    """One simulation's signal offsets (written into ``net_path``) and demand (``work/trips.rou.xml``), drawn
    from ``sim_seed``. Returns the parsed network, the vehicle types, the trip counts per kind and the random stream,
    which the scene cutting continues."""
    rng = np.random.default_rng(sim_seed)
    randomize_tls_offsets(net_path, rng)
    net = parse_net(net_path)
    vtypes = vehicle_types(d.demand.vehicle_types, d.demand.pedestrian)
    trips = write_routes(work / "trips.rou.xml", net, vtypes, d.sim.duration, d.demand.vehicle_period,
                         d.demand.pedestrian_period, d.demand.uturn_fraction, rng)
    return net, vtypes, trips, rng


def simulate_network(net_path: Path, d: DictConfig, sim_seed: int, work: Path, out: Path, scenario_prefix: str,
                     network_name: str, extra_stats: dict[str, Any]) -> tuple[dict[str, Any], dict[str, float]]:
    """Demand, one simulation and the scenes cut from it for the network ``net_path`` (data config ``d``), written
    as the shard ``out`` (its statistics: ``extra_stats`` plus counts); the network is copied to
    ``<out>/../networks/<network_name>.net.xml``. Returns the shard statistics and the timing."""
    net, vtypes, trips, rng = network_demand(net_path, d, sim_seed, work)
    t_sim = time.perf_counter()
    log = run_simulation(net, work / "trips.rou.xml", work, d.sim.duration, d.sim.step_length,
                         d.sim.lateral_resolution, sim_seed)
    t_conv = time.perf_counter()
    builder = SceneBuilder(log, build_net_map(net, d.map.resample_spacing), vtypes, WindowConfig(**d.window), rng,
                           scenario_prefix, network_name)
    writer = ShardWriter(out)
    agents_total = 0
    for scene in builder.scenes():
        scene.validate(source=f"{out} ({network_name})")
        writer.write(scene)
        agents_total += scene.num_agents
    nets_dir = Path(out).parent / "networks"
    nets_dir.mkdir(exist_ok=True)
    shutil.copyfile(net_path, nets_dir / f"{network_name}.net.xml")
    stats = {"scenes": len(writer.files), "maneuvers": builder.counts, "network": network_name, **extra_stats,
             "sim_seed": sim_seed, "trips": trips, "agents_total": agents_total}
    writer.commit(stats)
    timing = {"sim_seconds": round(t_conv - t_sim, 2), "convert_seconds": round(time.perf_counter() - t_conv, 2)}
    return stats, timing
