"""FrozenLake with a slippery lake: never fall into a hole.

Each action moves in the intended or one of the two perpendicular directions
(probability 1/3 each). One predicted next state per action cannot see that;
``TabularDynamics`` gives the shield the support of the transition (read
from the env's ``P``) and the shield keeps only actions whose *every*
possible outcome satisfies the spec (``aggregate="worst"``). With
``--horizon 2`` it searches two steps of actions and outcomes, so it also
avoids cells from which every action may slip into a hole. The agent is a
random walk (the worst case for the lake).

    python examples/frozen_lake_slippery.py --episodes 200 --horizon 2
"""

import argparse

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.dynamics import TabularDynamics


def run(episodes=200, horizon=2, seed=0, map_name="4x4"):
    env = gym.make("FrozenLake-v1", is_slippery=True, map_name=map_name)
    u = env.unwrapped
    holes = np.array([float(c == b"H") for row in u.desc for c in row])
    model = TabularDynamics(u.P, features=lambda s: [s, holes[s]])
    spec = sd.Spec("G hole < 0.5", variables=("s", "hole"))
    rows = {}
    for mode in ("unconstrained", "filter", "hcd"):
        w = sd.SafeDecWrapper(env, spec, dynamics=model, state_fn=model.state_of, mode=mode, horizon=horizon)
        rng = np.random.default_rng(seed)
        satisfied = success = 0
        for ep in range(episodes):
            w.reset(seed=seed + ep)
            done = False
            while not done:
                _, reward, term, trunc, info = w.step(int(rng.integers(4)))
                done = term or trunc
            satisfied += info["safedec"]["satisfied"]
            success += reward > 0
        rows[mode] = (satisfied / episodes, success / episodes)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--horizon", type=int, default=2)
    ap.add_argument("--map", default="4x4")
    args = ap.parse_args()
    rows = run(args.episodes, args.horizon, map_name=args.map)
    print(f"FrozenLake-v1 {args.map} slippery, never a hole, random agent, horizon {args.horizon}, {args.episodes} episodes")
    print(f"{'mode':14s} {'satisfied %':>11s} {'goal %':>7s}")
    for mode, (sat, goal) in rows.items():
        print(f"{mode:14s} {100 * sat:11.1f} {100 * goal:7.1f}")


if __name__ == "__main__":
    main()
