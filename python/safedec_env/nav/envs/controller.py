"""The controller that runs a SafeNav primitive: wheel speeds that track the primitive's goal pose.

:func:`drive` is the loop of ``SafeNavEnv._run_primitive`` (the env computes the goal pose, with the
motion noise, and hands it over): trapezoid speed profiles under acceleration limits, one control
tick per ``CONTROL_PERIOD_STEPS`` physics steps, contact checks only where contact is possible
(:class:`~.scene_cache.Scene`'s clear grid).
"""

from __future__ import annotations

import math
from typing import Tuple

import mujoco

from safedec_env._core import wrap_angle

from .robot import PHYSICS_TIMESTEP, WHEEL_RADIUS, WHEEL_TRACK
from .scene_cache import FAST_SPEED, Scene

# Low-level controller (why these numbers: a 0.25 m move with the 3 m/s^2
# acceleration limit takes ~0.55 s, a 30 degree turn ~0.45 s; the limit keeps
# the wheels from slipping, which the velocity actuators otherwise do when a
# step change of speed is commanded).
CONTROL_PERIOD_STEPS = 2  # physics steps (10 ms) per controller tick (50 Hz)
PRIMITIVE_TICKS = 30  # controller ticks per primitive (0.6 s of simulated time)
MAX_SPEED = 0.8  # m/s
MAX_ACCEL = 3.0  # m/s^2
MAX_YAW_RATE = 3.0  # rad/s
MAX_YAW_ACCEL = 14.0  # rad/s^2


def drive(scene: Scene, m: mujoco.MjModel, d: mujoco.MjData, goal: Tuple[float, float, float], th: float,
          translating: bool) -> Tuple[bool, float, float]:
    """Runs the controller for one primitive from ``d``'s state (the base at heading ``th``) towards ``goal``
    (x, y, theta; ``translating``: whether it moves the base, not only turns it): (whether the base touched
    an obstacle, the last commanded forward and yaw speeds)."""
    xt, yt, tht = goal
    dt = CONTROL_PERIOD_STEPS * PHYSICS_TIMESTEP
    dv, dw = MAX_ACCEL * dt, MAX_YAW_ACCEL * dt
    half_track = WHEEL_TRACK / 2.0
    hit = False
    # start the speed ramps from the base's measured velocity, not from the last
    # command: after a move blocked by a wall the command is still high while the
    # base stands still, and carrying it over would shove the base on the next turn
    qv = d.qvel
    dadr = scene.dadr
    v = qv[dadr] * math.cos(th) + qv[dadr + 1] * math.sin(th)
    w = float(qv[dadr + 5])
    qpos, ctrl, qa = d.qpos, d.ctrl, scene.qadr
    pair = scene.pair_rows
    clear = scene.clear_grid
    if clear is not None:
        ox, oy, inv_res, rows = clear[0], clear[1], clear[2], scene.clear_rows
        n_i, n_j = len(rows), len(rows[0])
    fast2 = FAST_SPEED * FAST_SPEED
    acc_v, acc_w = 0.8 * MAX_ACCEL, 0.8 * MAX_YAW_ACCEL
    sqrt, copysign, atan2, cos, sin, floor = math.sqrt, math.copysign, math.atan2, math.cos, math.sin, math.floor
    step = mujoco.mj_step
    for _ in range(PRIMITIVE_TICKS):
        # the pose as _pose() reads it (same operations, so the same floats)
        x, y, _, qw, qx, qy, qz = qpos[qa : qa + 7].tolist()
        th = wrap_angle(atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
        c, s = cos(th), sin(th)
        ex, ey = xt - x, yt - y
        e_fwd = ex * c + ey * s
        e_th = wrap_angle(tht - th)
        # trapezoid speed profiles: the speed that brings the error to zero at deceleration
        # acc, capped by the top speed and a gain (inlined: this loop is the hot path)
        if translating:
            e = abs(e_fwd)
            v_des = copysign(min(MAX_SPEED, sqrt(2.0 * acc_v * e), 8.0 * e), e_fwd)
        else:
            v_des = 0.0
        e = abs(e_th)
        w_des = copysign(min(MAX_YAW_RATE, sqrt(2.0 * acc_w * e), 8.0 * e), e_th)
        if translating and abs(e_fwd) > 0.04:
            # steer back onto the line of the move (lateral drift from contact)
            e_lat = -ex * s + ey * c
            w_des += 2.0 * e_lat * (1.0 if e_fwd > 0 else -1.0)
        # the acceleration limits: at most dv, dw of change per tick
        v = min(max(v_des, v - dv), v + dv)
        w = min(max(w_des, w - dw), w + dw)
        ctrl[0] = (v - w * half_track) / WHEEL_RADIUS
        ctrl[1] = (v + w * half_track) / WHEEL_RADIUS
        if hit:
            step(m, d, CONTROL_PERIOD_STEPS)
            continue
        if clear is not None:
            # far from every obstacle and not fast: no contact can start in this
            # tick, so its steps need no check (mj_step with nstep runs the same steps)
            i, j = floor((y - oy) * inv_res), floor((x - ox) * inv_res)
            if 0 <= i < n_i and 0 <= j < n_j and rows[i][j]:
                vx, vy = qv[dadr : dadr + 2].tolist()
                if vx * vx + vy * vy < fast2:
                    step(m, d, CONTROL_PERIOD_STEPS)
                    continue
        # one physics step at a time so that every step's contacts are seen
        for _ in range(CONTROL_PERIOD_STEPS):
            step(m, d)
            if not hit and d.ncon:
                # a contact is a collision when its geoms are a robot geom and an obstacle (the
                # scene's pair mask, as nested lists: cheaper to read per contact than numpy)
                for a, b in d.contact.geom.tolist():
                    if pair[a][b]:
                        hit = True
                        break
    return hit, v, w
