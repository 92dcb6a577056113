//! What `rcons sweep` shares between one process ([`crate::sweep`]) and
//! MPI ranks (`crate::sweep_mpi`, cargo feature `mpi`): the options, loading
//! the file, the thread pool, Ctrl-C, progress, the failures of the store,
//! and closing a run (rewriting `results.csv`, the figures, the last lines).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use robust_consensus::sweep::Sweep;
use robust_consensus::sweep::store::{self, Layout, RESULTS_FILE, Shard, Store};

use crate::{Failure, bad_input};

/// Refuses a sweep folder `out` that cannot take `results.csv` and
/// `sweep.json` ([`crate::check_out`]), before any work.
pub(crate) fn check_sweep_out(out: &Path) -> Result<(), Failure> {
    crate::check_out(out, &[RESULTS_FILE, store::SWEEP_FILE])
}

/// Set by Ctrl-C: finish the points in progress, start no new one.
pub(crate) static STOP: AtomicBool = AtomicBool::new(false);

/// Options of `rcons sweep`.
pub struct Args {
    pub file: PathBuf,
    pub out: PathBuf,
    pub shard: Option<String>,
    pub threads: Option<usize>,
    pub quiet: bool,
}

pub(crate) fn internal(e: impl std::fmt::Display) -> Failure {
    Failure {
        status: 1,
        message: e.to_string(),
    }
}

/// What a store error means for the exit status: I/O is internal, a
/// refusal is bad input.
pub(crate) fn store_failure(e: store::StoreError) -> Failure {
    match e {
        store::StoreError::Io { .. } => internal(e),
        _ => bad_input(e),
    }
}

/// An error opening or merging folders: all of them, I/O included, are
/// about the folders the user named (exit 2).
pub(crate) fn folder_failure(e: store::StoreError) -> Failure {
    bad_input(e)
}

/// Ctrl-C: the first stops after the current points, the second exits at
/// once (rows already written are complete; the rerun resumes from them).
pub(crate) fn install_interrupt() {
    let _ = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            eprintln!("\ninterrupted again: exiting now");
            std::process::exit(130);
        }
        eprintln!("\ninterrupt: finishing the points in progress (Ctrl-C again to stop at once)…");
    });
}

/// Points done, on a terminal as a bar, otherwise as a line every 5 %.
pub(crate) struct Progress {
    bar: Option<ProgressBar>,
    plain: bool,
    total: usize,
    done: usize,
    fresh: usize,
    next_line: usize,
    start: Instant,
}

impl Progress {
    pub(crate) fn new(total: usize, done: usize, quiet: bool) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (!quiet && terminal).then(|| {
            let b = ProgressBar::new(total as u64);
            b.set_style(
                ProgressStyle::with_template("points {pos}/{len} [{bar:40}] {per_sec} eta {eta}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            b.set_position(done as u64);
            b.reset_eta();
            b
        });
        let step = total.div_ceil(20).max(1);
        Progress {
            bar,
            plain: !quiet && !terminal,
            total,
            done,
            fresh: 0,
            next_line: (done / step + 1) * step,
            start: Instant::now(),
        }
    }

    pub(crate) fn tick(&mut self, n: usize) {
        self.done += n;
        self.fresh += n;
        if let Some(b) = &self.bar {
            b.set_position(self.done as u64);
        }
        if self.plain && self.done >= self.next_line.min(self.total) {
            let step = self.total.div_ceil(20).max(1);
            while self.next_line <= self.done {
                self.next_line += step;
            }
            let secs = self.start.elapsed().as_secs_f64();
            let rate = self.fresh as f64 / secs.max(1e-9);
            let eta = (self.total - self.done) as f64 / rate.max(1e-12);
            eprintln!(
                "sweep: {}/{} points ({:.0} %), {:.3} points/s, eta {}",
                self.done,
                self.total,
                100.0 * self.done as f64 / self.total.max(1) as f64,
                rate,
                human(eta)
            );
        }
    }

    pub(crate) fn finish(self) {
        if let Some(b) = self.bar {
            b.finish_and_clear();
        }
    }
}

fn human(secs: f64) -> String {
    if !secs.is_finite() {
        return "unknown".into();
    }
    let s = secs.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {} min", s / 3600, (s % 3600) / 60),
    }
}

pub(crate) fn load(file: &Path) -> Result<Sweep, Failure> {
    Sweep::from_file(file).map_err(|e| bad_input(format!("{}: {e}", file.display())))
}

/// The shard of the command line, else of a Slurm array task, else all.
pub(crate) fn shard_of(spec: Option<&str>) -> Result<Shard, Failure> {
    match spec {
        Some(s) => Shard::parse(s).map_err(|e| bad_input(format!("--shard {e}"))),
        None => Ok(Shard::from_slurm(|k| std::env::var(k).ok())
            .map_err(bad_input)?
            .unwrap_or(Shard::WHOLE)),
    }
}

pub(crate) fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool, Failure> {
    if threads == Some(0) {
        return Err(bad_input("--threads must be at least 1"));
    }
    let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(internal)
}

/// Rewrites `results.csv` in point order; then either says how to resume
/// (status 130) or closes the run with [`finish`].
pub(crate) fn conclude(
    sweep: &Sweep,
    store: Store,
    out: &Path,
    shard: Shard,
    work: (usize, Instant),
    quiet: bool,
) -> Result<(), Failure> {
    let total = store.shard_points();
    let rows = store.finish().map_err(store_failure)?;
    if rows.len() < total {
        return Err(Failure {
            status: 130,
            message: format!(
                "stopped: {} of {total} points are in {}; rerun the same command to resume",
                rows.len(),
                out.join(RESULTS_FILE).display()
            ),
        });
    }
    finish(
        &sweep.header(),
        &Layout::of(sweep).axes,
        &rows,
        out,
        shard,
        work,
        quiet,
    )
}

/// The closing lines and, for a whole sweep, the figures.
pub(crate) fn finish(
    header: &str,
    axes: &[(String, Vec<f64>)],
    rows: &BTreeMap<usize, String>,
    out: &Path,
    shard: Shard,
    (computed, started): (usize, Instant),
    quiet: bool,
) -> Result<(), Failure> {
    let columns = crate::sweep_plot::Columns::parse(header, rows);
    let figures = if shard == Shard::WHOLE {
        crate::sweep_plot::figures(out, axes, &columns).map_err(internal)?
    } else {
        crate::sweep_plot::Figures {
            files: Vec::new(),
            note: Some(format!("shard {shard}: figures are drawn after rcons merge")),
        }
    };
    if quiet {
        return Ok(());
    }
    let secs = started.elapsed().as_secs_f64();
    let (stable, total) = crate::sweep_plot::stable_count(&columns);
    println!(
        "sweep: {} points in {} ({computed} computed in {:.2} s)",
        rows.len(),
        out.join(RESULTS_FILE).display(),
        secs
    );
    if let Some(stable) = stable {
        println!("exact: mean-square stable at {stable} of {total} points");
    }
    for f in &figures.files {
        println!("wrote {}", f.display());
    }
    if let Some(n) = figures.note {
        println!("note: {n}");
    }
    Ok(())
}
