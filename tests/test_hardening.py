"""Issue 14's defects, each reproduced with its original input from Python.

The stress command (``python -m safedec_env stress``) runs these at scale;
this file is the small slice CI runs.
"""

import pickle
import threading

import numpy as np
import pytest

import safedec_env as sd
from safedec_env import _core


def on_small_stack(fn, size=512 * 1024):
    """Runs ``fn`` in a thread with a 512 KiB stack (macOS's default for
    secondary threads) and returns its result or re-raises its exception."""
    result = {}

    def run():
        try:
            result["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            result["error"] = e

    old = threading.stack_size(size)
    try:
        t = threading.Thread(target=run)
        t.start()
        t.join()
    finally:
        threading.stack_size(old)
    if "error" in result:
        raise result["error"]
    return result["value"]


# 1. Panics ------------------------------------------------------------------

@pytest.mark.parametrize(
    "text",
    ["(X x > 0) U (y > 0)", "(x > 0) U (X y > 0)", "(x > 0) W (X y > 0)", "(x > 0) U[60,70] (X y > 0)"],
)
def test_top_level_until_over_future_operands_runs_past_64_samples(text):
    spec = sd.Spec(text, variables=("x", "y"))
    monitor = spec.monitor()
    assert monitor.is_incremental
    trace = np.random.default_rng(0).normal(size=(300, 2))
    for k, state in enumerate(trace):
        peeked = monitor.peek(trace[k : k + 1])
        assert peeked[0] == spec.robustness(trace[: k + 1])
        assert monitor.push(state) == peeked[0]


def test_internal_errors_are_safedec_errors():
    assert issubclass(_core.InternalError, sd.SafeDecError)
    assert issubclass(_core.InternalError, Exception)


# 2. Deep and long specs -----------------------------------------------------

def chain(op, n):
    return op.join(f"x > {i}" for i in range(n))


@pytest.mark.parametrize("op", [" and ", " or "])
def test_chains_of_100000_terms_work_on_a_small_stack(op):
    def run():
        spec = sd.Spec(f"G ({chain(op, 100_000)})", variables=("x",))
        monitor = spec.monitor()
        value = monitor.push([0.5])
        assert value == (0.5 - 99_999 if op == " and " else 0.5)
        assert monitor.peek(np.array([[1.0]]))[0] == value  # G takes the min with the first sample
        assert sd.Spec(str(spec), variables=("x",)) == spec
        assert len(spec.tree().splitlines()) > 100_000
        assert pickle.loads(pickle.dumps(spec)) == spec
        assert pickle.loads(pickle.dumps(monitor)).robustness() == value
        return True

    assert on_small_stack(run)


@pytest.mark.parametrize("op", [" U ", " W ", " S ", " -> ", " <-> "])
def test_chains_of_other_operators_are_a_spec_error_on_a_small_stack(op):
    def run():
        with pytest.raises(sd.SpecError, match="nests deeper than 200 levels"):
            sd.Spec(chain(op, 100_000), variables=("x",))
        with pytest.raises(sd.SpecError, match="nests deeper than 200 levels"):
            sd.Spec(" + ".join(["x"] * 100_000) + " > 0", variables=("x",))
        return True

    assert on_small_stack(run)


def deepest(shape):
    n = 1
    while True:
        try:
            sd.Spec(shape(n + 1), variables=("x", "y"))
        except sd.SpecError:
            return shape(n)
        n += 1


#: The thread stack every spec the parser accepts fits in (docs/design/hardening.md,
#: "Stack": the deepest of each shape measured at most 176 KiB, `abs(` 197 deep).
DOCUMENTED_STACK = 256 * 1024


@pytest.mark.parametrize(
    "shape",
    [
        lambda n: chain(" U ", n),
        lambda n: chain(" -> ", n),
        lambda n: " + ".join(["x"] * n) + " > 0",
        lambda n: "not " * n + "x > 0",
        lambda n: "G[0,2] " * n + "x > 0",
        lambda n: "(y > 0 U " * n + "x > 0" + ")" * n,
        lambda n: "G (x > 0 or " * n + "y > 0" + ")" * n,
        lambda n: "abs(" * n + "x" + ")" * n + " > 0",
        lambda n: "sin(" * n + "x" + ")" * n + " > 0",
        lambda n: "max(x, " * n + "y" + ")" * n + " > 0",
        lambda n: "-(x + " * n + "x" + ")" * n + " > 0",
        lambda n: "(" * n + "x > 0" + ")" * n,
    ],
)
def test_the_deepest_specs_need_at_most_the_documented_stack(shape):
    text = deepest(shape)

    def run():
        spec = sd.Spec(text, variables=("x", "y"))
        trace = np.random.default_rng(1).normal(size=(40, 2))
        monitor = spec.monitor()
        for state in trace:
            monitor.push(state)
        assert monitor.robustness() == spec.robustness(trace)
        monitor.peek(trace[:3])
        assert sd.Spec(str(spec), variables=("x", "y")) == spec
        spec.tree()
        pickle.loads(pickle.dumps(monitor))
        return True

    assert on_small_stack(run, size=DOCUMENTED_STACK)


def test_pickling_avoid_over_4000_regions_on_a_small_stack():
    regions = {f"R{i}": {"type": "circle", "center": [3.0 * i, 0.0], "radius": 1.0} for i in range(4000)}

    def run():
        spec = sd.named_spec("avoid", regions)
        again = pickle.loads(pickle.dumps(spec))
        assert again == spec
        monitor = again.monitor()
        assert monitor.push([0.5, 0.0, 0.0]) == -0.5  # 0.5 inside R0
        return True

    assert on_small_stack(run)


# 3. Polygons ----------------------------------------------------------------

def test_a_pentagram_is_refused():
    star = [[np.cos(np.pi / 2 + 4 * np.pi * k / 5), np.sin(np.pi / 2 + 4 * np.pi * k / 5)] for k in range(5)]
    with pytest.raises(sd.RegionError, match="self-intersecting"):
        sd.Spec("G not in(S)", regions={"S": {"type": "polygon", "vertices": star}})


def ray_cast_inside(vertices, p):
    inside = False
    for (ax, ay), (bx, by) in zip(vertices, vertices[1:] + vertices[:1]):
        if (ay > p[1]) != (by > p[1]) and p[0] < ax + (p[1] - ay) / (by - ay) * (bx - ax):
            inside = not inside
    return inside


def test_random_polygons_are_refused_or_have_the_ray_casting_sign():
    rng = np.random.default_rng(300)
    accepted = 0
    for _ in range(300):
        vertices = rng.integers(-6, 6, size=(rng.integers(3, 8), 2)).astype(float).tolist()
        try:
            spec = sd.Spec("in(P)", regions={"P": {"type": "polygon", "vertices": vertices}})
        except sd.RegionError:
            continue
        accepted += 1
        for p in rng.uniform(-7, 7, size=(30, 2)):
            value = spec.robustness([[p[0], p[1], 0.0]])
            if abs(value) > 1e-9:
                assert (value > 0) == ray_cast_inside(vertices, p), (vertices, p, value)
    assert accepted > 10


# 5. Numbers, dtypes, memory -------------------------------------------------

def test_far_points_have_finite_distances():
    spec = sd.Spec("in(C)", regions={"C": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}})
    assert spec.robustness([[1e200, 0.0, 0.0]]) == -1e200


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.array([[1 + 2j, 0.0, 0.0]]), "complex"),
        ([[1 + 2j, 0.0, 0.0]], "complex"),
        (np.array([["2020-01-01", "2020-01-02", "2020-01-03"]], dtype="datetime64[D]"), "datetime"),
        (np.array([[1, 2, 3]], dtype="timedelta64[s]"), "datetime"),
        (np.array([["1", "2", "3"]]), "text"),
    ],
)
def test_complex_datetime_and_text_arrays_are_refused(bad, match):
    spec = sd.Spec("G (x > 0)")
    monitor = spec.monitor()
    with pytest.raises(sd.InvalidArgumentError, match=match):
        spec.robustness(bad)
    with pytest.raises(sd.InvalidArgumentError, match=match):
        monitor.peek(bad)
    with pytest.raises(sd.InvalidArgumentError, match=match):
        monitor.push(bad[0])
    assert len(monitor) == 0
    # Integer and boolean arrays are numbers.
    assert spec.robustness(np.array([[1, 0, 0]])) == 1.0


def test_huge_inputs_raise_memory_error():
    spec = sd.Spec("G (x > 0)")
    huge = np.broadcast_to(np.zeros(3), (2**57, 3))  # 3.5e18 bytes as a copy
    with pytest.raises(MemoryError):
        spec.robustness(huge)
    with pytest.raises(MemoryError):
        spec.monitor().peek(huge)


def test_incremental_monitors_have_bounded_memory_and_reset_frees():
    for text in ["G not in(R)", "G (in(R) -> F[0,20] not in(R))", "(x > 0) U[60,70] (X y > 0)"]:
        spec = sd.Spec(text, regions={"R": {"type": "box", "min": [0, 0], "max": [1, 1]}})
        monitor = spec.monitor()
        assert monitor.is_incremental
        rng = np.random.default_rng(2)
        stored = []
        for k in range(20_000):
            monitor.push(rng.normal(size=3))
            if k in (1_000, 19_999):
                stored.append(monitor.stored_values)
        assert stored[1] <= stored[0] + 200, (text, stored)
        monitor.reset()
        assert monitor.stored_values == 0
    # A monitor that keeps its history grows, by the states only.
    monitor = sd.Spec("G (x > 0)").monitor(keep_history=True)
    for _ in range(1000):
        monitor.push([1.0, 0.0, 0.0])
    assert 3000 <= monitor.stored_values < 3200


# 6. Threads -----------------------------------------------------------------

def test_peek_and_push_from_several_threads():
    spec = sd.named_spec("avoid", {"R": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}})
    monitor = spec.monitor()
    monitor.push([3.0, 0.0, 0.0])
    candidates = np.array([[2.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    errors, results = [], []
    stop = threading.Event()
    # Every thread starts before any pushes, and a peeker peeks at least
    # once: the assertions hold however the threads are scheduled.
    start = threading.Barrier(4)

    def peeker():
        try:
            start.wait()
            while True:
                results.append(monitor.peek(candidates).tolist())
                if stop.is_set():
                    break
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    def pusher():
        try:
            start.wait()
            for _ in range(2000):
                monitor.push([3.0, 0.0, 0.0])
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=peeker) for _ in range(3)]
    for t in threads:
        t.start()
    p = threading.Thread(target=pusher)
    p.start()
    p.join()
    stop.set()
    for t in threads:
        t.join()
    assert errors == []
    assert len(monitor) == 2001
    # Every peek saw a consistent trace: all pushes were the same state.
    assert results and all(r == [1.0, -0.5] for r in results)


# Issue 19 ---------------------------------------------------------------------
# (the quadratic items are checked by counting work in the Rust tests:
# rust_core/tests/geometry.rs, parser.rs and cost.rs)

REGULAR = {"type": "polygon", "vertices": [[np.cos(a), np.sin(a)] for a in 2 * np.pi * np.arange(4096) / 4096]}


def test_a_large_polygon_gives_its_distances_through_monitor_and_shield():
    spec = sd.Spec("G in(R)", regions={"R": REGULAR})
    assert spec.monitor().push([0.0, 0.0, 0.0]) == pytest.approx(np.cos(np.pi / 4096), abs=1e-12)
    assert len(sd.Shield(spec, n_actions=2)) == 0


def test_many_variables_are_declared_and_listed_briefly():
    names = [f"v{i}" for i in range(50_000)]
    spec = sd.Spec("G (v0 > 0 and v49999 < 5)", variables=names)
    assert spec.monitor().push(np.linspace(1.0, 2.0, 50_000)) == 1.0
    with pytest.raises(sd.UnknownVariableError) as err:
        sd.Spec("w > 0", variables=names)
    assert len(str(err.value)) < 1000 and "... and 49980 more" in str(err.value)


LINEAR = ["F G x > 0", "G (x > 0 -> F y > 0)", "G (x > 0 -> F[0,1000000000000] y > 10)"]


@pytest.mark.parametrize("text", LINEAR)
def test_a_linear_cost_spec_is_not_incremental_and_is_warned_about_once(text):
    import warnings

    spec = sd.Spec(text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        monitor = spec.monitor()
        spec.monitor()
        sd.Shield(spec, n_actions=2)
        sd.VectorShield(spec, 2, n_actions=2)
    given = [w for w in caught if issubclass(w.category, sd.LinearCostWarning)]
    assert len(given) == 1, [str(w.message) for w in caught]
    assert not monitor.is_incremental
    cost = spec.linear_cost()
    assert cost["culprit"] in str(given[0].message) and cost["rewrite"] in str(given[0].message)
    assert sd.Spec(cost["rewrite"]).monitor().is_incremental
    assert issubclass(sd.LinearCostWarning, UserWarning)


def test_the_wrapper_warns_once_about_a_linear_cost_spec():
    import warnings

    import gymnasium as gym

    def step(state, action):
        return np.asarray(state, dtype=float) + (0.1 if action else -0.1)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (x > 0 -> F theta > 0)",
                                variables=("x", "x_dot", "theta", "theta_dot"), dynamics=step, state_fn="obs")
        env.reset(seed=0)
        env.step(0)
    assert len([w for w in caught if issubclass(w.category, sd.LinearCostWarning)]) == 1


def test_an_incremental_spec_is_not_warned_about():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", sd.LinearCostWarning)
        sd.Spec("G (x > 0 -> F[0,20] y > 0)").monitor()
        sd.named_spec("no_return", {"R": {"type": "box", "min": [0, 0], "max": [1, 1]}}, region="R").monitor()


def test_a_pickled_monitor_with_nan_anywhere_in_its_state_is_refused():
    spec = sd.Spec("G (x > 0 -> F[0,20] y > 0)")
    monitor = spec.monitor()
    for state in np.random.default_rng(0).normal(size=(30, 3)):
        monitor.push(state)
    restore, (s, snapshot, history) = monitor.__reduce__()
    for i in range(len(snapshot)):
        damaged = np.array(snapshot)
        damaged[i] = np.nan
        with pytest.raises(sd.SafeDecError, match="snapshot"):
            restore(s, damaged, history)
    kept = spec.monitor(keep_history=True)
    kept.push([1.0, 2.0, 3.0])
    restore, (s, snapshot, history) = kept.__reduce__()
    for bad in (np.append(history, 1.0), np.where(np.arange(3) == 1, np.nan, history)):
        with pytest.raises(sd.InvalidArgumentError, match="history"):
            restore(s, snapshot, bad)


def test_deep_nesting_is_refused_at_once_with_a_short_message():
    text = "not(" * 100_000 + "x > 0" + ")" * 100_000
    with pytest.raises(sd.SpecError, match="nests deeper than 200 levels") as err:
        sd.Spec(text)
    assert len(str(err.value)) < 600
    with pytest.raises(sd.SpecError) as err:
        sd.Spec(chain(" U ", 100_000))
    assert len(str(err.value)) < 600


def test_a_state_of_the_wrong_rank_says_which_shape_was_expected():
    m = sd.Spec("G x > 0").monitor()
    with pytest.raises(sd.ShapeError, match=r"state must be an array with 1 axis, got one of shape \(12, 3\)"):
        m.push(np.zeros((12, 3)))
    with pytest.raises(sd.ShapeError, match=r"candidates must be an array with 2 axes, got one of shape \(3,\)"):
        m.peek(np.zeros(3))


@pytest.mark.parametrize("horizon", [-1, 2**70])
def test_a_horizon_out_of_range_says_the_range(horizon):
    with pytest.raises(sd.InvalidArgumentError, match="horizon must be a whole number of steps from 1 to"):
        sd.Shield(sd.Spec("G x > 0"), n_actions=2, horizon=horizon)


@pytest.mark.parametrize(
    "region, key, hint",
    [({"type": "box", "min": [0, 0], "max": [1, 1], "radius": 1.0}, "radius", None),
     ({"type": "circle", "center": [0, 0], "radius": 1.0, "raduis": 2.0}, "raduis", "radius"),
     ({"type": "polygon", "vertices": [[0, 0], [1, 0], [0, 1]], "vertice": []}, "vertice", "vertices")],
)
def test_a_region_with_an_unknown_key_is_refused(region, key, hint):
    with pytest.raises(sd.RegionError, match=f"unknown key `{key}`") as err:
        sd.Spec("in(R)", regions={"R": region})
    assert (f"did you mean `{hint}`" in str(err.value)) == (hint is not None)
