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
   DexGraspBench). With no pregrasp opening and no squeeze this is the authors' settle;
   with both stages of zero length (``dexgraspnet``) the shake starts at the pregrasp state.
3. **Shake**, targets held at the squeeze: a constant force ``force_n`` (or the object's
   mass times ``force_acceleration_m_s2``) on the object along
   +x, +y, +z, -x, -y, -z (world = object frame) for ``hold_s`` each, either as six
   trajectories from the settled state in one batched ``mujoco.rollout`` or, where
   ``sequential_directions`` is set (the authors' Isaac protocol, docs/sources.md#isaac-protocol), as one
   trajectory with the six phases one after another and no reset.

The success rules (penetration pre-filter, displacement, rotation, contact force, contact
kept, unstable simulation) are the protocol's verdict (:mod:`cotograsp_gym.sim.verdict`);
after judging, the test reads what zone reading needs off the states it kept (body poses at
the planned grasp and at the end of each direction, MuJoCo's contacts after the squeeze)
through one :class:`~cotograsp_gym.sim.readings.StateReader`, so the scoring engine needs
nothing more of it.

Protocols are named presets (:mod:`cotograsp_gym.sim.protocols`), versioned with the env.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from mujoco import rollout
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.spec import HandSpec
from cotograsp_gym.sim import verdict
from cotograsp_gym.sim.contacts import hand_object_penetration_m
from cotograsp_gym.sim.planned_contacts import PlannedContactReader
from cotograsp_gym.sim.protocols import (  # noqa: F401  (re-exported: the shake test's protocols)
    CONTACT_FORCE_RULES,
    PROTOCOLS,
    ShakeProtocol,
    UnknownProtocolError,
    get_protocol,
)
from cotograsp_gym.sim.readings import STATE_SPEC, StateReader
from cotograsp_gym.sim.scene import GraspScene, TablePlane, build_grasp_scene
from cotograsp_gym.sim.squeeze import SqueezeRule
from cotograsp_gym.sim.verdict import (  # noqa: F401  (re-exported: the shake test's results)
    MAX_OBJECT_SPEED_M_S,
    ShakeResult,
    Shaken,
)

DIRECTIONS = np.array(
    [[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64
)  # reference protocol order: +x, +y, +z, -x, -y, -z (docs/sources.md#isaac-protocol)
DIRECTION_NAMES = ("+x", "+y", "+z", "-x", "-y", "-z")
# ours: shake chunk of the early-stopping scorer (ShakeTest(early_stop=True)); 50 steps at 4 ms
EARLY_STOP_CHUNK_S = 0.2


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


@dataclass
class _Batch:
    """What the stages of :meth:`ShakeTest.run_batch` pass on (K grasps, A closed, G shaken).

    Attributes:
        grasps: the K grasps.
        penetration: (K,) penetration at each planned grasp, metres.
        planned_states: (K, nstate) states at the planned grasps.
        mocaps: (K, 7) palm targets (position, quaternion).
        targets: per grasp its (pregrasp, planned, squeeze) joint targets, each (n_joints,).
        results: per grasp its result once judged (None before).
        active: the A grasps that passed the penetration check (indices into ``grasps``).
        initial_states: (A, nstate) states the close starts from.
        settled: (A, nstate) states after the squeeze.
        shaken: the G settled grasps as (row in ``active``, index into ``grasps``).
        timings_s: the batch's seconds per stage.
    """

    grasps: list[Grasp]
    penetration: NDArray[np.float64]
    planned_states: NDArray[np.float64]
    mocaps: NDArray[np.float64]
    targets: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]
    results: list
    active: list[int] = field(default_factory=list)
    initial_states: NDArray[np.float64] | None = None
    settled: NDArray[np.float64] | None = None
    shaken: list[tuple[int, int]] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=lambda: dict.fromkeys(("check", "close", "shake", "post"), 0.0))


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

    STATE_SPEC = STATE_SPEC
    PHASE_NAMES = DIRECTION_NAMES  # what each entry of a result's per-phase values belongs to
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
        self.object_mass_kg = self.protocol.object_mass_for(obj)
        self.scene: GraspScene = build_grasp_scene(
            hand, obj, self.protocol.physics, self.protocol.material, self.object_mass_kg, self._table_plane(),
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
        self._n_close_control = mujoco.mj_stateSize(model, self.CONTROL_SPEC_CLOSE)
        self._n_shake_control = mujoco.mj_stateSize(model, self.CONTROL_SPEC_SHAKE)
        # every reading of the states this test keeps (the verdict's forces, zone poses)
        self.reader = StateReader(self.scene)

    def _table_plane(self) -> TablePlane | None:
        """The table the scene gets (none: the shake tests the object in free space)."""
        return None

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
        return self._contact_reader.read(data, self.squeeze.contact_read_distance_m)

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
            grasps that went through it; each result carries the readings zones need
            (``body_xpos_m``, ``body_xmat``, ``settled_contacts``).
        """
        grasps = list(grasps)
        if not grasps:
            return []
        batch = self._check_stage(grasps)
        self._close_stage(batch)
        shaken = self._shake_stage(batch)
        self._post_stage(batch, shaken)
        return self._finish(batch)

    def _check_stage(self, grasps: list[Grasp]) -> _Batch:
        """Planned-grasp check of every grasp; the penetration pre-filter's failures."""
        start = time.perf_counter()
        penetration, planned_states, mocaps, targets = self._planned_check(grasps)
        batch = _Batch(grasps, penetration, planned_states, mocaps, targets, [None] * len(grasps))
        for k in range(len(grasps)):
            if verdict.too_deep(self.protocol, penetration[k]):
                batch.results[k] = ShakeResult(False, "penetration", float(penetration[k]))
        batch.active = [k for k in range(len(grasps)) if batch.results[k] is None]
        batch.timings_s["check"] = time.perf_counter() - start
        return batch

    def _close_stage(self, batch: _Batch) -> None:
        """Close + squeeze of the grasps that passed the check, as one rollout: sets their
        initial and settled states and fails those the close left unstable."""
        start = time.perf_counter()
        protocol, data, active = self.protocol, self.data, batch.active
        n_close, n_squeeze = protocol.steps(protocol.close_s), protocol.steps(protocol.squeeze_s)
        ramp_close = np.arange(1, n_close + 1)[:, None] / n_close
        ramp_squeeze = np.arange(1, n_squeeze + 1)[:, None] / n_squeeze
        batch.initial_states = np.empty((len(active), self.nstate))
        close_controls = np.empty((len(active), n_close + n_squeeze, self._n_close_control))
        for row, k in enumerate(active):
            pregrasp, planned, squeeze = batch.targets[k]
            self.set_grasp_state(data, batch.grasps[k], pregrasp)
            mujoco.mj_getState(self.model, data, batch.initial_states[row], self.STATE_SPEC)
            joint_targets = np.concatenate(
                [pregrasp + ramp_close * (planned - pregrasp), planned + ramp_squeeze * (squeeze - planned)]
            )
            # rollout resets every state element it is not given, and FULLPHYSICS has no
            # mocap pose: the palm target rides along in every control row.
            close_controls[row, :, : self.model.nu] = self._ctrl(joint_targets)
            close_controls[row, :, self.model.nu :] = batch.mocaps[k]
        batch.settled = np.empty((0, self.nstate))
        close_reset = np.zeros(0, dtype=bool)
        if active and n_close + n_squeeze == 0:  # no approach, no settle: the shake starts here
            batch.settled = batch.initial_states.copy()
            close_reset = np.zeros(len(active), dtype=bool)
        elif active:
            close_states = self._rollout(batch.initial_states, close_controls, self.CONTROL_SPEC_CLOSE)
            batch.settled = close_states[:, -1].copy()
            close_reset = self._reset_happened(close_states, batch.initial_states[:, 0])
            del close_states
        self._keep_settled(batch, close_reset)
        batch.timings_s["close"] = time.perf_counter() - start

    @staticmethod
    def _keep_settled(batch: _Batch, reset: NDArray[np.bool_]) -> None:
        """Fail the closed grasps the close left unstable (``reset``: (A,) per active grasp);
        the others go on to be shaken."""
        for row, k in enumerate(batch.active):
            if verdict.unstable_close(batch.settled[row], reset[row]):
                batch.results[k] = ShakeResult(False, "unstable_simulation", float(batch.penetration[k]))
            else:
                batch.shaken.append((row, k))

    def _shake_stage(self, batch: _Batch) -> list[Shaken]:
        """The six directions of every settled grasp (parallel, early-stopping or
        sequential, as the protocol and ``early_stop`` say)."""
        start = time.perf_counter()
        protocol, n_dir, shaken = self.protocol, len(DIRECTIONS), batch.shaken
        n_hold = protocol.steps(protocol.hold_s)
        xfrc = np.zeros((n_dir, self.model.nbody, 6))
        xfrc[:, self.scene.object_body, :3] = protocol.force_for(self.object_mass_kg) * DIRECTIONS
        xfrc = xfrc.reshape(n_dir, -1)
        shake_initial = np.empty((len(shaken) * n_dir, self.nstate))
        shake_controls = np.empty((len(shaken) * n_dir, 1, self._n_shake_control))
        nu, nx = self.model.nu, xfrc.shape[1]
        for i, (row, k) in enumerate(shaken):
            rows = slice(i * n_dir, (i + 1) * n_dir)
            shake_initial[rows] = batch.settled[row]
            shake_controls[rows, 0, :nu] = self._ctrl(batch.targets[k][2])
            shake_controls[rows, 0, nu : nu + nx] = xfrc
            shake_controls[rows, 0, nu + nx :] = batch.mocaps[k]
        trajectories: list[NDArray[np.float64]] = []
        shake_reset = np.zeros(0, dtype=bool)
        if shaken and protocol.sequential_directions:
            trajectories, shake_reset = self._shake_sequential(
                np.stack([batch.settled[row] for row, _ in shaken]), shake_controls[::n_dir, 0], xfrc, n_hold,
            )
        elif shaken and self.early_stop and protocol.judge_over_trajectory:
            origins = [verdict.displacement_origin(protocol, batch.initial_states[row], batch.settled[row])
                       for row, _ in shaken]
            trajectories, shake_reset = self._shake_early_stop(shake_initial, shake_controls, n_hold, np.stack(origins))
        elif shaken:
            states = self._rollout(shake_initial, shake_controls, self.CONTROL_SPEC_SHAKE, n_hold)
            shake_reset = self._reset_happened(states, shake_initial[:, 0])
            trajectories = [states[i * n_dir : (i + 1) * n_dir] for i in range(len(shaken))]
        batch.timings_s["shake"] = time.perf_counter() - start
        return [
            Shaken(trajectories[i], shake_reset[i * n_dir : (i + 1) * n_dir], batch.initial_states[row],
                   batch.settled[row], batch.mocaps[k], self._ctrl(batch.targets[k][2]), float(batch.penetration[k]))
            for i, (row, k) in enumerate(shaken)
        ]

    def _post_stage(self, batch: _Batch, shaken: list[Shaken]) -> None:
        """The protocol's verdict of every shaken grasp, then the readings zones need."""
        start = time.perf_counter()
        for (_, k), one in zip(batch.shaken, shaken):
            batch.results[k] = verdict.judge(self.protocol, one, self.reader)
        self._take_readings(batch)
        batch.timings_s["post"] = time.perf_counter() - start

    def _take_readings(self, batch: _Batch) -> None:
        """What zone reading needs of every judged grasp: body poses at its planned state and
        at the end of each phase, MuJoCo's contacts after the squeeze."""
        for k, result in enumerate(batch.results):
            states = batch.planned_states[k][None]
            if result.final_states is not None:
                states = np.concatenate([states, result.final_states])
            result.body_xpos_m, result.body_xmat = self.reader.body_poses(states, batch.mocaps[k])
            if result.settled_state is not None:
                result.settled_contacts = self.reader.hand_contacts(result.settled_state, batch.mocaps[k])

    def _finish(self, batch: _Batch) -> list[ShakeResult]:
        """Each result with its planned state, palm target, target sources and timings."""
        # Each stage's batch time is shared by the grasps that went through it.
        counts = {"check": len(batch.grasps), "close": len(batch.active), "shake": len(batch.shaken),
                  "post": len(batch.shaken)}
        shaken_set = {k for _, k in batch.shaken}
        active_set = set(batch.active)
        for k, (grasp, result) in enumerate(zip(batch.grasps, batch.results)):
            result.planned_state = batch.planned_states[k]
            result.mocap_pose = batch.mocaps[k]
            result.squeeze_source = "planner" if grasp.squeeze_joints_rad is not None else self.squeeze.rule
            result.pregrasp_source = "planner" if grasp.pregrasp_joints_rad is not None else "rule"
            stages = ["check"] + (["close"] if k in active_set else []) + (["shake", "post"] if k in shaken_set else [])
            result.timings_s = {stage: batch.timings_s[stage] / counts[stage] for stage in stages}
        return batch.results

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
                failed = verdict.failed_during_hold(protocol, own, reference_states[g], self.reader.object)
                if not failed:
                    keep.append(g)
            alive = np.array(keep, dtype=np.int64)
        return [np.concatenate(p, axis=1) for p in pieces], reset
