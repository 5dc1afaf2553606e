"""Learned dynamics for envs that cannot be simulated (Box2D's LunarLander, a real robot, a log of data).

:class:`LearnedDynamics` fits, for each discrete action, a regression from the state to the change of
state in one step, from rollouts of the env itself (:func:`rollouts`) or from recorded transitions, and
reports its one-step error on held-out rollouts (seeds disjoint from the fitting ones). It is a dynamics
model like any other (``n_actions``, ``predict(state) -> (A, n)``): give it to ``SafeDecWrapper(dynamics=)``
with ``margin="auto"``, and the margin is measured from this model's error against the env's true steps
(:mod:`safedec_env.calibration`).

The regressions are scikit-learn's (``pip install "safedec-env[learn]"``):

- ``kind="linear"``: ridge regression on the state (the issue's hand-fitted per-action linear model);
- ``kind="quadratic"``: ridge regression on the state's degree-2 monomials (a smooth nonlinear model that
  still predicts as one matrix product);
- ``kind="mlp"``: a small neural network (``MLPRegressor``), for strongly nonlinear dynamics.

Linear and quadratic models predict with their fitted coefficients in numpy (a few microseconds a call);
the network calls scikit-learn.

>>> import gymnasium as gym
>>> from safedec_env.learned import LearnedDynamics, rollouts
>>> data = rollouts(lambda: gym.make("CartPole-v1"), lambda env: env.unwrapped.state, steps=600, seed=0)
>>> model = LearnedDynamics.fit(data, kind="linear", held_out=rollouts(
...     lambda: gym.make("CartPole-v1"), lambda env: env.unwrapped.state, steps=300, seed=10_000))
>>> model.predict([0.0, 0.0, 0.01, 0.0]).shape
(2, 4)
>>> bool(model.error["rmse"][1] < 0.01)  # the cart's velocity after one step, near-linear
True
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from safedec_env._core import InvalidArgumentError, ShapeError

__all__ = ["LearnedDynamics", "Transitions", "rollouts", "read_state", "flat_observation", "KINDS"]

#: The regressions :class:`LearnedDynamics` fits.
KINDS = ("linear", "quadratic", "mlp")


@dataclass
class Transitions:
    """Recorded one-step transitions: ``states[i]`` under ``actions[i]`` became ``next_states[i]``."""

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    #: the seeds of the episodes they came from (for reports: fitting and held-out seeds must be disjoint)
    seeds: List[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.states = np.asarray(self.states, dtype=np.float64)
        self.next_states = np.asarray(self.next_states, dtype=np.float64)
        self.actions = np.asarray(self.actions, dtype=np.int64)
        if self.states.ndim != 2 or self.states.shape != self.next_states.shape or len(self.actions) != len(self.states):
            raise ShapeError(
                f"transitions need states (N, n), actions (N,) and next_states (N, n); got {self.states.shape}, "
                f"{self.actions.shape} and {self.next_states.shape}"
            )
        if not (np.isfinite(self.states).all() and np.isfinite(self.next_states).all()):
            raise InvalidArgumentError("transitions hold a NaN or infinite state; drop those steps before fitting")

    def __len__(self) -> int:
        return len(self.states)


def flat_observation(obs: Any) -> np.ndarray:
    """An observation of numbers as one flat state; a Tuple or Dict one (Blackjack's (sum, card, ace)) in order."""
    if isinstance(obs, (tuple, list)):
        return np.concatenate([flat_observation(o) for o in obs]) if obs else np.zeros(0)
    if isinstance(obs, dict):
        return np.concatenate([flat_observation(obs[k]) for k in obs])
    return np.asarray(obs, dtype=np.float64).ravel()


def read_state(state_fn: Any, env: Any, obs: Any) -> np.ndarray:
    """The state by the wrapper's conventions: ``"obs"`` (the observation, flattened), a function with one
    parameter named ``obs`` (given the observation) or any other one-parameter function (given the env)."""
    if isinstance(state_fn, str):
        if state_fn != "obs":
            raise InvalidArgumentError(f"state_fn must be 'obs' or a function, got {state_fn!r}")
        return flat_observation(obs)
    if list(inspect.signature(state_fn).parameters) == ["obs"]:
        return np.asarray(state_fn(obs), dtype=np.float64).ravel()
    return np.asarray(state_fn(env), dtype=np.float64).ravel()


def rollouts(make_env: Callable[[], Any], state_fn: Any, steps: int, seed: int,
             policy: Optional[Callable[[Any, np.random.Generator], int]] = None) -> Transitions:
    """``steps`` transitions of the env under ``policy(env, rng)`` (default: uniformly random actions).

    Episode ``i`` is reset with seed ``seed + i`` and actions are drawn from ``default_rng(seed)``, so the
    same arguments give the same transitions. ``state_fn`` (see :func:`read_state`: ``"obs"``, ``f(obs)``
    or ``f(env)``) is the state after reset and after every step, the state the spec and the model are
    written over.
    """
    env = make_env()
    try:
        n = int(env.action_space.n)
        start = int(getattr(env.action_space, "start", 0))
        rng = np.random.default_rng(seed)
        states, actions, nexts, seeds = [], [], [], []
        episode = 0
        while len(states) < steps:
            obs, _ = env.reset(seed=seed + episode)
            seeds.append(seed + episode)
            episode += 1
            state = read_state(state_fn, env, obs).copy()
            done = False
            while not done and len(states) < steps:
                action = int(policy(env, rng)) if policy is not None else start + int(rng.integers(n))
                obs, _, terminated, truncated, _ = env.step(action)
                nxt = read_state(state_fn, env, obs).copy()
                states.append(state)
                actions.append(action - start)
                nexts.append(nxt)
                state, done = nxt, terminated or truncated
        return Transitions(np.array(states), np.array(actions), np.array(nexts), seeds)
    finally:
        env.close()


def _features(kind: str, states: np.ndarray) -> np.ndarray:
    """The regressors of the linear and quadratic models: ``[1, s]`` or ``[1, s, s_i s_j (i <= j)]``."""
    ones = np.ones((states.shape[0], 1))
    if kind == "linear":
        return np.hstack([ones, states])
    i, j = np.triu_indices(states.shape[1])
    return np.hstack([ones, states, states[:, i] * states[:, j]])


class LearnedDynamics:
    """A per-action regression of the next state, fitted from transitions (see the module docs).

    ``error``: the one-step error on the held-out transitions given to :meth:`fit`, per state component
    (``rmse``, ``max``, and ``quantile_999``, the 0.999 quantile of the absolute error), with their count
    and seeds; ``None`` when no held-out data was given.
    """

    def __init__(self, kind: str, n_actions: int, dim: int, coefficients: Optional[np.ndarray] = None,
                 networks: Optional[Sequence[Any]] = None, error: Optional[Dict[str, Any]] = None,
                 fit_seeds: Sequence[int] = ()):
        self.kind, self.n_actions, self.dim = kind, int(n_actions), int(dim)
        self._coefficients = coefficients  # (A, features, n): the state change is features @ coefficients[a]
        self._networks = list(networks) if networks is not None else None
        self.error = error
        self.fit_seeds = list(fit_seeds)

    @classmethod
    def fit(cls, data: Transitions, kind: str = "linear", held_out: Optional[Transitions] = None,
            n_actions: Optional[int] = None, ridge: float = 1e-6, hidden: Sequence[int] = (64, 64),
            seed: int = 0) -> "LearnedDynamics":
        """Fit one regression per action on ``data``; measure the one-step error on ``held_out``."""
        if kind not in KINDS:
            raise InvalidArgumentError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
        try:
            from sklearn.compose import TransformedTargetRegressor
            from sklearn.linear_model import Ridge
            from sklearn.neural_network import MLPRegressor
            from sklearn.pipeline import make_pipeline
            from sklearn.preprocessing import StandardScaler
        except ImportError as exc:  # pragma: no cover - the extra is in the test environment
            raise ImportError('learned dynamics need scikit-learn: pip install "safedec-env[learn]"') from exc
        if held_out is not None and set(data.seeds) & set(held_out.seeds):
            raise InvalidArgumentError(
                f"the held-out transitions share episode seeds {sorted(set(data.seeds) & set(held_out.seeds))[:5]} "
                "with the fitting ones; draw them from a disjoint seed range"
            )
        n = int(n_actions) if n_actions is not None else int(data.actions.max()) + 1
        dim = data.states.shape[1]
        missing = [a for a in range(n) if not np.any(data.actions == a)]
        if missing:
            raise InvalidArgumentError(f"no transitions of action(s) {missing} to fit; collect more rollouts")
        deltas = data.next_states - data.states
        model = cls(kind, n, dim, fit_seeds=data.seeds)
        if kind == "mlp":
            model._networks = []
            for a in range(n):
                rows = data.actions == a
                # states and changes standardised: a step's change is orders of magnitude below the state
                net = TransformedTargetRegressor(
                    regressor=make_pipeline(StandardScaler(), MLPRegressor(hidden_layer_sizes=tuple(hidden), max_iter=1000,
                                                                           random_state=seed + a)),
                    transformer=StandardScaler())
                net.fit(data.states[rows], deltas[rows])
                model._networks.append(net)
        else:
            coefficients = []
            for a in range(n):
                rows = data.actions == a
                reg = Ridge(alpha=ridge, fit_intercept=False)
                reg.fit(_features(kind, data.states[rows]), deltas[rows])
                coefficients.append(np.asarray(reg.coef_, dtype=np.float64).reshape(dim, -1).T)
            model._coefficients = np.array(coefficients)
        if held_out is not None:
            model.error = model.one_step_error(held_out)
        return model

    def _deltas(self, states: np.ndarray, action: int) -> np.ndarray:
        if self._networks is not None:
            return np.asarray(self._networks[action].predict(states), dtype=np.float64).reshape(states.shape)
        return _features(self.kind, states) @ self._coefficients[action]

    def predict(self, state: Any) -> np.ndarray:
        """The predicted next state under each action, (A, n)."""
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (self.dim,):
            raise ShapeError(f"the learned model predicts from states of shape ({self.dim},), got {s.shape}")
        if self._networks is None:
            features = _features(self.kind, s[None])[0]
            return s + np.einsum("f,afn->an", features, self._coefficients)
        return np.array([s + self._deltas(s[None], a)[0] for a in range(self.n_actions)])

    def predict_transitions(self, data: Transitions) -> np.ndarray:
        """The predicted next state of each recorded transition, (N, n)."""
        out = np.empty_like(data.next_states)
        for a in range(self.n_actions):
            rows = data.actions == a
            if rows.any():
                out[rows] = data.states[rows] + self._deltas(data.states[rows], a)
        return out

    def one_step_error(self, data: Transitions) -> Dict[str, Any]:
        """Per-component one-step error on ``data``: rmse, max, 0.999 quantile of the absolute error."""
        err = np.abs(self.predict_transitions(data) - data.next_states)
        return {
            "rmse": np.sqrt(np.mean(err**2, axis=0)).tolist(),
            "max": err.max(axis=0).tolist(),
            "quantile_999": np.quantile(err, 0.999, axis=0, method="inverted_cdf").tolist(),
            "samples": len(data),
            "seeds": (min(data.seeds), max(data.seeds)) if data.seeds else None,
        }

    def __repr__(self) -> str:
        return f"LearnedDynamics(kind={self.kind!r}, n_actions={self.n_actions}, dim={self.dim})"
