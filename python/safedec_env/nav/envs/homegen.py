"""Procedural homes for SafeNav: floor plans, doorways, furniture and named targets.

A home is generated from an integer seed alone (``generate_home(seed, ...)``),
so the same seed always gives the same home. The floor plan is a binary space
partition of a ``width x depth`` rectangle into rooms; every split line gets
one wall with one doorway, which keeps all rooms connected (each split joins
two already-connected halves). Furniture is placed per room type against the
walls or in the open, away from doorways, and some pieces are *target
objects* ("sofa", "bed", "fridge", "mug", ...) an object-goal task can ask
for. Everything is axis-aligned, which keeps footprints exact for the
occupancy grid and the renderer.

>>> h = generate_home(7, width=8.0, depth=6.0, n_rooms=4)
>>> len(h.rooms)
4
>>> h2 = generate_home(7, width=8.0, depth=6.0, n_rooms=4)
>>> h.fingerprint() == h2.fingerprint()
True
>>> sorted(h.targets)[:2] == sorted(h2.targets)[:2]
True
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from safedec_env._core import Region

from .planning import OccupancyGrid, clearance_costs, rasterize_many

#: All target object types, in the fixed order of the observation's one-hot.
TARGET_TYPES: Tuple[str, ...] = (
    "sofa",
    "tv",
    "table",
    "plant",
    "bed",
    "wardrobe",
    "fridge",
    "mug",
    "toilet",
    "sink",
)

WALL_THICKNESS = 0.1
WALL_HEIGHT = 1.0
MIN_ROOM = 2.4  # metres; smallest room side the partition may create
DOOR_MIN, DOOR_MAX = 0.95, 1.15  # doorway widths (robot is 0.4 m wide)
PLAN_RESOLUTION = 0.1  # metres per occupancy cell
ROBOT_RADIUS = 0.2
PLAN_INFLATE = ROBOT_RADIUS + 0.06  # robot radius + clearance for the planner

# Room types and the furniture each may contain, in placement order.
_ROOM_TYPES = ["living_room", "kitchen", "bedroom", "bathroom", "bedroom", "study", "living_room"]
_ROOM_FURNITURE = {
    "living_room": ["sofa", "tv", "table", "plant"],
    "kitchen": ["fridge", "counter", "table", "plant"],
    "bedroom": ["bed", "wardrobe", "plant"],
    "bathroom": ["toilet", "sink"],
    "study": ["table", "wardrobe", "plant", "sofa"],
}
# name: (along-wall width, depth, height, shape, placement, rgba)
_CATALOG = {
    "sofa": (1.8, 0.8, 0.8, "box", "wall", (0.55, 0.25, 0.2, 1)),
    "tv": (1.2, 0.4, 1.0, "box", "wall", (0.1, 0.1, 0.12, 1)),
    "table": (1.1, 0.7, 0.75, "box", "free", (0.6, 0.45, 0.3, 1)),
    "plant": (0.5, 0.5, 1.0, "cylinder", "free", (0.2, 0.6, 0.25, 1)),
    "bed": (1.5, 2.0, 0.5, "box", "wall", (0.7, 0.7, 0.9, 1)),
    "wardrobe": (1.2, 0.6, 1.8, "box", "wall", (0.45, 0.3, 0.2, 1)),
    "fridge": (0.8, 0.7, 1.8, "box", "wall", (0.9, 0.9, 0.95, 1)),
    "counter": (1.6, 0.6, 0.9, "box", "wall", (0.75, 0.7, 0.6, 1)),
    "toilet": (0.45, 0.7, 0.8, "box", "wall", (0.95, 0.95, 0.95, 1)),
    "sink": (0.6, 0.5, 0.9, "box", "wall", (0.8, 0.85, 0.9, 1)),
}
FURNITURE_GAP = 0.65  # free passage kept between furniture pieces
DOOR_CLEARANCE = 0.9  # kept free on each side of a doorway


@dataclass
class Room:
    """An axis-aligned room ``[x0, x1] x [y0, y1]`` (wall centre lines)."""

    x0: float
    y0: float
    x1: float
    y1: float
    kind: str = "room"

    @property
    def center(self) -> Tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)


@dataclass
class Box:
    """A static box obstacle: footprint ``[x0, x1] x [y0, y1]``, height ``h``."""

    name: str
    x0: float
    y0: float
    x1: float
    y1: float
    h: float
    rgba: Tuple[float, float, float, float]
    shape: str = "box"  # "box" or "cylinder" (cylinder inscribed in the footprint)

    @property
    def center(self) -> Tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    @property
    def region(self) -> Region:
        """The footprint as the core's region (box, or the inscribed circle of a cylinder)."""
        region = self.__dict__.get("_region")
        if region is None:
            if self.shape == "cylinder":
                shape = {"type": "circle", "center": list(self.center), "radius": (self.x1 - self.x0) / 2}
            else:
                shape = {"type": "box", "min": [self.x0, self.y0], "max": [self.x1, self.y1]}
            # not a dataclass field: fingerprints and equality see the geometry only
            region = self.__dict__["_region"] = Region(shape)
        return region

    def distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to this footprint (0 inside), by the core's geometry."""
        return self.region.distance(x, y)


@dataclass
class Target:
    """A named goal object: its footprint (for the success distance) and room."""

    name: str
    footprint: Box
    room: int

    @property
    def position(self) -> Tuple[float, float]:
        return self.footprint.center


@dataclass
class Door:
    """A doorway gap in a wall: centre, width, and wall orientation."""

    x: float
    y: float
    width: float
    vertical_wall: bool  # True: the wall runs along y (x = const)


@dataclass
class Home:
    """A generated home: rooms, walls, doors, furniture, targets and its planning grid."""

    seed: int
    width: float
    depth: float
    rooms: List[Room]
    walls: List[Box]
    doors: List[Door]
    furniture: List[Box]
    targets: Dict[str, Target]
    grid: OccupancyGrid = field(repr=False)
    #: like ``grid`` but inflated by the bare robot radius (+3 cm): a blocked cell here
    #: means the robot body would touch an obstacle, not merely lose planning clearance
    collision_grid: Optional[OccupancyGrid] = field(default=None, repr=False)
    #: per-cell traversal costs of ``grid`` preferring clearance (planning.clearance_costs)
    cell_cost: Optional[np.ndarray] = field(default=None, repr=False)

    def obstacles(self) -> List[Box]:
        """Every physical obstacle (walls and furniture)."""
        return self.walls + self.furniture

    def fingerprint(self) -> str:
        """A hash of the geometry, to compare homes (same seed -> same fingerprint)."""
        payload = {
            "rooms": [asdict(r) for r in self.rooms],
            "walls": [asdict(w) for w in self.walls],
            "furniture": [asdict(f) for f in self.furniture],
            "targets": sorted(self.targets),
        }
        blob = json.dumps(payload, sort_keys=True, default=float).encode()
        return hashlib.sha1(blob).hexdigest()

    def room_of(self, x: float, y: float) -> int:
        """Index of the room containing (x, y), or -1."""
        for k, r in enumerate(self.rooms):
            if r.x0 <= x <= r.x1 and r.y0 <= y <= r.y1:
                return k
        return -1


def validate_size(width: float, depth: float, n_rooms: Optional[int]) -> None:
    """Raise ValueError if a home of this size / room count cannot be built."""
    for name, v in (("width", width), ("depth", depth)):
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"layout_size {name} must be a finite number of metres, got {v!r}")
        if v < 3.0 or v > 30.0:
            raise ValueError(f"layout_size {name}={v} m is outside the allowed range [3, 30] m")
    if n_rooms is not None:
        if not isinstance(n_rooms, (int, np.integer)) or isinstance(n_rooms, bool):
            raise TypeError(f"rooms must be an int or None, got {type(n_rooms).__name__}")
        cap = max_rooms(width, depth)
        if n_rooms < 1 or n_rooms > cap:
            raise ValueError(
                f"rooms={n_rooms} is impossible for a {width} x {depth} m home: "
                f"allowed 1..{cap} (rooms are at least {MIN_ROOM} m on a side)"
            )


def max_rooms(width: float, depth: float) -> int:
    """Largest room count the partition can always reach for this size."""
    return max(1, int(width // MIN_ROOM) * int(depth // MIN_ROOM))


def _partition(rng: np.random.Generator, width: float, depth: float, n_rooms: int):
    """Binary space partition into ``n_rooms`` leaves; returns leaves and split lines.

    A split is ``(vertical, coord, lo, hi, left_leaves, right_leaves)`` meaning a
    wall on ``x = coord`` (vertical) or ``y = coord`` spanning ``[lo, hi]``.
    Splits are deterministic in ``rng``. We always split the largest leaf along
    its longer side, so rooms stay reasonably square.
    """
    leaves = [(0.0, 0.0, width, depth)]
    splits = []
    for _ in range(n_rooms - 1):
        order = sorted(range(len(leaves)), key=lambda k: -((leaves[k][2] - leaves[k][0]) * (leaves[k][3] - leaves[k][1])))
        done = False
        for k in order:
            x0, y0, x1, y1 = leaves[k]
            w, d = x1 - x0, y1 - y0
            options = []
            if w >= 2 * MIN_ROOM:
                options.append(True)
            if d >= 2 * MIN_ROOM:
                options.append(False)
            if not options:
                continue
            vertical = options[0] if len(options) == 1 else (w >= d if rng.random() < 0.8 else w < d)
            span = w if vertical else d
            lo = MIN_ROOM / span
            frac = rng.uniform(max(lo, 0.35), min(1 - lo, 0.65)) if lo < 0.5 else 0.5
            if vertical:
                c = round(x0 + frac * w, 2)
                a, b = (x0, y0, c, y1), (c, y0, x1, y1)
                splits.append((True, c, y0, y1))
            else:
                c = round(y0 + frac * d, 2)
                a, b = (x0, y0, x1, c), (x0, c, x1, y1)
                splits.append((False, c, x0, x1))
            leaves[k] = a
            leaves.append(b)
            done = True
            break
        if not done:
            break
    return leaves, splits


def _door_intervals(vertical: bool, c: float, lo: float, hi: float, leaves) -> List[Tuple[float, float]]:
    """Sub-intervals of a split line along which the rooms on both sides are fixed.

    A doorway must lie inside one such interval, otherwise it would open onto a
    perpendicular wall (a T-junction).
    """
    cuts = {lo, hi}
    eps = 1e-6
    for x0, y0, x1, y1 in leaves:
        if vertical and (abs(x0 - c) < eps or abs(x1 - c) < eps):
            cuts.update(v for v in (y0, y1) if lo < v < hi)
        if not vertical and (abs(y0 - c) < eps or abs(y1 - c) < eps):
            cuts.update(v for v in (x0, x1) if lo < v < hi)
    pts = sorted(cuts)
    return list(zip(pts[:-1], pts[1:]))


def _wall_boxes(vertical: bool, c: float, lo: float, hi: float, gaps, name: str) -> List[Box]:
    """Wall pieces along a line, leaving the given (a, b) gaps open."""
    t = WALL_THICKNESS / 2
    pieces = []
    cur = lo - t
    for a, b in sorted(gaps):
        if a - cur > 1e-6:
            pieces.append((cur, a))
        cur = b
    if hi + t - cur > 1e-6:
        pieces.append((cur, hi + t))
    rgba = (0.82, 0.8, 0.76, 1.0)
    out = []
    for k, (a, b) in enumerate(pieces):
        if vertical:
            out.append(Box(f"{name}_{k}", c - t, a, c + t, b, WALL_HEIGHT, rgba))
        else:
            out.append(Box(f"{name}_{k}", a, c - t, b, c + t, WALL_HEIGHT, rgba))
    return out


def _overlaps(a: Box, b: Box, gap: float) -> bool:
    return not (a.x1 + gap <= b.x0 or b.x1 + gap <= a.x0 or a.y1 + gap <= b.y0 or b.y1 + gap <= a.y0)


def rasterize_obstacles(
    walls: List[Box], furniture: List[Box], width: float, depth: float, resolution: float, inflates: Tuple[float, ...]
) -> List[OccupancyGrid]:
    """Occupancy grids of a home's walls and furniture (cylinders as circles) over its floor and a 0.2 m rim,
    one per inflation (``planning.rasterize_many``): the home's own grids, or others at another resolution."""
    boxes = [(b.x0, b.y0, b.x1, b.y1) for b in walls + [f for f in furniture if f.shape == "box"]]
    circles = [(f.center[0], f.center[1], (f.x1 - f.x0) / 2) for f in furniture if f.shape == "cylinder"]
    bounds = (-0.2, -0.2, width + 0.2, depth + 0.2)
    return rasterize_many(boxes, circles, bounds, resolution, inflates)


def generate_home(
    seed: int,
    width: float = 8.0,
    depth: float = 6.0,
    n_rooms: Optional[int] = None,
) -> Home:
    """Generate a home deterministically from ``seed``.

    ``width`` x ``depth`` is the outer size in metres; ``n_rooms`` the room
    count (None: drawn from the seed between 2 and the size's capacity, at most
    6). Raises ValueError for impossible sizes.
    """
    validate_size(width, depth, n_rooms)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x5AFE]))
    cap = max_rooms(width, depth)
    if n_rooms is None:
        n_rooms = int(rng.integers(min(2, cap), min(cap, 6) + 1))
    leaves, splits = _partition(rng, width, depth, n_rooms)
    kinds = list(_ROOM_TYPES)
    order = rng.permutation(len(leaves))
    rooms = [
        Room(leaves[k][0], leaves[k][1], leaves[k][2], leaves[k][3], kind=kinds[n % len(kinds)])
        for n, k in enumerate(order)
    ]

    walls: List[Box] = []
    doors: List[Door] = []
    # outer walls (no doors)
    walls += _wall_boxes(False, 0.0, 0.0, width, [], "wall_s")
    walls += _wall_boxes(False, depth, 0.0, width, [], "wall_n")
    walls += _wall_boxes(True, 0.0, 0.0, depth, [], "wall_w")
    walls += _wall_boxes(True, width, 0.0, depth, [], "wall_e")
    for s, (vertical, c, lo, hi) in enumerate(splits):
        intervals = _door_intervals(vertical, c, lo, hi, leaves)
        dw = float(rng.uniform(DOOR_MIN, DOOR_MAX))
        margin = 0.25 + WALL_THICKNESS / 2
        usable = [(a, b) for a, b in intervals if b - a >= dw + 2 * margin]
        if not usable:  # fall back to the longest interval, narrowing the door
            a, b = max(intervals, key=lambda ab: ab[1] - ab[0])
            dw = max(0.8, min(dw, (b - a) - 2 * margin))
            usable = [(a, b)]
        a, b = usable[int(rng.integers(len(usable)))]
        mid = float(rng.uniform(a + margin + dw / 2, max(a + margin + dw / 2, b - margin - dw / 2)))
        gap = (round(mid - dw / 2, 3), round(mid + dw / 2, 3))
        walls += _wall_boxes(vertical, c, lo, hi, [gap], f"wall_{s}")
        if vertical:
            doors.append(Door(c, mid, dw, True))
        else:
            doors.append(Door(mid, c, dw, False))

    # Keep-out boxes in front of doorways so furniture never blocks a passage.
    keepout = []
    for d in doors:
        half = d.width / 2 + 0.15
        if d.vertical_wall:
            keepout.append(Box("door", d.x - DOOR_CLEARANCE, d.y - half, d.x + DOOR_CLEARANCE, d.y + half, 0, (0, 0, 0, 0)))
        else:
            keepout.append(Box("door", d.x - half, d.y - DOOR_CLEARANCE, d.x + half, d.y + DOOR_CLEARANCE, 0, (0, 0, 0, 0)))

    furniture: List[Box] = []
    targets: Dict[str, Target] = {}
    t = WALL_THICKNESS / 2
    for ri, room in enumerate(rooms):
        items = list(_ROOM_FURNITURE.get(room.kind, ["table"]))
        # a random subset, in random order, so rooms of one kind differ
        keep = [it for it in items if rng.random() < 0.8]
        rng.shuffle(keep)
        for item in keep:
            tname = "mug" if item == "counter" else item
            if tname in targets:
                continue  # one object per target type keeps "find the X" unambiguous
            wdt, dep, hgt, shape, place, rgba = _CATALOG[item]
            placed = None
            for _ in range(25):
                x0: Optional[float]
                y0: Optional[float]
                if place == "wall":
                    side = int(rng.integers(4))
                    if side in (0, 1):  # south / north wall: along x
                        fx, fy = wdt, dep
                        x0 = rng.uniform(room.x0 + t, room.x1 - t - fx) if room.x1 - room.x0 - 2 * t > fx else None
                        y0 = room.y0 + t + 0.02 if side == 0 else room.y1 - t - 0.02 - fy
                    else:  # west / east wall: along y
                        fx, fy = dep, wdt
                        y0 = rng.uniform(room.y0 + t, room.y1 - t - fy) if room.y1 - room.y0 - 2 * t > fy else None
                        x0 = room.x0 + t + 0.02 if side == 2 else room.x1 - t - 0.02 - fx
                    if x0 is None or y0 is None:
                        continue
                else:
                    fx, fy = (wdt, dep) if rng.random() < 0.5 else (dep, wdt)
                    lo_x, hi_x = room.x0 + t + 0.5, room.x1 - t - 0.5 - fx
                    lo_y, hi_y = room.y0 + t + 0.5, room.y1 - t - 0.5 - fy
                    if hi_x <= lo_x or hi_y <= lo_y:
                        continue
                    x0, y0 = float(rng.uniform(lo_x, hi_x)), float(rng.uniform(lo_y, hi_y))
                assert x0 is not None and y0 is not None
                cand = Box(item, round(float(x0), 3), round(float(y0), 3), round(float(x0 + fx), 3), round(float(y0 + fy), 3), hgt, rgba, shape)
                if any(_overlaps(cand, o, FURNITURE_GAP) for o in furniture):
                    continue
                if any(_overlaps(cand, k, 0.0) for k in keepout):
                    continue
                placed = cand
                break
            if placed is None:
                continue
            furniture.append(placed)
            if item == "counter":
                # the mug stands on the counter, near its front edge
                cx, cy = placed.center
                mx, my = cx, cy
                if placed.y0 <= room.y0 + t + 0.05:
                    my = placed.y1 - 0.12
                elif placed.y1 >= room.y1 - t - 0.05:
                    my = placed.y0 + 0.12
                elif placed.x0 <= room.x0 + t + 0.05:
                    mx = placed.x1 - 0.12
                else:
                    mx = placed.x0 + 0.12
                mug = Box("mug", mx - 0.05, my - 0.05, mx + 0.05, my + 0.05, placed.h + 0.1, (0.85, 0.15, 0.1, 1), "cylinder")
                targets["mug"] = Target("mug", mug, ri)
            else:
                targets[item] = Target(item, placed, ri)

    grid, collision_grid = rasterize_obstacles(walls, furniture, width, depth, PLAN_RESOLUTION, (PLAN_INFLATE, ROBOT_RADIUS + 0.03))
    return Home(int(seed), float(width), float(depth), rooms, walls, doors, furniture, targets, grid, collision_grid,
                clearance_costs(grid))
