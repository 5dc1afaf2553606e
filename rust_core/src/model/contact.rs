//! Motion among static obstacles: a planar base with a round footprint of
//! radius `r` that stops where it meets an obstacle and slides along it.
//!
//! A unicycle with a footprint ([`Unicycle::with_footprint`](super::Unicycle::with_footprint))
//! moves each primitive's translation through [`Obstacles::sweep`]: the
//! footprint's centre travels the straight displacement until the disc
//! touches an obstacle (the centre meets the obstacle grown by `r`), then the
//! rest of the displacement, less its component into the obstacle, carries it
//! along the obstacle's surface; up to [`MAX_LEGS`] such legs (a corner ends
//! the slide). A base with a frictionless bumper does this (SafeNav's,
//! docs/design/safenav.md, "The bumper"); a motion that meets nothing is the
//! unicycle's to the last bit.
//!
//! The first contact is exact, not marched: for a circle, the root of
//! `|p + t d - c| = R + r`; for a polygon (a box is one), the first of the
//! edges moved out by `r` along their normals and the circles of radius `r`
//! about the vertices that the centre's path meets. A footprint that already
//! overlaps an obstacle (a base pressed a millimetre into a wall) may not go
//! deeper: that obstacle is grown by the distance the centre has from it now.
//! An obstacle whose shape holds the centre itself is ignored (nothing about
//! the way out can be said from inside it).
//!
//! ```
//! use safedec_core::geometry::Shape;
//! use safedec_core::model::Obstacles;
//! // a wall x >= 1: a base of radius 0.2 at x = 0.5 heading for it stops at x = 0.8
//! let wall = Shape::Box { min: [1.0, -5.0], max: [2.0, 5.0] };
//! let obstacles = Obstacles::new(vec![wall], 0.2).unwrap();
//! let end = obstacles.sweep([0.5, 0.0], [0.5, 0.5]);
//! assert!((end[0] - 0.8).abs() < 1e-12 && (end[1] - 0.5).abs() < 1e-12); // and slid up by the rest's y
//! ```

use crate::error::{Error, Result};
use crate::geometry::{Region, Shape};

/// Legs of one sweep: the first straight one and up to two slides.
pub const MAX_LEGS: usize = 3;

/// Below this (relative to the displacement) the rest of a sweep is dropped.
const NEGLIGIBLE: f64 = 1e-12;

/// A start this close to a grown edge (relative to the radius) is touching it:
/// the distances of one point computed two ways differ by rounding.
const CONTACT_SLACK: f64 = 1e-9;

#[derive(Debug, Clone)]
enum Body {
    Circle { center: [f64; 2], radius: f64 },
    /// Counter-clockwise vertices, each edge's outward unit normal and length.
    Polygon { vertices: Vec<[f64; 2]>, normals: Vec<[f64; 2]>, lengths: Vec<f64> },
}

#[derive(Debug, Clone)]
struct Obstacle {
    region: Region,
    body: Body,
    /// Bounding box `[x0, y0, x1, y1]`: sweeps that pass farther than the
    /// footprint from it skip the obstacle.
    bounds: [f64; 4],
}

/// The static obstacles of a scene and the footprint radius of the base that
/// moves among them (see the module docs).
#[derive(Debug, Clone)]
pub struct Obstacles {
    obstacles: Vec<Obstacle>,
    radius: f64,
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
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

    /// Whether the path `p .. p + d` passes within `rho` of the bounding box.
    fn near(&self, p: [f64; 2], d: [f64; 2], rho: f64) -> bool {
        let [x0, y0, x1, y1] = self.bounds;
        p[0].min(p[0] + d[0]) <= x1 + rho
            && p[0].max(p[0] + d[0]) >= x0 - rho
            && p[1].min(p[1] + d[1]) <= y1 + rho
            && p[1].max(p[1] + d[1]) >= y0 - rho
    }

    /// The first contact of a centre moving `p + t d` with this obstacle
    /// grown by `rho`: `(t, outward unit normal at the contact)`.
    fn first_hit(&self, p: [f64; 2], d: [f64; 2], rho: f64) -> Option<(f64, [f64; 2])> {
        match &self.body {
            Body::Circle { center, radius } => circle_hit(p, d, *center, radius + rho),
            Body::Polygon { vertices, normals, lengths } => {
                let mut best: Option<(f64, [f64; 2])> = None;
                let mut keep = |hit: Option<(f64, [f64; 2])>| {
                    if let Some(h) = hit {
                        if best.is_none_or(|b| h.0 < b.0) {
                            best = Some(h);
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
                                keep(Some((t, n)));
                            }
                        }
                    }
                    keep(circle_hit(p, d, a, rho));
                }
                best
            }
        }
    }
}

impl Obstacles {
    /// Obstacles of any shapes the core's regions take (boxes, circles,
    /// convex polygons) for a footprint of `radius` (finite, > 0).
    pub fn new(shapes: Vec<Shape>, radius: f64) -> Result<Obstacles> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "the footprint radius must be a finite number > 0 (the base's radius in the state's unit), got {radius}"
            )));
        }
        let obstacles = shapes.into_iter().enumerate().map(|(i, s)| Obstacle::new(s, i)).collect::<Result<_>>()?;
        Ok(Obstacles { obstacles, radius })
    }

    pub fn radius(&self) -> f64 {
        self.radius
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
    /// `delta`: stopped at the first contact and slid along the obstacle met
    /// (module docs). Without contact, exactly `from + delta`.
    pub fn sweep(&self, from: [f64; 2], delta: [f64; 2]) -> [f64; 2] {
        self.contact(from, delta).unwrap_or([from[0] + delta[0], from[1] + delta[1]])
    }

    /// The fraction of the straight displacement `delta` from `from` at which
    /// the footprint first touches an obstacle, if it does (the first leg of
    /// a [`sweep`](Self::sweep)).
    pub fn first_contact(&self, from: [f64; 2], delta: [f64; 2]) -> Option<f64> {
        self.first_hit(from, delta, None).map(|h| h.0)
    }

    /// The first contact on the path `p + t d`: `(t, outward normal, obstacle)`, `skip` left out.
    fn first_hit(&self, p: [f64; 2], d: [f64; 2], skip: Option<usize>) -> Option<(f64, [f64; 2], usize)> {
        let mut hit: Option<(f64, [f64; 2], usize)> = None;
        for (k, o) in self.obstacles.iter().enumerate() {
            if Some(k) == skip || !o.near(p, d, self.radius) {
                continue;
            }
            let clearance = o.region.distance(p[0], p[1]);
            if clearance == 0.0 {
                continue; // the centre is inside the obstacle itself
            }
            if let Some((t, n)) = o.first_hit(p, d, self.radius.min(clearance)) {
                if hit.is_none_or(|h| t < h.0) {
                    hit = Some((t, n, k));
                }
            }
        }
        hit
    }

    /// [`sweep`](Self::sweep)'s end if the footprint meets an obstacle on the
    /// way, `None` if it moves freely.
    pub fn contact(&self, from: [f64; 2], delta: [f64; 2]) -> Option<[f64; 2]> {
        let scale = delta[0].abs().max(delta[1].abs());
        if scale == 0.0 || self.obstacles.is_empty() {
            return None;
        }
        let (mut p, mut d) = (from, delta);
        let mut last: Option<usize> = None;
        for _ in 0..MAX_LEGS {
            // sliding from a contact along a convex obstacle's surface never re-enters it
            let Some((t, n, k)) = self.first_hit(p, d, last) else {
                return last.map(|_| [p[0] + d[0], p[1] + d[1]]);
            };
            p = [p[0] + t * d[0], p[1] + t * d[1]];
            let rest = [(1.0 - t) * d[0], (1.0 - t) * d[1]];
            let into = dot(rest, n).min(0.0);
            d = [rest[0] - into * n[0], rest[1] - into * n[1]];
            last = Some(k);
            if d[0].abs().max(d[1].abs()) <= NEGLIGIBLE * scale {
                break;
            }
        }
        Some(p)
    }
}
