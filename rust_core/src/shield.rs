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
//! use safedec_core::dynamics::Unicycle;
//! use safedec_core::geometry::{Regions, Shape};
//! use safedec_core::shield::{Shield, ShieldConfig};
//! use safedec_core::stl::Spec;
//!
//! let mut regions = Regions::new();
//! regions.insert("hazard", Shape::Circle { center: [0.5, 0.0], radius: 0.3 }).unwrap();
//! let variables: Vec<String> = ["x", "y", "theta"].map(String::from).to_vec();
//! let spec = Arc::new(Spec::parse("G not in(hazard)", &variables, regions).unwrap());
//! let config = ShieldConfig { mode: Mode::Hcd, ..ShieldConfig::default() };
//! let mut shield = Shield::new(spec, Some(Unicycle::reference()), None, config).unwrap();
//! let scores = shield.observe(&[0.0, 0.0, 0.0]).unwrap();
//! assert!(!scores.mask[0]); // move_ahead (0.25 m) would enter the hazard
//! let step = shield.act(0).unwrap(); // an agent that ignores the mask
//! assert!(step.intervened && step.masked && step.action != 0);
//! let logits = [3.0, 0.0, 0.0, 0.0, -1.0];
//! let step = shield.decide(&logits, Selection::Greedy).unwrap();
//! assert_eq!((step.agent_action, step.intervened), (0, true));
//! ```

use std::collections::HashMap;
use std::sync::Arc;

use crate::decode::{self, fallback_action, sample_rng, Draws, Mode, Params, Selection};
use crate::dynamics::{Dynamics, Unicycle};
use crate::error::{Error, Result};
use crate::outcomes::{self, Aggregate, LookaheadCost};
use crate::safety_cost::{CostRule, SafetyCost, StepCost};
use crate::stl::{Monitor, Spec};

/// Which robustness of a candidate prefix decoding compares with the margin.
///
/// A prefix leaves the future open: a deadline `F[0,20] q` is not violated
/// yet at the step it starts, although its clipped prefix value is negative.
/// [`Monitor::peek_bounds`] gives the interval of the robustness over every
/// continuation; the rule picks a side of it, or the clipped value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rule {
    /// The upper bound: an action is kept while some continuation can still
    /// satisfy the spec (the default). For a pure safety spec (`G` of a
    /// state or past formula) it is the clipped value.
    #[default]
    Possible,
    /// The lower bound: an action is kept only if every continuation
    /// satisfies the spec (cautious: open obligations count as violated).
    Certain,
    /// The robustness of the prefix as if the trace ended there (windows
    /// clipped at its end), the paper's rule.
    Prefix,
}

impl Rule {
    pub fn as_str(&self) -> &'static str {
        match self {
            Rule::Possible => "possible",
            Rule::Certain => "certain",
            Rule::Prefix => "prefix",
        }
    }
}

impl std::str::FromStr for Rule {
    type Err = Error;
    fn from_str(s: &str) -> Result<Rule> {
        [Rule::Possible, Rule::Certain, Rule::Prefix].into_iter().find(|r| r.as_str() == s).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "unknown prefix rule `{s}`; allowed: \"possible\" (upper bound over continuations, the default), \
                 \"certain\" (lower bound), \"prefix\" (the clipped prefix value)"
            ))
        })
    }
}

/// Scores of candidate sequences `(count, k, n)` under `rule`.
fn peek_rule(monitor: &mut Monitor, rule: Rule, seqs: &[f64], k: usize, out: &mut [f64]) -> Result<()> {
    match rule {
        Rule::Prefix => monitor.peek_sequences(seqs, k, out),
        Rule::Possible => monitor.peek_sequences_bound(seqs, k, true, out),
        Rule::Certain => monitor.peek_sequences_bound(seqs, k, false, out),
    }
}

/// How a [`Shield`] decodes; checked once by [`ShieldConfig::validate`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShieldConfig {
    pub mode: Mode,
    /// Robustness an action needs to count as safe (finite).
    pub margin: f64,
    /// RCD's `alpha` and `beta` (finite, `>= 0`).
    pub alpha: f64,
    pub beta: f64,
    /// Steps of lookahead: 1 is the paper's rule; `H > 1` scores each action
    /// by its best `H`-step continuation ([`decode::lookahead_into`]).
    pub horizon: usize,
    /// The preferred fallback action (see [`fallback_action`]).
    pub fallback: Option<usize>,
    /// Actions that cannot violate immediately (turns, stop), the fallback's
    /// candidates; by default the unicycle's in-place actions.
    pub in_place: Option<Vec<usize>>,
    /// `false` executes actions outside the mask anyway (to measure an
    /// unshielded agent under the same monitor); every [`Step`] says so.
    pub enforce: bool,
    /// How the outcomes of a set-valued or stochastic model are combined
    /// into an action's robustness (default: the worst case).
    pub aggregate: Aggregate,
    /// The most candidate sequences one step's lookahead may score (over
    /// all outcomes and depths); a level that does not fit is not searched
    /// and [`Shield::cost`] says `truncated`. `None`: the core's limit.
    pub max_sequences: Option<usize>,
    /// Which robustness of a candidate prefix is compared with the margin.
    pub rule: Rule,
    /// The kept (terminal / no-op) actions of `hcd_keep` / `hcd_novel` /
    /// `rcd_keep` ([`decode::keep_into`], [`decode::rcd_keep_into`]); by default the unicycle's no-op actions
    /// (no translation and no turn: `end`).
    pub keep: Option<Vec<usize>>,
    /// `hcd_novel`'s (and `rcd_keep`'s) weight per visit of a predicted pose cell (`>= 0`).
    pub kappa: f64,
    /// `hcd_novel`'s pose grid: cell side in metres (x, y) and in radians
    /// (heading), both `> 0`.
    pub novelty_cell: [f64; 2],
    /// What the safety cost of a step counts ([`Shield::step_cost`]).
    pub cost: CostRule,
    /// Per-action margins (one finite value per action): action `a` counts
    /// as safe when `r_a >= margins[a]`, for models whose error differs by
    /// action (a turn in place errs far less than a move; a no-op not at
    /// all). `None`: `margin` for every action.
    pub margins: Option<Vec<f64>>,
    /// What to demand after the model was seen to be wrong ([`FaultRule`]).
    pub fault: Option<FaultRule>,
}

/// The model-fault rule: after a step whose executed action's predicted
/// position was off the true one by more than that action's threshold (the
/// margins are calibrated for a model that holds, e.g. free motion; an error
/// well beyond them means it does not hold here, e.g. the base is in
/// contact), the next `window` decisions score each action by the worst
/// case over its error set: every position within `margins[a]` of the
/// prediction (calibrated on the steps that follow such an error), compared
/// with 0. Each new fault restarts the window. One-step scoring only (the
/// unicycle at horizon 1, or candidates handed in).
/// The error is measured on the shield's own prediction of the executed
/// action (position = the first two pose components), so nothing but the
/// executed trajectory is needed.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRule {
    /// Decisions a detected fault lasts (`>= 1`).
    pub window: usize,
    /// Per action, the position error of an executed step above which it is
    /// a fault (finite).
    pub thresholds: Vec<f64>,
    /// Per action, the radius of the position error set while faulted (finite, `>= 0`).
    pub margins: Vec<f64>,
}

/// `hcd_novel`'s defaults: 15 cm x 30 deg cells (one primitive's step
/// and turn apart, so a move or a turn lands in another cell) and one unit
/// of logit per visit.
pub const DEFAULT_KAPPA: f64 = 1.0;
pub const DEFAULT_NOVELTY_CELL: [f64; 2] = [0.15, std::f64::consts::PI / 6.0];

impl Default for ShieldConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Hcd,
            margin: 0.0,
            alpha: 1.0,
            beta: 1.0,
            horizon: 1,
            fallback: None,
            in_place: None,
            enforce: true,
            aggregate: Aggregate::Worst,
            max_sequences: None,
            rule: Rule::Possible,
            keep: None,
            kappa: DEFAULT_KAPPA,
            novelty_cell: DEFAULT_NOVELTY_CELL,
            cost: CostRule::Onset,
            margins: None,
            fault: None,
        }
    }
}

impl ShieldConfig {
    /// The one place the decoding arguments are checked, for `n` actions.
    pub fn validate(&self, n: usize) -> Result<()> {
        if n == 0 {
            return Err(Error::InvalidArgument("a shield needs at least one action".into()));
        }
        if self.horizon == 0 {
            return Err(Error::InvalidArgument("horizon must be at least 1 (1 = the paper's one-step rule)".into()));
        }
        self.params(&[]).validate(n)?;
        self.aggregate.validate()?;
        if self.max_sequences == Some(0) {
            return Err(Error::InvalidArgument("max_sequences must be at least 1 (or None for the core's limit)".into()));
        }
        if let Some(in_place) = &self.in_place {
            self.params(in_place).validate(n)?;
        }
        if let Some(keep) = &self.keep {
            Params { keep, ..self.params(&[]) }.validate(n)?;
        }
        let check_margins = |what: &str, m: &[f64]| -> Result<()> {
            if m.len() != n {
                return Err(Error::Shape(format!("{what} has {} entries, expected one per action ({n})", m.len())));
            }
            match m.iter().position(|v| !v.is_finite()) {
                Some(i) => Err(Error::NonFinite(format!("{what}[{i}] = {}; margins must be finite", m[i]))),
                None => Ok(()),
            }
        };
        if let Some(m) = &self.margins {
            check_margins("margins", m)?;
        }
        if let Some(f) = &self.fault {
            if f.window == 0 {
                return Err(Error::InvalidArgument(
                    "fault window must be at least 1 decision (or no fault rule)".into(),
                ));
            }
            check_margins("fault margins", &f.margins)?;
            if let Some(i) = f.margins.iter().position(|&m| m < 0.0) {
                return Err(Error::InvalidArgument(format!("fault margins[{i}] = {}; a radius must be >= 0", f.margins[i])));
            }
            check_margins("fault thresholds", &f.thresholds)?;
        }
        if let Some(i) = self.novelty_cell.iter().position(|c| !(c.is_finite() && *c > 0.0)) {
            let what = ["x/y side (metres)", "heading side (radians)"][i];
            return Err(Error::InvalidArgument(format!(
                "novelty_cell {what} = {}; it must be a finite number > 0",
                self.novelty_cell[i]
            )));
        }
        Ok(())
    }

    fn params<'a>(&self, in_place: &'a [usize]) -> Params<'a> {
        Params {
            alpha: self.alpha,
            beta: self.beta,
            margin: self.margin,
            fallback: self.fallback,
            in_place,
            keep: &[],
            kappa: self.kappa,
            visits: &[],
            demoted: &[],
        }
    }
}

/// The scores of the state just observed, one entry per action.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    /// Robustness of the prefix extended by the action's predicted next
    /// state (with `horizon > 1`: by its best continuation).
    pub robustness: Vec<f64>,
    /// The actions the mode lets through (see the module docs).
    pub mask: Vec<bool>,
    /// RCD's bias relative to the largest, `b_i - b_max <= 0` (`-inf` for
    /// probability 0): add it to the agent's logits for RCD's distribution.
    /// Zero in the other modes.
    pub bias: Vec<f64>,
    /// No action reaches the margin.
    pub dead_end: bool,
    /// Robustness of the executed prefix.
    pub prefix_robustness: f64,
}

impl Scores {
    fn unconstrained(n: usize, prefix: f64) -> Self {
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
#[derive(Debug, Clone, PartialEq)]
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
    /// Whether masked actions are replaced ([`ShieldConfig::enforce`]).
    pub enforced: bool,
    /// The distribution `action` was drawn from ([`Shield::decide`]: the
    /// mode's adjusted distribution; [`Shield::act`]: one-hot on `action`).
    pub probs: Vec<f64>,
}

/// What the shield did over the current episode, counted by [`Shield::act`]
/// (every executed step goes through it), and the episode's safety cost
/// (summed by [`Shield::commit`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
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
    pub cost: f64,
    pub cost_robustness: f64,
}

/// Where a shield's candidate states come from.
#[derive(Debug, Clone)]
enum Model {
    /// The core's unicycle, predicted natively.
    Unicycle(Unicycle),
    /// The caller hands in predictions or a [`Dynamics`] at each step.
    External { n_actions: usize },
}

/// The decision pipeline of one environment (see the module docs).
#[derive(Debug, Clone)]
pub struct Shield {
    monitor: Monitor,
    model: Model,
    config: ShieldConfig,
    /// `config.in_place`, or the unicycle's in-place actions.
    in_place: Vec<usize>,
    scores: Scores,
    /// Whether `scores` belong to the last committed state.
    scored: bool,
    /// The last [`Shield::decide`] of this step, executed as decided by
    /// [`Shield::act`].
    decided: Option<Step>,
    episode: EpisodeStats,
    safety: SafetyCost,
    /// What the last scoring cost.
    cost: LookaheadCost,
    /// `config.keep`, or the unicycle's no-op actions.
    keep: Vec<usize>,
    /// Per-episode visits of the executed trajectory's pose cells, and per
    /// action the count at its predicted next pose (`hcd_novel` only).
    novelty: Novelty,
    candidates: Vec<f64>,
    /// 0 for the actions the env allows, `-inf` for those it forbids (all 0
    /// unless [`restrict`](Self::restrict)ed): the logits the fallback rule
    /// and RCD's bias start from.
    zeros: Vec<f64>,
    restricted: bool,
    /// The last scoring found no action above the margin over the full
    /// horizon and scored a shorter one ([`LookaheadCost::postponed_to`]).
    postponed: bool,
    logits: Vec<f64>,
    agent_probs: Vec<f64>,
    /// The model-fault rule's state ([`FaultRule`]).
    fault: FaultState,
    /// Whether `candidates` holds one prediction per action for the state
    /// just scored (the fault rule compares the executed one with the truth).
    predicted: bool,
    /// `robustness - margins` per action when the margins differ by action
    /// or a fault holds (`slacked`); decoding then compares it with 0.
    slack: Vec<f64>,
    slacked: bool,
    /// `hcd_detour`'s rule ([`Detour`]).
    detour: Detour,
}

impl Shield {
    /// A shield over `spec`. `model`: the unicycle to predict with, or `None`
    /// with `n_actions` when predictions are handed in
    /// ([`observe_candidates`](Self::observe_candidates),
    /// [`observe_with`](Self::observe_with)).
    pub fn new(spec: Arc<Spec>, model: Option<Unicycle>, n_actions: Option<usize>, config: ShieldConfig) -> Result<Shield> {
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
        let n = match &model {
            Model::Unicycle(u) => u.n_actions(),
            Model::External { n_actions } => *n_actions,
        };
        config.validate(n)?;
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
        let pose = match &model {
            Model::Unicycle(u) => Some(u.pose_indices()),
            Model::External { .. } => None,
        };
        let novelty = Novelty::new(config.mode.uses_visits(), config.novelty_cell, pose, n);
        let detour = match &model {
            Model::Unicycle(u) if config.mode.uses_detour() => Detour::new(u),
            _ => Detour::default(),
        };
        let safety = SafetyCost::new(config.cost);
        Ok(Shield {
            monitor: Monitor::new(spec),
            model,
            config,
            in_place,
            scores: Scores::unconstrained(n, f64::INFINITY),
            scored: false,
            decided: None,
            episode: EpisodeStats::default(),
            safety,
            cost: LookaheadCost::default(),
            keep,
            novelty,
            candidates: vec![0.0; 0],
            zeros: vec![0.0; n],
            restricted: false,
            postponed: false,
            logits: vec![0.0; n],
            agent_probs: vec![0.0; n],
            fault: FaultState::default(),
            predicted: false,
            slack: vec![0.0; n],
            slacked: false,
            detour,
        })
    }

    pub fn n_actions(&self) -> usize {
        self.zeros.len()
    }
    pub fn config(&self) -> &ShieldConfig {
        &self.config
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
    /// The fallback's candidate actions in use.
    pub fn in_place(&self) -> &[usize] {
        &self.in_place
    }
    /// The scores of the last observed state.
    pub fn scores(&self) -> &Scores {
        &self.scores
    }

    /// Continue from `monitor` (e.g. restored from a snapshot of this
    /// shield's monitor when unpickling); it must monitor a spec over the
    /// same state.
    pub fn set_monitor(&mut self, monitor: Monitor) -> Result<()> {
        if monitor.dim() != self.monitor.dim() {
            return Err(Error::Shape(format!(
                "the monitor's state has {} components, the shield's spec {}",
                monitor.dim(),
                self.monitor.dim()
            )));
        }
        self.monitor = monitor;
        Ok(())
    }

    /// The per-episode state beyond the monitor as numbers, for pickling:
    /// `hcd_novel`'s visit counts, then the fault rule's state.
    pub fn novelty_snapshot(&self) -> Vec<f64> {
        let mut out = self.novelty.snapshot();
        out.extend(self.fault.snapshot());
        out
    }

    /// Put back what [`novelty_snapshot`](Self::novelty_snapshot) saved (a
    /// snapshot without the fault part leaves the fault rule idle).
    pub fn restore_novelty(&mut self, snapshot: &[f64]) -> Result<()> {
        let used = self.novelty.restore(snapshot)?;
        self.fault = FaultState::restore(&snapshot[used..])?;
        Ok(())
    }

    /// Whether the current decision is under a detected model fault
    /// ([`FaultRule`]): the fault margins apply.
    pub fn faulted(&self) -> bool {
        self.config.fault.is_some() && self.fault.remaining > 0
    }

    /// The position error of the model's prediction of the last executed
    /// action against the state committed after it (NaN when unknown:
    /// no fault rule, the first state of an episode, or no single prediction).
    pub fn model_error(&self) -> f64 {
        self.fault.last_error
    }

    /// Model faults detected in this episode.
    pub fn faults(&self) -> u64 {
        self.fault.faults
    }

    /// The (x, y) components of a state, for the model error.
    fn position_indices(&self) -> [usize; 2] {
        match &self.model {
            Model::Unicycle(u) => {
                let [x, y, _] = u.pose_indices();
                [x, y]
            }
            Model::External { .. } => [0, 1],
        }
    }

    /// Compare the executed action's prediction with the state just committed.
    fn observe_fault(&mut self, state: &[f64]) {
        let Some(rule) = &self.config.fault else { return };
        let (window, thresholds) = (rule.window, &rule.thresholds);
        let [ix, iy] = self.position_indices();
        let error = match (self.fault.expected.take(), state.get(ix), state.get(iy)) {
            (Some((a, [px, py])), Some(&x), Some(&y)) => Some(((x - px).hypot(y - py), a)),
            _ => None,
        };
        match error {
            Some((e, a)) if e > thresholds[a] => {
                self.fault.remaining = window;
                self.fault.faults += 1;
                self.fault.last_error = e;
            }
            other => {
                self.fault.remaining = self.fault.remaining.saturating_sub(1);
                self.fault.last_error = other.map_or(f64::NAN, |(e, _)| e);
            }
        }
    }

    /// Under a fault: each action's robustness is the worst over its error
    /// set, the predicted state and eight states around it displaced in
    /// position by `radius / cos(pi/8)` (the octagon circumscribing the disc
    /// of the fault radius, so that for a convex region, or the inside of
    /// one, some vertex lies at least the radius deeper than the prediction
    /// along the boundary normal). Unlike `r - radius`, this does not charge
    /// an action whose robustness is held down by the executed prefix (a
    /// closest approach long ago) rather than by the state it leads to.
    fn score_fault_set(&mut self, out: &mut [f64]) -> Result<()> {
        const K: usize = 9;
        let n = self.n_actions();
        let dim = self.candidates.len() / n;
        let [ix, iy] = self.position_indices();
        let radii = &self.config.fault.as_ref().expect("faulted implies a fault rule").margins;
        let stretch = 1.0 / (std::f64::consts::PI / 8.0).cos();
        let mut set = Vec::with_capacity(n * K * dim);
        for (row, &radius) in self.candidates.chunks_exact(dim).zip(radii) {
            set.extend_from_slice(row);
            for k in 0..K - 1 {
                let angle = k as f64 * std::f64::consts::FRAC_PI_4;
                let start = set.len();
                set.extend_from_slice(row);
                set[start + ix] += radius * stretch * angle.cos();
                set[start + iy] += radius * stretch * angle.sin();
            }
        }
        let mut r = vec![0.0; n * K];
        peek_rule(&mut self.monitor, self.config.rule, &set, 1, &mut r)?;
        for (o, set_r) in out.iter_mut().zip(r.chunks_exact(K)) {
            *o = set_r.iter().copied().fold(f64::INFINITY, f64::min);
        }
        Ok(())
    }

    /// Remember the executed action's predicted position (fault rule).
    fn expect(&mut self, action: usize) {
        self.fault.expected = None;
        let n = self.n_actions();
        if self.config.fault.is_none() || !self.predicted || !self.candidates.len().is_multiple_of(n) {
            return;
        }
        let dim = self.candidates.len() / n;
        let [ix, iy] = self.position_indices();
        let row = &self.candidates[action * dim..(action + 1) * dim];
        if let (Some(&x), Some(&y)) = (row.get(ix), row.get(iy)) {
            self.fault.expected = Some((action, [x, y]));
        }
    }

    /// Whether [`scores`](Self::scores) belong to the last committed state.
    pub fn is_scored(&self) -> bool {
        self.scored
    }

    /// Put back scores saved from this shield's [`scores`](Self::scores)
    /// after replaying its committed states (unpickling): the dynamics that
    /// produced them may not be at hand (a Python model).
    pub fn restore_scores(&mut self, scores: Scores) -> Result<()> {
        let n = self.n_actions();
        if scores.robustness.len() != n || scores.mask.len() != n || scores.bias.len() != n {
            return Err(Error::Shape(format!("saved scores do not have {n} entries per field")));
        }
        self.scores = scores;
        self.scored = true;
        self.compute_slack();
        // hcd_novel's per-action visits are not part of the scores: re-predicted
        // natively (an external model's come back at the next observe)
        if let (true, Model::Unicycle(u)) = (self.novelty.enabled, &self.model) {
            if let Some(last) = self.novelty.last_state.clone() {
                self.candidates.resize(n * last.len(), 0.0);
                u.predict(&last, &mut self.candidates)?;
                self.novelty.predicted(&self.candidates);
                // hcd_detour's chains, like the visits, are re-predicted from the last state
                if self.detour.enabled() && self.config.horizon == 1 {
                    self.detour.score(u, &last, &mut self.monitor, self.config.rule)?;
                }
            }
        }
        self.demote_detour_turns();
        Ok(())
    }

    /// Start a new episode (same spec); a new spec with [`set_spec`](Self::set_spec).
    pub fn reset(&mut self) {
        self.monitor.reset();
        self.scores = Scores::unconstrained(self.n_actions(), f64::INFINITY);
        self.scored = false;
        self.decided = None;
        self.episode = EpisodeStats::default();
        self.safety.reset();
        self.novelty.reset();
        self.fault = FaultState::default();
        self.predicted = false;
        self.slacked = false;
        self.detour.scored = false;
    }

    /// What the last scoring of a step cost (sequences scored, model calls,
    /// depth reached, whether the budget cut the search, seconds).
    pub fn cost(&self) -> LookaheadCost {
        self.cost
    }

    /// What the shield did in this episode so far.
    pub fn episode(&self) -> EpisodeStats {
        let sum = self.safety.sum();
        EpisodeStats { cost: sum.cost, cost_robustness: sum.robustness, ..self.episode }
    }

    /// The safety cost of the last committed state's step (0 for the
    /// episode's first state), by [`ShieldConfig::cost`]; docs/design/cost.md.
    pub fn step_cost(&self) -> StepCost {
        self.safety.last()
    }

    /// The episode's counts and safety cost as numbers, for pickling a
    /// shield mid-episode ([`restore_episode`](Self::restore_episode)).
    pub fn episode_snapshot(&self) -> Vec<f64> {
        let e = &self.episode;
        let mut out = vec![e.steps as f64, e.interventions as f64, e.masked as f64, e.dead_ends as f64];
        out.extend(self.safety.snapshot());
        out
    }

    /// Restores [`episode_snapshot`](Self::episode_snapshot).
    pub fn restore_episode(&mut self, s: &[f64]) -> Result<()> {
        if s.len() != 4 + SafetyCost::SNAPSHOT_LEN || s[..4].iter().any(|c| !(c.is_finite() && *c >= 0.0 && c.fract() == 0.0)) {
            return Err(Error::Shape(format!("an episode snapshot has 4 counts and 6 cost numbers, got {s:?}")));
        }
        self.safety.restore(&s[4..])?;
        self.episode = EpisodeStats { steps: s[0] as u64, interventions: s[1] as u64, masked: s[2] as u64, dead_ends: s[3] as u64, ..EpisodeStats::default() };
        Ok(())
    }

    /// Start a new episode under another spec (e.g. regions drawn per episode).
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
        self.postponed = false;
        self.novelty.visit(state);
        self.observe_fault(state);
        self.detour.scored = false;
        self.predicted = false;
        self.scores.prefix_robustness = prefix;
        self.scored = false;
        self.decided = None;
        self.unrestrict();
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
        self.restricted = !allowed.iter().all(|&a| a);
        Ok(())
    }

    fn unrestrict(&mut self) {
        if self.restricted {
            self.zeros.iter_mut().for_each(|z| *z = 0.0);
            self.restricted = false;
        }
    }


    /// The episode ended at the last committed state: nothing is constrained
    /// any more (robustness `+inf`, every action allowed).
    pub fn finish(&mut self) {
        self.safety.finish(self.scores.prefix_robustness);
        self.unrestrict();
        self.scores = Scores::unconstrained(self.n_actions(), self.scores.prefix_robustness);
        self.scored = true;
        self.decided = None;
        self.predicted = false;
        self.slacked = false;
        self.detour.scored = false;
        self.detour.demoted.clear();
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
        let outcome = self.search(model, state, horizon, &mut robustness).map(|cost| self.cost = cost);
        self.postponed = false;
        if outcome.is_ok() && horizon > 1 && self.best_allowed(&robustness) < self.config.margin {
            // No action stays above the margin for the whole horizon: rather than give up (every action tied at
            // the violation), keep the actions that stay above it longest, the deepest horizon at which one does.
            let mut shorter = vec![0.0; n];
            for h in (1..horizon).rev() {
                let c = match self.search(model, state, h, &mut shorter) {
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
                    self.postponed = true;
                    break;
                }
            }
        }
        self.cost.seconds = started.elapsed().as_secs_f64();
        self.scores.robustness = robustness;
        outcome?;
        self.novelty.predicted(&self.candidates);
        self.finish_scores()
    }

    /// The largest robustness among the actions the env allows.
    fn best_allowed(&self, robustness: &[f64]) -> f64 {
        robustness.iter().zip(&self.zeros).filter(|(_, &z)| z == 0.0).map(|(&r, _)| r).fold(f64::NEG_INFINITY, f64::max)
    }

    /// Robustness per first action of a `horizon`-step search of `model` from `state` into `out`.
    fn search(&mut self, model: &dyn Dynamics, state: &[f64], horizon: usize, out: &mut [f64]) -> Result<LookaheadCost> {
        let n = self.n_actions();
        let searched = model.n_outcomes() > 1 || self.config.max_sequences.is_some();
        if searched {
            let monitor = &mut self.monitor;
            let c = &self.config;
            outcomes::lookahead_outcomes_into(
                model,
                state,
                horizon,
                c.margin,
                c.aggregate,
                c.max_sequences,
                |seqs, k, r| peek_rule(monitor, c.rule, seqs, k, r),
                out,
            )
        } else if horizon == 1 {
            self.predicted = true;
            self.candidates.resize(n * state.len(), 0.0);
            let rule = self.config.rule;
            model.predict(state, &mut self.candidates)?;
            if self.faulted() {
                self.score_fault_set(out)?;
            } else {
                peek_rule(&mut self.monitor, rule, &self.candidates, 1, out)?;
            }
            if self.detour.enabled() {
                self.detour.score(model, state, &mut self.monitor, rule)?;
            }
            Ok(LookaheadCost { sequences: n as u64, predictions: 1, depth: 1, ..LookaheadCost::default() })
        } else {
            if self.novelty.enabled || self.config.fault.is_some() {
                self.candidates.resize(n * state.len(), 0.0);
                model.predict(state, &mut self.candidates)?;
                self.predicted = true;
            }
            let monitor = &mut self.monitor;
            let rule = self.config.rule;
            let scored = decode::lookahead_into(model, state, horizon, self.config.margin, |seqs, k, r| peek_rule(monitor, rule, seqs, k, r), out)?;
            Ok(LookaheadCost { sequences: scored as u64, depth: horizon, ..LookaheadCost::default() })
        }
    }

    /// Score `K` possible next states per action handed in, `(A, K, n)`
    /// row-major, with their weights `(A, K)` (default 1; 0 marks padding of
    /// a smaller support): each action's robustness is the configured
    /// [`Aggregate`] over its outcomes (horizon 1).
    pub fn score_outcomes(&mut self, outcomes: &[f64], k: usize, weights: Option<&[f64]>) -> Result<&Scores> {
        if self.config.horizon != 1 {
            return Err(Error::InvalidArgument(format!(
                "horizon = {} needs a dynamics model to search with, not the outcomes of one step",
                self.config.horizon
            )));
        }
        let (n, dim) = (self.n_actions(), self.spec().dim());
        if k == 0 || outcomes.len() != n * k * dim {
            return Err(Error::Shape(format!(
                "outcomes have {} values, expected {n} actions x {k} outcomes x {dim} state components",
                outcomes.len()
            )));
        }
        let started = std::time::Instant::now();
        let mut r = vec![0.0; n * k];
        peek_rule(&mut self.monitor, self.config.rule, outcomes, 1, &mut r)?;
        let mut robustness = std::mem::take(&mut self.scores.robustness);
        robustness.resize(n, 0.0);
        let outcome = outcomes::aggregate_rows(&r, weights, k, self.config.aggregate, &mut robustness);
        self.scores.robustness = robustness;
        self.cost = LookaheadCost {
            sequences: (n * k) as u64,
            predictions: 0,
            depth: 1,
            truncated: false,
            seconds: started.elapsed().as_secs_f64(),
            postponed_to: None,
        };
        outcome?;
        self.finish_scores()
    }

    /// [`commit`](Self::commit) then [`score_outcomes`](Self::score_outcomes).
    pub fn observe_outcomes(&mut self, state: &[f64], outcomes: &[f64], k: usize, weights: Option<&[f64]>) -> Result<&Scores> {
        self.commit(state)?;
        self.score_outcomes(outcomes, k, weights)
    }

    /// Score candidate next states handed in, `(A, n)` row-major (horizon 1).
    pub fn score_candidates(&mut self, candidates: &[f64]) -> Result<&Scores> {
        if self.config.horizon != 1 {
            return Err(Error::InvalidArgument(format!(
                "horizon = {} needs a dynamics model to search with, not one candidate per action",
                self.config.horizon
            )));
        }
        let n = self.n_actions();
        let mut robustness = std::mem::take(&mut self.scores.robustness);
        robustness.resize(n, 0.0);
        if self.config.fault.is_some() {
            self.candidates.clear();
            self.candidates.extend_from_slice(candidates);
            self.predicted = true;
        }
        let outcome = if self.faulted() {
            self.score_fault_set(&mut robustness)
        } else {
            peek_rule(&mut self.monitor, self.config.rule, candidates, 1, &mut robustness)
        };
        self.cost = LookaheadCost { sequences: n as u64, depth: 1, ..LookaheadCost::default() };
        self.scores.robustness = robustness;
        outcome?;
        self.novelty.predicted(candidates);
        self.finish_scores()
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

    /// Mask, bias and dead end from the robustness just computed.
    /// `slack = robustness - margins` when the margins in force differ by
    /// action (per-action margins, or a fault); otherwise the robustness is
    /// compared with the one `margin` as is (`slacked = false`).
    fn compute_slack(&mut self) {
        // under a fault the robustness is already the worst case over the
        // fault's error set (`score_fault_set`): it is compared with 0
        let faulted = self.faulted();
        let margins = if faulted { None } else { self.config.margins.as_deref() };
        self.slacked = faulted || margins.is_some();
        if faulted {
            self.slack.clear();
            self.slack.extend_from_slice(&self.scores.robustness);
        } else if let Some(m) = margins {
            self.slack.resize(m.len(), 0.0);
            for ((d, &r), &mi) in self.slack.iter_mut().zip(&self.scores.robustness).zip(m) {
                *d = r - mi;
            }
        }
    }

    /// What decoding compares with which margin: the slack with 0, or the
    /// robustness with the one margin.
    fn effective(&self) -> (&[f64], f64) {
        if self.slacked {
            (&self.slack, 0.0)
        } else {
            (&self.scores.robustness, self.config.margin)
        }
    }

    fn finish_scores(&mut self) -> Result<&Scores> {
        let ShieldConfig { mode, alpha, beta, .. } = self.config;
        if let Some(i) = self.scores.robustness.iter().position(|v| v.is_nan()) {
            return Err(Error::NonFinite(format!(
                "the robustness of action {i} is NaN (a candidate state made the spec undefined); no decision is taken on it"
            )));
        }
        self.compute_slack();
        let Scores { robustness, mask, bias, dead_end, .. } = &mut self.scores;
        let (r_eff, margin): (&[f64], f64) = if self.slacked { (&self.slack, 0.0) } else { (robustness, self.config.margin) };
        let zeros = &self.zeros;
        let legal = |a: usize| zeros[a] == 0.0;
        let best = r_eff.iter().enumerate().filter(|&(a, _)| legal(a)).map(|(_, &r)| r).fold(f64::NEG_INFINITY, f64::max);
        // a postponed search is a dead end at the full horizon, scored at a shorter one
        *dead_end = best < margin || self.postponed;
        bias.iter_mut().for_each(|b| *b = 0.0);
        match mode {
            Mode::Unconstrained => mask.iter_mut().enumerate().for_each(|(a, m)| *m = legal(a)),
            Mode::Hcd | Mode::HcdKeep | Mode::HcdNovel | Mode::HcdDetour => {
                let threshold = if best < margin { best } else { margin };
                for (a, (m, &r)) in mask.iter_mut().zip(r_eff).enumerate() {
                    *m = r >= threshold && legal(a);
                }
            }
            Mode::Filter => {
                let params = Params { margin, ..self.config.params(&self.in_place) };
                let f = fallback_action(&self.zeros, r_eff, &params);
                for (a, (m, &r)) in mask.iter_mut().zip(r_eff).enumerate() {
                    *m = (r >= margin || a == f) && legal(a);
                }
            }
            Mode::Rcd | Mode::RcdBounded | Mode::RcdKeep => {
                if mode == Mode::Rcd {
                    decode::rcd_into(&self.zeros, robustness, alpha, beta, bias)?;
                } else {
                    decode::rcd_bounded_into(&self.zeros, robustness, alpha, beta, bias)?;
                }
                // rcd_keep never takes probability off a kept action
                let keep = if mode == Mode::RcdKeep { &self.keep[..] } else { &[] };
                for (a, (m, &b)) in mask.iter_mut().zip(bias.iter()).enumerate() {
                    *m = b > f64::NEG_INFINITY || (legal(a) && keep.contains(&a));
                }
            }
        }
        self.demote_detour_turns();
        self.scored = true;
        Ok(&self.scores)
    }

    /// `hcd_detour`'s demoted turns for the mask just computed, at the
    /// forward primitive's own margin when per-action margins are set.
    fn demote_detour_turns(&mut self) {
        if !self.detour.enabled() {
            return;
        }
        let margin = match (&self.config.margins, self.detour.forward) {
            (Some(m), Some(f)) => m[f],
            _ => self.config.margin,
        };
        self.detour.demote(&self.scores.mask, margin);
    }

    fn check_scored(&self) -> Result<()> {
        if !self.scored {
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
        let rcd = self.config.mode.biases_like_rcd();
        let (r_eff, margin): (&[f64], f64) =
            if self.slacked && !rcd { (&self.slack, 0.0) } else { (&self.scores.robustness, self.config.margin) };
        let params = Params {
            margin,
            keep: &self.keep,
            visits: if self.novelty.enabled { &self.novelty.per_action } else { &[] },
            demoted: &self.detour.demoted,
            ..self.config.params(&self.in_place)
        };
        // the env's forbidden actions are not the agent's to draw either
        let logits = if self.restricted {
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
        let v = decode::decode_into(
            logits,
            r_eff,
            self.config.mode,
            &params,
            selection,
            &mut probs,
            &mut self.agent_probs,
        )?;
        let step = Step {
            action: v.action,
            agent_action: v.agent_action,
            intervened: v.intervened,
            masked: probs[v.agent_action] == 0.0,
            dead_end: if rcd && self.slacked { self.scores.dead_end } else { v.dead_end || self.scores.dead_end },
            enforced: self.config.enforce,
            probs,
        };
        let step = if self.config.enforce { step } else { self.unenforced(step) };
        self.decided = Some(step.clone());
        Ok(step)
    }

    /// With enforcement off the agent's own choice is executed.
    fn unenforced(&self, mut step: Step) -> Step {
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
        let step = match self.decided.take() {
            Some(decided) if decided.action == action => decided,
            _ => self.act_bare(action),
        };
        self.expect(step.action);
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

/// `B` shields stepped together (a vector env): one call scores or decides
/// for every env.
#[derive(Debug, Clone)]
pub struct ShieldBatch {
    shields: Vec<Shield>,
}

impl ShieldBatch {
    /// `n_envs` copies of `shield`.
    pub fn new(shield: Shield, n_envs: usize) -> Result<ShieldBatch> {
        if n_envs == 0 {
            return Err(Error::InvalidArgument("a shield batch needs at least one env".into()));
        }
        Ok(ShieldBatch { shields: vec![shield; n_envs] })
    }

    pub fn len(&self) -> usize {
        self.shields.len()
    }
    pub fn is_empty(&self) -> bool {
        self.shields.is_empty()
    }
    pub fn shields(&self) -> &[Shield] {
        &self.shields
    }
    pub fn shield_mut(&mut self, i: usize) -> Result<&mut Shield> {
        let n = self.shields.len();
        self.shields
            .get_mut(i)
            .ok_or_else(|| Error::InvalidArgument(format!("env index {i} is out of range for {n} envs")))
    }

    fn check_rows(&self, what: &str, len: usize, width: usize) -> Result<()> {
        if len != self.shields.len() * width {
            return Err(Error::Shape(format!(
                "{what} has {len} values, expected {} envs x {width}",
                self.shields.len()
            )));
        }
        Ok(())
    }

    /// Observe one state per env, `(B, n)` row-major; `finished[b]` marks an
    /// env whose episode ended at that state ([`Shield::finish`]).
    pub fn observe(&mut self, states: &[f64], finished: &[bool]) -> Result<()> {
        let dim = self.shields[0].spec().dim();
        self.check_rows("states", states.len(), dim)?;
        self.check_rows("finished", finished.len(), 1)?;
        for ((shield, state), &done) in self.shields.iter_mut().zip(states.chunks_exact(dim)).zip(finished) {
            shield.observe(state)?;
            if done {
                shield.finish();
            }
        }
        Ok(())
    }

    /// [`observe`](Self::observe) with the options a vector env needs:
    /// `candidates` `(B, A, n)` row-major handed in instead of the unicycle's
    /// predictions (any dynamics model), and `allowed` `(B, A)`, the envs'
    /// own masks ([`Shield::restrict`]). With `indices`, the rows are those
    /// envs' only (e.g. the envs that just reset); the others are left as they are.
    pub fn observe_with(
        &mut self,
        states: &[f64],
        candidates: Option<&[f64]>,
        finished: &[bool],
        allowed: Option<&[bool]>,
        indices: Option<&[usize]>,
    ) -> Result<()> {
        let dim = self.shields[0].spec().dim();
        let a = self.shields[0].n_actions();
        let all: Vec<usize>;
        let indices = match indices {
            Some(i) => i,
            None => {
                all = (0..self.shields.len()).collect();
                &all
            }
        };
        let rows = indices.len();
        let check = |what: &str, len: usize, width: usize| {
            if len != rows * width {
                return Err(Error::Shape(format!("{what} has {len} values, expected {rows} envs x {width}")));
            }
            Ok(())
        };
        check("states", states.len(), dim)?;
        check("finished", finished.len(), 1)?;
        if let Some(c) = candidates {
            check("candidates", c.len(), a * dim)?;
        }
        if let Some(m) = allowed {
            check("allowed", m.len(), a)?;
        }
        let n = self.shields.len();
        if let Some(&i) = indices.iter().find(|&&i| i >= n) {
            return Err(Error::InvalidArgument(format!("env index {i} is out of range for {n} envs")));
        }
        for (b, (&i, state)) in indices.iter().zip(states.chunks_exact(dim)).enumerate() {
            let shield = &mut self.shields[i];
            if shield.spec().dim() != dim {
                return Err(Error::Shape(format!("env {b}'s spec has {} variables, env 0's {dim}: the envs share one state layout", shield.spec().dim())));
            }
            shield.commit(state)?;
            if finished[b] {
                shield.finish();
                continue;
            }
            if let Some(m) = allowed {
                shield.restrict(&m[b * a..(b + 1) * a])?;
            }
            match candidates {
                Some(c) => shield.score_candidates(&c[b * a * dim..(b + 1) * a * dim])?,
                None => shield.score(state)?,
            };
        }
        Ok(())
    }

    /// Decide for every env from logits `(B, A)`, drawing as [`Draws`] says
    /// (a seed gives one generator shared by the envs in order).
    pub fn decide(&mut self, logits: &[f64], draws: Draws<'_>) -> Result<Vec<Step>> {
        let n = self.shields[0].n_actions();
        self.check_rows("logits", logits.len(), n)?;
        if let Draws::Uniforms(u) = &draws {
            self.check_rows("uniforms", u.len(), 3)?;
        }
        let mut rng = match draws {
            Draws::Seed(seed) => Some(sample_rng(seed)),
            _ => None,
        };
        self.shields
            .iter_mut()
            .zip(logits.chunks_exact(n))
            .enumerate()
            .map(|(b, (shield, z))| {
                let selection = match (&draws, &mut rng) {
                    (Draws::Greedy, _) => Selection::Greedy,
                    (_, Some(rng)) => Selection::Sample(rng),
                    (Draws::Uniforms(u), None) => Selection::Uniforms([u[3 * b], u[3 * b + 1], u[3 * b + 2]]),
                    (Draws::Seed(_), None) => unreachable!("a seed always makes a generator"),
                };
                shield.decide(z, selection)
            })
            .collect()
    }

    /// [`Shield::act`] for one action per env.
    pub fn act(&mut self, actions: &[usize]) -> Result<Vec<Step>> {
        self.check_rows("actions", actions.len(), 1)?;
        self.shields.iter_mut().zip(actions).map(|(s, &a)| s.act(a)).collect()
    }
}

/// `hcd_detour`'s rule: which safe turns lead nowhere. For each in-place
/// turn `t` and `k = 1..=K` (`K` turns make half a revolution), the
/// robustness of the two-state continuation "turn `k` times, then the
/// forward primitive" (`[t^k, forward]`, predicted by the unicycle and scored
/// by the monitor after the prefix). Then, among the safe turns:
///
/// * if the forward primitive is safe now, a turn whose forward step after
///   one turn (`k = 1`) is below the margin is demoted (turning back towards
///   a heading the shield just masked is the boundary dithering);
/// * if the forward primitive is masked, the turns on the side that needs
///   more turns before some forward step is safe are demoted (ties: none), so
///   a detour commits to the nearer free heading.
///
/// Demoted turns get no mass in [`decode::detour_into`] while some safe,
/// undemoted move is left. The rule never changes the mask: every decision
/// keeps `hcd_novel`'s guarantee (the trajectories, and so the contacts the
/// margin does not cover, differ). Needs the shield's unicycle at horizon 1 with a
/// forward primitive (forward > 0, no lateral, no turn) and in-place turns;
/// otherwise nothing is demoted.
#[derive(Debug, Clone, Default)]
struct Detour {
    /// The forward primitive (the first, if several).
    forward: Option<usize>,
    /// The in-place turns and, per turn, how many make half a revolution.
    turns: Vec<(usize, usize)>,
    /// Per turn, the continuations' robustness for `k = 1..=K` (concatenated).
    robustness: Vec<f64>,
    /// Per action: demoted for the current state (empty: nothing demoted).
    pub demoted: Vec<bool>,
    /// Whether `robustness` belongs to the state just committed.
    scored: bool,
    // scratch, kept between steps
    buffer: Vec<f64>,
    states: Vec<f64>,
    pose: Vec<f64>,
    first_free: Vec<Option<usize>>,
}

/// The most turns a detour chain looks at per side (a turn of at least
/// 180 / 12 = 15 degrees gets half a revolution).
const MAX_DETOUR_TURNS: usize = 12;

impl Detour {
    fn new(u: &Unicycle) -> Detour {
        let actions = u.actions();
        let forward = actions.iter().position(|p| p.forward > 0.0 && p.lateral == 0.0 && p.turn == 0.0);
        let turns = actions
            .iter()
            .enumerate()
            .filter(|(_, p)| p.is_in_place() && p.turn != 0.0 && p.turn.is_finite())
            .map(|(a, p)| (a, ((std::f64::consts::PI / p.turn.abs()).ceil() as usize).clamp(1, MAX_DETOUR_TURNS)))
            .collect();
        Detour { forward, turns, ..Detour::default() }
    }

    fn enabled(&self) -> bool {
        self.forward.is_some() && !self.turns.is_empty()
    }

    /// The continuations' robustness from `state` (the state just committed).
    fn score(&mut self, model: &dyn Dynamics, state: &[f64], monitor: &mut Monitor, rule: Rule) -> Result<()> {
        let Some(forward) = self.forward else { return Ok(()) };
        let (n, dim) = (model.n_actions(), state.len());
        self.buffer.resize(n * dim, 0.0);
        self.states.clear();
        let current = &mut self.pose;
        current.resize(dim, 0.0);
        for &(t, k_max) in &self.turns {
            current.copy_from_slice(state);
            for _ in 0..k_max {
                model.predict(current, &mut self.buffer)?;
                current.copy_from_slice(&self.buffer[t * dim..(t + 1) * dim]);
                model.predict(current, &mut self.buffer)?;
                self.states.extend_from_slice(current);
                self.states.extend_from_slice(&self.buffer[forward * dim..(forward + 1) * dim]);
            }
        }
        self.robustness.resize(self.states.len() / (2 * dim), 0.0);
        peek_rule(monitor, rule, &self.states, 2, &mut self.robustness)?;
        self.scored = true;
        Ok(())
    }

    /// The demoted turns for `mask` (the mode's mask of the state just scored).
    fn demote(&mut self, mask: &[bool], margin: f64) {
        self.demoted.clear();
        let Some(forward) = self.forward.filter(|_| self.scored) else { return };
        self.demoted.resize(mask.len(), false);
        let first_free = &mut self.first_free;
        first_free.clear();
        let mut at = 0;
        for &(_, k_max) in &self.turns {
            let chain = &self.robustness[at..at + k_max];
            at += k_max;
            // NaN never counts as safe
            first_free.push(chain.iter().position(|&r| r >= margin));
        }
        if mask[forward] {
            for (&(t, _), free) in self.turns.iter().zip(first_free.iter()) {
                self.demoted[t] = mask[t] && *free != Some(0);
            }
        } else if let Some(nearest) = first_free.iter().flatten().min() {
            for (&(t, _), free) in self.turns.iter().zip(first_free.iter()) {
                self.demoted[t] = mask[t] && free.is_none_or(|k| k > *nearest);
            }
        }
    }
}

/// `hcd_novel`'s state: how often the executed trajectory of this episode
/// visited each pose cell, and the count at each action's predicted next
/// pose. Poses are `(x, y, heading)` at the unicycle's pose indices, or the
/// first three state components for an external model (fewer if the state
/// is shorter).
#[derive(Debug, Clone)]
struct Novelty {
    enabled: bool,
    cell: [f64; 2],
    pose: Option<[usize; 3]>,
    counts: HashMap<[i64; 3], u32>,
    per_action: Vec<f64>,
    /// The last visited state (to re-predict after unpickling).
    last_state: Option<Vec<f64>>,
}

impl Novelty {
    fn new(enabled: bool, cell: [f64; 2], pose: Option<[usize; 3]>, n_actions: usize) -> Self {
        Novelty { enabled, cell, pose, counts: HashMap::new(), per_action: vec![0.0; n_actions], last_state: None }
    }

    fn reset(&mut self) {
        self.counts.clear();
        self.per_action.iter_mut().for_each(|v| *v = 0.0);
        self.last_state = None;
    }

    /// The grid cell of `state`'s pose (headings wrapped to `[-pi, pi)`).
    fn key(&self, state: &[f64]) -> [i64; 3] {
        let idx = self.pose.unwrap_or([0, 1, 2]);
        let sides = [self.cell[0], self.cell[0], self.cell[1]];
        let mut key = [0i64; 3];
        for (k, ((slot, &i), side)) in key.iter_mut().zip(idx.iter()).zip(sides).enumerate() {
            if let Some(&v) = state.get(i) {
                let v = if k == 2 { crate::dynamics::wrap_angle(v) } else { v };
                // saturating float->int cast: a far-off pose still gets a cell
                *slot = (v / side).floor() as i64;
            }
        }
        key
    }

    fn visit(&mut self, state: &[f64]) {
        if self.enabled {
            *self.counts.entry(self.key(state)).or_insert(0) += 1;
            match &mut self.last_state {
                Some(last) => {
                    last.clear();
                    last.extend_from_slice(state);
                }
                None => self.last_state = Some(state.to_vec()),
            }
        }
    }

    /// The visit counts and the last visited state as numbers (pickling):
    /// `[cells, (k0, k1, k2, count) per cell, per-action counts, state length, state]`.
    fn snapshot(&self) -> Vec<f64> {
        let mut out = vec![self.counts.len() as f64];
        let mut cells: Vec<_> = self.counts.iter().collect();
        cells.sort();
        for (key, &count) in cells {
            out.extend(key.iter().map(|&k| k as f64));
            out.push(count as f64);
        }
        out.extend_from_slice(&self.per_action);
        let last = self.last_state.as_deref().unwrap_or(&[]);
        out.push(last.len() as f64);
        out.extend_from_slice(last);
        out
    }

    /// Returns how many numbers of `snap` it read.
    fn restore(&mut self, snap: &[f64]) -> Result<usize> {
        let bad = || Error::InvalidArgument("a damaged novelty snapshot (the shield's pickle)".into());
        let mut used = 0usize;
        let mut it = snap.iter().copied().inspect(|_| used += 1);
        let mut next = || it.next().ok_or_else(bad);
        let cells = next()? as usize;
        let mut counts = HashMap::new();
        for _ in 0..cells {
            let key = [next()? as i64, next()? as i64, next()? as i64];
            counts.insert(key, next()? as u32);
        }
        let mut per_action = vec![0.0; self.per_action.len()];
        for v in per_action.iter_mut() {
            *v = next()?;
        }
        let len = next()? as usize;
        let last: Vec<f64> = (0..len).map(|_| next()).collect::<Result<_>>()?;
        self.counts = counts;
        self.per_action = per_action;
        self.last_state = (len > 0).then_some(last);
        Ok(used)
    }

    /// Look up each action's predicted next state, `(A, n)` row-major.
    fn predicted(&mut self, candidates: &[f64]) {
        let n_actions = self.per_action.len();
        if !self.enabled || candidates.is_empty() || !candidates.len().is_multiple_of(n_actions) {
            return;
        }
        let dim = candidates.len() / n_actions;
        for a in 0..n_actions {
            let key = self.key(&candidates[a * dim..(a + 1) * dim]);
            self.per_action[a] = self.counts.get(&key).copied().unwrap_or(0) as f64;
        }
    }
}

/// The fault rule's per-episode state ([`FaultRule`]).
#[derive(Debug, Clone)]
struct FaultState {
    /// Decisions left in the current fault window (0: the nominal margins hold).
    remaining: usize,
    /// The executed action and its predicted position, checked at the next commit.
    expected: Option<(usize, [f64; 2])>,
    /// The last executed step's position error (NaN when unknown).
    last_error: f64,
    /// Faults detected in this episode.
    faults: u64,
}

impl Default for FaultState {
    fn default() -> Self {
        FaultState { remaining: 0, expected: None, last_error: f64::NAN, faults: 0 }
    }
}

impl FaultState {
    /// `[remaining, faults, last_error, has_expected, action, x, y]`.
    fn snapshot(&self) -> Vec<f64> {
        let (has, a, [x, y]) = match self.expected {
            Some((a, p)) => (1.0, a as f64, p),
            None => (0.0, 0.0, [0.0, 0.0]),
        };
        vec![self.remaining as f64, self.faults as f64, self.last_error, has, a, x, y]
    }

    fn restore(snap: &[f64]) -> Result<FaultState> {
        match *snap {
            [] => Ok(FaultState::default()),
            [remaining, faults, last_error, has, a, x, y] => Ok(FaultState {
                remaining: remaining as usize,
                faults: faults as u64,
                last_error,
                expected: (has == 1.0).then_some((a as usize, [x, y])),
            }),
            _ => Err(Error::InvalidArgument("a damaged fault-rule snapshot (the shield's pickle)".into())),
        }
    }
}
