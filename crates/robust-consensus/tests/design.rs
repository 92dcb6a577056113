//! Gains in the scenario and the exact-optimal design: known answers
//! (Elia's mean-square capacity of one fading link), a brute-force grid
//! over the two entries of a gain, the certificate at the optimum, and the
//! Monte Carlo on both sides of it.

use std::path::Path;

use robust_consensus::analysis::{Analysis, AnalyzeOptions, analyze_with};
use robust_consensus::design::Design;
use robust_consensus::exact::{Exact, model_of};
use robust_consensus::scenario::Scenario;
use robust_consensus::simulation::{NoiseSampling, RunOptions, Simulator};

fn scenario(text: &str) -> Scenario {
    Scenario::from_toml(text, Path::new(".")).expect("valid scenario")
}

fn analyse(s: &Scenario) -> (Analysis, Design) {
    analyze_with(s, AnalyzeOptions::default()).expect("analysis")
}

/// s* of the effective gain `f` (`α = 1`, `K = f`) on the scenario's network.
fn critical_scale(s: &Scenario, template: &Design, f: &[f64]) -> f64 {
    let mut d = template.clone();
    d.alpha = 1.0;
    d.k = faer::Mat::from_fn(1, f.len(), |_, j| f[j]);
    let ex = Exact::new(model_of(s, &s.channels, &d).unwrap());
    if ex.mean_radius >= 1.0 {
        return 0.0;
    }
    let (red, _) = ex.phi(1.0, None).unwrap();
    ex.critical_scale(&red).unwrap()
}

/// One follower pinned to the leader over one link of variance σ².
fn one_link(a: &str, b: &str, variance: f64) -> String {
    format!(
        "[agent]\nA = {a}\nB = {b}\n[graph]\ntopology = \"leader-follower\"\nagents = 2\nfamily = \"path\"\npinned = [2]\n\
         [channel]\nvariance = {variance}\n[protocol]\nalpha = 1.0\ndelta = 0.3\ngain = \"exact-optimal\"\n"
    )
}

#[test]
fn one_fading_link_reaches_the_mean_square_capacity() {
    // Scalar agent a: the error obeys e⁺ = (a + f(1 + Δ))e, mean-square
    // stable iff (a + f)² + f²σ² < 1, so the largest σ² over f is
    // 1/(a² − 1) at f = −(a² − 1)/a. A single-input vector agent: 1/(M(A)² − 1).
    for (a, b, mahler) in [
        ("[[2.0]]", "[[1.0]]", 2.0),
        ("[[1.3]]", "[[0.5]]", 1.3),
        ("[[1.2, 1.0], [0.0, 1.1]]", "[[0.0], [1.0]]", 1.2 * 1.1),
    ] {
        let s = scenario(&one_link(a, b, 0.2));
        let (an, _) = analyse(&s);
        let o = an.optimal_gain.expect("optimised");
        assert!(o.unbounded.is_none(), "{a}: {:?}", o.unbounded);
        let capacity = 1.0 / (mahler * mahler - 1.0);
        let got = o.optimal.critical_sigma2_max.unwrap();
        assert!(
            (got - capacity).abs() <= 1e-6 * capacity,
            "{a}: critical σ² {got} against 1/(M(A)² − 1) = {capacity}"
        );
        assert!(o.local_check.as_ref().unwrap().holds, "{a}");
        // The MARE gain at this α tolerates less.
        assert!(o.mare.critical_sigma2_max.unwrap() <= got * (1.0 + 1e-12), "{a}");
    }
}

#[test]
fn two_inputs_on_one_fading_link_reach_the_worst_mode_capacity() {
    // One scalar channel multiplying the whole input, m = 2, n = 3 (six gain
    // entries: the L-BFGS path). For an eigenvalue λ of A with left
    // eigenvector w, z = wᵀx obeys z⁺ = λz + (1 + Δ)v, v = wᵀBFx, and
    // E[z⁺² | x] = (λz + v)² + σ²v² ≥ λ²σ²z²/(1 + σ²): mean-square
    // stability needs σ² < 1/(|λ|² − 1) for every unstable λ, whatever the
    // number of inputs. Two inputs that reach the two unstable modes
    // separately attain it: the largest tolerable variance is
    // 1/(max|λ|² − 1), above the single-input 1/(M(A)² − 1).
    let s = scenario(&one_link(
        "[[1.2, 1.0, 0.3], [0.0, 1.1, 0.2], [0.0, 0.0, 0.5]]",
        "[[0.0, 1.0], [1.0, 0.0], [0.5, 1.0]]",
        0.2,
    ));
    let (an, _) = analyse(&s);
    let o = an.optimal_gain.expect("optimised");
    assert!(o.unbounded.is_none(), "{:?}", o.unbounded);
    let capacity = 1.0 / (1.2f64 * 1.2 - 1.0);
    let got = o.optimal.critical_sigma2_max.unwrap();
    assert!(
        (got - capacity).abs() <= 1e-6 * capacity,
        "critical σ² {got} against 1/(max|λ|² − 1) = {capacity}"
    );
    assert!(got > 1.0 / (1.32f64 * 1.32 - 1.0));
    assert!(o.local_check.as_ref().unwrap().holds);
    assert!(o.mare.critical_sigma2_max.unwrap() < got);
}

#[test]
fn the_mare_gain_with_delta_near_its_limit_approaches_the_capacity() {
    // The same link with the paper's design: the MARE gain, α optimal for
    // Theorem 2 and δ̆ just below 1/M(A). With one pinned follower λ = 1,
    // so the theorem asks σ²/(1 + σ²) ≤ δ̆² < 1/M(A)²: its largest σ²_max
    // over α tends to 1/(M(A)² − 1) as δ̆ → 1/M(A); and the exact analysis
    // of the designed gain at a variance near capacity tolerates it too.
    for (a, b, mahler) in [
        ("[[1.5]]", "[[1.0]]", 1.5),
        ("[[1.2, 1.0], [0.0, 1.1]]", "[[0.0], [1.0]]", 1.2 * 1.1),
    ] {
        let capacity = 1.0 / (mahler * mahler - 1.0);
        let mut last = 0.0;
        for eps in [1e-2, 1e-4, 1e-6] {
            let variance = capacity * (1.0 - eps);
            // δ̆² just above the theorem's σ²/(1 + σ²) ≈ (1 − ε/(1 + c))/M(A)².
            let delta = (1.0 - eps / (4.0 * (1.0 + capacity))) / mahler;
            let text = one_link(a, b, variance)
                .replace("alpha = 1.0", "alpha = \"optimal\"")
                .replace("delta = 0.3", &format!("delta = {delta}"))
                .replace("gain = \"exact-optimal\"\n", "");
            let (an, _) = analyse(&scenario(&text));
            let sf = &an.sufficient;
            assert_eq!(sf.certified, Some(true), "{a} ε = {eps}");
            let certified = sf.certified_sigma2_max.unwrap();
            assert!(
                certified <= capacity * (1.0 + 1e-12) && certified >= variance,
                "{a}: {certified} vs {capacity}"
            );
            assert!(certified >= last, "{a}: the certified σ²_max grows as δ̆ → 1/M(A)");
            last = certified;
            let ex = an.exact.expect("exact analysis");
            let exact = ex.critical_sigma2_max.unwrap();
            assert!(
                exact >= certified * (1.0 - 1e-9),
                "{a}: the exact margin covers the certified one"
            );
            assert!(
                exact <= capacity * (1.0 + 1e-6),
                "{a}: no gain beats the capacity: {exact}"
            );
        }
        assert!(
            (capacity - last) <= 1e-5 * capacity,
            "{a}: the certified σ²_max {last} approaches the capacity {capacity}"
        );
    }
}

#[test]
fn optimiser_beats_a_brute_force_grid_over_both_gain_entries() {
    // An unstable 2-state agent (M(A) = 1.155) on a 4-cycle: the objective
    // is bounded. Grid over F = αK in a box holding the stabilising gains,
    // then a fine local refinement of the grid's best.
    let s = scenario(
        "[agent]\nA = [[1.1, 0.2], [0.0, 1.05]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 4\n\
         family = \"cycle\"\n[channel]\nvariance = 0.05\n[protocol]\nalpha = 0.3\ndelta = 0.5\ngain = \"exact-optimal\"\n",
    );
    let (an, d) = analyse(&s);
    let o = an.optimal_gain.expect("optimised");
    assert!(o.unbounded.is_none());
    let s_opt = o.optimal.critical_scale.unwrap();
    let (mut best, mut at) = (0.0f64, [0.0f64; 2]);
    let (lo, hi, steps) = (-1.5f64, 0.5f64, 60);
    for i in 0..=steps {
        for j in 0..=steps {
            let f = [
                lo + (hi - lo) * i as f64 / steps as f64,
                lo + (hi - lo) * j as f64 / steps as f64,
            ];
            let v = critical_scale(&s, &d, &f);
            if v > best {
                best = v;
                at = f;
            }
        }
    }
    assert!(best > 0.0, "the grid holds stabilising gains");
    assert!(
        s_opt >= best * (1.0 - 1e-12),
        "optimiser {s_opt} below the grid's best {best} at {at:?}"
    );
    // Fine refinement: shrinking grids around the best point.
    let mut h = (hi - lo) / steps as f64;
    for _ in 0..8 {
        let c = at;
        for i in -5..=5 {
            for j in -5..=5 {
                let f = [c[0] + h * i as f64 / 5.0, c[1] + h * j as f64 / 5.0];
                let v = critical_scale(&s, &d, &f);
                if v > best {
                    best = v;
                    at = f;
                }
            }
        }
        h /= 4.0;
    }
    assert!(
        (s_opt - best).abs() <= 1e-4 * best,
        "optimiser {s_opt} against the refined grid {best} at {at:?}"
    );
}

#[test]
fn the_optimum_is_certified_below_and_fails_above() {
    let text = "[agent]\nA = [[1.1, 0.2], [0.0, 1.05]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 4\n\
         family = \"cycle\"\n[channel]\nvariance = 0.05\n[protocol]\nalpha = 0.3\ndelta = 0.5\ngain = \"exact-optimal\"\n";
    let s = scenario(text);
    let (an, _) = analyse(&s);
    let o = an.optimal_gain.expect("optimised");
    let sstar = o.optimal.critical_scale.unwrap();
    let k = &o.optimal.k[0];
    let given = |scale: f64, sim: &str| {
        text.replace(
            "gain = \"exact-optimal\"",
            &format!("gain = [[{:e}, {:e}]]", k[0], k[1]),
        )
        .replace(
            "variance = 0.05",
            &format!("variance = {:e}", 0.05 * scale * sstar),
        ) + sim
    };
    // At 0.99·s* the exact analysis proves consensus with a Lyapunov certificate.
    let (below, _) = analyse(&scenario(&given(0.99, "")));
    let ex = below.exact.unwrap();
    assert_eq!(ex.mean_square_stable, Some(true));
    assert_eq!(ex.certificate.as_ref().unwrap().kind, "lyapunov");
    assert_eq!(below.design.gain_rule, "given");
    assert_eq!(
        below.sufficient.certified,
        Some(false),
        "the theorems certify nothing for a given gain"
    );
    let (above, _) = analyse(&scenario(&given(1.01, "")));
    assert_eq!(above.exact.unwrap().mean_square_stable, Some(false));
    // Monte Carlo: decays at 0.8·s*, grows at 1.25·s* (fixed seeds), over
    // as many steps as the exact ρ needs for a factor of 20 either way.
    let trend = |scale: f64| {
        let (an, _) = analyse(&scenario(&given(scale, "")));
        let rho = an.exact.unwrap().spectral_radius.unwrap();
        let steps = ((20f64.ln() / rho.ln().abs()).ceil() as usize).clamp(50, 5000);
        let sim = format!("[simulation]\nruns = 400\nsteps = {steps}\nseed = 5\nx0 = \"random\"\n");
        let s = scenario(&given(scale, &sim));
        let (_, d) = analyze_with(
            &s,
            AnalyzeOptions {
                exact: false,
                ..Default::default()
            },
        )
        .unwrap();
        let r = Simulator::new(&s, &d, NoiseSampling::Aggregated)
            .run(&RunOptions::from_scenario(&s), &|_| {})
            .unwrap();
        (rho, r.mean_square[steps] / r.mean_square[0])
    };
    let ((r_lo, lo), (r_hi, hi)) = (trend(0.8), trend(1.25));
    assert!(r_lo < 1.0 && r_hi > 1.0, "exact ρ {r_lo}, {r_hi}");
    assert!(lo < 0.2, "D(T)/D(0) = {lo} at 0.8·s* (ρ = {r_lo})");
    // The sample mean of a growing, heavy-tailed ‖ξ‖² lags its mean (4.1
    // against the exact 20 here): growth is what is asserted.
    assert!(hi > 2.0, "D(T)/D(0) = {hi} at 1.25·s* (ρ = {r_hi})");
}

#[test]
fn a_vanishing_gain_is_reported_unbounded_for_marginal_agents() {
    // Double integrators (M(A) = 1): s* grows without bound as F → 0.
    let s = scenario(
        &robust_consensus::scenario::PAPER_EXAMPLE
            .replace("delta = 0.9", "delta = 0.9\ngain = \"exact-optimal\""),
    );
    let (an, d) = analyse(&s);
    let o = an.optimal_gain.expect("optimised");
    assert!(
        o.unbounded.as_deref().unwrap().contains("no optimum"),
        "{:?}",
        o.unbounded
    );
    assert_eq!(d.gain_rule, "mare", "the gain stays the MARE's");
    // The decay objective is bounded: ρ of the optimum at most the MARE's.
    let s = scenario(&robust_consensus::scenario::PAPER_EXAMPLE.replace(
        "delta = 0.9",
        "delta = 0.9\ngain = \"exact-optimal\"\nobjective = \"decay\"",
    ));
    let (an, d) = analyse(&s);
    let o = an.optimal_gain.expect("optimised");
    assert!(o.unbounded.is_none());
    assert!(o.optimal.spectral_radius <= o.mare.spectral_radius);
    assert_eq!(d.gain_rule, "exact-optimal");
    assert!(o.local_check.unwrap().holds);
}

#[test]
fn side_by_side_evaluations_give_the_same_optimum() {
    // Six gain entries (L-BFGS on forward differences): optimised from the
    // main thread (gradients and the local check on one pool per core) and
    // from inside a pool (one point after the other): the same bits.
    let s = scenario(
        "[agent]\nA = [[1.05, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.02]]\nB = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n\
         [graph]\ntopology = \"undirected\"\nagents = 5\nfamily = \"cycle\"\n[channel]\nvariance = 0.1\n\
         [protocol]\nalpha = 0.2\ndelta = 0.3\n",
    );
    let (an, d) = analyse(&s);
    let sigma2 = an.channels.sigma2_max;
    let opt = robust_consensus::scenario::Objective::Decay;
    let here = robust_consensus::design::optimal::optimise(&s, &d, opt, sigma2);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let inside = pool.install(|| robust_consensus::design::optimal::optimise(&s, &d, opt, sigma2));
    assert!(here.iterations > 0 && here.evaluations > 20, "{here:?}");
    assert_eq!(here.optimal.k, inside.optimal.k);
    assert_eq!(
        here.optimal.spectral_radius.to_bits(),
        inside.optimal.spectral_radius.to_bits()
    );
    assert_eq!(here.evaluations, inside.evaluations);
    assert_eq!(
        here.local_check.as_ref().map(|c| c.best_improvement.to_bits()),
        inside.local_check.as_ref().map(|c| c.best_improvement.to_bits())
    );
}
