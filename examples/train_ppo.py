#!/usr/bin/env python
"""Train PPO (stable-baselines3) on SafeNav-v0 without specs, the base policy of ``safedec eval``.

Needs: ``pip install -e .[sb3]`` (torch, stable-baselines3) plus ``tqdm rich``
for the progress bar and ``tensorboard`` for TensorBoard event files. Without
tensorboard the script writes the same scalars to ``progress.csv`` and says so.

    python examples/train_ppo.py                       # the shipped run (see docs/design/ppo.md)
    python examples/train_ppo.py --timesteps 5000 --eval-freq 2500 --eval-episodes 2 --out runs/smoke
    python examples/train_ppo.py --evaluate python/safedec_env/nav/data/ppo_safenav.npz --episodes 200

Outputs in ``--out`` (default ``runs/ppo_safenav``, gitignored): ``model.zip``
(final), ``best_model.zip`` (best periodic evaluation), ``vecnormalize.pkl`` and
``best_model_vecnormalize.pkl`` (observation statistics of each zip), ``policy.npz`` (numpy
export of the final model, see ``safedec_env.nav.policies``), ``progress.csv``
and TensorBoard event files (``tensorboard --logdir runs``), ``curve.json``
(held-out success vs steps), ``config.json``. ``--ship`` also copies the
export to ``python/safedec_env/nav/data/ppo_safenav.npz``.

Held-out evaluation: training envs draw their homes from the env's RNG
(seeded ``seed + i`` once); evaluation episodes are ``reset(seed=s)`` with
``s`` from ``eval_seed`` (1,000,000) upwards, i.e. other homes, targets and
starts (layout seeds are drawn from 2^31 values). Evaluation is
deterministic (argmax) unless ``--stochastic``.

The machine this targets has 2 shared cores: torch runs on one thread, and
the envs run in ``n_envs`` processes (SubprocVecEnv, 2) or in-process
(``--vec-env dummy``). A given seed gives the same run on either.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Tuple

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Config:
    """Hyper-parameters of the shipped run (every field is a ``--flag``; see docs/design/ppo.md)."""

    total_timesteps: int = 400_000  # env steps (primitives) over all envs
    seed: int = 0  # seeds PPO (torch, sampling) and the envs (env i gets seed + i)
    n_envs: int = 2  # parallel envs
    vec_env: str = "subproc"  # "subproc" (one process per env) or "dummy" (in-process)
    # PPO (SB3 defaults unless noted)
    n_steps: int = 1024  # per env: 2048 transitions per update
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01  # a little entropy keeps exploring (default 0.0)
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: Tuple[int, ...] = (64, 64)  # separate actor and critic MLPs of this shape
    activation: str = "tanh"  # SB3's default for PPO
    # initial bias of the action head for ``end`` (others 0): ``end`` is never needed (reaching the goal
    # ends the episode) and a uniform initial policy ends 20% of episodes per step, which makes the first
    # updates all resets. -3 starts at p(end) ~ 1.2%; PPO can still raise it.
    end_bias_init: float = -3.0
    # VecNormalize: observations are normalised (exported with the weights); rewards scaled for training only
    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    # held-out evaluation during training
    eval_freq: int = 25_000  # env steps between evaluations
    eval_episodes: int = 30
    eval_seed: int = 1_000_000
    # training homes: layout seeds 0..layout_pool-1 (0: any of 2^31); the held-out evaluation uses other homes.
    # A finite pool lets the envs cache each home's planning fields (a Python Dijkstra, ~0.1 s per
    # (home, target)); on 2 shared cores that is most of the reset cost. 200 homes x ~6.6 targets.
    layout_pool: int = 200
    # the env (SafeNav-v0 defaults; no spec)
    env_kwargs: Dict[str, Any] = field(default_factory=lambda: {"spec": None, "max_steps": 200})


ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU"}


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except Exception:
        return "unknown"


def cached_safenav(**kwargs):
    """SafeNav-v0 with unbounded home and planning-field caches (the env keeps the last 64 of each).

    Same dynamics, observations and rewards; only resets of a home seen before are faster.
    Relies on the env's two private cache helpers, so it lives here, not in the package."""
    from safedec_env.nav.envs.safenav import SafeNavEnv

    class CachedSafeNav(SafeNavEnv):
        def _get_home(self, layout_seed):
            cache = self.__dict__.setdefault("_big_home_cache", {})
            if layout_seed not in cache:
                cache[layout_seed] = super()._get_home(layout_seed)
            return cache[layout_seed]

        def _get_field(self, home, target):
            cache = self.__dict__.setdefault("_big_field_cache", {})
            key = (home.seed, target)
            if key not in cache:
                cache[key] = super()._get_field(home, target)
            return cache[key]

    return CachedSafeNav(**kwargs)


def make_env_fn(rank: int, seed: int, env_kwargs: Dict[str, Any], layout_pool: int = 0):
    def _init():
        from stable_baselines3.common.monitor import Monitor

        kw = dict(env_kwargs)
        if layout_pool > 0:
            kw["layout_seeds"] = list(range(layout_pool))
        env = cached_safenav(**kw)
        env = Monitor(env, info_keywords=("success",))
        env.reset(seed=seed + rank)
        env.action_space.seed(seed + rank)
        return env

    return _init


def evaluate(predict, episodes: int, seed: int, env_kwargs: Dict[str, Any], deterministic: bool = True) -> Dict[str, float]:
    """Success rate, mean length and mean return of ``predict(obs) -> action`` on seeded episodes."""
    import numpy as np

    from safedec_env.nav.envs.safenav import SafeNavEnv

    env = SafeNavEnv(**env_kwargs)
    succ, lens, rets, ends = [], [], [], 0
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        done, n, ret = False, 0, 0.0
        while not done:
            a = predict(obs, deterministic)
            obs, r, term, trunc, info = env.step(a)
            done, n, ret = term or trunc, n + 1, ret + r
        succ.append(bool(info["success"]))
        ends += int(a == 4 and not info["success"])
        lens.append(n)
        rets.append(ret)
    env.close()
    return {
        "success_rate": float(np.mean(succ)),
        "mean_length": float(np.mean(lens)),
        "mean_return": float(np.mean(rets)),
        "premature_end_rate": ends / episodes,
        "timeout_rate": float(np.mean([(not s) and n >= env.max_steps for s, n in zip(succ, lens)])),
    }


def build_callbacks(cfg: Config, out: Path, vecnorm, curve: List[Dict[str, Any]], deterministic: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    class SuccessLogger(BaseCallback):
        """Logs the success rate of finished training episodes (rollout/success_rate)."""

        def __init__(self):
            super().__init__()
            self.recent: List[float] = []

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    self.recent.append(float(info.get("success", False)))
            self.recent = self.recent[-100:]
            if self.recent:
                self.logger.record("rollout/success_rate", sum(self.recent) / len(self.recent))
            return True

    class HeldOutEval(BaseCallback):
        """Every ``eval_freq`` env steps: held-out success rate (eval/*), best model saved."""

        def __init__(self):
            super().__init__()
            self.next_eval = cfg.eval_freq
            self.best = -1.0

        def _predict(self, obs, det):
            a, _ = self.model.predict(vecnorm.normalize_obs(obs[None]), deterministic=det)
            return int(a[0])

        def run_eval(self) -> Dict[str, Any]:
            t0 = time.time()
            res = evaluate(self._predict, cfg.eval_episodes, cfg.eval_seed, cfg.env_kwargs, deterministic)
            res["timesteps"] = int(self.num_timesteps)
            res["eval_seconds"] = round(time.time() - t0, 1)
            res["wall_seconds"] = round(time.time() - T0, 1)
            curve.append(res)
            for k in ("success_rate", "mean_length", "mean_return", "premature_end_rate", "timeout_rate"):
                self.logger.record(f"eval/{k}", res[k])
            msg = (
                f"[eval] steps {res['timesteps']:>8d}  success {res['success_rate']:.3f}  "
                f"len {res['mean_length']:.1f}  end {res['premature_end_rate']:.2f}  "
                f"timeout {res['timeout_rate']:.2f}  ({res['wall_seconds']:.0f} s)"
            )
            try:
                from tqdm import tqdm

                tqdm.write(msg)
            except ImportError:
                print(msg, flush=True)
            if res["success_rate"] > self.best:
                self.best = res["success_rate"]
                self.model.save(out / "best_model.zip")
                vecnorm.save(str(out / "best_model_vecnormalize.pkl"))
            (out / "curve.json").write_text(json.dumps(curve, indent=1))
            return res

        def _on_step(self) -> bool:
            if cfg.eval_freq > 0 and self.num_timesteps >= self.next_eval:
                self.next_eval += cfg.eval_freq
                self.run_eval()
                self.logger.dump(self.num_timesteps)
            return True

    return SuccessLogger(), HeldOutEval()


T0 = time.time()


def train(cfg: Config, out: Path, progress: bool, ship: bool, deterministic: bool) -> None:
    import torch

    torch.set_num_threads(1)
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from safedec_env.nav.policies import export_sb3_policy

    commit = git_commit()  # the code the run trained on (HEAD may move while it runs)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=1))
    set_random_seed(cfg.seed)
    fns = [make_env_fn(i, cfg.seed, cfg.env_kwargs, cfg.layout_pool) for i in range(cfg.n_envs)]
    if cfg.vec_env == "subproc" and cfg.n_envs > 1:
        venv = SubprocVecEnv(fns, start_method="fork" if sys.platform.startswith("linux") else None)
    else:
        venv = DummyVecEnv(fns)
    venv.seed(cfg.seed)
    vecnorm = VecNormalize(
        venv, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward, clip_obs=cfg.clip_obs, gamma=cfg.gamma
    )

    formats = ["csv"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        print("note: the 'tensorboard' package is not installed; writing progress.csv only "
              "(pip install tensorboard for event files)", file=sys.stderr)
    if not progress:
        formats.append("stdout")
    if progress:
        try:
            import rich  # noqa: F401
            import tqdm  # noqa: F401
        except ImportError:
            print("note: progress bar needs 'tqdm' and 'rich' (pip install tqdm rich); training without it",
                  file=sys.stderr)
            progress = False
            formats.append("stdout")

    import torch.nn as nn

    model = PPO(
        "MlpPolicy",
        vecnorm,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_range,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm,
        policy_kwargs=dict(
            net_arch=dict(pi=list(cfg.net_arch), vf=list(cfg.net_arch)),
            activation_fn=getattr(nn, ACTIVATIONS[cfg.activation]),
        ),
        seed=cfg.seed,
        device="cpu",
        verbose=0,
    )
    with torch.no_grad():
        model.policy.action_net.bias[4] = cfg.end_bias_init
    model.set_logger(configure(str(out), formats))
    curve: List[Dict[str, Any]] = []
    success_cb, eval_cb = build_callbacks(cfg, out, vecnorm, curve, deterministic)
    t0 = time.time()
    model.learn(cfg.total_timesteps, callback=CallbackList([success_cb, eval_cb]), progress_bar=progress)
    train_seconds = time.time() - t0
    model.save(out / "model.zip")
    vecnorm.save(str(out / "vecnormalize.pkl"))
    final = curve[-1] if curve and curve[-1]["timesteps"] == model.num_timesteps else eval_cb.run_eval()
    venv.close()

    meta = {
        "trained_by": "examples/train_ppo.py",
        "env_id": "safedec_env/SafeNav-v0",
        "env_kwargs": cfg.env_kwargs,
        "training_layout_seeds": f"0..{cfg.layout_pool - 1}" if cfg.layout_pool else "any",
        "commit": commit,
        "timesteps": int(model.num_timesteps),
        "seed": cfg.seed,
        "eval_success_rate": final["success_rate"],
        "eval_episodes": cfg.eval_episodes,
        "eval_seed": cfg.eval_seed,
        "eval_deterministic": deterministic,
        "train_seconds": round(train_seconds, 1),
        "config": dataclasses.asdict(cfg),
    }
    npz = export_sb3_policy(out / "model.zip", out / "policy.npz", vecnormalize=out / "vecnormalize.pkl", metadata=meta)
    print(f"trained {model.num_timesteps} steps in {train_seconds:.0f} s; held-out success "
          f"{final['success_rate']:.3f} on {cfg.eval_episodes} episodes; saved {out / 'model.zip'}, exported {npz}")
    if ship:
        dst = REPO / "python" / "safedec_env" / "data" / "ppo_safenav.npz"
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(npz.read_bytes())
        print(f"shipped {dst} ({dst.stat().st_size} bytes)")


def evaluate_file(path: str, episodes: int, seed: int, deterministic: bool) -> None:
    from safedec_env.nav.policies import load_policy

    policy = load_policy(path, seed=seed)
    kw = policy.env_kwargs or {"spec": None}
    t0 = time.time()
    res = evaluate(lambda o, d: policy.act(o, deterministic=d), episodes, seed, kw, deterministic)
    res.update(episodes=episodes, seed=seed, deterministic=deterministic, seconds=round(time.time() - t0, 1))
    print(json.dumps(res, indent=1))


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    d = Config()
    p.add_argument("--timesteps", type=int, default=d.total_timesteps, help="total env steps (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--n-envs", type=int, default=d.n_envs)
    p.add_argument("--vec-env", choices=["subproc", "dummy"], default=d.vec_env)
    p.add_argument("--n-steps", type=int, default=d.n_steps, help="rollout steps per env per update")
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--n-epochs", type=int, default=d.n_epochs)
    p.add_argument("--learning-rate", type=float, default=d.learning_rate)
    p.add_argument("--ent-coef", type=float, default=d.ent_coef)
    p.add_argument("--gamma", type=float, default=d.gamma)
    p.add_argument("--net-arch", type=int, nargs="+", default=list(d.net_arch))
    p.add_argument("--activation", choices=sorted(ACTIVATIONS), default=d.activation)
    p.add_argument("--end-bias-init", type=float, default=d.end_bias_init, help="initial logit bias of 'end'")
    p.add_argument("--eval-freq", type=int, default=d.eval_freq, help="env steps between held-out evals (0: only at the end)")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    p.add_argument("--eval-seed", type=int, default=d.eval_seed)
    p.add_argument("--layout-pool", type=int, default=d.layout_pool, help="train on homes 0..N-1 (0: any)")
    p.add_argument("--max-steps", type=int, default=d.env_kwargs["max_steps"], help="SafeNav episode limit")
    p.add_argument("--stochastic", action="store_true", help="evaluate by sampling instead of argmax")
    p.add_argument("--out", default="runs/ppo_safenav", help="output dir (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (SB3 stdout table instead)")
    p.add_argument("--ship", action="store_true", help="copy the export to python/safedec_env/nav/data/ppo_safenav.npz")
    p.add_argument("--evaluate", metavar="POLICY", help="only evaluate a policy (.npz or SB3 .zip) and exit")
    p.add_argument("--episodes", type=int, default=200, help="episodes for --evaluate (default %(default)s)")
    a = p.parse_args(argv)
    for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "eval_episodes", "episodes", "max_steps"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if a.layout_pool < 0:
        p.error("--layout-pool must be >= 0")
    if a.eval_freq < 0:
        p.error("--eval-freq must be >= 0")
    if a.evaluate and not os.path.isfile(a.evaluate):
        p.error(f"policy file not found: {a.evaluate}")
    cfg = Config(
        total_timesteps=a.timesteps, seed=a.seed, n_envs=a.n_envs, vec_env=a.vec_env, n_steps=a.n_steps,
        batch_size=a.batch_size, n_epochs=a.n_epochs, learning_rate=a.learning_rate, ent_coef=a.ent_coef,
        gamma=a.gamma, net_arch=tuple(a.net_arch), activation=a.activation, eval_freq=a.eval_freq,
        eval_episodes=a.eval_episodes, eval_seed=a.eval_seed, layout_pool=a.layout_pool, end_bias_init=a.end_bias_init,
        env_kwargs={"spec": None, "max_steps": a.max_steps},
    )
    return a, cfg


def main(argv=None) -> None:
    a, cfg = parse_args(argv)
    if a.evaluate:
        evaluate_file(a.evaluate, a.episodes, a.eval_seed, not a.stochastic)
        return
    out = Path(a.out)
    if not out.is_absolute():
        out = Path.cwd() / out
    train(cfg, out, progress=not a.no_progress, ship=a.ship, deterministic=not a.stochastic)


if __name__ == "__main__":
    main()
