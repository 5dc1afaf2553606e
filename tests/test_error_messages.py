"""The errors a new user meets on a foreign env say what is wrong and how to fix it ("did you mean" for names)."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env._core import suggest
from safedec_env.cli import main

HAZARD = {"hazard": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}}


@pytest.mark.parametrize(
    "text, regions, error, hint",
    [
        ("alwyas (x > 0)", None, sd.UnknownVariableError, "did you mean `always`"),
        ("G (thetaa < 1)", None, sd.UnknownVariableError, "did you mean `theta`"),
        ("G not in(hazrd)", HAZARD, sd.UnknownRegionError, "did you mean `hazard`"),
        ("evetnually (x > 0)", None, sd.UnknownVariableError, "did you mean `eventually`"),
    ],
)
def test_spec_typos_get_a_suggestion(text, regions, error, hint):
    with pytest.raises(error, match=hint):
        sd.Spec(text, regions)


def test_far_names_get_no_suggestion():
    with pytest.raises(sd.UnknownVariableError) as exc:
        sd.Spec("G (velocity < 1)")
    assert "did you mean" not in str(exc.value)
    assert suggest("velocity", ["x", "y", "theta"]) is None


def test_named_spec_and_mode_typos():
    with pytest.raises(sd.InvalidArgumentError, match="did you mean `avoid`"):
        sd.named_spec("avoidd", HAZARD)
    with pytest.raises(sd.InvalidArgumentError, match='did you mean "filter"'):
        sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", variables=("a", "b", "c", "d"),
                          dynamics="simulate", mode="filtr")


def test_classic_control_before_reset():
    env = sd.SafeDecWrapper(gym.make("MountainCar-v0"), spec="G (position > -1.1)",
                            variables=("position", "velocity"), dynamics="simulate")
    _, info = env.reset(seed=0)  # wrapping before the first reset works
    assert info["safedec"]["mask"].all()
    with pytest.raises(gym.error.ResetNeeded, match="call env.reset"):
        sd.classic_control(gym.make("MountainCar-v0")).predict([0.0, 0.0])


def _check(tmp_path, capsys, text, spec="G (x > 0)", variables=("x", "v"), suffix=".csv"):
    path = tmp_path / f"trace{suffix}"
    if suffix == ".npy":
        np.save(path, text)
    else:
        path.write_text(text)
    try:
        code = main(["check", spec, "--variables", *variables, "--trace", str(path), "--all"])
    except SystemExit as exc:
        return None, str(exc)
    return code, capsys.readouterr().out


def test_check_trace_reads_columns_by_header_name(tmp_path, capsys):
    code, out = _check(tmp_path, capsys, "v,x\n1,5\n2,-6\n")
    assert code == 0
    # x is the second column of the file: robustness of G (x > 0) is min(5, -6)
    assert "robustness at t=0 over 2 samples: -6.0 (violated)" in out


@pytest.mark.parametrize(
    "text, message",
    [
        ("1\n2\n", "has 1 columns, the spec's state has 2"),            # not one sample of (x, v)
        ("x,vv\n1,2\n", "did you mean `v`"),                              # a column the spec has not
        ("x,x\n1,2\n", "names x twice"),
        ("x\n1\n", "has no column for v"),
        ("1,2\n3\n", "different numbers of values"),
    ],
)
def test_check_trace_refuses_ambiguous_or_wrong_shapes(tmp_path, capsys, text, message):
    code, out = _check(tmp_path, capsys, text)
    assert code is None and message in out


def test_check_trace_npy_shapes(tmp_path, capsys):
    code, out = _check(tmp_path, capsys, np.array([1.0, 2.0]), suffix=".npy")
    assert code is None and "with shape (T, 2)" in out
    code, out = _check(tmp_path, capsys, np.array([1.0, 2.0]), variables=("x",), suffix=".npy")
    assert code == 0 and "over 2 samples: 1.0" in out


def test_check_named_typo(capsys):
    assert main(["check", "avoidd", "--named"]) == 2
    assert "did you mean `avoid`" in capsys.readouterr().err
