"""Training-time reward for ``ppo-spec``: SafeNav's progress term measured along the region-aware route.

SafeNav's reward pays ``prev_dist - dist`` with ``dist`` the length of the *region-blind* route to the
goal (``distance_field``). Under a spec that forces a detour that term pays the policy to press against
the forbidden area the shield will not let it enter, and charges it for every step around: the
detour episodes are where the shielded spec-blind PPO loses its success. :class:`AwareProgress`
replaces the term by the same quantity on the route that keeps out of the spec's forbidden area of the
current phase (:class:`~safedec_env.nav.envs.aware_oracle.AwareOraclePolicy`'s length field: the
blind one where the phase forbids nothing or where no route avoids the area), so the reward's
direction is the way round. Where the phase changes (``ordered`` reaching R1, ``no_return`` leaving
R0) the potential is re-anchored on the new field (no jump is paid or charged).

The reward uses the region map during training only; what the policy sees is its observation (SafeNav's
and the spec's features, and with ``"route": "aware"`` SafeNav's route terms measured on this same route:
:mod:`.spec_vector`), and the evaluation runs the unchanged env and reward.

``cost_coef`` subtracts ``cost_coef * info["cost"]`` beside the mask (the shield's mask keeps most
violations out; what remains is the model's error at the mask's edge).

``detour_keep`` < 1 is a curriculum: an episode whose start forces no detour (avoid, ordered, geofence:
the region-aware route from the start is within 2 % of the region-blind one, ``scripts/detour_analysis.py``'s
"no detour" bin) is kept with that probability and otherwise redrawn at reset, so training meets the
detour episodes (one in five on the evaluation seeds) more often. ``no_return`` is never redrawn (its
forbidden area exists only once the base has left R0).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
from safedec_env.nav.envs.planning import sample_field

__all__ = ["AwareProgress"]


class AwareProgress(gym.Wrapper):
    """SafeNav's reward with its progress term re-measured on the region-aware route; see the module docstring.

    Wraps the shielded env (a :class:`~safedec_env.wrapper.SafeDecWrapper` around SafeNav)."""

    def __init__(self, env: gym.Env, aware: bool = True, cost_coef: float = 0.0, detour_keep: float = 1.0):
        super().__init__(env)
        if not (np.isfinite(cost_coef) and cost_coef >= 0):
            raise ValueError(f"cost_coef must be a finite number >= 0, got {cost_coef}")
        if not (np.isfinite(detour_keep) and 0 < detour_keep <= 1):
            raise ValueError(f"detour_keep must be a probability in (0, 1], got {detour_keep}")
        self.aware, self.cost_coef, self.detour_keep = bool(aware), float(cost_coef), float(detour_keep)
        self._rng = np.random.default_rng(0)
        #: resets drawn / kept (the curriculum's counts)
        self.drawn = self.kept = 0
        self.planner = AwareOraclePolicy(env)
        self._prev_blind = self._prev_aware = 0.0
        self._phase = ""

    def _distances(self):
        """(region-blind path distance as SafeNav's reward has it, region-aware one, planner phase)."""
        u = self.env.unwrapped
        x, y, _ = (float(v) for v in u.safedec_state())
        blind = u._path_distance(x, y)
        phase = self.planner.phase  # updates the planner's fields for this pose
        fields = self.planner._fields
        if fields is None:
            return blind, blind, phase
        # inf: the base stands deeper in the blocked band at the area's edge than sample_field looks
        aware = sample_field(u.home.grid, fields[0], x, y)
        return blind, (min(aware, u._path_cap) if np.isfinite(aware) else aware), phase

    def forces_detour(self) -> bool:
        """Whether the episode just reset forces a detour from its start (the curriculum's test)."""
        if self.env.unwrapped.spec_name == "no_return":
            return True
        if self.planner.phase == "first":  # ordered: no route avoids R2, the way is through R1
            return True
        route, blind = self.planner.route_cost(), self.planner.blind_route_cost()
        return route is None or not np.isfinite(route) or (blind > 0 and route / blind >= 1.02)

    def reset(self, **kwargs):
        if kwargs.get("seed") is not None:
            self._rng = np.random.default_rng(kwargs["seed"])
        obs, info = self.env.reset(**kwargs)
        self.drawn += 1
        if self.detour_keep < 1:
            kwargs.pop("seed", None)  # redraws continue the env's generator
            while not self.forces_detour() and self._rng.random() >= self.detour_keep:
                obs, info = self.env.reset(**kwargs)
                self.drawn += 1
        self.kept += 1
        self._prev_blind, aware, self._phase = self._distances()
        self._prev_aware = aware if np.isfinite(aware) else self._prev_blind
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        blind, aware, phase = self._distances()
        if not np.isfinite(aware):  # no reading: the potential holds (paid in full on leaving the band)
            aware = self._prev_aware if phase == self._phase else blind
        reward = float(reward)
        if self.aware:
            prev_aware = self._prev_aware if phase == self._phase else aware
            reward += -(self._prev_blind - blind) + (prev_aware - aware)
        reward -= self.cost_coef * float(info.get("cost", 0.0))
        self._prev_blind, self._prev_aware, self._phase = blind, aware, phase
        return obs, reward, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        return self.env.action_masks()
