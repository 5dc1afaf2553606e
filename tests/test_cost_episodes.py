"""``info["cost"]`` over many random episodes (docs/design/cost.md): the onset is the step where the
executed prefix becomes violated for certain, worked out by hand for each spec from per-state atom values
(``Spec.robustness`` of one state, checked against rtamt elsewhere), and an episode's cost is positive if
and only if it ends unsatisfied by its offline robustness. Two Gymnasium envs (CartPole, Acrobot with a
deadline, its tip height written with the spec's ``cos``) and the paper's four specs on a planar walk."""

from __future__ import annotations

import os
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper
sys.path.insert(0, os.path.dirname(__file__))
from test_cost import _atom, _certain_always, _certain_deadline, _expected_costs  # noqa: E402


def _random_episode(env, rng, state_of):
    env.reset(seed=int(rng.integers(1 << 30)))
    states, infos = [state_of(env)], []
    while True:
        _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        states.append(state_of(env))
        infos.append(info)
        if terminated or truncated:
            return np.array(states), infos


def _check_episodes(env, spec, variables, certain_of, state_of, episodes, seed):
    rng = np.random.default_rng(seed)
    outcomes = []
    for _ in range(episodes):
        states, infos = _random_episode(env, rng, state_of)
        rho = spec.robustness(states)
        costs = [i["cost"] for i in infos]
        assert costs == _expected_costs(certain_of(states), rho), f"states {states.tolist()}"
        assert (sum(costs) > 0) == (rho < 0)
        assert infos[-1]["safedec"]["episode"]["satisfied"] == (rho >= 0)
        outcomes.append(rho >= 0)
    return outcomes


CARTPOLE_VARS = ("x", "x_dot", "theta", "theta_dot")
ACROBOT_VARS = ("t1", "t2", "dt1", "dt2")


def test_cartpole_random_episodes_cost_iff_unsatisfied():
    text = "G (abs(x_dot) < 0.8) and F[0,12] (x < -0.02)"
    env = SafeDecWrapper(gym.make("CartPole-v1"), spec=text, variables=CARTPOLE_VARS, dynamics="simulate",
                         mode="unconstrained")
    certain = lambda s: _certain_always(_atom("abs(x_dot) < 0.8", s, CARTPOLE_VARS)) | _certain_deadline(  # noqa: E731
        _atom("x < -0.02", s, CARTPOLE_VARS), 12)
    outcomes = _check_episodes(env, sd.Spec(text, variables=CARTPOLE_VARS), CARTPOLE_VARS, certain,
                               lambda e: np.array(e.unwrapped.state, dtype=float), 100, seed=0)
    assert 0 < sum(outcomes) < len(outcomes)  # both verdicts occur


def test_acrobot_deadline_random_episodes_cost_iff_unsatisfied():
    # issue 20's kind of spec (a swing-up deadline): an unmet deadline is charged when it passes
    height = "-cos(t1) - cos(t1 + t2) > -1.85"  # the tip a little above its resting height
    text = f"G (abs(dt1) < 1.5) and F[0,60] ({height})"
    env = SafeDecWrapper(gym.make("Acrobot-v1", max_episode_steps=80), spec=text, variables=ACROBOT_VARS,
                         state_fn=lambda env: np.array(env.unwrapped.state, dtype=float), dynamics=lambda state, action: state,
                         mode="unconstrained")
    certain = lambda s: _certain_always(_atom("abs(dt1) < 1.5", s, ACROBOT_VARS)) | _certain_deadline(  # noqa: E731
        _atom(height, s, ACROBOT_VARS), 60)
    outcomes = _check_episodes(env, sd.Spec(text, variables=ACROBOT_VARS), ACROBOT_VARS, certain,
                               lambda e: np.array(e.unwrapped.state, dtype=float), 100, seed=1)
    assert 0 < sum(outcomes) < len(outcomes)


class PlanarWalk(gym.Env):
    """A point stepping 0.3 in one of four directions (or staying) from near the origin, 30 steps."""

    MOVES = np.array([[0, 0], [0.3, 0], [-0.3, 0], [0, 0.3], [0, -0.3]])
    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = spaces.Discrete(5)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-0.2, 0.2, 2)
        self.t = 0
        return self.state.copy(), {}

    def step(self, action):
        self.state = self.state + self.MOVES[action] + self.np_random.uniform(-0.05, 0.05, 2)
        self.t += 1
        return self.state.copy(), 0.0, False, self.t >= 30, {}


REGIONS = {
    "home": {"type": "circle", "center": [0.0, 0.0], "radius": 0.5},
    "dock": {"type": "box", "min": [0.7, -0.6], "max": [1.6, 0.6]},
    "pit": {"type": "circle", "center": [-0.9, 0.0], "radius": 0.35},
    "yard": {"type": "box", "min": [-0.9, -1.2], "max": [1.5, 1.2]},
}


def _inside(name, states):
    return sd.Region(REGIONS[name]).signed_distances(states)


def _certain_ordered(states):
    """G not in(pit) or (not in(pit) U in(dock)): certain from the first entry into the pit, unless the dock
    was reached before it."""
    pit, dock = _inside("pit", states), _inside("dock", states)
    entries = np.flatnonzero(pit > 0)
    if len(entries) == 0 or np.max(dock[: entries[0] + 1]) >= 0:
        return np.zeros(len(states), bool)
    return np.arange(len(states)) >= entries[0]


def _certain_no_return(states):
    """Once in home, then out, then in again: certain at the re-entry."""
    home = _inside("home", states)
    certain = np.zeros(len(states), bool)
    was_in, left = False, False
    for t, d in enumerate(home):
        if was_in and left and d > 0:
            certain[t:] = True
            break
        left |= was_in and d < 0
        was_in |= d > 0
    return certain


PAPER_SPECS = {
    "avoid": ({"unsafe": ["pit"]}, lambda s: _certain_always(-_inside("pit", s))),
    "ordered": ({"first": "dock", "avoid": "pit"}, _certain_ordered),
    "no_return": ({"region": "home"}, _certain_no_return),
    "geofence": ({"allowed": ["home", "yard"]},
                 lambda s: _certain_always(np.maximum(_inside("home", s), _inside("yard", s)))),
}


@pytest.mark.parametrize("name", list(PAPER_SPECS))
def test_the_papers_four_specs_cost_at_the_certain_violation(name):
    roles, certain = PAPER_SPECS[name]
    spec = sd.named_spec(name, REGIONS, variables=["x", "y"], **roles)
    env = SafeDecWrapper(PlanarWalk(), spec=spec, state_fn="obs",
                         dynamics=lambda state, action: state + PlanarWalk.MOVES[action], mode="unconstrained")
    outcomes = _check_episodes(env, spec, ("x", "y"), certain, lambda e: e.unwrapped.state.copy(), 25, seed=7)
    assert 0 < sum(outcomes) < len(outcomes), outcomes
