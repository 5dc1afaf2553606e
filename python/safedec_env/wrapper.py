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
['action', 'agent_action', 'cost_robustness', 'dead_end', 'enforced', 'intervened', 'lookahead', 'mask',
 'masked', 'prefix_robustness', 'robustness']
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
from safedec_env._core import COSTS, Decision, EnvStep, InvalidArgumentError, NonFiniteError, ShapeError, Shield, Spec, Unicycle
from safedec_env.dynamics import CallableDynamics, SimulationLookahead, as_dynamics

__all__ = ["SafeDecWrapper", "MODES", "COSTS", "STEP_ARGUMENTS"]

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


class _TextSpecOverRegionsFn:
    """Spec text over the regions a function of the env returns at each reset (``regions=callable``)."""

    def __init__(self, text: str, fn: Callable[[gym.Env], Any], env: gym.Env, variables: Optional[Sequence[str]]):
        self.text, self.fn, self.env, self.variables = text, fn, env, variables
        self._regions: Any = None

    def key(self, u: Any) -> Any:
        self._regions = self.fn(self.env)
        return _Always()

    def build(self, u: Any) -> Spec:
        return Spec(self.text, self._regions, self.variables)


class _Always:
    """A spec key unequal to every other: the spec is rebuilt at each reset (the regions are not compared)."""

    def __eq__(self, other: Any) -> bool:
        return False

    def __ne__(self, other: Any) -> bool:
        return True

    def __deepcopy__(self, memo: Any) -> "_Always":
        return self


class _TextSpecOverEnvRegionsLate(_TextSpecOverEnvRegions):
    """``regions="env"`` on an env that sets ``unwrapped.regions`` only in ``reset``."""

    def key(self, u: Any) -> Any:
        if not hasattr(u, "regions"):
            raise InvalidArgumentError(
                f"regions='env' but {type(u).__name__} has no attribute regions after reset(): set "
                "unwrapped.regions in the env's reset, or pass regions=lambda env: {...} (called after each reset)"
            )
        return u.regions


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
            raise InvalidArgumentError(f"regions must be a dict, a function of the env, or 'env', got {regions!r}")
        if callable(regions):
            return _TextSpecOverRegionsFn(spec, regions, env, variables)
        if (regions is None or regions == "env") and hasattr(u, "regions"):
            return _TextSpecOverEnvRegions(spec, variables)
        if regions == "env":
            return _TextSpecOverEnvRegionsLate(spec, variables)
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

    sees_env_only = True

    def __init__(self, fn: Callable[[gym.Env], Any], env: gym.Env):
        self.fn, self.env = fn, env

    def __call__(self, obs: Any) -> Any:
        return self.fn(self.env)


#: The names a ``state_fn`` parameter may have to receive part of the step (see ``SafeDecWrapper``).
STEP_ARGUMENTS = ("env", "obs", "reward", "terminated", "truncated", "info", "action")


class _UserStepState:
    """The user's ``state_fn`` with parameters named from :data:`STEP_ARGUMENTS`, given by keyword."""

    sees_env_only = False

    def __init__(self, fn: Callable[..., Any], env: gym.Env, names: Sequence[str]):
        self.fn, self.env, self.names = fn, env, tuple(names)
        #: (reward, terminated, truncated, info, action) of the step just taken, set by the wrapper
        self.step: tuple = (0.0, False, False, {}, None)

    def __call__(self, obs: Any) -> Any:
        reward, terminated, truncated, info, action = self.step
        given = {"env": self.env, "obs": obs, "reward": reward, "terminated": terminated, "truncated": truncated,
                 "info": info, "action": action}
        return self.fn(**{n: given[n] for n in self.names})


# How the wrapper scores a state's actions with a Python model (``SafeDecWrapper._scoring_rule``): each
# gives ``Shield.observe``'s keyword arguments for a state; classes, not closures, so the wrapper pickles.


class _Synced:
    """Fixed arguments, after syncing the model with the env."""

    def __init__(self, sync: Callable[[], Any], kwargs: dict):
        self.sync, self.kwargs = sync, kwargs

    def __call__(self, state: Any) -> dict:
        self.sync()
        return self.kwargs


class _Outcomes:
    """K possible next states per action (and their weights)."""

    def __init__(self, model: Any, sync: Optional[Callable[[], Any]]):
        self.model, self.sync = model, sync

    def __call__(self, state: Any) -> dict:
        if self.sync is not None:
            self.sync()
        got = self.model.predict_outcomes(state)
        outcomes, weights = got if isinstance(got, tuple) else (got, None)
        return {"outcomes": outcomes, "weights": weights}


class _Successors:
    """The simulator's successors of the current state (exact lookahead)."""

    def __init__(self, model: SimulationLookahead):
        self.model = model

    def __call__(self, state: Any) -> dict:
        return {"candidates": self.model.successors()}


class _Predicted:
    """One prediction per action, handed in."""

    def __init__(self, model: Any, sync: Optional[Callable[[], Any]]):
        self.model, self.sync = model, sync

    def __call__(self, state: Any) -> dict:
        if self.sync is not None:
            self.sync()
        return {"candidates": self.model.predict(state)}


def _user_state(fn: Callable[..., Any], env: gym.Env) -> Any:
    """``state_fn(env)`` (one parameter of any other name), or a function of named parts of the step."""
    import inspect

    try:
        params = [p for p in inspect.signature(fn).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.default is p.empty]
    except (TypeError, ValueError):  # a builtin without a signature: the documented default
        return _UserState(fn, env)
    names = [p.name for p in params]
    if len(names) == 1 and names[0] not in STEP_ARGUMENTS:
        return _UserState(fn, env)
    unknown = [n for n in names if n not in STEP_ARGUMENTS]
    if unknown or any(p.kind is p.POSITIONAL_ONLY for p in params):
        raise TypeError(
            f"state_fn's parameters ({', '.join(names)}) do not say what it needs: either one parameter, given the "
            f"wrapped env (state_fn=lambda env: ...), or parameters named from {', '.join(STEP_ARGUMENTS)}, given "
            "that part of the step by keyword (e.g. state_fn=lambda obs, reward: [obs, reward < -50])"
            + _did_you_mean(unknown[0] if unknown else "", STEP_ARGUMENTS)
        )
    return _UserStepState(fn, env, names)


def _did_you_mean(name: str, known: Sequence[str]) -> str:
    best = _core.suggest(name, list(known)) if name and hasattr(_core, "suggest") else None
    return f"; did you mean `{best}`?" if best else ""


def _state_function(env: gym.Env, state_fn: Any, dynamics: Any) -> Callable[..., Any]:
    """``f(obs) -> state`` from the ``state_fn`` argument."""
    u = env.unwrapped
    if state_fn is None:
        if callable(getattr(u, "safedec_state", None)):
            return _EnvState(u)
        if isinstance(dynamics, SimulationLookahead):
            return _SimulatorState(dynamics)
        raise TypeError(
            f"{type(u).__name__} has no safedec_state(): pass state_fn=(lambda env: ...) returning the "
            "spec's variables, or state_fn=(lambda obs, reward, info: ...) to see the step, or state_fn='obs' if "
            "the observation is the state"
        )
    if isinstance(state_fn, str):
        if state_fn != "obs":
            raise InvalidArgumentError(f"state_fn must be callable or 'obs', got {state_fn!r}")
        space = env.observation_space
        if isinstance(space, (spaces.Dict, spaces.Tuple, spaces.Graph, spaces.Sequence, spaces.Text)):
            keys = f" (keys {', '.join(map(str, space.spaces))})" if isinstance(space, spaces.Dict) else ""
            raise TypeError(
                f"state_fn='obs' needs an observation that is an array of numbers, but it is {type(space).__name__}{keys}: "
                "pass state_fn=lambda obs: ... picking the spec's variables, "
                "e.g. state_fn=lambda obs: np.concatenate([obs['a'], obs['b']])"
            )
        return _ObservationState()
    if not callable(state_fn):
        raise TypeError(f"state_fn must be callable or 'obs', got {type(state_fn).__name__}")
    return _user_state(state_fn, env)


#: The env-mask source "info" (compared by identity on the per-step path).
_INFO = "info"

#: Where ``SafeDecWrapper(env_mask=...)`` reads the env's own action mask.
ENV_MASKS = ("auto", "info", "method", "obs")

def env_mask_source(env_mask: Any, space: spaces.Space, has_method: Callable[[], bool], owner: str) -> Any:
    """Where the env's own action mask is read (the ``env_mask=`` argument of ``SafeDecWrapper`` and of the
    vector wrappers): ``"info"``, ``"method"`` (``action_masks()``), ``("obs", key)`` (a Dict observation's
    key), the user's callable, or None. ``space`` is one env's observation space; ``has_method()`` says whether
    the env (every sub-env) has ``action_masks()``, asked only when the answer matters; ``owner`` names the
    env in errors."""
    if env_mask is None or env_mask is False:
        return None
    if callable(env_mask):
        return env_mask
    if env_mask == "auto":
        if has_method():
            return "method"
        if isinstance(space, spaces.Dict) and "action_mask" in space.spaces:
            return ("obs", "action_mask")
        return _INFO
    if env_mask == "info":
        return _INFO
    if env_mask == "method":
        if not has_method():
            raise InvalidArgumentError(f"env_mask='method' but {owner} has no action_masks()")
        return "method"
    if isinstance(env_mask, str) and env_mask.startswith("obs"):
        key = env_mask.partition(":")[2] or "action_mask"
        if not (isinstance(space, spaces.Dict) and key in space.spaces):
            raise InvalidArgumentError(
                f"env_mask={env_mask!r} but the observation is not a Dict with the key {key!r}: "
                "pass env_mask='obs:KEY' with the key of the env's mask"
            )
        return ("obs", key)
    raise InvalidArgumentError(
        f"env_mask must be 'auto', 'info', 'method', 'obs' or 'obs:KEY', a function (obs, info) -> mask, or None; "
        f"got {env_mask!r}" + _did_you_mean(str(env_mask), ENV_MASKS)
    )


def _not_discrete(space: spaces.Space) -> str:
    head = f"SafeDecWrapper needs a Discrete action space (one candidate state per action), got {space}; "
    if isinstance(space, (spaces.Tuple, spaces.MultiDiscrete, spaces.MultiBinary)):
        return head + (
            "enumerate the combinations as one Discrete action first: a gymnasium.ActionWrapper with "
            "action_space = Discrete(prod of the sizes) whose action(i) returns np.unravel_index(i, sizes) "
            "(as a tuple for a Tuple space); a Box inside a Tuple must be discretised too"
        )
    if isinstance(space, spaces.Box):
        return head + "discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction"
    return head + "map it to a Discrete space with a gymnasium.ActionWrapper"


class _Bounded:
    """A state function whose +-inf components become +-bound (``inf_value=``)."""

    sees_env_only = False

    def __init__(self, inner: Any, bound: float):
        self.inner, self.bound = inner, bound
        self.sees_env_only = getattr(inner, "sees_env_only", False)

    def __call__(self, obs: Any) -> np.ndarray:
        return np.nan_to_num(np.asarray(self.inner(obs), dtype=np.float64), nan=np.nan, posinf=self.bound, neginf=-self.bound)


class _BoundedModel:
    """A Python dynamics model whose predictions' +-inf become +-bound (``inf_value=``)."""

    def __init__(self, inner: Any, bound: float):
        self.inner, self.bound = inner, bound
        self.n_actions = inner.n_actions
        self.in_place_actions = getattr(inner, "in_place_actions", None)
        self._root = isinstance(inner, SimulationLookahead)

    def predict(self, state: Any) -> np.ndarray:
        # the simulator predicts from its own (unbounded) current state, not from the bounded one
        out = self.inner.successors() if self._root else self.inner.predict(state)
        return np.nan_to_num(np.asarray(out, dtype=np.float64), nan=np.nan, posinf=self.bound, neginf=-self.bound)


def _explain_state(wrapper: "SafeDecWrapper", state: Any, exc: Exception) -> None:
    """Raise an error that says what is wrong with the state ``state_fn`` gave and how to fix it (or return)."""
    spec = wrapper.shield.spec if wrapper.shield is not None else None
    names = list(spec.variables) if spec is not None else []
    try:
        arr = np.asarray(state, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"the state must be numbers, one per spec variable ({', '.join(names)}), but state_fn gave "
            f"{type(state).__name__} {state!r:.80}: return e.g. np.array([...]) of the spec's variables"
        ) from exc
    if arr.ndim == 0:
        raise ShapeError(
            f"state_fn returned a scalar ({state!r}), but a state is a 1-D array with one value per spec variable "
            f"({', '.join(names)}): return [value] (e.g. state_fn=lambda obs: [obs]) or a longer array"
        ) from exc
    if arr.ndim != 1 or (names and arr.shape[0] != len(names)):
        hint = (" (the default variables are x, y, theta)" if tuple(names) == ("x", "y", "theta") else "")
        raise ShapeError(
            f"the state has shape {arr.shape} but the spec has {len(names)} variables ({', '.join(names)}){hint}: "
            f"state_fn must return a 1-D array of {len(names)} values, and variables= must name every component "
            "of the state in order"
        ) from exc
    bad = [(i, v) for i, v in enumerate(arr) if not np.isfinite(v)]
    if bad:
        i, v = bad[0]
        what = f"`{names[i]}` (component {i})" if i < len(names) else f"component {i}"
        if np.isnan(v):
            raise NonFiniteError(f"the state's {what} is NaN: the spec cannot be evaluated on it; fix state_fn") from exc
        raise NonFiniteError(
            f"the state's {what} is {v}: robustness needs finite numbers; pass inf_value=B to SafeDecWrapper to map "
            "+-inf to +-B (e.g. the sensor range for 'no car ahead'), or clamp it in state_fn"
        ) from exc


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
        rcd_obs_key: if set, the observation becomes a ``Dict`` with the
            original under ``obs_key`` and the candidates' robustness (A,),
            float32, under ``rcd_obs_key`` (for training with RCD: the policy
            computes the bias from it, so PPO's stored log-probs stay exact).
        mask_obs_key: if set, the mask (A,) float32 (1 = allowed) goes into a
            ``Dict`` observation under this key, with the original under
            ``obs_key`` (RLlib's action masking reads ``"action_mask"`` and
            ``"observations"``).
        obs_key: the key of the original observation in that ``Dict``.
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
            become ``+B``/``-B`` (e.g. "no car ahead" as the sensor range).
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
        render_mode: ``None`` (default): the env's; ``"human"``: every
            frame (env frame and robustness/mask panel) is shown in a
            window (pygame, Gymnasium's ``HumanRendering``) at reset, each
            step and ``render()``; the env must be made with
            ``render_mode="rgb_array"`` (an env's own human window has no room
            for the panel); ``"rgb_array"``: ``render()`` returns the frames.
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

    >>> import gymnasium as gym
    >>> from safedec_env.wrapper import SafeDecWrapper
    >>> SafeDecWrapper(gym.make("Pendulum-v1"), spec="G true", dynamics=lambda s, a: s)
    Traceback (most recent call last):
    ...
    TypeError: SafeDecWrapper needs a Discrete action space (one candidate state per action), got Box(-2.0, 2.0, (1,), float32); discretise the actions first, e.g. with gymnasium.wrappers.DiscretizeAction
    >>> SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", dynamics="simulate", mode="monitor")
    Traceback (most recent call last):
    ...
    _core.InvalidArgumentError: unknown decoding mode `monitor` (every mode monitors the spec; "unconstrained" is the one that enforces nothing); allowed: "unconstrained", "filter", "hcd", "rcd", "hcd_keep", "hcd_novel", "rcd_bounded", "rcd_keep", "hcd_detour"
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
        aggregate: str = "worst",
        max_sequences: Optional[int] = None,
        budget_ms: Optional[float] = None,
        rule: str = "possible",
        inf_value: Optional[float] = None,
        cost: str = "onset",
        env_mask: Any = "auto",
        keep: Optional[Sequence[int]] = None,
        kappa: float = 1.0,
        novelty_cell: Optional[Tuple[float, float]] = None,
        render_mode: Optional[str] = None,
        ranges: Optional[Mapping[str, Tuple[Optional[float], Optional[float]]]] = None,
        margins: Optional[Sequence[float]] = None,
        fault: Optional[Tuple[int, Sequence[float], Sequence[float]]] = None,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, spec=spec, dynamics=dynamics, mode=mode, state_fn=state_fn, regions=regions, variables=variables,
            alpha=alpha, beta=beta, margin=margin, horizon=horizon, fallback=fallback, enforce=enforce,
            rcd_obs_key=rcd_obs_key, mask_obs_key=mask_obs_key, obs_key=obs_key, inf_value=inf_value, cost=cost,
            env_mask=env_mask, aggregate=aggregate, max_sequences=max_sequences, budget_ms=budget_ms, rule=rule,
            keep=keep, kappa=kappa, novelty_cell=novelty_cell, render_mode=render_mode, ranges=ranges, margins=margins, fault=fault,
        )
        gym.Wrapper.__init__(self, env)
        self._human: Any = None
        space = env.action_space
        if not isinstance(space, spaces.Discrete):
            raise TypeError(_not_discrete(space))
        self.cost = cost
        if inf_value is not None and not (np.isfinite(inf_value) and inf_value > 0):
            raise InvalidArgumentError(f"inf_value must be a finite bound > 0 (+-inf become +-inf_value), got {inf_value!r}")
        self.inf_value = None if inf_value is None else float(inf_value)
        self.n_actions = int(space.n)
        self._start = int(space.start)
        self.dynamics = _dynamics(env, dynamics, self.n_actions, self._start)
        native = isinstance(self.dynamics, Unicycle)
        # A Python model is handed to the shield each step; the core's unicycle lives inside it.
        self._model = None if native else self.dynamics
        self._sync = getattr(self.dynamics, "sync", None)
        self._state_of = _state_function(env, state_fn, self.dynamics)
        # a state_fn that sees the step is handed it before each call (the others are called with obs alone)
        self._step_sink = self._state_of if isinstance(self._state_of, _UserStepState) else None
        if self.inf_value is not None:
            self._state_of = _Bounded(self._state_of, self.inf_value)
            if self._model is not None:
                self._model = _BoundedModel(self._model, self.inf_value)
        obs_space = env.observation_space
        # a 1-D Box observation goes to the core as it is (it reads any real dtype; after _Bounded, if any)
        self._obs_is_state = (isinstance(self._state_of, _ObservationState) and isinstance(obs_space, spaces.Box)
                              and len(obs_space.shape) == 1)
        # the env's own safedec_state (or the simulator's state), called without the state class's frame
        self._env_state = (self._state_of.unwrapped.safedec_state if type(self._state_of) is _EnvState
                           else self._state_of.dynamics.current_state if type(self._state_of) is _SimulatorState
                           else None)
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
            # the fault rule comes with the measurement unless given
            fault = self.margin_calibration.fault if fault is None else fault
        self._shield_kwargs = dict(
            dynamics=self.dynamics if native else None, n_actions=None if native else self.n_actions, mode=mode,
            margin=float(margin), alpha=float(alpha), beta=float(beta), horizon=int(horizon), fallback=fallback,
            in_place=None if native or in_place is None else list(in_place), enforce=bool(enforce),
            aggregate=aggregate, max_sequences=max_sequences, budget_ms=budget_ms, rule=rule,
            keep=None if keep is None else [int(a) - self._start for a in keep], kappa=float(kappa),
            novelty_cell=None if novelty_cell is None else tuple(float(v) for v in novelty_cell), cost=cost,
            ranges=None if ranges is None else dict(ranges),
            margins=None if margins is None else [float(m) for m in margins],
            fault=None if fault is None else (int(fault[0]), [float(m) for m in fault[1]], [float(m) for m in fault[2]]),
            pose=None if native else getattr(self.dynamics, "pose", None),
        )
        # The core checks every argument now, on a placeholder spec over the spec's variables, so mistakes show
        # at construction.
        placeholder = self._spec_source.spec if isinstance(self._spec_source, _FixedSpec) else Spec("true", variables=variables)
        Shield(placeholder, **{**self._shield_kwargs, "dynamics": None, "n_actions": self.n_actions,
                               "pose": getattr(self.dynamics, "pose", None)})
        self._one_step = int(horizon) == 1
        self._set_scoring()
        self.shield: Optional[Shield] = None
        self._spec_key: Any = None
        if isinstance(self._spec_source, _FixedSpec):
            self.shield = Shield(self._spec_source.spec, **self._shield_kwargs)
        self._mask_source = self._env_mask_source(env, env_mask)
        self.observation_space = self._dict_space(env.observation_space, rcd_obs_key, mask_obs_key, obs_key)
        self.rcd_obs_key, self.mask_obs_key, self.obs_key = rcd_obs_key, mask_obs_key, obs_key
        self._plain_obs = rcd_obs_key is None and mask_obs_key is None
        #: Counts over every finished or abandoned episode of this wrapper (``masked_action_count`` reads them).
        self.totals = dict(episodes=0, steps=0, interventions=0, masked=0, dead_ends=0, cost=0.0)
        self._banked = True
        if render_mode is not None:
            from safedec_env.render import human_view

            self._human = human_view(self, render_mode)  # None for "rgb_array"
            if self._human is not None:
                self.metadata = {**env.metadata, "render_modes": [*env.metadata.get("render_modes", []), "human"]}
        #: the plain step as one core call, built at each reset (``_plain_env_step``)
        self._env_step: Optional[EnvStep] = None

    def _env_mask_source(self, env: gym.Env, env_mask: Any) -> Any:
        """What ``_env_mask`` reads the env's own mask from (:func:`env_mask_source`)."""

        def has_method() -> bool:
            try:
                return callable(env.get_wrapper_attr("action_masks"))
            except AttributeError:
                return False

        return env_mask_source(env_mask, env.observation_space, has_method, type(env.unwrapped).__name__)

    def _env_mask(self, obs: Any, info: Any) -> Any:
        """The env's own action mask in the state just reached (nonzero = allowed), or None."""
        source = self._mask_source
        if source == _INFO:  # by value here: an unpickled wrapper holds an equal, not the same, string
            return info.get("action_mask") if isinstance(info, dict) else None
        if source is None:
            return None
        if source == "method":
            return self.env.get_wrapper_attr("action_masks")()
        if isinstance(source, tuple):
            return obs[source[1]]
        return source(obs, info)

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
        # the env's own mask key may be published again, now ANDed with the safety mask
        env_key = self._mask_source[1] if isinstance(self._mask_source, tuple) else (None if self._mask_source is None else "action_mask")
        clash = [k for k in extra if k in base and k != env_key]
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
    def _is_plain_step(self) -> bool:
        """Whether a step needs nothing but the state and the shield: the state is the observation or the
        env's ``safedec_state()``, fixed scoring arguments, the env's mask (if any) in ``info``, no
        step-seeing ``state_fn``, a plain observation, no window (``step`` is then one :class:`EnvStep` call)."""
        return ((self._scoring is None or self._successors is not None)
                and (self._mask_source is None or self._mask_source is _INFO)
                and self._step_sink is None and self._plain_obs and self._human is None
                and (self._obs_is_state or self._env_state is not None))

    @property
    def _scores(self) -> Any:
        """The scores of the state just reached (None before the first reset)."""
        return None if self.shield is None else self.shield.last_scores

    def _set_scoring(self) -> None:
        self._scoring, fixed = self._scoring_rule()
        # exact lookahead's successors, called by EnvStep on the plain step
        self._successors = self._scoring.model.successors if type(self._scoring) is _Successors else None
        start = {"start": self._start} if self._start else {}
        # Shield.observe's keyword arguments on a step, and on the last step of an episode
        self._observe_kwargs = {**fixed, **start}
        self._finish_kwargs = {"finished": True, **start}

    def _scoring_rule(self) -> Tuple[Optional[Callable[[Any], dict]], dict]:
        """How a state's actions are scored: ``Shield.observe``'s keyword arguments, fixed for the
        wrapper's life, or a function of the state that gives them (decided once, here, not per step)."""
        model, sync = self._model, self._sync
        if model is None:  # the core's unicycle
            return None, {}
        if not self._one_step:  # the core searches to the horizon, calling the model back
            fixed = {"model": model}
        elif getattr(model, "n_outcomes", 1) > 1:  # K possible next states per action
            return _Outcomes(model, sync), {}
        elif isinstance(model, SimulationLookahead):
            return _Successors(model), {}
        elif isinstance(model, CallableDynamics) and model.vectorized is False:
            # f(state, action) per action, called by the core (no Python loop per step)
            fixed = {"step_fn": model.fn}
            if list(model.actions) != list(range(self.n_actions)):  # the core passes 0..A-1 by default
                fixed["actions"] = model.actions
        else:
            return _Predicted(model, sync), {}
        return (None, fixed) if sync is None else (_Synced(sync, fixed), {})

    def _observe(self, obs: Any, info: Any, finished: bool, stepped: bool = True) -> None:
        """Score the state after a reset or a step, and write the step's record into ``info``."""
        # the handlers only explain a failure (they re-raise); the happy path pays nothing for them
        try:
            if self._obs_is_state:
                state = obs
            elif self._env_state is not None:
                state = self._env_state()
            else:
                state = self._state_of(obs)
        except (TypeError, AttributeError) as exc:
            if getattr(self._state_of, "sees_env_only", False):
                raise TypeError(
                    f"state_fn(env) raised {type(exc).__name__}: {exc}. A state_fn with one parameter is called with "
                    f"the wrapped env ({type(self.env).__name__}), not the observation: to receive the observation, "
                    "name its parameter obs (state_fn=lambda obs: ...), or pass state_fn='obs'"
                ) from exc
            raise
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
                    allowed = info.get("action_mask") if source is _INFO else self._env_mask(obs, info)
                    kwargs = {**kwargs, "allowed": allowed}
            if not stepped:
                kwargs = {**kwargs, "stepped": False}
            self.shield.observe(state, info=info, **kwargs)  # type: ignore[union-attr]
        except (ShapeError, NonFiniteError, TypeError, ValueError) as exc:
            _explain_state(self, state, exc)
            raise

    def _obs(self, obs: Any) -> Any:
        if self._plain_obs:
            return obs
        out = dict(obs) if isinstance(obs, dict) else {self.obs_key: obs}
        if self.rcd_obs_key is not None:
            out[self.rcd_obs_key] = self._scores.robustness.astype(np.float32)
        if self.mask_obs_key is not None:
            out[self.mask_obs_key] = self._scores.mask.astype(np.float32)
        return out

    def _bank(self) -> None:
        """Add the episode that ends (or is abandoned by a reset) to :attr:`totals`, once."""
        if self._banked or self.shield is None:
            return
        e, t = self.shield.episode, self.totals
        t["episodes"] += 1
        for k in ("steps", "interventions", "masked", "dead_ends", "cost"):
            t[k] += e[k]
        self._banked = True

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        self._bank()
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
        self._observe(obs, info, False, stepped=False)
        # a CallableDynamics learns at its first prediction whether f is vectorised: decide again
        self._set_scoring()
        self._env_step = self._plain_env_step() if self._is_plain_step() else None
        self._banked = False
        if self._human is not None:
            self.render()
        return self._obs(obs), info

    def _plain_env_step(self) -> EnvStep:
        """The plain step (``_is_plain_step``) as one core call: act, the env's step, observe."""
        kwargs = self._observe_kwargs
        return EnvStep(self.shield, self.env, start=self._start, step_fn=kwargs.get("step_fn"), model=kwargs.get("model"),
                       actions=kwargs.get("actions"), successors=self._successors, env_state=self._env_state,
                       mask_from_info=self._mask_source is _INFO)

    def decide(self, logits: Any, greedy: bool = True, seed: Any = None, uniforms: Any = None) -> Decision:
        """Decode the agent's logits (A,) under the wrapper's mode (``Shield.decide``).

        ``step(decision.action + action_space.start)`` then executes the decision as decided.
        ``seed``: an int, a numpy Generator (three uniforms are drawn from it) or None; or
        ``uniforms``: those three uniforms in [0, 1), drawn ahead (e.g. a row of ``rng.random((T, 3))``).
        """
        if self.shield is None or self._scores is None:
            raise gym.error.ResetNeeded("call reset() before decide()")
        return self.shield.decide(logits, greedy, seed, uniforms)  # positional: cheaper to parse, once per step

    def step(self, action: Any):
        env_step = self._env_step
        if env_step is not None:
            try:
                return env_step(action)
            except (ShapeError, NonFiniteError, TypeError, ValueError) as exc:
                state = env_step.take_failed_state()
                if state is not None:
                    _explain_state(self, state, exc)
                raise
        if self.shield is None or self._scores is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        index = int(action) - self._start
        if not 0 <= index < self.n_actions:
            raise InvalidArgumentError(f"action {action!r} is not in {self.env.action_space}")
        d = self.shield.act(index)
        executed = action if d.action == index else d.action + self._start
        obs, reward, terminated, truncated, info = self.env.step(executed)
        done = terminated or truncated
        if self._step_sink is not None:
            self._step_sink.step = (reward, terminated, truncated, info, executed)
        if type(info) is not dict:  # the shield writes its record into a dict
            info = dict(info)
        # info["safedec"], info["action_mask"] and the safety cost info["cost"] (docs/design/cost.md),
        # written by the shield into the env's info dict, as Gymnasium's own wrappers do
        self._observe(obs, info, done)
        if self._human is not None:
            self.render()
        return (obs if self._plain_obs else self._obs(obs)), reward, terminated, truncated, info

    def episode_statistics(self) -> dict:
        """The current episode's safety statistics (delivered in the final step's ``info["safedec"]["episode"]``).

        ``steps``, ``interventions``, ``masked``, ``dead_ends`` (the shield's
        counts), ``satisfied`` and ``trajectory_robustness`` (of the executed
        prefix so far), ``cost`` and ``cost_robustness`` (sums of the
        per-step costs).
        """
        if self.shield is not None:
            return self.shield.episode
        return dict(steps=0, interventions=0, masked=0, dead_ends=0, satisfied=True, trajectory_robustness=float("inf"),
                    cost=0.0, cost_robustness=0.0)

    @property
    def total_masked(self) -> int:
        """Masked actions executed over this wrapper's life (every episode, the current one included)."""
        return self.totals["masked"] + (0 if self._banked else self.episode_masked)

    @property
    def total_interventions(self) -> int:
        """Interventions over this wrapper's life (every episode, the current one included)."""
        return self.totals["interventions"] + (0 if self._banked else self.episode_interventions)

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

    @property
    def render_mode(self) -> Optional[str]:
        """``"human"`` if the wrapper shows the frames in a window, else the env's render mode."""
        return "human" if getattr(self, "_human", None) is not None else self.env.render_mode

    def render(self) -> Any:
        """The env's frame; in ``rgb_array`` mode with the per-action robustness and mask beside it
        (``safedec_env.render.overlay``: green bars allowed, red masked, the executed action framed).
        With ``render_mode="human"``: shows that frame in the window and returns None."""
        if self._human is not None:
            self._human._render_frame()  # Gymnasium's HumanRendering draws what composed_frame returns
            return None
        return self.composed_frame()

    def composed_frame(self) -> Any:
        """The env's frame with the robustness/mask panel beside it (what ``render()`` returns or shows)."""
        frame = self.env.render()
        if not isinstance(frame, np.ndarray) or frame.ndim != 3 or self._scores is None:
            return frame
        from safedec_env.render import overlay

        executed = None
        if self.shield is not None:
            action = self.shield.step_info(0)["action"]
            executed = None if action < 0 else int(action)
        title = f"{self.mode}  prefix {self._scores.prefix_robustness:+.3g}"
        labels = getattr(self.env.unwrapped, "action_names", None)
        return overlay(frame, self._scores.robustness, self._scores.mask, executed=executed, labels=labels, title=title)

    def close(self) -> None:
        if self._human is not None:
            self._human.close()  # the window
        super().close()

    def __repr__(self) -> str:
        return f"<SafeDecWrapper mode={self.mode!r} horizon={self.horizon}{self.env}>"
