"""GenDexGrasp's object-centric contact map: a value in [0, 1] per object point from the posed
hand's surface (docs/sources.md#gendexgrasp-contact-map).

For object point o with outward unit normal n_o and hand surface points h:

    A(o, h) = ||h - o|| exp(gamma (1 - cos)),  cos = (h - o) . n_o / (||h - o|| + 1e-5)
    D(o)    = sqrt(min_h A(o, h))
    c(o)    = 1 - 2 (sigmoid(k D(o)) - 0.5)

with gamma = 2 and k = 10 (GenDexGrasp ``utils_model/CMapAdam.py``,
``compute_energy_align_dist``): c = 1 at contact, 0.70 at A = 4 mm, 0.54 at 1 cm, 0.19 at
5 cm. The same function makes the training targets (from a dataset grasp) and the fitting
energy's current map (from the particle being optimised), so the two are comparable.

The map lives on the object and knows nothing of the hand but its surface points: a
Shadow grasp and an Allegro grasp of the same object give maps of the same kind, which
is why one model serves both hands.

Cost: the (B, N, M) aligned distances are computed without gradient to find each object
point's aligned-nearest hand point (:func:`aligned_nearest`, as argmin of
log d - gamma cos, the same order as A, in chunks of a few particles that stay in cache:
1.8x faster than the pipeline's dense :func:`aligned_distance`); the gradient then flows
through the (B, N) chosen pairs only (the min's gradient is exactly that pair's), which
keeps autograd's memory at (B, N) instead of (B, N, M). The fitting may keep the chosen
pairs for a few steps (:func:`object_contact_map` takes them as ``nearest``).
"""

from __future__ import annotations

import torch

from cotograsp_gym.planners.pipeline.aligned import GAMMA

# GenDexGrasp CMapAdam.compute_energy_align_dist: 1 - 2 (sigmoid(10 * sqrt(min A)) - 0.5)
SIGMOID_SCALE = 10.0
ALIGN_GAMMA = GAMMA  # GenDexGrasp CMapAdam: exp(2 * (1 - align)); the pipeline's gamma is the same 2
# ours: 8 particles x 512 x 512 per no-grad chunk (8 MB): 195 ms for 64 particles against 345 ms
# for one dense pass (measured on this project's CPU, one thread)
ROW_CHUNK_ELEMENTS = 2_100_000


def contact_value(aligned_min_m: torch.Tensor, scale: float = SIGMOID_SCALE) -> torch.Tensor:
    """(...,) smallest aligned distances (m) -> (...,) contact values in [0, 1]."""
    distance = torch.sqrt(aligned_min_m.clamp_min(0.0) + 1e-12)
    return 1.0 - 2.0 * (torch.sigmoid(scale * distance) - 0.5)


@torch.no_grad()
def aligned_nearest(object_points: torch.Tensor, object_normals: torch.Tensor, hand_points: torch.Tensor,
                    gamma: float = ALIGN_GAMMA) -> torch.Tensor:
    """For every object point, the index of its aligned-nearest hand point.

    Args:
        object_points, object_normals: (N, 3) shared by the batch, or (B, N, 3).
        hand_points: (B, M, 3) posed hand surface points (object frame).

    Returns:
        (B, N) long indices into M.
    """
    batch, m = hand_points.shape[0], hand_points.shape[1]
    hand_points = hand_points.detach()
    shared = object_points.ndim == 2
    n = object_points.shape[-2]
    out = torch.empty(batch, n, dtype=torch.long, device=hand_points.device)
    rows = max(1, ROW_CHUNK_ELEMENTS // max(1, n * m))
    for start in range(0, batch, rows):
        part = slice(start, min(batch, start + rows))
        h = hand_points[part]  # (b, M, 3)
        o = object_points if shared else object_points[part]
        nx = object_normals if shared else object_normals[part]
        o_t, n_t = o.transpose(-1, -2), nx.transpose(-1, -2)  # (3, N) or (b, 3, N)
        squared = (h * h).sum(-1)[:, :, None] + (o * o).sum(-1)[..., None, :] - 2.0 * torch.matmul(h, o_t)
        distance = squared.clamp_min_(1e-12).sqrt_()  # (b, M, N)
        along = torch.matmul(h, n_t).sub_((o * nx).sum(-1)[..., None, :])  # (h - o) . n_o
        score = along.div_(distance + 1e-5).mul_(-gamma).add_(distance.log_())  # log A - gamma
        out[part] = score.argmin(dim=1)
    return out


def object_contact_map(object_points: torch.Tensor, object_normals: torch.Tensor, hand_points: torch.Tensor,
                       gamma: float = ALIGN_GAMMA, scale: float = SIGMOID_SCALE,
                       nearest: torch.Tensor | None = None) -> torch.Tensor:
    """The contact map of posed hands on an object (differentiable in ``hand_points``).

    Args:
        object_points, object_normals: (B, N, 3) or (N, 3) object points and outward unit
            normals (object frame, m).
        hand_points: (B, M, 3) hand surface points (object frame, m).
        nearest: (B, N) aligned-nearest hand point per object point; None finds them now
            (:func:`aligned_nearest`), exact.

    Returns:
        (B, N) contact values in [0, 1].
    """
    batch = hand_points.shape[0]
    points = object_points.expand(batch, -1, -1) if object_points.ndim == 2 else object_points
    normals = object_normals.expand(batch, -1, -1) if object_normals.ndim == 2 else object_normals
    index = aligned_nearest(object_points, object_normals, hand_points, gamma) if nearest is None else nearest
    chosen = torch.gather(hand_points, 1, index[..., None].expand(-1, -1, 3))  # (B, N, 3)
    offset = chosen - points
    distance = torch.sqrt((offset * offset).sum(dim=-1) + 1e-12)  # cheaper backward than norm()
    cos = (offset * normals).sum(dim=-1) / (distance + 1e-5)
    return contact_value(distance * torch.exp(gamma * (1.0 - cos)), scale)
