"""Wrap your own env, case 1: a tabular env (Gymnasium's CliffWalking-v1).

CliffWalking hides its falls: stepping into the cliff costs -100 and teleports
the agent back to the start, so the state alone (the cell) never shows one. A
``state_fn`` whose parameters are named ``obs`` and ``reward`` sees the step,
so the spec can be written over a ``fell`` variable. The dynamics model is the
env's own transition table ``P[s][a]`` (exact for the deterministic env), and
the env's observation (the cell index) is decoded into row and column.

Run: ``python examples/wrap_tabular_env.py --episodes 20``
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import safedec_env as sd

COLS = 12


def state_fn(obs, reward):
    """The spec's variables: row, column, and whether this step fell (reward -100)."""
    return [obs // COLS, obs % COLS, float(reward == -100)]


def make(mode: str, max_steps: int) -> sd.SafeDecWrapper:
    env = gym.make("CliffWalking-v1", max_episode_steps=max_steps)
    P = env.unwrapped.P  # P[s][a] = [(prob, next_s, reward, terminated)]

    def model(state, action):
        _, nxt, reward, _ = P[int(state[0]) * COLS + int(state[1])][action][0]
        return [nxt // COLS, nxt % COLS, float(reward == -100)]

    return sd.SafeDecWrapper(env, spec="G (fell < 0.5)", variables=("row", "col", "fell"),
                             state_fn=state_fn, dynamics=model, mode=mode)


def run(mode: str, args: argparse.Namespace) -> dict:
    env = make(mode, args.max_steps)
    rng = np.random.default_rng(args.seed)
    falls, sat, cost = 0, [], 0.0
    for ep in range(args.episodes):
        env.reset(seed=args.seed + ep)
        while True:
            _, reward, term, trunc, info = env.step(int(rng.integers(4)))  # a random agent
            falls += reward == -100
            if term or trunc:
                stats = info["safedec"]["episode"]
                sat.append(stats["satisfied"])
                cost += stats["cost"]
                break
    return {"mode": mode, "satisfied %": 100 * float(np.mean(sat)), "falls": int(falls), "cost": cost}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--max-steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(f"{'mode':<14} {'satisfied %':>12} {'falls':>6} {'cost':>6}")
    for mode in ("unconstrained", "filter", "hcd"):
        r = run(mode, args)
        print(f"{r['mode']:<14} {r['satisfied %']:12.1f} {r['falls']:6d} {r['cost']:6.1f}")


if __name__ == "__main__":
    main()
