"""Procedural generators of the built-in household objects, as unions of convex pieces.

Every generator returns the object as a list of convex pieces (each an ``(n, 3)`` point
cloud whose convex hull is the piece, in metres; the piece builders are
:mod:`cotograsp_gym.objects.pieces`). The pieces are built to tile the object:
a mug is a base disc, sixteen wall sectors and a handle of bent tube segments, so the
pieces *are* the object's convex decomposition and MuJoCo (which collides each mesh geom
as its convex hull) collides exactly the shape whose watertight surface the observation,
the signed distance and the contacts use. No decomposition algorithm runs on these
objects: they are exact by construction.

:func:`union_mesh` fuses the pieces into one watertight triangle mesh with manifold3d.
Pieces that only touch (a shared face) are not fused by a boolean union, so each piece is
grown by a Minkowski sum with a cube of half-size :data:`FUSE_OFFSET_M` (20 um) before the
union; the surface moves out by that much, far below every tolerance downstream.

Generators are pure functions of their parameters (all lengths in metres) and a
``numpy.random.Generator`` seeded from the object's ``seed``: the same parameters give the
same object, bit for bit. Parameters come from ``objects/default.toml``; an unknown or
missing parameter raises a ``ValueError`` naming the object and the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.objects.pieces import (
    Points,
    _arc_count,
    arc_path,
    box_points,
    capsule_points,
    ellipsoid_points,
    frustum_points,
    prism_points,
    revolved_shell_pieces,
    ring_points,
    rotate,
    translate,
    tube_pieces,
)

# Growth of each piece before the union (see the module docstring): 20 um, so that pieces
# sharing a face overlap and fuse. 100x below the SDF grid spacing, 250x below the 5 mm
# contact threshold.
FUSE_OFFSET_M = 2e-5


class Params:
    """Checked access to one object's generator parameters.

    Every key must be read (:meth:`finish` raises on unused ones), so a typo in the TOML
    fails loudly instead of silently falling back to a default.
    """

    def __init__(self, object_name: str, kind: str, values: Mapping[str, Any]):
        self.object_name = object_name
        self.kind = kind
        self._values = dict(values)
        self._used: set[str] = set()

    def __call__(self, key: str, default: Any = None) -> Any:
        self._used.add(key)
        if key in self._values:
            return self._values[key]
        if default is None:
            raise ValueError(
                f"object {self.object_name!r} (kind {self.kind!r}): missing parameter {key!r}"
            )
        return default

    def finish(self) -> None:
        unused = sorted(set(self._values) - self._used)
        if unused:
            raise ValueError(
                f"object {self.object_name!r} (kind {self.kind!r}): unknown parameters "
                f"{unused}; used: {sorted(self._used)}"
            )


# ---------------------------------------------------------------------------- generators


def _box(p: Params, rng: np.random.Generator) -> list[Points]:
    return [box_points(tuple(p("size_m")))]


def _cylinder(p: Params, rng: np.random.Generator) -> list[Points]:
    """A can or a jar: a body with optional bevelled rims (``rim_m``)."""
    radius, height, rim = p("radius_m"), p("height_m"), p("rim_m", 0.0)
    scale = tuple(p("scale_xy", [1.0, 1.0]))
    if rim <= 0.0:
        return [frustum_points(radius, radius, 0.0, height, scale_xy=scale)]
    return [
        frustum_points(radius - rim, radius, 0.0, rim, scale_xy=scale),
        frustum_points(radius, radius, rim, height - rim, scale_xy=scale),
        frustum_points(radius, radius - rim, height - rim, height, scale_xy=scale),
    ]


def _bottle(p: Params, rng: np.random.Generator) -> list[Points]:
    """Body, shoulder (frustum), neck and cap; ``scale_xy`` flattens the body (ketchup)."""
    radius, body = p("radius_m"), p("body_height_m")
    shoulder, neck_radius, neck = p("shoulder_height_m"), p("neck_radius_m"), p("neck_height_m")
    cap_radius, cap = p("cap_radius_m"), p("cap_height_m")
    scale = tuple(p("scale_xy", [1.0, 1.0]))
    z1, z2, z3 = body, body + shoulder, body + shoulder + neck
    return [
        frustum_points(radius, radius, 0.0, z1, scale_xy=scale),
        frustum_points(radius, neck_radius, z1, z2, scale_xy=scale),
        frustum_points(neck_radius, neck_radius, z2, z3, 24),
        frustum_points(cap_radius, cap_radius, z3, z3 + cap, 24),
    ]


def _ellipsoid(p: Params, rng: np.random.Generator) -> list[Points]:
    """A ball, a fruit or an egg: one ellipsoid, optionally with pointed tips (a lemon)."""
    radii = tuple(p("radii_m"))
    points = ellipsoid_points(radii)
    tip = p("tip_m", 0.0)
    if tip > 0.0:
        points = np.concatenate([points, [[0, 0, radii[2] + tip], [0, 0, -radii[2] - tip]]])
    egg = p("egg_taper", 0.0)  # narrows the top half: an egg
    if egg > 0.0:
        top = points[:, 2] > 0.0
        points[top, :2] *= 1.0 - egg * points[top, 2:3] / radii[2]
    return [points]


def _pear(p: Params, rng: np.random.Generator) -> list[Points]:
    """Two spheres (body and top) joined by a waist frustum: mildly non-convex."""
    body, top, gap = p("body_radius_m"), p("top_radius_m"), p("centre_gap_m")
    return [
        ellipsoid_points((body, body, body)),
        ellipsoid_points((top, top, top), (0.0, 0.0, gap)),
        frustum_points(0.8 * body, 0.8 * top, 0.3 * body, gap, 32),
    ]


def _capsule(p: Params, rng: np.random.Generator) -> list[Points]:
    return [capsule_points(p("radius_m"), p("half_length_m"))]


def _banana(p: Params, rng: np.random.Generator) -> list[Points]:
    """A tapered tube bent along an arc."""
    radius, arc_deg, tube = p("arc_radius_m"), p("arc_deg"), p("tube_radius_m")
    segments = int(p("segments", 8))
    half = math.radians(arc_deg) / 2.0
    path = arc_path(radius, -math.pi / 2 - half, -math.pi / 2 + half, segments + 1)
    taper = np.sin(np.linspace(0.0, math.pi, segments + 1))
    radii = tube * (0.45 + 0.55 * taper)
    return tube_pieces(path, radii, 16)


def _handled_stick(p: Params, rng: np.random.Generator) -> list[Points]:
    """A handle cylinder and a thinner shaft on one axis (screwdriver, rolling pin)."""
    handle_radius, handle_length = p("handle_radius_m"), p("handle_length_m")
    shaft_radius, shaft_length = p("shaft_radius_m"), p("shaft_length_m")
    both_ends = bool(p("both_ends", False))
    pieces = [frustum_points(handle_radius, handle_radius, 0.0, handle_length, 32)]
    pieces.append(
        frustum_points(shaft_radius, shaft_radius, handle_length, handle_length + shaft_length, 24)
    )
    if both_ends:
        pieces.append(frustum_points(shaft_radius, shaft_radius, -shaft_length, 0.0, 24))
    return pieces


def _mug(p: Params, rng: np.random.Generator) -> list[Points]:
    """A straight or tapered cup with a round (bent tube) or square (boxes) handle."""
    radius, height = p("radius_m"), p("height_m")
    top_radius = p("top_radius_m", radius)
    wall, base = p("wall_m"), p("base_m")
    pieces = revolved_shell_pieces(
        [[radius, 0.0], [top_radius, height]], wall, int(p("sectors", 16)), base
    )
    handle = p("handle", "round")
    if handle == "none":
        return pieces
    span, reach, tube = p("handle_span_m"), p("handle_reach_m"), p("handle_tube_m")
    centre_z = p("handle_z_m", height / 2.0)
    rim = (radius + top_radius) / 2.0 - wall / 2.0  # handle ends sink into the wall
    if handle == "round":
        # An arc through the two attachment points and the outermost point.
        half = span / 2.0
        depth = radius + reach - rim
        arc_radius = (half * half + depth * depth) / (2.0 * depth)
        centre_x = radius + reach - arc_radius
        limit = math.atan2(half, rim - centre_x)
        angles = np.linspace(-limit, limit, 9)
        path = np.stack(
            [centre_x + arc_radius * np.cos(angles), np.zeros(9), arc_radius * np.sin(angles)], 1
        )
        pieces += translate(tube_pieces(path, tube, 12), (0.0, 0.0, centre_z))
    elif handle == "square":
        thick = 2.0 * tube
        outer_x = radius + reach
        pieces.append(box_points((thick, thick, span + thick), (outer_x - tube, 0.0, centre_z)))
        arm = outer_x - thick - rim
        for sign in (-1.0, 1.0):
            pieces.append(
                box_points(
                    (arm, thick, thick), (rim + arm / 2.0, 0.0, centre_z + sign * span / 2.0)
                )
            )
    else:
        raise ValueError(f"object {p.object_name!r}: handle {handle!r} not in round, square, none")
    return pieces


def _bowl(p: Params, rng: np.random.Generator) -> list[Points]:
    """A rounded bowl: the outer profile is a quarter-ellipse from a foot to the rim."""
    rim, height, foot = p("rim_radius_m"), p("height_m"), p("foot_radius_m")
    wall, base = p("wall_m"), p("base_m")
    rings = int(p("profile_segments", 3))
    t = np.linspace(0.0, math.pi / 2.0, rings + 1)
    profile = np.stack([foot + (rim - foot) * np.sin(t), height * (1.0 - np.cos(t))], axis=1)
    return revolved_shell_pieces(profile, wall, int(p("sectors", 12)), base)


def _plate(p: Params, rng: np.random.Generator) -> list[Points]:
    """A flat disc with a raised, flared rim ring."""
    radius, thick = p("radius_m"), p("thickness_m")
    rim_height, rim_width = p("rim_height_m"), p("rim_width_m")
    inner = radius - rim_width
    # The disc reaches under the rim ring's foot so that the two overlap and fuse.
    pieces = [frustum_points(inner + thick, inner + thick, 0.0, thick, 64)]
    profile = [[inner, 0.0], [radius, rim_height]]
    pieces += revolved_shell_pieces(profile, thick, int(p("sectors", 16)))
    return pieces


def _ring(p: Params, rng: np.random.Generator) -> list[Points]:
    """A torus (donut, bangle): a closed tube around z."""
    radius, tube = p("radius_m"), p("tube_radius_m")
    segments = int(p("segments", 16))
    path = arc_path(radius, 0.0, 2.0 * math.pi * (1.0 - 1.0 / segments), segments, "xy")
    return tube_pieces(path, tube, 16, closed=True)


def _arc(p: Params, rng: np.random.Generator) -> list[Points]:
    """An open tube arc (a C-shaped handle or headband): the tube along part of a circle."""
    radius, tube, arc_deg = p("radius_m"), p("tube_radius_m"), p("arc_deg")
    segments = int(p("segments", 10))
    half = math.radians(arc_deg) / 2.0
    path = arc_path(radius, math.pi / 2 - half, math.pi / 2 + half, segments + 1, "xy")
    return tube_pieces(path, tube, 16)


def _annulus(p: Params, rng: np.random.Generator) -> list[Points]:
    """A tape roll or a washer: a thick ring of rectangular cross-section."""
    outer, inner, height = p("outer_radius_m"), p("inner_radius_m"), p("height_m")
    return revolved_shell_pieces(
        [[outer, 0.0], [outer, height]], outer - inner, int(p("sectors", 12))
    )


def _boxes(p: Params, rng: np.random.Generator) -> list[Points]:
    """A union of boxes: hammer, T, L, U, frames, crosses, trays, baskets.

    ``boxes`` is a list of ``[sx, sy, sz, cx, cy, cz]`` (full sizes and centre).
    """
    return [box_points(tuple(b[:3]), tuple(b[3:6])) for b in p("boxes")]


def _open_box(p: Params, rng: np.random.Generator) -> list[Points]:
    """A tray or a basket: a floor and four walls, open on top."""
    sx, sy, sz = p("size_m")
    wall, floor = p("wall_m"), p("floor_m")
    wall_height = sz - floor
    zc = floor + wall_height / 2.0
    return [
        box_points((sx, sy, floor), (0.0, 0.0, floor / 2.0)),
        box_points((sx, wall, wall_height), (0.0, (sy - wall) / 2.0, zc)),
        box_points((sx, wall, wall_height), (0.0, -(sy - wall) / 2.0, zc)),
        box_points((wall, sy - 2 * wall, wall_height), ((sx - wall) / 2.0, 0.0, zc)),
        box_points((wall, sy - 2 * wall, wall_height), (-(sx - wall) / 2.0, 0.0, zc)),
    ]


def _mallet(p: Params, rng: np.random.Generator) -> list[Points]:
    """A hammer or mallet: a handle cylinder (along z) under a head (box or cylinder, along x)."""
    handle_radius, handle_length = p("handle_radius_m"), p("handle_length_m")
    head_size = tuple(p("head_size_m"))  # (length along x, width, height)
    head = p("head", "box")
    pieces = [frustum_points(handle_radius, handle_radius, 0.0, handle_length, 24)]
    top = handle_length + 0.3 * head_size[2]  # the handle enters the head by a fifth
    if head == "box":
        pieces.append(box_points(head_size, (0.0, 0.0, top)))
    elif head == "cylinder":
        pieces += rotate(
            [
                frustum_points(
                    head_size[1] / 2, head_size[1] / 2, -head_size[0] / 2, head_size[0] / 2, 32
                )
            ],
            "y",
            90.0,
        )
        pieces[-1] = pieces[-1] + np.array([0.0, 0.0, top])
    else:
        raise ValueError(f"object {p.object_name!r}: head {head!r} not in box, cylinder")
    return pieces


def _drill(p: Params, rng: np.random.Generator) -> list[Points]:
    """A power-drill-like shape: a horizontal body cylinder, a grip box below it, a chuck."""
    body_radius, body_length = p("body_radius_m"), p("body_length_m")
    grip = tuple(p("grip_size_m"))
    chuck_radius, chuck_length = p("chuck_radius_m"), p("chuck_length_m")
    body = rotate([frustum_points(body_radius, body_radius, 0.0, body_length, 32)], "y", 90.0)
    chuck = rotate(
        [
            frustum_points(
                chuck_radius, chuck_radius * 0.7, body_length, body_length + chuck_length, 24
            )
        ],
        "y",
        90.0,
    )
    grip_piece = box_points(grip, (grip[0] / 2.0 + 0.01, 0.0, -grip[2] / 2.0 - body_radius * 0.6))
    battery = box_points(
        (grip[0] * 1.6, grip[1] * 1.3, 0.025),
        (grip[0] / 2.0 + 0.01, 0.0, -grip[2] - body_radius * 0.6 - 0.0125),
    )
    return body + chuck + [grip_piece, battery]


def _wedge(p: Params, rng: np.random.Generator) -> list[Points]:
    """A triangular prism (door stop) from its length, width and height."""
    length, width, height = p("length_m"), p("width_m"), p("height_m")
    triangle = np.array([[0.0, 0.0], [length, 0.0], [0.0, height]])  # in the x-z plane
    pts = prism_points(triangle, -width / 2.0, width / 2.0)  # extruded along "z" = y
    return [pts[:, [0, 2, 1]]]


def _sector(p: Params, rng: np.random.Generator) -> list[Points]:
    """A cheese wedge: a circular sector prism (angle < 180 deg, so convex)."""
    radius, angle_deg, height = p("radius_m"), p("angle_deg"), p("height_m")
    if not 0.0 < angle_deg < 180.0:
        raise ValueError(f"object {p.object_name!r}: angle_deg {angle_deg} not in (0, 180)")
    a = math.radians(angle_deg)
    n = _arc_count(0.0, a)
    arc = ring_points(radius, 0.0, 0.0, a, n)[:, :2]
    return [prism_points(np.concatenate([[[0.0, 0.0]], arc]), 0.0, height)]


def _prism(p: Params, rng: np.random.Generator) -> list[Points]:
    """A regular k-gon prism (a hex nut blank, a triangular prism)."""
    radius, sides, height = p("radius_m"), int(p("sides")), p("height_m")
    angles = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    polygon = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return [prism_points(polygon, 0.0, height)]


def _pebble(p: Params, rng: np.random.Generator) -> list[Points]:
    """A seeded random convex stone: the hull of jittered ellipsoid points."""
    radii = np.asarray(p("radii_m"), dtype=np.float64)
    jitter = p("jitter", 0.15)
    points = ellipsoid_points(tuple(radii))
    points *= 1.0 + jitter * (rng.random((len(points), 1)) - 0.5)
    return [points]


def _potato(p: Params, rng: np.random.Generator) -> list[Points]:
    """A seeded lumpy blob: several random ellipsoids along a bent chain (non-convex)."""
    count, size = int(p("lumps")), p("lump_radius_m")
    step = p("step_m")
    centre = np.zeros(3)
    pieces = []
    direction = np.array([1.0, 0.0, 0.0])
    for _ in range(count):
        radii = size * (0.75 + 0.5 * rng.random(3))
        pieces.append(ellipsoid_points(tuple(radii), tuple(centre)))
        turn = rng.normal(size=3) * 0.6
        direction = direction + turn
        direction /= np.linalg.norm(direction)
        centre = centre + step * direction
    return pieces


GENERATORS: dict[str, Callable[[Params, np.random.Generator], list[Points]]] = {
    "box": _box,
    "cylinder": _cylinder,
    "bottle": _bottle,
    "ellipsoid": _ellipsoid,
    "pear": _pear,
    "capsule": _capsule,
    "banana": _banana,
    "handled_stick": _handled_stick,
    "mug": _mug,
    "bowl": _bowl,
    "plate": _plate,
    "ring": _ring,
    "arc": _arc,
    "annulus": _annulus,
    "boxes": _boxes,
    "open_box": _open_box,
    "mallet": _mallet,
    "drill": _drill,
    "wedge": _wedge,
    "sector": _sector,
    "prism": _prism,
    "pebble": _pebble,
    "potato": _potato,
}


def generate_pieces(
    object_name: str, kind: str, params: Mapping[str, Any], seed: int = 0
) -> list[Points]:
    """Convex pieces of one generated object (object frame not yet centred).

    Raises:
        ValueError: unknown kind, or unknown / missing parameters (naming them).
    """
    if kind not in GENERATORS:
        raise ValueError(
            f"object {object_name!r}: unknown generator kind {kind!r}; valid: {sorted(GENERATORS)}"
        )
    checked = Params(object_name, kind, params)
    pieces = GENERATORS[kind](checked, np.random.default_rng(seed))
    checked.finish()
    return [np.asarray(piece, dtype=np.float64) for piece in pieces]


def union_mesh(pieces: list[Points]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Watertight triangle mesh (vertices (V, 3), faces (F, 3)) of the union of the pieces.

    Each piece is grown by :data:`FUSE_OFFSET_M` first (see the module docstring).
    """
    import manifold3d

    d = FUSE_OFFSET_M
    corners = np.array([[x, y, z] for x in (-d, d) for y in (-d, d) for z in (-d, d)])
    solids = [
        manifold3d.Manifold.hull_points((piece[:, None, :] + corners[None]).reshape(-1, 3))
        for piece in pieces
    ]
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    # Merge the near-coplanar sliver triangles the growth leaves at piece seams.
    union = union.simplify(d / 2.0)
    mesh = union.to_mesh64() if hasattr(union, "to_mesh64") else union.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return vertices, faces
