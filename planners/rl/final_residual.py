"""The *final residual*: one bounded correction of a finished grasp, chosen by a policy.

The CoToGrasp planner's output (palm pose, joints and its own squeeze targets) is corrected
once, after its optimiser and its verification, by an action of ``6 + 2 D`` numbers in
[-1, 1] (D = ``len(hand.digits)``: 5 Shadow -> 16-D, 4 Allegro -> 14-D):

=====================  ============  ==============================================================
slice                  size          meaning (a in [-1, 1])
=====================  ============  ==============================================================
``[0:3]``              3             palm translation in the palm frame: ``a * PALM_SHIFT_M``
``[3:6]``              3             palm rotation vector in the palm frame: ``a * PALM_TURN_RAD``
``[6:6+D]``            D             closing offset of each digit's closing joints:
                                     ``a * DIGIT_CLOSE_RAD`` along the closing direction (the
                                     grasp's squeeze and pregrasp targets move with the joints)
``[6+D:6+2D]``         D             squeeze of each digit: 0 keeps the grasp's squeeze, -1 the digit
                                     holds its planned joints, +1 one more uniform squeeze step
                                     (:meth:`cotograsp_gym.planners.rl.residual.ResidualAction.squeeze_joints`)
=====================  ============  ==============================================================

``a = 0`` returns the grasp itself (tested), so the correction is a residual on a planner that
works and the comparison with it is exact. The same channels as the per-step residual action
(:mod:`cotograsp_gym.planners.rl.residual`) whose headroom the RL README measured, applied once at
the end: an episode is one decision and one shake test, about 0.1 s on one core instead of 15
optimiser steps, which is what lets PPO see thousands of CoToGrasp grasps on two cores.

:class:`GraspFeatures` is what the policy sees of a grasp before any physics: the joints, how
far each zone and each digit is from the observed surface (signed, from the points' normals),
how deep each digit is inside, the palm's clearance, the grasp's own squeeze per digit, the
requested template's zones, and the object's centre and extent in the palm frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF
from cotograsp_gym.planners.rl.residual import ResidualAction, check_actions
from cotograsp_gym.topology import TopologyConfig, classify, tversky

# ours: a third of the palm's planned clearance (planning.toml palm_offset_m, 1.5 cm). The fingers
# do not move with a post-hoc palm shift, so a larger one pushes the digits that touch through the
# surface; 5 mm is also the distance under which a zone counts as touching (sim/planned_contacts).
PALM_SHIFT_M = 0.005
# ours: 0.05 rad = 6 mm at the hand's 12 cm reach (grasp.DEFAULT_HAND_REACH_M), the order of the shift
PALM_TURN_RAD = 0.05
# ours: the scale of the per-step action's press / digit channels over an episode (residual.py:
# press +0.1 rad is where a constant press started to cost holds, planners/rl/README.md)
DIGIT_CLOSE_RAD = 0.1

# the squeeze rules' closing torque at a blocked joint (cotograsp_gym.sim.squeeze.SqueezeRule's default)
SQUEEZE_TORQUE_NM = 0.3
GAP_SCALE_M = 0.01  # ours: features in centimetres
GAP_CLIP = (-2.0, 3.0)  # ours: -2 cm (deep inside) .. 3 cm (clear of the surface): beyond is "far"
LENGTH_SCALE_M = 0.1  # ours: object centre / extent in decimetres, as the refinement observation
SQUEEZE_SCALE_RAD = 0.1  # ours: a squeeze target 0.1 rad past the planned joints reads 1


CHANNELS = ("palm", "digits", "squeeze")  # the action's three parts, in order


def n_final_action(n_digits: int) -> int:
    """Size of the final residual action of a hand with ``n_digits`` digits: 6 + 2 D."""
    return 6 + 2 * int(n_digits)


class FinalResidual:
    """Applies the final residual action of one hand (see the module docstring).

    Args:
        hand: hand id or :class:`HandSpec`.
    """

    def __init__(self, hand: str | HandSpec):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        self.step_residual = ResidualAction(self.hand)  # the digit mask and the squeeze formula
        self.n_digits = self.step_residual.n_digits
        self.n_action = n_final_action(self.n_digits)
        self.digit_slice = slice(6, 6 + self.n_digits)
        self.squeeze_slice = slice(6 + self.n_digits, 6 + 2 * self.n_digits)
        self.squeeze_step_rad = SQUEEZE_TORQUE_NM / np.asarray(self.hand.actuator_kp) * self.step_residual.closing  # (J,)

    def channel_mask(self, channels) -> NDArray[np.float64]:
        """(n_action,) 1 on the entries of ``channels`` (a subset of :data:`CHANNELS`), 0 elsewhere: a
        policy trained with some channels off has those entries zeroed wherever it is applied.

        Raises:
            ValueError: an unknown channel, naming the valid ones.
        """
        channels = list(channels)
        bad = [c for c in channels if c not in CHANNELS]
        if bad or not channels:
            raise ValueError(f"unknown or no final-residual channels {bad or channels}; valid: {', '.join(CHANNELS)}")
        mask = np.zeros(self.n_action)
        for name, part in zip(CHANNELS, (slice(0, 6), self.digit_slice, self.squeeze_slice)):
            if name in channels:
                mask[part] = 1.0
        return mask

    def check(self, actions, rows: int | None = None, single: bool = False) -> NDArray[np.float64]:
        """(rows, n_action) checked actions (NaN, inf and |a| > 1 refused, naming the entry);
        ``single``: exactly one (n_action,) action."""
        return check_actions(actions, self.n_action, "final residual action", rows=rows, single=single)

    def apply(self, grasp: Grasp, action) -> Grasp:
        """``grasp`` corrected by one (n_action,) ``action``; the grasp itself where a = 0.

        The squeeze channel starts from the grasp's own squeeze targets, or where it carries none
        from the uniform rule's (the planned joints plus one step); a step is
        ``SQUEEZE_TORQUE_NM / kp`` along each joint's closing direction (the hand's actuator gains).

        Args:
            grasp: the planned grasp (object frame).
            action: (n_action,) in [-1, 1].
        """
        a = self.check(action, single=True)[0]
        if not np.any(a != 0.0):
            return grasp
        rotation, translation = np.asarray(grasp.rotation), np.asarray(grasp.translation_m)
        palm = a[:6]
        if np.any(palm != 0.0):
            translation = translation + rotation @ (palm[:3] * PALM_SHIFT_M)
            rotation = rotation @ Rotation.from_rotvec(palm[3:] * PALM_TURN_RAD).as_matrix()
        lower, upper = self.hand.joint_lower_rad, self.hand.joint_upper_rad
        shift = (a[self.digit_slice] * DIGIT_CLOSE_RAD) @ self.step_residual.digit_mask * self.step_residual.closing  # (J,)

        def moved(q):
            return None if q is None else np.clip(np.asarray(q) + shift, lower, upper)

        corrected = Grasp(rotation, translation, moved(grasp.joint_angles_rad), moved(grasp.pregrasp_joints_rad),
                          moved(grasp.squeeze_joints_rad))
        squeeze_a = a[self.squeeze_slice]
        if not np.any(squeeze_a != 0.0):
            return corrected
        planned = np.asarray(corrected.joint_angles_rad)
        base = planned + self.squeeze_step_rad if corrected.squeeze_joints_rad is None else np.asarray(corrected.squeeze_joints_rad)
        targets = self.step_residual.squeeze_joints(squeeze_a, planned, base, self.squeeze_step_rad)
        return corrected.with_targets(corrected.pregrasp_joints_rad, np.clip(targets, lower, upper))


def _digit_of_bodies(hand: HandSpec, body_names: Sequence[str]) -> NDArray[np.int64]:
    """(n_bodies,) digit index of each kinematics body (-1: the palm and bodies on no digit)."""
    model = hand.standalone_model
    roots = {hand.model_name(name): d for d, name in enumerate(hand.digits)}
    out = np.full(len(body_names), -1, dtype=np.int64)
    for index, name in enumerate(body_names):
        body = model.body(hand.model_name(name)).id
        while body > 0:
            if model.body(body).name in roots:
                out[index] = roots[model.body(body).name]
                break
            body = int(model.body_parentid[body])
    return out


class GraspFeatures:
    """The policy's observation of a planned grasp (see the module docstring).

    ``size = J + 2 Z + 3 D + 1 + 6 + 2`` (Shadow 22 + 44 + 15 + 7 + 2 = 90, Allegro 16 + 40 + 12 + 7 + 2 = 77);
    the last two are the planner's own contact estimate of the grasp
    (:meth:`cotograsp_gym.planners.pipeline.optimiser.JointOptimiser.contact_zones`, what CoToGrasp's
    verification ranks by): whether its label is the requested topology, and its Tversky score
    against the requested template.

    Args:
        hand: hand id or :class:`HandSpec`.
    """

    def __init__(self, hand: str | HandSpec):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        self.kinematics = hand_kinematics(self.hand.id)
        self.spheres = HandSpheres(self.kinematics)
        self.handprint = load_handprint(self.hand, "learning")
        digit_of_body = _digit_of_bodies(self.hand, self.kinematics.body_names)
        self.sphere_digit = digit_of_body[self.spheres.body_index.numpy()]  # (S,)
        self.n_digits = len(self.hand.digits)
        self.step_residual = ResidualAction(self.hand)
        from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig

        self.estimator = JointOptimiser(self.hand, OptimiserConfig(clones=1))  # its contact estimate only

    @property
    def size(self) -> int:
        return self.hand.n_joints + 2 * self.hand.n_zones + 3 * self.n_digits + 1 + 6 + 2

    def __call__(self, grasps: Sequence[Grasp], points, normals, topologies: Sequence[str]) -> NDArray[np.float32]:
        """(B, size) float32 features of B grasps of one object.

        Args:
            grasps: B planned grasps (object frame).
            points: (M, 3) the observed surface points the planner saw (object frame).
            normals: (M, 3) their outward unit normals.
            topologies: B requested topology ids.
        """
        hand = self.hand
        b = len(grasps)
        q = np.stack([g.joint_angles_rad for g in grasps])  # (B, J)
        rotations = np.stack([g.rotation for g in grasps])  # (B, 3, 3)
        translations = np.stack([g.translation_m for g in grasps])  # (B, 3)
        lo, hi = hand.joint_lower_rad, hand.joint_upper_rad
        q_norm = 2.0 * (q - lo) / np.maximum(hi - lo, 1e-6) - 1.0
        sdf = PointCloudSDF(np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64))
        r = torch.as_tensor(rotations, dtype=torch.float32)
        t = torch.as_tensor(translations, dtype=torch.float32)
        with torch.no_grad():
            qt = torch.as_tensor(q, dtype=torch.float32)
            hp_points, _ = self.kinematics.pose_handprint(qt, self.handprint)  # (B, N, 3) palm frame
            hp_gap = sdf(torch.einsum("bij,bnj->bni", r, hp_points) + t[:, None]).double().numpy()  # (B, N)
            centres = self.spheres.posed(qt)  # (B, S, 3)
            sphere_gap = (sdf(torch.einsum("bij,bnj->bni", r, centres) + t[:, None]) - self.spheres.radii).double().numpy()
        zone_gap = np.full((b, hand.n_zones), GAP_CLIP[1])
        for z in range(1, hand.n_zones + 1):
            members = self.handprint.zone == z
            if members.any():
                zone_gap[:, z - 1] = hp_gap[:, members].min(axis=1) / GAP_SCALE_M
        template = np.zeros((b, hand.n_zones))
        for row, topology in enumerate(topologies):
            template[row, [int(z) - 1 for z in hand.template_zones(topology)]] = 1.0
        digit_gap = np.full((b, self.n_digits), GAP_CLIP[1])
        digit_depth = np.zeros((b, self.n_digits))
        for d in range(self.n_digits):
            members = self.sphere_digit == d
            if members.any():
                digit_gap[:, d] = sphere_gap[:, members].min(axis=1) / GAP_SCALE_M
                digit_depth[:, d] = np.maximum(-sphere_gap[:, members], 0.0).sum(axis=1) / GAP_SCALE_M
        palm_members = self.sphere_digit < 0
        palm_gap = sphere_gap[:, palm_members].min(axis=1, keepdims=True) / GAP_SCALE_M if palm_members.any() else np.full((b, 1), GAP_CLIP[1])
        squeeze = np.zeros((b, self.n_digits))
        mask = self.step_residual.digit_mask  # (D, J)
        for row, g in enumerate(grasps):
            if g.squeeze_joints_rad is not None:
                delta = (np.asarray(g.squeeze_joints_rad) - q[row]) * self.step_residual.closing  # (J,)
                squeeze[row] = (mask @ delta) / np.maximum(mask.sum(axis=1), 1.0) / SQUEEZE_SCALE_RAD
        p = np.asarray(points, dtype=np.float64)
        local = np.einsum("bji,bnj->bni", rotations, p[None] - translations[:, None])  # (B, M, 3) palm frame
        centre = local.mean(axis=1) / LENGTH_SCALE_M
        extent = (local.max(axis=1) - local.min(axis=1)) / 2.0 / LENGTH_SCALE_M
        from cotograsp_gym.planners.pipeline.candidates import unit_normals

        estimate = np.zeros((b, 2))  # as CoToGrasp's verification reads its grasps
        zones = self.estimator.contact_zones(q, rotations, translations, p, unit_normals(normals))
        config = TopologyConfig()
        for row, (achieved, topology) in enumerate(zip(zones, topologies)):
            estimate[row, 0] = float(classify(achieved, hand.library, config).label == topology)
            estimate[row, 1] = tversky(achieved, hand.library[topology], config.alpha, config.beta)
        features = np.concatenate([
            q_norm, np.clip(zone_gap, *GAP_CLIP), template, np.clip(digit_gap, *GAP_CLIP), np.clip(digit_depth, 0.0, 5.0),
            np.clip(palm_gap, *GAP_CLIP), np.clip(squeeze, -5.0, 5.0), centre, extent, estimate,
        ], axis=1)
        return np.nan_to_num(features, nan=0.0, posinf=GAP_CLIP[1], neginf=GAP_CLIP[0]).astype(np.float32)
