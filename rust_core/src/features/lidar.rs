//! A lidar of a spec's regions in Safety-Gymnasium's convention.
//!
//! Safety-Gymnasium (`safety_gymnasium/bases/base_task.py`, `LidarConf`:
//! `num_bins=16, max_dist=3, exp_gain=1.0`) casts ray `i` at angle
//! `2*pi*i/num_bins` counter-clockwise from the agent's heading (its
//! "natural" lidar) and reads the closeness of what the ray meets:
//! `max(0, max_dist - d) / max_dist`, or `exp(-exp_gain * d)` without a
//! `max_dist`; 0 where it meets nothing. Here a ray meets a region where it
//! first crosses the region's boundary: from outside, where it would enter;
//! from inside (a geofence, a start zone), where it would leave. A channel
//! keeps the closest reading of its regions per ray.
//!
//! Which regions are forbidden and which are goals the spec says by each
//! region's polarity: `in(R)` under an even number of negations (counting
//! the left of `->` and both sides of `<->` as both) raises the robustness
//! when inside, so R is a goal (or an allowed area); under an odd number it
//! is forbidden; `dist(R)` compared in a term counts the other way round.
//! A region with both polarities (e.g. no_return's R0) is in both channels.

use crate::error::{Error, Result};
use crate::geometry::Shape;
use crate::stl::{CmpOp, Expr, Formula, Spec};

/// The lidar's settings, with Safety-Gymnasium's defaults.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LidarConfig {
    /// Rays (angular bins) around the full circle.
    pub bins: usize,
    /// Beyond this distance a ray reads 0 (linear closeness); `None`: `exp(-exp_gain * d)`.
    pub max_dist: Option<f64>,
    pub exp_gain: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig { bins: 16, max_dist: Some(3.0), exp_gain: 1.0 }
    }
}

impl LidarConfig {
    pub fn validate(&self) -> Result<()> {
        if self.bins == 0 {
            return Err(Error::InvalidArgument("lidar_bins must be at least 1 (Safety-Gymnasium uses 16)".into()));
        }
        if let Some(d) = self.max_dist {
            if !(d.is_finite() && d > 0.0) {
                return Err(Error::InvalidArgument(format!(
                    "lidar_max_dist must be a positive distance, got {d}; None reads exp(-lidar_exp_gain * d) instead"
                )));
            }
        }
        if !(self.exp_gain.is_finite() && self.exp_gain > 0.0) {
            return Err(Error::InvalidArgument(format!("lidar_exp_gain must be positive, got {}", self.exp_gain)));
        }
        Ok(())
    }

    /// The reading of a boundary met at distance `d` along a ray.
    pub fn closeness(&self, d: f64) -> f64 {
        match self.max_dist {
            Some(m) => (m - d).max(0.0) / m,
            None => (-self.exp_gain * d).exp(),
        }
    }
}

/// How being inside a region moves the spec's robustness.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Polarity {
    /// Being inside lowers it somewhere in the spec.
    pub forbidden: bool,
    /// Being inside raises it somewhere in the spec.
    pub goal: bool,
}

/// Each region's polarity in `formula` (indices of the spec's region table).
pub fn polarities(formula: &Formula, n_regions: usize) -> Vec<Polarity> {
    let mut out = vec![Polarity::default(); n_regions];
    walk(formula, true, &mut out);
    out
}

fn mark(out: &mut [Polarity], region: usize, raises: bool) {
    if raises {
        out[region].goal = true;
    } else {
        out[region].forbidden = true;
    }
}

fn walk(f: &Formula, positive: bool, out: &mut [Polarity]) {
    use Formula::*;
    match f {
        True | False => {}
        In(r) => mark(out, *r, positive),
        Cmp(op, lhs, rhs) => {
            // robustness lhs - rhs for > / >=, rhs - lhs for < / <=
            let lhs_sign = matches!(op, CmpOp::Gt | CmpOp::Ge);
            terms(lhs, positive == lhs_sign, out);
            terms(rhs, positive != lhs_sign, out);
        }
        Not(p) => walk(p, !positive, out),
        Implies(p, q) => {
            walk(p, !positive, out);
            walk(q, positive, out);
        }
        Iff(p, q) => {
            for side in [p, q] {
                walk(side, true, out);
                walk(side, false, out);
            }
        }
        _ => {
            for child in f.children() {
                walk(child, positive, out);
            }
        }
    }
}

/// `dist(R)` in a term whose increase raises the robustness (`raises`)
/// makes R forbidden; nested in anything but a sum it counts both ways.
fn terms(e: &Expr, raises: bool, out: &mut [Polarity]) {
    match e {
        Expr::Dist(r) => mark(out, *r, !raises),
        Expr::Const(_) | Expr::Var(_) => {}
        Expr::Neg(inner) => terms(inner, !raises, out),
        Expr::Bin(crate::stl::BinOp::Add, a, b) => {
            terms(a, raises, out);
            terms(b, raises, out);
        }
        Expr::Bin(crate::stl::BinOp::Sub, a, b) => {
            terms(a, raises, out);
            terms(b, !raises, out);
        }
        Expr::Abs(inner) => {
            terms(inner, raises, out);
            terms(inner, !raises, out);
        }
        Expr::Bin(_, a, b) => {
            for side in [a, b] {
                terms(side, raises, out);
                terms(side, !raises, out);
            }
        }
        Expr::Call(_, args) => {
            for arg in args {
                terms(arg, raises, out);
                terms(arg, !raises, out);
            }
        }
    }
}

/// The regions of one spec with their channels, ready to scan.
#[derive(Debug, Clone)]
pub struct Lidar {
    config: LidarConfig,
    /// `(shape, channel mask [forbidden, goal])` of each region the spec uses.
    regions: Vec<(Shape, [bool; 2])>,
    /// The rays' unit directions in the agent's frame.
    rays: Vec<[f64; 2]>,
}

impl Lidar {
    pub fn new(spec: &Spec, config: LidarConfig) -> Lidar {
        let table = spec.regions();
        let regions = polarities(spec.formula(), table.len())
            .into_iter()
            .enumerate()
            .filter(|(_, p)| p.forbidden || p.goal)
            .map(|(i, p)| (table.region(i).shape().clone(), [p.forbidden, p.goal]))
            .collect();
        let rays = (0..config.bins)
            .map(|i| {
                let angle = std::f64::consts::TAU * i as f64 / config.bins as f64;
                [angle.cos(), angle.sin()]
            })
            .collect();
        Lidar { config, regions, rays }
    }

    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// The readings from `position` facing `heading` into `out` `(2, bins)`.
    pub fn scan(&self, position: [f64; 2], heading: f64, out: &mut [f64]) {
        let bins = self.config.bins;
        out[..2 * bins].fill(0.0);
        let (sin, cos) = heading.sin_cos();
        for (i, ray) in self.rays.iter().enumerate() {
            let dir = [cos * ray[0] - sin * ray[1], sin * ray[0] + cos * ray[1]];
            for (shape, channels) in &self.regions {
                let Some(d) = shape.first_crossing(position, dir) else { continue };
                let reading = self.config.closeness(d);
                for (c, _) in channels.iter().enumerate().filter(|(_, on)| **on) {
                    let slot = &mut out[c * bins + i];
                    *slot = slot.max(reading);
                }
            }
        }
    }
}
