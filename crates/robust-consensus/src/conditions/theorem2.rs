//! Theorem 2 (`thm1lf`, condition `concons1nlf`): leader-follower graphs.
//!
//! `(αλ_i − 1)² + α²σ̃²_max λ_i < 1/M(A)²` at the smallest and largest
//! eigenvalue of `L₁` (the followers' block of `L`, pinning on the
//! diagonal), with `σ̃²_max = max{σ_i1² over pinned followers i,
//! σ_ij² + σ_ji² over follower edges}`: pinned links enter with their own
//! variance, not doubled (NOTES.md erratum 6, Remark 5).

use super::{Condition, Theorem};

/// Theorem 2's condition for the spectrum of `L₁` and `σ̃²_max`.
pub fn condition(lambda_min: f64, lambda_max: f64, sigma2_max: f64, mahler: f64) -> Condition {
    Condition {
        theorem: Theorem::Two,
        lambda_min,
        lambda_max,
        sigma2: sigma2_max,
        mahler,
    }
}
