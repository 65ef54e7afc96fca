"""cotograsp-gym: contact-topology-conditioned dexterous grasping in MuJoCo.

Importing this package has no side effects: public names are resolved lazily (PEP 562), so
``python -m cotograsp_gym.hands`` does not import its module twice, and torch is never
imported here (only :mod:`cotograsp_gym.kinematics` needs it).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "CoToGraspError": "cotograsp_gym.errors",
    "HandDataError": "cotograsp_gym.errors",
    "UnknownHandError": "cotograsp_gym.errors",
    "UnknownTopologyError": "cotograsp_gym.errors",
    "HandSpec": "cotograsp_gym.hands",
    "available_hands": "cotograsp_gym.hands",
    "load_hand": "cotograsp_gym.hands",
    "Handprint": "cotograsp_gym.handprint",
    "load_handprint": "cotograsp_gym.handprint",
    "Topology": "cotograsp_gym.taxonomy",
    "get_topology": "cotograsp_gym.taxonomy",
    "topologies": "cotograsp_gym.taxonomy",
    "topology_ids": "cotograsp_gym.taxonomy",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'cotograsp_gym' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
