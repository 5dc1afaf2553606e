"""The wrapper's settings are one ``sd.ShieldConfig``, checked by the core before any episode's spec exists."""

import gymnasium as gym
import pytest

import safedec_env as sd

SPEC = "G (abs(x_dot) < 0.3)"
VARIABLES = ("x", "x_dot", "theta", "theta_dot")


def _cartpole(spec=SPEC, **options):
    return sd.SafeDecWrapper(gym.make("CartPole-v1"), spec=spec, variables=VARIABLES, dynamics="simulate", **options)


def test_config_and_options_make_one_config_the_shield_runs():
    env = _cartpole(config=sd.ShieldConfig(mode="rcd", beta=2.0, margin=0.01), alpha=0.5)
    assert env.shield_config == sd.ShieldConfig(mode="rcd", beta=2.0, margin=0.01, alpha=0.5)
    assert (env.mode, env.alpha, env.beta, env.margin, env.horizon) == ("rcd", 0.5, 2.0, 0.01, 1)
    env.reset(seed=0)
    assert env.shield.config == env.shield_config
    # a mapping as config is the same settings
    assert _cartpole(config={"mode": "rcd", "beta": 2.0}, margin=0.01, alpha=0.5).shield_config == env.shield_config
    # a preset's label is the wrapper's mode
    assert _cartpole(mode="hcd_keep").mode == sd.ShieldConfig(mode="hcd_keep").label == "hcd_keep"


@pytest.mark.parametrize("options", [{"beta": -1.0, "mode": "rcd"}, {"keep": [0]}, {"horizon": 0}, {"margins": [0.1]},
                                     {"mode": "hcd_novel"}, {"magic": 1}])
def test_bad_settings_are_refused_at_construction_with_the_cores_message(options):
    with pytest.raises(Exception) as core:
        sd.Shield(sd.Spec(SPEC, variables=VARIABLES), n_actions=2, **options)
    with pytest.raises(core.type) as fixed:
        _cartpole(**options)
    # a spec built at every reset (over regions drawn per episode): refused at construction all the same
    with pytest.raises(core.type) as per_episode:
        _cartpole(regions=lambda env: {}, **options)
    assert str(fixed.value) == str(per_episode.value) == str(core.value)


def test_a_pose_given_to_the_wrapper_reaches_the_check_and_the_shield():
    # the simulator declares no pose: hcd_novel is refused without one, runs with pose=
    env = _cartpole(mode="hcd_novel", pose=sd.Pose(position=(0,)))
    env.reset(seed=0)
    assert env.mode == "hcd_novel" and "pose" not in env.shield_config.to_dict()
    env.step(0)


def test_the_episode_record_before_the_first_reset_is_the_cores():
    # a spec built at each reset: no shield yet, and the statistics are the core's record of an episode not begun
    env = _cartpole(regions=lambda env: {})
    assert env.shield is None
    before = env.episode_statistics()
    assert before == sd.Shield.empty_episode()
    env.reset(seed=0)
    started = env.episode_statistics()
    assert set(before) == set(started) and started["steps"] == before["steps"] == 0
    assert before["satisfied"] and before["trajectory_robustness"] == float("inf")


def test_a_configs_settings_read_as_attributes_and_a_misspelling_is_named():
    config = sd.ShieldConfig(mode="hcd_novel", margin=0.05, horizon=2)
    every = config.to_dict()
    assert (config.margin, config.horizon, config.novelty, config.keep_mass) == (0.05, 2, every["novelty"], True)
    assert all(getattr(config, name) == value for name, value in every.items())
    with pytest.raises(AttributeError, match="no setting `margni`; did you mean `margin`"):
        config.margni
    shield = sd.Shield(sd.Spec("G (x < 1)"), n_actions=2, config=config, pose=sd.Pose(position=(0, 1), heading=2))
    assert shield.config == config and shield.config.margin == 0.05
