"""Package layout: the repository's top-level folders are installed under ``cotograsp_gym``.

The folders stay where a reader expects them (``planners/``, ``benchmarks/``, ``hands/``,
``objects/``), but ``pip install`` puts one import name on the path, ``cotograsp_gym``, so
that nothing of ours collides with a user's ``planners`` or ``objects`` module:

    planners/    -> cotograsp_gym.planners
    benchmarks/  -> cotograsp_gym.benchmarks
    hands/       -> cotograsp_gym.hands.assets     (hand model folders, data only)
    objects/     -> cotograsp_gym.objects.catalog  (object-set definitions, data only)

Every folder with an ``__init__.py`` below them becomes a sub-package. Metadata, dependencies
and extras are in ``pyproject.toml``.
"""

from pathlib import Path

from setuptools import setup

ROOT = Path(__file__).resolve().parent
# import prefix -> folder (relative to this file)
FOLDERS = {
    "cotograsp_gym": "cotograsp_gym",
    "cotograsp_gym.planners": "planners",
    "cotograsp_gym.benchmarks": "benchmarks",
    "cotograsp_gym.hands.assets": "hands",
    "cotograsp_gym.objects.catalog": "objects",
}


def sub_packages(prefix: str, folder: str) -> list[str]:
    """``prefix`` and the dotted names of every package folder below ``folder``."""
    names = []
    for init in sorted((ROOT / folder).rglob("__init__.py")):
        rel = init.parent.relative_to(ROOT / folder).parts
        if "__pycache__" in rel:
            continue
        names.append(".".join((prefix, *rel)))
    return names


packages = [name for prefix, folder in FOLDERS.items() for name in sub_packages(prefix, folder)]
setup(
    packages=packages,
    package_dir={prefix: folder for prefix, folder in FOLDERS.items() if prefix != "cotograsp_gym"},
)
