//! Restoring a monitor from a snapshot validates all of it (issue 19, item
//! 6): NaN anywhere is refused, and the counts, flags and folds must be
//! what the pushes leave, so a damaged snapshot either is refused or
//! continues exactly as the monitor it was taken from.

use std::sync::Arc;

use safedec_core::geometry::Regions;
use safedec_core::stl::{Monitor, Spec};

const SPECS: [&str; 8] = [
    "G (x > 0 -> F[0,20] y > 0)",
    "G (x > 0)",
    "F[2,9] (x > 1)",
    "(x > -3) U[3,40] (y > 2)",
    "G (y > 0 or H x > 0)",
    "G (x > 0 -> F y > 0)",
    "O[0,5] x > 0 and X y > 0",
    "(x > -100) U[60,70] (X y > 100)",
];

fn spec(text: &str) -> Arc<Spec> {
    let vars: Vec<String> = ["x", "y"].iter().map(|s| s.to_string()).collect();
    Arc::new(Spec::parse(text, &vars, Regions::new()).unwrap())
}

/// Non-integer samples, so that no robustness value is a whole number and
/// the snapshot's whole numbers are its counts and flags.
fn sample(k: usize) -> [f64; 2] {
    let t = k as f64;
    [(t * 0.37).sin() * 2.1 + 0.05, (t * 0.23).cos() * 2.3 + 0.015]
}

fn continuation(mut m: Monitor, from: usize) -> Vec<u64> {
    (from..from + 90).map(|k| m.push(&sample(k)).unwrap().to_bits()).collect()
}

#[test]
fn nan_anywhere_in_a_snapshot_is_refused() {
    for text in SPECS {
        for pushes in [0, 1, 30, 200] {
            let mut m = Monitor::new(spec(text));
            for k in 0..pushes {
                m.push(&sample(k)).unwrap();
            }
            let snapshot = m.snapshot();
            let again = Monitor::restore(spec(text), &snapshot).unwrap();
            assert_eq!(continuation(again, pushes), continuation(m.clone(), pushes), "{text} after {pushes}");
            for i in 0..snapshot.len() {
                let mut bad = snapshot.clone();
                bad[i] = f64::NAN;
                assert!(Monitor::restore(spec(text), &bad).is_err(), "{text} after {pushes}: NaN at {i} of {} accepted", snapshot.len());
            }
        }
    }
}

#[test]
fn a_count_or_flag_off_by_one_is_refused_or_changes_nothing() {
    for text in SPECS {
        for pushes in [0, 1, 30, 200] {
            let mut m = Monitor::new(spec(text));
            for k in 0..pushes {
                m.push(&sample(k)).unwrap();
            }
            let snapshot = m.snapshot();
            let want = continuation(m.clone(), pushes);
            for i in 0..snapshot.len() {
                if !(snapshot[i].is_finite() && snapshot[i].fract() == 0.0) {
                    continue;
                }
                for delta in [-1.0, 1.0, 0.5] {
                    let mut bad = snapshot.clone();
                    bad[i] += delta;
                    if let Ok(restored) = Monitor::restore(spec(text), &bad) {
                        assert_eq!(continuation(restored, pushes), want, "{text} after {pushes}: position {i} {delta:+} accepted and changed the values");
                    }
                }
            }
        }
    }
}
