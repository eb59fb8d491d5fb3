"""Rotary position embeddings (paper App. B.3): 1D time RoPE, 2D position RoPE, directional RoPE,
and the head-by-head mix of the last two (DRoPE §IV-A) as attention logits over relative poses.

Rotary pair i of a d-dim vector is (dim i, dim i + d/2) (the "rotate-half" layout, a fixed permutation of
the paper's interleaved slices that the learned projections absorb). For 2D RoPE, pairs i < d/4 rotate by
x·θ_i and pairs d/4 + i by y·θ_i, θ_i = base^(-2i/d); directional RoPE rotates every pair by the heading.

Spatial attention is exactly SE(2)-invariant: each query sits at the origin of its own frame and every
key's position is expressed in that frame before the 2D rotation (pairwise: :func:`pair_geometry`);
heading heads use the factorised directional RoPE, whose logits depend on θ_k − θ_q only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

HALVES = 2  # a rotary pair joins dim i and dim i + d/2
AXES = 2  # (x, y) of the 2D position RoPE


def rotate_half(x: Tensor) -> Tensor:
    """(x1, x2) -> (-x2, x1) on the two halves of the last dim."""
    first, second = x.chunk(HALVES, dim=-1)
    return torch.cat((-second, first), dim=-1)


def rotation(angle: Tensor) -> tuple[Tensor, Tensor]:
    """cos and sin [..., d] of pair angles [..., d/2], laid out for :func:`rotate`."""
    cos, sin = angle.cos(), angle.sin()
    return torch.cat((cos, cos), dim=-1), torch.cat((sin, sin), dim=-1)


def rotate(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate every pair of x [..., d] by the angles behind cos / sin [..., d] (broadcast)."""
    return x * cos + rotate_half(x) * sin


def frequencies(count: int, dim: int, base: float, like: Tensor) -> Tensor:
    """[count] θ_i = base^(-2i/dim), i = 0 .. count - 1."""
    i = torch.arange(count, dtype=like.dtype, device=like.device)
    return base ** (-HALVES * i / dim)


def position_angles(xy: Tensor, dim: int, base: float) -> Tensor:
    """2D RoPE pair angles [..., d/2] of positions xy [..., 2]: (x·θ_i)_i then (y·θ_i)_i, i < d/4."""
    freq = frequencies(dim // (HALVES * AXES), dim, base, xy)  # [d/4]
    return torch.cat((xy[..., 0:1] * freq, xy[..., 1:2] * freq), dim=-1)


def rope_1d(x: Tensor, position: Tensor, base: float) -> Tensor:
    """1D RoPE. x [..., d], position [...] (e.g. frame index) -> [..., d]."""
    dim = x.shape[-1]
    angle = position[..., None].to(x.dtype) * frequencies(dim // HALVES, dim, base, x)  # [..., d/2]
    return rotate(x, *rotation(angle))


def rope_2d(x: Tensor, xy: Tensor, base: float) -> Tensor:
    """2D position RoPE. x [..., d], xy [..., 2] (m) -> [..., d]."""
    return rotate(x, *rotation(position_angles(xy.to(x.dtype), x.shape[-1], base)))


def rope_heading(x: Tensor, heading: Tensor) -> Tensor:
    """Directional RoPE (frequency 1, keeps the 2π period). x [..., d], heading [...] rad -> [..., d]."""
    angle = heading[..., None].to(x.dtype).expand(*heading.shape, x.shape[-1] // HALVES)
    return rotate(x, *rotation(angle))


def relative_pose(query_pose: Tensor, key_pose: Tensor) -> Tensor:
    """Pose of every key in every query's frame. query [..., Q, 3], key [..., K, 3] -> [..., Q, K, 3]."""
    qx, qy, qh = query_pose[..., :, None, :].unbind(-1)  # [..., Q, 1]
    kx, ky, kh = key_pose[..., None, :, :].unbind(-1)  # [..., 1, K]
    dx, dy = kx - qx, ky - qy  # [..., Q, K]
    cos, sin = qh.cos(), qh.sin()
    return torch.stack((cos * dx + sin * dy, cos * dy - sin * dx, kh - qh), dim=-1)


@dataclass
class PairGeometry:
    """What the RoPE heads need about one query set and one key set; shared by every layer reading it."""

    cos: Tensor | None  # [..., 1, Q, d/2, K] pair angles of each key's position in each query's frame
    sin: Tensor | None  # [..., 1, Q, d/2, K]
    query_heading: Tensor  # [..., Q]
    key_heading: Tensor | None  # [..., K]; None: the keys of the heading heads come rotated by their headings already


def pair_rotation(query_pose: Tensor, key_pose: Tensor, head_dim: int, base: float) -> tuple[Tensor, Tensor]:
    """cos, sin [..., 1, Q, d/2, K] of the 2D RoPE pair angles of every key's position in every query's frame
    (keys last: the pairwise kernels' loops run along K).

    What depends on the query alone (its heading's cos / sin) and on neither (the frequencies) is computed here,
    once, so the pairwise kernel (``KERNELS["pair_angles"]``) does per pair only the frame change and the trig.
    """
    heading = query_pose[..., 2]  # [..., Q]
    freq = frequencies(head_dim // (HALVES * AXES), head_dim, base, query_pose)  # [d/4]
    return KERNELS["pair_angles"](query_pose[..., :AXES], heading.cos(), heading.sin(), key_pose[..., :AXES], freq)


def relative_pair_angles(query_xy: Tensor, heading_cos: Tensor, heading_sin: Tensor, key_xy: Tensor,
                         freq: Tensor) -> tuple[Tensor, Tensor]:
    """cos, sin [..., 1, Q, d/2, K] of the pair angles (x·θ_i, y·θ_i) of every key in every query's frame.

    query_xy [..., Q, 2] with its heading's cos / sin [..., Q], key_xy [..., K, 2], freq [d/4] θ_i; the frame
    change is :func:`relative_pose`'s and the angles :func:`position_angles`', in the same operations.
    """
    dx = key_xy[..., None, :, 0] - query_xy[..., :, None, 0]  # [..., Q, K]
    dy = key_xy[..., None, :, 1] - query_xy[..., :, None, 1]
    cos, sin = heading_cos[..., :, None], heading_sin[..., :, None]  # [..., Q, 1]
    x, y = cos * dx + sin * dy, cos * dy - sin * dx  # [..., Q, K] the key in the query's frame
    freq = freq[:, None]  # [d/4, 1]
    angle = torch.cat((x[..., None, :] * freq, y[..., None, :] * freq), dim=-2)[..., None, :, :, :]  # [., 1, Q, d/2, K]
    return angle.cos(), angle.sin()


def pair_geometry(query_pose: Tensor, key_pose: Tensor, head_dim: int, base: float,
                  position_heads: int) -> PairGeometry:
    """Geometry of queries at query_pose [..., Q, 3] reading keys at key_pose [..., K, 3]."""
    cos = sin = None
    if position_heads > 0:
        cos, sin = pair_rotation(query_pose, key_pose, head_dim, base)
    return PairGeometry(cos=cos, sin=sin, query_heading=query_pose[..., 2], key_heading=key_pose[..., 2])


def rotary_pair_scores(q: Tensor, k_t: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Logits of q [..., H, Q, d] against keys k_t [..., H, d, K] (transposed) each rotated by its own pair angles.

    cos, sin [..., 1, Q, d/2, K] -> [..., H, Q, K]. Rotating key pair (k1, k2) by α and taking the dot
    product with (q1, q2) gives (q1 k1 + q2 k2) cos α + (q2 k1 - q1 k2) sin α, so no rotated key tensor
    is built; :mod:`arma.models.fast` compiles this function into one fused loop, which runs along K (the
    innermost dim of every operand but q) and sums over the d/2 pairs.
    """
    q1, q2 = (part[..., :, :, None] for part in q.chunk(HALVES, dim=-1))  # [..., H, Q, d/2, 1]
    k1, k2 = (part[..., None, :, :] for part in k_t.chunk(HALVES, dim=-2))  # [..., H, 1, d/2, K]
    return ((q1 * k1 + q2 * k2) * cos + (q2 * k1 - q1 * k2) * sin).sum(-2)


def _pair_scores(q: Tensor, k: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """:func:`rotary_pair_scores` (the active kernel) with the leading dims flattened into one, so that a compiled
    kernel sees one rank, and the keys transposed (contiguous along K). q [..., H, Q, d], k [..., H, K, d],
    cos / sin [..., 1, Q, d/2, K] -> [..., H, Q, K]."""
    lead = q.shape[:-3]
    flat = [x.expand(*lead, *x.shape[-n:]).reshape(-1, *x.shape[-n:])
            for x, n in ((q, 3), (k.transpose(-1, -2).contiguous(), 3), (cos, 4), (sin, 4))]
    return KERNELS["pair_scores"](*flat).view(*lead, *q.shape[-3:-1], k.shape[-2])


def pose_scores(q: Tensor, k: Tensor, geometry: PairGeometry, position_heads: int) -> Tensor:
    """Unscaled logits, heads [0, position_heads) by 2D relative position, the rest by relative heading.

    q [..., H, Q, d], k [..., H, K, d] -> [..., H, Q, K]; each logit depends on the key's pose relative to
    the query only.
    """
    parts = []
    if position_heads > 0:
        assert geometry.cos is not None and geometry.sin is not None
        parts.append(_pair_scores(q[..., :position_heads, :, :], k[..., :position_heads, :, :],
                                  geometry.cos, geometry.sin))  # [..., Hp, Q, K]
    if position_heads < q.shape[-3]:
        q_dir = rope_heading(q[..., position_heads:, :, :], geometry.query_heading[..., None, :])
        k_dir = k[..., position_heads:, :, :]
        if geometry.key_heading is not None:
            k_dir = rope_heading(k_dir, geometry.key_heading[..., None, :])
        parts.append(q_dir @ k_dir.transpose(-1, -2))  # [..., Hh, Q, K]
    return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-3)


# The implementations the model calls: these eager functions (the reference) unless arma.models.fast has swapped in
# their compiled forms for this process.
REFERENCE_KERNELS: dict[str, Callable[..., Any]] = {"pair_scores": rotary_pair_scores,
                                                     "pair_angles": relative_pair_angles}
KERNELS: dict[str, Callable[..., Any]] = dict(REFERENCE_KERNELS)
