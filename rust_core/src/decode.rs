//! Decoding an agent's logits under a safety spec: the paper's HCD and RCD,
//! the Simplex filter baseline, and the unconstrained policy for reference.
//!
//! Inputs for `A` actions: the agent's logits `z` (finite, or `-inf` for an
//! action the agent itself masks; never NaN or `+inf`) and each action's
//! predicted robustness `r` (any value but NaN; `+inf` arises from `G` over an
//! empty window or the spec `true`, `-inf` from `false`).
//!
//! * **HCD** ([`hcd_into`]): `z_i -> -inf` where `r_i < margin` (the paper's
//!   rule is `margin = 0`).
//! * **RCD** ([`rcd_into`]): the logits `z + beta * exp(alpha * r)`, written
//!   relative to the largest bias (`z_i + (b_i - b_max)`, the same
//!   distribution under softmax) so that huge biases never swallow the
//!   agent's logits (see [`rcd_into`]).
//! * **Filter** ([`Mode::Filter`]): the agent's own action unless
//!   `r < margin`, then the fallback action ([`fallback_action`]).
//! * **Keep-HCD** ([`keep_into`], [`Mode::HcdKeep`]): HCD's mask, but the
//!   *kept* actions (terminal / no-op ones, e.g. `end`) keep the agent's own
//!   probability; the mass of the masked actions goes to the remaining safe
//!   moves only, in proportion to the agent's probabilities.
//! * **Novelty-HCD** ([`Mode::HcdNovel`]): keep-HCD whose moves are
//!   reweighted by `exp(-kappa * N_i)`, `N_i` = how often the executed
//!   trajectory visited action `i`'s predicted next pose cell (the counts are
//!   kept by the shield; see [`Params::visits`]).
//! * **Detour-HCD** ([`detour_into`], [`Mode::HcdDetour`]): novelty-HCD that
//!   also gives no mass to the safe moves the shield's detour rule *demotes*
//!   (a turn towards a heading whose forward step is masked), unless every
//!   safe move is demoted ([`Params::demoted`]).
//! * **Bounded RCD** ([`rcd_bounded_into`], [`Mode::RcdBounded`]): RCD with the
//!   saturating bias `beta * (1 - exp(-alpha * r))`, which never exceeds `beta`
//!   however far the hazard is, and falls without bound for violations.
//! * **Keep-RCD** ([`rcd_keep_into`], [`Mode::RcdKeep`]): bounded RCD whose
//!   kept actions (e.g. `end`) keep the agent's own probability; the bounded
//!   bias (and optionally the visit penalty) tilts only the moves' share.
//!
//! [`hcd`] and [`rcd`] both return adjusted *logits* (`-inf` = probability
//! 0); [`softmax`] turns either into a distribution.
//!
//! * **Lookahead** ([`lookahead_into`]): the robustness of each first action
//!   over its best continuation of `H` steps, for HCD that avoids walking
//!   into dead ends (`H = 1` is the paper's rule).
//!
//! **Dead end** = no action the agent allows (finite logit) has
//! `r >= margin`. Then HCD keeps the least-violating allowed action(s)
//! (maximal `r`, ties all kept) so the distribution is never empty, and every
//! mode reports `dead_end = true`. Nothing here panics or returns NaN.
//!
//! The `*_into` functions write into caller buffers and allocate nothing;
//! [`hcd`], [`rcd`], [`softmax`] and [`decode`] are allocating conveniences.
//!
//! ```
//! use safedec_core::decode::{decode, Mode, Params, Selection};
//! let z = [2.0, 1.0, 0.0];
//! let r = [-0.5, 0.3, 1.0]; // the agent's favourite would violate
//! let d = decode(&z, &r, Mode::Hcd, &Params::default(), Selection::Greedy).unwrap();
//! assert_eq!((d.action, d.agent_action, d.intervened, d.dead_end), (1, 0, true, false));
//! assert_eq!(d.probs[0], 0.0);
//! ```

use std::fmt;
use std::str::FromStr;

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::dynamics::{Dynamics, MAX_ROLLOUT_SEQUENCES};
use crate::error::{Error, Result};

/// The generator [`Selection::Sample`] is usually given (seeded, portable).
pub type SampleRng = ChaCha8Rng;

/// A [`SampleRng`] seeded with `seed`.
pub fn sample_rng(seed: u64) -> SampleRng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// The decoding rule: the project's one vocabulary of modes (Rust, Python,
/// CLI, CSV all spell them as [`Mode::as_str`]). Every mode monitors; the
/// mode says what is enforced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The agent's own distribution, `softmax(z)`; nothing is enforced (the
    /// robustness and dead ends are still reported).
    Unconstrained,
    /// Simplex: the agent's action unless it violates, then a fallback.
    Filter,
    /// Hard constrained decoding: mask actions with `r < margin`.
    Hcd,
    /// Robustness constrained decoding: `softmax(z + beta * exp(alpha * r))`.
    Rcd,
    /// HCD that keeps the agent's probability of the kept (terminal / no-op)
    /// actions and renormalises only over the other safe actions ([`keep_into`]).
    HcdKeep,
    /// [`Mode::HcdKeep`] with the count-based anti-dithering weight
    /// `exp(-kappa * visits)` on the moves ([`keep_into`]).
    HcdNovel,
    /// RCD with the bounded bias `beta * (1 - exp(-alpha * r))` ([`rcd_bounded_into`]).
    RcdBounded,
    /// Bounded RCD that keeps the agent's probability of the kept actions and
    /// tilts only the moves by the bounded bias ([`rcd_keep_into`]).
    RcdKeep,
    /// [`Mode::HcdNovel`] that gives no mass to the moves the shield's detour
    /// rule demotes while another safe move is left ([`detour_into`]).
    HcdDetour,
}

impl Mode {
    /// Every mode, in the order tables list them.
    pub const ALL: [Mode; 9] = [
        Mode::Unconstrained,
        Mode::Filter,
        Mode::Hcd,
        Mode::Rcd,
        Mode::HcdKeep,
        Mode::HcdNovel,
        Mode::RcdBounded,
        Mode::RcdKeep,
        Mode::HcdDetour,
    ];
    pub const ALLOWED: &'static str =
        "\"unconstrained\", \"filter\", \"hcd\", \"rcd\", \"hcd_keep\", \"hcd_novel\", \"rcd_bounded\", \"rcd_keep\", \"hcd_detour\"";

    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Unconstrained => "unconstrained",
            Mode::Filter => "filter",
            Mode::Hcd => "hcd",
            Mode::Rcd => "rcd",
            Mode::HcdKeep => "hcd_keep",
            Mode::HcdNovel => "hcd_novel",
            Mode::RcdBounded => "rcd_bounded",
            Mode::RcdKeep => "rcd_keep",
            Mode::HcdDetour => "hcd_detour",
        }
    }
}

impl Mode {
    /// Whether the mode's support is HCD's mask (HCD and its keep / novelty variants).
    pub fn masks_like_hcd(self) -> bool {
        matches!(self, Mode::Hcd | Mode::HcdKeep | Mode::HcdNovel | Mode::HcdDetour)
    }
    /// Whether the mode reads the shield's visit counts ([`Params::visits`]).
    pub fn uses_visits(self) -> bool {
        matches!(self, Mode::HcdNovel | Mode::RcdKeep | Mode::HcdDetour)
    }
    /// Whether the mode biases the robustness itself (RCD and its variants)
    /// rather than comparing it with a margin.
    pub fn biases_like_rcd(self) -> bool {
        matches!(self, Mode::Rcd | Mode::RcdBounded | Mode::RcdKeep)
    }
    /// Whether the mode reads the shield's detour rule ([`Params::demoted`]).
    pub fn uses_detour(self) -> bool {
        self == Mode::HcdDetour
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Mode {
    type Err = Error;
    /// Exactly the names of [`Mode::as_str`] (lower case). Former spellings
    /// are refused with the name to use instead, so old scripts fail loudly
    /// rather than run another experiment.
    fn from_str(s: &str) -> Result<Self> {
        if let Some(m) = Mode::ALL.into_iter().find(|m| m.as_str() == s) {
            return Ok(m);
        }
        let hint = match s.to_ascii_lowercase().as_str() {
            "none" | "monitor" | "off" => {
                " (every mode monitors the spec; \"unconstrained\" is the one that enforces nothing)".to_string()
            }
            lower => match Mode::ALL.into_iter().find(|m| m.as_str() == lower) {
                Some(m) => format!(" (did you mean \"{m}\"? modes are lower case)"),
                None => crate::suggest::suggest(s, Mode::ALL.iter().map(|m| m.as_str()))
                    .map(|m| format!(" (did you mean \"{m}\"?)"))
                    .unwrap_or_default(),
            },
        };
        Err(Error::InvalidArgument(format!("unknown decoding mode `{s}`{hint}; allowed: {}", Mode::ALLOWED)))
    }
}

/// Parameters of [`decode_into`]. `alpha`, `beta` are RCD's and bounded
/// RCD's (finite, `>= 0`); `margin` is the robustness an action needs to
/// count as safe (HCD and its variants, filter, dead-end test; finite).
/// `fallback` and `in_place` feed the one fallback rule, [`fallback_action`].
/// `keep`, `kappa` and `visits` are the keep / novelty variants' (see
/// [`keep_into`]) and keep-RCD's ([`rcd_keep_into`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params<'a> {
    pub alpha: f64,
    pub beta: f64,
    pub margin: f64,
    pub fallback: Option<usize>,
    pub in_place: &'a [usize],
    /// The kept actions of [`Mode::HcdKeep`] / [`Mode::HcdNovel`] /
    /// [`Mode::RcdKeep`]: terminal
    /// or no-op actions whose probability masking must not inflate (on
    /// SafeNav `end`, which ends the episode without moving).
    pub keep: &'a [usize],
    /// [`Mode::HcdNovel`]'s and [`Mode::RcdKeep`]'s weight per visit (finite,
    /// `>= 0`; 0 = no visit penalty).
    pub kappa: f64,
    /// Per action, how often the executed trajectory visited the cell of its
    /// predicted next pose (finite, `>= 0`; empty = never). The [`Shield`]
    /// fills it from its per-episode counts.
    ///
    /// [`Shield`]: crate::shield::Shield
    pub visits: &'a [f64],
    /// [`Mode::HcdDetour`]'s demoted moves, one flag per action (empty =
    /// none): safe moves that get no mass while a safe, undemoted move is
    /// left. The [`Shield`]'s detour rule sets them.
    ///
    /// [`Shield`]: crate::shield::Shield
    pub demoted: &'a [bool],
}

impl Default for Params<'_> {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 1.0,
            margin: 0.0,
            fallback: None,
            in_place: &[],
            keep: &[],
            kappa: 0.0,
            visits: &[],
            demoted: &[],
        }
    }
}

/// How to pick the action from a distribution.
pub enum Selection<'a> {
    /// The most probable action (lowest index among ties); draws nothing.
    Greedy,
    /// A random draw from the generator (at most three `f64` uniforms).
    Sample(&'a mut dyn RngCore),
    /// A draw from three uniforms in `[0, 1)` the caller already has (e.g.
    /// from its own numpy generator), used as the generator would be.
    Uniforms([f64; 3]),
}

/// Checks uniforms handed in for [`Selection::Uniforms`] / [`Draws::Uniforms`]:
/// each must be a number in `[0, 1)` (what a generator's `random()` gives).
pub fn check_uniforms(u: &[f64]) -> Result<()> {
    match u.iter().find(|v| !(0.0..1.0).contains(*v)) {
        Some(v) => Err(Error::InvalidArgument(format!(
            "uniforms must lie in [0, 1) (e.g. numpy's Generator.random()), got {v}"
        ))),
        None => Ok(()),
    }
}

/// What [`decode_into`] decided; the distribution is in the caller's buffer.
///
/// `agent_action` is what the agent would do unconstrained: the argmax of
/// its logits (greedy), or its own draw from `softmax(z)` (sampling).
/// `intervened == (action != agent_action)`. When sampling, `action` is
/// drawn from the adjusted distribution by a *maximal coupling* with the
/// agent's draw: the agent's action is kept with probability
/// `min(1, q(a)/p(a))`, otherwise the action comes from the excess
/// `(q - p)+`. `action` is then exactly distributed as `q` (the reported
/// `probs`), and an intervention is reported only as often as the two
/// distributions must differ (total variation). For HCD this means: the
/// agent's draw is kept whenever it is safe; for the filter: whenever it is
/// safe, else the fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    pub action: usize,
    pub agent_action: usize,
    pub intervened: bool,
    pub dead_end: bool,
}

/// [`Verdict`] plus the adjusted distribution (see [`decode`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub action: usize,
    pub agent_action: usize,
    pub intervened: bool,
    pub dead_end: bool,
    /// The distribution `action` is drawn from (or the argmax of, greedy):
    /// `softmax(z)` unconstrained, HCD's masked softmax, RCD's, and for the
    /// filter the agent's distribution with the mass of every violating
    /// action moved onto that step's fallback action.
    pub probs: Vec<f64>,
}

// ---------------------------------------------------------------- checks

fn check_len(what: &str, got: usize, expected: usize) -> Result<()> {
    if got != expected {
        return Err(Error::Shape(format!("{what} has {got} entries, expected {expected} (one per action, like the logits)")));
    }
    Ok(())
}

/// Logits: non-empty, no NaN or `+inf`, at least one finite.
fn check_logits(z: &[f64]) -> Result<()> {
    if z.is_empty() {
        return Err(Error::Shape("logits are empty; give one logit per action".into()));
    }
    if let Some(i) = z.iter().position(|v| v.is_nan() || *v == f64::INFINITY) {
        return Err(Error::NonFinite(format!(
            "logits[{i}] = {}; logits must be finite, or -inf for an action the agent masks",
            z[i]
        )));
    }
    if z.iter().all(|v| *v == f64::NEG_INFINITY) {
        return Err(Error::InvalidArgument(format!(
            "all {} logits are -inf: the agent allows no action, so there is nothing to decode; leave at least one action unmasked",
            z.len()
        )));
    }
    Ok(())
}

fn check_robustness(r: &[f64], n: usize) -> Result<()> {
    check_len("robustness", r.len(), n)?;
    if let Some(i) = r.iter().position(|v| v.is_nan()) {
        return Err(Error::NonFinite(format!("robustness[{i}] is NaN; robustness may be +-inf but not NaN")));
    }
    Ok(())
}

fn check_finite_param(name: &str, v: f64, non_negative: bool) -> Result<()> {
    if !v.is_finite() {
        return Err(Error::NonFinite(format!("{name} = {v}; it must be a finite number")));
    }
    if non_negative && v < 0.0 {
        return Err(Error::InvalidArgument(format!("{name} = {v}; it must be >= 0")));
    }
    Ok(())
}

// ---------------------------------------------------------------- softmax

/// Softmax of `out` in place. Assumes no NaN, no `+inf` and some finite
/// entry; `-inf` entries get probability 0.
fn softmax_in_place(out: &mut [f64]) {
    let max = out.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sum = 0.0;
    for v in out.iter_mut() {
        *v = (*v - max).exp();
        sum += *v;
    }
    // sum >= 1 (the max contributes exp(0)), so this never divides by 0.
    let inv = 1.0 / sum;
    for v in out.iter_mut() {
        *v *= inv;
    }
}

/// Numerically safe softmax (the max is subtracted first) into `out`.
/// `-inf` logits get probability exactly 0; NaN, `+inf` and all `-inf` are
/// refused.
pub fn softmax_into(z: &[f64], out: &mut [f64]) -> Result<()> {
    check_logits(z)?;
    check_len("output buffer", out.len(), z.len())?;
    out.copy_from_slice(z);
    softmax_in_place(out);
    Ok(())
}

/// [`softmax_into`] into a new vector.
pub fn softmax(z: &[f64]) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    softmax_into(z, &mut out)?;
    Ok(out)
}

// ---------------------------------------------------------------- HCD

/// Largest robustness over the actions the agent allows (finite logit).
fn best_allowed_robustness(z: &[f64], r: &[f64]) -> f64 {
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

fn hcd_unchecked(z: &[f64], r: &[f64], margin: f64, out: &mut [f64]) -> bool {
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

// ---------------------------------------------------------------- RCD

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
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("alpha", alpha, true)?;
    check_finite_param("beta", beta, true)?;
    check_len("output buffer", out.len(), z.len())?;
    rcd_unchecked(z, r, alpha, beta, out);
    Ok(())
}

fn rcd_unchecked(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &mut [f64]) {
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
        let gap = alpha * (ri - r_max);
        *o -= (l_max + (-gap.exp_m1()).ln()).exp();
    }
}

/// [`rcd_into`] into a new vector of adjusted logits.
pub fn rcd(z: &[f64], r: &[f64], alpha: f64, beta: f64) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    rcd_into(z, r, alpha, beta, &mut out)?;
    Ok(out)
}

// ---------------------------------------------------------------- bounded RCD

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
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("alpha", alpha, true)?;
    check_finite_param("beta", beta, true)?;
    check_len("output buffer", out.len(), z.len())?;
    rcd_bounded_unchecked(z, r, alpha, beta, out);
    Ok(())
}

fn rcd_bounded_unchecked(z: &[f64], r: &[f64], alpha: f64, beta: f64, out: &mut [f64]) {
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

// ---------------------------------------------------------------- keep-RCD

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
    rcd_keep_unchecked(z, r, alpha, beta, keep, kappa, visits, out);
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn rcd_keep_unchecked(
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
    let bounded = beta != 0.0 && alpha != 0.0;
    let ln_beta = beta.ln();
    let tilt = |i: usize, counted: bool| {
        let b = if bounded { bounded_bias_gap(r[i], r_max, alpha, ln_beta) } else { 0.0 };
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

// ---------------------------------------------------------------- keep / novelty HCD

/// `ln(sum exp(v_i))`; `-inf` for no entries (or all `-inf`).
fn log_sum_exp(v: impl Iterator<Item = f64> + Clone) -> f64 {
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
    detour_into(z, r, margin, keep, kappa, visits, &[], out)
}

/// Detour-HCD's adjusted logits into `out` ([`Mode::HcdDetour`]); returns
/// whether it was a dead end. [`keep_into`] over the safe moves that are not
/// `demoted` (one flag per action): the kept actions keep `p_k`, the
/// demoted safe moves get 0 and the rest of the free mass goes to the
/// undemoted safe moves, tilted by `exp(-kappa * visits)` as in
/// [`keep_into`]. If every safe move is demoted the flags are ignored (the
/// rule only ever chooses among safe moves; it never leaves only the kept
/// actions). `demoted` empty = [`keep_into`].
#[allow(clippy::too_many_arguments)]
pub fn detour_into(
    z: &[f64],
    r: &[f64],
    margin: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    demoted: &[bool],
    out: &mut [f64],
) -> Result<bool> {
    check_logits(z)?;
    check_robustness(r, z.len())?;
    check_finite_param("margin", margin, false)?;
    check_len("output buffer", out.len(), z.len())?;
    check_keep(keep, kappa, visits, z.len())?;
    check_demoted(demoted, z.len())?;
    Ok(keep_unchecked(z, r, margin, keep, kappa, visits, demoted, out))
}

/// [`detour_into`] into a new vector of logits (`-inf` = masked or demoted).
pub fn detour_logits(
    z: &[f64],
    r: &[f64],
    margin: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    demoted: &[bool],
) -> Result<Vec<f64>> {
    let mut out = vec![0.0; z.len()];
    detour_into(z, r, margin, keep, kappa, visits, demoted, &mut out)?;
    Ok(out)
}

fn check_demoted(demoted: &[bool], n: usize) -> Result<()> {
    if demoted.is_empty() {
        Ok(())
    } else {
        check_len("demoted", demoted.len(), n)
    }
}

fn check_keep(keep: &[usize], kappa: f64, visits: &[f64], n: usize) -> Result<()> {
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

#[allow(clippy::too_many_arguments)]
fn keep_unchecked(
    z: &[f64],
    r: &[f64],
    margin: f64,
    keep: &[usize],
    kappa: f64,
    visits: &[f64],
    demoted: &[bool],
    out: &mut [f64],
) -> bool {
    let dead_end = hcd_unchecked(z, r, margin, out);
    let safe_move = |i: usize| out[i].is_finite() && !keep.contains(&i);
    if !(0..z.len()).any(safe_move) {
        return dead_end;
    }
    // the demotion only chooses among safe moves: ignored when it would leave none
    let demote = !demoted.is_empty() && (0..z.len()).any(|i| safe_move(i) && !demoted[i]);
    if demote {
        for (i, o) in out.iter_mut().enumerate() {
            if demoted[i] && o.is_finite() && !keep.contains(&i) {
                *o = f64::NEG_INFINITY;
            }
        }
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

// ---------------------------------------------------------------- decode

/// Index of the largest value (lowest index among ties).
fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// Inverse-CDF draw from `probs` with `u` in `[0, 1)`; only actions of
/// positive probability can be drawn (rounding falls back to the last one).
fn draw(probs: &[f64], u: f64) -> usize {
    let target = u * probs.iter().sum::<f64>();
    let mut acc = 0.0;
    let mut last = 0;
    for (i, &p) in probs.iter().enumerate() {
        if p > 0.0 {
            acc += p;
            last = i;
            if target < acc {
                return i;
            }
        }
    }
    last
}

/// A source of uniforms for one decision.
enum Uniforms<'a> {
    Rng(&'a mut dyn RngCore),
    Fixed([f64; 3], usize),
}

impl Uniforms<'_> {
    fn next(&mut self) -> f64 {
        match self {
            Uniforms::Rng(rng) => rng.random::<f64>(),
            Uniforms::Fixed(u, k) => {
                let v = u[*k % 3];
                *k += 1;
                v
            }
        }
    }
}

/// The most robust allowed action among `candidates` (ties: higher logit,
/// then lower index), or `None` if no candidate is allowed.
fn most_robust(z: &[f64], r: &[f64], candidates: impl Iterator<Item = usize>) -> Option<usize> {
    let mut best: Option<usize> = None;
    for a in candidates {
        if !z[a].is_finite() {
            continue;
        }
        best = match best {
            Some(b) if (r[b], z[b]) >= (r[a], z[a]) => Some(b),
            _ => Some(a),
        };
    }
    best
}

/// The one fallback rule: the action executed instead of one the mode does
/// not allow (the filter on a predicted violation; HCD when an agent ignores
/// the mask). In order: the configured `fallback` if it reaches the margin;
/// else the most robust of `in_place` (actions that cannot violate
/// immediately, e.g. turns, stop) if it reaches the margin; else the most
/// robust allowed action overall (in a dead end: a least-violating one, which
/// HCD's dead-end rule keeps). Ties go to the higher logit, then the lower
/// index. `z` marks the actions the agent allows (finite); pass zeros when
/// only the agent's action is known. Needs an allowed action and a valid
/// `params` ([`Params::validate`]).
pub fn fallback_action(z: &[f64], r: &[f64], params: &Params<'_>) -> usize {
    if let Some(a) = params.fallback.filter(|&a| z[a].is_finite() && r[a] >= params.margin) {
        return a;
    }
    match most_robust(z, r, params.in_place.iter().copied()) {
        Some(a) if r[a] >= params.margin => a,
        _ => most_robust(z, r, 0..z.len()).expect("the caller guarantees an allowed action"),
    }
}

impl Params<'_> {
    /// The one set of argument checks for `n` actions: finite margin,
    /// finite non-negative alpha, beta and kappa, fallback, in-place and kept
    /// actions in range, one finite non-negative visit count per action (or none).
    pub fn validate(&self, n: usize) -> Result<()> {
        check_finite_param("margin", self.margin, false)?;
        check_keep(self.keep, self.kappa, self.visits, n)?;
        check_demoted(self.demoted, n)?;
        check_finite_param("alpha", self.alpha, true)?;
        check_finite_param("beta", self.beta, true)?;
        let out_of_range = |what: &str, a: usize| {
            Error::InvalidArgument(format!(
                "{what} action {a} is out of range for {n} actions (0..={})",
                n.saturating_sub(1)
            ))
        };
        if let Some(a) = self.fallback {
            if a >= n {
                return Err(out_of_range("fallback", a));
            }
        }
        if let Some(&a) = self.in_place.iter().find(|&&a| a >= n) {
            return Err(out_of_range("in-place", a));
        }
        Ok(())
    }
}

/// Decode one step into caller buffers (no allocation): `probs` receives the
/// adjusted distribution (see [`Decision::probs`]), `agent_probs` the
/// agent's `softmax(z)`; both of length `A`. See [`Verdict`] for what is
/// returned and how sampling couples the agent's draw with the decoded one.
pub fn decode_into(
    z: &[f64],
    r: &[f64],
    mode: Mode,
    params: &Params<'_>,
    selection: Selection<'_>,
    probs: &mut [f64],
    agent_probs: &mut [f64],
) -> Result<Verdict> {
    check_logits(z)?;
    check_robustness(r, z.len())?;
    params.validate(z.len())?;
    check_len("probs buffer", probs.len(), z.len())?;
    check_len("agent_probs buffer", agent_probs.len(), z.len())?;

    let dead_end = best_allowed_robustness(z, r) < params.margin;
    agent_probs.copy_from_slice(z);
    softmax_in_place(agent_probs);
    let mut fallback = None;
    match mode {
        Mode::Unconstrained => probs.copy_from_slice(agent_probs),
        Mode::Hcd => {
            hcd_unchecked(z, r, params.margin, probs);
            softmax_in_place(probs);
        }
        Mode::Rcd => {
            rcd_unchecked(z, r, params.alpha, params.beta, probs);
            softmax_in_place(probs);
        }
        Mode::RcdBounded => {
            rcd_bounded_unchecked(z, r, params.alpha, params.beta, probs);
            softmax_in_place(probs);
        }
        Mode::RcdKeep => {
            rcd_keep_unchecked(z, r, params.alpha, params.beta, params.keep, params.kappa, params.visits, probs);
            softmax_in_place(probs);
        }
        Mode::HcdKeep | Mode::HcdNovel | Mode::HcdDetour => {
            let kappa = if mode == Mode::HcdKeep { 0.0 } else { params.kappa };
            let demoted = if mode == Mode::HcdDetour { params.demoted } else { &[] };
            keep_unchecked(z, r, params.margin, params.keep, kappa, params.visits, demoted, probs);
            softmax_in_place(probs);
        }
        Mode::Filter => {
            let f = fallback_action(z, r, params);
            fallback = Some(f);
            probs.fill(0.0);
            for (a, &p) in agent_probs.iter().enumerate() {
                probs[if r[a] >= params.margin { a } else { f }] += p;
            }
        }
    }

    let mut uniforms = match selection {
        Selection::Greedy => None,
        Selection::Sample(rng) => Some(Uniforms::Rng(rng)),
        Selection::Uniforms(u) => Some(Uniforms::Fixed(u, 0)),
    };
    let (agent_action, action) = match (&mut uniforms, mode) {
        (None, Mode::Unconstrained) => {
            let a = argmax(z);
            (a, a)
        }
        (None, Mode::Hcd | Mode::Rcd | Mode::HcdKeep | Mode::HcdNovel | Mode::RcdBounded | Mode::RcdKeep | Mode::HcdDetour) => (argmax(z), argmax(probs)),
        (Some(u), Mode::Unconstrained) => {
            let a = draw(agent_probs, u.next());
            (a, a)
        }
        (Some(u), Mode::Hcd | Mode::Rcd | Mode::HcdKeep | Mode::HcdNovel | Mode::RcdBounded | Mode::RcdKeep | Mode::HcdDetour) => {
            let a0 = draw(agent_probs, u.next());
            (a0, coupled_draw(a0, agent_probs, probs, u))
        }
        (sel, Mode::Filter) => {
            let a0 = match sel {
                None => argmax(z),
                Some(u) => draw(agent_probs, u.next()),
            };
            let keep = r[a0] >= params.margin;
            (a0, if keep { a0 } else { fallback.expect("set for the filter") })
        }
    };
    Ok(Verdict { action, agent_action, intervened: action != agent_action, dead_end })
}

/// Maximal coupling: keep the agent's draw `a0 ~ p` with probability
/// `min(1, q(a0)/p(a0))`, else draw from the excess `(q - p)+`.
fn coupled_draw(a0: usize, p: &[f64], q: &[f64], u: &mut Uniforms<'_>) -> usize {
    if q[a0] >= p[a0] || u.next() * p[a0] < q[a0] {
        return a0;
    }
    let excess: f64 = p.iter().zip(q).map(|(pi, qi)| (qi - pi).max(0.0)).sum();
    if excess <= 0.0 {
        return a0; // p == q up to rounding
    }
    let target = u.next() * excess;
    let mut acc = 0.0;
    let mut last = a0;
    for (i, (pi, qi)) in p.iter().zip(q).enumerate() {
        let e = (qi - pi).max(0.0);
        if e > 0.0 {
            acc += e;
            last = i;
            if target < acc {
                return i;
            }
        }
    }
    last
}

/// [`decode_into`] with fresh buffers, returning the adjusted distribution
/// in the [`Decision`].
pub fn decode(z: &[f64], r: &[f64], mode: Mode, params: &Params<'_>, selection: Selection<'_>) -> Result<Decision> {
    let mut probs = vec![0.0; z.len()];
    let mut agent_probs = vec![0.0; z.len()];
    let v = decode_into(z, r, mode, params, selection, &mut probs, &mut agent_probs)?;
    Ok(Decision { action: v.action, agent_action: v.agent_action, intervened: v.intervened, dead_end: v.dead_end, probs })
}

/// Where the randomness of a batch of decisions comes from.
pub enum Draws<'a> {
    /// Argmax decoding; nothing is drawn.
    Greedy,
    /// One [`SampleRng`] seeded with this seed, shared by the rows in order.
    Seed(u64),
    /// Three uniforms in `[0, 1)` per row, drawn by the caller (e.g. from a
    /// numpy generator), used as [`Selection::Uniforms`].
    Uniforms(&'a [f64]),
}

/// [`decode_into`] for every row of `(B, A)` logits `z` and robustness `r`
/// into `probs` `(B, A)`: a vector env's decisions in one call.
pub fn decode_rows(
    z: &[f64],
    r: &[f64],
    n_actions: usize,
    mode: Mode,
    params: &Params<'_>,
    draws: Draws<'_>,
    probs: &mut [f64],
) -> Result<Vec<Verdict>> {
    if n_actions == 0 || z.len() % n_actions != 0 {
        return Err(Error::Shape(format!("{} logits do not form rows of {n_actions} actions", z.len())));
    }
    let rows = z.len() / n_actions;
    check_len("robustness", r.len(), z.len())?;
    check_len("probs buffer", probs.len(), z.len())?;
    if let Draws::Uniforms(u) = &draws {
        check_len("uniforms", u.len(), 3 * rows)?;
    }
    let mut agent = vec![0.0; n_actions];
    let mut rng = match draws {
        Draws::Seed(seed) => Some(sample_rng(seed)),
        _ => None,
    };
    let rows = z.chunks_exact(n_actions).zip(r.chunks_exact(n_actions)).zip(probs.chunks_exact_mut(n_actions));
    rows.enumerate()
        .map(|(b, ((zr, rr), pr))| {
            let selection = match (&draws, &mut rng) {
                (Draws::Greedy, _) => Selection::Greedy,
                (_, Some(rng)) => Selection::Sample(rng),
                (Draws::Uniforms(u), None) => Selection::Uniforms([u[3 * b], u[3 * b + 1], u[3 * b + 2]]),
                (Draws::Seed(_), None) => unreachable!("a seed always makes a generator"),
            };
            decode_into(zr, rr, mode, params, selection, pr, &mut agent)
        })
        .collect()
}

// ---------------------------------------------------------------- lookahead

/// Lookahead robustness for horizon `H >= 1`: into `out` (A,), for each
/// first action `a`, the best over continuations `a, c_2 .. c_H` (under the
/// model) of the *worst* robustness along the path,
/// `out[a] = max_c min_k score(prefix + path[..k])`. So `out[a] >= margin`
/// exactly when some length-`H` continuation stays satisfying at every step,
/// and HCD on `out` keeps only actions that do not walk into a dead end
/// within `H` steps. `H = 1` is the paper's one-step robustness.
///
/// `score(sequences, k, r)` scores `M` candidate sequences of `k` states,
/// `(M, k, n)` row-major, each appended to the executed prefix (the online
/// monitor's `peek_sequences`), into `r` (M,).
///
/// Bounded search with pruning: level by level, only paths whose robustness
/// is still `>= margin` are expanded, so at most `A + A^2 + .. + A^H`
/// sequences are scored (far fewer near unsafe regions); `A^H` must not
/// exceed [`MAX_ROLLOUT_SEQUENCES`]. For an action whose every path fails
/// before depth `H`, `out[a]` is the best path-minimum at the deepest level
/// reached (below the margin). Returns the number of sequences scored.
/// Allocates its frontier (not for the innermost loop).
pub fn lookahead_into<D: Dynamics + ?Sized>(
    model: &D,
    state: &[f64],
    horizon: usize,
    margin: f64,
    mut score: impl FnMut(&[f64], usize, &mut [f64]) -> Result<()>,
    out: &mut [f64],
) -> Result<usize> {
    let (na, n) = (model.n_actions(), model.state_dim());
    if horizon == 0 {
        return Err(Error::InvalidArgument("lookahead horizon must be at least 1 (1 = the paper's rule)".into()));
    }
    let too_many = u32::try_from(horizon).ok().and_then(|h| na.checked_pow(h)).is_none_or(|c| c > MAX_ROLLOUT_SEQUENCES);
    if too_many {
        return Err(Error::InvalidArgument(format!(
            "{na} actions ^ horizon {horizon} exceeds {MAX_ROLLOUT_SEQUENCES} sequences; use a smaller horizon"
        )));
    }
    check_finite_param("margin", margin, false)?;
    check_len("lookahead output", out.len(), na)?;
    let mut scored_checked = |seqs: &[f64], k: usize, r: &mut [f64]| -> Result<()> {
        score(seqs, k, r)?;
        match r.iter().position(|v| v.is_nan()) {
            Some(i) => Err(Error::NonFinite(format!("the lookahead score of sequence {i} (length {k}) is NaN"))),
            None => Ok(()),
        }
    };

    // frontier: sequences (M, k, n), their root action and path-minimum
    let mut seqs = vec![0.0; na * n];
    model.predict(state, &mut seqs)?;
    let mut roots: Vec<usize> = (0..na).collect();
    let mut path_min = vec![0.0; na];
    scored_checked(&seqs, 1, &mut path_min)?;
    out.copy_from_slice(&path_min);
    let mut scored = na;
    let mut successors = vec![0.0; na * n];
    for k in 2..=horizon {
        let survivors: Vec<usize> = (0..roots.len()).filter(|&i| path_min[i] >= margin).collect();
        if survivors.is_empty() {
            break;
        }
        let m = survivors.len() * na;
        let mut next = Vec::with_capacity(m * k * n);
        let mut next_roots = Vec::with_capacity(m);
        let mut next_min = Vec::with_capacity(m);
        for &i in &survivors {
            let seq = &seqs[i * (k - 1) * n..(i + 1) * (k - 1) * n];
            model.predict(&seq[(k - 2) * n..], &mut successors)?;
            for succ in successors.chunks_exact(n) {
                next.extend_from_slice(seq);
                next.extend_from_slice(succ);
                next_roots.push(roots[i]);
                next_min.push(path_min[i]);
            }
        }
        let mut r = vec![0.0; m];
        scored_checked(&next, k, &mut r)?;
        scored += m;
        // roots reached at this depth take their best path-minimum here
        for &root in next_roots.iter() {
            out[root] = f64::NEG_INFINITY;
        }
        for ((rj, &parent), &root) in r.iter_mut().zip(&next_min).zip(&next_roots) {
            *rj = rj.min(parent);
            out[root] = out[root].max(*rj);
        }
        seqs = next;
        roots = next_roots;
        path_min = r;
    }
    Ok(scored)
}
