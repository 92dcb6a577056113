//! The reduced operator `M(θ) = T₁(θ − T₀)⁻¹` on the noise coordinates,
//! by the modal kernel (symmetric `L_μ`) or by Markov parameters (any graph).
//! The derivations are in the module docs of [`super`].

use faer::linalg::matmul::triangular::BlockStructure;
use faer::{Accum, Par};
use rayon::prelude::*;

use super::model::MomentModel;
use crate::linalg::Matrix;

/// `M(θ)` split by how its terms scale with the variances:
/// `M = M₁ + M₂` with `M₂` the input × link cross terms.
#[derive(Debug, Clone)]
pub struct Reduced {
    /// Terms of power 1.
    pub m1: Matrix,
    /// Terms of power 2 (`0 × 0` when there are none).
    pub m2: Matrix,
    /// Whether any power-2 term is present.
    pub has_m2: bool,
}

impl Reduced {
    /// `s M₁ + s² M₂`.
    pub fn combined(&self, s: f64) -> Matrix {
        if self.has_m2 {
            Matrix::from_fn(self.m1.nrows(), self.m1.ncols(), |i, j| {
                s * self.m1[(i, j)] + s * s * self.m2[(i, j)]
            })
        } else if s == 1.0 {
            self.m1.clone()
        } else {
            crate::linalg::scale(self.m1.as_ref(), s)
        }
    }
}

/// What the operator needs precomputed: the modes (fast path) or nothing.
#[derive(Debug, Clone)]
pub enum Structure {
    /// Eigenpairs of `L_μ` on the disagreement space.
    Modal {
        /// Eigenvalues λ_k.
        lambda: Vec<f64>,
        /// Orthonormal eigenvectors (agents × modes).
        u: Matrix,
        /// The modes' mean closed loops (multi-input path).
        loops: super::multi_input::MeanLoops,
    },
    /// Time-domain sums with the sparse closed loop.
    Markov,
}

impl Structure {
    /// The modes of a symmetric `L_μ` (for the projected case the constant
    /// vector is lifted to an eigenvalue above the spectrum and dropped).
    pub fn of(model: &MomentModel) -> Structure {
        if !model.symmetric {
            return Structure::Markov;
        }
        let na = model.agents;
        let mut l = model.laplacian_dense();
        let lift = if model.projected {
            let bound = (0..na)
                .map(|i| (0..na).map(|j| l[(i, j)].abs()).sum::<f64>())
                .fold(0.0, f64::max);
            let c = 2.0 * bound + 1.0;
            for i in 0..na {
                for j in 0..na {
                    l[(i, j)] += c / na as f64;
                }
            }
            true
        } else {
            false
        };
        let e = match l.self_adjoint_eigen(faer::Side::Lower) {
            Ok(e) => e,
            Err(_) => return Structure::Markov,
        };
        let s = e.S().column_vector();
        let modes = if lift { na - 1 } else { na };
        let lambda: Vec<f64> = (0..modes).map(|k| s[k]).collect();
        let u = e.U().subcols(0, modes).to_owned();
        let loops = super::multi_input::MeanLoops::of(model, &lambda);
        Structure::Modal { lambda, u, loops }
    }

    /// The same modes for `model` (another α): the mean closed loops
    /// rebuilt.
    pub fn for_model(&self, model: &MomentModel) -> Structure {
        match self {
            Structure::Modal { lambda, u, .. } => Structure::Modal {
                lambda: lambda.clone(),
                u: u.clone(),
                loops: super::multi_input::MeanLoops::of(model, lambda),
            },
            Structure::Markov => Structure::Markov,
        }
    }

    /// The disagreement modes' eigenvalues of `L_μ` (complex for the Markov
    /// case), as `(re, im)`.
    pub fn mode_eigenvalues(&self, model: &MomentModel) -> Vec<(f64, f64)> {
        match self {
            Structure::Modal { lambda, .. } => lambda.iter().map(|&l| (l, 0.0)).collect(),
            Structure::Markov => {
                // By the blocks of the Frobenius normal form of L_μ: exact
                // (the diagonal entries) for the one-agent blocks of
                // directed trees and chains, whose Jordan blocks a dense
                // solver would return to ε^(1/m) only.
                let na = model.agents;
                let rows = &model.laplacian;
                let blocks = super::frobenius::components(na, |i| {
                    rows[i].iter().filter(|&&(_, v)| v != 0.0).map(|&(j, _)| j)
                });
                let mut v: Vec<(f64, f64)> = Vec::with_capacity(na);
                for b in &blocks {
                    if let [i] = b[..] {
                        v.push((get(&rows[i], i), 0.0));
                        continue;
                    }
                    let sub = Matrix::from_fn(b.len(), b.len(), |r, c| get(&rows[b[r]], b[c]));
                    v.extend(
                        crate::linalg::eigenvalues(sub.as_ref())
                            .iter()
                            .map(|c| (c.re, c.im)),
                    );
                }
                if model.projected && !v.is_empty() {
                    // Drop one eigenvalue 0: the consensus direction.
                    let (idx, _) = v
                        .iter()
                        .enumerate()
                        .map(|(i, &(re, im))| (i, re.hypot(im)))
                        .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
                    v.remove(idx);
                }
                v
            }
        }
    }
}

fn get(row: &[(usize, f64)], j: usize) -> f64 {
    row.iter().find(|&&(c, _)| c == j).map_or(0.0, |&(_, v)| v)
}

/// `ρ(T₀) = max_k ρ(A + αλ_k BK)²` over the disagreement modes, and the
/// mode attaining it.
pub fn mean_radius(model: &MomentModel, modes: &[(f64, f64)]) -> (f64, usize) {
    let n = model.n;
    let mut best = (0.0f64, 0usize);
    for (idx, &(re, im)) in modes.iter().enumerate() {
        // [[Re F, −Im F], [Im F, Re F]] has the eigenvalues of F and F̄.
        let m = Matrix::from_fn(2 * n, 2 * n, |r, c| {
            let (rr, cc) = (r % n, c % n);
            let bk = if model.m == 1 {
                model.alpha * model.b[rr] * model.k[cc]
            } else {
                model.alpha * model.bk(rr, cc)
            };
            let re_f = model.a[(rr, cc)] + re * bk;
            let im_f = im * bk;
            match (r < n, c < n) {
                (true, true) | (false, false) => re_f,
                (true, false) => -im_f,
                (false, true) => im_f,
            }
        });
        let rho = crate::linalg::spectral_radius(m.as_ref());
        if rho * rho > best.0 {
            best = (rho * rho, idx);
        }
    }
    best
}

/// The pole of `M(θ)` at `θ = ρ(T₀)` (modal path, a simple slowest mode
/// `k*`), for steering the search for `ρ(M(θ)) = 1`.
///
/// The kernel entry `z_θ(k*, k*)` is the only one with a pole at
/// `θ = ρ(T₀) = ρ(F_{k*})²` (the other modes' loops are faster), and it
/// enters `M(θ)` as the rank-one term `z_θ(k*, k*)·m nᵀ` with
/// `m_h = Σ_{t ∈ h} w_t (v_tᵀ u_{k*})²` and `n_g = (u_gᵀ u_{k*})²`
/// (`u_{k*}` the mode's eigenvector). Holding the rest of `M` at its value
/// at `θ_j` (it is analytic at the pole, so it hardly moves near it),
/// `det(I − M(θ)) = 0` becomes the secular equation
/// `(z_θ − z_{θ_j}) · nᵀ(I − M(θ_j))⁻¹ m = 1`, solved for θ in closed form
/// up to the monotone scalar `z_θ`. When the noise barely raises ρ(T)
/// above ρ(T₀) (regular6-1000: by 6.5e-9) the root sits deep in the pole,
/// which the pole-step search walked to at eight e-folds an evaluation; the
/// secular step lands there from one evaluation. It only proposes where to
/// evaluate next: every bracket end is still a verified evaluation.
///
/// With `m > 1` inputs the mode's term is `(m nᵀ) ⊗ Z_θ` on the noise
/// coordinates `(group, pair)`, with the `q × q` block
/// `Z_θ[(r,s),(p,q)] = κ_θ[(r,p),(s,q)] + κ_θ[(r,q),(s,p)]` (`p ≠ q`; the
/// mode's kernel block `κ` of [`super::multi_input`]); the secular equation
/// is then `det(I_q − (Z_θ − Z_θj) S) = 0` with the `q × q` matrix
/// `S = (nᵀ ⊗ I)(I − M(θ_j))⁻¹(m ⊗ I)`: the θ nearest `θ_j`, on the side
/// where `ρ(M(θ_j))` says the root lies, at which the largest real
/// eigenvalue of `(Z_θ − Z_θj) S` reaches 1, found by a geometric scan in
/// `ln(θ − ρ(T₀))` and bisection.
#[derive(Debug, Clone)]
pub struct Pole {
    /// `F_{k*}` row-major.
    f: Vec<f64>,
    m: Vec<f64>,
    n: Vec<f64>,
    /// ρ(T₀).
    r0: f64,
}

impl Pole {
    /// None: several inputs, not the modal path, or a repeated slowest
    /// eigenvalue (the pole term is then not of rank one).
    pub fn of(model: &MomentModel, structure: &Structure, slowest: f64, r0: f64) -> Option<Pole> {
        let Structure::Modal { lambda, u, .. } = structure else {
            return None;
        };
        if r0.is_nan() || r0 <= 0.0 {
            return None;
        }
        let k = lambda.iter().position(|&l| l == slowest)?;
        let scale = lambda.iter().fold(0.0f64, |a, &l| a.max(l.abs()));
        if lambda
            .iter()
            .enumerate()
            .any(|(j, &l)| j != k && (l - slowest).abs() <= 1e-8 * scale)
        {
            return None;
        }
        let col = |i: usize| u[(i, k)];
        let dot = |v: &[(usize, f64)]| v.iter().map(|&(i, c)| c * col(i)).sum::<f64>();
        let mut m = vec![0.0; model.groups.len()];
        for t in &model.terms {
            let q = dot(&t.v);
            m[t.group] += t.w * q * q;
        }
        let n: Vec<f64> = model
            .groups
            .iter()
            .map(|g| {
                let q = dot(g);
                q * q
            })
            .collect();
        let loop_k = model.closed_loop(slowest);
        let nn = model.n;
        let f = (0..nn * nn).map(|i| loop_k[(i / nn, i % nn)]).collect();
        Some(Pole { f, m, n, r0 })
    }

    fn z(&self, model: &MomentModel, theta: f64, work: &mut Vec<f64>) -> f64 {
        kernel_entry(&self.f, &self.f, &model.b, &model.k, theta, work)
    }

    /// `Z_θ` (`q × q`, row-major) of several inputs (type docs).
    fn z_block(&self, model: &MomentModel, theta: f64, work: &mut Vec<f64>) -> Option<Vec<f64>> {
        let m = model.m;
        let m2 = m * m;
        let kappa = super::multi_input::kernel_block(model, &self.f, &self.f, theta, work)?;
        let pr = pairs(m);
        let q = pr.len();
        let mut z = vec![0.0; q * q];
        for (i, &(r, s)) in pr.iter().enumerate() {
            for (j, &(p, qq)) in pr.iter().enumerate() {
                let mut v = kappa[(r * m + p) * m2 + s * m + qq];
                if p != qq {
                    v += kappa[(r * m + qq) * m2 + s * m + p];
                }
                z[i * q + j] = v;
            }
        }
        Some(z)
    }

    /// The root of the secular equation from `M(θ_j)` (`mj`, at `θ_j`, with
    /// Perron root `rho_j`), if it has one above ρ(T₀).
    pub fn step(&self, model: &MomentModel, theta_j: f64, rho_j: f64, mj: &Matrix) -> Option<f64> {
        if model.m > 1 {
            return self.step_multi(model, theta_j, rho_j, mj);
        }
        let g = mj.nrows();
        if g != self.m.len() {
            return None;
        }
        let y = shifted_solve(mj, Matrix::from_fn(g, 1, |i, _| self.m[i]));
        let beta: f64 = (0..g).map(|i| self.n[i] * y[(i, 0)]).sum();
        let mut work = Vec::new();
        let zj = self.z(model, theta_j, &mut work);
        let target = zj + 1.0 / beta;
        if !(beta.is_finite() && beta != 0.0 && target.is_finite() && target > 0.0 && zj.is_finite()) {
            return None;
        }
        // z_θ decreases from +∞ (θ → ρ(T₀)⁺) to 0: bisect in ln(θ − ρ(T₀)).
        let (a, b) = ((1e-15 * self.r0).ln(), (1e3 * self.r0.max(theta_j)).ln());
        let at = |x: f64, w: &mut Vec<f64>| self.z(model, self.r0 + x.exp(), w);
        if !(at(a, &mut work) > target && at(b, &mut work) < target) {
            return None;
        }
        self.bisect(a, b, |c| Some(at(c, &mut work) > target))
    }

    /// Bisection in `x = ln(θ − ρ(T₀))` between `a` and `b` (either order)
    /// to 1e-13, `a_side(x)` telling whether `x` is on `a`'s side of the
    /// root; θ at the last midpoint (None where `a_side` has no answer).
    fn bisect(&self, mut a: f64, mut b: f64, mut a_side: impl FnMut(f64) -> Option<bool>) -> Option<f64> {
        for _ in 0..200 {
            let c = 0.5 * (a + b);
            if a_side(c)? {
                a = c;
            } else {
                b = c;
            }
            if (b - a).abs() <= 1e-13 {
                break;
            }
        }
        Some(self.r0 + (0.5 * (a + b)).exp())
    }

    /// [`Pole::step`] for `m > 1` inputs (type docs).
    fn step_multi(&self, model: &MomentModel, theta_j: f64, rho_j: f64, mj: &Matrix) -> Option<f64> {
        let q = model.block();
        let groups = self.m.len();
        let gq = mj.nrows();
        if gq != groups * q || !rho_j.is_finite() || rho_j == 1.0 {
            return None;
        }
        let rhs = Matrix::from_fn(gq, q, |row, c| if row % q == c { self.m[row / q] } else { 0.0 });
        let y = shifted_solve(mj, rhs);
        let sm = Matrix::from_fn(q, q, |i, c| {
            (0..groups).map(|g| self.n[g] * y[(g * q + i, c)]).sum()
        });
        let mut work = Vec::new();
        let zj = self.z_block(model, theta_j, &mut work)?;
        // f(x) = 1 − the largest real eigenvalue of (Z_θ − Z_θj) S at
        // θ = ρ(T₀) + eˣ: 1 at θ_j, 0 where I − M(θ) first turns singular
        // (det(I − (Z_θ − Z_θj) S) itself can touch 0 and turn back
        // between two scan points: a complex pair of slowest poles).
        let f = |x: f64, work: &mut Vec<f64>| -> Option<f64> {
            let z = self.z_block(model, self.r0 + x.exp(), work)?;
            let a = Matrix::from_fn(q, q, |i, c| {
                (0..q).map(|t| (z[i * q + t] - zj[i * q + t]) * sm[(t, c)]).sum()
            });
            let top = crate::linalg::eigenvalues(a.as_ref())
                .iter()
                .filter(|e| e.im.abs() <= 1e-9 * e.re.abs().max(1e-300))
                .map(|e| e.re)
                .fold(f64::NEG_INFINITY, f64::max);
            let v = if top == f64::NEG_INFINITY { 1.0 } else { 1.0 - top };
            v.is_finite().then_some(v)
        };
        let xj = (theta_j - self.r0).ln();
        let (x_min, x_max) = ((1e-15 * self.r0).ln(), (1e3 * self.r0.max(theta_j)).ln());
        // Toward the pole when ρ(M(θ_j)) < 1, away from it otherwise.
        let dir = if rho_j < 1.0 { -1.0 } else { 1.0 };
        let (mut near, mut f_near) = (xj, 1.0f64);
        let mut delta = 1e-3;
        let far = loop {
            let x = xj + dir * delta;
            if x < x_min || x > x_max {
                return None;
            }
            let fx = f(x, &mut work)?;
            if fx.signum() != f_near.signum() {
                break x;
            }
            (near, f_near) = (x, fx);
            delta *= 1.5;
        };
        self.bisect(near, far, |c| Some(f(c, &mut work)?.signum() == f_near.signum()))
    }
}

/// `(I − M)⁻¹ rhs` by LU with partial pivoting (for [`Pole`]'s steering:
/// unchecked).
fn shifted_solve(mj: &Matrix, rhs: Matrix) -> Matrix {
    let g = mj.nrows();
    let lu = Matrix::from_fn(g, g, |i, j| if i == j { 1.0 } else { 0.0 } - mj[(i, j)]).partial_piv_lu();
    faer::linalg::solvers::Solve::solve(&lu, rhs.as_ref())
}

/// Solves `Z − F_k Z F_lᵀ/θ = bbᵀ/θ` and returns `kᵀ Z k`.
fn kernel_entry(fk: &[f64], fl: &[f64], b: &[f64], k: &[f64], theta: f64, work: &mut Vec<f64>) -> f64 {
    let n = b.len();
    let rhs: Vec<f64> = (0..n * n).map(|i| b[i % n] * b[i / n]).collect();
    let Some(z) = stein_pair(fk, fl, &rhs, theta, work) else {
        return f64::INFINITY;
    };
    let mut out = 0.0;
    for c in 0..n {
        for r in 0..n {
            out += k[r] * z[c * n + r] * k[c];
        }
    }
    out
}

/// Solves `Z_j − F_k Z_j F_lᵀ/θ = C_j/θ` for the right-hand sides `C_j`
/// (`rhs` holds `vec(C_j)` column-major, `n²` numbers each, one after the
/// other) by Gaussian elimination with partial pivoting on the `n² × n²`
/// Kronecker system (`n ≤ 8`: at most 64 unknowns, where a general solver's
/// set-up would cost more than the elimination). `F_k`, `F_l` row-major.
/// None: singular (θ not above the pair's mean dynamics).
pub(super) fn stein_pair(
    fk: &[f64],
    fl: &[f64],
    rhs: &[f64],
    theta: f64,
    work: &mut Vec<f64>,
) -> Option<Vec<f64>> {
    let n = (fk.len() as f64).sqrt().round() as usize;
    let d = n * n;
    let nrhs = rhs.len() / d;
    // Unknown vec(Z) column-major: Z[r, c] at c·n + r. (F_l ⊗ F_k)[(c,r),(c',r')] = F_l[c,c'] F_k[r,r'].
    work.clear();
    work.resize(d * (d + nrhs), 0.0);
    let w = d + nrhs;
    for c in 0..n {
        for r in 0..n {
            let row = c * n + r;
            for c2 in 0..n {
                for r2 in 0..n {
                    let col = c2 * n + r2;
                    let v = -fl[c * n + c2] * fk[r * n + r2] / theta;
                    work[row * w + col] = v + if row == col { 1.0 } else { 0.0 };
                }
            }
            for j in 0..nrhs {
                work[row * w + d + j] = rhs[j * d + row] / theta;
            }
        }
    }
    for p in 0..d {
        let (mut piv, mut big) = (p, work[p * w + p].abs());
        for r in p + 1..d {
            let v = work[r * w + p].abs();
            if v > big {
                (piv, big) = (r, v);
            }
        }
        if big == 0.0 {
            return None;
        }
        if piv != p {
            for c in 0..w {
                work.swap(p * w + c, piv * w + c);
            }
        }
        let inv = 1.0 / work[p * w + p];
        for r in p + 1..d {
            let f = work[r * w + p] * inv;
            if f != 0.0 {
                for c in p..w {
                    work[r * w + c] -= f * work[p * w + c];
                }
            }
        }
    }
    let mut z = vec![0.0; d * nrhs];
    for j in 0..nrhs {
        let zj = &mut z[j * d..(j + 1) * d];
        for p in (0..d).rev() {
            let mut v = work[p * w + d + j];
            for c in p + 1..d {
                v -= work[p * w + c] * zj[c];
            }
            zj[p] = v / work[p * w + p];
        }
    }
    Some(z)
}

/// The pivoted-Cholesky factor `G` (modes × rank) of the kernel matrix
/// `z_θ(k, l)`, to relative accuracy `tol` on its diagonal.
fn kernel_factor(model: &MomentModel, lambda: &[f64], theta: f64, tol: f64) -> Option<Vec<Vec<f64>>> {
    let n = model.n;
    let f: Vec<Vec<f64>> = lambda
        .iter()
        .map(|&l| {
            let m = model.closed_loop(l);
            (0..n * n).map(|i| m[(i / n, i % n)]).collect()
        })
        .collect();
    let modes = lambda.len();
    let diag: Vec<f64> = (0..modes)
        .into_par_iter()
        .map_init(Vec::new, |w, j| {
            kernel_entry(&f[j], &f[j], &model.b, &model.k, theta, w)
        })
        .collect();
    if diag.iter().any(|d| !d.is_finite()) {
        return None;
    }
    let diag: Vec<f64> = diag.into_iter().map(|d| d.max(0.0)).collect();
    pivoted_cholesky(diag, tol, |p| {
        Some(
            (0..modes)
                .into_par_iter()
                .map_init(Vec::new, |w, j| {
                    kernel_entry(&f[j], &f[p], &model.b, &model.k, theta, w)
                })
                .collect(),
        )
    })
}

/// Pivoted Cholesky of a positive semidefinite matrix given by its
/// diagonal and a column function: factor columns `g_r` with
/// `Σ_r g_r g_rᵀ` matching it to relative accuracy `tol` on the diagonal
/// (largest residual pivot first). None when a column is not available.
pub(super) fn pivoted_cholesky(
    diag: Vec<f64>,
    tol: f64,
    mut column: impl FnMut(usize) -> Option<Vec<f64>>,
) -> Option<Vec<Vec<f64>>> {
    let dim = diag.len();
    let top = diag.iter().copied().fold(0.0, f64::max);
    let mut res = diag;
    let mut cols: Vec<Vec<f64>> = Vec::new();
    while cols.len() < dim {
        let (p, rp) = res
            .iter()
            .copied()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        if rp <= tol * top || rp <= 0.0 {
            break;
        }
        let col = column(p)?;
        let s = rp.sqrt();
        let g: Vec<f64> = (0..dim)
            .map(|j| {
                let mut v = col[j];
                for c in &cols {
                    v -= c[j] * c[p];
                }
                v / s
            })
            .collect();
        for j in 0..dim {
            res[j] -= g[j] * g[j];
        }
        res[p] = 0.0;
        cols.push(g);
    }
    Some(cols)
}

/// `M[h, g] += w (vᵀ H u_g)²` for every term (row `h` its group) and group
/// `g`, over the ranks `H = H_r` of the modal path, into row-major buffers
/// added into `M` once at the end.
///
/// With `Z[a, g] = (H u_g)_a` (`H` symmetric, so its column `a` is read
/// contiguously), a term's values are `q = Σ_a v_a Z[a, ·]`, a combination
/// of a few rows, and `M[h, ·] += w q²`: vector operations over `g`. The
/// groups are taken in blocks of [`GROUP_BLOCK`], `Z` stored block by block,
/// so that the rows a block needs (`agents × GROUP_BLOCK` values, 1 MB for
/// 1000 agents) stay in the L2 cache while every term passes over them.
/// (A walk over every term's own small vector for every group took a third
/// of the time of the regular6-1000 analysis, unblocked rows of `Z` were
/// memory-bound.)
struct Accumulator {
    /// Terms of row `h`: `order[row_start[h]..row_start[h + 1]]`.
    row_start: Vec<usize>,
    order: Vec<usize>,
    /// `u_g` of every group in flat arrays: `u_idx/u_coef[u_start[g]..u_start[g + 1]]`.
    u_start: Vec<usize>,
    u_idx: Vec<usize>,
    u_coef: Vec<f64>,
    z: Vec<f64>,
    m1: Vec<f64>,
    m2: Vec<f64>,
}

/// The terms of one row of `M` over one block of groups: `q = Σ_a v_a
/// Z[a, ·]`, then `r += w q²` (`r2` for power-2 terms, when present).
/// Element by element, so any vector width gives the same bits.
#[inline(always)]
fn row_terms(
    model: &MomentModel,
    terms: &[usize],
    zb: &[f64],
    len: usize,
    r1: &mut [f64],
    r2: &mut [f64],
    q: &mut [f64],
) {
    for &ti in terms {
        let t = &model.terms[ti];
        q.iter_mut().for_each(|x| *x = 0.0);
        for &(a, va) in &t.v {
            for (qg, zg) in q.iter_mut().zip(&zb[a * len..(a + 1) * len]) {
                *qg += va * zg;
            }
        }
        let target = if t.power == 1 {
            &mut *r1
        } else if !r2.is_empty() {
            &mut *r2
        } else {
            continue;
        };
        for (mg, qg) in target.iter_mut().zip(q.iter()) {
            *mg += t.w * qg * qg;
        }
    }
}

/// [`row_terms`] compiled for AVX-512F (8 groups per instruction).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn row_terms_avx512(
    model: &MomentModel,
    terms: &[usize],
    zb: &[f64],
    len: usize,
    r1: &mut [f64],
    r2: &mut [f64],
    q: &mut [f64],
) {
    row_terms(model, terms, zb, len, r1, r2, q);
}

fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Groups per block of [`Accumulator`].
const GROUP_BLOCK: usize = 128;

impl Accumulator {
    fn new(model: &MomentModel, has_m2: bool) -> Self {
        let (g, na) = (model.groups.len(), model.agents);
        let mut row_start = vec![0usize; g + 1];
        for t in &model.terms {
            row_start[t.group + 1] += 1;
        }
        for h in 0..g {
            row_start[h + 1] += row_start[h];
        }
        let mut fill = row_start.clone();
        let mut order = vec![0usize; model.terms.len()];
        for (i, t) in model.terms.iter().enumerate() {
            order[fill[t.group]] = i;
            fill[t.group] += 1;
        }
        let mut u_start = vec![0];
        let (mut u_idx, mut u_coef) = (Vec::new(), Vec::new());
        for u in &model.groups {
            for &(b, ub) in u {
                u_idx.push(b);
                u_coef.push(ub);
            }
            u_start.push(u_idx.len());
        }
        Accumulator {
            row_start,
            order,
            u_start,
            u_idx,
            u_coef,
            z: vec![0.0; na * g],
            m1: vec![0.0; g * g],
            m2: vec![0.0; if has_m2 { g * g } else { 0 }],
        }
    }

    fn add(&mut self, model: &MomentModel, h: &Matrix) {
        let groups = model.groups.len();
        let na = model.agents;
        let Accumulator {
            row_start,
            order,
            u_start,
            u_idx,
            u_coef,
            z,
            m1,
            m2,
        } = self;
        // Z block by block: block `k` holds `Z[a, kB..kB + len]` for every a.
        z.par_chunks_mut(GROUP_BLOCK * na)
            .enumerate()
            .for_each(|(k, zb)| {
                let g0 = k * GROUP_BLOCK;
                let len = GROUP_BLOCK.min(groups - g0);
                for a in 0..na {
                    let col = h.col(a).try_as_col_major().expect("contiguous").as_slice();
                    for (gi, zg) in zb[a * len..(a + 1) * len].iter_mut().enumerate() {
                        let g = g0 + gi;
                        let mut v = 0.0;
                        for e in u_start[g]..u_start[g + 1] {
                            v += u_coef[e] * col[u_idx[e]];
                        }
                        *zg = v;
                    }
                }
            });
        let z = &*z;
        let has_m2 = !m2.is_empty();
        let avx512 = has_avx512();
        for k in 0..groups.div_ceil(GROUP_BLOCK) {
            let g0 = k * GROUP_BLOCK;
            let len = GROUP_BLOCK.min(groups - g0);
            let zb = &z[g0 * na..g0 * na + len * na];
            let row = |hh: usize, r1: &mut [f64], r2: &mut [f64], q: &mut [f64; GROUP_BLOCK]| {
                let terms = &order[row_start[hh]..row_start[hh + 1]];
                let (r1, r2) = (
                    &mut r1[g0..g0 + len],
                    if has_m2 { &mut r2[g0..g0 + len] } else { r2 },
                );
                #[cfg(target_arch = "x86_64")]
                if avx512 {
                    // SAFETY: the processor has AVX-512F (checked at run time).
                    unsafe { row_terms_avx512(model, terms, zb, len, r1, r2, &mut q[..len]) };
                    return;
                }
                let _ = avx512;
                row_terms(model, terms, zb, len, r1, r2, &mut q[..len]);
            };
            if has_m2 {
                m1.par_chunks_mut(groups)
                    .zip(m2.par_chunks_mut(groups))
                    .enumerate()
                    .for_each_init(|| [0.0; GROUP_BLOCK], |q, (hh, (r1, r2))| row(hh, r1, r2, q));
            } else {
                m1.par_chunks_mut(groups)
                    .enumerate()
                    .for_each_init(|| [0.0; GROUP_BLOCK], |q, (hh, r1)| row(hh, r1, &mut [], q));
            }
        }
    }

    fn finish(self, red: &mut Reduced) {
        let add = |m: &mut Matrix, rows: &[f64]| {
            let g = m.nrows();
            if g == 0 {
                return;
            }
            for (hh, row) in rows.chunks_exact(g).enumerate() {
                for (gg, v) in row.iter().enumerate() {
                    m[(hh, gg)] += v;
                }
            }
        };
        add(&mut red.m1, &self.m1);
        // `m2` is allocated exactly when `red.has_m2` (`Accumulator::new`).
        add(&mut red.m2, &self.m2);
    }
}

/// `h = U diag(g) Uᵀ` (`U` agents × modes). Symmetric: the lower triangle
/// by a triangular product (half the work), then mirrored.
pub(super) fn modal_product(u: &Matrix, g: impl Fn(usize) -> f64, h: &mut Matrix) {
    let na = u.nrows();
    let ug = Matrix::from_fn(na, u.ncols(), |i, k| u[(i, k)] * g(k));
    faer::linalg::matmul::triangular::matmul(
        h.as_mut(),
        BlockStructure::TriangularLower,
        Accum::Replace,
        ug.as_ref(),
        BlockStructure::Rectangular,
        u.transpose(),
        BlockStructure::Rectangular,
        1.0,
        Par::rayon(0),
    );
    for j in 1..na {
        for i in 0..j {
            h[(i, j)] = h[(j, i)];
        }
    }
}

/// `M(θ)` for `θ > ρ(T₀)`; `None` when θ is not above the mean dynamics'
/// radius (a Stein equation is singular or the sums do not converge).
pub fn reduced(model: &MomentModel, structure: &Structure, theta: f64) -> Option<Reduced> {
    let g = model.groups.len() * model.block();
    let has_m2 = model.terms.iter().any(|t| t.power == 2 && t.w > 0.0);
    // M₂ is allocated only when some term has power 2 (then 0 × 0).
    let g2 = if has_m2 { g } else { 0 };
    let mut red = Reduced {
        m1: Matrix::zeros(g, g),
        m2: Matrix::zeros(g2, g2),
        has_m2,
    };
    match structure {
        Structure::Modal { lambda, u, loops } if model.m > 1 => {
            super::multi_input::modal(model, lambda, u, loops, theta, &mut red)?;
        }
        Structure::Modal { lambda, u, .. } => {
            let factor = kernel_factor(model, lambda, theta, 1e-15)?;
            let na = model.agents;
            let mut h = Matrix::zeros(na, na);
            let mut acc = Accumulator::new(model, red.has_m2);
            for gcol in &factor {
                modal_product(u, |k| gcol[k], &mut h);
                acc.add(model, &h);
            }
            acc.finish(&mut red);
        }
        Structure::Markov => {
            // The time-domain sums cost O(steps · nnz) and keep every exact
            // zero of a block-triangular closed loop; doubling costs
            // O((N·n)³) per group but only log₂(steps) products, so it takes
            // over when the sums converge slowly (θ near ρ(T₀)).
            let d = (model.agents * model.n) as f64;
            let doubling_cost = d * d * d * (model.groups.len() * model.block()) as f64 * 60.0;
            let affordable = doubling_cost <= 3e9;
            let budget = if affordable { doubling_cost.min(4e8) } else { 4e8 };
            if markov(model, theta, &mut red, budget).is_none() {
                if !affordable {
                    return None;
                }
                red.m1 = Matrix::zeros(g, g);
                red.m2 = Matrix::zeros(g2, g2);
                doubling(model, theta, &mut red)?
            }
        }
    }
    Some(red)
}

/// `(ΠĀ) X` for a block of state vectors (columns of `x`, each `N·n`).
pub fn apply_closed_loop(model: &MomentModel, x: &Matrix) -> Matrix {
    apply_abar(model, x, model.projected)
}

/// `Ā X`, projected by Π when `project`.
pub fn apply_abar(model: &MomentModel, x: &Matrix, project_out: bool) -> Matrix {
    let (na, n, m) = (model.agents, model.n, model.m);
    let cols = x.ncols();
    let mut out = Matrix::zeros(na * n, cols);
    let mut lk = vec![0.0; m];
    for c in 0..cols {
        let xc = x.col(c);
        // K x_j per agent (agent-major, m per agent).
        let kx: Vec<f64> = (0..na * m)
            .map(|jp| {
                let (j, p) = (jp / m, jp % m);
                (0..n).map(|s| model.k[p * n + s] * xc[j * n + s]).sum()
            })
            .collect();
        let out_c = out
            .col_mut(c)
            .try_as_col_major_mut()
            .expect("a column of a Mat is contiguous");
        step_agents(
            model,
            xc.try_as_col_major().expect("contiguous").as_slice(),
            &kx,
            1.0,
            &mut lk,
            out_c.as_slice_mut(),
        );
        if project_out {
            project(&mut out, c, na, n);
        }
    }
    out
}

/// `out_i = (A x_i + α B Σ_j L_ij (Kx)_j)·scale` for every agent `i`: one
/// step of the mean closed loop `Ā` on a state vector `x` (agent-major, `n`
/// per agent) with `kx = Kx` (agent-major, `m` per agent); `lk` is scratch
/// of length `m`.
fn step_agents(model: &MomentModel, x: &[f64], kx: &[f64], scale: f64, lk: &mut [f64], out: &mut [f64]) {
    let (na, n, m) = (model.agents, model.n, model.m);
    for i in 0..na {
        for (p, lp) in lk.iter_mut().enumerate() {
            *lp = model.laplacian[i].iter().map(|&(j, v)| v * kx[j * m + p]).sum();
        }
        for r in 0..n {
            let mut v = if m == 1 {
                model.alpha * model.b[r] * lk[0]
            } else {
                model.alpha * (0..m).map(|p| model.b[p * n + r] * lk[p]).sum::<f64>()
            };
            for s in 0..n {
                v += model.a[(r, s)] * x[i * n + s];
            }
            out[i * n + r] = v * scale;
        }
    }
}

/// Applies Π to column `c` of `m` in place.
pub fn project(m: &mut Matrix, c: usize, na: usize, n: usize) {
    let col = m
        .col_mut(c)
        .try_as_col_major_mut()
        .expect("a column of a Mat is contiguous");
    project_slice(col.as_slice_mut(), na, n);
}

/// The Stein equations `X − ÂXÂᵀ/θ = Y/θ` (`Â = ΠĀ`) solved by Smith
/// doubling (`X ← X + PXPᵀ`, `P ← P²`, `P₀ = Â/√θ`), one per noise
/// coordinate: `Y = q_g q_gᵀ` with `q_g = Π(u_g ⊗ b)` for `m = 1`;
/// `Y = Q_p Q_qᵀ + Q_q Q_pᵀ` (`Q_p Q_pᵀ` for `p = q`, `Q_p = Π(u_g ⊗ b_p)`)
/// for the coordinate `(p, q)` of group `g` otherwise. Exact for any θ
/// above ρ(T₀) in `log₂` of the number of steps the sums would need.
fn doubling(model: &MomentModel, theta: f64, red: &mut Reduced) -> Option<()> {
    let (na, n, m) = (model.agents, model.n, model.m);
    let d = na * n;
    let pairs = pairs(m);
    let qd = pairs.len();
    let a_hat = crate::linalg::scale(
        apply_closed_loop(model, &Matrix::identity(d, d)).as_ref(),
        theta.sqrt().recip(),
    );
    // Powers P_k = Â^{2^k}/θ^{2^{k−1}}, shared by every group.
    let mut powers = vec![a_hat];
    let mut core = vec![0.0; m * m];
    for (gi, u) in model.groups.iter().enumerate() {
        let qs: Vec<Matrix> = (0..m)
            .map(|p| {
                let mut q = Matrix::zeros(d, 1);
                for &(a, ua) in u {
                    for r in 0..n {
                        q[(a * n + r, 0)] += ua * model.b[p * n + r];
                    }
                }
                if model.projected {
                    project(&mut q, 0, na, n);
                }
                q
            })
            .collect();
        for (j, &(p, pp)) in pairs.iter().enumerate() {
            let mut y = &qs[p] * qs[pp].transpose();
            if p != pp {
                y += &qs[pp] * qs[p].transpose();
            }
            let mut x = crate::linalg::scale(y.as_ref(), 1.0 / theta);
            let mut k = 0;
            loop {
                if k == powers.len() {
                    let last = &powers[k - 1];
                    let next = last * last;
                    if !crate::linalg::max_abs(next.as_ref()).is_finite() {
                        return None;
                    }
                    powers.push(next);
                }
                let p = &powers[k];
                let inc = p * (&x * p.transpose());
                let big = crate::linalg::max_abs(inc.as_ref());
                x += &inc;
                let size = crate::linalg::max_abs(x.as_ref());
                if !size.is_finite() || k > 64 {
                    return None;
                }
                k += 1;
                if big <= 1e-17 * size {
                    break;
                }
            }
            for t in &model.terms {
                // (v ⊗ K) X (v ⊗ K)ᵀ, m × m.
                for r in 0..m {
                    for rr in 0..m {
                        let mut s = 0.0;
                        for &(a, va) in &t.v {
                            for &(b2, vb) in &t.v {
                                let mut q2 = 0.0;
                                for c1 in 0..n {
                                    for c2 in 0..n {
                                        q2 += model.k[r * n + c1]
                                            * x[(a * n + c1, b2 * n + c2)]
                                            * model.k[rr * n + c2];
                                    }
                                }
                                s += va * vb * q2;
                            }
                        }
                        core[r * m + rr] = s;
                    }
                }
                let mat = if t.power == 1 { &mut red.m1 } else { &mut red.m2 };
                for (i, &(r, rr)) in pairs.iter().enumerate() {
                    mat[(t.group * qd + i, gi * qd + j)] += t.w * core[r * m + rr];
                }
            }
        }
    }
    Some(())
}

/// The pairs `(p, q)`, `p ≤ q`, of the upper triangle of an `m × m`
/// symmetric matrix in the order of the noise coordinates: a group's block
/// of `M` is indexed `g·q + pair`.
pub fn pairs(m: usize) -> Vec<(usize, usize)> {
    (0..m).flat_map(|p| (p..m).map(move |q| (p, q))).collect()
}

/// Adds `scale · (W ↦ a W aᵀ)` in the coordinates of [`pairs`] to the block
/// `(h, g)` of `mat` (`a` is `m × m`, row-major): the coefficient of
/// `W[p, q]` (and `W[q, p]`) in `(a W aᵀ)[r, s]` is
/// `a[r, p] a[s, q] + a[r, q] a[s, p]` for `p ≠ q`, `a[r, p] a[s, p]` for
/// `p = q`. For `m = 1`: `scale · a²`. Returns the largest added magnitude.
pub fn add_congruence(
    mat: &mut Matrix,
    pairs: &[(usize, usize)],
    m: usize,
    h: usize,
    g: usize,
    a: &[f64],
    scale: f64,
) -> f64 {
    let q = pairs.len();
    let mut big = 0.0f64;
    for (j, &(p, pp)) in pairs.iter().enumerate() {
        let col = g * q + j;
        for (i, &(r, rr)) in pairs.iter().enumerate() {
            let mut c = scale * a[r * m + p] * a[rr * m + pp];
            if p != pp {
                c += scale * a[r * m + pp] * a[rr * m + p];
            }
            big = big.max(c.abs());
            mat[(h * q + i, col)] += c;
        }
    }
    big
}

/// The time-domain sums `M[h, g] = Σ_c∈h w_c Σ_t θ^{−(t+1)} a_t W_g a_tᵀ`
/// with `a_t = (v_c ⊗ K)(ΠĀ)ᵗΠ(u_g ⊗ B)` (`m × m`; for `m = 1` the square
/// of a number). Every term maps the PSD cone into itself, so a partial sum
/// is a lower bound of `M` in the cone order (entrywise for `m = 1`); the
/// sums stop when the last 30 steps each added less than 1e-18 of the
/// largest entry.
fn markov(model: &MomentModel, theta: f64, red: &mut Reduced, budget: f64) -> Option<()> {
    let (na, n, m) = (model.agents, model.n, model.m);
    let g = model.groups.len();
    let dim = na * n;
    let cols = g * m;
    let pairs = pairs(m);
    // Column gi·m + p of q at (gi·m + p)·dim: the state
    // (ΠĀ/√θ)ᵗ Π(u_g ⊗ b_p).
    let mut q = vec![0.0; dim * cols];
    for (gi, u) in model.groups.iter().enumerate() {
        for p in 0..m {
            let col = &mut q[(gi * m + p) * dim..(gi * m + p + 1) * dim];
            for &(a, ua) in u {
                for r in 0..n {
                    col[a * n + r] += ua * model.b[p * n + r];
                }
            }
            if model.projected {
                project_slice(col, na, n);
            }
        }
    }
    let mut next = vec![0.0; dim * cols];
    // K x_j of the m columns of a group: kq[p·na·m + j·m + r].
    let mut kq = vec![0.0; na * m * m];
    let mut a = vec![0.0; m * m];
    let mut lk = vec![0.0; m];
    let weight = 1.0 / theta;
    let scale = theta.sqrt().recip();
    let mut quiet = 0;
    let mut total = 0.0f64;
    // A work budget of `budget` operations per evaluation (at most 4e8):
    // the sums need about 40/(1 − ρ(T₀)/θ) steps, so θ within ~1e-4 of
    // ρ(T₀) is out of reach (doubling, or an open bracket).
    let nnz: usize = model.laplacian.iter().map(Vec::len).sum::<usize>() + na;
    let vlen: usize = model.terms.iter().map(|t| t.v.len()).sum();
    let per_step = g * m * m * (vlen * 2 + model.terms.len() * 3 * m + nnz * 2 + dim * (n + 2)) + 1;
    let max_steps = ((budget / per_step as f64) as usize).max(2_000);
    for _ in 0..max_steps {
        let mut step_max = 0.0f64;
        for gi in 0..g {
            for p in 0..m {
                let col = &q[(gi * m + p) * dim..(gi * m + p + 1) * dim];
                for j in 0..na {
                    for r in 0..m {
                        kq[p * na * m + j * m + r] =
                            (0..n).map(|s| model.k[r * n + s] * col[j * n + s]).sum();
                    }
                }
            }
            for t in &model.terms {
                for r in 0..m {
                    for p in 0..m {
                        a[r * m + p] = t.v.iter().map(|&(ag, va)| va * kq[p * na * m + ag * m + r]).sum();
                    }
                }
                let mat = if t.power == 1 { &mut red.m1 } else { &mut red.m2 };
                let v = add_congruence(mat, &pairs, m, t.group, gi, &a, weight * t.w);
                step_max = step_max.max(v);
                let qd = pairs.len();
                for (i, &(r, rr)) in pairs.iter().enumerate() {
                    if r == rr {
                        total = total.max(mat[(t.group * qd + i, gi * qd + i)].abs());
                    }
                }
            }
            // q ← ΠĀq/√θ keeps the weight θ^{−(t+1)} inside q (no overflow).
            for p in 0..m {
                let col = &q[(gi * m + p) * dim..(gi * m + p + 1) * dim];
                let kp = &kq[p * na * m..(p + 1) * na * m];
                let out = &mut next[(gi * m + p) * dim..(gi * m + p + 1) * dim];
                step_agents(model, col, kp, scale, &mut lk, out);
                if model.projected {
                    project_slice(out, na, n);
                }
            }
        }
        if !total.is_finite() {
            return None;
        }
        if step_max <= 1e-18 * total {
            quiet += 1;
            if quiet >= 30 {
                return Some(());
            }
        } else {
            quiet = 0;
        }
        std::mem::swap(&mut q, &mut next);
    }
    None
}

/// Applies Π to one state vector (agents × n, agent-major) in place.
fn project_slice(x: &mut [f64], na: usize, n: usize) {
    for r in 0..n {
        let mean = (0..na).map(|i| x[i * n + r]).sum::<f64>() / na as f64;
        for i in 0..na {
            x[i * n + r] -= mean;
        }
    }
}
