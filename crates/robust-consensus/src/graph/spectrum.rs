//! Extreme Laplacian eigenvalues: `λ_min` (the smallest nonzero eigenvalue
//! of `L`, or the smallest of `L₁`) and `λ_max`.
//!
//! * Up to [`DENSE_MAX_AGENTS`] agents: faer's dense symmetric eigensolver.
//! * Larger undirected circulant graphs (every agent `i` linked to
//!   `i ± d mod N` for the same offsets `d ∈ D`: cycles, ring lattices,
//!   complete graphs): the closed form `λ_k = Σ_{d∈D} (1 − cos 2πkd/N)`,
//!   `k = 0, …, N − 1` (the Laplacian is a circulant matrix, diagonalised by
//!   the Fourier basis), in `O(N·|D|)`; [`Graph::circulant_offsets`].
//! * Larger graphs: Lanczos with full reorthogonalisation on *inverse*
//!   operators applied by faer's sparse Cholesky factorisation (supernodal,
//!   AMD ordering), which converges in a few dozen steps even where plain
//!   Lanczos on `L` would need thousands (the `300 × 300` grid has
//!   `λ₂ ≈ 1.1·10⁻⁴` against `λ_N ≈ 8`):
//!   - `λ₂` of a connected `L`: the largest eigenvalue of the pseudo-inverse
//!     `L⁺` on `1⊥`. For `b ⊥ 1`, `L⁺b = Π [K⁻¹ b̂; 0]` where `K` is `L` with
//!     its last row and column removed (positive definite for a connected
//!     graph), `b̂` is `b` without its last entry and `Π = I − 11ᵀ/N`.
//!   - `λ_min` of `L₁ ≻ 0`: the largest eigenvalue of `L₁⁻¹`.
//!   - `λ_max`: shift-invert, `λ_max = σ − 1/μ` with `μ` the largest
//!     eigenvalue of `(σI − M)⁻¹` and `σ > λ_max` just above a plain Lanczos
//!     estimate; a failed Cholesky factorisation (σI − M not positive
//!     definite) says that σ was too small, and σ is raised.
//!
//! Ritz values are accepted when the residual bound `β_k |s_k|` of the
//! largest Ritz pair is below `10⁻¹¹` of its value, which bounds the
//! relative error of the eigenvalue by the same amount. No crate offers
//! sparse symmetric eigenvalues with shift-invert in Rust, hence the
//! hand-written Lanczos; the factorisations are faer's.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::{Graph, SparseMatrix, Topology};
use crate::linalg::{Matrix, eigenvalues, symmetric_eigenvalues};

/// Largest graph for which the dense eigensolver is used.
pub const DENSE_MAX_AGENTS: usize = 1500;

/// Relative accuracy target of the Lanczos path.
pub const LANCZOS_TOLERANCE: f64 = 1e-11;

/// The extreme eigenvalues that enter the theorems.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spectrum {
    /// `λ_min`: smallest nonzero eigenvalue of `L` (undirected), smallest
    /// eigenvalue of `L₁` (leader-follower), smallest real part among the
    /// nonzero eigenvalues (directed).
    pub lambda_min: f64,
    /// `λ_max`: largest eigenvalue of `L` or `L₁`; largest modulus (directed).
    pub lambda_max: f64,
    /// `λ_min / λ_max`.
    pub eigenratio: f64,
    /// `"dense"`, `"circulant"` or `"lanczos"`.
    pub method: &'static str,
}

/// Why the spectrum could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SpectrumError {
    /// A graph needs two agents for a nonzero eigenvalue.
    #[error("a graph needs at least two agents for λ_min")]
    TooSmall,
    /// Directed graphs are handled by the dense path only.
    #[error("the spectrum of a directed graph is computed densely, up to {limit} agents (found {agents})")]
    DirectedTooLarge {
        /// Agents.
        agents: usize,
        /// Limit.
        limit: usize,
    },
    /// Lanczos did not reach the tolerance.
    #[error("Lanczos did not converge in {steps} steps (relative bound {bound:e})")]
    NoConvergence {
        /// Steps taken.
        steps: usize,
        /// Relative residual bound reached.
        bound: f64,
    },
    /// A factorisation that must succeed failed (the graph is not connected).
    #[error("the sparse Cholesky factorisation failed: {0}")]
    Factorization(String),
}

impl Graph {
    /// `λ_min`, `λ_max` and the eigenratio of [`Graph::theorem_matrix`].
    pub fn spectrum(&self) -> Result<Spectrum, SpectrumError> {
        let m = self.theorem_matrix();
        let n = m.n();
        match self.topology() {
            Topology::Directed => {
                if n > DENSE_MAX_AGENTS {
                    return Err(SpectrumError::DirectedTooLarge {
                        agents: n,
                        limit: DENSE_MAX_AGENTS,
                    });
                }
                if n < 2 {
                    return Err(SpectrumError::TooSmall);
                }
                let mut ev = eigenvalues(m.to_dense().as_ref());
                // Drop the zero eigenvalue (the one of smallest modulus).
                let zero = (0..ev.len())
                    .min_by(|&a, &b| ev[a].norm().total_cmp(&ev[b].norm()))
                    .unwrap_or(0);
                ev.remove(zero);
                let lmin = ev.iter().map(|l| l.re).fold(f64::INFINITY, f64::min);
                let lmax = ev.iter().map(|l| l.norm()).fold(0.0, f64::max);
                Ok(Spectrum::new(lmin, lmax, "dense"))
            }
            Topology::Undirected => {
                if n < 2 {
                    return Err(SpectrumError::TooSmall);
                }
                if n <= DENSE_MAX_AGENTS {
                    let ev = symmetric_eigenvalues(m.to_dense().as_ref());
                    return Ok(Spectrum::new(ev[1], ev[n - 1], "dense"));
                }
                if let Some(offsets) = self.circulant_offsets() {
                    return Ok(circulant_spectrum(n, &offsets));
                }
                let lmin = 1.0 / laplacian_pinv_largest(&m)?;
                let lmax = largest_by_shift_invert(&m)?;
                Ok(Spectrum::new(lmin, lmax, "lanczos"))
            }
            Topology::LeaderFollower => {
                if n <= DENSE_MAX_AGENTS {
                    let ev = symmetric_eigenvalues(m.to_dense().as_ref());
                    return Ok(Spectrum::new(ev[0], ev[n - 1], "dense"));
                }
                let chol = factor(&m, n, 1.0, 0.0)?;
                let mut op = |x: &[f64], y: &mut [f64]| solve_into(&chol, x, y);
                let mu = lanczos_largest(n, &mut op, false, 200)?;
                let lmax = largest_by_shift_invert(&m)?;
                Ok(Spectrum::new(1.0 / mu, lmax, "lanczos"))
            }
        }
    }
}

impl Graph {
    /// The offsets `D` (in `1..N`, both `d` and `N − d`) when the graph is
    /// undirected and circulant: the in-neighbours of every agent `i` are
    /// exactly `i + d mod N`, `d ∈ D`. `None` otherwise.
    pub fn circulant_offsets(&self) -> Option<Vec<usize>> {
        if self.topology() != Topology::Undirected {
            return None;
        }
        let n = self.agents();
        let links = self.links();
        let offsets = |i: usize, at: &mut usize| -> Vec<usize> {
            let mut d = Vec::new();
            while *at < links.len() && links[*at].to == i {
                d.push((links[*at].from + n - i) % n);
                *at += 1;
            }
            d.sort_unstable();
            d
        };
        let mut at = 0;
        let first = offsets(0, &mut at);
        for i in 1..n {
            if offsets(i, &mut at) != first {
                return None;
            }
        }
        (at == links.len()).then_some(first)
    }
}

/// `λ_min` (over `k ≠ 0`) and `λ_max` of the circulant Laplacian with
/// offsets `D` (module docs); method `"circulant"`.
pub fn circulant_spectrum(n: usize, offsets: &[usize]) -> Spectrum {
    let (mut lmin, mut lmax) = (f64::INFINITY, 0.0f64);
    for k in 1..n {
        let lk: f64 = offsets
            .iter()
            // The angle reduced mod 2π exactly, in integers.
            .map(|&d| 1.0 - (2.0 * std::f64::consts::PI * ((k * d) % n) as f64 / n as f64).cos())
            .sum();
        lmin = lmin.min(lk);
        lmax = lmax.max(lk);
    }
    Spectrum::new(lmin, lmax, "circulant")
}

impl Spectrum {
    fn new(lambda_min: f64, lambda_max: f64, method: &'static str) -> Self {
        Spectrum {
            lambda_min,
            lambda_max,
            eigenratio: lambda_min / lambda_max,
            method,
        }
    }
}

type Chol = faer::sparse::linalg::solvers::Llt<usize, f64>;

fn factor(m: &SparseMatrix, keep: usize, s: f64, c: f64) -> Result<Chol, SpectrumError> {
    m.to_faer_shifted(keep, s, c)
        .sp_cholesky(Side::Lower)
        .map_err(|e| SpectrumError::Factorization(format!("{e:?}")))
}

fn solve_into(chol: &Chol, x: &[f64], y: &mut [f64]) {
    let k = y.len().min(x.len());
    let mut rhs = Mat::from_fn(k, 1, |i, _| x[i]);
    chol.solve_in_place(rhs.as_mut());
    for (i, yi) in y.iter_mut().enumerate().take(k) {
        *yi = rhs[(i, 0)];
    }
}

/// Largest eigenvalue of `L⁺` on `1⊥` (= `1/λ₂`).
fn laplacian_pinv_largest(l: &SparseMatrix) -> Result<f64, SpectrumError> {
    let n = l.n();
    let chol = factor(l, n - 1, 1.0, 0.0)?;
    let mut op = |x: &[f64], y: &mut [f64]| {
        solve_into(&chol, &x[..n - 1], &mut y[..n - 1]);
        y[n - 1] = 0.0;
    };
    lanczos_largest(n, &mut op, true, 200)
}

/// `λ_max` by shift-invert.
fn largest_by_shift_invert(m: &SparseMatrix) -> Result<f64, SpectrumError> {
    let n = m.n();
    let mut plain = |x: &[f64], y: &mut [f64]| m.matvec(x, y);
    let (theta, _) = lanczos(n, &mut plain, false, 40.min(n), 0.0)?;
    let bound = m.gershgorin_bound();
    let mut gap = 1e-3 * theta.abs().max(1e-300);
    loop {
        let sigma = (theta + gap).min(bound * (1.0 + 1e-12) + 1e-300);
        if let Ok(chol) = factor(m, n, -1.0, sigma) {
            let mut op = |x: &[f64], y: &mut [f64]| solve_into(&chol, x, y);
            let mu = lanczos_largest(n, &mut op, false, 200)?;
            return Ok(sigma - 1.0 / mu);
        }
        if sigma >= bound {
            return Err(SpectrumError::Factorization(
                "σI − M not positive definite above the Gershgorin bound".into(),
            ));
        }
        gap *= 4.0;
    }
}

fn lanczos_largest(
    n: usize,
    op: &mut dyn FnMut(&[f64], &mut [f64]),
    deflate_ones: bool,
    max_steps: usize,
) -> Result<f64, SpectrumError> {
    let (theta, bound) = lanczos(n, op, deflate_ones, max_steps.min(n), LANCZOS_TOLERANCE)?;
    if bound > LANCZOS_TOLERANCE {
        return Err(SpectrumError::NoConvergence {
            steps: max_steps,
            bound,
        });
    }
    Ok(theta)
}

/// Lanczos with full reorthogonalisation for the largest eigenvalue of a
/// symmetric operator. Returns the largest Ritz value and its relative
/// residual bound `β_k |s_k| / θ`. With `deflate_ones` the iteration stays
/// in `1⊥`.
fn lanczos(
    n: usize,
    op: &mut dyn FnMut(&[f64], &mut [f64]),
    deflate_ones: bool,
    max_steps: usize,
    tol: f64,
) -> Result<(f64, f64), SpectrumError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut v: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
    let deflate = |w: &mut [f64]| {
        if deflate_ones {
            let mean = w.iter().sum::<f64>() / n as f64;
            w.iter_mut().for_each(|x| *x -= mean);
        }
    };
    deflate(&mut v);
    normalize(&mut v);
    let mut basis: Vec<Vec<f64>> = vec![v];
    let mut alpha: Vec<f64> = Vec::new();
    let mut beta: Vec<f64> = Vec::new();
    let mut w = vec![0.0; n];
    let mut best = (0.0, f64::INFINITY);
    for j in 0..max_steps.max(1) {
        op(&basis[j], &mut w);
        deflate(&mut w);
        let a = dot(&w, &basis[j]);
        alpha.push(a);
        // Full reorthogonalisation, twice (classical Gram–Schmidt).
        for _ in 0..2 {
            for q in &basis {
                let c = dot(&w, q);
                w.iter_mut().zip(q).for_each(|(x, y)| *x -= c * y);
            }
        }
        let b = dot(&w, &w).sqrt();
        let done = j + 1 == max_steps.max(1);
        if (j + 1) % 5 == 0 || done || b <= 1e-14 * a.abs() {
            let (theta, s_last) = tridiagonal_largest(&alpha, &beta);
            let rel = (b * s_last).abs() / theta.abs().max(f64::MIN_POSITIVE);
            if b <= 1e-14 * theta.abs() {
                // Invariant subspace: θ is an exact eigenvalue.
                return Ok((theta, 0.0));
            }
            best = (theta, rel);
            if rel <= tol {
                return Ok(best);
            }
        }
        if done {
            break;
        }
        beta.push(b);
        let next: Vec<f64> = w.iter().map(|x| x / b).collect();
        basis.push(next);
    }
    Ok(best)
}

/// Largest eigenvalue of the symmetric tridiagonal `T` and the last
/// component of its unit eigenvector.
fn tridiagonal_largest(alpha: &[f64], beta: &[f64]) -> (f64, f64) {
    let k = alpha.len();
    let t = Matrix::from_fn(k, k, |i, j| {
        if i == j {
            alpha[i]
        } else if i + 1 == j {
            beta[i]
        } else if j + 1 == i {
            beta[j]
        } else {
            0.0
        }
    });
    match t.self_adjoint_eigen(Side::Lower) {
        Ok(e) => {
            let s = e.S().column_vector();
            let u = e.U();
            (s[k - 1], u[(k - 1, k - 1)])
        }
        Err(_) => (f64::NAN, f64::INFINITY),
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn normalize(v: &mut [f64]) {
    let n = dot(v, v).sqrt();
    v.iter_mut().for_each(|x| *x /= n);
}
