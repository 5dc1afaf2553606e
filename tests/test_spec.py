"""sd.Spec: parsing, printing, errors, offline robustness, pickling."""

import pickle

import numpy as np
import pytest

import safedec_env as sd

REGIONS = {
    "hazard": {"type": "circle", "center": [1.0, 0.0], "radius": 0.5},
    "dock": {"type": "box", "min": [2.0, -1.0], "max": [3.0, 1.0]},
    "tri": {"type": "polygon", "vertices": [[0.0, 2.0], [1.0, 2.0], [0.5, 3.0]]},
}


def test_str_is_normalised_and_parses_back():
    spec = sd.Spec("always[0:5](x>1 && !in(hazard)) U in(dock)", regions=REGIONS)
    text = str(spec)
    assert text == "G[0,5] (x > 1 and not in(hazard)) U in(dock)"
    assert sd.Spec(text, regions=REGIONS) == spec


def test_region_robustness_is_signed_distance():
    spec = sd.Spec("in(hazard)", regions=REGIONS)
    assert spec.robustness([[1.0, 0.0, 0.0]]) == 0.5
    assert spec.robustness([[3.0, 0.0, 0.0]]) == pytest.approx(-1.5)
    assert sd.Spec("dist(dock) < 0.5", regions=REGIONS).robustness([[1.0, 0.0, 0.0]]) == pytest.approx(-0.5)


def test_robustness_trace_has_a_value_per_step():
    spec = sd.Spec("F[0,1] (x > 0)", variables=("x",))
    rho = spec.robustness_trace(np.array([[-1.0], [2.0], [-3.0]]))
    assert rho.dtype == np.float64
    assert rho.tolist() == [2.0, 2.0, -3.0]


def test_default_variables_are_a_planar_pose():
    assert sd.Spec("abs(theta) < 0.3").variables == ("x", "y", "theta")


@pytest.mark.parametrize(
    ("text", "error", "needle"),
    [
        ("G (x > 0", sd.SpecSyntaxError, "line 1, column 9"),
        ("G (speed > 0)", sd.UnknownVariableError, "known variables: `x`, `y`, `theta`"),
        ("in(lava)", sd.UnknownRegionError, "known regions: `hazard`, `dock`, `tri`"),
        ("G[4,2] (x > 0)", sd.IntervalError, "inverted"),
    ],
)
def test_spec_errors_are_typed_and_point_at_the_problem(text, error, needle):
    with pytest.raises(error, match=None) as info:
        sd.Spec(text, regions=REGIONS)
    assert needle in str(info.value)
    assert isinstance(info.value, sd.SpecError)
    assert isinstance(info.value, ValueError)


def test_syntax_error_has_a_caret_under_the_offending_token():
    with pytest.raises(sd.SpecSyntaxError) as info:
        sd.Spec("x > 0 and or y > 0")
    assert str(info.value).endswith("  x > 0 and or y > 0\n            ^")


def test_bad_regions_are_refused():
    with pytest.raises(sd.RegionError, match="radius"):
        sd.Spec("in(a)", regions={"a": {"type": "circle", "center": [0, 0], "radius": -1}})
    with pytest.raises(sd.RegionError, match="unknown region type"):
        sd.Spec("in(a)", regions={"a": {"type": "blob"}})
    with pytest.raises(sd.RegionError, match="not convex"):
        sd.Spec("in(a)", regions={"a": {"type": "polygon", "vertices": [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]}})


def test_bad_traces_are_refused_with_the_fix():
    spec = sd.Spec("x > 0")
    with pytest.raises(sd.ShapeError, match=r"expected \(T, 3\)"):
        spec.robustness(np.zeros((4, 2)))
    with pytest.raises(sd.NonFiniteError, match="NaN"):
        spec.robustness([[0.0, float("nan"), 0.0]])
    with pytest.raises(sd.EmptyTraceError):
        spec.robustness(np.zeros((0, 3)))
    with pytest.raises(sd.NonFiniteError, match="NaN"):
        sd.Spec("x / y > 0").robustness([[0.0, 0.0, 0.0]])


def test_spec_pickles_and_hashes():
    spec = sd.Spec("G not in(hazard)", regions=REGIONS)
    again = pickle.loads(pickle.dumps(spec))
    assert again == spec and hash(again) == hash(spec)
    assert again.regions == spec.regions


def test_named_specs_build_the_papers_formulas():
    assert str(sd.named_spec("avoid", REGIONS, unsafe=["hazard", "tri"])) == "G (not in(hazard) and not in(tri))"
    assert str(sd.named_spec("geofence", REGIONS)) == "G (in(hazard) or in(dock) or in(tri))"
    assert str(sd.named_spec("no_return", REGIONS, region="dock")) == "G (in(dock) -> G (not in(dock) -> G not in(dock)))"
    ordered = sd.named_spec("ordered", REGIONS, first="dock", avoid="hazard")
    assert str(ordered) == "G not in(hazard) or (not in(hazard) U in(dock))"
    with pytest.raises(sd.InvalidArgumentError, match="known: avoid, ordered, no_return, geofence"):
        sd.named_spec("avoid_all", REGIONS)
    assert sd.NAMED_SPECS == ("avoid", "ordered", "no_return", "geofence")
