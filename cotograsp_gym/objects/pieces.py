"""Convex pieces as point clouds, the building blocks of the generated objects.

Each function returns one or more ``(n, 3)`` point clouds (metres) whose convex hulls are
the pieces: boxes, rings, frusta, ellipsoids, capsules, prisms, bent tubes along a path and
revolved shells cut into sectors, plus :func:`translate` and :func:`rotate` of a piece list.
The generators that assemble them into objects are :mod:`cotograsp_gym.objects.generators`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Points = NDArray[np.float64]
# Outer arcs are sampled this finely (radians) so curved outer walls look round.
ARC_STEP_RAD = math.radians(6.0)


# ---------------------------------------------------------------------------- pieces


def box_points(size_m: tuple[float, float, float], center_m=(0.0, 0.0, 0.0)) -> Points:
    """Corners (8, 3) of an axis-aligned box of full size ``size_m`` centred at ``center_m``."""
    half = 0.5 * np.asarray(size_m, dtype=np.float64)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return signs * half + np.asarray(center_m, dtype=np.float64)


def ring_points(radius_m: float, z_m: float, start_rad: float, stop_rad: float, n: int) -> Points:
    """(n, 3) points on a horizontal arc from ``start_rad`` to ``stop_rad`` (inclusive)."""
    angles = np.linspace(start_rad, stop_rad, n)
    return np.stack(
        [radius_m * np.cos(angles), radius_m * np.sin(angles), np.full(n, float(z_m))], axis=1
    )


def _arc_count(start_rad: float, stop_rad: float) -> int:
    return max(2, math.ceil(abs(stop_rad - start_rad) / ARC_STEP_RAD) + 1)


def frustum_points(
    radius_bottom_m: float,
    radius_top_m: float,
    z_bottom_m: float,
    z_top_m: float,
    segments: int = 48,
    scale_xy: tuple[float, float] = (1.0, 1.0),
) -> Points:
    """Rings (2 * segments, 3) of a solid frustum (a cylinder if the radii are equal).

    ``scale_xy`` stretches the cross-section into an ellipse.
    """
    full = 2.0 * math.pi * (1.0 - 1.0 / segments)
    points = np.concatenate(
        [
            ring_points(radius_bottom_m, z_bottom_m, 0.0, full, segments),
            ring_points(radius_top_m, z_top_m, 0.0, full, segments),
        ]
    )
    points[:, :2] *= np.asarray(scale_xy)
    return points


def ellipsoid_points(radii_m: tuple[float, float, float], center_m=(0.0, 0.0, 0.0)) -> Points:
    """(n, 3) points on an ellipsoid: a Fibonacci sphere of 160 points, scaled."""
    n = 160
    index = np.arange(n) + 0.5
    z = 1.0 - 2.0 * index / n
    radius = np.sqrt(1.0 - z * z)
    angle = math.pi * (3.0 - math.sqrt(5.0)) * index
    sphere = np.stack([radius * np.cos(angle), radius * np.sin(angle), z], axis=1)
    sphere = np.concatenate([sphere, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    return sphere * np.asarray(radii_m) + np.asarray(center_m, dtype=np.float64)


def capsule_points(radius_m: float, half_length_m: float, axis: int = 2) -> Points:
    """(n, 3) points whose hull is a capsule along ``axis`` (half-length of the cylinder)."""
    sphere = ellipsoid_points((radius_m, radius_m, radius_m))
    offset = np.zeros(3)
    offset[axis] = half_length_m
    upper = sphere[:, axis] >= 0.0
    return np.concatenate([sphere[upper] + offset, sphere[~upper] - offset])


def prism_points(polygon_xy_m: Points, z_bottom_m: float, z_top_m: float) -> Points:
    """(2k, 3) corners of a vertical prism over a convex polygon ``(k, 2)``."""
    polygon = np.asarray(polygon_xy_m, dtype=np.float64)
    k = len(polygon)
    return np.concatenate(
        [
            np.column_stack([polygon, np.full(k, z_bottom_m)]),
            np.column_stack([polygon, np.full(k, z_top_m)]),
        ]
    )


def _circle_frame(tangent: Points) -> tuple[Points, Points]:
    tangent = tangent / np.linalg.norm(tangent)
    helper = np.array([0.0, 0.0, 1.0]) if abs(tangent[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(tangent, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(tangent, u)


def tube_pieces(
    path_m: Points, radii_m: Points | float, segments: int = 16, closed: bool = False
) -> list[Points]:
    """Convex pieces of a tube along a polyline: one hull of two circles per segment.

    The circle at each path vertex is normal to the averaged tangent there and is shared
    by the two segments meeting at it, so consecutive pieces tile the tube.

    Args:
        path_m: (k, 3) centre line.
        radii_m: tube radius, or (k,) radii along the path (a taper).
        segments: points per circle.
        closed: the path is a loop (a torus): its last vertex joins its first.
    """
    path = np.asarray(path_m, dtype=np.float64)
    k = len(path)
    radii = np.broadcast_to(np.asarray(radii_m, dtype=np.float64), (k,))
    circles = []
    angles = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    for i in range(k):
        if closed:
            tangent = path[(i + 1) % k] - path[(i - 1) % k]
        else:
            tangent = path[min(i + 1, k - 1)] - path[max(i - 1, 0)]
        u, v = _circle_frame(tangent)
        circles.append(
            path[i] + radii[i] * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
        )
    pairs = [(i, i + 1) for i in range(k - 1)] + ([(k - 1, 0)] if closed else [])
    return [np.concatenate([circles[a], circles[b]]) for a, b in pairs]


def arc_path(
    radius_m: float, start_rad: float, stop_rad: float, n: int, plane: str = "xz"
) -> Points:
    """(n, 3) points on a circular arc centred at the origin in the named plane."""
    angles = np.linspace(start_rad, stop_rad, n)
    first, second = radius_m * np.cos(angles), radius_m * np.sin(angles)
    zero = np.zeros(n)
    if plane == "xz":
        return np.stack([first, zero, second], axis=1)
    if plane == "xy":
        return np.stack([first, second, zero], axis=1)
    raise ValueError(f"arc plane {plane!r} not in ['xy', 'xz']")


def revolved_shell_pieces(
    profile_m: Points,
    wall_m: float,
    sectors: int,
    base_m: float = 0.0,
) -> list[Points]:
    """Convex pieces of a thin-walled solid of revolution about z (cup, bowl, mug, roll).

    Args:
        profile_m: (k, 2) outer profile (radius, z) from bottom to top, z increasing.
        wall_m: wall thickness (the inner wall is the outer profile moved inwards by
            ``wall_m`` along its normals).
        sectors: azimuthal sectors. Each sector of each profile segment is one piece:
            the outer arc (finely sampled, so the outside is round) and the inner chord
            (so the piece is convex); the inside is a ``sectors``-gon.
        base_m: thickness of a solid bottom (0: open at both ends, as a tape roll).
    """
    profile = np.asarray(profile_m, dtype=np.float64)
    if base_m > 0.0:
        profile = _cut_profile_at(profile, base_m)
    pieces: list[Points] = []
    if base_m > 0.0:
        # The base reaches up to the wall's lowest inner ring, so the wall pieces sit on
        # its top face (a face contact that fuses), not on an edge.
        inner = _inner_profile(profile[1:], wall_m)
        (bottom_radius, bottom_z), (base_radius, base_z) = profile[0], profile[1]
        n = _arc_count(0.0, 2.0 * math.pi)
        full = 2.0 * math.pi * (1.0 - 1.0 / n)
        pieces.append(
            np.concatenate(
                [
                    ring_points(bottom_radius, bottom_z, 0.0, full, n),
                    ring_points(base_radius, base_z, 0.0, full, n),
                    ring_points(inner[0, 0], max(inner[0, 1], base_z), 0.0, full, n),
                ]
            )
        )
        profile = profile[1:]
    inner = _inner_profile(profile, wall_m)
    for j in range(sectors):
        start = 2.0 * math.pi * j / sectors
        stop = 2.0 * math.pi * (j + 1) / sectors
        n = _arc_count(start, stop)
        for k in range(len(profile) - 1):
            (r0, z0), (r1, z1) = profile[k], profile[k + 1]
            (q0, w0), (q1, w1) = inner[k], inner[k + 1]
            pieces.append(
                np.concatenate(
                    [
                        ring_points(r0, z0, start, stop, n),
                        ring_points(r1, z1, start, stop, n),
                        ring_points(q0, w0, start, stop, 2),
                        ring_points(q1, w1, start, stop, 2),
                    ]
                )
            )
    return pieces


def _inner_profile(profile: Points, wall_m: float) -> Points:
    """The outer profile moved inwards by ``wall_m`` along its (vertex-averaged) normals.

    Offsetting along the normal, not radially, keeps a sloped bowl wall ``wall_m`` thick.
    """
    segments = np.diff(profile, axis=0)
    normals = np.stack([segments[:, 1], -segments[:, 0]], axis=1)  # outward for z increasing
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    vertex_normals = np.concatenate([normals[:1], normals[:-1] + normals[1:], normals[-1:]])
    vertex_normals /= np.linalg.norm(vertex_normals, axis=1, keepdims=True)
    return profile - wall_m * vertex_normals


def _cut_profile_at(profile: Points, z_cut: float) -> Points:
    """Profile with a vertex inserted at height ``z_cut`` (vertices below it dropped)."""
    z = profile[:, 1]
    if not z[0] < z_cut < z[-1]:
        raise ValueError(f"base thickness {z_cut} m outside the profile's heights {z[0]}..{z[-1]}")
    radius = float(np.interp(z_cut, z, profile[:, 0]))
    above = profile[z > z_cut + 1e-9]
    return np.concatenate([profile[:1], [[radius, z_cut]], above])


def translate(pieces: list[Points], offset_m) -> list[Points]:
    """Pieces moved by ``offset_m`` (3,)."""
    return [p + np.asarray(offset_m, dtype=np.float64) for p in pieces]


def rotate(pieces: list[Points], axis: str, angle_deg: float) -> list[Points]:
    """Pieces rotated about a coordinate axis through the origin."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    matrices = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }
    rotation = np.array(matrices[axis], dtype=np.float64)
    return [p @ rotation.T for p in pieces]
