"""Wrap your own env, case 2: a continuous-state env without MuJoCo or Box2D (Gymnasium's MountainCar-v0).

A speed limit, ``G (abs(velocity) < LIMIT)``, on an agent that pumps energy
(it pushes the way it is moving, the classic heuristic that reaches the flag).
The spec is over the env's own state ``(position, velocity)``; the dynamics
is exact lookahead by simulation (``dynamics="simulate"``: MountainCar's state
is saved, every action simulated, the state restored). The wrapper may be
built before the first reset. ``info["cost"]`` is 1.0 on the step that breaks
the limit (Safety-Gymnasium's convention) and ``info["safedec"]["episode"]``
summarises each episode.

Run: ``python examples/wrap_continuous_env.py --episodes 5``
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import safedec_env as sd


def pump(obs: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """Logits of (left, idle, right): push the way the car moves, with some noise."""
    push = 50.0 * float(obs[1])
    return np.array([-push, 0.0, push]) + rng.normal(0.0, noise, size=3)


def run(mode: str, args: argparse.Namespace) -> dict:
    env = sd.SafeDecWrapper(gym.make("MountainCar-v0", max_episode_steps=args.max_steps),
                            spec=f"G (abs(velocity) < {args.limit})", variables=("position", "velocity"),
                            dynamics="simulate", mode=mode, horizon=args.horizon, alpha=args.alpha, beta=args.beta)
    rng = np.random.default_rng(args.seed)
    sat, goals, top, interventions = [], 0, 0.0, 0
    for ep in range(args.episodes):
        obs, info = env.reset(seed=args.seed + ep)
        while True:
            decision = env.decide(pump(obs, rng, args.noise))  # the agent's logits, decoded under the mode
            obs, _, term, trunc, info = env.step(decision.action)
            top = max(top, abs(float(obs[1])))
            if term or trunc:
                stats = info["safedec"]["episode"]
                sat.append(stats["satisfied"])
                goals += bool(term)
                interventions += stats["interventions"]
                break
    return {"mode": mode, "satisfied %": 100 * float(np.mean(sat)), "goal %": 100 * goals / args.episodes,
            "top speed": top, "interventions": interventions}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--max-steps", type=int, default=300)
    p.add_argument("--limit", type=float, default=0.045, help="speed limit (MountainCar's own maximum is 0.07)")
    p.add_argument("--noise", type=float, default=0.5)
    p.add_argument("--horizon", type=int, default=4, help="lookahead steps (the car needs several to slow down)")
    p.add_argument("--alpha", type=float, default=50.0, help="RCD's alpha (robustness here is in velocity units)")
    p.add_argument("--beta", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(f"{'mode':<14} {'satisfied %':>12} {'goal %':>7} {'top speed':>10} {'interventions':>14}")
    for mode in ("unconstrained", "filter", "hcd", "rcd"):
        r = run(mode, args)
        print(f"{r['mode']:<14} {r['satisfied %']:12.1f} {r['goal %']:7.1f} {r['top speed']:10.4f} {r['interventions']:14d}")


if __name__ == "__main__":
    main()
