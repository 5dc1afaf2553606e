//! The paper's named specs over regions: the monitor against offline
//! evaluation on random walks, and which specs the monitor runs in O(1).

mod common;

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::geometry::Regions;
use safedec_core::stl::{Monitor, NamedSpec, Spec};

fn named(name: &str, roles: &[(&str, &[&str])]) -> Spec {
    let roles: Vec<(String, Vec<String>)> =
        roles.iter().map(|(k, v)| (k.to_string(), v.iter().map(|s| s.to_string()).collect())).collect();
    let text = NamedSpec::from_roles(name, &common::four_regions(), &roles).unwrap().text();
    Spec::parse(&text, &common::pose_variables(), common::four_regions()).unwrap()
}

fn paper_specs() -> Vec<Spec> {
    vec![
        named("avoid", &[("unsafe", &["R1", "R2"])]),
        named("ordered", &[("first", &["R1"]), ("avoid", &["R2"])]),
        named("no_return", &[("region", &["R0"])]),
        named("geofence", &[("allowed", &["R0", "R3"])]),
        Spec::parse("G (in(R0) -> F[0,5] not in(R0))", &common::pose_variables(), common::four_regions()).unwrap(),
        Spec::parse("G (in(R1) -> O[0,3] in(R0)) and H (x < 10)", &common::pose_variables(), common::four_regions()).unwrap(),
        Spec::parse("(dist(R1) < 4) U[0,30] in(R1)", &common::pose_variables(), common::four_regions()).unwrap(),
    ]
}

/// Random walks of a few metres, with steps like the reference robot's.
fn walk() -> impl Strategy<Value = Vec<f64>> {
    (1usize..40).prop_flat_map(|n| {
        proptest::collection::vec((0usize..4, -0.3f64..0.3), n).prop_map(|steps| {
            let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
            let mut out = Vec::new();
            for (a, noise) in steps {
                match a {
                    0 => { x += 0.25 * th.cos(); y += 0.25 * th.sin(); }
                    1 => { x -= 0.25 * th.cos(); y -= 0.25 * th.sin(); }
                    2 => th += std::f64::consts::FRAC_PI_6 + noise,
                    _ => th -= std::f64::consts::FRAC_PI_6 + noise,
                }
                out.extend([x + noise, y - noise, th]);
            }
            out
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn monitor_matches_offline_for_region_specs(w in walk(), cands in proptest::collection::vec(-3.0f64..3.0, 18)) {
        for spec in paper_specs() {
            let spec = Arc::new(spec);
            let mut monitor = Monitor::new(spec.clone());
            for k in 0..w.len() / 3 {
                let mut out = [0.0; 6];
                monitor.peek(&cands, &mut out).unwrap();
                for a in 0..6 {
                    let mut ext = w[..k * 3].to_vec();
                    ext.extend_from_slice(&cands[a * 3..a * 3 + 3]);
                    prop_assert_eq!(out[a], spec.robustness(&ext).unwrap(), "{} peek k={}", spec.to_text(), k);
                }
                let v = monitor.push(&w[k * 3..k * 3 + 3]).unwrap();
                prop_assert_eq!(v, spec.robustness(&w[..k * 3 + 3]).unwrap(), "{} push k={}", spec.to_text(), k);
            }
        }
    }
}

/// Points scattered over and around the regions.
fn points(max: usize) -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec((-4.0f64..4.0, -4.0f64..4.0, -3.0f64..3.0), 1..max)
        .prop_map(|ps| ps.into_iter().flat_map(|(x, y, th)| [x, y, th]).collect())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// State formulas are evaluated a batch of samples at a time; every
    /// sample must get exactly the scalar formula of its own point.
    #[test]
    fn batched_state_formulas_equal_the_pointwise_geometry(w in points(30)) {
        let spec = Spec::parse(
            "(not in(R1) and in(R3)) or (dist(R2) < 0.5 and not in(R0)) or x * y > 1",
            &common::pose_variables(),
            common::four_regions(),
        )
        .unwrap();
        let r = common::four_regions();
        let sd = |i: usize, x: f64, y: f64| r.region(i).signed_distance(x, y);
        let got = spec.robustness_trace(&w).unwrap();
        for (k, p) in w.chunks(3).enumerate() {
            let (x, y) = (p[0], p[1]);
            let dist2 = (-sd(2, x, y)).max(0.0);
            let want = (-sd(1, x, y)).min(sd(3, x, y)).max((0.5 - dist2).min(-sd(0, x, y))).max(x * y - 1.0);
            prop_assert_eq!(got[k], want, "sample {}", k);
        }
    }

    /// More candidates than one batch holds: each lands in another lane than
    /// in its own offline evaluation, and the values still agree bit for bit.
    #[test]
    fn peeks_of_many_candidates_equal_offline(w in walk(), cands in points(21)) {
        for spec in paper_specs() {
            let spec = Arc::new(spec);
            let mut monitor = Monitor::new(spec.clone());
            for s in w.chunks(3) {
                monitor.push(s).unwrap();
            }
            let mut out = vec![0.0; cands.len() / 3];
            monitor.peek(&cands, &mut out).unwrap();
            for (a, &got) in out.iter().enumerate() {
                let mut ext = w.clone();
                ext.extend_from_slice(&cands[a * 3..a * 3 + 3]);
                prop_assert_eq!(got, spec.robustness(&ext).unwrap(), "{} candidate {}", spec.to_text(), a);
            }
        }
    }
}

#[test]
fn long_traces_stay_exact_after_history_is_trimmed() {
    let n = 700;
    let w: Vec<f64> = (0..n)
        .flat_map(|i| {
            let t = i as f64 * 0.07;
            [2.2 * (0.9 * t).sin(), 2.0 * (0.4 * t).cos(), t]
        })
        .collect();
    let cands: Vec<f64> = vec![0.0, 0.0, 0.0, 2.0, 2.0, 0.0, -2.0, 1.8, 0.0, 9.0, 9.0, 0.0];
    let mut specs = paper_specs();
    specs.push(Spec::parse("G[3,inf) (x < 5) and F[2,inf) H[0,9] (y > -1.5) and G ((x > 0) S[2,inf) (y > 0) -> H[1,40] (x > -3))", &common::pose_variables(), common::four_regions()).unwrap());
    specs.push(Spec::parse("G (X (x > 0) -> Y (y < 1.9))", &common::pose_variables(), common::four_regions()).unwrap());
    for spec in specs {
        let spec = Arc::new(spec);
        let mut monitor = Monitor::new(spec.clone());
        for k in 0..n {
            let v = monitor.push(&w[k * 3..k * 3 + 3]).unwrap();
            if k % 97 == 0 || k == n - 1 {
                assert_eq!(v, spec.robustness(&w[..k * 3 + 3]).unwrap(), "{} at {k}", spec.to_text());
                let mut out = [0.0; 4];
                monitor.peek(&cands, &mut out).unwrap();
                for a in 0..4 {
                    let mut ext = w[..k * 3 + 3].to_vec();
                    ext.extend_from_slice(&cands[a * 3..a * 3 + 3]);
                    assert_eq!(out[a], spec.robustness(&ext).unwrap(), "{} peek at {k}", spec.to_text());
                }
            }
        }
    }
}

#[test]
fn paper_specs_and_bounded_specs_are_incremental() {
    for spec in paper_specs() {
        assert!(Monitor::new(Arc::new(spec.clone())).is_incremental(), "{}", spec.to_text());
    }
    // Nested unbounded futures that no rewrite flattens stay exact but not O(1).
    let spec = Spec::parse("F G (x > 0)", &common::pose_variables(), Regions::new()).unwrap();
    assert!(!Monitor::new(Arc::new(spec)).is_incremental());
}

#[test]
fn named_spec_texts_are_the_papers_formulas() {
    assert_eq!(named("avoid", &[]).to_text(), "G (not in(R0) and not in(R1) and not in(R2) and not in(R3))");
    assert_eq!(named("ordered", &[("first", &["R1"]), ("avoid", &["R2"])]).to_text(), "G not in(R2) or (not in(R2) U in(R1))");
    assert_eq!(named("no_return", &[("region", &["R0"])]).to_text(), "G (in(R0) -> G (not in(R0) -> G not in(R0)))");
    assert_eq!(named("geofence", &[]).to_text(), "G (in(R0) or in(R1) or in(R2) or in(R3))");
}

#[test]
fn named_spec_errors_say_what_is_allowed() {
    let err = NamedSpec::from_roles("avoidd", &common::four_regions(), &[]).unwrap_err().to_string();
    assert!(err.contains("avoid, ordered, no_return, geofence"), "{err}");
    let err = NamedSpec::from_roles("ordered", &common::four_regions(), &[]).unwrap_err().to_string();
    assert!(err.contains("first"), "{err}");
    let err = NamedSpec::from_roles("avoid", &common::four_regions(), &[("hazards".into(), vec![])]).unwrap_err().to_string();
    assert!(err.contains("unsafe"), "{err}");
}
