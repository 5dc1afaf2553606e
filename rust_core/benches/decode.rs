//! Per-step cost of decoding 6 actions (hcd, rcd, decode in each mode) and of
//! predicting 6 successors with the unicycle. Run:
//! `cargo bench -p safedec-core --bench decode`.

#[path = "../tests/common/mod.rs"]
mod common;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use safedec_core::decode::{decode_into, hcd_into, rcd_into, sample_rng, Mode, Params, Selection};
use safedec_core::model::lookahead_into;
use safedec_core::model::{Primitive, Unicycle};

const Z: [f64; 6] = [1.2, -0.3, 0.4, 0.1, -1.0, 0.7];
const R: [f64; 6] = [-0.2, 0.5, 0.3, 0.3, 0.3, -0.05];

fn decoding(c: &mut Criterion) {
    let mut out = [0.0; 6];
    c.bench_function("hcd_into/6", |b| b.iter(|| hcd_into(black_box(&Z), black_box(&R), 0.0, &mut out).unwrap()));
    c.bench_function("rcd_into/6", |b| b.iter(|| rcd_into(black_box(&Z), black_box(&R), 1.0, 1.0, &mut out).unwrap()));
    let in_place = [2, 3, 4];
    let params = Params { in_place: &in_place, ..Params::default() };
    let (mut probs, mut agent) = ([0.0; 6], [0.0; 6]);
    for mode in [Mode::Unconstrained, Mode::Hcd, Mode::Rcd, Mode::Filter] {
        c.bench_function(&format!("decode_into/{mode}/greedy/6"), |b| {
            b.iter(|| decode_into(black_box(&Z), black_box(&R), mode, &params, Selection::Greedy, &mut probs, &mut agent).unwrap())
        });
        let mut rng = sample_rng(0);
        c.bench_function(&format!("decode_into/{mode}/sample/6"), |b| {
            b.iter(|| {
                decode_into(black_box(&Z), black_box(&R), mode, &params, Selection::Sample(&mut rng), &mut probs, &mut agent)
                    .unwrap()
            })
        });
    }
}

fn dynamics(c: &mut Criterion) {
    let mut actions = common::safenav_table();
    actions.push(Primitive::new("strafe_left", 0.0, 0.25, 0.0));
    let model = Unicycle::new(actions).unwrap();
    let mut out = [0.0; 18];
    c.bench_function("unicycle_predict/6", |b| b.iter(|| model.predict(black_box(&[0.4, -1.2, 0.7]), &mut out).unwrap()));

    // the footprint among a home's worth of obstacles (30 boxes on a 6 x 5 grid of rooms, one 0.1 m
    // from the base, which a move meets and slides along, under SafeNav's contact friction), against
    // the plain model above
    let mut walled = model.clone().with_footprint(0.2).unwrap().with_friction(0.2).unwrap();
    let boxes = (0..30)
        .map(|k| {
            let (x, y) = (f64::from(k % 6) - 2.0, f64::from(k / 6) - 2.0);
            safedec_core::geometry::Shape::Box { min: [x + 0.1, y + 0.1], max: [x + 0.4, y + 0.3] }
        })
        .collect();
    walled.set_obstacles(boxes).unwrap();
    c.bench_function("unicycle_predict/6/footprint_30_obstacles", |b| {
        b.iter(|| walled.predict(black_box(&[-0.4, -1.2, 0.0]), &mut out).unwrap())
    });

    // search overhead of a 3-step lookahead over 6 actions (a trivial score,
    // so this excludes the monitor's cost); a wall at x = 1 prunes some paths
    let wall = |seqs: &[f64], k: usize, r: &mut [f64]| -> safedec_core::Result<()> {
        for (m, out) in r.iter_mut().enumerate() {
            *out = 1.0 - seqs[(m * k + k - 1) * 3];
        }
        Ok(())
    };
    let mut r = [0.0; 6];
    c.bench_function("lookahead_into/6/H=3", |b| {
        b.iter(|| lookahead_into(&model, black_box(&[0.4, -1.2, 0.0]), 3, 0.0, wall, &mut r).unwrap())
    });
}

criterion_group!(benches, decoding, dynamics);
criterion_main!(benches);
