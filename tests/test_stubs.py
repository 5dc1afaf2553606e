"""The shipped type stubs match the compiled module (mypy.stubtest)."""

import subprocess
import sys
from pathlib import Path

import pytest


def test_core_stubs_match_runtime():
    pytest.importorskip("mypy")
    result = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "safedec_env._core", "--allowlist", str(Path(__file__).with_name("stubtest_allowlist.txt"))],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
