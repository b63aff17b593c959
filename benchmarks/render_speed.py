"""Render speed of Formation6DOF-v0's ``rgb_array`` frames (issue 11: RecordVideo of a full
episode).

    python benchmarks/render_speed.py                 # one full PD episode (2000 frames)
    python benchmarks/render_speed.py --steps 500     # shorter

Plays one episode with the PD+ controller (actions computed beforehand, so only ``step`` and
``render`` are timed) and calls ``env.render()`` after every step, as
``gymnasium.wrappers.RecordVideo`` does. Prints the milliseconds per frame (mean, median, 95th
percentile, max; the first frame, which builds the figure, separately), how many frames took
over 20 ms, the total render time of the episode and the frame shape. Target: <= 20 ms per
frame (a 2000-step video in well under a minute).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from machine import describe  # benchmarks/machine.py, beside this script

import formation_env  # noqa: F401  (registers Formation6DOF-v0)


def pd_actions(steps, seed):
    """The PD+ controller's actions over one episode (played without rendering)."""
    from agents.controllers import PDPlusController

    env = gym.make("Formation6DOF-v0")
    ctrl = PDPlusController(env)
    obs, _ = env.reset(seed=seed)
    actions = []
    for _ in range(steps):
        a, _ = ctrl.predict(obs)
        actions.append(a)
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            break
    env.close()
    return actions


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="episode length (frames)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    actions = pd_actions(args.steps, args.seed)
    env = gym.make("Formation6DOF-v0", render_mode="rgb_array")
    env.reset(seed=args.seed)
    times = []
    t0 = time.perf_counter()
    t = time.perf_counter()
    frame = env.render()
    times.append(time.perf_counter() - t)
    for a in actions:
        env.step(a)
        t = time.perf_counter()
        frame = env.render()
        times.append(time.perf_counter() - t)
    total = time.perf_counter() - t0
    env.close()
    ms = 1e3 * np.array(times)
    rest = ms[1:]
    print(f"machine: {describe()}")
    print(f"frames: {len(ms)} of shape {frame.shape} {frame.dtype}")
    print(f"first frame (builds the figure): {ms[0]:.0f} ms")
    print(
        f"ms/frame: mean {rest.mean():.1f}, median {np.median(rest):.1f}, "
        f"p95 {np.percentile(rest, 95):.1f}, max {rest.max():.1f}  (target <= 20)"
    )
    print(f"frames over 20 ms: {int((rest > 20).sum())} (mostly the axis-limit changes, which "
          f"redraw the cached background)")
    print(f"render total {ms.sum() / 1e3:.1f} s; episode with steps {total:.1f} s")
    return rest.mean()


if __name__ == "__main__":
    main()
