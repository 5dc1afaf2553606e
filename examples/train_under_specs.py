#!/usr/bin/env python
"""Training under a spec on SafeNav-v0: PPO vs MaskablePPO with HCD masks vs PPO with the RCD policy.

Each method trains on the same spec family (default ``avoid``; regions are
drawn per episode) through ``safedec_env.wrapper.SafeDecWrapper(spec="env")``:

- ``ppo``: plain PPO; the wrapper only monitors (``mode="unconstrained"``);
- ``maskable_hcd``: sb3-contrib's ``MaskablePPO``; the wrapper's
  ``action_masks()`` (``mode="hcd"``) removes every action whose predicted
  next state violates the spec, in training and evaluation;
- ``ppo_rcd``: PPO with ``safedec_env.sb3.RCDPolicy``; the wrapper adds the
  candidates' robustness to the observation (``ShieldObservation(..., rcd_obs_key="robustness")``)
  and the policy adds the RCD bias ``beta * exp(alpha * r)`` to its logits.

Then every learned policy runs on the same held-out seeded episodes
(deterministic, argmax of its own, masked or biased, distribution) and the
script prints the STL satisfaction rate (``info["safedec"]["satisfied"]`` at
the end of the episode: the robustness of the executed, true trajectory) and
the success rate. The row ``shipped`` is the starting point: the shipped
PPO policy, unconstrained, not trained further.

By default each method starts from the shipped PPO base policy
(``--init shipped``: its actor weights and observation normalisation; the
critic starts fresh), so a short budget fine-tunes a working navigator under
the spec. ``--init scratch`` starts from random weights (then tens of
thousands of steps teach little; the base run took 300k).

    python examples/train_under_specs.py                          # ~10 min on 2 shared cores
    python examples/train_under_specs.py --timesteps 2000 --episodes 3   # the CI smoke run

Needs torch, stable-baselines3 and sb3-contrib (``pip install -e .[sb3]``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_ppo import cached_safenav  # noqa: E402  (SafeNav with unbounded per-home caches)

from safedec_env.nav.training.ppo_spec import load_actor  # noqa: E402  (the base policy's layers into an SB3 actor)

METHODS = ("ppo", "maskable_hcd", "ppo_rcd")
FAMILIES = ("avoid", "ordered", "no_return", "geofence")


def normalized(env, policy):
    """Apply the shipped policy's observation normalisation inside the safety wrapper."""
    import gymnasium as gym
    from gymnasium import spaces

    class Normalize(gym.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            c = policy.obs_clip
            self.observation_space = spaces.Box(-c, c, shape=env.observation_space.shape, dtype=np.float32)

        def observation(self, obs):
            return policy.normalize(obs)

    return Normalize(env)


def make_env(method: str, args, base_policy, rank: int = 0):
    """SafeNav(spec) [-> the base policy's obs normalisation] -> SafeDecWrapper -> Monitor.

    ``env.safedec`` is the SafeDecWrapper (its ``action_masks()`` at evaluation)."""
    from stable_baselines3.common.monitor import Monitor

    from safedec_env.sb3 import find_wrapper
    from safedec_env.observation import ShieldObservation
    from safedec_env.wrapper import SafeDecWrapper

    kw: Dict[str, Any] = dict(spec=args.spec, max_steps=args.max_steps)
    if args.layout_pool > 0:
        kw["layout_seeds"] = list(range(args.layout_pool))
    env = cached_safenav(**kw)
    if base_policy is not None:
        env = normalized(env, base_policy)
    mode = {"ppo": "unconstrained", "maskable_hcd": "hcd", "ppo_rcd": "rcd", "shipped": "unconstrained"}[method]
    env = SafeDecWrapper(env, spec="env", mode=mode, alpha=args.alpha, beta=args.beta, margin=args.margin)
    if method == "ppo_rcd":
        env = ShieldObservation(env, rcd_obs_key="robustness")
    env = Monitor(env)
    env.safedec = find_wrapper(env)
    env.reset(seed=args.seed + rank)
    return env


def build_model(method: str, venv, args, base_policy):
    import torch
    from stable_baselines3 import PPO

    common = dict(
        n_steps=args.n_steps, batch_size=min(64, args.n_steps), n_epochs=5, learning_rate=args.learning_rate,
        ent_coef=0.01, seed=args.seed, device="cpu", verbose=0,
    )
    hidden = list(base_policy.metadata.get("hidden", [64, 64])) if base_policy is not None else [64, 64]
    pk: Dict[str, Any] = dict(net_arch=dict(pi=hidden, vf=hidden), activation_fn=torch.nn.Tanh)
    if method == "ppo":
        model = PPO("MlpPolicy", venv, policy_kwargs=pk, **common)
    elif method == "maskable_hcd":
        from sb3_contrib import MaskablePPO

        model = MaskablePPO("MlpPolicy", venv, policy_kwargs=pk, **common)
    elif method == "ppo_rcd":
        from safedec_env.sb3 import RCDPolicy

        pk.update(alpha=args.alpha, beta=args.beta)
        model = PPO(RCDPolicy, venv, policy_kwargs=pk, **common)
    else:  # pragma: no cover
        raise ValueError(method)
    if base_policy is not None:
        load_actor(model.policy, base_policy)
    return model


def evaluate(method: str, model, args, base_policy) -> Dict[str, Any]:
    """Satisfaction and success of a policy on held-out seeded episodes (same seeds for every method)."""
    saved_pool, args.layout_pool = args.layout_pool, 0  # held-out homes
    # the shipped numpy policy normalises its observations itself
    env = make_env(method, args, None if model is None else base_policy)
    args.layout_pool = saved_pool
    sat, succ, lens, masked = [], [], [], 0
    for i in range(args.episodes):
        obs, info = env.reset(seed=args.eval_seed + i)
        done, n = False, 0
        while not done:
            if model is None:
                a = base_policy.act(obs, deterministic=True)
            elif method == "maskable_hcd":
                a, _ = model.predict(obs, action_masks=env.safedec.action_masks(), deterministic=True)
            else:
                a, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(int(a))
            done, n = term or trunc, n + 1
            masked += int(bool(info["safedec"].get("masked", False)))
        sat.append(bool(info["safedec"]["satisfied"]))
        succ.append(bool(info["success"]))
        lens.append(n)
    env.close()
    return {
        "method": method,
        "satisfaction": float(np.mean(sat)),
        "success": float(np.mean(succ)),
        "satisfied_and_success": float(np.mean(np.array(sat) & np.array(succ))),
        "mean_length": float(np.mean(lens)),
        "masked_actions_executed": masked,
        "episodes": args.episodes,
    }


def main(argv: Optional[List[str]] = None) -> Dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--spec", choices=FAMILIES, default="avoid", help="spec family (default %(default)s)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of " + ",".join(METHODS))
    p.add_argument("--timesteps", type=int, default=20_000, help="training steps per method (default %(default)s)")
    p.add_argument("--episodes", type=int, default=50, help="held-out evaluation episodes per method")
    p.add_argument("--init", choices=["shipped", "scratch"], default="shipped", help="actor initialisation")
    p.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length (one env)")
    p.add_argument("--learning-rate", type=float, default=1e-4)
    p.add_argument("--alpha", type=float, default=1.0, help="RCD alpha")
    p.add_argument("--beta", type=float, default=1.0, help="RCD beta")
    p.add_argument("--margin", type=float, default=0.05, help="robustness margin of the HCD mask (m)")
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--layout-pool", type=int, default=200, help="train on homes 0..N-1 (0: any)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seed", type=int, default=3_000_000)
    p.add_argument("--json", help="also write the results to this JSON file")
    args = p.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad:
        p.error(f"unknown method(s) {bad}; choose from {', '.join(METHODS)}")
    for name in ("timesteps", "episodes", "n_steps", "max_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    args.n_steps = min(args.n_steps, args.timesteps)

    import torch

    torch.set_num_threads(1)
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safedec_env.nav.policies import load_shipped_policy

    base = load_shipped_policy() if args.init == "shipped" else None
    rows = []
    if base is not None:
        t0 = time.time()
        rows.append(dict(evaluate("shipped", None, args, base), train_seconds=0.0, eval_seconds=round(time.time() - t0, 1)))
        _print_row(rows[-1])
    for method in methods:
        t0 = time.time()
        venv = DummyVecEnv([lambda m=method: make_env(m, args, base)])
        model = build_model(method, venv, args, base)
        model.learn(args.timesteps)
        train_s = time.time() - t0
        t1 = time.time()
        res = evaluate(method, model, args, base)
        res.update(train_seconds=round(train_s, 1), eval_seconds=round(time.time() - t1, 1), timesteps=args.timesteps)
        rows.append(res)
        _print_row(rows[-1])
        venv.close()

    print(f"\nspec {args.spec}, {args.timesteps} training steps per method, init {args.init}, "
          f"{args.episodes} held-out episodes (seeds {args.eval_seed}..{args.eval_seed + args.episodes - 1})")
    print(f"{'method':<14} {'satisfaction':>12} {'success':>8} {'both':>6} {'len':>6}")
    for r in rows:
        print(f"{r['method']:<14} {r['satisfaction']:>12.2f} {r['success']:>8.2f} {r['satisfied_and_success']:>6.2f} "
              f"{r['mean_length']:>6.1f}")
    out = {"spec": args.spec, "init": args.init, "timesteps": args.timesteps, "results": rows}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return out


def _print_row(r):
    print(f"[{r['method']}] satisfaction {r['satisfaction']:.2f}  success {r['success']:.2f}  "
          f"len {r['mean_length']:.1f}  (train {r.get('train_seconds', 0):.0f} s, eval {r['eval_seconds']:.0f} s)",
          flush=True)


if __name__ == "__main__":
    main()
