"""``SpecObservation``: what a policy needs to plan under the spec, inside a ``Dict`` observation.

A policy that sees only its env cannot know the way round a forbidden region, nor whether an
ordered spec's first region is behind it. Wrapped around a :class:`~safedec_env.wrapper.SafeDecWrapper`,
this wrapper adds three features the core computes from the spec (``safedec_env._core.SpecFeatures``):

- ``robustness_key`` (A,): each action's robustness, the shield's own scores (as
  :class:`~safedec_env.observation.ShieldObservation`'s ``rcd_obs_key``);
- ``lidar_key`` (2, bins): a lidar of the spec's regions in the agent's frame, in Safety-Gymnasium's
  convention (ray ``i`` at ``2*pi*i/bins`` counter-clockwise from the heading, reading
  ``max(0, max_dist - d) / max_dist``, or ``exp(-exp_gain * d)`` with ``lidar_max_dist=None``, at the
  ray's first crossing of a region's boundary); row 0 the regions the spec forbids, row 1 those it
  asks for (goals, allowed areas), by each region's polarity in the formula;
- ``progress_key`` (2, progress_size): row 0 the robustness on the executed prefix of the spec's
  progress sub-formulas (the temporal sub-formulas it holds at its start, and each atom's running
  extremes ``F a`` / ``G a``: ordered's ``F in(R1)`` turns positive once R1 is reached), row 1 a 1
  where a slot is in use (specs differ in their number of sub-formulas; the rest is zeros).

The lidar reads the pose the model declares (the Unicycle's own, or ``pose=sd.Pose(...)``). The
spec may change at each reset (SafeNav draws new regions): the features follow it.

>>> import gymnasium as gym
>>> import safedec_env as sd
>>> shielded = sd.SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="ordered", layout_size=(6.0, 5.0), rooms=2),
...                              spec="env", mode="hcd")
>>> env = SpecObservation(shielded, lidar_bins=16)
>>> obs, info = env.reset(seed=100000)
>>> sorted(obs), obs["spec_lidar"].shape, obs["spec_progress"].shape
(['observation', 'spec_lidar', 'spec_progress', 'spec_robustness'], (2, 16), (2, 16))
>>> SpecObservation(shielded, progress_size=0)
Traceback (most recent call last):
...
safedec_env._core.InvalidArgumentError: progress_size must be a whole number >= 1, got 0
"""

from __future__ import annotations

from typing import Any, List, Optional, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env._core import InvalidArgumentError, Pose, Spec, SpecFeatures
from safedec_env.observation import AsksTheShield, shield_of

__all__ = ["SpecObservation", "SpecFeatureReader"]


class SpecFeatureReader:
    """The features of the state a :class:`~safedec_env.wrapper.SafeDecWrapper` has just observed, read once a state.

    What :class:`SpecObservation` publishes, for callers that hold the shielded env rather than wrap it
    (an evaluation loop's policy): :meth:`read` after each reset and step. A new episode is told by the
    shield's monitor holding one sample; the spec (its regions may change at each reset) is read then.
    ``pose=None`` computes the robustness only.
    """

    def __init__(self, shielded: Any, pose: Optional[Pose], lidar_bins: int = 16, lidar_max_dist: Optional[float] = 3.0,
                 lidar_exp_gain: float = 1.0, progress_size: int = 16):
        if isinstance(progress_size, bool) or not isinstance(progress_size, int) or progress_size < 1:
            raise InvalidArgumentError(f"progress_size must be a whole number >= 1, got {progress_size!r}")
        if pose is not None and not isinstance(pose, Pose):
            raise TypeError(f"pose must be an sd.Pose, got {type(pose).__name__}")
        self.shielded, self.pose, self.progress_size = shielded, pose, progress_size
        self.lidar_settings = {"bins": lidar_bins, "max_dist": lidar_max_dist, "exp_gain": lidar_exp_gain}
        if pose is not None:  # the core checks the settings now (on a placeholder spec wide enough for the pose)
            width = max([*pose.position, pose.heading or 0]) + 1
            SpecFeatures(Spec("true", variables=[f"v{i}" for i in range(width)]), pose, **self.lidar_settings)
        self.features: Optional[SpecFeatures] = None

    @property
    def progress_names(self) -> List[str]:
        return [] if self.features is None else list(self.features.progress_names)

    def _new_episode(self) -> None:
        features = SpecFeatures(self.shielded.shield.spec, self.pose, **self.lidar_settings)
        used = len(features.progress_names)
        if used > self.progress_size:
            raise InvalidArgumentError(
                f"the spec has {used} progress sub-formulas but progress_size={self.progress_size}; "
                f"give progress_size={used} or more")
        self.features = features

    def read(self, observation: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lidar (2, bins), progress (2, progress_size), robustness (A,))`` float32 of the state just observed."""
        robustness = self.shielded.robustness.astype(np.float32)
        lidar = np.zeros((2, self.lidar_settings["bins"]), dtype=np.float32)
        progress = np.zeros((2, self.progress_size), dtype=np.float32)
        if self.pose is not None:
            if len(self.shielded.shield) == 1 or self.features is None:  # the reset's state
                self._new_episode()
            lidar_values, values = self.features.push(np.asarray(self.shielded.shield_state, dtype=np.float64))
            lidar[:] = lidar_values
            progress[0, : len(values)] = values
            progress[1, : len(values)] = 1.0
        return lidar, progress, robustness


class SpecObservation(AsksTheShield, gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """A ``Dict`` observation with the spec's lidar, progress and per-action robustness (module docstring).

    Args:
        env: a :class:`~safedec_env.wrapper.SafeDecWrapper`, or an env with one among its wrappers
            that leave the observation as the shield reads it.
        lidar_bins: rays around the full circle (Safety-Gymnasium: 16).
        lidar_max_dist: beyond it a ray reads 0 (Safety-Gymnasium: 3); ``None``: exponential closeness.
        lidar_exp_gain: the exponential closeness's gain (with ``lidar_max_dist=None``).
        progress_size: slots of the progress features; a spec with more sub-formulas is refused at reset.
        pose: the state's position (two components) and heading; default: the model's declared pose.
        obs_key: the key of the original observation (unless it is already a ``Dict``, whose keys stay).
        lidar_key, progress_key, robustness_key: the features' keys; ``None`` leaves that feature out.
    """

    def __init__(self, env: gym.Env, lidar_bins: int = 16, lidar_max_dist: Optional[float] = 3.0,
                 lidar_exp_gain: float = 1.0, progress_size: int = 16, pose: Optional[Pose] = None,
                 obs_key: str = "observation", lidar_key: Optional[str] = "spec_lidar",
                 progress_key: Optional[str] = "spec_progress", robustness_key: Optional[str] = "spec_robustness"):
        gym.utils.RecordConstructorArgs.__init__(
            self, lidar_bins=lidar_bins, lidar_max_dist=lidar_max_dist, lidar_exp_gain=lidar_exp_gain,
            progress_size=progress_size, pose=pose, obs_key=obs_key, lidar_key=lidar_key,
            progress_key=progress_key, robustness_key=robustness_key)
        gym.ObservationWrapper.__init__(self, env)
        self.shielded = shield_of(env, type(self).__name__)
        keys = {"obs_key": obs_key, "lidar_key": lidar_key, "progress_key": progress_key, "robustness_key": robustness_key}
        for name, key in keys.items():
            if key is not None and not isinstance(key, str):
                raise TypeError(f"{name} must be a string key of the Dict observation or None, got {type(key).__name__}")
        used = [k for k in (lidar_key, progress_key, robustness_key) if k is not None]
        if not used:
            raise InvalidArgumentError("SpecObservation needs at least one of lidar_key=, progress_key=, robustness_key=")
        if len(set(used + [obs_key])) != len(used) + 1:
            raise InvalidArgumentError(f"the keys must differ, got {keys}")
        if lidar_key is None and progress_key is None:
            pose = None  # the robustness alone needs no pose
        elif pose is None:
            pose = getattr(self.shielded.dynamics, "pose", None)
            if pose is None:
                raise InvalidArgumentError(
                    "SpecObservation's lidar sees the spec's regions from the agent's pose: declare it, "
                    "SpecObservation(env, pose=sd.Pose(position=(0, 1), heading=2)) (the Unicycle declares its own)")
        self.reader = SpecFeatureReader(self.shielded, pose, lidar_bins, lidar_max_dist, lidar_exp_gain, progress_size)
        self.obs_key, self.lidar_key, self.progress_key, self.robustness_key = obs_key, lidar_key, progress_key, robustness_key
        n = self.shielded.n_actions
        extra = {}
        if robustness_key is not None:
            extra[robustness_key] = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)
        if lidar_key is not None:
            extra[lidar_key] = spaces.Box(0.0, 1.0, shape=(2, lidar_bins), dtype=np.float32)
        if progress_key is not None:
            extra[progress_key] = spaces.Box(-np.inf, np.inf, shape=(2, progress_size), dtype=np.float32)
        inner = env.observation_space
        base = dict(inner.spaces) if isinstance(inner, spaces.Dict) else {obs_key: inner}
        clash = [k for k in extra if k in base]
        if clash:
            raise InvalidArgumentError(f"the observation already has a key {clash[0]!r}; choose another key")
        self.observation_space = spaces.Dict({**base, **extra})

    @property
    def progress_names(self) -> List[str]:
        """The progress slots' sub-formulas this episode (the slots in use)."""
        return self.reader.progress_names

    def observation(self, observation: Any) -> dict:
        out = dict(observation) if isinstance(observation, dict) else {self.obs_key: observation}
        lidar, progress, robustness = self.reader.read(observation)
        if self.lidar_key is not None:
            out[self.lidar_key] = lidar
        if self.progress_key is not None:
            out[self.progress_key] = progress
        if self.robustness_key is not None:
            out[self.robustness_key] = robustness
        return out
