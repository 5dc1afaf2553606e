"""SafeDec on an env that cannot be simulated: LunarLander-v3 (Box2D) with a learned per-action model.

Box2D's world cannot be saved and restored, so there is no exact lookahead. Instead:

1. ``LearnedDynamics`` fits one regression per action (the four engines) from the state to its change in
   one step, on ``--fit-steps`` random-action transitions (episode seeds 100000..), and reports its
   one-step error on held-out transitions (seeds 200000..);
2. ``margin="auto"`` measures that model's one-step error in the spec's own units against the env's true
   steps (``safedec_env.calibration``: seeds 50000.., coverage on 60000..) and sets HCD's margin to its
   0.999 quantile;
3. a random agent (uniform logits, decoded by the wrapper: ``env.decide``) flies each mode on two
   disjoint seed ranges: ``--tune-seed`` (where the horizon was chosen) and ``--seed`` (held out,
   reported).

The spec keeps the lander upright while it flies (above 0.25, before the ground contact that no
one-step model of free flight predicts): ``G (y > 0.25 -> abs(angle) < 0.4)``, over the observation's
eight numbers.

Run: ``python examples/lunar_lander_learned.py --episodes 30``   (needs ``pip install "gymnasium[box2d]"
scikit-learn``); the numbers it prints are in docs/any_env.md.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.learned import LearnedDynamics, rollouts

VARIABLES = ("x", "y", "vx", "vy", "angle", "spin", "left_leg", "right_leg")
SPEC = "G (y > 0.25 -> abs(angle) < 0.4)"
FIT_SEED, HELD_OUT_SEED = 100_000, 200_000


def fit_model(kind: str, steps: int) -> LearnedDynamics:
    make = lambda: gym.make("LunarLander-v3")  # noqa: E731
    data = rollouts(make, "obs", steps, FIT_SEED)
    held = rollouts(make, "obs", max(steps // 4, 1), HELD_OUT_SEED)
    return LearnedDynamics.fit(data, kind=kind, held_out=held, n_actions=4)


def run(mode: str, model: LearnedDynamics, first_seed: int, args: argparse.Namespace) -> dict:
    env = sd.SafeDecWrapper(gym.make("LunarLander-v3"), spec=SPEC, variables=VARIABLES, state_fn="obs",
                            dynamics=model, mode=mode, horizon=args.horizon, margin=args.margin)
    rng = np.random.default_rng(first_seed)
    satisfied, landed, steps = [], 0, 0
    started = time.process_time()
    for episode in range(args.episodes):
        env.reset(seed=first_seed + episode)
        while True:
            decision = env.decide(np.zeros(4), greedy=False, seed=rng)  # a random agent
            _, reward, terminated, truncated, info = env.step(decision.action)
            steps += 1
            if terminated or truncated:
                satisfied.append(info["safedec"]["episode"]["satisfied"])
                landed += bool(reward == 100)
                break
    return {"mode": mode, "satisfied": 100 * float(np.mean(satisfied)), "landed": 100 * landed / args.episodes,
            "ms_per_step": 1e3 * (time.process_time() - started) / max(steps, 1), "margin": env.margin_calibration}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=1000, help="first episode seed of the reported (held-out) range")
    p.add_argument("--tune-seed", type=int, default=0, help="first episode seed of the range the horizon was chosen on")
    p.add_argument("--horizon", type=int, default=3)
    p.add_argument("--margin", default="auto", help="a number, or auto (the model's measured error)")
    p.add_argument("--kind", default="linear", choices=("linear", "quadratic", "mlp"))
    p.add_argument("--fit-steps", type=int, default=20_000)
    p.add_argument("--modes", default="unconstrained,filter,hcd")
    args = p.parse_args()
    try:
        args.margin = float(args.margin)
    except ValueError:
        pass
    model = fit_model(args.kind, args.fit_steps)
    error = model.error
    print(f"LunarLander-v3, {args.kind} model from {args.fit_steps} random steps (seeds {FIT_SEED}..); one-step error "
          f"on {error['samples']} held-out steps (seeds {HELD_OUT_SEED}..):")
    print("  rmse  " + " ".join(f"{n}={v:.4f}" for n, v in zip(VARIABLES, error["rmse"])))
    print(f"spec: {SPEC}  horizon {args.horizon}  {args.episodes} episodes per range, random agent")
    print(f"{'mode':14} {'seeds':>11} {'satisfied %':>12} {'landed %':>9} {'ms/step':>8}")
    for mode in args.modes.split(","):
        for first in (args.tune_seed, args.seed):
            row = run(mode, model, first, args)
            seeds = f"{first}..{first + args.episodes - 1}"
            print(f"{mode:14} {seeds:>11} {row['satisfied']:12.1f} {row['landed']:9.1f} {row['ms_per_step']:8.2f}")
            if row["margin"] is not None and first == args.seed:
                print("  " + row["margin"].describe())


if __name__ == "__main__":
    main()
