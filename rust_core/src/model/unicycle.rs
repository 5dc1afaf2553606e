//! The assumed dynamics model `f(x, a) -> x'` of SafeDec: a kinematic unicycle
//! over a discrete table of motion primitives.
//!
//! Every candidate action is scored by the monitor on the state this model
//! predicts for it, so [`Unicycle::predict`] computes all `A` successors of a
//! state at once into a caller-provided `(A, n)` row-major buffer (no
//! allocation on the hot path).
//!
//! A primitive is a robot-frame displacement followed by a rotation:
//!
//! ```text
//! x'     = x + forward * cos(theta) - lateral * sin(theta)
//! y'     = y + forward * sin(theta) + lateral * cos(theta)
//! theta' = wrap(theta + turn)        wrap into (-pi, pi]
//! ```
//!
//! The pose `(x, y, theta)` may sit anywhere inside a longer state vector
//! (`pose_indices`); the other components are copied unchanged.
//!
//! **Noise.** The model's own predictions ([`predict`](Unicycle::predict),
//! [`rollout`](Unicycle::rollout), [`rollout_all`](Unicycle::rollout_all),
//! [`predict_batch`](Unicycle::predict_batch)) are always noise-free and take
//! `&self`. Only [`step`](Unicycle::step) (`&mut self`) draws the optional
//! Gaussian process noise, from the model's own seeded generator: it is the
//! "true" system of the paper's noisy-dynamics ablation (0.01 m and 1 degree
//! per step), stepped by the environment, not by the decoder.
//!
//! ```
//! use safedec_core::model::{Primitive, Unicycle};
//! let table = vec![Primitive::new("ahead", 0.25, 0.0, 0.0), Primitive::new("left", 0.0, 0.0, 0.5)];
//! let model = Unicycle::new(table).unwrap();
//! let mut next = vec![0.0; model.n_actions() * 3];
//! model.predict(&[0.0, 0.0, 0.0], &mut next).unwrap();
//! assert_eq!(&next[0..3], &[0.25, 0.0, 0.0]); // ahead
//! ```


use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::geometry::Shape;
use super::{contact::Obstacles, wrap_angle, Dynamics, Pose, MAX_ROLLOUT_SEQUENCES};


/// One discrete action: a displacement in the robot frame (metres, `forward`
/// along the heading, `lateral` to the left), then a rotation `turn`
/// (radians, counter-clockwise positive).
#[derive(Debug, Clone, PartialEq)]
pub struct Primitive {
    pub name: String,
    pub forward: f64,
    pub lateral: f64,
    pub turn: f64,
}

impl Primitive {
    pub fn new(name: impl Into<String>, forward: f64, lateral: f64, turn: f64) -> Self {
        Self { name: name.into(), forward, lateral, turn }
    }

    /// No translation (rotation or stop): the robot's position does not move,
    /// so a purely spatial spec that holds now cannot be violated by it. The
    /// Simplex filter's default fallback is chosen among these actions.
    pub fn is_in_place(&self) -> bool {
        self.forward == 0.0 && self.lateral == 0.0
    }
}

/// Per-step Gaussian process noise: `translation_std` metres added
/// independently to x and y (world frame), `rotation_std` radians to theta.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub translation_std: f64,
    pub rotation_std: f64,
}

impl Noise {
    /// The paper's ablation: 0.01 m and 1 degree per step.
    pub fn paper() -> Self {
        Self { translation_std: 0.01, rotation_std: 1f64.to_radians() }
    }
}


/// A kinematic unicycle over a discrete primitive table (see the module docs).
#[derive(Debug, Clone)]
pub struct Unicycle {
    actions: Vec<Primitive>,
    pose: [usize; 3],
    state_dim: usize,
    noise: Option<Noise>,
    seed: u64,
    rng: ChaCha8Rng,
    /// With a footprint, translations stop and slide at obstacles ([`Obstacles`]).
    obstacles: Option<Arc<Obstacles>>,
}

impl Unicycle {
    /// A noise-free model over state `(x, y, theta)`. Refuses an empty
    /// table, duplicate names and non-finite entries.
    pub fn new(actions: Vec<Primitive>) -> Result<Self> {
        if actions.is_empty() {
            return Err(Error::InvalidArgument(
                "the action table is empty; give at least one primitive".into(),
            ));
        }
        for (i, p) in actions.iter().enumerate() {
            for (field, v) in [("forward", p.forward), ("lateral", p.lateral), ("turn", p.turn)] {
                if !v.is_finite() {
                    return Err(Error::NonFinite(format!(
                        "action {i} (`{}`) has {field} = {v}; primitives need finite numbers",
                        p.name
                    )));
                }
            }
            if let Some(j) = actions[..i].iter().position(|q| q.name == p.name) {
                return Err(Error::InvalidArgument(format!(
                    "actions {j} and {i} are both named `{}`; names must be unique",
                    p.name
                )));
            }
        }
        Ok(Self { actions, pose: [0, 1, 2], state_dim: 3, noise: None, seed: 0, rng: ChaCha8Rng::seed_from_u64(0), obstacles: None })
    }

    /// Place the pose inside a longer state: `pose = [ix, iy, itheta]`,
    /// distinct and below `state_dim`.
    pub fn with_pose(mut self, pose: [usize; 3], state_dim: usize) -> Result<Self> {
        if let Some(&bad) = pose.iter().find(|&&i| i >= state_dim) {
            return Err(Error::InvalidArgument(format!(
                "pose index {bad} is out of range for state_dim {state_dim}; pose indices (x, y, theta) = {pose:?} must be below state_dim"
            )));
        }
        if pose[0] == pose[1] || pose[0] == pose[2] || pose[1] == pose[2] {
            return Err(Error::InvalidArgument(format!(
                "pose indices (x, y, theta) = {pose:?} must be three distinct state components"
            )));
        }
        self.pose = pose;
        self.state_dim = state_dim;
        Ok(self)
    }

    /// A round footprint of `radius` (the state's unit): translations then
    /// stop where the footprint meets one of the obstacles and slide along it
    /// ([`Obstacles::sweep`]), frictionless until [`with_friction`](Self::with_friction). None are set until
    /// [`set_obstacles`](Self::set_obstacles); turns in place are unchanged
    /// (a disc turns within itself).
    pub fn with_footprint(mut self, radius: f64) -> Result<Self> {
        self.obstacles = Some(Arc::new(Obstacles::new(Vec::new(), radius)?));
        Ok(self)
    }

    /// Coulomb friction `mu` (finite, >= 0) between the footprint and the
    /// obstacles: a slide loses `mu` times the motion pressed into the
    /// obstacle ([`Obstacles::with_friction`]). Needs a footprint.
    pub fn with_friction(mut self, mu: f64) -> Result<Self> {
        let Some(obstacles) = self.obstacles.take() else {
            return Err(Error::InvalidArgument(
                "this unicycle has no footprint, so contact friction cannot change its predictions: build it with a \
                 footprint radius (Unicycle(..., footprint=r, friction=mu))"
                    .into(),
            ));
        };
        self.obstacles = Some(Arc::new(Arc::unwrap_or_clone(obstacles).with_friction(mu)?));
        Ok(self)
    }

    /// The footprint radius, if the model has one.
    pub fn footprint(&self) -> Option<f64> {
        self.obstacles.as_ref().map(|o| o.radius())
    }

    /// The contact friction (0 without a footprint).
    pub fn friction(&self) -> f64 {
        self.obstacles.as_ref().map_or(0.0, |o| o.friction())
    }

    /// The obstacles the footprint moves among (empty without a footprint).
    pub fn obstacles(&self) -> Vec<Shape> {
        self.obstacles.as_ref().map_or_else(Vec::new, |o| o.shapes().cloned().collect())
    }

    /// Replace the obstacles (e.g. a scene drawn per episode); refused
    /// without a footprint, since a point has no contact to predict.
    pub fn set_obstacles(&mut self, shapes: Vec<Shape>) -> Result<()> {
        let Some(radius) = self.footprint() else {
            return Err(Error::InvalidArgument(
                "this unicycle has no footprint, so obstacles cannot change its predictions: build it with a \
                 footprint radius (Unicycle(..., footprint=r)) to predict contact"
                    .into(),
            ));
        };
        self.obstacles = Some(Arc::new(Obstacles::new(shapes, radius)?.with_friction(self.friction())?));
        Ok(())
    }

    /// Enable process noise for [`step`](Self::step), drawn from a ChaCha8
    /// generator seeded with `seed`. Stds must be finite and `>= 0`.
    pub fn with_noise(mut self, noise: Noise, seed: u64) -> Result<Self> {
        for (field, v) in [("translation_std", noise.translation_std), ("rotation_std", noise.rotation_std)] {
            if !v.is_finite() || v < 0.0 {
                return Err(Error::InvalidArgument(format!("noise {field} = {v}; it must be a finite number >= 0")));
            }
        }
        self.noise = Some(noise);
        self.reseed(seed);
        Ok(self)
    }

    /// Restart the noise generator from `seed` (e.g. at an env reset).
    pub fn reseed(&mut self, seed: u64) {
        self.seed = seed;
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// The seed of the noise generator and its position in its stream, enough
    /// to restore the generator exactly (pickling).
    pub fn rng_state(&self) -> (u64, u128) {
        (self.seed, self.rng.get_word_pos())
    }

    /// Restore a generator state from [`rng_state`](Self::rng_state).
    pub fn set_rng_state(&mut self, seed: u64, word_pos: u128) {
        self.reseed(seed);
        self.rng.set_word_pos(word_pos);
    }

    pub fn actions(&self) -> &[Primitive] {
        &self.actions
    }
    pub fn n_actions(&self) -> usize {
        self.actions.len()
    }
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }
    pub fn pose_indices(&self) -> [usize; 3] {
        self.pose
    }
    /// The pose the unicycle declares: position `(x, y)`, heading `theta`.
    pub fn pose(&self) -> Pose {
        let [x, y, theta] = self.pose;
        Pose { position: vec![x, y], heading: Some(theta) }
    }
    pub fn noise(&self) -> Option<Noise> {
        self.noise
    }

    /// Whether action `a` does not translate (see [`Primitive::is_in_place`]);
    /// false for an out-of-range index.
    pub fn is_in_place(&self, a: usize) -> bool {
        self.actions.get(a).is_some_and(Primitive::is_in_place)
    }

    /// Indices of the in-place actions, ascending (the filter's fallback set).
    pub fn in_place_actions(&self) -> Vec<usize> {
        (0..self.n_actions()).filter(|&a| self.is_in_place(a)).collect()
    }

    /// Indices of the no-op actions (no translation, no turn: SafeNav's
    /// `end`), ascending: what `hcd_keep` keeps by default, and what the
    /// model predicts exactly (its prediction is the state itself).
    pub fn no_op_actions(&self) -> Vec<usize> {
        (0..self.n_actions()).filter(|&a| self.is_in_place(a) && self.actions[a].turn == 0.0).collect()
    }

    /// The index of the action called `name`.
    pub fn action_index(&self, name: &str) -> Result<usize> {
        self.actions.iter().position(|p| p.name == name).ok_or_else(|| {
            let known: Vec<&str> = self.actions.iter().map(|p| p.name.as_str()).collect();
            Error::InvalidArgument(format!("unknown action `{name}`; known actions: {}", known.join(", ")))
        })
    }

    /// Check a state's length and finiteness.
    pub fn check_state(&self, state: &[f64]) -> Result<()> {
        if state.len() != self.state_dim {
            return Err(Error::Shape(format!(
                "state has {} components, the dynamics expects state_dim = {} (pose at indices {:?})",
                state.len(),
                self.state_dim,
                self.pose
            )));
        }
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite(format!("state[{i}] = {}; states must be finite", state[i])));
        }
        Ok(())
    }

    fn check_action(&self, a: usize) -> Result<()> {
        if a >= self.n_actions() {
            return Err(Error::InvalidArgument(format!(
                "action index {a} is out of range; the table has {} actions (0..={})",
                self.n_actions(),
                self.n_actions() - 1
            )));
        }
        Ok(())
    }

    fn check_out(what: &str, out: &[f64], expected: usize, shape: &str) -> Result<()> {
        if out.len() != expected {
            return Err(Error::Shape(format!(
                "{what} output buffer has {} elements, expected {expected} ({shape})",
                out.len()
            )));
        }
        Ok(())
    }

    /// Apply primitive `a` to a checked `state` into `out` (same length),
    /// with the heading's `(sin, cos)` precomputed. No noise.
    #[inline]
    fn apply(&self, state: &[f64], (sin, cos): (f64, f64), a: usize, out: &mut [f64]) {
        let p = &self.actions[a];
        let [ix, iy, it] = self.pose;
        out.copy_from_slice(state);
        let blocked = match &self.obstacles {
            Some(o) if !p.is_in_place() => {
                o.contact([state[ix], state[iy]], [p.forward * cos - p.lateral * sin, p.forward * sin + p.lateral * cos])
            }
            _ => None,
        };
        match blocked {
            Some(end) => [out[ix], out[iy]] = end,
            None => {
                out[ix] = state[ix] + p.forward * cos - p.lateral * sin;
                out[iy] = state[iy] + p.forward * sin + p.lateral * cos;
            }
        }
        out[it] = wrap_angle(state[it] + p.turn);
    }

    /// The noise-free successor of `state` under every action: `out` is
    /// `(A, n)` row-major, row `a` = `f(state, a)`.
    pub fn predict(&self, state: &[f64], out: &mut [f64]) -> Result<()> {
        self.check_state(state)?;
        let n = self.state_dim;
        Self::check_out("predict", out, self.n_actions() * n, "n_actions x state_dim")?;
        let heading = state[self.pose[2]].sin_cos();
        for (a, row) in out.chunks_exact_mut(n).enumerate() {
            self.apply(state, heading, a, row);
        }
        Ok(())
    }

    /// [`predict`](Self::predict) into a new `(A, n)` vector.
    pub fn predict_vec(&self, state: &[f64]) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.n_actions() * self.state_dim];
        self.predict(state, &mut out)?;
        Ok(out)
    }

    /// Expand `M` states (`(M, n)` row-major) by every action: `out` is
    /// `(M, A, n)`. One level of a lookahead tree.
    pub fn predict_batch(&self, states: &[f64], out: &mut [f64]) -> Result<()> {
        let n = self.state_dim;
        if !states.len().is_multiple_of(n) {
            return Err(Error::Shape(format!(
                "states has {} elements, not a multiple of state_dim = {n}; expected (M, {n})",
                states.len()
            )));
        }
        let block = self.n_actions() * n;
        Self::check_out("predict_batch", out, states.len() / n * block, "M x n_actions x state_dim")?;
        for (state, rows) in states.chunks_exact(n).zip(out.chunks_exact_mut(block)) {
            self.predict(state, rows)?;
        }
        Ok(())
    }

    /// The noise-free states visited by the action sequence `seq` from
    /// `state`: `out` is `(H, n)`, row `k` = state after `seq[0..=k]`.
    pub fn rollout(&self, state: &[f64], seq: &[usize], out: &mut [f64]) -> Result<()> {
        self.check_state(state)?;
        let n = self.state_dim;
        Self::check_out("rollout", out, seq.len() * n, "len(actions) x state_dim")?;
        for &a in seq {
            self.check_action(a)?;
        }
        let mut prev: &[f64] = state;
        let mut rows = out.chunks_exact_mut(n);
        for &a in seq {
            let row = rows.next().expect("length checked");
            self.apply(prev, prev[self.pose[2]].sin_cos(), a, row);
            prev = row;
        }
        Ok(())
    }

    /// Number of sequences [`rollout_all`](Self::rollout_all) enumerates:
    /// `A^horizon`, refused past [`MAX_ROLLOUT_SEQUENCES`].
    pub fn n_sequences(&self, horizon: usize) -> Result<usize> {
        let too_many = || {
            Error::InvalidArgument(format!(
                "{} actions ^ horizon {horizon} exceeds {MAX_ROLLOUT_SEQUENCES} sequences; use a smaller horizon, or expand a pruned tree level by level with predict_batch",
                self.n_actions()
            ))
        };
        let count = u32::try_from(horizon)
            .ok()
            .and_then(|h| self.n_actions().checked_pow(h))
            .ok_or_else(too_many)?;
        if count > MAX_ROLLOUT_SEQUENCES {
            return Err(too_many());
        }
        Ok(count)
    }

    /// Every action sequence of length `horizon >= 1`, rolled out:
    /// `out` is `(A^H, H, n)`; sequence `s` is `(a_0, .., a_{H-1})` with
    /// `s = sum_k a_k * A^(H-1-k)` (lexicographic, first action slowest), so
    /// the sequences starting with action `a` are the contiguous block
    /// `a * A^(H-1) .. (a+1) * A^(H-1)`.
    pub fn rollout_all(&self, state: &[f64], horizon: usize, out: &mut [f64]) -> Result<()> {
        self.check_state(state)?;
        if horizon == 0 {
            return Err(Error::InvalidArgument("horizon must be at least 1".into()));
        }
        let count = self.n_sequences(horizon)?;
        let (n, h, na) = (self.state_dim, horizon, self.n_actions());
        Self::check_out("rollout_all", out, count * h * n, "n_actions^horizon x horizon x state_dim")?;
        for s in 0..count {
            // digits of s in base A, most significant first
            let mut place = count / na;
            let seq = out[s * h * n..(s + 1) * h * n].as_mut();
            for k in 0..h {
                let a = (s / place) % na;
                place = (place / na).max(1);
                let (done, rest) = seq.split_at_mut(k * n);
                let prev: &[f64] = if k == 0 { state } else { &done[(k - 1) * n..] };
                self.apply(prev, prev[self.pose[2]].sin_cos(), a, &mut rest[..n]);
            }
        }
        Ok(())
    }

    /// One step of the *true* system: `f(state, a)` plus, if the model has
    /// [`Noise`], Gaussian noise on x, y (each `translation_std`) and theta
    /// (`rotation_std`, then wrapped), drawn from the model's seeded
    /// generator (three standard normals per call, in the order x, y, theta,
    /// so a seed reproduces a trajectory exactly). Noise applies to every
    /// action, `end` included: it models a disturbance, not the primitive.
    pub fn step(&mut self, state: &[f64], a: usize, out: &mut [f64]) -> Result<()> {
        self.check_state(state)?;
        self.check_action(a)?;
        Self::check_out("step", out, self.state_dim, "state_dim")?;
        self.apply(state, state[self.pose[2]].sin_cos(), a, out);
        if let Some(noise) = self.noise {
            let [ix, iy, it] = self.pose;
            let mut draw = || -> f64 { StandardNormal.sample(&mut self.rng) };
            let (dx, dy, dth) = (draw(), draw(), draw());
            out[ix] += noise.translation_std * dx;
            out[iy] += noise.translation_std * dy;
            out[it] = wrap_angle(out[it] + noise.rotation_std * dth);
        }
        Ok(())
    }
}

impl Dynamics for Unicycle {
    fn n_actions(&self) -> usize {
        Unicycle::n_actions(self)
    }
    fn state_dim(&self) -> usize {
        Unicycle::state_dim(self)
    }
    fn predict(&self, state: &[f64], out: &mut [f64]) -> Result<()> {
        Unicycle::predict(self, state, out)
    }
    fn pose(&self) -> Option<Pose> {
        Some(Unicycle::pose(self))
    }
}
