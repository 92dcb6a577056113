//! Scenario files.
//!
//! A scenario is a TOML file with the sections below. Parsing is strict:
//! an unknown key, a wrong type or a wrong shape is an error naming the key
//! and its line. Agents are numbered `1..N`.
//!
//! ```toml
//! [agent]
//! A = [[1.0, 1.0], [0.0, 1.0]]   # n × n
//! B = [[0.0], [1.0]]             # n × m
//!
//! [graph]
//! topology = "undirected"        # | "leader-follower" | "directed"
//! agents = 6                     # N, the leader (agent 1) included
//! family = "cycle"               # or  edges = [[1, 2], [2, 3]]
//!                                # or  edges_file = "graph.csv"  (header from,to)
//! # seed = 1                     # random families (default 0)
//! # pinned = [2, 4]              # leader-follower: followers hearing agent 1
//!
//! [channel]                      # optional; absent = noise-free
//! variance = 1.5                 # σ_ij² of every directed link (default 0)
//! coupling = "independent"       # | "reciprocal" (Δ_ij = Δ_ji)
//! # input_variance = 0.4         # σ̃_i² of every input channel (Section 5)
//! # [[channel.link]]             # override: from = j, to = i sets σ_ij²
//! # from = 2
//! # to = 1
//! # variance = 0.5
//! # [[channel.input]]            # override σ̃_i² of one agent
//! # agent = 3
//! # variance = 0.1
//!
//! [protocol]                     # optional
//! alpha = 0.25                   # | "optimal" (default) | "remark2" | "variance-free"
//! delta = 0.9                    # | "auto" (default)
//! Q = 3.0                        # scalar q (q·I, default 1) or a matrix
//! # gain = "mare"                # (default) K = −(BᵀPB)⁻¹BᵀPA of the MARE
//! #                              # | [[k11, …, k1n], …]  a given m × n K, used as is
//! #                              # | "exact-optimal"  the K the exact analysis finds best
//! # objective = "critical-scale" # with "exact-optimal": | "decay" | "delivery"
//!
//! # [simulation] runs, steps, seed, x0: see SimulationSettings
//! # [markov]     a network switching between modes: see MarkovSwitching
//! # [sweep]      axes and options of `rcons sweep`: see crate::sweep
//! #              (the scenario itself ignores this section)
//! ```
//!
//! **Edges.** Undirected: `[i, j]` in either order, once. Directed:
//! `[from, to]` — `to` receives from `from`. Leader-follower: the edges and
//! families describe the undirected graph among the followers; an explicit
//! edge `[1, j]` (or `[j, 1]`) pins follower `j`, like listing it in `pinned`.
//!
//! **Families** (parameters in `[graph]`): `path`, `cycle`, `complete`,
//! `star`, `grid` (`rows`, `cols`, with `rows·cols` nodes), `ring-lattice`
//! (`neighbors` per side), `random-regular` (`degree`), `erdos-renyi` (`p`),
//! `watts-strogatz` (`neighbors`, `rewire`), `random-geometric` (`radius`);
//! the random ones take `seed` (default 0). A family generates the whole
//! graph for `undirected`, the followers' graph on agents `2..N` for
//! `leader-follower` (so a grid there has `rows·cols + 1` agents), and for
//! `directed`: `path` and `cycle` are oriented `i → i+1`, `star` points out
//! of agent 1, every other family has both directions of each edge.
//!
//! **Channels.** `variance` is `σ_ij²` per *directed* link (NOTES.md §2).
//! Under `reciprocal` coupling the two directions of an edge are one random
//! variable: a `[[channel.link]]` override sets both directions, and
//! overriding the two directions with different values is an error.
//!
//! **δ̆ = "auto".** When the theorem's condition holds, the midpoint of the
//! admissible interval `[√LHS, 1/M(A))` (a certified `K` with room on both
//! sides); otherwise `0.9/M(A)`, a `K` that the theorem does not certify but
//! that keeps the MARE well inside its existence range.
//!
//! **Q** defaults to the identity.
//!
//! **Gains.** The theorems certify the MARE gain only. A given gain (an
//! `m × n` matrix) is used as is, with the α of `alpha` (the agents apply
//! `α K`); an `"exact-optimal"` gain is found by [`crate::design::optimal`]
//! from the MARE gain (which is still designed, as the start and the
//! comparison), with the same α (the optimiser works on `F = αK` and reports
//! `K = F/α`). For both the theorems certify nothing and the report says so;
//! the exact analysis gives the verdict. `objective` (only with
//! `"exact-optimal"`): `"critical-scale"` maximises s*, `"decay"` minimises
//! ρ at the scenario's variances, `"delivery"` minimises the critical
//! delivery probability of dropout links.
//!
//! # Where things are
//!
//! The format is read in two stages: [`raw`] deserialises the TOML as
//! written (with spans, for line numbers), then one module per section
//! validates it into the types of this module, each error naming its field
//! ([`ScenarioError::Invalid`]).
//!
//! | file | what |
//! |---|---|
//! | `mod.rs` | this reference, [`Scenario`] and its parts, [`ScenarioError`], the shared number and matrix checks |
//! | [`raw`] | the file as written |
//! | `agent.rs` | `[agent]`: `A`, `B`, Assumption 1 |
//! | `graph.rs` | `[graph]`: topology, families, explicit edges, pinned followers |
//! | `edges.rs` | the `edges_file` reader |
//! | `channel.rs` | `[channel]`: models, coupling, overrides |
//! | `protocol.rs` | `[protocol]`: α, δ̆, Q, the gain |
//! | `simulation.rs` | `[simulation]`: runs, steps, seed, initial states |
//! | `markov.rs` | `[markov]`: the transition matrix, the modes and their overrides |
//! | `riccati.rs` | the file of `rcons riccati` |

pub mod raw;

mod agent;
mod channel;
mod edges;
mod graph;
mod markov;
mod protocol;
mod riccati;
mod simulation;

use agent::*;
use channel::*;
pub use edges::read_edges_csv;
use graph::*;
use markov::validate_markov;
pub use markov::{MarkovSwitching, Mode};
use protocol::*;
use riccati::matrix_value;
pub use riccati::riccati_problem;
use simulation::*;

use std::path::{Path, PathBuf};

use toml::Spanned;

use crate::agent::Agent;
use crate::channel::{ChannelModel, Channels, Coupling};
use crate::graph::{Family, Graph, GraphError, Topology};
use crate::limits;
use crate::linalg::{Matrix, from_rows, is_positive_definite};
use raw::RawScenario;

/// The keys of a channel model's parameters, in `[channel]` and
/// `[[channel.link]]` ([`raw::RawModelParameters`]).
pub const MODEL_PARAMETERS: [&str; 9] = [
    "variance",
    "delivery",
    "half_width",
    "k_factor",
    "omega",
    "p_good_to_bad",
    "p_bad_to_good",
    "loss_good",
    "loss_bad",
];

/// The paper's Section 6 scenario (also `examples/paper.toml`).
pub const PAPER_EXAMPLE: &str = include_str!("paper.toml");

/// A validated scenario: what the analysis, the design and (later) the
/// simulator and the exact analysis consume.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Agent dynamics, stabilizable.
    pub agent: Agent,
    /// The communication graph.
    pub graph: Graph,
    /// Channel variances.
    pub channels: Channels,
    /// Protocol settings.
    pub protocol: Protocol,
    /// Monte Carlo settings (`[simulation]`).
    pub simulation: SimulationSettings,
    /// `[markov]`: the modes of a switching network, if any
    /// ([`MarkovSwitching`]).
    pub markov: Option<MarkovSwitching>,
}

/// The initial states of a simulation.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialState {
    /// The same given `x_i(0)` in every run (`N` vectors of length `n`).
    Given(Vec<Vec<f64>>),
    /// Independent `N(0, scale²)` components, drawn anew in every run from
    /// the run's generator.
    Random {
        /// Standard deviation.
        scale: f64,
    },
}

/// `[simulation]`: runs, steps, seed and initial states.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationSettings {
    /// Independent runs `R ≥ 1` (default 1000).
    pub runs: usize,
    /// Steps `T ≥ 1` per run (default 100).
    pub steps: usize,
    /// Seed (default 0).
    pub seed: u64,
    /// Initial states (default random with scale 1).
    pub x0: InitialState,
}

impl Default for SimulationSettings {
    fn default() -> Self {
        SimulationSettings {
            runs: 1000,
            steps: 100,
            seed: 0,
            x0: InitialState::Random { scale: 1.0 },
        }
    }
}

/// How α is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AlphaRule {
    /// A given α > 0.
    Fixed(f64),
    /// The α minimising the theorem's left-hand side.
    Optimal,
    /// Remark 2's `2/(λ_min + λ_max + σ²_max)` as printed.
    Remark2,
    /// `2/(λ_min + λ_max)`.
    VarianceFree,
}

/// Which gain `K` the agents use.
#[derive(Debug, Clone, PartialEq)]
pub enum GainRule {
    /// The MARE gain `K = −(BᵀPB)⁻¹BᵀPA` (the paper's, which the theorems
    /// certify).
    Mare,
    /// A given `m × n` gain, used as is.
    Given(Matrix),
    /// The gain that the exact analysis finds best for the objective
    /// ([`crate::design::optimal`]).
    ExactOptimal(Objective),
}

/// What `gain = "exact-optimal"` optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// Maximise s*, the common factor on all channel variances tolerated.
    CriticalScale,
    /// Minimise ρ at the scenario's variances.
    Decay,
    /// Minimise the critical delivery probability (dropout links).
    Delivery,
}

impl Objective {
    /// The name in the scenario file.
    pub fn name(self) -> &'static str {
        match self {
            Objective::CriticalScale => "critical-scale",
            Objective::Decay => "decay",
            Objective::Delivery => "delivery",
        }
    }

    /// The objective of a name of the scenario file (`"critical-scale"`,
    /// `"decay"`, `"delivery"`).
    pub fn from_name(name: &str) -> Option<Objective> {
        [Objective::CriticalScale, Objective::Decay, Objective::Delivery]
            .into_iter()
            .find(|o| o.name() == name)
    }
}

/// How δ̆ is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DeltaRule {
    /// A given `0 ≤ δ̆`.
    Fixed(f64),
    /// See the module docs.
    Auto,
}

/// Protocol settings.
#[derive(Debug, Clone)]
pub struct Protocol {
    /// α.
    pub alpha: AlphaRule,
    /// δ̆.
    pub delta: DeltaRule,
    /// `Q ≻ 0` of the MARE.
    pub q: Matrix,
    /// The gain.
    pub gain: GainRule,
}

/// What is wrong with a scenario.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not UTF-8.
    #[error("{path} is not UTF-8 text (byte {offset} is invalid)")]
    NotUtf8 {
        /// The path.
        path: PathBuf,
        /// First invalid byte.
        offset: usize,
    },
    /// TOML syntax, an unknown key or a wrong type (the message shows the
    /// line; serde's names of the crate's raw types are put in user terms).
    #[error("{}", user_terms(&.0.to_string()))]
    Toml(#[from] toml::de::Error),
    /// A field with an invalid value.
    #[error("{field}{}: {problem}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Invalid {
        /// Dotted field name, e.g. `graph.edges[3]`.
        field: String,
        /// Line in the file, where known.
        line: Option<usize>,
        /// What is wrong and how to fix it.
        problem: String,
    },
    /// The graph is not valid for its topology.
    #[error("{field}: {source}")]
    Graph {
        /// The field the graph came from.
        field: String,
        /// The graph error.
        source: GraphError,
    },
}

/// serde's messages in the terms of the file: "expected struct RawProtocol
/// with 3 elements" names a Rust type; say "a table" instead, and that a
/// section written `[[name]]` (an array of tables) is one `[name]` table.
pub fn user_terms(msg: &str) -> String {
    let mut out = String::with_capacity(msg.len());
    let mut rest = msg;
    while let Some(i) = rest.find("struct Raw") {
        out.push_str(&rest[..i]);
        let tail = &rest[i + "struct Raw".len()..];
        let name_end = tail.find(|c: char| !c.is_alphanumeric()).unwrap_or(tail.len());
        let mut after = &tail[name_end..];
        if let Some(stripped) = after.strip_prefix(" with ") {
            let n = stripped.find(" elements").map(|k| k + " elements".len());
            if let Some(n) = n {
                after = &stripped[n..];
            }
        }
        out.push_str("a table (a [section] with keys)");
        rest = after;
    }
    out.push_str(rest);
    if out.contains("invalid length") || out.contains("invalid type: sequence") {
        out.push_str(
            "\n(a section is written [name], not [[name]]: only channel.link, channel.input and markov.mode are lists)",
        );
    }
    out
}

/// The text of a scenario file and its folder (which resolves relative
/// `edges_file` paths).
pub fn read_file(path: &Path) -> Result<(String, PathBuf), ScenarioError> {
    let bytes = std::fs::read(path).map_err(|source| ScenarioError::Io {
        path: path.to_owned(),
        source,
    })?;
    let text = String::from_utf8(bytes).map_err(|e| ScenarioError::NotUtf8 {
        path: path.to_owned(),
        offset: e.utf8_error().valid_up_to(),
    })?;
    Ok((text, path.parent().map(Path::to_path_buf).unwrap_or_default()))
}

/// Line numbers from byte offsets.
struct Lines<'a>(&'a str);

impl Lines<'_> {
    fn of<T>(&self, s: &Spanned<T>) -> Option<usize> {
        let start = s.span().start.min(self.0.len());
        Some(self.0[..start].matches('\n').count() + 1)
    }
}

fn invalid(field: impl Into<String>, line: Option<usize>, problem: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        line,
        problem: problem.into(),
    }
}

impl Scenario {
    /// Reads and validates a scenario file; relative `edges_file` paths are
    /// resolved against the file's folder.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let (text, base) = read_file(path)?;
        Self::from_toml(&text, &base)
    }

    /// Parses and validates scenario text; `base` resolves `edges_file`.
    pub fn from_toml(text: &str, base: &Path) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text)?;
        Self::from_raw(raw, text, base)
    }

    /// An error for the tools that do not take Markov-switching networks
    /// yet (`what`: the Monte Carlo, sweeps, the exact-optimal design):
    /// `[markov]` is analysed exactly by [`crate::analysis`] only.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] naming `markov` when the scenario has it.
    pub fn without_switching(&self, what: &str) -> Result<(), ScenarioError> {
        if self.markov.is_some() {
            return Err(invalid(
                "markov",
                None,
                format!(
                    "{what} of Markov-switching networks is not built yet; `rcons analyze` (Python: analyze) decides their mean-square consensus exactly"
                ),
            ));
        }
        Ok(())
    }

    /// The paper's Section 6 example.
    pub fn paper() -> Self {
        Self::from_toml(PAPER_EXAMPLE, Path::new(".")).expect("the built-in example is valid")
    }

    /// Validates a raw scenario (`text` gives line numbers).
    pub fn from_raw(raw: RawScenario, text: &str, base: &Path) -> Result<Self, ScenarioError> {
        let lines = Lines(text);
        let agent = validate_agent(&raw.agent, &lines)?;
        let graph = validate_graph(&raw.graph, &lines, base)?;
        let channels = validate_channels(&raw.channel, &graph, &lines)?;
        let protocol = validate_protocol(&raw.protocol, &agent, &lines)?;
        let simulation = validate_simulation(&raw.simulation, graph.agents(), agent.states(), &lines)?;
        let markov = match &raw.markov {
            Some(m) => Some(validate_markov(m, text, &graph, &lines, base)?),
            None => None,
        };
        if markov.is_some() && matches!(protocol.gain, GainRule::ExactOptimal(_)) {
            return Err(invalid(
                "protocol.gain",
                raw.protocol.gain.as_ref().and_then(|g| lines.of(g)),
                "\"exact-optimal\" is not found for Markov-switching networks yet: give the gain, or use the MARE gain",
            ));
        }
        Ok(Scenario {
            agent,
            graph,
            channels,
            protocol,
            simulation,
            markov,
        })
    }
}

fn matrix(field: &str, rows: &Spanned<Vec<Vec<f64>>>, lines: &Lines) -> Result<Matrix, ScenarioError> {
    let line = lines.of(rows);
    let r = rows.get_ref();
    if r.is_empty() || r[0].is_empty() {
        return Err(invalid(
            field,
            line,
            "must be a non-empty array of rows, e.g. [[1.0, 0.0], [0.0, 1.0]]",
        ));
    }
    for (i, row) in r.iter().enumerate() {
        if row.len() != r[0].len() {
            return Err(invalid(
                field,
                line,
                format!(
                    "ragged matrix: row {} has {} entries, row 1 has {}",
                    i + 1,
                    row.len(),
                    r[0].len()
                ),
            ));
        }
        if let Some(j) = row
            .iter()
            .position(|x| !x.is_finite() || x.abs() > limits::MAX_MAGNITUDE)
        {
            return Err(invalid(
                format!("{field}[{}][{}]", i + 1, j + 1),
                line,
                format!(
                    "{} is not a finite number of magnitude at most {:e}",
                    row[j],
                    limits::MAX_MAGNITUDE
                ),
            ));
        }
    }
    Ok(from_rows(r))
}

fn nonneg_int(field: &str, v: &Spanned<i64>, lines: &Lines) -> Result<usize, ScenarioError> {
    usize::try_from(*v.get_ref()).map_err(|_| {
        invalid(
            field,
            lines.of(v),
            format!("must be a non-negative integer, found {}", v.get_ref()),
        )
    })
}

fn variance(field: &str, v: f64, line: Option<usize>) -> Result<f64, ScenarioError> {
    if !v.is_finite() || !(0.0..=limits::MAX_VARIANCE).contains(&v) {
        return Err(invalid(
            field,
            line,
            format!(
                "a variance must be a finite number ≥ 0 and at most {:e}, found {v}",
                limits::MAX_VARIANCE
            ),
        ));
    }
    Ok(v)
}

fn positive_number(
    field: &str,
    v: &Spanned<toml::Value>,
    lines: &Lines,
) -> Result<Option<f64>, ScenarioError> {
    let x = match v.get_ref() {
        toml::Value::Float(x) => *x,
        toml::Value::Integer(i) => *i as f64,
        _ => return Ok(None),
    };
    if !x.is_finite() {
        return Err(invalid(
            field,
            lines.of(v),
            format!("must be a finite number, found {x}"),
        ));
    }
    Ok(Some(x))
}
