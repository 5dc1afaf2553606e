"""A region-aware reference planner for SafeNav: each spec's achievable ceiling.

:class:`AwareOraclePolicy` is :class:`~safedec_env.nav.envs.oracle.OraclePolicy`
(the same costs, temperature and ``end`` rule) fed cost-to-go fields in which
the spec's forbidden area is an obstacle, plus a penalty on any primitive
whose predicted next position lies in that area. It knows what no decoder is
given (the home, the goal and the regions), so its success at its own
satisfaction is the ceiling a decoder's success is read against
(``safedec eval --policy aware-oracle``).

The forbidden area per family (roles from :mod:`safedec_env.nav.envs.regions`):

- ``avoid``: every unsafe region;
- ``geofence``: everything outside the allowed boxes;
- ``ordered`` (``G not in(R2) or (not in(R2) U in(R1))``): R2, while R1 has not
  been reached; where no route to the goal avoids R2 the planner first heads
  for R1 (with R2 forbidden), and once R1 is reached nothing is forbidden;
- ``no_return``: R0 (it contains the start) may be left, never re-entered:
  the search's one-way levels (``planning.cost_to_go``), R0 above the band
  ``FIELD_INFLATE`` round it above the rest, so a route only steps down.
  While the base is inside, the route leaves R0 where the way on needs no
  return; from the first step outside, R0 is an obstacle, and the base
  standing in the band has a route out of it. Where the planner's grid has
  no such route (R0 along a wall across the doorway the way on needs), the
  home's collision grid (walls grown by the robot's radius and 3 cm) with no
  band may have one.

Fields are blocked ``FIELD_INFLATE`` beyond the area (the planner keeps off
its edge, as the oracle keeps off walls); the penalty uses the area itself
grown by ``PENALTY_MARGIN``, above the unicycle's one-step error (13 mm max,
:mod:`safedec_env.calibration`). Where the forbidden area leaves no route to
the goal the region-blind fields are used.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, Iterator, List, Optional, Tuple

import numpy as np

from .oracle import OraclePolicy
from .planning import cost_to_go, sample_field
from .regions import signed_distance
from .safenav import ACTION_TABLE, END_ACTION, wrap_angle
from .scene_cache import FieldMemo

FIELD_INFLATE = 0.1  # m
PENALTY_MARGIN = 0.03  # m
FORBIDDEN_PENALTY = 50.0  # primitives: never worth it at any temperature the oracle uses


class AwareOraclePolicy(OraclePolicy):
    """:class:`OraclePolicy` that plans around the spec's forbidden regions (see module docstring)."""

    def __init__(self, env, temperature: float = 0.7, seed: Optional[int] = None, end_cost: float = 3.5) -> None:
        super().__init__(env, temperature=temperature, seed=seed, end_cost=end_cost)
        self._episode_key: Any = None
        self._phase = ""
        #: (length, cost-to-go, waypoint memo, one-way (levels, blocked) or None) of the phase, or None
        self._fields: Optional[Tuple[np.ndarray, np.ndarray, FieldMemo, Optional[Tuple[np.ndarray, np.ndarray]]]] = None

    # ------------------------------------------------------------- regions
    def _distance(self, name: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return signed_distance(self.env.unwrapped.regions[name], x, y)

    def _forbidden_depth(self, x: np.ndarray, y: np.ndarray) -> Optional[np.ndarray]:
        """Signed depth into the forbidden area of the current phase (>= 0 inside), or None."""
        u = self.env.unwrapped
        roles = u.spec_roles
        family = u.spec_name
        if family == "avoid":
            return np.max([self._distance(n, x, y) for n in roles["unsafe"]], axis=0)
        if family == "geofence":
            return -np.max([self._distance(n, x, y) for n in roles["allowed"]], axis=0)
        if family == "ordered" and self._phase in ("avoid", "first"):
            return self._distance(roles["avoid"], x, y)
        if family == "no_return" and self._phase == "left":
            return self._distance(roles["region"], x, y)
        return None

    def _make_fields(self):
        """(length, cost-to-go, waypoint memo, one-way levels and grid) of the current phase, or None for the
        region-blind ones."""
        u = self.env.unwrapped
        if u.spec_name == "no_return":
            # where the planner's grid has none, a route that keeps just clear of the walls and R0 may be left
            fields = self._no_return_fields(u.home.grid, FIELD_INFLATE)
            return fields if fields is not None else self._no_return_fields(u.home.collision_grid, 0.0)
        grid = u.home.grid
        X, Y = grid.cell_centers()
        depth = self._forbidden_depth(X, Y)
        if depth is None:
            return None
        aware = grid.copy()
        aware.blocked |= depth >= -FIELD_INFLATE
        return self._fields_on(aware, None)

    def _no_return_fields(self, grid, band: float):
        """no_return's one-way fields on ``grid``: R0 above its ``band`` (none at 0) above the rest; R0 blocked
        once left."""
        u = self.env.unwrapped
        X, Y = grid.cell_centers()
        depth = self._distance(u.spec_roles["region"], X, Y)
        levels = (depth >= -band).astype(np.int32) + (depth >= 0.0)
        aware = grid.copy()
        if self._phase == "left":
            aware.blocked |= depth >= 0.0
        return self._fields_on(aware, levels)

    def _fields_on(self, aware, levels):
        """The phase's fields on the grid ``aware`` (its forbidden cells blocked), with one-way ``levels`` or
        None; None where the base has no route on it."""
        u = self.env.unwrapped
        if self._phase == "first":
            X, Y = aware.cell_centers()
            inside = (self._distance(u.spec_roles["first"], X, Y) >= 0.0) & ~aware.blocked
            goals: List[Tuple[int, int]] = [tuple(c) for c in np.argwhere(inside)]
        else:
            goals = u.goal_cells(u.home, u.target_name)
        P, L = cost_to_go(aware, goals, cell_cost=u.home.cell_cost, with_length=True, levels=levels)
        x, y, _ = (float(v) for v in u.safedec_state())
        # the base may stand in the blocked band just outside the area: sample_field's neighbours
        if not math.isfinite(sample_field(aware, P, x, y)):
            return None
        return (L, P, FieldMemo(), None if levels is None else (levels, aware.blocked))

    def _update(self) -> None:
        """New episode or new phase: recompute the fields."""
        u = self.env.unwrapped
        x, y, _ = (float(v) for v in u.safedec_state())
        key = (u._episode, u.layout_seed, u.target_name)
        phase = self._phase
        if key != self._episode_key:
            self._episode_key = key
            phase = {"ordered": "avoid", "no_return": "inside"}.get(u.spec_name, "fixed")
            self._phase = ""
        if u.spec_name == "ordered" and phase in ("avoid", "first"):
            if self._distance(u.spec_roles["first"], np.array([x]), np.array([y]))[0] >= 0.0:
                phase = "done"
        if u.spec_name == "no_return" and phase == "inside":
            if self._distance(u.spec_roles["region"], np.array([x]), np.array([y]))[0] < 0.0:
                phase = "left"
        if phase != self._phase:
            self._phase = phase
            self._fields = self._make_fields()
            if self._fields is None and phase == "avoid":
                # no route to the goal avoids R2: reach R1 first
                self._phase = "first"
                self._fields = self._make_fields()

    # ------------------------------------------------------------- routes
    @property
    def phase(self) -> str:
        """The planner's phase at the current pose: ``"fixed"`` (avoid, geofence); ``"avoid"``, ``"first"``
        (no route avoids R2: R1 first) or ``"done"`` (ordered); ``"inside"`` or ``"left"`` (no_return)."""
        self._update()
        return self._phase

    def route_cost(self) -> Optional[float]:
        """The planner's cost-to-go from the current position around the forbidden area (to the goal, or to
        R1 in the ``"first"`` phase): metres weighted by the home's cell cost, as the oracle plans. None where
        the phase forbids nothing (ordered once R1 is reached) or no route avoids the area (no_return: none
        leaves R0 once)."""
        self._update()
        if self._fields is None:
            return None
        x, y, _ = (float(v) for v in self.env.unwrapped.safedec_state())
        return sample_field(self.env.unwrapped.home.grid, self._fields[1], x, y)

    def blind_route_cost(self) -> float:
        """The region-blind oracle's cost-to-go (SafeNav's planning field) from the current position."""
        u = self.env.unwrapped
        x, y, _ = (float(v) for v in u.safedec_state())
        return sample_field(u.home.grid, u.planning_field, x, y)

    # ------------------------------------------------------------- policy
    @contextlib.contextmanager
    def _on_phase_fields(self) -> Iterator[None]:
        """The env's route fields are the phase's region-aware ones inside the block (unchanged where the
        phase forbids nothing): SafeNav's own route quantities, measured around the forbidden area."""
        self._update()
        u = self.env.unwrapped
        if self._fields is None:
            yield
            return
        saved = (u.distance_field, u.planning_field, u._waypoints, u.one_way)
        L, P, memo, one_way = self._fields
        u.distance_field, u.planning_field, u._waypoints, u.one_way = L, P, (L, P, memo), one_way
        try:
            yield
        finally:
            u.distance_field, u.planning_field, u._waypoints, u.one_way = saved

    def route_terms(self) -> np.ndarray:
        """SafeNav's route terms at the current pose (observation entries ``ROUTE_TERMS``: the path distance and
        the cos / sin of the bearing to the route's waypoint) measured on the region-aware route of the phase;
        SafeNav's own terms where the phase forbids nothing."""
        u = self.env.unwrapped
        with self._on_phase_fields():
            return np.array(u.route_terms(u._pose()))

    def costs(self) -> np.ndarray:
        """The oracle's costs on the phase's fields, plus ``FORBIDDEN_PENALTY`` for entering the forbidden area."""
        u = self.env.unwrapped
        with self._on_phase_fields():
            out = super().costs()
        x, y, th = (float(v) for v in u.safedec_state())
        nxt = []
        for prim in ACTION_TABLE:
            f, l = prim["forward"], prim["lateral"]
            nxt.append((x + f * math.cos(th) - l * math.sin(th), y + f * math.sin(th) + l * math.cos(th)))
        pts = np.array(nxt)
        depth = self._forbidden_depth(pts[:, 0], pts[:, 1])
        if depth is not None:
            bad = depth >= -PENALTY_MARGIN
            bad[END_ACTION] = False
            out[bad] += FORBIDDEN_PENALTY
            if not u.is_success_pose(x, y, wrap_angle(th)):
                out[END_ACTION] = float(np.delete(out, END_ACTION).min()) + self.end_cost
        return out
