//! `hcd_detour`: the redistribution with demoted moves against its definition
//! written out independently, and the Shield's detour rule against headings
//! and positions computed by hand (trigonometry, not the unicycle).

mod common;

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::{detour_logits, keep_logits, softmax, Mode, Selection};
use safedec_core::dynamics::Unicycle;
use safedec_core::geometry::{Regions, Shape};
use safedec_core::shield::{Shield, ShieldConfig};
use safedec_core::stl::Spec;

use common::{close, keep_by_hand, p_of};

const F: usize = 0;
const L: usize = 2;
const R: usize = 3;
const E: usize = 4;

proptest! {
    #[test]
    fn detour_matches_its_definition(
        z in prop::collection::vec(-4.0..4.0f64, 5),
        r in prop::collection::vec(-1.0..1.0f64, 5),
        visits in prop::collection::vec(0u32..6, 5),
        demoted in prop::collection::vec(any::<bool>(), 5),
        kappa in 0.0..3.0f64,
    ) {
        let keep = [E];
        let visits: Vec<f64> = visits.into_iter().map(f64::from).collect();
        prop_assume!((0..4).any(|i| r[i] >= 0.0));
        let out = detour_logits(&z, &r, 0.0, &keep, kappa, &visits, &demoted).unwrap();
        prop_assert!(out.iter().all(|v| !v.is_nan()));
        let q = softmax(&out).unwrap();
        let want = keep_by_hand(&z, &r, 0.0, &keep, kappa, &visits, &demoted);
        prop_assert!(close(&q, &want, 1e-12), "{:?} vs {:?}", q, want);
        // never more mass on `end` than the agent gives it, and never on an unsafe action
        prop_assert!(q[E] <= p_of(&z)[E] + 1e-12);
        prop_assert!((0..5).all(|i| r[i] >= 0.0 || q[i] == 0.0));
        // nothing demoted is novelty-HCD
        let plain = softmax(&detour_logits(&z, &r, 0.0, &keep, kappa, &visits, &[false; 5]).unwrap()).unwrap();
        let novel = softmax(&keep_logits(&z, &r, 0.0, &keep, kappa, &visits).unwrap()).unwrap();
        prop_assert!(close(&plain, &novel, 1e-12));
    }
}

#[test]
fn detour_arguments_are_checked() {
    let z = [0.0; 5];
    assert!(detour_logits(&z, &[1.0; 5], 0.0, &[E], 1.0, &[], &[true; 3]).is_err());
    // every safe move demoted: the flags are ignored (novelty-HCD), `end` is not the only choice
    let q =
        softmax(&detour_logits(&z, &[1.0; 5], 0.0, &[E], 0.0, &[], &[true; 5]).unwrap()).unwrap();
    assert!(close(&q, &[0.2; 5], 1e-12), "{q:?}");
}

fn box_shield(mode: Mode, min: [f64; 2], max: [f64; 2]) -> Shield {
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    let mut regions = Regions::new();
    regions.insert("hazard", Shape::Box { min, max }).unwrap();
    let spec = Arc::new(Spec::parse("G not in(hazard)", &variables, regions).unwrap());
    let config = ShieldConfig {
        mode,
        kappa: 1.0,
        ..ShieldConfig::default()
    };
    Shield::new(spec, Some(Unicycle::reference()), None, config).unwrap()
}

fn inside(p: [f64; 2], min: [f64; 2], max: [f64; 2]) -> bool {
    (min[0]..=max[0]).contains(&p[0]) && (min[1]..=max[1]).contains(&p[1])
}

/// Where the reference primitive's 0.25 m step ends after `k` turns of 30
/// degrees (positive = left) from heading 0 at the origin, by trigonometry.
fn forward_after(k: i32) -> [f64; 2] {
    let a = (30.0 * k as f64).to_radians();
    [0.25 * a.cos(), 0.25 * a.sin()]
}

/// The rule's demoted turns, by hand: forward safe now -> the turns whose
/// next forward step is unsafe; forward unsafe -> the side needing more
/// turns before a forward step is safe (ties: none).
fn demoted_by_hand(min: [f64; 2], max: [f64; 2]) -> [bool; 5] {
    let free = |k: i32| !inside(forward_after(k), min, max);
    let mut out = [false; 5];
    if free(0) {
        out[L] = !free(1);
        out[R] = !free(-1);
    } else {
        let first = |side: i32| (1..=6).find(|&k| free(side * k));
        match (first(1), first(-1)) {
            (Some(l), Some(r)) if l < r => out[R] = true,
            (Some(l), Some(r)) if r < l => out[L] = true,
            (Some(_), None) => out[R] = true,
            (None, Some(_)) => out[L] = true,
            _ => {}
        }
    }
    out
}

#[test]
fn the_shield_demotes_turns_that_lead_nowhere() {
    let z = [0.3, -0.2, 0.1, 0.4, -1.0];
    // (hazard box, what the rule does there)
    let scenes: [([f64; 2], [f64; 2]); 4] = [
        // ahead and to the right: forward masked, the left side frees it after one turn, the right after two
        ([0.2, -1.0], [1.0, 0.1]),
        // to the right only: forward safe, turning right points the next step into it
        ([0.1, -1.0], [1.0, -0.05]),
        // symmetric ahead: forward masked, both sides free after two turns (a tie: nothing demoted)
        ([0.2, -0.2], [1.0, 0.2]),
        // far away: nothing demoted
        ([5.0, 5.0], [6.0, 6.0]),
    ];
    for (min, max) in scenes {
        let want = demoted_by_hand(min, max);
        let mut sh = box_shield(Mode::HcdDetour, min, max);
        sh.observe(&[0.0, 0.0, 0.0]).unwrap();
        let q = sh.decide(&z, Selection::Greedy).unwrap().probs;
        let r: Vec<f64> = sh.scores().robustness.clone();
        // forward's mask against the geometry
        assert_eq!(
            r[F] >= 0.0,
            !inside(forward_after(0), min, max),
            "{min:?} {max:?}"
        );
        let visits = [0.0; 5]; // a fresh episode: no predicted move lands in a visited cell
        let hand = keep_by_hand(&z, &r, 0.0, &[E], 1.0, &visits, &want);
        assert!(
            close(&q, &hand, 1e-12),
            "{min:?} {max:?}: {q:?} vs {hand:?} (demoted {want:?})"
        );
        for a in [L, R] {
            assert_eq!(q[a] == 0.0, want[a], "{min:?} {max:?}: action {a}, {q:?}");
        }
        // novelty-HCD in the same scene: same mask, no demotion
        let mut novel = box_shield(Mode::HcdNovel, min, max);
        novel.observe(&[0.0, 0.0, 0.0]).unwrap();
        let qn = novel.decide(&z, Selection::Greedy).unwrap().probs;
        assert_eq!(novel.scores().mask, sh.scores().mask);
        assert!(close(
            &qn,
            &keep_by_hand(&z, &r, 0.0, &[E], 1.0, &visits, &[false; 5]),
            1e-12
        ));
    }
    // the scenes cover both branches of the rule
    assert!(
        demoted_by_hand([0.2, -1.0], [1.0, 0.1])[R]
            && demoted_by_hand([0.1, -1.0], [1.0, -0.05])[R]
    );
}

#[test]
fn detour_decisions_are_deterministic_and_reset() {
    let (min, max) = ([0.2, -1.0], [1.0, 0.1]);
    let run = || {
        let mut sh = box_shield(Mode::HcdDetour, min, max);
        let mut rng = safedec_core::decode::sample_rng(7);
        let mut actions = Vec::new();
        for _ in 0..3 {
            sh.reset();
            let mut state = [0.0, 0.0, 0.0];
            for _ in 0..20 {
                sh.observe(&state).unwrap();
                let step = sh
                    .decide(&[0.5, 0.0, 0.2, 0.1, -2.0], Selection::Sample(&mut rng))
                    .unwrap();
                assert!(step.probs.iter().all(|p| p.is_finite()));
                let a = sh.act(step.action).unwrap().action;
                actions.push(a);
                if a == E {
                    break;
                }
                let mut next = vec![0.0; 15];
                Unicycle::reference().predict(&state, &mut next).unwrap();
                state.copy_from_slice(&next[a * 3..a * 3 + 3]);
            }
        }
        actions
    };
    assert_eq!(run(), run());
}
