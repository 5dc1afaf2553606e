"""examples/lunar_lander_learned.py reproduces the numbers docs/any_env.md states for its short run
(5 episodes per seed range): the learned model's calibrated margin, and the random agent's satisfaction
unconstrained and under HCD on the tuned seeds 0..4 and the held-out 1000..1004."""

from __future__ import annotations

import argparse
import os
import sys

import pytest

pytest.importorskip("Box2D")
pytest.importorskip("sklearn")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))
import lunar_lander_learned as example  # noqa: E402


@pytest.mark.slow
def test_the_documented_short_run():
    model = example.fit_model("linear", 20_000)
    args = argparse.Namespace(episodes=5, horizon=3, margin="auto")
    got = {(mode, first): example.run(mode, model, first, args) for mode in ("unconstrained", "hcd") for first in (0, 1000)}
    assert {k: row["satisfied"] for k, row in got.items()} == {
        ("unconstrained", 0): 20.0, ("unconstrained", 1000): 0.0, ("hcd", 0): 100.0, ("hcd", 1000): 100.0}
    assert round(got[("hcd", 1000)]["margin"].margin, 6) == 0.229937
