//! Offline robustness and the online monitor against the naive evaluator.

mod common;

use std::sync::Arc;

use common::{formula, naive, naive_trace, trace, variables};
use proptest::prelude::*;
use safedec_core::geometry::Regions;
use safedec_core::stl::{printer::print, Formula, Interval, Monitor, Spec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
        prop_assert_eq!(spec.formula(), &f.canonical());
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
        // A snapshot (taken after a peek, which leaves candidate tails
        // behind) restores a monitor that continues bit for bit.
        monitor.peek(last, &mut [0.0]).unwrap();
        let mut restored = Monitor::restore(spec.clone(), &monitor.snapshot()).unwrap();
        prop_assert_eq!(restored.len(), monitor.len());
        let mut original = monitor.clone();
        for s in w.chunks(3) {
            let mut a = [0.0; 1];
            let mut b = [0.0; 1];
            restored.peek(s, &mut a).unwrap();
            original.peek(s, &mut b).unwrap();
            prop_assert_eq!(a[0].to_bits(), b[0].to_bits());
            prop_assert_eq!(restored.push(s).unwrap().to_bits(), original.push(s).unwrap().to_bits());
        }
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

/// A seeded trace of `n` samples of (x, y, z) on a coarse grid (ties are frequent).
fn long_trace(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    (0..n * 3).map(|_| rng.random_range(-16i32..16) as f64 / 4.0).collect()
}

/// Runs the monitor over `w`, checking each push against the offline value of
/// the prefix at checkpoints (and every push against `robustness()`), peeks at
/// the checkpoints, and the whole offline signal against the naive one.
fn check_long(spec: &Arc<Spec>, w: &[f64], checkpoints: usize) -> Result<(), String> {
    let n = w.len() / 3;
    let text = spec.to_text();
    let offline = spec.robustness_trace(w).map_err(|e| e.to_string())?;
    let want = naive_trace(spec.formula(), w);
    for t in 0..n {
        if !same(offline[t], want[t]) {
            return Err(format!("offline t={t}: got {} want {} for `{text}` (n={n})", offline[t], want[t]));
        }
    }
    let mut monitor = Monitor::new(spec.clone());
    let stride = (n / checkpoints.max(1)).max(1);
    let candidates = [0.5, -1.0, 2.0, -3.25, 0.0, 1.5];
    for k in 0..n {
        let at_checkpoint = k % stride == 0 || k + 3 >= n;
        if at_checkpoint {
            let mut out = [0.0; 2];
            monitor.peek(&candidates, &mut out).map_err(|e| e.to_string())?;
            for (a, &got) in out.iter().enumerate() {
                let mut extended = w[..k * 3].to_vec();
                extended.extend_from_slice(&candidates[a * 3..a * 3 + 3]);
                let want = spec.robustness(&extended).unwrap();
                if !same(got, want) {
                    return Err(format!("peek k={k} cand {a}: got {got} want {want} for `{text}`"));
                }
            }
        }
        let value = monitor.push(&w[k * 3..k * 3 + 3]).map_err(|e| e.to_string())?;
        if monitor.robustness().unwrap() != value {
            return Err("robustness() differs from push".into());
        }
        if at_checkpoint {
            let want = spec.robustness(&w[..(k + 1) * 3]).unwrap();
            if !same(value, want) {
                return Err(format!("push k={k}: got {value} want {want} for `{text}`"));
            }
        }
    }
    if !same(monitor.robustness().unwrap(), want[0]) {
        return Err(format!("final: monitor {} naive {} for `{text}`", monitor.robustness().unwrap(), want[0]));
    }
    Ok(())
}

#[test]
fn top_level_until_over_future_operands_on_long_traces() {
    // Issue 14: these panicked (index out of bounds in graph.rs) near the
    // 66th sample, once the window reached past the trimming batch.
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for text in [
        "(X x > 0) U (y > 0)",
        "(x > 0) U (X y > 0)",
        "(x > 0) W (X y > 0)",
        "(x > 0) U[60,70] (X y > 0)",
        "(x > 0) U[20,30] (X y > 0)",
        "(F[0,5] x > 0) U (X X y > 0)",
        "(x > -3) U (G[0,80] y > -4)",
        "(X x > -3) W[10,200] (y > 3)",
    ] {
        let spec = Arc::new(parse(text));
        assert!(Monitor::new(spec.clone()).is_incremental(), "{text}");
        let w = long_trace(300, &mut rng);
        check_long(&spec, &w, 30).unwrap();
    }
}

/// Every operator, unary ones with a bounded interval wider than the trimming
/// batch, an unbounded one, and a delayed one.
fn operators(p: &Formula, q: &Formula) -> Vec<Formula> {
    use Formula::*;
    let (p, q) = (Arc::new(p.clone()), Arc::new(q.clone()));
    let mut out = vec![Not(p.clone()), And(p.clone(), q.clone()), Or(p.clone(), q.clone()), Implies(p.clone(), q.clone()), Iff(p.clone(), q.clone()), Next(p.clone()), Prev(p.clone())];
    for i in [Interval { lo: 0, hi: Some(70) }, Interval::UNBOUNDED, Interval { lo: 3, hi: None }, Interval { lo: 60, hi: Some(75) }] {
        out.extend([
            Always(i, p.clone()),
            Eventually(i, p.clone()),
            Historically(i, p.clone()),
            Once(i, p.clone()),
            Until(i, p.clone(), q.clone()),
            Unless(i, p.clone(), q.clone()),
            Since(i, p.clone(), q.clone()),
        ]);
    }
    out
}

#[test]
fn every_operator_pair_on_long_traces() {
    // Each operator over each operator (on either side of binary ones), on
    // traces of 200 to 2,000 samples: monitor == offline == naive.
    let atom = |text: &str| parse(text).formula().clone();
    let (a, b, c) = (atom("x > 0"), atom("y > -1"), atom("z < 1"));
    let mut rng = ChaCha8Rng::seed_from_u64(140);
    let inner = operators(&a, &b);
    let mut count = 0;
    for (k, f) in inner.iter().enumerate() {
        for outer in operators(f, &c).into_iter().chain(operators(&c, f).into_iter().filter(|g| g.children().len() == 2)) {
            // Mostly 200-600 samples; every 25th pair gets 2,000.
            let n = if (count + k) % 25 == 0 { 2_000 } else { rng.random_range(200..600) };
            let spec = Arc::new(spec_of(&outer));
            let w = long_trace(n, &mut rng);
            check_long(&spec, &w, 6).unwrap();
            count += 1;
        }
    }
    assert!(count > 1_000, "{count} pairs");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_formulas_on_long_traces(f in formula(3), n in 200usize..2_000, seed in 0u64..1_000_000) {
        let spec = Arc::new(spec_of(&f));
        let w = long_trace(n, &mut ChaCha8Rng::seed_from_u64(seed));
        if let Err(e) = check_long(&spec, &w, 8) {
            prop_assert!(false, "{}", e);
        }
    }
}

#[test]
fn incremental_monitors_store_a_bounded_number_of_values() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for text in ["G (x > 0)", "(X x > 0) U (y > 0)", "(x > 0) U[60,70] (X y > 0)", "G (x > 0 -> F[0,20] y > 0)", "G (y > 0 or H x > 0)"] {
        let mut monitor = Monitor::new(Arc::new(parse(text)));
        assert!(monitor.is_incremental(), "{text}");
        let w = long_trace(20_000, &mut rng);
        let mut stored = Vec::new();
        for (k, s) in w.chunks(3).enumerate() {
            monitor.push(s).unwrap();
            if k == 1_000 || k == 19_999 {
                stored.push(monitor.stored_values());
            }
        }
        assert!(stored[1] <= stored[0] + 200, "{text}: {stored:?}");
        monitor.reset();
        assert_eq!(monitor.stored_values(), 0);
    }
}
