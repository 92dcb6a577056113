//! Channel uncertainty as the analysis sees it: the variance `σ_ij²` of the
//! multiplicative uncertainty `1 + Δ_ij(k)` on every directed link `i ← j`
//! (Assumption 2), the coupling of the two directions of an edge, and the
//! input-channel variances `σ̃_i²` of Section 5 (Assumption 5).
//!
//! `σ²_max` is defined per theorem (NOTES.md, "Which σ²_max each theorem
//! uses"):
//!
//! | theorem | `σ²_max` |
//! |---|---|
//! | Theorem 1 (`thm1`) | `max over edges {σ_ij² + σ_ji²}` |
//! | Theorem 2 (`thm1lf`) | `max {σ_i1² over pinned i, σ_ij² + σ_ji² over follower edges}` (erratum 6) |
//! | Theorem 3 (`thm21`) | `ϱ² = max_i σ̃_i²` |
//!
//! For directed graphs (no theorem) the reported `σ²_max` is the Theorem 1
//! form over unordered pairs `{i, j}` joined by at least one link.
//!
//! Each link carries a physical [`ChannelModel`] ([`model`]); its mean gain
//! `μ_ij` and `σ_ij² = Var Δ_ij` are what the analysis sees. Input channels
//! (Section 5) are Gaussian with mean 1 and variance `σ̃_i²`.

pub mod model;

use std::collections::HashMap;

use serde::Serialize;

use crate::graph::{Graph, Topology};
pub use model::{ChannelModel, ModelError};

/// Whether the two directions of an undirected edge share one random
/// variable (NOTES.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Coupling {
    /// `Δ_ij` and `Δ_ji` independent (Assumption 2).
    #[default]
    Independent,
    /// One physical channel per edge: `Δ_ij = Δ_ji`.
    Reciprocal,
}

impl Coupling {
    /// Name in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Coupling::Independent => "independent",
            Coupling::Reciprocal => "reciprocal",
        }
    }
}

/// Validated channels of a graph.
#[derive(Debug, Clone)]
pub struct Channels {
    coupling: Coupling,
    /// The distinct models, first the section's default.
    models: Vec<ChannelModel>,
    /// Index into `models` per link, aligned with [`Graph::links`].
    link_model: Vec<u32>,
    /// `μ_ij` per link.
    link_mean: Vec<f64>,
    /// `σ_ij²` per link, aligned with [`Graph::links`].
    link_variance: Vec<f64>,
    /// `σ̃_i²` per agent.
    input_variance: Vec<f64>,
}

impl Channels {
    /// Gaussian channels from per-link and per-agent variances (aligned with
    /// [`Graph::links`] and the agents); the caller has validated signs and
    /// the reciprocal symmetry.
    pub fn new(coupling: Coupling, link_variance: Vec<f64>, input_variance: Vec<f64>) -> Self {
        let mut models: Vec<ChannelModel> = Vec::new();
        let link_model = link_variance
            .iter()
            .map(|&variance| {
                let m = ChannelModel::Gaussian { variance };
                index_of(&mut models, m)
            })
            .collect();
        Self::with_models(coupling, models, link_model, input_variance)
    }

    /// Channels from a table of models and each link's index into it.
    pub fn with_models(
        coupling: Coupling,
        models: Vec<ChannelModel>,
        link_model: Vec<u32>,
        input_variance: Vec<f64>,
    ) -> Self {
        let link_mean = link_model.iter().map(|&m| models[m as usize].mean()).collect();
        let link_variance = link_model
            .iter()
            .map(|&m| models[m as usize].variance())
            .collect();
        Channels {
            coupling,
            models,
            link_model,
            link_mean,
            link_variance,
            input_variance,
        }
    }

    /// The distinct link models.
    pub fn models(&self) -> &[ChannelModel] {
        &self.models
    }

    /// Each link's index into [`Channels::models`].
    pub fn link_model(&self) -> &[u32] {
        &self.link_model
    }

    /// `μ_ij` per link.
    pub fn link_mean(&self) -> &[f64] {
        &self.link_mean
    }

    /// The mean gain shared by every link, if they share one (an empty
    /// graph has mean 1).
    pub fn common_mean(&self) -> Option<f64> {
        let first = self.link_mean.first().copied().unwrap_or(1.0);
        self.link_mean.iter().all(|&m| m == first).then_some(first)
    }

    /// Whether there are links and every one is a Bernoulli dropout channel.
    pub fn is_dropout(&self) -> bool {
        !self.link_model.is_empty()
            && self
                .link_model
                .iter()
                .all(|&m| matches!(self.models[m as usize], ChannelModel::Dropout { .. }))
    }

    /// Whether every link model is white in time.
    pub fn is_white(&self) -> bool {
        self.link_model
            .iter()
            .all(|&m| self.models[m as usize].is_white())
    }

    /// A copy with every link variance multiplied by `s` and every input
    /// variance too (Gaussian channels with the same means are not
    /// representable for other models: the copy keeps `μ` and scales `σ²`).
    pub fn scaled_variances(&self, s: f64) -> Channels {
        let mut c = self.clone();
        c.link_variance.iter_mut().for_each(|v| *v *= s);
        c.input_variance.iter_mut().for_each(|v| *v *= s);
        c
    }

    /// The coupling.
    pub fn coupling(&self) -> Coupling {
        self.coupling
    }

    /// `σ_ij²` per link, aligned with [`Graph::links`].
    pub fn link_variance(&self) -> &[f64] {
        &self.link_variance
    }

    /// `σ̃_i²` per agent.
    pub fn input_variance(&self) -> &[f64] {
        &self.input_variance
    }

    /// Whether any link carries noise.
    pub fn has_link_noise(&self) -> bool {
        self.link_variance.iter().any(|&v| v > 0.0)
    }

    /// Whether any input channel carries noise.
    pub fn has_input_noise(&self) -> bool {
        self.input_variance.iter().any(|&v| v > 0.0)
    }

    /// `ϱ² = max_i σ̃_i²` (Theorem 3).
    pub fn rho2(&self) -> f64 {
        self.input_variance.iter().copied().fold(0.0, f64::max)
    }

    /// A copy in which every link has the same model (means and variances
    /// follow).
    pub fn with_uniform_model(&self, model: ChannelModel) -> Channels {
        let n = self.link_model.len();
        Self::with_models(
            self.coupling,
            vec![model],
            vec![0; n],
            self.input_variance.clone(),
        )
    }

    /// `σ²_max` of Theorem 1 (undirected), Theorem 2 (leader-follower), or
    /// its Theorem 1 form over linked pairs (directed).
    pub fn sigma2_max(&self, graph: &Graph) -> f64 {
        let mut pair: HashMap<(usize, usize), f64> = HashMap::new();
        let mut pinned = 0.0f64;
        for (l, &v) in graph.links().iter().zip(&self.link_variance) {
            if graph.topology() == Topology::LeaderFollower && l.from == 0 {
                pinned = pinned.max(v);
                continue;
            }
            let key = (l.to.min(l.from), l.to.max(l.from));
            *pair.entry(key).or_insert(0.0) += v;
        }
        pair.values().copied().fold(pinned, f64::max)
    }
}

fn index_of(models: &mut Vec<ChannelModel>, m: ChannelModel) -> u32 {
    match models.iter().position(|x| *x == m) {
        Some(i) => i as u32,
        None => {
            models.push(m);
            (models.len() - 1) as u32
        }
    }
}

/// The index of `m` in `models`, appended when new.
pub fn intern_model(models: &mut Vec<ChannelModel>, m: ChannelModel) -> u32 {
    index_of(models, m)
}
