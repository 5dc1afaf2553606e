//! RCD, the paper's robustness constrained decoding: the agent's logits
//! plus a bias increasing in the robustness, `beta * exp(alpha * r)` (the
//! paper's, [`rcd_into`]) or the bounded `beta * (1 - exp(-alpha * r))`
//! ([`rcd_bounded_into`]). With `keep_mass` the kept (no-op) actions keep the
//! agent's own probability and the bias (with `novelty`, also the visit
//! penalty) tilts only the moves' share ([`rcd_keep_into`]).

use std::fmt;
use std::str::FromStr;

use super::hcd::{best_allowed_robustness, check_keep, log_sum_exp};
use super::{check_finite_param, check_len, check_logits, check_robustness, MaskInput, Params, Strategy, Support};
use crate::error::{Error, Result};

/// Which bias RCD adds to the agent's logits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Bias {
    /// The paper's `beta * exp(alpha * r)`.
    #[default]
    Exp,
    /// `beta * (1 - exp(-alpha * r))`: never above `beta` however far the hazard.
    Bounded,
}

impl Bias {
    pub fn as_str(self) -> &'static str {
        match self {
            Bias::Exp => "exp",
            Bias::Bounded => "bounded",
        }
    }
}

impl fmt::Display for Bias {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Bias {
    type Err = Error;
    fn from_str(s: &str) -> Result<Bias> {
        [Bias::Exp, Bias::Bounded].into_iter().find(|b| b.as_str() == s).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "unknown RCD bias `{s}`; allowed: \"exp\" (the paper's beta*exp(alpha*r)), \"bounded\" (beta*(1-exp(-alpha*r)))"
            ))
        })
    }
}

/// RCD's strategy: every action the bias leaves a positive probability (the
/// kept actions always, with `keep_mass`), and the biased softmax.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rcd {
    pub bias: Bias,
    pub keep_mass: bool,
}

impl Strategy for Rcd {
    fn mask(&self, m: &MaskInput<'_>, mask: &mut [bool], bias: &mut [f64]) -> Result<()> {
        let p = &m.params;
        match self.bias {
            Bias::Exp => rcd_into(m.allowed, m.robustness, p.alpha, p.beta, bias)?,
            Bias::Bounded => rcd_bounded_into(m.allowed, m.robustness, p.alpha, p.beta, bias)?,
        }
        // with keep_mass a kept action never loses its probability
        let keep = if self.keep_mass { p.keep } else { &[] };
        for (a, (slot, &b)) in mask.iter_mut().zip(bias.iter()).enumerate() {
            *slot = b > f64::NEG_INFINITY || (m.legal(a) && keep.contains(&a));
        }
        Ok(())
    }

    fn distribution(&self, z: &[f64], r: &[f64], p: &Params<'_>, _agent: &[f64], out: &mut [f64]) -> Support {
        match (self.keep_mass, self.bias) {
            (true, kind) => rcd_keep_unchecked(kind, z, r, p.alpha, p.beta, p.keep, p.kappa, p.visits, out),
            (false, Bias::Exp) => rcd_unchecked(z, r, p.alpha, p.beta, out),
            (false, Bias::Bounded) => rcd_bounded_unchecked(z, r, p.alpha, p.beta, out),
        }
        Support::Logits
    }
}


/// RCD's adjusted logits into `out`: `z + beta * exp(alpha * r)` shifted by
/// the largest bias, `out_i = z_i + (b_i - b_max)` over the actions the
/// agent allows. `softmax(out)` is the paper's distribution
/// `softmax(z + beta * exp(alpha * r))` (softmax ignores a common shift).
///
/// Why the shift: added as written, a bias of ~1e16 absorbs the logits
/// (`1e16 + 0.3 == 1e16`), so equal robustness far from every hazard would
/// flatten the agent's distribution, and `exp` overflows to `inf` beyond
/// `alpha * r ~ 709`. The differences `b_i - b_max` are computed in the log
/// domain without ever forming `b`:
/// `b_i - b_max = -exp(L_max + ln(-expm1(alpha * (r_i - r_max))))` with
/// `L_max = ln(beta) + alpha * r_max`, which is exact to rounding for every
/// finite input and gives the formula's limits elsewhere:
///
/// * equal robustness (also both `+inf`): equal bias, difference 0, so the
///   agent's logits decide among them;
/// * `beta == 0` or `alpha == 0`: every bias is equal: `out = z`;
/// * `r_max = +inf`: the other actions' bias is infinitely smaller: `-inf`;
/// * `r_i = -inf`: its bias is 0, so `b_i - b_max = -b_max`;
/// * a masked logit (`-inf`) stays masked whatever its bonus, and does not
///   take part in `r_max`.
///
/// `alpha` and `beta` must be finite and `>= 0`.
pub fn rcd_into(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &mut [f64]) -> Result<()> {
    check_rcd_args(z, r, alpha, beta, out)?;
    rcd_unchecked(z, r, alpha, beta, out);
    Ok(())
}

/// The arguments of [`rcd_into`] and [`rcd_bounded_into`]: finite logits
/// (or `-inf`), one robustness per logit, finite `alpha, beta >= 0`, an
/// output of the logits' length.
fn check_rcd_args(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &[f64]) -> Result<()> {
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("alpha", alpha, true)?;
    check_finite_param("beta", beta, true)?;
    check_len("output buffer", out.len(), z.len())
}

pub(crate) fn rcd_unchecked(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &mut [f64]) {
    out.copy_from_slice(z);
    if beta == 0.0 || alpha == 0.0 {
        return;
    }
    let r_max = best_allowed_robustness(z, r);
    let l_max = beta.ln() + alpha * r_max;
    for (o, &ri) in out.iter_mut().zip(r) {
        if *o == f64::NEG_INFINITY || ri == r_max {
            continue;
        }
        // r_i < r_max here, so the difference is negative (or -inf)
        *o += exp_bias_gap(ri, r_max, alpha, l_max);
    }
}

/// `b_i - b_max <= 0` for RCD's bias `b = beta * exp(alpha * r)`
/// (`l_max = ln(beta) + alpha * r_max`); see [`rcd_into`].
fn exp_bias_gap(ri: f64, r_max: f64, alpha: f64, l_max: f64) -> f64 {
    if ri == r_max {
        return 0.0;
    }
    let gap = alpha * (ri - r_max);
    -(l_max + (-gap.exp_m1()).ln()).exp()
}

/// [`rcd_into`] into a new vector of adjusted logits.
pub fn rcd(z: &[f64], r: &[f64], alpha: f64, beta: f64) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    rcd_into(z, r, alpha, beta, &mut out)?;
    Ok(out)
}


/// Bounded RCD's adjusted logits into `out`: `z + beta * (1 - exp(-alpha * r))`,
/// shifted by the largest bias as in [`rcd_into`] (the same distribution
/// under softmax). The bias is increasing in `r`, equals 0 at `r = 0`, has
/// slope `alpha * beta` there, never exceeds `beta` (so two actions far from
/// every hazard get almost the same bias and the agent's logits decide), and
/// falls without bound as `r -> -inf` (violations are pushed out ever harder).
///
/// `b_i - b_max = -exp(ln(beta) - alpha * r_i + ln(-expm1(-alpha * (r_max - r_i))))`,
/// computed without forming `b`: no overflow for any input, `r_i = -inf`
/// gives `-inf`, `r_max = +inf` gives `-beta * exp(-alpha * r_i)`, equal
/// robustness gives 0; `alpha == 0` or `beta == 0` leaves `z` unchanged.
pub fn rcd_bounded_into(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &mut [f64]) -> Result<()> {
    check_rcd_args(z, r, alpha, beta, out)?;
    rcd_bounded_unchecked(z, r, alpha, beta, out);
    Ok(())
}

pub(crate) fn rcd_bounded_unchecked(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &mut [f64]) {
    out.copy_from_slice(z);
    if beta == 0.0 || alpha == 0.0 {
        return;
    }
    let r_max = best_allowed_robustness(z, r);
    let ln_beta = beta.ln();
    for (o, &ri) in out.iter_mut().zip(r) {
        if *o != f64::NEG_INFINITY {
            *o += bounded_bias_gap(ri, r_max, alpha, ln_beta);
        }
    }
}

/// `b_i - b_max <= 0` for the bounded bias `b = beta * (1 - exp(-alpha * r))`
/// (`alpha > 0`, `ln_beta = ln(beta)` finite, `r_i <= r_max`); see
/// [`rcd_bounded_into`] for the form and its limits.
fn bounded_bias_gap(ri: f64, r_max: f64, alpha: f64, ln_beta: f64) -> f64 {
    if ri == r_max {
        return 0.0;
    }
    // r_i < r_max, so r_i is finite or -inf and the gap is positive
    let gap = alpha * (r_max - ri);
    -(ln_beta - alpha * ri + (-(-gap).exp_m1()).ln()).exp()
}

/// [`rcd_bounded_into`] into a new vector of adjusted logits.
pub fn rcd_bounded(z: &[f64], r: &[f64], alpha: f64, beta: f64) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    rcd_bounded_into(z, r, alpha, beta, &mut out)?;
    Ok(out)
}


/// Keep-RCD's adjusted logits into `out`: bounded RCD ([`rcd_bounded_into`])
/// that never moves probability onto or off the kept actions. With
/// `p = softmax(z)`, `K` the kept actions the agent allows (`keep`), `M` the
/// other allowed actions (the moves) and `b_i = beta * (1 - exp(-alpha * r_i))
/// - kappa * visits_i`:
///
/// * `q_k = p_k` for `k` in `K`: however strongly a move near a hazard is
///   penalised, the probability of ending or doing nothing stays the agent's
///   (bounded RCD raises it by the penalised moves' lost mass);
/// * `q_i = (1 - p(K)) * p_i exp(b_i) / sum_{j in M} p_j exp(b_j)` for `i`
///   in `M`: the moves' own share, tilted by the bias. Over the moves this
///   is the minimiser of `KL(q || p) - E_q[b]` (the same exponential tilt as
///   RCD's, restricted to the moves), so `kappa * visits` is novelty-HCD's
///   anti-dithering penalty and `kappa = 0` or empty `visits` drops it.
///
/// If no move is allowed, or `beta == 0` / `alpha == 0` and no visits
/// count, `q = p`. Nothing is masked: a move predicted to violate keeps a
/// positive probability unless its bias is `-inf` (`r_i = -inf`, or it
/// underflows). The bias enters relative to the moves' largest robustness,
/// as in [`rcd_bounded_into`], and the moves' logits are written as
/// `out_i = (t_i - LSE_M(t)) + LSE_M(z)` with `t_i = z_i + b_i - b_max`, so
/// `softmax(out)` is exactly `q` and no input (huge `alpha`, `beta`, `kappa`,
/// `r = +-inf`) gives NaN or `+inf`. If the visit penalty overflows for
/// every move (`kappa * visits` beyond the float range), it is dropped and
/// the bounded bias alone tilts the moves.
#[allow(clippy::too_many_arguments)]
pub fn rcd_keep_into(
    z: &[f64],
    r: &[f64],
    alpha: f64,
    beta: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    out: &mut [f64],
) -> Result<()> {
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("alpha", alpha, true)?;
    check_finite_param("beta", beta, true)?;
    check_len("output buffer", out.len(), z.len())?;
    check_keep(keep, kappa, visits, z.len())?;
    rcd_keep_unchecked(Bias::Bounded, z, r, alpha, beta, keep, kappa, visits, out);
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn rcd_keep_unchecked(
    kind: Bias,
    z: &[f64],
    r: &[f64],
    alpha: f64,
    beta: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    out: &mut [f64],
) {
    out.copy_from_slice(z);
    let is_move = |i: usize| z[i].is_finite() && !keep.contains(&i);
    let r_max = (0..z.len()).filter(|&i| is_move(i)).map(|i| r[i]).fold(f64::NEG_INFINITY, f64::max);
    if !(0..z.len()).any(is_move) {
        return;
    }
    let biased = beta != 0.0 && alpha != 0.0;
    let ln_beta = beta.ln();
    let l_max = ln_beta + alpha * r_max;
    let tilt = |i: usize, counted: bool| {
        let b = match (biased, kind) {
            (false, _) => 0.0,
            (true, Bias::Bounded) => bounded_bias_gap(r[i], r_max, alpha, ln_beta),
            (true, Bias::Exp) => exp_bias_gap(r[i], r_max, alpha, l_max),
        };
        let n = if counted && !visits.is_empty() { kappa * visits[i] } else { 0.0 };
        z[i] + b - n
    };
    let moves = || (0..z.len()).filter(|&i| is_move(i));
    let move_mass = log_sum_exp(moves().map(|i| z[i]));
    let mut counted = true;
    let mut tilted_mass = log_sum_exp(moves().map(|i| tilt(i, true)));
    if tilted_mass == f64::NEG_INFINITY {
        // the moves of largest robustness have bias gap 0, so only an
        // overflowing visit penalty can get here
        counted = false;
        tilted_mass = log_sum_exp(moves().map(|i| tilt(i, false)));
    }
    for i in moves() {
        out[i] = (tilt(i, counted) - tilted_mass) + move_mass;
    }
}

/// [`rcd_keep_into`] into a new vector of adjusted logits.
#[allow(clippy::too_many_arguments)]
pub fn rcd_keep(z: &[f64], r: &[f64], alpha: f64, beta: f64, keep: &[usize], kappa: f64, visits: &[f64]) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    rcd_keep_into(z, r, alpha, beta, keep, kappa, visits, &mut out)?;
    Ok(out)
}

