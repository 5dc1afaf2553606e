"""Where a SafeNav episode's CPU goes (``safedec bench --safenav``): reset, the env's step (of it, the
MuJoCo physics), the policy and the shield, per episode of ``safedec eval``'s cell mix, each as a ratio
to a baseline measured in the same run: the MuJoCo physics of those episodes (the ``mj_step`` calls).

The episodes are ``safedec eval``'s own (:func:`safedec_env.nav.eval.episode_task`, envs and caches as
a worker keeps them), in its task order; the terms are CPU time of this thread around
``SafeNavEnv.reset``, ``SafeNavEnv.step``, the policy's ``logits`` and every ``mj_step`` call; the
shield is the rest of the episode (the wrapper's scoring and ``decide``). A primitive replayed from the
transition cache runs no physics; the share replayed is shown. Run with the cache off, then on.
"""

from __future__ import annotations

import time
from typing import Any, Dict, Sequence

import mujoco
import numpy as np

from safedec_env.nav import eval as study
from safedec_env.nav.envs import scene_cache
from safedec_env.nav.envs.safenav import SafeNavEnv

PAPER_MODES = ("unconstrained", "filter", "hcd", "rcd")
_clock = time.thread_time
#: one mj_step call in this many is timed
SAMPLE = 8


class _Timed:
    """A policy whose ``logits`` calls are timed into ``sink["policy"]``."""

    def __init__(self, policy: Any, sink: Dict[str, float]) -> None:
        self.policy, self.sink = policy, sink

    def logits(self, obs: Any) -> Any:
        start = _clock()
        out = self.policy.logits(obs)
        self.sink["policy"] += _clock() - start
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.policy, name)


def episode_split(episodes: int = 3, policy: str = "oracle", modes: Sequence[str] = PAPER_MODES,
                  transitions: bool = True) -> Dict[str, Any]:
    """CPU seconds per episode of each term over ``episodes`` per cell of the cell mix, and the baseline;
    ``transitions=False`` runs every primitive (no transition cache)."""
    config = study.EvalConfig(episodes=episodes, policy=policy, modes=tuple(modes)).validated()
    sink = {"reset": 0.0, "step": 0.0, "policy": 0.0, "total": 0.0, "sampled": 0.0, "sampled_steps": 0.0,
            "physics_steps": 0.0, "reset_steps": 0.0, "in_reset": 0}
    real_step, real_reset, real_env_step = mujoco.mj_step, SafeNavEnv.reset, SafeNavEnv.step
    real_make_policy = study.make_policy

    calls = [0]

    def counting(m: Any, d: Any, nstep: int = 1) -> None:
        # every SAMPLE-th call timed (a clock read costs a few us, a 10 ms physics step some tens)
        calls[0] += 1
        if calls[0] % SAMPLE:
            real_step(m, d, nstep)
        else:
            start = _clock()
            real_step(m, d, nstep)
            sink["sampled"] += _clock() - start
            sink["sampled_steps"] += nstep
        sink["physics_steps" if sink["in_reset"] == 0 else "reset_steps"] += nstep

    def reset(self: SafeNavEnv, **kwargs: Any) -> Any:
        start = _clock()
        sink["in_reset"] += 1
        out = real_reset(self, **kwargs)
        sink["in_reset"] -= 1
        sink["reset"] += _clock() - start
        return out

    def env_step(self: SafeNavEnv, action: Any) -> Any:
        start = _clock()
        out = real_env_step(self, action)
        sink["step"] += _clock() - start
        return out

    scene_cache.clear_caches()
    saved_transitions = scene_cache.CACHES["transitions"]
    if not transitions:
        scene_cache.CACHES["transitions"] = scene_cache.Transitions(0)
    mujoco.mj_step, SafeNavEnv.reset, SafeNavEnv.step = counting, reset, env_step
    study.make_policy = lambda config, env: _Timed(real_make_policy(config, env), sink)
    keys = [(spec, mode, i) for spec in config.specs for mode in config.modes for i in range(config.episodes)]
    try:
        lengths = []
        for spec, mode, i in keys:
            start = _clock()
            lengths.append(study.episode_task(config, spec, mode, i).length)
            sink["total"] += _clock() - start
    finally:
        mujoco.mj_step, SafeNavEnv.reset, SafeNavEnv.step = real_step, real_reset, real_env_step
        study.make_policy = real_make_policy
        replayed = scene_cache.cache_stats()["transitions"]
        scene_cache.CACHES["transitions"] = saved_transitions
    n = len(keys)
    out = {k: v / n for k, v in sink.items()}
    # the steps' physics: their mj_steps at the sampled calls' cost per step
    out["physics"] = out["physics_steps"] * sink["sampled"] / max(1.0, sink["sampled_steps"])
    out.update(episodes=n, mean_length=float(np.mean(lengths)),
               replayed=replayed[1] / max(1, replayed[1] + replayed[2]),
               policy_name=policy, transitions=transitions)
    out["shield"] = out["total"] - out["reset"] - out["step"] - out["policy"]
    return out


def split_table(r: Dict[str, Any]) -> str:
    base = r["physics"]
    ratio = (lambda s: f"{s / base:8.2f}x") if base > 0 else (lambda s: "       -")
    rows = [("reset", r["reset"]), ("env step", r["step"]), ("  of it, MuJoCo physics (mj_step)", base),
            ("  of it, controller, rays, observation", r["step"] - base), ("policy (logits)", r["policy"]),
            ("shield (wrapper scoring + decide)", r["shield"]), ("episode", r["total"])]
    cache = "on" if r["transitions"] else "off"
    lines = [f"SafeNav episode cost: policy {r['policy_name']}, {r['episodes']} episodes of safedec eval's cell mix "
             f"(mean length {r['mean_length']:.1f}), transition cache {cache}, CPU ms per episode",
             f"{'term':<40} {'ms':>9} {'x physics':>10}"]
    lines += [f"{name:<40} {1000 * s:9.2f} {ratio(s)}" for name, s in rows]
    per_step = 1e6 * base / max(1.0, r["physics_steps"])
    lines.append(f"  physics: {r['physics_steps']:.0f} mj_steps per episode in steps (+ {r['reset_steps']:.0f} settling in resets) "
                 f"at {per_step:.1f} us; "
                 f"primitives replayed from the transition cache: {100 * r['replayed']:.0f} %")
    return "\n".join(lines)


def main(episodes: int = 3, policies: Sequence[str] = ("oracle",)) -> None:
    for policy in policies:
        for transitions in (False, True):
            print(split_table(episode_split(episodes, policy, transitions=transitions)))
            print()
