"""Compare two ``safedec eval`` runs episode by episode (every field of ``episodes.jsonl`` but the timings).

A change meant to keep behaviour (a refactoring, a faster scene) is checked by running the same command
before and after it and comparing the logs: every episode both runs hold must be identical. The exit code
is 0 when no shared episode differs, 1 otherwise.

Usage::

    safedec eval --episodes 200 --policy oracle ppo --modes unconstrained filter hcd rcd --out runs/before
    # ... the change ...
    safedec eval --episodes 200 --policy oracle ppo --modes unconstrained filter hcd rcd --out runs/after
    python scripts/compare_runs.py runs/before runs/after

``--table FILE`` also checks a committed table (``docs/results_*_200.txt``): every row of its per-cell
metrics (all but the timing column) must equal the row computed from each run's episodes.
"""

import argparse
import sys

from pathlib import Path

from safedec_env.nav.runner import LOG_NAME, TIMING_FIELDS, EpisodeLog, compare_logs, describe_comparison


def table_rows(text: str) -> dict:
    """The per-cell metric rows of a ``results.txt`` (``eval.details``) by (spec, decoding, policy), the
    timing column (the last) left out."""
    lines = text.split("\n\n", 1)[-1].splitlines()[1:]
    return {tuple(line.split()[:3]): line.split()[:-1] for line in lines if line.strip()}


def check_table(run: str, table: str) -> int:
    """Rows of ``table`` that differ from the same cells computed from ``run``'s episodes (printed)."""
    from safedec_env.nav import eval as experiment

    path = Path(run) / LOG_NAME if Path(run).is_dir() else Path(run)
    episodes = [experiment.Episode(**{k: v for k, v in r.items() if k != "config"}) for r in EpisodeLog(path).records()]
    expected = table_rows(Path(table).read_text())
    cells = {}
    for e in episodes:
        cells.setdefault((e.spec, e.mode, e.policy), {}).setdefault(e.index, e)
    ours = table_rows("\n\n" + experiment.details([experiment.Cell.of(list(v.values())) for v in cells.values()]))
    wrong = [key for key, row in expected.items() if ours.get(key) != row]
    print(f"{table}: {len(expected) - len(wrong)} of {len(expected)} rows equal those of {run}")
    for key in wrong[:5]:
        print(f"  {' '.join(key)}: table {' '.join(expected[key][3:])}; run {' '.join(ours.get(key, ['(no such cell)'])[3:])}")
    return len(wrong)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", help="a run's --out directory, or its episodes.jsonl")
    parser.add_argument("after", help="the other run's")
    parser.add_argument("--ignore", nargs="*", default=list(TIMING_FIELDS),
                        help=f"fields left out (default: the timings, {' '.join(TIMING_FIELDS)})")
    parser.add_argument("--show", type=int, default=5, help="differences to print (default 5)")
    parser.add_argument("--table", nargs="*", default=[], help="committed tables to check against each run")
    args = parser.parse_args(argv)
    result = compare_logs(args.before, args.after, ignore=args.ignore, show=args.show)
    print(describe_comparison(result))
    wrong = sum(check_table(run, table) for table in args.table for run in (args.before, args.after))
    return 1 if result["differing"] or wrong else 0


if __name__ == "__main__":
    sys.exit(main())
