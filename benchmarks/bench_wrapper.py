"""SafeDecWrapper overhead per step, in each mode, against the bare env in the same run.

Envs: the tests' point-robot env (``tests/pointnav.py``: a ~5 us step, so the
ratio shows the wrapper's own cost), CartPole-v1 with exact lookahead by
simulation (the cost of simulating each action), and ``SafeNav-v0`` if
MuJoCo is importable (the budget: the wrapper adds under 10% to a SafeNav
step). Bare and wrapped envs are stepped in alternating blocks with the same
seeded random actions; only ``step`` is timed (resets are not); each number
is the median over blocks. Besides the wrapped/bare ratio (two envs, so
machine noise enters), a timer wrapper under the SafeDecWrapper measures the
inner env's share of the very same steps: ``own %`` = wrapper time / inner
env time, the number the SafeNav budget (< 10%) is about.

Run: ``python benchmarks/bench_wrapper.py [--steps 2000] [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any, Callable, Dict, List

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

from safedec_env.wrapper import SafeDecWrapper  # noqa: E402

MODES = ("monitor", "filter", "hcd", "rcd")


class InnerTimer(gym.Wrapper):
    """Sits under the SafeDecWrapper and accumulates the time spent in the env's own step."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.elapsed = 0.0

    def step(self, action):
        t = time.perf_counter()
        out = self.env.step(action)
        self.elapsed += time.perf_counter() - t
        return out


def time_steps(env: gym.Env, actions: np.ndarray, seed: int) -> tuple:
    """(seconds per step, of which inside the inner env) over `actions` (resets excluded)."""
    env.reset(seed=seed)
    timer = env.env if isinstance(getattr(env, "env", None), InnerTimer) else None
    if timer is not None:
        timer.elapsed = 0.0
    total = 0.0
    clock = time.perf_counter
    for a in actions:
        t = clock()
        _, _, term, trunc, _ = env.step(int(a))
        total += clock() - t
        if term or trunc:
            if timer is not None:
                before = timer.elapsed
            env.reset()
            if timer is not None:
                timer.elapsed = before
    inner = timer.elapsed if timer is not None else total
    return total / len(actions), inner / len(actions)


def bench(name: str, make_bare: Callable[[], gym.Env], wrap: Callable[[gym.Env, str], gym.Env], steps: int, blocks: int, n_actions: int, modes=MODES) -> List[Dict[str, Any]]:
    rng = np.random.default_rng(0)
    bare = make_bare()
    wrapped = {m: wrap(InnerTimer(make_bare()), m) for m in modes}
    per_block = max(steps // blocks, 1)
    times: Dict[str, List[float]] = {"bare": [], **{m: [] for m in modes}}
    own: Dict[str, List[float]] = {m: [] for m in modes}
    # warm up
    for env in [bare, *wrapped.values()]:
        time_steps(env, rng.integers(0, n_actions, size=min(per_block, 50)), 0)
    for b in range(blocks):
        actions = rng.integers(0, n_actions, size=per_block)
        times["bare"].append(time_steps(bare, actions, b)[0])
        for m in modes:
            total, inner = time_steps(wrapped[m], actions, b)
            times[m].append(total)
            own[m].append((total - inner) / inner)
    base = float(np.median(times["bare"]))
    rows = [{"env": name, "mode": "bare", "us_per_step": 1e6 * base, "ratio": 1.0, "overhead_us": 0.0, "own_fraction": 0.0}]
    for m in modes:
        t = float(np.median(times[m]))
        frac = float(np.median(own[m]))
        rows.append(
            {"env": name, "mode": m, "us_per_step": 1e6 * t, "ratio": t / base, "overhead_us": 1e6 * (t - base), "own_fraction": frac}
        )
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4000, help="timed steps per env and mode (SafeNav: a tenth)")
    p.add_argument("--blocks", type=int, default=10)
    p.add_argument("--json", default=None, help="write the rows to this file")
    p.add_argument("--no-safenav", action="store_true")
    args = p.parse_args()
    rows: List[Dict[str, Any]] = []

    from pointnav import PointNavEnv

    rows += bench("pointnav", lambda: PointNavEnv(max_steps=200), lambda e, m: SafeDecWrapper(e, mode=m), args.steps, args.blocks, 5)
    rows += bench(
        "pointnav H=3",
        lambda: PointNavEnv(max_steps=200),
        lambda e, m: SafeDecWrapper(e, mode=m, horizon=3),
        args.steps // 4,
        args.blocks,
        5,
        modes=("hcd",),
    )
    spec = "G (abs(x) < 1.0 and abs(theta) < 0.15)"
    variables = ("x", "x_dot", "theta", "theta_dot")
    rows += bench(
        "CartPole simulate",
        lambda: gym.make("CartPole-v1"),
        lambda e, m: SafeDecWrapper(e, spec=spec, variables=variables, dynamics="simulate", mode=m),
        args.steps,
        args.blocks,
        2,
    )
    if not args.no_safenav:
        try:
            from safedec_env.envs.safenav import SafeNavEnv

            SafeNavEnv(spec="avoid").reset(seed=0)
        except Exception as exc:  # noqa: BLE001 - MuJoCo or the scene is missing
            print(f"SafeNav skipped: {exc}")
        else:
            rows += bench(
                "SafeNav-v0 avoid",
                lambda: SafeNavEnv(spec="avoid"),
                lambda e, m: SafeDecWrapper(e, mode=m),
                max(args.steps // 10, args.blocks),
                args.blocks,
                5,
            )
    print("ratio = wrapped / bare step (separate envs, same actions); own % = the wrapper's own time")
    print("over the time spent inside the wrapped env's step, measured in the same steps (less noisy)")
    print(f"{'env':20} {'mode':8} {'us/step':>10} {'ratio':>7} {'overhead us':>12} {'own %':>7}")
    for r in rows:
        print(
            f"{r['env']:20} {r['mode']:8} {r['us_per_step']:10.1f} {r['ratio']:7.3f} {r['overhead_us']:12.1f} "
            f"{100 * r['own_fraction']:7.2f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "steps": args.steps, "blocks": args.blocks}, f, indent=2)


if __name__ == "__main__":
    main()
