"""Compare two ``safedec eval`` runs episode by episode (every field of ``episodes.jsonl`` but the timings).

A change meant to keep behaviour (a refactoring, a faster scene) is checked by running the same command
before and after it and comparing the logs: every episode both runs hold must be identical. The exit code
is 0 when no shared episode differs, 1 otherwise.

Usage::

    safedec eval --episodes 200 --policy oracle ppo --modes unconstrained filter hcd rcd --out runs/before
    # ... the change ...
    safedec eval --episodes 200 --policy oracle ppo --modes unconstrained filter hcd rcd --out runs/after
    python scripts/compare_runs.py runs/before runs/after
"""

import argparse
import sys

from safedec_env.nav.runner import TIMING_FIELDS, compare_logs, describe_comparison


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", help="a run's --out directory, or its episodes.jsonl")
    parser.add_argument("after", help="the other run's")
    parser.add_argument("--ignore", nargs="*", default=list(TIMING_FIELDS),
                        help=f"fields left out (default: the timings, {' '.join(TIMING_FIELDS)})")
    parser.add_argument("--show", type=int, default=5, help="differences to print (default 5)")
    args = parser.parse_args(argv)
    result = compare_logs(args.before, args.after, ignore=args.ignore, show=args.show)
    print(describe_comparison(result))
    return 1 if result["differing"] else 0


if __name__ == "__main__":
    sys.exit(main())
