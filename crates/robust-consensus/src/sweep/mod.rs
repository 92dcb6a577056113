//! Parameter sweeps: a grid of scenarios around a base scenario, each point
//! analysed (the theorem, the exact analysis) and optionally simulated.
//!
//! # The `[sweep]` section
//!
//! A sweep is a scenario file with a `[sweep]` section. Every key of the
//! section with a dot in it is an axis over a numeric field of the scenario
//! (grammar in [`axis`]); the other keys are options:
//!
//! ```toml
//! [sweep]
//! monte_carlo = false            # also simulate every point ([simulation] section)
//! exact = true                   # the exact analysis (ρ, s*) at every point
//! "channel.variance" = { from = 0.0, to = 3.0, steps = 31 }
//! "protocol.alpha" = [0.15, 0.2, 0.25, 0.3]
//! ```
//!
//! The rest of the file is the base scenario (`rcons analyze` on the same
//! file analyses the base and ignores `[sweep]`). At each point the axis
//! values are written into the base and the result is validated like any
//! scenario; every single axis value is checked this way (the others at
//! their base values) before a sweep starts, so a bad value is refused up
//! front. A combination that is invalid only together (say `graph.agents`
//! too small for `graph.degree`) is recorded in the point's `status`.
//!
//! **Markov-switching networks.** `"markov.transition[i][j]"` is an axis
//! over one transition probability; the row is kept stochastic by the
//! diagonal (`p_ii = 1 − Σ_{j≠i} p_ij`: the axis is the probability of
//! leaving mode `i` for mode `j`), or, for `[i][i]`, by scaling the row's
//! other entries. The metrics `spectral_radius`, `mean_square_stable` and
//! `critical_scale` are then those of the coupled analysis
//! ([`crate::exact::switching`]); `critical_sigma2_max` and the theorem's
//! columns are empty (the theorems do not cover switching). A mode's own
//! keys are axes too (`"markov.mode[2].channel.variance"`: [`axis`]), so a
//! map over (the bad mode's entry probability, the bad mode's variance)
//! draws the exact boundary (`examples/sweeps/markov-jammer-map.toml`).
//!
//! # Points
//!
//! The points are the full grid, numbered from 0 in row-major order: the
//! last axis varies fastest, so with axis sizes `n_1, …, n_d` the point of
//! value indices `(i_1, …, i_d)` is `Σ_k i_k · Π_{l>k} n_l`. A shard `i/n`
//! holds the points `p` with `p mod n = i`.
//!
//! # Metrics (`results.csv` columns after `point` and the axes)
//!
//! | column | meaning |
//! |---|---|
//! | `alpha`, `delta` | α and δ̆ of the design at the point |
//! | `theorem` | 1, 2, 3 or empty (no theorem applies) |
//! | `holds` | the theorem's condition `LHS < 1/M(A)²` |
//! | `lhs`, `rhs` | its left- and right-hand sides |
//! | `certified` | `LHS ≤ δ̆² < 1/M(A)²`: the theorem certifies this K |
//! | `sigma2_max` | the scenario's `σ²_max` (Theorem 3: `ϱ²`) |
//! | `certified_sigma2_max` | the largest `σ²_max` the theorem certifies this design for (empty when it certifies it for none, not even noise-free channels) |
//! | `spectral_radius` | exact ρ of the second-moment operator |
//! | `mean_square_stable` | ρ < 1 |
//! | `critical_scale` | exact `s*` (empty: unbounded or not computed) |
//! | `critical_sigma2_max` | `s*·σ²_max` |
//! | `mc_final_mean_square`, `mc_std_error`, `mc_diverged` | with `monte_carlo = true`: `D(T)`, its standard error, diverged runs |
//! | `status` | `ok`, or why the point has no metrics: `invalid scenario: …` (an invalid combination), `no design: …`, `no simulation: …` (its buffers could not be allocated) |
//!
//! Numbers are written in Rust's shortest round-trip form ([`number`]), booleans as
//! `true`/`false`, missing values as empty fields (so are unbounded or undefined
//! ones: a number cell is never `inf` or `NaN`). Resume and `rcons merge` check
//! every cell of every row by its column and refuse a corrupted one with the file
//! and line. Monte Carlo runs of point
//! `p` are seeded from `(simulation.seed, p, run)`, so a point's row does
//! not depend on how the sweep is split or on the thread count.

pub mod axis;
pub mod store;

use std::path::{Path, PathBuf};

use serde_json::json;

use crate::analysis::{AnalyzeOptions, analyze_with};
use crate::exact::{BestAlphaPolicy, ExactOptions};
use crate::scenario::{Scenario, ScenarioError};
use crate::simulation::{NoiseSampling, RunOptions, Simulator, run_seed};
pub use axis::{Axis, AxisError, FieldKind};

/// What is wrong with a sweep definition.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// The file cannot be read or is not TOML.
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// No `[sweep]` section, or one without axes.
    #[error("{0}")]
    NoAxes(String),
    /// A key of `[sweep]` with a wrong value.
    #[error("sweep.{key}: {problem}")]
    Option {
        /// The key.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// An axis.
    #[error("{0}")]
    Axis(#[from] AxisError),
    /// A value of an axis makes the scenario invalid.
    #[error("sweep axis \"{axis}\" = {value}: {source}")]
    Value {
        /// The axis.
        axis: String,
        /// The value.
        value: String,
        /// The scenario's complaint.
        source: Box<ScenarioError>,
    },
    /// More points than [`crate::limits::MAX_SWEEP_POINTS`].
    #[error("the sweep has {0:.3e} points: at most {max} (one row each in results.csv; split it into several sweeps)", max = crate::limits::MAX_SWEEP_POINTS)]
    TooLarge(f64),
}

/// A validated sweep definition.
#[derive(Debug, Clone)]
pub struct Sweep {
    base: toml::Table,
    base_dir: PathBuf,
    canonical: String,
    edges_digest: Option<String>,
    /// The axes, in file order.
    pub axes: Vec<Axis>,
    /// Simulate every point.
    pub monte_carlo: bool,
    /// Run the exact analysis at every point.
    pub exact: bool,
    points: usize,
}

/// FNV-1a, 64 bits: a fingerprint of an edges file in the definition.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl Sweep {
    /// Reads a sweep file (a scenario with a `[sweep]` section).
    pub fn from_file(path: &Path) -> Result<Self, SweepError> {
        let (text, base) = crate::scenario::read_file(path)?;
        Self::from_toml(&text, &base)
    }

    /// Parses sweep text; `base_dir` resolves `graph.edges_file`.
    pub fn from_toml(text: &str, base_dir: &Path) -> Result<Self, SweepError> {
        // The base scenario must be valid as written (errors with lines).
        Scenario::from_toml(text, base_dir)?;
        let mut table: toml::Table = toml::from_str(text).map_err(ScenarioError::from)?;
        let section = match table.remove("sweep") {
            Some(toml::Value::Table(t)) => t,
            Some(other) => {
                return Err(SweepError::NoAxes(format!(
                    "sweep must be a section [sweep], found {}",
                    other.type_str()
                )));
            }
            None => {
                return Err(SweepError::NoAxes(
                    "the file has no [sweep] section: add one with at least one axis, e.g. \"channel.variance\" = { from = 0.0, to = 3.0, steps = 31 }"
                        .into(),
                ));
            }
        };
        let mut axes = Vec::new();
        let (mut monte_carlo, mut exact) = (false, true);
        for (key, value) in &section {
            if key.contains('.') {
                let axis = Axis::parse(key, value)?;
                if axes.iter().any(|a: &Axis| a.name == axis.name) {
                    return Err(SweepError::Option {
                        key: key.clone(),
                        problem: "the axis appears twice".into(),
                    });
                }
                axes.push(axis);
                continue;
            }
            if !matches!(key.as_str(), "monte_carlo" | "exact") {
                return Err(SweepError::Option {
                    key: key.clone(),
                    problem: "unknown option (options: monte_carlo, exact; axes are dotted field names in quotes, e.g. \"channel.variance\"; threads are set with --threads)".into(),
                });
            }
            let flag = match value {
                toml::Value::Boolean(b) => *b,
                other => {
                    return Err(SweepError::Option {
                        key: key.clone(),
                        problem: format!("{} is not a boolean (true or false)", other.type_str()),
                    });
                }
            };
            match key.as_str() {
                "monte_carlo" => monte_carlo = flag,
                "exact" => exact = flag,
                _ => {
                    return Err(SweepError::Option {
                        key: key.clone(),
                        problem: "unknown option (options: monte_carlo, exact; axes are dotted field names in quotes, e.g. \"channel.variance\")".into(),
                    });
                }
            }
        }
        if axes.is_empty() {
            return Err(SweepError::NoAxes(
                "[sweep] has no axis: add one, e.g. \"channel.variance\" = { from = 0.0, to = 3.0, steps = 31 }".into(),
            ));
        }
        let mut points: f64 = 1.0;
        for a in &axes {
            points *= a.values.len() as f64;
        }
        if points > crate::limits::MAX_SWEEP_POINTS as f64 {
            return Err(SweepError::TooLarge(points));
        }
        let points = points as usize;
        let canonical = toml::to_string(&table)
            .map_err(|e| SweepError::NoAxes(format!("cannot restate the scenario: {e}")))?;
        let edges_digest = match table.get("graph").and_then(|g| g.get("edges_file")) {
            Some(toml::Value::String(f)) => {
                let path = base_dir.join(f);
                let bytes = std::fs::read(&path).map_err(|source| ScenarioError::Io { path, source })?;
                Some(format!("{:016x}", fnv1a(&bytes)))
            }
            _ => None,
        };
        let sweep = Sweep {
            base: table,
            base_dir: base_dir.to_path_buf(),
            canonical,
            edges_digest,
            axes,
            monte_carlo,
            exact,
            points,
        };
        // Every axis value must give a valid scenario: all of them up to 1000
        // values an axis (each check parses the scenario, ~25 µs), beyond
        // that both ends and 1000 evenly spaced ones; for `graph.agents`,
        // whose check builds the graph, the ends and 10 (a point whose value
        // is invalid is still recorded with its status).
        for a in &sweep.axes {
            let len = a.values.len();
            let sample = if a.name == "graph.agents" { 10 } else { 1000 };
            let checked: Vec<usize> = if len <= sample {
                (0..len).collect()
            } else {
                (0..=sample).map(|k| k * (len - 1) / sample).collect()
            };
            for i in checked {
                let mut t = sweep.base.clone();
                a.set(&mut t, i)?;
                sweep.validate(&t).map_err(|source| SweepError::Value {
                    axis: a.name.clone(),
                    value: a.format(i),
                    source: Box::new(source),
                })?;
            }
        }
        Ok(sweep)
    }

    fn validate(&self, table: &toml::Table) -> Result<Scenario, ScenarioError> {
        let text = toml::to_string(table).map_err(|e| ScenarioError::Invalid {
            field: "sweep".into(),
            line: None,
            problem: format!("cannot restate the scenario: {e}"),
        })?;
        // Line numbers would point into the restated text, not the file.
        Scenario::from_toml(&text, &self.base_dir).map_err(|e| match e {
            ScenarioError::Invalid { field, problem, .. } => ScenarioError::Invalid {
                field,
                line: None,
                problem,
            },
            other => other,
        })
    }

    /// Number of points of the full grid.
    pub fn points(&self) -> usize {
        self.points
    }

    /// The value indices of point `p` (row-major, last axis fastest).
    pub fn coordinates(&self, mut p: usize) -> Vec<usize> {
        let mut idx = vec![0; self.axes.len()];
        for (k, a) in self.axes.iter().enumerate().rev() {
            idx[k] = p % a.values.len();
            p /= a.values.len();
        }
        idx
    }

    /// The axis values of point `p` as written in `results.csv`.
    pub fn formatted_values(&self, p: usize) -> Vec<String> {
        self.coordinates(p)
            .iter()
            .zip(&self.axes)
            .map(|(&i, a)| a.format(i))
            .collect()
    }

    /// The scenario at point `p`.
    pub fn scenario_at(&self, p: usize) -> Result<Scenario, ScenarioError> {
        let mut t = self.base.clone();
        for (a, i) in self.axes.iter().zip(self.coordinates(p)) {
            a.set(&mut t, i).map_err(|e| ScenarioError::Invalid {
                field: e.axis.clone(),
                line: None,
                problem: e.problem,
            })?;
        }
        self.validate(&t)
    }

    /// The metric columns.
    pub fn metric_columns(&self) -> Vec<&'static str> {
        let mut c = vec![
            "alpha",
            "delta",
            "theorem",
            "holds",
            "lhs",
            "rhs",
            "certified",
            "sigma2_max",
            "certified_sigma2_max",
            "spectral_radius",
            "mean_square_stable",
            "critical_scale",
            "critical_sigma2_max",
        ];
        if self.monte_carlo {
            c.extend(["mc_final_mean_square", "mc_std_error", "mc_diverged"]);
        }
        c.push("status");
        c
    }

    /// The header of `results.csv`.
    pub fn header(&self) -> String {
        let mut h = vec!["point".to_string()];
        h.extend(self.axes.iter().map(|a| a.name.clone()));
        h.extend(self.metric_columns().iter().map(|s| s.to_string()));
        h.join(",")
    }

    /// What identifies the sweep: the restated base scenario (comments and
    /// layout dropped), the edges file's fingerprint, the axes with their
    /// values, the options and the columns. Two runs belong to the same
    /// sweep exactly when their definitions are equal.
    pub fn definition(&self) -> serde_json::Value {
        json!({
            "scenario": self.canonical,
            "edges_file_fnv1a64": self.edges_digest,
            "axes": self.axes.iter().map(|a| if a.kind == FieldKind::Text {
                json!({
                    "name": a.name,
                    "kind": a.kind,
                    "values": a.values,
                    "labels": a.labels,
                })
            } else {
                json!({
                    "name": a.name,
                    "kind": a.kind,
                    "values": a.values,
                })
            }).collect::<Vec<_>>(),
            "monte_carlo": self.monte_carlo,
            "exact": self.exact,
            "columns": self.header(),
        })
    }

    /// Analyses (and with `monte_carlo`, simulates) point `p`: its
    /// `results.csv` row, without the newline.
    pub fn evaluate(&self, p: usize) -> String {
        let mut fields = vec![p.to_string()];
        fields.extend(self.formatted_values(p));
        let metrics = self.metric_columns().len();
        let mut m: Vec<String> = vec![String::new(); metrics];
        let status = match self.scenario_at(p) {
            Err(e) => format!("invalid scenario: {e}"),
            Ok(s) => match self.measure(&s, p, &mut m) {
                Ok(()) => "ok".into(),
                Err(e) => e,
            },
        };
        m[metrics - 1] = status
            .replace(['\n', '\r'], " ")
            .replace(',', ";")
            .replace('"', "'");
        fields.extend(m);
        fields.join(",")
    }

    /// The metrics of one point, or its status when it has none.
    fn measure(&self, s: &Scenario, p: usize, m: &mut [String]) -> Result<(), String> {
        let opts = AnalyzeOptions {
            exact: self.exact,
            exact_options: ExactOptions {
                best_alpha: BestAlphaPolicy::Never,
                critical_delivery: false,
                certificate: false,
            },
        };
        let (a, design) = analyze_with(s, opts).map_err(|e| format!("no design: {e}"))?;
        let num = |v: Option<f64>| v.map(number).unwrap_or_default();
        let flag = |v: Option<bool>| v.map(|x| x.to_string()).unwrap_or_default();
        // The theorems do not cover a switching network: their columns
        // stay empty (they would describe the base [graph] alone).
        let none = crate::analysis::SufficientReport::default();
        let t = if s.markov.is_some() { &none } else { &a.sufficient };
        let exact = a.exact.as_ref().filter(|e| !e.skipped);
        // A switching network: the coupled analysis (no critical σ²_max).
        let switching = a.switching.as_ref().filter(|w| w.skipped.is_none());
        let rho = switching.map_or(exact.and_then(|e| e.spectral_radius), |w| Some(w.rho));
        let stable = switching.map_or(exact.and_then(|e| e.mean_square_stable), |w| w.mean_square_stable);
        let scale = switching.map_or(exact.and_then(|e| e.critical_scale), |w| w.s_star);
        let values = [
            num(Some(design.alpha)),
            num(Some(design.delta)),
            t.theorem.map(|x| x.to_string()).unwrap_or_default(),
            flag(t.holds),
            num(t.lhs),
            num(t.rhs),
            flag(t.certified),
            num(Some(a.channels.sigma2_max)),
            num(t.certified_sigma2_max.filter(|&v| v >= 0.0)),
            num(rho),
            flag(stable),
            num(scale),
            num(exact.and_then(|e| e.critical_sigma2_max)),
        ];
        let mc = values.len();
        for (slot, v) in m.iter_mut().zip(values) {
            *slot = v;
        }
        if self.monte_carlo {
            let sim = Simulator::new(s, &design, NoiseSampling::Aggregated);
            let mut run = RunOptions::from_scenario(s);
            // The points already run in parallel.
            run.helper_threads = false;
            run.seed = point_seed(s.simulation.seed, p as u64);
            let r = sim
                .run(&run, &|_| {})
                .map_err(|e| format!("no simulation: {e}"))?;
            let last = r.steps;
            m[mc] = num(Some(r.mean_square[last]));
            m[mc + 1] = num(Some(r.std_error[last]));
            m[mc + 2] = r.diverged.len().to_string();
        }
        Ok(())
    }
}

/// A number as written in `results.csv`: Rust's shortest round-trip form,
/// in exponent notation outside `[1e-5, 1e16)` (so `1e-300` is not written
/// with 300 zeros).
pub fn number(x: f64) -> String {
    let a = x.abs();
    if !x.is_finite() {
        // Unbounded or undefined: a missing value (module docs).
        String::new()
    } else if x == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// The seed of the Monte Carlo of point `p`; run `r` of it is then seeded
/// with `run_seed(point_seed(seed, p), r)`.
pub fn point_seed(seed: u64, point: u64) -> u64 {
    run_seed(seed ^ 0x5357_4545_5000_0000, point)
}
