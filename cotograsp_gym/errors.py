"""Errors raised by cotograsp-gym.

Every lookup error names the bad value, lists the valid choices and, where one is close,
suggests it, so that a typo in a benchmark config is fixed from the message alone.
"""

from __future__ import annotations

import difflib
import os
import re
from collections.abc import Iterable


class CoToGraspError(Exception):
    """Base class of all cotograsp-gym errors."""


def _natural_key(text: str) -> list:
    """Sort key that orders m2 before m10."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


def _choices_message(kind: str, value: object, choices: Iterable[str]) -> str:
    valid = sorted((str(c) for c in choices), key=_natural_key)
    message = f"unknown {kind} {value!r}; valid choices: {', '.join(valid)}"
    close = difflib.get_close_matches(str(value), valid, n=1)
    if not close:  # "cann" against "primitives/can": compare the last path component too
        tails = {c.rsplit("/", 1)[-1]: c for c in valid}
        tail_match = difflib.get_close_matches(str(value).rsplit("/", 1)[-1], list(tails), n=1)
        close = [tails[tail_match[0]]] if tail_match else []
    if close:
        message += f" (did you mean {close[0]!r}?)"
    return message


class UnknownNameError(CoToGraspError, KeyError):
    """A name that is not among the registered ones.

    Subclasses KeyError so ``except KeyError`` keeps working, but prints its message
    plainly (KeyError's own ``str`` would quote it).
    """

    kind = "name"

    def __init__(self, value: object, choices: Iterable[str]):
        self.value = value
        self.choices = tuple(sorted((str(c) for c in choices), key=_natural_key))
        super().__init__(_choices_message(self.kind, value, self.choices))

    def __str__(self) -> str:
        return str(self.args[0])


class UnknownHandError(UnknownNameError):
    """A hand id that has no folder under ``hands/``."""

    kind = "hand"


class UnknownTopologyError(UnknownNameError):
    """A contact-topology id outside the taxonomy or outside one hand's library."""

    kind = "topology"


class TopologyNotInLibraryError(UnknownTopologyError):
    """A topology of the taxonomy that a hand's library (or an env's choice) lacks: the
    message says so and lists what is there, instead of suggesting a look-alike id."""

    def __init__(self, value: object, choices: Iterable[str], owner: str):
        super().__init__(value, choices)
        self.owner = owner
        self.args = (f"topology {value!r} is not in {owner}; it has: {', '.join(self.choices)}",)


class UnknownObjectError(UnknownNameError):
    """An object id or object-set name that is not registered."""

    kind = "object"


class UnknownFeixTypeError(UnknownNameError):
    """A Feix grasp type number outside 1..33."""

    kind = "Feix type"


class HandDataError(CoToGraspError):
    """A hand folder whose data contradicts itself or its MJCF."""


class InvalidMeshError(CoToGraspError, ValueError):
    """A mesh that cannot be used: the message names the file and the problem.

    Attributes:
        source: the file (or object) the mesh came from.
        problem: what is wrong, in words.
    """

    def __init__(self, source: str | os.PathLike, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")


class AssetNotFoundError(CoToGraspError, FileNotFoundError):
    """A packaged asset or an installed upstream model file is missing."""
