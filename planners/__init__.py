"""Grasp planners and their registry.

``planners.make("template", hand="shadow")`` builds a planner; ``planners.available()``
lists the registered names. Entry points are import strings, loaded on first use, so that
importing ``planners`` imports no planner's dependencies (e.g. torch).
"""

from __future__ import annotations

import importlib
from typing import Any

from cotograsp_gym.errors import UnknownNameError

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
    return getattr(importlib.import_module(module), attribute)


def make(name: str, hand: str = "shadow", **kwargs: Any):
    """A planner instance for ``hand`` (keyword arguments go to its constructor)."""
    return planner_class(name)(hand, **kwargs)


register("random", "planners.random_planner:RandomPlanner")
register("template", "planners.template_planner:TemplatePlanner")
register("goag", "planners.goag.planner:GOAGPlanner")
register("dfc", "planners.dfc.planner:DFCPlanner")
register("cotograsp", "planners.cotograsp.planner:CoToGraspPlanner")
register("cotograsp-no-label-check", "planners.cotograsp.planner:CoToGraspNoLabelCheck")
register("cotograsp-no-fc", "planners.cotograsp.planner:CoToGraspNoFC")
register("cotograsp-no-check", "planners.cotograsp.planner:CoToGraspNoCheck")
register("cotograsp-no-verify", "planners.cotograsp.planner:CoToGraspNoVerify")
register("cotograsp-rl", "planners.rl.planner:RLPlanner")
register("dexonomy-style", "planners.dexonomy_style.planner:DexonomyStylePlanner")
