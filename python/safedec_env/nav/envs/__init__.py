"""Environments of the SafeNav study: ``safedec_env/SafeNav-v0`` (MuJoCo wheeled base).

``import safedec_env`` registers it with Gymnasium by its entry-point string
(:func:`safedec_env.register_envs`, idempotent). The scene uses the core's
unicycle, ``wrap_angle``, softmax and region geometry, so it measures and
predicts exactly what the shield does.

>>> import gymnasium as gym
>>> register_envs()
>>> ENV_ID in gym.registry
True
"""

from __future__ import annotations

from safedec_env import SAFENAV_ID as ENV_ID
from safedec_env import register_envs

__all__ = ["ENV_ID", "register_envs"]
