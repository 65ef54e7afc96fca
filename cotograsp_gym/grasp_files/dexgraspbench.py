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

from numbers import Real
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.grasp_files.conventions import (
    GraspImportError,
    apply_limits,
    check_limit_policy,
    coupling_notes,
    load_import_map,
    pose_matrix,
    reject_unknown_options,
    unit_quaternion,
)
from cotograsp_gym.grasp_files.safe_pickle import load_npy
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
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        return True
    return isinstance(value, (Real, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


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
    hand_id = kw.pop("hand", "shadow")
    object_root = kw.pop("object_root", None)
    object_mesh = kw.pop("object_mesh", None)
    predecomposed_override = kw.pop("predecomposed", None)
    reject_unknown_options("read_dexgraspbench", kw, _OPTIONS)
    check_limit_policy(limits)
    mapping = load_import_map(hand_id, FORMAT)
    hand = mapping.hand
    n_file_joints = len(mapping.file_joint_names)
    qpos_length = 7 + n_file_joints
    qpos_meaning = (
        f"x y z qw qx qy qz, then the {n_file_joints} joints "
        f"{mapping.file_joint_names[0]}..{mapping.file_joint_names[-1]}"
    )
    path = Path(path)
    if object_root is not None:
        object_root = Path(object_root)
        if not object_root.is_dir():
            raise FileNotFoundError(f"object_root {object_root} is not a folder")
    if object_mesh is not None:
        object_mesh = Path(object_mesh)
        if not object_mesh.is_file():
            raise FileNotFoundError(f"object_mesh {object_mesh} does not exist")

    objects: list[ObjectRef] = []
    object_index, rotations, translations, notes = [], [], [], []
    joint_rows: dict[str, list[np.ndarray]] = {key: [] for key in QPOS_KEYS}
    resolved: dict[str, tuple[Path, bool | None]] = {}
    for file in grasp_files(path):
        array = load_npy(file, allow_pickle=allow_pickle, what="a DexGraspBench grasp")
        if array.dtype != np.dtype(object) or array.shape != () or not isinstance(array[()], dict):
            raise GraspImportError(
                f"{file}: DexGraspBench stores one dict per file (np.save of a dict); this file "
                f"holds an array of dtype {array.dtype} and shape {array.shape}"
            )
        grasp = array[()]
        missing = [k for k in REQUIRED_KEYS if k not in grasp]
        if missing:
            raise GraspImportError(f"{file}: missing key(s) {missing}; it has {sorted(grasp)}")
        obj_path = grasp["obj_path"]
        if not isinstance(obj_path, str):
            raise GraspImportError(f"{file}: key 'obj_path': value {obj_path!r} is not a string")
        scale = grasp["obj_scale"]
        if not _real(scale) or not np.isfinite(float(scale)) or float(scale) <= 0:
            raise GraspImportError(f"{file}: key 'obj_scale': value {scale!r} is not a positive finite number")
        obj_pose = _vector(grasp["obj_pose"], 7, f"{file}: key 'obj_pose'", "x y z qw qx qy qz")
        obj_quat = unit_quaternion(obj_pose[3:], f"{file}: key 'obj_pose'")
        qpos = {}
        for key in QPOS_KEYS:
            qpos[key] = _vector(grasp[key], qpos_length, f"{file}: key {key!r}", qpos_meaning)
            qpos[key][3:7] = unit_quaternion(qpos[key][3:7], f"{file}: key {key!r} (root quaternion)")

        world_from_object = pose_matrix(quat_to_matrix(obj_quat), obj_pose[:3])
        object_from_world = np.linalg.inv(world_from_object)
        root = {key: pose_matrix(quat_to_matrix(q[3:7]), q[:3]) for key, q in qpos.items()}
        palm = object_from_world @ root["grasp_qpos"] @ mapping.root_to_palm
        rotations.append(palm[:3, :3])
        translations.append(palm[:3, 3])

        where = f"{file}"
        note: dict[str, Any] = {"format": FORMAT, "file": str(file), "index": 0}
        clipped = False
        for key in QPOS_KEYS:
            ours = mapping.to_ours(qpos[key][7:])
            label = key.removesuffix("_qpos")
            if key == "grasp_qpos":
                note.update(coupling_notes(ours, mapping.couplings))
            limited, beyond = apply_limits(ours, hand, limits, f"{where}: key {key!r}")
            note["beyond_limits_rad" if key == "grasp_qpos" else f"{label}_beyond_limits_rad"] = beyond
            clipped = clipped or bool(limits == "clip" and beyond)
            joint_rows[key].append(limited)
            if key != "grasp_qpos":
                delta = np.linalg.inv(root["grasp_qpos"]) @ root[key]
                moved_m = float(np.linalg.norm(delta[:3, 3]))
                turned_rad = float(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
                if moved_m > _SAME_POSE_TOLERANCE or turned_rad > _SAME_POSE_TOLERANCE:
                    note[f"{label}_pose_offset"] = {"translation_m": moved_m, "rotation_rad": turned_rad}
        note["clipped"] = clipped
        ignored = sorted(set(grasp) - set(REQUIRED_KEYS))
        if ignored:
            note["ignored_keys"] = ignored
        notes.append(note)

        if object_mesh is not None:
            mesh, predecomposed = object_mesh.resolve(), None
        else:
            if obj_path not in resolved:
                resolved[obj_path] = _resolve_object(obj_path, file, object_root)
            mesh, predecomposed = resolved[obj_path]
        if predecomposed_override is not None:
            predecomposed = predecomposed_override
        ref = ObjectRef(mesh_path=str(mesh), scale=float(scale), predecomposed=predecomposed)
        if ref not in objects:
            objects.append(ref)
        object_index.append(objects.index(ref))

    return GraspTable(
        hand=hand.id,
        objects=tuple(objects),
        object_index=np.asarray(object_index, dtype=np.int64),
        topologies=(None,) * len(notes),
        rotation=np.asarray(rotations),
        translation_m=np.asarray(translations),
        joint_angles_rad=np.asarray(joint_rows["grasp_qpos"]),
        pregrasp_joints_rad=np.asarray(joint_rows["pregrasp_qpos"]),
        squeeze_joints_rad=np.asarray(joint_rows["squeeze_qpos"]),
        notes=tuple(notes),
        source=f"{path} (dexgraspbench)",
    )
