//! The fuzz target that stays: hostile and mutated input to the scenario,
//! sweep and Riccati readers and to the analysis behind them.
//!
//! For every input the outcome must be a clean error or a result whose
//! numbers are finite (no `inf`/`NaN` reaches a report or a verdict); a
//! panic fails the test (proptest catches it). Two generators: structurally
//! valid TOML with hostile values (huge, tiny, negative, zero, non-finite,
//! integer extremes) in every numeric key, and byte-level mutations of the
//! example files. The CLI's exit codes and the results.csv reader are
//! covered by `crates/rcons/tests/cli.rs` and `sweep.rs`.
//!
//! Longer local runs: `PROPTEST_CASES=20000 cargo test --release -p
//! robust-consensus --test hostile`.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::exact::{BestAlphaPolicy, ExactOptions};
use robust_consensus::scenario::{Scenario, riccati_problem};
use robust_consensus::sweep::Sweep;

/// A TOML number literal: benign more often than not, hostile otherwise.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => (0.05f64..2.0).prop_map(|x| format!("{x}")),
        2 => hostile_number(),
    ]
}

fn hostile_number() -> impl Strategy<Value = String> {
    prop_oneof![
        (0.0f64..4.0).prop_map(|x| format!("{x}")),
        (-4.0f64..0.0).prop_map(|x| format!("{x}")),
        Just("0.0".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("1e-308".to_string()),
        Just("5e-324".to_string()),
        Just("1e12".to_string()),
        Just("1e13".to_string()),
        Just("1e154".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("9223372036854775807".to_string()),
        Just("-9223372036854775808".to_string()),
        (1u32..5).prop_map(|k| format!("{}", 10f64.powi(k as i32 * 25))),
    ]
}

/// A TOML integer literal, hostile more often than not.
fn integer() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => (2i64..12).prop_map(|x| x.to_string()),
        1 => hostile_integer(),
    ]
}

fn hostile_integer() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("1".to_string()),
        Just("-1".to_string()),
        Just("1000000000".to_string()),
        Just("3000000".to_string()),
        Just("9223372036854775807".to_string()),
        Just("-9223372036854775808".to_string()),
        Just("1000000000000".to_string()),
        Just("2.5".to_string()),
        Just("\"six\"".to_string()),
    ]
}

fn matrix2(values: Vec<String>) -> String {
    format!("[[{}, {}], [{}, {}]]", values[0], values[1], values[2], values[3])
}

prop_compose! {
    fn hostile_scenario()(
        a in proptest::collection::vec(number(), 4),
        b in proptest::collection::vec(number(), 2),
        q in number(),
        agents in integer(),
        family in prop_oneof![
            Just("\"cycle\""), Just("\"path\""), Just("\"complete\""), Just("\"star\""),
            Just("\"ring-lattice\"\nneighbors = 2"), Just("\"erdos-renyi\"\np = 0.5"),
            Just("\"random-regular\"\ndegree = 3"), Just("\"random-geometric\"\nradius = 0.5"),
        ],
        topology in prop_oneof![Just("undirected"), Just("directed"), Just("leader-follower")],
        model in prop_oneof![
            number().prop_map(|v| format!("variance = {v}")),
            number().prop_map(|v| format!("model = \"dropout\"\ndelivery = {v}")),
            number().prop_map(|v| format!("model = \"uniform\"\nhalf_width = {v}")),
            (number(), number()).prop_map(|(k, o)| format!("model = \"rice\"\nk_factor = {k}\nomega = {o}")),
        ],
        input in proptest::option::of(number()),
        alpha in prop_oneof![number(), Just("\"remark2\"".to_string()), Just("\"optimal\"".to_string()), Just("\"variance-free\"".to_string())],
        delta in prop_oneof![number(), Just("\"auto\"".to_string())],
        runs in integer(),
        steps in integer(),
        x0_scale in number(),
    ) -> String {
        let input = input.map(|v| format!("input_variance = {v}\n")).unwrap_or_default();
        let pinned = if topology == "leader-follower" { "pinned = [2]\n" } else { "" };
        format!(
            "[agent]\nA = {}\nB = [[{}], [{}]]\n[graph]\ntopology = \"{topology}\"\nagents = {agents}\nfamily = {family}\n{pinned}\
             [channel]\n{model}\n{input}[protocol]\nalpha = {alpha}\ndelta = {delta}\nQ = {q}\n\
             [simulation]\nruns = {runs}\nsteps = {steps}\nx0_scale = {x0_scale}\n",
            matrix2(a), b[0], b[1]
        )
    }
}

/// One case at a time across the four tests: the analysis parallelises
/// inside (rayon, faer), and two test threads each driving it
/// oversubscribe the two cores until a run takes minutes.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The analysis of a scenario that parsed: no panic, and nothing
/// non-finite in what a user reads.
fn check_analysis(s: &Scenario, text: &str) -> Result<(), TestCaseError> {
    // Large valid networks are the benchmarks' business: here the readers
    // and the arithmetic, on networks that analyse in milliseconds.
    if s.graph.agents() > 200 || s.graph.links().len() > 2000 {
        return Ok(());
    }
    let small = s.graph.agents() <= 24;
    let opts = AnalyzeOptions {
        exact: small,
        exact_options: ExactOptions {
            best_alpha: BestAlphaPolicy::Never,
            critical_delivery: false,
            certificate: false,
        },
    };
    let Ok((analysis, design)) = analyze_with(s, opts) else {
        return Ok(());
    };
    prop_assert!(
        design.alpha.is_finite() && design.alpha > 0.0,
        "α = {} for\n{text}",
        design.alpha
    );
    prop_assert!(design.k.is_all_finite(), "K not finite for\n{text}");
    let verdict = &analysis.verdict;
    for bad in ["inf", "NaN"] {
        prop_assert!(!verdict.contains(bad), "verdict `{verdict}` for\n{text}");
    }
    if let Some(e) = &analysis.exact
        && let Some(stable) = e.mean_square_stable
    {
        let r = e.spectral_radius.unwrap_or(f64::NAN);
        prop_assert!(r.is_finite(), "verdict {stable} from ρ = {r} for\n{text}");
        let [lo, hi] = e.spectral_radius_bracket.unwrap_or([f64::NAN; 2]);
        prop_assert!(lo <= r && r <= hi, "ρ = {r} outside [{lo}, {hi}] for\n{text}");
        prop_assert!(!stable || lo < 1.0, "stable with ρ ≥ {lo} for\n{text}");
        prop_assert!(stable || hi >= 1.0, "unstable with ρ ≤ {hi} for\n{text}");
    }
    if let Some(lhs) = analysis.sufficient.lhs {
        prop_assert!(lhs.is_finite(), "LHS = {lhs} for\n{text}");
    }
    Ok(())
}

/// Random byte edits of a text: (position, byte, kind) with kind 0 replace,
/// 1 insert, 2 delete.
fn mutate(text: &str, edits: &[(usize, u8, u8)]) -> String {
    let mut bytes = text.as_bytes().to_vec();
    for &(pos, byte, kind) in edits {
        if bytes.is_empty() {
            break;
        }
        let p = pos % bytes.len();
        match kind % 3 {
            0 => bytes[p] = byte,
            1 => bytes.insert(p, byte),
            _ => {
                bytes.remove(p);
            }
        }
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

const EXAMPLES: [&str; 6] = [
    include_str!("../../../examples/paper.toml"),
    include_str!("../../../examples/leader-follower.toml"),
    include_str!("../../../examples/input-channels.toml"),
    include_str!("../../../examples/directed.toml"),
    include_str!("../../../examples/unstable-agents.toml"),
    include_str!("../../../examples/sweeps/paper-map.toml"),
];

fn digits_and_signs() -> impl Strategy<Value = u8> {
    prop_oneof![
        proptest::sample::select(b"0123456789-+.eE[],=\"\n ".to_vec()),
        any::<u8>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1200, rng_seed: RngSeed::Fixed(20261216), ..ProptestConfig::default() })]

    #[test]
    fn hostile_values_give_clean_errors_or_finite_results(text in hostile_scenario()) {
        let _one = serial();
        if let Ok(s) = Scenario::from_toml(&text, Path::new(".")) {
            check_analysis(&s, &text)?;
        }
    }

    #[test]
    fn mutated_examples_give_clean_errors_or_finite_results(
        which in 0usize..EXAMPLES.len(),
        edits in proptest::collection::vec((any::<usize>(), digits_and_signs(), any::<u8>()), 1..6),
    ) {
        let _one = serial();
        let text = mutate(EXAMPLES[which], &edits);
        if text.contains("[sweep]") {
            let _ = Sweep::from_toml(&text, Path::new("."));
        } else if let Ok(s) = Scenario::from_toml(&text, Path::new(".")) {
            check_analysis(&s, &text)?;
        }
    }

    #[test]
    fn hostile_riccati_problems_give_clean_errors_or_finite_solutions(
        a in proptest::collection::vec(number(), 4),
        b in proptest::collection::vec(number(), 4),
        q in number(),
        two_inputs in any::<bool>(),
        extra in prop_oneof![Just(String::new()), number().prop_map(|d| format!("delta = {d}\n")), number().prop_map(|r| format!("R = {r}\n"))],
    ) {
        let _one = serial();
        let bm = if two_inputs {
            format!("[[{}, {}], [{}, {}]]", b[0], b[1], b[2], b[3])
        } else {
            format!("[[{}], [{}]]", b[0], b[1])
        };
        let text = format!("A = {}\nB = {bm}\nQ = {q}\n{extra}", matrix2(a));
        if let Ok(mare) = riccati_problem(&text)
            && let Ok(sol) = mare.solve()
        {
            prop_assert!(sol.p.is_all_finite() && sol.k.is_all_finite(), "non-finite solution for\n{text}");
        }
    }

    #[test]
    fn hostile_sweeps_are_refused_or_bounded(
        steps in integer(),
        from in number(),
        to in number(),
        axis in prop_oneof![Just("channel.variance"), Just("protocol.alpha"), Just("graph.agents"), Just("agent.A[1][2]"), Just("simulation.steps")],
        threads in proptest::option::of(integer()),
    ) {
        let _one = serial();
        let extra = threads.map(|t| format!("threads = {t}\n")).unwrap_or_default();
        let text = format!(
            "{}\n[sweep]\n{extra}\"{axis}\" = {{ from = {from}, to = {to}, steps = {steps} }}\n",
            EXAMPLES[0]
        );
        if let Ok(sweep) = Sweep::from_toml(&text, Path::new(".")) {
            prop_assert!(sweep.points() as u64 <= robust_consensus::limits::MAX_SWEEP_POINTS);
            // The first point evaluates without a panic.
            let row = if axis == "graph.agents" { String::new() } else { sweep.evaluate(0) };
            prop_assert!(!row.contains("inf") && !row.contains("NaN"), "{row}");
        }
    }
}
