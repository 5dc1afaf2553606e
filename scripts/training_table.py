"""Issue 22's table (the paper's Table 2 and Table 1 together): cost per episode, satisfaction and success with
Wilson 95 % intervals per (policy, mode, spec), and success by the detour the spec forces.

One command runs the evaluation and writes the table (``safedec eval`` underneath; its ``results.json``, the
table as text and its numbers as JSON go to ``--out``)::

    python scripts/training_table.py --policy ppo ppo-spec ppo-lag --modes unconstrained hcd hcd_novel rcd \\
        --episodes 200 --seed 0 --out runs/table_seed0

``--results a.json b.json`` tabulates runs already made instead (the same scene settings), e.g. to add a
policy's cells to another's. The cost of an episode is the sum of its ``info["cost"]``: with the shield's
``cost="onset"`` that is 1 at the first step the prefix robustness turns negative, and the prefix robustness
of these four specs never recovers (every one is an always, or an until whose right side ends it), so an
episode costs 1 exactly when it ends unsatisfied and the mean cost per episode is 1 - satisfaction.

The detour classes are ``scripts/detour_analysis.py``'s (the ratio of the region-aware route's cost from the
start to the region-blind one's; ``no_return`` has none: its forbidden area exists only once the base has
left R0); "no detour" is the first bin (ratio < 1.02), "detour" every other (1.02 and up, and "via R1").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

sys.path.insert(0, str(Path(__file__).resolve().parent))

from detour_analysis import SPECS as DETOUR_SPECS  # noqa: E402
from detour_analysis import bin_of, detour_ratios  # noqa: E402

from safedec_env.nav.eval import wilson_interval  # noqa: E402

NO_DETOUR = bin_of(1.0)


def pct(k: int, n: int) -> str:
    if not n:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:5.1f} [{100 * lo:.0f},{100 * hi:.0f}]"


def cell_table(episodes: Sequence[dict]) -> Tuple[str, List[dict]]:
    cells: Dict[Tuple[str, str, str], List[dict]] = defaultdict(list)
    for e in episodes:
        cells[(e["policy"], e["mode"], e["spec"])].append(e)
    lines = [f"{'policy':<10} {'mode':<14} {'spec':<10} {'n':>4}  {'cost/ep':>7}  {'St % [95% CI]':<18} {'SR % [95% CI]':<18}"]
    rows = []
    for (policy, mode, spec), eps in cells.items():
        n = len(eps)
        sat = sum(bool(e["satisfied"]) for e in eps)
        suc = sum(bool(e["success"]) for e in eps)
        rows.append({"policy": policy, "mode": mode, "spec": spec, "episodes": n, "cost": (n - sat) / n,
                     "satisfied": sat, "success": suc})
        lines.append(f"{policy:<10} {mode:<14} {spec:<10} {n:>4}  {(n - sat) / n:7.3f}  {pct(sat, n):<18} {pct(suc, n):<18}")
    return "\n".join(lines), rows


def detour_table(config: dict, episodes: Sequence[dict]) -> Tuple[str, dict]:
    env_kwargs = dict(config.get("env_kwargs") or {})
    if config.get("motion_noise") is not None:
        env_kwargs["motion_noise"] = tuple(config["motion_noise"])
    seeds = {s: sorted({e["seed"] for e in episodes if e["spec"] == s}) for s in DETOUR_SPECS}
    ratios = {s: detour_ratios(env_kwargs, s, v) for s, v in seeds.items() if v}
    by: Dict[Tuple[str, str], Dict[str, List[dict]]] = defaultdict(lambda: defaultdict(list))
    for e in episodes:
        if e["spec"] in ratios:
            by[(e["policy"], e["mode"])][bin_of(ratios[e["spec"]][e["seed"]])].append(e)
    bins = sorted({b for v in by.values() for b in v}, key=lambda b: (b == "via R1", b == "no route", b))
    head = f"{'policy / mode':<26}" + "".join(f"{b:>20}" for b in bins) + f"{'no detour':>20}{'detour':>20}{'loss':>7}"
    lines = ["success % [95% CI] (satisfaction % below where < 100) by detour class, specs " + ", ".join(ratios), head]
    numbers = {}
    for (policy, mode), cl in sorted(by.items()):
        row, sat_row = [], []
        for b in bins:
            v = cl.get(b, [])
            row.append(f"{pct(sum(e['success'] for e in v), len(v)) + f' /{len(v)}':>20}")
            s = sum(e["satisfied"] for e in v)
            sat_row.append(f"{(f'St {100 * s / len(v):.1f}' if v and s < len(v) else ''):>20}")
        near = cl.get(NO_DETOUR, [])
        far = [e for b, v in cl.items() if b != NO_DETOUR for e in v]
        sn, sf = sum(e["success"] for e in near), sum(e["success"] for e in far)
        loss = 100 * (sn / len(near) - sf / len(far)) if near and far else float("nan")
        lines.append(f"{policy + ' / ' + mode:<26}" + "".join(row) + f"{pct(sn, len(near)):>20}{pct(sf, len(far)):>20}{loss:7.1f}")
        if any(x.strip() for x in sat_row):
            lines.append(f"{'':<26}" + "".join(sat_row))
        numbers[f"{policy}/{mode}"] = {"bins": {b: [sum(e["success"] for e in v), sum(e["satisfied"] for e in v), len(v)]
                                                for b, v in cl.items()},
                                       "no_detour": [sn, len(near)], "detour": [sf, len(far)], "loss_points": loss}
    return "\n".join(lines), numbers


def main(argv: Sequence[str] = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--results", nargs="+", help="tabulate these results.json instead of running safedec eval")
    p.add_argument("--policy", nargs="+", default=["ppo", "ppo-spec", "ppo-lag"])
    p.add_argument("--modes", nargs="+", default=["unconstrained", "hcd", "hcd_novel", "rcd"])
    p.add_argument("--specs", nargs="+", default=None)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--margin", default="auto")
    p.add_argument("--keep-moving", action="store_true", help="safedec eval --keep-moving (the fault rule's keep_moving)")
    p.add_argument("--settled", action="store_true", help="safedec eval --settled (the fault rule's settled_margins)")
    p.add_argument("--swept", action="store_true", help="safedec eval --swept (the fault rule's swept sets)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default="runs/table")
    args = p.parse_args(argv)
    out = Path(args.out)
    paths = args.results
    if not paths:
        from safedec_env.nav.cli import main as safedec

        cmd = ["--policy", *args.policy, "--modes", *args.modes, "--episodes", str(args.episodes), "--seed",
               str(args.seed), "--margin", args.margin, "--workers", str(args.workers), "--no-figures", "--quiet",
               "--resume", "--out", str(out)] + (["--specs", *args.specs] if args.specs else []) + \
              (["--keep-moving"] if args.keep_moving else []) + (["--settled"] if args.settled else []) + (["--swept"] if args.swept else [])
        rc = safedec(cmd)
        if rc:
            raise SystemExit(rc)
        paths = [str(out / "results.json")]
    runs = [json.loads(Path(path).read_text()) for path in paths]
    episodes = [e for r in runs for e in r["episodes"]]
    text, rows = cell_table(episodes)
    detour, numbers = detour_table(runs[0]["config"], episodes)
    seeds = sorted({e["seed"] for e in episodes})
    report = (f"# python scripts/training_table.py {' '.join(argv if argv is not None else sys.argv[1:])}\n"
              f"# seeds {seeds[0]}..{seeds[-1]}; cost/ep = mean episode cost = 1 - satisfaction (module docstring)\n\n"
              f"{text}\n\n{detour}\n")
    out.mkdir(parents=True, exist_ok=True)
    (out / "training_table.txt").write_text(report)
    (out / "training_table.json").write_text(json.dumps({"cells": rows, "detour": numbers}, indent=1))
    print(report)


if __name__ == "__main__":
    main()
