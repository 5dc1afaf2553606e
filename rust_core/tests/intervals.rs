//! Robust satisfaction intervals against brute force over continuations:
//! every continuation's offline robustness (the rtamt-equal semantics) lies
//! in `[lower, upper]` for random formulas; the interval is the exact range
//! when every variable feeds one atom occurrence (the independence the
//! interval assumes); known prefixes give `lower = upper = value`.

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::geometry::Regions;
use safedec_core::stl::{Monitor, Spec};

const BIG: f64 = 1e6;

/// A random formula of bounded future horizon as text, its atoms numbered
/// by `atom(i)` in order of appearance.
fn formula(depth: u32) -> BoxedStrategy<String> {
    let leaf = Just("@".to_string()).boxed();
    leaf.prop_recursive(depth, 12, 2, |inner| {
        let w = (0u64..=1, 0u64..=1).prop_map(|(a, d)| (a, a + d));
        prop_oneof![
            inner.clone().prop_map(|p| format!("(not {p})")),
            (inner.clone(), inner.clone()).prop_map(|(p, q)| format!("({p} and {q})")),
            (inner.clone(), inner.clone()).prop_map(|(p, q)| format!("({p} or {q})")),
            (inner.clone(), inner.clone()).prop_map(|(p, q)| format!("({p} -> {q})")),
            (w.clone(), inner.clone()).prop_map(|((a, b), p)| format!("(G[{a},{b}] {p})")),
            (w.clone(), inner.clone()).prop_map(|((a, b), p)| format!("(F[{a},{b}] {p})")),
            (w.clone(), inner.clone(), inner.clone()).prop_map(|((a, b), p, q)| format!("({p} U[{a},{b}] {q})")),
            inner.clone().prop_map(|p| format!("(X {p})")),
            (w.clone(), inner.clone()).prop_map(|((a, b), p)| format!("(H[{a},{b}] {p})")),
            (w.clone(), inner.clone()).prop_map(|((a, b), p)| format!("(O[{a},{b}] {p})")),
            (w, inner.clone(), inner.clone()).prop_map(|((a, b), p, q)| format!("({p} S[{a},{b}] {q})")),
            inner.prop_map(|p| format!("(Y {p})")),
        ]
    })
    .boxed()
}

fn fill(template: &str, atom: impl Fn(usize) -> String) -> String {
    let mut out = String::new();
    let mut i = 0;
    for c in template.chars() {
        if c == '@' {
            out.push_str(&atom(i));
            i += 1;
        } else {
            out.push(c);
        }
    }
    out
}

fn spec(text: &str, variables: &[&str]) -> Arc<Spec> {
    let variables: Vec<String> = variables.iter().map(|v| v.to_string()).collect();
    Arc::new(Spec::parse(text, &variables, Regions::new()).unwrap())
}

/// min and max of the offline robustness over every continuation of `prefix`
/// (samples of `dim`) by `len` samples from `alphabet` (letters of `dim` values).
fn brute(spec: &Spec, prefix: &[f64], dim: usize, alphabet: &[Vec<f64>], len: usize) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let total = alphabet.len().pow(len as u32);
    let mut trace = prefix.to_vec();
    for code in 0..total {
        trace.truncate(prefix.len());
        let mut c = code;
        for _ in 0..len {
            trace.extend_from_slice(&alphabet[c % alphabet.len()]);
            c /= alphabet.len();
        }
        let v = spec.robustness(&trace).unwrap();
        lo = lo.min(v);
        hi = hi.max(v);
    }
    assert_eq!(trace.len() % dim, 0);
    (lo, hi)
}

/// The monitor's interval after pushing `prefix`.
fn interval(spec: &Arc<Spec>, prefix: &[f64], dim: usize) -> (f64, f64) {
    let mut monitor = Monitor::new(spec.clone());
    let n = prefix.len() / dim;
    for s in prefix.chunks(dim).take(n - 1) {
        monitor.push(s).unwrap();
    }
    // the last sample as a peeked candidate and as a pushed state must agree
    let (mut l, mut u) = ([0.0], [0.0]);
    monitor.peek_bounds(&prefix[(n - 1) * dim..], &mut l, &mut u).unwrap();
    monitor.push(&prefix[(n - 1) * dim..]).unwrap();
    let pushed = monitor.bounds().unwrap();
    assert_eq!((l[0], u[0]), pushed, "peek_bounds and bounds after push differ");
    pushed
}

fn letters(values: &[f64], dim: usize) -> Vec<Vec<f64>> {
    let mut out = vec![vec![]];
    for _ in 0..dim {
        out = out.into_iter().flat_map(|p| values.iter().map(move |v| [p.clone(), vec![*v]].concat())).collect();
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn every_continuation_lies_in_the_interval(
        template in formula(3), atoms in prop::collection::vec((0usize..2, 0usize..4), 12),
        prefix in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 2..8),
    ) {
        const CMP: [&str; 4] = ["x > 0.5", "x < -0.5", "y > 0", "y <= 0.5"];
        let text = fill(&template, |i| CMP[atoms[i % atoms.len()].1].to_string());
        let spec = spec(&text, &["x", "y"]);
        let h = spec.formula().future_horizon().unwrap() as usize;
        prop_assume!(h <= 3);
        let prefix = &prefix[..prefix.len() / 2 * 2];
        let n = prefix.len() / 2;
        let len = (h + 1).saturating_sub(n);
        let (lo, hi) = interval(&spec, prefix, 2);
        let (blo, bhi) = brute(&spec, prefix, 2, &letters(&[-1.0, 0.0, 1.0], 2), len);
        prop_assert!(lo <= blo && bhi <= hi, "{text}: interval [{lo}, {hi}] misses brute force [{blo}, {bhi}]");
        if len == 0 {
            // nothing is left open: the interval is the value
            prop_assert_eq!((lo, hi), (blo, blo), "{}", text);
        }
    }

    #[test]
    fn the_interval_is_the_range_when_atoms_are_independent(
        template in formula(3), signs in prop::collection::vec(any::<bool>(), 4),
        prefix in prop::collection::vec(prop::sample::select(vec![-BIG, BIG]), 4..12),
    ) {
        prop_assume!(template.matches('@').count() <= 4);
        let vars = ["a", "b", "c", "d"];
        let text = fill(&template, |i| format!("{} {} 0", vars[i], if signs[i] { ">" } else { "<" }));
        let spec = spec(&text, &vars);
        let h = spec.formula().future_horizon().unwrap() as usize;
        prop_assume!(h <= 2);
        let prefix = &prefix[..prefix.len() / 4 * 4];
        let n = prefix.len() / 4;
        let len = (h + 1).saturating_sub(n);
        let (lo, hi) = interval(&spec, prefix, 4);
        let (blo, bhi) = brute(&spec, prefix, 4, &letters(&[-BIG, BIG], 4), len);
        // an unbounded side is reached by the extreme letters; a finite one exactly
        let agrees = |bound: f64, reached: f64, up: bool| {
            if bound.is_infinite() && (bound > 0.0) == up { reached.abs() >= BIG } else { bound == reached }
        };
        prop_assert!(agrees(lo, blo, false) && agrees(hi, bhi, true),
            "{text}: interval [{lo}, {hi}], brute force [{blo}, {bhi}]");
    }
}

#[test]
fn a_deadline_is_open_until_it_passes() {
    // deliver within 3 steps of pick-up: q must follow p within [0, 3]
    let spec = spec("G (p > 0.5 -> F[0,3] q > 0.5)", &["p", "q"]);
    let mut monitor = Monitor::new(spec.clone());
    monitor.push(&[0.0, 0.0]).unwrap();
    let (mut l, mut u) = ([0.0], [0.0]);
    // picking up: the clipped prefix value says violated, the interval says still open
    let mut point = [0.0];
    monitor.peek(&[1.0, 0.0], &mut point).unwrap();
    monitor.peek_bounds(&[1.0, 0.0], &mut l, &mut u).unwrap();
    assert!(point[0] < 0.0);
    assert_eq!((l[0], u[0]), (f64::NEG_INFINITY, f64::INFINITY));
    monitor.push(&[1.0, 0.0]).unwrap();
    for _ in 0..3 {
        monitor.push(&[0.0, 0.0]).unwrap();
    }
    // four samples after the pick-up without a delivery: violated whatever happens next
    let (lo, hi) = monitor.bounds().unwrap();
    assert_eq!((lo, hi), (f64::NEG_INFINITY, -0.5));
    // a safety spec's upper bound is the clipped prefix value
    let safety = spec_safety();
    let mut m = Monitor::new(safety.clone());
    for s in [[0.0], [0.2], [0.4]] {
        let v = m.push(&s).unwrap();
        let (lo, hi) = m.bounds().unwrap();
        assert_eq!((lo, hi), (f64::NEG_INFINITY, v));
    }
}

fn spec_safety() -> Arc<Spec> {
    spec("G x < 0.5", &["x"])
}


proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// One side computed alone (what the shield asks) is that side of the pair.
    #[test]
    fn one_side_alone_is_that_side_of_the_interval(
        template in formula(3), atoms in prop::collection::vec(0usize..4, 12),
        prefix in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 2..8),
        cands in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 6),
    ) {
        const CMP: [&str; 4] = ["x > 0.5", "x < -0.5", "y > 0", "y <= 0.5"];
        let text = fill(&template, |i| CMP[atoms[i % atoms.len()]].to_string());
        let spec = spec(&text, &["x", "y"]);
        let mut monitor = Monitor::new(spec);
        for s in prefix[..prefix.len() / 2 * 2].chunks(2) {
            monitor.push(s).unwrap();
        }
        let (mut l, mut u) = ([0.0; 3], [0.0; 3]);
        monitor.peek_bounds(&cands, &mut l, &mut u).unwrap();
        let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
        monitor.peek_sequences_bound(&cands, 1, false, &mut lo).unwrap();
        monitor.peek_sequences_bound(&cands, 1, true, &mut hi).unwrap();
        prop_assert_eq!((l, u), (lo, hi), "{}", text);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Safety specs take the point peek for their upper bound: it must be the full interval's upper side.
    #[test]
    fn safety_specs_upper_bound_is_the_prefix_value(
        which in 0usize..4,
        trace in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 2..16),
        cands in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 6),
    ) {
        let text = ["G (x < 0.5 and y > -0.5)", "G (x > 0.5 -> G (x < 0.5 -> G x < 0.5))",
                    "G (x > 0 or y > 0)", "G (H[0,2] x > -0.5 or y < 0)"][which];
        let spec = spec(text, &["x", "y"]);
        let mut monitor = Monitor::new(spec);
        for s in trace[..trace.len() / 2 * 2].chunks(2) {
            monitor.push(s).unwrap();
        }
        let (mut l, mut u) = ([0.0; 3], [0.0; 3]);
        monitor.peek_bounds(&cands, &mut l, &mut u).unwrap();
        let (mut hi, mut point) = ([0.0; 3], [0.0; 3]);
        monitor.peek_sequences_bound(&cands, 1, true, &mut hi).unwrap();
        monitor.peek(&cands, &mut point).unwrap();
        prop_assert_eq!(hi, u, "{}", text);
        if which < 3 {
            prop_assert_eq!(point, u, "{}: a pure safety spec's upper bound is its prefix value", text);
        }
    }
}
