//! Theorem 3 (`thm21`): undirected graphs with uncertain *input* channels
//! (Section 5, protocol `signali`), in its corrected form
//!
//! `(αλ_i − 1)² + α²ϱ²λ_i² < 1/M(A)²`, `i = 2, N`, `ϱ² = max_i σ̃_i²`.
//!
//! The paper prints `α²ϱ²λ_i` (λ not squared). That is a misprint: input
//! noise multiplies `(Lx)_i`, and the proof itself bounds
//! `E{Λ₁Y₂ᵀΔY₂Y₂ᵀΔY₂Λ₁} ≤ ϱ²Λ₁²`. On the paper's 6-cycle with α = 0.25,
//! ϱ² = 2 and the paper's K the printed form gives 0.69 (certified) while the
//! exact mean-square spectral radius is 1.03 (divergent); the corrected
//! form gives 2.0 (NOTES.md).

use super::{Condition, Theorem};

/// Theorem 3's (corrected) condition for `λ_2, λ_N` and `ϱ²`.
pub fn condition(lambda_2: f64, lambda_n: f64, rho2: f64, mahler: f64) -> Condition {
    Condition {
        theorem: Theorem::Three,
        lambda_min: lambda_2,
        lambda_max: lambda_n,
        sigma2: rho2,
        mahler,
    }
}
