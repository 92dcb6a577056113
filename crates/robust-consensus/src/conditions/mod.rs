//! The paper's sufficient conditions (Theorems 1–3) and their margins.
//!
//! All three theorems have the shape
//!
//! ```text
//! f(α, λ) = (αλ − 1)² + α² σ² λ^p < 1/M(A)²,    λ ∈ {λ_min, λ_max},
//! ```
//!
//! with `p = 1` for Theorems 1 and 2 (`concons1`, `concons1nlf`) and `p = 2`
//! for Theorem 3 (`thm21`) — the paper prints `p = 1` there, but its proof
//! bounds the noise by `ϱ²Λ₁²` (NOTES.md; the printed form certifies a
//! divergent network). `f` is convex in `λ`, so the two extreme eigenvalues
//! suffice. Which `λ` and which `σ²` enter is decided in [`theorem1`],
//! [`theorem2`] and [`theorem3`]; this module holds the shared algebra.
//!
//! # Closed forms (derived here, checked against brute force in tests)
//!
//! Write `r² = 1/M(A)²`, `f_i(α) = f(α, λ_i)`.
//!
//! * **Optimal α.** `f_i(α) = α²(λ_i² + σ²λ_i^p) − 2αλ_i + 1` is a convex
//!   parabola with minimiser `α_i = λ_i/(λ_i² + σ²λ_i^p)`. Since
//!   `f_1 − f_2 = α(α c − 2d)` is linear after dividing by α, the two curves
//!   cross once for `α > 0`, at
//!   `α_eq = 2(λ_1 − λ_2)/(λ_1² − λ_2² + σ²(λ_1^p − λ_2^p))`, which for `p = 1`
//!   is Remark 2's `2/(λ_2 + λ_N + σ²)` and for `p = 2` is
//!   `2/((1 + ϱ²)(λ_2 + λ_N))`. The minimiser of `max(f_1, f_2)` is one of
//!   `{α_1, α_2, α_eq}`; for `p = 1`, `α_eq` is optimal exactly when
//!   `σ² ≤ λ_N − λ_2` (else `α_1 = 1/(λ_2 + σ²)`).
//! * **`max_sigma2_max` (α fixed).** `f_i < r²` iff
//!   `σ² < h_i(α) = (r² − (1 − αλ_i)²)/(α²λ_i^p)`; the margin is
//!   `min_i h_i(α)` (negative when even the noise-free condition fails).
//! * **`certified_sigma2_max`.** The same with `δ̆²` in place of `r²`: the
//!   largest `σ²` for which `max_i f_i ≤ δ̆²`, i.e. this `K` stays certified.
//! * **`max_sigma2_max_optimal_alpha`.** `sup_α min_i h_i(α)`. With
//!   `t = αλ`, `h = λ^{2−p}(r² − (1 − t)²)/t²` is maximal at `t = 1 − r²`
//!   with value `λ^{2−p} r²/(1 − r²)`, so each `h_i` is unimodal in α with
//!   maximiser `α_i* = (1 − r²)/λ_i`; `h_1 = h_2` is the quadratic
//!   `α²(λ_1^pλ_2² − λ_2^pλ_1²) + 2α(λ_2^pλ_1 − λ_1^pλ_2) + (r² − 1)(λ_2^p − λ_1^p) = 0`.
//!   The supremum is attained at one of `α_1*, α_2*` or a positive root.
//!   When `M(A) = 1` (`r = 1`) it is unbounded (Remark 4).
//! * **`concons1n` bound** (Theorems 1–2, Remark 2's α). With `a = λ_N`,
//!   `b = λ_2`, the numerator of `concons1n` is `(s + a + b)² − 4ab`, so the
//!   condition is `(a + b + s)² < 4ab/(1 − r²)`, i.e.
//!   `σ² < 2√(ab/(1 − r²)) − a − b`.
//! * **Noise-free consensusability** (Remark 2):
//!   `(1 − λ_2/λ_N)/(1 + λ_2/λ_N) < 1/M(A)`.

pub mod theorem1;
pub mod theorem2;
pub mod theorem3;

use serde::Serialize;

/// Which theorem of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Theorem {
    /// Theorem 1 (`thm1`): undirected graphs, link noise.
    One,
    /// Theorem 2 (`thm1lf`): leader-follower graphs, link noise.
    Two,
    /// Theorem 3 (`thm21`, corrected): undirected graphs, input noise.
    Three,
}

impl Theorem {
    /// 1, 2 or 3.
    pub fn number(self) -> u8 {
        match self {
            Theorem::One => 1,
            Theorem::Two => 2,
            Theorem::Three => 3,
        }
    }
}

/// One theorem's condition, instantiated for a network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Condition {
    /// The theorem.
    pub theorem: Theorem,
    /// `λ_min`.
    pub lambda_min: f64,
    /// `λ_max`.
    pub lambda_max: f64,
    /// `σ²_max` (Theorems 1–2) or `ϱ²` (Theorem 3).
    pub sigma2: f64,
    /// Mahler measure `M(A)`.
    pub mahler: f64,
}

impl Condition {
    fn power(&self) -> i32 {
        if self.theorem == Theorem::Three { 2 } else { 1 }
    }

    fn lambdas(&self) -> [f64; 2] {
        [self.lambda_min, self.lambda_max]
    }

    /// `f(α, λ) = (αλ − 1)² + α²σ²λ^p`.
    pub fn f(&self, alpha: f64, lambda: f64) -> f64 {
        (alpha * lambda - 1.0).powi(2) + alpha * alpha * self.sigma2 * lambda.powi(self.power())
    }

    /// The left-hand side `max_{λ ∈ {λ_min, λ_max}} f(α, λ)`.
    pub fn lhs(&self, alpha: f64) -> f64 {
        self.lambdas()
            .iter()
            .map(|&l| self.f(alpha, l))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The right-hand side `1/M(A)²`.
    pub fn rhs(&self) -> f64 {
        1.0 / (self.mahler * self.mahler)
    }

    /// Whether the condition holds strictly.
    pub fn holds(&self, alpha: f64) -> bool {
        self.lhs(alpha) < self.rhs()
    }

    /// The α minimising [`Condition::lhs`] (see the module docs).
    pub fn optimal_alpha(&self) -> f64 {
        let p = self.power();
        let [l1, l2] = self.lambdas();
        let mut candidates: Vec<f64> = self
            .lambdas()
            .iter()
            .map(|&l| l / (l * l + self.sigma2 * l.powi(p)))
            .collect();
        let den = l1 * l1 - l2 * l2 + self.sigma2 * (l1.powi(p) - l2.powi(p));
        if den.abs() > 0.0 && (l1 - l2).abs() > 0.0 {
            candidates.push(2.0 * (l1 - l2) / den);
        }
        candidates
            .into_iter()
            .filter(|&a| a > 0.0 && a.is_finite())
            .min_by(|&a, &b| self.lhs(a).total_cmp(&self.lhs(b)))
            .unwrap_or(1.0 / l2)
    }

    /// Remark 2's `α = 2/(λ_min + λ_max + σ²)`, as printed.
    pub fn remark2_alpha(&self) -> f64 {
        2.0 / (self.lambda_min + self.lambda_max + self.sigma2)
    }

    /// `α = 2/(λ_min + λ_max)` (`concons1n2`, variances unknown).
    pub fn variance_free_alpha(&self) -> f64 {
        2.0 / (self.lambda_min + self.lambda_max)
    }

    /// `min_i (bound − (αλ_i − 1)²)/(α²λ_i^p)`: the largest `σ²` with
    /// `max_i f_i(α) ≤ bound`.
    fn sigma2_margin(&self, alpha: f64, bound: f64) -> f64 {
        self.lambdas()
            .iter()
            .map(|&l| (bound - (alpha * l - 1.0).powi(2)) / (alpha * alpha * l.powi(self.power())))
            .fold(f64::INFINITY, f64::min)
    }

    /// The largest `σ²_max` for which the condition holds with α fixed
    /// (`max_sigma2_max`; negative if the noise-free condition fails).
    pub fn max_sigma2(&self, alpha: f64) -> f64 {
        self.sigma2_margin(alpha, self.rhs())
    }

    /// The largest `σ²_max` for which this design (α and the `K` of `δ̆`)
    /// is certified (`certified_sigma2_max`).
    pub fn certified_sigma2(&self, alpha: f64, delta: f64) -> f64 {
        self.sigma2_margin(alpha, delta * delta)
    }

    /// The largest `σ²_max` for which some α satisfies the condition
    /// (`max_sigma2_max_optimal_alpha`); `None` when unbounded (`M(A) = 1`).
    pub fn max_sigma2_any_alpha(&self) -> Option<f64> {
        let r2 = self.rhs();
        if r2 >= 1.0 - 1e-15 {
            return None;
        }
        let p = self.power();
        let [l1, l2] = self.lambdas();
        let mut candidates = vec![(1.0 - r2) / l1, (1.0 - r2) / l2];
        let qa = l1.powi(p) * l2 * l2 - l2.powi(p) * l1 * l1;
        let qb = 2.0 * (l2.powi(p) * l1 - l1.powi(p) * l2);
        let qc = (r2 - 1.0) * (l2.powi(p) - l1.powi(p));
        let qa_scale = (l1.powi(p) * l2 * l2).abs() + (l2.powi(p) * l1 * l1).abs();
        if qa.abs() > 1e-12 * qa_scale {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 {
                let s = disc.sqrt();
                candidates.push((-qb + s) / (2.0 * qa));
                candidates.push((-qb - s) / (2.0 * qa));
            }
        } else if qb.abs() > 1e-300 {
            candidates.push(-qc / qb);
        }
        candidates
            .into_iter()
            .filter(|&a| a > 0.0 && a.is_finite())
            .map(|a| self.sigma2_margin(a, r2))
            .fold(None, |acc: Option<f64>, v| Some(acc.map_or(v, |m| m.max(v))))
    }

    /// The largest `σ²_max` allowed by `concons1n` (Remark 2's α), Theorems
    /// 1–2 only: `2√(λ_min λ_max/(1 − r²)) − λ_min − λ_max`; `None` when
    /// unbounded (`M(A) = 1`) or for Theorem 3.
    pub fn remark2_bound(&self) -> Option<f64> {
        let r2 = self.rhs();
        if self.theorem == Theorem::Three || r2 >= 1.0 - 1e-15 {
            return None;
        }
        let (a, b) = (self.lambda_max, self.lambda_min);
        Some(2.0 * (a * b / (1.0 - r2)).sqrt() - a - b)
    }

    /// The admissible interval `[√LHS, 1/M(A))` for `δ̆` (Theorem 1's
    /// design clause); empty when `√LHS ≥ 1/M(A)`.
    pub fn delta_interval(&self, alpha: f64) -> (f64, f64) {
        (self.lhs(alpha).sqrt(), 1.0 / self.mahler)
    }

    /// Whether `δ̆` certifies the gain: `LHS ≤ δ̆² < 1/M(A)²`.
    pub fn certifies(&self, alpha: f64, delta: f64) -> bool {
        let d2 = delta * delta;
        self.lhs(alpha) <= d2 && d2 < self.rhs()
    }
}

/// The noise-free consensusability test of Remark 2:
/// `(1 − λ_min/λ_max)/(1 + λ_min/λ_max) < 1/M(A)`. Returns the left-hand
/// side.
pub fn noise_free_lhs(lambda_min: f64, lambda_max: f64) -> f64 {
    let q = lambda_min / lambda_max;
    (1.0 - q) / (1.0 + q)
}
