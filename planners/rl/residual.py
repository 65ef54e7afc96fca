"""The *residual* refinement action: palm pose, per-digit closing and per-digit squeeze
on top of the optimiser's step.

The 7-D step action of :mod:`cotograsp_gym.planners.rl.refine_env` (term weights, step size, press) cannot
reach where the requested type is lost (the headroom measurement of
``results/reference/rl_headroom/``): the proposal's palm pose and contact set, and the squeeze.
This action adds, per step and per row:

=====================  ============  ==============================================================
slice                  size          meaning (a in [-1, 1])
=====================  ============  ==============================================================
``[0:7]``              7             the step action (weights ``4**a``, step size ``2**a``, press)
``[7:10]``             3             palm translation, palm frame: ``a * PALM_STEP_M`` per step
``[10:13]``            3             palm rotation vector, palm frame: ``a * PALM_STEP_RAD`` per step
``[13:13+D]``          D digits      closing offset of each digit's closing joints:
                                     ``a * DIGIT_STEP_RAD`` per step along the closing direction
``[13+D:13+2D]``       D digits      squeeze of each digit (read from the *last* step's action):
                                     0 the protocol's rule, -1 the digit holds its planned joints,
                                     +1 the rule's target plus one more uniform squeeze step
=====================  ============  ==============================================================

D = ``len(hand.digits)`` (the palm's child chains, :attr:`cotograsp_gym.hands.spec.HandSpec.digits`:
5 Shadow, 4 Allegro), so Shadow's action is 23-D and Allegro's 21-D. ``a = 0`` is exactly the
plain optimiser and the protocol's squeeze (the palm and joint shifts are skipped and the grasp
carries no planner squeeze; ``tests/test_rl_residual.py``).

The palm moves after each step's iterations (like press): ``R <- R Exp(w)``, ``t <- t + R d``;
the contact targets stay where they are *on the object* (their palm-frame coordinates are
re-expressed), so the optimiser keeps pulling the zones to the same surface points from the new
pose. Adam's moments are kept.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cotograsp_gym import validation
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.pipeline.optimiser import TERMS

# The action layouts of CoToGraspRefine-v0 (cotograsp_gym.planners.rl.refine_env re-exports them):
N_ACTION = len(TERMS) + 1  # the five term weights and the step size (the 6-D action)
N_ACTION_PRESS = N_ACTION + 1  # + press (the 7-D action)

# Per-step bounds (15 steps per episode, refine_env.ITERATIONS_PER_STEP = 5 of 75 iterations):
# 0.002 m/step -> at most 3 cm over an episode = 2x the palm's planned clearance (planning.toml
# palm_offset_m, 1.5 cm): the palm can reach the surface or back off by one clearance.
PALM_STEP_M = 0.002
# 0.01 rad/step -> at most 0.15 rad (8.6 deg) = 1.8 cm at the fingertips (grasp.DEFAULT_HAND_REACH_M
# 0.12 m): the same order as the translation bound.
PALM_STEP_RAD = 0.01
# 0.02 rad/step -> at most 0.3 rad over an episode: the free-finger opening measured before
# (planners/rl/README.md, -0.3 rad) and more than the pregrasp opening (squeeze.py, 0.2 rad), so a
# digit can be taken off the object.
DIGIT_STEP_RAD = 0.02
ACTION_TOLERANCE = 1e-6  # float noise above |a| = 1 that is clipped, not refused (as cotograsp_gym.grasp)

PALM_SLICE = slice(N_ACTION_PRESS, N_ACTION_PRESS + 6)


def n_residual_action(n_digits: int) -> int:
    """Size of the residual action for a hand with ``n_digits`` digits: 7 + 6 + 2 D."""
    return N_ACTION_PRESS + 6 + 2 * int(n_digits)


def check_actions(
    action, n_action: int, name: str = "action", rows: int | None = None, single: bool = False
) -> NDArray[np.float64]:
    """(rows, n_action) float64 actions in [-1, 1] (float noise up to 1e-6 clipped).

    Args:
        action: (n_action,) one action, or (rows, n_action) actions (real numbers:
            :func:`cotograsp_gym.validation.real_array`).
        rows: the number of rows required, as a (rows, n_action) array (None: any number,
            or one (n_action,) action).
        single: exactly one action of shape (n_action,) (the refinement env's step), not a
            (1, n_action) row.

    Raises:
        InvalidArgumentError (a ValueError): complex, bool, string, object or ragged input,
            or a wrong shape (a flat (rows * n_action,) vector is not rows actions).
        ValueError: a NaN / inf / out-of-range entry: names the first bad value, its index
            and the valid range.
    """
    if single:
        a = validation.real_array(name, action, (n_action,))[None]
    elif rows is not None:
        a = validation.real_array(name, action, (rows, n_action))
    else:
        a = validation.real_array(name, action, ("rows", n_action) if np.ndim(action) != 1 else ("n",))
        if a.ndim == 1:
            if len(a) != n_action:
                raise validation.InvalidArgumentError(
                    f"{name} must have shape ({n_action},) or (rows, {n_action}) ({n_action} entries per row), got {a.shape}"
                )
            a = a[None]
    if a.size == 0:
        raise validation.InvalidArgumentError(f"{name} must have at least one row of {n_action} entries, got shape {a.shape}")
    bad = np.argwhere(~np.isfinite(a) | (np.abs(a) > 1.0 + ACTION_TOLERANCE))
    if len(bad):
        row, col = (int(i) for i in bad[0])
        raise ValueError(f"{name}[{row}, {col}] = {float(a[row, col])!r} is outside the valid range [-1, 1] "
                         f"({len(bad)} bad entries; NaN and inf are refused)")
    return np.clip(a, -1.0, 1.0)


class ResidualAction:
    """Decodes and applies the residual action of one hand (see the module docstring).

    Args:
        hand: the :class:`HandSpec`.
    """

    def __init__(self, hand):
        self.hand = hand
        self.digit_names = tuple(hand.digits)
        self.n_digits = len(self.digit_names)
        self.n_action = n_residual_action(self.n_digits)
        mask = np.zeros((self.n_digits, hand.n_joints))
        for d, joints in enumerate(hand.digits.values()):
            mask[d, list(joints)] = 1.0
        self.digit_mask = mask  # (D, J) 1 on the digit's joints
        self.closing = np.asarray(hand.closing_direction, dtype=np.float64)  # (J,)
        self.digit_slice = slice(PALM_SLICE.stop, PALM_SLICE.stop + self.n_digits)
        self.squeeze_slice = slice(self.digit_slice.stop, self.digit_slice.stop + self.n_digits)

    def template_digits(self, drives: NDArray[np.bool_], zones) -> NDArray[np.bool_]:
        """(D,) digits with a joint that moves one of ``zones`` (``drives``: (J, Z + 1) from
        :func:`cotograsp_gym.planners.rl.stepper.joints_moving_zones`). Palm zones move with no digit."""
        moving = drives[:, [int(z) for z in zones]].any(axis=1)  # (J,)
        return (self.digit_mask > 0).T[moving].any(axis=0) if moving.any() else np.zeros(self.n_digits, dtype=bool)

    def apply_step(self, stepper, action: NDArray[np.float64]) -> None:
        """After a step's iterations: move each row's palm and shift its digits' closing joints.

        Args:
            stepper: a :class:`cotograsp_gym.planners.rl.stepper.SteppedOptimiser` with one clone per grasp.
            action: (rows, n_action) checked actions.
        """
        palm = action[:, PALM_SLICE]
        if np.any(palm != 0.0):
            stepper.move_palm(palm[:, :3] * PALM_STEP_M, palm[:, 3:] * PALM_STEP_RAD)
        digits = action[:, self.digit_slice]
        if np.any(digits != 0.0):
            shift = (digits * DIGIT_STEP_RAD) @ self.digit_mask * self.closing  # (rows, J)
            stepper.shift_joints(shift)

    def squeeze_joints(self, squeeze_a: NDArray[np.float64], planned_rad: NDArray[np.float64],
                       rule_squeeze_rad: NDArray[np.float64], uniform_step_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """(J,) squeeze targets of one grasp from its (D,) squeeze action.

        Per joint of digit d: ``rule + min(a_d, 0) (rule - planned) + max(a_d, 0) step``, with
        ``rule`` the protocol's squeeze target (J,), ``planned`` the grasp's joints (J,) and
        ``step`` (J,) one uniform squeeze step along the closing direction (torque / kp).
        Joints outside every digit keep the rule's target.
        """
        per_joint = np.asarray(squeeze_a, dtype=np.float64) @ self.digit_mask  # (J,)
        rule = np.asarray(rule_squeeze_rad, dtype=np.float64)
        return rule + np.minimum(per_joint, 0.0) * (rule - planned_rad) + np.maximum(per_joint, 0.0) * uniform_step_rad

    def with_squeeze(self, grasp: Grasp, squeeze_a: NDArray[np.float64], shake) -> Grasp:
        """``grasp`` carrying the squeeze of ``squeeze_a`` (D,) under ``shake`` (the scoring
        engine's :class:`cotograsp_gym.sim.shake.ShakeTest`); the grasp itself where every
        entry is 0 (the protocol's own squeeze)."""
        squeeze_a = np.asarray(squeeze_a, dtype=np.float64)
        if not np.any(squeeze_a != 0.0):
            return grasp
        _, planned, rule = shake.joint_targets(grasp)
        step = shake.squeeze.squeeze_torque_nm / shake.kp * self.closing
        return grasp.with_targets(None, self.squeeze_joints(squeeze_a, planned, rule, step))


def rotate_targets(targets: torch.Tensor, translation_m: NDArray, rotvec_rad: NDArray) -> tuple[torch.Tensor, NDArray]:
    """Object-fixed targets after a palm move ``t += R d``, ``R <- R Exp(w)``.

    Args:
        targets: (rows, K, 3) palm-frame targets.
        translation_m: (rows, 3) palm-frame translation d.
        rotvec_rad: (rows, 3) palm-frame rotation vector w.

    Returns:
        (rows, K, 3) targets in the new palm frame, and the (rows, 3, 3) rotations Exp(w).
    """
    exp_w = Rotation.from_rotvec(np.asarray(rotvec_rad, dtype=np.float64)).as_matrix()  # (rows, 3, 3)
    d = torch.as_tensor(np.asarray(translation_m), dtype=targets.dtype)[:, None]
    # p' = Exp(w)^T (p - d): as row vectors (p - d) @ Exp(w)
    return torch.einsum("bki,bij->bkj", targets - d, torch.as_tensor(exp_w, dtype=targets.dtype)), exp_w
