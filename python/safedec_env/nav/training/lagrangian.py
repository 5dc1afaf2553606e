"""The Lagrangian PPO (PPO-Lag) on SB3's PPO: the reward less a multiplier times ``info["cost"]``.

OmniSafe's ``PPOLag`` (``omnisafe/algorithms/on_policy/naive_lagrange/ppo_lag.py``) is the reference:
before each policy update the multiplier takes one step of its optimiser (Adam, ``lambda_lr``) on the
loss ``-lambda * (Jc - cost_limit)``, ``Jc`` the mean episode cost of the epoch's rollouts, and is
then clamped to ``[0, upper_bound]`` (``omnisafe/common/lagrange.py``); the policy's surrogate uses
the advantage ``(A_r - lambda * A_c) / (1 + lambda)``. OmniSafe learns ``A_c`` with a second critic.
Here one critic learns the value of the combined reward ``(r - lambda * c) / (1 + lambda)``: GAE is
linear in the rewards and the values, so with a critic of the combined value this is the same
advantage; the difference is that one critic tracks a target that moves with lambda, and that a
rollout's rewards are combined with the lambda in force while it was collected (OmniSafe combines
the epoch's advantages with the lambda just updated).
"""

from __future__ import annotations

from typing import Any, List, Optional

import numpy as np

__all__ = ["Lagrange", "LagrangianReward", "LagrangeCallback"]


class Lagrange:
    """The multiplier and its update (OmniSafe's ``Lagrange``; its defaults for PPOLag: init 0.001, Adam, lr 0.035)."""

    def __init__(self, cost_limit: float = 0.0, init: float = 0.001, lr: float = 0.035, optimizer: str = "Adam",
                 upper_bound: Optional[float] = None):
        import torch

        if not (np.isfinite(cost_limit) and cost_limit >= 0):
            raise ValueError(f"cost_limit must be a cost per episode >= 0, got {cost_limit}")
        if not (np.isfinite(lr) and lr > 0):
            raise ValueError(f"the multiplier's learning rate must be positive, got {lr}")
        if not hasattr(torch.optim, optimizer):
            raise ValueError(f"torch.optim has no optimizer {optimizer!r}")
        self.cost_limit, self.upper_bound = float(cost_limit), upper_bound
        self.multiplier = torch.nn.Parameter(torch.as_tensor(max(float(init), 1e-5)), requires_grad=True)
        self.optimizer = getattr(torch.optim, optimizer)([self.multiplier], lr=lr)

    @property
    def value(self) -> float:
        return float(self.multiplier.item())

    def update(self, mean_episode_cost: float) -> float:
        """One step on ``-lambda * (Jc - cost_limit)``, then the clamp to ``[0, upper_bound]``; the new lambda."""
        if not np.isfinite(mean_episode_cost):
            raise ValueError(f"the mean episode cost for the multiplier's update is {mean_episode_cost}")
        self.optimizer.zero_grad()
        loss = -self.multiplier * (float(mean_episode_cost) - self.cost_limit)
        loss.backward()
        self.optimizer.step()
        self.multiplier.data.clamp_(0.0, self.upper_bound)
        return self.value


def _vec_env_wrapper():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class LagrangianReward(VecEnvWrapper):
        """Rewards ``(r - lambda * cost) / (1 + lambda)`` with ``cost = info["cost"]``; records episode costs."""

        def __init__(self, venv: Any, lagrange: Lagrange):
            super().__init__(venv)
            self.lagrange = lagrange
            self.running = np.zeros(venv.num_envs)
            self.finished: List[float] = []

        def reset(self):
            self.running[:] = 0.0
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            costs = np.array([float(info.get("cost", 0.0)) for info in infos])
            self.running += costs
            for i in np.flatnonzero(dones):
                self.finished.append(float(self.running[i]))
                self.running[i] = 0.0
            lam = self.lagrange.value
            return obs, (rewards - lam * costs) / (1.0 + lam), dones, infos

    return LagrangianReward


def LagrangianReward(venv: Any, lagrange: Lagrange):  # noqa: N802 (a class built when SB3 is imported)
    return _vec_env_wrapper()(venv, lagrange)


def LagrangeCallback(wrapper: Any, log: Optional[list] = None):  # noqa: N802
    """Updates the multiplier at each rollout's end from the episodes that finished in it (none: no update)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Callback(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            if wrapper.finished:
                jc = float(np.mean(wrapper.finished))
                lam = wrapper.lagrange.update(jc)
                if log is not None:
                    log.append({"timesteps": self.num_timesteps, "episode_cost": jc, "lambda": lam})
                wrapper.finished.clear()

    return _Callback()
