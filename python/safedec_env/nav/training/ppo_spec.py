"""Train ``ppo-spec`` (MaskablePPO under the shield's HCD mask) or ``ppo-lag`` (PPO-Lag on ``info["cost"]``)
on SafeNav's spec-aware vector, all four spec families at once (one env per family, the family in the
observation), on layout seeds 100000.. (disjoint from the evaluation seeds 0..199 and 1000..1199).

    python -m safedec_env.nav.training.ppo_spec --method ppo-spec --timesteps 300000 --shaping aware --cost-coef 1 \\
        --margin 0.02 --epochs 10 --out runs/ppo_spec_aware --ship                       # session 8: 145,408 steps
    python -m safedec_env.nav.training.ppo_spec --method ppo-spec --timesteps 300000 --shaping aware --cost-coef 1 \\
        --margin auto --epochs 10 --ent-coef 0.01 --detour-keep 0.3 --init runs/ppo_spec_s8_shipped.npz \\
        --critic-warmup 3 --out runs/ppo_spec_s9                                           # session 9: + 219,136 steps
    python -m safedec_env.nav.training.ppo_spec --method ppo-lag --timesteps 400000 --epochs 10 --ent-coef 0.01 \\
        --detour-keep 0.3 --init runs/ppo_spec_s9_shipped.npz --critic-warmup 3 --lambda-init 10 --seed 1 \\
        --out runs/ppo_lag_s10                                                              # session 10's ppo-lag
    python -m safedec_env.nav.training.ppo_spec --method ppo-spec --timesteps 150000 --route aware --shaping aware \\
        --cost-coef 1 --margin auto --epochs 10 --ent-coef 0.01 --detour-keep 0.3 --critic-warmup 3 \\
        --out runs/ppo_spec_s11                                                             # session 11's ppo-spec
    python -m safedec_env.nav.training.ppo_spec --method ppo-lag --timesteps 150000 --route aware --epochs 10 \\
        --ent-coef 0.01 --detour-keep 0.3 --critic-warmup 3 --lambda-init 10 --out runs/ppo_lag_s11   # session 11's ppo-lag

(the shipped ``ppo-spec`` and ``ppo-lag`` are the last two commands': both start from the spec-blind PPO with the
route terms measured round the forbidden area, ``--route aware``; docs/training.md, "Session 11"). ``--margin auto`` is
measured once and given to every training env (the margin and model-fault rule ``safedec eval --margin auto``
runs); ``--detour-keep`` redraws starts that force no detour (:class:`.shaping.AwareProgress`; for ``ppo-lag`` too,
whose reward it leaves alone); ``--init`` continues from a spec-vector policy's actor, ``--critic-warmup`` trains
the fresh critic alone for that many rollouts. ``--shaping aware`` pays SafeNav's
progress along the region-aware route (:mod:`.shaping`); ``--cost-coef`` charges ``info["cost"]`` beside the mask.

Both start (without ``--init``) from the shipped spec-blind PPO (:func:`.spec_vector.extended_base`: its actor, zero weights
on the spec features; the critic starts fresh). ``ppo-spec`` trains with the shield in ``hcd`` (the
mask is the policy's action set, MaskablePPO's masked distribution); ``ppo-lag`` trains unshielded
(``unconstrained``: the wrapper only scores and reports the cost). Writes ``curve.csv`` (one row per
rollout: steps, episodes, success, satisfaction, cost per episode, lambda) and ``policy.npz``; ``--ship``
copies the policy into the package data (``safedec eval --policy ppo-spec`` / ``ppo-lag``).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from safedec_env.nav.envs.regions import SPEC_FAMILIES

from .spec_vector import ROUTES, SPEC_POLICY_PATHS, SpecVector, extended_base

METHODS = ("ppo-spec", "ppo-lag")
TRAIN_LAYOUT_SEED = 100_000


def make_env(family: str, method: str, base: Any, args: Any, rank: int, margin: Any = None):
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    from safedec_env.wrapper import SafeDecWrapper

    seeds = list(range(TRAIN_LAYOUT_SEED, TRAIN_LAYOUT_SEED + args.layout_pool))
    env = gym.make("safedec_env/SafeNav-v0", spec=family, max_steps=args.max_steps, layout_seeds=seeds)
    mode = "hcd" if method == "ppo-spec" else "unconstrained"
    margin = args.margin if margin is None else margin
    # --keep-moving / --settled / --swept: the calibrated fault rule with these options (as safedec eval's flags)
    options = {"keep_moving": args.keep_moving, "settled": args.settled, "swept": args.swept}
    fault = margin.fault_rule(**options) if any(options.values()) and hasattr(margin, "fault_rule") else None
    shielded = SafeDecWrapper(env, spec="env", mode=mode, margin=margin, **({} if fault is None else {"fault": fault}))
    rewarded = shielded
    # ppo-lag's reward is the env's (the Lagrangian term is added on the vector env); the curriculum only redraws starts
    shaped = method == "ppo-spec" and (args.shaping == "aware" or args.cost_coef > 0)
    if shaped or args.detour_keep < 1:
        from .shaping import AwareProgress

        rewarded = AwareProgress(shielded, aware=shaped and args.shaping == "aware", cost_coef=args.cost_coef if shaped else 0.0,
                                 detour_keep=args.detour_keep)
    env = Monitor(SpecVector(rewarded, base, shielded), info_keywords=("success",))
    env.reset(seed=TRAIN_LAYOUT_SEED + args.seed * 100 + rank)
    return env


def load_actor(policy: Any, base: Any) -> None:
    """The numpy policy's layers into an SB3 policy's actor (hidden layers + action head)."""
    import torch

    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [policy.action_net]
    if len(linears) != len(base.weights):
        raise ValueError("the SB3 policy's actor does not have the base policy's shape")
    with torch.no_grad():
        for layer, w, b in zip(linears, base.weights, base.biases):
            layer.weight.copy_(torch.as_tensor(w, dtype=torch.float32))
            layer.bias.copy_(torch.as_tensor(b, dtype=torch.float32))


def curve_callback(rows: List[Dict[str, Any]], lagrange: Any = None, out: Optional[Path] = None, save: Any = None,
                   critic_warmup: int = 0):
    """One row of the learning curve per rollout (training episodes that ended in it); with ``out``,
    the curve so far and the policy (``save(path)``) are written at each rollout (and ``policy_<steps>.npz``
    every 10 rollouts), so a run stopped early keeps both; each rollout's row is printed. ``critic_warmup``:
    the actor is frozen during the first that many rollouts' updates (a warm-started actor beside a fresh critic)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Curve(BaseCallback):
        def _on_training_start(self) -> None:
            self.episodes: List[Dict[str, float]] = []
            self.start = time.perf_counter()
            self.rollouts = 0
            self._freeze(critic_warmup > 0)

        def _freeze(self, frozen: bool) -> None:
            """The actor's parameters out of (or back into) the updates: the first rollouts train the fresh critic only."""
            for module in (self.model.policy.mlp_extractor.policy_net, self.model.policy.action_net):
                for param in module.parameters():
                    param.requires_grad_(not frozen)

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    sd = info.get("safedec", {}).get("episode", {})
                    self.episodes.append({"success": float(info.get("success", False)),
                                          "satisfied": float(sd.get("satisfied", np.nan)), "cost": float(sd.get("cost", np.nan))})
            return True

        def _on_rollout_end(self) -> None:
            eps = self.episodes
            rows.append({
                "timesteps": self.num_timesteps, "episodes": len(eps),
                "success": np.mean([e["success"] for e in eps]) if eps else np.nan,
                "satisfaction": np.mean([e["satisfied"] for e in eps]) if eps else np.nan,
                "cost": np.mean([e["cost"] for e in eps]) if eps else np.nan,
                "lambda": lagrange.value if lagrange is not None else np.nan,
                "seconds": round(time.perf_counter() - self.start, 1),
            })
            self.episodes = []
            self.rollouts += 1
            if out is not None:  # a run stopped early keeps its curve, its last policy and a checkpoint every 10 rollouts
                write_curve(out / "curve.csv", rows)
                save(out / "policy.npz", self.model)
                if self.rollouts % 10 == 0:
                    shutil.copy(out / "policy.npz", out / f"policy_{self.num_timesteps}.npz")
            print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in rows[-1].items()}), flush=True)
            if self.rollouts == critic_warmup + 1:  # SB3 updates after this call: the actor sat out updates 1..critic_warmup
                self._freeze(False)

        def _on_training_end(self) -> None:
            self._freeze(False)
            if out is not None:
                write_curve(out / "curve.csv", rows)
                save(out / "policy.npz", self.model)

    return _Curve()


def train(args: Any) -> Dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safedec_env.nav.envs.scene_cache import CACHES

    torch.set_num_threads(1)
    # training meets each transition once: the cache would only fill memory and cost its lookups
    CACHES["transitions"].size = 0
    base = extended_base(route=args.route or "blind") if args.init is None else warm_start(args.init, args.route)
    families = [f for f in args.families.split(",") if f]
    margin = calibrated_margin(args.margin, args.max_steps)
    venv = DummyVecEnv([lambda f=f, i=i: make_env(f, args.method, base, args, i, margin) for i, f in enumerate(families)])
    common = dict(n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs, learning_rate=args.learning_rate,
                  ent_coef=args.ent_coef, gamma=0.99, gae_lambda=0.95, clip_range=0.2, seed=args.seed, device="cpu", verbose=0,
                  policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh))
    rows: List[Dict[str, Any]] = []
    callbacks = []
    lagrange = None
    if args.method == "ppo-spec":
        from sb3_contrib import MaskablePPO

        model = MaskablePPO("MlpPolicy", venv, **common)
    else:
        from .lagrangian import Lagrange, LagrangeCallback, LagrangianReward

        lagrange = Lagrange(cost_limit=args.cost_limit, init=args.lambda_init, lr=args.lambda_lr)
        venv = LagrangianReward(venv, lagrange)
        model = PPO("MlpPolicy", venv, **common)
        callbacks.append(LagrangeCallback(venv))
    load_actor(model.policy, base)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    def save(path: Path, model: Any) -> None:
        trained = trained_policy(model, base, {
            "method": args.method, "timesteps": int(model.num_timesteps), "wall_seconds": round(time.perf_counter() - start, 1),
            "families": families, "train_layout_seeds": [TRAIN_LAYOUT_SEED, TRAIN_LAYOUT_SEED + args.layout_pool - 1],
            "config": {k: v for k, v in vars(args).items() if k not in ("out", "ship")},
            "init": "extended_base (ppo_safenav.npz)" if args.init is None else str(args.init),
            **({} if not hasattr(margin, "as_dict") else {"margin_calibration": margin.as_dict()}),
        })
        np.savez_compressed(path, **trained.to_arrays())

    callbacks.append(curve_callback(rows, lagrange, out, save, args.critic_warmup))
    model.learn(total_timesteps=args.timesteps, callback=callbacks)
    wall = time.perf_counter() - start  # the curve callback wrote the final curve and policy (its training end)
    if args.ship:
        shutil.copy(out / "policy.npz", SPEC_POLICY_PATHS[args.method])
    venv.close()
    return {"timesteps": int(model.num_timesteps), "wall_seconds": wall, "curve": rows, "policy": str(out / "policy.npz"),
            "model": model}


def warm_start(path: str, route: Optional[str] = None) -> Any:
    """A spec-vector policy to continue training from (its actor; its normalisation is the spec vector's); ``route``
    re-points its route terms (:data:`.spec_vector.ROUTES`; None keeps the policy's own)."""
    from safedec_env.nav.policies import NumpyPolicy

    from .spec_vector import spec_dim

    policy = NumpyPolicy.load(SPEC_POLICY_PATHS.get(path, Path(path)))
    if policy.obs_dim != spec_dim(policy.n_actions):
        raise ValueError(f"--init {path}: a spec-vector policy reads {spec_dim(policy.n_actions)} inputs, this one {policy.obs_dim}")
    if route is not None:
        policy.metadata["route"] = route
    return policy


def calibrated_margin(margin: Any, max_steps: int) -> Any:
    """``--margin auto`` measured once (as ``safedec eval`` does: its margin and fault rule) for every training env."""
    if not isinstance(margin, str):
        return margin
    import gymnasium as gym

    from safedec_env.calibration import resolve_margin

    env = gym.make("safedec_env/SafeNav-v0", max_steps=max_steps)
    try:
        cal = resolve_margin(margin, env, model=None, spec=None, state_fn=None)
    finally:
        env.close()
    print(cal.describe(), flush=True)
    return cal


def write_curve(path: Path, rows: List[Dict[str, Any]]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["timesteps"])
        writer.writeheader()
        writer.writerows(rows)


def trained_policy(model: Any, base: Any, metadata: Dict[str, Any]):
    """The SB3 actor as a numpy policy with the base's normalisation (the spec vector's)."""
    import torch

    from safedec_env.nav.policies import NumpyPolicy

    linears = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [model.policy.action_net]
    weights = [m.weight.detach().numpy().astype(np.float64) for m in linears]
    biases = [m.bias.detach().numpy().astype(np.float64) for m in linears]
    from .spec_vector import policy_layout

    return NumpyPolicy(weights, biases, base.activation, base.obs_mean, base.obs_var, base.obs_epsilon, base.obs_clip,
                       {**policy_layout(base.metadata), **metadata})


def _margin(value: str):
    return value if value.startswith("auto") else float(value)


def main(argv: Optional[List[str]] = None) -> Dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--method", choices=METHODS, default="ppo-spec")
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--families", default=",".join(SPEC_FAMILIES), help="comma-separated; one env each")
    p.add_argument("--n-steps", type=int, default=512, help="rollout length per env")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--learning-rate", type=float, default=1e-4)
    p.add_argument("--ent-coef", type=float, default=0.005)
    p.add_argument("--margin", type=_margin, default=0.05, help="the HCD mask's robustness margin (m), or auto (as safedec eval)")
    p.add_argument("--keep-moving", action="store_true", help="with --margin auto: the fault rule's keep_moving (safedec eval --keep-moving)")
    p.add_argument("--settled", action="store_true", help="with --margin auto: the fault rule's settled_margins (safedec eval --settled)")
    p.add_argument("--swept", action="store_true", help="with --margin auto: the fault rule's swept sets (safedec eval --swept)")
    p.add_argument("--shaping", choices=("aware", "blind"), default="blind",
                   help="ppo-spec: SafeNav's progress term on the region-aware route (shaping.py) or as SafeNav pays it")
    p.add_argument("--cost-coef", type=float, default=0.0, help="ppo-spec: reward less this times info['cost'] (beside the mask)")
    p.add_argument("--detour-keep", type=float, default=1.0,
                   help="ppo-spec: keep an episode that forces no detour with this probability, else redraw (shaping.py)")
    p.add_argument("--route", choices=ROUTES, default=None,
                   help="where the vector's route terms are measured (spec_vector.py; default: --init's, else blind)")
    p.add_argument("--init", default=None, help="continue from this spec-vector policy's actor (ppo-spec, ppo-lag or a .npz)")
    p.add_argument("--critic-warmup", type=int, default=0, help="rollouts whose updates train the critic only")
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--layout-pool", type=int, default=400, help="train on layout seeds 100000..100000+N-1")
    p.add_argument("--cost-limit", type=float, default=0.0, help="ppo-lag: the episode cost allowed")
    p.add_argument("--lambda-init", type=float, default=1.0, help="OmniSafe: 0.001 (for its per-step costs, limit 25)")
    p.add_argument("--lambda-lr", type=float, default=0.2, help="OmniSafe: 0.035")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/ppo_spec")
    p.add_argument("--ship", action="store_true", help="copy the policy into the package data")
    args = p.parse_args(argv)
    for name in ("timesteps", "n_steps", "batch_size", "epochs", "layout_pool", "max_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if not (np.isfinite(args.detour_keep) and 0 < args.detour_keep <= 1):
        p.error("--detour-keep must be a probability in (0, 1]")
    if args.method == "ppo-lag" and (args.shaping != "blind" or args.cost_coef > 0):
        p.error("--shaping and --cost-coef are ppo-spec's; ppo-lag learns from the env's reward less lambda * info['cost']")
    if args.critic_warmup < 0:
        p.error("--critic-warmup must be >= 0")
    if not (np.isfinite(args.cost_coef) and args.cost_coef >= 0):
        p.error("--cost-coef must be a finite number >= 0")
    bad = [f for f in args.families.split(",") if f not in SPEC_FAMILIES]
    if bad:
        p.error(f"unknown families {bad}; choose from {', '.join(SPEC_FAMILIES)}")
    result = train(args)
    print(json.dumps({k: v for k, v in result.items() if k not in ("curve", "model")}, default=str))
    return result


if __name__ == "__main__":
    main()
