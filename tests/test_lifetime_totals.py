"""LifetimeTotals: the wrapper's counts over its life are the sums of the episodes' own statistics."""

import gymnasium as gym
import numpy as np

import safedec_env as sd
from safedec_env.totals import LifetimeTotals

VARS = ("x", "x_dot", "theta", "theta_dot")


def test_the_totals_add_every_finished_and_abandoned_episode_once():
    env = sd.SafeDecWrapper(gym.make("CartPole-v1", max_episode_steps=25), spec="G (abs(x_dot) < 0.3)",
                            variables=VARS, dynamics="simulate", mode="hcd")
    episodes = []
    for seed, steps in ((0, 100), (1, 100), (2, 7)):  # the third is abandoned by the next reset
        env.reset(seed=seed)
        for _ in range(steps):
            _, _, term, trunc, info = env.step(1)
            if term or trunc:
                break
        episodes.append(dict(env.episode_statistics()))
        if seed < 2:
            assert episodes[-1] == info["safedec"]["episode"]
    assert env.total_masked == sum(e["masked"] for e in episodes)  # the open episode counts too
    env.reset(seed=3)
    totals = env.totals
    assert totals["episodes"] == 3
    for k in ("steps", "interventions", "masked", "dead_ends"):
        assert totals[k] == sum(e[k] for e in episodes)
    assert totals["cost"] == sum(e["cost"] for e in episodes)
    assert totals["masked"] > 0 and env.total_interventions == totals["interventions"]


def test_a_batch_adds_only_the_envs_that_are_done():
    totals = LifetimeTotals()
    batch = {"steps": np.array([4, 9, 2]), "interventions": np.array([1, 0, 2]), "masked": np.array([1, 3, 0]),
             "dead_ends": np.array([0, 1, 0]), "cost": np.array([0.0, 1.0, 1.0])}
    totals.add_done(batch, done=np.array([True, False, True]))
    assert dict(totals) == dict(episodes=2, steps=6, interventions=3, masked=1, dead_ends=0, cost=1.0)
