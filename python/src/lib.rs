//! `robust_consensus._core`: the native half of the Python package.
//!
//! The public API is `robust_consensus/__init__.py`, which checks and
//! converts the arguments (NumPy arrays in, the argument named on a bad
//! one) and wraps the results; this module calls the library:
//!
//! | function | library |
//! |---|---|
//! | `mare` | [`robust_consensus::riccati::Mare`] |
//! | `analyze` | [`robust_consensus::analysis::analyze_with`] (the JSON of `rcons analyze --json`) |
//! | `exact` | the same with the exact analysis only |
//! | `trajectory` | [`robust_consensus::exact::Exact::mean_square_trajectory`] |
//! | `simulate` | [`robust_consensus::simulation::plan`] and [`robust_consensus::simulation::Simulator`], as `rcons simulate` |
//! | `sweep` | [`robust_consensus::sweep::Sweep::evaluate`] over every point, in memory |
//! | `design` | [`robust_consensus::design::compare`] (the JSON of `rcons design --json`) |
//!
//! Long calls (`analyze`, `exact`, `simulate`, `sweep`, `design`) run
//! without the GIL and answer Ctrl-C ([`run`]).

mod errors;
mod run;
mod scenario;

use std::sync::Arc;
use std::sync::atomic::Ordering;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::exact::{BestAlphaPolicy, ExactOptions};
use robust_consensus::linalg::Matrix;
use robust_consensus::riccati::Mare;
use robust_consensus::scenario::{InitialState, Objective, Scenario};
use robust_consensus::simulation::plan::{self, Overrides};
use robust_consensus::simulation::{RunError, Simulator};
use robust_consensus::sweep::Sweep;

use run::{Control, interruptible};

/// mimalloc: the linear algebra allocates many small matrices (a 2×2 MARE
/// spends half its time in glibc's aligned malloc and free otherwise).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
use scenario::PyScenario;

fn matrix(a: &PyReadonlyArray2<'_, f64>) -> Matrix {
    let v = a.as_array();
    Matrix::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)])
}

fn array2<'py>(py: Python<'py>, m: &Matrix) -> PyResult<Bound<'py, PyAny>> {
    let mut v = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            v.push(m[(i, j)]);
        }
    }
    Ok(PyArray1::from_vec(py, v)
        .reshape([m.nrows(), m.ncols()])?
        .into_any())
}

/// An array of shape `shape` from row-major values.
fn array<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(shape)?.into_any())
}

/// Runs `f` with faer's global parallelism sequential, then restores it.
///
/// faer's operators use the global setting, `Par::rayon(0)` by default;
/// from a thread outside the rayon pool every small product then waits on
/// a cross-thread latch: a 2×2 MARE took 140 µs that way, 30 µs without.
/// The MARE is solved with the GIL held, so no other call of this module
/// starts meanwhile; a worker of an earlier call that is still running (an
/// exact analysis left behind by Ctrl-C, or a simulation started by
/// another Python thread) may see the sequential setting for those
/// microseconds: faer then runs its products on one thread.
fn sequential<T>(f: impl FnOnce() -> T) -> T {
    let before = faer::get_global_parallelism();
    faer::set_global_parallelism(faer::Par::Seq);
    let out = f();
    faer::set_global_parallelism(before);
    out
}

/// Solves `P = AᵀPA + Q − γ·AᵀPB(BᵀPB + R)⁻¹BᵀPA`; returns `P`, `K`,
/// residuals, iterations and `γ` in a dict.
#[pyfunction]
#[pyo3(signature = (a, b, q, r, gamma))]
fn mare<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
    gamma: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let (problem, sol) = sequential(|| {
        let problem = Mare::new(matrix(&a), matrix(&b), matrix(&q), matrix(&r), gamma)?;
        let sol = problem.solve()?;
        Ok((problem, sol))
    })
    .map_err(|e| errors::riccati(py, &e, ""))?;
    let out = PyDict::new(py);
    out.set_item("P", array2(py, &sol.p)?)?;
    out.set_item("K", array2(py, &sol.k)?)?;
    out.set_item("residual", sol.residual)?;
    out.set_item("residual_max", sol.residual_max)?;
    out.set_item("iterations", sol.iterations)?;
    out.set_item("gamma", problem.gamma())?;
    Ok(out)
}

/// The JSON of `rcons analyze --json` (``best_alpha``: None = the CLI's
/// default, True = always, False = never).
#[pyfunction]
#[pyo3(signature = (scenario, exact, best_alpha))]
fn analyze(py: Python<'_>, scenario: &PyScenario, exact: bool, best_alpha: Option<bool>) -> PyResult<String> {
    let s = Arc::clone(&scenario.inner);
    let opts = AnalyzeOptions {
        exact,
        exact_options: ExactOptions {
            best_alpha: match best_alpha {
                None => BestAlphaPolicy::Auto,
                Some(true) => BestAlphaPolicy::Always,
                Some(false) => BestAlphaPolicy::Never,
            },
            ..ExactOptions::default()
        },
    };
    json_of(py, move || analyze_with(&s, opts).map(|(a, _)| a))
}

/// Runs `work` without the GIL ([`interruptible`]) and returns its result
/// as JSON text.
fn json_of<T: serde::Serialize>(
    py: Python<'_>,
    work: impl FnOnce() -> Result<T, robust_consensus::design::DesignError> + Send + 'static,
) -> PyResult<String> {
    let control = Control::default();
    match interruptible(py, None, 1, &control, move || {
        work().map(|v| serde_json::to_string(&v))
    })? {
        Ok(Ok(text)) => Ok(text),
        Ok(Err(e)) => Err(errors::internal(e)),
        Err(e) => Err(errors::design(py, &e)),
    }
}

/// The exact mean-square trajectory `D(k)`, `k = 0..=steps`, from the
/// scenario's initial states or from `x0` (`N` rows of `n`).
#[pyfunction]
#[pyo3(signature = (scenario, steps, x0))]
fn trajectory<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    steps: usize,
    x0: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut s: Scenario = (*scenario.inner).clone();
    let (na, n) = (s.graph.agents(), s.agent.states());
    if let Some(x0) = x0 {
        let v = x0.as_array();
        if v.nrows() != na || v.ncols() != n {
            return Err(errors::argument(
                py,
                "x0",
                format!(
                    "must be {na}×{n} (agents × states), found {}×{}",
                    v.nrows(),
                    v.ncols()
                ),
            ));
        }
        s.simulation.x0 = InitialState::Given((0..na).map(|i| (0..n).map(|c| v[(i, c)]).collect()).collect());
    }
    if na * n > TRAJECTORY_LIMIT {
        return Err(errors::argument(
            py,
            "scenario",
            format!(
                "N·n = {} exceeds {TRAJECTORY_LIMIT}: the exact D(k) costs (N·n)² memory and more per step",
                na * n
            ),
        ));
    }
    let control = Control::default();
    let d = interruptible(py, None, 1, &control, move || -> Result<Vec<f64>, String> {
        let no_exact = AnalyzeOptions {
            exact: false,
            ..AnalyzeOptions::default()
        };
        let (_, design) = analyze_with(&s, no_exact).map_err(|e| e.to_string())?;
        plan::exact_trajectory(&s, &design, &s.simulation.x0, steps).map_err(|e| e.to_string())
    })?
    .map_err(|e| errors::raise(py, "NotCovered", e, &[]))?;
    Ok(PyArray1::from_vec(py, d).into_any())
}

/// The largest `N·n` of [`trajectory`].
const TRAJECTORY_LIMIT: usize = 2000;

/// Everything a simulation returns, before it becomes Python objects.
struct SimOutput {
    result: robust_consensus::simulation::SimulationResult,
    exact: Option<Vec<f64>>,
    notes: Vec<String>,
    kernel: &'static str,
    links: usize,
    exact_spectral_radius: Option<f64>,
    opts: robust_consensus::simulation::RunOptions,
    threads: usize,
}

enum SimFailure {
    Design(robust_consensus::design::DesignError),
    Memory(String),
    Stopped,
}

/// `rcons simulate` without files: the same runs, bit for bit, as arrays.
#[pyfunction]
#[pyo3(signature = (scenario, runs, steps, seed, threads, save_runs, progress))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    runs: Option<usize>,
    steps: Option<usize>,
    seed: Option<u64>,
    threads: Option<usize>,
    save_runs: usize,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let overrides = Overrides {
        runs,
        steps,
        seed,
        threads,
        save_runs,
        ..Overrides::default()
    };
    overrides
        .check()
        .map_err(|e| errors::argument(py, e.name, e.problem.clone()))?;
    let s = Arc::clone(&scenario.inner);
    let control = Control::default();
    let mut opts = overrides.options(&s);
    opts.stop = Some(Arc::clone(&control.stop));
    let total = opts.runs;
    let worker = control.clone();
    let out = interruptible(py, progress.as_ref(), total, &control, move || {
        let threads = overrides.thread_count();
        plan::check_memory(&s, &opts, threads, "save_runs").map_err(SimFailure::Memory)?;
        let (analysis, design) = plan::prepare(&s).map_err(SimFailure::Design)?;
        let sim = Simulator::new(&s, &design, overrides.sampling);
        let pool = run::pool(Some(threads)).map_err(SimFailure::Memory)?;
        let done = Arc::clone(&worker.done);
        let result = pool
            .install(|| sim.run(&opts, &|d| done.store(d, Ordering::Relaxed)))
            .map_err(|e| match e {
                RunError::Stopped => SimFailure::Stopped,
                other => SimFailure::Memory(other.to_string()),
            })?;
        let mut notes = Vec::new();
        let exact = plan::exact_mean_square(&s, &design, analysis.exact.as_ref(), &opts)
            .map_err(|n| notes.push(n))
            .ok();
        Ok(SimOutput {
            result,
            exact,
            notes,
            kernel: sim.kernel_name(),
            links: sim.links(),
            exact_spectral_radius: analysis
                .exact
                .as_ref()
                .filter(|e| !e.skipped)
                .and_then(|e| e.spectral_radius),
            opts,
            threads,
        })
    })?;
    let o = match out {
        Ok(o) => o,
        Err(SimFailure::Design(e)) => return Err(errors::design(py, &e)),
        Err(SimFailure::Memory(m)) => return Err(pyo3::exceptions::PyMemoryError::new_err(m)),
        // Only the stop flag makes this, and only after the caller left.
        Err(SimFailure::Stopped) => return Err(pyo3::exceptions::PyKeyboardInterrupt::new_err("stopped")),
    };
    sim_dict(py, o, scenario)
}

fn sim_dict<'py>(py: Python<'py>, o: SimOutput, scenario: &PyScenario) -> PyResult<Bound<'py, PyDict>> {
    let (na, n) = (scenario.inner.graph.agents(), scenario.inner.agent.states());
    let r = o.result;
    let t = r.steps;
    let d = PyDict::new(py);
    d.set_item("mean_square", PyArray1::from_vec(py, r.mean_square.clone()))?;
    d.set_item("std_error", PyArray1::from_vec(py, r.std_error.clone()))?;
    let interval: Vec<f64> = r.interval.iter().flat_map(|p| [p[0], p[1]]).collect();
    d.set_item("interval", array(py, interval, &[t + 1, 2])?)?;
    d.set_item(
        "alive",
        PyArray1::from_vec(py, r.alive.iter().map(|&a| a as u64).collect::<Vec<u64>>()),
    )?;
    d.set_item(
        "exact",
        match o.exact {
            Some(e) => PyArray1::from_vec(py, e).into_any(),
            None => py.None().into_bound(py),
        },
    )?;
    // A switching network: the fraction of the runs alive in each mode,
    // steps × modes (None otherwise).
    if r.mode_occupancy.is_empty() {
        d.set_item("mode_occupancy", py.None())?;
    } else {
        let s = r.mode_occupancy[0].len();
        let flat: Vec<f64> = r.mode_occupancy.iter().flatten().copied().collect();
        d.set_item("mode_occupancy", array(py, flat, &[t + 1, s])?)?;
    }
    let rec = r.recorded_steps.len();
    d.set_item(
        "relative_steps",
        PyArray1::from_vec(
            py,
            r.recorded_steps.iter().map(|&k| k as u64).collect::<Vec<u64>>(),
        ),
    )?;
    d.set_item(
        "mean_relative",
        array(py, r.mean_relative.clone(), &[rec, na, n])?,
    )?;
    if !r.saved.is_empty() {
        // Every saved run on the full step grid; NaN after a divergence.
        let per = (t + 1) * na * n;
        let mut v = vec![f64::NAN; r.saved.len() * per];
        for (q, run) in r.saved.iter().enumerate() {
            let steps = run.disagreement.len().min(t + 1);
            let len = (steps * na * n).min(run.path.len());
            v[q * per..q * per + len].copy_from_slice(&run.path[..len]);
        }
        d.set_item("runs", array(py, v, &[r.saved.len(), t + 1, na, n])?)?;
    } else {
        d.set_item("runs", py.None())?;
    }
    let info = PyDict::new(py);
    info.set_item("runs", o.opts.runs)?;
    info.set_item("steps", t)?;
    info.set_item("seed", o.opts.seed)?;
    info.set_item("threads", o.threads)?;
    info.set_item("noise_sampling", o.kernel)?;
    info.set_item("links", o.links)?;
    info.set_item("diverged_runs", r.diverged.len())?;
    info.set_item("first_divergence_step", r.diverged.iter().map(|x| x.step).min())?;
    info.set_item("decay_rate", r.decay_rate)?;
    info.set_item("decay_window", (r.decay_window[0], r.decay_window[1]))?;
    info.set_item("largest_run_share", r.largest_share)?;
    info.set_item("exact_spectral_radius", o.exact_spectral_radius)?;
    info.set_item("notes", o.notes)?;
    info.set_item("wall_seconds", r.wall_seconds)?;
    info.set_item("link_updates", r.link_updates)?;
    info.set_item(
        "link_updates_per_second",
        r.link_updates / r.wall_seconds.max(1e-12),
    )?;
    d.set_item("info", info)?;
    Ok(d)
}

/// Every point of the scenario's `[sweep]`: the header and rows of
/// `results.csv`, in point order.
#[pyfunction]
#[pyo3(signature = (scenario, threads, progress))]
fn sweep<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    threads: Option<usize>,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<(String, Vec<String>)> {
    if threads == Some(0) {
        return Err(errors::argument(py, "threads", "must be at least 1"));
    }
    let sweep = Sweep::from_toml(&scenario.text, scenario.base()).map_err(|e| errors::sweep(py, &e))?;
    let pool = run::pool(threads).map_err(errors::internal)?;
    let control = Control::default();
    let worker = control.clone();
    let total = sweep.points();
    let rows = interruptible(py, progress.as_ref(), total, &control, move || {
        pool.install(|| {
            (0..sweep.points())
                .into_par_iter()
                .with_max_len(1)
                .map(|p| {
                    if worker.stop.load(Ordering::Relaxed) {
                        return None;
                    }
                    let row = sweep.evaluate(p);
                    worker.done.fetch_add(1, Ordering::Relaxed);
                    Some(row)
                })
                .collect::<Option<Vec<String>>>()
                .map(|rows| (sweep.header(), rows))
        })
    })?;
    rows.ok_or_else(|| pyo3::exceptions::PyKeyboardInterrupt::new_err("stopped"))
}

/// The JSON of `rcons design --json`.
#[pyfunction]
#[pyo3(signature = (scenario, objective))]
fn design(py: Python<'_>, scenario: &PyScenario, objective: Option<String>) -> PyResult<String> {
    let objective = match objective.as_deref() {
        None => match scenario.inner.protocol.gain {
            robust_consensus::scenario::GainRule::ExactOptimal(o) => o,
            _ => Objective::CriticalScale,
        },
        Some(name) => Objective::from_name(name).ok_or_else(|| {
            errors::argument(
                py,
                "objective",
                format!("{name:?}: expected \"critical-scale\", \"decay\" or \"delivery\""),
            )
        })?,
    };
    let s = Arc::clone(&scenario.inner);
    json_of(py, move || robust_consensus::design::compare(&s, objective))
}

/// The JSON of the critical transition probability `p_ij` (modes
/// 1-based), as `rcons analyze --critical-transition i,j` adds it to the
/// switching report; the protocol (α, K) is the scenario's design.
#[pyfunction]
#[pyo3(signature = (scenario, i, j))]
fn critical_transition(py: Python<'_>, scenario: &PyScenario, i: usize, j: usize) -> PyResult<String> {
    if scenario.inner.markov.is_none() {
        return Err(errors::argument(
            py,
            "scenario",
            "needs a Markov-switching scenario ([markov] section)",
        ));
    }
    let s = Arc::clone(&scenario.inner);
    let control = Control::default();
    let out = interruptible(py, None, 1, &control, move || {
        let opts = AnalyzeOptions {
            exact: false,
            ..AnalyzeOptions::default()
        };
        analyze_with(&s, opts)
            .map(|(_, d)| robust_consensus::exact::switching::critical_transition(&s, d.alpha, &d.k, i, j))
    })?;
    match out {
        Err(e) => Err(errors::design(py, &e)),
        Ok(Err(e)) => Err(errors::argument(py, "i, j", e)),
        Ok(Ok(ct)) => serde_json::to_string(&ct).map_err(errors::internal),
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_function(wrap_pyfunction!(mare, m)?)?;
    m.add_function(wrap_pyfunction!(analyze, m)?)?;
    m.add_function(wrap_pyfunction!(trajectory, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(design, m)?)?;
    m.add_function(wrap_pyfunction!(critical_transition, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
