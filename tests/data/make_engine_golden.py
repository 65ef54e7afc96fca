"""Records env infos of jittered hand-made grasps: tests/data/engine_golden.json.

Run once with the pre-engine scorer (main at c7e0cc2) to freeze what a grasp scored before the
batched engine; tests/test_scoring.py checks the engine against it. Usage:

    python tests/data/make_engine_golden.py tests/data/engine_golden.json

A third of the grasps get a large jitter (12 mm / 12 deg / 0.25 rad) so that penetration,
displacement and rotation failures are covered.
"""
import json
import sys
from pathlib import Path

import numpy as np

from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.grasp import Grasp

HANDMADE = Path(__file__).resolve().parent / "handmade_grasps.json"


def jitter(hand_id, n, rng):
    records = [r for r in json.loads(HANDMADE.read_text())["grasps"] if r["hand"] == hand_id]
    out = []
    for i in range(n):
        record = records[i % len(records)]
        big = i % 3 == 2
        pos_s, ang_s, q_s = (0.012, 12.0, 0.25) if big else (0.003, 3.0, 0.05)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.deg2rad(ang_s) * rng.uniform()
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        tilt = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        out.append((record["object"], Grasp(tilt @ np.asarray(record["rotation"]),
              np.asarray(record["translation_m"]) + rng.normal(scale=pos_s, size=3),
              np.asarray(record["joint_angles_rad"]) + rng.normal(scale=q_s, size=len(record["joint_angles_rad"])))))
    return out

cases = []
for hand in ("shadow", "allegro"):
    grasps = jitter(hand, 24, np.random.default_rng(123))
    for protocol in ("paper", "bench"):
        env = CoToGraspEnv(hand=hand, objects=sorted({o for o, _ in grasps}), protocol=protocol)
        for i, (obj, g) in enumerate(grasps):
            topo = env.hand.topology_ids[i % len(env.hand.topology_ids)]
            env.reset(seed=i, options={"object": obj, "topology": topo})
            info = env.step_grasp(g)[4]
            cases.append({"hand": hand, "protocol": protocol, "object": obj, "topology": topo,
                          "grasp": {"rotation": g.rotation.tolist(), "translation_m": g.translation_m.tolist(),
                                    "joint_angles_rad": g.joint_angles_rad.tolist()}, "info": info})
        print(hand, protocol, sum(c["info"]["is_success"] for c in cases[-24:]), {c["info"]["failure_reason"] for c in cases[-24:]})
Path(sys.argv[1]).write_text(json.dumps({"generated_by": "tests/data/make_engine_golden.py with the pre-engine scorer (main at c7e0cc2: CoToGraspEnv.step_grasp one grasp at a time, the six directions batched); max_contact_force_n was then read with the pregrasp controls (fixed since)", "cases": cases}, indent=None, default=float))
