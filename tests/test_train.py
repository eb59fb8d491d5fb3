"""`train.py` as a researcher runs it: logging, checkpoints, exact resume, DDP on CPU, wandb offline, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers import run_script
from omegaconf import OmegaConf

pytestmark = pytest.mark.slow


def _train(data_root: Path, run_dir: Path, *overrides: str, check: bool = True):
    return run_script("train.py", "experiment=tiny", f"paths.data_dir={data_root}", f"hydra.run.dir={run_dir}",
                      "trainer.limit_train_batches=3", "trainer.limit_val_batches=2", "loader.limit_scenes.val=4",
                      *overrides, check=check)


def _weights(ckpt: Path) -> dict[str, torch.Tensor]:
    return torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"]


def test_run_writes_logs_checkpoints_and_summary(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    _train(sumo_tiny_root, run)
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["global_step"] == 3
    assert metrics["fit"]["val/token_top5"] >= metrics["fit"]["val/token_acc"]
    assert (run / "checkpoints" / "last.ckpt").is_file() and Path(metrics["best_checkpoint"]).is_file()
    csv = (run / "csv" / "metrics.csv").read_text().splitlines()
    assert "val/loss" in csv[0] and len(csv) > 1
    assert "d_a: 825" in (run / "config_resolved.yaml").read_text()
    val_loss, val_acc = _val_scores(Path(metrics["best_checkpoint"]), sumo_tiny_root, scenes=4)
    assert metrics["fit"]["val/loss"] == pytest.approx(val_loss, rel=1e-5)
    assert metrics["best_score"] == pytest.approx(val_loss, rel=1e-5)
    assert metrics["fit"]["val/token_acc"] == pytest.approx(val_acc, rel=1e-5)


def _val_scores(ckpt: Path, data_root: Path, scenes: int) -> tuple[float, float]:
    """Token CE and accuracy of a checkpoint on the first val scenes, recomputed outside Lightning."""
    from omegaconf import OmegaConf

    from arma.models.checkpoint import load_trained
    from arma.preprocess.cache import cache_dir
    from arma.training.collate import collate_samples
    from arma.training.dataset import CacheDataset
    from arma.training.stages.foundation import token_target

    run_cfg = OmegaConf.load(ckpt.parents[1] / "config_resolved.yaml")
    data = CacheDataset(cache_dir(data_root / "sumo_tiny" / "val", run_cfg), limit=scenes)
    nets = load_trained(ckpt)
    ce, hits, count = 0.0, 0, 0
    with torch.no_grad():
        for start in range(0, len(data), run_cfg.loader.batch_size):
            batch = collate_samples([data[i] for i in range(start, min(start + run_cfg.loader.batch_size, len(data)))])
            logits, target = nets.foundation(batch.inputs), token_target(batch)
            keep = target >= 0
            ce += float(torch.nn.functional.cross_entropy(logits[keep], target[keep], reduction="sum"))
            hits += int((logits[keep].argmax(-1) == target[keep]).sum())
            count += int(keep.sum())
    return ce / count, hits / count


# a schedule fixed at the full run's 6 steps, so the interrupted run's first epoch decays the lr as the straight
# run's does and the resume must restore the scheduler's state too
_SCHEDULE = ("stage.scheduler={_target_: arma.training.schedules.warmup_cosine, _partial_: true, total_steps: 6,"
             " warmup_steps: 1, hold_ratio: 0.2, final_ratio: 0.1}")


def test_resume_from_last_matches_an_uninterrupted_run(sumo_tiny_root: Path, tmp_path: Path) -> None:
    straight, split, altered = tmp_path / "straight", tmp_path / "split", tmp_path / "altered"
    _train(sumo_tiny_root, straight, "trainer.max_epochs=2", _SCHEDULE)
    for run in (split, altered):
        _train(sumo_tiny_root, run, "trainer.max_epochs=1", _SCHEDULE)
    ckpt = torch.load(altered / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    first = next(iter(ckpt["state_dict"]))
    ckpt["state_dict"][first] += 1e-3  # a resume that ignores its checkpoint ends like the straight run
    torch.save(ckpt, altered / "checkpoints" / "last.ckpt")
    resumed = _train(sumo_tiny_root, split, "trainer.max_epochs=2", "ckpt_path=last", _SCHEDULE)
    assert f"Restored all states from the checkpoint at {split / 'checkpoints' / 'last.ckpt'}" in resumed.stdout
    _train(sumo_tiny_root, altered, "trainer.max_epochs=2", "ckpt_path=last", _SCHEDULE)
    a, b = _weights(straight / "checkpoints" / "last.ckpt"), _weights(split / "checkpoints" / "last.ckpt")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a[first], _weights(altered / "checkpoints" / "last.ckpt")[first])
    assert json.loads((split / "metrics.json").read_text())["global_step"] == 6


def test_resume_without_a_checkpoint_fails(sumo_tiny_root: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "empty", "ckpt_path=last", check=False)
    assert proc.returncode != 0 and "ckpt_path=last: no last*.ckpt in" in proc.stderr
    proc = _train(sumo_tiny_root, tmp_path / "empty", f"ckpt_path={tmp_path / 'nope.ckpt'}", check=False)
    assert proc.returncode != 0 and "nope.ckpt: no such checkpoint" in proc.stderr


def test_ddp_on_cpu_ranks_agree(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run, one = tmp_path / "ddp", tmp_path / "one"
    _train(sumo_tiny_root, run, "trainer=ddp_cpu", "trainer.limit_val_batches=1.0")
    _train(sumo_tiny_root, one, "trainer.limit_val_batches=1.0")
    ranks = [json.loads((run / f"metrics.rank{r}.json").read_text()) for r in (0, 1)]
    assert all(m["world_size"] == 2 for m in ranks)
    assert ranks[0]["weights_sha256"] == ranks[1]["weights_sha256"]  # same weights after the all-reduced steps
    assert ranks[0]["global_step"] == ranks[1]["global_step"] == 3
    single = json.loads((one / "metrics.json").read_text())
    assert ranks[0]["fit"]["val/agent_frames"] == single["fit"]["val/agent_frames"]  # 4 val scenes, 2 per rank
    assert ranks[0]["weights_sha256"] != single["weights_sha256"]  # each rank trained on its own share


def test_ranks_read_disjoint_shares_that_cover_the_data() -> None:
    from arma.training.sampler import EpochShuffleSampler

    for n, world in ((10, 2), (11, 2), (7, 3)):
        shares = [list(EpochShuffleSampler(range(n), seed=3, rank=r, world=world)) for r in range(world)]
        assert len({len(s) for s in shares}) == 1  # equal lengths: DDP steps stay in lockstep
        seen = [i for share in shares for i in share]
        assert set(seen) == set(range(n)) and len(seen) - n < world  # all covered; padding only to even the shares
        if n % world == 0:
            assert len(seen) == len(set(seen))  # disjoint
    sampler = EpochShuffleSampler(range(10), seed=3, rank=0, world=1)
    full = list(sampler)
    sampler.resume_at(0, 4)
    assert list(sampler) == full[4:] and list(sampler) == full  # the skip applies to one pass of its epoch only
    sampler.set_epoch(1)
    assert list(sampler) != full


def test_bucketed_batches_hold_similar_sizes_and_resume_in_step() -> None:
    from arma.training.sampler import Bucketing, EpochShuffleSampler

    n, size, window = 37, 4, 3  # windows of 12 samples; 37 = 3 full windows + 1 sample (a short last batch)
    sizes = torch.randperm(n, generator=torch.Generator().manual_seed(5)).tolist()  # all different
    sampler = EpochShuffleSampler(range(n), seed=3, rank=0, world=1, bucketing=Bucketing(sizes, size, window))
    order = list(sampler)
    assert sorted(order) == list(range(n))  # every sample once
    plain = list(EpochShuffleSampler(range(n), seed=3, rank=0, world=1))
    for start in range(0, n, size * window):  # each window holds the same samples as the plain order's
        assert sorted(order[start:start + size * window]) == sorted(plain[start:start + size * window])
        ranked = sorted(order[start:start + size * window], key=lambda i: sizes[i])
        batches = {tuple(sorted(order[i:i + size])) for i in range(start, min(start + size * window, n), size)}
        assert batches == {tuple(sorted(ranked[i:i + size])) for i in range(0, len(ranked), size)}  # sorted cuts
    assert len(order[36:]) == 1 and order[36] == plain[36]  # the short batch stays last
    assert order != plain and list(sampler) == order  # reordered, deterministically
    sampler.resume_at(0, 2 * size)
    assert list(sampler) == order[2 * size:]  # a resume skips whole batches of the same order
    sampler.set_epoch(1)
    assert list(sampler) != order
    shares = [list(EpochShuffleSampler(range(n), seed=3, rank=r, world=2, bucketing=Bucketing(sizes, size, window)))
              for r in range(2)]
    assert set(shares[0]) | set(shares[1]) == set(range(n)) and len(shares[0]) == len(shares[1])
    padded, step = (plain * 2)[:n + 1], 2 * size  # the epoch's order padded to even shares; 2 ranks' batches a step
    for start in range(0, n + 1, step * window):  # the ranks' batches of a DDP step are one sorted cut of a window
        ranked = sorted(padded[start:start + step * window], key=lambda i: sizes[i])
        cuts = {tuple(sorted(ranked[i:i + step])) for i in range(0, len(ranked), step)}
        for j in range(start // 2, min((start + step * window) // 2, len(shares[0])), size):
            assert tuple(sorted(shares[0][j:j + size] + shares[1][j:j + size])) in cuts


def test_wandb_logger_runs_offline(sumo_tiny_root: Path, tmp_path: Path) -> None:
    """The offline run file holds the metrics, the summary and the resolved config (read back without wandb)."""
    from arma.utils.wandb_offline import read_offline_run

    run = tmp_path / "wandb"
    _train(sumo_tiny_root, run, "logger=wandb", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1")
    files = list((run / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 1
    logged = read_offline_run(files[0])
    fit = json.loads((run / "metrics.json").read_text())["fit"]
    assert any(row.get("val/loss") == pytest.approx(fit["val/loss"]) for row in logged.history)
    assert any("train/epoch_seconds" in row for row in logged.history)
    assert logged.summary["val/token_acc"] == pytest.approx(fit["val/token_acc"])
    assert logged.config["config"]["stage"]["name"] == "foundation"
    assert logged.config["config"]["model"]["d_model"] == 16 and logged.config["config"]["data"]["name"] == "sumo_tiny"
    assert logged.exit_code == 0
    assert (run / "csv" / "metrics.csv").is_file()
    corrupt = tmp_path / "corrupt.wandb"
    data = bytearray(files[0].read_bytes())
    data[20] ^= 0xFF
    corrupt.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt record at byte 7"):
        read_offline_run(corrupt)


def test_wandb_offline_run_under_ddp(sumo_tiny_root: Path, tmp_path: Path) -> None:
    """Under ddp_fork rank 0's run (started in a worker process) is finished: one run file, read back complete."""
    from arma.utils.wandb_offline import read_offline_run

    run = tmp_path / "wandb_ddp"
    _train(sumo_tiny_root, run, "trainer=ddp_cpu", "logger=wandb", "seed=3", "trainer.limit_train_batches=2",
           "trainer.limit_val_batches=1", "trainer.log_every_n_steps=1")
    files = list((run / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 1  # rank 0 only
    logged = read_offline_run(files[0])
    fit = json.loads((run / "metrics.json").read_text())["fit"]
    assert [row["val/loss"] for row in logged.history if "val/loss" in row] == [pytest.approx(fit["val/loss"])]
    assert len([row for row in logged.history if "train/loss" in row]) == 2  # one per step
    assert logged.summary["val/token_acc"] == pytest.approx(fit["val/token_acc"])
    config = logged.config["config"]
    assert config["stage"]["name"] == "foundation" and config["model"]["d_model"] == 16
    assert config["data"]["name"] == "sumo_tiny" and config["seed"] == 3
    assert config["hydra"]["job"] == "train" and "trainer=ddp_cpu" in config["hydra"]["overrides"]
    assert logged.exit_code == 0


def test_bad_model_config_fails_naming_the_key(sumo_tiny_root: Path, tmp_path: Path) -> None:
    proc = _train(sumo_tiny_root, tmp_path / "bad", "model.d_model=30", check=False)
    assert proc.returncode != 0 and "model.d_model" in proc.stderr


def test_checkpoint_of_another_shape_lists_the_keys(sumo_tiny_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "small"
    _train(sumo_tiny_root, run, "trainer.limit_train_batches=1", "trainer.limit_val_batches=1")
    proc = _train(sumo_tiny_root, tmp_path / "big", "model.d_model=32",
                  f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", check=False)
    assert proc.returncode != 0
    assert "shape mismatch" in proc.stderr and "foundation.head" in proc.stderr


def test_missing_cache_names_the_command(tmp_path: Path) -> None:
    proc = _train(tmp_path / "nothing", tmp_path / "run", check=False)
    assert proc.returncode != 0 and "python prepare.py data=sumo_tiny" in proc.stderr


def test_overfit_preset_learns_one_batch(sumo_tiny_root: Path, tmp_path: Path) -> None:
    """`debug=overfit` takes effect and training learns: the loss on one batch falls far below ln d_a."""
    import csv
    import math

    run = tmp_path / "overfit"
    run_script("train.py", "experiment=tiny", "debug=overfit", f"paths.data_dir={sumo_tiny_root}",
               f"hydra.run.dir={run}", "trainer.max_epochs=15", "trainer.log_every_n_steps=1")
    rows = [r for r in csv.DictReader((run / "csv" / "metrics.csv").open()) if r.get("train/loss")]
    losses = [float(r["train/loss"]) for r in rows]
    assert len(losses) == 15  # one batch per epoch: the preset's overfit_batches=1 is in force
    assert losses[0] > 0.8 * math.log(825) and losses[-1] < 0.5 * math.log(825)


@pytest.mark.parametrize("validate_every", [None, 2], ids=["epoch_validation", "step_validation"])
def test_run_killed_mid_epoch_resumes_to_the_same_weights(sumo_tiny_root: Path, tmp_path: Path,
                                                          validate_every: int | None) -> None:
    """SIGKILL after the first mid-epoch checkpoint, at batch 2; the resume skips the batches (not samples) already
    trained on, restores optimizer and RNG states, and ends bit for bit where an uninterrupted run ends, with
    every logged row. With a validation every 2 steps, that checkpoint is the one written after the validation."""
    import math
    import signal
    import subprocess
    import sys
    import time

    from helpers import ROOT, clean_env

    from arma.preprocess.cache import sample_files

    batch, epochs, every = 2, 2, 2
    args = ["experiment=tiny", f"paths.data_dir={sumo_tiny_root}", "trainer.limit_val_batches=1",
            "loader.limit_scenes.val=2", f"trainer.max_epochs={epochs}", f"loader.batch_size={batch}",
            f"callbacks.step_checkpoint.every_n_train_steps={every}"]
    if validate_every:
        args += [f"+trainer.val_check_interval={validate_every}", "trainer.check_val_every_n_epoch=null"]
    scenes = len(sample_files(sorted((sumo_tiny_root / "sumo_tiny" / "train").glob("cache-*"))[0]))
    per_epoch = math.ceil(scenes / batch)
    assert per_epoch > every  # the kill lands mid-epoch
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    run_script("train.py", *args, f"hydra.run.dir={straight}")
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args, f"hydra.run.dir={killed}"], cwd=ROOT,
                            env=clean_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = killed / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 300
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "training finished before it could be killed"
    state = torch.load(last, map_location="cpu", weights_only=False)
    assert state["ArmaDataModule"] == {"epoch": 0, "batches": every}  # killed mid-epoch, after step `every`
    if not validate_every:  # the kill landed after the step checkpoint, before the batch's row was written
        _drop_rows_from(killed / "csv" / "metrics.csv", every - 1)
    resumed = run_script("train.py", *args, f"hydra.run.dir={killed}", "ckpt_path=last")
    assert "Restored all states from the checkpoint" in resumed.stdout
    a, b = _weights(straight / "checkpoints" / "last.ckpt"), _weights(last)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((killed / "metrics.json").read_text())["global_step"] == epochs * per_epoch
    assert _logged(killed) == _logged(straight)  # the CSV keeps the first session's rows, none twice


def test_last_checkpoint_holds_the_final_step_when_the_last_validation_saves_no_best(sumo_tiny_root: Path,
                                                                                      tmp_path: Path) -> None:
    """The batch before a validation leaves its checkpoint to the validation's end; where that validation saves
    no best checkpoint (monitoring the step, min: only the first one is best), last.ckpt still reaches the final
    step (it stopped one step short, at the step checkpoint before, while the validation's end saved nothing)."""
    steps = 4
    out = tmp_path / "run"
    run_script("train.py", "experiment=tiny", f"paths.data_dir={sumo_tiny_root}", "trainer.limit_val_batches=1",
               "loader.limit_scenes.val=2", "trainer.max_epochs=null", f"trainer.max_steps={steps}",
               "+trainer.val_check_interval=2", "trainer.check_val_every_n_epoch=null",
               "callbacks.step_checkpoint.every_n_train_steps=1", "callbacks.model_checkpoint.monitor=step",
               "callbacks.model_checkpoint.mode=min",
               f"hydra.run.dir={out}")
    assert torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)[
        "global_step"] == steps
    assert json.loads((out / "metrics.json").read_text())["global_step"] == steps
    assert [p.name for p in (out / "checkpoints").glob("best-*")] == ["best-epoch000-step000002.ckpt"]


def test_step_checkpoint_resumes_the_state_of_a_plain_model_checkpoint() -> None:
    """Runs checkpointed before the step checkpoint had its own class keep its callback state on resume."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    from arma.training.callbacks import StepCheckpoint

    kwargs = {"every_n_train_steps": 25, "save_top_k": 0, "save_last": True}
    assert StepCheckpoint(**kwargs).state_key == ModelCheckpoint(**kwargs).state_key
    assert StepCheckpoint(**kwargs).state_key != ModelCheckpoint(every_n_train_steps=10).state_key


def _drop_rows_from(path: Path, step: int) -> None:
    """Keep only the rows of a metrics CSV before ``step``."""
    import csv

    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, [r for r in reader if int(r["step"]) < step]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def _logged(run: Path) -> list[tuple[str, str, str]]:
    """(step, key, value) of every non-empty field of a run's metrics CSV but the clock's and the throughput
    counters' (``train/agent_frames*`` count what this process trained, since its start)."""
    import csv

    with (run / "csv" / "metrics.csv").open(newline="") as f:
        return sorted((r["step"], k, v) for r in csv.DictReader(f) for k, v in r.items()
                      if v and k != "step" and not k.startswith("time/") and "seconds" not in k
                      and not k.startswith("train/agent_frames"))


def test_sweep_runs_one_job_per_value(sumo_tiny_root: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    run_script("train.py", "-m", "--config-dir", "sweeps", "+sweep=foundation_lr", "experiment=tiny",
               f"paths.data_dir={sumo_tiny_root}", f"hydra.sweep.dir={sweep}", "trainer.limit_train_batches=1",
               "trainer.limit_val_batches=1", "loader.limit_scenes.val=2")
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert [p.name for p in jobs] == ["0", "1", "2"]
    assert all(json.loads((p / "metrics.json").read_text())["global_step"] == 1 for p in jobs)
    lrs = {float(OmegaConf.load(p / "config_resolved.yaml").stage.optimizer.lr) for p in jobs}
    assert lrs == {3e-3, 1e-2, 3e-2}
    used = {torch.load(p / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
            ["optimizer_states"][0]["param_groups"][0]["lr"] for p in jobs}
    assert used == lrs  # each job's optimizer really ran with its value


def test_limited_splits_spread_evenly(sumo_tiny_root: Path) -> None:
    """loader.limit_scenes keeps scenes spread over the split (every network), not its first ones."""
    from arma.training.dataset import CacheDataset, spread

    assert spread(10, 4) == [0, 2, 5, 7] and spread(3, None) == [0, 1, 2] and spread(3, 5) == [0, 1, 2]
    cache = next((sumo_tiny_root / "sumo_tiny" / "val").glob("cache-*"))
    full, limited = CacheDataset(cache), CacheDataset(cache, limit=4)
    assert limited.files == [full.files[i] for i in (0, 2, 5, 7)]


def test_training_reads_the_shards_the_data_config_plans(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    import logging

    import numpy as np

    from arma.data.split import ShardWriter
    from arma.training.datamodule import ArmaDataModule
    from arma.training.dataset import CacheDataset

    cache = tmp_path / "cache"
    for shard in range(3):
        writer = ShardWriter(cache / f"shard-{shard:05d}")
        for i in range(2):
            writer.write_arrays(f"s{shard}-{i}", {"agent_type": np.zeros(3 + shard, dtype=np.int64)})
        writer.commit({"samples": 2})
    assert {f.parent.name for f in CacheDataset(cache, shards=2).files} == {"shard-00000", "shard-00001"}
    assert len(CacheDataset(cache).files) == 6
    lengths = {}
    with caplog.at_level(logging.WARNING, logger="arma.training.datamodule"):
        for planned in (2, 4):
            module = ArmaDataModule({"train": cache}, batch_size=2, num_workers=0, seed=0, shards={"train": planned})
            module.setup("fit")
            lengths[planned] = len(module.datasets["train"])
    assert lengths == {2: 4, 4: 6}
    assert caplog.text.count("of the") == 1 and "3 of the 4 shards that data.splits.train plans" in caplog.text


def test_a_run_reads_the_test_split_only_when_it_tests() -> None:
    from arma.training.datamodule import used_splits

    cfg = OmegaConf.create({"data": {"splits": {"train": {}, "val": {}, "test": {}}}, "test": False})
    assert used_splits(cfg) == ["train", "val"]
    cfg.test = True
    assert used_splits(cfg) == ["train", "val", "test"]
    del cfg.data.splits["test"]
    assert used_splits(cfg) == ["train", "val"]


def test_the_csv_logger_of_a_resumed_run_keeps_the_rows_up_to_its_step(tmp_path: Path) -> None:
    import warnings

    from arma.training.loggers import CSVLogger

    (tmp_path / "csv").mkdir()
    (tmp_path / "csv" / "metrics.csv").write_text("step,train/loss,val/loss\n1,2.0,\n5,1.0,1.5\n9,0.5,\n")
    logger = CSVLogger(str(tmp_path), name="csv", version="", flush_logs_every_n_steps=1)
    logger.keep_until(5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        logger.log_metrics({"train/loss": 0.9}, step=6)
    assert not [w for w in caught if "will be deleted" in str(w.message)]  # they are kept
    text = (tmp_path / "csv" / "metrics.csv").read_text().splitlines()
    assert text == ["step,train/loss,val/loss", "1,2.0,", "5,1.0,1.5", "6,0.9,"]  # row 9 came after the checkpoint
