//! The library's errors as Python exceptions: `OSError` (its subclass for the cause, e.g.
//! `FileNotFoundError`) when a file could not be read or written, `MemoryError` when the memory
//! limit refuses a buffer, `ValueError` for everything the caller can fix in the arguments. The
//! message is the whole cause chain, as the command line prints it.

use pyo3::exceptions::{PyFileNotFoundError, PyMemoryError, PyOSError, PyPermissionError, PyValueError};
use pyo3::PyErr;
use sortfirst::volume::VolumeError;
use std::error::Error as StdError;
use std::io::ErrorKind;

/// `err` and its sources, joined by ": " (each source once, when a message already holds it).
pub fn message(err: &(dyn StdError + 'static)) -> String {
    let mut text = err.to_string();
    let mut source = err.source();
    while let Some(s) = source {
        let part = s.to_string();
        if !text.contains(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        source = s.source();
    }
    text
}

/// The Python exception for a library error.
pub fn to_py(err: sortfirst::Error) -> PyErr {
    match &err {
        // Transparent: its source chain starts below the refusal itself.
        sortfirst::Error::Memory(_) => PyMemoryError::new_err(message(&err)),
        _ => from_chain(&err),
    }
}

/// The Python exception for any error with a cause chain: the first I/O error or memory-limit
/// refusal in the chain picks the class.
pub fn from_chain(err: &(dyn StdError + 'static)) -> PyErr {
    let text = message(err);
    let mut cause: Option<&(dyn StdError + 'static)> = Some(err);
    while let Some(e) = cause {
        if let Some(io) = e.downcast_ref::<std::io::Error>() {
            return match io.kind() {
                ErrorKind::NotFound => PyFileNotFoundError::new_err(text),
                ErrorKind::PermissionDenied => PyPermissionError::new_err(text),
                _ => PyOSError::new_err(text),
            };
        }
        let volume = e.downcast_ref::<VolumeError>().or_else(|| e.downcast_ref::<Box<VolumeError>>().map(|b| &**b));
        if let Some(VolumeError::TooLarge { .. }) = volume {
            return PyMemoryError::new_err(text);
        }
        cause = e.source();
    }
    PyValueError::new_err(text)
}

/// A `ValueError` with `text`.
pub fn value_error(text: impl Into<String>) -> PyErr {
    PyValueError::new_err(text.into())
}
