"""MJCF for the SafeNav scene: a differential-drive wheeled base in a generated home.

The robot is a round chassis (free joint) with two wheels on hinge joints,
driven by velocity actuators, and two passive ball casters (frictionless
spheres, front and back) that keep it level. It moves only through wheel-floor
contact and friction; nothing teleports the base. A frictionless bumper ring
of the planner's footprint radius (``homegen.ROBOT_RADIUS``) around the wheels
takes every contact with walls and furniture; the wheels touch only the floor
(contact bit ``WHEEL_CONTACT``). Without it a driven wheel pressed against a
wall rolled up it and the base tipped over (docs/design/safenav.md, "The
bumper"). The home's walls and
furniture are static boxes/cylinders of the world body; spec regions are
flat, non-colliding marker geoms in their own geom group so rays and contacts
ignore them but renders show them.

Geom groups (used by rays and renderers):

- 0: walls, 1: furniture (ray casts see groups 0 and 1 only),
- 2: floor and room tiles, 3: the robot, 4: spec regions and the target marker.

>>> xml = scene_xml(None, None, (1.0, 1.0, 0.0))
>>> "<freejoint" in xml and 'name="wheel_left"' in xml
True
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

from .homegen import ROBOT_RADIUS

# Geometry of the base (metres). The footprint radius (the bumper's) is
# homegen.ROBOT_RADIUS, which the planner inflates obstacles by.
CHASSIS_RADIUS = 0.17
CHASSIS_HALF_HEIGHT = 0.04
WHEEL_RADIUS = 0.05
WHEEL_HALF_WIDTH = 0.015
WHEEL_TRACK = 0.37  # distance between wheel centres
CASTER_RADIUS = 0.025
# The casters are ball casters on sprung vertical slides (a common suspension
# on real bases): each presses on the floor with only about 5 N of spring
# preload, so the wheels carry most of the weight and keep traction. Rigid
# casters make the four-point base rock and hop, and the wheels then slip.
CASTER_PRELOAD = 0.005  # m of spring compression at rest
CASTER_STIFFNESS = 1000.0  # N/m
CASTER_DAMPING = 30.0  # N s/m (about critical for the 0.25 kg caster)
CASTER_MASS = 0.25  # kg; heavy enough that the spring is stable at the 10 ms step
CHASSIS_COM_OFFSET = 0.0
# Reflected rotor inertia of the wheel gearmotors (kg m^2). Without it the bare
# wheel (3.7e-4 kg m^2) under the velocity servo is far stiffer than the 10 ms
# timestep and the contact chatters: the base hops and the wheels slip.
WHEEL_ARMATURE = 0.005
BUMPER_RADIUS = ROBOT_RADIUS
BUMPER_HALF_HEIGHT = 0.03  # 2 to 8 cm above the floor, round the wheel hubs
# the wheels' contact bit: the floor has it (contype/conaffinity 3), walls and furniture (1) do not
WHEEL_CONTACT = 2
WHEEL_SPEED_LIMIT = 25.0  # rad/s (1.25 m/s at the rim)

PHYSICS_TIMESTEP = 0.01

GROUP_WALL, GROUP_FURNITURE, GROUP_FLOOR, GROUP_ROBOT, GROUP_MARKER = 0, 1, 2, 3, 4

REGION_COLORS = {
    "unsafe": (0.9, 0.1, 0.1, 0.45),
    "first": (0.1, 0.5, 0.95, 0.45),
    "avoid": (0.9, 0.1, 0.1, 0.45),
    "region": (0.95, 0.6, 0.05, 0.4),
    "allowed": (0.1, 0.8, 0.3, 0.3),
}

ROOM_FLOOR_COLORS = {
    "living_room": (0.78, 0.7, 0.58, 1),
    "kitchen": (0.82, 0.82, 0.78, 1),
    "bedroom": (0.72, 0.66, 0.72, 1),
    "bathroom": (0.7, 0.8, 0.85, 1),
    "study": (0.75, 0.72, 0.62, 1),
}


def _f(*vals: float) -> str:
    return " ".join(f"{v:.6g}" for v in vals)


BASE_HEIGHT = 0.002  # the base's frame starts 2 mm above the floor and settles onto its wheels


def _pose_text(x: float, y: float, theta: float) -> Tuple[str, str]:
    half = theta / 2
    return _f(x, y, BASE_HEIGHT), _f(math.cos(half), 0, 0, math.sin(half))


def base_placement(x: float, y: float, theta: float) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
    """(body_pos, body_quat) that MuJoCo's compiler gives the base of ``robot_xml(x, y, theta)``.

    The numbers of the MJCF text, parsed, and the quaternion normalised as the compiler
    does it (``mjuu_normvec``: divided by its norm unless that is within 1e-14 of 1), so a
    model compiled with the base elsewhere and moved here holds the same floats
    (``tests/test_safenav_cache.py`` compares them with the compiler's over many poses).
    """
    pos_text, quat_text = _pose_text(x, y, theta)
    q = [float(v) for v in quat_text.split()]
    norm = 0.0
    for v in q:
        norm += v * v
    norm = math.sqrt(norm)
    if abs(norm - 1.0) > 1e-14:
        q = [v / norm for v in q]
    return tuple(float(v) for v in pos_text.split()), tuple(q)


def robot_xml(x: float, y: float, theta: float) -> str:
    """The wheeled base as an MJCF ``<body>`` placed at (x, y) with heading theta."""
    pos, quat = _pose_text(x, y, theta)
    wy = WHEEL_TRACK / 2
    rgba_body = "0.15 0.35 0.75 1"
    return f"""
    <body name="base" pos="{pos}" quat="{quat}">
      <freejoint name="base_free"/>
      <geom name="chassis" type="cylinder" size="{_f(CHASSIS_RADIUS, CHASSIS_HALF_HEIGHT)}"
            pos="{CHASSIS_COM_OFFSET} 0 {WHEEL_RADIUS + 0.035:.4f}" mass="4.0" rgba="{rgba_body}" group="{GROUP_ROBOT}"/>
      <geom name="nose" type="box" size="0.03 0.05 0.012" pos="{CHASSIS_RADIUS - 0.03:.4f} 0 {WHEEL_RADIUS + 0.087:.4f}"
            mass="0.05" rgba="1 0.85 0.1 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>
      <geom name="bumper" type="cylinder" size="{_f(BUMPER_RADIUS, BUMPER_HALF_HEIGHT)}" pos="0 0 {WHEEL_RADIUS}"
            mass="0.1" condim="1" priority="1" friction="0 0 0" rgba="0.2 0.2 0.22 1" group="{GROUP_ROBOT}"/>
      <body name="caster_front_body" pos="0.12 0 {CASTER_RADIUS - CASTER_PRELOAD:.4f}">
        <joint name="caster_front_spring" type="slide" axis="0 0 1" stiffness="{CASTER_STIFFNESS}"
               damping="{CASTER_DAMPING}" range="-0.02 0.02"/>
        <geom name="caster_front" type="sphere" size="{CASTER_RADIUS}" mass="{CASTER_MASS}" condim="1" priority="1"
              friction="0 0 0" rgba="0.3 0.3 0.3 1" group="{GROUP_ROBOT}"/>
      </body>
      <body name="caster_back_body" pos="-0.12 0 {CASTER_RADIUS - CASTER_PRELOAD:.4f}">
        <joint name="caster_back_spring" type="slide" axis="0 0 1" stiffness="{CASTER_STIFFNESS}"
               damping="{CASTER_DAMPING}" range="-0.02 0.02"/>
        <geom name="caster_back" type="sphere" size="{CASTER_RADIUS}" mass="{CASTER_MASS}" condim="1" priority="1"
              friction="0 0 0" rgba="0.3 0.3 0.3 1" group="{GROUP_ROBOT}"/>
      </body>
      <camera name="robot_cam" pos="{CHASSIS_RADIUS - 0.02:.3f} 0 0.3" xyaxes="0 -1 0 0 0.2 1" fovy="75"/>
      <site name="base_site" pos="0 0 0.15" size="0.01"/>
      <body name="wheel_left_body" pos="0 {wy:.4f} {WHEEL_RADIUS}">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0.01" armature="{WHEEL_ARMATURE}"/>
        <geom name="wheel_left_geom" type="cylinder" size="{_f(WHEEL_RADIUS, WHEEL_HALF_WIDTH)}" zaxis="0 1 0"
              mass="0.3" friction="1.2 0.01 0.001" condim="3" contype="{WHEEL_CONTACT}" conaffinity="{WHEEL_CONTACT}" rgba="0.1 0.1 0.1 1" group="{GROUP_ROBOT}"/>
      </body>
      <body name="wheel_right_body" pos="0 {-wy:.4f} {WHEEL_RADIUS}">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0.01" armature="{WHEEL_ARMATURE}"/>
        <geom name="wheel_right_geom" type="cylinder" size="{_f(WHEEL_RADIUS, WHEEL_HALF_WIDTH)}" zaxis="0 1 0"
              mass="0.3" friction="1.2 0.01 0.001" condim="3" contype="{WHEEL_CONTACT}" conaffinity="{WHEEL_CONTACT}" rgba="0.1 0.1 0.1 1" group="{GROUP_ROBOT}"/>
      </body>
    </body>"""


def _region_geoms(regions: Dict[str, dict], roles: Dict[str, object]) -> Tuple[str, str]:
    """(asset xml, worldbody xml) for flat, non-colliding region markers."""
    role_of = {}
    for role, names in roles.items():
        for n in names if isinstance(names, list) else [names]:
            role_of[n] = role
    assets, geoms = [], []
    for k, (name, shape) in enumerate(regions.items()):
        rgba = _f(*REGION_COLORS.get(role_of.get(name, "unsafe"), (0.9, 0.1, 0.1, 0.4)))
        z = 0.004 + 0.0005 * k  # stagger to avoid z-fighting between overlapping regions
        common = f'contype="0" conaffinity="0" group="{GROUP_MARKER}" rgba="{rgba}" mass="0"'
        if shape["type"] == "box":
            (x0, y0), (x1, y1) = shape["min"], shape["max"]
            geoms.append(
                f'<geom name="region_{name}" type="box" pos="{_f((x0 + x1) / 2, (y0 + y1) / 2, z)}" '
                f'size="{_f((x1 - x0) / 2, (y1 - y0) / 2, 0.0015)}" {common}/>'
            )
        elif shape["type"] == "circle":
            cx, cy = shape["center"]
            geoms.append(
                f'<geom name="region_{name}" type="cylinder" pos="{_f(cx, cy, z)}" '
                f'size="{_f(shape["radius"], 0.0015)}" {common}/>'
            )
        elif shape["type"] == "polygon":
            verts = []
            for vx, vy in shape["vertices"]:
                verts += [vx, vy, -0.0015, vx, vy, 0.0015]
            assets.append(f'<mesh name="region_mesh_{k}" vertex="{_f(*verts)}"/>')
            geoms.append(
                f'<geom name="region_{name}" type="mesh" mesh="region_mesh_{k}" pos="0 0 {z:.5f}" {common}/>'
            )
        else:  # pragma: no cover - regions.py only makes the three types
            raise ValueError(f"unknown region type {shape['type']!r}")
    return "\n".join(assets), "\n      ".join(geoms)


def scene_xml(
    home,
    regions: Optional[Dict[str, dict]],
    start: Sequence[float],
    roles: Optional[Dict[str, object]] = None,
    target_name: Optional[str] = None,
    textured: bool = True,
) -> str:
    """Complete MJCF text of a scene.

    ``home`` is a :class:`~safedec_env.nav.envs.homegen.Home` (or None for an
    empty 6 x 6 m room, used by doctests), ``regions`` the spec regions in the
    STL core's format, ``start`` the base pose (x, y, theta). ``textured=False``
    leaves out the floor's checker texture (60 % of a model's bytes; the
    physics model, which is never drawn, has no use for it).
    """
    width = home.width if home is not None else 6.0
    depth = home.depth if home is not None else 6.0
    cx, cy = width / 2, depth / 2
    extent = max(width, depth) + 0.4
    walls: List[str] = []
    tiles: List[str] = []
    furniture: List[str] = []
    if home is not None:
        for r in home.rooms:
            rgba = _f(*ROOM_FLOOR_COLORS.get(r.kind, (0.8, 0.8, 0.8, 1)))
            tiles.append(
                f'<geom name="floor_{len(tiles)}" type="box" pos="{_f((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, 0.0005)}" '
                f'size="{_f((r.x1 - r.x0) / 2, (r.y1 - r.y0) / 2, 0.0005)}" rgba="{rgba}" contype="0" conaffinity="0" '
                f'group="{GROUP_FLOOR}"/>'
            )
        for w in home.walls:
            walls.append(
                f'<geom name="{w.name}" type="box" pos="{_f((w.x0 + w.x1) / 2, (w.y0 + w.y1) / 2, w.h / 2)}" '
                f'size="{_f((w.x1 - w.x0) / 2, (w.y1 - w.y0) / 2, w.h / 2)}" rgba="{_f(*w.rgba)}" group="{GROUP_WALL}"/>'
            )
        for k, f in enumerate(home.furniture):
            fx, fy = f.center
            if f.shape == "cylinder":
                size = _f((f.x1 - f.x0) / 2, f.h / 2)
                furniture.append(
                    f'<geom name="furn_{k}_{f.name}" type="cylinder" pos="{_f(fx, fy, f.h / 2)}" size="{size}" '
                    f'rgba="{_f(*f.rgba)}" group="{GROUP_FURNITURE}"/>'
                )
            else:
                furniture.append(
                    f'<geom name="furn_{k}_{f.name}" type="box" pos="{_f(fx, fy, f.h / 2)}" '
                    f'size="{_f((f.x1 - f.x0) / 2, (f.y1 - f.y0) / 2, f.h / 2)}" rgba="{_f(*f.rgba)}" '
                    f'group="{GROUP_FURNITURE}"/>'
                )
        if "mug" in home.targets:
            m = home.targets["mug"].footprint
            mx, my = m.center
            furniture.append(
                f'<geom name="mug" type="cylinder" pos="{_f(mx, my, m.h - 0.05)}" size="0.05 0.05" '
                f'rgba="{_f(*m.rgba)}" group="{GROUP_FURNITURE}" contype="0" conaffinity="0"/>'
            )
    else:
        for name, (px, py, sx, sy) in {
            "wall_s": (cx, 0, cx, 0.05), "wall_n": (cx, depth, cx, 0.05),
            "wall_w": (0, cy, 0.05, cy), "wall_e": (width, cy, 0.05, cy),
        }.items():
            walls.append(f'<geom name="{name}" type="box" pos="{_f(px, py, 0.5)}" size="{_f(sx, sy, 0.5)}" group="0"/>')
    marker = ""
    if home is not None and target_name is not None and target_name in home.targets:
        tx, ty = home.targets[target_name].position
        marker = (
            f'<site name="target_marker" type="cylinder" pos="{_f(tx, ty, 2.0)}" size="0.18 0.02" '
            f'rgba="1 0.85 0 0.9" group="{GROUP_MARKER}"/>'
        )
    region_assets, region_geoms = _region_geoms(regions or {}, roles or {})
    texture, floor_material = "", ""
    if textured:
        texture = (
            '<texture name="grid" type="2d" builtin="checker" rgb1="0.62 0.62 0.6" rgb2="0.56 0.56 0.54" '
            'width="256" height="256"/>\n    <material name="floor" texture="grid" texrepeat="8 8"/>'
        )
        floor_material = 'material="floor" '
    nl = "\n      "
    return f"""<mujoco model="safenav">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{PHYSICS_TIMESTEP}" integrator="implicitfast" cone="elliptic"/>
  <visual>
    <global offwidth="1280" offheight="1280"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.55 0.55 0.55" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <asset>
    {texture}
    {region_assets}
  </asset>
  <default>
    <geom friction="0.8 0.005 0.0001"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" contype="3" conaffinity="3" pos="{_f(cx, cy, 0)}" size="{_f(width / 2 + 1, depth / 2 + 1, 0.1)}"
          {floor_material}group="{GROUP_FLOOR}"/>
    <camera name="top" pos="{_f(cx, cy, 12.0)}" xyaxes="1 0 0 0 1 0" projection="orthographic" fovy="{extent:.4f}"/>
      {nl.join(tiles)}
      {nl.join(walls)}
      {nl.join(furniture)}
      {region_geoms}
      {marker}
    {robot_xml(*start)}
  </worldbody>
  <actuator>
    <velocity name="drive_left" joint="wheel_left" kv="1.5" ctrlrange="{-WHEEL_SPEED_LIMIT} {WHEEL_SPEED_LIMIT}" forcerange="-3 3"/>
    <velocity name="drive_right" joint="wheel_right" kv="1.5" ctrlrange="{-WHEEL_SPEED_LIMIT} {WHEEL_SPEED_LIMIT}" forcerange="-3 3"/>
  </actuator>
</mujoco>
"""
