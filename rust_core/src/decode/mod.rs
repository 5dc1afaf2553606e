//! Decoding an agent's logits under a safety spec: the paper's four
//! decoders, one file each, behind one [`Strategy`] trait (its mask over a
//! scored state and its distribution over the agent's logits):
//!
//! * **unconstrained** ([`unconstrained`]): the agent's own `softmax(z)`;
//! * **filter** ([`filter`]): Simplex, the agent's action unless `r < margin`,
//!   then the one fallback rule ([`fallback_action`]);
//! * **HCD** ([`hcd`]): `z_i -> -inf` where `r_i < margin`;
//! * **RCD** ([`rcd`]): `z + beta * exp(alpha * r)` (or the bounded bias),
//!   written relative to the largest bias so huge biases never swallow the
//!   agent's logits.
//!
//! Options compose with the modes that use them ([`Decoding`]): `keep_mass`
//! (HCD, RCD: the kept no-op actions keep the agent's probability, the
//! masked / penalised mass goes to the other moves), `novelty` (with
//! `keep_mass`: the moves are tilted by `exp(-kappa * visits)`, the visit
//! counts of the episode's pose cells, [`Params::visits`]) and `bias` (RCD:
//! `exp` or `bounded`). The presets `hcd_keep`, `hcd_novel`, `rcd_bounded`
//! and `rcd_keep` name common combinations ([`Decoding::preset`]).
//!
//! Inputs for `A` actions: the agent's logits `z` (finite, or `-inf` for an
//! action the agent itself masks; never NaN or `+inf`) and each action's
//! predicted robustness `r` (any value but NaN).
//!
//! **Dead end** = no action the agent allows (finite logit) has
//! `r >= margin`. Then HCD keeps the least-violating allowed action(s)
//! (maximal `r`, ties all kept) so the distribution is never empty, and every
//! mode reports `dead_end = true`. Nothing here panics or returns NaN.
//!
//! ```
//! use safedec_core::decode::{decode, Decoding, Params, Selection};
//! let z = [2.0, 1.0, 0.0];
//! let r = [-0.5, 0.3, 1.0]; // the agent's favourite would violate
//! let hcd: Decoding = "hcd".parse().unwrap();
//! let d = decode(&z, &r, hcd, &Params::default(), Selection::Greedy).unwrap();
//! assert_eq!((d.action, d.agent_action, d.intervened, d.dead_end), (1, 0, true, false));
//! assert_eq!(d.probs[0], 0.0);
//! ```

use std::fmt;
use std::str::FromStr;

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

pub mod chunk;
pub mod filter;
pub mod hcd;
pub mod novelty;
pub mod rcd;
pub mod unconstrained;

pub use filter::{fallback_action, Filter};
pub use hcd::{hcd, hcd_into, keep_into, keep_logits, Hcd};
use hcd::{best_allowed_robustness, check_keep};
pub use novelty::{Novelty, NoveltySnapshot};
pub use rcd::{rcd, rcd_bounded, rcd_bounded_into, rcd_into, rcd_keep, rcd_keep_into, Bias, Rcd};
pub use unconstrained::Unconstrained;

/// The generator [`Selection::Sample`] is usually given (seeded, portable).
pub type SampleRng = ChaCha8Rng;

/// A [`SampleRng`] seeded with `seed`.
pub fn sample_rng(seed: u64) -> SampleRng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// The decoding rule: the paper's four modes. Every mode monitors; the mode
/// says what is enforced. Options refine a mode ([`Decoding`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The agent's own distribution, `softmax(z)`; nothing is enforced.
    Unconstrained,
    /// Simplex: the agent's action unless it violates, then a fallback.
    Filter,
    /// Hard constrained decoding: mask actions with `r < margin`.
    #[default]
    Hcd,
    /// Robustness constrained decoding: `softmax(z + beta * exp(alpha * r))`.
    Rcd,
}

impl Mode {
    /// Every mode, in the order tables list them.
    pub const ALL: [Mode; 4] = [Mode::Unconstrained, Mode::Filter, Mode::Hcd, Mode::Rcd];

    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Unconstrained => "unconstrained",
            Mode::Filter => "filter",
            Mode::Hcd => "hcd",
            Mode::Rcd => "rcd",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The presets: a name for a mode with options, accepted wherever a mode is.
pub const PRESETS: [&str; 4] = ["hcd_keep", "hcd_novel", "rcd_bounded", "rcd_keep"];

/// Every name a mode may be given by: the four modes, then the presets.
pub const MODE_NAMES: [&str; 8] = ["unconstrained", "filter", "hcd", "rcd", "hcd_keep", "hcd_novel", "rcd_bounded", "rcd_keep"];

/// A mode and the options of decoding that refine it: what [`decode_into`]
/// and a shield's strategy are built from. Options a mode does not use are
/// refused by [`Decoding::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Decoding {
    pub mode: Mode,
    /// The kept actions keep the agent's probability (HCD, RCD).
    pub keep_mass: bool,
    /// The visit-count term tilts the moves (needs `keep_mass`).
    pub novelty: bool,
    /// RCD's bias.
    pub bias: Bias,
}

impl From<Mode> for Decoding {
    fn from(mode: Mode) -> Decoding {
        Decoding::of(mode)
    }
}

impl Decoding {
    pub const fn of(mode: Mode) -> Decoding {
        Decoding { mode, keep_mass: false, novelty: false, bias: Bias::Exp }
    }

    /// `hcd_keep` = hcd + keep_mass.
    pub const HCD_KEEP: Decoding = Decoding { mode: Mode::Hcd, keep_mass: true, novelty: false, bias: Bias::Exp };
    /// `hcd_novel` = hcd + keep_mass + novelty.
    pub const HCD_NOVEL: Decoding = Decoding { mode: Mode::Hcd, keep_mass: true, novelty: true, bias: Bias::Exp };
    /// `rcd_bounded` = rcd + bias="bounded".
    pub const RCD_BOUNDED: Decoding = Decoding { mode: Mode::Rcd, keep_mass: false, novelty: false, bias: Bias::Bounded };
    /// `rcd_keep` = rcd + bias="bounded" + keep_mass + novelty.
    pub const RCD_KEEP: Decoding = Decoding { mode: Mode::Rcd, keep_mass: true, novelty: true, bias: Bias::Bounded };

    /// The decoding a preset or mode name stands for, or `None`.
    pub fn preset(name: &str) -> Option<Decoding> {
        Some(match name {
            "hcd_keep" => Decoding::HCD_KEEP,
            "hcd_novel" => Decoding::HCD_NOVEL,
            "rcd_bounded" => Decoding::RCD_BOUNDED,
            "rcd_keep" => Decoding::RCD_KEEP,
            other => Decoding::of(Mode::ALL.into_iter().find(|m| m.as_str() == other)?),
        })
    }

    /// The name tables and records use: the preset's when the options are
    /// exactly one's, else the mode's followed by its options.
    pub fn label(&self) -> String {
        if let Some(name) = MODE_NAMES.into_iter().find(|n| Decoding::preset(n) == Some(*self)) {
            return name.to_string();
        }
        let mut label = self.mode.as_str().to_string();
        if self.mode == Mode::Rcd && self.bias != Bias::Exp {
            label += &format!("+bias={}", self.bias);
        }
        if self.keep_mass {
            label += "+keep_mass";
        }
        if self.novelty {
            label += "+novelty";
        }
        label
    }

    /// Refuses an option the mode does not use, naming the modes that do.
    pub fn validate(&self) -> Result<()> {
        let refuse = |what: &str, users: &str| {
            Err(Error::InvalidArgument(format!("{what} is not used by mode \"{}\"; {users}", self.mode)))
        };
        let keeps = matches!(self.mode, Mode::Hcd | Mode::Rcd);
        if self.keep_mass && !keeps {
            return refuse("keep_mass", "it is an option of \"hcd\" and \"rcd\"");
        }
        if self.novelty && !keeps {
            return refuse("novelty", "it is an option of \"hcd\" and \"rcd\" (with keep_mass=True)");
        }
        if self.novelty && !self.keep_mass {
            return Err(Error::InvalidArgument(
                "novelty needs keep_mass=True: the visit-count term tilts the moves' share of the kept mass (preset \"hcd_novel\" = hcd + keep_mass + novelty)".into(),
            ));
        }
        if self.bias != Bias::Exp && self.mode != Mode::Rcd {
            return refuse("bias", "it is an option of \"rcd\"");
        }
        Ok(())
    }

    /// The decoder family's strategy.
    pub fn strategy(&self) -> &'static dyn Strategy {
        match (self.mode, self.keep_mass, self.bias) {
            (Mode::Unconstrained, ..) => &Unconstrained,
            (Mode::Filter, ..) => &Filter,
            (Mode::Hcd, false, _) => &Hcd { keep_mass: false },
            (Mode::Hcd, true, _) => &Hcd { keep_mass: true },
            (Mode::Rcd, false, Bias::Exp) => &Rcd { bias: Bias::Exp, keep_mass: false },
            (Mode::Rcd, false, Bias::Bounded) => &Rcd { bias: Bias::Bounded, keep_mass: false },
            (Mode::Rcd, true, Bias::Exp) => &Rcd { bias: Bias::Exp, keep_mass: true },
            (Mode::Rcd, true, Bias::Bounded) => &Rcd { bias: Bias::Bounded, keep_mass: true },
        }
    }
}

impl fmt::Display for Decoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.label())
    }
}

impl FromStr for Decoding {
    type Err = Error;
    /// A mode or preset name, exactly as [`MODE_NAMES`] spells it. Former
    /// spellings are refused with the name to use instead, so old scripts
    /// fail loudly rather than run another experiment.
    fn from_str(s: &str) -> Result<Self> {
        if let Some(d) = Decoding::preset(s) {
            return Ok(d);
        }
        let allowed = MODE_NAMES.map(|m| format!("\"{m}\"")).join(", ");
        let hint = match s.to_ascii_lowercase().as_str() {
            "none" | "monitor" | "off" => {
                " (every mode monitors the spec; \"unconstrained\" is the one that enforces nothing)".to_string()
            }
            "hcd_detour" => " (hcd_detour was removed: it measured no better than \"hcd_novel\")".to_string(),
            lower => match MODE_NAMES.into_iter().find(|m| *m == lower) {
                Some(m) => format!(" (did you mean \"{m}\"? modes are lower case)"),
                None => crate::suggest::suggest(s, MODE_NAMES.into_iter())
                    .map(|m| format!(" (did you mean \"{m}\"?)"))
                    .unwrap_or_default(),
            },
        };
        Err(Error::InvalidArgument(format!("unknown decoding mode `{s}`{hint}; allowed: {allowed}")))
    }
}

impl FromStr for Mode {
    type Err = Error;
    /// One of the four modes (a preset is a [`Decoding`], not a mode).
    fn from_str(s: &str) -> Result<Self> {
        let d: Decoding = s.parse()?;
        if Decoding::of(d.mode) != d {
            return Err(Error::InvalidArgument(format!(
                "`{s}` is a preset (a mode with options), not a mode; allowed modes: \"unconstrained\", \"filter\", \"hcd\", \"rcd\""
            )));
        }
        Ok(d.mode)
    }
}

/// What a strategy's mask reads of a scored state.
#[derive(Debug, Clone, Copy)]
pub struct MaskInput<'a> {
    /// 0 for the actions the env allows, `-inf` for those it forbids.
    pub allowed: &'a [f64],
    /// The robustness as scored (RCD biases it).
    pub robustness: &'a [f64],
    /// What is compared with `margin`: the robustness, or its slack over
    /// per-action margins (then `margin` is 0).
    pub effective: &'a [f64],
    pub margin: f64,
    /// The largest effective robustness among the allowed actions.
    pub best: f64,
    pub params: Params<'a>,
}

impl MaskInput<'_> {
    pub fn legal(&self, a: usize) -> bool {
        self.allowed[a] == 0.0
    }
}

/// What [`Strategy::distribution`] wrote and how the action is chosen from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Support {
    /// Adjusted logits (softmaxed by the caller); the action is a draw
    /// coupled with the agent's own ([`Verdict`]).
    Logits,
    /// The agent's own distribution; the action is the agent's.
    Agent,
    /// A final distribution; the action is the agent's unless it is below
    /// the margin, then this fallback.
    Fallback(usize),
}

/// One decoder family: the mask it lets through in a scored state, and its
/// distribution over the agent's logits.
pub trait Strategy: Sync {
    /// The actions the decoder lets through (`mask`) and RCD's bias relative
    /// to the largest (`bias`, left 0 by the others).
    fn mask(&self, m: &MaskInput<'_>, mask: &mut [bool], bias: &mut [f64]) -> Result<()>;
    /// The adjusted distribution for logits `z` (checked) and robustness `r`
    /// into `out`; `agent` is `softmax(z)`.
    fn distribution(&self, z: &[f64], r: &[f64], params: &Params<'_>, agent: &[f64], out: &mut [f64]) -> Support;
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
    /// The kept actions of the `keep_mass` option: terminal
    /// or no-op actions whose probability masking must not inflate (on
    /// SafeNav `end`, which ends the episode without moving).
    pub keep: &'a [usize],
    /// The `novelty` option's weight per visit (finite, `>= 0`; 0 = no
    /// visit penalty; unused without [`Decoding::novelty`]).
    pub kappa: f64,
    /// Per action, how often the executed trajectory visited the cell of its
    /// predicted next pose (finite, `>= 0`; empty = never). The [`Shield`]
    /// fills it from its per-episode counts.
    ///
    /// [`Shield`]: crate::shield::Shield
    pub visits: &'a [f64],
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

pub(crate) fn check_len(what: &str, got: usize, expected: usize) -> Result<()> {
    if got != expected {
        return Err(Error::Shape(format!("{what} has {got} entries, expected {expected} (one per action, like the logits)")));
    }
    Ok(())
}

/// Logits: non-empty, no NaN or `+inf`, at least one finite.
pub(crate) fn check_logits(z: &[f64]) -> Result<()> {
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

pub(crate) fn check_robustness(r: &[f64], n: usize) -> Result<()> {
    check_len("robustness", r.len(), n)?;
    if let Some(i) = r.iter().position(|v| v.is_nan()) {
        return Err(Error::NonFinite(format!("robustness[{i}] is NaN; robustness may be +-inf but not NaN")));
    }
    Ok(())
}

pub(crate) fn check_finite_param(name: &str, v: f64, non_negative: bool) -> Result<()> {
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
pub(crate) fn softmax_in_place(out: &mut [f64]) {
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

impl Params<'_> {
    /// The one set of argument checks for `n` actions: finite margin,
    /// finite non-negative alpha, beta and kappa, fallback, in-place and kept
    /// actions in range, one finite non-negative visit count per action (or none).
    pub fn validate(&self, n: usize) -> Result<()> {
        check_finite_param("margin", self.margin, false)?;
        check_keep(self.keep, self.kappa, self.visits, n)?;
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
    decoding: impl Into<Decoding>,
    params: &Params<'_>,
    selection: Selection<'_>,
    probs: &mut [f64],
    agent_probs: &mut [f64],
) -> Result<Verdict> {
    let decoding = decoding.into();
    check_logits(z)?;
    check_robustness(r, z.len())?;
    params.validate(z.len())?;
    check_len("probs buffer", probs.len(), z.len())?;
    check_len("agent_probs buffer", agent_probs.len(), z.len())?;

    let dead_end = best_allowed_robustness(z, r) < params.margin;
    agent_probs.copy_from_slice(z);
    softmax_in_place(agent_probs);
    let kappa = if decoding.novelty { params.kappa } else { 0.0 };
    let params = &Params { kappa, ..*params };
    let support = decoding.strategy().distribution(z, r, params, agent_probs, probs);
    if support == Support::Logits {
        softmax_in_place(probs);
    }

    let mut uniforms = match selection {
        Selection::Greedy => None,
        Selection::Sample(rng) => Some(Uniforms::Rng(rng)),
        Selection::Uniforms(u) => Some(Uniforms::Fixed(u, 0)),
    };
    let (agent_action, action) = match (&mut uniforms, support) {
        (None, Support::Agent) => {
            let a = argmax(z);
            (a, a)
        }
        (None, Support::Logits) => (argmax(z), argmax(probs)),
        (Some(u), Support::Agent) => {
            let a = draw(agent_probs, u.next());
            (a, a)
        }
        (Some(u), Support::Logits) => {
            let a0 = draw(agent_probs, u.next());
            (a0, coupled_draw(a0, agent_probs, probs, u))
        }
        (sel, Support::Fallback(f)) => {
            let a0 = match sel {
                None => argmax(z),
                Some(u) => draw(agent_probs, u.next()),
            };
            (a0, if r[a0] >= params.margin { a0 } else { f })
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
pub fn decode(z: &[f64], r: &[f64], decoding: impl Into<Decoding>, params: &Params<'_>, selection: Selection<'_>) -> Result<Decision> {
    let mut probs = vec![0.0; z.len()];
    let mut agent_probs = vec![0.0; z.len()];
    let v = decode_into(z, r, decoding, params, selection, &mut probs, &mut agent_probs)?;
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
    decoding: impl Into<Decoding>,
    params: &Params<'_>,
    draws: Draws<'_>,
    probs: &mut [f64],
) -> Result<Vec<Verdict>> {
    let decoding = decoding.into();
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
            decode_into(zr, rr, decoding, params, selection, pr, &mut agent)
        })
        .collect()
}

