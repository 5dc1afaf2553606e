"""Dynamics adapters: callables (scalar / vectorised), predict objects, exact
lookahead by simulation (the protocol, classic control, user get/set)."""

import copy
import os
import sys

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env import _core
from safedec_env.dynamics import (
    CallableDynamics,
    PredictDynamics,
    SimulationLookahead,
    as_dynamics,
    classic_control,
)

sys.path.insert(0, os.path.dirname(__file__))
from pointnav import PointNavEnv  # noqa: E402
from safedec_env.nav.envs.actions import ACTIONS, STRAFE_ACTIONS


def scalar_f(s, a):
    out = np.array(s, dtype=float)
    out[0] += 0.1 if a == 1 else -0.1 if a == 2 else 0.0
    return out


def vector_f(states, actions):
    out = np.array(states, dtype=float)
    out[:, 0] += np.where(actions == 1, 0.1, np.where(actions == 2, -0.1, 0.0))
    return out


def test_callable_scalar_and_vectorised_agree_and_are_detected():
    a = as_dynamics(scalar_f, n_actions=3)
    b = as_dynamics(vector_f, n_actions=3)
    s = [1.0, 2.0]
    np.testing.assert_array_equal(a.predict(s), b.predict(s))
    assert a.vectorized is False and b.vectorized is True
    np.testing.assert_array_equal(a.predict(s), [[1.0, 2.0], [1.1, 2.0], [0.9, 2.0]])
    # an explicit flag skips the detection
    c = CallableDynamics(vector_f, 3, vectorized=True)
    np.testing.assert_array_equal(c.predict(s), a.predict(s))
    assert callable(a) and a(s, 1).tolist() == [1.1, 2.0]


def test_detection_rejects_a_vectorised_call_that_broadcasts_wrongly():
    # f(states, actions) "works" on arrays but means something else: must fall back
    calls = []

    def f(s, a):
        calls.append(np.ndim(a))
        return np.asarray(s, float) + np.asarray(a, float).sum()

    model = as_dynamics(f, n_actions=3)
    np.testing.assert_array_equal(model.predict([0.0]), [[0.0], [1.0], [2.0]])
    assert model.vectorized is False


def test_action_values_follow_the_given_actions():
    model = as_dynamics(lambda s, a: np.asarray(s, float) + a, n_actions=2, actions=[5, 6])
    np.testing.assert_array_equal(model.predict([0.0]), [[5.0], [6.0]])


def test_errors_are_clear():
    with pytest.raises(TypeError, match="n_actions"):
        as_dynamics(scalar_f)
    with pytest.raises(TypeError, match="cannot use str as dynamics"):
        as_dynamics("unicycle")
    with pytest.raises(sd.ShapeError, match=r"returned shape \(3,\), expected \(2,\)"):
        as_dynamics(lambda s, a: np.zeros(3), n_actions=2, vectorized=False).predict([0.0, 0.0])
    with pytest.raises(sd.ShapeError):
        as_dynamics(scalar_f, n_actions=2).predict([[0.0]])
    with pytest.raises(sd.InvalidArgumentError, match="has 5 actions but 3"):
        as_dynamics(sd.Unicycle(ACTIONS), n_actions=3)


def test_unicycle_passes_through_and_predict_objects_are_wrapped():
    u = sd.Unicycle(STRAFE_ACTIONS)
    assert as_dynamics(u, n_actions=7) is u

    class Model:
        def predict(self, state):
            return np.stack([np.asarray(state, float)] * 4)

    with pytest.raises(TypeError, match="no n_actions"):
        as_dynamics(Model())
    m = as_dynamics(Model(), n_actions=4)
    assert isinstance(m, PredictDynamics) and m.predict([1.0, 2.0]).shape == (4, 2)
    with pytest.raises(sd.ShapeError):
        as_dynamics(Model(), n_actions=3).predict([1.0])


def test_simulation_of_a_protocol_env_equals_the_unicycle_and_leaves_env_untouched():
    env = PointNavEnv()
    env.reset(seed=3)
    env.step(2)
    sim = as_dynamics(env)
    assert isinstance(sim, SimulationLookahead) and sim.in_place_actions == [2, 3, 4]
    before = env.safedec_snapshot()
    s = env.safedec_state()
    np.testing.assert_array_equal(sim.predict(s), sd.Unicycle(ACTIONS).predict(s))
    after = env.safedec_snapshot()
    np.testing.assert_array_equal(before[0], after[0])
    assert before[1:3] == after[1:3]
    # predicting from a state it never saw is refused without set_state
    with pytest.raises(sd.InvalidArgumentError, match="set_state"):
        sim.predict(s + 1.0)


def test_core_lookahead_by_simulation_equals_lookahead_on_the_model():
    env = PointNavEnv()
    env.reset(seed=0)
    spec = sd.named_spec("avoid", env.regions, **env.spec_roles)
    monitor = spec.monitor()
    for a in (0, 0):  # two steps towards the hazard: one action violates, the others search 3 deep
        monitor.push(env.safedec_state())
        env.step(a)
    s = env.safedec_state()
    monitor.push(s)
    sim = as_dynamics(env)
    sim.sync()
    exact = _core.lookahead(sim, s, 3, monitor.peek_sequences)
    model = _core.lookahead(sd.Unicycle(ACTIONS), s, 3, monitor.peek_sequences)
    np.testing.assert_array_equal(exact, model)
    assert (exact < 0).any() and (exact >= 0).any()
    np.testing.assert_array_equal(env.safedec_state(), s)
    assert sim.sim_steps > 5 * 5  # the surviving paths were expanded by simulation


def test_cartpole_simulation_matches_a_copy_of_the_env():
    env = gym.make("CartPole-v1")
    env.reset(seed=1)
    for a in (0, 1, 1):
        env.step(a)
    sim = as_dynamics(env)
    s = np.array(env.unwrapped.state, dtype=float)
    pred = sim.predict(s)
    for a in range(2):
        twin = copy.deepcopy(env.unwrapped)
        twin.step(a)
        np.testing.assert_array_equal(pred[a], np.asarray(twin.state, float))
    np.testing.assert_array_equal(env.unwrapped.state, s)
    # classic control can start from any state (set_state)
    other = sim.predict(s * 0.5)
    assert other.shape == (2, 4) and not np.array_equal(other, pred)
    np.testing.assert_array_equal(env.unwrapped.state, s)


@pytest.mark.parametrize("env_id,n", [("Acrobot-v1", 3), ("MountainCar-v0", 3)])
def test_other_classic_control_envs(env_id, n):
    env = gym.make(env_id)
    env.reset(seed=0)
    sim = classic_control(env)
    s = np.array(env.unwrapped.state, dtype=float)
    assert sim.predict(s).shape == (n, s.shape[0])
    np.testing.assert_array_equal(env.unwrapped.state, s)


def test_user_supplied_get_set_pair():
    env = gym.make("CartPole-v1")
    env.reset(seed=2)
    sim = SimulationLookahead(
        env,
        snapshot=lambda u: np.array(u.state, float).copy(),
        restore=lambda u, snap: setattr(u, "state", snap.copy()),
        state=lambda u: np.array(u.state, float),
    )
    s = np.array(env.unwrapped.state, float)
    np.testing.assert_array_equal(sim.predict(s), classic_control(env).predict(s))


def test_envs_that_cannot_be_simulated_are_refused():
    with pytest.raises(TypeError, match="safedec_snapshot"):
        as_dynamics(gym.make("FrozenLake-v1"))
    with pytest.raises(TypeError, match="classic_control supports"):
        classic_control(gym.make("FrozenLake-v1"))
