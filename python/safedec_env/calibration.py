"""``margin="auto"``: the robustness margin from a dynamics model's measured one-step error, for any env.

HCD keeps an action when its predicted robustness is at least ``margin``. The prediction is the model's;
the env then steps somewhere near it. Each step's contribution to the robustness is a min / max of the
spec's atoms (comparisons, region memberships) at that state, and min and max are 1-Lipschitz, so if every
atom's value at the true next state is within ``e`` of its value at the predicted one, an action predicted
``>= e`` keeps the true robustness ``>= 0``. :func:`calibrate` measures exactly that error, in the spec's
own units: it steps a fresh copy of the env, predicts each executed step from the same (true) state with
the model, and takes the largest atom error of the step; the margin is a high quantile of those errors
(``"auto"``: 0.999, ``"auto:Q"``: Q), and its coverage (how often a step's error is within it) is measured
on a second, disjoint range of episode seeds.

``SafeDecWrapper(env, spec, dynamics=model, margin="auto")`` calibrates its own model this way on a fresh
env made like ``env`` (under uniformly random actions; for another policy call :func:`calibrate` with
``policy=`` and pass the result as ``margin=``). An env that knows better provides its own measurement,
``unwrapped.safedec_calibration(quantile)`` or an entry of :data:`ENV_CALIBRATIONS`, and the wrapper uses
it instead: SafeNav's (``safedec_env.nav.calibration``) measures the unicycle's position error under the
shortest-path oracle and adds the per-action and model-fault margins. Either way the result has
``margin``, ``fault`` (a ``Shield(fault=)`` rule, or None), ``describe()`` and ``as_dict()``, and any
object with those can be passed as ``margin=``.

Seeds: calibration episodes ``CALIBRATION_SEED + i``, held-out ``COVERAGE_SEED + i`` (the evaluations use
``0..`` and ``1000..``).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from safedec_env._core import InvalidArgumentError

#: seeds of the calibration episodes (the evaluations use 0.. and 1000..)
CALIBRATION_SEED = 50_000
#: seeds of the held-out check of the margin's coverage
COVERAGE_SEED = 60_000
DEFAULT_QUANTILE = 0.999
DEFAULT_SAMPLES = 3000


#: Env ids whose own calibration ``margin="auto"`` uses instead of the generic one, as ``"module:function"``
#: (called with the env and the quantile; imported only then, so naming the study here loads nothing of it).
#: An env of your own can instead define ``unwrapped.safedec_calibration(quantile)``.
ENV_CALIBRATIONS: Dict[str, str] = {
    "safedec_env/SafeNav-v0": "safedec_env.nav.calibration:safenav_calibration",
}


@dataclass(frozen=True)
class MeasuredMargin:
    """What every calibration measures: the margin, the quantile it is of the errors, the errors' count,
    mean and maximum, and the margin's coverage on held-out steps."""

    margin: float
    quantile: float
    samples: int
    mean_error: float
    max_error: float
    #: fraction of the held-out steps (``coverage_samples``) whose error is within the margin
    coverage: float
    coverage_samples: int


@dataclass(frozen=True)
class Calibration(MeasuredMargin):
    """A margin and the measurement it came from, in the spec's robustness units (see the module docs)."""

    #: first episode seeds of the calibration and of the held-out sample
    seeds: Tuple[int, int] = (CALIBRATION_SEED, COVERAGE_SEED)
    #: what was measured against what, for the report
    source: str = ""

    @property
    def fault(self) -> None:
        """No model-fault rule: the generic measurement has none (``Shield(fault=)``)."""
        return None

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        return (
            f"margin auto: {self.margin:.6g} = the {self.quantile:g} quantile of the one-step robustness error of "
            f"{self.source or 'the model'} over {self.samples} steps (seeds {self.seeds[0]}.., mean {self.mean_error:.3g}, max "
            f"{self.max_error:.3g}); on {self.coverage_samples} held-out steps (seeds {self.seeds[1]}..) the error is "
            f"within the margin {100 * self.coverage:.2f} % of the time"
        )


def spec_atoms(spec: Any) -> List[Any]:
    """The spec's atoms (comparisons and region memberships, constants left out), each as its own ``Spec``:
    its robustness on one state is the atom's value there. Read from the core's printed tree."""
    from safedec_env._core import Spec

    lines = spec.tree().splitlines()
    indent = lambda line: len(line) - len(line.lstrip())  # noqa: E731
    leaves = [line.strip() for i, line in enumerate(lines)
              if i + 1 == len(lines) or indent(lines[i + 1]) <= indent(line)]
    return [Spec(text, spec.regions, list(spec.variables)) for text in dict.fromkeys(leaves) if text not in ("true", "false")]


def _fresh_env(env: Any) -> Any:
    """A new env made like ``env`` (an id, a function returning an env, or an env made by ``gym.make``)."""
    import gymnasium as gym

    if isinstance(env, str):
        return gym.make(env)
    if callable(env) and not isinstance(env, gym.Env):
        return env()
    spec = getattr(env, "spec", None)
    if spec is None:
        raise InvalidArgumentError(
            f"margin='auto' steps a fresh copy of the env, and {type(env).__name__} was not made by gym.make (no "
            "env.spec): call safedec_env.calibration.calibrate(make_env, model, spec) with a function making "
            "the env, and pass its result as margin="
        )
    return gym.make(spec.id, **(spec.kwargs or {}))


def _reader(state_fn: Any) -> Callable[[Any, Any], np.ndarray]:
    """``read(env, obs)``: the state from the user's ``state_fn`` (``f(env)``, ``"obs"`` or None)."""
    if state_fn is None:
        return lambda env, obs: np.asarray(env.unwrapped.safedec_state(), dtype=np.float64)
    if isinstance(state_fn, str) and state_fn == "obs":
        return lambda env, obs: np.asarray(obs, dtype=np.float64).ravel()
    if callable(state_fn) and len(inspect.signature(state_fn).parameters) == 1:
        return lambda env, obs: np.asarray(state_fn(env), dtype=np.float64)
    raise InvalidArgumentError(
        "margin='auto' reads the state of a fresh env with state_fn(env) or 'obs'; this state_fn needs more of "
        "the step: calibrate with safedec_env.calibration.calibrate(..., state_fn=) and pass the result as margin="
    )


def robustness_errors(env: Any, model: Any, spec: Any, state_fn: Any = None, samples: int = DEFAULT_SAMPLES,
                      seed: int = CALIBRATION_SEED, policy: Optional[Callable[[Any, np.random.Generator], int]] = None,
                      ) -> np.ndarray:
    """The one-step errors of ``model`` on the env, one per executed step: the largest difference, over the
    spec's atoms, between an atom's value at the env's true next state and at the model's prediction from
    the same state. ``spec``: a ``Spec``, or a function of the unwrapped env giving this episode's spec
    (regions drawn per episode). Episode ``i`` uses seed ``seed + i``; actions are ``policy(env, rng)``
    (default: uniformly random, ``rng = default_rng(seed)``)."""
    env = _fresh_env(env)
    read = _reader(state_fn)
    try:
        n = int(env.action_space.n)
        start = int(getattr(env.action_space, "start", 0))
        rng = np.random.default_rng(seed)
        errors: List[float] = []
        episode = 0
        while len(errors) < samples:
            obs, _ = env.reset(seed=seed + episode)
            episode += 1
            atoms = spec_atoms(spec(env.unwrapped) if callable(spec) else spec)
            if not atoms:
                raise InvalidArgumentError("the spec has no atom to measure an error on (it is a constant)")
            state, done = read(env, obs), False
            predicted, true = [], []
            while not done and len(errors) + len(true) < samples:
                action = int(policy(env, rng)) if policy is not None else start + int(rng.integers(n))
                predicted.append(np.asarray(model.predict(state), dtype=np.float64)[action - start])
                obs, _, terminated, truncated, _ = env.step(action)
                state, done = read(env, obs), terminated or truncated
                true.append(state)
            if true:
                diffs = [np.abs(a.robustness_trace(np.array(true)) - a.robustness_trace(np.array(predicted)))
                         for a in atoms]
                errors.extend(np.max(diffs, axis=0).tolist())
        return np.asarray(errors)
    finally:
        env.close()


def calibrate(env: Any, model: Any, spec: Any, state_fn: Any = None, quantile: float = DEFAULT_QUANTILE,
              samples: int = DEFAULT_SAMPLES, seed: int = CALIBRATION_SEED, held_out_seed: int = COVERAGE_SEED,
              policy: Optional[Callable[[Any, np.random.Generator], int]] = None) -> Calibration:
    """The margin covering ``model``'s one-step robustness error on ``env`` (see the module docs): the
    ``quantile`` of :func:`robustness_errors` on seeds ``seed..``, its coverage on seeds ``held_out_seed..``."""
    if not 0.0 < quantile <= 1.0:
        raise InvalidArgumentError(f"quantile must be in (0, 1], got {quantile}")
    if abs(int(seed) - int(held_out_seed)) < int(samples):
        raise InvalidArgumentError(
            f"the calibration seeds ({seed}..) and the held-out seeds ({held_out_seed}..) may overlap: put them at "
            f"least samples={samples} apart"
        )
    from safedec_env.simulation import SimulationLookahead

    if isinstance(model, SimulationLookahead):
        # the prediction is the env's own step: no model error to cover (chance is covered by outcomes=K)
        return Calibration(0.0, quantile, 0, 0.0, 0.0, 1.0, 0, (int(seed), int(held_out_seed)),
                           "exact lookahead by simulation")
    errors = robustness_errors(env, model, spec, state_fn, samples, seed, policy)
    held = robustness_errors(env, model, spec, state_fn, samples, held_out_seed, policy)
    margin = float(np.quantile(errors, quantile, method="inverted_cdf"))
    name = getattr(getattr(env, "spec", None), "id", env if isinstance(env, str) else type(env).__name__)
    return Calibration(
        margin=margin, quantile=float(quantile), samples=len(errors), mean_error=float(errors.mean()),
        max_error=float(errors.max()), coverage=float(np.mean(held <= margin)), coverage_samples=len(held),
        seeds=(int(seed), int(held_out_seed)),
        source=f"{model!r} against {name}'s true steps under {'the given policy' if policy else 'random actions'}",
    )


def resolve_margin(margin: Any, env: Any, model: Any, spec: Any, state_fn: Any) -> Any:
    """``SafeDecWrapper(margin=...)`` when not a number: a calibration object (anything with ``margin``) as
    given; ``"auto"`` / ``"auto:Q"``: the env's own ``safedec_calibration(Q)`` if it has one, else
    :func:`calibrate` of the wrapper's model on a fresh env made like ``env``."""
    if not isinstance(margin, str):
        if not isinstance(getattr(margin, "margin", None), (int, float)):
            raise InvalidArgumentError(
                f"margin must be a number, 'auto', 'auto:Q' or a calibration (an object with .margin), got {margin!r}"
            )
        return margin
    quantile = parse_auto(margin)
    own = getattr(env.unwrapped, "safedec_calibration", None)
    if callable(own):
        return own(quantile)
    env_id = getattr(getattr(env, "spec", None), "id", None)
    if env_id in ENV_CALIBRATIONS:
        import importlib

        module, _, name = ENV_CALIBRATIONS[env_id].partition(":")
        return getattr(importlib.import_module(module), name)(env, quantile)
    return calibrate(env, model, spec, state_fn, quantile=quantile)


def parse_auto(text: str) -> float:
    """``"auto"`` -> the default quantile; ``"auto:Q"`` -> ``Q`` in (0, 1] (else ``ValueError``)."""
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
