//! The closed loop as a linear system with multiplicative white noise, in
//! disagreement coordinates (see the module docs of [`super`]).

use std::collections::HashMap;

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
    /// `B` (single input: a column).
    pub b: Vec<f64>,
    /// `K` (a row).
    pub k: Vec<f64>,
    /// α.
    pub alpha: f64,
    /// `L_μ` in reduced coordinates, by rows.
    pub laplacian: Vec<Sparse>,
    /// Whether the projection Π = (I − 11ᵀ/N) ⊗ I applies.
    pub projected: bool,
    /// Whether `L_μ` is symmetric (the fast path applies).
    pub symmetric: bool,
    /// The `u` vectors of the groups.
    pub groups: Vec<Sparse>,
    /// The noise terms.
    pub terms: Vec<NoiseTerm>,
}

/// Why the exact analysis does not apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotCovered {
    /// Multi-input agents.
    #[error("the exact analysis covers single-input agents (m = 1); this scenario has m = {0}")]
    MultiInput(usize),
    /// Bursty channels.
    #[error(
        "Gilbert–Elliott (bursty) channels are correlated in time: the second-moment recursion of white noise does not describe them"
    )]
    NotWhite,
}

impl MomentModel {
    /// The model of `graph` with `channels`, agent `(a, b)`, gain `k` (a
    /// `1 × n` matrix) and α.
    pub fn new(
        graph: &Graph,
        channels: &Channels,
        a: &Matrix,
        b: &Matrix,
        k: &Matrix,
        alpha: f64,
    ) -> Result<Self, NotCovered> {
        if b.ncols() != 1 {
            return Err(NotCovered::MultiInput(b.ncols()));
        }
        if !channels.is_white() {
            return Err(NotCovered::NotWhite);
        }
        let n = a.nrows();
        let lf = graph.topology() == Topology::LeaderFollower;
        let off = usize::from(lf);
        let agents = graph.agents() - off;
        // Reduced index of an agent (None: the leader, whose e is 0).
        let red = |i: usize| if lf { i.checked_sub(1) } else { Some(i) };
        let links = graph.links();
        let mean = channels.link_mean();
        let var = channels.link_variance();
        let input = channels.input_variance();
        let mut lap: Vec<HashMap<usize, f64>> = vec![HashMap::new(); agents];
        for (li, l) in links.iter().enumerate() {
            let Some(i) = red(l.to) else { continue };
            *lap[i].entry(i).or_insert(0.0) += mean[li];
            if let Some(j) = red(l.from) {
                *lap[i].entry(j).or_insert(0.0) -= mean[li];
            }
        }
        let laplacian: Vec<Sparse> = lap
            .into_iter()
            .map(|row| {
                let mut r: Sparse = row.into_iter().filter(|&(_, v)| v != 0.0).collect();
                r.sort_by_key(|&(j, _)| j);
                r
            })
            .collect();
        let symmetric = laplacian
            .iter()
            .enumerate()
            .all(|(i, row)| row.iter().all(|&(j, v)| get(&laplacian[j], i) == v));
        let a2 = alpha * alpha;
        let mut groups: Vec<Sparse> = (0..agents).map(|i| vec![(i, 1.0)]).collect();
        let mut edge_group: HashMap<(usize, usize), usize> = HashMap::new();
        let mut terms = Vec::new();
        let diff = |i: usize, j: Option<usize>| -> Sparse {
            match j {
                Some(j) => vec![(i, 1.0), (j, -1.0)],
                None => vec![(i, 1.0)],
            }
        };
        for (li, l) in links.iter().enumerate() {
            let Some(i) = red(l.to) else { continue };
            let j = red(l.from);
            let w = a2 * mean[li] * mean[li] * var[li];
            let vin = input[l.to];
            if w > 0.0 {
                if channels.coupling() == Coupling::Reciprocal && j.is_some() {
                    let jj = j.unwrap_or(0);
                    let key = (i.min(jj), i.max(jj));
                    // One term per edge, entering through e_i − e_j; added once.
                    if let std::collections::hash_map::Entry::Vacant(e) = edge_group.entry(key) {
                        e.insert(groups.len());
                        let g = groups.len();
                        groups.push(vec![(key.0, 1.0), (key.1, -1.0)]);
                        terms.push(NoiseTerm {
                            group: g,
                            v: vec![(key.0, 1.0), (key.1, -1.0)],
                            w,
                            power: 1,
                        });
                    }
                } else {
                    terms.push(NoiseTerm {
                        group: i,
                        v: diff(i, j),
                        w,
                        power: 1,
                    });
                }
                if vin > 0.0 {
                    // Input × link: Δ̃_i Δ_ij (NOTES.md §8), through e_i.
                    terms.push(NoiseTerm {
                        group: i,
                        v: diff(i, j),
                        w: w * vin,
                        power: 2,
                    });
                }
            }
        }
        for i in 0..agents {
            let vin = input[i + off];
            if vin > 0.0 && !laplacian[i].is_empty() {
                terms.push(NoiseTerm {
                    group: i,
                    v: laplacian[i].clone(),
                    w: a2 * vin,
                    power: 1,
                });
            }
        }
        // Keep only the groups some term enters through: the others are zero
        // rows of M(θ) and only add eigenvalues 0 (and spoil the
        // Collatz–Wielandt lower bound).
        let mut map = vec![usize::MAX; groups.len()];
        let mut kept = Vec::new();
        for t in &mut terms {
            if map[t.group] == usize::MAX {
                map[t.group] = kept.len();
                kept.push(groups[t.group].clone());
            }
            t.group = map[t.group];
        }
        let groups = kept;
        Ok(MomentModel {
            agents,
            n,
            a: a.clone(),
            b: (0..n).map(|r| b[(r, 0)]).collect(),
            k: (0..n).map(|c| k[(0, c)]).collect(),
            alpha,
            laplacian,
            projected: !lf,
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

    /// `F(λ) = A + αλ b kᵀ` (real λ).
    pub fn closed_loop(&self, lambda: f64) -> Matrix {
        let n = self.n;
        Matrix::from_fn(n, n, |r, c| {
            self.a[(r, c)] + self.alpha * lambda * self.b[r] * self.k[c]
        })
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
