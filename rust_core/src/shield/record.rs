//! What a shield reports: the [`Scores`] of a state, the [`Step`] it
//! decided, the [`EpisodeStats`] so far, and the per-episode state a pickle
//! carries ([`ShieldState`]).

use serde::{Deserialize, Serialize};

use crate::decode::NoveltySnapshot;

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
    /// Whether masked actions are replaced ([`ShieldConfig::enforce`](super::ShieldConfig::enforce)).
    pub enforced: bool,
    /// The distribution `action` was drawn from ([`Shield::decide`]: the
    /// mode's adjusted distribution; [`Shield::act`]: one-hot on `action`).
    pub probs: Vec<f64>,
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
