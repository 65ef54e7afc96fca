"""The joint optimiser, one Adam iteration at a time, under outside control.

:class:`SteppedOptimiser` reproduces :meth:`cotograsp_gym.planners.pipeline.optimiser.JointOptimiser.optimise`
(same energies, same Adam, same late switch of E_spen and E_rep, same clamping and best-clone
choice) but exposes the loop: :meth:`run` applies ``n`` iterations with per-row term-weight
multipliers and a per-row step-size multiplier. With every multiplier at 1 it is the plain
optimiser (``tests/test_rl.py`` checks that the final joints match ``optimise`` exactly).

Per-row step sizes use one Adam per row: Adam's update of a row depends only on that row's
gradients, so B single-row Adams equal one batched Adam at equal learning rates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.common.hand_geometry import PointCloudSDF
from cotograsp_gym.planners.pipeline.optimiser import TERMS, JointOptimiser, OptimisationResult
from cotograsp_gym.planners.rl.residual import rotate_targets


@dataclass
class _Batch:
    rot: torch.Tensor
    trans: torch.Tensor
    targets: torch.Tensor
    labels: torch.Tensor
    active: torch.Tensor
    sdf: PointCloudSDF


def joints_moving_zones(optimiser: JointOptimiser, probe_rad: float = 0.05, tol_m: float = 1e-5) -> NDArray[np.bool_]:
    """(J, zones + 1) bool: joint j moves some handprint point of zone z (column 0, the
    unlabelled points, is False). Found by moving each joint by ``probe_rad`` from the
    "canonical" pose and checking which of the optimiser's handprint points move by more than
    ``tol_m``: the kinematic tree, read off forward kinematics, the same for every hand."""
    hand = optimiser.hand
    q0 = torch.as_tensor(hand.pose("canonical"), dtype=torch.float32)[None]
    q = q0.repeat(hand.n_joints + 1, 1)
    q[1:] += probe_rad * torch.eye(hand.n_joints)
    with torch.no_grad():
        points, _ = optimiser._pose(q)
    moved = ((points[1:] - points[:1]).norm(dim=-1) > tol_m).numpy()
    zones = optimiser.point_zone.numpy()
    out = np.zeros((hand.n_joints, hand.n_zones + 1), dtype=bool)
    for j in range(hand.n_joints):
        out[j, np.unique(zones[moved[j]])] = True
    out[:, 0] = False
    return out


def press_mask(optimiser: JointOptimiser, zone_sets, drives: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
    """(rows, J) bool: the closing joints (non-zero closing direction) that move a zone of each
    row's zone set (e.g. the requested template's zones). ``drives``: a precomputed
    :func:`joints_moving_zones` (computed here if None)."""
    drives = joints_moving_zones(optimiser) if drives is None else drives
    closing = optimiser.hand.closing_direction != 0
    return np.stack([drives[:, [int(z) for z in zs]].any(axis=1) & closing for zs in zone_sets])


class SteppedOptimiser:
    """A batch of grasps (rows = grasps x clones) being optimised step by step.

    Args:
        optimiser: the :class:`JointOptimiser` whose energies, weights and schedule are used.
        rotations, translations, object_points, object_normals, targets: as in
            :meth:`JointOptimiser.optimise`.
        clones: start poses per grasp (default: the optimiser config's).
    """

    def __init__(self, optimiser: JointOptimiser, rotations, translations, object_points, object_normals,
                 targets: list[tuple[NDArray, NDArray]], clones: int | None = None):
        self.base = optimiser
        cfg = optimiser.config
        self.rotations = np.asarray(rotations, dtype=np.float64)
        self.translations = np.asarray(translations, dtype=np.float64)
        b = len(self.rotations)
        starts = [optimiser.hand.pose(name) for name in cfg.start_poses[: (clones or cfg.clones)]]
        self.n_grasps, self.n_clones = b, len(starts)
        c = self.n_clones
        k_max = max(1, max(len(t[0]) for t in targets))
        target_points = torch.zeros(b, k_max, 3)
        target_labels = torch.zeros(b, k_max, dtype=torch.long)
        for i, (p, lab) in enumerate(targets):
            target_points[i, : len(p)] = torch.as_tensor(np.asarray(p), dtype=torch.float32)
            target_labels[i, : len(p)] = torch.as_tensor(np.asarray(lab), dtype=torch.long)
        active_bodies = torch.zeros(b, optimiser.zone_body.shape[1], dtype=torch.bool)
        for i in range(b):
            active_bodies[i] = optimiser.zone_body[target_labels[i]].any(dim=0)
        active = active_bodies[:, optimiser.point_body]
        rep = lambda x: x.repeat_interleave(c, dim=0)
        self.batch = _Batch(
            rep(torch.as_tensor(self.rotations, dtype=torch.float32)),
            rep(torch.as_tensor(self.translations, dtype=torch.float32)),
            rep(target_points), rep(target_labels), rep(active),
            PointCloudSDF(object_points, object_normals),
        )
        start = np.tile(np.stack(starts), (b, 1))
        self.q = [torch.as_tensor(row, dtype=torch.float32)[None].clone().requires_grad_(True) for row in start]
        self.adams = [torch.optim.Adam([q], lr=cfg.lr) for q in self.q]
        self.iteration = 0
        self.iterations = cfg.iterations
        self.late_from = int(cfg.iterations * cfg.late_fraction)
        self.initial = self.energies()

    def press(self, press_rad: NDArray, mask: NDArray) -> None:
        """Shift each row's joints by ``press_rad`` (rows,) along the closing direction, on the
        joints of ``mask`` (rows, J) bool only (a joint-space correction between iterations;
        Adam's moments are kept)."""
        shift = np.asarray(press_rad, dtype=np.float64).reshape(-1, 1) * np.asarray(mask, dtype=np.float64)
        self.shift_joints(shift * self.base.hand.closing_direction)

    def shift_joints(self, shift_rad: NDArray) -> None:
        """Add ``shift_rad`` (rows, J) to each row's joints (Adam's moments are kept)."""
        shift = torch.as_tensor(np.asarray(shift_rad, dtype=np.float64).reshape(self.n_rows, -1), dtype=torch.float32)
        with torch.no_grad():
            for q, row in zip(self.q, shift):
                q[0] += row

    def move_palm(self, translation_m: NDArray, rotvec_rad: NDArray) -> None:
        """Move each grasp's palm by a palm-frame translation d (grasps, 3) and rotation vector
        w (grasps, 3): ``t <- t + R d``, ``R <- R Exp(w)``; the targets stay fixed on the
        object (re-expressed in the new palm frame). One clone per grasp only."""
        if self.n_clones != 1:
            raise ValueError(f"palm moves need one clone per grasp, this batch has {self.n_clones}")
        d = np.asarray(translation_m, dtype=np.float64).reshape(self.n_grasps, 3)
        w = np.asarray(rotvec_rad, dtype=np.float64).reshape(self.n_grasps, 3)
        bt = self.batch
        bt.targets, exp_w = rotate_targets(bt.targets, d, w)
        self.translations = self.translations + np.einsum("bij,bj->bi", self.rotations, d)
        self.rotations = np.einsum("bij,bjk->bik", self.rotations, exp_w)
        bt.rot = torch.as_tensor(self.rotations, dtype=torch.float32)
        bt.trans = torch.as_tensor(self.translations, dtype=torch.float32)

    @property
    def n_rows(self) -> int:
        return len(self.q)

    @property
    def done(self) -> bool:
        return self.iteration >= self.iterations

    def joints(self, clamp: bool = True) -> torch.Tensor:
        q = torch.cat([q.detach() for q in self.q])
        return torch.minimum(torch.maximum(q, self.base.lower), self.base.upper) if clamp else q

    def energies(self, clamp: bool = False) -> dict[str, torch.Tensor]:
        """Each term per row (no gradient) at the current (optionally clamped) joints."""
        bt = self.batch
        with torch.no_grad():
            return self.base.energies(self.joints(clamp), bt.rot, bt.trans, bt.targets, bt.labels, bt.active, bt.sdf)

    def total(self, energies: dict[str, torch.Tensor], late: bool | None = None) -> torch.Tensor:
        """The default-weighted total energy per row (the plain optimiser's objective)."""
        return self.base._total(energies, self.iteration >= self.late_from if late is None else late)

    def run(self, n: int, weight_scale: NDArray | None = None, lr_scale: NDArray | None = None) -> None:
        """``n`` iterations (fewer at the end of the budget).

        Args:
            weight_scale: (rows, 5) multipliers of the default term weights (order ``TERMS``).
            lr_scale: (rows,) multipliers of the default step size.
        """
        rows = self.n_rows
        ws = torch.ones(rows, len(TERMS)) if weight_scale is None else torch.as_tensor(np.asarray(weight_scale), dtype=torch.float32).reshape(rows, len(TERMS))
        ls = np.ones(rows) if lr_scale is None else np.asarray(lr_scale, dtype=np.float64).reshape(rows)
        weights = self.base.config.weights
        for adam, s in zip(self.adams, ls):
            adam.param_groups[0]["lr"] = float(self.base.config.lr * s)
        bt = self.batch
        for _ in range(min(n, self.iterations - self.iteration)):
            late = self.iteration >= self.late_from
            q = torch.cat(self.q)
            e = self.base.energies(q, bt.rot, bt.trans, bt.targets, bt.labels, bt.active, bt.sdf)
            loss = 0.0
            for j, term in enumerate(TERMS):
                if term in ("spen", "rep") and not late:
                    continue
                loss = loss + (weights[term] * ws[:, j] * e[term]).sum()
            for adam in self.adams:
                adam.zero_grad()
            loss.backward()
            for adam in self.adams:
                adam.step()
            self.iteration += 1

    def result(self) -> OptimisationResult:
        """Clamp, pick each grasp's lowest-energy clone (default weights), as ``optimise``."""
        b, c = self.n_grasps, self.n_clones
        q_final = self.joints(clamp=True)
        final = self.energies(clamp=True)
        initial = self.initial
        total = self.base._total(final, True).reshape(b, c)
        best = total.argmin(dim=1) + torch.arange(b) * c
        pick = lambda d: {t: d[t][best].double().numpy() for t in TERMS}
        joints = q_final[best].double().numpy()
        grasps = [Grasp(self.rotations[i], self.translations[i], joints[i]) for i in range(b)]
        return OptimisationResult(joints, grasps, pick(initial), pick(final))
