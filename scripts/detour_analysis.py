"""How much of a decoder's lost success is in episodes whose safe route is a long detour.

A decoder without a map (``hcd_novel``) sees the regions only through the
robustness of each action's next state, so when the spec's forbidden area
blocks the policy's shortest route it must find the way around by local
search. This script measures, per seeded episode of a ``safedec eval`` run,
how long that way around is: the ratio of the region-aware route's cost from
the start (the cost-to-go of
:class:`~safedec_env.nav.envs.aware_oracle.AwareOraclePolicy`, the reference
planner behind the ceiling: metres weighted by the home's cell cost, which
keeps off walls) to the region-blind one's (SafeNav's own planning field, the
oracle's), and tabulates each (policy, mode) cell's success by that ratio.

- ``avoid`` and ``geofence``: the forbidden area is fixed;
- ``ordered``: R2 (the hazard) while R1 has not been reached; where no route
  avoids R2 the planner must first reach R1 ("via R1" in the table: the
  route then passes through R1, its length is not compared);
- ``no_return`` is left out: its forbidden area (R0, the start region) only
  exists once the base has left it, so the start's route says nothing.

Usage (the run must hold the specs and the seeds; ``--policy aware-oracle``
gives the ceiling of each bin)::

    safedec eval --episodes 200 --policy oracle ppo --modes unconstrained hcd_novel \\
        --specs avoid ordered geofence --margin auto --workers 2 --out runs/detour
    safedec eval --episodes 200 --policy aware-oracle --modes unconstrained \\
        --specs avoid ordered geofence --workers 2 --out runs/detour-ceiling
    python scripts/detour_analysis.py runs/detour/results.json runs/detour-ceiling/results.json
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict
from typing import Dict, List, Optional, Tuple

import gymnasium as gym

import safedec_env  # noqa: F401  (registers SafeNav-v0)
from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy

#: Upper edges of the ratio bins (the last is open).
BINS = (1.02, 1.25, 1.6)
SPECS = ("avoid", "ordered", "geofence")


def bin_of(ratio: Optional[float]) -> str:
    if ratio is None:
        return "via R1"
    if not math.isfinite(ratio):
        return "no route"
    lo = 1.0
    for hi in BINS:
        if ratio < hi:
            return f"{lo:.2f}-{hi:.2f}"
        lo = hi
    return f">= {lo:.2f}"


def detour_ratios(env_kwargs: dict, spec: str, seeds: List[int]) -> Dict[int, Optional[float]]:
    """Per seed, the aware route's cost / the region-blind route's from the start (None: only via R1)."""
    env = gym.make("safedec_env/SafeNav-v0", spec=spec, **env_kwargs)
    out: Dict[int, Optional[float]] = {}
    for seed in seeds:
        env.reset(seed=seed)
        planner = AwareOraclePolicy(env)
        phase, route, blind = planner.phase, planner.route_cost(), planner.blind_route_cost()
        if phase == "first":  # ordered: no route avoids R2, the way is through R1
            out[seed] = None
        elif route is None:  # the forbidden area leaves no route at all
            out[seed] = math.inf
        else:
            out[seed] = route / blind if blind > 0 else 1.0
    env.close()
    return out


def table(results: dict) -> Tuple[str, dict]:
    env_kwargs = dict(results["config"].get("env_kwargs") or {})
    if results["config"].get("motion_noise") is not None:
        env_kwargs["motion_noise"] = tuple(results["config"]["motion_noise"])
    episodes = results["episodes"]
    seeds = {spec: sorted({e["seed"] for e in episodes if e["spec"] == spec}) for spec in SPECS}
    ratios = {spec: detour_ratios(env_kwargs, spec, s) for spec, s in seeds.items() if s}
    cells: Dict[Tuple[str, str], Dict[str, List[bool]]] = defaultdict(lambda: defaultdict(list))
    counts: Dict[str, int] = defaultdict(int)
    for spec, per_seed in ratios.items():
        for ratio in per_seed.values():
            counts[bin_of(ratio)] += 1
    for e in episodes:
        if e["spec"] in ratios:
            cells[(e["policy"], e["mode"])][bin_of(ratios[e["spec"]][e["seed"]])].append(bool(e["success"]))
    order = [b for b in [bin_of(1.0), *[bin_of(h) for h in BINS], "via R1", "no route"] if counts.get(b)]
    head = f"{'policy / mode':<28}" + "".join(f"{b:>14}" for b in order) + f"{'all':>10}"
    lines = [head, f"{'episodes (spec, seed)':<28}" + "".join(f"{counts[b]:>14}" for b in order)]
    summary = {}
    for (policy, mode), by_bin in sorted(cells.items()):
        row, allv = [], []
        for b in order:
            v = by_bin.get(b, [])
            allv += v
            row.append(f"{100 * sum(v) / len(v):13.1f}%" if v else f"{'-':>14}")
        summary[f"{policy}/{mode}"] = {b: (sum(by_bin[b]), len(by_bin[b])) for b in order if by_bin.get(b)}
        lines.append(f"{policy + ' / ' + mode:<28}" + " ".join(row) + f"{100 * sum(allv) / max(len(allv), 1):9.1f}%")
    return "\n".join(lines), {"bins": order, "counts": dict(counts), "success": summary}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="+", help="results.json of safedec eval runs (the same scene settings)")
    parser.add_argument("--json", help="also write the table's numbers here")
    args = parser.parse_args()
    runs = []
    for path in args.results:
        with open(path) as f:
            runs.append(json.load(f))
    results = {"config": runs[0]["config"], "episodes": [e for r in runs for e in r["episodes"]]}
    text, numbers = table(results)
    print("success % by the detour ratio (cost of the region-aware route / the region-blind one, from the start)")
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(numbers, f, indent=1)


if __name__ == "__main__":
    main()
