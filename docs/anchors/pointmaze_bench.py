"""Speed anchor for Maze2D: Gymnasium-Robotics PointMaze_Large-v3 on MuJoCo.

Random actions, the unwrapped env in one process, resets included; prints one JSON line.
Run in a venv with `pip install gymnasium-robotics mujoco`.
"""
import json
import sys
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np

gym.register_envs(gymnasium_robotics)
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
env = gym.make("PointMaze_Large-v3").unwrapped
rng = np.random.default_rng(0)
actions = rng.uniform(-1, 1, size=(65_536, 2)).astype(np.float32)
env.reset(seed=0)
t = 0
t0 = time.perf_counter()
for i in range(steps):
    _, _, term, trunc, _ = env.step(actions[i % len(actions)])
    t += 1
    if term or trunc or t >= 800:
        env.reset()
        t = 0
dt = time.perf_counter() - t0
print(json.dumps({"id": "PointMaze_Large-v3", "steps": steps, "seconds": dt, "steps_per_sec": steps / dt}))
