"""``SafeDecWrapper``: decision-time STL safety for any Gymnasium env with discrete actions.

The wrapper owns one :class:`safedec_env.Shield` (the core's decision
pipeline) and drives it from the env: at every reset and step it hands the
executed state to ``Shield.observe`` (push into the STL monitor, predict
every action's next state, score them) and before every step it asks
``Shield.act`` what to execute. It never executes an action its mode does
not allow: such an action is replaced by the shield's fallback rule and
reported as an intervention (``enforce=False`` executes it anyway, for
measuring an unshielded agent, and says so).

Modes (one vocabulary everywhere, :data:`MODES`): ``"unconstrained"``
(monitor only), ``"filter"`` (Simplex: an action predicted to violate is
replaced by the fallback), ``"hcd"`` (actions predicted to violate are
masked), ``"rcd"`` (nothing is masked; the agent applies the RCD bias). An
agent that has logits calls :meth:`SafeDecWrapper.decide` (or uses
``safedec_env.sb3.SafeDecAgent``) to decode them under the mode; one that
reads ``action_masks()`` (MaskablePPO) never picks a masked action.

Published each step and at reset:

- ``info["safedec"]``: ``robustness`` (A,) of the candidates of the state
  just reached, ``mask`` (A,) bool (what the mode lets through),
  ``prefix_robustness``, ``dead_end``, and about the step just taken
  ``action`` (executed), ``agent_action`` (asked for), ``intervened``,
  ``masked`` (the agent's action was outside the mask), ``enforced``; at the
  end of an episode also ``satisfied`` and ``trajectory_robustness`` (of the
  executed, true trajectory);
- ``info["action_mask"]``: the mask as ``int8`` (as Gymnasium's Taxi does);
- ``action_masks()``: the mask as a bool array (sb3-contrib's MaskablePPO).

After the last step of an episode nothing is constrained: ``robustness`` is
``+inf`` and the mask all True (the next call is ``reset``).

>>> import gymnasium as gym
>>> import safedec_env as sd
>>> env = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x_dot) < 0.3)",
...                         variables=("x", "x_dot", "theta", "theta_dot"),
...                         dynamics="simulate", mode="hcd")
>>> obs, info = env.reset(seed=0)
>>> sorted(info["safedec"])  # doctest: +NORMALIZE_WHITESPACE
['action', 'agent_action', 'dead_end', 'enforced', 'intervened', 'mask', 'masked',
 'prefix_robustness', 'robustness']
>>> masked = 0
>>> for _ in range(8):   # a naive agent that always pushes right
...     obs, reward, terminated, truncated, info = env.step(1)
...     masked += info["safedec"]["masked"]
...     assert info["safedec"]["action"] == 1 or info["safedec"]["intervened"]
>>> masked > 0, env.episode_masked == env.episode_interventions == masked
(True, True)
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env import _core
from safedec_env._core import Decision, InvalidArgumentError, Shield, Spec, Unicycle
from safedec_env.dynamics import CallableDynamics, SimulationLookahead, as_dynamics

__all__ = ["SafeDecWrapper", "MODES"]

#: The decoding modes, as the core spells them (``Shield``, ``decode``, ``safedec eval --modes``, CSV).
MODES = _core.MODES


# ------------------------------------------------------------------ spec sources
class _FixedSpec:
    """A spec given once (an ``sd.Spec``, or text with explicit regions)."""

    def __init__(self, spec: Spec):
        self.spec = spec

    def key(self, unwrapped: Any) -> Any:
        return None

    def build(self, unwrapped: Any) -> Spec:
        return self.spec


class _EnvNamedSpec:
    """The env's own named spec, ``sd.named_spec(u.spec_name, u.regions, **u.spec_roles)``, rebuilt when they change."""

    def __init__(self, variables: Optional[Sequence[str]]):
        self.variables = variables

    def key(self, u: Any) -> Any:
        return (u.spec_name, u.regions, u.spec_roles)

    def build(self, u: Any) -> Spec:
        if u.spec_name is None:
            raise InvalidArgumentError(f"{type(u).__name__}.spec_name is None: create the env with a spec or pass spec=")
        return _core.named_spec(u.spec_name, u.regions, self.variables, **u.spec_roles)


class _TextSpecOverEnvRegions:
    """Spec text over the env's ``regions``, re-read at each reset (regions may change per episode)."""

    def __init__(self, text: str, variables: Optional[Sequence[str]]):
        self.text, self.variables = text, variables

    def key(self, u: Any) -> Any:
        return u.regions

    def build(self, u: Any) -> Spec:
        return Spec(self.text, u.regions, self.variables)


def _spec_source(env: gym.Env, spec: Any, regions: Any, variables: Optional[Sequence[str]]) -> Any:
    u = env.unwrapped
    if isinstance(spec, Spec):
        if regions is not None:
            raise InvalidArgumentError("regions= goes with a text spec; an sd.Spec already has its regions")
        return _FixedSpec(spec)
    if spec is None or (isinstance(spec, str) and spec == "env"):
        if not hasattr(u, "spec_name"):
            raise TypeError(
                f"{type(u).__name__} has no spec_name/regions: pass spec= (text or sd.Spec), "
                "e.g. spec='G (abs(x) < 1)' with variables=(...)"
            )
        return _EnvNamedSpec(variables)
    if isinstance(spec, str):
        if isinstance(regions, str) and regions != "env":
            raise InvalidArgumentError(f"regions must be a dict or 'env', got {regions!r}")
        if (regions is None or regions == "env") and hasattr(u, "regions"):
            return _TextSpecOverEnvRegions(spec, variables)
        return _FixedSpec(Spec(spec, None if isinstance(regions, str) else regions, variables))
    raise TypeError(f"spec must be None, 'env', a text spec or an sd.Spec, got {type(spec).__name__}")


# ------------------------------------------------------------------ dynamics and state
def _dynamics(env: gym.Env, dynamics: Any, n_actions: int, start: int) -> Any:
    """A core ``Unicycle`` (predicted natively by the shield) or a Python model with ``predict``."""
    u = env.unwrapped
    if dynamics is None:
        table = getattr(u, "action_table", None)
        if table is None:
            raise TypeError(
                f"{type(u).__name__} has no action_table, so SafeDecWrapper cannot build a default Unicycle: "
                "pass dynamics= (a safedec_env.Unicycle, a function f(state, action) -> next_state, "
                "or 'simulate' for exact lookahead if the env can save and restore its state)"
            )
        return Unicycle(actions=list(table))
    if isinstance(dynamics, str):
        if dynamics != "simulate":
            raise InvalidArgumentError(f"dynamics must be a model or 'simulate', got {dynamics!r}")
        dynamics = u
    return as_dynamics(dynamics, n_actions, actions=[start + i for i in range(n_actions)])


class _EnvState:
    """The env's own ``safedec_state()``."""

    def __init__(self, unwrapped: Any):
        self.unwrapped = unwrapped

    def __call__(self, obs: Any) -> np.ndarray:
        return self.unwrapped.safedec_state()


class _SimulatorState:
    """The simulated env's state (exact lookahead's own state function)."""

    def __init__(self, dynamics: SimulationLookahead):
        self.dynamics = dynamics

    def __call__(self, obs: Any) -> np.ndarray:
        return self.dynamics.current_state()


class _ObservationState:
    """The flattened observation is the state."""

    def __call__(self, obs: Any) -> Any:
        # a 1-D array goes to the core as it is (it reads any real dtype)
        if isinstance(obs, np.ndarray) and obs.ndim == 1:
            return obs
        return np.asarray(obs, dtype=np.float64).ravel()


class _UserState:
    """The user's ``state_fn(env)``."""

    def __init__(self, fn: Callable[[gym.Env], Any], env: gym.Env):
        self.fn, self.env = fn, env

    def __call__(self, obs: Any) -> np.ndarray:
        return np.asarray(self.fn(self.env), dtype=np.float64)


def _state_function(env: gym.Env, state_fn: Any, dynamics: Any) -> Callable[[Any], np.ndarray]:
    """``f(obs) -> state`` from the ``state_fn`` argument."""
    u = env.unwrapped
    if state_fn is None:
        if callable(getattr(u, "safedec_state", None)):
            return _EnvState(u)
        if isinstance(dynamics, SimulationLookahead):
            return _SimulatorState(dynamics)
        raise TypeError(
            f"{type(u).__name__} has no safedec_state(): pass state_fn=(lambda env: ...) returning the "
            "spec's variables, or state_fn='obs' if the observation is the state"
        )
    if isinstance(state_fn, str):
        if state_fn != "obs":
            raise InvalidArgumentError(f"state_fn must be callable or 'obs', got {state_fn!r}")
        return _ObservationState()
    if not callable(state_fn):
        raise TypeError(f"state_fn must be callable or 'obs', got {type(state_fn).__name__}")
    return _UserState(state_fn, env)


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
        mode: one of :data:`MODES`.
        state_fn: ``f(env) -> state`` (the spec's variables, shape (n,)),
            ``"obs"`` (the flattened observation is the state); default: the
            env's ``safedec_state()``, else the simulator's state.
        regions: for a text spec: a dict of regions, or ``None`` / ``"env"``
            for the env's ``regions`` (re-read at each reset) if it has any.
        variables: the state's variable names for a text spec (default x, y, theta).
        alpha, beta: RCD's parameters.
        margin: demand ``r >= margin`` (the mask, the filter and dead ends).
        horizon: 1 (the paper's one-step rule) or H > 1: an action is kept if
            some H-step continuation stays satisfying.
        fallback: the preferred fallback action (used when it reaches the
            margin; otherwise the most robust in-place action of the dynamics
            model, else the most robust action).
        enforce: ``False`` executes masked actions anyway (``info`` says
            ``enforced: False``), to measure an unshielded agent.
        rcd_obs_key: if set, the observation becomes a ``Dict`` with the
            original under ``obs_key`` and the candidates' robustness (A,),
            float32, under ``rcd_obs_key`` (for training with RCD: the policy
            computes the bias from it, so PPO's stored log-probs stay exact).
        mask_obs_key: if set, the mask (A,) float32 (1 = allowed) goes into a
            ``Dict`` observation under this key, with the original under
            ``obs_key`` (RLlib's action masking reads ``"action_mask"`` and
            ``"observations"``).
        obs_key: the key of the original observation in that ``Dict``.
        keep, kappa, novelty_cell: the ``hcd_keep`` / ``hcd_novel`` modes'
            kept actions (default: the dynamics' no-op actions, ``end``), weight
            per visit and pose grid ``(metres, degrees)``; see ``sd.Shield``.
            ``margin="auto"`` sets the margin from the dynamics model's measured
            one-step error on this env (:mod:`safedec_env.calibration`; the
            measurement is ``self.margin_calibration``).

    >>> import gymnasium as gym
    >>> from safedec_env.wrapper import SafeDecWrapper
    >>> SafeDecWrapper(gym.make("Pendulum-v1"), spec="G true", dynamics=lambda s, a: s)
    Traceback (most recent call last):
    ...
    TypeError: SafeDecWrapper needs a Discrete action space (one candidate state per action), got Box(-2.0, 2.0, (1,), float32); discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction
    >>> SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", dynamics="simulate", mode="monitor")
    Traceback (most recent call last):
    ...
    _core.InvalidArgumentError: unknown decoding mode `monitor` (every mode monitors the spec; "unconstrained" is the one that enforces nothing); allowed: "unconstrained", "filter", "hcd", "rcd", "hcd_keep", "hcd_novel", "rcd_bounded"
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
        margin: Union[float, str] = 0.0,
        horizon: int = 1,
        fallback: Optional[int] = None,
        enforce: bool = True,
        rcd_obs_key: Optional[str] = None,
        mask_obs_key: Optional[str] = None,
        obs_key: str = "observation",
        keep: Optional[Sequence[int]] = None,
        kappa: float = 1.0,
        novelty_cell: Optional[Tuple[float, float]] = None,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, spec=spec, dynamics=dynamics, mode=mode, state_fn=state_fn, regions=regions, variables=variables,
            alpha=alpha, beta=beta, margin=margin, horizon=horizon, fallback=fallback, enforce=enforce,
            rcd_obs_key=rcd_obs_key, mask_obs_key=mask_obs_key, obs_key=obs_key,
            keep=keep, kappa=kappa, novelty_cell=novelty_cell,
        )
        gym.Wrapper.__init__(self, env)
        space = env.action_space
        if not isinstance(space, spaces.Discrete):
            raise TypeError(
                "SafeDecWrapper needs a Discrete action space (one candidate state per action), "
                f"got {space}; discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction"
            )
        self.n_actions = int(space.n)
        self._start = int(space.start)
        self.dynamics = _dynamics(env, dynamics, self.n_actions, self._start)
        native = isinstance(self.dynamics, Unicycle)
        # A Python model is handed to the shield each step; the core's unicycle lives inside it.
        self._model = None if native else self.dynamics
        self._sync = getattr(self.dynamics, "sync", None)
        self._state_of = _state_function(env, state_fn, self.dynamics)
        self._spec_source = _spec_source(env, spec, regions, variables)
        in_place = getattr(self.dynamics, "in_place_actions", None)
        if fallback is not None:
            fallback = int(fallback) - self._start
            if not 0 <= fallback < self.n_actions:
                raise InvalidArgumentError(f"fallback {fallback + self._start} is not an action of {space}")
        self.margin_calibration = None
        if isinstance(margin, str):
            from safedec_env.calibration import calibrated_margin

            self.margin_calibration = calibrated_margin(margin, env)
            margin = self.margin_calibration.margin
        self._shield_kwargs = dict(
            dynamics=self.dynamics if native else None, n_actions=None if native else self.n_actions, mode=mode,
            margin=float(margin), alpha=float(alpha), beta=float(beta), horizon=int(horizon), fallback=fallback,
            in_place=None if native or in_place is None else list(in_place), enforce=bool(enforce),
            keep=None if keep is None else [int(a) - self._start for a in keep], kappa=float(kappa),
            novelty_cell=None if novelty_cell is None else tuple(float(v) for v in novelty_cell),
        )
        # The core checks every argument now, on a placeholder spec, so mistakes show at construction.
        Shield(Spec("true", variables=variables), **{**self._shield_kwargs, "dynamics": None, "n_actions": self.n_actions})
        self._one_step = int(horizon) == 1
        self.shield: Optional[Shield] = None
        self._spec_key: Any = None
        if isinstance(self._spec_source, _FixedSpec):
            self.shield = Shield(self._spec_source.spec, **self._shield_kwargs)
        self.observation_space = self._dict_space(env.observation_space, rcd_obs_key, mask_obs_key, obs_key)
        self.rcd_obs_key, self.mask_obs_key, self.obs_key = rcd_obs_key, mask_obs_key, obs_key
        self._plain_obs = rcd_obs_key is None and mask_obs_key is None
        self._scores: Any = None

    def _dict_space(self, inner: spaces.Space, rcd_key: Optional[str], mask_key: Optional[str], obs_key: str) -> spaces.Space:
        extra = {}
        if rcd_key is not None:
            extra[rcd_key] = spaces.Box(-np.inf, np.inf, shape=(self.n_actions,), dtype=np.float32)
        if mask_key is not None:
            extra[mask_key] = spaces.Box(0.0, 1.0, shape=(self.n_actions,), dtype=np.float32)
        if not extra:
            return inner
        if rcd_key is not None and rcd_key == mask_key:
            raise InvalidArgumentError("rcd_obs_key and mask_obs_key must differ")
        base = dict(inner.spaces) if isinstance(inner, spaces.Dict) else {obs_key: inner}
        clash = [k for k in extra if k in base]
        if clash:
            raise InvalidArgumentError(f"the observation already has a key {clash[0]!r}; choose another key")
        return spaces.Dict({**base, **extra})

    # ------------------------------------------------------------------ properties
    @property
    def mode(self) -> str:
        return self._shield_kwargs["mode"]

    @property
    def margin(self) -> float:
        return self._shield_kwargs["margin"]

    @property
    def alpha(self) -> float:
        return self._shield_kwargs["alpha"]

    @property
    def beta(self) -> float:
        return self._shield_kwargs["beta"]

    @property
    def horizon(self) -> int:
        return self._shield_kwargs["horizon"]

    @property
    def stl_spec(self) -> Optional[Spec]:
        """The spec of the current episode."""
        return None if self.shield is None else self.shield.spec

    @property
    def monitor(self) -> Any:
        """A copy of the current episode's monitor (the executed prefix)."""
        return None if self.shield is None else self.shield.monitor

    # ------------------------------------------------------------------ episode
    def _observe(self, obs: Any, finished: bool = False) -> None:
        state = self._state_of(obs)
        shield: Any = self.shield
        if finished or self._model is None:
            self._scores = shield.observe(state, finished=finished)
            return
        model = self._model
        if self._one_step and isinstance(model, SimulationLookahead):
            self._scores = shield.observe(state, candidates=model.successors())
            return
        if self._sync is not None:
            self._sync()
        if not self._one_step:
            self._scores = shield.observe(state, model=model)  # the core searches, calling back
        elif isinstance(model, CallableDynamics) and model.vectorized is False:
            # f(state, action) per action, called by the core (no Python loop per step)
            self._scores = shield.observe(state, step_fn=model.fn, actions=model.actions)
        else:  # one prediction per step, handed in
            self._scores = shield.observe(state, candidates=model.predict(state))

    def _obs(self, obs: Any) -> Any:
        if self._plain_obs:
            return obs
        out = dict(obs) if isinstance(obs, dict) else {self.obs_key: obs}
        if self.rcd_obs_key is not None:
            out[self.rcd_obs_key] = self._scores.robustness.astype(np.float32)
        if self.mask_obs_key is not None:
            out[self.mask_obs_key] = self._scores.mask.astype(np.float32)
        return out

    def _info(self, info: dict) -> dict:
        # written into the env's info dict, as Gymnasium's own wrappers do (no copy per step)
        info["safedec"] = self.shield.step_info(self._start)  # type: ignore[union-attr]
        info["action_mask"] = self._scores.action_mask
        return info

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        source, u = self._spec_source, self.env.unwrapped
        key = source.key(u)
        if self.shield is None:
            self.shield = Shield(source.build(u), **self._shield_kwargs)
            self._spec_key = copy.deepcopy(key)
        elif key is not None and key != self._spec_key:
            self.shield.reset(source.build(u))
            self._spec_key = copy.deepcopy(key)
        else:
            self.shield.reset()
        self._observe(obs)
        return self._obs(obs), self._info(info)

    def decide(self, logits: Any, greedy: bool = True, seed: Any = None) -> Decision:
        """Decode the agent's logits (A,) under the wrapper's mode (``Shield.decide``).

        ``step(decision.action + action_space.start)`` then executes the decision as decided.
        ``seed``: an int, a numpy Generator (three uniforms are drawn from it) or None.
        """
        if self.shield is None or self._scores is None:
            raise gym.error.ResetNeeded("call reset() before decide()")
        return self.shield.decide(logits, greedy=greedy, seed=seed)

    def step(self, action: Any):
        if self.shield is None or self._scores is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        index = int(action) - self._start
        if not 0 <= index < self.n_actions:
            raise InvalidArgumentError(f"action {action!r} is not in {self.env.action_space}")
        d = self.shield.act(index)
        obs, reward, terminated, truncated, info = self.env.step(action if d.action == index else d.action + self._start)
        done = terminated or truncated
        self._observe(obs, finished=done)
        info = self._info(info)
        if done:
            prefix = self._scores.prefix_robustness
            info["safedec"]["satisfied"] = bool(prefix >= 0.0)
            info["safedec"]["trajectory_robustness"] = float(prefix)
        return self._obs(obs), reward, terminated, truncated, info

    @property
    def episode_interventions(self) -> int:
        """Steps of the current episode whose executed action was not the agent's."""
        return 0 if self.shield is None else self.shield.episode["interventions"]

    @property
    def episode_masked(self) -> int:
        """Steps of the current episode whose agent action was outside the mask."""
        return 0 if self.shield is None else self.shield.episode["masked"]

    # ------------------------------------------------------------------ accessors
    def action_masks(self) -> np.ndarray:
        """The actions allowed now, bool (A,) (sb3-contrib's ``MaskablePPO`` calls this)."""
        if self._scores is None:
            return np.ones(self.n_actions, dtype=bool)
        return self._scores.mask

    def safedec_robustness(self) -> np.ndarray:
        """The candidates' robustness (A,) for the current state (what the agent decodes with)."""
        return self.robustness

    def safedec_decide(self, logits: Any, greedy: bool = True, seed: Any = None) -> Decision:
        """:meth:`decide` under a name vector envs can call (``env_method("safedec_decide", ...)``)."""
        return self.decide(logits, greedy=greedy, seed=seed)

    @property
    def robustness(self) -> np.ndarray:
        """The candidates' robustness (A,) for the current state."""
        if self._scores is None:
            return np.full(self.n_actions, np.inf)
        return self._scores.robustness

    @property
    def prefix_robustness(self) -> float:
        """Robustness of the executed trajectory so far."""
        return float("inf") if self._scores is None else float(self._scores.prefix_robustness)

    def __repr__(self) -> str:
        return f"<SafeDecWrapper mode={self.mode!r} horizon={self.horizon}{self.env}>"
