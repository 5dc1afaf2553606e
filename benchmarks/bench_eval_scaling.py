"""Benchmark of ``safedec eval``'s backends: episodes per second, and per core,
for the local process pool and Ray at 1 and 2 workers, in one run.

    PYTHONPATH=python python benchmarks/bench_eval_scaling.py --episodes 6 --repeats 2

Each configuration runs the same cells (every spec x unconstrained / HCD, the
oracle) on a backend started beforehand: the backend's start (a process pool
spawning, Ray starting) and a warm-up of two episodes per worker and spec
(building each worker's envs) are timed apart from the run itself, whose rate
is the steady state a long sweep sees (the local pool spawns its processes
at its first task: its start is in the warm-up). Each episode's CPU time, in
the process that ran it, gives the CPU milliseconds per episode and the
share of its cores a run actually got: on a machine shared with other jobs,
wall-clock rates say as much about the neighbours as about the backend. Repeats are interleaved over the
configurations (so a change in the machine's load hits all of them) and the
median is reported, with each rate's ratio to the local 1-worker rate. The
outcomes of every run (all fields but the timings) must be identical; the
benchmark fails otherwise. Needs ``ray`` for the Ray rows (skipped without it).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import asdict, replace

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))

from safedec_env.nav import eval as experiment  # noqa: E402
from safedec_env.nav import runner  # noqa: E402


def _outcomes(episodes):
    return [{k: v for k, v in asdict(e).items() if k != "overhead_seconds"} for e in episodes]


def _cpu_timed_episode(config, spec, mode, index):
    """The eval's task, and the CPU seconds its process spent on it."""
    start = time.process_time()
    episode = experiment.episode_task(config, spec, mode, index)
    return episode, time.process_time() - start


def measure(backend_name: str, workers: int, config, warmup) -> dict:
    tasks = [(config, s, m, i) for s in config.specs for m in config.modes for i in range(config.episodes)]
    got: dict = {}
    start = time.perf_counter()
    backend = runner.make_backend(backend_name, workers)
    with backend:
        started = time.perf_counter()
        experiment.run(warmup, progress=False, backend=backend)
        warm = time.perf_counter()
        # The eval's own path (episode_task on the backend, collected as they
        # finish), with each episode's CPU time.
        runner.run_tasks(backend, tasks, lambda key, value: got.__setitem__(key, value), fn=_cpu_timed_episode)
        done = time.perf_counter()
    n = len(tasks)
    cpu = sum(seconds for _, seconds in got.values())
    return {
        "backend": backend_name,
        "workers": workers,
        "episodes": n,
        "start_s": started - start,
        "warmup_s": warm - started,
        "run_s": done - warm,
        "eps_per_s": n / (done - warm),
        "eps_per_s_per_core": n / (done - warm) / workers,
        "cpu_ms_per_episode": 1e3 * cpu / n,
        # How much of its `workers` cores the run got (the rest went to other
        # processes on the machine, or to the backend's own overhead).
        "cpu_share": cpu / ((done - warm) * workers),
        "outcomes": _outcomes(got[t[1:]][0] for t in tasks),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per cell (8 cells)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args()

    config = experiment.EvalConfig(modes=("unconstrained", "hcd"), episodes=args.episodes, seed=1000)
    # Other seeds than the timed run: every worker builds its envs, nothing is reused.
    warmup = replace(config, modes=("unconstrained",), episodes=2 * max(args.workers), seed=0)
    backends = ["local"]
    try:
        runner.import_ray()
        backends.append("ray")
    except runner.MissingExtra:
        print("ray is not installed: local rows only")
    grid = [(b, w) for b in backends for w in args.workers]
    runs: dict = {key: [] for key in grid}
    for _ in range(args.repeats):
        for key in grid:
            runs[key].append(measure(*key, config, warmup))
    reference = runs[grid[0]][0]["outcomes"]
    identical = all(r["outcomes"] == reference for rows in runs.values() for r in rows)
    base = statistics.median(r["eps_per_s"] for r in runs[("local", 1)]) if ("local", 1) in runs else None
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{len(reference)} episodes per run (4 specs x unconstrained/HCD x {args.episodes}, oracle); "
          f"median of {args.repeats}; {os.cpu_count()} CPUs, load average {load:.1f}")
    header = (f"{'backend':<8} {'workers':>7} {'start s':>8} {'warm-up s':>9} {'run s':>7} {'ep/s':>6} {'ep/s/core':>9} "
              f"{'vs local 1':>10} {'CPU ms/ep':>9} {'CPU share':>9}")
    print(header)
    rows = []
    for (name, workers), results in runs.items():
        med = {k: statistics.median(r[k] for r in results)
               for k in ("start_s", "warmup_s", "run_s", "eps_per_s", "eps_per_s_per_core", "cpu_ms_per_episode", "cpu_share")}
        ratio = med["eps_per_s"] / base if base else float("nan")
        rows.append({"backend": name, "workers": workers, **med, "vs_local_1": ratio, "load": load})
        print(f"{name:<8} {workers:>7} {med['start_s']:8.2f} {med['warmup_s']:9.2f} {med['run_s']:7.2f} "
              f"{med['eps_per_s']:6.2f} {med['eps_per_s_per_core']:9.2f} {ratio:10.2f} {med['cpu_ms_per_episode']:9.1f} "
              f"{med['cpu_share']:9.2f}")
    print(f"outcomes identical across backends and worker counts: {'yes' if identical else 'NO'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "identical": identical}, f, indent=1)
    if not identical:
        sys.exit("the backends disagree on an episode's outcome")


if __name__ == "__main__":
    main()
