//! The step record is written from the shield's own state (its scores, its
//! last `act`, its cost), and a function of one action predicts, through
//! `PerAction`, what the same model predicts for every action at once.

mod common;
use std::sync::Arc;

use safedec_core::decode::Mode;
use safedec_core::geometry::{Regions, Shape};
use safedec_core::model::{ActionStep, Dynamics, PerAction, Unicycle};
use safedec_core::shield::{Prediction, Shield, ShieldConfig};
use safedec_core::stl::Spec;
use safedec_core::tree::{to_tree, Tree};

fn spec() -> Arc<Spec> {
    let mut regions = Regions::new();
    regions.insert("hazard", Shape::Circle { center: [0.5, 0.0], radius: 0.3 }).unwrap();
    let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
    Arc::new(Spec::parse("G not in(hazard)", &variables, regions).unwrap())
}

fn hcd() -> Shield {
    Shield::new(spec(), Some(common::reference()), None, ShieldConfig::of(Mode::Hcd)).unwrap()
}

#[test]
fn the_record_reports_the_scores_and_the_last_executed_step() {
    let mut shield = hcd();
    shield.observe(&[0.0, 0.0, 0.0]).unwrap();
    let fresh = shield.step_record(0, false);
    assert_eq!((fresh.action, fresh.agent_action, fresh.intervened), (-1, -1, false));
    assert_eq!(fresh.robustness, shield.scores().robustness);
    let step = shield.act(0).unwrap();
    assert!(step.masked && step.intervened);
    shield.observe(&[0.0, 0.0, 0.5]).unwrap();
    let record = shield.step_record(1, false);
    assert_eq!((record.action, record.agent_action), (step.action as i64 + 1, 1));
    assert_eq!((record.intervened, record.masked, record.enforced), (true, true, true));
    assert_eq!(record.mask, shield.scores().mask);
    assert!(record.end.is_none());
    // the verdict at the end is the executed prefix's sign
    shield.finish();
    let end = shield.step_record(0, true).end.expect("an ended episode's record has its verdict");
    assert_eq!(end.satisfied, shield.scores().prefix_robustness >= 0.0);
    assert_eq!(end.episode.steps, 1);
    assert_eq!(end.episode.interventions, 1);
    // a reset forgets the step; a reset within a step (same-step autoreset) keeps it for the record
    let mut kept = shield.clone();
    shield.reset();
    assert_eq!(shield.step_record(0, false).action, -1);
    kept.reset_within_step(None).unwrap();
    kept.observe(&[0.0, 0.0, 0.0]).unwrap();
    assert_eq!(kept.step_record(0, false).action, step.action as i64);
    assert_eq!(kept.episode_record().steps, 0);
}

#[test]
fn the_info_record_has_the_cost_only_after_a_step_and_flattens_the_verdict() {
    let mut shield = hcd();
    shield.observe(&[0.0, 0.0, 0.0]).unwrap();
    let keys = |t: Tree| match t {
        Tree::Map(entries) => entries.into_iter().map(|(k, _)| k.into_owned()).collect::<Vec<_>>(),
        other => panic!("not a map: {other:?}"),
    };
    assert_eq!(keys(to_tree(&shield.info_record(0, false, false)).unwrap()), ["safedec"]);
    assert_eq!(keys(to_tree(&shield.info_record(0, false, true)).unwrap()), ["safedec", "cost"]);
    let step_keys = keys(to_tree(&shield.step_record(0, false)).unwrap());
    assert_eq!(
        step_keys,
        ["robustness", "mask", "prefix_robustness", "dead_end", "action", "agent_action", "intervened", "masked", "enforced", "cost_robustness", "lookahead"]
    );
    shield.finish();
    let ended = keys(to_tree(&shield.step_record(0, true)).unwrap());
    assert_eq!(&ended[step_keys.len()..], ["satisfied", "trajectory_robustness", "episode"]);
}

/// The reference unicycle known one action at a time.
struct OneAtATime(Unicycle);

impl ActionStep for OneAtATime {
    fn n_actions(&self) -> usize {
        self.0.n_actions()
    }
    fn state_dim(&self) -> usize {
        self.0.state_dim()
    }
    fn step(&self, state: &[f64], action: usize, out: &mut [f64]) -> safedec_core::Result<()> {
        self.0.rollout(state, &[action], out)
    }
}

#[test]
fn a_function_of_one_action_scores_as_the_whole_model_does_at_every_horizon() {
    let model = PerAction(OneAtATime(common::reference()));
    let state = [0.1, -0.05, 0.3];
    let mut all = vec![0.0; 5 * 3];
    let mut one = vec![0.0; 5 * 3];
    common::reference().predict(&state, &mut all).unwrap();
    model.predict(&state, &mut one).unwrap();
    assert_eq!(all, one);
    for horizon in [1, 3] {
        let config = ShieldConfig { horizon, ..ShieldConfig::of(Mode::Hcd) };
        let mut native = Shield::new(spec(), Some(common::reference()), None, config.clone()).unwrap();
        let mut given = Shield::new(spec(), None, Some(5), config).unwrap();
        native.commit(&state).unwrap();
        given.commit(&state).unwrap();
        let a = native.score_from(&state, Prediction::Native).unwrap().clone();
        let b = given.score_from(&state, Prediction::Model(&model)).unwrap().clone();
        assert_eq!(a, b, "horizon {horizon}");
    }
}
