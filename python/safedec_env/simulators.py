"""Exact lookahead for environments nobody wrote a snapshot for: ready-made :class:`SimulationLookahead`
builders that know what a family of envs keeps as its dynamic state (Gymnasium's classic-control envs,
highway-env, MiniGrid; the toy-text ones are in ``safedec_env.dynamics`` beside their tabular model).
``safedec_env.dynamics`` re-exports each of them."""

from __future__ import annotations

import copy
from typing import Any, Callable

import numpy as np

from safedec_env._core import InvalidArgumentError
from safedec_env.simulation import SimulationLookahead

__all__ = ["classic_control", "highway", "minigrid", "gym_reset_needed", "CLASSIC"]

CLASSIC = ("CartPoleEnv", "AcrobotEnv", "MountainCarEnv")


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
    if type(u).__name__ not in CLASSIC:
        raise TypeError(
            f"classic_control supports {', '.join(CLASSIC)}, got {type(u).__name__}; "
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
    kwargs.setdefault("observe", _highway_observation)
    return SimulationLookahead(u, snapshot=_RoadSnapshot(u), restore=_road_restore, state=state, clairvoyant=clairvoyant, **kwargs)


def _highway_observation(u: Any) -> Any:
    return u.observation_type.observe()


#: What a MiniGrid env holds that is not its dynamic state: its generator (simulated steps use the lookahead's,
#: see SimulationLookahead) and its rendering.
_MINIGRID_NOT_STATE = frozenset({"_np_random", "_np_random_seed", "window", "clock", "render_mode"})


def _minigrid_snapshot(u: Any) -> dict:
    import gymnasium as gym

    # one deepcopy of everything: objects held twice (a moving obstacle is in `obstacles` and in the grid)
    # stay one object in the copy
    return copy.deepcopy({k: v for k, v in vars(u).items()
                          if k not in _MINIGRID_NOT_STATE and not isinstance(v, gym.spaces.Space)})


def _minigrid_restore(u: Any, snap: dict) -> None:
    vars(u).update(copy.deepcopy(snap))


def _minigrid_pose(u: Any) -> np.ndarray:
    return np.array([u.agent_pos[0], u.agent_pos[1], u.agent_dir], dtype=np.float64)


def _minigrid_observation(u: Any) -> Any:
    return u.gen_obs()


def minigrid(env: Any, state: Callable[[Any], Any] | None = None, **kwargs: Any) -> SimulationLookahead:
    """Exact lookahead for every MiniGrid env (``MiniGrid-*``), moving obstacles included.

    A snapshot is one deep copy of everything the unwrapped env holds but its
    generator and its rendering: the grid with every object in it (walls,
    doors and their state, keys, boxes, balls, lava, goals), the moving
    obstacles of ``Dynamic-Obstacles`` (the same objects as in the grid,
    copied together so they stay the same objects), the agent's position,
    direction and what it carries, the step count and the mission. A pose
    alone (what LavaGap needs) is not enough where something else moves: the
    lookahead's simulated steps would move the real obstacles
    (``SimulationLookahead`` checks this and says so). ``state(u)``: the state
    the spec sees, a function of the unwrapped env (default: the agent's x, y
    and direction).

    >>> import gymnasium as gym
    >>> import minigrid as _registers_the_envs
    >>> from safedec_env.dynamics import minigrid
    >>> env = gym.make("MiniGrid-Dynamic-Obstacles-6x6-v0"); _ = env.reset(seed=3)
    >>> model = minigrid(env)
    >>> model.successors().shape
    (3, 3)
    """
    u = getattr(env, "unwrapped", env)
    if not (hasattr(u, "grid") and hasattr(u, "agent_pos") and callable(getattr(u, "gen_obs", None))):
        raise TypeError(
            f"minigrid() simulates MiniGrid envs (an unwrapped env with grid, agent_pos and gen_obs), got "
            f"{type(u).__name__}; use SimulationLookahead(env, snapshot=, restore=, state=) for other envs"
        )
    if state is not None and not callable(state):
        raise TypeError(f"state must be a function of the unwrapped env returning the spec's variables, got {type(state).__name__}")
    kwargs.setdefault("observe", _minigrid_observation)
    return SimulationLookahead(u, snapshot=_minigrid_snapshot, restore=_minigrid_restore,
                               state=state if state is not None else _minigrid_pose, **kwargs)
