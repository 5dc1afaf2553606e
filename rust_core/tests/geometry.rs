//! Signed distances of regions against independent computations.

use proptest::prelude::*;
use safedec_core::geometry::{Region, Regions, Shape};

fn square_polygon(cw: bool) -> Region {
    let mut v = vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]];
    if cw {
        v.reverse();
    }
    Region::new("sq", Shape::Polygon { vertices: v }).unwrap()
}

/// Distance from p to the boundary by dense sampling of the edges.
fn sampled_boundary_distance(vertices: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..vertices.len() {
        let (a, b) = (vertices[i], vertices[(i + 1) % vertices.len()]);
        for k in 0..=4000 {
            let t = k as f64 / 4000.0;
            let q = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            best = best.min((p[0] - q[0]).hypot(p[1] - q[1]));
        }
    }
    best
}

#[test]
fn hand_values() {
    let b = Region::new("b", Shape::Box { min: [0.0, 0.0], max: [2.0, 1.0] }).unwrap();
    assert_eq!(b.signed_distance(1.0, 0.5), 0.5);
    assert_eq!(b.signed_distance(0.25, 0.5), 0.25);
    assert_eq!(b.signed_distance(3.0, 0.5), -1.0);
    assert_eq!(b.signed_distance(5.0, 5.0), -5.0); // (3, 4) away from the corner
    assert_eq!(b.distance(1.0, 0.5), 0.0);
    let c = Region::new("c", Shape::Circle { center: [1.0, 1.0], radius: 2.0 }).unwrap();
    assert_eq!(c.signed_distance(1.0, 1.0), 2.0);
    assert_eq!(c.signed_distance(4.0, 5.0), -3.0);
}

proptest! {
    #[test]
    fn polygon_square_equals_box(x in -3.0f64..5.0, y in -3.0f64..4.0, cw in any::<bool>()) {
        let b = Region::new("b", Shape::Box { min: [0.0, 0.0], max: [2.0, 1.0] }).unwrap();
        let p = square_polygon(cw);
        prop_assert!((b.signed_distance(x, y) - p.signed_distance(x, y)).abs() < 1e-12);
    }

    #[test]
    fn polygon_distance_matches_sampled_boundary(x in -3.0f64..4.0, y in -3.0f64..4.0) {
        let vertices = vec![[0.0, 0.0], [2.0, -0.5], [3.0, 1.0], [1.0, 2.5], [-0.5, 1.0]];
        let shape = Region::new("p", Shape::Polygon { vertices: vertices.clone() }).unwrap();
        let sd = shape.signed_distance(x, y);
        let sampled = sampled_boundary_distance(&vertices, [x, y]);
        prop_assert!((sd.abs() - sampled).abs() < 2e-3, "sd {} sampled {}", sd, sampled);
    }
}

/// Exact distance from p to the polygon's boundary: the nearest point of
/// every edge, by projection.
fn boundary_distance(vertices: &[[f64; 2]], p: [f64; 2]) -> f64 {
    (0..vertices.len())
        .map(|i| {
            let (a, b) = (vertices[i], vertices[(i + 1) % vertices.len()]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
            (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
        })
        .fold(f64::INFINITY, f64::min)
}

proptest! {
    /// Sharp vertices are where an outside point's nearest edge may not face
    /// it; the distance must still be the exact one over every edge.
    #[test]
    fn sliver_triangle_distance_is_exact(x in -2.0f64..7.0, y in -2.0f64..2.5) {
        let vertices = vec![[0.0, 0.0], [5.0, 0.2], [4.6, 0.5]];
        let shape = Region::new("sliver", Shape::Polygon { vertices: vertices.clone() }).unwrap();
        let sd = shape.signed_distance(x, y);
        let want = boundary_distance(&vertices, [x, y]);
        prop_assert!((sd.abs() - want).abs() < 1e-12, "sd {} want {}", sd, want);
    }
}

#[test]
fn bad_geometry_is_refused_with_reasons() {
    let err = |s: Shape| s.validated("r").unwrap_err().to_string();
    assert!(err(Shape::Circle { center: [0.0, 0.0], radius: -1.0 }).contains("negative"));
    assert!(err(Shape::Box { min: [1.0, 0.0], max: [0.0, 1.0] }).contains("exceeds"));
    assert!(err(Shape::Polygon { vertices: vec![[0.0, 0.0], [2.0, 0.0], [1.0, 0.2], [2.0, 2.0], [0.0, 2.0]] }).contains("not convex"));
    assert!(err(Shape::Polygon { vertices: vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]] }).contains("zero area"));
    assert!(err(Shape::Circle { center: [f64::NAN, 0.0], radius: 1.0 }).contains("finite"));
    let mut r = Regions::new();
    r.insert("a", Shape::Circle { center: [0.0, 0.0], radius: 1.0 }).unwrap();
    assert!(r.insert("a", Shape::Circle { center: [0.0, 0.0], radius: 1.0 }).unwrap_err().to_string().contains("twice"));
    assert!(r.insert("1a", Shape::Circle { center: [0.0, 0.0], radius: 1.0 }).unwrap_err().to_string().contains("identifiers"));
}
