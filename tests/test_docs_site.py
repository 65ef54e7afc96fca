"""The documentation site's parts that a strict build does not check by itself, in seconds.

``mkdocs build --strict`` (in ``.ci/run``) fails on broken links, missing anchors and pages
left out of the nav; these tests check the hook that lets mkdocstrings read the installed
layout (``docs/hooks/api_tree.py``) and that nav and pages agree, without building.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import yaml  # PyYAML comes with mkdocs (the docs extra, part of the test extra)

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _hook():
    spec = importlib.util.spec_from_file_location("api_tree", DOCS / "hooks" / "api_tree.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _nav_pages(nav) -> list[str]:
    pages = []
    for item in nav:
        value = next(iter(item.values())) if isinstance(item, dict) else item
        pages.extend(_nav_pages(value) if isinstance(value, list) else [value])
    return pages


def _config() -> dict:
    # mkdocs.yml holds no python tags, so the safe loader reads it
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))


def test_every_page_is_in_the_nav_and_every_nav_entry_exists():
    nav = _nav_pages(_config()["nav"])
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")
                   if "hooks" not in p.relative_to(DOCS).parts)
    assert sorted(nav) == pages


def test_the_link_tree_puts_each_folder_at_its_import_path(tmp_path):
    hook = _hook()
    mapping = hook.folder_map(ROOT / "setup.py")
    assert mapping["cotograsp_gym.planners"] == "planners"
    tree = hook.build_tree(ROOT, tmp_path / "api_src")
    base = tree / "cotograsp_gym" / "planners" / "base.py"
    assert base.resolve() == (ROOT / "planners" / "base.py").resolve()
    assert (tree / "cotograsp_gym" / "hands" / "assets" / "shadow").resolve() == (ROOT / "hands" / "shadow").resolve()
    assert (tree / "cotograsp_gym" / "hands" / "spec.py").resolve() == (ROOT / "cotograsp_gym" / "hands" / "spec.py").resolve()
    # folders that hold a mapped child are real folders: nothing is written into the sources
    assert not (tree / "cotograsp_gym" / "hands").is_symlink()
    assert not (ROOT / "cotograsp_gym" / "hands" / "assets").exists()


def test_the_mkdocstrings_paths_point_at_the_tree():
    plugins = _config()["plugins"]
    python = next(p["mkdocstrings"] for p in plugins if isinstance(p, dict) and "mkdocstrings" in p)
    assert python["handlers"]["python"]["paths"] == [str(_hook().TREE)]


def test_the_figures_the_pages_show_exist():
    for uri, source in _hook().FIGURES.items():
        assert (ROOT / source).is_file(), (uri, source)
