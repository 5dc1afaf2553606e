//! The decoders beyond the paper: keep-HCD and novelty-HCD (terminal-aware
//! mass redistribution, count-based anti-dithering) and bounded RCD, against
//! their definitions written out independently, plus the Shield's per-episode
//! visit counts.

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::{decode, keep_logits, rcd_bounded, softmax, Mode, Params, Selection};
use safedec_core::dynamics::Unicycle;
use safedec_core::geometry::Regions;
use safedec_core::shield::{Shield, ShieldConfig};
use safedec_core::stl::Spec;

const NEG_INF: f64 = f64::NEG_INFINITY;

fn p_of(z: &[f64]) -> Vec<f64> {
    let m = z.iter().copied().fold(NEG_INF, f64::max);
    let e: Vec<f64> = z.iter().map(|v| (v - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// The keep / novelty rule from its definition: kept safe actions keep `p`,
/// the rest of the mass goes to the safe moves in proportion to `p * w`.
fn keep_by_hand(z: &[f64], r: &[f64], margin: f64, keep: &[usize], kappa: f64, visits: &[f64]) -> Vec<f64> {
    let p = p_of(z);
    let safe: Vec<bool> = r.iter().map(|&ri| ri >= margin).collect();
    let kept_mass: f64 = (0..z.len()).filter(|&i| safe[i] && keep.contains(&i)).map(|i| p[i]).sum();
    let w: Vec<f64> = (0..z.len()).map(|i| p[i] * (-kappa * visits[i]).exp()).collect();
    let moves: Vec<usize> = (0..z.len()).filter(|&i| safe[i] && !keep.contains(&i)).collect();
    let move_w: f64 = moves.iter().map(|&i| w[i]).sum();
    (0..z.len())
        .map(|i| {
            if !safe[i] {
                0.0
            } else if keep.contains(&i) {
                p[i]
            } else {
                (1.0 - kept_mass) * w[i] / move_w
            }
        })
        .collect()
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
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
    let keep = decode(&z, &r, Mode::HcdKeep, &Params { keep: &[4], ..Params::default() }, Selection::Greedy).unwrap().probs;
    assert!((hcd[4] - p[4] / (1.0 - p[0])).abs() < 1e-12);
    assert!((keep[4] - p[4]).abs() < 1e-12);
    // the dead-end rule is HCD's
    let r = [-0.3, -0.1, -0.2, -0.1, -0.5];
    let d = decode(&z, &r, Mode::HcdKeep, &Params { keep: &[4], ..Params::default() }, Selection::Greedy).unwrap();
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

fn true_shield(mode: Mode, kappa: f64) -> Shield {
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    let spec = Arc::new(Spec::parse("G true", &variables, Regions::new()).unwrap());
    let config = ShieldConfig { mode, kappa, ..ShieldConfig::default() };
    Shield::new(spec, Some(Unicycle::reference()), None, config).unwrap()
}

#[test]
fn the_shield_counts_visits_of_predicted_poses_per_episode() {
    let kappa = 0.7;
    let mut sh = true_shield(Mode::HcdNovel, kappa);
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
    for mode in [Mode::HcdKeep, Mode::Hcd] {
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
        ShieldConfig { novelty_cell: [0.0, 0.5], ..ShieldConfig::default() },
        ShieldConfig { novelty_cell: [0.1, f64::NAN], ..ShieldConfig::default() },
        ShieldConfig { keep: Some(vec![9]), ..ShieldConfig::default() },
        ShieldConfig { kappa: -1.0, ..ShieldConfig::default() },
    ] {
        assert!(Shield::new(spec.clone(), Some(Unicycle::reference()), None, config).is_err());
    }
}
