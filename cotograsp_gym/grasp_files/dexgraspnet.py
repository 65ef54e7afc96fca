"""Importer of DexGraspNet grasp files (Shadow hand): :func:`read_dexgraspnet`.

The format (https://github.com/PKU-EPIC/DexGraspNet, ``data/dataset/<object code>.npy``): a 1-D
numpy object array of dicts ``{"qpos": {28 named floats}, "scale": float}``.

* ``qpos`` holds the palm position ``WRJTx, WRJTy, WRJTz`` (metres), the palm rotation
  ``WRJRx, WRJRy, WRJRz`` (Euler angles about the static axes x, y, z: ``R = Rz Ry Rx``) and the
  22 joints ``robot0:FFJ3 .. robot0:THJ0`` (radians, each stored on its own: the distal J0 is
  not tied to J1). The pose is that of the body ``robot0:palm`` in the object frame.
* The object is the mesh ``meshdata/<object code>/coacd/decomposed.obj`` (already cut into
  convex pieces) at the origin, scaled uniformly by ``scale``.

The mapping onto a hand (joint names, signs, the palm frame) is the hand's data:
``hands/<id>/imports.toml [dexgraspnet]``. Conventions, checks and residuals:
``docs/conventions.md``.
"""

from __future__ import annotations

from numbers import Real
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.grasp_files.conventions import (
    GraspImportError,
    apply_limits,
    check_limit_policy,
    coupling_notes,
    euler_sxyz_to_matrix,
    load_import_map,
    reject_unknown_options,
)
from cotograsp_gym.grasp_files.safe_pickle import load_npy
from cotograsp_gym.grasp_files.table import GraspTable, ObjectRef

FORMAT = "dexgraspnet"
REQUIRED_KEYS = ("qpos", "scale")
_OPTIONS = ("allow_pickle", "limits", "object_mesh", "predecomposed", "hand")


def _real(value: Any) -> bool:
    return isinstance(value, (Real, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def default_object_mesh(path: Path) -> Path:
    """Where DexGraspNet keeps the object of ``data/dataset/<code>.npy``:
    ``data/meshdata/<code>/coacd/decomposed.obj`` (relative to the grasp file, never to the
    working directory)."""
    return path.parent.parent / "meshdata" / path.stem / "coacd" / "decomposed.obj"


def read_dexgraspnet(
    path: str | PathLike,
    *,
    allow_pickle: bool = False,
    limits: str = "keep",
    object_mesh: str | PathLike | None = None,
    **kw: Any,
) -> GraspTable:
    """Read one DexGraspNet ``.npy`` file into a :class:`GraspTable` in our conventions.

    Args:
        path: the ``.npy`` file.
        allow_pickle: must be True: the file is a pickled object array. It is then read by a
            restricted unpickler that accepts plain numbers, strings, lists and dicts only
            (:mod:`cotograsp_gym.grasp_files.safe_pickle`).
        limits: joints beyond our hand's limits: "keep" (default; scored as they are), "clip"
            (clipped into the limits) or "refuse" (an error). Either way each row's notes give
            ``beyond_limits_rad`` {joint: signed excess, measured before clipping}.
        object_mesh: the object's mesh file; default :func:`default_object_mesh` of ``path``.
        **kw: ``hand`` (a hand id, default "shadow"; its imports.toml needs a
            ``[dexgraspnet]`` mapping) and
            ``predecomposed`` (default True for the DexGraspNet layout's ``coacd`` mesh, None
            for a mesh given by ``object_mesh``: the loader decides).

    Returns:
        N rows, in file order; one :class:`ObjectRef` per distinct ``scale``. Notes per row:
        ``format``, ``file``, ``index`` (position in the file), ``beyond_limits_rad``,
        ``clipped`` (limits="clip" changed the row), ``coupling_holds`` and
        ``coupling_excess_m`` (the upstream distal coupling J0 ~ J1, which our hand does not
        enforce; see ``docs/conventions.md``) and, when present, ``ignored_keys`` (other keys of
        the grasp dict, e.g. DexGraspNet's energy terms).

    Raises:
        GraspImportError: naming the file, grasp index, key and value, for a pickled file
            without ``allow_pickle=True``, a pickle that carries code, a missing key, an unknown
            or missing joint name, a value that is not a finite number, a scale that is not
            positive, or (limits="refuse") a joint beyond the limits.
        FileNotFoundError: if the file or the object mesh does not exist.
    """
    hand_id = kw.pop("hand", "shadow")
    predecomposed = kw.pop("predecomposed", None)
    reject_unknown_options("read_dexgraspnet", kw, _OPTIONS)
    check_limit_policy(limits)
    mapping = load_import_map(hand_id, FORMAT)
    hand = mapping.hand
    path = Path(path)
    array = load_npy(path, allow_pickle=allow_pickle, what="DexGraspNet grasps")
    if array.dtype != np.dtype(object) or array.ndim != 1:
        raise GraspImportError(
            f"{path}: DexGraspNet stores a 1-D object array of grasp dicts; this file holds an "
            f"array of dtype {array.dtype} and shape {array.shape}"
        )
    if len(array) == 0:
        raise GraspImportError(f"{path}: holds no grasps (an empty array)")
    pose_keys = tuple(mapping.section["translation_keys"]) + tuple(mapping.section["rotation_keys"])
    expected = set(pose_keys) | set(mapping.file_joint_names)
    n = len(array)
    translation = np.empty((n, 3))
    euler = np.empty((n, 3))
    file_joints = np.empty((n, len(mapping.file_joint_names)))
    scales = np.empty(n)
    extra_keys: list[list[str]] = []
    for i, grasp in enumerate(array):
        where = f"{path}: grasp {i}"
        if not isinstance(grasp, dict):
            raise GraspImportError(f"{where}: is a {type(grasp).__name__}, not a dict with keys {list(REQUIRED_KEYS)}")
        missing = [k for k in REQUIRED_KEYS if k not in grasp]
        if missing:
            raise GraspImportError(f"{where}: missing key(s) {missing}; it has {sorted(grasp)}")
        qpos = grasp["qpos"]
        if not isinstance(qpos, dict):
            raise GraspImportError(f"{where}: key 'qpos' is a {type(qpos).__name__}, not a dict of {len(expected)} named numbers")
        unknown = sorted(set(qpos) - expected)
        absent = sorted(expected - set(qpos))
        if unknown or absent:
            raise GraspImportError(
                f"{where}: key 'qpos' has {len(qpos)} names, expected the {len(expected)} of the "
                f"{hand.id} mapping; unknown names {unknown}, missing names {absent}"
            )
        for name, value in qpos.items():
            if not _real(value) or not np.isfinite(float(value)):
                raise GraspImportError(f"{where}: key 'qpos'[{name!r}]: value {value!r} is not a finite number")
        scale = grasp["scale"]
        if not _real(scale) or not np.isfinite(float(scale)) or float(scale) <= 0:
            raise GraspImportError(f"{where}: key 'scale': value {scale!r} is not a positive finite number")
        translation[i] = [float(qpos[k]) for k in mapping.section["translation_keys"]]
        euler[i] = [float(qpos[k]) for k in mapping.section["rotation_keys"]]
        file_joints[i] = [float(qpos[k]) for k in mapping.file_joint_names]
        scales[i] = float(scale)
        extra_keys.append(sorted(set(grasp) - set(REQUIRED_KEYS)))

    if object_mesh is None:
        mesh = default_object_mesh(path)
        if not mesh.is_file():
            raise FileNotFoundError(
                f"{path}: its object mesh is not at {mesh} (DexGraspNet's layout "
                "data/dataset/<code>.npy -> data/meshdata/<code>/coacd/decomposed.obj); pass "
                "object_mesh=<mesh file>"
            )
        if predecomposed is None:
            predecomposed = True
    else:
        mesh = Path(object_mesh)
        if not mesh.is_file():
            raise FileNotFoundError(f"{path}: object_mesh {mesh} does not exist")
    mesh = mesh.resolve()

    if mapping.section["euler_axes"] != "sxyz":
        raise GraspImportError(
            f"{hand.folder}/imports.toml: euler_axes {mapping.section['euler_axes']!r}; "
            "only 'sxyz' is implemented"
        )
    root_rotation = euler_sxyz_to_matrix(euler)
    offset = mapping.root_to_palm
    rotation = root_rotation @ offset[:3, :3]
    translation = translation + root_rotation @ offset[:3, 3]
    joints = mapping.to_ours(file_joints)

    distinct = sorted(set(scales.tolist()))
    objects = tuple(ObjectRef(mesh_path=str(mesh), scale=s, predecomposed=predecomposed) for s in distinct)
    object_index = np.array([distinct.index(s) for s in scales.tolist()], dtype=np.int64)
    notes = []
    for i in range(n):
        where = f"{path}: grasp {i}"
        coupled = coupling_notes(joints[i], mapping.couplings)
        limited, beyond = apply_limits(joints[i], hand, limits, where)
        note: dict[str, Any] = {
            "format": FORMAT, "file": str(path), "index": i,
            "beyond_limits_rad": beyond, "clipped": bool(limits == "clip" and beyond), **coupled,
        }
        if extra_keys[i]:
            note["ignored_keys"] = extra_keys[i]
        joints[i] = limited
        notes.append(note)
    return GraspTable(
        hand=hand.id,
        objects=objects,
        object_index=object_index,
        topologies=(None,) * n,
        rotation=rotation,
        translation_m=translation,
        joint_angles_rad=joints,
        notes=tuple(notes),
        source=f"{path} (dexgraspnet)",
    )
