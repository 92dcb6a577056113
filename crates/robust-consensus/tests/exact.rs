//! The exact mean-square analysis against a dense Kronecker reference built
//! here from the graph, the channels and the design (independently of
//! `exact::model`), and against closed forms (module docs of `exact`).

use std::path::Path;

use faer::Mat;
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::design::Design;
use robust_consensus::exact::{BestAlphaPolicy, Exact, ExactOptions, initial_covariance, model_of};
use robust_consensus::linalg::{Matrix, spectral_radius};
use robust_consensus::scenario::Scenario;

mod common;
use common::{crate_scale, dense, kron};

fn scenario(text: &str) -> Scenario {
    Scenario::from_toml(text, Path::new(".")).expect("valid scenario")
}

fn design(s: &Scenario) -> Design {
    let opts = AnalyzeOptions {
        exact: false,
        ..Default::default()
    };
    analyze_with(s, opts).expect("design").1
}

const BASE: &str = r#"
[agent]
A = [[1.0, 1.0], [0.0, 1.0]]
B = [[0.0], [1.0]]
[protocol]
alpha = 0.25
delta = 0.9
Q = 3.0
"#;

fn case(graph: &str, channel: &str) -> Scenario {
    scenario(&format!("{BASE}\n[graph]\n{graph}\n[channel]\n{channel}\n"))
}

fn check_against_dense(name: &str, s: &Scenario) {
    let d = design(s);
    let reference = dense(s, &d);
    let ex = Exact::new(model_of(s, &s.channels, &d).expect("covered"));
    let rho = ex.spectral_radius();
    let want = reference.radius(1.0);
    assert!(
        (rho.value - want).abs() <= 1e-10 * want,
        "{name}: ρ = {} vs dense {want}",
        rho.value
    );
    assert!(
        rho.bracket[0] <= want * (1.0 + 1e-10) && want <= rho.bracket[1] * (1.0 + 1e-10),
        "{name}: bracket {:?} misses {want}",
        rho.bracket
    );
    let r0 = spectral_radius(reference.a0.as_ref()).powi(2);
    assert!(
        (ex.mean_radius - r0).abs() <= 1e-10 * r0.max(1e-300),
        "{name}: ρ(T₀)"
    );
    if r0 < 1.0 && reference.t1.norm_max() > 0.0 {
        let (red, _) = ex.phi(1.0, None).expect("θ = 1 above ρ(T₀)");
        let got = ex.critical_scale(&red).expect("bounded");
        let want = reference.critical_scale();
        assert!(
            (got - want).abs() <= 1e-8 * want,
            "{name}: s* = {got} vs dense {want}"
        );
    }
}

#[test]
fn every_topology_and_coupling_matches_the_dense_reference() {
    let cases: Vec<(&str, Scenario)> = vec![
        (
            "paper cycle, independent",
            case(
                "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
                "variance = 1.5",
            ),
        ),
        (
            "cycle, reciprocal",
            case(
                "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
                "variance = 1.5\ncoupling = \"reciprocal\"",
            ),
        ),
        (
            "input channels (Theorem 3 example)",
            case(
                "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
                "input_variance = 2.0",
            ),
        ),
        (
            "links and inputs together",
            case(
                "topology = \"undirected\"\nagents = 5\nfamily = \"complete\"",
                "variance = 0.4\ninput_variance = 0.3",
            ),
        ),
        (
            "reciprocal links and inputs",
            case(
                "topology = \"undirected\"\nagents = 5\nedges = [[1,2],[2,3],[3,4],[4,5],[1,3]]",
                "variance = 0.4\ncoupling = \"reciprocal\"\ninput_variance = 0.3",
            ),
        ),
        (
            "leader-follower",
            case(
                "topology = \"leader-follower\"\nagents = 6\nfamily = \"path\"\npinned = [2, 4]",
                "variance = 0.7",
            ),
        ),
        (
            "directed cycle",
            case(
                "topology = \"directed\"\nagents = 5\nfamily = \"cycle\"",
                "variance = 0.3",
            ),
        ),
        (
            "directed with input noise",
            case(
                "topology = \"directed\"\nagents = 5\nedges = [[1,2],[2,3],[3,4],[4,5],[5,1],[1,3]]",
                "variance = 0.6\ninput_variance = 0.4",
            ),
        ),
        (
            "dropout (μ = 0.7)",
            case(
                "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
                "model = \"dropout\"\ndelivery = 0.7",
            ),
        ),
        (
            "unequal means (per-link dropout)",
            case(
                "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
                "model = \"dropout\"\ndelivery = 0.8\n[[channel.link]]\nfrom = 1\nto = 2\ndelivery = 0.5",
            ),
        ),
        (
            "rice fading, reciprocal",
            case(
                "topology = \"undirected\"\nagents = 12\nfamily = \"ring-lattice\"\nneighbors = 2",
                "model = \"rice\"\nk_factor = 2.0\nomega = 1.0\ncoupling = \"reciprocal\"",
            ),
        ),
    ];
    for (name, s) in &cases {
        check_against_dense(name, s);
    }
    // Unstable agents (M(A) > 1).
    let s = scenario(
        r#"
[agent]
A = [[1.1, 1.0], [0.0, 1.05]]
B = [[0.0], [1.0]]
[graph]
topology = "undirected"
agents = 5
family = "complete"
[channel]
variance = 0.05
[protocol]
alpha = 0.15
delta = 0.8
"#,
    );
    check_against_dense("unstable agents", &s);
}

#[test]
fn theorem_3_printed_form_certifies_a_divergent_network() {
    // NOTES.md: 6-cycle, α = 0.25, ϱ² = 2, the paper's K: exact ρ ≈ 1.03.
    let s = case(
        "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
        "input_variance = 2.0",
    );
    let d = design(&s);
    let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
    let rho = ex.spectral_radius().value;
    assert!((rho - 1.03).abs() < 0.01, "ρ = {rho}");
    assert!(!ex.stable());
}

/// Single integrators on `K_N` (module docs of `exact`).
#[test]
fn complete_graph_single_integrators_match_the_closed_forms() {
    for n in 2..=6usize {
        for &alpha in &[1.0 / n as f64, 0.6 / n as f64, 1.3 / n as f64] {
            for (coupling, factor) in [
                ("independent", 2.0 * (n as f64 - 1.0)),
                ("reciprocal", 2.0 * n as f64),
            ] {
                let sigma2 = 0.3;
                let s = scenario(&format!(
                    "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"undirected\"\nagents = {n}\nfamily = \"complete\"\n\
                     [channel]\nvariance = {sigma2}\ncoupling = \"{coupling}\"\n[protocol]\nalpha = {alpha}\ndelta = 0.5\n"
                ));
                let d = design(&s);
                assert!((d.k[(0, 0)] + 1.0).abs() < 1e-12, "K = −1 for single integrators");
                let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
                let mean = (1.0 - alpha * n as f64).powi(2);
                let want = mean + factor * alpha * alpha * sigma2;
                let got = ex.spectral_radius().value;
                assert!(
                    (got - want).abs() < 1e-11,
                    "N = {n}, α = {alpha}, {coupling}: {got} vs {want}"
                );
                let (red, _) = ex.phi(1.0, None).unwrap();
                let sstar = ex.critical_scale(&red).unwrap();
                let want_s = (1.0 - mean) / (factor * alpha * alpha * sigma2);
                assert!((sstar - want_s).abs() < 1e-9 * want_s, "s*: {sstar} vs {want_s}");
            }
            // Input channels only.
            let vin = 0.2;
            let s = scenario(&format!(
                "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"undirected\"\nagents = {n}\nfamily = \"complete\"\n\
                 [channel]\ninput_variance = {vin}\n[protocol]\nalpha = {alpha}\ndelta = 0.5\n"
            ));
            let d = design(&s);
            let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
            let nf = n as f64;
            let want = (1.0 - alpha * nf).powi(2) + alpha * alpha * vin * nf * (nf - 1.0);
            let got = ex.spectral_radius().value;
            assert!((got - want).abs() < 1e-11, "input, N = {n}: {got} vs {want}");
        }
    }
    // The stability thresholds at α = 1/N, derived in the docs.
    for (n, indep, recip) in [(2usize, 2.0, 1.0), (3, 9.0 / 4.0, 1.5), (4, 8.0 / 3.0, 2.0)] {
        for (coupling, threshold) in [("independent", indep), ("reciprocal", recip)] {
            for (v, stable) in [(threshold * 0.999, true), (threshold * 1.001, false)] {
                let s = scenario(&format!(
                    "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"undirected\"\nagents = {n}\nfamily = \"complete\"\n\
                     [channel]\nvariance = {v}\ncoupling = \"{coupling}\"\n[protocol]\nalpha = {}\ndelta = 0.5\n",
                    1.0 / n as f64
                ));
                let d = design(&s);
                let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
                assert_eq!(ex.stable(), stable, "N = {n}, {coupling}, σ² = {v}");
            }
        }
    }
}

#[test]
fn radius_is_monotone_in_the_variances_and_marginal_at_the_critical_scale() {
    let s = case(
        "topology = \"undirected\"\nagents = 8\nfamily = \"random-regular\"\ndegree = 3\nseed = 2",
        "variance = 0.4\ninput_variance = 0.05",
    );
    let d = design(&s);
    let base = Exact::new(model_of(&s, &s.channels, &d).unwrap());
    let mut last = 0.0;
    for scale in [0.0, 0.25, 0.5, 1.0, 1.5, 2.0] {
        let ex = Exact::new(base.model.scaled(scale));
        let r = ex.spectral_radius().value;
        if scale == 0.0 {
            assert!(
                (r - base.mean_radius).abs() <= 1e-14 * r,
                "ρ = ρ(T₀) without noise"
            );
        }
        assert!(r >= last * (1.0 - 1e-12), "ρ decreased at scale {scale}");
        last = r;
    }
    let (red, _) = base.phi(1.0, None).unwrap();
    let sstar = base.critical_scale(&red).unwrap();
    let at = Exact::new(base.model.scaled(sstar)).spectral_radius().value;
    assert!((at - 1.0).abs() < 1e-8, "ρ at s* = {at}");
}

#[test]
fn certified_designs_are_exactly_stable() {
    // Theorems 1, 2 and corrected 3 with δ̆ = "auto" (inside the interval).
    let graphs = [
        "topology = \"undirected\"\nagents = 7\nfamily = \"random-regular\"\ndegree = 4\nseed = 5",
        "topology = \"undirected\"\nagents = 9\nfamily = \"grid\"\nrows = 3\ncols = 3",
        "topology = \"leader-follower\"\nagents = 7\nfamily = \"cycle\"\npinned = [2, 5]",
    ];
    let agents = [
        "A = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]",
        "A = [[1.02, 0.5], [0.0, 1.01]]\nB = [[0.0], [1.0]]",
    ];
    let mut checked = 0;
    for a in agents {
        for g in graphs {
            for ch in [
                "variance = 0.3",
                "variance = 0.1\ncoupling = \"reciprocal\"",
                "input_variance = 0.1",
            ] {
                if g.contains("leader") && ch.contains("input") {
                    continue;
                }
                let text = format!(
                    "[agent]\n{a}\n[graph]\n{g}\n[channel]\n{ch}\n[protocol]\nalpha = \"optimal\"\ndelta = \"auto\"\n"
                );
                let s = scenario(&text);
                let (an, d) = analyze_with(&s, AnalyzeOptions::default()).unwrap();
                if an.sufficient.certified == Some(true) {
                    checked += 1;
                    let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
                    assert!(ex.stable(), "certified but unstable: {text}");
                    assert_eq!(an.exact.as_ref().and_then(|e| e.mean_square_stable), Some(true));
                    let c = an.exact.as_ref().and_then(|e| e.conservatism).unwrap();
                    assert!(c >= 1.0, "conservatism {c} < 1: {text}");
                }
            }
        }
    }
    assert!(checked >= 8, "only {checked} certified cases");
}

#[test]
fn exact_mean_square_trajectory_matches_the_dense_recursion() {
    let s = case(
        "topology = \"directed\"\nagents = 4\nfamily = \"cycle\"",
        "variance = 0.3\ninput_variance = 0.1",
    );
    check_trajectory(&s);
}

/// The exact `D(k)` against the dense recursion
/// `vec X(k+1) = (T₀ + T₁ + T₂) vec X(k)` on the basis, `D = tr X`.
fn check_trajectory(s: &Scenario) {
    let d = design(s);
    let m = model_of(s, &s.channels, &d).unwrap();
    let x0 = initial_covariance(s, &m);
    let traj = Exact::new(m).mean_square_trajectory(&x0, 30);
    let r = dense(s, &d);
    let t = &(&r.t0 + &r.t1) + &r.t2;
    let dim = (t.nrows() as f64).sqrt() as usize;
    // X(0) = Π(σ²I)Π for random initial states with scale 1: I on the basis.
    let mut x = Mat::<f64>::from_fn(dim * dim, 1, |i, _| if i / dim == i % dim { 1.0 } else { 0.0 });
    for (k, &got) in traj.iter().enumerate() {
        let tr: f64 = (0..dim).map(|i| x[(i * dim + i, 0)]).sum();
        assert!((got - tr).abs() <= 1e-9 * tr, "step {k}: {got} vs {tr}");
        x = &t * &x;
    }
}

#[test]
fn critical_delivery_is_the_stability_boundary() {
    let s = case(
        "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
        "model = \"dropout\"\ndelivery = 0.7",
    );
    let d = design(&s);
    let q = robust_consensus::exact::critical_delivery(&s, &d).expect("stable at q = 1");
    assert!(q > 0.0 && q < 1.0, "q* = {q}");
    let stable_at = |q: f64| {
        let ch = s
            .channels
            .with_uniform_model(robust_consensus::channel::ChannelModel::Dropout { delivery: q });
        Exact::new(model_of(&s, &ch, &d).unwrap()).stable()
    };
    assert!(stable_at(q + 1e-6) && !stable_at(q - 1e-6), "q* = {q}");
}

/// Directed out-trees (every agent but the root hears its parent; a path
/// is the tree whose parent is the previous agent) with independent links.
/// In `e_i = x_i − x_root` the error dynamics are block triangular along
/// the tree, `e_i(k+1) = (A + α(1+Δ_i) b kᵀ) e_i − α(1+Δ_i) b kᵀ e_parent`,
/// so the second-moment operator is block triangular on the pairs `(i, j)`
/// with diagonal blocks `X ↦ F X Fᵀ + α²σ_i² (kᵀXk) bbᵀ` for `i = j`
/// (`F = A + α b kᵀ`) and `X ↦ F X Fᵀ` for `i ≠ j` (independent noises).
/// Hence, for any tree shape and N ≥ 2,
///
/// * `ρ(T₀) = ρ(F)²`, `ρ(T) = ρ(F ⊗ F + α²σ²_max (b ⊗ b)(k ⊗ k)ᵀ)`;
/// * `s* = 1/(α²σ²_max kᵀZk)`, `Z = Σ_t Fᵗ bbᵀ Fᵗᵀ` (the reduced operator's
///   diagonal entry; `Z − FZFᵀ = bbᵀ`);
/// * single integrators (`K = −1`): `ρ = (1 − α)² + α²σ²`,
///   `s* = (1 − (1 − α)²)/(α²σ²)`; with dropout of delivery `q_i` on the
///   link into `i`, `ρ = max_i (1 − αq_i)² + α²q_i(1 − q_i)`.
///
/// The mean dynamics have one Jordan block of size up to N − 1, the reduced
/// operator a defective Perron root: the cases a diagonalising method gets
/// wrong.
fn tree_closed_form(a: &Matrix, b: &Matrix, k: &Matrix, alpha: f64, sigma2: f64) -> (f64, f64, f64) {
    let n = a.nrows();
    let bk = b * k;
    let f = Matrix::from_fn(n, n, |r, c| a[(r, c)] + alpha * bk[(r, c)]);
    let ff = kron(&f, &f);
    let op = &ff + &crate_scale(&kron(&bk, &bk), alpha * alpha * sigma2);
    let rho = spectral_radius(op.as_ref());
    let r0 = spectral_radius(f.as_ref()).powi(2);
    // s* = 1/ρ(α²σ² (K ⊗ K)(I − F ⊗ F)⁻¹(B ⊗ B)) (for m = 1: 1/(α²σ² kᵀZk),
    // Z − FZFᵀ = bbᵀ).
    let lhs = &Matrix::identity(n * n, n * n) - &ff;
    let z = robust_consensus::linalg::solve(lhs.as_ref(), kron(b, b).as_ref()).unwrap();
    let kzk = &kron(k, k) * &z;
    (
        rho,
        r0,
        1.0 / (alpha * alpha * sigma2 * spectral_radius(kzk.as_ref())),
    )
}

fn tree_edges(parents: &[usize]) -> String {
    let e: Vec<String> = parents
        .iter()
        .enumerate()
        .map(|(i, &p)| format!("[{}, {}]", p + 1, i + 2))
        .collect();
    format!("[{}]", e.join(", "))
}

fn check_tree(name: &str, s: &Scenario, want_rho: f64, want_r0: f64, want_s: f64) {
    let d = design(s);
    let ex = Exact::new(model_of(s, &s.channels, &d).unwrap());
    assert!(
        (ex.mean_radius - want_r0).abs() <= 1e-12 * want_r0.max(1e-300),
        "{name}: ρ(T₀) = {} vs {want_r0}",
        ex.mean_radius
    );
    let rho = ex.spectral_radius();
    assert!(
        (rho.value - want_rho).abs() <= 1e-9 * want_rho,
        "{name}: ρ = {} vs {want_rho}",
        rho.value
    );
    assert!(
        rho.bracket[0] <= want_rho * (1.0 + 1e-12) && want_rho <= rho.bracket[1] * (1.0 + 1e-12),
        "{name}: bracket {:?} misses {want_rho}",
        rho.bracket
    );
    // The verdict: right, or honestly undecided within 1e-11 of 1.
    match ex.decide() {
        Some(stable) => assert_eq!(stable, want_rho < 1.0, "{name}: verdict at ρ = {want_rho}"),
        None => assert!(
            (want_rho - 1.0).abs() < 1e-10,
            "{name}: undecided at ρ = {want_rho}"
        ),
    }
    if want_r0 < 1.0 {
        let (red, _) = ex.phi(1.0, None).unwrap();
        let (sstar, [lo, hi]) = ex.critical_scale_bracket(&red).unwrap();
        assert!(
            (sstar - want_s).abs() <= 1e-8 * want_s,
            "{name}: s* = {sstar} vs {want_s}"
        );
        assert!(
            lo <= want_s * (1.0 + 1e-12) && want_s <= hi * (1.0 + 1e-12),
            "{name}: s* bracket"
        );
    }
}

#[test]
fn directed_paths_and_trees_of_single_integrators_match_the_closed_forms() {
    // Random out-trees: parent of agent i + 2 among the agents before it.
    let mut state = 7u64;
    let mut next = |m: usize| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as usize) % m
    };
    let mut shapes: Vec<(String, Vec<usize>)> = Vec::new();
    for n in [2usize, 3, 6, 8, 20, 50] {
        shapes.push((format!("path N = {n}"), (0..n - 1).collect()));
    }
    for n in [12usize, 30, 50] {
        let parents: Vec<usize> = (0..n - 1).map(|i| next(i + 1)).collect();
        shapes.push((format!("tree N = {n}"), parents));
    }
    for (name, parents) in &shapes {
        let n = parents.len() + 1;
        for alpha in [0.3, 0.5, 0.8] {
            // Targets: well inside, and 1e-4 and 1e-7 on either side of 1.
            for target in [0.6, 1.0 - 1e-4, 1.0 + 1e-4, 1.0 - 1e-7, 1.0 + 1e-7] {
                let r0: f64 = (1.0f64 - alpha).powi(2);
                let sigma2 = (target - r0) / (alpha * alpha);
                let s = scenario(&format!(
                    "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"directed\"\nagents = {n}\nedges = {}\n\
                     [channel]\nvariance = {sigma2:e}\n[protocol]\nalpha = {alpha}\ndelta = 0.5\nQ = 1.0\n",
                    tree_edges(parents)
                ));
                let want = r0 + alpha * alpha * sigma2;
                let want_s = (1.0 - r0) / (alpha * alpha * sigma2);
                check_tree(
                    &format!("{name}, α = {alpha}, ρ = {target}"),
                    &s,
                    want,
                    r0,
                    want_s,
                );
            }
        }
    }
}

#[test]
fn directed_paths_and_trees_of_double_integrators_match_the_closed_forms() {
    let a = robust_consensus::linalg::from_rows(&[vec![1.0, 1.0], vec![0.0, 1.0]]);
    let b = robust_consensus::linalg::from_rows(&[vec![0.0], vec![1.0]]);
    let parents_tree = [0usize, 0, 1, 1, 2, 4, 4, 6, 0, 9, 3];
    for (name, parents) in [
        ("path N = 10", (0..9).collect::<Vec<usize>>()),
        ("path N = 50", (0..49).collect()),
        ("tree N = 12", parents_tree.to_vec()),
    ] {
        let n = parents.len() + 1;
        for (alpha, sigma2) in [(0.25, 0.5), (0.4, 1.5), (0.3, 4.0)] {
            let s = scenario(&format!(
                "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"directed\"\nagents = {n}\nedges = {}\n\
                 [channel]\nvariance = {sigma2}\n[protocol]\nalpha = {alpha}\ndelta = 0.9\nQ = 3.0\n",
                tree_edges(&parents)
            ));
            let d = design(&s);
            let (rho, r0, sstar) = tree_closed_form(&a, &b, &d.k, alpha, sigma2);
            check_tree(
                &format!("double integrators, {name}, α = {alpha}, σ² = {sigma2}"),
                &s,
                rho,
                r0,
                sstar,
            );
        }
    }
}

#[test]
fn a_directed_path_with_dropout_matches_the_closed_form() {
    // Uniform delivery 0.7, and the link into agent 4 at 0.4 (the worst).
    let alpha: f64 = 0.6;
    let per = |q: f64| (1.0 - alpha * q).powi(2) + alpha * alpha * q * (1.0 - q);
    let s = scenario(&format!(
        "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"directed\"\nagents = 8\nedges = {}\n\
         [channel]\nmodel = \"dropout\"\ndelivery = 0.7\n[[channel.link]]\nfrom = 3\nto = 4\nmodel = \"dropout\"\ndelivery = 0.4\n\
         [protocol]\nalpha = {alpha}\ndelta = 0.5\nQ = 1.0\n",
        tree_edges(&(0..7).collect::<Vec<_>>())
    ));
    let d = design(&s);
    let ex = Exact::new(model_of(&s, &s.channels, &d).unwrap());
    let want = per(0.7).max(per(0.4));
    let r0 = (1.0 - alpha * 0.7).powi(2).max((1.0 - alpha * 0.4).powi(2));
    assert!(
        (ex.mean_radius - r0).abs() <= 1e-12 * r0,
        "ρ(T₀) = {} vs {r0}",
        ex.mean_radius
    );
    let rho = ex.spectral_radius();
    assert!(
        (rho.value - want).abs() <= 1e-9 * want,
        "ρ = {} vs {want}",
        rho.value
    );
    assert!(rho.bracket[0] <= want * (1.0 + 1e-12) && want <= rho.bracket[1] * (1.0 + 1e-12));
}

#[test]
fn best_alpha_on_a_directed_path_matches_the_closed_form() {
    // ρ(α) = (1 − α)² + α²σ² is least at α = 1/(1 + σ²), where it is
    // σ²/(1 + σ²); s*(α) = (2/α − 1)/σ² grows without bound as α → 0, so
    // its maximum over the scanned range is at the range's lower end.
    let sigma2 = 2.9996;
    let s = scenario(&format!(
        "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"directed\"\nagents = 8\nedges = {}\n\
         [channel]\nvariance = {sigma2}\n[protocol]\nalpha = 0.5\ndelta = 0.5\nQ = 1.0\n",
        tree_edges(&(0..7).collect::<Vec<_>>())
    ));
    let opts = AnalyzeOptions {
        exact_options: robust_consensus::exact::ExactOptions {
            best_alpha: robust_consensus::exact::BestAlphaPolicy::Always,
            ..Default::default()
        },
        ..Default::default()
    };
    let (an, _) = analyze_with(&s, opts).unwrap();
    let e = an.exact.expect("exact");
    assert_eq!(e.mean_square_stable, Some(true), "ρ = 0.9999 at α = 0.5");
    let b = e.best_alpha.expect("best α");
    let want_alpha = 1.0 / (1.0 + sigma2);
    let want_rho = sigma2 / (1.0 + sigma2);
    assert!(
        (b.alpha_min_radius - want_alpha).abs() < 1e-5,
        "α = {}",
        b.alpha_min_radius
    );
    assert!(
        b.min_radius >= want_rho * (1.0 - 1e-9),
        "min ρ {} below the true minimum {want_rho}",
        b.min_radius
    );
    assert!(
        b.min_radius - want_rho <= 1e-9,
        "min ρ {} vs {want_rho}",
        b.min_radius
    );
    assert!(b.max_scale_at_edge, "s* grows toward α → 0");
    let want_s = (2.0 / b.alpha_max_scale - 1.0) / sigma2;
    let max_scale = b.max_scale.expect("bounded at every α > 0");
    assert!(
        (max_scale - want_s).abs() <= 1e-8 * want_s,
        "s* = {max_scale} vs {want_s}"
    );
    // A brute-force scan finds nothing better inside the range.
    for i in 0..=400 {
        let a = 0.5 / 30.0 * 900f64.powf(i as f64 / 400.0);
        let r = (1.0 - a).powi(2) + a * a * sigma2;
        assert!(
            r >= b.min_radius * (1.0 - 1e-9),
            "α = {a}: ρ = {r} < {}",
            b.min_radius
        );
    }
}

#[test]
fn leader_follower_chains_match_the_dense_reference() {
    for (pinned, channel) in [
        ("[2]", "variance = 0.3"),
        ("[2, 6]", "variance = 0.2\ncoupling = \"reciprocal\""),
        ("[4]", "model = \"dropout\"\ndelivery = 0.8"),
    ] {
        let s = case(
            &format!("topology = \"leader-follower\"\nagents = 8\nfamily = \"path\"\npinned = {pinned}"),
            channel,
        );
        check_against_dense(&format!("leader-follower path, pinned {pinned}, {channel}"), &s);
    }
}

/// Multi-input agents (`m = 2, 3`, `n` up to 6): every topology, both
/// couplings, input channels and dropout against the dense reference, and
/// the full certificate checked in the state space.
#[test]
fn multi_input_agents_match_the_dense_reference() {
    let agents = [
        // n = 3, m = 2, coupled.
        (
            "coupled n = 3, m = 2",
            "A = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]",
            "alpha = 0.2\ndelta = 0.5",
        ),
        // n = 4, m = 3, coupled and unstable.
        (
            "coupled n = 4, m = 3",
            "A = [[1.05, 0.2, 0.0, 0.0], [0.0, 1.0, 0.4, 0.0], [0.0, 0.0, 0.98, 0.3], [0.2, 0.0, 0.0, 1.0]]\n\
             B = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]",
            "alpha = 0.15\ndelta = 0.5",
        ),
        // 3-D double integrators: n = 6, m = 3 (the drones' dynamics).
        (
            "3-D double integrators",
            "A = [[1,0,0,1,0,0],[0,1,0,0,1,0],[0,0,1,0,0,1],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]\n\
             B = [[0,0,0],[0,0,0],[0,0,0],[1,0,0],[0,1,0],[0,0,1]]",
            "alpha = 0.2\ndelta = 0.6\nQ = [[2,0,0,0.5,0,0],[0,1,0,0,0.3,0],[0,0,1,0,0,0],[0.5,0,0,1,0,0],[0,0.3,0,0,1,0],[0,0,0,0,0,1]]",
        ),
    ];
    let graphs = [
        (
            "cycle",
            "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
            "variance = 0.3",
        ),
        (
            "reciprocal",
            "topology = \"undirected\"\nagents = 5\nedges = [[1,2],[2,3],[3,4],[4,5],[1,3]]",
            "variance = 0.2\ncoupling = \"reciprocal\"\ninput_variance = 0.1",
        ),
        (
            "inputs",
            "topology = \"undirected\"\nagents = 4\nfamily = \"complete\"",
            "variance = 0.1\ninput_variance = 0.2",
        ),
        (
            "leader-follower",
            "topology = \"leader-follower\"\nagents = 5\nfamily = \"path\"\npinned = [2]",
            "variance = 0.4",
        ),
        (
            "directed",
            "topology = \"directed\"\nagents = 5\nedges = [[1,2],[2,3],[3,4],[4,5],[5,1],[1,3]]",
            "variance = 0.3\ninput_variance = 0.1",
        ),
        (
            "directed path",
            "topology = \"directed\"\nagents = 4\nfamily = \"path\"",
            "variance = 0.5",
        ),
        (
            "dropout",
            "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
            "model = \"dropout\"\ndelivery = 0.7",
        ),
        (
            "unequal means",
            "topology = \"undirected\"\nagents = 4\nfamily = \"cycle\"",
            "model = \"dropout\"\ndelivery = 0.8\n[[channel.link]]\nfrom = 1\nto = 2\ndelivery = 0.5",
        ),
    ];
    let mut verdicts = [0usize; 2];
    for (aname, agent, protocol) in agents {
        for (gname, graph, channel) in graphs {
            let name = format!("{aname}, {gname}");
            let s = scenario(&format!(
                "[agent]\n{agent}\n[graph]\n{graph}\n[channel]\n{channel}\n[protocol]\n{protocol}\n"
            ));
            if gname == "directed path" {
                // A Jordan block of size N − 1: the dense eigenvalues are
                // good to ε^(1/(N−1)) only; the closed form of the docs.
                let d = design(&s);
                let (rho, r0, sstar) = tree_closed_form(&s.agent.a, &s.agent.b, &d.k, d.alpha, 0.5);
                check_tree(&name, &s, rho, r0, sstar);
            } else {
                check_against_dense(&name, &s);
            }
            // best_alpha runs the same analysis at other α (tested above).
            let (an, _) = analyze_with(&s, exact_without_best_alpha()).unwrap();
            let ex = an.exact.as_ref().expect("exact analysis");
            assert!(!ex.skipped, "{name}: skipped: {:?}", ex.reason);
            let stable = ex.mean_square_stable.expect("decided");
            verdicts[usize::from(stable)] += 1;
            let cert = ex.certificate.as_ref().unwrap();
            if cert.kind != "mean-unstable" {
                let full = cert.full_check.as_ref().expect("full certificate formed");
                assert!(full.holds, "{name}: full certificate: {}", full.statement);
            }
        }
    }
    // Both verdicts occur among the cases.
    assert!(verdicts[0] >= 3 && verdicts[1] >= 3, "verdicts {verdicts:?}");
}

#[test]
fn multi_input_trajectory_matches_the_dense_recursion() {
    let s = scenario(
        "[agent]\nA = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]\n\
         [graph]\ntopology = \"directed\"\nagents = 4\nfamily = \"cycle\"\n[channel]\nvariance = 0.3\ninput_variance = 0.1\n\
         [protocol]\nalpha = 0.2\ndelta = 0.5\n",
    );
    check_trajectory(&s);
}

/// The modal path for `m > 1` (kernel factor compressed to a few mode
/// functions) against the time-domain sums of the Markov path, entry by
/// entry, on undirected graphs with and without input × link terms.
#[test]
fn modal_and_markov_paths_agree_for_multi_input_agents() {
    use robust_consensus::exact::operator::{Structure, reduced};
    let agents = [
        "A = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]",
        "A = [[1,0,0,1,0,0],[0,1,0,0,1,0],[0,0,1,0,0,1],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]\n\
         B = [[0,0,0],[0,0,0],[0,0,0],[1,0,0],[0,1,0],[0,0,1]]",
    ];
    let graphs = [
        (
            "agents = 12\nfamily = \"random-regular\"\ndegree = 3\nseed = 4",
            "variance = 0.3",
        ),
        (
            "agents = 8\nfamily = \"ring-lattice\"\nneighbors = 2",
            "variance = 0.2\ninput_variance = 0.1\ncoupling = \"reciprocal\"",
        ),
    ];
    for agent in agents {
        for (graph, channel) in graphs {
            let s = scenario(&format!(
                "[agent]\n{agent}\n[graph]\ntopology = \"undirected\"\n{graph}\n[channel]\n{channel}\n[protocol]\nalpha = 0.2\ndelta = 0.5\n"
            ));
            let d = design(&s);
            let model = model_of(&s, &s.channels, &d).unwrap();
            let ex = Exact::new(model.clone());
            assert!(matches!(ex.structure, Structure::Modal { .. }));
            let r0 = ex.mean_radius;
            for theta in [r0 * 1.01, r0 * 1.1, r0 * 1.5] {
                let a = reduced(&model, &ex.structure, theta).unwrap();
                let b = reduced(&model, &Structure::Markov, theta).unwrap();
                for (x, y) in [(&a.m1, &b.m1), (&a.m2, &b.m2)] {
                    let big = robust_consensus::linalg::max_abs(y.as_ref());
                    let diff = robust_consensus::linalg::max_abs((x - y).as_ref());
                    assert!(
                        diff <= 1e-12 * big.max(1e-300),
                        "{agent}, {graph}, θ = {theta}: {diff} of {big}"
                    );
                }
            }
        }
    }
}

/// Random multi-input agents (n = 2..5, m = 2..3, sparse couplings), graphs
/// and channel models, fixed seed: ρ to 1e-9 of the dense reference with
/// the bracket containing it, and the full analysis without a panic.
#[test]
fn random_multi_input_agents_match_the_dense_reference() {
    let mut state: u64 = 3;
    let mut rnd = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let cases = 40;
    let mut fails = 0;
    for case in 0..cases {
        let n = 2 + (rnd() * 4.0) as usize;
        let m = 2 + (rnd() * 2.0) as usize;
        let m = m.min(n);
        let a = toml_matrix(n, n, |i, j| {
            if i == j {
                0.9 + 0.2 * rnd()
            } else if rnd() < 0.4 {
                rnd() - 0.5
            } else {
                0.0
            }
        });
        let b = toml_matrix(n, m, |i, j| {
            if i == j {
                1.0
            } else if rnd() < 0.3 {
                rnd() - 0.5
            } else {
                0.0
            }
        });
        let na = 3 + (rnd() * 4.0) as usize;
        let graphs = [
            format!("topology = \"undirected\"\nagents = {na}\nfamily = \"cycle\""),
            format!("topology = \"undirected\"\nagents = {na}\nfamily = \"complete\""),
            format!("topology = \"directed\"\nagents = {na}\nfamily = \"cycle\""),
            format!("topology = \"leader-follower\"\nagents = {na}\nfamily = \"path\"\npinned = [2]"),
            format!("topology = \"undirected\"\nagents = {na}\nfamily = \"path\""),
        ];
        let g = &graphs[(rnd() * graphs.len() as f64) as usize];
        let channels = [
            format!("variance = {:.3}", 0.5 * rnd()),
            format!("variance = {:.3}\ncoupling = \"reciprocal\"", 0.5 * rnd()),
            format!(
                "variance = {:.3}\ninput_variance = {:.3}",
                0.3 * rnd(),
                0.3 * rnd()
            ),
            format!("model = \"dropout\"\ndelivery = {:.3}", 0.5 + 0.5 * rnd()),
            "model = \"rice\"\nk_factor = 2.0\nomega = 1.0".to_string(),
            format!("model = \"uniform\"\nhalf_width = {:.3}", 0.9 * rnd()),
        ];
        let ch = &channels[(rnd() * channels.len() as f64) as usize];
        if g.contains("leader") && ch.contains("input") {
            continue;
        }
        let alpha = 0.05 + 0.3 * rnd();
        let text = format!(
            "[agent]\nA = [{}]\nB = [{}]\n[graph]\n{g}\n[channel]\n{ch}\n[protocol]\nalpha = {alpha:.3}\ndelta = 0.3\n",
            a.join(", "),
            b.join(", ")
        );
        let Ok(s) = Scenario::from_toml(&text, Path::new(".")) else {
            continue;
        };
        let Ok((_, d)) = analyze_with(
            &s,
            AnalyzeOptions {
                exact: false,
                ..Default::default()
            },
        ) else {
            continue;
        };
        let result = std::panic::catch_unwind(|| {
            let reference = dense(&s, &d);
            let ex = Exact::new(model_of(&s, &s.channels, &d).expect("covered"));
            let rho = ex.spectral_radius();
            let want = reference.radius(1.0);
            let ok_rho = (rho.value - want).abs() <= 1e-9 * want
                && rho.bracket[0] <= want * (1.0 + 1e-9)
                && want <= rho.bracket[1] * (1.0 + 1e-9);
            let (an, _) = analyze_with(&s, exact_without_best_alpha()).unwrap();
            let e = an.exact.unwrap();
            (
                ok_rho,
                rho,
                want,
                e.mean_square_stable,
                e.certificate.map(|c| (c.kind, c.full_check.map(|f| f.holds))),
            )
        });
        match result {
            Ok((ok, rho, want, stable, cert)) => {
                if !ok {
                    fails += 1;
                    eprintln!("case {case} MISMATCH ρ {:?} dense {want}\n{text}", rho);
                } else if stable.is_some()
                    && let Some((kind, Some(false))) = cert
                {
                    fails += 1;
                    eprintln!("case {case} full cert {kind} failed, ρ {}\n{text}", rho.value);
                }
            }
            Err(_) => {
                fails += 1;
                eprintln!("case {case} PANIC\n{text}");
            }
        }
    }
    assert_eq!(fails, 0);
}

/// The rows `"[a, b, …]"` of a `rows × cols` TOML matrix with entries
/// `f(i, j)` (taken row by row) to three decimals.
/// The exact analysis without the best-α scan (tested on its own).
fn exact_without_best_alpha() -> AnalyzeOptions {
    AnalyzeOptions {
        exact: true,
        exact_options: ExactOptions {
            best_alpha: BestAlphaPolicy::Never,
            ..Default::default()
        },
    }
}

fn toml_matrix(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Vec<String> {
    (0..rows)
        .map(|i| {
            let row: Vec<String> = (0..cols).map(|j| format!("{:.3}", f(i, j))).collect();
            format!("[{}]", row.join(", "))
        })
        .collect()
}

/// The pole model's secular step (`operator::Pole`) on a network where the
/// noise raises ρ(T) barely above ρ(T₀) (random 6-regular graph, Remark 2's
/// α, the regular6 benchmarks' setting): from θ = 1 it lands within a few
/// per cent of the root in `ln(θ − ρ(T₀))`, from there on the root to 1e-6
/// of `θ − ρ(T₀)`; the root is the dense reference's ρ. The same for
/// two-input agents (the block secular equation). A repeated slowest
/// eigenvalue (a ring) has no rank-one pole.
#[test]
fn the_secular_step_of_the_pole_lands_on_the_radius() {
    use robust_consensus::exact::operator::Pole;
    check_secular_step(
        "one input",
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
         [graph]\ntopology = \"undirected\"\nagents = 16\nfamily = \"random-regular\"\ndegree = 6\nseed = 3\n",
        0.1,
    );
    // Two inputs (planar double integrators, q = 3 pairs per group): the
    // block secular equation.
    check_secular_step(
        "two inputs",
        "[agent]\nA = [[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]]\nB = [[0, 0], [1, 0], [0, 0], [0, 1]]\n\
         [graph]\ntopology = \"undirected\"\nagents = 10\nfamily = \"random-regular\"\ndegree = 4\nseed = 3\n",
        0.5,
    );
    let ring = case(
        "topology = \"undirected\"\nagents = 12\nfamily = \"cycle\"",
        "variance = 0.3",
    );
    let dr = design(&ring);
    let mr = model_of(&ring, &ring.channels, &dr).unwrap();
    let er = Exact::new(mr.clone());
    assert!(Pole::of(&mr, &er.structure, er.slowest_mode.0, er.mean_radius).is_none());
}

/// [`the_secular_step_of_the_pole_lands_on_the_radius`] on the agents and
/// graph of `head` (links of variance 0.3, Remark 2's α, the MARE gain):
/// the step from θ = 1 within `first_tol` of the root in `ln(θ − ρ(T₀))`,
/// the next within 1e-6 of `θ − ρ(T₀)`, the root the dense reference's ρ.
fn check_secular_step(name: &str, head: &str, first_tol: f64) {
    use robust_consensus::exact::operator::{Pole, reduced};
    use robust_consensus::exact::perron::perron_of;
    let s = scenario(&format!(
        "{head}[channel]\nvariance = 0.3\n[protocol]\nalpha = \"remark2\"\ndelta = 0.9\nQ = 3.0\n"
    ));
    let d = design(&s);
    let want = dense(&s, &d).radius(1.0);
    let model = model_of(&s, &s.channels, &d).unwrap();
    let ex = Exact::new(model.clone());
    let r0 = ex.mean_radius;
    assert!(
        want - r0 < 1e-4 * r0,
        "{name}: the noise should barely raise ρ: {want} vs {r0}"
    );
    let pole = Pole::of(&model, &ex.structure, ex.slowest_mode.0, r0).expect("a simple slowest mode");
    let step = |theta: f64| {
        let m = reduced(&model, &ex.structure, theta).unwrap().combined(1.0);
        let rho = perron_of(model.m, &m, None, 1e-12, 5000).value();
        pole.step(&model, theta, rho, &m).expect("a root above ρ(T₀)")
    };
    let x = |t: f64| (t - r0).ln();
    let first = step(1.0);
    assert!(
        (x(first) - x(want)).abs() <= first_tol,
        "{name}, from θ = 1: {first} (x = {}) vs ρ = {want} (x = {})",
        x(first),
        x(want)
    );
    let second = step(first);
    assert!(
        (second - want).abs() <= 1e-6 * (want - r0),
        "{name}, second step {second} vs ρ = {want} (θ − ρ(T₀) = {})",
        want - r0
    );
    let rho = ex.spectral_radius();
    assert!(
        (rho.value - want).abs() <= 1e-10 * want,
        "{name}: ρ = {}",
        rho.value
    );
}
