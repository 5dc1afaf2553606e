//! Set-valued dynamics: aggregates against their definitions, the outcome
//! lookahead against a brute-force AND-OR recursion over offline robustness,
//! against the one-outcome lookahead, and its budget.

mod common;
use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::decode::Mode;
use safedec_core::model::lookahead_into;
use safedec_core::model::{Dynamics, Unicycle};
use safedec_core::geometry::{Regions, Shape};
use safedec_core::model::outcomes::{lookahead_outcomes_into, Aggregate};
use safedec_core::shield::{Shield, ShieldConfig};
use safedec_core::stl::{Monitor, Spec};
use safedec_core::{Error, Result};

fn spec(text: &str) -> Arc<Spec> {
    let mut regions = Regions::new();
    regions.insert("hazard", Shape::Circle { center: [0.5, 0.0], radius: 0.3 }).unwrap();
    regions.insert("goal", Shape::Circle { center: [-0.6, 0.4], radius: 0.2 }).unwrap();
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    Arc::new(Spec::parse(text, &variables, regions).unwrap())
}

/// The unicycle with a set of additive pose perturbations (one outcome each).
struct Noisy {
    model: Unicycle,
    offsets: Vec<[f64; 3]>,
    weights: Vec<f64>,
}

impl Dynamics for Noisy {
    fn n_actions(&self) -> usize {
        self.model.n_actions()
    }
    fn state_dim(&self) -> usize {
        3
    }
    fn predict(&self, state: &[f64], out: &mut [f64]) -> Result<()> {
        self.model.predict(state, out)
    }
    fn n_outcomes(&self) -> usize {
        self.offsets.len()
    }
    fn predict_outcomes(&self, state: &[f64], out: &mut [f64], weights: &mut [f64]) -> Result<()> {
        let (na, k) = (self.n_actions(), self.offsets.len());
        let mut base = vec![0.0; na * 3];
        self.model.predict(state, &mut base)?;
        for a in 0..na {
            for (j, off) in self.offsets.iter().enumerate() {
                for c in 0..3 {
                    out[(a * k + j) * 3 + c] = base[a * 3 + c] + off[c];
                }
                weights[a * k + j] = self.weights[j];
            }
        }
        Ok(())
    }
}

/// The definition of the lower weighted quantile, by enumeration.
fn quantile_by_definition(r: &[f64], w: &[f64], q: f64) -> f64 {
    let total: f64 = w.iter().sum();
    let mut candidates: Vec<f64> = r.iter().zip(w).filter(|(_, &wi)| wi > 0.0).map(|(v, _)| *v).collect();
    candidates.sort_by(f64::total_cmp);
    for c in candidates.iter() {
        let below: f64 = r.iter().zip(w).filter(|(v, &wi)| wi > 0.0 && **v <= *c).map(|(_, wi)| wi).sum();
        if below / total >= q - 1e-12 {
            return *c;
        }
    }
    *candidates.last().unwrap()
}

/// V(path) = min(rho(prefix + path), max_a agg_k V(path + outcome)) to `depth`, by offline robustness.
fn brute(spec: &Spec, prefix: &[f64], path: &[f64], model: &Noisy, depth: usize, agg: Aggregate) -> Vec<f64> {
    let last: Vec<f64> = if path.is_empty() { prefix[prefix.len() - 3..].to_vec() } else { path[path.len() - 3..].to_vec() };
    let (na, k) = (model.n_actions(), model.n_outcomes());
    let mut out = vec![0.0; na * k * 3];
    let mut w = vec![0.0; na * k];
    model.predict_outcomes(&last, &mut out, &mut w).unwrap();
    (0..na)
        .map(|a| {
            let values: Vec<f64> = (0..k)
                .map(|j| {
                    let mut p = path.to_vec();
                    p.extend_from_slice(&out[(a * k + j) * 3..(a * k + j + 1) * 3]);
                    let trace: Vec<f64> = prefix.iter().chain(&p).copied().collect();
                    let own = spec.robustness(&trace).unwrap();
                    if depth == 1 {
                        own
                    } else {
                        let best = brute(spec, prefix, &p, model, depth - 1, agg).into_iter().fold(f64::NEG_INFINITY, f64::max);
                        own.min(best)
                    }
                })
                .collect();
            agg.combine(&values, &w[a * k..(a + 1) * k]).unwrap()
        })
        .collect()
}

fn aggregate() -> impl Strategy<Value = Aggregate> {
    prop_oneof![Just(Aggregate::Worst), Just(Aggregate::Mean), (0.0..=1.0f64).prop_map(Aggregate::Quantile)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn aggregates_follow_their_definitions(
        r in prop::collection::vec(-5.0..5.0f64, 1..8), raw in prop::collection::vec(0.0..1.0f64, 8), q in 0.0..=1.0f64,
    ) {
        let mut w: Vec<f64> = raw[..r.len()].to_vec();
        w[0] += 0.1; // at least one possible outcome
        let support: Vec<f64> = r.iter().zip(&w).filter(|(_, &wi)| wi > 0.0).map(|(v, _)| *v).collect();
        let worst = support.iter().copied().fold(f64::INFINITY, f64::min);
        prop_assert_eq!(Aggregate::Worst.combine(&r, &w).unwrap(), worst);
        prop_assert_eq!(Aggregate::Quantile(0.0).combine(&r, &w).unwrap(), worst);
        prop_assert_eq!(Aggregate::Quantile(q).combine(&r, &w).unwrap(), quantile_by_definition(&r, &w, q));
        let total: f64 = w.iter().sum();
        let mean: f64 = r.iter().zip(&w).map(|(v, wi)| v * wi).sum::<f64>() / total;
        prop_assert!((Aggregate::Mean.combine(&r, &w).unwrap() - mean).abs() < 1e-9);
    }

    #[test]
    fn outcome_lookahead_is_the_and_or_recursion(
        x in -0.3..0.3f64, y in -0.3..0.3f64, th in -3.0..3.0f64, horizon in 1usize..=3, agg in aggregate(),
        spread in 0.0..0.15f64,
    ) {
        let spec = spec("G not in(hazard) and F in(goal)");
        let model = Noisy {
            model: common::reference(),
            offsets: vec![[0.0, 0.0, 0.0], [spread, 0.0, 0.0], [0.0, -spread, 0.1]],
            weights: vec![0.5, 0.25, 0.25],
        };
        let prefix = [0.0, 0.0, 0.0, x, y, th];
        let mut monitor = Monitor::new(spec.clone());
        monitor.push(&prefix[..3]).unwrap();
        monitor.push(&prefix[3..]).unwrap();
        let mut out = vec![0.0; 5];
        // margin -inf: nothing is pruned, so the search must equal the full recursion
        let cost = lookahead_outcomes_into(&model, &prefix[3..], horizon, f64::NEG_INFINITY, agg, None,
            |s, k, r| monitor.peek_sequences(s, k, r), &mut out).unwrap();
        let expected = brute(&spec, &prefix, &[], &model, horizon, agg);
        prop_assert_eq!(&out, &expected);
        prop_assert_eq!(cost.depth, horizon);
        prop_assert_eq!(cost.sequences, (1..=horizon as u32).map(|d| 15u64.pow(d)).sum::<u64>());
        prop_assert!(!cost.truncated);
    }

    #[test]
    fn one_outcome_is_the_deterministic_lookahead(
        x in -0.3..0.3f64, y in -0.3..0.3f64, th in -3.0..3.0f64, horizon in 1usize..=3, margin in -0.2..0.2f64,
    ) {
        let spec = spec("G not in(hazard)");
        let model = common::reference();
        let mut m1 = Monitor::new(spec.clone());
        m1.push(&[x, y, th]).unwrap();
        let mut m2 = m1.clone();
        let (mut a, mut b) = (vec![0.0; 5], vec![0.0; 5]);
        lookahead_into(&model, &[x, y, th], horizon, margin, |s, k, r| m1.peek_sequences(s, k, r), &mut a).unwrap();
        lookahead_outcomes_into(&model, &[x, y, th], horizon, margin, Aggregate::Worst, None,
            |s, k, r| m2.peek_sequences(s, k, r), &mut b).unwrap();
        prop_assert_eq!(a, b);
    }
}

#[test]
fn the_budget_stops_at_the_last_level_that_fits() {
    let spec = spec("G not in(hazard)");
    let model = Noisy { model: common::reference(), offsets: vec![[0.0; 3], [0.01, 0.0, 0.0]], weights: vec![1.0, 1.0] };
    let mut monitor = Monitor::new(spec.clone());
    monitor.push(&[-1.0, 0.0, 0.0]).unwrap();
    let mut full = vec![0.0; 5];
    let mut cut = vec![0.0; 5];
    let c_full = lookahead_outcomes_into(&model, &[-1.0, 0.0, 0.0], 3, 0.0, Aggregate::Worst, None,
        |s, k, r| monitor.peek_sequences(s, k, r), &mut full).unwrap();
    assert_eq!((c_full.depth, c_full.truncated, c_full.sequences), (3, false, 10 + 100 + 1000));
    let c_cut = lookahead_outcomes_into(&model, &[-1.0, 0.0, 0.0], 3, 0.0, Aggregate::Worst, Some(200),
        |s, k, r| monitor.peek_sequences(s, k, r), &mut cut).unwrap();
    assert_eq!((c_cut.depth, c_cut.truncated, c_cut.sequences), (2, true, 110));
    let mut two = vec![0.0; 5];
    lookahead_outcomes_into(&model, &[-1.0, 0.0, 0.0], 2, 0.0, Aggregate::Worst, None,
        |s, k, r| monitor.peek_sequences(s, k, r), &mut two).unwrap();
    assert_eq!(cut, two, "a truncated search is the search to the depth it reached");
}

#[test]
fn the_shield_scores_outcomes_by_their_worst_case() {
    let spec = spec("G not in(hazard)");
    let config = ShieldConfig { mode: Mode::Hcd, ..ShieldConfig::default() };
    let mut shield = Shield::new(spec.clone(), None, Some(2), config).unwrap();
    // action 0: both outcomes safe; action 1: one outcome inside the hazard
    let outcomes = [-1.0, 0.0, 0.0, -0.9, 0.0, 0.0, -1.0, 0.0, 0.0, 0.5, 0.0, 0.0];
    let scores = shield.observe_outcomes(&[-1.0, 0.0, 0.0], &outcomes, 2, Some(&[0.5, 0.5, 0.99, 0.01])).unwrap();
    assert_eq!(scores.mask, vec![true, false]);
    let mut monitor = Monitor::new(spec);
    monitor.push(&[-1.0, 0.0, 0.0]).unwrap();
    let mut r = vec![0.0; 4];
    monitor.peek(&outcomes, &mut r).unwrap();
    assert_eq!(shield.scores().robustness, vec![r[0].min(r[1]), r[2].min(r[3])]);
    assert_eq!(shield.cost().sequences, 4);
    // weight 0 marks padding: the hazard row is not a possible outcome
    let scores = shield.observe_outcomes(&[-1.0, 0.0, 0.0], &outcomes, 2, Some(&[0.5, 0.5, 1.0, 0.0])).unwrap();
    assert_eq!(scores.mask, vec![true, true]);
    let err = shield.observe_outcomes(&[-1.0, 0.0, 0.0], &outcomes, 2, Some(&[0.5, 0.5, 0.0, 0.0])).unwrap_err();
    assert!(matches!(err, Error::InvalidArgument(m) if m.contains("action 1") && m.contains("positive weight")));
    let err = "quantile:1.5".parse::<Aggregate>().unwrap_err();
    assert!(matches!(err, Error::InvalidArgument(m) if m.contains("[0, 1]")));
}

/// x moves right: action 0 one step, action 1 one or two (chance decides).
struct Chain;

impl Dynamics for Chain {
    fn n_actions(&self) -> usize {
        2
    }
    fn state_dim(&self) -> usize {
        1
    }
    fn predict(&self, state: &[f64], out: &mut [f64]) -> Result<()> {
        out.copy_from_slice(&[state[0] + 1.0, state[0] + 1.0]);
        Ok(())
    }
    fn n_outcomes(&self) -> usize {
        2
    }
    fn predict_outcomes(&self, state: &[f64], out: &mut [f64], weights: &mut [f64]) -> Result<()> {
        let x = state[0];
        out.copy_from_slice(&[x + 1.0, x + 1.0, x + 1.0, x + 2.0]);
        weights.copy_from_slice(&[1.0, 0.0, 0.5, 0.5]);
        Ok(())
    }
}

/// Where every action violates within the horizon, the shield keeps the
/// actions that stay safe longest (the deepest shorter horizon at which one
/// does) instead of leaving every action tied at the violation; it says so
/// (`postponed_to`, a dead end).
#[test]
fn a_doomed_state_postpones_the_violation_it_cannot_rule_out() {
    let variables = vec!["x".to_string()];
    let spec = Arc::new(Spec::parse("G (x < 2.5)", &variables, Regions::new()).unwrap());
    for mode in [Mode::Hcd, Mode::Filter] {
        let config = ShieldConfig { mode, horizon: 3, ..ShieldConfig::default() };
        let mut shield = Shield::new(spec.clone(), None, Some(2), config.clone()).unwrap();
        // far from x = 2.5: nothing is doomed within 3 steps, the full horizon is scored
        shield.commit(&[-5.0]).unwrap();
        let far = shield.score_with(&Chain, &[-5.0]).unwrap().clone();
        assert_eq!(shield.cost().postponed_to, None);
        assert!(!far.dead_end && far.mask == [true, true]);
        let mut full = [0.0; 2];
        let mut monitor = Monitor::new(spec.clone());
        monitor.push(&[-5.0]).unwrap();
        lookahead_outcomes_into(&Chain, &[-5.0], 3, 0.0, Aggregate::Worst, None, |s, k, r| monitor.peek_sequences(s, k, r), &mut full).unwrap();
        assert_eq!(far.robustness, full);

        // from x = 0 every path reaches 3 within 3 steps; two steps of action 0 stay below 2.5
        let mut shield = Shield::new(spec.clone(), None, Some(2), config).unwrap();
        shield.commit(&[0.0]).unwrap();
        let s = shield.score_with(&Chain, &[0.0]).unwrap().clone();
        assert_eq!(shield.cost().postponed_to, Some(2), "{mode:?}");
        assert_eq!(s.robustness, [0.5, -0.5]);
        assert!(s.dead_end && s.mask == [true, false], "{mode:?}: {s:?}");
        let step = shield.act(1).unwrap();
        assert_eq!((step.action, step.dead_end), (0, true));
        // one step later only one step is left that action 0 can survive
        shield.commit(&[1.0]).unwrap();
        let s = shield.score_with(&Chain, &[1.0]).unwrap().clone();
        assert_eq!(shield.cost().postponed_to, Some(1));
        assert_eq!(s.mask, [true, false]);
    }
}
