"""The local backend pins a task to a worker by its episode index, so a seed's cells share one
worker's caches; the results are those of a one-worker run."""

import os
from dataclasses import asdict

import pytest

from safedec_env.nav import eval as experiment
from safedec_env.nav import runner

SMALL = experiment.EvalConfig(specs=("avoid", "ordered"), modes=("unconstrained", "hcd"), episodes=4, seed=3)


def outcomes(episodes):
    return [{k: v for k, v in asdict(e).items() if k not in ("overhead_seconds", "trajectory")} for e in episodes]


def _episode_and_pid(config, spec, mode, index):
    return os.getpid(), experiment.episode_task(config, spec, mode, index)


def test_worker_of_is_the_episode_index_modulo_the_workers():
    backend = runner.LocalBackend(3)
    assert [backend.worker_of((SMALL, "avoid", "hcd", i)) for i in range(7)] == [0, 1, 2, 0, 1, 2, 0]
    assert runner.LocalBackend(2, pin=lambda task: task[0]).worker_of((5, "x", "y", 0)) == 1
    with pytest.raises(ValueError, match="at least 1"):
        runner.LocalBackend(0)


def test_a_seeds_cells_run_on_one_worker_and_give_the_one_worker_results():
    reference = experiment.run(SMALL, workers=1, progress=False)[1]
    tasks = [(SMALL, e.spec, e.mode, e.index) for e in reference]
    got = {}

    def finished(key, result):
        got[key] = result

    with runner.LocalBackend(2) as backend:
        runner.run_tasks(backend, tasks, finished, fn=_episode_and_pid)
    pids = {}
    for (spec, mode, index), (pid, _) in got.items():
        pids.setdefault(index, set()).add(pid)
    # every cell of a seed on one process, the even seeds on one, the odd on the other
    assert all(len(p) == 1 for p in pids.values()), pids
    by_index = {i: next(iter(p)) for i, p in pids.items()}
    assert by_index[0] == by_index[2] != by_index[1] == by_index[3]
    assert os.getpid() not in by_index.values()
    assert outcomes(got[(e.spec, e.mode, e.index)][1] for e in reference) == outcomes(reference)
