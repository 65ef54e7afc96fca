"""Squeeze rules: pregrasp -> grasp -> squeeze joint targets from one planned grasp.

Position-controlled hands hold nothing if the target is the grasp itself: the fingers stop
where the planner put them and press with no force (0 % success measured without a squeeze,
docs/sources.md#mujoco-shake). How the squeeze is made is a protocol choice, and the field does
not agree on it (docs/sources.md#squeeze-rules-field), so it is a named rule:

- ``uniform``: every closing joint is driven ``squeeze_torque_nm / kp`` further closed, so a
  blocked joint presses with ``squeeze_torque_nm`` whatever the hand's actuator gain
  ("squeeze force ~ kp dq", docs/sources.md#squeeze-kp). Fingers that touch nothing
  close too, and may invent contacts the planner never planned.
- ``contact-chain``: the same step, but only on the closing joints of kinematic chains
  (palm -> body) that end in a hand body touching the object at the planned grasp (within
  ``contact_distance_m``); the other fingers hold their planned joints (Dexonomy's choice of
  joints, docs/sources.md#squeeze-rules-field).
- ``contact-normal`` (ours, in the spirit of Dexonomy's ``tau = sum J^T f, dq = tau / kp``):
  each touching body's closest point is pushed along the object's inward normal with a force
  ``w_b * contact_force_n``; the weights w_b >= 0 come from a small non-negative least
  squares that balances the contact wrench (net force and torque about the contacts'
  centroid near zero) while staying close to 1, in place of Dexonomy's contact-force QP; the
  joint step is ``J^T f / kp``, so only joints upstream of touching bodies move, each by what
  its contacts ask.
- ``dexgraspnet``: DexGraspNet's pre-validation push (docs/sources.md#dexgraspnet-validation):
  every hand body closer than ``push_contact_distance_m`` (1 mm) to the object is asked to
  move ``push_distance_m`` (1 mm) along the object's inward normal n at its closest point,
  and the joints take one damped least-squares step on those normal displacements,
  ``dq = A^T (A A^T + lambda^2 I)^-1 d`` (A: one row n^T J per pushed body, J its point
  Jacobian; d: 1 mm each; lambda = ``push_damping_m``); the motion across the normal is
  left free, as in theirs. The pushed joints are the grasp *and* the squeeze target (and,
  with ``pregrasp_open_rad`` 0, the start): DexGraspNet starts its simulation at the pushed
  joints and holds them. Theirs is one gradient step (``q += 500 * grad`` of the squared
  distances to the pushed points, i.e. ``dq = sum_b J_b^T n_b`` with J in m/rad). For pushed
  bodies on separate fingers the two steps point the same way per finger and differ in size
  only: theirs moves a point by ``n^T J J^T n``, which grows with the square of the lever
  arms (2.5 mm for a point 5 cm from its only joint, about 1 cm for a fingertip on a Shadow
  finger), where ours asks every body for 1 mm. Their closest point of a link is the deepest
  of its share of 2,000 points sampled over the hand's surface; ours are MuJoCo's
  geom-distance points. Ours is clipped to the joint limits.
- ``none``: squeeze = grasp (the fingers hold the planned joints).

Every rule opens the pregrasp the same way: every closing joint opened by
``pregrasp_open_rad`` (0 gives no approach: the hand starts at the grasp). Closing directions
come from ``hands/<id>/hand.toml`` ``[squeeze.closing_direction]`` (abduction and
thumb-rotation joints are left alone by ``uniform`` / ``contact-chain``). Targets are clipped
to the joint limits; the palm pose is not changed. A planner may supply its own pregrasp and
squeeze (:attr:`cotograsp_gym.grasp.Grasp.squeeze_joints_rad`); the shake test then uses
those instead. Pure numpy (and scipy's NNLS); the contacts come from
:func:`cotograsp_gym.sim.contacts.planned_contacts`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

from cotograsp_gym.errors import UnknownNameError
from cotograsp_gym.hands.spec import HandSpec
from cotograsp_gym.sim.contacts import CONTACT_DISTANCE_M

# ours: each closing joint opens this far before the approach (a DRO-style pregrasp; enough
# to clear a few mm of finger penetration at a 5 cm lever); the default of every squeeze
# rule and the dexonomy-style planner's pregrasp
PREGRASP_OPEN_RAD = 0.2

SQUEEZE_RULES = ("uniform", "contact-chain", "contact-normal", "dexgraspnet", "none")
CONTACT_RULES = ("contact-chain", "contact-normal", "dexgraspnet")
# DexGraspNet's push (validate_grasps.py thres_cont and dis_move, docs/sources.md#dexgraspnet-validation):
# a link whose closest point is within 1 mm of the object is pushed 1 mm along the normal
DEXGRASPNET_PUSH_CONTACT_DISTANCE_M = 0.001
DEXGRASPNET_PUSH_DISTANCE_M = 0.001
# ours: damping of the push's least-squares step. A body whose joints move it along its
# normal by s metres per radian (|n^T J| = s) moves by s^2 / (s^2 + lambda^2) of what is
# asked (0.96 at s = 2.5 cm, a distal phalanx about its own joint; 0.5 at s = 5 mm), and its
# step is at most push / (2 lambda) = 0.1 rad for the 1 mm push, where the joints barely
# move it along the normal (a fingertip pushed along its own phalanx).
PUSH_DAMPING_M = 0.005
# ours: weight of "stay near w = 1" against "balance the wrench" in the contact-normal NNLS;
# small, so balance wins where it can, large enough that a lone contact keeps a force.
BALANCE_REGULARISER = 0.1
# ours: torques of the balance are divided by the contacts' spread, floored at 1 cm so that
# contacts bunched on one fingertip do not make the torque rows dominate.
MIN_CONTACT_SPREAD_M = 0.01


class UnknownSqueezeRuleError(UnknownNameError):
    kind = "squeeze rule"


@dataclass(frozen=True)
class PlannedContacts:
    """Hand bodies near the object at the planned grasp, one closest point each.

    Attributes:
        points_m: (C, 3) closest points on the hand, world (= object) frame.
        normals: (C, 3) unit directions from the hand point toward the object (the object's
            inward surface normal there).
        distances_m: (C,) signed hand-object distances (negative: penetrating).
        chain_joints: (C, n_joints) bool, the hand joints on each body's chain palm -> body.
        point_jacobians: (C, 3, n_joints) translational Jacobians of the points w.r.t. the
            hand joints (world frame).
    """

    points_m: NDArray[np.float64]
    normals: NDArray[np.float64]
    distances_m: NDArray[np.float64]
    chain_joints: NDArray[np.bool_]
    point_jacobians: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.points_m)

    @property
    def touching_joints(self) -> NDArray[np.bool_]:
        """(n_joints,) joints upstream of at least one touching body."""
        if not len(self):
            return np.zeros(self.chain_joints.shape[1], dtype=bool)
        return self.chain_joints.any(axis=0)

    def balanced_weights(self) -> NDArray[np.float64]:
        """(C,) non-negative force weights that balance the pushing wrench (see module doc).

        Minimises ``|sum_b w_b g_b|^2 + r |w - 1|^2`` over w >= 0, with g_b = [n_b,
        (p_b - centroid) x n_b / spread] and r = :data:`BALANCE_REGULARISER`.
        """
        count = len(self)
        if count == 0:
            return np.zeros(0)
        centroid = self.points_m.mean(axis=0)
        arms = self.points_m - centroid
        spread = max(MIN_CONTACT_SPREAD_M, float(np.sqrt((arms**2).sum(axis=1).mean())))
        wrench = np.concatenate([self.normals, np.cross(arms, self.normals) / spread], axis=1)  # (C, 6)
        root = np.sqrt(BALANCE_REGULARISER)
        matrix = np.concatenate([wrench.T, root * np.eye(count)])  # (6 + C, C)
        target = np.concatenate([np.zeros(6), root * np.ones(count)])
        weights, _ = nnls(matrix, target)
        return weights

    def push_step_rad(self, contact_distance_m: float, push_m: float, damping_m: float) -> NDArray[np.float64]:
        """(n_joints,) the ``dexgraspnet`` rule's joint step (see the module doc): the damped
        least-squares step that moves each body closer than ``contact_distance_m`` (strictly)
        by ``push_m`` along its normal, damping ``damping_m``."""
        n_joints = self.chain_joints.shape[1]
        near = self.distances_m < contact_distance_m
        if not near.any():
            return np.zeros(n_joints)
        # (C, n_joints): how each joint moves each pushed point along its normal, m/rad
        rows = np.einsum("ci,cij->cj", self.normals[near], self.point_jacobians[near])
        gram = rows @ rows.T + damping_m**2 * np.eye(len(rows))
        return rows.T @ np.linalg.solve(gram, np.full(len(rows), push_m))

    def pushing_torque_nm_per_n(self) -> NDArray[np.float64]:
        """(n_joints,) joint torques sum_b J_b^T (w_b n_b) of one newton per unit weight."""
        if not len(self):
            return np.zeros(self.chain_joints.shape[1])
        forces = self.balanced_weights()[:, None] * self.normals  # (C, 3)
        return np.einsum("cij,ci->j", self.point_jacobians, forces)


def check_squeeze_rule(rule: str) -> str:
    """``rule`` if it names a squeeze rule, else :class:`UnknownSqueezeRuleError`."""
    if rule not in SQUEEZE_RULES:
        raise UnknownSqueezeRuleError(rule, SQUEEZE_RULES)
    return rule


@dataclass(frozen=True)
class SqueezeRule:
    """One squeeze rule and its numbers.

    Attributes:
        rule: one of :data:`SQUEEZE_RULES`.
        pregrasp_open_rad: opening of each closing joint before the approach
            (:data:`PREGRASP_OPEN_RAD`; 0 = no approach, as the authors' Isaac protocol).
        squeeze_torque_nm: closing torque a blocked joint exerts at the squeeze target of
            ``uniform`` / ``contact-chain`` (0.3 N m: below every finger actuator's force
            limit, Shadow J1 0.7245 N m; gives 3-6 N at the fingertip, ~5x the bench
            protocol's 1 N perturbation at mu 0.6).
        contact_distance_m: a hand body closer than this to the object at the planned grasp
            touches it (:data:`cotograsp_gym.sim.contacts.CONTACT_DISTANCE_M`, the
            classifier's: the authors' code's contact threshold, docs/sources.md#ref-tc).
        contact_force_n: push per touching body of ``contact-normal`` at weight 1 (10 N:
            Dexonomy scales its QP forces, pressure <= 1, by 10, docs/sources.md#squeeze-rules-field; on the hand-made test grasps SR rose from 3 N to 10 N and no further at 30 N,
            where the actuators' force limits bind).
        push_contact_distance_m: ``dexgraspnet``: a body closer than this is pushed
            (:data:`DEXGRASPNET_PUSH_CONTACT_DISTANCE_M`, 1 mm).
        push_distance_m: ``dexgraspnet``: how far each such body is asked to move along the
            inward normal (:data:`DEXGRASPNET_PUSH_DISTANCE_M`, 1 mm).
        push_damping_m: ``dexgraspnet``: damping of the least-squares step
            (:data:`PUSH_DAMPING_M`).
    """

    rule: str = "uniform"
    pregrasp_open_rad: float = PREGRASP_OPEN_RAD
    squeeze_torque_nm: float = 0.3
    contact_distance_m: float = CONTACT_DISTANCE_M
    contact_force_n: float = 10.0
    push_contact_distance_m: float = DEXGRASPNET_PUSH_CONTACT_DISTANCE_M
    push_distance_m: float = DEXGRASPNET_PUSH_DISTANCE_M
    push_damping_m: float = PUSH_DAMPING_M

    def __post_init__(self) -> None:
        check_squeeze_rule(self.rule)
        for name in ("pregrasp_open_rad", "squeeze_torque_nm", "contact_distance_m", "contact_force_n",
                     "push_contact_distance_m", "push_distance_m", "push_damping_m"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"SqueezeRule.{name} must be finite and >= 0, got {value!r}")

    @property
    def needs_contacts(self) -> bool:
        """Whether :meth:`targets` needs the planned contacts."""
        return self.rule in CONTACT_RULES

    @property
    def contact_read_distance_m(self) -> float:
        """How far from the object the planned contacts must be read for this rule: the
        touching distance, or for ``dexgraspnet`` the push's where that is farther."""
        if self.rule == "dexgraspnet":
            return max(self.contact_distance_m, self.push_contact_distance_m)
        return self.contact_distance_m

    def targets(
        self,
        hand: HandSpec,
        joint_angles_rad: NDArray[np.float64],
        contacts: PlannedContacts | None = None,
        kp: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Pregrasp, grasp and squeeze joint targets.

        Args:
            hand: the hand.
            joint_angles_rad: (..., n_joints) planned joint vectors; one (n_joints,) vector
                for the contact rules.
            contacts: the planned grasp's contacts (the contact rules need them).
            kp: (n_joints,) actuator stiffness of the scene, N m / rad (default: the hand's).

        Returns:
            pregrasp, grasp, squeeze: each like ``joint_angles_rad``, within the joint limits;
            the grasp is the planned vector clipped, or for ``dexgraspnet`` the pushed one.
        """
        lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
        q = np.clip(np.asarray(joint_angles_rad, dtype=np.float64), lower, upper)
        kp = hand.actuator_kp if kp is None else np.asarray(kp, dtype=np.float64)
        direction = hand.closing_direction
        if self.needs_contacts:
            if contacts is None:
                raise ValueError(f"squeeze rule {self.rule!r} needs the planned grasp's contacts")
            if q.shape != (hand.n_joints,):
                raise ValueError(f"squeeze rule {self.rule!r} takes one (n_joints,) grasp, got {q.shape}")
        if self.rule == "uniform":
            squeeze = q + (self.squeeze_torque_nm / kp) * direction
        elif self.rule == "contact-chain":
            squeeze = q + (self.squeeze_torque_nm / kp) * direction * contacts.touching_joints
        elif self.rule == "contact-normal":
            squeeze = q + self.contact_force_n * contacts.pushing_torque_nm_per_n() / kp
        elif self.rule == "dexgraspnet":  # the pushed joints are the grasp, its start and its hold
            q = np.clip(q + contacts.push_step_rad(self.push_contact_distance_m, self.push_distance_m,
                                                   self.push_damping_m), lower, upper)
            squeeze = q.copy()
        else:
            squeeze = q.copy()
        pregrasp = q - self.pregrasp_open_rad * direction
        return np.clip(pregrasp, lower, upper), q, np.clip(squeeze, lower, upper)
