//! The documented upper bounds of every count and magnitude a scenario may
//! give, checked before any work.
//!
//! They keep every derived quantity finite (σ², μ, α, the theorems'
//! left-hand sides, the MARE, the states) and every allocation within a
//! machine: past them the tool refuses the input with the field named
//! (exit 2), never a panic, an abort or a verdict computed from `inf`.
//!
//! | what | bound | why |
//! |---|---|---|
//! | `graph.agents` | [`MAX_AGENTS`] = 10⁷ | the Laplacian, spectra and states of 10⁷ agents fit in a few GB |
//! | directed links (from the family, before it is built) | [`MAX_LINKS`] = 10⁸ | 1.6 GB of links; a complete graph stops at about 10⁴ agents |
//! | `simulation.runs`, `--runs` | [`MAX_RUNS`] = 10⁹ | |
//! | `simulation.steps`, `--steps` | [`MAX_STEPS`] = 10⁸ | |
//! | `--threads`, `[sweep]` `--threads` | [`MAX_THREADS`] = 1024 | |
//! | sweep points (and the steps of one axis) | [`MAX_SWEEP_POINTS`] = 10⁷ | one row each in `results.csv`; checked before `sweep.json` is written |
//! | a variance `σ²` (given, or of a channel model) | [`MAX_VARIANCE`] = 10¹² | `α²σ²λ` and the MARE stay finite |
//! | `protocol.alpha` | [`MAX_ALPHA`] = 10⁶ | |
//! | matrix entries, `x0`, `x0_scale` | [`MAX_MAGNITUDE`] = 10¹⁰⁰ | squares and products of a few stay finite |
//! | Rice `k_factor` | [`MAX_K_FACTOR`] = 10⁸ | beyond, `E R` and `Ω/μ² − 1` lose all digits (the channel is then noise-free) |
//! | Rice `omega` | [`MIN_MAGNITUDE`] = 10⁻¹⁰⁰ to [`MAX_MAGNITUDE`] | |
//!
//! A graph family's links times [`BYTES_PER_LINK`] must fit in 80 % of
//! [`machine_memory`] before the family is generated. Memory that a run implies (the simulation's recorded statistics and
//! saved runs, the exact analysis) is checked against
//! [`machine_memory`] where it is allocated.

/// Most agents.
pub const MAX_AGENTS: usize = 10_000_000;
/// Most directed links.
pub const MAX_LINKS: usize = 100_000_000;
/// Most Monte Carlo runs.
pub const MAX_RUNS: usize = 1_000_000_000;
/// Most steps.
pub const MAX_STEPS: usize = 100_000_000;
/// Most worker threads.
pub const MAX_THREADS: usize = 1024;
/// Most points of a sweep.
pub const MAX_SWEEP_POINTS: u64 = 10_000_000;
/// Largest variance.
pub const MAX_VARIANCE: f64 = 1e12;
/// Largest α.
pub const MAX_ALPHA: f64 = 1e6;
/// Largest magnitude of a matrix entry, an initial state or a scale.
pub const MAX_MAGNITUDE: f64 = 1e100;
/// Smallest positive magnitude of a scale parameter (Rice Ω).
pub const MIN_MAGNITUDE: f64 = 1e-100;
/// Bytes per directed link that building and analysing a graph takes at
/// its peak (measured: a complete graph of 7000 agents, 4.9·10⁷ links,
/// peaked at 3.3 GB), checked against [`machine_memory`] before a family
/// is generated.
pub const BYTES_PER_LINK: f64 = 70.0;
/// Largest Rice K-factor.
pub const MAX_K_FACTOR: f64 = 1e8;

/// The memory this process may use, bytes: the machine's (`MemTotal` of
/// `/proc/meminfo`; 16 GiB where it cannot be read), or less where the
/// address-space or data-size limit of the process (`ulimit -v`, `-d`) is
/// lower.
pub fn machine_memory() -> f64 {
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(16.0 * 1024.0 * 1024.0 * 1024.0, |kb| kb * 1024.0);
    let limit = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .map(|t| {
            t.lines()
                .filter(|l| l.starts_with("Max address space") || l.starts_with("Max data size"))
                .filter_map(|l| {
                    // "Max address space  <soft> <hard> bytes"
                    let words: Vec<&str> = l.split_whitespace().collect();
                    words.get(3).and_then(|w| w.parse::<f64>().ok())
                })
                .fold(f64::INFINITY, f64::min)
        })
        .unwrap_or(f64::INFINITY);
    total.min(limit)
}

/// `bytes` as "12.3 GB".
pub fn gigabytes(bytes: f64) -> String {
    format!("{:.1} GB", bytes / 1e9)
}

/// A big buffer could not be allocated: the estimate checked before the
/// work was too low for what the process may use now.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot allocate {} for {what} (the process may use {})", gigabytes(*bytes as f64), gigabytes(machine_memory()))]
pub struct OutOfMemory {
    /// What the buffer was for.
    pub what: &'static str,
    /// Bytes asked for.
    pub bytes: usize,
}

/// `len` copies of `value` in a vector reserved with `try_reserve_exact`,
/// so a failed allocation is an error, not an abort.
pub fn filled<T: Clone>(len: usize, value: T, what: &'static str) -> Result<Vec<T>, OutOfMemory> {
    let bytes = len.saturating_mul(std::mem::size_of::<T>());
    let mut v = Vec::new();
    v.try_reserve_exact(len)
        .map_err(|_| OutOfMemory { what, bytes })?;
    v.resize(len, value);
    Ok(v)
}

/// An empty vector with room for `len` elements, reserved fallibly.
pub fn with_capacity<T>(len: usize, what: &'static str) -> Result<Vec<T>, OutOfMemory> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| OutOfMemory {
        what,
        bytes: len.saturating_mul(std::mem::size_of::<T>()),
    })?;
    Ok(v)
}
