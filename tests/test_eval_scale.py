"""`safedec eval` at scale: the same results on every backend and worker count,
a task whose Ray worker dies retried and counted once, an episode log that
survives SIGKILL and Ctrl-C, and --resume refusing other settings."""

import json
import os
import signal
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from safedec_env import ShieldConfig
from safedec_env.nav import eval as experiment
from safedec_env.nav import runner
from safedec_env.cli import main

PYTHONPATH = str(Path(experiment.__file__).resolve().parents[1])
SMALL = experiment.EvalConfig(specs=("avoid", "ordered"), modes=("unconstrained", "hcd"), episodes=3, seed=5)


def outcomes(episodes):
    """Every field but the measured time (and the trajectory, not kept)."""
    return [{k: v for k, v in asdict(e).items() if k not in ("overhead_seconds", "trajectory")} for e in episodes]


def cell_values(cells):
    return [{k: v for k, v in asdict(c).items() if k != "overhead_us_per_step"} for c in cells]


@pytest.fixture(scope="module")
def reference():
    """The plain run: one worker, this process, no log."""
    return experiment.run(SMALL, workers=1, progress=False)


def test_two_local_workers_give_the_same_results(reference):
    cells, episodes = experiment.run(SMALL, workers=2, progress=False)
    assert outcomes(episodes) == outcomes(reference[1])
    assert cell_values(cells) == cell_values(reference[0])


@pytest.fixture(scope="module")
def ray_backend():
    pytest.importorskip("ray")
    with runner.RayBackend(workers=2) as backend:
        yield backend


@pytest.mark.ray
def test_ray_gives_the_same_results(reference, ray_backend):
    cells, episodes = experiment.run(SMALL, progress=False, backend=ray_backend)
    assert outcomes(episodes) == outcomes(reference[1])
    assert cell_values(cells) == cell_values(reference[0])


def _dies_once(marker, config, spec, mode, index, cells=None):
    """Kills its worker process the first time it runs episode 1 of a cell (of ``cells``)."""
    flag = Path(marker) / f"{spec}-{mode}-{index}"
    if index == 1 and not flag.exists() and (cells is None or (spec, mode) in cells):
        flag.write_text("died")
        os._exit(1)
    return experiment.episode_task(config, spec, mode, index)


@pytest.mark.ray
def test_ray_retries_a_task_whose_worker_died_and_counts_it_once(reference, ray_backend, tmp_path):
    import functools

    flaky = functools.partial(_dies_once, str(tmp_path))
    got = {}

    def finished(key, episode):
        assert key not in got, f"{key} counted twice"
        got[key] = episode

    tasks = [(SMALL, e.spec, e.mode, e.index) for e in reference[1]]
    runner.run_tasks(ray_backend, tasks, finished, fn=flaky)
    # Every cell's episode 1 killed a worker once, and still came back.
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{s}-{m}-1" for s in SMALL.specs for m in SMALL.modes
    )
    assert outcomes(got[(e.spec, e.mode, e.index)] for e in reference[1]) == outcomes(reference[1])


def test_the_local_pool_restarts_when_a_worker_dies_and_counts_each_episode_once(reference, tmp_path):
    import functools

    flaky = functools.partial(_dies_once, str(tmp_path), cells={("ordered", "hcd")})
    got = {}

    def finished(key, episode):
        assert key not in got, f"{key} counted twice"
        got[key] = episode

    tasks = [(SMALL, e.spec, e.mode, e.index) for e in reference[1]]
    with runner.LocalBackend(2) as backend:
        runner.run_tasks(backend, tasks, finished, fn=flaky)
    assert [p.name for p in tmp_path.iterdir()] == ["ordered-hcd-1"]
    assert outcomes(got[(e.spec, e.mode, e.index)] for e in reference[1]) == outcomes(reference[1])


def test_episodes_are_logged_as_they_finish_and_read_back_exactly(reference, tmp_path):
    log = runner.EpisodeLog(tmp_path / "episodes.jsonl", experiment.Episode)
    cells, episodes = experiment.run(SMALL, workers=1, progress=False, log=log)
    records = [json.loads(line) for line in log.path.read_text().splitlines()]
    assert len(records) == 12 and {r["config"] for r in records} == {experiment.config_hash(SMALL)}
    assert outcomes(episodes) == outcomes(reference[1])
    # The returned episodes are the ones read back, floats to the last bit.
    assert [asdict(e) for e in episodes] == [asdict(e) for e in log.episodes(experiment.config_hash(SMALL)).values()]
    # A second run with the log finds everything done and runs nothing.
    again, _ = experiment.run(SMALL, workers=1, progress=False, log=log, backend=_Refuses())
    assert [asdict(c) for c in again] == [asdict(c) for c in cells]


class _Refuses:
    workers = 1

    def imap_unordered(self, fn, tasks):
        raise AssertionError(f"ran {len(tasks)} tasks that were in the log")


def test_a_resumed_run_may_grow_and_matches_a_fresh_one(tmp_path):
    log = runner.EpisodeLog(tmp_path / "episodes.jsonl", experiment.Episode)
    short = experiment.EvalConfig(specs=("avoid",), modes=("unconstrained", "hcd"), episodes=2, seed=1)
    experiment.run(short, progress=False, log=log)
    longer = experiment.EvalConfig(specs=("avoid",), modes=("unconstrained", "hcd"), episodes=3, seed=1)
    cells, episodes = experiment.run(longer, progress=False, log=log)
    assert len(log) == 6  # 4, then the 2 new ones
    fresh_cells, fresh = experiment.run(longer, progress=False)
    assert outcomes(episodes) == outcomes(fresh) and cell_values(cells) == cell_values(fresh_cells)


def test_the_config_hash_tracks_what_decides_an_episode():
    h = experiment.config_hash
    assert h(SMALL) == h(experiment.EvalConfig(specs=("avoid",), modes=("rcd",), episodes=9, seed=5))
    for change in ({"seed": 6}, {"shield": ShieldConfig(beta=2.0)}, {"shield": ShieldConfig(margin=0.01)},
                   {"shield": ShieldConfig(rule="certain")}, {"shield": ShieldConfig(mode="hcd_novel", novelty=2.0)},
                   {"motion_noise": (0.01, 0.02)}, {"env_kwargs": {"max_steps": 50}}, {"policy": "ppo"}, {"greedy": True}):
        assert h(experiment.EvalConfig(**change)) != h(experiment.EvalConfig()), change


EVAL = ["eval", "--specs", "avoid", "--modes", "unconstrained", "hcd", "--episodes", "6", "--seed", "2",
        "--quiet", "--no-figures"]
EVAL_CONFIG = experiment.EvalConfig(specs=("avoid",), modes=("unconstrained", "hcd"), episodes=6, seed=2,
                                    env_kwargs={"max_steps": 200})


# The driver of the interrupted runs: `safedec eval` whose run stops after
# its `HOLD_AFTER`-th logged episode until a signal ends it, so the test's
# kill or Ctrl-C always lands mid-run however fast the machine is (the
# workers finish their tasks meanwhile; the driver logs nothing more).
HOLD_AFTER = 3
HELD_DRIVER = f"""
import signal, sys, time
# A job started in the background by a non-interactive shell (a CI script's `cmd &`)
# inherits SIGINT ignored, and Python then keeps ignoring it: the test's Ctrl-C would
# never arrive and the held run would wait forever. A terminal's driver hears it.
signal.signal(signal.SIGINT, signal.default_int_handler)
from safedec_env.nav import runner
from safedec_env.cli import main
run_tasks = runner.run_tasks
def held(backend, tasks, on_episode, *args, **kwargs):
    logged = []
    def log_then_hold(key, episode):
        on_episode(key, episode)
        logged.append(key)
        if len(logged) == {HOLD_AFTER}:
            print("held", flush=True)
            while True:  # a short sleep sees a signal at once (pause() could miss one that came first)
                time.sleep(0.05)
    run_tasks(backend, tasks, log_then_hold, *args, **kwargs)
runner.run_tasks = held
sys.exit(main(sys.argv[1:]))
"""


def _start(out, *extra, **popen):
    """The eval run in a child process, held after HOLD_AFTER logged episodes."""
    env = dict(os.environ, PYTHONPATH=PYTHONPATH + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-c", HELD_DRIVER, *EVAL, "--out", str(out), *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def _wait_until_held(proc):
    """Until the run is held (its log then holds HOLD_AFTER episodes, and it cannot end by itself)."""
    for line in proc.stdout:
        if line.strip() == "held":
            return
    pytest.fail(f"the run ended before it was held: {proc.communicate()} (exit {proc.wait()})")


def _check_results(out, reference):
    """The run in `out` has the uninterrupted results, each episode logged once."""
    data = json.loads((out / "results.json").read_text())
    fresh_cells, fresh = reference
    assert [{k: v for k, v in e.items() if k != "overhead_seconds"} for e in data["episodes"]] == outcomes(fresh)
    cells = [{k: v for k, v in c.items() if k != "overhead_us_per_step"} for c in data["cells"]]
    assert cells == json.loads(json.dumps(cell_values(fresh_cells)))  # (intervals: tuples -> lists)
    keys = [(r["spec"], r["mode"], r["index"]) for r in map(json.loads, (out / "episodes.jsonl").read_text().splitlines())]
    assert len(keys) == len(set(keys)) == 12, "every episode exactly once in the log"


@pytest.fixture(scope="module")
def eval_reference():
    return experiment.run(EVAL_CONFIG, progress=False)


def test_a_killed_run_resumes_to_the_uninterrupted_results(tmp_path, eval_reference, capsys):
    out = tmp_path / "run"
    proc = _start(out, "--workers", "1")
    _wait_until_held(proc)
    proc.kill()
    proc.wait()
    held = (out / "episodes.jsonl").read_text().count("\n")
    assert held == HOLD_AFTER
    with (out / "episodes.jsonl").open("a") as f:
        f.write('{"config": "torn mid-wri')  # what a kill during a write leaves
    assert main([*EVAL, "--out", str(out), "--workers", "1", "--resume"]) == 0
    assert f"resuming with {held} episodes on disk" in capsys.readouterr().out
    _check_results(out, eval_reference)


def test_ctrl_c_keeps_the_finished_episodes_and_resume_completes_them(tmp_path, eval_reference):
    out = tmp_path / "run"
    # Its own process group, as a terminal's Ctrl-C reaches the driver and its workers.
    proc = _start(out, "--workers", "2", start_new_session=True)
    _wait_until_held(proc)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate()
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    assert (out / "episodes.jsonl").read_text().count("\n") == HOLD_AFTER
    # Resumed with another worker count: the results do not depend on it.
    assert main([*EVAL, "--out", str(out), "--workers", "1", "--resume"]) == 0
    _check_results(out, eval_reference)


def test_resume_refuses_a_run_made_with_other_settings(tmp_path, capsys):
    out = tmp_path / "run"
    runner.open_run(out, {"beta": 1.0, "specs": ["avoid"], "episodes": 5}, resume=False)
    with pytest.raises(ValueError, match=r"beta: 1.0 on disk, 3.0 now"):
        runner.open_run(out, {"beta": 3.0, "specs": ["avoid"], "episodes": 5}, resume=True)
    runner.open_run(out, {"beta": 1.0, "specs": ["avoid"], "episodes": 9}, resume=True)  # episodes may change
    assert main(["eval", "--specs", "avoid", "--episodes", "1", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "other settings" in capsys.readouterr().err


def test_a_new_run_keeps_the_previous_log_aside(tmp_path):
    out = tmp_path / "run"
    log, _ = runner.open_run(out, {"beta": 1.0}, resume=False)
    log.path.write_text('{"config": "x"}\n')
    log, held = runner.open_run(out, {"beta": 1.0}, resume=False)
    assert held == 0 and (out / "episodes.previous.jsonl").read_text() == '{"config": "x"}\n'


def test_eval_runs_without_ray_and_says_how_to_get_it(tmp_path, monkeypatch, capsys):
    # sys.modules[name] = None makes `import ray` fail, as when it is not installed.
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["eval", "--specs", "avoid", "--modes", "hcd", "--episodes", "1", "--backend", "ray",
                 "--out", str(tmp_path), "--quiet", "--no-figures"]) == 2
    assert "pip install 'safedec-env[ray]'" in capsys.readouterr().err
    assert main(["eval", "--specs", "avoid", "--modes", "hcd", "--episodes", "1", "--workers", "1",
                 "--out", str(tmp_path), "--quiet", "--no-figures"]) == 0


def test_importing_the_package_does_not_import_ray():
    code = "import sys, safedec_env, safedec_env.nav.eval, safedec_env.cli, safedec_env.nav.runner, safedec_env.wrapper; print('ray' in sys.modules)"
    env = dict(os.environ, PYTHONPATH=PYTHONPATH)
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.strip() == "False"


@pytest.mark.ray
def test_joins_a_running_cluster_at_ray_address(tmp_path, eval_reference):
    pytest.importorskip("ray")
    import shutil
    import socket
    import tempfile

    # Ray's CLI through this interpreter: present wherever `ray` imports (no PATH lookup to skip on)
    ray_cli = [sys.executable, "-m", "ray.scripts.scripts"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=PYTHONPATH + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # Its own (short: socket paths are limited) temp dir, so the head's address
    # file does not outlive the test where other `ray.init()` calls look.
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    # --block: the head lives as long as this process, which the test ends itself.
    head = subprocess.Popen([*ray_cli, "start", "--head", "--block", "--port", str(port), "--num-cpus", "2",
                             "--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", temp],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in head.stdout:
            if "Ray runtime started" in line:
                break
        else:
            pytest.fail(f"the Ray head did not start (exit {head.wait()})")
        out = tmp_path / "run"
        proc = subprocess.run([sys.executable, "-m", "safedec_env", *EVAL, "--out", str(out), "--backend", "ray"],
                              env=dict(env, RAY_ADDRESS=f"127.0.0.1:{port}"), capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert f"Ray at 127.0.0.1:{port}, 2 CPU(s)" in proc.stdout
        _check_results(out, eval_reference)
    finally:
        head.terminate()
        head.wait()
        shutil.rmtree(temp, ignore_errors=True)


def test_new_shipped_weights_under_an_old_name_are_new_episodes(tmp_path, monkeypatch):
    from safedec_env.nav import policies
    from safedec_env.nav.training import spec_vector

    for name, module, attr in (("ppo", policies, "SHIPPED_POLICY_PATH"), ("ppo-spec", spec_vector, "SPEC_POLICY_PATHS")):
        config = experiment.EvalConfig(policy=name)
        before = experiment.config_hash(config)
        shipped = experiment.shipped_weights(name)
        assert shipped is not None and shipped.is_file(), name
        changed = tmp_path / shipped.name
        changed.write_bytes(shipped.read_bytes() + b"\0")
        value = changed if attr == "SHIPPED_POLICY_PATH" else {**getattr(module, attr), name: changed}
        monkeypatch.setattr(module, attr, value)
        assert experiment.shipped_weights(name) == changed
        assert experiment.config_hash(config) != before, name
    assert experiment.shipped_weights("oracle") is None
    assert experiment.shipped_weights("transformer").is_file() and experiment.shipped_weights("transformer-aware").is_file()
