"""Test-side point-in-region check for the core's region format, written
independently of the library (regions.py and the Rust core) so tests can use
it as an oracle."""

import math


def inside(shape, x, y):
    """Whether (x, y) lies in the region (boundary included)."""
    t = shape["type"]
    if t == "box":
        (x0, y0), (x1, y1) = shape["min"], shape["max"]
        return x0 <= x <= x1 and y0 <= y <= y1
    if t == "circle":
        cx, cy = shape["center"]
        return math.hypot(x - cx, y - cy) <= shape["radius"]
    v = shape["vertices"]  # convex, counter-clockwise: left of every edge
    return all(
        (v[(k + 1) % len(v)][0] - v[k][0]) * (y - v[k][1]) - (v[(k + 1) % len(v)][1] - v[k][1]) * (x - v[k][0]) >= 0
        for k in range(len(v))
    )
