//! The decision pipeline of one environment: spec -> monitor -> predict ->
//! score -> decide, owned by one [`Shield`] so that every caller (the
//! Gymnasium wrapper, the SB3 agent, `safedec eval`, the benchmarks) turns
//! robustness into an action the same way.
//!
//! One step of an episode, in order:
//!
//! 1. [`Shield::observe`] (or [`commit`](Shield::commit) then
//!    [`score`](Shield::score)): push the executed state into the monitor and
//!    score every action's predicted next state, giving [`Scores`]: the
//!    robustness per action, the mask of actions the mode allows, the RCD
//!    bias and whether it is a dead end.
//! 2. Either [`decide`](Shield::decide) on the agent's logits (the mode's
//!    adjusted distribution, sampled or argmaxed, coupled with the agent's own
//!    draw), or [`act`](Shield::act) on a bare action an agent chose by
//!    itself. Both end in a [`Step`]: the action to execute, the agent's
//!    action, whether the shield intervened and whether the agent's action
//!    was outside the mask. An action the mode does not allow is replaced by
//!    the one fallback rule ([`fallback_action`]) unless enforcement is off.
//!
//! **The env's own mask.** An env may forbid actions itself (Taxi's
//! `info["action_mask"]`, a MiniGrid-style `action_masks()`):
//! [`restrict`](Shield::restrict) after a commit gives the actions the env
//! allows in that state, and the shield's mask is the AND of both: a
//! forbidden action is never in the mask, never the fallback and never the
//! agent's own draw in [`decide`](Shield::decide) (its logit is taken as
//! `-inf`), whatever the mode (`unconstrained` too). Its robustness is still
//! reported as predicted. Dead ends are judged over the allowed actions.
//!
//! **The mask** is the set of actions a mode lets through:
//! `unconstrained` all of them; `filter` the actions with `r >= margin` plus
//! this step's fallback; `hcd` the actions with `r >= margin`, or in a dead
//! end the least-violating ones (never empty); `rcd` the support of RCD's
//! distribution (every action, except where the bias overflows to the limit
//! that gives some actions probability 0). An action chosen by
//! [`decide`](Shield::decide) is executed as decided: it is a draw from the
//! mode's distribution under the agent's own logits.
//!
//! ```
//! use std::sync::Arc;
//! use safedec_core::decode::{Mode, Selection};
//! use safedec_core::model::{Primitive, Unicycle};
//! use safedec_core::geometry::{Regions, Shape};
//! use safedec_core::shield::{Shield, ShieldConfig};
//! use safedec_core::stl::Spec;
//!
//! let mut regions = Regions::new();
//! regions.insert("hazard", Shape::Circle { center: [0.5, 0.0], radius: 0.3 }).unwrap();
//! let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
//! let spec = Arc::new(Spec::parse("G not in(hazard)", &variables, regions).unwrap());
//! let config = ShieldConfig { mode: Mode::Hcd, ..ShieldConfig::default() };
//! let table = vec![
//!     Primitive::new("move_ahead", 0.25, 0.0, 0.0),
//!     Primitive::new("move_back", -0.25, 0.0, 0.0),
//!     Primitive::new("rotate_left", 0.0, 0.0, 30f64.to_radians()),
//!     Primitive::new("rotate_right", 0.0, 0.0, -30f64.to_radians()),
//!     Primitive::new("end", 0.0, 0.0, 0.0),
//! ];
//! let mut shield = Shield::new(spec, Some(Unicycle::new(table).unwrap()), None, config).unwrap();
//! let scores = shield.observe(&[0.0, 0.0, 0.0]).unwrap();
//! assert!(!scores.mask[0]); // move_ahead (0.25 m) would enter the hazard
//! let step = shield.act(0).unwrap(); // an agent that ignores the mask
//! assert!(step.intervened && step.masked && step.action != 0);
//! let logits = [3.0, 0.0, 0.0, 0.0, -1.0];
//! let step = shield.decide(&logits, Selection::Greedy).unwrap();
//! assert_eq!((step.agent_action, step.intervened), (0, true));
//! ```


use std::sync::Arc;

use crate::decode::{self, fallback_action, Decoding, MaskInput, Mode, Novelty, Params, Selection};
use crate::error::{Error, Result};
use crate::model::{Dynamics, LookaheadCost, Pose, Unicycle};
use crate::safety_cost::{SafetyCost, StepCost};
use crate::stl::{Monitor, Spec};

mod batch;
mod config;
mod margins;
mod record;
mod scoring;

pub use batch::ShieldBatch;
pub use config::{FaultRule, Rule, ShieldConfig, DEFAULT_KAPPA, LEGACY_NOVELTY_CELL};
pub use margins::FaultState;
pub use scoring::Prediction;
pub use record::{EpisodeEnd, EpisodeRecord, EpisodeStats, InfoRecord, LookaheadRecord, ObservedRecord, Scores, ShieldState, Step, StepRecord, TimedCost};
use record::Executed;

/// Scores of candidate sequences `(count, k, n)` under `rule`.
fn peek_rule(monitor: &mut Monitor, rule: Rule, seqs: &[f64], k: usize, out: &mut [f64]) -> Result<()> {
    match rule {
        Rule::Prefix => monitor.peek_sequences(seqs, k, out),
        Rule::Possible => monitor.peek_sequences_bound(seqs, k, true, out),
        Rule::Certain => monitor.peek_sequences_bound(seqs, k, false, out),
    }
}

/// Where a shield's candidate states come from.
#[derive(Debug, Clone)]
enum Model {
    /// The core's unicycle, predicted natively.
    Unicycle(Unicycle),
    /// The caller hands in predictions or a [`Dynamics`] at each step.
    External { n_actions: usize },
}

/// Where the pipeline is within a step.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// A fresh episode, or a state committed and not yet scored.
    Unscored,
    /// The scores belong to the last committed state; `predicted`: the
    /// candidates hold one prediction per action of it (the fault rule
    /// compares the executed one with the truth).
    Scored { predicted: bool },
    /// ... and [`Shield::decide`] chose this step (`finished`: in a finished episode).
    Decided { predicted: bool, finished: bool, step: Step },
    /// The episode ended at the last committed state: nothing is constrained.
    Finished,
}

/// The decision pipeline of one environment (see the module docs).
#[derive(Debug, Clone)]
pub struct Shield {
    monitor: Monitor,
    model: Model,
    /// The model's declared pose (the unicycle's own, or given with an external model).
    pose: Option<Pose>,
    config: ShieldConfig,
    decoding: Decoding,
    /// `config.in_place`, or the unicycle's in-place actions.
    in_place: Vec<usize>,
    /// `config.keep`, or the unicycle's no-op actions.
    keep: Vec<usize>,
    phase: Phase,
    scores: Scores,
    episode: EpisodeStats,
    safety: SafetyCost,
    /// What the last scoring cost.
    cost: LookaheadCost,
    /// The last executed step of this episode (the record's action), or
    /// the one that ended the last episode ([`reset_within_step`](Self::reset_within_step)).
    executed: Option<Executed>,
    /// Whether the budget warning was taken ([`take_budget_warning`](Self::take_budget_warning)).
    budget_warned: bool,
    /// The novelty option's visit counts of this episode.
    novelty: Option<Novelty>,
    /// The fault rule's state.
    fault: FaultState,
    candidates: Vec<f64>,
    /// 0 for the actions the env allows, `-inf` for those it forbids (all 0
    /// unless [`restrict`](Self::restrict)ed): the logits the fallback rule
    /// and RCD's bias start from.
    zeros: Vec<f64>,
    logits: Vec<f64>,
    agent_probs: Vec<f64>,
    /// `robustness - margins` per action when the margins in force differ
    /// by action ([`slacked`](Self::slacked)); decoding then compares it with 0.
    slack: Vec<f64>,
    /// Under a fault with `keep_moving`: per action, the best score a motion
    /// has after it (empty when not computed, [`score_moving`](Self::score_moving)).
    moving: Vec<f64>,
}

impl Shield {
    /// A shield over `spec`. `model`: the unicycle to predict with, or `None`
    /// with `n_actions` when predictions are handed in
    /// ([`observe_candidates`](Self::observe_candidates),
    /// [`observe_with`](Self::observe_with)); such a model declares no pose
    /// (see [`build`](Self::build)).
    pub fn new(spec: Arc<Spec>, model: Option<Unicycle>, n_actions: Option<usize>, config: ShieldConfig) -> Result<Shield> {
        Shield::build(spec, model, n_actions, None, config)
    }

    /// [`new`](Self::new) with the `pose` of an external model (the unicycle
    /// declares its own): what the novelty term and the fault rule read.
    pub fn build(spec: Arc<Spec>, model: Option<Unicycle>, n_actions: Option<usize>, pose: Option<Pose>, config: ShieldConfig) -> Result<Shield> {
        let model = match (model, n_actions) {
            (Some(u), Some(n)) if n != u.n_actions() => {
                return Err(Error::InvalidArgument(format!(
                    "the unicycle has {} actions but n_actions = {n}; give a table with one primitive per action",
                    u.n_actions()
                )))
            }
            (Some(u), _) => {
                if u.state_dim() != spec.dim() {
                    return Err(Error::Shape(format!(
                        "the unicycle's state has {} components but the spec's has {} ({}); set the unicycle's \
                         state_dim and pose_indices to the spec's variables",
                        u.state_dim(),
                        spec.dim(),
                        spec.variables().join(", ")
                    )));
                }
                Model::Unicycle(u)
            }
            (None, Some(n)) => Model::External { n_actions: n },
            (None, None) => {
                return Err(Error::InvalidArgument(
                    "a shield without a unicycle needs n_actions (its predictions are handed in)".into(),
                ))
            }
        };
        let (n, pose) = match &model {
            Model::Unicycle(u) => (u.n_actions(), Some(u.pose())),
            Model::External { n_actions } => (*n_actions, pose),
        };
        if let Some(p) = &pose {
            p.check(spec.dim())?;
        }
        config.validate(n, pose.as_ref())?;
        let spec = match config.range_list() {
            Some(r) => Arc::new(spec.with_ranges(&r)?),
            None => spec,
        };
        let in_place = match (&config.in_place, &model) {
            (Some(given), _) => given.clone(),
            (None, Model::Unicycle(u)) => u.in_place_actions(),
            (None, Model::External { .. }) => Vec::new(),
        };
        let keep = match (&config.keep, &model) {
            (Some(given), _) => given.clone(),
            (None, Model::Unicycle(u)) => u.no_op_actions(),
            (None, Model::External { .. }) => Vec::new(),
        };
        let novelty = match (&config.novelty, &pose) {
            (Some(_), Some(p)) => Some(Novelty::new(p.clone(), config.cell_sides(p)?, n)?),
            _ => None,
        };
        Ok(Shield {
            monitor: Monitor::new(spec),
            model,
            pose,
            decoding: config.decoding(),
            safety: SafetyCost::new(config.cost),
            config,
            in_place,
            keep,
            phase: Phase::Unscored,
            scores: Scores::unconstrained(n, f64::INFINITY),
            episode: EpisodeStats::default(),
            cost: LookaheadCost::default(),
            executed: None,
            budget_warned: false,
            novelty,
            fault: FaultState::default(),
            candidates: Vec::new(),
            zeros: vec![0.0; n],
            logits: vec![0.0; n],
            agent_probs: vec![0.0; n],
            slack: vec![0.0; n],
            moving: Vec::new(),
        })
    }

    pub fn n_actions(&self) -> usize {
        self.zeros.len()
    }
    pub fn config(&self) -> &ShieldConfig {
        &self.config
    }
    /// The mode and options in use.
    pub fn decoding(&self) -> Decoding {
        self.decoding
    }
    pub fn monitor(&self) -> &Monitor {
        &self.monitor
    }
    pub fn spec(&self) -> &Arc<Spec> {
        self.monitor.spec()
    }
    pub fn unicycle(&self) -> Option<&Unicycle> {
        match &self.model {
            Model::Unicycle(u) => Some(u),
            Model::External { .. } => None,
        }
    }
    /// The model's declared pose, if any.
    pub fn pose(&self) -> Option<&Pose> {
        self.pose.as_ref()
    }
    /// The fallback's candidate actions in use.
    pub fn in_place(&self) -> &[usize] {
        &self.in_place
    }
    /// The scores of the last observed state.
    pub fn scores(&self) -> &Scores {
        &self.scores
    }

    /// Whether the current decision is under a detected model fault
    /// ([`FaultRule`]): the fault margins apply.
    pub fn faulted(&self) -> bool {
        self.config.fault.is_some() && self.fault.remaining > 0
    }

    /// The position error of the model's prediction of the last executed
    /// action against the state committed after it (NaN when unknown).
    pub fn model_error(&self) -> f64 {
        self.fault.last_error
    }

    /// Model faults detected in this episode.
    pub fn faults(&self) -> u64 {
        self.fault.faults
    }

    /// Whether [`scores`](Self::scores) belong to the last committed state.
    pub fn is_scored(&self) -> bool {
        !matches!(self.phase, Phase::Unscored)
    }

    fn predicted(&self) -> bool {
        matches!(self.phase, Phase::Scored { predicted: true } | Phase::Decided { predicted: true, .. })
    }

    /// Whether decoding compares the slack over per-action margins with 0
    /// (per-action margins, or a fault) rather than the robustness with `margin`.
    fn slacked(&self) -> bool {
        matches!(self.phase, Phase::Scored { .. } | Phase::Decided { finished: false, .. }) && (self.faulted() || self.config.margins.is_some())
    }

    /// The episode's state beyond the monitor and the settings (pickling).
    pub fn state(&self) -> ShieldState {
        ShieldState {
            monitor: self.monitor.snapshot(),
            scores: self.is_scored().then(|| self.scores.clone()),
            episode: self.episode,
            safety: self.safety.snapshot().to_vec(),
            novelty: self.novelty.as_ref().map(Novelty::snapshot),
            fault: self.config.fault.as_ref().map(|_| self.fault.clone()),
        }
    }

    /// Continue from a [`state`](Self::state) of a shield with the same
    /// settings. Scores are put back as saved (the dynamics that produced them
    /// may not be at hand, e.g. a Python model).
    pub fn restore(&mut self, state: &ShieldState) -> Result<()> {
        let monitor = Monitor::restore(self.spec().clone(), &state.monitor)?;
        self.monitor = monitor;
        self.safety.restore(&state.safety)?;
        self.episode = state.episode;
        if let (Some(n), Some(snap)) = (&mut self.novelty, &state.novelty) {
            n.restore(snap)?;
        }
        self.fault = state.fault.clone().unwrap_or_default();
        self.executed = None;
        self.phase = Phase::Unscored;
        if let Some(scores) = &state.scores {
            let n = self.n_actions();
            if scores.robustness.len() != n || scores.mask.len() != n || scores.bias.len() != n {
                return Err(Error::Shape(format!("saved scores do not have {n} entries per field")));
            }
            self.scores = scores.clone();
            self.phase = Phase::Scored { predicted: false };
            self.compute_slack();
            // the novelty's per-action visits are re-predicted natively from the last state
            // (an external model's come back at the next observe)
            if let (Some(novelty), Model::Unicycle(u)) = (&mut self.novelty, &self.model) {
                if let Some(last) = novelty.last_state().map(<[f64]>::to_vec) {
                    self.candidates.resize(n * last.len(), 0.0);
                    u.predict(&last, &mut self.candidates)?;
                    novelty.predicted(&self.candidates);
                }
            }
        }
        Ok(())
    }

    /// Start a new episode (same spec); a new spec with [`set_spec`](Self::set_spec).
    pub fn reset(&mut self) {
        self.monitor.reset();
        self.scores = Scores::unconstrained(self.n_actions(), f64::INFINITY);
        self.phase = Phase::Unscored;
        self.episode = EpisodeStats::default();
        self.executed = None;
        self.safety.reset();
        if let Some(n) = &mut self.novelty {
            n.reset();
        }
        self.fault = FaultState::default();
    }

    /// What the last scoring of a step cost (sequences scored, model calls,
    /// depth reached, whether the budget cut the search, seconds).
    pub fn cost(&self) -> LookaheadCost {
        self.cost
    }

    /// What to warn of when the last scoring took longer than the config's
    /// `budget_ms` (`None` within it, or without a budget).
    pub fn over_budget(&self) -> Option<String> {
        let budget = self.config.budget_ms?;
        let c = &self.cost;
        (c.seconds * 1e3 > budget).then(|| {
            format!(
                "a step's lookahead took {:.3} ms, over the budget of {budget} ms ({} sequences scored, {} model calls, \
                 depth {}{}); lower the horizon or the outcomes per action, or set max_sequences= to prune the search \
                 (this warning is shown once per shield)",
                c.seconds * 1e3,
                c.sequences,
                c.predictions,
                c.depth,
                if c.truncated { ", truncated by max_sequences" } else { "" }
            )
        })
    }

    /// What the shield did in this episode so far.
    pub fn episode(&self) -> EpisodeStats {
        let sum = self.safety.sum();
        EpisodeStats { cost: sum.cost, cost_robustness: sum.robustness, ..self.episode }
    }

    /// Whether the executed prefix satisfies the spec so far (`prefix >= 0`).
    pub fn satisfied(&self) -> bool {
        self.scores.prefix_robustness >= 0.0
    }

    /// The safety cost of the last committed state's step (0 for the
    /// episode's first state), by [`ShieldConfig::cost`]; docs/design/cost.md.
    pub fn step_cost(&self) -> StepCost {
        self.safety.last()
    }

    /// Replace the obstacles of the shield's unicycle ([`Unicycle::set_obstacles`]).
    pub fn set_obstacles(&mut self, shapes: Vec<crate::geometry::Shape>) -> Result<()> {
        match &mut self.model {
            Model::Unicycle(u) => u.set_obstacles(shapes),
            Model::External { .. } => Err(Error::InvalidArgument(
                "this shield has no unicycle, so it has no obstacles: the model it is handed predicts contact itself".into(),
            )),
        }
    }

    /// Start a new episode under another spec (e.g. regions drawn per
    /// episode); the config's ranges are declared on it.
    pub fn set_spec(&mut self, spec: Arc<Spec>) -> Result<()> {
        if let Model::Unicycle(u) = &self.model {
            if u.state_dim() != spec.dim() {
                return Err(Error::Shape(format!(
                    "the new spec's state has {} components but the unicycle's has {}",
                    spec.dim(),
                    u.state_dim()
                )));
            }
        }
        let spec = match self.config.range_list() {
            Some(r) => Arc::new(spec.with_ranges(&r)?),
            None => spec,
        };
        self.monitor = Monitor::new(spec);
        self.reset();
        Ok(())
    }

    /// Push the executed state; returns the prefix robustness. The scores are
    /// stale until [`score`](Self::score) (or use [`observe`](Self::observe)).
    pub fn commit(&mut self, state: &[f64]) -> Result<f64> {
        let prefix = self.monitor.push(state)?;
        // the cost counts certain violations: the upper bound over continuations (docs/design/cost.md)
        self.safety.push(self.monitor.upper_bound()?);
        if let Some(n) = &mut self.novelty {
            n.visit(state);
        }
        if let (Some(rule), Some(pose)) = (&self.config.fault, &self.pose) {
            self.fault.observe(pose, state, rule.window, &rule.thresholds);
        }
        self.scores.prefix_robustness = prefix;
        self.phase = Phase::Unscored;
        self.zeros.iter_mut().for_each(|z| *z = 0.0);
        Ok(prefix)
    }

    /// The monitor's pending warning about a committed state outside the
    /// spec's declared ranges ([`Monitor::take_range_warning`]).
    pub fn take_range_warning(&mut self) -> Option<String> {
        self.monitor.take_range_warning()
    }

    /// The env allows only the actions with `allowed[a]` in the state just
    /// committed (see the module docs); call it after [`commit`](Self::commit)
    /// and before scoring (a commit lifts it).
    pub fn restrict(&mut self, allowed: &[bool]) -> Result<()> {
        let n = self.n_actions();
        if allowed.len() != n {
            return Err(Error::Shape(format!("the env's action mask has {} entries, the shield has {n} actions", allowed.len())));
        }
        if !allowed.iter().any(|&a| a) {
            return Err(Error::InvalidArgument(
                "the env's action mask allows no action: there is nothing to execute (is the mask inverted? 1 = allowed)".into(),
            ));
        }
        for (z, &a) in self.zeros.iter_mut().zip(allowed) {
            *z = if a { 0.0 } else { f64::NEG_INFINITY };
        }
        Ok(())
    }

    /// The episode ended at the last committed state: nothing is constrained
    /// any more (robustness `+inf`, every action allowed).
    pub fn finish(&mut self) {
        self.safety.finish(self.scores.prefix_robustness);
        self.zeros.iter_mut().for_each(|z| *z = 0.0);
        self.scores = Scores::unconstrained(self.n_actions(), self.scores.prefix_robustness);
        self.phase = Phase::Finished;
    }

    /// Score the actions of `state` (normally the state just committed) with
    /// the shield's unicycle.
    pub fn score(&mut self, state: &[f64]) -> Result<&Scores> {
        let n_actions = self.n_actions();
        // Moved out (not cloned) while the monitor is borrowed mutably.
        let Model::Unicycle(model) = std::mem::replace(&mut self.model, Model::External { n_actions }) else {
            return Err(Error::InvalidArgument(
                "this shield has no unicycle: hand in the predictions (observe_candidates / observe_with)".into(),
            ));
        };
        let outcome = self.score_with(&model, state).map(|_| ());
        self.model = Model::Unicycle(model);
        outcome.map(|_| &self.scores)
    }

    /// Score with a [`Dynamics`] handed in (e.g. the env simulated exactly).
    pub fn score_with(&mut self, model: &dyn Dynamics, state: &[f64]) -> Result<&Scores> {
        let n = self.n_actions();
        if model.n_actions() != n {
            return Err(Error::Shape(format!("the dynamics has {} actions, the shield {n}", model.n_actions())));
        }
        let started = std::time::Instant::now();
        let mut robustness = std::mem::take(&mut self.scores.robustness);
        robustness.resize(n, 0.0);
        let horizon = self.config.horizon;
        let mut predicted = false;
        self.moving.clear(); // only the one-step search under a fault fills it
        let outcome = self.search(model, state, horizon, &mut robustness, &mut predicted).map(|cost| self.cost = cost);
        let mut postponed = false;
        if outcome.is_ok() && horizon > 1 && self.best_allowed(&robustness) < self.config.margin {
            // No action stays above the margin for the whole horizon: rather than give up (every action tied at
            // the violation), keep the actions that stay above it longest, the deepest horizon at which one does.
            let mut shorter = vec![0.0; n];
            for h in (1..horizon).rev() {
                let c = match self.search(model, state, h, &mut shorter, &mut predicted) {
                    Ok(c) => c,
                    Err(e) => {
                        self.scores.robustness = robustness;
                        return Err(e);
                    }
                };
                self.cost.sequences += c.sequences;
                self.cost.predictions += c.predictions;
                if self.best_allowed(&shorter) >= self.config.margin {
                    robustness.copy_from_slice(&shorter);
                    self.cost.postponed_to = Some(h);
                    postponed = true;
                    break;
                }
            }
        }
        self.cost.seconds = started.elapsed().as_secs_f64();
        self.scores.robustness = robustness;
        outcome?;
        if let Some(nv) = &mut self.novelty {
            nv.predicted(&self.candidates);
        }
        self.finish_scores(predicted, postponed)
    }

    /// The largest robustness among the actions the env allows.
    fn best_allowed(&self, robustness: &[f64]) -> f64 {
        robustness.iter().zip(&self.zeros).filter(|(_, &z)| z == 0.0).map(|(&r, _)| r).fold(f64::NEG_INFINITY, f64::max)
    }

    /// [`commit`](Self::commit) then [`score`](Self::score): one call per step.
    pub fn observe(&mut self, state: &[f64]) -> Result<&Scores> {
        self.commit(state)?;
        self.score(state)
    }

    /// [`commit`](Self::commit) then [`score_with`](Self::score_with).
    pub fn observe_with(&mut self, model: &dyn Dynamics, state: &[f64]) -> Result<&Scores> {
        self.commit(state)?;
        self.score_with(model, state)
    }

    /// [`commit`](Self::commit) then [`score_candidates`](Self::score_candidates).
    pub fn observe_candidates(&mut self, state: &[f64], candidates: &[f64]) -> Result<&Scores> {
        self.commit(state)?;
        self.score_candidates(candidates)
    }

    /// `slack = robustness - margins` when the margins in force differ by
    /// action (per-action margins, or a fault: then the robustness is already
    /// the worst case over the fault's error set and is compared with 0).
    fn compute_slack(&mut self) {
        if self.faulted() {
            self.slack.clear();
            self.slack.extend_from_slice(&self.scores.robustness);
            if !self.moving.is_empty() {
                // an action after which no motion is safe counts as unsafe, unless that leaves no safe motion now
                let demoted: Vec<f64> = self.slack.iter().zip(&self.moving).map(|(&r, &m)| r.min(m)).collect();
                let motion_left = (0..demoted.len()).any(|a| demoted[a] >= 0.0 && self.zeros[a] == 0.0 && !self.keep.contains(&a));
                if motion_left {
                    self.slack = demoted;
                }
            }
        } else if let Some(m) = self.config.margins.as_deref() {
            self.slack.resize(m.len(), 0.0);
            for ((d, &r), &mi) in self.slack.iter_mut().zip(&self.scores.robustness).zip(m) {
                *d = r - mi;
            }
        }
    }

    /// What decoding compares with which margin: the slack with 0, or the
    /// robustness with the one margin.
    fn effective(&self) -> (&[f64], f64) {
        if self.slacked() {
            (&self.slack, 0.0)
        } else {
            (&self.scores.robustness, self.config.margin)
        }
    }

    /// Mask, bias and dead end from the robustness just computed, by the
    /// decoder's strategy.
    fn finish_scores(&mut self, predicted: bool, postponed: bool) -> Result<&Scores> {
        if let Some(i) = self.scores.robustness.iter().position(|v| v.is_nan()) {
            self.phase = Phase::Unscored;
            return Err(Error::NonFinite(format!(
                "the robustness of action {i} is NaN (a candidate state made the spec undefined); no decision is taken on it"
            )));
        }
        self.phase = Phase::Scored { predicted };
        self.compute_slack();
        let slacked = self.slacked();
        let zeros = &self.zeros;
        let Scores { robustness, mask, bias, dead_end, .. } = &mut self.scores;
        let (r_eff, margin): (&[f64], f64) = if slacked { (&self.slack, 0.0) } else { (robustness, self.config.margin) };
        let best = r_eff.iter().zip(zeros).filter(|(_, &z)| z == 0.0).map(|(&r, _)| r).fold(f64::NEG_INFINITY, f64::max);
        // a postponed search is a dead end at the full horizon, scored at a shorter one
        *dead_end = best < margin || postponed;
        bias.iter_mut().for_each(|b| *b = 0.0);
        let input = MaskInput {
            allowed: zeros,
            robustness,
            effective: r_eff,
            margin,
            best,
            params: Params { margin, keep: &self.keep, ..self.config.params(&self.in_place) },
        };
        self.decoding.strategy().mask(&input, mask, bias)?;
        Ok(&self.scores)
    }

    fn check_scored(&self) -> Result<()> {
        if !self.is_scored() {
            return Err(Error::InvalidArgument(
                "the shield has no scores for the current state: call observe (or commit and score) after each env step"
                    .into(),
            ));
        }
        Ok(())
    }

    /// Decode the agent's logits (A,) with the current scores under the
    /// mode (see [`decode::decode_into`] for the coupling of the agent's own
    /// draw). The decision is remembered, so [`act`](Self::act) on its action
    /// executes it as decided.
    pub fn decide(&mut self, logits: &[f64], selection: Selection<'_>) -> Result<Step> {
        self.check_scored()?;
        let n = self.n_actions();
        if logits.len() != n {
            return Err(Error::Shape(format!("logits have {} entries, the shield has {n} actions", logits.len())));
        }
        let mut probs = vec![0.0; n];
        // RCD biases the robustness itself; the other modes compare it with
        // the margins in force (per action: the slack with 0)
        let rcd = self.config.mode == Mode::Rcd;
        let slacked = self.slacked();
        let (r_eff, margin): (&[f64], f64) =
            if slacked && !rcd { (&self.slack, 0.0) } else { (&self.scores.robustness, self.config.margin) };
        let params = Params {
            margin,
            keep: &self.keep,
            visits: self.novelty.as_ref().map_or(&[][..], Novelty::visits),
            ..self.config.params(&self.in_place)
        };
        // the env's forbidden actions are not the agent's to draw either
        let restricted = self.zeros.iter().any(|&z| z != 0.0);
        let logits = if restricted {
            for ((o, &z), &b) in self.logits.iter_mut().zip(logits).zip(&self.zeros) {
                *o = z + b;
            }
            if self.logits.iter().all(|v| *v == f64::NEG_INFINITY) {
                return Err(Error::InvalidArgument(
                    "the agent's logits give probability 0 to every action the env allows".into(),
                ));
            }
            &self.logits[..]
        } else {
            logits
        };
        let v = decode::decode_into(logits, r_eff, self.decoding, &params, selection, &mut probs, &mut self.agent_probs)?;
        let step = Step {
            action: v.action,
            agent_action: v.agent_action,
            intervened: v.intervened,
            masked: probs[v.agent_action] == 0.0,
            dead_end: if rcd && slacked { self.scores.dead_end } else { v.dead_end || self.scores.dead_end },
            enforced: self.config.enforce,
            probs,
        };
        let step = if self.config.enforce { step } else { Self::unenforced(step) };
        self.phase = match self.phase {
            Phase::Scored { predicted } | Phase::Decided { predicted, finished: false, .. } => Phase::Decided { predicted, finished: false, step: step.clone() },
            _ => Phase::Decided { predicted: false, finished: true, step: step.clone() },
        };
        Ok(step)
    }

    /// With enforcement off the agent's own choice is executed.
    fn unenforced(mut step: Step) -> Step {
        step.action = step.agent_action;
        step.intervened = false;
        step.probs.iter_mut().enumerate().for_each(|(a, p)| *p = if a == step.action { 1.0 } else { 0.0 });
        step
    }

    /// The action to execute for a bare `action` the agent chose itself: the
    /// action of this step's [`decide`](Self::decide) if it is that one,
    /// else `action` if the mask allows it, else the fallback (unless
    /// enforcement is off).
    pub fn act(&mut self, action: usize) -> Result<Step> {
        self.check_scored()?;
        let n = self.n_actions();
        if action >= n {
            return Err(Error::InvalidArgument(format!("action {action} is out of range for {n} actions (0..={})", n - 1)));
        }
        let predicted = self.predicted();
        let (decided, after) = match std::mem::replace(&mut self.phase, Phase::Unscored) {
            Phase::Decided { step, finished: true, .. } => (Some(step), Phase::Finished),
            Phase::Decided { step, predicted, .. } => (Some(step), Phase::Scored { predicted }),
            other => (None, other),
        };
        self.phase = after;
        let step = match decided {
            Some(decided) if decided.action == action => decided,
            _ => self.act_bare(action),
        };
        self.fault.expected = None;
        if let (Some(_), Some(pose), true) = (&self.config.fault, &self.pose, predicted && self.candidates.len().is_multiple_of(n)) {
            let dim = self.candidates.len() / n;
            self.fault.expect(pose, step.action, &self.candidates[step.action * dim..(step.action + 1) * dim]);
        }
        self.executed = Some(Executed { action: step.action, agent_action: step.agent_action, intervened: step.intervened, masked: step.masked, cost_robustness: None });
        let e = &mut self.episode;
        e.steps += 1;
        e.interventions += step.intervened as u64;
        e.masked += step.masked as u64;
        e.dead_ends += step.dead_end as u64;
        Ok(step)
    }

    fn act_bare(&self, action: usize) -> Step {
        let n = self.n_actions();
        let s = &self.scores;
        let masked = !s.mask[action];
        let executed = if masked && self.config.enforce {
            let (r_eff, margin) = self.effective();
            fallback_action(&self.zeros, r_eff, &Params { margin, ..self.config.params(&self.in_place) })
        } else {
            action
        };
        let mut probs = vec![0.0; n];
        probs[executed] = 1.0;
        Step {
            action: executed,
            agent_action: action,
            intervened: executed != action,
            masked,
            dead_end: s.dead_end,
            enforced: self.config.enforce,
            probs,
        }
    }
}
