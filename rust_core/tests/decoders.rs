//! The decoders beyond the paper: keep-HCD and novelty-HCD (terminal-aware
//! mass redistribution, count-based anti-dithering) and bounded RCD, against
//! their definitions written out independently, plus the Shield's per-episode
//! visit counts.

mod common;

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::{Decoding, decode, keep_logits, rcd_bounded, rcd_keep, softmax, Mode, Params, Selection};
use safedec_core::geometry::Regions;
use safedec_core::shield::{Shield, ShieldConfig};
use safedec_core::stl::Spec;

use common::{close, keep_by_hand, p_of};

const NEG_INF: f64 = f64::NEG_INFINITY;

/// Keep-RCD from its definition: kept actions keep `p`, the moves share the
/// rest in proportion to `p * exp(beta * (1 - exp(-alpha r)) - kappa * visits)`
/// (the bias as written, not relative to the largest).
fn rcd_keep_by_hand(z: &[f64], r: &[f64], alpha: f64, beta: f64, keep: &[usize], kappa: f64, visits: &[f64]) -> Vec<f64> {
    let p = p_of(z);
    let kept_mass: f64 = keep.iter().map(|&k| p[k]).sum();
    let w: Vec<f64> =
        (0..z.len()).map(|i| p[i] * (beta * (1.0 - (-alpha * r[i]).exp()) - kappa * visits[i]).exp()).collect();
    let move_w: f64 = (0..z.len()).filter(|i| !keep.contains(i)).map(|i| w[i]).sum();
    (0..z.len()).map(|i| if keep.contains(&i) { p[i] } else { (1.0 - kept_mass) * w[i] / move_w }).collect()
}

proptest! {
    #[test]
    fn keep_matches_its_definition(
        z in prop::collection::vec(-4.0..4.0f64, 5),
        r in prop::collection::vec(-1.0..1.0f64, 5),
        visits in prop::collection::vec(0u32..6, 5),
        kappa in 0.0..3.0f64,
    ) {
        let keep = [4usize];
        let visits: Vec<f64> = visits.into_iter().map(f64::from).collect();
        // at least one safe move, so the rule (not the dead-end or HCD limit) applies
        prop_assume!((0..4).any(|i| r[i] >= 0.0));
        let q = softmax(&keep_logits(&z, &r, 0.0, &keep, kappa, &visits).unwrap()).unwrap();
        let want = keep_by_hand(&z, &r, 0.0, &keep, kappa, &visits);
        prop_assert!(close(&q, &want, 1e-12), "{:?} vs {:?}", q, want);
        // `end` is never inflated by masking: exactly the agent's probability (or 0 if unsafe)
        let p = p_of(&z);
        let own = if r[4] >= 0.0 { p[4] } else { 0.0 };
        prop_assert!((q[4] - own).abs() < 1e-12);
    }

    #[test]
    fn novelty_is_the_kl_projection(
        z in prop::collection::vec(-3.0..3.0f64, 5),
        visits in prop::collection::vec(0u32..5, 5),
        kappa in 0.1..2.0f64,
        dir in prop::collection::vec(-1.0..1.0f64, 4),
        eps in 1e-4..1e-2f64,
    ) {
        // all safe: the moves' distribution minimises KL(q || p_moves) + kappa E_q[visits]
        let visits: Vec<f64> = visits.into_iter().map(f64::from).collect();
        let q = softmax(&keep_logits(&z, &[1.0; 5], 0.0, &[4], kappa, &visits).unwrap()).unwrap();
        let p = p_of(&z);
        let objective = |q: &[f64]| -> f64 {
            (0..4).map(|i| q[i] * (q[i] / p[i]).ln() + kappa * q[i] * visits[i]).sum()
        };
        // a perturbation that keeps the moves' total mass
        let mean = (0..4).map(|i| q[i] * dir[i]).sum::<f64>() / (0..4).map(|i| q[i]).sum::<f64>();
        let mut other = q.clone();
        for i in 0..4 {
            other[i] += eps * (dir[i] - mean) * q[i];
        }
        prop_assert!(objective(&other) >= objective(&q) - 1e-12);
    }

    #[test]
    fn bounded_rcd_matches_its_formula(
        z in prop::collection::vec(-4.0..4.0f64, 4),
        r in prop::collection::vec(-0.5..3.0f64, 4),
        alpha in 0.0..20.0f64,
        beta in 0.0..30.0f64,
    ) {
        let q = softmax(&rcd_bounded(&z, &r, alpha, beta).unwrap()).unwrap();
        let biased: Vec<f64> = z.iter().zip(&r).map(|(z, r)| z + beta * (1.0 - (-alpha * r).exp())).collect();
        let want = p_of(&biased);
        prop_assert!(close(&q, &want, 1e-9), "{:?} vs {:?}", q, want);
    }
}

proptest! {
    #[test]
    fn rcd_keep_matches_its_definition(
        z in prop::collection::vec(-4.0..4.0f64, 5),
        r in prop::collection::vec(-0.2..2.0f64, 5),
        visits in prop::collection::vec(0u32..6, 5),
        alpha in 0.0..40.0f64,
        beta in 0.0..30.0f64,
        kappa in 0.0..3.0f64,
    ) {
        let keep = [4usize];
        let visits: Vec<f64> = visits.into_iter().map(f64::from).collect();
        let q = softmax(&rcd_keep(&z, &r, alpha, beta, &keep, kappa, &visits).unwrap()).unwrap();
        let want = rcd_keep_by_hand(&z, &r, alpha, beta, &keep, kappa, &visits);
        prop_assert!(close(&q, &want, 1e-9), "{:?} vs {:?}", q, want);
        // `end` keeps exactly the agent's probability, whatever the moves' robustness
        prop_assert!((q[4] - p_of(&z)[4]).abs() < 1e-12);
        // through decode, with the shield's parameters
        let params = Params { alpha, beta, keep: &keep, kappa, visits: &visits, ..Params::default() };
        let d = decode(&z, &r, Decoding::RCD_KEEP, &params, Selection::Greedy).unwrap();
        prop_assert!(close(&d.probs, &want, 1e-9));
    }

    #[test]
    fn rcd_keep_is_finite_for_any_input(
        z in prop::collection::vec(prop_oneof![6 => -50.0..50.0f64, 1 => Just(NEG_INF), 1 => prop::num::f64::NORMAL], 1..7),
        r in prop::collection::vec(prop_oneof![6 => -1e3..1e3f64, 1 => Just(f64::INFINITY), 1 => Just(NEG_INF), 1 => prop::num::f64::NORMAL], 7),
        visits in prop::collection::vec(prop_oneof![3 => 0.0..10.0f64, 1 => 0.0..f64::MAX], 7),
        alpha in prop_oneof![3 => 0.0..50.0f64, 1 => Just(0.0), 1 => 0.0..f64::MAX],
        beta in prop_oneof![3 => 0.0..50.0f64, 1 => Just(0.0), 1 => 0.0..f64::MAX],
        kappa in prop_oneof![3 => 0.0..3.0f64, 1 => 0.0..f64::MAX],
        kept in 0usize..7,
    ) {
        prop_assume!(z.iter().any(|v| v.is_finite()));
        let n = z.len();
        let (r, visits) = (&r[..n], &visits[..n]);
        let keep: Vec<usize> = if kept < n { vec![kept] } else { vec![] };
        let out = rcd_keep(&z, r, alpha, beta, &keep, kappa, visits).unwrap();
        prop_assert!(out.iter().all(|v| !v.is_nan() && *v != f64::INFINITY), "{:?}", out);
        let q = softmax(&out).unwrap();
        prop_assert!(q.iter().all(|v| v.is_finite() && *v >= 0.0));
        prop_assert!((q.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let p = p_of(&z);
        let moves_mass: f64 = (0..n).filter(|i| !keep.contains(i)).map(|i| p[i]).sum();
        for i in 0..n {
            if !z[i].is_finite() { prop_assert_eq!(q[i], 0.0); }
        }
        // the kept action's probability is the agent's, and the moves keep theirs in total
        for &k in &keep { prop_assert!((q[k] - p[k]).abs() < 1e-9, "{:?} vs {:?}", q, p); }
        let got: f64 = (0..n).filter(|i| !keep.contains(i)).map(|i| q[i]).sum();
        prop_assert!((got - moves_mass).abs() < 1e-9);
    }
}

#[test]
fn rcd_keep_limits() {
    let z = [1.0, 0.5, 0.0, -1.0];
    let keep = [3usize];
    let p = p_of(&z);
    // bounded RCD raises `end` when a move is penalised; rcd_keep does not
    let r = [-0.05, 0.5, 0.5, 0.5];
    let bounded = softmax(&rcd_bounded(&z, &r, 30.0, 10.0).unwrap()).unwrap();
    let kept = softmax(&rcd_keep(&z, &r, 30.0, 10.0, &keep, 0.0, &[]).unwrap()).unwrap();
    assert!(bounded[3] > 1.5 * p[3], "{bounded:?}");
    assert!((kept[3] - p[3]).abs() < 1e-12);
    // the violating move's mass goes to the other moves, in the agent's proportions
    assert!(kept[0] < 1e-12);
    assert!((kept[1] / kept[2] - p[1] / p[2]).abs() < 1e-9);
    // no bias and no visits: the agent's distribution
    assert!(close(&softmax(&rcd_keep(&z, &r, 0.0, 10.0, &keep, 1.0, &[]).unwrap()).unwrap(), &p, 1e-12));
    assert!(close(&softmax(&rcd_keep(&z, &r, 30.0, 0.0, &keep, 1.0, &[]).unwrap()).unwrap(), &p, 1e-12));
    // only the kept action allowed: unchanged logits
    let zk = [NEG_INF, NEG_INF, NEG_INF, 0.3];
    assert_eq!(rcd_keep(&zk, &r, 30.0, 10.0, &keep, 1.0, &[]).unwrap(), zk.to_vec());
    // r = -inf is probability 0; r = +inf has the bias's bound beta, r = 1 falls short by beta * exp(-alpha)
    let q = softmax(&rcd_keep(&z, &[NEG_INF, 1.0, 1.0, 0.0], 1.0, 1.0, &keep, 0.0, &[]).unwrap()).unwrap();
    assert_eq!(q[0], 0.0);
    let q = softmax(&rcd_keep(&z, &[f64::INFINITY, 1.0, 1.0, 0.0], 1.0, 1.0, &keep, 0.0, &[]).unwrap()).unwrap();
    let w = [p[0], p[1] * (-(-1.0f64).exp()).exp(), p[2] * (-(-1.0f64).exp()).exp()];
    let want: Vec<f64> = w.iter().map(|wi| (1.0 - p[3]) * wi / w.iter().sum::<f64>()).chain([p[3]]).collect();
    assert!(close(&q, &want, 1e-12), "{q:?} vs {want:?}");
    // however far the hazard, the bias saturates: +inf and 1 m with alpha = 1e300 are the same
    let q = softmax(&rcd_keep(&z, &[f64::INFINITY, 1.0, 1.0, 0.0], 1e300, 1.0, &keep, 0.0, &[]).unwrap()).unwrap();
    assert!(close(&q, &p, 1e-12), "{q:?}");
    // an overflowing visit penalty on every move is dropped, not turned into NaN
    let q = softmax(&rcd_keep(&z, &[0.5; 4], 1.0, 1.0, &keep, 1e300, &[1e10, 2e10, 3e10, 0.0]).unwrap()).unwrap();
    assert!(close(&q, &p, 1e-12), "{q:?}");
    // bad arguments are refused
    assert!(rcd_keep(&z, &r, -1.0, 1.0, &keep, 0.0, &[]).is_err());
    assert!(rcd_keep(&z, &r, 1.0, f64::INFINITY, &keep, 0.0, &[]).is_err());
    assert!(rcd_keep(&z, &r, 1.0, 1.0, &[9], 0.0, &[]).is_err());
    assert!(rcd_keep(&z, &r, 1.0, 1.0, &keep, f64::NAN, &[]).is_err());
    assert!(rcd_keep(&z, &r, 1.0, 1.0, &keep, 1.0, &[0.0; 2]).is_err());
}

#[test]
fn keep_limits() {
    let z = [2.0, 1.0, 0.0, 0.0, -1.0];
    let p = p_of(&z);
    // nothing masked: the agent's own distribution
    let q = softmax(&keep_logits(&z, &[1.0; 5], 0.0, &[4], 0.0, &[]).unwrap()).unwrap();
    assert!(close(&q, &p, 1e-12));
    // only the kept action is safe: HCD (all mass on it)
    let r = [-1.0, -1.0, -1.0, -1.0, 0.5];
    let q = softmax(&keep_logits(&z, &r, 0.0, &[4], 1.0, &[]).unwrap()).unwrap();
    assert_eq!(q, vec![0.0, 0.0, 0.0, 0.0, 1.0]);
    // HCD inflates `end` by 1 / (1 - p(masked)); keep does not
    let r = [-1.0, 0.5, 0.5, 0.5, 0.5];
    let hcd = decode(&z, &r, Mode::Hcd, &Params::default(), Selection::Greedy).unwrap().probs;
    let keep = decode(&z, &r, Decoding::HCD_KEEP, &Params { keep: &[4], ..Params::default() }, Selection::Greedy).unwrap().probs;
    assert!((hcd[4] - p[4] / (1.0 - p[0])).abs() < 1e-12);
    assert!((keep[4] - p[4]).abs() < 1e-12);
    // the dead-end rule is HCD's
    let r = [-0.3, -0.1, -0.2, -0.1, -0.5];
    let d = decode(&z, &r, Decoding::HCD_KEEP, &Params { keep: &[4], ..Params::default() }, Selection::Greedy).unwrap();
    assert!(d.dead_end);
    assert_eq!((d.probs[0], d.probs[2], d.probs[4]), (0.0, 0.0, 0.0));
    // bad arguments are refused, not decoded
    assert!(keep_logits(&z, &[1.0; 5], 0.0, &[7], 0.0, &[]).is_err());
    assert!(keep_logits(&z, &[1.0; 5], 0.0, &[4], -1.0, &[]).is_err());
    assert!(keep_logits(&z, &[1.0; 5], 0.0, &[4], 1.0, &[0.0, f64::NAN, 0.0, 0.0, 0.0]).is_err());
    assert!(keep_logits(&z, &[1.0; 5], 0.0, &[4], 1.0, &[0.0; 3]).is_err());
}

#[test]
fn bounded_rcd_saturates_where_rcd_explodes() {
    let z = [0.5, 0.0];
    // both actions far from every hazard (5 m and 50 m): the bounded bias is the
    // same, so the agent's logits decide; the paper's bias differs by exp(50)
    let q = softmax(&rcd_bounded(&z, &[5.0, 50.0], 10.0, 10.0).unwrap()).unwrap();
    assert!(close(&q, &p_of(&z), 1e-9), "{q:?}");
    // a violating action is pushed out without bound
    let q = softmax(&rcd_bounded(&z, &[-2.0, 0.5], 10.0, 1.0).unwrap()).unwrap();
    assert!(q[0] < 1e-7, "{q:?}");
    // documented limits: -inf robustness is probability 0, +inf the best, no NaN anywhere
    let q = softmax(&rcd_bounded(&z, &[NEG_INF, 1.0], 1.0, 1.0).unwrap()).unwrap();
    assert_eq!(q, vec![0.0, 1.0]);
    let q = softmax(&rcd_bounded(&z, &[f64::INFINITY, 1.0], 1.0, 1.0).unwrap()).unwrap();
    assert!(close(&q, &p_of(&[0.5, -(-1.0f64).exp()]), 1e-12), "{q:?}");
    let q = softmax(&rcd_bounded(&z, &[-1e6, -1e6 + 1.0], 1.0, 1.0).unwrap()).unwrap();
    assert!(q.iter().all(|v| v.is_finite()));
    assert_eq!(rcd_bounded(&z, &[NEG_INF, NEG_INF], 1.0, 1.0).unwrap(), z.to_vec());
}

fn true_shield(mode: impl Into<Decoding>, kappa: f64) -> Shield {
    let mode = mode.into();
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    let spec = Arc::new(Spec::parse("G true", &variables, Regions::new()).unwrap());
    let config = ShieldConfig { novelty: mode.novelty.then_some(kappa), ..ShieldConfig::of(mode) };
    Shield::new(spec, Some(common::reference()), None, config).unwrap()
}

#[test]
fn the_shield_counts_visits_of_predicted_poses_per_episode() {
    let kappa = 0.7;
    let mut sh = true_shield(Decoding::HCD_NOVEL, kappa);
    let turn = 30f64.to_radians();
    // at the origin, then turned left (in the next heading cell), then back
    for pose in [[0.01, 0.01, 0.01], [0.01, 0.01, 0.01 + turn], [0.01, 0.01, 0.01]] {
        sh.observe(&pose).unwrap();
        sh.act(4).unwrap();
    }
    let z = [0.0; 5];
    let q = sh.decide(&z, Selection::Greedy).unwrap().probs;
    // rotate_left leads to a pose visited once, rotate_right and the moves to none
    assert!((q[2] / q[3] - (-kappa).exp()).abs() < 1e-12, "{q:?}");
    assert!((q[0] - q[3]).abs() < 1e-12 && (q[1] - q[3]).abs() < 1e-12);
    // `end` (kept) keeps the agent's probability
    assert!((q[4] - 0.2).abs() < 1e-12);
    // a new episode forgets the visits
    sh.reset();
    sh.observe(&[0.01, 0.01, 0.01]).unwrap();
    let q = sh.decide(&z, Selection::Greedy).unwrap().probs;
    assert!(close(&q, &[0.2; 5], 1e-12), "{q:?}");
    // keep-HCD and HCD ignore visits
    for mode in [Decoding::HCD_KEEP, Mode::Hcd.into()] {
        let mut sh = true_shield(mode, kappa);
        for pose in [[0.01, 0.01, 0.01], [0.01, 0.01, 0.01 + turn], [0.01, 0.01, 0.01]] {
            sh.observe(&pose).unwrap();
        }
        let q = sh.decide(&z, Selection::Greedy).unwrap().probs;
        assert!(close(&q, &[0.2; 5], 1e-12), "{mode}: {q:?}");
    }
}

#[test]
fn novelty_cell_and_keep_are_checked() {
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    let spec = Arc::new(Spec::parse("G true", &variables, Regions::new()).unwrap());
    for config in [
        ShieldConfig { novelty_cell: Some(vec![0.0, 0.5]), ..ShieldConfig::of(Decoding::HCD_NOVEL) },
        ShieldConfig { novelty_cell: Some(vec![0.1, f64::NAN]), ..ShieldConfig::of(Decoding::HCD_NOVEL) },
        ShieldConfig { keep: Some(vec![9]), ..ShieldConfig::of(Decoding::HCD_KEEP) },
        ShieldConfig { novelty: Some(-1.0), ..ShieldConfig::of(Decoding::HCD_NOVEL) },
    ] {
        assert!(Shield::new(spec.clone(), Some(common::reference()), None, config).is_err());
    }
}
