"""The training examples run end to end with tiny budgets (subprocesses; needs torch + SB3)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.sb3

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def _run(args):
    """The example in a child process, run to its end (no wall-clock limit: a loaded machine is slower)."""
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    env = dict(os.environ, PYTHONPATH=str(REPO / "python") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, env=env, cwd=REPO)


TINY = ["--timesteps", "512", "--n-steps", "128", "--batch-size", "64", "--n-epochs", "2", "--vec-env", "dummy",
        "--eval-freq", "256", "--eval-episodes", "1", "--max-steps", "20", "--layout-pool", "2", "--no-progress"]


def test_train_ppo_tiny_run_is_reproducible(tmp_path):
    from safedec_env.nav.policies import NumpyPolicy

    outs = []
    for name in ("a", "b"):
        r = _run([EXAMPLES / "train_ppo.py", *TINY, "--out", tmp_path / name])
        assert r.returncode == 0, r.stderr[-3000:]
        assert "held-out success" in r.stdout
        outs.append(tmp_path / name)
    a, b = outs
    for f in ("model.zip", "best_model.zip", "vecnormalize.pkl", "best_model_vecnormalize.pkl", "policy.npz", "progress.csv", "curve.json", "config.json"):
        assert (a / f).is_file(), f
    curve = json.loads((a / "curve.json").read_text())
    assert [c["timesteps"] for c in curve] == [256, 512]
    pa, pb = NumpyPolicy.load(a / "policy.npz"), NumpyPolicy.load(b / "policy.npz")
    assert pa.metadata["timesteps"] == 512 and pa.metadata["env_kwargs"] == {"spec": None, "max_steps": 20}
    # same seed, same run
    for wa, wb in zip(pa.weights + [pa.obs_mean], pb.weights + [pb.obs_mean]):
        np.testing.assert_array_equal(wa, wb)


def test_train_ppo_evaluate_and_bad_args(tmp_path):
    from safedec_env.nav.policies import SHIPPED_POLICY_PATH

    r = _run([EXAMPLES / "train_ppo.py", "--evaluate", SHIPPED_POLICY_PATH, "--episodes", "2", "--eval-seed", "7"])
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout[r.stdout.index("{"):])
    assert res["episodes"] == 2 and 0.0 <= res["success_rate"] <= 1.0
    r = _run([EXAMPLES / "train_ppo.py", "--evaluate", tmp_path / "missing.npz"])
    assert r.returncode == 2 and "not found" in r.stderr
    r = _run([EXAMPLES / "train_ppo.py", "--timesteps", "0"])
    assert r.returncode == 2 and "--timesteps must be >= 1" in r.stderr


def test_train_under_specs_smoke(tmp_path):
    pytest.importorskip("sb3_contrib")
    out = tmp_path / "specs.json"
    r = _run([EXAMPLES / "train_under_specs.py", "--timesteps", "2000", "--episodes", "3", "--layout-pool", "3",
              "--json", out])
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    assert res["spec"] == "avoid"
    rows = {row["method"]: row for row in res["results"]}
    assert set(rows) == {"shipped", "ppo", "maskable_hcd", "ppo_rcd"}
    for row in rows.values():
        assert 0.0 <= row["satisfaction"] <= 1.0 and 0.0 <= row["success"] <= 1.0
        assert row["episodes"] == 3
    # MaskablePPO never executes a masked action
    assert rows["maskable_hcd"]["masked_actions_executed"] == 0
    assert "satisfaction" in r.stdout and "maskable_hcd" in r.stdout


def test_train_under_specs_bad_method():
    r = _run([EXAMPLES / "train_under_specs.py", "--methods", "ppo,dqn"])
    assert r.returncode == 2 and "unknown method" in r.stderr
