"""Score one grasp in CoToGrasp-v1 with the core install alone (no torch, no extras).

    pip install cotograsp-gym && python examples/score_one_grasp.py

An episode pins a hand, an object and the requested contact topology; the action is a grasp
(here a random one, decoded from the [-1, 1] action box); ``info`` holds the verdict.
"""

import gymnasium

import cotograsp_gym  # noqa: F401  (registers CoToGrasp-v1 with Gymnasium)

env = gymnasium.make("CoToGrasp-v1", hand="allegro", objects=["primitives/box_5cm"], protocol="paper")
observation, info = env.reset(seed=0, options={"topology": "m4"})  # m4: the tripod
print("object points:", observation["points"].shape, "requested:", info["requested_topology"])
observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
print(f"held: {info['is_success']}, achieved type: {info['topology_label']}, "
      f"displacement: {info['displacement_m']:.3f} m, reward: {reward:.2f}")
env.close()
