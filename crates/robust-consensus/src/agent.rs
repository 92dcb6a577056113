//! Agent dynamics `x_i(k+1) = A x_i(k) + B u_i(k)` (the paper's `followers`),
//! the Mahler measure and the stabilizability test of Assumption 1.

use faer::{Mat, c64};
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

/// PBH test of stabilizability: `(A, B)` is stabilizable iff
/// `rank [A − λI, B] = n` for every eigenvalue `λ` of `A` with `|λ| ≥ 1`.
///
/// Rank is decided by the smallest singular value relative to
/// `max(1, ‖[A B]‖_F)`, with tolerance `1e-7`, loose enough for the
/// `√ε` perturbation of the eigenvalues of a Jordan block.
pub fn unstabilizable_mode(a: &Matrix, b: &Matrix) -> Option<Eigenvalue> {
    let n = a.nrows();
    let m = b.ncols();
    let scale = (a.norm_l2().powi(2) + b.norm_l2().powi(2)).sqrt().max(1.0);
    for l in eigenvalues(a) {
        if l.modulus() < 1.0 - 1e-9 {
            continue;
        }
        let pbh = Mat::<c64>::from_fn(n, n + m, |i, j| {
            if j < n {
                let d = if i == j {
                    c64::new(l.re, l.im)
                } else {
                    c64::new(0.0, 0.0)
                };
                c64::new(a[(i, j)], 0.0) - d
            } else {
                c64::new(b[(i, j - n)], 0.0)
            }
        });
        let sv = pbh.singular_values().unwrap_or_default();
        let smin = sv.get(n.wrapping_sub(1)).copied().unwrap_or(0.0);
        if smin <= 1e-7 * scale {
            return Some(l);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::from_rows;

    #[test]
    fn double_integrator_facts() {
        let agent = Agent {
            a: from_rows(&[vec![1.0, 1.0], vec![0.0, 1.0]]),
            b: from_rows(&[vec![0.0], vec![1.0]]),
        };
        let f = agent.facts();
        assert!((f.mahler_measure - 1.0).abs() < 1e-7);
        assert!(f.stabilizable);
    }

    #[test]
    fn mahler_of_triangular_matrix_is_product_of_unstable_diagonal() {
        // Eigenvalues 2, -3, 0.5: M = 6.
        let a = from_rows(&[vec![2.0, 1.0, 4.0], vec![0.0, -3.0, 1.0], vec![0.0, 0.0, 0.5]]);
        assert!((mahler_measure(&a) - 6.0).abs() < 1e-12);
    }

    #[test]
    fn uncontrollable_unstable_mode_is_found() {
        // Mode 2 is not reached by B; mode 0.5 is not reached either but is stable.
        let a = from_rows(&[vec![2.0, 0.0, 0.0], vec![0.0, 0.5, 0.0], vec![0.0, 0.0, 1.5]]);
        let b = from_rows(&[vec![0.0], vec![0.0], vec![1.0]]);
        let mode = unstabilizable_mode(&a, &b).expect("not stabilizable");
        assert!((mode.re - 2.0).abs() < 1e-12);
        let b2 = from_rows(&[vec![1.0], vec![0.0], vec![1.0]]);
        assert!(unstabilizable_mode(&a, &b2).is_none());
    }
}
