//! Stein (discrete Lyapunov) equations.
//!
//! The Newton step of the MARE solves the *generalised* Stein equation
//!
//! ```text
//! X − (1 − γ) Aᵀ X A − γ A_Kᵀ X A_K = W,        A_K = A + B K,
//! ```
//!
//! whose operator `X ↦ (1−γ)AᵀXA + γA_KᵀXA_K` has two terms, so the
//! Bartels–Stewart method (one Schur form) does not apply. Two solvers:
//!
//! * [`solve_kronecker`]: the `n² × n²` linear system
//!   `(I − (1−γ) Aᵀ⊗Aᵀ − γ A_Kᵀ⊗A_Kᵀ) vec X = vec W`, by LU. Exact up to
//!   rounding, for `n ≤` [`KRONECKER_MAX_STATES`].
//! * [`solve_doubling`]: Smith's doubling for the one-term equation
//!   `X − FᵀXF = Y` (`F = √γ A_K`; `X = Σᵢ (Fᵀ)ⁱ Y Fⁱ`, summed `2ᵏ` terms at
//!   step `k`), inside a fixed-point iteration on the `(1−γ)AᵀXA` term. For
//!   larger `n`; it converges when the operator's spectral radius is below 1,
//!   which is what a stabilizing Newton iterate guarantees.
//!
//! Neither faer nor nalgebra solves Stein equations, hence this module.

use faer::Mat;

use crate::linalg::{Matrix, congruence, fro, identity, scale, solve, symmetrize};

/// Largest state dimension solved by the Kronecker system.
pub const KRONECKER_MAX_STATES: usize = 24;

/// Solves `X − Σ_t c_t F_tᵀ X F_t = W` through the `n² × n²` Kronecker system.
/// `None` if the system is singular.
pub fn solve_kronecker(terms: &[(f64, &Matrix)], w: &Matrix) -> Option<Matrix> {
    let n = w.nrows();
    let nn = n * n;
    let mut m = identity(nn);
    for &(c, f) in terms {
        // vec(FᵀXF) = (Fᵀ ⊗ Fᵀ) vec X, column-major vec: index (i + n j).
        for j in 0..n {
            for i in 0..n {
                let row = i + n * j;
                for l in 0..n {
                    for k in 0..n {
                        let col = k + n * l;
                        m[(row, col)] -= c * f[(k, i)] * f[(l, j)];
                    }
                }
            }
        }
    }
    let rhs = Mat::from_fn(nn, 1, |r, _| w[(r % n, r / n)]);
    let x = solve(m.as_ref(), rhs.as_ref())?;
    Some(symmetrize(Mat::from_fn(n, n, |i, j| x[(i + n * j, 0)]).as_ref()))
}

/// Solves `X − FᵀXF = Y` by Smith's doubling. `None` if it does not
/// converge (`ρ(F) ≥ 1`).
pub fn solve_stein_doubling(f: &Matrix, y: &Matrix) -> Option<Matrix> {
    let mut x = y.clone();
    let mut fk = f.clone();
    for _ in 0..64 {
        let term = congruence(fk.as_ref(), x.as_ref());
        let tn = fro(term.as_ref());
        x += &term;
        let xn = fro(x.as_ref());
        if !xn.is_finite() {
            return None;
        }
        if tn <= 1e-17 * xn.max(f64::MIN_POSITIVE) {
            return Some(symmetrize(x.as_ref()));
        }
        fk = &fk * &fk;
    }
    None
}

/// Solves `X − (1−γ)AᵀXA − γA_KᵀXA_K = W` by doubling on the `A_K` term and
/// a fixed-point iteration on the `A` term. `None` if it does not converge.
pub fn solve_doubling(a: &Matrix, ak: &Matrix, gamma: f64, w: &Matrix) -> Option<Matrix> {
    let f = scale(ak.as_ref(), gamma.sqrt());
    let mut x = solve_stein_doubling(&f, w)?;
    if gamma >= 1.0 {
        return Some(x);
    }
    let mut last = f64::INFINITY;
    for _ in 0..2000 {
        let rhs = w + scale(congruence(a.as_ref(), x.as_ref()).as_ref(), 1.0 - gamma);
        let next = solve_stein_doubling(&f, &rhs)?;
        let change = fro((&next - &x).as_ref());
        x = next;
        let xn = fro(x.as_ref());
        if change <= 1e-16 * xn {
            return Some(x);
        }
        if change > 0.999 * last && change <= 1e-13 * xn {
            // Stagnated at rounding level.
            return Some(x);
        }
        last = change;
    }
    None
}

/// Solves the generalised Stein equation of the MARE's Newton step with the
/// solver that fits the size.
pub fn solve_generalized(a: &Matrix, ak: &Matrix, gamma: f64, w: &Matrix) -> Option<Matrix> {
    if a.nrows() <= KRONECKER_MAX_STATES {
        if gamma >= 1.0 {
            solve_kronecker(&[(1.0, ak)], w)
        } else {
            solve_kronecker(&[(1.0 - gamma, a), (gamma, ak)], w)
        }
    } else {
        solve_doubling(a, ak, gamma, w)
    }
}
