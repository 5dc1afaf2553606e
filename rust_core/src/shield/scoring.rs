//! How a shield scores the actions of a state: by searching a model to the
//! horizon, by the outcomes or candidates handed in, or (under a fault) by
//! each prediction's error set.

use crate::error::{Error, Result};
use crate::model::{outcomes, Dynamics, LookaheadCost};

use super::{margins, peek_rule, Scores, Shield};

/// Where the candidate next states of a scoring come from: the one choice
/// every caller (the bindings' `observe(model=...)`, `candidates=`,
/// `outcomes=`, `step_fn=`) goes through ([`Shield::score_from`]).
pub enum Prediction<'a> {
    /// The shield's unicycle, searched to the horizon.
    Native,
    /// A model handed in, searched to the horizon (a Python model, or
    /// [`PerAction`](crate::model::PerAction) over a function of one action).
    Model(&'a dyn Dynamics),
    /// One predicted next state per action, `(A, n)` row-major (horizon 1).
    Candidates(&'a [f64]),
    /// `k` possible next states per action, `(A, k, n)`, with their weights `(A, k)` (horizon 1).
    Outcomes { outcomes: &'a [f64], k: usize, weights: Option<&'a [f64]> },
}

impl Shield {
    /// Score the actions of `state` (the state just committed) from `source`.
    pub fn score_from(&mut self, state: &[f64], source: Prediction<'_>) -> Result<&Scores> {
        match source {
            Prediction::Native => self.score(state),
            Prediction::Model(model) => self.score_with(model, state),
            Prediction::Candidates(c) => self.score_candidates(c),
            Prediction::Outcomes { outcomes, k, weights } => self.score_outcomes(outcomes, k, weights),
        }
    }

    /// The warning to issue when the last scoring took longer than the
    /// config's `budget_ms`, once per shield (then `None` for good).
    pub fn take_budget_warning(&mut self) -> Option<String> {
        if self.budget_warned {
            return None;
        }
        let message = self.over_budget();
        self.budget_warned = message.is_some();
        message
    }

    /// Robustness per first action of a `horizon`-step search of `model` from `state` into `out`.
    pub(super) fn search(&mut self, model: &dyn Dynamics, state: &[f64], horizon: usize, out: &mut [f64], predicted: &mut bool) -> Result<LookaheadCost> {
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
            *predicted = true;
            self.candidates.resize(n * state.len(), 0.0);
            model.predict(state, &mut self.candidates)?;
            if self.faulted() {
                self.score_fault_set(out)?;
                self.score_moving(model)?;
            } else {
                peek_rule(&mut self.monitor, self.config.rule, &self.candidates, 1, out)?;
            }
            Ok(LookaheadCost { sequences: n as u64, predictions: 1, depth: 1, ..LookaheadCost::default() })
        } else {
            if self.novelty.is_some() || self.config.fault.is_some() {
                self.candidates.resize(n * state.len(), 0.0);
                model.predict(state, &mut self.candidates)?;
                *predicted = true;
            }
            let monitor = &mut self.monitor;
            let rule = self.config.rule;
            let scored = crate::model::lookahead_into(model, state, horizon, self.config.margin, |seqs, k, r| peek_rule(monitor, rule, seqs, k, r), out)?;
            Ok(LookaheadCost { sequences: scored as u64, depth: horizon, ..LookaheadCost::default() })
        }
    }

    /// Under a fault: each action's robustness is the worst over its error
    /// set ([`margins::error_set`]). Unlike `r - radius`, this does not charge
    /// an action whose robustness is held down by the executed prefix (a
    /// closest approach long ago) rather than by the state it leads to.
    pub(super) fn score_fault_set(&mut self, out: &mut [f64]) -> Result<()> {
        let n = self.n_actions();
        let dim = self.candidates.len() / n;
        let pose = self.pose.as_ref().expect("a fault rule implies a pose (validated)");
        let rule = self.config.fault.as_ref().expect("faulted implies a fault rule");
        let radii = rule.radii(self.fault.remaining < rule.window);
        let start = self.fault.position.as_deref().filter(|_| rule.swept);
        let mut set = Vec::with_capacity(n * 27 * dim);
        let mut k = 1;
        for (row, &radius) in self.candidates.chunks_exact(dim).zip(radii) {
            k = margins::fault_error_set(pose, start, row, radius, &mut set);
        }
        let mut r = vec![0.0; n * k];
        peek_rule(&mut self.monitor, self.config.rule, &set, 1, &mut r)?;
        for (o, set_r) in out.iter_mut().zip(r.chunks_exact(k)) {
            *o = set_r.iter().copied().fold(f64::INFINITY, f64::min);
        }
        Ok(())
    }

    /// Under a fault with `keep_moving` whose window goes on past the next
    /// decision: per action, the best error-set score a motion has after it
    /// (the monitor's two-state sequences: the action's prediction, then
    /// each corner of the motion's error set); `moving` stays empty
    /// otherwise. [`compute_slack`](Self::compute_slack) reads it.
    pub(super) fn score_moving(&mut self, model: &dyn Dynamics) -> Result<()> {
        self.moving.clear();
        let Some(rule) = self.config.fault.as_ref().filter(|r| r.keep_moving) else { return Ok(()) };
        // at the last decision of the window the next one is scored by the nominal margins
        if self.fault.remaining < 2 {
            return Ok(());
        }
        let n = self.n_actions();
        let dim = self.candidates.len() / n;
        let motions: Vec<usize> = (0..n).filter(|a| !self.keep.contains(a)).collect();
        if motions.is_empty() {
            return Ok(());
        }
        let pose = self.pose.as_ref().expect("a fault rule implies a pose (validated)");
        let mut next = vec![0.0; n * dim];
        let (mut set, mut sequences, mut k) = (Vec::new(), Vec::new(), 1);
        for first in self.candidates.chunks_exact(dim) {
            model.predict(first, &mut next)?;
            let start: Option<Vec<f64>> = rule.swept.then(|| pose.position.iter().map(|&i| first[i]).collect());
            for &b in &motions {
                set.clear();
                // the next decision is a settled one, unless the step faults again (and restarts the window)
                let (row, radius) = (&next[b * dim..(b + 1) * dim], rule.radii(true)[b]);
                k = margins::fault_error_set(pose, start.as_deref(), row, radius, &mut set);
                for corner in set.chunks_exact(dim) {
                    sequences.extend_from_slice(first);
                    sequences.extend_from_slice(corner);
                }
            }
        }
        let mut r = vec![0.0; n * motions.len() * k];
        peek_rule(&mut self.monitor, self.config.rule, &sequences, 2, &mut r)?;
        if let Some(i) = r.iter().position(|v| v.is_nan()) {
            return Err(Error::NonFinite(format!(
                "the robustness of two-step sequence {i} (keep_moving) is NaN; no decision is taken on it"
            )));
        }
        let per_action = motions.len() * k;
        self.moving.extend(r.chunks_exact(per_action).map(|after| {
            after.chunks_exact(k).map(|corners| corners.iter().copied().fold(f64::INFINITY, f64::min)).fold(f64::NEG_INFINITY, f64::max)
        }));
        Ok(())
    }

    /// `keep_moving` predicts a second step: refused where the predictions are handed in.
    fn check_no_keep_moving(&self, source: &str) -> Result<()> {
        if self.config.fault.as_ref().is_some_and(|r| r.keep_moving) {
            return Err(Error::InvalidArgument(format!(
                "the fault rule's keep_moving predicts two steps, so it needs a model; {source} hand in one step: \
                 score with the model (observe / observe_with) or set keep_moving=False"
            )));
        }
        Ok(())
    }

    /// Score `K` possible next states per action handed in, `(A, K, n)`
    /// row-major, with their weights `(A, K)` (default 1; 0 marks padding of
    /// a smaller support): each action's robustness is the configured
    /// [`Aggregate`](crate::model::Aggregate) over its outcomes (horizon 1).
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
                "outcomes have {} values, expected ({n}, K, n) = {n} x {k} x {dim}: K possible next states for each of the {n} actions",
                outcomes.len()
            )));
        }
        self.check_no_keep_moving("outcomes")?;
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
        self.finish_scores(false, false)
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
        let (n, dim) = (self.n_actions(), self.spec().dim());
        if candidates.len() != n * dim {
            return Err(Error::Shape(format!(
                "candidates have {} values, expected {n} actions x {dim} state components (one predicted state per action)",
                candidates.len()
            )));
        }
        self.check_no_keep_moving("candidates")?;
        self.moving.clear();
        let mut robustness = std::mem::take(&mut self.scores.robustness);
        robustness.resize(n, 0.0);
        let predicted = self.config.fault.is_some();
        if predicted {
            self.candidates.clear();
            self.candidates.extend_from_slice(candidates);
        }
        let outcome = if self.faulted() {
            self.score_fault_set(&mut robustness)
        } else {
            peek_rule(&mut self.monitor, self.config.rule, candidates, 1, &mut robustness)
        };
        self.cost = LookaheadCost { sequences: n as u64, depth: 1, ..LookaheadCost::default() };
        self.scores.robustness = robustness;
        outcome?;
        if let Some(nv) = &mut self.novelty {
            nv.predicted(candidates);
        }
        self.finish_scores(predicted, false)
    }

}
