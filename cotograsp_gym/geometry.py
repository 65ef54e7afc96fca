"""Small geometry helpers: primitive surface sampling, farthest point sampling, rotations.

Pure numpy (and MuJoCo's enum values for geom types); no simulation.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
SAMPLED_GEOM_TYPES = {"box": _BOX, "sphere": _SPHERE, "capsule": _CAPSULE, "cylinder": _CYLINDER}


def quat_to_matrix(quat_wxyz: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 4) unit quaternions (w, x, y, z; MuJoCo order) -> (..., 3, 3) rotation matrices."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def primitive_surface_area_m2(geom_type: int, size: NDArray[np.float64]) -> float:
    """Surface area of a MuJoCo primitive (size as in ``MjModel.geom_size``)."""
    geom_type = int(geom_type)
    if geom_type == _BOX:
        a, b, c = 2.0 * np.asarray(size[:3])
        return float(2.0 * (a * b + b * c + a * c))
    if geom_type == _SPHERE:
        return float(4.0 * np.pi * size[0] ** 2)
    if geom_type == _CAPSULE:
        r, half = size[0], size[1]
        return float(4.0 * np.pi * r**2 + 2.0 * np.pi * r * 2.0 * half)
    if geom_type == _CYLINDER:
        r, half = size[0], size[1]
        return float(2.0 * np.pi * r**2 + 2.0 * np.pi * r * 2.0 * half)
    raise ValueError(
        f"cannot sample geom type {geom_type}; supported: {sorted(SAMPLED_GEOM_TYPES)}"
    )


def _unit_vectors(n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_primitive_surface(
    geom_type: int, size: NDArray[np.float64], n: int, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points uniform by area on a primitive's surface, with exact outward unit normals.

    Args:
        geom_type: a MuJoCo ``mjtGeom`` value (box, sphere, capsule, cylinder).
        size: MuJoCo geom size (half-sizes for boxes; radius, half-length otherwise).
        n: number of points.
        rng: random generator.

    Returns:
        points (n, 3) and normals (n, 3), in the geom frame.
    """
    geom_type = int(geom_type)
    if geom_type == _BOX:
        half = np.asarray(size[:3], dtype=np.float64)
        # face areas for +-x, +-y, +-z
        areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]]).repeat(2)
        face = rng.choice(6, size=n, p=areas / areas.sum())
        axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
        points = rng.uniform(-1.0, 1.0, size=(n, 3)) * half
        points[np.arange(n), axis] = sign * half[axis]
        normals = np.zeros((n, 3))
        normals[np.arange(n), axis] = sign
        return points, normals
    if geom_type == _SPHERE:
        normals = _unit_vectors(n, rng)
        return normals * size[0], normals
    if geom_type in (_CAPSULE, _CYLINDER):
        r, half = float(size[0]), float(size[1])
        side_area = 2.0 * np.pi * r * 2.0 * half
        cap_area = 4.0 * np.pi * r**2 if geom_type == _CAPSULE else 2.0 * np.pi * r**2
        on_side = rng.uniform(size=n) < side_area / (side_area + cap_area)
        points = np.empty((n, 3))
        normals = np.empty((n, 3))
        k = int(on_side.sum())
        angle = rng.uniform(0.0, 2.0 * np.pi, size=k)
        normals[on_side] = np.stack([np.cos(angle), np.sin(angle), np.zeros(k)], axis=1)
        points[on_side] = normals[on_side] * r
        points[on_side, 2] = rng.uniform(-half, half, size=k)
        m = n - k
        if geom_type == _CAPSULE:
            direction = _unit_vectors(m, rng)
            centre = np.where(direction[:, 2:3] >= 0.0, 1.0, -1.0) * np.array([0.0, 0.0, half])
            normals[~on_side] = direction
            points[~on_side] = centre + direction * r
        else:
            top = rng.uniform(size=m) < 0.5
            radius = r * np.sqrt(rng.uniform(size=m))
            angle = rng.uniform(0.0, 2.0 * np.pi, size=m)
            z = np.where(top, half, -half)
            points[~on_side] = np.stack([radius * np.cos(angle), radius * np.sin(angle), z], 1)
            normals[~on_side] = np.stack([np.zeros(m), np.zeros(m), np.where(top, 1.0, -1.0)], 1)
        return points, normals
    raise ValueError(
        f"cannot sample geom type {geom_type}; supported: {sorted(SAMPLED_GEOM_TYPES)}"
    )


def primitive_signed_distance_m(
    geom_type: int, size: NDArray[np.float64], points: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Exact signed distance (negative inside) of geom-frame points to a primitive.

    Args:
        geom_type: a MuJoCo ``mjtGeom`` value (box, sphere, capsule, cylinder).
        size: MuJoCo geom size.
        points: (N, 3) in the geom frame.

    Returns:
        (N,) signed distances in metres.
    """
    geom_type = int(geom_type)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    # column arithmetic: numpy reductions over a short last axis cost ~3x more
    x, y, z = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), np.ascontiguousarray(p[:, 2])
    if geom_type == _BOX:
        qx, qy, qz = np.abs(x) - size[0], np.abs(y) - size[1], np.abs(z) - size[2]
        ox, oy, oz = np.maximum(qx, 0.0), np.maximum(qy, 0.0), np.maximum(qz, 0.0)
        return np.sqrt(ox * ox + oy * oy + oz * oz) + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)
    if geom_type == _SPHERE:
        return np.sqrt(x * x + y * y + z * z) - size[0]
    if geom_type == _CAPSULE:
        dz = z - np.clip(z, -size[1], size[1])
        return np.sqrt(x * x + y * y + dz * dz) - size[0]
    if geom_type == _CYLINDER:
        radial = np.sqrt(x * x + y * y) - size[0]
        axial = np.abs(z) - size[1]
        outer_r, outer_a = np.maximum(radial, 0.0), np.maximum(axial, 0.0)
        return np.sqrt(outer_r * outer_r + outer_a * outer_a) + np.minimum(np.maximum(radial, axial), 0.0)
    raise ValueError(
        f"no signed distance for geom type {geom_type}; supported: {sorted(SAMPLED_GEOM_TYPES)}"
    )


def farthest_point_sampling(points: NDArray[np.float64], k: int, start: int = 0) -> NDArray[np.int64]:
    """Indices of ``k`` points chosen by farthest point sampling (Euclidean).

    Args:
        points: (N, 3).
        k: number to select; must be <= N (no repeats, unlike the authors' code).
        start: index of the first point.

    Returns:
        (k,) indices into ``points``, in selection order.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if not 0 < k <= n:
        raise ValueError(f"farthest_point_sampling: k = {k} must be in 1..{n} (number of points)")
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = start
    distance = np.sum((points - points[start]) ** 2, axis=1)
    for i in range(1, k):
        chosen[i] = int(np.argmax(distance))
        np.minimum(distance, np.sum((points - points[chosen[i]]) ** 2, axis=1), out=distance)
    return chosen
