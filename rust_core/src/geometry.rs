//! Planar regions for the spatial predicates `in(R)` and `dist(R)`.
//!
//! `signed_distance` is the Euclidean distance to the region's boundary,
//! positive inside and negative outside, so `in(R)` has the robustness that
//! STL users expect of a spatial predicate: how far the point may move before
//! the truth value flips.

use crate::error::{Error, Result};

/// One region of the floor plane.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Axis-aligned box `[min.0, max.0] x [min.1, max.1]`.
    Box { min: [f64; 2], max: [f64; 2] },
    Circle { center: [f64; 2], radius: f64 },
    /// Convex polygon, vertices stored counter-clockwise.
    Polygon { vertices: Vec<[f64; 2]> },
}

/// Region coordinates stay within this, so the difference of a coordinate
/// and any finite state still rounds to a finite number (f64::MAX + 1e290
/// rounds back to f64::MAX) and distances never overflow to infinity.
pub const MAX_COORDINATE: f64 = 1e290;

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE)
}

/// The power of two that brings the largest of `values` into [1, 2): the
/// polygon checks multiply coordinates, which would overflow (or lose
/// everything to underflow) at extreme scales; scaling by a power of two
/// is exact, so the checks see the very shape.
fn unit_scale(values: impl Iterator<Item = f64>) -> f64 {
    let largest = values.fold(0.0f64, |m, v| m.max(v.abs()));
    if largest == 0.0 {
        return 1.0;
    }
    2f64.powi(-(largest.log2().floor() as i32))
}

/// Twice the signed area of the triangle (a, b, c): positive for a left turn.
fn cross(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
}

impl Shape {
    /// Checks the geometry and normalises polygons to counter-clockwise order.
    pub fn validated(self, name: &str) -> Result<Shape> {
        let bad = |message: String| Error::Region { name: name.to_string(), message };
        match self {
            Shape::Box { min, max } => {
                if !all_finite(&[min[0], min[1], max[0], max[1]]) {
                    return Err(bad(format!("box corners must be finite numbers within ±{MAX_COORDINATE:e}")));
                }
                if min[0] > max[0] || min[1] > max[1] {
                    return Err(bad(format!(
                        "box min {min:?} exceeds max {max:?} on some axis; give min <= max on both axes"
                    )));
                }
                Ok(Shape::Box { min, max })
            }
            Shape::Circle { center, radius } => {
                if !all_finite(&[center[0], center[1], radius]) {
                    return Err(bad(format!("circle center and radius must be finite numbers within ±{MAX_COORDINATE:e}")));
                }
                if radius < 0.0 {
                    return Err(bad(format!("circle radius {radius} is negative; give radius >= 0")));
                }
                Ok(Shape::Circle { center, radius })
            }
            Shape::Polygon { mut vertices } => {
                if vertices.len() < 3 {
                    return Err(bad(format!(
                        "a polygon needs at least 3 vertices, got {}",
                        vertices.len()
                    )));
                }
                if !vertices.iter().all(|v| all_finite(v)) {
                    return Err(bad(format!("polygon vertices must be finite numbers within ±{MAX_COORDINATE:e}")));
                }
                let n = vertices.len();
                // its passes over the vertices below
                crate::work::add(4 * n);
                for i in 0..n {
                    if vertices[i] == vertices[(i + 1) % n] {
                        return Err(bad(format!("polygon repeats vertex {:?} (at {i})", vertices[i])));
                    }
                }
                let scale = unit_scale(vertices.iter().flatten().copied());
                let scaled: Vec<[f64; 2]> = vertices.iter().map(|v| [v[0] * scale, v[1] * scale]).collect();
                // Shoelace over edges relative to the first vertex (no cancellation far from the origin).
                let o = scaled[0];
                let area2: f64 = (1..n - 1).map(|i| cross(o, scaled[i], scaled[i + 1])).sum();
                if area2 == 0.0 {
                    return Err(bad("polygon has zero area (collinear vertices, or a crossed outline whose parts cancel)".into()));
                }
                if area2 < 0.0 {
                    vertices.reverse();
                }
                let scaled: Vec<[f64; 2]> = vertices.iter().map(|v| [v[0] * scale, v[1] * scale]).collect();
                // Rounding may make a turn between (nearly) collinear edges
                // slightly negative; such a turn is a straight one.
                let tolerance = 1e-12;
                let mut turning = 0.0;
                for i in 0..n {
                    let (a, b, c) = (scaled[i], scaled[(i + 1) % n], scaled[(i + 2) % n]);
                    let (u, v) = ([b[0] - a[0], b[1] - a[1]], [c[0] - b[0], c[1] - b[1]]);
                    let (turn, along) = (u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1]);
                    let scale_uv = u[0].hypot(u[1]) * v[0].hypot(v[1]);
                    if turn < -tolerance * scale_uv {
                        return Err(bad(format!(
                            "polygon is not convex at vertex {} {:?}; split it into convex parts and use `in(A) or in(B)`",
                            (i + 1) % n,
                            vertices[(i + 1) % n]
                        )));
                    }
                    if turn.abs() <= tolerance * scale_uv && along < 0.0 {
                        return Err(bad(format!(
                            "polygon folds back on itself at vertex {} {:?} (its edges there overlap)",
                            (i + 1) % n,
                            vertices[(i + 1) % n]
                        )));
                    }
                    turning += turn.max(0.0).atan2(along);
                }
                // Local left turns alone admit stars (a pentagram turns twice
                // around); a simple convex polygon turns exactly once.
                if turning > 3.0 * std::f64::consts::PI {
                    return Err(bad(format!(
                        "polygon is self-intersecting (its edges wind {} times around; a star or a crossed outline); give the vertices of a convex polygon in order around it",
                        (turning / std::f64::consts::TAU).round()
                    )));
                }
                Ok(Shape::Polygon { vertices })
            }
        }
    }
}

/// A validated shape, prepared for fast distance queries (polygon edges keep
/// their unit normals so the hot path divides and takes roots only once).
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    shape: Shape,
    fast: Fast,
}

#[derive(Debug, Clone, PartialEq)]
enum Fast {
    Box { min: [f64; 2], max: [f64; 2] },
    Circle { center: [f64; 2], radius: f64 },
    /// `half_width`: half the smallest width of the polygon across one of
    /// its edges (no point inside is deeper than that).
    Polygon { edges: Vec<Edge>, far: bool, half_width: f64 },
}

#[derive(Debug, Clone, PartialEq)]
struct Edge {
    start: [f64; 2],
    dir: [f64; 2],
    inv_len2: f64,
    /// Unit normal pointing into the polygon.
    inward: [f64; 2],
}

impl Region {
    pub fn new(name: &str, shape: Shape) -> Result<Region> {
        let shape = shape.validated(name)?;
        let fast = match &shape {
            Shape::Box { min, max } => Fast::Box { min: *min, max: *max },
            Shape::Circle { center, radius } => Fast::Circle { center: *center, radius: *radius },
            Shape::Polygon { vertices } => {
                crate::work::add(vertices.len());
                let edges: Vec<Edge> = (0..vertices.len())
                    .map(|i| {
                        let a = vertices[i];
                        let b = vertices[(i + 1) % vertices.len()];
                        let dir = [b[0] - a[0], b[1] - a[1]];
                        let len2 = dir[0] * dir[0] + dir[1] * dir[1];
                        let len = if len2.is_normal() { len2.sqrt() } else { dir[0].hypot(dir[1]) };
                        // Counter-clockwise: the interior is to the left.
                        Edge { start: a, dir, inv_len2: 1.0 / len2, inward: [-dir[1] / len, dir[0] / len] }
                    })
                    .collect();
                // Edges whose squared length is not a normal number would
                // make the fast projection wrong; such polygons (coordinates
                // beyond ~1e154 or edges below ~1e-154) take the slow path.
                let far = edges.iter().any(|e| !(e.inv_len2.is_normal() && (1.0 / e.inv_len2).is_normal()));
                let half_width = 0.5 * smallest_width(&edges);
                Fast::Polygon { edges, far, half_width }
            }
        };
        Ok(Region { shape, fast })
    }

    /// The shape as given (polygons counter-clockwise).
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// Euclidean distance to the boundary, positive inside, negative outside.
    #[inline]
    pub fn signed_distance(&self, x: f64, y: f64) -> f64 {
        let d = match &self.fast {
            Fast::Box { min, max } => box_signed_distance(min, max, x, y),
            Fast::Circle { center, radius } => circle_signed_distance(center, *radius, x, y),
            Fast::Polygon { edges, far: false, .. } => polygon_signed_distance(edges, x, y),
            Fast::Polygon { edges, far: true, .. } => polygon_signed_distance_far(edges, x, y),
        };
        if d.is_finite() {
            d
        } else {
            self.signed_distance_far(x, y)
        }
    }

    /// The signed distance computed without squaring anything: for points so
    /// far away that the fast formulas' squares overflow (they give an
    /// infinity, which no finite point's distance is while region
    /// coordinates stay within [`MAX_COORDINATE`]).
    #[cold]
    fn signed_distance_far(&self, x: f64, y: f64) -> f64 {
        match &self.fast {
            Fast::Box { min, max } => {
                let dx = (min[0] - x).max(x - max[0]);
                let dy = (min[1] - y).max(y - max[1]);
                -dx.max(0.0).hypot(dy.max(0.0))
            }
            Fast::Circle { center, radius } => radius - (x - center[0]).hypot(y - center[1]),
            Fast::Polygon { edges, .. } => polygon_signed_distance_far(edges, x, y),
        }
    }

    /// `then(signed_distance)` of every point `(xs[k], ys[k])` into `out[k]`:
    /// one dispatch on the shape for a batch of candidate positions, with the
    /// caller's transform fused into the same store.
    #[inline]
    pub fn signed_distances_with(&self, xs: &[f64], ys: &[f64], out: &mut [f64], then: impl Fn(f64) -> f64) {
        let points = xs.iter().zip(ys).zip(out.iter_mut());
        // The fast formulas in a branch-free loop; the rare overflow is
        // redone afterwards, so the loop stays as it always was.
        match &self.fast {
            Fast::Box { min, max } => points.for_each(|((&x, &y), o)| *o = box_signed_distance(min, max, x, y)),
            Fast::Circle { center, radius } => {
                points.for_each(|((&x, &y), o)| *o = circle_signed_distance(center, *radius, x, y))
            }
            Fast::Polygon { edges, far: false, .. } => {
                points.for_each(|((&x, &y), o)| *o = polygon_signed_distance(edges, x, y))
            }
            Fast::Polygon { edges, far: true, .. } => {
                points.for_each(|((&x, &y), o)| *o = polygon_signed_distance_far(edges, x, y))
            }
        }
        for (k, o) in out.iter_mut().enumerate() {
            if !o.is_finite() {
                *o = self.signed_distance_far(xs[k], ys[k]);
            }
            *o = then(*o);
        }
    }

    /// Distance from the point to the region (0 inside).
    #[inline]
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        (-self.signed_distance(x, y)).max(0.0)
    }

    /// Bounds `(lo, hi)` of the signed distance over the points of the box
    /// `x.0 ..= x.1`, `y.0 ..= y.1` (a side may be infinite): every point's
    /// `signed_distance` lies in them (declared variable ranges,
    /// `docs/design/intervals.md`). The negated signed distance of a convex
    /// region is convex, so its maximum over the box is at a corner: `lo` is
    /// exact up to rounding (`-inf` for an unbounded box). `hi` is exact for
    /// boxes and circles (the distance decreases with each coordinate's
    /// distance from the centre, so the box point nearest the centre is best)
    /// and an upper bound for polygons (no point is deeper than the polygon's
    /// half-width across any edge, nor than its margin to any edge's line).
    /// Both are widened by 1e-9 relative to the box's coordinates: the float
    /// evaluation of a distance need not be monotone to the last bit.
    pub fn signed_distance_range(&self, x: (f64, f64), y: (f64, f64)) -> (f64, f64) {
        let bounded = [x.0, x.1, y.0, y.1].iter().all(|v| v.is_finite());
        let lo = if bounded {
            [(x.0, y.0), (x.0, y.1), (x.1, y.0), (x.1, y.1)].iter().map(|&(a, b)| self.signed_distance(a, b)).fold(f64::INFINITY, f64::min)
        } else {
            f64::NEG_INFINITY
        };
        let nearest = |c: [f64; 2]| self.signed_distance(c[0].clamp(x.0, x.1), c[1].clamp(y.0, y.1));
        let hi = match &self.fast {
            Fast::Box { min, max } => nearest([0.5 * min[0] + 0.5 * max[0], 0.5 * min[1] + 0.5 * max[1]]),
            Fast::Circle { center, .. } => nearest(*center),
            Fast::Polygon { edges, half_width, .. } => {
                // the largest value of a linear function over the box, per axis
                let top = |w: f64, (a, b): (f64, f64)| if w > 0.0 { w * b } else if w < 0.0 { w * a } else { 0.0 };
                crate::work::add(edges.len());
                edges
                    .iter()
                    .map(|e| top(e.inward[0], x) + top(e.inward[1], y) - (e.inward[0] * e.start[0] + e.inward[1] * e.start[1]))
                    .fold(*half_width, f64::min)
            }
        };
        let scale = [x.0, x.1, y.0, y.1].iter().filter(|v| v.is_finite()).fold(1.0f64, |m, v| m.max(v.abs()));
        let slack = |v: f64| 1e-9 * v.abs().max(scale);
        (lo - slack(lo), hi + slack(hi))
    }
}

/// The smallest over the edges of the polygon's width across the edge (the
/// largest distance of a vertex from the edge's line, inside): rotating
/// calipers, O(n). The vertex farthest from edge `i` moves forward (never
/// back) as `i` goes around a convex polygon, so one pointer visits each
/// vertex a bounded number of times; the first edge's farthest vertex is
/// found by a full scan. Each width is the same expression as a scan over
/// every vertex would compute, so the result is the very number such a
/// scan gives (up to ties in rounding at the farthest vertex).
fn smallest_width(edges: &[Edge]) -> f64 {
    let n = edges.len();
    let depth = |i: usize, j: usize| {
        let (e, v) = (&edges[i], &edges[j % n]);
        e.inward[0] * (v.start[0] - e.start[0]) + e.inward[1] * (v.start[1] - e.start[1])
    };
    let mut far = (0..n).fold(0, |best, j| if depth(0, j) > depth(0, best) { j } else { best });
    let (mut smallest, mut moves) = (f64::INFINITY, 0);
    for i in 0..n {
        // Forward while the next vertex is at least as deep; a budget of 2n
        // moves over all edges is more than a convex polygon needs and stops
        // a (rounding-)degenerate one from cycling.
        while moves < 2 * n && depth(i, far + 1) >= depth(i, far) {
            far = (far + 1) % n;
            moves += 1;
        }
        smallest = smallest.min(depth(i, far).max(0.0));
    }
    crate::work::add(2 * n + moves);
    smallest
}

#[inline]
fn box_signed_distance(min: &[f64; 2], max: &[f64; 2], x: f64, y: f64) -> f64 {
    let dx = (min[0] - x).max(x - max[0]);
    let dy = (min[1] - y).max(y - max[1]);
    if dx <= 0.0 && dy <= 0.0 {
        // Inside: the nearest side is the closest boundary.
        -(dx.max(dy))
    } else {
        let (dx, dy) = (dx.max(0.0), dy.max(0.0));
        -(dx * dx + dy * dy).sqrt()
    }
}

#[inline]
fn circle_signed_distance(center: &[f64; 2], radius: f64, x: f64, y: f64) -> f64 {
    let (dx, dy) = (x - center[0], y - center[1]);
    radius - (dx * dx + dy * dy).sqrt()
}

/// For a convex polygon the distance to the boundary of an inside point is the
/// smallest distance to an edge's supporting line (the disc of that radius fits
/// in every half-plane). An outside point's nearest boundary point lies on an
/// edge that faces it (negative margin; at a vertex, one of its two edges
/// does), so only those edges need segment distances.
#[inline]
fn polygon_signed_distance(edges: &[Edge], x: f64, y: f64) -> f64 {
    let (mut margin, mut best2) = (f64::INFINITY, f64::INFINITY);
    for e in edges {
        let (px, py) = (x - e.start[0], y - e.start[1]);
        let m = e.inward[0] * px + e.inward[1] * py;
        margin = margin.min(m);
        if m < 0.0 {
            let t = ((px * e.dir[0] + py * e.dir[1]) * e.inv_len2).clamp(0.0, 1.0);
            let (ex, ey) = (px - t * e.dir[0], py - t * e.dir[1]);
            best2 = best2.min(ex * ex + ey * ey);
        }
    }
    if margin >= 0.0 {
        margin
    } else {
        -best2.sqrt()
    }
}

/// The same as `polygon_signed_distance` with the unit normals and
/// projections written so that nothing is squared: for points so far away
/// that squares overflow, and for polygons whose edges' squared lengths do.
#[cold]
fn polygon_signed_distance_far(edges: &[Edge], x: f64, y: f64) -> f64 {
    let (mut margin, mut best) = (f64::INFINITY, f64::INFINITY);
    for e in edges {
        let (px, py) = (x - e.start[0], y - e.start[1]);
        // Halved: a sum of two terms each up to f64::MAX must not overflow.
        let m = 0.5 * e.inward[0] * px + 0.5 * e.inward[1] * py;
        margin = margin.min(m);
        if m < 0.0 {
            let len = e.dir[0].hypot(e.dir[1]);
            let (ux, uy) = (e.dir[0] / len, e.dir[1] / len);
            let along = (0.5 * px * ux + 0.5 * py * uy).clamp(0.0, 0.5 * len);
            let (ex, ey) = (0.5 * px - along * ux, 0.5 * py - along * uy);
            best = best.min(ex.hypot(ey));
        }
    }
    2.0 * if margin >= 0.0 { margin } else { -best }
}

/// Named regions of a spec, in the order they were given.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Regions {
    names: Vec<String>,
    regions: Vec<Region>,
    /// Index of each name (lookups and the uniqueness check stay O(1) with
    /// many regions).
    index: std::collections::HashMap<String, usize>,
}

impl Regions {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a region after validating it; names must be identifiers, unique.
    pub fn insert(&mut self, name: &str, shape: Shape) -> Result<()> {
        let valid_name = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !valid_name {
            return Err(Error::Region {
                name: name.to_string(),
                message: "region names must be identifiers (letters, digits, _; not starting with a digit)".into(),
            });
        }
        if self.index_of(name).is_some() {
            return Err(Error::Region { name: name.to_string(), message: "given twice".into() });
        }
        let region = Region::new(name, shape)?;
        crate::work::add(1);
        self.index.insert(name.to_string(), self.names.len());
        self.names.push(name.to_string());
        self.regions.push(region);
        Ok(())
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn regions(&self) -> &[Region] {
        &self.regions
    }

    #[inline]
    pub fn region(&self, index: usize) -> &Region {
        &self.regions[index]
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

impl Shape {
    /// The distance along the unit ray `p + t * dir` (t >= 0) to the first
    /// point of the shape's boundary, if the ray meets it (the spec lidar's
    /// readings, `features::lidar`).
    pub fn first_crossing(&self, p: [f64; 2], dir: [f64; 2]) -> Option<f64> {
        match self {
            Shape::Circle { center, radius } => {
                let rel = [p[0] - center[0], p[1] - center[1]];
                let b = rel[0] * dir[0] + rel[1] * dir[1];
                let c = rel[0] * rel[0] + rel[1] * rel[1] - radius * radius;
                let disc = b * b - c;
                if disc < 0.0 {
                    return None;
                }
                let root = disc.sqrt();
                [-b - root, -b + root].into_iter().find(|t| *t >= 0.0)
            }
            Shape::Box { min, max } => {
                let corners = [[min[0], min[1]], [max[0], min[1]], [max[0], max[1]], [min[0], max[1]]];
                polygon_crossing(&corners, p, dir)
            }
            Shape::Polygon { vertices } => polygon_crossing(vertices, p, dir),
        }
    }
}

fn cross2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn polygon_crossing(vertices: &[[f64; 2]], p: [f64; 2], dir: [f64; 2]) -> Option<f64> {
    let n = vertices.len();
    let mut best: Option<f64> = None;
    for i in 0..n {
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        let edge = [b[0] - a[0], b[1] - a[1]];
        let denom = cross2(dir, edge);
        if denom == 0.0 {
            continue; // parallel: a ray along an edge meets its ends through the neighbouring edges
        }
        let to_a = [a[0] - p[0], a[1] - p[1]];
        let t = cross2(to_a, edge) / denom;
        let s = cross2(to_a, dir) / denom;
        // a ray through a vertex meets both of its edges at s = 1 and 0, each up to rounding
        if t >= 0.0 && (-1e-12..=1.0 + 1e-12).contains(&s) && best.map_or(true, |d| t < d) {
            best = Some(t);
        }
    }
    best
}
