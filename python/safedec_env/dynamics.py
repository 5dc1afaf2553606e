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
  ``step`` gives bit-identical results.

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
>>> unicycle = sd.Unicycle()
>>> as_dynamics(unicycle) is unicycle
True
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Optional, Protocol, Sequence, runtime_checkable

import numpy as np

from safedec_env._core import InvalidArgumentError, ShapeError, Unicycle

__all__ = [
    "Dynamics",
    "CallableDynamics",
    "PredictDynamics",
    "SimulationLookahead",
    "TabularDynamics",
    "NoisyDynamics",
    "OutcomeCallable",
    "classic_control",
    "toy_text",
    "highway",
    "as_dynamics",
    "SIMULATION_PROTOCOL",
]

#: The methods an env's ``unwrapped`` must have for exact lookahead by simulation.
SIMULATION_PROTOCOL = ("safedec_snapshot", "safedec_restore", "safedec_state")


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


def _as_state(state: Any) -> np.ndarray:
    arr = np.asarray(state, dtype=np.float64)
    if arr.ndim != 1:
        raise ShapeError(f"state must have shape (n,), got {arr.shape}")
    return arr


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


class SimulationLookahead:
    """Exact lookahead: predict by stepping a copy-able simulator and restoring it.

    ``env``: the env to simulate (its ``unwrapped`` is stepped). By default it
    must implement :data:`SIMULATION_PROTOCOL`; otherwise give ``snapshot(u)``,
    ``restore(u, snap)`` and ``state(u)`` (functions of the unwrapped env),
    as :func:`classic_control` does; ``step(u, action)`` replaces
    ``u.step(action)`` for the simulated steps. ``set_state(u, state)`` (optional) lets
    ``predict`` start from any state, not only the env's current one and the
    states it predicted itself.

    ``predict(state)`` accepts the env's current state (taken as the new root
    of the search; the wrapper calls :meth:`sync` each step to make that
    explicit) and any state an earlier ``predict`` returned since the last
    root, so the core's multi-step ``lookahead`` searches the true dynamics.
    Predicted nodes are re-simulated from their parent's snapshot when
    expanded (snapshots are taken lazily), and the env is always restored to
    the root before ``predict`` returns.

    **Randomness.** Simulated steps never read or advance the env's own
    generator (``np_random``): while simulating, the env draws from the
    lookahead's generator (seeded with ``seed``) instead, and its own is put
    back after. So the lookahead cannot see the env's next random draw (a
    clairvoyant lookahead no real agent has), and looking ahead does not
    change the episode. For a stochastic env the prediction is therefore one
    sampled outcome per action; do not put the env's RNG state in a
    ``snapshot`` (that would replay the env's own next draw). With
    ``outcomes=K`` the lookahead is set-valued: :meth:`predict_outcomes`
    simulates every action ``K`` times, each with fresh draws from the
    lookahead's generator, and the shield scores the worst case over them
    (``tests/test_chance.py`` checks that the predictions depend on the
    lookahead's seed only, never on the env's generator, and that looking
    ahead leaves the episode unchanged). ``clairvoyant=True`` is the explicit
    opt-in to the opposite: simulated steps draw from a copy of the env's
    generator (saved in every snapshot), so they replay what the env will
    draw next: an oracle for stochastic transitions, which no real agent has;
    the env's own generator is still never advanced.

    >>> import gymnasium as gym
    >>> env = gym.make("CartPole-v1")
    >>> _ = env.reset(seed=0)
    >>> model = classic_control(env)
    >>> before = env.unwrapped.state.copy()
    >>> nxt = model.predict(before)
    >>> nxt.shape, bool((env.unwrapped.state == before).all())
    ((2, 4), True)
    >>> bool(nxt[1, 1] > nxt[0, 1])  # action 1 pushes the cart right
    True
    """

    def __init__(
        self,
        env: Any,
        *,
        snapshot: Optional[Callable[[Any], Any]] = None,
        restore: Optional[Callable[[Any, Any], None]] = None,
        state: Optional[Callable[[Any], Any]] = None,
        set_state: Optional[Callable[[Any, Any], None]] = None,
        step: Optional[Callable[[Any, Any], Any]] = None,
        n_actions: Optional[int] = None,
        in_place_actions: Optional[Sequence[int]] = None,
        quiet_render: bool = True,
        seed: Optional[int] = 0,
        outcomes: int = 1,
        clairvoyant: bool = False,
    ):
        u = getattr(env, "unwrapped", env)
        if int(outcomes) < 1:
            raise InvalidArgumentError(f"outcomes must be >= 1 (simulated next states per action), got {outcomes}")
        #: simulated outcomes per action of predict_outcomes (K)
        self.n_outcomes = int(outcomes)
        missing = [name for name, given in zip(SIMULATION_PROTOCOL, (snapshot, restore, state)) if given is None and not callable(getattr(u, name, None))]
        if missing:
            raise TypeError(
                f"{type(u).__name__} cannot be simulated: it lacks {', '.join(missing)}(); implement the protocol "
                f"{SIMULATION_PROTOCOL} on the env, use classic_control(env) for CartPole/Acrobot/MountainCar, "
                "or pass snapshot=, restore= and state= functions"
            )
        self.env = u
        # module-level defaults (not lambdas) so the object pickles
        self._snapshot = snapshot if snapshot is not None else _protocol_snapshot
        self._restore = restore if restore is not None else _protocol_restore
        self._state = state if state is not None else _protocol_state
        #: simulate with a copy of the env's own generator (replaying its next draws) instead of the lookahead's
        self.clairvoyant = bool(clairvoyant)
        if self.clairvoyant:  # each snapshot carries the generator's state, so every branch replays the same draws
            self._snapshot, self._restore = _GeneratorSnapshot(self._snapshot), _GeneratorRestore(self._restore)
        self._set_state = set_state
        self._step_fn = step if step is not None else _plain_step
        space = getattr(u, "action_space", None)
        if n_actions is None:
            if space is None or not hasattr(space, "n"):
                raise TypeError("SimulationLookahead needs a Discrete action space or n_actions=")
            n_actions = int(space.n)
        self.n_actions = int(n_actions)
        start = int(getattr(space, "start", 0)) if space is not None else 0
        self._actions = [start + i for i in range(self.n_actions)]
        if in_place_actions is None:
            table = getattr(u, "action_table", None)
            if table is not None:
                in_place_actions = Unicycle(actions=list(table)).in_place_actions
        self.in_place_actions = list(in_place_actions) if in_place_actions is not None else None
        self.quiet_render = quiet_render
        self.rng = np.random.default_rng(seed)
        self._root_key: Optional[bytes] = None
        self._root_snap: Any = None
        # key -> snapshot of the nodes simulated since the last sync
        self._nodes: dict = {}
        # key -> (parent key, action) of predicted nodes not simulated from yet
        self._pending: dict = {}
        self.sim_steps = 0

    def current_state(self) -> np.ndarray:
        """The env's state now (what ``state`` / ``safedec_state`` returns)."""
        return np.array(self._state(self.env), dtype=np.float64)

    def sync(self) -> None:
        """Take the env's current state as the root of the next search."""
        self._root_snap = self._snapshot(self.env)
        self._root_key = self.current_state().tobytes()
        self._nodes = {self._root_key: self._root_snap}
        self._pending = {}

    def _node_snapshot(self, key: bytes, state: np.ndarray) -> Any:
        node = self._nodes.get(key)
        if node is None and key in self._pending:
            parent, action = self._pending.pop(key)
            self._restore(self.env, self._nodes[parent])
            self._step_fn(self.env, action)
            self.sim_steps += 1
            node = self._nodes[key] = self._snapshot(self.env)
        if node is None:
            current = self.current_state()
            if current.shape == state.shape and np.array_equal(current, state):
                self.sync()
                return self._root_snap
            if self._set_state is not None:
                if self._root_snap is None:
                    self.sync()
                self._set_state(self.env, state)
                snap = self._snapshot(self.env)
                self._restore(self.env, self._root_snap)
                self._nodes[key] = snap
                return snap
            raise InvalidArgumentError(
                "SimulationLookahead.predict: the state is neither the env's current state nor one it predicted "
                "since the last sync(); pass set_state= to simulate from arbitrary states"
            )
        return node

    def _enter_simulation(self) -> tuple:
        """Swap the env's own generator for the lookahead's (see the class docs) and mute
        human rendering; returns what ``_leave_simulation`` puts back."""
        u = self.env
        own_rng = getattr(u, "_np_random", None)
        human = self.quiet_render and getattr(u, "render_mode", None) == "human"
        if human:
            u.render_mode = None
        if own_rng is not None:
            u._np_random = copy.deepcopy(own_rng) if self.clairvoyant else self.rng
        return own_rng, human

    def _leave_simulation(self, saved: tuple) -> None:
        own_rng, human = saved
        if own_rng is not None:
            self.env._np_random = own_rng
        if human:
            self.env.render_mode = "human"

    def successors(self) -> np.ndarray:
        """True successors (A, n) of the env's current state: ``predict(current_state())``
        for one step of lookahead, without the search tree's bookkeeping (what the
        wrapper calls each step at horizon 1)."""
        u = self.env
        root = self._snapshot(u)
        saved = self._enter_simulation()
        try:
            restore, step, read = self._restore, self._step_fn, self._state
            rows = []
            for i, a in enumerate(self._actions):
                if i:
                    restore(u, root)
                step(u, a)
                rows.append(read(u))
            self.sim_steps += len(rows)
            out = np.array(rows, dtype=np.float64)
        finally:
            restore(u, root)
            self._leave_simulation(saved)
        if out.ndim != 2:
            raise ShapeError(f"the simulated states do not share one shape (n,): {[np.shape(r) for r in rows]}")
        return out

    def predict(self, state: Any) -> np.ndarray:
        """True successors (A, n) of ``state``, simulated; the env is left as it was."""
        state = _as_state(state)
        u = self.env
        key = state.tobytes()
        saved = self._enter_simulation()
        try:
            snap = self._node_snapshot(key, state)
            out = np.empty((self.n_actions, state.shape[0]))
            nodes, pending, restore, step, read = self._nodes, self._pending, self._restore, self._step_fn, self._state
            for i, a in enumerate(self._actions):
                restore(u, snap)
                step(u, a)
                nxt = read(u)
                if np.shape(nxt) != state.shape:
                    raise ShapeError(f"the simulated state has shape {np.shape(nxt)}, expected {state.shape}")
                out[i] = nxt
                child = out[i].tobytes()
                if child not in nodes:
                    pending[child] = (key, a)
            self.sim_steps += len(self._actions)
        finally:
            if self._root_snap is not None:
                self._restore(u, self._root_snap)
            self._leave_simulation(saved)
        return out

    def predict_outcomes(self, state: Any) -> np.ndarray:
        """``n_outcomes`` simulated successors of ``state`` per action, (A, K, n).

        Every simulated step draws fresh randomness from the lookahead's own
        generator (never the env's), so the K outcomes are samples of the
        transition, not a replay of what the env will do. Each outcome is
        snapshotted when simulated (re-simulating it would draw another
        outcome), so the core's multi-step search continues from it exactly.
        """
        state = _as_state(state)
        u = self.env
        key = state.tobytes()
        saved = self._enter_simulation()
        k = self.n_outcomes
        try:
            snap = self._node_snapshot(key, state)
            out = np.empty((self.n_actions, k, state.shape[0]))
            nodes, restore, step, read = self._nodes, self._restore, self._step_fn, self._state
            for i, a in enumerate(self._actions):
                for j in range(k):
                    restore(u, snap)
                    step(u, a)
                    nxt = read(u)
                    if np.shape(nxt) != state.shape:
                        raise ShapeError(f"the simulated state has shape {np.shape(nxt)}, expected {state.shape}")
                    out[i, j] = nxt
                    child = out[i, j].tobytes()
                    if child not in nodes:
                        nodes[child] = self._snapshot(u)
            self.sim_steps += self.n_actions * k
        finally:
            if self._root_snap is not None:
                self._restore(u, self._root_snap)
            self._leave_simulation(saved)
        return out

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        d["_nodes"], d["_pending"], d["_root_snap"], d["_root_key"] = {}, {}, None, None
        return d

    def __repr__(self) -> str:
        extra = f", outcomes={self.n_outcomes}" if self.n_outcomes > 1 else ""
        return f"SimulationLookahead({type(self.env).__name__}, n_actions={self.n_actions}{extra})"


class _GeneratorSnapshot:
    """A snapshot plus a copy of the env's generator (``SimulationLookahead(clairvoyant=True)``)."""

    def __init__(self, inner: Callable[[Any], Any]):
        self.inner = inner

    def __call__(self, u: Any) -> tuple:
        return self.inner(u), copy.deepcopy(getattr(u, "_np_random", None))


class _GeneratorRestore:
    """Restores a ``_GeneratorSnapshot``: the state, and the generator copy the next simulated step replays."""

    def __init__(self, inner: Callable[[Any, Any], None]):
        self.inner = inner

    def __call__(self, u: Any, snap: tuple) -> None:
        state, generator = snap
        self.inner(u, state)
        if generator is not None:
            u._np_random = copy.deepcopy(generator)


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

    ``model``: anything :func:`as_dynamics` accepts (e.g. ``sd.Unicycle()``);
    ``offsets``: ``(K, n)`` additive perturbations of the predicted state
    (include a zero row to keep the nominal outcome); ``weights``: their
    probabilities ``(K,)`` (default: a set, every outcome weight 1). The
    shield scores an action by its worst outcome, so it is safe under every
    perturbation of the set (a bounded-noise model, e.g. the unicycle's
    slip). Angles are not re-wrapped.

    >>> import safedec_env as sd
    >>> noisy = NoisyDynamics(sd.Unicycle(), [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]])
    >>> noisy.predict_outcomes([0.0, 0.0, 0.0])[0].shape, noisy.n_outcomes
    ((5, 3, 3), 3)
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


def _protocol_snapshot(env: Any) -> Any:
    return env.safedec_snapshot()


def _protocol_restore(env: Any, snap: Any) -> None:
    env.safedec_restore(snap)


def _protocol_state(env: Any) -> Any:
    return env.safedec_state()


def _plain_step(env: Any, action: Any) -> Any:
    return env.step(action)


_CLASSIC = ("CartPoleEnv", "AcrobotEnv", "MountainCarEnv")


def _classic_snapshot(u: Any) -> tuple:
    # no RNG state: simulated steps draw from the lookahead's own generator
    return (np.array(u.state, dtype=np.float64), getattr(u, "steps_beyond_terminated", None))


def _classic_restore(u: Any, snap: tuple) -> None:
    state, beyond = snap
    u.state = state.copy()
    if beyond is not None or hasattr(u, "steps_beyond_terminated"):
        u.steps_beyond_terminated = beyond


def _classic_state(u: Any) -> np.ndarray:
    if getattr(u, "state", None) is None:
        raise gym_reset_needed(f"{type(u).__name__} has no state yet: call env.reset() before stepping or predicting")
    return np.asarray(u.state, dtype=np.float64)


def gym_reset_needed(message: str) -> Exception:
    """Gymnasium's ``ResetNeeded`` (a plain RuntimeError without gymnasium)."""
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover
        return RuntimeError(message)
    return gym.error.ResetNeeded(message)


def _classic_set_state(u: Any, state: Any) -> None:
    u.state = np.array(state, dtype=np.float64)
    if hasattr(u, "steps_beyond_terminated"):
        u.steps_beyond_terminated = None


class _CheckedActions:
    """Stands in for a classic-control env's action space during a simulated step.

    The simulated actions are the space's own values (``SimulationLookahead``
    enumerates them), so the env's ``assert self.action_space.contains(action)``
    need not check them again: Gymnasium 1.4's ``Discrete.contains`` costs
    about 1.8 us, a third of CartPole's step. Everything else is the space's.
    """

    __slots__ = ("space",)

    def __init__(self, space: Any):
        self.space = space

    def contains(self, x: Any) -> bool:
        return True

    def __getattr__(self, name: str) -> Any:
        return getattr(self.space, name)


def _classic_step(u: Any, action: Any) -> None:
    # simulated nodes may be past termination; the physics continues, so do not warn
    if getattr(u, "steps_beyond_terminated", None) is not None:
        u.steps_beyond_terminated = None
    space = u.action_space
    u.action_space = _CheckedActions(space)
    try:
        u.step(action)
    finally:
        u.action_space = space


def classic_control(env: Any, **kwargs: Any) -> SimulationLookahead:
    """Exact lookahead for Gymnasium's CartPole-v1, Acrobot-v1 and MountainCar-v0.

    Their whole dynamic state is ``env.unwrapped.state`` (plus CartPole's
    ``steps_beyond_terminated``), so the snapshot is a copy of those (the env
    RNG is not saved: simulated steps use the lookahead's own generator) and the spec's state is ``unwrapped.state``
    (CartPole: x, x_dot, theta, theta_dot; Acrobot: theta1, theta2, dtheta1,
    dtheta2; MountainCar: position, velocity). Any state can be simulated
    (``set_state`` writes ``unwrapped.state``). Render calls in ``"human"``
    mode are suppressed while simulating.

    >>> import gymnasium as gym
    >>> env = gym.make("MountainCar-v0"); _ = env.reset(seed=1)
    >>> classic_control(env).predict(env.unwrapped.state).shape
    (3, 2)
    """
    u = getattr(env, "unwrapped", env)
    # the state is read at each step, not now: the env may not have been reset yet
    if type(u).__name__ not in _CLASSIC:
        raise TypeError(
            f"classic_control supports {', '.join(_CLASSIC)}, got {type(u).__name__}; "
            "use SimulationLookahead(env, snapshot=, restore=, state=) for other envs"
        )
    model = SimulationLookahead(
        u, snapshot=_classic_snapshot, restore=_classic_restore, state=_classic_state, set_state=_classic_set_state,
        step=_classic_step, **kwargs
    )
    # checked once here: the simulated steps skip the env's own check (_CheckedActions)
    outside = [a for a in model._actions if not u.action_space.contains(a)]
    if outside:
        raise InvalidArgumentError(f"actions {outside} are not in {type(u).__name__}'s action space {u.action_space}")
    return model


class _EnvGenerator:
    """Stands in for the env's generator in highway-env's road copies (``road.np_random``).

    A road built by ``reset`` holds the env's own generator, so its draws and
    the env's interleave on one stream. A deep copy would copy that generator
    (the copy then replays the env's next draws: a clairvoyant lookahead) and
    leave the real road, once restored, on a stream of its own (the episode
    changes). Every draw through this object goes to ``u.np_random`` as it is
    at the time of the draw: the env's own generator in the real episode, the
    lookahead's while :class:`SimulationLookahead` simulates (its one
    generator swap covers the road too)."""

    def __init__(self, unwrapped: Any):
        self.unwrapped = unwrapped

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "unwrapped":  # unpickling asks before __dict__ exists
            raise AttributeError(name)
        return getattr(self.unwrapped.np_random, name)

    def __deepcopy__(self, memo: Any) -> "_EnvGenerator":
        return self


class _RoadSnapshot:
    """highway-env's dynamic state: the road (every vehicle) and the controlled vehicles, copied, plus the clock;
    the road's generator is never copied (``_EnvGenerator``)."""

    def __init__(self, unwrapped: Any):
        self.generator = _EnvGenerator(unwrapped)

    def __call__(self, u: Any) -> tuple:
        # the live road draws through the stand-in too (the same numbers as before: it forwards to the env's
        # generator), so a step simulated on it before any restore cannot draw from the env's own generator
        if u.road.np_random is not self.generator:
            u.road.np_random = self.generator
        return copy.deepcopy((u.road, u.controlled_vehicles)), u.time, u.steps


def _road_restore(u: Any, snap: tuple) -> None:
    road, u.time, u.steps = snap
    u.road, u.controlled_vehicles = copy.deepcopy(road)


def highway(env: Any, state: Callable[[Any], Any], *, clairvoyant: bool = False, **kwargs: Any) -> SimulationLookahead:
    """Exact lookahead for highway-env (``highway-v0``, ``highway-fast-v0``, ``intersection-v0``, ...).

    A snapshot is a deep copy of the road (every vehicle) and the controlled
    vehicles, with the env's clock; ``state(u)`` is the state the spec sees
    (a function of the unwrapped env, e.g. the headway to the car ahead).

    **Randomness.** By default the lookahead is not clairvoyant: as for every
    :class:`SimulationLookahead`, simulated steps draw fresh numbers from the
    lookahead's own generator (``seed=``), never the env's, for the env's
    draws (``intersection-v0``'s spawns) and the road's (vehicle behaviours,
    route choices): the road's copies hold no copy of the generator
    (``_EnvGenerator``). So the lookahead cannot foresee a car that will
    appear, looking ahead leaves the episode exactly as it would be without
    it, and a prediction is one sampled outcome per action (``outcomes=K``:
    K of them, the worst case scored). On ``highway-fast-v0`` nothing in a
    step is random, so the prediction is exact either way.
    ``clairvoyant=True`` (``SimulationLookahead``'s opt-in) simulates with a
    copy of the env's generator instead: simulated steps replay the env's own
    next draws, so the prediction of the action taken is what will happen (an
    oracle no real agent has; the episode is still unchanged).

    >>> import gymnasium as gym, highway_env
    >>> env = gym.make("highway-fast-v0"); _ = env.reset(seed=0)
    >>> model = highway(env, lambda u: [u.vehicle.speed])
    >>> model.successors().shape
    (5, 1)
    """
    u = getattr(env, "unwrapped", env)
    if not hasattr(u, "road") or not hasattr(u, "controlled_vehicles"):
        raise TypeError(
            f"highway() simulates highway-env envs (an unwrapped env with road and controlled_vehicles), got "
            f"{type(u).__name__}; use SimulationLookahead(env, snapshot=, restore=, state=) for other envs"
        )
    if not callable(state):
        raise TypeError(f"state must be a function of the unwrapped env returning the spec's variables, got {type(state).__name__}")
    return SimulationLookahead(u, snapshot=_RoadSnapshot(u), restore=_road_restore, state=state, clairvoyant=clairvoyant, **kwargs)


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
        elif type(u).__name__ in _CLASSIC:
            model = classic_control(u)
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
