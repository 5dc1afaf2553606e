"""Timing of the hot paths against the budgets of the design (``safedec bench``).

Two measurements, each reported against its budget:

* ``Monitor.peek`` of 6 candidates and ``Monitor.push`` on the paper's four
  specs over 8 regions (boxes, circles, polygons), after prefixes of several
  lengths: under 5 µs a peek through Python, and flat in the prefix length
  (the longest within 1.3x of the shortest); and ``Monitor.peek_bounds``
  (both bounds of the satisfaction interval) timed alternately with the
  peek on the same monitor: at most 2x the peek.
* ``SafeDecWrapper``'s own time per ``SafeNav-v0`` step in each mode, as a
  fraction of the time spent inside the wrapped env's step in the very same
  steps (a timer wrapper sits under it): under 10 %.

The repository's ``benchmarks/`` scripts build on this module for their
side-by-side comparisons (rtamt, other environments).

Example (a quick monitor-only run):

>>> from safedec_env import bench
>>> rows = bench.monitor_rows(lengths=(50, 100), target_s=0.01)
>>> sorted({r["spec"] for r in rows})
['avoid', 'geofence', 'no_return', 'ordered']
>>> all(r["peek_s"] > 0 for r in rows)
True
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any, Callable, Dict, List, Sequence, Tuple

import gymnasium as gym
import numpy as np

from safedec_env._core import InvalidArgumentError, Spec, named_spec
from safedec_env.learned import flat_observation, read_state

#: Design budgets (docs/design/semantics.md, "Budgets").
PEEK_BUDGET_S = 5e-6
FLAT_BUDGET = 1.3
WRAPPER_BUDGET = 0.10
#: peek_bounds (both bounds) against peek on the same monitor (docs/design/intervals.md).
BOUNDS_BUDGET = 2.0

N_CANDIDATES = 6
VARIABLES = ("x", "y", "theta")

#: 8 regions in a 10 m x 10 m arena.
REGIONS: Dict[str, Dict[str, Any]] = {
    "R0": {"type": "box", "min": [0.0, 0.0], "max": [1.5, 1.5]},
    "R1": {"type": "circle", "center": [8.0, 8.0], "radius": 0.8},
    "R2": {"type": "box", "min": [4.0, 6.0], "max": [5.0, 7.5]},
    "R3": {"type": "circle", "center": [2.5, 7.0], "radius": 0.6},
    "R4": {"type": "polygon", "vertices": [[6.0, 1.0], [7.5, 1.2], [7.0, 2.5], [5.8, 2.2]]},
    "R5": {"type": "box", "min": [3.0, 3.0], "max": [3.8, 4.2]},
    "R6": {"type": "circle", "center": [8.5, 4.5], "radius": 0.7},
    "R7": {"type": "polygon", "vertices": [[1.0, 4.0], [2.0, 4.0], [2.0, 5.0], [1.0, 5.0]]},
}

#: The roles of each paper spec over `REGIONS`.
PAPER_ROLES: Dict[str, Dict[str, Any]] = {
    "avoid": {"unsafe": list(REGIONS)},
    "ordered": {"first": "R1", "avoid": "R2"},
    "no_return": {"region": "R0"},
    "geofence": {"allowed": list(REGIONS)},
}


def paper_spec(name: str) -> Spec:
    """One of the paper's four specs over the 8 benchmark regions."""
    return named_spec(name, REGIONS, **PAPER_ROLES[name])


def trajectory(n: int, seed: int = 0) -> np.ndarray:
    """A unicycle random walk of `n` poses that stays in the arena."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, 3))
    x, y, th = 9.5, 0.5, 1.0
    for t in range(n):
        th += rng.normal(0.0, 0.3)
        x = min(max(x + 0.05 * math.cos(th), 0.1), 9.9)
        y = min(max(y + 0.05 * math.sin(th), 0.1), 9.9)
        out[t] = (x, y, th)
    return out


def candidates(state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The 6 unicycle successors of `state` (forward, turns, stop), like a discrete action table."""
    x, y, th = state
    moves = [(0.1, 0.0), (0.1, 0.3), (0.1, -0.3), (0.0, 0.5), (0.0, -0.5), (0.05, 0.0)]
    out = np.empty((N_CANDIDATES, 3))
    for i, (v, w) in enumerate(moves):
        heading = th + w + rng.normal(0, 1e-3)
        out[i] = (x + v * math.cos(heading), y + v * math.sin(heading), heading)
    return out


def per_call(fn: Callable[[], Any], target_s: float, min_reps: int = 5) -> float:
    """Median seconds per call of `fn()`: calls are batched so one sample takes
    about `target_s / reps`; a call slower than a second counts once as it is."""
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-9)
    reps = min_reps
    batch = max(1, int(target_s / reps / one))
    samples = []
    if one > 1.0:
        samples.append(one)
        reps -= 1
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch)
    return statistics.median(samples)


def fmt_time(seconds: float | None) -> str:
    if seconds is None or math.isnan(seconds):
        return "n/a"
    if seconds < 1e-6:
        return f"{seconds * 1e9:.0f} ns"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.2f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def _primed(spec: Spec, traj: np.ndarray, length: int, rng: np.random.Generator) -> Tuple[Any, np.ndarray]:
    """A monitor after pushing `traj[:length]`, and 6 candidates of its last state."""
    monitor = spec.monitor()
    for state in traj[:length]:
        monitor.push(state)
    return monitor, candidates(traj[length - 1], rng)


def time_peek(spec: Spec, traj: np.ndarray, length: int, target_s: float, rng: np.random.Generator) -> float:
    """Seconds per ``peek`` of 6 candidates after pushing `traj[:length]`."""
    monitor, cands = _primed(spec, traj, length, rng)
    return per_call(lambda: monitor.peek(cands), target_s)


def time_peek_and_bounds(spec: Spec, traj: np.ndarray, length: int, target_s: float, rng: np.random.Generator) -> Tuple[float, float]:
    """Seconds per ``peek`` and per ``peek_bounds`` of the same 6 candidates after pushing `traj[:length]`,
    timed in three alternating rounds (the best of each), so both see the same machine."""
    monitor, cands = _primed(spec, traj, length, rng)
    peek, bounds = [], []
    for _ in range(3):
        peek.append(per_call(lambda: monitor.peek(cands), target_s / 3))
        bounds.append(per_call(lambda: monitor.peek_bounds(cands), target_s / 3))
    return min(peek), min(bounds)


def time_push(spec: Spec, traj: np.ndarray, length: int) -> float:
    """Mean seconds per ``push`` over `traj[:length]`."""
    monitor = spec.monitor()
    t0 = time.perf_counter()
    for state in traj[:length]:
        monitor.push(state)
    return (time.perf_counter() - t0) / length


def monitor_rows(lengths: Sequence[int] = (100, 1_000, 10_000), target_s: float = 0.3, seed: int = 0) -> List[Dict[str, Any]]:
    """Per paper spec and prefix length: seconds per peek of 6 and per push."""
    lengths = sorted(lengths)
    traj = trajectory(max(lengths) + 10, seed)
    rng = np.random.default_rng(seed + 1)
    rows = []
    for name in PAPER_ROLES:
        spec = paper_spec(name)
        for n in lengths:
            peek, bounds = time_peek_and_bounds(spec, traj, n, target_s, rng)
            rows.append({"spec": name, "T": n, "peek_s": peek, "bounds_s": bounds, "push_s": time_push(spec, traj, n)})
    return rows


class InnerTimer(gym.Wrapper):
    """Sits under the wrapper being measured and adds up the time spent in the env's own step."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.elapsed = 0.0

    def step(self, action):
        t = time.perf_counter()
        out = self.env.step(action)
        self.elapsed += time.perf_counter() - t
        return out


def time_steps(env: gym.Env, actions: np.ndarray, seed: int) -> Tuple[float, float]:
    """(seconds per step, of which inside the inner env) over `actions`; resets are not timed."""
    env.reset(seed=seed)
    timer = env.env if isinstance(getattr(env, "env", None), InnerTimer) else None
    if timer is not None:
        timer.elapsed = 0.0
    total = 0.0
    for a in actions:
        t = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(int(a))
        total += time.perf_counter() - t
        if terminated or truncated:
            before = timer.elapsed if timer is not None else 0.0
            env.reset()
            if timer is not None:
                timer.elapsed = before
    inner = timer.elapsed if timer is not None else total
    return total / len(actions), inner / len(actions)


def wrapper_overhead(
    name: str,
    make_bare: Callable[[], gym.Env],
    wrap: Callable[[gym.Env, str], gym.Env],
    steps: int,
    blocks: int,
    n_actions: int,
    modes: Sequence[str] = ("unconstrained", "filter", "hcd", "rcd"),
) -> List[Dict[str, Any]]:
    """Bare and wrapped envs stepped in alternating blocks with the same seeded
    random actions; per mode the median over blocks of the step time, the ratio
    to the bare env, and the wrapper's own time over the inner env's time."""
    rng = np.random.default_rng(0)
    bare = make_bare()
    wrapped = {m: wrap(InnerTimer(make_bare()), m) for m in modes}
    per_block = max(steps // blocks, 1)
    times: Dict[str, List[float]] = {"bare": [], **{m: [] for m in modes}}
    own: Dict[str, List[float]] = {m: [] for m in modes}
    for env in [bare, *wrapped.values()]:  # warm-up
        time_steps(env, rng.integers(0, n_actions, size=min(per_block, 50)), 0)
    for b in range(blocks):
        actions = rng.integers(0, n_actions, size=per_block)
        times["bare"].append(time_steps(bare, actions, b)[0])
        for m in modes:
            total, inner = time_steps(wrapped[m], actions, b)
            times[m].append(total)
            own[m].append((total - inner) / inner)
    base = float(np.median(times["bare"]))
    rows = [{"env": name, "mode": "bare", "us_per_step": 1e6 * base, "ratio": 1.0, "overhead_us": 0.0, "own_fraction": 0.0}]
    for m in modes:
        t = float(np.median(times[m]))
        rows.append({"env": name, "mode": m, "us_per_step": 1e6 * t, "ratio": t / base,
                     "overhead_us": 1e6 * (t - base), "own_fraction": float(np.median(own[m]))})
    return rows


def safenav_rows(steps: int = 400, blocks: int = 10) -> List[Dict[str, Any]]:
    """`wrapper_overhead` on ``SafeNav-v0`` with the avoid spec (needs MuJoCo). The scene is made by its
    registered id (the study, :mod:`safedec_env.nav`, is imported by Gymnasium, not named here), unwrapped
    so that the bare env is the scene itself."""
    from safedec_env import SAFENAV_ID
    from safedec_env.wrapper import SafeDecWrapper

    def make() -> gym.Env:
        return gym.make(SAFENAV_ID, spec="avoid", disable_env_checker=True).unwrapped

    return wrapper_overhead("SafeNav-v0 avoid", make, lambda e, m: SafeDecWrapper(e, mode=m),
                            max(steps, blocks), blocks, 5)


def monitor_table(rows: List[Dict[str, Any]]) -> str:
    lengths = sorted({r["T"] for r in rows})
    lines = [f"Monitor.peek of {N_CANDIDATES} candidates / push, {len(REGIONS)} regions, through Python",
             f"{'spec':<10} " + " ".join(f"{'T=' + str(n):>20}" for n in lengths) + f" {'T_max/T_min':>12} {'budget':>7}"]
    for name in dict.fromkeys(r["spec"] for r in rows):
        mine = {r["T"]: r for r in rows if r["spec"] == name}
        growth = mine[lengths[-1]]["peek_s"] / mine[lengths[0]]["peek_s"]
        ok = all(r["peek_s"] < PEEK_BUDGET_S for r in mine.values()) and growth <= FLAT_BUDGET
        cells = " ".join(f"{fmt_time(mine[n]['peek_s']) + ' / ' + fmt_time(mine[n]['push_s']):>20}" for n in lengths)
        lines.append(f"{name:<10} {cells} {growth:>11.2f}x {'ok' if ok else 'MISSED':>7}")
    lines.append(f"  budget: peek < {PEEK_BUDGET_S * 1e6:.0f} µs, T_max within {FLAT_BUDGET}x of T_min")
    if not all("bounds_s" in r for r in rows):
        return "\n".join(lines)
    lines.append("Monitor.peek_bounds (both bounds) / peek of the same candidates, T=" + ", ".join(map(str, lengths)))
    for name in dict.fromkeys(r["spec"] for r in rows):
        ratios = [r["bounds_s"] / r["peek_s"] for r in rows if r["spec"] == name]
        ok = all(x <= BOUNDS_BUDGET for x in ratios)
        lines.append(f"{name:<10} " + " ".join(f"{x:>6.2f}x" for x in ratios) + f" {'ok' if ok else 'MISSED':>7}")
    lines.append(f"  budget: peek_bounds within {BOUNDS_BUDGET:g}x of peek")
    return "\n".join(lines)


def wrapper_table(rows: List[Dict[str, Any]]) -> str:
    lines = ["SafeDecWrapper per step (own % = the wrapper's time over the inner env's step time, same steps)",
             f"{'env':<20} {'mode':<8} {'us/step':>10} {'ratio':>7} {'own %':>7} {'budget':>7}"]
    for r in rows:
        ok = "" if r["mode"] == "bare" else ("ok" if r["own_fraction"] < WRAPPER_BUDGET else "MISSED")
        lines.append(f"{r['env']:<20} {r['mode']:<8} {r['us_per_step']:10.1f} {r['ratio']:7.3f} {100 * r['own_fraction']:7.2f} {ok:>7}")
    lines.append(f"  budget: own % < {100 * WRAPPER_BUDGET:.0f}")
    return "\n".join(lines)


# ------------------------------------------------------------------ the user's own env
def _cpu_block(env: gym.Env, actions: np.ndarray) -> float:
    """CPU seconds per ``step`` over ``actions`` (resets are not timed)."""
    clock = time.thread_time  # CPU time of this thread: other processes on a busy machine do not count
    total = 0.0
    for a in actions:
        t = clock()
        _, _, terminated, truncated, _ = env.step(int(a))
        total += clock() - t
        if terminated or truncated:
            env.reset()
    return total / len(actions)


def env_rows(
    env: Any,
    spec: str,
    variables: Sequence[str] | None = None,
    dynamics: Any = "simulate",
    state_fn: Any = "obs",
    modes: Sequence[str] = ("unconstrained", "filter", "hcd", "rcd"),
    steps: int = 2000,
    blocks: int = 10,
    seed: int = 0,
    name: str | None = None,
    **wrapper_kwargs: Any,
) -> List[Dict[str, Any]]:
    """Time the user's own env bare and under ``SafeDecWrapper`` in each mode, in the same run.

    ``env``: a Gymnasium id or a function returning a fresh env. The bare env
    and one wrapped env per mode are stepped in alternating blocks with the
    same seeded random actions; each row has the median over blocks of the
    CPU time per step (``time.thread_time``), the ratio to the bare env and
    the overhead in µs. ``dynamics``, ``state_fn`` and the other keyword
    arguments go to ``SafeDecWrapper`` (``dynamics="stay"``: every action
    predicts the current state, to time the wrapper without a model).

    >>> rows = env_rows("CartPole-v1", "G (abs(x) < 1)", variables=("x", "x_dot", "theta", "theta_dot"),
    ...                 modes=("hcd",), steps=40, blocks=2)
    >>> [r["mode"] for r in rows], rows[0]["ratio"]
    (['bare', 'hcd'], 1.0)
    """
    from safedec_env.wrapper import SafeDecWrapper

    make = (lambda: gym.make(env)) if isinstance(env, str) else env
    name = name or (env if isinstance(env, str) else getattr(env, "__name__", "env"))
    if isinstance(dynamics, str) and dynamics == "stay":
        dynamics = _stay
    probe = make()
    space = probe.action_space
    if not isinstance(space, gym.spaces.Discrete):
        raise TypeError(f"{name}: SafeDecWrapper needs a Discrete action space, got {space}")
    n, start = int(space.n), int(space.start)
    probe.close()
    envs: Dict[str, gym.Env] = {"bare": make()}
    for m in modes:
        envs[m] = SafeDecWrapper(make(), spec=spec, variables=variables, dynamics=dynamics, state_fn=state_fn, mode=m,
                                 **wrapper_kwargs)
    rng = np.random.default_rng(seed)
    for i, e in enumerate(envs.values()):
        e.reset(seed=seed + i)
        _cpu_block(e, start + rng.integers(0, n, size=min(100, steps)))  # warm-up
    per_block = max(steps // blocks, 1)
    times: Dict[str, List[float]] = {m: [] for m in envs}
    for _ in range(blocks):
        actions = start + rng.integers(0, n, size=per_block)
        for m, e in envs.items():
            times[m].append(_cpu_block(e, actions))
    base = float(np.median(times["bare"]))
    rows = []
    for m in envs:
        t = float(np.median(times[m]))
        rows.append({"env": name, "mode": m, "us_per_step": 1e6 * t, "ratio": t / base, "overhead_us": 1e6 * (t - base)})
    return rows


def _stay(state: np.ndarray, action: int) -> np.ndarray:
    return state


# ------------------------------------------------------------------ `--env`'s flags, resolved on the env
#: ``--dynamics`` choices besides ``module:function``
ENV_DYNAMICS = ("simulate", "stay", "learned", "learned:linear", "learned:quadratic", "learned:mlp")
#: seeds of the rollouts a learned model is fitted on, and of its held-out error (the benchmark's own runs use 0..)
LEARN_SEED = 100_000
LEARN_HELD_OUT_SEED = 200_000


def _import_path(text: str, what: str) -> Any:
    """``module:attribute`` imported, with an error that says what was expected."""
    import importlib
    import os
    import sys

    if os.getcwd() not in sys.path:  # `safedec` is a console script: let it import the user's own modules
        sys.path.insert(0, os.getcwd())
    module, _, name = text.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise InvalidArgumentError(f"{what} {text!r}: cannot import it ({exc}); write module:function") from None


class AttributeState:
    """The state is an attribute of the unwrapped env (``--state-fn state``: Acrobot's ``unwrapped.state``)."""

    def __init__(self, name: str):
        self.name = name

    def __call__(self, env: Any) -> np.ndarray:
        u = env.unwrapped
        if not hasattr(u, self.name):
            raise InvalidArgumentError(
                f"--state-fn {self.name}: {type(u).__name__} has no attribute {self.name!r}; give an attribute of the "
                "unwrapped env, module:function (a function of the env), or obs"
            )
        return np.asarray(getattr(u, self.name), dtype=np.float64).ravel()


def state_function(text: str, space: gym.spaces.Space) -> Any:
    """``--state-fn``: ``obs`` (the observation, a Tuple or Dict of numbers flattened), ``module:function`` (a
    function of the env) or the name of an attribute of the unwrapped env."""
    if text == "obs":
        if isinstance(space, (gym.spaces.Tuple, gym.spaces.Dict)):
            return _FlatObservation()
        return "obs"
    if ":" in text:
        fn = _import_path(text, "--state-fn")
        if not callable(fn):
            raise InvalidArgumentError(f"--state-fn {text!r} is not a function (of the env)")
        return fn
    if not text.isidentifier():
        raise InvalidArgumentError(f"--state-fn {text!r}: give obs, module:function or an attribute name of the unwrapped env")
    return AttributeState(text)


class _FlatObservation:
    """``state_fn(obs)`` for a Tuple or Dict observation (the wrapper passes the parameter named ``obs``)."""

    def __call__(self, obs: Any) -> np.ndarray:
        return flat_observation(obs)


def learned_model(make: Callable[[], Any], state_fn: Any, kind: str, steps: int) -> Any:
    """A :class:`~safedec_env.learned.LearnedDynamics` fitted on ``steps`` random transitions (seeds
    ``LEARN_SEED..``), its error measured on ``steps // 4`` held-out ones (``LEARN_HELD_OUT_SEED..``)."""
    from safedec_env.learned import LearnedDynamics, rollouts

    data = rollouts(make, state_fn, steps, LEARN_SEED)
    held = rollouts(make, state_fn, max(steps // 4, 1), LEARN_HELD_OUT_SEED)
    return LearnedDynamics.fit(data, kind=kind, held_out=held, n_actions=int(make().action_space.n))


def env_setup(env: Any, state_fn: str = "obs", dynamics: str = "simulate", variables: Sequence[str] | None = None,
              learn_steps: int = 5000) -> Dict[str, Any]:
    """What ``safedec bench --env`` builds from its flags, checked on one reset of the env: ``make``, the
    wrapper's ``state_fn`` and ``dynamics``, the ``variables`` (default ``s0 .. s{n-1}`` for a state of n
    numbers) and, for a learned model, its held-out one-step ``error``."""
    make = (lambda: gym.make(env)) if isinstance(env, str) else env
    probe = make()
    try:
        if not isinstance(probe.action_space, gym.spaces.Discrete):
            raise TypeError(f"{env}: SafeDecWrapper needs a Discrete action space, got {probe.action_space}")
        fn = state_function(state_fn, probe.observation_space)
        obs, _ = probe.reset(seed=0)
        n = read_state(fn, probe, obs).size
        if variables is None:
            variables = [f"s{i}" for i in range(n)]
        elif len(variables) != n:
            raise InvalidArgumentError(
                f"--variables names {len(variables)} components but the state ({_describe_state(state_fn)}) has {n}; "
                f"name all {n}, or pick the state with --state-fn"
            )
        out: Dict[str, Any] = {"make": make, "state_fn": fn, "variables": list(variables), "error": None}
        if dynamics == "stay":
            out["dynamics"] = _stay
        elif dynamics == "simulate":
            from safedec_env.dynamics import as_dynamics

            try:
                simulated = as_dynamics(probe)
            except TypeError as exc:
                raise InvalidArgumentError(f"{exc}; or time it with --dynamics learned (a model fitted from rollouts) or stay") from None
            size = simulated.current_state().size
            if size != n:
                raise InvalidArgumentError(
                    f"--dynamics simulate predicts the simulator's state ({size} numbers) but the state "
                    f"({_describe_state(state_fn)}) has {n}: pick the simulator's state with --state-fn (e.g. state for "
                    "unwrapped.state), or use --dynamics learned"
                )
            out["dynamics"] = "simulate"
        elif dynamics.startswith("learned"):
            kind = dynamics.partition(":")[2] or "linear"
            model = learned_model(make, fn, kind, learn_steps)
            out["dynamics"], out["error"] = model, model.error
        elif ":" in dynamics:
            out["dynamics"] = _import_path(dynamics, "--dynamics")
        else:
            raise InvalidArgumentError(f"--dynamics must be one of {', '.join(ENV_DYNAMICS)} or module:function, got {dynamics!r}")
        return out
    finally:
        probe.close()


def _describe_state(state_fn: str) -> str:
    return "the observation" if state_fn == "obs" else f"--state-fn {state_fn}"


def env_table(rows: List[Dict[str, Any]], spec: str) -> str:
    lines = [f"SafeDecWrapper on {rows[0]['env']} under {spec!r} (CPU time per step, median over blocks)",
             f"{'mode':<14} {'us/step':>10} {'x bare':>8} {'overhead us':>12}"]
    for r in rows:
        lines.append(f"{r['mode']:<14} {r['us_per_step']:10.2f} {r['ratio']:8.2f} {r['overhead_us']:12.2f}")
    return "\n".join(lines)


# ------------------------------------------------------------------ token-by-token decoding of a chunk
#: A chunk's token-by-token decoding against the policy's own forward passes for it (issue 23).
CHUNK_BUDGET = 3.0


class _TimedTokens:
    """A sequence policy whose ``next_token_logits`` calls are timed (CPU time of this thread)."""

    def __init__(self, policy: Any) -> None:
        self.policy, self.seconds = policy, 0.0

    def next_token_logits(self, tokens: Any) -> Any:
        start = time.thread_time()
        z = self.policy.next_token_logits(tokens)
        self.seconds += time.thread_time() - start
        return z


def chunk_rows(policy: Any, prepare: Callable[[Any], None], make_shield: Callable[[str], Any], state: Any,
               chunk: int = 8, reps: int = 200, modes: Sequence[str] = ("hcd", "rcd"), name: str = "") -> List[Dict[str, Any]]:
    """Per mode: the CPU time of decoding a chunk of ``chunk`` tokens token by token (``ChunkDecoder.next_action``
    on a freshly observed shield) and, inside the very same calls, the time the policy's ``next_token_logits``
    took: their ratio is what the shield adds on top of the policy's own forward passes. ``prepare(policy)`` runs
    untimed before each decode (e.g. a new observation, so the policy's chunk cache starts empty)."""
    from safedec_env._core import ChunkDecoder

    rows = []
    for mode in modes:
        shield, timed, total = make_shield(mode), _TimedTokens(policy), 0.0
        for rep in range(reps):
            prepare(policy)
            shield.reset()
            shield.observe(state)
            decoder = ChunkDecoder(chunk, seed=rep)
            start = time.thread_time()
            decoder.next_action(shield, timed, state)
            total += time.thread_time() - start
        rows.append({"case": name, "mode": mode, "chunk": chunk, "n_actions": shield.n_actions,
                     "decode_us": 1e6 * total / reps, "policy_us": 1e6 * timed.seconds / reps,
                     "ratio": total / max(timed.seconds, 1e-12)})
    return rows


def chunk_table(rows: List[Dict[str, Any]]) -> str:
    lines = ["Token-by-token decoding of one chunk vs the policy's own forward passes for it (same calls, CPU time)",
             f"{'case':<24} {'mode':<6} {'k':>3} {'A':>3} {'decode us':>10} {'policy us':>10} {'ratio':>7} {'budget':>7}"]
    for r in rows:
        ok = "ok" if r["ratio"] <= CHUNK_BUDGET else "MISSED"
        lines.append(f"{r['case']:<24} {r['mode']:<6} {r['chunk']:>3} {r['n_actions']:>3} {r['decode_us']:10.1f} "
                     f"{r['policy_us']:10.1f} {r['ratio']:7.2f} {ok:>7}")
    lines.append(f"  budget: decode within {CHUNK_BUDGET:g}x the policy's forward passes")
    return "\n".join(lines)
