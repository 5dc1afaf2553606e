"""Set-valued and stochastic dynamics: K outcomes per action scored by their
worst case, tabular models from P, the simulation lookahead's own randomness,
and the lookahead's cost and budget."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.dynamics import NoisyDynamics, OutcomeCallable, TabularDynamics, toy_text
from safedec_env.nav.envs.actions import ACTIONS


def frozen_lake(**kw):
    env = gym.make("FrozenLake-v1", is_slippery=True, **kw)
    u = env.unwrapped
    holes = np.array([float(c == b"H") for row in u.desc for c in row])
    model = TabularDynamics(u.P, features=lambda s: [s, holes[s]])
    return env, model


HOLE_SPEC = sd.Spec("G hole < 0.5", variables=("s", "hole"))


def test_tabular_support_is_what_the_env_samples():
    env, model = frozen_lake()
    u = env.unwrapped
    env.reset(seed=0)
    for s in (0, 6, 10, 14):
        outcomes, weights = model.predict_outcomes(model.features[s])
        for a in range(4):
            seen = set()
            for _ in range(200):
                u.s = s
                nxt, *_ = env.step(a)
                seen.add(int(nxt))
            support = {int(o[0]) for o, w in zip(outcomes[a], weights[a]) if w > 0}
            assert support == seen
            assert weights[a].sum() == pytest.approx(1.0)


def test_outcomes_are_scored_by_their_worst_case():
    regions = {"hazard": {"type": "circle", "center": [0.5, 0.0], "radius": 0.3}}
    spec = sd.Spec("G not in(hazard)", regions)
    noisy = NoisyDynamics(sd.Unicycle(ACTIONS), [[0, 0, 0], [0.1, 0, 0], [0, 0.2, 0]])
    shield = sd.Shield(spec, n_actions=5, mode="hcd")
    state = np.array([-0.1, -0.1, 0.0])
    outcomes, weights = noisy.predict_outcomes(state)
    scores = shield.observe(state, outcomes=outcomes, weights=weights)
    monitor = spec.monitor()
    monitor.push(state)
    per_outcome = monitor.peek(outcomes.reshape(-1, 3)).reshape(5, 3)
    np.testing.assert_array_equal(scores.robustness, per_outcome.min(axis=1))
    assert shield.cost["sequences"] == 15
    # the same through a model searched by the core (horizon 1), and mean / quantile
    other = sd.Shield(spec, n_actions=5, mode="hcd", aggregate="mean")
    got = other.observe(state, model=noisy).robustness
    np.testing.assert_allclose(got, per_outcome.mean(axis=1))
    q = sd.Shield(spec, n_actions=5, aggregate="quantile:0.5")
    np.testing.assert_array_equal(q.observe(state, model=noisy).robustness, np.sort(per_outcome, axis=1)[:, 1])


def test_bad_outcomes_are_refused_with_what_is_wrong():
    shield = sd.Shield(HOLE_SPEC, n_actions=4)
    with pytest.raises(sd.ShapeError, match=r"\(4, K, n\)"):
        shield.observe([0.0, 0.0], outcomes=np.zeros((3, 2, 2)))
    with pytest.raises(sd.ShapeError, match="weights"):
        shield.observe([0.0, 0.0], outcomes=np.zeros((4, 2, 2)), weights=np.ones((4, 3)))
    with pytest.raises(sd.InvalidArgumentError, match="action 1.*positive weight"):
        shield.observe([0.0, 0.0], outcomes=np.zeros((4, 2, 2)), weights=np.array([[1, 0], [0, 0], [1, 1], [1, 1]]))
    with pytest.raises(sd.InvalidArgumentError, match="aggregate"):
        sd.Shield(HOLE_SPEC, n_actions=4, aggregate="median")
    with pytest.raises(TypeError, match="weights= go with outcomes="):
        shield.observe([0.0, 0.0], weights=np.ones((4, 2)))


def test_a_shield_with_an_aggregate_pickles():
    shield = sd.Shield(HOLE_SPEC, n_actions=4, aggregate="quantile:0.25", max_sequences=50, budget_ms=3.0)
    back = pickle.loads(pickle.dumps(shield))
    assert (back.config.aggregate, back.cost["sequences"]) == ("quantile:0.25", 0)


def run(env, model, mode, horizon, episodes=60, **kw):
    w = sd.SafeDecWrapper(env, HOLE_SPEC, dynamics=model, state_fn=model.state_of, mode=mode, horizon=horizon, **kw)
    rng = np.random.default_rng(0)
    satisfied = success = 0
    for ep in range(episodes):
        w.reset(seed=ep)
        done = False
        while not done:
            _, r, term, trunc, info = w.step(int(rng.integers(4)))
            done = term or trunc
        satisfied += info["safedec"]["satisfied"]
        success += r > 0
    return satisfied / episodes, success / episodes, info


def test_frozen_lake_slippery_worst_case_avoids_holes():
    env, model = frozen_lake()
    free, _, _ = run(env, model, "unconstrained", 1)
    hcd, hcd_success, info = run(env, model, "hcd", 2)
    filt, _, _ = run(env, model, "filter", 2)
    assert free < 0.1  # a random walk on the slippery lake falls into a hole
    assert hcd > free + 0.3 and filt > free + 0.3
    assert hcd_success > 0.1
    assert info["safedec"]["lookahead"]["depth"] in (1, 2)


def test_the_budget_prunes_and_warns_once():
    env, model = frozen_lake()
    w = sd.SafeDecWrapper(env, HOLE_SPEC, dynamics=model, state_fn=model.state_of, horizon=3, max_sequences=40, budget_ms=1e-6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, info = w.reset(seed=0)
        for _ in range(5):
            _, _, term, trunc, info = w.step(3)
            if term or trunc:
                break
    budget = [c for c in caught if issubclass(c.category, sd.LookaheadBudgetWarning)]
    assert len(budget) == 1 and "over the budget" in str(budget[0].message)
    cost = info["safedec"]["lookahead"]
    assert cost["truncated"] and cost["depth"] == 1 and cost["sequences"] <= 40


def test_simulation_outcomes_never_see_the_envs_draws():
    """The K simulated outcomes depend on the lookahead's seed only: two envs in the
    same state with different generators get the same predictions, the env's
    generator is not advanced, and an episode is the same with or without looking ahead."""
    preds = []
    for env_seed in (1, 2):
        env = gym.make("FrozenLake-v1", is_slippery=True)
        env.reset(seed=env_seed)
        before = env.unwrapped.np_random.bit_generator.state
        look = toy_text(env, outcomes=6, seed=7)
        look.sync()
        preds.append(look.predict_outcomes([0.0]))
        assert env.unwrapped.np_random.bit_generator.state == before
    np.testing.assert_array_equal(preds[0], preds[1])
    assert len(np.unique(preds[0][2])) > 1  # the outcomes are really sampled

    def episode(look_ahead):
        env = gym.make("FrozenLake-v1", is_slippery=True)
        env.reset(seed=3)
        look = toy_text(env, outcomes=4, seed=0)
        states = []
        for a in [2, 1, 2, 1, 1, 2, 0, 3] * 3:
            if look_ahead:
                look.sync()
                look.predict_outcomes(look.current_state())
            s, _, term, trunc, _ = env.step(a)
            states.append(int(s))
            if term or trunc:
                break
        return states

    assert episode(True) == episode(False)


def test_outcome_callable_and_core_search_over_outcomes():
    spec = sd.Spec("G x < 1.5", variables=("x",))
    f = lambda s, a: np.array([s + a, s + 2 * a])  # noqa: E731 - action a moves by a or 2a
    model = OutcomeCallable(f, n_actions=2, n_outcomes=2)
    shield = sd.Shield(spec, n_actions=2, horizon=2)
    scores = shield.observe([0.0], model=model)
    # action 1 may reach x = 2 in one step (violating, -0.5); action 0 stays at 0 for ever
    assert scores.mask.tolist() == [True, False]
    # one prediction at the root, one per surviving outcome (x = 0, 0 of action 0 and x = 1 of action 1)
    assert shield.cost["depth"] == 2 and shield.cost["predictions"] == 1 + 3


def test_check_names_the_deadlines():
    import subprocess
    import sys

    def check(text, *extra):
        out = subprocess.run([sys.executable, "-m", "safedec_env", "check", text, *extra], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return out.stdout

    out = check("G (p > 0.5 -> F[0,20] q > 0.5)", "--variables", "p", "q")
    assert "deadlines decided only later" in out and "F[0,20] (q > 0.5)  (within 20 steps)" in out
    assert "deadlines" not in check("G (x < 1)")


def test_the_rules_on_a_deadline():
    spec = sd.Spec("G (p > 0.5 -> F[0,3] q > 0.5)", variables=("p", "q"))
    candidates = np.array([[1.0, 0.0], [0.0, 0.0]])  # pick up / wait
    scores = {}
    for rule in ("possible", "certain", "prefix"):
        shield = sd.Shield(spec, n_actions=2, mode="hcd", rule=rule)
        scores[rule] = shield.observe([0.0, 0.0], candidates=candidates)
    assert scores["possible"].mask.tolist() == [True, True]
    assert scores["prefix"].mask.tolist() == [False, True]  # the clipped prefix blocks the pick-up
    # nothing is certain while any later pick-up may go undelivered: a dead end for the cautious rule
    assert scores["certain"].dead_end and scores["certain"].robustness.tolist() == [-np.inf, -np.inf]
    monitor = spec.monitor()
    monitor.push([0.0, 0.0])
    lower, upper = monitor.peek_bounds(candidates)
    assert lower.tolist() == [-np.inf, -np.inf] and upper.tolist() == [np.inf, np.inf]
    assert monitor.bounds() == (-np.inf, np.inf)
    for _ in range(5):
        monitor.push([1.0, 0.0])  # picked up, never delivered: decided
    assert monitor.bounds()[1] == -0.5
    with pytest.raises(sd.InvalidArgumentError, match="prefix rule"):
        sd.Shield(spec, n_actions=2, rule="maybe")


@pytest.mark.parametrize("name,roles", [("ordered", {"first": "r1", "avoid": "r2"}), ("avoid", {}), ("no_return", {"region": "r1"}), ("geofence", {})])
def test_the_papers_specs_upper_bound_is_their_prefix_value(name, roles):
    """So the default rule decodes the paper's four specs exactly as the paper's rule does."""
    regions = {"r1": {"type": "circle", "center": [1.0, 0.0], "radius": 0.3}, "r2": {"type": "circle", "center": [0.0, 1.0], "radius": 0.3}}
    spec = sd.named_spec(name, regions, **roles)
    rng = np.random.default_rng(1)
    for _ in range(100):
        monitor = spec.monitor()
        for _ in range(int(rng.integers(1, 15))):
            monitor.push(rng.uniform(-0.5, 1.5, 3))
        candidates = rng.uniform(-0.5, 1.5, (6, 3))
        np.testing.assert_array_equal(monitor.peek_bounds(candidates)[1], monitor.peek(candidates))
