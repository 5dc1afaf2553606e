"""The rtamt oracle: seeded random STL formulas in our syntax and rtamt's,
random traces, rtamt 0.4.10's offline robustness, a brute-force evaluator
of the contract's table (docs/design/semantics.md) and the documented
differences between the two languages (``KNOWN_DIFFERENCES``).

Used by the cross-check tests (tests/test_rtamt_oracle.py) and by
``safedec stress``'s differential, so an installed package can run the
stress command: ``pip install 'safedec-env[stress]'`` brings rtamt. The
semantics were read from rtamt's installed source, see
docs/design/rtamt_semantics.md.

``MAX_LEN`` and ``RT_INF`` are read at call time: a caller drawing longer
traces sets both (the stress command does).
"""


from __future__ import annotations

import math
import os
import random
import types
from dataclasses import dataclass

import numpy as np



def _rtamt():
    """rtamt, imported when first used (so the package imports without it)."""
    try:
        import rtamt
    except ImportError as err:  # the stress extra
        raise ImportError("the rtamt oracle needs rtamt 0.4.10: pip install 'safedec-env[stress]'") from err
    return rtamt

VARS = ("x", "y", "z")
MAX_LEN = 40
# rtamt has no `inf` bound; `[a, inf)` with a > 0 is emitted as `[a, RT_INF]`.
# Any RT_INF >= MAX_LEN - 1 is exact on traces of at most MAX_LEN samples
# (windows are clipped at the trace ends on both sides anyway).
RT_INF = MAX_LEN
ATOL = 1e-9
RTOL = 1e-12

N_CASES = int(os.environ.get("SAFEDEC_ORACLE_CASES", "300"))
TRACES_PER_CASE = int(os.environ.get("SAFEDEC_ORACLE_TRACES", "4"))
MONITOR_EVERY = 10  # every 10th seed also checks Monitor.push/peek
MIN_DEPTH = 4
MAX_DEPTH = 5



def iff(p: float, q: float) -> float:
    """Our `p <-> q`: (p -> q) and (q -> p); rtamt's differs (KNOWN_DIFFERENCES["iff"])."""
    return min(max(-p, q), max(-q, p))


# --------------------------------------------------------------------------
# Known differences between rtamt 0.4.10 and docs/design/semantics.md / our language
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class KnownDifference:
    ours: str
    rtamt: str
    reason: str


KNOWN_DIFFERENCES = {
    "iff": KnownDifference(
        ours="p <-> q = min(max(-p, q), max(-q, p)), i.e. (p -> q) and (q -> p)",
        rtamt="p <-> q = -|p - q|",
        reason="rtamt's iff is never positive, so it is unsound: (x > 0) <-> (y > 0) with "
        "x = 1, y = 2 holds but gets -1, and it is NaN when both sides are the same "
        "infinity. Ours keeps the sign of the Boolean verdict and is defined everywhere. "
        "The random cross-check patches rtamt's visitIff with our definition so the rest "
        "of the semantics is compared; test_known_difference_iff pins both readings.",
    ),
    "unless_unbounded": KnownDifference(
        ours="p W q  (and p W[a,inf) q)",
        rtamt="`p unless q` crashes the rtamt parser (AttributeError: visits the missing "
        "interval)",
        reason="rtamt's bounded unless is the contract's `G[0,b] p or p U[a,b] q`; the unbounded "
        "one is emitted as `(always p) or (p until q)`, which is the contract's definition.",
    ),
    "true_false": KnownDifference(
        ours="true / false",
        rtamt="no boolean literals in rtamt expressions (syntax error)",
        reason="emitted as (0 < 1e999) = +inf and (1e999 < 0) = -inf: `true` holds with "
        "infinite robustness (identity of `and`), `false` is the identity of `or`.",
    ),
    "unbounded_with_offset": KnownDifference(
        ours="G[a,inf) p, F[a,inf) p, p U[a,inf) q, H/O/S[a,inf)",
        rtamt="untimed operators are always [0,inf); there is no `inf` bound",
        reason=f"emitted as [a,{RT_INF}] (exact for traces of at most {MAX_LEN} samples) or, "
        "for odd seeds and long traces, with next/prev shifts: G[a,inf) p = X^a G p, "
        "F[a,inf) p = sX^a F p, p U[a,inf) q = G[0,a-1] p and sX^a (p U q), and the past "
        "mirrors (formula_rtamt(shift=True), exact on any length).",
    ),
    "length_one_trace": KnownDifference(
        ours="any formula on a 1-sample trace",
        rtamt="spec.evaluate raises UnboundLocalError ('duration') for len(time) == 1",
        reason="a bug in rtamt's sampling-period bookkeeping, not in the semantics; the "
        "oracle calls the offline interpreter directly (what evaluate does minus that "
        "check).",
    ),
    "unary_minus_and_literal_subtraction": KnownDifference(
        ours="-x, x - 1",
        rtamt="`-x` is a syntax error; `x - 1 > 0` raises 'Attempting full context ERROR'",
        reason="emitted as (0 - (x)) and ((x) - (1)); every rtamt operand is parenthesised.",
    ),
    "arithmetic_precedence": KnownDifference(
        ours="x - y + z  ==  (x - y) + z ;  x / y * z == (x / y) * z",
        rtamt="x - y + z == x - (y + z) ; x / y * z == x / (y * z)  (+ binds tighter than -, "
        "* tighter than /)",
        reason="rtamt's grammar lists the four operators at four precedence levels. The "
        "random tests parenthesise everything; test_known_difference_arithmetic_precedence "
        "pins both readings.",
    ),
    "implies_associativity": KnownDifference(
        ours="a -> b -> c  ==  (a -> b) -> c  (our parser follows rtamt)",
        rtamt="a -> b -> c  ==  (a -> b) -> c  (all rtamt binaries are left-associative)",
        reason="not a difference with rtamt but with conventional logic (a -> (b -> c)); "
        "test_known_difference_implies_associativity pins the reading.",
    ),
    "infinite_states_refused": KnownDifference(
        ours="any formula on a trace with a +/-inf sample",
        rtamt="computes with the infinities (inf - c = inf, ...)",
        reason="by design our core refuses non-finite states (sd.NonFiniteError, a "
        "ValueError): a state with an infinite coordinate cannot decide an action. "
        "Infinite *robustness* values (empty windows, true/false, weak next/prev) are "
        "compared like any other value. The random tests assert the refusal on the traces "
        "with infinite samples; test_known_difference_infinite_states_refused checks the "
        "monitor too.",
    ),
    "nan_from_infinite_inputs": KnownDifference(
        ours="x - y > 0 with x = y = inf",
        rtamt="nan (and Python min/max then propagate NaN order-dependently)",
        reason="inf - inf has no robustness; random traces that make any rtamt sub-result "
        "NaN are redrawn (counted), never compared.",
    ),
}


# --------------------------------------------------------------------------
# Formula AST (tuples), generator, and the two printers
# --------------------------------------------------------------------------
#
# Expr:    ("var", i) | ("const", c) | ("neg", e) | ("abs", e) | ("bin", op, e1, e2)
# Formula: ("true",) | ("false",) | ("cmp", op, e1, e2) | ("not", f)
#          | (op, f, g) for op in and/or/implies/iff
#          | ("next", f) | ("prev", f)
#          | (op, (lo, hi|None), f) for op in G/F/H/O
#          | (op, (lo, hi|None), f, g) for op in U/W/S

UNARY_T = ("G", "F", "H", "O")
BINARY_T = ("U", "W", "S")
BOOL_BIN = ("and", "or", "implies", "iff")
CMP_OPS = (">", ">=", "<", "<=")

OUR_WORDS = {
    "not": ("not", "!"),
    "and": ("and", "&"),
    "or": ("or", "|"),
    "implies": ("implies", "->"),
    "iff": ("iff", "<->"),
    "G": ("always", "G"),
    "F": ("eventually", "F"),
    "H": ("historically", "H"),
    "O": ("once", "O"),
    "U": ("until", "U"),
    "W": ("unless", "W"),
    "S": ("since", "S"),
    "next": ("next", "X"),
    "prev": ("prev", "Y"),
}
RT_WORDS = {
    "not": "not",
    "and": "and",
    "or": "or",
    "implies": "->",
    "iff": "<->",
    "G": "always",
    "F": "eventually",
    "H": "historically",
    "O": "once",
    "U": "until",
    "W": "unless",
    "S": "since",
    "next": "next",
    "prev": "prev",
}


def _const(rng: random.Random) -> float:
    return round(rng.uniform(-3.0, 3.0), rng.choice((0, 1, 2)))


def gen_expr(rng: random.Random, depth: int):
    if depth <= 0 or rng.random() < 0.45:
        return ("var", rng.randrange(len(VARS))) if rng.random() < 0.8 else ("const", _const(rng))
    k = rng.random()
    if k < 0.15:
        return ("neg", gen_expr(rng, depth - 1))
    if k < 0.3:
        return ("abs", gen_expr(rng, depth - 1))
    op = rng.choice("+-*/")
    if op == "/":
        # never divide by something that can be 0 (rtamt raises ZeroDivisionError)
        if rng.random() < 0.5:
            c = rng.choice((0.5, 1.5, 2.0, -2.5, 4.0))
            return ("bin", "/", gen_expr(rng, depth - 1), ("const", c))
        den = ("bin", "+", ("abs", gen_expr(rng, depth - 1)), ("const", rng.choice((0.5, 1.0, 2.0))))
        return ("bin", "/", gen_expr(rng, depth - 1), den)
    return ("bin", op, gen_expr(rng, depth - 1), gen_expr(rng, depth - 1))


# Circle regions: `in(c)` = r - |(x, y) - center| (signed distance, positive inside) is
# expressible in rtamt as `r > sqrt(...)`; boxes and polygons are not (no min/max terms).
CIRCLES = {"c0": ((0.5, -0.5), 1.2), "c1": ((-1.0, 1.5), 0.7)}
REGIONS = {k: {"type": "circle", "center": list(c), "radius": r} for k, (c, r) in CIRCLES.items()}


def gen_atom(rng: random.Random):
    r = rng.random()
    if r < 0.04:
        return ("true",)
    if r < 0.08:
        return ("false",)
    if r < 0.16:
        return ("in", rng.choice(sorted(CIRCLES)))
    op = rng.choice(CMP_OPS)
    lhs = gen_expr(rng, 2)
    rhs = ("const", _const(rng)) if rng.random() < 0.6 else gen_expr(rng, 1)
    return ("cmp", op, lhs, rhs)


def gen_interval(rng: random.Random):
    r = rng.random()
    if r < 0.3:
        return (0, None)
    if r < 0.45:
        return (rng.randint(1, 4), None)
    lo = rng.randint(0, 5)
    return (lo, lo + rng.randint(0, 8))


def gen_formula(rng: random.Random, depth: int):
    """A formula whose first-child path has exactly `depth` operators."""
    if depth <= 0:
        return gen_atom(rng)
    kind = rng.choices(
        ("not", "bool", "nextprev", "unary_t", "binary_t"), weights=(1, 3, 1, 3, 3)
    )[0]
    sub = lambda: gen_formula(rng, rng.randint(0, depth - 1))  # noqa: E731
    main = gen_formula(rng, depth - 1)
    if kind == "not":
        return ("not", main)
    if kind == "nextprev":
        return (rng.choice(("next", "prev")), main)
    if kind == "bool":
        op = rng.choice(BOOL_BIN)
        return (op, main, sub()) if rng.random() < 0.5 else (op, sub(), main)
    if kind == "unary_t":
        return (rng.choice(UNARY_T), gen_interval(rng), main)
    op = rng.choice(BINARY_T)
    iv = gen_interval(rng)
    return (op, iv, main, sub()) if rng.random() < 0.5 else (op, iv, sub(), main)


def formula_depth(f) -> int:
    tag = f[0]
    if tag in ("true", "false", "cmp", "in"):
        return 0
    kids = [k for k in f[1:] if isinstance(k, tuple) and k and isinstance(k[0], str)]
    return 1 + max(formula_depth(k) for k in kids)


def _num(c: float) -> str:
    return repr(float(c))


def expr_ours(e) -> str:
    tag = e[0]
    if tag == "var":
        return VARS[e[1]]
    if tag == "const":
        return _num(e[1])
    if tag == "neg":
        return f"-({expr_ours(e[1])})"
    if tag == "abs":
        return f"abs({expr_ours(e[1])})"
    return f"({expr_ours(e[2])} {e[1]} {expr_ours(e[3])})"


def expr_rtamt(e) -> str:
    tag = e[0]
    if tag == "var":
        return VARS[e[1]]
    if tag == "const":
        return f"({_num(e[1])})"
    if tag == "neg":
        return f"(0 - ({expr_rtamt(e[1])}))"
    if tag == "abs":
        return f"abs({expr_rtamt(e[1])})"
    return f"(({expr_rtamt(e[2])}) {e[1]} ({expr_rtamt(e[3])}))"


def interval_ours(iv, style: random.Random) -> str:
    lo, hi = iv
    if hi is None:
        if lo == 0 and style.random() < 0.6:
            return ""
        return f"[{lo},inf)" if style.random() < 0.8 else f"[{lo}, inf)"
    return f"[{lo},{hi}]" if style.random() < 0.8 else f"[{lo}, {hi}]"


def formula_ours(f, style: random.Random) -> str:
    """Our syntax (docs/design/semantics.md), words or symbols chosen by `style`, fully parenthesised."""
    tag = f[0]
    word = lambda t: style.choice(OUR_WORDS[t])  # noqa: E731
    if tag == "true":
        return "true"
    if tag == "false":
        return "false"
    if tag == "cmp":
        return f"{expr_ours(f[2])} {f[1]} {expr_ours(f[3])}"
    if tag == "in":
        return f"in({f[1]})"
    if tag in ("not", "next", "prev"):
        return f"{word(tag)} ({formula_ours(f[1], style)})"
    if tag in BOOL_BIN:
        return f"({formula_ours(f[1], style)}) {word(tag)} ({formula_ours(f[2], style)})"
    if tag in UNARY_T:
        return f"{word(tag)}{interval_ours(f[1], style)} ({formula_ours(f[2], style)})"
    if tag in BINARY_T:
        return (
            f"({formula_ours(f[2], style)}) {word(tag)}{interval_ours(f[1], style)} "
            f"({formula_ours(f[3], style)})"
        )
    raise ValueError(f)


def _rt_interval(iv) -> str:
    lo, hi = iv
    if hi is None:
        return f"[{lo},{max(RT_INF, lo)}]"
    return f"[{lo},{hi}]"


def _shifted_unbounded(tag, lo, p, q=None) -> str:
    """`[lo, inf)` (lo > 0) without a finite stand-in bound, exact on any length:
    G[a,inf) p = X^a G p, F[a,inf) p = sX^a F p, H[a,inf) p = Y^a H p, O[a,inf) p = sY^a O p,
    p U[a,inf) q = G[0,a-1] p and sX^a (p U q), p S[a,inf) q = H[0,a-1] p and sY^a (p S q)
    (weak next/prev give +inf past the ends, strong ones -inf: the empty-window values)."""
    def _nest(op, body):
        out = body
        for _ in range(lo):
            out = f"({op} {out})"
        return out

    if tag == "G":
        return _nest("next", f"(always ({p}))")
    if tag == "F":
        return _nest("s_next", f"(eventually ({p}))")
    if tag == "H":
        return _nest("prev", f"(historically ({p}))")
    if tag == "O":
        return _nest("s_prev", f"(once ({p}))")
    if tag == "U":
        return f"((always[0,{lo - 1}] ({p})) and {_nest('s_next', f'(({p}) until ({q}))')})"
    if tag == "S":
        return f"((historically[0,{lo - 1}] ({p})) and {_nest('s_prev', f'(({p}) since ({q}))')})"
    raise ValueError(tag)


def _rt_in(name: str) -> str:
    (cx, cy), rad = CIRCLES[name]
    dx, dy = f"((x) - ({_num(cx)}))", f"((y) - ({_num(cy)}))"
    return f"(({_num(rad)}) > (sqrt((({dx}) * ({dx})) + (({dy}) * ({dy})))))"


def formula_rtamt(f, shift: bool = False) -> str:
    """rtamt 0.4.10 syntax with the work-arounds of KNOWN_DIFFERENCES, fully parenthesised.
    shift=True writes `[a,inf)` (a > 0) with next/prev shifts instead of `[a,RT_INF]`, which
    is exact on traces of any length."""
    tag = f[0]
    r = lambda g: formula_rtamt(g, shift)  # noqa: E731
    if tag == "true":
        return "(0 < 1e999)"
    if tag == "false":
        return "(1e999 < 0)"
    if tag == "cmp":
        return f"(({expr_rtamt(f[2])}) {f[1]} ({expr_rtamt(f[3])}))"
    if tag == "in":
        return _rt_in(f[1])
    if tag in ("not", "next", "prev"):
        return f"({RT_WORDS[tag]} ({r(f[1])}))"
    if tag in BOOL_BIN:
        return f"(({r(f[1])}) {RT_WORDS[tag]} ({r(f[2])}))"
    if tag in UNARY_T:
        iv = f[1]
        if shift and iv[1] is None and iv[0] > 0:
            return _shifted_unbounded(tag, iv[0], r(f[2]))
        itv = "" if iv == (0, None) else _rt_interval(iv)
        return f"({RT_WORDS[tag]}{itv} ({r(f[2])}))"
    if tag in ("U", "S"):
        iv = f[1]
        if shift and iv[1] is None and iv[0] > 0:
            return _shifted_unbounded(tag, iv[0], r(f[2]), r(f[3]))
        itv = "" if iv == (0, None) else _rt_interval(iv)
        return f"(({r(f[2])}) {RT_WORDS[tag]}{itv} ({r(f[3])}))"
    if tag == "W":
        lo, hi = f[1]
        p, q = r(f[2]), r(f[3])
        if hi is not None:
            return f"(({p}) unless[{lo},{hi}] ({q}))"
        # rtamt crashes on an unbounded unless: the contract's G p or p U[a,inf) q
        if shift and lo > 0:
            return f"((always ({p})) or {_shifted_unbounded('U', lo, p, q)})"
        itv = "" if lo == 0 else _rt_interval(f[1])
        return f"((always ({p})) or (({p}) until{itv} ({q})))"
    raise ValueError(f)


# Minimal-parenthesis printers: parentheses only where rtamt's grammar needs them
# (our parser follows rtamt's precedence for the logical/temporal operators:
# rust_core/src/stl/parser.rs). Arithmetic stays fully parenthesised, since the
# two grammars differ there on purpose (KNOWN_DIFFERENCES["arithmetic_precedence"]).
BIN_LEVEL = {"U": 12, "W": 11, "S": 10, "and": 9, "or": 8, "implies": 7, "iff": 6}
PREFIX_LEVEL = 30
ATOM_LEVEL = 40


def _min_print(f, style, rt: bool):
    """(text, level) of f with minimal parentheses; rt selects rtamt's spelling."""
    tag = f[0]
    word = (lambda t: RT_WORDS[t]) if rt else (lambda t: style.choice(OUR_WORDS[t]))  # noqa: E731
    ex = expr_rtamt if rt else expr_ours
    if tag in ("true", "false"):
        return (formula_rtamt(f) if rt else tag), ATOM_LEVEL
    if tag == "cmp":
        return f"{ex(f[2])} {f[1]} {ex(f[3])}", ATOM_LEVEL - 1
    if tag == "in":
        return (_rt_in(f[1]) if rt else f"in({f[1]})"), ATOM_LEVEL

    def operand(g, need):
        text, level = _min_print(g, style, rt)
        return f"({text})" if level < need else text

    if tag in ("not", "next", "prev"):
        return f"{word(tag)} {operand(f[1], PREFIX_LEVEL)}", PREFIX_LEVEL
    if tag in UNARY_T:
        if rt:
            itv = "" if f[1] == (0, None) else _rt_interval(f[1])
        else:
            itv = interval_ours(f[1], style)
        return f"{word(tag)}{itv} {operand(f[2], PREFIX_LEVEL)}", PREFIX_LEVEL
    if tag in BOOL_BIN or tag in BINARY_T:
        level = BIN_LEVEL[tag]
        p, q = (f[1], f[2]) if tag in BOOL_BIN else (f[2], f[3])
        if tag in BINARY_T:
            if rt:
                if tag == "W" and f[1][1] is None:  # no unbounded unless in rtamt: atomic
                    itv = "" if f[1][0] == 0 else _rt_interval(f[1])
                    pt, qt = _min_print(p, style, rt)[0], _min_print(q, style, rt)[0]
                    return f"((always ({pt})) or (({pt}) until{itv} ({qt})))", ATOM_LEVEL
                itv = "" if f[1] == (0, None) else _rt_interval(f[1])
            else:
                itv = interval_ours(f[1], style)
        else:
            itv = ""
        return f"{operand(p, level)} {word(tag)}{itv} {operand(q, level + 1)}", level
    raise ValueError(f)


def formula_ours_min(f, style: random.Random) -> str:
    return _min_print(f, style, rt=False)[0]


def formula_rtamt_min(f) -> str:
    return _min_print(f, random.Random(0), rt=True)[0]


# --------------------------------------------------------------------------
# rtamt evaluation
# --------------------------------------------------------------------------


class RtamtNaN(Exception):
    """Some rtamt sub-result is NaN: the case has no defined robustness."""


def _patched_iff(self, node, *args, **kwargs):
    left = self.visit(node.children[0], *args, **kwargs)
    right = self.visit(node.children[1], *args, **kwargs)
    return [iff(l, r) for l, r in zip(left, right)]


def rtamt_spec(text: str):
    spec = _rtamt().StlDiscreteTimeOfflineSpecification()
    for v in VARS:
        spec.declare_var(v, "float")
    spec.spec = text
    spec.parse()
    return spec


def rtamt_robustness(text_or_spec, trace, patch_iff: bool = True, check_nan: bool = True):
    """rho(phi, w, t) for every t, from rtamt's discrete-time offline interpreter.

    Calls the interpreter directly instead of spec.evaluate() because evaluate
    crashes on 1-sample traces (KNOWN_DIFFERENCES["length_one_trace"]); the
    computation is otherwise identical to evaluate's.
    """
    spec = rtamt_spec(text_or_spec) if isinstance(text_or_spec, str) else text_or_spec
    trace = np.asarray(trace, dtype=float).reshape(-1, len(VARS))
    n = trace.shape[0]
    interp = spec.offline_interpreter
    interp.set_ast(spec.ast)
    if patch_iff:
        interp.visitIff = types.MethodType(_patched_iff, interp)
    elif "visitIff" in interp.__dict__:
        del interp.visitIff
    interp.ast.offline_results.clear()
    dataset = {"time": list(range(n))}
    for i, v in enumerate(VARS):
        dataset[v] = [float(a) for a in trace[:, i]]
    interp.set_variable_to_ast_from_dataset(dataset)
    out = interp.visitAst(interp.ast, n)[-1]
    if check_nan:
        for key, vals in interp.ast.offline_results.items():
            if key != "time" and any(isinstance(a, float) and math.isnan(a) for a in vals):
                raise RtamtNaN(str(key))
    return np.array(out, dtype=float)


# --------------------------------------------------------------------------
# docs/design/semantics.md semantics, brute force (only to check the oracle itself)
# --------------------------------------------------------------------------

INF = math.inf


def _expr_ref(e, w, t):
    tag = e[0]
    if tag == "var":
        return float(w[t, e[1]])
    if tag == "const":
        return float(e[1])
    if tag == "neg":
        return -_expr_ref(e[1], w, t)
    if tag == "abs":
        return abs(_expr_ref(e[1], w, t))
    a, b = _expr_ref(e[2], w, t), _expr_ref(e[3], w, t)
    op = e[1]
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    return a / b


def design_reference(f, w, t, _memo=None):
    """rho(f, w, t) straight from the contract's (docs/design/semantics.md) table (plus: weak next/prev = +inf at the
    trace ends, iff = min(max(-p, q), max(-q, p)))."""
    memo = {} if _memo is None else _memo
    key = (id(f), t)
    if key not in memo:
        memo[key] = _design_reference(f, w, t, memo)
    return memo[key]


def _design_reference(f, w, t, memo):
    n = w.shape[0]
    tag = f[0]
    rho = lambda g, s: design_reference(g, w, s, memo)  # noqa: E731
    if tag == "true":
        return INF
    if tag == "false":
        return -INF
    if tag == "cmp":
        a, b = _expr_ref(f[2], w, t), _expr_ref(f[3], w, t)
        return a - b if f[1] in (">", ">=") else b - a
    if tag == "in":
        (cx, cy), rad = CIRCLES[f[1]]
        return rad - math.sqrt((w[t, 0] - cx) ** 2 + (w[t, 1] - cy) ** 2)
    if tag == "not":
        return -rho(f[1], t)
    if tag == "and":
        return min(rho(f[1], t), rho(f[2], t))
    if tag == "or":
        return max(rho(f[1], t), rho(f[2], t))
    if tag == "implies":
        return max(-rho(f[1], t), rho(f[2], t))
    if tag == "iff":
        return iff(rho(f[1], t), rho(f[2], t))
    if tag == "next":
        return rho(f[1], t + 1) if t + 1 < n else INF
    if tag == "prev":
        return rho(f[1], t - 1) if t >= 1 else INF
    lo, hi = f[1]
    hi = math.inf if hi is None else hi
    if tag in ("G", "F", "U", "W"):
        window = [s for s in range(t + lo, n) if s <= t + hi]
    else:
        window = [s for s in range(max(0, t - int(min(hi, t))), t - lo + 1)]
    if tag == "G":
        return min((rho(f[2], s) for s in window), default=INF)
    if tag == "F":
        return max((rho(f[2], s) for s in window), default=-INF)
    if tag == "H":
        return min((rho(f[2], s) for s in window), default=INF)
    if tag == "O":
        return max((rho(f[2], s) for s in window), default=-INF)
    if tag in ("U", "W"):
        p, q = f[2], f[3]
        until = max(
            (min([rho(q, s)] + [rho(p, u) for u in range(t, s)]) for s in window), default=-INF
        )
        if tag == "U":
            return until
        g = min((rho(p, s) for s in range(t, n) if s <= t + hi), default=INF)
        return max(g, until)
    if tag == "S":
        p, q = f[2], f[3]
        return max(
            (min([rho(q, s)] + [rho(p, u) for u in range(s + 1, t + 1)]) for s in window),
            default=-INF,
        )
    raise ValueError(f)


# --------------------------------------------------------------------------
# Cases
# --------------------------------------------------------------------------


def gen_trace(rng: random.Random, with_inf: bool) -> np.ndarray:
    n = rng.randint(1, MAX_LEN)
    nr = np.random.default_rng(rng.randrange(2**32))
    w = nr.uniform(-3.0, 3.0, size=(n, len(VARS)))
    if rng.random() < 0.3:  # ties exercise min/max on equal values
        w = np.round(w, 0)
    if with_inf:
        k = rng.randint(1, 3)
        idx = nr.integers(0, n * len(VARS), size=k)
        w.reshape(-1)[idx] = nr.choice([INF, -INF], size=k)
    return w


@dataclass
class Case:
    seed: int
    formula: tuple
    ours: str
    theirs: str
    traces: list

    def describe(self, trace=None) -> str:
        s = f"seed {self.seed}\n  ours : {self.ours}\n  rtamt: {self.theirs}"
        if trace is not None:
            s += f"\n  trace (T={len(trace)}, columns {VARS}):\n{np.array2string(np.asarray(trace), precision=17)}"
        return s


def make_case(seed: int) -> Case:
    rng = random.Random(seed)
    depth = rng.randint(MIN_DEPTH, MAX_DEPTH)
    f = gen_formula(rng, depth)
    style = random.Random(seed * 7919 + 1)
    # odd seeds write `[a,inf)` with next/prev shifts, even ones with a finite bound
    return Case(seed, f, formula_ours(f, style), formula_rtamt(f, shift=seed % 2 == 1), [])


def case_with_traces(seed: int, spec=None):
    """The case plus TRACES_PER_CASE (trace, rtamt robustness) pairs; traces that make
    rtamt produce NaN anywhere are redrawn (KNOWN_DIFFERENCES['nan_from_infinite_inputs'])."""
    case = make_case(seed)
    spec = spec or rtamt_spec(case.theirs)
    rng = random.Random(seed ^ 0x5EED)
    redrawn = 0
    for k in range(TRACES_PER_CASE):
        with_inf = k % 4 == 3
        for attempt in range(6):
            w = gen_trace(rng, with_inf and attempt < 5)
            try:
                case.traces.append((w, rtamt_robustness(spec, w)))
                break
            except RtamtNaN:
                redrawn += 1
        else:  # pragma: no cover - a finite trace cannot produce NaN with patched iff
            raise AssertionError(f"rtamt NaN on finite traces:\n{case.describe()}")
    return case, spec, redrawn


def assert_same(ours, theirs, what: str):
    ours = np.asarray(ours, dtype=float)
    theirs = np.asarray(theirs, dtype=float)
    assert ours.shape == theirs.shape, f"{what}: shape {ours.shape} != rtamt {theirs.shape}"
    bad = []
    for t, (a, b) in enumerate(zip(ours, theirs)):
        if math.isinf(b) or math.isinf(a) or math.isnan(a):
            ok = a == b
        else:
            ok = abs(a - b) <= ATOL + RTOL * abs(b)
        if not ok:
            bad.append(t)
    if bad:
        rows = "\n".join(f"    t={t}: ours {float(ours[t])!r}  rtamt {float(theirs[t])!r}" for t in bad[:10])
        raise AssertionError(f"{what}: {len(bad)} of {len(theirs)} indices differ\n{rows}")
