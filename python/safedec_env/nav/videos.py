"""The ``safedec eval --video DIR`` videos: one episode per decoding mode of an eval config, each frame
with the shield's panel (the library's :func:`safedec_env.render.record_episode`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from safedec_env.nav import eval as experiment
from safedec_env.render import record_episode

__all__ = ["write_eval_videos"]


def write_eval_videos(config: Any, directory: str, fmt: str = "gif", index: int = 0, max_frames: int = 300) -> list:
    """One episode (``index``) of the first spec of a ``safedec eval`` config per decoding mode, as
    ``DIRECTORY/<spec>_<mode>.<fmt>``, each frame with the shield's panel (``safedec eval --video DIR``).
    The episode's seed and decoding stream are the eval's, so the videos show the cells' own episodes."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    spec = config.specs[0]
    rendering = replace(config, env_kwargs={**dict(config.env_kwargs), "render_mode": "rgb_array"})
    written = []
    for mode in config.modes:
        env, _ = experiment.make_env(rendering, spec, mode)
        try:
            policy = experiment.make_policy(rendering, env)
            policy.reset(config.seed + index)
            rng = np.random.default_rng([config.seed, index])

            def act(e: Any, obs: Any) -> int:
                return e.decide(np.asarray(policy.logits(obs), dtype=np.float64), greedy=config.greedy, seed=rng).action

            path = out / f"{spec}_{mode}.{fmt}"
            stats = record_episode(env, act, str(path), seed=config.seed + index, max_frames=max_frames)
            written.append((str(path), stats))
        finally:
            env.close()
    return written
