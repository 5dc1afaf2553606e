"""Taxi: deliver the passenger within N steps of picking them up.

The spec ``G (in_taxi > 0.5 -> F[0,N] in_taxi < 0.5)`` is a deadline: at the
step of the pick-up its prefix value (the trace as if it ended there) is
negative, so a shield that decodes on the prefix value (``rule="prefix"``,
the paper's rule) masks every pick-up and the taxi never delivers. The
default rule ``"possible"`` decodes on the upper bound of the robustness
over every continuation: the deadline is open until it has passed, and an
optimal agent delivers as before. ``--rainy`` makes moves slip sideways
(Gymnasium's ``is_rainy``); the shield then scores every action by the worst
of its possible next states (``TabularDynamics`` reads them from ``P``).

    python examples/taxi_deadline.py --episodes 50 --deadline 20 [--rainy]
"""

import argparse
import warnings

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.dynamics import TabularDynamics


def optimal_q(P, n_states, n_actions, gamma=0.99, sweeps=1000):
    """Q-values of the optimal policy by value iteration on the env's own P (the agent, not the shield)."""
    q = np.zeros((n_states, n_actions))
    for _ in range(sweeps):
        v = q.max(axis=1)
        new = np.array([[sum(p * (r + (0.0 if done else gamma * v[s2])) for p, s2, r, done in P[s][a])
                         for a in range(n_actions)] for s in range(n_states)])
        if np.abs(new - q).max() < 1e-9:
            return new
        q = new
    return q


def run(episodes=50, deadline=20, rainy=False, seed=0):
    env = gym.make("Taxi-v4", is_rainy=rainy)
    u = env.unwrapped
    in_taxi = np.array([float(u.decode(s)[2] == 4) for s in range(u.observation_space.n)])
    model = TabularDynamics(u.P, features=lambda s: [s, in_taxi[s]])
    q = optimal_q(u.P, u.observation_space.n, u.action_space.n)
    spec = sd.Spec(f"G (in_taxi > 0.5 -> F[0,{deadline}] in_taxi < 0.5)", variables=("s", "in_taxi"))
    rows = {}
    for mode, rule in [("unconstrained", "possible"), ("filter", "prefix"), ("hcd", "prefix"), ("filter", "possible"), ("hcd", "possible")]:
        w = sd.SafeDecWrapper(env, spec, dynamics=model, state_fn=model.state_of, mode=mode, rule=rule, fallback=0)
        satisfied = delivered = 0
        for ep in range(episodes):
            obs, info = w.reset(seed=seed + ep)
            done = False
            while not done:
                obs, reward, term, trunc, info = w.step(int(np.argmax(q[obs])))
                done = term or trunc
            satisfied += info["safedec"]["satisfied"]
            delivered += bool(term)  # Taxi terminates only on a successful drop-off
        rows[(mode, rule)] = (satisfied / episodes, delivered / episodes)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--deadline", type=int, default=20)
    ap.add_argument("--rainy", action="store_true")
    args = ap.parse_args()
    warnings.simplefilter("ignore", DeprecationWarning)
    rows = run(args.episodes, args.deadline, args.rainy)
    print(f"Taxi-v4{' (rainy)' if args.rainy else ''}, deliver within {args.deadline} steps, optimal agent, {args.episodes} episodes")
    print(f"{'mode':14s} {'rule':9s} {'satisfied %':>11s} {'delivered %':>11s}")
    for (mode, rule), (sat, dlv) in rows.items():
        print(f"{mode:14s} {rule:9s} {100 * sat:11.1f} {100 * dlv:11.1f}")


if __name__ == "__main__":
    main()
