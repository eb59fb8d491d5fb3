"""Upper bound on next-token accuracy on the default SUMO data: how much of the next token SUMO's own randomness
decides, measured from the simulator's full state.

The first simulation of each network of a split (``data=sumo``'s val by default: the same network, demand and seed
as its shards, regenerated) saves SUMO's whole state (vehicles, persons, signals, random streams) at ``--times``
instants after the warm-up, and continues from each ``--samples`` times with other seeds. Given that state, only
SUMO's random draws (the drivers' imperfection ``sigma``, ...) decide the next frames, so across the samples the
token an agent takes at that instant follows the distribution that any predictor faces, even one that knew SUMO's
whole state, which a model seeing a scene's history does not. The best such predictor is right with probability
max_b p(b): an upper bound on any model's token accuracy there. The tokens are the project's labels (``infer_actions``
on the logged history and each sampled future).

Per agent-frame, from K samples: "plug-in" max_b p̂(b) (biased up by the finite K) and "held out", whether the
run's own next token, an independent draw, equals the samples' most frequent one (unbiased for that K-sample
predictor, so below the best). SUMO reloads a state almost but not quite exactly (the sublane model's lateral motion
restarts), so "replay" reloads each state with the run's own seed: the share of agent-frames whose token equals the
run's own. Where the replay disagrees on a share e, the sampled distribution is within e (total variation) of the
true one under the same coupling, so the bound of a group is the smaller of max p̂ + e for the token and for its
acceleration bin alone (a token is right only if its acceleration bin is; SUMO's speeds reload faithfully), at most
1. Groups as in token_predictability.py; the total weighs them by their share of the val frames the trivial
baselines score, so it compares with the learning curve's accuracy.
Run: `python benchmarks/token_ceiling.py [--times 8] [--samples 32]` after `make data`.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _record import write_record
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from token_predictability import STOPPED, frames, groups

from arma.data.parallel import run_jobs
from arma.data.sumo.convert import waymo_states
from arma.data.sumo.network import SumoNet
from arma.data.sumo.prepare import ShardJob, build_network, network_demand, shard_jobs
from arma.data.sumo.simulate import SimLog, resimulate, run_simulation
from arma.kinematics import ActionVocab, TokensConfig, infer_actions, tokens_config
from arma.kinematics.tracks import AgentTracks
from arma.training.dataset import CacheDataset

ROOT = Path(__file__).resolve().parents[1]
HISTORY = 10  # frames before the instant, as a scene's history
FUTURE = 12  # frames simulated after it (the labels' fit horizon and displacement window need 8)
MARGIN = 5.0  # s kept clear of the warm-up and of the simulation's end
ROUTES = "trips.rou.xml"  # the demand network_demand writes


@dataclass(frozen=True)
class CeilingJob:
    shard: ShardJob
    times: tuple[float, ...]
    samples: int
    tokens_yaml: str  # the tokens config group


def dense(log: SimLog, states: np.ndarray, names: list[str], first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """States [M, count, 6] and validity [M, count] of the agents ``names`` over frames first .. first + count - 1."""
    code = {n: i for i, n in enumerate(log.agent_names.tolist())}
    index = np.array([code.get(n, -1) for n in names])  # [M], -1: not in the log
    slot = np.full(len(log.agent_names) + 1, -1)
    slot[index[index >= 0]] = np.flatnonzero(index >= 0)
    out, valid = np.zeros((len(names), count, 6)), np.zeros((len(names), count), bool)
    for j in range(count):
        rows = slice(log.frame_start[first + j], log.frame_start[first + j + 1])
        m = slot[log.agent[rows]]
        out[m[m >= 0], j], valid[m[m >= 0], j] = states[rows][m >= 0], True
    return out, valid


def tracks(states: np.ndarray, valid: np.ndarray, kinds: np.ndarray) -> AgentTracks:
    """states [S, M, T, 6] (waymo_states columns), valid [S, M, T], kinds [M] -> AgentTracks [S, M, T]."""
    return AgentTracks(position=states[..., :2], heading=states[..., 2], speed=states[..., 5], valid=valid,
                       agent_type=np.broadcast_to(kinds, valid.shape[:2]).copy())


def lengths_of(log: SimLog, lengths: dict[str, float]) -> np.ndarray:
    """Length [A_all] of every agent of the log, from its vehicle type."""
    return np.array([lengths[v] for v in log.agent_vtype.tolist()], np.float64)


@dataclass
class BaseRun:
    """One network's simulation with its saved states, and what every instant reads of it."""

    net: SumoNet
    work: Path  # the folder holding its demand and state files
    log: SimLog
    states: np.ndarray  # [R, 6] waymo_states of every row of the log
    lengths: dict[str, float]  # per vehicle type
    kinds: dict[str, int]  # AgentType code per vehicle type
    tokens: TokensConfig
    vocab: ActionVocab


def instant(job: CeilingJob, d: DictConfig, run: BaseRun, time: float) -> dict[str, np.ndarray]:
    """Tokens at one saved instant: the run's own, the replay's and the samples', for agents valid throughout."""
    dt, lat = float(d.sim.step_length), float(d.sim.lateral_resolution)
    now = int(round(time / dt)) - 1  # the state holds the agents after this frame
    seeds = [job.shard.sim_seed] + [job.shard.sim_seed + 1 + k for k in range(job.samples)]
    futures = [resimulate(run.net, run.work / ROUTES, run.work, time, FUTURE, dt, lat, s) for s in seeds]
    base, lengths = run.log, run.lengths
    rows = slice(base.frame_start[now], base.frame_start[now + 1])
    names = base.agent_names[base.agent[rows]].tolist()
    past, past_valid = dense(base, run.states, names, now - HISTORY, HISTORY + 1 + FUTURE)  # [M, T, 6]
    runs, runs_valid = [past], [past_valid]
    for log in futures:
        s, v = dense(log, waymo_states(log, lengths_of(log, lengths)), names, now + 1, FUTURE)
        runs.append(np.concatenate((past[:, :HISTORY + 1], s), axis=1))
        runs_valid.append(np.concatenate((past_valid[:, :HISTORY + 1], v), axis=1))
    states, valid = np.stack(runs), np.stack(runs_valid)  # [2 + K, M, T, 6], [2 + K, M, T]
    keep = valid.all(axis=(0, 2))  # valid over the whole window in the run and in every future
    agent_kind = np.array([run.kinds[v] for v in base.agent_vtype[base.agent[rows]].tolist()])
    labels = infer_actions(tracks(states[:, keep], valid[:, keep], agent_kind[keep]), run.vocab, run.tokens)
    tokens = labels.tokens[:, :, HISTORY]  # [2 + K, M'] the token from the instant to the next frame
    previous = labels.tokens[0, :, HISTORY - 1]  # [M']
    scored = (tokens >= 0).all(0) & (previous >= 0)  # as the trivial baselines: a token and a previous one
    return {"own": tokens[0, scored], "replay": tokens[1, scored], "samples": tokens[2:, scored],
            "previous": previous[scored], "type": agent_kind[keep][scored],
            "moving": labels.states[0, scored, HISTORY, 3] >= STOPPED,
            "dropped": np.array([int((~keep).sum()) + int((~scored).sum()), int(keep.size)])}


def run_network(job: CeilingJob) -> dict[str, np.ndarray]:
    """One network: its simulation with saved states, then every instant's futures."""
    d = OmegaConf.create(job.shard.cfg_yaml)
    with tempfile.TemporaryDirectory(prefix="token-ceiling-") as tmp:
        work = Path(tmp)
        net_path = build_network(job.shard.network, d, work)
        net, vtypes, _, _ = network_demand(net_path, d, job.shard.sim_seed, work)
        end = max(job.times) + (FUTURE + 1) * float(d.sim.step_length)
        base = run_simulation(net, work / ROUTES, work, end, float(d.sim.step_length), float(d.sim.lateral_resolution),
                              job.shard.sim_seed, save_states=job.times)
        lengths = {vt.id: vt.length for vt in vtypes}
        tokens = tokens_config(OmegaConf.create(job.tokens_yaml))
        run = BaseRun(net, work, base, waymo_states(base, lengths_of(base, lengths)), lengths,
                      {vt.id: int(vt.agent_type) for vt in vtypes}, tokens, ActionVocab.from_config(tokens.vocab))
        parts = [instant(job, d, run, t) for t in job.times]
    return {k: np.concatenate([p[k] for p in parts], axis=-1) if k != "dropped" else sum(p[k] for p in parts)
            for k in parts[0]}


def estimates(r: dict[str, np.ndarray], classes: int) -> dict[str, np.ndarray]:
    """Per agent-frame: replay agreement, held-out hit and plug-in max_b p̂(b) of labels in ``classes`` classes."""
    samples = r["samples"]  # [K, M]
    counts = np.zeros((samples.shape[1], classes), np.int64)
    np.add.at(counts, (np.broadcast_to(np.arange(samples.shape[1]), samples.shape), samples), 1)
    return {"replay": r["replay"] == r["own"], "held out": counts.argmax(1) == r["own"],
            "plug-in": counts.max(1) / samples.shape[0]}


def val_shares(data: Path, scenes: int) -> tuple[dict[str, float], float]:
    """Share of each group among the val frames the trivial baselines score, and repeat-previous over them."""
    found = sorted((data / "val").glob("cache-*"))
    if len(found) != 1:
        raise SystemExit(f"{data / 'val'}: expected one cache-* folder, found {[f.name for f in found]}")
    val_set = CacheDataset(found[0], scenes)
    val = frames([val_set[i] for i in range(len(val_set))])
    return {g: float(m.mean()) for g, m in groups(val).items()}, float((val["prev"] == val["target"]).mean())


def report(columns: dict[str, np.ndarray], rows: dict[str, np.ndarray], shares: dict[str, float]
           ) -> tuple[float, float]:
    """Print each group's mean of every column and its bound, then the val-weighted total; returns the total
    bound (held out, plug-in)."""
    print(f"{'group':<18} {'share':>6} {'frames':>6} " + " ".join(f"{c:>12}" for c in columns)
          + f" {'bound held':>10} {'bound plug':>10}")
    weighted = dict.fromkeys([*columns, "held out", "plug-in"], 0.0)
    covered = 0.0
    for name, mask in rows.items():
        if name == "all" or not mask.any():
            continue
        mean = {c: float(v[mask].mean()) for c, v in columns.items()}
        for k in ("held out", "plug-in"):  # within 1 - replay of the sampled distribution's best share
            mean[k] = min(1.0, mean[f"tok {k}"] + 1 - mean["tok replay"], mean[f"acc {k}"] + 1 - mean["acc replay"])
        covered += shares[name]
        for c in weighted:
            weighted[c] += shares[name] * mean[c]
        print(f"{name:<18} {shares[name]:6.3f} {int(mask.sum()):6d} " + " ".join(
            f"{mean[c]:{12 if c in columns else 10}.3f}" for c in weighted))
    total = {c: v / covered for c, v in weighted.items()}
    print(f"{'all (val-weighted)':<18} {covered:6.3f} {sum(int(m.sum()) for n, m in rows.items() if n != 'all'):6d} "
          + " ".join(f"{total[c]:{12 if c in columns else 10}.3f}" for c in weighted))
    return total["held out"], total["plug-in"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--split", default="val", help="data=sumo split whose networks are simulated")
    p.add_argument("--networks", type=int, default=3, help="first networks of the split (val has 3)")
    p.add_argument("--times", type=int, default=8, help="saved instants per network")
    p.add_argument("--samples", type=int, default=32, help="futures drawn per instant")
    p.add_argument("--val", type=int, default=128, help="val scenes whose frames weigh the groups (CPU defaults: 128)")
    p.add_argument("--data", default=str(ROOT / "data" / "sumo"), help="prepared dataset (its val cache)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        cfg = compose("prepare", overrides=["data=sumo"])
    d = cfg.data
    first, last = float(d.window.warmup) + HISTORY * float(d.sim.step_length) + MARGIN, float(d.sim.duration) - MARGIN
    times = tuple(float(t) for t in np.round(np.linspace(first, last, args.times), 1))
    shards = shard_jobs(cfg, args.split, Path(tempfile.gettempdir()))[:args.networks]  # first simulation of each
    tokens_yaml = OmegaConf.to_yaml(cfg.tokens)
    results = run_jobs(run_network, [CeilingJob(s, times, args.samples, tokens_yaml) for s in shards], args.workers,
                       desc="token ceiling")
    r = {k: np.concatenate([x[k] for x in results], axis=-1) if k != "dropped" else sum(x[k] for x in results)
         for k in results[0]}
    n_yaw = int(tokens_config(cfg.tokens).vocab.n_yaw)
    token = estimates(r, int(r["samples"].max()) + 1)
    acc = estimates({k: r[k] // n_yaw for k in ("own", "replay", "samples")}, int(r["samples"].max()) // n_yaw + 1)
    columns = {"repeat prev": r["previous"] == r["own"],
               **{f"tok {k}": v for k, v in token.items()}, **{f"acc {k}": v for k, v in acc.items()}}
    shares, val_repeat = val_shares(Path(args.data), args.val)
    print(f"{len(shards)} {args.split} networks x {len(times)} instants x {args.samples} futures: "
          f"{r['own'].size} agent-frames ({r['dropped'][0]} of {r['dropped'][1]} dropped: not valid over the window "
          "in every future, or no previous token)")
    held, plug = report(columns, groups({"target": r["own"], "type": r["type"], "moving": r["moving"]}), shares)
    print(f"bound {held:.3f} (held out) to {plug:.3f} (plug-in); val repeat-previous {val_repeat:.3f}, the quality "
          f"gate asks {val_repeat + 0.10:.3f}")
    write_record("token_ceiling", {"bound, held out": held, "bound, plug-in": plug, "val repeat-previous": val_repeat})

if __name__ == "__main__":
    main()
