//! The unicycle's footprint among obstacles (`model::contact`), against
//! brute-force marches of the footprint written here from the regions'
//! distances (the first contact; the whole sweep by Moreau's catching-up
//! scheme), and against slides worked out by hand.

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

/// The sweep by the catching-up scheme: `n` steps of `delta / n`, each
/// followed by pushing the centre back out of every obstacle it entered
/// (along the distance's numerical gradient) and, under friction `mu`,
/// taking `mu` times each push off the step's motion along the surface.
fn marched_sweep(shapes: &[Shape], r: f64, mu: f64, from: [f64; 2], delta: [f64; 2], n: usize) -> [f64; 2] {
    let regions: Vec<Region> = shapes.iter().map(|s| Region::new("o", s.clone()).unwrap()).collect();
    let step = [delta[0] / n as f64, delta[1] / n as f64];
    let mut x = from;
    for _ in 0..n {
        let mut y = [x[0] + step[0], x[1] + step[1]];
        for _ in 0..4 {
            let mut pushed = false;
            for g in &regions {
                let dist = g.distance(y[0], y[1]);
                if dist >= r || dist == 0.0 {
                    continue;
                }
                let h = 1e-7;
                let grad = [
                    (g.distance(y[0] + h, y[1]) - g.distance(y[0] - h, y[1])) / (2.0 * h),
                    (g.distance(y[0], y[1] + h) - g.distance(y[0], y[1] - h)) / (2.0 * h),
                ];
                let norm = grad[0].hypot(grad[1]);
                let nrm = [grad[0] / norm, grad[1] / norm];
                let push = r - dist;
                y = [y[0] + push * nrm[0], y[1] + push * nrm[1]];
                let moved = [y[0] - x[0], y[1] - x[1]];
                let normal_part = moved[0] * nrm[0] + moved[1] * nrm[1];
                let tangential = [moved[0] - normal_part * nrm[0], moved[1] - normal_part * nrm[1]];
                let len = tangential[0].hypot(tangential[1]);
                if mu > 0.0 && len > 0.0 {
                    let cut = (mu * push / len).min(1.0);
                    y = [y[0] - cut * tangential[0], y[1] - cut * tangential[1]];
                }
                pushed = true;
            }
            if !pushed {
                break;
            }
        }
        x = y;
    }
    x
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
    let o = Obstacles::new(post.clone(), 0.2).unwrap();
    // aimed 0.1 off the post's centre line, the base meets it and is carried round its side; the push
    // fades as it comes round, so it ends on the post's grown circle short of leaving it
    let (from, delta) = ([0.0, 0.1], [1.0, 0.0]);
    let end = o.sweep(from, delta);
    assert!(((end[0] - 1.0).hypot(end[1]) - 0.5).abs() < 1e-12, "{end:?} is not on the grown post");
    let marched = marched_sweep(&post, 0.2, 0.0, from, delta, 200_000);
    assert!((end[0] - marched[0]).hypot(end[1] - marched[1]) < 1e-4, "{end:?} vs marched {marched:?}");
    // with twice the way it comes round and leaves along the push: at y = 0.5, heading +x
    let end = o.sweep(from, [2.0, 0.0]);
    let marched = marched_sweep(&post, 0.2, 0.0, from, [2.0, 0.0], 200_000);
    assert!((end[1] - 0.5).abs() < 1e-12 && end[0] > 1.0, "{end:?}");
    assert!((end[0] - marched[0]).hypot(end[1] - marched[1]) < 1e-4, "{end:?} vs marched {marched:?}");
}

#[test]
fn a_box_corner_is_rounded_and_friction_shortens_the_slide() {
    // a base sliding down a wall's face at 45 degrees comes round the wall's end
    let wall = vec![Shape::Box { min: [1.0, -1.0], max: [1.2, 0.0] }];
    let from = [0.75, -0.3];
    for (mu, name) in [(0.0, "frictionless"), (0.3, "mu 0.3")] {
        let o = Obstacles::new(wall.clone(), 0.2).unwrap().with_friction(mu).unwrap();
        let end = o.sweep(from, [0.5, 0.5]);
        let marched = marched_sweep(&wall, 0.2, mu, from, [0.5, 0.5], 200_000);
        assert!((end[0] - marched[0]).hypot(end[1] - marched[1]) < 1e-4, "{name}: {end:?} vs marched {marched:?}");
    }
    // on the face: 0.05 to the wall at 0.5 per unit time, then 0.9 of the time sliding at 0.5 (1 - mu)
    let o = Obstacles::new(wall.clone(), 0.2).unwrap().with_friction(0.5).unwrap();
    let end = o.sweep([0.75, -0.9], [0.5, 0.5]);
    assert!((end[0] - 0.8).abs() < 1e-12 && (end[1] - (-0.9 + 0.05 + 0.9 * 0.25)).abs() < 1e-12, "{end:?}");
    // a push within the friction cone (mu >= the tangent of its angle to the normal) is held
    let held = Obstacles::new(wall, 0.2).unwrap().with_friction(1.5).unwrap();
    let end = held.sweep([0.75, -0.9], [0.5, 0.5]);
    assert!((end[0] - 0.8).abs() < 1e-12 && (end[1] + 0.85).abs() < 1e-12, "{end:?}");
    assert!(Obstacles::new(vec![], 0.2).unwrap().with_friction(-0.1).is_err());
    assert!(Obstacles::new(vec![], 0.2).unwrap().with_friction(f64::NAN).is_err());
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

fn bounds(shape: &Shape) -> [f64; 4] {
    match shape {
        Shape::Box { min, max } => [min[0], min[1], max[0], max[1]],
        Shape::Circle { center, radius } => [center[0] - radius, center[1] - radius, center[0] + radius, center[1] + radius],
        Shape::Polygon { vertices } => vertices.iter().fold([f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
            |b, v| [b[0].min(v[0]), b[1].min(v[1]), b[2].max(v[0]), b[3].max(v[1])]),
    }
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

    /// The whole sweep, with and without friction, ends where the catching-up
    /// march ends (to the march's resolution). The base is aimed at the first
    /// obstacle from up to 1.6 away, so that most sweeps touch and slide.
    #[test]
    fn the_sweep_ends_where_the_catching_up_march_does(
        shapes in prop::collection::vec(shape(), 1..4),
        start in (0.6f64..1.6, 0.0f64..6.3),
        aim in (-0.6f64..0.6, -0.6f64..0.6),
        reach in 0.3f64..1.6,
        rough in prop::bool::ANY,
    ) {
        let r = 0.2;
        let [x0, y0, x1, y1] = bounds(&shapes[0]);
        let centre = [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
        let from = [centre[0] + start.0 * start.1.cos(), centre[1] + start.0 * start.1.sin()];
        let delta = [reach * (centre[0] + aim.0 - from[0]), reach * (centre[1] + aim.1 - from[1])];
        let mu = if rough { 0.2 } else { 0.0 };
        prop_assume!(clearance(&shapes, from) > r + 1e-6);
        let o = Obstacles::new(shapes.clone(), r).unwrap().with_friction(mu).unwrap();
        let end = o.sweep(from, delta);
        let marched = marched_sweep(&shapes, r, mu, from, delta, 50_000);
        prop_assert!((end[0] - marched[0]).hypot(end[1] - marched[1]) < 2e-3, "sweep {end:?}, marched {marched:?}");
    }
}
