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
