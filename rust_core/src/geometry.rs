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

    /// Euclidean distance to the boundary, positive inside, negative outside.
    #[inline]
    pub fn signed_distance(&self, x: f64, y: f64) -> f64 {
        match self {
            Shape::Box { min, max } => {
                let dx = (min[0] - x).max(x - max[0]);
                let dy = (min[1] - y).max(y - max[1]);
                if dx <= 0.0 && dy <= 0.0 {
                    // Inside: the nearest side is the closest boundary.
                    -(dx.max(dy))
                } else {
                    -(dx.max(0.0).hypot(dy.max(0.0)))
                }
            }
            Shape::Circle { center, radius } => radius - (x - center[0]).hypot(y - center[1]),
            Shape::Polygon { vertices } => polygon_signed_distance(vertices, x, y),
        }
    }

    /// Distance from the point to the region (0 inside).
    #[inline]
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        (-self.signed_distance(x, y)).max(0.0)
    }
}

/// For a convex polygon the distance to the boundary of an inside point is the
/// smallest distance to an edge's supporting line (the disc of that radius fits
/// in every half-plane), so only outside points need segment distances.
fn polygon_signed_distance(vertices: &[[f64; 2]], x: f64, y: f64) -> f64 {
    let n = vertices.len();
    let mut inside_margin = f64::INFINITY;
    let mut inside = true;
    for i in 0..n {
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        let ex = b[0] - a[0];
        let ey = b[1] - a[1];
        let len = ex.hypot(ey);
        // Counter-clockwise: the interior is to the left of each edge.
        let left = (ex * (y - a[1]) - ey * (x - a[0])) / len;
        if left < 0.0 {
            inside = false;
        }
        inside_margin = inside_margin.min(left);
    }
    if inside {
        return inside_margin;
    }
    let mut best = f64::INFINITY;
    for i in 0..n {
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        let ex = b[0] - a[0];
        let ey = b[1] - a[1];
        let t = (((x - a[0]) * ex + (y - a[1]) * ey) / (ex * ex + ey * ey)).clamp(0.0, 1.0);
        best = best.min((x - (a[0] + t * ex)).hypot(y - (a[1] + t * ey)));
    }
    -best
}

/// Named regions of a spec, in the order they were given.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Regions {
    names: Vec<String>,
    shapes: Vec<Shape>,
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
        let shape = shape.validated(name)?;
        self.names.push(name.to_string());
        self.shapes.push(shape);
        Ok(())
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    pub fn shape(&self, index: usize) -> &Shape {
        &self.shapes[index]
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}
