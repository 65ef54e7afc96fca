"""rgb_array rendering, in a subprocess with MUJOCO_GL=egl (the GL back-end is chosen when
mujoco is imported, so it cannot be switched inside this test process)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SCRIPT = """
import json, numpy as np, gymnasium as gym, cotograsp_gym
from cotograsp_gym.grasp import Grasp
record = [g for g in json.load(open(sys_path))["grasps"] if g["hand"] == "shadow"][0]
env = gym.make("CoToGrasp-v1", objects=[record["object"]], render_mode="rgb_array")
env.reset(seed=0)
grasp = Grasp(np.array(record["rotation"]), np.array(record["translation_m"]), np.array(record["joint_angles_rad"]))
env.unwrapped.step_grasp(grasp)
image = env.render()
print(image.shape, image.dtype, float(image.std()), *image[0, 0])
"""


def test_rgb_array_render_shows_the_scene(tmp_path):
    grasps_file = os.path.join(os.path.dirname(__file__), "data", "handmade_grasps.json")
    code = f"sys_path = {grasps_file!r}\n" + SCRIPT
    env = dict(os.environ, MUJOCO_GL="egl")
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    if result.returncode != 0 and "EGL" in result.stderr and "gl" in result.stderr.lower():
        pytest.skip(f"no EGL on this machine: {result.stderr.splitlines()[-1]}")
    assert result.returncode == 0, result.stderr
    shape, dtype, spread, *corner = result.stdout.split(")")[0] + ")", *result.stdout.split(")")[1].split()
    assert shape == "(480, 640, 3)" and dtype == "uint8"
    assert float(spread) > 5.0  # not a blank frame
    from cotograsp_gym.sim.rendering import BACKGROUND_RGB

    assert tuple(int(c) for c in corner) == BACKGROUND_RGB  # neutral, not the asset's green sky
