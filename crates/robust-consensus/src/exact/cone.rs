//! The Perron root of a linear map on blocks of symmetric `m × m` matrices
//! that preserves the cone of positive semidefinite blocks, with verified
//! Collatz–Wielandt bounds: the multi-input counterpart of
//! [`perron`](mod@super::perron).
//!
//! For `m > 1` the noise coordinates of a group are a symmetric `m × m`
//! matrix `W_g` (stored as its upper triangle, [`super::operator::pairs`]),
//! and `M(θ)` maps `(W_g)` to `(Σ_g M_hg(W_g))_h` where every `M_hg` is a
//! sum of congruences `W ↦ a W aᵀ`: it maps the product `K` of PSD cones
//! into itself. For such a map (Krein–Rutman) the spectral radius is an
//! eigenvalue with an eigenvector in `K`, and
//!
//! * **upper**: if `X ≻ 0` (every block) and `M(X) ⪯ βX`, then `ρ(M) ≤ β`;
//! * **lower**: if `W ⪰ 0`, `W ≠ 0` and `M(W) ⪰ βW`, then `ρ(M) ≥ β`.
//!
//! Both are evaluated with the rounding of `M(X)` bounded
//! (`|fl(Mx) − Mx| ≤ γ_d |M||x|`, turned into a multiple of the identity per
//! block by its Frobenius norm) and the final inequality `βX − Y − εI ≻ 0`
//! (resp. `Y − εI − βW ≻ 0`) proved by a Cholesky factorisation shifted by
//! its own error bound (Higham, Thm. 10.3: success of Cholesky on
//! `S − cI` with `c ≥ γ_{m+1}(1 + 2γ_{m+1}) tr S` plus the error of forming
//! `S` proves `S ≻ 0`). So a bracket is a fact about the matrix given,
//! taken as a cone-preserving map (which `M(θ)` is by construction, within
//! the accuracy [`super::MODEL_ACCURACY`] assumed of its entries).
//!
//! The vectors come from power iteration on `M + δI` (δ = 1 % of the
//! largest absolute row sum) from the identity blocks, and where it stalls
//! from inverse iteration `(σI − M)⁻¹` (σ above the upper bound), which also
//! maps the cone into itself; iterates are kept in the cone by clamping
//! the eigenvalues of each block that is not positive definite (a block
//! with a Cholesky factor is kept as it is). A reducible map is cut into the irreducible
//! diagonal blocks of the Frobenius normal form of its group pattern
//! ([`super::frobenius`]), as for `m = 1`.
//!
//! The `m × m` factorisations are written out here: they are a few dozen
//! operations each, called once per group and iteration, where a general
//! solver's set-up would dominate.

use faer::linalg::solvers::Solve;

use super::frobenius;
use super::operator::pairs;
use super::perron::Perron;
use crate::linalg::Matrix;

/// The unit roundoff.
const U: f64 = 0.5 * f64::EPSILON;

fn gamma(k: usize) -> f64 {
    let g = k as f64 * U;
    g / (1.0 - g)
}

/// Block layout: `m`, the pairs of the upper triangle, `q`.
#[doc(hidden)] // pub for tests/building_blocks.rs
pub struct Layout {
    pub m: usize,
    pub pairs: Vec<(usize, usize)>,
}

impl Layout {
    pub fn new(m: usize) -> Layout {
        Layout { m, pairs: pairs(m) }
    }
    pub fn q(&self) -> usize {
        self.pairs.len()
    }
    /// Block `h` of coordinates `x` as a full row-major `m × m` matrix.
    fn full(&self, x: &[f64], h: usize) -> Vec<f64> {
        let (m, q) = (self.m, self.q());
        let mut a = vec![0.0; m * m];
        for (i, &(p, pp)) in self.pairs.iter().enumerate() {
            a[p * m + pp] = x[h * q + i];
            a[pp * m + p] = x[h * q + i];
        }
        a
    }
    /// The identity in every block.
    fn identity(&self, blocks: usize) -> Vec<f64> {
        let q = self.q();
        let mut x = vec![0.0; blocks * q];
        for h in 0..blocks {
            for (i, &(p, pp)) in self.pairs.iter().enumerate() {
                if p == pp {
                    x[h * q + i] = 1.0;
                }
            }
        }
        x
    }
}

/// Eigenvalues (and, when `vecs` is given, orthonormal eigenvectors by
/// columns, row-major) of a symmetric `m × m` matrix by cyclic Jacobi
/// rotations, in place: `a` ends diagonal. Sweeps until the off-diagonal
/// part is below 1e-15 of the norm (quadratic convergence: a handful of
/// sweeps for `m ≤ 8`).
fn jacobi(a: &mut [f64], m: usize, mut vecs: Option<&mut [f64]>) -> Vec<f64> {
    if let Some(v) = vecs.as_deref_mut() {
        v.iter_mut().for_each(|x| *x = 0.0);
        for i in 0..m {
            v[i * m + i] = 1.0;
        }
    }
    let norm: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
    for _ in 0..60 {
        let off: f64 = (0..m)
            .flat_map(|i| (0..m).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * m + j] * a[i * m + j])
            .sum::<f64>()
            .sqrt();
        if off.is_nan() || off <= 1e-15 * norm {
            break;
        }
        for p in 0..m {
            for q in p + 1..m {
                let apq = a[p * m + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * m + q] - a[p * m + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let sn = t * c;
                for k in 0..m {
                    let (akp, akq) = (a[k * m + p], a[k * m + q]);
                    a[k * m + p] = c * akp - sn * akq;
                    a[k * m + q] = sn * akp + c * akq;
                }
                for k in 0..m {
                    let (apk, aqk) = (a[p * m + k], a[q * m + k]);
                    a[p * m + k] = c * apk - sn * aqk;
                    a[q * m + k] = sn * apk + c * aqk;
                }
                if let Some(v) = vecs.as_deref_mut() {
                    for k in 0..m {
                        let (vkp, vkq) = (v[k * m + p], v[k * m + q]);
                        v[k * m + p] = c * vkp - sn * vkq;
                        v[k * m + q] = sn * vkp + c * vkq;
                    }
                }
            }
        }
    }
    (0..m).map(|i| a[i * m + i]).collect()
}

/// Cholesky `a = LLᵀ` (row-major, lower), None unless every pivot is positive.
fn cholesky(a: &[f64], m: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; m * m];
    for j in 0..m {
        let mut d = a[j * m + j];
        for k in 0..j {
            d -= l[j * m + k] * l[j * m + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let dj = d.sqrt();
        l[j * m + j] = dj;
        for i in j + 1..m {
            let mut v = a[i * m + j];
            for k in 0..j {
                v -= l[i * m + k] * l[j * m + k];
            }
            l[i * m + j] = v / dj;
        }
    }
    Some(l)
}

/// The extreme eigenvalues of the pencil `(y, x)`, `x ≻ 0`: those of
/// `L⁻¹ y L⁻ᵀ` (None: `x` not positive definite in floating point).
fn pencil(y: &[f64], x: &[f64], m: usize) -> Option<(f64, f64)> {
    let l = cholesky(x, m)?;
    // C = L⁻¹ y L⁻ᵀ = L⁻¹ (L⁻¹ y)ᵀ (y symmetric): two forward solves.
    let z = forward_solve(&l, y, m);
    let zt: Vec<f64> = (0..m * m).map(|ij| z[(ij % m) * m + ij / m]).collect();
    let cm = forward_solve(&l, &zt, m);
    let mut sym: Vec<f64> = (0..m * m)
        .map(|ij| 0.5 * (cm[ij] + cm[(ij % m) * m + ij / m]))
        .collect();
    let ev = jacobi(&mut sym, m, None);
    if ev.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let lo = ev.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = ev.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((lo, hi))
}

/// `L⁻¹ y` for lower triangular `L` (row-major `m × m`), column by column.
fn forward_solve(l: &[f64], y: &[f64], m: usize) -> Vec<f64> {
    let mut z = y.to_vec();
    for c in 0..m {
        for i in 0..m {
            let mut v = z[i * m + c];
            for k in 0..i {
                v -= l[i * m + k] * z[k * m + c];
            }
            z[i * m + c] = v / l[i * m + i];
        }
    }
    z
}

/// Whether symmetric `s` (formed with an error of Frobenius norm at most
/// `err`) is proved positive definite.
fn proved_definite(s: &[f64], m: usize, err: f64) -> bool {
    let tr: f64 = (0..m).map(|i| s[i * m + i].abs()).sum();
    let g = gamma(m + 1);
    let c = g * (1.0 + 2.0 * g) * tr * (1.0 + 4.0 * U) + err * (1.0 + 4.0 * U) + f64::MIN_POSITIVE;
    let mut shifted = s.to_vec();
    for i in 0..m {
        shifted[i * m + i] -= c;
    }
    cholesky(&shifted, m).is_some()
}

/// Rows of `y` per task of [`apply`].
const APPLY_ROWS: usize = 256;

/// `y = M x`, by blocks of rows in parallel (every `y_i` summed over `j`
/// in order, so the bits do not depend on the threads).
fn apply(mat: &Matrix, x: &[f64]) -> Vec<f64> {
    use rayon::prelude::*;
    let d = mat.nrows();
    let mut y = vec![0.0; d];
    y.par_chunks_mut(APPLY_ROWS).enumerate().for_each(|(b, yb)| {
        let r0 = b * APPLY_ROWS;
        for (j, &xj) in x.iter().enumerate() {
            if xj == 0.0 {
                continue;
            }
            let col = mat.col(j).try_as_col_major().expect("contiguous").as_slice();
            let len = yb.len();
            for (yi, mij) in yb.iter_mut().zip(&col[r0..r0 + len]) {
                *yi += mij * xj;
            }
        }
    });
    y
}

/// `M x` and the bound `γ_d |M||x|` of its rounding (one pass over `M`).
fn apply_bounded(mat: &Matrix, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    use rayon::prelude::*;
    let d = mat.nrows();
    let g = gamma(d + 2);
    let mut y = vec![0.0; d];
    let mut e = vec![0.0; d];
    y.par_chunks_mut(APPLY_ROWS)
        .zip(e.par_chunks_mut(APPLY_ROWS))
        .enumerate()
        .for_each(|(b, (yb, eb))| {
            let r0 = b * APPLY_ROWS;
            for (j, &xj) in x.iter().enumerate() {
                if xj == 0.0 {
                    continue;
                }
                let col = mat.col(j).try_as_col_major().expect("contiguous").as_slice();
                let len = yb.len();
                for ((yi, ei), mij) in yb.iter_mut().zip(eb.iter_mut()).zip(&col[r0..r0 + len]) {
                    let t = mij * xj;
                    *yi += t;
                    *ei += t.abs();
                }
            }
        });
    e.iter_mut().for_each(|v| *v *= g * (1.0 + 4.0 * U));
    (y, e)
}

/// The rounding bound of block `h` as a diagonal: `Y_true ⪰ Ŷ − diag(r)`
/// and `⪯ Ŷ + diag(r)` with `r_i = Σ_j E_ij` (a symmetric matrix bounded
/// entrywise by `E` lies between `±diag(r)`, Gershgorin). Exact zeros of
/// `E` (structurally decoupled inputs) stay zero.
fn error_diagonal(lay: &Layout, e: &[f64], h: usize) -> Vec<f64> {
    let m = lay.m;
    let full = lay.full(e, h);
    (0..m)
        .map(|i| (0..m).map(|j| full[i * m + j]).sum::<f64>() * (1.0 + 4.0 * U))
        .collect()
}

/// The Frobenius norm of the rounding of forming `s = a·x − y` entrywise.
fn forming_error(a: f64, x: &[f64], y: &[f64]) -> f64 {
    3.0 * U
        * x.iter()
            .zip(y)
            .map(|(xi, yi)| (a * xi).abs() + yi.abs())
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
}

/// The verified upper bound of an `x` with every block positive definite
/// (`+∞` otherwise or when the check fails).
fn upper_bound(mat: &Matrix, lay: &Layout, x: &[f64]) -> f64 {
    let m = lay.m;
    let blocks = x.len() / lay.q();
    let (y, e) = apply_bounded(mat, x);
    let mut top = 0.0f64;
    for h in 0..blocks {
        let (xh, mut yh) = (lay.full(x, h), lay.full(&y, h));
        for (i, r) in error_diagonal(lay, &e, h).into_iter().enumerate() {
            yh[i * m + i] += r;
        }
        let Some((_, hi)) = pencil(&yh, &xh, m) else {
            return f64::INFINITY;
        };
        let mut beta = hi.max(0.0) * (1.0 + 1e-13) + f64::MIN_POSITIVE;
        let mut ok = false;
        for attempt in 0..6 {
            let s: Vec<f64> = (0..m * m).map(|i| beta * xh[i] - yh[i]).collect();
            if proved_definite(&s, m, forming_error(beta, &xh, &yh)) {
                ok = true;
                break;
            }
            // An ill-conditioned block needs more room: 1e-11, 1e-9, …
            beta = beta * (1.0 + 1e-11 * 100f64.powi(attempt)) + f64::MIN_POSITIVE;
        }
        if !ok {
            return f64::INFINITY;
        }
        top = top.max(beta);
    }
    top
}

/// The principal submatrix of `a` (`m × m`) on `idx`.
fn principal(a: &[f64], m: usize, idx: &[usize]) -> Vec<f64> {
    idx.iter()
        .flat_map(|&i| idx.iter().map(move |&j| a[i * m + j]))
        .collect()
}

/// The verified lower bound of a `w ⪰ 0`, `w ≠ 0` (0 when not shown).
///
/// A block of `w` may have exactly zero rows and columns (a face of the
/// cone: inputs that the dominant mode does not excite, as with decoupled
/// axes); its other rows must form a positive definite matrix. The check
/// `Ŷ − diag(r) − βW ⪰ 0` is then proved on the rows of that matrix that
/// are not exactly zero (the others add nothing).
fn lower_bound(mat: &Matrix, lay: &Layout, w: &[f64]) -> f64 {
    let m = lay.m;
    let q = lay.q();
    let blocks = w.len() / q;
    if w.iter().any(|v| !v.is_finite()) || w.iter().all(|&v| v == 0.0) {
        return 0.0;
    }
    let (y, e) = apply_bounded(mat, w);
    let mut low = f64::INFINITY;
    for h in 0..blocks {
        if w[h * q..(h + 1) * q].iter().all(|&v| v == 0.0) {
            continue;
        }
        let (wh, mut yh) = (lay.full(w, h), lay.full(&y, h));
        for (i, r) in error_diagonal(lay, &e, h).into_iter().enumerate() {
            yh[i * m + i] -= r;
        }
        let on: Vec<usize> = (0..m).filter(|&i| (0..m).any(|j| wh[i * m + j] != 0.0)).collect();
        let (wj, yj) = (principal(&wh, m, &on), principal(&yh, m, &on));
        let Some((lo, _)) = pencil(&yj, &wj, on.len()) else {
            return 0.0;
        };
        if lo.is_nan() || lo <= 0.0 {
            return 0.0;
        }
        let mut beta = lo * (1.0 - 1e-13);
        let mut ok = false;
        for attempt in 0..5 {
            let s: Vec<f64> = (0..m * m).map(|i| yh[i] - beta * wh[i]).collect();
            let rows: Vec<usize> = (0..m).filter(|&i| (0..m).any(|j| s[i * m + j] != 0.0)).collect();
            let (sj, wj2, yj2) = (
                principal(&s, m, &rows),
                principal(&wh, m, &rows),
                principal(&yh, m, &rows),
            );
            if proved_definite(&sj, rows.len(), forming_error(-beta, &wj2, &yj2)) {
                ok = true;
                break;
            }
            beta *= 1.0 - 1e-11 * 100f64.powi(attempt);
        }
        if !ok {
            return 0.0;
        }
        low = low.min(beta);
    }
    if low.is_finite() { low } else { 0.0 }
}

/// `x` with, in every block, the rows and columns whose diagonal entry is
/// at most `tau` times the block's largest set to zero exactly (a face of
/// the cone, for [`lower_bound`]).
fn on_face(x: &[f64], lay: &Layout, tau: f64) -> Vec<f64> {
    let (m, q) = (lay.m, lay.q());
    let mut out = x.to_vec();
    for h in 0..x.len() / q {
        let a = lay.full(x, h);
        let top = (0..m).map(|i| a[i * m + i]).fold(0.0, f64::max);
        let drop: Vec<bool> = (0..m).map(|i| a[i * m + i] <= tau * top).collect();
        for (i, &(p, pp)) in lay.pairs.iter().enumerate() {
            if drop[p] || drop[pp] {
                out[h * q + i] = 0.0;
            }
        }
    }
    out
}

/// The best verified lower bound of `x` and of its faces ([`on_face`]).
fn lower_with_faces(mat: &Matrix, lay: &Layout, x: &[f64]) -> (f64, Vec<f64>) {
    let mut best = (lower_bound(mat, lay, x), x.to_vec());
    for tau in [1e-12, 1e-8, 1e-4] {
        let f = on_face(x, lay, tau);
        if f != best.1 {
            let l = lower_bound(mat, lay, &f);
            if l > best.0 {
                best = (l, f);
            }
        }
    }
    best
}

/// `tr M(x) / tr x` over all blocks: the growth of the iterate, which
/// tends to ρ as `x` tends to the Perron vector (also on a face of the
/// cone, where the block pencils' extremes do not meet).
fn trace_ratio(y: &[f64], x: &[f64], lay: &Layout) -> f64 {
    let q = lay.q();
    let diag = |v: &[f64]| -> f64 {
        v.iter()
            .enumerate()
            .filter(|(i, _)| lay.pairs[i % q].0 == lay.pairs[i % q].1)
            .map(|(_, a)| a)
            .sum()
    };
    diag(y) / diag(x)
}

/// Unverified extremes of the block pencils `(M x)_h` against `x_h`.
fn estimates(y: &[f64], x: &[f64], lay: &Layout) -> Option<(f64, f64)> {
    let blocks = x.len() / lay.q();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for h in 0..blocks {
        let (a, b) = pencil(&lay.full(y, h), &lay.full(x, h), lay.m)?;
        lo = lo.min(a);
        hi = hi.max(b);
    }
    Some((lo, hi))
}

/// Keeps every block of `x` in the cone: a positive definite block (one
/// with a Cholesky factor) stays as it is, the others have their
/// eigenvalues clamped at `floor` times the largest diagonal entry of all
/// blocks; then max-diagonal normalised. False when `x` has no positive
/// part. (The eigendecomposition of every block, clamped or not, took a
/// fifth of an exact-optimal design's time.)
fn into_cone(x: &mut [f64], lay: &Layout, floor: f64) -> bool {
    let (m, q) = (lay.m, lay.q());
    let blocks = x.len() / q;
    if x.iter().any(|v| !v.is_finite()) {
        return false;
    }
    let diagonal: Vec<usize> = (0..q).filter(|&i| lay.pairs[i].0 == lay.pairs[i].1).collect();
    let max_diagonal = |x: &[f64]| {
        (0..blocks)
            .flat_map(|h| diagonal.iter().map(move |&i| x[h * q + i]))
            .fold(0.0f64, f64::max)
    };
    let top = max_diagonal(x);
    if !(top > 0.0 && top.is_finite()) {
        return false;
    }
    for h in 0..blocks {
        let mut a = lay.full(x, h);
        if cholesky(&a, m).is_some() {
            continue;
        }
        let mut u = vec![0.0; m * m];
        let s = jacobi(&mut a, m, Some(&mut u));
        for (i, &(p, pp)) in lay.pairs.iter().enumerate() {
            x[h * q + i] = (0..m)
                .map(|k| u[p * m + k] * s[k].max(floor * top) * u[pp * m + k])
                .sum();
        }
    }
    let norm = max_diagonal(x);
    if !(norm > 0.0 && norm.is_finite()) {
        return false;
    }
    x.iter_mut().for_each(|v| *v /= norm);
    true
}

/// The Perron root of `mat` (a cone-preserving map on `m × m` blocks),
/// bracketed as in the module docs; the start `x0` when its blocks are
/// positive definite, else the identity.
pub fn perron(mat: &Matrix, m: usize, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    let p = perron_primal(mat, m, x0, tol, max_iter);
    let d = mat.nrows();
    if p.upper.is_finite() && p.upper - p.lower <= (tol + 8.0 * gamma(d + 2)) * p.upper {
        return p;
    }
    // The adjoint `M*` (trace inner product) preserves the cone too and has
    // the same spectral radius; where `M` leaves a face of the cone
    // invariant (a block-triangular structure, e.g. triangular `A`, `B`,
    // `K`) its Perron vector lies on that face, and the lower bound of an
    // interior vector stops at the slower dynamics inside the face while
    // rounding keeps the face vector from being verified. The adjoint's
    // Perron vector is then interior. Its bounds are as good a fact about
    // `ρ(M)`; the vectors stay those of `M` (for certificates).
    let lay = Layout::new(m);
    let q = lay.q();
    let weight: Vec<f64> = (0..d)
        .map(|i| {
            if lay.pairs[i % q].0 == lay.pairs[i % q].1 {
                1.0
            } else {
                2.0
            }
        })
        .collect();
    // ⟨Mx, y⟩ = xᵀMᵀDy = ⟨x, M*y⟩ = xᵀD M*y: M* = D⁻¹MᵀD (exact: D has
    // entries 1 and 2).
    let adj = Matrix::from_fn(d, d, |i, j| mat[(j, i)] * weight[j] / weight[i]);
    let pa = perron_primal(&adj, m, None, tol, max_iter);
    let mut out = p;
    out.iterations += pa.iterations;
    if out.estimate.is_none() {
        out.estimate = pa.estimate;
    }
    if pa.upper < out.upper {
        out.upper = pa.upper;
    }
    if pa.lower > out.lower {
        out.lower = pa.lower.min(out.upper);
        // The lower vector is one of M*: not a certificate for M.
        out.lower_vector = vec![0.0; d];
    }
    out.lower = out.lower.min(out.upper);
    out
}

/// [`perron`] on `M` itself.
fn perron_primal(mat: &Matrix, m: usize, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    let lay = Layout::new(m);
    let q = lay.q();
    let d = mat.nrows();
    let groups = d / q;
    let pattern = |h: usize| {
        (0..groups).filter(move |&g| (0..q).any(|i| (0..q).any(|j| mat[(h * q + i, g * q + j)] != 0.0)))
    };
    let blocks = frobenius::components(groups, pattern);
    if blocks.len() <= 1 {
        return irreducible(mat, &lay, x0, tol, max_iter);
    }
    let mut lower = -1.0f64;
    let mut lower_vector = vec![0.0; d];
    let mut top = 0.0f64;
    let mut iterations = 0;
    let mut estimate = 0.0f64;
    for b in &blocks {
        let idx: Vec<usize> = b.iter().flat_map(|&g| (0..q).map(move |i| g * q + i)).collect();
        let sub = Matrix::from_fn(idx.len(), idx.len(), |i, j| mat[(idx[i], idx[j])]);
        let warm: Option<Vec<f64>> = x0.map(|x| idx.iter().map(|&i| x[i]).collect());
        let p = irreducible(&sub, &lay, warm.as_deref(), tol, max_iter);
        iterations += p.iterations;
        top = top.max(p.upper);
        estimate = estimate.max(p.value());
        if p.lower > lower {
            lower = p.lower;
            lower_vector.iter_mut().for_each(|x| *x = 0.0);
            for (&i, &vi) in idx.iter().zip(&p.lower_vector) {
                lower_vector[i] = vi;
            }
        }
    }
    // Verified on the whole map (the blocks' bounds are the same numbers).
    let lower = lower_bound(mat, &lay, &lower_vector).max(0.0);
    Perron {
        lower: lower.min(top),
        upper: top,
        vector: lay.identity(groups),
        lower_vector,
        blocks: blocks.len(),
        iterations,
        estimate: Some(estimate),
    }
}

fn irreducible(mat: &Matrix, lay: &Layout, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    let d = mat.nrows();
    let groups = d / lay.q();
    let row_max = (0..d)
        .map(|i| (0..d).map(|j| mat[(i, j)].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if d == 0 || row_max == 0.0 {
        let x = lay.identity(groups);
        return Perron {
            lower: 0.0,
            upper: 0.0,
            vector: x.clone(),
            lower_vector: x,
            blocks: usize::from(d > 0),
            iterations: 0,
            estimate: None,
        };
    }
    // The shift keeps the iteration aperiodic; 1 % of an upper estimate of
    // ρ (the absolute row sums can exceed ρ by far, and a large shift
    // slows the iteration).
    let mut shift = 0.01 * row_max;
    let valid = |v: &[f64]| v.len() == d && (0..groups).all(|h| cholesky(&lay.full(v, h), lay.m).is_some());
    let mut x: Vec<f64> = match x0 {
        Some(v) if valid(v) => v.to_vec(),
        _ => lay.identity(groups),
    };
    let mut it = 0;
    // A power step streams the d² matrix from memory (about 1.5e9 entries
    // a second), the resolvent's factorisation is compute-bound (2d³/3
    // operations at about 3e10 a second): past about d/30 steps the
    // resolvent is the cheaper way to a tight bracket.
    let cap = max_iter.min(1000).min((d / 30).max(60));
    let mut est = (0.0, f64::INFINITY);
    let mut growth = f64::NAN;
    while it < cap {
        it += 1;
        let y = apply(mat, &x);
        growth = trace_ratio(&y, &x, lay);
        // The estimates (an eigenvalue problem per block) every 8 iterations.
        let estimate = if it % 8 == 1 { estimates(&y, &x, lay) } else { None };
        if let Some(e) = estimate {
            if it == 1 && e.1.is_finite() && e.1 > 0.0 {
                shift = shift.min(0.01 * e.1);
            }
            est = e;
            // With the rounding of the estimates themselves (the verified
            // bounds below add theirs).
            let width = (e.1 - e.0) / e.1;
            if width <= tol + 8.0 * gamma(d + 2) + 1e-14 {
                break;
            }
        }
        let mut next: Vec<f64> = y.iter().zip(&x).map(|(yi, xi)| yi + shift * xi).collect();
        if !into_cone(&mut next, lay, 1e-100) {
            break;
        }
        // Converged: the iterate moves by rounding only. (The estimates
        // alone may never tighten: on a face of the cone, e.g. decoupled
        // axes, the ratio in a direction the Perron vector does not excite
        // stays at that direction's own rate, and in ill-conditioned blocks
        // they stop at about ε·cond(W_g).)
        let change = next
            .iter()
            .zip(&x)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        x = next;
        if change <= 1e-15 {
            break;
        }
    }
    let _ = est;
    if !growth.is_finite() {
        growth = f64::NAN;
    }
    let (lo, face) = lower_with_faces(mat, lay, &x);
    let mut best = (lo, upper_bound(mat, lay, &x), face, x.clone());
    let tight =
        |b: &(f64, f64, Vec<f64>, Vec<f64>)| b.1.is_finite() && b.1 - b.0 <= (tol + 8.0 * gamma(d + 2)) * b.1;
    if !tight(&best) {
        // The resolvent: for σ > ρ, X = (σ − M)⁻¹(I) = Σ Mᵗ(I)/σ^{t+1} is
        // interior with M(X) = σX − I ⪯ σX, whatever faces the Perron
        // vector lies on (where the power iterate's small directions give
        // loose upper bounds); inverse iteration from it for the lower
        // bound. σ just above the lower bound first, then further up.
        // Just above a finite upper bound first: σ > ρ for sure, so the
        // inverse iteration converges to the Perron vector (for the lower
        // bound) even when the lower bound is weak.
        let mut sigmas: std::collections::VecDeque<f64> = std::collections::VecDeque::new();
        if growth.is_finite() && growth > 0.0 && growth > best.0 {
            // The iterate's growth: ρ to about the iteration's accuracy.
            sigmas.extend([1e-10, 1e-8, 1e-6].map(|e| growth * (1.0 + e)));
        }
        if best.1.is_finite() {
            sigmas.push_back(best.1 * (1.0 + 1e-12));
        }
        if best.0 > 0.0 {
            sigmas.extend([1e-12, 1e-10, 1e-7, 1e-4, 1e-2].map(|e| best.0 * (1.0 + e)));
        }
        // Last resort: above ‖M‖∞ ≥ ρ for sure (a loose upper bound, and an
        // inverse iteration whose growth then steers one more try).
        sigmas.push_back(row_max * (1.0 + 1e-10) + f64::MIN_POSITIVE);
        let mut refined = false;
        let mut attempts = 0;
        while let Some(sigma) = sigmas.pop_front() {
            attempts += 1;
            if tight(&best) || attempts > 12 {
                break;
            }
            if sigma >= best.1 * (1.0 + 1e-11) {
                continue;
            }
            let shifted = Matrix::from_fn(d, d, |i, j| if i == j { sigma } else { 0.0 } - mat[(i, j)]);
            let lu = shifted.partial_piv_lu();
            let mut v = lay.identity(groups);
            let mut resolved = false;
            for step in 0..6 {
                it += 1;
                let rhs = Matrix::from_fn(d, 1, |i, _| v[i]);
                let sol = lu.solve(rhs.as_ref());
                let mut nv: Vec<f64> = (0..d).map(|i| sol[(i, 0)]).collect();
                if step == 0 {
                    // The resolvent of the identity itself, unclamped.
                    let norm = (0..groups)
                        .flat_map(|h| {
                            let a = lay.full(&nv, h);
                            (0..lay.m).map(move |i| a[i * lay.m + i])
                        })
                        .fold(0.0, f64::max);
                    if norm > 0.0 && norm.is_finite() {
                        let x: Vec<f64> = nv.iter().map(|v| v / norm).collect();
                        let hi = upper_bound(mat, lay, &x);
                        resolved = hi.is_finite();
                        if hi < best.1 {
                            best.1 = hi;
                            best.3 = x;
                        }
                    }
                }
                if !into_cone(&mut nv, lay, 1e-100) {
                    break;
                }
                v = nv;
                let mv = apply(mat, &v);
                let g = trace_ratio(&mv, &v, lay);
                if g.is_finite() && resolved && g < sigma {
                    // Inverse iteration from above ρ: the growth of its
                    // iterate converges to ρ.
                    growth = g;
                }
                let (lo, face) = lower_with_faces(mat, lay, &v);
                if lo > best.0 {
                    best.0 = lo;
                    best.2 = face;
                }
                if tight(&best) {
                    break;
                }
            }
            // A larger σ would only give a larger upper bound (and the
            // inverse iteration from just above ρ has done what it can for
            // the lower one); once, a σ just above the growth the inverse
            // iteration found, when that is below this σ.
            if resolved {
                if !refined && !tight(&best) && growth.is_finite() && growth * (1.0 + 1e-10) < sigma {
                    refined = true;
                    sigmas.clear();
                    sigmas.extend([1e-10, 1e-8].map(|e| growth * (1.0 + e)));
                    continue;
                }
                break;
            }
        }
    }
    Perron {
        lower: best.0.min(best.1),
        upper: best.1,
        vector: best.3,
        lower_vector: best.2,
        blocks: 1,
        iterations: it,
        estimate: growth.is_finite().then_some(growth),
    }
}
