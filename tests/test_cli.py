"""The `safedec check` command."""

import subprocess
import sys

import numpy as np

from safedec_env.cli import main


def test_check_prints_normal_form_and_tree(capsys):
    assert main(["check", "always[0:3](x>1) and !(y<2)"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("G[0,3] (x > 1) and not (y < 2)\n")
    assert "  G[0,3]\n    x > 1\n" in out


def test_check_evaluates_a_trace(tmp_path, capsys):
    path = tmp_path / "run.csv"
    path.write_text("x,y,theta\n2,0,0\n3,0,0\n")
    assert main(["check", "G (x > 1.5)", "--trace", str(path), "--all"]) == 0
    out = capsys.readouterr().out
    assert "robustness at t=0 over 2 samples: 0.5 (satisfied)" in out
    np.save(tmp_path / "run.npy", np.array([[1.0, 0.0, 0.0]]))
    assert main(["check", "G (x > 1.5)", "--trace", str(tmp_path / "run.npy")]) == 0
    assert "-0.5 (violated)" in capsys.readouterr().out


def test_check_reports_errors_with_exit_code_2(capsys):
    assert main(["check", "G (x >"]) == 2
    assert "error: expected a term" in capsys.readouterr().err


def test_module_entry_point_runs():
    result = subprocess.run([sys.executable, "-m", "safedec_env", "check", "F x > 0"], capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.startswith("F (x > 0)")
