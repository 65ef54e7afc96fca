"""Our grasp file format, ``cotograsp-grasps`` version 1 (``docs/grasp_format.md``).

One ``.npz`` archive of plain numeric arrays plus a JSON header stored as a ``uint8`` array
member, so that ``np.load(path, allow_pickle=False)`` reads every member and loading never
unpickles anything. Any language with a zip and an ``.npy`` writer can write one.

Members (N grasps, J joints):

- ``header`` (bytes,) uint8: UTF-8 JSON (see :data:`HEADER_KEYS` and the page);
- ``object_index`` (N,) integer: index into the header's ``objects``;
- ``topology_index`` (N,) integer, optional: index into the header's ``topologies``, -1 for a
  grasp that requests no topology;
- ``rotation`` (N, 3, 3) or ``quaternion_wxyz`` (N, 4), exactly one: the palm orientation in
  the object frame (matrix columns are the palm axes; quaternion ``[w x y z]``, unit within
  :data:`QUATERNION_NORM_TOLERANCE`);
- ``translation_m`` (N, 3): the palm position in the object frame, metres;
- ``joint_angles_rad`` (N, J): joints in the hand's joint order, or in the order of the
  header's ``joint_names``; radians;
- ``pregrasp_joints_rad``, ``squeeze_joints_rad`` (N, J), optional: joint targets of the
  approach and of the squeeze, same column order.

:func:`read_grasp_file` checks everything and raises :class:`GraspFileError` naming the
file, the row, the field, the bad value and the valid choices.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.grasp import ROTATION_TOLERANCE
from cotograsp_gym.grasp_files.table import GraspTable, ObjectRef

FORMAT_NAME = "cotograsp-grasps"
FORMAT_VERSION = 1
# The one frame statement of version 1: (rotation, translation) is the pose of the hand's
# palm body (HandSpec.palm_body) in the object frame.
FRAME = "palm_body_in_object"
# Ours: a quaternion whose norm is off 1 by more than this is refused (it is then normalised).
# float32 storage (~6e-8 per component) and exports printed to 6 decimals (<= ~2e-6) are far
# inside it; a norm off by 1e-4 is not rounding but a wrong value.
QUATERNION_NORM_TOLERANCE = 1e-4
# Rotation matrices: the tolerance of cotograsp_gym.grasp.Grasp (max |R^T R - I|, |det R - 1|).
ROTATION_MATRIX_TOLERANCE = ROTATION_TOLERANCE
HEADER_KEYS = ("format", "version", "hand", "palm_body", "frame", "objects", "topologies",
               "joint_names", "notes", "source")
REQUIRED_HEADER_KEYS = ("format", "version", "hand", "palm_body", "frame", "objects")
OBJECT_KEYS = ("id", "mesh", "scale", "predecomposed")
ARRAYS = ("header", "object_index", "topology_index", "rotation", "quaternion_wxyz",
          "translation_m", "joint_angles_rad", "pregrasp_joints_rad", "squeeze_joints_rad")
REQUIRED_ARRAYS = ("header", "object_index", "translation_m", "joint_angles_rad")
JOINT_ARRAYS = ("joint_angles_rad", "pregrasp_joints_rad", "squeeze_joints_rad")


class GraspFileError(CoToGraspError, ValueError):
    """A grasp file that cannot be read: names the file, the row, the field and the problem.

    Attributes:
        path: the file.
        row: the bad row (0-based), or None for a file-level problem.
        field: the member or header key at fault, or None.
        problem: what is wrong, with the bad value and the valid choices.
    """

    def __init__(self, path: str | os.PathLike, problem: str, *, row: int | None = None,
                 field: str | None = None):
        self.path = str(path)
        self.row = row
        self.field = field
        self.problem = problem
        where = "".join([f": row {row}" if row is not None else "",
                         f": field {field!r}" if field is not None else ""])
        super().__init__(f"{self.path}{where}: {problem}")


# ------------------------------------------------------------------------- rotations


def quaternion_to_matrix(quaternion_wxyz: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3, 3) rotation matrices of (N, 4) unit quaternions ``[w x y z]`` (normalised here)."""
    q = np.asarray(quaternion_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def rotation_errors(rotations: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) max of |R^T R - I| and |det R - 1| of (N, 3, 3) matrices."""
    gram = np.swapaxes(rotations, -1, -2) @ rotations
    ortho = np.abs(gram - np.eye(3)).max(axis=(-2, -1))
    return np.maximum(ortho, np.abs(np.linalg.det(rotations) - 1.0))


# ------------------------------------------------------------------------- writing


def _header_bytes(header: Mapping[str, Any]) -> NDArray[np.uint8]:
    return np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)


def _object_entry(ref: ObjectRef, folder: Path) -> dict[str, Any]:
    if ref.object_id is not None:
        return {"id": ref.object_id}
    mesh = Path(ref.mesh_path).resolve()
    try:
        text = mesh.relative_to(folder).as_posix()
    except ValueError:  # not below the file's folder: absolute
        text = mesh.as_posix()
    entry: dict[str, Any] = {"mesh": text, "scale": float(ref.scale)}
    if ref.predecomposed is not None:
        entry["predecomposed"] = bool(ref.predecomposed)
    return entry


def write_grasp_file(path: str | os.PathLike, table: GraspTable) -> Path:
    """Write ``table`` as a ``cotograsp-grasps`` v1 file (rotation matrices, hand joint order).

    Mesh paths are written relative to the file's folder when they lie below it, else
    absolute. Notes are kept (header ``notes``) when any row has one. Returns the path.
    """
    from cotograsp_gym.hands.spec import load_hand

    path = Path(path)
    hand = load_hand(table.hand)
    folder = path.resolve().parent
    unknown = sorted({t for t in table.topologies if t is not None} - set(hand.topology_ids))
    if unknown:
        raise GraspFileError(path, f"unknown topologies {unknown} for hand {hand.id}; valid: "
                             f"{', '.join(hand.topology_ids)}", field="topologies")
    topologies = [t for t in hand.topology_ids if t in set(table.topologies)]
    header: dict[str, Any] = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "hand": hand.id,
        "palm_body": hand.palm_body, "frame": FRAME,
        "objects": [_object_entry(ref, folder) for ref in table.objects],
        "topologies": topologies, "joint_names": list(hand.joint_names),
    }
    if any(table.notes):
        header["notes"] = [dict(n) for n in table.notes]
    if table.source:
        header["source"] = table.source
    arrays: dict[str, NDArray[Any]] = {
        "header": _header_bytes(header),
        "object_index": np.asarray(table.object_index, np.int64),
        "topology_index": np.asarray(
            [-1 if t is None else topologies.index(t) for t in table.topologies], np.int64),
        "rotation": np.asarray(table.rotation, np.float64),
        "translation_m": np.asarray(table.translation_m, np.float64),
        "joint_angles_rad": np.asarray(table.joint_angles_rad, np.float64),
    }
    for name in ("pregrasp_joints_rad", "squeeze_joints_rad"):
        if getattr(table, name) is not None:
            arrays[name] = np.asarray(getattr(table, name), np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as handle:  # a file object: np.savez adds no ".npz" suffix
        np.savez_compressed(handle, **arrays)
    return path


# ------------------------------------------------------------------------- reading


def _members(path: Path) -> dict[str, NDArray[Any]]:
    """Every member of the archive as a plain array (pickles refused)."""
    if not path.is_file():
        raise GraspFileError(path, "no such grasp file")
    if not zipfile.is_zipfile(path):
        raise GraspFileError(path, "not a cotograsp-grasps file (an .npz zip archive of .npy arrays)")
    out: dict[str, NDArray[Any]] = {}
    try:
        with np.load(path, allow_pickle=False) as data:
            names = list(data.files)
            unknown = sorted(set(names) - set(ARRAYS))
            if unknown:
                raise GraspFileError(path, f"unknown members {unknown}; valid members: {', '.join(ARRAYS)}")
            for name in names:
                try:
                    out[name] = np.asarray(data[name])
                except ValueError as error:  # object arrays need pickle: refused
                    raise GraspFileError(
                        path, f"member is not a plain numeric array ({error}); pickled or object "
                        "members are refused (loading never unpickles)", field=name) from None
    except (zipfile.BadZipFile, EOFError, OSError) as error:
        raise GraspFileError(path, f"damaged archive ({error})") from None
    for name, array in out.items():
        if array.dtype.kind not in "iuf" or array.dtype.kind == "O":
            raise GraspFileError(path, f"dtype {array.dtype} is not numeric; valid: integer or "
                                 "float arrays (the header: uint8)", field=name)
    missing = [name for name in REQUIRED_ARRAYS if name not in out]
    if missing:
        raise GraspFileError(path, f"missing members {missing}; required: {', '.join(REQUIRED_ARRAYS)}",
                             field=missing[0])
    return out


def _header(path: Path, raw: NDArray[Any]) -> dict[str, Any]:
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise GraspFileError(path, f"must be a 1-D uint8 array of UTF-8 JSON, got {raw.dtype} of "
                             f"shape {raw.shape}", field="header")
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise GraspFileError(path, f"not UTF-8 JSON ({error})", field="header") from None
    if not isinstance(header, dict):
        raise GraspFileError(path, f"must be a JSON object, got {type(header).__name__}", field="header")
    missing = [k for k in REQUIRED_HEADER_KEYS if k not in header]
    if missing:
        raise GraspFileError(path, f"header lacks {missing}; required keys: {', '.join(REQUIRED_HEADER_KEYS)}",
                             field=missing[0])
    unknown = sorted(set(header) - set(HEADER_KEYS))
    if unknown:
        raise GraspFileError(path, f"unknown header keys {unknown}; valid keys: {', '.join(HEADER_KEYS)}",
                             field=unknown[0])
    if header["format"] != FORMAT_NAME:
        raise GraspFileError(path, f"format {header['format']!r} is not {FORMAT_NAME!r}", field="format")
    if header["version"] != FORMAT_VERSION:
        raise GraspFileError(path, f"version {header['version']!r} is not supported; valid: {FORMAT_VERSION}",
                             field="version")
    if header["frame"] != FRAME:
        raise GraspFileError(path, f"frame {header['frame']!r} is not supported; valid: {FRAME!r} (the "
                             "palm body's pose in the object frame)", field="frame")
    return header


def _hand(path: Path, header: Mapping[str, Any]):
    from cotograsp_gym.errors import UnknownHandError
    from cotograsp_gym.hands.spec import available_hands, load_hand

    try:
        if not isinstance(header["hand"], str):
            raise UnknownHandError(header["hand"], available_hands())
        hand = load_hand(header["hand"])
    except UnknownHandError as error:
        raise GraspFileError(path, str(error), field="hand") from None
    if header["palm_body"] != hand.palm_body:
        raise GraspFileError(path, f"palm body {header['palm_body']!r} is not hand {hand.id}'s palm "
                             f"body; valid: {hand.palm_body!r}", field="palm_body")
    return hand


def _object_ref(path: Path, index: int, entry: Any) -> ObjectRef:
    field = f"objects[{index}]"
    if not isinstance(entry, dict):
        raise GraspFileError(path, f"must be a JSON object with 'id' or 'mesh', got {entry!r}", field=field)
    unknown = sorted(set(entry) - set(OBJECT_KEYS))
    if unknown:
        raise GraspFileError(path, f"unknown keys {unknown}; valid: {', '.join(OBJECT_KEYS)}", field=field)
    if ("id" in entry) == ("mesh" in entry):
        raise GraspFileError(path, f"must have exactly one of 'id' and 'mesh', got {entry!r}", field=field)
    if "id" in entry:
        if set(entry) != {"id"}:
            raise GraspFileError(path, f"a registered id takes no scale or predecomposed flag, got {entry!r}",
                                 field=field)
        return ObjectRef(object_id=_registered_id(path, field, entry["id"]))
    mesh = entry["mesh"]
    if not isinstance(mesh, str) or not mesh:
        raise GraspFileError(path, f"mesh must be a path string, got {mesh!r}", field=field)
    mesh_path = Path(mesh).expanduser()
    if not mesh_path.is_absolute():
        mesh_path = path.resolve().parent / mesh_path
    if not mesh_path.is_file():
        raise GraspFileError(path, f"mesh file {mesh!r} does not exist (looked for {mesh_path}; a relative "
                             "path is relative to the grasp file's folder)", field=field)
    scale = entry.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (np.isfinite(scale) and scale > 0):
        raise GraspFileError(path, f"scale {scale!r} must be a positive finite number", field=field)
    predecomposed = entry.get("predecomposed")
    if predecomposed is not None and not isinstance(predecomposed, bool):
        raise GraspFileError(path, f"predecomposed {predecomposed!r} must be true, false or absent", field=field)
    return ObjectRef(mesh_path=str(mesh_path.resolve()), scale=float(scale), predecomposed=predecomposed)


def _registered_id(path: Path, field: str, object_id: Any) -> str:
    """``object_id`` if it names a registered object (not built here), else an error."""
    from cotograsp_gym.errors import AssetNotFoundError, UnknownObjectError
    from cotograsp_gym.objects.sets import get_object

    if not isinstance(object_id, str) or not object_id:
        raise GraspFileError(path, f"id must be an object id string, got {object_id!r}", field=field)
    try:
        return get_object(object_id, build=False).id
    except UnknownObjectError as error:
        raise GraspFileError(path, str(error), field=field) from None
    except AssetNotFoundError:  # registered, not yet in the object cache: built when scored
        return object_id


def _rows(path: Path, arrays: Mapping[str, NDArray[Any]]) -> int:
    n = len(arrays["object_index"]) if arrays["object_index"].ndim == 1 else -1
    if n < 0:
        raise GraspFileError(path, f"must have shape (N,), got {arrays['object_index'].shape}",
                             field="object_index")
    return n


def _float_rows(path: Path, arrays: Mapping[str, NDArray[Any]], name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Member ``name`` of ``shape`` (-1: any size), finite, as float64."""
    array = arrays[name]
    if array.ndim != len(shape) or any(s >= 0 and a != s for a, s in zip(array.shape, shape)):
        text = "(" + ", ".join("J" if s < 0 else str(s) for s in shape) + ")"
        raise GraspFileError(path, f"must have shape {text}, got {array.shape}", field=name)
    array = array.astype(np.float64)
    bad = ~np.isfinite(array)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise GraspFileError(path, f"value {array[row].tolist()!r} is not finite (NaN or inf); every value "
                             "must be a finite number", row=row, field=name)
    return array


def _index_rows(path: Path, arrays: Mapping[str, NDArray[Any]], name: str, n: int, size: int,
                allow_none: bool, choices: Sequence[str]) -> NDArray[np.int64]:
    array = arrays[name]
    if array.shape != (n,) or array.dtype.kind not in "iu":
        raise GraspFileError(path, f"must be an integer array of shape ({n},), got {array.dtype} of shape "
                             f"{array.shape}", field=name)
    array = array.astype(np.int64)
    low = -1 if allow_none else 0
    bad = np.flatnonzero((array < low) | (array >= size))
    if len(bad):
        row = int(bad[0])
        valid = f"{low}..{size - 1}" if size else ("-1" if allow_none else "none (the list is empty)")
        raise GraspFileError(path, f"index {int(array[row])} is out of range; valid: {valid} "
                             f"({', '.join(choices) or 'no entries'}{', -1 = none' if allow_none else ''})",
                             row=row, field=name)
    return array


def _joint_columns(path: Path, header: Mapping[str, Any], hand) -> NDArray[np.int64]:
    """For each hand joint (hand order), its column in the file's joint arrays."""
    names = header.get("joint_names")
    if names is None:
        return np.arange(hand.n_joints)
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise GraspFileError(path, f"must be a list of joint name strings, got {names!r}", field="joint_names")
    valid = list(hand.joint_names)
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise GraspFileError(path, f"unknown joint names {unknown} for hand {hand.id}; valid: {', '.join(valid)}",
                             field="joint_names")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise GraspFileError(path, f"joint names {repeated} appear more than once", field="joint_names")
    missing = [n for n in valid if n not in names]
    if missing:
        raise GraspFileError(path, f"hand {hand.id} joints {missing} have no column; give all "
                             f"{hand.n_joints}: {', '.join(valid)}", field="joint_names")
    return np.asarray([names.index(n) for n in valid], np.int64)


def read_grasp_file(path: str | os.PathLike) -> GraspTable:
    """Read a ``cotograsp-grasps`` v1 file into a :class:`GraspTable` (hand joint order).

    Raises:
        GraspFileError: naming the file, row, field, bad value and valid choices for any
            missing, damaged or inconsistent member or header key.
    """
    path = Path(path)
    arrays = _members(path)
    header = _header(path, arrays["header"])
    hand = _hand(path, header)
    objects = header["objects"]
    if not isinstance(objects, list) or not objects:
        raise GraspFileError(path, f"must be a non-empty list of objects, got {objects!r}", field="objects")
    refs = tuple(_object_ref(path, i, entry) for i, entry in enumerate(objects))
    topologies = header.get("topologies", [])
    if not isinstance(topologies, list):
        raise GraspFileError(path, f"must be a list of topology ids, got {topologies!r}", field="topologies")
    for i, topology in enumerate(topologies):
        if topology not in hand.topology_ids:
            raise GraspFileError(path, f"unknown topology {topology!r} for hand {hand.id}; valid: "
                                 f"{', '.join(hand.topology_ids)}", field=f"topologies[{i}]")
    n = _rows(path, arrays)
    object_index = _index_rows(path, arrays, "object_index", n, len(refs), False,
                               [r.object_id or Path(r.mesh_path).name for r in refs])
    if "topology_index" in arrays:
        topology_index = _index_rows(path, arrays, "topology_index", n, len(topologies), True, topologies)
    else:
        topology_index = np.full(n, -1, np.int64)
    if ("rotation" in arrays) == ("quaternion_wxyz" in arrays):
        raise GraspFileError(path, "needs exactly one of the members 'rotation' (N, 3, 3) and "
                             "'quaternion_wxyz' (N, 4)", field="rotation")
    if "rotation" in arrays:
        rotation = _float_rows(path, arrays, "rotation", (n, 3, 3))
        errors = rotation_errors(rotation) if n else np.zeros(0)
        bad = np.flatnonzero(errors > ROTATION_MATRIX_TOLERANCE)
        if len(bad):
            row = int(bad[0])
            raise GraspFileError(path, f"matrix {rotation[row].tolist()!r} is not a proper rotation "
                                 f"(deviation {errors[row]:.3g} > tolerance {ROTATION_MATRIX_TOLERANCE:g} "
                                 "of max |R^T R - I| and |det R - 1|)", row=row, field="rotation")
    else:
        quaternion = _float_rows(path, arrays, "quaternion_wxyz", (n, 4))
        norms = np.linalg.norm(quaternion, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE)
        if len(bad):
            row = int(bad[0])
            raise GraspFileError(path, f"quaternion [w x y z] {quaternion[row].tolist()!r} has norm "
                                 f"{norms[row]:.6g}; a unit quaternion is required (|norm - 1| <= "
                                 f"{QUATERNION_NORM_TOLERANCE:g})", row=row, field="quaternion_wxyz")
        rotation = quaternion_to_matrix(quaternion)
    translation = _float_rows(path, arrays, "translation_m", (n, 3))
    columns = _joint_columns(path, header, hand)
    joints: dict[str, NDArray[np.float64] | None] = {}
    for name in JOINT_ARRAYS:
        if name not in arrays:
            joints[name] = None
            continue
        array = arrays[name]
        if array.ndim == 2 and array.shape[0] == n and array.shape[1] != hand.n_joints:
            raise GraspFileError(path, f"has {array.shape[1]} joint columns; hand {hand.id} has "
                                 f"{hand.n_joints} joints ({', '.join(hand.joint_names)})", field=name)
        joints[name] = _float_rows(path, arrays, name, (n, hand.n_joints))[:, columns]
    notes = header.get("notes")
    if notes is not None and (not isinstance(notes, list) or len(notes) != n
                              or not all(isinstance(x, dict) for x in notes)):
        raise GraspFileError(path, f"must be a list of {n} JSON objects (one per row)", field="notes")
    source = header.get("source", "")
    return GraspTable(
        hand=hand.id, objects=refs, object_index=object_index,
        topologies=tuple(None if i < 0 else topologies[i] for i in topology_index),
        rotation=rotation, translation_m=translation, joint_angles_rad=joints["joint_angles_rad"],
        pregrasp_joints_rad=joints["pregrasp_joints_rad"], squeeze_joints_rad=joints["squeeze_joints_rad"],
        notes=tuple(notes) if notes is not None else (),
        source=f"{path} ({FORMAT_NAME} v{FORMAT_VERSION})" + (f"; {source}" if source else ""),
    )


# ------------------------------------------------------------------------- from records


def table_from_records(records: Sequence[Mapping[str, Any]]) -> GraspTable:
    """The grasps of episode records (``episodes.jsonl`` of a run) as a table, in record
    order: registered object ids, requested topologies and planner targets as recorded.
    Records without a grasp (planner errors) are left out.

    Raises:
        GraspFileError: records of several hands, or a grasp field that is malformed.
    """
    from cotograsp_gym.grasp import Grasp

    rows = [r for r in records if isinstance(r.get("grasp"), dict)]
    hands = sorted({str(r.get("hand")) for r in rows})
    if len(hands) != 1:
        raise GraspFileError("records", f"need the grasps of exactly one hand, got hands {hands}")
    grasps = []
    for i, record in enumerate(rows):
        try:
            grasps.append(Grasp.from_record(record["grasp"]))
        except ValueError as error:
            raise GraspFileError("records", str(error), row=i, field="grasp") from None
    ids = list(dict.fromkeys(str(r["object"]) for r in rows))

    def stacked(name):
        values = [getattr(g, name) for g in grasps]
        if all(v is None for v in values):
            return None
        if any(v is None for v in values):
            raise GraspFileError("records", f"only some grasps have {name}", field=name)
        return np.stack(values)

    return GraspTable(
        hand=hands[0], objects=tuple(ObjectRef(object_id=i) for i in ids),
        object_index=np.asarray([ids.index(str(r["object"])) for r in rows], np.int64),
        topologies=tuple(r.get("requested_topology") for r in rows),
        rotation=np.stack([g.rotation for g in grasps]), translation_m=np.stack([g.translation_m for g in grasps]),
        joint_angles_rad=np.stack([g.joint_angles_rad for g in grasps]),
        pregrasp_joints_rad=stacked("pregrasp_joints_rad"), squeeze_joints_rad=stacked("squeeze_joints_rad"),
        source="episode records",
    )
