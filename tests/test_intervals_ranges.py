"""Declared variable ranges (issue 11): samples not yet seen keep each variable
within its declared range, so the robust satisfaction intervals are tighter.

The brute force below scores completions with ``Spec.robustness`` (the offline
semantics that tests/test_rtamt_oracle.py checks against rtamt); the intervals
come from the monitor's incremental interval evaluation, a different code path.
"""

import copy
import itertools
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.nav.envs.actions import ACTIONS

DEADLINE = "G (p > 0.5 -> F[0,3] q > 0.5)"


def test_ranges_are_declared_read_back_and_pickled():
    spec = sd.Spec("G (abs(x) < 2) and F[0,5] v > 0.5", variables=("x", "v"), ranges={"x": (-2.4, 2.4), "v": (None, 1)})
    assert spec.ranges == {"x": (-2.4, 2.4), "v": (-np.inf, 1.0)}
    assert "ranges={x: (-2.4, 2.4), v: (-inf, 1)}" in repr(spec)
    assert pickle.loads(pickle.dumps(spec)) == spec
    assert spec != sd.Spec(str(spec), variables=("x", "v")), "the ranges are part of the spec"
    assert spec.with_ranges({}).ranges == {} and spec.with_ranges({}) == sd.Spec(str(spec), variables=("x", "v"))
    monitor = spec.monitor()
    monitor.push([0.0, 0.0])
    restored = pickle.loads(pickle.dumps(monitor))
    assert restored.spec.ranges == spec.ranges and restored.bounds() == monitor.bounds()
    regions = {"hazard": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}}
    named = sd.named_spec("avoid", regions, ranges={"x": (-5, 5), "y": (-5, 5)})
    assert named.ranges == {"x": (-5.0, 5.0), "y": (-5.0, 5.0)}


@pytest.mark.parametrize(
    "ranges,error,match",
    [
        ({"vv": (0, 1)}, sd.InvalidArgumentError, r"`vv` is not a variable of the spec; its variables are x, v; did you mean `v`\?"),
        ({"x": (float("nan"), 1)}, sd.NonFiniteError, "not NaN"),
        ({"x": (2, 1)}, sd.InvalidArgumentError, r"lo <= hi"),
        ({"x": (np.inf, None)}, sd.InvalidArgumentError, "no value satisfies"),
        ({"x": 3}, TypeError, r"must be a pair \(lo, hi\)"),
        ({"x": ("a", 1)}, TypeError, "a bound is a number or None"),
        ([("x", 0, 1)], TypeError, "must be a dict"),
    ],
)
def test_bad_ranges_say_what_to_fix(ranges, error, match):
    with pytest.raises(error, match=match):
        sd.Spec("G x > 0", variables=("x", "v"), ranges=ranges)
    with pytest.raises(error, match=match):
        sd.Shield(sd.Spec("G x > 0", variables=("x", "v")), n_actions=2, ranges=ranges)


def test_a_deadline_the_ranges_cannot_meet_is_violated_at_once():
    spec = sd.Spec("F[0,5] x > 3", variables=("x",))
    lower, upper = spec.monitor().peek_bounds([[0.0]])
    assert upper.tolist() == [np.inf]  # open: x may still exceed 3
    lower, upper = spec.with_ranges({"x": (-2.4, 2.4)}).monitor().peek_bounds([[0.0]])
    assert lower.tolist() == [-3.0] and upper.tolist() == [2.4 - 3.0]
    # in a shield: q never exceeds 0.4, so a pick-up can never be delivered
    deadline = sd.Spec(DEADLINE, variables=("p", "q"))
    candidates = np.array([[1.0, 0.0], [0.0, 0.0]])  # pick up / wait
    free = sd.Shield(deadline, n_actions=2, rule="possible")
    assert free.observe([0.0, 0.0], candidates=candidates).mask.tolist() == [True, True]
    ranged = sd.Shield(deadline, n_actions=2, rule="possible", ranges={"q": (0.0, 0.4)})
    assert ranged.spec.ranges == {"q": (0.0, 0.4)}
    scores = ranged.observe([0.0, 0.0], candidates=candidates)
    assert scores.mask.tolist() == [False, True]
    # the cautious rule: certain once every later sample satisfies the spec
    safe = sd.Shield(sd.Spec("G x < 3", variables=("x",)), n_actions=2, rule="certain", ranges={"x": (-1, 2)})
    assert safe.observe([0.0], candidates=[[1.0], [2.5]]).mask.tolist() == [True, True]
    unbounded = sd.Shield(sd.Spec("G x < 3", variables=("x",)), n_actions=2, rule="certain")
    assert unbounded.observe([0.0], candidates=[[1.0], [2.5]]).dead_end


@pytest.mark.parametrize("text", [DEADLINE, "G (p < 0.8) or (p < 0.8 U[0,2] q > 0.5)", "F[1,2] (p > 0.5 and q < 0.2)", "G (H[0,1] p < 0.5 or q > 0.3)"])
def test_every_completion_within_the_ranges_lies_in_the_interval(text):
    ranges = {"p": (0.0, 1.0), "q": (0.1, 0.6)}
    spec = sd.Spec(text, variables=("p", "q"), ranges=ranges)
    letters = [np.array([p, q]) for p in (0.0, 0.5, 1.0) for q in (0.1, 0.35, 0.6)]
    rng = np.random.default_rng(3)
    horizon = spec.horizon if spec.horizon is not None else 3
    for _ in range(20):
        prefix = [letters[i] for i in rng.integers(0, len(letters), int(rng.integers(1, 4)))]
        monitor = spec.monitor()
        for s in prefix:
            monitor.push(s)
        lower, upper = monitor.bounds()
        values = [spec.robustness(np.array(prefix + list(tail))) for tail in itertools.product(letters, repeat=min(horizon + 1, 3))]
        assert lower <= min(values) and max(values) <= upper, (text, prefix)
        free = sd.Spec(text, variables=("p", "q")).monitor()
        for s in prefix:
            free.push(s)
        free_lower, free_upper = free.bounds()
        assert free_lower <= lower and upper <= free_upper


def test_a_state_outside_its_range_warns_once_an_episode():
    spec = sd.Spec("G x < 3", variables=("x", "v"))
    shield = sd.Shield(spec, n_actions=2, ranges={"x": (-2.4, 2.4)})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        shield.observe([0.0, 50.0], candidates=[[0.0, 0.0], [0.1, 0.0]])  # v has no range
        shield.observe([2.6, 0.0], candidates=[[0.0, 0.0], [0.1, 0.0]])
        shield.observe([2.7, 0.0], candidates=[[0.0, 0.0], [0.1, 0.0]])
        assert [w.category for w in caught] == [sd.RangeWarning]
        assert "`x` = 2.6 outside its declared range [-2.4, 2.4]" in str(caught[0].message)
        assert shield.monitor.robustness() == pytest.approx(3 - 2.7), "the state is used as observed"
        shield.reset()
        shield.commit([-3.0, 0.0])
        assert len(caught) == 2
        monitor = spec.with_ranges({"x": (-1, 1)}).monitor()
        monitor.push([5.0, 0.0])
        assert len(caught) == 3 and caught[2].category is sd.RangeWarning


def test_the_shield_keeps_its_ranges_across_specs_and_pickling():
    regions = {"r1": {"type": "circle", "center": [1.0, 0.0], "radius": 0.3}}
    shield = sd.Shield(sd.named_spec("avoid", regions), dynamics=sd.Unicycle(ACTIONS), ranges={"x": (-2, 2), "y": (-2, 2)})
    shield.reset(sd.named_spec("avoid", {"r1": {"type": "circle", "center": [0.0, 1.0], "radius": 0.3}}))
    assert shield.spec.ranges == {"x": (-2.0, 2.0), "y": (-2.0, 2.0)}
    shield.observe([0.0, 0.0, 0.0])
    for clone in (pickle.loads(pickle.dumps(shield)), copy.deepcopy(shield)):
        assert clone.spec.ranges == shield.spec.ranges
        clone.reset(sd.named_spec("avoid", regions))
        assert clone.spec.ranges == {"x": (-2.0, 2.0), "y": (-2.0, 2.0)}


def test_the_wrapper_declares_ranges_for_every_episode():
    env = sd.SafeDecWrapper(
        gym.make("CartPole-v1"), spec="G (abs(theta) < 0.2)", variables=("x", "v", "theta", "omega"), state_fn="obs",
        dynamics="simulate", mode="hcd", ranges={"x": (-0.05, 0.05), "theta": (-0.3, 0.3)},
    )
    assert env.shield.spec.ranges == {"x": (-0.05, 0.05), "theta": (-0.3, 0.3)}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for episode in range(2):
            env.reset(seed=episode)
            for _ in range(40):
                _, _, terminated, truncated, _ = env.step(1)  # pushing right: x leaves +-0.05 within 8 steps
                if terminated or truncated:
                    break
        ranged = [w for w in caught if w.category is sd.RangeWarning]
        assert len(ranged) == 2, "x leaves +-0.05 in each episode: one warning an episode"
    assert env.shield.spec.ranges == {"x": (-0.05, 0.05), "theta": (-0.3, 0.3)}
    with pytest.raises(sd.InvalidArgumentError, match="did you mean `theta`"):
        sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(theta) < 0.2)", variables=("x", "v", "theta", "omega"),
                          state_fn="obs", dynamics="simulate", ranges={"thetaa": (-1, 1)})
    # an env's named spec is rebuilt at every reset, with the ranges
    nav = sd.SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid"), ranges={"x": (0.0, 12.0)})
    nav.reset(seed=0)
    assert nav.shield.spec.ranges == {"x": (0.0, 12.0)}
    nav.reset(seed=1)
    assert nav.shield.spec.ranges == {"x": (0.0, 12.0)}
