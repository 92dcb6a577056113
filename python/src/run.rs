//! Long calls without the GIL, stoppable by Ctrl-C.
//!
//! The work runs on a thread of its own; the calling thread waits for it
//! with the GIL released (other Python threads run), waking every
//! [`POLL`] to run Python's signal handlers (`Python::check_signals`) and
//! to pass the completed work to the `progress` callback. On
//! `KeyboardInterrupt` (or an exception raised by the callback) it sets the
//! stop flag and returns the exception at once. Simulations and sweeps look
//! at the flag every few steps or points and end early; an exact analysis
//! runs to its end in the background and its result is dropped.

use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

use pyo3::prelude::*;

use crate::errors;

/// How often the waiting thread looks at signals and progress.
pub const POLL: Duration = Duration::from_millis(50);

/// Shared between the caller and the work: units done, and the stop flag.
#[derive(Clone, Default)]
pub struct Control {
    /// Units of work completed (runs, points).
    pub done: Arc<AtomicUsize>,
    /// Set on Ctrl-C.
    pub stop: Arc<AtomicBool>,
}

/// Runs `work` on its own thread and waits for it as the module docs say;
/// `progress(done, total)` is called with the GIL whenever `done` changed.
///
/// # Errors
///
/// `KeyboardInterrupt` (or what a signal handler or the callback raised),
/// and a `RuntimeError` if the work panicked.
pub fn interruptible<T: Send + 'static>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    total: usize,
    control: &Control,
    work: impl FnOnce() -> T + Send + 'static,
) -> PyResult<T> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("robust-consensus".into())
        .spawn(move || {
            let out = std::panic::catch_unwind(AssertUnwindSafe(work));
            let _ = tx.send(out);
        })
        .map_err(|e| errors::internal(format!("cannot start a thread: {e}")))?;
    let mut reported = usize::MAX;
    let report = |reported: &mut usize| -> PyResult<()> {
        let done = control.done.load(Ordering::Relaxed);
        if let Some(cb) = progress
            && done != *reported
        {
            *reported = done;
            cb.call1((done, total))?;
        }
        Ok(())
    };
    let mut rx = Some(rx);
    loop {
        // The receiver is not Sync: it travels into the GIL-free closure
        // and back.
        let (back, got) = py.detach(|| {
            let r = rx.take().expect("the receiver is put back every time");
            let got = r.recv_timeout(POLL);
            (r, got)
        });
        rx = Some(back);
        match got {
            Ok(Ok(value)) => {
                report(&mut reported)?;
                return Ok(value);
            }
            Ok(Err(panic)) => {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a worker thread panicked".into());
                return Err(errors::internal(what));
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(errors::internal("the worker thread vanished"));
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
        if let Err(e) = py.check_signals().and_then(|()| report(&mut reported)) {
            control.stop.store(true, Ordering::SeqCst);
            return Err(e);
        }
    }
}

/// A rayon pool of `threads` (all cores when None).
pub fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool, String> {
    let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())
}
