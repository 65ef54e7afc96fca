"""From a predicted D(R, O) to a grasp (DRO-Grasp, arXiv 2410.01702 Sec. III-C):

1. **multilateration**: every robot point's position from its predicted distances to the
   object points. DRO (``utils/multilateration.py``) solves the least-squares closed form over
   all N_O object points with equal weights. Ours solves the same linearised system
   (differences of ||x - p_j||^2 = d_j^2 about their weighted mean) with weights
   exp(-d_j / sigma) that favour the nearer, better predicted distances, then refines it by
   a few Gauss-Newton steps on sum_j w_j (||x - p_j|| - d_j)^2;
2. **link poses**: a rigid (Kabsch / SVD) fit of each body's canonical body-local points onto
   their multilaterated positions (DRO ``utils/se3_transform.py`` ``compute_link_pose``);
3. **IK**: palm pose and joints such that forward kinematics puts the robot points on the
   fitted links' points. DRO runs 64 iterations of a convex QP on the link origins' Jacobian
   (``utils/optimization.py``, cvxpy, step <= 0.5 rad); ours runs 64 Adam steps on the point
   residual for the whole batch at once (no QP solver, one autograd pass per step), plus two
   light terms of ours (a hand-object penetration term and a surface term that puts the
   points predicted near the object at their predicted distance from the observed surface),
   and clamps the joints to their limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cotograsp_gym.grasp import rotation_to_6d
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, rotation_from_6d_torch
from cotograsp_gym.planners.dro_style.robot_cloud import RobotCloud

WEIGHT_SCALE_M = 0.03  # ours: multilateration weights exp(-d / 3 cm) (README "Recovery")
GAUSS_NEWTON_STEPS = 3  # ours: refinement steps after the linear solve (README "Recovery")
RIDGE = 1e-9  # ours: regularises the 3 x 3 normal equations (m^2 scale ~1e-4)
IK_STEPS = 64  # DRO-Grasp utils/optimization.py optimization(n_iter=64)
# ours: Adam step sizes (palm translation m, 6D rotation, joints rad), README "Recovery"
IK_LR = (0.004, 0.02, 0.04)
# ours: weights of the penetration term (sum of sphere depths, m) and of the surface term
# (every robot point predicted within SURFACE_BAND_M of the object asked to sit at its
# predicted distance from the observed surface, m^2). Measured on default-quick / Shadow with
# two development checkpoints (README "Recovery"): (0, 0) SR 11.3 / 9.5 %, (20, 0.2)
# 17.9 / 11.9 %, (5, 0.05) 13.7 %, (20, 0) 7.7 %, (50, 1.0) 6.5 %
PENETRATION_WEIGHT = 0.2
SURFACE_WEIGHT = 20.0
SURFACE_BAND_M = 0.02  # ours (README "Recovery")
PENETRATION_MARGIN_M = 0.0  # ours: sphere depth the penetration term tolerates (README "Recovery")
CONTACT_BAND_M = 0.005  # ours: a robot point this close to the observed surface counts as touching


def multilaterate(distances_m: torch.Tensor, object_pc: torch.Tensor, scale_m: float = WEIGHT_SCALE_M,
                  steps: int = GAUSS_NEWTON_STEPS) -> torch.Tensor:
    """Robot point positions from their distances to the object points.

    Args:
        distances_m: (B, N_R, N_O) predicted distances.
        object_pc: (B, N_O, 3) object points.

    Returns:
        (B, N_R, 3) positions in the object frame.
    """
    d = distances_m.clamp_min(0.0)
    w = torch.exp(-(d - d.min(dim=-1, keepdim=True).values) / scale_m)
    w = w / w.sum(dim=-1, keepdim=True)  # (B, R, O)
    p = object_pc[:, None, :, :]  # (B, 1, O, 3)
    p_mean = (w[..., None] * p).sum(dim=2, keepdim=True)  # (B, R, 1, 3)
    sq = (object_pc**2).sum(-1)[:, None, :]  # (B, 1, O)
    rhs = d**2 - sq
    rhs = rhs - (w * rhs).sum(dim=-1, keepdim=True)
    a = -2.0 * (p - p_mean)  # (B, R, O, 3)
    aw = a * w[..., None]
    normal = aw.transpose(-1, -2) @ a + RIDGE * torch.eye(3, dtype=a.dtype)
    x = torch.linalg.solve(normal, (aw.transpose(-1, -2) @ rhs[..., None]))[..., 0]  # (B, R, 3)
    for _ in range(int(steps)):
        diff = x[:, :, None, :] - p  # (B, R, O, 3)
        norm = diff.norm(dim=-1).clamp_min(1e-6)
        residual = norm - d
        jac = diff / norm[..., None]
        jw = jac * w[..., None]
        h = jw.transpose(-1, -2) @ jac + RIDGE * torch.eye(3, dtype=a.dtype)
        g = (jw * residual[..., None]).sum(dim=2)
        x = x - torch.linalg.solve(h, g[..., None])[..., 0]
    return x


def kabsch(source: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rigid fit target ~ R source + t.

    Args:
        source: (n, 3) or (B, n, 3) points.
        target: (B, n, 3) points.

    Returns:
        R (B, 3, 3), t (B, 3).
    """
    source = source.expand_as(target)
    sc, tc = source.mean(dim=1, keepdim=True), target.mean(dim=1, keepdim=True)
    h = (source - sc).transpose(1, 2) @ (target - tc)
    u, _, vt = torch.linalg.svd(h)
    sign = torch.sign(torch.linalg.det(vt.transpose(1, 2) @ u.transpose(1, 2)))
    fix = torch.ones(len(target), 3, dtype=target.dtype)
    fix[:, 2] = sign
    rotation = vt.transpose(1, 2) @ torch.diag_embed(fix) @ u.transpose(1, 2)
    return rotation, tc[:, 0] - (rotation @ sc[:, 0, :, None])[..., 0]


def rigidify(cloud: RobotCloud, points: torch.Tensor) -> torch.Tensor:
    """(B, N_R, 3) multilaterated points -> the same points after a Kabsch fit of each body
    with >= 3 points (its canonical body-local points moved by the fitted pose); points of
    smaller bodies are kept as they are."""
    out = points.clone()
    for _, rows in cloud.body_groups:
        r, t = kabsch(cloud.points_body_m[rows], points[:, rows])
        out[:, rows] = cloud.points_body_m[rows] @ r.transpose(1, 2) + t[:, None, :]
    return out


@dataclass(frozen=True)
class Recovered:
    """Grasps fitted to predicted robot clouds.

    Attributes:
        rotation: (B, 3, 3) palm orientations (object frame).
        translation_m: (B, 3) palm positions.
        joint_angles_rad: (B, J), within the joint limits.
        residual_m: (B,) RMS distance of FK's robot points to the fitted points.
        penetration_m: (B,) sum of sphere depths inside the object (0 without an SDF).
        contact_share: (B,) share of robot points within CONTACT_BAND_M of the observed
            surface (0 without an SDF).
    """

    rotation: torch.Tensor
    translation_m: torch.Tensor
    joint_angles_rad: torch.Tensor
    residual_m: torch.Tensor
    penetration_m: torch.Tensor
    contact_share: torch.Tensor


def fit_grasps(cloud: RobotCloud, targets: torch.Tensor, initial_joints: torch.Tensor, steps: int = IK_STEPS,
               lr: tuple[float, float, float] = IK_LR, spheres: HandSpheres | None = None, sdf=None,
               penetration_weight: float = PENETRATION_WEIGHT, surface_m: torch.Tensor | None = None,
               surface_weight: float = SURFACE_WEIGHT, surface_band_m: float = SURFACE_BAND_M,
               touch: bool = False, penetration_margin_m: float = PENETRATION_MARGIN_M) -> Recovered:
    """IK: palm pose + joints whose robot points match ``targets``.

    Args:
        cloud: the robot cloud.
        targets: (B, N_R, 3) fitted robot points (object frame).
        initial_joints: (B, J) starting joints; the palm pose starts at the Kabsch fit of the
            whole cloud at these joints.
        spheres, sdf: hand spheres and object SDF for the penetration term (both or neither).
        surface_m: (B, N_R) predicted distance of every robot point to the object (the row
            minimum of D), for the surface term (needs ``sdf``).
        surface_band_m: points predicted closer than this enter the surface term.
        touch: the surface term pulls those points onto the surface (distance 0) instead of
            to their predicted distance.
        penetration_margin_m: sphere depth below which the penetration term is 0.
    """
    hand = cloud.hand
    lower = torch.as_tensor(hand.joint_lower_rad, dtype=torch.float32)
    upper = torch.as_tensor(hand.joint_upper_rad, dtype=torch.float32)
    q = initial_joints.clone().float()
    with torch.no_grad():
        r0, t0 = kabsch(cloud.palm_frame(q), targets)
    sixd = torch.as_tensor(rotation_to_6d(r0.double().numpy()), dtype=torch.float32).requires_grad_(True)
    t = t0.clone().requires_grad_(True)
    q.requires_grad_(True)
    optimiser = torch.optim.Adam([{"params": [t], "lr": lr[0]}, {"params": [sixd], "lr": lr[1]}, {"params": [q], "lr": lr[2]}])
    use_penetration = spheres is not None and sdf is not None and penetration_weight > 0.0
    use_surface = surface_m is not None and sdf is not None and surface_weight > 0.0
    if use_surface:
        near = (surface_m < surface_band_m).float()
        near = near / near.sum(dim=1, keepdim=True).clamp_min(1.0)
        wanted = torch.zeros_like(surface_m) if touch else surface_m
    for _ in range(int(steps)):
        optimiser.zero_grad()
        rotation = rotation_from_6d_torch(sixd)
        posed = cloud.posed(q, rotation, t)
        loss = ((posed - targets) ** 2).sum(-1).mean(-1)
        if use_penetration:
            centres = spheres.posed(q) @ rotation.transpose(1, 2) + t[:, None, :]
            depth = torch.relu(spheres.radii - penetration_margin_m - sdf(centres))
            loss = loss + penetration_weight * depth.sum(dim=1)
        if use_surface:
            loss = loss + surface_weight * (near * (sdf(posed) - wanted) ** 2).sum(dim=1)
        loss.sum().backward()
        optimiser.step()
        with torch.no_grad():
            q.copy_(torch.minimum(torch.maximum(q, lower), upper))
    with torch.no_grad():
        rotation = rotation_from_6d_torch(sixd)
        posed = cloud.posed(q, rotation, t)
        residual = ((posed - targets) ** 2).sum(-1).mean(-1).sqrt()
        if spheres is not None and sdf is not None:
            centres = spheres.posed(q) @ rotation.transpose(1, 2) + t[:, None, :]
            penetration = spheres.object_penetration(centres, sdf)
            contact = (sdf(posed).abs() < CONTACT_BAND_M).float().mean(dim=1)
        else:
            penetration = contact = torch.zeros(len(q))
    return Recovered(rotation.detach(), t.detach(), q.detach(), residual, penetration, contact)
