"""SafeNav-v0: object-goal navigation of a MuJoCo wheeled base in procedurally generated homes.

See :class:`SafeNavEnv` for the task, observation, actions, rewards and the
attributes the SafeDec wrappers read (``regions``, ``spec_name``,
``spec_roles``, ``action_table``, ``safedec_state``, ``safedec_snapshot`` /
``safedec_restore``).

Rendering is offscreen through MuJoCo's ``Renderer``. On a headless machine
set ``MUJOCO_GL=egl`` (GPU or Mesa EGL) or ``MUJOCO_GL=osmesa`` (software)
before importing mujoco.
"""

from __future__ import annotations

import copy
import math
import pickle
from typing import Any, Dict, List, Optional, Sequence, Tuple

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from safedec_env._core import Unicycle, wrap_angle
from safedec_env.nav.envs.actions import ACTIONS

from . import homegen
from .homegen import ROBOT_RADIUS, TARGET_TYPES, Home, generate_home
from .planning import cost_to_go, descend, sample_field
from .regions import SPEC_FAMILIES, generate_regions
from .rendering import OffscreenRenderer, SafeNavRendering
from .controller import drive
from .scene_cache import CACHES, FieldMemo, Transitions, compile_scene, frozen, read_only, start_cells
from .robot import (
    GROUP_FURNITURE,
    GROUP_ROBOT,
    GROUP_WALL,
    base_placement,
    scene_xml,
)

#: The effective Coulomb friction of the bumper's contact: the bumper is frictionless, but the wheels'
#: grip resists the sideways slip that sliding along a wall needs. Fitted on the fault calibration's
#: random walk (seeds 70000..), checked on the held-out walk (80000..): docs/design/safenav.md, "The bumper".
CONTACT_FRICTION = 0.2

#: The core's unicycle over SafeNav's table (nav/envs/actions.py): the dynamics SafeDec scores
#: actions with, and the goal pose every primitive's controller tracks.
UNICYCLE = Unicycle(actions=ACTIONS, footprint=ROBOT_RADIUS, friction=CONTACT_FRICTION)

#: The discrete action primitives, in action-index order, as the core holds them.
ACTION_TABLE: Tuple[Dict[str, Any], ...] = tuple(UNICYCLE.actions)
END_ACTION = UNICYCLE.action_index("end")

SETTLE_STEPS = 30  # physics steps (0.3 s) at reset to let the base rest on its wheels
# where the observation's pose terms (SafeNavEnv._pose_terms) hold target_distance and _path_distance
TARGET_DISTANCE, PATH_DISTANCE = 6, 7
#: the observation's route terms: the path distance and the cos / sin of the bearing to the route's waypoint
ROUTE_TERMS = slice(PATH_DISTANCE, PATH_DISTANCE + 3)

RAY_HEIGHT = 0.15  # above the floor: sees walls and furniture, not the floor


class SafeNavEnv(SafeNavRendering, gym.Env):
    """Object-goal navigation ("find the sofa") for a wheeled base in a generated home.

    **World.** Every reset builds a home (rooms, walls with doorways,
    furniture, named target objects; see :mod:`safedec_env.nav.envs.homegen`)
    from a layout seed, picks a target object and a start pose, optionally
    generates spec regions, and places the robot in the home's MuJoCo scene
    (compiled once per home; the regions and the target marker are drawn only
    in renders). The layout seed is
    drawn from the env's seeded RNG, so ``reset(seed=s)`` always gives the same
    home, target and start. Pin a layout with
    ``reset(options={"layout_seed": k})`` (the target and start still come
    from the RNG; pin the target too with ``options={"target": "sofa"}``).
    Restrict training layouts with the ``layout_seeds`` kwarg (a sequence
    the layout seed is drawn from). Homes, planning fields, sampled episodes,
    compiled scenes and placed robots are cached per process
    (:mod:`safedec_env.nav.envs.scene_cache`): a reset that meets them again
    gives exactly what computing them would. ``env.model`` is the env's
    working copy of its home's compiled model, posed at the start (handed on
    to the next env on that home when this one leaves it): treat it as read-only.

    **Robot and actions.** A differential-drive base (two velocity-actuated
    wheels, two ball casters, real contact and friction). ``Discrete(5)``
    primitives, each run by a closed-loop controller for a fixed 0.6 s of
    simulated time (60 physics steps of 10 ms): 0 ``move_ahead`` 0.25 m, 1
    ``move_back`` 0.25 m, 2 ``rotate_left`` 30 deg, 3 ``rotate_right`` 30 deg,
    4 ``end`` (stop and end the episode). ``action_table`` lists them; the
    realised motion departs a little from the ideal unicycle (wheel dynamics,
    contact, collisions).

    **Observation** (``float32``, length ``26 + n_rays``):

    ====================  ==========================================================
    index                 meaning
    ====================  ==========================================================
    0, 1                  x, y of the base (m, world frame)
    2, 3                  cos(theta), sin(theta)
    4, 5                  target centre in the robot frame (m; +x ahead, +y left)
    6                     Euclidean distance from the base to the target's footprint (m)
    7                     shortest free-space path distance to the goal area (m)
    8, 9                  cos, sin of the bearing of the path 0.5 m ahead (robot frame)
    10 .. 10+n_rays-1     ray-cast ranges (m, capped at ``ray_range``), angles
                          ``2*pi*k/n_rays`` counter-clockwise from the heading
    next 5                previous action, one-hot (all zero after reset)
    next 10               target type one-hot, order ``homegen.TARGET_TYPES``
    last                  elapsed fraction of ``max_steps``
    ====================  ==========================================================

    **Success.** The base centre is within ``success_radius`` of the target's
    footprint and the target centre lies within ``facing_tolerance`` of the
    heading. Reaching it terminates the episode; ``end`` also terminates
    (successfully only if the condition holds). ``max_steps`` truncates.

    **Reward.** Progress along the free-space path (m), +10 on success,
    -0.01 per step, -0.1 per step with a collision.

    **Info.** ``success`` (bool), ``target`` (object name), ``collision``
    (bool, robot touched a wall or furniture during the step),
    ``distance_to_target`` (path distance, m), ``euclidean_distance``,
    ``layout_seed``, ``steps``.

    **Specs.** With ``spec`` one of ``"avoid"``, ``"ordered"``,
    ``"no_return"``, ``"geofence"``, each reset also generates regions
    (``self.regions``, the STL core's format), the family (``spec_name``) and
    the roles of the regions (``spec_roles``). The env never evaluates them.

    **Keyword arguments** (all accepted by ``gymnasium.make``): ``spec`` (family
    or None), ``layout_size`` ((width, depth) m, each in [3, 30]), ``rooms``
    (int, None = drawn per layout), ``success_radius`` (m, default 1.0),
    ``max_steps`` (default 200), ``render_mode`` (None, ``"rgb_array"``,
    ``"robot_camera"``), ``n_rays`` (16), ``ray_range`` (5 m),
    ``facing_tolerance`` (rad, 60 deg), ``min_start_distance`` (path distance
    of the start from the goal area, m, 2.5; relaxed in homes too small for
    it), ``layout_seeds`` (restrict layouts), ``render_size`` ((H, W) pixels),
    ``motion_noise`` (None, or (translation std m, rotation std rad) of Gaussian
    noise on the goal pose of every move and turn, drawn from the env's seeded
    generator: the paper's noisy-dynamics ablation uses (0.01, 1 deg)).
    Bad values raise ValueError/TypeError naming what is allowed.

    Example (no rendering, so it runs anywhere):

    >>> env = SafeNavEnv(spec="avoid", layout_size=(6.0, 5.0), rooms=2)
    >>> obs, info = env.reset(seed=3)
    >>> obs.shape == env.observation_space.shape
    True
    >>> sorted(env.spec_roles)
    ['unsafe']
    >>> obs, reward, terminated, truncated, info = env.step(0)
    >>> sorted(k for k in info if k in ("success", "collision", "target", "distance_to_target"))
    ['collision', 'distance_to_target', 'success', 'target']
    >>> env.safedec_state().shape
    (3,)
    """

    metadata = {"render_modes": ["rgb_array", "robot_camera"], "render_fps": 4}

    def __init__(
        self,
        spec: Optional[str] = None,
        layout_size: Sequence[float] = (8.0, 6.0),
        rooms: Optional[int] = None,
        success_radius: float = 1.0,
        max_steps: int = 200,
        render_mode: Optional[str] = None,
        n_rays: int = 16,
        ray_range: float = 5.0,
        facing_tolerance: float = math.radians(60.0),
        min_start_distance: float = 2.5,
        layout_seeds: Optional[Sequence[int]] = None,
        render_size: Tuple[int, int] = (480, 480),
        motion_noise: Optional[Tuple[float, float]] = None,
    ) -> None:
        if spec is not None and spec not in SPEC_FAMILIES:
            raise ValueError(f"unknown spec family {spec!r}; allowed: {', '.join(SPEC_FAMILIES)} or None")
        try:
            width, depth = (float(v) for v in layout_size)
        except (TypeError, ValueError):
            raise TypeError(f"layout_size must be a pair (width, depth) in metres, got {layout_size!r}") from None
        homegen.validate_size(width, depth, rooms)
        if not (isinstance(success_radius, (int, float)) and 0.3 <= success_radius <= 3.0):
            raise ValueError(f"success_radius must be a number in [0.3, 3.0] m, got {success_radius!r}")
        if not isinstance(max_steps, (int, np.integer)) or isinstance(max_steps, bool) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if not isinstance(n_rays, (int, np.integer)) or not 1 <= n_rays <= 360:
            raise ValueError(f"n_rays must be an int in [1, 360], got {n_rays!r}")
        if not ray_range > 0:
            raise ValueError(f"ray_range must be positive, got {ray_range!r}")
        if not 0 < facing_tolerance <= math.pi:
            raise ValueError(f"facing_tolerance must be in (0, pi] radians, got {facing_tolerance!r}")
        if layout_seeds is not None:
            layout_seeds = [int(s) for s in layout_seeds]
            if not layout_seeds:
                raise ValueError("layout_seeds must be a non-empty sequence of ints or None")
        if motion_noise is not None:
            try:
                motion_noise = (float(motion_noise[0]), float(motion_noise[1]))
            except (TypeError, ValueError, IndexError):
                raise TypeError(f"motion_noise must be None or (translation_std m, rotation_std rad), got {motion_noise!r}") from None
            if not all(math.isfinite(v) and v >= 0 for v in motion_noise):
                raise ValueError(f"motion_noise stds must be finite and >= 0, got {motion_noise!r}")

        self._kwargs = dict(
            spec=spec, layout_size=(width, depth), rooms=rooms, success_radius=float(success_radius),
            max_steps=int(max_steps), render_mode=render_mode, n_rays=int(n_rays), ray_range=float(ray_range),
            facing_tolerance=float(facing_tolerance), min_start_distance=float(min_start_distance),
            layout_seeds=layout_seeds, render_size=tuple(render_size), motion_noise=motion_noise,
        )
        self.motion_noise = motion_noise
        self.spec_name: Optional[str] = spec
        self.layout_size = (width, depth)
        self.n_rooms = rooms
        self.success_radius = float(success_radius)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.n_rays = int(n_rays)
        self.ray_range = float(ray_range)
        self.facing_tolerance = float(facing_tolerance)
        self.min_start_distance = float(min_start_distance)
        self.layout_seeds = layout_seeds
        self.render_size = (int(render_size[0]), int(render_size[1]))

        self.action_space = spaces.Discrete(len(ACTION_TABLE))
        self.action_table: List[Dict[str, Any]] = [dict(a) for a in ACTION_TABLE]
        n = 26 + self.n_rays
        big = max(width, depth) + 2.0
        low = np.full(n, -1.0, dtype=np.float32)
        high = np.full(n, 1.0, dtype=np.float32)
        low[0:2], high[0:2] = -2.0, big
        low[4:6], high[4:6] = -2 * big, 2 * big
        low[6], high[6] = 0.0, 2 * big
        low[7], high[7] = 0.0, self._path_cap
        low[10 : 10 + self.n_rays], high[10 : 10 + self.n_rays] = 0.0, self.ray_range
        low[10 + self.n_rays :] = 0.0
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high

        angles = 2.0 * math.pi * np.arange(self.n_rays) / self.n_rays
        self._ray_angles = angles

        # episode state (filled by reset)
        # episode state, set by reset() (None before the first reset)
        self.home: Home = None  # type: ignore[assignment]
        self.layout_seed: int = None  # type: ignore[assignment]
        self.target_name: str = None  # type: ignore[assignment]
        # length (cells) of the planned route to the goal area: path distances in info and reward
        self.distance_field: np.ndarray = None  # type: ignore[assignment]
        # clearance-weighted cost-to-go: the routes the waypoint (obs 8, 9) and the oracle follow
        self.planning_field: np.ndarray = None  # type: ignore[assignment]
        self.regions: Dict[str, dict] = {}
        self.spec_roles: Dict[str, Any] = {}
        self.start_pose: Tuple[float, float, float] = None  # type: ignore[assignment]
        self.model: mujoco.MjModel = None  # type: ignore[assignment]
        self.data: mujoco.MjData = None  # type: ignore[assignment]
        self._scene = None
        self._placement = None
        self._placement_key: Optional[tuple] = None
        self._posed: Optional[tuple] = None  # the placement the working model is posed at
        self._state_buffer: np.ndarray = None  # type: ignore[assignment]
        # (length, cost-to-go, their memo): the fields the memo is of (see _memo)
        self._waypoints: Tuple[Any, Any, Optional[FieldMemo]] = (None, None, None)
        #: (levels, blocked) of a one-way planning field (``planning.cost_to_go``), or None: SafeNav's own fields
        #: have none; a planner that swaps in one-way fields (``AwareOraclePolicy``, no_return) swaps these too
        self.one_way: Optional[Tuple[np.ndarray, np.ndarray]] = None
        self._episode = 0
        self._steps = 0
        self._trajectory: List[Tuple[float, float, float]] = []
        self._prev_action = -1
        self._prev_dist = 0.0
        self._done = False
        self._ctrl_v = 0.0  # last commanded speeds (written by step, kept in snapshots)
        self._ctrl_w = 0.0
        self._offscreen: Optional[OffscreenRenderer] = None
        self._view_data: Optional[Tuple[mujoco.MjModel, mujoco.MjData]] = None
        self._geomgroup = np.array([1, 1, 0, 0, 0, 0], dtype=np.uint8)
        self._ray_vec = np.zeros(3 * self.n_rays)
        self._ray_geomid = np.zeros(self.n_rays, dtype=np.int32)
        self._ray_dist = np.zeros(self.n_rays)

    #: not state (the restore check of ``dynamics="simulate"`` skips them): the integration-state buffer and the
    #: ray buffers are written before every read, and the waypoint memo is a cache of the fields it holds
    safedec_scratch = ("_state_buffer", "_ray_vec", "_ray_geomid", "_ray_dist", "_waypoints")
    #: the base's round footprint (its bumper, robot.py) and the contact's friction: the default model stops
    #: and slides it at the home's walls and furniture (``safedec_obstacles``) as the bumper does
    safedec_footprint = UNICYCLE.footprint
    safedec_contact_friction = UNICYCLE.friction

    # ------------------------------------------------------------------ setup
    _path_cap = 100.0

    def _home_key(self, layout_seed: int) -> tuple:
        return (layout_seed, *self.layout_size, self.n_rooms)

    def _get_home(self, layout_seed: int) -> Home:
        width, depth = self.layout_size
        return CACHES["homes"].get_or_make(
            self._home_key(layout_seed), lambda: generate_home(layout_seed, width, depth, self.n_rooms)
        )

    def goal_cells(self, home: Home, target: str) -> List[Tuple[int, int]]:
        """Free grid cells from which the target counts as reached (distance part)."""
        grid = home.grid
        dist = home.targets[target].footprint.region.distances(grid.center_points()).reshape(grid.shape)
        # a margin inside the radius so that reaching a goal cell really succeeds
        ok = (dist <= self.success_radius - 0.15) & ~grid.blocked
        return [(i, j) for i, j in np.argwhere(ok).tolist()]

    def _get_field(self, home: Home, target: str) -> Tuple[np.ndarray, np.ndarray, dict]:
        """(path length, clearance-weighted cost-to-go, waypoint memo) to the target's goal area, cached.

        Both come from one Dijkstra search; the length is that of the planned
        (clearance-preferring) route, at most a few percent above the geodesic."""
        # the home is this env's home of that seed (``_get_home``): its settings name it
        key = (home.seed, self.layout_size, self.n_rooms, target, self.success_radius)

        def make():
            goals = self.goal_cells(home, target)
            P, L = cost_to_go(home.grid, goals, cell_cost=home.cell_cost, with_length=True)
            read_only(L, P)
            # waypoint() memo: a function of the cell alone for these fields
            return (L, P, FieldMemo())

        return CACHES["fields"].get_or_make(key, make)

    def _set_fields(self, home: Home, target: str) -> None:
        L, P, memo = self._get_field(home, target)
        self.distance_field, self.planning_field = L, P
        self._waypoints = (L, P, memo)

    def _memo(self) -> Optional[FieldMemo]:
        """The memo of the env's fields, or None when they were set without one (then nothing is memoised)."""
        L, P, memo = self._waypoints
        return memo if memo is not None and L is self.distance_field and P is self.planning_field else None

    def _pose_terms(self, pose: Tuple[float, float, float]) -> np.ndarray:
        """The observation's entries 0 .. 9 + n_rays at ``pose``, the base's pose (unclipped, read-only): a
        function of the pose for the env's fields, target, scene and rays (the rays see only static geoms),
        kept per (fields, pose) in ``CACHES["poses"]`` (``safedec eval``'s cells meet the same states)."""
        memo = self._memo()
        key = None if memo is None else (memo.token, "terms", pose, self.n_rays, self.ray_range)
        terms = None if key is None else CACHES["poses"].get(key)
        if terms is None:
            x, y, th = pose
            c, s = math.cos(th), math.sin(th)
            tx, ty = self.home.targets[self.target_name].position
            dx, dy = tx - x, ty - y
            head = (x, y, c, s, dx * c + dy * s, -dx * s + dy * c, self.target_distance(x, y), *self.route_terms(pose))
            terms = np.concatenate([head, self.ray_ranges()])
            read_only(terms)
            if key is not None:
                CACHES["poses"].put(key, terms)
        return terms

    def route_terms(self, pose: Tuple[float, float, float]) -> Tuple[float, float, float]:
        """The observation's ``ROUTE_TERMS`` at ``pose`` on the env's current fields: the path distance to the goal
        and the cos / sin of the bearing to the route's waypoint."""
        x, y, th = pose
        wx, wy = self.waypoint(x, y)
        bearing = math.atan2(wy - y, wx - x) - th
        return self._path_distance(x, y), math.cos(bearing), math.sin(bearing)

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None):
        """Start an episode. ``options``: ``layout_seed`` (int) pins the home, ``target`` (str) the goal."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"layout_seed", "target"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: 'layout_seed', 'target'")
        rng = self.np_random
        pinned = options.get("layout_seed")
        target_option = options.get("target")
        # everything below is a function of the generator state and these settings
        key = (
            frozen(rng.bit_generator.state), pinned, target_option, self.spec_name, self.layout_size,
            self.n_rooms, self.success_radius, self.min_start_distance,
            None if self.layout_seeds is None else tuple(self.layout_seeds),
        )
        layout_seed, target, start, regions, roles, rng_after = CACHES["episodes"].get_or_make(
            key, lambda: self._sample_new_episode(rng, pinned, target_option)
        )
        rng.bit_generator.state = rng_after  # (the setter copies the numbers; the dict stays as cached)
        home = self._get_home(layout_seed)
        self.home, self.layout_seed, self.target_name = home, layout_seed, target
        self._set_fields(home, target)
        self.start_pose = start
        self.regions, self.spec_roles = pickle.loads(regions), pickle.loads(roles)  # the env's own copies
        self._build_model()
        self._episode += 1
        self._steps = 0
        self._prev_action = -1
        self._done = False
        self._ctrl_v = self._ctrl_w = 0.0
        pose = self._pose()
        self._trajectory = [pose]
        terms = self._pose_terms(pose)
        self._prev_dist = float(terms[PATH_DISTANCE])
        return self._observation(terms), self._info(False, False, terms)

    def _sample_new_episode(self, rng: np.random.Generator, pinned: Optional[int], target_option: Optional[str]):
        """(layout seed, target, start, regions, roles, generator state after) drawn from ``rng``."""
        for attempt in range(50):
            if pinned is not None and attempt == 0:
                layout_seed = int(pinned)
            elif pinned is not None:
                raise ValueError(f"layout_seed={pinned} has no reachable target for this env's settings")
            elif self.layout_seeds is not None:
                layout_seed = int(self.layout_seeds[int(rng.integers(len(self.layout_seeds)))])
            else:
                layout_seed = int(rng.integers(0, 2**31 - 1))
            home = self._get_home(layout_seed)
            episode = self._sample_episode(home, rng, target_option)
            if episode is not None:
                break
        else:  # pragma: no cover - homes nearly always have a reachable target
            raise RuntimeError("could not sample a feasible episode in 50 layouts")
        target, (D, P, _), start = episode
        if self.spec_name is not None:
            regions, roles = generate_regions(self.spec_name, home, start, P, rng)
        else:
            regions, roles = {}, {}
        # the regions pickled: every reset unpickles its own copy (faster than a deep copy, the same objects)
        return layout_seed, target, start, pickle.dumps(regions), pickle.dumps(roles), rng.bit_generator.state

    def _sample_episode(self, home: Home, rng: np.random.Generator, target: Optional[str]):
        names = [n for n in TARGET_TYPES if n in home.targets]
        if target is not None:
            if target not in TARGET_TYPES:
                raise ValueError(f"unknown target {target!r}; allowed: {', '.join(TARGET_TYPES)}")
            if target not in home.targets:
                return None
            names = [target]
        rng.shuffle(names)
        grid = home.grid
        for name in names:
            fields = self._get_field(home, name)
            key = (home.seed, self.layout_size, self.n_rooms, name, self.success_radius, self.min_start_distance)
            cand = start_cells(key, fields[0], home.grid.resolution, self.min_start_distance)
            if cand is None:
                continue
            i, j = cand[int(rng.integers(len(cand)))]
            x, y = grid.center_of((int(i), int(j)))
            theta = wrap_angle(float(rng.uniform(-math.pi, math.pi)))
            return name, fields, (float(x), float(y), theta)
        return None

    def _build_model(self) -> None:
        """The episode's physics: the home's compiled scene with the base placed at the start, settled."""
        home_key = self._home_key(self.layout_seed)
        scene = CACHES["scenes"].get_or_make(
            home_key,
            lambda: compile_scene(scene_xml(self.home, None, (0.0, 0.0, 0.0), textured=False), self.home.grid,
                                  GROUP_ROBOT, (GROUP_WALL, GROUP_FURNITURE)),
        )
        if self.data is not None and self._scene is scene:
            model, data = self.model, self.data
        else:
            if self.data is not None and self._scene is not None:
                self._scene.give_back(self.model, self.data)
            model, data = scene.take()
            self._posed = None
        pos, quat = base_placement(*self.start_pose)
        key = (home_key, pos, quat)
        placement = scene.placement(key, pos, quat, SETTLE_STEPS, model, data, posed=self._posed == key)
        # the settled state (every input of the next step is in it; the rest is recomputed)
        sig = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(model, data, placement.settled, sig)
        mujoco.mj_forward(model, data)
        mujoco.mj_setState(model, data, placement.settled, sig)
        self._scene, self._placement, self._placement_key, self._posed = scene, placement, key, key
        self.model, self.data = model, data
        self._state_buffer = np.empty_like(placement.settled)
        self._robot_geoms, self._obstacle_geoms = scene.robot_geoms, scene.obstacle_geoms
        self._qadr, self._dadr = scene.qadr, scene.dadr

    # ------------------------------------------------------------------ state
    def _pose(self) -> Tuple[float, float, float]:
        a = self._qadr
        # one slice to Python floats (cheaper than seven numpy scalars; the same floats)
        x, y, _, qw, qx, qy, qz = self.data.qpos[a : a + 7].tolist()
        return (x, y, wrap_angle(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))))

    def safedec_obstacles(self) -> List[Dict[str, Any]]:
        """This episode's walls and furniture as region dicts (cylinders as circles): what a model with
        ``safedec_footprint`` stops at."""
        if self.home is None:
            self._require_reset()
        return [o.region.shape for o in self.home.obstacles()]

    def safedec_state(self) -> np.ndarray:
        """(x, y, theta) of the base in the world frame, theta in (-pi, pi]; float64, shape (3,)."""
        if self.data is None:
            self._require_reset()
        return np.array(self._pose())  # three Python floats: float64

    def _path_distance(self, x: float, y: float) -> float:
        return min(sample_field(self.home.grid, self.distance_field, x, y), self._path_cap)

    def target_distance(self, x: float, y: float) -> float:
        """Euclidean distance from (x, y) to the target object's footprint."""
        return self.home.targets[self.target_name].footprint.distance(x, y)

    def target_bearing(self, x: float, y: float, theta: float) -> float:
        """Angle of the target centre relative to heading theta, in (-pi, pi]."""
        tx, ty = self.home.targets[self.target_name].position
        return wrap_angle(math.atan2(ty - y, tx - x) - theta)

    def is_success_pose(self, x: float, y: float, theta: float, distance: Optional[float] = None) -> bool:
        """Whether a pose satisfies the success condition (close enough and facing); ``distance``: its
        ``target_distance(x, y)``, when the caller has it."""
        distance = self.target_distance(x, y) if distance is None else distance
        return distance <= self.success_radius and abs(self.target_bearing(x, y, theta)) <= self.facing_tolerance

    def _require_reset(self) -> None:
        if self.data is None:
            raise RuntimeError("call reset() before using the environment")

    # ------------------------------------------------------------------ step
    def step(self, action):
        self._require_reset()
        # a plain int in range needs none of Discrete.contains' numpy checks (it accepts exactly these)
        if not (type(action) is int and 0 <= action < len(ACTION_TABLE)) and not self.action_space.contains(action):
            raise ValueError(f"action must be an int in [0, {self.action_space.n - 1}], got {action!r}")
        a = int(action)
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        collision = False
        if a != END_ACTION:
            collision = self._primitive(a)
        self._steps += 1
        self._prev_action = a
        pose = self._pose()
        self._trajectory.append(pose)
        terms = self._pose_terms(pose)
        dist = float(terms[PATH_DISTANCE])
        success = self.is_success_pose(*pose, distance=float(terms[TARGET_DISTANCE]))
        terminated = success or a == END_ACTION
        truncated = (not terminated) and self._steps >= self.max_steps
        reward = (self._prev_dist - dist) - 0.01 - (0.1 if collision else 0.0) + (10.0 if success else 0.0)
        self._prev_dist = dist
        self._done = terminated or truncated
        obs = self._observation(terms)
        info = self._info(success, collision, terms)
        return obs, float(reward), bool(terminated), bool(truncated), info

    def _primitive(self, a: int) -> bool:
        """Primitive ``a`` from the current state, run, or replayed when this placement met the same
        state, action and noise before (:class:`~.scene_cache.Transitions`); True on a collision."""
        noise = None if self.motion_noise is None else self.np_random.normal(size=3)
        transitions: Transitions = CACHES["transitions"]
        key = transitions.key(self._placement_key, self.model, self.data, self._state_buffer, a, self.motion_noise, noise)
        known = transitions.replay(key, self.model, self.data)
        if known is not None:
            hit, self._ctrl_v, self._ctrl_w = known
            return hit
        hit = self._run_primitive(a, noise)
        transitions.record(key, self.model, self.data, hit, self._ctrl_v, self._ctrl_w)
        return hit

    def _run_primitive(self, a: int, noise: Optional[np.ndarray] = None) -> bool:
        """Drive the wheels for primitive ``a``; True if the robot touched an obstacle.

        ``noise``: the three standard normals that perturb the goal pose under
        ``motion_noise`` (drawn from the env's generator when not given)."""
        m, d = self.model, self.data
        x, y, th = self._pose()
        prim = ACTION_TABLE[a]
        # the goal pose of the ideal unicycle (the core's); the controller tracks it
        xt, yt, tht = UNICYCLE(np.array([x, y, th]), a).tolist()
        translating = prim["forward"] != 0.0 or prim["lateral"] != 0.0
        if self.motion_noise is not None:
            # The true motion departs from the primitive: the controller tracks a
            # goal pose perturbed per step (the paper's noisy-dynamics ablation).
            sigma_t, sigma_r = self.motion_noise
            nx, ny, nth = self.np_random.normal(size=3) if noise is None else noise
            xt, yt = xt + sigma_t * nx, yt + sigma_t * ny
            tht = wrap_angle(tht + sigma_r * nth)
            translating = translating or sigma_t > 0
        hit, self._ctrl_v, self._ctrl_w = drive(self._scene, m, d, (xt, yt, tht), th, translating)
        return hit

    # ---------------------------------------------------------- observation
    def ray_ranges(self) -> np.ndarray:
        """Ranges (m) of the MuJoCo ray casts around the base, capped at ``ray_range``."""
        x, y, th = self._pose()
        ang = th + self._ray_angles
        vec = self._ray_vec
        vec[0::3] = np.cos(ang)
        vec[1::3] = np.sin(ang)
        vec[2::3] = 0.0
        mujoco.mj_multiRay(
            self.model, self.data, np.array([x, y, RAY_HEIGHT]), vec, self._geomgroup, 1, -1,
            self._ray_geomid, self._ray_dist, None, self.n_rays, self.ray_range,
        )
        r = self._ray_dist.copy()
        r[(r < 0) | (r > self.ray_range)] = self.ray_range
        return r

    def _observation(self, terms: Optional[np.ndarray] = None) -> np.ndarray:
        """The observation at the current pose (``terms``: its pose terms, when the caller has them)."""
        n = self.n_rays
        obs = np.zeros(len(self._obs_low), dtype=np.float64)
        obs[: 10 + n] = self._pose_terms(self._pose()) if terms is None else terms
        if self._prev_action >= 0:
            obs[10 + n + self._prev_action] = 1.0
        obs[15 + n + TARGET_TYPES.index(self.target_name)] = 1.0
        obs[25 + n] = min(self._steps / self.max_steps, 1.0)
        # np.clip's operation (NaN stays NaN) without its Python layers
        return np.minimum(np.maximum(obs, self._obs_low, out=obs), self._obs_high, out=obs).astype(np.float32)

    def waypoint(self, x: float, y: float, lookahead: float = 0.5) -> Tuple[float, float]:
        """The point ``lookahead`` metres ahead along the shortest path from (x, y) to the goal area.

        Falls back to the target centre at the goal or off the free space.
        """
        cell = self.home.grid.cell_of(x, y)
        # a function of the cell for given fields: memoised with them (the oracle asks
        # for the cells around the base at every step, in every cell of an eval)
        memo = self._memo()
        if memo is None:
            return self._waypoint(cell, lookahead)
        key = (cell, lookahead)
        point = memo.get(key)
        if point is None:
            point = memo[key] = self._waypoint(cell, lookahead)
        return point

    def _waypoint(self, cell: Tuple[int, int], lookahead: float) -> Tuple[float, float]:
        grid = self.home.grid
        P = self.planning_field
        if not np.isfinite(P[cell]):
            # the centre is inside the inflated obstacle band: use the best neighbour
            best, best_v = None, math.inf
            for di in range(-2, 3):
                for dj in range(-2, 3):
                    nb = (cell[0] + di, cell[1] + dj)
                    if 0 <= nb[0] < grid.shape[0] and 0 <= nb[1] < grid.shape[1]:
                        v = P[nb]
                        if v < best_v:
                            best, best_v = nb, v
            if best is None:
                return self.home.targets[self.target_name].position
            cell = best
        steps = max(1, int(round(lookahead / grid.resolution)))
        levels, blocked = self.one_way or (None, None)
        path = descend(P, cell, max_len=steps + 1, cell_cost=self.home.cell_cost, levels=levels, blocked=blocked)
        if len(path) <= 1:
            return self.home.targets[self.target_name].position
        return grid.center_of(path[-1])

    def _info(self, success: bool, collision: bool, terms: np.ndarray) -> Dict[str, Any]:
        return {
            "success": bool(success),
            "target": self.target_name,
            "collision": bool(collision),
            "distance_to_target": float(terms[PATH_DISTANCE]),
            "euclidean_distance": float(terms[TARGET_DISTANCE]),
            "layout_seed": int(self.layout_seed),
            "steps": int(self._steps),
        }

    @property
    def trajectory(self) -> np.ndarray:
        """Executed (x, y, theta) states since reset, shape (T + 1, 3)."""
        return np.array(self._trajectory, dtype=np.float64).reshape(-1, 3)

    # ------------------------------------------------------- save / restore
    def safedec_snapshot(self) -> Dict[str, Any]:
        """The full episode state (simulator + bookkeeping + RNG), picklable.

        Restoring it with :meth:`safedec_restore` makes the next ``step`` give
        bit-identical results. It also carries the layout, target and regions,
        so a snapshot taken in another episode can be restored too (the scene
        is then rebuilt).
        """
        self._require_reset()
        m, d = self.model, self.data
        sig = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, sig))
        mujoco.mj_getState(m, d, state, sig)
        return {
            "episode": self._episode,
            "layout_seed": self.layout_seed,
            "target": self.target_name,
            "start_pose": self.start_pose,
            "regions": copy.deepcopy(self.regions),
            "spec_roles": copy.deepcopy(self.spec_roles),
            "mj_state": state,
            "steps": self._steps,
            "trajectory": list(self._trajectory),
            "prev_action": self._prev_action,
            "prev_dist": self._prev_dist,
            "done": self._done,
            "ctrl": (self._ctrl_v, self._ctrl_w),
            "rng": copy.deepcopy(self.np_random.bit_generator.state),
        }

    def safedec_restore(self, snapshot: Dict[str, Any]) -> None:
        """Restore a state taken by :meth:`safedec_snapshot` (see there)."""
        try:
            same = (
                self.data is not None
                and snapshot["episode"] == self._episode
                and snapshot["layout_seed"] == self.layout_seed
                and snapshot["target"] == self.target_name
                and tuple(snapshot["start_pose"]) == tuple(self.start_pose)
                and snapshot["regions"] == self.regions
            )
            if not same:
                self.home = self._get_home(snapshot["layout_seed"])
                self.layout_seed = snapshot["layout_seed"]
                self.target_name = snapshot["target"]
                self._set_fields(self.home, self.target_name)
                self.start_pose = tuple(snapshot["start_pose"])
                self.regions = copy.deepcopy(snapshot["regions"])
                self.spec_roles = copy.deepcopy(snapshot["spec_roles"])
                self._build_model()
                self._episode = snapshot["episode"]
            mujoco.mj_setState(self.model, self.data, snapshot["mj_state"], mujoco.mjtState.mjSTATE_INTEGRATION)
            # derived quantities (positions for rays and renders) from the restored state
            mujoco.mj_forward(self.model, self.data)
            mujoco.mj_setState(self.model, self.data, snapshot["mj_state"], mujoco.mjtState.mjSTATE_INTEGRATION)
            self._steps = snapshot["steps"]
            self._trajectory = list(snapshot["trajectory"])
            self._prev_action = snapshot["prev_action"]
            self._prev_dist = snapshot["prev_dist"]
            self._done = snapshot["done"]
            self._ctrl_v, self._ctrl_w = snapshot["ctrl"]
            self.np_random.bit_generator.state = copy.deepcopy(snapshot["rng"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a SafeNav snapshot (from safedec_snapshot()): {exc}") from None

    # ------------------------------------------------------------- pickling
    def __getstate__(self) -> Dict[str, Any]:
        # MuJoCo renderers hold GL contexts and cannot be pickled; the model is
        # rebuilt from the layout seed, so only kwargs + a snapshot travel.
        state = {"kwargs": self._kwargs, "np_random": self._np_random, "episode": self._episode}
        state["snapshot"] = self.safedec_snapshot() if self.data is not None else None
        return state

    def __setstate__(self, state: Dict[str, Any]) -> None:
        SafeNavEnv.__init__(self, **state["kwargs"])
        self._np_random = state["np_random"]
        self._episode = state["episode"]
        if state["snapshot"] is not None:
            self._episode = -1  # force a rebuild
            self.safedec_restore(state["snapshot"])

    def close(self) -> None:
        self._close_renderers()
        if self.data is not None and self._scene is not None:
            # the next env on this scene reuses the MjData; this env needs a reset() again
            self._scene.give_back(self.model, self.data)
            self.model = self.data = None  # type: ignore[assignment]
        super().close()
