"""``margin="auto"``: the robustness margin from the dynamics model's measured one-step error.

HCD's guarantee is made on the model's prediction of each primitive; the
simulated base ends a move a few millimetres elsewhere. The spec's
predicates over the position are distances to regions, which change by at
most the position error (they are 1-Lipschitz in ``(x, y)``), so an action
whose predicted robustness is ``>= e`` keeps ``r >= 0`` on the simulator
whenever the position error of that step is ``<= e``. ``calibrate_margin``
measures that error on the env, step by step against the model's prediction
from the same (true) state, and sets the margin to a high quantile of it.

The sample: the shortest-path oracle (the base policy that hugs nothing and
collides rarely) on SafeNav episodes with seeds ``CALIBRATION_SEED + i``, far
from the evaluation seeds, every executed step except ``end`` (which does not
move), until ``samples`` steps are collected. The quantile, the number of
samples and the error statistics are kept with the margin
(:class:`MarginCalibration`), printed by ``safedec eval --margin auto`` and
written to ``results.json``'s config; the coverage on a second, disjoint
sample is how often the guarantee holds step-wise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np

#: seeds of the calibration episodes (the evaluation uses 0.. and 1000..)
CALIBRATION_SEED = 50_000
#: seeds of the held-out check of the margin's coverage
COVERAGE_SEED = 60_000
DEFAULT_QUANTILE = 0.999
DEFAULT_SAMPLES = 3000


@dataclass(frozen=True)
class MarginCalibration:
    """A margin and the measurement it came from (errors in metres)."""

    margin: float
    quantile: float
    samples: int
    mean_error: float
    max_error: float
    #: fraction of a held-out sample (``coverage_samples`` steps) with error <= margin
    coverage: float
    coverage_samples: int

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        return (
            f"margin auto: {1000 * self.margin:.2f} mm = the {self.quantile:g} quantile of the unicycle's one-step "
            f"position error over {self.samples} SafeNav steps (mean {1000 * self.mean_error:.2f} mm, max "
            f"{1000 * self.max_error:.2f} mm); on {self.coverage_samples} held-out steps the error is within the "
            f"margin {100 * self.coverage:.2f} % of the time"
        )


def parse_auto(text: str) -> float:
    """``"auto"`` -> the default quantile; ``"auto:Q"`` -> ``Q`` in (0, 1]."""
    if text == "auto":
        return DEFAULT_QUANTILE
    head, _, q = text.partition(":")
    try:
        quantile = float(q)
    except ValueError:
        quantile = math.nan
    if head != "auto" or not 0.0 < quantile <= 1.0:
        raise ValueError(f"margin {text!r}: use a number of metres, 'auto' or 'auto:Q' with a quantile 0 < Q <= 1")
    return quantile


def one_step_errors(samples: int, seed: int, env_kwargs: Optional[Mapping[str, Any]] = None,
                    motion_noise: Optional[Tuple[float, float]] = None) -> np.ndarray:
    """Position errors (metres) of the unicycle's prediction against the executed SafeNav step."""
    import gymnasium as gym

    import safedec_env  # noqa: F401  (registers SafeNav-v0)
    from safedec_env._core import Unicycle
    from safedec_env.envs.oracle import OraclePolicy

    kwargs = dict(env_kwargs or {})
    if motion_noise is not None:
        kwargs["motion_noise"] = tuple(motion_noise)
    env = gym.make("safedec_env/SafeNav-v0", **kwargs)
    try:
        u = env.unwrapped
        model = Unicycle(actions=u.action_table)
        end = model.action_index("end")
        policy = OraclePolicy(env)
        errors = []
        episode = 0
        while len(errors) < samples:
            policy.reset(seed + episode)
            env.reset(seed=seed + episode)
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
        return np.asarray(errors)
    finally:
        env.close()


def _freeze(kwargs: Optional[Mapping[str, Any]]) -> Tuple[Tuple[str, Any], ...]:
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in (kwargs or {}).items()))


@lru_cache(maxsize=8)
def _calibrate(quantile: float, samples: int, frozen_kwargs: Tuple[Tuple[str, Any], ...],
               motion_noise: Optional[Tuple[float, float]]) -> MarginCalibration:
    kwargs = dict(frozen_kwargs)
    errors = one_step_errors(samples, CALIBRATION_SEED, kwargs, motion_noise)
    # the smallest sample value with at least `quantile` of the sample at or below it
    margin = float(np.quantile(errors, quantile, method="inverted_cdf"))
    held_out = one_step_errors(samples, COVERAGE_SEED, kwargs, motion_noise)
    return MarginCalibration(
        margin=margin,
        quantile=quantile,
        samples=len(errors),
        mean_error=float(errors.mean()),
        max_error=float(errors.max()),
        coverage=float(np.mean(held_out <= margin)),
        coverage_samples=len(held_out),
    )


def calibrate_margin(text: str = "auto", samples: int = DEFAULT_SAMPLES, env_kwargs: Optional[Mapping[str, Any]] = None,
                     motion_noise: Optional[Tuple[float, float]] = None) -> MarginCalibration:
    """The margin for ``text`` (``"auto"`` or ``"auto:Q"``) on SafeNav with ``env_kwargs``; cached per process."""
    noise = None if motion_noise is None else tuple(float(v) for v in motion_noise)
    return _calibrate(parse_auto(text), int(samples), _freeze(env_kwargs), noise)


def calibrated_margin(text: str, env: Any) -> MarginCalibration:
    """``SafeDecWrapper(margin="auto")``: calibrate on a SafeNav env made like ``env``."""
    spec = getattr(env, "spec", None)
    if spec is None or "SafeNav" not in str(spec.id):
        raise ValueError(
            "margin='auto' measures the unicycle's one-step error on SafeNav (safedec_env/SafeNav-v0); "
            "for another env pass a number (its model's measured error bound, in the spec's units)"
        )
    kwargs = dict(spec.kwargs or {})
    noise = kwargs.pop("motion_noise", None)
    return calibrate_margin(text, env_kwargs=kwargs, motion_noise=noise)
