#!/usr/bin/env python3
"""How much error Block Stacking's physics forgives in a grasp and in a placement.

    .venv/bin/python scripts/stacking_tolerance.py [--episodes 8]

Two scripted probes on `MPG-BlockStacking-v0` (purple on blue), through the Python
package, each a grid of deliberate errors:

- grasp: the hand closes on the purple block `gx` off its centre along x and `gz` above
  the height the expert grasps at; it counts the episodes where the block is lifted
  more than 15 cm;
- place: the expert fetches and lifts the block, then the probe carries it over the blue
  one `off` off its centre, lowers it to `gap` above its resting height, opens the
  fingers and retreats; it counts the episodes that end in success.

The question it answers is where a clone that fails can fail: an error the physics
forgives is not where a policy loses the task. The figures are in docs/RESULTS.md
(Block Stacking).
"""
import argparse

import numpy as np

import mpg

ENV = "MPG-BlockStacking-v0"
HALF = 0.04  # half the block's edge
HOLD = HALF + 0.008 + 0.004  # palm centre over the block's centre at the expert's grasp
STEP = 0.01  # metres per unit action


def act(ax, az, grip):
    return np.array([np.clip(ax, -1, 1), np.clip(az, -1, 1), grip], dtype=np.float32)


def grasp(seed, gx, gz):
    """Purple block's height after closing off-centre by (gx, gz) and lifting."""
    env = mpg.MPGEnv(ENV)
    obs, _ = env.reset(seed=seed)
    phase, squeeze = "fetch", 0
    for _ in range(400):
        hand, top = obs[0:3], obs[8:11]
        if phase == "fetch":
            dx = top[0] + gx - hand[0]
            if abs(dx) > 0.002:
                a = act(dx * 25, (0.22 - hand[2]) / STEP, -1.0)
            else:
                dz = top[2] + HOLD + gz - hand[2]
                a = act(0.0, max(dz / STEP, -0.4), -1.0)
                phase = "close" if abs(dz) < 0.002 else phase
        elif phase == "close":
            a = act(0.0, 0.0, 1.0)
            squeeze += 1
            phase = "lift" if squeeze > 12 else phase
        else:
            a = act(0.0, (0.3 - hand[2]) / STEP, 1.0)
        obs, *_ = env.step(a)
    return float(obs[10])


def place(seed, gap, off):
    """Whether the episode succeeds when the block is let go (off, gap) from its place."""
    env = mpg.MPGEnv(ENV, terminate_on_success=True)
    expert = env.expert()
    obs, _ = env.reset(seed=seed)
    expert.reset(seed)
    phase, release, info = "expert", 0, {}
    for _ in range(500):
        hand, top, bottom, finger = obs[0:3], obs[8:11], obs[11:14], obs[7]
        if phase == "expert":
            a = np.asarray(expert(obs), dtype=np.float32)
            held = finger < 0.055 and abs(top[0] - hand[0]) < 0.015
            if held and top[2] > bottom[2] + 0.09:
                phase = "carry"
        if phase == "carry":
            dx = bottom[0] + off - top[0]
            dz = bottom[2] + 2 * HALF + gap - top[2]
            if abs(dx) > 0.002:
                a = act(dx * 25, (bottom[2] + 0.22 - top[2]) / STEP, 1.0)
            else:
                a = act(0.0, dz / STEP, 1.0)
                if abs(dz) < 0.0015:
                    phase, release = "release", 10
        if phase == "release":
            a = act(0.0, 0.0, -1.0)
            release -= 1
            phase = "retreat" if release <= 0 else phase
        if phase == "retreat":
            a = act(0.0, (0.45 - hand[2]) / STEP, -1.0)
        obs, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            break
    return bool(info.get("is_success", False))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    n = ap.parse_args().episodes
    print("grasp: x offset (m), height error (m) -> lifted / episodes")
    for gx in (0.0, 0.005, 0.01, 0.015, 0.02):
        row = [sum(grasp(s, gx, gz) > 0.15 for s in range(n)) for gz in (-0.01, 0.0, 0.01, 0.02)]
        print(f"  gx {gx:.3f}: gz -0.01/0/0.01/0.02 -> {' / '.join(map(str, row))} of {n}")
    print("place: drop gap (m), x offset (m) -> successes / episodes")
    for gap in (0.003, 0.01, 0.02, 0.03, 0.05):
        row = [sum(place(s, gap, off) for s in range(n)) for off in (0.0, 0.01, 0.02, 0.03, 0.035)]
        print(f"  gap {gap:.3f}: off 0/0.01/0.02/0.03/0.035 -> {' / '.join(map(str, row))} of {n}")


if __name__ == "__main__":
    main()
