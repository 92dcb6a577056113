//! The spin handshake by which a helper thread shares the passes of a
//! lane block ([`Relay`]; the module docs of [`super`] say how the work of
//! a pass is split).

use std::sync::atomic::{AtomicUsize, Ordering};

use super::TilePass;

/// `Relay::go` value that ends the helper.
const STOP: usize = usize::MAX;
/// `Relay::done` value of a helper that panicked.
const FAILED: usize = usize::MAX - 1;

/// Shares every pass of a lane block with a helper thread and waits for
/// it, by a spin handshake on two counters: a pass takes a fraction of a
/// millisecond, about what waking a sleeping thread can take on a virtual
/// machine, so neither side sleeps between passes.
#[derive(Default)]
pub(super) struct Relay {
    /// Pass number handed over (`STOP`: end).
    go: AtomicUsize,
    /// Pass number finished (`FAILED`: the helper panicked).
    done: AtomicUsize,
    job: std::cell::UnsafeCell<Option<TilePass>>,
}

// SAFETY: `job` is written by one side and read by the other only across
// the Release/Acquire handshake on `go`, and the pass it points to is
// shared as [`TilePass`] says.
unsafe impl Sync for Relay {}

impl Relay {
    fn wait(counter: &AtomicUsize, until: impl Fn(usize) -> bool) -> usize {
        let mut spins = 0u32;
        loop {
            let v = counter.load(Ordering::Acquire);
            if until(v) {
                return v;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) {
                // An oversubscribed machine: let the other side run.
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
    }

    /// Hands `pass` to the helper, works on it here too, and returns when
    /// both sides have finished it.
    pub(super) fn run(&self, pass: TilePass, work: impl FnOnce(TilePass)) {
        let k = self.go.load(Ordering::Relaxed) + 1;
        // SAFETY: the helper reads `job` only after the Release store below,
        // and has finished with the previous one (`done` said so).
        unsafe { *self.job.get() = Some(pass) };
        self.go.store(k, Ordering::Release);
        // Should `work` panic, wait for the helper's share of the pass
        // before the unwinding frees what it works on.
        struct Join<'a>(&'a AtomicUsize, usize, bool);
        impl Drop for Join<'_> {
            fn drop(&mut self) {
                if !self.2 {
                    let k = self.1;
                    Relay::wait(self.0, |v| v == k || v == FAILED);
                }
            }
        }
        let mut join = Join(&self.done, k, false);
        work(pass);
        let d = Self::wait(&self.done, |v| v == k || v == FAILED);
        join.2 = true;
        assert!(d == k, "the simulation's helper thread failed");
    }

    /// The helper's loop: works on the passes handed over until `STOP`.
    pub(super) fn serve(&self, mut work: impl FnMut(TilePass)) {
        struct Fail<'a>(&'a AtomicUsize, bool);
        impl Drop for Fail<'_> {
            fn drop(&mut self) {
                if !self.1 {
                    self.0.store(FAILED, Ordering::Release);
                }
            }
        }
        let mut guard = Fail(&self.done, false);
        let mut seen = 0;
        loop {
            seen = Self::wait(&self.go, |v| v != seen);
            if seen == STOP {
                guard.1 = true;
                return;
            }
            // SAFETY: `run` wrote the job before its Release store of
            // `seen`, and does not touch it again before `done` says `seen`.
            let pass = unsafe { (*self.job.get()).take() }.expect("a job per pass");
            work(pass);
            self.done.store(seen, Ordering::Release);
        }
    }

    /// Tells the helper to end when dropped (also when unwinding).
    pub(super) fn stop_on_drop(&self) -> impl Drop + '_ {
        struct Stop<'a>(&'a AtomicUsize);
        impl Drop for Stop<'_> {
            fn drop(&mut self) {
                self.0.store(STOP, Ordering::Release);
            }
        }
        Stop(&self.go)
    }
}
