//! Robust satisfaction intervals against brute force over continuations:
//! every continuation's offline robustness (the rtamt-equal semantics) lies
//! in `[lower, upper]` for random formulas; the interval is the exact range
//! when every variable feeds one atom occurrence (the independence the
//! interval assumes); known prefixes give `lower = upper = value`.

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::geometry::{Regions, Shape};
use safedec_core::stl::{Monitor, Spec};
use safedec_core::Error;

const BIG: f64 = 1e6;

/// A random formula of bounded future horizon as text, its atoms numbered
/// by `atom(i)` in order of appearance.
fn formula(depth: u32) -> BoxedStrategy<String> {
    let leaf = Just("@".to_string()).boxed();
    leaf.prop_recursive(depth, 12, 2, |inner| {
        let w = (0u64..=2, 0u64..=1).prop_map(|(a, d)| (a, a + d));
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

/// `spec` over `regions` with declared `ranges` (name, lo, hi).
fn ranged(text: &str, variables: &[&str], regions: Regions, ranges: &[(&str, f64, f64)]) -> Arc<Spec> {
    let variables: Vec<String> = variables.iter().map(|v| v.to_string()).collect();
    let ranges: Vec<(String, f64, f64)> = ranges.iter().map(|(n, l, h)| (n.to_string(), *l, *h)).collect();
    Arc::new(Spec::parse(text, &variables, regions).unwrap().with_ranges(&ranges).unwrap())
}

/// A box, a circle and a triangle around the unit square.
fn shapes() -> Regions {
    let mut r = Regions::new();
    r.insert("B", Shape::Box { min: [0.2, -0.3], max: [0.9, 0.4] }).unwrap();
    r.insert("C", Shape::Circle { center: [-0.4, 0.5], radius: 0.35 }).unwrap();
    r.insert("P", Shape::Polygon { vertices: vec![[-0.8, -0.9], [0.3, -0.7], [-0.2, 0.1]] }).unwrap();
    r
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
        prop_assume!(spec.formula().future_horizon().unwrap() <= 3);
        let (prefix, len) = whole_samples(&spec, &prefix, 2);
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
        prop_assume!(spec.formula().future_horizon().unwrap() <= 2);
        let (prefix, len) = whole_samples(&spec, &prefix, 4);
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

/// After the whole (x, y) samples of `prefix`, each side of the interval of the three candidates
/// `cands`, computed alone (`peek_sequences_bound`), equals that side of the pair (`peek_bounds`).
fn sides_alone_match(spec: Arc<Spec>, prefix: &[f64], cands: &[f64], text: &str) -> Result<(), TestCaseError> {
    let mut monitor = Monitor::new(spec);
    for s in prefix[..prefix.len() / 2 * 2].chunks(2) {
        monitor.push(s).unwrap();
    }
    let (mut l, mut u) = ([0.0; 3], [0.0; 3]);
    monitor.peek_bounds(cands, &mut l, &mut u).unwrap();
    let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
    monitor.peek_sequences_bound(cands, 1, false, &mut lo).unwrap();
    monitor.peek_sequences_bound(cands, 1, true, &mut hi).unwrap();
    prop_assert_eq!((l, u), (lo, hi), "{}", text);
    Ok(())
}

/// `prefix` cut to whole samples of `dim` values, and how many samples of the spec's horizon are still
/// open after it (0: the prefix decides the value).
fn whole_samples<'a>(spec: &Spec, prefix: &'a [f64], dim: usize) -> (&'a [f64], usize) {
    let h = spec.formula().future_horizon().unwrap() as usize;
    let prefix = &prefix[..prefix.len() / dim * dim];
    (prefix, (h + 1).saturating_sub(prefix.len() / dim))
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
        sides_alone_match(spec, &prefix, &cands, &text)?;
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


// ------------------------------------------------------------ declared ranges

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// With declared ranges, every continuation whose samples stay in the
    /// ranges lies in the interval: arithmetic atoms, regions and reused
    /// variables, the prefix partly outside the ranges (known samples are
    /// used as they are).
    #[test]
    fn every_continuation_within_the_ranges_lies_in_the_interval(
        template in formula(3), atoms in prop::collection::vec(0usize..10, 12),
        xr in (-4i32..=0, 0i32..=4), yr in (-4i32..=0, 0i32..=4),
        prefix in prop::collection::vec(prop::sample::select(vec![-1.5, -0.5, 0.0, 0.5, 1.5]), 2..8),
    ) {
        const ATOMS: [&str; 10] = ["x > 0.5", "x - y < 0.3", "abs(x) > 0.8", "2 * x + y > 1", "x * y < 0.2",
                                   "y / 2 > 0.1", "in(B)", "dist(C) < 0.4", "not in(P)", "x < -0.5"];
        let text = fill(&template, |i| ATOMS[atoms[i % atoms.len()]].to_string());
        let (xr, yr) = ((xr.0 as f64 / 4.0, xr.1 as f64 / 4.0), (yr.0 as f64 / 4.0, yr.1 as f64 / 4.0));
        let spec = ranged(&text, &["x", "y"], shapes(), &[("x", xr.0, xr.1), ("y", yr.0, yr.1)]);
        prop_assume!(spec.formula().future_horizon().unwrap() <= 3);
        let (prefix, len) = whole_samples(&spec, &prefix, 2);
        let (lo, hi) = interval(&spec, prefix, 2);
        let inside = |(a, b): (f64, f64)| vec![a, 0.5 * (a + b), b];
        let alphabet: Vec<Vec<f64>> = inside(xr).into_iter().flat_map(|x| inside(yr).into_iter().map(move |y| vec![x, y])).collect();
        let (blo, bhi) = brute(&spec, prefix, 2, &alphabet, len);
        prop_assert!(lo <= blo && bhi <= hi, "{text} with x in {xr:?}, y in {yr:?}: interval [{lo}, {hi}] misses brute force [{blo}, {bhi}]");
        // the ranges only tighten the unbounded interval
        let free = Arc::new(Spec::parse(&text, &["x".to_string(), "y".to_string()], shapes()).unwrap());
        let (flo, fhi) = interval(&free, prefix, 2);
        prop_assert!(flo <= lo && hi <= fhi, "{text}: ranged [{lo}, {hi}] is not inside unbounded [{flo}, {fhi}]");
    }

    /// Each variable feeding one comparison: the interval over the declared
    /// box is the exact range, reached by continuations at the ranges' ends.
    #[test]
    fn with_ranges_the_interval_is_the_range_when_atoms_are_independent(
        template in formula(3), signs in prop::collection::vec(any::<bool>(), 4),
        thresholds in prop::collection::vec(-4i32..=4, 4), widths in prop::collection::vec((-4i32..=0, 0i32..=4), 4),
        prefix in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 4..12),
    ) {
        prop_assume!(template.matches('@').count() <= 4);
        let vars = ["a", "b", "c", "d"];
        let text = fill(&template, |i| format!("{} {} {}", vars[i], if signs[i] { ">" } else { "<" }, thresholds[i] as f64 / 4.0));
        let ranges: Vec<(&str, f64, f64)> = vars.iter().zip(&widths).map(|(v, (l, h))| (*v, *l as f64 / 4.0, *h as f64 / 4.0)).collect();
        let spec = ranged(&text, &vars, Regions::new(), &ranges);
        prop_assume!(spec.formula().future_horizon().unwrap() <= 2);
        let (prefix, len) = whole_samples(&spec, &prefix, 4);
        let (lo, hi) = interval(&spec, prefix, 4);
        let mut alphabet = vec![vec![]];
        for (_, l, h) in &ranges {
            alphabet = alphabet.into_iter().flat_map(|p: Vec<f64>| [*l, *h].map(|v| [p.clone(), vec![v]].concat())).collect();
        }
        let (blo, bhi) = brute(&spec, prefix, 4, &alphabet, len);
        prop_assert_eq!((lo, hi), (blo, bhi), "{} over {:?}", text, ranges);
    }

    /// One side computed alone is that side of the pair, with ranges too
    /// (the shield's upper bound may take the capped point peek).
    #[test]
    fn with_ranges_one_side_alone_is_that_side_of_the_interval(
        template in formula(3), atoms in prop::collection::vec(0usize..6, 12), safety in 0usize..5,
        prefix in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 2..8),
        cands in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 6),
    ) {
        const ATOMS: [&str; 6] = ["x > 0.5", "x < -0.5", "y > 0", "y <= 0.5", "in(B)", "not in(C)"];
        let body = fill(&template, |i| ATOMS[atoms[i % atoms.len()]].to_string());
        let text = match safety {
            0 => body.clone(),
            1 => format!("G ({})", ATOMS[atoms[0]]),
            2 => format!("G ({} and {}) or G ({})", ATOMS[atoms[0]], ATOMS[atoms[1]], ATOMS[atoms[2]]),
            3 => format!("G ({} -> G ({} -> G {}))", ATOMS[atoms[0]], ATOMS[atoms[1]], ATOMS[atoms[1]]),
            _ => format!("G[0,2] ({})", ATOMS[atoms[0]]),
        };
        let spec = ranged(&text, &["x", "y"], shapes(), &[("x", -1.0, 1.0), ("y", -0.5, 2.0)]);
        sides_alone_match(spec, &prefix, &cands, &text)?;
    }
}

#[test]
fn a_deadline_that_the_ranges_cannot_meet_is_violated_at_once() {
    // x never exceeds 2.4, so `x > 3` within 5 steps cannot happen
    let mut monitor = Monitor::new(ranged("F[0,5] x > 3", &["x"], Regions::new(), &[("x", -2.4, 2.4)]));
    let (mut l, mut u) = ([0.0], [0.0]);
    monitor.peek_bounds(&[0.0], &mut l, &mut u).unwrap();
    assert_eq!((l[0], u[0]), (-3.0, 2.4 - 3.0));
    let mut upper = [0.0];
    monitor.peek_sequences_bound(&[0.0], 1, true, &mut upper).unwrap();
    assert!(upper[0] < 0.0, "violated whatever happens next");
    // without ranges it stays open
    let mut free = Monitor::new(spec("F[0,5] x > 3", &["x"]));
    free.peek_bounds(&[0.0], &mut l, &mut u).unwrap();
    assert_eq!((l[0], u[0]), (-3.0, f64::INFINITY));
    // a safety spec's upper bound is capped by the best the ranges allow
    let mut monitor = Monitor::new(ranged("G x < 3", &["x"], Regions::new(), &[("x", 1.0, 2.4)]));
    monitor.push(&[-4.0]).unwrap();
    monitor.peek_bounds(&[-2.0], &mut l, &mut u).unwrap();
    assert_eq!((l[0], u[0]), (3.0 - 2.4, 2.0));
    monitor.peek_sequences_bound(&[-2.0], 1, true, &mut upper).unwrap();
    assert_eq!(upper[0], 2.0);
    // `lower > 0`: satisfied whatever happens next, which no unbounded `G` can be
    assert!(l[0] > 0.0);
}

#[test]
fn a_window_opening_after_the_known_samples_is_bounded_by_the_unknown_ones() {
    // at time 0 with one sample, G[3,4] reads only unknown samples
    let mut monitor = Monitor::new(ranged("G[3,4] x > 0", &["x"], Regions::new(), &[("x", 1.0, 2.0)]));
    monitor.push(&[-5.0]).unwrap();
    assert_eq!(monitor.bounds().unwrap(), (1.0, 2.0));
    let mut monitor = Monitor::new(ranged("(x > -10) U[3,4] x > 0", &["x"], Regions::new(), &[("x", 1.0, 2.0)]));
    monitor.push(&[-5.0]).unwrap();
    assert_eq!(monitor.bounds().unwrap(), (1.0, 2.0));
    let mut monitor = Monitor::new(spec("G[3,4] x > 0", &["x"]));
    monitor.push(&[-5.0]).unwrap();
    assert_eq!(monitor.bounds().unwrap(), (f64::NEG_INFINITY, f64::INFINITY));
}

#[test]
fn region_distance_bounds_hold_over_the_box() {
    let regions = shapes();
    let boxes = [((-1.0, 1.0), (-1.0, 1.0)), ((0.3, 0.5), (0.0, 0.1)), ((2.0, 3.0), (-2.0, -1.5)), ((-0.5, -0.3), (0.4, 0.6))];
    for region in regions.regions() {
        for &(x, y) in &boxes {
            let (lo, hi) = region.signed_distance_range(x, y);
            let (mut smin, mut smax) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..=60 {
                for j in 0..=60 {
                    let (px, py) = (x.0 + (x.1 - x.0) * i as f64 / 60.0, y.0 + (y.1 - y.0) * j as f64 / 60.0);
                    let d = region.signed_distance(px, py);
                    (smin, smax) = (smin.min(d), smax.max(d));
                }
            }
            assert!(lo <= smin && smax <= hi, "{:?} over {x:?} x {y:?}: [{lo}, {hi}] misses [{smin}, {smax}]", region.shape());
            // the corner minimum is exact (up to the slack)
            assert!(smin - lo < 1e-6, "{:?}: lower bound {lo} far below {smin}", region.shape());
            if !matches!(region.shape(), Shape::Polygon { .. }) {
                assert!(hi - smax < 0.02, "{:?}: upper bound {hi} far above {smax}", region.shape());
            }
        }
        // an unbounded box: only the region's depth bounds the distance
        let (lo, hi) = region.signed_distance_range((f64::NEG_INFINITY, f64::INFINITY), (0.0, f64::INFINITY));
        assert_eq!(lo, f64::NEG_INFINITY);
        assert!(hi.is_finite() && hi > 0.0);
    }
}

#[test]
fn bad_ranges_are_refused_with_what_to_fix() {
    let base = Spec::parse("G x > 0", &["x".to_string(), "speed".to_string()], Regions::new()).unwrap();
    let err = |r: &[(&str, f64, f64)]| {
        let r: Vec<(String, f64, f64)> = r.iter().map(|(n, l, h)| (n.to_string(), *l, *h)).collect();
        base.with_ranges(&r).unwrap_err()
    };
    match err(&[("sped", 0.0, 1.0)]) {
        Error::InvalidArgument(m) => assert!(m.contains("`sped`") && m.contains("did you mean `speed`?"), "{m}"),
        e => panic!("{e:?}"),
    }
    match err(&[("x", f64::NAN, 1.0)]) {
        Error::NonFinite(m) => assert!(m.contains("NaN"), "{m}"),
        e => panic!("{e:?}"),
    }
    match err(&[("x", 2.0, 1.0)]) {
        Error::InvalidArgument(m) => assert!(m.contains("lo <= hi"), "{m}"),
        e => panic!("{e:?}"),
    }
    match err(&[("x", f64::INFINITY, f64::INFINITY)]) {
        Error::InvalidArgument(m) => assert!(m.contains("no value"), "{m}"),
        e => panic!("{e:?}"),
    }
    match err(&[("x", 0.0, 1.0), ("x", 0.0, 2.0)]) {
        Error::InvalidArgument(m) => assert!(m.contains("twice"), "{m}"),
        e => panic!("{e:?}"),
    }
    // declared ranges round-trip; (-inf, inf) declares nothing
    let r = base.with_ranges(&[("speed".into(), 0.0, f64::INFINITY), ("x".into(), f64::NEG_INFINITY, f64::INFINITY)]).unwrap();
    assert_eq!(r.declared_ranges(), vec![("speed".to_string(), 0.0, f64::INFINITY)]);
    assert_eq!(r.with_ranges(&r.declared_ranges()).unwrap(), r);
    assert_eq!(base.with_ranges(&[("x".into(), f64::NEG_INFINITY, f64::INFINITY)]).unwrap(), base);
    assert_ne!(r, base);
}

#[test]
fn an_observed_state_outside_its_range_is_reported_once_an_episode() {
    let spec = ranged("G x < 3", &["x", "v"], Regions::new(), &[("x", -2.4, 2.4)]);
    let mut monitor = Monitor::new(spec.clone());
    monitor.push(&[0.0, 100.0]).unwrap();
    assert_eq!(monitor.take_range_warning(), None, "an undeclared variable has no range");
    monitor.push(&[2.5, 0.0]).unwrap();
    let w = monitor.take_range_warning().unwrap();
    assert!(w.contains("`x` = 2.5") && w.contains("[-2.4, 2.4]"), "{w}");
    assert_eq!(monitor.take_range_warning(), None);
    monitor.push(&[3.5, 0.0]).unwrap();
    assert_eq!(monitor.take_range_warning(), None, "once an episode");
    // the state is used as observed
    assert_eq!(monitor.robustness().unwrap(), -0.5);
    monitor.reset();
    monitor.push(&[-3.0, 0.0]).unwrap();
    assert!(monitor.take_range_warning().is_some());
    // a restored monitor keeps the spec's ranges
    let snap = monitor.snapshot();
    let mut restored = Monitor::restore(spec, &snap).unwrap();
    let (mut l, mut u) = ([0.0], [0.0]);
    // the known samples give 6 and 5.9; an unknown one is at most 3 - (-2.4)
    restored.peek_bounds(&[-2.9, 0.0], &mut l, &mut u).unwrap();
    assert_eq!(u[0], 3.0 - (-2.4));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Peeking a sequence of candidate states gives the interval of pushing them.
    #[test]
    fn a_peeked_sequence_has_the_interval_of_its_pushes(
        template in formula(3), atoms in prop::collection::vec(0usize..6, 12), ranged_spec in any::<bool>(),
        prefix in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 0..8),
        seqs in prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 1.0]), 12),
    ) {
        const ATOMS: [&str; 6] = ["x > 0.5", "x < -0.5", "y > 0", "y <= 0.5", "in(B)", "not in(C)"];
        let text = fill(&template, |i| ATOMS[atoms[i % atoms.len()]].to_string());
        let ranges: &[(&str, f64, f64)] = if ranged_spec { &[("x", -1.0, 1.0), ("y", -0.5, 2.0)] } else { &[] };
        let spec = ranged(&text, &["x", "y"], shapes(), ranges);
        let mut monitor = Monitor::new(spec);
        for s in prefix[..prefix.len() / 2 * 2].chunks(2) {
            monitor.push(s).unwrap();
        }
        // three sequences of two states
        let (mut l, mut u) = ([0.0; 3], [0.0; 3]);
        monitor.peek_sequences_bounds(&seqs, 2, &mut l, &mut u).unwrap();
        let mut upper = [0.0; 3];
        monitor.peek_sequences_bound(&seqs, 2, true, &mut upper).unwrap();
        prop_assert_eq!(upper, u, "{}", text);
        for a in 0..3 {
            let mut pushed = monitor.clone();
            pushed.push(&seqs[a * 4..a * 4 + 2]).unwrap();
            pushed.push(&seqs[a * 4 + 2..a * 4 + 4]).unwrap();
            prop_assert_eq!(pushed.bounds().unwrap(), (l[a], u[a]), "{}: sequence {}", text, a);
        }
    }
}
