//! Offline robustness and the online monitor against the naive evaluator.

mod common;

use std::sync::Arc;

use common::{formula, naive, trace, variables};
use proptest::prelude::*;
use safedec_core::geometry::Regions;
use safedec_core::stl::{printer::print, Monitor, Spec};

fn spec_of(f: &safedec_core::stl::Formula) -> Spec {
    let text = print(f, &variables(), &[]);
    Spec::parse(&text, &variables(), Regions::new()).unwrap_or_else(|e| panic!("printed `{text}` does not parse: {e}"))
}

/// Equal as floats, or both the same infinity; ±0 count as equal.
fn same(a: f64, b: f64) -> bool {
    a == b
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    #[test]
    fn printed_formulas_parse_back_to_themselves(f in formula(5)) {
        let spec = spec_of(&f);
        prop_assert_eq!(spec.formula(), &f);
    }

    #[test]
    fn offline_trace_equals_the_definition(f in formula(4), w in trace(12)) {
        let spec = spec_of(&f);
        let got = spec.robustness_trace(&w).unwrap();
        for (t, &g) in got.iter().enumerate() {
            let want = naive(&f, &w, t);
            prop_assert!(same(g, want), "t={} got {} want {} for `{}`", t, g, want, spec.to_text());
        }
    }

    #[test]
    fn monitor_equals_offline_on_every_prefix_and_peek(f in formula(4), w in trace(14), c in trace(3)) {
        let spec = Arc::new(spec_of(&f));
        let mut monitor = Monitor::new(spec.clone());
        let n = w.len() / 3;
        let candidates: Vec<f64> = c.clone();
        let count = candidates.len() / 3;
        for k in 0..n {
            // peek before pushing sample k: prefix w[..k] plus each candidate.
            let mut out = vec![0.0; count];
            monitor.peek(&candidates, &mut out).unwrap();
            for (a, &got) in out.iter().enumerate() {
                let mut extended = w[..k * 3].to_vec();
                extended.extend_from_slice(&candidates[a * 3..a * 3 + 3]);
                let want = naive(&f, &extended, 0);
                prop_assert!(same(got, want), "peek at k={} cand {}: got {} want {} for `{}`", k, a, got, want, spec.to_text());
            }
            let value = monitor.push(&w[k * 3..k * 3 + 3]).unwrap();
            let want = naive(&f, &w[..(k + 1) * 3], 0);
            prop_assert!(same(value, want), "push k={}: got {} want {} for `{}`", k, value, want, spec.to_text());
            prop_assert!(same(monitor.robustness().unwrap(), value));
        }
        // Sequences: the whole candidate trace as one sequence.
        let mut out = [0.0];
        monitor.peek_sequences(&candidates, count, &mut out).unwrap();
        let mut extended = w.clone();
        extended.extend_from_slice(&candidates);
        prop_assert!(same(out[0], naive(&f, &extended, 0)));
        prop_assert_eq!(monitor.len(), n);
    }

    #[test]
    fn reset_and_clone_behave_like_fresh_monitors(f in formula(3), w in trace(8)) {
        let spec = Arc::new(spec_of(&f));
        let mut monitor = Monitor::new(spec.clone());
        for s in w.chunks(3) { monitor.push(s).unwrap(); }
        let mut copy = monitor.clone();
        let last = &w[w.len() - 3..];
        prop_assert!(same(copy.push(last).unwrap(), monitor.clone().push(last).unwrap()));
        monitor.reset();
        prop_assert!(monitor.robustness().is_err());
        let mut fresh = Monitor::new(spec);
        for s in w.chunks(3) {
            prop_assert!(same(monitor.push(s).unwrap(), fresh.push(s).unwrap()));
        }
    }
}

fn parse(text: &str) -> Spec {
    Spec::parse(text, &variables(), Regions::new()).unwrap()
}

#[test]
fn hand_computed_values() {
    let w = [1.0, 0.5, 2.0, -2.0, 0.5, 1.0, 3.0, -1.0, 0.0, -4.0, 2.0, -1.0, 5.0, 0.0, -2.0];
    // Values worked out by hand from the definitions (and matching rtamt's
    // outputs recorded in docs/design/rtamt_semantics.md for the same trace).
    assert_eq!(parse("x > 0").robustness_trace(&w).unwrap(), vec![1.0, -2.0, 3.0, -4.0, 5.0]);
    assert_eq!(parse("G (x > 0)").robustness_trace(&w).unwrap(), vec![-4.0, -4.0, -4.0, -4.0, 5.0]);
    assert_eq!(
        parse("G[1,2] (x > 0)").robustness_trace(&w).unwrap(),
        vec![-2.0, -4.0, -4.0, 5.0, f64::INFINITY]
    );
    assert_eq!(parse("F[1,2] (x > 0)").robustness_trace(&w).unwrap(), vec![3.0, 3.0, 5.0, 5.0, f64::NEG_INFINITY]);
    assert_eq!(parse("H[1,2] (x > 0)").robustness_trace(&w).unwrap(), vec![f64::INFINITY, 1.0, -2.0, -2.0, -4.0]);
    assert_eq!(parse("(z > 0) U (x > 4)").robustness_trace(&w).unwrap(), vec![-1.0, -1.0, -1.0, -1.0, 1.0]);
    assert_eq!(parse("(z > 0) U[1,2] (x > 2)").robustness_trace(&w).unwrap(), vec![1.0, 1.0, -1.0, -1.0, f64::NEG_INFINITY]);
    assert_eq!(parse("(z < 1) S (x > 0)").robustness_trace(&w).unwrap(), vec![1.0, 0.0, 3.0, 2.0, 5.0]);
    assert_eq!(parse("(z < 1) S[1,2] (x > 0)").robustness_trace(&w).unwrap(), vec![f64::NEG_INFINITY, 0.0, 0.0, 2.0, 2.0]);
    assert_eq!(parse("(z > 0) W[1,2] (x > 2)").robustness_trace(&w).unwrap(), vec![1.0, 1.0, -1.0, -1.0, -2.0]);
    assert_eq!(parse("X (x > 0)").robustness_trace(&w).unwrap(), vec![-2.0, 3.0, -4.0, 5.0, f64::INFINITY]);
    assert_eq!(parse("Y (x > 0)").robustness_trace(&w).unwrap(), vec![f64::INFINITY, 1.0, -2.0, 3.0, -4.0]);
    assert_eq!(parse("x > 0 -> y > 0").robustness_trace(&w).unwrap(), vec![0.5, 2.0, -1.0, 4.0, 0.0]);
}

#[test]
fn wide_windows_match_the_definition() {
    // Windows wider than the trace, and bounds near u64::MAX, clip cleanly.
    let w: Vec<f64> = (0..60).flat_map(|i| [((i * 37) % 11) as f64 - 5.0, 0.0, 1.0]).collect();
    for text in ["G[0,1000] (x > 0)", "F[3,1000000000000000] (x > 0)", "(x > -4) U[2,500] (x > 4)", "H[0,99999] (x > -3)", "(x > -5) S[1,1000000] (x > 3)"] {
        let spec = parse(text);
        let got = spec.robustness_trace(&w).unwrap();
        for (t, g) in got.iter().enumerate() {
            assert!(same(*g, naive(spec.formula(), &w, t)), "{text} at {t}");
        }
    }
}

#[test]
fn deep_state_programs_spill_past_the_inline_stack() {
    // A right-nested sum needs a value stack deeper than the evaluator's inline buffer.
    let depth = 40;
    let text = format!("{}x{} > 0", "x + (".repeat(depth), ")".repeat(depth));
    let spec = parse(&text);
    let w = [0.25, 1.0, 2.0, -0.5, 0.0, 1.0];
    let got = spec.robustness_trace(&w).unwrap();
    assert_eq!(got, vec![0.25 * (depth as f64 + 1.0), -0.5 * (depth as f64 + 1.0)]);
    assert_eq!(got[0], naive(spec.formula(), &w, 0));
}
