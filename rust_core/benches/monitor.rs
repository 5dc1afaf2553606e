//! `Monitor::peek` of 6 candidates on the paper's four specs with 8 regions,
//! after prefixes of 100, 1,000 and 10,000 states (the budget: under 1 µs,
//! 10,000 within 1.3x of 100), plus `push` and offline re-evaluation of the
//! prefix as the baseline a monitor without peek would pay.
//!
//! `cargo bench -p safedec-core --bench monitor`

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion};
use safedec_core::geometry::Regions;
use safedec_core::stl::{Monitor, Spec, DEFAULT_VARIABLES};

mod scenario;
use scenario::{candidates, primed, spec, trajectory};

fn bench_peek(c: &mut Criterion) {
    let mut group = c.benchmark_group("peek6");
    for name in ["avoid", "ordered", "no_return", "geofence", "bounded_response"] {
        for len in [100usize, 1_000, 10_000] {
            let (mut monitor, cands) = primed(spec(name), len);
            let mut out = [0.0; 6];
            group.bench_with_input(BenchmarkId::new(name, len), &len, |b, _| {
                b.iter(|| {
                    monitor.peek(black_box(&cands), &mut out).unwrap();
                    black_box(out[0])
                })
            });
        }
    }
    group.finish();
}

/// The robust satisfaction interval over the same candidates (the shield's
/// default rule reads its upper side), also with declared variable ranges:
/// compare with `peek6` in the same run (issue 11's budget: at most 2x).
fn bench_peek_bounds(c: &mut Criterion) {
    let mut group = c.benchmark_group("peek6_bounds");
    for name in ["avoid", "ordered", "no_return", "geofence", "bounded_response"] {
        for len in [100usize, 1_000, 10_000] {
            let (mut monitor, cands) = primed(spec(name), len);
            let (mut lower, mut upper) = ([0.0; 6], [0.0; 6]);
            // the point peek again, next to the intervals: on a shared machine the
            // load drifts between groups, so ratios are read within this group
            group.bench_with_input(BenchmarkId::new(format!("{name}/peek"), len), &len, |b, _| {
                b.iter(|| {
                    monitor.peek(black_box(&cands), &mut upper).unwrap();
                    black_box(upper[0])
                })
            });
            group.bench_with_input(BenchmarkId::new(format!("{name}/both"), len), &len, |b, _| {
                b.iter(|| {
                    monitor.peek_bounds(black_box(&cands), &mut lower, &mut upper).unwrap();
                    black_box(upper[0])
                })
            });
            // the side the shield's default rule reads
            group.bench_with_input(BenchmarkId::new(format!("{name}/upper"), len), &len, |b, _| {
                b.iter(|| {
                    monitor.peek_sequences_bound(black_box(&cands), 1, true, &mut upper).unwrap();
                    black_box(upper[0])
                })
            });
            // declared ranges (the arena's box) change the constants, not the work
            let ranges = [("x".to_string(), 0.0, 12.0), ("y".to_string(), 0.0, 6.0)];
            let (mut ranged, _) = primed(Arc::new(monitor.spec().with_ranges(&ranges).unwrap()), len);
            group.bench_with_input(BenchmarkId::new(format!("{name}/both_ranges"), len), &len, |b, _| {
                b.iter(|| {
                    ranged.peek_bounds(black_box(&cands), &mut lower, &mut upper).unwrap();
                    black_box(upper[0])
                })
            });
        }
    }
    group.finish();
}

fn bench_push(c: &mut Criterion) {
    let mut group = c.benchmark_group("push");
    for name in ["avoid", "no_return"] {
        for len in [100usize, 10_000] {
            let spec = spec(name);
            let trace = trajectory(len + 2);
            let mut monitor = Monitor::new(spec);
            for s in trace[..len * 3].chunks(3) {
                monitor.push(s).unwrap();
            }
            let (warm, next) = (trace[len * 3..len * 3 + 3].to_vec(), trace[len * 3 + 3..].to_vec());
            // A clone starts with empty scratch buffers; one push outside the
            // timing makes the measured push the steady-state one a stepping
            // environment pays.
            let warmed = || {
                let mut m = monitor.clone();
                m.push(&warm).unwrap();
                m
            };
            group.bench_with_input(BenchmarkId::new(name, len), &len, |b, _| {
                b.iter_batched_ref(warmed, |m| black_box(m.push(&next).unwrap()), BatchSize::SmallInput)
            });
        }
    }
    group.finish();
}

fn bench_offline_baseline(c: &mut Criterion) {
    // What peek replaces: re-evaluating prefix + candidate offline, per candidate.
    let mut group = c.benchmark_group("offline_prefix_plus_candidate");
    for len in [100usize, 1_000] {
        let spec = spec("avoid");
        let mut trace = trajectory(len);
        trace.extend_from_slice(&candidates(&trace[trace.len() - 3..])[..3]);
        group.bench_with_input(BenchmarkId::new("avoid", len), &len, |b, _| {
            b.iter(|| black_box(spec.robustness(black_box(&trace)).unwrap()))
        });
    }
    group.finish();
}

fn bench_offline_window_width(c: &mut Criterion) {
    // Streaming windows: offline cost does not grow with the window width.
    let mut group = c.benchmark_group("offline_window_width");
    let vars: Vec<String> = DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect();
    let trace = trajectory(20_000);
    for width in [10u64, 100, 1_000, 10_000] {
        let text = format!("G ((x > 2) U[0,{width}] (y > 2)) and F[0,{width}] (x < 0) and H[0,{width}] (y > -2)");
        let spec = Spec::parse(&text, &vars, Regions::new()).unwrap();
        group.bench_with_input(BenchmarkId::new("T=20000", width), &width, |b, _| {
            b.iter(|| black_box(spec.robustness_trace(black_box(&trace)).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_peek, bench_peek_bounds, bench_push, bench_offline_baseline, bench_offline_window_width);
criterion_main!(benches);
