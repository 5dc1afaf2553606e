"""The ``safedec`` command line (also ``python -m safedec_env``).

``safedec eval`` runs the paper's experiment on SafeNav-v0 (specs x decoding
modes x base policies) and writes the table, CSV, JSON and figures::

    safedec eval --episodes 200 --policy oracle ppo --workers 2

``safedec check SPEC`` parses a spec, prints it back normalised with its
syntax tree, and evaluates it on a trace when given one::

    safedec check "G (x > 0) and F[0,5] (y >= 1)" --variables x y --trace run.csv

``safedec bench`` times the monitor's peek and push on the paper's specs and
the wrapper's share of a SafeNav-v0 step, against the design's budgets::

    safedec bench --quick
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


def _trace_error(path: str, message: str) -> SystemExit:
    return SystemExit(f"--trace {path}: {message}")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _load_trace(path: str, variables: Sequence[str]) -> np.ndarray:
    """A (T, n) trace in the order of ``variables``: a .npy of shape (T, n), or a CSV whose header row (if any)
    names the columns (read by name, in any order); shapes that could be read two ways are refused."""
    from safedec_env._core import suggest

    p, width = Path(path), len(variables)
    if not p.is_file():
        raise _trace_error(path, "no such file")
    if p.suffix == ".npy":
        trace = np.asarray(np.load(p), dtype=float)
        if trace.ndim == 1 and width == 1:
            trace = trace[:, None]
        if trace.ndim != 2:
            raise _trace_error(path, f"has shape {trace.shape}; save the trace with shape (T, {width}): one row per sample")
        if trace.shape[1] != width:
            raise _trace_error(path, f"has {trace.shape[1]} columns, the spec's state has {width} ({', '.join(variables)})")
        return trace
    import csv

    with open(p, newline="") as f:
        rows = [[c.strip() for c in row] for row in csv.reader(f) if row and any(c.strip() for c in row)]
    if not rows:
        raise _trace_error(path, "is empty")
    header = None
    if not all(_is_number(c) for c in rows[0]):
        header, rows = rows[0], rows[1:]
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise _trace_error(path, f"rows have different numbers of values ({sorted(widths)})")
    try:
        data = np.array([[float(c) for c in r] for r in rows], dtype=float).reshape(len(rows), -1)
    except ValueError as err:
        raise _trace_error(path, f"a value is not a number ({err})") from None
    if not len(data):
        raise _trace_error(path, "has a header but no samples")
    if header is not None:
        if len(header) != data.shape[1]:
            raise _trace_error(path, f"the header names {len(header)} columns but the rows have {data.shape[1]} values")
        dupes = sorted({h for h in header if header.count(h) > 1})
        if dupes:
            raise _trace_error(path, f"the header names {', '.join(dupes)} twice")
        unknown = [h for h in header if h not in variables]
        if unknown:
            hint = suggest(unknown[0], list(variables))
            raise _trace_error(
                path,
                f"column {unknown[0]!r} is not a spec variable ({', '.join(variables)})"
                + (f"; did you mean `{hint}`?" if hint else "; drop the column or add it to --variables"),
            )
        missing = [v for v in variables if v not in header]
        if missing:
            raise _trace_error(path, f"has no column for {', '.join(missing)} (columns: {', '.join(header)})")
        return data[:, [header.index(v) for v in variables]]
    if data.shape[1] != width:
        raise _trace_error(
            path, f"has {data.shape[1]} columns, the spec's state has {width} ({', '.join(variables)}); "
            "write one sample per line with one column per variable, or a header row naming the columns"
        )
    return data


def _check(args: argparse.Namespace) -> int:
    regions = _load_regions(args.regions)
    variables = tuple(args.variables) if args.variables else None
    if args.named:  # an unknown name is told the closest named spec
        spec = named_spec(args.spec, regions or {}, variables=variables)
    else:
        spec = Spec(args.spec, regions=regions, variables=variables)
    linear = spec.linear_cost()  # said below, not warned about
    print(str(spec))
    print()
    print(spec.tree(), end="")
    print()
    horizon = "unbounded" if spec.horizon is None else f"{spec.horizon} steps"
    cost = (
        "per-step cost independent of the trace length"
        if linear is None
        else f"exact, per-step cost linear in the trace length (because of `{linear['culprit']}`"
        + (f"; `{linear['rewrite']}` would not be)" if linear["rewrite"] else ")")
    )
    print(f"variables: {', '.join(spec.variables)}")
    if spec.regions:
        print(f"regions: {', '.join(spec.regions)}")
    print(f"horizon: {horizon}; online monitor: {cost}")
    deadlines = [(text, steps) for text, kind, steps in spec.open_obligations() if kind == "deadline"]
    if deadlines:
        print("deadlines decided only later (a prefix counts them violated until they are met; decoding keeps")
        print('them open until their window has passed, rule="possible"; rule="prefix" would block them):')
        for text, steps in deadlines:
            print(f"  {text}  (within {'any number of' if steps is None else steps} steps)")
    if args.trace:
        trace = _load_trace(args.trace, list(spec.variables))
        rho = spec.robustness_trace(trace)
        verdict = "satisfied" if rho[0] >= 0 else "violated"
        print(f"robustness at t=0 over {len(trace)} samples: {float(rho[0])!r} ({verdict})")
        if args.all:
            for t, value in enumerate(rho):
                print(f"{t}\t{float(value)!r}")
    return 0


def _positive(value: str) -> int:
    n = int(value)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return n


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="safedec", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    # The study's own parser reads eval's arguments (safedec_env.nav.cli), imported only when eval runs.
    ev = commands.add_parser("eval", add_help=False, prefix_chars="\0",
                             help="run the paper's experiment on SafeNav-v0 and write the table, CSV, JSON and figures "
                                  "(safedec eval --help)")
    ev.add_argument("arguments", nargs="*")
    ev.set_defaults(run=_eval)

    check = commands.add_parser("check", help="parse a spec, print it normalised with its syntax tree, evaluate it on a trace")
    check.add_argument("spec", help='spec text, e.g. "G not in(hazard)"; with --named, one of ' + ", ".join(NAMED_SPECS))
    check.add_argument("--regions", help="regions as a JSON file or JSON text: {name: {type: box|circle|polygon, ...}}")
    check.add_argument("--variables", nargs="+", help="state variables in order (default: x y theta)")
    check.add_argument("--named", action="store_true", help="SPEC is a named spec of the paper, over every region")
    check.add_argument("--trace", help="a trace to evaluate: CSV (a header row names the columns, read by name) or .npy of shape (T, n)")
    check.add_argument("--all", action="store_true", help="with --trace: print the robustness at every step")
    check.set_defaults(run=_check)

    bench = commands.add_parser("bench", help="time Monitor.peek/push and the wrapper's share of a SafeNav step against the budgets")
    bench.add_argument("--lengths", type=_positive, nargs="+", default=[100, 1000, 10000], help="prefix lengths (default 100 1000 10000)")
    bench.add_argument("--steps", type=_positive, default=400, help="timed SafeNav steps per mode (default 400)")
    bench.add_argument("--quick", action="store_true", help="shorter timings (noisier)")
    bench.add_argument("--no-safenav", action="store_true", help="only the monitor (no MuJoCo)")
    bench.add_argument("--safenav", type=_positive, metavar="EPISODES", nargs="?", const=3, default=None,
                       help="instead: where a SafeNav episode's CPU goes (reset, physics, controller, policy, shield) "
                            "over EPISODES (default 3) per cell of safedec eval's cell mix, against its physics, "
                            "without and with the transition cache")
    bench.add_argument("--policy", nargs="+", default=["oracle"], help="with --safenav: the policies (default oracle)")
    bench.add_argument("--json", help="also write the rows to this JSON file")
    bench.add_argument("--chunk", type=_positive, help="time decoding the SafeNav transformer's chunk of this many tokens, "
                       "token by token, against its own forward passes (the budget: 3x)")
    bench.add_argument("--env", help="time this Gymnasium env id bare and wrapped instead (with --spec)")
    bench.add_argument("--spec", help="with --env: the spec text over --variables")
    bench.add_argument("--variables", nargs="+", help="with --env: the state's variables (default: s0 s1 ... for each number of the state)")
    bench.add_argument("--state-fn", default="obs",
                       help="with --env: the state the spec reads: obs (the observation; a Tuple or Dict flattened, default), "
                            "an attribute of the unwrapped env (e.g. state), or module:function (a function of the env)")
    bench.add_argument("--dynamics", default="simulate",
                       help="with --env: simulate (exact lookahead), stay (no model), learned[:linear|quadratic|mlp] "
                            "(fitted from --learn-steps random steps; needs scikit-learn), or module:function f(state, action)")
    bench.add_argument("--learn-steps", type=_positive, default=5000, help="with --dynamics learned: fitting steps (default 5000)")
    bench.add_argument("--modes", nargs="+", default=["unconstrained", "filter", "hcd", "rcd"], help="with --env: the modes to time")
    bench.add_argument("--blocks", type=_positive, default=10, help="with --env: alternating timing blocks (default 10)")
    bench.set_defaults(run=_bench)

    stress = commands.add_parser("stress", help="the stress run: rtamt differential, bad inputs, soak, fuzz, threads, copies, the wrapper, costs, sizes (needs the [stress] extra)")
    stress.add_argument("--pairs", type=_positive, default=100_000, help="formula/trace pairs against rtamt (default 100000)")
    stress.add_argument("--max-len", type=_positive, default=2_000, help="longest trace (default 2000)")
    stress.add_argument("--soak-steps", type=_positive, default=1_000_000, help="soak pushes (default 1000000)")
    stress.add_argument("--fuzz-seconds", type=float, default=600.0, help="fuzz time in seconds (default 600)")
    stress.add_argument("--seed", type=int, default=0)
    stress.set_defaults(run=lambda a: __import__("safedec_env.stress").stress.main(a.pairs, a.max_len, a.soak_steps, a.fuzz_seconds, a.seed))
    return parser


def _eval(args: argparse.Namespace) -> int:
    from safedec_env.nav import cli as study

    return study.main(args.arguments)


def _bench(args: argparse.Namespace) -> int:
    from safedec_env import bench

    if args.safenav is not None:
        from safedec_env.nav import speed

        speed.main(args.safenav, args.policy)
        return 0
    if args.env or args.spec:
        if not (args.env and args.spec):
            raise SystemExit("bench --env ID needs --spec TEXT (and --variables naming the state's components)")
        setup = bench.env_setup(args.env, state_fn=args.state_fn, dynamics=args.dynamics, variables=args.variables,
                                learn_steps=args.learn_steps)
        print(f"state: {' '.join(setup['variables'])} ({args.state_fn}); dynamics: {args.dynamics}")
        if setup["error"] is not None:
            rmse = " ".join(f"{v:.3g}" for v in setup["error"]["rmse"])
            print(f"learned model's one-step error on {setup['error']['samples']} held-out steps "
                  f"(seeds {setup['error']['seeds'][0]}..): rmse per component {rmse}")
        steps = args.steps if args.steps != 400 else 2000
        rows = bench.env_rows(setup["make"], args.spec, variables=setup["variables"], dynamics=setup["dynamics"],
                              state_fn=setup["state_fn"], modes=args.modes, name=args.env,
                              steps=max(steps // 4, args.blocks) if args.quick else steps, blocks=args.blocks)
        print(bench.env_table(rows, args.spec))
        if args.json:
            Path(args.json).write_text(json.dumps({"env": rows}, indent=2))
            print(f"\nwrote {args.json}")
        return 0
    if args.chunk:
        from safedec_env.nav.transformer import bench_chunk

        rows = bench_chunk(chunk=args.chunk, reps=50 if args.quick else 200)
        print(bench.chunk_table(rows))
        if args.json:
            Path(args.json).write_text(json.dumps({"chunk": rows}, indent=2))
        return 0
    result = {"monitor": bench.monitor_rows(args.lengths, target_s=0.05 if args.quick else 0.3)}
    print(bench.monitor_table(result["monitor"]))
    if not args.no_safenav:
        result["wrapper"] = bench.safenav_rows(steps=max(args.steps // 4, 20) if args.quick else args.steps)
        print()
        print(bench.wrapper_table(result["wrapper"]))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f"\nwrote {args.json}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (SafeDecError, ValueError, TypeError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
