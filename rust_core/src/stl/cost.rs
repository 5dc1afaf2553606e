//! Which specs the online monitor runs in time linear in the trace length
//! at every step, what makes them so, and the bounded rewrite that would
//! not (issue 19, item 8: `monitor()`, `Shield` and `SafeDecWrapper` warn
//! once with this).
//!
//! A spec is linear when a future operator that sits under another temporal
//! operator has an unbounded window (`G (p -> F q)`, `F G p`): its value at
//! every earlier time can change with each new sample, so each step
//! re-evaluates the whole trace. A window longer than
//! [`MAX_INCREMENTAL_WINDOW`] does the same over every episode shorter than
//! it. The rewrite bounds those operators (`F` to `F[0,100]`, `[a,inf)` to
//! `[a,a+100]`), keeping only the ones it needs: an operator whose
//! unbounded form the monitor handles (`G (L or G B)` is `G (B or H L)`) is
//! left as it is.

use std::sync::Arc;

use super::ast::{Formula, Interval};
use super::monitor::{Monitor, MAX_INCREMENTAL_WINDOW};
use super::spec::Spec;

/// The window the suggested rewrite gives an operator: a placeholder the
/// message asks the user to choose.
pub const SUGGESTED_STEPS: u64 = 100;

/// Above this many candidate operators the rewrite bounds all of them
/// instead of testing which ones it needs (one compilation per candidate).
const MINIMISE_UP_TO: usize = 16;

/// Why a spec's monitor costs time linear in the trace at every step.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearCost {
    /// The sub-formula that makes it so (the first of them), as spec text.
    pub culprit: String,
    /// How many other sub-formulas the rewrite had to bound too.
    pub others: usize,
    /// The culprit's window when it is bounded but too long (`None`: unbounded).
    pub steps: Option<u64>,
    /// The whole spec with those windows bounded, which the monitor runs
    /// incrementally; `None` when no such rewrite was found.
    pub rewrite: Option<String>,
}

impl LinearCost {
    /// The warning sentence: what is linear, why, and what would not be
    /// (formulas longer than [`QUOTED_CHARS`] are cut; `Spec.linear_cost()`
    /// has them whole).
    pub fn message(&self) -> String {
        let culprit = clip(&self.culprit);
        let why = match self.steps {
            None => format!(
                "`{}` is an unbounded future operator under another temporal operator: its value at every earlier time can \
                 change with each new sample, so every push and peek re-evaluates the whole trace",
                culprit
            ),
            Some(steps) => format!(
                "`{}` has a window of {steps} steps, beyond the {MAX_INCREMENTAL_WINDOW} the monitor runs in constant time: \
                 every push and peek re-evaluates up to that many samples, so over any episode shorter than it the cost grows \
                 with the trace as an unbounded window's does",
                culprit
            ),
        };
        let others = match self.others {
            0 => String::new(),
            1 => " (and 1 more sub-formula like it)".to_string(),
            n => format!(" (and {n} more sub-formulas like it)"),
        };
        let fix = match &self.rewrite {
            Some(text) => format!(
                "; a bounded window keeps the cost per step constant, e.g. `{}` (choose the bound: the steps within \
                 which it must hold or happen)",
                clip(text)
            ),
            None => "; bound its windows to keep the cost per step constant".to_string(),
        };
        format!("the online monitor's cost per step grows linearly with the trace length: {why}{others}{fix}")
    }
}

/// `None` if the spec's monitor is incremental, else what makes it linear.
pub fn linear_cost(spec: &Spec) -> Option<LinearCost> {
    let incremental = |f: &Formula| Monitor::new(Arc::new(spec.with_formula(f.clone()))).is_incremental();
    if incremental(spec.formula()) {
        return None;
    }
    let text = |f: &Formula| super::printer::print(f, spec.variables(), spec.regions().names());
    let mut candidates = Vec::new();
    collect(spec.formula(), false, &mut 0, &text, &mut candidates);
    let mut chosen = candidates.clone();
    let mut rewritten = bound(spec.formula(), &chosen, &mut 0);
    if !incremental(&rewritten) {
        let culprit = candidates.first().map(|&(_, ref text, steps)| (text.clone(), steps));
        let (culprit, steps) = culprit.unwrap_or_else(|| (spec.to_text(), None));
        return Some(LinearCost { culprit, others: candidates.len().saturating_sub(1), steps, rewrite: None });
    }
    if candidates.len() <= MINIMISE_UP_TO {
        // keep an operator unbounded where the monitor does without bounding it
        for c in candidates.iter() {
            let fewer: Vec<_> = chosen.iter().filter(|k| k.0 != c.0).cloned().collect();
            let attempt = bound(spec.formula(), &fewer, &mut 0);
            if incremental(&attempt) {
                chosen = fewer;
                rewritten = attempt;
            }
        }
    }
    let (_, culprit, steps) = chosen[0].clone();
    let text = spec.with_formula(rewritten).to_text();
    Some(LinearCost { culprit, others: chosen.len() - 1, steps, rewrite: Some(text) })
}

/// Formulas a message quotes whole up to this many characters.
pub const QUOTED_CHARS: usize = 160;

fn clip(text: &str) -> String {
    match text.char_indices().nth(QUOTED_CHARS) {
        None => text.to_string(),
        Some((at, _)) => format!("{}... ({} characters; Spec.linear_cost() has it whole)", &text[..at], text.chars().count()),
    }
}

/// A future operator whose window the rewrite may bound: its pre-order
/// index in the formula, its text and its window (`None`: unbounded).
type Candidate = (usize, String, Option<u64>);

fn window_of(f: &Formula) -> Option<Interval> {
    match f {
        Formula::Always(i, _) | Formula::Eventually(i, _) | Formula::Until(i, ..) | Formula::Unless(i, ..) => Some(*i),
        _ => None,
    }
}

/// The operator looks `hi` steps ahead, so that is the window it keeps.
fn too_long(i: &Interval) -> bool {
    i.hi.is_none_or(|hi| hi > MAX_INCREMENTAL_WINDOW as u64)
}

fn is_temporal(f: &Formula) -> bool {
    !matches!(f, Formula::True | Formula::False | Formula::Cmp(..) | Formula::In(_) | Formula::Not(_) | Formula::And(..) | Formula::Or(..) | Formula::Implies(..) | Formula::Iff(..))
}

/// Future operators with an unbounded or too long window under another
/// temporal operator, in pre-order (`index` numbers every node).
fn collect(f: &Formula, inside: bool, index: &mut usize, text: &dyn Fn(&Formula) -> String, out: &mut Vec<Candidate>) {
    let here = *index;
    *index += 1;
    if let Some(i) = window_of(f) {
        if inside && too_long(&i) {
            out.push((here, text(f), i.hi));
        }
    }
    for c in f.children() {
        collect(c, inside || is_temporal(f), index, text, out);
    }
}

/// `f` with the windows of the `chosen` operators (by pre-order index)
/// bounded to [`SUGGESTED_STEPS`] steps past their start.
fn bound(f: &Formula, chosen: &[Candidate], index: &mut usize) -> Formula {
    use Formula::*;
    let here = *index;
    *index += 1;
    let mut kids = f.children().into_iter().map(|c| Arc::new(bound(c, chosen, index)));
    let mut next = || kids.next().expect("as many children as the formula has");
    let interval = |i: &Interval| match chosen.iter().any(|c| c.0 == here) {
        true => Interval { lo: i.lo, hi: Some(i.lo.saturating_add(SUGGESTED_STEPS)) },
        false => *i,
    };
    match f {
        True | False | Cmp(..) | In(_) => f.clone(),
        Not(_) => Not(next()),
        And(..) => And(next(), next()),
        Or(..) => Or(next(), next()),
        Implies(..) => Implies(next(), next()),
        Iff(..) => Iff(next(), next()),
        Next(_) => Next(next()),
        Prev(_) => Prev(next()),
        Always(i, _) => Always(interval(i), next()),
        Eventually(i, _) => Eventually(interval(i), next()),
        Until(i, ..) => Until(interval(i), next(), next()),
        Unless(i, ..) => Unless(interval(i), next(), next()),
        Historically(i, _) => Historically(*i, next()),
        Once(i, _) => Once(*i, next()),
        Since(i, ..) => Since(*i, next(), next()),
    }
}
