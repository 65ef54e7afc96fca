"""A grasp dataset: grasps of one hand on named objects, as one ``.npz`` of plain arrays plus a
``.json`` of metadata that records the arrays file's sha256.

The layout (``<hand>.npz``, read with ``numpy.load(allow_pickle=False)``: loading never runs
code):

- ``object_index`` (N,) int32: index into ``object_ids``;
- ``object_ids`` (O,) unicode: object ids (``"training/can_t01"``);
- ``rotation`` (N, 3, 3) float32: palm orientation in the object frame (columns = palm axes);
- ``translation_m`` (N, 3) float32: palm position in the object frame;
- ``joint_angles_rad`` (N, J) float32: joints in the hand's order (J = the hand's joint count).

``<hand>.json`` holds ``hand``, ``arrays_sha256``, the command that made the file and what
it cost (see :mod:`cotograsp_gym.planners.grasp_dataset.generate`). A damaged or mismatched
file is refused with an error that names it, the bad field and the command that remakes it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.file_integrity import DamagedFileError, read_json_object, sha256_of_file, verify_sha256
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec, load_hand

FORMAT = "cotograsp-gym/grasp-dataset"
FORMAT_VERSION = 1
ARRAYS = ("object_index", "object_ids", "rotation", "translation_m", "joint_angles_rad")
# float32 keeps 0.1 mm at 1 m and 1e-7 rad: far below what the shake test resolves; half the
# bytes of float64
STORED_DTYPE = np.float32
ORTHONORMAL_TOLERANCE = 1e-4  # ours: float32 rotations are orthonormal to ~1e-7; 1e-4 flags damage


class DatasetError(CoToGraspError, FileNotFoundError):
    """A grasp dataset that is missing (the message says how to make one)."""


def remake_command(hand_id: str) -> str:
    """The command that makes a dataset of ``hand_id`` (the shipped files' own settings are in
    ``planners/grasp_dataset/README.md`` and in each file's ``.json``)."""
    return (f"python -m cotograsp_gym.planners.grasp_dataset.generate --hand {hand_id} "
            "(the shipped files' settings: planners/grasp_dataset/README.md)")


@dataclass(frozen=True)
class GraspDataset:
    """Grasps of one hand on named objects (arrays as in the module docstring).

    Attributes:
        hand_id: the hand.
        object_ids: (O,) the objects, in index order.
        object_index: (N,) each grasp's object.
        rotation: (N, 3, 3) palm orientations in the object frame.
        translation_m: (N, 3) palm positions in the object frame.
        joint_angles_rad: (N, J) joints in the hand's order.
        metadata: what made the dataset (command, counts, cost); free-form JSON.

    Raises:
        ValueError: naming the field whose shape, dtype or values are wrong.
    """

    hand_id: str
    object_ids: tuple[str, ...]
    object_index: NDArray[np.int32]
    rotation: NDArray[np.float32]
    translation_m: NDArray[np.float32]
    joint_angles_rad: NDArray[np.float32]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        hand = load_hand(self.hand_id)  # unknown hand: names the valid ones
        n = len(np.asarray(self.object_index))
        object.__setattr__(self, "object_ids", tuple(str(o) for o in self.object_ids))
        checks = {
            "object_index": (np.asarray(self.object_index), (n,)),
            "rotation": (np.asarray(self.rotation), (n, 3, 3)),
            "translation_m": (np.asarray(self.translation_m), (n, 3)),
            "joint_angles_rad": (np.asarray(self.joint_angles_rad), (n, hand.n_joints)),
        }
        for name, (array, shape) in checks.items():
            if array.shape != shape:
                raise ValueError(f"grasp dataset field {name!r}: shape {array.shape}, expected {shape}")
            if name != "object_index" and not np.all(np.isfinite(array)):
                raise ValueError(f"grasp dataset field {name!r}: holds NaN or infinite values")
        index = np.asarray(self.object_index)
        if not np.issubdtype(index.dtype, np.integer):
            raise ValueError(f"grasp dataset field 'object_index': dtype {index.dtype}, expected integers")
        if n and (index.min() < 0 or index.max() >= len(self.object_ids)):
            raise ValueError(
                f"grasp dataset field 'object_index': values {index.min()}..{index.max()} outside "
                f"0..{len(self.object_ids) - 1} (the object_ids)"
            )
        rotation = np.asarray(self.rotation, dtype=np.float64)
        if n:
            error = np.abs(rotation @ np.swapaxes(rotation, 1, 2) - np.eye(3)).max(axis=(1, 2))
            bad = np.flatnonzero((error > ORTHONORMAL_TOLERANCE) | (np.linalg.det(rotation) < 0))
            if bad.size:
                raise ValueError(
                    f"grasp dataset field 'rotation': {bad.size} entries are not proper rotations "
                    f"(first at grasp {bad[0]}, orthonormality error {error[bad[0]]:.2g})"
                )
        object.__setattr__(self, "object_index", index.astype(np.int32))
        for name in ("rotation", "translation_m", "joint_angles_rad"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=STORED_DTYPE))

    @property
    def hand(self) -> HandSpec:
        return load_hand(self.hand_id)

    def __len__(self) -> int:
        return len(self.object_index)

    def grasp(self, i: int) -> Grasp:
        """Grasp ``i`` (float64; the rotation re-orthonormalised from its float32 copy)."""
        u, _, vt = np.linalg.svd(self.rotation[i].astype(np.float64))
        return Grasp(u @ vt, self.translation_m[i].astype(np.float64), self.joint_angles_rad[i].astype(np.float64))

    def grasps(self) -> list[Grasp]:
        return [self.grasp(i) for i in range(len(self))]

    def object_of(self, i: int) -> str:
        """The object id of grasp ``i``."""
        return self.object_ids[int(self.object_index[i])]

    def indices_of(self, object_id: str) -> NDArray[np.int64]:
        """(k,) the grasps of one object."""
        if object_id not in self.object_ids:
            raise KeyError(f"object {object_id!r} is not in this dataset; it has {list(self.object_ids)}")
        return np.flatnonzero(self.object_index == self.object_ids.index(object_id))

    def subset(self, indices: Sequence[int] | NDArray[np.integer]) -> GraspDataset:
        """The grasps at ``indices`` (same objects list and metadata)."""
        idx = np.asarray(indices, dtype=np.int64)
        return GraspDataset(self.hand_id, self.object_ids, self.object_index[idx], self.rotation[idx],
                            self.translation_m[idx], self.joint_angles_rad[idx], dict(self.metadata))

    @staticmethod
    def from_grasps(hand_id: str, object_ids: Sequence[str], grasps: Sequence[Grasp],
                    metadata: dict[str, Any] | None = None) -> GraspDataset:
        """A dataset of ``grasps[i]`` on ``object_ids[i]`` (ids may repeat)."""
        names = sorted(set(object_ids))
        index = np.array([names.index(o) for o in object_ids], dtype=np.int32)
        j = load_hand(hand_id).n_joints
        return GraspDataset(
            hand_id, tuple(names), index,
            np.array([g.rotation for g in grasps]).reshape(-1, 3, 3),
            np.array([g.translation_m for g in grasps]).reshape(-1, 3),
            np.array([g.joint_angles_rad for g in grasps]).reshape(-1, j),
            dict(metadata or {}),
        )


def shipped_dataset_path(hand_id: str) -> Path:
    """Where the installed package keeps ``<hand>.npz``."""
    return Path(str(resources.files("cotograsp_gym.planners.grasp_dataset").joinpath("data", f"{hand_id}.npz")))


def save_grasp_dataset(dataset: GraspDataset, path: str | Path) -> None:
    """Write ``path`` (``.npz``) and its ``.json`` metadata (with the arrays' sha256)."""
    path = Path(path).with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as handle:
        np.savez_compressed(
            handle,
            object_index=dataset.object_index,
            object_ids=np.array(dataset.object_ids, dtype=np.str_),
            rotation=dataset.rotation,
            translation_m=dataset.translation_m,
            joint_angles_rad=dataset.joint_angles_rad,
        )
    meta = dict(dataset.metadata)
    meta.update(format=FORMAT, format_version=FORMAT_VERSION, hand=dataset.hand_id, n_grasps=len(dataset),
                n_objects=len(dataset.object_ids), arrays_sha256=sha256_of_file(path))
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_grasp_dataset(hand_id: str, path: str | Path | None = None) -> GraspDataset:
    """The grasp dataset of ``hand_id`` (default: the one shipped with the package).

    Raises:
        DatasetError: the files are missing (naming them and the command that makes them).
        DamagedFileError: the metadata does not parse, records no or another sha256, names
            another hand or format, or an array is missing or malformed.
    """
    path = Path(path).with_suffix(".npz") if path is not None else shipped_dataset_path(hand_id)
    meta_path = path.with_suffix(".json")
    remedy = f"remake it with: {remake_command(hand_id)}"
    for needed in (path, meta_path):
        if not needed.is_file():
            raise DatasetError(f"grasp dataset file {needed} is missing; {remedy}")
    meta = read_json_object(meta_path, remedy, required=("format", "format_version", "hand", "arrays_sha256"))
    if meta["format"] != FORMAT or meta["format_version"] != FORMAT_VERSION:
        raise DamagedFileError(
            f"{meta_path}: format {meta['format']!r} version {meta['format_version']!r}, expected "
            f"{FORMAT!r} version {FORMAT_VERSION}; {remedy}"
        )
    if meta["hand"] != hand_id:
        raise DamagedFileError(f"{meta_path} is a dataset of hand {meta['hand']!r}, not {hand_id!r}; {remedy}")
    verify_sha256(path, meta["arrays_sha256"], meta_path, remedy)
    try:
        with np.load(path, allow_pickle=False) as arrays:
            missing = [name for name in ARRAYS if name not in arrays.files]
            if missing:
                raise DamagedFileError(f"{path} lacks the arrays {missing} (it has {arrays.files}); {remedy}")
            data = {name: arrays[name] for name in ARRAYS}
    except (OSError, ValueError) as error:
        if isinstance(error, DamagedFileError):
            raise
        raise DamagedFileError(f"{path} cannot be read as a grasp dataset ({error}); {remedy}") from None
    try:
        return GraspDataset(hand_id, tuple(data["object_ids"].tolist()), data["object_index"], data["rotation"],
                            data["translation_m"], data["joint_angles_rad"], meta)
    except ValueError as error:
        raise DamagedFileError(f"{path}: {error}; {remedy}") from None


def object_surface(object_id: str, n_points: int | None = None, seed: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An object's surface points (P, 3) and outward normals (P, 3) in its frame, as the env
    observes them: its surface pool, or ``n_points`` of it drawn without replacement
    (seeded) where given."""
    from cotograsp_gym.objects import get_object

    points, normals = get_object(object_id).surface_pool
    if n_points is None:
        return points, normals
    chosen = np.random.default_rng(seed).choice(len(points), size=int(n_points), replace=len(points) < n_points)
    return points[chosen], normals[chosen]
