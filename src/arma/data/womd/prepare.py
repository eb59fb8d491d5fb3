"""`python prepare.py data=womd data.raw_dir=...`: WOMD Scenario TFRecords -> prepared shards.

One shard per input file; shard index = the file's index in the split's sorted file list,
so machines sharing the work (``data.shard=i/n`` takes the files with index % n == i)
write disjoint, stable shard folders. Completed shards are skipped unless ``overwrite``;
half-written ones (no ``_SUCCESS.json``) are redone.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from arma.data.parallel import run_jobs
from arma.data.split import ShardWriter, read_shard_summary, shard_dir, shard_done
from arma.data.womd.proto import scenario_pb2
from arma.data.womd.reader import ON_ERROR, ReadReport, check_scenario_file, read_scenarios
from arma.utils.errors import UserError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FileJob:
    """Convert one TFRecord file into one shard folder."""

    path: str
    file_index: int
    out_dir: str
    on_error: str


def parse_shard(value: object) -> tuple[int, int]:
    """``"i/n"`` -> (i, n) with 0 <= i < n."""
    parts = str(value).split("/")
    if len(parts) == 2 and all(p.strip().isdigit() for p in parts):
        i, n = int(parts[0]), int(parts[1])
        if 0 <= i < n:
            return i, n
    raise UserError(f"data.shard={value!r} must be 'i/n' with 0 <= i < n (this machine takes the files with "
                    "index % n == i)")


def split_files(cfg: DictConfig, split: str) -> list[Path]:
    """The split's TFRecord files, sorted (their positions are the shard indices)."""
    return sorted(p for p in Path(cfg.data.raw_dir).glob(cfg.data.splits[split].pattern) if p.is_file())


def check_config(cfg: DictConfig) -> None:
    """Fail at start, naming the key or the file: missing raw_dir, bad shard or on_error, a split without files, a
    file that is not a Scenario TFRecord (its first record is read), a history-only file when the cache is built."""
    data = cfg.data
    if OmegaConf.is_missing(data, "raw_dir") or not data.get("raw_dir"):
        raise UserError("data.raw_dir is not set: pass data.raw_dir=/path/to/womd/scenario (the folder "
                        "holding training/, validation/, testing/)")
    if not Path(data.raw_dir).is_dir():
        raise UserError(f"data.raw_dir={data.raw_dir!r} is not a directory")
    parse_shard(data.get("shard", "0/1"))
    if data.get("on_error", "raise") not in ON_ERROR:
        raise UserError(f"data.on_error={data.get('on_error')!r} must be one of {list(ON_ERROR)}")
    if not data.get("splits"):
        raise UserError("data.splits is empty")
    for split in data.splits:
        pattern = data.splits[split].get("pattern")
        if not pattern:
            raise UserError(f"data.splits.{split}.pattern is not set")
        if not split_files(cfg, split):
            raise UserError(f"data.splits.{split}.pattern={pattern!r} matches no file under {data.raw_dir} "
                            f"(drop the split with ~data.splits.{split})")
        for path in split_files(cfg, split):
            _check_future(cfg, split, path, check_scenario_file(path))


def _check_future(cfg: DictConfig, split: str, path: Path, first: scenario_pb2.Scenario) -> None:
    """A history-only file (WOMD's testing split: 1 s, no future) cannot feed the training cache, which labels the
    future: refuse it at start, naming the split and the file, instead of failing in the cache."""
    if OmegaConf.select(cfg, "preprocess.enabled", default=False) and \
            len(first.timestamps_seconds) <= first.current_time_index + 1:
        raise UserError(f"data.splits.{split}: {path} holds no frame after the current one (WOMD's testing split is "
                        f"history only) and the training cache (preprocess.enabled) labels the future: drop the split "
                        f"with ~data.splits.{split}, or prepare it alone with preprocess.enabled=false")


def prepare_split(cfg: DictConfig, split: str, out_dir: str | Path) -> dict[str, Any]:
    """Convert this machine's files of ``split`` into ``out_dir/shard-*``; returns the split summary."""
    start = time.perf_counter()
    files = split_files(cfg, split)
    mine, count = parse_shard(cfg.data.get("shard", "0/1"))
    on_error = cfg.data.get("on_error", "raise")
    jobs = [FileJob(str(path), i, str(shard_dir(out_dir, i)), on_error)
            for i, path in enumerate(files) if i % count == mine]
    todo = [job for job in jobs if cfg.overwrite or not _up_to_date(job)]
    run_jobs(convert_file, todo, int(cfg.num_workers), desc=f"womd/{split}")
    seconds = time.perf_counter() - start
    stats = [read_shard_summary(job.out_dir)["stats"] for job in jobs]
    redone = {job.file_index for job in todo}
    fresh = sum(s["converted"] for s, job in zip(stats, jobs, strict=True) if job.file_index in redone)
    summary = _summary(stats, seconds, fresh)
    summary.update(split=split, shard=str(cfg.data.get("shard", "0/1")), files=len(files),
                   skipped_shards=len(jobs) - len(todo))
    return summary


def _up_to_date(job: FileJob) -> bool:
    """A completed shard made from the same file (a changed file list moves indices: redo then)."""
    if not shard_done(job.out_dir):
        return False
    source = read_shard_summary(job.out_dir)["stats"].get("file")
    if source != Path(job.path).name:
        log.warning("%s was made from %s, not %s: redoing it", job.out_dir, source, Path(job.path).name)
        return False
    return True


def convert_file(job: FileJob) -> dict[str, Any]:
    """Read one TFRecord file into its shard and commit it; returns the shard's stats."""
    start = time.perf_counter()
    report = ReadReport()
    writer = ShardWriter(job.out_dir)
    for scene in read_scenarios(job.path, on_error=job.on_error, report=report):
        writer.write(scene)
    stats = {"file": Path(job.path).name, "file_index": job.file_index, **report.to_dict(),
             "seconds": round(time.perf_counter() - start, 3)}
    writer.commit(stats)
    return stats


def _summary(stats: list[dict[str, Any]], seconds: float, fresh: int) -> dict[str, Any]:
    """Totals over the shards' stats; ``fresh`` scenes were converted in ``seconds``."""
    dangling: dict[str, int] = {}
    for s in stats:
        for name, n in s["dangling"].items():
            dangling[name] = dangling.get(name, 0) + n
    return {
        "source": "womd",
        "shards": len(stats),
        "records": sum(s["records"] for s in stats),
        "scenes": sum(s["converted"] for s in stats),
        "refused": sum(s["refused"] for s in stats),
        "refused_records": [r for s in stats for r in s["refused_records"]],
        "dangling": dangling,
        "seconds": round(seconds, 3),
        "scenes_per_second": round(fresh / seconds, 2) if seconds > 0 else 0.0,
    }
