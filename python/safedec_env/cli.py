"""The ``safedec`` command line (also ``python -m safedec_env``).

``safedec check SPEC`` parses a spec, prints it back normalised with its
syntax tree, and evaluates it on a trace when given one::

    safedec check "G (x > 0) and F[0,5] (y >= 1)" --variables x y --trace run.csv
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from safedec_env._core import NAMED_SPECS, SafeDecError, Spec, named_spec


def _load_regions(value: str | None) -> dict | None:
    if value is None:
        return None
    text = Path(value).read_text() if Path(value).is_file() else value
    try:
        regions = json.loads(text)
    except json.JSONDecodeError as err:
        raise SystemExit(f"--regions is neither a JSON file nor JSON text: {err}") from None
    if not isinstance(regions, dict):
        raise SystemExit('--regions must be a JSON object: {"name": {"type": "box", "min": [x0, y0], "max": [x1, y1]}, ...}')
    return regions


def _load_trace(path: str, width: int) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise SystemExit(f"--trace {path}: no such file")
    if p.suffix == ".npy":
        trace = np.load(p)
    else:
        # CSV with an optional header row of variable names.
        trace = np.genfromtxt(p, delimiter=",", dtype=float, skip_header=0)
        if trace.ndim >= 1 and np.isnan(np.atleast_2d(trace)[0]).all():
            trace = np.genfromtxt(p, delimiter=",", dtype=float, skip_header=1)
    trace = np.atleast_2d(np.asarray(trace, dtype=float))
    if trace.shape[1] != width:
        raise SystemExit(f"--trace {path}: has {trace.shape[1]} columns, the spec's state has {width}")
    return trace


def _check(args: argparse.Namespace) -> int:
    regions = _load_regions(args.regions)
    variables = tuple(args.variables) if args.variables else None
    if args.spec in NAMED_SPECS and args.named:
        spec = named_spec(args.spec, regions or {}, variables=variables)
    else:
        spec = Spec(args.spec, regions=regions, variables=variables)
    monitor = spec.monitor()
    print(str(spec))
    print()
    print(spec.tree(), end="")
    print()
    horizon = "unbounded" if spec.horizon is None else f"{spec.horizon} steps"
    cost = (
        "per-step cost independent of the trace length"
        if monitor.is_incremental
        else "exact, per-step cost linear in the trace length"
    )
    print(f"variables: {', '.join(spec.variables)}")
    if spec.regions:
        print(f"regions: {', '.join(spec.regions)}")
    print(f"horizon: {horizon}; online monitor: {cost}")
    if args.trace:
        trace = _load_trace(args.trace, len(spec.variables))
        rho = spec.robustness_trace(trace)
        verdict = "satisfied" if rho[0] >= 0 else "violated"
        print(f"robustness at t=0 over {len(trace)} samples: {float(rho[0])!r} ({verdict})")
        if args.all:
            for t, value in enumerate(rho):
                print(f"{t}\t{float(value)!r}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="safedec", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    check = commands.add_parser("check", help="parse a spec, print it normalised with its syntax tree, evaluate it on a trace")
    check.add_argument("spec", help='spec text, e.g. "G not in(hazard)"; with --named, one of ' + ", ".join(NAMED_SPECS))
    check.add_argument("--regions", help="regions as a JSON file or JSON text: {name: {type: box|circle|polygon, ...}}")
    check.add_argument("--variables", nargs="+", help="state variables in order (default: x y theta)")
    check.add_argument("--named", action="store_true", help="SPEC is a named spec of the paper, over every region")
    check.add_argument("--trace", help="a trace to evaluate: CSV (optional header) or .npy of shape (T, n)")
    check.add_argument("--all", action="store_true", help="with --trace: print the robustness at every step")
    check.set_defaults(run=_check)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except SafeDecError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
