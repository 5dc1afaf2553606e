"""The spec language's functions against rtamt (the oracle has ``abs``, ``sqrt``, ``exp`` and ``pow``):
seeded random terms under temporal operators, random traces, the robustness equal to the bit; a value
outside a function's domain is an error in both (rtamt raises Python's ``ValueError``, the core a typed
``NonFiniteError`` naming the call). The other functions are checked against libm in the Rust tests
(rust_core/tests/spec_math.rs)."""

from __future__ import annotations


import math
import random

import numpy as np
import pytest

import safedec_env as sd

pytest.importorskip("rtamt")
from safedec_env.rtamt_oracle import VARS, rtamt_robustness  # noqa: E402  (the oracle's own runner)


def random_term(rng: random.Random, depth: int) -> str:
    """A fully parenthesised term both languages read alike; arguments kept inside each domain."""
    if depth == 0 or rng.random() < 0.25:
        return rng.choice([rng.choice(VARS), f"{rng.randint(-8, 8) / 4}"])
    a = random_term(rng, depth - 1)
    kind = rng.choice(["abs", "sqrt", "exp", "pow_whole", "pow_real", "pow_var", "+", "-", "*"])
    if kind == "abs":
        return f"abs({a})"
    if kind == "sqrt":
        return f"sqrt(abs({a}))"
    if kind == "exp":
        # bounded below 1 in magnitude by 1 / (1 + |a|): no overflow to inf - inf
        return f"exp(({a}) / (1 + abs({a})))"
    if kind == "pow_whole":
        # a negative whole exponent only away from 0 (pow(0, -1): test_a_pole_is_infinite_not_an_error)
        return f"pow({a}, {rng.randint(0, 3)})" if rng.random() < 0.5 else f"pow(abs({a}) + 0.25, {rng.randint(-3, -1)})"
    if kind == "pow_real":
        return f"pow(abs({a}) + 0.5, {rng.choice([0.5, 1.5, -0.5, 2.25])})"
    if kind == "pow_var":
        b = random_term(rng, 0)
        return f"pow(abs({a}) / (1 + abs({a})) + 0.5, ({b}) / (1 + abs({b})))"
    b = random_term(rng, depth - 1)
    return f"({a} {kind} {b})"


def random_formula(rng: random.Random) -> str:
    atom = lambda: f"({random_term(rng, 3)} {rng.choice(['<', '>='])} {rng.randint(-4, 4) / 2})"  # noqa: E731
    ours_and_theirs = rng.choice([
        lambda p, q: f"always[0,{rng.randint(0, 3)}] {p}",
        lambda p, q: f"eventually[1,{rng.randint(1, 4)}] {p}",
        lambda p, q: f"({p} and {q})",
        lambda p, q: f"({p} until[0,3] {q})",
        lambda p, q: f"historically[0,2] ({p} or {q})",
    ])
    return ours_and_theirs(atom(), atom())


@pytest.mark.parametrize("seed", range(60))
def test_robustness_equals_rtamts_to_the_bit(seed):
    rng = random.Random(seed)
    text = random_formula(rng)
    spec = sd.Spec(text, variables=list(VARS))
    for _ in range(3):
        trace = np.array([[rng.randint(-12, 12) / 4 for _ in VARS] for _ in range(rng.randint(1, 12))])
        try:
            theirs = rtamt_robustness(text, trace)
        except (ValueError, OverflowError):
            # a domain error in rtamt: ours refuses too
            with pytest.raises(sd.SafeDecError):
                spec.robustness_trace(trace)
            continue
        ours = spec.robustness_trace(trace)
        assert np.array_equal(ours, theirs), f"{text}\n{trace}\nours   {ours}\ntheirs {theirs}"


def test_a_domain_error_is_an_error_in_both():
    trace = np.array([[-4.0, 0.0, 0.0]])
    for text, call in [("always (sqrt(x) > 0)", "sqrt(-4)"), ("always (pow(x, 0.5) > 0)", "pow(-4, 0.5)")]:
        with pytest.raises(ValueError):
            rtamt_robustness(text, trace)
        with pytest.raises(sd.NonFiniteError, match=call.replace("(", r"\(").replace(")", r"\)")):
            sd.Spec(text, variables=list(VARS)).robustness_trace(trace)


def test_a_pole_is_infinite_not_an_error():
    """pow(0, -1) is a pole, not outside the domain: +inf as IEEE 754 says and as our `1 / 0` is (Python's
    math.pow, hence rtamt, raises instead: a documented difference)."""
    trace = np.array([[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError):
        rtamt_robustness("always (pow(x, -1) > 0)", trace)
    assert sd.Spec("G (pow(x, -1) > 0)", variables=list(VARS)).robustness(trace) == math.inf
    assert sd.Spec("G (1 / x > 0)", variables=list(VARS)).robustness(trace) == math.inf


def test_the_functions_rtamt_lacks_are_libm_values_in_python_too():
    spec = sd.Spec("G (-cos(t1) - cos(t1 + t2) > 1) and G (min(sin(t1), tan(t2)) < 2) and G (log(t1) < 9)",
                   variables=["t1", "t2"])
    t1, t2 = 0.3, 2.9
    want = min(-math.cos(t1) - math.cos(t1 + t2) - 1, 2 - min(math.sin(t1), math.tan(t2)), 9 - math.log(t1))
    assert spec.robustness(np.array([[t1, t2]])) == want
    assert str(sd.Spec(str(spec), variables=["t1", "t2"])) == str(spec)
