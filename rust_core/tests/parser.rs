//! Parser errors, precedence, and a no-panic fuzz over random and mutated text.
//!
//! The fuzz runs `SAFEDEC_FUZZ_CASES` inputs (default 20,000; the issue's
//! 10^6 run is `SAFEDEC_FUZZ_CASES=1000000 cargo test --release -p
//! safedec-core --test parser fuzz`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safedec_core::geometry::{Regions, Shape};
use safedec_core::stl::{printer::print, Spec};
use safedec_core::Error;

fn vars() -> Vec<String> {
    ["x", "y", "theta"].iter().map(|s| s.to_string()).collect()
}

fn regions() -> Regions {
    let mut r = Regions::new();
    r.insert("hazard0", Shape::Circle { center: [0.0, 0.0], radius: 1.0 }).unwrap();
    r.insert("dock", Shape::Box { min: [2.0, 2.0], max: [3.0, 3.0] }).unwrap();
    r
}

fn parse(text: &str) -> Result<Spec, Error> {
    Spec::parse(text, &vars(), regions())
}

fn text_of(text: &str) -> String {
    parse(text).unwrap().to_text()
}

#[test]
fn every_spelling_of_the_table_parses() {
    for text in [
        "x > 1.5", "y <= theta + 2", "abs(theta) < 0.3", "in(hazard0)", "dist(dock) < 0.5", "true", "false",
        "not in(hazard0)", "!in(hazard0)", "x > 0 and y > 0", "x > 0 & y > 0", "x > 0 && y > 0",
        "x > 0 or y > 0", "x > 0 | y > 0", "x > 0 || y > 0", "x > 0 implies y > 0", "x > 0 -> y > 0",
        "x > 0 iff y > 0", "x > 0 <-> y > 0", "always x > 0", "G x > 0", "eventually x > 0", "F x > 0",
        "x > 0 until y > 0", "x > 0 U y > 0", "x > 0 unless y > 0", "x > 0 W y > 0", "next x > 0", "X x > 0",
        "historically x > 0", "H x > 0", "once x > 0", "O x > 0", "x > 0 since y > 0", "x > 0 S y > 0",
        "prev x > 0", "Y x > 0", "G[2,10] x > 0", "F[0,inf) x > 0", "F[0:5] x > 0", "x > 1e-3", "x > 2.5E+2",
        "x > .5", "-x > -1", "x * 2 / 4 - 1 + y > 0", "G (in(dock) -> F[0,20] !in(dock))",
        "# a comment\nG (x > 0)",
    ] {
        parse(text).unwrap_or_else(|e| panic!("`{text}` failed: {e}"));
    }
}

#[test]
fn precedence_follows_rtamt_for_formulas() {
    assert_eq!(text_of("G x > 0 and y > 0"), "G (x > 0) and y > 0");
    assert_eq!(text_of("not x > 0 and y > 0"), "not (x > 0) and y > 0");
    assert_eq!(text_of("x > 0 and y > 0 U theta > 0"), "x > 0 and (y > 0 U theta > 0)");
    assert_eq!(text_of("x > 0 U y > 0 U theta > 0"), "x > 0 U y > 0 U theta > 0");
    assert_eq!(parse("x > 0 U y > 0 U theta > 0").unwrap(), parse("(x > 0 U y > 0) U theta > 0").unwrap());
    assert_eq!(parse("x > 0 -> y > 0 -> theta > 0").unwrap(), parse("(x > 0 -> y > 0) -> theta > 0").unwrap());
    assert_eq!(parse("x > 0 or y > 0 and theta > 0").unwrap(), parse("x > 0 or (y > 0 and theta > 0)").unwrap());
    assert_eq!(parse("x > 0 S y > 0 U theta > 0").unwrap(), parse("x > 0 S (y > 0 U theta > 0)").unwrap());
    // Arithmetic is conventional (rtamt reads a - b + c as a - (b + c)).
    assert_eq!(parse("x - y + theta > 0").unwrap(), parse("(x - y) + theta > 0").unwrap());
    assert_eq!(text_of("(x - y) + theta > 0"), "x - y + theta > 0");
    assert_eq!(text_of("x - (y + theta) > 0"), "x - (y + theta) > 0");
}

fn message(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn syntax_errors_point_at_the_offending_text() {
    let err = parse("G (x > 0) and and y > 1").unwrap_err();
    let Error::Syntax { at, excerpt, .. } = &err else { panic!("{err:?}") };
    assert_eq!((at.line, at.column), (1, 15));
    assert_eq!(excerpt, "  G (x > 0) and and y > 1\n                ^");
    let err = parse("G (x > 0\n  and y > 1").unwrap_err();
    assert!(err.to_string().contains("line 2, column 12"), "{err}");
    assert!(message("").contains("empty"));
    assert!(message("x > 0 )").contains("after a complete formula"));
    assert!(message("1 < x < 2").contains("do not chain"));
    assert!(message("x = 1").contains("compare with"));
    assert!(message("x").contains("a term alone is not a formula"));
    assert!(message("2x > 1").contains("operator between"));
    assert!(message("x > 1e999").contains("too large"));
}

#[test]
fn unknown_names_list_the_known_ones() {
    let err = parse("G (speed < 2)").unwrap_err();
    assert!(matches!(err, Error::UnknownVariable { .. }));
    assert!(err.to_string().contains("`x`, `y`, `theta`"), "{err}");
    let err = parse("G not in(hazard9)").unwrap_err();
    assert!(matches!(err, Error::UnknownRegion { .. }));
    assert!(err.to_string().contains("`hazard0`, `dock`"), "{err}");
    let err = Spec::parse("in(R)", &vars(), Regions::new()).unwrap_err();
    assert!(err.to_string().contains("none (give them with regions="), "{err}");
}

#[test]
fn bad_intervals_say_why() {
    assert!(matches!(parse("G[5,2] x > 0").unwrap_err(), Error::Interval { .. }));
    assert!(message("G[5,2] x > 0").contains("inverted"));
    assert!(message("G[0,5) x > 0").contains("half-open"));
    assert!(message("G[0.5,2] x > 0").contains("whole"));
    assert!(message("G[-1,2] x > 0").contains("negative"));
    assert!(message("G[0,1e20] x > 0").contains("inf"));
}

#[test]
fn regions_need_x_and_y() {
    let err = Spec::parse("in(hazard0)", &["a".to_string()], regions()).unwrap_err();
    assert!(err.to_string().contains("`x` and `y`"), "{err}");
}

const PIECES: &[&str] = &[
    "x", "y", "theta", "1", "2.5", "1e3", "-", "+", "*", "/", "<", "<=", ">", ">=", "(", ")", "[", "]", ",", ":",
    "inf", "G", "F", "U", "W", "X", "H", "O", "S", "Y", "not", "!", "and", "&", "or", "|", "->", "<->", "abs(",
    "in(", "dist(", "hazard0", "dock", "true", "false", " ", "\n", "#", "=", "é", "\u{0}", "0.", ".", "e", "[0,inf)",
];

const SEEDS: &[&str] = &[
    "G (in(dock) -> F[0,20] !in(dock))",
    "G (not in(hazard0)) or (not in(hazard0) U in(dock))",
    "(x > 0 U[1,3] y < 2) S[0,inf) abs(theta) <= 0.3",
    "H[2,5] (x * 2 - y / 3 > -1e-2) <-> O dist(dock) < 1",
];

fn random_input(rng: &mut ChaCha8Rng) -> String {
    if rng.random_bool(0.5) {
        let len = rng.random_range(0..24);
        (0..len).map(|_| PIECES[rng.random_range(0..PIECES.len())]).collect()
    } else {
        let mut chars: Vec<char> = SEEDS[rng.random_range(0..SEEDS.len())].chars().collect();
        for _ in 0..rng.random_range(1..5) {
            let at = rng.random_range(0..=chars.len());
            match rng.random_range(0..3) {
                0 if at < chars.len() => {
                    chars.remove(at);
                }
                1 => {
                    let piece = PIECES[rng.random_range(0..PIECES.len())];
                    for (k, c) in piece.chars().enumerate() {
                        chars.insert(at + k, c);
                    }
                }
                _ if at < chars.len() => chars[at] = char::from(rng.random_range(32u8..127)),
                _ => {}
            }
        }
        chars.into_iter().collect()
    }
}

#[test]
fn fuzz_parser_never_panics_and_accepted_text_round_trips() {
    let cases: usize = std::env::var("SAFEDEC_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut accepted = 0;
    for _ in 0..cases {
        let text = random_input(&mut rng);
        if let Ok(spec) = parse(&text) {
            accepted += 1;
            let printed = spec.to_text();
            let again = parse(&printed).unwrap_or_else(|e| panic!("`{text}` printed as `{printed}` fails: {e}"));
            assert_eq!(again.formula(), spec.formula(), "`{text}` -> `{printed}`");
            assert_eq!(print(again.formula(), &vars(), regions().names()), printed);
        }
    }
    // The mutations must exercise both outcomes for the fuzz to mean anything.
    assert!(accepted > cases / 50 && accepted < cases, "accepted {accepted} of {cases}");
}

#[test]
fn deep_nesting_is_an_error_not_a_stack_overflow() {
    let text = format!("{}x > 0{}", "(".repeat(5000), ")".repeat(5000));
    assert!(message(&text).contains("nests deeper"));
    let text = format!("{}x > 0", "not ".repeat(5000));
    assert!(message(&text).contains("nests deeper"));
    let text = format!("{}1 > 0", "-".repeat(5000));
    assert!(message(&text).contains("nests deeper"));
}

/// Runs `f` in a thread with a 512 KiB stack (the default for secondary
/// threads on macOS), so a recursion that user input can drive deep shows
/// up as a crash here. Unoptimised builds have frames several times larger,
/// so they get 4 MiB; the Python tests check 512 KiB on the release build.
fn on_small_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    let size = if cfg!(debug_assertions) { 4 << 20 } else { 512 << 10 };
    std::thread::Builder::new().stack_size(size).spawn(f).unwrap().join().unwrap()
}

/// The largest `n` for which `shape(n)` parses (`shape` grows with `n`).
fn deepest(shape: impl Fn(usize) -> String) -> String {
    let mut n = 1;
    while parse(&shape(n + 1)).is_ok() {
        n += 1;
    }
    assert!(n > 50, "only {n} levels accepted");
    shape(n)
}

fn chain(op: &str, n: usize) -> String {
    let terms: Vec<String> = (0..n).map(|i| format!("x > {i}")).collect();
    terms.join(op)
}

#[test]
fn long_and_or_chains_work_on_a_small_stack() {
    on_small_stack(|| {
        for op in [" and ", " or ", " & ", " || "] {
            let text = format!("G ({})", chain(op, 100_000));
            let spec = parse(&text).unwrap();
            assert!(spec.formula().depth() < 30, "{op}: depth {}", spec.formula().depth());
            // Printing gives the chain back, and it parses to the same tree.
            let printed = spec.to_text();
            assert_eq!(parse(&printed).unwrap().formula(), spec.formula());
            let mut monitor = safedec_core::stl::Monitor::new(std::sync::Arc::new(spec.clone()));
            let value = monitor.push(&[0.5, 0.0, 0.0]).unwrap();
            let want = if op.contains('&') || op.contains("and") { 0.5 - 99_999.0 } else { 0.5 };
            assert_eq!(value, want);
            assert_eq!(spec.robustness(&[0.5, 0.0, 0.0]).unwrap(), want);
            assert!(safedec_core::stl::printer::print_tree(spec.formula(), &vars(), regions().names()).lines().count() > 100_000);
        }
        // A chain of temporal terms shares nothing and still compiles in linear time.
        let terms: Vec<String> = (0..100_000).map(|i| format!("F[0,{}] (x > {i})", i % 7)).collect();
        let spec = parse(&terms.join(" and ")).unwrap();
        let mut monitor = safedec_core::stl::Monitor::new(std::sync::Arc::new(spec));
        monitor.push(&[0.5, 0.0, 0.0]).unwrap();
    });
}

#[test]
fn long_chains_of_other_operators_are_a_clear_error_on_a_small_stack() {
    on_small_stack(|| {
        for op in [" U ", " W ", " S ", " -> ", " <-> "] {
            let message = message(&chain(op, 100_000));
            assert!(message.contains("nests deeper than 200 levels"), "{op}: {message}");
        }
        let sum = vec!["x"; 100_000];
        for op in [" + ", " - ", " * ", " / "] {
            let message = message(&format!("{} > 0", sum.join(op)));
            assert!(message.contains("nests deeper than 200 levels"), "{op}: {message}");
        }
    });
}

#[test]
fn the_deepest_accepted_specs_run_on_a_small_stack() {
    // Just under the limit, every walk (printing, tree, compiling, evaluating,
    // comparing, dropping) must fit in the stack.
    let deep = [
        deepest(|n| chain(" U ", n)),
        deepest(|n| chain(" -> ", n)),
        deepest(|n| format!("{} > 0", vec!["x"; n].join(" + "))),
        deepest(|n| format!("{}x > 0", "not ".repeat(n))),
        deepest(|n| format!("{}x > 0", "G[0,2] ".repeat(n))),
        deepest(|n| format!("{}x > 0{}", "(y > 0 U ".repeat(n), ")".repeat(n))),
        deepest(|n| format!("{}x{} > 0", "-(x + ".repeat(n), ")".repeat(n))),
        deepest(|n| format!("{}x > 0{}", "G (x > 0 and y > 0 or ".repeat(n), ")".repeat(n))),
    ];
    for text in deep {
        on_small_stack(move || {
            let spec = parse(&text).unwrap_or_else(|e| panic!("{e}"));
            let printed = spec.to_text();
            assert_eq!(parse(&printed).unwrap().formula(), spec.formula());
            let _ = safedec_core::stl::printer::print_tree(spec.formula(), &vars(), regions().names());
            let trace: Vec<f64> = (0..30).flat_map(|i| [i as f64 - 3.0, 1.0, 0.0]).collect();
            let offline = spec.robustness(&trace).unwrap();
            let mut monitor = safedec_core::stl::Monitor::new(std::sync::Arc::new(spec.clone()));
            let mut value = 0.0;
            for s in trace.chunks(3) {
                value = monitor.push(s).unwrap();
            }
            assert_eq!(value.to_bits(), offline.to_bits());
            let mut out = [0.0; 2];
            monitor.peek(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], &mut out).unwrap();
        });
    }
}

/// Issue 19, item 7: refusing `not(not(...))` nested 10^5 deep took a scan
/// of the rest of the spec at every level (about 100 steps a token here);
/// it takes a bounded number of steps a token, and the message quotes a
/// window around the caret, not the whole input.
#[test]
fn refusing_deep_nesting_takes_steps_linear_in_the_text_and_a_short_message() {
    use safedec_core::work::measure;
    for (open, close) in [("not(", ")"), ("(", ")"), ("abs(", ")"), ("G (", ")")] {
        let mut last = 0;
        for n in [25_000usize, 50_000, 100_000] {
            let text = format!("{}x > 0{}", open.repeat(n), close.repeat(n));
            let tokens = safedec_core::stl::lexer::tokenize(&text).unwrap().len();
            let (message, steps) = measure(|| message(&text));
            assert!(message.contains("nests deeper than 200 levels"), "{message}");
            assert!(message.len() < 600, "{} characters: {message}", message.len());
            assert!(steps <= 4 * tokens as u64, "{open}: {steps} steps for {tokens} tokens");
            assert!(last == 0 || steps <= 2 * last + 100, "{open}: doubling the spec: {last} -> {steps} steps");
            last = steps;
        }
    }
    let chain = chain(" U ", 100_000);
    assert!(message(&chain).len() < 600, "{}", message(&chain).len());
}

#[test]
fn an_excerpt_is_a_window_around_the_caret() {
    let text = format!("{} and y >> 2 and {}", chain(" and ", 30), chain(" or ", 30));
    let m = message(&text);
    let excerpt: Vec<&str> = m.lines().skip(1).collect();
    assert_eq!(excerpt.len(), 2, "{m}");
    let caret = excerpt[1].find('^').unwrap();
    assert_eq!(&excerpt[0][caret..caret + 1], ">", "the caret points at the second `>`: {m}");
    assert!(excerpt[0].starts_with("  ...") && excerpt[0].ends_with("..."), "{m}");
    assert!(excerpt[0].len() <= 2 + 3 + 2 * 40 + 1 + 3, "{m}");
    // a column far along a line is still the column in the whole text
    assert!(m.contains(&format!("column {}", text.find(">>").unwrap() + 2)), "{m}");
    // a short line is shown whole, without dots
    let m = message("x >> 1");
    assert!(m.ends_with("  x >> 1\n     ^"), "{m:?}");
    // an enormous unknown name is shortened
    let m = message(&format!("{} > 0", "q".repeat(1_000_000)));
    assert!(m.len() < 2000 && m.contains("(1000000 characters)"), "{} characters", m.len());
}

/// Issue 19, item 2: declaring n variables compared each name with every
/// one before it (32,000 took 2.7 s); a spec over every one of its
/// variables, and one over many regions, take steps linear in their number.
#[test]
fn many_variables_and_regions_take_linear_steps() {
    use safedec_core::work::measure;
    let over_variables = |n: usize| {
        let names: Vec<String> = (0..n).map(|i| format!("v{i}")).collect();
        let text = names.iter().map(|v| format!("{v} > 0")).collect::<Vec<_>>().join(" and ");
        measure(|| Spec::parse(&text, &names, Regions::new()).unwrap()).1
    };
    let over_regions = |n: usize| {
        let text = (0..n).map(|i| format!("not in(R{i})")).collect::<Vec<_>>().join(" and ");
        measure(|| {
            let mut regions = Regions::new();
            for i in 0..n {
                regions.insert(&format!("R{i}"), Shape::Circle { center: [i as f64, 0.0], radius: 0.5 }).unwrap();
            }
            Spec::parse(&text, &vars(), regions).unwrap()
        })
        .1
    };
    let kinds: [&dyn Fn(usize) -> u64; 2] = [&over_variables, &over_regions];
    for steps in kinds {
        let counts: Vec<u64> = [4_000, 8_000, 16_000].iter().map(|&n| steps(n)).collect();
        assert!(counts[0] >= 4_000, "{counts:?}");
        for w in counts.windows(2) {
            assert!(w[1] <= 2 * w[0] + 100, "doubling the names: {counts:?} steps");
        }
    }
    // a long variable list is cut in messages
    let names: Vec<String> = (0..100_000).map(|i| format!("v{i}")).collect();
    let err = Spec::parse("w > 0", &names, Regions::new()).unwrap_err().to_string();
    assert!(err.len() < 1000 && err.contains("... and 99980 more"), "{} characters: {}", err.len(), &err[..200.min(err.len())]);
}
