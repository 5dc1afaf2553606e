"""The Python face of HCD, RCD, the filter and decode: the paper's formulas,
their documented limits, batches, sampling determinism, errors."""

import math
import pickle

import numpy as np
import pytest

import safedec_env as sd
from safedec_env.nav.envs.actions import ACTIONS, STRAFE_ACTIONS

INF = math.inf


def paper_rcd(z, r, alpha, beta):
    """The paper's RCD, written out independently."""
    biased = np.asarray(z, float) + beta * np.exp(alpha * np.asarray(r, float))
    e = np.exp(biased - biased.max())
    return e / e.sum()


def test_hcd_masks_and_keeps_least_violating_in_dead_end():
    np.testing.assert_array_equal(sd.hcd([1.0, 2.0, 3.0], [0.1, -0.1, 0.0]), [1.0, -INF, 3.0])
    np.testing.assert_array_equal(sd.hcd([1.0, 2.0, 3.0], [0.1, -0.1, 0.0], margin=0.05), [1.0, -INF, -INF])
    np.testing.assert_array_equal(sd.hcd([1.0, 2.0, 3.0], [-2.0, -1.0, -1.5]), [-INF, 2.0, -INF])


def rcd_probs(z, r, alpha=1.0, beta=1.0):
    return sd.softmax(sd.rcd(z, r, alpha, beta))


def test_rcd_is_the_paper_formula():
    rng = np.random.default_rng(0)
    for _ in range(50):
        z, r = rng.normal(size=6) * 3, rng.normal(size=6)
        alpha, beta = rng.uniform(0, 3), rng.uniform(0, 5)
        np.testing.assert_allclose(rcd_probs(z, r, alpha, beta), paper_rcd(z, r, alpha, beta), rtol=1e-12, atol=1e-15)
        # logits: the paper's biased logits shifted by the largest bias
        bias = beta * np.exp(alpha * r)
        np.testing.assert_allclose(sd.rcd(z, r, alpha, beta), z + bias - bias.max(), rtol=1e-12, atol=1e-12)


def test_hcd_and_rcd_both_return_logits():
    z, r = [2.0, 1.0, 0.0], [-0.5, 0.3, 1.0]
    for adjusted in (sd.hcd(z, r), sd.rcd(z, r)):
        assert adjusted.shape == (3,) and not np.isnan(adjusted).any()
        assert sd.softmax(adjusted).sum() == pytest.approx(1.0)


def test_rcd_keeps_the_agents_logits_far_from_hazards():
    # issue 14: equal robustness >= 37 used to flatten the distribution and decode picked action 0
    z = [0.0, 2.0, 1.0]
    for r in (37.0, 100.0, 700.0, 1e6):
        np.testing.assert_array_equal(sd.rcd(z, [r, r, r]), z)
        assert sd.decode(z, [r, r, r], mode="rcd").action == 1
    # alpha * r overflows: the larger robustness still wins outright (exact answer [0, 1])
    np.testing.assert_array_equal(rcd_probs([5.0, 0.0], [2.0, 2.5], alpha=1e308), [0.0, 1.0])


def test_rcd_limits_stay_finite():
    rcd = rcd_probs
    p = rcd([0.0, math.log(3.0), 5.0], [INF, INF, 1.0])
    np.testing.assert_allclose(p, [0.25, 0.75, 0.0])
    p = rcd([3.0, 0.0], [800.0, 799.0], alpha=1.0, beta=1.0)
    np.testing.assert_array_equal(p, [1.0, 0.0])
    p = rcd([0.0, 0.0], [INF, -INF], alpha=0.0, beta=2.0)
    np.testing.assert_array_equal(p, [0.5, 0.5])
    p = rcd([-INF, 0.0], [INF, -1.0])
    np.testing.assert_array_equal(p, [0.0, 1.0])
    p = rcd([0.1, 0.2, 0.3], [1e300, -1e300, 5.0], alpha=1e300, beta=1e300)
    assert np.isfinite(p).all() and p.sum() == pytest.approx(1.0)


def test_softmax():
    np.testing.assert_array_equal(sd.softmax([1000.0, 1000.0, -INF]), [0.5, 0.5, 0.0])
    batch = sd.softmax(np.zeros((3, 4)))
    assert batch.shape == (3, 4)
    np.testing.assert_allclose(batch, 0.25)


def test_batched_hcd_rcd_match_rows():
    rng = np.random.default_rng(1)
    z, r = rng.normal(size=(8, 6)), rng.normal(size=(8, 6))
    hb, rb = sd.hcd(z, r), sd.rcd(z, r, 2.0, 0.5)
    for b in range(8):
        np.testing.assert_array_equal(hb[b], sd.hcd(z[b], r[b]))
        np.testing.assert_array_equal(rb[b], sd.rcd(z[b], r[b], 2.0, 0.5))


def test_decode_modes_greedy():
    z = [3.0, 0.0, 1.0, 2.0, -1.0]
    r = [-0.5, 0.4, 0.2, 0.2, 0.2]
    in_place = sd.Unicycle(ACTIONS).in_place_actions
    d = sd.decode(z, r, mode="unconstrained")
    assert (d.action, d.intervened, d.masked, d.dead_end, d.mode) == (0, False, False, False, "unconstrained")
    d = sd.decode(z, r, mode="hcd")
    assert (d.action, d.agent_action, d.intervened, d.masked) == (3, 0, True, True)
    assert d.probs[0] == 0.0 and d.probs.sum() == pytest.approx(1.0)
    d = sd.decode(z, r, mode="rcd", beta=0.0)
    assert d.action == 0 and not d.intervened
    d = sd.decode(z, r, mode="filter", in_place=in_place)
    assert (d.action, d.intervened) == (3, True)  # tie in r among turns: the agent's favourite
    d = sd.decode(z, r, mode="filter", fallback=4)
    assert d.action == 4  # the preferred fallback, since it reaches the margin
    d = sd.decode(z, [-0.5, 0.4, 0.2, 0.3, -0.1], mode="filter", fallback=4, in_place=in_place)
    assert d.action == 3  # a violating fallback is passed over for the most robust in-place action
    d = sd.decode(z, [-1.0, -0.2, -0.3, -0.3, -0.3], mode="hcd")
    assert d.dead_end and d.action == 1
    d = sd.decode(z, [0.3, 0.0, 1.0, 0.6, 0.0], mode="filter", margin=0.5, in_place=in_place)
    assert d.action == 2


def test_decision_object():
    d = sd.decode([1.0, 2.0], [0.0, -1.0])
    assert isinstance(d, sd.Decision)
    assert pickle.loads(pickle.dumps(d)) == d
    info = d.to_dict()
    assert set(info) == {"action", "agent_action", "intervened", "masked", "dead_end", "enforced", "probs", "mode"}
    assert "Decision(action=0" in repr(d)


def test_sampling_seeds_and_generators():
    z, r = [0.5, 0.0, -0.5, 1.0], [0.2, -0.1, 0.3, -1.0]
    assert [sd.decode(z, r, greedy=False, seed=s).action for s in range(20)] == [
        sd.decode(z, r, greedy=False, seed=s).action for s in range(20)
    ]
    draws = lambda seed: [sd.decode(z, r, mode="rcd", greedy=False, seed=g).action for g in [np.random.default_rng(seed)] * 50]
    assert draws(3) == draws(3)
    g = np.random.default_rng(0)
    counts = np.zeros(4)
    n = 4000
    for _ in range(n):
        d = sd.decode(z, r, mode="hcd", greedy=False, seed=g)
        counts[d.action] += 1
        assert d.intervened == (r[d.agent_action] < 0)
    np.testing.assert_allclose(counts / n, d.probs, atol=0.03)
    assert counts[1] == counts[3] == 0


def test_decode_batch():
    rng = np.random.default_rng(2)
    z, r = rng.normal(size=(16, 6)), rng.normal(size=(16, 6))
    out = sd.decode_batch(z, r, mode="filter", in_place=[2, 3, 4])
    assert out["action"].shape == (16,) and out["probs"].shape == (16, 6)
    for b in range(16):
        d = sd.decode(z[b], r[b], mode="filter", in_place=[2, 3, 4])
        assert (out["action"][b], out["intervened"][b], out["dead_end"][b]) == (d.action, d.intervened, d.dead_end)
        np.testing.assert_array_equal(out["probs"][b], d.probs)
    s1 = sd.decode_batch(z, r, mode="rcd", greedy=False, seed=np.random.default_rng(7))
    s2 = sd.decode_batch(z, r, mode="rcd", greedy=False, seed=np.random.default_rng(7))
    np.testing.assert_array_equal(s1["action"], s2["action"])
    s3 = sd.decode_batch(z, r, mode="rcd", greedy=False, seed=11)
    np.testing.assert_array_equal(s3["action"], sd.decode_batch(z, r, mode="rcd", greedy=False, seed=11)["action"])


def test_errors():
    with pytest.raises(sd.ShapeError, match=r"\(2,\)"):
        sd.hcd([1.0, 2.0, 3.0], [0.0, 0.0])
    with pytest.raises(sd.ShapeError, match="1-D"):
        sd.decode(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(sd.NonFiniteError, match="NaN"):
        sd.rcd([0.0, 1.0], [0.0, float("nan")])
    with pytest.raises(sd.NonFiniteError, match=r"logits\[0\]"):
        sd.decode([float("nan"), 1.0], [0.0, 0.0])
    with pytest.raises(sd.InvalidArgumentError, match="all 2 logits are -inf"):
        sd.decode([-INF, -INF], [0.0, 0.0])
    for old in ("monitor", "none"):
        with pytest.raises(sd.InvalidArgumentError, match='"unconstrained" is the one that enforces nothing'):
            sd.decode([0.0], [0.0], mode=old)
    with pytest.raises(sd.InvalidArgumentError, match='did you mean "hcd"'):
        sd.decode([0.0], [0.0], mode="HCD")
    with pytest.raises(sd.InvalidArgumentError, match=">= 0"):
        sd.rcd([0.0], [0.0], alpha=-1.0)
    with pytest.raises(sd.InvalidArgumentError, match="fallback"):
        sd.decode([0.0, 1.0], [0.0, 0.0], mode="filter", fallback=5)
    with pytest.raises(TypeError):
        sd.decode([0.0], [0.0], greedy=False, seed="abc")


def test_lookahead_with_a_monitor():

    spec = sd.Spec("G (x <= 1 and y <= 0.3)")
    monitor = spec.monitor()
    x0 = [0.6, 0.0, 0.0]
    monitor.push(x0)
    # no stop, no way back: the corner is a dead end three steps ahead
    model = sd.Unicycle([{"name": "ahead", "forward": 0.25}, {"name": "left", "lateral": 0.25}])
    one = sd.lookahead(model, x0, 1, monitor.peek_sequences)
    np.testing.assert_allclose(one, monitor.peek(model.predict(x0)))
    assert (sd.lookahead(model, x0, 2, monitor.peek_sequences) >= 0).all()
    three = sd.lookahead(model, x0, 3, monitor.peek_sequences)
    assert (three < 0).all()
    assert sd.decode([0.0, 0.0], three, mode="hcd").dead_end
    assert len(monitor) == 1  # peeking never changes the monitor
    with pytest.raises(ZeroDivisionError):
        sd.lookahead(model, x0, 2, lambda seqs: 1 / 0)
    with pytest.raises(sd.ShapeError, match="expected"):
        sd.lookahead(model, x0, 2, lambda seqs: [0.0])
    with pytest.raises(sd.InvalidArgumentError, match="horizon"):
        sd.lookahead(model, x0, 0, monitor.peek_sequences)


def test_lookahead_with_python_dynamics():

    monitor = sd.Spec("G (x <= 1 and y <= 0.3)").monitor()
    x0 = [0.6, 0.0, 0.0]
    monitor.push(x0)
    native = sd.Unicycle(STRAFE_ACTIONS)

    class Simulated:
        calls = 0

        def predict(self, state):
            Simulated.calls += 1
            return native.predict(state).tolist()

    for h in (1, 2, 3):
        np.testing.assert_array_equal(
            sd.lookahead(Simulated(), x0, h, monitor.peek_sequences), sd.lookahead(native, x0, h, monitor.peek_sequences)
        )
    assert Simulated.calls > 3

    class Broken:
        def predict(self, state):
            raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError, match="simulator crashed"):
        sd.lookahead(Broken(), x0, 2, monitor.peek_sequences)

    class Ragged:
        def predict(self, state):
            return np.zeros((2, 4))

    with pytest.raises(sd.ShapeError, match="expected"):
        sd.lookahead(Ragged(), x0, 2, monitor.peek_sequences)
    with pytest.raises(TypeError):
        sd.lookahead(object(), x0, 2, monitor.peek_sequences)
    with pytest.raises(sd.NonFiniteError):
        sd.lookahead(Simulated(), [0.0, float("nan"), 0.0], 2, monitor.peek_sequences)
