"""Benchmark of SafeNav-v0: step throughput, reset time, primitive cost, episodes per
second, and the oracle's success/violation rates.

    PYTHONPATH=python python benchmarks/bench_safenav.py --episodes 200
    PYTHONPATH=python python benchmarks/bench_safenav.py --episode-speed 10   # speed rows only

Prints a table. Violation rates are the named specs' robustness on the
executed trajectory, computed by the STL core (``_check_spec``).

The speed rows (``--episode-speed``) also run against an older checkout of the
package (``--python-path OLD/python``), so one call of the script per tree, in
turn on the same machine, gives before/after figures. They are CPU time of the
process (one core), so that a shared machine's waiting does not count: a
primitive against the bare MuJoCo steps it runs from the same state (best of
3 each), a reset both on a layout never seen and as ``safedec eval`` meets it
(every seed in 4 specs x 4 modes, a new env per 5 episodes), and episodes per
CPU second of eval's own loop.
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

from safedec_env.nav.envs.oracle import OraclePolicy  # noqa: E402
from safedec_env.nav.envs.safenav import SafeNavEnv  # noqa: E402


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
    """(primitive us, bare physics us, ratio) over every primitive of ``episodes`` oracle
    episodes. The bare run replays, from the same state, the controls the primitive
    applied, one ``mj_step`` call per control tick: the same physics without the
    controller and the contact checks. Interleaved, so that load hits both alike."""
    import mujoco

    real_step = mujoco.mj_step
    env = SafeNavEnv(spec=spec)
    t_prim = t_bare = 0.0
    count = 0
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
            obs, r, term, trunc, info = env.step(a)
            done = term or trunc
    env.close()
    return 1e6 * t_prim / count, 1e6 * t_bare / count, t_prim / t_bare


def reset_costs(seeds=10):
    """(ms per reset on new layouts with cold caches, ms per reset in safedec eval's order):
    eval runs seed i in all 16 cells (4 specs x 4 modes), a new env per chunk of 5 seeds."""
    specs = ("avoid", "ordered", "no_return", "geofence")
    _clear_caches()
    env = SafeNavEnv(spec="avoid")
    t_fresh = 0.0
    for k in range(seeds):
        _clear_caches()
        t0 = _cpu()
        env.reset(seed=5000 + k)
        t_fresh += _cpu() - t0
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
    return 1000 * t_fresh / seeds, 1000 * t_eval / n


def episodes_per_second(episodes=5):
    """Episodes per CPU second in one process (one core): ``safedec eval``'s own loop
    (oracle, 4 specs x 4 modes, ``episodes`` per cell), caches cold at the start."""
    from safedec_env.nav.eval import EvalConfig, run

    _clear_caches()
    config = EvalConfig(episodes=episodes, policy="oracle")
    t0 = _cpu()
    cells, eps = run(config, workers=1, progress=False)
    dt = _cpu() - t0
    return len(eps) / dt, len(eps), sum(e.length for e in eps) / len(eps)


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
    args = ap.parse_args(argv)
    rows = []
    if args.episode_speed:
        import safedec_env

        print(f"package: {os.path.dirname(safedec_env.__file__)}")
        prim, bare, ratio = primitive_cost()
        rows.append(("primitive us / bare physics us (ratio)", f"{prim:.0f} / {bare:.0f} ({ratio:.2f}x)"))
        fresh, in_eval = reset_costs()
        rows.append(("reset CPU ms, new layout, cold caches", f"{fresh:.1f}"))
        rows.append(("reset CPU ms, in safedec eval's order", f"{in_eval:.2f}"))
        eps, n, length = episodes_per_second(args.episode_speed)
        rows.append((f"episodes per CPU second (eval loop, {n} episodes)", f"{eps:.2f} (mean length {length:.1f})"))
        print(f"{'measure':<48} value")
        for k, v in rows:
            print(f"{k:<48} {v}", flush=True)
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
