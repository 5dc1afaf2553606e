//! Spec-aware observations: what a policy needs to plan under a spec,
//! computed from the spec, its monitor and the model's declared [`Pose`].
//!
//! - [`lidar`]: the spec's regions seen from the pose, one ray per angular
//!   bin in Safety-Gymnasium's lidar convention, forbidden and goal regions
//!   in separate channels by the polarity the spec gives each region;
//! - [`progress`]: where the spec has memory, the robustness on the executed
//!   prefix of the sub-formulas the spec holds at its start and the running
//!   extremes of its atoms, each from a monitor of that sub-formula.
//!
//! The shield's per-action robustness (the third feature) is the shield's
//! own scores; nothing here recomputes it.

pub mod lidar;
pub mod progress;

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::model::Pose;
use crate::stl::Spec;

pub use lidar::{Lidar, LidarConfig, Polarity};
pub use progress::Progress;

/// The lidar and progress features of one episode of one spec.
#[derive(Debug, Clone)]
pub struct SpecFeatures {
    lidar: Lidar,
    progress: Progress,
    pose: Pose,
    spec: Arc<Spec>,
}

impl SpecFeatures {
    /// Features of `spec` seen from `pose` (two position components, the
    /// heading optional: without one the lidar's bins are in the world frame).
    pub fn new(spec: Arc<Spec>, pose: Pose, lidar: LidarConfig) -> Result<SpecFeatures> {
        pose.check(spec.dim())?;
        if pose.position.len() != 2 {
            return Err(Error::InvalidArgument(format!(
                "the spec's lidar sees planar regions and needs a pose with two position components (x, y), got {:?}",
                pose.position
            )));
        }
        lidar.validate()?;
        Ok(SpecFeatures { lidar: Lidar::new(&spec, lidar), progress: Progress::new(&spec), pose, spec })
    }

    /// The lidar's shape `(channels, bins)`: channel 0 the forbidden regions, 1 the goal regions.
    pub fn lidar_shape(&self) -> (usize, usize) {
        (2, self.lidar.config().bins)
    }

    /// The progress features' names (the sub-formulas' texts), in order.
    pub fn progress_names(&self) -> &[String] {
        self.progress.names()
    }

    /// Starts a new episode (the progress monitors forget the prefix).
    pub fn reset(&mut self) {
        self.progress.reset();
    }

    /// Appends the executed state and writes its features: `lidar` `(2, bins)`
    /// row-major, `progress` one value per [`progress_names`](Self::progress_names).
    pub fn push(&mut self, state: &[f64], lidar: &mut [f64], progress: &mut [f64]) -> Result<()> {
        self.spec.check_states(state, 1, "state")?;
        self.progress.push(state, progress)?;
        let x = state[self.pose.position[0]];
        let y = state[self.pose.position[1]];
        let heading = self.pose.heading.map_or(0.0, |h| state[h]);
        self.lidar.scan([x, y], heading, lidar);
        Ok(())
    }
}
