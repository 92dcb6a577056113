//! `rcons sweep` and `rcons merge` on the real binary: outputs, resuming
//! after SIGKILL and SIGINT (byte-identical to an uninterrupted run), shards
//! merged equal to one run, thread-count independence, and every refusal.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn rcons() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rcons"));
    for k in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
    ] {
        c.env_remove(k);
    }
    c
}

fn run(args: &[&str]) -> Output {
    rcons().args(args).output().expect("rcons runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh folder for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rcons-sweep-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// 24 points of about 0.1 s each (exact analysis and 200 Monte Carlo runs
/// of 60 double integrators).
const SLOW: &str = r#"
[agent]
A = [[1.0, 1.0], [0.0, 1.0]]
B = [[0.0], [1.0]]
[graph]
topology = "undirected"
agents = 60
family = "ring-lattice"
neighbors = 2
[channel]
variance = 0.2
[protocol]
alpha = 0.1
delta = 0.9
Q = 3.0
[simulation]
runs = 200
steps = 200
seed = 7
[sweep]
monte_carlo = true
"channel.variance" = { from = 0.0, to = 0.5, steps = 8 }
"protocol.alpha" = [0.05, 0.1, 0.15]
"#;

/// A fast two-axis sweep of the paper's example.
const FAST: &str = r#"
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
[sweep]
"channel.variance" = { from = 0.0, to = 4.0, steps = 9 }
"protocol.alpha" = [0.1, 0.2, 0.3]
"#;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn results(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("results.csv")).expect("results.csv")
}

fn sweep(file: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

fn reference(dir: &Path, file: &Path) -> String {
    let o = sweep(file, &dir.join("reference"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    results(&dir.join("reference"))
}

/// Starts a sweep and waits until `rows` rows are in results.csv; the
/// caller kills or interrupts the child and waits for it.
#[allow(clippy::zombie_processes)]
fn start_and_wait(file: &Path, out: &Path, rows: usize) -> std::process::Child {
    let mut child = rcons()
        .args([
            "sweep",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--threads",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    loop {
        let n = std::fs::read_to_string(out.join("results.csv"))
            .map(|s| s.lines().count().saturating_sub(1))
            .unwrap_or(0);
        if n >= rows {
            return child;
        }
        if t.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the sweep made no progress");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn one_and_two_axis_sweeps_write_results_description_and_figures() {
    let d = scratch("outputs");
    let f = write(&d, "fast.toml", FAST);
    let o = run(&[
        "sweep",
        f.to_str().unwrap(),
        "--out",
        d.join("map").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("27 points"), "{out}");
    let csv = results(&d.join("map"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "point,channel.variance,protocol.alpha,alpha,delta,theorem,holds,lhs,rhs,certified,sigma2_max,certified_sigma2_max,spectral_radius,mean_square_stable,critical_scale,critical_sigma2_max,status"
    );
    assert_eq!(lines.len(), 28);
    // Row-major order, the last axis fastest: point 4 is variance 0.5, alpha 0.2.
    assert!(lines[5].starts_with("4,0.5,0.2,0.2,0.9,1,"), "{}", lines[5]);
    // Every row is complete and ok, and the verdict agrees with ρ.
    assert!(lines[1..].iter().all(|l| l.ends_with(",ok")));
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        let rho: f64 = f[12].parse().unwrap();
        assert_eq!(f[13] == "true", rho < 1.0, "{l}");
    }
    let desc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("map/sweep.json")).unwrap()).unwrap();
    assert_eq!(desc["points"], 27);
    assert_eq!(desc["shard"]["count"], 1);
    assert_eq!(desc["definition"]["axes"][0]["name"], "channel.variance");
    for f in ["stability_map.svg", "stability_map.png"] {
        assert!(
            std::fs::metadata(d.join("map").join(f)).unwrap().len() > 1000,
            "{f}"
        );
    }
    // One axis.
    let one = FAST.replace("\"protocol.alpha\" = [0.1, 0.2, 0.3]\n", "");
    let f1 = write(&d, "one.toml", &one);
    let o = sweep(&f1, &d.join("line"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&d.join("line")).lines().count(), 10);
    for f in ["sweep.svg", "sweep.png"] {
        assert!(
            std::fs::metadata(d.join("line").join(f)).unwrap().len() > 1000,
            "{f}"
        );
    }
}

#[test]
fn the_paper_point_matches_rcons_analyze() {
    // The sweep's row at the paper's variance equals the single analysis.
    let d = scratch("paper");
    let text = FAST
        .replace("{ from = 0.0, to = 4.0, steps = 9 }", "[1.5]")
        .replace("[0.1, 0.2, 0.3]", "[0.25]");
    let f = write(&d, "p.toml", &text);
    let o = sweep(&f, &d.join("o"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = results(&d.join("o"));
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let a = run(&["analyze", "--json", f.to_str().unwrap()]);
    assert!(a.status.success(), "{}", stderr(&a));
    let j: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    let rho: f64 = row[12].parse().unwrap();
    assert_eq!(rho, j["exact"]["spectral_radius"].as_f64().unwrap());
    assert!((rho - 0.828167).abs() < 1e-6, "{rho}");
    let lhs: f64 = row[7].parse().unwrap();
    assert_eq!(lhs, j["sufficient"]["lhs"].as_f64().unwrap());
}

#[test]
fn sigkill_then_rerun_equals_an_uninterrupted_run() {
    let d = scratch("sigkill");
    let f = write(&d, "slow.toml", SLOW);
    let want = reference(&d, &f);
    let out = d.join("killed");
    let mut child = start_and_wait(&f, &out, 4);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let partial = results(&out);
    let done = partial.lines().count() - 1;
    assert!((4..24).contains(&done), "{done} rows after the kill");
    let o = sweep(&f, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&out), want);
}

#[test]
fn a_partial_last_row_is_dropped_on_resume() {
    let d = scratch("partial");
    let f = write(&d, "fast.toml", FAST);
    let want = reference(&d, &f);
    let out = d.join("o");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::copy(d.join("reference/sweep.json"), out.join("sweep.json")).unwrap();
    // Five complete rows and half of the sixth, as a kill inside a write leaves it.
    let lines: Vec<&str> = want.lines().collect();
    let mut text = lines[..6].join("\n") + "\n";
    text.push_str(&lines[6][..lines[6].len() / 2]);
    std::fs::write(out.join("results.csv"), text).unwrap();
    let o = run(&["sweep", f.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("dropped an incomplete last row"),
        "{}",
        stderr(&o)
    );
    assert!(stderr(&o).contains("resuming: 5 of 27"), "{}", stderr(&o));
    assert_eq!(results(&out), want);
}

#[test]
fn sigint_stops_after_the_current_point_and_says_how_to_resume() {
    let d = scratch("sigint");
    let f = write(&d, "slow.toml", SLOW);
    let want = reference(&d, &f);
    let out = d.join("interrupted");
    let child = start_and_wait(&f, &out, 3);
    let pid = child.id().to_string();
    let k = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(k.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("rerun the same command to resume"), "{err}");
    let partial = results(&out);
    // Stopped cleanly: sorted complete rows only, fewer than all.
    let points: Vec<usize> = partial
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(points.len() < 24, "{} rows", points.len());
    assert!(points.windows(2).all(|w| w[0] < w[1]));
    let o = sweep(&f, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&out), want);
}

#[test]
fn shards_merged_equal_one_run_and_threads_do_not_matter() {
    let d = scratch("shards");
    let f = write(&d, "slow.toml", SLOW);
    let want = reference(&d, &f);
    let one = d.join("one-thread");
    let o = sweep(&f, &one, &["--threads", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&one), want, "thread count changed the results");
    let mut dirs = Vec::new();
    for i in 0..3 {
        let dir = d.join(format!("shard-{i}"));
        let o = sweep(&f, &dir, &["--shard", &format!("{i}/3")]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(results(&dir).lines().count() - 1, 8);
        dirs.push(dir);
    }
    // A missing shard is named.
    let o = run(&[
        "merge",
        dirs[0].to_str().unwrap(),
        dirs[2].to_str().unwrap(),
        "--out",
        d.join("bad").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("miss 8 of the 24 points: 1, 4, 7"),
        "{}",
        stderr(&o)
    );
    let merged = d.join("merged");
    let mut args = vec!["merge".to_string()];
    args.extend(dirs.iter().map(|p| p.display().to_string()));
    args.extend([
        "--out".to_string(),
        merged.display().to_string(),
        "--quiet".to_string(),
    ]);
    let o = rcons().args(&args).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&merged), want);
    assert_eq!(
        std::fs::read_to_string(merged.join("sweep.json")).unwrap(),
        std::fs::read_to_string(d.join("reference/sweep.json")).unwrap()
    );
    // Shards of another sweep are refused.
    let other = write(&d, "other.toml", &SLOW.replace("seed = 7", "seed = 8"));
    let o = sweep(&other, &d.join("other-0"), &["--shard", "0/3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&[
        "merge",
        d.join("other-0").to_str().unwrap(),
        dirs[1].to_str().unwrap(),
        dirs[2].to_str().unwrap(),
        "--out",
        d.join("mixed").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("different sweep"), "{}", stderr(&o));
}

#[test]
fn axis_values_survive_sweep_json_exactly() {
    // 0.05 + 0.45·i/27 has values like 0.11666666666666668 whose decimal
    // form must be read back from sweep.json to the same bits, or resuming
    // and merging would refuse the sweep's own folders.
    let d = scratch("roundtrip");
    let text = FAST.replace("[0.1, 0.2, 0.3]", "{ from = 0.05, to = 0.5, steps = 28 }");
    let f = write(&d, "fine.toml", &text);
    let want = reference(&d, &f);
    let mut dirs = Vec::new();
    for i in 0..2 {
        let dir = d.join(format!("shard-{i}"));
        let o = sweep(&f, &dir, &["--shard", &format!("{i}/2")]);
        assert!(o.status.success(), "{}", stderr(&o));
        // A rerun on the finished shard is accepted (same definition).
        let o = sweep(&f, &dir, &["--shard", &format!("{i}/2")]);
        assert!(o.status.success(), "{}", stderr(&o));
        dirs.push(dir.display().to_string());
    }
    let merged = d.join("merged");
    let o = run(&[
        "merge",
        &dirs[0],
        &dirs[1],
        "--out",
        merged.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&merged), want);
}

#[test]
fn slurm_array_variables_choose_the_shard() {
    let d = scratch("slurm");
    let f = write(&d, "fast.toml", FAST);
    let out = d.join("task");
    let o = rcons()
        .args([
            "sweep",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .env("SLURM_ARRAY_TASK_ID", "5")
        .env("SLURM_ARRAY_TASK_MIN", "4")
        .env("SLURM_ARRAY_TASK_COUNT", "4")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let desc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(desc["shard"]["index"], 1);
    assert_eq!(desc["shard"]["count"], 4);
    let points: Vec<usize> = results(&out)
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(points, vec![1, 5, 9, 13, 17, 21, 25]);
}

#[test]
fn foreign_corrupted_and_different_folders_are_refused() {
    let d = scratch("refuse");
    let f = write(&d, "fast.toml", FAST);
    // Foreign: files but no sweep.json.
    let foreign = d.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("results.csv"), "a,b\n1,2\n").unwrap();
    let o = sweep(&f, &foreign, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an rcons sweep"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(foreign.join("results.csv")).unwrap(),
        "a,b\n1,2\n"
    );
    // A finished folder, then its results corrupted in three ways.
    let good = d.join("good");
    assert!(sweep(&f, &good, &[]).status.success());
    let text = results(&good);
    let lines: Vec<String> = text.lines().map(String::from).collect();
    for (what, edit, needle) in [
        (
            "axis values",
            lines[3].replacen(",0,0.3,", ",0,0.2,", 1),
            "axis values",
        ),
        ("garbage", "hello world".to_string(), "fields"),
        ("out of range", lines[3].replacen("2,", "99,", 1), "out of range"),
        // A cell corrupted inside a well-formed row: NaN where ρ stands, a
        // boolean that is not one, an unknown status.
        (
            "nan cell",
            {
                let mut f: Vec<String> = lines[3].split(',').map(String::from).collect();
                let k = lines[0].split(',').position(|c| c == "spectral_radius").unwrap();
                f[k] = "NaN".into();
                f.join(",")
            },
            "spectral_radius",
        ),
        (
            "bool cell",
            {
                let mut f: Vec<String> = lines[3].split(',').map(String::from).collect();
                let k = lines[0]
                    .split(',')
                    .position(|c| c == "mean_square_stable")
                    .unwrap();
                f[k] = "maybe".into();
                f.join(",")
            },
            "mean_square_stable",
        ),
        (
            "status cell",
            {
                let mut f: Vec<String> = lines[3].split(',').map(String::from).collect();
                let last = f.len() - 1;
                f[last] = "fine".into();
                f.join(",")
            },
            "status",
        ),
    ] {
        let dir = d.join(format!("corrupt-{}", what.replace(' ', "-")));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(good.join("sweep.json"), dir.join("sweep.json")).unwrap();
        let mut l = lines.clone();
        l[3] = edit;
        std::fs::write(dir.join("results.csv"), l.join("\n") + "\n").unwrap();
        let o = sweep(&f, &dir, &[]);
        assert_eq!(o.status.code(), Some(2), "{what}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("line 4") && stderr(&o).contains(needle),
            "{what}: {}",
            stderr(&o)
        );
    }
    // merge refuses the NaN-corrupted folder too, naming file and line.
    let o = run(&[
        "merge",
        d.join("corrupt-nan-cell").to_str().unwrap(),
        "--out",
        d.join("merged-nan").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("results.csv line 4") && stderr(&o).contains("spectral_radius"),
        "{}",
        stderr(&o)
    );
    // Duplicated row.
    let dup = d.join("dup");
    std::fs::create_dir_all(&dup).unwrap();
    std::fs::copy(good.join("sweep.json"), dup.join("sweep.json")).unwrap();
    std::fs::write(
        dup.join("results.csv"),
        format!("{}\n{}\n{}\n", lines[0], lines[1], lines[1]),
    )
    .unwrap();
    let o = sweep(&f, &dup, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("appears twice"), "{}", stderr(&o));
    // A changed definition on the finished folder.
    let changed = write(
        &d,
        "changed.toml",
        &FAST.replace("[0.1, 0.2, 0.3]", "[0.1, 0.2, 0.35]"),
    );
    let o = sweep(&changed, &good, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("different sweep"), "{}", stderr(&o));
    let o = sweep(&f, &good, &["--shard", "1/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("holds shard 0/1"), "{}", stderr(&o));
    assert_eq!(results(&good), text, "a refused run must not touch the folder");
}

#[test]
fn bad_sweep_definitions_and_shards_exit_2_naming_them() {
    let d = scratch("bad");
    let cases: Vec<(String, &str)> = vec![
        (
            FAST.replace("\"protocol.alpha\"", "\"protocol.alfa\""),
            "protocol.alfa",
        ),
        (
            FAST.replace(
                "\"protocol.alpha\" = [0.1, 0.2, 0.3]",
                "\"graph.family\" = [1, 2]",
            ),
            "graph.family",
        ),
        (FAST.replace("steps = 9", "steps = 0"), "at least 1 step"),
        (FAST.replace("[0.1, 0.2, 0.3]", "[]"), "empty"),
        (FAST.replace("[0.1, 0.2, 0.3]", "[0.1, \"x\"]"), "protocol.alpha"),
        (FAST.replace("[0.1, 0.2, 0.3]", "[0.1, -0.2]"), "protocol.alpha"),
        (
            FAST.replace(
                "\"protocol.alpha\" = [0.1, 0.2, 0.3]",
                "\"graph.agents\" = [6, 7.5]",
            ),
            "not an integer",
        ),
        (
            FAST.replace(
                "\"protocol.alpha\" = [0.1, 0.2, 0.3]",
                "\"graph.agents\" = [6, 1]",
            ),
            "graph.agents",
        ),
        (
            FAST.replace("[sweep]", "[sweep]\nmonte_carlo = \"yes\""),
            "sweep.monte_carlo",
        ),
        (FAST.replace("[sweep]", "[sweep]\nrepeat = true"), "sweep.repeat"),
        (
            FAST.split("[sweep]").next().unwrap().to_string(),
            "no [sweep] section",
        ),
        (
            FAST.replace("family = \"cycle\"", "family = \"cycel\""),
            "graph.family",
        ),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let f = write(&d, &format!("bad-{i}.toml"), text);
        let o = sweep(&f, &d.join(format!("out-{i}")), &[]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains(needle), "case {i}: missing {needle} in {err}");
        assert!(
            !err.contains("panicked") && err.lines().count() <= 8,
            "case {i}: {err}"
        );
    }
    let f = write(&d, "fast.toml", FAST);
    for (spec, needle) in [
        ("3/3", "0 ≤ i < n"),
        ("a/b", "not a shard"),
        ("1", "not a shard"),
        ("0/0", "0 ≤ i < n"),
    ] {
        let o = sweep(&f, &d.join("shard"), &["--shard", spec]);
        assert_eq!(o.status.code(), Some(2), "{spec}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("--shard") && stderr(&o).contains(needle),
            "{spec}: {}",
            stderr(&o)
        );
    }
    // An --out that is a file.
    let file_out = write(&d, "not-a-folder", "x");
    let o = sweep(&f, &file_out, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("not-a-folder"), "{}", stderr(&o));
    let o = rcons()
        .args([
            "sweep",
            f.to_str().unwrap(),
            "--out",
            d.join("slurm").to_str().unwrap(),
        ])
        .env("SLURM_ARRAY_TASK_ID", "x")
        .env("SLURM_ARRAY_TASK_COUNT", "4")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("SLURM_ARRAY_TASK_ID"), "{}", stderr(&o));
}

#[test]
fn a_gain_axis_sweeps_the_mare_and_the_exact_optimal_design() {
    // 884 points, half of them optimised on the sweep's worker threads
    // (each optimisation once waited for a pool of its own there, running
    // other points meanwhile, nested until the stack overflowed).
    let dir = scratch("gain-axis");
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/sweeps/design-map.toml");
    let out = dir.join("map");
    let o = sweep(&file, &out, &["--threads", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = results(&out);
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let g = header
        .iter()
        .position(|h| *h == "protocol.gain")
        .expect("gain column");
    let c = header.iter().position(|h| *h == "certified").unwrap();
    let s = header.iter().position(|h| *h == "critical_sigma2_max").unwrap();
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 26 * 17 * 2);
    for pair in rows.chunks(2) {
        assert_eq!((pair[0][g], pair[1][g]), ("mare", "exact-optimal"));
        // The theorems certify no gain but the MARE's (without noise there
        // is nothing to optimise, and the MARE gain is kept).
        if pair[1][1] != "0" {
            assert_eq!(pair[1][c], "false", "{pair:?}");
        }
        // The optimised gain tolerates at least the MARE gain's variance.
        if let (Ok(m), Ok(o)) = (pair[0][s].parse::<f64>(), pair[1][s].parse::<f64>()) {
            assert!(o >= m * (1.0 - 1e-6), "{pair:?}");
        }
    }
    assert!(out.join("stability_map.png").exists());
    // A word outside the set is refused with the axis named.
    let bad = write(
        &dir,
        "bad.toml",
        &std::fs::read_to_string(&file)
            .unwrap()
            .replace("[\"mare\", \"exact-optimal\"]", "[\"mare\", \"best\"]"),
    );
    let o = sweep(&bad, &dir.join("bad"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("protocol.gain") && stderr(&o).contains("best"),
        "{}",
        stderr(&o)
    );
}
