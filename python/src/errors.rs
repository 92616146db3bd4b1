//! Library errors as Python exceptions: `octosurf.Error`, whose message is the library's own
//! (`str(e)` is what the command line prints after `error:`).

use pyo3::exceptions::{PyException, PyValueError};
use pyo3::PyErr;

pyo3::create_exception!(
    octosurf,
    Error,
    PyException,
    "An error of the octosurf library (a bad file, a job that cannot go on, a bad argument); \
     its message is the library's."
);

/// The Python exception for a library error.
pub fn to_py(error: octosurf::Error) -> PyErr {
    Error::new_err(error.to_string())
}

/// `ValueError(message)`: a Python argument of the wrong shape or value, before the library
/// is called.
pub fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// Library results as Python results.
pub trait OrRaise<T> {
    /// `Ok` unchanged, a library error as `octosurf.Error`.
    fn or_raise(self) -> pyo3::PyResult<T>;
}

impl<T> OrRaise<T> for octosurf::Result<T> {
    fn or_raise(self) -> pyo3::PyResult<T> {
        self.map_err(to_py)
    }
}
