"""Vector-native SafeDec: one :class:`safedec_env.VectorShield` for all N envs of a vector env.

Where a ``SafeDecWrapper`` inside every sub-env scores its own A actions
(N calls per step, each in its own process under ``SubprocVecEnv``), these
wrappers sit outside the vector env and score all N envs x A actions in one
core call per step:

- :class:`SafeDecVectorWrapper` for ``gymnasium.vector`` envs
  (``SyncVectorEnv``, ``AsyncVectorEnv``; autoreset ``NEXT_STEP`` or
  ``SAME_STEP``);
- :class:`SafeDecVecEnv` for stable-baselines3 ``VecEnv`` s
  (``DummyVecEnv``, ``SubprocVecEnv``; sb3-contrib's ``MaskablePPO`` reads its
  ``action_masks``).

The state and the dynamics are batch functions:

- ``state_fn``: ``"obs"`` (the observation rows are the states) or
  ``f(obs) -> (k, n)`` for a batch of k observations;
- ``dynamics``: a :class:`safedec_env.Unicycle` (predicted in the core) or
  ``f(states (k, n)) -> (k, A, n)``, every env's candidate next states; if
  it has a ``begin_episode(indices)`` method, it is called with the envs
  whose episode starts (a batch of simulating lookaheads checks its restores
  anew there, as ``SafeDecWrapper.reset`` calls ``dynamics.begin_episode()``).

Published like the single-env wrapper's, batched: ``info["safedec"]``
(the single wrapper's keys, written by the core: ``robustness`` (N, A),
``mask`` (N, A), ``prefix_robustness``, ``dead_end``, ``action``,
``agent_action``, ``intervened``, ``masked``, ``enforced``,
``cost_robustness`` (N,), ``lookahead`` (a dict of (N,))), ``info["cost"]`` (N,), ``info["action_mask"]`` (N, A) int8 and, for
the envs whose episode ended, ``info["safedec"]["episode"]`` (arrays (N,),
valid where ``info["safedec"]["_episode"]``; SB3: per-env dicts in
``infos[i]``). The cost is the single-env wrapper's (docs/design/cost.md).

The envs' own masks are ANDed in, read from the sources ``SafeDecWrapper``
reads, chosen by the same ``env_mask=`` rule (:func:`safedec_env.wrapper.env_mask_source`):
``"auto"`` takes every sub-env's ``action_masks()`` if they have one
(``call("action_masks")`` / ``env_method("action_masks")``), else a Dict
observation's ``"action_mask"`` key, else ``info["action_mask"]`` (Taxi's);
``"method"``, ``"obs"`` / ``"obs:KEY"``, ``"info"`` force one; a batch
function ``f(obs, info) -> (N, A)`` (nonzero = allowed); ``None`` ignores
them. With a Dict observation, pass a batch ``state_fn`` picking the state.

>>> import gymnasium as gym, numpy as np, safedec_env as sd
>>> from safedec_env.vector import SafeDecVectorWrapper
>>> venv = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1") for _ in range(3)])
>>> push = np.array([[0.0, -0.02, 0.0, 0.03], [0.0, 0.02, 0.0, -0.03]])
>>> env = SafeDecVectorWrapper(venv, spec="G (abs(x_dot) < 0.3)", variables=("x", "x_dot", "theta", "theta_dot"),
...                            dynamics=lambda s: s[:, None, :] + push, state_fn="obs", mode="hcd")
>>> obs, info = env.reset(seed=0)
>>> env.action_masks().shape
(3, 2)
>>> obs, r, term, trunc, info = env.step(np.ones(3, dtype=np.int64))
>>> sorted(k for k in info if not k.startswith("_"))
['action_mask', 'cost', 'safedec']
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np

from safedec_env._core import InvalidArgumentError, ShapeError, Spec, Unicycle, VectorShield
from safedec_env.totals import LifetimeTotals
from safedec_env.wiring import INFO as _INFO
from safedec_env.wiring import env_mask_source

__all__ = ["SafeDecVectorWrapper", "SafeDecVecEnv"]


class _Batch:
    """The shared bookkeeping: one VectorShield, batch state and dynamics, costs and episode totals."""

    def __init__(
        self,
        n_envs: int,
        n_actions: int,
        start: int,
        spec: Union[str, Spec],
        dynamics: Any,
        mode: str,
        state_fn: Union[str, Callable[[Any], Any]],
        regions: Any,
        variables: Optional[Sequence[str]],
        cost: str,
        mask_source: Any,
        shield_kwargs: Mapping[str, Any],
    ):
        self.n, self.a, self.start, self.cost = n_envs, n_actions, start, cost
        self.regions_fn = regions if callable(regions) else None
        if self.regions_fn is not None and not isinstance(spec, str):
            raise InvalidArgumentError("regions=f(env, i) goes with a text spec (an sd.Spec already has its regions)")
        self.text, self.variables = (spec, variables) if isinstance(spec, str) else (None, None)
        if isinstance(spec, str) and self.regions_fn is None:
            spec = Spec(spec, regions, variables)
        self.unicycle = dynamics if isinstance(dynamics, Unicycle) else None
        if self.unicycle is None and not callable(dynamics):
            raise TypeError(
                "dynamics must be a safedec_env.Unicycle or a batch function f(states (k, n)) -> (k, A, n) "
                f"(every env's candidate next states), got {type(dynamics).__name__}"
            )
        self.predict = None if self.unicycle is not None else dynamics
        if state_fn != "obs" and not callable(state_fn):
            raise TypeError(f"state_fn must be 'obs' or a batch function f(obs) -> (k, n), got {state_fn!r}")
        self.state_fn = state_fn
        #: where the envs' own masks are read (wrapper.env_mask_source)
        self.mask_source = mask_source
        self._shield_args = (n_envs, self.unicycle)
        self._shield_kwargs = dict(mode=mode, n_actions=None if self.unicycle is not None else n_actions, cost=cost, **shield_kwargs)
        # with regions from the envs, the shields are built at the first reset (the regions exist from then on)
        self.shields: Any = None if self.regions_fn is not None else VectorShield(spec, *self._shield_args, **self._shield_kwargs)
        self.mode = mode
        self.scores: Optional[dict] = None
        self.totals = LifetimeTotals()
        self.envs_for_regions: Any = None

    # ---------------------------------------------------------------- states
    def states(self, obs: Any) -> np.ndarray:
        if self.state_fn == "obs" and isinstance(obs, Mapping):
            raise TypeError(
                f"state_fn='obs' needs array observations, but they are a Dict (keys {', '.join(map(str, obs))}): "
                "pass a batch state_fn, e.g. state_fn=lambda obs: obs['observation']"
            )
        s = obs if self.state_fn == "obs" else self.state_fn(obs)
        s = np.asarray(s, dtype=np.float64)
        if s.ndim == 1:
            s = s[:, None]
        return s

    def observe(self, obs: Any, finished: np.ndarray, allowed: Any, indices: Optional[Sequence[int]] = None) -> dict:
        states = self.states(obs)
        k = len(states) if indices is None else len(indices)
        if states.shape[0] != k:
            raise ShapeError(f"state_fn gave {states.shape[0]} states for {k} envs: it maps a batch of observations to (k, n)")
        candidates = None
        if self.predict is not None:
            candidates = np.asarray(self.predict(states), dtype=np.float64)
            if candidates.shape != (k, self.a, states.shape[1]):
                raise ShapeError(
                    f"dynamics gave candidates of shape {candidates.shape}, expected {(k, self.a, states.shape[1])} "
                    "(envs, actions, state)"
                )
        self.scores = self.shields.observe(
            states, finished=[bool(f) for f in finished], candidates=candidates, allowed=allowed,
            indices=None if indices is None else [int(i) for i in indices],
        )
        return self.scores

    def env_masks(self, obs: Any, info: Any, from_info: Callable[[Any], Any], method: Callable[[], Any]) -> Any:
        """The envs' own masks (k, A) in the states just reached (``obs``: k rows), or None."""
        source = self.mask_source
        if source is None:
            return None
        if source == _INFO:
            m = from_info(info)
        elif source == "method":
            m = method()
        elif isinstance(source, tuple):
            m = obs[source[1]]
        else:
            m = source(obs, info)
        if m is None:
            return None
        m = np.asarray(m)
        k = len(_rows_of(obs))
        if m.shape != (k, self.a):
            raise ShapeError(
                f"the envs' own action masks have shape {m.shape}, expected {(k, self.a)} (envs, actions): "
                "each env's mask has one entry per action (nonzero = allowed)"
            )
        return m

    def restart(self, indices: Sequence[int], within_step: bool = False) -> None:
        """A new episode in envs ``indices`` (their spec rebuilt over the regions of this episode); ``within_step``:
        in the step that ended the last one (same-step autoreset: the record still reports that step)."""
        begin = getattr(self.predict, "begin_episode", None)
        if begin is not None:
            begin([int(i) for i in indices])
        if self.shields is None:
            first = Spec(self.text, self.regions_fn(self.envs_for_regions, int(indices[0])), self.variables)
            self.shields = VectorShield(first, *self._shield_args, **self._shield_kwargs)
        for i in indices:
            spec = None if self.regions_fn is None else Spec(self.text, self.regions_fn(self.envs_for_regions, int(i)), self.variables)
            self.shields.reset(int(i), spec, within_step)

    def costs(self, stepped: np.ndarray) -> np.ndarray:
        """Per-env cost of the step just observed (the shields', docs/design/cost.md; 0 where not ``stepped``)."""
        return np.where(stepped, self.scores["cost"], 0.0)

    def episode(self, done: np.ndarray) -> dict:
        """The episode statistics of every env (valid where ``done``), banked into ``totals`` for the done ones."""
        e = self.shields.episode
        self.totals.add_done(e, done)
        return e

    def act(self, actions: Any) -> np.ndarray:
        if self.scores is None:
            raise RuntimeError("call reset() before step()")
        index = np.asarray(actions, dtype=np.int64).reshape(self.n) - self.start
        if ((index < 0) | (index >= self.a)).any():
            raise InvalidArgumentError(f"actions {np.asarray(actions).tolist()} are not all in 0..{self.a - 1} (+ start {self.start})")
        return self.shields.act(index.tolist())["action"] + self.start

    def record(self, per_env: bool = False) -> Any:
        """Every env's step record, written by the core (``VectorShield.record``)."""
        return self.shields.record(self.start, per_env)

    @property
    def total_masked(self) -> int:
        if self.shields is None:
            return 0
        current = np.asarray(self.shields.episode["masked"]).sum()
        return int(self.totals["masked"] + current)


def _rows_of(obs: Any) -> Any:
    """A batch of observations' first array (its length is the batch's)."""
    return next(iter(obs.values())) if isinstance(obs, Mapping) else obs


def _take(obs: Any, idx: Any) -> Any:
    """Rows ``idx`` of a batch of observations (arrays or a Dict of arrays)."""
    if isinstance(obs, Mapping):
        return {k: v[idx] for k, v in obs.items()}
    return obs[idx]


def _with_rows(obs: Any, idx: Any, rows: Sequence[Any]) -> Any:
    """A copy of the batch ``obs`` with row ``idx[j]`` replaced by ``rows[j]`` (a final observation)."""
    if isinstance(obs, Mapping):
        out = {k: np.array(v, copy=True) for k, v in obs.items()}
        for i, row in zip(idx, rows):
            for k in out:
                out[k][i] = row[k]
        return out
    out = np.array(obs, copy=True)
    for i, row in zip(idx, rows):
        out[i] = row
    return out


def _info_mask(info: Mapping[str, Any], n: int, a: int) -> Any:
    """The envs' own masks from a gymnasium vector info (rows without one allow everything), or None."""
    m = info.get("action_mask")
    if m is None:
        return None
    m = np.asarray(m)
    present = info.get("_action_mask")
    if present is not None and not np.all(present):
        m = np.where(np.asarray(present)[:, None], m, 1)
    return m.reshape(n, a)


def _gym_base():
    import gymnasium as gym

    return gym


class SafeDecVectorWrapper(_gym_base().vector.VectorWrapper):
    """SafeDec over a ``gymnasium.vector.VectorEnv`` with a ``Discrete`` single action space (module docs).

    Args:
        env: the vector env (autoreset ``NEXT_STEP`` or ``SAME_STEP``).
        spec: spec text (with ``regions``, ``variables``) or an ``sd.Spec``.
        dynamics: a ``Unicycle`` or ``f(states (k, n)) -> (k, A, n)``.
        mode, margin, alpha, beta, fallback, in_place, enforce: the ``Shield``'s.
        state_fn: ``"obs"`` or ``f(obs batch) -> (k, n)``.
        regions: a dict, or ``f(env, i) -> dict`` called when env ``i``
            resets (regions per episode; ``env`` is this wrapper's vector env).
        cost: as ``SafeDecWrapper``'s.
        env_mask: where the envs' own masks are read (module docs; ``SafeDecWrapper``'s rule):
            ``"auto"``, ``"method"``, ``"obs"`` / ``"obs:KEY"``, ``"info"``, ``f(obs, info) -> (N, A)``
            or ``None``.
    """

    def __init__(
        self,
        env: Any,
        spec: Union[str, Spec],
        dynamics: Any,
        mode: str = "hcd",
        state_fn: Union[str, Callable[[Any], Any]] = "obs",
        regions: Any = None,
        variables: Optional[Sequence[str]] = None,
        cost: str = "onset",
        env_mask: Any = "auto",
        **shield_kwargs: Any,
    ):
        gym = _gym_base()
        super().__init__(env)
        space = env.single_action_space
        if not isinstance(space, gym.spaces.Discrete):
            raise TypeError(f"SafeDecVectorWrapper needs a Discrete single action space, got {space}")
        from gymnasium.vector import AutoresetMode

        self._same_step = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP) == AutoresetMode.SAME_STEP
        if env.metadata.get("autoreset_mode") == AutoresetMode.DISABLED:
            raise InvalidArgumentError("SafeDecVectorWrapper needs autoreset (NEXT_STEP or SAME_STEP), not DISABLED")
        # "has every sub-env action_masks()?" asked through call(), which works in-process and in AsyncVectorEnv's
        # workers alike (only when env_mask needs the answer)
        source = env_mask_source(env_mask, env.single_observation_space,
                                 lambda: all(env.call("has_wrapper_attr", "action_masks")), "a sub-env")
        self.batch = _Batch(env.num_envs, int(space.n), int(space.start), spec, dynamics, mode, state_fn, regions,
                            variables, cost, source, shield_kwargs)
        self.batch.envs_for_regions = env
        self._autoreset = np.zeros(env.num_envs, dtype=bool)

    @property
    def mode(self) -> str:
        return self.batch.mode

    def reset(self, *, seed: Any = None, options: Any = None):
        obs, info = self.env.reset(seed=seed, options=options)
        b = self.batch
        every = np.arange(b.n)
        b.restart(every)
        b.observe(obs, np.zeros(b.n, bool), self._mask(obs, info))
        self._autoreset[:] = False
        return obs, self._publish(info, np.zeros(b.n))

    def _mask(self, obs: Any, info: Any) -> Any:
        b = self.batch
        return b.env_masks(obs, info, lambda i: _info_mask(i, b.n, b.a), lambda: self.env.call("action_masks"))

    def decide(self, logits: Any, greedy: bool = True, seed: Any = None) -> dict:
        """Decode every env's logits (N, A) under the mode (``VectorShield.decide``); step(result["action"]) executes them."""
        out = self.batch.shields.decide(np.asarray(logits, dtype=np.float64), greedy=greedy, seed=seed)
        out["action"] = out["action"] + self.batch.start
        return out

    def step(self, actions: Any):
        b = self.batch
        executed = b.act(actions)
        obs, reward, term, trunc, info = self.env.step(executed)
        done = np.asarray(term) | np.asarray(trunc)
        resetting = self._autoreset
        if self._same_step and done.any():
            # the final observations end the episodes, then the reset ones start the next
            idx = np.flatnonzero(done)
            final = _with_rows(obs, idx, [info["final_obs"][i] for i in idx])
            mask = self._mask(obs, info)  # the reset states' masks (the final ones' are not needed: nothing is scored there)
            b.observe(final, done, mask)
            cost = b.costs(np.ones(b.n, bool))
            episode = b.episode(done)
            b.restart(idx, within_step=True)
            b.observe(_take(obs, idx), np.zeros(len(idx), bool), None if mask is None else mask[idx], indices=idx)
        else:
            b.restart(np.flatnonzero(resetting))
            b.observe(obs, done & ~resetting, self._mask(obs, info))
            stepped = ~resetting
            cost = b.costs(stepped)
            episode = b.episode(done & stepped) if done.any() else None
            done = done & stepped
        if not self._same_step:  # the envs that end now reset on the next step
            self._autoreset = np.asarray(term) | np.asarray(trunc)
        info = self._publish(info, cost)
        if episode is not None and done.any():
            info["safedec"]["episode"] = episode
            info["safedec"]["_episode"] = done
        return obs, reward, term, trunc, info

    def _publish(self, info: dict, cost: np.ndarray) -> dict:
        b = self.batch
        ones = np.ones(b.n, dtype=bool)
        info["safedec"], info["_safedec"] = b.record(), ones
        info["cost"], info["_cost"] = cost, ones
        info["action_mask"], info["_action_mask"] = b.scores["mask"].astype(np.int8), ones
        return info

    def action_masks(self) -> np.ndarray:
        """The allowed actions (N, A) bool."""
        return self.batch.scores["mask"] if self.batch.scores is not None else np.ones((self.batch.n, self.batch.a), bool)

    @property
    def total_masked(self) -> int:
        """Masked actions executed over this wrapper's life (every env, every episode)."""
        return self.batch.total_masked


def _sb3_base():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return VecEnvWrapper


class _LazySB3:
    """Builds :class:`SafeDecVecEnv` on first use, so this module imports without stable-baselines3."""

    cls: Any = None

    @classmethod
    def get(cls) -> Any:
        if cls.cls is None:
            cls.cls = _make_sb3_class()
        return cls.cls


def _make_sb3_class() -> Any:
    from gymnasium import spaces

    class SafeDecVecEnv(_sb3_base()):
        """SafeDec over a stable-baselines3 ``VecEnv`` (same arguments as :class:`SafeDecVectorWrapper`).

        ``env_method("action_masks")`` returns the combined masks, so
        sb3-contrib's ``MaskablePPO`` trains under them; each ``infos[i]``
        carries ``safedec`` (that env's record), ``cost``, ``action_mask`` and at
        the end of an episode ``safedec["episode"]`` (read by
        ``safedec_env.sb3.SafeDecLogger``).
        """

        def __init__(self, venv: Any, spec: Any, dynamics: Any, mode: str = "hcd", state_fn: Any = "obs",
                     regions: Any = None, variables: Optional[Sequence[str]] = None, cost: str = "onset",
                     env_mask: Any = "auto", **shield_kwargs: Any):
            super().__init__(venv)
            if not isinstance(venv.action_space, spaces.Discrete):
                raise TypeError(f"SafeDecVecEnv needs a Discrete action space, got {venv.action_space}")
            source = env_mask_source(env_mask, venv.observation_space, lambda: venv.has_attr("action_masks"), "a sub-env")
            self.batch = _Batch(venv.num_envs, int(venv.action_space.n), int(venv.action_space.start), spec, dynamics,
                                mode, state_fn, regions, variables, cost, source, shield_kwargs)
            self.batch.envs_for_regions = venv

        @property
        def mode(self) -> str:
            return self.batch.mode

        def _masks(self, obs: Any, infos: Sequence[dict]) -> Any:
            return self.batch.env_masks(obs, infos, self._info_masks, lambda: self.venv.env_method("action_masks"))

        def _info_masks(self, infos: Sequence[dict]) -> Any:
            if not any("action_mask" in i for i in infos):
                return None
            return np.stack([np.asarray(i.get("action_mask", np.ones(self.batch.a))) for i in infos])

        def reset(self):
            obs = self.venv.reset()
            b = self.batch
            every = np.arange(b.n)
            b.restart(every)
            b.observe(obs, np.zeros(b.n, bool), self._masks(obs, self.venv.reset_infos))
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self.venv.step_async(self.batch.act(actions))

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            b = self.batch
            done = np.asarray(dones, dtype=bool)
            idx = np.flatnonzero(done)
            final = _with_rows(obs, idx, [infos[i]["terminal_observation"] for i in idx]) if len(idx) else obs
            # for the ended envs, info holds the final step's mask, obs and action_masks() the next episode's
            masks = self._masks(obs, infos)
            b.observe(final, done, masks)
            cost = b.costs(np.ones(b.n, bool))
            records = b.record(per_env=True)
            episode = b.episode(done) if len(idx) else None
            for i, info in enumerate(infos):
                info["safedec"] = records[i]
                info["cost"] = float(cost[i])
                info["action_mask"] = records[i]["mask"].astype(np.int8)
                if episode is not None and done[i]:
                    info["safedec"]["episode"] = {k: v[i].item() for k, v in episode.items()}
            if len(idx):
                b.restart(idx)
                rows = _take(obs, idx)
                if b.mask_source == _INFO:
                    reset_masks = self._masks(rows, [self.venv.reset_infos[i] for i in idx]) if hasattr(self.venv, "reset_infos") else None
                else:
                    reset_masks = None if masks is None else masks[idx]
                b.observe(rows, np.zeros(len(idx), bool), reset_masks, indices=idx)
            return obs, rewards, dones, infos

        def decide(self, logits: Any, greedy: bool = True, seed: Any = None) -> dict:
            out = self.batch.shields.decide(np.asarray(logits, dtype=np.float64), greedy=greedy, seed=seed)
            out["action"] = out["action"] + self.batch.start
            return out

        def action_masks(self) -> np.ndarray:
            return self.batch.scores["mask"] if self.batch.scores is not None else np.ones((self.batch.n, self.batch.a), bool)

        def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list:
            if method_name == "action_masks":
                rows = self.action_masks()
                return [rows[i] for i in self._get_indices(indices)]
            return self.venv.env_method(method_name, *args, indices=indices, **kwargs)

        def has_attr(self, attr_name: str) -> bool:
            return attr_name in ("action_masks", "total_masked") or self.venv.has_attr(attr_name)

        def get_attr(self, attr_name: str, indices: Any = None) -> list:
            if attr_name == "total_masked":
                return [self.batch.total_masked]
            return self.venv.get_attr(attr_name, indices)

        @property
        def total_masked(self) -> int:
            return self.batch.total_masked

    SafeDecVecEnv.__module__ = __name__
    return SafeDecVecEnv


def __getattr__(name: str) -> Any:
    if name == "SafeDecVecEnv":
        cls = _LazySB3.get()
        globals()[name] = cls
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
