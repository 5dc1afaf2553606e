//! The unconstrained policy, for reference: the agent's own distribution;
//! nothing is enforced (the robustness and dead ends are still reported).

use super::{MaskInput, Params, Strategy, Support};
use crate::error::Result;

/// Every action the env allows, and the agent's own `softmax(z)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unconstrained;

impl Strategy for Unconstrained {
    fn mask(&self, m: &MaskInput<'_>, mask: &mut [bool], _bias: &mut [f64]) -> Result<()> {
        mask.iter_mut().enumerate().for_each(|(a, slot)| *slot = m.legal(a));
        Ok(())
    }

    fn distribution(&self, _z: &[f64], _r: &[f64], _p: &Params<'_>, agent: &[f64], probs: &mut [f64]) -> Support {
        probs.copy_from_slice(agent);
        Support::Agent
    }
}
