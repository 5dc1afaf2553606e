"""The spec-aware observation of SafeNav as one vector, and the numpy policy that reads it.

The vector is ``[SafeNav's 42 observations, lidar (2 x 16), tanh(progress values) (the first 16), progress
slots in use (16), tanh(each action's robustness) (5), the spec family one-hot (4)]``: the library's
:class:`~safedec_env.spec_observation.SpecFeatureReader` computes the features (in the core), this
module only lays them out. One policy serves the four families, told which one it is under: the
families share everything but the spec (the homes, the goal, the motion), the lidar and the progress
are the same quantities for each, and training one policy on all four gives each family four times
the steps a per-family policy would get on this machine's budget.

The first layer of a new policy is the shipped spec-blind PPO's (``ppo_safenav.npz``) on the first
42 inputs and zeros on the spec features, so training starts from the shipped navigator exactly.

A policy whose metadata says ``"route": "aware"`` reads SafeNav's route terms (the path distance and the
bearing to the route's waypoint, entries ``ROUTE_TERMS`` of the 42) measured on the region-aware route
(:meth:`~safedec_env.nav.envs.aware_oracle.AwareOraclePolicy.route_terms`: the route round the spec's
forbidden area of the current phase) in place of the region-blind one: the same map knowledge SafeNav's
observation already gives, with the spec's regions in it. The spec-blind navigator follows its route
inputs, so started from it on the aware route it goes round a forbidden region from the first step
(docs/training.md, "Session 11"). Without the key (``"blind"``) the 42 are SafeNav's own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
from safedec_env.nav.envs.regions import SPEC_FAMILIES
from safedec_env.nav.envs.safenav import ROUTE_TERMS
from safedec_env.nav.policies import NumpyPolicy, PolicyFileError, load_shipped_policy
from safedec_env.spec_observation import SpecFeatureReader

__all__ = ["LIDAR_BINS", "PROGRESS_SIZE", "ROUTES", "spec_vector", "spec_dim", "route_of", "SpecVectorReader", "SpecVector",
           "SpecPolicy", "extended_base", "SPEC_POLICY_PATHS"]

LIDAR_BINS = 16
PROGRESS_SIZE = 16
#: the reader's slots: a geofence of 13 boxes has 27 sub-formulas; the vector keeps the first PROGRESS_SIZE
#: (the anchored sub-formulas come first, then the atoms in the order the spec names them)
READ_PROGRESS = 64
BASE_DIM = 42
DATA = Path(__file__).resolve().parent.parent / "data"
#: the shipped spec-aware policies, by the name ``safedec eval --policy`` takes
SPEC_POLICY_PATHS = {"ppo-spec": DATA / "ppo_spec_safenav.npz", "ppo-lag": DATA / "ppo_lag_safenav.npz"}
#: where the vector's route terms are measured: SafeNav's region-blind route, or round the spec's forbidden area
ROUTES = ("blind", "aware")


def spec_dim(n_actions: int = 5) -> int:
    return BASE_DIM + 2 * LIDAR_BINS + 2 * PROGRESS_SIZE + n_actions + len(SPEC_FAMILIES)


def spec_vector(obs: np.ndarray, lidar: np.ndarray, progress: np.ndarray, robustness: np.ndarray, family: str) -> np.ndarray:
    """The raw vector (before the policy's normalisation) of one state."""
    onehot = np.zeros(len(SPEC_FAMILIES))
    onehot[SPEC_FAMILIES.index(family)] = 1.0
    return np.concatenate([np.asarray(obs, dtype=np.float64), lidar.ravel(), np.tanh(progress[0, :PROGRESS_SIZE]), progress[1, :PROGRESS_SIZE],
                           np.tanh(np.nan_to_num(robustness, posinf=1e3, neginf=-1e3)), onehot])


def reader_of(shielded: Any) -> SpecFeatureReader:
    return SpecFeatureReader(shielded, shielded.pose, lidar_bins=LIDAR_BINS, progress_size=READ_PROGRESS)


def check_route(route: str) -> str:
    if route not in ROUTES:
        raise ValueError(f"route must be one of {ROUTES}, got {route!r}")
    return route


def route_of(policy: NumpyPolicy) -> str:
    """Where ``policy``'s vector measures the route terms (its metadata's ``"route"``; ``"blind"`` without one)."""
    route = policy.metadata.get("route", "blind")
    if route not in ROUTES:
        raise PolicyFileError(f"a spec-vector policy's metadata 'route' must be one of {ROUTES}, got {route!r}")
    return route


class SpecVectorReader:
    """One state's raw spec vector in the shielded env: the shield's features of the state it has just
    observed, and the route terms where ``route`` (one of ``ROUTES``) says."""

    def __init__(self, shielded: Any, route: str = "blind"):
        self.shielded, self.route = shielded, check_route(route)
        self.features = reader_of(shielded)
        self.planner = AwareOraclePolicy(shielded) if route == "aware" else None

    def read(self, obs: np.ndarray) -> np.ndarray:
        lidar, progress, robustness = self.features.read(obs)
        if self.planner is not None:
            obs = np.array(obs, dtype=np.float64)
            obs[ROUTE_TERMS] = self.planner.route_terms()
        return spec_vector(obs, lidar, progress, robustness, self.shielded.unwrapped.spec_name)


class SpecVector(gym.ObservationWrapper):
    """SafeNav's observation as the spec vector, normalised as ``policy`` does (training envs).

    Wraps ``env``: a :class:`~safedec_env.wrapper.SafeDecWrapper` around SafeNav, or a reward wrapper
    around one (then pass the SafeDecWrapper as ``shielded``); keeps its ``action_masks``. The route
    terms are measured where ``policy``'s metadata says (:func:`route_of`)."""

    def __init__(self, env: gym.Env, policy: NumpyPolicy, shielded: Optional[gym.Env] = None):
        super().__init__(env)
        self.shielded, self.policy = (shielded if shielded is not None else env), policy
        self.reader = SpecVectorReader(self.shielded, route_of(policy))
        c = policy.obs_clip
        self.observation_space = spaces.Box(-c, c, shape=(policy.obs_dim,), dtype=np.float32)

    def observation(self, observation: Any) -> np.ndarray:
        return self.policy.normalize(self.reader.read(observation)).astype(np.float32)

    def action_masks(self) -> np.ndarray:
        return self.shielded.action_masks()


#: what reading a spec-vector policy file needs from its metadata; the rest describes the run that made it
POLICY_KEYS = ("format_version", "activation", "hidden", "n_actions", "obs_dim", "obs_clip", "obs_epsilon",
               "obs_normalized", "observation", "route", "env_id", "env_kwargs")


def policy_layout(metadata: dict) -> dict:
    """The :data:`POLICY_KEYS` of ``metadata``: what a policy trained from it inherits (its own run's keys are its
    own, so a warm start never carries the run of the policy it started from as if it were its own)."""
    return {k: metadata[k] for k in POLICY_KEYS if k in metadata}


def extended_base(n_actions: int = 5, route: str = "blind") -> NumpyPolicy:
    """The shipped PPO widened to the spec vector: zero weights and identity normalisation on the new inputs;
    its vector's route terms measured on ``route`` (one of ``ROUTES``)."""
    check_route(route)
    base = load_shipped_policy()
    extra = spec_dim(n_actions) - BASE_DIM
    weights = [w.copy() for w in base.weights]
    weights[0] = np.concatenate([weights[0], np.zeros((weights[0].shape[0], extra))], axis=1)
    mean = np.concatenate([base.obs_mean, np.zeros(extra)])
    var = np.concatenate([base.obs_var, np.full(extra, 1.0 - base.obs_epsilon)])
    navigator = {k: v for k, v in base.metadata.items() if k not in POLICY_KEYS}
    meta = {**policy_layout(base.metadata), "observation": "spec_vector", "obs_dim": spec_dim(n_actions), "route": route,
            "base": navigator}
    return NumpyPolicy(weights, [b.copy() for b in base.biases], base.activation, mean, var, base.obs_epsilon,
                       base.obs_clip, meta)


class SpecPolicy:
    """A :class:`NumpyPolicy` over the spec vector, reading the features from the shielded env it acts in.

    ``logits(obs)`` takes SafeNav's plain observation (as ``safedec eval``'s loop passes it) and adds
    the features of the state the shield has just observed (and the route its metadata asks for,
    :func:`route_of`); call it once a step."""

    def __init__(self, policy: NumpyPolicy, shielded: Any):
        if policy.obs_dim != spec_dim(policy.n_actions):
            raise PolicyFileError(f"a spec-aware policy reads {spec_dim(policy.n_actions)} inputs, this one {policy.obs_dim}")
        self.policy, self.shielded = policy, shielded
        self.reader = SpecVectorReader(shielded, route_of(policy))
        self.n_actions = policy.n_actions
        self.metadata = policy.metadata

    @classmethod
    def load(cls, name_or_path: str, shielded: Any, seed: Optional[int] = None) -> "SpecPolicy":
        path = SPEC_POLICY_PATHS.get(name_or_path, Path(name_or_path))
        return cls(NumpyPolicy.load(path, seed=seed), shielded)

    def vector(self, obs: np.ndarray) -> np.ndarray:
        return self.reader.read(obs)

    def logits(self, obs: np.ndarray) -> np.ndarray:
        return self.policy.logits(self.vector(obs))

    def act(self, obs: np.ndarray, deterministic: bool = True) -> int:
        return self.policy.act(self.vector(obs), deterministic)

    def reset(self, seed: Optional[int] = None) -> None:
        self.policy.reset(seed)
