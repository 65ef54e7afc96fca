"""Hands: the ``hands/<id>/`` folders, their MJCF and their contact-zone data.

A hand folder holds ``hand.toml`` (model source, frame conventions, joint order, special
poses, handprint palmar-side filters, load-time model edits), ``zones.toml`` (the Gonzalez
zones and the half-space rules that label the collision surfaces), ``topologies.toml`` (the
hand's template library: zones per contact topology) and a ``README.md``.

:func:`load_hand` returns a frozen :class:`HandSpec`. The hand's MJCF is loaded as an
``MjSpec`` here (the only place that edits a hand model); scenes attach the hand's palm
subtree with :meth:`HandSpec.attach`. The palm frame is the hand frame: a grasp's (R, t) is
the palm pose in the object frame.

Run ``python -m cotograsp_gym hands show shadow --out shadow.png`` to draw a labelled handprint.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym._toml import load_toml
from cotograsp_gym.errors import (
    AssetNotFoundError,
    HandDataError,
    UnknownHandError,
    UnknownTopologyError,
)
from cotograsp_gym.paths import gymnasium_robotics_hand_dir, hands_dir
from cotograsp_gym.taxonomy import get_topology

_UPSTREAM_MODEL_DIRS = {"gymnasium_robotics": gymnasium_robotics_hand_dir}
REQUIRED_FILES = ("hand.toml", "zones.toml", "topologies.toml", "planning.toml", "README.md")


@dataclass(frozen=True)
class Zone:
    """One Gonzalez contact zone of a hand (index 1..n; 0 means no zone)."""

    index: int
    name: str
    description: str


@dataclass(frozen=True, eq=False)
class PlanningFacts:
    """What the planners need to know about a hand (``hands/<id>/planning.toml``).

    Attributes:
        palm_zones: Gonzalez's palm zones (the DFC "digits" candidates leave them out).
        palm_offset_m: how far outside the object's convex hull palm poses put the palm
            reference point (reference 6.3).
        distal_centre_m: (3,) centre of the ball truncating a distal sub-workspace, palm frame
            (reference 6.2).
        distal_radius_m: that ball's radius.
        distal_min_height_m: the lowest height along the finger axis a distal sub-workspace keeps.
        dfc_self_penetration_weight: DexGraspNet's w_spen for this hand.
        dfc_starting_temperature: DexGraspNet's annealing T_0 for this hand.
    """

    palm_zones: frozenset[int]
    palm_offset_m: float
    distal_centre_m: NDArray[np.float64]
    distal_radius_m: float
    distal_min_height_m: float
    dfc_self_penetration_weight: float
    dfc_starting_temperature: float


def _planning_facts(data: Mapping[str, Any], zone_indices: set[int], source: str) -> PlanningFacts:
    try:
        facts = PlanningFacts(
            palm_zones=frozenset(int(z) for z in data["palm_zones"]),
            palm_offset_m=float(data["palm_offset_m"]),
            distal_centre_m=np.asarray(data["distal_filter"]["centre_m"], dtype=np.float64),
            distal_radius_m=float(data["distal_filter"]["radius_m"]),
            distal_min_height_m=float(data["distal_filter"]["min_height_m"]),
            dfc_self_penetration_weight=float(data["dfc"]["self_penetration_weight"]),
            dfc_starting_temperature=float(data["dfc"]["starting_temperature"]),
        )
    except (KeyError, TypeError, ValueError) as error:
        raise HandDataError(f"{source}: missing or malformed entry ({error})") from error
    if facts.distal_centre_m.shape != (3,) or not facts.palm_zones <= zone_indices:
        raise HandDataError(f"{source}: distal_filter.centre_m must be 3 numbers and palm_zones defined zones")
    return facts


@dataclass(frozen=True)
class HalfSpaceRule:
    """Points of ``bodies`` where every row [a, b, c, d] of ``where`` gives a.x + d >= 0.

    Attributes:
        bodies: body names the rule applies to.
        where: (K, 4) half-space rows in body-local metres; K = 0 matches every point.
        zone: the zone a labelling rule assigns; None for a palmar-side filter.
    """

    bodies: tuple[str, ...]
    where: NDArray[np.float64]
    zone: int | None = None

    def matches(self, points_body_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N, 3) body-local points -> (N,) bool."""
        if len(self.where) == 0:
            return np.ones(len(points_body_m), dtype=bool)
        values = points_body_m @ self.where[:, :3].T + self.where[:, 3]
        return np.all(values >= 0.0, axis=1)


def _rules(entries: Sequence[Mapping[str, Any]], *, zoned: bool, source: str) -> tuple[HalfSpaceRule, ...]:
    rules = []
    for entry in entries:
        where = np.asarray(entry.get("where", []), dtype=np.float64).reshape(-1, 4)
        if not entry.get("bodies"):
            raise HandDataError(f"{source}: a rule without bodies: {entry}")
        rules.append(
            HalfSpaceRule(
                bodies=tuple(entry["bodies"]),
                where=where,
                zone=int(entry["zone"]) if zoned else None,
            )
        )
    return tuple(rules)


@dataclass(frozen=True, eq=False)
class HandSpec:
    """A hand: model source, conventions, joints, zones and template library.

    Attributes:
        id: folder name ("shadow", "allegro").
        folder: the hand folder inside the installed ``hands`` package.
        palm_body: name of the palm body (the hand frame).
        palm_normal: (3,) unit vector out of the palm, palm frame.
        finger_axis: (3,) direction of the straight fingers, palm frame.
        palm_contact_point_m: (3,) reference point on the palm, palm frame.
        joint_names: MJCF joint names in the order of the joint vector Q.
        zones: the hand's zones, index 1..n_zones.
        zone_rules: labelling rules, applied in order (later ones overwrite).
        palmar_filters: one filter per body group selecting the palmar side.
        library: topology id -> sorted zone indices (the hand's templates).
        library_index: topology id -> per-hand class index 0..len(library)-1.
        planning: the facts the planners use (:class:`PlanningFacts`).
        closing_direction: (n_joints,) +1 / -1 where increasing / decreasing the angle closes
            the hand onto an object, 0 for joints the squeeze rule leaves alone.
    """

    id: str
    name: str
    side: str
    folder: Path
    model: str
    palm_body: str
    palm_normal: NDArray[np.float64]
    finger_axis: NDArray[np.float64]
    palm_contact_point_m: NDArray[np.float64]
    joint_names: tuple[str, ...]
    pose_table: Mapping[str, Mapping[str, float]]
    zones: tuple[Zone, ...]
    zone_rules: tuple[HalfSpaceRule, ...]
    palmar_filters: tuple[HalfSpaceRule, ...]
    library: Mapping[str, tuple[int, ...]]
    library_index: Mapping[str, int]
    model_edits: Mapping[str, Any]
    closing_direction: NDArray[np.float64]
    planning: PlanningFacts

    # ----------------------------------------------------------------------------- model

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_zones(self) -> int:
        return len(self.zones)

    def _model_path(self) -> Path:
        if ":" in self.model:
            package, file_name = self.model.split(":", 1)
            if package not in _UPSTREAM_MODEL_DIRS:
                raise HandDataError(
                    f"hand {self.id}: unknown model package {package!r}; "
                    f"known: {sorted(_UPSTREAM_MODEL_DIRS)}"
                )
            path = _UPSTREAM_MODEL_DIRS[package]() / file_name
        else:
            path = self.folder / self.model
        if not path.is_file():
            raise AssetNotFoundError(f"hand {self.id}: model file {path} not found")
        return path

    def source_spec(self) -> mujoco.MjSpec:
        """A fresh ``MjSpec`` of the hand's MJCF with the folder's ``[model_edits]`` applied."""
        spec = mujoco.MjSpec.from_file(str(self._model_path()))
        edits = self.model_edits
        for kind, finder in (
            ("delete_tendons", spec.tendon),
            ("delete_actuators", spec.actuator),
            ("delete_sensors", spec.sensor),
            ("delete_joints", spec.joint),
        ):
            for name in edits.get(kind, []):
                element = finder(name)
                if element is None:
                    raise HandDataError(f"hand {self.id}: {kind} names {name!r}, absent from the MJCF")
                spec.delete(element)
        for name in edits.get("disable_collision_geoms", []):
            geom = spec.geom(name)
            if geom is None:
                raise HandDataError(f"hand {self.id}: no geom {name!r} to disable")
            geom.contype = 0
            geom.conaffinity = 0
        for actuator in edits.get("add_position_actuators", []):
            if spec.joint(actuator["joint"]) is None:
                raise HandDataError(f"hand {self.id}: no joint {actuator['joint']!r} to actuate")
            added = spec.add_actuator(
                name=actuator["name"],
                target=actuator["joint"],
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
            )
            kp = float(actuator["kp"])
            added.set_to_position(kp=kp)
            joint_range = spec.joint(actuator["joint"]).range
            added.ctrlrange = list(joint_range)
            added.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            added.forcerange = list(actuator["forcerange"])
            added.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        if spec.body(self.palm_body) is None:
            raise HandDataError(f"hand {self.id}: palm body {self.palm_body!r} not in the MJCF")
        return spec

    @property
    def prefix(self) -> str:
        """Prefix of every hand element's name in compiled models ("shadow/")."""
        return f"{self.id}/"

    def model_name(self, name: str) -> str:
        """Name of a hand element (as written in the hand folder) inside a compiled model."""
        return self.prefix + name

    def attach(self, parent: mujoco.MjSpec, frame: mujoco.MjsFrame) -> mujoco.MjsBody:
        """Attach the palm subtree to ``frame`` of ``parent`` (palm frame = frame); returns it.

        Tendons, actuators, pairs, excludes and sensors of the subtree come along, names
        prefixed with :attr:`prefix`. Physics options of the hand MJCF do not: ``parent`` sets
        them (the hand's own option and size values are overwritten by the parent's first, so
        MuJoCo reports no attach conflict).
        """
        source = self.source_spec()
        _match_settings(source, parent)
        palm = source.body(self.palm_body)
        palm.pos = [0.0, 0.0, 0.0]
        palm.quat = [1.0, 0.0, 0.0, 0.0]
        palm.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        return frame.attach_body(palm, self.prefix, "")

    def standalone_spec(self) -> mujoco.MjSpec:
        """Spec of the hand alone, palm fixed at the world origin (kinematics, figures)."""
        spec = mujoco.MjSpec()
        spec.compiler.autolimits = True
        spec.option.gravity = [0.0, 0.0, 0.0]
        self.attach(spec, spec.worldbody.add_frame())
        return spec

    @cached_property
    def standalone_model(self) -> mujoco.MjModel:
        """Compiled :meth:`standalone_spec`: body poses are palm-frame poses."""
        model = self.standalone_spec().compile()
        self._check_joints(model)
        return model

    def _check_joints(self, model: mujoco.MjModel) -> None:
        names = tuple(model.joint(j).name.removeprefix(self.prefix) for j in range(model.njnt))
        if names != self.joint_names:
            raise HandDataError(
                f"hand {self.id}: hand.toml [joints] order {list(self.joint_names)} "
                f"differs from the MJCF joint order {list(names)}"
            )
        for j in range(model.njnt):
            if int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_HINGE):
                raise HandDataError(f"hand {self.id}: joint {names[j]} is not a hinge")
            if not model.jnt_limited[j]:
                raise HandDataError(f"hand {self.id}: joint {names[j]} has no limits")

    @cached_property
    def joint_limits_rad(self) -> NDArray[np.float64]:
        """(n_joints, 2) lower and upper joint limits."""
        return np.array(self.standalone_model.jnt_range, dtype=np.float64)

    @property
    def joint_lower_rad(self) -> NDArray[np.float64]:
        return self.joint_limits_rad[:, 0]

    @property
    def joint_upper_rad(self) -> NDArray[np.float64]:
        return self.joint_limits_rad[:, 1]

    @cached_property
    def actuator_kp(self) -> NDArray[np.float64]:
        """(n_joints,) position-actuator stiffness (N m / rad) of each joint, joint order."""
        model = self.standalone_model
        kp = np.full(self.n_joints, np.nan)
        for a in range(model.nu):
            if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
                kp[int(model.actuator_trnid[a, 0])] = model.actuator_gainprm[a, 0]
        if np.any(np.isnan(kp)):
            missing = [self.joint_names[j] for j in np.flatnonzero(np.isnan(kp))]
            raise HandDataError(f"hand {self.id}: joints without a position actuator: {missing}")
        return kp

    @cached_property
    def collision_geoms(self) -> tuple[int, ...]:
        """Geom ids (in :attr:`standalone_model`) of the surfaces the simulator collides with."""
        model = self.standalone_model
        return tuple(
            g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]
        )

    # ----------------------------------------------------------------------------- poses

    @property
    def pose_names(self) -> tuple[str, ...]:
        return tuple(self.pose_table)

    def pose(self, name: str) -> NDArray[np.float64]:
        """A named special pose ("open", "canonical", "opt_start") as a (n_joints,) vector."""
        if name not in self.pose_table:
            raise HandDataError(
                f"hand {self.id} has no pose {name!r}; poses: {', '.join(self.pose_table)}"
            )
        table = self.pose_table[name]
        return np.array([table[j] for j in self.joint_names], dtype=np.float64)

    # ----------------------------------------------------------------------------- zones

    def label_points(
        self, body_names: Sequence[str], points_body_m: NDArray[np.float64]
    ) -> NDArray[np.int64]:
        """Zone index of body-local points by the folder's rules (0 = no zone).

        Args:
            body_names: (N,) body of each point.
            points_body_m: (N, 3) body-local coordinates.

        Returns:
            (N,) zone indices.
        """
        bodies = np.asarray(body_names)
        labels = np.zeros(len(bodies), dtype=np.int64)
        for rule in self.zone_rules:
            selected = np.isin(bodies, rule.bodies)
            if not selected.any():
                continue
            hit = np.zeros_like(selected)
            hit[selected] = rule.matches(points_body_m[selected])
            labels[hit] = rule.zone
        return labels

    def palmar_mask(
        self, body_names: Sequence[str], points_body_m: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """(N,) whether body-local points lie on the palmar side (reference 1.5 filters)."""
        bodies = np.asarray(body_names)
        keep = np.zeros(len(bodies), dtype=bool)
        for rule in self.palmar_filters:
            selected = np.isin(bodies, rule.bodies)
            if selected.any():
                keep[selected] = rule.matches(points_body_m[selected])
        return keep

    # ----------------------------------------------------------------------------- templates

    @property
    def topology_ids(self) -> tuple[str, ...]:
        """Ids of the hand's templates in per-hand index order (Allegro has no m6)."""
        return tuple(sorted(self.library, key=self.library_index.__getitem__))

    def template_zones(self, topology: str | int) -> tuple[int, ...]:
        """Zones of one template of this hand.

        Raises:
            UnknownTopologyError: for ids outside the taxonomy or absent on this hand.
        """
        topology_id = get_topology(topology).id if not isinstance(topology, str) else topology
        key = topology_id.strip().lower()
        if key not in self.library:
            raise UnknownTopologyError(topology, self.library)
        return self.library[key]


_SIZE_FIELDS = ("njmax", "nconmax", "nstack", "memory", "nuserdata", "nkey") + tuple(
    f"nuser_{kind}" for kind in ("body", "jnt", "geom", "site", "cam", "tendon", "actuator", "sensor")
)


def _match_settings(source: mujoco.MjSpec, parent: mujoco.MjSpec) -> None:
    """Give ``source`` the option and size values of ``parent`` (before an attach)."""
    for field in _SIZE_FIELDS:
        if hasattr(source, field):
            setattr(source, field, getattr(parent, field))
    for field in dir(parent.option):
        if field.startswith("_"):
            continue
        value = getattr(parent.option, field)
        if callable(value):
            continue
        try:
            setattr(source.option, field, value)
        except (AttributeError, TypeError):
            pass


def available_hands() -> tuple[str, ...]:
    """Ids of the installed hand folders."""
    root = hands_dir()
    return tuple(sorted(p.name for p in root.iterdir() if (p / "hand.toml").is_file()))


@lru_cache(maxsize=None)
def load_hand(hand_id: str) -> HandSpec:
    """The :class:`HandSpec` of ``hands/<hand_id>/``.

    Raises:
        UnknownHandError: listing the installed hands.
        HandDataError: if the folder's data is inconsistent.
    """
    choices = available_hands()
    if hand_id not in choices:
        raise UnknownHandError(hand_id, choices)
    folder = hands_dir() / hand_id
    for name in REQUIRED_FILES:
        if not (folder / name).is_file():
            raise HandDataError(f"hand folder {folder} lacks {name}")
    meta = load_toml(folder / "hand.toml")
    zones_data = load_toml(folder / "zones.toml")
    library_data = load_toml(folder / "topologies.toml")["topology"]
    hand = meta["hand"]
    if hand["id"] != hand_id:
        raise HandDataError(f"{folder}/hand.toml says id {hand['id']!r}, folder is {hand_id!r}")

    zones = tuple(
        Zone(int(z["index"]), z["name"], z.get("description", "")) for z in zones_data["zone"]
    )
    if [z.index for z in zones] != list(range(1, len(zones) + 1)):
        raise HandDataError(f"hand {hand_id}: zone indices must be 1..n in order")
    zone_rules = _rules(zones_data["rule"], zoned=True, source=f"{hand_id}/zones.toml")
    bad = sorted({r.zone for r in zone_rules} - {z.index for z in zones})
    if bad:
        raise HandDataError(f"hand {hand_id}: rules use undefined zones {bad}")

    library: dict[str, tuple[int, ...]] = {}
    library_index: dict[str, int] = {}
    for topology_id, entry in library_data.items():
        get_topology(topology_id)  # raises for ids outside the taxonomy
        zones_of = tuple(sorted(int(z) for z in entry["zones"]))
        missing = sorted(set(zones_of) - {z.index for z in zones})
        if missing:
            raise HandDataError(f"hand {hand_id}: template {topology_id} uses undefined zones {missing}")
        library[topology_id] = zones_of
        library_index[topology_id] = int(entry["index"])
    if sorted(library_index.values()) != list(range(len(library))):
        raise HandDataError(f"hand {hand_id}: template indices must be 0..{len(library) - 1}")

    def unit(values: Sequence[float]) -> NDArray[np.float64]:
        vector = np.asarray(values, dtype=np.float64)
        return vector / np.linalg.norm(vector)

    joint_names = tuple(meta["joints"]["order"])
    poses = {name: MappingProxyType(dict(table)) for name, table in meta.get("poses", {}).items()}
    for pose_name, table in poses.items():
        if set(table) != set(joint_names):
            raise HandDataError(
                f"hand {hand_id}: pose {pose_name} must list exactly the joints of [joints] order"
            )
    closing = meta.get("squeeze", {}).get("closing_direction", {})
    if set(closing) != set(joint_names) or not set(closing.values()) <= {-1, 0, 1}:
        raise HandDataError(
            f"hand {hand_id}: [squeeze.closing_direction] must give -1, 0 or 1 for every joint"
        )
    return HandSpec(
        id=hand_id,
        name=hand["name"],
        side=hand["side"],
        folder=folder,
        model=hand["model"],
        palm_body=hand["palm_body"],
        palm_normal=unit(hand["palm_normal"]),
        finger_axis=unit(hand["finger_axis"]),
        palm_contact_point_m=np.asarray(hand["palm_contact_point_m"], dtype=np.float64),
        joint_names=joint_names,
        pose_table=MappingProxyType(poses),
        zones=zones,
        zone_rules=zone_rules,
        palmar_filters=_rules(meta["palmar"], zoned=False, source=f"{hand_id}/hand.toml"),
        library=MappingProxyType(library),
        library_index=MappingProxyType(library_index),
        model_edits=MappingProxyType(meta.get("model_edits", {})),
        closing_direction=np.array([closing[j] for j in joint_names], dtype=np.float64),
        planning=_planning_facts(load_toml(folder / "planning.toml"), {z.index for z in zones}, f"{hand_id}/planning.toml"),
    )
