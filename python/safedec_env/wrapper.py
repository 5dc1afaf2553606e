"""``SafeDecWrapper``: decision-time STL safety for any Gymnasium env with discrete actions.

Each step the wrapper pushes the executed state into an online STL monitor
(the compiled core), predicts the next state of every action with a
dynamics model, scores the candidates (``Monitor.peek``, or the core's pruned
H-step ``lookahead``) and publishes the result:

- ``info["safedec"]`` (each step and at reset): ``robustness`` (A,) of the
  candidates of the state just reached, ``mask`` (A,) bool (``robustness >=
  margin``; in a dead end, the core's HCD dead-end rule: the most robust
  actions), ``prefix_robustness`` (the executed trajectory so far),
  ``dead_end``, and about the step just taken ``action`` (executed),
  ``agent_action`` (what the agent asked for), ``intervened`` (filter mode
  changed it), ``masked`` (the agent's action was masked when it was chosen);
  at the end of an episode also ``satisfied`` (``trajectory_robustness >=
  0``) and ``trajectory_robustness`` (the robustness of the whole executed
  trajectory, the true states, not predictions);
- ``info["action_mask"]``: the mask as ``int8`` (as Gymnasium's Taxi does);
- ``action_masks()``: the mask as a bool array (sb3-contrib's MaskablePPO).

Modes: ``"monitor"`` records only; ``"filter"`` (Simplex) replaces an action
predicted to violate by a fallback (``sd.decode(mode="filter")``: the given
``fallback``, or the most robust in-place action of the dynamics model, e.g.
turning on the spot); ``"hcd"`` and ``"rcd"`` leave the action to the agent,
which applies the mask or the RCD bias itself (``safedec_env.sb3``), and
report whether the executed action was masked.

After the last step of an episode (terminated or truncated) nothing is
constrained: ``robustness`` is ``+inf`` and the mask all True (the next call
is ``reset``).

>>> import gymnasium as gym
>>> import safedec_env as sd
>>> from safedec_env.wrapper import SafeDecWrapper
>>> env = gym.make("CartPole-v1")
>>> env = SafeDecWrapper(env, spec="G (abs(x) < 1.0 and abs(theta) < 0.15)",
...                      variables=("x", "x_dot", "theta", "theta_dot"),
...                      dynamics="simulate", mode="filter")
>>> obs, info = env.reset(seed=0)
>>> sorted(info["safedec"])  # doctest: +NORMALIZE_WHITESPACE
['action', 'agent_action', 'dead_end', 'intervened', 'mask', 'masked',
 'prefix_robustness', 'robustness']
>>> obs, reward, terminated, truncated, info = env.step(0)
>>> info["safedec"]["robustness"].shape, info["action_mask"].dtype
((2,), dtype('int8'))
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env import _core
from safedec_env._core import InvalidArgumentError, Spec, Unicycle
from safedec_env.dynamics import SimulationLookahead, as_dynamics

__all__ = ["SafeDecWrapper", "MODES"]

MODES = ("monitor", "filter", "hcd", "rcd")


def _safedec_state(env: Any) -> np.ndarray:
    return env.unwrapped.safedec_state()


class SafeDecWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Enforce or monitor an STL spec on a ``Discrete``-action env (see the module docstring).

    Args:
        env: the env; its action space must be ``Discrete``.
        spec: ``None`` or ``"env"``: the env's own named spec,
            ``sd.named_spec(u.spec_name, u.regions, **u.spec_roles)``, rebuilt
            at every reset (regions may change per episode); a text spec
            (parsed with ``regions`` and ``variables``); or an ``sd.Spec``.
        dynamics: ``None``: ``sd.Unicycle(actions=env.unwrapped.action_table)``
            if the env has an action table; ``"simulate"``: exact lookahead by
            simulation of the env itself (``safedec_env.dynamics``); anything
            :func:`~safedec_env.dynamics.as_dynamics` accepts (a Unicycle, a
            callable ``f(state, action)``, an object with ``predict``).
        mode: ``"monitor"``, ``"filter"``, ``"hcd"`` or ``"rcd"``.
        state_fn: ``f(env) -> state`` (the spec's variables, shape (n,)),
            ``"obs"`` (the flattened observation is the state); default: the
            env's ``safedec_state()``, else the simulator's state.
        regions: for a text spec: a dict of regions, or ``None`` / ``"env"``
            for the env's ``regions`` (re-read at each reset) if it has any.
        variables: the state's variable names for a text spec (default x, y, theta).
        alpha, beta: RCD parameters (used by ``safedec_env.sb3``; kept here
            so the agent and the policy share them).
        margin: demand ``r >= margin`` (the mask, the filter and dead ends).
        horizon: 1 (the paper's one-step rule) or H > 1: an action is kept if
            some H-step continuation stays satisfying (core ``lookahead``).
        fallback: filter mode's fallback action (default: the most robust
            in-place action of the dynamics model, else the most robust one).
        rcd_obs_key: if set, the observation becomes a ``Dict`` with the
            original under ``obs_key`` and the candidates' robustness (A,),
            float32, under ``rcd_obs_key`` (for training with RCD: the policy
            computes the bias from it, so PPO's stored log-probs stay exact).
        obs_key: the key of the original observation in that ``Dict``.

    >>> import gymnasium as gym
    >>> from safedec_env.wrapper import SafeDecWrapper
    >>> SafeDecWrapper(gym.make("Pendulum-v1"), spec="G true", dynamics=lambda s, a: s)
    Traceback (most recent call last):
    ...
    TypeError: SafeDecWrapper needs a Discrete action space (one candidate state per action), got Box(-2.0, 2.0, (1,), float32); discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction
    """

    def __init__(
        self,
        env: gym.Env,
        spec: Union[None, str, Spec] = None,
        dynamics: Any = None,
        mode: str = "hcd",
        state_fn: Union[None, str, Callable[[gym.Env], Any]] = None,
        regions: Union[None, str, Mapping[str, Any]] = None,
        variables: Optional[Sequence[str]] = None,
        alpha: float = 1.0,
        beta: float = 1.0,
        margin: float = 0.0,
        horizon: int = 1,
        fallback: Optional[int] = None,
        rcd_obs_key: Optional[str] = None,
        obs_key: str = "observation",
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self,
            spec=spec,
            dynamics=dynamics,
            mode=mode,
            state_fn=state_fn,
            regions=regions,
            variables=variables,
            alpha=alpha,
            beta=beta,
            margin=margin,
            horizon=horizon,
            fallback=fallback,
            rcd_obs_key=rcd_obs_key,
            obs_key=obs_key,
        )
        gym.Wrapper.__init__(self, env)
        space = env.action_space
        if not isinstance(space, spaces.Discrete):
            raise TypeError(
                "SafeDecWrapper needs a Discrete action space (one candidate state per action), "
                f"got {space}; discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction"
            )
        if mode not in MODES:
            raise InvalidArgumentError(f"mode must be one of {MODES}, got {mode!r}")
        horizon = int(horizon)
        if horizon < 1:
            raise InvalidArgumentError(f"horizon must be >= 1, got {horizon}")
        for name, value in (("alpha", alpha), ("beta", beta)):
            if not (np.isfinite(value) and value >= 0):
                raise InvalidArgumentError(f"{name} must be finite and >= 0, got {value}")
        if not np.isfinite(margin):
            raise InvalidArgumentError(f"margin must be finite, got {margin}")
        self.mode = mode
        self.alpha, self.beta, self.margin = float(alpha), float(beta), float(margin)
        self.horizon = horizon
        self.n_actions = int(space.n)
        self._start = int(space.start)
        u = env.unwrapped

        # dynamics
        if dynamics is None:
            table = getattr(u, "action_table", None)
            if table is None:
                raise TypeError(
                    f"{type(u).__name__} has no action_table, so SafeDecWrapper cannot build a default Unicycle: "
                    "pass dynamics= (a safedec_env.Unicycle, a function f(state, action) -> next_state, "
                    "or 'simulate' for exact lookahead if the env can save and restore its state)"
                )
            dynamics = Unicycle(actions=list(table))
        elif isinstance(dynamics, str):
            if dynamics != "simulate":
                raise InvalidArgumentError(f"dynamics must be a model or 'simulate', got {dynamics!r}")
            dynamics = u
        self.dynamics = as_dynamics(dynamics, self.n_actions, actions=[self._start + i for i in range(self.n_actions)])
        self._sync = getattr(self.dynamics, "sync", None)
        in_place = getattr(self.dynamics, "in_place_actions", None)
        self._in_place = list(in_place) if in_place is not None else None
        if fallback is not None:
            idx = int(fallback) - self._start
            if not 0 <= idx < self.n_actions:
                raise InvalidArgumentError(f"fallback {fallback} is not an action of {space}")
            self._fallback: Optional[int] = idx
        else:
            self._fallback = None

        # state
        if state_fn is None:
            if callable(getattr(u, "safedec_state", None)):
                state_fn = _safedec_state
            elif isinstance(self.dynamics, SimulationLookahead):
                state_fn = "sim"
            else:
                raise TypeError(
                    f"{type(u).__name__} has no safedec_state(): pass state_fn=(lambda env: ...) returning the "
                    "spec's variables, or state_fn='obs' if the observation is the state"
                )
        elif isinstance(state_fn, str):
            if state_fn != "obs":
                raise InvalidArgumentError(f"state_fn must be callable or 'obs', got {state_fn!r}")
        elif not callable(state_fn):
            raise TypeError(f"state_fn must be callable or 'obs', got {type(state_fn).__name__}")
        self._state_fn = state_fn

        # spec (fixed ones are built now so errors show at construction)
        if isinstance(spec, Spec):
            if regions is not None:
                raise InvalidArgumentError("regions= goes with a text spec; an sd.Spec already has its regions")
            self._spec_source = "fixed"
        elif spec is None or spec == "env":
            if not hasattr(u, "spec_name"):
                raise TypeError(
                    f"{type(u).__name__} has no spec_name/regions: pass spec= (text or sd.Spec), "
                    "e.g. spec='G (abs(x) < 1)' with variables=(...)"
                )
            self._spec_source = "env"
        elif isinstance(spec, str):
            env_regions = regions is None or (isinstance(regions, str) and regions == "env")
            if isinstance(regions, str) and regions != "env":
                raise InvalidArgumentError(f"regions must be a dict or 'env', got {regions!r}")
            self._spec_source = "text-env" if env_regions and hasattr(u, "regions") else "text"
        else:
            raise TypeError(f"spec must be None, 'env', a text spec or an sd.Spec, got {type(spec).__name__}")
        self._spec_arg = spec
        self._regions_arg = None if isinstance(regions, str) else regions
        self._variables = tuple(variables) if variables is not None else None
        self._spec_key: Any = None
        self.stl_spec: Optional[Spec] = None
        self.monitor: Any = None  # the sd.Monitor of the current episode
        if self._spec_source in ("fixed", "text"):
            self._set_spec(self._build_spec(), key=None)

        # observation
        self.rcd_obs_key = rcd_obs_key
        self.obs_key = obs_key
        if rcd_obs_key is not None:
            box = spaces.Box(-np.inf, np.inf, shape=(self.n_actions,), dtype=np.float32)
            inner = env.observation_space
            if isinstance(inner, spaces.Dict):
                if rcd_obs_key in inner.spaces:
                    raise InvalidArgumentError(f"the observation already has a key {rcd_obs_key!r}")
                self.observation_space = spaces.Dict({**inner.spaces, rcd_obs_key: box})
            else:
                if obs_key == rcd_obs_key:
                    raise InvalidArgumentError("obs_key and rcd_obs_key must differ")
                self.observation_space = spaces.Dict({obs_key: inner, rcd_obs_key: box})

        # per-step state
        self._logits = np.zeros(self.n_actions)
        self._zeros = np.zeros(self.n_actions)
        self._r = np.full(self.n_actions, np.inf)
        self._mask = np.ones(self.n_actions, dtype=bool)
        self._dead_end = False
        self._prefix = np.inf
        self.episode_interventions = 0
        self.episode_masked = 0

    # ------------------------------------------------------------------ spec
    def _build_spec(self) -> Spec:
        u: Any = self.env.unwrapped
        if self._spec_source == "fixed":
            return self._spec_arg  # type: ignore[return-value]
        if self._spec_source == "env":
            if u.spec_name is None:
                raise InvalidArgumentError(f"{type(u).__name__}.spec_name is None: create the env with a spec or pass spec=")
            return _core.named_spec(u.spec_name, u.regions, self._variables, **u.spec_roles)
        regions = u.regions if self._spec_source == "text-env" else self._regions_arg
        return Spec(self._spec_arg, regions, self._variables)  # type: ignore[arg-type]

    def _spec_cache_key(self) -> Any:
        u: Any = self.env.unwrapped
        if self._spec_source == "env":
            return (u.spec_name, u.regions, u.spec_roles)
        if self._spec_source == "text-env":
            return u.regions
        return None

    def _set_spec(self, spec: Spec, key: Any) -> None:
        self.stl_spec = spec
        self.monitor = spec.monitor()
        self._spec_key = key

    def _refresh_spec(self) -> None:
        if self._spec_source in ("env", "text-env"):
            key = self._spec_cache_key()
            if self.monitor is None or key != self._spec_key:
                import copy

                self._set_spec(self._build_spec(), copy.deepcopy(key))
                return
        assert self.monitor is not None
        self.monitor.reset()

    # ------------------------------------------------------------- one step
    def _state(self, obs: Any) -> np.ndarray:
        if isinstance(self._state_fn, str):
            if self._state_fn == "obs":
                return np.asarray(obs, dtype=np.float64).ravel()
            return self.dynamics.current_state()
        return np.asarray(self._state_fn(self.env), dtype=np.float64)  # type: ignore[operator]

    def _score(self, state: np.ndarray) -> None:
        """Candidate robustness, mask and dead end of the state just reached."""
        monitor = self.monitor
        if self._sync is not None:
            self._sync()
        if self.horizon == 1:
            r = monitor.peek(self.dynamics.predict(state))
        else:
            r = _core.lookahead(self.dynamics, state, self.horizon, monitor.peek_sequences, self.margin)
        mask = r >= self.margin
        dead_end = np.count_nonzero(mask) == 0
        if dead_end:
            # the core's HCD dead-end rule: keep the most robust actions
            mask = np.isfinite(_core.hcd(self._zeros, r, self.margin))
        self._r, self._mask, self._dead_end = r, mask, dead_end

    def _observe(self, obs: Any) -> Any:
        if self.rcd_obs_key is None:
            return obs
        r = self._r.astype(np.float32)
        if isinstance(obs, dict):
            return {**obs, self.rcd_obs_key: r}
        return {self.obs_key: obs, self.rcd_obs_key: r}

    def _info(self, action: int, agent_action: int, intervened: bool, masked: bool) -> dict:
        return {
            "robustness": self._r,
            "mask": self._mask,
            "prefix_robustness": float(self._prefix),
            "dead_end": bool(self._dead_end),
            "action": int(action),
            "agent_action": int(agent_action),
            "intervened": bool(intervened),
            "masked": bool(masked),
        }

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._refresh_spec()
        state = self._state(obs)
        self._prefix = self.monitor.push(state)
        self._score(state)
        self.episode_interventions = 0
        self.episode_masked = 0
        info = dict(info)
        info["safedec"] = self._info(-1, -1, False, False)
        info["action_mask"] = self._mask.astype(np.int8)
        return self._observe(obs), info

    def step(self, action: Any):
        if self.monitor is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        agent_action = int(action)
        idx = agent_action - self._start
        if not 0 <= idx < self.n_actions:
            raise InvalidArgumentError(f"action {action!r} is not in {self.env.action_space}")
        masked = not bool(self._mask[idx])
        executed, intervened = agent_action, False
        if self.mode == "filter":
            logits = self._logits
            logits.fill(0.0)
            logits[idx] = 1.0
            d = _core.decode(logits, self._r, mode="filter", margin=self.margin, fallback=self._fallback, in_place=self._in_place)
            executed, intervened = d.action + self._start, d.intervened
        self.episode_interventions += intervened
        self.episode_masked += masked
        obs, reward, terminated, truncated, info = self.env.step(executed if executed != agent_action else action)
        state = self._state(obs)
        self._prefix = self.monitor.push(state)
        done = terminated or truncated
        if done:
            self._r = np.full(self.n_actions, np.inf)
            self._mask = np.ones(self.n_actions, dtype=bool)
            self._dead_end = False
        else:
            self._score(state)
        info = dict(info)
        sd_info = self._info(executed, agent_action, intervened, masked)
        if done:
            sd_info["satisfied"] = bool(self._prefix >= 0.0)
            sd_info["trajectory_robustness"] = float(self._prefix)
        info["safedec"] = sd_info
        info["action_mask"] = self._mask.astype(np.int8)
        return self._observe(obs), reward, terminated, truncated, info

    # ------------------------------------------------------------ accessors
    def action_masks(self) -> np.ndarray:
        """The actions allowed now, bool (A,) (sb3-contrib's ``MaskablePPO`` calls this)."""
        return self._mask

    def safedec_robustness(self) -> np.ndarray:
        """The candidates' robustness (A,) for the current state (what the agent decodes with)."""
        return self._r

    @property
    def robustness(self) -> np.ndarray:
        """The candidates' robustness (A,) for the current state."""
        return self._r

    @property
    def prefix_robustness(self) -> float:
        """Robustness of the executed trajectory so far."""
        return float(self._prefix)

    def __repr__(self) -> str:
        return f"<SafeDecWrapper mode={self.mode!r} horizon={self.horizon}{self.env}>"
