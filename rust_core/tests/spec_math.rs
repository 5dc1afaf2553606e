//! The spec language's functions (`sin`, `cos`, `tan`, `sqrt`, `exp`, `log`,
//! `min`, `max`, `pow`): values are the platform's libm values, a domain error
//! is an error (never a NaN that `min` / `max` would drop), the printed text
//! re-parses to the same tree, and the interval bounds of a term contain its
//! value at every sample of the declared ranges.

use proptest::prelude::*;
use safedec_core::geometry::Regions;
use safedec_core::stl::state::StateProgram;
use safedec_core::stl::{Expr, Formula, Func, Spec};
use safedec_core::Error;

fn parse(text: &str) -> Result<Spec, Error> {
    Spec::parse(text, &["x".to_string(), "y".to_string()], Regions::new())
}

/// The robustness of `text` at the one sample (x, y).
fn value(text: &str, x: f64, y: f64) -> Result<f64, Error> {
    parse(text)?.robustness(&[x, y])
}

#[test]
fn each_function_is_the_libm_function() {
    let xs: [f64; 9] = [-3.7, -1.0, -0.0, 0.0, 0.25, 1.0, 2.5, 31.0, 1e-300];
    for &x in &xs {
        let cases: [(&str, f64); 5] =
            [("sin(x)", x.sin()), ("cos(x)", x.cos()), ("tan(x)", x.tan()), ("exp(x)", x.exp()), ("abs(x)", x.abs())];
        for (term, want) in cases {
            assert_eq!(value(&format!("{term} > 0"), x, 0.0).unwrap().to_bits(), want.to_bits(), "{term} at {x}");
        }
        if x >= 0.0 {
            assert_eq!(value("sqrt(x) > 0", x, 0.0).unwrap(), x.sqrt());
            assert_eq!(value("log(x) > 0", x, 0.0).unwrap(), x.ln());
        }
        for y in [-2.0f64, 0.5, 3.0] {
            assert_eq!(value("min(x, y) > 0", x, y).unwrap(), x.min(y));
            assert_eq!(value("max(x, y) > 0", x, y).unwrap(), x.max(y));
            if x >= 0.0 || y.fract() == 0.0 {
                assert_eq!(value("pow(x, y) > 0", x, y).unwrap().to_bits(), x.powf(y).to_bits(), "pow({x}, {y})");
            }
        }
    }
}

#[test]
fn a_domain_error_is_an_error_that_names_the_call() {
    for (text, x, y, named) in [
        ("sqrt(x) > 0", -1.0, 0.0, "sqrt(-1)"),
        ("log(x) > -5", -2.0, 0.0, "log(-2)"),
        ("pow(x, y) > 0", -8.0, 0.5, "pow(-8, 0.5)"),
        // states are finite; an infinite term comes from a division
        ("sin(1 / x) > 0", 0.0, 0.0, "sin(inf)"),
        ("cos(-1 / x) < 2", 0.0, 0.0, "cos(-inf)"),
        ("tan(y / x) < 2", 0.0, 1.0, "tan(inf)"),
    ] {
        match value(text, x, y) {
            Err(Error::NonFinite(message)) => assert!(message.contains(named), "{text}: {message}"),
            other => panic!("{text} at ({x}, {y}) gave {other:?}, not a domain error"),
        }
    }
    // log(0) is the limit -inf, not an error
    assert_eq!(value("log(x) < 0", 0.0, 0.0).unwrap(), f64::INFINITY);
}

#[test]
fn a_nan_argument_is_never_dropped_by_min_max_or_pow() {
    // 0 / 0 is NaN: IEEE's min, max and pow(1, NaN) would turn it into a number
    for text in ["min(x / y, 1) > 0", "max(x / y, -1) < 5", "pow(1, x / y) > 0", "pow(x / y, 0) > 0"] {
        assert!(matches!(value(text, 0.0, 0.0), Err(Error::NonFinite(_))), "{text}");
    }
}

#[test]
fn wrong_argument_counts_are_syntax_errors_that_say_the_arity() {
    for (text, says) in [
        ("pow(x) > 0", "`pow` takes 2 arguments (base, exponent), found 1"),
        ("min(x, y, 1) > 0", "`min` takes 2 arguments (a, b), found 3"),
        ("sin(x, y) > 0", "`sin` takes one argument, found 2"),
    ] {
        let message = parse(text).unwrap_err().to_string();
        assert!(message.contains(says), "{text}: {message}");
    }
    assert!(parse("sin() > 0").is_err());
}

#[test]
fn function_names_stay_free_as_variable_names() {
    // `exp` not followed by `(` is a variable
    let spec = Spec::parse("exp > 1 and sin(exp) < 1", &["exp".to_string()], Regions::new()).unwrap();
    assert_eq!(spec.robustness(&[2.0]).unwrap(), 1.0f64.min(1.0 - 2.0f64.sin()));
}

// ------------------------------------------------------------ printing

fn term() -> impl Strategy<Value = Expr> {
    let leaf = prop_oneof![(0usize..2).prop_map(Expr::Var), (-20i32..20).prop_map(|c| Expr::Const(c as f64 / 4.0))];
    leaf.prop_recursive(3, 12, 2, |inner| {
        prop_oneof![
            (proptest::sample::select(Func::ALL.to_vec()), inner.clone(), inner.clone()).prop_map(|(f, a, b)| {
                Expr::Call(f, if f.arity() == 1 { vec![a] } else { vec![a, b] })
            }),
            (inner.clone(), inner.clone())
                .prop_map(|(a, b)| Expr::Bin(safedec_core::stl::BinOp::Sub, Box::new(a), Box::new(b))),
            inner.prop_map(|a| match a {
                Expr::Const(c) => Expr::Const(-c),
                other => Expr::Neg(Box::new(other)),
            }),
        ]
    })
}

proptest! {
    #[test]
    fn printed_terms_parse_back_to_the_same_tree(e in term()) {
        let formula = Formula::Cmp(safedec_core::stl::CmpOp::Gt, e, Expr::Const(0.0));
        let text = safedec_core::stl::printer::print(&formula, &["x".into(), "y".into()], &[]);
        let back = parse(&text).map_err(|err| TestCaseError::fail(format!("{text}: {err}")))?;
        prop_assert_eq!(back.formula(), &formula, "{}", text);
    }
}

// ------------------------------------------------------------ interval bounds

/// Terms of one variable `x` with each function once or nested, so the
/// bounds are checked against the function's own shape; with whether `x`
/// occurs once, where the bounds are the range (up to an ulp).
fn ranged_term() -> impl Strategy<Value = (String, bool)> {
    let one = prop_oneof![
        Just("sin(x)"),
        Just("cos(x)"),
        Just("tan(x)"),
        Just("sqrt(x)"),
        Just("exp(x)"),
        Just("log(x)"),
        Just("min(x, 0.5)"),
        Just("max(x, -1)"),
        Just("pow(x, 2)"),
        Just("pow(x, 3)"),
        Just("pow(x, -1)"),
        Just("pow(x, -2)"),
        Just("pow(x, 0.5)"),
        Just("pow(2, x)"),
        Just("pow(0.5, x)"),
        Just("pow(x, 0)"),
        Just("sin(2 * x) + cos(x)"),
        Just("exp(sin(x))"),
        Just("sqrt(abs(x))"),
        Just("log(exp(x))"),
        Just("pow(cos(x), 2)"),
        Just("pow(x, x)"),
    ];
    one.prop_map(|t| (t.to_string(), t.matches("(x").count() + t.matches(" x").count() == 1))
}

/// `lo`, `hi` and points between them, the ends included.
fn samples(lo: f64, hi: f64) -> Vec<f64> {
    (0..=400).map(|k| (lo + (hi - lo) * k as f64 / 400.0).clamp(lo, hi)).chain([lo, hi]).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// The bounds contain the value at every sample of the range where the
    /// term is defined, and are close to the sampled extremes (within the
    /// sampling's resolution) where the extreme is attained.
    #[test]
    fn the_bounds_contain_every_value_in_the_range((term, once) in ranged_term(), a in -800i32..800, w in 0i32..800) {
        let (lo, hi) = (a as f64 / 100.0, (a + w) as f64 / 100.0);
        let spec = Spec::parse(&format!("{term} > 0"), &["x".to_string()], Regions::new()).unwrap();
        let program = StateProgram::compile(spec.formula());
        let (blo, bhi) = program.range(&[(lo, hi)], spec.context());
        let mut seen = (f64::INFINITY, f64::NEG_INFINITY);
        for x in samples(lo, hi) {
            if let Ok(v) = spec.robustness(&[x]) {
                prop_assert!(blo <= v && v <= bhi, "{term} at {x} is {v}, outside [{blo}, {bhi}] over [{lo}, {hi}]");
                seen = (seen.0.min(v), seen.1.max(v));
            }
        }
        // tight: every finite bound is within the sampling's resolution of a value seen
        // (exact functions' ranges on a fine grid; tan and negative powers may be unbounded)
        if once && seen.0.is_finite() && blo.is_finite() && !term.contains("tan") && !term.contains("-") {
            let slope = 8.0 * (hi - lo) / 400.0 + 1e-12;
            prop_assert!(seen.0 - blo <= slope * seen.0.abs().max(1.0) * 4.0, "{term} over [{lo}, {hi}]: lower {blo}, seen {}", seen.0);
            prop_assert!(bhi - seen.1 <= slope * seen.1.abs().max(1.0) * 4.0, "{term} over [{lo}, {hi}]: upper {bhi}, seen {}", seen.1);
        }
    }
}

#[test]
fn exact_ranges_at_known_points() {
    let range = |term: &str, lo: f64, hi: f64| {
        let spec = Spec::parse(&format!("{term} > 0"), &["x".to_string()], Regions::new()).unwrap();
        StateProgram::compile(spec.formula()).range(&[(lo, hi)], spec.context())
    };
    // a peak and a dip inside the range reach the function's extremes exactly
    assert_eq!(range("sin(x)", 0.0, 6.3), (-1.0, 1.0));
    assert_eq!(range("cos(x)", -1.0, 1.0).1, 1.0);
    assert_eq!(range("sqrt(x)", 4.0, 9.0), (2.0, 3.0));
    assert_eq!(range("sqrt(x)", -5.0, 9.0), (0.0, 3.0));
    assert_eq!(range("min(x, 1)", -2.0, 3.0), (-2.0, 1.0));
    // an even power over a range through 0 bottoms out at 0; an odd one is monotone
    let (l, h) = range("pow(x, 2)", -3.0, 2.0);
    assert!(l <= 0.0 && l > -1e-300 && h >= 9.0 && h < 9.0 + 1e-14, "({l}, {h})");
    let (l, h) = range("pow(x, 3)", -2.0, 1.0);
    assert!(l <= -8.0 && l > -8.0 - 1e-14 && h >= 1.0 && h < 1.0 + 1e-15, "({l}, {h})");
    // a pole inside the range: unbounded
    assert_eq!(range("tan(x)", 1.0, 2.0), (f64::NEG_INFINITY, f64::INFINITY));
    assert_eq!(range("pow(x, -1)", -1.0, 1.0), (f64::NEG_INFINITY, f64::INFINITY));
    // a negative base under a varying exponent is refused at points, unbounded here
    assert_eq!(range("pow(x, x)", -1.0, 1.0), (f64::NEG_INFINITY, f64::INFINITY));
}
