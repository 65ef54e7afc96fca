"""A small batched contact-force QP in torch (Dexonomy's wrench-error check and squeeze forces).

Dexonomy (docs/sources.md#dexonomy-pipeline, docs/sources.md#squeeze-rules-field) solves, per grasp, for
contact forces inside linearised friction cones that balance a zero external wrench, and
keeps grasps whose wrench error is small; the same forces drive its squeeze. Here, for B
grasps of C contacts each (padded, with a mask):

    min_lambda  || G lambda ||^2 + reg ||lambda||^2    s.t. lambda >= 0, sum(lambda) = 1

G (B, 6, C E) stacks the primitive wrenches of each contact's E pyramid edges
e = n + mu (cos th t1 + sin th t2) (unit normal component), with torques about the contacts'
centroid divided by their largest distance from it. sum(lambda) = 1 fixes the total normal
force to 1 (the scale of a zero-wrench problem is free; Dexonomy bounds it by per-contact
pressure <= 1 and a total >= 0.1). The residual ||G lambda|| is the wrench error per unit
total normal force. Solved by accelerated projected gradient (FISTA) with the simplex
projection, for a fixed number of steps (an upper bound on the optimum, see ``ITERATIONS``);
masked contacts get no force.
"""

from __future__ import annotations

import torch

N_EDGES = 4  # Dexonomy's QP uses a pyramidal cone (docs/sources.md#dexonomy-pipeline: "pyramidal cone")
# ours: a fixed budget, not convergence. Every iterate is feasible, so the residual after 60
# steps is an upper bound on the optimum (filters err on the side of rejecting). Measured on
# 500 init candidates (default/mug_01, 2026-12-16): 95th-percentile excess over a 1000-step
# solve 0.074 Shadow / 0.057 Allegro (median residuals 0.25 / 4e-5); 200 steps: 0.017 / 0.014
# at 3.3x the time.
ITERATIONS = 60
REGULARISATION = 1e-4  # ours: spreads force over equivalent contacts; 1e-4 << a 0.01 residual^2


def tangents(normals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., 3) unit normals -> two (..., 3) unit tangents."""
    helper = torch.zeros_like(normals)
    use_y = normals[..., 0].abs() > 0.9
    helper[..., 0] = (~use_y).to(normals.dtype)
    helper[..., 1] = use_y.to(normals.dtype)
    t1 = torch.linalg.cross(normals, helper)
    t1 = t1 / t1.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return t1, torch.linalg.cross(normals, t1)


def edge_forces(inward_normals: torch.Tensor, mu: float, n_edges: int = N_EDGES) -> torch.Tensor:
    """(B, C, 3) inward unit normals -> (B, C, E, 3) cone edges with unit normal component."""
    t1, t2 = tangents(inward_normals)
    theta = 2.0 * torch.pi * torch.arange(n_edges, dtype=inward_normals.dtype) / n_edges
    c, s = torch.cos(theta)[:, None], torch.sin(theta)[:, None]
    return inward_normals[:, :, None] + mu * (c * t1[:, :, None] + s * t2[:, :, None])


def project_simplex(v: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Euclidean projection of each row of v (B, K) onto {x >= 0, sum x = 1, x = 0 off mask}."""
    big = torch.finfo(v.dtype).max / 4
    w = torch.where(mask, v, torch.full_like(v, -big))
    u, _ = torch.sort(w, dim=1, descending=True)
    cumulative = torch.cumsum(torch.where(u > -big / 2, u, torch.zeros_like(u)), dim=1) - 1.0
    k = torch.arange(1, v.shape[1] + 1, dtype=v.dtype)
    valid = (u - cumulative / k > 0) & (u > -big / 2)
    rho = valid.to(v.dtype).cumsum(dim=1).argmax(dim=1, keepdim=True)  # last valid index
    tau = cumulative.gather(1, rho) / (rho + 1).to(v.dtype)
    return torch.where(mask, torch.clamp(v - tau, min=0.0), torch.zeros_like(v))


def solve_contact_forces(
    points: torch.Tensor,
    inward_normals: torch.Tensor,
    mask: torch.Tensor,
    mu: float,
    n_edges: int = N_EDGES,
    iterations: int = ITERATIONS,
    regularisation: float = REGULARISATION,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Contact forces of minimal wrench error (see the module docstring).

    Args:
        points: (B, C, 3) contact points (any common frame, m).
        inward_normals: (B, C, 3) unit normals pointing into the object.
        mask: (B, C) bool, which contacts may carry force.
        mu: friction coefficient of the linearised cone.

    Returns:
        forces (B, C, 3) on the object (total normal force 1 where any contact is active,
        0 otherwise) and residual (B,) wrench error (inf for grasps without active contacts).
    """
    with torch.no_grad():
        B, C, _ = points.shape
        edges = edge_forces(inward_normals, mu, n_edges)  # (B, C, E, 3)
        w = mask.to(points.dtype)
        centre = (points * w[..., None]).sum(1) / w.sum(1, keepdim=True).clamp_min(1.0)
        arms = points - centre[:, None]
        scale = (arms.norm(dim=-1) * w).amax(dim=1).clamp_min(1e-3)
        torques = torch.linalg.cross((arms / scale[:, None, None])[:, :, None].expand_as(edges), edges)
        G = torch.cat([edges, torques], dim=-1).reshape(B, C * n_edges, 6).transpose(1, 2)  # (B, 6, K)
        edge_mask = mask[:, :, None].expand(B, C, n_edges).reshape(B, -1)
        Gt = G.transpose(1, 2)  # (B, K, 6)
        lipschitz = 2.0 * ((G**2).sum(dim=(1, 2)) + regularisation)  # trace(G^T G) >= lambda_max
        step = (1.0 / lipschitz)[:, None]
        count = edge_mask.sum(1, keepdim=True).clamp_min(1).to(points.dtype)
        x = torch.where(edge_mask, 1.0 / count, torch.zeros_like(edge_mask, dtype=points.dtype))
        y, t = x.clone(), 1.0
        for _ in range(iterations):
            gradient = 2.0 * ((Gt @ (G @ y[..., None]))[..., 0] + regularisation * y)
            x_next = project_simplex(y - step * gradient, edge_mask)
            t_next = (1.0 + (1.0 + 4.0 * t * t) ** 0.5) / 2.0
            y = x_next + ((t - 1.0) / t_next) * (x_next - x)
            x, t = x_next, t_next
        residual = (G @ x[..., None])[..., 0].norm(dim=-1)
        any_active = mask.any(dim=1)
        residual = torch.where(any_active, residual, torch.full_like(residual, float("inf")))
        forces = (x.reshape(B, C, n_edges, 1) * edges).sum(2)
        return forces, residual
