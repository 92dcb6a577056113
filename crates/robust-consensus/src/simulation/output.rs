//! The files `rcons simulate` writes into its output folder.
//!
//! Numbers are written in Rust's shortest round-trip form, so equal results
//! give equal bytes.
//!
//! * **`mean_square.csv`** — header
//!   `step,mean_square,std_error,interval_low,interval_high,runs[,exact]`,
//!   one row per step `k = 0..=T`: the estimate of `D(k)`, its plain standard
//!   error, the batch-means 95 % interval ([`super::stats`]), the number of
//!   runs alive at k, and (when computed) the exact `D(k)` of the
//!   second-moment recursion (for a Markov-switching network, the coupled
//!   recursion of [`crate::exact::switching`]), then for a switching
//!   network one column `mode_<name>` per mode: the fraction of the runs
//!   alive at k that are in that mode. Empty cells where a value
//!   does not exist (no run alive, a single run).
//! * **`mean_relative.csv`** — header `step,agent,component,mean`: the mean
//!   over the runs of `x_i(k) − x_1(k)` (agents and components numbered from
//!   1), at every recorded step. All steps are recorded unless
//!   `(T + 1)·N·n` exceeds [`RELATIVE_VALUES_LIMIT`]; then every `s`-th step,
//!   with `s` the smallest stride that fits, and the summary says so.
//! * **`runs.csv`** (only with `--save-runs K`) — header
//!   `run,step,agent,component,value`: the full sample paths of runs
//!   `0..K` (from 0), up to the step before a divergence.
//! * **`summary.json`** — see [`Summary`].
//!
//! **Non-finite values, one rule for every file** (the same as `rcons
//! analyze --json`, [`crate::analysis`]): a number is never written as
//! `inf` or `NaN`. In CSV a value that does not exist (the interval of one
//! run, `D(k)` when no run is alive) is an empty cell. In JSON it is
//! `null`, with the reason next to it: in `summary.json` the pairs
//! `null_reasons` (`[field, reason]`, e.g. `["mean_square_final", "every
//! run diverged …"]`); in the analysis a `*_note` field (`critical_scale_note`,
//! `best_alpha.max_scale_note`, …). An unbounded quantity (s* without
//! noise, a margin with `M(A) = 1`) is `null` with its note saying
//! "unbounded".

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use super::SimulationResult;
use super::stats::Divergence;

/// The most values `mean_relative.csv` holds before steps are thinned.
pub const RELATIVE_VALUES_LIMIT: usize = 500_000;

/// The stride of recorded relative states for `N` agents of dimension `n`
/// and `T` steps.
pub fn relative_stride(agents: usize, n: usize, steps: usize) -> usize {
    (steps.saturating_add(1).saturating_mul(agents).saturating_mul(n))
        .div_ceil(RELATIVE_VALUES_LIMIT)
        .max(1)
}

/// A CSV cell: the value, or nothing when it is not finite.
struct Cell(f64);

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_finite() {
            write!(f, "{}", self.0)
        } else {
            Ok(())
        }
    }
}

/// Writes `mean_square.csv`; `exact` is the exact `D(k)` when computed,
/// `modes` the mode names of a switching network (its occupancy columns).
pub fn write_mean_square(
    path: &Path,
    r: &SimulationResult,
    exact: Option<&[f64]>,
    modes: &[String],
) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(out, "step,mean_square,std_error,interval_low,interval_high,runs")?;
    if exact.is_some() {
        write!(out, ",exact")?;
    }
    let occupancy = !r.mode_occupancy.is_empty();
    if occupancy {
        for m in modes {
            write!(out, ",mode_{m}")?;
        }
    }
    writeln!(out)?;
    for k in 0..=r.steps {
        write!(
            out,
            "{k},{},{},{},{},{}",
            Cell(r.mean_square[k]),
            Cell(r.std_error[k]),
            Cell(r.interval[k][0]),
            Cell(r.interval[k][1]),
            r.alive[k]
        )?;
        if let Some(e) = exact {
            // No exact value past its end: an empty cell.
            write!(out, ",{}", Cell(e.get(k).copied().unwrap_or(f64::NAN)))?;
        }
        if occupancy {
            for v in &r.mode_occupancy[k] {
                write!(out, ",{}", Cell(*v))?;
            }
        }
        writeln!(out)?;
    }
    out.flush()
}

/// Writes `mean_relative.csv`.
pub fn write_mean_relative(
    path: &Path,
    r: &SimulationResult,
    agents: usize,
    n: usize,
) -> std::io::Result<()> {
    use rayon::prelude::*;
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "step,agent,component,mean")?;
    // Formatting the numbers is the cost (half a million rows on the
    // benchmark ring): blocks of agents are formatted in parallel and
    // written in order, so the bytes are those of a sequential loop.
    const BLOCK: usize = 4096;
    for (ri, &k) in r.recorded_steps.iter().enumerate() {
        let texts: Vec<String> = (0..agents.div_ceil(BLOCK))
            .into_par_iter()
            .map(|b| {
                use std::fmt::Write as _;
                let mut text = String::with_capacity(BLOCK * n * 48);
                for i in b * BLOCK..((b + 1) * BLOCK).min(agents) {
                    for c in 0..n {
                        let v = r.mean_relative[(ri * agents + i) * n + c];
                        // Writing into a String cannot fail.
                        let _ = writeln!(text, "{k},{},{},{}", i + 1, c + 1, Cell(v));
                    }
                }
                text
            })
            .collect();
        for t in texts {
            out.write_all(t.as_bytes())?;
        }
    }
    out.flush()
}

/// Writes `runs.csv` (the saved sample paths).
pub fn write_runs(path: &Path, r: &SimulationResult, agents: usize, n: usize) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "run,step,agent,component,value")?;
    for rec in &r.saved {
        for (k, state) in rec.path.chunks(agents * n).enumerate() {
            if k >= rec.disagreement.len() {
                break;
            }
            for i in 0..agents {
                for c in 0..n {
                    writeln!(out, "{},{k},{},{},{}", rec.run, i + 1, c + 1, state[i * n + c])?;
                }
            }
        }
    }
    out.flush()
}

/// The reasons why `D(T)`, its interval or its standard error do not
/// exist (for [`Summary::null_reasons`]): every run diverged, or one run has
/// no spread.
pub fn null_reasons(
    final_value: f64,
    interval: [f64; 2],
    std_error: f64,
    runs: usize,
) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    if !final_value.is_finite() {
        out.push((
            "mean_square_final",
            "every run diverged before the last step (see diverged): D(T) of the surviving runs does not exist".to_string(),
        ));
    }
    let why = if !final_value.is_finite() {
        "no run survived to the last step".to_string()
    } else if runs < 2 {
        format!("{runs} run: a spread needs at least 2")
    } else {
        "too few runs survived to the last step for the batch means".to_string()
    };
    if !(interval[0].is_finite() && interval[1].is_finite()) {
        out.push(("mean_square_final_interval", why.clone()));
    }
    if !std_error.is_finite() {
        out.push(("mean_square_final_std_error", why));
    }
    out
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary<S: Serialize> {
    /// The scenario as understood: the analysis of `rcons analyze --json`.
    pub scenario: S,
    /// `R`.
    pub runs: usize,
    /// `T`.
    pub steps: usize,
    /// Seed.
    pub seed: u64,
    /// `"given"` or `"random"` (with `x0_scale`).
    pub x0: String,
    /// Random initial states' standard deviation.
    pub x0_scale: Option<f64>,
    /// The inner loop used.
    pub noise_sampling: &'static str,
    /// Worker threads.
    pub threads: usize,
    /// Number of diverged runs.
    pub diverged_runs: usize,
    /// The earliest divergence step.
    pub first_divergence_step: Option<usize>,
    /// Every diverged run and its step (at most 100 listed).
    pub diverged: Vec<Divergence>,
    /// What the statistics are over.
    pub statistics_over: String,
    /// `D(0)` and `D(T)` estimates.
    pub mean_square_initial: f64,
    /// `D(T)`.
    pub mean_square_final: f64,
    /// Its batch-means interval.
    pub mean_square_final_interval: [f64; 2],
    /// Its plain standard error.
    pub mean_square_final_std_error: f64,
    /// Why a field above is null: `(field, reason)` pairs (the rule for
    /// non-finite values: module docs).
    pub null_reasons: Vec<(&'static str, String)>,
    /// Empirical decay rate of `D(k)` per step.
    pub decay_rate: Option<f64>,
    /// The steps it is fitted over.
    pub decay_window: [usize; 2],
    /// The exact spectral radius, when computed.
    pub exact_spectral_radius: Option<f64>,
    /// Largest single run's share of `Σ ‖ξ(T)‖²`.
    pub largest_run_share: Option<f64>,
    /// Notes on the statistics (heavy tails, skipped output).
    pub notes: Vec<String>,
    /// Steps of `mean_relative.csv`: every `relative_stride`-th.
    pub relative_stride: usize,
    /// Wall time of the runs, seconds.
    pub wall_seconds: f64,
    /// Wall time of the whole command (analysis, runs, files), seconds.
    pub total_seconds: f64,
    /// Directed links.
    pub links: usize,
    /// `links × R × T`.
    pub link_updates: f64,
    /// `link_updates / wall_seconds`.
    pub link_updates_per_second: f64,
    /// Files written.
    pub files: Vec<String>,
    /// A Markov-switching network: the fraction of the runs alive in each
    /// mode at every step (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode_occupancy: Option<ModeOccupancy>,
}

/// The modes the runs of a switching network were in.
#[derive(Debug, Clone, Serialize)]
pub struct ModeOccupancy {
    /// The modes' names.
    pub modes: Vec<String>,
    /// `[k][s]`: the fraction of the runs alive at step `k` in mode `s`.
    pub per_step: Vec<Vec<f64>>,
    /// The stationary distribution of the chain, for comparison.
    pub stationary: Vec<f64>,
}
