//! Which specs the monitor runs in constant time per step (issue 19, items
//! 5 and 8): `is_incremental` against the work the monitor actually does
//! as the trace doubles, and the linear-cost analysis's culprit and rewrite.

use std::sync::Arc;

use safedec_core::geometry::Regions;
use safedec_core::stl::{linear_cost, Monitor, Spec, MAX_INCREMENTAL_WINDOW};
use safedec_core::work::measure;

fn spec(text: &str) -> Spec {
    let vars: Vec<String> = ["x", "y"].iter().map(|s| s.to_string()).collect();
    Spec::parse(text, &vars, Regions::new()).unwrap_or_else(|e| panic!("{text}: {e}"))
}

/// The steps one push and one 2-candidate peek take after `n` pushes.
fn steps_per_step_after(text: &str, n: usize) -> u64 {
    let mut m = Monitor::new(Arc::new(spec(text)));
    let sample = |k: usize| [((k * 7919) % 13) as f64 - 6.0, ((k * 104729) % 11) as f64 - 5.0];
    for k in 0..n {
        m.push(&sample(k)).unwrap();
    }
    let mut out = [0.0; 2];
    let candidates = [sample(n), sample(n + 1)].concat();
    measure(|| {
        m.peek(&candidates, &mut out).unwrap();
        m.push(&sample(n)).unwrap();
    })
    .1
}

/// `is_incremental` says whether the work of a step stays the same as the
/// trace doubles: true for bounded windows, false for unbounded nested
/// ones and for windows far longer than any trace here (the 10^12-step
/// window of issue 19, item 5, was reported incremental).
#[test]
fn is_incremental_says_whether_the_work_per_step_grows_with_the_trace() {
    let specs = [
        "G (x > 0)",
        "G (x > 0 -> F[0,20] y > 0)",
        "(x > 0) U[60,70] (X y > 0)",
        "G (y > 0 or H x > 0)",
        "G (x > 0 -> F y > 0)",
        "F G x > 0",
        "G (x > 0 -> F[0,1000000000000] y > 10)",
        "G (H[0,1000000000000] x > 0)",
        "G (x > 0 -> F[0,20000] y > 0)",
    ];
    for text in specs {
        let incremental = Monitor::new(Arc::new(spec(text))).is_incremental();
        let (a, b) = (steps_per_step_after(text, 500), steps_per_step_after(text, 1000));
        let flat = b <= a + a / 20;
        assert_eq!(incremental, flat, "{text}: is_incremental {incremental}, steps per step {a} -> {b} as the trace doubles");
        assert_eq!(incremental, linear_cost(&spec(text)).is_none(), "{text}");
    }
}

#[test]
fn the_window_limit_is_where_incremental_ends() {
    let at = format!("G (x > 0 -> F[0,{MAX_INCREMENTAL_WINDOW}] y > 0)");
    let over = format!("G (x > 0 -> F[0,{}] y > 0)", MAX_INCREMENTAL_WINDOW + 1);
    assert!(Monitor::new(Arc::new(spec(&at))).is_incremental());
    assert!(!Monitor::new(Arc::new(spec(&over))).is_incremental());
}

#[test]
fn the_warning_names_the_culprit_and_a_rewrite_that_is_incremental() {
    for (text, culprit, rewrite) in [
        ("G (x > 0 -> F y > 0)", "F (y > 0)", "G (x > 0 -> F[0,100] (y > 0))"),
        ("F G x > 0", "G (x > 0)", "F G[0,100] (x > 0)"),
        ("(F x > 0) U y > 0", "F (x > 0)", "(F[0,100] (x > 0)) U (y > 0)"),
        ("G (x > 0 -> F[0,1000000000000] y > 10)", "F[0,1000000000000] (y > 10)", "G (x > 0 -> F[0,100] (y > 10))"),
        ("G (x > 0 -> F[5,inf) y > 0)", "F[5,inf) (y > 0)", "G (x > 0 -> F[5,105] (y > 0))"),
    ] {
        let found = linear_cost(&spec(text)).unwrap_or_else(|| panic!("{text} is linear"));
        let printed = |t: &str| spec(t).to_text();
        assert_eq!(found.culprit, printed(culprit), "{text}");
        let got = found.rewrite.clone().unwrap_or_else(|| panic!("{text}: no rewrite"));
        assert_eq!(got, printed(rewrite), "{text}");
        assert!(Monitor::new(Arc::new(spec(&got))).is_incremental(), "{got}");
        let message = found.message();
        assert!(message.contains(&found.culprit) && message.contains(&got), "{message}");
    }
    // no_return's nested unbounded G is handled by the monitor: nothing to warn about
    let vars: Vec<String> = ["x", "y", "theta"].iter().map(|s| s.to_string()).collect();
    let mut regions = Regions::new();
    regions.insert("R0", safedec_core::geometry::Shape::Circle { center: [0.0, 0.0], radius: 1.0 }).unwrap();
    let no_return = Spec::parse("G (in(R0) -> G (not in(R0) -> G not in(R0)))", &vars, regions).unwrap();
    assert!(linear_cost(&no_return).is_none());
    // only the operators that need a bound get one: the nested G of the
    // second conjunct stays unbounded
    let mixed = linear_cost(&spec("G (x > 0 -> F y > 0) and G (y > 0 -> G x > 0)")).unwrap();
    assert_eq!(mixed.others, 0);
    assert_eq!(mixed.rewrite.unwrap(), spec("G (x > 0 -> F[0,100] y > 0) and G (y > 0 -> G x > 0)").to_text());
}
