"""The decoders beyond the paper (hcd_keep, hcd_novel, rcd_bounded) through every entry point,
margin="auto", the region-aware reference planner, and where lookahead cannot matter on SafeNav."""

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env import _core
from safedec_env.calibration import parse_auto
from safedec_env.nav.calibration import MarginCalibration, one_step_errors
from safedec_env.wrapper import SafeDecWrapper
from safedec_env.nav.envs.actions import ACTIONS

NEW_MODES = ("hcd_keep", "hcd_novel", "rcd_bounded")


def softmax(z):
    e = np.exp(np.asarray(z, dtype=float) - np.max(z))
    return e / e.sum()


def test_the_new_modes_are_in_the_one_vocabulary():
    assert set(NEW_MODES) <= set(_core.MODES)
    from safedec_env.nav import eval as experiment

    assert set(NEW_MODES) <= set(experiment.MODES)


def test_decode_keep_does_not_inflate_end():
    z = np.array([3.0, 0.0, 0.5, 0.5, -1.0])
    r = np.array([-1.0, 0.2, 0.3, 0.3, 0.5])
    p = softmax(z)
    hcd = sd.decode(z, r, mode="hcd").probs
    keep = sd.decode(z, r, mode="hcd_keep", keep=[4]).probs
    assert hcd[4] == pytest.approx(p[4] / (1 - p[0]))  # HCD's inflation of `end`
    assert keep[4] == pytest.approx(p[4])
    # the masked mass goes to the safe moves in proportion to the agent's probabilities
    assert keep[1] / keep[2] == pytest.approx(p[1] / p[2])
    novel = sd.decode(z, r, mode="hcd_novel", keep=[4], kappa=2.0, visits=[0, 0, 1, 0, 3]).probs
    assert novel[4] == pytest.approx(p[4])
    assert novel[2] / novel[3] == pytest.approx(math.exp(-2.0))
    with pytest.raises(_core.InvalidArgumentError, match="visit"):
        sd.decode(z, r, mode="hcd_novel", visits=[0, 0, -1, 0, 0])


def test_decode_rcd_bounded_is_its_formula():
    z = np.array([0.3, 0.0, -0.2])
    r = np.array([-0.05, 0.2, 4.0])
    want = softmax(z + 3.0 * (1 - np.exp(-10.0 * r)))
    assert sd.decode(z, r, mode="rcd_bounded", alpha=10.0, beta=3.0, greedy=True).probs == pytest.approx(want)


def _safenav(mode, **kwargs):
    return SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid"), mode=mode, **kwargs)


def test_wrapper_passes_kappa_and_the_grid_to_the_shield():
    # the same executed states (turn left, turn back) and logits: only kappa differs
    probs = {}
    for kappa in (0.0, 2.0):
        env = _safenav("hcd_novel", kappa=kappa, novelty_cell=(0.15, 30.0))
        env.reset(seed=3)
        for a in (2, 3):
            env.step(a)
        probs[kappa] = env.decide(np.zeros(5)).probs
        # the shield survives pickling with its decoding arguments
        again = pickle.loads(pickle.dumps(env.shield))
        assert np.allclose(again.decide(np.zeros(5)).probs, probs[kappa])
        env.close()
    assert np.allclose(probs[0.0], probs[0.0][0])  # kappa 0 (nothing masked at the start): uniform
    # rotate_left leads back to a pose cell visited once
    assert probs[2.0][2] < probs[2.0][3]
    assert probs[2.0][4] == pytest.approx(0.2)  # `end` keeps the agent's probability


def test_safedec_agent_decodes_with_the_new_modes():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from safedec_env.sb3 import SafeDecAgent

    env = _safenav("hcd_keep")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    agent = SafeDecAgent(model, env, mode="hcd_keep", seed=0)
    obs, info = env.reset(seed=0)
    for _ in range(10):
        action, _ = agent.predict(obs, deterministic=False)
        assert info["safedec"]["mask"][int(action)]
        obs, _, term, trunc, info = env.step(int(action))
        if term or trunc:
            obs, info = env.reset()
    env.close()


def test_margin_auto_parsing_and_the_measured_error():
    assert parse_auto("auto") == pytest.approx(0.999)
    assert parse_auto("auto:0.9") == pytest.approx(0.9)
    for bad in ("auto:2", "automatic", "auto:x"):
        with pytest.raises(ValueError, match="auto"):
            parse_auto(bad)
    errors = one_step_errors(60, seed=123)
    # docs/results.md's figure: the simulated base ends a move a few millimetres off the unicycle
    assert len(errors) == 60 and np.all(np.isfinite(errors)) and errors.min() >= 0
    assert 1e-4 < np.median(errors) < 0.03
    cal = MarginCalibration(0.0127, 0.999, 3000, 0.006, 0.0128, 0.998, 3000)
    assert "12.70 mm" in cal.describe() and cal.as_dict()["samples"] == 3000


@pytest.mark.parametrize("family", ["avoid", "ordered", "no_return", "geofence"])
def test_the_aware_oracle_satisfies_the_specs(family):
    from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy

    env = SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec=family), mode="unconstrained")
    policy = AwareOraclePolicy(env)
    for seed in range(3):
        policy.reset(seed)
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(policy.act())
            done = term or trunc
        assert info["safedec"]["satisfied"], (family, seed)
    env.close()


@pytest.mark.parametrize("family", ["avoid", "ordered", "no_return", "geofence"])
def test_lookahead_cannot_change_safenav_robustness(family):
    """`end` leaves the state unchanged and every SafeNav spec is stutter-invariant, so an action's
    best H-step continuation is as robust as the action itself: horizon 2 and 3 score exactly as 1."""
    base = gym.make("safedec_env/SafeNav-v0", spec=family)
    envs = {h: SafeDecWrapper(base, mode="hcd", horizon=h) for h in (1, 2, 3)}
    rng = np.random.default_rng(0)
    for seed in range(2):
        scores = {}
        for h, env in envs.items():
            env.reset(seed=seed)
        model = sd.Unicycle(actions=base.unwrapped.action_table)
        state = np.asarray(base.unwrapped.safedec_state(), dtype=float)
        shields = {h: env.shield for h, env in envs.items()}
        for h, s in shields.items():
            s.reset()
        for _ in range(25):
            for h, s in shields.items():
                scores[h] = np.asarray(s.observe(state).robustness)
            assert np.array_equal(scores[2], scores[1]) and np.array_equal(scores[3], scores[1])
            a = int(rng.integers(0, 4))  # any move or turn, never `end`
            state = np.asarray(model.predict(state))[a]
    base.close()


def test_lookahead_matters_without_a_stay_action():
    """The counterpart: with only forward moves (no turn, no stop) a safe step can lead into a dead end,
    and horizon 2 sees it."""
    model = sd.Unicycle(actions=[{"name": "short", "forward": 0.25}, {"name": "long", "forward": 0.5}])
    spec = sd.Spec("G not in(wall)", regions={"wall": {"type": "box", "min": [0.4, -1.0], "max": [2.0, 1.0]}})
    one = sd.Shield(spec, dynamics=model, horizon=1)
    two = sd.Shield(spec, dynamics=model, horizon=2)
    s1 = one.observe([0.0, 0.0, 0.0])
    s2 = two.observe([0.0, 0.0, 0.0])
    assert s1.robustness[0] > 0 and not s1.dead_end  # "short" is safe now ...
    # ... but every continuation enters the wall: horizon 2 sees a dead end, and postpones the violation to the
    # horizon at which an action still stays out (1: "short")
    assert s2.dead_end and two.cost["postponed_to"] == 1
    assert s2.mask.tolist() == [True, False]
    # from 0.2 "short" is doomed at once: no horizon keeps an action out, nothing is postponed
    two.reset()
    s3 = two.observe([0.2, 0.0, 0.0])
    assert s3.dead_end and two.cost["postponed_to"] == 0 and (s3.robustness < 0).all()


def test_the_fault_rule_through_python_and_pickling():
    """Shield(fault=(window, thresholds, radii)): a step that lands off its prediction starts a fault; the
    next decisions score each action's worst case over its error set (here: move_ahead's set reaches the
    hazard, so it is masked although its prediction keeps 15 cm); pickling keeps the fault state."""
    import pickle

    spec = sd.Spec("G not in(hazard)", regions={"hazard": {"type": "circle", "center": [1.0, 0.0], "radius": 0.3}})
    model = sd.Unicycle(ACTIONS)
    fault = (3, [0.01, 0.01, 0.0, 0.0, 0.0], [0.2, 0.2, 0.1, 0.1, 0.0])
    shield = sd.Shield(spec, dynamics=model, mode="hcd", margin=0.01, fault=fault)
    start = np.array([0.3, 0.0, 0.0])
    assert shield.observe(start).mask.tolist()[0] and not shield.faulted
    shield.act(1)
    s1 = np.asarray(model.predict(start))[1]
    shield.observe(s1)
    assert not shield.faulted and shield.model_error < 1e-12
    shield.act(0)
    s2 = np.asarray(model.predict(s1))[0] + np.array([0.0, 0.05, 0.0])
    scores = shield.observe(s2)
    assert shield.faulted and abs(shield.model_error - 0.05) < 1e-12 and shield.episode["faults"] == 1
    predicted_clearance = np.hypot(*(np.asarray(model.predict(s2))[0][:2] - [1.0, 0.0])) - 0.3
    assert predicted_clearance > 0.1 and not scores.mask.tolist()[0]
    copy = pickle.loads(pickle.dumps(shield))
    assert copy.faulted and copy.episode["faults"] == 1
    assert np.array_equal(copy.scores.robustness, scores.robustness)
    with pytest.raises(sd.InvalidArgumentError, match="window"):
        sd.Shield(spec, dynamics=model, fault=(0, [0.0] * 5, [0.0] * 5))


def test_keep_moving_through_python():
    """fault={..., "keep_moving": True}: under a fault, a step out of R0 (no_return) after which every motion's
    error set reaches back in is masked while the turns inside R0 keep a motion; predictions handed in are refused
    (the second step needs the model). The rule against a hand computation: rust_core/tests/margins.rs."""
    import pickle

    spec = sd.Spec("G (in(R0) -> G (not in(R0) -> G not in(R0)))",
                   regions={"R0": {"type": "box", "min": [-1.0, -1.0], "max": [0.3, 1.0]}})
    model = sd.Unicycle(ACTIONS)
    rule = {"window": 3, "thresholds": [0.01, 0.01, 0.0, 0.0, 0.0], "margins": [0.45, 0.45, 0.2, 0.2, 0.0]}
    masks = []
    for keep_moving in (False, True):
        shield = sd.Shield(spec, dynamics=model, mode="hcd", margin=0.01, fault={**rule, "keep_moving": keep_moving})
        shield.observe(np.array([-0.05, -0.05, 0.0]))
        shield.act(0)
        scores = shield.observe(np.array([0.2, 0.0, 0.0]))  # 5 cm off the prediction: a fault
        assert shield.faulted
        masks.append(scores.mask.tolist())
        copy = pickle.loads(pickle.dumps(shield))
        assert copy.scores.mask.tolist() == masks[-1]
    assert masks[0][0] and not masks[1][0] and masks[1][2:4] == [True, True], masks
    shield = sd.Shield(spec, n_actions=5, pose=model.pose, fault={**rule, "keep_moving": True})
    with pytest.raises(sd.InvalidArgumentError, match="keep_moving"):
        shield.observe(np.zeros(3), candidates=np.asarray(model.predict(np.zeros(3))))


def test_settled_and_swept_fault_sets_through_python():
    """fault={..., "settled_margins": .., "swept": True}: after a clean step the settled radii hold; a swept set
    charges a move away from a hazard the closeness of its start; both survive pickling. The rule against a hand
    computation: rust_core/tests/margins.rs."""
    import pickle

    spec = sd.Spec("G not in(hazard)", regions={"hazard": {"type": "circle", "center": [1.0, 0.0], "radius": 0.3}})
    model = sd.Unicycle(ACTIONS)
    rule = {"window": 3, "thresholds": [0.01, 0.01, 0.0, 0.0, 0.0], "margins": [0.1, 0.1, 0.05, 0.05, 0.0]}
    start, faulted = np.array([0.9, 0.5, np.pi]), np.array([0.5, 0.0, np.pi])  # 0.2 m from the edge, heading away

    def scores(**options):
        shield = sd.Shield(spec, dynamics=model, mode="hcd", margin=0.01, fault={**rule, **options})
        shield.observe(start)
        shield.act(2)
        first = shield.observe(faulted).robustness.copy()
        assert shield.faulted
        shield.act(2)
        turned = np.asarray(model.predict(faulted))[2]
        copy = pickle.loads(pickle.dumps(shield))
        settled = shield.observe(turned).robustness.copy()
        assert np.array_equal(copy.observe(turned).robustness, settled)
        return first, settled

    plain, swept = scores(), scores(swept=True)
    assert swept[0][0] < plain[0][0] - 0.1  # move_ahead leaves from 0.2 m: its path's set reaches 0.11 m closer
    tight_first, tight_settled = scores(settled_margins=[0.02, 0.02, 0.01, 0.01, 0.0])
    assert np.array_equal(tight_first, plain[0])  # the first decision keeps "margins"
    assert np.all(tight_settled[1:4] > plain[1][1:4]) and tight_settled[0] >= plain[1][0]
    with pytest.raises(sd.InvalidArgumentError, match="settled_margins"):
        sd.Shield(spec, dynamics=model, fault={**rule, "settled_margins": [-1.0] * 5})


def test_fault_calibration_helpers():
    from safedec_env.nav.calibration import fault_errors, fault_steps, per_action_quantile

    table = gym.make("safedec_env/SafeNav-v0").unwrapped.action_table
    errors = np.array([0.01, 0.02, 0.001, 0.003, 0.0])
    actions = np.array([0, 1, 2, 3, 4])
    # mirror images share a sample (move_ahead/move_back, the two turns); the no-op gets 0
    assert per_action_quantile(errors, actions, table, 1.0, 9.0) == (0.02, 0.02, 0.003, 0.003, 0.0)
    # a random walk with thresholds 0 faults at every step: every step after the first is in a window
    err, act = fault_errors(20, seed=70_000, thresholds=np.zeros(5), window=3)
    assert len(err) >= 19 and set(act.tolist()) <= {0, 1, 2, 3}
    # the same walk as fault_steps sees it: every step faults, so none is after a clean step; the prediction is on
    # the step's path, so the distance from the path is never more than from the prediction
    steps = fault_steps(20, seed=70_000, thresholds=np.zeros(5), window=3)
    assert np.array_equal(steps["errors"], err) and not steps["settled"].any()
    assert np.all(steps["swept"] <= steps["errors"] + 1e-12)
    # with thresholds no step reaches, no window opens
    assert len(fault_steps(20, seed=70_000, thresholds=np.full(5, np.inf), window=3)["errors"]) == 0
    cal = MarginCalibration(0.0127, 0.999, 3000, 0.006, 0.0128, 0.998, 3000, fault_window=10,
                            fault_thresholds=(0.02,) * 5, fault_margins=(0.3,) * 5)
    assert cal.fault == (10, (0.02,) * 5, (0.3,) * 5) and "for 10 decisions" in cal.describe()


def test_the_aware_oracles_routes():
    """The region-aware route never costs less than the region-blind one (it may use fewer cells), costs
    more where a region blocks the way, and the blind one is the home's own shortest-path plan."""
    from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
    from safedec_env.nav.envs.planning import cost_to_go, sample_field

    env = gym.make("safedec_env/SafeNav-v0", spec="avoid")
    longer = 0
    for seed in range(40):
        env.reset(seed=seed)
        u = env.unwrapped
        planner = AwareOraclePolicy(env)
        route, blind = planner.route_cost(), planner.blind_route_cost()
        assert planner.phase == "fixed"
        costs = cost_to_go(u.home.grid, u.goal_cells(u.home, u.target_name), cell_cost=u.home.cell_cost)
        x, y, _ = u.safedec_state()
        assert blind == sample_field(u.home.grid, costs, x, y)
        if route is not None:
            assert route >= blind - 1e-9, seed
            longer += route > 1.05 * blind
    assert longer > 0  # some layout puts a region across the way
    env.close()
