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
//!
//! Where the residual stalls short of the tolerance (the jammed ring of
//! 300 agents: 2e-9 after 2 100 applications, then between 1e-9 and 1e-7
//! for thousands more), the run stops after [`STALL`] applications without
//! the best checked pair's residual halving and hands that pair back
//! ([`Unconverged::best`], explicit residual within [`FALLBACK`]); an
//! estimate, like any other, for the caller's checks.

use faer::Mat;

/// The largest basis.
///
/// Each application's passes stream the basis (on average
/// `(KEEP + BASIS)/2` vectors) twice, and on the general switching path
/// those passes are over half the time (perf on
/// `examples/markov/four-modes-100.toml`: 55 % against 16 % in the
/// operator). Measured with the basis and the kept vectors as run-time
/// settings, alternated in one sitting: 24 and 8 against the earlier 36
/// and 12 took four-modes-100 from 24.0 s to 16.6 s (median of 3; 5 955
/// applications instead of 5 591), random-regular-300-four-modes from
/// 136 s to 117 s (466 to 387 MB), and the noise-coordinate path's jammed
/// rings of 100 and 300 agents to fewer applications (1 532 instead of
/// 2 049; 2 831 instead of 3 334); 16 and 6 was no faster than 24 and 8.
pub const BASIS: usize = 24;
/// Ritz vectors kept at a restart.
pub const KEEP: usize = 8;

/// A converged rightmost Ritz pair.
#[derive(Debug)]
pub struct RitzPair {
    /// The Ritz value `θ` (real).
    pub theta: f64,
    /// Its real Ritz vector, of unit norm.
    pub x: Vec<f64>,
    /// Applications of the operator spent.
    pub applications: usize,
    /// Its explicit relative residual `‖A x − θ x‖ / |θ|`.
    pub residual: f64,
}

/// A run of [`rightmost`] that did not reach its tolerance.
#[derive(Debug)]
pub struct Unconverged {
    /// Applications of the operator spent.
    pub applications: usize,
    /// The most accurate real Ritz pair it checked, where one came within
    /// [`FALLBACK`] (explicit residual): the iteration stalled there
    /// (no halving of the residual in [`STALL`] applications) or ran out of
    /// applications.
    pub best: Option<RitzPair>,
}

/// The explicit relative residual below which a stalled run still
/// returns its best pair ([`Unconverged::best`]).
pub const FALLBACK: f64 = 1e-8;

/// Applications without the best pair's residual halving after which a
/// run that holds a pair within [`FALLBACK`] stops. On the jammed ring
/// of 300 agents the residual reaches 2e-9 after about 2 100
/// applications, then wanders between 1e-9 and 1e-7 for thousands more
/// while spurious Ritz values of the non-normal operator (right of ρ,
/// residuals 1e-5 to 1e-3) come and go as the rightmost.
pub const STALL: usize = 1000;

/// Whether the slice passes run in their AVX-512 versions (checked at run
/// time: the build assumes only SSE2, in which the passes over the
/// basis' slices held in cache were bound by the vector width).
#[cfg(target_arch = "x86_64")]
fn avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
}

/// `Vᵀw` over one slice and `‖ws‖²`: `vs` holds the slice of each basis
/// vector, one after another (`ws.len()` entries each).
fn slice_dots(vs: &[f64], ws: &[f64]) -> (Vec<f64>, f64) {
    #[cfg(target_arch = "x86_64")]
    if avx512() {
        // SAFETY: the processor has AVX-512F (checked at run time).
        return unsafe { slice_dots_avx512(vs, ws) };
    }
    slice_dots_inline(vs, ws)
}

/// `ws ← ws − Σ cᵢ vᵢ` over one slice (`vs` as in [`slice_dots`]).
fn slice_subtract(vs: &[f64], c: &[f64], ws: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if avx512() {
        // SAFETY: the processor has AVX-512F (checked at run time).
        return unsafe { slice_subtract_avx512(vs, c, ws) };
    }
    slice_subtract_inline(vs, c, ws);
}

#[inline(always)]
fn slice_dots_inline(vs: &[f64], ws: &[f64]) -> (Vec<f64>, f64) {
    // A loop, not `map().collect()`: the closure of an iterator adapter
    // is not inlined into a `target_feature` function, and ran at SSE2
    // width. (Four vectors at a time sharing the loads of `ws`, and the
    // subtraction tiled over `ws` held in registers, both the same bits,
    // were no faster: the passes wait on the basis's loads.)
    let mut d = Vec::with_capacity(vs.len() / ws.len().max(1));
    for v in vs.chunks_exact(ws.len()) {
        d.push(dot(v, ws));
    }
    (d, dot(ws, ws))
}

#[inline(always)]
fn slice_subtract_inline(vs: &[f64], c: &[f64], ws: &mut [f64]) {
    for (v, &ci) in vs.chunks_exact(ws.len()).zip(c) {
        axpy(ws, -ci, v);
    }
}

/// [`slice_dots`] compiled for AVX-512F: the same operations (separate
/// products and sums, the same eight partial sums), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn slice_dots_avx512(vs: &[f64], ws: &[f64]) -> (Vec<f64>, f64) {
    slice_dots_inline(vs, ws)
}

/// [`slice_subtract`] compiled for AVX-512F (the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn slice_subtract_avx512(vs: &[f64], c: &[f64], ws: &mut [f64]) {
    slice_subtract_inline(vs, c, ws);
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

/// Entries per slice of the slice-wise passes: a slice of the whole basis
/// (`BASIS + 1` vectors, 200 KB) stays in the L2 cache between the two
/// halves of a fused pass.
const SLICE: usize = 1024;

/// The Krylov basis, stored slice-major: slice `k` of every vector lies
/// side by side (vector `i`'s at `k·cap·SLICE + i·n_k`, `n_k` the slice's
/// length), so that a pass over the basis reads memory as one stream,
/// not one per vector. On a 300-agent switching network (vectors of
/// 2.9 MB) the passes are most of the analysis's time and are bound by
/// the memory's bandwidth: with one `Vec` per vector the prefetchers
/// followed one short stream per vector and slice.
struct Basis {
    /// The vectors' length.
    len: usize,
    /// Vectors the storage holds.
    cap: usize,
    /// Vectors stored.
    count: usize,
    data: Vec<f64>,
}

impl Basis {
    fn new(len: usize, cap: usize) -> Basis {
        Basis {
            len,
            cap,
            count: 0,
            data: vec![0.0; len * cap],
        }
    }

    /// The length of slice `k`.
    fn slice_len(&self, k: usize) -> usize {
        SLICE.min(self.len - k * SLICE)
    }

    /// The storage of slice `k` (room for `cap` vectors).
    fn block(&self, k: usize) -> &[f64] {
        let lo = k * self.cap * SLICE;
        &self.data[lo..lo + self.cap * self.slice_len(k)]
    }

    /// Appends `v`.
    fn push(&mut self, v: &[f64]) {
        debug_assert!(self.count < self.cap && v.len() == self.len);
        let (cap, i) = (self.cap, self.count);
        for (k, vs) in v.chunks(SLICE).enumerate() {
            let n = vs.len();
            let lo = k * cap * SLICE + i * n;
            self.data[lo..lo + n].copy_from_slice(vs);
        }
        self.count += 1;
    }

    /// Runs `f` on every slice of `w` with the slices of the first
    /// `count` basis vectors, on all threads for long vectors, and
    /// returns the results in slice order.
    fn by_slices<T: Send>(
        &self,
        count: usize,
        w: &mut [f64],
        f: impl Fn(&[f64], &mut [f64]) -> T + Sync,
    ) -> Vec<T> {
        use rayon::prelude::*;
        let g = |(k, ws): (usize, &mut [f64])| f(&self.block(k)[..count * ws.len()], ws);
        if w.len() >= PARALLEL_LENGTH {
            w.par_chunks_mut(SLICE).enumerate().map(g).collect()
        } else {
            w.chunks_mut(SLICE).enumerate().map(g).collect()
        }
    }

    /// The combinations `Σ_i y[i] v_i` of the first `y.len()` vectors.
    fn combination(&self, y: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.len];
        self.by_slices(y.len(), &mut out, |vs, oc| {
            for (v, &yi) in vs.chunks_exact(oc.len()).zip(y) {
                axpy(oc, yi, v);
            }
        });
        out
    }

    /// The thick restart in place: the first `m` vectors become the `q.len()`
    /// combinations `Σ_i q_c[i] v_i`, followed by vector `m` (the next
    /// vector of the decomposition), slice by slice.
    fn restart(&mut self, q: &[Vec<f64>], m: usize) {
        use rayon::prelude::*;
        let (len, cap, k) = (self.len, self.cap, q.len());
        debug_assert!(k < m && m < self.count);
        let one = |(s, block): (usize, &mut [f64])| {
            let n = SLICE.min(len - s * SLICE);
            let block = &mut block[..cap * n];
            let mut out = vec![0.0; (k + 1) * n];
            for (oc, qc) in out.chunks_exact_mut(n).zip(q) {
                for (v, &yi) in block.chunks_exact(n).zip(&qc[..m]) {
                    axpy(oc, yi, v);
                }
            }
            out[k * n..].copy_from_slice(&block[m * n..(m + 1) * n]);
            block[..(k + 1) * n].copy_from_slice(&out);
        };
        if len >= PARALLEL_LENGTH {
            self.data.par_chunks_mut(cap * SLICE).enumerate().for_each(one);
        } else {
            self.data.chunks_mut(cap * SLICE).enumerate().for_each(one);
        }
        self.count = k + 1;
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
fn orthogonalise(basis: &Basis, w: &mut [f64]) -> (Vec<f64>, f64) {
    let m = basis.count;
    let (c, before) = total(basis.by_slices(m, w, |vs, ws| slice_dots(vs, ws)), m);
    let (c2, after) = total(
        basis.by_slices(m, w, |vs, ws| {
            slice_subtract(vs, &c, ws);
            slice_dots(vs, ws)
        }),
        m,
    );
    if after.sqrt() > std::f64::consts::FRAC_1_SQRT_2 * before.sqrt() {
        return (c, after.sqrt());
    }
    let (_, last) = total(
        basis.by_slices(m, w, |vs, ws| {
            slice_subtract(vs, &c2, ws);
            (Vec::new(), dot(ws, ws))
        }),
        0,
    );
    let h = c.iter().zip(&c2).map(|(a, b)| a + b).collect();
    (h, last.sqrt())
}

/// `v ← v − Q(Qᵀv)`, twice, for the short vectors of the restart (`Q`
/// orthonormal); returns `‖v‖`.
fn orthogonalise_short(q: &[Vec<f64>], v: &mut [f64]) -> f64 {
    for _ in 0..2 {
        let c: Vec<f64> = q.iter().map(|qi| dot(qi, v)).collect();
        for (qi, ci) in q.iter().zip(c) {
            axpy(v, -ci, qi);
        }
    }
    norm(v)
}

/// The rightmost eigenpair of `apply` (`y ← A x`) from `start`, to the
/// relative residual `tol`, within `max_applications`; otherwise
/// [`Unconverged`] (it did not converge, or `start` is zero), with the
/// best pair it checked.
pub fn rightmost(
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    start: &[f64],
    tol: f64,
    max_applications: usize,
) -> Result<RitzPair, Unconverged> {
    let len = start.len();
    let n0 = norm(start);
    if !(n0.is_finite() && n0 > 0.0) {
        return Err(Unconverged {
            applications: 0,
            best: None,
        });
    }
    // The best explicitly checked pair and when it was found.
    let mut kept: Option<RitzPair> = None;
    let mut best_at = 0;
    let fail = |applications: usize, best: Option<RitzPair>| Unconverged { applications, best };
    // The last vector of the basis, contiguous: the next one to apply.
    let mut current: Vec<f64> = start.iter().map(|v| v / n0).collect();
    let mut basis = Basis::new(len, BASIS + 1);
    basis.push(&current);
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
            apply(&current, &mut w);
            applications += 1;
            if !w.iter().all(|v| v.is_finite()) {
                return Err(fail(applications, kept));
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
            current.iter_mut().zip(&w).for_each(|(c, v)| *c = v / beta);
            basis.push(&current);
        }
        let m = j;
        let beta = h[(m, m - 1)];
        let hm = h.as_ref().submatrix(0, 0, m, m).to_owned();
        let Ok(eig) = hm.eigen() else {
            return Err(fail(applications, kept));
        };
        let (vals, vecs) = (eig.S().column_vector().to_owned(), eig.U().to_owned());
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| vals[b].re.total_cmp(&vals[a].re));
        // The estimated relative residual `|β|·|y_m|/‖y‖/|θ|` of Ritz pair `k`.
        let estimated = |k: usize| {
            let yn = (0..m).map(|i| vecs[(i, k)].norm_sqr()).sum::<f64>().sqrt();
            beta.abs() * vecs[(m - 1, k)].norm() / yn / vals[k].norm()
        };
        // The real Ritz pair `k`, its vector of unit norm, with its explicit
        // relative residual (one application).
        let mut checked = |k: usize, applications: &mut usize| -> Option<RitzPair> {
            let theta = vals[k].re;
            let y: Vec<f64> = (0..m).map(|i| vecs[(i, k)].re).collect();
            let mut x = basis.combination(&y);
            let nx = norm(&x);
            if nx <= 0.0 {
                return None;
            }
            x.iter_mut().for_each(|v| *v /= nx);
            apply(&x, &mut w);
            *applications += 1;
            let mut r = w.clone();
            axpy(&mut r, -theta, &x);
            Some(RitzPair {
                theta,
                residual: norm(&r) / theta.abs(),
                x,
                applications: *applications,
            })
        };
        let best = order[0];
        let theta = vals[best];
        if theta.im.abs() <= 1e-12 * theta.re.abs() && (estimated(best) <= tol || invariant) {
            // The real Ritz vector, checked by an explicit residual.
            if let Some(pair) = checked(best, &mut applications)
                && pair.residual <= 100.0 * tol
            {
                return Ok(pair);
            }
        }
        // The best pair so far: the rightmost real Ritz value whose
        // estimated residual is within FALLBACK, checked explicitly where
        // it is under a quarter of the best one's.
        let candidate = order.iter().copied().find(|&k| {
            let v = vals[k];
            v.im.abs() <= 1e-12 * v.re.abs() && v.re > 0.0 && estimated(k) <= FALLBACK
        });
        if let Some(k) = candidate
            && kept.as_ref().is_none_or(|b| estimated(k) < 0.25 * b.residual)
            && let Some(pair) = checked(k, &mut applications)
            && pair.residual <= FALLBACK
            && kept.as_ref().is_none_or(|b| pair.residual < 0.5 * b.residual)
        {
            best_at = applications;
            kept = Some(pair);
        }
        let stalled = kept.is_some() && applications - best_at >= STALL;
        if applications >= max_applications || m < 2 || invariant || stalled {
            if let Some(b) = kept.as_mut() {
                b.applications = applications;
            }
            return Err(fail(applications, kept));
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
            let nv = orthogonalise_short(&q, &mut v);
            if nv > 1e-10 * before {
                v.iter_mut().for_each(|x| *x /= nv);
                q.push(v);
            }
        }
        let k = q.len();
        if k == 0 || k >= m {
            return Err(fail(applications, kept));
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
        // W = V Y, then v_{m+1} (still `current`).
        if basis.count <= m {
            return Err(fail(applications, kept));
        }
        basis.restart(&q, m);
        h = new_h;
        j = k;
    }
}
