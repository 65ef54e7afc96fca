"""Pictures of :mod:`cotograsp_gym.objects` and the ``objects`` command of ``python -m cotograsp_gym``.

``python -m cotograsp_gym objects list [SET]`` prints the sets, or one set's objects with
their size, convexity and pieces (built objects only; nothing is built).
``python -m cotograsp_gym objects show ID [--out FILE.png]`` prints one object's
processing record (building it if needed) and can draw it.
``python -m cotograsp_gym objects build-cache SET [--workers N] [--sheet FILE.png]`` builds
a set (a name or a mesh folder) into the cache, prints each object's time and outcome,
and draws a contact sheet of the set (default ``<cache root>/sheets/<set>.png``).

Drawings are flat-shaded orthographic views of the watertight meshes (painter's
algorithm with matplotlib's ``PolyCollection``: no OpenGL needed).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cotograsp_gym.errors import AssetNotFoundError, UnknownObjectError
from cotograsp_gym.objects.build import build_object_set
from cotograsp_gym.objects.sets import get_object, open_object_set
from cotograsp_gym.objects.sources import GENERATED_SET_FILES, available_object_sets
from cotograsp_gym.objects.spec import MeshObjectSpec, ObjectSpec
from cotograsp_gym.paths import cache_root

_VIEW_AZIMUTH_DEG = 35.0
_VIEW_ELEVATION_DEG = 25.0
_LIGHT = np.array([0.4, -0.5, 0.77])


def _view_rotation() -> np.ndarray:
    """Rows: screen right, screen up, towards the viewer (object frame, z up)."""
    az, el = math.radians(_VIEW_AZIMUTH_DEG), math.radians(_VIEW_ELEVATION_DEG)
    toward = np.array([math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), math.sin(el)])
    right = np.cross([0.0, 0.0, 1.0], toward)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(toward, right), toward])


def _object_mesh(obj: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(obj, MeshObjectSpec):
        return obj.mesh
    import trimesh

    # Primitive objects: a mesh of each piece, for drawing only.
    meshes = []
    for piece in obj.pieces:
        s = piece.size_m
        if piece.geom_type == "box":
            mesh = trimesh.creation.box(extents=2.0 * np.array(s[:3]))
        elif piece.geom_type == "sphere":
            mesh = trimesh.creation.icosphere(subdivisions=3, radius=s[0])
        elif piece.geom_type == "cylinder":
            mesh = trimesh.creation.cylinder(radius=s[0], height=2.0 * s[1], sections=48)
        else:
            mesh = trimesh.creation.capsule(radius=s[0], height=2.0 * s[1])
        from cotograsp_gym.geometry import quat_to_matrix

        transform = np.eye(4)
        transform[:3, :3] = quat_to_matrix(np.array(piece.quat))
        transform[:3, 3] = piece.pos_m
        meshes.append(mesh.apply_transform(transform))
    merged = trimesh.util.concatenate(meshes)
    return np.asarray(merged.vertices), np.asarray(merged.faces)


def draw_object(axis, obj: ObjectSpec, title: str | None = None, scale_m: float | None = None):
    """Draw one object into a matplotlib axis (flat-shaded, orthographic)."""
    from matplotlib.collections import PolyCollection

    vertices, faces = _object_mesh(obj)
    rotation = _view_rotation()
    screen = vertices @ rotation.T
    tri = screen[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normals, axis=1)
    visible = (normals[:, 2] > 0.0) & (length > 0.0)
    tri, normals, length = tri[visible], normals[visible], length[visible]
    order = np.argsort(tri[:, :, 2].mean(axis=1))  # far first
    tri, normals, length = tri[order], normals[order], length[order]
    light = (rotation @ _LIGHT) / np.linalg.norm(_LIGHT)
    shade = 0.35 + 0.65 * np.clip((normals / length[:, None]) @ light, 0.0, 1.0)
    base = np.array([0.85, 0.55, 0.2])
    colours = np.clip(shade[:, None] * base, 0.0, 1.0)
    axis.add_collection(PolyCollection(tri[:, :, :2], facecolors=colours, edgecolors="none"))
    half = scale_m if scale_m is not None else float(np.abs(screen[:, :2]).max()) * 1.05
    axis.set_xlim(-half, half)
    axis.set_ylim(-half, half)
    axis.set_aspect("equal")
    axis.set_xticks([])
    axis.set_yticks([])
    if title:
        axis.set_title(title, fontsize=7)


def _caption(obj: ObjectSpec) -> str:
    size = 200.0 * np.asarray(obj.half_extent_m)
    return (
        f"{obj.id.rpartition('/')[2]}\n{size[0]:.0f}x{size[1]:.0f}x{size[2]:.0f} cm"
        f"  c={obj.convexity:.2f}"
    )


def contact_sheet(
    objects: Sequence[ObjectSpec], out: Path, title: str = "", dpi: int = 110
) -> Path:
    """Write a PNG grid of objects, each at its own scale, captioned with size and convexity."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(8, max(1, len(objects)))
    rows = max(1, math.ceil(len(objects) / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(1.7 * columns, 1.9 * rows), squeeze=False)
    for axis in axes.ravel():
        axis.axis("off")
    for axis, obj in zip(axes.ravel(), objects):
        axis.axis("on")
        for spine in axis.spines.values():
            spine.set_visible(False)
        draw_object(axis, obj, _caption(obj))
    if title:
        figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=dpi)
    plt.close(figure)
    return out


# ---------------------------------------------------------------------------- CLI


def _list(set_name: str | None, cache_dir: str | None) -> int:
    if set_name is None:
        for name in available_object_sets():
            print(name)
        return 0
    from cotograsp_gym.objects.build import _subset_ids
    from cotograsp_gym.objects.sources import _generated_subsets

    print(f"{'id':32s} {'size (cm)':>16s} {'c':>5s} {'pieces':>6s}  description")
    if set_name in GENERATED_SET_FILES or set_name in _generated_subsets():
        for object_id in _subset_ids(set_name):
            try:
                _print_row(get_object(object_id, cache_dir=cache_dir, build=False))
            except AssetNotFoundError:
                print(f"{object_id:32s} {'(not built)':>16s}")
        return 0
    try:
        opened = open_object_set(set_name, cache_dir=cache_dir, build=False)
    except AssetNotFoundError as error:
        print(f"{set_name}: {error}")
        return 1
    for obj in opened.objects:
        _print_row(obj)
    for skipped in opened.skipped:
        print(f"{skipped.id:32s} SKIPPED: {skipped.reason}")
    for file, reason in opened.ignored:
        print(f"{'(ignored) ' + file:32s} {reason}")
    return 0


def _print_row(obj: ObjectSpec) -> None:
    size = 200.0 * np.asarray(obj.half_extent_m)
    dims = "x".join(f"{v:.1f}" for v in size)
    print(f"{obj.id:32s} {dims:>16s} {obj.convexity:5.2f} {len(obj.pieces):6d}  {obj.description}")


def _show(object_id: str, out: str | None, cache_dir: str | None) -> int:
    obj = get_object(object_id, cache_dir=cache_dir)
    _print_row(obj)
    if isinstance(obj, MeshObjectSpec):
        meta = obj.meta
        for key in (
            "key",
            "source",
            "units_note",
            "repair_notes",
            "decomposition",
            "n_pieces",
            "volume_m3",
            "convexity",
            "half_extent_m",
            "bounding_radius_m",
            "com_m",
            "n_faces",
            "sdf_spacing_m",
            "sdf_shape",
            "sdf_error_max_m",
            "sdf_error_p99_m",
            "sdf_error_inside_max_m",
            "build_time_s",
        ):
            print(f"  {key}: {meta.get(key)}")
    if out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axis = plt.subplots(figsize=(4, 4))
        draw_object(axis, obj, _caption(obj))
        figure.savefig(out, dpi=130)
        plt.close(figure)
        print(f"wrote {out}")
    return 0


def _build(
    set_name: str, workers: int, sheet: str | None, cache_dir: str | None, units: str
) -> int:
    started = time.perf_counter()
    records = build_object_set(set_name, cache_dir=cache_dir, workers=workers, units=units)
    total = time.perf_counter() - started
    failed = 0
    for record in records:
        state = "cached" if record.cached else "built"
        if record.error:
            state, failed = f"SKIPPED: {record.error}", failed + 1
        elif record.warning:
            state += f"; CHECK: {record.warning}"
        print(f"{record.id:40s} {record.seconds:7.2f} s  {state}")
    built = sum(1 for r in records if not r.cached and not r.error)
    print(
        f"{len(records)} objects ({built} built, {len(records) - built - failed} cached, "
        f"{failed} skipped) in {total:.1f} s; cache {cache_root(cache_dir)}"
    )
    opened = open_object_set(set_name, cache_dir=cache_dir, build=False, units=units)
    for file, reason in opened.ignored:
        print(f"ignored {file}: {reason}")
    name = opened.name.replace(":", "_").replace("/", "_")
    out = Path(sheet) if sheet else cache_root(cache_dir) / "sheets" / f"{name}.png"
    contact_sheet(opened.objects, out, title=f"object set {opened.name} ({len(opened.objects)})")
    print(f"contact sheet: {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m cotograsp_gym objects``."""
    parser = argparse.ArgumentParser(prog="python -m cotograsp_gym objects")
    parser.add_argument(
        "--cache-dir", default=None, help="object cache root (else $COTOGRASP_CACHE)"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    listing = commands.add_parser("list", help="print the sets, or one set's objects")
    listing.add_argument("set", nargs="?", default=None)
    show = commands.add_parser("show", help="print (and draw) one object")
    show.add_argument("id")
    show.add_argument("--out", default=None, help="PNG file to draw the object into")
    build = commands.add_parser("build-cache", help="build a set into the cache, draw its sheet")
    build.add_argument("set", help="a set name or a folder of meshes")
    build.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes building at once (a tqdm bar shows progress)",
    )
    build.add_argument("--sheet", default=None, help="contact sheet PNG path")
    build.add_argument("--units", default="auto", help="folder sets: auto, m, cm, mm or scale:<factor>")
    args = parser.parse_args(argv)
    if args.command == "build-cache" and args.workers < 1:
        parser.error(f"--workers must be >= 1, not {args.workers}")
    if args.command == "build-cache":
        from cotograsp_gym.objects.meshes import UNIT_CHOICES, check_units

        try:
            check_units(args.units)
        except ValueError:
            parser.error(f"--units {args.units!r} is not one of {UNIT_CHOICES}")
    try:
        if args.command == "list":
            return _list(args.set, args.cache_dir)
        if args.command == "show":
            return _show(args.id, args.out, args.cache_dir)
        return _build(args.set, args.workers, args.sheet, args.cache_dir, args.units)
    except (AssetNotFoundError, UnknownObjectError) as error:  # one line, no traceback
        print(f"error: {error}", file=sys.stderr)
        return 2
