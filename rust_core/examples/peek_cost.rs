//! Runs one kind of peek many times on the setting of `benches/monitor.rs`
//! (the paper's specs, 8 regions, a prefix of 1,000 states, 6 candidates),
//! for counting instructions, which the shared machine's noise leaves
//! alone (wall-clock ratios come from the criterion bench):
//!
//! ```text
//! cargo build --release -p safedec-core --example peek_cost
//! valgrind --tool=callgrind --callgrind-out-file=/dev/null \
//!     target/release/examples/peek_cost ordered both 2000
//! ```
//! The instructions per peek are the difference between runs with two
//! iteration counts, divided by their difference (the setup cancels).
//! Kinds: `peek` (the point peek), `both` (`peek_bounds`), `upper`, `lower`;
//! `ratio` prints the wall-clock ratios of `both` and `upper` to `peek`,
//! interleaved in rounds of 200 peeks (the median over `iterations` rounds):
//! `target/release/examples/peek_cost no_return ratio 500`.
//! A fourth argument `ranges` declares `x` in [0, 12], `y` in [0, 6].

use std::hint::black_box;
use std::sync::Arc;

#[path = "../benches/scenario/mod.rs"]
mod scenario;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (name, kind, iterations) = (&args[1], args[2].as_str(), args[3].parse::<usize>().unwrap());
    let ranges = args.get(4).is_some_and(|a| a == "ranges");
    let mut spec = scenario::spec(name);
    if ranges {
        spec = Arc::new(spec.with_ranges(&[("x".into(), 0.0, 12.0), ("y".into(), 0.0, 6.0)]).unwrap());
    }
    let (mut monitor, cands) = scenario::primed(spec, 1000);
    let (mut lower, mut upper) = ([0.0; 6], [0.0; 6]);
    if kind == "ratio" {
        // Wall-clock ratio of peek_bounds (and the upper side alone) to peek,
        // interleaved in short rounds so that the load of a shared machine
        // hits both alike; the median over rounds.
        let time = |f: &mut dyn FnMut()| {
            let start = std::time::Instant::now();
            for _ in 0..200 {
                f();
            }
            start.elapsed().as_secs_f64()
        };
        let (mut both, mut up) = (Vec::new(), Vec::new());
        for _ in 0..iterations {
            let p = time(&mut || monitor.peek(black_box(&cands), &mut upper).unwrap());
            let b = time(&mut || monitor.peek_bounds(black_box(&cands), &mut lower, &mut upper).unwrap());
            let u = time(&mut || monitor.peek_sequences_bound(black_box(&cands), 1, true, &mut upper).unwrap());
            both.push(b / p);
            up.push(u / p);
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        println!("{name}{} both/peek {:.2} upper/peek {:.2}", if ranges { " (ranges)" } else { "" }, median(&mut both), median(&mut up));
        return;
    }
    for _ in 0..iterations {
        match kind {
            "peek" => monitor.peek(black_box(&cands), &mut upper).unwrap(),
            "both" => monitor.peek_bounds(black_box(&cands), &mut lower, &mut upper).unwrap(),
            "upper" => monitor.peek_sequences_bound(black_box(&cands), 1, true, &mut upper).unwrap(),
            "lower" => monitor.peek_sequences_bound(black_box(&cands), 1, false, &mut lower).unwrap(),
            _ => panic!("kind: peek | both | upper | lower"),
        }
        black_box((lower[0], upper[0]));
    }
}
