"""Process-wide test setup."""

import importlib.util
import os
from typing import Iterator

import pytest

# torch loads triton's native libraries on its first optimizer (torch._dynamo). Loaded after pygame's SDL
# (tests/test_render_human.py) and MuJoCo's offscreen EGL rendering (tests/test_render.py) in the same
# process, that load segfaults, so a run that reaches the first PPO only after those tests crashed.
# Loading them first keeps every selection and order of tests safe.
if importlib.util.find_spec("torch") is not None:
    import torch._dynamo  # noqa: F401


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_the_sessions_temporary_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """SB3's ``learn()`` without a logger makes a ``/tmp/SB3-<date-time>`` folder per call unless
    ``$SB3_LOGDIR`` names one (``stable_baselines3.common.logger.configure``): a suite run left dozens."""
    previous = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3-logs"))
    yield
    if previous is None:
        os.environ.pop("SB3_LOGDIR", None)
    else:
        os.environ["SB3_LOGDIR"] = previous
