//! What a shield reports: the [`Scores`] of a state, the [`Step`] it
//! decided, the [`EpisodeStats`] so far, the per-episode state a pickle
//! carries ([`ShieldState`]), and the one schema of what a wrapper publishes
//! each step ([`InfoRecord`]: `info["safedec"]`, `info["cost"]`) and at an
//! episode's end ([`EpisodeRecord`]), for single and vector wrappers alike.

use serde::{Deserialize, Serialize};

use crate::decode::NoveltySnapshot;
use crate::model::LookaheadCost;

use super::Shield;

/// The scores of the state just observed, one entry per action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    #[serde(with = "crate::floats::vec")]
    /// Robustness of the prefix extended by the action's predicted next
    /// state (with `horizon > 1`: by its best continuation).
    pub robustness: Vec<f64>,
    /// The actions the mode lets through (see the module docs).
    pub mask: Vec<bool>,
    /// RCD's bias relative to the largest, `b_i - b_max <= 0` (`-inf` for
    /// probability 0): add it to the agent's logits for RCD's distribution.
    /// Zero in the other modes.
    #[serde(with = "crate::floats::vec")]
    pub bias: Vec<f64>,
    /// No action reaches the margin.
    pub dead_end: bool,
    /// Robustness of the executed prefix.
    #[serde(with = "crate::floats")]
    pub prefix_robustness: f64,
}

impl Scores {
    pub(crate) fn unconstrained(n: usize, prefix: f64) -> Self {
        Scores {
            robustness: vec![f64::INFINITY; n],
            mask: vec![true; n],
            bias: vec![0.0; n],
            dead_end: false,
            prefix_robustness: prefix,
        }
    }
}

/// What the shield decided for one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// The action to execute.
    pub action: usize,
    /// What the agent chose: its argmax or its own draw from `softmax(z)`
    /// ([`Shield::decide`]), or the bare action given to [`Shield::act`].
    pub agent_action: usize,
    /// `action != agent_action`.
    pub intervened: bool,
    /// The agent's action was outside the mask (for [`Shield::decide`]: the
    /// mode's distribution gives it probability 0).
    pub masked: bool,
    /// The state had no action reaching the margin.
    pub dead_end: bool,
    /// Whether masked actions are replaced ([`ShieldConfig::enforce`](super::ShieldConfig::enforce)).
    pub enforced: bool,
    /// The distribution `action` was drawn from ([`Shield::decide`]: the
    /// mode's adjusted distribution; [`Shield::act`]: one-hot on `action`).
    pub probs: Vec<f64>,
}

impl Step {
    /// A free decoder's [`Verdict`](crate::decode::Verdict) with the distribution it drew from (the
    /// agent's action is masked where that distribution gives it probability 0).
    pub fn of_verdict(v: crate::decode::Verdict, probs: Vec<f64>) -> Step {
        let masked = probs[v.agent_action] == 0.0;
        Step { action: v.action, agent_action: v.agent_action, intervened: v.intervened, masked, dead_end: v.dead_end, enforced: true, probs }
    }
}

/// What the shield did over the current episode, counted by [`Shield::act`]
/// (every executed step goes through it), and the episode's safety cost
/// (summed by [`Shield::commit`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Executed steps.
    pub steps: u64,
    /// Steps whose executed action was not the agent's.
    pub interventions: u64,
    /// Steps whose agent action was outside the mask.
    pub masked: u64,
    /// Steps taken from a dead end.
    pub dead_ends: u64,
    /// The sums of the steps' safety costs ([`Shield::step_cost`]).
    #[serde(with = "crate::floats")]
    pub cost: f64,
    #[serde(with = "crate::floats")]
    pub cost_robustness: f64,
}


/// A shield's state within an episode beyond its monitor and settings:
/// what a pickle carries to continue mid-episode exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShieldState {
    /// The monitor's snapshot (the executed prefix, bounded by the spec).
    #[serde(with = "crate::floats::vec")]
    pub monitor: Vec<f64>,
    /// The last scores, if they belong to the last committed state.
    pub scores: Option<Scores>,
    /// The episode's counts.
    pub episode: EpisodeStats,
    /// The safety cost's running state.
    #[serde(with = "crate::floats::vec")]
    pub safety: Vec<f64>,
    /// The novelty term's visit counts (with `novelty`).
    pub novelty: Option<NoveltySnapshot>,
    /// The fault rule's state (with `fault`).
    pub fault: Option<super::margins::FaultState>,
}

/// The last executed step's decision (what [`Shield::act`] returned), for the record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Executed {
    pub(crate) action: usize,
    pub(crate) agent_action: usize,
    pub(crate) intervened: bool,
    pub(crate) masked: bool,
    /// The cost robustness of the step, kept across a [`Shield::reset_within_step`].
    pub(crate) cost_robustness: Option<f64>,
}

/// What a wrapper writes into a step's info dict: `safedec` (the
/// [`StepRecord`]) and, after a step (not at a reset), `cost`, the step's
/// safety cost (docs/design/cost.md).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InfoRecord {
    pub safedec: StepRecord,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
}

/// One step's record (`info["safedec"]`): the scores of the state just
/// reached, the decision that reached it (action indices shifted by the
/// action space's `start`; -1 and false before an episode's first step),
/// the step's cost robustness and what its scoring cost; at the episode's
/// end also its verdict ([`EpisodeEnd`], its fields after the others).
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub robustness: Vec<f64>,
    pub mask: Vec<bool>,
    pub prefix_robustness: f64,
    pub dead_end: bool,
    pub action: i64,
    pub agent_action: i64,
    pub intervened: bool,
    pub masked: bool,
    pub enforced: bool,
    pub cost_robustness: f64,
    pub lookahead: LookaheadRecord,
    pub end: Option<EpisodeEnd>,
}

/// Written out rather than derived with `#[serde(flatten)]`, which would
/// make every step's record a map of owned keys: the record is written
/// every step.
impl Serialize for StepRecord {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut r = s.serialize_struct("StepRecord", 11 + 3 * self.end.is_some() as usize)?;
        r.serialize_field("robustness", &self.robustness)?;
        r.serialize_field("mask", &self.mask)?;
        r.serialize_field("prefix_robustness", &self.prefix_robustness)?;
        r.serialize_field("dead_end", &self.dead_end)?;
        r.serialize_field("action", &self.action)?;
        r.serialize_field("agent_action", &self.agent_action)?;
        r.serialize_field("intervened", &self.intervened)?;
        r.serialize_field("masked", &self.masked)?;
        r.serialize_field("enforced", &self.enforced)?;
        r.serialize_field("cost_robustness", &self.cost_robustness)?;
        r.serialize_field("lookahead", &self.lookahead)?;
        if let Some(end) = &self.end {
            r.serialize_field("satisfied", &end.satisfied)?;
            r.serialize_field("trajectory_robustness", &end.trajectory_robustness)?;
            r.serialize_field("episode", &end.episode)?;
        }
        r.end()
    }
}

/// What a vector shield's `observe` returns per env: the scores of the state
/// just observed and the step's safety cost (stacked into `(B, ..)` arrays).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObservedRecord {
    pub robustness: Vec<f64>,
    pub bias: Vec<f64>,
    pub mask: Vec<bool>,
    pub dead_end: bool,
    pub prefix_robustness: f64,
    pub cost: f64,
    pub cost_robustness: f64,
}

impl Shield {
    /// This shield's [`ObservedRecord`].
    pub fn observed_record(&self) -> ObservedRecord {
        let (s, c) = (self.scores(), self.step_cost());
        ObservedRecord {
            robustness: s.robustness.clone(),
            bias: s.bias.clone(),
            mask: s.mask.clone(),
            dead_end: s.dead_end,
            prefix_robustness: s.prefix_robustness,
            cost: c.cost,
            cost_robustness: c.robustness,
        }
    }
}

/// The episode's verdict in its last step's record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeEnd {
    pub satisfied: bool,
    pub trajectory_robustness: f64,
    pub episode: EpisodeRecord,
}

/// [`LookaheadCost`] without the seconds, so the record of a seeded episode
/// is the same on every run (Gymnasium's determinism check).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LookaheadRecord {
    pub sequences: u64,
    pub predictions: u64,
    pub depth: usize,
    pub truncated: bool,
    /// 0, not None, for the full horizon: per-step infos go into buffers
    /// (Tianshou's turns None into NaN).
    pub postponed_to: usize,
}

/// [`LookaheadRecord`] with the seconds (`Shield.cost`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimedCost {
    #[serde(flatten)]
    pub cost: LookaheadRecord,
    pub seconds: f64,
}

impl EpisodeRecord {
    /// The record of an episode not begun: nothing counted, nothing
    /// violated (the empty prefix's robustness is `+inf`).
    pub fn empty() -> EpisodeRecord {
        EpisodeRecord {
            steps: 0,
            interventions: 0,
            masked: 0,
            dead_ends: 0,
            satisfied: true,
            trajectory_robustness: f64::INFINITY,
            cost: 0.0,
            cost_robustness: 0.0,
            faults: 0,
        }
    }
}

impl From<LookaheadCost> for LookaheadRecord {
    fn from(c: LookaheadCost) -> Self {
        LookaheadRecord { sequences: c.sequences, predictions: c.predictions, depth: c.depth, truncated: c.truncated, postponed_to: c.postponed_to.unwrap_or(0) }
    }
}

/// What the shield did over the episode so far (`Shield.episode`,
/// `info["safedec"]["episode"]`): the counts, the verdict of the executed
/// prefix, the summed safety costs and the fault rule's detections.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub steps: u64,
    pub interventions: u64,
    pub masked: u64,
    pub dead_ends: u64,
    pub satisfied: bool,
    pub trajectory_robustness: f64,
    pub cost: f64,
    pub cost_robustness: f64,
    /// 0 without a fault rule.
    pub faults: u64,
}

impl Shield {
    /// The record of the step just observed (see [`StepRecord`]); `finished`:
    /// the episode ended at it.
    pub fn step_record(&self, start: i64, finished: bool) -> StepRecord {
        let s = self.scores();
        let (action, agent_action, intervened, masked) = match self.executed {
            Some(e) => (e.action as i64 + start, e.agent_action as i64 + start, e.intervened, e.masked),
            None => (-1, -1, false, false),
        };
        let cost_robustness = self.executed.and_then(|e| e.cost_robustness).unwrap_or(self.step_cost().robustness);
        StepRecord {
            robustness: s.robustness.clone(),
            mask: s.mask.clone(),
            prefix_robustness: s.prefix_robustness,
            dead_end: s.dead_end,
            action,
            agent_action,
            intervened,
            masked,
            enforced: self.config().enforce,
            cost_robustness,
            lookahead: self.cost().into(),
            end: finished.then(|| EpisodeEnd {
                satisfied: self.satisfied(),
                trajectory_robustness: s.prefix_robustness,
                episode: self.episode_record(),
            }),
        }
    }

    /// [`reset`](Self::reset) within an env step that ended the episode and
    /// started the next (a vector env's same-step autoreset): the record of
    /// the new episode's first state still reports the step that ended the
    /// last one (its action and cost robustness), until the next act.
    /// `spec`: the new episode's, as [`set_spec`](Self::set_spec).
    pub fn reset_within_step(&mut self, spec: Option<std::sync::Arc<crate::stl::Spec>>) -> crate::error::Result<()> {
        let executed = self.executed.map(|e| Executed { cost_robustness: Some(self.step_cost().robustness), ..e });
        match spec {
            Some(spec) => self.set_spec(spec)?,
            None => self.reset(),
        }
        self.executed = executed;
        Ok(())
    }

    /// [`step_record`](Self::step_record) with the step's cost (`stepped`:
    /// after a step, not a reset).
    pub fn info_record(&self, start: i64, finished: bool, stepped: bool) -> InfoRecord {
        InfoRecord { safedec: self.step_record(start, finished), cost: stepped.then(|| self.step_cost().cost) }
    }

    /// What the last scoring cost, with its seconds.
    pub fn timed_cost(&self) -> TimedCost {
        TimedCost { cost: self.cost().into(), seconds: self.cost().seconds }
    }

    /// The episode so far (see [`EpisodeRecord`]).
    pub fn episode_record(&self) -> EpisodeRecord {
        let e = self.episode();
        EpisodeRecord {
            steps: e.steps,
            interventions: e.interventions,
            masked: e.masked,
            dead_ends: e.dead_ends,
            satisfied: self.satisfied(),
            trajectory_robustness: self.scores().prefix_robustness,
            cost: e.cost,
            cost_robustness: e.cost_robustness,
            faults: self.faults(),
        }
    }
}
