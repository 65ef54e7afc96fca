"""Hand-object contacts at a simulator state, as sets of Gonzalez zones.

Two modes:

- **geometric** (the one scoring uses, as the authors' code does, docs/sources.md#ref-tc): dense
  handprint points within ``contact_distance_m`` (5 mm, the authors' contact_threshold) of the
  object surface, or inside it, give the achieved zones. The ``aligned`` variant replaces the
  distance by the aligned distance D = exp(gamma (1 - cos)) |d| (gamma = 2, docs/sources.md#ref-aligned-distance),
  with cos the cosine between the hand normal and the inward object normal, so a point
  whose surface faces away from the object does not count.
- **mujoco**: MuJoCo's own hand-object contacts, each mapped to the zone of the nearest dense
  handprint point of the touching body (for checking the geometric mode).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.hands.handprint import Handprint
from cotograsp_gym.objects.spec import ObjectSpec
from cotograsp_gym.sim.scene import GraspScene

CONTACT_DISTANCE_M = 0.005  # the authors' contact_threshold (topology_compliance.py), 5 mm
ALIGNED_GAMMA = 2.0  # the authors' aligned distance gamma (custom_bps.py), paper eq. (1)


@dataclass(frozen=True)
class ContactConfig:
    """How achieved zones are read off a state.

    Attributes:
        contact_distance_m: a handprint point within this distance of the surface touches.
        mode: "distance" (plain signed distance) or "aligned" (aligned distance).
        aligned_gamma: gamma of the aligned distance.
    """

    contact_distance_m: float = CONTACT_DISTANCE_M
    mode: Literal["distance", "aligned"] = "distance"
    aligned_gamma: float = ALIGNED_GAMMA

    def __post_init__(self) -> None:
        if not (np.isfinite(self.contact_distance_m) and self.contact_distance_m > 0):
            raise ValueError(f"contact_distance_m must be > 0, got {self.contact_distance_m!r}")
        if self.mode not in ("distance", "aligned"):
            raise ValueError(f"mode must be 'distance' or 'aligned', got {self.mode!r}")


def handprint_in_object_frame(
    scene: GraspScene, data: mujoco.MjData, handprint: Handprint
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Posed handprint points and normals in the object frame at ``data``'s kinematics.

    Returns:
        points (N, 3) and normals (N, 3).
    """
    rotation = data.xmat[scene.hand_bodies].reshape(-1, 3, 3)[handprint.body_index]
    position = data.xpos[scene.hand_bodies][handprint.body_index]
    points = np.einsum("nij,nj->ni", rotation, handprint.points_body_m) + position
    normals = np.einsum("nij,nj->ni", rotation, handprint.normals_body)
    object_rotation = data.xmat[scene.object_body].reshape(3, 3)
    object_position = data.xpos[scene.object_body]
    return (points - object_position) @ object_rotation, normals @ object_rotation


def _body_groups(handprint: Handprint) -> list[tuple[int, NDArray[np.int64], NDArray[np.float64], float]]:
    """Per body: (body index, point rows, centre (3,) body frame, radius m) of its points."""
    cached = _BODY_GROUPS.get(id(handprint))
    if cached is not None and cached[0] is handprint:
        return cached[1]
    groups = []
    for body in np.unique(handprint.body_index):
        rows = np.flatnonzero(handprint.body_index == body)
        points = handprint.points_body_m[rows]
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        radius = float(np.linalg.norm(points - centre, axis=1).max())
        groups.append((int(body), rows, centre, radius))
    _BODY_GROUPS[id(handprint)] = (handprint, groups)
    return groups


_BODY_GROUPS: dict[int, tuple[Handprint, list]] = {}


def geometric_zones(
    scene: GraspScene,
    data: mujoco.MjData,
    obj: ObjectSpec,
    handprint: Handprint,
    config: ContactConfig = ContactConfig(),
) -> frozenset[int]:
    """Zones whose handprint points touch the object at ``data`` (kinematics must be current).

    Bodies whose points all lie farther than the contact reach from the object's bounding
    box are skipped before any point is posed (a bounding sphere per body).
    """
    reach = obj.half_extent_m + config.contact_distance_m * (
        np.exp(2.0 * config.aligned_gamma) if config.mode == "aligned" else 1.0
    )
    object_rotation = data.xmat[scene.object_body].reshape(3, 3)
    object_position = data.xpos[scene.object_body]
    points_list, normals_list, zones_list = [], [], []
    for body, rows, centre, radius in _body_groups(handprint):
        model_body = scene.hand_bodies[body]
        rotation = data.xmat[model_body].reshape(3, 3)
        to_object = object_rotation.T @ rotation  # body frame -> object frame
        offset = object_rotation.T @ (data.xpos[model_body] - object_position)
        if np.any(np.abs(to_object @ centre + offset) > reach + radius):
            continue
        points = handprint.points_body_m[rows] @ to_object.T + offset
        near = np.all(np.abs(points) <= reach, axis=1)
        if not near.any():
            continue
        points_list.append(points[near])
        normals_list.append(handprint.normals_body[rows][near] @ to_object.T)
        zones_list.append(handprint.zone[rows][near])
    if not points_list:
        return frozenset()
    points, normals, zones = map(np.concatenate, (points_list, normals_list, zones_list))
    distance = obj.signed_distance_m(points)
    if config.mode == "aligned":
        object_normals = obj.surface_normals_at(points)
        cosine = -np.sum(normals * object_normals, axis=1)
        distance = np.exp(config.aligned_gamma * (1.0 - cosine)) * np.abs(distance)
    touching = zones[distance <= config.contact_distance_m]
    return frozenset(int(z) for z in np.unique(touching) if z > 0)


def geometric_zones_batch(
    scene: GraspScene,
    xpos: NDArray[np.float64],
    xmat: NDArray[np.float64],
    obj: ObjectSpec,
    handprint: Handprint,
    config: ContactConfig = ContactConfig(),
) -> list[frozenset[int]]:
    """:func:`geometric_zones` of S states at once, from their body poses (the same sets).

    Per hand body, one array pass over all states: a body whose bounding sphere is out of
    reach of the object's box is skipped for that state (as in :func:`geometric_zones`), the
    others' points are moved into the object frame coordinate by coordinate (contiguous
    (S, N_body) arrays: a (N, 3) layout with its short last axis is ~3x slower in numpy)
    and those outside the object's box are dropped; then one signed-distance query takes
    every remaining point of every state.

    Args:
        scene: the compiled scene the poses come from.
        xpos: (S, nbody, 3) world body positions (``MjData.xpos`` per state).
        xmat: (S, nbody, 3, 3) world body orientations.
        obj: the object (its SDF answers the distance query).
        handprint: dense handprint (points and normals in body frames, zones).
        config: contact rule.

    Returns:
        S zone sets, in order.
    """
    n_states = len(xpos)
    reach = obj.half_extent_m + config.contact_distance_m * (
        np.exp(2.0 * config.aligned_gamma) if config.mode == "aligned" else 1.0
    )
    object_rotation_t = np.swapaxes(xmat[:, scene.object_body], 1, 2)  # (S, 3, 3)
    object_position = xpos[:, scene.object_body]  # (S, 3)
    columns = _body_columns(handprint)
    points_list, normals_list, zones_list, state_list = [], [], [], []
    for (body, rows, centre, radius), body_points in zip(_body_groups(handprint), columns):
        model_body = scene.hand_bodies[body]
        to_object = object_rotation_t @ xmat[:, model_body]  # (S, 3, 3) body -> object frame
        offset = np.einsum("sij,sj->si", object_rotation_t, xpos[:, model_body] - object_position)
        centre_object = np.einsum("sij,j->si", to_object, centre) + offset
        states = np.flatnonzero(np.all(np.abs(centre_object) <= reach + radius, axis=1))
        if len(states) == 0:
            continue
        rotation, shift = to_object[states], offset[states]
        coordinates, inside = [], None
        for axis in range(3):  # (n_states, N_body) each
            value = shift[:, axis, None] + rotation[:, axis, 0, None] * body_points[0]
            value += rotation[:, axis, 1, None] * body_points[1]
            value += rotation[:, axis, 2, None] * body_points[2]
            near = np.abs(value) <= reach[axis]
            inside = near if inside is None else inside & near
            coordinates.append(value)
        which_state, which_row = np.nonzero(inside)
        if len(which_state) == 0:
            continue
        points_list.append(np.stack([c[which_state, which_row] for c in coordinates], axis=1))
        if config.mode == "aligned":
            normals_list.append(np.einsum("nij,nj->ni", rotation[which_state], handprint.normals_body[rows][which_row]))
        zones_list.append(handprint.zone[rows][which_row])
        state_list.append(states[which_state])
    touched = np.zeros((n_states, int(handprint.zone.max()) + 1), dtype=bool)
    if points_list:
        points, zones, state_of = map(np.concatenate, (points_list, zones_list, state_list))
        distance = obj.signed_distance_m(points)
        if config.mode == "aligned":
            normals = np.concatenate(normals_list)
            object_normals = obj.surface_normals_at(points)
            cosine = -np.sum(normals * object_normals, axis=1)
            distance = np.exp(config.aligned_gamma * (1.0 - cosine)) * np.abs(distance)
        hit = distance <= config.contact_distance_m
        touched[state_of[hit], zones[hit]] = True
    touched[:, 0] = False  # zone 0: points outside every zone
    return [frozenset(int(z) for z in np.flatnonzero(row)) for row in touched]


def _body_columns(handprint: Handprint) -> list[NDArray[np.float64]]:
    """Per body group (:func:`_body_groups` order): its points as a (3, N_body) array."""
    cached = _BODY_COLUMNS.get(id(handprint))
    if cached is not None and cached[0] is handprint:
        return cached[1]
    columns = [np.ascontiguousarray(handprint.points_body_m[rows].T) for _, rows, _, _ in _body_groups(handprint)]
    _BODY_COLUMNS[id(handprint)] = (handprint, columns)
    return columns


_BODY_COLUMNS: dict[int, tuple[Handprint, list]] = {}


@dataclass(frozen=True)
class HandContacts:
    """MuJoCo's hand-object contacts at one state, each on the hand body it touches with.

    Attributes:
        bodies: (C,) model body ids of the touching hand bodies.
        points_body_m: (C, 3) contact points in those bodies' frames.
    """

    bodies: NDArray[np.int64]
    points_body_m: NDArray[np.float64]


def hand_object_contacts(scene: GraspScene, data: mujoco.MjData) -> HandContacts:
    """The hand-object contacts of ``data`` (after mj_forward or a step) that touch or
    penetrate (distance <= 0), in the touching hand body's frame."""
    hand_geoms, object_geoms = set(scene.hand_geoms.tolist()), set(scene.object_geoms.tolist())
    bodies, points = [], []
    for c in range(data.ncon):
        contact = data.contact[c]
        pair = {int(contact.geom1), int(contact.geom2)}
        hand_side = pair & hand_geoms
        if not hand_side or not pair & object_geoms or contact.dist > 0.0:
            continue
        body = int(scene.model.geom_bodyid[hand_side.pop()])
        bodies.append(body)
        points.append(data.xmat[body].reshape(3, 3).T @ (contact.pos - data.xpos[body]))
    return HandContacts(np.array(bodies, dtype=np.int64), np.array(points, dtype=np.float64).reshape(-1, 3))


def contact_zones(contacts: HandContacts, scene: GraspScene, handprint: Handprint) -> frozenset[int]:
    """Zones of hand-object contacts: each takes the zone of the nearest dense handprint
    point on its body (none if the body has no point, or the point is in no zone)."""
    body_of_point = scene.hand_bodies[handprint.body_index]
    zones = set()
    for body, local in zip(contacts.bodies, contacts.points_body_m):
        on_body = np.flatnonzero(body_of_point == body)
        if len(on_body) == 0:
            continue
        nearest = on_body[np.argmin(np.sum((handprint.points_body_m[on_body] - local) ** 2, axis=1))]
        if handprint.zone[nearest] > 0:
            zones.add(int(handprint.zone[nearest]))
    return frozenset(zones)


def mujoco_contact_zones(
    scene: GraspScene, data: mujoco.MjData, handprint: Handprint
) -> frozenset[int]:
    """Zones of MuJoCo's hand-object contacts at ``data`` (after mj_forward or a step).

    Each contact point is expressed in the touching hand body's frame and takes the zone of
    the nearest dense handprint point on that body (0 if the body has none).
    """
    return contact_zones(hand_object_contacts(scene, data), scene, handprint)


def _deepest_penetration_m(data: mujoco.MjData, geoms_a: set[int], geoms_b: set[int]) -> float:
    """Deepest penetration among MuJoCo's contacts at ``data`` between a geom of ``geoms_a``
    and one of ``geoms_b`` (0 if none)."""
    depth = 0.0
    for c in range(data.ncon):
        contact = data.contact[c]
        g1, g2 = int(contact.geom1), int(contact.geom2)
        if (g1 in geoms_a and g2 in geoms_b) or (g2 in geoms_a and g1 in geoms_b):
            depth = max(depth, -float(contact.dist))
    return depth


def hand_object_penetration_m(scene: GraspScene, data: mujoco.MjData) -> float:
    """Deepest hand-object penetration among MuJoCo's contacts at ``data`` (0 if none)."""
    return _deepest_penetration_m(data, set(scene.hand_geoms.tolist()), set(scene.object_geoms.tolist()))


def hand_table_penetration_m(scene: GraspScene, data: mujoco.MjData) -> float:
    """Deepest hand-table penetration among MuJoCo's contacts at ``data`` (0 if none or no
    table)."""
    if scene.table_geom is None:
        return 0.0
    return _deepest_penetration_m(data, set(scene.hand_geoms.tolist()), {scene.table_geom})
def hand_object_geom_distances(
    scene: GraspScene, data: mujoco.MjData, distance_m: float
) -> Iterator[tuple[int, int, float, NDArray[np.float64]]]:
    """``mj_geomDistance`` of the hand-object geom pairs of ``data`` (after ``mj_kinematics``
    or later) whose bounding spheres are within ``distance_m`` of each other.

    ``mj_geomDistance`` caps a distance at ``distance_m``: a pair yielded with exactly that
    distance (and a zero ``fromto``) is farther apart.

    Yields:
        (hand geom, object geom, signed distance in metres (negative: penetrating), (6,)
        ``fromto``: the nearest point on the hand geom, then on the object geom).
    """
    model = scene.model
    radius = model.geom_rbound
    fromto = np.zeros(6)
    for hand_geom in scene.hand_geoms:
        hand_geom = int(hand_geom)
        for object_geom in scene.object_geoms:
            object_geom = int(object_geom)
            gap = np.linalg.norm(data.geom_xpos[hand_geom] - data.geom_xpos[object_geom])
            if gap - radius[hand_geom] - radius[object_geom] > distance_m:
                continue
            distance = mujoco.mj_geomDistance(model, data, hand_geom, object_geom, distance_m, fromto)
            yield hand_geom, object_geom, float(distance), fromto.copy()


def hand_object_within(scene: GraspScene, data: mujoco.MjData, distance_m: float) -> bool:
    """Whether some hand geom is closer than ``distance_m`` (> 0) to the object at ``data``
    (after ``mj_kinematics`` or later)."""
    return any(distance < distance_m for _, _, distance, _ in hand_object_geom_distances(scene, data, distance_m))


def max_hand_object_force_n(scene: GraspScene, data: mujoco.MjData) -> float:
    """Largest hand-object contact force magnitude at ``data`` (after mj_forward)."""
    hand_geoms, object_geoms = set(scene.hand_geoms.tolist()), set(scene.object_geoms.tolist())
    force = np.zeros(6)
    largest = 0.0
    for c in range(data.ncon):
        contact = data.contact[c]
        g1, g2 = int(contact.geom1), int(contact.geom2)
        if (g1 in hand_geoms and g2 in object_geoms) or (g2 in hand_geoms and g1 in object_geoms):
            mujoco.mj_contactForce(scene.model, data, c, force)
            largest = max(largest, float(np.linalg.norm(force[:3])))
    return largest


def max_hand_link_net_force_n(scene: GraspScene, data: mujoco.MjData) -> float:
    """Largest net contact force on one hand link at ``data`` (after mj_forward): every
    contact of the link (with the object or another link) summed as a world-frame vector,
    as Isaac Gym's net contact force tensor reads it (docs/sources.md#isaac-protocol)."""
    model = scene.model
    hand_bodies = {int(model.geom_bodyid[g]) for g in scene.hand_geoms}
    net = {body: np.zeros(3) for body in hand_bodies}
    local = np.zeros(6)
    for c in range(data.ncon):
        contact = data.contact[c]
        b1, b2 = int(model.geom_bodyid[contact.geom1]), int(model.geom_bodyid[contact.geom2])
        if b1 not in net and b2 not in net:
            continue
        mujoco.mj_contactForce(model, data, c, local)
        # the contact frame's rows are its axes in world coordinates; the force acts on geom2
        world = contact.frame.reshape(3, 3).T @ local[:3]
        if b2 in net:
            net[b2] += world
        if b1 in net:
            net[b1] -= world
    return max((float(np.linalg.norm(f)) for f in net.values()), default=0.0)


def held_zones(per_direction: list[frozenset[int]], min_share: float = 0.5) -> frozenset[int]:
    """Post-physics zones: those touching at the end of at least ``min_share`` of the directions.

    The authors' code shakes one trajectory and reads the contacts at its end (docs/sources.md#ref-tc);
    our six directions run in parallel from the same settled state, so the "end of the
    shake" is six states. A zone counts if it touches in at least half of them (a majority,
    so one direction that pulls a finger away does not erase it, and one that pushes a
    finger on does not add it).
    """
    if not per_direction:
        return frozenset()
    counts: dict[int, int] = {}
    for zones in per_direction:
        for zone in zones:
            counts[zone] = counts.get(zone, 0) + 1
    needed = min_share * len(per_direction)
    return frozenset(z for z, n in counts.items() if n >= needed)
