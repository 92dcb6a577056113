//! Extreme Laplacian eigenvalues: `λ_min` (the smallest nonzero eigenvalue
//! of `L`, or the smallest of `L₁`) and `λ_max`.
//!
//! * Up to [`DENSE_MAX_AGENTS`] agents: faer's dense symmetric eigensolver.
//! * Larger undirected circulant graphs (every agent `i` linked to
//!   `i ± d mod N` for the same offsets `d ∈ D`: cycles, ring lattices,
//!   complete graphs): the closed form `λ_k = Σ_{d∈D} (1 − cos 2πkd/N)`,
//!   `k = 0, …, N − 1` (the Laplacian is a circulant matrix, diagonalised by
//!   the Fourier basis), in `O(N·|D|)`; [`Graph::circulant_offsets`].
//! * Larger graphs without locality (expanders such as random regular
//!   graphs, whose Cholesky factor fills in: a random 6-regular graph of
//!   10⁴ agents took 3.5–7 s and 194 MB that way): the plain three-term
//!   Lanczos recurrence on `L` itself, both ends from one run in `O(N)`
//!   memory. It is tried first where the numbering has no band (a mean
//!   `|i − j|` per link of `4√N` or more), and given up after
//!   [`PLAIN_TRIAL_STEPS`] where it is not converging; then the fill
//!   decides ([`FILL_LIMIT`]: factor nonzeros over `nnz(L)` under AMD, from
//!   the symbolic factorisation, which alone took 1.8 s on a 10⁵-agent
//!   expander). An expander is well conditioned (`λ₂ ≈ 1.5`, `λ_N ≈ 10.5`
//!   for degree 6), so a few hundred products suffice: 0.03 s and 13 MB
//!   for 10⁴ agents, 0.6 s and 58 MB for 10⁵ (whole `rcons analyze
//!   --no-exact`; the recurrence alone on 10⁴ agents 16 ms in the
//!   criterion bench `spectrum/random-regular-10000-plain`, half of it in
//!   the products: 25 ms with one chain of adds per dot product, 20 ms
//!   with eight, then the products by eight rows side by side with `x`
//!   gathered (the sliced rows of `laplacian.rs`, the same bits) instead
//!   of one row at a time). The zero
//!   eigenvalue is moved to the mean degree by `y = Lx + c·mean(x)·1`
//!   rather than projected out (the recurrence regrows a rounding-level
//!   component of an extreme eigenvalue). On the bench's 10⁴-agent graph
//!   this path gives `λ₂ = 1.5322270971881715`, which scipy's `eigsh`
//!   (shift-invert, residual 2.5e-13) confirms; the factorised path below
//!   had given 1.5322270859 there (7e-9 off).
//! * Other larger graphs: Lanczos with full reorthogonalisation on *inverse*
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
    /// `"dense"`, `"circulant"`, `"lanczos"` (factorised inverses) or
    /// `"lanczos-plain"` (the recurrence on `L`).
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
                if let Some(sp) = plain_when_fill_in(&m, n - 1, true) {
                    return Ok(sp);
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
                if let Some(sp) = plain_when_fill_in(&m, n, false) {
                    return Ok(sp);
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

/// Fill-in (nonzeros of the Cholesky factor over those of the matrix,
/// AMD ordering) above which the factorisations are not used.
pub const FILL_LIMIT: f64 = 20.0;

/// Most steps of the plain Lanczos recurrence.
pub const PLAIN_MAX_STEPS: usize = 20_000;

/// The nonzeros of the Cholesky factor of the leading `keep × keep` block
/// of `m` (symbolic factorisation only), over the nonzeros of `m`.
fn fill_ratio(m: &SparseMatrix, keep: usize) -> Option<f64> {
    use faer::sparse::linalg::cholesky::{SymmetricOrdering, factorize_symbolic_cholesky};
    let a = m.to_faer_shifted(keep, 1.0, 1.0);
    let sym = factorize_symbolic_cholesky(
        a.symbolic(),
        Side::Lower,
        SymmetricOrdering::Amd,
        Default::default(),
    )
    .ok()?;
    Some(sym.len_val() as f64 / m.nnz().max(1) as f64)
}

/// Steps after which the plain Lanczos recurrence tried first on a graph
/// without a band ([`Graph::spectrum`]) is given up where a residual bound
/// is still above [`PLAIN_TRIAL_BOUND`].
pub const PLAIN_TRIAL_STEPS: usize = 50;

/// See [`PLAIN_TRIAL_STEPS`]. After 50 steps the larger bounds of random
/// 6-regular graphs were 1.3e-2 (10⁴ agents) and 1.9e-2 (10⁵), that of the
/// random geometric graph of bench-geometric (numbered at random) 3.6
/// (2e-4, 5.5e-3 and 3.2 after 100). A graph given up wrongly only takes
/// the longer way (the fill, then the recurrence from the start).
pub const PLAIN_TRIAL_BOUND: f64 = 0.1;

/// On graphs without locality (expanders: random regular graphs) a
/// Cholesky factor fills in (a random 6-regular graph of 10⁴ agents:
/// about 40 MB, 7 s): there `L` is well conditioned, and the plain Lanczos
/// recurrence on `L` itself ([`lanczos_extremes`]) finds both ends in a
/// few hundred products. It is tried first, and given up after
/// [`PLAIN_TRIAL_STEPS`] where it is not converging fast (an
/// ill-conditioned `L`: grids, geometric graphs); only then is the fill of
/// the factor measured (a symbolic factorisation: 30 ms on that graph, 1.8 s
/// on a 10⁵-agent one, where the whole recurrence takes 0.02 s and 0.5 s), and
/// the recurrence run to the end where it is high. `None` where the fill is
/// low (the factorised path converges in far fewer steps) or the
/// recurrence does not converge.
fn plain_when_fill_in(m: &SparseMatrix, keep: usize, consensus: bool) -> Option<Spectrum> {
    let n = m.n();
    // Banded numbering (grids, paths, lattices numbered along a line): the
    // factor is cheap, and the trial would only cost time.
    let spread: f64 = (0..n)
        .map(|i| m.row(i).map(|(j, _)| i.abs_diff(j) as f64).sum::<f64>())
        .sum::<f64>()
        / m.nnz().max(1) as f64;
    if spread <= 4.0 * (n as f64).sqrt() {
        return None;
    }
    // The zero eigenvalue of `L` (eigenvector 1) is moved to the mean degree
    // `c = tr L / N`, inside `[λ₂, λ_N]` up to a factor (N − 1)/N (the
    // trace is the sum of the eigenvalues), so that it is extreme for neither
    // end: `y = Lx + c·mean(x)·1`. (Projecting 1 out at every step instead
    // fails: the recurrence regrows the rounding-level component of the
    // extreme eigenvalue 0 until a Ritz value 0 appears.)
    let c = if consensus {
        (0..n).map(|i| m.get(i, i)).sum::<f64>() / n as f64
    } else {
        0.0
    };
    let sliced = m.sliced();
    let mut op = |x: &[f64], y: &mut [f64]| {
        sliced.matvec(x, y);
        if consensus {
            let shift = c * sum(x) / n as f64;
            y.iter_mut().for_each(|v| *v += shift);
        }
    };
    let max_steps = PLAIN_MAX_STEPS.min(10 * n);
    let trial = Some((PLAIN_TRIAL_STEPS, PLAIN_TRIAL_BOUND));
    let (mut ends, gave_up) = lanczos_extremes(n, &mut op, max_steps, LANCZOS_TOLERANCE, trial);
    if gave_up {
        if fill_ratio(m, keep)? <= FILL_LIMIT {
            return None;
        }
        ends = lanczos_extremes(n, &mut op, max_steps, LANCZOS_TOLERANCE, None).0;
    }
    let [(lo, lo_bound), (hi, hi_bound)] = ends;
    let clear_of_c = !consensus || ((lo - c).abs() > 1e-6 * c && (hi - c).abs() > 1e-6 * c);
    (lo_bound <= LANCZOS_TOLERANCE && hi_bound <= LANCZOS_TOLERANCE && lo > 0.0 && clear_of_c)
        .then(|| Spectrum::new(lo, hi, "lanczos-plain"))
}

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

/// Extreme eigenvalues of a symmetric operator by the plain three-term
/// Lanczos recurrence (no reorthogonalisation, `O(n)` memory, one product
/// per step). Loss of orthogonality only duplicates converged
/// Ritz values (Paige), so the extreme ones stay valid, and their residual
/// bounds `β_k |s_k|` still bound their errors. Returns
/// `[(θ_min, bound), (θ_max, bound)]` (bounds relative to `|θ|`) once both
/// are below `tol` or after `max_steps`, or with `give_up = Some((k, r))`
/// after `k` steps (a multiple of 10) where a bound is still above `r`;
/// the flag says whether it gave up.
fn lanczos_extremes(
    n: usize,
    op: &mut dyn FnMut(&[f64], &mut [f64]),
    max_steps: usize,
    tol: f64,
    give_up: Option<(usize, f64)>,
) -> ([(f64, f64); 2], bool) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut v: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
    normalize(&mut v);
    let mut v_prev = vec![0.0; n];
    let mut w = vec![0.0; n];
    let (mut alpha, mut beta) = (Vec::new(), Vec::new());
    let mut best = [(f64::NAN, f64::INFINITY); 2];
    let mut b_prev = 0.0;
    for j in 0..max_steps.max(1) {
        op(&v, &mut w);
        let a = dot(&w, &v);
        w.iter_mut()
            .zip(&v)
            .zip(&v_prev)
            .for_each(|((x, &y), &z)| *x -= a * y + b_prev * z);
        // One local reorthogonalisation against v keeps α accurate.
        let c = dot(&w, &v);
        w.iter_mut().zip(&v).for_each(|(x, &y)| *x -= c * y);
        alpha.push(a + c);
        let b = dot(&w, &w).sqrt();
        let last = j + 1 == max_steps.max(1);
        if (j + 1) % 10 == 0 || last || b == 0.0 {
            let scale = alpha.iter().map(|x: &f64| x.abs()).fold(0.0, f64::max)
                + 2.0 * beta.iter().map(|x: &f64| x.abs()).fold(0.0, f64::max);
            let thetas = tridiagonal_extremes(&alpha, &beta);
            for (slot, theta) in thetas.into_iter().enumerate() {
                let s = tridiagonal_last_component(&alpha, &beta, theta, scale);
                let rel = (b * s).abs() / theta.abs().max(f64::MIN_POSITIVE);
                best[slot] = (theta, rel);
            }
            if b <= 1e-14 * scale || best.iter().all(|&(_, r)| r <= tol) {
                if b <= 1e-14 * scale {
                    best.iter_mut().for_each(|x| x.1 = x.1.min(tol));
                }
                return (best, false);
            }
            if give_up.is_some_and(|(k, r)| j + 1 == k && best.iter().any(|&(_, b)| b > r)) {
                return (best, true);
            }
        }
        if last {
            break;
        }
        beta.push(b);
        b_prev = b;
        std::mem::swap(&mut v_prev, &mut v);
        let inv = 1.0 / b;
        v.iter_mut().zip(&w).for_each(|(x, &y)| *x = y * inv);
    }
    (best, false)
}

/// The smallest and the largest eigenvalue of the symmetric tridiagonal
/// matrix with diagonal `alpha` and off-diagonal `beta`, by Sturm-sequence
/// bisection to full precision (`O(k)` per step). The two bisections run
/// in one loop, so that their recurrences (a chain of divisions each)
/// overlap.
fn tridiagonal_extremes(alpha: &[f64], beta: &[f64]) -> [f64; 2] {
    let k = alpha.len();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..k {
        let r = beta.get(i).map_or(0.0, |b| b.abs()) + if i > 0 { beta[i - 1].abs() } else { 0.0 };
        lo = lo.min(alpha[i] - r);
        hi = hi.max(alpha[i] + r);
    }
    // b2[i] = β²ᵢ₋₁ (b2[0] is not read).
    let b2: Vec<f64> = std::iter::once(0.0)
        .chain(beta.iter().map(|b| b * b))
        .take(k)
        .collect();
    // The eigenvalues below x and below y.
    let below = |x: f64, y: f64| -> (usize, usize) {
        let (mut cx, mut cy) = (0, 0);
        let (mut dx, mut dy) = (alpha[0] - x, alpha[0] - y);
        for i in 0..k {
            if i > 0 {
                dx = alpha[i] - x - b2[i] / dx;
                dy = alpha[i] - y - b2[i] / dy;
            }
            if dx == 0.0 {
                dx = -f64::MIN_POSITIVE;
            }
            if dy == 0.0 {
                dy = -f64::MIN_POSITIVE;
            }
            cx += usize::from(dx < 0.0);
            cy += usize::from(dy < 0.0);
        }
        (cx, cy)
    };
    // [lo, hi] brackets of the smallest (count 0 below) and the largest
    // (count k − 1 below) eigenvalue.
    let mut small = (lo, hi);
    let mut large = (lo, hi);
    for _ in 0..200 {
        let ms = 0.5 * (small.0 + small.1);
        let ml = 0.5 * (large.0 + large.1);
        let small_open = ms > small.0 && ms < small.1;
        let large_open = ml > large.0 && ml < large.1;
        if !small_open && !large_open {
            break;
        }
        let (cs, cl) = below(ms, ml);
        if small_open {
            if cs > 0 {
                small.1 = ms;
            } else {
                small.0 = ms;
            }
        }
        if large_open {
            if cl > k - 1 {
                large.1 = ml;
            } else {
                large.0 = ml;
            }
        }
    }
    [0.5 * (small.0 + small.1), 0.5 * (large.0 + large.1)]
}

/// The last component of the unit eigenvector of the tridiagonal matrix
/// for the eigenvalue `theta`, by three steps of inverse iteration.
fn tridiagonal_last_component(alpha: &[f64], beta: &[f64], theta: f64, scale: f64) -> f64 {
    let k = alpha.len();
    if k == 1 {
        return 1.0;
    }
    let shift = theta + 1e-14 * scale.max(f64::MIN_POSITIVE);
    let mut x = vec![1.0; k];
    for _ in 0..3 {
        // Solve (T − shift I) y = x by Gaussian elimination with partial
        // pivoting for tridiagonals (LAPACK's dgtsv, with the fill of the
        // second superdiagonal in `du2` rather than in `dl`).
        let dl = beta;
        let mut d: Vec<f64> = alpha.iter().map(|a| a - shift).collect();
        let mut du: Vec<f64> = beta.to_vec();
        let mut du2 = vec![0.0; k];
        let mut b = x.clone();
        for i in 0..k - 1 {
            if d[i].abs() >= dl[i].abs() {
                if d[i] == 0.0 {
                    d[i] = f64::MIN_POSITIVE;
                }
                let f = dl[i] / d[i];
                d[i + 1] -= f * du[i];
                b[i + 1] -= f * b[i];
            } else {
                let f = d[i] / dl[i];
                d[i] = dl[i];
                let t = d[i + 1];
                d[i + 1] = du[i] - f * t;
                if i + 1 < k - 1 {
                    du2[i] = du[i + 1];
                    du[i + 1] *= -f;
                }
                du[i] = t;
                b.swap(i, i + 1);
                b[i + 1] -= f * b[i];
            }
        }
        if d[k - 1] == 0.0 {
            d[k - 1] = f64::MIN_POSITIVE;
        }
        b[k - 1] /= d[k - 1];
        b[k - 2] = (b[k - 2] - du[k - 2] * b[k - 1]) / d[k - 2];
        for i in (0..k.saturating_sub(2)).rev() {
            b[i] = (b[i] - du[i] * b[i + 1] - du2[i] * b[i + 2]) / d[i];
        }
        let norm = dot(&b, &b).sqrt();
        if !norm.is_finite() || norm == 0.0 {
            break;
        }
        x = b.iter().map(|v| v / norm).collect();
    }
    x[k - 1]
}

/// `Σ aᵢbᵢ` in eight partial sums (element `i` into sum `i mod 8`, the
/// tail after them), added pairwise: eight independent chains of adds
/// instead of one, which the processor overlaps (a single chain waited
/// four cycles per element: a third of the plain recurrence's time on
/// the random 6-regular graph of bench-regular), and no less accurate.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0; 8];
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// `Σ aᵢ` in eight partial sums, as [`dot`].
fn sum(a: &[f64]) -> f64 {
    let c = a.chunks_exact(8);
    let tail: f64 = c.remainder().iter().sum();
    let mut acc = [0.0; 8];
    for x in c {
        for l in 0..8 {
            acc[l] += x[l];
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

fn normalize(v: &mut [f64]) {
    let n = dot(v, v).sqrt();
    v.iter_mut().for_each(|x| *x /= n);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_sums_match_the_plain_sums_at_every_tail_length() {
        for len in 0..27 {
            let a: Vec<f64> = (0..len).map(|i| (i as f64 * 0.37).sin()).collect();
            let b: Vec<f64> = (0..len).map(|i| 1.0 + i as f64 / 3.0).collect();
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!(
                (dot(&a, &b) - plain).abs() <= 1e-13 * (1.0 + plain.abs()),
                "len {len}"
            );
            let plain: f64 = a.iter().sum();
            assert!(
                (sum(&a) - plain).abs() <= 1e-13 * (1.0 + plain.abs()),
                "len {len}"
            );
        }
    }

    /// The path's tridiagonal `tridiag(−1, 2, −1)` of order `k` has the
    /// eigenvalues `2 − 2 cos(jπ/(k + 1))`, `j = 1..k`.
    #[test]
    fn tridiagonal_extremes_of_the_second_difference() {
        for k in [1usize, 2, 3, 10, 97] {
            let alpha = vec![2.0; k];
            let beta = vec![-1.0; k.saturating_sub(1)];
            let [lo, hi] = tridiagonal_extremes(&alpha, &beta);
            let h = std::f64::consts::PI / (k + 1) as f64;
            assert!((lo - (2.0 - 2.0 * h.cos())).abs() <= 1e-14, "k {k}: {lo}");
            assert!(
                (hi - (2.0 - 2.0 * (k as f64 * h).cos())).abs() <= 1e-14,
                "k {k}: {hi}"
            );
        }
    }
}
