"""SafeDecLogger writes each finished episode's safety statistics to SB3's logger (CSV and TensorBoard here),
and masked_action_count reads every episode's masked actions through SB3's autoreset."""

import csv

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from safedec_env.sb3 import SafeDecLogger, masked_action_count  # noqa: E402
from safedec_env.wrapper import SafeDecWrapper  # noqa: E402

VARS = ("x", "x_dot", "theta", "theta_dot")
SPEC = "G (abs(x_dot) < 0.5)"


def _venv():
    make = lambda: SafeDecWrapper(  # noqa: E731
        gym.make("CartPole-v1", max_episode_steps=50), spec=SPEC, variables=VARS, dynamics="simulate", mode="hcd"
    )
    venv = DummyVecEnv([make, make])
    venv.seed(0)
    return venv


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _scalars(folder):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {tag: [e.value for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_ppo_logs_the_episode_statistics(tmp_path):
    venv = _venv()
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.set_logger(configure(str(tmp_path), ["csv", "tensorboard"]))
    callback = SafeDecLogger()
    model.learn(total_timesteps=512, callback=callback)
    assert len(callback.episodes) >= 4
    rows = [r for r in _rows(tmp_path / "progress.csv") if r.get("safedec/satisfied")]
    assert rows, "no safedec/* row in progress.csv"
    last = rows[-1]
    # PPO ignores the mask: the wrapper replaced masked actions, and every one is counted across autoresets
    executed_masked = masked_action_count(venv)
    assert executed_masked > 0
    finished = sum(int(e["masked"]) for e in callback.episodes)
    assert int(float(last["safedec/masked_total"])) == finished <= executed_masked
    # for a G spec the onset cost of an episode is exactly its violation indicator
    for r in rows:
        assert float(r["safedec/cost"]) == pytest.approx(1.0 - float(r["safedec/satisfied"]))
    tb = _scalars(tmp_path)
    for tag in ("safedec/satisfied", "safedec/cost", "safedec/interventions", "safedec/masked", "safedec/masked_total"):
        assert tag in tb, tag
    assert tb["safedec/masked_total"][-1] == float(last["safedec/masked_total"])


def test_maskable_ppo_executes_no_masked_action(tmp_path):
    sb3_contrib = pytest.importorskip("sb3_contrib")
    venv = _venv()
    model = sb3_contrib.MaskablePPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = SafeDecLogger()
    model.learn(total_timesteps=512, callback=callback)
    interventions = sum(int(e["interventions"]) for e in callback.episodes)
    assert len(callback.episodes) >= 2
    assert masked_action_count(venv) == 0 == interventions
    rows = [r for r in _rows(tmp_path / "progress.csv") if r.get("safedec/masked_total")]
    assert rows and all(float(r["safedec/masked_total"]) == 0.0 for r in rows)
