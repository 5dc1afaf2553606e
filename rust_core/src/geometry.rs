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

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl Shape {
    /// Checks the geometry and normalises polygons to counter-clockwise order.
    pub fn validated(self, name: &str) -> Result<Shape> {
        let bad = |message: String| Error::Region { name: name.to_string(), message };
        match self {
            Shape::Box { min, max } => {
                if !all_finite(&[min[0], min[1], max[0], max[1]]) {
                    return Err(bad("box corners must be finite numbers".into()));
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
                    return Err(bad("circle center and radius must be finite numbers".into()));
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
                    return Err(bad("polygon vertices must be finite numbers".into()));
                }
                let area2: f64 = (0..vertices.len())
                    .map(|i| {
                        let a = vertices[i];
                        let b = vertices[(i + 1) % vertices.len()];
                        a[0] * b[1] - b[0] * a[1]
                    })
                    .sum();
                if area2 == 0.0 {
                    return Err(bad("polygon has zero area (collinear vertices)".into()));
                }
                if area2 < 0.0 {
                    vertices.reverse();
                }
                let n = vertices.len();
                for i in 0..n {
                    let a = vertices[i];
                    let b = vertices[(i + 1) % n];
                    let c = vertices[(i + 2) % n];
                    let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
                    if cross < 0.0 {
                        return Err(bad(format!(
                            "polygon is not convex at vertex {} {:?}; split it into convex parts and use `in(A) or in(B)`",
                            (i + 1) % n,
                            b
                        )));
                    }
                    if a == b {
                        return Err(bad(format!("polygon repeats vertex {a:?}")));
                    }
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
    Polygon { edges: Vec<Edge> },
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
            Shape::Polygon { vertices } => Fast::Polygon {
                edges: (0..vertices.len())
                    .map(|i| {
                        let a = vertices[i];
                        let b = vertices[(i + 1) % vertices.len()];
                        let dir = [b[0] - a[0], b[1] - a[1]];
                        let len2 = dir[0] * dir[0] + dir[1] * dir[1];
                        let len = len2.sqrt();
                        // Counter-clockwise: the interior is to the left.
                        Edge { start: a, dir, inv_len2: 1.0 / len2, inward: [-dir[1] / len, dir[0] / len] }
                    })
                    .collect(),
            },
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
        match &self.fast {
            Fast::Box { min, max } => box_signed_distance(min, max, x, y),
            Fast::Circle { center, radius } => circle_signed_distance(center, *radius, x, y),
            Fast::Polygon { edges } => polygon_signed_distance(edges, x, y),
        }
    }

    /// `then(signed_distance)` of every point `(xs[k], ys[k])` into `out[k]`:
    /// one dispatch on the shape for a batch of candidate positions, with the
    /// caller's transform fused into the same store.
    #[inline]
    pub fn signed_distances_with(&self, xs: &[f64], ys: &[f64], out: &mut [f64], then: impl Fn(f64) -> f64) {
        let points = xs.iter().zip(ys).zip(out.iter_mut());
        match &self.fast {
            Fast::Box { min, max } => points.for_each(|((&x, &y), o)| *o = then(box_signed_distance(min, max, x, y))),
            Fast::Circle { center, radius } => {
                points.for_each(|((&x, &y), o)| *o = then(circle_signed_distance(center, *radius, x, y)))
            }
            Fast::Polygon { edges } => {
                points.for_each(|((&x, &y), o)| *o = then(polygon_signed_distance(edges, x, y)))
            }
        }
    }

    /// Distance from the point to the region (0 inside).
    #[inline]
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        (-self.signed_distance(x, y)).max(0.0)
    }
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

/// Named regions of a spec, in the order they were given.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Regions {
    names: Vec<String>,
    regions: Vec<Region>,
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
        self.names.push(name.to_string());
        self.regions.push(region);
        Ok(())
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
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
