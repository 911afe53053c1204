//! What every binding shares: the error type, arrays across the boundary as little-endian
//! bytes, and the progress callback.

use std::sync::{Arc, Mutex};

use modalflex::modal::eigen::Progress;
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

create_exception!(
    _native,
    NativeError,
    PyException,
    "An error of modalflex: (kind, message)."
);

/// `NativeError(kind, message)`.
pub fn err(kind: &str, message: impl std::fmt::Display) -> PyErr {
    NativeError::new_err((kind.to_string(), message.to_string()))
}

/// An error of kind `input` (a bad value or file content).
pub fn input(e: impl std::fmt::Display) -> PyErr {
    err("input", e)
}

/// The error kind of a failure about `path`: `file` when the file is missing, else `input`
/// (it exists, so its content or a value is at fault).
pub fn kind_of(path: &std::path::Path) -> &'static str {
    if path.exists() { "input" } else { "file" }
}

/// f64 values as little-endian bytes (numpy `frombuffer(b, "<f8")`): large arrays cross
/// without one Python float object per value.
pub fn f64_bytes<'py>(py: Python<'py>, v: impl IntoIterator<Item = f64>) -> Bound<'py, PyBytes> {
    let b: Vec<u8> = v.into_iter().flat_map(f64::to_le_bytes).collect();
    PyBytes::new(py, &b)
}

/// Complex values as little-endian (re, im) pairs (numpy `frombuffer(b, "<c16")`).
pub fn c64_bytes<'py>(py: Python<'py>, v: &[faer::c64]) -> Bound<'py, PyBytes> {
    f64_bytes(py, v.iter().flat_map(|z| [z.re, z.im]))
}

/// The inverse of [`f64_bytes`]; `what` names the argument in the error.
pub fn f64_vec(b: &[u8], what: &str) -> PyResult<Vec<f64>> {
    if !b.len().is_multiple_of(8) {
        return Err(input(format!(
            "{what}: {} bytes is not a whole number of float64",
            b.len()
        )));
    }
    Ok(b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
}

/// Little-endian int64 bytes as indices; negative ones are an error naming `what`.
pub fn index_vec(b: &[u8], what: &str) -> PyResult<Vec<usize>> {
    if !b.len().is_multiple_of(8) {
        return Err(input(format!(
            "{what}: {} bytes is not a whole number of int64",
            b.len()
        )));
    }
    b.chunks_exact(8)
        .map(|c| {
            let i = i64::from_le_bytes(c.try_into().expect("8 bytes"));
            usize::try_from(i).map_err(|_| input(format!("{what}: negative index {i}")))
        })
        .collect()
}

/// A Python progress callback made callable from the library's worker threads: each call
/// takes the GIL only for the duration of the Python call. The first exception the callback
/// raises is kept (the computation cannot be interrupted half-way) and raised by
/// [`Callback::finish`] when the work is done.
#[derive(Clone, Default)]
pub struct Callback {
    cb: Option<Arc<Py<PyAny>>>,
    failed: Arc<Mutex<Option<PyErr>>>,
}

impl Callback {
    /// Wraps an optional Python callable.
    pub fn new(cb: Option<Py<PyAny>>) -> Self {
        Callback {
            cb: cb.map(Arc::new),
            failed: Arc::default(),
        }
    }

    /// Calls the callback with `msg` (no-op without one, or after it raised).
    pub fn say(&self, msg: &str) {
        let Some(cb) = &self.cb else { return };
        let mut failed = self.failed.lock().unwrap_or_else(|p| p.into_inner());
        if failed.is_some() {
            return;
        }
        if let Err(e) = Python::attach(|py| cb.call1(py, (msg,)).map(drop)) {
            *failed = Some(e);
        }
    }

    /// The callback as the eigen solver's progress sink (`None` without one).
    pub fn progress(&self) -> Option<Progress> {
        self.cb.as_ref()?;
        let me = self.clone();
        Some(Arc::new(move |m: &str| me.say(m)))
    }

    /// `result`, or the exception the callback raised (which comes first: the caller asked
    /// for a callback that failed).
    pub fn finish<T>(&self, result: PyResult<T>) -> PyResult<T> {
        let failed = self.failed.lock().unwrap_or_else(|p| p.into_inner()).take();
        match failed {
            Some(e) => Err(e),
            None => result,
        }
    }
}
