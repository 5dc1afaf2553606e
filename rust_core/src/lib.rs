//! safedec-core: Signal Temporal Logic robustness, online monitors with
//! candidate peeks, dynamics models and constrained decoding (HCD, RCD,
//! Simplex filtering) for safe discrete-action control. Pure Rust, no Python.

pub mod error;
pub mod geometry;
pub mod stl;
pub mod model;
pub mod decode;
pub mod shield;
pub mod safety_cost;
pub mod floats;
pub mod suggest;
pub mod grid;
pub mod work;
pub mod tree;
pub mod value;
pub mod features;

pub use error::{Error, Result};
