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

The timing loop is ``safedec_env.bench.wrapper_overhead`` (``safedec bench``
runs its SafeNav row); this script adds the other envs.

Run: ``python benchmarks/bench_wrapper.py [--steps 2000] [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Dict, List

import gymnasium as gym

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

from safedec_env.bench import wrapper_overhead as bench  # noqa: E402
from safedec_env.wrapper import SafeDecWrapper  # noqa: E402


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
