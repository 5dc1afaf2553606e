"""Learned dynamics (safedec_env.learned) and the one calibration API (safedec_env.calibration) for envs that
cannot be simulated: the fitted models are checked against least squares and a system they can represent
exactly, the one-step error is measured on held-out seeds, and ``margin="auto"`` measures the wrapper's own
model against the env's true steps (the errors recomputed here by hand from the same transitions)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.calibration import Calibration, calibrate, resolve_margin, robustness_errors, spec_atoms
from safedec_env.learned import LearnedDynamics, Transitions, rollouts

pytest.importorskip("sklearn")

CARTPOLE = ("x", "x_dot", "theta", "theta_dot")


def _cartpole():
    return gym.make("CartPole-v1")


def _state(env):
    return np.array(env.unwrapped.state, dtype=float)


@pytest.fixture(scope="module")
def cartpole_data():
    return rollouts(_cartpole, _state, 1500, seed=0), rollouts(_cartpole, _state, 400, seed=10_000)


def test_the_linear_model_is_least_squares_per_action(cartpole_data):
    data, held = cartpole_data
    model = LearnedDynamics.fit(data, kind="linear", held_out=held)
    for a in range(2):
        rows = data.actions == a
        X = np.hstack([np.ones((rows.sum(), 1)), data.states[rows]])
        coef, *_ = np.linalg.lstsq(X, data.next_states[rows] - data.states[rows], rcond=None)
        s = held.states[7]
        np.testing.assert_allclose(model.predict(s)[a], s + np.r_[1.0, s] @ coef, rtol=0, atol=1e-6)


def test_the_held_out_error_is_measured_on_disjoint_seeds_and_beats_standing_still(cartpole_data):
    data, held = cartpole_data
    model = LearnedDynamics.fit(data, kind="linear", held_out=held)
    err = model.error
    assert err["samples"] == len(held) and err["seeds"][0] == 10_000
    still = np.sqrt(np.mean((held.next_states - held.states) ** 2, axis=0))
    assert np.all(np.asarray(err["rmse"]) < 0.2 * still)
    # the error is that of the model's own predictions
    predicted = np.array([model.predict(s)[a] for s, a in zip(held.states, held.actions)])
    np.testing.assert_allclose(err["rmse"], np.sqrt(np.mean((predicted - held.next_states) ** 2, axis=0)), rtol=1e-6)
    with pytest.raises(sd.InvalidArgumentError, match="share episode seeds"):
        LearnedDynamics.fit(data, held_out=rollouts(_cartpole, _state, 50, seed=0))


def test_the_quadratic_model_recovers_a_quadratic_system_the_linear_one_cannot():
    rng = np.random.default_rng(0)
    states = rng.uniform(-1, 1, (600, 2))
    actions = rng.integers(0, 2, 600)
    step = lambda s, a: s + np.c_[s[:, 0] ** 2 - 0.5 * a, (1 + a) * s[:, 0] * s[:, 1]]  # noqa: E731
    train = Transitions(states[:400], actions[:400], step(states[:400], actions[:400]), seeds=[0])
    held = Transitions(states[400:], actions[400:], step(states[400:], actions[400:]), seeds=[1])
    quadratic = LearnedDynamics.fit(train, kind="quadratic", held_out=held, ridge=1e-12)
    linear = LearnedDynamics.fit(train, kind="linear", held_out=held)
    assert max(quadratic.error["max"]) < 1e-6 < min(linear.error["max"])


def test_the_network_fits_and_predicts_every_action(cartpole_data):
    data, held = cartpole_data
    model = LearnedDynamics.fit(data, kind="mlp", held_out=held, hidden=(32,))
    assert model.predict(held.states[0]).shape == (2, 4)
    still = np.sqrt(np.mean((held.next_states - held.states) ** 2, axis=0))
    assert np.all(np.asarray(model.error["rmse"]) < still)


def test_bad_inputs_are_refused():
    with pytest.raises(sd.InvalidArgumentError, match="kind must be"):
        LearnedDynamics.fit(Transitions(np.zeros((2, 1)), [0, 1], np.zeros((2, 1))), kind="cubic")
    with pytest.raises(sd.InvalidArgumentError, match=r"action\(s\) \[1\]"):
        LearnedDynamics.fit(Transitions(np.zeros((2, 1)), [0, 0], np.zeros((2, 1))), n_actions=2)
    with pytest.raises(sd.ShapeError):
        Transitions(np.zeros((2, 1)), [0], np.zeros((2, 1)))
    with pytest.raises(sd.InvalidArgumentError, match="NaN"):
        Transitions(np.full((1, 1), np.nan), [0], np.zeros((1, 1)))


# ------------------------------------------------------------------ calibration

def test_robustness_errors_are_the_largest_atom_error_of_each_step(cartpole_data):
    data, _ = cartpole_data
    model = LearnedDynamics.fit(data, kind="linear")
    spec = sd.Spec("G (abs(theta) < 0.2) and F[0,50] (x > 0.1)", variables=CARTPOLE)
    assert [str(a) for a in spec_atoms(spec)] == ["abs(theta) < 0.2", "x > 0.1"]
    errors = robustness_errors("CartPole-v1", model, spec, _state, samples=300, seed=50_000)
    # by hand, on the same seeded random transitions
    steps = rollouts(_cartpole, _state, 300, seed=50_000)
    predicted = np.array([model.predict(s)[a] for s, a in zip(steps.states, steps.actions)])
    by_hand = np.maximum(np.abs(np.abs(steps.next_states[:, 2]) - np.abs(predicted[:, 2])),
                         np.abs(steps.next_states[:, 0] - predicted[:, 0]))
    np.testing.assert_allclose(errors, by_hand, rtol=0, atol=1e-15)


def test_margin_auto_calibrates_the_wrappers_own_model(cartpole_data):
    data, _ = cartpole_data
    model = LearnedDynamics.fit(data, kind="linear")
    env = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(theta) < 0.2)", variables=CARTPOLE, state_fn=_state,
                            dynamics=model, margin="auto:0.99")
    cal = env.margin_calibration
    assert isinstance(cal, Calibration) and cal.quantile == 0.99 and env.shield.config.margin == cal.margin > 0
    errors = robustness_errors("CartPole-v1", model, sd.Spec("G (abs(theta) < 0.2)", variables=CARTPOLE), _state,
                               samples=cal.samples, seed=cal.seeds[0])
    assert cal.margin == float(np.quantile(errors, 0.99, method="inverted_cdf"))
    assert 0.9 <= cal.coverage <= 1.0 and cal.seeds == (50_000, 60_000)
    assert "held-out" in cal.describe()


def test_a_calibration_object_or_the_envs_own_is_used_as_given():
    cal = Calibration(0.25, 0.9, 10, 0.1, 0.3, 0.9, 10)
    env = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(theta) < 0.2)", variables=CARTPOLE,
                            dynamics="simulate", margin=cal)
    assert env.margin_calibration is cal and env.shield.config.margin == 0.25

    inner = gym.make("CartPole-v1")
    inner.unwrapped.safedec_calibration = lambda quantile: Calibration(quantile / 10, quantile, 1, 0, 0, 1, 1)
    assert resolve_margin("auto:0.5", inner, None, None, None).margin == 0.05
    with pytest.raises(sd.InvalidArgumentError, match="calibration"):
        resolve_margin(object(), inner, None, None, None)


def test_exact_lookahead_needs_no_margin_and_seeds_must_not_overlap():
    env = gym.make("CartPole-v1")
    from safedec_env.dynamics import classic_control

    assert calibrate(env, classic_control(env), None).margin == 0.0
    with pytest.raises(sd.InvalidArgumentError, match="overlap"):
        calibrate(env, lambda s, a: s, None, seed=0, held_out_seed=10, samples=100)
