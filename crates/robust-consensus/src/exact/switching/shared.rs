//! Switching networks whose modes share one mean closed loop: `ρ(𝒯)`,
//! its Perron tuple, `s*` and Lyapunov tuples through the noise
//! coordinates, where Arnoldi on the whole tuple stalls.
//!
//! # When it applies
//!
//! Every mode has the same agents and gain, single-input agents (`m = 1`),
//! at least one noise term, and Laplacians `L_μ^s` (of the mean gains:
//! `L_μ` for undirected links of equal means both ways; for a
//! leader-follower network the followers' block `L₁`, pinning included)
//! that are symmetric and commute: one orthonormal eigenbasis `U` holds
//! them all. So it is for modes on one graph that differ in their
//! variances and in one delivery per mode (a jammer, an interference
//! regime, a bursty loss of every link at once), and for circulant graphs
//! of different reach (a ring lattice losing its longer links). Then every
//! mode's mean closed loop `Ā_s = I ⊗ A + α L_μ^s ⊗ bkᵀ` is block diagonal
//! in `U`. (Graphs that do not commute, such as a ring with every third
//! edge removed beside the ring, or per-link deliveries that differ
//! between modes, take the general path of [`super`].) `U` is the
//! eigenbasis of `Σ_s w_s L_μ^s` with unequal weights (which splits the
//! eigenvalues the modes do not share); the modes commute when every
//! `UᵀL_μ^sU` is diagonal to `COMMUTE_TOL`. Then
//!
//! ```text
//! 𝒯 = 𝒯₀ + ℰ𝒞,   𝒯₀(X)_t = Σ_s p_st Ā_s X_s Ā_sᵀ,
//! 𝒞(X)_{s,g} = Σ_{c ∈ g} w_c^s (v_c ⊗ k)ᵀ X_s (v_c ⊗ k),
//! ℰ(γ)_t = Σ_s p_st Σ_g γ_{s,g} Π(u_g u_gᵀ ⊗ bbᵀ)Π,
//! ```
//!
//! `w_c^s` the weight of noise term `c` in mode `s` and `g` the groups of
//! terms with one `u` (the table of [`crate::exact`]). For `θ > ρ(𝒯₀)`, as for one network
//! ([`crate::exact`], "Reduction to the noise coordinates"), the reduction
//! `M(θ) = 𝒞(θ − 𝒯₀)⁻¹ℰ`, a nonnegative matrix of side `S·G`, has
//! `ρ(𝒯) > θ ⟺ ρ(M(θ)) > 1`, and its Perron vector `γ` where
//! `ρ(M(θ)) = 1` gives the Perron tuple `X = (θ − 𝒯₀)⁻¹ℰγ` of `𝒯`
//! (`𝒞X = γ`, so `𝒯X = 𝒯₀X + ℰγ = θX`). ρ is the root of
//! `ln ρ(M(θ))` in `ln(θ − ρ(𝒯₀))` (secant steps, then regula falsi with
//! the Illinois halving), each `ρ(M(θ))` by Arnoldi on `M(θ)`: a matrix of
//! side `S·N` whose Perron root stands apart, where the whole tuple's
//! operator has a cluster of eigenvalues within `1/N²` below ρ.
//!
//! # Modal coordinates
//!
//! With `L_μ = UΛUᵀ` on `𝟙^⊥` (`U` of side `N × (N − 1)`, from the
//! Laplacian lifted by a multiple of `𝟙𝟙ᵀ` as in the single network's
//! modal path) and `η = (Uᵀ ⊗ I)ξ`, `Ā_s` is block diagonal with
//! `F^s_k = A + αλ^s_k bkᵀ` (`λ^s_k = (UᵀL_μ^sU)_kk`), and `(θ − 𝒯₀)Z = R` splits into one coupled
//! Stein system per pair of modes `(k, l)`:
//! `θZ_t − Σ_s p_st F^s_k Z_s F^s_lᵀ = R_t`, `S·n²` unknowns, solved by LU
//! with partial pivoting (`Z^{lk} = (Z^{kl})ᵀ`, so half the pairs). For
//! `R = ℰ(γ)`, `R^{kl}_t = Σ_s p_st ĝ^s_{kl} bbᵀ` with
//! `ĝ^s = Uᵀ(Σ_g γ_{s,g} u_g u_gᵀ)U`, so `Z^{kl}_t = Σ_s ĝ^s_{kl} Z^{kl}_{t←s}`,
//! the pair's responses to `R_t = p_st bbᵀ` ([`Kernel`]), and 𝒞 reads
//! `z_{ts}(k, l) = kᵀZ^{kl}_{t←s}k`: `M(θ)γ` is
//! `Σ_{c∈h} w_c^t v_cᵀ (U Q_t Uᵀ) v_c` with `Q_t = Σ_s z_{ts} ∘ ĝ^s`, two
//! products of side `N − 1` per mode and a few entries of `U Q_t Uᵀ` per
//! term. A tuple in `η` is taken to the reference coordinates
//! `e_i = x_i − x_r` of the checks by `e = (R ⊗ I)η`, `R = S_e U` (row
//! `i ≠ r`: `U[i, ·] − U[r, ·]`). Leader-follower networks are already in
//! the followers' coordinates `e = x_followers − 1 ⊗ x_leader`: there `U`
//! is the eigenbasis of `L₁` (no lift, no consensus mode), `R = U`, and the
//! terms' `u` and `v` are taken to those coordinates as the checker takes
//! them (`Su`, `v` without the leader).
//!
//! # Lyapunov tuples
//!
//! For `θ > ρ(𝒯)`, `Z = (θ − 𝒯)⁻¹(I)` has `θZ − 𝒯(Z) = I` exactly: a
//! margin of the identity, where the Perron tuple `X`, whose eigenvalues
//! span ten orders on a ring of 300 agents, has a margin of
//! `(θ − ρ)λ_min(X)`, below rounding. Through the noise coordinates
//! (Woodbury): `Z = R₀ + (θ − 𝒯₀)⁻¹ℰγ` with `R₀ = (θ − 𝒯₀)⁻¹(I)` (its
//! pairs `(k, k)` only) and `(I − M(θ))γ = 𝒞R₀`, solved by GMRES
//! (`gmres`). The identity of `η` is `(R ⊗ I)(R ⊗ I)ᵀ ≻ 0` in the
//! reference coordinates.
//!
//! # What the analysis takes from here
//!
//! Estimates and tuples only. Every bracket, verdict and certificate is
//! checked by [`super::Coupled`]'s checks on the dense operator of the
//! reference coordinates, with the rounding bounded, exactly as on the
//! general path: a tuple from here that fails a check only leaves the
//! bracket wider. Measured at `N = 300`, `n = 2`, two modes (the jammed
//! ring, Zen 5): a kernel (45 000 systems of side 8) 0.056 s, an
//! application of `M(θ)` 6.9 ms, a tuple taken to the reference
//! coordinates 0.022 s; of the 23 s of the whole analysis, 13 s are the
//! 1 913 applications of `M(θ)` (48 kernels), most of the rest the dense
//! checks.
//!
//! The numerics are by hand (LU from faer per pair, GMRES here): no
//! crate solves coupled Stein systems over mode pairs, and faer's
//! iterative solvers do not take a matrix-free operator of this kind.

use faer::linalg::solvers::Solve;
use rayon::prelude::*;

use super::super::arnoldi;
use super::super::certificate::{Operator, SparseVec, full_terms};
use crate::linalg::Matrix;

/// Relative residual of the Perron pairs of `M(θ)`.
const PERRON_TOL: f64 = 1e-13;
/// Applications of `M(θ)` at most per Perron pair.
const PERRON_APPLICATIONS: usize = 3000;
/// Steps of the root search in θ (or in the variance scale) at most.
const ROOT_STEPS: usize = 80;
/// The largest off-diagonal entry, relative to the largest of the
/// Laplacian, of a mode's Laplacian in the common eigenbasis for the modes
/// to count as commuting (a mismatch that small only moves the estimates,
/// which the checks verify).
const COMMUTE_TOL: f64 = 1e-10;

/// One noise term in the noise coordinates of every mode.
#[derive(Clone)]
struct Term {
    /// Index into [`SharedMean::groups`].
    group: usize,
    /// `v_c` over all agents.
    v: SparseVec,
    /// `w_c^s` per mode at variance scale 1.
    w: Vec<f64>,
    /// The power of the variance scale in `w` (2: input × link).
    order: u32,
}

/// The modes' common mean closed loop, their noise terms, and the modal
/// coordinates (module docs).
#[derive(Clone)]
pub struct SharedMean {
    n: usize,
    agents: usize,
    p: Vec<Vec<f64>>,
    /// `F^s_k = A + αλ^s_k bkᵀ` at `[s][k]`, `k < N − 1`.
    f: Vec<Vec<Matrix>>,
    b: Vec<f64>,
    k: Vec<f64>,
    /// `U`, `N × (N − 1)`.
    u: Matrix,
    /// `(R ⊗ I_n)`, `d × d`: `η` to the reference coordinates.
    to_reference: Matrix,
    groups: Vec<SparseVec>,
    terms: Vec<Term>,
    /// `ρ(𝒯₀) = max_k ρ(F_k)²`.
    pub mean_radius: f64,
}

/// The pair responses of `(θ − 𝒯₀)⁻¹` at one θ (module docs).
pub struct Kernel {
    theta: f64,
    /// `z_{ts}` at `[t·S + s]`, `(N − 1) × (N − 1)`.
    z: Vec<Matrix>,
    /// `Z^{kl}_{t←s}` (column-major `n × n`) at
    /// `((k·(N − 1) + l)·S² + t·S + s)·n²`.
    full: Vec<f64>,
    /// `R₀^{kk}_t` at `(k·S + t)·n²`.
    r0: Vec<f64>,
}

impl SharedMean {
    /// The shared structure of the modes' operators (at variance scale 1),
    /// None where it does not apply (module docs).
    pub fn of(ops: &[Operator], p: &[Vec<f64>]) -> Option<SharedMean> {
        let o = ops.first()?;
        let n = o.a.len();
        if o.b.first().map_or(0, Vec::len) != 1 || n == 0 {
            return None;
        }
        let same = |q: &Operator| {
            q.a == o.a
                && q.b == o.b
                && q.k == o.k
                && q.alpha == o.alpha
                && q.agents == o.agents
                && q.reference == o.reference
                && q.leader == o.leader
                && q.coupling == o.coupling
        };
        if !ops.iter().all(same) {
            return None;
        }
        let na = o.agents;
        let reciprocal = o.coupling == "reciprocal";
        let sn = ops.len();
        let r = o.reference - 1;
        // The space the modes live in: all agents (undirected: the
        // quotient by 𝟙 via U ⊥ 𝟙), or the followers (leader-follower:
        // `e = x_followers − 1 ⊗ x_leader` itself, `L₁` their block of L).
        let leader = o.leader;
        let red = |i: usize| if i < r { i } else { i - 1 };
        let space = |u: &SparseVec, injected: bool| -> SparseVec {
            if !leader {
                return u.clone();
            }
            // Injection: `S u` (`u_l − u_r`); readout: `v` without r.
            let ur: f64 = u.iter().filter(|&&(j, _)| j == r).map(|&(_, c)| c).sum();
            if injected && ur != 0.0 {
                let mut dense = vec![-ur; na - 1];
                for &(j, c) in u.iter().filter(|&&(j, _)| j != r) {
                    dense[red(j)] += c;
                }
                return dense.into_iter().enumerate().filter(|&(_, c)| c != 0.0).collect();
            }
            u.iter()
                .filter(|&&(j, _)| j != r)
                .map(|&(j, c)| (red(j), c))
                .collect()
        };
        // Each mode's `L_μ` (full coordinates).
        let mut laps: Vec<Matrix> = Vec::with_capacity(sn);
        let mut index = std::collections::HashMap::new();
        let mut group_index = std::collections::HashMap::new();
        let mut groups: Vec<SparseVec> = Vec::new();
        let mut terms: Vec<Term> = Vec::new();
        let bits = |v: &SparseVec| v.iter().map(|&(i, c)| (i, c.to_bits())).collect::<Vec<_>>();
        for (s, op) in ops.iter().enumerate() {
            let (l, full) = full_terms(op, reciprocal);
            laps.push(l);
            for (u, v, w, order) in full {
                let (u, v) = (space(&u, true), space(&v, false));
                let g = *group_index.entry(bits(&u)).or_insert_with(|| {
                    groups.push(u.clone());
                    groups.len() - 1
                });
                let c = *index.entry((bits(&u), bits(&v), order)).or_insert_with(|| {
                    terms.push(Term {
                        group: g,
                        v: v.clone(),
                        w: vec![0.0; sn],
                        order,
                    });
                    terms.len() - 1
                });
                terms[c].w[s] += w;
            }
        }
        // In the space: the followers' block for a leader-follower network.
        let laps: Vec<Matrix> = laps
            .into_iter()
            .map(|full_l| {
                if leader {
                    Matrix::from_fn(na - 1, na - 1, |i, j| {
                        full_l[(if i < r { i } else { i + 1 }, if j < r { j } else { j + 1 })]
                    })
                } else {
                    full_l
                }
            })
            .collect();
        let side = laps[0].nrows();
        let symmetric = |l: &Matrix| (0..side).all(|i| (0..i).all(|j| l[(i, j)] == l[(j, i)]));
        if terms.is_empty() || !laps.iter().all(symmetric) {
            return None;
        }
        let nm = na - 1;
        // A common eigenbasis: that of a combination with unequal weights
        // (which splits the eigenvalues the modes do not share), lifted
        // for an undirected network so that the first N − 1 eigenvectors
        // span 𝟙^⊥ (Gershgorin bound); each mode's eigenvalues the
        // diagonal of its Laplacian in that basis, where the basis
        // diagonalises every mode's (the modes' Laplacians commute). A
        // combination can tie eigenvalues of different joint eigenspaces
        // by accident (weights 1 and 1.618 do on a ring lattice of 20
        // agents, the golden ratio meeting the pentagon's angles): a few
        // weights are tried.
        let basis = |weight: f64| -> Option<(Matrix, Vec<Vec<f64>>)> {
            let mut l = Matrix::zeros(side, side);
            for (s_, ls) in laps.iter().enumerate() {
                l += ls * faer::Scale(1.0 + weight * s_ as f64);
            }
            if !leader {
                let bound = (0..na)
                    .map(|i| (0..na).map(|j| l[(i, j)].abs()).sum::<f64>())
                    .fold(0.0, f64::max);
                let c = (2.0 * bound + 1.0) / na as f64;
                for j in 0..na {
                    for i in 0..na {
                        l[(i, j)] += c;
                    }
                }
            }
            let e = l.self_adjoint_eigen(faer::Side::Lower).ok()?;
            let u = e.U().subcols(0, nm).to_owned();
            let mut lambdas: Vec<Vec<f64>> = Vec::with_capacity(sn);
            for ls in &laps {
                let d = u.transpose() * (ls * &u);
                let scale = crate::linalg::max_abs(ls.as_ref()).max(f64::MIN_POSITIVE);
                let off = (0..nm)
                    .flat_map(|j| (0..nm).filter(move |&i| i != j).map(move |i| (i, j)))
                    .map(|(i, j)| d[(i, j)].abs())
                    .fold(0.0, f64::max);
                if off > COMMUTE_TOL * scale {
                    return None;
                }
                lambdas.push((0..nm).map(|k| d[(k, k)]).collect());
            }
            Some((u, lambdas))
        };
        let (u, lambdas) = [
            0.577_215_664_901_532_9,
            std::f64::consts::FRAC_1_PI,
            0.909_090_909_090_909_1,
        ]
        .into_iter()
        .take(if sn > 1 { 3 } else { 1 })
        .find_map(basis)?;
        let a = crate::linalg::from_rows(&o.a);
        let b: Vec<f64> = o.b.iter().map(|r| r[0]).collect();
        let k: Vec<f64> = o.k[0].clone();
        let f: Vec<Vec<Matrix>> = lambdas
            .iter()
            .map(|lambda| {
                lambda
                    .iter()
                    .map(|&lk| Matrix::from_fn(n, n, |i, j| a[(i, j)] + o.alpha * lk * b[i] * k[j]))
                    .collect()
            })
            .collect();
        let mean_radius = mean_radius(p, &f);
        // `e = (R ⊗ I)η`: `R = S_e U` (row i ≠ r: `U[i, ·] − U[r, ·]`), or
        // `U` itself for the followers.
        let d = nm * n;
        let mut to_reference = Matrix::zeros(d, d);
        for i in (0..na).filter(|&i| i != r) {
            let ii = red(i);
            for kk in 0..nm {
                let v = if leader {
                    u[(ii, kk)]
                } else {
                    u[(i, kk)] - u[(r, kk)]
                };
                for a in 0..n {
                    to_reference[(ii * n + a, kk * n + a)] = v;
                }
            }
        }
        Some(SharedMean {
            n,
            agents: na,
            p: p.to_vec(),
            f,
            b,
            k,
            u,
            to_reference,
            groups,
            terms,
            mean_radius,
        })
    }

    /// The same modes under the chain `p` (the basis, the loops and the
    /// terms do not depend on it: only `ρ(𝒯₀)` is recomputed).
    pub fn with_transition(&self, p: &[Vec<f64>]) -> SharedMean {
        SharedMean {
            p: p.to_vec(),
            mean_radius: mean_radius(p, &self.f),
            ..self.clone()
        }
    }

    fn modes(&self) -> usize {
        self.p.len()
    }

    /// The side of `M(θ)`: `S·G`.
    pub fn side(&self) -> usize {
        self.modes() * self.groups.len()
    }

    /// Whether some weight is of order 2 in the variance scale.
    fn has_cross_terms(&self) -> bool {
        self.terms.iter().any(|t| t.order == 2)
    }

    /// The pair responses at θ; None where θ is not above `ρ(𝒯₀)` or a
    /// pair's system is singular in floating point.
    pub fn kernel(&self, theta: f64) -> Option<Kernel> {
        if !(theta > self.mean_radius && theta.is_finite()) {
            return None;
        }
        let (n, sn, nm) = (self.n, self.modes(), self.agents - 1);
        let nn = n * n;
        let q = sn * nn;
        let bb: Vec<f64> = (0..nn).map(|i| self.b[i % n] * self.b[i / n]).collect();
        // Row k: the pairs (k, l), l ≥ k, each `S²·n²` responses, and R₀^{kk}.
        let rows: Vec<Option<(Vec<f64>, Vec<f64>)>> = (0..nm)
            .into_par_iter()
            .map(|k| {
                let mut resp = vec![0.0; (nm - k) * sn * sn * nn];
                let mut r0 = vec![0.0; sn * nn];
                for l in k..nm {
                    let mut mm = Matrix::zeros(q, q);
                    for t in 0..sn {
                        for s in 0..sn {
                            let pst = self.p[s][t];
                            if pst == 0.0 {
                                continue;
                            }
                            let (fk, fl) = (&self.f[s][k], &self.f[s][l]);
                            for bi in 0..n {
                                for di in 0..n {
                                    let fld = pst * fl[(bi, di)];
                                    for ai in 0..n {
                                        for ci in 0..n {
                                            mm[(t * nn + ai + n * bi, s * nn + ci + n * di)] -=
                                                fld * fk[(ai, ci)];
                                        }
                                    }
                                }
                            }
                        }
                    }
                    for i in 0..q {
                        mm[(i, i)] += theta;
                    }
                    let cols = sn + usize::from(l == k);
                    let mut rhs = Matrix::zeros(q, cols);
                    for s in 0..sn {
                        for t in 0..sn {
                            for i in 0..nn {
                                rhs[(t * nn + i, s)] = self.p[s][t] * bb[i];
                            }
                        }
                    }
                    if l == k {
                        for t in 0..sn {
                            for a in 0..n {
                                rhs[(t * nn + a + n * a, sn)] = 1.0;
                            }
                        }
                    }
                    let x = mm.partial_piv_lu().solve(&rhs);
                    if !x.is_all_finite() {
                        return None;
                    }
                    let base = (l - k) * sn * sn * nn;
                    for t in 0..sn {
                        for s in 0..sn {
                            for i in 0..nn {
                                resp[base + (t * sn + s) * nn + i] = x[(t * nn + i, s)];
                            }
                        }
                    }
                    if l == k {
                        for t in 0..sn {
                            for i in 0..nn {
                                r0[t * nn + i] = x[(t * nn + i, sn)];
                            }
                        }
                    }
                }
                Some((resp, r0))
            })
            .collect();
        let mut full = vec![0.0; nm * nm * sn * sn * nn];
        let mut r0 = vec![0.0; nm * sn * nn];
        let mut z = vec![Matrix::zeros(nm, nm); sn * sn];
        for (k, row) in rows.into_iter().enumerate() {
            let (resp, rk) = row?;
            r0[k * sn * nn..(k + 1) * sn * nn].copy_from_slice(&rk);
            for l in k..nm {
                for ts in 0..sn * sn {
                    let src = &resp[((l - k) * sn * sn + ts) * nn..][..nn];
                    let at = |kk: usize, ll: usize| ((kk * nm + ll) * sn * sn + ts) * nn;
                    let (kl, lk) = (at(k, l), at(l, k));
                    let mut zv = 0.0;
                    for bi in 0..n {
                        for ai in 0..n {
                            let v = src[ai + n * bi];
                            full[kl + ai + n * bi] = v;
                            full[lk + bi + n * ai] = v;
                            zv += self.k[ai] * v * self.k[bi];
                        }
                    }
                    z[ts][(k, l)] = zv;
                    z[ts][(l, k)] = zv;
                }
            }
        }
        Some(Kernel { theta, z, full, r0 })
    }

    /// `ĝ^s = Uᵀ(Σ_g γ_{s,g} u_g u_gᵀ)U` of every mode.
    fn injected(&self, gamma: &[f64]) -> Vec<Matrix> {
        let (na, nm, gl) = (self.u.nrows(), self.agents - 1, self.groups.len());
        (0..self.modes())
            .map(|s| {
                let mut gu = Matrix::zeros(na, nm);
                for (g, u) in self.groups.iter().enumerate() {
                    let c = gamma[s * gl + g];
                    if c == 0.0 {
                        continue;
                    }
                    for &(i, a) in u {
                        for &(j, bj) in u {
                            let f = c * a * bj;
                            for kk in 0..nm {
                                gu[(i, kk)] += f * self.u[(j, kk)];
                            }
                        }
                    }
                }
                self.u.transpose() * &gu
            })
            .collect()
    }

    /// `out[t·G + h] = Σ_{c∈h} w_c^t v_cᵀ (U Q Uᵀ) v_c` for mode `t` with
    /// `Q = q` (modal coordinates of the readout, `(N − 1) × (N − 1)`).
    fn read(&self, t: usize, q: &Matrix, scale: f64, out: &mut [f64]) {
        let gl = self.groups.len();
        let w = &self.u * q;
        let out = &mut out[t * gl..(t + 1) * gl];
        out.fill(0.0);
        let nm = self.agents - 1;
        let entry = |i: usize, j: usize| (0..nm).map(|kk| w[(i, kk)] * self.u[(j, kk)]).sum::<f64>();
        for term in &self.terms {
            let wt = term.w[t] * scale.powi(term.order as i32);
            if wt == 0.0 {
                continue;
            }
            let mut form = 0.0;
            for &(i, a) in &term.v {
                for &(j, bj) in &term.v {
                    form += a * bj * entry(i, j);
                }
            }
            out[term.group] += wt * form;
        }
    }

    /// `out = M(θ)γ` at the variance scale `scale`.
    pub fn apply(&self, ker: &Kernel, scale: f64, gamma: &[f64], out: &mut [f64]) {
        let sn = self.modes();
        let ghat = self.injected(gamma);
        for t in 0..sn {
            let mut q = Matrix::zeros(self.agents - 1, self.agents - 1);
            for (s, g) in ghat.iter().enumerate() {
                let z = &ker.z[t * sn + s];
                q += Matrix::from_fn(g.nrows(), g.ncols(), |i, j| z[(i, j)] * g[(i, j)]);
            }
            self.read(t, &q, scale, out);
        }
    }

    /// The Perron pair `(ρ(M(θ)), γ ≥ 0)` at the kernel's θ, by Arnoldi
    /// from `start` (or all ones); its applications added to `its`.
    pub fn perron(
        &self,
        ker: &Kernel,
        scale: f64,
        start: Option<&[f64]>,
        its: &mut usize,
    ) -> Option<(f64, Vec<f64>)> {
        let ones = vec![1.0; self.side()];
        let start = start.unwrap_or(&ones);
        let mut apply = |v: &[f64], out: &mut [f64]| self.apply(ker, scale, v, out);
        let pair = match arnoldi::rightmost(&mut apply, start, PERRON_TOL, PERRON_APPLICATIONS) {
            Ok(pair) => pair,
            Err(arnoldi::Unconverged { applications, best }) => {
                *its += applications;
                return best.map(|p| (p.theta, oriented(p.x)));
            }
        };
        *its += pair.applications;
        Some((pair.theta, oriented(pair.x)))
    }

    /// `ρ(𝒯)` at the variance scale `scale` with the kernel and Perron
    /// vector of `M` there: the root of `ln ρ(M(θ))` in
    /// `ln(θ − ρ(𝒯₀))`. None where the search fails or the root is within
    /// `1e-12` of `ρ(𝒯₀)` (the noise does not reach the slowest mean
    /// mode: the general path decides those).
    pub fn rho(&self, scale: f64, its: &mut usize) -> Option<(f64, Kernel, Vec<f64>)> {
        let r0 = self.mean_radius;
        let floor = (1e-12 * r0.max(1e-300)).ln();
        let mut warm: Option<Vec<f64>> = None;
        let eval = |x: f64, warm: &mut Option<Vec<f64>>, its: &mut usize| {
            let ker = self.kernel(r0 + x.exp())?;
            let (mu, g) = self.perron(&ker, scale, warm.as_deref(), its)?;
            (mu > 0.0 && mu.is_finite()).then(|| {
                *warm = Some(g.clone());
                (mu.ln(), ker, g)
            })
        };
        // The first point at θ = 1 (or just above a mean radius ≥ 1).
        let mut xa = if r0 < 1.0 {
            (1.0 - r0).ln()
        } else {
            (0.01 * r0).ln()
        };
        let (mut fa, ka, ga) = eval(xa, &mut warm, its)?;
        if fa.abs() <= 1e-14 {
            return Some((ka.theta, ka, ga));
        }
        // Secant steps (ln ρ(M) is nearly linear in x near a pole) until
        // the root is bracketed, steps within a factor e⁵ of θ − ρ(𝒯₀).
        let mut xb = xa + if fa > 0.0 { 1.0 } else { -1.0 };
        let (mut fb, kb, gb) = eval(xb, &mut warm, its)?;
        if fb.abs() <= 1e-14 {
            return Some((kb.theta, kb, gb));
        }
        let mut steps = 0;
        while (fa > 0.0) == (fb > 0.0) {
            steps += 1;
            if steps > ROOT_STEPS || xb < floor {
                return None;
            }
            let slope = (fb - fa) / (xb - xa);
            let step = if slope < 0.0 {
                -fb / slope
            } else if fb > 0.0 {
                5.0
            } else {
                -5.0
            };
            (xa, fa) = (xb, fb);
            xb += step.clamp(-5.0, 5.0) * 1.01;
            let (f, kn, gn) = eval(xb, &mut warm, its)?;
            if f.abs() <= 1e-14 {
                return Some((kn.theta, kn, gn));
            }
            fb = f;
        }
        // Regula falsi with the Illinois halving on [xa, xb].
        let mut side = 0i32;
        for _ in 0..ROOT_STEPS {
            let xc = (xa * fb - xb * fa) / (fb - fa);
            let (fc, kc, gc) = eval(xc, &mut warm, its)?;
            // Converged: ρ(M) within 1e-14 of 1, or θ to 1e-14 relative.
            let theta_width = (xb - xa).abs() * xc.exp() / (r0 + xc.exp());
            if fc.abs() <= 1e-14 || theta_width < 1e-14 {
                return Some((kc.theta, kc, gc));
            }
            if (fc > 0.0) == (fb > 0.0) {
                (xb, fb) = (xc, fc);
                if side == 1 {
                    fa *= 0.5;
                }
                side = 1;
            } else {
                (xa, fa) = (xc, fc);
                if side == -1 {
                    fb *= 0.5;
                }
                side = -1;
            }
        }
        None
    }

    /// The tuple `(θ − 𝒯₀)⁻¹(ℰγ + [r0] I)` in `η`, mode by mode (`d × d`).
    fn tuple_eta(&self, ker: &Kernel, gamma: Option<&[f64]>, with_identity: bool) -> Vec<Matrix> {
        let (n, sn, nm) = (self.n, self.modes(), self.agents - 1);
        let nn = n * n;
        let d = nm * n;
        let ghat = gamma.map(|g| self.injected(g));
        (0..sn)
            .map(|t| {
                let mut x = Matrix::zeros(d, d);
                for l in 0..nm {
                    for k in 0..nm {
                        for bi in 0..n {
                            for ai in 0..n {
                                let mut v = 0.0;
                                if let Some(gh) = &ghat {
                                    for (s, g) in gh.iter().enumerate() {
                                        let at = ((k * nm + l) * sn * sn + t * sn + s) * nn;
                                        v += g[(k, l)] * ker.full[at + ai + n * bi];
                                    }
                                }
                                if with_identity && k == l {
                                    v += ker.r0[(k * sn + t) * nn + ai + n * bi];
                                }
                                x[(k * n + ai, l * n + bi)] = v;
                            }
                        }
                    }
                }
                x
            })
            .collect()
    }

    /// A tuple in `η` in the reference coordinates, symmetrised.
    fn to_reference(&self, x: Vec<Matrix>) -> Vec<Matrix> {
        x.into_iter()
            .map(|xt| {
                let y = &self.to_reference * (&xt * self.to_reference.transpose());
                crate::linalg::symmetrize(y.as_ref())
            })
            .collect()
    }

    /// `(ρ̂(𝒯), X)` at the variance scale `scale`: the Perron tuple in the
    /// reference coordinates, total trace 1.
    pub fn perron_tuple(&self, scale: f64, its: &mut usize) -> Option<(f64, Vec<Matrix>)> {
        let (theta, ker, gamma) = self.rho(scale, its)?;
        let mut x = self.to_reference(self.tuple_eta(&ker, Some(&gamma), false));
        let tr: f64 = x
            .iter()
            .map(|m| (0..m.nrows()).map(|i| m[(i, i)]).sum::<f64>())
            .sum();
        if !(tr.is_finite() && tr > 0.0) {
            return None;
        }
        x.iter_mut().for_each(|m| *m *= faer::Scale(1.0 / tr));
        Some((theta, x))
    }

    /// `Z = (θ − 𝒯)⁻¹(I)` at the variance scale `scale` in the reference
    /// coordinates (module docs), for `θ > ρ(𝒯)`; None where θ is not
    /// above `ρ(𝒯₀)` or GMRES does not converge (θ at or below ρ).
    pub fn lyapunov_tuple(&self, theta: f64, scale: f64, its: &mut usize) -> Option<Vec<Matrix>> {
        let ker = self.kernel(theta)?;
        let (sn, nm, n) = (self.modes(), self.agents - 1, self.n);
        let nn = n * n;
        // 𝒞R₀: Q_t diagonal with kᵀR₀^{kk}_t k.
        let mut rhs = vec![0.0; self.side()];
        for t in 0..sn {
            let mut q = Matrix::zeros(nm, nm);
            for kk in 0..nm {
                let r = &ker.r0[(kk * sn + t) * nn..][..nn];
                q[(kk, kk)] = (0..nn).map(|i| self.k[i % n] * r[i] * self.k[i / n]).sum();
            }
            self.read(t, &q, scale, &mut rhs);
        }
        let mut apply = |v: &[f64], out: &mut [f64]| {
            self.apply(&ker, scale, v, out);
            for (o, vi) in out.iter_mut().zip(v) {
                *o = vi - *o;
            }
        };
        // The checks verify Z, whatever its accuracy: a residual of 1e-6
        // only spoils the margin where θ is that close to ρ.
        let (gamma, res, spent) = gmres(&mut apply, &rhs, 1e-14, 4 * self.side().max(50))?;
        *its += spent;
        if res > 1e-6 {
            return None;
        }
        if gamma
            .iter()
            .any(|&g| g < -1e-9 * gamma.iter().fold(0.0f64, |a, &b| a.max(b.abs())))
        {
            // (I − M)⁻¹ ≥ 0 for θ > ρ(𝒯): a clearly negative γ says θ ≤ ρ.
            return None;
        }
        Some(self.to_reference(self.tuple_eta(&ker, Some(&gamma), true)))
    }

    /// `ŝ*`: the variance scale where `ρ(M_s(1)) = 1` (`1/ρ(M(1))` without
    /// input × link terms, else secant steps in `ln s`); None where the
    /// mean dynamics are not stable (`ρ(𝒯₀) ≥ 1`) or the search fails;
    /// `Some(∞)` where the noise reaches nothing (`ρ(M(1)) = 0`).
    pub fn s_star(&self, its: &mut usize) -> Option<f64> {
        let ker = self.kernel(1.0)?;
        let (mu1, mut g) = self.perron(&ker, 1.0, None, its)?;
        if mu1.is_nan() || mu1 <= 0.0 {
            return Some(f64::INFINITY);
        }
        if !self.has_cross_terms() {
            return Some(1.0 / mu1);
        }
        let (mut xa, mut fa) = (0.0f64, mu1.ln());
        let mut xb = -fa;
        for _ in 0..ROOT_STEPS {
            let (mu, gb) = self.perron(&ker, xb.exp(), Some(&g), its)?;
            g = gb;
            let fb = mu.ln();
            if fb.abs() <= 1e-14 || (xb - xa).abs() <= 1e-15 {
                return Some(xb.exp());
            }
            let xn = xb - fb * (xb - xa) / (fb - fa);
            (xa, fa) = (xb, fb);
            xb = xn;
        }
        None
    }
}

/// `ρ(𝒯₀)`: the largest spectral radius of the mean parts of the mode
/// pairs `(k, k)` (`Z ↦ (Σ_s p_st F^s_k Z_s F^s_kᵀ)_t`, side `S·n²`). A pair
/// `(k, l)` has no larger one: `𝒯₀` on the modes `{k, l}` is a positive
/// map, whose radius has a positive semidefinite eigen-tuple, and the
/// diagonal blocks of that tuple are eigen-tuples of the pairs `(k, k)`
/// and `(l, l)` (not both zero, or the tuple would be). With one mean loop
/// for all modes this is `max_k ρ(F_k)²`.
fn mean_radius(p: &[Vec<f64>], f: &[Vec<Matrix>]) -> f64 {
    let (sn, n) = (p.len(), f[0][0].nrows());
    let nn = n * n;
    (0..f[0].len())
        .map(|k| {
            let m = Matrix::from_fn(sn * nn, sn * nn, |r, c| {
                let (t, s) = (r / nn, c / nn);
                let (ai, bi, ci, di) = (r % nn % n, r % nn / n, c % nn % n, c % nn / n);
                p[s][t] * f[s][k][(ai, ci)] * f[s][k][(bi, di)]
            });
            crate::linalg::spectral_radius(m.as_ref())
        })
        .fold(0.0, f64::max)
}

/// A Perron vector with nonnegative sum.
fn oriented(mut x: Vec<f64>) -> Vec<f64> {
    if x.iter().sum::<f64>() < 0.0 {
        x.iter_mut().for_each(|v| *v = -*v);
    }
    x
}

/// Restarted GMRES (restart 60, modified Gram–Schmidt, Givens rotations)
/// for `A x = b` from 0, until the relative residual is within `tol`, a
/// restart cycle no longer halves it, or `max` applications are spent:
/// `(x, relative residual of x, applications)`, None where it broke down.
pub(crate) fn gmres(
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    b: &[f64],
    tol: f64,
    max: usize,
) -> Option<(Vec<f64>, f64, usize)> {
    const RESTART: usize = 60;
    let len = b.len();
    let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
    let bnorm = dot(b, b).sqrt();
    let mut x = vec![0.0; len];
    if bnorm == 0.0 {
        return Some((x, 0.0, 0));
    }
    let mut spent = 0;
    let mut ax = vec![0.0; len];
    let mut r = b.to_vec();
    let mut rel = 1.0;
    while spent < max {
        let beta = dot(&r, &r).sqrt();
        let mut v: Vec<Vec<f64>> = vec![r.iter().map(|ri| ri / beta).collect()];
        let mut h = vec![vec![0.0; RESTART]; RESTART + 1];
        let (mut cs, mut sn) = (vec![0.0; RESTART], vec![0.0; RESTART]);
        let mut g = vec![0.0; RESTART + 1];
        g[0] = beta;
        let mut j = 0;
        while j < RESTART && spent < max {
            let mut w = vec![0.0; len];
            apply(&v[j], &mut w);
            spent += 1;
            for (i, vi) in v.iter().enumerate() {
                let hij = dot(&w, vi);
                h[i][j] = hij;
                w.iter_mut().zip(vi).for_each(|(wk, vk)| *wk -= hij * vk);
            }
            let hn = dot(&w, &w).sqrt();
            h[j + 1][j] = hn;
            for i in 0..j {
                let t = cs[i] * h[i][j] + sn[i] * h[i + 1][j];
                h[i + 1][j] = -sn[i] * h[i][j] + cs[i] * h[i + 1][j];
                h[i][j] = t;
            }
            let den = h[j][j].hypot(h[j + 1][j]);
            if den == 0.0 {
                break;
            }
            cs[j] = h[j][j] / den;
            sn[j] = h[j + 1][j] / den;
            h[j][j] = den;
            h[j + 1][j] = 0.0;
            g[j + 1] = -sn[j] * g[j];
            g[j] *= cs[j];
            j += 1;
            if g[j].abs() <= tol * bnorm || hn == 0.0 {
                break;
            }
            v.push(w.iter().map(|wk| wk / hn).collect());
        }
        // y from the triangular system, x += V y.
        let mut y = vec![0.0; j];
        for i in (0..j).rev() {
            let s: f64 = (i + 1..j).map(|k| h[i][k] * y[k]).sum();
            y[i] = (g[i] - s) / h[i][i];
        }
        for (yi, vi) in y.iter().zip(&v) {
            x.iter_mut().zip(vi).for_each(|(xk, vk)| *xk += yi * vk);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        // The true residual.
        apply(&x, &mut ax);
        spent += 1;
        r = b.iter().zip(&ax).map(|(bi, a)| bi - a).collect();
        let new = dot(&r, &r).sqrt() / bnorm;
        if new <= tol || new > 0.5 * rel || j == 0 {
            return Some((x, new.min(rel), spent));
        }
        rel = new;
    }
    Some((x, rel, spent))
}
