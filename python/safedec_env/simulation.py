"""Exact lookahead by simulation: :class:`SimulationLookahead` steps a copy-able simulator and restores it.

An env can be simulated if its ``unwrapped`` implements :data:`SIMULATION_PROTOCOL` (``safedec_state``,
``safedec_snapshot``, ``safedec_restore``; see :mod:`safedec_env.dynamics`), or if you give the
get/set functions yourself; :func:`classic_control` (CartPole, Acrobot, MountainCar) and :func:`highway`
(highway-env) give them for Gymnasium's own envs. :func:`safedec_env.dynamics.as_dynamics` builds one
from an env.
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Optional, Sequence

import numpy as np

from safedec_env._core import InvalidArgumentError, ShapeError, Unicycle

__all__ = ["SimulationLookahead", "classic_control", "highway", "SIMULATION_PROTOCOL"]

#: The methods an env's ``unwrapped`` must have for exact lookahead by simulation.
SIMULATION_PROTOCOL = ("safedec_snapshot", "safedec_restore", "safedec_state")


def _as_state(state: Any) -> np.ndarray:
    arr = np.asarray(state, dtype=np.float64)
    if arr.ndim != 1:
        raise ShapeError(f"state must have shape (n,), got {arr.shape}")
    return arr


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
