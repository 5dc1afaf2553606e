//! The unicycle's footprint among obstacles (`model::contact`), against a
//! brute-force march of the footprint written here from the regions'
//! distances, and against slides worked out by hand.

use proptest::prelude::*;
use safedec_core::geometry::{Region, Shape};
use safedec_core::model::{Obstacles, Primitive, Unicycle};

fn clearance(shapes: &[Shape], p: [f64; 2]) -> f64 {
    shapes
        .iter()
        .map(|s| Region::new("o", s.clone()).unwrap().distance(p[0], p[1]))
        .fold(f64::INFINITY, f64::min)
}

/// The first fraction of `delta` at which the footprint would overlap an
/// obstacle, by marching in steps of 1e-5 of the displacement.
fn marched_contact(shapes: &[Shape], r: f64, from: [f64; 2], delta: [f64; 2]) -> Option<f64> {
    let n = 100_000;
    (1..=n).map(|k| k as f64 / n as f64).find(|&t| clearance(shapes, [from[0] + t * delta[0], from[1] + t * delta[1]]) < r)
}

#[test]
fn free_motion_is_the_unicycles_to_the_bit() {
    let table = vec![Primitive::new("ahead", 0.25, 0.1, 0.0), Primitive::new("left", 0.0, 0.0, 0.5)];
    let plain = Unicycle::new(table.clone()).unwrap();
    let mut footprint = Unicycle::new(table).unwrap().with_footprint(0.2).unwrap();
    footprint.set_obstacles(vec![Shape::Box { min: [5.0, 5.0], max: [6.0, 6.0] }]).unwrap();
    let state = [0.3, -0.7, 0.9];
    assert_eq!(plain.predict_vec(&state).unwrap(), footprint.predict_vec(&state).unwrap());
}

#[test]
fn a_head_on_move_stops_at_the_wall_and_a_slanted_one_slides_along_it() {
    let wall = vec![Shape::Box { min: [1.0, -5.0], max: [2.0, 5.0] }];
    let o = Obstacles::new(wall, 0.2).unwrap();
    let stop = o.sweep([0.5, 0.0], [0.5, 0.0]);
    assert!((stop[0] - 0.8).abs() < 1e-12 && stop[1].abs() < 1e-12, "{stop:?}");
    // 0.3 along x reaches the wall's grown face; the remaining 0.4 of the 1.0 along y slides on
    let slide = o.sweep([0.5, 0.0], [0.5, 1.0]);
    assert!((slide[0] - 0.8).abs() < 1e-12 && (slide[1] - 1.0).abs() < 1e-12, "{slide:?}");
    // moving away from a wall the base touches is free
    let away = o.sweep([0.8, 0.0], [-0.25, 0.0]);
    assert_eq!(away, [0.8 - 0.25, 0.0]);
}

#[test]
fn a_slide_ends_in_a_corner() {
    // walls x >= 1 and y >= 1: a base sliding up the first stops against the second
    let walls = vec![Shape::Box { min: [1.0, -5.0], max: [2.0, 5.0] }, Shape::Box { min: [-5.0, 1.0], max: [5.0, 2.0] }];
    let o = Obstacles::new(walls, 0.2).unwrap();
    let end = o.sweep([0.5, 0.0], [0.5, 1.5]);
    assert!((end[0] - 0.8).abs() < 1e-12 && (end[1] - 0.8).abs() < 1e-12, "{end:?}");
}

#[test]
fn a_round_obstacle_deflects_the_base_round_it() {
    let post = vec![Shape::Circle { center: [1.0, 0.0], radius: 0.3 }];
    let o = Obstacles::new(post, 0.2).unwrap();
    // aimed 0.1 off the post's centre line: first contact where the centres are 0.5 apart
    let (from, delta) = ([0.0, 0.1], [1.0, 0.0]);
    let t = 1.0 - (0.5f64 * 0.5 - 0.1 * 0.1).sqrt();
    let end = o.sweep(from, delta);
    let at = [from[0] + t * delta[0], from[1]];
    let n = [(at[0] - 1.0) / 0.5, (at[1] - 0.0) / 0.5];
    let rest = [1.0 - t, 0.0];
    let into = rest[0] * n[0] + rest[1] * n[1];
    let slid = [rest[0] - into * n[0], rest[1] - into * n[1]];
    // the slide leaves along the tangent, so it ends outside the post (at a distance > 0.5 from its centre)
    let expected = [at[0] + slid[0], at[1] + slid[1]];
    assert!((end[0] - expected[0]).abs() < 1e-12 && (end[1] - expected[1]).abs() < 1e-12, "{end:?} vs {expected:?}");
    assert!(((end[0] - 1.0).hypot(end[1]) - 0.5) > 0.0);
}

#[test]
fn a_base_pressed_into_a_wall_goes_no_deeper_and_leaves_freely() {
    let wall = vec![Shape::Box { min: [1.0, -5.0], max: [2.0, 5.0] }];
    let o = Obstacles::new(wall, 0.2).unwrap();
    // 2 mm inside the footprint's reach of the wall
    let end = o.sweep([0.802, 0.0], [0.25, 0.1]);
    assert!((end[0] - 0.802).abs() < 1e-12 && (end[1] - 0.1).abs() < 1e-12, "{end:?}");
    assert_eq!(o.sweep([0.802, 0.0], [-0.25, 0.0]), [0.802 - 0.25, 0.0]);
}

#[test]
fn obstacles_need_a_footprint_and_a_valid_radius() {
    let mut point = Unicycle::new(vec![Primitive::new("ahead", 0.25, 0.0, 0.0)]).unwrap();
    let err = point.set_obstacles(vec![]).unwrap_err().to_string();
    assert!(err.contains("footprint"), "{err}");
    for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        assert!(Obstacles::new(vec![], bad).is_err(), "{bad}");
    }
    let err = Obstacles::new(vec![Shape::Box { min: [1.0, 0.0], max: [0.0, 1.0] }], 0.2).unwrap_err().to_string();
    assert!(err.contains("obstacle 0"), "{err}");
}

fn shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        (-2.0f64..2.0, -2.0f64..2.0, 0.05f64..1.5, 0.05f64..1.5)
            .prop_map(|(x, y, w, h)| Shape::Box { min: [x, y], max: [x + w, y + h] }),
        (-2.0f64..2.0, -2.0f64..2.0, 0.05f64..0.8).prop_map(|(x, y, r)| Shape::Circle { center: [x, y], radius: r }),
        (-2.0f64..2.0, -2.0f64..2.0, 0.2f64..1.0, 0.0f64..6.0).prop_map(|(x, y, s, a)| {
            // a triangle, counter-clockwise
            let v = |k: f64| [x + s * (a + k * 2.1).cos(), y + s * (a + k * 2.1).sin()];
            Shape::Polygon { vertices: vec![v(0.0), v(1.0), v(2.0)] }
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// The first leg stops where the brute-force march first overlaps (to
    /// its step), and no leg ends overlapping more than the start did.
    #[test]
    fn the_sweep_stops_at_the_first_contact_and_never_goes_in(
        shapes in prop::collection::vec(shape(), 1..5),
        from in (-3.0f64..3.0, -3.0f64..3.0),
        delta in (-1.5f64..1.5, -1.5f64..1.5),
    ) {
        let (from, delta, r) = ([from.0, from.1], [delta.0, delta.1], 0.2);
        let start = clearance(&shapes, from);
        prop_assume!(start > r + 1e-6); // a start clear of everything: the march's question is well posed
        let o = Obstacles::new(shapes.clone(), r).unwrap();
        let end = o.sweep(from, delta);
        prop_assert!(clearance(&shapes, end) >= r - 1e-9, "ends inside: {end:?}");
        match marched_contact(&shapes, r, from, delta) {
            None => {
                prop_assert_eq!(o.first_contact(from, delta), None);
                prop_assert_eq!(end, [from[0] + delta[0], from[1] + delta[1]]);
            }
            Some(t) => {
                // the exact contact lies within the march's last step before its first overlap
                let exact = o.first_contact(from, delta).expect("the march met an obstacle");
                prop_assert!(exact <= t + 1e-12 && exact >= t - 1e-5 - 1e-12, "exact {exact}, marched {t}");
                let touch = [from[0] + exact * delta[0], from[1] + exact * delta[1]];
                prop_assert!((clearance(&shapes, touch) - r).abs() < 1e-9, "{}", clearance(&shapes, touch));
            }
        }
    }
}
