//! Small dense helpers on top of [`faer`].
//!
//! All decompositions (LU, Cholesky, symmetric and non-symmetric eigenvalue
//! problems, SVD, sparse Cholesky) come from faer; this module only adds the
//! conversions and the few compositions the rest of the crate needs
//! (congruences `XᵀPX`, symmetrisation, positive-definiteness tests).
//!
//! faer was chosen over nalgebra because it offers, in one maintained crate,
//! both the dense decompositions used for the agent-level matrices and a
//! supernodal sparse Cholesky factorisation with fill-reducing ordering, which
//! the spectrum of large graphs (tens of thousands of agents) needs.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side, c64};

/// A dense real matrix.
pub type Matrix = Mat<f64>;

/// Builds a matrix from rows; the caller guarantees equal row lengths.
pub fn from_rows(rows: &[Vec<f64>]) -> Matrix {
    let nrows = rows.len();
    let ncols = rows.first().map_or(0, Vec::len);
    Mat::from_fn(nrows, ncols, |i, j| rows[i][j])
}

/// The rows of a matrix, for serialisation.
pub fn to_rows(m: MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// `s · m`.
pub fn scale(m: MatRef<'_, f64>, s: f64) -> Matrix {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| s * m[(i, j)])
}

/// `(m + mᵀ)/2`.
pub fn symmetrize(m: MatRef<'_, f64>) -> Matrix {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

/// The congruence `xᵀ p x`.
pub fn congruence(x: MatRef<'_, f64>, p: MatRef<'_, f64>) -> Matrix {
    x.transpose() * (p * x)
}

/// Frobenius norm.
pub fn fro(m: MatRef<'_, f64>) -> f64 {
    m.norm_l2()
}

/// Largest absolute entry.
pub fn max_abs(m: MatRef<'_, f64>) -> f64 {
    m.norm_max()
}

/// The eigenvalues of a square matrix (empty on an internal failure of the
/// QR algorithm, which faer reports for non-finite input only).
pub fn eigenvalues(m: MatRef<'_, f64>) -> Vec<c64> {
    m.eigenvalues().unwrap_or_default()
}

/// The spectral radius `max |λᵢ(m)|`.
pub fn spectral_radius(m: MatRef<'_, f64>) -> f64 {
    eigenvalues(m).iter().map(|l| l.norm()).fold(0.0, f64::max)
}

/// Eigenvalues of a symmetric matrix in non-decreasing order.
pub fn symmetric_eigenvalues(m: MatRef<'_, f64>) -> Vec<f64> {
    let s = symmetrize(m);
    s.self_adjoint_eigenvalues(Side::Lower).unwrap_or_default()
}

/// Whether a symmetric matrix is positive definite (Cholesky succeeds and
/// the smallest eigenvalue is positive relative to the norm).
pub fn is_positive_definite(m: MatRef<'_, f64>) -> bool {
    let s = symmetrize(m);
    if s.llt(Side::Lower).is_err() {
        return false;
    }
    let ev = symmetric_eigenvalues(s.as_ref());
    let scale = ev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    ev.first()
        .is_some_and(|&l| l > 1e-14 * scale.max(f64::MIN_POSITIVE))
}

/// Solves `m x = rhs` by LU with partial pivoting; `None` when `m` is
/// numerically singular (the solution is not finite).
pub fn solve(m: MatRef<'_, f64>, rhs: MatRef<'_, f64>) -> Option<Matrix> {
    let x = m.partial_piv_lu().solve(rhs);
    x.is_all_finite().then_some(x)
}

/// The reciprocal condition estimate `σ_min/σ_max` of a square matrix.
pub fn reciprocal_condition(m: MatRef<'_, f64>) -> f64 {
    match m.singular_values() {
        Ok(s) if !s.is_empty() && s[0] > 0.0 => s[s.len() - 1] / s[0],
        _ => 0.0,
    }
}

/// The identity of size `n`.
pub fn identity(n: usize) -> Matrix {
    Mat::identity(n, n)
}
