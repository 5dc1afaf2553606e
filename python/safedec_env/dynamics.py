"""Dynamics models for SafeDec: the protocol, adapters and exact lookahead by simulation.

A *dynamics model* is anything with ``n_actions`` and ``predict(state) ->
(A, n)``: the predicted next state of ``state`` under each of the ``A``
discrete actions. :func:`as_dynamics` turns every supported object into one:

- an :class:`safedec_env.Unicycle` (returned unchanged: the core uses it at
  native speed, also for multi-step lookahead);
- any object that already has ``predict`` (and ``n_actions``, or pass it);
- a Python callable ``f(state, action) -> next_state``, or its vectorised
  form ``f(states (A, n), actions (A,)) -> (A, n)`` (:class:`CallableDynamics`;
  detected on the first call, or say so with ``vectorized=``);
- a model with several possible next states per action (set-valued or
  stochastic dynamics): ``n_outcomes`` and ``predict_outcomes(state) ->
  (A, K, n)`` or ``((A, K, n), weights (A, K))``; the shield scores each
  action by the worst case over its outcomes (or ``aggregate="mean"`` /
  ``"quantile:Q"``). Adapters: :class:`TabularDynamics` (a tabular env's
  ``P``: FrozenLake, Taxi, CliffWalking), :class:`NoisyDynamics` (any model
  plus a set of perturbations, e.g. the unicycle plus a noise set),
  :class:`OutcomeCallable` (``f(state, action) -> (K, n)``) and
  ``SimulationLookahead(env, outcomes=K)`` (K fresh random outcomes);
- an environment that can save and restore its state (exact lookahead by
  simulation, :class:`SimulationLookahead`): either it implements the small
  protocol below, or it is one of Gymnasium's classic-control envs
  (CartPole, Acrobot, MountainCar; :func:`classic_control`), or you give the
  get/set functions yourself.

The simulation protocol (implemented by ``safedec_env/SafeNav-v0``), on the
unwrapped env:

- ``safedec_state() -> ndarray (n,)``: the state the spec is written over;
- ``safedec_snapshot() -> object``: everything needed to continue exactly
  from here (simulator state, counters, RNG state);
- ``safedec_restore(snapshot)``: go back to a snapshot, after which
  ``step`` gives bit-identical results;
- optionally, a class attribute ``safedec_scratch``: names of attributes
  that are not state (buffers and memo caches rewritten before they are
  read), which the restore check then does not compare.

Lookahead steps the *unwrapped* env (so outer wrappers such as ``TimeLimit``
never see the simulated steps) and restores it before returning.

>>> import numpy as np
>>> import safedec_env as sd
>>> from safedec_env.dynamics import as_dynamics
>>> model = as_dynamics(lambda s, a: s + [0.1 * (a - 1), 0.0], n_actions=3)
>>> model.predict([0.0, 0.0]).round(2).tolist()
[[-0.1, 0.0], [0.0, 0.0], [0.1, 0.0]]
>>> model.vectorized
False
>>> unicycle = sd.Unicycle(actions=[{"name": "ahead", "forward": 0.25}, {"name": "stop"}])
>>> as_dynamics(unicycle) is unicycle
True
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Protocol, Sequence, runtime_checkable

import numpy as np

from safedec_env import simulators
from safedec_env._core import InvalidArgumentError, ShapeError, Unicycle
# exact lookahead by simulation and the env-specific lookaheads live beside this module, re-exported here
from safedec_env.simulation import SIMULATION_PROTOCOL, IncompleteSnapshotError, SimulationLookahead, _as_state
from safedec_env.simulators import classic_control, gym_reset_needed, highway, minigrid  # noqa: F401

__all__ = [
    "Dynamics",
    "CallableDynamics",
    "PredictDynamics",
    "SimulationLookahead",
    "IncompleteSnapshotError",
    "TabularDynamics",
    "NoisyDynamics",
    "OutcomeCallable",
    "classic_control",
    "toy_text",
    "highway",
    "minigrid",
    "as_dynamics",
    "SIMULATION_PROTOCOL",
]



@runtime_checkable
class Dynamics(Protocol):
    """What the wrapper needs from a dynamics model.

    Optional extras the wrapper uses when present: ``in_place_actions`` (the
    filter's default fallback set) and ``sync()`` (called once per env step
    before predicting, so a simulator can take its root snapshot).
    """

    @property
    def n_actions(self) -> int: ...

    def predict(self, state: Any) -> np.ndarray: ...


class PredictDynamics:
    """An object with ``predict(state) -> (A, n)`` but no ``n_actions``, given one."""

    def __init__(self, model: Any, n_actions: int, in_place_actions: Optional[Sequence[int]] = None):
        self.model = model
        self.n_actions = int(n_actions)
        self.in_place_actions = list(in_place_actions) if in_place_actions is not None else getattr(model, "in_place_actions", None)

    def predict(self, state: Any) -> np.ndarray:
        out = np.asarray(self.model.predict(state), dtype=np.float64)
        if out.ndim != 2 or out.shape[0] != self.n_actions:
            raise ShapeError(f"model.predict returned shape {out.shape}, expected ({self.n_actions}, n)")
        return out

    def __repr__(self) -> str:
        return f"PredictDynamics({self.model!r}, n_actions={self.n_actions})"


class CallableDynamics:
    """A Python function as dynamics: ``f(state, action) -> next_state``.

    With ``vectorized=True`` the function is called once per prediction as
    ``f(states (A, n), actions (A,)) -> (A, n)`` (the state repeated A times,
    ``actions`` the action values). With ``vectorized=None`` (default) the
    first call tries both forms: it keeps the vectorised one if it agrees
    with the per-action calls (or is the only one that works); otherwise
    ``f`` is called once per action.

    ``actions``: the action values passed to ``f`` (default ``0..A-1``; the
    wrapper passes ``start + i`` for a ``Discrete(n, start=start)`` space).

    >>> import numpy as np
    >>> f = lambda s, a: s + np.stack([0.1 * np.asarray(a), np.zeros_like(np.asarray(a, float))], -1)
    >>> model = CallableDynamics(f, n_actions=2)
    >>> model.predict([1.0, 0.0]).tolist(), model.vectorized
    ([[1.0, 0.0], [1.1, 0.0]], True)
    """

    def __init__(
        self,
        fn: Callable[..., Any],
        n_actions: int,
        vectorized: Optional[bool] = None,
        actions: Optional[Sequence[int]] = None,
        in_place_actions: Optional[Sequence[int]] = None,
    ):
        if not callable(fn):
            raise TypeError(f"dynamics function must be callable, got {type(fn).__name__}")
        n_actions = int(n_actions)
        if n_actions < 1:
            raise InvalidArgumentError(f"n_actions must be >= 1, got {n_actions}")
        self.fn = fn
        self.n_actions = n_actions
        self.vectorized = vectorized
        values = list(range(n_actions)) if actions is None else [int(a) for a in actions]
        if len(values) != n_actions:
            raise InvalidArgumentError(f"actions has {len(values)} values, expected n_actions = {n_actions}")
        self.actions = values
        self._action_array = np.asarray(values, dtype=np.int64)
        self.in_place_actions = list(in_place_actions) if in_place_actions is not None else None

    def _scalar(self, state: np.ndarray) -> np.ndarray:
        out = np.empty((self.n_actions, state.shape[0]))
        shape, fn = state.shape, self.fn
        for i, a in enumerate(self.actions):
            row = fn(state.copy(), a)  # a copy each: f may change its argument in place
            got = row.shape if isinstance(row, np.ndarray) else np.shape(row)
            if got != shape:
                raise ShapeError(f"f(state, {a}) returned shape {got}, expected {shape}")
            out[i] = row
        return out

    def _vector(self, state: np.ndarray) -> np.ndarray:
        states = np.repeat(state[None, :], self.n_actions, axis=0)
        out = np.asarray(self.fn(states, self._action_array.copy()), dtype=np.float64)
        if out.shape != (self.n_actions, state.shape[0]):
            raise ShapeError(
                f"vectorised f(states, actions) returned shape {out.shape}, expected {(self.n_actions, state.shape[0])}"
            )
        return out

    def predict(self, state: Any) -> np.ndarray:
        """Successors (A, n) of ``state`` under every action."""
        state = _as_state(state)
        if self.vectorized is None:
            try:
                vector: Optional[np.ndarray] = self._vector(state)
            except Exception:  # noqa: BLE001 - any failure means "not vectorised"
                vector = None
            try:
                scalar = self._scalar(state)
            except Exception:
                if vector is None:
                    raise
                self.vectorized = True  # only the vectorised form works
                return vector
            self.vectorized = vector is not None and bool(np.array_equal(vector, scalar, equal_nan=True))
            return scalar
        return self._vector(state) if self.vectorized else self._scalar(state)

    def __call__(self, state: Any, action: int) -> np.ndarray:
        return np.asarray(self.fn(_as_state(state).copy(), action), dtype=np.float64)

    def __repr__(self) -> str:
        return f"CallableDynamics({getattr(self.fn, '__name__', self.fn)!r}, n_actions={self.n_actions}, vectorized={self.vectorized})"


class TabularDynamics:
    """A tabular env's transition model ``P`` as set-valued dynamics.

    ``P[s][a]`` is Gymnasium's toy-text table (FrozenLake, Taxi,
    CliffWalking): a list of ``(probability, next_state, reward, done)``.
    Each action's outcomes are the support of its transition (next states
    with positive probability, duplicates merged), weighted by their
    probabilities; ``K = n_outcomes`` is the largest support, smaller ones
    are padded with weight 0.

    ``features``: what the spec sees of a discrete state: ``None`` (the state
    index as ``[s]``), a function ``f(s) -> (n,)`` or an array ``(S, n)``. It
    must tell states apart (the state is looked up from its features).
    ``state_of(env)`` gives the features of the env's current state (pass it
    as the wrapper's ``state_fn``).

    >>> import gymnasium as gym
    >>> env = gym.make("FrozenLake-v1", is_slippery=True)
    >>> model = TabularDynamics(env.unwrapped.P)
    >>> outcomes, weights = model.predict_outcomes([0.0])
    >>> outcomes.shape, model.n_outcomes
    ((4, 3, 1), 3)
    >>> sorted(outcomes[2, :, 0].tolist())   # right from 0 may slip up (stay) or down
    [0.0, 1.0, 4.0]
    >>> weights[2].round(3).tolist()
    [0.333, 0.333, 0.333]
    """

    def __init__(self, P: Any, features: Any = None, n_actions: Optional[int] = None):
        if not hasattr(P, "keys") and not isinstance(P, (list, tuple)):
            raise TypeError(f"P must be a dict (or list) s -> a -> [(prob, next_state, reward, done)], got {type(P).__name__}")
        states = sorted(P.keys()) if hasattr(P, "keys") else list(range(len(P)))
        if states != list(range(len(states))):
            raise InvalidArgumentError("P's states must be 0..S-1")
        S = len(states)
        A = int(n_actions) if n_actions is not None else len(P[0])
        if A < 1:
            raise InvalidArgumentError("P has no actions")
        if callable(features):
            table = np.array([np.asarray(features(s), dtype=np.float64).ravel() for s in range(S)])
        elif features is None:
            table = np.arange(S, dtype=np.float64)[:, None]
        else:
            table = np.asarray(features, dtype=np.float64)
            if table.ndim != 2 or table.shape[0] != S:
                raise ShapeError(f"features must have shape ({S}, n), one row per state, got {table.shape}")
        if table.ndim != 2 or not np.all(np.isfinite(table)):
            raise InvalidArgumentError("features must give every state a finite vector of the same length")
        self.features = table
        self._index = {row.tobytes(): s for s, row in enumerate(table)}
        if len(self._index) != S:
            raise InvalidArgumentError("features must tell the states apart (two states have the same features)")
        supports = []
        for s in range(S):
            row = []
            for a in range(A):
                merged: dict = {}
                for t in P[s][a]:
                    p, nxt = float(t[0]), int(t[1])
                    if not (np.isfinite(p) and p >= 0.0):
                        raise InvalidArgumentError(f"P[{s}][{a}] has probability {p}")
                    if not 0 <= nxt < S:
                        raise InvalidArgumentError(f"P[{s}][{a}] leads to state {nxt}, not in 0..{S - 1}")
                    if p > 0.0:
                        merged[nxt] = merged.get(nxt, 0.0) + p
                if not merged:
                    raise InvalidArgumentError(f"P[{s}][{a}] has no next state with positive probability")
                row.append(sorted(merged.items(), key=lambda kv: (-kv[1], kv[0])))
            supports.append(row)
        K = max(len(sup) for row in supports for sup in row)
        n = table.shape[1]
        self._outcomes = np.zeros((S, A, K, n))
        self._weights = np.zeros((S, A, K))
        for s, row in enumerate(supports):
            for a, sup in enumerate(row):
                for j, (nxt, p) in enumerate(sup):
                    self._outcomes[s, a, j] = table[nxt]
                    self._weights[s, a, j] = p
                for j in range(len(sup), K):
                    self._outcomes[s, a, j] = table[sup[0][0]]  # padding (weight 0), a valid state
        self.n_actions = A
        self.n_outcomes = K
        self.n_states = S
        self.in_place_actions = None

    def index(self, state: Any) -> int:
        """The discrete state with these features."""
        key = np.asarray(state, dtype=np.float64).ravel().tobytes()
        s = self._index.get(key)
        if s is None:
            raise InvalidArgumentError(
                f"{np.asarray(state).tolist()} are not the features of any state of this table; pass the features "
                "of a state (TabularDynamics.state_of(env) gives the env's)"
            )
        return s

    def state_of(self, env: Any) -> np.ndarray:
        """The features of ``env``'s current discrete state (``env.unwrapped.s``)."""
        return self.features[int(getattr(env, "unwrapped", env).s)]

    def predict_outcomes(self, state: Any) -> tuple:
        """Every action's possible next states (A, K, n) and their probabilities (A, K)."""
        s = self.index(state)
        return self._outcomes[s], self._weights[s]

    def predict(self, state: Any) -> np.ndarray:
        """The most probable next state of every action (A, n)."""
        return self._outcomes[self.index(state), :, 0]

    def __repr__(self) -> str:
        return f"TabularDynamics(states={self.n_states}, n_actions={self.n_actions}, n_outcomes={self.n_outcomes})"


class NoisyDynamics:
    """A model's prediction plus each of a set of perturbations: ``K`` outcomes per action.

    ``model``: anything :func:`as_dynamics` accepts (e.g. a ``sd.Unicycle``);
    ``offsets``: ``(K, n)`` additive perturbations of the predicted state
    (include a zero row to keep the nominal outcome); ``weights``: their
    probabilities ``(K,)`` (default: a set, every outcome weight 1). The
    shield scores an action by its worst outcome, so it is safe under every
    perturbation of the set (a bounded-noise model, e.g. the unicycle's
    slip). Angles are not re-wrapped.

    >>> import safedec_env as sd
    >>> table = [{"name": "ahead", "forward": 0.25}, {"name": "left", "turn": 0.5}, {"name": "stop"}]
    >>> noisy = NoisyDynamics(sd.Unicycle(actions=table), [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]])
    >>> noisy.predict_outcomes([0.0, 0.0, 0.0])[0].shape, noisy.n_outcomes
    ((3, 3, 3), 3)
    """

    def __init__(self, model: Any, offsets: Any, weights: Any = None, n_actions: Optional[int] = None):
        self.model = as_dynamics(model, n_actions)
        self.offsets = np.asarray(offsets, dtype=np.float64)
        if self.offsets.ndim != 2 or self.offsets.shape[0] < 1:
            raise ShapeError(f"offsets must have shape (K, n) with K >= 1, got {self.offsets.shape}")
        if not np.all(np.isfinite(self.offsets)):
            raise InvalidArgumentError("offsets must be finite")
        K = self.offsets.shape[0]
        w = np.ones(K) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (K,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
            raise InvalidArgumentError(f"weights must be {K} finite numbers >= 0, not all 0")
        self._weights = w
        self.n_actions = int(self.model.n_actions)
        self.n_outcomes = K
        self.in_place_actions = getattr(self.model, "in_place_actions", None)

    def predict(self, state: Any) -> np.ndarray:
        """The nominal prediction (A, n)."""
        return np.asarray(self.model.predict(state), dtype=np.float64)

    def predict_outcomes(self, state: Any) -> tuple:
        """(A, K, n) outcomes (prediction + each offset) and their weights (A, K)."""
        base = self.predict(state)
        if base.shape[1] != self.offsets.shape[1]:
            raise ShapeError(f"offsets have {self.offsets.shape[1]} components, the state {base.shape[1]}")
        return base[:, None, :] + self.offsets[None, :, :], np.broadcast_to(self._weights, (self.n_actions, self.n_outcomes))

    def __repr__(self) -> str:
        return f"NoisyDynamics({self.model!r}, n_outcomes={self.n_outcomes})"


class OutcomeCallable:
    """A function ``f(state, action) -> (K, n)`` (its K possible next states) as set-valued dynamics.

    ``f`` may also return ``(outcomes (K, n), weights (K,))``. It is called
    once per action, with the action values ``actions`` (default 0..A-1). A
    stochastic ``f`` should draw from its own generator.

    >>> import numpy as np
    >>> f = lambda s, a: np.array([s + a, s + a + 0.5])
    >>> OutcomeCallable(f, n_actions=2, n_outcomes=2).predict_outcomes([0.0])[0][:, :, 0].tolist()
    [[0.0, 0.5], [1.0, 1.5]]
    """

    def __init__(self, fn: Callable[..., Any], n_actions: int, n_outcomes: int, actions: Optional[Sequence[int]] = None,
                 in_place_actions: Optional[Sequence[int]] = None):
        if not callable(fn):
            raise TypeError(f"the outcome function must be callable, got {type(fn).__name__}")
        if int(n_actions) < 1 or int(n_outcomes) < 1:
            raise InvalidArgumentError("n_actions and n_outcomes must be >= 1")
        self.fn = fn
        self.n_actions = int(n_actions)
        self.n_outcomes = int(n_outcomes)
        self.actions = list(range(self.n_actions)) if actions is None else [int(a) for a in actions]
        if len(self.actions) != self.n_actions:
            raise InvalidArgumentError(f"actions has {len(self.actions)} values, expected {self.n_actions}")
        self.in_place_actions = list(in_place_actions) if in_place_actions is not None else None

    def predict_outcomes(self, state: Any) -> tuple:
        state = _as_state(state)
        K, n = self.n_outcomes, state.shape[0]
        out = np.empty((self.n_actions, K, n))
        w = np.ones((self.n_actions, K))
        for i, a in enumerate(self.actions):
            got = self.fn(state.copy(), a)
            if isinstance(got, tuple) and len(got) == 2:
                rows, wa = np.asarray(got[0], dtype=np.float64), np.asarray(got[1], dtype=np.float64)
                if wa.shape != (K,):
                    raise ShapeError(f"f(state, {a}) returned weights of shape {wa.shape}, expected ({K},)")
                w[i] = wa
            else:
                rows = np.asarray(got, dtype=np.float64)
            if rows.shape != (K, n):
                raise ShapeError(f"f(state, {a}) returned outcomes of shape {rows.shape}, expected ({K}, {n})")
            out[i] = rows
        return out, w

    def predict(self, state: Any) -> np.ndarray:
        """The first outcome of every action (A, n)."""
        return self.predict_outcomes(state)[0][:, 0]

    def __repr__(self) -> str:
        return f"OutcomeCallable({getattr(self.fn, '__name__', self.fn)!r}, n_actions={self.n_actions}, n_outcomes={self.n_outcomes})"


_TOY_TEXT = ("FrozenLakeEnv", "CliffWalkingEnv", "TaxiEnv")


def _toy_snapshot(u: Any) -> tuple:
    # no RNG state: simulated steps use the lookahead's own generator
    return (int(u.s), getattr(u, "lastaction", None), getattr(u, "fickle_step", None), getattr(u, "taxi_orientation", None))


def _toy_restore(u: Any, snap: tuple) -> None:
    u.s, u.lastaction = snap[0], snap[1]
    if snap[2] is not None:
        u.fickle_step = snap[2]
    if snap[3] is not None:
        u.taxi_orientation = snap[3]


class _ToyState:
    """The features of a toy-text env's discrete state (picklable)."""

    def __init__(self, table: np.ndarray):
        self.table = table

    def __call__(self, u: Any) -> np.ndarray:
        return self.table[int(u.s)]


def toy_text(env: Any, features: Any = None, **kwargs: Any) -> SimulationLookahead:
    """Lookahead by simulation for Gymnasium's FrozenLake, CliffWalking and Taxi.

    The state the spec sees is ``features`` of ``unwrapped.s`` (as in
    :class:`TabularDynamics`: None = ``[s]``, a function of ``s`` or an
    array ``(S, n)``). Pass ``outcomes=K`` to sample K next states per action
    (with the lookahead's own generator) instead of one.

    >>> import gymnasium as gym
    >>> env = gym.make("FrozenLake-v1", is_slippery=True); _ = env.reset(seed=0)
    >>> toy_text(env, outcomes=4).predict_outcomes([0.0]).shape
    (4, 4, 1)
    """
    u = getattr(env, "unwrapped", env)
    if type(u).__name__ not in _TOY_TEXT:
        raise TypeError(f"toy_text supports {', '.join(_TOY_TEXT)}, got {type(u).__name__}")
    table = TabularDynamics(u.P, features).features
    return SimulationLookahead(u, snapshot=_toy_snapshot, restore=_toy_restore, state=_ToyState(table), **kwargs)


def _is_env(obj: Any) -> bool:
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover
        return False
    return isinstance(obj, gym.Env)


def as_dynamics(
    obj: Any,
    n_actions: Optional[int] = None,
    *,
    vectorized: Optional[bool] = None,
    actions: Optional[Sequence[int]] = None,
) -> Any:
    """Normalise ``obj`` into a dynamics model (``.predict(state) -> (A, n)``, ``.n_actions``).

    Accepts a :class:`~safedec_env.Unicycle` (returned as is), an object with
    ``predict`` (and ``n_actions``, or pass ``n_actions``), a callable
    ``f(state, action) -> next_state`` (``n_actions`` required; see
    :class:`CallableDynamics` for ``vectorized`` and ``actions``), or a
    Gymnasium env for exact lookahead by simulation (one implementing
    :data:`SIMULATION_PROTOCOL`, or a classic-control env). If ``n_actions``
    is given it is checked against the model's.

    >>> as_dynamics(42)
    Traceback (most recent call last):
    ...
    TypeError: cannot use int as dynamics: pass a safedec_env.Unicycle, an object with predict(state) -> (A, n) and n_actions, a callable f(state, action) -> next_state (with n_actions=), or an env that can be simulated (safedec_snapshot/safedec_restore/safedec_state, or a classic-control env)
    """
    model: Any
    if isinstance(obj, (Unicycle, CallableDynamics, SimulationLookahead, PredictDynamics, TabularDynamics, NoisyDynamics, OutcomeCallable)):
        model = obj
    elif _is_env(obj):
        u = obj.unwrapped
        if all(callable(getattr(u, name, None)) for name in SIMULATION_PROTOCOL):
            model = SimulationLookahead(u)
        elif type(u).__name__ in simulators.CLASSIC:
            model = simulators.classic_control(u)
        else:
            model = SimulationLookahead(u)  # raises the TypeError that names what is missing
    elif callable(getattr(obj, "predict", None)):
        if hasattr(obj, "n_actions"):
            model = obj
        elif n_actions is not None:
            model = PredictDynamics(obj, n_actions)
        else:
            raise TypeError(f"{type(obj).__name__} has predict() but no n_actions; pass n_actions=")
    elif callable(obj):
        if n_actions is None:
            raise TypeError("a dynamics function f(state, action) needs n_actions= (the wrapper passes the action space's n)")
        return CallableDynamics(obj, n_actions, vectorized=vectorized, actions=actions)
    else:
        raise TypeError(
            f"cannot use {type(obj).__name__} as dynamics: pass a safedec_env.Unicycle, an object with "
            "predict(state) -> (A, n) and n_actions, a callable f(state, action) -> next_state (with n_actions=), "
            "or an env that can be simulated (safedec_snapshot/safedec_restore/safedec_state, or a classic-control env)"
        )
    if n_actions is not None and int(model.n_actions) != int(n_actions):
        raise InvalidArgumentError(
            f"the dynamics model has {model.n_actions} actions but {n_actions} are expected (the env's action space); "
            "pass a table with one entry per action"
        )
    return model
