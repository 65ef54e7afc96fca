"""The ``dexonomy-style`` planner: a template-driven type-conditioned synthesiser after Dexonomy.

Dexonomy (RSS 2025; docs/sources.md#dexonomy-pipeline) synthesises a grasp of a requested type from one
annotated template per (hand, type) in three stages. We follow it on what a planner sees (the
observed surface points and normals), all requests of a unit batched in torch:

1. **Init** (Dexonomy ``gen_init``): per requested topology, ``n_init_points`` observed surface
   points x ``n_inplane`` in-plane rotations give candidate palm poses that put the template's
   virtual object under the surface point with the template's approach axis along the inward
   normal. Adam steps on the pose (hand joints fixed at the template) minimise
   ``W_DIST d^2 + |n_obj + n_hand|^2`` over the annotated contacts (d: point-to-plane distance
   to the nearest observed point) plus a hand-sphere penetration term. Filters: max contact
   distance, max normal error, penetration, and the contact-force QP residual with the
   conservative friction mu = 0.2 (Dexonomy). Survivors are ranked (loss + residual), one per
   surface point first (diversity), the rest after.
2. **Refine** (Dexonomy ``gen_grasp``, our torch variant of its virtual springs): the palm is
   fixed; the joints minimise a contact-matching energy (annotated contacts onto the surface,
   hand spheres out of it, bodies without contacts ``CLEARANCE_M`` off it, self-penetration,
   joint limits, a weak pull to the template). Kept: every required body group has a contact
   within ``CONTACT_TOLERANCE_M`` (2 mm, Dexonomy), penetration within tolerance, QP residual
   (mu = 0.6, Dexonomy's refine filter) below ``REFINE_RESIDUAL``. Each request takes its best
   refined candidates, those that pass first; when none pass it still gets the best-ranked one
   (a fallback), flagged in the result's ``grasp_info`` (:class:`~cotograsp_gym.planners.base.UnitPlan`;
   the Grasp record has no info field).
3. **Squeeze** (Dexonomy ``get_squeeze_qpos``): QP contact forces on the contacts in touch,
   tau = sum_i J_i^T f_i (J_i the palm-frame Jacobian of contact i's point), dq = tau / kp with
   the hand's actuator kp (:attr:`HandSpec.actuator_kp`), only on joints of chains of contacting
   bodies. ``squeeze_joints_rad = q + dq``; ``pregrasp_joints_rad`` opens the same chains along
   -dq by up to ``PREGRASP_OPEN_RAD``. The shake test uses these instead of its squeeze rule.

**The table.** Where the env shows one (``observe_table=True``, the ``lift`` protocol), a
candidate whose hand spheres reach into it (at the init's template joints; at the refined
joints or the pregrasp) ranks after every other (:mod:`cotograsp_gym.planners.common.table_clearance`).
Without a table observed nothing changes.

Templates come from the hand folder (``hands/<id>/type_templates.json`` through
:attr:`HandSpec.type_templates`). Every unit is planned from one seed (:func:`unit_seed`), so it
is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.base import Planner, PlanRequest, PlanResult, UnitPlan, unit_seed
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF, joint_limit_energy
from cotograsp_gym.planners.common.table_clearance import into_table, table_plane
from cotograsp_gym.planners.dexonomy_style.qp import solve_contact_forces
from cotograsp_gym.planners.dexonomy_style.structure import hand_structure, pose_body_points
from cotograsp_gym.sim.squeeze import PREGRASP_OPEN_RAD as SQUEEZE_RULE_PREGRASP_OPEN_RAD

# ---- init (Dexonomy gen_init: 1024 points x 8 in-plane rotations, Adam lr 1e-2, 100 steps, on
# a GPU; docs/sources.md#dexonomy-pipeline). Ours, sized for 2 CPU cores; see README "Choosing the defaults".
N_INIT_POINTS = 24  # ours: 24 x 8 = 192 candidates per topology (README, Choosing the defaults)
N_INPLANE = 8  # Dexonomy n_init_inplane
INIT_STEPS = 30  # ours (Dexonomy 100): CPU budget, part of the 5.6x speed-up in the README table
INIT_SPHERES = 64  # ours: FPS subset of the hand spheres for the init penetration term
QP_CANDIDATES = 4  # ours: per requested grasp, init candidates (best loss first) that get the QP
INIT_LR_ROT_RAD = 0.02  # ours: per Adam step on the axis-angle correction
INIT_LR_TRANS_M = 0.002  # ours
W_DIST = 1.0e4  # ours: 1 cm off the surface costs 1 (Dexonomy 1000 on object-scaled distances)
W_NORMAL = 1.0  # Dexonomy: unit weight on the normal term
W_PEN = 1.0e4  # ours: squared depth of hand spheres inside the object, as W_DIST
INIT_MAX_DISTANCE_M = 0.01  # ours (Dexonomy 1 mm with a GPU's 8192 candidates): refine closes the rest
INIT_MAX_NORMAL_ERROR = 0.6  # ours, |n_obj + n_hand| (Dexonomy 0.3 on its loss)
INIT_MAX_PENETRATION_M = 0.005  # ours: refine moves joints, not the palm
INIT_MU = 0.2  # Dexonomy's conservative init friction
INIT_RESIDUAL = 0.1  # ours: QP wrench error per unit normal force (Dexonomy 0.01 on its own scale)
# ---- refine (Dexonomy gen_grasp: 20 x 10 MuJoCo steps with virtual springs)
OVERSAMPLE = 2  # ours: refined candidates per requested grasp
REFINE_STEPS = 60  # ours: 60 x 0.01 rad reaches any joint's half range (Dexonomy: 20 x 10 substeps)
REFINE_LR_RAD = 0.01  # ours: Adam step on the joints, as the template fit (templates.py)
W_SELF = 1.0e2  # ours: 1 cm of summed self-overlap costs 1
W_LIMITS = 10.0  # ours: as the template fit; joints are also clipped after every step
W_TEMPLATE = 0.1  # ours: weak pull back to the template joints
CLEARANCE_M = 0.005  # ours: bodies without an annotated contact stay 5 mm off the object
CONTACT_TOLERANCE_M = 0.002  # Dexonomy: contacts within 2 mm on every required body group
REFINE_MAX_PENETRATION_M = 0.003  # ours: the point-cloud SDF is good to ~1-3 mm (grid_sdf docstring)
REFINE_MU = 0.6  # Dexonomy's refine-filter friction
REFINE_RESIDUAL = 0.05  # ours: QP wrench error per unit normal force (Dexonomy 0.001 on its scale)
# ours: the refine's normal term at a tenth of the init's (the refine moves joints only, so the
# contact points go onto the surface first and the normals follow). Measured against 0 and 1
# (2 objects x all topologies, both hands, results/reference/dexonomy_weights/): SR / TC
# within sampling noise of each other, so the measurement does not single out 0.1
W_NORMAL_REFINE = 0.1 * W_NORMAL
# ---- ranking tiers (ours): lexicographic keys "tier + term". A tier is larger than any value
# its lower terms can reach, so a candidate of a worse tier never ranks before one of a better
# tier; the bounds are derived and measured in results/reference/dexonomy_weights/ and tested
# in tests/test_dexonomy_style.py.
# init: failing a filter. The init key of a passing candidate is at most 18.8 (its filters bound
# the loss terms: W_DIST 1 cm^2 + W_NORMAL 0.6^2 + W_PEN x 64 spheres x (5 mm)^2, plus a QP
# residual <= sqrt(2 (1 + mu^2)); measured at most 0.39)
INIT_FAILED_RANK = 1.0e3
# init: not QP-checked; above the init tier plus any QP residual, so every QP-checked candidate
# of a topology ranks before every unchecked one (measured margin >= 9999)
NOT_QP_CHECKED_RANK = 1.0e4
# refine: failing the refine filters; above the init tier plus any refine energy (the largest
# measured, over every refined candidate: 111, results/reference/dexonomy_weights/), so the
# hand-out order is (refine passed, init passed, energy)
REFINE_FAILED_RANK = 1.0e6
# ours: with a table observed, a candidate whose hand reaches into it ranks after every other
# (after the init's and the refine's failures: the lift fails it for certain)
TABLE_RANK = 1.0e5
TABLE_REFINED_RANK = 1.0e7
# ---- squeeze (Dexonomy: f = 10 x the QP wrenches, per-contact pressure <= 1)
SQUEEZE_FORCE_N = 10.0  # Dexonomy's factor 10 on a solution whose largest contact force is 1
PREGRASP_OPEN_RAD = SQUEEZE_RULE_PREGRASP_OPEN_RAD  # the env's squeeze-rule pregrasp opening


@dataclass(frozen=True)
class DexonomyConfig:
    """The planner's numbers (defaults: the module constants, each with its source)."""

    n_init_points: int = N_INIT_POINTS
    n_inplane: int = N_INPLANE
    init_steps: int = INIT_STEPS
    oversample: int = OVERSAMPLE
    refine_steps: int = REFINE_STEPS
    squeeze_force_n: float = SQUEEZE_FORCE_N
    refine_residual: float = REFINE_RESIDUAL
    init_residual: float = INIT_RESIDUAL
    init_spheres: int = INIT_SPHERES
    qp_candidates: int = QP_CANDIDATES
    refine_normal_weight: float = W_NORMAL_REFINE


@dataclass
class _Templates:
    """The hand's templates padded into tensors, topologies in per-hand index order.

    Shapes: T topologies, C max contacts, S hand spheres, J joints, G max groups.
    """

    ids: tuple[str, ...]
    joints: torch.Tensor  # (T, J)
    body: torch.Tensor  # (T, C) long
    points_body: torch.Tensor  # (T, C, 3)
    normals_body: torch.Tensor  # (T, C, 3)
    mask: torch.Tensor  # (T, C) bool
    group: torch.Tensor  # (T, C) long, group of each contact (0..G-1)
    group_mask: torch.Tensor  # (T, G) bool
    points_palm: torch.Tensor  # (T, C, 3) at the template joints
    normals_palm: torch.Tensor  # (T, C, 3)
    spheres_palm: torch.Tensor  # (T, S, 3)
    sphere_clearance: torch.Tensor  # (T, S) clearance per sphere (0 on contact bodies)
    approach: torch.Tensor  # (T, 3) palm-frame unit axis from the palm to the virtual object
    centre: torch.Tensor  # (T, 3) virtual object centre
    radius: torch.Tensor  # (T,)
    chain: torch.Tensor = field(default=None)  # (T, C, J) bool: joint j moves contact c's body


@dataclass(frozen=True)
class InitRanking:
    """Stage 1's ranked candidates of one unit (B = rows x P init candidates).

    Attributes:
        blocks: per requested template row, (row, (P,) indices of its candidates).
        rows: (B,) template row; R (B, 3, 3), t (B, 3): palm poses after the Adam steps.
        surface_ids: (B,) the observed point each candidate started from.
        rank_key: (B,) lower first (tiers :data:`INIT_FAILED_RANK`, :data:`NOT_QP_CHECKED_RANK`).
        init_ok: (B,) passed every init filter, the QP included.
        checked: (B,) the QP checked it.
    """

    blocks: list[tuple[int, torch.Tensor]]
    rows: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    surface_ids: torch.Tensor
    rank_key: torch.Tensor
    init_ok: torch.Tensor
    checked: torch.Tensor


@dataclass(frozen=True)
class _ObservedSurface:
    """One observation's surface as the stages query it.

    Attributes:
        points, normals: (M, 3) observed points and outward normals (object frame, float64).
        sdf: exact nearest-point queries on them; grid: its gridded SDF (cheap, smooth).
        spacing_m: median distance from an observed point to its nearest neighbour.
    """

    points: np.ndarray
    normals: np.ndarray
    sdf: PointCloudSDF
    grid: GridPointCloudSDF
    spacing_m: float


def _axis_angle_matrix(omega: torch.Tensor) -> torch.Tensor:
    """(B, 3) axis-angle -> (B, 3, 3) rotation (Rodrigues), differentiable at 0."""
    theta = torch.sqrt((omega**2).sum(-1) + 1e-12)[:, None, None]
    k = omega / theta[:, :, 0]
    K = torch.zeros(omega.shape[0], 3, 3, dtype=omega.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - K.transpose(1, 2)
    eye = torch.eye(3, dtype=omega.dtype).expand_as(K)
    return eye + torch.sin(theta) * K + (1.0 - torch.cos(theta)) * (K @ K)


class DexonomyStylePlanner(Planner):
    """Template-driven type-conditioned planner (see the module docstring).

    Args:
        hand: hand id or spec.
        config: the planner's numbers.
    """

    name = "dexonomy-style"
    conditioned = True
    dtype = torch.float32

    def __init__(self, hand, config: DexonomyConfig | None = None):
        super().__init__(hand)
        self.config = config or DexonomyConfig()
        self.kinematics = HandKinematics(self.hand, dtype=self.dtype)
        self.spheres = HandSpheres(self.kinematics)
        self.structure = hand_structure(self.hand)
        self.kp = torch.as_tensor(self.hand.actuator_kp, dtype=self.dtype)
        self.lower = torch.as_tensor(self.hand.joint_lower_rad, dtype=self.dtype)
        self.upper = torch.as_tensor(self.hand.joint_upper_rad, dtype=self.dtype)
        self._table: np.ndarray | None = None  # the observed table of the unit being planned

    # ------------------------------------------------------------------ templates

    @cached_property
    def _init_spheres(self) -> torch.Tensor:
        """(S',) indices of the spheres the init checks: farthest-point subset at the open pose."""
        from cotograsp_gym.geometry import farthest_point_sampling

        with torch.no_grad():
            centres = self.spheres.posed(torch.as_tensor(self.hand.pose("open"), dtype=self.dtype)[None])[0]
        k = min(self.config.init_spheres, len(centres))
        return torch.as_tensor(farthest_point_sampling(centres.double().numpy(), k, start=0), dtype=torch.long)

    @cached_property
    def templates(self) -> _Templates:
        hand, structure, dt = self.hand, self.structure, self.dtype
        ids = self.hand.topology_ids
        library = [hand.type_template(t) for t in ids]
        T, C = len(ids), max(t.n_contacts for t in library)
        G = max(len(t.required_groups) for t in library)
        body = torch.zeros(T, C, dtype=torch.long)
        points = torch.zeros(T, C, 3, dtype=dt)
        normals = torch.zeros(T, C, 3, dtype=dt)
        mask = torch.zeros(T, C, dtype=torch.bool)
        group = torch.zeros(T, C, dtype=torch.long)
        group_mask = torch.zeros(T, G, dtype=torch.bool)
        contact_bodies = torch.zeros(T, len(structure.body_names), dtype=torch.bool)
        for i, tpl in enumerate(library):
            k = tpl.n_contacts
            bodies = [structure.body(name) for name in tpl.contact_bodies]
            body[i, :k] = torch.as_tensor(bodies)
            points[i, :k] = torch.as_tensor(tpl.contact_points_body_m, dtype=dt)
            normals[i, :k] = torch.as_tensor(tpl.contact_normals_body, dtype=dt)
            mask[i, :k] = True
            contact_bodies[i, bodies] = True
            for g, members in enumerate(tpl.required_groups):
                group_mask[i, g] = True
                for c, name in enumerate(tpl.contact_bodies):
                    if name in members:
                        group[i, c] = g
        joints = torch.as_tensor(np.stack([t.joints_rad for t in library]), dtype=dt)
        with torch.no_grad():
            transforms = self.kinematics.body_transforms(joints)
            points_palm, normals_palm = pose_body_points(transforms, body, points, normals)
            spheres_palm = self.spheres.posed(joints)
        centre = torch.as_tensor(np.stack([t.object_centre_m for t in library]), dtype=dt)
        palm_point = torch.as_tensor(hand.palm_contact_point_m, dtype=dt)
        approach = centre - palm_point
        approach = approach / approach.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        clearance = torch.where(contact_bodies[:, self.spheres.body_index], 0.0, CLEARANCE_M).to(dt)
        chain = torch.as_tensor(structure.chain_mask)[body]  # (T, C, J)
        return _Templates(
            ids=ids, joints=joints, body=body, points_body=points, normals_body=normals, mask=mask,
            group=group, group_mask=group_mask, points_palm=points_palm, normals_palm=normals_palm,
            spheres_palm=spheres_palm, sphere_clearance=clearance, approach=approach, centre=centre,
            radius=torch.as_tensor([t.object_radius_m for t in library], dtype=dt), chain=chain,
        )

    # ------------------------------------------------------------------ geometry helpers

    def _nearest(self, sdf, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(..., 3) -> nearest observed points, their outward normals, signed plane distance."""
        index = sdf.nearest(x)
        points, normals = sdf.points[index], sdf.normals[index]
        return points, normals, ((x - points) * normals).sum(-1)

    @staticmethod
    def _contact_distance(h: torch.Tensor, o: torch.Tensor, d: torch.Tensor, spacing_m: float) -> torch.Tensor:
        """(..., 3) hand points, nearest observed points, (...,) plane distances -> (...,)
        distance to the surface: the plane distance, unless the point is farther from its
        nearest observed point than the observation's point spacing ``spacing_m`` allows."""
        return torch.maximum(d.abs(), (h - o).norm(dim=-1) - spacing_m)

    def _group_ok(self, distance: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """(B, C) unsigned contact distances -> (B,) every required group has one in tolerance."""
        tpl = self.templates
        touching = (distance <= CONTACT_TOLERANCE_M) & tpl.mask[rows]
        G = tpl.group_mask.shape[1]
        per_group = torch.zeros(len(rows), G, dtype=torch.bool)
        per_group.scatter_reduce_(1, tpl.group[rows], touching, reduce="amax")
        return (per_group | ~tpl.group_mask[rows]).all(dim=1)

    # ------------------------------------------------------------------ stage 1: init

    def _initial_poses(self, topo: torch.Tensor, obs_points: np.ndarray, obs_normals: np.ndarray, rng: np.random.Generator):
        """Candidate palm poses: (B, 3, 3) rotations, (B, 3) translations, (B,) surface point id."""
        cfg, tpl, dt = self.config, self.templates, self.dtype
        P, n_inplane = cfg.n_init_points, cfg.n_inplane
        n_obs = len(obs_points)
        rotations, translations, surface_ids = [], [], []
        for t in topo.tolist():
            chosen = rng.choice(n_obs, size=min(P, n_obs), replace=False)
            offset = rng.uniform(0.0, 2.0 * np.pi / n_inplane)
            a = tpl.approach[t].double().numpy()
            b = self.hand.finger_axis - (self.hand.finger_axis @ a) * a
            if np.linalg.norm(b) < 1e-6:
                b = self.hand.palm_normal - (self.hand.palm_normal @ a) * a
            b = b / np.linalg.norm(b)
            hand_axes = np.stack([a, b, np.cross(a, b)], axis=1)
            for s in chosen:
                n = obs_normals[s] / np.linalg.norm(obs_normals[s])
                helper = np.eye(3)[np.argmin(np.abs(n))]
                u = np.cross(n, helper)
                u /= np.linalg.norm(u)
                v = np.cross(n, u)
                for k in range(n_inplane):
                    angle = offset + 2.0 * np.pi * k / n_inplane
                    f = np.cos(angle) * u + np.sin(angle) * v
                    world_axes = np.stack([-n, f, np.cross(-n, f)], axis=1)
                    rotation = world_axes @ hand_axes.T
                    centre = obs_points[s] - n * float(tpl.radius[t])
                    rotations.append(rotation)
                    translations.append(centre - rotation @ tpl.centre[t].double().numpy())
                    surface_ids.append(s)
        return (
            torch.as_tensor(np.array(rotations), dtype=dt),
            torch.as_tensor(np.array(translations), dtype=dt),
            torch.as_tensor(surface_ids),
        )

    def _init(self, topo_rows: torch.Tensor, R0: torch.Tensor, t0: torch.Tensor, surface: _ObservedSurface):
        """Adam on the palm pose with the joints at the template; returns poses and metrics."""
        tpl, cfg = self.templates, self.config
        grid, sdf = surface.grid, surface.sdf
        omega = torch.zeros(len(R0), 3, dtype=self.dtype, requires_grad=True)
        delta = torch.zeros(len(R0), 3, dtype=self.dtype, requires_grad=True)
        optimiser = torch.optim.Adam([{"params": [omega], "lr": INIT_LR_ROT_RAD}, {"params": [delta], "lr": INIT_LR_TRANS_M}])
        cp, cn, mask = tpl.points_palm[topo_rows], tpl.normals_palm[topo_rows], tpl.mask[topo_rows].to(self.dtype)
        subset = self._init_spheres
        sp, radii = tpl.spheres_palm[topo_rows][:, subset], self.spheres.radii[subset]
        count = mask.sum(1).clamp_min(1.0)

        def loss_of(R, t, sdf_contacts):
            h = cp @ R.transpose(1, 2) + t[:, None]
            hn = cn @ R.transpose(1, 2)
            _, on, d = self._nearest(sdf_contacts, h)
            e = (mask * (W_DIST * d**2 + W_NORMAL * ((on + hn) ** 2).sum(-1))).sum(1) / count
            s = sp @ R.transpose(1, 2) + t[:, None]
            depth = torch.relu(radii - grid(s))
            return e + W_PEN * (depth**2).sum(1), h, hn, depth

        for _ in range(cfg.init_steps):
            optimiser.zero_grad()
            R = _axis_angle_matrix(omega) @ R0
            loss, *_ = loss_of(R, t0 + delta, grid)
            loss.sum().backward()
            optimiser.step()
        with torch.no_grad():
            R = _axis_angle_matrix(omega) @ R0
            t = t0 + delta
            loss, h, hn, depth = loss_of(R, t, sdf)
            o, on, d = self._nearest(sdf, h)
            distance = self._contact_distance(h, o, d, surface.spacing_m)
            normal_error = (on + hn).norm(dim=-1)
            m = tpl.mask[topo_rows]
            ok = (
                (torch.where(m, distance, 0.0).amax(1) <= INIT_MAX_DISTANCE_M)
                & (torch.where(m, normal_error, 0.0).amax(1) <= INIT_MAX_NORMAL_ERROR)
                & (depth.amax(1) <= INIT_MAX_PENETRATION_M)
            )
        return R, t, loss, ok, o, on

    # ------------------------------------------------------------------ stage 2: refine

    def _refine(self, topo_rows, R, t, surface: _ObservedSurface):
        """Joints with the palm fixed; returns q (B, J) and per-candidate verdicts."""
        tpl, cfg = self.templates, self.config
        grid, sdf = surface.grid, surface.sdf
        q = tpl.joints[topo_rows].clone().requires_grad_(True)
        q_template = tpl.joints[topo_rows]
        body, pb, nb = tpl.body[topo_rows], tpl.points_body[topo_rows], tpl.normals_body[topo_rows]
        mask = tpl.mask[topo_rows].to(self.dtype)
        clearance = tpl.sphere_clearance[topo_rows]
        Rt = R.transpose(1, 2)
        optimiser = torch.optim.Adam([q], lr=REFINE_LR_RAD)

        def terms(q, contact_sdf):
            transforms = self.kinematics.body_transforms(q)
            p, n = pose_body_points(transforms, body, pb, nb)
            h, hn = p @ Rt + t[:, None], n @ Rt
            o, on, d = self._nearest(contact_sdf, h)
            s = self.spheres.posed(q)
            depth = torch.relu(self.spheres.radii + clearance - grid(s @ Rt + t[:, None]))
            e = (mask * (W_DIST * d**2 + cfg.refine_normal_weight * ((on + hn) ** 2).sum(-1))).sum(1)
            e = e + W_PEN * (depth**2).sum(1) + W_SELF * self.spheres.self_penetration(s)
            e = e + W_LIMITS * joint_limit_energy(q, self.lower, self.upper) + W_TEMPLATE * ((q - q_template) ** 2).sum(1)
            return e, h, o, on, d

        for _ in range(cfg.refine_steps):
            optimiser.zero_grad()
            e, *_ = terms(q, sdf)
            e.sum().backward()
            optimiser.step()
            with torch.no_grad():
                q.copy_(torch.minimum(torch.maximum(q, self.lower), self.upper))
        with torch.no_grad():
            e, h, o, on, d = terms(q, sdf)
            penetration = torch.relu(self.spheres.radii - grid(self.spheres.posed(q) @ Rt + t[:, None])).amax(1)
            distance = self._contact_distance(h, o, d, surface.spacing_m)
            groups_ok = self._group_ok(distance, topo_rows)
            touching = (distance <= CONTACT_TOLERANCE_M) & tpl.mask[topo_rows]
            _, residual = solve_contact_forces(o, -on, touching, REFINE_MU)
            ok = groups_ok & (penetration <= REFINE_MAX_PENETRATION_M) & (residual <= cfg.refine_residual)
        verdict = {
            "energy": e, "distance": distance, "groups_ok": groups_ok, "penetration": penetration,
            "residual": residual, "ok": ok, "o": o, "on": on, "into_table": self._into_table(R, t, q.detach()),
        }
        return q.detach(), verdict

    # ------------------------------------------------------------------ stage 3: squeeze

    def squeeze_targets(
        self, topo_rows: torch.Tensor, R: torch.Tensor, q: torch.Tensor, distance: torch.Tensor,
        object_points: torch.Tensor, inward_normals: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Dexonomy's squeeze: QP forces on the touching contacts -> dq = J^T f / kp.

        Args:
            topo_rows: (B,) template row of each grasp.
            R: (B, 3, 3) palm rotations in the object frame.
            q: (B, J) grasp joints.
            distance: (B, C) contact distances to the object (m).
            object_points, inward_normals: (B, C, 3) object-frame contact points and normals
                into the object.

        Returns:
            pregrasp (B, J), squeeze (B, J) within the joint limits, and the (B, C) mask of
            contacts that carried force.
        """
        tpl = self.templates
        mask = tpl.mask[topo_rows]
        active = (distance <= CONTACT_TOLERANCE_M) & mask
        # a required group without a contact in tolerance still squeezes through its closest one
        G = tpl.group_mask.shape[1]
        group = tpl.group[topo_rows]
        big = torch.where(mask, distance, torch.full_like(distance, float("inf")))
        for g in range(G):
            in_group = (group == g) & mask
            needs = tpl.group_mask[topo_rows, g] & ~(active & in_group).any(1)
            closest = torch.where(in_group, big, torch.full_like(big, float("inf"))).argmin(1)
            rows = torch.nonzero(needs & in_group.any(1)).flatten()
            active[rows, closest[rows]] = True
        forces, _ = solve_contact_forces(object_points, inward_normals, active, REFINE_MU)
        normal_part = (forces * inward_normals).sum(-1)
        forces = forces / normal_part.amax(1).clamp_min(1e-9)[:, None, None] * self.config.squeeze_force_n
        forces_palm = forces @ R  # R^T f, row-vector form
        qv = q.clone().requires_grad_(True)
        transforms = self.kinematics.body_transforms(qv)
        p, _ = pose_body_points(transforms, tpl.body[topo_rows], tpl.points_body[topo_rows])
        work = (p * forces_palm.detach() * active[..., None]).sum()
        (tau,) = torch.autograd.grad(work, qv)
        chain = (tpl.chain[topo_rows] & active[..., None]).any(1)  # (B, J)
        dq = torch.where(chain, tau / self.kp, torch.zeros_like(tau))
        squeeze = torch.minimum(torch.maximum(q + dq, self.lower), self.upper)
        peak = dq.abs().amax(1, keepdim=True)
        opening = torch.where(peak > 1e-9, dq / peak.clamp_min(1e-9) * PREGRASP_OPEN_RAD, torch.zeros_like(dq))
        pregrasp = torch.minimum(torch.maximum(q - opening, self.lower), self.upper)
        return pregrasp.detach(), squeeze.detach(), active

    # ------------------------------------------------------------------ planning

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> PlanResult:
        return self.plan_unit([PlanRequest(obs, 0 if seed is None else int(seed), int(n))]).single()

    def plan_unit(self, requests: Sequence[PlanRequest]) -> UnitPlan:
        """All requests of one unit (one object) in one batched init / refine / squeeze.

        Returns:
            The grasps per request and, per returned grasp, its ``grasp_info``: ``fallback``
            (it failed the refine filters), ``init_ok``, ``groups_ok``, ``penetration_m`` and
            ``qp_residual``.
        """
        if not requests:
            return UnitPlan(())
        rng = np.random.default_rng(unit_seed(requests))
        self._table = table_plane(requests[0].obs)  # None unless the env shows the table
        surface = self._observed_surface(requests[0].obs)
        request_rows, wanted = self._requested_rows(requests)
        rows, R, t, init_ok = self._init_candidates(wanted, surface, rng)  # stage 1
        q, verdict = self._refine(rows, R, t, surface)  # stage 2
        pregrasp, squeeze, _ = self.squeeze_targets(rows, R, q, verdict["distance"], verdict["o"], -verdict["on"])  # stage 3
        verdict["into_table"] = verdict["into_table"] | self._into_table(R, t, pregrasp)
        pools = self._ranked_pools(rows, wanted, verdict, init_ok)
        def grasp(i: int) -> Grasp:
            return self._grasp(R[i], t[i], q[i], pregrasp[i], squeeze[i])

        return self._hand_out(requests, request_rows, pools, grasp, verdict, init_ok)

    def _observed_surface(self, obs: Mapping[str, Any]) -> _ObservedSurface:
        """The observation's points and normals with their SDFs and point spacing."""
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = np.asarray(obs["normals"], dtype=np.float64)
        sdf = PointCloudSDF(points, normals, dtype=self.dtype)
        # the observation's point spacing: median distance to the nearest other observed point
        spacing_m = float(np.median(sdf._tree.query(points, k=2)[0][:, 1]))
        return _ObservedSurface(points, normals, sdf, GridPointCloudSDF(sdf), spacing_m)

    def _requested_rows(self, requests: Sequence[PlanRequest]) -> tuple[list[int], dict[int, int]]:
        """Per request its template row, and per row (in first-request order) the grasps wanted."""
        wanted: dict[int, int] = {}
        request_rows = []
        for r in requests:
            row = self.templates.ids.index(self.requested_topology(r.obs))
            request_rows.append(row)
            wanted[row] = wanted.get(row, 0) + int(r.n)
        return request_rows, wanted

    def _init_candidates(self, wanted: Mapping[int, int], surface: _ObservedSurface, rng: np.random.Generator):
        """Stage 1 for every requested row: the ranked init candidates (:meth:`ranked_init`),
        then ``oversample`` per wanted grasp picked for the refine, one per surface point first.

        Returns:
            rows (B,) template row, R (B, 3, 3), t (B, 3) palm poses, init_ok (B,) bool.
        """
        return self._picked(self.ranked_init(wanted, surface, rng), wanted)

    def _picked(self, ranked: InitRanking, wanted: Mapping[int, int]):
        """The refine's candidates of a ranking: per row, its ``wanted x oversample`` best,
        one per surface point first -> rows (B,), R (B, 3, 3), t (B, 3), init_ok (B,)."""
        chosen = []
        for row, block in ranked.blocks:
            order = block[torch.argsort(ranked.rank_key[block], stable=True)].tolist()
            chosen.extend(_diverse_first(order, ranked.surface_ids, wanted[row] * self.config.oversample))
        chosen = torch.as_tensor(chosen)
        return ranked.rows[chosen], ranked.R[chosen], ranked.t[chosen], ranked.init_ok[chosen]

    def ranked_init(self, wanted: Mapping[int, int], surface: _ObservedSurface, rng: np.random.Generator) -> InitRanking:
        """Init poses of every requested row (sorted), their Adam steps, filters and the QP
        cascade (:meth:`_qp_ranked`)."""
        cfg = self.config
        topo = torch.as_tensor(sorted(wanted))
        R0, t0, surface_ids = self._initial_poses(topo, surface.points, surface.normals, rng)
        per_topo = cfg.n_init_points * cfg.n_inplane
        rows_init = topo.repeat_interleave(per_topo)
        R, t, loss, init_ok, o, on = self._init(rows_init, R0, t0, surface)
        loss = loss + TABLE_RANK * self._into_table(R, t, self.templates.joints[rows_init]).to(self.dtype)
        blocks = [(row, torch.arange(k * per_topo, (k + 1) * per_topo)) for k, row in enumerate(topo.tolist())]
        rank_key, init_ok, checked = self._qp_ranked(blocks, wanted, rows_init, loss, init_ok, o, on)
        return InitRanking(blocks, rows_init, R, t, surface_ids, rank_key, init_ok, checked)

    def _qp_ranked(self, blocks, wanted: Mapping[int, int], rows_init: torch.Tensor, loss: torch.Tensor,
                   init_ok: torch.Tensor, o: torch.Tensor, on: torch.Tensor):
        """The filter cascade (Dexonomy): distance / normal / collision first (``init_ok``),
        then the QP on each block's ``wanted x qp_candidates`` best-loss survivors only.

        Args:
            blocks: per requested row, (row, (P,) indices of its init candidates).
            rows_init, loss, init_ok: (B,) per init candidate; o, on (B, C, 3) its nearest
                observed points and their outward normals.

        Returns:
            (B,) rank keys (lower first; tiers :data:`INIT_FAILED_RANK`,
            :data:`NOT_QP_CHECKED_RANK`), (B,) init_ok after the QP (False where unchecked),
            (B,) whether the QP checked the candidate.
        """
        rank_key = loss + INIT_FAILED_RANK * (~init_ok).to(self.dtype)
        qp_rows = torch.cat([
            block[torch.argsort(rank_key[block], stable=True)][: wanted[row] * self.config.qp_candidates]
            for row, block in blocks
        ])
        _, residual = solve_contact_forces(o[qp_rows], -on[qp_rows], self.templates.mask[rows_init[qp_rows]], INIT_MU)
        init_ok = init_ok.clone()
        init_ok[qp_rows] &= residual <= self.config.init_residual
        rank_key[qp_rows] = loss[qp_rows] + residual + INIT_FAILED_RANK * (~init_ok[qp_rows]).to(self.dtype)
        not_qp = torch.ones(len(rank_key), dtype=torch.bool)
        not_qp[qp_rows] = False
        init_ok[not_qp] = False
        rank_key[not_qp] += NOT_QP_CHECKED_RANK  # never chosen before a candidate the QP checked
        return rank_key, init_ok, ~not_qp

    def refine_score(self, verdict: Mapping[str, torch.Tensor], init_ok: torch.Tensor) -> torch.Tensor:
        """(B,) hand-out keys of refined candidates, lower first: out of the table before in it
        (:data:`TABLE_REFINED_RANK`, where the table is observed), refine-passing before failing
        (:data:`REFINE_FAILED_RANK`), then init-passing before failing (:data:`INIT_FAILED_RANK`),
        then the refine energy."""
        return (verdict["energy"] + REFINE_FAILED_RANK * (~verdict["ok"]).to(self.dtype)
                + INIT_FAILED_RANK * (~init_ok).to(self.dtype)
                + TABLE_REFINED_RANK * verdict["into_table"].to(self.dtype))

    def _into_table(self, R: torch.Tensor, t: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """(B,) whether the hand at palm poses (R (B, 3, 3), t (B, 3)) and joints q (B, J)
        reaches into the observed table (all False when none is observed)."""
        if self._table is None:
            return torch.zeros(len(q), dtype=torch.bool)
        with torch.no_grad():
            centres = self.spheres.posed(q) @ R.transpose(1, 2) + t[:, None]
        return into_table(centres, self.spheres.radii, self._table)

    def _ranked_pools(self, rows: torch.Tensor, wanted: Mapping[int, int], verdict, init_ok) -> dict[int, list[int]]:
        """Per requested row, its refined candidates (indices into ``rows``) in hand-out order."""
        score = self.refine_score(verdict, init_ok)
        pools: dict[int, list[int]] = {}
        for row in wanted:
            idx = torch.nonzero(rows == row).flatten()
            pools[row] = idx[torch.argsort(score[idx], stable=True)].tolist()
        return pools

    def _grasp(self, R: torch.Tensor, t: torch.Tensor, q: torch.Tensor, pregrasp: torch.Tensor,
               squeeze: torch.Tensor) -> Grasp:
        """One candidate as a Grasp with its pregrasp / squeeze targets, joints within limits."""
        lower, upper = self.hand.joint_lower_rad, self.hand.joint_upper_rad

        def clip(v: torch.Tensor) -> np.ndarray:  # float32 round-off can pass a limit
            return np.clip(v.double().numpy(), lower, upper)

        return Grasp(R.double().numpy(), t.double().numpy(), clip(q)).with_targets(clip(pregrasp), clip(squeeze))

    @staticmethod
    def _hand_out(requests: Sequence[PlanRequest], request_rows: Sequence[int], pools: dict[int, list[int]],
                  grasp: Callable[[int], Grasp], verdict, init_ok: torch.Tensor) -> UnitPlan:
        """Each request takes the next ``n`` candidates of its row's pool (``pools`` is used up);
        ``grasp(i)`` makes candidate i's Grasp."""
        out, flags = [], []
        for r, row in zip(requests, request_rows):
            taken = [pools[row].pop(0) for _ in range(min(int(r.n), len(pools[row])))]
            out.append(tuple(grasp(i) for i in taken))
            flags.append(tuple(
                {
                    "fallback": not bool(verdict["ok"][i]),
                    "init_ok": bool(init_ok[i]),
                    "groups_ok": bool(verdict["groups_ok"][i]),
                    "penetration_m": float(verdict["penetration"][i]),
                    "qp_residual": float(verdict["residual"][i]),
                }
                for i in taken
            ))
        return UnitPlan(tuple(out), tuple(flags))


def _diverse_first(order: Sequence[int], surface_ids: torch.Tensor, k: int) -> list[int]:
    """The first ``k`` of ``order`` (candidate indices, best first) taking one candidate per
    surface point first (diversity), the rest after in order."""
    seen, first, rest = set(), [], []
    for i in order:
        (rest if int(surface_ids[i]) in seen else first).append(i)
        seen.add(int(surface_ids[i]))
    return (first + rest)[:k]
