"""MkDocs hook: a tree of symbolic links in which the source folders sit where they import.

``setup.py`` installs the top-level folders under one name (``planners/`` is
``cotograsp_gym.planners``, ``hands/`` is ``cotograsp_gym.hands.assets``, ...). griffe, which
mkdocstrings uses to read the docstrings without importing anything, finds a package by its
folder, so it cannot see that mapping. Before the build this hook writes
``build/api_src/cotograsp_gym/``: links to the entries of ``cotograsp_gym/``, with each mapped
folder linked in at its import path. ``mkdocs.yml`` points the python handler's ``paths`` at
``build/api_src``. The mapping is read from ``setup.py`` (its ``FOLDERS`` literal), so the
two cannot drift apart.

It also adds the figures the pages show (``FIGURES``) to the site from where the repository
keeps them, so that no image is committed twice.
"""

from __future__ import annotations

import ast
import os
import shutil
from pathlib import Path

TREE = Path("build") / "api_src"


def folder_map(setup_py: Path) -> dict[str, str]:
    """``FOLDERS`` of setup.py (import prefix -> folder), read without running setup.py."""
    for node in ast.parse(setup_py.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "FOLDERS" for t in node.targets
        ):
            return ast.literal_eval(node.value)
    raise ValueError(f"{setup_py}: no FOLDERS mapping found")


def _link_folder(source: Path, target: Path, prefix: str, mapping: dict[str, str]) -> None:
    """Link the entries of ``source`` into ``target`` (a real folder). An entry that is the
    parent of a mapped prefix (``cotograsp_gym.hands`` holds ``.assets``) becomes a real
    folder whose entries are linked in turn, so that nothing is ever written through a link
    into the source tree."""
    target.mkdir(parents=True, exist_ok=True)
    for entry in sorted(source.iterdir()):
        if entry.name == "__pycache__" or (target / entry.name).exists():
            continue
        dotted = f"{prefix}.{entry.name}"
        if entry.is_dir() and any(p.startswith(dotted + ".") for p in mapping):
            _link_folder(entry, target / entry.name, dotted, mapping)
        else:
            os.symlink(entry.resolve(), target / entry.name)


def build_tree(root: Path, tree: Path | None = None) -> Path:
    """Write the link tree (default ``root/build/api_src``); returns its path."""
    mapping = folder_map(root / "setup.py")
    tree = root / TREE if tree is None else tree
    if tree.exists():
        shutil.rmtree(tree)
    # parents before children: cotograsp_gym first, then cotograsp_gym.hands.assets, ...
    for prefix, folder in sorted(mapping.items(), key=lambda kv: kv[0].count(".")):
        _link_folder(root / folder, tree.joinpath(*prefix.split(".")), prefix, mapping)
    return tree


REPO_ROOT = Path(__file__).resolve().parents[2]  # docs/hooks/api_tree.py -> the repository


def on_startup(command, dirty, **kwargs):
    # The first event of a build, before any plugin reads its config: mkdocstrings drops
    # search paths that do not exist yet, so the tree must be there before it starts.
    build_tree(REPO_ROOT)


# Figures the pages show, taken from where the repository keeps them (not copied into docs/):
# site path -> file, relative to the repository root.
FIGURES = {
    "assets/default_sheet.png": "objects/default_sheet.png",
    "assets/shadow_handprint.png": "hands/shadow/handprint.png",
    "assets/allegro_handprint.png": "hands/allegro/handprint.png",
    "assets/shadow_type_templates.png": "hands/shadow/type_templates.png",
    "assets/allegro_type_templates.png": "hands/allegro/type_templates.png",
    "assets/gallery_cotograsp_shadow.png":
        "results/reference/full_default/report/gallery_cotograsp_shadow.png",
    "assets/type_freq_shadow_paper.png":
        "results/reference/full_default/report/type_freq_shadow_paper.png",
    "assets/sr_convexity_shadow_paper.png":
        "results/reference/full_default/report/sr_convexity_shadow_paper.png",
    "assets/tc_per_topology_shadow_paper.png":
        "results/reference/full_default/report/tc_per_topology_shadow_paper.png",
}


def on_files(files, config, **kwargs):
    from mkdocs.structure.files import File

    for uri, source in FIGURES.items():
        files.append(File.generated(config, uri, abs_src_path=str(REPO_ROOT / source)))
    return files
