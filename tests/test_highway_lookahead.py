"""highway-env's lookahead (``safedec_env.dynamics.highway``) is not clairvoyant by default.

intersection-v0 spawns cars in every step (with the env's generator) and gives them random behaviours (with the
road's, the same generator): a lookahead that copied the generator would foresee the spawns, and a real road left
with a copied generator would drift off the episode it would have had. The default lookahead draws fresh numbers
(SimulationLookahead's own generator); ``clairvoyant=True`` replays the env's next draws, on request.
"""

import numpy as np
import pytest

pytest.importorskip("highway_env")

import gymnasium as gym  # noqa: E402

import safedec_env as sd  # noqa: E402
from safedec_env.dynamics import highway  # noqa: E402

CONFIG = {"duration": 6}


def traffic(u):
    """Every vehicle on the road, summed: a random spawn or behaviour shows in it."""
    vs = u.road.vehicles
    return np.array([len(vs), sum(float(v.position[0]) for v in vs), sum(float(v.position[1]) for v in vs),
                     sum(float(v.speed) for v in vs)])


def make(seed=0, steps=2):
    import highway_env  # noqa: F401

    env = gym.make("intersection-v0", config=CONFIG)
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(1)
    return env


def generator_state(env):
    return env.unwrapped.np_random.bit_generator.state


def test_the_lookahead_never_sees_the_envs_next_draw():
    env = make()
    u = env.unwrapped
    assert u.road.np_random is u.np_random  # one stream for the env's and the road's draws, as reset built it
    before = generator_state(env)
    fresh = highway(env, traffic, seed=3).successors()
    oracle = highway(env, traffic, seed=3, clairvoyant=True).successors()
    assert generator_state(env) == before  # neither variant draws from the env's generator
    # advance the env's generator: only a lookahead that reads it can tell
    u.np_random.random(7)
    assert np.array_equal(highway(env, traffic, seed=3).successors(), fresh)
    assert not np.array_equal(highway(env, traffic, seed=3, clairvoyant=True).successors(), oracle)
    # and the default's draws are the lookahead's own: another seed, other spawns
    assert not np.array_equal(highway(env, traffic, seed=4).successors(), fresh)


def test_only_the_clairvoyant_lookahead_foresees_the_next_state():
    env = make(seed=1, steps=0)
    rng = np.random.default_rng(0)
    hits = {False: 0, True: 0}
    steps = 0
    while True:
        predicted = {c: highway(env, traffic, seed=5, clairvoyant=c).successors() for c in (False, True)}
        a = int(rng.integers(3))
        _, _, term, trunc, _ = env.step(a)
        actual = traffic(env.unwrapped)
        for c in (False, True):
            hits[c] += bool(np.array_equal(predicted[c][a], actual))
        steps += 1
        if term or trunc:
            break
    assert steps >= 3
    assert hits[True] == steps           # replaying the env's draws predicts exactly what happens
    assert hits[False] < steps           # fresh draws do not know where the next car appears


def _episode(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [np.asarray(obs).copy()]
    for a in actions:
        obs, reward, term, trunc, _ = env.step(a)
        out.append((np.asarray(obs).copy(), float(reward), bool(term), bool(trunc)))
        if term or trunc:
            break
    return out


def _same(a, b):
    assert len(a) == len(b)
    assert np.array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:]


@pytest.mark.parametrize("clairvoyant", [False, True])
def test_looking_ahead_does_not_change_the_episode(clairvoyant):
    import highway_env  # noqa: F401

    actions = np.random.default_rng(2).integers(3, size=40).tolist()
    bare = _episode(gym.make("intersection-v0", config=CONFIG), actions, seed=4)
    inner = gym.make("intersection-v0", config=CONFIG)
    model = highway(inner, lambda u: [float(u.vehicle.crashed)], clairvoyant=clairvoyant)
    shielded = sd.SafeDecWrapper(inner, spec="G (crashed < 0.5)", variables=("crashed",), dynamics=model,
                                 mode="unconstrained")
    watched = _episode(shielded, actions, seed=4)
    assert model.sim_steps >= 3 * (len(watched) - 1)  # it did look ahead at every step
    _same(bare, watched)


def test_highway_refuses_an_env_without_a_road():
    with pytest.raises(TypeError, match="highway-env"):
        highway(gym.make("CartPole-v1"), lambda u: [0.0])
