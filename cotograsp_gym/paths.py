"""The only place that locates packaged assets and installed upstream model files.

Assets are found through the installed packages (``importlib``), never relative to the
working directory and never through environment variables. The one exception is the
writable cache of processed objects, :func:`cache_root`: an explicit argument, else the
``COTOGRASP_CACHE`` variable, else the platform's user cache directory.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from cotograsp_gym.errors import AssetNotFoundError


# The repository's data folders, as setup.py installs them.
HANDS_PACKAGE = "cotograsp_gym.hands.assets"
OBJECT_SETS_PACKAGE = "cotograsp_gym.objects.catalog"


def package_dir(package: str) -> Path:
    """Directory of an installed package, found without importing it.

    Not importing matters for gymnasium_robotics, whose import prints to stdout.
    """
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise AssetNotFoundError(
            f"package {package!r} is not installed; install cotograsp-gym with its dependencies"
        )
    return Path(next(iter(spec.submodule_search_locations)))


def data_dir() -> Path:
    """``cotograsp_gym/data``: the taxonomy tables."""
    return Path(__file__).resolve().parent / "data"


def hands_dir() -> Path:
    """The hand folders (``hands/`` in the repository, installed as
    ``cotograsp_gym.hands.assets``): one sub-folder per hand."""
    return package_dir(HANDS_PACKAGE)


def object_sets_dir() -> Path:
    """The object-set definitions (``objects/`` in the repository, installed as
    ``cotograsp_gym.objects.catalog``)."""
    return package_dir(OBJECT_SETS_PACKAGE)


def gymnasium_robotics_hand_dir() -> Path:
    """Folder of the Shadow hand MJCF shipped inside gymnasium-robotics."""
    folder = package_dir("gymnasium_robotics") / "envs" / "assets" / "hand"
    if not (folder / "reach.xml").is_file():
        raise AssetNotFoundError(f"gymnasium-robotics has no Shadow hand model at {folder}")
    return folder


CACHE_ENV_VAR = "COTOGRASP_CACHE"


def cache_root(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """Root folder of the processed-object cache (not created here).

    Resolution order: ``cache_dir`` if given; else the ``COTOGRASP_CACHE`` environment
    variable if set and non-empty; else the user cache directory of the platform
    (``platformdirs.user_cache_dir("cotograsp-gym")``, e.g. ``~/.cache/cotograsp-gym`` on
    Linux; ``~/.cache/cotograsp-gym`` if platformdirs is missing).
    """
    if cache_dir is not None:
        return Path(cache_dir).expanduser().resolve()
    override = os.environ.get(CACHE_ENV_VAR, "").strip()
    if override:
        return Path(override).expanduser().resolve()
    try:
        from platformdirs import user_cache_dir
    except ImportError:  # pragma: no cover - platformdirs is a dependency
        return (Path.home() / ".cache" / "cotograsp-gym").resolve()
    return Path(user_cache_dir("cotograsp-gym", appauthor=False)).resolve()
