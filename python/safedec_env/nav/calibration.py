"""SafeNav's ``margin="auto"``: one instance of the library's calibration (``safedec_env.calibration``).

HCD's guarantee is made on the model's prediction of each primitive; the
simulated base ends a move a few millimetres elsewhere. The spec's
predicates over the position are distances to regions, which change by at
most the position error (they are 1-Lipschitz in ``(x, y)``), so an action
whose predicted robustness is ``>= e`` keeps ``r >= 0`` on the simulator
whenever the position error of that step is ``<= e``. ``safenav_calibration``
(SafeNav's entry of ``safedec_env.calibration.ENV_CALIBRATIONS``, reached through
``resolve_margin`` like any env's) measures that error on the env, step by step against the model's prediction
from the same (true) state, and sets the margin to a high quantile of it.

The sample: the shortest-path oracle (the base policy that hugs nothing and
collides rarely) on SafeNav episodes with seeds ``CALIBRATION_SEED + i``, far
from the evaluation seeds, every executed step except ``end`` (which does not
move), until ``samples`` steps are collected. The quantile, the number of
samples and the error statistics are kept with the margin
(:class:`MarginCalibration`), printed by ``safedec eval --margin auto`` and
written to ``results.json``'s config; the coverage on a second, disjoint
sample is how often the guarantee holds step-wise.

**Per action.** The error depends on the primitive: a turn in place ends
within 2.3 mm of its prediction, a 25 cm move within 12.8 mm, and ``end``
does not move at all. So each action's quantile is measured too (actions
that are mirror images, the same ``|forward|``, ``|lateral|`` and
``|turn|``, share one sample; no-op actions get 0, their prediction is the
state itself): twice it is the fault rule's detection threshold. They are
not used as margins (``Shield(margins=)`` could): with ``end``'s margin 0
it becomes the only safe action once the clamped robustness is within a
move's margin (``docs/design/decoding.md``); ``margin`` stays the pooled quantile.

**The model** is the one ``SafeDecWrapper`` predicts SafeNav with by default: the unicycle with the
base's footprint among the episode's walls and furniture (``safedec_footprint``,
``safedec_contact_friction``, ``safedec_obstacles``), which stops a move at a wall and slides it along.

**Model faults.** The margin holds while the model describes the
motion. In contact it does so less well: after a fault a move ends up to
58 mm from its prediction and a turn up to 77 mm (on the base without its
bumper and with the plain unicycle, 32 and 17 cm; ``docs/training.md``, "Session 17"). The shield sees this
on the executed trajectory (the executed action's error exceeded
``FAULT_FACTOR`` times its action's quantile) and then, for
``FAULT_WINDOW`` decisions, scores each action by the worst case over its
fault error set, whose radius is the same quantile of the errors in the
steps that follow such a fault, measured on a random walk over the
non-ending primitives (which touches obstacles far more often than the
oracle), seeds ``FAULT_SEED + i``, and checked on a disjoint random walk
(``FAULT_COVERAGE_SEED``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np

from safedec_env.wiring import dynamics_model, episode_obstacles
from safedec_env.calibration import (
    CALIBRATION_SEED,
    COVERAGE_SEED,
    DEFAULT_QUANTILE,
    DEFAULT_SAMPLES,
    MeasuredMargin,
)

__all__ = ["MarginCalibration", "safenav_calibration", "one_step_errors", "fault_errors", "fault_steps", "per_action_quantile",
           "DEFAULT_QUANTILE"]

#: seeds of the random walks that measure the errors after a model fault, and of their held-out check
FAULT_SEED = 70_000
FAULT_COVERAGE_SEED = 80_000
#: random-walk steps per fault measurement (about a fifth of them follow a fault)
FAULT_STEPS = 6000
#: decisions a detected fault lasts: after a fault, PPO's next step exceeds its margin with
#: probability 0.80, falling to 0.31 ten steps later and flat after that (9578 steps on seeds
#: 50000..50049, docs/results.md, "Beyond the paper"); each new fault restarts the window
FAULT_WINDOW = 10
#: a fault is an executed step whose error exceeds FAULT_FACTOR x its action's margin: free motion
#: never came near (its largest error over the 6000 calibration and held-out steps is 1.002 x the
#: margin, and a turn errs by a fixed 2.32 mm from some headings, exactly at its margin), contact
#: mostly far beyond (306 of the 334 faults in 9578 steps of PPO under hcd_novel, seeds 50000..50049, are collisions)
FAULT_FACTOR = 2.0


@dataclass(frozen=True)
class MarginCalibration(MeasuredMargin):
    """A margin and the measurement it came from (errors in metres; the coverage is on a held-out sample of
    ``coverage_samples`` oracle steps)."""

    #: per action: the quantile of that action's errors (0 for no-ops), and the held-out coverage of these
    action_margins: Tuple[float, ...] = ()
    action_coverage: float = math.nan
    #: the fault rule: window (decisions) and per-action margins, their sample and held-out coverage
    fault_window: int = 0
    fault_thresholds: Tuple[float, ...] = ()
    fault_margins: Tuple[float, ...] = ()
    fault_samples: int = 0
    fault_coverage: float = math.nan
    fault_coverage_samples: int = 0
    #: the fault rule's options (docs/design/decoding.md, "Settled margins and swept sets"): per action, the same
    #: quantile of the errors after a clean step of the window (``settled``; the first decision keeps
    #: ``fault_margins``), and of the distances from each step's path (``swept``, and both), with the held-out
    #: coverages (``first``: ``fault_margins`` at the window's first decision)
    fault_settled_margins: Tuple[float, ...] = ()
    fault_swept_margins: Tuple[float, ...] = ()
    fault_swept_settled_margins: Tuple[float, ...] = ()
    fault_option_coverage: Dict[str, float] = field(default_factory=dict)

    @property
    def fault(self) -> Optional[Tuple[int, Tuple[float, ...], Tuple[float, ...]]]:
        """``Shield(fault=...)``: ``(window, thresholds, margins)``, or None without a fault measurement."""
        return (self.fault_window, self.fault_thresholds, self.fault_margins) if self.fault_window > 0 else None

    def fault_rule(self, keep_moving: bool = False, settled: bool = False, swept: bool = False) -> Optional[Dict[str, Any]]:
        """:attr:`fault` as ``Shield(fault=)``'s dict with its options (docs/design/decoding.md, "Keep moving",
        "Settled margins and swept sets"): ``settled`` radii after a clean step of the window, ``swept`` sets
        measured from each step's path; or None without a fault measurement."""
        if self.fault_window <= 0:
            return None
        first = self.fault_swept_margins if swept else self.fault_margins
        rest = (self.fault_swept_settled_margins if swept else self.fault_settled_margins) if settled else None
        rule: Dict[str, Any] = {"window": self.fault_window, "thresholds": list(self.fault_thresholds), "margins": list(first)}
        if rest is not None:
            rule["settled_margins"] = list(rest)
        if swept:
            rule["swept"] = True
        if keep_moving:
            rule["keep_moving"] = True
        return rule

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        text = (
            f"margin auto: {1000 * self.margin:.2f} mm = the {self.quantile:g} quantile of the unicycle's one-step "
            f"position error over {self.samples} SafeNav steps (mean {1000 * self.mean_error:.2f} mm, max "
            f"{1000 * self.max_error:.2f} mm); on {self.coverage_samples} held-out steps the error is within the "
            f"margin {100 * self.coverage:.2f} % of the time"
        )
        mm = lambda v: "/".join(f"{1000 * m:.2f}" for m in v)  # noqa: E731
        if self.action_margins:
            text += (f"\n  per action: {mm(self.action_margins)} mm (held-out coverage {100 * self.action_coverage:.2f} %; "
                     f"Shield(margins=) takes them, margin auto does not)")
        if self.fault_window:
            text += (f"\n  after a model fault (an error above {mm(self.fault_thresholds)} mm), for "
                     f"{self.fault_window} decisions the worst case within {mm(self.fault_margins)} mm "
                     f"({self.fault_samples} random-walk steps; held-out coverage {100 * self.fault_coverage:.2f} % "
                     f"of {self.fault_coverage_samples})")
            if self.fault_settled_margins:
                text += (f"\n  options: settled {mm(self.fault_settled_margins)} mm after a clean step, swept "
                         f"{mm(self.fault_swept_margins)} mm, both {mm(self.fault_swept_settled_margins)} mm after a clean "
                         "step (held-out coverage " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in self.fault_option_coverage.items()) + ")")
        return text


def one_step_errors(samples: int, seed: int, env_kwargs: Optional[Mapping[str, Any]] = None,
                    motion_noise: Optional[Tuple[float, float]] = None) -> np.ndarray:
    """Position errors (metres) of the unicycle's prediction against the executed SafeNav step."""
    return _oracle_errors(samples, seed, env_kwargs, motion_noise)[0]


def _oracle_errors(samples: int, seed: int, env_kwargs: Optional[Mapping[str, Any]] = None,
                   motion_noise: Optional[Tuple[float, float]] = None) -> Tuple[np.ndarray, np.ndarray]:
    """(errors, actions) of the oracle's executed steps other than ``end``."""
    from safedec_env.nav.envs.oracle import OraclePolicy

    env = _safenav(env_kwargs, motion_noise)
    try:
        u = env.unwrapped
        base = dynamics_model(u, None, u.action_space.n, 0)
        end = base.action_index("end")
        policy = OraclePolicy(env)
        errors, actions = [], []
        episode = 0
        while len(errors) < samples:
            policy.reset(seed + episode)
            env.reset(seed=seed + episode)
            model = _in_scene(u, base)
            episode += 1
            done = False
            while not done and len(errors) < samples:
                state = np.asarray(u.safedec_state(), dtype=np.float64)
                action = policy.act()
                predicted = np.asarray(model.predict(state))[action]
                _, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                if action != end:
                    true = np.asarray(u.safedec_state(), dtype=np.float64)
                    errors.append(math.hypot(true[0] - predicted[0], true[1] - predicted[1]))
                    actions.append(action)
        return np.asarray(errors), np.asarray(actions, dtype=np.int64)
    finally:
        env.close()


def fault_errors(steps: int, seed: int, thresholds: np.ndarray, window: int,
                 env_kwargs: Optional[Mapping[str, Any]] = None,
                 motion_noise: Optional[Tuple[float, float]] = None) -> Tuple[np.ndarray, np.ndarray]:
    """(errors, actions) of the random-walk steps taken within ``window`` decisions of a model
    fault (an executed step whose error exceeded its action's entry of ``thresholds``), the way
    the shield's fault rule sees them; ``steps`` random-walk steps in all."""
    sample = fault_steps(steps, seed, thresholds, window, env_kwargs, motion_noise)
    return sample["errors"], sample["actions"]


def fault_steps(steps: int, seed: int, thresholds: np.ndarray, window: int,
                env_kwargs: Optional[Mapping[str, Any]] = None,
                motion_noise: Optional[Tuple[float, float]] = None) -> Dict[str, np.ndarray]:
    """:func:`fault_errors`' steps with what the rule's options read: ``errors`` (from the prediction),
    ``swept`` (from the path between the committed position and the prediction), ``actions`` and
    ``settled`` (a clean step came since the last fault: the window's second decision or later)."""
    env = _safenav(env_kwargs, motion_noise)
    try:
        u = env.unwrapped
        base = dynamics_model(u, None, u.action_space.n, 0)
        moves = [a for a in range(base.n_actions) if a not in base.no_op_actions]
        rng = np.random.default_rng(seed)
        rows = []
        taken = episode = 0
        while taken < steps:
            env.reset(seed=seed + episode)
            model = _in_scene(u, base)
            episode += 1
            remaining = 0
            done = False
            while not done and taken < steps:
                state = np.asarray(u.safedec_state(), dtype=np.float64)
                action = int(moves[rng.integers(len(moves))])
                predicted = np.asarray(model.predict(state))[action]
                _, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                taken += 1
                true = np.asarray(u.safedec_state(), dtype=np.float64)
                error = math.hypot(true[0] - predicted[0], true[1] - predicted[1])
                if remaining > 0:
                    rows.append((error, _distance_to_segment(true[:2], state[:2], predicted[:2]), action, remaining < window))
                remaining = window if error > thresholds[action] else max(remaining - 1, 0)
        columns = list(zip(*rows)) if rows else [(), (), (), ()]
        return {"errors": np.asarray(columns[0], dtype=np.float64), "swept": np.asarray(columns[1], dtype=np.float64),
                "actions": np.asarray(columns[2], dtype=np.int64), "settled": np.asarray(columns[3], dtype=bool)}
    finally:
        env.close()


def _in_scene(u: Any, model: Any) -> Any:
    """``model`` (SafeDecWrapper's default for SafeNav, from ``dynamics_model``) among this episode's obstacles,
    as the shield predicts with it: what the calibration measures the errors of."""
    obstacles = episode_obstacles(u, model)
    return model if obstacles is None else model.with_obstacles(obstacles)


def _distance_to_segment(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    length = float(d @ d)
    t = 0.0 if length == 0.0 else min(1.0, max(0.0, float((point - a) @ d) / length))
    return float(np.linalg.norm(point - (a + t * d)))


def _classes(table: Any) -> list:
    """Actions grouped by (|forward|, |lateral|, |turn|): mirror images share an error sample."""
    key = lambda a: (abs(a["forward"]), abs(a.get("lateral", 0.0)), abs(a["turn"]))  # noqa: E731
    groups: Dict[Any, list] = {}
    for i, a in enumerate(table):
        groups.setdefault(key(a), []).append(i)
    return list(groups.values())


def per_action_quantile(errors: np.ndarray, actions: np.ndarray, table: Any, quantile: float,
                        fallback: float) -> Tuple[float, ...]:
    """The ``quantile`` of each action class's errors (0 for no-ops; ``fallback`` for a class
    with no sample)."""
    out = [0.0] * len(table)
    from safedec_env._core import Unicycle

    no_ops = Unicycle(actions=table).no_op_actions
    for group in _classes(table):
        if group[0] in no_ops:
            continue
        sample = errors[np.isin(actions, group)]
        value = float(np.quantile(sample, quantile, method="inverted_cdf")) if len(sample) else fallback
        for a in group:
            out[a] = value
    return tuple(out)


def _coverage(errors: np.ndarray, actions: np.ndarray, margins: Tuple[float, ...]) -> float:
    return float(np.mean(errors <= np.asarray(margins)[actions])) if len(errors) else math.nan


def _freeze(kwargs: Optional[Mapping[str, Any]]) -> Tuple[Tuple[str, Any], ...]:
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in (kwargs or {}).items()))


@lru_cache(maxsize=8)
def _calibrate(quantile: float, samples: int, frozen_kwargs: Tuple[Tuple[str, Any], ...],
               motion_noise: Optional[Tuple[float, float]]) -> MarginCalibration:
    kwargs = dict(frozen_kwargs)
    errors, actions = _oracle_errors(samples, CALIBRATION_SEED, kwargs, motion_noise)
    # the smallest sample value with at least `quantile` of the sample at or below it
    margin = float(np.quantile(errors, quantile, method="inverted_cdf"))
    held_out, held_actions = _oracle_errors(samples, COVERAGE_SEED, kwargs, motion_noise)
    probe = _safenav(kwargs, motion_noise)
    table = probe.unwrapped.action_table
    probe.close()
    action_margins = per_action_quantile(errors, actions, table, quantile, margin)
    thresholds = tuple(FAULT_FACTOR * m for m in action_margins)
    detect = np.asarray(thresholds)
    fit = fault_steps(FAULT_STEPS, FAULT_SEED, detect, FAULT_WINDOW, kwargs, motion_noise)
    held = fault_steps(FAULT_STEPS, FAULT_COVERAGE_SEED, detect, FAULT_WINDOW, kwargs, motion_noise)
    f_err, f_act, f_held, f_held_act = fit["errors"], fit["actions"], held["errors"], held["actions"]
    fallback = float(f_err.max()) if len(f_err) else margin
    fault_margins = per_action_quantile(f_err, f_act, table, quantile, fallback)
    options: Dict[str, Tuple[float, ...]] = {}
    option_coverage: Dict[str, float] = {
        "first": _coverage(f_held[~held["settled"]], f_held_act[~held["settled"]], fault_margins)}
    for column, name in (("errors", "settled"), ("swept", "swept"), ("swept", "swept_settled")):
        keep = fit["settled"] if name.endswith("settled") else np.ones(len(f_act), bool)
        held_keep = held["settled"] if name.endswith("settled") else np.ones(len(f_held_act), bool)
        options[name] = per_action_quantile(fit[column][keep], f_act[keep], table, quantile, fallback)
        option_coverage[name] = _coverage(held[column][held_keep], f_held_act[held_keep], options[name])
    return MarginCalibration(
        margin=margin,
        quantile=quantile,
        samples=len(errors),
        mean_error=float(errors.mean()),
        max_error=float(errors.max()),
        coverage=float(np.mean(held_out <= margin)),
        coverage_samples=len(held_out),
        action_margins=action_margins,
        action_coverage=_coverage(held_out, held_actions, action_margins),
        fault_window=FAULT_WINDOW,
        fault_thresholds=thresholds,
        fault_margins=fault_margins,
        fault_samples=len(f_err),
        fault_coverage=_coverage(f_held, f_held_act, fault_margins),
        fault_coverage_samples=len(f_held),
        fault_settled_margins=options["settled"],
        fault_swept_margins=options["swept"],
        fault_swept_settled_margins=options["swept_settled"],
        fault_option_coverage=option_coverage,
    )


def safenav_calibration(env: Any, quantile: float = DEFAULT_QUANTILE) -> MarginCalibration:
    """SafeNav's entry of ``safedec_env.calibration.ENV_CALIBRATIONS``, the one way ``margin="auto"`` is resolved
    on SafeNav (``resolve_margin``, called by ``SafeDecWrapper(safenav, margin="auto")`` and ``safedec eval
    --margin auto``): calibrate on a SafeNav env made like ``env`` (its kwargs and motion noise) at ``quantile``;
    cached per process."""
    spec = getattr(env, "spec", None)
    kwargs = dict(spec.kwargs or {}) if spec is not None else {}
    noise = kwargs.pop("motion_noise", None)
    return _calibrate(float(quantile), DEFAULT_SAMPLES, _freeze(kwargs), None if noise is None else tuple(float(v) for v in noise))


def _safenav(env_kwargs: Optional[Mapping[str, Any]], motion_noise: Optional[Tuple[float, float]]) -> Any:
    """The SafeNav env the calibration drives (the evaluation's kwargs and motion noise)."""
    import gymnasium as gym

    import safedec_env  # noqa: F401  (registers SafeNav-v0)

    kwargs = dict(env_kwargs or {})
    if motion_noise is not None:
        kwargs["motion_noise"] = tuple(motion_noise)
    return gym.make("safedec_env/SafeNav-v0", **kwargs)
