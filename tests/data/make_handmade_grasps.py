"""Build ``tests/data/handmade_grasps.json``: four hand-written grasps.

Run from the repository root::

    .venv/bin/python tests/data/make_handmade_grasps.py

Deterministic (no random numbers; MuJoCo is deterministic on one build), JSON only.

Each grasp starts from a hand-chosen palm pose (R, t) in the object frame and hand-chosen
open and target joint vectors, all written out below. The grasp joint vector is then found in
simulation by closing onto the object ("close until contact", GraspIt style):

- the palm sits on its mocap weld at (R, t) and the object is held at the origin (reset every
  step), so closing cannot push it away;
- the joint targets ramp linearly open -> target over 70 % of ``CLOSE_S`` and then stay;
- when a hand body first touches the object (a MuJoCo hand-object contact with negative
  distance), every joint on the chain palm -> that body is frozen at its current angle, while
  the joints distal to it keep closing (so a finger whose proximal phalanx touches still wraps);
- the grasp is the hand's joint angles at the end.

The planned grasp must not penetrate deeper than 1 cm (the shake test's pre-filter); the
script checks it. It then scores each grasp with :class:`cotograsp_gym.sim.shake.ShakeTest` under
``paper`` (the protocol the tests assert) and ``bench`` (recorded for information only) and
writes what it measured: success, failure reason, displacements, rotations, the pre-physics
zones at the planned grasp, the held zones at the end of the shake (zones touching at the end
of at least half of the six directions, :func:`cotograsp_gym.sim.contacts.held_zones`) and the
topology label. The measured fields are a record, not the test's expectation: the tests
re-run the shake test themselves.

Palm frames (hands/<hand>/hand.toml): Shadow palm normal -y, fingers +z, thumb +x, palmar face
of the palm box at y = -0.0111 m; Allegro palm normal +x, fingers +z, index finger +y, palmar
face at x = +0.0111 m, palm box z in [-0.095, 0] m (its origin is at the knuckle line).
Objects: primitives/can is a cylinder of radius 0.033 m, half-length 0.06 m, axis = object z;
primitives/box_3cm a cube of half-size 0.015 m, faces normal to the object axes.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import mujoco
import numpy as np

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.objects import get_object
from cotograsp_gym.sim.contacts import geometric_zones, hand_object_penetration_m, held_zones
from cotograsp_gym.sim.shake import ShakeTest
from cotograsp_gym.taxonomy import get_topology
from cotograsp_gym.topology import classify

OUT = Path(__file__).with_name("handmade_grasps.json")
CLOSE_S = 1.0  # closing simulation length (targets ramp over the first 70 %)
CLOSE_PROTOCOL = "paper"  # physics and material of the closing simulation
MAX_PLANNED_PENETRATION_M = 0.01  # the shake test rejects deeper planned grasps
PROTOCOLS_MEASURED = ("paper", "bench")

# --------------------------------------------------------------------------- the grasps
# Joint vectors are given as {joint: angle (rad)}; joints not listed keep the hand's "open"
# pose (hands/<hand>/hand.toml [poses.open]: all 0 except Allegro thj0 0.263, thj1 1.1).
# Shadow names omit the "robot0:" prefix. Values are inside the joint limits.

_SHADOW_FINGERS_CLOSED = {f"{f}J{j}": 1.5 for f in ("FF", "MF", "RF", "LF") for j in (2, 1, 0)}
_ALLEGRO_FINGERS_CLOSED = {f"{f}j{j}": 1.5 for f in ("ff", "mf", "rf") for j in (1, 2, 3)}

SPECS = [
    {
        "name": "shadow_can_power",
        "hand": "shadow",
        "object": "primitives/can",
        "kind": "power",
        "description": (
            "Power wrap of the can from its +x side. Palm facing the can (palm normal -y_palm "
            "= -x_obj), across-palm axis x_palm along the can axis z_obj, fingers (+z_palm) "
            "pointing along +y_obj so that they curl around the can axis. The palmar face "
            "is 6 mm from the can surface "
            "(t_x = 0.033 radius + 0.006 gap + 0.0111 palm half-thickness), the can centre is "
            "7.5 cm up the fingers from the palm origin (level with the distal palm, just below "
            "the knuckles at z_palm 0.095) and 1 cm towards the little finger (t_z = +0.01). "
            "Open: fingers straight, thumb rotated 0.6 rad towards the palm; target: fingers "
            "flexed 1.5 rad at J2/J1/J0, thumb flexed round the can (THJ3 1.2, THJ0 -1.2)."
        ),
        # columns: palm x -> +z_obj, palm y -> +x_obj, palm z -> +y_obj
        "rotation": [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],
        "translation_m": [0.0501, -0.075, 0.01],
        "open": {"THJ4": 0.6, "THJ3": 0.0},
        "target": {
            **_SHADOW_FINGERS_CLOSED,
            "THJ4": 0.6, "THJ3": 1.2, "THJ2": 0.2, "THJ1": 0.5, "THJ0": -1.2,
        },
    },
    {
        "name": "shadow_box_3cm_pinch",
        "hand": "shadow",
        "object": "primitives/box_3cm",
        "kind": "pinch",
        "description": (
            "Pinch of the 3 cm cube between the index fingertip and the thumb tip, about 5 cm "
            "in front of the palm at the index knuckle. At the hand-chosen pinch pose (index "
            "FFJ2 1.3, FFJ1 0.2, FFJ0 1.3: fingertip curled down towards the palm; thumb THJ4 "
            "0.2, THJ3 0.3, THJ2 0.2, THJ1 -0.5, THJ0 -1.3: thumb lying under the index tip) "
            "the two pads are 4.3 cm apart; the cube centre is put midway between them, its "
            "x face normal along the index -> thumb pad line (15 deg off the palm normal "
            "towards the thumb side) and its z axis along the fingers. The other fingers stay "
            "straight, clear of the cube. Open = that pose opened 0.3 rad on the closing "
            "joints, target = closed 0.6 rad further (clipped to the limits); only the index "
            "and thumb close."
        ),
        # rows are the object axes in palm coordinates (R maps palm -> object)
        "rotation": [[0.266, 0.962, 0.06], [-0.964, 0.267, 0.0], [-0.016, -0.058, 0.998]],
        "translation_m": [0.0313, 0.0504, -0.0963],
        "open": {
            "FFJ2": 1.0, "FFJ1": 0.0, "FFJ0": 1.0,
            "THJ4": 0.2, "THJ3": 0.0, "THJ2": -0.1, "THJ1": -0.5, "THJ0": -1.0,
        },
        "target": {
            "FFJ2": 1.571, "FFJ1": 0.8, "FFJ0": 1.571,
            "THJ4": 0.2, "THJ3": 0.9, "THJ2": 0.209, "THJ1": -0.5, "THJ0": -1.571,
        },
    },
    {
        "name": "allegro_can_power",
        "hand": "allegro",
        "object": "primitives/can",
        "kind": "power",
        "description": (
            "Power wrap of the can from its +x side. Palm facing the can (palm normal +x_palm "
            "= -x_obj), across-palm axis y_palm along the can axis z_obj, fingers (+z_palm) "
            "along +y_obj so that they curl around the can axis and the thumb (below the palm "
            "at z_palm ~ -0.08) wraps it from the other side. The palmar face is 6 mm from the "
            "can surface (t_x = 0.033 + 0.006 + 0.0111); the can centre is 2 cm below the "
            "knuckle line (t_y = +0.02: in front of the upper palm, z_palm -0.02), centred "
            "across the palm. Open: fingers straight, thumb rotated under the palm (thj0 1.0, "
            "thj1 0.6); target: fingers flexed 1.5 rad at j1/j2/j3, thumb thj2/thj3 1.4."
        ),
        # columns: palm x -> -x_obj, palm y -> +z_obj, palm z -> +y_obj
        "rotation": [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],
        "translation_m": [0.0501, 0.02, 0.0],
        "open": {"thj0": 1.0, "thj1": 0.6, "thj2": 0.0, "thj3": 0.0},
        "target": {**_ALLEGRO_FINGERS_CLOSED, "thj0": 1.0, "thj1": 0.6, "thj2": 1.4, "thj3": 1.4},
    },
    {
        "name": "allegro_box_3cm_pinch",
        "hand": "allegro",
        "object": "primitives/box_3cm",
        "kind": "pinch",
        "description": (
            "Tip pinch of the 3 cm cube between the index fingertip (curled down) and the "
            "thumb tip (coming up from below the palm), about 10 cm in front of the palm. At "
            "the hand-chosen pinch pose (index ffj1 1.2, ffj2 0.7, ffj3 0.4; thumb thj0 1.2, "
            "thj1 0.1, thj2 0.0, thj3 1.0) the pads are 4.6 cm apart, facing each other along "
            "-z_palm; the cube centre is put midway, its x face normal along the index -> thumb "
            "pad line and its z axis along the fingers (projected). Middle and ring fingers "
            "stay straight, clear of the cube. Open = that pose opened 0.3 rad on the closing "
            "joints, target = closed 0.6 rad further (clipped to the limits); only the index "
            "and thumb close."
        ),
        # rows are the object axes in palm coordinates (R maps palm -> object)
        "rotation": [[-0.009, 0.293, -0.956], [-0.999, -0.032, 0.0], [-0.031, 0.956, 0.293]],
        "translation_m": [-0.0331, 0.103, -0.0394],
        "open": {
            "ffj1": 0.9, "ffj2": 0.4, "ffj3": 0.1,
            "thj0": 0.9, "thj1": 0.1, "thj2": -0.189, "thj3": 0.7,
        },
        "target": {
            "ffj1": 1.61, "ffj2": 1.3, "ffj3": 1.0,
            "thj0": 1.396, "thj1": 0.1, "thj2": 0.6, "thj3": 1.6,
        },
    },
]

# --------------------------------------------------------------------------- helpers


def joint_vector(hand: HandSpec, named: dict[str, float]) -> np.ndarray:
    """The hand's open pose with the named joints overridden (Shadow: names without robot0:)."""
    q = hand.pose("open").copy()
    names = list(hand.joint_names)
    for name, value in named.items():
        full = f"robot0:{name}" if hand.id == "shadow" else name
        q[names.index(full)] = value
    if np.any(q < hand.joint_lower_rad - 1e-9) or np.any(q > hand.joint_upper_rad + 1e-9):
        raise ValueError(f"joint vector {named} leaves the {hand.id} joint limits")
    return np.clip(q, hand.joint_lower_rad, hand.joint_upper_rad)


def proper_rotation(rows: list[list[float]]) -> np.ndarray:
    """The rotation nearest to a hand-written (rounded) matrix (SVD projection onto SO(3))."""
    u, _, vt = np.linalg.svd(np.asarray(rows, dtype=np.float64))
    rotation = u @ vt
    if np.linalg.det(rotation) < 0:
        raise ValueError("hand-written rotation is a reflection")
    return rotation


def joint_chains(test: ShakeTest) -> dict[int, list[int]]:
    """Body id -> indices (hand joint order) of the joints on the chain palm -> that body."""
    model = test.model
    joint_ids = [model.joint(test.hand.model_name(n)).id for n in test.hand.joint_names]
    index_of_body = {int(model.jnt_bodyid[j]): k for k, j in enumerate(joint_ids)}
    chains = {}
    for body in range(model.nbody):
        chain, current = [], body
        while current > 0:
            if current in index_of_body:
                chain.append(index_of_body[current])
            current = int(model.body_parentid[current])
        chains[body] = chain
    return chains


def close_until_contact(
    test: ShakeTest,
    rotation: np.ndarray,
    translation: np.ndarray,
    q_open: np.ndarray,
    q_target: np.ndarray,
) -> np.ndarray:
    """Close open -> target with the palm held and the object fixed; freeze links on contact."""
    model, data, scene = test.model, test.data, test.scene
    test.set_grasp_state(data, Grasp(rotation, translation, q_open), q_open)
    chains = joint_chains(test)
    hand_geoms, object_geoms = set(scene.hand_geoms.tolist()), set(scene.object_geoms.tolist())
    oq, od = scene.object_qpos, scene.object_dof
    frozen = np.zeros(len(q_open), dtype=bool)
    target = q_open.copy()
    n_steps = int(round(CLOSE_S / model.opt.timestep))
    for k in range(n_steps):
        ramp = q_open + min(1.0, (k + 1) / (0.7 * n_steps)) * (q_target - q_open)
        target = np.where(frozen, target, ramp)
        data.ctrl[:] = test._ctrl(target)
        mujoco.mj_step(model, data)
        data.qpos[oq : oq + 3] = 0.0
        data.qpos[oq + 3 : oq + 7] = (1.0, 0.0, 0.0, 0.0)
        data.qvel[od : od + 6] = 0.0
        mujoco.mj_forward(model, data)
        q = data.qpos[scene.hand_qpos]
        for c in range(data.ncon):
            contact = data.contact[c]
            pair = {int(contact.geom1), int(contact.geom2)}
            hand_side = pair & hand_geoms
            if hand_side and pair & object_geoms and contact.dist < 0.0:
                for j in chains[int(model.geom_bodyid[hand_side.pop()])]:
                    if not frozen[j]:
                        frozen[j] = True
                        target[j] = q[j]
    return data.qpos[scene.hand_qpos].copy()


def _floats(values) -> list[float | None]:
    array = np.asarray(values, dtype=np.float64).ravel()
    return [float(v) if np.isfinite(v) else None for v in array]


def measure(test: ShakeTest, grasp: Grasp) -> dict:
    """Shake-test one grasp and read its zones and label (what the tests check)."""
    handprint = load_handprint(test.hand, "dense")
    result = test.run(grasp)
    held, label, score = None, None, None
    if result.final_states is not None:
        per_direction = []
        for final in result.final_states:
            mujoco.mj_setState(test.model, test.data, final, ShakeTest.STATE_SPEC)
            mujoco.mj_forward(test.model, test.data)
            per_direction.append(geometric_zones(test.scene, test.data, test.obj, handprint))
        held = sorted(held_zones(per_direction))
        topology = classify(held, test.hand.library)
        label, score = topology.label, topology.score
    matched = label is not None and label not in ("unknown", "none")
    return {
        "success": bool(result.success),
        "failure_reason": result.failure_reason,
        "penetration_m": float(result.penetration_m),
        "displacement_m": _floats(result.displacement_m),
        "rotation_rad": _floats(result.rotation_rad),
        "held_zones": held,
        "label": label,
        "score": None if score is None else float(score),
        "group": get_topology(label).group if matched else None,
        "palm": get_topology(label).palm if matched else None,
    }


def build(spec: dict) -> dict:
    hand = load_hand(spec["hand"])
    obj = get_object(spec["object"])
    rotation = proper_rotation(spec["rotation"])
    translation = np.asarray(spec["translation_m"], dtype=np.float64)
    q_open, q_target = joint_vector(hand, spec["open"]), joint_vector(hand, spec["target"])
    closing = ShakeTest(hand, obj, CLOSE_PROTOCOL)
    q_grasp = np.round(close_until_contact(closing, rotation, translation, q_open, q_target), 6)
    q_grasp = np.clip(q_grasp, hand.joint_lower_rad, hand.joint_upper_rad)
    grasp = Grasp(rotation, translation, q_grasp)

    closing.set_grasp_state(closing.data, grasp, q_grasp)
    mujoco.mj_forward(closing.model, closing.data)
    penetration = hand_object_penetration_m(closing.scene, closing.data)
    if penetration > MAX_PLANNED_PENETRATION_M:
        raise RuntimeError(f"{spec['name']}: planned grasp penetrates {penetration * 1000:.1f} mm")
    handprint = load_handprint(hand, "dense")
    planned = sorted(geometric_zones(closing.scene, closing.data, obj, handprint))

    return {
        "name": spec["name"],
        "hand": hand.id,
        "object": spec["object"],
        "protocol": "paper",
        "kind": spec["kind"],
        "description": spec["description"],
        "rotation": rotation.tolist(),
        "translation_m": translation.tolist(),
        "joint_angles_rad": q_grasp.tolist(),
        "joint_names": list(hand.joint_names),
        "open_joint_angles_rad": q_open.tolist(),
        "target_joint_angles_rad": q_target.tolist(),
        "planned_penetration_m": float(penetration),
        "planned_zones": planned,
        "measured": {
            name: measure(ShakeTest(hand, obj, name), grasp) for name in PROTOCOLS_MEASURED
        },
    }


def _compact(text: str) -> str:
    """Put each innermost list of numbers (or nulls) on one line."""
    return re.sub(
        r"\[\s*((?:-?[\d.eE+-]+|null)(?:,\s*(?:-?[\d.eE+-]+|null))*)\s*\]",
        lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]",
        text,
    )


def main() -> int:
    grasps = [build(spec) for spec in SPECS]
    payload = {
        "generated_by": "tests/data/make_handmade_grasps.py",
        "mujoco_version": mujoco.__version__,
        "note": (
            "Hand-written grasps, joints found by closing until contact in "
            "simulation. 'measured' is what ShakeTest gave when this file was written "
            "(paper asserted by tests/test_shake.py; bench for information only)."
        ),
        "grasps": grasps,
    }
    OUT.write_text(_compact(json.dumps(payload, indent=2, allow_nan=False)) + "\n")
    for g in grasps:
        for name, m in g["measured"].items():
            finite = [x for x in m["displacement_m"] if x is not None]
            worst = max(finite) if finite else float("nan")
            print(
                f"{g['name']:24s} {name:5s} success={m['success']!s:5s} "
                f"reason={m['failure_reason']} "
                f"max_disp={worst * 1000:.1f}mm held={m['held_zones']} label={m['label']} "
                f"group={m['group']} palm={m['palm']} "
                f"(planned pen {g['planned_penetration_m'] * 1000:.2f} mm)"
            )
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
