//! The model side of a shield: the one [`Dynamics`] trait a shield predicts
//! with, the [`Pose`] a model declares for the rules that need one, the
//! unicycle (the one model the core predicts natively), the lookahead search
//! over a model, and the set-valued outcomes of a step.

use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result};

pub mod contact;
pub mod lookahead;
pub mod outcomes;
pub mod unicycle;

pub use contact::Obstacles;
pub use lookahead::lookahead_into;
pub use outcomes::{Aggregate, LookaheadCost};
pub use unicycle::{Noise, Primitive, Unicycle};


/// What a model's state means where a rule needs it: which components are
/// a position (in one unit, e.g. metres) and which one, if any, is a heading
/// (an angle in radians that wraps). The core assumes no pose: a model
/// declares it ([`Dynamics::pose`]; the unicycle from its own layout), or the
/// caller passes it with a model whose predictions are handed in.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// The position components, at least one.
    pub position: Vec<usize>,
    /// The heading component, if the state has one (wrapped to `(-pi, pi]`).
    #[serde(default)]
    pub heading: Option<usize>,
}

impl Pose {
    /// A checked pose: at least one position component, all distinct.
    pub fn new(position: Vec<usize>, heading: Option<usize>) -> Result<Pose> {
        if position.is_empty() {
            return Err(Error::InvalidArgument("a pose needs at least one position component".into()));
        }
        let mut all = position.clone();
        all.extend(heading);
        let mut sorted = all.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != all.len() {
            return Err(Error::InvalidArgument(format!(
                "pose components must be distinct, got position {position:?} and heading {heading:?}"
            )));
        }
        Ok(Pose { position, heading })
    }

    /// The components in order: the position, then the heading.
    pub fn components(&self) -> impl Iterator<Item = usize> + '_ {
        self.position.iter().copied().chain(self.heading)
    }

    /// Number of components (position and heading).
    pub fn len(&self) -> usize {
        self.position.len() + self.heading.is_some() as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks that every component is below `dim` (the state's length).
    pub fn check(&self, dim: usize) -> Result<()> {
        match self.components().find(|&i| i >= dim) {
            Some(i) => Err(Error::InvalidArgument(format!(
                "pose component {i} is out of range for a state of {dim} components"
            ))),
            None => Ok(()),
        }
    }

    /// The message of a rule that needs a pose the model did not declare.
    pub fn missing(rule: &str) -> Error {
        Error::InvalidArgument(format!(
            "{rule} needs to know which state components are the position (and which one is a heading that wraps): \
             declare a pose, e.g. pose=sd.Pose(position=(0, 1), heading=2) with the dynamics (the Unicycle declares its own)"
        ))
    }
}

/// A deterministic model that predicts every action's successor at once:
/// what lookahead search ([`lookahead_into`]) needs.
pub trait Dynamics {
    /// Which state components are a position and which one is a heading,
    /// if the model declares it: the rules that need a pose (the novelty
    /// term, the fault rule) read it here and refuse without one.
    fn pose(&self) -> Option<Pose> {
        None
    }
    fn n_actions(&self) -> usize;
    fn state_dim(&self) -> usize;
    /// The successor of `state` under every action into `out` `(A, n)`.
    fn predict(&self, state: &[f64], out: &mut [f64]) -> Result<()>;
    /// How many possible next states [`predict_outcomes`](Self::predict_outcomes)
    /// gives per action (1: a deterministic model).
    fn n_outcomes(&self) -> usize {
        1
    }
    /// The `K = n_outcomes()` possible next states of every action into `out`
    /// `(A, K, n)` and their weights into `weights` `(A, K)` (probabilities,
    /// or 1 for a set without probabilities). Weight 0 marks a padding row
    /// of an action whose support is smaller than `K`: it is never scored as
    /// an outcome. The default is [`predict`](Self::predict) with weight 1.
    fn predict_outcomes(&self, state: &[f64], out: &mut [f64], weights: &mut [f64]) -> Result<()> {
        self.predict(state, out)?;
        weights.iter_mut().for_each(|w| *w = 1.0);
        Ok(())
    }
}

/// A model known one action at a time, `f(state, action) -> next state`
/// (e.g. a Python function of one action): [`PerAction`] makes it a
/// [`Dynamics`] that predicts every action in turn.
pub trait ActionStep {
    fn n_actions(&self) -> usize;
    fn state_dim(&self) -> usize;
    /// The successor of `state` under `action` into `out` (n,).
    fn step(&self, state: &[f64], action: usize, out: &mut [f64]) -> Result<()>;
}

/// An [`ActionStep`] as [`Dynamics`].
pub struct PerAction<S>(pub S);

impl<S: ActionStep> Dynamics for PerAction<S> {
    fn n_actions(&self) -> usize {
        self.0.n_actions()
    }
    fn state_dim(&self) -> usize {
        self.0.state_dim()
    }
    fn predict(&self, state: &[f64], out: &mut [f64]) -> Result<()> {
        let n = self.0.state_dim();
        if state.len() != n || out.len() != n * self.0.n_actions() {
            return Err(Error::Shape(format!("a state of {} components, expected {n}", state.len())));
        }
        for (action, row) in out.chunks_exact_mut(n).enumerate() {
            self.0.step(state, action, row)?;
        }
        Ok(())
    }
}

/// Largest number of action sequences [`Unicycle::rollout_all`] enumerates
/// (`A^H`); beyond it the caller should expand a pruned tree with
/// [`Unicycle::predict_batch`] instead.
pub const MAX_ROLLOUT_SEQUENCES: usize = 1 << 20;

/// Wrap an angle into `(-pi, pi]`; angles already in range are returned
/// bit-for-bit unchanged.
pub fn wrap_angle(theta: f64) -> f64 {
    if theta > -PI && theta <= PI {
        theta
    } else {
        PI - (PI - theta).rem_euclid(TAU)
    }
}
