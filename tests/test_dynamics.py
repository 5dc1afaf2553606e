"""The Python face of the unicycle model: shapes, geometry, pose placement,
noise determinism, pickling and the errors bad input gets."""

import math
import pickle

import numpy as np
import pytest

import safedec_env as sd
from safedec_env.nav.envs.actions import ACTIONS, STRAFE_ACTIONS


def test_default_table_and_predict_shape():
    model = sd.Unicycle(ACTIONS)
    assert model.n_actions == 5
    assert model.action_names == ["move_ahead", "move_back", "rotate_left", "rotate_right", "end"]
    assert model.in_place_actions == [2, 3, 4]
    assert model.no_op_actions == [4]  # turns stay in place but turn
    out = model.predict(np.zeros(3))
    np.testing.assert_array_equal(out[4], np.zeros(3))
    assert model.actions[0] == {"name": "move_ahead", "forward": 0.25, "lateral": 0.0, "turn": 0.0}
    out = model.predict(np.zeros(3))
    assert out.shape == (5, 3) and out.dtype == np.float64
    np.testing.assert_allclose(out[0], [0.25, 0.0, 0.0])
    np.testing.assert_allclose(out[2], [0.0, 0.0, math.radians(30)])
    assert model.action_index("end") == 4


def test_forward_at_heading_90_degrees_moves_along_y():
    model = sd.Unicycle([{"name": "f", "forward": 1.0}])
    np.testing.assert_allclose(model.predict([2.0, 3.0, math.pi / 2]), [[2.0, 4.0, math.pi / 2]], atol=1e-12)


def test_strafe_table():
    model = sd.Unicycle(STRAFE_ACTIONS)
    assert model.n_actions == 7
    left = model.action_index("strafe_left")
    np.testing.assert_allclose(model.predict([0.0, 0.0, math.pi / 2])[left], [-0.25, 0.0, math.pi / 2], atol=1e-12)
    assert model.in_place_actions == [2, 3, 4]
    assert "strafe" in repr(model)


def test_pose_inside_a_longer_state():
    model = sd.Unicycle(ACTIONS, pose_indices=(1, 2, 0), state_dim=4)
    out = model.predict([0.0, 1.0, 1.0, 9.0])  # (theta, x, y, v)
    np.testing.assert_allclose(out[0], [0.0, 1.25, 1.0, 9.0])
    np.testing.assert_allclose(out[2], [math.radians(30), 1.0, 1.0, 9.0])


def test_rollout_rollout_all_batch_and_call_agree():
    model = sd.Unicycle(STRAFE_ACTIONS)
    x0 = np.array([0.3, -0.2, 1.0])
    seq = [0, 2, 5, 1]
    states = model.rollout(x0, seq)
    assert states.shape == (4, 3)
    prev = x0
    for k, a in enumerate(seq):
        np.testing.assert_array_equal(states[k], model.predict(prev)[a])
        np.testing.assert_array_equal(states[k], model(prev, a))
        prev = states[k]
    all_seqs = model.rollout_all(x0, 2)
    assert all_seqs.shape == (49, 2, 3)
    np.testing.assert_array_equal(all_seqs[5 * 7 + 3], model.rollout(x0, [5, 3]))
    batch = model.predict_batch(np.stack([x0, np.zeros(3)]))
    assert batch.shape == (2, 7, 3)
    np.testing.assert_array_equal(batch[0], model.predict(x0))


def test_noise_only_in_step_and_seeded():
    def trajectory(model):
        x = np.zeros(3)
        out = []
        for k in range(30):
            x = model.step(x, k % 5)
            out.append(x)
        return np.array(out)

    noisy = sd.Unicycle(ACTIONS, noise=(0.01, math.radians(1)), seed=5)
    np.testing.assert_array_equal(noisy.predict([0.0, 0.0, 0.0]), sd.Unicycle(ACTIONS).predict([0.0, 0.0, 0.0]))
    a = trajectory(sd.Unicycle(ACTIONS, noise=(0.01, math.radians(1)), seed=5))
    b = trajectory(sd.Unicycle(ACTIONS, noise=(0.01, math.radians(1)), seed=5))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, trajectory(sd.Unicycle(ACTIONS, noise=(0.01, math.radians(1)), seed=6)))
    clean = trajectory(sd.Unicycle(ACTIONS))
    assert 0 < np.abs(a - clean).max() < 0.5
    model = sd.Unicycle(ACTIONS, noise=(0.01, 0.0), seed=1)
    first = model.step([0.0, 0.0, 0.0], 4)
    model.reseed(1)
    np.testing.assert_array_equal(model.step([0.0, 0.0, 0.0], 4), first)


def test_pickle_keeps_table_and_noise_stream():
    model = sd.Unicycle([{"name": "go", "forward": 0.5, "turn": 0.1}, {"name": "stop"}], noise=(0.02, 0.01), seed=9)
    for _ in range(3):
        model.step([0.0, 0.0, 0.0], 0)
    copy = pickle.loads(pickle.dumps(model))
    assert copy.actions == model.actions and copy.noise == model.noise and copy.seed == 9
    np.testing.assert_array_equal(copy.step([0.0, 0.0, 0.0], 0), model.step([0.0, 0.0, 0.0], 0))
    assert repr(copy) == "Unicycle(actions=['go', 'stop'], pose_indices=(0, 1, 2), state_dim=3, noise=(0.02, 0.01))"


@pytest.mark.parametrize(
    "kwargs, error, text",
    [
        ({"actions": []}, sd.InvalidArgumentError, "empty"),
        ({"actions": "fancy"}, sd.InvalidArgumentError, "needs its action table"),
        ({"actions": None}, sd.InvalidArgumentError, "safedec_env.nav.envs.actions.ACTIONS"),
        ({"actions": [{"name": "a", "angle": 1.0}]}, sd.InvalidArgumentError, "unknown key `angle`"),
        ({"actions": [{"forward": 1.0}]}, sd.InvalidArgumentError, "no \"name\""),
        ({"actions": [{"name": "a", "forward": float("nan")}]}, sd.NonFiniteError, "forward"),
        ({"actions": [{"name": "a"}, {"name": "a"}]}, sd.InvalidArgumentError, "unique"),
        ({"pose_indices": (0, 1, 3)}, sd.InvalidArgumentError, "state_dim"),
        ({"noise": (-0.1, 0.0)}, sd.InvalidArgumentError, ">= 0"),
    ],
)
def test_constructor_refuses_bad_tables(kwargs, error, text):
    if kwargs == {"actions": None}:  # no table at all: the same message
        with pytest.raises(sd.InvalidArgumentError, match="needs its action table"):
            sd.Unicycle()
    with pytest.raises(error, match=None) as info:
        sd.Unicycle(**{"actions": ACTIONS, **kwargs})
    assert text in str(info.value)


def test_bad_states_are_refused():
    model = sd.Unicycle(ACTIONS)
    with pytest.raises(sd.ShapeError, match="state_dim = 3"):
        model.predict([0.0, 0.0])
    with pytest.raises(sd.ShapeError, match="1-D"):
        model.predict(np.zeros((2, 3)))
    with pytest.raises(sd.NonFiniteError, match=r"state\[2\]"):
        model.predict([0.0, 0.0, float("nan")])
    with pytest.raises(sd.InvalidArgumentError, match="out of range"):
        model.rollout([0.0, 0.0, 0.0], [0, 7])
    with pytest.raises(sd.InvalidArgumentError, match="horizon"):
        model.rollout_all([0.0, 0.0, 0.0], 30)
    with pytest.raises(sd.ShapeError):
        model.predict_batch(np.zeros((2, 4)))
    with pytest.raises(TypeError):
        sd.Unicycle(actions={"name": "a"})
