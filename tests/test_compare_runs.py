"""`scripts/compare_runs.py` (runner.compare_logs): two runs' episodes compared on every field but timings."""

import runpy
from dataclasses import replace
from pathlib import Path

import pytest

from safedec_env.nav import eval as experiment
from safedec_env.nav import runner

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_runs.py"


def _episode(index, **change):
    base = experiment.Episode(spec="avoid", mode="hcd", policy="oracle", index=index, seed=index, success=True,
                              satisfied=True, robustness=0.5, length=30, interventions=1, dead_ends=0,
                              overhead_seconds=0.01)
    return replace(base, **change)


def _log(path, config_hash, episodes):
    log = runner.EpisodeLog(path / runner.LOG_NAME, experiment.Episode)
    for episode in episodes:
        log.append(config_hash, episode)
    log.close()
    return path


def test_timings_and_hashes_do_not_count_outcomes_do(tmp_path):
    before = _log(tmp_path / "a", "hash-a", [_episode(0), _episode(1), _episode(2), _episode(3)])
    after = _log(tmp_path / "b", "hash-b", [_episode(0, overhead_seconds=9.0), _episode(1, robustness=0.25),
                                            _episode(2, length=31, success=False), _episode(4)])
    result = runner.compare_logs(before, after)
    assert (result["identical"], result["differing"], result["only_before"], result["only_after"]) == (1, 2, 1, 1)
    assert result["other_hash"] == 3
    assert [key for key, _ in result["first"]] == [("oracle", "avoid", "hcd", 1), ("oracle", "avoid", "hcd", 2)]
    assert result["first"][1][1] == {"length": (30, 31), "success": (True, False)}
    text = runner.describe_comparison(result)
    assert text.startswith("1 identical, 2 differing (of 3 episodes in both runs; 1 only in the first, 1 only in the second)")
    assert "robustness: 0.5 -> 0.25" in text and "3 of the shared episodes were logged under another configuration hash" in text
    # a field named in ignore is left out too
    assert runner.compare_logs(before, after, ignore=("overhead_seconds", "robustness", "length", "success"))["differing"] == 0


def test_the_script_exits_nonzero_on_a_difference(tmp_path, capsys, monkeypatch):
    same = _log(tmp_path / "a", "h", [_episode(0)])
    also = _log(tmp_path / "b", "h", [_episode(0, overhead_seconds=1.0)])
    other = _log(tmp_path / "c", "h", [_episode(0, satisfied=False)])
    for after, code in ((also, 0), (other, 1)):
        monkeypatch.setattr("sys.argv", ["compare_runs.py", str(same), str(after / runner.LOG_NAME)])
        with pytest.raises(SystemExit) as exited:
            runpy.run_path(str(SCRIPT), run_name="__main__")
        assert exited.value.code == code
    assert "satisfied: True -> False" in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="no episode log"):
        runner.compare_logs(tmp_path / "nowhere", same)


def test_a_committed_table_is_checked_row_by_row_without_its_timings(tmp_path, capsys):
    episodes = [_episode(0), _episode(1, success=False), _episode(2, mode="rcd")]
    run = _log(tmp_path / "run", "h", episodes)
    cells = [experiment.Cell.of(episodes[:2]), experiment.Cell.of(episodes[2:])]
    table = tmp_path / "results.txt"
    text = experiment.table(cells) + "\n\n" + experiment.details(cells) + "\n"
    script = runpy.run_path(str(SCRIPT))
    other_machine = text.replace("  333.3\n", "    1.0\n")  # another machine's timings: not compared
    assert other_machine != text
    table.write_text(other_machine)
    assert script["check_table"](str(run), str(table)) == 0
    table.write_text(text.replace(" 50.0 [", " 55.0 ["))  # hcd's success as another run had it
    assert script["check_table"](str(run), str(table)) == 1
    assert f"1 of 2 rows equal those of {run}" in capsys.readouterr().out
