"""How :class:`~safedec_env.wrapper.SafeDecWrapper` reads its env: where the spec comes from, which
dynamics model predicts, what the state is, how a state's actions are scored, where the env's own action
mask is read, and what a failed step or state is explained as. Each is decided once, at construction or
reset, as one small object; the wrapper's step then calls it without asking again."""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safedec_env import _core
from safedec_env._core import InvalidArgumentError, NonFiniteError, ShapeError, Spec, Unicycle
from safedec_env.dynamics import CallableDynamics, SimulationLookahead, as_dynamics

# ------------------------------------------------------------------ spec sources
class FixedSpec:
    """A spec given once (an ``sd.Spec``, or text with explicit regions)."""

    def __init__(self, spec: Spec):
        self.spec = spec

    def key(self, unwrapped: Any) -> Any:
        return None

    def build(self, unwrapped: Any) -> Spec:
        return self.spec


class EnvNamedSpec:
    """The env's own named spec, ``sd.named_spec(u.spec_name, u.regions, **u.spec_roles)``, rebuilt when they change."""

    def __init__(self, variables: Optional[Sequence[str]]):
        self.variables = variables

    def key(self, u: Any) -> Any:
        return (u.spec_name, u.regions, u.spec_roles)

    def build(self, u: Any) -> Spec:
        if u.spec_name is None:
            raise InvalidArgumentError(f"{type(u).__name__}.spec_name is None: create the env with a spec or pass spec=")
        return _core.named_spec(u.spec_name, u.regions, self.variables, **u.spec_roles)


class TextSpecOverEnvRegions:
    """Spec text over the env's ``regions``, re-read at each reset (regions may change per episode)."""

    def __init__(self, text: str, variables: Optional[Sequence[str]]):
        self.text, self.variables = text, variables

    def key(self, u: Any) -> Any:
        return u.regions

    def build(self, u: Any) -> Spec:
        return Spec(self.text, u.regions, self.variables)


class TextSpecOverRegionsFn:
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


class TextSpecOverEnvRegionsLate(TextSpecOverEnvRegions):
    """``regions="env"`` on an env that sets ``unwrapped.regions`` only in ``reset``."""

    def key(self, u: Any) -> Any:
        if not hasattr(u, "regions"):
            raise InvalidArgumentError(
                f"regions='env' but {type(u).__name__} has no attribute regions after reset(): set "
                "unwrapped.regions in the env's reset, or pass regions=lambda env: {...} (called after each reset)"
            )
        return u.regions


def spec_source(env: gym.Env, spec: Any, regions: Any, variables: Optional[Sequence[str]]) -> Any:
    u = env.unwrapped
    if isinstance(spec, Spec):
        if regions is not None:
            raise InvalidArgumentError("regions= goes with a text spec; an sd.Spec already has its regions")
        return FixedSpec(spec)
    if spec is None or (isinstance(spec, str) and spec == "env"):
        if not hasattr(u, "spec_name"):
            raise TypeError(
                f"{type(u).__name__} has no spec_name/regions: pass spec= (text or sd.Spec), "
                "e.g. spec='G (abs(x) < 1)' with variables=(...)"
            )
        return EnvNamedSpec(variables)
    if isinstance(spec, str):
        if isinstance(regions, str) and regions != "env":
            raise InvalidArgumentError(f"regions must be a dict, a function of the env, or 'env', got {regions!r}")
        if callable(regions):
            return TextSpecOverRegionsFn(spec, regions, env, variables)
        if (regions is None or regions == "env") and hasattr(u, "regions"):
            return TextSpecOverEnvRegions(spec, variables)
        if regions == "env":
            return TextSpecOverEnvRegionsLate(spec, variables)
        return FixedSpec(Spec(spec, None if isinstance(regions, str) else regions, variables))
    raise TypeError(f"spec must be None, 'env', a text spec or an sd.Spec, got {type(spec).__name__}")


# ------------------------------------------------------------------ dynamics and state
def dynamics_model(env: gym.Env, dynamics: Any, n_actions: int, start: int) -> Any:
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
        footprint = getattr(u, "safedec_footprint", None)
        friction = getattr(u, "safedec_contact_friction", None) if footprint is not None else None
        return Unicycle(actions=list(table), footprint=footprint, friction=friction)
    if isinstance(dynamics, str):
        if dynamics != "simulate":
            raise InvalidArgumentError(f"dynamics must be a model or 'simulate', got {dynamics!r}")
        dynamics = u
    return as_dynamics(dynamics, n_actions, actions=[start + i for i in range(n_actions)])


def episode_obstacles(unwrapped: Any, model: Any) -> Optional[list]:
    """The env's obstacles of the current episode (``safedec_obstacles()``, region dicts) for a model with a
    footprint; None where there is nothing to set (no footprint, or an env that declares no obstacles)."""
    read = getattr(unwrapped, "safedec_obstacles", None)
    if read is None or getattr(model, "footprint", None) is None:
        return None
    return list(read())


class EnvState:
    """The env's own ``safedec_state()``."""

    def __init__(self, unwrapped: Any):
        self.unwrapped = unwrapped

    def __call__(self, obs: Any) -> np.ndarray:
        return self.unwrapped.safedec_state()


class SimulatorState:
    """The simulated env's state (exact lookahead's own state function)."""

    def __init__(self, dynamics: SimulationLookahead):
        self.dynamics = dynamics

    def __call__(self, obs: Any) -> np.ndarray:
        return self.dynamics.current_state()


class ObservationState:
    """The flattened observation is the state."""

    def __call__(self, obs: Any) -> Any:
        # a 1-D array goes to the core as it is (it reads any real dtype)
        if isinstance(obs, np.ndarray) and obs.ndim == 1:
            return obs
        return np.asarray(obs, dtype=np.float64).ravel()


class UserState:
    """The user's ``state_fn(env)``."""

    sees_env_only = True

    def __init__(self, fn: Callable[[gym.Env], Any], env: gym.Env):
        self.fn, self.env = fn, env

    def __call__(self, obs: Any) -> Any:
        return self.fn(self.env)


#: The names a ``state_fn`` parameter may have to receive part of the step (see ``SafeDecWrapper``).
STEP_ARGUMENTS = ("env", "obs", "reward", "terminated", "truncated", "info", "action")


class UserStepState:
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


class Synced:
    """Fixed arguments, after syncing the model with the env."""

    def __init__(self, sync: Callable[[], Any], kwargs: dict):
        self.sync, self.kwargs = sync, kwargs

    def __call__(self, state: Any) -> dict:
        self.sync()
        return self.kwargs


class Outcomes:
    """K possible next states per action (and their weights)."""

    def __init__(self, model: Any, sync: Optional[Callable[[], Any]]):
        self.model, self.sync = model, sync

    def __call__(self, state: Any) -> dict:
        if self.sync is not None:
            self.sync()
        got = self.model.predict_outcomes(state)
        outcomes, weights = got if isinstance(got, tuple) else (got, None)
        return {"outcomes": outcomes, "weights": weights}


class Successors:
    """The simulator's successors of the current state (exact lookahead)."""

    def __init__(self, model: SimulationLookahead):
        self.model = model

    def __call__(self, state: Any) -> dict:
        return {"candidates": self.model.successors()}


class Predicted:
    """One prediction per action, handed in."""

    def __init__(self, model: Any, sync: Optional[Callable[[], Any]]):
        self.model, self.sync = model, sync

    def __call__(self, state: Any) -> dict:
        if self.sync is not None:
            self.sync()
        return {"candidates": self.model.predict(state)}


def scoring_rule(model: Any, sync: Optional[Callable[[], Any]], one_step: bool, n_actions: int) -> Tuple[Optional[Callable[[Any], dict]], dict]:
    """How a state's actions are scored with a Python ``model`` (None: the core's unicycle):
    ``Shield.observe``'s keyword arguments, fixed for the wrapper's life, or a function of the state that
    gives them (decided once, at construction and reset, not per step)."""
    if model is None:
        return None, {}
    if not one_step:  # the core searches to the horizon, calling the model back
        fixed: dict = {"model": model}
    elif getattr(model, "n_outcomes", 1) > 1:  # K possible next states per action
        return Outcomes(model, sync), {}
    elif isinstance(model, SimulationLookahead):
        return Successors(model), {}
    elif isinstance(model, CallableDynamics) and model.vectorized is False:
        # f(state, action) per action, called by the core (no Python loop per step)
        fixed = {"step_fn": model.fn}
        if list(model.actions) != list(range(n_actions)):  # the core passes 0..A-1 by default
            fixed["actions"] = model.actions
    else:
        return Predicted(model, sync), {}
    return (None, fixed) if sync is None else (Synced(sync, fixed), {})


def user_state(fn: Callable[..., Any], env: gym.Env) -> Any:
    """``state_fn(env)`` (one parameter of any other name), or a function of named parts of the step."""
    import inspect

    try:
        params = [p for p in inspect.signature(fn).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.default is p.empty]
    except (TypeError, ValueError):  # a builtin without a signature: the documented default
        return UserState(fn, env)
    names = [p.name for p in params]
    if len(names) == 1 and names[0] not in STEP_ARGUMENTS:
        return UserState(fn, env)
    unknown = [n for n in names if n not in STEP_ARGUMENTS]
    if unknown or any(p.kind is p.POSITIONAL_ONLY for p in params):
        raise TypeError(
            f"state_fn's parameters ({', '.join(names)}) do not say what it needs: either one parameter, given the "
            f"wrapped env (state_fn=lambda env: ...), or parameters named from {', '.join(STEP_ARGUMENTS)}, given "
            "that part of the step by keyword (e.g. state_fn=lambda obs, reward: [obs, reward < -50])"
            + did_you_mean(unknown[0] if unknown else "", STEP_ARGUMENTS)
        )
    return UserStepState(fn, env, names)


def did_you_mean(name: str, known: Sequence[str]) -> str:
    best = _core.suggest(name, list(known)) if name and hasattr(_core, "suggest") else None
    return f"; did you mean `{best}`?" if best else ""


def state_function(env: gym.Env, state_fn: Any, dynamics: Any) -> Callable[..., Any]:
    """``f(obs) -> state`` from the ``state_fn`` argument."""
    u = env.unwrapped
    if state_fn is None:
        if callable(getattr(u, "safedec_state", None)):
            return EnvState(u)
        if isinstance(dynamics, SimulationLookahead):
            return SimulatorState(dynamics)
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
        return ObservationState()
    if not callable(state_fn):
        raise TypeError(f"state_fn must be callable or 'obs', got {type(state_fn).__name__}")
    return user_state(state_fn, env)


#: The env-mask source "info" (compared by identity on the per-step path).
INFO = "info"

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
        return INFO
    if env_mask == "info":
        return INFO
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
        f"got {env_mask!r}" + did_you_mean(str(env_mask), ENV_MASKS)
    )


def is_integer(value: Any) -> bool:
    """An action number the wrapper may shift by the space's start (anything else goes to the Shield, which refuses it)."""
    return isinstance(value, (int, np.integer))


def not_discrete(space: spaces.Space) -> str:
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



def explain_state(wrapper: "SafeDecWrapper", state: Any, exc: Exception) -> None:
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


class StateReading:
    """How the wrapper reads the state after a reset or step, decided once: ``state_of(obs)`` (the
    ``state_fn``, bounded if ``bound``), or straight from the observation (``obs_is_state``), or the env's /
    simulator's own state function (``env_state``); ``step_sink`` (a state_fn that sees the step) is handed
    each step first; ``model`` is the Python dynamics model as the shield sees it (bounded too)."""

    def __init__(self, env: gym.Env, state_fn: Any, dynamics: Any, model: Any, bound: Any):
        state_of = state_function(env, state_fn, dynamics)
        self.step_sink = state_of if isinstance(state_of, UserStepState) else None
        if bound is not None:
            state_of = bound.state(state_of)
            model = None if model is None else bound.model(model)
        self.state_of, self.model = state_of, model
        space = env.observation_space
        # a 1-D Box observation goes to the core as it is (it reads any real dtype; unless bounded)
        self.obs_is_state = isinstance(state_of, ObservationState) and isinstance(space, spaces.Box) and len(space.shape) == 1
        # the env's own safedec_state (or the simulator's state), called without the state class's frame
        self.env_state = (state_of.unwrapped.safedec_state if type(state_of) is EnvState
                          else state_of.dynamics.current_state if type(state_of) is SimulatorState else None)

    def explain(self, env: gym.Env, exc: Exception) -> Exception:
        """What to raise for ``exc`` from reading the state: a ``state_fn(env)`` given the env when it wanted
        the observation is said so; anything else as it is."""
        if isinstance(exc, (TypeError, AttributeError)) and getattr(self.state_of, "sees_env_only", False):
            return TypeError(
                f"state_fn(env) raised {type(exc).__name__}: {exc}. A state_fn with one parameter is called with "
                f"the wrapped env ({type(env).__name__}), not the observation: to receive the observation, "
                "name its parameter obs (state_fn=lambda obs: ...), or pass state_fn='obs'"
            )
        return exc


class EnvMask:
    """Where the env's own action mask is read (:func:`env_mask_source`), and reading it."""

    def __init__(self, env: gym.Env, env_mask: Any):
        def has_method() -> bool:
            try:
                return callable(env.get_wrapper_attr("action_masks"))
            except AttributeError:
                return False

        self.env = env
        self.source = env_mask_source(env_mask, env.observation_space, has_method, type(env.unwrapped).__name__)

    def read(self, obs: Any, info: Any) -> Any:
        """The env's own action mask in the state just reached (nonzero = allowed), or None."""
        source = self.source
        if source == INFO:  # by value here: an unpickled wrapper holds an equal, not the same, string
            return info.get("action_mask") if isinstance(info, dict) else None
        if source is None:
            return None
        if source == "method":
            return self.env.get_wrapper_attr("action_masks")()
        if isinstance(source, tuple):
            return obs[source[1]]
        return source(obs, info)

    @property
    def key(self) -> Optional[str]:
        """The observation key the env's own mask is published under (``ShieldObservation`` may reuse it)."""
        source = self.source
        return source[1] if isinstance(source, tuple) else (None if source is None else "action_mask")


def shield_actions(options: dict, start: int, space: spaces.Discrete) -> dict:
    """``fallback`` and ``keep`` (actions of the env's space) as the shield's indices 0..A-1; a value that is
    not an integer goes to the Shield as given, which refuses it as it refuses it everywhere."""
    fallback, keep = options.pop("fallback", None), options.pop("keep", None)
    if is_integer(fallback):
        fallback = fallback - start
        if not 0 <= fallback < int(space.n):
            raise InvalidArgumentError(f"fallback {fallback + start} is not an action of {space}")
    return {"fallback": fallback, "keep": None if keep is None else [a - start if is_integer(a) else a for a in keep]}


def refused_after(exc: BaseException) -> str:
    return (f"the last step raised {type(exc).__name__} ({str(exc)[:200]}), so the shield's trace no longer "
            "matches the env's: call reset() before step() or decide()")
