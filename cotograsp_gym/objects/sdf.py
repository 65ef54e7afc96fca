"""A precomputed signed-distance grid of a watertight mesh, queried by trilinear lookup.

Contacts and penetration energies ask for the signed distance of tens of thousands of
points per step; an exact point-to-mesh query costs ~5 us a point (libigl, 2 threads;
docs/sources.md#sdf-speed measured trimesh at ~160 us), a trilinear lookup in this grid
~0.1 us. The grid is built once per object when the object is cached:

- Nodes are spaced :func:`grid_spacing_m` apart (1 mm for objects up to 6.4 cm, growing to
  2 mm at 12.8 cm and beyond) over the object's box grown by :data:`GRID_MARGIN_M`.
- Exact signed distances (libigl: exact distance, winding-number sign; negative inside) are computed on a
  4x coarser lattice first and, on the fine lattice, only for the nodes within
  :data:`EXACT_BAND_M` of the surface; farther nodes take the coarse lattice's trilinear
  value (a few mm off at most, where nothing touches).
- Outside the grid the distance is the grid's value at the nearest grid point plus the
  distance to that point: an upper bound, within the margin of the truth.

Trilinear interpolation is exact for a plane and errs by O(h^2 curvature) on curved
surfaces; the builder measures the error against exact distances on points within 1 cm of
the surface and records it (``ObjectSpec`` metadata ``sdf_error_*``). Walls thinner than
the spacing are where it errs most (the kink at a wall's mid-plane is smoothed); the
generated objects' walls are >= 4 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

GRID_MARGIN_M = 0.02  # grid reaches 2 cm beyond the object's box (contacts: 5 mm)
EXACT_BAND_M = 0.012  # exact distances on the fine grid within 12 mm of the surface
MIN_SPACING_M = 0.001
MAX_SPACING_M = 0.002
COARSE_STRIDE = 4


def grid_spacing_m(longest_side_m: float) -> float:
    """Node spacing for an object: longest side / 64, clipped to [1, 2] mm."""
    return float(np.clip(longest_side_m / 64.0, MIN_SPACING_M, MAX_SPACING_M))


@dataclass(frozen=True, eq=False)
class SDFGrid:
    """Signed distances on a regular lattice (object frame, metres, negative inside).

    Attributes:
        origin_m: (3,) position of node (0, 0, 0).
        spacing_m: node spacing.
        values_m: (nx, ny, nz) float32 signed distances at the nodes.
    """

    origin_m: NDArray[np.float64]
    spacing_m: float
    values_m: NDArray[np.float32]

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.values_m.shape)  # type: ignore[return-value]

    def _cells(self, points_m: NDArray[np.float64]):
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        shape = np.array(self.shape)
        index = (points - self.origin_m) / self.spacing_m
        clamped = np.clip(index, 0.0, shape - 1.0)
        outside = (index - clamped) * self.spacing_m
        cell = np.minimum(clamped.astype(np.intp), shape - 2)
        frac = (clamped - cell).astype(np.float32)
        ny, nz = shape[1], shape[2]
        base = (cell[:, 0] * ny + cell[:, 1]) * nz + cell[:, 2]
        return base, frac, outside, ny * nz, nz

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) trilinear signed distance of (N, 3) object-frame points.

        The same arithmetic as :meth:`value_and_gradient`, element by element, done one
        coordinate column at a time (6x faster than on (N, 3) rows in numpy; bit-identical).
        """
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        shape = self.shape
        cells, fracs, outside_sq = [], [], None
        for axis in range(3):
            index = (points[:, axis] - self.origin_m[axis]) / self.spacing_m
            clamped = np.clip(index, 0.0, shape[axis] - 1.0)
            outside = (index - clamped) * self.spacing_m
            outside_sq = outside * outside if outside_sq is None else outside_sq + outside * outside
            cell = np.minimum(clamped.astype(np.intp), shape[axis] - 2)
            fracs.append((clamped - cell).astype(np.float32))
            cells.append(cell)
        ny, nz = shape[1], shape[2]
        sx, sy = ny * nz, nz
        base = (cells[0] * ny + cells[1]) * nz + cells[2]
        v = self.values_m.reshape(-1)
        fx, fy, fz = fracs
        c000, c001 = v[base], v[base + 1]
        c00 = c000 + (c001 - c000) * fz
        c010, c011 = v[base + sy], v[base + sy + 1]
        c01 = c010 + (c011 - c010) * fz
        c100, c101 = v[base + sx], v[base + sx + 1]
        c10 = c100 + (c101 - c100) * fz
        c110, c111 = v[base + sx + sy], v[base + sx + sy + 1]
        c11 = c110 + (c111 - c110) * fz
        c0 = c00 + (c01 - c00) * fy
        c1 = c10 + (c11 - c10) * fy
        value = (c0 + (c1 - c0) * fx).astype(np.float64)
        value += np.sqrt(outside_sq)
        return value

    def gradient(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 3) gradient of the trilinear interpolant (not normalised)."""
        return self.value_and_gradient(points_m, gradient=True)[1]

    def value_and_gradient(
        self, points_m: NDArray[np.float64], gradient: bool = True
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Signed distance (N,) and, if asked, its gradient (N, 3) in one lookup."""
        base, frac, outside, sx, sy = self._cells(points_m)
        v = self.values_m.reshape(-1)
        c000, c001 = v[base], v[base + 1]
        c010, c011 = v[base + sy], v[base + sy + 1]
        c100, c101 = v[base + sx], v[base + sx + 1]
        c110, c111 = v[base + sx + sy], v[base + sx + sy + 1]
        fx, fy, fz = frac[:, 0], frac[:, 1], frac[:, 2]
        c00 = c000 + (c001 - c000) * fz
        c01 = c010 + (c011 - c010) * fz
        c10 = c100 + (c101 - c100) * fz
        c11 = c110 + (c111 - c110) * fz
        c0 = c00 + (c01 - c00) * fy
        c1 = c10 + (c11 - c10) * fy
        value = (c0 + (c1 - c0) * fx).astype(np.float64)
        beyond = np.sqrt(np.einsum("ij,ij->i", outside, outside))
        value += beyond
        if not gradient:
            return value, None
        gx = c1 - c0
        gy = (c01 - c00) + ((c11 - c10) - (c01 - c00)) * fx
        dz0 = (c001 - c000) + ((c011 - c010) - (c001 - c000)) * fy
        dz1 = (c101 - c100) + ((c111 - c110) - (c101 - c100)) * fy
        gz = dz0 + (dz1 - dz0) * fx
        grad = np.stack([gx, gy, gz], axis=1).astype(np.float64) / self.spacing_m
        far = beyond > 0.0
        if far.any():  # beyond the grid the distance grows along the offset
            grad[far] = outside[far] / beyond[far, None]
        return value, grad

    def normals(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 3) unit gradient directions (outward normals at surface points)."""
        grad = self.gradient(points_m)
        norm = np.linalg.norm(grad, axis=1, keepdims=True)
        return grad / np.where(norm > 0.0, norm, 1.0)


def exact_signed_distance_m(
    vertices_m: NDArray[np.float64], faces: NDArray[np.int64], points_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N,) exact signed distance of (N, 3) points to a watertight mesh (negative inside).

    The magnitude is libigl's exact point-to-triangle distance; the sign is libigl's
    fast winding number (inside where it exceeds 1/2). This equals libigl's
    ``signed_distance`` with its default (exact winding number) sign to 1e-15 m on
    synthetic 16k-face scans, in 3.2 s instead of 8.5 s for 100k points (measured on a shared,
    loaded 2-core machine); the pseudonormal sign is
    faster still but wrong 0.04-1 % of the time, up to 6 cm from the surface, on noisy
    scans whose triangles fold.
    """
    import igl

    points = np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 3)
    vertices = np.ascontiguousarray(vertices_m, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if len(points) == 0:
        return np.zeros(0)
    squared = igl.point_mesh_squared_distance(points, vertices, faces)[0]
    winding = np.asarray(igl.fast_winding_number(vertices, faces, points), dtype=np.float64)
    distance = np.sqrt(np.maximum(np.asarray(squared, dtype=np.float64), 0.0))
    return np.where(winding > 0.5, -distance, distance)


def build_sdf_grid(
    vertices_m: NDArray[np.float64],
    faces: NDArray[np.int64],
    spacing_m: float | None = None,
    margin_m: float = GRID_MARGIN_M,
    band_m: float = EXACT_BAND_M,
) -> SDFGrid:
    """Signed-distance grid of a watertight mesh (see the module docstring).

    Args:
        vertices_m: (V, 3) mesh vertices, object frame.
        faces: (F, 3) outward-wound triangles.
        spacing_m: node spacing (default :func:`grid_spacing_m` of the longest side).
        margin_m: how far the grid reaches beyond the mesh's bounding box.
        band_m: nodes closer than this to the surface get exact distances.
    """
    vertices = np.asarray(vertices_m, dtype=np.float64)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    h = spacing_m if spacing_m is not None else grid_spacing_m(float(np.max(high - low)))
    s = COARSE_STRIDE
    # Node counts n = s * k + 1, so every s-th fine node is a coarse node.
    cells = np.ceil((high - low + 2.0 * margin_m) / (h * s)).astype(int) * s
    shape = cells + 1
    origin = (low + high) / 2.0 - cells * h / 2.0
    coarse_axes = [origin[i] + h * np.arange(0, shape[i], s) for i in range(3)]
    coarse_points = np.stack(np.meshgrid(*coarse_axes, indexing="ij"), axis=-1).reshape(-1, 3)
    coarse = exact_signed_distance_m(vertices, faces, coarse_points).reshape(
        [len(a) for a in coarse_axes]
    )
    from scipy.ndimage import map_coordinates

    fine_index = np.stack(
        np.meshgrid(*[np.arange(n) / s for n in shape], indexing="ij"), axis=0
    ).reshape(3, -1)
    values = map_coordinates(coarse, fine_index, order=1, mode="nearest")
    # Coarse trilinear values can be off by up to ~half a coarse cell diagonal near edges.
    slack = 0.5 * np.sqrt(3.0) * s * h
    near = np.flatnonzero(np.abs(values) < band_m + slack)
    if len(near):
        near_index = fine_index[:, near].T * s
        values[near] = exact_signed_distance_m(vertices, faces, origin + near_index * h)
    return SDFGrid(
        origin_m=origin.astype(np.float64),
        spacing_m=float(h),
        values_m=values.reshape(tuple(shape)).astype(np.float32),
    )


def sdf_error_m(
    grid: SDFGrid,
    vertices_m: NDArray[np.float64],
    faces: NDArray[np.int64],
    surface_points_m: NDArray[np.float64],
    surface_normals: NDArray[np.float64],
    n: int = 4000,
    reach_m: float = 0.01,
    seed: int = 0,
) -> dict[str, float]:
    """Grid error against exact distances at points within ``reach_m`` of the surface.

    Points are surface samples moved along their normals by uniform offsets in
    [-reach, reach] (inside offsets are clipped where the object is thinner).

    Returns:
        ``{"sdf_error_max_m", "sdf_error_p99_m", "sdf_error_mean_m"}`` over the outside
        points (where contacts and penetration are decided) and ``sdf_error_inside_max_m``.
    """
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(surface_points_m), size=min(n, len(surface_points_m)), replace=False)
    offset = rng.uniform(-reach_m, reach_m, size=len(pick))
    points = surface_points_m[pick] + offset[:, None] * surface_normals[pick]
    exact = exact_signed_distance_m(vertices_m, faces, points)
    error = np.abs(grid.signed_distance_m(points) - exact)
    keep = np.abs(exact) <= reach_m
    outside = keep & (exact >= 0.0)
    inside = keep & (exact < 0.0)
    return {
        "sdf_error_max_m": float(error[outside].max(initial=0.0)),
        "sdf_error_p99_m": float(np.percentile(error[outside], 99)) if outside.any() else 0.0,
        "sdf_error_mean_m": float(error[outside].mean()) if outside.any() else 0.0,
        "sdf_error_inside_max_m": float(error[inside].max(initial=0.0)),
    }
