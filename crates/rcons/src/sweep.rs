//! `rcons sweep` in one process and `rcons merge`: runs the points of a
//! sweep in parallel over points (resumable, sharded), reports progress,
//! and draws the figures of [`crate::sweep_plot`] when a folder holds the
//! whole sweep. The pieces shared with the MPI runner are in
//! [`crate::sweep_common`]; `main` chooses the runner.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::Ordering;
use std::time::Instant;

use rayon::prelude::*;
use robust_consensus::sweep::store::{self, Shard, Store};

use crate::Failure;
use crate::sweep_common::{
    Args, Progress, STOP, check_sweep_out, conclude, finish, folder_failure, install_interrupt, load, pool,
    shard_of, store_failure,
};

pub fn run(args: Args) -> Result<(), Failure> {
    let sweep = load(&args.file)?;
    let shard = shard_of(args.shard.as_deref())?;
    let pool = pool(args.threads)?;
    check_sweep_out(&args.out)?;
    let store = Store::open(&args.out, &sweep, shard).map_err(folder_failure)?;
    if store.dropped_partial() && !args.quiet {
        eprintln!("note: dropped an incomplete last row left by an interrupted run");
    }
    let todo = store.todo();
    let total = store.shard_points();
    let resumed = total - todo.len();
    if resumed > 0 && !args.quiet {
        eprintln!(
            "resuming: {resumed} of {total} points already in {}",
            args.out.display()
        );
    }
    install_interrupt();
    let started = Instant::now();
    let progress = Mutex::new(Progress::new(total, resumed, args.quiet));
    let store_lock = Mutex::new(store);
    let failure: Mutex<Option<Failure>> = Mutex::new(None);
    pool.install(|| {
        todo.par_iter().with_max_len(1).for_each(|&p| {
            if STOP.load(Ordering::SeqCst) {
                return;
            }
            let row = sweep.evaluate(p);
            let mut s = store_lock.lock().expect("store lock");
            if let Err(e) = s.append(p, row) {
                STOP.store(true, Ordering::SeqCst);
                failure
                    .lock()
                    .expect("failure lock")
                    .get_or_insert(store_failure(e));
                return;
            }
            drop(s);
            progress.lock().expect("progress lock").tick(1);
        });
    });
    progress.into_inner().expect("progress").finish();
    if let Some(f) = failure.into_inner().expect("failure") {
        return Err(f);
    }
    let store = store_lock.into_inner().expect("store");
    let computed = store.rows().len() - resumed;
    conclude(&sweep, store, &args.out, shard, (computed, started), args.quiet)
}

/// `rcons merge DIR… --out DIR`.
pub fn merge(dirs: &[PathBuf], out: &Path, quiet: bool) -> Result<(), Failure> {
    let started = Instant::now();
    check_sweep_out(out)?;
    let merged = store::merge(dirs, out).map_err(folder_failure)?;
    finish(
        &merged.header,
        &merged.axes,
        &merged.rows,
        out,
        Shard::WHOLE,
        (0, started),
        quiet,
    )
}
