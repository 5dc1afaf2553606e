"""safedec bench --env ID --spec TEXT and bench.env_rows: the user's own env timed bare and wrapped in one run."""

import json

import pytest

from safedec_env import bench
from safedec_env.cli import main

VARS = ("x", "x_dot", "theta", "theta_dot")


def test_env_rows_time_every_mode_against_the_bare_env():
    rows = bench.env_rows("CartPole-v1", "G (abs(x) < 1)", variables=VARS, modes=("unconstrained", "hcd"), steps=60, blocks=3)
    assert [r["mode"] for r in rows] == ["bare", "unconstrained", "hcd"]
    bare = rows[0]["us_per_step"]
    for r in rows:
        assert r["us_per_step"] > 0
        assert r["ratio"] == pytest.approx(r["us_per_step"] / bare)
        assert r["overhead_us"] == pytest.approx(r["us_per_step"] - bare)


def test_cli_bench_env(tmp_path, capsys):
    out = tmp_path / "rows.json"
    code = main(["bench", "--env", "FrozenLake-v1", "--spec", "G (s >= 0)", "--variables", "s", "--dynamics", "stay",
                 "--modes", "hcd", "--steps", "40", "--blocks", "2", "--json", str(out)])
    assert code == 0
    assert "SafeDecWrapper on FrozenLake-v1" in capsys.readouterr().out
    assert [r["mode"] for r in json.loads(out.read_text())["env"]] == ["bare", "hcd"]


def test_cli_bench_env_needs_a_spec():
    with pytest.raises(SystemExit, match="needs --spec"):
        main(["bench", "--env", "CartPole-v1"])


def test_cli_bench_env_refuses_a_non_discrete_env(capsys):
    assert main(["bench", "--env", "Pendulum-v1", "--spec", "G true", "--variables", "a", "b", "c"]) == 2
    assert "Discrete action space" in capsys.readouterr().err


# ------------------------------------------------------------------ any env (issue 20): state, Tuple obs, models

def _bench_env(capsys, *args):
    code = main(["bench", "--steps", "30", "--blocks", "2", "--modes", "hcd", *args])
    return code, capsys.readouterr()


def test_blackjack_a_tuple_observation_with_a_learned_model(capsys):
    pytest.importorskip("sklearn")
    code, out = _bench_env(capsys, "--env", "Blackjack-v1", "--spec", "G (s0 <= 21)", "--dynamics", "learned",
                           "--learn-steps", "400")
    assert code == 0, out.err
    assert "state: s0 s1 s2 (obs)" in out.out and "held-out steps (seeds 200000..)" in out.out
    assert "SafeDecWrapper on Blackjack-v1" in out.out


def test_acrobot_the_state_from_an_attribute_and_exact_lookahead(capsys):
    code, out = _bench_env(capsys, "--env", "Acrobot-v1", "--state-fn", "state", "--variables", "t1", "t2", "dt1", "dt2",
                           "--spec", "G (abs(dt1) < 4) and F[0,150] (-cos(t1) - cos(t1 + t2) > 1)")
    assert code == 0, out.err
    assert "dynamics: simulate" in out.out and "SafeDecWrapper on Acrobot-v1" in out.out


def test_lunar_lander_with_a_learned_linear_model(capsys):
    pytest.importorskip("Box2D")
    pytest.importorskip("sklearn")
    code, out = _bench_env(capsys, "--env", "LunarLander-v3", "--spec", "G (abs(s4) < 0.5)", "--dynamics",
                           "learned:linear", "--learn-steps", "600")
    assert code == 0, out.err
    assert "state: s0 s1 s2 s3 s4 s5 s6 s7 (obs)" in out.out and "SafeDecWrapper on LunarLander-v3" in out.out


def acrobot_tip(env):
    """A state function given as module:function (this test module)."""
    import numpy as np

    t1, t2 = env.unwrapped.state[:2]
    return np.array([-np.cos(t1) - np.cos(t1 + t2)])


def test_a_state_function_and_a_dynamics_function_by_import_path(capsys, monkeypatch):
    import os

    monkeypatch.chdir(os.path.dirname(__file__))
    code, out = _bench_env(capsys, "--env", "Acrobot-v1", "--state-fn", "test_bench_env:acrobot_tip",
                           "--variables", "h", "--spec", "G (h < 1.9)", "--dynamics", "test_bench_env:_stay_model")
    assert code == 0, out.err
    assert "state: h (test_bench_env:acrobot_tip)" in out.out


def _stay_model(state, action):
    return state


@pytest.mark.parametrize(("args", "says"), [
    (["--env", "LunarLander-v3", "--spec", "G (abs(s4) < 0.5)"], "--dynamics learned"),
    (["--env", "Acrobot-v1", "--spec", "G (abs(s4) < 4)"], "pick the simulator's state with --state-fn"),
    (["--env", "Acrobot-v1", "--spec", "G (abs(a) < 4)", "--variables", "a", "b"], "the state (the observation) has 6"),
    (["--env", "Acrobot-v1", "--spec", "G true", "--state-fn", "nothing_here"], "has no attribute 'nothing_here'"),
    (["--env", "Acrobot-v1", "--spec", "G true", "--state-fn", "no_such_module:f"], "cannot import it"),
    (["--env", "Acrobot-v1", "--spec", "G true", "--dynamics", "wishful"], "--dynamics must be one of"),
])
def test_what_does_not_fit_is_said_clearly(capsys, args, says):
    if "LunarLander-v3" in args:
        pytest.importorskip("Box2D")
    code, out = _bench_env(capsys, *args)
    assert code == 2 and says in out.err, out.err
