//! The Shield: its scores are the monitor's peeks, its decisions are the
//! decoder's, `act` never lets through an action outside the mask while
//! enforcing, the batch equals single shields, and the argument checks.

mod common;
use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::{Decoding, decode, Draws, Mode, Params, Selection};
use safedec_core::geometry::{Regions, Shape};
use safedec_core::shield::{Shield, ShieldBatch, ShieldConfig};
use safedec_core::stl::{Monitor, Spec};
use safedec_core::Error;

fn spec() -> Arc<Spec> {
    let mut regions = Regions::new();
    regions.insert("hazard", Shape::Circle { center: [0.5, 0.0], radius: 0.3 }).unwrap();
    regions.insert("wall", Shape::Box { min: [-1.0, 0.6], max: [1.0, 0.9] }).unwrap();
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    Arc::new(Spec::parse("G (not in(hazard) and not in(wall))", &variables, regions).unwrap())
}

fn shield(mode: impl Into<Decoding>, margin: f64, enforce: bool) -> Shield {
    let config = ShieldConfig { margin, enforce, ..ShieldConfig::of(mode) };
    Shield::new(spec(), Some(common::reference()), None, config).unwrap()
}

fn mode() -> impl Strategy<Value = Decoding> {
    prop_oneof![
        Just(Mode::Unconstrained.into()),
        Just(Mode::Filter.into()),
        Just(Mode::Hcd.into()),
        Just(Mode::Rcd.into()),
        Just(Decoding::HCD_KEEP),
        Just(Decoding::HCD_NOVEL),
        Just(Decoding::RCD_BOUNDED),
        Just(Decoding::RCD_KEEP)
    ]
}

fn pose() -> impl Strategy<Value = [f64; 3]> {
    (-1.0..1.2f64, -0.5..0.8f64, -3.1..3.1f64).prop_map(|(x, y, t)| [x, y, t])
}

proptest! {
    #[test]
    fn scores_are_peeks_and_act_respects_the_mask(
        mode in mode(), margin in 0.0..0.2f64, poses in prop::collection::vec(pose(), 1..12),
        asked in prop::collection::vec(0usize..5, 12),
    ) {
        let mut sh = shield(mode, margin, true);
        let mut monitor = Monitor::new(spec()); // the monitor the shield should hold, built apart
        let model = common::reference();
        for (p, &a) in poses.iter().zip(&asked) {
            let scores = sh.observe(p).unwrap().clone();
            monitor.push(p).unwrap();
            let mut want = vec![0.0; 5];
            monitor.peek(&model.predict_vec(p).unwrap(), &mut want).unwrap();
            prop_assert_eq!(&scores.robustness, &want);
            prop_assert!(scores.mask.iter().any(|&m| m), "the mask is never empty");
            let best = want.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            prop_assert_eq!(scores.dead_end, best < margin);
            if mode.mode == Mode::Hcd && !scores.dead_end {
                for (m, r) in scores.mask.iter().zip(&want) {
                    prop_assert_eq!(*m, *r >= margin);
                }
            }
            let step = sh.act(a).unwrap();
            prop_assert!(scores.mask[step.action], "executed {} outside {:?}", step.action, scores.mask);
            prop_assert_eq!(step.masked, !scores.mask[a]);
            prop_assert_eq!(step.intervened, step.masked);
        }
    }

    #[test]
    fn decide_is_the_decoder(mode in mode(), p in pose(), z in prop::collection::vec(-3.0..3.0f64, 5), u in prop::array::uniform3(0.0..1.0f64)) {
        let mut sh = shield(mode, 0.05, true);
        let r = sh.observe(&p).unwrap().robustness.clone();
        // the first state: only `end`'s predicted pose (the current one) was visited, and `end` is kept
        let params = Params { margin: 0.05, in_place: &[2, 3, 4], keep: &[4], visits: &[0.0, 0.0, 0.0, 0.0, 1.0], ..Params::default() };
        for selection in [Selection::Greedy, Selection::Uniforms(u)] {
            let again = match selection { Selection::Greedy => Selection::Greedy, _ => Selection::Uniforms(u) };
            let want = decode(&z, &r, mode, &params, again).unwrap();
            let got = sh.decide(&z, selection).unwrap();
            prop_assert_eq!((got.action, got.agent_action, got.intervened, got.dead_end), (want.action, want.agent_action, want.intervened, want.dead_end));
            prop_assert_eq!(&got.probs, &want.probs);
            // a decided action is executed as decided
            prop_assert_eq!(sh.act(got.action).unwrap(), got);
        }
    }
}

#[test]
fn enforce_false_executes_masked_actions_and_says_so() {
    let mut sh = shield(Mode::Hcd, 0.0, false);
    let scores = sh.observe(&[0.0, 0.0, 0.0]).unwrap().clone();
    assert!(!scores.mask[0], "move_ahead enters the hazard");
    let step = sh.act(0).unwrap();
    assert_eq!((step.action, step.masked, step.intervened, step.enforced), (0, true, false, false));
    let step = sh.decide(&[5.0, 0.0, 0.0, 0.0, 0.0], Selection::Greedy).unwrap();
    assert_eq!((step.action, step.agent_action, step.masked, step.intervened), (0, 0, true, false));
}

#[test]
fn the_fallback_prefers_the_configured_action_when_it_is_safe() {
    let config = ShieldConfig { mode: Mode::Filter, fallback: Some(4), ..ShieldConfig::default() };
    let mut sh = Shield::new(spec(), Some(common::reference()), None, config).unwrap();
    sh.observe(&[0.0, 0.0, 0.0]).unwrap();
    assert_eq!(sh.act(0).unwrap().action, 4);
    // without a preference: the most robust in-place action, ties to the lowest index
    let mut sh = shield(Mode::Filter, 0.0, true);
    sh.observe(&[0.0, 0.0, 0.0]).unwrap();
    assert_eq!(sh.act(0).unwrap().action, 2);
}

#[test]
fn a_batch_is_its_shields() {
    let mut batch = ShieldBatch::new(shield(Mode::Hcd, 0.0, true), 2).unwrap();
    let mut singles = [shield(Mode::Hcd, 0.0, true), shield(Mode::Hcd, 0.0, true)];
    let states = [0.0, 0.0, 0.0, 0.3, 0.3, 1.0];
    batch.observe(&states, &[false, false]).unwrap();
    for (i, s) in singles.iter_mut().enumerate() {
        assert_eq!(s.observe(&states[3 * i..3 * i + 3]).unwrap(), batch.shields()[i].scores());
    }
    let z = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0];
    let steps = batch.decide(&z, Draws::Seed(7)).unwrap();
    let mut rng = safedec_core::decode::sample_rng(7);
    for (i, s) in singles.iter_mut().enumerate() {
        assert_eq!(steps[i], s.decide(&z[5 * i..5 * i + 5], Selection::Sample(&mut rng)).unwrap());
    }
    assert!(matches!(batch.observe(&states[..3], &[false, false]), Err(Error::Shape(_))));
}

#[test]
fn argument_checks() {
    let bad = [
        ShieldConfig { horizon: 0, ..ShieldConfig::default() },
        ShieldConfig { margin: f64::NAN, ..ShieldConfig::default() },
        ShieldConfig { alpha: -1.0, ..ShieldConfig::default() },
        ShieldConfig { fallback: Some(5), ..ShieldConfig::default() },
        ShieldConfig { in_place: Some(vec![9]), ..ShieldConfig::default() },
    ];
    for config in bad {
        assert!(Shield::new(spec(), Some(common::reference()), None, config.clone()).is_err(), "{config:?}");
    }
    assert!(matches!(Shield::new(spec(), None, None, ShieldConfig::default()), Err(Error::InvalidArgument(_))));
    assert!(matches!(Shield::new(spec(), Some(common::reference()), Some(3), ShieldConfig::default()), Err(Error::InvalidArgument(_))));
    let mut sh = shield(Mode::Hcd, 0.0, true);
    assert!(matches!(sh.act(0), Err(Error::InvalidArgument(m)) if m.contains("call observe")));
    assert!(matches!(sh.observe(&[f64::NAN, 0.0, 0.0]), Err(Error::NonFinite(_))));
    sh.observe(&[0.0, 0.0, 0.0]).unwrap();
    assert!(matches!(sh.decide(&[0.0; 4], Selection::Greedy), Err(Error::Shape(_))));
    assert!(matches!(sh.act(5), Err(Error::InvalidArgument(_))));
}

fn allowed_mask() -> impl Strategy<Value = Vec<bool>> {
    prop::collection::vec(any::<bool>(), 5).prop_filter("the env allows some action", |m| m.iter().any(|&a| a))
}

proptest! {
    /// The env's own mask (`restrict`) is ANDed with the mode's: a forbidden action is never
    /// in the mask, never executed by `act` (the fallback included), never drawn by `decide`.
    #[test]
    fn env_mask_is_anded_in_every_mode(
        mode in mode(), margin in 0.0..0.2f64, poses in prop::collection::vec(pose(), 1..10),
        masks in prop::collection::vec(allowed_mask(), 10), asked in prop::collection::vec(0usize..5, 10),
        logits in prop::collection::vec(-3.0..3.0f64, 5), seed in any::<u64>(),
    ) {
        let mut sh = shield(mode, margin, true);
        let mut free = shield(mode, margin, true); // the same shield without the env's mask
        for ((p, allowed), &a) in poses.iter().zip(&masks).zip(&asked) {
            sh.commit(p).unwrap();
            sh.restrict(allowed).unwrap();
            let scores = sh.score(p).unwrap().clone();
            let unrestricted = free.observe(p).unwrap().clone();
            prop_assert_eq!(&scores.robustness, &unrestricted.robustness, "the robustness is reported as predicted");
            for (i, (&m, &ok)) in scores.mask.iter().zip(allowed).enumerate() {
                prop_assert!(!m || ok, "action {} is forbidden by the env but in the mask", i);
                if mode == Mode::Hcd.into() && !scores.dead_end && ok {
                    prop_assert_eq!(m, unrestricted.robustness[i] >= margin);
                }
            }
            prop_assert!(scores.mask.iter().any(|&m| m));
            let d = sh.decide(&logits, Selection::Sample(&mut safedec_core::decode::sample_rng(seed))).unwrap();
            prop_assert!(allowed[d.action] && allowed[d.agent_action], "decide drew a forbidden action");
            let step = sh.act(a).unwrap();
            prop_assert!(allowed[step.action], "act executed the forbidden action {}", step.action);
            free.act(a).unwrap();
        }
    }
}

#[test]
fn restrict_checks_its_mask_and_a_commit_lifts_it() {
    let mut sh = shield(Mode::Unconstrained, 0.0, true);
    sh.commit(&[0.0, 0.0, 0.0]).unwrap();
    assert!(matches!(sh.restrict(&[true, false]), Err(Error::Shape(_))));
    assert!(matches!(sh.restrict(&[false; 5]), Err(Error::InvalidArgument(_))));
    sh.restrict(&[false, true, true, true, true]).unwrap();
    assert!(!sh.score(&[0.0, 0.0, 0.0]).unwrap().mask[0]);
    assert_eq!(sh.act(0).unwrap().action == 0, false);
    assert!(sh.observe(&[0.0, 0.0, 0.0]).unwrap().mask[0], "the next state is not restricted");
}

#[test]
fn batch_observe_with_candidates_and_indices_equals_single_shields() {
    let config = ShieldConfig { mode: Mode::Hcd, ..ShieldConfig::default() };
    let single = Shield::new(spec(), None, Some(5), config).unwrap();
    let mut batch = ShieldBatch::new(single.clone(), 3).unwrap();
    let mut singles = vec![single.clone(), single.clone(), single];
    let model = common::reference();
    let poses = [[0.0, 0.0, 0.0], [0.1, 0.2, 0.5], [-0.3, 0.1, 3.0]];
    let states: Vec<f64> = poses.iter().flatten().copied().collect();
    let candidates: Vec<f64> = poses.iter().flat_map(|p| model.predict_vec(p).unwrap()).collect();
    batch.observe_with(&states, Some(&candidates), &[false; 3], None, None).unwrap();
    for (s, p) in singles.iter_mut().zip(&poses) {
        s.observe_candidates(p, &model.predict_vec(p).unwrap()).unwrap();
    }
    // env 1 alone moves on, with the env forbidding action 2
    let p = [0.35, 0.0, 0.0];
    let mut allowed = vec![true; 5];
    allowed[2] = false;
    batch.observe_with(&p, Some(&model.predict_vec(&p).unwrap()), &[false], Some(&allowed), Some(&[1])).unwrap();
    singles[1].commit(&p).unwrap();
    singles[1].restrict(&allowed).unwrap();
    singles[1].score_candidates(&model.predict_vec(&p).unwrap()).unwrap();
    for (b, s) in batch.shields().iter().zip(&singles) {
        assert_eq!(b.scores(), s.scores());
        assert_eq!(b.monitor().len(), s.monitor().len());
    }
    assert!(!batch.shields()[1].scores().mask[2]);
    assert!(matches!(batch.observe_with(&p, None, &[false], None, Some(&[7])), Err(Error::InvalidArgument(_))));
}

/// The shield's safety cost is the rule of `safety_cost` applied to the upper
/// bound of the monitor's prefix robustness (the violation is certain below
/// 0), commit by commit: checked here against a separate monitor, whose
/// upper bound for this `G` spec is its prefix value.
#[test]
fn the_safety_cost_follows_the_monitors_prefix_robustness() {
    use safedec_core::safety_cost::CostRule;
    for rule in [CostRule::Onset, CostRule::Violated] {
        let config = ShieldConfig { mode: Mode::Unconstrained, cost: rule, ..ShieldConfig::default() };
        let mut shield = Shield::new(spec(), Some(common::reference()), None, config).unwrap();
        let mut monitor = Monitor::new(spec());
        // into the hazard (x = 0.5) and out again: G never recovers, so one onset
        let xs = [-0.5, 0.0, 0.4, 0.5, 0.45, 1.2];
        let (mut before, mut depth_before, mut cost_sum, mut depth_sum) = (None::<f64>, 0.0_f64, 0.0, 0.0);
        for &x in &xs {
            shield.observe(&[x, 0.0, 0.0]).unwrap();
            let p = monitor.push(&[x, 0.0, 0.0]).unwrap();
            assert_eq!(monitor.upper_bound().unwrap(), p);
            let c = shield.step_cost();
            let depth = if p < 0.0 { -p } else { 0.0 };
            let (want_cost, want_depth) = match before {
                None => (0.0, 0.0), // the reset state carries no cost
                Some(prev) => {
                    let cost = if p < 0.0 && (prev >= 0.0 || rule == CostRule::Violated) { 1.0 } else { 0.0 };
                    (cost, (depth - depth_before).max(0.0))
                }
            };
            assert_eq!((c.cost, c.robustness), (want_cost, want_depth), "{rule:?} at x = {x}");
            cost_sum += want_cost;
            depth_sum += want_depth;
            before = Some(p);
            depth_before = depth;
        }
        let e = shield.episode();
        assert_eq!((e.cost, e.cost_robustness), (cost_sum, depth_sum));
        assert!(e.cost >= 1.0);
        // a snapshot carries the counts and the cost into another shield
        let mut other = Shield::new(spec(), Some(common::reference()), None, shield.config().clone()).unwrap();
        other.restore(&shield.state()).unwrap();
        assert_eq!(other.episode(), shield.episode());
        let mut damaged = shield.state();
        damaged.safety = vec![1.0, 2.0];
        shield.reset();
        assert_eq!(shield.episode(), Default::default());
        assert!(other.restore(&damaged).is_err());
    }
}
