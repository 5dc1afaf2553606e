"""Exact lookahead by simulation (:class:`SimulationLookahead`): predict each action's next state by stepping
the env itself from a snapshot and restoring it, and check that restoring leaves the env exactly as it was.

The check (``verify=``, on the first steps of every episode by default, and :meth:`SimulationLookahead.check_restore`
on request) compares what the env is before a lookahead with what it is after the restore: the state the
spec reads, the observation (when the env can produce it without stepping: MiniGrid's ``gen_obs``,
highway-env's observation type, or ``observe=``), the env's own generator and a fingerprint of every object
the env holds (its grid and obstacles, its road and vehicles, ...). A snapshot that misses part of the
dynamic state (a pose-only MiniGrid snapshot on Dynamic-Obstacles: the lookahead's simulated steps move the
real obstacles) raises :class:`IncompleteSnapshotError` naming what changed, instead of silently changing
the episode.
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Optional, Sequence

import numpy as np

from safedec_env._core import InvalidArgumentError, ShapeError, Unicycle
from safedec_env.restore_check import differences, probe, probe_of_quick, quick_probe

__all__ = ["SimulationLookahead", "IncompleteSnapshotError", "SIMULATION_PROTOCOL"]

#: The methods an env's ``unwrapped`` must have for exact lookahead by simulation.
SIMULATION_PROTOCOL = ("safedec_snapshot", "safedec_restore", "safedec_state")


def _as_state(state: Any) -> np.ndarray:
    arr = np.asarray(state, dtype=np.float64)
    if arr.ndim != 1:
        raise ShapeError(f"state must have shape (n,), got {arr.shape}")
    return arr


class IncompleteSnapshotError(InvalidArgumentError):
    """Restoring a lookahead's snapshot did not leave the env as it was: the snapshot misses part of its state."""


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

    **Restoring is checked.** That looking ahead leaves the episode as it
    would be holds only if the snapshot holds all of the env's dynamic state.
    On the first ``verify`` steps of each episode (``begin_episode``, called
    by the wrapper at reset, starts one; ``verify=True``: every step,
    ``0``: never) and whenever :meth:`check_restore` is called, the
    lookahead compares the env before it with the env after its restore: the
    state ``state(u)`` reads, the observation (``observe(u)``, a function of
    the unwrapped env giving its observation without stepping; the MiniGrid
    and highway-env lookaheads pass one), the env's own generator and a
    fingerprint of every object the env holds
    (``safedec_env.restore_check``). A difference raises
    :class:`IncompleteSnapshotError` naming what changed.

    >>> import gymnasium as gym
    >>> from safedec_env.dynamics import classic_control
    >>> from safedec_env.simulators import classic_control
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
        verify: Any = 3,
        observe: Optional[Callable[[Any], Any]] = None,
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
        if not (isinstance(verify, (bool, int, np.integer)) and int(verify) >= 0):
            raise InvalidArgumentError(
                f"verify must be a number of steps >= 0 (each episode's first steps on which restoring is checked), "
                f"True (every step) or False, got {verify!r}"
            )
        #: steps of each episode on which restoring is checked (None: every step)
        self.verify: Optional[int] = None if verify is True else int(verify)
        self._observe = observe
        self._quick = True
        self._episode_steps = 0
        self._force_check = False

    def begin_episode(self) -> None:
        """A new episode starts: restoring is checked again on its first ``verify`` steps."""
        self._episode_steps = 0

    def _checking(self) -> bool:
        return self._force_check or self.verify is None or self._episode_steps < self.verify

    def check_restore(self) -> None:
        """Simulate every action from the env's current state, restore it, and raise
        :class:`IncompleteSnapshotError` if the env is not exactly as it was."""
        self._force_check = True
        try:
            self.successors()
        finally:
            self._force_check = False

    def _probe(self) -> tuple:
        # the quick probe (one pickling pass) where the env pickles so, else the walk itself
        if self._quick:
            try:
                return ("quick", quick_probe(self.env, self._state, self._observe))
            except Exception:  # noqa: BLE001 - anything unpicklable: the walk reads it instead, from now on
                self._quick = False
        return ("walk", probe(self.env, self._state, self._observe))

    def _check(self, before: Optional[tuple]) -> None:
        if before is None:
            return
        kind, seen = before
        now = self._probe()
        if kind == now[0] == "quick":
            if now[1] == seen:
                return
            # the bytes differ: the probes say where (or that only how the bytes spell it changed)
            changed = differences(probe_of_quick(seen), probe_of_quick(now[1]))
        else:
            then = probe_of_quick(seen) if kind == "quick" else seen
            changed = differences(then, now[1] if now[0] == "walk" else probe_of_quick(now[1]))
        if changed:
            raise IncompleteSnapshotError(
                f"restoring the lookahead's snapshot did not leave {type(self.env).__name__} as it was, so looking "
                f"ahead changed the real episode: {'; '.join(changed)}. The snapshot misses part of the env's "
                "dynamic state: copy it in snapshot= and put it back in restore= (for MiniGrid envs use "
                "safedec_env.dynamics.minigrid(env), for highway-env dynamics.highway(env, state), which copy all "
                "of it), or implement safedec_snapshot()/safedec_restore() to cover it"
            )

    def current_state(self) -> np.ndarray:
        """The env's state now (what ``state`` / ``safedec_state`` returns)."""
        return np.array(self._state(self.env), dtype=np.float64)

    def sync(self) -> None:
        """Take the env's current state as the root of the next search."""
        self._root_snap = self._snapshot(self.env)
        self._root_key = self.current_state().tobytes()
        self._nodes = {self._root_key: self._root_snap}
        self._pending = {}
        self._episode_steps += 1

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
        before = self._probe() if self._checking() else None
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
        self._episode_steps += 1
        self._check(before)
        if out.ndim != 2:
            raise ShapeError(f"the simulated states do not share one shape (n,): {[np.shape(r) for r in rows]}")
        return out

    def _back_to_root(self, saved: tuple) -> None:
        """The end of every prediction: the env back at the root, its generator and rendering back."""
        if self._root_snap is not None:
            self._restore(self.env, self._root_snap)
        self._leave_simulation(saved)

    def _simulated(self, snap: Any, action: int, shape: tuple) -> Any:
        """The state after ``action`` from ``snap`` (the env is left there), checked to have ``shape``."""
        self._restore(self.env, snap)
        self._step_fn(self.env, action)
        nxt = self._state(self.env)
        if np.shape(nxt) != shape:
            raise ShapeError(f"the simulated state has shape {np.shape(nxt)}, expected {shape}")
        return nxt

    def predict(self, state: Any) -> np.ndarray:
        """True successors (A, n) of ``state``, simulated; the env is left as it was."""
        state = _as_state(state)
        u = self.env
        key = state.tobytes()
        before = self._probe() if self._checking() and self._root_snap is not None else None
        saved = self._enter_simulation()
        try:
            snap = self._node_snapshot(key, state)
            out = np.empty((self.n_actions, state.shape[0]))
            nodes, pending = self._nodes, self._pending
            for i, a in enumerate(self._actions):
                out[i] = self._simulated(snap, a, state.shape)
                child = out[i].tobytes()
                if child not in nodes:
                    pending[child] = (key, a)
            self.sim_steps += len(self._actions)
        finally:
            self._back_to_root(saved)
        self._check(before)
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
        before = self._probe() if self._checking() and self._root_snap is not None else None
        saved = self._enter_simulation()
        k = self.n_outcomes
        try:
            snap = self._node_snapshot(key, state)
            out = np.empty((self.n_actions, k, state.shape[0]))
            nodes = self._nodes
            for i, a in enumerate(self._actions):
                for j in range(k):
                    out[i, j] = self._simulated(snap, a, state.shape)
                    child = out[i, j].tobytes()
                    if child not in nodes:
                        nodes[child] = self._snapshot(u)
            self.sim_steps += self.n_actions * k
        finally:
            self._back_to_root(saved)
        self._check(before)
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
