"""The wrapper keeps its promise: in ``hcd`` (and ``filter``) no action outside the
published mask is ever executed, whatever the agent asks for; in ``rcd`` the mask
is the support of RCD's distribution; ``enforce=False`` executes the masked
actions and says so. Checked with agents that ignore masks on SafeNav (the
unicycle model) and on CartPole (exact lookahead by simulation), in single envs
and in vector envs."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper

CARTPOLE_VARS = ("x", "x_dot", "theta", "theta_dot")


def cartpole(mode, enforce=True):
    return SafeDecWrapper(gym.make("CartPole-v1", max_episode_steps=40), spec="G (abs(x_dot) < 0.3)",
                          variables=CARTPOLE_VARS, dynamics="simulate", mode=mode, enforce=enforce)


def safenav(mode, enforce=True):
    # geofence: driving straight ahead leaves the allowed regions within a few steps
    return SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="geofence", max_steps=25), mode=mode, enforce=enforce)


def drive(env, agent, steps, seed=1):
    """Steps ``env`` with ``agent(t)`` (it ignores masks); returns one record per step:
    the mask published before the step, the action asked for and the info."""
    _, info = env.reset(seed=seed)
    records = []
    for t in range(steps):
        mask = info["safedec"]["mask"].copy()
        asked = agent(t)
        _, _, term, trunc, info = env.step(asked)
        records.append((mask, asked, info["safedec"]))
        if term or trunc:
            _, info = env.reset(seed=seed + t + 1)
    return records


AGENTS = {
    "cartpole": (cartpole, lambda t: 1, 30),  # always push right: x_dot runs away
    "safenav": (safenav, lambda t: 0, 30),  # always drive ahead: into walls and regions
}


@pytest.mark.parametrize("scene", sorted(AGENTS))
@pytest.mark.parametrize("mode", ["filter", "hcd", "rcd"])
def test_no_masked_action_is_executed(scene, mode):
    make, agent, steps = AGENTS[scene]
    records = drive(make(mode), agent, steps)
    masked = 0
    for mask, asked, s in records:
        assert mask[s["action"]], f"executed action {s['action']} outside the mask {mask}"
        assert s["masked"] == (not mask[asked])
        assert s["intervened"] == (s["action"] != asked) == s["masked"]
        assert s["agent_action"] == asked and s["enforced"]
        masked += s["masked"]
    if mode == "rcd":
        # RCD forbids nothing: its support is every action, so nothing is replaced
        assert masked == 0 and all(m.all() for m, _, _ in records)
    else:
        assert masked > 0, "the agent never asked for a masked action: the test proves nothing"


@pytest.mark.parametrize("scene", sorted(AGENTS))
def test_enforce_false_executes_masked_actions_and_says_so(scene):
    make, agent, steps = AGENTS[scene]
    records = drive(make("hcd", enforce=False), agent, steps)
    executed_masked = [s for mask, asked, s in records if not mask[asked]]
    assert executed_masked, "no masked action was asked for"
    for s in executed_masked:
        assert s["masked"] and not s["intervened"] and s["enforced"] is False
    assert all(s["action"] == asked for _, asked, s in records)


@pytest.mark.parametrize("scene", sorted(AGENTS))
def test_vector_envs_never_execute_a_masked_action(scene):
    make, agent, steps = AGENTS[scene]
    envs = gym.vector.SyncVectorEnv([lambda: make("hcd") for _ in range(2)])
    try:
        _, info = envs.reset(seed=[1, 2])
        masked = 0
        for t in range(steps):
            mask = info["safedec"]["mask"].copy()
            asked = np.array([agent(t)] * 2)
            _, _, term, trunc, info = envs.step(asked)
            done = term | trunc
            # gymnasium's next-step autoreset: the step after a done is a reset, with no decision
            live = ~done & (info["safedec"]["agent_action"] >= 0)
            executed = info["safedec"]["action"]
            for i in np.flatnonzero(live):
                assert mask[i, executed[i]]
            masked += int(info["safedec"]["masked"][live].sum())
        assert masked > 0
    finally:
        envs.close()


def test_sb3_vector_env_never_executes_a_masked_action():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: cartpole("hcd") for _ in range(2)])
    try:
        venv.reset()
        masked = 0
        for _ in range(30):
            masks = np.stack(venv.env_method("action_masks"))
            _, _, dones, infos = venv.step(np.array([1, 1]))
            for i, info in enumerate(infos):
                if not dones[i]:
                    assert masks[i, info["safedec"]["action"]]
                masked += info["safedec"]["masked"]
        assert masked > 0
    finally:
        venv.close()


def test_the_users_cartpole_report_from_the_issue():
    """The issue's case: always pushing right under G (abs(x_dot) < 0.3) in hcd mode used to
    execute 7 masked actions in 8 steps, each reported as not intervened."""
    records = drive(cartpole("hcd"), lambda t: 1, 8)
    assert sum(s["masked"] for _, _, s in records) > 0
    assert all(s["intervened"] for _, _, s in records if s["masked"])
    assert all(mask[s["action"]] for mask, _, s in records)
