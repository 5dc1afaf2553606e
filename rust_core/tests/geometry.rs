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

/// Inside test by ray casting (even-odd rule), independent of the library's
/// convexity and edge normals.
fn ray_cast_inside(vertices: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let n = vertices.len();
    for i in 0..n {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn polygon(vertices: Vec<[f64; 2]>) -> Result<Region, safedec_core::Error> {
    Region::new("p", Shape::Polygon { vertices })
}

#[test]
fn self_intersecting_polygons_are_refused() {
    // Issue 14: a pentagram turns left at every vertex but winds twice; its
    // arms' insides had a negative signed distance.
    let star: Vec<[f64; 2]> = (0..5)
        .map(|k| {
            let a = std::f64::consts::FRAC_PI_2 + (2 * k) as f64 * std::f64::consts::TAU / 5.0;
            [a.cos(), a.sin()]
        })
        .collect();
    let message = polygon(star.clone()).unwrap_err().to_string();
    assert!(message.contains("self-intersecting"), "{message}");
    let mut reversed = star;
    reversed.reverse();
    assert!(polygon(reversed).unwrap_err().to_string().contains("self-intersecting"));
    // A heptagram {7/2} and {7/3}, and a bow tie.
    for step in [2, 3] {
        let v: Vec<[f64; 2]> = (0..7).map(|k| {
            let a = (step * k) as f64 * std::f64::consts::TAU / 7.0;
            [a.cos(), a.sin()]
        }).collect();
        assert!(polygon(v).unwrap_err().to_string().contains("self-intersecting"));
    }
    let bow = polygon(vec![[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]).unwrap_err().to_string();
    assert!(bow.contains("crossed outline"), "{bow}");
}

#[test]
fn degenerate_and_near_degenerate_polygons() {
    let err = |v: Vec<[f64; 2]>| polygon(v).unwrap_err().to_string();
    assert!(err(vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).contains("zero area"));
    assert!(err(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]).contains("repeats vertex"));
    // A spike that folds back along an edge.
    assert!(err(vec![[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [1.0, 1.0]]).to_string().len() > 0);
    // Collinear points on an edge, and a vertex off the line by rounding only.
    let p = polygon(vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]]).unwrap();
    assert_eq!(p.signed_distance(1.0, 0.25), 0.25);
    let circle: Vec<[f64; 2]> = (0..2000).map(|k| {
        let a = k as f64 * std::f64::consts::TAU / 2000.0;
        [1e6 + 3.0 * a.cos(), -1e6 + 3.0 * a.sin()]
    }).collect();
    let p = polygon(circle).unwrap();
    assert!((p.signed_distance(1e6, -1e6) - 3.0).abs() < 1e-5);
    assert!(p.signed_distance(1e6 + 3.1, -1e6) < 0.0);
    // A sliver of width 1e-9 and a tiny triangle keep the sign right.
    let sliver = polygon(vec![[0.0, 0.0], [1.0, 0.0], [0.5, 1e-9]]).unwrap();
    assert!(sliver.signed_distance(0.5, 1e-10) > 0.0 && sliver.signed_distance(0.5, -1e-10) < 0.0);
    let tiny = polygon(vec![[0.0, 0.0], [1e-200, 0.0], [0.0, 1e-200]]).unwrap();
    assert!(tiny.signed_distance(2e-201, 2e-201) > 0.0);
    assert!(tiny.signed_distance(-1e-201, 2e-201) < 0.0);
    assert!(tiny.signed_distance(5.0, 5.0) < -7.0);
    // Huge coordinates: a triangle near the limit, seen from both sides.
    let huge = polygon(vec![[-1e290, -1e290], [1e290, -1e290], [0.0, 1e290]]).unwrap();
    assert!(huge.signed_distance(0.0, 0.0) > 1e289);
    assert!(huge.signed_distance(0.0, 1.5e290).is_finite() && huge.signed_distance(0.0, 1.5e290) < 0.0);
    assert!(huge.signed_distance(f64::MAX, 0.0).is_finite());
    assert!(err(vec![[0.0, 0.0], [1e300, 0.0], [0.0, 1.0]]).contains("within"));
}

#[test]
fn far_points_keep_finite_distances() {
    // Issue 14: a unit circle seen from x = 1e200 gave -inf.
    let c = Region::new("c", Shape::Circle { center: [0.0, 0.0], radius: 1.0 }).unwrap();
    let close = |got: f64, want: f64| (got - want).abs() <= 4.0 * f64::EPSILON * want.abs();
    assert_eq!(c.signed_distance(1e200, 0.0), -1e200);
    assert!(close(c.signed_distance(3e200, 4e200), -5e200));
    assert_eq!(c.signed_distance(f64::MAX, 0.0), -f64::MAX);
    let b = Region::new("b", Shape::Box { min: [0.0, 0.0], max: [1.0, 1.0] }).unwrap();
    assert!(close(b.signed_distance(1.0 + 3e200, 1.0 + 4e200), -5e200));
    let p = square_polygon(false);
    assert!(close(p.signed_distance(2.0 + 3e200, 1.0 + 4e200), -5e200));
    assert!(close(p.signed_distance(-1e300, 0.5), -1e300));
    assert!(close(p.signed_distance(1.0, 1e305), -1e305));
    // On the boundary.
    assert_eq!(c.signed_distance(1.0, 0.0), 0.0);
    assert_eq!(b.signed_distance(1.0, 0.5), 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Random vertex lists (mostly not convex, many self-intersecting):
    /// either refused, or the sign of the distance agrees with ray casting
    /// at random points away from the boundary.
    #[test]
    fn accepted_random_polygons_have_the_ray_casting_sign(
        raw in proptest::collection::vec((-10i32..10, -10i32..10), 3..9),
        sort_by_angle in any::<bool>(),
        points in proptest::collection::vec((-12.0f64..12.0, -12.0f64..12.0), 40),
    ) {
        let mut vertices: Vec<[f64; 2]> = raw.iter().map(|&(x, y)| [x as f64 * 0.5, y as f64 * 0.5]).collect();
        if sort_by_angle {
            // Around the centroid: convex or star-shaped, the accepted cases.
            let n = vertices.len() as f64;
            let c = vertices.iter().fold([0.0, 0.0], |c, v| [c[0] + v[0] / n, c[1] + v[1] / n]);
            vertices.sort_by(|a, b| (a[1] - c[1]).atan2(a[0] - c[0]).total_cmp(&(b[1] - c[1]).atan2(b[0] - c[0])));
        }
        if let Ok(region) = polygon(vertices.clone()) {
            for (x, y) in points {
                let sd = region.signed_distance(x, y);
                let exact = boundary_distance(&vertices, [x, y]);
                prop_assert!((sd.abs() - exact).abs() < 1e-9, "|sd| {} boundary {}", sd, exact);
                if exact > 1e-9 {
                    prop_assert_eq!(sd > 0.0, ray_cast_inside(&vertices, [x, y]), "{:?} at ({}, {}): sd {}", vertices, x, y, sd);
                }
            }
        }
    }
}

#[test]
fn random_polygons_and_perturbed_stars() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(300);
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..3000 {
        let n = rng.random_range(3..10);
        let vertices: Vec<[f64; 2]> = if case % 3 == 0 {
            // A star {n/k}: left turns everywhere, winding k times.
            let n = rng.random_range(5..12);
            let k = rng.random_range(2..n / 2 + 1);
            if num_gcd(n, k) != 1 {
                continue;
            }
            (0..n)
                .map(|i| {
                    let a = (k * i) as f64 * std::f64::consts::TAU / n as f64 + rng.random_range(-0.05..0.05);
                    let r = 1.0 + rng.random_range(-0.1..0.1);
                    [3.0 * r * a.cos(), 3.0 * r * a.sin()]
                })
                .collect()
        } else {
            // Points around a circle in order (convex), sometimes with two swapped.
            let mut angles: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..std::f64::consts::TAU)).collect();
            angles.sort_by(f64::total_cmp);
            if case % 3 == 2 {
                let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
                angles.swap(i, j);
            }
            angles.iter().map(|a| [2.0 * a.cos() + 1.0, 2.0 * a.sin() - 0.5]).collect()
        };
        match polygon(vertices.clone()) {
            Ok(region) => {
                assert!(case % 3 != 0, "star accepted: {vertices:?}");
                accepted += 1;
                for _ in 0..30 {
                    let p = [rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)];
                    let sd = region.signed_distance(p[0], p[1]);
                    let exact = boundary_distance(&vertices, p);
                    assert!((sd.abs() - exact).abs() < 1e-9, "{vertices:?} at {p:?}: |sd| {sd} boundary {exact}");
                    if exact > 1e-9 {
                        assert_eq!(sd > 0.0, ray_cast_inside(&vertices, p), "{vertices:?} at {p:?}: sd {sd}");
                    }
                }
            }
            Err(_) => refused += 1,
        }
    }
    assert!(accepted > 1000 && refused > 1000, "accepted {accepted}, refused {refused}");
}

fn num_gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { num_gcd(b, a % b) }
}

/// A regular polygon of `n` vertices on the unit circle, counter-clockwise.
fn regular(n: usize) -> Vec<[f64; 2]> {
    (0..n).map(|k| {
        let a = std::f64::consts::TAU * k as f64 / n as f64;
        [a.cos(), a.sin()]
    }).collect()
}

/// Half the smallest width across an edge, by scanning every vertex for
/// every edge (the definition; quadratic).
fn half_width_by_scan(vertices: &[[f64; 2]]) -> f64 {
    let n = vertices.len();
    (0..n)
        .map(|i| {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let inward = [-(b[1] - a[1]) / len, (b[0] - a[0]) / len];
            vertices.iter().map(|v| inward[0] * (v[0] - a[0]) + inward[1] * (v[1] - a[1])).fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
        * 0.5
}

/// Issue 19, item 1: preparing a polygon and bounding its distance over a
/// box (what `monitor()` and `Shield()` do with every `in(R)`) took work
/// quadratic in the vertices; it is linear: doubling them at most doubles
/// the steps counted (plus a little).
#[test]
fn preparing_and_bounding_a_polygon_is_linear_in_its_vertices() {
    use safedec_core::work::measure;
    let steps = |n: usize| {
        let (_, steps) = measure(|| {
            let r = Region::new("P", Shape::Polygon { vertices: regular(n) }).unwrap();
            r.signed_distance_range((f64::NEG_INFINITY, f64::INFINITY), (-0.5, 0.5))
        });
        steps
    };
    let counts: Vec<u64> = [1024, 2048, 4096, 8192].iter().map(|&n| steps(n)).collect();
    for w in counts.windows(2) {
        assert!(w[1] <= 2 * w[0] + 64, "doubling the vertices: {counts:?} steps");
    }
    assert!(counts[0] >= 1024, "the count covers the vertices at all: {counts:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// The linear computation of the deepest-point bound finds the width
    /// the scan over every vertex finds (random convex polygons: sorted
    /// angles on an ellipse, rotated and shifted).
    #[test]
    fn polygon_depth_bound_equals_the_scan_over_every_vertex(
        mut angles in prop::collection::vec(0.0f64..std::f64::consts::TAU, 3..40),
        rx in 0.1f64..10.0, ry in 0.1f64..10.0, turn in 0.0f64..6.3, dx in -50.0f64..50.0,
    ) {
        angles.sort_by(f64::total_cmp);
        angles.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        prop_assume!(angles.len() >= 3);
        let vertices: Vec<[f64; 2]> = angles.iter().map(|a| {
            let (x, y) = (rx * a.cos(), ry * a.sin());
            [dx + x * turn.cos() - y * turn.sin(), x * turn.sin() + y * turn.cos()]
        }).collect();
        let Ok(region) = Region::new("P", Shape::Polygon { vertices: vertices.clone() }) else { return Ok(()) };
        let unbounded = (f64::NEG_INFINITY, f64::INFINITY);
        let (_, hi) = region.signed_distance_range(unbounded, unbounded);
        let want = half_width_by_scan(&vertices);
        // the range widens its bounds by 1e-9 relative (at least 1e-9)
        prop_assert!((hi - want).abs() <= 1e-9 * want.abs().max(1.0) * 1.01 + 1e-12, "hi {} want {}", hi, want);
    }
}
