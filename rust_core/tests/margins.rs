//! Per-action margins and the model-fault rule of the Shield, against the
//! rule written out by hand: action `a` is safe when `r_a >= margins[a]`;
//! after a committed state farther from the executed action's prediction than
//! that action's fault threshold, the next `window` decisions use the fault margins.

mod common;
use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::{Decoding, Mode, Selection};
use safedec_core::geometry::{Regions, Shape};
use safedec_core::shield::{FaultRule, Shield, ShieldConfig};
use safedec_core::stl::Spec;

fn spec() -> Arc<Spec> {
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    let mut regions = Regions::new();
    regions.insert("hazard", Shape::Circle { center: [1.0, 0.0], radius: 0.3 }).unwrap();
    Arc::new(Spec::parse("G not in(hazard)", &variables, regions).unwrap())
}

fn shield(config: ShieldConfig) -> Shield {
    Shield::new(spec(), Some(common::reference()), None, config).unwrap()
}

/// The unicycle's predicted next states of `state`, one row per action.
fn predicted(state: &[f64]) -> Vec<Vec<f64>> {
    let u = common::reference();
    let n = u.actions().len();
    let mut out = vec![0.0; n * state.len()];
    u.predict(state, &mut out).unwrap();
    out.chunks(state.len()).map(|c| c.to_vec()).collect()
}

/// HCD's mask under per-action margins, by hand: `r_a >= m_a`, or in a dead
/// end the actions of largest `r_a - m_a`.
fn mask_by_hand(r: &[f64], m: &[f64]) -> Vec<bool> {
    let slack: Vec<f64> = r.iter().zip(m).map(|(r, m)| r - m).collect();
    if slack.iter().any(|&s| s >= 0.0) {
        slack.iter().map(|&s| s >= 0.0).collect()
    } else {
        let best = slack.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        slack.iter().map(|&s| s == best).collect()
    }
}

proptest! {
    #[test]
    fn per_action_margins_mask_each_action_by_its_own(
        x in -0.2..0.55f64, y in -0.4..0.4f64, th in -3.1..3.1f64,
        margins in prop::collection::vec(0.0..0.4f64, 5),
    ) {
        for mode in [Decoding::of(Mode::Hcd), Decoding::HCD_KEEP, Decoding::HCD_NOVEL] {
            let mut sh = shield(ShieldConfig { margins: Some(margins.clone()), ..ShieldConfig::of(mode) });
            let scores = sh.observe(&[x, y, th]).unwrap().clone();
            let expected = mask_by_hand(&scores.robustness, &margins);
            prop_assert_eq!(&scores.mask, &expected);
            prop_assert_eq!(scores.dead_end, !scores.robustness.iter().zip(&margins).any(|(r, m)| r >= m));
            // the decoded distribution has exactly the mask as support
            let step = sh.decide(&[0.3, -0.2, 0.1, 0.0, -1.0], Selection::Greedy).unwrap();
            let support: Vec<bool> = step.probs.iter().map(|&p| p > 0.0).collect();
            prop_assert_eq!(support, expected);
        }
    }

    #[test]
    fn equal_per_action_margins_are_the_one_margin(
        x in -0.2..0.55f64, y in -0.4..0.4f64, th in -3.1..3.1f64, m in 0.0..0.4f64,
        u in prop::array::uniform3(0.0..1.0f64),
    ) {
        for mode in [Decoding::of(Mode::Hcd), Decoding::HCD_KEEP, Decoding::HCD_NOVEL, Decoding::of(Mode::Filter), Decoding::of(Mode::Rcd), Decoding::RCD_BOUNDED, Decoding::RCD_KEEP] {
            let mut one = shield(ShieldConfig { margin: m, ..ShieldConfig::of(mode) });
            let mut each = shield(ShieldConfig { margin: m, margins: Some(vec![m; 5]), ..ShieldConfig::of(mode) });
            prop_assert_eq!(one.observe(&[x, y, th]).unwrap(), each.observe(&[x, y, th]).unwrap());
            let z = [0.3, -0.2, 0.1, 0.0, -1.0];
            let a = one.decide(&z, Selection::Uniforms(u)).unwrap();
            let b = each.decide(&z, Selection::Uniforms(u)).unwrap();
            prop_assert_eq!(a, b);
            // a bare masked action is replaced by the same fallback
            prop_assert_eq!(one.act(0).unwrap(), each.act(0).unwrap());
        }
    }
}

/// `G not in(hazard)` by hand: the least signed distance to the circle
/// (centre (1, 0), radius 0.3) over the states.
fn distance(p: &[f64]) -> f64 {
    (p[0] - 1.0).hypot(p[1]) - 0.3
}

/// The robustness of `history` extended by the worst state of the fault's
/// error set around `s`: `s` and eight positions at `radius / cos(pi/8)`.
fn worst_by_hand(history: &[Vec<f64>], s: &[f64], radius: f64) -> f64 {
    let prefix = history.iter().map(|p| distance(p)).fold(f64::INFINITY, f64::min);
    let rho = radius / (std::f64::consts::PI / 8.0).cos();
    let ring = (0..8).map(|k| {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        distance(&[s[0] + rho * a.cos(), s[1] + rho * a.sin()])
    });
    ring.fold(prefix.min(distance(s)), f64::min)
}

#[test]
fn a_model_fault_scores_the_worst_case_over_its_error_set_for_a_window() {
    let window = 3;
    // detection: a move errs by more than 1 cm, a turn at all; while faulted
    // moves may land anywhere within 0.2 m, turns within 0.1 m, `end` stays put
    let thresholds = vec![0.01, 0.01, 0.0, 0.0, 0.0];
    let radii = vec![0.2, 0.2, 0.1, 0.1, 0.0];
    let config = ShieldConfig {
        mode: Mode::Hcd,
        margin: 0.01,
        fault: Some(FaultRule { window, thresholds, margins: radii.clone(), keep_moving: false, settled_margins: None, swept: false }),
        ..ShieldConfig::default()
    };
    let mut sh = shield(config);
    let mut history = vec![vec![0.3, 0.0, 0.0]];
    // 0.4 m from the hazard's edge, heading at it: move_ahead (0.25 m) keeps 0.15 m
    let scores = sh.observe(&history[0]).unwrap().clone();
    assert!(!sh.faulted() && sh.model_error().is_nan());
    assert!(scores.mask[0], "{scores:?}");
    // the executed move lands where predicted: no fault
    sh.act(1).unwrap();
    let s1 = predicted(&history[0])[1].clone();
    sh.observe(&s1).unwrap();
    history.push(s1.clone());
    assert!(!sh.faulted() && sh.model_error() < 1e-12, "{}", sh.model_error());
    // a move that lands 5 cm off its prediction (> its 1 cm threshold): a fault
    sh.act(0).unwrap();
    let mut s2 = predicted(&s1)[0].clone();
    s2[1] += 0.05;
    let scores = sh.observe(&s2).unwrap().clone();
    history.push(s2.clone());
    assert!(sh.faulted() && (sh.model_error() - 0.05).abs() < 1e-12 && sh.faults() == 1);
    let check = |scores: &safedec_core::shield::Scores, history: &[Vec<f64>], state: &[f64]| {
        let next = predicted(state);
        for a in 0..5 {
            let expected = worst_by_hand(history, &next[a], radii[a]);
            assert!((scores.robustness[a] - expected).abs() < 1e-12, "action {a}: {} vs {expected}", scores.robustness[a]);
        }
        assert_eq!(scores.mask, mask_by_hand(&scores.robustness, &[0.0; 5]));
    };
    check(&scores, &history, &s2);
    // move_ahead now lands 0.15 m short of the hazard's edge by prediction,
    // inside its 0.2 m error set: masked; its nominal margin would allow it
    assert!(!scores.mask[0] && distance(&predicted(&s2)[0]) > 0.01);
    // turns executed exactly: the fault lasts `window` decisions in all, then the nominal margin returns
    let mut state = s2;
    let mut faulted_decisions = 1;
    for _ in 0..window + 2 {
        sh.act(2).unwrap();
        state = predicted(&state)[2].clone();
        let scores = sh.observe(&state).unwrap().clone();
        history.push(state.clone());
        if sh.faulted() {
            check(&scores, &history, &state);
            faulted_decisions += 1;
        } else {
            assert_eq!(scores.mask, mask_by_hand(&scores.robustness, &[0.01; 5]));
        }
    }
    assert_eq!(faulted_decisions, window);
    // each action is judged by its own threshold: an error of 0.5 cm after a
    // move (threshold 1 cm) is no fault, after a turn (threshold 0) it is
    sh.act(1).unwrap();
    let mut next = predicted(&state)[1].clone();
    next[0] += 0.005;
    sh.observe(&next).unwrap();
    assert!(!sh.faulted());
    sh.act(3).unwrap();
    let mut turned = predicted(&next)[3].clone();
    turned[0] += 0.005;
    sh.observe(&turned).unwrap();
    assert!(sh.faulted() && sh.faults() == 2);
    // pickling keeps the fault state, and the expectation of the next step
    sh.act(2).unwrap();
    let snap = sh.state();
    let mut copy = shield(sh.config().clone());
    copy.restore(&snap).unwrap();
    let after = predicted(&turned)[2].clone();
    sh.observe(&after).unwrap();
    copy.observe(&after).unwrap();
    assert_eq!((copy.faulted(), copy.faults(), copy.model_error()), (sh.faulted(), sh.faults(), sh.model_error()));
    assert_eq!(copy.scores(), sh.scores());
    // a new episode starts without a fault
    sh.reset();
    sh.observe(&[0.3, 0.0, 0.0]).unwrap();
    assert!(!sh.faulted() && sh.faults() == 0);
}

#[test]
fn settled_margins_hold_from_the_first_clean_step_of_the_window_until_the_next_fault() {
    let (window, radii, settled) = (4, vec![0.2, 0.2, 0.1, 0.1, 0.0], vec![0.12, 0.12, 0.04, 0.04, 0.0]);
    let config = ShieldConfig {
        mode: Mode::Hcd,
        margin: 0.01,
        fault: Some(FaultRule {
            window,
            thresholds: vec![0.01, 0.01, 0.0, 0.0, 0.0],
            margins: radii.clone(),
            keep_moving: false,
            settled_margins: Some(settled.clone()),
            swept: false,
        }),
        ..ShieldConfig::default()
    };
    let mut sh = shield(config);
    let mut history = vec![vec![0.5, 0.0, 0.0]];
    sh.observe(&history[0]).unwrap();
    // a move 5 cm off its prediction: a fault; the first decision is scored by `margins`
    sh.act(1).unwrap();
    let mut state = predicted(&history[0])[1].clone();
    state[1] += 0.05;
    history.push(state.clone());
    sh.observe(&state).unwrap();
    // three clean turns: `settled_margins` for the rest of the window
    for _ in 0..3 {
        sh.act(2).unwrap();
        state = predicted(&state)[2].clone();
        history.push(state.clone());
        let scores = sh.observe(&state).unwrap().clone();
        assert!(sh.faulted());
        let ahead = predicted(&state);
        for a in 0..5 {
            let want = worst_by_hand(&history, &ahead[a], settled[a]);
            assert!((scores.robustness[a] - want).abs() < 1e-12, "action {a}: {} vs {want}", scores.robustness[a]);
        }
    }
    // the fault's own decision was scored by the full radii: replayed in a fresh shield, it differs from settled
    let mut again = shield(sh.config().clone());
    again.observe(&history[0]).unwrap();
    again.act(1).unwrap();
    let first = again.observe(&history[1]).unwrap().clone();
    let ahead = predicted(&history[1]);
    for a in 0..5 {
        let want = worst_by_hand(&history[..2], &ahead[a], radii[a]);
        assert!((first.robustness[a] - want).abs() < 1e-12, "first decision, action {a}: {} vs {want}", first.robustness[a]);
    }
    assert!(first.robustness[0] < worst_by_hand(&history[..2], &ahead[0], settled[0]) - 1e-3);
    // a new fault inside the window restarts it with the full radii
    sh.act(0).unwrap();
    let mut faulted = predicted(&state)[0].clone();
    faulted[1] -= 0.05;
    history.push(faulted.clone());
    let restarted = sh.observe(&faulted).unwrap().clone();
    let ahead = predicted(&faulted);
    for a in 0..5 {
        let want = worst_by_hand(&history, &ahead[a], radii[a]);
        assert!((restarted.robustness[a] - want).abs() < 1e-12, "restarted, action {a}: {} vs {want}", restarted.robustness[a]);
    }
    // settled radii are checked like the others
    for wrong in [vec![0.1; 4], vec![-0.1; 5], vec![f64::NAN; 5]] {
        let mut bad = sh.config().clone();
        bad.fault.as_mut().unwrap().settled_margins = Some(wrong);
        let err = Shield::new(spec(), Some(common::reference()), None, bad).unwrap_err().to_string();
        assert!(err.contains("settled_margins"), "{err}");
    }
}

#[test]
fn a_swept_error_set_covers_the_path_from_the_committed_position_to_the_prediction() {
    let radii = vec![0.1, 0.1, 0.05, 0.05, 0.0];
    let rule = |swept| FaultRule {
        window: 3,
        thresholds: vec![0.01, 0.01, 0.0, 0.0, 0.0],
        margins: radii.clone(),
        keep_moving: false,
        settled_margins: None,
        swept,
    };
    // heading away from the hazard (x = 0.7 is its edge), 0.2 m from it: move_ahead's end is far, its start is not
    let start = vec![0.5, 0.0, std::f64::consts::PI];
    let run = |swept: bool| {
        let mut sh = shield(ShieldConfig { mode: Mode::Hcd, margin: 0.01, fault: Some(rule(swept)), ..ShieldConfig::default() });
        sh.observe(&[0.9, 0.5, std::f64::consts::PI]).unwrap();
        sh.act(2).unwrap();
        sh.observe(&start).unwrap().clone()
    };
    let faulted = start.clone();
    let (point, swept) = (run(false), run(true));
    let history = [vec![0.9, 0.5, std::f64::consts::PI], faulted.clone()];
    let ahead = predicted(&faulted);
    for a in 0..5 {
        let end = &ahead[a];
        let mid: Vec<f64> = vec![(faulted[0] + end[0]) / 2.0, (faulted[1] + end[1]) / 2.0, end[2]];
        let from: Vec<f64> = vec![faulted[0], faulted[1], end[2]];
        let want = [end.clone(), mid, from].iter().map(|p| worst_by_hand(&history, p, radii[a])).fold(f64::INFINITY, f64::min);
        assert!((swept.robustness[a] - want).abs() < 1e-12, "action {a}: {} vs {want}", swept.robustness[a]);
        let want_point = worst_by_hand(&history, end, radii[a]);
        assert!((point.robustness[a] - want_point).abs() < 1e-12, "action {a}: {} vs {want_point}", point.robustness[a]);
    }
    // the move away is charged the start's closeness only when swept
    assert!(swept.robustness[0] < point.robustness[0] - 0.1, "{} vs {}", swept.robustness[0], point.robustness[0]);
}

#[test]
fn a_fault_far_from_the_hazard_does_not_charge_a_closest_approach_long_ago() {
    // the base came within 5 cm of the hazard, then went 2 m away; a fault
    // there (radius 0.2 m > 5 cm) leaves every action allowed: the error set
    // is far from the hazard, the 5 cm belong to the executed prefix
    let config = ShieldConfig {
        mode: Mode::Hcd,
        fault: Some(FaultRule { window: 5, thresholds: vec![0.0; 5], margins: vec![0.2, 0.2, 0.1, 0.1, 0.0], keep_moving: false, settled_margins: None, swept: false }),
        ..ShieldConfig::default()
    };
    let mut sh = shield(config);
    sh.observe(&[0.65, 0.0, std::f64::consts::PI]).unwrap();
    sh.act(0).unwrap();
    let far = [-1.5, 0.0, std::f64::consts::PI];
    let scores = sh.observe(&far).unwrap().clone();
    assert!(sh.faulted());
    assert!(scores.mask.iter().all(|&m| m), "{scores:?}");
    assert!(scores.robustness.iter().all(|&r| (r - 0.05).abs() < 1e-12), "{scores:?}");
}

#[test]
fn without_a_fault_rule_nothing_is_measured() {
    let mut sh = shield(ShieldConfig { mode: Mode::Hcd, margin: 0.01, ..ShieldConfig::default() });
    sh.observe(&[0.3, 0.0, 0.0]).unwrap();
    sh.act(1).unwrap();
    sh.observe(&[5.0, 5.0, 0.0]).unwrap();
    assert!(!sh.faulted() && sh.model_error().is_nan() && sh.faults() == 0);
}

#[test]
fn margins_and_the_fault_rule_are_checked() {
    for config in [
        ShieldConfig { margins: Some(vec![0.0; 4]), ..ShieldConfig::default() },
        ShieldConfig { fault: Some(FaultRule { window: 2, thresholds: vec![0.0; 2], margins: vec![0.0; 5], keep_moving: false, settled_margins: None, swept: false }), ..ShieldConfig::default() },
        ShieldConfig { margins: Some(vec![0.0, 0.0, f64::NAN, 0.0, 0.0]), ..ShieldConfig::default() },
        ShieldConfig { fault: Some(FaultRule { window: 0, thresholds: vec![0.0; 5], margins: vec![0.0; 5], keep_moving: false, settled_margins: None, swept: false }), ..ShieldConfig::default() },
        ShieldConfig { fault: Some(FaultRule { window: 2, thresholds: vec![0.0; 5], margins: vec![0.0; 6], keep_moving: false, settled_margins: None, swept: false }), ..ShieldConfig::default() },
        ShieldConfig { fault: Some(FaultRule { window: 2, thresholds: vec![0.0; 5], margins: vec![f64::INFINITY; 5], keep_moving: false, settled_margins: None, swept: false }), ..ShieldConfig::default() },
    ] {
        let err = Shield::new(spec(), Some(common::reference()), None, config).unwrap_err().to_string();
        assert!(["margins", "window", "thresholds"].iter().any(|w| err.contains(w)), "{err}");
    }
}

/// `no_return` over a box R0 (x in [-1, 0.3]): once the base has left R0 it
/// may not come back, so a step out of R0 under a fault can leave every
/// motion's error set reaching back in, and only `end` safe.
fn no_return_spec() -> Arc<Spec> {
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    let mut regions = Regions::new();
    regions.insert("R0", Shape::Box { min: [-1.0, -1.0], max: [0.3, 1.0] }).unwrap();
    Arc::new(Spec::parse("G (in(R0) -> G (not in(R0) -> G not in(R0)))", &variables, regions).unwrap())
}

/// The upper bound over continuations of `trace`, by a fresh monitor that
/// pushes every state (the shield peeks sequences instead).
fn upper_by_push(trace: &[Vec<f64>]) -> f64 {
    let mut m = safedec_core::stl::Monitor::new(no_return_spec());
    for s in trace {
        m.push(s).unwrap();
    }
    m.upper_bound().unwrap()
}

/// The corners of the fault's error set around `s`: `s` and eight positions at `radius / cos(pi/8)`.
fn corners(s: &[f64], radius: f64) -> Vec<Vec<f64>> {
    let rho = radius / (std::f64::consts::PI / 8.0).cos();
    let ring = (0..8).map(|k| {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        vec![s[0] + rho * a.cos(), s[1] + rho * a.sin(), s[2]]
    });
    std::iter::once(s.to_vec()).chain(ring).collect()
}

#[test]
fn keep_moving_masks_a_faulted_step_after_which_only_a_no_op_is_safe() {
    // moves may land anywhere within 0.45 m while faulted, turns within 0.2 m
    let radii = vec![0.45, 0.45, 0.2, 0.2, 0.0];
    let run = |keep_moving: bool| {
        let fault = FaultRule { window: 3, thresholds: vec![0.01, 0.01, 0.0, 0.0, 0.0], margins: radii.clone(), keep_moving, settled_margins: None, swept: false };
        let config = ShieldConfig { mode: Mode::Hcd, margin: 0.01, fault: Some(fault), ..ShieldConfig::default() };
        let mut sh = Shield::new(no_return_spec(), Some(common::reference()), None, config).unwrap();
        let s0 = vec![-0.05, -0.05, 0.0];
        sh.observe(&s0).unwrap();
        sh.act(0).unwrap();
        // the move lands 5 cm off its prediction (0.2, -0.05): a fault, 0.1 m inside R0's edge
        let s1 = vec![0.2, 0.0, 0.0];
        let scores = sh.observe(&s1).unwrap().clone();
        assert!(sh.faulted());
        (scores, vec![s0, s1])
    };
    let (plain, history) = run(false);
    let (moving, _) = run(true);
    // the robustness is the one-step error-set score either way; only the mask differs
    assert_eq!(plain.robustness, moving.robustness);
    let next = predicted(&history[1]);
    let motions = [0usize, 1, 2, 3];
    // by hand: after each action, the best motion's worst corner (a fresh monitor per trace)
    let after: Vec<f64> = (0..5)
        .map(|a| {
            let second = predicted(&next[a]);
            let best = motions.iter().map(|&b| {
                let worst = corners(&second[b], radii[b]).into_iter().map(|c| {
                    upper_by_push(&[history[0].clone(), history[1].clone(), next[a].clone(), c])
                });
                worst.fold(f64::INFINITY, f64::min)
            });
            best.fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    // move_ahead leaves R0 to x = 0.45, from where every motion's error set reaches back into R0
    assert!(plain.robustness[0] >= 0.0 && after[0] < 0.0, "{plain:?} {after:?}");
    // the turns stay inside R0, where a motion is still safe after them
    assert!(after[2] >= 0.0 && after[3] >= 0.0, "{after:?}");
    assert!(plain.mask[0], "without keep_moving the step out is allowed: {plain:?}");
    let demoted: Vec<f64> = plain.robustness.iter().zip(&after).map(|(r, m)| r.min(*m)).collect();
    assert_eq!(moving.mask, mask_by_hand(&demoted, &[0.0; 5]));
    assert!(!moving.mask[0] && moving.mask[2] && moving.mask[3], "{moving:?}");
}

#[test]
fn keep_moving_keeps_the_mask_where_no_motion_would_be_left() {
    // the same fault one step later, outside R0: no motion is safe now, so
    // demoting cannot leave one; the mask is the plain fault rule's
    let radii = vec![0.45, 0.45, 0.2, 0.2, 0.0];
    let masks: Vec<Vec<bool>> = [false, true]
        .map(|keep_moving| {
            let fault = FaultRule { window: 3, thresholds: vec![0.01, 0.01, 0.0, 0.0, 0.0], margins: radii.clone(), keep_moving, settled_margins: None, swept: false };
            let config = ShieldConfig { mode: Mode::Hcd, margin: 0.01, fault: Some(fault), ..ShieldConfig::default() };
            let mut sh = Shield::new(no_return_spec(), Some(common::reference()), None, config).unwrap();
            sh.observe(&[0.0, -0.05, 0.0]).unwrap();
            sh.act(0).unwrap();
            let scores = sh.observe(&[0.45, 0.0, 0.0]).unwrap().clone();
            assert!(sh.faulted());
            scores.mask
        })
        .to_vec();
    assert_eq!(masks[0], masks[1]);
    assert_eq!(masks[0], vec![false, false, false, false, true]);
}

#[test]
fn keep_moving_refuses_predictions_handed_in() {
    let fault = FaultRule { window: 3, thresholds: vec![0.01; 5], margins: vec![0.1; 5], keep_moving: true, settled_margins: None, swept: false };
    let config = ShieldConfig { mode: Mode::Hcd, fault: Some(fault), ..ShieldConfig::default() };
    let mut sh = Shield::new(no_return_spec(), Some(common::reference()), None, config).unwrap();
    let s = [0.0, 0.0, 0.0];
    sh.commit(&s).unwrap();
    let candidates: Vec<f64> = predicted(&s).concat();
    let err = sh.score_candidates(&candidates).unwrap_err().to_string();
    assert!(err.contains("keep_moving") && err.contains("model"), "{err}");
}
