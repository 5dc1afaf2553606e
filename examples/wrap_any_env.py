"""SafeDec on a Gymnasium env we did not write: CartPole-v1 under an STL spec of its state.

The spec is over CartPole's own state (x, x_dot, theta, theta_dot); the
dynamics is exact lookahead by simulation (the env's state is saved, each
action simulated, the state restored: ``dynamics="simulate"``); the agent is
a noisy balancing heuristic that lets the cart drift. The script compares the
modes over a few episodes and prints a table per spec (``--modes`` picks them;
every mode monitors the spec and reports ``info["safedec"]``):

- unconstrained: the agent alone (nothing enforced);
- filter:        the wrapper replaces actions predicted to violate (Simplex);
- hcd:           the agent's logits with violating actions masked (``sd.decode``);
- rcd:           the agent's logits biased by ``beta * exp(alpha * r)``.

HCD and RCD act on the agent's *logits*: the agent calls ``env.decide(logits)``
and executes the decision, as below. An agent that only calls ``env.step(a)``
gets a masked action replaced under ``hcd`` (the filter's behaviour, not HCD's
renormalised distribution) and nothing at all from ``rcd``, which masks nothing
and has no distribution to bias.

Two specs by default. ``G (abs(theta) < 0.1)``: a 6-step exact lookahead sees
every fall coming, so the filter and HCD keep it at 100% while the agent
alone fails. ``G (abs(x) < 1 and abs(theta) < 0.15)``: stopping the cart
first needs a push the other way (the pole must tilt back), which takes
longer than 6 steps, so filter and HCD see the boundary too late, while RCD's
bias (large alpha) steers away from the boundary all along. A step-wise
method is only as good as its lookahead on such constraints.

Run: ``python examples/wrap_any_env.py --episodes 5``
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper

VARIABLES = ("x", "x_dot", "theta", "theta_dot")


def agent_logits(obs: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """A balancing heuristic (push towards the side the pole falls to) with noisy logits."""
    x, x_dot, theta, theta_dot = (float(v) for v in obs)
    push = 8.0 * (theta + 0.4 * theta_dot)
    return np.array([-push, push]) + rng.normal(0.0, noise, size=2)


def run(mode: str, spec: str, args: argparse.Namespace) -> dict:
    env = gym.make("CartPole-v1", max_episode_steps=args.max_steps)
    env = SafeDecWrapper(
        env,
        spec=spec,
        variables=VARIABLES,
        dynamics="simulate",
        mode=mode,
        horizon=args.horizon,
        margin=args.margin,
        alpha=args.alpha,
        beta=args.beta,
    )
    rng = np.random.default_rng(args.seed)
    sat, lengths, changed, steps = [], [], 0, 0
    t0 = time.perf_counter()
    for ep in range(args.episodes):
        obs, info = env.reset(seed=args.seed + ep)
        done = False
        while not done:
            # the wrapper's shield decodes the agent's logits under the mode
            decision = env.decide(agent_logits(obs, rng, args.noise), greedy=False, seed=rng)
            obs, _, term, trunc, info = env.step(decision.action)
            changed += info["safedec"]["intervened"]
            steps += 1
            done = term or trunc
        sat.append(info["safedec"]["satisfied"])
        lengths.append(len(env.monitor) - 1)
    elapsed = time.perf_counter() - t0
    return {
        "mode": mode,
        "satisfied": 100.0 * float(np.mean(sat)),
        "length": float(np.mean(lengths)),
        "changed": 100.0 * changed / max(steps, 1),
        "ms_per_step": 1e3 * elapsed / max(steps, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--horizon", type=int, default=6, help="lookahead steps (1 = the paper's one-step rule)")
    p.add_argument("--margin", type=float, default=0.01)
    p.add_argument("--alpha", type=float, default=20.0)
    p.add_argument("--beta", type=float, default=5.0)
    p.add_argument("--noise", type=float, default=3.0, help="std of the agent's logit noise")
    p.add_argument("--spec", action="append", help="an STL spec over x, x_dot, theta, theta_dot (repeatable)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modes", default="unconstrained,filter,hcd,rcd")
    args = p.parse_args()
    specs = args.spec or ["G (abs(theta) < 0.1)", "G (abs(x) < 1.0 and abs(theta) < 0.15)"]
    for spec in specs:
        print(f"CartPole-v1  spec: {sd.Spec(spec, variables=VARIABLES)}  horizon {args.horizon}  {args.episodes} episodes")
        print(f"{'mode':14} {'satisfied %':>12} {'mean length':>12} {'changed %':>10} {'ms/step':>8}")
        for mode in args.modes.split(","):
            row = run(mode, spec, args)
            print(f"{row['mode']:14} {row['satisfied']:12.1f} {row['length']:12.1f} {row['changed']:10.1f} {row['ms_per_step']:8.2f}")
        print()


if __name__ == "__main__":
    main()
