"""A shortest-path base policy for SafeNav that needs no training.

:class:`OraclePolicy` plays the role of the paper's pretrained navigation
policies: it knows the home (the planner's occupancy grids and the env's
Dijkstra cost-to-go fields to the target's goal area, see
:mod:`safedec_env.nav.envs.planning`) and the robot's pose, but **not** the spec
regions. For each primitive it predicts the next pose with the ideal unicycle
model and scores it by the number of primitives still needed to finish:

    cost(a) = 1 + path_distance(next pose) / 0.25 m + |heading error(next pose)| / 30 deg
              + 6 if the robot body would touch an obstacle at the next pose
              + 0.6 for undoing the previous rotation (hysteresis against dithering),

where the heading error is measured against the planned (clearance-weighted)
route 0.5 m ahead, or the target itself once in the goal area. ``end`` costs ``end_cost`` more than the best move unless the
success condition already holds. The logits are ``-(cost - min cost) / temperature``,
so low temperatures approach the greedy shortest-path controller and higher
ones make it imperfect and stochastic. ``act`` samples from them with its
own seeded generator.

The defaults (``temperature=0.7``, ``end_cost=3.5``) give about 80 % success
on the default env; see ``docs/design/safenav.md`` for the measured figures.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from safedec_env._core import softmax, wrap_angle

from .safenav import ACTION_TABLE, END_ACTION, UNICYCLE
from .scene_cache import CACHES

COLLISION_PENALTY = 6.0  # primitives; for a move whose end pose would touch an obstacle
UNDO_PENALTY = 0.6  # primitives; for rotating straight back after a rotation
_LEFT, _RIGHT = UNICYCLE.action_index("rotate_left"), UNICYCLE.action_index("rotate_right")
_UNDO = {_LEFT: _RIGHT, _RIGHT: _LEFT}


class OraclePolicy:
    """Shortest-path oracle over SafeNav's action primitives (see module docstring).

    ``env`` is a SafeNav env (wrapped or not); ``temperature > 0`` scales the
    logits; ``seed`` seeds the sampler of :meth:`act`.
    """

    def __init__(self, env, temperature: float = 0.7, seed: Optional[int] = None, end_cost: float = 3.5) -> None:
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature!r}")
        self.env = env
        self.temperature = float(temperature)
        self.end_cost = float(end_cost)
        self._seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: Optional[int] = None) -> None:
        """Start a new episode. The oracle keeps no per-episode memory (it replans from the
        pose every step), so this only reseeds the sampler when ``seed`` is given."""
        if seed is not None:
            self._seed = seed
            self.rng = np.random.default_rng(seed)

    def costs(self) -> np.ndarray:
        """Estimated primitives-to-go after each action, shape (5,).

        A function of the pose and the previous action for the env's fields (and its success
        settings and ``end_cost``), so kept per those in ``CACHES["poses"]``: ``safedec eval``'s
        cells meet the same states again and again."""
        u = self.env.unwrapped
        u._require_reset()
        pose = u._pose()  # safedec_state()'s floats
        memo = u._memo()
        key = None if memo is None else (memo.token, "oracle", pose, u._prev_action, u.facing_tolerance, self.end_cost)
        known = None if key is None else CACHES["poses"].get(key)
        if known is not None:
            return known.copy()
        out = self._costs(u, *pose)
        if key is not None:
            CACHES["poses"].put(key, out.copy())
        return out

    def _costs(self, u, x: float, y: float, th: float) -> np.ndarray:
        cgrid = u.home.collision_grid
        prev = u._prev_action
        step = abs(ACTION_TABLE[UNICYCLE.action_index("move_ahead")]["forward"])
        turn = abs(ACTION_TABLE[_LEFT]["turn"])
        out = np.empty(len(ACTION_TABLE))
        # the next pose under every primitive, by the same unicycle the shield predicts with
        for a, (nx, ny, nth) in enumerate(UNICYCLE.predict(np.array([x, y, th])).tolist()):
            if a == END_ACTION:
                continue
            dist = u._path_distance(nx, ny)
            if u.target_distance(nx, ny) <= u.success_radius - 0.1:
                tx, ty = u.home.targets[u.target_name].position
            else:
                tx, ty = u.waypoint(nx, ny)
            err = abs(wrap_angle(math.atan2(ty - ny, tx - nx) - nth))
            c = 1.0 + dist / step + err / turn
            if cgrid.blocked[cgrid.cell_of(nx, ny)]:
                c += COLLISION_PENALTY
            if a == _UNDO.get(prev):
                # undoing the last rotation: a small hysteresis that breaks the
                # left-right dithering 30-degree steps cause around a path direction
                c += UNDO_PENALTY
            out[a] = c
        # ending now is best when the task is done, else it forfeits the episode:
        # price it ``end_cost`` primitives above the best move
        moves = np.delete(out, END_ACTION)
        out[END_ACTION] = 0.0 if u.is_success_pose(x, y, th) else float(moves.min()) + self.end_cost
        return out

    def logits(self, obs=None) -> np.ndarray:
        """Logits over the 5 primitives (float64). ``obs`` is accepted for API symmetry; the
        oracle reads the pose and the home from the env instead."""
        c = self.costs()
        return -(c - c.min()) / self.temperature

    def act(self, obs=None) -> int:
        """Sample an action from ``softmax(logits)`` with the policy's own generator."""
        p = softmax(self.logits(obs))
        return int(self.rng.choice(len(p), p=p))
