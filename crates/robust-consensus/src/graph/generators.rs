//! Seeded, reproducible graph families.
//!
//! Every generator returns an undirected edge list `(u, v)`, `u < v`, over
//! nodes `0..n`, without self-loops or repeated edges. Randomness comes from
//! `ChaCha8Rng::seed_from_u64(seed)`, whose stream is fixed by its
//! specification, so a seed gives the same graph on every platform and in
//! every later version of this crate.

use std::collections::HashSet;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A graph family with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Family {
    /// Path `1 – 2 – … – n`.
    Path,
    /// Cycle (n ≥ 3).
    Cycle,
    /// Complete graph.
    Complete,
    /// Star with centre at the first node.
    Star,
    /// `rows × cols` grid (4-neighbour lattice).
    Grid {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
    /// Ring lattice: node `i` joined to `i ± 1, …, i ± neighbors` (mod n).
    RingLattice {
        /// Neighbours per side.
        neighbors: usize,
    },
    /// Uniformly random `degree`-regular graph (pairing model with
    /// rejection of loops and repeated edges, Steger–Wormald).
    RandomRegular {
        /// Degree.
        degree: usize,
        /// Seed.
        seed: u64,
    },
    /// Erdős–Rényi `G(n, p)`.
    ErdosRenyi {
        /// Edge probability.
        p: f64,
        /// Seed.
        seed: u64,
    },
    /// Watts–Strogatz small world: a ring lattice whose far ends are rewired
    /// with probability `rewire`.
    WattsStrogatz {
        /// Neighbours per side of the initial lattice.
        neighbors: usize,
        /// Rewiring probability.
        rewire: f64,
        /// Seed.
        seed: u64,
    },
    /// Random geometric graph: `n` uniform points in the unit square, joined
    /// when closer than `radius`.
    RandomGeometric {
        /// Connection radius.
        radius: f64,
        /// Seed.
        seed: u64,
    },
}

/// Why a family cannot be generated with the given size.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FamilyError {
    /// Too few nodes for the family.
    #[error("the {family} family needs at least {min} agents, found {n}")]
    TooSmall {
        /// Family name.
        family: &'static str,
        /// Minimum.
        min: usize,
        /// Nodes requested.
        n: usize,
    },
    /// Grid size does not match the node count.
    #[error("a {rows}×{cols} grid has {} agents, but the graph has {n}", rows * cols)]
    GridSize {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// Nodes requested.
        n: usize,
    },
    /// A parameter is out of its range.
    #[error("{name} = {value} is out of range: {expected}")]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What is expected.
        expected: &'static str,
    },
    /// The random regular pairing failed repeatedly.
    #[error("could not draw a simple {degree}-regular graph on {n} agents")]
    RegularFailed {
        /// Degree.
        degree: usize,
        /// Nodes.
        n: usize,
    },
}

impl Family {
    /// The family's name as written in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            Family::Path => "path",
            Family::Cycle => "cycle",
            Family::Complete => "complete",
            Family::Star => "star",
            Family::Grid { .. } => "grid",
            Family::RingLattice { .. } => "ring-lattice",
            Family::RandomRegular { .. } => "random-regular",
            Family::ErdosRenyi { .. } => "erdos-renyi",
            Family::WattsStrogatz { .. } => "watts-strogatz",
            Family::RandomGeometric { .. } => "random-geometric",
        }
    }

    /// An upper estimate of the number of undirected edges on `n` nodes and
    /// of the pairs the generator examines, before generating: sizes are
    /// checked against [`crate::limits`] first.
    pub fn size_estimate(&self, n: usize) -> (f64, f64) {
        let nf = n as f64;
        let pairs = nf * (nf - 1.0) / 2.0;
        match *self {
            Family::Path | Family::Star => (nf, nf),
            Family::Cycle => (nf, nf),
            Family::Complete => (pairs, pairs),
            Family::Grid { rows, cols } => {
                let e = 2.0 * rows as f64 * cols as f64;
                (e, e)
            }
            Family::RingLattice { neighbors } | Family::WattsStrogatz { neighbors, .. } => {
                let e = nf * neighbors as f64;
                (e, e)
            }
            Family::RandomRegular { degree, .. } => {
                let e = nf * degree as f64 / 2.0;
                (e, 10.0 * e)
            }
            Family::ErdosRenyi { p, .. } => (pairs * p.clamp(0.0, 1.0), pairs),
            Family::RandomGeometric { radius, .. } => {
                let area = (std::f64::consts::PI * radius * radius).min(1.0);
                (pairs * area, pairs * area + nf)
            }
        }
    }

    /// Generates the undirected edges on `n` nodes.
    pub fn generate(&self, n: usize) -> Result<Vec<(usize, usize)>, FamilyError> {
        let too_small = |min: usize| {
            if n < min {
                Err(FamilyError::TooSmall {
                    family: self.name(),
                    min,
                    n,
                })
            } else {
                Ok(())
            }
        };
        match *self {
            Family::Path => {
                too_small(1)?;
                Ok((1..n).map(|i| (i - 1, i)).collect())
            }
            Family::Cycle => {
                too_small(3)?;
                let mut e: Vec<_> = (1..n).map(|i| (i - 1, i)).collect();
                e.push((0, n - 1));
                Ok(e)
            }
            Family::Complete => {
                too_small(1)?;
                Ok((0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect())
            }
            Family::Star => {
                too_small(1)?;
                Ok((1..n).map(|i| (0, i)).collect())
            }
            Family::Grid { rows, cols } => {
                if rows * cols != n || rows == 0 || cols == 0 {
                    return Err(FamilyError::GridSize { rows, cols, n });
                }
                let id = |r: usize, c: usize| r * cols + c;
                let mut e = Vec::with_capacity(2 * n);
                for r in 0..rows {
                    for c in 0..cols {
                        if c + 1 < cols {
                            e.push((id(r, c), id(r, c + 1)));
                        }
                        if r + 1 < rows {
                            e.push((id(r, c), id(r + 1, c)));
                        }
                    }
                }
                Ok(e)
            }
            Family::RingLattice { neighbors } => {
                check_neighbors(neighbors, n)?;
                Ok(ring_lattice(n, neighbors))
            }
            Family::RandomRegular { degree, seed } => random_regular(n, degree, seed),
            Family::ErdosRenyi { p, seed } => {
                check_probability("p", p)?;
                Ok(erdos_renyi(n, p, seed))
            }
            Family::WattsStrogatz {
                neighbors,
                rewire,
                seed,
            } => {
                check_neighbors(neighbors, n)?;
                check_probability("rewire", rewire)?;
                Ok(watts_strogatz(n, neighbors, rewire, seed))
            }
            Family::RandomGeometric { radius, seed } => {
                if !(radius > 0.0 && radius.is_finite()) {
                    return Err(FamilyError::Parameter {
                        name: "radius",
                        value: radius,
                        expected: "a positive number",
                    });
                }
                Ok(random_geometric(n, radius, seed))
            }
        }
    }
}

fn check_neighbors(k: usize, n: usize) -> Result<(), FamilyError> {
    if k == 0 || 2 * k >= n {
        return Err(FamilyError::Parameter {
            name: "neighbors",
            value: k as f64,
            expected: "at least 1 and below agents/2",
        });
    }
    Ok(())
}

fn check_probability(name: &'static str, p: f64) -> Result<(), FamilyError> {
    if !(0.0..=1.0).contains(&p) {
        return Err(FamilyError::Parameter {
            name,
            value: p,
            expected: "a probability in [0, 1]",
        });
    }
    Ok(())
}

fn ordered(a: usize, b: usize) -> (usize, usize) {
    if a < b { (a, b) } else { (b, a) }
}

fn ring_lattice(n: usize, k: usize) -> Vec<(usize, usize)> {
    let mut e = Vec::with_capacity(n * k);
    for i in 0..n {
        for d in 1..=k {
            e.push(ordered(i, (i + d) % n));
        }
    }
    e
}

fn random_regular(n: usize, d: usize, seed: u64) -> Result<Vec<(usize, usize)>, FamilyError> {
    if d == 0 || d >= n || (n * d) % 2 == 1 {
        return Err(FamilyError::Parameter {
            name: "degree",
            value: d as f64,
            expected: "at least 1, below agents, with agents × degree even",
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    'attempt: for _ in 0..1000 {
        // Steger–Wormald: pair random remaining points, rejecting loops and
        // repeated edges; restart when only bad pairs remain.
        let mut points: Vec<usize> = (0..n).flat_map(|v| std::iter::repeat_n(v, d)).collect();
        let mut edges = HashSet::with_capacity(n * d / 2);
        let mut list = Vec::with_capacity(n * d / 2);
        while !points.is_empty() {
            let mut found = false;
            for _ in 0..100 {
                let i = rng.random_range(0..points.len());
                let j = rng.random_range(0..points.len());
                let (u, v) = (points[i], points[j]);
                if i == j || u == v || edges.contains(&ordered(u, v)) {
                    continue;
                }
                edges.insert(ordered(u, v));
                list.push(ordered(u, v));
                let (hi, lo) = if i > j { (i, j) } else { (j, i) };
                points.swap_remove(hi);
                points.swap_remove(lo);
                found = true;
                break;
            }
            if !found {
                // Check whether any suitable pair remains at all.
                let any = points.iter().enumerate().any(|(a, &u)| {
                    points[a + 1..]
                        .iter()
                        .any(|&v| u != v && !edges.contains(&ordered(u, v)))
                });
                if !any {
                    continue 'attempt;
                }
            }
        }
        return Ok(list);
    }
    Err(FamilyError::RegularFailed { degree: d, n })
}

fn erdos_renyi(n: usize, p: f64, seed: u64) -> Vec<(usize, usize)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut e = Vec::new();
    if p <= 0.0 || n < 2 {
        return e;
    }
    if p >= 1.0 {
        return Family::Complete.generate(n).unwrap_or_default();
    }
    // Batagelj–Brandes geometric skipping over the pairs (v, w), w < v.
    let lp = (1.0 - p).ln();
    let (mut v, mut w): (usize, i64) = (1, -1);
    while v < n {
        let r: f64 = 1.0 - rng.random::<f64>();
        w += 1 + (r.ln() / lp).floor() as i64;
        while w >= v as i64 && v < n {
            w -= v as i64;
            v += 1;
        }
        if v < n {
            e.push((w as usize, v));
        }
    }
    e
}

fn watts_strogatz(n: usize, k: usize, beta: f64, seed: u64) -> Vec<(usize, usize)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut set: HashSet<(usize, usize)> = HashSet::new();
    let mut list = Vec::with_capacity(n * k);
    // Initial lattice edges in a fixed order: (i, i+d) for d = 1..k.
    let lattice: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (1..=k).map(move |d| (i, (i + d) % n)))
        .collect();
    for &(i, j) in &lattice {
        set.insert(ordered(i, j));
    }
    for &(i, j) in &lattice {
        let mut target = j;
        if rng.random::<f64>() < beta {
            // Rewire the far end to a uniform node avoiding loops and repeats.
            for _ in 0..32 {
                let t = rng.random_range(0..n);
                if t != i && !set.contains(&ordered(i, t)) {
                    set.remove(&ordered(i, j));
                    set.insert(ordered(i, t));
                    target = t;
                    break;
                }
            }
        }
        list.push(ordered(i, target));
    }
    list
}

fn random_geometric(n: usize, radius: f64, seed: u64) -> Vec<(usize, usize)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pts: Vec<(f64, f64)> = (0..n)
        .map(|_| (rng.random::<f64>(), rng.random::<f64>()))
        .collect();
    // Bucket the points into cells of side ≥ radius; compare neighbouring cells.
    let cells = ((1.0 / radius).floor() as usize).clamp(1, 4096);
    let cell = |x: f64| ((x * cells as f64) as usize).min(cells - 1);
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); cells * cells];
    for (i, &(x, y)) in pts.iter().enumerate() {
        buckets[cell(y) * cells + cell(x)].push(i);
    }
    let r2 = radius * radius;
    let mut e = Vec::new();
    for i in 0..n {
        let (x, y) = pts[i];
        let (cx, cy) = (cell(x), cell(y));
        for gy in cy.saturating_sub(1)..=(cy + 1).min(cells - 1) {
            for gx in cx.saturating_sub(1)..=(cx + 1).min(cells - 1) {
                for &j in &buckets[gy * cells + gx] {
                    if j > i {
                        let (dx, dy) = (pts[j].0 - x, pts[j].1 - y);
                        if dx * dx + dy * dy < r2 {
                            e.push((i, j));
                        }
                    }
                }
            }
        }
    }
    e.sort_unstable();
    e
}
