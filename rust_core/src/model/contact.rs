//! Motion among static obstacles: a planar base with a round footprint of
//! radius `r` that stops where it meets an obstacle and slides along it.
//!
//! A unicycle with a footprint ([`Unicycle::with_footprint`](super::Unicycle::with_footprint))
//! moves each primitive's translation `d` through [`Obstacles::sweep`]: the
//! footprint's centre is driven with the constant velocity `d` for unit time
//! and may not enter any obstacle grown by `r` (Moreau's sweeping process).
//! Free, it moves along `d`. In contact with a surface of outward normal `n`
//! it moves along the surface with `d`'s tangential part less Coulomb
//! friction, `|d_t| - mu |d . n|` (none if that is not positive: the base is
//! held), until the surface ends, another obstacle is met, or `d` no longer
//! presses in (then it leaves along `d`). On a round surface (a circle, or
//! the rounded corner that growing a polygon gives each vertex) the normal
//! turns as the base moves, so the push `d . n` fades and the base comes
//! round the corner, as a driven base does; the path along the arc is in
//! closed form. Where two obstacles hold the base at once (a concave corner)
//! it stops. A base with a bumper does this; `mu` is the effective friction
//! of the contact (SafeNav's is measured: docs/design/safenav.md, "The
//! bumper"). A motion that meets nothing is the unicycle's to the last bit.
//!
//! The first contact is exact, not marched: for a circle, the root of
//! `|p + t d - c| = R + r`; for a polygon (a box is one), the first of the
//! edges moved out by `r` along their normals and the circles of radius `r`
//! about the vertices that the centre's path meets; on an arc, the first of
//! its crossings with the other obstacles' grown edges and circles. A
//! footprint that already overlaps an obstacle (a base pressed a millimetre
//! into a wall) may not go deeper: for this sweep, that obstacle is grown by
//! the distance the centre has from it at the start. An obstacle whose shape
//! holds the centre itself is ignored (nothing about the way out can be said
//! from inside it).
//!
//! ```
//! use safedec_core::geometry::Shape;
//! use safedec_core::model::Obstacles;
//! // a wall x >= 1: a base of radius 0.2 at x = 0.5 heading for it stops at x = 0.8
//! let wall = Shape::Box { min: [1.0, -5.0], max: [2.0, 5.0] };
//! let obstacles = Obstacles::new(vec![wall], 0.2).unwrap();
//! let end = obstacles.sweep([0.5, 0.0], [0.5, 0.5]);
//! // at the wall after 0.6 of the move (y = 0.3), then sliding for the other 0.4 at the frictionless 0.5
//! assert!((end[0] - 0.8).abs() < 1e-12 && (end[1] - 0.5).abs() < 1e-12);
//! // with friction 0.5 the slide loses half the push into the wall (0.5): 0.25 per unit time
//! let rough = obstacles.clone().with_friction(0.5).unwrap();
//! let end = rough.sweep([0.5, 0.0], [0.5, 0.5]);
//! assert!((end[0] - 0.8).abs() < 1e-12 && (end[1] - (0.3 + 0.4 * 0.25)).abs() < 1e-12);
//! ```

use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result};
use crate::geometry::{Region, Shape};

/// Contact events (touching, leaving, a corner, another obstacle) one sweep
/// follows at most; a base still moving after them stops where it is (a
/// guard: a sweep of a primitive's length meets a handful).
pub const MAX_EVENTS: usize = 24;

/// Below this (relative to the displacement) the rest of a sweep is dropped.
const NEGLIGIBLE: f64 = 1e-12;

/// A start this close to a grown edge (relative to the radius) is touching it:
/// the distances of one point computed two ways differ by rounding.
const CONTACT_SLACK: f64 = 1e-9;

/// Arc offsets (radians) below this are the arc's own start, not a new crossing.
const ARC_SLACK: f64 = 1e-12;

#[derive(Debug, Clone)]
enum Body {
    Circle { center: [f64; 2], radius: f64 },
    /// Counter-clockwise vertices, each edge's outward unit normal and length.
    Polygon { vertices: Vec<[f64; 2]>, normals: Vec<[f64; 2]>, lengths: Vec<f64> },
}

/// The part of a grown obstacle's boundary the centre touches.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Feature {
    /// Edge `i` of a polygon, moved out along its normal.
    Edge(usize),
    /// The circle obstacle, grown.
    Round,
    /// The circle about vertex `i` of a polygon (between the normals of edges `i - 1` and `i`).
    Corner(usize),
}

/// A touch: when (a fraction of the leg), the outward normal there, what was touched.
#[derive(Debug, Clone, Copy)]
struct Touch {
    t: f64,
    normal: [f64; 2],
    obstacle: usize,
    feature: Feature,
}

#[derive(Debug, Clone)]
struct Obstacle {
    region: Region,
    body: Body,
    /// Bounding box `[x0, y0, x1, y1]`: sweeps that pass farther than the
    /// footprint from it skip the obstacle.
    bounds: [f64; 4],
}

/// The static obstacles of a scene, the footprint radius of the base that
/// moves among them and the friction of their contact (see the module docs).
#[derive(Debug, Clone)]
pub struct Obstacles {
    obstacles: Vec<Obstacle>,
    radius: f64,
    friction: f64,
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// `v` scaled to length 1 (`v` not zero).
fn unit(v: [f64; 2]) -> [f64; 2] {
    let n = v[0].hypot(v[1]);
    [v[0] / n, v[1] / n]
}

fn add_scaled(p: [f64; 2], s: f64, d: [f64; 2]) -> [f64; 2] {
    [p[0] + s * d[0], p[1] + s * d[1]]
}

/// The inverse Gudermannian, `asinh(tan x)`, for `x` in `[0, pi/2)`.
fn gd_inv(x: f64) -> f64 {
    x.tan().asinh()
}

/// First `t` in `[0, 1]` at which `p + t d` is at distance `rho` from `c`,
/// coming closer (`None` if it never is). A start at or inside that distance
/// counts as contact at `t = 0` when the motion goes further in.
fn circle_hit(p: [f64; 2], d: [f64; 2], c: [f64; 2], rho: f64) -> Option<(f64, [f64; 2])> {
    let f = sub(p, c);
    let (a, b, k) = (dot(d, d), dot(d, f), dot(f, f) - rho * rho);
    if b >= 0.0 || a == 0.0 {
        return None; // not approaching
    }
    let t = if k <= 0.0 {
        0.0
    } else {
        let disc = b * b - a * k;
        if disc < 0.0 {
            return None;
        }
        // the smaller root, written without cancellation (b < 0)
        k / (-b + disc.sqrt())
    };
    if t > 1.0 {
        return None;
    }
    let q = [p[0] + t * d[0] - c[0], p[1] + t * d[1] - c[1]];
    let n = q[0].hypot(q[1]);
    Some((t, if n > 0.0 { [q[0] / n, q[1] / n] } else { [-d[0], -d[1]] }))
}

/// The angles (in `(-pi, pi]`, about `c`) of the points where the circle
/// `(c, big)` crosses the circle `(q, small)`.
fn circle_crossings(c: [f64; 2], big: f64, q: [f64; 2], small: f64) -> [Option<f64>; 2] {
    let w = sub(q, c);
    let dist = w[0].hypot(w[1]);
    if dist == 0.0 || dist > big + small || dist < (big - small).abs() {
        return [None; 2];
    }
    // law of cosines for the angle at c between w and a crossing
    let cos = ((big * big + dist * dist - small * small) / (2.0 * big * dist)).clamp(-1.0, 1.0);
    let (base, half) = (w[1].atan2(w[0]), cos.acos());
    [Some(base - half), Some(base + half)]
}

/// The angles about `c` of the points where the circle `(c, rho)` crosses
/// the segment from `a` along the unit `e` for `len`.
fn segment_crossings(c: [f64; 2], rho: f64, a: [f64; 2], e: [f64; 2], len: f64) -> [Option<f64>; 2] {
    let w = sub(a, c);
    let (b, k) = (dot(w, e), dot(w, w) - rho * rho);
    let disc = b * b - k;
    if disc < 0.0 {
        return [None; 2];
    }
    let root = disc.sqrt();
    [-b - root, -b + root].map(|s| {
        (0.0..=len).contains(&s).then(|| {
            let q = add_scaled(w, s, e);
            q[1].atan2(q[0])
        })
    })
}

impl Obstacle {
    fn new(shape: Shape, index: usize) -> Result<Obstacle> {
        let region = Region::new(&format!("obstacle {index}"), shape)?;
        let (body, bounds) = match region.shape().clone() {
            Shape::Circle { center, radius } => (
                Body::Circle { center, radius },
                [center[0] - radius, center[1] - radius, center[0] + radius, center[1] + radius],
            ),
            Shape::Box { min, max } => {
                let vertices = vec![min, [max[0], min[1]], max, [min[0], max[1]]];
                (Self::polygon(vertices), [min[0], min[1], max[0], max[1]])
            }
            Shape::Polygon { vertices } => {
                let fold = |f: fn(f64, f64) -> f64, k: usize, init: f64| vertices.iter().fold(init, |m, v| f(m, v[k]));
                let bounds = [fold(f64::min, 0, f64::INFINITY), fold(f64::min, 1, f64::INFINITY),
                              fold(f64::max, 0, f64::NEG_INFINITY), fold(f64::max, 1, f64::NEG_INFINITY)];
                (Self::polygon(vertices), bounds)
            }
        };
        Ok(Obstacle { region, body, bounds })
    }

    fn polygon(vertices: Vec<[f64; 2]>) -> Body {
        let m = vertices.len();
        let (mut normals, mut lengths) = (Vec::with_capacity(m), Vec::with_capacity(m));
        for i in 0..m {
            let e = sub(vertices[(i + 1) % m], vertices[i]);
            let len = e[0].hypot(e[1]);
            lengths.push(len);
            // counter-clockwise: the outside is to the right of each edge
            normals.push(if len > 0.0 { [e[1] / len, -e[0] / len] } else { [0.0, 0.0] });
        }
        Body::Polygon { vertices, normals, lengths }
    }

    /// Whether the box `[x0, y0, x1, y1]` comes within `rho` of the bounding box.
    fn near_box(&self, [x0, y0, x1, y1]: [f64; 4], rho: f64) -> bool {
        let [bx0, by0, bx1, by1] = self.bounds;
        x0 <= bx1 + rho && x1 >= bx0 - rho && y0 <= by1 + rho && y1 >= by0 - rho
    }

    /// Whether the path `p .. p + d` passes within `rho` of the bounding box.
    fn near(&self, p: [f64; 2], d: [f64; 2], rho: f64) -> bool {
        let q = add_scaled(p, 1.0, d);
        self.near_box([p[0].min(q[0]), p[1].min(q[1]), p[0].max(q[0]), p[1].max(q[1])], rho)
    }

    /// The centre of a round feature and its radius with the obstacle grown by `rho` (None for an edge).
    fn round(&self, feature: Feature, rho: f64) -> Option<([f64; 2], f64)> {
        match (&self.body, feature) {
            (Body::Circle { center, radius }, _) => Some((*center, radius + rho)),
            (Body::Polygon { vertices, .. }, Feature::Corner(i)) => Some((vertices[i], rho)),
            _ => None,
        }
    }

    /// The first contact of a centre moving `p + t d` with this obstacle
    /// grown by `rho`: `(t, outward unit normal at the contact, feature)`.
    fn first_hit(&self, p: [f64; 2], d: [f64; 2], rho: f64) -> Option<(f64, [f64; 2], Feature)> {
        match &self.body {
            Body::Circle { center, radius } => circle_hit(p, d, *center, radius + rho).map(|(t, n)| (t, n, Feature::Round)),
            Body::Polygon { vertices, normals, lengths } => {
                let mut best: Option<(f64, [f64; 2], Feature)> = None;
                let mut keep = |hit: Option<(f64, [f64; 2])>, feature: Feature| {
                    if let Some((t, n)) = hit {
                        if best.is_none_or(|b| t < b.0) {
                            best = Some((t, n, feature));
                        }
                    }
                };
                for (i, (&n, &len)) in normals.iter().zip(lengths).enumerate() {
                    let a = vertices[i];
                    let dn = dot(d, n);
                    // signed distance from the edge's line, outside positive; a start already past the
                    // grown edge's line (more than rounding) meets the obstacle through another feature
                    let s = dot(sub(p, a), n);
                    if dn < 0.0 && len > 0.0 && s >= rho - CONTACT_SLACK * rho {
                        let t = ((rho - s) / dn).max(0.0);
                        if t <= 1.0 {
                            let q = [p[0] + t * d[0], p[1] + t * d[1]];
                            let along = dot(sub(q, a), [-n[1], n[0]]);
                            if (0.0..=len).contains(&along) {
                                keep(Some((t, n)), Feature::Edge(i));
                            }
                        }
                    }
                    keep(circle_hit(p, d, a, rho), Feature::Corner(i));
                }
                best
            }
        }
    }

    /// Where the circle `(c, big)`, walked from angle `from` in the sense
    /// `sense` (+1 counter-clockwise) for at most `span` radians, first
    /// crosses this obstacle grown by `rho`: `(offset, normal, feature)`.
    fn first_arc_hit(&self, c: [f64; 2], big: f64, from: f64, sense: f64, span: f64,
                     rho: f64) -> Option<(f64, [f64; 2], Feature)> {
        let mut best: Option<(f64, [f64; 2], Feature)> = None;
        // `round`: the centre of the feature crossed (its normal is radial), or None for an edge of normal `n`
        let mut consider = |angles: [Option<f64>; 2], feature: Feature, round: Option<[f64; 2]>, n: [f64; 2]| {
            for angle in angles.into_iter().flatten() {
                let offset = (sense * (angle - from)).rem_euclid(TAU);
                if offset > ARC_SLACK && offset <= span && best.is_none_or(|b| offset < b.0) {
                    let q = add_scaled(c, big, [angle.cos(), angle.sin()]);
                    best = Some((offset, round.map_or(n, |centre| unit(sub(q, centre))), feature));
                }
            }
        };
        match &self.body {
            Body::Circle { center, radius } => {
                consider(circle_crossings(c, big, *center, radius + rho), Feature::Round, Some(*center), [0.0; 2]);
            }
            Body::Polygon { vertices, normals, lengths } => {
                for (i, (&n, &len)) in normals.iter().zip(lengths).enumerate() {
                    let edge = segment_crossings(c, big, add_scaled(vertices[i], rho, n), [-n[1], n[0]], len);
                    consider(edge, Feature::Edge(i), None, n);
                    consider(circle_crossings(c, big, vertices[i], rho), Feature::Corner(i), Some(vertices[i]), n);
                }
            }
        }
        best
    }
}

/// The velocity of a centre driven with `d` against a surface of outward
/// normal `n` under friction `mu`: `d` itself if it does not press in,
/// else its tangential part less the friction (zero when held).
fn slide_velocity(d: [f64; 2], n: [f64; 2], mu: f64) -> [f64; 2] {
    let dn = dot(d, n);
    if dn >= 0.0 {
        return d;
    }
    let e = [-n[1], n[0]];
    let dt = dot(d, e);
    let speed = dt.abs() + mu * dn;
    if speed <= 0.0 {
        [0.0, 0.0]
    } else {
        let s = speed.copysign(dt);
        [s * e[0], s * e[1]]
    }
}

/// Where the sweep is: free, or touching a feature of an obstacle.
#[derive(Debug, Clone, Copy)]
enum Leg {
    /// Moving along `d`, skipping the obstacle just left (a convex obstacle is not met again by a
    /// centre that leaves its surface along a direction that does not press in).
    Free { skip: Option<usize> },
    On { obstacle: usize, feature: Feature },
}

impl Obstacles {
    /// Obstacles of any shapes the core's regions take (boxes, circles,
    /// convex polygons) for a footprint of `radius` (finite, > 0), with a
    /// frictionless contact.
    pub fn new(shapes: Vec<Shape>, radius: f64) -> Result<Obstacles> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "the footprint radius must be a finite number > 0 (the base's radius in the state's unit), got {radius}"
            )));
        }
        let obstacles = shapes.into_iter().enumerate().map(|(i, s)| Obstacle::new(s, i)).collect::<Result<_>>()?;
        Ok(Obstacles { obstacles, radius, friction: 0.0 })
    }

    /// The same obstacles with Coulomb friction `mu` (finite, >= 0) at the
    /// contact: a slide loses `mu` times the motion pressed into the obstacle.
    pub fn with_friction(mut self, mu: f64) -> Result<Obstacles> {
        if !(mu.is_finite() && mu >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "the contact friction must be a finite number >= 0 (0: a frictionless slide), got {mu}"
            )));
        }
        self.friction = mu;
        Ok(self)
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    pub fn friction(&self) -> f64 {
        self.friction
    }

    pub fn len(&self) -> usize {
        self.obstacles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.obstacles.is_empty()
    }

    /// The obstacles' shapes, as given (polygons counter-clockwise).
    pub fn shapes(&self) -> impl Iterator<Item = &Shape> {
        self.obstacles.iter().map(|o| o.region.shape())
    }

    /// Where the footprint's centre ends from `from` under the displacement
    /// `delta`: stopped at the first contact and slid along the obstacles met
    /// (module docs). Without contact, exactly `from + delta`.
    pub fn sweep(&self, from: [f64; 2], delta: [f64; 2]) -> [f64; 2] {
        self.contact(from, delta).unwrap_or([from[0] + delta[0], from[1] + delta[1]])
    }

    /// The fraction of the straight displacement `delta` from `from` at which
    /// the footprint first touches an obstacle, if it does (the first leg of
    /// a [`sweep`](Self::sweep)).
    pub fn first_contact(&self, from: [f64; 2], delta: [f64; 2]) -> Option<f64> {
        self.first_hit(from, from, delta, None).map(|h| h.t)
    }

    /// Obstacle `k`'s growth for a sweep from `start`: the footprint's radius, or the centre's
    /// distance from it where the footprint already overlaps it (None: the centre is inside it).
    fn growth(&self, k: usize, start: [f64; 2]) -> Option<f64> {
        let clearance = self.obstacles[k].region.distance(start[0], start[1]);
        (clearance > 0.0).then(|| self.radius.min(clearance))
    }

    /// The first contact on the path `p + t d` (of a sweep from `start`), `skip` left out.
    fn first_hit(&self, start: [f64; 2], p: [f64; 2], d: [f64; 2], skip: Option<usize>) -> Option<Touch> {
        let mut hit: Option<Touch> = None;
        for (k, o) in self.obstacles.iter().enumerate() {
            if Some(k) == skip || !o.near(p, d, self.radius) {
                continue;
            }
            let Some(rho) = self.growth(k, start) else { continue };
            if let Some((t, normal, feature)) = o.first_hit(p, d, rho) {
                if hit.is_none_or(|h| t < h.t) {
                    hit = Some(Touch { t, normal, obstacle: k, feature });
                }
            }
        }
        hit
    }

    /// The first obstacle but `skip` that the arc of [`Obstacle::first_arc_hit`] crosses: its offset is `t`.
    fn first_arc_hit(&self, start: [f64; 2], c: [f64; 2], big: f64, from: f64, sense: f64, span: f64,
                     skip: usize) -> Option<Touch> {
        let reach = [c[0] - big, c[1] - big, c[0] + big, c[1] + big];
        let mut hit: Option<Touch> = None;
        for (k, o) in self.obstacles.iter().enumerate() {
            if k == skip || !o.near_box(reach, self.radius) {
                continue;
            }
            let Some(rho) = self.growth(k, start) else { continue };
            if let Some((t, normal, feature)) = o.first_arc_hit(c, big, from, sense, span, rho) {
                if hit.is_none_or(|h| t < h.t) {
                    hit = Some(Touch { t, normal, obstacle: k, feature });
                }
            }
        }
        hit
    }

    /// After touching `touch` while held by a surface of normal `held`: the leg that follows
    /// (sliding on the new obstacle), or None where the two hold the base (a concave corner).
    fn second_contact(&self, d: [f64; 2], held: [f64; 2], touch: &Touch) -> Option<Leg> {
        let v = slide_velocity(d, touch.normal, self.friction);
        let scale = d[0].abs().max(d[1].abs());
        (v != [0.0, 0.0] && dot(v, held) >= -NEGLIGIBLE * scale)
            .then_some(Leg::On { obstacle: touch.obstacle, feature: touch.feature })
    }

    /// [`sweep`](Self::sweep)'s end if the footprint meets an obstacle on the
    /// way, `None` if it moves freely.
    pub fn contact(&self, from: [f64; 2], d: [f64; 2]) -> Option<[f64; 2]> {
        let scale = d[0].abs().max(d[1].abs());
        if scale == 0.0 || self.obstacles.is_empty() {
            return None;
        }
        let mu = self.friction;
        let (mut p, mut left) = (from, 1.0f64);
        let mut leg = Leg::Free { skip: None };
        let mut touched = false;
        for _ in 0..MAX_EVENTS {
            if left <= NEGLIGIBLE {
                break;
            }
            match leg {
                Leg::Free { skip } => {
                    let step = [left * d[0], left * d[1]];
                    let Some(touch) = self.first_hit(from, p, step, skip) else {
                        return touched.then(|| add_scaled(p, 1.0, step));
                    };
                    touched = true;
                    p = add_scaled(p, touch.t, step);
                    left *= 1.0 - touch.t;
                    leg = Leg::On { obstacle: touch.obstacle, feature: touch.feature };
                }
                Leg::On { obstacle: k, feature: Feature::Edge(i) } => {
                    let Body::Polygon { vertices, normals, lengths } = &self.obstacles[k].body else { break };
                    let n = normals[i];
                    let v = slide_velocity(d, n, mu);
                    if v == d {
                        leg = Leg::Free { skip: Some(k) };
                        continue;
                    }
                    let e = [-n[1], n[0]];
                    let speed = dot(v, e);
                    if speed == 0.0 {
                        break; // held
                    }
                    // time to the edge's end ahead (the corner's arc follows), the other obstacles on the way
                    let along = dot(sub(p, vertices[i]), e);
                    let to_end = (if speed > 0.0 { lengths[i] - along } else { along }).max(0.0) / speed.abs();
                    let span = left.min(to_end);
                    let touch = self.first_hit(from, p, [span * v[0], span * v[1]], Some(k));
                    if let Some(touch) = touch {
                        p = add_scaled(p, touch.t * span, v);
                        left -= touch.t * span;
                        match self.second_contact(d, n, &touch) {
                            Some(next) => leg = next,
                            None => break,
                        }
                    } else if to_end < left {
                        let m = vertices.len();
                        let corner = if speed > 0.0 { (i + 1) % m } else { i };
                        let Some(rho) = self.growth(k, from) else { break };
                        p = add_scaled(vertices[corner], rho, n);
                        left -= to_end;
                        leg = Leg::On { obstacle: k, feature: Feature::Corner(corner) };
                    } else {
                        p = add_scaled(p, left, v);
                        left = 0.0;
                    }
                }
                Leg::On { obstacle: k, feature } => {
                    // (an obstacle touched has a growth, and a round feature a centre)
                    let Some(rho) = self.growth(k, from) else { break };
                    let o = &self.obstacles[k];
                    let Some((c, big)) = o.round(feature, rho) else { break };
                    let n = unit(sub(p, c));
                    let dn = dot(d, n);
                    if dn >= 0.0 {
                        leg = Leg::Free { skip: Some(k) };
                        continue;
                    }
                    let tangent = dot(d, [-n[1], n[0]]);
                    if tangent == 0.0 {
                        break; // pushed at the centre: held
                    }
                    let sense = 1.0f64.copysign(tangent);
                    let norm = d[0].hypot(d[1]);
                    // beta: the angle between d and the direction of motion; friction's angle gamma.
                    // On the arc d(beta)/dt = -|d| (cos beta - mu sin beta) / R, which integrates to
                    // gd_inv(beta + gamma) falling at the rate |d| sqrt(1 + mu^2) / R.
                    let beta = (-dn).atan2(tangent.abs());
                    let gamma = mu.atan();
                    if beta + gamma >= PI / 2.0 {
                        break; // within the friction cone: held
                    }
                    let rate = norm * mu.hypot(1.0) / big;
                    let g0 = gd_inv(beta + gamma);
                    // offset (radians turned) after time `t`, the time to turn `offset`, and the time to
                    // turn beta (where d no longer presses in and the base leaves)
                    let turned = |t: f64| beta + gamma - (g0 - rate * t).sinh().atan();
                    let time_to = |offset: f64| (g0 - gd_inv(beta - offset + gamma)) / rate;
                    let leaving = (g0 - gd_inv(gamma)) / rate;
                    let alpha = n[1].atan2(n[0]);
                    // the corner's arc ends at the next edge's normal
                    let arc_end = match (&o.body, feature) {
                        (Body::Polygon { normals, .. }, Feature::Corner(i)) => {
                            let m = normals.len();
                            let edge = if sense > 0.0 { i } else { (i + m - 1) % m };
                            let target = normals[edge][1].atan2(normals[edge][0]);
                            let offset = (sense * (target - alpha)).rem_euclid(TAU);
                            // a convex corner turns less than pi: more is rounding past its end
                            Some((if offset > PI { 0.0 } else { offset }, edge))
                        }
                        _ => None,
                    };
                    let until_left = if left >= leaving { beta } else { turned(left) };
                    let mut span = beta.min(until_left);
                    if let Some((offset, _)) = arc_end {
                        span = span.min(offset);
                    }
                    let touch = self.first_arc_hit(from, c, big, alpha, sense, span, k);
                    let offset = touch.map_or(span, |t| t.t);
                    let spent = if offset >= beta { leaving } else { time_to(offset) };
                    let angle = alpha + sense * offset;
                    p = add_scaled(c, big, [angle.cos(), angle.sin()]);
                    left = (left - spent).max(0.0);
                    if let Some(touch) = touch {
                        let held = [angle.cos(), angle.sin()];
                        match self.second_contact(d, held, &touch) {
                            Some(next) => leg = next,
                            None => break,
                        }
                    } else if let Some((_, edge)) = arc_end.filter(|&(end, _)| offset >= end && end < beta) {
                        leg = Leg::On { obstacle: k, feature: Feature::Edge(edge) };
                    } else if offset >= beta {
                        leg = Leg::Free { skip: Some(k) };
                    } else {
                        left = 0.0;
                    }
                }
            }
        }
        touched.then_some(p)
    }
}
