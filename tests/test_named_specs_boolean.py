"""The core's named specs against an independent Boolean reading of the
paper's specs, on SafeNav's generated regions and random walks: robustness
>= 0 exactly when the Boolean semantics says satisfied (away from boundaries)."""

import os
import sys

import numpy as np
import pytest

import safedec_env as sd
from safedec_env.nav.envs.safenav import SafeNavEnv

sys.path.insert(0, os.path.dirname(__file__))
from region_membership import inside  # noqa: E402


def boolean(family, regions, roles, pts):
    if family == "avoid":
        return not any(inside(regions[n], x, y) for x, y in pts for n in roles["unsafe"])
    if family == "geofence":
        return all(any(inside(regions[n], x, y) for n in roles["allowed"]) for x, y in pts)
    if family == "ordered":
        r1 = [inside(regions[roles["first"]], x, y) for x, y in pts]
        r2 = [inside(regions[roles["avoid"]], x, y) for x, y in pts]
        return not any(r2) or (any(r1) and r1.index(True) <= r2.index(True))
    inside_r0 = [inside(regions[roles["region"]], x, y) for x, y in pts]
    left = False  # once in R0 and then out, never back
    seen = False
    for v in inside_r0:
        if seen and not v:
            left = True
        if left and v:
            return False
        seen = seen or v
    return True


@pytest.mark.parametrize("family", ["avoid", "ordered", "no_return", "geofence"])
def test_robustness_sign_is_the_boolean_verdict(family):
    env = SafeNavEnv(spec=family, layout_size=(6.0, 5.0), rooms=2)
    rng = np.random.default_rng(11)
    agree = verdicts = satisfied = 0
    for seed in range(12):
        env.reset(seed=seed)
        u = env
        spec = sd.named_spec(u.spec_name, u.regions, **u.spec_roles)
        x0, y0, _ = u.safedec_state()
        for _ in range(8):
            scale = rng.choice([0.03, 0.1, 0.35])  # short walks stay inside fences, long ones leave
            walk = np.cumsum(rng.normal(scale=scale, size=(40, 2)), axis=0) + [x0, y0]
            traj = np.column_stack([walk, np.zeros(40)])
            rho = spec.robustness(traj)
            if abs(rho) < 1e-9:
                continue  # on a boundary the two readings may differ
            verdicts += 1
            truth = boolean(family, u.regions, u.spec_roles, walk.tolist())
            agree += (rho > 0) == truth
            satisfied += truth
    assert verdicts > 80 and 5 < satisfied < verdicts - 5  # both verdicts occur
    assert agree == verdicts
