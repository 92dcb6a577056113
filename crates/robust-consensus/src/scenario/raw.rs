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
    /// `[simulation]` (optional: defaults).
    #[serde(default)]
    pub simulation: RawSimulation,
    /// `[sweep]`: read by [`crate::sweep`]; the scenario itself ignores it.
    pub sweep: Option<toml::Value>,
    /// `[markov]`: a switching network (`super::markov`).
    pub markov: Option<RawMarkov>,
}

/// `[markov]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMarkov {
    /// `p_st` by rows.
    pub transition: Spanned<Vec<Vec<f64>>>,
    /// The distribution of the first mode.
    pub initial: Option<Spanned<Vec<f64>>>,
    /// `[[markov.mode]]`.
    #[serde(default)]
    pub mode: Vec<RawMode>,
}

/// `[[markov.mode]]`: a name and overrides of `[graph]` and `[channel]`
/// keys (checked when merged, `super::markov`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMode {
    /// The mode's name.
    pub name: Spanned<String>,
    /// Overrides of `[graph]` keys.
    pub graph: Option<toml::Table>,
    /// Overrides of `[channel]` keys.
    pub channel: Option<toml::Table>,
}

/// The parameters of a channel model, shared by `[channel]` and
/// `[[channel.link]]`.
#[derive(Debug, Default, Clone)]
pub struct RawModelParameters {
    /// Gaussian: `Var Δ`.
    pub variance: Option<Spanned<f64>>,
    /// Dropout: delivery probability.
    pub delivery: Option<Spanned<f64>>,
    /// Uniform: half width.
    pub half_width: Option<Spanned<f64>>,
    /// Rice: K factor.
    pub k_factor: Option<Spanned<f64>>,
    /// Rice: mean power.
    pub omega: Option<Spanned<f64>>,
    /// Gilbert–Elliott: good → bad.
    pub p_good_to_bad: Option<Spanned<f64>>,
    /// Gilbert–Elliott: bad → good.
    pub p_bad_to_good: Option<Spanned<f64>>,
    /// Gilbert–Elliott: loss in the good state.
    pub loss_good: Option<Spanned<f64>>,
    /// Gilbert–Elliott: loss in the bad state.
    pub loss_bad: Option<Spanned<f64>>,
}

/// `[simulation]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSimulation {
    /// Number of independent runs.
    pub runs: Option<Spanned<i64>>,
    /// Steps per run.
    pub steps: Option<Spanned<i64>>,
    /// Seed.
    pub seed: Option<Spanned<i64>>,
    /// `"random"` or a list of N state vectors.
    pub x0: Option<Spanned<toml::Value>>,
    /// Standard deviation of random initial states.
    pub x0_scale: Option<Spanned<f64>>,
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
    /// The model of every link (default `"gaussian"`).
    pub model: Option<Spanned<String>>,
    /// Gaussian: `Var Δ`.
    pub variance: Option<Spanned<f64>>,
    /// Dropout: delivery probability.
    pub delivery: Option<Spanned<f64>>,
    /// Uniform: half width.
    pub half_width: Option<Spanned<f64>>,
    /// Rice: K factor.
    pub k_factor: Option<Spanned<f64>>,
    /// Rice: mean power.
    pub omega: Option<Spanned<f64>>,
    /// Gilbert–Elliott: good → bad.
    pub p_good_to_bad: Option<Spanned<f64>>,
    /// Gilbert–Elliott: bad → good.
    pub p_bad_to_good: Option<Spanned<f64>>,
    /// Gilbert–Elliott: loss in the good state.
    pub loss_good: Option<Spanned<f64>>,
    /// Gilbert–Elliott: loss in the bad state.
    pub loss_bad: Option<Spanned<f64>>,
    /// `"independent"` or `"reciprocal"`.
    pub coupling: Option<Spanned<String>>,
    /// `σ̃_i²` of every agent's input channel (Section 5).
    pub input_variance: Option<Spanned<f64>>,
    /// Per-link overrides `[[channel.link]]`.
    pub link: Option<Vec<Spanned<RawLink>>>,
    /// Per-agent input overrides `[[channel.input]]`.
    pub input: Option<Vec<Spanned<RawInput>>>,
}

/// `[[channel.link]]`: `from = j, to = i` sets the channel `i ← j`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLink {
    /// Sender `j`.
    pub from: i64,
    /// Receiver `i`.
    pub to: i64,
    /// The model (default: the section's).
    pub model: Option<Spanned<String>>,
    /// Gaussian: `Var Δ`.
    pub variance: Option<Spanned<f64>>,
    /// Dropout: delivery probability.
    pub delivery: Option<Spanned<f64>>,
    /// Uniform: half width.
    pub half_width: Option<Spanned<f64>>,
    /// Rice: K factor.
    pub k_factor: Option<Spanned<f64>>,
    /// Rice: mean power.
    pub omega: Option<Spanned<f64>>,
    /// Gilbert–Elliott: good → bad.
    pub p_good_to_bad: Option<Spanned<f64>>,
    /// Gilbert–Elliott: bad → good.
    pub p_bad_to_good: Option<Spanned<f64>>,
    /// Gilbert–Elliott: loss in the good state.
    pub loss_good: Option<Spanned<f64>>,
    /// Gilbert–Elliott: loss in the bad state.
    pub loss_bad: Option<Spanned<f64>>,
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
    /// `"mare"`, `"exact-optimal"` or an `m × n` matrix.
    pub gain: Option<Spanned<toml::Value>>,
    /// With `gain = "exact-optimal"`: `"critical-scale"`, `"decay"`,
    /// `"delivery"`.
    pub objective: Option<Spanned<toml::Value>>,
}

macro_rules! parameters_of {
    ($t:ty) => {
        impl $t {
            /// The model parameters given here.
            pub fn parameters(&self) -> RawModelParameters {
                RawModelParameters {
                    variance: self.variance.clone(),
                    delivery: self.delivery.clone(),
                    half_width: self.half_width.clone(),
                    k_factor: self.k_factor.clone(),
                    omega: self.omega.clone(),
                    p_good_to_bad: self.p_good_to_bad.clone(),
                    p_bad_to_good: self.p_bad_to_good.clone(),
                    loss_good: self.loss_good.clone(),
                    loss_bad: self.loss_bad.clone(),
                }
            }
        }
    };
}
parameters_of!(RawChannel);
parameters_of!(RawLink);
