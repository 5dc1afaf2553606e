"""Process-wide caches that make a SafeNav ``reset()`` cheap without changing it.

Everything a reset builds is a deterministic function of a small key, so it
is computed once per process and reused by every env instance:

- homes, per (layout seed, size, rooms);
- the Dijkstra fields to a target's goal area, per (home, target, success radius),
  and the cells an episode to it may start in (per the same and the minimum
  start distance);
- the sampled episode (layout, target, start, regions, and the generator state
  after sampling), per (generator state at reset, options, generation settings):
  a seeded reset replays what the first one drew, generator included;
- the compiled scene, per home: the physics model (no region or target markers:
  only renders show them, from a view model compiled when one is asked for) and
  what the primitive controller needs to skip contact checks where no contact
  is possible;
- the placement, per (home, start pose): the scene's state after the settling
  steps with the base moved to the start (an env's working copy of the scene's
  model is posed there in place: no compilation, no copy); and the view models,
  per MJCF text;
- the primitives' transitions, per (placement, MuJoCo integration state,
  action, motion noise): the state after the primitive and its collision flag
  (see :class:`Transitions` for why replaying one is running it);
- what a pose gives under one pair of fields (:class:`FieldMemo`): the
  observation's pose terms (rays included) and the oracle's costs, per (the
  fields' memo, pose, the settings they read).

Why per process and not per env: ``safedec eval`` runs every episode seed in
16 cells (4 specs x 4 modes, each its own env), so a worker meets the same
home, fields, scene and placement again and again. The caches are LRU-bounded
(``CACHE_SIZES``); cached arrays are read-only so that one env cannot change
what another reads. ``clear_caches()`` empties them (tests compare a cached
reset with an uncached one).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable, Dict, Hashable, Optional, Sequence, Tuple

import mujoco
import numpy as np

from safedec_env._core import Region

#: Entries kept per cache (a home with its grids is ~0.1 MB, a field pair
#: ~0.1 MB, a compiled scene ~0.13 MB, a placement ~1 kB, a transition ~2.5 kB, a pose's terms
#: ~0.5 kB; sized so that
#: ``safedec eval --episodes 200`` meets its homes and transitions in its spec-major order).
CACHE_SIZES: Dict[str, int] = {
    "homes": 256, "fields": 512, "starts": 512, "episodes": 8192, "scenes": 256, "placements": 256, "views": 8,
    "transitions": 32768, "poses": 65536,
}

#: Bound on how far any part of the base may move in one controller tick
#: (2 physics steps = 20 ms) when it touches nothing but the floor and starts
#: the tick slower than ``FAST_SPEED`` m/s (faster ticks are checked step by
#: step regardless). Why it holds: the two drives give at most 2 x 3 N m /
#: 0.05 m = 120 N on the 5 kg base, 24 m/s^2, so 1.5 m/s x 20 ms + 24/2 x
#: (20 ms)^2 = 0.035 m; 0.06 m leaves a margin of 70 %.
TICK_TRAVEL = 0.06
FAST_SPEED = 1.5
#: Cell size (m) of the grid that says where ticks need no contact check.
CLEAR_RESOLUTION = 0.05


class _LRU:
    def __init__(self, size: int) -> None:
        self.size = size
        self.items: "OrderedDict[Hashable, Any]" = OrderedDict()
        self.hits = self.misses = 0

    def get_or_make(self, key: Hashable, make: Callable[[], Any]) -> Any:
        value = self.items.get(key)
        if value is None:
            value = make()
            self.put(key, value)
        else:
            self.hits += 1
            self.items.move_to_end(key)
        return value

    def get(self, key: Hashable) -> Any:
        """The value of ``key`` (a hit), or None (``put`` it then: the miss is counted there)."""
        value = self.items.get(key)
        if value is not None:
            self.hits += 1
            self.items.move_to_end(key)
        return value

    def put(self, key: Hashable, value: Any) -> None:
        self.misses += 1
        self.items[key] = value
        while len(self.items) > self.size:
            self.items.popitem(last=False)

    def clear(self) -> None:
        self.items.clear()
        self.hits = self.misses = 0


class Transitions(_LRU):
    """The primitives' transitions: (placement, MuJoCo integration state, action, motion noise)
    -> (state after, collision flag, last commanded speeds).

    Why a replay is the run: MuJoCo steps deterministically from its integration state
    (time, positions, velocities, warm start, controls, applied forces: every input of a
    step), and the controller reads nothing else but the primitive, the noise drawn for it
    and the model (the placement), so the same key gives the same floats. ``safedec eval``
    meets the same transitions again and again: its cells run the same seeds, and the modes
    and specs of a seed share their episode until the shield first acts differently
    (``tests/test_safenav_transitions.py`` compares replayed episodes with run ones)."""

    def key(self, placement: Hashable, model: mujoco.MjModel, data: mujoco.MjData, buffer: np.ndarray,
            action: int, motion_noise: Any, noise: Optional[np.ndarray]) -> Hashable:
        mujoco.mj_getState(model, data, buffer, mujoco.mjtState.mjSTATE_INTEGRATION)
        return (placement, buffer.tobytes(), action, motion_noise, None if noise is None else noise.tobytes())

    def replay(self, key: Hashable, model: mujoco.MjModel, data: mujoco.MjData) -> Optional[Tuple[bool, float, float]]:
        """(collision, commanded speeds) with ``data`` put in the state after, if the transition is known."""
        known = self.items.get(key)
        if known is None:
            return None
        self.hits += 1
        self.items.move_to_end(key)
        after, outcome = known
        mujoco.mj_setState(model, data, after, mujoco.mjtState.mjSTATE_INTEGRATION)
        return outcome

    def record(self, key: Hashable, model: mujoco.MjModel, data: mujoco.MjData, hit: bool, v: float, w: float) -> None:
        after = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(model, data, after, mujoco.mjtState.mjSTATE_INTEGRATION)
        read_only(after)
        self.put(key, (after, (hit, v, w)))


class FieldMemo(dict):
    """What a cell gives under one pair of fields (``SafeNavEnv.waypoint``'s memo, keyed by cell),
    and the token that keys what a pose gives under them in ``CACHES["poses"]`` (a pose is
    met once in training, so those live in a bounded cache, not here). A new memo goes with
    every new pair of fields: a token names one pair for the life of the process."""

    _tokens = itertools.count()

    def __init__(self) -> None:
        super().__init__()
        self.token = next(self._tokens)


CACHES: Dict[str, _LRU] = {
    name: (Transitions if name == "transitions" else _LRU)(size) for name, size in CACHE_SIZES.items()
}


def clear_caches() -> None:
    """Empty every cache (the next reset computes everything again)."""
    for cache in CACHES.values():
        cache.clear()


def cache_stats() -> Dict[str, Tuple[int, int, int]]:
    """(entries, hits, misses) per cache."""
    return {name: (len(c.items), c.hits, c.misses) for name, c in CACHES.items()}


def frozen(value: Any) -> Hashable:
    """A hashable copy of nested dicts/lists (a generator state, options)."""
    if isinstance(value, dict):
        return tuple(sorted((k, frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(frozen(v) for v in value)
    return value


def read_only(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


@dataclass
class Scene:
    """A home's compiled physics model and the contact-check data of its geoms.

    The model holds what the physics steps: the home's walls, furniture and floor,
    and the robot (compiled at a placeholder pose). What only a picture shows, the
    spec regions and the target marker, is not in it (renders compile a view model
    with them, :func:`view_model`), so one compilation serves every episode on the
    home: :meth:`place` moves the base to an episode's start.
    """

    model: mujoco.MjModel  # at the placeholder pose until an env takes it as its working model
    qadr: int
    dadr: int
    base_body: int
    robot_geoms: frozenset
    obstacle_geoms: frozenset
    # pair_mask[g1, g2]: a contact between g1 and g2 is a collision of the base
    pair_mask: np.ndarray
    # where ticks need no contact check: cells whose centre is farther than the
    # base's reach (plus a tick's travel and the cell's half diagonal) from
    # every obstacle; (origin x, origin y, 1 / resolution, bool grid, that clearance)
    clear_grid: Optional[Tuple[float, float, float, np.ndarray, float]]

    def __post_init__(self) -> None:
        # nested lists: the controller reads one cell per tick, faster than numpy indexing
        self.clear_rows = None if self.clear_grid is None else self.clear_grid[3].tolist()
        self.pair_rows = self.pair_mask.tolist()
        # a working model and MjData an env gave back when it left this scene (copying the
        # model and allocating an MjData cost as much as a cached reset otherwise); the next
        # env on the scene takes them. Every placement of the scene has the same sizes, and
        # :meth:`pose` puts the model at any placement, so one pair serves them all.
        self.spare: Optional[Tuple[mujoco.MjModel, mujoco.MjData]] = None
        self.handed_out = False  # whether :attr:`model` itself serves an env (then it is posed)

    def take(self) -> Tuple[mujoco.MjModel, mujoco.MjData]:
        """A working model (at whichever placement it was last posed: :meth:`pose` puts it at any)
        and an MjData for it: the spare pair, or new ones (the first is :attr:`model` itself,
        the next copies of it)."""
        pair, self.spare = self.spare, None
        if pair is not None:
            return pair
        if not self.handed_out:
            self.handed_out = True
            return self.model, mujoco.MjData(self.model)
        return copy.copy(self.model), mujoco.MjData(self.model)

    def give_back(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if self.spare is None:
            self.spare = (model, data)

    def pose(self, model: mujoco.MjModel, data: mujoco.MjData, pos: Sequence[float], quat: Sequence[float]) -> None:
        """Puts the working ``model`` (a copy of :attr:`model`) at the base pose ``pos``/``quat``:
        the model the compiler gives the MJCF of that pose
        (:func:`~safedec_env.nav.envs.robot.base_placement`), whatever pose it had before.

        Why this equals compiling the scene with the base there: a free body's pose enters
        the model only as ``body_pos``/``body_quat`` and the joint's ``qpos0``/``qpos_spring``;
        ``mj_setConst`` then recomputes everything derived at ``qpos0`` (inverse weights,
        ``dof_M0``, actuator ``acc0``, camera offsets) as the compiler does, from those fields
        alone, so a model posed before is posed again in place (no copy). The one field
        that can differ, in its last bits, is ``stat.meansize``, which MuJoCo reads only to
        scale visual decorations (``engine_vis_visualize.c``), never in the physics
        (``tests/test_safenav_placement.py`` compares every field, re-posing one model from
        pose to pose, and the trajectories). ``data`` is scratch (its state is overwritten)."""
        b, a = self.base_body, self.qadr
        model.body_pos[b], model.body_quat[b] = pos, quat
        for q in (model.qpos0, model.qpos_spring):
            q[a : a + 3], q[a + 3 : a + 7] = pos, quat
        mujoco.mj_setConst(model, data)

    def place(self, pos: Sequence[float], quat: Sequence[float], settle_steps: int, model: mujoco.MjModel,
              data: mujoco.MjData) -> "Placement":
        """The base at ``pos``/``quat``, settled for ``settle_steps``: :meth:`pose` puts the working
        ``model`` there (it stays there), and the state after settling is recorded."""
        self.pose(model, data, pos, quat)
        # a fresh MjData's state; then the base settles onto its wheels (it starts 2 mm up)
        mujoco.mj_resetData(model, data)
        mujoco.mj_step(model, data, settle_steps)
        mujoco.mj_forward(model, data)
        sig = mujoco.mjtState.mjSTATE_INTEGRATION
        settled = np.empty(mujoco.mj_stateSize(model, sig))
        mujoco.mj_getState(model, data, settled, sig)
        read_only(settled)
        return Placement(settled)

    def placement(self, key: Hashable, pos: Sequence[float], quat: Sequence[float], settle_steps: int,
                  model: mujoco.MjModel, data: mujoco.MjData, posed: bool) -> "Placement":
        """The placement cached for ``key`` (the home and the base pose), the working ``model``
        posed there (``posed``: it already is); placed and settled when not cached."""
        placement = CACHES["placements"].get(key)
        if placement is None:
            placement = self.place(pos, quat, settle_steps, model, data)
            CACHES["placements"].put(key, placement)
        elif not posed:
            self.pose(model, data, pos, quat)
        return placement


@dataclass
class Placement:
    """The scene's state after the base settled at one start pose (the pose is the cache's key)."""

    settled: np.ndarray  # mjSTATE_INTEGRATION after the settling steps and mj_forward


def start_cells(key: Hashable, length: np.ndarray, resolution: float, min_start_distance: float) -> Optional[np.ndarray]:
    """The cells an episode may start in, given the path-length field (cells) to its target, cached
    per ``key`` (the field's key and the minimum start distance); None when the target is too close
    to everywhere."""

    def make():
        dist_m = length * resolution
        reach = np.isfinite(dist_m)
        if not reach.any() or dist_m[reach].max() < 0.5:
            return ()  # (an LRU keeps no None)
        # small homes may have no cell min_start_distance away: then start in the
        # farthest 40 % of the reachable range instead of rejecting the layout
        thresh = min(min_start_distance, 0.6 * float(dist_m[reach].max()))
        cand = np.argwhere(reach & (dist_m >= thresh))
        read_only(cand)
        return (cand,)

    found = CACHES["starts"].get_or_make(key, make)
    return found[0] if found else None


def compile_xml(xml: str) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        if "projection" not in str(exc):
            raise
        # MuJoCo releases before the camera `projection` attribute spell it `orthographic`
        return mujoco.MjModel.from_xml_string(xml.replace('projection="orthographic"', 'orthographic="true"'))


def compile_scene(xml: str, grid, robot_group: int, obstacle_groups: Tuple[int, ...]) -> Scene:
    """The :class:`Scene` of ``xml`` (a home's physics MJCF, the base anywhere)."""
    m = model = compile_xml(xml)
    # each MjModel attribute read makes a numpy view: read the per-geom arrays once
    group, contype = m.geom_group.tolist(), m.geom_contype.tolist()
    robot = frozenset(g for g in range(m.ngeom) if group[g] == robot_group)
    obstacles = frozenset(g for g in range(m.ngeom) if group[g] in obstacle_groups and contype[g])
    base_joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "base_free")
    base_body = int(m.jnt_bodyid[base_joint])
    pair = np.zeros((m.ngeom, m.ngeom), dtype=bool)
    rows, cols = sorted(robot), sorted(obstacles)
    pair[np.ix_(rows, cols)] = True
    pair[np.ix_(cols, rows)] = True
    read_only(pair)
    return Scene(
        model=model, qadr=int(m.jnt_qposadr[base_joint]), dadr=int(m.jnt_dofadr[base_joint]), base_body=base_body,
        robot_geoms=robot, obstacle_geoms=obstacles, pair_mask=pair,
        clear_grid=_clear_grid(m, robot, obstacles, grid, base_body),
    )


def _clear_grid(m: mujoco.MjModel, robot, obstacles, grid, base_body: int):
    """The cells from which no robot geom can reach an obstacle within one tick (None:
    the scene has obstacles the bound cannot describe, so every tick is checked):
    (origin x, origin y, 1 / resolution, bool grid, the clearance a clear cell's centre has)."""
    if grid is None:
        return None
    # reach of the base: a sphere about its frame origin (the free joint's
    # position) that holds every colliding robot geom in any orientation
    geom_pos, body_pos, jnt_range, jnt_pos = m.geom_pos, m.body_pos, m.jnt_range, m.jnt_pos
    body_jntadr, body_jntnum, body_parentid = m.body_jntadr.tolist(), m.body_jntnum.tolist(), m.body_parentid.tolist()
    reach = 0.0
    for g in robot:
        if not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        r = float(np.linalg.norm(geom_pos[g])) + float(m.geom_rbound[g]) + float(m.geom_margin[g])
        b = int(m.geom_bodyid[g])
        while b != base_body and b > 0:
            r += float(np.linalg.norm(body_pos[b]))
            # slide joints (the caster springs) may move the body along their range;
            # a hinge may swing the body about an anchor off its origin
            for j in range(body_jntadr[b], body_jntadr[b] + body_jntnum[b]):
                r += float(np.abs(jnt_range[j]).max()) + 2.0 * float(np.linalg.norm(jnt_pos[j]))
            b = body_parentid[b]
        if b != base_body:
            return None
        reach = max(reach, r)
    shapes = []
    # as Python floats (the same numbers; numpy scalars are slow to do arithmetic with)
    quat, bodyid, kind = m.geom_quat.tolist(), m.geom_bodyid.tolist(), m.geom_type.tolist()
    pos, size, margin = m.geom_pos.tolist(), m.geom_size.tolist(), m.geom_margin.tolist()
    box, cylinder = int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CYLINDER)  # (comparing with the enums is slow)
    for o in obstacles:
        q = quat[o]
        if bodyid[o] != 0 or abs(abs(q[0]) - 1.0) > 1e-12:
            return None  # moving or rotated obstacle: no footprint bound here
        (x, y, _), half, pad = pos[o], size[o], margin[o]
        if kind[o] == box:
            shapes.append({"type": "box", "min": [x - half[0] - pad, y - half[1] - pad], "max": [x + half[0] + pad, y + half[1] + pad]})
        elif kind[o] == cylinder:
            shapes.append({"type": "circle", "center": [x, y], "radius": half[0] + pad})
        else:
            return None
    # a finer grid than the planner's over the same bounds: its half diagonal
    # is slack the bound has to give away
    res = CLEAR_RESOLUTION
    ox, oy = float(grid.origin[0]), float(grid.origin[1])
    h, w = grid.shape
    n_i, n_j = int(math.ceil(h * grid.resolution / res)), int(math.ceil(w * grid.resolution / res))
    need = reach + TICK_TRAVEL + res * math.sqrt(0.5)
    # a cell is near an obstacle only inside the obstacle's box grown by `need`: the distances
    # are computed there alone (the core's, as for the whole grid; a cell outside is clear)
    clear = np.ones((n_i, n_j), dtype=bool)
    centres = np.empty((n_i, n_j, 2))
    centres[:, :, 0] = ox + (np.arange(n_j) + 0.5) * res
    centres[:, :, 1] = (oy + (np.arange(n_i) + 0.5) * res)[:, None]
    pad = need + res  # a cell of slack: the window only has to hold the near cells
    for shape in shapes:
        if shape["type"] == "box":
            (x0, y0), (x1, y1) = shape["min"], shape["max"]
        else:
            (cx, cy), r = shape["center"], shape["radius"]
            x0, y0, x1, y1 = cx - r, cy - r, cx + r, cy + r
        j0, j1 = max(0, math.floor((x0 - pad - ox) / res)), min(n_j, math.ceil((x1 + pad - ox) / res) + 1)
        i0, i1 = max(0, math.floor((y0 - pad - oy) / res)), min(n_i, math.ceil((y1 + pad - oy) / res) + 1)
        if i0 < i1 and j0 < j1:
            far = Region(shape).distances(centres[i0:i1, j0:j1].reshape(-1, 2)) > need
            clear[i0:i1, j0:j1] &= far.reshape(i1 - i0, j1 - j0)
    read_only(clear)
    return (ox, oy, 1.0 / res, clear, need)
