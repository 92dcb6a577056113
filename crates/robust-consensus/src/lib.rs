//! # robust-consensus
//!
//! Mean-square consensus of linear multi-agent systems
//! `x_i(k+1) = A x_i(k) + B u_i(k)` communicating over stochastic uncertain
//! channels, after Li & Chen, "Robust consensus for multi-agent systems
//! communicating over stochastic uncertain networks". Each link `i ← j`
//! multiplies the relative state by `1 + Δ_ij(k)`, a white noise of variance
//! `σ_ij²`, and the protocol is
//! `u_i = α Σ_j a_ij (1 + Δ_ij) K (x_i − x_j)` (the paper's `signals`).
//!
//! The crate is organised after the mathematics:
//!
//! | module | contents |
//! |---|---|
//! | [`agent`] | agent dynamics, Mahler measure, stabilizability (Assumption 1) |
//! | [`graph`] | topologies, generators, Laplacians, spectra of large sparse graphs |
//! | [`channel`] | channel variances, coupling, the `σ²_max` of each theorem |
//! | [`riccati`] | the MARE `ric` and DARE solvers, Stein equations |
//! | [`conditions`] | Theorems 1–3 (`thm1`, `thm1lf`, `thm21`), margins, optimal α |
//! | [`design`] | the protocol design: α, δ̆, `P`, `K` |
//! | [`scenario`] | scenario files: raw TOML, validation into [`scenario::Scenario`] |
//! | [`exact`] | exact mean-square analysis: second-moment operator, ρ, critical variance, exact D(k) |
//! | [`analysis`] | the full analysis report of a scenario |
//! | [`simulation`] | Monte Carlo of the protocol over random channel models |
//! | [`sweep`] | parameter sweeps: axes, points, resumable results, shards and merging |
//!
//! Linear algebra is done with [`faer`] (see [`linalg`]).
#![deny(missing_docs)]

pub mod agent;
pub mod analysis;
pub mod channel;
pub mod conditions;
pub mod design;
pub mod exact;
pub mod graph;
pub mod limits;
pub mod linalg;
pub mod riccati;
pub mod scenario;
pub mod simulation;
pub mod sweep;
