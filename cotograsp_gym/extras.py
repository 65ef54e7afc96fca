"""Optional dependencies: which ``pip install 'cotograsp-gym[EXTRA]'`` brings which module.

The core install makes the env and scores grasps on the built-in objects; planners, RL,
reports, outside meshes and adapters come with extras (``pyproject.toml``). Code that needs
an optional module imports it through :func:`import_optional`, so that a missing one is an
error naming the extra to install, not a bare ``ModuleNotFoundError``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from cotograsp_gym.errors import CoToGraspError

# top-level module -> the extra of pyproject.toml that installs it
EXTRA_OF_MODULE = {
    "torch": "planners",
    "pytorch_kinematics": "planners",
    "stable_baselines3": "rl",
    "pandas": "report",
    "matplotlib": "report",
    "coacd": "meshes",
    "dm_env": "dm-env",
    "pybullet_data": "pybullet",
    "ray": "ray",
}


class MissingExtraError(CoToGraspError, ImportError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def missing_extra(error: ModuleNotFoundError, what: str) -> MissingExtraError | None:
    """The :class:`MissingExtraError` for ``error`` if an extra brings the missing module, else None.

    ``what`` says what needed it (e.g. "planner 'dfc'").
    """
    module = (error.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(module)
    if extra is None:
        return None
    return MissingExtraError(
        f"{what} needs {module!r}, which is not installed: pip install 'cotograsp-gym[{extra}]'"
    )


def import_optional(module: str, what: str) -> ModuleType:
    """``importlib.import_module(module)``, or a :class:`MissingExtraError` naming its extra."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as error:
        raised = missing_extra(error, what)
        if raised is None:
            raise
        raise raised from error
