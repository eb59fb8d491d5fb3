"""The meta stages in-process on real cached SUMO samples: teacher forcing, privacy and causality of meta-actions,
the frozen foundation, the data order of staged vs joint runs, and one rollout call for every model kind."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import random_injector
from hydra import compose, initialize_config_dir
from pytorch_optimizer import Adan

from arma.labels.meta_action import MetaAction
from arma.models.checkpoint import TrainedNetworks
from arma.models.config import ModelConfig
from arma.models.regression import RegressionModel
from arma.preprocess.cache import cache_dir
from arma.rollout import RolloutConfig, ctra_step_fn
from arma.rollout.buffers import simulated_agents
from arma.rollout.plan import build_plan, parse_injections
from arma.rollout.policy import Policy
from arma.training.callbacks import weights_digest
from arma.training.collate import TrainBatch, collate_samples
from arma.training.dataset import CacheDataset, env_file
from arma.training.env_cache import build_env_cache, env_digest, env_folder
from arma.training.metrics import masked_cross_entropy
from arma.training.run import build_datamodule
from arma.training.stages.meta import (
    CONTROL_WINDOW,
    LongIntervalStage,
    MetaStage,
    advance_onsets,
    contrast_loss,
    near_maneuver_onsets,
    replaced_meta_actions,
    weighted_cross_entropy,
)

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(d_model=16, num_heads=2, num_env_layers=1, num_time_layers=2, num_meta_layers=1, d_a=825,
            map_points=10, dropout=0.0, env_frame_chunk=0)


def _cfg(*overrides: str, data_dir: Path):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("train", overrides=["experiment=tiny", f"paths.data_dir={data_dir}", *overrides],
                       return_hydra_config=True)


@pytest.fixture(scope="module")
def batch(sumo_tiny_root: Path) -> TrainBatch:
    cfg = _cfg(data_dir=sumo_tiny_root)
    data = CacheDataset(cache_dir(sumo_tiny_root / "sumo_tiny" / "val", cfg))
    return collate_samples([data[0], data[1]])


def _stage(cls: type = MetaStage, seed: int = 0, **model: object) -> MetaStage:
    torch.manual_seed(seed)
    stage = cls(model={**TINY, **model}, optimizer=lambda params: Adan(params, lr=1e-2))
    with torch.no_grad():
        stage.injector.tables = random_injector(stage.cfg).tables
    return stage.eval()


def _outputs(stage: MetaStage, batch: TrainBatch) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad():
        out = stage.compute(batch)
    return out.token_logits, out.meta_logits


def _with_meta(batch: TrainBatch, meta: torch.Tensor) -> TrainBatch:
    return dataclasses.replace(batch, meta_action=meta)


def test_meta_actions_are_private(batch: TrainBatch) -> None:
    """Changing agent j's meta-actions changes agent j's token and meta logits, no other agent's (§4.2)."""
    stage = _stage()
    tokens, meta = _outputs(stage, batch)
    j = 2
    changed = batch.meta_action.clone()
    changed[:, j] = torch.where(changed[:, j] >= 0, (changed[:, j] + 3) % 8, changed[:, j])
    tokens2, meta2 = _outputs(stage, _with_meta(batch, changed))
    others = torch.ones(batch.meta_action.shape[1], dtype=torch.bool)
    others[j] = False
    assert torch.equal(tokens2[:, others], tokens[:, others]) and torch.equal(meta2[:, others], meta[:, others])
    assert (tokens2[:, j] - tokens[:, j]).abs().max() > 1e-3 and (meta2[:, j] - meta[:, j]).abs().max() > 1e-3


@pytest.mark.parametrize("t", [10, 40])
def test_future_meta_actions_do_not_reach_the_past(batch: TrainBatch, t: int) -> None:
    """C at frames > t leaves token logits at <= t and meta logits at <= t + 1 (the shift) unchanged."""
    stage = _stage()
    tokens, meta = _outputs(stage, batch)
    changed = batch.meta_action.clone()
    changed[:, :, t + 1:] = torch.where(changed[:, :, t + 1:] >= 0, (changed[:, :, t + 1:] + 1) % 8, 1)
    tokens2, meta2 = _outputs(stage, _with_meta(batch, changed))
    torch.testing.assert_close(tokens2[:, :, :t + 1], tokens[:, :, :t + 1], atol=1e-6, rtol=0)
    torch.testing.assert_close(meta2[:, :, :t + 2], meta[:, :, :t + 2], atol=1e-6, rtol=0)
    assert (tokens2[:, :, t + 1] - tokens[:, :, t + 1]).abs().max() > 1e-3  # C_{t+1} is injected at t + 1
    assert (meta2[:, :, t + 2] - meta[:, :, t + 2]).abs().max() > 1e-3  # and read by the predictor at t + 2


def test_hist_ma_false_ignores_the_meta_action_history(batch: TrainBatch) -> None:
    stage = _stage(hist_ma=False)
    assert stage.predictor.embed is None
    _, meta = _outputs(stage, batch)
    _, meta2 = _outputs(stage, _with_meta(batch, (batch.meta_action + 1).clamp(max=7)))
    assert torch.equal(meta, meta2)


def test_frozen_foundation_stays_in_eval_mode_and_out_of_the_optimizer(batch: TrainBatch) -> None:
    torch.manual_seed(0)
    stage = MetaStage(model={**TINY, "dropout": 0.5}, optimizer=lambda params: Adan(params, lr=1e-2),
                      freeze=["foundation"])
    stage.train()
    assert not any(m.training for m in stage.foundation.modules())
    assert stage.predictor.training and stage.injector.training
    opt = stage.configure_optimizers()
    optimized = {id(p) for group in opt.param_groups for p in group["params"]}
    assert optimized == {id(p) for p in [*stage.predictor.parameters(), *stage.injector.parameters()]}
    assert stage.env_frozen
    with pytest.raises(ValueError, match="stage.freeze"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), freeze=["fundation"])


def test_temporal_layers_train_on_a_frozen_environment_encoder(batch: TrainBatch) -> None:
    """Freezing only the environment encoder: it stays in eval mode and T_env needs no autograd (the T_env cache
    applies), the temporal layers and head are optimised, and the cache digest ignores them."""
    env = ["foundation.agent_encoder", "foundation.map_encoder", "foundation.fusion"]
    stage = MetaStage(model={**TINY, "dropout": 0.5}, optimizer=lambda params: Adan(params, lr=1e-2), freeze=env)
    stage.train()
    assert stage.env_frozen and not any(m.training for e in stage.foundation.env_modules() for m in e.modules())
    assert stage.foundation.history.training
    optimized = {id(p) for group in stage.configure_optimizers().param_groups for p in group["params"]}
    assert {id(p) for p in stage.foundation.history.parameters()} <= optimized
    assert not {id(p) for e in stage.foundation.env_modules() for p in e.parameters()} & optimized
    env_before, all_before = env_digest(stage.foundation), weights_digest(stage.foundation)
    with torch.no_grad():
        next(stage.foundation.history.parameters()).add_(1.0)  # what a step of this run changes
    assert env_digest(stage.foundation) == env_before
    assert weights_digest(stage.foundation) != all_before


def test_onset_weight_weighs_the_frames_around_maneuver_starts(batch: TrainBatch) -> None:
    """stage.onset_weight: the fitted action loss is Σ w·CE / Σ w with w > 1 near maneuver starts; the logged
    action_loss stays the plain CE; 1 is the paper's loss."""
    logits = torch.tensor([[2.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    target = torch.tensor([0, 0, -1])
    ce = torch.nn.functional.cross_entropy(logits[:2], target[:2], reduction="none")
    weighted = weighted_cross_entropy(logits, target, torch.tensor([1.0, 3.0, 100.0]))
    assert float(weighted) == pytest.approx(float((ce[0] + 3 * ce[1]) / 4))
    plain, _ = masked_cross_entropy(logits, target)
    assert float(weighted_cross_entropy(logits, target, torch.ones(3))) == pytest.approx(float(plain))
    near = near_maneuver_onsets(torch.where(batch.inputs.agent_mask[..., None], batch.meta_action, -1),
                                CONTROL_WINDOW)
    assert near.any() and not near.all()  # the tiny scenes have maneuver starts, and frames away from them
    outs = {}
    for w in (1.0, 5.0):
        torch.manual_seed(0)
        stage = MetaStage(model=TINY, optimizer=lambda params: Adan(params), onset_weight=w).eval()
        with torch.no_grad():
            outs[w] = stage.compute(batch).losses
    assert float(outs[5.0]["action_loss"]) == pytest.approx(float(outs[1.0]["action_loss"]))
    assert float(outs[1.0]["loss"]) == pytest.approx(float(outs[1.0]["meta_loss"] + outs[1.0]["action_loss"]))
    assert abs(float(outs[5.0]["loss"] - outs[1.0]["loss"])) > 1e-4
    with pytest.raises(ValueError, match=r"stage\.onset_weight=0\.5"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), onset_weight=0.5)


def test_untrained_injector_leaves_the_foundation_as_it_is(batch: TrainBatch) -> None:
    """Zero-initialised injection tables: a staged model starts out exactly as its foundation."""
    torch.manual_seed(0)
    stage = MetaStage(model=TINY, optimizer=lambda params: Adan(params)).eval()
    tokens, _ = _outputs(stage, batch)
    with torch.no_grad():
        plain = stage.foundation(batch.inputs)
    assert torch.equal(tokens, plain)


def test_long_interval_predicts_once_from_the_history(batch: TrainBatch) -> None:
    stage = _stage(LongIntervalStage, hist_ma=False)
    with torch.no_grad():
        out = stage.compute(batch)
    assert out.meta_logits.shape == (*batch.long_label.shape, 8) and out.meta_target.shape == batch.long_label.shape
    state = batch.inputs.agent_state.clone()
    state[:, :, batch.current_index + 1:, :2] += 5.0  # the future must not reach the interval prediction
    moved = dataclasses.replace(batch, inputs=dataclasses.replace(batch.inputs, agent_state=state))
    with torch.no_grad():
        out2 = stage.compute(moved)
    torch.testing.assert_close(out2.meta_logits, out.meta_logits, atol=1e-6, rtol=0)


def test_staged_and_joint_runs_read_the_same_data_order(sumo_tiny_root: Path) -> None:
    orders = {}
    for stage in ("meta", "joint"):
        dm = build_datamodule(_cfg(f"stage={stage}", "loader.batch_size=3", data_dir=sumo_tiny_root))
        dm.setup("fit")
        loader = dm.train_dataloader()
        epochs = []
        for epoch in (0, 1, 2):
            loader.sampler.set_epoch(epoch)
            epochs.append([sid for b in loader for sid in b.scenario_id])
        orders[stage] = epochs
    assert orders["meta"] == orders["joint"]
    first = orders["meta"][0]
    assert all(sorted(order) == sorted(first) for order in orders["meta"])  # every epoch reads every scene once
    assert len({tuple(order) for order in orders["meta"]}) > 1  # in an order that changes with the epoch


def test_one_policy_runs_every_model_kind_under_an_injection(batch: TrainBatch) -> None:
    """AR + frame-level, AR + long-interval and regression follow the injection; the foundation refuses one."""
    vocab_step = ctra_step_fn(_vocab(), dt=0.1)
    cfg = RolloutConfig(num_rollouts=2, num_steps=80, current_index=batch.current_index)
    inject = parse_injections([{"agent": "ego", "frame": 10, "action": "turn_left", "frames": 80}])
    kinds = {"meta": _stage(), "long_interval": _stage(LongIntervalStage, hist_ma=False)}
    for name, stage in kinds.items():
        nets = TrainedNetworks(path=Path(name), stage=name, cfg=stage.cfg, foundation=stage.foundation,
                               predictor=stage.predictor, injector=stage.injector)
        policy = Policy(nets, vocab_step, cfg)
        out = policy.run(batch.inputs, _plan(batch, policy.horizon, inject), torch.Generator().manual_seed(0))
        ego = out.meta_actions[torch.arange(2), :, batch.ego_index]  # [B, R, S]
        assert (ego == 4).all() and out.states.shape[3] == 91
    reg = RegressionModel(ModelConfig(**{**TINY, "kind": "regression", "future_frames": 80}))
    nets = TrainedNetworks(path=Path("r"), stage="regression", cfg=reg.cfg, regression=reg.eval())
    policy = Policy(nets, vocab_step, cfg)
    plan = _plan(batch, policy.horizon, inject, others="sampled")
    out = policy.run(batch.inputs, plan, torch.Generator().manual_seed(0))
    ego = out.meta_actions[torch.arange(2), :, batch.ego_index]
    assert (ego == 4).all() and out.states.shape == (2, 2, *batch.inputs.agent_state.shape[1:])
    others = out.meta_actions[:, :, 1:][batch.agent_sim[:, None, 1:].expand(-1, 2, -1)]  # simulated non-egos
    assert (others >= 0).all()  # sampled commands for the others, never the SAMPLE_COMMAND marker
    found = TrainedNetworks(path=Path("f"), stage="foundation", cfg=kinds["meta"].cfg,
                            foundation=kinds["meta"].foundation)
    with pytest.raises(ValueError, match="takes no meta-actions"):
        Policy(found, vocab_step, cfg).run(batch.inputs, _plan(batch, "frame", inject), None)


def _plan(batch: TrainBatch, horizon: str, inject: list, others: str = "foundation"):
    agent_id = torch.arange(batch.meta_action.shape[1]).expand(batch.batch_size, -1)
    return build_plan(batch.meta_action, batch.long_label, simulated_agents(batch.inputs, batch.current_index),
                      batch.ego_index, agent_id,
                      batch.current_index, 80, horizon, ego="sampled", others=others, injections=inject)


def _vocab():
    from arma.kinematics import ActionVocab, tokens_config

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train")
    return ActionVocab.from_config(tokens_config(cfg.tokens).vocab)


def test_plan_errors_name_the_key(batch: TrainBatch) -> None:
    with pytest.raises(ValueError, match=r"inject\[0\]\.action='left_turn'"):
        parse_injections([{"agent": "ego", "frame": 10, "action": "left_turn", "frames": 5}])
    with pytest.raises(ValueError, match=r"inject\[0\]: unknown key 'frame_count'"):
        parse_injections([{"agent": "ego", "frame": 10, "action": "keep_lane", "frame_count": 5}])
    late = parse_injections([{"agent": "ego", "frame": 95, "action": "keep_lane", "frames": 5}])
    with pytest.raises(ValueError, match=r"inject\[0\]\.frame=95"):
        _plan(batch, "frame", late)
    ghost = batch.agent_sim.clone()
    ghost[:, 3] = False
    nobody = parse_injections([{"agent": 3, "frame": 10, "action": "keep_lane", "frames": 5}])
    with pytest.raises(ValueError, match=r"inject\[0\]\.agent=3 is not a simulated agent.*simulated rows: 0 "):
        build_plan(batch.meta_action, batch.long_label, ghost, batch.ego_index, torch.zeros_like(ghost).long(), 10,
                   80, "frame", injections=nobody)


def test_stage_values_fail_naming_the_key() -> None:
    with pytest.raises(ValueError, match=r"stage\.action_loss_weight='abc'"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), action_loss_weight="abc")
    with pytest.raises(ValueError, match=r"stage\.scheduler_interval='batch'"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), scheduler_interval="batch")
    with pytest.raises(ValueError, match=r"model\.kind='regression'"):
        MetaStage(model={**TINY, "kind": "regression"}, optimizer=lambda params: Adan(params))


def test_contrast_loss_rewards_tokens_likelier_under_the_meta_action(batch: TrainBatch) -> None:
    """contrast_loss is softplus(CE_true - CE_keep) over the chosen frames; stage.contrast_weight adds it in
    training only, on the frames after a maneuver's start: with zero tables (the model reads nothing of C) it is
    log 2, with tables that read C it is not."""
    logits = torch.tensor([[3.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    plain = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 9.0]])
    target = torch.tensor([0, 0, 0])
    frames = torch.tensor([True, True, False])
    ce = torch.nn.functional.cross_entropy(logits, target, reduction="none")
    ce_plain = torch.nn.functional.cross_entropy(plain, target, reduction="none")
    expected = torch.nn.functional.softplus(ce[:2] - ce_plain[:2]).mean()
    assert float(contrast_loss(logits, plain, target, frames)) == pytest.approx(float(expected))
    assert float(contrast_loss(logits, plain, target, torch.zeros(3, dtype=bool))) == 0.0
    losses = {}
    for name, w, tables in (("blind", 2.0, False), ("off", 0.0, True), ("on", 2.0, True)):
        torch.manual_seed(0)
        stage = MetaStage(model=TINY, optimizer=lambda params: Adan(params), contrast_weight=w)
        if tables:
            with torch.no_grad():
                stage.injector.tables = random_injector(stage.cfg).tables
        with torch.no_grad():
            losses[name] = stage.train().compute(batch).losses
            assert "contrast_loss" not in stage.eval().compute(batch).losses  # training only
    assert float(losses["blind"]["contrast_loss"]) == pytest.approx(float(np.log(2.0)), rel=1e-5)
    assert "contrast_loss" not in losses["off"]
    on = losses["on"]
    assert abs(float(on["contrast_loss"]) - float(np.log(2.0))) > 1e-3
    assert float(on["loss"]) == pytest.approx(float(on["meta_loss"] + on["action_loss"] + 2.0 * on["contrast_loss"]),
                                              rel=1e-5)
    with pytest.raises(ValueError, match=r"stage\.contrast_weight=-1"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), contrast_weight=-1)


def test_control_signal_of_the_teacher_forced_injection(batch: TrainBatch) -> None:
    """Zero injection tables read nothing of C_t: every gain is 0; random tables do, and the keep-lane CE is then
    the CE of the same batch with keep lane injected everywhere."""
    torch.manual_seed(0)
    blind = MetaStage(model=TINY, optimizer=lambda params: Adan(params)).eval()
    with torch.no_grad():
        extras = blind.eval_extras(batch, blind.compute(batch))
    assert {"control/ce_true", "control/gain_keep_lane", "control/gain_shuffled"} <= set(extras)
    assert all(abs(float(v)) < 1e-6 for k, (v, _) in extras.items() if "gain" in k)
    stage = _stage()
    with torch.no_grad():
        out = stage.compute(batch)
        extras = stage.eval_extras(batch, out)
        keep = stage.compute(_with_meta(batch, replaced_meta_actions(batch.meta_action)["keep_lane"]))
    assert float(extras["control/ce_true"][0]) == pytest.approx(float(out.losses["action_loss"]), rel=1e-5)
    assert float(extras["control/ce_keep_lane"][0]) == pytest.approx(float(keep.losses["action_loss"]), rel=1e-5)
    assert abs(float(extras["control/gain_keep_lane"][0])) > 1e-3
    assert extras["control/ce_true"][1] == int((out.token_target >= 0).sum())


def test_maneuver_onsets_and_replaced_meta_actions() -> None:
    kl, llc, st = int(MetaAction.KEEP_LANE), int(MetaAction.LEFT_LANE_CHANGE), int(MetaAction.STATIONARY)
    meta = torch.tensor([[[st] * 4 + [kl] * 4 + [llc] * 6 + [kl] * 6, [-1] * 3 + [kl] * 17]])  # [1, 2, 20]
    near = near_maneuver_onsets(meta, 2)
    assert near[0, 0].nonzero().flatten().tolist() == [6, 7, 8, 9, 10]  # the lane change starts at frame 8
    assert not near[0, 1].any()  # stationary -> keep lane is no maneuver
    replaced = replaced_meta_actions(meta)
    assert replaced["keep_lane"][0, 0].tolist() == [kl] * 20 and replaced["keep_lane"][0, 1, :3].tolist() == [-1] * 3
    assert replaced["shuffled"][0, 0].tolist() == [kl] * 3 + [kl] * 17  # the other agent's, keep lane where none
    assert replaced["shuffled"][0, 1].tolist() == [-1] * 3 + meta[0, 0, 3:].tolist()


def test_onset_advance_labels_maneuvers_before_their_motion() -> None:
    """Each agent's maneuvers start up to K frames earlier, over the keep-lane frames right before them only
    (stationary frames and an earlier maneuver stay); every advance 0 .. K occurs; the rest is unchanged."""
    kl, llc, tl, st = (int(a) for a in (MetaAction.KEEP_LANE, MetaAction.LEFT_LANE_CHANGE, MetaAction.TURN_LEFT,
                                        MetaAction.STATIONARY))
    rows = [[kl] * 6 + [llc] * 4 + [kl] * 2, [st] * 4 + [kl] + [tl] * 3 + [llc] * 2 + [kl] * 2, [-1] * 2 + [kl] * 10]
    meta = torch.tensor([rows] * 64)  # [64, 3, 12]: 64 draws of the same agents
    out = advance_onsets(meta, 3, torch.Generator().manual_seed(0))
    changed = out != meta
    assert not changed[:, 2].any()  # no maneuver, nothing moves
    first = out[:, 0].eq(llc).int().argmax(-1)  # where agent 0's lane change now starts
    assert set(first.tolist()) == {3, 4, 5, 6} and torch.equal(out[:, 0, 6:], meta[:, 0, 6:])
    assert all(out[b, 0, int(f):6].eq(llc).all() for b, f in enumerate(first))  # one block up to the start
    assert changed[:, 1].sum(-1).max() == 1 and changed[:, 1, :4].sum() == 0  # 1 keep-lane frame, then stationary
    assert out[:, 1, 4].eq(tl).any() and torch.equal(out[:, 1, 5:], meta[:, 1, 5:])  # LC after the turn stays
    stage = MetaStage(model=TINY, optimizer=lambda params: Adan(params), onset_advance=5)
    batch_like = torch.tensor([rows])
    assert stage.onset_advance == 5 and torch.equal(advance_onsets(batch_like, 0), batch_like)
    with pytest.raises(ValueError, match=r"stage\.onset_advance=-1"):
        MetaStage(model=TINY, optimizer=lambda params: Adan(params), onset_advance=-1)


def test_env_cache_holds_the_frozen_foundations_encoding(sumo_tiny_root: Path, tmp_path: Path) -> None:
    """Each sample's cached T_env is its encoding alone (padding in the build batch changes nothing); a second
    build writes nothing; another foundation gets another folder."""
    cfg = _cfg(data_dir=sumo_tiny_root)
    data = CacheDataset(cache_dir(sumo_tiny_root / "sumo_tiny" / "val", cfg))
    data.cache = tmp_path  # build into a scratch folder, not the session's cache
    stage = _stage()
    foundation = stage.foundation.eval()
    folder = env_folder(data, env_digest(foundation))
    assert build_env_cache(foundation, data, folder) == len(data)
    assert build_env_cache(foundation, data, folder) == 0
    with torch.no_grad():
        for i in (0, len(data) - 1):
            alone = foundation.encode_env(collate_samples([data.load(i)]).inputs)[0]
            cached = np.load(env_file(folder, data.files[i]))
            assert cached.shape == tuple(alone.shape) and np.allclose(cached, alone.numpy(), atol=1e-5)
    data.env_dir = folder
    batch = collate_samples([data[0], data[1]])
    assert batch.env is not None and torch.equal(stage.encode_env(batch), batch.env)
    other = _stage(seed=1).foundation
    assert env_digest(other) != env_digest(foundation)


def test_staged_run_from_the_env_cache_trains_as_without_it(sumo_tiny_root: Path, tiny_checkpoints: dict[str, Path],
                                                             tmp_path: Path) -> None:
    from helpers import run_script

    args = ("experiment=tiny", f"paths.data_dir={sumo_tiny_root}", "stage=meta",
            f"foundation_ckpt={tiny_checkpoints['foundation']}", "trainer.limit_train_batches=1",
            "trainer.limit_val_batches=1", "loader.limit_scenes.val=2")
    plain, cached = tmp_path / "plain", tmp_path / "cached"
    run_script("train.py", *args, f"hydra.run.dir={plain}")
    run_script("train.py", *args, "stage.env_cache=true", f"hydra.run.dir={cached}")
    a, b = (json.loads((run / "metrics.json").read_text())["fit"] for run in (plain, cached))
    assert b["train/loss"] == pytest.approx(a["train/loss"], rel=1e-5)  # the first step: the same weights, T_env
    assert b["val/loss"] > 0 and "val/control/ce_true" in b  # and it validates from the cache
    rolled = tmp_path / "closed_loop"  # its first step trains on its own rollout, not on the cached T_env
    run_script("train.py", *args, "stage.env_cache=true", "stage.closed_loop_every=2", f"hydra.run.dir={rolled}")
    c = json.loads((rolled / "metrics.json").read_text())["fit"]
    assert c["train/loss"] != pytest.approx(a["train/loss"], rel=1e-3) and c["val/loss"] > 0
    train_cache = cache_dir(sumo_tiny_root / "sumo_tiny" / "train", _cfg(data_dir=sumo_tiny_root))
    assert len(list(train_cache.glob("env-*/*.npy"))) == len(CacheDataset(train_cache))
    proc = run_script("train.py", *args, "stage=joint", "stage.env_cache=true", f"hydra.run.dir={tmp_path / 'j'}",
                      check=False)
    assert proc.returncode != 0 and "stage.env_cache=true needs a frozen environment encoder" in proc.stderr
