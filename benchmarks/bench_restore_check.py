"""What SimulationLookahead's restore check costs per step on CartPole-v1 (SafeDecWrapper, hcd, exact
lookahead by simulation, random actions): the check by the quick probe (the default), the check by the
walk (what every check did before the quick probe), and no check (``verify=0``), in alternating blocks of
the same seeded steps in one process, CPU time of this thread.

    python benchmarks/bench_restore_check.py [--blocks 12] [--steps 400]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from safedec_env.simulators import classic_control
from safedec_env.wrapper import SafeDecWrapper


def make(verify: int, quick: bool) -> gym.Env:
    env = gym.make("CartPole-v1")
    model = classic_control(env, verify=verify)
    model._quick = quick  # False: every check walks the env's objects (the probe before the quick one)
    return SafeDecWrapper(env, spec="G (abs(theta) < 0.2)", variables=["x", "x_dot", "theta", "theta_dot"],
                          dynamics=model, mode="hcd")


def block(env: gym.Env, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    t0 = time.thread_time()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    return (time.thread_time() - t0) / len(actions)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=12)
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args(argv)
    variants = {"verify=3, quick probe (default)": make(3, True), "verify=3, walk (before)": make(3, False),
                "verify=0 (no check)": make(0, True)}
    rng = np.random.default_rng(0)
    times = {name: [] for name in variants}
    for b in range(args.blocks):
        actions = rng.integers(0, 2, size=args.steps)
        for name, env in variants.items():
            times[name].append(block(env, actions, b))
    base = float(np.median(times["verify=0 (no check)"]))
    print(f"CPU us per wrapped CartPole step, median of {args.blocks} alternating blocks of {args.steps}")
    for name, t in times.items():
        print(f"{name:<34} {1e6 * float(np.median(t)):8.1f}  ({float(np.median(t)) / base:.2f}x no check)")


if __name__ == "__main__":
    main()
