"""Infinite values in the state, bounded: ``SafeDecWrapper(inf_value=B)``.

Robustness needs finite numbers, so by default a state with an infinite component is refused. Some
envs say "nothing there" with infinity (a lidar ray that hits nothing, "no car ahead"): with a bound
``B`` (e.g. the sensor's range), ``+inf`` / ``-inf`` in the state the wrapper reads and in the states
its dynamics model predicts become ``+B`` / ``-B``. NaN is never bounded: it stays NaN, and is refused.

>>> import numpy as np
>>> bound = InfinityBound(50.0)
>>> bound.clip([1.0, np.inf, -np.inf]).tolist()
[1.0, 50.0, -50.0]
>>> bool(np.isnan(bound.clip([np.nan])[0]))
True
>>> InfinityBound(float("inf"))
Traceback (most recent call last):
...
safedec_env._core.InvalidArgumentError: inf_value must be a finite bound > 0 (+-inf become +-inf_value), got inf
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from safedec_env._core import InvalidArgumentError
from safedec_env.dynamics import SimulationLookahead

__all__ = ["InfinityBound"]


class InfinityBound:
    """``+-inf`` become ``+-bound`` in states (:meth:`state`) and in a model's predictions (:meth:`model`)."""

    def __init__(self, bound: float):
        try:
            finite = bool(np.isfinite(bound)) and bound > 0
        except TypeError:
            finite = False
        if not finite:
            raise InvalidArgumentError(f"inf_value must be a finite bound > 0 (+-inf become +-inf_value), got {bound!r}")
        self.bound = float(bound)

    def clip(self, values: Any) -> np.ndarray:
        """``values`` as float64 with ``+-inf`` replaced by ``+-bound`` (NaN kept)."""
        return np.nan_to_num(np.asarray(values, dtype=np.float64), nan=np.nan, posinf=self.bound, neginf=-self.bound)

    def state(self, state_of: Callable[[Any], Any]) -> "BoundedState":
        """A state function whose states are clipped."""
        return BoundedState(state_of, self)

    def model(self, model: Any) -> "BoundedModel":
        """A Python dynamics model whose predictions are clipped."""
        return BoundedModel(model, self)

    def __repr__(self) -> str:
        return f"InfinityBound({self.bound!r})"


class BoundedState:
    """A state function whose +-inf components become +-bound."""

    def __init__(self, inner: Any, bound: InfinityBound):
        self.inner, self.clip = inner, bound.clip
        # whether a TypeError inside it is a state_fn(env) given the wrong argument (wiring.explain_state)
        self.sees_env_only = getattr(inner, "sees_env_only", False)

    def __call__(self, obs: Any) -> np.ndarray:
        return self.clip(self.inner(obs))


class BoundedModel:
    """A Python dynamics model whose predictions' +-inf become +-bound."""

    def __init__(self, inner: Any, bound: InfinityBound):
        self.inner, self.clip = inner, bound.clip
        self.n_actions = inner.n_actions
        self.in_place_actions = getattr(inner, "in_place_actions", None)
        self._root = isinstance(inner, SimulationLookahead)

    def predict(self, state: Any) -> np.ndarray:
        # the simulator predicts from its own (unbounded) current state, not from the bounded one
        out = self.inner.successors() if self._root else self.inner.predict(state)
        return self.clip(out)
