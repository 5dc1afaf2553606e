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

use safedec_core::geometry::{Regions, Shape};
use safedec_core::stl::{Monitor, NamedSpec, Spec, DEFAULT_VARIABLES};

fn regions() -> Regions {
    let mut r = Regions::new();
    for i in 0..8 {
        let (cx, cy) = (3.0 * (i % 4) as f64, 3.0 * (i / 4) as f64);
        let shape = match i % 3 {
            0 => Shape::Box { min: [cx - 0.5, cy - 0.5], max: [cx + 0.5, cy + 0.5] },
            1 => Shape::Circle { center: [cx, cy], radius: 0.6 },
            _ => Shape::Polygon { vertices: vec![[cx - 0.6, cy - 0.4], [cx + 0.6, cy - 0.4], [cx + 0.2, cy + 0.6], [cx - 0.3, cy + 0.5]] },
        };
        r.insert(&format!("R{i}"), shape).unwrap();
    }
    r
}

fn spec(name: &str) -> Spec {
    let vars: Vec<String> = DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect();
    if name == "bounded_response" {
        return Spec::parse("G (in(R0) -> F[0,20] not in(R0))", &vars, regions()).unwrap();
    }
    let roles: Vec<(String, Vec<String>)> = match name {
        "ordered" => vec![("first".into(), vec!["R1".into()]), ("avoid".into(), vec!["R2".into()])],
        "no_return" => vec![("region".into(), vec!["R0".into()])],
        _ => vec![],
    };
    let text = NamedSpec::from_roles(name, &regions(), &roles).unwrap().text();
    Spec::parse(&text, &vars, regions()).unwrap()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (name, kind, iterations) = (&args[1], args[2].as_str(), args[3].parse::<usize>().unwrap());
    let ranges = args.get(4).is_some_and(|a| a == "ranges");
    let mut spec = spec(name);
    if ranges {
        spec = spec.with_ranges(&[("x".into(), 0.0, 12.0), ("y".into(), 0.0, 6.0)]).unwrap();
    }
    let n = 1000;
    let trace: Vec<f64> = (0..n)
        .flat_map(|i| {
            let t = (n - 1 - i) as f64 * 0.05;
            [4.5 + 4.0 * (0.7 * t).sin(), 1.5 + 2.0 * (0.3 * t).cos(), t % std::f64::consts::TAU]
        })
        .collect();
    let mut monitor = Monitor::new(Arc::new(spec));
    for s in trace.chunks(3) {
        monitor.push(s).unwrap();
    }
    let last = &trace[trace.len() - 3..];
    let (x, y, th) = (last[0], last[1], last[2]);
    let step = |f: f64, turn: f64| [x + f * th.cos(), y + f * th.sin(), th + turn];
    let cands = [step(0.25, 0.0), step(-0.25, 0.0), step(0.0, 0.52), step(0.0, -0.52), step(0.0, 0.0), step(0.1, 0.0)].concat();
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
