"""The tabletop lift test: can the hand pick the object up from a table and hold it?

The robot protocol of the method paper's real-world validation (docs/sources.md#paper-real-world),
in MuJoCo, on one compiled scene with a table (:mod:`cotograsp_gym.sim.table`: the object
rests in its most probable stable pose; gravity along the table's normal; the object's mass
from its volume). Everything stays in the object frame, as in the shake test. One grasp:

1. **Planned grasp check.** The hand at the planned grasp: the object penetration
   pre-filter (``"penetration"``) and the hand's depth in the table (``"table_penetration"``).
   The joint targets (pregrasp, grasp, squeeze) are made as in the shake test.
2. **Approach, close and squeeze** (one open-loop rollout): the palm starts
   ``approach_distance_m`` back along its normal with the fingers at the pregrasp targets
   and moves to the grasp pose at ``approach_speed_m_s``; then the joint targets move
   pregrasp -> grasp over ``close_s`` and grasp -> squeeze over ``squeeze_s``. The object
   rests on the table meanwhile and may be pushed. The hand's depth in the table is read
   every :data:`SWEEP_CHECK_STRIDE` steps (``"table_collision"``).
3. **Lift and hold** (one more rollout, targets held at the squeeze): the palm rises
   ``lift_height_m`` along the table normal at ``lift_speed_m_s``, then holds still for
   ``hold_s`` under gravity.

The verdict is :mod:`cotograsp_gym.sim.lift_verdict`'s; zones are read at the end of the
hold (the one phase, ``"hold"``), MuJoCo's contacts after the squeeze. Timings use the shake
test's stage names: ``"close"`` is the approach + close + squeeze, ``"shake"`` the lift + hold.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.spec import HandSpec
from cotograsp_gym.sim.contacts import hand_table_penetration_m, max_hand_object_force_n
from cotograsp_gym.sim.lift_verdict import Lifted, judge_lift, palm_slices, table_too_deep
from cotograsp_gym.sim.protocols import LiftProtocol, get_protocol
from cotograsp_gym.sim.scene import TablePlane
from cotograsp_gym.sim.shake import ShakeResult, ShakeTest, _Batch
from cotograsp_gym.sim.squeeze import SqueezeRule
from cotograsp_gym.sim.table import GRAVITY_M_S2, TablePlacement, resting_placement

# ours: the hand's depth in the table is read every 5 steps (20 ms at 4 ms) of the approach,
# close and squeeze: the palm moves 2 mm between reads at 0.1 m/s, under the 5 mm limit
SWEEP_CHECK_STRIDE = 5


class LiftTest(ShakeTest):
    """Runs the lift test of a :class:`LiftProtocol` on one (hand, object) scene with a table.

    Args: as :class:`~cotograsp_gym.sim.shake.ShakeTest` (``early_stop`` is accepted and
    unused: the lift has one phase and is judged whole).
    """

    PHASE_NAMES = ("hold",)

    def __init__(self, hand: HandSpec, obj, protocol="lift", squeeze: SqueezeRule | None = None, n_threads: int = 1,
                 early_stop: bool = False):
        protocol = get_protocol(protocol)
        if not isinstance(protocol, LiftProtocol):
            raise TypeError(f"LiftTest runs a LiftProtocol; {protocol.name!r} is a shake protocol (use ShakeTest)")
        self.placement: TablePlacement = resting_placement(obj)
        super().__init__(hand, obj, protocol, squeeze, n_threads=n_threads, early_stop=early_stop)
        self.palm = palm_slices(self.scene.palm_qpos)

    def _table_plane(self) -> TablePlane:
        placement = self.placement
        return TablePlane(tuple(float(v) for v in placement.up), placement.height_m, self.protocol.table_friction,
                          GRAVITY_M_S2)

    def pregrasp_palm_position_m(self, grasp: Grasp) -> NDArray[np.float64]:
        """(3,) the palm's position at the start of the approach, object frame."""
        normal = grasp.rotation @ self.hand.palm_normal
        return grasp.translation_m - self.protocol.approach_distance_m * normal

    def lift_palm_position_m(self, grasp: Grasp) -> NDArray[np.float64]:
        """(3,) the palm's position at the top of the lift, object frame."""
        return grasp.translation_m + self.protocol.lift_height_m * self.placement.up

    def run_batch(self, grasps) -> list[ShakeResult]:
        """Score a batch of grasps of this object (see the module docstring); each result
        carries one phase (``"hold"``) and the readings zones need."""
        grasps = list(grasps)
        if not grasps:
            return []
        batch = self._check_stage(grasps)
        table_depths = self._table_check(batch)
        approach = self._approach_stage(batch)
        lifted = self._lift_stage(batch, approach, table_depths)
        self._judge_and_read(batch, lifted)
        return self._finish(batch)

    def _table_check(self, batch: _Batch) -> NDArray[np.float64]:
        """(K,) the hand's depth in the table at each planned grasp; fails the deep ones."""
        start = time.perf_counter()
        depths = np.zeros(len(batch.grasps))
        for k in range(len(batch.grasps)):
            data = self.reader.contact_data(batch.planned_states[k], batch.mocaps[k])
            depths[k] = hand_table_penetration_m(self.scene, data)
            if batch.results[k] is None and table_too_deep(self.protocol, depths[k]):
                batch.results[k] = ShakeResult(False, "table_penetration", float(batch.penetration[k]))
        batch.active = [k for k in range(len(batch.grasps)) if batch.results[k] is None]
        batch.timings_s["check"] += time.perf_counter() - start
        return depths

    def _approach_controls(self, batch: _Batch, k: int, n_approach: int, n_close: int, n_squeeze: int):
        """The (n, ncontrol) control rows of one grasp's approach, close and squeeze, and the
        (nstate,) state it starts from."""
        grasp = batch.grasps[k]
        pregrasp, planned, squeeze = batch.targets[k]
        data = self.data
        self.set_grasp_state(data, grasp, pregrasp)
        start_m = self.pregrasp_palm_position_m(grasp)
        data.qpos[self.scene.palm_qpos : self.scene.palm_qpos + 3] = start_m
        data.mocap_pos[0] = start_m
        initial = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, initial, self.STATE_SPEC)
        ramp = np.arange(1, n_approach + 1)[:, None] / n_approach
        palm_path = start_m + ramp * (batch.mocaps[k][:3] - start_m)
        close = np.arange(1, n_close + 1)[:, None] / n_close
        press = np.arange(1, n_squeeze + 1)[:, None] / n_squeeze
        joints = np.concatenate([
            np.repeat(pregrasp[None], n_approach, axis=0),
            pregrasp + close * (planned - pregrasp),
            planned + press * (squeeze - planned),
        ])
        controls = np.empty((len(joints), self._n_close_control))
        nu = self.model.nu
        controls[:, :nu] = self._ctrl(joints)
        controls[:, nu:] = batch.mocaps[k]
        controls[:n_approach, nu : nu + 3] = palm_path
        return controls, initial

    def _approach_stage(self, batch: _Batch) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Approach + close + squeeze of the grasps still in, as one rollout; sets their
        initial and settled states. Returns, per grasp still in (A,), the deepest hand-table
        penetration and whether MuJoCo reset its trajectory."""
        start = time.perf_counter()
        protocol, active = self.protocol, batch.active
        steps = [protocol.steps(protocol.approach_s), protocol.steps(protocol.close_s), protocol.steps(protocol.squeeze_s)]
        batch.initial_states = np.empty((len(active), self.nstate))
        controls = np.empty((len(active), sum(steps), self._n_close_control))
        for row, k in enumerate(active):
            controls[row], batch.initial_states[row] = self._approach_controls(batch, k, *steps)
        sweeps = np.zeros(len(active))
        batch.settled = np.empty((0, self.nstate))
        reset = np.zeros(len(active), dtype=bool)
        if active:
            states = self._rollout(batch.initial_states, controls, self.CONTROL_SPEC_CLOSE)
            batch.settled = states[:, -1].copy()
            reset = self._reset_happened(states, batch.initial_states[:, 0])
            checked = list(range(0, states.shape[1], SWEEP_CHECK_STRIDE)) + [states.shape[1] - 1]
            for row, k in enumerate(active):
                for step in checked:
                    data = self.reader.contact_data(states[row, step], batch.mocaps[k])
                    sweeps[row] = max(sweeps[row], hand_table_penetration_m(self.scene, data))
            del states
        self._keep_settled(batch, reset)
        batch.timings_s["close"] = time.perf_counter() - start
        return sweeps, reset

    def _lift_stage(self, batch: _Batch, approach: tuple[NDArray[np.float64], NDArray[np.bool_]],
                    table_depths: NDArray[np.float64]) -> list[Lifted]:
        """Lift + hold of every settled grasp, as one rollout (``approach``: what
        :meth:`_approach_stage` returned)."""
        start = time.perf_counter()
        protocol, shaken = self.protocol, batch.shaken
        n_lift, n_hold = protocol.steps(protocol.lift_s), protocol.steps(protocol.hold_s)
        ramp = np.arange(1, n_lift + 1)[:, None] / n_lift
        controls = np.empty((len(shaken), n_lift + n_hold, self._n_close_control))
        nu = self.model.nu
        for i, (row, k) in enumerate(shaken):
            controls[i, :, :nu] = self._ctrl(batch.targets[k][2])
            controls[i, :, nu:] = batch.mocaps[k]
            rise = protocol.lift_height_m * self.placement.up
            controls[i, :n_lift, nu : nu + 3] = batch.mocaps[k][:3] + ramp * rise
            controls[i, n_lift:, nu : nu + 3] = batch.mocaps[k][:3] + rise
        lifted, (sweeps, approach_reset) = [], approach
        if shaken:
            initial = np.stack([batch.settled[row] for row, _ in shaken])
            states = self._rollout(initial, controls, self.CONTROL_SPEC_CLOSE)
            reset = self._reset_happened(states, initial[:, 0])
            for i, (row, k) in enumerate(shaken):
                lifted.append(Lifted(states[i], bool(reset[i] or approach_reset[row]), batch.settled[row],
                                     float(sweeps[row]), float(table_depths[k]), float(batch.penetration[k])))
        batch.timings_s["shake"] = time.perf_counter() - start
        return lifted

    def _judge_and_read(self, batch: _Batch, lifted: list[Lifted]) -> None:
        """The lift verdict of every lifted grasp, then the readings zones need."""
        start = time.perf_counter()
        up = self.placement.up
        for (_, k), one in zip(batch.shaken, lifted):
            result = judge_lift(self.protocol, one, self.reader.object, self.palm, up)
            if result.final_states is not None:  # reported, not judged: the lift has no force rule
                top = batch.mocaps[k].copy()
                top[:3] += self.protocol.lift_height_m * up
                data = self.reader.contact_data(result.final_states[0], top, self._ctrl(batch.targets[k][2]))
                result.max_contact_force_n = max_hand_object_force_n(self.scene, data)
            batch.results[k] = result
        for result in batch.results:  # one phase: failures before the lift have one NaN too
            if len(result.displacement_m) != len(self.PHASE_NAMES):
                result.displacement_m = np.full(len(self.PHASE_NAMES), np.nan)
                result.rotation_rad = np.full(len(self.PHASE_NAMES), np.nan)
        self._take_readings(batch)
        batch.timings_s["post"] = time.perf_counter() - start
