//! Markov-switching networks: the exact coupled analysis against an
//! independent dense reference of the coupled second-moment operator, the
//! reductions with known answers, and bad `[markov]` sections.

use std::path::Path;

use faer::Mat;
use robust_consensus::analysis::analyze_with;
use robust_consensus::exact::switching;
use robust_consensus::scenario::Scenario;

mod common;

fn scenario(text: &str) -> Scenario {
    Scenario::from_toml(text, Path::new(".")).expect("valid scenario")
}

const HEAD: &str = "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
[graph]\ntopology = \"undirected\"\nagents = 4\nfamily = \"cycle\"\n\
[channel]\nvariance = 0.2\n\
[protocol]\nalpha = 0.3\ngain = [[-0.4, -1.1]]\n";

/// The dense reference of mode `mode`: `T_s = T₀ + T₁ + T₂` of the shared
/// Kronecker reference (`tests/common`: `Ā_s ⊗ Ā_s` and one term per link
/// noise, per reciprocal edge and per input channel, on an orthonormal basis
/// of the disagreement space), for the mode's graph and channels and the
/// network's protocol. Written from the model's equations, with none of the
/// library's exact code.
fn dense_mode(s: &Scenario, mode: usize) -> Mat<f64> {
    let sw = s.markov.as_ref().unwrap();
    let opts = robust_consensus::analysis::AnalyzeOptions {
        exact: false,
        ..Default::default()
    };
    let design = analyze_with(s, opts).expect("a design").1;
    let mut one = s.clone();
    one.graph = sw.modes[mode].graph.clone();
    one.channels = sw.modes[mode].channels.clone();
    one.markov = None;
    let d = common::dense(&one, &design);
    &(&d.t0 + &d.t1) + &d.t2
}

/// `ρ` of the coupled reference `[p_st T_s]` (block `(t, s)`).
fn dense_coupled_rho(s: &Scenario) -> f64 {
    let sw = s.markov.as_ref().unwrap();
    let ts: Vec<Mat<f64>> = (0..sw.len()).map(|i| dense_mode(s, i)).collect();
    let q = ts[0].nrows();
    let big = Mat::from_fn(q * sw.len(), q * sw.len(), |i, j| {
        let (t, s_) = (i / q, j / q);
        sw.transition[s_][t] * ts[s_][(i % q, j % q)]
    });
    spectral_radius(&big)
}

fn spectral_radius(m: &Mat<f64>) -> f64 {
    let e = m.eigen().expect("eigenvalues");
    let v = e.S().column_vector();
    (0..v.nrows()).map(|i| v[i].norm()).fold(0.0, f64::max)
}

fn switching_report(s: &Scenario) -> switching::SwitchingReport {
    let (a, _) = analyze_with(s, Default::default()).expect("analysis");
    assert!(
        a.exact.is_none(),
        "a switching network has no single-network exact report"
    );
    a.switching.expect("the switching analysis")
}

fn check_against_reference(s: &Scenario, name: &str) -> switching::SwitchingReport {
    let r = switching_report(s);
    let want = dense_coupled_rho(s);
    assert!(
        (r.rho - want).abs() <= 1e-8 * want,
        "{name}: ρ̂ {} vs dense {want}",
        r.rho
    );
    let upper = r.rho_upper.expect("a verified upper bound");
    assert!(
        r.rho_lower <= want && want <= upper,
        "{name}: [{}, {upper}] ∌ {want}",
        r.rho_lower
    );
    assert!(r.rho_lower > 0.0, "{name}: a verified lower bound");
    // The verdict's certificate, checked as `rcons verify` checks its
    // file (after a round trip through JSON), on the reference's side of 1.
    if (want - 1.0).abs() > 1e-6 {
        let file = r.certificate_file.as_ref().expect("a certificate file");
        let text = serde_json::to_string(file).unwrap();
        let back: switching::certificate::SwitchingCertificateFile = serde_json::from_str(&text).unwrap();
        let v = switching::certificate::verify(&back).expect("a well-formed file");
        assert!(v.holds, "{name}: {}", v.statement);
        assert_eq!(v.kind, if want < 1.0 { "lyapunov" } else { "unstable" }, "{name}");
    }
    r
}

#[test]
fn two_modes_with_different_graphs_and_variances_match_the_dense_reference() {
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.7, 0.3], [0.4, 0.6]]\n\
         [[markov.mode]]\nname = \"cycle\"\n\
         [[markov.mode]]\nname = \"path\"\n[markov.mode.graph]\nfamily = \"path\"\n[markov.mode.channel]\nvariance = 0.5\n"
    ));
    let r = check_against_reference(&s, "cycle/path");
    assert_eq!(
        r.method, "coupled operator",
        "different graphs: no shared mean loop"
    );
    assert_eq!(r.modes, ["cycle", "path"]);
    // π = (4/7, 3/7) for this chain.
    assert!((r.stationary[0] - 4.0 / 7.0).abs() < 1e-9);
    assert_eq!(r.mean_square_stable, Some(r.rho < 1.0));
}

#[test]
fn every_topology_coupling_and_channel_kind_matches_the_dense_reference() {
    let agent = "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
        [protocol]\nalpha = 0.3\ngain = [[-0.4, -1.1]]\n";
    // (name, [graph], [channel], the second mode's overrides)
    let cases = [
        (
            "leader-follower, pinned set switching",
            "topology = \"leader-follower\"\nagents = 5\nfamily = \"path\"\npinned = [2]",
            "variance = 0.3",
            "[markov.mode.graph]\npinned = [2, 4]\n[markov.mode.channel]\nvariance = 0.6\n",
        ),
        (
            "directed, an arc added",
            "topology = \"directed\"\nagents = 5\nfamily = \"cycle\"",
            "variance = 0.2",
            "[markov.mode.graph]\nedges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [1, 3]]\n\
             [markov.mode.channel]\nvariance = 0.4\n",
        ),
        (
            "reciprocal coupling",
            "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
            "variance = 0.3\ncoupling = \"reciprocal\"",
            "[markov.mode.graph]\nfamily = \"complete\"\n[markov.mode.channel]\nvariance = 0.15\n",
        ),
        (
            "dropout, a delivery per mode",
            "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
            "model = \"dropout\"\ndelivery = 0.8",
            "[markov.mode.graph]\nfamily = \"path\"\n[markov.mode.channel]\ndelivery = 0.5\n",
        ),
        (
            "input channels",
            "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
            "variance = 0.2\ninput_variance = 0.1",
            "[markov.mode.channel]\nvariance = 0.1\ninput_variance = 0.4\n",
        ),
        (
            "a gaussian mode and a dropout mode, leader-follower",
            "topology = \"leader-follower\"\nagents = 4\nfamily = \"cycle\"\npinned = [2, 3]",
            "variance = 0.25",
            "[markov.mode.channel]\nmodel = \"dropout\"\ndelivery = 0.6\n",
        ),
    ];
    for (name, graph, channel, second) in cases {
        let s = scenario(&format!(
            "{agent}[graph]\n{graph}\n[channel]\n{channel}\n\
             [markov]\ntransition = [[0.8, 0.2], [0.3, 0.7]]\n\
             [[markov.mode]]\nname = \"a\"\n[[markov.mode]]\nname = \"b\"\n{second}"
        ));
        let r = check_against_reference(&s, name);
        assert_eq!(r.mean_square_stable, Some(r.rho < 1.0), "{name}");
    }
}

#[test]
fn modes_that_share_their_mean_loop_take_the_noise_coordinates_and_match_the_dense_reference() {
    // Same graph in every mode, the variances and deliveries differ (on
    // undirected and leader-follower graphs): the
    // shared-mean path (`switching::shared`), against the dense reference
    // of the whole coupled operator, its verdict certified, and its s*
    // bracket against the dense ρ at both ends.
    let agent = "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
        [protocol]\nalpha = 0.3\ngain = [[-0.4, -1.1]]\n";
    let two = "transition = [[0.8, 0.2], [0.3, 0.7]]\n[[markov.mode]]\nname = \"a\"\n[[markov.mode]]\nname = \"b\"\n";
    // (name, [graph], [channel], [markov] with the later modes' overrides)
    let cases = [
        (
            "a jammer on a cycle",
            "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
            "variance = 0.2".to_string(),
            format!("{two}[markov.mode.channel]\nvariance = 0.9\n"),
        ),
        (
            "reciprocal coupling on a random regular graph",
            "topology = \"undirected\"\nagents = 8\nfamily = \"random-regular\"\ndegree = 3\nseed = 5",
            "variance = 0.2\ncoupling = \"reciprocal\"".to_string(),
            format!("{two}[markov.mode.channel]\nvariance = 0.6\n"),
        ),
        (
            "input channels: input × link terms of order two in s",
            "topology = \"undirected\"\nagents = 5\nfamily = \"cycle\"",
            "variance = 0.2\ninput_variance = 0.1".to_string(),
            format!("{two}[markov.mode.channel]\nvariance = 0.1\ninput_variance = 0.4\n"),
        ),
        (
            "unstable: a loud jammer",
            "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
            "variance = 0.2".to_string(),
            format!("{two}[markov.mode.channel]\nvariance = 9.5\n"),
        ),
        (
            "ring lattices of different reach (circulant: their Laplacians commute)",
            "topology = \"undirected\"\nagents = 10\nfamily = \"ring-lattice\"\nneighbors = 2",
            "variance = 0.2".to_string(),
            format!("{two}[markov.mode.graph]\nneighbors = 1\n[markov.mode.channel]\nvariance = 0.6\n"),
        ),
        (
            "a bursty loss: dropout, a delivery per mode",
            "topology = \"undirected\"\nagents = 6\nfamily = \"ring-lattice\"\nneighbors = 1",
            "model = \"dropout\"\ndelivery = 0.9".to_string(),
            format!("{two}[markov.mode.channel]\ndelivery = 0.4\n"),
        ),
        (
            "a gaussian mode and a dropout mode, leader-follower",
            "topology = \"leader-follower\"\nagents = 5\nfamily = \"cycle\"\npinned = [2, 3]",
            "variance = 0.25".to_string(),
            format!("{two}[markov.mode.channel]\nmodel = \"dropout\"\ndelivery = 0.6\n"),
        ),
        (
            "leader-follower, a jammer, input channels",
            "topology = \"leader-follower\"\nagents = 6\nfamily = \"path\"\npinned = [2, 5]",
            "variance = 0.2\ninput_variance = 0.05".to_string(),
            format!("{two}[markov.mode.channel]\nvariance = 0.7\n"),
        ),
        (
            "three modes in a cycle (complex eigenvalues of P)",
            "topology = \"undirected\"\nagents = 5\nfamily = \"path\"",
            "variance = 0.1".to_string(),
            "transition = [[0.1, 0.9, 0.0], [0.0, 0.1, 0.9], [0.9, 0.0, 0.1]]\n\
             [[markov.mode]]\nname = \"a\"\n\
             [[markov.mode]]\nname = \"b\"\n[markov.mode.channel]\nvariance = 0.5\n\
             [[markov.mode]]\nname = \"c\"\n[markov.mode.channel]\nvariance = 1.0\n"
                .to_string(),
        ),
    ];
    for (name, graph, channel, markov) in cases {
        let text = |scale: f64| {
            // Every variance of every mode times `scale`.
            let sc = |t: &str| {
                t.split('\n')
                    .map(|l| match l.split_once(" = ") {
                        Some((k, v)) if k.ends_with("variance") => {
                            format!("{k} = {}", scale * v.parse::<f64>().unwrap())
                        }
                        _ => l.to_string(),
                    })
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            format!(
                "{agent}[graph]\n{graph}\n[channel]\n{}\n[markov]\n{}",
                sc(&channel),
                sc(&markov)
            )
        };
        let s = scenario(&text(1.0));
        let r = check_against_reference(&s, name);
        assert_eq!(r.method, "noise coordinates", "{name}");
        assert_eq!(r.mean_square_stable, Some(r.rho < 1.0), "{name}");
        let upper = r.rho_upper.unwrap();
        assert!(
            upper - r.rho <= 1e-7 * r.rho,
            "{name}: upper end {upper} of ρ̂ {}",
            r.rho
        );
        let s_hat = r.s_star.expect("an s*");
        // The general path (Arnoldi on the whole tuple) on the same network.
        let (_, design) = analyze_with(&s, Default::default()).unwrap();
        let g = switching::analyze_coupled(&s, design.alpha, &design.k);
        assert_eq!(g.method, "coupled operator", "{name}");
        assert!(
            (g.rho - r.rho).abs() <= 1e-9 * r.rho,
            "{name}: ρ̂ {} vs {}",
            r.rho,
            g.rho
        );
        let gs = g.s_star.expect("the general path's s*");
        assert!((gs - s_hat).abs() <= 1e-7 * s_hat, "{name}: ŝ* {s_hat} vs {gs}");
        let [lo, hi] = r
            .s_star_bracket
            .unwrap_or_else(|| panic!("{name}: no s* bracket"));
        assert!(lo <= s_hat && s_hat <= hi, "{name}");
        // A dropout channel's variance `(1 − p)/p` is not a key the text
        // can scale: the dense checks of s* on the Gaussian cases only.
        if !text(1.0).contains("dropout") {
            assert!(
                dense_coupled_rho(&scenario(&text(lo))) < 1.0,
                "{name}: ρ at s = {lo}"
            );
            assert!(
                dense_coupled_rho(&scenario(&text(hi))) >= 1.0 - 1e-9,
                "{name}: ρ at s = {hi}"
            );
            let at = dense_coupled_rho(&scenario(&text(s_hat)));
            assert!((at - 1.0).abs() <= 1e-8, "{name}: dense ρ at ŝ* = {s_hat}: {at}");
        }
    }
}

#[test]
fn random_networks_on_one_graph_match_the_dense_reference_on_both_paths() {
    // Random small networks whose modes share their graph (so the
    // shared-graph path runs): agents of one or two states, undirected or
    // leader-follower, independent or reciprocal links, Gaussian or
    // dropout modes, two or three modes with a random chain; ρ̂ of both
    // paths against the dense reference, the verdict's certificate checked.
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut shared = 0;
    for case in 0..60 {
        let leader = next() < 0.3;
        // (A leader-follower graph's family is over the followers.)
        let agents = 3 + usize::from(leader) + (next() * 5.0) as usize;
        let family = ["cycle", "path", "complete"][(next() * 3.0) as usize];
        let (agent, protocol) = if next() < 0.3 {
            ("A = [[1.0]]\nB = [[1.0]]", "alpha = 0.3\ngain = [[-0.6]]")
        } else {
            (
                "A = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]",
                "alpha = 0.3\ngain = [[-0.4, -1.1]]",
            )
        };
        let topology = if leader {
            "topology = \"leader-follower\"\npinned = [2]".to_string()
        } else {
            "topology = \"undirected\"".to_string()
        };
        let dropout = next() < 0.4;
        let coupling = if !leader && !dropout && next() < 0.4 {
            "\ncoupling = \"reciprocal\""
        } else {
            ""
        };
        let channel = |x: f64| {
            if dropout {
                format!("model = \"dropout\"\ndelivery = {:.3}", 0.5 + 0.5 * x)
            } else {
                format!("variance = {:.3}{coupling}", 0.05 + 0.6 * x)
            }
        };
        let modes = 2 + usize::from(next() < 0.4);
        let mut markov = String::from("[markov]\ntransition = [");
        for i in 0..modes {
            let w: Vec<f64> = (0..modes).map(|_| 0.05 + next()).collect();
            let sum: f64 = w.iter().sum();
            let row: Vec<String> = w.iter().map(|v| format!("{}", v / sum)).collect();
            markov += &format!("{}[{}]", if i > 0 { ", " } else { "" }, row.join(", "));
        }
        markov += "]\n";
        for m in 0..modes {
            markov += &format!("[[markov.mode]]\nname = \"m{m}\"\n");
            if m > 0 {
                markov += &format!("[markov.mode.channel]\n{}\n", channel(next()));
            }
        }
        let text = format!(
            "[agent]\n{agent}\n[graph]\n{topology}\nagents = {agents}\nfamily = \"{family}\"\n\
             [channel]\n{}\n[protocol]\n{protocol}\n{markov}",
            channel(next())
        );
        let s = scenario(&text);
        let want = dense_coupled_rho(&s);
        if (want - 1.0).abs() < 1e-4 {
            continue;
        }
        let name = format!("case {case}:\n{text}");
        let r = check_against_reference(&s, &name);
        shared += usize::from(r.method == "noise coordinates");
        let (_, design) = analyze_with(&s, Default::default()).unwrap();
        let g = switching::analyze_coupled(&s, design.alpha, &design.k);
        assert!(
            (g.rho - want).abs() <= 1e-8 * want,
            "{name}: general ρ̂ {} vs {want}",
            g.rho
        );
    }
    assert!(shared >= 40, "the shared-graph path ran on {shared} cases only");
}

#[test]
fn three_modes_one_of_them_a_complete_graph_match_the_dense_reference() {
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.5, 0.25, 0.25], [0.1, 0.8, 0.1], [0.3, 0.3, 0.4]]\ninitial = [1.0, 0.0, 0.0]\n\
         [[markov.mode]]\nname = \"a\"\n\
         [[markov.mode]]\nname = \"b\"\n[markov.mode.graph]\nfamily = \"complete\"\n[markov.mode.channel]\nvariance = 0.05\n\
         [[markov.mode]]\nname = \"c\"\n[markov.mode.channel]\nvariance = 0.9\n"
    ));
    check_against_reference(&s, "three modes");
}

#[test]
fn identical_modes_give_the_single_network_radius() {
    let single = scenario(HEAD);
    let (a, _) = analyze_with(&single, Default::default()).unwrap();
    let want = a.exact.unwrap().spectral_radius.unwrap();
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.2, 0.8], [0.6, 0.4]]\n[[markov.mode]]\nname = \"x\"\n[[markov.mode]]\nname = \"y\"\n"
    ));
    let r = switching_report(&s);
    assert!((r.rho - want).abs() <= 1e-9 * want, "{} vs {want}", r.rho);
    assert!(r.rho_lower <= want && want <= r.rho_upper.unwrap());
}

#[test]
fn independent_switching_gives_the_radius_of_the_averaged_model() {
    // Rows all equal: θ(k) i.i.d. with P(θ = 2) = 0.3, so Σ_t X_t follows
    // the averaged operator 0.7·T₁ + 0.3·T₂.
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.7, 0.3], [0.7, 0.3]]\n\
         [[markov.mode]]\nname = \"calm\"\n\
         [[markov.mode]]\nname = \"noisy\"\n[markov.mode.channel]\nvariance = 1.2\n"
    ));
    let averaged = dense_mode(&s, 0) * faer::Scale(0.7) + dense_mode(&s, 1) * faer::Scale(0.3);
    let want = spectral_radius(&averaged);
    let r = switching_report(&s);
    assert!((r.rho - want).abs() <= 1e-8 * want, "{} vs {want}", r.rho);
}

#[test]
fn a_rarely_visited_bad_mode_keeps_consensus_and_a_trap_does_not() {
    // Mode 2 (a path with ten times the variance) alone does not reach
    // consensus; entered with probability 0.05 and left with 0.9 it does.
    let bad = "[[markov.mode]]\nname = \"bad\"\n[markov.mode.graph]\nfamily = \"path\"\n[markov.mode.channel]\nvariance = 2.0\n";
    let alone = scenario(&format!("{HEAD}[markov]\ntransition = [[1.0]]\n{bad}"));
    let r = switching_report(&alone);
    assert_eq!(
        r.mean_square_stable,
        Some(false),
        "the bad mode alone: ρ = {}",
        r.rho
    );
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.95, 0.05], [0.9, 0.1]]\n[[markov.mode]]\nname = \"good\"\n{bad}"
    ));
    let r = check_against_reference(&s, "rare bad mode");
    assert_eq!(r.mean_square_stable, Some(true), "ρ = {}", r.rho);
    // Once in, never out: no consensus.
    let trap = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.95, 0.05], [0.0, 1.0]]\n[[markov.mode]]\nname = \"good\"\n{bad}"
    ));
    let r = check_against_reference(&trap, "trap");
    assert_eq!(r.mean_square_stable, Some(false), "ρ = {}", r.rho);
    // The report warns that the chain is reducible.
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("1 of 2 modes are transient")),
        "{:?}",
        r.warnings
    );
}

#[test]
fn a_mode_that_is_left_for_good_does_not_leave_the_verdict_undecided() {
    // Mode 2 (alone: no consensus) is never entered and is left with
    // probability 0.5: ρ is mode 1's, and the Perron tuple vanishes on
    // mode 2 (to rounding, of either sign). The ρ < 1 check replaces that
    // part by mode 2's own Lyapunov sum; before, the verdict rested on the
    // sign of rounding errors (an undecided point of the stability map).
    let bad = "[[markov.mode]]\nname = \"bad\"\n[markov.mode.graph]\nfamily = \"path\"\n[markov.mode.channel]\nvariance = 2.0\n";
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[1.0, 0.0], [0.5, 0.5]]\n[[markov.mode]]\nname = \"good\"\n{bad}"
    ));
    let r = check_against_reference(&s, "left for good");
    assert_eq!(r.mean_square_stable, Some(true), "ρ = {}", r.rho);
    let upper = r.rho_upper.expect("a verified upper bound");
    assert!(upper - r.rho <= 1e-6 * r.rho, "[{}, {upper}]", r.rho_lower);
}

#[test]
fn a_rarely_visited_disconnected_mode_keeps_consensus() {
    // In mode 2 the graph falls apart into {1, 2} and {3, 4}; entered with
    // probability 0.05 and left with 0.9, the network still agrees.
    let split = "[[markov.mode]]\nname = \"split\"\n[markov.mode.graph]\nedges = [[1, 2], [3, 4]]\n";
    let s = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.95, 0.05], [0.9, 0.1]]\n[[markov.mode]]\nname = \"whole\"\n{split}"
    ));
    let r = check_against_reference(&s, "split");
    assert_eq!(r.mean_square_stable, Some(true), "ρ = {}", r.rho);
    assert!(r.warnings.is_empty(), "an irreducible chain: {:?}", r.warnings);
    // Split for good: the two halves never agree. The difference of their
    // means follows A itself (a Jordan block at 1), so ρ = 1 exactly, a
    // defective root: "no" or "undecided" are the honest answers, never "yes".
    let stuck = scenario(&format!(
        "{HEAD}[markov]\ntransition = [[0.95, 0.05], [0.0, 1.0]]\n[[markov.mode]]\nname = \"whole\"\n{split}"
    ));
    let r = switching_report(&stuck);
    assert_ne!(r.mean_square_stable, Some(true), "ρ = {}", r.rho);
    assert!(
        r.rho >= 1.0 - 1e-6 && r.rho_upper.is_none_or(|u| u >= 1.0),
        "ρ = {}",
        r.rho
    );
    // The base [graph] must still be connected (the design's network).
    let e = error(
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 4\nedges = [[1, 2], [3, 4]]\n\
         [markov]\ntransition = [[1.0]]\n[[markov.mode]]\nname = \"a\"\n",
    );
    assert!(e.contains("graph") && e.contains("not connected"), "{e}");
}

#[test]
fn the_critical_scale_brackets_the_dense_boundary() {
    let text = |scale: f64| {
        format!(
            "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 4\nfamily = \"cycle\"\n\
             [channel]\nvariance = {}\n[protocol]\nalpha = 0.3\ngain = [[-0.4, -1.1]]\n\
             [markov]\ntransition = [[0.7, 0.3], [0.4, 0.6]]\n[[markov.mode]]\nname = \"a\"\n\
             [[markov.mode]]\nname = \"b\"\n[markov.mode.channel]\nvariance = {}\n",
            0.2 * scale,
            0.5 * scale
        )
    };
    let r = switching_report(&scenario(&text(1.0)));
    let [lo, hi] = r.s_star_bracket.expect("a verified s* bracket");
    assert!(dense_coupled_rho(&scenario(&text(lo))) < 1.0);
    assert!(dense_coupled_rho(&scenario(&text(hi))) >= 1.0 - 1e-9);
    assert!(hi - lo <= 1e-6 * hi, "[{lo}, {hi}]");
}

/// Where even the noise-free switching network has `ρ ≥ 1` (a gain too
/// strong for the double integrators on two paths), `ŝ* = 0`: by the dense
/// reference at a variance scale of zero (the channel's variance 0) the
/// radius is above 1 too; a bracket, where one is given, is `[0, 0]`.
#[test]
fn a_network_unstable_without_noise_has_a_critical_scale_of_zero() {
    let text = |variance: f64| {
        format!(
            "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 4\nedges = [[1, 2], [2, 3], [3, 4]]\n\
             [channel]\nvariance = {variance}\n[protocol]\nalpha = 0.7\ndelta = 0.9\nQ = 3.0\n\
             [markov]\ntransition = [[0.5, 0.5], [0.5, 0.5]]\n[[markov.mode]]\nname = \"a\"\n\
             [[markov.mode]]\nname = \"b\"\n[markov.mode.graph]\nedges = [[2, 4], [4, 1], [1, 3]]\n"
        )
    };
    let r = check_against_reference(&scenario(&text(0.01)), "unstable without noise");
    assert_eq!(r.mean_square_stable, Some(false));
    assert!(dense_coupled_rho(&scenario(&text(0.0))) > 1.0);
    assert_eq!(r.s_star, Some(0.0));
    if let Some(b) = r.s_star_bracket {
        assert_eq!(b, [0.0, 0.0]);
    }
}

fn error(text: &str) -> String {
    Scenario::from_toml(text, Path::new("."))
        .expect_err("invalid")
        .to_string()
}

#[test]
fn bad_markov_sections_name_the_field() {
    let modes = "[[markov.mode]]\nname = \"a\"\n[[markov.mode]]\nname = \"b\"\n";
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[0.7, 0.2], [0.4, 0.6]]\n{modes}"
    ));
    assert!(e.contains("markov.transition[1]") && e.contains("sum"), "{e}");
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[1.2, -0.2], [0.4, 0.6]]\n{modes}"
    ));
    assert!(e.contains("markov.transition[1][1]"), "{e}");
    let e = error(&format!("{HEAD}[markov]\ntransition = [[1.0]]\n{modes}"));
    assert!(e.contains("markov.transition") && e.contains("2 × 2"), "{e}");
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[0.5, 0.5], [0.5, 0.5]]\n[[markov.mode]]\nname = \"a\"\n\
         [[markov.mode]]\nname = \"b\"\n[markov.mode.graph]\nfamly = \"path\"\n"
    ));
    assert!(e.contains("markov.mode[2]") && e.contains("famly"), "{e}");
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[0.5, 0.5], [0.5, 0.5]]\n[[markov.mode]]\nname = \"a\"\n\
         [[markov.mode]]\nname = \"b\"\n[markov.mode.graph]\nagents = 5\n"
    ));
    assert!(e.contains("markov.mode[2]") && e.contains("agents"), "{e}");
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[0.5, 0.5], [0.5, 0.5]]\ninitial = [0.5, 0.6]\n{modes}"
    ));
    assert!(e.contains("markov.initial"), "{e}");
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[0.5, 0.5], [0.5, 0.5]]\n[[markov.mode]]\nname = \"a\"\n\
         [[markov.mode]]\nname = \"b\"\n[markov.mode.channel]\nmodel = \"gilbert-elliott\"\np_good_to_bad = 0.1\np_bad_to_good = 0.5\nloss_good = 0.0\nloss_bad = 0.5\n"
    ));
    assert!(
        e.contains("markov.mode[2]") && e.contains("gilbert-elliott"),
        "{e}"
    );
    let e = error(&format!(
        "{HEAD}[markov]\ntransition = [[0.5, 0.5], [0.5, 0.5]]\n[[markov.mode]]\nname = \"a\"\n[[markov.mode]]\nname = \"a\"\n"
    ));
    assert!(e.contains("markov.mode[2].name"), "{e}");
}

/// The Monte Carlo of `s` (4000 runs of 30 steps) against the exact `D(k)`
/// of the coupled recursion: inside the batch-means interval at 27 or more
/// of the 31 steps and within 5 standard errors at every step; the same
/// bits for one and two threads. Returns the mode occupancy.
fn monte_carlo_follows_the_exact_mean_square(
    s: &Scenario,
    sampling: robust_consensus::simulation::NoiseSampling,
    kernel: &str,
) -> Vec<Vec<f64>> {
    use robust_consensus::simulation::{RunOptions, Simulator};
    let (_, design) = analyze_with(s, Default::default()).unwrap();
    let opts = RunOptions::from_scenario(s);
    let exact = switching::mean_square_trajectory(s, design.alpha, &design.k, &opts.x0, opts.steps).unwrap();
    let sim = Simulator::new(s, &design, sampling);
    assert!(sim.kernel_name().contains(kernel), "{}", sim.kernel_name());
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| sim.run(&opts, &|_| {})).unwrap()
    };
    let r = run(2);
    let inside = (0..=opts.steps)
        .filter(|&k| r.interval[k][0] <= exact[k] && exact[k] <= r.interval[k][1])
        .count();
    assert!(
        inside >= 27,
        "{kernel}: the exact D(k) is inside the 95 % interval at {inside} of 31 steps"
    );
    for (k, want) in exact.iter().enumerate() {
        assert!(
            (r.mean_square[k] - want).abs() <= 5.0 * r.std_error[k].max(1e-12),
            "{kernel}, step {k}: {} vs exact {want}",
            r.mean_square[k]
        );
    }
    // θ(0) = "path" in every run; later the occupancy approaches π = (4/7, 3/7).
    assert_eq!(r.mode_occupancy[0], vec![0.0, 1.0]);
    assert!(
        (r.mode_occupancy[30][0] - 4.0 / 7.0).abs() < 0.03,
        "{:?}",
        r.mode_occupancy[30]
    );
    // The same bits for any thread count.
    let one = run(1);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&one.mean_square), bits(&r.mean_square));
    assert_eq!(one.mode_occupancy, r.mode_occupancy);
    r.mode_occupancy
}

/// A cycle that switches to a path, the runs from given states in the
/// path; `channel` the base `[channel]` keys, `path` the path's.
fn cycle_and_path(channel: &str, path: &str) -> Scenario {
    scenario(&cycle_and_path_text(HEAD, channel, path))
}

/// The text of [`cycle_and_path`] on the agents and protocol of `head`.
fn cycle_and_path_text(head: &str, channel: &str, path: &str) -> String {
    format!(
        "{}[simulation]\nruns = 4000\nsteps = 30\nseed = 11\nx0 = [[1.0, 0.0], [-1.0, 0.5], [0.5, -0.5], [2.0, 1.0]]\n\
         [markov]\ntransition = [[0.7, 0.3], [0.4, 0.6]]\ninitial = [0.0, 1.0]\n\
         [[markov.mode]]\nname = \"cycle\"\n\
         [[markov.mode]]\nname = \"path\"\n[markov.mode.graph]\nfamily = \"path\"\n[markov.mode.channel]\n{path}\n",
        head.replace("variance = 0.2\n", channel)
    )
}

#[test]
fn the_switching_monte_carlo_follows_the_exact_mean_square() {
    use robust_consensus::simulation::NoiseSampling;
    let s = cycle_and_path("variance = 0.2\n", "variance = 0.5");
    // The lane kernels (the modes' union of links, masked per lane) and
    // the scalar kernel (per-link draws, each step's mode's own tables).
    let lanes = monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "each lane's mode");
    let scalar = monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::PerLink, "scalar kernel");
    // A run's modes come from its own chain, whatever the kernel.
    assert_eq!(lanes, scalar);
    // Dropout, a delivery probability per mode (the lanes).
    let s = cycle_and_path("model = \"dropout\"\ndelivery = 0.9\n", "delivery = 0.6");
    monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "dropout on each lane's mode"); // Links with variances of their own in both modes (the lanes read
    // each union link's variance in each lane's mode).
    let s = cycle_and_path(PER_LINK_CYCLE, PER_LINK_PATH);
    let lanes = monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "each lane's mode");
    let scalar = monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::PerLink, "scalar kernel");
    assert_eq!(lanes, scalar);
}

#[test]
fn mixed_channel_kinds_and_per_mode_input_channels_run_in_the_lanes_and_follow_the_exact_mean_square() {
    use robust_consensus::simulation::NoiseSampling;
    // A Gaussian cycle that switches to a path under dropout (a bad regime
    // of another kind): each lane adds by its own mode's kind, with one
    // normal per agent and one 32-bit draw per union link every step.
    let mixed = "model = \"dropout\"\ndelivery = 0.6";
    let s = cycle_and_path("variance = 0.2\n", mixed);
    monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "by each lane's mode");
    // Input noise in one mode only (each lane's mode's σ̃; 0 in the other).
    let s = cycle_and_path("variance = 0.2\n", "variance = 0.5\ninput_variance = 0.1");
    monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "each lane's mode");
    // Both, for two-input agents (40 000 runs: the path's dropout makes
    // ‖e‖² heavy-tailed, as in the two-input dropout test).
    let text = two_input_cycle_and_path_text("variance = 0.2\n", &format!("{mixed}\ninput_variance = 0.05"));
    let s = scenario(&text.replace("runs = 4000\n", "runs = 40000\n"));
    monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "by each lane's mode");
}

/// Per-link variances of the cycle (base `[channel]`) and of the path mode.
const PER_LINK_CYCLE: &str = "variance = 0.2\n[[channel.link]]\nfrom = 4\nto = 1\nvariance = 0.8\n\
    [[channel.link]]\nfrom = 2\nto = 3\nvariance = 0.0\n";
const PER_LINK_PATH: &str = "variance = 0.5\n[[markov.mode.channel.link]]\nfrom = 2\nto = 1\nvariance = 1.2\n\
    [[markov.mode.channel.link]]\nfrom = 3\nto = 4\nvariance = 0.05\n";

/// [`cycle_and_path`] with two inputs (`B = I`, a 2 × 2 gain).
fn two_input_cycle_and_path(channel: &str, path: &str) -> Scenario {
    let s = scenario(&two_input_cycle_and_path_text(channel, path));
    assert_eq!(s.agent.inputs(), 2);
    s
}

/// The text of [`two_input_cycle_and_path`].
fn two_input_cycle_and_path_text(channel: &str, path: &str) -> String {
    let head = HEAD
        .replace("B = [[0.0], [1.0]]", "B = [[1.0, 0.0], [0.0, 1.0]]")
        .replace("[[-0.4, -1.1]]", "[[-0.6, -0.4], [-0.1, -0.9]]");
    cycle_and_path_text(&head, channel, path)
}

#[test]
fn the_switching_monte_carlo_of_two_input_agents_runs_in_the_lanes_and_follows_the_exact_mean_square() {
    use robust_consensus::simulation::NoiseSampling;
    // The m-vector aggregated draw on each lane's mode's links (covariance
    // σ_l² Σ cⱼcⱼᵀ over them), against the coupled recursion's D(k).
    let s = two_input_cycle_and_path("variance = 0.2\n", "variance = 0.5");
    let lanes = monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "each lane's mode");
    let scalar = monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::PerLink, "scalar kernel");
    assert_eq!(lanes, scalar);
    // Links with variances of their own in both modes.
    let s = two_input_cycle_and_path(PER_LINK_CYCLE, PER_LINK_PATH);
    monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "each lane's mode");
    // Dropout of two-input agents, one delivery per link for the whole
    // input vector: in the lanes (one masked draw per union link) and in
    // the scalar kernel (whose aggregated loop read one input per agent
    // before: inside the interval at 1 of 31 steps).
    // 40 000 runs: ‖e‖² is heavy-tailed here (a path without its links
    // drifts), so that 4000 runs put the sample mean below the exact D(k) at
    // some seeds (inside at 23 of 31 steps at seed 11, in the lanes and, by
    // the same law, in a per-link Gilbert–Elliott reference of the
    // unswitched cycle: ratios 0.96–1.07 at 40 000 runs over seeds 11–14).
    let text = two_input_cycle_and_path_text("model = \"dropout\"\ndelivery = 0.9\n", "delivery = 0.6");
    let s = scenario(&text.replace("runs = 4000\n", "runs = 40000\n"));
    monte_carlo_follows_the_exact_mean_square(&s, NoiseSampling::Aggregated, "dropout on each lane's mode");
}

/// The sweep `[markov]` + `[sweep] axis = values` on [`HEAD`] and its ρ
/// column at every point.
fn swept_rho(markov: &str, axis: &str, values: &[f64]) -> Vec<f64> {
    let sweep = robust_consensus::sweep::Sweep::from_toml(
        &format!("{HEAD}{markov}[sweep]\n\"{axis}\" = {values:?}\n"),
        Path::new("."),
    )
    .expect("a sweep");
    let header: Vec<String> = sweep.header().split(',').map(str::to_string).collect();
    let col = header
        .iter()
        .position(|h| h == "spectral_radius")
        .expect("a ρ column");
    (0..values.len())
        .map(|p| {
            let row = sweep.evaluate(p);
            row.split(',').nth(col).unwrap().parse().expect("ρ at the point")
        })
        .collect()
}

#[test]
fn a_transition_probability_is_a_sweep_axis_with_its_row_kept_stochastic() {
    let markov = "[markov]\ntransition = [[0.9, 0.1], [0.4, 0.6]]\n\
        [[markov.mode]]\nname = \"calm\"\n[[markov.mode]]\nname = \"noisy\"\n[markov.mode.channel]\nvariance = 1.2\n";
    let rhos = swept_rho(markov, "markov.transition[1][2]", &[0.05, 0.3, 0.6]);
    let mut last = 0.0;
    for (p, (enter, rho)) in [0.05, 0.3, 0.6].into_iter().zip(rhos).enumerate() {
        // The same point written by hand: p_11 = 1 − p_12.
        let direct = scenario(&format!(
            "{HEAD}[markov]\ntransition = [[{}, {enter}], [0.4, 0.6]]\n\
             [[markov.mode]]\nname = \"calm\"\n[[markov.mode]]\nname = \"noisy\"\n[markov.mode.channel]\nvariance = 1.2\n",
            1.0 - enter
        ));
        let want = dense_coupled_rho(&direct);
        assert!((rho - want).abs() <= 1e-8 * want, "point {p}: {rho} vs {want}");
        assert!(rho > last, "ρ grows with the entry probability of the noisy mode");
        last = rho;
    }
}

#[test]
fn a_modes_own_variance_is_a_sweep_axis() {
    use robust_consensus::sweep::Sweep;
    // The noisy mode's own variance (overridden) and the calm mode's
    // (which does not override it before the axis sets it).
    let markov = "[markov]\ntransition = [[0.9, 0.1], [0.4, 0.6]]\n\
        [[markov.mode]]\nname = \"calm\"\n[[markov.mode]]\nname = \"noisy\"\n[markov.mode.channel]\nvariance = 1.2\n";
    for (mode, values) in [(2, [0.5, 1.5, 3.0]), (1, [0.1, 0.3, 0.6])] {
        let rhos = swept_rho(markov, &format!("markov.mode[{mode}].channel.variance"), &values);
        let mut last = 0.0;
        for (p, (v, rho)) in values.into_iter().zip(rhos).enumerate() {
            // The same point written by hand.
            let (v1, v2) = if mode == 2 { (0.2, v) } else { (v, 1.2) };
            let direct = scenario(&format!(
                "{HEAD}[markov]\ntransition = [[0.9, 0.1], [0.4, 0.6]]\n\
                 [[markov.mode]]\nname = \"calm\"\n[markov.mode.channel]\nvariance = {v1}\n\
                 [[markov.mode]]\nname = \"noisy\"\n[markov.mode.channel]\nvariance = {v2}\n"
            ));
            let want = dense_coupled_rho(&direct);
            assert!(
                (rho - want).abs() <= 1e-8 * want,
                "mode {mode} point {p}: {rho} vs {want}"
            );
            assert!(rho > last, "ρ grows with the mode's variance");
            last = rho;
        }
    }
    // A mode that does not exist, a key no [channel] has: named.
    for (axis, needle) in [
        ("markov.mode[3].channel.variance", "out of range"),
        ("markov.mode[1].channel.colour", "not a numeric field"),
    ] {
        let e = Sweep::from_toml(
            &format!("{HEAD}{markov}[sweep]\n\"{axis}\" = [0.5]\n"),
            Path::new("."),
        )
        .map(|sw| sw.evaluate(0))
        .unwrap_or_else(|e| e.to_string());
        assert!(e.contains(axis) && e.contains(needle), "{axis}: {e}");
    }
}

#[test]
fn the_critical_entry_probability_of_a_bad_mode_brackets_the_dense_boundary() {
    // The bad mode on the same graph (the shared-mean path) and on a path
    // graph (the general path).
    for (graph, variance) in [("", 2.5), ("[markov.mode.graph]\nfamily = \"path\"\n", 3.0)] {
        critical_entry_probability(graph, variance);
    }
}

fn critical_entry_probability(bad_graph: &str, variance: f64) {
    let text = |p12: f64| {
        format!(
            "{HEAD}[markov]\ntransition = [[{}, {p12}], [0.4, 0.6]]\n\
             [[markov.mode]]\nname = \"calm\"\n[[markov.mode]]\nname = \"bad\"\n{bad_graph}[markov.mode.channel]\nvariance = {variance}\n",
            1.0 - p12
        )
    };
    let s = scenario(&text(0.1));
    let (_, design) = analyze_with(&s, Default::default()).unwrap();
    let c = switching::critical_transition(&s, design.alpha, &design.k, 1, 2).expect("a search");
    assert_eq!(c.range, [0.0, 1.0]);
    assert_eq!(c.stable_at_ends, [Some(true), Some(false)]);
    let [a, b] = c.bracket.expect("a verified bracket");
    assert!(a < b && b - a < 1e-6, "[{a}, {b}]");
    assert!(dense_coupled_rho(&scenario(&text(a))) < 1.0);
    assert!(dense_coupled_rho(&scenario(&text(b))) >= 1.0);
    assert!(switching::critical_transition(&s, design.alpha, &design.k, 1, 1).is_err());
}

/// `examples/markov/jammed-ring-100.toml`, its design's `α` and `K`, and
/// its coupled operator.
fn jammed_ring_100() -> (
    Scenario,
    f64,
    robust_consensus::linalg::Matrix,
    switching::Coupled,
) {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/markov/jammed-ring-100.toml"),
    )
    .unwrap();
    let s = scenario(&text);
    let opts = robust_consensus::analysis::AnalyzeOptions {
        exact: false,
        ..Default::default()
    };
    let design = analyze_with(&s, opts).expect("a design").1;
    let op = switching::Coupled::of(&s, s.markov.as_ref().unwrap(), design.alpha, &design.k, 1.0).unwrap();
    (s, design.alpha, design.k, op)
}

/// The rounding bound of the checks grows with the graph's degree, not its
/// size ([`Dense::rounding_depth`] in `exact/certificate.rs`): on the
/// jammed ring of 100 agents (`(N − 1)·n = 198`) the Perron tuple proves
/// `ρ` within `2·10⁻⁵` of the estimate on both sides. With the first
/// bound, `γ` of `2d + links + …` (over six times larger here), both
/// checks failed at that width and the bracket was `10⁻³` wide.
#[test]
fn the_checks_of_a_large_ring_prove_a_narrow_bracket() {
    let (s, _, _, op) = jammed_ring_100();
    let sw = s.markov.as_ref().unwrap();
    let (rho, x, _) = op.perron(None, &sw.stationary(), false);
    assert!(rho > 0.99 && rho < 1.0, "ρ̂ = {rho}");
    assert!(op.below(&x, rho * (1.0 + 2e-5)), "ρ < ρ̂(1 + 2e-5) not shown");
    assert!(op.at_least(&x, rho * (1.0 - 2e-5)), "ρ ≥ ρ̂(1 − 2e-5) not shown");
}

/// The amplified tuple (`Coupled::amplified`, the checks' fallback): the
/// 100-agent ring's Perron estimate spoilt by an indefinite diagonal
/// `δ·diag(±1)` (`δ = 10⁻⁴·max|X|`, far above `(1 − ρ̂)·λ_min(X)`) no
/// longer shows `𝒯(X) ≺ X` by itself, but `Z = Σ_{k<K} 𝒯ᵏ(X + εI)` does,
/// and the certificate file made of `Z` verifies.
#[test]
fn an_amplified_tuple_shows_what_a_spoilt_estimate_cannot() {
    let (s, alpha, k, op) = jammed_ring_100();
    let sw = s.markov.as_ref().unwrap();
    let (rho, x, _) = op.perron(None, &sw.stationary(), true);
    let big = x
        .iter()
        .map(|m| (0..m.nrows()).map(|i| m[(i, i)].abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    let spoilt: Vec<_> = x
        .iter()
        .map(|m| {
            let mut m = m.clone();
            for i in 0..m.nrows() {
                m[(i, i)] += if i % 2 == 0 { 1e-4 } else { -1e-4 } * big;
            }
            m
        })
        .collect();
    assert!(
        op.below_tuple(&spoilt, 1.0).is_none(),
        "the spoilt estimate still shows it"
    );
    let z = op
        .below_or_amplified_tuple(&spoilt, rho, 1.0)
        .expect("the amplified tuple shows ρ < 1");
    let modes: Vec<String> = sw.modes.iter().map(|m| m.name.clone()).collect();
    let operators = sw
        .modes
        .iter()
        .map(|m| switching::mode_operator(&s, &m.graph, &m.channels, alpha, &k, 1.0))
        .collect();
    let file = switching::certificate::file_of("lyapunov", &modes, operators, &sw.transition, &z);
    let v = switching::certificate::verify(&file).expect("a well-formed certificate");
    assert!(v.holds, "{}", v.statement);
}
