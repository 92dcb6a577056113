//! The modified algebraic Riccati equation (MARE).
//!
//! Solves, for the stabilizing solution `P = Pᵀ`,
//!
//! ```text
//! P = AᵀPA + Q − γ · AᵀPB (BᵀPB + R)⁻¹ BᵀPA,        0 < γ ≤ 1,  R ⪰ 0,
//! ```
//!
//! and returns the gain `K = −(BᵀPB + R)⁻¹ BᵀPA`. The paper's equation `ric`
//! is the case `R = 0`, `γ = 1 − δ̆²`; `γ = 1` is the standard discrete-time
//! algebraic Riccati equation (DARE). Multi-input `B` is allowed.
//!
//! # Method
//!
//! 1. The DARE (`γ = 1`) is solved by the structure-preserving doubling
//!    algorithm ([`sda`]), quadratically convergent. When `R` is singular
//!    (the paper's `R = 0`) the equation is first shifted, `P = Y + cI`,
//!    which turns it into a DARE in `Y` with `R̂ = R + cBᵀB ≻ 0` and a cross
//!    term that is then eliminated (see [`sda::solve_dare`]).
//! 2. For `γ < 1`, the MARE operator `g_γ(P)` is monotone and `g_γ ≥ g_1`, so
//!    the value iteration `P ← g_γ(P)` started at the DARE solution increases
//!    monotonically to the MARE's stabilizing solution when one exists
//!    (Sinopoli et al. 2004) and diverges otherwise.
//! 3. Every few value iterations, and at the end, Newton's method
//!    (Kleinman–Hewer policy iteration for the MARE) is tried from the
//!    current iterate: the step `Δ` solves the generalised Stein equation
//!    `Δ − (1−γ)AᵀΔA − γA_KᵀΔA_K = g_γ(P) − P` ([`stein`]). It converges
//!    quadratically and polishes the residual to rounding level.
//!
//! Neither faer nor nalgebra has a Riccati solver (and the MARE with `γ < 1`
//! has no Hamiltonian/symplectic-pencil formulation), hence this module.
//!
//! # Errors
//!
//! [`RiccatiError`]: dimensions, `γ ∉ (0, 1]`, `(A, B)` not stabilizable
//! (PBH, naming the mode), `δ̆ = √(1−γ) ≥ 1/M(A)` for single-input `B` (for
//! unstable `A` no positive-definite solution exists there: NOTES.md
//! erratum 5), non-convergence.
//!
//! # Reference
//!
//! L. Schenato, B. Sinopoli, M. Franceschetti, K. Poolla, S. Sastry,
//! "Foundations of control and estimation over lossy networks", Proc. IEEE
//! 2007 (the MARE, Lemma `lric`). E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, "A
//! structure-preserving doubling algorithm for continuous-time algebraic
//! Riccati equations", LAA 2005 (SDA). G. Hewer, "An iterative technique
//! for the computation of the steady state gains for the discrete optimal
//! regulator", IEEE TAC 1971 (Newton).

pub mod sda;
pub mod stein;

use serde::Serialize;

use crate::agent::{Eigenvalue, mahler_measure, unstabilizable_mode};
use crate::linalg::{
    Matrix, congruence, fro, identity, is_positive_definite, max_abs, scale, solve, symmetric_eigenvalues,
    symmetrize,
};

/// Errors of the MARE solver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RiccatiError {
    /// A matrix has the wrong shape.
    #[error("{name} must be {expected_rows}×{expected_cols}, found {rows}×{cols}")]
    Dimension {
        /// Which matrix (`"B"`, `"Q"`, `"R"`, …).
        name: &'static str,
        /// Expected rows.
        expected_rows: usize,
        /// Expected columns.
        expected_cols: usize,
        /// Rows found.
        rows: usize,
        /// Columns found.
        cols: usize,
    },
    /// A matrix has a NaN or infinite entry.
    #[error("{name} has a non-finite entry")]
    NotFinite {
        /// Which matrix.
        name: &'static str,
    },
    /// `Q` or `R` is not symmetric.
    #[error("{name} must be symmetric")]
    NotSymmetric {
        /// Which matrix.
        name: &'static str,
    },
    /// `R` has a negative eigenvalue.
    #[error("R must be positive semidefinite; its smallest eigenvalue is {min_eigenvalue:e}")]
    RNotPositiveSemidefinite {
        /// The smallest eigenvalue of `R`.
        min_eigenvalue: f64,
    },
    /// `γ` outside `(0, 1]`.
    #[error("gamma = {gamma} must lie in (0, 1]")]
    InvalidGamma {
        /// The value given.
        gamma: f64,
    },
    /// `(A, B)` is not stabilizable.
    #[error("(A, B) is not stabilizable: the mode λ = {eigenvalue} (|λ| = {modulus:.6}) is not reached by B")]
    NotStabilizable {
        /// The uncontrollable eigenvalue with `|λ| ≥ 1`.
        eigenvalue: Eigenvalue,
        /// Its modulus.
        modulus: f64,
    },
    /// `δ̆ ≥ 1/M(A)` for single-input `B`.
    #[error(
        "delta = {delta} must be below 1/M(A) = {limit} for single-input B: \
         beyond it the MARE has no positive-definite solution for unstable A"
    )]
    DeltaTooLarge {
        /// `δ̆ = √(1 − γ)`.
        delta: f64,
        /// `1/M(A)`.
        limit: f64,
    },
    /// The iteration did not converge (for `γ < 1` typically because `γ` is
    /// below the critical value, for multi-input `B` not given by `M(A)`).
    #[error(
        "the MARE solver did not converge after {iterations} iterations ({}): {stall}",
        if residual.is_finite() { format!("relative residual {residual:.6e}") } else { "no finite residual".to_string() }
    )]
    NoConvergence {
        /// Iterations spent.
        iterations: usize,
        /// Relative residual of the last iterate.
        residual: f64,
        /// How it failed, with the likely cause.
        stall: Stall,
    },
}

/// How the MARE iteration failed ([`RiccatiError::NoConvergence`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Stall {
    /// The iterates grew without bound.
    #[error(
        "the iterates grew to ‖P‖_F = {norm:.3e}: no stabilizing solution exists for this γ (δ̆ too large; \
         for multi-input B the limit is not 1/M(A)), or it is too large to compute in double precision"
    )]
    Diverged {
        /// `‖P‖_F` of the last iterate (may be infinite).
        norm: f64,
    },
    /// `BᵀPB + R` became singular (with `R = 0`: `B` loses rank through `P`).
    #[error("BᵀPB + R became singular (R = 0 and P does not see the range of B)")]
    Singular,
    /// The residual stalled above the acceptance threshold.
    #[error(
        "the residual stalled above 1e-6 at ‖P‖_F = {norm:.3e}, ‖A‖_F = {norm_a:.3e}: the equation is too \
         ill-conditioned for double precision (e.g. a long Jordan chain or widely spread eigenvalues of A)"
    )]
    Stalled {
        /// `‖P‖_F` of the best iterate.
        norm: f64,
        /// `‖A‖_F`.
        norm_a: f64,
    },
    /// The fixed point found does not stabilise the mean-square closed loop.
    #[error("the fixed point found is not the stabilizing solution")]
    NotStabilizing,
}

/// Relative residual above which a converged iterate is not accepted.
const ACCEPT_RESIDUAL: f64 = 1e-6;

/// A validated MARE problem.
#[derive(Debug, Clone)]
pub struct Mare {
    a: Matrix,
    b: Matrix,
    q: Matrix,
    r: Matrix,
    gamma: f64,
}

/// The stabilizing solution of a MARE.
#[derive(Debug, Clone)]
pub struct MareSolution {
    /// The solution `P`.
    pub p: Matrix,
    /// The gain `K = −(BᵀPB + R)⁻¹BᵀPA`.
    pub k: Matrix,
    /// Relative residual `‖g_γ(P) − P‖_F / max(‖P‖_F, ‖Q‖_F)`.
    pub residual: f64,
    /// Largest absolute entry of `g_γ(P) − P`.
    pub residual_max: f64,
    /// Iterations of all stages (doubling, value iteration, Newton).
    pub iterations: usize,
}

/// How to solve: the default pipeline or the value-iteration-only path used
/// as an independent second method in tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum MareMethod {
    /// Doubling for the DARE, then value iteration and Newton.
    Auto,
    /// Value iteration from `P₀ = Q` (needs `Q ≻ 0`), then Newton; no doubling.
    ValueIteration,
}

impl Mare {
    /// Validates `A (n×n)`, `B (n×m)`, `Q (n×n, symmetric)`, `R (m×m,
    /// symmetric, ⪰ 0)`, `γ ∈ (0, 1]`, stabilizability, and for
    /// single-input `B` the bound `δ̆ = √(1−γ) < 1/M(A)`.
    pub fn new(a: Matrix, b: Matrix, q: Matrix, r: Matrix, gamma: f64) -> Result<Self, RiccatiError> {
        let n = a.nrows();
        check_shape("A", &a, n, n)?;
        check_shape("B", &b, n, b.ncols())?;
        let m = b.ncols();
        check_shape("Q", &q, n, n)?;
        check_shape("R", &r, m, m)?;
        for (name, x) in [("A", &a), ("B", &b), ("Q", &q), ("R", &r)] {
            if !x.is_all_finite() {
                return Err(RiccatiError::NotFinite { name });
            }
        }
        for (name, x) in [("Q", &q), ("R", &r)] {
            let asym = fro((x - x.transpose()).as_ref());
            if asym > 1e-12 * fro(x.as_ref()).max(1.0) {
                return Err(RiccatiError::NotSymmetric { name });
            }
        }
        let r_min = symmetric_eigenvalues(r.as_ref()).first().copied().unwrap_or(0.0);
        if r_min < -1e-12 * max_abs(r.as_ref()).max(1.0) {
            return Err(RiccatiError::RNotPositiveSemidefinite {
                min_eigenvalue: r_min,
            });
        }
        if !(gamma > 0.0 && gamma <= 1.0) {
            return Err(RiccatiError::InvalidGamma { gamma });
        }
        if let Some(eigenvalue) = unstabilizable_mode(&a, &b) {
            return Err(RiccatiError::NotStabilizable {
                eigenvalue,
                modulus: eigenvalue.modulus(),
            });
        }
        if m == 1 && gamma < 1.0 {
            let delta = (1.0 - gamma).sqrt();
            let limit = 1.0 / mahler_measure(&a);
            if delta >= limit {
                return Err(RiccatiError::DeltaTooLarge { delta, limit });
            }
        }
        Ok(Self {
            a,
            b,
            q: symmetrize(q.as_ref()),
            r: symmetrize(r.as_ref()),
            gamma,
        })
    }

    /// The paper's MARE `ric`: `R = 0`, `γ = 1 − δ̆²`.
    pub fn paper(a: Matrix, b: Matrix, q: Matrix, delta: f64) -> Result<Self, RiccatiError> {
        let m = b.ncols();
        Self::new(a, b, q, Matrix::zeros(m, m), 1.0 - delta * delta)
    }

    /// `γ`.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The gain `K(P) = −(BᵀPB + R)⁻¹BᵀPA`; `None` when `BᵀPB + R` is singular.
    pub fn gain(&self, p: &Matrix) -> Option<Matrix> {
        let s = congruence(self.b.as_ref(), p.as_ref()) + &self.r;
        let bpa = self.b.transpose() * (p * &self.a);
        solve(s.as_ref(), bpa.as_ref()).map(|x| scale(x.as_ref(), -1.0))
    }

    /// The MARE map `g_γ(P) = AᵀPA + Q − γ AᵀPB (BᵀPB + R)⁻¹ BᵀPA`, written
    /// with the gain as `AᵀPA + Q + γ AᵀPB K(P)`.
    pub fn map(&self, p: &Matrix) -> Option<Matrix> {
        let k = self.gain(p)?;
        let apa = congruence(self.a.as_ref(), p.as_ref());
        let apb = self.a.transpose() * (p * &self.b);
        let g = apa + &self.q + scale((apb * k).as_ref(), self.gamma);
        Some(symmetrize(g.as_ref()))
    }

    /// `g_γ(P) − P`.
    pub fn residual_matrix(&self, p: &Matrix) -> Option<Matrix> {
        self.map(p).map(|g| g - p)
    }

    /// Relative residual `‖g_γ(P) − P‖_F / max(‖P‖_F, ‖Q‖_F)`.
    pub fn relative_residual(&self, p: &Matrix) -> f64 {
        match self.residual_matrix(p) {
            Some(r) => fro(r.as_ref()) / fro(p.as_ref()).max(fro(self.q.as_ref())).max(f64::MIN_POSITIVE),
            None => f64::INFINITY,
        }
    }

    /// Solves with [`MareMethod::Auto`].
    pub fn solve(&self) -> Result<MareSolution, RiccatiError> {
        self.solve_with(MareMethod::Auto)
    }

    /// Solves with the given method.
    ///
    /// The MARE is homogeneous in `(P, Q, R)`: `P(cQ, cR) = c·P(Q, R)` with
    /// the same `K`. The problem is solved with `Q` and `R` divided by
    /// `c = max(‖Q‖_F, ‖R‖_F)` and `P` scaled back, so a `Q` of `1e-300` or
    /// `1e100` neither underflows nor overflows in the iteration.
    pub fn solve_with(&self, method: MareMethod) -> Result<MareSolution, RiccatiError> {
        let c = fro(self.q.as_ref()).max(fro(self.r.as_ref()));
        if c.is_finite() && c > 0.0 && !(0.5..=2.0).contains(&c) {
            let unit = Self {
                q: scale(self.q.as_ref(), 1.0 / c),
                r: scale(self.r.as_ref(), 1.0 / c),
                ..self.clone()
            };
            let mut sol = unit.solve_unscaled(method)?;
            sol.p = scale(sol.p.as_ref(), c);
            sol.residual_max *= c;
            return Ok(sol);
        }
        self.solve_unscaled(method)
    }

    fn solve_unscaled(&self, method: MareMethod) -> Result<MareSolution, RiccatiError> {
        let mut iterations = 0;
        let start = match method {
            MareMethod::Auto => match sda::solve_dare(&self.a, &self.b, &self.q, &self.r) {
                Some((p, it)) => {
                    iterations += it;
                    p
                }
                None => self.q.clone(),
            },
            MareMethod::ValueIteration => self.q.clone(),
        };
        let p = if self.gamma < 1.0 || method == MareMethod::ValueIteration {
            self.value_iteration(start, &mut iterations)?
        } else {
            self.newton(start, &mut iterations)
        };
        self.finish(p, iterations)
    }

    fn finish(&self, p: Matrix, iterations: usize) -> Result<MareSolution, RiccatiError> {
        let residual = self.relative_residual(&p);
        let norm = fro(p.as_ref());
        let fail = |stall| RiccatiError::NoConvergence {
            iterations,
            residual,
            stall,
        };
        let k = match self.gain(&p) {
            Some(k) if residual.is_finite() => k,
            Some(_) => return Err(fail(Stall::Diverged { norm })),
            None => return Err(fail(Stall::Singular)),
        };
        // The stabilizing solution makes the mean-square closed loop
        // X ↦ (1−γ)AᵀXA + γA_KᵀXA_K stable (for γ = 1: ρ(A + BK) < 1).
        if residual > ACCEPT_RESIDUAL {
            return Err(fail(Stall::Stalled {
                norm,
                norm_a: fro(self.a.as_ref()),
            }));
        }
        if !self.is_stabilizing(&p) {
            return Err(fail(Stall::NotStabilizing));
        }
        let residual_max = self
            .residual_matrix(&p)
            .map_or(f64::INFINITY, |r| max_abs(r.as_ref()));
        Ok(MareSolution {
            p,
            k,
            residual,
            residual_max,
            iterations,
        })
    }

    /// Newton's method from `p`; returns the iterate with the smallest residual.
    fn newton(&self, mut p: Matrix, iterations: &mut usize) -> Matrix {
        let mut best = self.relative_residual(&p);
        let mut best_p = p.clone();
        for _ in 0..60 {
            let Some(step) = self.newton_step(&p) else { break };
            *iterations += 1;
            let next = symmetrize((&p + &step).as_ref());
            let res = self.relative_residual(&next);
            if !res.is_finite() {
                break;
            }
            let improved = res < best;
            if improved {
                best = res;
                best_p = next.clone();
            }
            p = next;
            if best < 1e-15 || (!improved && best < 1e-11) {
                break;
            }
        }
        best_p
    }

    /// One Newton step: `Δ` with `Δ − (1−γ)AᵀΔA − γA_KᵀΔA_K = g_γ(P) − P`.
    fn newton_step(&self, p: &Matrix) -> Option<Matrix> {
        let k = self.gain(p)?;
        let ak = &self.a + &self.b * &k;
        let w = self.residual_matrix(p)?;
        stein::solve_generalized(&self.a, &ak, self.gamma, &w)
    }

    /// Value iteration `P ← g_γ(P)` from `p`, with Newton tried along the way.
    fn value_iteration(&self, mut p: Matrix, iterations: &mut usize) -> Result<Matrix, RiccatiError> {
        const MAX_ITERATIONS: usize = 200_000;
        let scale0 = fro(p.as_ref()).max(fro(self.q.as_ref())).max(1.0);
        let mut next_newton = 8;
        for it in 0..MAX_ITERATIONS {
            let Some(next) = self.map(&p) else {
                return Err(RiccatiError::NoConvergence {
                    iterations: *iterations,
                    residual: f64::INFINITY,
                    stall: Stall::Singular,
                });
            };
            *iterations += 1;
            let change = fro((&next - &p).as_ref()) / fro(next.as_ref()).max(f64::MIN_POSITIVE);
            p = next;
            let size = fro(p.as_ref());
            if !size.is_finite() || size > 1e15 * scale0 {
                return Err(RiccatiError::NoConvergence {
                    iterations: *iterations,
                    residual: self.relative_residual(&p),
                    stall: Stall::Diverged { norm: size },
                });
            }
            if it + 1 == next_newton || change < 1e-9 {
                next_newton = (next_newton * 2).min(next_newton + 512);
                let mut it_newton = 0;
                let candidate = self.newton(p.clone(), &mut it_newton);
                let res = self.relative_residual(&candidate);
                if res < 1e-12 && self.is_stabilizing(&candidate) {
                    *iterations += it_newton;
                    return Ok(candidate);
                }
            }
            if change < 1e-15 {
                return Ok(self.newton(p, iterations));
            }
        }
        Err(RiccatiError::NoConvergence {
            iterations: *iterations,
            residual: self.relative_residual(&p),
            stall: Stall::Stalled {
                norm: fro(p.as_ref()),
                norm_a: fro(self.a.as_ref()),
            },
        })
    }

    /// Whether `K(P)` makes the mean-square closed loop
    /// `X ↦ (1−γ)AᵀXA + γA_KᵀXA_K` stable: the Stein equation with
    /// right-hand side `I` has a positive-definite solution.
    fn is_stabilizing(&self, p: &Matrix) -> bool {
        let Some(k) = self.gain(p) else { return false };
        let ak = &self.a + &self.b * &k;
        let n = self.a.nrows();
        stein::solve_generalized(&self.a, &ak, self.gamma, &identity(n))
            .is_some_and(|x| is_positive_definite(x.as_ref()))
    }
}

fn check_shape(name: &'static str, x: &Matrix, rows: usize, cols: usize) -> Result<(), RiccatiError> {
    if x.nrows() != rows || x.ncols() != cols || rows == 0 || cols == 0 {
        return Err(RiccatiError::Dimension {
            name,
            expected_rows: rows,
            expected_cols: cols,
            rows: x.nrows(),
            cols: x.ncols(),
        });
    }
    Ok(())
}
