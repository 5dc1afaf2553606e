"""sd.Shield and sd.VectorShield: scores equal the offline semantics, the mask of
each mode, decide equals the stateless decoder, act replaces what the mode does
not allow, handed-in predictions, lookahead with a Python model, batches equal
single shields, pickling, and the argument checks (one place, clear errors)."""

import copy
import pickle

import numpy as np
import pytest

import safedec_env as sd
from safedec_env.nav.envs.actions import ACTIONS

REGIONS = {"hazard": {"type": "circle", "center": [0.5, 0.0], "radius": 0.3}}


def shield(mode="hcd", **kw):
    return sd.Shield(sd.Spec("G not in(hazard)", REGIONS), sd.Unicycle(ACTIONS), mode=mode, **kw)


def test_scores_are_the_offline_robustness_of_prefix_plus_candidate():
    sh = shield()
    spec, model = sh.spec, sd.Unicycle(ACTIONS)
    states = [np.array([-0.6, 0.1, 0.2]), np.array([-0.4, 0.1, 0.2]), np.array([-0.2, 0.05, 0.0])]
    for t, s in enumerate(states):
        scores = sh.observe(s)
        trace = np.array(states[: t + 1])
        assert scores.prefix_robustness == spec.robustness(trace)
        offline = [spec.robustness(np.vstack([trace, c[None]])) for c in model.predict(s)]
        np.testing.assert_array_equal(scores.robustness, offline)
    assert len(sh) == 3 and len(sh.monitor) == 3


@pytest.mark.parametrize("mode", sd.wrapper.MODES)
def test_the_mask_of_each_mode(mode):
    sh = shield(mode, margin=0.02)
    r = sh.observe([0.0, 0.0, 0.0]).robustness  # move_ahead enters the hazard
    mask = sh.scores.mask
    if mode == "unconstrained":
        assert mask.all()
    elif mode in ("hcd", "hcd_keep", "hcd_novel"):
        np.testing.assert_array_equal(mask, r >= 0.02)
    elif mode == "filter":
        # the safe actions plus this step's fallback (here a safe in-place action)
        np.testing.assert_array_equal(mask, r >= 0.02)
    elif mode in ("rcd_bounded", "rcd_keep"):  # forbid nothing; the bias is 1 - exp(-r), relative to the largest
        assert mask.all()
        b = 1.0 - np.exp(-np.asarray(r))
        np.testing.assert_allclose(sh.scores.bias, b - b.max())
    else:  # rcd forbids nothing
        assert mask.all()
        np.testing.assert_allclose(sh.scores.bias, sd.rcd(np.zeros(5), r))
    assert not mask[0] or mode in ("unconstrained", "rcd", "rcd_bounded", "rcd_keep")


def test_decide_is_the_stateless_decoder_on_the_shields_scores():
    rng = np.random.default_rng(0)
    # the keep modes' kept action (`end`) and, at the first state, the visits of each predicted pose
    first = dict(keep=[4], visits=[0, 0, 0, 0, 1])
    for mode in sd.wrapper.MODES:
        sh = shield(mode, margin=0.01)
        r = sh.observe([0.0, 0.0, 0.0]).robustness
        for _ in range(20):
            z = rng.normal(size=5)
            got = sh.decide(z)
            want = sd.decode(z, r, mode=mode, margin=0.01, in_place=sd.Unicycle(ACTIONS).in_place_actions, **first)
            assert (got.action, got.agent_action, got.intervened, got.dead_end) == (want.action, want.agent_action, want.intervened, want.dead_end)
            np.testing.assert_array_equal(got.probs, want.probs)
            # sampling with the same numpy stream gives the same draw
            a = sh.decide(z, greedy=False, seed=np.random.default_rng(5))
            b = sd.decode(z, r, mode=mode, margin=0.01, greedy=False, seed=np.random.default_rng(5), in_place=sd.Unicycle(ACTIONS).in_place_actions, **first)
            assert a.action == b.action


def test_act_executes_a_decision_as_decided_and_replaces_what_the_mode_forbids():
    sh = shield("hcd")
    sh.observe([0.0, 0.0, 0.0])
    d = sh.decide([0.0, 0.0, 5.0, 0.0, 0.0])
    assert sh.act(d.action) == d
    bare = sh.act(0)  # masked: the fallback rule (the most robust in-place action, ties to the lowest)
    assert (bare.action, bare.agent_action, bare.intervened, bare.masked) == (2, 0, True, True)
    assert sh.act(1).action == 1  # allowed: executed
    pref = shield("hcd", fallback=4)
    pref.observe([0.0, 0.0, 0.0])
    assert pref.act(0).action == 4  # the preferred fallback, since it reaches the margin
    off = shield("hcd", enforce=False)
    off.observe([0.0, 0.0, 0.0])
    d = off.act(0)
    assert (d.action, d.masked, d.intervened, d.enforced) == (0, True, False, False)


def test_handed_in_candidates_and_a_python_model_equal_the_native_unicycle():
    native, native1, model = shield(horizon=3), shield(), sd.Unicycle(ACTIONS)

    class PyModel:
        n_actions = 5

        def predict(self, state):
            return model.predict(state)

    spec = native.spec
    given = sd.Shield(spec, n_actions=5, mode="hcd")
    py = sd.Shield(spec, n_actions=5, mode="hcd", horizon=3)
    for s in ([0.0, -0.2, 0.0], [0.1, -0.2, 0.3]):
        a = native.observe(s).robustness
        np.testing.assert_array_equal(py.observe(s, model=PyModel()).robustness, a)
        one = given.observe(s, candidates=model.predict(s)).robustness
        np.testing.assert_array_equal(one, native1.observe(s).robustness)
    with pytest.raises(sd.InvalidArgumentError, match="needs a dynamics model"):
        py.observe([0.0, 0.0, 0.0], candidates=model.predict([0.0, 0.0, 0.0]))
    with pytest.raises(sd.InvalidArgumentError, match="no unicycle"):
        given.observe([0.0, 0.0, 0.0])
    with pytest.raises(sd.ShapeError, match="one predicted state per action"):
        given.observe([0.0, 0.0, 0.0], candidates=np.zeros((3, 3)))

    class Broken:
        n_actions = 5

        def predict(self, state):
            raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError, match="simulator crashed"):
        py.observe([0.0, 0.0, 0.0], model=Broken())


def test_finish_reset_and_new_spec():
    sh = shield()
    sh.observe([0.0, 0.0, 0.0])
    s = sh.observe([0.1, 0.0, 0.0], finished=True)
    assert np.isinf(s.robustness).all() and s.mask.all() and len(sh) == 2
    sh.reset()
    assert len(sh) == 0
    with pytest.raises(sd.InvalidArgumentError, match="call observe"):
        sh.decide(np.zeros(5))
    other = sd.Spec("G not in(hazard)", {"hazard": {"type": "circle", "center": [5.0, 0.0], "radius": 0.3}})
    sh.reset(other)
    assert sh.spec == other and sh.observe([0.0, 0.0, 0.0]).mask.all()


def test_vector_shield_equals_single_shields():
    rng = np.random.default_rng(1)
    spec = sd.Spec("G not in(hazard)", REGIONS)
    for mode in sd.wrapper.MODES:
        vec = sd.VectorShield(spec, 3, sd.Unicycle(ACTIONS), mode=mode)
        singles = [sd.Shield(spec, sd.Unicycle(ACTIONS), mode=mode) for _ in range(3)]
        for _ in range(4):
            states = np.column_stack([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.3, 0.3, 3), rng.uniform(-3, 3, 3)])
            out = vec.observe(states)
            for i, sh in enumerate(singles):
                s = sh.observe(states[i])
                np.testing.assert_array_equal(out["robustness"][i], s.robustness)
                np.testing.assert_array_equal(out["mask"][i], s.mask)
                assert out["prefix_robustness"][i] == s.prefix_robustness
            z = rng.normal(size=(3, 5))
            got = vec.decide(z)
            for i, sh in enumerate(singles):
                assert got["action"][i] == sh.decide(z[i]).action
            acts = vec.act([0, 1, 2])
            for i, sh in enumerate(singles):
                assert acts["action"][i] == sh.act([0, 1, 2][i]).action
        sampled = [vec.decide(z, greedy=False, seed=np.random.default_rng(3))["action"].tolist() for _ in range(2)]
        assert sampled[0] == sampled[1]


def test_pickle_and_copy_continue_the_episode():
    sh = shield("filter", margin=0.01, fallback=3)
    for s in ([0.0, 0.0, 0.0], [0.05, 0.0, 0.1]):
        sh.observe(s)
    for clone in (pickle.loads(pickle.dumps(sh)), copy.deepcopy(sh)):
        assert (clone.mode, clone.config.margin, clone.config.fallback, len(clone)) == ("filter", 0.01, 3, 2)
        np.testing.assert_array_equal(clone.scores.robustness, sh.scores.robustness)
        assert clone.act(0) == sh.act(0)
        nxt = [0.1, 0.0, 0.1]
        np.testing.assert_array_equal(clone.observe(nxt).robustness, copy.deepcopy(sh).observe(nxt).robustness)
    scores = pickle.loads(pickle.dumps(sh.scores))
    np.testing.assert_array_equal(scores.mask, sh.scores.mask)


def test_argument_checks_are_the_cores():
    spec = sd.Spec("G not in(hazard)", REGIONS)
    bad = [
        (dict(mode="monitor"), sd.InvalidArgumentError, "unconstrained"),
        (dict(margin=float("nan")), sd.NonFiniteError, "margin"),
        (dict(alpha=-1.0), sd.InvalidArgumentError, "alpha"),
        (dict(beta=float("inf")), sd.NonFiniteError, "beta"),
        (dict(horizon=0), sd.InvalidArgumentError, "horizon"),
        (dict(fallback=7), sd.InvalidArgumentError, "fallback action 7 is out of range for 5 actions"),
        (dict(in_place=[9]), sd.InvalidArgumentError, "in-place action 9"),
    ]
    for kwargs, error, match in bad:
        with pytest.raises(error, match=match):
            sd.Shield(spec, sd.Unicycle(ACTIONS), **kwargs)
    with pytest.raises(sd.InvalidArgumentError, match="needs n_actions"):
        sd.Shield(spec)
    with pytest.raises(sd.InvalidArgumentError, match="has 5 actions but n_actions = 3"):
        sd.Shield(spec, sd.Unicycle(ACTIONS), n_actions=3)
    with pytest.raises(sd.ShapeError, match="state_dim"):
        sd.Shield(sd.Spec("G (x < 1)", variables=("x",)), sd.Unicycle(ACTIONS))
    with pytest.raises(TypeError, match="takes a safedec_env.Unicycle"):
        sd.Shield(spec, lambda s, a: s)
    sh = shield()
    with pytest.raises(sd.NonFiniteError):
        sh.observe([float("nan"), 0.0, 0.0])
    sh.observe([0.0, 0.0, 0.0])
    with pytest.raises(sd.ShapeError, match="logits have 2 entries"):
        sh.decide([0.0, 1.0])
    with pytest.raises(sd.InvalidArgumentError, match="out of range"):
        sh.act(5)
    with pytest.raises(sd.InvalidArgumentError, match="complex"):
        sh.observe(np.array([0.0, 0.0, 0.0], dtype=complex))
    with pytest.raises(sd.InvalidArgumentError, match="complex"):
        sh.decide(np.zeros(5, dtype=complex))


def test_observe_writes_the_step_record_into_info():
    sh = shield()
    reset_info: dict = {"kept": 1}
    sh.observe([-0.6, 0.0, 0.0], info=reset_info, stepped=False)
    assert reset_info["kept"] == 1 and "cost" not in reset_info  # a reset carries no cost
    assert reset_info["safedec"] == {**sh.step_info(0), "robustness": reset_info["safedec"]["robustness"], "mask": reset_info["safedec"]["mask"]}
    np.testing.assert_array_equal(reset_info["action_mask"], sh.scores.mask.astype(np.int8))
    # into the hazard: the onset costs 1.0, and the last step's record carries the episode
    for x, want in ((-0.1, 0.0), (0.4, 1.0), (0.45, 0.0)):
        info: dict = {}
        sh.act(1)
        sh.observe([x, 0.0, 0.0], info=info, start=3)
        assert info["cost"] == want == sh.step_cost
        assert info["safedec"]["action"] == 4 and info["safedec"]["agent_action"] == 4  # shifted by start
    final: dict = {}
    sh.act(1)
    sh.observe([0.5, 0.0, 0.0], info=final, finished=True)
    record = final["safedec"]
    assert record["satisfied"] is False and record["trajectory_robustness"] == sh.scores.prefix_robustness < 0
    assert record["episode"] == sh.episode and record["episode"]["cost"] == 1.0 and record["episode"]["steps"] == 4
    with pytest.raises(TypeError):
        sh.observe([0.0, 0.0, 0.0], info=[1, 2])  # the record goes into a dict


def test_decide_with_uniforms_drawn_ahead_equals_drawing_each_step():
    logits = np.array([0.3, 1.0, -0.2, 0.5, 0.0])
    runs = []
    for ahead in (False, True):
        sh, rng = shield("rcd", beta=2.0), np.random.default_rng([0, 7])
        draws = rng.random((64, 3)) if ahead else None
        actions = []
        for t in range(40):
            sh.observe([-0.9 + 0.02 * t, 0.01 * t, 0.1 * t])
            d = sh.decide(logits, greedy=False, uniforms=draws[t]) if ahead else sh.decide(logits, greedy=False, seed=rng)
            actions.append((d.action, d.agent_action))
            sh.act(d.action)
        runs.append(actions)
    assert runs[0] == runs[1] and len({a for a, _ in runs[0]}) > 1


@pytest.mark.parametrize(
    ("uniforms", "error", "needle"),
    [
        ([0.1, 0.2], sd.ShapeError, "takes 3"),
        ([0.1, 1.0, 0.2], sd.InvalidArgumentError, "[0, 1)"),
        ([0.1, float("nan"), 0.2], sd.InvalidArgumentError, "[0, 1)"),
        ([-0.1, 0.5, 0.2], sd.InvalidArgumentError, "[0, 1)"),
    ],
)
def test_decide_checks_the_uniforms(uniforms, error, needle):
    sh = shield()
    sh.observe([0.0, 0.0, 0.0])
    with pytest.raises(error, match=needle.replace("[", r"\[").replace(")", r"\)")):
        sh.decide(np.zeros(5), greedy=False, uniforms=uniforms)
    with pytest.raises(TypeError, match="not both"):
        sh.decide(np.zeros(5), greedy=False, seed=1, uniforms=[0.1, 0.2, 0.3])


def test_pickle_keeps_the_episodes_counts_and_cost():
    sh = shield("hcd", cost="violated")
    for x in (-0.6, 0.4, 0.45):
        sh.observe([x, 0.0, 0.0])
        sh.act(0)
    back = pickle.loads(pickle.dumps(sh))
    assert back.episode == sh.episode and back.config.cost == "violated" and back.episode["cost"] == 2.0
    for s in (sh, back):
        s.observe([0.5, 0.0, 0.0])
    assert back.episode == sh.episode and back.step_cost == sh.step_cost == 1.0
    with pytest.raises(sd.InvalidArgumentError, match="did you mean `onset`"):
        shield(cost="onsett")


def test_shield_and_vector_shield_take_one_config_and_round_trip_it():
    spec = sd.Spec("G not in(hazard)", REGIONS)
    config = sd.ShieldConfig(mode="hcd_novel", margin=0.02, horizon=1, aggregate="worst", max_sequences=500,
                             budget_ms=50.0, ranges={"x": (-3.0, 3.0)}, fallback=4)
    # the preset expands into its mode and options, once, in the core
    d = config.to_dict()
    assert (d["mode"], d["keep_mass"], d["novelty"], d["margin"], d["max_sequences"]) == ("hcd", True, 1.0, 0.02, 500)
    single = sd.Shield(spec, sd.Unicycle(ACTIONS), config=config)
    vector = sd.VectorShield(spec, 2, sd.Unicycle(ACTIONS), config=config)
    assert single.config == vector.config == config
    # the same settings as keywords make the same config
    assert sd.Shield(spec, sd.Unicycle(ACTIONS), mode="hcd_novel", margin=0.02, max_sequences=500, budget_ms=50.0,
                     ranges={"x": (-3.0, 3.0)}, fallback=4).config == config
    assert eval(repr(config), {"ShieldConfig": sd.ShieldConfig, "inf": float("inf")}) == config
    assert pickle.loads(pickle.dumps(config)) == config
    assert "ShieldConfig(mode='hcd'" in repr(single) and "ShieldConfig(mode='hcd'" in repr(vector)
    states = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.2]])
    single.observe(states[0])
    vector.observe(states)
    for clone in (pickle.loads(pickle.dumps(single)), copy.deepcopy(single)):
        assert clone.config == config and repr(clone) == repr(single)
        np.testing.assert_array_equal(clone.scores.robustness, single.scores.robustness)
        assert clone.decide(np.zeros(5)) == single.decide(np.zeros(5))
    again = pickle.loads(pickle.dumps(vector))
    assert again.config == config and repr(again) == repr(vector)
    z = np.zeros((2, 5))
    np.testing.assert_array_equal(again.decide(z)["probs"], vector.decide(z)["probs"])
    # the vector shield takes every setting the single one does
    sd.VectorShield(spec, 2, sd.Unicycle(ACTIONS), aggregate="mean", max_sequences=10, budget_ms=5.0, ranges={"y": (-1, 1)})


def test_an_option_the_mode_does_not_use_is_refused():
    spec = sd.Spec("G not in(hazard)", REGIONS)
    cases = [
        (dict(mode="hcd", bias="bounded"), 'bias is not used by mode "hcd"'),
        (dict(mode="filter", keep_mass=True), 'keep_mass is not used by mode "filter"'),
        (dict(mode="hcd", novelty=1.0), "novelty needs keep_mass=True"),
        (dict(mode="rcd", keep=[4]), "keep .* is used only with keep_mass=True"),
        (dict(mode="hcd_keep", novelty_cell=[0.2, 0.2, 0.5]), "novelty_cell is used only with novelty="),
        (dict(mode="hcd", colour="red"), "unknown field `colour`"),
        (dict(mode="hcd_detour"), "hcd_detour was removed"),
    ]
    for options, message in cases:
        with pytest.raises(sd.InvalidArgumentError, match=message):
            sd.Shield(spec, sd.Unicycle(ACTIONS), **options)
        with pytest.raises(sd.InvalidArgumentError, match=message):
            sd.VectorShield(spec, 2, sd.Unicycle(ACTIONS), **options)
    with pytest.raises(sd.InvalidArgumentError, match='bias is not used by mode "hcd"'):
        sd.ShieldConfig(mode="hcd", bias="bounded")
    # composed options are the presets' decoders
    spec_true = sd.Spec("G true", variables=("x", "y", "theta"))
    a = sd.Shield(spec_true, sd.Unicycle(ACTIONS), mode="rcd", bias="bounded", keep_mass=True, novelty=1.0)
    b = sd.Shield(spec_true, sd.Unicycle(ACTIONS), mode="rcd_keep")
    assert a.config == b.config and a.mode == "rcd_keep"


def test_the_pose_based_options_refuse_a_model_without_a_pose():
    spec = sd.Spec("G not in(hazard)", REGIONS)
    unicycle = sd.Unicycle(ACTIONS)
    # a model whose predictions are handed in declares nothing
    fault = (2, [0.05] * 5, [0.05] * 5)
    for options in (dict(mode="hcd_novel"), dict(mode="rcd_keep"), dict(mode="hcd", fault=fault)):
        with pytest.raises(sd.InvalidArgumentError, match=r"declare a pose, e\.g\. pose=sd\.Pose\(position=\(0, 1\), heading=2\)"):
            sd.Shield(spec, n_actions=5, **options)
        with pytest.raises(sd.InvalidArgumentError, match="declare a pose"):
            sd.VectorShield(spec, 2, n_actions=5, **options)
    # with the pose declared, the external model decides as the native unicycle does
    declared = sd.Shield(spec, n_actions=5, pose=sd.Pose(position=(0, 1), heading=2), mode="hcd_novel", keep=[4])
    native = sd.Shield(spec, unicycle, mode="hcd_novel")
    assert unicycle.pose == sd.Pose(position=(0, 1), heading=2)
    for state in ([0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]):
        declared.observe(state, candidates=unicycle.predict(state))
        native.observe(state)
        assert declared.decide(np.zeros(5)) == native.decide(np.zeros(5))
        declared.act(4)
        native.act(4)
    # a pose of one position (a 1-D state) takes the fault rule too
    line = sd.Shield(sd.Spec("G x < 1", variables=("x",)), n_actions=2, pose=sd.Pose(position=(0,)),
                     fault=(1, [0.01, 0.01], [0.1, 0.1]))
    line.observe([0.0], candidates=[[0.5], [-0.5]])
    assert line.act(0).action == 0


def test_a_wrapped_env_whose_state_has_no_pose_refuses_the_pose_based_options():
    """CartPole's state (x, x_dot, theta, theta_dot) has no planar pose: a model that declares none makes the novelty
    term and the fault rule refuse, at construction, with a message that says what to declare."""
    import gymnasium as gym

    from safedec_env.wrapper import SafeDecWrapper

    push = (np.array([0.0, -0.004, 0.0, 0.006]), np.array([0.0, 0.004, 0.0, -0.006]))
    kw = dict(spec="G (abs(x) < 1.0)", variables=("x", "x_dot", "theta", "theta_dot"), state_fn="obs",
              dynamics=lambda s, a: s + push[a])
    for options in (dict(mode="hcd_novel"), dict(mode="rcd_keep"), dict(mode="hcd", fault=(2, [0.05] * 2, [0.05] * 2))):
        with pytest.raises(sd.InvalidArgumentError, match=r"needs to know which state components are the position.*declare a pose"):
            SafeDecWrapper(gym.make("CartPole-v1"), **kw, **options)
    # the options that need no pose still work on it
    env = SafeDecWrapper(gym.make("CartPole-v1"), **kw, mode="hcd_keep", keep=[0])
    _, info = env.reset(seed=0)
    assert info["safedec"]["action"] == -1 and set(info["safedec"]["mask"].tolist()) <= {True, False}
