//! The scenario file as written: plain serde structs, parsed strictly
//! (`deny_unknown_fields`). Nothing here is validated beyond TOML types;
//! [`super::Scenario::from_raw`] turns it into validated domain types.

use serde::Deserialize;
use toml::Spanned;

/// A whole scenario file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// `[agent]`.
    pub agent: RawAgent,
    /// `[graph]`.
    pub graph: RawGraph,
    /// `[channel]` (optional: noise-free).
    #[serde(default)]
    pub channel: RawChannel,
    /// `[protocol]` (optional: all defaults).
    #[serde(default)]
    pub protocol: RawProtocol,
}

/// `[agent]`: `A` and `B` as arrays of rows.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAgent {
    /// State matrix.
    #[serde(rename = "A")]
    pub a: Spanned<Vec<Vec<f64>>>,
    /// Input matrix.
    #[serde(rename = "B")]
    pub b: Spanned<Vec<Vec<f64>>>,
}

/// `[graph]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGraph {
    /// `"undirected"`, `"leader-follower"` or `"directed"`.
    pub topology: Spanned<String>,
    /// Number of agents `N` (leader included).
    pub agents: Spanned<i64>,
    /// A generator family.
    pub family: Option<Spanned<String>>,
    /// Explicit edges `[[i, j], …]`.
    pub edges: Option<Spanned<Vec<Vec<i64>>>>,
    /// Edge-list CSV file, relative to the scenario file.
    pub edges_file: Option<Spanned<String>>,
    /// Leader-follower: followers that receive from the leader.
    pub pinned: Option<Spanned<Vec<i64>>>,
    /// Random families: seed.
    pub seed: Option<Spanned<i64>>,
    /// Grid rows.
    pub rows: Option<Spanned<i64>>,
    /// Grid columns.
    pub cols: Option<Spanned<i64>>,
    /// Ring lattice / Watts–Strogatz neighbours per side.
    pub neighbors: Option<Spanned<i64>>,
    /// Random regular degree.
    pub degree: Option<Spanned<i64>>,
    /// Erdős–Rényi edge probability.
    pub p: Option<Spanned<f64>>,
    /// Watts–Strogatz rewiring probability.
    pub rewire: Option<Spanned<f64>>,
    /// Random geometric radius.
    pub radius: Option<Spanned<f64>>,
}

/// `[channel]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawChannel {
    /// `σ_ij²` of every directed link.
    pub variance: Option<Spanned<f64>>,
    /// `"independent"` or `"reciprocal"`.
    pub coupling: Option<Spanned<String>>,
    /// `σ̃_i²` of every agent's input channel (Section 5).
    pub input_variance: Option<Spanned<f64>>,
    /// Per-link overrides `[[channel.link]]`.
    pub link: Option<Vec<Spanned<RawLink>>>,
    /// Per-agent input overrides `[[channel.input]]`.
    pub input: Option<Vec<Spanned<RawInput>>>,
}

/// `[[channel.link]]`: `from = j, to = i` sets `σ_ij²`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLink {
    /// Sender `j`.
    pub from: i64,
    /// Receiver `i`.
    pub to: i64,
    /// `σ_ij²`.
    pub variance: f64,
}

/// `[[channel.input]]`: `σ̃_i²` of one agent.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawInput {
    /// Agent `i`.
    pub agent: i64,
    /// `σ̃_i²`.
    pub variance: f64,
}

/// `[protocol]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawProtocol {
    /// A number or `"optimal"`, `"remark2"`, `"variance-free"`.
    pub alpha: Option<Spanned<toml::Value>>,
    /// A number or `"auto"`.
    pub delta: Option<Spanned<toml::Value>>,
    /// A scalar (`q·I`) or a matrix.
    #[serde(rename = "Q")]
    pub q: Option<Spanned<toml::Value>>,
}
