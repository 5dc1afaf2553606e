"""Process-wide test setup."""

import importlib.util

# torch loads triton's native libraries on its first optimizer (torch._dynamo). Loaded after pygame's SDL
# (tests/test_render_human.py) and MuJoCo's offscreen EGL rendering (tests/test_render.py) in the same
# process, that load segfaults, so a run that reaches the first PPO only after those tests crashed.
# Loading them first keeps every selection and order of tests safe.
if importlib.util.find_spec("torch") is not None:
    import torch._dynamo  # noqa: F401
