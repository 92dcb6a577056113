//! Theorem 1 (`thm1`, condition `concons1`): undirected connected graphs
//! with independent (or reciprocal) link noise.
//!
//! `(αλ_i − 1)² + α²σ²_max λ_i < 1/M(A)²` for `i = 2, N`, with `λ_2, λ_N`
//! the smallest nonzero and the largest eigenvalue of `L` and
//! `σ²_max = max over edges {σ_ij² + σ_ji²}`. Reciprocal coupling gives the
//! same `E{ΠᵀΠ}` in the proof, hence the same condition (NOTES.md §3).

use super::{Condition, Theorem};

/// Theorem 1's condition for the spectrum `λ_2, λ_N` and `σ²_max`.
pub fn condition(lambda_2: f64, lambda_n: f64, sigma2_max: f64, mahler: f64) -> Condition {
    Condition {
        theorem: Theorem::One,
        lambda_min: lambda_2,
        lambda_max: lambda_n,
        sigma2: sigma2_max,
        mahler,
    }
}
