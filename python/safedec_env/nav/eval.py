"""The paper's experiment on SafeNav-v0: specs x decoding modes x base policies.

Every cell (spec family, decoding mode, base policy) runs the same seeded
episodes: episode ``i`` of every cell resets the env with seed ``seed + i``
(same home, target, start and spec regions) and draws its actions from the
same random stream, so the modes differ only where decoding changes a choice.

Decoding goes through the library, never around it: the env is wrapped in a
:class:`~safedec_env.wrapper.SafeDecWrapper` in the cell's mode
(``"unconstrained"``, ``"filter"``, ``"hcd"`` or ``"rcd"``), whose shield
scores every action's predicted next state with the online STL monitor, and
the base policy's logits are decoded by that shield
(:meth:`~safedec_env.wrapper.SafeDecWrapper.decide`). Satisfaction is judged
on the executed (true) trajectory by the wrapper.

>>> from safedec_env.nav.eval import wilson_interval
>>> [round(v, 3) for v in wilson_interval(8, 10)]
[0.49, 0.943]
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np

from safedec_env._core import ShieldConfig
from safedec_env.nav import runner
from safedec_env.wrapper import MODES

SPECS = ("avoid", "ordered", "no_return", "geofence")
#: ``safedec eval``'s default modes: the paper's four and our best (every mode of :data:`MODES` may be asked for).
DEFAULT_MODES = ("unconstrained", "filter", "hcd", "rcd", "hcd_novel")
#: ``aware-oracle`` is the region-aware reference planner (each spec's achievable
#: ceiling, :mod:`safedec_env.nav.envs.aware_oracle`), not a decoder's base policy.
POLICIES = ("oracle", "ppo", "aware-oracle", "ppo-spec", "ppo-lag", "transformer", "transformer-aware")
#: the sequence policies (``--chunk``): the transformers cloned from the region-blind and the region-aware planner
SEQUENCE_POLICIES = ("transformer", "transformer-aware")
#: The paper's noise ablation: 0.01 m translation and 1 degree rotation per step.
PAPER_NOISE = (0.01, math.radians(1.0))


#: The novelty term's default weight and cell (metres, degrees) as :func:`config_hash` has always written them.
_LEGACY_NOVELTY = (1.0, (0.15, 30.0))
#: Settings of ``EvalConfig.shield`` that :func:`config_hash` writes under their own (pre-ShieldConfig) names;
#: a cell's mode replaces ``mode``, ``keep_mass`` and ``bias``.
_HASHED_APART = ("alpha", "beta", "horizon", "margin", "novelty", "novelty_cell", "margins", "fault", "mode", "keep_mass", "bias")


@dataclass(frozen=True)
class EvalConfig:
    """One experiment: the Shield's settings (``shield``, an ``sd.ShieldConfig``) and what is the episodes'
    own. ``policy`` is ``"oracle"``, ``"ppo"`` (the shipped policy, numpy only) or a path to a
    stable-baselines3 ``.zip``.

    Each cell (spec, mode) runs ``shield.replace(mode=mode)`` (:meth:`cell_shield`: a preset of ``modes`` sets
    its own options afresh), the novelty term's weight and cell of ``shield`` going to the cells whose mode
    has the term: ``EvalConfig(modes=("hcd", "hcd_novel"), shield=sd.ShieldConfig(mode="hcd_novel",
    novelty=2.0))`` runs ``hcd_novel`` at weight 2 and ``hcd`` as it is.

    >>> import safedec_env as sd
    >>> config = EvalConfig(modes=("rcd", "hcd_novel"), shield=sd.ShieldConfig(beta=2.0, margin=0.01))
    >>> config.cell_shield("hcd_novel")
    ShieldConfig(mode='hcd', keep_mass=True, novelty=1.0, margin=0.01, beta=2.0)
    """

    specs: Tuple[str, ...] = SPECS
    modes: Tuple[str, ...] = DEFAULT_MODES
    policy: str = "oracle"
    episodes: int = 20
    seed: int = 0
    #: every cell's settings but its mode (RCD's beta = 1, as ``safedec eval --beta``: the 200-episode
    #: sweep in docs/results.md, "RCD beta", shows no value that keeps success and raises satisfaction)
    shield: ShieldConfig = field(default_factory=ShieldConfig)
    #: ``"auto"`` or ``"auto:Q"``: :meth:`validated` sets ``shield``'s margin (and its fault rule, unless it has
    #: one) from :func:`safedec_env.calibration.resolve_margin` on SafeNav (SafeNav's registered calibration).
    auto_margin: Optional[str] = None
    #: with ``auto_margin``: the calibrated fault rule's ``keep_moving`` (while faulted, no step after which only
    #: ``end`` would be safe, where a motion is left; docs/design/decoding.md, "Keep moving")
    keep_moving: bool = False
    #: with ``auto_margin``: the calibrated fault rule's ``settled_margins`` (smaller radii once a step of the window
    #: was clean) and ``swept`` sets (radii from each step's path); docs/design/decoding.md, "Settled margins and swept sets"
    settled: bool = False
    swept: bool = False
    greedy: bool = False
    motion_noise: Optional[Tuple[float, float]] = None
    oracle_temperature: float = 0.7
    env_kwargs: Dict[str, Any] = field(default_factory=dict)
    #: the measurement behind ``auto_margin`` (``MarginCalibration.as_dict()``), set by :meth:`validated`.
    margin_calibration: Optional[Dict[str, Any]] = None
    #: a sequence policy's chunk (tokens decoded token by token per plan) and how many of them run before the next
    chunk: int = 1
    execute: Optional[int] = None

    def cell_shield(self, mode: str) -> ShieldConfig:
        """The settings of the cells in ``mode``: ``shield`` in that mode (a preset sets its options afresh),
        with ``shield``'s novelty weight and cell where the mode has the novelty term."""
        base = self.shield.to_dict()
        cell = self.shield.replace(mode=mode, **({} if base["novelty"] is None else {"kappa": base["novelty"]}))
        if cell.to_dict()["novelty"] is None and base["novelty_cell"] is not None:
            cell = cell.replace(novelty_cell=None)
        return cell

    def as_dict(self) -> Dict[str, Any]:
        """Every field, ``shield`` as its ``to_dict()`` (what ``results.json`` holds)."""
        settings = {f.name: getattr(self, f.name) for f in fields(self)}
        return {**settings, "shield": self.shield.to_dict()}

    def validated(self) -> "EvalConfig":
        """Checks every field (the shield's settings by the core, in every cell's mode, for SafeNav's actions and
        pose); returns the config, with ``auto_margin`` resolved into ``shield``."""
        if self.auto_margin is not None:
            return self._calibrated().validated()
        rule = self.shield.to_dict()["fault"] or {}
        for option, key, flag in (("keep_moving", "keep_moving", "--keep-moving"), ("settled", "settled_margins", "--settled"),
                                  ("swept", "swept", "--swept")):
            if getattr(self, option) and not rule.get(key):
                raise ValueError(f"{option}=True sets the calibrated fault rule's {key}: it needs auto_margin "
                                 f"(safedec eval --margin auto {flag}), or give shield= a fault rule with {key}")
        bad_specs = [s for s in self.specs if s not in SPECS]
        if bad_specs or not self.specs:
            raise ValueError(f"unknown spec {bad_specs or '(none)'}; choose from {', '.join(SPECS)}")
        if not self.modes:
            raise ValueError(f"no mode to run; choose from {', '.join(MODES)}")
        if self.policy not in POLICIES:
            path = Path(self.policy)
            if path.suffix not in (".zip", ".npz"):
                raise ValueError(f"unknown policy {self.policy!r}; use one of {', '.join(POLICIES)}, a path to an SB3 model .zip "
                                 "or to a transformer's weights .npz")
            if not path.is_file():
                raise FileNotFoundError(f"policy model file {self.policy} does not exist")
        if self.chunk < 1 or (self.execute is not None and not 1 <= self.execute <= self.chunk):
            raise ValueError(f"chunk must be >= 1 and execute in 1..chunk, got chunk={self.chunk}, execute={self.execute}")
        if self.chunk > 1 and self.policy not in SEQUENCE_POLICIES and not str(self.policy).endswith(".npz"):
            raise ValueError(f"--chunk {self.chunk} needs a sequence policy ({', '.join(SEQUENCE_POLICIES)}); "
                             f"{self.policy!r} emits one action a step")
        if self.episodes < 1:
            raise ValueError(f"episodes must be at least 1, got {self.episodes}")
        if not isinstance(self.shield, ShieldConfig):
            raise TypeError(f"EvalConfig(shield=) takes an sd.ShieldConfig, got {type(self.shield).__name__}")
        n_actions, pose = _safenav_actions()
        for mode in self.modes:
            self.cell_shield(mode).validate(n_actions, pose)
        return self

    def _calibrated(self) -> "EvalConfig":
        """``auto_margin`` resolved: SafeNav's calibration (registered in ``safedec_env.calibration``) on an env
        made as the cells' are."""
        from safedec_env.calibration import resolve_margin

        env = gym.make("safedec_env/SafeNav-v0", **_env_kwargs(self))
        try:
            cal = resolve_margin(self.auto_margin, env, model=None, spec=None, state_fn=None)
        finally:
            env.close()
        print(cal.describe())
        fault = self.shield.to_dict()["fault"] is None and cal.fault_rule(keep_moving=self.keep_moving, settled=self.settled, swept=self.swept)
        shield = self.shield.replace(margin=cal.margin, **({"fault": fault} if fault else {}))
        return replace(self, shield=shield, auto_margin=None, margin_calibration=cal.as_dict())


def _env_kwargs(config: EvalConfig) -> Dict[str, Any]:
    """SafeNav's keyword arguments in every cell (but the spec)."""
    kwargs = dict(config.env_kwargs)
    if config.motion_noise is not None:
        kwargs["motion_noise"] = tuple(config.motion_noise)
    return kwargs


def _safenav_actions() -> Tuple[int, Any]:
    """SafeNav's action count and the pose its unicycle declares (what the core checks a config against)."""
    from safedec_env._core import Unicycle
    from safedec_env.nav.envs.actions import ACTIONS

    model = Unicycle(actions=ACTIONS)
    return model.n_actions, model.pose


def wilson_interval(successes: int, n: int, z: float = 1.96) -> Tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # the interval holds p exactly; rounding may put a bound a last bit on the wrong side of it (6/6: hi < 1)
    return (min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)))


# --- base policies ---------------------------------------------------------------


def make_policy(config: EvalConfig, env: Any) -> Any:
    """An object with ``logits(obs) -> (A,)`` and ``reset(seed)`` for the env."""
    if config.policy == "oracle":
        from safedec_env.nav.envs.oracle import OraclePolicy

        return OraclePolicy(env, temperature=config.oracle_temperature)
    if config.policy == "aware-oracle":
        from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy

        return AwareOraclePolicy(env, temperature=config.oracle_temperature)
    from safedec_env.nav.policies import load_policy, load_shipped_policy

    if config.policy == "ppo":
        return load_shipped_policy()
    if config.policy in ("ppo-spec", "ppo-lag"):  # spec-aware: reads the features of the shielded env it acts in
        from safedec_env.nav.training.spec_vector import SpecPolicy

        return SpecPolicy.load(config.policy, env)
    if config.policy in SEQUENCE_POLICIES or str(config.policy).endswith(".npz"):  # a transformer's weights
        from safedec_env.nav.transformer import load_transformer

        return load_transformer(config.policy, env)
    # An SB3 zip (PPO, A2C, MaskablePPO), with the VecNormalize stats saved beside it.
    return load_policy(config.policy)


# --- one episode -----------------------------------------------------------------


@dataclass
class Episode:
    spec: str
    mode: str
    policy: str
    index: int
    seed: int
    success: bool
    satisfied: bool
    robustness: float
    length: int
    interventions: int
    dead_ends: int
    overhead_seconds: float
    trajectory: Optional[List[List[float]]] = None


#: CPU time of the calling thread: the decoding overhead is what decoding costs, not
#: what a busy machine's other processes add to the wall clock meanwhile.
_clock = time.thread_time


class _StepTimer(gym.Wrapper):
    """Accumulates the CPU time spent in the inner env's ``step`` (to separate the
    env's own cost from the wrapper's)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.seconds = 0.0

    def step(self, action):
        start = _clock()
        out = self.env.step(action)
        self.seconds += _clock() - start
        return out


def make_env(config: EvalConfig, spec: str, mode: str, **wrapper: Any) -> Tuple[Any, _StepTimer]:
    """SafeNav with ``spec``'s random regions, shielded in ``mode`` by the wrapper (``wrapper``: more of its
    arguments, e.g. ``dynamics="simulate"`` for ``scripts/exact_lookahead.py``)."""
    import safedec_env  # noqa: F401  (registers SafeNav-v0)
    from safedec_env.wrapper import SafeDecWrapper

    timer = _StepTimer(gym.make("safedec_env/SafeNav-v0", spec=spec, **_env_kwargs(config)))
    return SafeDecWrapper(timer, spec="env", config=config.cell_shield(mode), **wrapper), timer


#: Decisions whose uniforms are drawn at once (another block when an episode uses them up).
_DRAW_BLOCK = 128


def run_episode(
    config: EvalConfig,
    spec: str,
    mode: str,
    index: int,
    keep_trajectory: bool = False,
    env: Optional[Tuple[Any, _StepTimer]] = None,
) -> Episode:
    """Runs episode ``index`` of cell (spec, mode); ``env`` reuses a ``make_env(config, spec, mode)`` pair."""
    env, timer = env or make_env(config, spec, mode)
    if env.mode != mode:
        raise ValueError(f"run_episode(mode={mode!r}) got an env shielded in mode {env.mode!r}")
    seed = config.seed + index
    policy = make_policy(config, env)
    if getattr(policy, "next_token_logits", None) is not None:
        return _sequence_episode(config, spec, mode, index, env, timer, policy, keep_trajectory)
    policy.reset(seed)
    obs, info = env.reset(seed=seed)
    # The decoding stream depends on the episode, not the mode: paired comparisons.
    rng = np.random.default_rng([config.seed, index])
    # drawn ahead in blocks: the same uniforms, in the same order, as drawing three per step
    draws, row = rng.random((_DRAW_BLOCK, 3)), 0
    overhead = 0.0
    interventions = dead_ends = length = 0
    trajectory = [env.unwrapped.safedec_state().tolist()] if keep_trajectory else None
    done = False
    while not done:
        logits = np.asarray(policy.logits(obs), dtype=np.float64)
        start = _clock()
        if row == _DRAW_BLOCK:
            draws, row = rng.random((_DRAW_BLOCK, 3)), 0
        decision = env.decide(logits, greedy=config.greedy, uniforms=draws[row])
        row += 1
        timer.seconds = 0.0
        obs, _, terminated, truncated, info = env.step(decision.action)
        # Decoding plus the wrapper's scoring: everything but the env's own step.
        overhead += _clock() - start - timer.seconds
        done = terminated or truncated
        length += 1
        interventions += int(decision.intervened)
        dead_ends += int(decision.dead_end)
        if trajectory is not None:
            trajectory.append(env.unwrapped.safedec_state().tolist())
    safedec = info["safedec"]
    return Episode(
        spec=spec,
        mode=mode,
        policy=config.policy,
        index=index,
        seed=seed,
        success=bool(info.get("success", False)),
        satisfied=bool(safedec["satisfied"]),
        robustness=float(safedec["trajectory_robustness"]),
        length=length,
        interventions=interventions,
        dead_ends=dead_ends,
        overhead_seconds=overhead,
        trajectory=trajectory,
    )


def _sequence_episode(config: EvalConfig, spec: str, mode: str, index: int, env: Any, timer: _StepTimer, policy: Any,
                      keep_trajectory: bool) -> Episode:
    """An episode of a sequence policy: the library's loop (:func:`safedec_env.run_sequence_episode`, its chunks
    decoded token by token), whose counts this records. An executed token is an intervention when decoding changed
    it in its plan or the shield replaced it at execution. The overhead includes the policy's forward passes for
    the chunk (they run inside the decoder)."""
    from safedec_env.sequence import run_sequence_episode

    seed = config.seed + index
    draws = None if config.greedy else int(np.random.SeedSequence([config.seed, index]).generate_state(1)[0])
    timer.seconds = 0.0
    trajectory: Optional[List[List[float]]] = None
    on_step = None
    if keep_trajectory:
        trajectory = []
        on_step = lambda record: trajectory.append(env.unwrapped.safedec_state().tolist())  # noqa: E731  (reset, steps)
    result = run_sequence_episode(env, policy, config.chunk, config.execute, seed=seed, sample_seed=draws,
                                  on_step=on_step)
    info = result["info"]
    safedec = info["safedec"]
    return Episode(spec=spec, mode=mode, policy=config.policy, index=index, seed=seed,
                   success=bool(info.get("success", False)), satisfied=bool(safedec["satisfied"]),
                   robustness=float(safedec["trajectory_robustness"]), length=result["steps"],
                   interventions=result["interventions"], dead_ends=result["dead_ends"],
                   overhead_seconds=result["seconds"] - timer.seconds, trajectory=trajectory)


def shipped_weights(policy: str) -> Optional[Path]:
    """The weights file a learned policy of :data:`POLICIES` loads (None for the planners)."""
    from safedec_env.nav.policies import SHIPPED_POLICY_PATH
    from safedec_env.nav.training.spec_vector import SPEC_POLICY_PATHS
    from safedec_env.nav.transformer import SHIPPED_TRANSFORMERS

    return {"ppo": SHIPPED_POLICY_PATH, **SPEC_POLICY_PATHS, **SHIPPED_TRANSFORMERS}.get(policy)


def config_hash(config: EvalConfig) -> str:
    """The hash of everything that decides an episode's outcome besides its
    (spec, mode, index): every field of the config except ``specs``, ``modes``
    and ``episodes`` (episode ``i`` of a cell does not depend on which other
    cells run, nor on how many episodes), plus the bytes of the policy's weights (a file, or a
    learned policy's shipped ones).
    So a resumed run may change ``--episodes`` (it is extended or cut), and
    an ablation's cell that repeats a main cell shares its episodes. The
    package's version is in the hash; code changes within a version are not.

    The shield's settings are written as they were before ``EvalConfig`` held an ``sd.ShieldConfig``
    (``alpha``, ``beta``, ``horizon``, ``margin``, ``kappa``, ``novelty_cell``, ``margins``, ``fault``), any other
    setting only when it is not the default: a run made before keeps its hash, so ``--resume`` still finds it."""
    from safedec_env import __version__

    settings = {f.name: getattr(config, f.name) for f in fields(config) if f.name not in ("specs", "modes", "episodes")}
    settings.update(_hashed_shield(settings.pop("shield")))
    if settings["auto_margin"] is None:
        settings.pop("auto_margin")
    for option in ("keep_moving", "settled", "swept"):
        if not settings[option]:  # resolved into the fault rule (hashed with the shield) or off
            settings.pop(option)
    if settings["chunk"] == 1 and settings["execute"] is None:  # a one-action policy's episodes keep their hash
        settings.pop("chunk"), settings.pop("execute")
    # Another release may decide an episode differently: never mix them.
    settings["safedec_env"] = __version__
    weights = shipped_weights(config.policy) if config.policy in POLICIES else Path(config.policy)
    if weights is not None and weights.is_file():  # new weights under an old name are new episodes
        settings["policy_sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    text = json.dumps(settings, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _hashed_shield(shield: ShieldConfig) -> Dict[str, Any]:
    """The shared settings of :func:`config_hash`: the former fields by their names, the rest if not the default."""
    given, defaults = shield.to_dict(), ShieldConfig().to_dict()
    fault = given["fault"]
    out = {name: given[name] for name in ("alpha", "beta", "horizon", "margin", "margins")}
    out.update(
        kappa=_LEGACY_NOVELTY[0] if given["novelty"] is None else given["novelty"],
        novelty_cell=_LEGACY_NOVELTY[1] if given["novelty_cell"] is None else given["novelty_cell"],
        fault=None if fault is None else (fault["window"], fault["thresholds"], fault["margins"]),
    )
    out.update((f"shield.{name}", value) for name, value in given.items()
               if name not in _HASHED_APART and value != defaults[name])
    return out


def episode_task(config: EvalConfig, spec: str, mode: str, index: int) -> Episode:
    """Runs one episode with this worker's env for (config, spec, mode) (a task of :mod:`~safedec_env.nav.runner`)."""
    key = (json.dumps(config.as_dict(), sort_keys=True, default=repr), spec, mode)
    env = runner.cached_env(key, lambda: make_env(config, spec, mode), lambda pair: pair[0].close())
    return run_episode(config, spec, mode, index, env=env)


# --- cells -----------------------------------------------------------------------


@dataclass
class Cell:
    """Aggregates of one (spec, mode, policy) cell, as in the paper's tables."""

    spec: str
    mode: str
    policy: str
    episodes: int
    satisfaction: float
    satisfaction_ci: Tuple[float, float]
    success: float
    success_ci: Tuple[float, float]
    intervention_rate: float
    dead_end_rate: float
    episodes_with_dead_end: int
    mean_length: float
    mean_robustness: float
    overhead_us_per_step: float

    @staticmethod
    def of(episodes: Sequence[Episode]) -> "Cell":
        first = episodes[0]
        n = len(episodes)
        steps = sum(e.length for e in episodes)
        sat = sum(e.satisfied for e in episodes)
        succ = sum(e.success for e in episodes)
        finite = [e.robustness for e in episodes if math.isfinite(e.robustness)]
        return Cell(
            spec=first.spec,
            mode=first.mode,
            policy=first.policy,
            episodes=n,
            satisfaction=sat / n,
            satisfaction_ci=wilson_interval(sat, n),
            success=succ / n,
            success_ci=wilson_interval(succ, n),
            intervention_rate=sum(e.interventions for e in episodes) / max(steps, 1),
            dead_end_rate=sum(e.dead_ends for e in episodes) / max(steps, 1),
            episodes_with_dead_end=sum(e.dead_ends > 0 for e in episodes),
            mean_length=steps / n,
            mean_robustness=float(np.mean(finite)) if finite else float("nan"),
            overhead_us_per_step=1e6 * sum(e.overhead_seconds for e in episodes) / max(steps, 1),
        )


def run(
    config: EvalConfig,
    workers: int = 1,
    progress: bool = True,
    *,
    backend: Any = "local",
    address: Optional[str] = None,
    log: Any = None,
) -> Tuple[List[Cell], List[Episode]]:
    """Runs every cell of ``config``; returns the cells and every episode.

    ``backend``: ``"local"`` (``workers`` processes; 1 = this process),
    ``"ray"`` (a Ray cluster at ``address`` / ``RAY_ADDRESS``, else a local
    Ray of ``workers`` CPUs), or a backend of :mod:`safedec_env.nav.runner`, kept
    open by the caller across runs. Every episode is a task; the results do
    not depend on the backend, the workers or the order episodes finish in.

    ``log``: an :class:`~safedec_env.nav.runner.EpisodeLog` (or its path). Each
    finished episode is appended to it at once; episodes it already holds for
    this configuration are not run again; the cells are then computed from
    the log as read back from disk.
    """
    config = config.validated()
    keys = [(spec, mode, i) for spec in config.specs for mode in config.modes for i in range(config.episodes)]
    book = runner.EpisodeLog(log, Episode) if isinstance(log, (str, Path)) else log
    digest = config_hash(config)
    done: Dict[Tuple[str, str, int], Episode] = book.episodes(digest) if book is not None else {}
    todo = [(config, *key) for key in keys if key not in done]
    bar = _progress(total=len(keys), enabled=progress)
    bar.update(len(keys) - len(todo))

    def finished(key: Tuple[str, str, int], episode: Episode) -> None:
        done[key] = episode
        if book is not None:
            book.append(digest, episode)
        bar.update(1)

    owned = isinstance(backend, str)
    pool = runner.make_backend(backend, workers, address) if owned else backend
    try:
        if todo:
            runner.run_tasks(pool, todo, finished, fn=episode_task)
    finally:
        bar.close()
        if book is not None:
            book.close()
        if owned:
            pool.close()
    if book is not None:
        # The tables are what is on disk: a resumed run and an uninterrupted
        # one are built from the same records.
        done = book.episodes(digest)
        missing = [key for key in keys if key not in done]
        if missing:
            raise RuntimeError(f"{len(missing)} episodes are missing from {book.path} after the run, e.g. {missing[0]}")
    episodes = [done[key] for key in keys]
    cells = [Cell.of([e for e in episodes if e.spec == spec and e.mode == mode]) for spec in config.specs for mode in config.modes]
    return cells, episodes


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return _NoBar()
    return tqdm(total=total, unit="ep", desc="safedec eval", dynamic_ncols=True)


# --- output ----------------------------------------------------------------------


def table(cells: Sequence[Cell], policies: Optional[Sequence[str]] = None) -> str:
    """The paper's layout: rows spec x decoding, a column per base policy with
    ``STL sat % / success %``."""
    policies = list(policies or dict.fromkeys(c.policy for c in cells))
    by_key = {(c.spec, c.mode, c.policy): c for c in cells}
    specs = list(dict.fromkeys(c.spec for c in cells))
    modes = list(dict.fromkeys(c.mode for c in cells))
    header = ["spec", "decoding"] + [f"{Path(p).stem} St / SR" for p in policies]
    rows = [header]
    for spec in specs:
        for mode in modes:
            row = [spec, mode]
            for p in policies:
                c = by_key.get((spec, mode, p))
                row.append("-" if c is None else f"{100 * c.satisfaction:5.1f} / {100 * c.success:5.1f}")
            rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def details(cells: Sequence[Cell]) -> str:
    """Every metric of each cell: the rates with their Wilson 95 % intervals,
    interventions and dead ends per step, mean length and robustness, and the
    decoding overhead per step."""
    lines = [f"{'spec':<10} {'decoding':<14} {'policy':<8} {'St % [95% CI]':<20} {'SR % [95% CI]':<20} {'interv.':>7} {'dead':>6} {'len':>6} {'rho':>7} {'us/step':>8}"]
    for c in cells:
        st = f"{100 * c.satisfaction:.1f} [{100 * c.satisfaction_ci[0]:.0f},{100 * c.satisfaction_ci[1]:.0f}]"
        sr = f"{100 * c.success:.1f} [{100 * c.success_ci[0]:.0f},{100 * c.success_ci[1]:.0f}]"
        lines.append(f"{c.spec:<10} {c.mode:<14} {Path(c.policy).stem:<8} {st:<20} {sr:<20} {c.intervention_rate:7.3f} "
                     f"{c.dead_end_rate:6.3f} {c.mean_length:6.1f} {c.mean_robustness:7.2f} {c.overhead_us_per_step:8.1f}")
    return "\n".join(lines)


def write_outputs(out_dir: Path, config: EvalConfig, cells: Sequence[Cell], episodes: Sequence[Episode], name: str = "results") -> Dict[str, Path]:
    """Writes ``<name>.csv`` (a row per cell), ``<name>.json`` (config,
    machine, cells, episodes) and ``<name>.txt`` (the table, then every
    metric of each cell)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out_dir / f"{name}.csv", "json": out_dir / f"{name}.json", "table": out_dir / f"{name}.txt"}
    rows = [asdict(c) for c in cells]
    with paths["csv"].open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v[0]:.4f}-{v[1]:.4f}" if isinstance(v, tuple) else v) for k, v in row.items()})
    payload = {
        "config": config.as_dict(),
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()},
        "cells": rows,
        "episodes": [{k: v for k, v in asdict(e).items() if k != "trajectory"} for e in episodes],
    }
    paths["json"].write_text(json.dumps(payload, indent=1, default=float))
    paths["table"].write_text(table(cells) + "\n\n" + details(cells) + "\n")
    return paths


# --- figures and ablations ---------------------------------------------------------


def trajectory_panels(config: EvalConfig, index: int = 0, modes: Sequence[str] = ("unconstrained", "hcd", "rcd")) -> List[Dict[str, Any]]:
    """Runs episode ``index`` of each spec under ``modes`` (same home, seed
    and regions) and returns the panels of :func:`plots.trajectories_figure`."""
    panels = []
    for spec in config.specs:
        runs, outcomes = {}, {}
        for mode in modes:
            env, timer = make_env(config, spec, mode)
            episode = run_episode(config, spec, mode, index, keep_trajectory=True, env=(env, timer))
            runs[mode] = episode.trajectory
            outcomes[mode] = f"({'sat' if episode.satisfied else 'VIOLATED'}, {'success' if episode.success else 'fail'})"
            if mode != modes[-1]:
                env.close()
        u = env.unwrapped
        from safedec_env.nav.plots import region_roles

        panels.append(
            {
                "title": f"{spec}: {u.target_name}, episode {index} of the table (seed {config.seed + index})",
                "home": u.home,
                "regions": u.regions,
                "roles": region_roles(u.spec_name, u.spec_roles),
                "target": u.home.targets[u.target_name].position,
                "runs": runs,
                "outcomes": outcomes,
            }
        )
        env.close()
    return panels


def beta_sweep(config: EvalConfig, betas: Sequence[float], workers: int = 1, progress: bool = True,
               mode: str = "rcd", **run_options: Any) -> Tuple[List[Cell], Dict[str, Dict[str, List[float]]]]:
    """``mode`` (``rcd``, ``rcd_bounded`` or ``rcd_keep``) at each beta; returns the cells and the series for the sweep figure.
    ``run_options`` (``backend``, ``address``, ``log``) go to :func:`run`."""
    cells: List[Cell] = []
    series: Dict[str, Dict[str, List[float]]] = {s: {"satisfaction": [], "success": []} for s in config.specs}
    for beta in betas:
        swept = replace(config, modes=(mode,), shield=config.shield.replace(beta=float(beta)))
        got, _ = run(swept, workers=workers, progress=progress, **run_options)
        for c in got:
            c.mode = f"{mode} beta={beta:g}"
            series[c.spec]["satisfaction"].append(c.satisfaction)
            series[c.spec]["success"].append(c.success)
        cells.extend(got)
    return cells, series


def find_trajectory_index(config: EvalConfig, tries: int = 30) -> int:
    """An episode of the table (one of its ``config.episodes``, at most ``tries`` looked at) that shows
    decoding at work: the unconstrained run violates the first spec while HCD satisfies it and succeeds
    (failing that, the first violating episode; failing that, 0)."""
    spec = config.specs[0]
    envs = {mode: make_env(config, spec, mode) for mode in ("unconstrained", "hcd")}
    fallback = None
    try:
        for index in range(min(tries, config.episodes)):
            if run_episode(config, spec, "unconstrained", index, env=envs["unconstrained"]).satisfied:
                continue
            fallback = index if fallback is None else fallback
            hcd = run_episode(config, spec, "hcd", index, env=envs["hcd"])
            if hcd.satisfied and hcd.success:
                return index
    finally:
        for env, _ in envs.values():
            env.close()
    return 0 if fallback is None else fallback
