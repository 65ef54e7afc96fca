"""The canonical workspace W: FPS over the union of handprints, ordered along a Morton curve.

The authors' code (docs/sources.md#ref-workspace) runs a Python FPS over all 20.48 M handprint points; we run FPS over a seeded
random subset of ``max_candidates`` points of the union (W has at most 8192 points, so a
200k-point subset covers the reach as well, in seconds). The points are then sorted along a
3-D Morton (Z-order) curve, each axis min-max normalised and quantised to ``bits`` bits, so
that the token index is spatially coherent (the transformer's positional encoding is by
index; the authors' code uses a Hilbert curve, docs/sources.md#ref-workspace for the same purpose). The order is part of W:
:func:`workspace_hash` hashes the ordered float32 array, and every checkpoint stores both.
"""

from __future__ import annotations

import hashlib

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.geometry import farthest_point_sampling

PAPER_N_WORKSPACE = 8192  # docs/sources.md#ref-network / paper Table
MAX_CANDIDATES = 200_000  # ours
MORTON_BITS = 10  # ours: 1024 cells per axis (~0.2 mm over a 20 cm reach)


def _spread_bits(v: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """Insert two zero bits between each of the low 21 bits."""
    v = v.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def morton_codes(points: NDArray[np.float64], bits: int = MORTON_BITS) -> NDArray[np.uint64]:
    """(N, 3) -> (N,) Morton codes after per-axis min-max normalisation."""
    points = np.asarray(points, dtype=np.float64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    scaled = (points - lo) / np.where(hi > lo, hi - lo, 1.0)
    cells = np.minimum((scaled * (2**bits)).astype(np.uint64), np.uint64(2**bits - 1))
    return _spread_bits(cells[:, 0]) | (_spread_bits(cells[:, 1]) << np.uint64(1)) | (_spread_bits(cells[:, 2]) << np.uint64(2))


def morton_order(points: NDArray[np.float64], bits: int = MORTON_BITS) -> NDArray[np.int64]:
    """Indices sorting ``points`` along the Morton curve (stable)."""
    return np.argsort(morton_codes(points, bits), kind="stable")


def build_workspace(
    points: NDArray[np.float64], n_points: int, seed: int = 0, max_candidates: int = MAX_CANDIDATES
) -> NDArray[np.float32]:
    """W: (n_points, 3) float32, FPS over (a seeded subset of) ``points``, Morton-ordered."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) > max_candidates:
        points = points[np.random.default_rng(seed).choice(len(points), max_candidates, replace=False)]
    chosen = points[farthest_point_sampling(points, n_points, start=0)]
    return chosen[morton_order(chosen)].astype(np.float32)


def workspace_hash(workspace: NDArray) -> str:
    """sha256 of the ordered float32 W (content and order)."""
    return hashlib.sha256(np.ascontiguousarray(np.asarray(workspace, dtype=np.float32)).tobytes()).hexdigest()
