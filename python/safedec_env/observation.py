"""``ShieldObservation``: the shield's mask and robustness inside a ``Dict`` observation.

Some learners read what they may do from the observation rather than from a method: RLlib's action
masking reads ``obs["action_mask"]`` beside ``obs["observations"]``, Tianshou's DQN masks its
Q-values with ``obs["mask"]``, and :class:`safedec_env.sb3.RCDPolicy` computes the RCD bias from the
candidates' robustness. Wrapped around a :class:`~safedec_env.wrapper.SafeDecWrapper` (directly or
with other wrappers between), this wrapper turns each observation into a ``Dict``: the original
under ``obs_key`` (or a ``Dict`` observation's own keys), the mask (A,) float32 (1 = allowed) under
``mask_obs_key``, the robustness of the state's candidates (A,) float32 under ``rcd_obs_key``. Both
are those of the state the observation shows (``info["safedec"]`` of the same step).

>>> import gymnasium as gym
>>> import safedec_env as sd
>>> shielded = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x_dot) < 0.3)",
...                              variables=("x", "x_dot", "theta", "theta_dot"), dynamics="simulate", mode="hcd")
>>> env = ShieldObservation(shielded, mask_obs_key="action_mask", obs_key="observations")
>>> obs, info = env.reset(seed=0)
>>> sorted(obs), obs["action_mask"].tolist() == info["safedec"]["mask"].tolist()
(['action_mask', 'observations'], True)
>>> ShieldObservation(gym.make("CartPole-v1"), mask_obs_key="mask")
Traceback (most recent call last):
...
TypeError: ShieldObservation shows what a SafeDecWrapper decides, but <TimeLimit<OrderEnforcing<PassiveEnvChecker<CartPoleEnv<CartPole-v1>>>>> has none inside: wrap it first, ShieldObservation(SafeDecWrapper(env, spec, ...), ...)
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env._core import InvalidArgumentError

__all__ = ["ShieldObservation", "shield_of"]


def shield_of(env: gym.Env, owner: str) -> Any:
    """The :class:`~safedec_env.wrapper.SafeDecWrapper` in ``env``'s chain of wrappers (``owner`` names the
    caller in the error when there is none)."""
    from safedec_env.wrapper import SafeDecWrapper

    inner = env
    while True:
        if isinstance(inner, SafeDecWrapper):
            return inner
        if not isinstance(inner, gym.Wrapper):
            raise TypeError(
                f"{owner} shows what a SafeDecWrapper decides, but {env} has none inside: "
                f"wrap it first, {owner}(SafeDecWrapper(env, spec, ...), ...)"
            )
        inner = inner.env


class AsksTheShield:
    """What an agent asks the shield, on the outermost of the observation wrappers (vector envs call these
    by name): the wrapped :class:`~safedec_env.wrapper.SafeDecWrapper` (``self.shielded``) answers."""

    shielded: Any

    def action_masks(self) -> np.ndarray:
        return self.shielded.action_masks()

    def decide(self, logits: Any, greedy: bool = True, seed: Any = None, uniforms: Any = None) -> Any:
        return self.shielded.decide(logits, greedy, seed, uniforms)

    safedec_decide = decide


class ShieldObservation(AsksTheShield, gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """A ``Dict`` observation with the shield's mask and/or robustness (see the module docstring).

    Args:
        env: a :class:`~safedec_env.wrapper.SafeDecWrapper`, or an env with one among its wrappers.
        mask_obs_key: the key of the mask (A,) float32, 1 = allowed; ``None``: not published.
        rcd_obs_key: the key of the candidates' robustness (A,) float32; ``None``: not published.
        obs_key: the key of the original observation (unless it is already a ``Dict``, whose keys stay).
    """

    def __init__(self, env: gym.Env, mask_obs_key: Optional[str] = None, rcd_obs_key: Optional[str] = None,
                 obs_key: str = "observation"):
        gym.utils.RecordConstructorArgs.__init__(self, mask_obs_key=mask_obs_key, rcd_obs_key=rcd_obs_key, obs_key=obs_key)
        gym.ObservationWrapper.__init__(self, env)
        self.shielded = shield_of(env, type(self).__name__)
        if mask_obs_key is None and rcd_obs_key is None:
            raise InvalidArgumentError("ShieldObservation needs mask_obs_key= or rcd_obs_key= (the keys to publish)")
        for name, key in (("mask_obs_key", mask_obs_key), ("rcd_obs_key", rcd_obs_key), ("obs_key", obs_key)):
            if key is not None and not isinstance(key, str):
                raise TypeError(f"{name} must be a string key of the Dict observation, got {type(key).__name__}")
        if rcd_obs_key is not None and rcd_obs_key == mask_obs_key:
            raise InvalidArgumentError("rcd_obs_key and mask_obs_key must differ")
        self.mask_obs_key, self.rcd_obs_key, self.obs_key = mask_obs_key, rcd_obs_key, obs_key
        n = self.shielded.n_actions
        extra = {}
        if rcd_obs_key is not None:
            extra[rcd_obs_key] = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)
        if mask_obs_key is not None:
            extra[mask_obs_key] = spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
        inner = env.observation_space
        base = dict(inner.spaces) if isinstance(inner, spaces.Dict) else {obs_key: inner}
        # the env's own mask key may be published again, now ANDed with the safety mask
        clash = [k for k in extra if k in base and k != self.shielded.env_mask_key]
        if clash:
            raise InvalidArgumentError(f"the observation already has a key {clash[0]!r}; choose another key")
        self.observation_space = spaces.Dict({**base, **extra})

    def observation(self, observation: Any) -> dict:
        out = dict(observation) if isinstance(observation, dict) else {self.obs_key: observation}
        shielded = self.shielded
        if self.rcd_obs_key is not None:
            out[self.rcd_obs_key] = shielded.robustness.astype(np.float32)
        if self.mask_obs_key is not None:
            out[self.mask_obs_key] = shielded.action_masks().astype(np.float32)
        return out

