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

Composed with it, one concept each (as Gymnasium's ``RecordEpisodeStatistics`` and
``HumanRendering``): :class:`~safedec_env.observation.ShieldObservation` (the mask and robustness in a
``Dict`` observation, for RLlib, Tianshou or ``sb3.RCDPolicy``), :class:`~safedec_env.render.ShieldPanel`
(the robustness/mask panel beside the env's frame, in a window with ``render_mode="human"``); the
lifetime counts are :class:`~safedec_env.totals.LifetimeTotals` (``wrapper.totals``), and ``inf_value``
is :class:`~safedec_env.infinity.InfinityBound`.

After the last step of an episode nothing is constrained: ``robustness`` is
``+inf`` and the mask all True (the next call is ``reset``).

>>> import gymnasium as gym
>>> import safedec_env as sd
>>> env = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x_dot) < 0.3)",
...                         variables=("x", "x_dot", "theta", "theta_dot"),
...                         dynamics="simulate", mode="hcd")
>>> obs, info = env.reset(seed=0)
>>> sorted(info["safedec"])  # doctest: +NORMALIZE_WHITESPACE
['action', 'agent_action', 'cost_robustness', 'dead_end', 'enforced', 'intervened', 'lookahead', 'mask',
 'masked', 'prefix_robustness', 'robustness']
>>> masked = 0
>>> for _ in range(8):   # a naive agent that always pushes right
...     obs, reward, terminated, truncated, info = env.step(1)
...     masked += info["safedec"]["masked"]
...     assert info["safedec"]["action"] == 1 or info["safedec"]["intervened"]
>>> masked > 0, env.episode_masked == env.episode_interventions == masked
(True, True)

Arguments of ``SafeDecWrapper(env, spec, dynamics, *, config=None, state_fn=None, regions=None,
variables=None, env_mask="auto", inf_value=None, **options)``; every name of ``options`` is the
Shield's (``sd.Shield``), and ``config`` holds the same settings (options override it):

    env: the env; its action space must be ``Discrete``.
    spec: ``None`` or ``"env"``: the env's own named spec,
        ``sd.named_spec(u.spec_name, u.regions, **u.spec_roles)``, rebuilt
        at every reset (regions may change per episode); a text spec
        (parsed with ``regions`` and ``variables``); or an ``sd.Spec``.
    dynamics: ``None``: ``sd.Unicycle(actions=env.unwrapped.action_table)``
        if the env has an action table (with ``footprint=`` the env's
        ``safedec_footprint`` if it declares one, and ``friction=`` its
        ``safedec_contact_friction``); with a footprint, the
        obstacles are the env's ``safedec_obstacles()``, read after each
        reset (docs/wrap_your_env.md, "Contact"); ``"simulate"``: exact lookahead by
        simulation of the env itself (``safedec_env.dynamics``); anything
        :func:`~safedec_env.dynamics.as_dynamics` accepts (a Unicycle, a
        callable ``f(state, action)``, an object with ``predict``).
    mode: one of :data:`MODES` (default ``"hcd"``).
    state_fn: the state the spec is written over (its variables, shape
        (n,)), read after every reset and step: ``f(env)`` (one
        parameter of any name: the wrapped env); or a function whose
        parameters are named from :data:`STEP_ARGUMENTS` (``env``,
        ``obs``, ``reward``, ``terminated``, ``truncated``, ``info``,
        ``action``), given those parts of the step just taken by
        keyword (at reset: ``reward=0.0``, ``action=None``, the reset's
        ``obs`` and ``info``), e.g. ``lambda obs, reward: [obs // 12,
        obs % 12, reward == -100]`` sees CliffWalking's fall, which the
        env's state hides (it teleports back to the start); ``"obs"``
        (the flattened observation is the state); default: the env's
        ``safedec_state()``, else the simulator's state.
    regions: for a text spec: a dict of regions; ``None``: the env's
        ``regions`` attribute (re-read at each reset) if it has one;
        ``"env"``: ``unwrapped.regions`` read after each reset (the env
        may create it in ``reset``); or a function ``f(env) -> dict``
        called after each reset, whose regions that episode's spec is
        built over (regions drawn per episode, e.g. MiniGrid's lava).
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
    aggregate: for a model with K possible next states per action
        (``n_outcomes``, ``predict_outcomes``): ``"worst"`` (every outcome
        must be safe), ``"mean"`` or ``"quantile:Q"`` (``safedec_env.dynamics``).
    max_sequences: prune the lookahead to at most this many scored
        sequences per step (``info["safedec"]["lookahead"]`` reports the
        cost and whether the search was truncated).
    budget_ms: warn once (``sd.LookaheadBudgetWarning``) when a step's
        scoring takes longer than this.
    rule: ``"possible"`` (default: an action is kept while some
        continuation can still satisfy the spec, so a deadline that has
        not passed is no violation), ``"certain"`` (every continuation
        must) or ``"prefix"`` (the prefix as if the episode ended there).
    env_mask: the env's own action mask, ANDed with the safety mask (an
        action the env forbids is never executed, never the fallback,
        never in ``action_masks()``): ``"auto"`` (default) reads the
        env's ``action_masks()`` if it has one, else a Dict
        observation's ``"action_mask"``, else ``info["action_mask"]``
        when the info has it (Taxi's); ``"info"``, ``"method"``,
        ``"obs"`` / ``"obs:KEY"`` force one source; a function
        ``f(obs, info) -> mask`` (nonzero = allowed); ``None``: ignore it.
        The published ``info["action_mask"]`` is the combined mask.
    inf_value: ``None`` (default): a state with an infinite component
        is refused (robustness needs finite numbers); a bound ``B``:
        ``+inf``/``-inf`` in the state and in the predicted states
        become ``+B``/``-B`` (:class:`safedec_env.infinity.InfinityBound`).
        NaN is always refused.
    cost: what ``info["cost"]`` counts (Safety-Gymnasium's per-step
        cost, see ``docs/design/cost.md``): ``"onset"`` (default) 1.0 on
        the step at which the executed prefix's robustness drops below
        0 from at least 0 (the step that made the trajectory violate),
        ``"violated"`` 1.0 on every step whose prefix robustness is
        below 0. ``info["safedec"]["cost_robustness"]`` is the
        increase of the violation depth ``max(0, -prefix robustness)``
        at this step (never negative; for a ``G`` spec its sum over an
        episode is ``max(0, -trajectory robustness)``).
    margins, fault: per-action margins (instead of ``margin`` for all) and the
        model-fault rule ``(window, thresholds, radii)`` (``Shield``); ``margin="auto"``
        sets the fault rule from its measurement unless given.
    keep, kappa, novelty_cell: the ``hcd_keep`` / ``hcd_novel`` / ``rcd_keep`` modes'
        kept actions (default: the dynamics' no-op actions, ``end``), weight
        per visit and pose grid ``(metres, degrees)``; see ``sd.Shield``.
        ``margin="auto"`` sets the margin from the dynamics model's measured
        one-step error on this env (:mod:`safedec_env.calibration`; the
        measurement is ``self.margin_calibration``).
    ranges: declared variable ranges, a dict ``name -> (lo, hi)`` (a side
        ``None`` for unbounded), e.g. ``{"x": (-2.4, 2.4)}``: samples not
        yet seen keep each variable within its range, so the intervals of
        ``rule="possible"`` / ``"certain"`` are tighter (a deadline the
        ranges cannot meet is violated at once). Applied to every
        episode's spec (replacing an ``sd.Spec``'s own); a state outside its range raises one
        ``sd.RangeWarning`` an episode and is used as observed
        (``docs/design/intervals.md``).
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env import _core
from safedec_env._core import (
    COSTS, Decision, InvalidArgumentError, NonFiniteError, ShapeError, Shield, ShieldConfig, Spec, Unicycle,
)
from safedec_env.infinity import InfinityBound
from safedec_env.totals import LifetimeTotals
from safedec_env.wiring import (
    INFO, STEP_ARGUMENTS, EnvMask, FixedSpec, StateReading, dynamics_model, episode_obstacles, explain_state,
    not_discrete, refused_after, scoring_rule, shield_actions, spec_source,
)

__all__ = ["SafeDecWrapper", "MODES", "COSTS", "STEP_ARGUMENTS"]

#: The decoding modes, as the core spells them (``Shield``, ``decode``, ``safedec eval --modes``, CSV).
MODES = _core.MODES

#: Options that are their own wrappers now, and the wrapper that takes each.
_COMPOSED = {"mask_obs_key": "ShieldObservation", "rcd_obs_key": "ShieldObservation", "obs_key": "ShieldObservation",
             "render_mode": "ShieldPanel"}
#: What the wrapper derives from the env and its dynamics model (not options).
_DERIVED = ("n_actions", "in_place")


def _shield_options(config: Any, options: Mapping[str, Any]) -> Tuple[Optional[ShieldConfig], dict]:
    """``(config, options)``: ``config`` as an ``sd.ShieldConfig`` (or None), and the keyword options that
    update it; a mapping given as ``config`` joins the options (``options`` over it)."""
    for name in options:
        if name in _COMPOSED:
            raise TypeError(
                f"SafeDecWrapper({name}=...) is a wrapper of its own: sd.{_COMPOSED[name]}(SafeDecWrapper(env, spec, ...), "
                f"{name}=...)"
            )
        if name in _DERIVED:
            raise TypeError(f"SafeDecWrapper derives {name} from the env and its dynamics model: do not pass it")
    if config is None or isinstance(config, ShieldConfig):
        return config, dict(options)
    if isinstance(config, Mapping):
        return None, {**config, **options}
    raise TypeError(f"config must be an sd.ShieldConfig or a mapping of the Shield's settings, got {type(config).__name__}")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating))


def _shield_config(schema: Optional[ShieldConfig], options: dict, env: gym.Env, dynamics: Any, native: bool, pose: Any,
                   spec_source: Any, state_fn: Any) -> Tuple[ShieldConfig, Any]:
    """The shield's settings (``schema`` updated by ``options``), checked by the core for the env's actions and
    the model's ``pose`` before any episode's spec exists; with a margin that is not a number (``"auto"``,
    ``"auto:Q"`` or a calibration object), the measured margin (and fault rule, unless one is given) and the
    measurement (:mod:`safedec_env.calibration`), else None."""
    space = env.action_space
    # values go to the config as given (no int()/float(): the core refuses horizon=2.9); actions move to its 0..A-1
    margin = options.pop("margin", None)
    if margin is not None and _is_number(margin):
        options["margin"] = margin
    options.update((k, v) for k, v in shield_actions(options, int(space.start), space).items() if v is not None)
    in_place = getattr(dynamics, "in_place_actions", None)
    if not native and in_place is not None:
        options["in_place"] = list(in_place)
    settings = schema.replace(**options) if schema is not None else ShieldConfig(**options)
    settings.validate(int(space.n), pose)
    if margin is None or _is_number(margin):
        return settings, None
    from safedec_env.calibration import resolve_margin

    calibration = resolve_margin(margin, env, dynamics, spec_source.build, state_fn)
    fault = getattr(calibration, "fault", None) if settings.to_dict()["fault"] is None else None
    settings = settings.replace(margin=calibration.margin, **({} if fault is None else {"fault": fault}))
    settings.validate(int(space.n), pose)
    return settings, calibration


class SafeDecWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Enforce or monitor an STL spec on a ``Discrete``-action env (the module docstring says what it
    publishes and every argument).

    >>> import gymnasium as gym
    >>> from safedec_env.wrapper import SafeDecWrapper
    >>> SafeDecWrapper(gym.make("Pendulum-v1"), spec="G true", dynamics=lambda s, a: s)
    Traceback (most recent call last):
    ...
    TypeError: SafeDecWrapper needs a Discrete action space (one candidate state per action), got Box(-2.0, 2.0, (1,), float32); discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction
    >>> SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", dynamics="simulate", mode="monitor")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    safedec_env._core.InvalidArgumentError: unknown decoding mode `monitor` (every mode monitors the spec; "unconstrained" is the one that enforces nothing); allowed: "unconstrained", ...
    """

    def __init__(
        self,
        env: gym.Env,
        spec: Union[None, str, Spec] = None,
        dynamics: Any = None,
        *,
        config: Union[None, ShieldConfig, Mapping[str, Any]] = None,
        state_fn: Union[None, str, Callable[..., Any]] = None,
        regions: Union[None, str, Mapping[str, Any], Callable[[gym.Env], Any]] = None,
        variables: Optional[Sequence[str]] = None,
        env_mask: Any = "auto",
        inf_value: Optional[float] = None,
        **options: Any,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, spec=spec, dynamics=dynamics, config=config, state_fn=state_fn, regions=regions, variables=variables,
            env_mask=env_mask, inf_value=inf_value, **options,
        )
        gym.Wrapper.__init__(self, env)
        schema, options = _shield_options(config, options)
        space = env.action_space
        if not isinstance(space, spaces.Discrete):
            raise TypeError(not_discrete(space))
        bound = None if inf_value is None else InfinityBound(inf_value)
        self.inf_value = None if bound is None else bound.bound
        self.n_actions, self._start = int(space.n), int(space.start)
        self.dynamics = dynamics_model(env, dynamics, self.n_actions, self._start)
        self._obstacles: Optional[list] = None  # the scene the shield's footprint was last given
        native = isinstance(self.dynamics, Unicycle)
        # A Python model is handed to the shield each step; the core's unicycle lives inside it.
        self._model = None if native else self.dynamics
        self._sync = getattr(self.dynamics, "sync", None)
        reading = StateReading(env, state_fn, self.dynamics, self._model, bound)
        self._reading, self._state_of, self._step_sink = reading, reading.state_of, reading.step_sink
        self._model, self._obs_is_state, self._env_state = reading.model, reading.obs_is_state, reading.env_state
        #: The state the shield last observed (after a reset or a step; None before the first reset).
        self.shield_state: Any = None
        self._spec_source = spec_source(env, spec, regions, variables)
        # what the model declares of its state (novelty, fault rule), else the pose= option
        pose, given_pose = getattr(self.dynamics, "pose", None), options.pop("pose", None)
        pose = given_pose if pose is None else pose
        #: what the shield reads positions and headings with (``sd.Pose``): the model's own, else ``pose=``; or None
        self.pose = pose
        settings, calibration = _shield_config(schema, options, env, self.dynamics, native, pose, self._spec_source, state_fn)
        #: the shield's settings (``sd.ShieldConfig``): every episode's Shield is built from them
        self.shield_config = settings
        #: the measurement behind ``margin="auto"`` (:mod:`safedec_env.calibration`), else None
        self.margin_calibration = calibration
        self._settings = settings.to_dict()
        self._shield_kwargs = dict(config=settings, dynamics=self.dynamics if native else None,
                                   **({} if native else {"n_actions": self.n_actions, "pose": pose}))
        self.cost = self._settings["cost"]
        self._one_step = self._settings["horizon"] == 1
        self._set_scoring()
        self.shield: Optional[Shield] = None
        self._spec_key: Any = None
        if isinstance(self._spec_source, FixedSpec):
            self.shield = Shield(self._spec_source.spec, **self._shield_kwargs)
        self._env_mask = EnvMask(env, env_mask)
        self._mask_source = self._env_mask.source
        #: Counts over every finished or abandoned episode of this wrapper (``masked_action_count`` reads them).
        self.totals = LifetimeTotals()
        self._banked = True
        #: why the wrapper refuses to step until reset() (not reset yet, or a step or reset raised), else None
        self._failed: Optional[str] = "call reset() before step() or decide()"

    env_mask_key = property(lambda self: self._env_mask.key, doc="The key of the env's own mask in a Dict observation.")

    # ------------------------------------------------------------------ settings, as the core holds them
    mode = property(lambda self: self.shield_config.label, doc="The mode with its options (``ShieldConfig.label``).")
    margin = property(lambda self: self._settings["margin"])
    alpha = property(lambda self: self._settings["alpha"])
    beta = property(lambda self: self._settings["beta"])
    horizon = property(lambda self: self._settings["horizon"])

    stl_spec = property(lambda self: None if self.shield is None else self.shield.spec, doc="The spec of the current episode.")
    monitor = property(lambda self: None if self.shield is None else self.shield.monitor,
                       doc="A copy of the current episode's monitor (the executed prefix).")

    # ------------------------------------------------------------------ episode
    _scores = property(lambda self: None if self.shield is None else self.shield.last_scores,
                       doc="The scores of the state just reached (None before the first reset).")

    def _set_scoring(self) -> None:
        self._scoring, fixed = scoring_rule(self._model, self._sync, self._one_step, self.n_actions)
        start = {"start": self._start} if self._start else {}
        # Shield.observe's keyword arguments on a step, and on the last step of an episode
        self._observe_kwargs = {**fixed, **start}
        self._finish_kwargs = {"finished": True, **start}

    def _observe(self, obs: Any, info: Any, finished: bool, stepped: bool = True) -> None:
        """Score the state after a reset or a step, and write the step's record into ``info``."""
        # the handlers only explain a failure (they re-raise); the happy path pays nothing for them
        try:
            state = self.shield_state = obs if self._obs_is_state else self._env_state() if self._env_state is not None else self._state_of(obs)
        except Exception as exc:
            explained = self._reading.explain(self.env, exc)
            if explained is exc:
                raise
            raise explained from exc
        try:
            # only the arguments that differ from observe's defaults: keyword parsing is a good part of a step
            if finished:
                kwargs = self._finish_kwargs
            elif self._scoring is None and self._mask_source is None:
                kwargs = self._observe_kwargs
            else:
                if self._scoring is None:
                    kwargs = self._observe_kwargs
                else:
                    kwargs = self._scoring(state)
                    if self._observe_kwargs:
                        kwargs = {**self._observe_kwargs, **kwargs}
                source = self._mask_source
                if source is not None:
                    allowed = info.get("action_mask") if source is INFO else self._env_mask.read(obs, info)
                    kwargs = {**kwargs, "allowed": allowed}
            if not stepped:
                kwargs = {**kwargs, "stepped": False}
            self.shield.observe(state, info=info, **kwargs)  # type: ignore[union-attr]
        except (ShapeError, NonFiniteError, TypeError, ValueError) as exc:
            explain_state(self, state, exc)
            raise

    def _bank(self) -> None:
        """Add the episode that ends (or is abandoned by a reset) to :attr:`totals`, once."""
        if not self._banked and self.shield is not None:
            self.totals.add(self.shield.episode)
            self._banked = True

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        self._bank()
        # until this reset has observed its state, a failure below leaves the wrapper unusable (as a failed step does)
        self._failed = "the last reset() raised: call reset() again"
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
        if self._step_sink is not None:
            self._step_sink.step = (0.0, False, False, info, None)
        if type(info) is not dict:  # the shield writes its record into a dict
            info = dict(info)
        if getattr(self.dynamics, "begin_episode", None) is not None:  # a simulator checks its restores anew
            self.dynamics.begin_episode()
        obstacles = episode_obstacles(u, self.dynamics)
        if obstacles is not None and obstacles != self._obstacles:  # a scene drawn per episode
            self.shield.set_obstacles(obstacles)
            self._obstacles = obstacles
        self._observe(obs, info, False, stepped=False)
        # a CallableDynamics learns at its first prediction whether f is vectorised: decide again
        self._set_scoring()
        self._banked = False
        self._failed = None
        return obs, info

    def decide(self, logits: Any, greedy: bool = True, seed: Any = None, uniforms: Any = None) -> Decision:
        """Decode the agent's logits (A,) under the wrapper's mode (``Shield.decide``); ``step(decision.action +
        action_space.start)`` executes it as decided. ``seed``: an int, a numpy Generator (three uniforms are
        drawn from it) or None; or ``uniforms``: those three uniforms in [0, 1), drawn ahead."""
        if self._failed is not None:
            raise gym.error.ResetNeeded(self._failed)
        if self.shield is None or self._scores is None:
            raise gym.error.ResetNeeded("call reset() before decide()")
        return self.shield.decide(logits, greedy, seed, uniforms)  # positional: cheaper to parse, once per step

    def step(self, action: Any):
        if self._failed is not None:
            raise gym.error.ResetNeeded(self._failed)
        index = int(action) - self._start
        if not 0 <= index < self.n_actions:
            raise InvalidArgumentError(f"action {action!r} is not in {self.env.action_space}")
        try:
            d = self.shield.act(index)
            executed = action if d.action == index else d.action + self._start
            obs, reward, terminated, truncated, info = self.env.step(executed)
            if self._step_sink is not None:
                self._step_sink.step = (reward, terminated, truncated, info, executed)
            if type(info) is not dict:  # the shield writes its record into a dict
                info = dict(info)
            # info["safedec"], info["action_mask"] and the safety cost info["cost"] (docs/design/cost.md),
            # written by the shield into the env's info dict, as Gymnasium's own wrappers do
            self._observe(obs, info, terminated or truncated)
            return obs, reward, terminated, truncated, info
        except BaseException as exc:
            # the env and the shield's trace may disagree by a step: only reset() is accepted
            self._failed = refused_after(exc)
            raise

    def episode_statistics(self) -> dict:
        """The current episode's safety statistics (delivered in the final step's ``info["safedec"]["episode"]``):
        ``steps``, ``interventions``, ``masked``, ``dead_ends`` (the shield's counts), ``satisfied`` and
        ``trajectory_robustness`` (of the executed prefix so far), ``cost`` and ``cost_robustness`` (sums of
        the per-step costs)."""
        return Shield.empty_episode() if self.shield is None else self.shield.episode  # the core's record, as is

    def _episode_count(self, name: str) -> int:
        return 0 if self.shield is None else self.shield.episode[name]

    episode_interventions = property(lambda self: self._episode_count("interventions"),
                                     doc="Steps of the current episode whose executed action was not the agent's.")
    episode_masked = property(lambda self: self._episode_count("masked"),
                              doc="Steps of the current episode whose agent action was outside the mask.")
    total_interventions = property(
        lambda self: self.totals["interventions"] + (0 if self._banked else self.episode_interventions),
        doc="Interventions over this wrapper's life (every episode, the current one included).")
    total_masked = property(lambda self: self.totals["masked"] + (0 if self._banked else self.episode_masked),
                            doc="Masked actions executed over this wrapper's life (every episode, the current one included).")

    # ------------------------------------------------------------------ accessors
    def action_masks(self) -> np.ndarray:
        """The actions allowed now, bool (A,) (sb3-contrib's ``MaskablePPO`` calls this)."""
        if self._scores is None:
            return np.ones(self.n_actions, dtype=bool)
        return self._scores.mask

    def safedec_robustness(self) -> np.ndarray:
        """The candidates' robustness (A,) for the current state (what the agent decodes with)."""
        return self.robustness

    def safedec_decide(self, logits: Any, greedy: bool = True, seed: Any = None, uniforms: Any = None) -> Decision:
        """:meth:`decide` under a name vector envs can call (``env_method("safedec_decide", ...)``)."""
        return self.decide(logits, greedy=greedy, seed=seed, uniforms=uniforms)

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
