//! The Monte Carlo engine: channel samplers against their moments,
//! determinism across thread counts, exact special cases, divergence, and
//! the batch-means interval against the exact `D(k)` of the second-moment
//! recursion.

use std::path::Path;

use rand::SeedableRng;
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::channel::ChannelModel;
use robust_consensus::design::Design;
use robust_consensus::exact::{Exact, initial_covariance, model_of};
use robust_consensus::scenario::Scenario;
use robust_consensus::simulation::{NoiseSampling, RunOptions, Sampler, SimulationResult, Simulator};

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

fn simulate(
    s: &Scenario,
    threads: usize,
    sampling: NoiseSampling,
    f: impl FnOnce(&mut RunOptions),
) -> SimulationResult {
    let d = design(s);
    let sim = Simulator::new(s, &d, sampling);
    let mut opts = RunOptions::from_scenario(s);
    f(&mut opts);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| sim.run(&opts, &|_| {})).unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn every_model_sampler_has_its_mean_and_variance() {
    let models = [
        ChannelModel::Gaussian { variance: 0.7 },
        ChannelModel::Dropout { delivery: 0.3 },
        ChannelModel::Uniform { half_width: 0.8 },
        ChannelModel::Rice {
            k_factor: 0.0,
            omega: 2.0,
        },
        ChannelModel::Rice {
            k_factor: 3.0,
            omega: 1.0,
        },
        ChannelModel::GilbertElliott {
            p_good_to_bad: 0.1,
            p_bad_to_good: 0.3,
            loss_good: 0.05,
            loss_bad: 0.8,
        },
    ];
    let n = 400_000;
    for m in models {
        let sampler = Sampler::of(&m);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(11);
        let mut bad = false;
        let xs: Vec<f64> = (0..n).map(|_| sampler.draw(&mut rng, &mut bad)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64;
        let mu = m.mean();
        let gain_var = m.variance() * mu * mu;
        // Standard errors from the sample size; the Markov chain's are
        // inflated by its correlation time 1/(p_gb + p_bg) (here 2.5 steps).
        let inflate = if m.is_white() { 1.0 } else { 6.0 };
        let se_mean = (gain_var / n as f64).sqrt() * inflate;
        let fourth = xs.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64;
        let se_var = ((fourth - var * var) / n as f64).sqrt() * inflate;
        assert!(
            (mean - mu).abs() < 5.0 * se_mean,
            "{m:?}: mean {mean} vs μ = {mu}"
        );
        assert!(
            (var - gain_var).abs() < 5.0 * se_var,
            "{m:?}: Var g {var} vs μ²σ² = {gain_var}"
        );
    }
}

const PAPER: &str = robust_consensus::scenario::PAPER_EXAMPLE;

/// The agent of `../shared/peers/bench-drones.toml`: a 3-D double
/// integrator (n = 6, m = 3, sample time 0.1).
const DRONE_AGENT: &str = "[agent]\n\
    A = [[1,0.1,0,0,0,0],[0,1,0,0,0,0],[0,0,1,0.1,0,0],[0,0,0,1,0,0],[0,0,0,0,1,0.1],[0,0,0,0,0,1]]\n\
    B = [[0.005,0,0],[0.1,0,0],[0,0.005,0],[0,0.1,0],[0,0,0.005],[0,0,0.1]]\n";

#[test]
fn outputs_are_bit_identical_for_any_thread_count() {
    let s = scenario(PAPER);
    let ring = scenario(
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 40\n\
         family = \"ring-lattice\"\nneighbors = 2\n[channel]\nmodel = \"dropout\"\ndelivery = 0.6\ninput_variance = 0.05\n\
         [protocol]\nalpha = 0.1\ndelta = 0.9\n[simulation]\nruns = 23\nsteps = 60\nseed = 4\n",
    );
    let rice = scenario(
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"leader-follower\"\nagents = 7\n\
         family = \"path\"\npinned = [2]\n[channel]\nmodel = \"rice\"\nk_factor = 1.0\nomega = 1.0\ncoupling = \"reciprocal\"\n\
         [protocol]\nalpha = 0.2\ndelta = 0.9\n[simulation]\nruns = 17\nsteps = 40\n",
    );
    // 1100 and 600 agents: the lane blocks have 5 and 3 tiles of 256, and
    // with two or more threads a helper thread takes tiles beside the
    // block's own, in an order that varies from pass to pass, for the last
    // blocks, fewer than the threads (21 runs = 3 blocks on 2 threads: two
    // alone, one shared; 12 runs = 2 blocks on 3 threads: both shared).
    let big_gaussian = scenario(
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 1100\n\
         family = \"ring-lattice\"\nneighbors = 3\n[channel]\nvariance = 0.5\ninput_variance = 0.02\n\
         [protocol]\nalpha = 0.08\ndelta = 0.9\n[simulation]\nruns = 21\nsteps = 50\nseed = 9\nx0 = \"random\"\n",
    );
    let big_dropout = scenario(
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"leader-follower\"\nagents = 600\n\
         family = \"path\"\npinned = [2]\n[channel]\nmodel = \"dropout\"\ndelivery = 0.8\n\
         [protocol]\nalpha = 0.2\ndelta = 0.9\n[simulation]\nruns = 12\nsteps = 40\nseed = 5\nx0 = \"random\"\n",
    );
    // 3-D double integrators (n = 6, m = 3) on 700 agents: the
    // multi-input lane pass with a helper thread, per-link variances.
    let drones = scenario(&format!(
        "{DRONE_AGENT}[graph]\ntopology = \"undirected\"\nagents = 700\nfamily = \"ring-lattice\"\nneighbors = 3\n\
         [channel]\nvariance = 0.3\ninput_variance = 0.02\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 0.7\n\
         [protocol]\nalpha = 0.04\ndelta = 0.9\n[simulation]\nruns = 19\nsteps = 40\nseed = 3\nx0 = \"random\"\n"
    ));
    let drones_dropout = scenario(&format!(
        "{DRONE_AGENT}[graph]\ntopology = \"undirected\"\nagents = 600\nfamily = \"random-geometric\"\nradius = 0.08\nseed = 2\n\
         [channel]\nmodel = \"dropout\"\ndelivery = 0.7\n\
         [protocol]\nalpha = 0.04\ndelta = 0.9\n[simulation]\nruns = 11\nsteps = 40\nseed = 8\nx0 = \"random\"\n"
    ));
    // One input on a random geometric graph of 1100 agents numbered at
    // random: the link sums in a traversal order of their own, in a pass
    // before each step's (with the helper thread too).
    let geometric = scenario(
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 1100\n\
         family = \"random-geometric\"\nradius = 0.06\nseed = 4\n[channel]\nvariance = 0.5\n\
         [protocol]\nalpha = 0.04\ndelta = 0.9\n[simulation]\nruns = 21\nsteps = 50\nseed = 9\nx0 = \"random\"\n",
    );
    for (name, sc) in [
        ("geometric of 1100, gaussian", &geometric),
        ("drones, gaussian", &drones),
        ("drones, dropout", &drones_dropout),
        ("paper", &s),
        ("ring dropout", &ring),
        ("rice leader-follower", &rice),
        ("ring of 1100, gaussian with input noise", &big_gaussian),
        ("path of 600, dropout leader-follower", &big_dropout),
    ] {
        let one = simulate(sc, 1, NoiseSampling::Aggregated, |o| o.runs = o.runs.min(101));
        for threads in [2, 3] {
            let many = simulate(sc, threads, NoiseSampling::Aggregated, |o| {
                o.runs = o.runs.min(101)
            });
            assert_eq!(
                bits(&one.mean_square),
                bits(&many.mean_square),
                "{name}, {threads}"
            );
            assert_eq!(
                bits(&one.mean_relative),
                bits(&many.mean_relative),
                "{name}, {threads}"
            );
            assert_eq!(
                bits(&one.interval.iter().flatten().copied().collect::<Vec<_>>()),
                bits(&many.interval.iter().flatten().copied().collect::<Vec<_>>()),
                "{name}, {threads}"
            );
        }
    }
}

#[test]
fn dropout_with_full_delivery_is_the_noise_free_simulation() {
    let text = |ch: &str| {
        format!(
            "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 6\n\
             family = \"cycle\"\n[channel]\n{ch}\n[protocol]\nalpha = 0.25\ndelta = 0.9\nQ = 3.0\n[simulation]\nruns = 9\nsteps = 30\nx0 = \"random\"\n"
        )
    };
    let a = simulate(
        &scenario(&text("model = \"dropout\"\ndelivery = 1.0")),
        2,
        NoiseSampling::Aggregated,
        |_| {},
    );
    let b = simulate(
        &scenario(&text("variance = 0.0")),
        2,
        NoiseSampling::Aggregated,
        |_| {},
    );
    assert_eq!(bits(&a.mean_square), bits(&b.mean_square));
    assert_eq!(bits(&a.mean_relative), bits(&b.mean_relative));
    // And a dropout just below 1 is not the same process.
    let c = simulate(
        &scenario(&text("model = \"dropout\"\ndelivery = 0.999")),
        2,
        NoiseSampling::Aggregated,
        |_| {},
    );
    assert_ne!(bits(&a.mean_square), bits(&c.mean_square));
}

#[test]
fn paper_example_reaches_consensus_as_in_fig_5() {
    let s = scenario(PAPER);
    let r = simulate(&s, 2, NoiseSampling::Aggregated, |_| {});
    assert_eq!(r.runs, 1000);
    assert!(r.diverged.is_empty());
    let t = r.steps;
    assert!(
        r.mean_square[t] < 1e-2 * r.mean_square[0],
        "D(T) = {}",
        r.mean_square[t]
    );
    // Averaged relative states at the last recorded step are near 0
    // (they start between −2 and 3).
    let last = r.recorded_steps.len() - 1;
    let per = 6 * 2;
    let tail = &r.mean_relative[last * per..(last + 1) * per];
    assert!(tail.iter().all(|v| v.abs() < 0.05), "{tail:?}");
    // The empirical decay rate is close to the exact ρ.
    let d = design(&s);
    let rho = Exact::new(model_of(&s, &s.channels, &d).unwrap())
        .spectral_radius()
        .value;
    let rate = r.decay_rate.unwrap();
    assert!((rate - rho).abs() < 0.03, "decay {rate} vs ρ {rho}");
}

#[test]
fn unstable_design_diverges_and_is_reported() {
    let s = scenario(&PAPER.replace("variance = 1.5", "variance = 40.0"));
    let r = simulate(&s, 2, NoiseSampling::Aggregated, |o| {
        o.runs = 64;
        o.steps = 3000;
    });
    assert!(!r.diverged.is_empty(), "no run diverged");
    let k = r.diverged.iter().map(|d| d.step).min().unwrap();
    assert!(r.alive[k] < 64 && r.alive[0] == 64);
    assert!(r.alive.windows(2).all(|w| w[1] <= w[0]));
}

/// `D(k)` of the exact recursion for the scenario's initial states.
fn exact_d(s: &Scenario, steps: usize) -> Vec<f64> {
    let d = design(s);
    let m = model_of(s, &s.channels, &d).unwrap();
    let x0 = initial_covariance(s, &m);
    Exact::new(m).mean_square_trajectory(&x0, steps)
}

#[test]
fn batch_means_interval_covers_the_exact_mean_square() {
    // The paper's example (heavy-tailed ‖ξ‖²) and a leader-follower network
    // with random initial states, over several seeds: the 95 % interval must
    // cover the exact D(k) at nearly every checked step.
    let cases = [
        scenario(PAPER),
        scenario(
            "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"leader-follower\"\n\
             agents = 5\nfamily = \"path\"\npinned = [2, 5]\n[channel]\nvariance = 0.5\n[protocol]\nalpha = 0.2\ndelta = 0.9\n\
             [simulation]\nruns = 1000\nsteps = 50\nx0 = \"random\"\nx0_scale = 2.0\n",
        ),
    ];
    coverage(&cases, 6);
}

/// Over `seeds` seeds of every case, the 95 % interval must cover the
/// exact `D(k)` at nearly every fifth step; `D(0)` is exact for given
/// initial states, close for random ones.
fn coverage(cases: &[Scenario], seeds: u64) {
    let (mut covered, mut total) = (0, 0);
    for s in cases {
        let exact = exact_d(s, s.simulation.steps);
        for seed in 0..seeds {
            let r = simulate(s, 2, NoiseSampling::Aggregated, |o| o.seed = seed);
            for k in (5..=r.steps).step_by(5) {
                let [lo, hi] = r.interval[k];
                total += 1;
                if lo <= exact[k] && exact[k] <= hi {
                    covered += 1;
                }
            }
            assert!((r.mean_square[0] - exact[0]).abs() <= 0.1 * exact[0]);
        }
    }
    let rate = covered as f64 / total as f64;
    assert!(rate >= 0.85, "coverage {covered}/{total}");
}

#[test]
fn multi_input_simulation_matches_the_exact_mean_square() {
    // m = 2 (a coupled 3-state agent, input channels too) and m = 3 (3-D
    // double integrators), fixed seeds: the interval covers the exact D(k).
    let cases = [
        scenario(
            "[agent]\nA = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 6\nfamily = \"cycle\"\n[channel]\nvariance = 0.3\ninput_variance = 0.05\n\
             [protocol]\nalpha = 0.2\ndelta = 0.5\n[simulation]\nruns = 1000\nsteps = 60\n",
        ),
        scenario(
            "[agent]\nA = [[1,0,0,1,0,0],[0,1,0,0,1,0],[0,0,1,0,0,1],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]\n\
             B = [[0,0,0],[0,0,0],[0,0,0],[1,0,0],[0,1,0],[0,0,1]]\n\
             [graph]\ntopology = \"directed\"\nagents = 5\nfamily = \"cycle\"\n[channel]\nvariance = 0.4\n\
             [protocol]\nalpha = 0.2\ndelta = 0.6\n[simulation]\nruns = 1000\nsteps = 60\nx0 = \"random\"\n",
        ),
    ];
    coverage(&cases, 4);
}

#[test]
fn multi_input_dropout_and_rank_deficient_noise_match_the_exact_mean_square() {
    // Dropout with two inputs (a leader-follower path, input noise), and
    // 3-D double integrators on a path: at most two neighbours give link
    // noise of rank two or less in ℝ³ (the factor's zero pivots).
    let cases = [
        scenario(
            "[agent]\nA = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]\n\
             [graph]\ntopology = \"leader-follower\"\nagents = 5\nfamily = \"path\"\npinned = [2]\n\
             [channel]\nmodel = \"dropout\"\ndelivery = 0.7\ninput_variance = 0.05\n\
             [protocol]\nalpha = 0.2\ndelta = 0.5\n[simulation]\nruns = 1000\nsteps = 60\nx0 = \"random\"\n",
        ),
        scenario(&format!(
            "{DRONE_AGENT}[graph]\ntopology = \"undirected\"\nagents = 5\nfamily = \"path\"\n[channel]\nvariance = 0.5\n\
             [protocol]\nalpha = 0.2\ndelta = 0.9\n[simulation]\nruns = 1000\nsteps = 60\nx0 = \"random\"\n"
        )),
    ];
    coverage(&cases, 4);
}

#[test]
fn multi_input_aggregated_and_per_link_noise_have_the_same_statistics() {
    // Degree 4 > m = 3: a full-rank covariance per agent; the aggregated
    // draw (three normals per agent) and one normal per link agree with
    // each other and with the exact D(k).
    let s = scenario(&format!(
        "{DRONE_AGENT}[graph]\ntopology = \"undirected\"\nagents = 8\nfamily = \"ring-lattice\"\nneighbors = 2\n\
         [channel]\nvariance = 2.0\n[protocol]\nalpha = 0.2\ndelta = 0.9\n[simulation]\nruns = 2000\nsteps = 40\nx0 = \"random\"\n"
    ));
    let a = simulate(&s, 2, NoiseSampling::Aggregated, |_| ());
    let b = simulate(&s, 2, NoiseSampling::PerLink, |o| o.seed = 99);
    let exact = exact_d(&s, s.simulation.steps);
    for k in [5, 10, 20, 40] {
        let (ma, mb) = (a.mean_square[k], b.mean_square[k]);
        let se = (a.std_error[k].powi(2) + b.std_error[k].powi(2)).sqrt();
        assert!((ma - mb).abs() < 5.0 * se, "step {k}: {ma} vs {mb} (se {se})");
        for (name, v, e) in [
            ("aggregated", ma, a.std_error[k]),
            ("per-link", mb, b.std_error[k]),
        ] {
            assert!(
                (v - exact[k]).abs() < 5.0 * e.max(1e-3 * exact[k]),
                "step {k}: {name} {v} vs exact {}",
                exact[k]
            );
        }
    }
}

#[test]
fn aggregated_and_per_link_gaussian_noise_have_the_same_statistics() {
    let s = scenario(PAPER);
    let a = simulate(&s, 2, NoiseSampling::Aggregated, |o| o.runs = 2000);
    let b = simulate(&s, 2, NoiseSampling::PerLink, |o| {
        o.runs = 2000;
        o.seed = 99;
    });
    let exact = exact_d(&s, s.simulation.steps);
    for k in [5, 10, 20, 30] {
        let (ma, mb) = (a.mean_square[k], b.mean_square[k]);
        let se = (a.std_error[k].powi(2) + b.std_error[k].powi(2)).sqrt();
        assert!((ma - mb).abs() < 5.0 * se, "step {k}: {ma} vs {mb} (se {se})");
        assert!(
            (ma - exact[k]).abs() < 5.0 * a.std_error[k].max(1e-3 * exact[k]),
            "step {k}: aggregated {ma} vs exact {}",
            exact[k]
        );
        assert!(
            (mb - exact[k]).abs() < 5.0 * b.std_error[k].max(1e-3 * exact[k]),
            "step {k}: per-link {mb} vs exact {}",
            exact[k]
        );
    }
}
