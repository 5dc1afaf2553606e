"""SafeDecWrapper overhead per step, in each mode, against the bare env in the same run.

Envs: CartPole-v1 with a callable dynamics model (a cheap vectorised
function: the wrapper's own machinery dominates), CartPole-v1 with exact
lookahead by simulation (each action simulated once), and ``SafeNav-v0``
(the budget: the wrapper adds under 10 % to a SafeNav step). Bare and wrapped
envs are stepped in alternating blocks with the same seeded random actions;
only ``step`` is timed (resets are not); each number is the median over
blocks, in CPU time of the benchmarking thread (``time.thread_time``), so
other processes on a busy machine do not inflate the numbers.
``overhead_us`` is the wrapped step minus the bare step (the wrapper's own
cost, plus the user's dynamics function for the callable rows: ``of it
model`` is that function's own time, measured apart).

``--compare DIR`` runs the same measurements with the package found in
``DIR/python`` too (e.g. a worktree of an older commit with its core built):
both versions in subprocesses, alternating for ``--rounds`` rounds, and the
medians over rounds are reported, so before and after share one run and the
same machine load.

Run: ``python benchmarks/bench_wrapper.py [--steps 4000] [--compare /path/to/old/checkout --rounds 3] [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from typing import Any, Dict, List

import gymnasium as gym
import numpy as np

CARTPOLE_SPEC = "G (abs(x) < 1.0 and abs(theta) < 0.15)"
CARTPOLE_VARS = ("x", "x_dot", "theta", "theta_dot")
PUSH = (np.array([0.0, -0.004, 0.0, 0.006]), np.array([0.0, 0.004, 0.0, -0.006]))


def cartpole_model(state: np.ndarray, action: int) -> np.ndarray:
    """A cheap stand-in for CartPole's dynamics (one numpy add per action), so the wrapper's own cost shows."""
    return state + PUSH[action]


class _Timed(gym.Wrapper):
    """The same thin layer on the bare and on every wrapped env, so it cancels in the difference."""


def _time_block(env: gym.Env, actions: np.ndarray, clock: Any) -> float:
    # not safedec_env.bench's: --compare runs this file against older versions of the package
    total = 0.0
    for a in actions:
        t = clock()
        _, _, terminated, truncated, _ = env.step(int(a))
        total += clock() - t
        if terminated or truncated:
            env.reset()
    return total / len(actions)


def overhead_rows(name: str, make_bare: Any, wrap: Any, steps: int, blocks: int, n_actions: int, modes: List[str]) -> List[Dict[str, Any]]:
    """Bare and wrapped envs stepped in alternating blocks with the same seeded random
    actions, in CPU time of this thread; per mode the median over blocks."""
    import time

    clock = time.thread_time  # CPU time: the other processes of a busy machine do not count
    rng = np.random.default_rng(0)
    envs = {"bare": _Timed(make_bare()), **{m: wrap(_Timed(make_bare()), m) for m in modes}}
    for i, env in enumerate(envs.values()):
        env.reset(seed=i)
        _time_block(env, rng.integers(0, n_actions, size=100), clock)  # warm-up
    per_block = max(steps // blocks, 1)
    times: Dict[str, List[float]] = {m: [] for m in envs}
    for _ in range(blocks):
        actions = rng.integers(0, n_actions, size=per_block)
        for m, env in envs.items():
            times[m].append(_time_block(env, actions, clock))
    base = float(np.median(times["bare"]))
    rows = []
    for m in envs:
        t = float(np.median(times[m]))
        rows.append({"env": name, "mode": m, "us_per_step": 1e6 * t, "overhead_us": 1e6 * (t - base)})
    return rows


def model_us(state: np.ndarray, n: int = 20000) -> float:
    """CPU time of the benchmark's own dynamics function for both actions (the user's share)."""
    import time

    t = time.thread_time()
    for _ in range(n):
        cartpole_model(state.copy(), 0)
        cartpole_model(state.copy(), 1)
    return 1e6 * (time.thread_time() - t) / n


def measure(steps: int, blocks: int, safenav: bool) -> List[Dict[str, Any]]:
    from safedec_env.wrapper import MODES, SafeDecWrapper

    # the modes of the installed version ("monitor" was the unconstrained one before the Shield)
    modes = [m for m in ("unconstrained", "monitor") if m in MODES][:1] + ["filter", "hcd", "rcd"]
    cart = lambda: gym.make("CartPole-v1")  # noqa: E731
    rows = overhead_rows(
        "CartPole callable", cart,
        lambda e, m: SafeDecWrapper(e, spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics=cartpole_model, state_fn="obs", mode=m),
        steps, blocks, 2, modes,
    )
    user = model_us(np.zeros(4))
    for r in rows:
        r["model_us"] = user if r["mode"] != "bare" else 0.0
    rows += overhead_rows(
        "CartPole simulate", cart,
        lambda e, m: SafeDecWrapper(e, spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics="simulate", mode=m),
        steps, blocks, 2, modes,
    )
    if safenav:
        from safedec_env.nav.envs.safenav import SafeNavEnv

        rows += overhead_rows("SafeNav avoid", lambda: SafeNavEnv(spec="avoid"), lambda e, m: SafeDecWrapper(e, mode=m),
                              max(steps // 10, blocks), blocks, 5, modes)
    for r in rows:
        r["mode"] = "unconstrained" if r["mode"] == "monitor" else r["mode"]
        r.setdefault("model_us", 0.0)
    return rows


def run_in(python_root: str, args: argparse.Namespace) -> List[Dict[str, Any]]:
    """The measurements with the package under ``python_root``, in a fresh process."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(python_root))
    cmd = [sys.executable, os.path.abspath(__file__), "--steps", str(args.steps), "--blocks", str(args.blocks), "--emit-json"]
    if args.no_safenav:
        cmd.append("--no-safenav")
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def median_rows(runs: List[List[Dict[str, Any]]]) -> List[Dict[str, Any]]:
    """Per (env, mode), the median of every number over the runs."""
    out = []
    for i, first in enumerate(runs[0]):
        row = dict(first)
        for k, v in first.items():
            if isinstance(v, float):
                row[k] = float(np.median([run[i][k] for run in runs]))
        out.append(row)
    return out


def table(rows: List[Dict[str, Any]], before: List[Dict[str, Any]] | None) -> str:
    old = {(r["env"], r["mode"]): r for r in before or []}
    head = f"{'env':<20} {'mode':<14} {'us/step':>9} {'overhead us':>12} {'of it model':>12}"
    if before:
        head += f" {'before us':>10} {'after/before':>13}"
    lines = [head]
    for r in rows:
        line = f"{r['env']:<20} {r['mode']:<14} {r['us_per_step']:9.2f} {r['overhead_us']:12.2f} {r['model_us']:12.2f}"
        o = old.get((r["env"], r["mode"]))
        if o is not None and r["mode"] != "bare":
            line += f" {o['overhead_us']:10.2f} {r['overhead_us'] / o['overhead_us']:13.2f}"
        lines.append(line)
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4000, help="timed steps per env and mode (SafeNav: a tenth)")
    p.add_argument("--blocks", type=int, default=10)
    p.add_argument("--json", default=None, help="write the rows to this file")
    p.add_argument("--no-safenav", action="store_true")
    p.add_argument("--compare", default=None, help="a checkout whose python/ holds the version to compare against")
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds with --compare")
    p.add_argument("--emit-json", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.emit_json or not args.compare:
        rows = measure(args.steps, args.blocks, not args.no_safenav)
        if args.emit_json:
            print(json.dumps(rows))
            return
        before = None
    else:
        here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python")
        runs: Dict[str, List[List[Dict[str, Any]]]] = {"after": [], "before": []}
        for _ in range(args.rounds):
            for name, root in (("after", here), ("before", os.path.join(os.path.abspath(args.compare), "python"))):
                runs[name].append(run_in(root, args))
        rows, before = median_rows(runs["after"]), median_rows(runs["before"])
    print(table(rows, before))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"after": rows, "before": before}, f, indent=1)


if __name__ == "__main__":
    main()
