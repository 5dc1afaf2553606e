//! The setting the monitor benchmarks and `examples/peek_cost.rs` share:
//! the paper's specs (and a bounded response) over 8 regions, a wandering
//! trajectory and the 6 candidates of its last state.

#![allow(dead_code)] // each user takes what it needs

use std::sync::Arc;

use safedec_core::geometry::{Regions, Shape};
use safedec_core::stl::{Monitor, NamedSpec, Spec, DEFAULT_VARIABLES};

pub fn regions() -> Regions {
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

pub fn spec(name: &str) -> Arc<Spec> {
    let vars: Vec<String> = DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect();
    if name == "bounded_response" {
        // A bounded-window spec: after entering R0, leave it within 20 steps.
        return Arc::new(Spec::parse("G (in(R0) -> F[0,20] not in(R0))", &vars, regions()).unwrap());
    }
    let roles: Vec<(String, Vec<String>)> = match name {
        "ordered" => vec![("first".into(), vec!["R1".into()]), ("avoid".into(), vec!["R2".into()])],
        "no_return" => vec![("region".into(), vec!["R0".into()])],
        _ => vec![],
    };
    let text = NamedSpec::from_roles(name, &regions(), &roles).unwrap().text();
    Arc::new(Spec::parse(&text, &vars, regions()).unwrap())
}

/// A deterministic wandering trajectory over the region grid. Time runs
/// backwards from the last state, so every length ends in the same states
/// and the peeks at different prefix lengths score the same candidates.
pub fn trajectory(n: usize) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let t = (n - 1 - i) as f64 * 0.05;
            [4.5 + 4.0 * (0.7 * t).sin(), 1.5 + 2.0 * (0.3 * t).cos(), t % std::f64::consts::TAU]
        })
        .collect()
}

pub fn candidates(state: &[f64]) -> Vec<f64> {
    let (x, y, th) = (state[0], state[1], state[2]);
    let step = |f: f64, turn: f64| [x + f * th.cos(), y + f * th.sin(), th + turn];
    [step(0.25, 0.0), step(-0.25, 0.0), step(0.0, 0.52), step(0.0, -0.52), step(0.0, 0.0), step(0.1, 0.0)].concat()
}

/// A monitor over `spec` after the trajectory's `len` states, and the 6
/// candidates of its last state.
pub fn primed(spec: Arc<Spec>, len: usize) -> (Monitor, Vec<f64>) {
    let trace = trajectory(len);
    let mut monitor = Monitor::new(spec);
    for s in trace.chunks(3) {
        monitor.push(s).unwrap();
    }
    (monitor, candidates(&trace[trace.len() - 3..]))
}
