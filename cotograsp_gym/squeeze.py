"""The squeeze rule: pregrasp -> grasp -> squeeze joint targets from one grasp.

Position-controlled hands hold nothing if the target is the grasp itself: the fingers stop
where the planner put them and press with no force (0 % success measured without a squeeze,
reference/anchors.md 10). One rule, the same for every planner and both hands:

- **pregrasp** = grasp with every closing joint opened by ``pregrasp_open_rad`` (0.2 rad),
  so the fingers start clear of the surface they are meant to touch;
- **grasp** = the planner's joint vector;
- **squeeze** = grasp with every closing joint driven ``squeeze_torque_nm / kp`` further
  closed, so that a blocked joint presses with ``squeeze_torque_nm`` whatever the hand's
  actuator gain ("squeeze force ~ kp dq", reference/anchors.md 9, BODex#26).

Closing directions come from ``hands/<id>/hand.toml`` ``[squeeze.closing_direction]``
(abduction and thumb-rotation joints are left alone). Targets are clipped to joint limits;
the palm pose is not changed. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.hands import HandSpec


@dataclass(frozen=True)
class SqueezeRule:
    """Parameters of the squeeze rule.

    Attributes:
        pregrasp_open_rad: opening of each closing joint before the approach (0.2 rad: DRO-style
            pregrasp; enough to clear a few mm of finger penetration at a 5 cm lever).
        squeeze_torque_nm: closing torque a blocked joint exerts at the squeeze target
            (0.3 N m: below every finger actuator's force limit, Shadow J1 0.7245 N m; gives
            3-6 N at the fingertip, ~5x the bench protocol's 1 N perturbation at mu 0.6).
        enabled: False gives squeeze = grasp (the ablation).
    """

    pregrasp_open_rad: float = 0.2
    squeeze_torque_nm: float = 0.3
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("pregrasp_open_rad", "squeeze_torque_nm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"SqueezeRule.{name} must be finite and >= 0, got {value!r}")

    def targets(
        self, hand: HandSpec, joint_angles_rad: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Pregrasp, grasp and squeeze joint targets.

        Args:
            hand: the hand.
            joint_angles_rad: (..., n_joints) planned joint vectors.

        Returns:
            pregrasp, grasp, squeeze: each (..., n_joints), within the joint limits.
        """
        q = np.clip(np.asarray(joint_angles_rad, dtype=np.float64), hand.joint_lower_rad, hand.joint_upper_rad)
        direction = hand.closing_direction
        pregrasp = q - self.pregrasp_open_rad * direction
        if self.enabled:
            squeeze = q + (self.squeeze_torque_nm / hand.actuator_kp) * direction
        else:
            squeeze = q.copy()
        lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
        return np.clip(pregrasp, lower, upper), q, np.clip(squeeze, lower, upper)
