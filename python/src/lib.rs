//! The Python extension module `octosurf._octosurf` (re-exported by the pure-Python package
//! `octosurf`): the library's entry points on NumPy arrays and paths.
//!
//! This crate owns only the translation between Python and the library: arrays to and from
//! point sets and meshes ([`arrays`]), keyword arguments to the library's parameters (whose
//! defaults it takes from the library), reports to dictionaries ([`values`]), progress events
//! to a Python callback ([`observer`]), library messages to Python's `logging` ([`logger`]) and
//! library errors to `octosurf.Error` ([`errors`]). Every call releases the GIL while the
//! library works. The pipeline itself is `octosurf::reconstruct` and `octosurf::Job`.

mod arrays;
mod errors;
mod functions;
mod job;
mod logger;
mod observer;
mod options;
mod values;

use pyo3::prelude::*;

/// The module: functions, the `Job` class, the `Error` exception and `__version__`.
#[pymodule]
fn _octosurf(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("Error", m.py().get_type::<errors::Error>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("DEFAULT_DEPTH", octosurf::pipeline::params::DEFAULT_DEPTH)?;
    m.add_function(wrap_pyfunction!(functions::reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(functions::read, m)?)?;
    m.add_function(wrap_pyfunction!(functions::write, m)?)?;
    m.add_function(wrap_pyfunction!(functions::check, m)?)?;
    m.add_function(wrap_pyfunction!(functions::iso, m)?)?;
    m.add_function(wrap_pyfunction!(functions::fuse, m)?)?;
    m.add_function(wrap_pyfunction!(functions::normals, m)?)?;
    m.add_function(wrap_pyfunction!(functions::resident_bound, m)?)?;
    m.add_class::<job::Job>()?;
    logger::install();
    Ok(())
}
