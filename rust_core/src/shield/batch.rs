//! `B` shields stepped together (a vector env).

use crate::decode::{sample_rng, Draws, Selection};
use crate::error::{Error, Result};

use super::{Shield, Step};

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

