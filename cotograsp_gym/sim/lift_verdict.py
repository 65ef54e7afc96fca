"""The success rules of the ``lift`` protocol: a grasp's verdict from its tabletop lift.

The lift test (:mod:`cotograsp_gym.sim.lift`) only simulates; these rules judge it under a
:class:`~cotograsp_gym.sim.protocols.LiftProtocol`, in this order:

1. ``"penetration"``: the planned grasp penetrates the object deeper than the pre-filter
   (as every protocol, :func:`cotograsp_gym.sim.verdict.too_deep`);
2. ``"table_penetration"``: the planned grasp puts the hand deeper than
   ``max_table_penetration_m`` into the table;
3. ``"unstable_simulation"``: a non-finite state, a simulator reset or a runaway object;
4. ``"table_collision"``: on its way to the grasp (approach, close and squeeze) the hand
   went deeper than ``max_table_penetration_m`` into the table;
5. ``"slip"``: over the lift and the hold the object moved more than ``max_displacement_m``
   in the palm frame, from where it sat after the squeeze (the worst step counts: a slip in
   the hold's last step fails as one in its first);
6. ``"not_lifted"``: at the end of the hold the object has risen less than
   ``lift_height_m - max_displacement_m`` above where it rested (the hand rose without it).

A grasp that passes all six is a success.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.sim.protocols import LiftProtocol
from cotograsp_gym.sim.readings import ObjectSlices
from cotograsp_gym.sim.verdict import MAX_OBJECT_SPEED_M_S, ShakeResult

LIFT_FAILURE_REASONS = ("table_penetration", "table_collision", "slip", "not_lifted")


@dataclass(frozen=True)
class Lifted:
    """What the lift test simulated of one grasp, as the verdict reads it.

    Attributes:
        states: (n_steps, nstate) states of the lift and the hold, in order.
        reset: whether MuJoCo reset the approach or the lift trajectory.
        settled_state: (nstate,) the state after the squeeze (the lift starts from it).
        sweep_penetration_m: deepest hand-table penetration over the approach, close and
            squeeze (at the states checked).
        table_penetration_m: deepest hand-table penetration at the planned grasp.
        penetration_m: deepest hand-object penetration at the planned grasp.
    """

    states: NDArray[np.float64]
    reset: bool
    settled_state: NDArray[np.float64]
    sweep_penetration_m: float
    table_penetration_m: float
    penetration_m: float


def palm_slices(palm_qpos: int) -> ObjectSlices:
    """Where the palm's free joint sits in a full-physics state (time first)."""
    return ObjectSlices(slice(1 + palm_qpos, 4 + palm_qpos), slice(4 + palm_qpos, 8 + palm_qpos), slice(0, 0))


def object_in_palm_m(states: NDArray[np.float64], obj: ObjectSlices, palm: ObjectSlices) -> NDArray[np.float64]:
    """(..., 3) the object's position in the palm frame at full-physics states (..., nstate)."""
    palm_rotation = quat_to_matrix(states[..., palm.quaternion])  # (..., 3, 3) palm -> world
    offset = states[..., obj.position] - states[..., palm.position]
    return np.einsum("...ji,...j->...i", palm_rotation, offset)


def object_turn_in_palm_rad(
    state_a: NDArray[np.float64], state_b: NDArray[np.float64], obj: ObjectSlices, palm: ObjectSlices
) -> float:
    """How far the object turned in the palm frame between two (nstate,) states."""
    def in_palm(state):
        return quat_to_matrix(state[palm.quaternion]).T @ quat_to_matrix(state[obj.quaternion])

    cosine = (np.trace(in_palm(state_a).T @ in_palm(state_b)) - 1.0) / 2.0
    return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def table_too_deep(protocol: LiftProtocol, depth_m: float) -> bool:
    """The hand is deeper in the table than the protocol allows."""
    return depth_m > protocol.max_table_penetration_m


def lift_failure_reason(
    protocol: LiftProtocol, sweep_penetration_m: float, slip_m: NDArray[np.float64], rise_m: float
) -> str | None:
    """The first of the rules 4-6 (module docstring) the values break, None if none.

    Args:
        protocol: the lift protocol.
        sweep_penetration_m: deepest hand-table penetration on the way to the grasp.
        slip_m: (n_steps,) the object's motion in the palm frame at each step of the lift
            and the hold, from the settled state.
        rise_m: the object's rise along the table normal at the end of the hold.
    """
    if table_too_deep(protocol, sweep_penetration_m):
        return "table_collision"
    if slip_m.size and float(np.max(slip_m)) > protocol.max_displacement_m:
        return "slip"
    if rise_m < protocol.lift_height_m - protocol.max_displacement_m:
        return "not_lifted"
    return None


def judge_lift(
    protocol: LiftProtocol, lifted: Lifted, obj: ObjectSlices, palm: ObjectSlices, up: NDArray[np.float64]
) -> ShakeResult:
    """The verdict of one lifted grasp (rules 3-6).

    Args:
        protocol: the lift protocol.
        lifted: what was simulated.
        obj: where the object's free joint sits in a state.
        palm: where the palm's free joint sits in a state.
        up: (3,) the table normal, object (= world) frame.

    Returns:
        The result; its ``displacement_m`` is the (1,) worst slip, ``rotation_rad`` the (1,)
        object rotation in the palm frame at the end of the hold, ``final_states`` the (1,
        nstate) state at the end of the hold.
    """
    states = lifted.states
    base = ShakeResult(False, "unstable_simulation", lifted.penetration_m, settled_state=lifted.settled_state,
                       displacement_m=np.full(1, np.nan), rotation_rad=np.full(1, np.nan))
    if lifted.reset or not np.all(np.isfinite(states)) or not np.all(np.isfinite(lifted.settled_state)):
        return base
    if float(np.linalg.norm(states[:, obj.velocity], axis=-1).max(initial=0.0)) > MAX_OBJECT_SPEED_M_S:
        return base
    slip = np.linalg.norm(object_in_palm_m(states, obj, palm) - object_in_palm_m(lifted.settled_state, obj, palm), axis=-1)
    rise = float((states[-1, obj.position] - lifted.settled_state[obj.position]) @ up)
    reason = lift_failure_reason(protocol, lifted.sweep_penetration_m, slip, rise)
    return ShakeResult(
        success=reason is None,
        failure_reason=reason,
        penetration_m=lifted.penetration_m,
        displacement_m=np.array([float(slip.max())]),
        rotation_rad=np.array([object_turn_in_palm_rad(lifted.settled_state, states[-1], obj, palm)]),
        settled_state=lifted.settled_state,
        final_states=states[-1:].copy(),
    )
