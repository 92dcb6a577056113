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

use std::collections::HashMap;

use serde::Serialize;

use crate::graph::{Graph, Topology};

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

/// Validated channel variances of a graph.
#[derive(Debug, Clone)]
pub struct Channels {
    coupling: Coupling,
    /// `σ_ij²` per link, aligned with [`Graph::links`].
    link_variance: Vec<f64>,
    /// `σ̃_i²` per agent.
    input_variance: Vec<f64>,
}

impl Channels {
    /// Channels from per-link and per-agent variances (aligned with
    /// [`Graph::links`] and the agents); the caller has validated signs and
    /// the reciprocal symmetry.
    pub fn new(coupling: Coupling, link_variance: Vec<f64>, input_variance: Vec<f64>) -> Self {
        Channels {
            coupling,
            link_variance,
            input_variance,
        }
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
