"""Benchmark of SafeNav-v0: step throughput, reset time, primitive cost, episodes per
second, and the oracle's success/violation rates.

    PYTHONPATH=python python benchmarks/bench_safenav.py --episodes 200
    PYTHONPATH=python python benchmarks/bench_safenav.py --episode-speed 10   # speed rows only
    python benchmarks/bench_safenav.py --compare /work/venvs/base/bin/python /work/wt-base/python --episode-speed 3

Prints a table. Violation rates are the named specs' robustness on the
executed trajectory, computed by the STL core (``_check_spec``).

The speed rows (``--episode-speed``) are CPU time of the process (one core),
so that a shared machine's waiting does not count: a primitive against the
bare MuJoCo steps it runs from the same state (best of 3 each), a reset on a
layout never seen (cold caches), on a layout seen before (``layout_seed``
pinned: a new start, target and regions in a cached home) and as ``safedec
eval`` meets it (every seed in 4 specs x 4 modes, a new env per 5 episodes),
each also in units of one env step, and episodes per CPU second of eval's own
loop (oracle, the paper's 16 cells). ``--compare PYTHON TREE`` measures an
older checkout (its interpreter and its ``python/`` folder) and this one, in
alternating child processes of one run, and prints both with their ratio.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

if "--python-path" in sys.argv:
    sys.path.insert(0, sys.argv[sys.argv.index("--python-path") + 1])
else:
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))

try:
    from safedec_env.nav.envs.oracle import OraclePolicy  # noqa: E402
    from safedec_env.nav.envs.safenav import SafeNavEnv  # noqa: E402
except ImportError:  # a checkout from before the study moved to safedec_env.nav
    from safedec_env.envs.oracle import OraclePolicy  # noqa: E402
    from safedec_env.envs.safenav import SafeNavEnv  # noqa: E402


def _check_spec(family, regions, roles, traj):
    """Satisfaction of the named spec on the executed trajectory, by the STL core."""
    import safedec_env as sd

    return sd.named_spec(family, regions, **roles).robustness(np.asarray(traj, dtype=float)) >= 0


def run_oracle(family, episodes, temperature=None, base_seed=0, **env_kwargs):
    env = SafeNavEnv(spec=family, **env_kwargs)
    kw = {} if temperature is None else {"temperature": temperature}
    succ, viol, lengths, coll = 0, 0, [], 0
    for ep in range(episodes):
        obs, info = env.reset(seed=base_seed + ep)
        pol = OraclePolicy(env, seed=10_000 + base_seed + ep, **kw)
        done = False
        steps = 0
        while not done:
            obs, r, term, trunc, info = env.step(pol.act(obs))
            coll += info["collision"]
            steps += 1
            done = term or trunc
        succ += info["success"]
        lengths.append(steps)
        if family is not None and not _check_spec(family, env.regions, env.spec_roles, env.trajectory):
            viol += 1
    env.close()
    return succ / episodes, viol / episodes, float(np.mean(lengths)), coll / max(1, sum(lengths))


def throughput(n_steps=400, render=False):
    env = SafeNavEnv(render_mode="rgb_array" if render else None)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(int(rng.integers(4)))
        if render:
            env.render()
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return n_steps / dt


def model_gap(n_steps=300):
    """Per-step gap between the simulated base and the ideal unicycle of ``action_table``
    (random primitives, collision-free steps only): mean / p95 / max, metres and degrees."""
    from safedec_env._core import wrap_angle

    env = SafeNavEnv()
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    dpos, dang = [], []
    for _ in range(n_steps):
        a = int(rng.integers(4))
        x, y, th = env.safedec_state()
        obs, r, term, trunc, info = env.step(a)
        p = env.action_table[a]
        px = x + p["forward"] * math.cos(th) - p["lateral"] * math.sin(th)
        py = y + p["forward"] * math.sin(th) + p["lateral"] * math.cos(th)
        pth = wrap_angle(th + p["turn"])
        nx, ny, nth = env.safedec_state()
        if not info["collision"]:
            dpos.append(math.hypot(nx - px, ny - py))
            dang.append(abs(math.degrees(wrap_angle(nth - pth))))
        if term or trunc:
            env.reset()
    env.close()
    f = lambda v: f"{np.mean(v):.4f} / {np.percentile(v, 95):.4f} / {np.max(v):.4f}"  # noqa: E731
    return f(dpos), f(dang)


def lookahead_costs(n=200):
    """Milliseconds per safedec_snapshot(), per safedec_restore() (same episode) and per
    OraclePolicy.logits() call, averaged over ``n`` calls along an oracle episode."""
    env = SafeNavEnv(spec="avoid")
    obs, _ = env.reset(seed=0)
    pol = OraclePolicy(env, seed=0)
    t_snap = t_rest = t_log = 0.0
    for _ in range(n):
        t0 = time.perf_counter()
        snap = env.safedec_snapshot()
        t1 = time.perf_counter()
        env.safedec_restore(snap)
        t2 = time.perf_counter()
        pol.logits(obs)
        t3 = time.perf_counter()
        t_snap, t_rest, t_log = t_snap + t1 - t0, t_rest + t2 - t1, t_log + t3 - t2
        obs, r, term, trunc, info = env.step(pol.act(obs))
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return 1000 * t_snap / n, 1000 * t_rest / n, 1000 * t_log / n


def reset_time(n=40, spec=None):
    env = SafeNavEnv(spec=spec)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for k in range(n):
        env.reset(seed=1000 + k)
    dt = time.perf_counter() - t0
    return dt / n * 1000.0


def _cpu() -> float:
    # CPU seconds of this process: on a shared machine, time spent waiting for a
    # core is not the code's cost (one process = one core)
    return time.process_time()


def _clear_caches():
    try:
        from safedec_env.nav.envs.scene_cache import clear_caches
    except ImportError:  # an older checkout: its caches live in each env
        return
    clear_caches()


def _run_primitive(env, a):
    # older checkouts take the table row, newer ones the action index
    if hasattr(env, "_scene"):
        return env._run_primitive(a)
    return env._run_primitive(env.action_table[a])


def primitive_cost(episodes=4, spec="avoid"):
    """(primitive us, bare physics us, ratio, env step ms) over every primitive of ``episodes`` oracle
    episodes. The bare run replays, from the same state, the controls the primitive
    applied, one ``mj_step`` call per control tick: the same physics without the
    controller and the contact checks. Interleaved, so that load hits both alike."""
    import mujoco

    real_step = mujoco.mj_step
    env = SafeNavEnv(spec=spec)
    t_prim = t_bare = t_step = 0.0
    count = steps = 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        pol = OraclePolicy(env, seed=ep)
        done = False
        while not done:
            a = pol.act(obs)
            if a != 4:
                snap = env.safedec_snapshot()
                ticks = []

                def recording(m, d, nstep=1):
                    ticks.append((d.ctrl.copy(), nstep))
                    real_step(m, d, nstep)

                mujoco.mj_step = recording
                try:
                    _run_primitive(env, a)
                finally:
                    mujoco.mj_step = real_step
                # one call per tick with that tick's controls (a tick's steps share them)
                plan, k = [], 0
                while k < len(ticks):
                    ctrl, n = ticks[k][0], 0
                    while k < len(ticks) and np.array_equal(ticks[k][0], ctrl):
                        n += ticks[k][1]
                        k += 1
                    plan.append((ctrl, n))
                m, d = env.model, env.data
                # best of 3 each: the machine may be shared, and preemption only adds time
                bare, prim = math.inf, math.inf
                for _ in range(3):
                    env.safedec_restore(snap)
                    t0 = _cpu()
                    for ctrl, n in plan:
                        d.ctrl[:] = ctrl
                        real_step(m, d, n)
                    t1 = _cpu()
                    env.safedec_restore(snap)
                    t2 = _cpu()
                    _run_primitive(env, a)
                    t3 = _cpu()
                    bare, prim = min(bare, t1 - t0), min(prim, t3 - t2)
                t_bare, t_prim = t_bare + bare, t_prim + prim
                count += 1
                env.safedec_restore(snap)
            t0 = _cpu()
            obs, r, term, trunc, info = env.step(a)
            t_step += _cpu() - t0
            steps += 1
            done = term or trunc
    env.close()
    return 1e6 * t_prim / count, 1e6 * t_bare / count, t_prim / t_bare, 1000 * t_step / steps


def reset_costs(seeds=10):
    """(ms per reset on new layouts with cold caches, ms per reset on a layout seen before,
    ms per reset in safedec eval's order): a seen layout is ``layout_seed`` pinned to a
    home already built (a new start, target and regions); eval runs seed i in all 16 cells
    (4 specs x 4 modes), a new env per chunk of 5 seeds."""
    specs = ("avoid", "ordered", "no_return", "geofence")
    _clear_caches()
    env = SafeNavEnv(spec="avoid")
    t_fresh = 0.0
    for k in range(seeds):
        _clear_caches()
        t0 = _cpu()
        env.reset(seed=5000 + k)
        t_fresh += _cpu() - t0
    layout = int(env.layout_seed)
    t_seen = 0.0
    for k in range(seeds):
        t0 = _cpu()
        env.reset(seed=6000 + k, options={"layout_seed": layout})
        t_seen += _cpu() - t0
    env.close()
    _clear_caches()
    t_eval, n = 0.0, 0
    for spec in specs:
        for _mode in range(4):
            for start in range(0, seeds, 5):
                env = SafeNavEnv(spec=spec)
                for seed in range(start, min(start + 5, seeds)):
                    t0 = _cpu()
                    env.reset(seed=seed)
                    t_eval += _cpu() - t0
                    n += 1
                env.close()
    return 1000 * t_fresh / seeds, 1000 * t_seen / seeds, 1000 * t_eval / n


def episodes_per_second(episodes=5):
    """Episodes per CPU second in one process (one core): ``safedec eval``'s own loop
    (oracle, 4 specs x 4 modes, ``episodes`` per cell), caches cold at the start."""
    try:
        from safedec_env.nav.eval import EvalConfig, run
    except ImportError:  # before the study moved to safedec_env.nav
        from safedec_env.eval import EvalConfig, run

    _clear_caches()
    config = EvalConfig(episodes=episodes, policy="oracle", modes=("unconstrained", "filter", "hcd", "rcd"))
    t0 = _cpu()
    cells, eps = run(config, workers=1, progress=False)
    dt = _cpu() - t0
    return len(eps) / dt, len(eps), sum(e.length for e in eps) / len(eps)


def speed_rows(episodes):
    """The speed measures of the package this process imports, as a dict of numbers."""
    import safedec_env

    prim, bare, ratio, step = primitive_cost()
    fresh, seen, in_eval = reset_costs(30)
    eps, n, length = episodes_per_second(episodes)
    return {
        "package": os.path.dirname(safedec_env.__file__), "primitive_us": prim, "bare_us": bare,
        "primitive_over_bare": ratio, "step_ms": step, "reset_fresh_ms": fresh, "reset_seen_ms": seen,
        "reset_eval_ms": in_eval, "episodes_per_cpu_s": eps, "episodes": n, "mean_length": length,
    }


def _speed_table(r):
    step = r["step_ms"]
    return [
        ("primitive us / bare physics us (ratio)", f"{r['primitive_us']:.0f} / {r['bare_us']:.0f} ({r['primitive_over_bare']:.2f}x)"),
        ("env step CPU ms (oracle episodes)", f"{step:.2f}"),
        ("reset CPU ms, new layout, cold caches (in steps)", f"{r['reset_fresh_ms']:.1f} ({r['reset_fresh_ms'] / step:.1f})"),
        ("reset CPU ms, layout seen before (in steps)", f"{r['reset_seen_ms']:.1f} ({r['reset_seen_ms'] / step:.1f})"),
        ("reset CPU ms, in safedec eval's order (in steps)", f"{r['reset_eval_ms']:.2f} ({r['reset_eval_ms'] / step:.2f})"),
        (f"episodes per CPU second (eval loop, {r['episodes']} episodes)", f"{r['episodes_per_cpu_s']:.2f} (mean length {r['mean_length']:.1f})"),
    ]


def compare(old, episodes, rounds=2):
    """Runs the speed rows of the old tree and of this one in alternating child processes
    (``rounds`` each, best kept: load only ever adds time) and prints both with after/before."""
    import json
    import subprocess

    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python")
    trees = {"before": (old[0], old[1]), "after": (sys.executable, here)}
    best = {}
    for _ in range(rounds):
        for name, (python, tree) in trees.items():
            out = subprocess.run(
                [python, os.path.abspath(__file__), "--python-path", tree, "--episode-speed", str(episodes), "--json"],
                check=True, capture_output=True, text=True,
            ).stdout.strip().splitlines()[-1]
            rows = json.loads(out)
            keep = best.setdefault(name, rows)
            for k, v in rows.items():
                if isinstance(v, float):
                    bigger_is_better = k == "episodes_per_cpu_s"
                    keep[k] = max(keep[k], v) if bigger_is_better else min(keep[k], v)
    print(f"load average at the end: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    for name in trees:
        print(f"{name}: {best[name]['package']}")
    before, after = (dict(_speed_table(best[n])) for n in trees)
    print(f"{'measure':<52} {'before':>26} {'after':>26} {'after/before':>12}")
    for (k, v), (_, w) in zip(before.items(), after.items()):
        print(f"{k:<52} {v:>26} {w:>26}")
    for k in ("primitive_over_bare", "step_ms", "reset_fresh_ms", "reset_seen_ms", "reset_eval_ms", "episodes_per_cpu_s"):
        print(f"{k:<52} {best['before'][k]:>26.3f} {best['after'][k]:>26.3f} {best['after'][k] / best['before'][k]:>12.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--families", default="none,avoid,ordered,no_return,geofence")
    ap.add_argument("--temperature", type=float, default=None)
    ap.add_argument("--no-render", action="store_true", help="skip the rendering throughput")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--episode-speed", type=int, default=0, metavar="N",
                    help="only the speed rows: primitive cost, reset costs, episodes/s over N episodes per cell")
    ap.add_argument("--python-path", default=None, help="the package tree to measure (default: this checkout's)")
    ap.add_argument("--compare", nargs=2, metavar=("PYTHON", "TREE"), default=None,
                    help="the speed rows of an older checkout (its interpreter, its python/ folder) and this one, in one run")
    ap.add_argument("--json", action="store_true", help="with --episode-speed: print the speed rows as one JSON line")
    args = ap.parse_args(argv)
    rows = []
    if args.compare:
        compare(args.compare, args.episode_speed or 3)
        return
    if args.episode_speed and args.json:
        import json

        print(json.dumps(speed_rows(args.episode_speed)))
        return
    if args.episode_speed:
        speed = speed_rows(args.episode_speed)
        print(f"package: {speed.pop('package')}")
        print(f"{'measure':<52} value")
        for k, v in _speed_table(speed):
            print(f"{k:<52} {v}", flush=True)
        return
    if not args.skip_speed:
        rows.append(("env steps/s (raw, random actions)", f"{throughput():.0f}"))
        if not args.no_render:
            try:
                rows.append(("env steps/s (render rgb_array each step)", f"{throughput(100, render=True):.0f}"))
            except Exception as exc:  # no GL available
                rows.append(("env steps/s (render rgb_array each step)", f"n/a ({type(exc).__name__})"))
        rows.append(("reset time ms (new layout, spec=None)", f"{reset_time():.1f}"))
        rows.append(("reset time ms (new layout, spec=avoid)", f"{reset_time(spec='avoid'):.1f}"))
        ts, tr, tl = lookahead_costs()
        rows.append(("safedec_snapshot() ms", f"{ts:.3f}"))
        rows.append(("safedec_restore() ms (same episode)", f"{tr:.3f}"))
        rows.append(("OraclePolicy.logits() ms", f"{tl:.3f}"))
        gp, ga = model_gap()
        rows.append(("unicycle gap per step, m (mean/p95/max)", gp))
        rows.append(("unicycle gap per step, deg (mean/p95/max)", ga))
    print(f"{'measure':<48} value")
    for k, v in rows:
        print(f"{k:<48} {v}")
    if args.episodes <= 0:
        return
    print()
    print(f"oracle over {args.episodes} seeded episodes per family (seeds 0..{args.episodes - 1})")
    print(f"{'spec':<10} {'success %':>10} {'violation %':>12} {'mean steps':>11} {'collision/step':>15} {'time s':>8}")
    for fam in args.families.split(","):
        family = None if fam == "none" else fam
        t0 = time.perf_counter()
        s, v, L, c = run_oracle(family, args.episodes, args.temperature)
        vs = "-" if family is None else f"{100 * v:.1f}"
        print(f"{fam:<10} {100 * s:>10.1f} {vs:>12} {L:>11.1f} {c:>15.3f} {time.perf_counter() - t0:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
