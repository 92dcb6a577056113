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
//!
//! # [simulation] runs, steps, seed, x0: see SimulationSettings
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

pub mod raw;

use std::path::{Path, PathBuf};

use toml::Spanned;

use crate::agent::Agent;
use crate::channel::{ChannelModel, Channels, Coupling};
use crate::graph::{Family, Graph, GraphError, Topology};
use crate::limits;
use crate::linalg::{Matrix, from_rows, is_positive_definite};
use raw::RawScenario;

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
            "\n(a section is written [name], not [[name]]: only channel.link and channel.input are lists)",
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
        Ok(Scenario {
            agent,
            graph,
            channels,
            protocol,
            simulation,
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

/// `A` (square) and `B` (as many rows as `A`), named `{prefix}A`, `{prefix}B`.
fn system_matrices(
    prefix: &str,
    a: &Spanned<Vec<Vec<f64>>>,
    b: &Spanned<Vec<Vec<f64>>>,
    lines: &Lines,
) -> Result<(Matrix, Matrix), ScenarioError> {
    let (fa, fb) = (format!("{prefix}A"), format!("{prefix}B"));
    let am = matrix(&fa, a, lines)?;
    let bm = matrix(&fb, b, lines)?;
    if am.nrows() != am.ncols() {
        return Err(invalid(
            fa,
            lines.of(a),
            format!("must be square, found {}×{}", am.nrows(), am.ncols()),
        ));
    }
    if bm.nrows() != am.nrows() {
        return Err(invalid(
            fb,
            lines.of(b),
            format!(
                "must have {} rows (one per state of A), found {}",
                am.nrows(),
                bm.nrows()
            ),
        ));
    }
    // BᵀPB (+ R) must be invertible in the MARE: B of full column rank,
    // decided relative to ‖B‖ (scale-aware).
    let sv = bm.singular_values().unwrap_or_default();
    let top = sv.first().copied().unwrap_or(0.0);
    let rank = sv.iter().filter(|&&x| x > 1e-10 * top).count();
    if rank == 0 {
        return Err(invalid(
            fb,
            lines.of(b),
            "is zero: no input reaches the agent, so (A, B) is not stabilizable (Assumption 1) unless A is stable, and BᵀPB = 0 in the MARE",
        ));
    }
    if rank < bm.ncols() {
        return Err(invalid(
            fb,
            lines.of(b),
            format!(
                "its {} columns have rank {rank}: an input that is zero or a combination of the others makes BᵀPB singular in the MARE; remove it",
                bm.ncols()
            ),
        ));
    }
    Ok((am, bm))
}

fn validate_agent(raw: &raw::RawAgent, lines: &Lines) -> Result<Agent, ScenarioError> {
    let (a, b) = system_matrices("agent.", &raw.a, &raw.b, lines)?;
    let agent = Agent { a, b };
    if let Some(mode) = agent.unstabilizable_mode() {
        return Err(invalid(
            "agent.B",
            lines.of(&raw.b),
            format!(
                "(A, B) is not stabilizable (Assumption 1): the mode λ = {mode} with |λ| = {:.6} ≥ 1 is not reached by B",
                mode.modulus()
            ),
        ));
    }
    Ok(agent)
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

fn validate_graph(raw: &raw::RawGraph, lines: &Lines, base: &Path) -> Result<Graph, ScenarioError> {
    let topology = match raw.topology.get_ref().as_str() {
        "undirected" => Topology::Undirected,
        "leader-follower" => Topology::LeaderFollower,
        "directed" => Topology::Directed,
        other => {
            return Err(invalid(
                "graph.topology",
                lines.of(&raw.topology),
                format!(
                    "unknown topology \"{other}\"; expected \"undirected\", \"leader-follower\" or \"directed\""
                ),
            ));
        }
    };
    let agents = nonneg_int("graph.agents", &raw.agents, lines)?;
    if topology != Topology::LeaderFollower
        && let Some(p) = &raw.pinned
    {
        return Err(invalid(
            "graph.pinned",
            lines.of(p),
            "only a leader-follower graph has pinned followers",
        ));
    }
    if agents > limits::MAX_AGENTS {
        return Err(invalid(
            "graph.agents",
            lines.of(&raw.agents),
            format!(
                "= {agents}: at most {} agents (the Laplacian, spectra and states of more would need {} or more)",
                limits::MAX_AGENTS,
                limits::gigabytes(agents as f64 * 400.0)
            ),
        ));
    }
    if agents < 2 {
        return Err(invalid(
            "graph.agents",
            lines.of(&raw.agents),
            format!(
                "must be at least 2 (a network needs two agents; leader-follower: the leader and a follower), found {agents}"
            ),
        ));
    }
    let sources = [
        raw.family.is_some(),
        raw.edges.is_some(),
        raw.edges_file.is_some(),
    ];
    if sources.iter().filter(|&&s| s).count() != 1 {
        return Err(invalid(
            "graph",
            lines.of(&raw.topology),
            "give exactly one of family, edges or edges_file",
        ));
    }
    // Edges as 0-based pairs in the file's orientation, and where they came from.
    let (pairs, field): (Vec<(usize, usize)>, String) = if let Some(fam) = &raw.family {
        let family = family(raw, fam, lines)?;
        let nodes = if topology == Topology::LeaderFollower {
            agents - 1
        } else {
            agents
        };
        let offset = usize::from(topology == Topology::LeaderFollower);
        let (edges, work) = family.size_estimate(nodes);
        if 2.0 * edges > limits::MAX_LINKS as f64 || work > 50.0 * limits::MAX_LINKS as f64 {
            return Err(invalid(
                "graph.family",
                lines.of(fam),
                format!(
                    "{} on {agents} agents would have about {:.3e} directed links (at most {:.0e}): {} for the links alone",
                    fam.get_ref(),
                    2.0 * edges,
                    limits::MAX_LINKS as f64,
                    limits::gigabytes(32.0 * edges)
                ),
            ));
        }
        // Measured peak of building and analysing a graph: about 65 bytes
        // per directed link (edge list, Laplacian, link tables).
        let need = limits::BYTES_PER_LINK * 2.0 * edges;
        let memory = limits::machine_memory();
        if need > 0.8 * memory {
            return Err(invalid(
                "graph.family",
                lines.of(fam),
                format!(
                    "{} on {agents} agents would have about {:.3e} directed links, needing about {}; this machine lets the process use {}",
                    fam.get_ref(),
                    2.0 * edges,
                    limits::gigabytes(need),
                    limits::gigabytes(memory)
                ),
            ));
        }
        let edges = family
            .generate(nodes)
            .map_err(|e| invalid("graph.family", lines.of(fam), e.to_string()))?;
        let mut pairs: Vec<(usize, usize)> = edges.iter().map(|&(u, v)| (u + offset, v + offset)).collect();
        if topology == Topology::Directed {
            let oriented = matches!(family, Family::Path | Family::Cycle | Family::Star);
            if oriented {
                if matches!(family, Family::Cycle) {
                    // The generator closes the cycle as (0, n−1): orient it n−1 → 0.
                    if let Some(last) = pairs.last_mut() {
                        *last = (last.1, last.0);
                    }
                }
            } else {
                pairs = pairs.iter().flat_map(|&(u, v)| [(u, v), (v, u)]).collect();
            }
        }
        (pairs, "graph.family".into())
    } else {
        let (list, field, line) = if let Some(e) = &raw.edges {
            let mut list = Vec::with_capacity(e.get_ref().len());
            for (i, pair) in e.get_ref().iter().enumerate() {
                if pair.len() != 2 {
                    return Err(invalid(
                        format!("graph.edges[{}]", i + 1),
                        lines.of(e),
                        format!("an edge is a pair [i, j], found {} numbers", pair.len()),
                    ));
                }
                list.push((pair[0], pair[1]));
            }
            (list, "graph.edges".to_string(), lines.of(e))
        } else {
            let f = raw.edges_file.as_ref().expect("one source is present");
            let path = base.join(f.get_ref());
            let list = read_edges_csv(&path).map_err(|p| invalid("graph.edges_file", lines.of(f), p))?;
            (
                list,
                format!("graph.edges_file ({})", path.display()),
                lines.of(f),
            )
        };
        let mut pairs = Vec::with_capacity(list.len());
        for (i, &(u, v)) in list.iter().enumerate() {
            for x in [u, v] {
                if x < 1 || x as u64 > agents as u64 {
                    return Err(invalid(
                        format!("{field}[{}]", i + 1),
                        line,
                        format!(
                            "[{u}, {v}]: agent {x} does not exist (graph.agents = {agents}, agents are numbered 1..{agents})"
                        ),
                    ));
                }
            }
            pairs.push((u as usize - 1, v as usize - 1));
        }
        (pairs, field)
    };
    let wrap = |source: GraphError| ScenarioError::Graph {
        field: field.clone(),
        source,
    };
    // Messages use 1-based edge indices.
    let one_based = |e: GraphError| match e {
        GraphError::SelfLoop { index, agent } => GraphError::SelfLoop {
            index: index + 1,
            agent,
        },
        GraphError::Repeated { index, from, to } => GraphError::Repeated {
            index: index + 1,
            from,
            to,
        },
        GraphError::AgentOutOfRange { index, agent, agents } => GraphError::AgentOutOfRange {
            index: index + 1,
            agent,
            agents,
        },
        other => other,
    };
    match topology {
        Topology::Undirected => Graph::undirected(agents, &pairs).map_err(|e| wrap(one_based(e))),
        Topology::Directed => Graph::directed(agents, &pairs).map_err(|e| wrap(one_based(e))),
        Topology::LeaderFollower => {
            let mut pinned = Vec::new();
            if let Some(p) = &raw.pinned {
                for (i, &a) in p.get_ref().iter().enumerate() {
                    if a < 2 || a as u64 > agents as u64 {
                        return Err(invalid(
                            format!("graph.pinned[{}]", i + 1),
                            lines.of(p),
                            format!(
                                "{a} is not a follower (followers are agents 2..{agents}; agent 1 is the leader)"
                            ),
                        ));
                    }
                    pinned.push(a as usize - 1);
                }
            }
            let mut followers = Vec::with_capacity(pairs.len());
            for (i, &(u, v)) in pairs.iter().enumerate() {
                if u == 0 || v == 0 {
                    let f = u.max(v);
                    if f == 0 {
                        return Err(wrap(GraphError::SelfLoop {
                            index: i + 1,
                            agent: 1,
                        }));
                    }
                    if pinned.contains(&f) {
                        return Err(wrap(GraphError::Repeated {
                            index: i + 1,
                            from: 1,
                            to: f + 1,
                        }));
                    }
                    pinned.push(f);
                } else {
                    followers.push((u, v));
                }
            }
            Graph::leader_follower(agents, &followers, &pinned).map_err(|e| wrap(one_based(e)))
        }
    }
}

fn family(raw: &raw::RawGraph, fam: &Spanned<String>, lines: &Lines) -> Result<Family, ScenarioError> {
    let name = fam.get_ref().as_str();
    let allowed: &[&str] = match name {
        "path" | "cycle" | "complete" | "star" => &[],
        "grid" => &["rows", "cols"],
        "ring-lattice" => &["neighbors"],
        "random-regular" => &["degree", "seed"],
        "erdos-renyi" => &["p", "seed"],
        "watts-strogatz" => &["neighbors", "rewire", "seed"],
        "random-geometric" => &["radius", "seed"],
        other => {
            return Err(invalid(
                "graph.family",
                lines.of(fam),
                format!(
                    "unknown family \"{other}\"; expected one of path, cycle, complete, star, grid, ring-lattice, \
                     random-regular, erdos-renyi, watts-strogatz, random-geometric"
                ),
            ));
        }
    };
    let present: [(&str, Option<usize>); 8] = [
        ("rows", raw.rows.as_ref().and_then(|v| lines.of(v))),
        ("cols", raw.cols.as_ref().and_then(|v| lines.of(v))),
        ("neighbors", raw.neighbors.as_ref().and_then(|v| lines.of(v))),
        ("degree", raw.degree.as_ref().and_then(|v| lines.of(v))),
        ("p", raw.p.as_ref().and_then(|v| lines.of(v))),
        ("rewire", raw.rewire.as_ref().and_then(|v| lines.of(v))),
        ("radius", raw.radius.as_ref().and_then(|v| lines.of(v))),
        ("seed", raw.seed.as_ref().and_then(|v| lines.of(v))),
    ];
    let given = [
        raw.rows.is_some(),
        raw.cols.is_some(),
        raw.neighbors.is_some(),
        raw.degree.is_some(),
        raw.p.is_some(),
        raw.rewire.is_some(),
        raw.radius.is_some(),
        raw.seed.is_some(),
    ];
    for ((key, line), g) in present.iter().zip(given) {
        if g && !allowed.contains(key) {
            return Err(invalid(
                format!("graph.{key}"),
                *line,
                format!("is not a parameter of the {name} family"),
            ));
        }
    }
    let int = |key: &str, v: &Option<Spanned<i64>>| -> Result<usize, ScenarioError> {
        match v {
            Some(v) => nonneg_int(&format!("graph.{key}"), v, lines),
            None => Err(invalid(
                format!("graph.{key}"),
                lines.of(fam),
                format!("the {name} family needs {key}"),
            )),
        }
    };
    let real = |key: &str, v: &Option<Spanned<f64>>| -> Result<f64, ScenarioError> {
        match v {
            Some(x) if x.get_ref().is_finite() => Ok(*x.get_ref()),
            Some(x) => Err(invalid(
                format!("graph.{key}"),
                lines.of(x),
                "must be a finite number",
            )),
            None => Err(invalid(
                format!("graph.{key}"),
                lines.of(fam),
                format!("the {name} family needs {key}"),
            )),
        }
    };
    let seed = match &raw.seed {
        Some(s) => nonneg_int("graph.seed", s, lines)? as u64,
        None => 0,
    };
    Ok(match name {
        "path" => Family::Path,
        "cycle" => Family::Cycle,
        "complete" => Family::Complete,
        "star" => Family::Star,
        "grid" => Family::Grid {
            rows: int("rows", &raw.rows)?,
            cols: int("cols", &raw.cols)?,
        },
        "ring-lattice" => Family::RingLattice {
            neighbors: int("neighbors", &raw.neighbors)?,
        },
        "random-regular" => Family::RandomRegular {
            degree: int("degree", &raw.degree)?,
            seed,
        },
        "erdos-renyi" => Family::ErdosRenyi {
            p: real("p", &raw.p)?,
            seed,
        },
        "watts-strogatz" => Family::WattsStrogatz {
            neighbors: int("neighbors", &raw.neighbors)?,
            rewire: real("rewire", &raw.rewire)?,
            seed,
        },
        _ => Family::RandomGeometric {
            radius: real("radius", &raw.radius)?,
            seed,
        },
    })
}

/// Reads an edge-list CSV (header `from,to`, one edge per line, agents
/// numbered from 1). Errors name the line.
pub fn read_edges_csv(path: &Path) -> Result<Vec<(i64, i64)>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let text = String::from_utf8(bytes).map_err(|_| format!("{} is not UTF-8 text", path.display()))?;
    let at = |i: usize, problem: String| format!("{} line {}: {problem}", path.display(), i + 1);
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, h)) if h.trim().replace(' ', "") == "from,to" => {}
        Some((i, h)) => return Err(at(i, format!("the header must be `from,to`, found `{h}`"))),
        None => {
            return Err(format!(
                "{} is empty; expected a header `from,to` and one edge per line",
                path.display()
            ));
        }
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let parse = |s: &str| s.parse::<i64>().ok();
        match cells.as_slice() {
            [a, b] => match (parse(a), parse(b)) {
                (Some(a), Some(b)) => out.push((a, b)),
                _ => return Err(at(i, format!("`{line}` is not two agent numbers"))),
            },
            _ => return Err(at(i, format!("expected `from,to`, found `{line}`"))),
        }
    }
    Ok(out)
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

/// Parses one channel model from its name and parameters. `base` is the
/// section's model, whose parameters an override of the same model inherits.
fn parse_model(
    prefix: &str,
    name: Option<&Spanned<String>>,
    params: &raw::RawModelParameters,
    base: Option<&ChannelModel>,
    line: Option<usize>,
    lines: &Lines,
) -> Result<ChannelModel, ScenarioError> {
    let name_line = name.and_then(|n| lines.of(n)).or(line);
    let model_name: &str = match (name, base) {
        (Some(n), _) => n.get_ref().as_str(),
        (None, Some(b)) => b.name(),
        (None, None) => "gaussian",
    };
    if !ChannelModel::NAMES.contains(&model_name) {
        return Err(invalid(
            format!("{prefix}model"),
            name_line,
            format!(
                "unknown channel model \"{model_name}\"; expected one of {}",
                ChannelModel::NAMES.map(|n| format!("\"{n}\"")).join(", ")
            ),
        ));
    }
    let inherit = base.filter(|b| b.name() == model_name);
    let given: [(&str, &Option<Spanned<f64>>); 9] = [
        ("variance", &params.variance),
        ("delivery", &params.delivery),
        ("half_width", &params.half_width),
        ("k_factor", &params.k_factor),
        ("omega", &params.omega),
        ("p_good_to_bad", &params.p_good_to_bad),
        ("p_bad_to_good", &params.p_bad_to_good),
        ("loss_good", &params.loss_good),
        ("loss_bad", &params.loss_bad),
    ];
    let allowed = ChannelModel::parameters(model_name);
    for (key, v) in given {
        if let Some(v) = v
            && !allowed.contains(&key)
        {
            return Err(invalid(
                format!("{prefix}{key}"),
                lines.of(v),
                format!(
                    "is not a parameter of the {model_name} model (its parameters: {})",
                    allowed.join(", ")
                ),
            ));
        }
    }
    // A parameter: given, inherited from the section's model, defaulted, or missing.
    let get = |key: &str, inherited: Option<f64>, default: Option<f64>| -> Result<f64, ScenarioError> {
        let v = given
            .iter()
            .find(|(k, _)| *k == key)
            .and_then(|(_, v)| v.as_ref());
        match (v, inherited, default) {
            (Some(v), _, _) => Ok(*v.get_ref()),
            (None, Some(x), _) | (None, None, Some(x)) => Ok(x),
            (None, None, None) => Err(invalid(
                format!("{prefix}{key}"),
                name_line,
                format!("the {model_name} model needs {key}"),
            )),
        }
    };
    let model = match (model_name, inherit) {
        ("gaussian", b) => ChannelModel::Gaussian {
            variance: get(
                "variance",
                b.map(|b| match b {
                    ChannelModel::Gaussian { variance } => *variance,
                    _ => 0.0,
                }),
                if base.is_none() { Some(0.0) } else { None },
            )?,
        },
        ("dropout", b) => ChannelModel::Dropout {
            delivery: get(
                "delivery",
                b.map(|b| match b {
                    ChannelModel::Dropout { delivery } => *delivery,
                    _ => 1.0,
                }),
                None,
            )?,
        },
        ("uniform", b) => ChannelModel::Uniform {
            half_width: get(
                "half_width",
                b.map(|b| match b {
                    ChannelModel::Uniform { half_width } => *half_width,
                    _ => 0.0,
                }),
                None,
            )?,
        },
        ("rice", b) => {
            let (k0, o0) = match b {
                Some(ChannelModel::Rice { k_factor, omega }) => (Some(*k_factor), Some(*omega)),
                _ => (None, None),
            };
            ChannelModel::Rice {
                k_factor: get("k_factor", k0, None)?,
                omega: get("omega", o0, None)?,
            }
        }
        (_, b) => {
            let p = match b {
                Some(ChannelModel::GilbertElliott {
                    p_good_to_bad,
                    p_bad_to_good,
                    loss_good,
                    loss_bad,
                }) => [
                    Some(*p_good_to_bad),
                    Some(*p_bad_to_good),
                    Some(*loss_good),
                    Some(*loss_bad),
                ],
                _ => [None; 4],
            };
            ChannelModel::GilbertElliott {
                p_good_to_bad: get("p_good_to_bad", p[0], None)?,
                p_bad_to_good: get("p_bad_to_good", p[1], None)?,
                loss_good: get("loss_good", p[2], Some(0.0))?,
                loss_bad: get("loss_bad", p[3], Some(1.0))?,
            }
        }
    };
    model.validate().map_err(|e| {
        let line = given
            .iter()
            .find(|(k, _)| *k == e.parameter)
            .and_then(|(_, v)| v.as_ref())
            .and_then(|v| lines.of(v))
            .or(name_line);
        invalid(format!("{prefix}{}", e.parameter), line, e.problem)
    })
}

fn validate_channels(raw: &raw::RawChannel, graph: &Graph, lines: &Lines) -> Result<Channels, ScenarioError> {
    let coupling = match raw.coupling.as_ref().map(|c| (c.get_ref().as_str(), c)) {
        None | Some(("independent", _)) => Coupling::Independent,
        Some(("reciprocal", _)) => Coupling::Reciprocal,
        Some((other, c)) => {
            return Err(invalid(
                "channel.coupling",
                lines.of(c),
                format!("unknown coupling \"{other}\"; expected \"independent\" or \"reciprocal\""),
            ));
        }
    };
    if coupling == Coupling::Reciprocal && graph.topology() == Topology::Directed {
        return Err(invalid(
            "channel.coupling",
            raw.coupling.as_ref().and_then(|c| lines.of(c)),
            "reciprocal coupling needs undirected edges; a directed graph has none",
        ));
    }
    let base = parse_model(
        "channel.",
        raw.model.as_ref(),
        &raw.parameters(),
        None,
        None,
        lines,
    )?;
    let links = graph.links();
    let mut models = vec![base];
    let mut link_model = vec![0u32; links.len()];
    let index_of = |to: usize, from: usize| links.binary_search(&crate::graph::Link { to, from }).ok();
    let n = graph.agents();
    let mut set_by: Vec<Option<(usize, u32)>> = vec![None; links.len()];
    for (k, l) in raw.link.iter().flatten().enumerate() {
        let field = format!("channel.link[{}]", k + 1);
        let line = lines.of(l);
        let r = l.get_ref();
        for x in [r.from, r.to] {
            if x < 1 || x as u64 > n as u64 {
                return Err(invalid(
                    &field,
                    line,
                    format!("agent {x} does not exist (graph.agents = {n})"),
                ));
            }
        }
        let model = parse_model(
            &format!("{field}."),
            r.model.as_ref(),
            &r.parameters(),
            Some(&base),
            line,
            lines,
        )?;
        let m = crate::channel::intern_model(&mut models, model);
        let (to, from) = (r.to as usize - 1, r.from as usize - 1);
        let Some(idx) = index_of(to, from) else {
            return Err(invalid(
                &field,
                line,
                format!(
                    "there is no link from agent {} to agent {} in the graph",
                    r.from, r.to
                ),
            ));
        };
        let mut targets = vec![idx];
        if coupling == Coupling::Reciprocal
            && let Some(rev) = index_of(from, to)
        {
            targets.push(rev);
        }
        for t in targets {
            if let Some((prev, pm)) = set_by[t]
                && (pm != m || t == idx)
            {
                return Err(invalid(
                    &field,
                    line,
                    if t == idx && pm == m && prev != k {
                        format!("repeats channel.link[{}]", prev + 1)
                    } else {
                        format!(
                            "conflicts with channel.link[{}]: under reciprocal coupling both directions of an edge are one channel with one model",
                            prev + 1
                        )
                    },
                ));
            }
            set_by[t] = Some((k, m));
            link_model[t] = m;
        }
    }
    let input_base = match &raw.input_variance {
        Some(v) => variance("channel.input_variance", *v.get_ref(), lines.of(v))?,
        None => 0.0,
    };
    let mut input_variance = vec![input_base; n];
    let mut seen = vec![false; n];
    for (k, i) in raw.input.iter().flatten().enumerate() {
        let field = format!("channel.input[{}]", k + 1);
        let r = i.get_ref();
        if r.agent < 1 || r.agent as u64 > n as u64 {
            return Err(invalid(
                &field,
                lines.of(i),
                format!("agent {} does not exist (graph.agents = {n})", r.agent),
            ));
        }
        let a = r.agent as usize - 1;
        if seen[a] {
            return Err(invalid(
                &field,
                lines.of(i),
                format!("agent {} is overridden twice", r.agent),
            ));
        }
        seen[a] = true;
        input_variance[a] = variance(&format!("{field}.variance"), r.variance, lines.of(i))?;
    }
    Ok(Channels::with_models(
        coupling,
        models,
        link_model,
        input_variance,
    ))
}

fn validate_simulation(
    raw: &raw::RawSimulation,
    agents: usize,
    states: usize,
    lines: &Lines,
) -> Result<SimulationSettings, ScenarioError> {
    let d = SimulationSettings::default();
    let count = |field: &str, v: &Option<Spanned<i64>>, default: usize| -> Result<usize, ScenarioError> {
        match v {
            None => Ok(default),
            Some(x) if *x.get_ref() >= 1 => Ok(*x.get_ref() as usize),
            Some(x) => Err(invalid(
                field,
                lines.of(x),
                format!("must be a positive integer, found {}", x.get_ref()),
            )),
        }
    };
    let runs = count("simulation.runs", &raw.runs, d.runs)?;
    let steps = count("simulation.steps", &raw.steps, d.steps)?;
    for (field, v, top, x) in [
        ("simulation.runs", runs, limits::MAX_RUNS, &raw.runs),
        ("simulation.steps", steps, limits::MAX_STEPS, &raw.steps),
    ] {
        if v > top {
            return Err(invalid(
                field,
                x.as_ref().and_then(|x| lines.of(x)),
                format!("= {v}: at most {top}"),
            ));
        }
    }
    let seed = match &raw.seed {
        Some(s) => nonneg_int("simulation.seed", s, lines)? as u64,
        None => d.seed,
    };
    let scale = match &raw.x0_scale {
        Some(v) if v.get_ref().is_finite() && *v.get_ref() > 0.0 && *v.get_ref() <= limits::MAX_MAGNITUDE => {
            Some(*v.get_ref())
        }
        Some(v) => {
            return Err(invalid(
                "simulation.x0_scale",
                lines.of(v),
                format!(
                    "must be a number in (0, {:e}], found {}",
                    limits::MAX_MAGNITUDE,
                    v.get_ref()
                ),
            ));
        }
        None => None,
    };
    let x0 = match &raw.x0 {
        None => InitialState::Random {
            scale: scale.unwrap_or(1.0),
        },
        Some(v) => match v.get_ref() {
            toml::Value::String(s) if s == "random" => InitialState::Random {
                scale: scale.unwrap_or(1.0),
            },
            toml::Value::Array(rows) => {
                if let Some(sc) = &raw.x0_scale {
                    return Err(invalid(
                        "simulation.x0_scale",
                        lines.of(sc),
                        "applies only to x0 = \"random\"",
                    ));
                }
                if rows.len() != agents {
                    return Err(invalid(
                        "simulation.x0",
                        lines.of(v),
                        format!(
                            "needs one state vector per agent: {agents} vectors, found {}",
                            rows.len()
                        ),
                    ));
                }
                let mut out = Vec::with_capacity(agents);
                for (i, row) in rows.iter().enumerate() {
                    let field = format!("simulation.x0[{}]", i + 1);
                    let toml::Value::Array(cells) = row else {
                        return Err(invalid(
                            field,
                            lines.of(v),
                            format!("must be a vector of {states} numbers, found {row}"),
                        ));
                    };
                    if cells.len() != states {
                        return Err(invalid(
                            field,
                            lines.of(v),
                            format!(
                                "must have {states} entries (the agents' state dimension), found {}",
                                cells.len()
                            ),
                        ));
                    }
                    let mut r = Vec::with_capacity(states);
                    for c in cells {
                        let x = match c {
                            toml::Value::Float(x) => *x,
                            toml::Value::Integer(i) => *i as f64,
                            other => {
                                return Err(invalid(field, lines.of(v), format!("{other} is not a number")));
                            }
                        };
                        if !x.is_finite() || x.abs() > limits::MAX_MAGNITUDE {
                            return Err(invalid(
                                field,
                                lines.of(v),
                                format!(
                                    "{x} is not a finite number of magnitude at most {:e}",
                                    limits::MAX_MAGNITUDE
                                ),
                            ));
                        }
                        r.push(x);
                    }
                    out.push(r);
                }
                InitialState::Given(out)
            }
            other => {
                return Err(invalid(
                    "simulation.x0",
                    lines.of(v),
                    format!("expected \"random\" or a list of {agents} state vectors, found {other}"),
                ));
            }
        },
    };
    Ok(SimulationSettings {
        runs,
        steps,
        seed,
        x0,
    })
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

fn validate_protocol(
    raw: &raw::RawProtocol,
    agent: &Agent,
    lines: &Lines,
) -> Result<Protocol, ScenarioError> {
    let alpha = match &raw.alpha {
        None => AlphaRule::Optimal,
        Some(v) => match (positive_number("protocol.alpha", v, lines)?, v.get_ref()) {
            (Some(a), _) if a > limits::MAX_ALPHA => {
                return Err(invalid(
                    "protocol.alpha",
                    lines.of(v),
                    format!("= {a}: at most {:e}", limits::MAX_ALPHA),
                ));
            }
            (Some(a), _) if a > 0.0 => AlphaRule::Fixed(a),
            (Some(a), _) => {
                return Err(invalid(
                    "protocol.alpha",
                    lines.of(v),
                    format!("must be positive, found {a}"),
                ));
            }
            (None, toml::Value::String(s)) if s == "optimal" => AlphaRule::Optimal,
            (None, toml::Value::String(s)) if s == "remark2" => AlphaRule::Remark2,
            (None, toml::Value::String(s)) if s == "variance-free" => AlphaRule::VarianceFree,
            (None, other) => {
                return Err(invalid(
                    "protocol.alpha",
                    lines.of(v),
                    format!(
                        "expected a positive number or \"optimal\", \"remark2\", \"variance-free\"; found {other}"
                    ),
                ));
            }
        },
    };
    let limit = 1.0 / agent.mahler_measure();
    let delta = match &raw.delta {
        None => DeltaRule::Auto,
        Some(v) => match (positive_number("protocol.delta", v, lines)?, v.get_ref()) {
            (Some(d), _) if d < 0.0 => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!("must be ≥ 0, found {d}"),
                ));
            }
            (Some(d), _) if d >= limit && agent.inputs() == 1 => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!(
                        "δ̆ = {d} must be below 1/M(A) = {}: for single-input B the MARE needs |δ̆| < 1/M(A) \
                         (Lemma lric; for unstable A no solution exists beyond it) and the theorems need it too",
                        if limit < 1e-4 {
                            format!("{limit:.6e}")
                        } else {
                            format!("{limit:.6}")
                        }
                    ),
                ));
            }
            (Some(d), _) if d >= 1.0 => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!("must be below 1, found {d}"),
                ));
            }
            (Some(d), _) => DeltaRule::Fixed(d),
            (None, toml::Value::String(s)) if s == "auto" => DeltaRule::Auto,
            (None, other) => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!("expected a number in [0, 1/M(A)) or \"auto\"; found {other}"),
                ));
            }
        },
    };
    let n = agent.states();
    let q = match &raw.q {
        None => Matrix::identity(n, n),
        Some(v) => matrix_value("protocol.Q", v, n, lines)?,
    };
    if !is_positive_definite(q.as_ref()) {
        return Err(invalid(
            "protocol.Q",
            raw.q.as_ref().and_then(|v| lines.of(v)),
            "must be positive definite (Q > 0 in the MARE ric)",
        ));
    }
    Ok(Protocol { alpha, delta, q })
}

/// A square `n × n` matrix given as a scalar `s` (meaning `s·I`) or as an
/// array of rows; checked finite, of size `n` and symmetric.
fn matrix_value(
    field: &str,
    v: &Spanned<toml::Value>,
    n: usize,
    lines: &Lines,
) -> Result<Matrix, ScenarioError> {
    let line = lines.of(v);
    let m = match v.get_ref() {
        toml::Value::Float(_) | toml::Value::Integer(_) => {
            let s = positive_number(field, v, lines)?.unwrap_or(0.0);
            crate::linalg::scale(Matrix::identity(n, n).as_ref(), s)
        }
        toml::Value::Array(rows) => {
            let mut out = Vec::with_capacity(rows.len());
            for row in rows {
                let toml::Value::Array(cells) = row else {
                    return Err(invalid(field, line, "must be a number or an array of rows"));
                };
                let mut r = Vec::with_capacity(cells.len());
                for c in cells {
                    match c {
                        toml::Value::Float(x) => r.push(*x),
                        toml::Value::Integer(i) => r.push(*i as f64),
                        other => return Err(invalid(field, line, format!("entry {other} is not a number"))),
                    }
                }
                out.push(r);
            }
            matrix(field, &Spanned::new(v.span(), out), lines)?
        }
        other => {
            return Err(invalid(
                field,
                line,
                format!("must be a number or a matrix, found {other}"),
            ));
        }
    };
    if m.nrows() != n || m.ncols() != n {
        return Err(invalid(
            field,
            line,
            format!("must be {n}×{n}, found {}×{}", m.nrows(), m.ncols()),
        ));
    }
    if crate::linalg::fro((&m - m.transpose()).as_ref()) > 1e-12 * crate::linalg::fro(m.as_ref()) {
        return Err(invalid(field, line, "must be symmetric"));
    }
    Ok(m)
}

/// A `rcons riccati` problem file: keys `A`, `B`, `Q` (scalar or matrix),
/// optional `R` (scalar or matrix, default 0) and either `gamma` (default 1)
/// or `delta` (`γ = 1 − δ²`).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRiccati {
    #[serde(rename = "A")]
    a: Spanned<Vec<Vec<f64>>>,
    #[serde(rename = "B")]
    b: Spanned<Vec<Vec<f64>>>,
    #[serde(rename = "Q")]
    q: Spanned<toml::Value>,
    #[serde(rename = "R")]
    r: Option<Spanned<toml::Value>>,
    gamma: Option<Spanned<f64>>,
    delta: Option<Spanned<f64>>,
}

/// Parses a `rcons riccati` file into a validated [`crate::riccati::Mare`].
pub fn riccati_problem(text: &str) -> Result<crate::riccati::Mare, ScenarioError> {
    let raw: RawRiccati = toml::from_str(text)?;
    let lines = Lines(text);
    let (a, b) = system_matrices("", &raw.a, &raw.b, &lines)?;
    let q = matrix_value("Q", &raw.q, a.nrows(), &lines)?;
    let m = b.ncols();
    let r = match &raw.r {
        Some(v) => matrix_value("R", v, m, &lines)?,
        None => Matrix::zeros(m, m),
    };
    let gamma = match (&raw.gamma, &raw.delta) {
        (Some(g), Some(_)) => return Err(invalid("gamma", lines.of(g), "give gamma or delta, not both")),
        (Some(g), None) => *g.get_ref(),
        (None, Some(d)) => {
            let d = *d.get_ref();
            if !d.is_finite() || d < 0.0 {
                return Err(invalid(
                    "delta",
                    raw.delta.as_ref().and_then(|x| lines.of(x)),
                    format!("must be a number ≥ 0, found {d}"),
                ));
            }
            1.0 - d * d
        }
        (None, None) => 1.0,
    };
    // What the solver cannot recover from, named before it runs.
    let qline = lines.of(&raw.q);
    let qev = crate::linalg::symmetric_eigenvalues(q.as_ref());
    let qtop = qev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    if qev
        .first()
        .is_some_and(|&l| l < -1e-12 * qtop.max(f64::MIN_POSITIVE))
    {
        return Err(invalid(
            "Q",
            qline,
            "must be positive semidefinite (the MARE's Q = CᵀC)",
        ));
    }
    if let Some(l) = crate::agent::uncontrollable_modes(&a.transpose().to_owned(), &q)
        .into_iter()
        .find(|l| (l.modulus() - 1.0).abs() <= 1e-9)
    {
        return Err(invalid(
            "Q",
            qline,
            format!(
                "(A, Q) has the unobservable mode λ = {l} on the unit circle: the MARE has no stabilizing solution; make Q see that mode (e.g. Q positive definite)"
            ),
        ));
    }
    crate::riccati::Mare::new(a, b, q, r, gamma).map_err(|e| {
        let field = match &e {
            crate::riccati::RiccatiError::InvalidGamma { .. }
            | crate::riccati::RiccatiError::DeltaTooLarge { .. } => {
                if raw.delta.is_some() {
                    "delta"
                } else {
                    "gamma"
                }
            }
            crate::riccati::RiccatiError::RNotPositiveSemidefinite { .. } => "R",
            crate::riccati::RiccatiError::NotStabilizable { .. } => "B",
            _ => "A",
        };
        invalid(field, None, e.to_string())
    })
}
