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

from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.grasp_files.conventions import (
    GraspImportError,
    ImportMap,
    apply_limits,
    coupling_notes,
    euler_sxyz_to_matrix,
)
from cotograsp_gym.grasp_files import importing
from cotograsp_gym.grasp_files.table import GraspTable, ObjectRef

FORMAT = "dexgraspnet"
REQUIRED_KEYS = ("qpos", "scale")
_OPTIONS = ("allow_pickle", "limits", "object_mesh", "predecomposed", "hand")


def default_object_mesh(path: Path) -> Path:
    """Where DexGraspNet keeps the object of ``data/dataset/<code>.npy``:
    ``data/meshdata/<code>/coacd/decomposed.obj`` (relative to the grasp file, never to the
    working directory)."""
    return path.parent.parent / "meshdata" / path.stem / "coacd" / "decomposed.obj"


def _checked_qpos(grasp: Any, where: str, expected: set[str], hand_id: str) -> dict[str, Any]:
    """The ``qpos`` dict of one grasp, checked: a dict with the keys :data:`REQUIRED_KEYS`
    whose ``qpos`` names exactly ``expected``, each a finite number."""
    if not isinstance(grasp, dict):
        raise GraspImportError(f"{where}: is a {type(grasp).__name__}, not a dict with keys {list(REQUIRED_KEYS)}")
    importing.check_required_keys(grasp, REQUIRED_KEYS, where)
    qpos = grasp["qpos"]
    if not isinstance(qpos, dict):
        raise GraspImportError(f"{where}: key 'qpos' is a {type(qpos).__name__}, not a dict of {len(expected)} named numbers")
    unknown = sorted(set(qpos) - expected)
    absent = sorted(expected - set(qpos))
    if unknown or absent:
        raise GraspImportError(
            f"{where}: key 'qpos' has {len(qpos)} names, expected the {len(expected)} of the "
            f"{hand_id} mapping; unknown names {unknown}, missing names {absent}"
        )
    for name, value in qpos.items():
        if not importing.is_real_number(value) or not np.isfinite(float(value)):
            raise GraspImportError(f"{where}: key 'qpos'[{name!r}]: value {value!r} is not a finite number")
    return qpos


def _read_rows(
    array: np.ndarray, path: Path, mapping: ImportMap
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The N grasps of the file, checked: (N, 3) root translations (m), (N, 3) root Euler
    angles (rad), (N, J) joints in the file's order and signs (rad), (N,) scales."""
    section = mapping.section
    expected = set(section["translation_keys"]) | set(section["rotation_keys"]) | set(mapping.file_joint_names)
    n = len(array)
    translation = np.empty((n, 3))
    euler = np.empty((n, 3))
    file_joints = np.empty((n, len(mapping.file_joint_names)))
    scales = np.empty(n)
    for i, grasp in enumerate(array):
        where = f"{path}: grasp {i}"
        qpos = _checked_qpos(grasp, where, expected, mapping.hand.id)
        scales[i] = importing.positive_scale(grasp["scale"], f"{where}: key 'scale'")
        translation[i] = [float(qpos[k]) for k in section["translation_keys"]]
        euler[i] = [float(qpos[k]) for k in section["rotation_keys"]]
        file_joints[i] = [float(qpos[k]) for k in mapping.file_joint_names]
    return translation, euler, file_joints, scales


def _object_mesh(
    path: Path, object_mesh: str | PathLike | None, predecomposed: bool | None
) -> tuple[Path, bool | None]:
    """The resolved object mesh and its ``predecomposed`` flag: :func:`default_object_mesh`
    (flag default True) unless ``object_mesh`` is given (flag default None)."""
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
    return mesh.resolve(), predecomposed


def _palm_poses(
    mapping: ImportMap, euler_rad: np.ndarray, root_translation_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3) rotations and (N, 3) translations (m) of our palm body, from the file's (N, 3)
    root Euler angles and (N, 3) root translations."""
    if mapping.section["euler_axes"] != "sxyz":
        raise GraspImportError(
            f"{mapping.hand.folder}/imports.toml: euler_axes {mapping.section['euler_axes']!r}; "
            "only 'sxyz' is implemented"
        )
    root_rotation = euler_sxyz_to_matrix(euler_rad)
    offset = mapping.root_to_palm
    return root_rotation @ offset[:3, :3], root_translation_m + root_rotation @ offset[:3, 3]


def _limit_rows(
    joints_rad: np.ndarray, array: np.ndarray, path: Path, mapping: ImportMap, limits: str
) -> list[dict[str, Any]]:
    """Apply the limits policy to the (N, J) joints (ours) in place; the N rows' notes."""
    notes = []
    for i in range(len(joints_rad)):
        where = f"{path}: grasp {i}"
        coupled = coupling_notes(joints_rad[i], mapping.couplings)
        limited, beyond = apply_limits(joints_rad[i], mapping.hand, limits, where)
        note = importing.row_note(FORMAT, path, i)
        note.update({"beyond_limits_rad": beyond, "clipped": bool(limits == "clip" and beyond), **coupled})
        importing.note_ignored_keys(note, array[i], REQUIRED_KEYS)
        joints_rad[i] = limited
        notes.append(note)
    return notes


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
    predecomposed = kw.pop("predecomposed", None)
    mapping = importing.hand_import_map("read_dexgraspnet", FORMAT, kw, _OPTIONS, limits)
    path = Path(path)
    array = importing.load_object_array(
        path, allow_pickle=allow_pickle, what="DexGraspNet grasps",
        layout="DexGraspNet stores a 1-D object array of grasp dicts", fits=lambda a: a.ndim == 1,
    )
    if len(array) == 0:
        raise GraspImportError(f"{path}: holds no grasps (an empty array)")
    translation, euler, file_joints, scales = _read_rows(array, path, mapping)
    mesh, predecomposed = _object_mesh(path, object_mesh, predecomposed)
    rotation, translation = _palm_poses(mapping, euler, translation)
    joints = mapping.to_ours(file_joints)

    distinct = sorted(set(scales.tolist()))
    objects = tuple(ObjectRef(mesh_path=str(mesh), scale=s, predecomposed=predecomposed) for s in distinct)
    object_index = np.array([distinct.index(s) for s in scales.tolist()], dtype=np.int64)
    notes = _limit_rows(joints, array, path, mapping, limits)
    return GraspTable(
        hand=mapping.hand.id,
        objects=objects,
        object_index=object_index,
        topologies=(None,) * len(array),
        rotation=rotation,
        translation_m=translation,
        joint_angles_rad=joints,
        notes=tuple(notes),
        source=f"{path} (dexgraspnet)",
    )
