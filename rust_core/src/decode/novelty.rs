//! The per-episode state of the `novelty` option: how often the executed
//! trajectory visited each pose cell, and the count at each action's
//! predicted next pose ([`Params::visits`](super::Params::visits)).
//!
//! Cells are a grid over the model's declared [`Pose`]: one side per pose
//! component, in the state's units (a heading is wrapped first).

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::model::{wrap_angle, Pose};

/// The most pose components a cell key holds.
pub const MAX_POSE_COMPONENTS: usize = 6;

type Key = [i64; MAX_POSE_COMPONENTS];

/// Visit counts of one episode (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Novelty {
    pose: Pose,
    /// Cell side per pose component (position first, then the heading).
    sides: Vec<f64>,
    counts: HashMap<Key, u32>,
    per_action: Vec<f64>,
    /// The last visited state (to re-predict after unpickling).
    last_state: Option<Vec<f64>>,
}

/// A [`Novelty`]'s counts as data (pickling).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoveltySnapshot {
    /// `(cell, visits)`, sorted by cell.
    pub cells: Vec<(Vec<i64>, u32)>,
    pub per_action: Vec<f64>,
    pub last_state: Option<Vec<f64>>,
}

impl Novelty {
    /// Counts over `pose` with cell `sides` (one per pose component, finite, `> 0`).
    pub fn new(pose: Pose, sides: Vec<f64>, n_actions: usize) -> Result<Novelty> {
        if pose.len() > MAX_POSE_COMPONENTS {
            return Err(Error::InvalidArgument(format!(
                "the novelty term counts cells of at most {MAX_POSE_COMPONENTS} pose components, the pose has {}",
                pose.len()
            )));
        }
        if sides.len() != pose.len() {
            return Err(Error::Shape(format!(
                "novelty_cell has {} sides, the pose has {} components (position {:?}, heading {:?}): give one cell side per component",
                sides.len(),
                pose.len(),
                pose.position,
                pose.heading
            )));
        }
        if let Some(i) = sides.iter().position(|c| !(c.is_finite() && *c > 0.0)) {
            return Err(Error::InvalidArgument(format!("novelty_cell[{i}] = {}; a cell side must be a finite number > 0", sides[i])));
        }
        Ok(Novelty { pose, sides, counts: HashMap::new(), per_action: vec![0.0; n_actions], last_state: None })
    }

    pub fn reset(&mut self) {
        self.counts.clear();
        self.per_action.iter_mut().for_each(|v| *v = 0.0);
        self.last_state = None;
    }

    /// Per action, the visits of its predicted next pose's cell.
    pub fn visits(&self) -> &[f64] {
        &self.per_action
    }

    pub fn last_state(&self) -> Option<&[f64]> {
        self.last_state.as_deref()
    }

    /// The grid cell of `state`'s pose.
    fn key(&self, state: &[f64]) -> Key {
        let mut key = [0i64; MAX_POSE_COMPONENTS];
        let heading = self.pose.heading;
        for ((slot, i), side) in key.iter_mut().zip(self.pose.components()).zip(&self.sides) {
            if let Some(&v) = state.get(i) {
                let v = if Some(i) == heading { wrap_angle(v) } else { v };
                // saturating float->int cast: a far-off pose still gets a cell
                *slot = (v / side).floor() as i64;
            }
        }
        key
    }

    /// Count the executed `state`.
    pub fn visit(&mut self, state: &[f64]) {
        *self.counts.entry(self.key(state)).or_insert(0) += 1;
        match &mut self.last_state {
            Some(last) => {
                last.clear();
                last.extend_from_slice(state);
            }
            None => self.last_state = Some(state.to_vec()),
        }
    }

    /// Look up each action's predicted next state, `(A, n)` row-major.
    pub fn predicted(&mut self, candidates: &[f64]) {
        let n_actions = self.per_action.len();
        if candidates.is_empty() || !candidates.len().is_multiple_of(n_actions) {
            return;
        }
        let dim = candidates.len() / n_actions;
        for a in 0..n_actions {
            let key = self.key(&candidates[a * dim..(a + 1) * dim]);
            self.per_action[a] = self.counts.get(&key).copied().unwrap_or(0) as f64;
        }
    }

    pub fn snapshot(&self) -> NoveltySnapshot {
        let width = self.pose.len();
        let mut cells: Vec<(Vec<i64>, u32)> = self.counts.iter().map(|(k, &c)| (k[..width].to_vec(), c)).collect();
        cells.sort();
        NoveltySnapshot { cells, per_action: self.per_action.clone(), last_state: self.last_state.clone() }
    }

    pub fn restore(&mut self, snap: &NoveltySnapshot) -> Result<()> {
        let width = self.pose.len();
        let bad = || Error::InvalidArgument("a damaged novelty snapshot (the shield's pickle)".into());
        if snap.per_action.len() != self.per_action.len() {
            return Err(bad());
        }
        let mut counts = HashMap::new();
        for (cell, count) in &snap.cells {
            if cell.len() != width {
                return Err(bad());
            }
            let mut key = [0i64; MAX_POSE_COMPONENTS];
            key[..width].copy_from_slice(cell);
            counts.insert(key, *count);
        }
        self.counts = counts;
        self.per_action = snap.per_action.clone();
        self.last_state = snap.last_state.clone();
        Ok(())
    }
}
