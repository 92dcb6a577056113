//! Agent dynamics `x_i(k+1) = A x_i(k) + B u_i(k)` (the paper's `followers`),
//! the Mahler measure and the stabilizability test of Assumption 1.

use serde::Serialize;

use crate::linalg::{self, Matrix};

/// Validated agent dynamics: `A` is `n × n`, `B` is `n × m`, all entries finite.
#[derive(Debug, Clone)]
pub struct Agent {
    /// State matrix `A` (`n × n`).
    pub a: Matrix,
    /// Input matrix `B` (`n × m`).
    pub b: Matrix,
}

/// An eigenvalue of `A`, as a plain pair for reports and errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Eigenvalue {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl Eigenvalue {
    /// `|λ|`.
    pub fn modulus(&self) -> f64 {
        self.re.hypot(self.im)
    }
}

impl std::fmt::Display for Eigenvalue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.im.abs() < 1e-12 * self.modulus().max(1.0) {
            write!(f, "{:.6}", self.re)
        } else {
            write!(f, "{:.6}{:+.6}i", self.re, self.im)
        }
    }
}

/// Facts about the agents that the theorems use.
#[derive(Debug, Clone, Serialize)]
pub struct AgentFacts {
    /// State dimension `n`.
    pub states: usize,
    /// Input dimension `m`.
    pub inputs: usize,
    /// Eigenvalues of `A`.
    pub eigenvalues: Vec<Eigenvalue>,
    /// Mahler measure `M(A) = ∏ max(1, |λᵢ(A)|)` (Lemma `lric`).
    pub mahler_measure: f64,
    /// Topological entropy `log₂ M(A)` (Remark 3).
    pub topological_entropy: f64,
    /// Whether `(A, B)` is stabilizable (Assumption 1, PBH test).
    pub stabilizable: bool,
    /// The first mode that is not stabilizable, if any.
    pub uncontrollable_mode: Option<Eigenvalue>,
}

impl Agent {
    /// State dimension `n`.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }

    /// Input dimension `m`.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    /// The eigenvalues of `A`.
    pub fn eigenvalues(&self) -> Vec<Eigenvalue> {
        eigenvalues(&self.a)
    }

    /// Mahler measure `M(A) = ∏ᵢ max(1, |λᵢ(A)|)`.
    pub fn mahler_measure(&self) -> f64 {
        mahler_measure(&self.a)
    }

    /// The first eigenvalue `λ` of `A` with `|λ| ≥ 1` at which the PBH matrix
    /// `[A − λI, B]` loses rank, or `None` when `(A, B)` is stabilizable.
    pub fn unstabilizable_mode(&self) -> Option<Eigenvalue> {
        unstabilizable_mode(&self.a, &self.b)
    }

    /// All agent facts at once.
    pub fn facts(&self) -> AgentFacts {
        let m = self.mahler_measure();
        let mode = self.unstabilizable_mode();
        AgentFacts {
            states: self.states(),
            inputs: self.inputs(),
            eigenvalues: self.eigenvalues(),
            mahler_measure: m,
            topological_entropy: m.log2(),
            stabilizable: mode.is_none(),
            uncontrollable_mode: mode,
        }
    }
}

/// The eigenvalues of a square matrix as [`Eigenvalue`]s.
pub fn eigenvalues(a: &Matrix) -> Vec<Eigenvalue> {
    linalg::eigenvalues(a.as_ref())
        .into_iter()
        .map(|l| Eigenvalue { re: l.re, im: l.im })
        .collect()
}

/// Mahler measure `M(A) = ∏ᵢ max(1, |λᵢ(A)|)`: the absolute value of the
/// product of the unstable eigenvalues (Lemma `lric`).
pub fn mahler_measure(a: &Matrix) -> f64 {
    eigenvalues(a).iter().map(|l| l.modulus().max(1.0)).product()
}

/// Stabilizability of `(A, B)` (Assumption 1): the uncontrollable modes,
/// those of `A` on the complement of the controllable subspace, all lie in
/// the open unit disc.
///
/// The controllable subspace comes from the orthogonal staircase
/// (Van Dooren): `V₀ = orth(B)`, then the part of `A V_k` outside `V_k`,
/// each rank decided by singular values relative to the norm of the matrix
/// it came from (`‖B‖`, then `‖A‖`) with tolerance `1e-10`. The test is
/// thereby scale-aware: scaling `B`, or `A` and its couplings together,
/// does not change it, and `A = [[1e8, 1], [0, 1e8]]`, `B = [[0], [1]]` is
/// controllable. `A` in a basis `[V, V⊥]` is block upper triangular; the
/// eigenvalues of its `V⊥` block are the uncontrollable modes. Returns the
/// first with `|λ| ≥ 1`, or `None` when `(A, B)` is stabilizable.
pub fn unstabilizable_mode(a: &Matrix, b: &Matrix) -> Option<Eigenvalue> {
    uncontrollable_modes(a, b)
        .into_iter()
        .find(|l| l.modulus() >= 1.0 - 1e-9)
}

/// The uncontrollable modes of `(A, B)` ([`unstabilizable_mode`] for the
/// method): the eigenvalues of `A` on the complement of the controllable
/// subspace (empty when `(A, B)` is controllable). With `(Aᵀ, C)` for `C`
/// any factor of `Q = CᵀC`, the unobservable modes of `(A, Q)`.
pub fn uncontrollable_modes(a: &Matrix, b: &Matrix) -> Vec<Eigenvalue> {
    let n = a.nrows();
    const TOL: f64 = 1e-13;
    // Orthonormal columns spanning the part of `m` above `tol·‖m‖₂`.
    let orth = |m: &Matrix, reference: f64| -> Vec<Vec<f64>> {
        if m.ncols() == 0 || reference == 0.0 {
            return Vec::new();
        }
        let Ok(svd) = m.thin_svd() else {
            return Vec::new();
        };
        let s = svd.S().column_vector();
        let u = svd.U();
        (0..s.nrows())
            .filter(|&k| s[k] > TOL * reference)
            .map(|k| (0..m.nrows()).map(|i| u[(i, k)]).collect())
            .collect()
    };
    let norm_a = a.norm_l2().max(f64::MIN_POSITIVE);
    let mut basis: Vec<Vec<f64>> = orth(b, b.norm_l2());
    let mut fresh = basis.clone();
    while basis.len() < n && !fresh.is_empty() {
        // A·fresh, less its components along the basis (twice, for accuracy).
        let mut cols: Vec<Vec<f64>> = fresh
            .iter()
            .map(|v| (0..n).map(|i| (0..n).map(|j| a[(i, j)] * v[j]).sum()).collect())
            .collect();
        for _ in 0..2 {
            for c in &mut cols {
                for q in &basis {
                    let p: f64 = c.iter().zip(q).map(|(x, y)| x * y).sum();
                    c.iter_mut().zip(q).for_each(|(x, y)| *x -= p * y);
                }
            }
        }
        let m = Matrix::from_fn(n, cols.len(), |i, j| cols[j][i]);
        let new = orth(&m, norm_a);
        // Orthonormal against the basis already: append.
        fresh = new.clone();
        basis.extend(new);
    }
    if basis.len() >= n {
        return Vec::new();
    }
    let k = basis.len();
    let perp = if k == 0 {
        Matrix::identity(n, n)
    } else {
        // V⊥: the complement, from the full SVD of the basis.
        let v = Matrix::from_fn(n, k, |i, j| basis[j][i]);
        let Ok(full) = v.svd() else {
            return Vec::new();
        };
        let u = full.U();
        Matrix::from_fn(n, n - k, |i, j| u[(i, k + j)])
    };
    let a22 = perp.transpose() * (a * &perp);
    eigenvalues(&a22)
}
