//! The PyO3 layer of safedec-env: conversions, error mapping and GIL release
//! around `safedec_core` (its `Shield` owns the decision pipeline). No
//! semantics live here.

use pyo3::prelude::*;

mod arrays;
mod errors;
mod spec;
mod dynamics;
mod decode;
mod config;
mod convert;
mod scores;
mod shield;
mod vector_shield;
mod geometry;
mod grid;
mod features;
mod chunk;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    spec::register(m)?;
    dynamics::register(m)?;
    decode::register(m)?;
    config::register(m)?;
    shield::register(m)?;
    geometry::register(m)?;
    grid::register(m)?;
    features::register(m)?;
    chunk::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
