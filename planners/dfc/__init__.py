"""The ``dfc`` planner: DexGraspNet / DFC-style differentiable force closure (see README.md)."""

from cotograsp_gym.planners.dfc.energy import EnergyTerms, EnergyWeights, GraspEnergy
from cotograsp_gym.planners.dfc.initialization import InitConfig
from cotograsp_gym.planners.dfc.optimizer import AnnealingConfig
from cotograsp_gym.planners.dfc.planner import DFCPlanner

__all__ = [
    "AnnealingConfig",
    "DFCPlanner",
    "EnergyTerms",
    "EnergyWeights",
    "GraspEnergy",
    "InitConfig",
]
