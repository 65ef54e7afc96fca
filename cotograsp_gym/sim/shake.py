"""The shake test: does a grasp hold the object against perturbations along +-x, +-y, +-z?

One grasp is scored in three phases, all on one compiled :class:`GraspScene`:

1. **Planned grasp check.** The hand is put at the planned grasp (palm at (R, t), joints Q)
   and MuJoCo's hand-object penetration is measured; deeper than
   ``max_initial_penetration_m`` fails with reason ``"penetration"``. The joint targets
   (pregrasp, grasp, squeeze) are made here: the planner's own where the grasp carries them,
   else the protocol's squeeze rule (:mod:`cotograsp_gym.sim.squeeze`; the contact rules read
   which bodies touch the object at this state).
2. **Close and squeeze** (one open-loop rollout): the hand starts at the pregrasp joints
   with the palm at the grasp pose, the joint targets move linearly pregrasp -> grasp over
   ``close_s`` and grasp -> squeeze over ``squeeze_s`` (two separate stages, as
   DexGraspBench). With no pregrasp opening and no squeeze this is the authors' settle.
3. **Shake**, targets held at the squeeze: a constant force ``force_n`` on the object along
   +x, +y, +z, -x, -y, -z (world = object frame) for ``hold_s`` each, either as six
   trajectories from the settled state in one batched ``mujoco.rollout`` or, where
   ``sequential_directions`` is set (the authors' Isaac protocol, docs/sources.md#isaac-protocol), as one
   trajectory with the six phases one after another and no reset.

A grasp succeeds if the object moved at most ``max_displacement_m`` (and rotated at most
``max_rotation_rad`` where set) and no contact force exceeds ``max_contact_force_n`` (where
set): per direction for parallel directions; start to end (and at the last step) for
sequential ones. A non-finite state or a simulator reset is a failure with reason
``"unstable_simulation"``, never an exception.

Protocols are named presets (:mod:`cotograsp_gym.sim.protocols`), versioned with the env.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from mujoco import rollout
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.spec import HandSpec
from cotograsp_gym.sim.contacts import (
    hand_object_penetration_m,
    max_hand_link_net_force_n,
    max_hand_object_force_n,
)
from cotograsp_gym.sim.planned_contacts import PlannedContactReader
from cotograsp_gym.sim.protocols import (  # noqa: F401  (re-exported: the shake test's protocols)
    CONTACT_FORCE_RULES,
    PROTOCOLS,
    ShakeProtocol,
    UnknownProtocolError,
    get_protocol,
)
from cotograsp_gym.sim.scene import GraspScene, build_grasp_scene
from cotograsp_gym.sim.squeeze import SqueezeRule

DIRECTIONS = np.array(
    [[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64
)  # reference protocol order: +x, +y, +z, -x, -y, -z (docs/sources.md#isaac-protocol)
DIRECTION_NAMES = ("+x", "+y", "+z", "-x", "-y", "-z")
# ours: 10x the fastest free flight of any preset (bench: 1 N on 0.1 kg for 2 s = 20 m/s), so
# a dropped object is a "displacement" failure and only a blow-up exceeds it.
MAX_OBJECT_SPEED_M_S = 200.0
# ours: shake chunk of the early-stopping scorer (ShakeTest(early_stop=True)); 50 steps at 4 ms
EARLY_STOP_CHUNK_S = 0.2


@dataclass
class ShakeResult:
    """Outcome of one shake test.

    Attributes:
        success: held in all six directions with no failure rule triggered.
        failure_reason: None, "penetration", "displacement", "rotation", "contact_force" or
            "unstable_simulation".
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


def _quat_angle_rad(q0: NDArray[np.float64], q1: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle between unit quaternions (..., 4)."""
    dot = np.abs(np.sum(q0 * q1, axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


_ROLLOUT_POOLS: dict[int, rollout.Rollout] = {}


def _rollout_pool(n_threads: int) -> rollout.Rollout:
    """This process's rollout runner for ``n_threads`` threads (one pool, made on first use;
    ``mujoco.rollout.rollout`` would start and stop a pool on every call)."""
    nthread = n_threads if n_threads > 1 else 0  # 0: run on the calling thread
    if nthread not in _ROLLOUT_POOLS:
        _ROLLOUT_POOLS[nthread] = rollout.Rollout(nthread=nthread)
    return _ROLLOUT_POOLS[nthread]


def rotation_to_quat(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rotation, dtype=np.float64).reshape(9))
    return quat


class ShakeTest:
    """Runs the shake test of one protocol on one (hand, object) scene.

    Args:
        hand: the hand.
        obj: the object (:class:`cotograsp_gym.objects.spec.ObjectSpec`).
        protocol: preset name or :class:`ShakeProtocol`.
        squeeze: a squeeze rule in place of the protocol's own (the same for every planner;
            grasps that carry their own targets keep them).
        n_threads: threads of the batched close and shake rollouts (a batch of K grasps is
            K close trajectories, then 6 K shake trajectories, spread over these threads).
        early_stop: stop shaking a grasp once it has failed, for protocols judged over the
            trajectory (``bench``); off by default, since a stopped grasp's failure reason,
            displacement and zones are those at the stop (see ``_shake_early_stop``).
    """

    STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
    _MOCAP = int(mujoco.mjtState.mjSTATE_MOCAP_POS) | int(mujoco.mjtState.mjSTATE_MOCAP_QUAT)
    # control rows: [ctrl (nu), (xfrc_applied (6 nbody),) mocap_pos (3), mocap_quat (4)]
    CONTROL_SPEC_CLOSE = int(mujoco.mjtState.mjSTATE_CTRL) | _MOCAP
    CONTROL_SPEC_SHAKE = CONTROL_SPEC_CLOSE | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)

    def __init__(self, hand: HandSpec, obj, protocol="paper", squeeze: SqueezeRule | None = None, n_threads: int = 1,
                 early_stop: bool = False):
        self.hand = hand
        self.obj = obj
        self.protocol = get_protocol(protocol)
        self.squeeze = squeeze if squeeze is not None else self.protocol.squeeze
        self.scene: GraspScene = build_grasp_scene(
            hand, obj, self.protocol.physics, self.protocol.material, self.protocol.object_mass_for(obj)
        )
        model = self.scene.model
        # (n_joints,) stiffness of each joint's actuator in this scene (protocols may override
        # the hand model's gains), for the squeeze rules' dq = torque / kp
        self.kp = np.array(hand.actuator_kp, dtype=np.float64)
        self.kp[self.scene.actuator_joint] = model.actuator_gainprm[: len(self.scene.actuator_joint), 0]
        self._contact_reader: PlannedContactReader | None = None
        self.model = model
        self.data = mujoco.MjData(model)
        self.n_threads = int(n_threads)
        if not isinstance(early_stop, bool):
            raise TypeError(f"early_stop must be a bool, got {early_stop!r}")
        self.early_stop = early_stop
        self.thread_data = [mujoco.MjData(model) for _ in range(max(1, self.n_threads))]
        self.nstate = mujoco.mj_stateSize(model, self.STATE_SPEC)
        self._mocap_pose = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        self._object_pos = slice(1 + self.scene.object_qpos, 4 + self.scene.object_qpos)
        self._object_quat = slice(4 + self.scene.object_qpos, 8 + self.scene.object_qpos)
        self._n_close_control = mujoco.mj_stateSize(model, self.CONTROL_SPEC_CLOSE)
        self._n_shake_control = mujoco.mj_stateSize(model, self.CONTROL_SPEC_SHAKE)
        self._object_vel = slice(
            1 + model.nq + self.scene.object_dof, 4 + model.nq + self.scene.object_dof
        )

    def _ctrl(self, joint_targets: NDArray[np.float64]) -> NDArray[np.float64]:
        """(..., n_joints) joint targets -> (..., nu) actuator controls."""
        return joint_targets[..., self.scene.actuator_joint]

    def set_grasp_state(self, data: mujoco.MjData, grasp: Grasp, joints: NDArray[np.float64]) -> None:
        """Reset ``data`` to the object at the origin and the hand at (R, t, joints)."""
        mujoco.mj_resetData(self.model, data)
        quat = rotation_to_quat(grasp.rotation)
        s = self.scene
        data.qpos[s.palm_qpos : s.palm_qpos + 3] = grasp.translation_m
        data.qpos[s.palm_qpos + 3 : s.palm_qpos + 7] = quat
        data.qpos[s.hand_qpos] = joints
        data.mocap_pos[0] = grasp.translation_m
        data.mocap_quat[0] = quat
        self._mocap_pose = (np.array(grasp.translation_m), quat)
        data.ctrl[:] = self._ctrl(joints)

    def load_state(self, data: mujoco.MjData, state: NDArray[np.float64]) -> None:
        """Put a full-physics state of the current grasp into ``data`` (mocap included).

        ``mjSTATE_FULLPHYSICS`` does not hold the mocap pose; it is the grasp's palm pose,
        set by :meth:`set_grasp_state` / :meth:`run`.
        """
        mujoco.mj_setState(self.model, data, state, self.STATE_SPEC)
        data.mocap_pos[0], data.mocap_quat[0] = self._mocap_pose

    def _reset_happened(self, states: NDArray[np.float64], start_time_s: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(B,) whether MuJoCo reset a trajectory (bad qpos / qvel / qacc) during a rollout.

        ``mj_checkPos`` / ``mj_checkVel`` / ``mj_checkAcc`` reset the data, so simulated time
        falls back; a trajectory whose final time is not its start plus ``nstep`` steps was
        reset. Read per trajectory, so a batch's verdicts do not depend on its other grasps.

        Args:
            states: (B, nstep, nstate) rollout states (time is the first element).
            start_time_s: (B,) time of each initial state.
        """
        dt = self.model.opt.timestep
        expected = start_time_s + states.shape[1] * dt
        return np.abs(states[:, -1, 0] - expected) > 0.5 * dt

    def _rollout(
        self, initial: NDArray[np.float64], controls: NDArray[np.float64], control_spec: int, nstep: int | None = None
    ) -> NDArray[np.float64]:
        """(B, nstep, nstate) states of B trajectories from ``initial`` (B, nstate) under
        ``controls`` (B, nstep or 1, ncontrol), each from a zero solver warm start (so a
        trajectory does not depend on the others of its call), on this test's threads."""
        states, _ = _rollout_pool(len(self.thread_data)).rollout(
            self.model, self.thread_data, initial, controls, control_spec=control_spec, nstep=nstep,
            initial_warmstart=np.zeros((len(initial), self.model.nv)),
        )
        return states

    def _planned_check(self, grasps: Sequence[Grasp]) -> tuple[NDArray[np.float64], NDArray[np.float64], list]:
        """Penetration at each planned grasp and its state.

        Returns:
            penetration_m (K,), planned_states (K, nstate), the palm targets (K, 7)
            (position, quaternion), and per grasp the (pregrasp, planned, squeeze) joint
            targets (each (n_joints,)).
        """
        data, s = self.data, self.scene
        penetration = np.zeros(len(grasps))
        planned_states = np.empty((len(grasps), self.nstate))
        mocaps = np.empty((len(grasps), 7))
        targets = []
        for k, grasp in enumerate(grasps):
            planned = np.clip(grasp.joint_angles_rad, self.hand.joint_lower_rad, self.hand.joint_upper_rad)
            self.set_grasp_state(data, grasp, planned)
            mocaps[k] = np.concatenate(self._mocap_pose)
            mujoco.mj_forward(self.model, data)
            targets.append(self.joint_targets(grasp, data))
            penetration[k] = hand_object_penetration_m(s, data)
            mujoco.mj_getState(self.model, data, planned_states[k], self.STATE_SPEC)
        return penetration, planned_states, mocaps, targets

    def planned_contacts(self, data: mujoco.MjData):
        """:class:`~cotograsp_gym.sim.squeeze.PlannedContacts` of ``data`` (the hand at a planned
        grasp, after ``mj_forward``), within the squeeze rule's contact distance."""
        if self._contact_reader is None:
            self._contact_reader = PlannedContactReader(self.scene)
        return self._contact_reader.read(data, self.squeeze.contact_distance_m)

    def joint_targets(
        self, grasp: Grasp, data: mujoco.MjData | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Pregrasp, planned and squeeze joint targets (each (n_joints,), within the limits)
        of one grasp: the planner's own pregrasp / squeeze where the grasp carries them
        (:attr:`Grasp.pregrasp_joints_rad`, :attr:`Grasp.squeeze_joints_rad`), the squeeze
        rule's otherwise.

        Args:
            grasp: the grasp.
            data: this test's data with the hand at the planned grasp (after ``mj_forward``);
                the contact rules read the touching bodies off it (made here if not given).
        """
        rule, contacts = self.squeeze, None
        lower, upper = self.hand.joint_lower_rad, self.hand.joint_upper_rad
        if rule.needs_contacts and grasp.squeeze_joints_rad is not None:
            rule = replace(rule, rule="none")  # the planner's squeeze replaces the rule's anyway
        elif rule.needs_contacts:
            if data is None:
                data = self.data
                self.set_grasp_state(data, grasp, np.clip(grasp.joint_angles_rad, lower, upper))
                mujoco.mj_forward(self.model, data)
            contacts = self.planned_contacts(data)
        pregrasp, planned, squeeze = rule.targets(self.hand, grasp.joint_angles_rad, contacts, self.kp)
        if grasp.pregrasp_joints_rad is not None:
            pregrasp = np.clip(grasp.pregrasp_joints_rad, lower, upper)
        if grasp.squeeze_joints_rad is not None:
            squeeze = np.clip(grasp.squeeze_joints_rad, lower, upper)
        return pregrasp, planned, squeeze

    def run(self, grasp: Grasp) -> ShakeResult:
        """Score one grasp (see the module docstring); ``run_batch([grasp])[0]``."""
        return self.run_batch([grasp])[0]

    def run_batch(self, grasps: Sequence[Grasp]) -> list[ShakeResult]:
        """Score a batch of grasps of this object (see the module docstring).

        The K grasps go through one ``mujoco.rollout`` call per stage: the close + squeeze
        of every grasp that passed the penetration check, then its six directions (6 x K
        trajectories), on the threads given at construction. Each trajectory starts from its
        own state with a zero warm start, so a grasp's result does not depend on the other
        grasps of its batch (tested bit for bit).

        Args:
            grasps: K grasps (palm pose in the object frame + joints).

        Returns:
            K results, in order. ``timings_s`` of each result holds, for each stage the
            grasp went through, the batch's seconds in that stage divided by the number of
            grasps that went through it.
        """
        import time

        grasps = list(grasps)
        if not grasps:
            return []
        protocol, s, data = self.protocol, self.scene, self.data
        n = len(grasps)
        timings = dict.fromkeys(("check", "close", "shake", "post"), 0.0)
        start = time.perf_counter()
        penetration, planned_states, grasp_mocaps, targets = self._planned_check(grasps)
        results: list[ShakeResult | None] = [None] * n
        for k in range(n):
            limit_m = protocol.max_initial_penetration_m
            if limit_m is not None and penetration[k] > limit_m:
                results[k] = ShakeResult(False, "penetration", float(penetration[k]))
        timings["check"] = time.perf_counter() - start

        # -------------------------------------------------------------- close + squeeze
        start = time.perf_counter()
        active = [k for k in range(n) if results[k] is None]
        n_close, n_squeeze = protocol.steps(protocol.close_s), protocol.steps(protocol.squeeze_s)
        ramp_close = np.arange(1, n_close + 1)[:, None] / n_close
        ramp_squeeze = np.arange(1, n_squeeze + 1)[:, None] / n_squeeze
        initial_states = np.empty((len(active), self.nstate))
        close_controls = np.empty((len(active), n_close + n_squeeze, self._n_close_control))
        mocaps = grasp_mocaps[active]
        for row, k in enumerate(active):
            pregrasp, planned, squeeze = targets[k]
            self.set_grasp_state(data, grasps[k], pregrasp)
            mujoco.mj_getState(self.model, data, initial_states[row], self.STATE_SPEC)
            joint_targets = np.concatenate(
                [pregrasp + ramp_close * (planned - pregrasp), planned + ramp_squeeze * (squeeze - planned)]
            )
            # rollout resets every state element it is not given, and FULLPHYSICS has no
            # mocap pose: the palm target rides along in every control row.
            close_controls[row, :, : self.model.nu] = self._ctrl(joint_targets)
            close_controls[row, :, self.model.nu :] = mocaps[row]
        settled_all = np.empty((0, self.nstate))
        if active:
            close_states = self._rollout(initial_states, close_controls, self.CONTROL_SPEC_CLOSE)
            settled_all = close_states[:, -1].copy()
            close_reset = self._reset_happened(close_states, initial_states[:, 0])
            del close_states
        timings["close"] = time.perf_counter() - start
        shaken = []
        for row, k in enumerate(active):
            if not np.all(np.isfinite(settled_all[row])) or close_reset[row]:
                results[k] = ShakeResult(False, "unstable_simulation", float(penetration[k]))
            else:
                shaken.append((row, k))

        # -------------------------------------------------------------- shake
        start = time.perf_counter()
        n_hold = protocol.steps(protocol.hold_s)
        n_dir = len(DIRECTIONS)
        xfrc = np.zeros((n_dir, self.model.nbody, 6))
        xfrc[:, s.object_body, :3] = protocol.force_n * DIRECTIONS
        xfrc = xfrc.reshape(n_dir, -1)
        shake_initial = np.empty((len(shaken) * n_dir, self.nstate))
        shake_controls = np.empty((len(shaken) * n_dir, 1, self._n_shake_control))
        nu, nx = self.model.nu, xfrc.shape[1]
        for i, (row, k) in enumerate(shaken):
            rows = slice(i * n_dir, (i + 1) * n_dir)
            shake_initial[rows] = settled_all[row]
            shake_controls[rows, 0, :nu] = self._ctrl(targets[k][2])
            shake_controls[rows, 0, nu : nu + nx] = xfrc
            shake_controls[rows, 0, nu + nx :] = mocaps[row]
        if shaken and protocol.sequential_directions:
            trajectories, shake_reset = self._shake_sequential(
                np.stack([settled_all[row] for row, _ in shaken]),
                shake_controls[::n_dir, 0], xfrc, n_hold,
            )
        elif shaken and self.early_stop and protocol.judge_over_trajectory:
            trajectories, shake_reset = self._shake_early_stop(
                shake_initial, shake_controls, n_hold,
                np.stack([initial_states[row] if protocol.displacement_from_initial else settled_all[row] for row, _ in shaken]),
            )
        elif shaken:
            states = self._rollout(shake_initial, shake_controls, self.CONTROL_SPEC_SHAKE, n_hold)
            shake_reset = self._reset_happened(states, shake_initial[:, 0])
            trajectories = [states[i * n_dir : (i + 1) * n_dir] for i in range(len(shaken))]
        timings["shake"] = time.perf_counter() - start

        start = time.perf_counter()
        for i, (row, k) in enumerate(shaken):
            rows = slice(i * n_dir, (i + 1) * n_dir)
            results[k] = self._judge(
                trajectories[i], shake_reset[rows], initial_states[row], settled_all[row], mocaps[row],
                self._ctrl(targets[k][2]), float(penetration[k]),
            )
        timings["post"] = time.perf_counter() - start
        # Each stage's batch time is shared by the grasps that went through it.
        counts = {"check": n, "close": len(active), "shake": len(shaken), "post": len(shaken)}
        shaken_set = {k for _, k in shaken}
        active_set = set(active)
        for k, result in enumerate(results):
            result.planned_state = planned_states[k]
            result.mocap_pose = grasp_mocaps[k]
            result.squeeze_source = "planner" if grasps[k].squeeze_joints_rad is not None else self.squeeze.rule
            result.pregrasp_source = "planner" if grasps[k].pregrasp_joints_rad is not None else "rule"
            stages = ["check"] + (["close"] if k in active_set else []) + (["shake", "post"] if k in shaken_set else [])
            result.timings_s = {stage: timings[stage] / counts[stage] for stage in stages}
        return results

    def _shake_sequential(
        self,
        settled: NDArray[np.float64],
        held_controls: NDArray[np.float64],
        xfrc: NDArray[np.float64],
        n_hold: int,
    ) -> tuple[list[NDArray[np.float64]], NDArray[np.bool_]]:
        """The six directions as consecutive phases of one trajectory per grasp (no reset
        between them, docs/sources.md#isaac-protocol).

        Args:
            settled: (G, nstate) settled states.
            held_controls: (G, ncontrol) shake control rows (their force part is replaced).
            xfrc: (6, 6 nbody) applied-force rows of the six directions.
            n_hold: steps per phase.

        Returns:
            Per grasp its (6, n_hold, nstate) states (phase d = row d), and (6 G,) reset
            flags (a grasp's reset flags all of its six rows).
        """
        n_dir, nu, nx = len(DIRECTIONS), self.model.nu, xfrc.shape[1]
        controls = np.repeat(held_controls[:, None], n_dir * n_hold, axis=1)  # (G, 6 n_hold, nc)
        controls[:, :, nu : nu + nx] = np.repeat(xfrc, n_hold, axis=0)[None]
        states = self._rollout(settled, controls, self.CONTROL_SPEC_SHAKE)
        reset = np.repeat(self._reset_happened(states, settled[:, 0]), n_dir)
        return [own.reshape(n_dir, n_hold, -1) for own in states], reset

    def _shake_early_stop(
        self,
        initial: NDArray[np.float64],
        controls: NDArray[np.float64],
        n_hold: int,
        reference_states: NDArray[np.float64],
    ) -> tuple[list[NDArray[np.float64]], NDArray[np.bool_]]:
        """The shake in chunks of ``EARLY_STOP_CHUNK_S``, dropping a grasp (all six of its
        directions) once one direction has moved or turned past the protocol's limits, as
        DexGraspBench stops a failed hold. Only for protocols judged over the trajectory,
        where a limit passed once is a failure whatever follows.

        Each chunk restarts the solver's warm start at zero, so trajectories differ from
        the one-call shake at the solver's tolerance; a failed grasp's reason, displacement
        and post-physics zones are those at the step it was stopped (its verdict is the
        same by construction; held grasps run the whole hold).

        Args:
            initial: (6 G, nstate) settled states, six rows per grasp.
            controls: (6 G, 1, ncontrol) constant shake controls.
            n_hold: steps of the whole hold.
            reference_states: (G, nstate) the state each grasp's displacement is measured from.

        Returns:
            Per grasp its (6, n_simulated, nstate) states, and (6 G,) reset flags.
        """
        protocol, n_dir = self.protocol, len(DIRECTIONS)
        n_grasps = len(initial) // n_dir
        chunk = max(1, protocol.steps(EARLY_STOP_CHUNK_S))
        pieces: list[list[NDArray[np.float64]]] = [[] for _ in range(n_grasps)]
        reset = np.zeros(len(initial), dtype=bool)
        alive = np.arange(n_grasps)
        current = initial.copy()
        done_steps = 0
        while done_steps < n_hold and len(alive):
            steps = min(chunk, n_hold - done_steps)
            rows = (alive[:, None] * n_dir + np.arange(n_dir)).reshape(-1)
            states = self._rollout(current[rows], controls[rows], self.CONTROL_SPEC_SHAKE, steps)
            reset[rows] |= self._reset_happened(states, current[rows, 0])
            current[rows] = states[:, -1]
            done_steps += steps
            keep = []
            for j, g in enumerate(alive):
                own = states[j * n_dir : (j + 1) * n_dir]
                pieces[g].append(own)
                reference = reference_states[g]
                moved = np.linalg.norm(own[:, :, self._object_pos] - reference[self._object_pos], axis=-1)
                failed = not np.all(np.isfinite(own)) or moved.max() > protocol.max_displacement_m
                if protocol.max_rotation_rad is not None and not failed:
                    failed = _quat_angle_rad(own[:, :, self._object_quat], reference[self._object_quat]).max() > protocol.max_rotation_rad
                if not failed:
                    keep.append(g)
            alive = np.array(keep, dtype=np.int64)
        return [np.concatenate(p, axis=1) for p in pieces], reset

    def _judge(
        self,
        states: NDArray[np.float64],
        reset: NDArray[np.bool_],
        initial_state: NDArray[np.float64],
        settled: NDArray[np.float64],
        mocap: NDArray[np.float64],
        held_ctrl: NDArray[np.float64],
        penetration: float,
    ) -> ShakeResult:
        """The verdict of one grasp from its six shake trajectories (6, n_hold, nstate)
        (for sequential directions: its six consecutive phases).

        Contact forces at the end of each direction are read with the controls held during
        the shake (``held_ctrl``, the squeeze targets): actuator forces, and so the contact
        forces that balance them, depend on the controls, which a state does not hold.
        """
        protocol, s, data = self.protocol, self.scene, self.data
        finite = np.all(np.isfinite(states))
        speed = np.linalg.norm(states[:, :, self._object_vel], axis=-1) if finite else None
        if not finite or reset.any() or speed.max() > MAX_OBJECT_SPEED_M_S:
            return ShakeResult(False, "unstable_simulation", penetration, settled_state=settled)
        reference = initial_state if protocol.displacement_from_initial else settled
        origin_pos, origin_quat = reference[self._object_pos], reference[self._object_quat]
        positions, quats = states[:, :, self._object_pos], states[:, :, self._object_quat]
        moved = np.linalg.norm(positions - origin_pos, axis=-1)  # (6, n_hold)
        turned = _quat_angle_rad(quats, origin_quat)
        if protocol.judge_over_trajectory:
            displacement, rotation = moved.max(axis=1), turned.max(axis=1)
        else:
            displacement, rotation = moved[:, -1], turned[:, -1]
        final_states = states[:, -1].copy()
        # sequential phases are judged start to end (the last phase's end), as the reference
        judged = slice(-1, None) if protocol.sequential_directions else slice(None)
        force_of = max_hand_link_net_force_n if protocol.contact_force_rule == "link_net" else max_hand_object_force_n
        largest_force = 0.0
        if protocol.max_contact_force_n is not None:
            for final in final_states[judged]:
                data = self.contact_data(final, mocap, held_ctrl)
                largest_force = max(largest_force, force_of(s, data))
        reason = None
        if np.any(displacement[judged] > protocol.max_displacement_m):
            reason = "displacement"
        elif protocol.max_rotation_rad is not None and np.any(rotation[judged] > protocol.max_rotation_rad):
            reason = "rotation"
        elif protocol.max_contact_force_n is not None and largest_force > protocol.max_contact_force_n:
            reason = "contact_force"
        return ShakeResult(
            success=reason is None,
            failure_reason=reason,
            penetration_m=penetration,
            displacement_m=displacement,
            rotation_rad=rotation,
            max_contact_force_n=largest_force if protocol.max_contact_force_n is not None else float("nan"),
            settled_state=settled,
            final_states=final_states,
        )

    def body_poses(
        self, states: NDArray[np.float64], mocap_pose: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World poses of every body at full-physics states of one grasp.

        Args:
            states: (S, nstate) states.
            mocap_pose: (7,) the grasp's palm target (position, quaternion).

        Returns:
            xpos (S, nbody, 3) and xmat (S, nbody, 3, 3).
        """
        data = self.data
        xpos = np.empty((len(states), self.model.nbody, 3))
        xmat = np.empty((len(states), self.model.nbody, 3, 3))
        for i, state in enumerate(states):
            mujoco.mj_setState(self.model, data, state, self.STATE_SPEC)
            data.mocap_pos[0], data.mocap_quat[0] = mocap_pose[:3], mocap_pose[3:]
            mujoco.mj_kinematics(self.model, data)
            xpos[i] = data.xpos
            xmat[i] = data.xmat.reshape(-1, 3, 3)
        return xpos, xmat

    def contact_data(
        self,
        state: NDArray[np.float64],
        mocap_pose: NDArray[np.float64],
        ctrl: NDArray[np.float64] | None = None,
    ) -> mujoco.MjData:
        """This test's scratch MjData at ``state`` after ``mj_forward`` (contacts current).

        Args:
            state: (nstate,) full-physics state.
            mocap_pose: (7,) palm target (position, quaternion).
            ctrl: (nu,) actuator controls (default zeros); they set the actuator forces and
                so the contact forces, not the contacts themselves.

        The returned data is overwritten by the next call into this test. The solver's
        warm start is zeroed first, so forces do not depend on earlier calls.
        """
        data = self.data
        mujoco.mj_setState(self.model, data, state, self.STATE_SPEC)
        data.mocap_pos[0], data.mocap_quat[0] = mocap_pose[:3], mocap_pose[3:]
        data.ctrl[:] = 0.0 if ctrl is None else ctrl
        data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, data)
        return data
