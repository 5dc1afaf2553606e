//! The Shield: its scores are the monitor's peeks, its decisions are the
//! decoder's, `act` never lets through an action outside the mask while
//! enforcing, the batch equals single shields, and the argument checks.

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::{decode, Draws, Mode, Params, Selection};
use safedec_core::dynamics::Unicycle;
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

fn shield(mode: Mode, margin: f64, enforce: bool) -> Shield {
    let config = ShieldConfig { mode, margin, enforce, ..ShieldConfig::default() };
    Shield::new(spec(), Some(Unicycle::reference()), None, config).unwrap()
}

fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![
        Just(Mode::Unconstrained),
        Just(Mode::Filter),
        Just(Mode::Hcd),
        Just(Mode::Rcd),
        Just(Mode::HcdKeep),
        Just(Mode::HcdNovel),
        Just(Mode::RcdBounded)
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
        let model = Unicycle::reference();
        for (p, &a) in poses.iter().zip(&asked) {
            let scores = sh.observe(p).unwrap().clone();
            monitor.push(p).unwrap();
            let mut want = vec![0.0; 5];
            monitor.peek(&model.predict_vec(p).unwrap(), &mut want).unwrap();
            prop_assert_eq!(&scores.robustness, &want);
            prop_assert!(scores.mask.iter().any(|&m| m), "the mask is never empty");
            let best = want.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            prop_assert_eq!(scores.dead_end, best < margin);
            if mode.masks_like_hcd() && !scores.dead_end {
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
    let mut sh = Shield::new(spec(), Some(Unicycle::reference()), None, config).unwrap();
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
        assert!(Shield::new(spec(), Some(Unicycle::reference()), None, config.clone()).is_err(), "{config:?}");
    }
    assert!(matches!(Shield::new(spec(), None, None, ShieldConfig::default()), Err(Error::InvalidArgument(_))));
    assert!(matches!(Shield::new(spec(), Some(Unicycle::reference()), Some(3), ShieldConfig::default()), Err(Error::InvalidArgument(_))));
    let mut sh = shield(Mode::Hcd, 0.0, true);
    assert!(matches!(sh.act(0), Err(Error::InvalidArgument(m)) if m.contains("call observe")));
    assert!(matches!(sh.observe(&[f64::NAN, 0.0, 0.0]), Err(Error::NonFinite(_))));
    sh.observe(&[0.0, 0.0, 0.0]).unwrap();
    assert!(matches!(sh.decide(&[0.0; 4], Selection::Greedy), Err(Error::Shape(_))));
    assert!(matches!(sh.act(5), Err(Error::InvalidArgument(_))));
}
