"""Which files of a folder of meshes are objects, and why the others are not (:func:`scan_folder`).

The naming rule of folder sets (``folder:<folder name>/<mesh name>``, optionally nested one
level as YCB-style ``NAME/textured.obj`` layouts) lives here; the registry that opens them is
:mod:`cotograsp_gym.objects.sets`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from cotograsp_gym.errors import AssetNotFoundError

# ------------------------------------------------------------------ folder sets


# Formats that are 3D meshes but are not read (a file of one of these is listed as skipped).
OTHER_MESH_SUFFIXES = (
    ".off", ".glb", ".gltf", ".fbx", ".dae", ".3ds", ".3mf", ".blend", ".wrl", ".x3d",
    ".vtk", ".step", ".stp", ".iges", ".igs", ".usd", ".usda", ".usdc", ".usdz", ".xyz",
)  # fmt: skip


@dataclass(frozen=True)
class FolderScan:
    """What a mesh folder holds (:func:`scan_folder`).

    Attributes:
        meshes: object name -> mesh file, sorted by name.
        skipped: ``(name, file relative to the folder, reason)`` for every file that is
            meant as a mesh but is not loaded: another 3D format, a dangling symbolic
            link, a name that collides beyond repair.
        ignored: ``(file, reason)`` for the other, non-hidden files (textures, materials,
            notes): listed, never counted as skipped objects.
    """

    meshes: dict[str, Path]
    skipped: tuple[tuple[str, str, str], ...] = ()
    ignored: tuple[tuple[str, str], ...] = ()


def scan_folder(folder: str | os.PathLike[str]) -> FolderScan:
    """The mesh files of a folder set, and every other file with why it is not loaded.

    Files directly in the folder are named by their stem. A sub-folder (searched two
    levels deep, as ``NAME/textured.obj`` or ``NAME/google_16k/textured.obj``) holding
    one mesh names it by the sub-folder; holding several, by ``<sub-folder>-<stem>``.
    Where two files would get one name (``cup.obj`` and ``cup.stl``), each of them is
    named by its path inside the folder instead, extension kept, with ``/`` as ``-``
    (``cup.obj``, ``cup.stl``); a file whose name still collides is skipped with a
    reason. Hidden files and folders are ignored. Order: sorted by name.

    Raises:
        AssetNotFoundError: the folder does not exist (or is not a folder).
    """
    folder = Path(folder)
    if not folder.is_dir():
        what = "is a file, not a folder" if folder.exists() else "does not exist"
        raise AssetNotFoundError(f"object folder {str(folder)!r} {what}")
    listing = _FolderListing(folder)
    found = _unique_names(listing.candidates(), listing)
    return FolderScan(dict(sorted(found.items())), tuple(listing.skipped), tuple(listing.ignored))


@dataclass
class _FolderListing:
    """The files of one mesh folder as :func:`scan_folder` meets them, with the skipped and
    ignored ones (and their reasons) collected in that order."""

    folder: Path
    skipped: list[tuple[str, str, str]] = field(default_factory=list)
    ignored: list[tuple[str, str]] = field(default_factory=list)

    def relative(self, path: Path) -> str:
        """``path`` inside the folder, with ``/``."""
        return path.relative_to(self.folder).as_posix()

    def hidden(self, path: Path) -> bool:
        """Whether ``path`` or a folder above it (inside the folder) is hidden."""
        return any(part.startswith(".") for part in path.relative_to(self.folder).parts)

    def candidates(self) -> list[tuple[str, Path]]:
        """(preferred name, mesh file) of every readable mesh, before collisions are settled:
        a file's stem; a sub-folder's name for its one mesh, ``<sub-folder>-<stem>`` for each
        of several."""
        candidates: list[tuple[str, Path]] = []
        for path in sorted(self.folder.iterdir()):
            if path.name.startswith("."):
                continue
            if path.is_dir():
                inside = self.meshes_of(
                    sorted(p for p in (*path.glob("*"), *path.glob("*/*")) if not self.hidden(p))
                )
                if len(inside) == 1:
                    candidates.append((path.name, inside[0]))
                else:
                    candidates.extend((f"{path.name}-{mesh.stem}", mesh) for mesh in inside)
            else:
                candidates.extend((p.stem, p) for p in self.meshes_of([path]))
        return candidates

    def meshes_of(self, paths: list[Path]) -> list[Path]:
        """The readable meshes of ``paths``; the rest go to skipped / ignored."""
        from cotograsp_gym.objects.meshes import MESH_SUFFIXES

        meshes = []
        for path in paths:
            suffix = path.suffix.lower()
            if path.is_symlink() and not path.exists():
                target = os.readlink(path)
                self.skipped.append(
                    (
                        path.stem,
                        self.relative(path),
                        f"dangling symbolic link (to {target!r}, which does not exist)",
                    )
                )
            elif not path.is_file():
                continue
            elif suffix in MESH_SUFFIXES:
                meshes.append(path)
            elif suffix in OTHER_MESH_SUFFIXES:
                self.skipped.append(
                    (
                        path.stem,
                        self.relative(path),
                        (
                            f"mesh format {suffix!r} is not read; formats read: "
                            f"{', '.join(MESH_SUFFIXES)} (convert it, e.g. with trimesh)"
                        ),
                    )
                )
            else:
                self.ignored.append((self.relative(path), f"not a mesh file ({suffix or 'no extension'})"))
        return meshes


def _unique_names(candidates: list[tuple[str, Path]], listing: _FolderListing) -> dict[str, Path]:
    """Name -> mesh file: each candidate's preferred name where no other candidate wants it,
    else its path inside the folder with ``/`` as ``-``; a file whose name still collides is
    skipped (into ``listing.skipped``) with the file that holds the name."""
    preferred: dict[str, list[Path]] = {}
    for name, path in candidates:
        preferred.setdefault(name, []).append(path)
    found: dict[str, Path] = {}
    for name, paths in preferred.items():
        if len(paths) == 1 and name not in found:
            found[name] = paths[0]
    for name, paths in preferred.items():
        if len(paths) == 1 and found.get(name) == paths[0]:
            continue
        for path in paths:  # colliding: each is named by its path inside the folder
            unique = listing.relative(path).replace("/", "-")
            if unique in found or unique in preferred:
                other = found.get(unique) or preferred[unique][0]
                listing.skipped.append(
                    (
                        unique,
                        listing.relative(path),
                        f"its name {unique!r} is already taken by {listing.relative(other)!r}; rename the file",
                    )
                )
            else:
                found[unique] = path
    return found


def folder_meshes(folder: str | os.PathLike[str]) -> dict[str, Path]:
    """Mesh files of a folder set: name -> path (the naming rule of :func:`scan_folder`).

    Raises:
        AssetNotFoundError: the folder does not exist.
    """
    return scan_folder(folder).meshes
