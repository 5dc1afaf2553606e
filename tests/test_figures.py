"""The figures of safedec eval read at a glance (issue 20): every mode its own colour, marker and line
style, a legend naming every mode, regions styled by their role, and a trajectory episode that is one of
the table's own episodes."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from safedec_env.nav import eval as ev
from safedec_env.nav import plots
from safedec_env.wrapper import MODES


def test_every_mode_looks_different():
    styles = [plots.mode_style(m) for m in MODES]
    assert len({s[0] for s in styles}) == len({s[1] for s in styles}) == len(MODES)
    seen: list = []
    extra = [plots.mode_style(f"rcd beta={b}", seen) for b in (1, 3, 10)]
    assert len({(s[0], s[1]) for s in styles + extra}) == len(MODES) + 3


def test_region_roles_of_the_papers_specs():
    assert plots.region_roles("ordered", {"first": "checkpoint", "avoid": "hazard"}) == {
        "checkpoint": "required", "hazard": "forbidden"}
    assert plots.region_roles("avoid", {"unsafe": ["a", "b"]}) == {"a": "forbidden", "b": "forbidden"}
    assert plots.region_roles("geofence", {"allowed": ["f"]}) == {"f": "required"}
    assert plots.region_roles("no_return", {"region": "home"}) == {"home": "no re-entry"}
    assert plots.region_roles(None, {}) == {}


def test_the_scatter_legend_names_every_mode(tmp_path, monkeypatch):
    cell = lambda mode, policy: SimpleNamespace(spec="avoid", mode=mode, policy=policy, success=0.5,  # noqa: E731
                                                success_ci=(0.4, 0.6), satisfaction=1.0, satisfaction_ci=(0.9, 1.0))
    cells = [cell(m, p) for m in MODES for p in ("oracle", "ppo")]
    legends = []
    import matplotlib.figure

    real = matplotlib.figure.Figure.legend
    monkeypatch.setattr(matplotlib.figure.Figure, "legend",
                        lambda self, *a, **k: legends.append([h.get_label() for h in k["handles"]]) or real(self, *a, **k))
    path = plots.scatter_figure(cells, tmp_path / "scatter.png")
    assert Path(path).stat().st_size > 0
    labels = legends[0]
    assert [plots.mode_style(m)[3] for m in MODES] == labels[:len(MODES)]
    assert labels[len(MODES):] == ["policy oracle", "policy ppo"]


def test_the_trajectory_episode_is_one_of_the_tables(monkeypatch):
    looked_at = []

    def run_episode(config, spec, mode, index, env=None, **_):
        looked_at.append(index)
        return SimpleNamespace(satisfied=mode == "hcd", success=False)  # never the wanted pair: the search runs on

    class Closing:
        def close(self):
            pass

    monkeypatch.setattr(ev, "run_episode", run_episode)
    monkeypatch.setattr(ev, "make_env", lambda config, spec, mode: (Closing(), None))
    config = SimpleNamespace(specs=("avoid",), episodes=4)
    assert ev.find_trajectory_index(config, tries=30) == 0
    assert max(looked_at) == 3
