//! The closed loop as a linear system with multiplicative white noise, in
//! disagreement coordinates (see the module docs of [`super`]).

use std::collections::{HashMap, HashSet};

use crate::channel::{Channels, Coupling};
use crate::graph::{Graph, Topology};
use crate::linalg::Matrix;

/// A sparse vector over the reduced agents.
pub type Sparse = Vec<(usize, f64)>;

/// One noise term `w · (u uᵀ ⊗ b bᵀ)`-shaped: `A_c = u vᵀ ⊗ b kᵀ` scaled so
/// that its contribution to `T(X)` is `w (u ⊗ b)(v ⊗ k)ᵀ X (v ⊗ k)(u ⊗ b)ᵀ`.
#[derive(Debug, Clone)]
pub struct NoiseTerm {
    /// The group (the `u` vector) it enters through.
    pub group: usize,
    /// `v`: which combination of agent states it reads.
    pub v: Sparse,
    /// `w = α²μ²σ²` (links), `α²σ̃²` (inputs), `α²μ²σ²σ̃²` (cross terms).
    pub w: f64,
    /// How `w` scales when every variance is multiplied by `s`: `s^power`.
    pub power: u8,
}

/// The second-moment model of a scenario's disagreement.
#[derive(Debug, Clone)]
pub struct MomentModel {
    /// Reduced agents: `N` (undirected, directed) or `N − 1` followers.
    pub agents: usize,
    /// Agent states `n`.
    pub n: usize,
    /// `A`.
    pub a: Matrix,
    /// Agent inputs `m`.
    pub m: usize,
    /// `B` by columns: `b[p·n + r] = B[r, p]` (single input: the column `b`).
    pub b: Vec<f64>,
    /// `K` by rows: `k[p·n + c] = K[p, c]` (single input: the row `kᵀ`).
    pub k: Vec<f64>,
    /// α.
    pub alpha: f64,
    /// `L_μ` in reduced coordinates, by rows.
    pub laplacian: Vec<Sparse>,
    /// Whether the projection Π = (I − 11ᵀ/N) ⊗ I applies
    /// (`coordinates == Coordinates::Projected`).
    pub projected: bool,
    /// The coordinates of the disagreement.
    pub coordinates: Coordinates,
    /// Whether `L_μ` is symmetric (the fast path applies).
    pub symmetric: bool,
    /// The `u` vectors of the groups.
    pub groups: Vec<Sparse>,
    /// The noise terms.
    pub terms: Vec<NoiseTerm>,
}

/// The coordinates in which the disagreement is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coordinates {
    /// `ξ = Πx`, `Π = (I − 11ᵀ/N) ⊗ I` (symmetric `L_μ`): `N` agents.
    Projected,
    /// `e_i = x_i − x_leader` over the followers (leader-follower).
    Leader,
    /// `e_i = x_i − x_r`, `i ≠ r` (directed graphs, unequal means): the
    /// quotient of the state space by the consensus subspace, like `Πx`,
    /// so the same spectrum; `D = ‖Πx‖²` is read off `e` as
    /// `Σ‖e_i‖² − ‖Σ e_i‖²/N`.
    Reference(usize),
}

impl MomentModel {
    /// The reference agent `r` of `e_i = x_i − x_r` (the leader included).
    pub fn reference(&self) -> Option<usize> {
        match self.coordinates {
            Coordinates::Projected => None,
            Coordinates::Leader => Some(0),
            Coordinates::Reference(r) => Some(r),
        }
    }

    /// The full-coordinate agent of reduced agent `i`.
    pub fn agent_of(&self, i: usize) -> usize {
        match self.reference() {
            Some(r) if i >= r => i + 1,
            _ => i,
        }
    }
}

/// Why the exact analysis does not apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotCovered {
    /// Bursty channels.
    #[error(
        "Gilbert–Elliott (bursty) channels are correlated in time: the second-moment recursion of white noise does not describe them"
    )]
    NotWhite,
}

impl MomentModel {
    /// The model of `graph` with `channels`, agent `(a, b)`, gain `k` (a
    /// `1 × n` matrix) and α.
    ///
    /// The coordinates of the disagreement ([`Coordinates`]): the orthogonal
    /// projection `ξ = Πx` when `L_μ` is symmetric (the modal path needs
    /// it); otherwise the differences `e_i = x_i − x_r` to a reference agent
    /// `r` (the leader; for directed graphs an agent that hears nobody, the
    /// root of a directed tree or path, else agent 1). In the second form a
    /// directed tree's closed loop is block triangular with exact zeros, so
    /// the reducible structure of `M(θ)` survives rounding (the orthogonal
    /// projection would fill every entry with rounding noise, and the
    /// defective Perron root of a chain turns noise of 1e-17 into errors of
    /// ε^(1/(N−1)) in ρ).
    pub fn new(
        graph: &Graph,
        channels: &Channels,
        a: &Matrix,
        b: &Matrix,
        k: &Matrix,
        alpha: f64,
    ) -> Result<Self, NotCovered> {
        Self::build(graph, channels, a, b, k, alpha, false)
    }

    /// The same model written in reference coordinates `e_i = x_i − x_r`
    /// also when `L_μ` is symmetric (for certificates, [`super::certificate`]).
    pub fn new_in_reference(
        graph: &Graph,
        channels: &Channels,
        a: &Matrix,
        b: &Matrix,
        k: &Matrix,
        alpha: f64,
    ) -> Result<Self, NotCovered> {
        Self::build(graph, channels, a, b, k, alpha, true)
    }

    fn build(
        graph: &Graph,
        channels: &Channels,
        a: &Matrix,
        b: &Matrix,
        k: &Matrix,
        alpha: f64,
        force_reference: bool,
    ) -> Result<Self, NotCovered> {
        if !channels.is_white() {
            return Err(NotCovered::NotWhite);
        }
        let n = a.nrows();
        let na = graph.agents();
        let lf = graph.topology() == Topology::LeaderFollower;
        let links = graph.links();
        let mean = channels.link_mean();
        let var = channels.link_variance();
        let input = channels.input_variance();
        // Whether agent i's input reads link `l` (the leader listens to nobody).
        let listens = |to: usize| !(lf && to == 0);
        // L_μ in full coordinates.
        let mut full: Vec<HashMap<usize, f64>> = vec![HashMap::new(); na];
        for (li, l) in links.iter().enumerate() {
            if !listens(l.to) {
                continue;
            }
            *full[l.to].entry(l.to).or_insert(0.0) += mean[li];
            *full[l.to].entry(l.from).or_insert(0.0) -= mean[li];
        }
        let full: Vec<Sparse> = full
            .into_iter()
            .map(|row| {
                let mut r: Sparse = row.into_iter().filter(|&(_, v)| v != 0.0).collect();
                r.sort_by_key(|&(j, _)| j);
                r
            })
            .collect();
        let symmetric_full = full
            .iter()
            .enumerate()
            .all(|(i, row)| row.iter().all(|&(j, v)| get(&full[j], i) == v));
        let coordinates = if lf {
            Coordinates::Leader
        } else if symmetric_full && !force_reference {
            Coordinates::Projected
        } else {
            Coordinates::Reference(full.iter().position(Vec::is_empty).unwrap_or(0))
        };
        let reference = match coordinates {
            Coordinates::Projected => None,
            Coordinates::Leader => Some(0),
            Coordinates::Reference(r) => Some(r),
        };
        let agents = na - usize::from(reference.is_some());
        // Reduced index of an agent (None: the reference, whose e is 0).
        let red = |i: usize| match reference {
            None => Some(i),
            Some(r) if i == r => None,
            Some(r) => Some(if i < r { i } else { i - 1 }),
        };
        // v: a linear form on x with v·1 = 0, read on e (the reference drops out).
        let form = |v: &Sparse| -> Sparse {
            v.iter()
                .filter_map(|&(j, c)| red(j).map(|jj| (jj, c)))
                .filter(|&(_, c)| c != 0.0)
                .collect()
        };
        // u: where an input perturbation enters; e_l = x_l − x_r moves by u_l − u_r.
        let entry = |u: &Sparse| -> Sparse {
            let ur = reference.map_or(0.0, |r| get(u, r));
            let mut out: Sparse = if ur == 0.0 {
                u.iter().filter_map(|&(j, c)| red(j).map(|jj| (jj, c))).collect()
            } else {
                (0..agents).map(|l| (l, -ur)).collect::<Vec<_>>()
            };
            if ur != 0.0 {
                for &(j, c) in u {
                    if let Some(jj) = red(j) {
                        out[jj].1 += c;
                    }
                }
            }
            out.retain(|&(_, c)| c != 0.0);
            out
        };
        let mut laplacian: Vec<Sparse> = Vec::with_capacity(agents);
        for i in 0..na {
            if red(i).is_none() {
                continue;
            }
            // Row i of L_μ less the reference's row (its input moves every e_l).
            let mut row: HashMap<usize, f64> = HashMap::new();
            for &(j, v) in &full[i] {
                if let Some(jj) = red(j) {
                    *row.entry(jj).or_insert(0.0) += v;
                }
            }
            if let Some(r) = reference {
                for &(j, v) in &full[r] {
                    if let Some(jj) = red(j) {
                        *row.entry(jj).or_insert(0.0) -= v;
                    }
                }
            }
            let mut r: Sparse = row.into_iter().filter(|&(_, v)| v != 0.0).collect();
            r.sort_by_key(|&(j, _)| j);
            laplacian.push(r);
        }
        let symmetric = !matches!(coordinates, Coordinates::Reference(_))
            && laplacian
                .iter()
                .enumerate()
                .all(|(i, row)| row.iter().all(|&(j, v)| get(&laplacian[j], i) == v));
        let a2 = alpha * alpha;
        // Terms in full coordinates: (u, v, w, power).
        let mut raw: Vec<(Sparse, Sparse, f64, u8)> = Vec::new();
        let mut edges_seen: HashSet<(usize, usize)> = HashSet::new();
        for (li, l) in links.iter().enumerate() {
            if !listens(l.to) {
                continue;
            }
            let (i, j) = (l.to, l.from);
            let w = a2 * mean[li] * mean[li] * var[li];
            let vin = input[i];
            if w <= 0.0 {
                continue;
            }
            let diff: Sparse = vec![(i, 1.0), (j, -1.0)];
            if channels.coupling() == Coupling::Reciprocal && listens(j) {
                // One term per edge, entering through e_i − e_j; added once.
                if edges_seen.insert((i.min(j), i.max(j))) {
                    let e: Sparse = vec![(i.min(j), 1.0), (i.max(j), -1.0)];
                    raw.push((e.clone(), e, w, 1));
                }
            } else {
                raw.push((vec![(i, 1.0)], diff.clone(), w, 1));
            }
            if vin > 0.0 {
                // Input × link: Δ̃_i Δ_ij (NOTES.md §8), through e_i.
                raw.push((vec![(i, 1.0)], diff, w * vin, 2));
            }
        }
        for (i, row) in full.iter().enumerate() {
            let vin = input[i];
            if vin > 0.0 && listens(i) && !row.is_empty() {
                raw.push((vec![(i, 1.0)], row.clone(), a2 * vin, 1));
            }
        }
        // Groups: the distinct u in reduced coordinates that some term
        // enters through (the others are zero rows of M(θ), which only add
        // eigenvalues 0 and spoil the Collatz–Wielandt lower bound).
        let mut groups: Vec<Sparse> = Vec::new();
        let mut index: HashMap<Vec<(usize, u64)>, usize> = HashMap::new();
        let mut terms = Vec::new();
        for (u, v, w, power) in raw {
            let (u, v) = (entry(&u), form(&v));
            if u.is_empty() || v.is_empty() {
                continue;
            }
            let key: Vec<(usize, u64)> = u.iter().map(|&(j, c)| (j, c.to_bits())).collect();
            let group = *index.entry(key).or_insert_with(|| {
                groups.push(u);
                groups.len() - 1
            });
            terms.push(NoiseTerm { group, v, w, power });
        }
        Ok(MomentModel {
            agents,
            n,
            a: a.clone(),
            m: b.ncols(),
            b: (0..b.ncols() * n).map(|i| b[(i % n, i / n)]).collect(),
            k: (0..b.ncols() * n).map(|i| k[(i / n, i % n)]).collect(),
            alpha,
            laplacian,
            projected: coordinates == Coordinates::Projected,
            coordinates,
            symmetric,
            groups,
            terms,
        })
    }

    /// `L_μ` as a dense matrix.
    pub fn laplacian_dense(&self) -> Matrix {
        let mut m = Matrix::zeros(self.agents, self.agents);
        for (i, row) in self.laplacian.iter().enumerate() {
            for &(j, v) in row {
                m[(i, j)] = v;
            }
        }
        m
    }

    /// `F(λ) = A + αλ BK` (real λ).
    pub fn closed_loop(&self, lambda: f64) -> Matrix {
        let n = self.n;
        if self.m == 1 {
            return Matrix::from_fn(n, n, |r, c| {
                self.a[(r, c)] + self.alpha * lambda * self.b[r] * self.k[c]
            });
        }
        Matrix::from_fn(n, n, |r, c| self.a[(r, c)] + self.alpha * lambda * self.bk(r, c))
    }

    /// `(BK)[r, c] = Σ_p B[r, p] K[p, c]`.
    pub fn bk(&self, r: usize, c: usize) -> f64 {
        let n = self.n;
        (0..self.m).map(|p| self.b[p * n + r] * self.k[p * n + c]).sum()
    }

    /// `K` as an `m × n` matrix.
    pub fn k_matrix(&self) -> Matrix {
        Matrix::from_fn(self.m, self.n, |p, c| self.k[p * self.n + c])
    }

    /// The size `q = m(m + 1)/2` of one group's block of noise
    /// coordinates (the upper triangle of a symmetric `m × m` matrix).
    pub fn block(&self) -> usize {
        self.m * (self.m + 1) / 2
    }

    /// Noise terms with `w` scaled by `s^power` (every variance times `s`).
    pub fn scaled(&self, s: f64) -> MomentModel {
        let mut m = self.clone();
        for t in &mut m.terms {
            t.w *= s.powi(i32::from(t.power));
        }
        m
    }

    /// Whether any noise term is present.
    pub fn has_noise(&self) -> bool {
        self.terms.iter().any(|t| t.w > 0.0)
    }
}

fn get(row: &Sparse, j: usize) -> f64 {
    row.iter().find(|&&(c, _)| c == j).map_or(0.0, |&(_, v)| v)
}
