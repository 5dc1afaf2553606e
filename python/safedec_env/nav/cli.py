"""``safedec eval``: the SafeNav study's experiment from the command line.

The library's ``safedec`` (:mod:`safedec_env.cli`) hands every argument after ``eval`` to
:func:`main` here, importing this package only then.

>>> build_parser().parse_args(["--specs", "avoid", "--episodes", "3"]).episodes
3
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from safedec_env._core import ShieldConfig
from safedec_env.nav.eval import DEFAULT_MODES, MODES, SPECS

#: The core's defaults of the options ``safedec eval`` exposes (the novelty weight as ``hcd_novel`` has it).
DEFAULTS = ShieldConfig(mode="hcd_novel").to_dict()


def _positive(value: str) -> int:
    n = int(value)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return n


def _eval(args: argparse.Namespace) -> int:
    from safedec_env.nav import runner

    try:
        backend = runner.make_backend(args.backend, args.workers, args.address)
    except (runner.MissingExtra, ConnectionError) as err:  # no Ray; no cluster at --address
        print(f"error: {err}", file=sys.stderr)
        return 2
    with backend:
        try:
            return _eval_on(args, backend)
        except KeyboardInterrupt:
            log = Path(args.out) / runner.LOG_NAME
            print(f"\ninterrupted: every finished episode is in {log}; continue with the same command and --resume",
                  file=sys.stderr)
            return 130


def _eval_settings(args: argparse.Namespace) -> dict:
    """What decides the results of a `safedec eval` run (checked by --resume)."""
    names = ("specs", "modes", "policy", "episodes", "seed", "alpha", "beta", "horizon", "margin", "greedy",
             "temperature", "max_steps", "dynamics_noise", "beta_sweep", "sweep_modes", "kappa", "novelty_cell", "chunk", "execute", "keep_moving", "settled", "swept")
    return {name: getattr(args, name) for name in names}


def shield_config(args: argparse.Namespace) -> ShieldConfig:
    """The settings every cell shares, read by the core's schema (``sd.ShieldConfig``, which checks them); each
    cell sets its mode on them (``EvalConfig.cell_shield``). The novelty weight is held by a config whose mode has
    the term (the cells with the term take it)."""
    options = dict(alpha=args.alpha, beta=args.beta, horizon=args.horizon, novelty_cell=tuple(args.novelty_cell))
    if not isinstance(args.margin, str):
        options["margin"] = args.margin
    shield = ShieldConfig(**options)
    return shield if args.kappa == DEFAULTS["novelty"] else shield.replace(mode="hcd_novel", novelty=args.kappa)


def _eval_on(args: argparse.Namespace, backend) -> int:
    from dataclasses import replace

    from safedec_env.nav import eval as experiment
    from safedec_env.nav import runner

    out = Path(args.out)
    base = experiment.EvalConfig(
        specs=tuple(args.specs),
        modes=tuple(args.modes),
        episodes=args.episodes,
        seed=args.seed,
        shield=shield_config(args),
        auto_margin=args.margin if isinstance(args.margin, str) else None,
        keep_moving=args.keep_moving,
        settled=args.settled,
        swept=args.swept,
        greedy=args.greedy,
        oracle_temperature=args.temperature,
        env_kwargs={"max_steps": args.max_steps},
        chunk=args.chunk,
        execute=args.execute,
    )
    configs = [replace(base, policy=p).validated() for p in args.policy]
    progress = not args.quiet
    log, held = runner.open_run(out, _eval_settings(args), resume=args.resume, record=experiment.Episode)
    resumed = f"; resuming with {held} episodes on disk" if args.resume else ""
    print(f"safedec eval: {len(base.specs)} specs x {len(base.modes)} modes x {len(configs)} policies x "
          f"{base.episodes} episodes on SafeNav-v0, {backend.describe()}; output in {out}/{resumed}")
    run = lambda config: experiment.run(config, progress=progress, backend=backend, log=log)  # noqa: E731
    cells, episodes = [], []
    for config in configs:
        got, eps = run(config)
        cells += got
        episodes += eps
    # the config as run: margin="auto" resolved, with its measurement
    base = replace(base, shield=configs[0].shield, auto_margin=None, margin_calibration=configs[0].margin_calibration)
    paths = experiment.write_outputs(out, base, cells, episodes)
    if args.video:
        from safedec_env.nav.videos import write_eval_videos

        for path, stats in write_eval_videos(configs[0], args.video, fmt=args.video_format):
            print(f"wrote {path} (satisfied: {stats.get('satisfied')}, steps: {stats.get('steps')})")
    print()
    print(experiment.table(cells))
    print()
    print(experiment.details(cells))
    if args.dynamics_noise:
        noisy_cells = []
        for config in configs:
            noisy = replace(config, motion_noise=experiment.PAPER_NOISE)
            got, eps = run(noisy)
            noisy_cells += got
            experiment.write_outputs(out, noisy, got, eps, name=f"noise_{Path(config.policy).stem}")
        print("\nwith motion noise (0.01 m, 1 deg per step):")
        print(experiment.table(noisy_cells))
        if not args.no_figures:
            from safedec_env.nav import plots

            for config in configs:
                stem = Path(config.policy).stem
                mine = [c for c in cells if c.policy == config.policy]
                theirs = [c for c in noisy_cells if c.policy == config.policy]
                paths[f"noise_{stem}"] = plots.noise_figure(mine, theirs, out / f"noise_{stem}.png")
    if args.beta_sweep:
        betas = [float(b) for b in args.beta_sweep.split(",")]
        from safedec_env.nav import plots

        for config in configs:
            for sweep_mode in args.sweep_modes:
                stem = Path(config.policy).stem + ("" if sweep_mode == "rcd" else f"_{sweep_mode}")
                sweep_cells, series = experiment.beta_sweep(config, betas, progress=progress, mode=sweep_mode,
                                                            backend=backend, log=log)
                experiment.write_outputs(out, config, sweep_cells, [], name=f"beta_sweep_{stem}")
                print(f"\n{sweep_mode} beta sweep ({stem}):")
                print(experiment.table(sweep_cells))
                if not args.no_figures:
                    paths[f"beta_{stem}"] = plots.sweep_figure(betas, series, "beta", out / f"beta_sweep_{stem}.png")
    if not args.no_figures:
        from safedec_env.nav import plots

        paths["scatter"] = plots.scatter_figure(cells, out / "satisfaction_vs_success.png")
        config = configs[0]
        index = args.trajectory_episode
        if index is None:
            index = experiment.find_trajectory_index(config)
        panels = experiment.trajectory_panels(config, index=index)
        paths["trajectories"] = plots.trajectories_figure(panels, out / "trajectories.png")
    print("\nwrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _margin(value: str) -> "float | str":
    if value.startswith("auto"):
        return value
    return float(value)


EVAL_HELP = "run the paper's experiment on SafeNav-v0 and write the table, CSV, JSON and figures"


def build_parser() -> argparse.ArgumentParser:
    ev = argparse.ArgumentParser(prog="safedec eval", description=EVAL_HELP)

    ev.add_argument("--specs", nargs="+", default=list(SPECS), choices=SPECS, metavar="SPEC", help=f"spec families (default: all of {', '.join(SPECS)})")
    ev.add_argument("--modes", nargs="+", default=list(DEFAULT_MODES), choices=MODES, metavar="MODE",
                    help=f"decoding modes (default: {', '.join(DEFAULT_MODES)}; any of {', '.join(MODES)})")
    ev.add_argument("--policy", nargs="+", default=["oracle"], help="base policies: oracle, aware-oracle, ppo, ppo-spec, ppo-lag (shipped, numpy), transformer or transformer-aware (shipped, numpy; cloned from oracle / aware-oracle; --chunk), or paths to SB3 .zip models")
    ev.add_argument("--episodes", type=_positive, default=10, help="seeded episodes per cell (default 10; the paper: 200)")
    ev.add_argument("--seed", type=int, default=0, help="episode i of every cell uses seed + i (default 0)")
    ev.add_argument("--workers", type=_positive, default=min(2, os.cpu_count() or 1),
                    help="parallel worker processes (local backend; with --backend ray, the CPUs of the Ray started for the run)")
    ev.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: a process pool on this machine (default); ray: Ray tasks (pip install 'safedec-env[ray]')")
    ev.add_argument("--address", default=None,
                    help="with --backend ray: the cluster to join (default: $RAY_ADDRESS, else a local Ray of --workers CPUs)")
    ev.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its episode log (the settings must match; --episodes may grow)")
    ev.add_argument("--alpha", type=float, default=DEFAULTS["alpha"], help=f"RCD temperature alpha (default {DEFAULTS['alpha']:g})")
    ev.add_argument("--beta", type=float, default=DEFAULTS["beta"],
                    help=f"RCD weight beta (default {DEFAULTS['beta']:g}; why: docs/results.md, 'RCD beta')")
    ev.add_argument("--horizon", type=_positive, default=1, help="lookahead horizon (1 = the paper's one-step rule)")
    ev.add_argument("--margin", type=_margin, default=0.0,
                    help="robustness margin demanded of kept actions (metres), or auto[:QUANTILE] (the model's measured one-step error)")
    ev.add_argument("--keep-moving", action="store_true",
                    help="with --margin auto: while a model fault lasts, no step after which only end would be safe (where a motion is left)")
    ev.add_argument("--settled", action="store_true",
                    help="with --margin auto: the fault rule's smaller radii once a step since the fault was clean (settled_margins)")
    ev.add_argument("--swept", action="store_true",
                    help="with --margin auto: the fault rule's error sets cover each step's path, their radii measured from it (swept)")
    ev.add_argument("--kappa", type=float, default=DEFAULTS["novelty"], help=f"hcd_novel's and rcd_keep's weight per visit (default {DEFAULTS['novelty']:g})")
    ev.add_argument("--novelty-cell", type=float, nargs=2, default=[0.15, 30.0], metavar=("METRES", "DEGREES"),
                    help="hcd_novel's and rcd_keep's pose grid (default 0.15 30)")
    ev.add_argument("--sweep-modes", nargs="+", default=["rcd"], choices=["rcd", "rcd_bounded", "rcd_keep"],
                    help="the modes --beta-sweep sweeps (default rcd)")
    ev.add_argument("--chunk", type=_positive, default=1, help="a sequence policy's (transformer) chunk size: tokens decoded token by token per plan (default 1)")
    ev.add_argument("--execute", type=_positive, default=None, help="with --chunk: tokens of each chunk executed before re-decoding (default all)")
    ev.add_argument("--greedy", action="store_true", help="argmax decoding instead of sampling")
    ev.add_argument("--temperature", type=float, default=0.7, help="the oracle's logit temperature")
    ev.add_argument("--max-steps", type=_positive, default=200, help="episode step limit")
    ev.add_argument("--dynamics-noise", action="store_true", help="ablation: also run with the paper's motion noise (0.01 m, 1 deg per step)")
    ev.add_argument("--beta-sweep", metavar="B1,B2,...", help="ablation: RCD at each beta, e.g. 0,1,3,10,30")
    ev.add_argument("--trajectory-episode", type=int, default=None, help="episode of the trajectory figure (default: the first that violates unconstrained)")
    ev.add_argument("--out", default="safedec-eval", help="output directory (default ./safedec-eval)")
    ev.add_argument("--no-figures", action="store_true", help="skip the figures")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.add_argument("--video", metavar="DIR", help="also write one episode per mode as DIR/<spec>_<mode>.gif (needs imageio)")
    ev.add_argument("--video-format", choices=("gif", "mp4"), default="gif", help="with --video (mp4 needs imageio-ffmpeg)")
    return ev


def main(argv: Sequence[str]) -> int:
    """Runs ``safedec eval ARGV...``; errors propagate to the library's ``safedec`` (which reports them)."""
    return _eval(build_parser().parse_args(list(argv)))
