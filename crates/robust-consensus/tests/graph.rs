//! Graph generators, Laplacian properties and spectra against analytic
//! formulas.

use std::f64::consts::PI;

use proptest::prelude::*;
use robust_consensus::graph::{Family, Graph, GraphError};

fn undirected(family: Family, n: usize) -> Graph {
    Graph::undirected(n, &family.generate(n).unwrap()).unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Path `P_N`: `λ_k = 2 − 2cos(πk/N)`, `k = 0..N−1`.
#[test]
fn path_spectrum_is_analytic() {
    for n in [2, 5, 17] {
        let s = undirected(Family::Path, n).spectrum().unwrap();
        assert!(rel(s.lambda_min, 2.0 - 2.0 * (PI / n as f64).cos()) < 1e-12);
        assert!(rel(s.lambda_max, 2.0 - 2.0 * (PI * (n - 1) as f64 / n as f64).cos()) < 1e-12);
    }
}

/// Cycle `C_N`: `λ_k = 2 − 2cos(2πk/N)`; the paper's 6-cycle has λ = 1 and 4.
#[test]
fn cycle_spectrum_is_analytic() {
    let s = undirected(Family::Cycle, 6).spectrum().unwrap();
    assert!((s.lambda_min - 1.0).abs() < 1e-12 && (s.lambda_max - 4.0).abs() < 1e-12);
    let s = undirected(Family::Cycle, 9).spectrum().unwrap();
    assert!(rel(s.lambda_min, 2.0 - 2.0 * (2.0 * PI / 9.0).cos()) < 1e-12);
    assert!(rel(s.lambda_max, 2.0 - 2.0 * (2.0 * PI * 4.0 / 9.0).cos()) < 1e-12);
}

/// Complete `K_N`: every nonzero eigenvalue is `N`. Star: 1 and `N`.
#[test]
fn complete_and_star_spectra() {
    let s = undirected(Family::Complete, 7).spectrum().unwrap();
    assert!(rel(s.lambda_min, 7.0) < 1e-12 && rel(s.lambda_max, 7.0) < 1e-12);
    let s = undirected(Family::Star, 7).spectrum().unwrap();
    assert!(rel(s.lambda_min, 1.0) < 1e-12 && rel(s.lambda_max, 7.0) < 1e-12);
}

/// Grid `P_r × P_c`: eigenvalues are sums of path eigenvalues.
#[test]
fn grid_spectrum_is_analytic() {
    let (r, c) = (4, 6);
    let s = undirected(Family::Grid { rows: r, cols: c }, r * c)
        .spectrum()
        .unwrap();
    let path = |k: usize, n: usize| 2.0 - 2.0 * (PI * k as f64 / n as f64).cos();
    assert!(rel(s.lambda_min, path(1, c)) < 1e-12);
    assert!(rel(s.lambda_max, path(r - 1, r) + path(c - 1, c)) < 1e-12);
}

/// The 300 × 300 grid (90 000 agents) on the sparse Lanczos path.
#[test]
fn large_grid_spectrum_by_lanczos() {
    let n = 300;
    let g = undirected(Family::Grid { rows: n, cols: n }, n * n);
    let s = g.spectrum().unwrap();
    assert_eq!(s.method, "lanczos");
    let lmin = 2.0 - 2.0 * (PI / n as f64).cos();
    let lmax = 2.0 * (2.0 - 2.0 * (PI * (n - 1) as f64 / n as f64).cos());
    assert!(rel(s.lambda_min, lmin) < 1e-6, "λ_min {} vs {lmin}", s.lambda_min);
    assert!(rel(s.lambda_max, lmax) < 1e-6, "λ_max {} vs {lmax}", s.lambda_max);
}

/// A 60 × 60 grid numbered at random (as an edge list from a file can
/// be): no band to see, so the plain recurrence is tried first, and given
/// up (the grid's `L` is ill-conditioned), and the factor, whose fill is
/// low, gives both ends; against the grid's analytic spectrum.
#[test]
fn shuffled_grid_gives_up_the_plain_recurrence() {
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    let n = 60;
    let mut label: Vec<usize> = (0..n * n).collect();
    label.shuffle(&mut rand::rngs::StdRng::seed_from_u64(7));
    let edges: Vec<(usize, usize)> = Family::Grid { rows: n, cols: n }
        .generate(n * n)
        .unwrap()
        .into_iter()
        .map(|(a, b)| (label[a], label[b]))
        .collect();
    let s = Graph::undirected(n * n, &edges).unwrap().spectrum().unwrap();
    assert_eq!(s.method, "lanczos");
    let lmin = 2.0 - 2.0 * (PI / n as f64).cos();
    let lmax = 2.0 * (2.0 - 2.0 * (PI * (n - 1) as f64 / n as f64).cos());
    assert!(rel(s.lambda_min, lmin) < 1e-6, "λ_min {} vs {lmin}", s.lambda_min);
    assert!(rel(s.lambda_max, lmax) < 1e-6, "λ_max {} vs {lmax}", s.lambda_max);
}

/// A large ring lattice on the circulant path and a large leader-follower
/// path on the sparse path: ring lattice `λ_k = Σ_{d=1..K} (2 −
/// 2cos(2πdk/N))` (written here with the neighbour distances, not the
/// offsets the library finds); pinned path (leader at one end) `L₁` has
/// `λ_k = 2 − 2cos((2k−1)π/(2N'+1))`, `N'` followers.
#[test]
fn large_ring_and_leader_follower_by_lanczos() {
    let n = 3000;
    let g = undirected(Family::RingLattice { neighbors: 3 }, n);
    assert_eq!(g.circulant_offsets(), Some(vec![1, 2, 3, n - 3, n - 2, n - 1]));
    let s = g.spectrum().unwrap();
    assert_eq!(s.method, "circulant");
    let ring = |k: usize| {
        (1..=3)
            .map(|d| 2.0 - 2.0 * (2.0 * PI * (d * k) as f64 / n as f64).cos())
            .sum::<f64>()
    };
    let exact_max = (0..n).map(ring).fold(0.0, f64::max);
    assert!(rel(s.lambda_min, ring(1)) < 1e-12);
    assert!(rel(s.lambda_max, exact_max) < 1e-12);

    let f = 2500;
    let edges: Vec<_> = (1..f).map(|i| (i, i + 1)).collect();
    let g = Graph::leader_follower(f + 1, &edges, &[1]).unwrap();
    let s = g.spectrum().unwrap();
    assert_eq!(s.method, "lanczos");
    let l = |k: usize| 2.0 - 2.0 * ((2 * k - 1) as f64 * PI / (2 * f + 1) as f64).cos();
    assert!(rel(s.lambda_min, l(1)) < 1e-6, "{} vs {}", s.lambda_min, l(1));
    assert!(rel(s.lambda_max, l(f)) < 1e-6);
}

/// The circulant closed form against the dense eigensolver (an
/// independent algorithm) on small circulant graphs, and graphs that are
/// not circulant are recognised as such.
#[test]
fn circulant_spectrum_matches_dense() {
    use robust_consensus::graph::circulant_spectrum;
    for (family, n) in [
        (Family::RingLattice { neighbors: 2 }, 40),
        (Family::RingLattice { neighbors: 5 }, 57),
        (Family::Complete, 12),
    ] {
        let name = format!("{family:?}");
        let g = undirected(family, n);
        let offsets = g.circulant_offsets().expect("circulant");
        let c = circulant_spectrum(n, &offsets);
        let d = g.spectrum().unwrap();
        assert_eq!(d.method, "dense");
        assert!(rel(c.lambda_min, d.lambda_min) < 1e-12, "{name}");
        assert!(rel(c.lambda_max, d.lambda_max) < 1e-12, "{name}");
    }
    let path: Vec<_> = (0..29).map(|i| (i, i + 1)).collect();
    assert_eq!(Graph::undirected(30, &path).unwrap().circulant_offsets(), None);
    let mut chord: Vec<_> = (0..30).map(|i| (i, (i + 1) % 30)).collect();
    assert_eq!(
        Graph::undirected(30, &chord).unwrap().circulant_offsets(),
        Some(vec![1, 29])
    );
    chord.push((0, 15));
    assert_eq!(Graph::undirected(30, &chord).unwrap().circulant_offsets(), None);
}

#[test]
fn graph_errors() {
    assert!(matches!(
        Graph::undirected(4, &[(0, 1), (2, 3)]),
        Err(GraphError::Disconnected { components: 2, .. })
    ));
    assert!(matches!(
        Graph::undirected(3, &[(0, 1), (1, 0)]),
        Err(GraphError::Repeated { index: 1, .. })
    ));
    assert!(matches!(
        Graph::undirected(3, &[(0, 0)]),
        Err(GraphError::SelfLoop { .. })
    ));
    assert!(matches!(
        Graph::undirected(3, &[(0, 5)]),
        Err(GraphError::AgentOutOfRange { agent: 6, .. })
    ));
    // Followers 2–3 and 4–5; only 2 is pinned: 4 and 5 never hear the leader.
    assert!(matches!(
        Graph::leader_follower(5, &[(1, 2), (3, 4)], &[1]),
        Err(GraphError::LeaderNotRoot { .. })
    ));
    assert!(Graph::leader_follower(5, &[(1, 2), (3, 4)], &[1, 3]).is_ok());
    // Directed: 1→2, 3→2 has no root reaching everyone; 1→2→3 does.
    assert!(matches!(
        Graph::directed(3, &[(0, 1), (2, 1)]),
        Err(GraphError::NoSpanningTree)
    ));
    assert!(Graph::directed(3, &[(0, 1), (1, 2)]).is_ok());
}

/// Directed cycle: eigenvalues `1 − e^{2πik/N}`; smallest nonzero real part
/// `1 − cos(2π/N)`, largest modulus `2` for even N.
#[test]
fn directed_cycle_spectrum() {
    let n = 8;
    let arcs: Vec<_> = (0..n).map(|i| (i, (i + 1) % n)).collect();
    let s = Graph::directed(n, &arcs).unwrap().spectrum().unwrap();
    assert!(rel(s.lambda_min, 1.0 - (2.0 * PI / n as f64).cos()) < 1e-10);
    assert!(rel(s.lambda_max, 2.0) < 1e-10);
}

#[test]
fn random_regular_is_regular_and_reproducible() {
    let e1 = Family::RandomRegular { degree: 6, seed: 3 }
        .generate(200)
        .unwrap();
    let e2 = Family::RandomRegular { degree: 6, seed: 3 }
        .generate(200)
        .unwrap();
    let e3 = Family::RandomRegular { degree: 6, seed: 4 }
        .generate(200)
        .unwrap();
    assert_eq!(e1, e2);
    assert_ne!(e1, e3);
    let mut deg = vec![0; 200];
    for &(u, v) in &e1 {
        deg[u] += 1;
        deg[v] += 1;
    }
    assert!(deg.iter().all(|&d| d == 6));
}

#[test]
fn erdos_renyi_edge_count_matches_p() {
    // E[edges] = p N(N−1)/2 = 0.1·4950 = 495, sd ≈ 21.
    let e = Family::ErdosRenyi { p: 0.1, seed: 7 }.generate(100).unwrap();
    assert!((e.len() as f64 - 495.0).abs() < 5.0 * 21.1, "{} edges", e.len());
    assert!(e.iter().all(|&(u, v)| u < v && v < 100));
}

fn arb_family() -> impl Strategy<Value = Family> {
    prop_oneof![
        Just(Family::Path),
        Just(Family::Cycle),
        Just(Family::Complete),
        Just(Family::Star),
        (1usize..3).prop_map(|k| Family::RingLattice { neighbors: k }),
        (0u64..1000).prop_map(|seed| Family::RandomRegular { degree: 4, seed }),
        (0u64..1000, 0.05f64..0.6).prop_map(|(seed, p)| Family::ErdosRenyi { p, seed }),
        (0u64..1000, 0.0f64..1.0).prop_map(|(seed, rewire)| Family::WattsStrogatz {
            neighbors: 2,
            rewire,
            seed
        }),
        (0u64..1000, 0.1f64..0.6).prop_map(|(seed, radius)| Family::RandomGeometric { radius, seed }),
    ]
}

proptest! {
    /// Laplacians of random graphs: zero row sums, symmetric, and λ₂ > 0
    /// exactly when the graph is connected.
    #[test]
    fn laplacian_properties(family in arb_family(), n in 6usize..40) {
        let Ok(edges) = family.generate(n) else { return Ok(()) };
        let all_links: Vec<_> = edges
            .iter()
            .flat_map(|&(u, v)| [robust_consensus::graph::Link { to: u, from: v }, robust_consensus::graph::Link { to: v, from: u }])
            .collect();
        let l = robust_consensus::graph::SparseMatrix::laplacian(n, &all_links);
        prop_assert!(l.is_symmetric());
        for i in 0..n {
            prop_assert!(l.row(i).map(|(_, v)| v).sum::<f64>().abs() < 1e-12);
        }
        let ev = robust_consensus::linalg::symmetric_eigenvalues(l.to_dense().as_ref());
        let connected = Graph::undirected(n, &edges).is_ok();
        prop_assert_eq!(ev[1] > 1e-9, connected, "λ₂ = {}", ev[1]);
        prop_assert!(ev[0].abs() < 1e-9);
    }
}

/// An expander (random 6-regular, 2000 agents) goes the plain Lanczos
/// way (its Cholesky factor fills in); both ends against the dense
/// eigensolver.
#[test]
fn expander_spectrum_by_plain_lanczos_matches_dense() {
    use robust_consensus::linalg::symmetric_eigenvalues;
    let g = undirected(Family::RandomRegular { degree: 6, seed: 5 }, 2000);
    let s = g.spectrum().unwrap();
    let ev = symmetric_eigenvalues(g.theorem_matrix().to_dense().as_ref());
    assert_eq!(s.method, "lanczos-plain");
    assert!(rel(s.lambda_min, ev[1]) < 1e-9, "{} vs {}", s.lambda_min, ev[1]);
    assert!(
        rel(s.lambda_max, ev[1999]) < 1e-9,
        "{} vs {}",
        s.lambda_max,
        ev[1999]
    );
}

/// A leader-follower network whose followers form an expander, the leader
/// heard by every tenth follower: `L₁` by the plain recurrence against the
/// dense eigensolver.
#[test]
fn leader_follower_expander_by_plain_lanczos_matches_dense() {
    use robust_consensus::linalg::symmetric_eigenvalues;
    let f = 1800;
    let edges: Vec<_> = Family::RandomRegular { degree: 6, seed: 9 }
        .generate(f)
        .unwrap()
        .into_iter()
        .map(|(a, b)| (a + 1, b + 1))
        .collect();
    let pinned: Vec<usize> = (1..=f).step_by(10).collect();
    let g = Graph::leader_follower(f + 1, &edges, &pinned).unwrap();
    let s = g.spectrum().unwrap();
    assert_eq!(s.method, "lanczos-plain");
    let ev = symmetric_eigenvalues(g.theorem_matrix().to_dense().as_ref());
    assert!(rel(s.lambda_min, ev[0]) < 1e-9, "{} vs {}", s.lambda_min, ev[0]);
    assert!(
        rel(s.lambda_max, ev[f - 1]) < 1e-9,
        "{} vs {}",
        s.lambda_max,
        ev[f - 1]
    );
}
