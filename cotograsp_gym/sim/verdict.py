"""The success rules of the shake-test protocols: a grasp's verdict from its shake.

The shake test (:mod:`cotograsp_gym.sim.shake`) only simulates; this module judges what it
simulated under a protocol's limits (:class:`~cotograsp_gym.sim.protocols.ShakeProtocol`),
as dm_control keeps the task's reward apart from the physics. A grasp succeeds if the object
moved at most ``max_displacement_m`` and rotated at most ``max_rotation_rad`` (each where
set), no contact force exceeds ``max_contact_force_n`` (where set) and, where the protocol
requires it (``require_contact_kept``, DexGraspNet's rule), the hand still touches the object
(failure ``"contact_lost"``): per direction for parallel directions; start to end (and at
the last step) for sequential ones. A non-finite state, a simulator reset or a runaway
object is a failure with reason ``"unstable_simulation"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.sim.contacts import HandContacts, max_hand_link_net_force_n, max_hand_object_force_n
from cotograsp_gym.sim.protocols import ShakeProtocol
from cotograsp_gym.sim.readings import ObjectSlices, StateReader

# ours: 10x the fastest free flight of any preset (bench: 1 N on 0.1 kg for 2 s = 20 m/s), so
# a dropped object is a "displacement" failure and only a blow-up exceeds it.
MAX_OBJECT_SPEED_M_S = 200.0
# how each contact_force_rule of a protocol reads the force it limits (sim/contacts.py)
FORCE_READERS = {"per_contact": max_hand_object_force_n, "link_net": max_hand_link_net_force_n}


@dataclass
class ShakeResult:
    """Outcome of one shake test.

    Attributes:
        success: held in all six directions with no failure rule triggered.
        failure_reason: None, "penetration", "displacement", "rotation", "contact_force",
            "contact_lost" or "unstable_simulation"; the lift test's own
            (:mod:`cotograsp_gym.sim.lift_verdict`): "table_penetration", "table_collision",
            "slip", "not_lifted".
        penetration_m: deepest hand-object penetration at the planned grasp.
        displacement_m: (6,) object displacement per direction (judged value).
        rotation_rad: (6,) object rotation per direction.
        max_contact_force_n: largest hand-object contact force at the end of any direction.
        settled_state: full-physics state after the squeeze (None if not simulated).
        final_states: (6, nstate) full-physics state at the end of each direction.
        timings_s: seconds spent per stage ("check", "close", "shake", "post"); for a batch,
            the batch's time divided by its size.
        planned_state: full-physics state at the planned grasp (joints clipped to limits).
        mocap_pose: (7,) the palm target (position, quaternion) of the grasp.
        squeeze_source: where the squeeze targets came from: "planner" (the grasp's own)
            or the name of the squeeze rule that made them.
        pregrasp_source: "planner" or "rule", likewise for the pregrasp targets.
        body_xpos_m: (S, nbody, 3) world body positions at the states zones are read at: the
            planned state, then each of ``final_states`` (S = 1 + 6 if shaken, else 1).
        body_xmat: (S, nbody, 3, 3) world body orientations at the same states.
        settled_contacts: MuJoCo's hand-object contacts at ``settled_state``.
    """

    success: bool
    failure_reason: str | None
    penetration_m: float
    displacement_m: NDArray[np.float64] = field(default_factory=lambda: np.full(6, np.nan))
    rotation_rad: NDArray[np.float64] = field(default_factory=lambda: np.full(6, np.nan))
    max_contact_force_n: float = float("nan")
    settled_state: NDArray[np.float64] | None = None
    final_states: NDArray[np.float64] | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    planned_state: NDArray[np.float64] | None = None
    mocap_pose: NDArray[np.float64] | None = None
    squeeze_source: str = ""
    pregrasp_source: str = ""
    body_xpos_m: NDArray[np.float64] | None = None
    body_xmat: NDArray[np.float64] | None = None
    settled_contacts: HandContacts | None = None


@dataclass(frozen=True)
class Shaken:
    """What the shake test simulated of one grasp, as the verdict reads it.

    Attributes:
        states: (6, n_steps, nstate) states of the six directions (for sequential
            directions: the six consecutive phases of one trajectory).
        reset: (6,) whether MuJoCo reset each direction's trajectory.
        initial_state: (nstate,) the state the close started from.
        settled_state: (nstate,) the state after the squeeze.
        mocap_pose: (7,) the palm target (position, quaternion).
        held_ctrl: (nu,) the controls held during the shake (the squeeze targets).
        penetration_m: deepest hand-object penetration at the planned grasp.
    """

    states: NDArray[np.float64]
    reset: NDArray[np.bool_]
    initial_state: NDArray[np.float64]
    settled_state: NDArray[np.float64]
    mocap_pose: NDArray[np.float64]
    held_ctrl: NDArray[np.float64]
    penetration_m: float


def too_deep(protocol: ShakeProtocol, penetration_m: float) -> bool:
    """The pre-filter: the planned grasp penetrates deeper than the protocol allows."""
    limit_m = protocol.max_initial_penetration_m
    return limit_m is not None and penetration_m > limit_m


def unstable_close(settled_state: NDArray[np.float64], reset: bool) -> bool:
    """The close + squeeze left a non-finite (nstate,) state or was reset by MuJoCo."""
    return not np.all(np.isfinite(settled_state)) or bool(reset)


def quat_angle_rad(q0: NDArray[np.float64], q1: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle between unit quaternions (..., 4)."""
    dot = np.abs(np.sum(q0 * q1, axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def displacement_origin(protocol: ShakeProtocol, initial_state: NDArray[np.float64],
                        settled_state: NDArray[np.float64]) -> NDArray[np.float64]:
    """The state the protocol measures the object's motion from (each (nstate,))."""
    return initial_state if protocol.displacement_from_initial else settled_state


def object_motion(
    states: NDArray[np.float64], origin: NDArray[np.float64], slices: ObjectSlices
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How far the object moved (m) and turned (rad) at ``states`` (..., nstate) from the
    state ``origin`` (nstate,); each (...)."""
    moved = np.linalg.norm(states[..., slices.position] - origin[slices.position], axis=-1)
    return moved, quat_angle_rad(states[..., slices.quaternion], origin[slices.quaternion])


def failed_during_hold(
    protocol: ShakeProtocol, states: NDArray[np.float64], origin: NDArray[np.float64], slices: ObjectSlices
) -> bool:
    """Whether a grasp judged over the trajectory has already failed at ``states``
    (6, n_steps, nstate): not finite, or moved / turned past the limits at any step."""
    if not np.all(np.isfinite(states)):
        return True
    moved, turned = object_motion(states, origin, slices)
    if protocol.max_displacement_m is not None and moved.max() > protocol.max_displacement_m:
        return True
    return protocol.max_rotation_rad is not None and bool(turned.max() > protocol.max_rotation_rad)


def _unstable(shaken: Shaken, slices: ObjectSlices) -> bool:
    """A non-finite state, a simulator reset, or the object faster than any free flight."""
    if not np.all(np.isfinite(shaken.states)) or shaken.reset.any():
        return True
    speed = np.linalg.norm(shaken.states[:, :, slices.velocity], axis=-1)
    return bool(speed.max() > MAX_OBJECT_SPEED_M_S)


def _largest_force_n(protocol: ShakeProtocol, reader: StateReader, shaken: Shaken,
                     final_states: NDArray[np.float64]) -> float:
    """The largest contact force under the protocol's rule at the judged ends (each read
    with the held controls: actuator forces, and so the contact forces that balance them,
    depend on the controls, which a state does not hold)."""
    force_of = FORCE_READERS[protocol.contact_force_rule]
    largest = 0.0
    for final in final_states:
        largest = max(largest, force_of(reader.scene, reader.contact_data(final, shaken.mocap_pose, shaken.held_ctrl)))
    return largest


def contact_kept(reader: StateReader, shaken: Shaken, final_states: NDArray[np.float64],
                 distance_m: float) -> NDArray[np.bool_]:
    """(D,) whether the hand touches the object (a hand geom closer than ``distance_m``) at
    each of the judged ends ``final_states`` (D, nstate)."""
    return np.array([reader.hand_touches_object(final, shaken.mocap_pose, distance_m) for final in final_states])


def failure_reason(
    protocol: ShakeProtocol,
    displacement_m: NDArray[np.float64],
    rotation_rad: NDArray[np.float64],
    largest_force_n: float,
    touching: NDArray[np.bool_] | None = None,
) -> str | None:
    """The first limit the judged values (each (D,)) pass, None if none; ``touching`` (D,)
    says where the hand still touches the object (read only where the protocol requires it)."""
    if protocol.max_displacement_m is not None and np.any(displacement_m > protocol.max_displacement_m):
        return "displacement"
    if protocol.max_rotation_rad is not None and np.any(rotation_rad > protocol.max_rotation_rad):
        return "rotation"
    if protocol.max_contact_force_n is not None and largest_force_n > protocol.max_contact_force_n:
        return "contact_force"
    if protocol.require_contact_kept:
        if touching is None:
            raise ValueError(f"protocol {protocol.name!r} requires the contacts kept: pass touching")
        if not np.all(touching):
            return "contact_lost"
    return None


def judge(protocol: ShakeProtocol, shaken: Shaken, reader: StateReader) -> ShakeResult:
    """The verdict of one shaken grasp; contact forces are read through ``reader``."""
    if _unstable(shaken, reader.object):
        return ShakeResult(False, "unstable_simulation", shaken.penetration_m, settled_state=shaken.settled_state)
    origin = displacement_origin(protocol, shaken.initial_state, shaken.settled_state)
    moved, turned = object_motion(shaken.states, origin, reader.object)  # (6, n_steps) each
    if protocol.judge_over_trajectory:
        displacement, rotation = moved.max(axis=1), turned.max(axis=1)
    else:
        displacement, rotation = moved[:, -1], turned[:, -1]
    final_states = shaken.states[:, -1].copy()
    # sequential phases are judged start to end (the last phase's end), as the authors' code
    judged = slice(-1, None) if protocol.sequential_directions else slice(None)
    force_n = float("nan")
    if protocol.max_contact_force_n is not None:
        force_n = _largest_force_n(protocol, reader, shaken, final_states[judged])
    touching = None
    if protocol.require_contact_kept:
        touching = contact_kept(reader, shaken, final_states[judged], protocol.contact_kept_distance_m)
    reason = failure_reason(protocol, displacement[judged], rotation[judged], force_n, touching)
    return ShakeResult(
        success=reason is None,
        failure_reason=reason,
        penetration_m=shaken.penetration_m,
        displacement_m=displacement,
        rotation_rad=rotation,
        max_contact_force_n=force_n,
        settled_state=shaken.settled_state,
        final_states=final_states,
    )


def judged_displacement_m(protocol: ShakeProtocol, displacement_m: NDArray[np.float64]) -> float:
    """The displacement the verdict reads of the (6,) per-direction values: the worst
    direction, or for sequential directions the start-to-end one (the last phase's); NaN
    if none was measured."""
    finite = np.isfinite(displacement_m)
    if not finite.any():
        return float("nan")
    if protocol.sequential_directions:
        return float(displacement_m[-1])
    return float(np.max(displacement_m[finite]))


def worst_rotation_rad(rotation_rad: NDArray[np.float64]) -> float:
    """The largest of the (6,) per-direction rotations; NaN if none was measured."""
    return float(np.nanmax(rotation_rad)) if np.isfinite(rotation_rad).any() else float("nan")
