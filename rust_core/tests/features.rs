//! The spec-aware features (`features::{lidar, progress}`) against things
//! computed another way: each lidar reading against the ray's first boundary
//! crossing found by sphere tracing the region's signed distance (and, for
//! circles and boxes, in closed form), and each progress value against the
//! offline robustness of its sub-formula on the prefix and the running
//! extremes of the region's signed distance.

mod common;

use std::f64::consts::TAU;
use std::sync::Arc;

use proptest::prelude::*;
use safedec_core::features::{LidarConfig, SpecFeatures};
use safedec_core::model::Pose;
use safedec_core::stl::{NamedSpec, Spec};

fn spec(text: &str) -> Arc<Spec> {
    Arc::new(Spec::parse(text, &common::pose_variables(), common::four_regions()).unwrap())
}

fn named(name: &str, roles: &[(&str, &[&str])]) -> Arc<Spec> {
    let roles: Vec<(String, Vec<String>)> =
        roles.iter().map(|(k, v)| (k.to_string(), v.iter().map(|s| s.to_string()).collect())).collect();
    spec(&NamedSpec::from_roles(name, &common::four_regions(), &roles).unwrap().text())
}

fn features(spec: Arc<Spec>, config: LidarConfig) -> SpecFeatures {
    SpecFeatures::new(spec, Pose::new(vec![0, 1], Some(2)).unwrap(), config).unwrap()
}

/// The signed distance of region `name` (> 0 inside), the geometry's own.
fn sd(name: &str, x: f64, y: f64) -> f64 {
    let r = common::four_regions();
    r.region(r.index_of(name).unwrap()).signed_distance(x, y)
}

/// The first crossing of the boundary of `name` along `p + t * dir` (t >= 0), by sphere tracing the
/// signed distance: each step is the distance to the boundary, so no crossing is stepped over.
fn traced_crossing(name: &str, p: [f64; 2], dir: [f64; 2], max_t: f64) -> Option<f64> {
    let at = |t: f64| sd(name, p[0] + t * dir[0], p[1] + t * dir[1]);
    let inside = at(0.0) > 0.0;
    let mut t = 0.0;
    for _ in 0..100_000 {
        let d = at(t);
        if (d > 0.0) != inside || d.abs() < 1e-10 {
            return Some(t);
        }
        t += d.abs();
        if t > max_t {
            return None;
        }
    }
    None
}

/// The ray's first crossing of a circle's boundary in closed form.
fn circle_crossing(c: [f64; 2], r: f64, p: [f64; 2], dir: [f64; 2]) -> Option<f64> {
    let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
    // |p + t dir - c|^2 = r^2: t^2 + 2 b t + q = 0
    let b = dx * dir[0] + dy * dir[1];
    let q = dx * dx + dy * dy - r * r;
    let disc = b * b - q;
    if disc < 0.0 {
        return None;
    }
    let roots = [-b - disc.sqrt(), -b + disc.sqrt()];
    roots.into_iter().filter(|t| *t >= 0.0).reduce(f64::min)
}

/// The ray's first crossing of an axis-aligned box's boundary (slabs: entry from outside, exit from inside).
fn box_crossing(min: [f64; 2], max: [f64; 2], p: [f64; 2], dir: [f64; 2]) -> Option<f64> {
    let (mut enter, mut leave) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..2 {
        if dir[k] == 0.0 {
            if p[k] < min[k] || p[k] > max[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((min[k] - p[k]) / dir[k], (max[k] - p[k]) / dir[k]);
        enter = enter.max(a.min(b));
        leave = leave.min(a.max(b));
    }
    if enter > leave || leave < 0.0 {
        return None;
    }
    Some(if enter >= 0.0 { enter } else { leave })
}

fn closeness(config: &LidarConfig, d: Option<f64>) -> f64 {
    match (d, config.max_dist) {
        (None, _) => 0.0,
        (Some(d), Some(m)) => ((m - d) / m).max(0.0),
        (Some(d), None) => (-config.exp_gain * d).exp(),
    }
}

/// Ray `i`'s direction in the world frame: `TAU * i / bins` counter-clockwise from the heading.
fn ray(theta: f64, i: usize, bins: usize) -> [f64; 2] {
    let a = theta + TAU * i as f64 / bins as f64;
    [a.cos(), a.sin()]
}

/// The lidar `(2, bins)` the features give at one state (the first of an episode).
fn scan(f: &mut SpecFeatures, state: [f64; 3]) -> Vec<f64> {
    let bins = f.lidar_shape().1;
    let mut lidar = vec![f64::NAN; 2 * bins];
    let mut progress = vec![f64::NAN; f.progress_names().len()];
    f.reset();
    f.push(&state, &mut lidar, &mut progress).unwrap();
    lidar
}

/// Each channel's expected readings: per ray, the closest crossing of its regions (traced).
fn expected(channels: [&[&str]; 2], state: [f64; 3], config: &LidarConfig) -> Vec<f64> {
    let bins = config.bins;
    let max_t = config.max_dist.unwrap_or(60.0) + 1.0;
    let mut out = vec![0.0f64; 2 * bins];
    for (c, names) in channels.iter().enumerate() {
        for i in 0..bins {
            let dir = ray(state[2], i, bins);
            for name in names.iter() {
                let reading = closeness(config, traced_crossing(name, [state[0], state[1]], dir, max_t));
                out[c * bins + i] = out[c * bins + i].max(reading);
            }
        }
    }
    out
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) -> Result<(), TestCaseError> {
    prop_assert_eq!(got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        prop_assert!((g - w).abs() <= tol, "{} slot {}: lidar {} against {}", what, k, g, w);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Forbidden regions (a circle and a triangle) in channel 0, the goal box in channel 1, from
    /// anywhere around and inside them at any heading; linear and exponential closeness.
    #[test]
    fn lidar_reads_the_first_boundary_crossing(x in -4.0f64..4.0, y in -4.0f64..4.0, th in -3.2f64..3.2,
                                               bins in 1usize..24, exp in any::<bool>()) {
        let config = if exp { LidarConfig { bins, max_dist: None, exp_gain: 0.7 } }
                     else { LidarConfig { bins, max_dist: Some(3.0), exp_gain: 1.0 } };
        let mut f = features(spec("G (not in(R1) and not in(R2)) and F in(R0)"), config.clone());
        let got = scan(&mut f, [x, y, th]);
        let want = expected([&["R1", "R2"], &["R0"]], [x, y, th], &config);
        assert_close(&got, &want, 1e-7, "avoid R1, R2 / reach R0")?;
    }

    /// The closed forms for a circle and a box agree with the traced crossing (the oracle above).
    #[test]
    fn traced_crossings_match_the_closed_forms(x in -4.0f64..4.0, y in -4.0f64..4.0, a in 0.0f64..TAU) {
        let dir = [a.cos(), a.sin()];
        let p = [x, y];
        let pairs = [
            ("R1", circle_crossing([2.0, 2.0], 0.75, p, dir)),
            ("R0", box_crossing([-1.0, -1.0], [1.0, 1.0], p, dir)),
            ("R3", box_crossing([-3.0, -3.0], [3.0, 3.0], p, dir)),
        ];
        for (name, closed) in pairs {
            let traced = traced_crossing(name, p, dir, 20.0);
            match (closed, traced) {
                (Some(c), Some(t)) => prop_assert!((c - t).abs() < 1e-7, "{}: closed {} traced {}", name, c, t),
                // a ray grazing the boundary within the tracer's tolerance
                (Some(c), None) | (None, Some(c)) => prop_assert!(
                    (0..=1000).map(|k| sd(name, x + c * 1e-3 * k as f64 * dir[0], y + c * 1e-3 * k as f64 * dir[1]).abs())
                        .fold(f64::INFINITY, f64::min) < 1e-3, "{}: one crossing at {}, the other none", name, c),
                (None, None) => {}
            }
        }
    }

    /// A geofence's allowed boxes are goal regions; from inside, each ray reads where it would leave
    /// the box it stands in (R3 is the big box: from inside R0 both boxes' exits are read).
    #[test]
    fn geofence_rays_read_the_exit(x in -2.9f64..2.9, y in -2.9f64..2.9, th in -3.2f64..3.2) {
        let config = LidarConfig { bins: 16, max_dist: Some(3.0), exp_gain: 1.0 };
        let mut f = features(named("geofence", &[("allowed", &["R0", "R3"])]), config.clone());
        let got = scan(&mut f, [x, y, th]);
        for i in 0..16 {
            let dir = ray(th, i, 16);
            prop_assert_eq!(got[i], 0.0, "nothing is forbidden in a geofence (ray {})", i);
            let exits = [box_crossing([-1.0, -1.0], [1.0, 1.0], [x, y], dir), box_crossing([-3.0, -3.0], [3.0, 3.0], [x, y], dir)];
            let want = exits.iter().map(|d| closeness(&config, *d)).fold(0.0f64, f64::max);
            prop_assert!((got[16 + i] - want).abs() < 1e-9, "ray {}: {} against {}", i, got[16 + i], want);
        }
    }
}

#[test]
fn channels_follow_the_spec_polarity() {
    let config = LidarConfig { bins: 8, max_dist: Some(3.0), exp_gain: 1.0 };
    // no_return's R0 is both (in(R0) at the start, not in(R0) after leaving): both channels read it
    let at = [0.2, -0.3, 0.4];
    let mut f = features(named("no_return", &[("region", &["R0"])]), config.clone());
    let got = scan(&mut f, at);
    let r0 = expected([&["R0"], &["R0"]], at, &config);
    assert!(got.iter().zip(&r0).all(|(g, w)| (g - w).abs() < 1e-7), "{got:?} against {r0:?}");
    assert!(got.iter().all(|v| *v > 0.0), "from inside R0 every ray meets its boundary within 3 m");
    // dist(R1) < 4 is raised by nearing R1 (a goal); dist(R2) > 1 by moving away (forbidden)
    let at = [0.0, 0.0, 0.0];
    let mut f = features(spec("G (dist(R2) > 1) and F (dist(R1) < 0.5)"), config.clone());
    let want = expected([&["R2"], &["R1"]], at, &config);
    let got = scan(&mut f, at);
    assert!(got.iter().zip(&want).all(|(g, w)| (g - w).abs() < 1e-7), "{got:?} against {want:?}");
    assert!(want[..8].iter().any(|v| *v > 0.0) && want[8..].iter().any(|v| *v > 0.0), "both regions are in range");
    // a region the spec does not name is in no channel
    let mut f = features(spec("G not in(R1)"), config.clone());
    let got = scan(&mut f, [1.0, 1.0, 0.0]);
    assert!(got[8..].iter().all(|v| *v == 0.0) && got[..8].iter().any(|v| *v > 0.0));
}

#[test]
fn a_pose_without_a_heading_reads_in_the_world_frame() {
    let config = LidarConfig { bins: 4, max_dist: Some(3.0), exp_gain: 1.0 };
    let mut f = SpecFeatures::new(spec("G not in(R1)"), Pose::new(vec![0, 1], None).unwrap(), config.clone()).unwrap();
    let mut lidar = vec![0.0; 8];
    let mut progress = vec![0.0; f.progress_names().len()];
    // at (2, 0.5) below the circle, facing anywhere: ray 1 (+y) meets R1 at 2 - 0.75 - 0.5 = 0.75
    f.push(&[2.0, 0.5, 2.0], &mut lidar, &mut progress).unwrap();
    assert!((lidar[1] - (3.0 - 0.75) / 3.0).abs() < 1e-12, "{lidar:?}");
    assert_eq!([lidar[0], lidar[2], lidar[3]], [0.0, 0.0, 0.0]);
}

#[test]
fn bad_configs_are_typed_errors() {
    let pose = Pose::new(vec![0, 1], Some(2)).unwrap();
    for config in [
        LidarConfig { bins: 0, max_dist: Some(3.0), exp_gain: 1.0 },
        LidarConfig { bins: 16, max_dist: Some(f64::NAN), exp_gain: 1.0 },
        LidarConfig { bins: 16, max_dist: Some(-1.0), exp_gain: 1.0 },
        LidarConfig { bins: 16, max_dist: None, exp_gain: 0.0 },
    ] {
        assert!(SpecFeatures::new(spec("G not in(R1)"), pose.clone(), config).is_err());
    }
    // one position component: the planar lidar cannot be read
    let line = Pose::new(vec![0], None).unwrap();
    assert!(SpecFeatures::new(spec("G not in(R1)"), line, LidarConfig::default()).is_err());
}

/// A walk from inside R0 out past R1, crossing R2's neighbourhood: states (x, y, theta).
fn walk() -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for k in 0..30 {
        let t = k as f64 / 29.0;
        out.push([-0.5 + 3.0 * t, -0.5 + 3.0 * t, 0.785]);
    }
    for k in 0..20 {
        let t = k as f64 / 19.0;
        out.push([2.5 - 4.5 * t, 2.5 - 0.8 * t, 3.0]);
    }
    out
}

fn walks() -> impl Strategy<Value = Vec<[f64; 3]>> {
    proptest::collection::vec((-0.4f64..0.4, -0.4f64..0.4, -3.0f64..3.0), 1..40).prop_map(|steps| {
        let (mut x, mut y) = (0.0, 0.0);
        steps.into_iter().map(|(dx, dy, th)| { x += dx; y += dy; [x, y, th] }).collect()
    })
}

/// Progress values at each prefix, by the features.
fn progress_of(f: &mut SpecFeatures, states: &[[f64; 3]]) -> Vec<Vec<f64>> {
    let bins = f.lidar_shape().1;
    let mut lidar = vec![0.0; 2 * bins];
    f.reset();
    states.iter().map(|s| {
        let mut p = vec![f64::NAN; f.progress_names().len()];
        f.push(s, &mut lidar, &mut p).unwrap();
        p
    }).collect()
}

fn check_progress(spec_: Arc<Spec>, states: &[[f64; 3]]) -> Result<(), TestCaseError> {
    let mut f = features(spec_, LidarConfig::default());
    let names = f.progress_names().to_vec();
    let values = progress_of(&mut f, states);
    for (j, name) in names.iter().enumerate() {
        // each name is a formula over the same variables and regions: its offline robustness on the prefix
        let sub = spec(name);
        for k in 0..states.len() {
            let prefix: Vec<f64> = states[..=k].iter().flatten().copied().collect();
            let want = sub.robustness(&prefix).unwrap();
            prop_assert_eq!(values[k][j], want, "{} on the first {} states", name, k + 1);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(60))]

    /// Every progress value is its sub-formula's offline robustness on the executed prefix.
    #[test]
    fn progress_is_each_sub_formula_on_the_prefix(w in walks()) {
        for s in [
            named("ordered", &[("first", &["R1"]), ("avoid", &["R2"])]),
            named("no_return", &[("region", &["R0"])]),
            named("avoid", &[("unsafe", &["R1", "R2"])]),
            spec("G (in(R0) -> F[0,5] not in(R0)) and (dist(R1) < 4) U[0,30] in(R1)"),
        ] {
            check_progress(s, &w)?;
        }
    }
}

#[test]
fn progress_reads_what_the_spec_remembers() {
    let states = walk();
    // the atoms' running extremes against the region's signed distance computed here
    let mut f = features(named("no_return", &[("region", &["R0"])]), LidarConfig::default());
    let names = f.progress_names().to_vec();
    let values = progress_of(&mut f, &states);
    let g = names.iter().position(|n| n.replace(' ', "") == "G(in(R0))" || n.replace(' ', "") == "Gin(R0)")
        .unwrap_or_else(|| panic!("no G in(R0) among {names:?}"));
    let e = names.iter().position(|n| n.replace(' ', "") == "F(in(R0))" || n.replace(' ', "") == "Fin(R0)")
        .unwrap_or_else(|| panic!("no F in(R0) among {names:?}"));
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut left_at = None;
    for (k, s) in states.iter().enumerate() {
        let d = sd("R0", s[0], s[1]);
        lo = lo.min(d);
        hi = hi.max(d);
        assert!((values[k][g] - lo).abs() < 1e-12, "G in(R0) at {k}: {} against {lo}", values[k][g]);
        assert!((values[k][e] - hi).abs() < 1e-12, "F in(R0) at {k}: {} against {hi}", values[k][e]);
        if d < 0.0 && left_at.is_none() {
            left_at = Some(k);
        }
    }
    // "has the base left R0": G in(R0) turns negative at the first state outside and stays so
    let left_at = left_at.expect("the walk leaves R0");
    assert!(values[..left_at].iter().all(|v| v[g] > 0.0) && values[left_at..].iter().all(|v| v[g] < 0.0));

    // ordered: the until turns positive once R1 is reached (R2 avoided before), and stays so
    let mut f = features(named("ordered", &[("first", &["R1"]), ("avoid", &["R2"])]), LidarConfig::default());
    let names = f.progress_names().to_vec();
    let values = progress_of(&mut f, &states);
    let u = names.iter().position(|n| n.contains(" U ")).unwrap_or_else(|| panic!("no until among {names:?}"));
    let reached = states.iter().position(|s| sd("R1", s[0], s[1]) >= 0.0).expect("the walk reaches R1");
    assert!(states[..=reached].iter().all(|s| sd("R2", s[0], s[1]) < 0.0), "the walk avoids R2 until R1");
    assert!(values[..reached].iter().all(|v| v[u] < 0.0), "before R1: {:?}", &values[..reached]);
    assert!(values[reached..].iter().all(|v| v[u] >= 0.0), "from R1 on");
}
