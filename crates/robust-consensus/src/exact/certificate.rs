//! Certificates of the exact verdict that anyone can check, and their
//! checker.
//!
//! # What is certified
//!
//! The disagreement is written `e_i = x_i − x_r` (`i ≠ r`, `d = (N − 1)·n`
//! numbers) for a reference agent `r`: the quotient of the state space by
//! the consensus subspace, so `T` on `e` has the spectrum of the projected
//! operator of the module docs of [`super`]. With
//! `Ā = I ⊗ A + α L_μ ⊗ BK` and the noise terms `A_c = √w_c (u_c v_cᵀ) ⊗ BK`
//! of the table there, in `e`: `Â = SĀE`, `A_c = U_c V_cᵀ` with
//! `U_c = S(u_c ⊗ B)`, `V_c = E(v_c ⊗ Kᵀ)` (`S` takes differences to agent
//! `r`, `E` drops agent `r`; `v_c·1 = 0`, so `E` loses nothing), and
//!
//! `T(X) = Â X Âᵀ + Σ_c w_c U_c (V_cᵀ X V_c) U_cᵀ`.
//!
//! * **lyapunov**: a symmetric `X ≻ 0` with `X − T(X) ≻ 0`. Then
//!   `T(X) ≺ X` and `ρ(T) < 1`: mean-square consensus. Built as
//!   `X = (I − T)⁻¹(I)`, so `X − T(X) = I` up to rounding:
//!   `Z = (I − T₀)⁻¹I`, `W = (I − M(1))⁻¹ W(Z)` in the noise coordinates,
//!   `X = (I − T₀)⁻¹(I + Y(W))` (two dense Stein equations by doubling).
//! * **perron**: weights `w ≥ 0`, `w ≠ 0`, on the noise coordinates (the
//!   distinct `U`, listed with the file) with `M(1)w ≥ w`. The checker
//!   forms `Z_K = Σ_{t<2^K} T₀ᵗ(Y(w))` (a partial sum: every term is PSD, so
//!   it underestimates `(I − T₀)⁻¹Y(w)`) and tests `W(Z_K) ≥ w`; then
//!   `T(Z_K) ⪰ T₀(Z_K) + Y(w) = Z_{K+1} ⪰ Z_K ⪰ 0`, `Z_K ≠ 0`, so
//!   `Tʲ(Z_K) ⪰ Z_K` for all `j` and `ρ(T) ≥ 1`: no mean-square consensus.
//! * **mean-unstable**: `Â` has an eigenvalue of modulus at least 1 (dense
//!   eigenvalues: this one is as good as the eigenvalue solver).
//!
//! # How the checker bounds rounding
//!
//! Definiteness: the Cholesky factor `R̂` of `fl(S) − τI` in floating point
//! satisfies `R̂ᵀR̂ = fl(S) − τI + ΔH`, `‖ΔH‖₂ ≤ γ_{d+1}‖R̂‖_F²` (Higham,
//! *Accuracy and Stability of Numerical Algorithms*, Thm. 10.3); with the
//! error of forming `S` itself bounded by `‖E‖_F` (entrywise
//! `γ (|Â||X||Â|ᵀ + Σ w |U||V|ᵀ|X||V||U|ᵀ)`), success with
//! `τ > γ_{d+1}‖R̂‖_F² + ‖E‖_F` proves `λ_min(S) ≥ τ − γ_{d+1}‖R̂‖_F² − ‖E‖_F > 0`.
//! The checker shares no code with the analysis that found the
//! certificate: it builds `T` from the operator's parameters written in
//! the file.

use serde::{Deserialize, Serialize};

use super::model::{Coordinates, MomentModel};
use super::operator;
use crate::channel::Coupling;
use crate::graph::Topology;
use crate::linalg::Matrix;
use crate::scenario::Scenario;

/// The format tag of a certificate file.
pub const FORMAT: &str = "rcons-certificate/1";

/// The largest `d = (N − 1)·n` for which `rcons analyze` forms and checks
/// the full certificate by default (`--certificate` forms it at any size):
/// two dense Stein equations and a Cholesky factorisation, `O(d³)`.
pub const FULL_CHECK_DIMENSION: usize = 200;

/// The parameters of `T`, as a certificate file states them.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Operator {
    /// `A`, `n × n`, by rows.
    #[serde(rename = "A")]
    pub a: Vec<Vec<f64>>,
    /// `B`, `n × m`, by rows.
    #[serde(rename = "B")]
    pub b: Vec<Vec<f64>>,
    /// `K`, `m × n`, by rows.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// α (as applied; the links' means are separate).
    pub alpha: f64,
    /// `N`.
    pub agents: usize,
    /// The reference agent `r` of `e_i = x_i − x_r`, 1-based.
    pub reference: usize,
    /// Leader-follower: agent `r` (the leader) listens to nobody.
    pub leader: bool,
    /// `"independent"` or `"reciprocal"` (`Δ_ij = Δ_ji`).
    pub coupling: String,
    /// The directed links with their mean gain and variance.
    pub links: Vec<OperatorLink>,
    /// `σ̃_i²` of every agent's input channel.
    pub input_variance: Vec<f64>,
}

/// One directed link `i ← j` of an [`Operator`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorLink {
    /// The sending agent `j`, 1-based.
    pub from: usize,
    /// The receiving agent `i`, 1-based.
    pub to: usize,
    /// The mean gain `μ_ij`.
    pub mean: f64,
    /// `σ_ij²`.
    pub variance: f64,
}

/// One noise coordinate of a Perron certificate: where the noise enters
/// (`u`, sparse, over the `N − 1` reduced agents in order, 1-based) and its
/// weight.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weight {
    /// `(reduced agent, coefficient)` pairs.
    pub u: Vec<(usize, f64)>,
    /// Single-input agents: the weight `w ≥ 0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub w: Option<f64>,
    /// Multi-input agents: the weight, a symmetric `m × m` matrix `W`,
    /// zero or positive definite.
    #[serde(default, skip_serializing_if = "Option::is_none", rename = "W")]
    pub matrix: Option<Vec<Vec<f64>>>,
}

/// A certificate file (`rcons analyze --certificate FILE`, checked by
/// `rcons verify FILE`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CertificateFile {
    /// [`FORMAT`].
    pub format: String,
    /// `"lyapunov"`, `"perron"` or `"mean-unstable"`.
    pub kind: String,
    /// What the numbers are claimed to satisfy.
    pub statement: String,
    /// The operator.
    pub operator: Operator,
    /// lyapunov: `X`, `d × d`, in `e` (agent-major: entry `i·n + s`).
    #[serde(default, skip_serializing_if = "Option::is_none", rename = "X")]
    pub x: Option<Vec<Vec<f64>>>,
    /// perron: the weights `w`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<Weight>>,
    /// The margin found: lyapunov a lower bound of `λ_min(D⁻¹(X − T(X))D⁻¹)`,
    /// `D² = diag(X − T(X))`,
    /// perron `min (M(1)w)_h/w_h − 1`, mean-unstable `max|λ(Â)|² − 1`.
    pub margin: f64,
}

/// What the checker found.
#[derive(Debug, Clone, Serialize)]
pub struct Verification {
    /// Whether the certificate holds.
    pub holds: bool,
    /// The kind checked.
    pub kind: String,
    /// What was checked, with the numbers.
    pub statement: String,
    /// The verified margin (as [`CertificateFile::margin`]); negative or
    /// null when it does not hold.
    pub margin: Option<f64>,
}

/// Why a certificate file cannot be checked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CertificateError {
    /// A field is malformed.
    #[error("{field}: {reason}")]
    Field {
        /// The field, as in the file.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

pub(super) fn field(f: impl Into<String>, r: impl Into<String>) -> CertificateError {
    CertificateError::Field {
        field: f.into(),
        reason: r.into(),
    }
}

/// A sparse vector over agents.
pub(crate) type SparseVec = Vec<(usize, f64)>;

/// `T` in `e` as dense matrices, built from an [`Operator`].
pub(super) struct Dense {
    n: usize,
    pub(super) m: usize,
    pub(super) d: usize,
    /// `Â`.
    a_hat: Matrix,
    /// `Â`'s nonzero entries by rows (`(column, value)`), for
    /// `Dense::apply_value_into`.
    a_rows: Vec<SparseVec>,
    /// `B` and `K`.
    b: Matrix,
    k: Matrix,
    /// `(u_c, v_c, w_c)` over the reduced agents: `U_c = u_c ⊗ B`,
    /// `V_c = v_c ⊗ Kᵀ`.
    pub(super) terms: Vec<(SparseVec, SparseVec, f64)>,
    /// The terms grouped by equal `u_c` (the links into one agent share
    /// it): each group's distinct `u` once, with its terms' indices, so
    /// that `Dense::apply_value_into` adds one outer product per group
    /// (any number of inputs).
    u_groups: Vec<(SparseVec, Vec<usize>)>,
}

/// A certificate's symmetric `d × d` matrix `name` from its rows (the
/// lyapunov `X`, a switching tuple's `X[t]`).
pub(super) fn symmetric(rows: &[Vec<f64>], name: &str, d: usize) -> Result<Matrix, CertificateError> {
    let x = matrix(rows, name, d, d).map_err(|_| field(name, format!("must be {d} × {d} and finite")))?;
    if (0..d).any(|i| (0..i).any(|j| x[(i, j)] != x[(j, i)])) {
        return Err(field(name, "is not symmetric"));
    }
    Ok(x)
}

fn matrix(rows: &[Vec<f64>], name: &str, r: usize, c: usize) -> Result<Matrix, CertificateError> {
    if rows.len() != r || rows.iter().any(|row| row.len() != c) {
        return Err(field(format!("operator.{name}"), format!("must be {r} × {c}")));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(field(
            format!("operator.{name}"),
            "has an entry that is not finite",
        ));
    }
    Ok(Matrix::from_fn(r, c, |i, j| rows[i][j]))
}

/// The buffers of `Dense::apply_value_into` (`Z = XÂᵀ` and `Zᵀ`),
/// kept between applications.
pub struct Scratch {
    z: Matrix,
    w: Matrix,
}

impl Scratch {
    /// Buffers for `d × d` moments.
    pub fn new(d: usize) -> Scratch {
        Scratch {
            z: Matrix::zeros(d, d),
            w: Matrix::zeros(d, d),
        }
    }
}

/// One noise term `(u, v, w, order)` in full coordinates (module docs of
/// [`super`]: the table), `order` the power of a common variance scale in
/// `w` (2 for the input × link terms, 1 for the others).
pub(crate) type NoiseTerm = (SparseVec, SparseVec, f64, u32);

/// `L_μ` (dense, full coordinates; the leader's row zero) and the noise
/// terms of `op` with a positive weight, in full coordinates. `op` is
/// validated ([`Dense::of`]).
pub(crate) fn full_terms(op: &Operator, reciprocal: bool) -> (Matrix, Vec<NoiseTerm>) {
    let na = op.agents;
    let r = op.reference - 1;
    let listens = |i: usize| !(op.leader && i == r);
    // L_μ (full, dense).
    let mut l = Matrix::zeros(na, na);
    for link in &op.links {
        let (i, j) = (link.to - 1, link.from - 1);
        if listens(i) {
            l[(i, i)] += link.mean;
            l[(i, j)] -= link.mean;
        }
    }
    // Noise terms in full coordinates: (u, v, w).
    let a2 = op.alpha * op.alpha;
    let mut full: Vec<NoiseTerm> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for link in &op.links {
        let (i, j) = (link.to - 1, link.from - 1);
        let w = a2 * link.mean * link.mean * link.variance;
        if !listens(i) || w <= 0.0 {
            continue;
        }
        let diff = vec![(i, 1.0), (j, -1.0)];
        if reciprocal && listens(j) {
            if seen.insert((i.min(j), i.max(j))) {
                let e = vec![(i.min(j), 1.0), (i.max(j), -1.0)];
                full.push((e.clone(), e, w, 1));
            }
        } else {
            full.push((vec![(i, 1.0)], diff.clone(), w, 1));
        }
        let vin = op.input_variance[i];
        if vin > 0.0 {
            full.push((vec![(i, 1.0)], diff, w * vin, 2));
        }
    }
    for i in 0..na {
        let vin = op.input_variance[i];
        if vin > 0.0 && listens(i) {
            let row: Vec<(usize, f64)> = (0..na)
                .filter(|&j| l[(i, j)] != 0.0)
                .map(|j| (j, l[(i, j)]))
                .collect();
            if !row.is_empty() {
                full.push((vec![(i, 1.0)], row, a2 * vin, 1));
            }
        }
    }
    (l, full)
}

impl Dense {
    pub(super) fn of(op: &Operator) -> Result<Dense, CertificateError> {
        let n = op.a.len();
        if n == 0 {
            return Err(field("operator.A", "is empty"));
        }
        let m = op.b.first().map_or(0, Vec::len);
        if m == 0 {
            return Err(field("operator.B", "is empty"));
        }
        let a = matrix(&op.a, "A", n, n)?;
        let b = matrix(&op.b, "B", n, m)?;
        let k = matrix(&op.k, "K", m, n)?;
        if !op.alpha.is_finite() {
            return Err(field("operator.alpha", "is not finite"));
        }
        let na = op.agents;
        if !(2..=20_000).contains(&na) {
            return Err(field("operator.agents", format!("= {na}: must be 2 to 20000")));
        }
        if (na - 1) * n > 20_000 {
            return Err(field(
                "operator.agents",
                "(N − 1)·n exceeds 20000: too large to check densely",
            ));
        }
        if !(1..=na).contains(&op.reference) {
            return Err(field(
                "operator.reference",
                format!("= {}: must be 1 to {na}", op.reference),
            ));
        }
        let reciprocal = match op.coupling.as_str() {
            "independent" => false,
            "reciprocal" => true,
            other => {
                return Err(field(
                    "operator.coupling",
                    format!("\"{other}\": expected \"independent\" or \"reciprocal\""),
                ));
            }
        };
        if op.input_variance.len() != na {
            return Err(field(
                "operator.input_variance",
                format!("must have {na} entries"),
            ));
        }
        if op.input_variance.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(field("operator.input_variance", "entries must be finite and ≥ 0"));
        }
        for (i, l) in op.links.iter().enumerate() {
            let bad = |r: String| field(format!("operator.links[{}]", i + 1), r);
            if !(1..=na).contains(&l.from) || !(1..=na).contains(&l.to) || l.from == l.to {
                return Err(bad(format!(
                    "from = {}, to = {}: agents are 1 to {na}, distinct",
                    l.from, l.to
                )));
            }
            if !(l.mean.is_finite() && l.variance.is_finite() && l.variance >= 0.0) {
                return Err(bad("mean and variance must be finite, variance ≥ 0".into()));
            }
        }
        let r = op.reference - 1;
        let red = |i: usize| {
            if i == r {
                None
            } else {
                Some(if i < r { i } else { i - 1 })
            }
        };
        let d = (na - 1) * n;
        let bk = &b * &k;
        let (l, full) = full_terms(op, reciprocal);
        // Â = SĀE: block (i, j) = δ_ij A + α(L_ij − L_rj) BK.
        let mut a_hat = Matrix::zeros(d, d);
        for i in 0..na {
            let Some(ii) = red(i) else { continue };
            for j in 0..na {
                let Some(jj) = red(j) else { continue };
                let c = op.alpha * (l[(i, j)] - l[(r, j)]);
                for s in 0..n {
                    for t in 0..n {
                        a_hat[(ii * n + s, jj * n + t)] =
                            c * bk[(s, t)] + if i == j { a[(s, t)] } else { 0.0 };
                    }
                }
            }
        }
        let mut terms = Vec::new();
        for (u, v, w, _) in full {
            // S u: e_l moves by u_l − u_r.
            let ur = u.iter().filter(|&&(j, _)| j == r).map(|&(_, c)| c).sum::<f64>();
            let mut ue = vec![-ur; na - 1];
            for &(j, c) in &u {
                if let Some(jj) = red(j) {
                    ue[jj] += c;
                }
            }
            let ue: SparseVec = ue.into_iter().enumerate().filter(|&(_, c)| c != 0.0).collect();
            let ve: SparseVec = v.iter().filter_map(|&(j, c)| red(j).map(|jj| (jj, c))).collect();
            terms.push((ue, ve, w));
        }
        let a_rows = (0..d)
            .map(|i| {
                (0..d)
                    .filter(|&j| a_hat[(i, j)] != 0.0)
                    .map(|j| (j, a_hat[(i, j)]))
                    .collect()
            })
            .collect();
        let mut index: std::collections::HashMap<Vec<(usize, u64)>, usize> = std::collections::HashMap::new();
        let mut u_groups: Vec<(SparseVec, Vec<usize>)> = Vec::new();
        for (c, (u, _, _)) in terms.iter().enumerate() {
            let key: Vec<(usize, u64)> = u.iter().map(|&(a, v)| (a, v.to_bits())).collect();
            let g = *index.entry(key).or_insert_with(|| {
                u_groups.push((u.clone(), Vec::new()));
                u_groups.len() - 1
            });
            u_groups[g].1.push(c);
        }
        Ok(Dense {
            n,
            m,
            d,
            a_rows,
            a_hat,
            b,
            k,
            terms,
            u_groups,
        })
    }

    /// The noise coordinates' `u` of term `c` as a certificate names them
    /// (1-based agents).
    fn term_u(&self, c: usize) -> SparseVec {
        self.terms[c].0.iter().map(|&(a, v)| (a + 1, v)).collect()
    }

    /// `K (Σ_{a,b ∈ v} v_a v_b X_ab) Kᵀ` (`m × m`), from `x` or `|x|` with
    /// `|K|`, `|v|` when `abs`.
    fn core(&self, x: &Matrix, v: &SparseVec, abs: bool) -> Matrix {
        let (n, m) = (self.n, self.m);
        let f = |z: f64| if abs { z.abs() } else { z };
        let mut blk = Matrix::zeros(n, n);
        for &(a, ca) in v {
            for &(b, cb) in v {
                let c = f(ca) * f(cb);
                for s in 0..n {
                    for t in 0..n {
                        blk[(s, t)] += c * f(x[(a * n + s, b * n + t)]);
                    }
                }
            }
        }
        Matrix::from_fn(m, m, |p, q| {
            let mut z = 0.0;
            for s in 0..n {
                for t in 0..n {
                    z += f(self.k[(p, s)]) * blk[(s, t)] * f(self.k[(q, t)]);
                }
            }
            z
        })
    }

    /// `out += w (u ⊗ B) core (u ⊗ B)ᵀ` (with `|u|`, `|B|` when `abs`).
    fn add_outer(&self, out: &mut Matrix, u: &SparseVec, core: &Matrix, w: f64, abs: bool) {
        let (n, m) = (self.n, self.m);
        let f = |z: f64| if abs { z.abs() } else { z };
        let bcb = Matrix::from_fn(n, n, |s, t| {
            let mut z = 0.0;
            for p in 0..m {
                for q in 0..m {
                    z += f(self.b[(s, p)]) * core[(p, q)] * f(self.b[(t, q)]);
                }
            }
            z
        });
        for &(a, ca) in u {
            for &(b, cb) in u {
                let c = w * f(ca) * f(cb);
                for s in 0..n {
                    for t in 0..n {
                        out[(a * n + s, b * n + t)] += c * bcb[(s, t)];
                    }
                }
            }
        }
    }

    /// `T(X)` alone ([`Dense::apply`] without the rounding bound) into
    /// `t`, with the buffers of `scratch` reused, on this thread (the
    /// switching analysis applies many operators side by side); with `full = false` only the upper triangle of `t` is
    /// written right (the lower one holds partial sums), for a consumer
    /// that reads that triangle alone.
    ///
    /// `ÂXÂᵀ` uses `Â`'s sparsity (the Laplacian's pattern times `n`
    /// blocks: `2d²·nnz/d` operations instead of `2d³`):
    /// `Z = XÂᵀ` column by column (column `j` is `Σ_k Â[j, k] X[:, k]`),
    /// then `W = Zᵀ`, and the upper triangle of `T = ÂZ` as rows of `T`
    /// (`T` is symmetric): row `j` up to the diagonal is
    /// `Σ_k Â[j, k] W[..=j, k]`, so both products are runs of contiguous
    /// multiply-adds (the second one was a gather of `Z` per entry).
    /// Compiled for AVX-512F where the processor has it (checked at run
    /// time; the same operations, so the same bits: no fused
    /// multiply-adds, the sums in the same order).
    pub(super) fn apply_value_into(&self, x: &Matrix, scratch: &mut Scratch, t: &mut Matrix, full: bool) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the processor has AVX-512F (checked at run time).
            unsafe { self.apply_value_avx512(x, scratch, t, full) };
            return;
        }
        self.apply_value_inline(x, scratch, t, full);
    }

    /// `Dense::apply_value_into` compiled for AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn apply_value_avx512(&self, x: &Matrix, scratch: &mut Scratch, t: &mut Matrix, full: bool) {
        self.apply_value_inline(x, scratch, t, full);
    }

    /// The body of `Dense::apply_value_into`.
    #[inline(always)]
    fn apply_value_inline(&self, x: &Matrix, scratch: &mut Scratch, t: &mut Matrix, full: bool) {
        let d = self.d;
        let Scratch { z, w } = scratch;
        for (j, row) in self.a_rows.iter().enumerate() {
            let zj = z
                .col_mut(j)
                .try_as_col_major_mut()
                .expect("contiguous")
                .as_slice_mut();
            zj.iter_mut().for_each(|o| *o = 0.0);
            for &(k, a) in row {
                let xk = x.col(k).try_as_col_major().expect("contiguous").as_slice();
                for (o, v) in zj.iter_mut().zip(xk) {
                    *o += a * v;
                }
            }
        }
        w.copy_from(z.transpose());
        for (j, row) in self.a_rows.iter().enumerate() {
            let tj = t
                .col_mut(j)
                .try_as_col_major_mut()
                .expect("contiguous")
                .as_slice_mut();
            let tj = &mut tj[..=j];
            tj.iter_mut().for_each(|o| *o = 0.0);
            for &(k, a) in row {
                let wk = &w.col(k).try_as_col_major().expect("contiguous").as_slice()[..=j];
                for (o, v) in tj.iter_mut().zip(wk) {
                    *o += a * v;
                }
            }
        }
        if full {
            for j in 0..d {
                for i in 0..j {
                    t[(j, i)] = t[(i, j)];
                }
            }
        } else {
            // The noise terms below add into both triangles; the lower
            // one starts from zero so that nothing stale builds up there.
            for j in 0..d {
                for i in j + 1..d {
                    t[(i, j)] = 0.0;
                }
            }
        }
        if self.m == 1 {
            // One input: the core `kᵀ(Σ v_a v_b X_ab)k` is a number, and
            // the terms sharing `u` add multiples of one `(u⊗b)(u⊗b)ᵀ`:
            // their numbers are summed first, then the outer product is
            // added once per group, column by column (the upper triangle
            // alone where the lower one is not read).
            let n = self.n;
            let (b, k) = (
                (0..n).map(|r| self.b[(r, 0)]).collect::<Vec<_>>(),
                (0..n).map(|c| self.k[(0, c)]).collect::<Vec<_>>(),
            );
            for (u, members) in &self.u_groups {
                let mut c = 0.0;
                for &ti in members {
                    let (_, v, w) = &self.terms[ti];
                    let mut core = 0.0;
                    for &(a, ca) in v {
                        for &(bb, cb) in v {
                            let mut q = 0.0;
                            for (tt, kt) in k.iter().enumerate() {
                                let col = x
                                    .col(bb * n + tt)
                                    .try_as_col_major()
                                    .expect("contiguous")
                                    .as_slice();
                                let mut r = 0.0;
                                for (s, ks) in k.iter().enumerate() {
                                    r += col[a * n + s] * ks;
                                }
                                q += kt * r;
                            }
                            core += ca * cb * q;
                        }
                    }
                    c += w * core;
                }
                if c == 0.0 {
                    continue;
                }
                for &(bb, cb) in u {
                    for (tt, btt) in b.iter().enumerate() {
                        let colj = bb * n + tt;
                        let f = c * cb * btt;
                        if f == 0.0 {
                            continue;
                        }
                        let col = t
                            .col_mut(colj)
                            .try_as_col_major_mut()
                            .expect("contiguous")
                            .as_slice_mut();
                        for &(a, ca) in u {
                            if !full && a * n > colj {
                                continue;
                            }
                            let g = f * ca;
                            for (s, bs) in b.iter().enumerate() {
                                col[a * n + s] += g * bs;
                            }
                        }
                    }
                }
            }
            return;
        }
        // Several inputs: the `m × m` cores of the terms sharing `u`
        // weighted and summed, then one outer product per group.
        for (u, members) in &self.u_groups {
            let mut core = Matrix::zeros(self.m, self.m);
            for &ti in members {
                let (_, v, w) = &self.terms[ti];
                core += self.core(x, v, false) * faer::Scale(*w);
            }
            self.add_outer(t, u, &core, 1.0, false);
        }
    }

    /// The depth `k` of [`Dense::apply`]'s rounding: every entry of the
    /// computed `T(X)` is within `γ_k` of the entry of the bound it
    /// returns (computed exactly), so `|fl(T(X)) − T(X)| ≤ γ_{2k}·bound`
    /// with the bound's own rounding (a sum of nonnegative products of the
    /// same depth, so at least `(1 − γ_k)` of its exact value) absorbed
    /// (`γ_k/(1 − γ_k) ≤ γ_{2k}`).
    ///
    /// `k = max(2r, D) + N`, counted on the operator's sparsity rather than
    /// its side `d` (which the first version used, `γ_{2d + …}`, over ten
    /// times larger on a ring of 200 agents):
    ///
    /// * `ÂXÂᵀ` by two products whose sums hold at most `r` (the most
    ///   nonzero entries of a row of `Â`) nonzero products each: a product
    ///   with an exact zero is an exact zero, and adding one is exact, in any
    ///   order of summation (blocked, fused or not), so the inner products
    ///   are those of length `r`: `γ_r` each, `γ_{2r}` in all;
    /// * one noise term `w (u⊗B)(K(Σ_{a,b∈v} v_a v_b X_ab)Kᵀ)(u⊗B)ᵀ` as
    ///   [`Dense::core`] and [`Dense::add_outer`] form it: `|v|² + 1`
    ///   (the block: two roundings per summand), `n² + 1` (`K·Kᵀ`),
    ///   `m² + 1` (`B·Bᵀ`) and 3 (the weight `w·u_a·u_b` and its product):
    ///   `D = max over terms of |v|² + n² + m² + 6`;
    /// * the additions into an entry: at most `N` (the most terms whose
    ///   `u` holds one agent: only those touch its rows), each rounding
    ///   everything added before.
    ///
    /// Underflow is not covered by `γ` (an absolute error of at most half
    /// the smallest subnormal per operation); [`Dense::apply`]'s callers add
    /// `f64::MIN_POSITIVE` (`2⁵²` such halves) to every entry's bound.
    pub(super) fn rounding_depth(&self) -> usize {
        let r = self.a_rows.iter().map(Vec::len).max().unwrap_or(0);
        let depth = self
            .terms
            .iter()
            .map(|(_, v, _)| v.len() * v.len() + self.n * self.n + self.m * self.m + 6)
            .max()
            .unwrap_or(0);
        let mut touch = vec![0usize; self.d / self.n.max(1)];
        for (u, _, _) in &self.terms {
            for &(a, _) in u {
                touch[a] += 1;
            }
        }
        let most = touch.into_iter().max().unwrap_or(0);
        (2 * r).max(depth) + most
    }

    /// `T(X)` and the entrywise bound `|X|`-propagated for its rounding
    /// (to be multiplied by `γ_{2k}`, `k` = [`Dense::rounding_depth`]).
    pub(super) fn apply(&self, x: &Matrix) -> (Matrix, Matrix) {
        let abs = |m: &Matrix| Matrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)].abs());
        let mut t = &self.a_hat * (x * self.a_hat.transpose());
        let (ah, xa) = (abs(&self.a_hat), abs(x));
        let mut bound = &ah * (&xa * ah.transpose());
        for (u, v, w) in &self.terms {
            let core = self.core(x, v, false);
            self.add_outer(&mut t, u, &core, *w, false);
            let core_abs = self.core(x, v, true);
            self.add_outer(&mut bound, u, &core_abs, *w, true);
        }
        (t, bound)
    }

    /// `Σ_{t<2^K} Âᵗ Y Âᵗᵀ` by doubling, until the increment is below 1e-17
    /// of the sum (at most 60 doublings).
    fn partial_stein(&self, y: &Matrix) -> (Matrix, usize) {
        let mut x = y.clone();
        let mut p = self.a_hat.clone();
        for k in 1..=60 {
            let inc = &p * (&x * p.transpose());
            let big = crate::linalg::max_abs(inc.as_ref());
            x += &inc;
            let size = crate::linalg::max_abs(x.as_ref());
            if !size.is_finite() || big <= 1e-17 * size {
                return (x, k);
            }
            p = &p * &p;
        }
        (x, 60)
    }
}

/// `γ_k = k u/(1 − k u)`.
pub(super) fn gamma(k: usize) -> f64 {
    let u = 0.5 * f64::EPSILON;
    let g = k as f64 * u;
    g / (1.0 - g)
}

/// A verified lower bound of `λ_min(D⁻¹SD⁻¹)`, `D = diag(√S_ii)`, for
/// symmetric `S` formed with an entrywise error at most `err` (None: not
/// shown positive definite; positive ⟹ `S ≻ 0`).
///
/// The Cholesky factor `R̂` of `fl(S) − τD²` satisfies
/// `R̂ᵀR̂ = fl(S) − τD² + ΔH` with `|ΔH| ≤ γ_{d+1}|R̂ᵀ||R̂|`, and by
/// Cauchy–Schwarz `(|R̂ᵀ||R̂|)_ij ≤ ‖r_i‖‖r_j‖ = √(S̃_ii S̃_jj)`, so
/// `‖D⁻¹ΔHD⁻¹‖₂ ≤ γ_{d+1} d (1 + τ)`-ish; success with
/// `τ > γ_{d+1} d (1 + 2γ) + ‖D⁻¹ err D⁻¹‖` proves the bound (the norm the
/// smaller of the Frobenius one and the largest row or column sum, both
/// bounds of the spectral norm of any matrix within `err` entrywise). τ is taken
/// as half the scaled matrix's smallest computed eigenvalue when that is
/// larger, so the margin reported is not needlessly small.
pub(super) fn verified_min_eigenvalue(s: &Matrix, err: &Matrix) -> Option<f64> {
    let d = s.nrows();
    if (0..d).any(|i| !(s[(i, i)] > 0.0 && s[(i, i)].is_finite())) {
        return None;
    }
    let dg: Vec<f64> = (0..d).map(|i| s[(i, i)].sqrt()).collect();
    let scaled = Matrix::from_fn(d, d, |i, j| s[(i, j)] / (dg[i] * dg[j]));
    // Rounding of the scaling itself: two divisions per entry. The error
    // matrix `Δ` (`|Δ| ≤ E` entrywise) has `‖Δ‖₂ ≤ ‖E‖₂`, bounded both by
    // `‖E‖_F` and by `√(‖E‖₁‖E‖_∞) ≤ max(‖E‖₁, ‖E‖_∞)` (the largest row or
    // column sum): the smaller one is used, each with its own summation's
    // rounding (nonnegative terms) bounded.
    let mut e2 = 0.0;
    let mut rows = vec![0.0_f64; d];
    let mut cols = 0.0_f64;
    for j in 0..d {
        let mut col = 0.0;
        for (i, row) in rows.iter_mut().enumerate() {
            let e = err[(i, j)] / (dg[i] * dg[j]) + 4.0 * f64::EPSILON * scaled[(i, j)].abs();
            e2 += e * e;
            col += e;
            *row += e;
        }
        cols = cols.max(col);
    }
    let frobenius = (e2 * (1.0 + gamma(d * d + 1))).sqrt() * (1.0 + f64::EPSILON);
    let sums = rows.into_iter().fold(cols, f64::max) * (1.0 + gamma(d + 1));
    let floor = gamma(d + 1) * d as f64 * (1.0 + 4.0 * gamma(d + 1)) + frobenius.min(sums);
    let estimate = crate::linalg::symmetric_eigenvalues(scaled.as_ref())
        .first()
        .copied()
        .unwrap_or(0.0);
    for tau in [0.5 * estimate, 2.0 * floor + f64::MIN_POSITIVE] {
        if tau.is_nan() || tau <= floor {
            continue;
        }
        let shifted = Matrix::from_fn(d, d, |i, j| scaled[(i, j)] - if i == j { tau } else { 0.0 });
        if shifted.llt(faer::Side::Lower).is_ok() {
            return Some(tau - floor);
        }
    }
    None
}

/// The rows of `x` that are not exactly zero.
fn nonzero_rows(x: &Matrix) -> Vec<usize> {
    (0..x.nrows())
        .filter(|&i| (0..x.ncols()).any(|j| x[(i, j)] != 0.0))
        .collect()
}

/// The principal submatrix of `x` on `idx`.
fn sub(x: &Matrix, idx: &[usize]) -> Matrix {
    Matrix::from_fn(idx.len(), idx.len(), |i, j| x[(idx[i], idx[j])])
}

/// A verified lower bound `β > 0` with `s − βw ⪰ 0`, for `w ⪰ 0` positive
/// definite on its nonzero rows: `λ_min` of the pencil there, then
/// `s − βw` proved positive definite (by [`verified_min_eigenvalue`], with
/// the rounding of forming it) on its rows that are not exactly zero.
/// None when no positive `β` is proved.
fn pencil_min(s: &Matrix, w: &Matrix) -> Option<f64> {
    let on = nonzero_rows(w);
    let (sj, wj) = (sub(s, &on), sub(w, &on));
    let m = on.len();
    let e = crate::linalg::symmetrize(wj.as_ref())
        .self_adjoint_eigen(faer::Side::Lower)
        .ok()?;
    let (vals, vecs) = (e.S().column_vector(), e.U());
    if m == 0 || (0..m).any(|i| vals[i].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)) {
        return None;
    }
    let half = Matrix::from_fn(m, m, |i, j| {
        (0..m).map(|k| vecs[(i, k)] * vecs[(j, k)] / vals[k].sqrt()).sum()
    });
    let c = &half * (&sj * &half);
    let est = crate::linalg::symmetric_eigenvalues(crate::linalg::symmetrize(c.as_ref()).as_ref())
        .first()
        .copied()?;
    let mut beta = est * (1.0 - 1e-12);
    for _ in 0..4 {
        if beta.is_nan() || beta <= 0.0 {
            return None;
        }
        let diff = Matrix::from_fn(s.nrows(), s.nrows(), |i, j| s[(i, j)] - beta * w[(i, j)]);
        let rows = nonzero_rows(&diff);
        let err = Matrix::from_fn(rows.len(), rows.len(), |i, j| {
            let (a, b) = (rows[i], rows[j]);
            2.0 * f64::EPSILON * (s[(a, b)].abs() + (beta * w[(a, b)]).abs())
        });
        if rows.is_empty() || verified_min_eigenvalue(&sub(&diff, &rows), &err).is_some() {
            return Some(beta);
        }
        beta *= 1.0 - 1e-10;
    }
    None
}

/// Checks a certificate file, independently of how it was found.
pub fn verify(file: &CertificateFile) -> Result<Verification, CertificateError> {
    if file.format != FORMAT {
        return Err(field(
            "format",
            format!("\"{}\": expected \"{FORMAT}\"", file.format),
        ));
    }
    let dense = Dense::of(&file.operator)?;
    let d = dense.d;
    match file.kind.as_str() {
        "lyapunov" => {
            let rows = file
                .x
                .as_ref()
                .ok_or_else(|| field("X", "missing (a lyapunov certificate states X)"))?;
            let x = symmetric(rows, "X", d)?;
            let (t, bound) = dense.apply(&x);
            let s = &x - &t;
            // Rounding of T(X) ([`Dense::rounding_depth`]) and of the
            // subtraction, entrywise.
            let g = gamma(2 * dense.rounding_depth());
            let err = Matrix::from_fn(d, d, |i, j| {
                g * bound[(i, j)] + f64::MIN_POSITIVE + f64::EPSILON * (x[(i, j)].abs() + t[(i, j)].abs())
            });
            let lam_x = verified_min_eigenvalue(&x, &Matrix::zeros(d, d));
            let lam_s = verified_min_eigenvalue(&s, &err);
            let holds = lam_x.is_some() && lam_s.is_some();
            let margin = lam_s;
            Ok(Verification {
                holds,
                kind: "lyapunov".into(),
                statement: match (lam_x, lam_s) {
                    (Some(a), Some(b)) => format!(
                        "X ≻ 0 and X − T(X) ≻ 0, d = {d} (smallest eigenvalues of the diagonally scaled matrices at least {a:.3e} and {b:.3e}, rounding bounded): T(X) ≺ X, so ρ(T) < 1 and the network reaches mean-square consensus"
                    ),
                    (None, _) => "X is not shown positive definite".into(),
                    (_, None) => "X − T(X) is not shown positive definite".into(),
                },
                margin,
            })
        }
        "perron" => {
            let weights = file
                .weights
                .as_ref()
                .ok_or_else(|| field("weights", "missing (a perron certificate states w)"))?;
            let (n, mi) = (dense.n, dense.m);
            let na1 = file.operator.agents - 1;
            // The weights as m × m matrices (m = 1: w).
            let mut wm: Vec<Matrix> = Vec::with_capacity(weights.len());
            for (i, wt) in weights.iter().enumerate() {
                let name = |f: &str| format!("weights[{}].{f}", i + 1);
                if wt
                    .u
                    .iter()
                    .any(|&(a, c)| !(1..=na1).contains(&a) || !c.is_finite())
                {
                    return Err(field(
                        name("u"),
                        format!("agents are 1 to {na1}, coefficients finite"),
                    ));
                }
                match (mi, wt.w, &wt.matrix) {
                    (1, Some(w), None) => {
                        if !(w.is_finite() && w >= 0.0) {
                            return Err(field(name("w"), "must be finite and ≥ 0"));
                        }
                        wm.push(Matrix::from_fn(1, 1, |_, _| w));
                    }
                    (1, _, _) => {
                        return Err(field(name("w"), "single-input agents: give w (a number), not W"));
                    }
                    (_, None, Some(rows)) => {
                        let x = matrix(rows, &format!("weights[{}].W", i + 1), mi, mi)
                            .map_err(|_| field(name("W"), format!("must be {mi} × {mi} and finite")))?;
                        if (0..mi).any(|r| (0..r).any(|c| x[(r, c)] != x[(c, r)])) {
                            return Err(field(name("W"), "is not symmetric"));
                        }
                        // PSD: positive definite on its rows that are not
                        // exactly zero (a face of the cone).
                        let on = nonzero_rows(&x);
                        if !on.is_empty()
                            && verified_min_eigenvalue(&sub(&x, &on), &Matrix::zeros(on.len(), on.len()))
                                .is_none()
                        {
                            return Err(field(
                                name("W"),
                                "is not shown positive semidefinite (positive definite on its nonzero rows)",
                            ));
                        }
                        wm.push(x);
                    }
                    _ => {
                        return Err(field(
                            name("W"),
                            format!("agents with m = {mi} inputs: give W ({mi} × {mi}), not w"),
                        ));
                    }
                }
            }
            let support: Vec<bool> = wm
                .iter()
                .map(|x| (0..mi).any(|r| (0..mi).any(|c| x[(r, c)] != 0.0)))
                .collect();
            if !support.iter().any(|&s| s) {
                return Err(field("weights", "are all zero"));
            }
            // Y(W) = Σ_g (u_g ⊗ B) W_g (u_g ⊗ B)ᵀ.
            let b = &dense.b;
            let mut y = Matrix::zeros(d, d);
            for (wt, x) in weights.iter().zip(&wm) {
                let qs: Vec<Vec<f64>> = (0..mi)
                    .map(|p| {
                        let mut q = vec![0.0; d];
                        for &(a, c) in &wt.u {
                            for s in 0..n {
                                q[(a - 1) * n + s] += c * b[(s, p)];
                            }
                        }
                        q
                    })
                    .collect();
                for p in 0..mi {
                    for pp in 0..mi {
                        let wv = x[(p, pp)];
                        if wv == 0.0 && mi > 1 {
                            continue;
                        }
                        for i in 0..d {
                            for j in 0..d {
                                y[(i, j)] += wv * qs[p][i] * qs[pp][j];
                            }
                        }
                    }
                }
            }
            let (z, doublings) = dense.partial_stein(&y);
            // (M W)_h = Σ_{c ∈ h} w_c (v_c ⊗ K) Z (v_c ⊗ K)ᵀ, h matched by u,
            // with the bound of its rounding from |Z|.
            let mut mw = vec![Matrix::zeros(mi, mi); weights.len()];
            let mut mabs = vec![Matrix::zeros(mi, mi); weights.len()];
            for (c, (_, v, w)) in dense.terms.iter().enumerate() {
                let u = dense.term_u(c);
                if let Some(h) = weights.iter().position(|wt| same(&wt.u, &u)) {
                    mw[h] += crate::linalg::scale(dense.core(&z, v, false).as_ref(), *w);
                    if mi > 1 {
                        mabs[h] += crate::linalg::scale(dense.core(&z, v, true).as_ref(), *w);
                    }
                }
            }
            let g = gamma(4 * (d + 4) * doublings.max(1));
            let ratio = if mi == 1 {
                wm.iter()
                    .zip(&mw)
                    .filter(|(x, _)| x[(0, 0)] > 0.0)
                    .map(|(x, m)| m[(0, 0)] * (1.0 - g) / x[(0, 0)])
                    .fold(f64::INFINITY, f64::min)
            } else {
                let mut ratio = f64::INFINITY;
                for h in (0..wm.len()).filter(|&h| support[h]) {
                    // True (M W)_h ⪰ computed − diag(g·rowsum|…|) (Gershgorin;
                    // exact zeros of decoupled inputs stay zero).
                    let shifted = Matrix::from_fn(mi, mi, |r, c| {
                        mw[h][(r, c)]
                            - if r == c {
                                g * (0..mi).map(|j| mabs[h][(r, j)]).sum::<f64>()
                            } else {
                                0.0
                            }
                    });
                    ratio = ratio.min(pencil_min(&shifted, &wm[h]).unwrap_or(0.0));
                }
                ratio
            };
            let holds = ratio >= 1.0;
            Ok(Verification {
                holds,
                kind: "perron".into(),
                statement: format!(
                    "Z = Σ_{{t<2^{doublings}}} T₀ᵗ(Y(w)) ⪰ 0 has (M w)_h {} {ratio:.9}·w_h on the support of w{}",
                    if mi == 1 { "≥" } else { "⪰" },
                    if holds {
                        ": T(Z) ⪰ Z, so ρ(T) ≥ 1 and the network does not reach mean-square consensus"
                    } else {
                        " (< 1: the certificate does not hold)"
                    }
                ),
                margin: Some(ratio - 1.0),
            })
        }
        "mean-unstable" => {
            let r = crate::linalg::spectral_radius(dense.a_hat.as_ref());
            let holds = r * r >= 1.0 - 1e-12;
            Ok(Verification {
                holds,
                kind: "mean-unstable".into(),
                statement: format!(
                    "the mean dynamics Â have spectral radius {r:.12} (dense eigenvalues), so ρ(T₀) = {:.12}{}",
                    r * r,
                    if holds {
                        " ≥ 1: no mean-square consensus"
                    } else {
                        " < 1: the certificate does not hold"
                    }
                ),
                margin: Some(r * r - 1.0),
            })
        }
        other => Err(field(
            "kind",
            format!("\"{other}\": expected \"lyapunov\", \"perron\" or \"mean-unstable\""),
        )),
    }
}

fn same(a: &[(usize, f64)], b: &[(usize, f64)]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(p, q)| p.0 == q.0 && p.1 == q.1)
}

/// The operator of a scenario's exact model, for a certificate.
pub fn operator_of(s: &Scenario, model: &MomentModel, alpha: f64, k: &Matrix) -> Operator {
    let reference = model.reference().unwrap_or(0);
    operator_from(s, &s.graph, &s.channels, reference, alpha, k, 1.0)
}

/// The operator of the scenario's agents on `graph` with channels `ch`,
/// in the coordinates `e_i = x_i − x_r` (`reference` = r, 0-based), every
/// variance times `scale`.
pub fn operator_from(
    s: &Scenario,
    graph: &crate::graph::Graph,
    ch: &crate::channel::Channels,
    reference: usize,
    alpha: f64,
    k: &Matrix,
    scale: f64,
) -> Operator {
    let rows = |m: &Matrix| crate::linalg::to_rows(m.as_ref());
    Operator {
        a: rows(&s.agent.a),
        b: rows(&s.agent.b),
        k: rows(k),
        alpha,
        agents: graph.agents(),
        reference: reference + 1,
        leader: graph.topology() == Topology::LeaderFollower,
        coupling: match ch.coupling() {
            Coupling::Independent => "independent",
            Coupling::Reciprocal => "reciprocal",
        }
        .into(),
        links: graph
            .links()
            .iter()
            .enumerate()
            .map(|(li, l)| OperatorLink {
                from: l.from + 1,
                to: l.to + 1,
                mean: ch.link_mean()[li],
                variance: scale * ch.link_variance()[li],
            })
            .collect(),
        input_variance: ch.input_variance().iter().map(|v| scale * v).collect(),
    }
}

/// Builds the full certificate of a decided model and checks it: the
/// Lyapunov `X = (I − T)⁻¹(I)` when stable, the Perron weights when not.
/// `red` is `M(1)` and `unit_lower_vector` its Perron lower vector, on
/// `model`'s noise coordinates. Those coordinates are the same in
/// reference coordinates (the model is rebuilt there when projected: its
/// groups come in the same order, each `u` mapped to `Su`, and `M(1)` is a
/// property of the quotient), so `M(1)` is reused.
pub fn full_certificate(
    s: &Scenario,
    model: &MomentModel,
    red: &operator::Reduced,
    stable: bool,
    unit_lower_vector: Option<&[f64]>,
) -> Option<(CertificateFile, Verification)> {
    let kmat = model.k_matrix();
    let em = if matches!(model.coordinates, Coordinates::Projected) {
        MomentModel::new_in_reference(&s.graph, &s.channels, &s.agent.a, &s.agent.b, &kmat, model.alpha)
            .ok()?
    } else {
        model.clone()
    };
    let op = operator_of(s, &em, em.alpha, &kmat);
    let dense = Dense::of(&op).ok()?;
    let d = dense.d;
    let n = em.n;
    let mi = em.m;
    let pairs = operator::pairs(mi);
    let qd = pairs.len();
    // Q_p = u ⊗ b_p.
    let q_of = |u: &[(usize, f64)], p: usize| -> Vec<f64> {
        let mut q = vec![0.0; d];
        for &(a, c) in u {
            for r in 0..n {
                q[a * n + r] += c * em.b[p * n + r];
            }
        }
        q
    };
    // W(X)_g = Σ_{c∈g} w_c (v_c ⊗ K) X (v_c ⊗ K)ᵀ, upper triangles.
    let weights_of = |x: &Matrix| -> Vec<f64> {
        let mut w = vec![0.0; em.groups.len() * qd];
        for t in &em.terms {
            let vs: Vec<Vec<f64>> = (0..mi)
                .map(|p| {
                    let mut v = vec![0.0; d];
                    for &(a, c) in &t.v {
                        for r in 0..n {
                            v[a * n + r] += c * em.k[p * n + r];
                        }
                    }
                    v
                })
                .collect();
            for (i, &(p, pp)) in pairs.iter().enumerate() {
                let (v, v2) = (&vs[p], &vs[pp]);
                let mut s2 = 0.0;
                for i2 in 0..d {
                    if v[i2] != 0.0 {
                        for j in 0..d {
                            s2 += v[i2] * x[(i2, j)] * v2[j];
                        }
                    }
                }
                w[t.group * qd + i] += t.w * s2;
            }
        }
        w
    };
    // Y(W) = Σ_g (u_g ⊗ B) W_g (u_g ⊗ B)ᵀ.
    let y_of = |w: &[f64]| -> Matrix {
        let mut y = Matrix::zeros(d, d);
        for (g, u) in em.groups.iter().enumerate() {
            let qs: Vec<Vec<f64>> = (0..mi).map(|p| q_of(u, p)).collect();
            for (k, &(p, pp)) in pairs.iter().enumerate() {
                let wv = w[g * qd + k];
                if wv == 0.0 && mi > 1 {
                    continue;
                }
                for i in 0..d {
                    for j in 0..d {
                        y[(i, j)] += wv * qs[p][i] * qs[pp][j];
                        if p != pp {
                            y[(i, j)] += wv * qs[pp][i] * qs[p][j];
                        }
                    }
                }
            }
        }
        y
    };
    if em.groups.len() * qd != red.m1.nrows() {
        return None;
    }
    let (file, verification) = if stable {
        // Levels of the agents in the condensation of L_e's pattern
        // (upstream first): a cascade is certified with C = diag(s^level),
        // each stage's own term dominating what flows in from upstream, so
        // X = (I − T)⁻¹(C) stays well conditioned after diagonal scaling
        // where C = I would spread it over (gain²/(1 − ρ))^depth.
        let na = em.agents;
        let blocks = super::frobenius::components(na, |i| {
            em.laplacian[i]
                .iter()
                .filter(|&&(_, v)| v != 0.0)
                .map(|&(j, _)| j)
        });
        let mut comp = vec![0usize; na];
        for (ci, bl) in blocks.iter().enumerate() {
            for &i in bl {
                comp[i] = ci;
            }
        }
        let mut level = vec![0u32; blocks.len()];
        for (ci, bl) in blocks.iter().enumerate() {
            for &i in bl {
                for &(j, v) in &em.laplacian[i] {
                    if v != 0.0 && comp[j] != ci {
                        level[ci] = level[ci].max(level[comp[j]] + 1);
                    }
                }
            }
        }
        let depth = level.iter().copied().max().unwrap_or(0);
        let scales: &[f64] = if depth == 0 {
            &[1.0]
        } else {
            &[1.0, 1e4, 1e8, 1e12]
        };
        let mut last = None;
        for &scale in scales {
            let cdiag: Vec<f64> = (0..d).map(|i| scale.powi(level[comp[i / n]] as i32)).collect();
            if cdiag.iter().any(|c| !c.is_finite()) {
                break;
            }
            let cmat = Matrix::from_fn(d, d, |i, j| if i == j { cdiag[i] } else { 0.0 });
            let z = dense.partial_stein(&cmat).0;
            let w0 = weights_of(&z);
            let g = em.groups.len() * qd;
            let lhs = Matrix::from_fn(
                g,
                g,
                |i, j| if i == j { 1.0 } else { 0.0 } - red.m1[(i, j)] - if red.has_m2 { red.m2[(i, j)] } else { 0.0 },
            );
            let rhs = Matrix::from_fn(g, 1, |i, _| w0[i]);
            let Some(w) = crate::linalg::solve(lhs.as_ref(), rhs.as_ref()) else {
                continue;
            };
            // m = 1: clamped at 0 (rounding); m > 1: as solved (the checker
            // decides).
            let w: Vec<f64> = (0..g)
                .map(|i| if mi == 1 { w[(i, 0)].max(0.0) } else { w[(i, 0)] })
                .collect();
            let mut c = y_of(&w);
            for i in 0..d {
                c[(i, i)] += cdiag[i];
            }
            let x = crate::linalg::symmetrize(dense.partial_stein(&c).0.as_ref());
            let mut file = CertificateFile {
                format: FORMAT.into(),
                kind: "lyapunov".into(),
                statement: "X ≻ 0 and X − T(X) ≻ 0 (X = (I − T)⁻¹(C), C diagonal): ρ(T) < 1".into(),
                operator: op.clone(),
                x: Some(crate::linalg::to_rows(x.as_ref())),
                weights: None,
                margin: 0.0,
            };
            let Ok(v) = verify(&file) else { continue };
            file.margin = v.margin.unwrap_or(0.0);
            let holds = v.holds;
            last = Some((file, v));
            if holds {
                break;
            }
        }
        last?
    } else {
        let w = unit_lower_vector?;
        let weights: Vec<Weight> = em
            .groups
            .iter()
            .enumerate()
            .map(|(g, u)| {
                let u = u.iter().map(|&(a, c)| (a + 1, c)).collect();
                if mi == 1 {
                    return Weight {
                        u,
                        w: Some(w[g]),
                        matrix: None,
                    };
                }
                let mut x = vec![vec![0.0; mi]; mi];
                for (k, &(p, pp)) in pairs.iter().enumerate() {
                    x[p][pp] = w[g * qd + k];
                    x[pp][p] = w[g * qd + k];
                }
                Weight {
                    u,
                    w: None,
                    matrix: Some(x),
                }
            })
            .collect();
        let mut file = CertificateFile {
            format: FORMAT.into(),
            kind: "perron".into(),
            statement: "w ≥ 0, w ≠ 0 with M(1)w ≥ w: ρ(T) ≥ 1".into(),
            operator: op,
            x: None,
            weights: Some(weights),
            margin: 0.0,
        };
        let v = verify(&file).ok()?;
        file.margin = v.margin.unwrap_or(0.0);
        (file, v)
    };
    Some((file, verification))
}
