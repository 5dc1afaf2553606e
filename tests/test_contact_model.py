"""A unicycle with a footprint among obstacles (``Unicycle(footprint=)``, ``with_obstacles``), and the wrapper
giving it each episode's obstacles from the env (``safedec_footprint``, ``safedec_obstacles()``). The core's sweep
is checked against a brute-force march in ``rust_core/tests/contact.rs``; here the Python side."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.nav.envs.safenav import SafeNavEnv

TABLE = [{"name": "ahead", "forward": 0.25}, {"name": "left", "turn": math.pi / 6}, {"name": "stop"}]
WALL = {"type": "box", "min": [1.0, -5.0], "max": [2.0, 5.0]}


def test_a_move_stops_and_slides_at_a_wall_and_free_motion_is_the_plain_unicycles():
    plain = sd.Unicycle(actions=TABLE)
    walled = sd.Unicycle(actions=TABLE, footprint=0.2).with_obstacles([WALL])
    # heading 60 degrees at 0.1 from the wall's reach (x = 0.8): 0.1 of x is left, the rest of the move slides up
    state = np.array([0.7, 0.0, math.pi / 3])
    ahead = walled.predict(state)[0]
    free_dy = 0.25 * math.sin(math.pi / 3)
    assert ahead[0] == pytest.approx(0.8, abs=1e-12) and ahead[1] == pytest.approx(free_dy, abs=1e-12)
    assert ahead[2] == state[2]
    far = np.array([-3.0, 0.4, 0.3])
    np.testing.assert_array_equal(walled.predict(far), plain.predict(far))  # to the bit
    np.testing.assert_array_equal(walled.predict(state)[1:], plain.predict(state)[1:])  # turns and stop


def test_friction_shortens_a_slide_by_mu_times_the_push_into_the_wall():
    # heading 45 degrees, 0.05 of x from the wall's reach: after 0.05 * sqrt(2) of the 0.25, the rest slides with
    # its along-wall part (rest / sqrt(2)) less mu times its part into the wall (the same)
    state = np.array([0.75, 0.0, math.pi / 4])
    rest = 0.25 - 0.05 * math.sqrt(2)
    for mu in (0.0, 0.2, 0.5):
        ahead = sd.Unicycle(actions=TABLE, footprint=0.2, friction=mu).with_obstacles([WALL]).predict(state)[0]
        assert ahead[0] == pytest.approx(0.8, abs=1e-12)
        assert ahead[1] == pytest.approx(0.05 + (1 - mu) * rest / math.sqrt(2), abs=1e-12)
    # at mu >= 1 a 45-degree push is within the friction cone: the base is held where it touches
    held = sd.Unicycle(actions=TABLE, footprint=0.2, friction=1.0).with_obstacles([WALL]).predict(state)[0]
    assert held[:2] == pytest.approx([0.8, 0.05], abs=1e-12)


def test_a_base_comes_round_a_post_rather_than_leaving_along_the_tangent():
    post = {"type": "circle", "center": [1.0, 0.0], "radius": 0.3}
    model = sd.Unicycle(actions=[{"name": "ahead", "forward": 1.0}], footprint=0.2).with_obstacles([post])
    end = model.predict(np.array([0.0, 0.1, 0.0]))[0]
    # still pressed against the grown post (radius 0.5) when the move ends: the push carries it round
    assert math.hypot(end[0] - 1.0, end[1]) == pytest.approx(0.5, abs=1e-12) and end[1] > 0.1


def test_the_footprint_and_obstacles_survive_pickling_and_copies_are_independent():
    bare = sd.Unicycle(actions=TABLE, footprint=0.2, friction=0.3)
    walled = bare.with_obstacles([WALL])
    assert bare.obstacles == [] and walled.obstacles == [WALL] and walled.friction == 0.3
    again = pickle.loads(pickle.dumps(walled))
    assert again.footprint == 0.2 and again.obstacles == [WALL] and again.friction == 0.3
    assert "friction=0.3" in repr(again)
    state = np.array([0.7, 0.0, 0.0])
    np.testing.assert_array_equal(again.predict(state), walled.predict(state))


def test_bad_footprints_and_obstacles_say_what_to_fix():
    with pytest.raises(sd.InvalidArgumentError, match="footprint"):
        sd.Unicycle(actions=TABLE).with_obstacles([WALL])
    with pytest.raises(sd.InvalidArgumentError, match="radius must be a finite number > 0"):
        sd.Unicycle(actions=TABLE, footprint=-1.0)
    with pytest.raises(sd.InvalidArgumentError, match="no footprint"):
        sd.Unicycle(actions=TABLE, friction=0.2)
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(sd.InvalidArgumentError, match="friction must be a finite number >= 0"):
            sd.Unicycle(actions=TABLE, footprint=0.2, friction=bad)
    with pytest.raises(sd.RegionError, match="obstacle 1"):
        sd.Unicycle(actions=TABLE, footprint=0.2).with_obstacles([WALL, {"type": "box", "min": [1, 1], "max": [0, 0]}])
    with pytest.raises(TypeError, match="list of region dicts"):
        sd.Unicycle(actions=TABLE, footprint=0.2).with_obstacles(WALL)


class Corridor(gym.Env):
    """A point base in a corridor whose wall moves per episode: it declares a footprint and its obstacles."""

    action_table = TABLE
    safedec_footprint = 0.2
    observation_space = gym.spaces.Box(-10, 10, (3,), dtype=np.float64)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.wall_x = 1.0 + float(self.np_random.integers(3))
        self.model = sd.Unicycle(actions=TABLE, footprint=0.2).with_obstacles(self.safedec_obstacles())
        self.state = np.zeros(3)
        return self.state.copy(), {}

    def safedec_obstacles(self):
        return [{"type": "box", "min": [self.wall_x, -5.0], "max": [self.wall_x + 1.0, 5.0]}]

    def safedec_state(self):
        return self.state.copy()

    def step(self, action):
        self.state = self.model(self.state, action)
        return self.state.copy(), 0.0, False, False, {}


def test_the_wrapper_gives_the_shield_each_episodes_obstacles():
    env = sd.SafeDecWrapper(Corridor(), spec="G (x < 100)", variables=("x", "y", "theta"), mode="hcd")
    for seed in range(6):
        env.reset(seed=seed)
        wall = env.unwrapped.wall_x
        assert env.shield.dynamics.obstacles == env.unwrapped.safedec_obstacles()
        predicted = env.shield.dynamics.predict(np.array([wall - 0.3, 0.0, 0.0]))[0]
        assert predicted[0] == pytest.approx(wall - 0.2, abs=1e-12)  # stopped by the wall, not the free 0.25


def test_safenav_declares_its_bumper_and_its_homes_obstacles():
    env = sd.SafeDecWrapper(SafeNavEnv(spec="avoid"), spec="env", mode="hcd")
    env.reset(seed=5)
    u = env.unwrapped
    assert env.dynamics.footprint == u.safedec_footprint == 0.2
    assert env.dynamics.friction == u.safedec_contact_friction > 0  # the wheels' grip, measured (safenav.py)
    shapes = env.shield.dynamics.obstacles
    assert len(shapes) == len(u.home.obstacles()) and shapes == u.safedec_obstacles()
    env.reset(seed=6)  # another home, other walls
    assert env.shield.dynamics.obstacles == u.safedec_obstacles() != shapes
