"""The vector wrappers start every env's episode in the batch dynamics, as the single wrapper does in
its dynamics at reset: ``begin_episode(indices)`` with the envs whose episode starts, on reset and on
autoreset, so per-env simulating lookaheads check their restores again in each new episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from safedec_env.simulators import classic_control
from safedec_env.vector import SafeDecVectorWrapper

SPEC = "G (abs(theta) < 0.2)"
VARIABLES = ("x", "x_dot", "theta", "theta_dot")


class PerEnvSimulation:
    """A batch dynamics made of one exact lookahead per sub-env, each checking its restores on the
    first step of every episode (``verify=1``)."""

    def __init__(self, envs):
        self.models = [classic_control(e, verify=1) for e in envs]
        self.started = []

    def begin_episode(self, indices):
        self.started.append(list(indices))
        for i in indices:
            self.models[i].begin_episode()

    def __call__(self, states):
        # the observations are float32 copies of the states; a batch may hold some envs only (a done env's final state): each row from the env it is the
        # state of, or staying put for a final state whose env has already been reset
        out = []
        for s in states:
            model = next((m for m in self.models if np.array_equal(np.float32(m.current_state()), np.float32(s))), None)
            out.append(model.successors() if model is not None else np.repeat(s[None], 2, axis=0))
        return np.stack(out)


def _checks(model):
    return model._checking()


def test_gymnasium_vector_wrapper_begins_every_episode_in_the_dynamics():
    venv = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1") for _ in range(2)])
    dynamics = PerEnvSimulation(venv.envs)
    env = SafeDecVectorWrapper(venv, spec=SPEC, variables=VARIABLES, dynamics=dynamics, mode="hcd")
    env.reset(seed=0)
    assert dynamics.started == [[0, 1]]
    assert not any(_checks(m) for m in dynamics.models)  # the first step of the episode was checked
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(200):
        obs, r, term, trunc, info = env.step(rng.integers(0, 2, size=2))
        for i in np.flatnonzero(np.asarray(term) | np.asarray(trunc)):
            ended += 1
    # every episode that ended began another in the dynamics (autoreset NEXT_STEP: on the step after)
    restarts = [i for call in dynamics.started[1:] for i in call]
    assert ended >= 3 and len(restarts) in (ended, ended - 1, ended - 2)
    assert set(restarts) <= {0, 1}
    env.close()


def test_sb3_vec_env_begins_every_episode_in_the_dynamics():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safedec_env.vector import SafeDecVecEnv

    venv = DummyVecEnv([lambda: gym.make("CartPole-v1") for _ in range(2)])
    dynamics = PerEnvSimulation(venv.envs)
    env = SafeDecVecEnv(venv, spec=SPEC, variables=VARIABLES, dynamics=dynamics, mode="hcd")
    env.seed(0)
    env.reset()
    assert dynamics.started == [[0, 1]]
    rng = np.random.default_rng(1)
    ended = []
    for _ in range(200):
        obs, rewards, dones, infos = env.step(rng.integers(0, 2, size=2))
        ended += list(np.flatnonzero(dones))
    # SB3 resets a done env within the step: its new episode begins in the same step
    assert len(ended) >= 3 and [i for call in dynamics.started[1:] for i in call] == ended
    env.close()


def test_a_batch_function_without_the_method_is_fine():
    venv = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1") for _ in range(2)])
    push = np.array([[0.0, -0.02, 0.0, 0.03], [0.0, 0.02, 0.0, -0.03]])
    env = SafeDecVectorWrapper(venv, spec=SPEC, variables=VARIABLES, dynamics=lambda s: s[:, None, :] + push, mode="hcd")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.int64))
    env.close()
