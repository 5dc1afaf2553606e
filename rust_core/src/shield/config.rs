//! The one configuration schema of a shield, [`ShieldConfig`]: defined here
//! once (serde), validated here once ([`ShieldConfig::validate`]), converted
//! from and to Python once by the bindings. Presets expand here
//! ([`ShieldConfig::from_options`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::decode::{Bias, Decoding, Mode, Params, MODE_NAMES};
use crate::error::{Error, Result};
use crate::model::{Aggregate, Pose};
use crate::safety_cost::CostRule;

/// Which robustness of a candidate prefix decoding compares with the margin.
///
/// A prefix leaves the future open: a deadline `F[0,20] q` is not violated
/// yet at the step it starts, although its clipped prefix value is negative.
/// [`Monitor::peek_bounds`](crate::stl::Monitor::peek_bounds) gives the
/// interval of the robustness over every continuation; the rule picks a side
/// of it, or the clipped value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Rule {
    /// The upper bound: an action is kept while some continuation can still
    /// satisfy the spec (the default). For a pure safety spec (`G` of a
    /// state or past formula) it is the clipped value.
    #[default]
    Possible,
    /// The lower bound: an action is kept only if every continuation
    /// satisfies the spec (cautious: open obligations count as violated).
    Certain,
    /// The robustness of the prefix as if the trace ended there (windows
    /// clipped at its end), the paper's rule.
    Prefix,
}

impl Rule {
    pub fn as_str(&self) -> &'static str {
        match self {
            Rule::Possible => "possible",
            Rule::Certain => "certain",
            Rule::Prefix => "prefix",
        }
    }
}

impl std::str::FromStr for Rule {
    type Err = Error;
    fn from_str(s: &str) -> Result<Rule> {
        [Rule::Possible, Rule::Certain, Rule::Prefix].into_iter().find(|r| r.as_str() == s).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "unknown prefix rule `{s}`; allowed: \"possible\" (upper bound over continuations, the default), \
                 \"certain\" (lower bound), \"prefix\" (the clipped prefix value)"
            ))
        })
    }
}

/// The model-fault rule: after a step whose executed action's predicted
/// position was off the true one by more than that action's threshold (the
/// margins are calibrated for a model that holds, e.g. free motion; an error
/// well beyond them means it does not hold here, e.g. the base is in
/// contact), the next `window` decisions score each action by the worst
/// case over its error set: every position within `margins[a]` of the
/// prediction, compared with 0. Each new fault restarts the window. One-step
/// scoring only. The position is the model's declared [`Pose`] (one or two
/// components).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultRule {
    /// Decisions a detected fault lasts (`>= 1`).
    pub window: usize,
    /// Per action, the position error of an executed step above which it is
    /// a fault (finite).
    #[serde(with = "crate::floats::vec")]
    pub thresholds: Vec<f64>,
    /// Per action, the radius of the position error set while faulted (finite, `>= 0`).
    #[serde(with = "crate::floats::vec")]
    pub margins: Vec<f64>,
    /// Per action, the radius once a step of the window was executed within
    /// its threshold (from the window's second decision on: each fault
    /// restarts the window); `None`: `margins` for the whole window. Contact
    /// errors fall off after the first clean step (a turn on SafeNav: 166 mm
    /// right after a fault, 75 mm after; docs/design/decoding.md, "Settled margins and swept sets").
    #[serde(default, skip_serializing_if = "Option::is_none", with = "crate::floats::option_vec")]
    pub settled_margins: Option<Vec<f64>>,
    /// The error set covers the path from the committed position to the
    /// prediction, not only its end ([`fault_error_set`](super::margins::fault_error_set)):
    /// the radii are then distances from that path. A blocked move errs by up
    /// to its length from its prediction but stays near its path (on SafeNav
    /// 315 mm against 109 mm; docs/design/decoding.md, "Settled margins and swept sets").
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub swept: bool,
    /// While the window goes on past the next decision, an action counts as
    /// safe only if after it some motion (an action other than the no-op
    /// actions, [`ShieldConfig::keep`]) is still safe by its error set:
    /// otherwise a faulted agent near a boundary can step where only a no-op
    /// is left (on SafeNav, `end`). Applied only where a motion stays safe;
    /// needs a model to predict the second step.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_moving: bool,
}

impl FaultRule {
    /// The error sets' radii at a decision of the window: `settled` once a
    /// step since the fault was clean ([`settled_margins`](Self::settled_margins), if given).
    pub fn radii(&self, settled: bool) -> &[f64] {
        match (&self.settled_margins, settled) {
            (Some(m), true) => m,
            _ => &self.margins,
        }
    }
}

/// The novelty term's default weight per visit.
pub const DEFAULT_KAPPA: f64 = 1.0;
/// The legacy cell `(side, degrees)` of a pose of two positions and a
/// heading: 15 cm x 30 deg (one primitive's step and turn apart on SafeNav).
pub const LEGACY_NOVELTY_CELL: [f64; 2] = [0.15, 30.0];

/// How a [`Shield`](super::Shield) decodes: the mode, its options and the
/// scoring settings. Every field has a default; unknown keys are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShieldConfig {
    /// One of the paper's four modes (presets expand into mode + options).
    pub mode: Mode,
    /// HCD, RCD: the kept actions keep the agent's probability; the masked
    /// or penalised mass goes to the other moves.
    pub keep_mass: bool,
    /// The kept actions (with `keep_mass`); default: the model's no-op actions.
    pub keep: Option<Vec<usize>>,
    /// The visit-count term's weight `kappa >= 0` (HCD, RCD with `keep_mass`;
    /// needs a declared pose). `None`: off.
    #[serde(with = "crate::floats::option")]
    pub novelty: Option<f64>,
    /// The novelty term's cell side per pose component, in the state's units
    /// (a pose of two positions and a heading also takes the legacy
    /// `(metres, degrees)`). `None`: 0.15 per position, 30 degrees of heading.
    #[serde(with = "crate::floats::option_vec")]
    pub novelty_cell: Option<Vec<f64>>,
    /// RCD's bias (`None`: the paper's `exp`).
    #[serde(with = "as_text::option")]
    pub bias: Option<Bias>,
    /// Robustness an action needs to count as safe (finite).
    #[serde(with = "crate::floats")]
    pub margin: f64,
    /// RCD's `alpha` and `beta` (finite, `>= 0`).
    #[serde(with = "crate::floats")]
    pub alpha: f64,
    #[serde(with = "crate::floats")]
    pub beta: f64,
    /// Steps of lookahead: 1 is the paper's rule.
    pub horizon: usize,
    /// The preferred fallback action.
    pub fallback: Option<usize>,
    /// The fallback's candidates (actions that cannot violate immediately);
    /// default: the unicycle's in-place actions.
    pub in_place: Option<Vec<usize>>,
    /// `false` executes actions outside the mask anyway; every step says so.
    pub enforce: bool,
    /// How the outcomes of a set-valued model are combined ("worst", "mean", "quantile:Q").
    #[serde(with = "as_text")]
    pub aggregate: Aggregate,
    /// The most candidate sequences one step's lookahead may score.
    pub max_sequences: Option<usize>,
    /// Milliseconds a step's scoring may take before the shield warns once.
    #[serde(with = "crate::floats::option")]
    pub budget_ms: Option<f64>,
    /// Which robustness of a candidate prefix is compared with the margin.
    #[serde(with = "as_text")]
    pub rule: Rule,
    /// What the safety cost of a step counts ("onset", "violated").
    #[serde(with = "as_text")]
    pub cost: CostRule,
    /// Declared variable ranges: name -> (lo, hi), `None` = unbounded.
    #[serde(with = "crate::floats::bounds")]
    pub ranges: Option<BTreeMap<String, (Option<f64>, Option<f64>)>>,
    /// Per-action margins (one finite value per action) instead of `margin`.
    #[serde(with = "crate::floats::option_vec")]
    pub margins: Option<Vec<f64>>,
    /// What to demand after the model was seen to be wrong.
    pub fault: Option<FaultRule>,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Hcd,
            keep_mass: false,
            keep: None,
            novelty: None,
            novelty_cell: None,
            bias: None,
            margin: 0.0,
            alpha: 1.0,
            beta: 1.0,
            horizon: 1,
            fallback: None,
            in_place: None,
            enforce: true,
            aggregate: Aggregate::Worst,
            max_sequences: None,
            budget_ms: None,
            rule: Rule::Possible,
            cost: CostRule::Onset,
            ranges: None,
            margins: None,
            fault: None,
        }
    }
}

/// Fields as their text form (`Display`/`FromStr`): the aggregate and the cost rule.
mod as_text {
    use serde::{Deserialize, Deserializer, Serializer};

    pub trait Text: Sized {
        fn text(&self) -> String;
        fn parse(s: &str) -> crate::Result<Self>;
    }
    impl Text for crate::model::Aggregate {
        fn text(&self) -> String {
            self.as_string()
        }
        fn parse(s: &str) -> crate::Result<Self> {
            s.parse()
        }
    }
    impl Text for crate::safety_cost::CostRule {
        fn text(&self) -> String {
            self.as_str().to_string()
        }
        fn parse(s: &str) -> crate::Result<Self> {
            s.parse()
        }
    }
    impl Text for super::Rule {
        fn text(&self) -> String {
            self.as_str().to_string()
        }
        fn parse(s: &str) -> crate::Result<Self> {
            s.parse()
        }
    }
    impl Text for crate::decode::Bias {
        fn text(&self) -> String {
            self.as_str().to_string()
        }
        fn parse(s: &str) -> crate::Result<Self> {
            s.parse()
        }
    }
    pub mod option {
        use super::Text;
        use serde::{Deserialize, Deserializer, Serializer};
        pub fn serialize<T: Text, S: Serializer>(v: &Option<T>, s: S) -> Result<S::Ok, S::Error> {
            match v {
                None => s.serialize_none(),
                Some(t) => s.serialize_str(&t.text()),
            }
        }
        pub fn deserialize<'de, T: Text, D: Deserializer<'de>>(d: D) -> Result<Option<T>, D::Error> {
            Option::<String>::deserialize(d)?.map(|s| T::parse(&s).map_err(serde::de::Error::custom)).transpose()
        }
    }
    pub fn serialize<T: Text, S: Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&v.text())
    }
    pub fn deserialize<'de, T: Text, D: Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        let s = String::deserialize(d)?;
        T::parse(&s).map_err(serde::de::Error::custom)
    }
}

impl ShieldConfig {
    /// The default settings under `decoding` (novelty at its default weight).
    pub fn of(decoding: impl Into<Decoding>) -> ShieldConfig {
        let d = decoding.into();
        ShieldConfig {
            mode: d.mode,
            keep_mass: d.keep_mass,
            novelty: d.novelty.then_some(DEFAULT_KAPPA),
            bias: (d.bias != Bias::Exp).then_some(d.bias),
            ..ShieldConfig::default()
        }
    }

    /// A config from named options (the keyword arguments of the Python
    /// constructors, or a JSON object): `mode` may be a preset, which sets its
    /// options first (options given beside it win). The former keyword
    /// `kappa` sets the novelty weight when novelty is on (and is ignored
    /// otherwise). `None`/`null` values mean "the default".
    pub fn from_options(mut options: Map<String, Value>) -> Result<ShieldConfig> {
        // `mode=None` could be read as "no shield"; it is refused rather than taken as the default (hcd)
        if options.get("mode").is_some_and(Value::is_null) {
            return Err(Error::InvalidArgument(format!(
                "mode=None is not a mode: give one of {} (\"unconstrained\" enforces nothing), or leave mode out for \"hcd\"",
                MODE_NAMES.map(|m| format!("\"{m}\"")).join(", ")
            )));
        }
        options.retain(|_, v| !v.is_null());
        let mode = match options.remove("mode") {
            None => Decoding::of(Mode::Hcd),
            Some(Value::String(name)) => name.parse::<Decoding>()?,
            Some(other) => {
                return Err(Error::InvalidArgument(format!(
                    "mode must be a string, one of {}; got {other}",
                    MODE_NAMES.map(|m| format!("\"{m}\"")).join(", ")
                )))
            }
        };
        // the former name of the novelty weight, used when the preset has novelty
        let kappa = options.remove("kappa");
        let mut preset = Map::new();
        preset.insert("mode".into(), Value::String(mode.mode.as_str().into()));
        if mode.keep_mass {
            preset.insert("keep_mass".into(), Value::Bool(true));
        }
        if mode.novelty {
            preset.insert("novelty".into(), kappa.unwrap_or(DEFAULT_KAPPA.into()));
        }
        if mode.bias != Bias::Exp {
            preset.insert("bias".into(), Value::String(mode.bias.as_str().into()));
        }
        preset.extend(options);
        // the former fault tuple (window, thresholds, margins)
        if let Some(Value::Array(parts)) = preset.get("fault") {
            if let [window, thresholds, margins] = &parts[..] {
                let fault = serde_json::json!({"window": window, "thresholds": thresholds, "margins": margins});
                preset.insert("fault".into(), fault);
            }
        }
        serde_json::from_value(Value::Object(preset)).map_err(|e| {
            let message = e.to_string();
            let hint = if message.contains("unknown field") {
                " (see ShieldConfig for every option)"
            } else {
                ""
            };
            Error::InvalidArgument(format!("shield configuration: {message}{hint}"))
        })
    }

    /// The config as a JSON object (every field).
    pub fn to_options(&self) -> Map<String, Value> {
        match serde_json::to_value(self) {
            Ok(Value::Object(m)) => m,
            _ => unreachable!("a ShieldConfig serializes to an object"),
        }
    }

    /// The decoding this config's mode and options make.
    pub fn decoding(&self) -> Decoding {
        Decoding {
            mode: self.mode,
            keep_mass: self.keep_mass,
            novelty: self.novelty.is_some(),
            bias: self.bias.unwrap_or_default(),
        }
    }

    /// The name of the mode and its options ([`Decoding::label`]).
    pub fn label(&self) -> String {
        self.decoding().label()
    }

    /// The declared ranges in the spec's form (`None` bounds unbounded).
    pub fn range_list(&self) -> Option<Vec<(String, f64, f64)>> {
        self.ranges.as_ref().map(|r| {
            r.iter()
                .map(|(name, (lo, hi))| (name.clone(), lo.unwrap_or(f64::NEG_INFINITY), hi.unwrap_or(f64::INFINITY)))
                .collect()
        })
    }

    /// The one place the settings are checked, for `n` actions and the
    /// model's `pose` (what the pose-based rules need).
    pub fn validate(&self, n: usize, pose: Option<&Pose>) -> Result<()> {
        if n == 0 {
            return Err(Error::InvalidArgument("a shield needs at least one action".into()));
        }
        self.decoding().validate()?;
        if self.keep.is_some() && !self.keep_mass {
            return Err(Error::InvalidArgument(
                "keep (the kept actions) is used only with keep_mass=True (modes \"hcd\", \"rcd\"; presets \"hcd_keep\", \"hcd_novel\", \"rcd_keep\")".into(),
            ));
        }
        if self.novelty_cell.is_some() && self.novelty.is_none() && !self.is_legacy_default_cell() {
            return Err(Error::InvalidArgument(
                "novelty_cell is used only with novelty= (the visit-count term; preset \"hcd_novel\")".into(),
            ));
        }
        if self.horizon == 0 {
            return Err(Error::InvalidArgument("horizon must be at least 1 (1 = the paper's one-step rule)".into()));
        }
        let kappa = self.novelty.unwrap_or(0.0);
        Params { kappa, ..self.params(&[]) }.validate(n)?;
        self.aggregate.validate()?;
        if self.max_sequences == Some(0) {
            return Err(Error::InvalidArgument("max_sequences must be at least 1 (or None for the core's limit)".into()));
        }
        if let Some(b) = self.budget_ms {
            if !(b.is_finite() && b > 0.0) {
                return Err(Error::InvalidArgument(format!("budget_ms must be a positive number of milliseconds, got {b}")));
            }
        }
        if let Some(in_place) = &self.in_place {
            self.params(in_place).validate(n)?;
        }
        if let Some(keep) = &self.keep {
            Params { keep, ..self.params(&[]) }.validate(n)?;
        }
        let check_margins = |what: &str, m: &[f64]| -> Result<()> {
            if m.len() != n {
                return Err(Error::Shape(format!("{what} has {} entries, expected one per action ({n})", m.len())));
            }
            match m.iter().position(|v| !v.is_finite()) {
                Some(i) => Err(Error::NonFinite(format!("{what}[{i}] = {}; margins must be finite", m[i]))),
                None => Ok(()),
            }
        };
        if let Some(m) = &self.margins {
            check_margins("margins", m)?;
        }
        if let Some(f) = &self.fault {
            if f.window == 0 {
                return Err(Error::InvalidArgument("fault window must be at least 1 decision (or no fault rule)".into()));
            }
            check_margins("fault margins", &f.margins)?;
            if let Some(i) = f.margins.iter().position(|&m| m < 0.0) {
                return Err(Error::InvalidArgument(format!("fault margins[{i}] = {}; a radius must be >= 0", f.margins[i])));
            }
            if let Some(settled) = &f.settled_margins {
                check_margins("fault settled_margins", settled)?;
                if let Some(i) = settled.iter().position(|&m| m < 0.0) {
                    return Err(Error::InvalidArgument(format!("fault settled_margins[{i}] = {}; a radius must be >= 0", settled[i])));
                }
            }
            check_margins("fault thresholds", &f.thresholds)?;
            let pose = pose.ok_or_else(|| Pose::missing("the fault rule (fault=)"))?;
            if !(1..=2).contains(&pose.position.len()) {
                return Err(Error::InvalidArgument(format!(
                    "the fault rule's error set is a disc in a position of one or two components; the pose has {} ({:?})",
                    pose.position.len(),
                    pose.position
                )));
            }
        }
        if self.novelty.is_some() {
            let pose = pose.ok_or_else(|| Pose::missing("the novelty term (novelty=, preset \"hcd_novel\" / \"rcd_keep\")"))?;
            crate::decode::novelty::Novelty::new(pose.clone(), self.cell_sides(pose)?, n)?; // its cell checks, here too
        }
        Ok(())
    }

    fn is_legacy_default_cell(&self) -> bool {
        self.novelty_cell.as_deref() == Some(&LEGACY_NOVELTY_CELL[..])
    }

    /// The novelty cell's side per component of `pose`: the given sides, or
    /// the legacy `(side, degrees)` of a two-position pose with a heading, or
    /// the default (0.15 per position, 30 degrees of heading).
    pub fn cell_sides(&self, pose: &Pose) -> Result<Vec<f64>> {
        let legacy = |side: f64, degrees: f64| -> Vec<f64> {
            let mut sides = vec![side; pose.position.len()];
            if pose.heading.is_some() {
                sides.push(degrees.to_radians());
            }
            sides
        };
        match self.novelty_cell.as_deref() {
            None => Ok(legacy(LEGACY_NOVELTY_CELL[0], LEGACY_NOVELTY_CELL[1])),
            Some(&[side, degrees]) if pose.heading.is_some() && pose.len() == 3 => Ok(legacy(side, degrees)),
            Some(sides) if sides.len() == pose.len() => Ok(sides.to_vec()),
            Some(sides) => Err(Error::Shape(format!(
                "novelty_cell has {} sides, the pose has {} components (position {:?}, heading {:?}): give one cell side per component",
                sides.len(),
                pose.len(),
                pose.position,
                pose.heading
            ))),
        }
    }

    /// The parameters of a free decoder (`decode`) under these settings, with the novelty term's `visits`.
    pub fn decoder_params<'a>(&'a self, visits: &'a [f64]) -> Params<'a> {
        Params { keep: self.keep.as_deref().unwrap_or(&[]), visits, ..self.params(self.in_place.as_deref().unwrap_or(&[])) }
    }

    pub(crate) fn params<'a>(&self, in_place: &'a [usize]) -> Params<'a> {
        Params {
            alpha: self.alpha,
            beta: self.beta,
            margin: self.margin,
            fallback: self.fallback,
            in_place,
            keep: &[],
            kappa: self.novelty.unwrap_or(0.0),
            visits: &[],
        }
    }
}
