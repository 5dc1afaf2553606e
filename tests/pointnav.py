"""A tiny 2-D point-robot env for the wrapper tests (not a conftest: import it).

State (x, y, theta); ``Discrete(5)`` unicycle primitives (the core's default
table: ahead, back, rotate left, rotate right, end); the true motion is the
core's ``Unicycle.step`` (optionally noisy, seeded from the env's RNG). A
goal at (2, 0) and a hazard circle on the straight line to it; with
``random_regions=True`` the hazard moves at every reset. It implements the
SafeDec env contract: ``safedec_state``, ``regions``, ``spec_name``,
``spec_roles``, ``action_table``, ``safedec_snapshot``/``safedec_restore``.
"""

from __future__ import annotations

import copy
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import safedec_env as sd
from safedec_env.nav.envs.actions import ACTIONS


class PointNavEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, max_steps: int = 40, noise: Optional[tuple] = None, random_regions: bool = False, spec: str = "avoid"):
        self.max_steps = max_steps
        self.random_regions = random_regions
        self.spec_name = spec
        self._model = sd.Unicycle(ACTIONS, noise=noise, seed=0)
        self.action_table = self._model.actions
        self.action_space = spaces.Discrete(self._model.n_actions)
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(5,), dtype=np.float32)
        self.goal = np.array([2.0, 0.0])
        self.regions: dict = {}
        self.spec_roles: dict = {}
        self._state = np.zeros(3)
        self._steps = 0

    def _obs(self) -> np.ndarray:
        x, y, th = self._state
        return np.array([x, y, np.cos(th), np.sin(th), np.hypot(*(self.goal - self._state[:2]))], dtype=np.float32)

    def safedec_state(self) -> np.ndarray:
        return self._state.copy()

    def safedec_snapshot(self) -> Any:
        return (self._state.copy(), self._steps, copy.deepcopy(self.np_random.bit_generator.state), self._model.seed)

    def safedec_restore(self, snap: Any) -> None:
        state, steps, rng, _ = snap
        self._state = state.copy()
        self._steps = steps
        self.np_random.bit_generator.state = copy.deepcopy(rng)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self._model.reseed(int(self.np_random.integers(2**31)))
        cy = float(self.np_random.uniform(-0.15, 0.15)) if self.random_regions else 0.05
        self.regions = {"hazard": {"type": "circle", "center": [1.0, cy], "radius": 0.3}}
        self.spec_roles = {"unsafe": ["hazard"]} if self.spec_name == "avoid" else {}
        self._state = np.array([0.0, float(self.np_random.uniform(-0.05, 0.05)), 0.0])
        self._steps = 0
        return self._obs(), {}

    def step(self, action):
        a = int(action)
        assert self.action_space.contains(a), f"invalid action {action!r}"
        before = np.hypot(*(self.goal - self._state[:2]))
        self._state = self._model.step(self._state, a)
        self._steps += 1
        after = np.hypot(*(self.goal - self._state[:2]))
        reached = after < 0.3
        terminated = bool(reached or a == 4)
        truncated = bool(self._steps >= self.max_steps and not terminated)
        reward = float(before - after) + (1.0 if reached else 0.0)
        return self._obs(), reward, terminated, truncated, {}


def make_pointnav(**kwargs: Any) -> gym.Env:
    """A PointNavEnv behind Gymnasium's usual wrappers (order enforcing, checker)."""
    from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

    return OrderEnforcing(PassiveEnvChecker(PointNavEnv(**kwargs)))


def greedy_to_goal(obs: np.ndarray) -> int:
    """A heuristic agent: turn towards the goal, then drive (ignores the hazard)."""
    x, y, c, s = (float(v) for v in obs[:4])
    heading = np.arctan2(s, c)
    want = np.arctan2(0.0 - y, 2.0 - x)
    err = (want - heading + np.pi) % (2 * np.pi) - np.pi
    if err > 0.3:
        return 2
    if err < -0.3:
        return 3
    return 0
