"""Regression baseline (Eq. 3): shapes, sampling, SE(2) invariance, winner-take-all loss, learning, causality."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from arma.models import ModelBatch, ModelConfig
from arma.models.random_batch import RandomSceneSizes, random_batch
from arma.models.regression import RegressionModel

SIZES = RandomSceneSizes(scenes=2, agents=5, frames=10, polylines=5, points=4, attr_dim=2)
CURRENT = 5  # history frames 0 .. 5, future frames 6 .. 9
CFG = ModelConfig(d_model=16, num_heads=2, num_env_layers=1, num_time_layers=1, d_a=9, map_points=SIZES.points,
                  map_attr_dim=SIZES.attr_dim, future_frames=4, max_frames=SIZES.frames, num_modes=3, dropout=0.0,
                  prev_token=False)
FUTURE = slice(CURRENT + 1, CURRENT + 1 + CFG.future_frames)


def make_model(seed: int = 0) -> RegressionModel:
    torch.manual_seed(seed)
    return RegressionModel(CFG).double().eval()


def make_scene(seed: int = 3) -> tuple[ModelBatch, torch.Tensor]:
    """A float64 batch, every agent valid at the current frame, and commands in -1 .. d_c - 1 ([B, N])."""
    batch = random_batch(SIZES, seed=seed).cast(torch.float64)
    batch.agent_valid[:, :, CURRENT] = True
    command = torch.randint(0, CFG.d_c, batch.agent_mask.shape, generator=torch.Generator().manual_seed(seed))
    command[0, 2] = -1
    return batch, command


def logged(batch: ModelBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """log_state [B, N, T, 5] (x, y, θ, vx, vy) and log_valid [B, N, T] equal to the model inputs."""
    x, y, heading, speed = batch.agent_state.unbind(dim=-1)
    log_state = torch.stack((x, y, heading, speed * heading.cos(), speed * heading.sin()), dim=-1)
    return log_state, batch.agent_valid.clone()


def se2(batch: ModelBatch, angle: float, shift: tuple[float, float]) -> ModelBatch:
    """The whole scene rotated by ``angle`` about the origin, then translated by ``shift`` (as in test_model)."""
    state = torch.cat((move(batch.agent_state[..., :3], angle, shift), batch.agent_state[..., 3:]), dim=-1)
    return dataclasses.replace(batch, agent_state=state, map_pose=move(batch.map_pose, angle, shift))


def move(pose: torch.Tensor, angle: float, shift: tuple[float, float]) -> torch.Tensor:
    """Poses [..., 3] (x, y, θ) rotated by ``angle`` then translated by ``shift``."""
    c, s = math.cos(angle), math.sin(angle)
    x, y, h = pose[..., 0], pose[..., 1], pose[..., 2]
    return torch.stack((c * x - s * y + shift[0], s * x + c * y + shift[1], h + angle), dim=-1)


def wrapped(angle: torch.Tensor) -> torch.Tensor:
    """Angles in (-π, π]."""
    return torch.atan2(angle.sin(), angle.cos())


def test_shapes_and_given_command() -> None:
    model, (batch, command) = make_model(), make_scene()
    b, n = command.shape
    k, f = CFG.num_modes, CFG.future_frames
    out = model(batch, command, CURRENT)
    assert out.traj.shape == (b, n, k, f, 3)
    assert out.mode_logits.shape == (b, n, k) and out.command_logits.shape == (b, n, CFG.d_c)
    assert all(torch.isfinite(x).all() for x in (out.traj, out.mode_logits, out.command_logits))
    states, used = model.sample(batch, command, 7, CURRENT, torch.Generator().manual_seed(0))
    assert states.shape == (b, 7, n, f, 4) and used.shape == (b, 7, n) and used.dtype == torch.long
    assert torch.equal(used, command[:, None].expand(-1, 7, -1))
    xy = torch.cat((batch.agent_state[:, None, :, CURRENT:CURRENT + 1, :2].expand(-1, 7, -1, -1, -1),
                    states[..., :2]), dim=3)
    speed = (xy[:, :, :, 1:] - xy[:, :, :, :-1]).norm(dim=-1) / CFG.dt
    torch.testing.assert_close(states[..., 3], speed, atol=1e-9, rtol=0)


def test_command_conditions_trajectories_not_its_own_logits() -> None:
    model, (batch, command) = make_model(), make_scene()
    ref, other = model(batch, command, CURRENT), model(batch, (command + 2) % CFG.d_c, CURRENT)
    assert (other.traj - ref.traj).abs().amax(dim=(-1, -2, -3)).min() > 1e-6  # every agent's trajectories move
    assert (other.mode_logits - ref.mode_logits).abs().amax(dim=-1).min() > 1e-6
    torch.testing.assert_close(other.command_logits, ref.command_logits, atol=0, rtol=0)


def test_temperature_zero_is_the_argmax_mode_whatever_the_generator() -> None:
    model, (batch, command) = make_model(), make_scene()
    out = model(batch, command, CURRENT)
    best = out.traj.gather(2, out.mode_logits.argmax(-1)[:, :, None, None, None].expand(-1, -1, 1, 4, 3))[:, :, 0]
    for seed in (0, 1):
        states, _ = model.sample(batch, command, 3, CURRENT, torch.Generator().manual_seed(seed), temperature=0.0)
        torch.testing.assert_close(states[..., :3], best[:, None].expand(-1, 3, -1, -1, -1), atol=1e-12, rtol=0)
    free = [model.sample(batch, None, 3, CURRENT, torch.Generator().manual_seed(s), temperature=0.0) for s in (0, 1)]
    assert torch.equal(free[0][0], free[1][0]) and torch.equal(free[0][1], free[1][1])
    torch.testing.assert_close(free[0][1], out.command_logits.argmax(-1)[:, None].expand(-1, 3, -1), atol=0, rtol=0)


def test_flat_logits_sample_every_mode_and_command() -> None:
    model, (batch, command) = make_model(), make_scene()
    with torch.no_grad():
        for head in (model.mode_head, model.command_head):
            head[-1].weight.zero_()
            head[-1].bias.zero_()
    out = model(batch, command, CURRENT)
    draws = [model.sample(batch, None, 64, CURRENT, torch.Generator().manual_seed(s)) for s in (0, 1)]
    assert not torch.equal(draws[0][0], draws[1][0]) and not torch.equal(draws[0][1], draws[1][1])
    states, commands = draws[0]
    assert set(commands.unique().tolist()) == set(range(CFG.d_c))
    given, _ = model.sample(batch, command, 64, CURRENT, torch.Generator().manual_seed(0))
    picked = (given[..., None, :, :3] - out.traj[:, None]).abs().amax(dim=(-1, -2)).argmin(dim=-1)  # [B, R, N]
    assert set(picked.unique().tolist()) == set(range(CFG.num_modes))


def test_se2_invariance() -> None:
    model, (batch, command) = make_model(), make_scene()
    angle, shift = 2.1, (130.0, -57.0)
    ref, moved = model(batch, command, CURRENT), model(se2(batch, angle, shift), command, CURRENT)
    expected = move(ref.traj, angle, shift)
    torch.testing.assert_close(moved.traj[..., :2], expected[..., :2], atol=1e-6, rtol=0)
    torch.testing.assert_close(wrapped(moved.traj[..., 2] - expected[..., 2]), torch.zeros_like(expected[..., 2]),
                               atol=1e-6, rtol=0)
    torch.testing.assert_close(moved.mode_logits, ref.mode_logits, atol=1e-6, rtol=0)
    torch.testing.assert_close(moved.command_logits, ref.command_logits, atol=1e-6, rtol=0)
    log_state, log_valid = logged(batch)
    moved_log = torch.cat((move(log_state[..., :3], angle, shift), log_state[..., 3:]), dim=-1)
    losses = [model.loss(o, s, log_valid, command, batch.agent_mask, CURRENT) for o, s in
              ((ref, log_state), (moved, moved_log))]
    for name in ("traj", "mode", "command"):
        torch.testing.assert_close(losses[1][name], losses[0][name], atol=1e-6, rtol=0, msg=name)


def test_winner_take_all_picks_the_matching_mode() -> None:
    model, (batch, command) = make_model(), make_scene()
    out = model(batch, command, CURRENT)
    truth = torch.randint(0, CFG.num_modes, command.shape, generator=torch.Generator().manual_seed(4))  # [B, N]
    log_state, log_valid = logged(batch)
    log_valid[:, :, FUTURE] = True
    log_valid[0, 0, FUTURE.start] = False  # an invalid future frame, filled with junk
    picked = out.traj.gather(2, truth[:, :, None, None, None].expand(-1, -1, 1, 4, 3))[:, :, 0]
    log_state[:, :, FUTURE, :3] = picked.detach()
    log_state[0, 0, FUTURE.start, :3] = float("nan")
    loss = model.loss(out, log_state, log_valid, command, batch.agent_mask, CURRENT)
    assert loss["traj"].abs() < 1e-10 and loss["count"] == command.numel()
    expected_mode = torch.nn.functional.cross_entropy(out.mode_logits.flatten(0, 1), truth.flatten())
    torch.testing.assert_close(loss["mode"], expected_mode, atol=1e-12, rtol=0)
    labelled = command >= 0
    expected_command = torch.nn.functional.cross_entropy(out.command_logits[labelled], command[labelled])
    torch.testing.assert_close(loss["command"], expected_command, atol=1e-12, rtol=0)
    log_state[:, :, FUTURE, :2] += 0.5  # off every mode now
    assert model.loss(out, log_state, log_valid, command, batch.agent_mask, CURRENT)["traj"] > 0.1


def test_loss_reaches_every_parameter() -> None:
    model, (batch, command) = make_model(), make_scene()
    log_state, log_valid = logged(batch)
    model.loss(model(batch, command, CURRENT), log_state, log_valid, command, batch.agent_mask,
               CURRENT)["loss"].backward()
    missing = [name for name, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not missing
    assert all(torch.isfinite(p.grad).all() for p in model.parameters())


def test_empty_selection_and_nan_padding_give_finite_losses() -> None:
    model, (batch, command) = make_model(), make_scene()
    batch.agent_valid[0, 1, CURRENT] = False  # absent now: its NaN current pose must not leak
    log_state, log_valid = logged(batch)
    nan_log = log_state.masked_fill(~log_valid[..., None], float("nan"))
    nan_state = batch.agent_state.masked_fill(~batch.agent_valid[..., None], float("nan"))
    nan_batch = dataclasses.replace(batch, agent_state=nan_state)
    ref = model.loss(model(batch, command, CURRENT), log_state, log_valid, command, batch.agent_mask, CURRENT)
    out = model(nan_batch, command, CURRENT)
    assert torch.isfinite(out.traj).all()
    nan = model.loss(out, nan_log, log_valid, command, batch.agent_mask, CURRENT)
    for name in ref:
        torch.testing.assert_close(nan[name], ref[name], atol=1e-12, rtol=0, msg=name)
    nan["loss"].backward(retain_graph=True)
    assert all(torch.isfinite(p.grad).all() for p in model.parameters())
    model.zero_grad()
    empty = model.loss(out, nan_log, torch.zeros_like(log_valid), command, batch.agent_mask, CURRENT)
    assert all(empty[name] == 0 for name in empty)
    empty["loss"].backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())


def test_horizon_past_the_window_counts_as_invalid() -> None:
    model, (batch, command) = make_model(), make_scene()
    log_state, log_valid = logged(batch)
    log_valid[:, :, FUTURE.start] = True  # every agent keeps a valid future frame
    out = model(batch, command, CURRENT)
    cut = FUTURE.stop - 1  # the log ends one frame before the horizon
    short = model.loss(out, log_state[:, :, :cut], log_valid[:, :, :cut], command, batch.agent_mask, CURRENT)
    log_valid[:, :, cut:] = False
    full = model.loss(out, log_state, log_valid, command, batch.agent_mask, CURRENT)
    for name in full:
        torch.testing.assert_close(short[name], full[name], atol=1e-12, rtol=0, msg=name)


def smooth_motion(batch: ModelBatch, yaw_rate: float = 0.3) -> ModelBatch:
    """Each agent driving at its frame-0 speed from its frame-0 pose, turning at ``yaw_rate`` (rad/s)."""
    s = batch.agent_state
    t = torch.arange(s.shape[2], dtype=s.dtype) * CFG.dt  # [T]
    x0, y0, h0, v = (s[:, :, :1, i] for i in range(4))  # [B, N, 1]
    heading = h0 + yaw_rate * t
    xy = (x0 + v * t * h0.cos(), y0 + v * t * h0.sin())  # position along the frame-0 heading
    return dataclasses.replace(batch, agent_state=torch.stack((*xy, heading, v.expand_as(heading)), dim=-1))


def test_overfits_one_batch() -> None:
    torch.manual_seed(0)
    model = RegressionModel(CFG)
    batch, command = make_scene()
    batch = smooth_motion(batch.cast(torch.float32))
    log_state, log_valid = logged(batch)
    command = command.clamp(min=0)
    optim = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(100):
        loss = model.loss(model(batch, command, CURRENT), log_state, log_valid, command, batch.agent_mask, CURRENT)
        optim.zero_grad()
        loss["loss"].backward()
        optim.step()
        losses.append({name: loss[name].item() for name in ("loss", "traj")})
    assert losses[-1]["loss"] < 0.3 * losses[0]["loss"], losses[::10]
    assert losses[-1]["traj"] < 0.1 * losses[0]["traj"], losses[::10]


@pytest.mark.parametrize("current", [0, CURRENT])
def test_future_frames_do_not_reach_the_output(current: int) -> None:
    model, (batch, command) = make_model(), make_scene()
    g = torch.Generator().manual_seed(9)
    future = torch.arange(batch.num_frames) > current
    state = torch.where(future[None, None, :, None],
                        torch.randn(batch.agent_state.shape, generator=g, dtype=torch.float64) * 20, batch.agent_state)
    valid = torch.where(future[None, None, :], ~batch.agent_valid, batch.agent_valid)
    signal = torch.where(future[None, :, None], (batch.map_signal + 1) % 3, batch.map_signal)
    ref = model(batch, command, current)
    out = model(dataclasses.replace(batch, agent_state=state, agent_valid=valid, map_signal=signal), command, current)
    for name in ("traj", "mode_logits", "command_logits"):
        torch.testing.assert_close(getattr(out, name), getattr(ref, name), atol=0, rtol=0, msg=name)
    present = batch.agent_state.clone()
    present[:, :, current, 3] += 3.0  # a different current speed must change the prediction
    assert (model(dataclasses.replace(batch, agent_state=present), command, current).traj - ref.traj).abs().max() > 1e-4

