//! The modal path of `M(θ)` for multi-input agents (`m > 1`).
//!
//! # The kernel
//!
//! With `L_μ = U Λ Uᵀ` on the disagreement space the mean closed loop is
//! block diagonal with `F_k = A + αλ_k BK`. A noise coordinate `W_g`
//! (symmetric `m × m`) enters as `Y = Π(u_g u_gᵀ ⊗ B W_g Bᵀ)Π`, and the
//! Stein equation `(θ − T₀)X = Y` splits per pair of modes into
//! `X_kl = û_gk û_gl Z_kl(W_g)`, `Z − F_k Z F_lᵀ/θ = B W Bᵀ/θ`. A term `c`
//! of group `h` reads `(v_c ⊗ K) X (v_c ⊗ K)ᵀ`, so
//!
//! `M(W)_h[r, s] = Σ_{c∈h} w_c Σ_g Σ_{k,l} v̂_ck v̂_cl û_gk û_gl Σ_{p,q} κ[(k,r,p),(l,s,q)] W_g[p, q]`
//!
//! with the kernel `κ[(k,r,p),(l,s,q)] = k_rᵀ Z_kl^{pq} k_s`
//! (`Z^{pq}` for `W = e_p e_qᵀ`) `= Σ_t θ^{−(t+1)} (K F_kᵗ B)[r,p] (K F_lᵗ B)[s,q]`:
//! a Gram matrix on the index `(mode, r, p)`, positive semidefinite, which
//! `kernel_factor` factors by pivoted Cholesky, `κ ≈ Σ_σ g_σ g_σᵀ`, to
//! 1e-15 of its largest diagonal entry (the `m²` columns of a mode are
//! computed together and kept; `κ(l, k) = κ(k, l)ᵀ` is taken from a mode
//! already kept instead of being solved again).
//!
//! # The blocks `κ(k, l)`
//!
//! Where both modes' mean closed loops diagonalise well, `F = V Λ V⁻¹`
//! with `‖V‖_F ‖V⁻¹‖_F ≤ 10 n` (faer's eigendecomposition), the series
//! sums in closed form:
//!
//! `κ(k, l)[(r,p),(s,q)] = Re Σ_{i,j} e_ki[r,p] e_lj[s,q] / (θ − λ_ki λ_lj)`,
//! `e_ki[r,p] = (K v_ki)_r (w_kiᵀ B)_p`
//!
//! (`w_kiᵀ` row `i` of `V_k⁻¹`): `n²m² + nm⁴` complex products a block
//! against an `n² × n²` elimination with `m²` right-hand sides (about
//! 27 000 products for a drone's `n = 6`, `m = 3`). Otherwise (equal or
//! nearly equal eigenvalues with nearly parallel eigenvectors: a
//! double integrator's Jordan block barely moved by a weak mode) the
//! Stein equation `Z − F_k Z F_lᵀ/θ = b_p b_qᵀ/θ` is solved by Gaussian
//! elimination on its Kronecker form. The test
//! `the_diagonal_kernel_matches_the_kronecker_elimination` holds the two to
//! 1e-12 of the block's largest entry up to the limit (5e-13 measured at
//! `20 n`, 2e-10 at `2000 n`: the error grows as the conditioning).
//!
//! # Few products of size `N`
//!
//! The single-input path forms one `N × N` product `U diag(g_σ) Uᵀ` per
//! rank. Here a rank carries `m²` functions of the mode, `k ↦ g_σ(k,r,p)`;
//! but they are all smooth functions of `λ_k`, so together they span a
//! space of small dimension `R'` (about the single-input rank). A thin SVD
//! of the `modes × (rank·m²)` matrix of them, cut at 1e-13 of its largest
//! singular value, gives `g_σ(k,r,p) = Σ_ρ C[k,ρ] Γ_f[ρ,(σ,r,p)]` with `C`
//! orthonormal, and then
//!
//! `M(W)_h = Σ_{c∈h} w_c Σ_g Σ_{ρ,ρ'} β_{cgρ} β_{cgρ'} Γ_{ρρ'}(W_g)`,
//! `β_{cgρ} = v_cᵀ H_ρ u_g`, `H_ρ = U diag(C_ρ) Uᵀ`,
//! `Γ_{ρρ'}(W)[r, s] = Σ_σ Σ_{p,q} Γ_f[ρ,(σ,r,p)] Γ_f[ρ',(σ,s,q)] W[p, q]`:
//! `R'` products of size `N` (as for `m = 1`), then per block `(h, g)` the
//! symmetric `R' × R'` matrix `B_hg = Σ_{c∈h} w_c β_cg β_cgᵀ` contracted with
//! the fixed `Γ` — for all blocks at once one matrix product of
//! `(blocks × R'(R'+1)/2)` by `(R'(R'+1)/2 × q²)`, `q = m(m + 1)/2` (only
//! the coefficients not structurally zero: 6 of the 36 for three decoupled
//! axes).
//!
//! The cut: the last pivot columns of the factor carry rounding noise of
//! about 1e-9 of the largest (they are divided by the square root of a
//! residual of 1e-15), which a cut at 1e-15 keeps as extra dimensions
//! (`R'` about 60 instead of 40 on the drone benchmark) although their
//! weight in `κ` is at the rounding level: `ρ` and `s*` agree to 1e-15
//! between cuts at 1e-15 and 1e-11 there, and the test
//! `modal_and_markov_paths_agree_for_multi_input_agents` holds the modal
//! `M(θ)` to 1e-12 of the time-domain sums (an independent algorithm).
//!
//! Cost per θ: `O(R' N³)` for the products, `O(G·terms·R'²)` for the
//! `B_hg` and `O(G² R'² q²)` for the contraction; memory `N·G·R'` for the
//! `β` inputs and `(G q)²` for `M`.

use rayon::prelude::*;

use super::model::MomentModel;
use super::operator::{Reduced, modal_product, pairs, pivoted_cholesky, stein_pair};
use crate::linalg::Matrix;
use faer::c64;
use faer::linalg::solvers::DenseSolveCore;

/// `κ(k, l)` as an `m² × m²` block, entry `(r·m + p)·m² + s·m + q`
/// (None: a Stein equation is singular).
#[doc(hidden)] // pub for tests/building_blocks.rs
pub fn kernel_block(
    model: &MomentModel,
    fk: &[f64],
    fl: &[f64],
    theta: f64,
    work: &mut Vec<f64>,
) -> Option<Vec<f64>> {
    let (n, m) = (model.n, model.m);
    let d = n * n;
    let m2 = m * m;
    // Right-hand sides b_p b_qᵀ, (p, q) in row-major order, vec column-major.
    let mut rhs = vec![0.0; d * m2];
    for p in 0..m {
        for q in 0..m {
            let col = &mut rhs[(p * m + q) * d..(p * m + q + 1) * d];
            for c in 0..n {
                for r in 0..n {
                    col[c * n + r] = model.b[p * n + r] * model.b[q * n + c];
                }
            }
        }
    }
    let z = stein_pair(fk, fl, &rhs, theta, work)?;
    let mut out = vec![0.0; m2 * m2];
    for p in 0..m {
        for q in 0..m {
            let zpq = &z[(p * m + q) * d..(p * m + q + 1) * d];
            // K Z Kᵀ.
            for r in 0..m {
                for s in 0..m {
                    let mut v = 0.0;
                    for c in 0..n {
                        let mut kz = 0.0;
                        for a in 0..n {
                            kz += model.k[r * n + a] * zpq[c * n + a];
                        }
                        v += kz * model.k[s * n + c];
                    }
                    out[(r * m + p) * m2 + s * m + q] = v;
                }
            }
        }
    }
    if out.iter().all(|v| v.is_finite()) {
        Some(out)
    } else {
        None
    }
}

/// One mode's mean closed loop diagonalised, `F = V diag(λ) V⁻¹`, with the
/// kernel's factors `e_i[r·m + p] = (K v_i)_r (w_iᵀ B)_p` (`w_iᵀ` row `i`
/// of `V⁻¹`; module docs).
#[derive(Debug, Clone)]
#[doc(hidden)] // pub for tests/building_blocks.rs
pub struct Diagonal {
    /// The eigenvalues `λ_i`.
    pub lambda: Vec<c64>,
    /// `n × m²`, row `i` at `i·m²`.
    pub e: Vec<c64>,
}

/// Eigenvector matrices with `‖V‖_F ‖V⁻¹‖_F` above this many times `n`
/// (its least value) leave the mode to the Kronecker elimination.
const CONDITION_LIMIT: f64 = 10.0;

/// [`Diagonal`] of `F` (row-major), None where the eigenvector matrix is
/// ill-conditioned (near-defective `F`, e.g. equal eigenvalues of decoupled
/// identical axes) or the eigensolver fails.
#[doc(hidden)] // pub for tests/building_blocks.rs
pub fn diagonalise(model: &MomentModel, f: &[f64]) -> Option<Diagonal> {
    let (n, m) = (model.n, model.m);
    let m2 = m * m;
    let fm = Matrix::from_fn(n, n, |r, c| f[r * n + c]);
    let eig = fm.eigen().ok()?;
    let v = eig.U();
    let s = eig.S().column_vector();
    let vinv = v.partial_piv_lu().inverse();
    let cond = v.norm_l2() * vinv.norm_l2();
    if cond.is_nan() || cond > CONDITION_LIMIT * n as f64 {
        return None;
    }
    let mut e = vec![c64::new(0.0, 0.0); n * m2];
    for i in 0..n {
        for r in 0..m {
            let kv: c64 = (0..n).map(|a| v[(a, i)] * model.k[r * n + a]).sum();
            for p in 0..m {
                let wb: c64 = (0..n).map(|a| vinv[(i, a)] * model.b[p * n + a]).sum();
                e[i * m2 + r * m + p] = kv * wb;
            }
        }
    }
    Some(Diagonal {
        lambda: (0..n).map(|i| s[i]).collect(),
        e,
    })
}

/// [`kernel_block`] from two diagonalised modes:
/// `κ(k, l)[(r,p),(s,q)] = Re Σ_ij e_ki[rp] e_lj[sq] / (θ − λ_ki λ_lj)`
/// (module docs).
#[doc(hidden)] // pub for tests/building_blocks.rs
pub fn kernel_block_diagonal(dk: &Diagonal, dl: &Diagonal, m2: usize, theta: f64) -> Option<Vec<f64>> {
    let n = dk.lambda.len();
    let mut out = vec![0.0; m2 * m2];
    let mut g = vec![c64::new(0.0, 0.0); m2];
    for i in 0..n {
        g.iter_mut().for_each(|x| *x = c64::new(0.0, 0.0));
        for j in 0..n {
            let d = c64::new(1.0, 0.0) / (c64::new(theta, 0.0) - dk.lambda[i] * dl.lambda[j]);
            for (gs, es) in g.iter_mut().zip(&dl.e[j * m2..(j + 1) * m2]) {
                *gs += d * es;
            }
        }
        for rp in 0..m2 {
            let a = dk.e[i * m2 + rp];
            for (o, gs) in out[rp * m2..(rp + 1) * m2].iter_mut().zip(&g) {
                *o += (a * gs).re;
            }
        }
    }
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// The modes' mean closed loops `F_k = A + αλ_k BK` (row-major) with their
/// [`Diagonal`]s: independent of θ, so built once per model
/// ([`super::operator::Structure::of`], [`super::Exact::with_alpha`])
/// rather than at every θ of the root search. Empty for `m = 1`.
#[derive(Debug, Clone)]
pub struct MeanLoops {
    /// The α and `K` they were built for.
    alpha: f64,
    k: Vec<f64>,
    f: Vec<Vec<f64>>,
    diagonal: Vec<Option<Diagonal>>,
}

impl MeanLoops {
    /// The loops of `model` on the modes `lambda` (none for `m = 1`).
    pub fn of(model: &MomentModel, lambda: &[f64]) -> MeanLoops {
        let n = model.n;
        let f: Vec<Vec<f64>> = if model.m > 1 {
            lambda
                .iter()
                .map(|&l| {
                    let c = model.closed_loop(l);
                    (0..n * n).map(|i| c[(i / n, i % n)]).collect()
                })
                .collect()
        } else {
            Vec::new()
        };
        let diagonal = f.par_iter().map(|fk| diagonalise(model, fk)).collect();
        MeanLoops {
            alpha: model.alpha,
            k: model.k.clone(),
            f,
            diagonal,
        }
    }

    /// Whether they are the loops of `model` on `modes` modes.
    fn fit(&self, model: &MomentModel, modes: usize) -> bool {
        self.alpha == model.alpha && self.k == model.k && self.f.len() == modes
    }
}

/// The pivoted-Cholesky factor of `κ` on the index `(mode, r, p)`: columns
/// of length `modes·m²`, to relative accuracy `tol` on its diagonal; and
/// which `(r, p)` (index `r·m + p`) are not identically zero.
fn kernel_factor(
    model: &MomentModel,
    lambda: &[f64],
    loops: &MeanLoops,
    theta: f64,
    tol: f64,
) -> Option<(Vec<Vec<f64>>, Vec<bool>)> {
    let m2 = model.m * model.m;
    let (f, diagonal) = (&loops.f, &loops.diagonal);
    let modes = lambda.len();
    let dim = modes * m2;
    let block = |k: usize, l: usize, w: &mut Vec<f64>| match (&diagonal[k], &diagonal[l]) {
        (Some(dk), Some(dl)) => kernel_block_diagonal(dk, dl, m2, theta),
        _ => kernel_block(model, &f[k], &f[l], theta, w),
    };
    let diag_blocks: Vec<Option<Vec<f64>>> = (0..modes)
        .into_par_iter()
        .map_init(Vec::new, |w, k| block(k, k, w))
        .collect();
    let mut diag = vec![0.0; dim];
    for (k, b) in diag_blocks.iter().enumerate() {
        let b = b.as_ref()?;
        for i in 0..m2 {
            diag[k * m2 + i] = b[i * m2 + i].max(0.0);
        }
    }
    // (r, p) pairs whose Markov parameters (K F_kᵗ B)[r, p] vanish for
    // every mode and time: exactly zero diagonal of κ.
    let related: Vec<bool> = (0..m2)
        .map(|i| {
            diag_blocks
                .iter()
                .any(|b| b.as_ref().is_some_and(|b| b[i * m2 + i] != 0.0))
        })
        .collect();
    // The m² columns of mode l, for every k: block κ(k, l) at k·m⁴.
    let mut cache: std::collections::HashMap<usize, Vec<f64>> = std::collections::HashMap::new();
    let cols = pivoted_cholesky(diag, tol, |p| {
        let (l, sq) = (p / m2, p % m2);
        if !cache.contains_key(&l) {
            // κ is symmetric: κ(k, l) = κ(l, k)ᵀ, so the blocks of a mode
            // already cached, and the diagonal block, are not solved again.
            let m4 = m2 * m2;
            let fresh: Vec<Option<Vec<f64>>> = (0..modes)
                .into_par_iter()
                .map_init(Vec::new, |w, k| {
                    if k == l || cache.contains_key(&k) {
                        Some(Vec::new())
                    } else {
                        block(k, l, w)
                    }
                })
                .collect();
            let mut all = Vec::with_capacity(modes * m4);
            for (k, b) in fresh.into_iter().enumerate() {
                let b = b?;
                if k == l {
                    all.extend_from_slice(diag_blocks[l].as_ref()?);
                } else if let Some(other) = cache.get(&k) {
                    let kl = &other[l * m4..(l + 1) * m4];
                    all.extend((0..m4).map(|e| kl[(e % m2) * m2 + e / m2]));
                } else {
                    all.extend_from_slice(&b);
                }
            }
            cache.insert(l, all);
        }
        let block = &cache[&l];
        Some(
            (0..dim)
                .map(|j| block[(j / m2) * m2 * m2 + (j % m2) * m2 + sq])
                .collect(),
        )
    })?;
    Some((cols, related))
}

/// Rows of `(h, g)` blocks per chunk of the contraction (bounded memory).
const CHUNK_ENTRIES: usize = 1 << 22;

/// `M(θ)` by the modal path for `m > 1` (module docs), into `red`.
/// `loops` are rebuilt when they are not `model`'s.
pub(super) fn modal(
    model: &MomentModel,
    lambda: &[f64],
    u: &Matrix,
    loops: &MeanLoops,
    theta: f64,
    red: &mut Reduced,
) -> Option<()> {
    let m = model.m;
    let m2 = m * m;
    let na = model.agents;
    let groups = model.groups.len();
    let pairs = pairs(m);
    let q = pairs.len();
    let modes = lambda.len();
    let rebuilt;
    let loops = if loops.fit(model, modes) {
        loops
    } else {
        rebuilt = MeanLoops::of(model, lambda);
        &rebuilt
    };
    let (factor, related) = kernel_factor(model, lambda, loops, theta, 1e-15)?;
    if factor.is_empty() || modes == 0 {
        return Some(());
    }
    // The functions of the mode: modes × (rank·m²).
    let rank = factor.len();
    let gm = Matrix::from_fn(modes, rank * m2, |k, j| factor[j / m2][k * m2 + j % m2]);
    let svd = gm.thin_svd().ok()?;
    let sv = svd.S().column_vector();
    let smax = (0..sv.nrows()).map(|i| sv[i]).fold(0.0, f64::max);
    let rr = (0..sv.nrows()).filter(|&i| sv[i] > 1e-13 * smax).count();
    if rr == 0 {
        return Some(());
    }
    let c = svd.U();
    let v = svd.V();
    // Γ_f[ρ, j] = s_ρ V[j, ρ].
    let gf = Matrix::from_fn(rr, rank * m2, |r, j| sv[r] * v[(j, r)]);
    // Γ[(ρ, rp), (ρ', sq)] = Σ_σ Γ_f[ρ, σm² + rp] Γ_f[ρ', σm² + sq].
    let gamma = |a: usize, rp: usize, b: usize, sq: usize| -> f64 {
        (0..rank)
            .map(|sg| gf[(a, sg * m2 + rp)] * gf[(b, sg * m2 + sq)])
            .sum()
    };
    // Γ̂[(ρ ≤ ρ'), i·q + j]: the coefficient of W[p, q] (pair j) in
    // out[r, s] (pair i), both orders of (ρ, ρ') folded.
    let np = rr * (rr + 1) / 2;
    let t_of = |a: usize, b: usize, i: usize, j: usize| -> f64 {
        let ((r, s), (p, qq)) = (pairs[i], pairs[j]);
        let mut v = gamma(a, r * m + p, b, s * m + qq);
        if p != qq {
            v += gamma(a, r * m + qq, b, s * m + p);
        }
        v
    };
    // Structural zeros: a[r, p] ≡ 0 where (r, p) is unrelated, so the
    // coefficient of W[p, q] in out[r, s] vanishes unless r~p and s~q, or
    // r~q and s~p. Those entries are exactly zero (the compression would leave rounding
    // there; a face of the cone, e.g. decoupled axes, is then exactly
    // invariant), and the contraction computes only the live ones: 6 of 36
    // for three decoupled axes.
    let rel = |r: usize, p: usize| related[r * m + p];
    let live: Vec<bool> = (0..q * q)
        .map(|ij| {
            let ((r, s), (p, qq)) = (pairs[ij / q], pairs[ij % q]);
            (rel(r, p) && rel(s, qq)) || (rel(r, qq) && rel(s, p))
        })
        .collect();
    let live_cols: Vec<usize> = (0..q * q).filter(|&ij| live[ij]).collect();
    let nl = live_cols.len();
    let mut ghat = Matrix::zeros(np, nl);
    {
        let mut row = 0;
        for a in 0..rr {
            for b in a..rr {
                for (col, &ij) in live_cols.iter().enumerate() {
                    let (i, j) = (ij / q, ij % q);
                    let mut v = t_of(a, b, i, j);
                    if a != b {
                        v += t_of(b, a, i, j);
                    }
                    ghat[(row, col)] = v;
                }
                row += 1;
            }
        }
    }
    // β inputs: zz[(a·G + g)·R' + ρ] = (H_ρ u_g)_a.
    let mut zz = crate::limits::filled(na * groups * rr, 0.0, "the modal inputs of M(θ)").ok()?;
    let mut h = Matrix::zeros(na, na);
    for rho in 0..rr {
        modal_product(u, |k| c[(k, rho)], &mut h);
        let h = &h;
        zz.par_chunks_mut(groups * rr).enumerate().for_each(|(a, za)| {
            for (g, ug) in model.groups.iter().enumerate() {
                za[g * rr + rho] = ug.iter().map(|&(b, cb)| cb * h[(a, b)]).sum();
            }
        });
    }
    // Terms by row group.
    let mut by_row: Vec<Vec<usize>> = vec![Vec::new(); groups];
    for (i, t) in model.terms.iter().enumerate() {
        by_row[t.group].push(i);
    }
    let has_m2 = red.has_m2;
    let gq = groups * q;
    // Row-major M₁, M₂ (row h·q + i, column g·q + j).
    let mut rows1 = crate::limits::filled(gq * gq, 0.0, "M(θ)").ok()?;
    let mut rows2 = crate::limits::filled(if has_m2 { gq * gq } else { 0 }, 0.0, "M(θ)").ok()?;
    let chunk_rows = (CHUNK_ENTRIES / (groups * np).max(1)).max(1);
    let zz = &zz;
    let work = |bufs: &mut (Vec<f64>, Vec<f64>), h0: usize, out1: &mut [f64], out2: &mut [f64]| {
        let hs = out1.len() / (q * gq);
        let nb = hs * groups;
        // B_hg row by row (row-major: each row's R'(R'+1)/2 entries are
        // contiguous, and so is the column of Bᵀ the product reads); the
        // buffers are kept per thread.
        let (b1, b2) = bufs;
        b1.clear();
        b1.resize(nb * np, 0.0);
        b2.clear();
        b2.resize(if has_m2 { nb * np } else { 0 }, 0.0);
        let rows = BRows {
            model,
            by_row: &by_row[h0..h0 + hs],
            zz,
            groups,
            rr,
        };
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the processor has AVX-512F (checked at run time).
            unsafe { rows.accumulate_avx512(b1, b2) };
        } else {
            rows.accumulate(b1, b2);
        }
        #[cfg(not(target_arch = "x86_64"))]
        rows.accumulate(b1, b2);
        // Cᵀ = Γ̂ᵀ Bᵀ (q² × blocks, column-major): block (h, g)'s q × q
        // coefficients are one contiguous column.
        let place = |bm: &[f64], out: &mut [f64]| {
            let bt = faer::MatRef::from_column_major_slice(bm, np, nb);
            let ct = ghat.transpose() * bt;
            for hh in 0..hs {
                for g in 0..groups {
                    let col = ct
                        .col(hh * groups + g)
                        .try_as_col_major()
                        .expect("contiguous")
                        .as_slice();
                    for (&ij, &v) in live_cols.iter().zip(col) {
                        out[(hh * q + ij / q) * gq + g * q + ij % q] = v;
                    }
                }
            }
        };
        place(b1, out1);
        if has_m2 {
            place(b2, out2);
        }
    };
    let stride = chunk_rows * q * gq;
    if has_m2 {
        rows1
            .par_chunks_mut(stride)
            .zip(rows2.par_chunks_mut(stride))
            .enumerate()
            .for_each_init(
                || (Vec::new(), Vec::new()),
                |bufs, (ci, (o1, o2))| work(bufs, ci * chunk_rows, o1, o2),
            );
    } else {
        rows1.par_chunks_mut(stride).enumerate().for_each_init(
            || (Vec::new(), Vec::new()),
            |bufs, (ci, o1)| work(bufs, ci * chunk_rows, o1, &mut []),
        );
    }
    red.m1 = Matrix::from_fn(gq, gq, |i, j| rows1[i * gq + j]);
    if has_m2 {
        red.m2 = Matrix::from_fn(gq, gq, |i, j| rows2[i * gq + j]);
    }
    Some(())
}

/// The rows `B_hg = Σ_{t ∈ h} w_t β_t β_tᵀ` (packed upper triangles,
/// `β_t = Σ_a v_a (H_ρ u_g)_a` over ρ) of [`modal`] for a run of row groups
/// `h`, into `b1` (power-1 terms) and `b2` (power 2, when allocated).
struct BRows<'a> {
    model: &'a MomentModel,
    by_row: &'a [Vec<usize>],
    zz: &'a [f64],
    groups: usize,
    rr: usize,
}

impl BRows<'_> {
    /// Element by element (so any vector width gives the same bits).
    #[inline(always)]
    fn accumulate(&self, b1: &mut [f64], b2: &mut [f64]) {
        let (groups, rr, zz) = (self.groups, self.rr, self.zz);
        let np = rr * (rr + 1) / 2;
        let has_m2 = !b2.is_empty();
        let mut beta = vec![0.0; rr];
        for (hh, terms) in self.by_row.iter().enumerate() {
            for g in 0..groups {
                let row = hh * groups + g;
                for &ti in terms {
                    let t = &self.model.terms[ti];
                    beta.iter_mut().for_each(|x| *x = 0.0);
                    for &(a, va) in &t.v {
                        let za = &zz[(a * groups + g) * rr..(a * groups + g + 1) * rr];
                        for (bx, z) in beta.iter_mut().zip(za) {
                            *bx += va * z;
                        }
                    }
                    let target = if t.power == 1 {
                        &mut b1[row * np..(row + 1) * np]
                    } else if has_m2 {
                        &mut b2[row * np..(row + 1) * np]
                    } else {
                        continue;
                    };
                    let mut idx = 0;
                    for a in 0..rr {
                        let wa = t.w * beta[a];
                        let len = rr - a;
                        for (tv, bb) in target[idx..idx + len].iter_mut().zip(&beta[a..]) {
                            *tv += wa * bb;
                        }
                        idx += len;
                    }
                }
            }
        }
    }

    /// [`BRows::accumulate`] compiled for AVX-512F (the same operations,
    /// eight at a time: drones-200's M(θ) was SSE2-bound there).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn accumulate_avx512(&self, b1: &mut [f64], b2: &mut [f64]) {
        self.accumulate(b1, b2);
    }
}
