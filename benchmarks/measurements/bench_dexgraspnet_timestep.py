"""The timestep and servo damping of the ``dexgraspnet`` protocol: what is stable with kp 1000.

DexGraspNet's drives are stiffness 1000 / damping 0 in Isaac Gym at 1/60 s with 2 substeps
(docs/sources.md#dexgraspnet-validation). PhysX drives are implicit; MuJoCo's implicitfast
integrates the actuator's damping implicitly but not its stiffness, so the protocol's dt and kv
are measured here, on both hands:

1. **Free-hand step response.** The hand far from the object, every joint started 0.02 rad
   off a half-closed target, held for the protocol's 100/60 s; printed per (dt, kv): the
   largest joint error at the end and the largest swing (max - min) of any joint over the
   last fifth of the hold (a settled servo: both near 0; a limit cycle: the swing stays).
2. **Grasps.** The 52 distinct grasps of ``tests/data/engine_golden.json`` and
   ``tests/data/handmade_grasps.json``, their penetrating fingers first backed out to under
   0.5 mm (a few damped least-squares steps, as the protocol's push but outward), scored
   under ``dexgraspnet`` with each (dt, kv): the verdict counts, how many verdicts differ
   from the finest dt, and the largest finger joint speed at the six directions' ends.

    python benchmarks/measurements/bench_dexgraspnet_timestep.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.objects import get_object
from cotograsp_gym.sim.contacts import hand_object_penetration_m
from cotograsp_gym.sim.protocols import PROTOCOLS
from cotograsp_gym.sim.shake import ShakeTest

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
HANDS = ("shadow", "allegro")
STEP_RAD = 0.02  # the step of the free-hand response
EASED_PENETRATION_M = 0.0005  # grasps are backed out to under this
EASE_STEP_M = 0.0005  # how far each backing-out step asks the deep bodies to move out


def variant(hz: float, kv: float):
    """The ``dexgraspnet`` protocol at dt = 1 / hz with servo damping kv."""
    base = PROTOCOLS["dexgraspnet"]
    physics = dataclasses.replace(base.physics, timestep_s=1.0 / hz, hand_kv=kv)
    return dataclasses.replace(base, name=f"dexgraspnet-{hz:.0f}hz-kv{kv:g}", physics=physics)


def step_response(hand_id: str, hz: float, kv: float) -> tuple[float, float]:
    """(final error, late swing) of the free hand's step response, rad."""
    hand = load_hand(hand_id)
    test = ShakeTest(hand, get_object("primitives/box_3cm"), variant(hz, kv))
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    target = np.clip(hand.pose("open") + 0.4 * hand.closing_direction, lower + 0.05, upper - 0.05)
    direction = np.where(hand.closing_direction != 0, hand.closing_direction, 1.0)
    data = mujoco.MjData(test.model)
    test.set_grasp_state(data, Grasp(np.eye(3), [0.3, 0.3, 0.3], target), target + STEP_RAD * direction)
    data.ctrl[:] = test._ctrl(target)
    n = test.protocol.steps(test.protocol.hold_s)
    late = []
    for i in range(n):
        mujoco.mj_step(test.model, data)
        if i >= n - n // 5:
            late.append(data.qpos[test.scene.hand_qpos] - target)
    late = np.array(late)
    return float(np.abs(late[-1]).max()), float((late.max(axis=0) - late.min(axis=0)).max())


def eased(test: ShakeTest, grasp: Grasp, max_steps: int = 30) -> Grasp:
    """``grasp`` with its penetrating fingers backed out to under ``EASED_PENETRATION_M``
    (or as far as ``max_steps`` steps get; a penetrating palm cannot be backed out)."""
    hand = test.hand
    q = np.clip(grasp.joint_angles_rad, hand.joint_lower_rad, hand.joint_upper_rad)
    for _ in range(max_steps):
        test.set_grasp_state(test.data, grasp, q)
        mujoco.mj_forward(test.model, test.data)
        if hand_object_penetration_m(test.scene, test.data) < EASED_PENETRATION_M:
            break
        contacts = test.planned_contacts(test.data)
        step = contacts.push_step_rad(-EASED_PENETRATION_M, -EASE_STEP_M, test.squeeze.push_damping_m)
        q = np.clip(q + step, hand.joint_lower_rad, hand.joint_upper_rad)
    return Grasp(grasp.rotation, grasp.translation_m, q)


def eased_test_grasps() -> list[tuple[str, str, Grasp]]:
    """The distinct (hand, object, grasp) of the two test files, eased."""
    golden = json.loads((DATA / "engine_golden.json").read_text())["cases"]
    handmade = json.loads((DATA / "handmade_grasps.json").read_text())["grasps"]
    items = [(c["hand"], c["object"], c["grasp"]) for c in golden] + [(e["hand"], e["object"], e) for e in handmade]
    seen, out = set(), []
    for hand_id, object_id, g in items:
        fields = [g["rotation"], g["translation_m"], g["joint_angles_rad"]]
        key = json.dumps([hand_id, object_id, fields])
        if key in seen:
            continue
        seen.add(key)
        test = ShakeTest(load_hand(hand_id), get_object(object_id), "dexgraspnet")
        out.append((hand_id, object_id, eased(test, Grasp(*fields))))
    return out


def survey(grasps, hz: float, kv: float) -> tuple[list[str], float, float]:
    """Verdicts, the largest finger speed at the ends (rad/s) and seconds per grasp."""
    verdicts, speed = [], 0.0
    start = time.perf_counter()
    for hand_id, object_id, grasp in grasps:
        hand = load_hand(hand_id)
        test = ShakeTest(hand, get_object(object_id), variant(hz, kv))
        result = test.run(grasp)
        verdicts.append(result.failure_reason or "pass")
        data = mujoco.MjData(test.model)
        dofs = np.array([test.model.jnt_dofadr[test.model.joint(hand.model_name(n)).id] for n in hand.joint_names])
        for final in result.final_states if result.final_states is not None else []:
            mujoco.mj_setState(test.model, data, final, ShakeTest.STATE_SPEC)
            speed = max(speed, float(np.abs(data.qvel[dofs]).max()))
    return verdicts, speed, (time.perf_counter() - start) / len(grasps)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer (dt, kv) pairs")
    args = parser.parse_args(argv)
    rates = (120, 240, 720) if args.quick else (120, 240, 480, 600, 720, 1200)
    dampings = (0.0, 1.0) if args.quick else (0.0, 0.3, 1.0, 3.0, 10.0)
    print("1. free-hand step response: final error / late swing (rad)")
    for hand_id in HANDS:
        for hz in rates:
            cells = [f"kv {kv:4.1f}: {e:7.1e} / {s:7.1e}" for kv in dampings for e, s in [step_response(hand_id, hz, kv)]]
            print(f"  {hand_id:8s} dt 1/{hz:<5d}" + " | ".join(cells), flush=True)
    grasps = eased_test_grasps()
    print(f"2. {len(grasps)} eased test grasps under dexgraspnet")
    finest = None
    for hz, kv in [(hz, 0.0) for hz in sorted(rates, reverse=True)] + [(120, kv) for kv in dampings if kv > 0]:
        verdicts, speed, per_grasp = survey(grasps, hz, kv)
        finest = finest or verdicts
        differ = sum(a != b for a, b in zip(verdicts, finest))
        print(f"  dt 1/{hz:<5d} kv {kv:4.1f}: {dict(Counter(verdicts))}, {differ} differ from dt 1/{max(rates)}, "
              f"finger speed at the ends <= {speed:.2f} rad/s, {per_grasp:.3f} s/grasp", flush=True)


if __name__ == "__main__":
    main()
