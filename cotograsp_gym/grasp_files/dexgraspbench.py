"""Importer of DexGraspBench / BODex grasp files (Shadow hand): :func:`read_dexgraspbench`.

The format (https://github.com/JYChen18/DexGraspBench, the benchmark that came with BODex):
one ``.npy`` per grasp, a pickled dict

* ``obj_path``: the object's MeshProcess folder (its ``mesh/coacd.obj`` is the object already
  cut into convex pieces), ``obj_scale``: the uniform scale of that mesh, ``obj_pose``:
  ``[x y z qw qx qy qz]``, the object's pose in the world;
* ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos``: each the hand's root pose in the world
  ``[x y z qw qx qy qz]`` followed by the 22 hinges of the MuJoCo Menagerie Shadow
  ``right_hand.xml`` in MJCF order (29 numbers).

The root is the world frame of DexGraspBench's ``right_hand.xml``, in which ``rh_palm`` sits
at ``0 0 0.034``; the joint names, signs and that offset are the hand's data
(``hands/<id>/imports.toml [dexgraspbench]``). The palm pose is converted into the object frame
with ``obj_pose``. Conventions, checks and residuals: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.grasp_files.conventions import (
    GraspImportError,
    ImportMap,
    apply_limits,
    coupling_notes,
    pose_matrix,
    unit_quaternion,
)
from cotograsp_gym.grasp_files import importing
from cotograsp_gym.grasp_files.table import GraspTable, ObjectRef

FORMAT = "dexgraspbench"
QPOS_KEYS = ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")
REQUIRED_KEYS = ("obj_path", "obj_scale", "obj_pose", *QPOS_KEYS)
OBJECT_MESH_IN_FOLDER = Path("mesh") / "coacd.obj"   # MeshProcess layout (JYChen18/MeshProcess)
_OPTIONS = ("allow_pickle", "limits", "object_root", "object_mesh", "predecomposed", "hand")
# Pregrasp or squeeze root poses within this of the grasp's count as the same pose (BODex's
# example data has equal grasp and squeeze root poses; float32 storage leaves ~1e-7 m / rad).
_SAME_POSE_TOLERANCE = 1e-6


def _real(value: Any) -> bool:
    """A number, or (as BODex's files may store one) a 0-d numeric array."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        return True
    return importing.is_real_number(value)


def _vector(value: Any, length: int, where: str, meaning: str) -> np.ndarray:
    """A finite (length,) float vector from a list or numeric array, else an error."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise GraspImportError(f"{where}: dtype {value.dtype}; expected {length} numbers ({meaning})")
        array = value.astype(np.float64)
    elif isinstance(value, (list, tuple)) and all(_real(v) for v in value):
        array = np.asarray(value, dtype=np.float64)
    else:
        raise GraspImportError(f"{where}: value {value!r} is not {length} numbers ({meaning})")
    if array.shape != (length,):
        raise GraspImportError(f"{where}: has shape {array.shape}, expected ({length},) ({meaning})")
    bad = np.flatnonzero(~np.isfinite(array))
    if len(bad):
        raise GraspImportError(f"{where}: entry {int(bad[0])} is {array[bad[0]]}, not a finite number")
    return array


def grasp_files(path: Path) -> list[Path]:
    """The ``.npy`` files of ``path``: the file itself, or every ``*.npy`` below a folder
    (sorted, so rows come in a fixed order)."""
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(p for p in path.rglob("*.npy") if p.is_file())
        if not files:
            raise FileNotFoundError(f"{path}: a folder with no .npy grasp files")
        return files
    raise FileNotFoundError(f"no grasp file or folder {path}")


def _resolve_object(
    obj_path: str, grasp_file: Path, object_root: Path | None
) -> tuple[Path, bool | None]:
    """The mesh of ``obj_path`` and whether it is pre-decomposed (True for a MeshProcess
    folder's ``mesh/coacd.obj``, None for a mesh file: the loader decides).

    A relative ``obj_path`` (DexGraspBench writes them relative to its repository, e.g.
    ``assets/DGNObj/<code>``) is looked up under ``object_root`` when given, else under each
    folder above the grasp file, nearest first; never under the working directory.
    """
    relative = Path(obj_path)
    if relative.is_absolute():
        candidates = [relative]
    elif object_root is not None:
        candidates = [object_root / relative]
    else:
        candidates = [parent / relative for parent in grasp_file.resolve().parents]
    for base in candidates:
        if base.is_dir():
            mesh = base / OBJECT_MESH_IN_FOLDER
            if not mesh.is_file():
                raise FileNotFoundError(
                    f"{grasp_file}: obj_path {obj_path!r} is the folder {base}, which has no "
                    f"{OBJECT_MESH_IN_FOLDER} (the MeshProcess layout)"
                )
            return mesh.resolve(), True
        if base.is_file():
            return base.resolve(), None
    tried = str(candidates[0]) if len(candidates) == 1 else f"{len(candidates)} folders above {grasp_file}"
    raise FileNotFoundError(
        f"{grasp_file}: obj_path {obj_path!r} does not exist (tried {tried}); pass "
        "object_root=<folder the obj_path values are relative to> or object_mesh=<mesh file>"
    )


def _checked_object_options(
    object_root: str | PathLike | None, object_mesh: str | PathLike | None
) -> tuple[Path | None, Path | None]:
    """``object_root`` and ``object_mesh`` as paths, checked to exist (None stays None)."""
    if object_root is not None:
        object_root = Path(object_root)
        if not object_root.is_dir():
            raise FileNotFoundError(f"object_root {object_root} is not a folder")
    if object_mesh is not None:
        object_mesh = Path(object_mesh)
        if not object_mesh.is_file():
            raise FileNotFoundError(f"object_mesh {object_mesh} does not exist")
    return object_root, object_mesh


class _ObjectRefs:
    """The distinct objects (mesh, scale, predecomposed) of the rows, in order of first use;
    each ``obj_path`` is resolved once."""

    def __init__(self, object_root: Path | None, object_mesh: Path | None, predecomposed: bool | None):
        self.refs: list[ObjectRef] = []
        self._root, self._mesh, self._predecomposed = object_root, object_mesh, predecomposed
        self._resolved: dict[str, tuple[Path, bool | None]] = {}

    def index_of(self, obj_path: str, scale: float, grasp_file: Path) -> int:
        """The index in :attr:`refs` of the object of one grasp (added if new)."""
        if self._mesh is not None:
            mesh, predecomposed = self._mesh.resolve(), None
        else:
            if obj_path not in self._resolved:
                self._resolved[obj_path] = _resolve_object(obj_path, grasp_file, self._root)
            mesh, predecomposed = self._resolved[obj_path]
        if self._predecomposed is not None:
            predecomposed = self._predecomposed
        ref = ObjectRef(mesh_path=str(mesh), scale=scale, predecomposed=predecomposed)
        if ref not in self.refs:
            self.refs.append(ref)
        return self.refs.index(ref)


@dataclass(frozen=True)
class _Grasp:
    """One grasp file, checked.

    Attributes:
        raw: the file's dict, as read.
        obj_path: its ``obj_path``.
        scale: its ``obj_scale``.
        object_from_world: (4, 4) the inverse of the object's pose ``obj_pose``.
        root: key of :data:`QPOS_KEYS` -> (4, 4) the hand root's pose in the world.
        qpos: key of :data:`QPOS_KEYS` -> (7 + J,) the pose (unit quaternion) and the file's
            joints (rad).
    """

    raw: dict[str, Any]
    obj_path: str
    scale: float
    object_from_world: np.ndarray
    root: dict[str, np.ndarray]
    qpos: dict[str, np.ndarray]


def _read_grasp(file: Path, allow_pickle: bool, mapping: ImportMap) -> _Grasp:
    """Read and check one grasp file: its keys, object path, scale, object pose and the
    three ``*_qpos`` vectors (errors as :func:`read_dexgraspbench` lists them)."""
    array = importing.load_object_array(
        file, allow_pickle=allow_pickle, what="a DexGraspBench grasp",
        layout="DexGraspBench stores one dict per file (np.save of a dict)",
        fits=lambda a: a.shape == () and isinstance(a[()], dict),
    )
    grasp = array[()]
    importing.check_required_keys(grasp, REQUIRED_KEYS, f"{file}")
    obj_path = grasp["obj_path"]
    if not isinstance(obj_path, str):
        raise GraspImportError(f"{file}: key 'obj_path': value {obj_path!r} is not a string")
    scale = importing.positive_scale(grasp["obj_scale"], f"{file}: key 'obj_scale'", is_number=_real)
    obj_pose = _vector(grasp["obj_pose"], 7, f"{file}: key 'obj_pose'", "x y z qw qx qy qz")
    obj_quat = unit_quaternion(obj_pose[3:], f"{file}: key 'obj_pose'")
    n_file_joints = len(mapping.file_joint_names)
    qpos_meaning = (
        f"x y z qw qx qy qz, then the {n_file_joints} joints "
        f"{mapping.file_joint_names[0]}..{mapping.file_joint_names[-1]}"
    )
    qpos = {}
    for key in QPOS_KEYS:
        qpos[key] = _vector(grasp[key], 7 + n_file_joints, f"{file}: key {key!r}", qpos_meaning)
        qpos[key][3:7] = unit_quaternion(qpos[key][3:7], f"{file}: key {key!r} (root quaternion)")
    world_from_object = pose_matrix(quat_to_matrix(obj_quat), obj_pose[:3])
    root = {key: pose_matrix(quat_to_matrix(q[3:7]), q[:3]) for key, q in qpos.items()}
    return _Grasp(grasp, obj_path, scale, np.linalg.inv(world_from_object), root, qpos)


def _pose_offset(from_pose: np.ndarray, to_pose: np.ndarray) -> tuple[float, float]:
    """(translation_m, rotation_rad) of (4, 4) ``to_pose`` seen from (4, 4) ``from_pose``."""
    delta = np.linalg.inv(from_pose) @ to_pose
    moved_m = float(np.linalg.norm(delta[:3, 3]))
    turned_rad = float(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
    return moved_m, turned_rad


def _joint_targets(
    grasp: _Grasp, mapping: ImportMap, limits: str, note: dict[str, Any]
) -> dict[str, np.ndarray]:
    """Key of :data:`QPOS_KEYS` -> (J,) our joints after the limits policy.

    Adds to ``note``: the coupling notes (of the grasp), ``beyond_limits_rad`` /
    ``<pregrasp|squeeze>_beyond_limits_rad``, ``<pregrasp|squeeze>_pose_offset`` where that
    root pose differs from the grasp's, and ``clipped``.
    """
    targets: dict[str, np.ndarray] = {}
    clipped = False
    for key in QPOS_KEYS:
        ours = mapping.to_ours(grasp.qpos[key][7:])
        label = key.removesuffix("_qpos")
        if key == "grasp_qpos":
            note.update(coupling_notes(ours, mapping.couplings))
        limited, beyond = apply_limits(ours, mapping.hand, limits, f"{note['file']}: key {key!r}")
        note["beyond_limits_rad" if key == "grasp_qpos" else f"{label}_beyond_limits_rad"] = beyond
        clipped = clipped or bool(limits == "clip" and beyond)
        targets[key] = limited
        if key != "grasp_qpos":
            moved_m, turned_rad = _pose_offset(grasp.root["grasp_qpos"], grasp.root[key])
            if moved_m > _SAME_POSE_TOLERANCE or turned_rad > _SAME_POSE_TOLERANCE:
                note[f"{label}_pose_offset"] = {"translation_m": moved_m, "rotation_rad": turned_rad}
    note["clipped"] = clipped
    return targets


def read_dexgraspbench(
    path: str | PathLike, *, allow_pickle: bool = False, limits: str = "keep", **kw: Any
) -> GraspTable:
    """Read DexGraspBench / BODex grasps (one file, or a folder of them) into a
    :class:`GraspTable` in our conventions.

    Args:
        path: a grasp ``.npy`` file, or a folder: every ``*.npy`` below it, sorted by path.
        allow_pickle: must be True: each file is a pickled dict. It is read by a restricted
            unpickler that accepts plain numbers, strings, lists, dicts and numeric arrays only
            (:mod:`cotograsp_gym.grasp_files.safe_pickle`).
        limits: joints beyond our hand's limits (grasp, pregrasp and squeeze targets alike):
            "keep" (default), "clip" or "refuse"; the notes give the excess either way.
        **kw: ``hand`` (a hand id, default "shadow"; its imports.toml needs a
            ``[dexgraspbench]`` mapping);
            ``object_root``: the folder relative ``obj_path`` values are relative to (default:
            the nearest folder above the grasp file where the path exists); ``object_mesh``: one
            mesh file for every grasp instead of ``obj_path``; ``predecomposed``: overrides the
            default (True for a MeshProcess folder's ``mesh/coacd.obj``).

    Returns:
        One row per file; the palm pose is ``grasp_qpos``'s, in the object frame; pregrasp and
        squeeze joint targets from ``pregrasp_qpos`` / ``squeeze_qpos``. One
        :class:`ObjectRef` per distinct (mesh, scale). Notes per row: ``format``, ``file``,
        ``index`` (0: one grasp per file), ``beyond_limits_rad`` (and ``pregrasp_…`` /
        ``squeeze_beyond_limits_rad``), ``clipped``, ``coupling_holds`` /
        ``coupling_excess_m`` (the upstream distal coupling of our model, for comparison with
        DexGraspNet), ``pregrasp_pose_offset`` / ``squeeze_pose_offset`` ({translation_m,
        rotation_rad} from the grasp's root pose, only when they differ: our grasp has one palm
        pose) and ``ignored_keys`` (other keys, e.g. the arm setting's ``lift_qpos``).

    Raises:
        GraspImportError: naming the file, key and value, for a pickled file without
            ``allow_pickle=True``, a pickle that carries code, a missing key, a wrong number of
            values (7 pose numbers + the hand's joints), a value that is not finite, a non-unit
            quaternion, a scale that is not positive, or (limits="refuse") a joint beyond the
            limits.
        FileNotFoundError: if the path, or an object mesh, does not exist.
    """
    object_root = kw.pop("object_root", None)
    object_mesh = kw.pop("object_mesh", None)
    predecomposed = kw.pop("predecomposed", None)
    mapping = importing.hand_import_map("read_dexgraspbench", FORMAT, kw, _OPTIONS, limits)
    path = Path(path)
    objects = _ObjectRefs(*_checked_object_options(object_root, object_mesh), predecomposed)
    object_index, palms, notes = [], [], []
    joint_rows: dict[str, list[np.ndarray]] = {key: [] for key in QPOS_KEYS}
    for file in grasp_files(path):
        grasp = _read_grasp(file, allow_pickle, mapping)
        palms.append(grasp.object_from_world @ grasp.root["grasp_qpos"] @ mapping.root_to_palm)
        note = importing.row_note(FORMAT, file, 0)
        targets = _joint_targets(grasp, mapping, limits, note)
        importing.note_ignored_keys(note, grasp.raw, REQUIRED_KEYS)
        notes.append(note)
        for key in QPOS_KEYS:
            joint_rows[key].append(targets[key])
        object_index.append(objects.index_of(grasp.obj_path, grasp.scale, file))

    palm = np.asarray(palms)
    return GraspTable(
        hand=mapping.hand.id,
        objects=tuple(objects.refs),
        object_index=np.asarray(object_index, dtype=np.int64),
        topologies=(None,) * len(notes),
        rotation=palm[..., :3, :3],
        translation_m=palm[..., :3, 3],
        joint_angles_rad=np.asarray(joint_rows["grasp_qpos"]),
        pregrasp_joints_rad=np.asarray(joint_rows["pregrasp_qpos"]),
        squeeze_joints_rad=np.asarray(joint_rows["squeeze_qpos"]),
        notes=tuple(notes),
        source=f"{path} (dexgraspbench)",
    )
