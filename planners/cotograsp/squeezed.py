"""The paper's squeezed configuration Q_s* (supp. J), supplied by the planner with its grasp.

The paper executes a grasp by moving the fingers linearly from the optimised Q* to a
squeezed configuration Q_s*, "computed such as finger links involved in the grasps are closer
to the object's center of mass" (as DRO-Grasp and Dexonomy). Ours: every template zone the
grasp targets (the requested topology's zones) that sits on a finger link gives one point,
the mean of that zone's handprint points on the link; each point should move
``squeeze_step_m`` toward the object's centre; the joint step is the damped least-squares
solution of the stacked point Jacobians, ``dq = J^T (J J^T + lambda I)^-1 d``, so only the
joints upstream of those links move. Palm zones give nothing (the palm pose is fixed).

The step is a position squeeze (BODex's "about 1 cm into the object along the normal",
docs/sources.md#squeeze-rules-field), not a force: what the fingers press with then
depends on each protocol's actuator gains. Kinematics on the hand's standalone MuJoCo model
(palm frame = world frame).
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.handprint import load_handprint

# BODex squeezes each contact ~1 cm beyond the surface (docs/sources.md#squeeze-rules-field)
SQUEEZE_STEP_M = 0.01
# ours: Tikhonov damping of the least squares, m^2; keeps dq bounded near singular poses
# (a straight finger) at a ~1 mm cost in reached displacement for typical 5 cm levers
DAMPING_M2 = 1e-4


class BarycentreSqueeze:
    """Q_s* for grasps of one hand.

    Args:
        hand: the hand.
        squeeze_step_m: how far each involved zone point is moved toward the centre.
    """

    def __init__(self, hand: HandSpec, squeeze_step_m: float = SQUEEZE_STEP_M):
        if not np.isfinite(squeeze_step_m) or squeeze_step_m < 0:
            raise ValueError(f"squeeze_step_m must be finite and >= 0, got {squeeze_step_m!r}")
        self.hand = hand
        self.squeeze_step_m = float(squeeze_step_m)
        self.model = hand.standalone_model
        self.data = mujoco.MjData(self.model)
        self._jacp = np.zeros((3, self.model.nv))

    @cached_property
    def zone_points(self) -> dict[int, list[tuple[int, NDArray[np.float64]]]]:
        """zone -> [(body id in the standalone model, mean zone point in that body's frame)]
        for every finger body carrying part of the zone (palm excluded)."""
        handprint = load_handprint(self.hand, kind="dense")
        palm = handprint.body_names[0]
        found: dict[int, list[tuple[int, NDArray[np.float64]]]] = {}
        for zone in np.unique(handprint.zone):
            if zone == 0:
                continue
            for b, name in enumerate(handprint.body_names):
                if name == palm:
                    continue
                mask = (handprint.zone == zone) & (handprint.body_index == b)
                if mask.any():
                    body = self.model.body(self.hand.model_name(name)).id
                    found.setdefault(int(zone), []).append((body, handprint.points_body_m[mask].mean(axis=0)))
        return found

    def squeezed_joints(
        self, grasp: Grasp, zones, centre_m: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Q_s* (n_joints,) of one grasp, within the joint limits.

        Args:
            grasp: the planned grasp (palm pose in the object frame, joints Q*).
            zones: the zones the grasp targets (the requested template's).
            centre_m: (3,) the object's centre in the object frame.
        """
        model, data = self.model, self.data
        q = np.clip(grasp.joint_angles_rad, self.hand.joint_lower_rad, self.hand.joint_upper_rad)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        centre_palm = grasp.rotation.T @ (np.asarray(centre_m, dtype=np.float64) - grasp.translation_m)
        rows, wanted = [], []
        for zone in sorted(set(int(z) for z in zones)):
            for body, local in self.zone_points.get(zone, []):
                point = data.xpos[body] + data.xmat[body].reshape(3, 3) @ local
                toward = centre_palm - point
                distance = np.linalg.norm(toward)
                if distance < 1e-9:
                    continue
                mujoco.mj_jac(model, data, self._jacp, None, point, body)
                rows.append(self._jacp.copy())
                wanted.append(self.squeeze_step_m * toward / distance)
        if not rows:
            return q.copy()
        jacobian = np.concatenate(rows)  # (3 P, n_joints)
        displacement = np.concatenate(wanted)  # (3 P,)
        gram = jacobian @ jacobian.T + DAMPING_M2 * np.eye(len(jacobian))
        step = jacobian.T @ np.linalg.solve(gram, displacement)
        return np.clip(q + step, self.hand.joint_lower_rad, self.hand.joint_upper_rad)

    def supply(self, grasp: Grasp, zones, centre_m: NDArray[np.float64]) -> Grasp:
        """``grasp`` carrying Q_s* as its planner-supplied squeeze (pregrasp left to the
        protocol)."""
        return grasp.with_targets(grasp.pregrasp_joints_rad, self.squeezed_joints(grasp, zones, centre_m))


# ours: the closing step of the template's chains is the env's contact-chain step,
# squeeze_torque_nm / kp with SqueezeRule's default 0.3 N m (cotograsp_gym.sim.squeeze)
TEMPLATE_SQUEEZE_TORQUE_NM = 0.3
# ours: non-template digits open by the env's pregrasp opening, 0.2 rad (SqueezeRule), about
# 1 cm of clearance at a 5 cm lever
RETRACT_RAD = 0.2


class TemplateChainSqueeze:
    """A squeeze that closes only the template's digits and opens the others (ours).

    The env's ``contact-chain`` rule squeezes every chain touching the object at the
    planned grasp, and the fingers the template does not use hold their planned joints, so
    when the object settles during the shake they touch it: on the whole default set
    (cotograsp, Shadow, paper protocol) the extra zones of successful precision grasps were
    mostly little / ring / thumb-middle links the template does not name. Here the planner,
    which knows the requested template, supplies:

    - joints upstream of a finger body carrying a template zone: closed by
      ``squeeze_torque_nm / kp`` (the env's contact-chain step);
    - the other closing joints: opened by ``retract_rad`` (they move away from the object);
    - abduction / thumb-rotation joints (closing direction 0): unchanged.

    Palm zones move nothing (the palm pose is fixed). Pregrasp stays the protocol's.
    """

    def __init__(self, hand: HandSpec, squeeze_torque_nm: float = TEMPLATE_SQUEEZE_TORQUE_NM,
                 retract_rad: float = RETRACT_RAD):
        for name, value in (("squeeze_torque_nm", squeeze_torque_nm), ("retract_rad", retract_rad)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.hand = hand
        self.squeeze_torque_nm, self.retract_rad = float(squeeze_torque_nm), float(retract_rad)

    @cached_property
    def zone_chains(self) -> dict[int, NDArray[np.bool_]]:
        """zone -> (n_joints,) bool: the joints upstream of the finger bodies carrying it."""
        model = self.hand.standalone_model
        handprint = load_handprint(self.hand, kind="learning")
        palm = handprint.body_names[0]

        def chain(body: int) -> NDArray[np.bool_]:
            joints = np.zeros(self.hand.n_joints, dtype=bool)
            while body > 0:
                for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
                    joints[model.jnt_qposadr[j]] = True
                body = model.body_parentid[body]
            return joints

        found: dict[int, NDArray[np.bool_]] = {}
        for b, name in enumerate(handprint.body_names):
            if name == palm:
                continue
            body = model.body(self.hand.model_name(name)).id
            for zone in np.unique(handprint.zone[handprint.body_index == b]):
                if zone > 0:
                    found[int(zone)] = found.get(int(zone), np.zeros(self.hand.n_joints, dtype=bool)) | chain(body)
        return found

    def squeezed_joints(self, grasp: Grasp, zones) -> NDArray[np.float64]:
        """(n_joints,) squeeze targets of one grasp for the template ``zones``, within the limits."""
        hand = self.hand
        q = np.clip(grasp.joint_angles_rad, hand.joint_lower_rad, hand.joint_upper_rad)
        used = np.zeros(hand.n_joints, dtype=bool)
        for zone in {int(z) for z in zones}:
            used |= self.zone_chains.get(zone, False)
        direction = hand.closing_direction
        step = np.where(used, self.squeeze_torque_nm / hand.actuator_kp, -self.retract_rad)
        return np.clip(q + step * direction, hand.joint_lower_rad, hand.joint_upper_rad)

    def supply(self, grasp: Grasp, zones, centre_m: NDArray[np.float64] | None = None) -> Grasp:
        """``grasp`` carrying the template-chain squeeze (pregrasp left to the protocol;
        ``centre_m`` is unused, for the same call as :class:`BarycentreSqueeze`)."""
        return grasp.with_targets(grasp.pregrasp_joints_rad, self.squeezed_joints(grasp, zones))
