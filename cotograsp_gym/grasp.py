"""Grasps (R, t, Q) and the action codec between the env's [-1, 1] Box and physical units.

A grasp is the palm pose in the object frame plus the hand's joint angles:

- ``rotation`` R (3, 3): palm frame axes in object-frame coordinates (columns), a proper
  rotation;
- ``translation_m`` t (3,): palm-frame origin in the object frame, metres;
- ``joint_angles_rad`` Q (J,): hinge angles in the hand's joint order
  (:attr:`cotograsp_gym.hands.spec.HandSpec.joint_names`), radians.

The palm frame is the hand frame (:mod:`cotograsp_gym.hands.spec`), so a point p_palm of the hand
sits at R @ p_palm + t in the object frame.

The action of ``CoToGrasp-v1`` is a flat float32 vector in [-1, 1]^(3 + 6 + J), decoded by
:class:`GraspCodec`:

- ``action[0:3]``: translation, t = a * translation_scale * extent_m (per axis);
- ``action[3:9]``: rotation as the 6-D representation [first column, second column] of R
  (docs/sources.md#ref-pose-vector), turned into R by Gram-Schmidt (the authors' code's pose samplers do
  the same; its symmetric orthogonalisation agrees only on orthonormal inputs);
- ``action[9:]``: joints, Q = centre + a * half_range of the hand's joint limits.

Pure numpy (gymnasium only for the Box); no MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, overload

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from cotograsp_gym import validation

if TYPE_CHECKING:
    from cotograsp_gym.hands.spec import HandSpec

ROTATION_TOLERANCE = 1e-6  # ours: max |R^T R - I| and |det R - 1| of a valid rotation
DEGENERATE_TOLERANCE = 1e-6  # ours: 6-D column norm / sine of the column angle below it fails
ACTION_TOLERANCE = 1e-6  # ours: actions may leave [-1, 1] by float noise this small (clipped)
# Lead's design value (~ hand length), checked against our models (palm-frame origin,
# "open" pose, measured with MuJoCo forward kinematics): thumb tip <= ~0.14 m (Shadow distal
# body origin at most 0.116 m over random joint samples), straight fingertips 0.14 m
# (Allegro) to 0.20 m (Shadow middle). Opposition grasps close within about this distance;
# palm poses farther out only touch with straight fingertips. Hands may need more: pass
# hand_reach_m.
DEFAULT_HAND_REACH_M = 0.12


# --------------------------------------------------------------------------- validation


def _float_array(value: ArrayLike, name: str, shape: tuple[int | str, ...]) -> NDArray[np.float64]:
    """``value`` as a float64 array of ``shape`` ("B", "J" are free sizes), finite, real
    numbers only (:func:`cotograsp_gym.validation.real_array`: no complex, bool, string,
    object or ragged input)."""
    return validation.real_array(name, value, shape, finite=True)


_indices = validation.index_list


def _rotation_errors(rotations: NDArray[np.float64]) -> NDArray[np.float64]:
    """(...,) max of |R^T R - I| and |det R - 1| for (..., 3, 3) matrices."""
    gram = np.swapaxes(rotations, -1, -2) @ rotations
    ortho = np.abs(gram - np.eye(3)).max(axis=(-2, -1))
    return np.maximum(ortho, np.abs(np.linalg.det(rotations) - 1.0))


def _readonly(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.flags.writeable = False
    return array


# --------------------------------------------------------------------------- 6-D rotations


def rotation_to_6d(rotation: ArrayLike) -> NDArray[np.float64]:
    """6-D representation of rotations: [column x, column y] concatenated (docs/sources.md#ref-pose-vector).

    Args:
        rotation: (..., 3, 3) rotation matrices.

    Returns:
        (..., 6) array [R[:, 0], R[:, 1]]; every component is in [-1, 1] for a rotation.
    """
    r = np.asarray(rotation, dtype=np.float64)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3), got {r.shape}")
    return np.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)


def rotation_from_6d(sixd: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices from 6-D vectors by Gram-Schmidt.

    x = c1 / |c1|; y = normalised (c2 - (x . c2) x); z = x cross y; R = [x y z] (columns).
    Inverse of :func:`rotation_to_6d` on rotations (exactly, up to float rounding); any
    other non-degenerate vector maps to the rotation whose first axis is along c1 and
    whose second axis lies in the (c1, c2) half-plane of c2.

    Args:
        sixd: (..., 6) vectors [c1, c2].

    Returns:
        (..., 3, 3) proper rotations.

    Raises:
        ValueError: for a degenerate vector: |c1| < 1e-6 or |c2| < 1e-6 (zero column), or
            columns parallel (sine of their angle < 1e-6); the message lists the bad
            batch indices.
    """
    v = np.asarray(sixd, dtype=np.float64)
    if v.ndim < 1 or v.shape[-1] != 6:
        raise ValueError(f"a 6-D rotation must have shape (..., 6), got {v.shape}")
    c1, c2 = v[..., :3], v[..., 3:]
    n1 = np.linalg.norm(c1, axis=-1)
    n2 = np.linalg.norm(c2, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = c1 / n1[..., None]
        y = c2 - np.sum(x * c2, axis=-1, keepdims=True) * x
        ny = np.linalg.norm(y, axis=-1)
        degenerate = ~(
            (n1 >= DEGENERATE_TOLERANCE)
            & (n2 >= DEGENERATE_TOLERANCE)
            & (ny >= DEGENERATE_TOLERANCE * n2)
        )
    if np.any(degenerate):
        where = (
            "" if v.ndim == 1 else f" at batch indices {_indices(np.argwhere(degenerate))}"
        )
        raise ValueError(
            "degenerate 6-D rotation (zero or parallel columns [c1, c2] of shape (..., 6))"
            f"{where}: cannot orthonormalise"
        )
    y = y / ny[..., None]
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


# --------------------------------------------------------------------------- grasps


@dataclass(frozen=True, eq=False)
class Grasp:
    """One grasp: palm pose in the object frame and joint angles.

    Arrays are stored as read-only float64 copies.

    Attributes:
        rotation: (3, 3) palm orientation in the object frame (columns = palm axes), a
            proper rotation (orthonormal, det +1, within 1e-6).
        translation_m: (3,) palm position in the object frame, metres.
        joint_angles_rad: (J,) joint angles in the hand's joint order, radians.
        pregrasp_joints_rad: optional (J,) joint targets the hand starts the approach from
            (DexGraspBench / BODex / Dexonomy grasp format); None lets the protocol's
            squeeze rule make them (:mod:`cotograsp_gym.sim.squeeze`).
        squeeze_joints_rad: optional (J,) joint targets the hand squeezes to after reaching
            the grasp; None lets the protocol's squeeze rule make them.

    Raises:
        ValueError: naming the bad field and its expected shape.
    """

    rotation: NDArray[np.float64]
    translation_m: NDArray[np.float64]
    joint_angles_rad: NDArray[np.float64]
    pregrasp_joints_rad: NDArray[np.float64] | None = None
    squeeze_joints_rad: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        rotation = _float_array(self.rotation, "rotation", (3, 3))
        error = float(_rotation_errors(rotation))
        if error > ROTATION_TOLERANCE:
            raise ValueError(
                "rotation (3, 3) must be a proper rotation (orthonormal, det +1, within "
                f"{ROTATION_TOLERANCE:g}); deviation {error:.3g}"
            )
        translation = _float_array(self.translation_m, "translation_m", (3,))
        joints = _float_array(self.joint_angles_rad, "joint_angles_rad", ("J",))
        object.__setattr__(self, "rotation", _readonly(rotation))
        object.__setattr__(self, "translation_m", _readonly(translation))
        object.__setattr__(self, "joint_angles_rad", _readonly(joints))
        for name in ("pregrasp_joints_rad", "squeeze_joints_rad"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _readonly(_float_array(value, name, (len(joints),))))

    def to_record(self) -> dict[str, list]:
        """JSON-ready dict of the grasp (the episode records' ``grasp`` field); the planner
        targets appear only when given."""
        record = {
            "rotation": self.rotation.tolist(),
            "translation_m": self.translation_m.tolist(),
            "joint_angles_rad": self.joint_angles_rad.tolist(),
        }
        for name in ("pregrasp_joints_rad", "squeeze_joints_rad"):
            if getattr(self, name) is not None:
                record[name] = getattr(self, name).tolist()
        return record

    @classmethod
    def from_record(cls, record: dict) -> Grasp:
        """The grasp of a :meth:`to_record` dict (JSON data; never executes anything).

        Raises:
            ValueError: naming a missing or malformed field.
        """
        if not isinstance(record, dict):
            raise ValueError(f"a grasp record must be a JSON object, got {type(record).__name__}")
        missing = [k for k in ("rotation", "translation_m", "joint_angles_rad") if k not in record]
        if missing:
            raise ValueError(f"grasp record lacks {missing}; it has {sorted(record)}")
        return cls(
            record["rotation"], record["translation_m"], record["joint_angles_rad"],
            record.get("pregrasp_joints_rad"), record.get("squeeze_joints_rad"),
        )

    @property
    def has_planner_targets(self) -> bool:
        """Whether the planner supplied its own pregrasp or squeeze targets."""
        return self.pregrasp_joints_rad is not None or self.squeeze_joints_rad is not None

    def with_targets(
        self, pregrasp_joints_rad: ArrayLike | None, squeeze_joints_rad: ArrayLike | None
    ) -> Grasp:
        """This grasp with the given planner-supplied pregrasp / squeeze targets ((J,) or None)."""
        return Grasp(self.rotation, self.translation_m, self.joint_angles_rad, pregrasp_joints_rad, squeeze_joints_rad)

    @property
    def n_joints(self) -> int:
        return len(self.joint_angles_rad)

    def allclose(self, other: Grasp, atol: float = 1e-9) -> bool:
        """Whether every array of ``other`` is within ``atol`` of this grasp's."""
        return (
            self.n_joints == other.n_joints
            and np.allclose(self.rotation, other.rotation, rtol=0.0, atol=atol)
            and np.allclose(self.translation_m, other.translation_m, rtol=0.0, atol=atol)
            and np.allclose(self.joint_angles_rad, other.joint_angles_rad, rtol=0.0, atol=atol)
            and all(
                _optional_close(getattr(self, name), getattr(other, name), atol)
                for name in ("pregrasp_joints_rad", "squeeze_joints_rad")
            )
        )


def _optional_close(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None, atol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.allclose(a, b, rtol=0.0, atol=atol))


@dataclass(frozen=True, eq=False)
class GraspBatch:
    """B grasps of one hand, as stacked arrays (read-only float64 copies).

    Attributes:
        rotations: (B, 3, 3) proper rotations (palm orientations in the object frame).
        translations_m: (B, 3) palm positions in the object frame, metres.
        joint_angles_rad: (B, J) joint angles, radians.
        pregrasp_joints_rad / squeeze_joints_rad: optional (B, J) planner-supplied targets
            (see :class:`Grasp`); None when the batch's grasps carry none.

    Raises:
        ValueError: naming the bad field, its expected shape and, for rotations, the bad
            batch indices.
    """

    rotations: NDArray[np.float64]
    translations_m: NDArray[np.float64]
    joint_angles_rad: NDArray[np.float64]
    pregrasp_joints_rad: NDArray[np.float64] | None = None
    squeeze_joints_rad: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        rotations = _float_array(self.rotations, "rotations", ("B", 3, 3))
        batch = len(rotations)
        translations = _float_array(self.translations_m, "translations_m", (batch, 3))
        joints = _float_array(self.joint_angles_rad, "joint_angles_rad", (batch, "J"))
        if batch:
            bad = np.argwhere(_rotation_errors(rotations) > ROTATION_TOLERANCE)
            if len(bad):
                raise ValueError(
                    "rotations (B, 3, 3) must be proper rotations (orthonormal, det +1, within "
                    f"{ROTATION_TOLERANCE:g}); bad at batch indices {_indices(bad)}"
                )
        object.__setattr__(self, "rotations", _readonly(rotations))
        object.__setattr__(self, "translations_m", _readonly(translations))
        object.__setattr__(self, "joint_angles_rad", _readonly(joints))
        for name in ("pregrasp_joints_rad", "squeeze_joints_rad"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _readonly(_float_array(value, name, joints.shape)))

    def _targets(self, index: int | slice):
        return tuple(
            None if getattr(self, name) is None else getattr(self, name)[index]
            for name in ("pregrasp_joints_rad", "squeeze_joints_rad")
        )

    @property
    def n_joints(self) -> int:
        return self.joint_angles_rad.shape[1]

    def __len__(self) -> int:
        return len(self.rotations)

    @overload
    def __getitem__(self, index: int) -> Grasp: ...

    @overload
    def __getitem__(self, index: slice) -> GraspBatch: ...

    def __getitem__(self, index: int | slice) -> Grasp | GraspBatch:
        """``batch[i]`` is the i-th :class:`Grasp`; ``batch[a:b]`` a sub-batch."""
        if isinstance(index, slice):
            return GraspBatch(
                self.rotations[index], self.translations_m[index], self.joint_angles_rad[index],
                *self._targets(index),
            )
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise TypeError(f"GraspBatch indices are ints or slices, got {type(index).__name__}")
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"grasp index {index} out of range for a batch of {n}")
        return Grasp(
            self.rotations[index], self.translations_m[index], self.joint_angles_rad[index],
            *self._targets(index),
        )

    def __iter__(self) -> Iterator[Grasp]:
        for i in range(len(self)):
            yield self[i]

    @classmethod
    def from_grasps(cls, grasps: Iterable[Grasp]) -> GraspBatch:
        """Stack grasps (all with the same number of joints; at least one)."""
        grasps = list(grasps)
        if not grasps:
            raise ValueError("from_grasps needs at least one Grasp (the joint count is unknown)")
        for i, grasp in enumerate(grasps):
            if not isinstance(grasp, Grasp):
                raise ValueError(f"grasps[{i}] is a {type(grasp).__name__}, not a Grasp")
        counts = sorted({g.n_joints for g in grasps})
        if len(counts) > 1:
            raise ValueError(f"grasps have different joint counts {counts}; one hand per batch")
        targets = []
        for name in ("pregrasp_joints_rad", "squeeze_joints_rad"):
            given = [getattr(g, name) is not None for g in grasps]
            if any(given) and not all(given):
                raise ValueError(
                    f"grasps {[i for i, g in enumerate(given) if not g]} have no {name} but others do; "
                    "a batch carries planner targets for every grasp or for none"
                )
            targets.append(np.stack([getattr(g, name) for g in grasps]) if all(given) else None)
        return cls(
            np.stack([g.rotation for g in grasps]),
            np.stack([g.translation_m for g in grasps]),
            np.stack([g.joint_angles_rad for g in grasps]),
            *targets,
        )

    def to_grasps(self) -> list[Grasp]:
        """The grasps as a list."""
        return list(self)


# --------------------------------------------------------------------------- codec


class GraspCodec:
    """Map between actions in [-1, 1]^(3 + 6 + J) (float32) and :class:`Grasp`.

    Layout of an action ``a`` (J = the hand's joint count):

    - ``a[0:3]``: translation t = a[0:3] * translation_scale * extent_m, per axis, so the
      palm can be anywhere in the cube of half-side ``translation_range_m`` around the
      object centre;
    - ``a[3:9]``: rotation, 6-D [c1, c2] turned into R by Gram-Schmidt
      (:func:`rotation_from_6d`); zero or parallel columns are invalid;
    - ``a[9:]``: joints, Q = centre + a * half_range of the hand's limits (a = -1 is the
      lower limit, +1 the upper one).

    ``extent_m`` is the object's bounding radius in metres: the norm of the (3,) half-extent
    in the env's observation (``np.linalg.norm(obs["extent"])``). With ``translation_scale=None`` (default) the
    scale is 1 + hand_reach_m / extent_m, so the cube reaches extent_m + hand_reach_m
    (0.12 m by default) along every axis: the palm can go from the object's centre to
    where the straight fingers just touch its bounding sphere, whatever the object's size
    (a fixed factor would either keep the palm of a 2 cm object too close for a fingertip
    pinch or let the palm of a large object wander far out of reach). A float fixes the
    factor instead, making actions object-size-relative.

    Args:
        hand: the hand (anything with ``joint_limits_rad`` (J, 2), e.g. a HandSpec).
        extent_m: object bounding radius, metres, > 0.
        translation_scale: translation factor in units of ``extent_m`` (> 0), or None for
            1 + hand_reach_m / extent_m.
        hand_reach_m: palm-to-fingertip reach used when ``translation_scale`` is None.

    Raises:
        ValueError: for non-positive or non-finite numbers, or invalid joint limits.
    """

    def __init__(
        self,
        hand: HandSpec,
        extent_m: float,
        translation_scale: float | None = None,
        hand_reach_m: float = DEFAULT_HAND_REACH_M,
    ) -> None:
        limits = _float_array(
            getattr(hand, "joint_limits_rad", None), "hand.joint_limits_rad", ("J", 2)
        )
        if len(limits) == 0 or np.any(limits[:, 1] < limits[:, 0]):
            raise ValueError(
                "hand.joint_limits_rad must be (J, 2) rows [lower, upper] with "
                "lower <= upper, J >= 1"
            )
        self.extent_m = _positive("extent_m", extent_m)
        self.hand_reach_m = _positive("hand_reach_m", hand_reach_m)
        if translation_scale is None:
            translation_scale = 1.0 + self.hand_reach_m / self.extent_m
        self.translation_scale = _positive("translation_scale", translation_scale)
        self.translation_range_m = self.translation_scale * self.extent_m
        self.hand_id = getattr(hand, "id", None)
        self.joint_limits_rad = _readonly(limits.copy())
        self.joint_centre_rad = _readonly(limits.mean(axis=1))
        self.joint_half_range_rad = _readonly((limits[:, 1] - limits[:, 0]) / 2.0)
        self.n_joints = len(limits)
        self.action_dim = 3 + 6 + self.n_joints
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_dim,), dtype=np.float32)

    def __repr__(self) -> str:
        return (
            f"GraspCodec(hand={self.hand_id!r}, extent_m={self.extent_m:g}, "
            f"translation_scale={self.translation_scale:g}, action_dim={self.action_dim})"
        )

    # ---------------------------------------------------------------- decode

    def _check_actions(self, actions: ArrayLike, batched: bool) -> NDArray[np.float64]:
        shape: tuple[int | str, ...] = ("B", self.action_dim) if batched else (self.action_dim,)
        name = "actions" if batched else "action"
        array = _float_array(actions, name, shape)
        outside = np.argwhere(np.abs(array) > 1.0 + ACTION_TOLERANCE)
        if len(outside):
            raise ValueError(
                f"{name} of shape {_shape_text(shape)} must lie in [-1, 1]; "
                f"outside at indices {_indices(outside)}"
            )
        return np.clip(array, -1.0, 1.0)

    def _decode_arrays(
        self, a: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        translation = a[..., 0:3] * self.translation_range_m
        rotation = rotation_from_6d(a[..., 3:9])
        joints = self.joint_centre_rad + a[..., 9:] * self.joint_half_range_rad
        joints = np.clip(joints, self.joint_limits_rad[:, 0], self.joint_limits_rad[:, 1])
        return rotation, translation, joints

    def decode(self, action: ArrayLike) -> Grasp:
        """The grasp of one action.

        Args:
            action: (3 + 6 + J,) values in [-1, 1] (float noise up to 1e-6 is clipped).

        Raises:
            ValueError: for a wrong shape (naming the expected one), NaN/inf or values
                outside [-1, 1] (naming their indices), or a degenerate 6-D rotation.
        """
        rotation, translation, joints = self._decode_arrays(self._check_actions(action, False))
        return Grasp(rotation, translation, joints)

    def decode_batch(self, actions: ArrayLike) -> GraspBatch:
        """:meth:`decode` for (B, 3 + 6 + J) actions -> a :class:`GraspBatch` of B grasps."""
        rotations, translations, joints = self._decode_arrays(self._check_actions(actions, True))
        return GraspBatch(rotations, translations, joints)

    # ---------------------------------------------------------------- encode

    def _encode_arrays(
        self,
        rotations: NDArray[np.float64],
        translations_m: NDArray[np.float64],
        joints_rad: NDArray[np.float64],
    ) -> NDArray[np.float32]:
        if joints_rad.shape[-1] != self.n_joints:
            raise ValueError(
                f"joint_angles_rad must have {self.n_joints} joints (shape ({self.n_joints},) "
                f"per grasp) for this codec, got {joints_rad.shape[-1]}"
            )
        half = self.joint_half_range_rad
        safe_half = np.where(half > 0.0, half, 1.0)
        joints = np.where(half > 0.0, (joints_rad - self.joint_centre_rad) / safe_half, 0.0)
        action = np.concatenate(
            [translations_m / self.translation_range_m, rotation_to_6d(rotations), joints],
            axis=-1,
        )
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def encode(self, grasp: Grasp) -> NDArray[np.float32]:
        """The action of a grasp, clipped into [-1, 1]: (3 + 6 + J,) float32.

        Inverse of :meth:`decode` up to that clipping (translations beyond
        ``translation_range_m``, joints beyond the limits) and float32 rounding; the 6-D
        part decodes back to the same rotation.

        Raises:
            ValueError: if ``grasp`` is not a Grasp or has the wrong number of joints.
        """
        if not isinstance(grasp, Grasp):
            raise ValueError(f"encode takes a Grasp, got {type(grasp).__name__}")
        return self._encode_arrays(grasp.rotation, grasp.translation_m, grasp.joint_angles_rad)

    def encode_batch(self, grasps: GraspBatch) -> NDArray[np.float32]:
        """:meth:`encode` for a :class:`GraspBatch`: (B, 3 + 6 + J) float32."""
        if not isinstance(grasps, GraspBatch):
            raise ValueError(f"encode_batch takes a GraspBatch, got {type(grasps).__name__}")
        return self._encode_arrays(grasps.rotations, grasps.translations_m, grasps.joint_angles_rad)


_shape_text = validation.shape_text


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value
