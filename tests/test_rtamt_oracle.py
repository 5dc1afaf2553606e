"""Cross-check of the Rust core's STL robustness against rtamt 0.4.10.

rtamt's discrete-time *offline* monitor is the correctness oracle: for seeded
random formulas (nesting depth >= 4, every operator both languages share) and
random traces (length 1..40, finite and +/-inf samples) we assert

    sd.Spec(ours).robustness_trace(trace)[t] == rtamt(theirs)[t]   for every t

to 1e-9 (infinities must agree exactly).  Every case prints the formula in
our syntax and in rtamt's, so a failure names its seed and can be replayed:

    pytest tests/test_rtamt_oracle.py -k "seed_0042"
    SAFEDEC_ORACLE_CASES=20000 pytest tests/test_rtamt_oracle.py   # many more

Where rtamt differs from docs/design/semantics.md (or cannot express something), the
translation below works around it and ``KNOWN_DIFFERENCES`` documents it; each
difference has its own explicit test (``test_known_difference_*``), nothing is
skipped silently.  The semantics were read from rtamt's installed source, see
``docs/design/rtamt_semantics.md``.

The oracle itself (generators, translation, rtamt evaluation, documented
differences) lives in ``safedec_env.rtamt_oracle`` so ``safedec stress``
runs from an installed package; this file holds the tests.

A small brute-force evaluator of the contract's (docs/design/semantics.md) semantics table
(``design_reference``) is included so the oracle itself can be checked against
the contract without the core (``test_rtamt_matches_design_reference``).
"""

from __future__ import annotations

import math
import os
import random

import numpy as np
import pytest

rtamt = pytest.importorskip("rtamt")

from safedec_env.rtamt_oracle import (  # noqa: E402 - after the skip
    BINARY_T,
    BOOL_BIN,
    INF,
    KNOWN_DIFFERENCES,
    MAX_LEN,
    MIN_DEPTH,
    MONITOR_EVERY,
    N_CASES,
    REGIONS,
    RT_INF,
    UNARY_T,
    VARS,
    RtamtNaN,
    assert_same,
    case_with_traces,
    design_reference,
    formula_depth,
    formula_ours,
    formula_ours_min,
    formula_rtamt,
    formula_rtamt_min,
    iff,
    make_case,
    rtamt_robustness,
    rtamt_spec,
)


SEEDS = list(range(N_CASES))


# --------------------------------------------------------------------------
# Tests that need only rtamt (the oracle and the generator)
# --------------------------------------------------------------------------


def test_generator_depth_and_coverage():
    seen = set()
    for seed in SEEDS[: max(200, min(N_CASES, 1000))]:
        case = make_case(seed)
        assert formula_depth(case.formula) >= MIN_DEPTH, case.describe()

        def walk(f):
            seen.add(f[0] if f[0] not in UNARY_T + BINARY_T else (f[0], f[1][1] is None))
            for k in f[1:]:
                if isinstance(k, tuple) and k and isinstance(k[0], str) and k[0] not in (
                    "var", "const", "neg", "abs", "bin"
                ):
                    walk(k)

        walk(case.formula)
    expected = {"true", "false", "cmp", "in", "not", "next", "prev", *BOOL_BIN}
    expected |= {(op, unb) for op in UNARY_T + BINARY_T for unb in (False, True)}
    assert expected <= seen, f"operators never generated: {expected - seen}"


N_REFERENCE = int(os.environ.get("SAFEDEC_ORACLE_REFERENCE_CASES", "60"))


@pytest.mark.parametrize("seed", list(range(N_REFERENCE)), ids=lambda s: f"seed_{s:04d}")
def test_rtamt_parses_and_matches_design_reference(seed):
    """The oracle agrees with the contract's (docs/design/semantics.md) table (brute force) on random cases, so a
    disagreement with the core is the core's, not a translation artefact."""
    case, _, _ = case_with_traces(seed)
    for w, theirs in case.traces:
        memo = {}
        ref = [design_reference(case.formula, w, t, memo) for t in range(len(w))]
        assert_same(ref, theirs, "contract reference vs rtamt\n" + case.describe(w))


N_PRECEDENCE = int(os.environ.get("SAFEDEC_ORACLE_PRECEDENCE_CASES", "100"))


@pytest.mark.parametrize("seed", list(range(N_PRECEDENCE)), ids=lambda s: f"seed_{s:04d}")
def test_rtamt_minimal_parentheses_mean_the_same(seed):
    """The precedence table above is rtamt's: the minimal-parenthesis rtamt text
    evaluates like the fully parenthesised one."""
    case, _, _ = case_with_traces(seed)
    text = formula_rtamt_min(case.formula)
    for w, theirs in case.traces:
        assert_same(rtamt_robustness(text, w), theirs, f"rtamt minimal parens: {text}\n" + case.describe(w))


# --------------------------------------------------------------------------
# Core vs rtamt
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sd():
    return pytest.importorskip("safedec_env")


def _our_spec(sd, text):
    return sd.Spec(text, regions=REGIONS, variables=VARS)


def _subformulas(f):
    """Immediate formula children of f (not expressions, not intervals)."""
    if f[0] in ("true", "false", "cmp", "in"):
        return []
    return [k for k in f[1:] if isinstance(k, tuple) and k and isinstance(k[0], str)]


def _replacements(f):
    """Formulas one shrinking step smaller than f: a node replaced by one of its children,
    an interval shortened/made bounded, an atom simplified."""
    out = list(_subformulas(f))
    tag = f[0]
    if tag == "cmp":
        for side in (2, 3):
            e = f[side]
            if e[0] in ("neg", "abs"):
                out.append(f[:side] + (e[1],) + f[side + 1 :])
            elif e[0] == "bin":
                out.extend(f[:side] + (k,) + f[side + 1 :] for k in (e[2], e[3]))
            elif e[0] == "var" and side == 3:
                out.append(f[:3] + (("const", 0.0),))
        return out
    if tag in UNARY_T + BINARY_T:
        lo, hi = f[1]
        for iv in {(0, None), (0, hi), (lo, lo), (0, 0 if hi is None else hi - lo)} - {(lo, hi)}:
            if iv[1] is None or iv[1] >= iv[0]:
                out.append((tag, iv) + f[2:])
    for i, k in enumerate(f):
        if i and isinstance(k, tuple) and k and isinstance(k[0], str) and k[0] not in (
            "var", "const", "neg", "abs", "bin"
        ):
            out.extend(f[:i] + (r,) + f[i + 1 :] for r in _replacements(k))
    return out


def _failure_kind(sd, f, w):
    """None if ours agrees with rtamt on (f, w); "value" if the numbers differ; the
    exception's type name if ours raises."""
    try:
        theirs = rtamt_robustness(formula_rtamt(f), w)
    except Exception:
        return None
    try:
        ours = _our_spec(sd, formula_ours(f, random.Random(0))).robustness_trace(w)
    except Exception as e:
        return type(e).__name__
    try:
        assert_same(ours, theirs, "")
    except AssertionError:
        return "value"
    return None


def shrink_report(sd, f, w, budget_s: float = 20.0) -> str:
    """Greedy shrink of a failing (formula, trace) to a small reproducer, for the report."""
    import time

    deadline = time.monotonic() + budget_s
    w = np.asarray(w, dtype=float)
    kind = _failure_kind(sd, f, w)
    if kind is None:
        return "(shrinking: the canonical spelling of the formula does not fail; the words/symbols chosen do)"
    _mismatch = lambda f2, w2: _failure_kind(sd, f2, w2) == kind  # noqa: E731
    progress = True
    while progress and time.monotonic() < deadline:
        progress = False
        for w2 in [w[:-1], w[1:], w[: len(w) // 2], w[len(w) // 2 :], np.round(w, 1), np.round(w, 0)]:
            if 0 < len(w2) < len(w) or (len(w2) == len(w) and not np.array_equal(w2, w, equal_nan=True)):
                if _mismatch(f, w2):
                    w, progress = w2, True
                    break
        for f2 in sorted(_replacements(f), key=lambda g: len(repr(g))):
            if time.monotonic() > deadline:
                break
            if _mismatch(f2, w):
                f, progress = f2, True
                break
    ours_text = formula_ours(f, random.Random(0))
    theirs = rtamt_robustness(formula_rtamt(f), w)
    try:
        ours = np.asarray(_our_spec(sd, ours_text).robustness_trace(w), dtype=float)
    except Exception as e:  # pragma: no cover - report only
        ours = repr(e)
    return (
        "minimal reproducer (shrunk):\n"
        f"  ours : {ours_text}\n  rtamt: {formula_rtamt(f)}\n"
        f"  trace = np.array({np.asarray(w).tolist()!r})\n"
        f"  ours  -> {ours if isinstance(ours, str) else ours.tolist()}\n"
        f"  rtamt -> {theirs.tolist()}"
    )


@pytest.mark.parametrize("seed", SEEDS, ids=lambda s: f"seed_{s:04d}")
def test_core_matches_rtamt(sd, seed):
    case, _, _ = case_with_traces(seed)
    print(case.describe())
    try:
        spec = _our_spec(sd, case.ours)
    except Exception as e:  # a parse error is a failure too, with the formula shown
        raise AssertionError(f"our parser rejected the formula: {e!r}\n{case.describe()}")
    non_finite = getattr(sd, "NonFiniteError", ValueError)
    finite_traces = []
    for w, theirs in case.traces:
        if not np.isfinite(w).all():  # KNOWN_DIFFERENCES["infinite_states_refused"]
            with pytest.raises(non_finite):
                spec.robustness_trace(w)
            continue
        finite_traces.append((w, theirs))
        ours = np.asarray(spec.robustness_trace(w), dtype=float)
        try:
            assert_same(ours, theirs, "robustness_trace\n" + case.describe(w))
        except AssertionError as e:
            raise AssertionError(f"{e}\n{shrink_report(sd, case.formula, w)}") from None
        assert_same([spec.robustness(w)], theirs[:1], "robustness (t=0)\n" + case.describe(w))

    # precedence: the same formula with only the parentheses rtamt's grammar needs
    text_min = formula_ours_min(case.formula, random.Random(seed + 17))
    try:
        spec_min = _our_spec(sd, text_min)
    except Exception as e:
        raise AssertionError(f"our parser rejected the minimal-parenthesis text {text_min!r}: {e!r}")
    for w, theirs in finite_traces:
        assert_same(spec_min.robustness_trace(w), theirs,
                    f"minimal parentheses (precedence)\n  ours(min): {text_min}\n" + case.describe(w))

    # str(spec) prints a spec that parses back to the same robustness
    printed = str(spec)
    try:
        spec_back = _our_spec(sd, printed)
    except Exception as e:
        raise AssertionError(f"str(spec) does not parse back: {printed!r}: {e!r}\n{case.describe()}")
    w, theirs = finite_traces[0]
    assert_same(spec_back.robustness_trace(w), theirs, f"str(spec) round trip: {printed}\n" + case.describe(w))

    if seed % MONITOR_EVERY == 0:
        # online monitor: value after t+1 pushes == offline value of w_0..w_t at 0,
        # and peek == offline value of prefix + candidate (docs/design/semantics.md, Semantics)
        rt = rtamt_spec(case.theirs)
        w = finite_traces[0][0][:12]
        rng = np.random.default_rng(seed)
        m = spec.monitor()
        for t in range(len(w)):
            cands = rng.uniform(-3, 3, size=(6, len(VARS)))
            try:
                expect = [rtamt_robustness(rt, np.vstack([w[:t], c[None]]))[0] for c in cands]
            except RtamtNaN:
                expect = None
            if expect is not None and t > 0:
                assert_same(m.peek(cands), expect, f"Monitor.peek after {t} pushes\n" + case.describe(w[:t]))
            m.push(w[t])
            assert_same(
                [m.robustness()],
                rtamt_robustness(rt, w[: t + 1])[:1],
                f"Monitor.robustness after {t + 1} pushes\n" + case.describe(w[: t + 1]),
            )


# Long prefixes: the online monitor must keep agreeing with the offline semantics after
# its internal buffers wrap/compact (powers of two are the usual places it goes wrong).
LONG_T = int(os.environ.get("SAFEDEC_ORACLE_LONG_T", "300"))
N_LONG_RANDOM = int(os.environ.get("SAFEDEC_ORACLE_LONG_CASES", "6"))
CHECKPOINTS = sorted(
    {t for k in range(1, 12) for t in (2**k - 2, 2**k - 1, 2**k, 2**k + 1)} | {0, LONG_T - 1}
)
LONG_SPECS = [  # (ours, rtamt): the paper's shapes over comparisons, and friends
    ("G (not ((x > 1) and (y > 1)))", "always (not (((x) > (1)) and ((y) > (1))))"),
    ("G (not (x > 2)) or ((not (x > 2)) U (y > 2))",
     "(always (not ((x) > (2)))) or ((not ((x) > (2))) until ((y) > (2)))"),
    ("G ((x > 0) -> G ((not (x > 0)) -> G (not (x > 0))))",
     "always (((x) > (0)) -> (always ((not ((x) > (0))) -> (always (not ((x) > (0)))))))"),
    ("G ((x > -2) or (y > -2))", "always (((x) > (-2)) or ((y) > (-2)))"),
    ("F (x > 2.5)", "eventually ((x) > (2.5))"),
    ("(x > -1) U (y > 2.5)", "((x) > (-1)) until ((y) > (2.5))"),
    ("(x > -2) W (y > 2)", "(always ((x) > (-2))) or (((x) > (-2)) until ((y) > (2)))"),
    ("G ((x > 1) -> F[0,5] (y > 0))", "always (((x) > (1)) -> (eventually[0,5] ((y) > (0))))"),
    ("F[3,inf) (x > 2)", "s_next (s_next (s_next (eventually ((x) > (2)))))"),
    ("G[0,7] (x > -2.5)", "always[0,7] ((x) > (-2.5))"),
    ("H (x > -2.9) and O[2,5] (y > 0)", "(historically ((x) > (-2.9))) and (once[2,5] ((y) > (0)))"),
    ("(x > -2) S (y > 2)", "((x) > (-2)) since ((y) > (2))"),
    ("G (Y (x > 0) or (z > 0))", "always ((prev ((x) > (0))) or ((z) > (0)))"),
    ("X (x > 0)", "next ((x) > (0))"),
]


def _long_trace(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(np.cumsum(rng.normal(0, 0.4, size=(n, len(VARS))), axis=0), -3, 3)


def _check_monitor_long(sd, ours: str, theirs: str, w: np.ndarray, seed: int):
    spec = _our_spec(sd, ours)
    rt = rtamt_spec(theirs)
    rng = np.random.default_rng(seed + 99)
    m = spec.monitor()
    where = f"\n  ours : {ours}\n  rtamt: {theirs}\n  trace: _long_trace({seed}, {len(w)})"
    for t in range(len(w)):
        if t in CHECKPOINTS and t > 0:
            cands = rng.uniform(-3, 3, size=(6, len(VARS)))
            expect = [rtamt_robustness(rt, np.vstack([w[:t], c[None]]))[0] for c in cands]
            try:
                got = m.peek(cands)
            except BaseException as e:  # a Rust panic arrives as BaseException
                raise AssertionError(f"Monitor.peek raised after {t} pushes: {e!r}{where}") from None
            assert_same(got, expect, f"Monitor.peek after {t} pushes{where}")
        try:
            m.push(w[t])
        except BaseException as e:
            raise AssertionError(f"Monitor.push #{t + 1} raised {type(e).__name__}: {e}{where}") from None
        if t in CHECKPOINTS:
            assert_same([m.robustness()], rtamt_robustness(rt, w[: t + 1])[:1],
                        f"Monitor.robustness after {t + 1} pushes{where}")
    assert len(m) == len(w)
    # and the offline answer on the whole trace
    assert_same(spec.robustness_trace(w), rtamt_robustness(rt, w), f"robustness_trace T={len(w)}{where}")


@pytest.mark.parametrize("k", range(len(LONG_SPECS)), ids=lambda k: LONG_SPECS[k][0])
def test_monitor_long_prefix_matches_rtamt(sd, k):
    ours, theirs = LONG_SPECS[k]
    _check_monitor_long(sd, ours, theirs, _long_trace(k, LONG_T), k)


@pytest.mark.parametrize("seed", range(N_LONG_RANDOM), ids=lambda s: f"seed_{s:04d}")
def test_monitor_long_prefix_random_formulas(sd, seed):
    case = make_case(seed)
    theirs = formula_rtamt(case.formula, shift=True)  # exact on any length
    _check_monitor_long(sd, case.ours, theirs, _long_trace(1000 + seed, min(LONG_T, 150)), 1000 + seed)


# --------------------------------------------------------------------------
# Known differences, each tested explicitly
# --------------------------------------------------------------------------


def test_known_difference_iff(sd):
    reason = KNOWN_DIFFERENCES["iff"].reason
    # Both sides true: ours is positive, rtamt's -|p - q| is not.
    w = np.array([[1.0, 0.5, 0.0], [-2.0, 0.5, 0.0]])
    ours = _our_spec(sd, "(x > 0) <-> (y > 0)").robustness_trace(w)
    assert_same(ours, [0.5, -0.5], reason)  # t0: min(max(-1, .5), max(-.5, 1)); t1: min(max(2, .5), max(-.5, -2))
    theirs = rtamt_robustness("(x > 0) <-> (y > 0)", w, patch_iff=False)
    assert_same(theirs, [-0.5, -2.5], "rtamt's iff is -|p - q|")
    # Equal infinities: rtamt gives NaN, ours +inf (both sides hold vacuously).
    w = np.ones((3, 3))
    theirs_raw = rtamt_robustness(
        "(always[1,2] (x > 0)) <-> (always[1,2] (y > 0))", w, patch_iff=False, check_nan=False
    )
    assert math.isnan(theirs_raw[2]), "rtamt now defines iff of equal infinities; update the note"
    ours = _our_spec(sd, "G[1,2] (x > 0) <-> G[1,2] (y > 0)").robustness_trace(w)
    assert_same(ours, [1.0, 1.0, INF], reason)


def test_known_difference_unless_unbounded(sd):
    with pytest.raises(Exception):
        rtamt_robustness("(x > 0) unless (y > 0)", np.zeros((3, 3)))
    rng = np.random.default_rng(1)
    for n in (1, 2, 5, 17):
        w = rng.uniform(-1, 1, size=(n, 3))
        theirs = rtamt_robustness("(always (x > 0)) or ((x > 0) until (y > 0))", w)
        for text in ("(x > 0) W (y > 0)", "(x > 0) unless[0,inf) (y > 0)"):
            assert_same(_our_spec(sd, text).robustness_trace(w), theirs, text)
        # the bounded form rtamt does support is the contract's G[0,b] p or p U[a,b] q
        theirs_b = rtamt_robustness("(x > 0) unless[1,3] (y > 0)", w)
        desugared = rtamt_robustness("(always[0,3] (x > 0)) or ((x > 0) until[1,3] (y > 0))", w)
        assert_same(theirs_b, desugared, "rtamt bounded unless desugaring")
        assert_same(_our_spec(sd, "(x > 0) W[1,3] (y > 0)").robustness_trace(w), theirs_b, "W[1,3]")


def test_known_difference_true_false(sd):
    w = np.zeros((4, 3))
    assert_same(rtamt_robustness("(0 < 1e999)", w), [INF] * 4, "rtamt +inf constant")
    assert_same(_our_spec(sd, "true").robustness_trace(w), [INF] * 4, "true = +inf")
    assert_same(_our_spec(sd, "false").robustness_trace(w), [-INF] * 4, "false = -inf")
    assert_same(_our_spec(sd, "true and x > 1").robustness_trace(w), [-1.0] * 4, "true is and's unit")


def test_known_difference_unbounded_with_offset(sd):
    rng = np.random.default_rng(2)
    for n in (1, 3, 8, MAX_LEN):
        w = rng.uniform(-1, 1, size=(n, 3))
        for ours, theirs in [
            ("G[2,inf) (x > 0)", f"always[2,{RT_INF}] (x > 0)"),
            ("F[2,inf) (x > 0)", "s_next s_next (eventually (x > 0))"),  # same thing, other way
            ("F[2,inf) (x > 0)", f"eventually[2,{RT_INF}] (x > 0)"),
            ("G[3,inf) (x > 0)", "next next next (always (x > 0))"),
            ("(x > 0) U[2,inf) (y > 0)", f"(x > 0) until[2,{RT_INF}] (y > 0)"),
            ("H[2,inf) (x > 0)", "prev prev (historically (x > 0))"),
            ("O[2,inf) (x > 0)", f"once[2,{RT_INF}] (x > 0)"),
            ("(x > 0) S[1,inf) (y > 0)", f"(x > 0) since[1,{RT_INF}] (y > 0)"),
        ]:
            assert_same(_our_spec(sd, ours).robustness_trace(w), rtamt_robustness(theirs, w), ours)


def test_known_difference_length_one_trace(sd):
    spec = rtamt_spec("always[0,2] (x > 0)")
    with pytest.raises(UnboundLocalError):
        spec.evaluate({"time": [0], "x": [1.0], "y": [0.0], "z": [0.0]})
    w = np.array([[1.5, 0.0, 0.0]])
    for ours, theirs in [
        ("G[0,2] (x > 0)", "always[0,2] (x > 0)"),
        ("G[1,2] (x > 0)", "always[1,2] (x > 0)"),
        ("F[1,2] (x > 0)", "eventually[1,2] (x > 0)"),
        ("X (x > 0)", "next (x > 0)"),
        ("Y (x > 0)", "prev (x > 0)"),
        ("(x > 0) S (y > 0)", "(x > 0) since (y > 0)"),
    ]:
        assert_same(_our_spec(sd, ours).robustness_trace(w), rtamt_robustness(theirs, w), ours)


def test_known_difference_unary_minus_and_literal_subtraction(sd):
    with pytest.raises(Exception):
        rtamt_spec("-x > 0")
    with pytest.raises(Exception):
        rtamt_spec("x - 1 > 0")
    w = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]])
    assert_same(_our_spec(sd, "-x > 0").robustness_trace(w), rtamt_robustness("(0 - (x)) > 0", w), "-x")
    assert_same(_our_spec(sd, "x - 1 > 0").robustness_trace(w), rtamt_robustness("x - (1) > 0", w), "x - 1")
    assert_same(_our_spec(sd, "x > -1.5").robustness_trace(w), rtamt_robustness("x > -1.5", w), "x > -1.5")


def test_known_difference_arithmetic_precedence(sd):
    w = np.array([[1.0, 0.5, 2.0], [-2.0, 4.0, 8.0]])
    # rtamt: + above -, * above /
    assert_same(rtamt_robustness("x - y + z > 0", w), rtamt_robustness("x - (y + z) > 0", w), "rtamt -+")
    assert_same(rtamt_robustness("x / y * z > 0", w), rtamt_robustness("x / (y * z) > 0", w), "rtamt /*")
    # ours: conventional (left-associative, * / above + -)
    theirs = rtamt_robustness("((x - y) + z) > 0", w)
    assert_same(_our_spec(sd, "x - y + z > 0").robustness_trace(w), theirs, "ours x - y + z")
    theirs = rtamt_robustness("((x / y) * z) > 0", w)
    assert_same(_our_spec(sd, "x / y * z > 0").robustness_trace(w), theirs, "ours x / y * z")
    theirs = rtamt_robustness("(x + (y * z)) > 0", w)
    assert_same(_our_spec(sd, "x + y * z > 0").robustness_trace(w), theirs, "ours x + y * z")


def test_known_difference_implies_associativity(sd):
    # a data point where the two readings differ
    w = np.array([[-1.0, -1.0, -1.0]])
    left = rtamt_robustness("((x > 0) -> (y > 0)) -> (z > 0)", w)
    right = rtamt_robustness("(x > 0) -> ((y > 0) -> (z > 0))", w)
    assert left[0] != right[0]
    assert_same(rtamt_robustness("x > 0 -> y > 0 -> z > 0", w), left, "rtamt is left-assoc")
    ours = _our_spec(sd, "x > 0 -> y > 0 -> z > 0").robustness_trace(w)
    # our parser follows rtamt here (rust_core/src/stl/parser.rs: "every binary operator
    # is left-associative"), although conventional logic reads a -> (b -> c)
    assert_same(ours, left, "ours: a -> b -> c is (a -> b) -> c, as in rtamt")


def test_known_difference_infinite_states_refused(sd):
    w = np.array([[1.0, 0.0, 0.0], [INF, 0.0, 0.0], [2.0, -INF, 0.0]])
    theirs = rtamt_robustness("(x > 0) and (y < 1)", w)
    assert_same(theirs, [1.0, 1.0, 2.0], "rtamt computes with infinite samples")
    spec = _our_spec(sd, "(x > 0) and (y < 1)")
    non_finite = getattr(sd, "NonFiniteError", ValueError)
    with pytest.raises(non_finite):
        spec.robustness_trace(w)
    with pytest.raises(non_finite):
        spec.robustness(w)
    m = spec.monitor()
    m.push(w[0])
    with pytest.raises(non_finite):
        m.push(w[1])
    with pytest.raises(non_finite):
        m.peek(w[1:2])
    assert len(m) == 1, "a refused state must not be pushed"
    assert_same([m.robustness()], [1.0], "monitor unchanged after a refused push")


def test_known_difference_nan_inputs_are_not_compared():
    with pytest.raises(RtamtNaN):
        rtamt_robustness("x - y > 0", np.array([[INF, INF, 0.0]]))
