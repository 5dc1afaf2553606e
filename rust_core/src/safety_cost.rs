//! The safety cost of an STL spec, step by step (Safety-Gymnasium's
//! `info["cost"]`), derived from the robustness of the executed prefix.
//!
//! The rules and why they are these are in `docs/design/cost.md`; the
//! [`Shield`](crate::shield::Shield) pushes every committed prefix robustness
//! here, so the single-env wrapper and the vector wrappers publish one cost.

use crate::error::{Error, Result};
use crate::suggest::did_you_mean;

/// What a step's `cost` counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CostRule {
    /// 1 on the step where the executed prefix becomes violated for certain.
    #[default]
    Onset,
    /// 1 on that step and on every step after it.
    Violated,
}

impl CostRule {
    pub const ALL: [CostRule; 2] = [CostRule::Onset, CostRule::Violated];

    pub fn as_str(&self) -> &'static str {
        match self {
            CostRule::Onset => "onset",
            CostRule::Violated => "violated",
        }
    }
}

impl std::str::FromStr for CostRule {
    type Err = Error;
    fn from_str(s: &str) -> Result<CostRule> {
        CostRule::ALL.into_iter().find(|r| r.as_str() == s).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "unknown cost `{s}`; allowed: \"onset\" (1.0 on the step where the trajectory becomes violated for certain, the default), \
                 \"violated\" (1.0 on that step and every step after it){}",
                did_you_mean(s, CostRule::ALL.iter().map(|r| r.as_str()))
            ))
        })
    }
}

/// The cost of one step: `cost` (0 or 1, by the rule) and `robustness`, the
/// increase of the certain violation depth (never negative).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepCost {
    pub cost: f64,
    pub robustness: f64,
}

/// The running safety cost of an episode, from the upper bound of the
/// executed prefix's robustness over its continuations: below 0, no
/// continuation satisfies the spec, the violation is certain and final.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SafetyCost {
    rule: CostRule,
    /// Whether the episode's first (reset) state was pushed: it carries no cost.
    started: bool,
    /// Whether the executed prefix is violated for certain.
    certain: bool,
    /// Whether the episode's violation was charged (`cost` 1 once).
    charged: bool,
    /// The certain violation depth so far, `max(0, -upper)` over the prefixes (never decreasing).
    depth: f64,
    /// Whether the depth reached at the reset state is still to be charged (on the first step).
    reset_unpaid: bool,
    last: StepCost,
    sum: StepCost,
}

impl SafetyCost {
    /// Numbers in a [`snapshot`](Self::snapshot).
    pub const SNAPSHOT_LEN: usize = 6;

    pub fn new(rule: CostRule) -> Self {
        SafetyCost { rule, ..Default::default() }
    }

    pub fn rule(&self) -> CostRule {
        self.rule
    }

    pub fn reset(&mut self) {
        *self = SafetyCost::new(self.rule);
    }

    /// After a step (the reset state's first): `upper`, the upper bound of
    /// the executed prefix's robustness over its continuations.
    pub fn push(&mut self, upper: f64) {
        let before = self.depth;
        if upper < 0.0 {
            self.certain = true;
            self.depth = self.depth.max(-upper);
        }
        if !self.started {
            self.started = true;
            self.reset_unpaid = self.depth > 0.0;
            self.last = StepCost::default();
            return;
        }
        let paid = if std::mem::take(&mut self.reset_unpaid) { 0.0 } else { before };
        let onset = self.certain && !self.charged;
        self.charged |= self.certain;
        self.last = StepCost {
            cost: if onset || (self.certain && self.rule == CostRule::Violated) { 1.0 } else { 0.0 },
            // inf after inf is no deeper
            robustness: if self.depth > paid { self.depth - paid } else { 0.0 },
        };
        self.sum.cost += self.last.cost;
        self.sum.robustness += self.last.robustness;
    }

    /// The episode ended at the last pushed state, whose prefix robustness
    /// (the trajectory's) is `prefix`: an obligation still open (a deadline
    /// not yet passed) that the trajectory did not meet is a violation now,
    /// charged to the last step. Calling it again changes nothing.
    pub fn finish(&mut self, prefix: f64) {
        if !self.started || !(prefix < 0.0) {
            return;
        }
        let paid = if std::mem::take(&mut self.reset_unpaid) { 0.0 } else { self.depth };
        self.certain = true;
        self.depth = self.depth.max(-prefix);
        let extra = StepCost {
            cost: if self.charged { 0.0 } else { 1.0 },
            robustness: if self.depth > paid { self.depth - paid } else { 0.0 },
        };
        self.charged = true;
        self.last.cost += extra.cost;
        self.last.robustness += extra.robustness;
        self.sum.cost += extra.cost;
        self.sum.robustness += extra.robustness;
    }

    /// The cost of the last step (0 for the reset state).
    pub fn last(&self) -> StepCost {
        self.last
    }

    /// The episode's sums so far.
    pub fn sum(&self) -> StepCost {
        self.sum
    }

    /// The state as [`SNAPSHOT_LEN`](Self::SNAPSHOT_LEN) numbers, for
    /// pickling a shield mid-episode: the flags as one number's bits, the
    /// depth, the last step's cost and the sums.
    pub fn snapshot(&self) -> [f64; Self::SNAPSHOT_LEN] {
        let flags = [self.started, self.certain, self.charged, self.reset_unpaid]
            .iter()
            .enumerate()
            .map(|(bit, &on)| if on { (1u8 << bit) as f64 } else { 0.0 })
            .sum();
        [flags, self.depth, self.last.cost, self.last.robustness, self.sum.cost, self.sum.robustness]
    }

    /// Restores [`snapshot`](Self::snapshot).
    pub fn restore(&mut self, s: &[f64]) -> Result<()> {
        let [flags, depth, cost, robustness, sum_cost, sum_robustness] = s else {
            return Err(Error::Shape(format!("a safety-cost snapshot has {} numbers, got {}", Self::SNAPSHOT_LEN, s.len())));
        };
        if !(flags.fract() == 0.0 && (0.0..16.0).contains(flags)) || !(*depth >= 0.0) {
            return Err(Error::Shape(format!("not a safety-cost snapshot: {s:?}")));
        }
        let bit = |b: u8| (*flags as u8) & (1 << b) != 0;
        (self.started, self.certain, self.charged, self.reset_unpaid) = (bit(0), bit(1), bit(2), bit(3));
        self.depth = *depth;
        self.last = StepCost { cost: *cost, robustness: *robustness };
        self.sum = StepCost { cost: *sum_cost, robustness: *sum_robustness };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (cost, robustness) of each step for the upper bounds `uppers`, then
    /// the episode ended with the trajectory's robustness `end`.
    fn run(rule: CostRule, uppers: &[f64], end: f64) -> Vec<(f64, f64)> {
        let mut c = SafetyCost::new(rule);
        let mut out: Vec<(f64, f64)> = uppers
            .iter()
            .map(|&u| {
                c.push(u);
                (c.last().cost, c.last().robustness)
            })
            .collect();
        c.finish(end);
        *out.last_mut().unwrap() = (c.last().cost, c.last().robustness);
        out
    }

    #[test]
    fn the_onset_is_the_step_the_violation_becomes_certain() {
        let inf = f64::INFINITY;
        // a deadline: open (upper +inf) until it passes unmet at the third step
        assert_eq!(run(CostRule::Onset, &[inf, inf, inf, -0.5, -0.75], -0.75), [(0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.0, 0.5), (0.0, 0.25)]);
        let v: Vec<f64> = run(CostRule::Violated, &[inf, inf, -0.5, -0.5, -0.5], -0.5).iter().map(|c| c.0).collect();
        assert_eq!(v, [0.0, 0.0, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn a_certain_violation_is_final_and_charged_once() {
        // the upper bound cannot come back above 0 in a sound monitor; if a looser bound did, nothing is repaid
        assert_eq!(run(CostRule::Onset, &[1.0, -0.5, 2.0, -1.0], -1.0), [(0.0, 0.0), (1.0, 0.5), (0.0, 0.0), (0.0, 0.5)]);
    }

    #[test]
    fn a_violation_certain_at_reset_is_charged_on_the_first_step() {
        assert_eq!(run(CostRule::Onset, &[-1.0, -1.0, -3.0], -3.0), [(0.0, 0.0), (1.0, 1.0), (0.0, 2.0)]);
        assert_eq!(run(CostRule::Violated, &[-1.0, -1.0], -1.0), [(0.0, 0.0), (1.0, 1.0)]);
    }

    #[test]
    fn an_open_obligation_unmet_at_the_end_is_charged_to_the_last_step() {
        let inf = f64::INFINITY;
        assert_eq!(run(CostRule::Onset, &[inf, inf, inf], -2.0), [(0.0, 0.0), (0.0, 0.0), (1.0, 2.0)]);
        // met: nothing
        assert_eq!(run(CostRule::Onset, &[inf, inf, 5.0], 0.5), [(0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]);
        // finishing twice changes nothing
        let mut c = SafetyCost::new(CostRule::Onset);
        [inf, inf].iter().for_each(|&u| c.push(u));
        c.finish(-1.0);
        let once = c.clone();
        c.finish(-1.0);
        assert_eq!(c, once);
    }

    #[test]
    fn the_robustness_cost_telescopes_to_the_final_depth() {
        let uppers = [0.7, 0.2, -0.1, -0.4, -0.4, -1.3];
        let mut c = SafetyCost::new(CostRule::Onset);
        uppers.iter().for_each(|&x| c.push(x));
        c.finish(-1.3);
        assert_eq!(c.sum().cost, 1.0);
        assert!((c.sum().robustness - 1.3).abs() < 1e-12);
    }

    #[test]
    fn infinite_depth_is_counted_once() {
        let inf = f64::INFINITY;
        assert_eq!(run(CostRule::Onset, &[1.0, -inf, -inf], -inf), [(0.0, 0.0), (1.0, inf), (0.0, 0.0)]);
    }

    #[test]
    fn snapshot_round_trips() {
        let mut c = SafetyCost::new(CostRule::Violated);
        [-1.0].iter().for_each(|&x| c.push(x));
        let mut d = SafetyCost::new(CostRule::Violated);
        d.restore(&c.snapshot()).unwrap();
        assert_eq!(c, d);
        c.push(-3.0);
        d.push(-3.0);
        assert_eq!(c, d);
        assert!(d.restore(&[1.0]).is_err());
        assert!(d.restore(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn unknown_rules_are_refused_with_a_suggestion() {
        let e = "onsett".parse::<CostRule>().unwrap_err().to_string();
        assert!(e.contains("onset") && e.contains("did you mean"), "{e}");
    }
}
