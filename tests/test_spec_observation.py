"""The spec-aware observation (safedec_env.spec_observation, the core's features/): its lidar against
ray geometry computed here with numpy from the region definitions (sphere tracing of signed
distances, a different algorithm from the core's analytic ray-edge intersection), its progress
features against rtamt's robustness of the same sub-formulas on every prefix, and the env checkers."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env._core import SpecFeatures
from safedec_env.spec_observation import SpecObservation

REGIONS = {
    "hazard": {"type": "box", "min": [1.0, -0.5], "max": [2.0, 0.5]},
    "goal": {"type": "circle", "center": [-1.0, 1.0], "radius": 0.6},
    "wedge": {"type": "polygon", "vertices": [[0.0, -2.0], [1.5, -1.5], [0.5, -0.8]]},
}
VARS = ("x", "y", "z")  # z: the heading (the rtamt oracle's variable names)
POSE = sd.Pose(position=(0, 1), heading=2)


def cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def sdf(shape: dict, p: np.ndarray) -> float:
    """Signed distance to the region's boundary, positive inside, from its definition."""
    if shape["type"] == "circle":
        return shape["radius"] - float(np.hypot(*(p - np.array(shape["center"]))))
    if shape["type"] == "box":
        lo, hi = np.array(shape["min"]), np.array(shape["max"])
        q = np.abs(p - (lo + hi) / 2) - (hi - lo) / 2
        outside = float(np.hypot(*np.maximum(q, 0.0))) + min(float(q.max()), 0.0)
        return -outside
    v = np.array(shape["vertices"], dtype=float)
    dists, inside = [], True
    area = sum(cross(v[i], v[(i + 1) % len(v)]) for i in range(len(v)))
    for i in range(len(v)):
        a, b = v[i], v[(i + 1) % len(v)]
        t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        dists.append(float(np.hypot(*(p - (a + t * (b - a))))))
        if np.sign(cross(b - a, p - a)) != np.sign(area):
            inside = False
    return min(dists) if inside else -min(dists)


def first_crossing(shape: dict, p: np.ndarray, direction: np.ndarray, limit: float = 60.0) -> float:
    """Sphere tracing: |sdf| is the distance to the boundary, so a step of it never passes a crossing."""
    t = 0.0
    while t < limit:
        d = abs(sdf(shape, p + t * direction))
        if d < 1e-11:
            return t
        t += d
    return math.inf


def expected_lidar(spec_regions: dict, channels: dict, state, bins: int, max_dist):
    out = np.zeros((2, bins))
    x, y, heading = state
    for i in range(bins):
        angle = heading + 2 * math.pi * i / bins
        u = np.array([math.cos(angle), math.sin(angle)])
        for name, shape in spec_regions.items():
            d = first_crossing(shape, np.array([x, y]), u)
            reading = 0.0 if math.isinf(d) else (max(0.0, max_dist - d) / max_dist if max_dist else math.exp(-d))
            for c in channels[name]:
                out[c, i] = max(out[c, i], reading)
    return out


@pytest.mark.parametrize("max_dist", [3.0, None])
def test_lidar_matches_ray_geometry(max_dist):
    # hazard and wedge are forbidden (under `not`), goal is asked for: channel 0 and 1
    spec = sd.Spec("G (not in(hazard) and not in(wedge)) and F in(goal)", regions=REGIONS, variables=VARS)
    channels = {"hazard": [0], "wedge": [0], "goal": [1]}
    features = SpecFeatures(spec, POSE, bins=16, max_dist=max_dist)
    rng = np.random.default_rng(3)
    states = [(0.0, 0.0, 0.0), (1.5, 0.0, 0.3), (-1.0, 1.2, -2.0), (0.7, -1.4, 1.0)]  # outside, inside each kind
    states += [tuple(s) for s in np.column_stack([rng.uniform(-3, 3, (20, 2)), rng.uniform(-math.pi, math.pi, 20)])]
    for state in states:
        lidar, _ = features.push(np.array(state))
        np.testing.assert_allclose(lidar, expected_lidar(REGIONS, channels, state, 16, max_dist), atol=1e-7, err_msg=str(state))


def test_a_region_of_both_polarities_is_in_both_channels():
    spec = sd.Spec("G (in(goal) -> G (not in(goal) -> G not in(goal)))", regions={"goal": REGIONS["goal"]}, variables=VARS)
    lidar, _ = SpecFeatures(spec, POSE).push(np.array([0.0, 0.0, 0.0]))
    assert lidar[0].max() > 0 and np.array_equal(lidar[0], lidar[1])


ORDERED = "G (not in(c1)) or (not in(c1) U in(c0))"
# the progress sub-formulas of ORDERED, in the order the core gives them, written for rtamt
RTAMT_RC0 = "((1.2) > (sqrt((((x) - (0.5)) * ((x) - (0.5))) + (((y) - (-0.5)) * ((y) - (-0.5))))))"
RTAMT_RC1 = "((0.7) > (sqrt((((x) - (-1)) * ((x) - (-1))) + (((y) - (1.5)) * ((y) - (1.5))))))"


def test_progress_matches_rtamt_on_every_prefix():
    from safedec_env.rtamt_oracle import REGIONS as ORACLE_REGIONS, rtamt_robustness

    spec = sd.Spec(ORDERED, regions=ORACLE_REGIONS, variables=VARS)
    features = SpecFeatures(spec, POSE)
    c0, c1 = RTAMT_RC0, RTAMT_RC1
    expected_formulas = [
        f"always (not {c1})", f"(not {c1}) until {c0}",
        f"eventually {c1}", f"always {c1}", f"eventually {c0}", f"always {c0}",
    ]
    assert len(features.progress_names) == len(expected_formulas)
    # from near c1 through c0's centre and back: R1 (c0) is reached half way
    xs = np.linspace(-2.5, 1.5, 12)
    trace = np.column_stack([xs, 1.2 - 0.9 * (xs + 2.5), np.zeros_like(xs)])
    seen_reached = []
    for k in range(1, len(trace) + 1):
        _, progress = features.push(trace[k - 1])
        theirs = [rtamt_robustness(f, trace[:k])[0] for f in expected_formulas]
        np.testing.assert_allclose(progress, theirs, rtol=1e-12, atol=1e-12, err_msg=f"prefix of {k}")
        seen_reached.append(progress[4] > 0)
    assert not seen_reached[0] and seen_reached[-1]  # "whether R1 has been reached" flips on the way


def test_progress_of_no_return_says_when_the_base_left():
    regions = {"home": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}}
    spec = sd.named_spec("no_return", regions)
    features = SpecFeatures(spec, sd.Pose(position=(0, 1), heading=2))
    names = features.progress_names
    left = names.index("G in(home)")
    values = [features.push(np.array([x, 0.0, 0.0]))[1][left] for x in (0.0, 0.5, 1.5, 2.0)]
    np.testing.assert_allclose(values, [1.0, 0.5, -0.5, -1.0])  # min over the prefix of 1 - |x|


def test_bad_settings_are_typed_errors():
    spec = sd.Spec("G not in(hazard)", regions=REGIONS, variables=VARS)
    with pytest.raises(sd.InvalidArgumentError, match="lidar_bins"):
        SpecFeatures(spec, POSE, bins=0)
    with pytest.raises(sd.InvalidArgumentError, match="lidar_max_dist"):
        SpecFeatures(spec, POSE, max_dist=-1.0)
    with pytest.raises(sd.InvalidArgumentError, match="two position components"):
        SpecFeatures(spec, sd.Pose(position=(0,), heading=2))
    with pytest.raises(sd.InvalidArgumentError, match="out of range"):
        SpecFeatures(spec, sd.Pose(position=(0, 5)))
    with pytest.raises(sd.ShapeError):
        SpecFeatures(spec, POSE).push(np.zeros(2))


def safenav_spec_env(family: str = "ordered"):
    shielded = sd.SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec=family, layout_size=(6.0, 5.0), rooms=2),
                                 spec="env", mode="hcd")
    return SpecObservation(shielded, lidar_bins=8)


def test_wrapper_passes_gymnasium_and_sb3_checkers():
    from gymnasium.utils.env_checker import check_env

    env = safenav_spec_env()
    check_env(env, skip_render_check=True)
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(safenav_spec_env(), warn=False)


def test_wrapper_copies_the_shields_robustness_and_the_cores_features():
    env = safenav_spec_env()
    obs, info = env.reset(seed=100000)
    assert obs["spec_robustness"].tolist() == info["safedec"]["robustness"].astype(np.float32).tolist()
    used = int(obs["spec_progress"][1].sum())
    assert used == len(env.progress_names) and obs["spec_progress"][0, used:].tolist() == [0.0] * (16 - used)
    assert env.observation_space.contains(obs)
    obs, *_ , info = env.step(int(np.argmax(info["safedec"]["robustness"])))
    assert env.observation_space.contains(obs)


def test_wrapper_refuses_bad_arguments():
    with pytest.raises(TypeError, match="SafeDecWrapper"):
        SpecObservation(gym.make("CartPole-v1"))
    shielded = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x_dot) < 0.3)",
                                 variables=("x", "x_dot", "theta", "theta_dot"), dynamics="simulate", mode="hcd")
    with pytest.raises(sd.InvalidArgumentError, match="declare it"):
        SpecObservation(shielded)
    SpecObservation(shielded, lidar_key=None, progress_key=None)  # the robustness alone needs no pose
    with pytest.raises(sd.InvalidArgumentError, match="progress_size"):
        SpecObservation(shielded, pose=sd.Pose(position=(0, 1)), progress_size=0)
    with pytest.raises(sd.InvalidArgumentError, match="lidar_bins"):
        SpecObservation(shielded, pose=sd.Pose(position=(0, 1)), lidar_bins=0)
