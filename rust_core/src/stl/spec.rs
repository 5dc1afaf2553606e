//! `Spec`: parsed formula plus the names and regions it is over.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use super::ast::Formula;
use super::parser::{parse, Scope};
use super::printer::print;
use super::semantics;
use super::state::Context;
use crate::error::{Error, Result};
use crate::geometry::Regions;

/// The state variables of a spec when none are given: a planar pose.
pub const DEFAULT_VARIABLES: [&str; 3] = ["x", "y", "theta"];

/// Whether the linear-cost warning (`cost::linear_cost`) has been given
/// for a spec: shared by the spec's copies (a shield's spec with ranges
/// declared is a copy), so `monitor()`, `Shield` and the wrapper give it
/// once for one spec. Not part of a spec's value: every two compare equal.
#[derive(Debug, Clone, Default)]
pub struct Announced(Arc<AtomicBool>);

impl PartialEq for Announced {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    formula: Formula,
    announced: Announced,
    variables: Vec<String>,
    context: Context,
    /// Declared ranges of the variables, `(lo, hi)` per variable in state
    /// order (undeclared: unbounded); `None` when none are declared.
    ranges: Option<Vec<(f64, f64)>>,
}

impl Spec {
    /// Parses `text` over state `variables` (in state-vector order) and `regions`.
    pub fn parse(text: &str, variables: &[String], regions: Regions) -> Result<Spec> {
        check_variables(variables)?;
        let formula = parse(text, Scope { variables, regions: &regions })?;
        let position = variables
            .iter()
            .position(|v| v == "x")
            .zip(variables.iter().position(|v| v == "y"));
        if position.is_none() && uses_regions(&formula) {
            let name = first_region(&formula).map(|i| regions.names()[i].clone()).unwrap_or_default();
            return Err(Error::Region {
                name,
                message: format!(
                    "`in(...)` and `dist(...)` need state variables named `x` and `y`; the spec's variables are [{}]",
                    crate::suggest::listing(variables.iter().map(String::as_str), |v| format!("{v:?}"))
                ),
            });
        }
        Ok(Spec {
            formula,
            announced: Announced::default(),
            variables: variables.to_vec(),
            context: Context { regions, position },
            ranges: None,
        })
    }

    /// This spec with declared variable ranges: `(name, lo, hi)` says every
    /// sample not yet seen has `lo <= name <= hi` (a side may be infinite).
    /// Intervals over continuations (`Monitor::peek_bounds`) then bound each
    /// unknown sample's atoms by their values over the declared box instead of
    /// `+-inf` (docs/design/intervals.md). Replaces earlier declarations; an
    /// empty list removes them. Robustness of traces does not change.
    pub fn with_ranges(&self, declared: &[(String, f64, f64)]) -> Result<Spec> {
        let mut bounds = vec![(f64::NEG_INFINITY, f64::INFINITY); self.dim()];
        let mut seen = vec![false; self.dim()];
        for (name, lo, hi) in declared {
            let Some(i) = self.variables.iter().position(|v| v == name) else {
                return Err(Error::InvalidArgument(format!(
                    "ranges: `{name}` is not a variable of the spec; its variables are {}{}",
                    self.variable_listing(),
                    crate::suggest::did_you_mean(name, self.variables.iter().map(String::as_str))
                )));
            };
            if lo.is_nan() || hi.is_nan() {
                return Err(Error::NonFinite(format!(
                    "ranges: `{name}` has the bounds ({lo}, {hi}); a bound must be a number (an infinite one for an unbounded side), not NaN"
                )));
            }
            if lo > hi || *lo == f64::INFINITY || *hi == f64::NEG_INFINITY {
                return Err(Error::InvalidArgument(format!(
                    "ranges: `{name}` has the bounds ({lo}, {hi}), which no value satisfies; give (lo, hi) with lo <= hi"
                )));
            }
            if std::mem::replace(&mut seen[i], true) {
                return Err(Error::InvalidArgument(format!("ranges: `{name}` is given twice")));
            }
            bounds[i] = (*lo, *hi);
        }
        // declaring (-inf, inf) declares nothing: the same intervals, nothing to check
        let unbounded = bounds.iter().all(|b| *b == (f64::NEG_INFINITY, f64::INFINITY));
        let ranges = (!unbounded).then_some(bounds);
        Ok(Spec { ranges, ..self.clone() })
    }

    /// The declared range of every variable (state order; undeclared ones
    /// `(-inf, inf)`), or `None` when no variable has a bounded one.
    pub fn ranges(&self) -> Option<&[(f64, f64)]> {
        self.ranges.as_deref()
    }

    /// The range of every variable, `(-inf, inf)` where none is declared.
    pub fn variable_ranges(&self) -> Vec<(f64, f64)> {
        self.ranges.clone().unwrap_or_else(|| vec![(f64::NEG_INFINITY, f64::INFINITY); self.dim()])
    }

    /// The declared ranges that bound something, in state order:
    /// `with_ranges` of them gives this spec again.
    pub fn declared_ranges(&self) -> Vec<(String, f64, f64)> {
        match &self.ranges {
            None => Vec::new(),
            Some(bounds) => self
                .variables
                .iter()
                .zip(bounds)
                .filter(|(_, b)| **b != (f64::NEG_INFINITY, f64::INFINITY))
                .map(|(v, &(lo, hi))| (v.clone(), lo, hi))
                .collect(),
        }
    }

    /// The first component of `state` outside its declared range, as a
    /// sentence, or `None` (always when no range is declared).
    pub fn out_of_range(&self, state: &[f64]) -> Option<String> {
        let bounds = self.ranges.as_ref()?;
        let i = state.iter().zip(bounds).position(|(v, (lo, hi))| !(lo <= v && v <= hi))?;
        let (lo, hi) = bounds[i];
        Some(format!(
            "the state has `{}` = {} outside its declared range [{lo}, {hi}]; the intervals assume samples not yet seen stay \
             within the ranges, so declare a range the variable cannot leave (ranges=)",
            self.variables[i], state[i]
        ))
    }

    /// This spec with another formula over the same names (a rewrite).
    pub(crate) fn with_formula(&self, formula: Formula) -> Spec {
        Spec { formula, announced: Announced::default(), ..self.clone() }
    }

    /// True the first time it is asked of this spec or any copy of it: the
    /// bindings give the linear-cost warning then.
    pub fn first_announcement(&self) -> bool {
        !self.announced.0.swap(true, Ordering::Relaxed)
    }

    /// The variables for a message (the first few of a long list).
    pub fn variable_listing(&self) -> String {
        crate::suggest::listing(self.variables.iter().map(String::as_str), str::to_string)
    }

    pub fn formula(&self) -> &Formula {
        &self.formula
    }

    pub fn variables(&self) -> &[String] {
        &self.variables
    }

    pub fn regions(&self) -> &Regions {
        &self.context.regions
    }

    pub fn context(&self) -> &Context {
        &self.context
    }

    /// Length of one state vector.
    pub fn dim(&self) -> usize {
        self.variables.len()
    }

    /// Normalised spec text; parses back to the same formula.
    pub fn to_text(&self) -> String {
        print(&self.formula, &self.variables, self.context.regions.names())
    }

    /// The sub-formulas whose value at a time is decided only by later
    /// samples (a top future operator), in the order they appear, each once:
    /// `(text, kind, steps)` with kind `"deadline"` for `F`/`U` (something
    /// must happen by the window's end: a prefix counts it violated until it
    /// happens, the interval keeps it open until the window has passed),
    /// `"window"` for `G`/`W` (must hold throughout: a prefix counts the
    /// part not yet seen as satisfied) and `"next"` for `X`; `steps` is the
    /// window's end (`None`: unbounded).
    pub fn open_obligations(&self) -> Vec<(String, &'static str, Option<u64>)> {
        fn walk(f: &Formula, out: &mut Vec<Formula>) {
            use Formula::*;
            if matches!(f, Eventually(..) | Until(..) | Always(..) | Unless(..) | Next(_)) && !out.contains(f) {
                out.push(f.clone());
            }
            for c in f.children() {
                walk(c, out);
            }
        }
        let mut found = Vec::new();
        walk(&self.formula, &mut found);
        found
            .into_iter()
            .map(|f| {
                let (kind, steps) = match &f {
                    Formula::Eventually(i, _) | Formula::Until(i, ..) => ("deadline", i.hi),
                    Formula::Always(i, _) | Formula::Unless(i, ..) => ("window", i.hi),
                    _ => ("next", Some(1)),
                };
                (print(&f, &self.variables, self.context.regions.names()), kind, steps)
            })
            .collect()
    }

    /// `rho(spec, trace, t)` for every t; `trace` is row-major `(T, dim)`.
    pub fn robustness_trace(&self, trace: &[f64]) -> Result<Vec<f64>> {
        let rows = trace.len() / self.dim().max(1);
        self.check_states(trace, rows, "trace")?;
        semantics::robustness_trace(&self.formula, trace, self.dim(), &self.context)
    }

    /// `rho(spec, trace, 0)`.
    pub fn robustness(&self, trace: &[f64]) -> Result<f64> {
        Ok(self.robustness_trace(trace)?[0])
    }

    /// Checks that `data` holds `count` finite states of this spec's length.
    pub fn check_states(&self, data: &[f64], count: usize, what: &str) -> Result<()> {
        let dim = self.dim();
        if data.len() != count * dim || !data.len().is_multiple_of(dim) {
            return Err(Error::Shape(format!(
                "{what} has {} numbers, expected {count} state(s) of {dim} ({})",
                data.len(),
                self.variable_listing()
            )));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite(format!(
                "{what}: state {} has {} in `{}`; states must be finite (a NaN state cannot decide an action)",
                i / dim,
                data[i],
                self.variables[i % dim]
            )));
        }
        Ok(())
    }
}

fn check_variables(variables: &[String]) -> Result<()> {
    if variables.is_empty() {
        return Err(Error::InvalidArgument("a spec needs at least one state variable".into()));
    }
    // a set, not a scan of the names before: 10^5 variables are declared in linear time
    let mut seen = std::collections::HashSet::with_capacity(variables.len());
    crate::work::add(variables.len());
    for v in variables {
        let identifier = v.chars().next().is_some_and(|c| c.is_alphabetic() || c == '_')
            && v.chars().all(|c| c.is_alphanumeric() || c == '_');
        if !identifier || super::lexer::is_keyword(v) || ["in", "abs", "dist"].contains(&v.as_str()) {
            return Err(Error::InvalidArgument(format!(
                "variable name `{v}` is not usable: names are identifiers and not keywords of the spec language (G, F, U, not, ...)"
            )));
        }
        if !seen.insert(v.as_str()) {
            return Err(Error::InvalidArgument(format!("variable `{v}` is given twice")));
        }
    }
    Ok(())
}

fn uses_regions(f: &Formula) -> bool {
    first_region(f).is_some()
}

fn first_region(f: &Formula) -> Option<usize> {
    use super::ast::Expr;
    fn in_expr(e: &Expr) -> Option<usize> {
        match e {
            Expr::Dist(r) => Some(*r),
            Expr::Neg(a) | Expr::Abs(a) => in_expr(a),
            Expr::Bin(_, a, b) => in_expr(a).or_else(|| in_expr(b)),
            Expr::Call(_, args) => args.iter().find_map(in_expr),
            Expr::Const(_) | Expr::Var(_) => None,
        }
    }
    match f {
        Formula::In(r) => Some(*r),
        Formula::Cmp(_, a, b) => in_expr(a).or_else(|| in_expr(b)),
        _ => f.children().into_iter().find_map(|c| first_region(c)),
    }
}
