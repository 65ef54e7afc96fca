"""Grasp planners and their registry, with planners from outside this package.

``planners.make("template", hand="shadow")`` builds a planner; ``planners.available()``
lists the names it knows. A planner is named in one of three ways (docs/write_a_planner.md):

- a **built-in** name ("random", "template", "cotograsp", ...), registered below;
- an **installed** name: an entry point of the group ``cotograsp_gym.planners`` declared
  by any installed distribution, e.g. in its ``pyproject.toml``::

      [project.entry-points."cotograsp_gym.planners"]
      my-planner = "my_planner.planner:ShortestExtentPlanner"

- a **class spec** ``package.module:Class`` for a planner class that is importable (from
  ``sys.path``) but not installed as a distribution.

Everything is loaded on first use: importing ``cotograsp_gym.planners`` imports no planner's
dependencies (e.g. torch) and reads no entry points; the entry points are read on the first
:func:`available` / :func:`planner_class` / :func:`make` (and again after :func:`refresh`).
A planner whose extra is not installed says which one to install; a third-party planner that
fails to import names its distribution and its entry point.
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from typing import Any

from cotograsp_gym.errors import CoToGraspError, UnknownNameError
from cotograsp_gym.extras import missing_extra

ENTRY_POINT_GROUP = "cotograsp_gym.planners"
# A class spec "package.module:Class" (dotted identifiers on both sides of one colon).
_IDENTIFIER = r"[A-Za-z_][A-Za-z0-9_]*"
CLASS_SPEC = re.compile(rf"^{_IDENTIFIER}(\.{_IDENTIFIER})*:{_IDENTIFIER}(\.{_IDENTIFIER})*$")
# An installed planner's name: it becomes part of every episode key ("planner|hand|..."),
# an item of the comma list of --planners and a file name of the report, so no "|", ",",
# ":" (that would read as a class spec), "/" or spaces.
PLANNER_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")
FORMS = (
    "the forms are NAME (a built-in or installed planner) or package.module:Class (a "
    "Planner subclass importable from sys.path)"
)

_REGISTRY: dict[str, str] = {}  # built-in (and register()ed) name -> "module.path:ClassName"
_INSTALLED: dict[str, PlannerSource] | None = None  # entry points, read on first use


class UnknownPlannerError(UnknownNameError):
    """A planner name that is neither registered, installed nor a class spec."""

    kind = "planner"

    def __init__(self, value: object, choices):
        super().__init__(value, choices)
        self.args = (f"{self.args[0]}; or a planner class as 'package.module:Class'",)


class PlannerSpecError(CoToGraspError, ValueError):
    """A ``--planners`` item that is neither a planner name nor a ``package.module:Class`` spec."""


class PlannerLoadError(CoToGraspError, ImportError):
    """A planner that is named correctly but cannot be loaded (its module fails to import,
    lacks the class, or the object is not a :class:`~cotograsp_gym.planners.base.Planner`).
    For an installed planner the message names the distribution and the entry point."""


class PlannerEntryPointError(CoToGraspError):
    """An installed entry point of group ``cotograsp_gym.planners`` that cannot be accepted:
    it takes a built-in name, two distributions declare the same name, or the name is not
    usable as a planner name."""


@dataclass(frozen=True)
class PlannerSource:
    """Where a planner comes from (what the run manifest records per planner).

    Attributes:
        name: the planner's name as records carry it.
        kind: "built-in", "entry point" or "class spec".
        target: "module.path:ClassName".
        distribution: for an entry point, the distribution that declares it.
        version: that distribution's version.
    """

    name: str
    kind: str
    target: str
    distribution: str | None = None
    version: str | None = None

    def describe(self) -> str:
        """The source in words, for error messages: for an installed planner, its entry point
        and the distribution that declares it."""
        if self.kind == "entry point":
            return (
                f"entry point '{self.name} = {self.target}' of group {ENTRY_POINT_GROUP} in the "
                f"distribution '{self.distribution}' {self.version}"
            )
        if self.kind == "class spec":
            return "a class spec, not installed"
        return f"built-in, {self.target}"

    def to_json_dict(self) -> dict[str, str | None]:
        return {
            "kind": self.kind,
            "target": self.target,
            "distribution": self.distribution,
            "version": self.version,
        }


def register(name: str, entry_point: str) -> None:
    """Register a planner class under ``name`` ("module.path:ClassName") in this process.

    Raises:
        ValueError: when ``name`` is already registered as another class.
        PlannerEntryPointError: when an installed distribution already declares ``name``.
    """
    if name in _REGISTRY and _REGISTRY[name] != entry_point:
        raise ValueError(f"planner {name!r} is already registered as {_REGISTRY[name]}")
    if _INSTALLED is not None and name in _INSTALLED:
        raise PlannerEntryPointError(
            f"cannot register planner {name!r}: the {_INSTALLED[name].describe()} has that name"
        )
    _REGISTRY[name] = entry_point


def refresh() -> None:
    """Forget the installed planners read so far; the next call reads the entry points again
    (after installing a planner package into a running interpreter)."""
    global _INSTALLED
    _INSTALLED = None


def _installed() -> dict[str, PlannerSource]:
    """The installed planners (entry points of :data:`ENTRY_POINT_GROUP`), read once.

    Raises:
        PlannerEntryPointError: for an entry point with a built-in name, a name that two
            distributions declare, or a name that is not a usable planner name.
    """
    global _INSTALLED
    if _INSTALLED is not None:
        return _INSTALLED
    from importlib.metadata import entry_points

    sources = []
    for point in entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(point, "dist", None)
        sources.append(PlannerSource(
            name=point.name,
            kind="entry point",
            target=point.value,
            distribution=dist.metadata["Name"] if dist is not None else "(unknown distribution)",
            version=dist.version if dist is not None else "(unknown version)",
        ))
    found: dict[str, PlannerSource] = {}
    # sorted: the same messages whatever order sys.path lists the distributions in
    for source in sorted(sources, key=lambda s: (s.name, s.distribution, s.target)):
        if source.name in _REGISTRY:
            raise PlannerEntryPointError(
                f"the {source.describe()} takes the built-in planner name {source.name!r} "
                f"(built-in: {_REGISTRY[source.name]}); rename the entry point in that "
                "distribution's pyproject.toml, or uninstall it"
            )
        if not PLANNER_NAME.match(source.name):
            raise PlannerEntryPointError(
                f"the {source.describe()} has an unusable planner name {source.name!r}: a name "
                "starts with a letter or digit and has only letters, digits and . _ + - "
                "(it becomes part of episode keys and file names); rename the entry point"
            )
        if source.name in found and found[source.name] != source:
            raise PlannerEntryPointError(
                f"two installed entry points take the planner name {source.name!r}: the "
                f"{found[source.name].describe()} and the {source.describe()}; uninstall or "
                "rename one"
            )
        found[source.name] = source
    _INSTALLED = found
    return found


def available(installed: bool = True) -> tuple[str, ...]:
    """Planner names, sorted: the built-in ones and, with ``installed``, every installed
    distribution's (entry points of the group ``cotograsp_gym.planners``).

    Class specs (``package.module:Class``) are accepted by :func:`make` but not listed.
    """
    names = set(_REGISTRY)
    if installed:
        names |= set(_installed())
    return tuple(sorted(names))


def planner_source(name: str) -> PlannerSource:
    """Where the planner ``name`` comes from (nothing is imported).

    Raises:
        UnknownPlannerError: for a name that is not built-in, installed or a class spec,
            listing the valid names.
        PlannerSpecError: for an item with a colon that is not ``package.module:Class``.
    """
    if not isinstance(name, str):
        raise PlannerSpecError(f"planner {name!r} is not a string; {FORMS}")
    installed = _installed()  # first: a conflicting installation is an error for every name
    if name in _REGISTRY:
        return PlannerSource(name, "built-in", _REGISTRY[name])
    if name in installed:
        return installed[name]
    if ":" in name:
        if not CLASS_SPEC.match(name):
            raise PlannerSpecError(f"planner {name!r} is not a valid planner spec; {FORMS}")
        return PlannerSource(name, "class spec", name)
    raise UnknownPlannerError(name, available())


def _load(source: PlannerSource) -> type:
    """The planner class of ``source``, imported now.

    Raises:
        MissingExtraError: a built-in planner whose extra is not installed.
        PlannerLoadError: anything else that keeps the class from loading; the message
            names the planner and its source (an installed one's distribution and entry point).
    """
    label = f"planner {source.name!r} ({source.describe()})"
    if not CLASS_SPEC.match(source.target):
        raise PlannerLoadError(f"{label}: {source.target!r} is not of the form package.module:Class")
    module_name, _, attribute = source.target.partition(":")
    try:
        loaded: Any = importlib.import_module(module_name)
    except Exception as error:  # any failure of a planner's import is reported as its own
        if source.kind == "built-in" and isinstance(error, ModuleNotFoundError):
            raised = missing_extra(error, f"planner {source.name!r}")
            if raised is None:
                raise
            raise raised from error
        hint = ""
        if isinstance(error, ModuleNotFoundError):
            extra = missing_extra(error, f"planner {source.name!r}")
            if extra is not None:
                hint = f"; {extra}"
            elif source.kind == "class spec" and error.name == module_name.split(".")[0]:
                hint = "; the module must be importable: installed, or its folder on sys.path"
        raise PlannerLoadError(
            f"{label}: importing module {module_name!r} failed: {type(error).__name__}: "
            f"{error}{hint}"
        ) from error
    try:
        for part in attribute.split("."):
            loaded = getattr(loaded, part)
    except AttributeError:
        raise PlannerLoadError(f"{label}: module {module_name!r} has no attribute {attribute!r}") from None
    from cotograsp_gym.planners.base import Planner

    if not (isinstance(loaded, type) and issubclass(loaded, Planner)):
        raise PlannerLoadError(
            f"{label}: {source.target} is {loaded!r}, not a subclass of "
            "cotograsp_gym.planners.base.Planner"
        )
    return loaded


def planner_class(name: str) -> type:
    """The planner class named ``name`` (built-in, installed, or ``package.module:Class``)."""
    return _load(planner_source(name))


def make(name: str, hand: str = "shadow", **kwargs: Any):
    """A planner instance for ``hand`` (keyword arguments go to its constructor)."""
    return planner_class(name)(hand, **kwargs)


register("random", "cotograsp_gym.planners.random_planner.planner:RandomPlanner")
register("template", "cotograsp_gym.planners.template_planner.planner:TemplatePlanner")
register("goag", "cotograsp_gym.planners.goag.planner:GOAGPlanner")
register("dfc", "cotograsp_gym.planners.dfc.planner:DFCPlanner")
register("cotograsp", "cotograsp_gym.planners.cotograsp.planner:CoToGraspPlanner")
register("cotograsp-no-label-check", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoLabelCheck")
register("cotograsp-no-fc", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoFC")
register("cotograsp-no-check", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoCheck")
register("cotograsp-no-verify", "cotograsp_gym.planners.cotograsp.planner:CoToGraspNoVerify")
register("cotograsp-rl", "cotograsp_gym.planners.rl.final_planner:CoToGraspFinalRLPlanner")
register("cotograsp-rl-step", "cotograsp_gym.planners.rl.planner:RLPlanner")
register("dexonomy-style", "cotograsp_gym.planners.dexonomy_style.planner:DexonomyStylePlanner")
register("gendexgrasp-style", "cotograsp_gym.planners.gendexgrasp_style.planner:GenDexGraspStylePlanner")
register("dro-style", "cotograsp_gym.planners.dro_style.planner:DROStylePlanner")
