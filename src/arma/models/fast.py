"""The fast path: the model's elementwise hot spots — the pairwise rotary scores and the pairwise rotary geometry —
compiled by ``torch.compile`` into fused loops (forward and backward), for the whole process (compiling the
per-token rotations too was measured: no gain in rollouts; compiling the attention softmax: no gain either).

The eager functions in :mod:`arma.models.rope` stay the reference; :func:`configure_speed` swaps the compiled forms
in only after they compiled and matched the reference on a probe, and otherwise keeps the reference with one
warning naming the config key. ``speed.compile`` in ``train.yaml`` / ``generate.yaml`` selects it.
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch
from omegaconf import OmegaConf

from arma.models import rope
from arma.utils.errors import UserError

log = logging.getLogger(__name__)
KEY_PREFIX = "speed"
PROBE_TOLERANCE = 1e-4  # max |compiled - reference| on the probe, relative to the reference's largest value


class SpeedConfigError(UserError):
    """An invalid ``speed`` value; the message starts with the offending key."""


@dataclass(frozen=True)
class SpeedConfig:
    """Process-wide implementation choices that change speed, never the model's maths beyond float rounding."""

    compile: bool = False  # torch.compile the rotary kernels (inductor); falls back to eager with a warning

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | Any | None) -> SpeedConfig:
        """From a mapping or DictConfig; unknown keys and non-bool values fail naming ``speed.<key>``."""
        if values is None:
            return cls()
        values = dict(OmegaConf.to_container(values, resolve=True)) if OmegaConf.is_config(values) else dict(values)
        names = {f.name for f in dataclasses.fields(cls)}
        for key, value in values.items():
            if key not in names:
                raise SpeedConfigError(f"{KEY_PREFIX}.{key}: unknown key (known: {sorted(names)})")
            if not isinstance(value, bool):
                raise SpeedConfigError(f"{KEY_PREFIX}.{key}={value!r}: must be true or false")
        return cls(**values)


RECOMPILE_LIMIT = 32  # graphs per kernel: (grad | no grad) × (one query | many) × dtypes, with room to spare


def _compiled(fn: Callable[..., Any]) -> Callable[..., Any]:
    torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, RECOMPILE_LIMIT)
    return torch.compile(fn, dynamic=True, fullgraph=True)


def _probe(kernels: Mapping[str, Callable[..., Any]]) -> None:
    """Run the compiled kernels forward and backward on small inputs and compare them with the reference."""
    g = torch.Generator().manual_seed(0)
    q, k_t = torch.randn(2, 2, 3, 8, generator=g), torch.randn(2, 2, 8, 5, generator=g)  # keys transposed
    angle = torch.randn(2, 1, 3, 4, 5, generator=g)  # [B, 1, Q, d/2, K]
    pose = torch.randn(2, 4, 3, generator=g) * 10
    heading = pose[:, :3, 2]
    freq = rope.frequencies(2, 8, 100.0, pose)
    cases = {"pair_scores": (q, k_t, angle.cos(), angle.sin()),
             "pair_angles": (pose[:, :3, :2], heading.cos(), heading.sin(), pose[..., :2], freq)}
    for name, args in cases.items():
        x = args[0].clone().requires_grad_()
        ref_x = args[0].clone().requires_grad_()
        out, ref = kernels[name](x, *args[1:]), rope.REFERENCE_KERNELS[name](ref_x, *args[1:])
        if isinstance(ref, tuple):  # pair_angles: (cos, sin)
            out, ref = torch.stack(out), torch.stack(ref)
        out.square().sum().backward()
        ref.square().sum().backward()
        out, ref = out.detach(), ref.detach()
        scale = float(ref.abs().max()) + 1e-12
        error = max(float((out - ref).abs().max()), float((x.grad - ref_x.grad).abs().max())) / scale
        if not error <= PROBE_TOLERANCE:
            raise RuntimeError(f"compiled {name} differs from the reference by {error:.2e} (relative)")


def use_compiled_kernels(enabled: bool) -> bool:
    """Swap the compiled kernels in (``enabled``) or restore the reference; returns whether compiled ones are active.

    A machine that cannot compile (no C++ compiler, an inductor failure) or whose compiled kernels disagree with
    the reference keeps the reference, with one warning naming ``speed.compile``.
    """
    rope.KERNELS.update(rope.REFERENCE_KERNELS)
    if not enabled:
        return False
    kernels = {name: _compiled(fn) for name, fn in rope.REFERENCE_KERNELS.items()}
    try:  # the probe runs backward in fp32, also when the caller is in no_grad / inference mode or autocast
        with torch.inference_mode(False), torch.enable_grad(), torch.autocast("cpu", enabled=False):
            _probe(kernels)
    except Exception as exc:  # noqa: BLE001 - any compiler failure means: run the reference
        warnings.warn(f"{KEY_PREFIX}.compile=true: torch.compile failed or disagreed with the reference here "
                      f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                      "running the eager reference kernels instead", RuntimeWarning, stacklevel=2)
        return False
    rope.KERNELS.update(kernels)
    log.info("speed.compile: compiled rotary kernels active")
    return True


def configure_speed(cfg: Mapping[str, Any] | Any | None) -> SpeedConfig:
    """Apply ``speed`` (a mapping / DictConfig / None) to this process; returns the typed config."""
    speed = SpeedConfig.from_mapping(cfg)
    use_compiled_kernels(speed.compile)
    return speed


BF16_PRECISIONS = ("bf16-mixed", "bf16-true", "bf16")


def cpu_has_bf16() -> bool:
    """Whether this CPU runs bf16 natively (AVX-512-BF16 / AMX, as oneDNN reports it)."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def checked_precision(precision: Any, accelerator: str, key: str = "trainer.precision") -> Any:
    """``precision`` unless it asks for bf16 on a CPU without native bf16: then ``"32-true"`` and one warning."""
    if str(precision) in BF16_PRECISIONS and accelerator == "cpu" and not cpu_has_bf16():
        warnings.warn(f"{key}={precision}: this CPU has no native bf16 (AVX-512-BF16 / AMX; it would be emulated, "
                      "slower than fp32); running the fp32 reference (32-true) instead", RuntimeWarning,
                      stacklevel=2)
        return "32-true"
    return precision


@contextmanager
def compiled_kernels(enabled: bool = True) -> Iterator[bool]:
    """Compiled kernels (or the reference) inside the block; the previous implementations afterwards."""
    before = dict(rope.KERNELS)
    try:
        yield use_compiled_kernels(enabled)
    finally:
        rope.KERNELS.update(before)
