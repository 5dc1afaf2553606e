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
    /// 1 on the step that turns the prefix from satisfying into violating.
    #[default]
    Onset,
    /// 1 on every step whose prefix violates.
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
                "unknown cost `{s}`; allowed: \"onset\" (1.0 on the step that starts a violation, the default), \
                 \"violated\" (1.0 on every violating step){}",
                did_you_mean(s, CostRule::ALL.iter().map(|r| r.as_str()))
            ))
        })
    }
}

/// The cost of one step: `cost` (0 or 1, by the rule) and `robustness`, the
/// increase of the violation depth `max(0, -rho)` (never negative).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepCost {
    pub cost: f64,
    pub robustness: f64,
}

/// The running safety cost of an episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SafetyCost {
    rule: CostRule,
    /// Whether the episode's first (reset) state was pushed: it carries no cost.
    started: bool,
    /// The violation depth `-rho > 0` of the last prefix, `None` while it satisfies.
    depth: Option<f64>,
    last: StepCost,
    sum: StepCost,
}

impl SafetyCost {
    pub fn new(rule: CostRule) -> Self {
        SafetyCost { rule, ..Default::default() }
    }

    pub fn rule(&self) -> CostRule {
        self.rule
    }

    pub fn reset(&mut self) {
        *self = SafetyCost::new(self.rule);
    }

    /// The executed prefix's robustness after a step (the reset state's first).
    pub fn push(&mut self, prefix: f64) {
        let before = self.depth;
        self.depth = (prefix < 0.0).then_some(-prefix);
        if !self.started {
            self.started = true;
            self.last = StepCost::default();
            return;
        }
        self.last = match (before, self.depth) {
            (_, None) => StepCost::default(),
            (None, Some(depth)) => StepCost { cost: 1.0, robustness: depth },
            (Some(before), Some(depth)) => StepCost {
                cost: if self.rule == CostRule::Violated { 1.0 } else { 0.0 },
                // inf after inf is no deeper
                robustness: if depth > before { depth - before } else { 0.0 },
            },
        };
        self.sum.cost += self.last.cost;
        self.sum.robustness += self.last.robustness;
    }

    /// The cost of the last step (0 for the reset state).
    pub fn last(&self) -> StepCost {
        self.last
    }

    /// The episode's sums so far.
    pub fn sum(&self) -> StepCost {
        self.sum
    }

    /// The state as numbers, for pickling a shield mid-episode.
    pub fn snapshot(&self) -> [f64; 6] {
        let depth = self.depth.unwrap_or(f64::NAN);
        [self.started as u8 as f64, depth, self.last.cost, self.last.robustness, self.sum.cost, self.sum.robustness]
    }

    /// Restores [`snapshot`](Self::snapshot).
    pub fn restore(&mut self, s: &[f64]) -> Result<()> {
        let [started, depth, cost, robustness, sum_cost, sum_robustness] = s else {
            return Err(Error::Shape(format!("a safety-cost snapshot has 6 numbers, got {}", s.len())));
        };
        self.started = *started != 0.0;
        self.depth = (!depth.is_nan()).then_some(*depth);
        self.last = StepCost { cost: *cost, robustness: *robustness };
        self.sum = StepCost { cost: *sum_cost, robustness: *sum_robustness };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(rule: CostRule, prefixes: &[f64]) -> Vec<(f64, f64)> {
        let mut c = SafetyCost::new(rule);
        prefixes
            .iter()
            .map(|&p| {
                c.push(p);
                (c.last().cost, c.last().robustness)
            })
            .collect()
    }

    #[test]
    fn the_reset_state_carries_no_cost() {
        assert_eq!(run(CostRule::Onset, &[-1.0]), [(0.0, 0.0)]);
        // already violated at reset: no onset until it recovers, deeper counts
        assert_eq!(run(CostRule::Onset, &[-1.0, -3.0, 2.0, -0.5]), [(0.0, 0.0), (0.0, 2.0), (0.0, 0.0), (1.0, 0.5)]);
    }

    #[test]
    fn onset_counts_each_new_violation_once_violated_every_step() {
        let p = [1.0, -0.5, -0.25, -2.0, 0.5, -1.0];
        assert_eq!(run(CostRule::Onset, &p), [(0.0, 0.0), (1.0, 0.5), (0.0, 0.0), (0.0, 1.75), (0.0, 0.0), (1.0, 1.0)]);
        let v: Vec<f64> = run(CostRule::Violated, &p).iter().map(|c| c.0).collect();
        assert_eq!(v, [0.0, 1.0, 1.0, 1.0, 0.0, 1.0]);
    }

    #[test]
    fn for_g_the_robustness_cost_telescopes_to_the_final_depth() {
        // G p: the prefix robustness never increases
        let p = [0.7, 0.2, -0.1, -0.4, -0.4, -1.3];
        let mut c = SafetyCost::new(CostRule::Onset);
        p.iter().for_each(|&x| c.push(x));
        assert_eq!(c.sum().cost, 1.0);
        assert!((c.sum().robustness - 1.3).abs() < 1e-12);
    }

    #[test]
    fn infinite_depth_is_counted_once() {
        let inf = f64::INFINITY;
        assert_eq!(run(CostRule::Onset, &[1.0, -inf, -inf]), [(0.0, 0.0), (1.0, inf), (0.0, 0.0)]);
    }

    #[test]
    fn snapshot_round_trips() {
        let mut c = SafetyCost::new(CostRule::Violated);
        [1.0, -0.5, -2.0].iter().for_each(|&x| c.push(x));
        let mut d = SafetyCost::new(CostRule::Violated);
        d.restore(&c.snapshot()).unwrap();
        assert_eq!(c, d);
        c.push(-3.0);
        d.push(-3.0);
        assert_eq!(c, d);
        assert!(d.restore(&[1.0]).is_err());
    }

    #[test]
    fn unknown_rules_are_refused_with_a_suggestion() {
        let e = "onsett".parse::<CostRule>().unwrap_err().to_string();
        assert!(e.contains("onset") && e.contains("did you mean"), "{e}");
    }
}
