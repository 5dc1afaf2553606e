//! HCD, RCD, softmax and decode: the paper's formulas against independent
//! computations, the documented limits where they overflow, filter and
//! dead-end semantics, sampling correctness and determinism, validation.

mod common;
use proptest::prelude::*;
use safedec_core::decode::{
    decode, decode_into, hcd, hcd_into, rcd, sample_rng, softmax, Mode, Params, Selection,
};
use safedec_core::Error;

const NEG_INF: f64 = f64::NEG_INFINITY;
const INF: f64 = f64::INFINITY;

/// The paper's RCD written out independently (biased logits, then the
/// textbook max-shifted softmax), for comparison where the biased logits are
/// finite.
fn naive_rcd(z: &[f64], r: &[f64], alpha: f64, beta: f64) -> Vec<f64> {
    let biased: Vec<f64> = z.iter().zip(r).map(|(z, r)| z + beta * (alpha * r).exp()).collect();
    let m = biased.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = biased.iter().map(|b| (b - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// RCD's distribution: softmax of its adjusted logits.
fn rcd_p(z: &[f64], r: &[f64], alpha: f64, beta: f64) -> safedec_core::Result<Vec<f64>> {
    softmax(&rcd(z, r, alpha, beta)?)
}

fn assert_distribution(p: &[f64]) {
    assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0), "{p:?}");
    assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{p:?}");
}

fn greedy(z: &[f64], r: &[f64], mode: Mode, params: &Params) -> safedec_core::decode::Decision {
    decode(z, r, mode, params, Selection::Greedy).unwrap()
}

#[test]
fn mode_parsing() {
    for m in Mode::ALL {
        assert_eq!(m.as_str().parse::<Mode>().unwrap(), m);
        assert_eq!(m.to_string(), m.as_str());
    }
    // one vocabulary: former spellings are refused with the name to use
    for old in ["none", "monitor"] {
        let e = old.parse::<Mode>().unwrap_err();
        assert!(matches!(&e, Error::InvalidArgument(m) if m.contains("\"unconstrained\" is the one")), "{e}");
    }
    let e = "HCD".parse::<Mode>().unwrap_err();
    assert!(matches!(&e, Error::InvalidArgument(m) if m.contains("did you mean \"hcd\"")), "{e}");
    let e = "greedy".parse::<Mode>().unwrap_err();
    assert!(matches!(&e, Error::InvalidArgument(m) if m.ends_with("allowed: \"unconstrained\", \"filter\", \"hcd\", \"rcd\", \"hcd_keep\", \"hcd_novel\", \"rcd_bounded\", \"rcd_keep\"")), "{e}");
}

#[test]
fn softmax_is_stable_and_respects_masks() {
    let p = softmax(&[1000.0, 1000.0, NEG_INF]).unwrap();
    assert_eq!(p, vec![0.5, 0.5, 0.0]);
    let p = softmax(&[-1e308, 0.0]).unwrap();
    assert_eq!(p, vec![0.0, 1.0]);
    let p = softmax(&[(2f64).ln(), 0.0]).unwrap();
    assert!((p[0] - 2.0 / 3.0).abs() < 1e-15);
}

#[test]
fn hcd_masks_violating_actions() {
    let z = [1.0, 2.0, 3.0, 4.0];
    let r = [0.5, -0.1, 0.0, -2.0];
    assert_eq!(hcd(&z, &r, 0.0).unwrap(), vec![1.0, NEG_INF, 3.0, NEG_INF]); // r = 0 is safe
    assert_eq!(hcd(&z, &r, 0.2).unwrap(), vec![1.0, NEG_INF, NEG_INF, NEG_INF]);
    let d = greedy(&z, &r, Mode::Hcd, &Params::default());
    assert_eq!((d.action, d.agent_action, d.intervened, d.dead_end), (2, 3, true, false));
    assert_eq!(d.probs[1], 0.0);
    assert_eq!(d.probs[3], 0.0);
}

#[test]
fn hcd_dead_end_keeps_the_least_violating() {
    let z = [5.0, 1.0, 0.0, 2.0];
    let r = [-3.0, -1.0, -1.0, -2.0];
    let mut out = [0.0; 4];
    assert!(hcd_into(&z, &r, 0.0, &mut out).unwrap());
    assert_eq!(out, [NEG_INF, 1.0, 0.0, NEG_INF]);
    let d = greedy(&z, &r, Mode::Hcd, &Params::default());
    assert!(d.dead_end && d.intervened);
    assert_eq!(d.action, 1);
    assert_distribution(&d.probs);
    // an agent-masked action is never revived, even if it is the safest
    let z = [NEG_INF, 0.0];
    let r = [5.0, -1.0];
    let d = greedy(&z, &r, Mode::Hcd, &Params::default());
    assert_eq!((d.action, d.dead_end, d.probs.clone()), (1, true, vec![0.0, 1.0]));
    // all -inf robustness: everything allowed is kept
    let d = greedy(&[0.0, 1.0], &[NEG_INF, NEG_INF], Mode::Hcd, &Params::default());
    assert_eq!(d.action, 1);
    assert!(d.dead_end);
}

#[test]
fn rcd_matches_the_paper_where_finite() {
    let z = [0.2, -1.0, 1.5, 0.0];
    let r = [0.3, -0.7, -2.0, 1.1];
    for (alpha, beta) in [(1.0, 1.0), (2.0, 0.5), (0.0, 3.0), (5.0, 10.0)] {
        let got = rcd_p(&z, &r, alpha, beta).unwrap();
        let want = naive_rcd(&z, &r, alpha, beta);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-12, "alpha={alpha} beta={beta}: {got:?} vs {want:?}");
        }
    }
    // beta = 0 is the agent's own distribution
    assert_eq!(rcd_p(&z, &r, 3.0, 0.0).unwrap(), softmax(&z).unwrap());
}

#[test]
fn rcd_limits_where_the_formula_overflows() {
    // r = +inf (G over an empty window, the spec `true`): the +inf actions
    // share the mass by the agent's logits
    let p = rcd_p(&[0.0, (3f64).ln(), 5.0], &[INF, INF, 1.0], 1.0, 1.0).unwrap();
    assert!((p[0] - 0.25).abs() < 1e-15 && (p[1] - 0.75).abs() < 1e-15 && p[2] == 0.0, "{p:?}");
    // exp(alpha * r) overflows with finite r: the larger bonus takes it all
    let p = rcd_p(&[3.0, 0.0], &[800.0, 799.0], 1.0, 1.0).unwrap();
    assert_eq!(p, vec![1.0, 0.0]);
    // equal overflowing bonuses cancel: softmax of the logits
    let p = rcd_p(&[(2f64).ln(), 0.0, 0.0], &[1e4, 1e4, 0.0], 1.0, 1.0).unwrap();
    assert!((p[0] - 2.0 / 3.0).abs() < 1e-15 && p[2] == 0.0, "{p:?}");
    // a huge alpha: any robustness gap is decisive
    let alpha = 1e300;
    let p = rcd_p(&[0.0, 0.0], &[1.0, 0.0], alpha, 1.0).unwrap();
    assert_eq!(p, vec![1.0, 0.0]);
    // alpha = 0: w = 1 for every r, even +-inf
    let p = rcd_p(&[0.0, 0.0], &[INF, NEG_INF], 0.0, 2.0).unwrap();
    assert_eq!(p, vec![0.5, 0.5]);
    // r = -inf gets no bonus
    let p = rcd_p(&[0.0, 0.0], &[NEG_INF, 0.0], 1.0, 1.0).unwrap();
    assert!((p[1] - naive_rcd(&[0.0, 0.0], &[NEG_INF, 0.0], 1.0, 1.0)[1]).abs() < 1e-15);
    // a masked logit stays masked even with an infinite bonus
    let p = rcd_p(&[NEG_INF, 0.0], &[INF, -1.0], 1.0, 1.0).unwrap();
    assert_eq!(p, vec![0.0, 1.0]);
    let p = rcd_p(&[NEG_INF, 0.0, 1.0], &[1e6, 2.0, 1.0], 1.0, 1e300).unwrap();
    assert_eq!(p, vec![0.0, 1.0, 0.0]);
    // huge logits plus a huge bonus overflow the sum, not the bonus
    let p = rcd_p(&[1e308, 1.7e308], &[700.0, 700.0], 1.0, 1e5).unwrap();
    assert_eq!(p, vec![0.0, 1.0]);
}

#[test]
fn rcd_returns_logits_relative_to_the_largest_bias() {
    let z = [0.2, -1.0, 1.5, 0.0];
    // equal robustness: equal bias, the logits come back exactly, however large the bias
    for r in [0.3, 37.0, 800.0, 1e300, INF] {
        assert_eq!(rcd(&z, &[r; 4], 1.0, 1.0).unwrap(), z.to_vec(), "r = {r}");
    }
    // every adjustment is <= 0 and the most robust allowed action keeps its logit
    let out = rcd(&z, &[0.3, -0.7, -2.0, 1.1], 2.0, 0.5).unwrap();
    assert_eq!(out[3], z[3]);
    assert!(out.iter().zip(&z).all(|(o, zi)| o <= zi));
}

#[test]
fn rcd_keeps_the_agents_choice_far_from_hazards() {
    // issue 14: at r >= 37 the bias (~1e16) used to absorb the logits, the
    // distribution went uniform and greedy decoding picked action 0
    let z = [0.0, 2.0, 1.0];
    for r in [37.0, 40.0, 700.0, 1e5] {
        let d = greedy(&z, &[r, r, r], Mode::Rcd, &Params::default());
        assert_eq!(d.action, 1, "r = {r}");
        let want = softmax(&z).unwrap();
        assert_eq!(d.probs, want, "r = {r}");
    }
    // alpha * r overflowing to inf: the larger robustness still wins outright
    // (exact answer [0, 1]; the old formula treated both as tied)
    assert_eq!(rcd_p(&[5.0, 0.0], &[2.0, 2.5], 1e308, 1.0).unwrap(), vec![0.0, 1.0]);
    // close robustness under a huge bias: the difference, not the sum, decides
    let r1 = 40.0 - 1e-14;
    let p = rcd_p(&[0.0, 0.0], &[40.0, r1], 1.0, 1.0).unwrap();
    let gap = 40f64.exp() * -(r1 - 40.0f64).exp_m1(); // b_0 - b_1 = e^40 (1 - e^(r1 - 40)), by hand
    assert!((p[0] - 1.0 / (1.0 + (-gap).exp())).abs() < 1e-9, "{p:?} vs gap {gap}");
}

#[test]
fn filter_keeps_safe_actions_and_falls_back() {
    // actions: 0 ahead, 1 back, 2 left, 3 right, 4 end
    let in_place = [2, 3, 4];
    let params = Params { in_place: &in_place, ..Params::default() };
    let z = [3.0, 0.0, 1.0, 2.0, -1.0];
    // safe favourite: untouched
    let d = greedy(&z, &[0.1, 0.1, 0.1, 0.1, 0.1], Mode::Filter, &params);
    assert_eq!((d.action, d.intervened), (0, false));
    // unsafe favourite: the most robust in-place action; ties by logit
    let r = [-0.5, 0.4, 0.2, 0.2, 0.2];
    let d = greedy(&z, &r, Mode::Filter, &params);
    assert_eq!((d.action, d.agent_action, d.intervened, d.dead_end), (3, 0, true, false));
    assert_distribution(&d.probs);
    assert_eq!(d.probs[0], 0.0);
    // in-place ones all violate: the most robust action overall
    let r = [-0.5, 0.4, -0.2, -0.2, -0.2];
    assert_eq!(greedy(&z, &r, Mode::Filter, &params).action, 1);
    // no in-place set given: most robust overall
    assert_eq!(greedy(&z, &[-0.5, 0.4, 0.2, 0.2, 0.9], Mode::Filter, &Params::default()).action, 4);
    // configured fallback: preferred when it reaches the margin ...
    let fixed = Params { fallback: Some(1), ..params };
    let d = greedy(&z, &[-0.5, 0.1, 0.2, 0.3, 0.2], Mode::Filter, &fixed);
    assert_eq!((d.action, d.intervened), (1, true));
    // ... else the rule goes on (a fallback that violates is never executed while a safe one exists)
    let fixed = Params { fallback: Some(4), ..params };
    let d = greedy(&z, &[-0.5, 0.4, 0.2, 0.2, -9.0], Mode::Filter, &fixed);
    assert_eq!((d.action, d.intervened), (3, true));
    // dead end: least-violating in-place action... or overall
    let d = greedy(&z, &[-0.5, -0.1, -0.3, -0.2, -0.3], Mode::Filter, &params);
    assert_eq!((d.action, d.dead_end), (1, true));
    // margin demands more than r >= 0
    let m = Params { margin: 0.5, ..params };
    assert_eq!(greedy(&z, &[0.3, 0.0, 1.0, 0.6, 0.0], Mode::Filter, &m).action, 2);
}

#[test]
fn unconstrained_and_rcd_report_dead_ends_without_masking() {
    let z = [0.0, 1.0];
    let r = [-1.0, -2.0];
    let d = greedy(&z, &r, Mode::Unconstrained, &Params::default());
    assert_eq!((d.action, d.intervened, d.dead_end), (1, false, true));
    assert_eq!(d.probs, softmax(&z).unwrap());
    let d = greedy(&z, &r, Mode::Rcd, &Params { alpha: 1.0, beta: 10.0, ..Params::default() });
    assert!(d.dead_end);
    assert_distribution(&d.probs);
}

#[test]
fn rcd_greedy_can_change_the_action() {
    let z = [1.0, 0.9];
    let r = [-1.0, 1.0];
    let d = greedy(&z, &r, Mode::Rcd, &Params::default());
    assert_eq!((d.action, d.agent_action, d.intervened), (1, 0, true));
}

#[test]
fn sampling_is_seeded_and_follows_the_adjusted_distribution() {
    let z = [0.5, 0.0, -0.5, 1.0];
    let r = [0.2, -0.1, 0.3, -1.0];
    let in_place = [2];
    for mode in [Mode::Unconstrained, Mode::Hcd, Mode::Rcd, Mode::Filter] {
        let params = Params { in_place: &in_place, ..Params::default() };
        let run = |seed| {
            let mut rng = sample_rng(seed);
            (0..200).map(|_| decode(&z, &r, mode, &params, Selection::Sample(&mut rng)).unwrap().action).collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3), "{mode}");
        // empirical frequencies match probs; interventions only on disagreement
        let n = 40_000;
        let mut counts = [0usize; 4];
        let mut agent_counts = [0usize; 4];
        let mut rng = sample_rng(11);
        let mut probs = [0.0; 4];
        let mut agent = [0.0; 4];
        for _ in 0..n {
            let v = decode_into(&z, &r, mode, &params, Selection::Sample(&mut rng), &mut probs, &mut agent).unwrap();
            counts[v.action] += 1;
            agent_counts[v.agent_action] += 1;
            assert_eq!(v.intervened, v.action != v.agent_action);
            if mode == Mode::Hcd || mode == Mode::Filter {
                // the agent's own safe draw is always kept
                assert!(r[v.agent_action] < 0.0 || !v.intervened);
            }
        }
        for a in 0..4 {
            let f = counts[a] as f64 / n as f64;
            assert!((f - probs[a]).abs() < 0.01, "{mode} action {a}: {f} vs {}", probs[a]);
            let g = agent_counts[a] as f64 / n as f64;
            assert!((g - agent[a]).abs() < 0.01, "{mode} agent action {a}: {g} vs {}", agent[a]);
        }
    }
}

#[test]
fn preset_uniforms_act_like_a_generator() {
    let z = [0.0, 0.0];
    let r = [1.0, -1.0];
    // u = 0.75 draws action 1 from [0.5, 0.5]; HCD rejects it (q = 0) and
    // the excess draw lands on action 0
    let d = decode(&z, &r, Mode::Hcd, &Params::default(), Selection::Uniforms([0.75, 0.1, 0.2])).unwrap();
    assert_eq!((d.agent_action, d.action, d.intervened), (1, 0, true));
    let d = decode(&z, &r, Mode::Hcd, &Params::default(), Selection::Uniforms([0.25, 0.9, 0.9])).unwrap();
    assert_eq!((d.agent_action, d.action, d.intervened), (0, 0, false));
}

#[test]
fn validation() {
    let p = Params::default();
    let shape = decode(&[0.0, 1.0], &[0.0], Mode::Hcd, &p, Selection::Greedy).unwrap_err();
    assert!(matches!(&shape, Error::Shape(m) if m.contains("expected 2")), "{shape}");
    assert!(matches!(hcd(&[f64::NAN], &[0.0], 0.0), Err(Error::NonFinite(_))));
    assert!(matches!(hcd(&[INF], &[0.0], 0.0), Err(Error::NonFinite(_))));
    assert!(matches!(hcd(&[0.0], &[f64::NAN], 0.0), Err(Error::NonFinite(_))));
    let e = rcd_p(&[NEG_INF, NEG_INF], &[0.0, 0.0], 1.0, 1.0).unwrap_err();
    assert!(matches!(&e, Error::InvalidArgument(m) if m.contains("all 2 logits are -inf")), "{e}");
    assert!(matches!(softmax(&[]), Err(Error::Shape(_))));
    assert!(matches!(rcd_p(&[0.0], &[0.0], -1.0, 1.0), Err(Error::InvalidArgument(_))));
    assert!(matches!(rcd_p(&[0.0], &[0.0], 1.0, -1.0), Err(Error::InvalidArgument(_))));
    assert!(matches!(rcd_p(&[0.0], &[0.0], INF, 1.0), Err(Error::NonFinite(_))));
    assert!(matches!(hcd(&[0.0], &[0.0], f64::NAN), Err(Error::NonFinite(_))));
    let bad = Params { fallback: Some(5), ..p };
    assert!(matches!(decode(&[0.0], &[0.0], Mode::Filter, &bad, Selection::Greedy), Err(Error::InvalidArgument(_))));
    let ip = [3];
    let bad = Params { in_place: &ip, ..p };
    assert!(matches!(decode(&[0.0], &[0.0], Mode::Filter, &bad, Selection::Greedy), Err(Error::InvalidArgument(_))));
}

fn robustness() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1e3..1e3f64,
        1 => Just(INF),
        1 => Just(NEG_INF),
        1 => prop::num::f64::NORMAL,
    ]
}

fn logit() -> impl Strategy<Value = f64> {
    prop_oneof![8 => -50.0..50.0f64, 1 => Just(NEG_INF), 1 => prop::num::f64::NORMAL]
}

fn param() -> impl Strategy<Value = f64> {
    prop_oneof![4 => 0.0..20.0f64, 1 => Just(0.0), 1 => 0.0..f64::MAX]
}

fn case() -> impl Strategy<Value = (Vec<f64>, Vec<f64>)> {
    (1usize..8).prop_flat_map(|n| (prop::collection::vec(logit(), n), prop::collection::vec(robustness(), n)))
        .prop_filter("some logit finite", |(z, _)| z.iter().any(|v| v.is_finite()))
}

proptest! {
    #[test]
    fn every_mode_gives_a_finite_distribution(
        (z, r) in case(), alpha in param(), beta in param(), margin in -1.0..1.0f64, seed in any::<u64>(),
    ) {
        let in_place = [0];
        let params = Params { alpha, beta, margin, fallback: None, in_place: &in_place, ..Params::default() };
        let mut rng = sample_rng(seed);
        for mode in [Mode::Unconstrained, Mode::Hcd, Mode::Rcd, Mode::Filter] {
            for d in [
                decode(&z, &r, mode, &params, Selection::Greedy).unwrap(),
                decode(&z, &r, mode, &params, Selection::Sample(&mut rng)).unwrap(),
            ] {
                prop_assert!(d.probs.iter().all(|p| p.is_finite() && *p >= 0.0), "{:?}", d.probs);
                prop_assert!((d.probs.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{:?}", d.probs);
                prop_assert!(d.probs[d.action] > 0.0 || mode == Mode::Filter);
                prop_assert!(z[d.action].is_finite() || mode == Mode::Filter);
                prop_assert_eq!(d.intervened, d.action != d.agent_action);
                let dead = !z.iter().zip(&r).any(|(zi, ri)| zi.is_finite() && *ri >= margin);
                prop_assert_eq!(d.dead_end, dead);
                if mode == Mode::Hcd || mode == Mode::Filter {
                    prop_assert!(dead || r[d.action] >= margin);
                }
            }
        }
    }

    #[test]
    fn hcd_never_leaves_a_violating_action_unless_dead_end((z, r) in case(), margin in -1.0..1.0f64) {
        let masked = hcd(&z, &r, margin).unwrap();
        let dead = !z.iter().zip(&r).any(|(zi, ri)| zi.is_finite() && *ri >= margin);
        let p = softmax(&masked).unwrap();
        let best = z.iter().zip(&r).filter(|(zi, _)| zi.is_finite()).map(|(_, ri)| *ri).fold(NEG_INF, f64::max);
        for i in 0..z.len() {
            if !z[i].is_finite() {
                prop_assert_eq!(p[i], 0.0);
            } else if dead {
                prop_assert_eq!(masked[i].is_finite(), r[i] == best);
            } else {
                prop_assert_eq!(masked[i].is_finite(), r[i] >= margin);
                if r[i] >= margin { prop_assert_eq!(masked[i], z[i]); }
            }
        }
    }

    #[test]
    fn rcd_is_the_paper_formula_wherever_finite(
        z in prop::collection::vec(-30.0..30.0f64, 1..8),
        alpha in 0.0..5.0f64, beta in 0.0..5.0f64, scale in 0.1..50.0f64,
    ) {
        let r: Vec<f64> = z.iter().enumerate().map(|(i, v)| ((i as f64) * 0.37 - v * 0.1) * scale / 10.0).collect();
        let want = naive_rcd(&z, &r, alpha, beta);
        prop_assume!(want.iter().all(|v| v.is_finite()));
        let got = rcd_p(&z, &r, alpha, beta).unwrap();
        for (g, w) in got.iter().zip(&want) {
            prop_assert!((g - w).abs() <= 1e-9 * w.max(1e-300).max(1.0), "{:?} vs {:?}", got, want);
        }
    }

    #[test]
    fn rcd_is_finite_for_huge_inputs(
        (z, r) in case(), alpha in 0.0..f64::MAX, beta in 0.0..f64::MAX,
    ) {
        let p = rcd_p(&z, &r, alpha, beta).unwrap();
        prop_assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0));
        prop_assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        for i in 0..z.len() {
            if !z[i].is_finite() { prop_assert_eq!(p[i], 0.0); }
        }
    }
}

// ------------------------------------------------------------- lookahead

use safedec_core::model::lookahead_into;
use safedec_core::model::{Primitive, Unicycle};

/// A score of the last state only (not monotone along a path), so the
/// path-minimum in the lookahead matters.
fn last_state_score(seqs: &[f64], k: usize, r: &mut [f64]) -> safedec_core::Result<()> {
    for (m, out) in r.iter_mut().enumerate() {
        let last = &seqs[(m * k + k - 1) * 3..(m * k + k) * 3];
        *out = (3.0 * last[0]).cos() + (2.0 * last[1]).sin() - 0.2;
    }
    Ok(())
}

/// Exhaustive reference: max over all sequences of the min over prefixes.
fn brute_force(model: &Unicycle, x: &[f64], h: usize) -> Vec<f64> {
    let count = model.n_sequences(h).unwrap();
    let mut all = vec![0.0; count * h * 3];
    model.rollout_all(x, h, &mut all).unwrap();
    let per_root = count / model.n_actions();
    let mut best = vec![NEG_INF; model.n_actions()];
    for s in 0..count {
        let seq = &all[s * h * 3..(s + 1) * h * 3];
        let mut path_min = INF;
        for k in 1..=h {
            let mut r = [0.0];
            last_state_score(&seq[..k * 3], k, &mut r).unwrap();
            path_min = path_min.min(r[0]);
        }
        best[s / per_root] = best[s / per_root].max(path_min);
    }
    best
}

#[test]
fn lookahead_sees_a_dead_end_coming() {
    // a corner: unsafe if x > 1 or y > 0.3; no way to stop or go back
    let model = Unicycle::new(vec![Primitive::new("ahead", 0.25, 0.0, 0.0), Primitive::new("left", 0.0, 0.25, 0.0)]).unwrap();
    let corner = |seqs: &[f64], k: usize, r: &mut [f64]| -> safedec_core::Result<()> {
        for (m, out) in r.iter_mut().enumerate() {
            let seq = &seqs[m * k * 3..(m + 1) * k * 3];
            *out = seq.chunks(3).map(|s| (1.0 - s[0]).min(0.3 - s[1])).fold(INF, f64::min);
        }
        Ok(())
    };
    let x = [0.6, 0.0, 0.0];
    let mut r = [0.0; 2];
    for (h, safe) in [(1, true), (2, true), (3, false)] {
        let scored = lookahead_into(&model, &x, h, 0.0, corner, &mut r).unwrap();
        assert_eq!(r.iter().all(|v| *v >= 0.0), safe, "h={h}: {r:?}");
        assert!(scored <= 2 + 4 + 8);
    }
    // the H=1 values are the one-step robustness
    lookahead_into(&model, &x, 1, 0.0, corner, &mut r).unwrap();
    assert!((r[0] - 0.15).abs() < 1e-12 && (r[1] - 0.05).abs() < 1e-12, "{r:?}");
    // HCD on three-step values reports the dead end before it happens
    lookahead_into(&model, &x, 3, 0.0, corner, &mut r).unwrap();
    assert!(greedy(&[0.0, 0.0], &r, Mode::Hcd, &Params::default()).dead_end);
    // validation
    assert!(matches!(lookahead_into(&model, &x, 0, 0.0, corner, &mut r), Err(Error::InvalidArgument(_))));
    assert!(matches!(lookahead_into(&model, &x, 40, 0.0, corner, &mut r), Err(Error::InvalidArgument(_))));
    let nan = |_: &[f64], _: usize, r: &mut [f64]| -> safedec_core::Result<()> {
        r.fill(f64::NAN);
        Ok(())
    };
    assert!(matches!(lookahead_into(&model, &x, 2, 0.0, nan, &mut r), Err(Error::NonFinite(_))));
}

proptest! {
    #[test]
    fn lookahead_matches_exhaustive_search(
        x in -2.0..2.0f64, y in -2.0..2.0f64, th in -3.0..3.0f64, h in 1usize..4, margin in -0.5..0.5f64,
    ) {
        let model = Unicycle::new(common::strafe_table()).unwrap();
        let state = [x, y, th];
        let mut r = [0.0; 7];
        let scored = lookahead_into(&model, &state, h, margin, last_state_score, &mut r).unwrap();
        prop_assert!(scored <= (1..=h).map(|k| 7usize.pow(k as u32)).sum::<usize>());
        let want = brute_force(&model, &state, h);
        for a in 0..7 {
            prop_assert_eq!(r[a] >= margin, want[a] >= margin, "action {}: {} vs {}", a, r[a], want[a]);
            if want[a] >= margin {
                prop_assert!((r[a] - want[a]).abs() < 1e-12, "action {}: {} vs {}", a, r[a], want[a]);
            }
        }
    }
}
