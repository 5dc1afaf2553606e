"""Tianshou, a consumer we did not write, reads the mask from the Dict observation: its DQN policy masks the
Q-values with ``obs["mask"]`` (greedy and epsilon-greedy actions alike) when the observation is
``{"obs": ..., "mask": ...}``, which ``sd.ShieldObservation(SafeDecWrapper(...), mask_obs_key="mask", obs_key="obs")`` publishes.

DQN trains (seeded, a few hundred steps) and is evaluated on Taxi under HCD (the combined mask: Taxi's own legal
actions AND the spec's) and executes no masked action; the same agent shown the plain observation does.
Tianshou's ``Collector.collect(random=True)`` samples the action space without a mask: not used here.
"""

import os
import sys

import numpy as np
import pytest

pytest.importorskip("tianshou")
torch = pytest.importorskip("torch")

import gymnasium as gym  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
import foreign_envs as fe  # noqa: E402


class Audit(gym.Wrapper):
    """Between the shield and Taxi: sees every executed action."""

    def __init__(self, env, counts, shield):
        super().__init__(env)
        self.counts, self.shield = counts, shield

    def step(self, action):
        u = self.env.unwrapped
        legal = u.action_mask(u.s).astype(bool)
        self.counts["executed"] += 1
        self.counts["illegal"] += int(not legal[action])
        # the shield's mask of this state also forbade an action Taxi allows (the spec's corner)
        self.counts["restricted"] += int((legal & ~self.shield.action_masks()).any())
        return self.env.step(action)


class TaxiQ(torch.nn.Module):
    """A Q-table as a torch module (Tianshou calls ``model(obs, state=, info=)``)."""

    def __init__(self):
        super().__init__()
        self.q = torch.nn.Embedding(500, 6)

    def forward(self, obs, state=None, info=None):
        return self.q(torch.as_tensor(np.asarray(obs), dtype=torch.long)), state


def _envs(n, counts, shields, with_mask=True):
    from tianshou.env import DummyVectorEnv

    def make():
        kw = dict(mask_obs_key="mask", obs_key="obs") if with_mask else {}
        w = fe.make_taxi("hcd", **kw)
        shielded = w.shielded if with_mask else w  # the SafeDecWrapper inside the ShieldObservation
        shielded.env = Audit(shielded.env, counts, shielded)
        shields.append(shielded)
        return w

    return DummyVectorEnv([make for _ in range(n)])


def _masked(shields):
    return sum(w.total_masked for w in shields)


def test_tianshou_dqn_trains_and_acts_inside_the_mask():
    from tianshou.algorithm import DQN
    from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.trainer import OffPolicyTrainerParams

    np.random.seed(0)  # Tianshou's epsilon-greedy draws from numpy's global generator
    torch.manual_seed(0)
    counts = {"executed": 0, "illegal": 0, "restricted": 0}
    shields = []
    train, test = _envs(2, counts, shields), _envs(2, counts, shields)
    train.seed(0)
    test.seed(100)
    space = shields[0].observation_space
    assert set(space.spaces) == {"obs", "mask"}
    policy = DiscreteQLearningPolicy(model=TaxiQ(), action_space=train.action_space[0], observation_space=space,
                                     eps_training=0.5, eps_inference=0.0)
    algorithm = DQN(policy=policy, optim=AdamOptimizerFactory(lr=1e-2), gamma=0.9, target_update_freq=50)
    training = Collector(algorithm, train, VectorReplayBuffer(2000, 2), exploration_noise=True)
    testing = Collector(algorithm, test, exploration_noise=True)
    algorithm.run_training(OffPolicyTrainerParams(
        training_collector=training, test_collector=testing, max_epochs=1, epoch_num_steps=400,
        collection_step_num_env_steps=40, batch_size=32, test_step_num_episodes=2, show_progress=False,
        verbose=False,
    ))
    trained = counts["executed"]
    assert trained >= 400
    # evaluation: greedy, on the test envs
    policy.eval()
    testing.reset()
    stats = testing.collect(n_episode=4)
    assert stats.n_collected_episodes == 4
    assert counts["executed"] > trained
    assert counts["illegal"] == 0    # nothing Taxi forbids was executed
    assert _masked(shields) == 0     # nor anything the combined mask forbids: the agent never asked for one
    assert counts["restricted"] > 0  # and the spec did forbid actions Taxi allows: there was something to honour
    np.random.seed(1)
    plain_counts, plain = {"executed": 0, "illegal": 0, "restricted": 0}, []
    blind = _envs(2, plain_counts, plain, with_mask=False)
    blind.seed(0)
    blind_policy = DiscreteQLearningPolicy(model=TaxiQ(), action_space=blind.action_space[0], eps_inference=0.5)
    blind_policy.eval()
    Collector(blind_policy, blind, exploration_noise=True).collect(n_step=200, reset_before_collect=True)
    assert _masked(plain) > 0        # the same kind of agent without the mask in its observation does ask for them
    assert plain_counts["illegal"] == 0  # and the shield still executes only allowed actions
