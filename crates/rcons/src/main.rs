//! `rcons`: the command-line front end of robust-consensus. It parses
//! arguments, calls the library and prints; all numerics live in the library.
//!
//! Exit status: 0 on success (also when consensus is not guaranteed: that is
//! a result), 2 on bad input (arguments, scenario files), 1 on an internal
//! failure, 130 when a sweep was stopped by Ctrl-C (rerun it to resume).

mod plot;
mod report;
mod simulate;
mod sweep;
mod sweep_common;
#[cfg(feature = "mpi")]
mod sweep_mpi;
mod sweep_plot;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
use robust_consensus::exact::{BestAlphaPolicy, ExactOptions};
use robust_consensus::scenario::{GainRule, Objective, PAPER_EXAMPLE, Scenario, riccati_problem};

/// Mean-square consensus of multi-agent systems over stochastic uncertain
/// channels (Li & Chen): analysis of the paper's Theorems 1–3 and MARE
/// protocol design.
#[derive(Parser)]
#[command(name = "rcons", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Analyse a scenario: agents, graph spectrum, channels, the designed
    /// protocol (α, δ̆, P, K) and the paper's sufficient condition with its
    /// margins.
    Analyze {
        /// Scenario file (TOML). Without it, the paper's Section 6 example.
        file: Option<PathBuf>,
        /// Print one JSON object on stdout instead of the report.
        #[arg(long)]
        json: bool,
        /// Skip the exact mean-square analysis.
        #[arg(long)]
        no_exact: bool,
        /// Compute best_alpha even for large networks (by default only up
        /// to 12 agents).
        #[arg(long)]
        best_alpha: bool,
        /// Write the certificate of the exact verdict (X, or the Perron
        /// weights, with the operator's parameters) as JSON to FILE, for
        /// `rcons verify`; forms it at any size (it costs O(((N−1)n)³)).
        #[arg(long, value_name = "FILE")]
        certificate: Option<PathBuf>,
        /// A Markov-switching network: the critical value of the transition
        /// probability from mode I to mode J (1-based, I ≠ J), the row kept
        /// stochastic by its diagonal, by bisection with a verified bracket.
        #[arg(long, value_name = "I,J")]
        critical_transition: Option<String>,
    },
    /// Design the exact-optimal gain (`gain = "exact-optimal"` whatever the
    /// file says) and print it beside the MARE gain: K, s*, ρ, critical
    /// σ²_max, critical delivery, the theorem's certified σ²_max for the
    /// MARE gain, and the robustness gained.
    Design {
        /// Scenario file (TOML). Without it, the paper's Section 6 example.
        file: Option<PathBuf>,
        /// What to optimise: critical-scale (default, or the file's
        /// `protocol.objective`), decay, delivery.
        #[arg(long, value_name = "OBJECTIVE")]
        objective: Option<String>,
        /// Print one JSON object on stdout instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Check a certificate written by `rcons analyze --certificate`:
    /// evaluates T on X (or M(1) on w) from the operator's parameters in the
    /// file, with the rounding error bounded, independently of how it was
    /// found. Exit 0 when it holds, 1 when it does not, 2 on a malformed file.
    Verify {
        /// Certificate file (JSON).
        file: PathBuf,
        /// Print the result as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Solve one modified algebraic Riccati equation
    /// P = AᵀPA + Q − γ·AᵀPB(BᵀPB + R)⁻¹BᵀPA from a TOML file with keys A, B,
    /// Q, optional R (default 0) and gamma (default 1) or delta (γ = 1 − δ²).
    Riccati {
        /// Problem file (TOML).
        file: PathBuf,
        /// Print one JSON object (P, K, residual, iterations) on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo simulation of the protocol over the scenario's channel
    /// models: mean-square disagreement D(k) with intervals, averaged relative
    /// states (the paper's Fig. 5), CSV files, figures and a JSON summary in
    /// the output folder.
    Simulate {
        /// Scenario file (TOML). Without it, the paper's Section 6 example
        /// (1000 runs from the paper's initial states).
        file: Option<PathBuf>,
        /// Number of runs (overrides simulation.runs).
        #[arg(long)]
        runs: Option<usize>,
        /// Steps per run (overrides simulation.steps).
        #[arg(long)]
        steps: Option<usize>,
        /// Seed (overrides simulation.seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Output folder.
        #[arg(long, default_value = "rcons-out")]
        out: PathBuf,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// No progress bar, no report.
        #[arg(long)]
        quiet: bool,
        /// Write the full sample paths of the first K runs to runs.csv.
        #[arg(long, value_name = "K", default_value_t = 0)]
        save_runs: usize,
        /// Draw Gaussian link noise per link instead of one aggregated normal
        /// per agent (same law, slower).
        #[arg(long)]
        per_link_noise: bool,
        /// Skip the exact analysis, and with it the exact D(k) column and
        /// overlay (on a few thousand agents the exact analysis can take far
        /// longer than the runs; the Monte Carlo files are the same).
        #[arg(long)]
        no_exact: bool,
    },
    /// Parameter sweep: every point of the grid of the file's [sweep]
    /// section, analysed (theorem, exact ρ and s*) and optionally simulated,
    /// into DIR/results.csv (resumable: rerun to continue), with figures.
    Sweep {
        /// Scenario file with a [sweep] section.
        file: PathBuf,
        /// Output folder (one per shard).
        #[arg(long, default_value = "rcons-sweep")]
        out: PathBuf,
        /// Run only the points p with p mod n = i (default: from
        /// SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT when set, else all).
        #[arg(long, value_name = "i/n")]
        shard: Option<String>,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// No progress, no closing lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Merge the folders of a sweep's shards into the results.csv a single
    /// run gives (refuses different sweeps and missing points).
    Merge {
        /// Shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// No closing lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Print a built-in scenario file.
    Example {
        /// Which example: `paper` (the paper's Section 6).
        #[arg(value_parser = ["paper"])]
        name: String,
    },
}

/// An error with its exit status.
#[derive(Debug)]
pub(crate) struct Failure {
    pub(crate) status: u8,
    pub(crate) message: String,
}

pub(crate) fn bad_input(e: impl std::fmt::Display) -> Failure {
    Failure {
        status: 2,
        message: e.to_string(),
    }
}

fn main() -> ExitCode {
    default_sigpipe();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            if f.status == 130 {
                // Interrupted on request: not an error, a way to resume.
                eprintln!("{}", f.message.trim_end());
            } else if !f.message.is_empty() {
                eprintln!("error: {}", compact_numbers(f.message.trim_end()));
            }
            ExitCode::from(f.status)
        }
    }
}

/// A closed pipe ends the process quietly, as it ends `cat` or `grep`
/// (`rcons analyze --json | head`): Rust ignores SIGPIPE, so `println!`
/// would panic on the write error instead.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread starts; restores the
    // default disposition of one signal.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Rewrites every number of more than 12 digits in a message (a huge
/// value echoed back, a 150-digit eigenvalue) with 6 significant digits.
fn compact_numbers(msg: &str) -> String {
    let mut out = String::with_capacity(msg.len());
    let chars: Vec<char> = msg.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        if chars[i].is_ascii_digit() {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            let digits = chars[start..i].iter().filter(|c| c.is_ascii_digit()).count();
            // An exponent belongs to the number: `1.2345678901234e-1`.
            if i < chars.len() && chars[i] == 'e' {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '-' || chars[j] == '+') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    while j < chars.len() && chars[j].is_ascii_digit() {
                        j += 1;
                    }
                    i = j;
                }
            }
            let token: String = chars[start..i].iter().collect();
            match token.parse::<f64>() {
                Ok(v) if digits > 12 => out.push_str(&format!("{v:.6e}")),
                _ => out.push_str(&token),
            }
        } else {
            out.push(chars[i]);
            i += 1;
        }
    }
    out
}

/// Prints `v` as pretty JSON on stdout (`--json`).
fn print_json(v: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(v).map_err(|e| Failure {
        status: 1,
        message: e.to_string(),
    })?;
    println!("{text}");
    Ok(())
}

/// Refuses an output folder that cannot take the `files`, before any
/// work: a file where the folder should be, a folder where a file should
/// be, a folder that cannot be written. Creates the folder.
pub(crate) fn check_out(out: &Path, files: &[&str]) -> Result<(), Failure> {
    if out.exists() && !out.is_dir() {
        return Err(bad_input(format!(
            "--out {}: is a file, not a folder",
            out.display()
        )));
    }
    std::fs::create_dir_all(out)
        .map_err(|e| bad_input(format!("--out {}: cannot create the folder: {e}", out.display())))?;
    for name in files {
        let p = out.join(name);
        if p.is_dir() {
            return Err(bad_input(format!(
                "--out {}: {name} would be written there, but {} is a folder",
                out.display(),
                p.display()
            )));
        }
    }
    let probe = out.join(format!(".rcons-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| {
        bad_input(format!(
            "--out {}: the folder is not writable: {e}",
            out.display()
        ))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Refuses an output file that cannot be written (a directory, a missing
/// folder), before any work.
fn check_writable(path: &Path) -> Result<(), Failure> {
    if path.is_dir() {
        return Err(bad_input(format!(
            "{} is a directory, not a file",
            path.display()
        )));
    }
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(bad_input(format!(
            "{}: the folder {} does not exist",
            path.display(),
            parent.display()
        )));
    }
    Ok(())
}

fn read_text(path: &Path) -> Result<String, Failure> {
    let bytes = std::fs::read(path).map_err(|e| bad_input(format!("cannot read {}: {e}", path.display())))?;
    String::from_utf8(bytes).map_err(|e| {
        bad_input(format!(
            "{} is not UTF-8 text (byte {} is invalid)",
            path.display(),
            e.utf8_error().valid_up_to()
        ))
    })
}

/// The scenario of a file, or the paper's example; and its description.
fn load(file: Option<&Path>) -> Result<(Scenario, String), Failure> {
    Ok(match file {
        Some(path) => (
            Scenario::from_file(path).map_err(|e| bad_input(format!("{}: {e}", path.display())))?,
            path.display().to_string(),
        ),
        None => (
            Scenario::paper(),
            "built-in paper example (rcons example paper)".to_string(),
        ),
    })
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Analyze {
            file,
            json,
            no_exact,
            best_alpha,
            certificate,
            critical_transition,
        } => {
            let (scenario, source) = load(file.as_deref())?;
            let critical = match critical_transition.as_deref() {
                None => None,
                Some(text) => {
                    let bad = || {
                        bad_input(format!(
                            "--critical-transition {text}: expected two mode numbers I,J (1-based), e.g. 1,2"
                        ))
                    };
                    let (i, j) = text.split_once(',').ok_or_else(bad)?;
                    let (i, j) = (
                        i.trim().parse::<usize>().map_err(|_| bad())?,
                        j.trim().parse::<usize>().map_err(|_| bad())?,
                    );
                    if scenario.markov.is_none() {
                        return Err(bad_input(
                            "--critical-transition needs a Markov-switching scenario ([markov] section)",
                        ));
                    }
                    if no_exact {
                        return Err(bad_input(
                            "--critical-transition needs the exact analysis (drop --no-exact)",
                        ));
                    }
                    Some((i, j))
                }
            };
            if certificate.is_some() && no_exact {
                return Err(bad_input(
                    "--certificate needs the exact analysis (drop --no-exact)",
                ));
            }
            if let Some(path) = &certificate {
                check_writable(path)?;
            }
            let opts = AnalyzeOptions {
                exact: !no_exact,
                exact_options: ExactOptions {
                    best_alpha: if best_alpha {
                        BestAlphaPolicy::Always
                    } else {
                        BestAlphaPolicy::Auto
                    },
                    certificate: certificate.is_some(),
                    ..ExactOptions::default()
                },
            };
            let (mut analysis, design) = analyze_with(&scenario, opts).map_err(bad_input)?;
            if let (Some((i, j)), Some(sw)) = (critical, analysis.switching.as_mut()) {
                let ct = robust_consensus::exact::switching::critical_transition(
                    &scenario,
                    design.alpha,
                    &design.k,
                    i,
                    j,
                )
                .map_err(|e| bad_input(format!("--critical-transition: {e}")))?;
                sw.critical_transition = Some(ct);
            }
            if let Some(path) = &certificate {
                // The switching network's file, or the single network's;
                // where there is none, why.
                let text = if let Some(sw) = &analysis.switching {
                    match &sw.certificate_file {
                        Some(file) => Ok(serde_json::to_string(file)),
                        None => Err(match (&sw.skipped, &sw.certificate) {
                            (Some(why), _) => why.clone(),
                            (None, Some(v)) => v.statement.clone(),
                            (None, None) => "the verdict is undecided".into(),
                        }),
                    }
                } else {
                    let exact = analysis.exact.as_ref();
                    match exact.and_then(|e| e.certificate_file.as_ref()) {
                        Some(file) => Ok(serde_json::to_string(file)),
                        None => Err(match exact {
                            Some(e) if e.skipped => e.reason.clone().unwrap_or_default(),
                            Some(e) => e
                                .certificate
                                .as_ref()
                                .map_or("no verdict".to_string(), |c| c.statement.clone()),
                            None => "no exact analysis".into(),
                        }),
                    }
                };
                let text = text
                    .map_err(|why| Failure {
                        status: 1,
                        message: format!("no certificate to write to {}: {why}", path.display()),
                    })?
                    .map_err(|e| Failure {
                        status: 1,
                        message: e.to_string(),
                    })?;
                std::fs::write(path, text)
                    .map_err(|e| bad_input(format!("cannot write {}: {e}", path.display())))?;
            }
            if json {
                print_json(&analysis)?;
            } else {
                print!("{}", report::analysis(&analysis, &source));
            }
        }
        Command::Design {
            file,
            objective,
            json,
        } => {
            let (scenario, source) = load(file.as_deref())?;
            scenario
                .without_switching("the exact-optimal design")
                .map_err(|e| bad_input(e.to_string()))?;
            let objective = match objective.as_deref() {
                None => match scenario.protocol.gain {
                    GainRule::ExactOptimal(o) => o,
                    _ => Objective::CriticalScale,
                },
                Some(name) => Objective::from_name(name).ok_or_else(|| {
                    bad_input(format!(
                        "--objective {name}: expected critical-scale, decay or delivery"
                    ))
                })?,
            };
            let cmp = robust_consensus::design::compare(&scenario, objective).map_err(bad_input)?;
            if json {
                print_json(&cmp)?;
            } else {
                print!(
                    "{}",
                    report::design(
                        &cmp.optimal_gain,
                        &cmp.mare,
                        cmp.mare_certified_sigma2_max,
                        &source
                    )
                );
            }
        }
        Command::Sweep {
            file,
            out,
            shard,
            threads,
            quiet,
        } => {
            let args = sweep_common::Args {
                file,
                out,
                shard,
                threads,
                quiet,
            };
            #[cfg(feature = "mpi")]
            if sweep_mpi::launched() {
                return sweep_mpi::run(args);
            }
            sweep::run(args)?
        }
        Command::Merge { dirs, out, quiet } => sweep::merge(&dirs, &out, quiet)?,
        Command::Riccati { file, json } => {
            let text = read_text(&file)?;
            let mare = riccati_problem(&text).map_err(|e| bad_input(format!("{}: {e}", file.display())))?;
            let sol = mare
                .solve()
                .map_err(|e| bad_input(format!("{}: {e}", file.display())))?;
            if json {
                let out = serde_json::json!({
                    "gamma": mare.gamma(),
                    "P": robust_consensus::linalg::to_rows(sol.p.as_ref()),
                    "K": robust_consensus::linalg::to_rows(sol.k.as_ref()),
                    "residual": sol.residual,
                    "residual_max": sol.residual_max,
                    "iterations": sol.iterations,
                });
                println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
            } else {
                print!("{}", report::riccati(&sol, mare.gamma()));
            }
        }
        Command::Simulate {
            file,
            runs,
            steps,
            seed,
            threads,
            out,
            json,
            quiet,
            save_runs,
            per_link_noise,
            no_exact,
        } => {
            let scenario = load(file.as_deref())?.0;
            simulate::run(
                scenario,
                simulate::Args {
                    runs,
                    steps,
                    seed,
                    threads,
                    out,
                    json,
                    quiet,
                    save_runs,
                    per_link_noise,
                    no_exact,
                },
            )?;
        }
        Command::Verify { file, json } => {
            let text = read_text(&file)?;
            let malformed = |e: &dyn std::fmt::Display| bad_input(format!("{}: {e}", file.display()));
            // The format tag tells a switching network's file from a
            // single network's.
            let tag: serde_json::Value = serde_json::from_str(&text).map_err(|e| malformed(&e))?;
            let (single, switching) = (
                robust_consensus::exact::certificate::FORMAT,
                robust_consensus::exact::switching::certificate::SWITCHING_FORMAT,
            );
            let format = tag.get("format").and_then(|f| f.as_str());
            if format != Some(single) && format != Some(switching) {
                // Missing, or whatever JSON value it is (`3`, `"v2"`).
                let given = tag.get("format").map_or("missing".to_string(), |f| f.to_string());
                return Err(malformed(&format!(
                    "format: {given}: expected \"{single}\" or \"{switching}\""
                )));
            }
            let v = if format == Some(switching) {
                let cert: robust_consensus::exact::switching::certificate::SwitchingCertificateFile =
                    serde_json::from_value(tag).map_err(|e| malformed(&e))?;
                robust_consensus::exact::switching::certificate::verify(&cert).map_err(|e| malformed(&e))?
            } else {
                let cert: robust_consensus::exact::certificate::CertificateFile =
                    serde_json::from_value(tag).map_err(|e| malformed(&e))?;
                robust_consensus::exact::certificate::verify(&cert).map_err(|e| malformed(&e))?
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            } else {
                println!(
                    "{}: {} certificate {}",
                    file.display(),
                    v.kind,
                    if v.holds { "holds" } else { "does NOT hold" }
                );
                println!("  {}", v.statement);
            }
            if !v.holds {
                return Err(Failure {
                    status: 1,
                    message: String::new(),
                });
            }
        }
        Command::Example { name } => {
            debug_assert_eq!(name, "paper");
            print!("{PAPER_EXAMPLE}");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::compact_numbers;

    #[test]
    fn long_numbers_are_shortened_with_their_exponent() {
        assert_eq!(
            compact_numbers("residual 1.3488764567890123e-1 found"),
            "residual 1.348876e-1 found"
        );
        assert_eq!(compact_numbers("x = 123456789012345678901"), "x = 1.234568e20");
        assert_eq!(
            compact_numbers("agents = 1000, line 3, 2.5e-3"),
            "agents = 1000, line 3, 2.5e-3"
        );
        assert_eq!(compact_numbers("file s.toml: exists"), "file s.toml: exists");
    }
}
