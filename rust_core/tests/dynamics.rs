//! Unicycle geometry against hand-derived values, consistency between
//! predict / rollout / rollout_all / predict_batch, noise determinism, and
//! input validation.

mod common;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};

use proptest::prelude::*;
use safedec_core::model::{wrap_angle, Noise, Primitive, Unicycle, MAX_ROLLOUT_SEQUENCES};
use safedec_core::Error;

const EPS: f64 = 1e-12;

fn close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= EPS)
}

#[test]
fn default_table_in_index_order() {
    let m = common::reference();
    let names: Vec<&str> = m.actions().iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["move_ahead", "move_back", "rotate_left", "rotate_right", "end"]);
    assert_eq!(m.in_place_actions(), vec![2, 3, 4]);
    assert!(!m.is_in_place(0) && !m.is_in_place(1) && !m.is_in_place(99));
    assert_eq!(m.action_index("end").unwrap(), 4);
    let err = m.action_index("jump").unwrap_err().to_string();
    assert!(err.contains("move_ahead, move_back"), "{err}");
}

#[test]
fn predict_from_origin_heading_east() {
    let m = common::reference();
    let out = m.predict_vec(&[0.0, 0.0, 0.0]).unwrap();
    let expected = [
        [0.25, 0.0, 0.0],
        [-0.25, 0.0, 0.0],
        [0.0, 0.0, FRAC_PI_6],
        [0.0, 0.0, -FRAC_PI_6],
        [0.0, 0.0, 0.0],
    ];
    for (row, e) in out.chunks(3).zip(expected) {
        assert!(close(row, &e), "{row:?} vs {e:?}");
    }
}

#[test]
fn forward_along_heading_90_degrees_moves_along_y() {
    // Rotating the displacement (1, 0) by 90 degrees gives (0, 1).
    let m = Unicycle::new(vec![Primitive::new("f1", 1.0, 0.0, 0.0)]).unwrap();
    let out = m.predict_vec(&[2.0, 3.0, FRAC_PI_2]).unwrap();
    assert!(close(&out, &[2.0, 4.0, FRAC_PI_2]), "{out:?}");
}

#[test]
fn strafe_is_perpendicular_to_heading() {
    let m = Unicycle::new(common::strafe_table()).unwrap();
    assert_eq!(m.n_actions(), 7);
    let (left, right) = (m.action_index("strafe_left").unwrap(), m.action_index("strafe_right").unwrap());
    assert_eq!((left, right), (5, 6));
    // heading east: left is +y
    let out = m.predict_vec(&[0.0, 0.0, 0.0]).unwrap();
    assert!(close(&out[left * 3..left * 3 + 3], &[0.0, 0.25, 0.0]));
    assert!(close(&out[right * 3..right * 3 + 3], &[0.0, -0.25, 0.0]));
    // heading north: left is -x
    let out = m.predict_vec(&[1.0, 1.0, FRAC_PI_2]).unwrap();
    assert!(close(&out[left * 3..left * 3 + 3], &[0.75, 1.0, FRAC_PI_2]));
    // first five actions are the default table
    assert_eq!(&m.actions()[..5], common::safenav_table().as_slice());
}

#[test]
fn translation_uses_old_heading_then_rotates() {
    // forward 1 and turn +90deg from heading 0: moves along x, ends facing y
    let m = Unicycle::new(vec![Primitive::new("arc", 1.0, 0.5, FRAC_PI_2)]).unwrap();
    let out = m.predict_vec(&[0.0, 0.0, 0.0]).unwrap();
    assert!(close(&out, &[1.0, 0.5, FRAC_PI_2]), "{out:?}");
    // heading 45deg: (1, 0.5) rotated by 45deg
    let h = PI / 4.0;
    let out = m.predict_vec(&[0.0, 0.0, h]).unwrap();
    let (s, c) = h.sin_cos();
    assert!(close(&out, &[c - 0.5 * s, s + 0.5 * c, h + FRAC_PI_2]), "{out:?}");
}

#[test]
fn heading_wraps_into_half_open_interval() {
    assert_eq!(wrap_angle(PI), PI);
    assert!((wrap_angle(-PI) - PI).abs() < EPS);
    assert!((wrap_angle(3.0 * PI / 2.0) + FRAC_PI_2).abs() < EPS);
    assert_eq!(wrap_angle(0.3), 0.3);
    let m = common::reference();
    // rotate_left from 165deg lands at 195deg = -165deg
    let out = m.predict_vec(&[0.0, 0.0, 165f64.to_radians()]).unwrap();
    assert!((out[2 * 3 + 2] - (-165f64).to_radians()).abs() < 1e-12);
}

#[test]
fn pose_inside_longer_state_copies_the_rest() {
    // state (v, theta, x, w, y): pose at (2, 4, 1)
    let m = common::reference().with_pose([2, 4, 1], 5).unwrap();
    let out = m.predict_vec(&[7.0, FRAC_PI_2, 1.0, -3.0, 2.0]).unwrap();
    assert_eq!(out.len(), 5 * 5);
    let ahead = &out[0..5];
    assert!(close(ahead, &[7.0, FRAC_PI_2, 1.0, -3.0, 2.25]), "{ahead:?}");
}

#[test]
fn rollout_rollout_all_and_batch_agree_with_predict() {
    let m = Unicycle::new(common::strafe_table()).unwrap();
    let x0 = [0.3, -0.2, 1.0];
    let seq = [0, 2, 5, 3, 1];
    let mut states = vec![0.0; seq.len() * 3];
    m.rollout(&x0, &seq, &mut states).unwrap();
    let mut prev = x0.to_vec();
    for (k, &a) in seq.iter().enumerate() {
        let next = m.predict_vec(&prev).unwrap();
        assert_eq!(&states[k * 3..k * 3 + 3], &next[a * 3..a * 3 + 3]);
        prev = next[a * 3..a * 3 + 3].to_vec();
    }

    let h = 3;
    let count = m.n_sequences(h).unwrap();
    assert_eq!(count, 343);
    let mut all = vec![0.0; count * h * 3];
    m.rollout_all(&x0, h, &mut all).unwrap();
    for s in [0, 1, 7, 100, 342] {
        let seq = [s / 49, (s / 7) % 7, s % 7];
        let mut one = vec![0.0; h * 3];
        m.rollout(&x0, &seq, &mut one).unwrap();
        assert_eq!(&all[s * h * 3..(s + 1) * h * 3], one.as_slice(), "sequence {s} = {seq:?}");
    }

    let batch_in = [0.0, 0.0, 0.0, 1.0, 2.0, -1.0];
    let mut batch = vec![0.0; 2 * 7 * 3];
    m.predict_batch(&batch_in, &mut batch).unwrap();
    assert_eq!(&batch[21..], m.predict_vec(&batch_in[3..]).unwrap().as_slice());
}

#[test]
fn step_without_noise_equals_predict_and_noise_is_seeded() {
    let mut m = common::reference();
    let x = [0.5, 0.5, 0.1];
    let mut out = [0.0; 3];
    m.step(&x, 0, &mut out).unwrap();
    assert_eq!(&out[..], &m.predict_vec(&x).unwrap()[0..3]);

    let noisy = common::reference().with_noise(Noise::paper(), 42).unwrap();
    let run = |mut m: Unicycle| -> Vec<f64> {
        let mut x = vec![0.0, 0.0, 0.0];
        let mut trace = Vec::new();
        for k in 0..50 {
            let mut next = vec![0.0; 3];
            m.step(&x, k % 5, &mut next).unwrap();
            trace.extend_from_slice(&next);
            x = next;
        }
        trace
    };
    let a = run(noisy.clone());
    assert_eq!(a, run(noisy.clone()), "same seed, same trajectory");
    let other = common::reference().with_noise(Noise::paper(), 43).unwrap();
    assert_ne!(a, run(other));
    // noise-free model predictions stay exact even on a noisy model
    assert_eq!(noisy.predict_vec(&x).unwrap(), common::reference().predict_vec(&x).unwrap());
}

#[test]
fn rng_state_restores_the_stream() {
    let mut m = common::reference().with_noise(Noise::paper(), 7).unwrap();
    let mut out = [0.0; 3];
    for _ in 0..5 {
        m.step(&[0.0; 3], 0, &mut out).unwrap();
    }
    let (seed, pos) = m.rng_state();
    let mut copy = common::reference().with_noise(Noise::paper(), 0).unwrap();
    copy.set_rng_state(seed, pos);
    let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
    m.step(&[0.0; 3], 2, &mut a).unwrap();
    copy.step(&[0.0; 3], 2, &mut b).unwrap();
    assert_eq!(a, b);
}

#[test]
fn noise_statistics_match_the_stds() {
    let noise = Noise { translation_std: 0.01, rotation_std: 1f64.to_radians() };
    let mut m = common::reference().with_noise(noise, 1).unwrap();
    let n = 20_000;
    let (mut sx, mut sxx, mut st) = (0.0, 0.0, 0.0);
    let mut out = [0.0; 3];
    for _ in 0..n {
        m.step(&[0.0, 0.0, 0.0], 4, &mut out).unwrap(); // `end`: pure noise
        sx += out[0];
        sxx += out[0] * out[0];
        st += out[2] * out[2];
    }
    let mean = sx / n as f64;
    let std_x = (sxx / n as f64 - mean * mean).sqrt();
    let std_t = (st / n as f64).sqrt();
    assert!(mean.abs() < 3e-4, "{mean}");
    assert!((std_x - 0.01).abs() < 5e-4, "{std_x}");
    assert!((std_t - noise.rotation_std).abs() < 1e-3, "{std_t}");
}

#[test]
fn validation_messages_say_what_to_fix() {
    let msg = |e: Error| e.to_string();
    assert!(matches!(Unicycle::new(vec![]), Err(Error::InvalidArgument(m)) if m.contains("empty")));
    let e = Unicycle::new(vec![Primitive::new("a", f64::NAN, 0.0, 0.0)]).unwrap_err();
    assert!(matches!(&e, Error::NonFinite(m) if m.contains("forward")), "{e}");
    let e = Unicycle::new(vec![Primitive::new("a", 0.0, 0.0, 0.0), Primitive::new("a", 1.0, 0.0, 0.0)]).unwrap_err();
    assert!(msg(e).contains("unique"));
    let m = common::reference();
    let e = m.predict_vec(&[0.0, 0.0]).unwrap_err();
    assert!(matches!(&e, Error::Shape(s) if s.contains("state_dim = 3")), "{e}");
    let e = m.predict_vec(&[0.0, f64::NAN, 0.0]).unwrap_err();
    assert!(matches!(&e, Error::NonFinite(s) if s.contains("state[1]")), "{e}");
    let mut small = [0.0; 3];
    assert!(matches!(m.predict(&[0.0; 3], &mut small), Err(Error::Shape(_))));
    let mut out = [0.0; 6];
    let e = m.rollout(&[0.0; 3], &[0, 9], &mut out).unwrap_err();
    assert!(matches!(&e, Error::InvalidArgument(s) if s.contains("out of range")), "{e}");
    assert!(matches!(common::reference().with_pose([0, 1, 3], 3), Err(Error::InvalidArgument(_))));
    assert!(matches!(common::reference().with_pose([0, 1, 1], 4), Err(Error::InvalidArgument(_))));
    let bad_noise = Noise { translation_std: -1.0, rotation_std: 0.0 };
    assert!(matches!(common::reference().with_noise(bad_noise, 0), Err(Error::InvalidArgument(_))));
    let e = m.n_sequences(20).unwrap_err();
    assert!(msg(e).contains(&MAX_ROLLOUT_SEQUENCES.to_string()));
    assert!(matches!(m.rollout_all(&[0.0; 3], 0, &mut []), Err(Error::InvalidArgument(_))));
    let mut step_out = [0.0; 3];
    assert!(common::reference().step(&[0.0; 3], 5, &mut step_out).is_err());
}

proptest! {
    #[test]
    fn predict_is_rollout_of_one_step(
        x in -100.0..100.0f64, y in -100.0..100.0f64, th in -10.0..10.0f64,
        f in -2.0..2.0f64, l in -2.0..2.0f64, t in -7.0..7.0f64,
    ) {
        let m = Unicycle::new(vec![
            Primitive::new("p", f, l, t),
            Primitive::new("q", -l, f, -t),
        ]).unwrap();
        let s = [x, y, th];
        let all = m.predict_vec(&s).unwrap();
        for a in 0..2 {
            let mut one = [0.0; 3];
            m.rollout(&s, &[a], &mut one).unwrap();
            prop_assert_eq!(&all[a * 3..a * 3 + 3], &one[..]);
        }
        // displacement length equals the primitive's, heading in range
        let d = ((all[0] - x).powi(2) + (all[1] - y).powi(2)).sqrt();
        prop_assert!((d - (f * f + l * l).sqrt()).abs() < 1e-9);
        prop_assert!(all[2] > -PI && all[2] <= PI);
        prop_assert!((wrap_angle(all[2] - th - t)).abs() < 1e-9 || (wrap_angle(all[2] - th - t).abs() - 2.0 * PI).abs() < 1e-9);
    }
}
