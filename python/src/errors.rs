//! The Python exception of each kind of failure, as on the command line: bad input (exit code 2 there)
//! is a `ValueError`, a computation that failed (exit code 1) a `RuntimeError`, an output that cannot
//! be written an `OSError`. The messages are the core's, with the settings they name spelled as
//! Python's keyword arguments ([`Message`]).

use pyo3::PyErr;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use sssfit::setting::{Front, Message};
use std::fmt::Display;
use std::str::FromStr;

/// Bad input: a `ValueError` with the core's message.
pub fn input(e: impl Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Bad input with the core's message in Python's words: the settings it names spelled as keyword
/// arguments (`time_limit = -1`, `ignore_nonfinite=True`), not as the command line's options.
pub fn core(e: impl Message) -> PyErr {
    PyValueError::new_err(e.message(Front::Python))
}

/// The lane kernel that `SSSFIT_KERNEL` pins, checked as the command line checks it before any work:
/// an unknown name, or one this CPU cannot run, is a `ValueError` naming the value (the core would
/// otherwise fall back on the detected kernel in silence).
pub fn kernel() -> Result<(), PyErr> {
    sssfit::lanes::Kernel::from_env()
        .map(|_| ())
        .map_err(PyValueError::new_err)
}

/// A computation that failed (a fit that diverged, threads that cannot start): a `RuntimeError`.
pub fn failure(e: impl Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// An output that cannot be written: an `OSError`.
pub fn io(e: impl Display) -> PyErr {
    PyOSError::new_err(e.to_string())
}

/// Parse a name (a model, an integrator, a method) with the `FromStr` of the core's type, whose error
/// lists the accepted names.
pub fn parse<T: FromStr<Err = String>>(name: &str) -> Result<T, PyErr> {
    name.parse().map_err(PyValueError::new_err)
}

/// A count from Python (samples, seeds, batches): a non-negative integer, else a `ValueError` naming
/// the argument.
pub fn count(name: &str, value: i64) -> Result<u64, PyErr> {
    u64::try_from(value).map_err(|_| input(format!("{name} = {value}: must be >= 0")))
}

/// An array shape as Python writes it: `(5, 7)`, `(3,)`, `()`.
pub fn shape(dims: &[usize]) -> String {
    match dims {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}
