"""The "Wrap your own env" cases of docs/wrap_your_env.md run end to end (examples/wrap_*_env.py) and show what they claim."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rows(script, *args):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "examples", script), *args], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.strip().splitlines()
    return {line.split()[0]: [float(v) for v in line.split()[1:]] for line in lines[1:]}


def test_tabular_case_sees_the_falls():
    r = rows("wrap_tabular_env.py", "--episodes", "4")
    assert r["unconstrained"][1] > 0 and r["unconstrained"][0] < 100   # falls happen and are seen
    for mode in ("filter", "hcd"):
        assert r[mode][:2] == [100.0, 0.0]                                  # the exact table prevents each one


def test_continuous_case_slows_the_car():
    r = rows("wrap_continuous_env.py", "--episodes", "2", "--max-steps", "200", "--horizon", "2")
    assert set(r) == {"unconstrained", "filter", "hcd", "rcd"}
    for mode in ("filter", "hcd"):
        assert r[mode][2] <= r["unconstrained"][2]   # top speed
        assert r[mode][0] >= r["unconstrained"][0]   # satisfied %


def test_grid_case_with_regions_per_episode():
    pytest.importorskip("minigrid")
    r = rows("wrap_grid_env.py", "--episodes", "6")
    assert r["unconstrained"][0] < 100
    assert r["filter"][0] == r["hcd"][0] == 100.0
