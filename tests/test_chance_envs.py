"""Envs with deadlines and chance, through the example scripts' own runs:
Taxi (deliver within N steps: the prefix rule blocks every pick-up, the
default rule delivers as the unshielded optimal agent does), rainy Taxi
(the same with slipping moves and the worst case over P's support) and
slippery FrozenLake (never a hole: the worst case over P's support)."""

import os
import runpy
import warnings

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def example(name):
    return runpy.run_path(os.path.join(ROOT, "examples", name))


@pytest.fixture(autouse=True)
def quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        yield


def test_taxi_deadline_delivers_under_the_default_rule():
    rows = example("taxi_deadline.py")["run"](episodes=10, deadline=20)
    assert rows[("unconstrained", "possible")] == (1.0, 1.0)
    for mode in ("filter", "hcd"):
        assert rows[(mode, "prefix")][1] == 0.0  # the clipped prefix masks every pick-up (the reported bug)
        assert rows[(mode, "possible")] == (1.0, 1.0)


def test_rainy_taxi_keeps_delivering():
    rows = example("taxi_deadline.py")["run"](episodes=10, deadline=12, rainy=True)
    assert rows[("hcd", "possible")][1] == 1.0
    assert rows[("hcd", "possible")][0] == rows[("unconstrained", "possible")][0]


def test_frozen_lake_slippery_rises_from_chance():
    rows = example("frozen_lake_slippery.py")["run"](episodes=40, horizon=2)
    free, filt, hcd = rows["unconstrained"][0], rows["filter"][0], rows["hcd"][0]
    assert free < 0.1
    assert filt >= free + 0.3 and hcd >= free + 0.3
