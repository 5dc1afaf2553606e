"""Monitor.peek benchmark: safedec_env vs rtamt 0.4.10, side by side, in one run.

Measures, per call (median over repetitions, time.perf_counter):

* ours   ``Monitor.peek`` of 6 candidates (ndarray (6, 3)) on the paper's four
         specs (avoid / ordered / no_return / geofence) over 8 regions
         (boxes, circles, polygons), after prefixes of 100, 1000, 10000 states;
* like-for-like on an *avoid* spec over 8 box regions written with plain
  comparisons (rtamt has no regions):
    - ours   ``Monitor.peek`` (6 candidates) on that comparison text;
    - rtamt  online discrete-time monitor, ONE ``update`` (it has no peek;
             ``G`` is not supported online, so the past-time equivalent
             ``historically`` is used: its value after update t equals the
             offline ``G`` of w_0..w_t);
    - rtamt  online "peek" = 6 x (deepcopy of the monitor's operator state + update), what a
             user must do to score 6 candidates without corrupting the state;
    - rtamt  offline recomputation of prefix + candidate for each of the 6
             candidates (what a peer library must do to peek exactly);
  and the ratios ours / rtamt.

Usage:
    python benchmarks/bench_monitor.py [--json out.json] [--quick] [--lengths 100 1000 10000]

The scene, the timing loop and our columns come from ``safedec_env.bench``
(what ``safedec bench`` runs); this script adds the rtamt side. Runs without
rtamt (ours only).
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import sys

import numpy as np

import safedec_env as sd
from safedec_env.bench import N_CANDIDATES, PAPER_ROLES, REGIONS, VARIABLES, candidates, fmt_time, paper_spec, per_call, time_peek, time_push, trajectory

try:
    import rtamt
except Exception as e:  # pragma: no cover
    rtamt = None
    RT_ERROR = repr(e)
else:
    RT_ERROR = None

# Avoid over 8 boxes written with comparisons (for the like-for-like rows).
BOXES = [
    ((0.5, 0.5), (1.2, 1.4)),
    ((2.0, 6.5), (3.0, 7.5)),
    ((4.0, 6.0), (5.0, 7.5)),
    ((6.0, 1.0), (7.5, 2.5)),
    ((3.0, 3.0), (3.8, 4.2)),
    ((8.0, 4.0), (9.2, 5.0)),
    ((1.0, 4.0), (2.0, 5.0)),
    ((6.5, 8.5), (7.2, 9.4)),
]


def _outside_box(b) -> str:
    (x0, y0), (x1, y1) = b
    return f"((x < {x0}) or (x > {x1}) or (y < {y0}) or (y > {y1}))"


AVOID_CMP_BODY = " and ".join(_outside_box(b) for b in BOXES)
AVOID_CMP_OURS = f"G({AVOID_CMP_BODY})"
AVOID_CMP_RTAMT_OFFLINE = f"always({AVOID_CMP_BODY})"
AVOID_CMP_RTAMT_ONLINE = f"historically({AVOID_CMP_BODY})"


# --------------------------------------------------------------------------
# rtamt
# --------------------------------------------------------------------------


def _rtamt_spec(text: str, online: bool):
    """A parsed rtamt discrete-time spec over `VARIABLES`: the online or the offline monitor."""
    spec = rtamt.StlDiscreteTimeSpecification() if online else rtamt.StlDiscreteTimeOfflineSpecification()
    for v in VARIABLES:
        spec.declare_var(v, "float")
    spec.spec = text
    spec.parse()
    return spec


def _row(s):
    return [["x", float(s[0])], ["y", float(s[1])], ["theta", float(s[2])]]


def bench_rtamt_online(traj, length, target_s, rng):
    spec = _rtamt_spec(AVOID_CMP_RTAMT_ONLINE, online=True)
    for t in range(length):
        spec.update(t, _row(traj[t]))
    state = {"t": length}
    extra = traj[length - 1]

    def one_update():
        spec.update(state["t"], _row(extra))
        state["t"] += 1

    update = per_call(one_update, target_s)
    cands = candidates(traj[length - 1], rng)

    interp = spec.online_interpreter

    def peek6():
        # the spec object itself does not deepcopy (it holds modules): snapshot the
        # operators' state, update with each candidate, restore
        saved = interp.online_operator_dict
        counter, prev_time = interp.update_counter, interp.previous_time
        out = []
        for c in cands:
            interp.online_operator_dict = copy.deepcopy(saved)
            out.append(spec.update(state["t"], _row(c)))
        interp.online_operator_dict = saved
        interp.update_counter, interp.previous_time = counter, prev_time
        return out

    peek = per_call(peek6, target_s, min_reps=3)
    return update, peek, spec


def bench_rtamt_offline(traj, length, target_s, rng):
    spec = _rtamt_spec(AVOID_CMP_RTAMT_OFFLINE, online=False)
    cols = {v: [float(a) for a in traj[:length, i]] for i, v in enumerate(VARIABLES)}
    cands = candidates(traj[length - 1], rng)
    times = list(range(length + 1))

    def peek6():
        out = []
        for c in cands:
            ds = {"time": times}
            for i, v in enumerate(VARIABLES):
                ds[v] = cols[v] + [float(c[i])]
            out.append(spec.evaluate(ds)[0][1])
        return out

    return per_call(peek6, target_s, min_reps=3), peek6


# --------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", help="write the results to this JSON file")
    ap.add_argument("--lengths", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--quick", action="store_true", help="shorter timing budgets")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    target_fast = 0.05 if args.quick else 0.3  # seconds per measurement, fast calls
    target_slow = 0.3 if args.quick else 2.0  # rtamt offline at T=10000 is slow
    lengths = sorted(args.lengths)
    traj = trajectory(max(lengths) + 10, args.seed)
    rng = np.random.default_rng(args.seed + 1)

    results = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "safedec_env": getattr(sd, "__version__", None),
        "rtamt": getattr(rtamt, "__version__", "0.4.10") if rtamt else None,
        "rtamt_error": RT_ERROR,
        "candidates": N_CANDIDATES,
        "regions": len(REGIONS),
        "paper_specs": [],
        "avoid_cmp": [],
        "specs_text": {"avoid_cmp_ours": AVOID_CMP_OURS, "avoid_cmp_rtamt_online": AVOID_CMP_RTAMT_ONLINE,
                       "avoid_cmp_rtamt_offline": AVOID_CMP_RTAMT_OFFLINE, **{f"paper_{k}": str(paper_spec(k)) for k in PAPER_ROLES}},
    }

    # ---- ours on the paper's four specs
    print(f"safedec_env Monitor.peek({N_CANDIDATES} candidates), {len(REGIONS)} regions")
    print(f"{'spec':<10} " + " ".join(f"{'T=' + str(n):>12}" for n in lengths) + f" {'T_max/T_min':>12}")
    for name in PAPER_ROLES:
        spec = paper_spec(name)
        row = {"spec": name, "peek_s": {n: time_peek(spec, traj, n, target_fast, rng) for n in lengths}}
        row["push_s_at_max"] = time_push(spec, traj, max(lengths))
        row["growth"] = row["peek_s"][lengths[-1]] / row["peek_s"][lengths[0]]
        results["paper_specs"].append(row)
        print(f"{name:<10} " + " ".join(f"{fmt_time(row['peek_s'][n]):>12}" for n in lengths) + f" {row['growth']:>11.2f}x")
    print("  (budget: peek of 6 candidates < 5 µs through Python; T=10000 within 1.3x of T=100)\n")

    # ---- like for like: avoid over 8 boxes written with comparisons
    our_cmp = sd.Spec(AVOID_CMP_OURS, variables=VARIABLES)
    print("avoid over 8 boxes as comparisons (same formula on both sides)")
    hdr = (f"{'T':>6} {'ours peek(6)':>14} {'rtamt update':>14} {'rtamt 6x(copy+upd)':>20} "
           f"{'rtamt offline 6x':>18} {'ours/upd':>10} {'ours/online6':>13} {'ours/offline6':>14}")
    print(hdr)
    for n in lengths:
        row = {"T": n}
        upd = peek_on = off = None
        check = None
        ours = time_peek(our_cmp, traj, n, target_fast, rng)
        if rtamt is not None:
            upd, peek_on, _ = bench_rtamt_online(traj, n, target_fast, rng)
            off, off_fn = bench_rtamt_offline(traj, n, target_slow if n >= 10000 else target_fast, rng)
            # The two sides must compute the same numbers.
            c = candidates(traj[n - 1], np.random.default_rng(7))
            m = our_cmp.monitor()
            for s in traj[:n]:
                m.push(s)
            ours_vals = np.asarray(m.peek(c), dtype=float)
            spec = _rtamt_spec(AVOID_CMP_RTAMT_OFFLINE, online=False)
            ref = []
            for cc in c:
                ds = {"time": list(range(n + 1))}
                for i, v in enumerate(VARIABLES):
                    ds[v] = [float(a) for a in traj[:n, i]] + [float(cc[i])]
                ref.append(spec.evaluate(ds)[0][1])
            check = float(np.max(np.abs(ours_vals - np.asarray(ref))))
        row.update(ours_peek_s=ours, rtamt_update_s=upd, rtamt_online_peek6_s=peek_on,
                   rtamt_offline_peek6_s=off, max_abs_diff_vs_rtamt=check)
        ratio = lambda a, b: (a / b) if (a is not None and b) else None  # noqa: E731
        row["ratio_ours_over_update"] = ratio(ours, upd)
        row["ratio_ours_over_online_peek6"] = ratio(ours, peek_on)
        row["ratio_ours_over_offline_peek6"] = ratio(ours, off)
        results["avoid_cmp"].append(row)
        r = lambda v: "n/a" if v is None else f"{v:.2e}"  # noqa: E731
        print(f"{n:>6} {fmt_time(ours):>14} {fmt_time(upd):>14} {fmt_time(peek_on):>20} {fmt_time(off):>18} "
              f"{r(row['ratio_ours_over_update']):>10} {r(row['ratio_ours_over_online_peek6']):>13} "
              f"{r(row['ratio_ours_over_offline_peek6']):>14}"
              + ("" if check is None else f"   max|ours-rtamt| = {check:.1e}"))
    print("  rtamt online has no G and no peek: 'update' = historically(...) one step; "
          "'6x(copy+upd)' = deepcopy + update per candidate; 'offline 6x' = evaluate(prefix + c) per candidate")

    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2, default=str)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
