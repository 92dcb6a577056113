//! The rightmost eigenpair of a matrix-free real operator by thick-restart
//! Arnoldi (a Krylov–Schur decomposition kept in general form).
//!
//! Used for the Perron pair of the coupled second-moment operator of a
//! switching network ([`super::switching`]), where the power method needs
//! tens of thousands of applications: the slow eigenvalues crowd around ρ
//! (every pair of slow modes of the mean dynamics gives one), and the
//! power method converges like `(|λ₂|/ρ)ᵏ` while a Krylov space picks the
//! extreme eigenvalue out of the cluster like a Chebyshev polynomial
//! does. Written here because no maintained Rust crate offers a
//! matrix-free eigensolver for real non-symmetric operators (ARPACK
//! bindings need a Fortran toolchain and libraries); faer supplies the
//! dense eigen-decomposition of the small projected matrix.
//!
//! The passes over the basis (`Vᵀw`, `w − Vc`) are most of the time of a
//! switching analysis; they run in functions compiled for AVX-512F where
//! the processor has it (run-time dispatch: the build assumes SSE2 only),
//! with the same operations in the same order, so the same bits.
//!
//! # The iteration
//!
//! With an orthonormal basis `V = [v₁ … v_m]` (classical Gram–Schmidt,
//! repeated once) the Krylov decomposition `A V = V H + h v_{m+1} e_mᵀ`
//! holds. The Ritz pairs `(θ, V y)` of `H y = θ y` have residual
//! `|h|·|y_m|`. The wanted Ritz value is the one of largest real part (for
//! a positive operator, the Perron root ρ is the eigenvalue of largest real
//! part, since `|λ| ≤ ρ`). At a restart the `keep` Ritz vectors of largest
//! real part (real and imaginary parts of a complex pair), orthonormalised
//! into `Y`, make the new basis `W = V Y` with `A W = W (YᵀHY) +
//! v_{m+1} (h Yᵀe_m)ᵀ` (exact for an invariant subspace of `H`), and the
//! Arnoldi process goes on from `v_{m+1}`. The answer is checked against
//! an explicit residual `‖A x − θ x‖` before it is returned; the caller
//! verifies its own bounds from it in any case (a wrong pair fails the
//! cone checks of [`super::switching`]).

use faer::Mat;

/// The largest basis.
pub const BASIS: usize = 36;
/// Ritz vectors kept at a restart.
pub const KEEP: usize = 12;

/// A converged rightmost Ritz pair.
pub struct RitzPair {
    /// The Ritz value `θ` (real).
    pub theta: f64,
    /// Its real Ritz vector, of unit norm.
    pub x: Vec<f64>,
    /// Applications of the operator spent.
    pub applications: usize,
}

/// Whether the slice passes run in their AVX-512 versions (checked at run
/// time: the build assumes only SSE2, in which the passes over the
/// basis' slices held in cache were bound by the vector width).
#[cfg(target_arch = "x86_64")]
fn avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
}

/// `Vᵀw` over one slice (`lo..lo + ws.len()` of every basis vector) and
/// `‖ws‖²`.
fn slice_dots(basis: &[Vec<f64>], lo: usize, ws: &[f64]) -> (Vec<f64>, f64) {
    #[cfg(target_arch = "x86_64")]
    if avx512() {
        // SAFETY: the processor has AVX-512F (checked at run time).
        return unsafe { slice_dots_avx512(basis, lo, ws) };
    }
    slice_dots_inline(basis, lo, ws)
}

/// `ws ← ws − Σ cᵢ vᵢ` over one slice.
fn slice_subtract(basis: &[Vec<f64>], c: &[f64], lo: usize, ws: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if avx512() {
        // SAFETY: the processor has AVX-512F (checked at run time).
        return unsafe { slice_subtract_avx512(basis, c, lo, ws) };
    }
    slice_subtract_inline(basis, c, lo, ws);
}

#[inline(always)]
fn slice_dots_inline(basis: &[Vec<f64>], lo: usize, ws: &[f64]) -> (Vec<f64>, f64) {
    let d = basis.iter().map(|v| dot(&v[lo..lo + ws.len()], ws)).collect();
    (d, dot(ws, ws))
}

#[inline(always)]
fn slice_subtract_inline(basis: &[Vec<f64>], c: &[f64], lo: usize, ws: &mut [f64]) {
    for (v, &ci) in basis.iter().zip(c) {
        axpy(ws, -ci, &v[lo..lo + ws.len()]);
    }
}

/// [`slice_dots`] compiled for AVX-512F: the same operations (separate
/// products and sums, the same eight partial sums), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn slice_dots_avx512(basis: &[Vec<f64>], lo: usize, ws: &[f64]) -> (Vec<f64>, f64) {
    slice_dots_inline(basis, lo, ws)
}

/// [`slice_subtract`] compiled for AVX-512F (the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn slice_subtract_avx512(basis: &[Vec<f64>], c: &[f64], lo: usize, ws: &mut [f64]) {
    slice_subtract_inline(basis, c, lo, ws);
}

#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Eight partial sums: the compiler vectorises them (plain products:
    // `mul_add` is a library call where the build does not assume FMA).
    let mut s = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            s[l] += x[l] * y[l];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    s.iter().sum::<f64>() + tail
}

#[inline(always)]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * *xi;
    }
}

fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

/// Vectors from this length on are orthogonalised on all threads (each
/// slice on one: the same bits for any thread count).
const PARALLEL_LENGTH: usize = 1 << 14;

/// Entries per slice of the slice-wise passes: with the basis's slices
/// (`BASIS + 1` of them, 1.2 MB) they stay in the L2 cache between the
/// two halves of a fused pass.
const SLICE: usize = 4096;

/// Runs `f` on every slice of `w` (the slice's index with it), on all
/// threads for long vectors, and returns the results in slice order.
fn by_slices<T: Send>(w: &mut [f64], f: impl Fn(usize, &mut [f64]) -> T + Sync) -> Vec<T> {
    use rayon::prelude::*;
    if w.len() >= PARALLEL_LENGTH {
        w.par_chunks_mut(SLICE)
            .enumerate()
            .map(|(k, ws)| f(k, ws))
            .collect()
    } else {
        w.chunks_mut(SLICE).enumerate().map(|(k, ws)| f(k, ws)).collect()
    }
}

/// The slices' partial results `(dots, squared norm)` summed in slice
/// order (the same bits for any thread count).
fn total(parts: Vec<(Vec<f64>, f64)>, len: usize) -> (Vec<f64>, f64) {
    let mut c = vec![0.0; len];
    let mut sq = 0.0;
    for (pc, ps) in parts {
        for (ci, p) in c.iter_mut().zip(pc) {
            *ci += p;
        }
        sq += ps;
    }
    (c, sq)
}

/// `w ← w − V(Vᵀw)`, repeated where the first pass cancelled most of `w`
/// (its norm fell below `1/√2` of what it was: the DGKS test); returns
/// the coefficients `Vᵀw` of the passes added and the norm of the result.
///
/// Slice by slice, so that the basis streams from memory as few times as
/// possible: one pass forms `Vᵀw` (and `‖w‖`); a second subtracts `V c`
/// and, while each slice of `V` is still in the cache, forms the second
/// pass's `Vᵀw` and `‖w‖`; only where the DGKS test asks for it does a
/// third subtract that correction. (Unfused: four streams of `V` per
/// vector where the test fires.)
fn orthogonalise(basis: &[Vec<f64>], w: &mut [f64]) -> (Vec<f64>, f64) {
    let m = basis.len();
    let (c, before) = total(by_slices(w, |k, ws| slice_dots(basis, k * SLICE, ws)), m);
    let (c2, after) = total(
        by_slices(w, |k, ws| {
            slice_subtract(basis, &c, k * SLICE, ws);
            slice_dots(basis, k * SLICE, ws)
        }),
        m,
    );
    if after.sqrt() > std::f64::consts::FRAC_1_SQRT_2 * before.sqrt() {
        return (c, after.sqrt());
    }
    let (_, last) = total(
        by_slices(w, |k, ws| {
            slice_subtract(basis, &c2, k * SLICE, ws);
            (Vec::new(), dot(ws, ws))
        }),
        0,
    );
    let h = c.iter().zip(&c2).map(|(a, b)| a + b).collect();
    (h, last.sqrt())
}

/// `V Y`: the combinations `Σ_i y[i] v_i`, one for each `y` of `ys`,
/// slice by slice (each slice of `V` read from memory once for all of
/// them, instead of once per combination).
fn combinations(basis: &[Vec<f64>], ys: &[&[f64]], len: usize) -> Vec<Vec<f64>> {
    use rayon::prelude::*;
    let slices = len.div_ceil(SLICE);
    let block = |k: usize| -> Vec<f64> {
        let lo = k * SLICE;
        let n = SLICE.min(len - lo);
        let mut out = vec![0.0; n * ys.len()];
        for (oc, y) in out.chunks_exact_mut(n).zip(ys) {
            for (v, &yi) in basis.iter().zip(y.iter()) {
                axpy(oc, yi, &v[lo..lo + n]);
            }
        }
        out
    };
    let blocks: Vec<Vec<f64>> = if len >= PARALLEL_LENGTH {
        (0..slices).into_par_iter().map(block).collect()
    } else {
        (0..slices).map(block).collect()
    };
    let mut out: Vec<Vec<f64>> = ys.iter().map(|_| Vec::with_capacity(len)).collect();
    for b in &blocks {
        let n = b.len() / ys.len().max(1);
        for (o, bc) in out.iter_mut().zip(b.chunks_exact(n.max(1))) {
            o.extend_from_slice(bc);
        }
    }
    out
}

/// The rightmost eigenpair of `apply` (`y ← A x`) from `start`, to the
/// relative residual `tol`, within `max_applications`; otherwise
/// `Err(applications spent)` (it did not converge, or `start` is zero).
pub fn rightmost(
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    start: &[f64],
    tol: f64,
    max_applications: usize,
) -> Result<RitzPair, usize> {
    let len = start.len();
    let n0 = norm(start);
    if !(n0.is_finite() && n0 > 0.0) {
        return Err(0);
    }
    let mut basis: Vec<Vec<f64>> = vec![start.iter().map(|v| v / n0).collect()];
    // `h[(i, j)]`: the coefficient of vᵢ in A vⱼ (BASIS + 1 rows).
    let mut h = Mat::<f64>::zeros(BASIS + 1, BASIS);
    let mut applications = 0;
    let mut w = vec![0.0; len];
    // The first column of the current decomposition still to extend.
    let mut j = 0;
    loop {
        // Extend to BASIS columns (or to an invariant subspace).
        let mut invariant = false;
        while j < BASIS {
            apply(&basis[j], &mut w);
            applications += 1;
            if !w.iter().all(|v| v.is_finite()) {
                return Err(applications);
            }
            let (c, beta) = orthogonalise(&basis, &mut w);
            for (i, ci) in c.iter().enumerate() {
                h[(i, j)] = *ci;
            }
            h[(j + 1, j)] = beta;
            j += 1;
            if beta
                <= 1e-14
                    * c.iter()
                        .map(|v| v.abs())
                        .fold(0.0, f64::max)
                        .max(f64::MIN_POSITIVE)
            {
                // An invariant subspace: the Ritz pairs are exact.
                invariant = true;
                break;
            }
            basis.push(w.iter().map(|v| v / beta).collect());
        }
        let m = j;
        let beta = h[(m, m - 1)];
        let hm = h.as_ref().submatrix(0, 0, m, m).to_owned();
        let eig = hm.eigen().map_err(|_| applications)?;
        let (vals, vecs) = (eig.S().column_vector().to_owned(), eig.U().to_owned());
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| vals[b].re.total_cmp(&vals[a].re));
        let best = order[0];
        let theta = vals[best];
        let y_norm = (0..m).map(|i| vecs[(i, best)].norm_sqr()).sum::<f64>().sqrt();
        let residual = beta.abs() * vecs[(m - 1, best)].norm() / y_norm;
        if theta.im.abs() <= 1e-12 * theta.re.abs() && (residual <= tol * theta.re.abs() || invariant) {
            // The real Ritz vector, checked by an explicit residual.
            let y: Vec<f64> = (0..m).map(|i| vecs[(i, best)].re).collect();
            let mut x = combinations(&basis[..m], &[&y], len)
                .pop()
                .expect("one combination");
            let nx = norm(&x);
            if nx > 0.0 {
                x.iter_mut().for_each(|v| *v /= nx);
                apply(&x, &mut w);
                applications += 1;
                let mut r = w.clone();
                axpy(&mut r, -theta.re, &x);
                if norm(&r) <= 100.0 * tol * theta.re.abs() {
                    return Ok(RitzPair {
                        theta: theta.re,
                        x,
                        applications,
                    });
                }
            }
        }
        if applications >= max_applications || m < 2 || invariant {
            return Err(applications);
        }
        // Thick restart: the KEEP rightmost Ritz vectors (both parts of a
        // complex pair), orthonormalised.
        let mut y: Vec<Vec<f64>> = Vec::new();
        let mut taken = vec![false; m];
        for &k in &order {
            if y.len() >= KEEP {
                break;
            }
            if taken[k] {
                continue;
            }
            taken[k] = true;
            let re: Vec<f64> = (0..m).map(|i| vecs[(i, k)].re).collect();
            y.push(re);
            if vals[k].im.abs() > 1e-12 * vals[k].norm() {
                y.push((0..m).map(|i| vecs[(i, k)].im).collect());
                // Its conjugate spans the same real space.
                if let Some(&c) = order.iter().find(|&&c| {
                    !taken[c]
                        && (vals[c].re - vals[k].re).abs() <= 1e-10 * vals[k].norm()
                        && (vals[c].im + vals[k].im).abs() <= 1e-10 * vals[k].norm()
                }) {
                    taken[c] = true;
                }
            }
        }
        let mut q: Vec<Vec<f64>> = Vec::new();
        for mut v in y {
            let before = norm(&v);
            let (_, nv) = orthogonalise(&q, &mut v);
            if nv > 1e-10 * before {
                v.iter_mut().for_each(|x| *x /= nv);
                q.push(v);
            }
        }
        let k = q.len();
        if k == 0 || k >= m {
            return Err(applications);
        }
        // M = Yᵀ H Y, b = β Yᵀ e_m.
        let hy: Vec<Vec<f64>> = q
            .iter()
            .map(|yc| (0..m).map(|r| (0..m).map(|c| hm[(r, c)] * yc[c]).sum()).collect())
            .collect();
        let mut new_h = Mat::<f64>::zeros(BASIS + 1, BASIS);
        for (c, hyc) in hy.iter().enumerate() {
            for (r, yr) in q.iter().enumerate() {
                new_h[(r, c)] = dot(yr, hyc);
            }
            new_h[(k, c)] = beta * q[c][m - 1];
        }
        // W = V Y, then v_{m+1}.
        let qs: Vec<&[f64]> = q.iter().map(|yc| yc.as_slice()).collect();
        let mut new_basis = combinations(&basis[..m], &qs, len);
        let next = basis.get(m).cloned().ok_or(applications)?;
        new_basis.push(next);
        basis = new_basis;
        h = new_h;
        j = k;
    }
}
