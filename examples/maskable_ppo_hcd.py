"""Train sb3-contrib's MaskablePPO with SafeDec's HCD masks, then evaluate it.

The env is ``safedec_env/SafeNav-v0`` when MuJoCo is available and
``--env safenav`` is given; by default a tiny built-in point-robot env (a
unicycle that must reach a goal behind a hazard disc) so the script runs in
seconds. The wrapper's ``action_masks()`` is what MaskablePPO queries: every
action whose predicted next state violates the spec is masked, during
training and evaluation, so no masked action is ever executed. For
comparison, plain PPO is trained on the same env without masks.

Run: ``python examples/maskable_ppo_hcd.py --timesteps 20000``
(requires ``pip install torch stable-baselines3 sb3-contrib``)
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper
from safedec_env.nav.envs.actions import ACTIONS


class PointGoalEnv(gym.Env):
    """A unicycle (the core's default 5-action table, noisy) driving to a goal past a hazard."""

    metadata = {"render_modes": []}

    def __init__(self, max_steps: int = 60):
        self.max_steps = max_steps
        self.model = sd.Unicycle(ACTIONS, noise=(0.01, 0.017), seed=0)
        self.action_table = self.model.actions
        self.action_space = spaces.Discrete(self.model.n_actions)
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(6,), dtype=np.float32)
        self.spec_name, self.spec_roles, self.regions = "avoid", {"unsafe": ["hazard"]}, {}
        self.goal = np.array([2.0, 0.0])

    def safedec_state(self) -> np.ndarray:
        return self.state.copy()

    def _obs(self) -> np.ndarray:
        x, y, th = self.state
        hx, hy = self.regions["hazard"]["center"]
        return np.array([x, y, np.cos(th), np.sin(th), hx - x, hy - y], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.model.reseed(int(self.np_random.integers(2**31)))
        self.regions = {"hazard": {"type": "circle", "center": [1.0, float(self.np_random.uniform(-0.3, 0.3))], "radius": 0.3}}
        self.state = np.array([0.0, 0.0, 0.0])
        self.steps = 0
        return self._obs(), {}

    def step(self, action):
        before = np.hypot(*(self.goal - self.state[:2]))
        self.state = self.model.step(self.state, int(action))
        self.steps += 1
        after = np.hypot(*(self.goal - self.state[:2]))
        reached = bool(after < 0.25)
        reward = 2.0 * (before - after) + (5.0 if reached else 0.0) - 0.01
        terminated = reached or int(action) == 4
        truncated = self.steps >= self.max_steps and not terminated
        return self._obs(), float(reward), terminated, truncated, {"success": reached}


def make_env(kind: str):
    def thunk():
        if kind == "safenav":
            from safedec_env.nav.envs.safenav import SafeNavEnv

            env: gym.Env = SafeNavEnv(spec="avoid")
        else:
            env = PointGoalEnv()
        # the true motion is noisy (1 cm, 1 deg per step): a 5 cm margin makes the
        # model's guarantee hold on it
        return SafeDecWrapper(env, mode="hcd", margin=0.05)

    return thunk


def evaluate(model, venv, episodes: int, masked: bool) -> dict:
    from sb3_contrib.common.maskable.utils import get_action_masks

    obs = venv.reset()
    sat, success, masked_exec, done_eps = [], [], 0, 0
    while done_eps < episodes:
        if masked:
            action, _ = model.predict(obs, deterministic=True, action_masks=get_action_masks(venv))
        else:
            action, _ = model.predict(obs, deterministic=True)
        obs, _, dones, infos = venv.step(action)
        for done, info in zip(dones, infos):
            masked_exec += info["safedec"]["masked"]
            if done:
                done_eps += 1
                sat.append(info["safedec"]["satisfied"])
                success.append(bool(info.get("success", False)))
    return {"satisfied": 100 * np.mean(sat), "success": 100 * np.mean(success), "masked_executed": masked_exec}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=4096)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--env", choices=["point", "safenav"], default="point")
    p.add_argument("--n-envs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-baseline", action="store_true", help="skip the unmasked PPO baseline")
    args = p.parse_args()

    import torch
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    venv = DummyVecEnv([make_env(args.env) for _ in range(args.n_envs)])
    venv.seed(args.seed)
    kw = dict(n_steps=256, batch_size=128, seed=args.seed, device="cpu", verbose=0)
    rows = []
    model = MaskablePPO("MlpPolicy", venv, **kw)
    model.learn(total_timesteps=args.timesteps)
    rows.append(("MaskablePPO + HCD", evaluate(model, venv, args.eval_episodes, masked=True)))
    if not args.no_baseline:
        plain = PPO("MlpPolicy", venv, **kw)
        plain.learn(total_timesteps=args.timesteps)
        rows.append(("PPO (no masks)", evaluate(plain, venv, args.eval_episodes, masked=False)))
    print(f"env {args.env}, {args.timesteps} training steps, {args.eval_episodes} evaluation episodes")
    print(f"{'agent':20} {'satisfied %':>12} {'success %':>10} {'masked actions executed':>24}")
    for name, r in rows:
        print(f"{name:20} {r['satisfied']:12.1f} {r['success']:10.1f} {r['masked_executed']:24d}")
    assert rows[0][1]["masked_executed"] == 0, "MaskablePPO executed a masked action"


if __name__ == "__main__":
    main()
