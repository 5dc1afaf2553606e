"""Benchmark of SafeNav-v0: step throughput, reset time, and the oracle's success/violation rates.

    PYTHONPATH=python python benchmarks/bench_safenav.py --episodes 200

Prints a table. Violation rates are the named specs' robustness on the
executed trajectory, computed by the STL core (``_check_spec``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))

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
    from safedec_env.envs.safenav import wrap_angle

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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--families", default="none,avoid,ordered,no_return,geofence")
    ap.add_argument("--temperature", type=float, default=None)
    ap.add_argument("--no-render", action="store_true", help="skip the rendering throughput")
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args(argv)
    rows = []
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
