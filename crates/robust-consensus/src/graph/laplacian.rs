//! Sparse Laplacians in compressed-row form.
//!
//! A plain CSR type: the graphs here reach `10⁵` agents, and the operations
//! needed (matrix–vector products, dense conversion for small graphs, and
//! hand-over to faer's sparse Cholesky) do not justify a sparse-matrix crate
//! of their own. The plain Lanczos recurrence of `spectrum.rs` takes its
//! products from a sliced copy (`Sliced`: eight rows side by side, the
//! same bits), whose gathers under AVX-512 made them 1.6 times faster on a
//! random 6-regular graph.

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

    /// The rows in slices of eight for [`Sliced::matvec`].
    pub(super) fn sliced(&self) -> Sliced {
        let slices = self.n.div_ceil(SLICE);
        let mut start = Vec::with_capacity(slices + 1);
        let mut width = Vec::with_capacity(slices);
        let (mut col, mut val) = (Vec::new(), Vec::new());
        start.push(0);
        for s in 0..slices {
            let rows = s * SLICE..((s + 1) * SLICE).min(self.n);
            let w = rows
                .clone()
                .map(|i| self.row_ptr[i + 1] - self.row_ptr[i])
                .max()
                .unwrap_or(0);
            for t in 0..w {
                for i in s * SLICE..(s + 1) * SLICE {
                    match (i < self.n).then(|| self.row_ptr[i] + t) {
                        Some(k) if k < self.row_ptr[i + 1] => {
                            col.push(self.col[k]);
                            val.push(self.val[k]);
                        }
                        _ => {
                            // Padding: a zero times an entry of x (any will do).
                            col.push(i.min(self.n - 1) as u32);
                            val.push(0.0);
                        }
                    }
                }
            }
            width.push(w);
            start.push(col.len());
        }
        Sliced {
            n: self.n,
            start,
            width,
            col,
            val,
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

/// Rows per slice of [`Sliced`].
const SLICE: usize = 8;

/// A [`SparseMatrix`] with its rows in slices of eight, each slice's
/// entries column-major (entry `t` of its eight rows side by side), every
/// row padded with zeros to the longest of its slice (the sliced ELLPACK
/// format, SELL-8): the products of eight rows run side by side, one
/// gather of eight entries of `x` at a time, instead of one chain of
/// dependent adds per row.
#[derive(Debug, Clone)]
pub(super) struct Sliced {
    n: usize,
    start: Vec<usize>,
    width: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

impl Sliced {
    /// `y = M x`, with the bits of [`SparseMatrix::matvec`]: each row's
    /// sum `((0 + v₁x₁) + v₂x₂) + …` in the same order, the padding adding
    /// products `0·x = ±0`, which leave a sum as it was (a sum that starts
    /// at `+0` is never `−0` under rounding to nearest). Under AVX-512F the
    /// eight rows in one register and `x` gathered (a random 6-regular
    /// graph of 10⁴ agents: see the module docs of `spectrum.rs`).
    pub(super) fn matvec(&self, x: &[f64], y: &mut [f64]) {
        assert!(x.len() >= self.n && y.len() >= self.n);
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the processor has AVX-512F (just checked).
            unsafe { self.matvec_avx512(x, y) };
            return;
        }
        self.matvec_portable(x, y);
    }

    /// [`Sliced::matvec`] in portable code.
    fn matvec_portable(&self, x: &[f64], y: &mut [f64]) {
        for (s, w) in self.width.iter().enumerate() {
            let base = self.start[s];
            let mut acc = [0.0; SLICE];
            for t in 0..*w {
                let e = base + t * SLICE;
                for (r, a) in acc.iter_mut().enumerate() {
                    *a += self.val[e + r] * x[self.col[e + r] as usize];
                }
            }
            let rows = (self.n - s * SLICE).min(SLICE);
            y[s * SLICE..s * SLICE + rows].copy_from_slice(&acc[..rows]);
        }
    }

    /// [`Sliced::matvec`] in AVX-512 registers: the same products and sums
    /// (a multiply, then an add: no fused multiply-add).
    ///
    /// # Safety
    /// The processor must support AVX-512F; `x` and `y` hold `n` entries
    /// (asserted by the caller).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn matvec_avx512(&self, x: &[f64], y: &mut [f64]) {
        use std::arch::x86_64::*;
        for (s, &w) in self.width.iter().enumerate() {
            let base = self.start[s];
            assert!(base + w * SLICE <= self.col.len());
            let mut acc = _mm512_setzero_pd();
            for t in 0..w {
                let e = base + t * SLICE;
                // SAFETY: `e + 8 ≤ col.len() = val.len()` (asserted above);
                // every column is below `n ≤ x.len()` (the matrix's).
                unsafe {
                    let idx = _mm256_loadu_si256(self.col.as_ptr().add(e).cast());
                    let g = _mm512_i32gather_pd::<8>(idx, x.as_ptr());
                    let v = _mm512_loadu_pd(self.val.as_ptr().add(e));
                    acc = _mm512_add_pd(acc, _mm512_mul_pd(v, g));
                }
            }
            let rows = (self.n - s * SLICE).min(SLICE);
            let mut out = [0.0; SLICE];
            // SAFETY: `out` holds 8 f64.
            unsafe { _mm512_storeu_pd(out.as_mut_ptr(), acc) };
            y[s * SLICE..s * SLICE + rows].copy_from_slice(&out[..rows]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Sparse rows of irregular lengths (1 to 19 entries, columns at
    /// random, values of both signs and zeros), `n` not a multiple of 8.
    fn irregular(n: usize, seed: u64) -> SparseMatrix {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let rows = (0..n)
            .map(|_| {
                let len = rng.random_range(1..20);
                let mut r: Vec<(usize, f64)> = (0..len)
                    .map(|_| {
                        (
                            rng.random_range(0..n),
                            (rng.random::<f64>() - 0.5).round() * rng.random::<f64>(),
                        )
                    })
                    .collect();
                r.sort_by_key(|e| e.0);
                r
            })
            .collect();
        SparseMatrix::from_rows(n, rows)
    }

    #[test]
    fn sliced_products_have_the_bits_of_the_rows() {
        for (n, seed) in [(1, 1), (7, 2), (8, 3), (9, 4), (203, 5), (1000, 6)] {
            let m = irregular(n, seed);
            let sliced = m.sliced();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 100);
            let x: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
            let (mut a, mut b, mut c) = (vec![f64::NAN; n], vec![f64::NAN; n], vec![f64::NAN; n]);
            m.matvec(&x, &mut a);
            sliced.matvec(&x, &mut b);
            sliced.matvec_portable(&x, &mut c);
            let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "n = {n}");
            assert_eq!(bits(&a), bits(&c), "n = {n}");
        }
    }

    #[test]
    fn the_laplacian_by_counting_matches_its_definition() {
        let links: Vec<Link> = [(0, 1), (1, 0), (2, 0), (1, 2), (3, 1), (0, 3)]
            .iter()
            .map(|&(from, to)| Link { from, to })
            .collect();
        let l = SparseMatrix::laplacian(4, &links).to_dense();
        let want = [
            [2.0, -1.0, -1.0, 0.0],
            [-1.0, 2.0, 0.0, -1.0],
            [0.0, -1.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0, 1.0],
        ];
        for (i, row) in want.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                assert_eq!(l[(i, j)], v, "({i}, {j})");
            }
        }
    }
}
