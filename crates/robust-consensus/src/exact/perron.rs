//! The Perron root of a nonnegative matrix with verified Collatz–Wielandt
//! bounds.
//!
//! For `M ≥ 0` and `x > 0`: `ρ(M) ≤ max_i (Mx)_i/x_i`; for `w ≥ 0`,
//! `w ≠ 0`: `ρ(M) ≥ min_{i: w_i > 0} (Mw)_i/w_i`. Both bounds are evaluated
//! here with the rounding error of `Mx` bounded (`|fl(Mx) − Mx| ≤ γ_d Mx`
//! for nonnegative data), so a bracket returned is a fact about the matrix
//! it was given, whatever the vector and however it was found.
//!
//! The vectors: the matrix is first cut into the irreducible diagonal
//! blocks of its Frobenius normal form ([`super::frobenius`]); a reducible
//! `M` has the largest Perron root of its blocks (exact for blocks of one
//! entry: the defective roots of directed chains need no iteration), so
//! its bracket is the largest of the blocks' verified brackets. In an
//! irreducible block, power iteration on `M + δI` (δ = 1 % of the largest
//! row sum: aperiodic, same Perron vector); where it stalls (a small
//! spectral gap), inverse iteration with a shift above the upper bound,
//! whose iterates `(σI − M)⁻¹x` stay positive.

use faer::linalg::solvers::Solve;

use super::frobenius;
use crate::linalg::Matrix;

/// A Perron root bracket and its vectors.
#[derive(Debug, Clone)]
pub struct Perron {
    /// Verified lower bound.
    pub lower: f64,
    /// Verified upper bound.
    pub upper: f64,
    /// A positive vector whose Collatz–Wielandt upper bound is `upper`,
    /// max-normalised.
    pub vector: Vec<f64>,
    /// A nonnegative vector whose Collatz–Wielandt lower bound is `lower`
    /// (the Perron vector of the dominant block, zero elsewhere).
    pub lower_vector: Vec<f64>,
    /// The number of irreducible diagonal blocks of the matrix's Frobenius
    /// normal form (1: irreducible). When above 1, `upper` is the largest
    /// of the blocks' verified upper bounds (`ρ` of a block triangular
    /// matrix is that of its largest diagonal block) and `vector` is only a
    /// positive start vector.
    pub blocks: usize,
    /// Iterations used.
    pub iterations: usize,
    /// An unverified estimate of the root inside the bracket, when the
    /// bracket may be much wider than the estimate's error (multi-input:
    /// a Perron vector on a face of the cone, [`super::cone`]); None: the
    /// midpoint.
    pub estimate: Option<f64>,
}

impl Perron {
    /// The midpoint estimate.
    pub fn value(&self) -> f64 {
        match self.estimate {
            Some(e) if e.is_finite() => e.clamp(self.lower, self.upper.max(self.lower)),
            _ => 0.5 * (self.lower + self.upper),
        }
    }
}

/// `γ_d = d u/(1 − d u)` with `u` the unit roundoff, doubled for the
/// division by `x_i`.
fn gamma(d: usize) -> f64 {
    let u = f64::EPSILON * 0.5;
    let g = (d as f64 + 2.0) * u;
    2.0 * g / (1.0 - g)
}

/// `y = M x` for `M` dense column-major.
fn apply(m: &Matrix, x: &[f64]) -> Vec<f64> {
    let d = m.nrows();
    let mut y = vec![0.0; d];
    for (j, &xj) in x.iter().enumerate() {
        if xj == 0.0 {
            continue;
        }
        for (yi, mij) in y.iter_mut().zip(m.col(j).iter()) {
            *yi += mij * xj;
        }
    }
    y
}

/// The verified Collatz–Wielandt upper bound of a positive `x`
/// (`+∞` when some `x_i` is not positive and finite).
pub fn upper_bound(m: &Matrix, x: &[f64]) -> f64 {
    if x.iter().any(|&v| !(v > 0.0 && v.is_finite())) {
        return f64::INFINITY;
    }
    let g = gamma(m.nrows());
    let y = apply(m, x);
    y.iter()
        .zip(x)
        .map(|(yi, xi)| yi * (1.0 + g) / xi)
        .fold(0.0, f64::max)
}

/// The verified Collatz–Wielandt lower bound of a nonnegative `w ≠ 0`
/// (0 when `w` is zero, negative or not finite).
pub fn lower_bound(m: &Matrix, w: &[f64]) -> f64 {
    if w.iter().any(|&v| !(v >= 0.0 && v.is_finite())) || w.iter().all(|&v| v == 0.0) {
        return 0.0;
    }
    let g = gamma(m.nrows());
    let y = apply(m, w);
    y.iter()
        .zip(w)
        .filter(|&(_, &wi)| wi > 0.0)
        .map(|(yi, wi)| (yi * (1.0 - g) / wi).max(0.0))
        .fold(f64::INFINITY, f64::min)
}

/// The Perron root of `M(θ)` on the noise coordinates of agents with
/// `inputs` inputs: [`perron`] (nonnegative matrix) for one input, the
/// PSD-cone version [`super::cone::perron`] for more.
pub fn perron_of(inputs: usize, m: &Matrix, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    if inputs == 1 {
        perron(m, x0, tol, max_iter)
    } else {
        super::cone::perron(m, inputs, x0, tol, max_iter)
    }
}

/// Perron root of `m` (square, nonnegative), from the start vector `x0`
/// (positive; `None`: all ones), to relative width `tol` where the
/// iteration gets there; the bracket is verified in any case.
pub fn perron(m: &Matrix, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    let d = m.nrows();
    let blocks = frobenius::components(d, |i| (0..d).filter(move |&j| m[(i, j)] > 0.0));
    if blocks.len() <= 1 {
        return irreducible(m, x0, tol, max_iter);
    }
    let mut lower = -1.0f64;
    let mut lower_vector = vec![0.0; d];
    let mut top = 0.0f64;
    let mut iterations = 0;
    for b in &blocks {
        let (l, u, v) = if b.len() == 1 {
            let v = m[(b[0], b[0])];
            (v, v, vec![1.0])
        } else {
            let sub = Matrix::from_fn(b.len(), b.len(), |i, j| m[(b[i], b[j])]);
            let warm: Option<Vec<f64>> = x0.map(|x| b.iter().map(|&i| x[i]).collect());
            let p = irreducible(&sub, warm.as_deref(), tol, max_iter);
            iterations += p.iterations;
            (p.lower, p.upper, p.lower_vector)
        };
        top = top.max(u);
        if l > lower {
            lower = l;
            lower_vector.iter_mut().for_each(|x| *x = 0.0);
            for (&i, &vi) in b.iter().zip(&v) {
                lower_vector[i] = vi;
            }
        }
    }
    // Verified on the whole matrix (the block bounds are the same numbers).
    lower = lower_bound(m, &lower_vector).max(0.0);
    Perron {
        lower: lower.min(top),
        upper: top,
        vector: positive_vector(m, top),
        lower_vector,
        blocks: blocks.len(),
        iterations,
        estimate: None,
    }
}

/// A positive vector for a reducible `m` with block roots at most `top`
/// (a warm start): `(cI − m)⁻¹1` for `c` a little above `top`, else ones.
/// Its Collatz–Wielandt bound need not be tight: for a defective root a
/// positive `x` with `max (Mx)_i/x_i ≤ ρ + δ` needs entries spread over
/// `δ^(size − 1)`, beyond floating point for a chain; the upper bound of a
/// reducible matrix is the largest of its blocks' instead.
fn positive_vector(m: &Matrix, top: f64) -> Vec<f64> {
    let d = m.nrows();
    let ones = Matrix::from_fn(d, 1, |_, _| 1.0);
    let c = top * (1.0 + 1e-3) + f64::MIN_POSITIVE;
    let shifted = Matrix::from_fn(d, d, |i, j| if i == j { c } else { 0.0 } - m[(i, j)]);
    let sol = shifted.partial_piv_lu().solve(ones.as_ref());
    let norm = (0..d).map(|i| sol[(i, 0)]).fold(0.0, f64::max);
    if norm > 0.0 && norm.is_finite() && (0..d).all(|i| sol[(i, 0)] > 0.0) {
        (0..d).map(|i| (sol[(i, 0)] / norm).max(1e-300)).collect()
    } else {
        vec![1.0; d]
    }
}

/// Power iteration, then inverse iteration where it stalls.
/// The best verified bounds seen so far and the vectors that gave them.
struct Best {
    lo: f64,
    hi: f64,
    lo_vec: Vec<f64>,
    hi_vec: Vec<f64>,
}

impl Best {
    /// Keeps `lo` and `hi` (bounds verified for `x`) where they improve.
    fn offer(&mut self, lo: f64, hi: f64, x: &[f64]) {
        if lo > self.lo {
            self.lo = lo;
            self.lo_vec.clear();
            self.lo_vec.extend_from_slice(x);
        }
        if hi < self.hi {
            self.hi = hi;
            self.hi_vec.clear();
            self.hi_vec.extend_from_slice(x);
        }
    }

    /// Whether the bracket is within the tolerance (with the rounding of
    /// the bounds, `3γ`).
    fn tight(&self, tol: f64, g: f64) -> bool {
        self.hi - self.lo <= (tol + 3.0 * g) * self.hi
    }
}

fn irreducible(m: &Matrix, x0: Option<&[f64]>, tol: f64, max_iter: usize) -> Perron {
    let d = m.nrows();
    if d == 0 {
        return Perron {
            lower: 0.0,
            upper: 0.0,
            vector: Vec::new(),
            lower_vector: Vec::new(),
            blocks: 0,
            iterations: 0,
            estimate: None,
        };
    }
    let row_max = (0..d)
        .map(|i| (0..d).map(|j| m[(i, j)]).sum::<f64>())
        .fold(0.0, f64::max);
    if row_max == 0.0 {
        return Perron {
            lower: 0.0,
            upper: 0.0,
            vector: vec![1.0; d],
            lower_vector: vec![1.0; d],
            blocks: 1,
            iterations: 0,
            estimate: None,
        };
    }
    let shift = 0.01 * row_max;
    let mut x: Vec<f64> = match x0 {
        Some(v) if v.len() == d && v.iter().all(|&a| a > 0.0 && a.is_finite()) => v.to_vec(),
        _ => vec![1.0; d],
    };
    let mut best = Best {
        lo: 0.0,
        hi: f64::INFINITY,
        lo_vec: x.clone(),
        hi_vec: x.clone(),
    };
    let mut it = 0;
    let g = gamma(d);
    // Power iteration: stop at the tolerance, or after the cap when the
    // bracket stops tightening (then inverse iteration takes over).
    let cap = max_iter.min(1000);
    while it < cap {
        it += 1;
        let y = apply(m, &x);
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for (yi, xi) in y.iter().zip(&x) {
            let r = yi / xi;
            lo = lo.min(r * (1.0 - g));
            hi = hi.max(r * (1.0 + g));
        }
        best.offer(lo, hi, &x);
        if best.tight(tol, g) {
            break;
        }
        let mut norm = 0.0f64;
        for (xi, yi) in x.iter_mut().zip(&y) {
            *xi = yi + shift * *xi;
            norm = norm.max(*xi);
        }
        if !(norm > 0.0 && norm.is_finite()) {
            break;
        }
        // Keep every entry positive (underflow in nearly decoupled parts).
        x.iter_mut().for_each(|v| *v = (*v / norm).max(1e-300));
    }
    if !best.tight(tol, g) {
        // Inverse iteration with σ above the upper bound: (σI − M)⁻¹ > 0.
        for _ in 0..4 {
            let sigma = best.hi * (1.0 + 1e-10);
            let shifted = Matrix::from_fn(d, d, |i, j| if i == j { sigma } else { 0.0 } - m[(i, j)]);
            let lu = shifted.partial_piv_lu();
            let mut v = best.hi_vec.clone();
            let before = (best.lo, best.hi);
            for _ in 0..6 {
                it += 1;
                let rhs = Matrix::from_fn(d, 1, |i, _| v[i]);
                let sol = lu.solve(rhs.as_ref());
                let norm = (0..d).map(|i| sol[(i, 0)]).fold(0.0, f64::max);
                if !(norm > 0.0 && norm.is_finite()) {
                    break;
                }
                v = (0..d).map(|i| (sol[(i, 0)] / norm).max(1e-300)).collect();
                best.offer(lower_bound(m, &v), upper_bound(m, &v), &v);
                if best.tight(tol, g) {
                    break;
                }
            }
            if best.tight(tol, g) || (best.lo, best.hi) == before {
                break;
            }
        }
    }
    Perron {
        lower: best.lo.min(best.hi),
        upper: best.hi,
        vector: best.hi_vec,
        lower_vector: best.lo_vec,
        blocks: 1,
        iterations: it,
        estimate: None,
    }
}
