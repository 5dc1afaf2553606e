"""sd.Monitor: online values equal offline ones, peeks change nothing, errors."""

import copy
import pickle

import numpy as np
import pytest

import safedec_env as sd

REGIONS = {
    "R0": {"type": "box", "min": [-1.0, -1.0], "max": [1.0, 1.0]},
    "R1": {"type": "circle", "center": [2.0, 2.0], "radius": 0.7},
    "R2": {"type": "polygon", "vertices": [[-2.5, 1.0], [-1.5, 1.0], [-2.0, 2.5]]},
}

SPECS = [
    sd.named_spec("avoid", REGIONS, unsafe=["R1", "R2"]),
    sd.named_spec("ordered", REGIONS, first="R1", avoid="R2"),
    sd.named_spec("no_return", REGIONS, region="R0"),
    sd.named_spec("geofence", REGIONS, allowed=["R0", "R1"]),
    sd.Spec("G (in(R0) -> F[0,4] not in(R0))", regions=REGIONS),
    sd.Spec("F G (x > 0)", regions=REGIONS),
]


def random_walk(rng, n):
    return np.cumsum(rng.normal(scale=0.4, size=(n, 3)), axis=0)


@pytest.mark.parametrize("spec", SPECS, ids=str)
def test_push_and_peek_equal_offline(spec):
    rng = np.random.default_rng(0)
    trace = random_walk(rng, 30)
    monitor = spec.monitor()
    for k in range(len(trace)):
        candidates = trace[k] + rng.normal(scale=0.3, size=(6, 3))
        peeked = monitor.peek(candidates)
        for a in range(6):
            assert peeked[a] == spec.robustness(np.vstack([trace[:k], candidates[a]]))
        sequences = trace[k] + rng.normal(scale=0.3, size=(4, 3, 3))
        seq = monitor.peek_sequences(sequences)
        for a in range(4):
            assert seq[a] == spec.robustness(np.vstack([trace[:k], sequences[a]]))
        assert monitor.push(trace[k]) == spec.robustness(trace[: k + 1])
        assert monitor.robustness() == spec.robustness(trace[: k + 1])
    assert len(monitor) == len(trace)


def test_paper_specs_are_incremental_and_nested_futures_are_not():
    assert all(s.monitor().is_incremental for s in SPECS[:5])
    assert not SPECS[5].monitor().is_incremental


@pytest.mark.parametrize("keep_history", [False, True])
@pytest.mark.parametrize("which", [2, 5])
def test_copy_pickle_and_reset(which, keep_history):
    # Spec 5 is not incremental; both pickle their state, not their trace.
    spec = SPECS[which]
    monitor = spec.monitor(keep_history=keep_history)
    walk = random_walk(np.random.default_rng(1), 14)
    for state in walk[:12]:
        monitor.push(state)
    for other in (copy.copy(monitor), copy.deepcopy(monitor), pickle.loads(pickle.dumps(monitor))):
        assert len(other) == len(monitor) and other.robustness() == monitor.robustness()
        # The copy continues exactly as the original would, and independently.
        for state in walk[12:]:
            assert other.push(state) == spec.robustness(walk[: len(other)])
        assert other.peek(walk[:3]).tolist() == monitor.copy().peek(walk[:3]).tolist()
        assert len(monitor) == 12
    if keep_history:
        np.testing.assert_array_equal(monitor.history(), walk[:12])
    else:
        with pytest.raises(sd.InvalidArgumentError, match="keep_history=True"):
            monitor.history()
    monitor.reset()
    assert len(monitor) == 0 and monitor.stored_values == 0
    with pytest.raises(sd.EmptyTraceError, match="push a state first"):
        monitor.robustness()


def test_pickles_of_earlier_versions_still_load():
    spec = SPECS[2]
    walk = random_walk(np.random.default_rng(3), 9)
    old = sd._core._monitor_from_history(spec, walk.ravel())
    assert len(old) == 9 and old.robustness() == spec.robustness(walk)


def test_a_damaged_snapshot_is_refused():
    spec = SPECS[2]
    monitor = spec.monitor()
    for state in random_walk(np.random.default_rng(1), 5):
        monitor.push(state)
    restore, (s, snapshot, history) = monitor.__reduce__()
    for bad in (snapshot[:-1], np.append(snapshot, 0.0), np.where(np.arange(len(snapshot)) == 1, 1e20, snapshot)):
        with pytest.raises(sd.InvalidArgumentError, match="snapshot"):
            restore(s, bad, history)
    with pytest.raises(sd.InvalidArgumentError, match="snapshot"):
        restore(SPECS[0], snapshot, history)


def test_bad_states_are_refused_and_change_nothing():
    monitor = SPECS[0].monitor()
    monitor.push([0.0, 0.0, 0.0])
    with pytest.raises(sd.NonFiniteError, match="NaN"):
        monitor.push([np.nan, 0.0, 0.0])
    with pytest.raises(sd.NonFiniteError, match="inf"):
        monitor.peek(np.array([[0.0, np.inf, 0.0]]))
    with pytest.raises(sd.ShapeError, match="expected 3"):
        monitor.peek(np.zeros((6, 2)))
    with pytest.raises(sd.ShapeError):
        monitor.push([0.0, 0.0])
    assert len(monitor) == 1


def test_monitor_accepts_lists_and_float32():
    monitor = sd.Spec("G (x < 3)", variables=("x",)).monitor()
    monitor.push(np.array([1.0], dtype=np.float32))
    assert monitor.peek([[0.5], [4.0]]).tolist() == [2.0, -1.0]
