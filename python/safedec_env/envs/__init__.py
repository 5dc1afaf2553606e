"""Environments of safedec-env: ``safedec_env/SafeNav-v0`` (MuJoCo wheeled base).

``register_envs()`` registers them with Gymnasium; ``safedec_env`` calls it on
import, and calling it again is harmless. The scene uses the core's action
table, unicycle, ``wrap_angle``, softmax and region geometry, so it measures
and predicts exactly what the shield does.

>>> register_envs()
>>> import gymnasium as gym
>>> "safedec_env/SafeNav-v0" in gym.registry
True
"""

from __future__ import annotations

ENV_ID = "safedec_env/SafeNav-v0"


def register_envs() -> None:
    """Register ``safedec_env/SafeNav-v0`` with Gymnasium (idempotent)."""
    import gymnasium as gym

    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="safedec_env.envs.safenav:SafeNavEnv",
        # the env truncates at its own ``max_steps`` kwarg, so no TimeLimit here
        max_episode_steps=None,
    )


__all__ = ["ENV_ID", "register_envs"]
