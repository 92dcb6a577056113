//! The exact mean-square analysis against a dense Kronecker reference built
//! here from the graph, the channels and the design (independently of
//! `exact::model`), and against closed forms (module docs of `exact`).

use std::path::Path;

use faer::Mat;
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::channel::Coupling;
use robust_consensus::design::Design;
use robust_consensus::exact::{Exact, initial_covariance, model_of};
use robust_consensus::graph::Topology;
use robust_consensus::linalg::{Matrix, spectral_radius};
use robust_consensus::scenario::Scenario;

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

/// The dense reference: `T₀`, `T₁` (power-1 terms) and `T₂` (input × link)
/// as Kronecker matrices on an orthonormal basis of the disagreement space.
struct Dense {
    /// `Ā` on the basis (ρ(T₀) = ρ(Ā)²).
    a0: Matrix,
    t0: Matrix,
    t1: Matrix,
    t2: Matrix,
}

fn kron(a: &Matrix, b: &Matrix) -> Matrix {
    Matrix::from_fn(a.nrows() * b.nrows(), a.ncols() * b.ncols(), |i, j| {
        a[(i / b.nrows(), j / b.ncols())] * b[(i % b.nrows(), j % b.ncols())]
    })
}

fn dense(s: &Scenario, d: &Design) -> Dense {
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

fn crate_scale(m: &Matrix, s: f64) -> Matrix {
    robust_consensus::linalg::scale(m.as_ref(), s)
}

impl Dense {
    fn radius(&self, s: f64) -> f64 {
        let m = &(&self.t0 + &crate_scale(&self.t1, s)) + &crate_scale(&self.t2, s * s);
        spectral_radius(m.as_ref())
    }
    /// Mean-square stability at scale `s` by Lyapunov: `(I − T)x = vec I`
    /// has a positive definite solution (T is a positive map).
    fn stable(&self, s: f64) -> bool {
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
    fn critical_scale(&self) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        while self.stable(hi) {
            lo = hi;
            hi *= 2.0;
        }
        for _ in 0..64 {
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
    let d = design(&s);
    let m = model_of(&s, &s.channels, &d).unwrap();
    let x0 = initial_covariance(&s, &m);
    let traj = Exact::new(m).mean_square_trajectory(&x0, 30);
    // Dense: vec X(k+1) = (T₀ + T₁ + T₂) vec X(k) on the basis; D = tr X.
    let r = dense(&s, &d);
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
