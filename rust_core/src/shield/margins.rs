//! The margins an action must clear: one `margin`, per-action `margins`, and
//! the model-fault rule ([`FaultRule`](super::FaultRule)), which widens each
//! action's prediction to an error set after the model was seen to be wrong.
//! Positions are the model's declared [`Pose`].

use serde::{Deserialize, Serialize};

use crate::model::Pose;

/// The fault rule's per-episode state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultState {
    /// Decisions left in the current fault window (0: the nominal margins hold).
    pub remaining: usize,
    /// The executed action and its predicted position, checked at the next commit.
    pub expected: Option<(usize, Vec<f64>)>,
    /// The last executed step's position error (NaN when unknown).
    #[serde(with = "crate::floats")]
    pub last_error: f64,
    /// Faults detected in this episode.
    pub faults: u64,
    /// The committed state's position: where a swept error set starts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<Vec<f64>>,
}

impl Default for FaultState {
    fn default() -> Self {
        FaultState { remaining: 0, expected: None, last_error: f64::NAN, faults: 0, position: None }
    }
}

impl FaultState {
    /// Compare the executed action's prediction with the state just
    /// committed; a fault (error above the action's threshold) restarts the window.
    pub fn observe(&mut self, pose: &Pose, state: &[f64], window: usize, thresholds: &[f64]) {
        self.position = pose.position.iter().map(|&i| state.get(i).copied()).collect::<Option<_>>();
        let actual = self.position.as_deref();
        let error = self.expected.take().and_then(|(a, predicted)| {
            let actual = actual?;
            let e = match (&actual[..], &predicted[..]) {
                ([x, y], [px, py]) => (x - px).hypot(y - py),
                _ => actual.iter().zip(&predicted).map(|(x, p)| (x - p).powi(2)).sum::<f64>().sqrt(),
            };
            Some((e, a))
        });
        match error {
            Some((e, a)) if e > thresholds[a] => {
                self.remaining = window;
                self.faults += 1;
                self.last_error = e;
            }
            other => {
                self.remaining = self.remaining.saturating_sub(1);
                self.last_error = other.map_or(f64::NAN, |(e, _)| e);
            }
        }
    }

    /// Remember the executed action's predicted position (`row`: its predicted state).
    pub fn expect(&mut self, pose: &Pose, action: usize, row: &[f64]) {
        let position: Option<Vec<f64>> = pose.position.iter().map(|&i| row.get(i).copied()).collect();
        self.expected = position.map(|p| (action, p));
    }
}

/// Corners of the error set of one prediction: the prediction and `K - 1`
/// states displaced in position. For a 2-D position, the octagon
/// circumscribing the disc of `radius` (`radius / cos(pi/8)` out), so that for
/// a convex region, or the inside of one, some vertex lies at least the
/// radius deeper than the prediction along the boundary normal; for a 1-D
/// position, the two ends of the interval.
pub fn error_set(pose: &Pose, row: &[f64], radius: f64, out: &mut Vec<f64>) -> usize {
    out.extend_from_slice(row);
    match pose.position[..] {
        [ix, iy] => {
            let stretch = 1.0 / (std::f64::consts::PI / 8.0).cos();
            for k in 0..8 {
                let angle = k as f64 * std::f64::consts::FRAC_PI_4;
                let start = out.len();
                out.extend_from_slice(row);
                out[start + ix] += radius * stretch * angle.cos();
                out[start + iy] += radius * stretch * angle.sin();
            }
            9
        }
        [i] => {
            for sign in [1.0, -1.0] {
                let start = out.len();
                out.extend_from_slice(row);
                out[start + i] += sign * radius;
            }
            3
        }
        _ => 1,
    }
}

/// Corners of the fault rule's error set of one prediction: [`error_set`]'s
/// alone, or with a `start` (a position: the rule is `swept`) also those of
/// the point halfway from `start` to the prediction and of `start`, so that a
/// step that stops short of its prediction (a blocked move) is covered by a
/// radius measured from the path rather than from its end. The other
/// components of the corners are the prediction's.
pub fn fault_error_set(pose: &Pose, start: Option<&[f64]>, row: &[f64], radius: f64, out: &mut Vec<f64>) -> usize {
    let mut k = error_set(pose, row, radius, out);
    if let Some(start) = start {
        let mut along = row.to_vec();
        for t in [0.5, 0.0] {
            for (&i, &s) in pose.position.iter().zip(start) {
                along[i] = s + t * (row[i] - s);
            }
            k += error_set(pose, &along, radius, out);
        }
    }
    k
}
