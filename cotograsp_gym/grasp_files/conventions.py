"""Frame and joint conventions of the field's grasp formats, and what the importers share.

* :func:`euler_sxyz_to_matrix` / :func:`matrix_to_euler_sxyz`: Euler angles about the static
  axes x, then y, then z (transforms3d's default axes ``"sxyz"``, DexGraspNet's palm rotation):
  ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``.
* :func:`unit_quaternion`: a ``[w x y z]`` quaternion checked to be unit.
* :func:`load_import_map`: a hand's mapping of a format's joints and root frame onto ours, read
  from ``hands/<id>/imports.toml`` (hand facts stay in the hand folder; nothing here branches on a
  hand's name).
* :func:`apply_limits` and :func:`coupling_notes`: what an importer does with joints beyond our
  limits and how it records the upstream distal coupling, per grasp.

The other steps the importers take alike (options, the file's layout, a grasp's keys and scale,
the start of each row's notes) are :mod:`cotograsp_gym.grasp_files.importing`.

The conventions are written down in ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym._toml import load_toml
from cotograsp_gym.errors import CoToGraspError, HandDataError
from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.hands.spec import HandSpec, load_hand

IMPORTS_FILE = "imports.toml"
LIMIT_POLICIES = ("keep", "clip", "refuse")
# Float32 storage (BODex files) rounds a value sitting exactly on a limit by up to 1.2e-7 rad
# near 1.57 rad; 1e-6 rad keeps such values inside, far below any real excess (our limits are
# given to 1e-3 rad in the MJCF).
LIMIT_TOLERANCE_RAD = 1e-6
# | |q| - 1 | allowed before a quaternion is refused as non-unit: float32 storage leaves ~1e-7,
# data printed with 4-5 decimals up to ~5e-5; a hand-made or damaged quaternion is far off.
QUATERNION_NORM_TOLERANCE = 1e-4


class GraspImportError(CoToGraspError, ValueError):
    """A grasp file that cannot be imported: the message names the file, the grasp index, the
    key and the bad value, and what would be valid."""


# --------------------------------------------------------------------------- rotations


def _rx(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rz(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def euler_sxyz_to_matrix(euler_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices of Euler angles about the static axes x, y, z ("sxyz").

    Args:
        euler_rad: (..., 3) angles (rx, ry, rz): first about the fixed x axis, then the fixed
            y axis, then the fixed z axis.

    Returns:
        (..., 3, 3) ``Rz(rz) @ Ry(ry) @ Rx(rx)``.
    """
    angles = np.asarray(euler_rad, dtype=np.float64)
    if angles.shape[-1:] != (3,):
        raise ValueError(f"Euler angles must have shape (..., 3), got {angles.shape}")
    return _rz(angles[..., 2]) @ _ry(angles[..., 1]) @ _rx(angles[..., 0])


def matrix_to_euler_sxyz(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of :func:`euler_sxyz_to_matrix`: (..., 3, 3) rotations -> (..., 3) angles.

    ry lies in [-pi/2, pi/2]; at ry = +-pi/2 (gimbal lock) rz is set to 0, so the angles differ
    from the ones a matrix was made from but give the same matrix.
    """
    r = np.asarray(rotation, dtype=np.float64)
    cos_y = np.hypot(r[..., 0, 0], r[..., 1, 0])
    locked = cos_y < 1e-12
    ry = np.arctan2(-r[..., 2, 0], cos_y)
    rx = np.where(locked, np.arctan2(-r[..., 1, 2], r[..., 1, 1]), np.arctan2(r[..., 2, 1], r[..., 2, 2]))
    rz = np.where(locked, 0.0, np.arctan2(r[..., 1, 0], r[..., 0, 0]))
    return np.stack([rx, ry, rz], -1)


def unit_quaternion(quat_wxyz: NDArray[np.float64], where: str) -> NDArray[np.float64]:
    """A ``[w x y z]`` quaternion scaled to unit length after checking it is unit.

    Args:
        quat_wxyz: (4,) quaternion.
        where: the file, grasp and key, for the error message.

    Raises:
        GraspImportError: if its norm differs from 1 by more than
            :data:`QUATERNION_NORM_TOLERANCE`.
    """
    q = np.asarray(quat_wxyz, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise GraspImportError(
            f"{where}: quaternion [w x y z] {q.tolist()} has norm {norm:.6g}; a rotation needs a "
            f"unit quaternion (|norm - 1| <= {QUATERNION_NORM_TOLERANCE:g})"
        )
    return q / norm


def pose_matrix(rotation: NDArray[np.float64], translation_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 4, 4) homogeneous transforms of (..., 3, 3) rotations and (..., 3) translations."""
    rotation = np.asarray(rotation, dtype=np.float64)
    out = np.zeros(rotation.shape[:-2] + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation_m
    out[..., 3, 3] = 1.0
    return out


# --------------------------------------------------------------------------- hand data


@dataclass(frozen=True)
class Coupling:
    """An upstream fixed tendon ``sum(coef_m * q[joints])`` limited to ``range_m``.

    Attributes:
        tendon: its name in the upstream MJCF.
        joint_index: (K,) indices into our joint vector.
        coef_m: (K,) tendon coefficients (metres per radian).
        range_m: (2,) lower and upper length.
    """

    tendon: str
    joint_index: NDArray[np.int64]
    coef_m: NDArray[np.float64]
    range_m: NDArray[np.float64]


@dataclass(frozen=True)
class ImportMap:
    """How one format's grasps map onto one hand (``hands/<id>/imports.toml [<format>]``).

    Attributes:
        hand: the hand.
        format: the format's name (its section in ``imports.toml``).
        file_joint_names: (J,) the format's joint names, in the format's order.
        our_index: (J,) for each of the format's joints, the index of our joint it is.
        sign: (J,) +1 or -1: ours = sign * theirs.
        root_to_palm: (4, 4) pose of our palm body in the frame whose pose the file stores.
        section: the whole section as read (format-specific keys, e.g. the Euler axes).
        couplings: the upstream couplings our hand removed (``[[coupling]]``).
    """

    hand: HandSpec
    format: str
    file_joint_names: tuple[str, ...]
    our_index: NDArray[np.int64]
    sign: NDArray[np.float64]
    root_to_palm: NDArray[np.float64]
    section: Mapping[str, Any]
    couplings: tuple[Coupling, ...]

    def to_ours(self, file_joints_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """(..., J) joints in the file's order and signs -> (..., J) in our order and signs."""
        file_joints_rad = np.asarray(file_joints_rad, dtype=np.float64)
        out = np.empty_like(file_joints_rad)
        out[..., self.our_index] = self.sign * file_joints_rad
        return out

    def to_file(self, our_joints_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inverse of :meth:`to_ours` (for writing fixtures and exporters)."""
        our_joints_rad = np.asarray(our_joints_rad, dtype=np.float64)
        return self.sign * our_joints_rad[..., self.our_index]


def available_import_formats(hand: HandSpec) -> tuple[str, ...]:
    """The formats ``hands/<id>/imports.toml`` maps onto ``hand`` (none without the file)."""
    path = hand.folder / IMPORTS_FILE
    if not path.is_file():
        return ()
    return tuple(sorted(k for k, v in load_toml(path).items() if isinstance(v, dict) and "joints" in v))


@cache
def load_import_map(hand_id: str, format_name: str) -> ImportMap:
    """The :class:`ImportMap` of ``format_name`` for hand ``hand_id``.

    Raises:
        GraspImportError: if the hand has no mapping for the format (the message lists the ones
            it has).
        HandDataError: if the mapping contradicts the hand (a joint missing, named twice, a
            sign other than +-1).
    """
    hand = load_hand(hand_id)
    path = hand.folder / IMPORTS_FILE
    formats = available_import_formats(hand)
    if format_name not in formats:
        raise GraspImportError(
            f"hand {hand_id!r} has no [{format_name}] mapping in {path}; it can import: "
            f"{', '.join(formats) or 'nothing (no imports.toml)'}"
        )
    data = load_toml(path)
    section = data[format_name]
    entries = section["joints"]
    file_names = tuple(str(e["file"]) for e in entries)
    ours = [str(e["ours"]) for e in entries]
    signs = np.array([e["sign"] for e in entries], dtype=np.float64)
    where = f"{path} [{format_name}]"
    if len(set(file_names)) != len(file_names):
        raise HandDataError(f"{where}: a file joint is listed twice")
    if sorted(ours) != sorted(hand.joint_names):
        raise HandDataError(
            f"{where}: joints must map onto each of the hand's {hand.n_joints} joints once; "
            f"missing {sorted(set(hand.joint_names) - set(ours))}, extra or repeated "
            f"{sorted(n for n in set(ours) if ours.count(n) != 1 or n not in hand.joint_names)}"
        )
    if not np.all(np.isin(signs, (-1.0, 1.0))):
        raise HandDataError(f"{where}: every sign must be 1 or -1, got {signs.tolist()}")
    quat = np.asarray(section["root_to_palm_quat_wxyz"], dtype=np.float64)
    root_to_palm = pose_matrix(quat_to_matrix(quat), np.asarray(section["root_to_palm_translation_m"], dtype=np.float64))
    couplings = []
    for entry in data.get("coupling", []):
        unknown = sorted(set(entry["joints"]) - set(hand.joint_names))
        if unknown:
            raise HandDataError(f"{path} [[coupling]] {entry['tendon']}: unknown joints {unknown}")
        couplings.append(
            Coupling(
                tendon=str(entry["tendon"]),
                joint_index=np.array([hand.joint_names.index(j) for j in entry["joints"]], dtype=np.int64),
                coef_m=np.asarray(entry["coef_m"], dtype=np.float64),
                range_m=np.asarray(entry["range_m"], dtype=np.float64),
            )
        )
    our_index = np.array([hand.joint_names.index(n) for n in ours], dtype=np.int64)
    for array in [our_index, signs, root_to_palm] + [a for c in couplings for a in (c.joint_index, c.coef_m, c.range_m)]:
        array.setflags(write=False)  # the map is cached and shared: nobody may change it
    return ImportMap(
        hand=hand,
        format=format_name,
        file_joint_names=file_names,
        our_index=our_index,
        sign=signs,
        root_to_palm=root_to_palm,
        section=MappingProxyType(section),
        couplings=tuple(couplings),
    )


# --------------------------------------------------------------------------- per-grasp checks


def check_limit_policy(limits: str) -> str:
    """``limits`` if it is one of :data:`LIMIT_POLICIES`, else a ValueError listing them."""
    if limits not in LIMIT_POLICIES:
        raise ValueError(f"unknown limits policy {limits!r}; valid choices: {', '.join(LIMIT_POLICIES)}")
    return limits


def apply_limits(
    joints_rad: NDArray[np.float64], hand: HandSpec, limits: str, where: str
) -> tuple[NDArray[np.float64], dict[str, float]]:
    """Apply a limits policy to one joint vector (ours).

    Args:
        joints_rad: (J,) joints in our order.
        hand: the hand whose limits apply.
        limits: "keep" (return as is), "clip" (clip into the limits) or "refuse" (raise).
        where: file and grasp index, for the error message.

    Returns:
        The joints after the policy, and {joint name: signed excess in rad} of the joints beyond
        the limits (positive above the upper limit, negative below the lower), measured before
        clipping; empty if none is beyond.

    Raises:
        GraspImportError: with ``limits="refuse"``, naming every joint beyond its limits.
    """
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    excess = np.where(joints_rad > upper + LIMIT_TOLERANCE_RAD, joints_rad - upper, 0.0)
    excess = np.where(joints_rad < lower - LIMIT_TOLERANCE_RAD, joints_rad - lower, excess)
    beyond = {hand.joint_names[j]: float(excess[j]) for j in np.flatnonzero(excess)}
    if beyond and limits == "refuse":
        detail = "; ".join(
            f"{name} = {joints_rad[hand.joint_names.index(name)]:.6g} outside "
            f"[{lower[hand.joint_names.index(name)]:.6g}, {upper[hand.joint_names.index(name)]:.6g}]"
            for name in beyond
        )
        raise GraspImportError(
            f"{where}: joints beyond the {hand.id} hand's limits (rad): {detail}; "
            "pass limits='keep' to score them as they are or limits='clip' to clip them"
        )
    if limits == "clip":
        joints_rad = np.clip(joints_rad, lower, upper)
    return joints_rad, beyond


def coupling_notes(joints_rad: NDArray[np.float64], couplings: tuple[Coupling, ...]) -> dict[str, Any]:
    """Whether one joint vector (ours, before clipping) obeys the upstream couplings.

    Returns:
        ``{"coupling_holds": bool, "coupling_excess_m": {tendon: metres beyond its range}}``
        (the excess dict lists only the violated tendons).
    """
    excess: dict[str, float] = {}
    for coupling in couplings:
        length = float(coupling.coef_m @ joints_rad[coupling.joint_index])
        low, high = coupling.range_m
        beyond = length - high if length > high else (length - low if length < low else 0.0)
        if beyond:
            excess[coupling.tendon] = beyond
    return {"coupling_holds": not excess, "coupling_excess_m": excess}


def reject_unknown_options(reader: str, options: Mapping[str, Any], accepted: tuple[str, ...]) -> None:
    """A TypeError naming options a reader does not take (typos must not pass silently)."""
    if options:
        raise TypeError(
            f"{reader}() got unknown option(s) {sorted(options)}; it takes: {', '.join(accepted)}"
        )
