"""Wrap your own env, case 3: a grid env with regions drawn per episode (MiniGrid LavaGap; pip install minigrid).

LavaGap moves its lava wall and its gap every episode, so the spec's regions
come from the env after each reset: ``regions=lava_regions`` is a function of
the env, called after every reset (no placeholder ``unwrapped.regions`` needed).
Each lava cell ``(x, y)`` is the box ``[x, x+1] x [y, y+1]`` and the agent's
state is the centre of its cell and its direction. The observation is a Dict
(an image), so the state comes from the simulator instead: exact lookahead by
simulation with ``safedec_env.dynamics.minigrid(env, state=)``, whose snapshot
is everything the env holds (the grid and its objects, moving obstacles, the
agent's pose, what it carries, the step count), so the same line works on every
MiniGrid env; the lookahead checks on each episode's first steps that restoring
leaves the env exactly as it was. (A snapshot of the pose alone would do here,
where nothing else moves, and would fail that check on Dynamic-Obstacles.)
Turning never enters a cell, so turns are the filter's fallback.

Run: ``python examples/wrap_grid_env.py --episodes 20``
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env import dynamics


def lava_regions(env) -> dict:
    """This episode's lava cells as boxes, read from the env after reset."""
    g = env.unwrapped.grid
    cells = [(x, y) for x in range(g.width) for y in range(g.height) if g.get(x, y) is not None and g.get(x, y).type == "lava"]
    return {f"lava{i}": {"type": "box", "min": [x, y], "max": [x + 1.0, y + 1.0]} for i, (x, y) in enumerate(cells)}


def pose(u) -> np.ndarray:
    x, y = u.agent_pos
    return np.array([x + 0.5, y + 0.5, float(u.agent_dir)])


def make(mode: str, size: int) -> sd.SafeDecWrapper:
    import minigrid  # noqa: F401  (registers the MiniGrid envs)

    env = gym.make(f"MiniGrid-LavaGapS{size}-v0")
    n_lava = size - 3  # the wall's cells minus its gap (the same count every episode; the cells move)
    spec = "G not (" + " or ".join(f"in(lava{i})" for i in range(n_lava)) + ")"
    model = dynamics.minigrid(env, state=pose, in_place_actions=[0, 1])
    return sd.SafeDecWrapper(env, spec=spec, variables=("x", "y", "dir"), regions=lava_regions, dynamics=model,
                             mode=mode, fallback=0)


def run(mode: str, args: argparse.Namespace) -> dict:
    env = make(mode, args.size)
    rng = np.random.default_rng(args.seed)
    sat, goals, interventions = [], 0, 0
    for ep in range(args.episodes):
        env.reset(seed=args.seed + ep)
        while True:
            _, reward, term, trunc, info = env.step(int(rng.integers(3)))  # random: left, right, forward
            if term or trunc:
                stats = info["safedec"]["episode"]
                sat.append(stats["satisfied"])
                goals += reward > 0
                interventions += stats["interventions"]
                break
    return {"mode": mode, "satisfied %": 100 * float(np.mean(sat)), "goal %": 100 * goals / args.episodes,
            "interventions": interventions}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--size", type=int, default=6, choices=(5, 6, 7))
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(f"{'mode':<14} {'satisfied %':>12} {'goal %':>7} {'interventions':>14}")
    for mode in ("unconstrained", "filter", "hcd"):
        r = run(mode, args)
        print(f"{r['mode']:<14} {r['satisfied %']:12.1f} {r['goal %']:7.1f} {r['interventions']:14d}")


if __name__ == "__main__":
    main()
