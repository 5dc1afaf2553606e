//! Shared test support: proptest strategies for formulas and traces, and a
//! naive evaluator written straight from the semantics table (docs/design/semantics.md),
//! independent of the library's kernels.
#![allow(dead_code)]

use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::stl::{BinOp, CmpOp, Expr, Formula, Func, Interval};

pub const VARS: [&str; 3] = ["x", "y", "z"];

pub fn variables() -> Vec<String> {
    VARS.iter().map(|s| s.to_string()).collect()
}

fn expr() -> impl Strategy<Value = Expr> {
    let leaf = prop_oneof![
        (0usize..3).prop_map(Expr::Var),
        (-40i32..40).prop_map(|c| Expr::Const(c as f64 / 8.0)),
    ];
    leaf.prop_recursive(2, 6, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| Expr::Bin(BinOp::Add, Box::new(a), Box::new(b))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| Expr::Bin(BinOp::Sub, Box::new(a), Box::new(b))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| Expr::Bin(BinOp::Mul, Box::new(a), Box::new(b))),
            inner.clone().prop_map(|a| Expr::Abs(Box::new(a))),
            // the functions defined on every finite number (the others have their own tests)
            (prop_oneof![Just(Func::Sin), Just(Func::Cos)], inner.clone()).prop_map(|(f, a)| Expr::Call(f, vec![a])),
            (prop_oneof![Just(Func::Min), Just(Func::Max)], inner.clone(), inner.clone())
                .prop_map(|(f, a, b)| Expr::Call(f, vec![a, b])),
            inner.clone().prop_map(|a| Expr::Call(Func::Sqrt, vec![Expr::Abs(Box::new(a))])),
            inner.prop_map(|a| match a {
                // The parser folds the sign into literals.
                Expr::Const(c) => Expr::Const(-c),
                other => Expr::Neg(Box::new(other)),
            }),
        ]
    })
}

pub fn interval() -> impl Strategy<Value = Interval> {
    prop_oneof![
        Just(Interval::UNBOUNDED),
        (0u64..4).prop_map(|lo| Interval { lo, hi: None }),
        (0u64..4, 0u64..6).prop_map(|(lo, w)| Interval { lo, hi: Some(lo + w) }),
    ]
}

fn atom() -> impl Strategy<Value = Formula> {
    prop_oneof![
        8 => (prop_oneof![Just(CmpOp::Lt), Just(CmpOp::Le), Just(CmpOp::Gt), Just(CmpOp::Ge)], expr(), expr())
            .prop_map(|(op, a, b)| Formula::Cmp(op, a, b)),
        1 => Just(Formula::True),
        1 => Just(Formula::False),
    ]
}

/// Formulas over x, y, z with every operator, nesting up to `depth`.
pub fn formula(depth: u32) -> impl Strategy<Value = Formula> {
    atom().prop_recursive(depth, 24, 2, |inner| {
        let a = || inner.clone().prop_map(Arc::new);
        prop_oneof![
            a().prop_map(Formula::Not),
            (a(), a()).prop_map(|(p, q)| Formula::And(p, q)),
            (a(), a()).prop_map(|(p, q)| Formula::Or(p, q)),
            (a(), a()).prop_map(|(p, q)| Formula::Implies(p, q)),
            (a(), a()).prop_map(|(p, q)| Formula::Iff(p, q)),
            a().prop_map(Formula::Next),
            a().prop_map(Formula::Prev),
            (interval(), a()).prop_map(|(i, p)| Formula::Always(i, p)),
            (interval(), a()).prop_map(|(i, p)| Formula::Eventually(i, p)),
            (interval(), a()).prop_map(|(i, p)| Formula::Historically(i, p)),
            (interval(), a()).prop_map(|(i, p)| Formula::Once(i, p)),
            (interval(), a(), a()).prop_map(|(i, p, q)| Formula::Until(i, p, q)),
            (interval(), a(), a()).prop_map(|(i, p, q)| Formula::Unless(i, p, q)),
            (interval(), a(), a()).prop_map(|(i, p, q)| Formula::Since(i, p, q)),
        ]
    })
}

/// Traces of 1..=max_len samples of (x, y, z) on a coarse grid, so ties
/// (and signed zeros) are frequent.
pub fn trace(max_len: usize) -> impl Strategy<Value = Vec<f64>> {
    (1..=max_len).prop_flat_map(|n| proptest::collection::vec((-16i32..16).prop_map(|v| v as f64 / 4.0), n * 3))
}

fn eval_expr(e: &Expr, s: &[f64]) -> f64 {
    match e {
        Expr::Const(c) => *c,
        Expr::Var(i) => s[*i],
        Expr::Neg(a) => -eval_expr(a, s),
        Expr::Abs(a) => eval_expr(a, s).abs(),
        Expr::Bin(op, a, b) => {
            let (a, b) = (eval_expr(a, s), eval_expr(b, s));
            match op {
                BinOp::Add => a + b,
                BinOp::Sub => a - b,
                BinOp::Mul => a * b,
                BinOp::Div => a / b,
            }
        }
        Expr::Call(f, args) => {
            let v: Vec<f64> = args.iter().map(|a| eval_expr(a, s)).collect();
            match f {
                Func::Sin => v[0].sin(),
                Func::Cos => v[0].cos(),
                Func::Tan => v[0].tan(),
                Func::Sqrt => v[0].sqrt(),
                Func::Exp => v[0].exp(),
                Func::Log => v[0].ln(),
                Func::Min => v[0].min(v[1]),
                Func::Max => v[0].max(v[1]),
                Func::Pow => v[0].powf(v[1]),
            }
        }
        Expr::Dist(_) => panic!("the naive evaluator has no regions"),
    }
}

fn min_over(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(f64::INFINITY, f64::min)
}

fn max_over(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(f64::NEG_INFINITY, f64::max)
}

/// Future window `[t+a, min(t+b, n-1)]` (possibly empty).
fn future(i: &Interval, t: usize, n: usize) -> std::ops::Range<usize> {
    let start = t as u64 + i.lo;
    let end = i.hi.map_or(n as u64, |b| (t as u64 + b + 1).min(n as u64));
    (start.min(n as u64) as usize)..(end.max(start.min(n as u64)) as usize)
}

/// Past window `[max(t-b, 0), t-a]` (possibly empty).
fn past(i: &Interval, t: usize) -> std::ops::Range<usize> {
    if (t as u64) < i.lo {
        return 0..0;
    }
    let end = t - i.lo as usize + 1;
    let start = i.hi.map_or(0, |b| (t as u64).saturating_sub(b) as usize);
    start..end
}

/// `rho(f, w, t)` straight from the definitions; `w` is row-major (n, 3).
pub fn naive(f: &Formula, w: &[f64], t: usize) -> f64 {
    let n = w.len() / 3;
    let r = |g: &Formula, t: usize| naive(g, w, t);
    use Formula::*;
    match f {
        True => f64::INFINITY,
        False => f64::NEG_INFINITY,
        Cmp(op, a, b) => {
            let s = &w[t * 3..t * 3 + 3];
            let (a, b) = (eval_expr(a, s), eval_expr(b, s));
            match op {
                CmpOp::Gt | CmpOp::Ge => a - b,
                CmpOp::Lt | CmpOp::Le => b - a,
            }
        }
        In(_) => panic!("the naive evaluator has no regions"),
        Not(p) => -r(p, t),
        And(p, q) => r(p, t).min(r(q, t)),
        Or(p, q) => r(p, t).max(r(q, t)),
        Implies(p, q) => (-r(p, t)).max(r(q, t)),
        Iff(p, q) => (-r(p, t)).max(r(q, t)).min((-r(q, t)).max(r(p, t))),
        Next(p) => if t + 1 < n { r(p, t + 1) } else { f64::INFINITY },
        Prev(p) => if t >= 1 { r(p, t - 1) } else { f64::INFINITY },
        Always(i, p) => min_over(future(i, t, n).map(|u| r(p, u))),
        Eventually(i, p) => max_over(future(i, t, n).map(|u| r(p, u))),
        Historically(i, p) => min_over(past(i, t).map(|u| r(p, u))),
        Once(i, p) => max_over(past(i, t).map(|u| r(p, u))),
        Until(i, p, q) => max_over(future(i, t, n).map(|u| r(q, u).min(min_over((t..u).map(|v| r(p, v)))))),
        Unless(i, p, q) => {
            let g = min_over(future(&Interval { lo: 0, hi: i.hi }, t, n).map(|u| r(p, u)));
            let until = max_over(future(i, t, n).map(|u| r(q, u).min(min_over((t..u).map(|v| r(p, v))))));
            g.max(until)
        }
        Since(i, p, q) => max_over(past(i, t).map(|u| r(q, u).min(min_over((u + 1..=t).map(|v| r(p, v)))))),
    }
}

/// `rho(f, w, t)` for every t, from the same definitions as [`naive`] but
/// bottom-up over whole signals (with a running minimum for `U`, `W`, `S`),
/// so traces of thousands of samples stay affordable: O(n^2) per operator.
pub fn naive_trace(f: &Formula, w: &[f64]) -> Vec<f64> {
    let n = w.len() / 3;
    use Formula::*;
    let kid = |g: &Formula| naive_trace(g, w);
    let until = |i: &Interval, p: &[f64], q: &[f64], t: usize| {
        let mut best = f64::NEG_INFINITY;
        let mut p_min = f64::INFINITY; // min p[t..u)
        let window = future(i, t, n);
        for u in t..window.end {
            if u >= window.start {
                best = best.max(q[u].min(p_min));
            }
            p_min = p_min.min(p[u]);
        }
        best
    };
    match f {
        True | False | Cmp(..) => (0..n).map(|t| naive(f, w, t)).collect(),
        In(_) => panic!("the naive evaluator has no regions"),
        Not(p) => kid(p).iter().map(|v| -v).collect(),
        And(p, q) | Or(p, q) | Implies(p, q) | Iff(p, q) => {
            let (a, b) = (kid(p), kid(q));
            (0..n)
                .map(|t| match f {
                    And(..) => a[t].min(b[t]),
                    Or(..) => a[t].max(b[t]),
                    Implies(..) => (-a[t]).max(b[t]),
                    _ => (-a[t]).max(b[t]).min((-b[t]).max(a[t])),
                })
                .collect()
        }
        Next(p) => {
            let a = kid(p);
            (0..n).map(|t| if t + 1 < n { a[t + 1] } else { f64::INFINITY }).collect()
        }
        Prev(p) => {
            let a = kid(p);
            (0..n).map(|t| if t >= 1 { a[t - 1] } else { f64::INFINITY }).collect()
        }
        Always(i, p) | Eventually(i, p) | Historically(i, p) | Once(i, p) => {
            let a = kid(p);
            (0..n)
                .map(|t| match f {
                    Always(..) => min_over(future(i, t, n).map(|u| a[u])),
                    Eventually(..) => max_over(future(i, t, n).map(|u| a[u])),
                    Historically(..) => min_over(past(i, t).map(|u| a[u])),
                    _ => max_over(past(i, t).map(|u| a[u])),
                })
                .collect()
        }
        Until(i, p, q) => {
            let (a, b) = (kid(p), kid(q));
            (0..n).map(|t| until(i, &a, &b, t)).collect()
        }
        Unless(i, p, q) => {
            let (a, b) = (kid(p), kid(q));
            let always = Interval { lo: 0, hi: i.hi };
            (0..n).map(|t| min_over(future(&always, t, n).map(|u| a[u])).max(until(i, &a, &b, t))).collect()
        }
        Since(i, p, q) => {
            let (a, b) = (kid(p), kid(q));
            (0..n)
                .map(|t| {
                    let window = past(i, t);
                    let mut best = f64::NEG_INFINITY;
                    let mut p_min = f64::INFINITY; // min p(u, t]
                    for u in (window.start..=t).rev() {
                        if u < window.end {
                            best = best.max(b[u].min(p_min));
                        }
                        p_min = p_min.min(a[u]);
                    }
                    best
                })
                .collect()
        }
    }
}

/// `softmax(z)` written out (the decoders' reference distributions are built from it).
pub fn p_of(z: &[f64]) -> Vec<f64> {
    let m = z.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = z.iter().map(|v| (v - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// Element-wise within `tol`.
pub fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

/// The keep / novelty redistribution from its definition: kept safe actions
/// (`r >= margin`) keep `p`; the rest of the mass goes to the safe moves in
/// proportion to `p * exp(-kappa N)`; 0 elsewhere.
pub fn keep_by_hand(z: &[f64], r: &[f64], margin: f64, keep: &[usize], kappa: f64, visits: &[f64]) -> Vec<f64> {
    let p = p_of(z);
    let safe: Vec<bool> = r.iter().map(|&ri| ri >= margin).collect();
    let kept_mass: f64 = (0..z.len()).filter(|&i| safe[i] && keep.contains(&i)).map(|i| p[i]).sum();
    let moves: Vec<usize> = (0..z.len()).filter(|&i| safe[i] && !keep.contains(&i)).collect();
    let w = |i: usize| p[i] * (-kappa * visits[i]).exp();
    let total: f64 = moves.iter().map(|&i| w(i)).sum();
    (0..z.len())
        .map(|i| {
            if !safe[i] {
                0.0
            } else if keep.contains(&i) {
                p[i]
            } else {
                (1.0 - kept_mass) * w(i) / total
            }
        })
        .collect()
}

/// SafeNav's action table (the test scene's; the core has no default table):
/// 0 move_ahead 0.25 m, 1 move_back, 2 rotate_left 30 deg, 3 rotate_right, 4 end.
pub fn safenav_table() -> Vec<safedec_core::model::Primitive> {
    use safedec_core::model::Primitive;
    let turn = 30f64.to_radians();
    vec![
        Primitive::new("move_ahead", 0.25, 0.0, 0.0),
        Primitive::new("move_back", -0.25, 0.0, 0.0),
        Primitive::new("rotate_left", 0.0, 0.0, turn),
        Primitive::new("rotate_right", 0.0, 0.0, -turn),
        Primitive::new("end", 0.0, 0.0, 0.0),
    ]
}

/// [`safenav_table`] followed by 5 strafe_left and 6 strafe_right (0.25 m lateral).
pub fn strafe_table() -> Vec<safedec_core::model::Primitive> {
    use safedec_core::model::Primitive;
    let mut t = safenav_table();
    t.push(Primitive::new("strafe_left", 0.0, 0.25, 0.0));
    t.push(Primitive::new("strafe_right", 0.0, -0.25, 0.0));
    t
}

/// The unicycle over [`safenav_table`], state `(x, y, theta)`.
pub fn reference() -> safedec_core::model::Unicycle {
    safedec_core::model::Unicycle::new(safenav_table()).unwrap()
}

/// The pose's variables (x, y, theta).
pub fn pose_variables() -> Vec<String> {
    safedec_core::stl::DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect()
}

/// Four regions of every shape, two of them nested (R0 inside R3).
pub fn four_regions() -> safedec_core::geometry::Regions {
    use safedec_core::geometry::{Regions, Shape};
    let mut r = Regions::new();
    r.insert("R0", Shape::Box { min: [-1.0, -1.0], max: [1.0, 1.0] }).unwrap();
    r.insert("R1", Shape::Circle { center: [2.0, 2.0], radius: 0.75 }).unwrap();
    r.insert("R2", Shape::Polygon { vertices: vec![[-2.5, 1.0], [-1.5, 1.0], [-2.0, 2.5]] }).unwrap();
    r.insert("R3", Shape::Box { min: [-3.0, -3.0], max: [3.0, 3.0] }).unwrap();
    r
}
