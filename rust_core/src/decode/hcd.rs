//! HCD, the paper's hard constrained decoding: mask every action below the
//! margin. With `keep_mass` the kept (no-op) actions keep the agent's own
//! probability and the masked mass goes to the safe moves only
//! ([`keep_into`]); with `novelty` those moves are tilted away from pose
//! cells the episode already visited.

use super::{check_finite_param, check_len, check_logits, check_robustness, MaskInput, Params, Strategy, Support};
use crate::error::{Error, Result};

/// HCD's strategy: the mask of the actions at or above the margin (in a dead
/// end, the least-violating ones), and the masked softmax, or with
/// `keep_mass` the keep-mass redistribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hcd {
    pub keep_mass: bool,
}

impl Strategy for Hcd {
    fn mask(&self, m: &MaskInput<'_>, mask: &mut [bool], _bias: &mut [f64]) -> Result<()> {
        let threshold = if m.best < m.margin { m.best } else { m.margin };
        for (a, (slot, &r)) in mask.iter_mut().zip(m.effective).enumerate() {
            *slot = r >= threshold && m.legal(a);
        }
        Ok(())
    }

    fn distribution(&self, z: &[f64], r: &[f64], p: &Params<'_>, _agent: &[f64], out: &mut [f64]) -> Support {
        if self.keep_mass {
            keep_unchecked(z, r, p.margin, p.keep, p.kappa, p.visits, out);
        } else {
            hcd_unchecked(z, r, p.margin, out);
        }
        Support::Logits
    }
}


/// Largest robustness over the actions the agent allows (finite logit).
pub(crate) fn best_allowed_robustness(z: &[f64], r: &[f64]) -> f64 {
    z.iter().zip(r).filter(|(zi, _)| zi.is_finite()).map(|(_, ri)| *ri).fold(f64::NEG_INFINITY, f64::max)
}

/// HCD logits into `out`: `out_i = z_i` if `r_i >= margin`, else `-inf`.
/// Returns whether it was a dead end (no allowed action reaches the margin);
/// then the allowed actions of maximal robustness keep their logits instead
/// (the least-violating ones), so `out` always has a finite entry.
pub fn hcd_into(z: &[f64], r: &[f64], margin: f64, out: &mut [f64]) -> Result<bool> {
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("margin", margin, false)?;
    check_len("output buffer", out.len(), z.len())?;
    Ok(hcd_unchecked(z, r, margin, out))
}

pub(crate) fn hcd_unchecked(z: &[f64], r: &[f64], margin: f64, out: &mut [f64]) -> bool {
    let best = best_allowed_robustness(z, r);
    let dead_end = best < margin;
    let threshold = if dead_end { best } else { margin };
    for ((o, &zi), &ri) in out.iter_mut().zip(z).zip(r) {
        *o = if ri >= threshold { zi } else { f64::NEG_INFINITY };
    }
    dead_end
}

/// [`hcd_into`] into a new vector of logits (`-inf` = masked).
pub fn hcd(z: &[f64], r: &[f64], margin: f64) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    hcd_into(z, r, margin, &mut out)?;
    Ok(out)
}


/// `ln(sum exp(v_i))`; `-inf` for no entries (or all `-inf`).
pub(crate) fn log_sum_exp(v: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = v.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + v.map(|x| (x - max).exp()).sum::<f64>().ln()
}

/// Keep-HCD's (and, with `kappa > 0`, novelty-HCD's) adjusted logits into
/// `out`; returns whether it was a dead end. With `p = softmax(z)`, `S` the
/// actions HCD keeps ([`hcd_into`], dead-end rule included), `K` the kept
/// actions in `S` (`keep`) and `M = S \ K` the safe moves:
///
/// * `q_k = p_k` for `k` in `K`: masking never inflates the probability of
///   ending or doing nothing (HCD multiplies it by `1 / (1 - p(masked))`);
/// * `q_i = (1 - p(K)) * p_i w_i / sum_{j in M} p_j w_j` for `i` in `M`,
///   with `w_i = exp(-kappa * visits_i)`: the mass of every masked action
///   goes to the safe moves, tilted away from predicted poses the trajectory
///   already visited. That tilt is the minimiser of
///   `KL(q || p) + kappa * E_q[visits]` over the moves (a count-based
///   penalty in the same exponential form as RCD's bias);
/// * `q = 0` outside `S`.
///
/// If `M` is empty (only kept actions are safe) this is HCD. The result is
/// written as logits whose softmax is exactly `q`: `out_i = z_i` on `K`,
/// `z_i - kappa * visits_i + c` on `M` with
/// `c = LSE_{j allowed, not in K}(z_j) - LSE_{j in M}(z_j - kappa * visits_j)`,
/// `-inf` elsewhere. `visits` is empty (no visits) or one finite count `>= 0`
/// per action.
pub fn keep_into(
    z: &[f64],
    r: &[f64],
    margin: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    out: &mut [f64],
) -> Result<bool> {
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("margin", margin, false)?;
    check_len("output buffer", out.len(), z.len())?;
    check_keep(keep, kappa, visits, z.len())?;
    Ok(keep_unchecked(z, r, margin, keep, kappa, visits, out))
}

pub(crate) fn check_keep(keep: &[usize], kappa: f64, visits: &[f64], n: usize) -> Result<()> {
    check_finite_param("kappa", kappa, true)?;
    if let Some(&a) = keep.iter().find(|&&a| a >= n) {
        return Err(Error::InvalidArgument(format!(
            "kept action {a} is out of range for {n} actions (0..={})",
            n.saturating_sub(1)
        )));
    }
    if !visits.is_empty() {
        check_len("visits", visits.len(), n)?;
        if let Some(i) = visits.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::InvalidArgument(format!("visits[{i}] = {}; visit counts must be finite and >= 0", visits[i])));
        }
    }
    Ok(())
}

fn keep_unchecked(
    z: &[f64],
    r: &[f64],
    margin: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    out: &mut [f64],
) -> bool {
    let dead_end = hcd_unchecked(z, r, margin, out);
    let safe_move = |i: usize| out[i].is_finite() && !keep.contains(&i);
    if !(0..z.len()).any(safe_move) {
        return dead_end;
    }
    let kept = |i: usize| out[i].is_finite() && keep.contains(&i);
    let is_move = |i: usize| out[i].is_finite() && !keep.contains(&i);
    let tilted = |i: usize| z[i] - if visits.is_empty() { 0.0 } else { kappa * visits[i] };
    let free_mass = log_sum_exp((0..z.len()).filter(|&i| z[i].is_finite() && !kept(i)).map(|i| z[i]));
    let move_mass = log_sum_exp((0..z.len()).filter(|&i| is_move(i)).map(tilted));
    let c = free_mass - move_mass;
    for (i, o) in out.iter_mut().enumerate() {
        if o.is_finite() && !keep.contains(&i) {
            *o = tilted(i) + c;
        }
    }
    dead_end
}

/// [`keep_into`] into a new vector of logits (`-inf` = masked).
pub fn keep_logits(z: &[f64], r: &[f64], margin: f64, keep: &[usize], kappa: f64, visits: &[f64]) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    keep_into(z, r, margin, keep, kappa, visits, &mut out)?;
    Ok(out)
}

