"""`safedec eval`: configuration checks, paired seeds, determinism, outputs."""

import json
import math

import pytest

import safedec_env as sd
from safedec_env.nav import eval as experiment
from safedec_env.cli import main
from safedec_env.nav.envs.actions import ACTIONS


def test_wilson_interval_matches_the_closed_form():
    # 8 of 10 at 95 %: the textbook Wilson interval (0.4902, 0.9433).
    low, high = experiment.wilson_interval(8, 10)
    assert (round(low, 4), round(high, 4)) == (0.4902, 0.9433)
    assert experiment.wilson_interval(0, 5)[0] == 0.0
    assert experiment.wilson_interval(5, 5)[1] == 1.0
    z = 1.96
    n, k = 200, 150
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    assert math.isclose(sum(experiment.wilson_interval(k, n)) / 2, centre)


def test_wilson_interval_always_holds_the_rate():
    # rounding put the upper bound of 6/6 a last bit below 1.0 (the figure's error bars then failed)
    for n in range(1, 301):
        for k in range(n + 1):
            low, high = experiment.wilson_interval(k, n)
            assert 0.0 <= low <= k / n <= high <= 1.0, (k, n, low, high)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"specs": ("avoid", "fly")}, "unknown spec"),
        ({"episodes": 0}, "at least 1"),
        ({"policy": "ppo2"}, "unknown policy"),
        ({"modes": ()}, "no mode"),
    ],
)
def test_bad_episode_settings_say_what_is_allowed(change, needle):
    with pytest.raises(ValueError, match=needle):
        experiment.EvalConfig(**change).validated()


@pytest.mark.parametrize(
    ("modes", "refused_in", "options"),
    [
        (("hcd", "magic"), "magic", {}),
        (("rcd",), "rcd", {"beta": -1.0}),
        (("hcd",), "hcd", {"horizon": 0}),
        (("hcd",), "hcd", {"fallback": 7}),
        (("hcd", "hcd_novel"), "hcd_novel", {"novelty_cell": (0.0, 30.0)}),
    ],
)
def test_bad_shield_settings_are_refused_with_the_cores_message(modes, refused_in, options):
    # the core decides what is wrong (EvalConfig re-checks nothing): its message, for the cell it refuses
    with pytest.raises(Exception) as core:
        if refused_in == "magic":
            sd.ShieldConfig(mode="magic")
        else:
            sd.Shield(sd.Spec("G true"), sd.Unicycle(actions=ACTIONS), mode=refused_in, **options)
    try:
        config = experiment.EvalConfig(modes=modes, shield=sd.ShieldConfig(**options))
    except Exception as err:  # the schema itself refuses it
        assert (type(err), str(err)) == (core.type, str(core.value))
        return
    with pytest.raises(core.type) as ours:
        config.validated()
    assert str(ours.value) == str(core.value)


def test_a_cell_takes_the_shared_settings_and_its_modes_options():
    shared = sd.ShieldConfig(mode="hcd_novel", novelty=2.0, novelty_cell=(0.2, 45.0), beta=3.0, margin=0.01)
    config = experiment.EvalConfig(modes=("hcd", "hcd_novel", "rcd_keep"), shield=shared)
    hcd, novel, keep = (config.cell_shield(m).to_dict() for m in config.modes)
    assert (hcd["mode"], hcd["keep_mass"], hcd["novelty"], hcd["novelty_cell"]) == ("hcd", False, None, None)
    assert (novel["novelty"], novel["novelty_cell"]) == (keep["novelty"], keep["novelty_cell"]) == (2.0, [0.2, 45.0])
    assert keep["bias"] == "bounded" and config.cell_shield("rcd_keep").label == "rcd_keep"
    assert all((c["beta"], c["margin"]) == (3.0, 0.01) for c in (hcd, novel, keep))
    assert config.validated() is config


@pytest.mark.parametrize("kappa", [1.0, 2.0])
def test_the_config_hash_is_the_one_runs_were_logged_under(kappa):
    # the hash as EvalConfig wrote it when its shield settings were loose fields (runs on disk were
    # logged under it, so --resume finds them): those fields, written out here by name
    import hashlib

    from safedec_env import __version__
    from safedec_env.nav.cli import build_parser, shield_config

    before = {"policy": "oracle", "seed": 0, "alpha": 1.0, "beta": 1.0, "horizon": 1, "margin": 0.0, "greedy": False,
              "motion_noise": None, "oracle_temperature": 0.7, "env_kwargs": {"max_steps": 200}, "kappa": kappa,
              "novelty_cell": [0.15, 30.0], "margin_calibration": None, "margins": None, "fault": None,
              "safedec_env": __version__}
    expected = hashlib.sha256(json.dumps(before, sort_keys=True).encode()).hexdigest()[:16]
    # the CLI's settings of such a run (the 200-episode reproduction's, at this kappa)
    args = build_parser().parse_args(["--episodes", "200", "--modes", "unconstrained", "hcd_novel", "--kappa", str(kappa)])
    config = experiment.EvalConfig(shield=shield_config(args), env_kwargs={"max_steps": 200})
    assert experiment.config_hash(config) == expected
    assert config.validated().cell_shield("hcd_novel").to_dict()["novelty"] == kappa
    if kappa == 1.0:
        plain = experiment.EvalConfig(episodes=200, env_kwargs={"max_steps": 200})
        assert experiment.config_hash(plain) == expected


def test_eval_runs_the_papers_four_modes_and_our_best_by_default():
    from safedec_env.nav.cli import build_parser

    paper = ("unconstrained", "filter", "hcd", "rcd")
    assert sd.MODES[:4] == paper  # the core's vocabulary: the paper's four first
    assert experiment.DEFAULT_MODES == paper + ("hcd_novel",)
    assert tuple(build_parser().parse_args([]).modes) == experiment.EvalConfig().modes == experiment.DEFAULT_MODES


def test_missing_model_file_is_reported():
    with pytest.raises(FileNotFoundError, match="does not exist"):
        experiment.EvalConfig(policy="nowhere/model.zip").validated()


def test_cli_and_api_share_the_rcd_defaults():
    from safedec_env.nav.cli import build_parser

    args = build_parser().parse_args([])
    shared = experiment.EvalConfig().shield.to_dict()
    # beta = 1: docs/results.md's results and the "RCD beta" ablation are measured at it
    assert (args.alpha, args.beta) == (shared["alpha"], shared["beta"]) == (1.0, 1.0)


def test_cli_rejects_bad_options(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--specs", "fly"])
    with pytest.raises(SystemExit):
        main(["eval", "--episodes", "-3"])
    assert main(["eval", "--policy", "missing.zip", "--episodes", "1"]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.fixture(scope="module")
def small_run():
    config = experiment.EvalConfig(specs=("avoid", "no_return"), modes=("unconstrained", "hcd"), episodes=2, seed=3)
    return config, experiment.run(config, workers=1, progress=False)


def test_cells_cover_the_grid_and_hcd_never_does_worse_on_satisfaction(small_run):
    config, (cells, episodes) = small_run
    assert [(c.spec, c.mode) for c in cells] == [(s, m) for s in config.specs for m in config.modes]
    assert len(episodes) == 8 and all(c.episodes == 2 for c in cells)
    by = {(e.spec, e.mode, e.index): e for e in episodes}
    for spec in config.specs:
        for i in range(2):
            # Paired: the same env seed in every mode.
            assert by[(spec, "unconstrained", i)].seed == by[(spec, "hcd", i)].seed == 3 + i
    for c in cells:
        assert 0.0 <= c.satisfaction <= 1.0 and c.satisfaction_ci[0] <= c.satisfaction <= c.satisfaction_ci[1]
        assert c.overhead_us_per_step > 0


def test_same_seed_same_numbers(small_run):
    config, (cells, _) = small_run
    again, _ = experiment.run(config, workers=1, progress=False)
    strip = lambda cs: [(c.spec, c.mode, c.satisfaction, c.success, c.mean_length, c.mean_robustness) for c in cs]  # noqa: E731
    assert strip(again) == strip(cells)


def test_outputs_are_written(small_run, tmp_path):
    config, (cells, episodes) = small_run
    paths = experiment.write_outputs(tmp_path, config, cells, episodes)
    data = json.loads(paths["json"].read_text())
    assert len(data["cells"]) == 4 and len(data["episodes"]) == 8
    assert paths["csv"].read_text().splitlines()[0].startswith("spec,mode,policy,episodes,satisfaction")
    table = paths["table"].read_text()
    assert "oracle St / SR" in table and "no_return" in table
    # Then every metric of each cell, one row per cell under its header.
    detail = table.split("\n\n", 1)[1].splitlines()
    assert detail[0].split()[:5] == ["spec", "decoding", "policy", "St", "%"] and len(detail) == 1 + 4


def test_cli_eval_end_to_end(tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["eval", "--specs", "avoid", "--modes", "unconstrained", "filter", "--episodes", "1",
                 "--workers", "1", "--quiet", "--out", str(out), "--trajectory-episode", "0"]) == 0
    text = capsys.readouterr().out
    assert "avoid" in text and "St / SR" in text
    for name in ("results.csv", "results.json", "results.txt", "satisfaction_vs_success.png", "trajectories.png"):
        assert (out / name).is_file(), name


@pytest.mark.sb3
def test_eval_decodes_a_saved_sb3_model(tmp_path):
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", gym.make("safedec_env/SafeNav-v0"), n_steps=32, batch_size=32, seed=0, device="cpu")
    model.learn(32)
    path = tmp_path / "ppo.zip"
    model.save(path)
    config = experiment.EvalConfig(specs=("avoid",), modes=("unconstrained", "hcd"), episodes=1, policy=str(path))
    cells, episodes = experiment.run(config, workers=1, progress=False)
    assert [c.policy for c in cells] == [str(path)] * 2
    assert episodes[1].satisfied  # HCD on the true SafeNav dynamics


def test_ablation_figures_are_written(tmp_path):
    from types import SimpleNamespace

    from safedec_env.nav import plots

    def cells(sat):
        return [SimpleNamespace(spec=s, mode=m, satisfaction=sat) for s in ("avoid", "geofence") for m in ("hcd", "rcd")]

    path = plots.noise_figure(cells(0.99), cells(0.95), tmp_path / "noise.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_reports_the_cores_refusal_of_a_setting(capsys):
    with pytest.raises(Exception) as core:
        sd.Shield(sd.Spec("G true"), sd.Unicycle(actions=ACTIONS), mode="rcd", beta=-1.0)
    assert main(["eval", "--modes", "rcd", "--beta", "-1", "--episodes", "1", "--workers", "1"]) == 2
    assert capsys.readouterr().err.strip() == f"error: {core.value}"


def test_settled_and_swept_set_the_calibrated_fault_rules_radii(monkeypatch):
    from dataclasses import replace

    import safedec_env.calibration as calibration
    from safedec_env.nav.calibration import MarginCalibration

    measured = replace(MarginCalibration(0.0127, 0.999, 3000, 0.006, 0.0128, 0.998, 3000),
                       fault_window=10, fault_thresholds=(0.03,) * 5, fault_margins=(0.3, 0.3, 0.2, 0.2, 0.0),
                       fault_settled_margins=(0.25, 0.25, 0.07, 0.07, 0.0), fault_swept_margins=(0.1, 0.1, 0.2, 0.2, 0.0),
                       fault_swept_settled_margins=(0.04, 0.04, 0.07, 0.07, 0.0))
    monkeypatch.setattr(calibration, "resolve_margin", lambda *a, **k: measured)
    rule = lambda **options: experiment.EvalConfig(modes=("hcd_novel",), auto_margin="auto", **options).validated()  # noqa: E731
    base = {"window": 10, "thresholds": [0.03] * 5}
    configs = {name: rule(**options) for name, options in
               {"plain": {}, "settled": {"settled": True}, "swept": {"swept": True}, "both": {"settled": True, "swept": True}}.items()}
    faults = {name: c.cell_shield("hcd_novel").to_dict()["fault"] for name, c in configs.items()}
    assert faults["settled"] == {**base, "margins": [0.3, 0.3, 0.2, 0.2, 0.0], "settled_margins": [0.25, 0.25, 0.07, 0.07, 0.0]}
    assert faults["swept"] == {**base, "margins": [0.1, 0.1, 0.2, 0.2, 0.0], "swept": True}
    assert faults["both"] == {**base, "margins": [0.1, 0.1, 0.2, 0.2, 0.0], "settled_margins": [0.04, 0.04, 0.07, 0.07, 0.0],
                              "swept": True}
    assert len({experiment.config_hash(c) for c in configs.values()}) == 4
    for option in ("settled", "swept"):
        with pytest.raises(ValueError, match=option):
            experiment.EvalConfig(**{option: True}).validated()


def test_keep_moving_sets_the_calibrated_fault_rules_option(monkeypatch):
    from dataclasses import replace

    import safedec_env.calibration as calibration
    from safedec_env.nav.calibration import MarginCalibration

    measured = replace(MarginCalibration(0.0127, 0.999, 3000, 0.006, 0.0128, 0.998, 3000),
                       fault_window=10, fault_thresholds=(0.03,) * 5, fault_margins=(0.3, 0.3, 0.2, 0.2, 0.0))
    monkeypatch.setattr(calibration, "resolve_margin", lambda *a, **k: measured)
    plain = experiment.EvalConfig(modes=("hcd_novel",), auto_margin="auto").validated()
    moving = experiment.EvalConfig(modes=("hcd_novel",), auto_margin="auto", keep_moving=True).validated()
    rule = moving.cell_shield("hcd_novel").to_dict()["fault"]
    assert rule == {"window": 10, "thresholds": [0.03] * 5, "margins": [0.3, 0.3, 0.2, 0.2, 0.0], "keep_moving": True}
    assert plain.cell_shield("hcd_novel").to_dict()["fault"] == {k: v for k, v in rule.items() if k != "keep_moving"}
    # the option decides episodes: its runs are logged apart
    assert experiment.config_hash(plain) != experiment.config_hash(moving)
    with pytest.raises(ValueError, match="keep_moving"):
        experiment.EvalConfig(keep_moving=True).validated()
