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


@pytest.mark.parametrize(
    "shape",
    [
        lambda n: chain(" U ", n),
        lambda n: " + ".join(["x"] * n) + " > 0",
        lambda n: "not " * n + "x > 0",
        lambda n: "(y > 0 U " * n + "x > 0" + ")" * n,
        lambda n: "G (x > 0 or " * n + "y > 0" + ")" * n,
    ],
)
def test_the_deepest_accepted_specs_work_on_a_small_stack(shape):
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

    assert on_small_stack(run)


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

    def peeker():
        try:
            while not stop.is_set():
                results.append(monitor.peek(candidates).tolist())
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    def pusher():
        try:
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
