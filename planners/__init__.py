"""Grasp planners and their registry.

``planners.make("template", hand="shadow")`` builds a planner; ``planners.available()``
lists the registered names. Entry points are import strings, loaded on first use, so that
importing ``cotograsp_gym.planners`` imports no planner's dependencies (e.g. torch); a planner
whose extra is not installed says which one to install.
"""

from __future__ import annotations

import importlib
from typing import Any

from cotograsp_gym.errors import UnknownNameError
from cotograsp_gym.extras import missing_extra

_REGISTRY: dict[str, str] = {}


class UnknownPlannerError(UnknownNameError):
    """A planner name that is not registered."""

    kind = "planner"


def register(name: str, entry_point: str) -> None:
    """Register a planner class under ``name`` ("module.path:ClassName")."""
    if name in _REGISTRY and _REGISTRY[name] != entry_point:
        raise ValueError(f"planner {name!r} is already registered as {_REGISTRY[name]}")
    _REGISTRY[name] = entry_point


def available() -> tuple[str, ...]:
    """Registered planner names, sorted."""
    return tuple(sorted(_REGISTRY))


def planner_class(name: str) -> type:
    if name not in _REGISTRY:
        raise UnknownPlannerError(name, _REGISTRY)
    module, _, attribute = _REGISTRY[name].partition(":")
    try:
        loaded = importlib.import_module(module)
    except ModuleNotFoundError as error:
        raised = missing_extra(error, f"planner {name!r}")
        if raised is None:
            raise
        raise raised from error
    return getattr(loaded, attribute)


def make(name: str, hand: str = "shadow", **kwargs: Any):
    """A planner instance for ``hand`` (keyword arguments go to its constructor)."""
    return planner_class(name)(hand, **kwargs)


register("random", "cotograsp_gym.planners.random_planner:RandomPlanner")
register("template", "cotograsp_gym.planners.template_planner:TemplatePlanner")
register("goag", "cotograsp_gym.planners.goag.planner:GOAGPlanner")
register("dfc", "cotograsp_gym.planners.dfc.planner:DFCPlanner")
register("cotograsp", "cotograsp_gym.planners.cotograsp.planner:CoToGraspPlanner")
register("cotograsp-no-label-check", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoLabelCheck")
register("cotograsp-no-fc", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoFC")
register("cotograsp-no-check", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoCheck")
register("cotograsp-no-verify", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoVerify")
register("cotograsp-rl", "cotograsp_gym.planners.rl.planner:RLPlanner")
register("dexonomy-style", "cotograsp_gym.planners.dexonomy_style.planner:DexonomyStylePlanner")
