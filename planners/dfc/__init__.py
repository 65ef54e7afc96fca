"""The ``dfc`` planner: DexGraspNet / DFC-style differentiable force closure (see README.md)."""

from planners.dfc.energy import EnergyTerms, EnergyWeights, GraspEnergy
from planners.dfc.initialization import InitConfig
from planners.dfc.optimizer import AnnealingConfig
from planners.dfc.planner import DFCPlanner

__all__ = [
    "AnnealingConfig",
    "DFCPlanner",
    "EnergyTerms",
    "EnergyWeights",
    "GraspEnergy",
    "InitConfig",
]
