//! What a front end runs: the scenario's `[simulation]` settings with the
//! caller's overrides (runs, steps, seed, saved runs), the memory the run
//! needs before it starts, and the exact `D(k)` drawn beside the estimate.
//!
//! `rcons simulate` and the Python module's `simulate` both build their runs
//! here, so the same scenario, overrides and seed give the same bits from
//! either.

use crate::analysis::{AnalyzeOptions, analyze_with};
use crate::design::{Design, DesignError};
use crate::exact::{
    Exact, ExactReport, NotCovered, TRAJECTORY_DIMENSION_LIMIT, initial_covariance, model_of,
};
use crate::limits;
use crate::scenario::{InitialState, Scenario};

use super::{NoiseSampling, RunOptions, output};

/// The caller's changes to the scenario's `[simulation]` settings.
#[derive(Debug, Clone, Copy, Default)]
pub struct Overrides {
    /// Number of runs (`simulation.runs` otherwise).
    pub runs: Option<usize>,
    /// Steps per run (`simulation.steps` otherwise).
    pub steps: Option<usize>,
    /// Seed (`simulation.seed` otherwise).
    pub seed: Option<u64>,
    /// Worker threads (all cores otherwise; results do not depend on it).
    pub threads: Option<usize>,
    /// Keep the full sample paths of the first runs (at most `runs`).
    pub save_runs: usize,
    /// How Gaussian link noise is drawn.
    pub sampling: NoiseSampling,
}

/// An override out of range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{name} {problem}")]
pub struct OverrideError {
    /// `"runs"`, `"steps"` or `"threads"`.
    pub name: &'static str,
    /// What is wrong.
    pub problem: String,
}

impl Overrides {
    /// Refuses zero and values beyond the limits of [`crate::limits`].
    ///
    /// # Errors
    ///
    /// The first override out of range.
    pub fn check(&self) -> Result<(), OverrideError> {
        for (name, v, top) in [
            ("runs", self.runs, limits::MAX_RUNS),
            ("steps", self.steps, limits::MAX_STEPS),
            ("threads", self.threads, limits::MAX_THREADS),
        ] {
            match v {
                Some(0) => {
                    return Err(OverrideError {
                        name,
                        problem: "must be at least 1".into(),
                    });
                }
                Some(v) if v > top => {
                    return Err(OverrideError {
                        name,
                        problem: format!("= {v}: at most {top}"),
                    });
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The threads the run uses.
    pub fn thread_count(&self) -> usize {
        self.threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }

    /// The scenario's settings with these overrides (a new step count
    /// recomputes the stride of the recorded relative states).
    pub fn options(&self, s: &Scenario) -> RunOptions {
        let mut opts = RunOptions::from_scenario(s);
        if let Some(r) = self.runs {
            opts.runs = r;
        }
        if let Some(t) = self.steps {
            opts.steps = t;
            opts.relative_stride = output::relative_stride(s.graph.agents(), s.agent.states(), t);
        }
        if let Some(seed) = self.seed {
            opts.seed = seed;
        }
        opts.sampling = self.sampling;
        opts.save_runs = self.save_runs.min(opts.runs);
        opts
    }
}

/// Bytes a run set needs, `(total, of which the saved runs)`: the saved
/// runs (kept to the end), every run's `D(k)` of the blocks in flight (8
/// runs each, two blocks per thread), the statistics, the recorded mean
/// states, and the lane blocks' states.
pub fn memory_needed(s: &Scenario, opts: &RunOptions, threads: usize) -> (f64, f64) {
    let (na, ns) = (s.graph.agents() as f64, s.agent.states() as f64);
    let threads = threads as f64;
    let steps1 = opts.steps as f64 + 1.0;
    let saved = 8.0 * opts.save_runs as f64 * steps1 * na * ns;
    let recorded = 8.0 * steps1 * (16.0 * threads + 64.0)
        + 8.0 * output::RELATIVE_VALUES_LIMIT as f64 * (threads + 2.0)
        + threads * 2.0 * 64.0 * na * (4.0 * ns + 4.0);
    (saved + recorded, saved)
}

/// Refuses a run set that needs more than 80 % of the memory the process
/// may use ([`memory_needed`]), before any work: the message names the
/// sizes, with `save_flag` the caller's name of `save_runs`
/// (`--save-runs`, `save_runs`).
///
/// # Errors
///
/// The message.
pub fn check_memory(s: &Scenario, opts: &RunOptions, threads: usize, save_flag: &str) -> Result<(), String> {
    let (needed, saved) = memory_needed(s, opts, threads);
    let memory = limits::machine_memory();
    if needed > 0.8 * memory {
        return Err(format!(
            "{} runs × {} steps on {} agents ({save_flag} {}): the simulation needs about {} ({} for the saved runs); this machine lets the process use {}",
            opts.runs,
            opts.steps,
            s.graph.agents(),
            opts.save_runs,
            limits::gigabytes(needed),
            limits::gigabytes(saved),
            limits::gigabytes(memory)
        ));
    }
    Ok(())
}

/// The analysis a simulation starts from (theorems and the exact analysis
/// with default options) and its design.
///
/// # Errors
///
/// The design's error (no MARE solution, no spectrum for an α rule).
pub fn prepare(s: &Scenario) -> Result<(crate::analysis::Analysis, Design), DesignError> {
    analyze_with(s, AnalyzeOptions::default())
}

/// The exact `D(k)`, `k = 0..=opts.steps`, from the runs' initial states,
/// where the exact analysis ran (`exact`) and `N·n` is at most
/// [`TRAJECTORY_DIMENSION_LIMIT`]; otherwise why not (a note).
///
/// # Errors
///
/// The note saying why there is no exact `D(k)`.
pub fn exact_mean_square(
    s: &Scenario,
    design: &Design,
    exact: Option<&ExactReport>,
    opts: &RunOptions,
) -> Result<Vec<f64>, String> {
    let dim = s.graph.agents() * s.agent.states();
    if s.markov.is_some() {
        if dim > TRAJECTORY_DIMENSION_LIMIT {
            return Err(format!(
                "exact D(k) not computed: N·n = {dim} exceeds {TRAJECTORY_DIMENSION_LIMIT} (its cost grows as (N·n)³ per step and mode)"
            ));
        }
        return crate::exact::switching::mean_square_trajectory(
            s,
            design.alpha,
            &design.k,
            &opts.x0,
            opts.steps,
        )
        .map_err(|e| format!("exact D(k) not available: {e}"));
    }
    match exact {
        Some(e) if e.skipped => Err(format!(
            "exact D(k) not available: {}",
            e.reason
                .clone()
                .unwrap_or_else(|| "the exact analysis did not run".into())
        )),
        None => Err("exact D(k) not available: the exact analysis did not run".into()),
        Some(_) if dim > TRAJECTORY_DIMENSION_LIMIT => Err(format!(
            "exact D(k) not computed: N·n = {dim} exceeds {TRAJECTORY_DIMENSION_LIMIT} (its cost grows as (N·n)² per step)"
        )),
        Some(_) => exact_trajectory(s, design, &opts.x0, opts.steps)
            .map_err(|e| format!("exact D(k) not available: {e}")),
    }
}

/// The exact `D(k)`, `k = 0..=steps`, of the second-moment recursion from
/// the initial states `x0` (a random start: its covariance), at any size.
///
/// # Errors
///
/// Where the exact analysis does not cover the scenario.
pub fn exact_trajectory(
    s: &Scenario,
    design: &Design,
    x0: &InitialState,
    steps: usize,
) -> Result<Vec<f64>, NotCovered> {
    let m = model_of(s, &s.channels, design)?;
    let cov = initial_covariance(&with_x0(s, x0), &m);
    Ok(Exact::new(m).mean_square_trajectory(&cov, steps))
}

/// The scenario with the run's initial states (the exact recursion reads
/// them from the scenario).
fn with_x0(s: &Scenario, x0: &InitialState) -> Scenario {
    let mut c = s.clone();
    c.simulation.x0 = x0.clone();
    c
}
