"""The fast path (``speed.compile``): compiled rotary kernels agree with the eager reference, and fall back to it."""

from __future__ import annotations

import warnings

import pytest
import torch
from test_model import SIZES, all_outputs, meta_labels, models, se2, tiny_cfg

from arma.models import FoundationModel, rope
from arma.models.fast import SpeedConfigError, compiled_kernels, configure_speed, use_compiled_kernels
from arma.models.random_batch import random_batch
from arma.models.rope import rotary_pair_scores, rotate, rotation

COMPILED_ATOL = 2e-5  # float32 logits, compiled vs eager (seen ~1e-6: the fused loop sums in another order)
BF16_TOLERANCE = 0.02  # bf16-mixed logits vs float32, as a share of the largest logit (seen 0.007 on the tiny model)


def test_pair_scores_equal_the_rotated_key_dot_product() -> None:
    """(q1 k1 + q2 k2) cos α + (q2 k1 - q1 k2) sin α is q · rot(α) k, pair by pair."""
    g = torch.Generator().manual_seed(0)
    q, k = torch.randn(3, 2, 4, 8, generator=g, dtype=torch.float64), torch.randn(3, 2, 5, 8, generator=g,
                                                                                     dtype=torch.float64)
    angle = torch.randn(3, 1, 4, 5, 4, generator=g, dtype=torch.float64) * 3  # [B, 1, Q, K, d/2]
    rotated = rotate(k[..., None, :, :], *rotation(angle))  # [3, 2, 4, 5, 8]
    explicit = (rotated * q[..., :, None, :]).sum(-1)
    keys_last = angle.transpose(-1, -2)  # the kernel's layout [B, 1, Q, d/2, K]
    scores = rotary_pair_scores(q, k.transpose(-1, -2), keys_last.cos(), keys_last.sin())
    torch.testing.assert_close(scores, explicit, atol=1e-12, rtol=0)


def test_pair_angles_are_the_position_angles_of_the_relative_pose() -> None:
    """The factored pair geometry (query terms and frequencies outside the pair loop, keys last) gives the angles
    of each key's pose in each query's frame, as :func:`rope.relative_pose` defines it."""
    g = torch.Generator().manual_seed(1)
    query, key = (torch.randn(2, n, 3, generator=g, dtype=torch.float64) * 30 for n in (4, 6))
    cos, sin = rope.pair_rotation(query, key, 16, 100.0)  # [2, 1, 4, 8, 6]
    angle = rope.position_angles(rope.relative_pose(query, key)[..., :2], 16, 100.0)  # [2, 4, 6, 8]
    expected = angle.transpose(-1, -2)[:, None]
    torch.testing.assert_close(cos, expected.cos(), atol=1e-12, rtol=0)
    torch.testing.assert_close(sin, expected.sin(), atol=1e-12, rtol=0)


def test_compiled_logits_and_gradients_match_the_reference() -> None:
    """float32 logits and gradients with the nearest-map-token reads (the default; the float64 test below
    covers reading the whole map)."""
    cfg = tiny_cfg(map_neighbors=4)
    batch = random_batch(SIZES, seed=3)
    torch.manual_seed(0)
    model = FoundationModel(cfg)

    def logits_and_grads() -> tuple[torch.Tensor, list[torch.Tensor]]:
        model.zero_grad()
        logits = model(batch)
        logits[batch.agent_keys()].square().mean().backward()
        return logits.detach(), [p.grad.clone() for p in model.parameters() if p.grad is not None]

    ref, ref_grads = logits_and_grads()
    with compiled_kernels() as active:
        assert active and rope.KERNELS["pair_scores"] is not rotary_pair_scores
        fast, fast_grads = logits_and_grads()
    assert rope.KERNELS["pair_scores"] is rotary_pair_scores  # restored
    keys = batch.agent_keys()
    torch.testing.assert_close(fast[keys], ref[keys], atol=COMPILED_ATOL, rtol=0)
    assert len(fast_grads) == len(ref_grads)
    for a, b in zip(fast_grads, ref_grads, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-3)


def test_compiled_outputs_of_every_module_match_float64() -> None:
    """Foundation, injected and meta-action logits through the compiled kernels, float64 (to 1e-10), every
    agent-frame reading the whole map."""
    cfg = tiny_cfg(map_neighbors=0)
    batch = random_batch(SIZES, seed=3).cast(torch.float64)
    nets, meta = models(cfg), meta_labels(batch, cfg.d_c)
    ref = all_outputs(*nets, batch, meta)
    with compiled_kernels():
        fast = all_outputs(*nets, batch, meta)
    keys = batch.agent_keys()
    for name in ref:
        torch.testing.assert_close(fast[name][keys], ref[name][keys], atol=1e-10, rtol=0, msg=name)


@pytest.mark.parametrize("neighbors", [0, 4])
def test_bf16_mixed_logits_stay_near_float32_and_invariant(neighbors: int) -> None:
    """``trainer.precision=bf16-mixed`` (CPU autocast) with the compiled kernels: logits within BF16_TOLERANCE of
    the float32 reference's largest logit, and SE(2)-invariant to the same tolerance."""
    cfg = tiny_cfg(map_neighbors=neighbors)
    batch = random_batch(SIZES, seed=3)
    torch.manual_seed(0)
    model = FoundationModel(cfg).eval()
    keys = batch.agent_keys()
    with torch.no_grad():
        ref = model(batch)[keys]
        with compiled_kernels() as active, torch.autocast("cpu", dtype=torch.bfloat16):
            assert active, "the compiled kernels fell back to the reference"  # entered under no_grad
            fast = model(batch)[keys]
            moved = model(se2(batch, angle=-0.7, shift=(-40.0, 95.0)))[keys]
    assert fast.dtype == torch.bfloat16  # the head ran in bf16
    bound = BF16_TOLERANCE * float(ref.abs().max())
    assert float((fast.float() - ref).abs().max()) <= bound
    assert float((moved.float() - fast.float()).abs().max()) <= bound
    assert float((fast.float() - ref).abs().max()) > 0  # bf16 did run: it rounds


def _no_compiler(fn: object) -> object:
    def compiled(*args: object) -> object:
        raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found")  # what inductor raises then

    return compiled


def _off_by_a_percent(fn: object) -> object:
    return lambda *args: fn(*args) * 1.01  # type: ignore[operator]


@pytest.mark.parametrize(("compiler", "why"), [(_no_compiler, "InvalidCxxCompiler"),
                                               (_off_by_a_percent, "differs from the reference")])
def test_a_machine_that_cannot_compile_runs_the_reference_with_one_warning(monkeypatch: pytest.MonkeyPatch,
                                                                          compiler: object, why: str) -> None:
    """(Patching inductor's compiler path instead would poison its cached compiler check for the session.)"""
    from arma.models import fast

    monkeypatch.setattr(fast, "_compiled", compiler)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with compiled_kernels() as active:
            assert not active
            assert rope.KERNELS["pair_scores"] is rotary_pair_scores
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(messages) == 1 and "speed.compile" in messages[0] and why in messages[0]


def test_speed_config_errors_name_the_key() -> None:
    with pytest.raises(SpeedConfigError, match=r"^speed\.compile='yes'"):
        configure_speed({"compile": "yes"})
    with pytest.raises(SpeedConfigError, match=r"^speed\.fused: unknown key"):
        configure_speed({"fused": True})
    assert not use_compiled_kernels(False) and rope.KERNELS["pair_scores"] is rotary_pair_scores


def test_bf16_on_a_cpu_without_it_runs_fp32_with_one_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    from arma.models import fast

    monkeypatch.setattr(fast, "cpu_has_bf16", lambda: False)
    with pytest.warns(RuntimeWarning, match=r"trainer\.precision=bf16-mixed: this CPU has no native bf16"):
        assert fast.checked_precision("bf16-mixed", "cpu") == "32-true"
    assert fast.checked_precision("bf16-mixed", "gpu") == "bf16-mixed"  # GPUs decide for themselves
    monkeypatch.setattr(fast, "cpu_has_bf16", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fast.checked_precision("bf16-mixed", "cpu") == "bf16-mixed"
        assert fast.checked_precision("32-true", "cpu") == "32-true"
