"""Where the table is, for planners that use it: which posed hands go into the table.

The env tells a planner about the table when it is made with ``observe_table=True``
(protocol ``lift``): ``obs["table_plane"]`` = (up_x, up_y, up_z, height_m), the plane
``up . x = height_m`` in the object frame (:mod:`cotograsp_gym.sim.table`). A planner that
uses it ranks or drops hand poses whose collision spheres reach below the plane.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

# ours: a sphere may reach 2 mm below the plane before the pose counts as in the table;
# within the lift protocol's 5 mm limit, leaving room for the sphere model's error
TABLE_TOLERANCE_M = 0.002


def table_plane(obs: Mapping[str, Any]) -> np.ndarray | None:
    """(4,) the observation's table plane, or None where the env does not show one."""
    plane = obs.get("table_plane")
    return None if plane is None else np.asarray(plane, dtype=np.float64)


def into_table(
    centres_m: torch.Tensor, radii_m: torch.Tensor, plane: np.ndarray | None, tolerance_m: float = TABLE_TOLERANCE_M
) -> torch.Tensor:
    """(B,) whether any sphere of each posed hand reaches below the table by more than
    ``tolerance_m`` (all False without a table).

    Args:
        centres_m: (B, S, 3) sphere centres, object frame.
        radii_m: (S,) sphere radii.
        plane: (4,) the table plane (:func:`table_plane`) or None.
        tolerance_m: how far below the plane a sphere may reach.
    """
    if plane is None:
        return torch.zeros(centres_m.shape[0], dtype=torch.bool)
    up = torch.as_tensor(plane[:3], dtype=centres_m.dtype)
    clearance = centres_m @ up - float(plane[3]) - radii_m  # (B, S) lowest point of each sphere
    return (clearance < -tolerance_m).any(dim=1)
