"""The in-memory table of outside grasps: what every grasp-file reader and importer returns.

One row per grasp; N rows. All arrays are float64 (int64 for indices) and read-only after
construction. Conventions are ours (``docs/conventions.md``): the palm pose is the pose of the
hand's palm body (``HandSpec``) in the object frame, rotation columns are the palm axes,
translation in metres, joints in the hand's joint order in radians.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp


@dataclass(frozen=True)
class ObjectRef:
    """The object a grasp was made on: a registered id, or a mesh file with a uniform scale.

    Attributes:
        object_id: a registered object id (e.g. ``"default/mug_01"``), or None.
        mesh_path: an absolute mesh path (``.obj/.stl/.ply``), or None. Exactly one of
            ``object_id`` and ``mesh_path`` is set.
        scale: uniform scale applied to the mesh's vertices (1.0 for registered ids).
        predecomposed: the mesh is one OBJ whose ``o`` groups are its convex pieces (as
            DexGraspNet and BODex ship their objects); None lets the loader decide.
    """

    object_id: str | None = None
    mesh_path: str | None = None
    scale: float = 1.0
    predecomposed: bool | None = None

    def __post_init__(self) -> None:
        if (self.object_id is None) == (self.mesh_path is None):
            raise ValueError("an ObjectRef names exactly one of object_id and mesh_path")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"object scale must be a positive finite number, got {self.scale!r}")


@dataclass(frozen=True)
class GraspTable:
    """N grasps of one hand on one or more objects.

    Attributes:
        hand: hand id (``"shadow"`` or ``"allegro"``).
        objects: the O objects the rows refer to.
        object_index: (N,) int64, index into ``objects`` per row.
        topologies: N requested topology ids (``"m4"``) or None where a row requests none.
        rotation: (N, 3, 3) palm rotation in the object frame.
        translation_m: (N, 3) palm position in the object frame, metres.
        joint_angles_rad: (N, J) joints in the hand's joint order, radians.
        pregrasp_joints_rad: (N, J) joint targets of the approach, or None.
        squeeze_joints_rad: (N, J) joint targets of the squeeze, or None.
        notes: N dicts of what a reader or importer did to a row (e.g. joints clipped,
            coupling violated); recorded per grasp, never silently dropped.
        source: where the grasps came from (a file path and format name), for records.
    """

    hand: str
    objects: tuple[ObjectRef, ...]
    object_index: NDArray[np.int64]
    topologies: tuple[str | None, ...]
    rotation: NDArray[np.float64]
    translation_m: NDArray[np.float64]
    joint_angles_rad: NDArray[np.float64]
    pregrasp_joints_rad: NDArray[np.float64] | None = None
    squeeze_joints_rad: NDArray[np.float64] | None = None
    notes: tuple[Mapping[str, Any], ...] = field(default=())
    source: str = ""

    def __post_init__(self) -> None:
        n = len(self.object_index)
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "topologies", tuple(self.topologies))
        object.__setattr__(self, "notes", tuple(self.notes) if self.notes else tuple({} for _ in range(n)))
        shapes = {"rotation": (n, 3, 3), "translation_m": (n, 3)}
        for name, shape in shapes.items():
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"GraspTable.{name} must have shape {shape}, got {value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        joints = np.array(self.joint_angles_rad, dtype=np.float64)
        if joints.ndim != 2 or len(joints) != n:
            raise ValueError(f"GraspTable.joint_angles_rad must have shape ({n}, J), got {joints.shape}")
        joints.setflags(write=False)
        object.__setattr__(self, "joint_angles_rad", joints)
        for name in ("pregrasp_joints_rad", "squeeze_joints_rad"):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.array(value, dtype=np.float64)
            if value.shape != joints.shape:
                raise ValueError(f"GraspTable.{name} must have shape {joints.shape}, got {value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        index = np.array(self.object_index, dtype=np.int64)
        if index.ndim != 1 or (n and (index.min() < 0 or index.max() >= len(self.objects))):
            raise ValueError(f"GraspTable.object_index must index the {len(self.objects)} objects")
        index.setflags(write=False)
        object.__setattr__(self, "object_index", index)
        if len(self.topologies) != n or len(self.notes) != n:
            raise ValueError(f"GraspTable needs {n} topologies and {n} notes, one per row")

    def __len__(self) -> int:
        return len(self.object_index)

    def grasp(self, row: int) -> Grasp:
        """Row ``row`` as a :class:`~cotograsp_gym.grasp.Grasp` (validated there)."""
        return Grasp(
            rotation=self.rotation[row],
            translation_m=self.translation_m[row],
            joint_angles_rad=self.joint_angles_rad[row],
            pregrasp_joints_rad=None if self.pregrasp_joints_rad is None else self.pregrasp_joints_rad[row],
            squeeze_joints_rad=None if self.squeeze_joints_rad is None else self.squeeze_joints_rad[row],
        )

    def rows_of_object(self, index: int) -> NDArray[np.int64]:
        """(K,) the rows made on ``objects[index]``, in file order."""
        return np.flatnonzero(self.object_index == index)

    @staticmethod
    def concatenate(tables: Sequence[GraspTable]) -> GraspTable:
        """One table of the rows of ``tables`` (same hand), objects merged by equality."""
        if not tables:
            raise ValueError("concatenate needs at least one GraspTable")
        hands = {t.hand for t in tables}
        if len(hands) != 1:
            raise ValueError(f"cannot concatenate grasps of several hands: {sorted(hands)}")
        objects: list[ObjectRef] = []
        index_parts = []
        for table in tables:
            mapping = []
            for ref in table.objects:
                if ref not in objects:
                    objects.append(ref)
                mapping.append(objects.index(ref))
            index_parts.append(np.asarray(mapping, np.int64)[table.object_index])

        def stacked(name):
            values = [getattr(t, name) for t in tables]
            if all(v is None for v in values):
                return None
            if any(v is None for v in values):
                raise ValueError(f"cannot concatenate tables where only some have {name}")
            return np.concatenate(values)

        return GraspTable(
            hand=tables[0].hand, objects=tuple(objects), object_index=np.concatenate(index_parts),
            topologies=sum((t.topologies for t in tables), ()),
            rotation=np.concatenate([t.rotation for t in tables]),
            translation_m=np.concatenate([t.translation_m for t in tables]),
            joint_angles_rad=np.concatenate([t.joint_angles_rad for t in tables]),
            pregrasp_joints_rad=stacked("pregrasp_joints_rad"), squeeze_joints_rad=stacked("squeeze_joints_rad"),
            notes=sum((t.notes for t in tables), ()), source="; ".join(t.source for t in tables if t.source),
        )
