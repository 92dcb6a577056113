//! Sparse Laplacians in compressed-row form.
//!
//! A plain CSR type: the graphs here reach `10⁵` agents, and the operations
//! needed (matrix–vector products, dense conversion for small graphs, and
//! hand-over to faer's sparse Cholesky) do not justify a sparse-matrix crate
//! of their own.

use faer::sparse::{SparseColMat, Triplet};

use super::Link;
use crate::linalg::Matrix;

/// A sparse square matrix in CSR form; column indices in `u32` (the
/// agents are at most [`crate::limits::MAX_AGENTS`] = 10⁷), which halves
/// the bytes a product streams next to `usize`.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseMatrix {
    n: usize,
    row_ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

const _: () = assert!(crate::limits::MAX_AGENTS <= u32::MAX as usize);

impl SparseMatrix {
    /// The Laplacian `L = D − 𝒜` of the links (`a_ij = 1` for `i ← j`).
    pub fn laplacian(n: usize, links: &[Link]) -> Self {
        // Rows by counting (each row's `−1`s and its degree), then each
        // row's entries sorted by column: no vector per row.
        let mut row_ptr = vec![0usize; n + 1];
        for l in links {
            row_ptr[l.to + 1] += 1;
        }
        for i in 0..n {
            row_ptr[i + 1] += row_ptr[i] + 1;
        }
        let mut entries = vec![(0u32, 0.0); row_ptr[n]];
        let mut fill: Vec<usize> = row_ptr[..n].to_vec();
        for l in links {
            entries[fill[l.to]] = (l.from as u32, -1.0);
            fill[l.to] += 1;
        }
        for i in 0..n {
            let deg = (fill[i] - row_ptr[i]) as f64;
            entries[fill[i]] = (i as u32, deg);
            entries[row_ptr[i]..row_ptr[i + 1]].sort_unstable_by_key(|e| e.0);
        }
        let (col, val) = entries.into_iter().unzip();
        SparseMatrix { n, row_ptr, col, val }
    }

    fn from_rows(n: usize, rows: Vec<Vec<(usize, f64)>>) -> Self {
        let mut row_ptr = Vec::with_capacity(n + 1);
        let mut col = Vec::new();
        let mut val = Vec::new();
        row_ptr.push(0);
        for r in rows {
            for (c, v) in r {
                col.push(c as u32);
                val.push(v);
            }
            row_ptr.push(col.len());
        }
        SparseMatrix { n, row_ptr, col, val }
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.val.len()
    }

    /// The matrix without its first row and column (the followers' block
    /// `L₁` of a leader-follower Laplacian).
    pub fn drop_first(&self) -> Self {
        let rows = (1..self.n)
            .map(|i| {
                self.row(i)
                    .filter(|&(c, _)| c > 0)
                    .map(|(c, v)| (c - 1, v))
                    .collect()
            })
            .collect();
        Self::from_rows(self.n - 1, rows)
    }

    /// The entries `(column, value)` of row `i`.
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
        self.col[s..e]
            .iter()
            .map(|&c| c as usize)
            .zip(self.val[s..e].iter().copied())
    }

    /// `y = M x`.
    pub fn matvec(&self, x: &[f64], y: &mut [f64]) {
        for (yi, r) in y.iter_mut().zip(self.row_ptr.windows(2)).take(self.n) {
            let (cols, vals) = (&self.col[r[0]..r[1]], &self.val[r[0]..r[1]]);
            *yi = cols
                .iter()
                .zip(vals)
                .fold(0.0, |acc, (&c, &v)| acc + v * x[c as usize]);
        }
    }

    /// Dense copy.
    pub fn to_dense(&self) -> Matrix {
        let mut m = Matrix::zeros(self.n, self.n);
        for i in 0..self.n {
            for (c, v) in self.row(i) {
                m[(i, c)] += v;
            }
        }
        m
    }

    /// Whether the matrix equals its transpose.
    pub fn is_symmetric(&self) -> bool {
        (0..self.n).all(|i| self.row(i).all(|(c, v)| self.get(c, i) == v))
    }

    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.row(i).find(|&(c, _)| c == j).map_or(0.0, |(_, v)| v)
    }

    /// Largest Gershgorin radius bound `max_i Σ_j |m_ij|`, an upper bound on
    /// every eigenvalue's modulus.
    pub fn gershgorin_bound(&self) -> f64 {
        (0..self.n)
            .map(|i| self.row(i).map(|(_, v)| v.abs()).sum::<f64>())
            .fold(0.0, f64::max)
    }

    /// `c·I + s·M` restricted to the leading `keep` rows and columns, as a
    /// faer sparse matrix (for Cholesky factorisation).
    pub fn to_faer_shifted(&self, keep: usize, s: f64, c: f64) -> SparseColMat<usize, f64> {
        let mut t = Vec::with_capacity(self.nnz() + keep);
        for i in 0..keep {
            t.push(Triplet::new(i, i, c));
            for (j, v) in self.row(i) {
                if j < keep {
                    t.push(Triplet::new(i, j, s * v));
                }
            }
        }
        SparseColMat::try_new_from_triplets(keep, keep, &t).expect("indices are in range")
    }
}
