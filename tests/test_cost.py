"""info["cost"], info["safedec"]["cost_robustness"] and the per-episode statistics of SafeDecWrapper.

The expected costs are computed from the offline robustness of each executed
prefix (``Spec.robustness``, checked against rtamt elsewhere), not from the
wrapper's monitor.
"""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.sb3 import masked_action_count
from safedec_env.wrapper import SafeDecWrapper

VARS = ("x", "x_dot", "theta", "theta_dot")


def _run(spec, mode, cost="onset", seed=0, steps=400, action=1):
    """A naive agent (always ``action``); the states it executed, the infos."""
    env = SafeDecWrapper(gym.make("CartPole-v1"), spec=spec, variables=VARS, dynamics="simulate", mode=mode, cost=cost)
    obs, info = env.reset(seed=seed)
    states, infos = [np.array(env.unwrapped.state, dtype=float)], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(action)
        states.append(np.array(env.unwrapped.state, dtype=float))
        infos.append(info)
        if term or trunc:
            break
    return env, np.array(states), infos


def _prefix_robustness(spec_text, states):
    spec = sd.Spec(spec_text, variables=VARS)
    return np.array([spec.robustness(states[: t + 1]) for t in range(len(states))])


def _atom(text, states, variables=VARS):
    """The robustness of a state formula at each state."""
    spec = sd.Spec(text, variables=variables)
    return np.array([spec.robustness(s[None]) for s in states])


def _expected_costs(certain, trajectory_robustness, rule="onset"):
    """The cost of each step (states 1..T) by docs/design/cost.md, from ``certain[t]`` (the prefix up to
    state t is violated whatever follows, worked out by hand for each spec below) and the trajectory's
    offline robustness: the first certain step (a violation certain at reset: step 1), else the last step
    when the trajectory ends unsatisfied."""
    n = len(certain) - 1
    first = next((t for t in range(n + 1) if certain[t]), None)
    if first is None and trajectory_robustness < 0:
        first = n
    costs = np.zeros(n)
    if first is not None:
        first = max(first, 1)
        if rule == "onset":
            costs[first - 1] = 1.0
        else:
            costs[first - 1:] = 1.0
    return list(costs)


def _certain_always(atom):
    return np.minimum.accumulate(atom) < 0


def _certain_deadline(atom, k):
    """F[0,k] a: violated for certain once step k passed with a < 0 throughout."""
    return np.array([t >= k and np.max(atom[: k + 1]) < 0 for t in range(len(atom))])


def _certain_response(trigger, response, k):
    """G (p -> F[0,k] q): a trigger at i (p > 0) whose window [i, i+k] passed with q < 0 throughout."""
    bad = [i for i in range(len(trigger)) if i + k < len(trigger) and trigger[i] > 0 and np.max(response[i:i + k + 1]) < 0]
    return np.array([bool(bad) and t >= bad[0] + k for t in range(len(trigger))])


CARTPOLE_SPECS = {
    "G (abs(x_dot) < 0.5)": lambda s: _certain_always(_atom("abs(x_dot) < 0.5", s)),
    "G (abs(theta) < 0.1)": lambda s: _certain_always(_atom("abs(theta) < 0.1", s)),
    # unbounded F: never certain; an unmet episode is charged at its end
    "F (x > 0.05)": lambda s: np.zeros(len(s), bool),
    "F[0,6] (x_dot > 0.3)": lambda s: _certain_deadline(_atom("x_dot > 0.3", s), 6),
    "G (theta > 0.02 -> F[0,3] (theta_dot < -0.2))": lambda s: _certain_response(
        _atom("theta > 0.02", s), _atom("theta_dot < -0.2", s), 3),
    "G (abs(theta) < 0.2) and F[0,12] (x < -0.05)": lambda s: _certain_always(_atom("abs(theta) < 0.2", s))
    | _certain_deadline(_atom("x < -0.05", s), 12),
}


@pytest.mark.parametrize("spec", list(CARTPOLE_SPECS))
@pytest.mark.parametrize("action", [0, 1])
def test_cost_fires_where_the_violation_becomes_certain(spec, action):
    env, states, infos = _run(spec, "unconstrained", action=action)
    rho = _prefix_robustness(spec, states)
    expected = _expected_costs(CARTPOLE_SPECS[spec](states), rho[-1])
    assert [i["cost"] for i in infos] == expected
    ep = infos[-1]["safedec"]["episode"]
    assert ep["cost"] == sum(expected) == (0.0 if rho[-1] >= 0 else 1.0)
    assert ep["satisfied"] == bool(rho[-1] >= 0) == infos[-1]["safedec"]["satisfied"]
    assert ep["trajectory_robustness"] == pytest.approx(rho[-1])
    # the robustness cost never decreases the depth and sums to the trajectory's violation depth
    robustness = [i["safedec"]["cost_robustness"] for i in infos]
    assert min(robustness) >= 0
    assert ep["cost_robustness"] == pytest.approx(max(0.0, -rho[-1]))
    assert ep["steps"] == len(infos)


def test_violated_cost_counts_every_step_from_the_certain_violation_on():
    spec = "G (theta > 0.02 -> F[0,3] (theta_dot < -0.2))"
    env, states, infos = _run(spec, "unconstrained", cost="violated", action=0)  # pushing left tips the pole right
    rho = _prefix_robustness(spec, states)
    expected = _expected_costs(CARTPOLE_SPECS[spec](states), rho[-1], rule="violated")
    assert [i["cost"] for i in infos] == expected
    assert sum(expected) > 1  # the naive agent violates early and the cost stays on


def test_g_spec_cost_sums_are_the_violation_indicator_and_depth():
    spec = "G (abs(x_dot) < 0.5)"
    for mode in ("unconstrained", "hcd"):
        env, states, infos = _run(spec, mode)
        ep = infos[-1]["safedec"]["episode"]
        assert ep["cost"] == (0.0 if ep["satisfied"] else 1.0)
        assert ep["cost_robustness"] == pytest.approx(max(0.0, -ep["trajectory_robustness"]))
    # the shield keeps the naive agent satisfied where the agent alone violates
    assert _run(spec, "unconstrained")[2][-1]["safedec"]["episode"]["cost"] == 1.0


def test_episode_counts_match_the_steps():
    env, _, infos = _run("G (abs(x_dot) < 0.5)", "hcd")
    ep = infos[-1]["safedec"]["episode"]
    assert ep["masked"] == sum(i["safedec"]["masked"] for i in infos) > 0
    assert ep["interventions"] == sum(i["safedec"]["intervened"] for i in infos)
    assert ep["dead_ends"] == sum(i["safedec"]["dead_end"] for i in infos)
    assert all("episode" not in i["safedec"] for i in infos[:-1])


def test_invalid_cost_is_refused_with_a_suggestion():
    with pytest.raises(sd.InvalidArgumentError, match="did you mean `onset`"):
        SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", variables=VARS, dynamics="simulate", cost="onste")


def _vector_episodes(venv_kind):
    make = lambda: SafeDecWrapper(  # noqa: E731
        gym.make("CartPole-v1", max_episode_steps=30), spec="G (abs(x_dot) < 0.5)", variables=VARS,
        dynamics="simulate", mode="hcd",
    )
    episodes, masked_seen, lengths = [], 0, []
    if venv_kind == "gymnasium":
        venv = gym.vector.SyncVectorEnv([make, make])  # autoreset on the next step
        venv.reset(seed=0)
        steps, was_done = np.zeros(2, int), np.zeros(2, bool)
        for _ in range(100):
            _, _, term, trunc, info = venv.step(np.ones(2, dtype=np.int64))
            steps = np.where(was_done, 0, steps + 1)  # a step after the end is the reset
            sd_info = info["safedec"]
            masked_seen += int(np.sum(sd_info["masked"] & info["_safedec"]))
            if "episode" in sd_info:
                for i in np.flatnonzero(sd_info["_episode"]):
                    episodes.append({k: v[i] for k, v in sd_info["episode"].items() if not k.startswith("_")})
                    lengths.append(steps[i])
            was_done = term | trunc
    else:
        from stable_baselines3.common.vec_env import DummyVecEnv

        venv = DummyVecEnv([make, make])
        venv.seed(0)
        venv.reset()
        steps = np.zeros(2, int)
        for _ in range(100):
            _, _, dones, infos = venv.step(np.ones(2, dtype=np.int64))  # autoreset in the same step
            steps += 1
            masked_seen += sum(int(i["safedec"]["masked"]) for i in infos)
            for i, info in enumerate(infos):
                if "episode" in info["safedec"]:
                    episodes.append(info["safedec"]["episode"])
                    lengths.append(steps[i])
            steps[dones] = 0
    return venv, episodes, masked_seen, lengths


@pytest.mark.parametrize("kind", ["gymnasium", "sb3"])
def test_vector_autoreset_keeps_the_episode_statistics(kind):
    venv, episodes, masked_seen, lengths = _vector_episodes(kind)
    assert len(episodes) >= 4
    assert [e["steps"] for e in episodes] == lengths  # each finished episode's own length, counted here
    assert sum(e["masked"] for e in episodes) > 0
    # every masked action executed is counted, whether its episode ended or not
    assert masked_action_count(venv) == masked_seen
