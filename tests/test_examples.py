"""The examples run end to end with tiny arguments (as CI does)."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(script, *args):
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "examples", script), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def test_wrap_any_env():
    out = run("wrap_any_env.py", "--episodes", "1", "--max-steps", "25", "--horizon", "3")
    for mode in ("unconstrained", "filter", "hcd", "rcd"):
        assert f"\n{mode} " in out
    assert "satisfied %" in out


@pytest.mark.sb3
def test_maskable_ppo_hcd():
    pytest.importorskip("sb3_contrib")
    out = run("maskable_ppo_hcd.py", "--timesteps", "512", "--eval-episodes", "2")
    assert "MaskablePPO + HCD" in out and "PPO (no masks)" in out
