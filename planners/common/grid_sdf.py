"""A voxel lookup of the observed points' nearest-point field, for many SDF queries per step.

:class:`~cotograsp_gym.planners.common.hand_geometry.PointCloudSDF` answers ``d(x) = (x - p) . n_p`` with
a k-d tree query per point (0.4-1.2 us on this project's CPU, near-surface to random
queries). The penetration term asks for B x S = 32 x 142 = 4544 sphere centres per
iteration: 32 % of an iteration's time in the optimiser, 8 % with this grid. Here the index of
the nearest observed point is precomputed for every cell of a grid around the object, by
an exact Euclidean distance transform of the occupied cells (``scipy.ndimage``, 3-15 ms per
observation on default-quick objects at 3 mm cells); a query is then a cell lookup and
the same plane distance to that point (so gradients are those of PointCloudSDF).

Measured against the exact mesh SDF on 2000 queries within ~1 cm of the surface
(default/bowl_01, can_01, mug_01, primitives/box_5cm, 2048 observed points): for most
queries the cell gives the tree's own nearest point (median difference 0); median error
below 0.04 mm (tree: below 0.011 mm), 95th percentile 1.0-4.2 mm against 0.5-3.3 mm for the
tree (the extra error is at edges, where the cell's nearest point can lie on the other
face). Good enough for the penetration term; the contact points (E_dis, E_fc) keep the
exact tree.
Queries outside the grid use the nearest boundary cell's point.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage

from cotograsp_gym.planners.common.hand_geometry import PointCloudSDF

CELL_M = 0.003  # ours: 3 mm cells (measurement in the module docstring; 2 mm: 3-6x slower build)
MARGIN_M = 0.04  # ours: grid reaches 4 cm past the points: a sphere farther out cannot touch


class GridPointCloudSDF:
    """Nearest-observed-point lookup on a voxel grid (see the module docstring).

    Args:
        sdf: the exact point-cloud SDF whose points and normals are looked up.
        cell_m: grid spacing.
        margin_m: how far the grid reaches beyond the points' bounding box.
    """

    def __init__(self, sdf: PointCloudSDF, cell_m: float = CELL_M, margin_m: float = MARGIN_M):
        self.points, self.normals = sdf.points, sdf.normals
        points = sdf.points.detach().cpu().double().numpy()
        origin = points.min(axis=0) - margin_m
        shape = np.ceil((points.max(axis=0) + margin_m - origin) / cell_m).astype(np.int64) + 1
        cells = np.clip(np.floor((points - origin) / cell_m).astype(np.int64), 0, shape - 1)
        empty = np.ones(shape, dtype=bool)
        label = np.full(shape, -1, dtype=np.int64)
        empty[cells[:, 0], cells[:, 1], cells[:, 2]] = False
        label[cells[:, 0], cells[:, 1], cells[:, 2]] = np.arange(len(points))
        nearest_cell = ndimage.distance_transform_edt(
            empty, return_distances=False, return_indices=True
        )
        nearest = label[nearest_cell[0], nearest_cell[1], nearest_cell[2]]
        device, dtype = sdf.points.device, sdf.points.dtype
        self.nearest_index = torch.as_tensor(nearest.reshape(-1), dtype=torch.long, device=device)
        self.origin = torch.as_tensor(origin, dtype=dtype, device=device)
        self.cell_m = float(cell_m)
        self.shape = torch.as_tensor(shape, dtype=torch.long, device=device)
        self.strides = torch.as_tensor(
            [shape[1] * shape[2], shape[2], 1], dtype=torch.long, device=device
        )

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 3) -> (...,) index of the (cell-wise) nearest observed point; no gradient."""
        cell = torch.floor((x.detach() - self.origin) / self.cell_m).long()
        cell = torch.minimum(cell.clamp_min(0), self.shape - 1)
        return self.nearest_index[(cell * self.strides).sum(dim=-1)]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 3) points -> (...,) signed distances (m)."""
        index = self.nearest(x).reshape(-1)
        nearest = torch.index_select(self.points, 0, index).reshape(x.shape)
        normal = torch.index_select(self.normals, 0, index).reshape(x.shape)
        return ((x - nearest) * normal).sum(dim=-1)
