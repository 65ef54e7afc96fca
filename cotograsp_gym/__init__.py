"""cotograsp-gym: contact-topology-conditioned dexterous grasping in MuJoCo.

Importing this package registers ``CoToGrasp-v1`` (and the older ``CoToGrasp-v0``) with
Gymnasium (names and entry-point strings; nothing else is loaded) and has no other side effect: public names resolve lazily
(PEP 562), so importing the package loads none of its modules and never torch (only
:mod:`cotograsp_gym.hands.kinematics` needs it). The command line is ``python -m cotograsp_gym``
(:mod:`cotograsp_gym.__main__`).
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
    "HandSpec": "cotograsp_gym.hands.spec",
    "available_hands": "cotograsp_gym.hands.spec",
    "load_hand": "cotograsp_gym.hands.spec",
    "Handprint": "cotograsp_gym.hands.handprint",
    "load_handprint": "cotograsp_gym.hands.handprint",
    "Topology": "cotograsp_gym.taxonomy",
    "Grasp": "cotograsp_gym.grasp",
    "GraspBatch": "cotograsp_gym.grasp",
    "GraspCodec": "cotograsp_gym.grasp",
    "CoToGraspEnv": "cotograsp_gym.envs.cotograsp_env",
    "ObjectSpec": "cotograsp_gym.objects.spec",
    "get_object": "cotograsp_gym.objects.sets",
    "classify": "cotograsp_gym.topology",
    "get_topology": "cotograsp_gym.taxonomy",
    "topologies": "cotograsp_gym.taxonomy",
    "topology_ids": "cotograsp_gym.taxonomy",
    "score": "cotograsp_gym.grasp_files.scoring",
}

__all__ = sorted(_EXPORTS)


def _register_envs() -> None:
    """Register ``CoToGrasp-v1`` and ``CoToGrasp-v0`` with Gymnasium (entry-point strings:
    nothing is loaded)."""
    from gymnasium.envs.registration import register, registry

    if "CoToGrasp-v1" not in registry:
        register(id="CoToGrasp-v1", entry_point="cotograsp_gym.envs.cotograsp_env:CoToGraspEnv")
    if "CoToGrasp-v0" not in registry:  # v0's scores: every protocol squeezed "uniform"
        register(
            id="CoToGrasp-v0", entry_point="cotograsp_gym.envs.cotograsp_env:CoToGraspEnv",
            kwargs={"squeeze": "uniform"},
        )


_register_envs()


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'cotograsp_gym' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
