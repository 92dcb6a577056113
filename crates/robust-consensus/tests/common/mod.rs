//! The dense Kronecker reference of the second-moment operator, built from
//! the graph, the channels and the design independently of `exact::model`
//! (shared by the exact analysis' tests and the Markov-switching ones).
#![allow(dead_code)]

use robust_consensus::channel::Coupling;
use robust_consensus::design::Design;
use robust_consensus::graph::Topology;
use robust_consensus::linalg::{Matrix, spectral_radius};
use robust_consensus::scenario::Scenario;

/// The dense reference: `T₀`, `T₁` (power-1 terms) and `T₂` (input × link)
/// as Kronecker matrices on an orthonormal basis of the disagreement space.
pub struct Dense {
    /// `Ā` on the basis (ρ(T₀) = ρ(Ā)²).
    pub a0: Matrix,
    pub t0: Matrix,
    pub t1: Matrix,
    pub t2: Matrix,
}

pub fn kron(a: &Matrix, b: &Matrix) -> Matrix {
    Matrix::from_fn(a.nrows() * b.nrows(), a.ncols() * b.ncols(), |i, j| {
        a[(i / b.nrows(), j / b.ncols())] * b[(i % b.nrows(), j % b.ncols())]
    })
}

pub fn dense(s: &Scenario, d: &Design) -> Dense {
    let g = &s.graph;
    let n = s.agent.states();
    let na = g.agents();
    let lf = g.topology() == Topology::LeaderFollower;
    let bk = &s.agent.b * &d.k;
    let alpha = d.alpha;
    let ch = &s.channels;
    // Full coordinates (all agents), then restrict.
    let dim = na * n;
    let block = |e: &Matrix| kron(e, &bk);
    let mut lmu = Matrix::zeros(na, na);
    for (li, l) in g.links().iter().enumerate() {
        if lf && l.to == 0 {
            continue;
        }
        lmu[(l.to, l.to)] += ch.link_mean()[li];
        lmu[(l.to, l.from)] -= ch.link_mean()[li];
    }
    let mut abar = kron(&Matrix::identity(na, na), &s.agent.a);
    abar += crate_scale(&block(&lmu), alpha);
    // Noise matrices with their variances and powers.
    let mut terms: Vec<(Matrix, f64, u8)> = Vec::new();
    let unit = |i: usize, j: usize| Matrix::from_fn(na, na, |r, c| if r == i && c == j { 1.0 } else { 0.0 });
    let reciprocal = ch.coupling() == Coupling::Reciprocal;
    let mut seen = std::collections::HashSet::new();
    for (li, l) in g.links().iter().enumerate() {
        if lf && l.to == 0 {
            continue;
        }
        let (i, j) = (l.to, l.from);
        let (mu, var, vin) = (ch.link_mean()[li], ch.link_variance()[li], ch.input_variance()[i]);
        let e_link = &unit(i, i) - &unit(i, j);
        if var > 0.0 {
            if reciprocal {
                if seen.insert((i.min(j), i.max(j))) {
                    let e = &(&unit(i, i) - &unit(i, j)) + &(&unit(j, j) - &unit(j, i));
                    terms.push((crate_scale(&block(&e), alpha * mu), var, 1));
                }
            } else {
                terms.push((crate_scale(&block(&e_link), alpha * mu), var, 1));
            }
            if vin > 0.0 {
                terms.push((crate_scale(&block(&e_link), alpha * mu), var * vin, 2));
            }
        }
    }
    for i in 0..na {
        let vin = ch.input_variance()[i];
        if vin > 0.0 && !(lf && i == 0) {
            let row = Matrix::from_fn(na, na, |r, c| if r == i { lmu[(i, c)] } else { 0.0 });
            terms.push((crate_scale(&block(&row), alpha), vin, 1));
        }
    }
    // Basis of the disagreement space.
    let basis = if lf {
        // e = x_f − x_leader: x = [0; e] embedding with the leader pinned at 0.
        Matrix::from_fn(dim, dim - n, |r, c| if r == c + n { 1.0 } else { 0.0 })
    } else {
        // Orthonormal basis of 1⊥ by Gram–Schmidt on e_1 − e_k.
        let mut q: Vec<Vec<f64>> = Vec::new();
        for k in 1..na {
            let mut v = vec![0.0; na];
            v[0] = 1.0;
            v[k] = -1.0;
            for u in &q {
                let p: f64 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(x, y)| *x -= p * y);
            }
            let nv = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            v.iter_mut().for_each(|x| *x /= nv);
            q.push(v);
        }
        let qm = Matrix::from_fn(na, na - 1, |r, c| q[c][r]);
        kron(&qm, &Matrix::identity(n, n))
    };
    let restrict = |m: &Matrix| basis.transpose() * (m * &basis);
    let a0 = restrict(&abar);
    let t0 = kron(&a0, &a0);
    let r = t0.nrows();
    let (mut t1, mut t2) = (Matrix::zeros(r, r), Matrix::zeros(r, r));
    for (m, var, power) in &terms {
        let ar = restrict(m);
        let k = crate_scale(&kron(&ar, &ar), *var);
        if *power == 1 {
            t1 += k;
        } else {
            t2 += k;
        }
    }
    Dense { a0, t0, t1, t2 }
}

pub fn crate_scale(m: &Matrix, s: f64) -> Matrix {
    robust_consensus::linalg::scale(m.as_ref(), s)
}

impl Dense {
    pub fn radius(&self, s: f64) -> f64 {
        let m = &(&self.t0 + &crate_scale(&self.t1, s)) + &crate_scale(&self.t2, s * s);
        spectral_radius(m.as_ref())
    }
    /// Mean-square stability at scale `s` by Lyapunov: `(I − T)x = vec I`
    /// has a positive definite solution (T is a positive map).
    pub fn stable(&self, s: f64) -> bool {
        let t = &(&self.t0 + &crate_scale(&self.t1, s)) + &crate_scale(&self.t2, s * s);
        let r = t.nrows();
        let dim = (r as f64).sqrt().round() as usize;
        let lhs = &Matrix::identity(r, r) - &t;
        let rhs = Matrix::from_fn(r, 1, |i, _| if i / dim == i % dim { 1.0 } else { 0.0 });
        let Some(x) = robust_consensus::linalg::solve(lhs.as_ref(), rhs.as_ref()) else {
            return false;
        };
        let xm = Matrix::from_fn(dim, dim, |i, j| x[(i * dim + j, 0)]);
        robust_consensus::linalg::is_positive_definite(xm.as_ref())
    }

    /// `s*` by bisection on the dense Lyapunov test.
    pub fn critical_scale(&self) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        while self.stable(hi) {
            lo = hi;
            hi *= 2.0;
        }
        while hi - lo > 1e-11 * hi {
            let mid = 0.5 * (lo + hi);
            if self.stable(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}
