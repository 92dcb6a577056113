//! The Perron root of a nonnegative matrix with Collatz–Wielandt bounds.
//!
//! For `M ≥ 0` and `x > 0`: `min_i (Mx)_i/x_i ≤ ρ(M) ≤ max_i (Mx)_i/x_i`
//! (the lower bound holds over the support of any `x ≥ 0`, `x ≠ 0`). Power
//! iteration on the shifted `M + δI` (δ = 1 % of the largest row sum, which
//! makes the iteration aperiodic without moving the Perron vector) tightens
//! both bounds.

use crate::linalg::Matrix;

/// A Perron root bracket and its vector.
#[derive(Debug, Clone)]
pub struct Perron {
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// The (approximate) Perron vector, positive, max-normalised.
    pub vector: Vec<f64>,
    /// Iterations used.
    pub iterations: usize,
}

impl Perron {
    /// The midpoint estimate.
    pub fn value(&self) -> f64 {
        0.5 * (self.lower + self.upper)
    }
}

/// Perron root of `m` (square, nonnegative), from the start vector `x0`
/// (positive; `None`: all ones), to relative width `tol`.
pub fn perron(m: &Matrix, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    let d = m.nrows();
    if d == 0 {
        return Perron {
            lower: 0.0,
            upper: 0.0,
            vector: Vec::new(),
            iterations: 0,
        };
    }
    let row_max = (0..d)
        .map(|i| (0..d).map(|j| m[(i, j)]).sum::<f64>())
        .fold(0.0, f64::max);
    if row_max == 0.0 {
        return Perron {
            lower: 0.0,
            upper: 0.0,
            vector: vec![1.0; d],
            iterations: 0,
        };
    }
    let shift = 0.01 * row_max;
    let mut x: Vec<f64> = match x0 {
        Some(v) if v.len() == d && v.iter().all(|&a| a > 0.0 && a.is_finite()) => v.to_vec(),
        _ => vec![1.0; d],
    };
    let mut y = vec![0.0; d];
    let mut best = (0.0f64, f64::INFINITY);
    let mut it = 0;
    while it < max_iter {
        it += 1;
        // y = M x (column-major access).
        y.iter_mut().for_each(|v| *v = 0.0);
        for (j, &xj) in x.iter().enumerate() {
            let col = m.col(j);
            for (yi, mij) in y.iter_mut().zip(col.iter()) {
                *yi += mij * xj;
            }
        }
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for (yi, xi) in y.iter().zip(&x) {
            let r = yi / xi;
            lo = lo.min(r);
            hi = hi.max(r);
        }
        best = (best.0.max(lo), best.1.min(hi));
        if best.1 - best.0 <= tol * best.1 {
            break;
        }
        let mut norm = 0.0f64;
        for (xi, yi) in x.iter_mut().zip(&y) {
            *xi = yi + shift * *xi;
            norm = norm.max(*xi);
        }
        if !(norm > 0.0 && norm.is_finite()) {
            break;
        }
        // Keep every entry positive (underflow in nearly decoupled parts).
        x.iter_mut().for_each(|v| *v = (*v / norm).max(1e-300));
    }
    if best.1 - best.0 > tol * best.1 && d <= DENSE_FALLBACK {
        // Slow power iteration (a small spectral gap or a reducible M): the
        // Perron root is the spectral radius of M, from the dense
        // eigenvalues; keep the Collatz–Wielandt bounds as the outer bracket.
        let rho = crate::linalg::spectral_radius(m.as_ref());
        if rho.is_finite() && rho >= best.0 * (1.0 - 1e-12) && rho <= best.1 * (1.0 + 1e-12) {
            let w = 1e-13 * rho;
            best = ((rho - w).max(best.0), (rho + w).min(best.1).max(rho));
        }
    }
    Perron {
        lower: best.0,
        upper: best.1,
        vector: x,
        iterations: it,
    }
}

/// Up to this size a stalled power iteration falls back to dense eigenvalues.
const DENSE_FALLBACK: usize = 3000;
