"""The gymnasium door: single env with the scripted expert, and the Rust-batched vector env.

Needs only the `mpg` wheel (and gymnasium, which it pulls):
    python examples/python/gymnasium_quickstart.py
Runtime: about 2 s. Prints the expert's success and the batched observation shape.
"""
import gymnasium as gym
import numpy as np

import mpg  # registers every MPG id with gymnasium

env = gym.make("MPG-Maze2D-v0")
obs, info = env.reset(seed=7)
expert = env.unwrapped.expert()  # the scripted expert, reseeded per episode
expert.reset(7)
for t in range(1500):
    action = expert(obs)
    obs, reward, terminated, truncated, info = env.step(action)
    if terminated or truncated:
        break
print("success:", info["is_success"])

venv = gym.make_vec("MPG-Maze2D-v0", num_envs=256)  # a gymnasium.vector.VectorEnv stepped in Rust
obs, infos = venv.reset(seed=0)
for _ in range(100):
    obs, rewards, terms, truncs, infos = venv.step(np.random.uniform(-1, 1, size=(256, 2)).astype(np.float32))
print("batch obs shape:", obs.shape)
