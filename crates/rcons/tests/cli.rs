//! Runs the real `rcons` binary on scenario files: the report, the JSON,
//! every example, and every bad-input case (exit 2, a short message naming
//! the field, never a panic).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn rcons(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rcons"))
        .args(args)
        .output()
        .expect("rcons runs")
}

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(args: &[&str]) -> serde_json::Value {
    let o = rcons(args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("valid JSON")
}

fn close(v: &serde_json::Value, x: f64, tol: f64) -> bool {
    v.as_f64().is_some_and(|y| (y - x).abs() <= tol)
}

#[test]
fn analyze_paper_example_report() {
    let o = rcons(&["analyze"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for needle in [
        "Theorem 1",
        "λ_min, λ_max of L",
        "1.000000, 4.000000",
        "-0.103840",
        "-1.103840",
        "Verdict",
    ] {
        assert!(out.contains(needle), "missing {needle} in\n{out}");
    }
}

#[test]
fn analyze_paper_example_json() {
    let j = json(&["analyze", "--json"]);
    assert!(close(&j["graph"]["lambda_min"], 1.0, 1e-12));
    assert!(close(&j["graph"]["lambda_max"], 4.0, 1e-12));
    assert!(close(&j["graph"]["eigenratio"], 0.25, 1e-12));
    assert_eq!(j["graph"]["agents"], 6);
    assert_eq!(j["graph"]["topology"], "undirected");
    assert!(close(&j["agents"]["mahler_measure"], 1.0, 1e-7));
    assert_eq!(j["agents"]["stabilizable"], true);
    assert!(close(&j["channels"]["sigma2_max"], 3.0, 1e-15));
    assert!(close(&j["design"]["alpha"], 0.25, 0.0));
    assert!(close(&j["design"]["delta"], 0.9, 0.0));
    // The paper's printed P = 10³·[0.0319 0.1521; 0.1521 1.4643], K = −[0.1038 1.1038].
    assert!(close(&j["design"]["P"][0][0], 31.9, 0.05));
    assert!(close(&j["design"]["P"][0][1], 152.1, 0.05));
    assert!(close(&j["design"]["P"][1][1], 1464.3, 0.05));
    assert!(close(&j["design"]["K"][0][0], -0.1038, 5e-5));
    assert!(close(&j["design"]["K"][0][1], -1.1038, 5e-5));
    assert!(j["design"]["mare_residual"].as_f64().unwrap() < 1e-12);
    let s = &j["sufficient"];
    assert_eq!(s["theorem"], 1);
    assert!(close(&s["lhs"], 0.75, 1e-14));
    assert!(close(&s["rhs"], 1.0, 1e-7));
    assert_eq!(s["holds"], true);
    assert_eq!(s["certified"], true);
    assert!(close(&s["delta_interval"][0], 0.75f64.sqrt(), 1e-12));
    // Closed forms at λ = 1, 4, α = 0.25, M = 1: max σ² = min_λ (1 − (αλ−1)²)/(α²λ) = min(7, 4) = 4;
    // certified with δ̆² = 0.81: min((0.81 − 0.5625)/0.0625, 0.81/0.25) = min(3.96, 3.24) = 3.24.
    assert!(close(&s["max_sigma2_max"], 4.0, 1e-6));
    assert!(close(&s["certified_sigma2_max"], 3.24, 1e-6));
    assert!(
        s["max_sigma2_max_optimal_alpha"].is_null(),
        "unbounded when M(A) = 1"
    );
    assert!(s["max_sigma2_max_remark2"].is_null());
}

#[test]
fn example_paper_prints_the_built_in_file() {
    let o = rcons(&["example", "paper"]);
    assert!(o.status.success());
    let file = std::fs::read_to_string(examples().join("paper.toml")).unwrap();
    assert_eq!(stdout(&o), file);
}

#[test]
fn every_example_analyses() {
    for entry in std::fs::read_dir(examples()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let o = rcons(&["analyze", path.to_str().unwrap(), "--json"]);
            assert!(o.status.success(), "{}: {}", path.display(), stderr(&o));
            let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            assert!(
                j["design"]["mare_residual"].as_f64().unwrap() < 1e-10,
                "{}",
                path.display()
            );
        }
    }
}

#[test]
fn directed_graph_has_no_theorem() {
    let j = json(&[
        "analyze",
        examples().join("directed.toml").to_str().unwrap(),
        "--json",
    ]);
    assert!(j["sufficient"]["theorem"].is_null());
    assert!(j["sufficient"]["reason"].as_str().unwrap().contains("directed"));
    assert!(j["design"]["K"][0].is_array());
}

#[test]
fn leader_follower_uses_theorem2_sigma() {
    let j = json(&[
        "analyze",
        examples().join("leader-follower.toml").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(j["sufficient"]["theorem"], 2);
    // max{pinned 0.4, follower edges 0.2 + 0.2}.
    assert!(close(&j["channels"]["sigma2_max"], 0.4, 1e-15));
    assert_eq!(j["graph"]["pinned"], serde_json::json!([2, 5]));
}

#[test]
fn input_channels_use_corrected_theorem3() {
    let j = json(&[
        "analyze",
        examples().join("input-channels.toml").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(j["sufficient"]["theorem"], 3);
    assert!(
        close(&j["channels"]["sigma2_max"], 0.3, 1e-15),
        "ϱ² is Theorem 3's σ²"
    );
    let a = j["design"]["alpha"].as_f64().unwrap();
    // Optimal α = 2/((1 + ϱ²)(λ_2 + λ_N)) = 2/(1.3·5).
    assert!((a - 2.0 / 6.5).abs() < 1e-12);
    let lhs = (a - 1.0f64)
        .powi(2)
        .max((4.0 * a - 1.0f64).powi(2) + a * a * 0.3 * 16.0);
    assert!(close(&j["sufficient"]["lhs"], lhs, 1e-12));
}

#[test]
fn riccati_command() {
    let path = examples().join("riccati/paper-mare.toml");
    let j = json(&["riccati", path.to_str().unwrap(), "--json"]);
    assert!(close(&j["K"][0][0], -0.1038, 5e-5));
    assert!(j["residual"].as_f64().unwrap() < 1e-12);
    assert!(j["iterations"].as_u64().unwrap() > 0);
    let o = rcons(&["riccati", path.to_str().unwrap()]);
    assert!(stdout(&o).contains("relative residual"));
}

#[test]
fn help_explains_every_command() {
    for cmd in [
        vec!["--help"],
        vec!["analyze", "--help"],
        vec!["riccati", "--help"],
        vec!["design", "--help"],
        vec!["example", "--help"],
    ] {
        let o = rcons(&cmd);
        assert!(o.status.success());
        assert!(stdout(&o).len() > 100);
    }
    assert!(stdout(&rcons(&["analyze", "--help"])).contains("--json"));
}

const GOOD: &str = r#"
[agent]
A = [[1.0, 1.0], [0.0, 1.0]]
B = [[0.0], [1.0]]

[graph]
topology = "undirected"
agents = 6
family = "cycle"

[channel]
variance = 1.5

[protocol]
alpha = 0.25
delta = 0.9
Q = 3.0
"#;

/// Writes a scenario to a fresh file and runs `rcons analyze` on it,
/// asserting exit status 2, a short message with every needle, no panic.
fn bad(name: &str, text: &[u8], needles: &[&str]) {
    let dir = std::env::temp_dir().join(format!("rcons-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    let o = rcons(&["analyze", path.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{name}: status {:?}, stderr {err}",
        o.status
    );
    assert!(o.stdout.is_empty(), "{name}: printed to stdout");
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "{name}: {err}"
    );
    assert!(err.lines().count() <= 8, "{name}: too long:\n{err}");
    for n in needles {
        assert!(err.contains(n), "{name}: missing `{n}` in\n{err}");
    }
}

fn edit(from: &str, to: &str) -> Vec<u8> {
    assert!(GOOD.contains(from), "{from}");
    GOOD.replacen(from, to, 1).into_bytes()
}

#[test]
fn good_base_scenario_is_valid() {
    let dir = std::env::temp_dir().join(format!("rcons-cli-good-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("good.toml");
    std::fs::write(&path, GOOD).unwrap();
    assert!(rcons(&["analyze", path.to_str().unwrap()]).status.success());
}

#[test]
fn bad_inputs_exit_2_with_named_field() {
    bad("syntax", &edit("agents = 6", "agents = = 6"), &["line 8"]);
    bad(
        "unknown-key",
        &edit("agents = 6", "agents = 6\ncolour = \"red\""),
        &["colour", "line 9"],
    );
    bad("unknown-section", &edit("[channel]", "[channels]"), &["channels"]);
    bad(
        "wrong-type",
        &edit("agents = 6", "agents = \"six\""),
        &["line 8", "invalid type", "agents"],
    );
    bad(
        "ragged-a",
        &edit("A = [[1.0, 1.0], [0.0, 1.0]]", "A = [[1.0, 1.0], [0.0]]"),
        &["agent.A", "ragged", "line 3"],
    );
    bad(
        "non-square-a",
        &edit(
            "A = [[1.0, 1.0], [0.0, 1.0]]",
            "A = [[1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]",
        ),
        &["agent.A", "square"],
    );
    bad(
        "b-rows",
        &edit("B = [[0.0], [1.0]]", "B = [[0.0], [1.0], [2.0]]"),
        &["agent.B", "2 rows"],
    );
    bad(
        "nan",
        &edit("A = [[1.0, 1.0], [0.0, 1.0]]", "A = [[1.0, nan], [0.0, 1.0]]"),
        &["agent.A[1][2]", "finite"],
    );
    bad(
        "inf",
        &edit("B = [[0.0], [1.0]]", "B = [[0.0], [inf]]"),
        &["agent.B[2][1]", "finite"],
    );
    bad(
        "negative-variance",
        &edit("variance = 1.5", "variance = -1.5"),
        &["channel.variance", "≥ 0"],
    );
    bad(
        "zero-agents",
        &edit("agents = 6", "agents = 0"),
        &["graph.agents", "at least 2"],
    );
    bad(
        "negative-agents",
        &edit("agents = 6", "agents = -3"),
        &["graph.agents"],
    );
    bad(
        "out-of-range",
        &edit("family = \"cycle\"", "edges = [[1, 2], [2, 7]]"),
        &["graph.edges[2]", "agent 7 does not exist", "graph.agents = 6"],
    );
    bad(
        "self-loop",
        &edit("family = \"cycle\"", "edges = [[1, 2], [3, 3]]"),
        &["graph.edges", "self-loop"],
    );
    bad(
        "repeated",
        &edit(
            "family = \"cycle\"",
            "edges = [[1, 2], [2, 3], [2, 1], [3, 4], [4, 5], [5, 6]]",
        ),
        &["graph.edges", "edge 3", "repeats"],
    );
    bad(
        "edge-shape",
        &edit("family = \"cycle\"", "edges = [[1, 2, 3]]"),
        &["graph.edges[1]", "pair"],
    );
    bad(
        "disconnected",
        &edit("family = \"cycle\"", "edges = [[1, 2], [2, 3], [4, 5], [5, 6]]"),
        &["not connected", "2 components"],
    );
    bad(
        "leader-no-tree",
        &edit(
            "topology = \"undirected\"\nagents = 6\nfamily = \"cycle\"",
            "topology = \"leader-follower\"\nagents = 6\nedges = [[2, 3], [4, 5], [5, 6]]\npinned = [2]",
        ),
        &["follower 4", "leader"],
    );
    bad(
        "pinned-leader",
        &edit("family = \"cycle\"", "family = \"cycle\"\npinned = [1]"),
        &["graph.pinned"],
    );
    bad(
        "unstabilizable",
        &edit("B = [[0.0], [1.0]]", "B = [[1.0], [0.0]]"),
        &["agent.B", "not stabilizable", "λ = 1"],
    );
    bad(
        "delta-too-large",
        &edit("A = [[1.0, 1.0], [0.0, 1.0]]", "A = [[2.0, 1.0], [0.0, 1.0]]"),
        &["protocol.delta", "1/M(A) = 0.5"],
    );
    bad(
        "alpha-zero",
        &edit("alpha = 0.25", "alpha = 0.0"),
        &["protocol.alpha", "positive"],
    );
    bad(
        "alpha-negative",
        &edit("alpha = 0.25", "alpha = -1"),
        &["protocol.alpha", "positive"],
    );
    bad(
        "alpha-word",
        &edit("alpha = 0.25", "alpha = \"best\""),
        &["protocol.alpha", "optimal"],
    );
    bad(
        "q-not-pd",
        &edit("Q = 3.0", "Q = [[1.0, 2.0], [2.0, 1.0]]"),
        &["protocol.Q", "positive definite"],
    );
    bad(
        "q-negative",
        &edit("Q = 3.0", "Q = -3.0"),
        &["protocol.Q", "positive definite"],
    );
    bad("q-shape", &edit("Q = 3.0", "Q = [[1.0]]"), &["protocol.Q", "2×2"]);
    bad(
        "topology",
        &edit("topology = \"undirected\"", "topology = \"mesh\""),
        &["graph.topology", "mesh", "line 7"],
    );
    bad(
        "family",
        &edit("family = \"cycle\"", "family = \"hypercube\""),
        &["graph.family", "hypercube"],
    );
    bad(
        "family-param",
        &edit("family = \"cycle\"", "family = \"cycle\"\ndegree = 3"),
        &["graph.degree", "cycle"],
    );
    bad(
        "family-missing-param",
        &edit("family = \"cycle\"", "family = \"random-regular\""),
        &["graph.degree"],
    );
    bad(
        "grid-size",
        &edit("family = \"cycle\"", "family = \"grid\"\nrows = 2\ncols = 4"),
        &["graph.family", "2×4"],
    );
    bad(
        "two-sources",
        &edit("family = \"cycle\"", "family = \"cycle\"\nedges = [[1, 2]]"),
        &["exactly one"],
    );
    bad(
        "coupling",
        &edit("variance = 1.5", "variance = 1.5\ncoupling = \"shared\""),
        &["channel.coupling", "shared"],
    );
    bad(
        "link-missing",
        &edit(
            "variance = 1.5",
            "variance = 1.5\n[[channel.link]]\nfrom = 1\nto = 4\nvariance = 2.0",
        ),
        &["channel.link[1]", "no link from agent 1 to agent 4"],
    );
    bad(
        "reciprocal-conflict",
        &edit(
            "variance = 1.5",
            "variance = 1.5\ncoupling = \"reciprocal\"\n[[channel.link]]\nfrom = 1\nto = 2\nvariance = 2.0\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 1.0",
        ),
        &["channel.link[2]", "reciprocal"],
    );
    bad(
        "input-negative",
        &edit("variance = 1.5", "variance = 1.5\ninput_variance = -0.1"),
        &["channel.input_variance"],
    );
    bad(
        "edges-file-missing",
        &edit("family = \"cycle\"", "edges_file = \"nope.csv\""),
        &["graph.edges_file", "nope.csv"],
    );
    let mut not_utf8 = GOOD.as_bytes().to_vec();
    not_utf8.extend_from_slice(b"# \xff\xfe\n");
    bad("not-utf8", &not_utf8, &["not UTF-8"]);
    // Gains.
    bad(
        "gain-shape",
        &edit("Q = 3.0", "Q = 3.0\ngain = [[1.0, 2.0, 3.0]]"),
        &["protocol.gain", "1 × 2", "1 × 3"],
    );
    bad(
        "gain-rows",
        &edit("Q = 3.0", "Q = 3.0\ngain = [[1.0], [2.0]]"),
        &["protocol.gain", "2 × 1"],
    );
    bad(
        "gain-nan",
        &edit("Q = 3.0", "Q = 3.0\ngain = [[nan, 1.0]]"),
        &["protocol.gain[1][1]", "NaN"],
    );
    bad(
        "gain-ragged",
        &edit("Q = 3.0", "Q = 3.0\ngain = [[1.0, 2.0], [3.0]]"),
        &["protocol.gain", "ragged"],
    );
    bad(
        "gain-word",
        &edit("Q = 3.0", "Q = 3.0\ngain = \"optimal\""),
        &["protocol.gain", "exact-optimal"],
    );
    bad(
        "gain-cell",
        &edit("Q = 3.0", "Q = 3.0\ngain = [[1.0, \"x\"]]"),
        &["protocol.gain[1][2]", "not a number"],
    );
    bad(
        "objective-alone",
        &edit("Q = 3.0", "Q = 3.0\nobjective = \"decay\""),
        &["protocol.objective", "exact-optimal"],
    );
    bad(
        "objective-word",
        &edit(
            "Q = 3.0",
            "Q = 3.0\ngain = \"exact-optimal\"\nobjective = \"speed\"",
        ),
        &["protocol.objective", "critical-scale"],
    );
}

#[test]
fn given_and_optimised_gains_are_analysed_and_designed() {
    let dir = scratch_dir("gains");
    // A given gain with which even the noise-free network fails: a result
    // (exit 0, ρ(T₀) ≥ 1), and the theorems certify nothing.
    let path = dir.join("given.toml");
    std::fs::write(&path, GOOD.replace("Q = 3.0", "Q = 3.0\ngain = [[0.5, 0.5]]")).unwrap();
    let j = json(&["analyze", path.to_str().unwrap(), "--json"]);
    assert_eq!(j["design"]["gain_rule"], "given");
    assert!(close(&j["design"]["K"][0][0], 0.5, 0.0));
    assert!(close(&j["design"]["mare_K"][0][1], -1.103840474915, 1e-9));
    assert_eq!(j["sufficient"]["certified"], false);
    assert!(j["sufficient"]["certified_sigma2_max"].is_null());
    assert!(
        j["sufficient"]["gain_note"]
            .as_str()
            .unwrap()
            .contains("certify nothing")
    );
    assert!(j["exact"]["mean_radius"].as_f64().unwrap() >= 1.0);
    assert_eq!(j["exact"]["mean_square_stable"], false);
    // `rcons design` on an unstable agent: bounded, the optimum beats the MARE gain.
    let path = dir.join("unstable.toml");
    std::fs::write(
        &path,
        "[agent]\nA = [[1.1, 0.2], [0.0, 1.05]]\nB = [[0.0], [1.0]]\n[graph]\ntopology = \"undirected\"\nagents = 4\n\
         family = \"cycle\"\n[channel]\nvariance = 0.05\n[protocol]\nalpha = 0.3\ndelta = 0.5\n",
    )
    .unwrap();
    let o = rcons(&["design", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for needle in [
        "MARE gain",
        "exact-optimal",
        "Robustness gained",
        "Local optimality: holds",
    ] {
        assert!(out.contains(needle), "missing {needle} in\n{out}");
    }
    let j = json(&["design", path.to_str().unwrap(), "--json"]);
    assert!(j["optimal_gain"]["ratio"].as_f64().unwrap() > 1.5);
    assert!(close(&j["mare_certified_sigma2_max"], 0.5, 1e-9));
    // The paper's double integrators: s* has no optimum, reported.
    let o = rcons(&["design"]);
    assert!(o.status.success());
    assert!(stdout(&o).contains("no optimum"), "{}", stdout(&o));
    let o = rcons(&["design", "--objective", "fastest"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--objective"));
}

#[test]
fn missing_file_and_bad_arguments_exit_2() {
    let o = rcons(&["analyze", "/nonexistent/scenario.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot read"));
    let o = rcons(&["analyze", "--jsn"]);
    assert_eq!(o.status.code(), Some(2));
    let o = rcons(&["example", "nope"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bad_riccati_file_exit_2() {
    let dir = std::env::temp_dir().join(format!("rcons-cli-ric-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("r.toml");
    for (text, needle) in [
        ("A = [[2.0]]\nB = [[1.0]]\nQ = 1.0\ndelta = 0.6\n", "delta"),
        ("A = [[2.0]]\nB = [[0.0]]\nQ = 1.0\n", "not stabilizable"),
        ("A = [[1.0]]\nB = [[1.0]]\nQ = 1.0\ngamma = 1.5\n", "gamma"),
        ("A = [[1.0]]\nB = [[1.0]]\nQ = 1.0\nR = -1.0\n", "R"),
        ("A = [[1.0]]\nB = [[1.0]]\nQ = 1.0\nfoo = 1\n", "foo"),
    ] {
        std::fs::write(&path, text).unwrap();
        let o = rcons(&["riccati", path.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{text}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{text}: {}", stderr(&o));
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rcons-sim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn simulate_writes_every_file() {
    let out = tmp("files");
    let o = rcons(&[
        "simulate",
        "--runs",
        "60",
        "--steps",
        "25",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "--quiet prints nothing");
    let ms = std::fs::read_to_string(out.join("mean_square.csv")).unwrap();
    assert!(ms.starts_with("step,mean_square,std_error,interval_low,interval_high,runs,exact\n"));
    assert_eq!(ms.lines().count(), 27);
    let mr = std::fs::read_to_string(out.join("mean_relative.csv")).unwrap();
    assert!(mr.starts_with("step,agent,component,mean\n"));
    assert_eq!(mr.lines().count(), 1 + 26 * 6 * 2);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "runs",
        "steps",
        "seed",
        "diverged_runs",
        "decay_rate",
        "wall_seconds",
        "link_updates_per_second",
        "scenario",
    ] {
        assert!(!s[key].is_null(), "summary.{key}");
    }
    assert_eq!(s["runs"], 60);
    assert!(s["exact_spectral_radius"].as_f64().is_some());
    for f in ["trajectories.svg", "mean_square.svg"] {
        let t = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(t.contains("<svg") && t.contains("step k"), "{f}");
    }
    for f in ["trajectories.png", "mean_square.png"] {
        let b = std::fs::read(out.join(f)).unwrap();
        assert!(b.starts_with(b"\x89PNG"), "{f}");
    }
}

#[test]
fn simulate_is_byte_identical_for_any_thread_count() {
    let (a, b) = (tmp("t1"), tmp("t2"));
    for (dir, threads) in [(&a, "1"), (&b, "2")] {
        let o = rcons(&[
            "simulate",
            "--runs",
            "37",
            "--steps",
            "30",
            "--seed",
            "5",
            "--threads",
            threads,
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for f in [
        "mean_square.csv",
        "mean_relative.csv",
        "trajectories.svg",
        "mean_square.svg",
        "trajectories.png",
        "mean_square.png",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
}

#[test]
fn simulate_json_and_saved_runs() {
    let out = tmp("json");
    let o = rcons(&[
        "simulate",
        "--runs",
        "10",
        "--steps",
        "5",
        "--json",
        "--save-runs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["steps"], 5);
    let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert!(runs.starts_with("run,step,agent,component,value\n"));
    assert_eq!(runs.lines().count(), 1 + 2 * 6 * 6 * 2);
}

/// `rcons simulate` on a bad scenario: exit 2, short message naming the field.
fn bad_sim(name: &str, text: &str, needles: &[&str]) {
    let dir = tmp(&format!("bad-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("s.toml");
    std::fs::write(&path, text).unwrap();
    let o = rcons(&[
        "simulate",
        path.to_str().unwrap(),
        "--quiet",
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
    assert!(err.lines().count() <= 8, "{name}: {err}");
    for n in needles {
        assert!(err.contains(n), "{name}: missing `{n}` in\n{err}");
    }
}

#[test]
fn simulate_bad_inputs_exit_2_with_named_field() {
    let base = robust_paper();
    let with = |from: &str, to: &str| {
        assert!(base.contains(from), "{from}");
        base.replacen(from, to, 1)
    };
    bad_sim(
        "runs-0",
        &with("runs = 1000", "runs = 0"),
        &["simulation.runs", "positive"],
    );
    bad_sim(
        "steps-negative",
        &with("steps = 50", "steps = -5"),
        &["simulation.steps", "-5"],
    );
    bad_sim(
        "steps-type",
        &with("steps = 50", "steps = \"ten\""),
        &["steps", "invalid type"],
    );
    bad_sim(
        "x0-length",
        &with("[2.0, 3.0], [0.0, 1.0]]", "[2.0, 3.0]]"),
        &["simulation.x0", "6 vectors, found 5"],
    );
    bad_sim(
        "x0-dimension",
        &with("[2.0, 3.0], [0.0, 1.0]]", "[2.0, 3.0], [0.0, 1.0, 2.0]]"),
        &["simulation.x0[6]", "2 entries"],
    );
    bad_sim(
        "x0-type",
        &with("x0 = [[1.0", "x0 = \"zero\"\n#[[1.0"),
        &["simulation.x0", "random"],
    );
    bad_sim(
        "delivery-0",
        &with("variance = 1.5", "model = \"dropout\"\ndelivery = 0.0"),
        &["channel.delivery", "(0, 1]"],
    );
    bad_sim(
        "delivery-big",
        &with("variance = 1.5", "model = \"dropout\"\ndelivery = 1.5"),
        &["channel.delivery"],
    );
    bad_sim(
        "half-width",
        &with("variance = 1.5", "model = \"uniform\"\nhalf_width = -1.0"),
        &["channel.half_width", "≥ 0"],
    );
    bad_sim(
        "model-unknown",
        &with("variance = 1.5", "model = \"laser\""),
        &["channel.model", "laser"],
    );
    bad_sim(
        "model-param",
        &with(
            "variance = 1.5",
            "model = \"dropout\"\ndelivery = 0.5\nvariance = 1.0",
        ),
        &["channel.variance", "not a parameter of the dropout model"],
    );
    bad_sim(
        "param-type",
        &with("variance = 1.5", "variance = \"high\""),
        &["variance", "invalid type"],
    );
    bad_sim(
        "missing-param",
        &with("variance = 1.5", "model = \"rice\"\nomega = 1.0"),
        &["channel.k_factor", "needs"],
    );
    // A bad flag.
    let o = rcons(&[
        "simulate",
        "--runs",
        "0",
        "--quiet",
        "--out",
        tmp("flag").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--runs"));
}

fn robust_paper() -> String {
    let o = rcons(&["example", "paper"]);
    stdout(&o)
}

#[test]
fn exact_analysis_is_skipped_with_its_memory_for_the_large_grid() {
    let j = json(&[
        "analyze",
        examples().join("grid-90000.toml").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(j["exact"]["skipped"], true);
    assert!(j["exact"]["reason"].as_str().unwrap().contains("GiB"));
    assert!(j["exact"]["memory_needed_bytes"].as_f64().unwrap() > 1e10);
    assert!(
        j["graph"]["lambda_min"].as_f64().is_some(),
        "the rest is still reported"
    );
    let j = json(&["analyze", "--json", "--no-exact"]);
    assert!(j["exact"].is_null());
}

fn scratch_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rcons-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `rcons analyze SCENARIO --certificate CERT --json`, which must succeed:
/// its JSON report.
fn certify(scenario: &Path, cert: &Path, name: &str) -> serde_json::Value {
    let o = rcons(&[
        "analyze",
        scenario.to_str().unwrap(),
        "--certificate",
        cert.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{name}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// `rcons verify` on `file` written into `dir` must be bad input (exit 2)
/// whose message contains `needle`, without a panic.
fn assert_bad_certificate(dir: &Path, file: &serde_json::Value, needle: &str) {
    let p = dir.join("malformed.json");
    std::fs::write(&p, serde_json::to_string(file).unwrap()).unwrap();
    let o = rcons(&["verify", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{needle}: {}", stderr(&o));
    assert!(stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"));
}

/// `rcons verify` on the tampered `file` written into `dir` must say it
/// does not hold (exit 1).
fn assert_certificate_fails(dir: &Path, file: &serde_json::Value) {
    let bad = dir.join("tampered.json");
    std::fs::write(&bad, serde_json::to_string(file).unwrap()).unwrap();
    let o = rcons(&["verify", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stdout(&o));
    assert!(stdout(&o).contains("does NOT hold"), "{}", stdout(&o));
}

/// Every example whose exact analysis runs (all but the 10⁴- and
/// 9·10⁴-agent ones, skipped for memory, and regular6-1000, whose dense
/// certificate of dimension 1998 is left to the README's command) writes a
/// certificate that `rcons verify` accepts, of the kind of its verdict.
#[test]
fn every_example_certificate_verifies() {
    let dir = scratch_dir("certificates");
    let mut files: Vec<PathBuf> = std::fs::read_dir(examples())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.push(examples().join("regular6/regular6-24.toml"));
    files.push(examples().join("regular6/regular6-200.toml"));
    files.push(examples().join("directed-chain/chain-50.toml"));
    files.push(examples().join("directed-chain/chain-50-double.toml"));
    files.sort();
    let mut checked = 0;
    for f in &files {
        let name = f.file_stem().unwrap().to_string_lossy().into_owned();
        if name.starts_with("bench-") || name.starts_with("grid-") {
            continue;
        }
        let cert = dir.join(format!("{name}.json"));
        let j = certify(f, &cert, &name);
        let kind = j["exact"]["certificate"]["kind"].as_str().unwrap().to_string();
        let o = rcons(&["verify", cert.to_str().unwrap(), "--json"]);
        assert!(o.status.success(), "{name}: {} {}", stdout(&o), stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["holds"], true, "{name}");
        assert_eq!(v["kind"].as_str().unwrap(), kind, "{name}");
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} examples");
}

#[test]
fn a_tampered_certificate_fails_and_a_malformed_one_is_bad_input() {
    let dir = scratch_dir("tampered");
    let cert = dir.join("paper.json");
    let o = rcons(&["analyze", "--certificate", cert.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut c: serde_json::Value = serde_json::from_slice(&std::fs::read(&cert).unwrap()).unwrap();
    // Three times the variance: ρ ≈ 1.3 and X no longer decreases.
    for l in c["operator"]["links"].as_array_mut().unwrap() {
        l["variance"] = serde_json::json!(4.5);
    }
    assert_certificate_fails(&dir, &c);
    // X of the wrong size, a negative variance, an unknown kind: exit 2.
    for (edit, needle) in [
        (serde_json::json!({"X": [[1.0]]}), "X: must be 10 × 10"),
        (serde_json::json!({"kind": "magic"}), "kind: \"magic\""),
        (serde_json::json!({"format": "other/1"}), "format"),
        (serde_json::json!({"format": 3}), "format: 3: expected"),
    ] {
        let mut m = c.clone();
        for (k, v) in edit.as_object().unwrap() {
            m[k] = v.clone();
        }
        assert_bad_certificate(&dir, &m, needle);
    }
    let mut m = c.clone();
    m["operator"]["links"][0]["variance"] = serde_json::json!(-1.0);
    let p = dir.join("negative.json");
    std::fs::write(&p, serde_json::to_string(&m).unwrap()).unwrap();
    let o = rcons(&["verify", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("operator.links[1]"), "{}", stderr(&o));
    // Not JSON at all.
    std::fs::write(&p, "not json").unwrap();
    let o = rcons(&["verify", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    // --certificate into a folder that does not exist: refused before work.
    let o = rcons(&["analyze", "--certificate", "/nonexistent-dir/c.json"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// The issue's directed chain: ρ = (1 − α)² + α²σ² = 0.9999 (stable), with
/// a verified bracket and a certificate whose statement holds.
#[test]
fn a_near_marginal_directed_chain_is_decided_right() {
    let dir = scratch_dir("chain");
    let f = dir.join("chain.toml");
    std::fs::write(
        &f,
        "[agent]\nA = [[1.0]]\nB = [[1.0]]\n[graph]\ntopology = \"directed\"\nagents = 6\n\
         edges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6]]\n[channel]\nvariance = 2.9996\n\
         [protocol]\nalpha = 0.5\ndelta = 0.5\nQ = 1.0\n",
    )
    .unwrap();
    let j = json(&["analyze", f.to_str().unwrap(), "--json"]);
    let e = &j["exact"];
    assert_eq!(e["mean_square_stable"], true, "{e}");
    assert!(close(&e["spectral_radius"], 0.9999, 1e-12), "{e}");
    assert!(close(&e["mean_radius"], 0.25, 1e-15), "{e}");
    let b = e["spectral_radius_bracket"].as_array().unwrap();
    assert!(
        b[0].as_f64().unwrap() <= 0.9999 && 0.9999 <= b[1].as_f64().unwrap(),
        "{e}"
    );
    assert!(b[1].as_f64().unwrap() < 1.0, "{e}");
    assert_eq!(e["certificate"]["kind"], "lyapunov");
    let sstar = 0.75 / (0.25 * 2.9996);
    assert!(close(&e["critical_scale"], sstar, 1e-9 * sstar), "{e}");
}

/// Output folders that cannot take the files are refused before any work,
/// and sizes past the documented limits are refused with the field named.
#[test]
fn bad_outputs_and_sizes_are_refused_before_work() {
    let dir = scratch_dir("outputs");
    let collide = dir.join("collide");
    std::fs::create_dir_all(collide.join("summary.json")).unwrap();
    let o = rcons(&["simulate", "--runs", "4", "--out", collide.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("summary.json"), "{}", stderr(&o));
    assert!(
        !collide.join("mean_square.csv").exists(),
        "wrote files before refusing"
    );
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let o = rcons(&["simulate", "--runs", "4", "--out", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is a file"), "{}", stderr(&o));
    for (args, needle) in [
        (vec!["simulate", "--runs", "2000000000"], "--runs"),
        (vec!["simulate", "--steps", "1000000000000"], "--steps"),
    ] {
        let o = rcons(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    let paper = std::fs::read_to_string(examples().join("paper.toml")).unwrap();
    for (edit, needle) in [
        (("agents = 6", "agents = 1000000000"), "graph.agents"),
        (("agents = 6", "agents = 9223372036854775807"), "graph.agents"),
        (("family = \"cycle\"", "family = \"complete\""), ""),
        (("variance = 1.5", "variance = 1e308"), "channel.variance"),
        (("alpha = 0.25", "alpha = 1e300"), "protocol.alpha"),
        (("runs = 1000", "runs = 9223372036854775807"), "simulation.runs"),
    ] {
        let text = paper.replace(edit.0, edit.1);
        let text = if needle.is_empty() {
            text.replace("agents = 6", "agents = 3000000")
        } else {
            text
        };
        let needle = if needle.is_empty() { "graph.family" } else { needle };
        let f = dir.join("s.toml");
        std::fs::write(&f, &text).unwrap();
        let o = rcons(&["analyze", f.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{needle}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
        // No 300-digit numbers echoed back.
        assert!(stderr(&o).lines().all(|l| l.len() < 400), "{}", stderr(&o));
    }
}

/// Every null number has its reason beside it (the rule of `analysis.rs`
/// and `simulation/output.rs`): a noise-free scenario (s* unbounded), the
/// paper's example with M(A) = 1 (unbounded margins), one run (no
/// spread), every run diverged (no D(T)).
#[test]
fn null_numbers_carry_their_reasons() {
    let base = std::fs::read_to_string(examples().join("paper.toml")).unwrap();
    let dir = tmp("null-reasons");
    std::fs::create_dir_all(&dir).unwrap();
    let noise_free = dir.join("noise-free.toml");
    std::fs::write(&noise_free, base.replace("variance = 1.5", "variance = 0.0")).unwrap();
    let loud = dir.join("loud.toml");
    std::fs::write(&loud, base.replace("variance = 1.5", "variance = 200.0")).unwrap();

    let j = json(&["analyze", noise_free.to_str().unwrap(), "--json", "--best-alpha"]);
    let e = &j["exact"];
    assert!(
        e["critical_scale"].is_null() && e["critical_scale_note"].is_string(),
        "{e}"
    );
    assert!(e["critical_sigma2_max"].is_null() && e["critical_scale_bracket"].is_null());
    let b = &e["best_alpha"];
    assert!(b["max_scale"].is_null(), "{b}");
    assert!(b["max_scale_note"].as_str().unwrap().contains("unbounded"), "{b}");
    assert!(b["remark2_scale"].is_null() && b["scale_gain"].is_null());
    assert!(b["remark2_note"].as_str().unwrap().contains("unbounded"), "{b}");
    let t = &j["sufficient"];
    assert!(t["max_sigma2_max_optimal_alpha"].is_null() && t["max_sigma2_max_remark2"].is_null());
    let note = t["margins_note"].as_str().unwrap();
    assert!(
        note.contains("max_sigma2_max_optimal_alpha is unbounded"),
        "{note}"
    );
    assert!(note.contains("max_sigma2_max_remark2 is unbounded"), "{note}");

    // The noisy paper example: every margin and s* finite, no notes.
    let j = json(&["analyze", "--json", "--best-alpha"]);
    assert!(j["exact"]["critical_scale"].is_f64());
    assert!(j["exact"]["best_alpha"]["max_scale"].is_f64());
    assert!(j["exact"]["best_alpha"]["remark2_note"].is_null());

    let reasons = |s: &serde_json::Value| -> Vec<String> {
        s["null_reasons"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[0].as_str().unwrap().to_string())
            .collect()
    };
    let summary = |out: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
    };
    let one = dir.join("one");
    let o = rcons(&[
        "simulate",
        "--runs",
        "1",
        "--steps",
        "20",
        "--quiet",
        "--out",
        one.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&one);
    assert!(s["mean_square_final"].is_f64());
    assert!(s["mean_square_final_std_error"].is_null());
    assert_eq!(s["mean_square_final_interval"], serde_json::json!([null, null]));
    assert_eq!(
        reasons(&s),
        ["mean_square_final_interval", "mean_square_final_std_error"]
    );

    let gone = dir.join("gone");
    let o = rcons(&[
        "simulate",
        loud.to_str().unwrap(),
        "--runs",
        "16",
        "--steps",
        "400",
        "--quiet",
        "--out",
        gone.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&gone);
    assert_eq!(s["diverged_runs"], 16, "{}", s["diverged_runs"]);
    assert!(s["mean_square_final"].is_null());
    assert_eq!(
        reasons(&s),
        [
            "mean_square_final",
            "mean_square_final_interval",
            "mean_square_final_std_error"
        ]
    );
    // The CSV marks what does not exist with an empty cell, never inf/NaN.
    for out in [&one, &gone] {
        let text = std::fs::read_to_string(out.join("mean_square.csv")).unwrap();
        for line in text.lines().skip(1) {
            for cell in line.split(',') {
                assert!(
                    cell.is_empty() || cell.parse::<f64>().is_ok_and(f64::is_finite),
                    "{cell} in {line}"
                );
            }
        }
    }
}

#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_output_without_a_panic() {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_rcons"))
        .args(["analyze", "--json", "--no-exact"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rcons starts");
    // Close the reading end at once, before rcons writes.
    drop(child.stdout.take());
    let mut err = String::new();
    child
        .stderr
        .take()
        .expect("stderr")
        .read_to_string(&mut err)
        .expect("stderr is read");
    let _ = child.wait().expect("rcons ends");
    assert!(!err.contains("panicked"), "{err}");
}

/// A Markov-switching scenario: `analyze` decides it with the coupled
/// analysis (exit 0, the section and the verdict), `simulate` runs it with
/// the mode occupancy and the exact D(k) beside the estimate; the design
/// of the exact-optimal gain does not take switching yet (exit 2).
#[test]
fn a_switching_network_is_analysed_and_refused_where_not_built() {
    let file = examples().join("markov/jammed-ring.toml");
    let j = json(&["analyze", file.to_str().unwrap(), "--json"]);
    assert!(j["exact"].is_null());
    let sw = &j["switching"];
    assert_eq!(sw["modes"].as_array().unwrap().len(), 2);
    assert_eq!(sw["mean_square_stable"], serde_json::Value::Bool(true));
    let (lo, hi) = (
        sw["rho_lower"].as_f64().unwrap(),
        sw["rho_upper"].as_f64().unwrap(),
    );
    assert!(lo <= sw["rho"].as_f64().unwrap() && sw["rho"].as_f64().unwrap() <= hi && hi < 1.0);
    assert!(j["verdict"].as_str().unwrap().contains("Markov switching"));
    let out = scratch_dir("markov-sim");
    let o = rcons(&[
        "simulate",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--runs",
        "64",
        "--steps",
        "20",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("mean_square.csv")).unwrap();
    assert!(csv.starts_with(
        "step,mean_square,std_error,interval_low,interval_high,runs,exact,mode_clear,mode_jammed\n"
    ));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["mode_occupancy"]["per_step"].as_array().unwrap().len(),
        21
    );
    let o = rcons(&["design", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    // The critical transition probability on request; bad requests exit 2.
    let j = json(&[
        "analyze",
        file.to_str().unwrap(),
        "--json",
        "--critical-transition",
        "1,2",
    ]);
    let c = &j["switching"]["critical_transition"];
    assert_eq!(c["from"], 1);
    assert_eq!(c["to"], 2);
    for bad in ["1", "1,1", "a,b", "1,3"] {
        let o = rcons(&["analyze", file.to_str().unwrap(), "--critical-transition", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
    }
    let paper = examples().join("paper.toml");
    let o = rcons(&["analyze", paper.to_str().unwrap(), "--critical-transition", "1,2"]);
    assert_eq!(o.status.code(), Some(2));
}

/// A switching network's certificate (`[markov]`): `rcons analyze
/// --certificate` writes it, `rcons verify` checks it, of the kind of the
/// verdict (consensus: lyapunov; a jammer too strong: unstable); a tampered
/// one fails (exit 1), a malformed one is bad input naming the field.
#[test]
fn a_switching_certificate_verifies_and_a_tampered_one_fails() {
    let dir = scratch_dir("switching-certificate");
    let good = examples().join("markov/jammed-ring.toml");
    let strong = dir.join("strong-jammer.toml");
    let text = std::fs::read_to_string(&good).unwrap();
    assert!(text.contains("variance = 1.5"));
    std::fs::write(&strong, text.replace("variance = 1.5", "variance = 9.5")).unwrap();
    for (scenario, kind) in [(good, "lyapunov"), (strong, "unstable")] {
        let cert = dir.join(format!("{kind}.json"));
        let j = certify(&scenario, &cert, kind);
        assert_eq!(j["switching"]["certificate"]["kind"], kind);
        assert_eq!(j["switching"]["mean_square_stable"], kind == "lyapunov");
        let o = rcons(&["verify", cert.to_str().unwrap()]);
        assert!(o.status.success(), "{kind}: {} {}", stdout(&o), stderr(&o));
        assert!(
            stdout(&o).contains(&format!("{kind} certificate holds")),
            "{}",
            stdout(&o)
        );
    }
    let cert = dir.join("lyapunov.json");
    let c: serde_json::Value = serde_json::from_slice(&std::fs::read(&cert).unwrap()).unwrap();
    // The jammed mode's variance raised until 𝒯(X) ≺ X fails.
    let mut t = c.clone();
    for l in t["modes"][1]["operator"]["links"].as_array_mut().unwrap() {
        l["variance"] = serde_json::json!(9.5);
    }
    assert_certificate_fails(&dir, &t);
    // A row that is not stochastic, a tuple of the wrong count, a bad link
    // of mode 2, an unknown kind: exit 2 naming the field.
    let edits: [(&str, serde_json::Value, &str); 4] = [
        (
            "transition",
            serde_json::json!([[0.9, 0.2], [0.4, 0.6]]),
            "transition[1]: sums to",
        ),
        ("X", serde_json::json!([[[1.0]]]), "X: has 1 matrices for 2 modes"),
        ("kind", serde_json::json!("magic"), "kind: \"magic\""),
        ("format", serde_json::json!("other/1"), "format"),
    ];
    for (key, value, needle) in edits {
        let mut m = c.clone();
        m[key] = value;
        assert_bad_certificate(&dir, &m, needle);
    }
    let mut m = c.clone();
    m["modes"][1]["operator"]["links"][0]["variance"] = serde_json::json!(-1.0);
    assert_bad_certificate(&dir, &m, "modes[2].operator.links[1]");
}

/// `rcons simulate --no-exact` skips the exact analysis: the same Monte
/// Carlo numbers, no `exact` column, no exact ρ in the summary, a note.
#[test]
fn simulate_without_the_exact_analysis_gives_the_same_runs() {
    let dir = scratch_dir("no-exact");
    let (with, without) = (dir.join("with"), dir.join("without"));
    for (out, extra) in [(&with, None), (&without, Some("--no-exact"))] {
        let mut args = vec![
            "simulate",
            "--runs",
            "40",
            "--steps",
            "30",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = rcons(&args);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let read = |d: &Path| std::fs::read_to_string(d.join("mean_square.csv")).unwrap();
    let (a, b) = (read(&with), read(&without));
    assert!(a.lines().next().unwrap().contains(",exact"), "{a}");
    assert!(!b.lines().next().unwrap().contains("exact"), "{b}");
    // Every line of the run without is the line with, its exact entry dropped.
    let header: Vec<&str> = a.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|&h| h == "exact").unwrap();
    for (la, lb) in a.lines().zip(b.lines()).skip(1) {
        let mut cells: Vec<&str> = la.split(',').collect();
        cells.remove(col);
        assert_eq!(cells.join(","), lb);
    }
    assert_eq!(a.lines().count(), b.lines().count());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(without.join("summary.json")).unwrap()).unwrap();
    assert!(summary["exact_spectral_radius"].is_null(), "{summary}");
    assert!(summary.to_string().contains("--no-exact"), "{summary}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(with.join("summary.json")).unwrap()).unwrap();
    assert!(summary["exact_spectral_radius"].as_f64().is_some(), "{summary}");
}
