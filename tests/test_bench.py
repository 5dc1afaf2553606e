"""`safedec bench` and the timing helpers in `safedec_env.bench` (structure and
budget verdicts only: no test depends on how fast this machine is)."""

import json
import os
import sys

import numpy as np

from safedec_env import bench
from safedec_env.cli import main
from safedec_env.wrapper import SafeDecWrapper

sys.path.insert(0, os.path.dirname(__file__))
from pointnav import PointNavEnv  # noqa: E402


def test_monitor_rows_time_every_paper_spec_at_every_length():
    rows = bench.monitor_rows(lengths=(30, 10), target_s=0.005)
    assert [(r["spec"], r["T"]) for r in rows] == [(s, n) for s in ("avoid", "ordered", "no_return", "geofence") for n in (10, 30)]
    assert all(r["peek_s"] > 0 and r["push_s"] > 0 for r in rows)


def test_benchmark_scene_specs_are_the_named_ones_over_eight_regions():
    assert len(bench.REGIONS) == 8
    assert {r["type"] for r in bench.REGIONS.values()} == {"box", "circle", "polygon"}
    assert str(bench.paper_spec("avoid")).count("not in(") == 8
    cands = bench.candidates(bench.trajectory(5)[-1], np.random.default_rng(0))
    assert cands.shape == (bench.N_CANDIDATES, 3)


def test_monitor_table_flags_missed_budgets():
    def rows(fast, slow):
        return [{"spec": "avoid", "T": 100, "peek_s": fast, "push_s": 1e-7}, {"spec": "avoid", "T": 10000, "peek_s": slow, "push_s": 1e-7}]

    assert bench.monitor_table(rows(2e-6, 2.1e-6)).splitlines()[2].endswith(" ok")
    assert bench.monitor_table(rows(6e-6, 6e-6)).splitlines()[2].endswith("MISSED")  # over 5 µs
    assert bench.monitor_table(rows(1e-6, 2e-6)).splitlines()[2].endswith("MISSED")  # grows 2x


def test_wrapper_overhead_splits_inner_and_own_time():
    rows = bench.wrapper_overhead("pointnav", lambda: PointNavEnv(max_steps=20), lambda e, m: SafeDecWrapper(e, mode=m), steps=60, blocks=3, n_actions=5)
    assert [r["mode"] for r in rows] == ["bare", "unconstrained", "filter", "hcd", "rcd"]
    for r in rows[1:]:
        # The inner timer runs inside the timed step, so the wrapper's own share is never negative.
        assert r["own_fraction"] >= 0 and r["us_per_step"] > 0


def test_cli_bench_prints_both_tables_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--lengths", "10", "20", "--steps", "20", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Monitor.peek of 6 candidates" in text and "SafeNav-v0 avoid" in text
    result = json.loads(out.read_text())
    assert len(result["monitor"]) == 8
    assert [r["mode"] for r in result["wrapper"]] == ["bare", "unconstrained", "filter", "hcd", "rcd"]
