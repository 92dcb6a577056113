//! `rcons simulate`: runs the library's Monte Carlo, writes the files of
//! [`robust_consensus::simulation::output`] and the figures of [`crate::plot`].

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use robust_consensus::scenario::{InitialState, Scenario};
use robust_consensus::simulation::output::{self, Summary};
use robust_consensus::simulation::plan::{self, Overrides};
use robust_consensus::simulation::{NoiseSampling, Simulator};

use crate::{Failure, bad_input};

/// Options of `rcons simulate` beyond the scenario.
pub struct Args {
    pub runs: Option<usize>,
    pub steps: Option<usize>,
    pub seed: Option<u64>,
    pub threads: Option<usize>,
    pub out: PathBuf,
    pub json: bool,
    pub quiet: bool,
    pub save_runs: usize,
    pub per_link_noise: bool,
    pub no_exact: bool,
}

fn internal(e: impl std::fmt::Display) -> Failure {
    Failure {
        status: 1,
        message: e.to_string(),
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Failure + '_ {
    move |e| internal(format!("cannot write {}: {e}", path.display()))
}

/// The files `rcons simulate` writes into `--out`.
const OUT_FILES: [&str; 7] = [
    "mean_square.csv",
    "mean_relative.csv",
    "summary.json",
    "trajectories.svg",
    "trajectories.png",
    "mean_square.svg",
    "mean_square.png",
];

pub fn run(scenario: Scenario, args: Args) -> Result<(), Failure> {
    let started = Instant::now();
    let sampling = if args.per_link_noise {
        NoiseSampling::PerLink
    } else {
        NoiseSampling::Aggregated
    };
    let overrides = Overrides {
        runs: args.runs,
        steps: args.steps,
        seed: args.seed,
        threads: args.threads,
        save_runs: args.save_runs,
        sampling,
    };
    overrides.check().map_err(|e| bad_input(format!("--{e}")))?;
    let extra = (args.save_runs > 0).then_some("runs.csv");
    let files: Vec<&str> = OUT_FILES.iter().copied().chain(extra).collect();
    crate::check_out(&args.out, &files)?;
    let (analysis, design) = if args.no_exact {
        robust_consensus::analysis::analyze_with(
            &scenario,
            robust_consensus::analysis::AnalyzeOptions {
                exact: false,
                ..Default::default()
            },
        )
    } else {
        plan::prepare(&scenario)
    }
    .map_err(bad_input)?;
    let sim = Simulator::new(&scenario, &design, sampling);
    let opts = overrides.options(&scenario);
    // Memory before any work.
    let threads = overrides.thread_count();
    plan::check_memory(&scenario, &opts, threads, "--save-runs").map_err(bad_input)?;
    std::fs::create_dir_all(&args.out).map_err(|e| {
        bad_input(format!(
            "--out {}: cannot create the folder: {e}",
            args.out.display()
        ))
    })?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(internal)?;
    let bar = if !args.quiet && std::io::stderr().is_terminal() {
        let b = ProgressBar::new(opts.runs as u64);
        b.set_style(
            ProgressStyle::with_template("{spinner} runs {pos}/{len} [{bar:40}] {per_sec} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let result = pool.install(|| {
        sim.run(&opts, &|done| {
            if let Some(b) = &bar {
                b.set_position(done as u64);
            }
        })
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    // The estimate above was too low for what the process may use now.
    let result = result.map_err(|e| {
        bad_input(format!(
            "{} runs on {} agents: {e}",
            opts.runs,
            scenario.graph.agents()
        ))
    })?;

    let (agents, n) = (scenario.graph.agents(), scenario.agent.states());
    let mut notes = Vec::new();
    let noisy = scenario.channels.has_link_noise() || scenario.channels.has_input_noise();
    if noisy {
        notes.push(
            "multiplicative noise makes ‖ξ(k)‖² heavy-tailed: the plain std_error is optimistic; read interval_low/interval_high (batch means over groups of runs)"
                .to_string(),
        );
    }
    if opts.relative_stride > 1 {
        notes.push(format!(
            "mean_relative.csv records every {}th step (N·n·(T+1) exceeds {} values)",
            opts.relative_stride,
            output::RELATIVE_VALUES_LIMIT
        ));
    }
    if sim.sampling_applies() && sampling == NoiseSampling::PerLink {
        notes.push("Gaussian link noise drawn per link (--per-link-noise)".into());
    }
    // The exact D(k) overlay, where it is cheap.
    let exact_report = analysis.exact.as_ref().filter(|e| !e.skipped);
    let exact = if args.no_exact {
        notes.push("exact D(k) not computed: --no-exact".into());
        None
    } else {
        plan::exact_mean_square(&scenario, &design, analysis.exact.as_ref(), &opts)
            .map_err(|note| notes.push(note))
            .ok()
    };
    let mut files = Vec::new();
    let p = args.out.join("mean_square.csv");
    let mode_names: Vec<String> = scenario
        .markov
        .as_ref()
        .map(|m| m.modes.iter().map(|x| x.name.clone()).collect())
        .unwrap_or_default();
    output::write_mean_square(&p, &result, exact.as_deref(), &mode_names).map_err(io(&p))?;
    files.push(p);
    let p = args.out.join("mean_relative.csv");
    output::write_mean_relative(&p, &result, agents, n).map_err(io(&p))?;
    files.push(p);
    if opts.save_runs > 0 {
        let p = args.out.join("runs.csv");
        output::write_runs(&p, &result, agents, n).map_err(io(&p))?;
        files.push(p);
    }
    files.extend(
        crate::plot::figures(&args.out, &result, agents, n, exact.as_deref(), &mode_names)
            .map_err(internal)?,
    );
    if agents - 1 > crate::plot::MAX_AGENT_LINES {
        notes.push(format!(
            "trajectories figure shows {} of the {} followers' lines",
            crate::plot::MAX_AGENT_LINES,
            agents - 1
        ));
    }
    let summary_path = args.out.join("summary.json");
    files.push(summary_path.clone());
    let t = opts.steps;
    let (x0, x0_scale) = match &opts.x0 {
        InitialState::Given(_) => ("given".to_string(), None),
        InitialState::Random { scale } => ("random".to_string(), Some(*scale)),
    };
    let summary = Summary {
        scenario: &analysis,
        runs: opts.runs,
        steps: t,
        seed: opts.seed,
        x0,
        x0_scale,
        noise_sampling: sim.kernel_name(),
        threads,
        diverged_runs: result.diverged.len(),
        first_divergence_step: result.diverged.iter().map(|d| d.step).min(),
        diverged: result.diverged.iter().take(100).copied().collect(),
        statistics_over: if result.diverged.is_empty() {
            format!("all {} runs at every step", opts.runs)
        } else {
            format!(
                "the runs alive at each step (column runs of mean_square.csv): {} of {} runs diverged and count only before their divergence step",
                result.diverged.len(),
                opts.runs
            )
        },
        mean_square_initial: result.mean_square[0],
        mean_square_final: result.mean_square[t],
        mean_square_final_interval: result.interval[t],
        mean_square_final_std_error: result.std_error[t],
        null_reasons: output::null_reasons(
            result.mean_square[t],
            result.interval[t],
            result.std_error[t],
            opts.runs,
        ),
        decay_rate: result.decay_rate,
        decay_window: result.decay_window,
        exact_spectral_radius: match &analysis.switching {
            Some(sw) if sw.skipped.is_none() => Some(sw.rho),
            _ => exact_report.and_then(|e| e.spectral_radius),
        },
        largest_run_share: result.largest_share,
        notes,
        relative_stride: opts.relative_stride,
        wall_seconds: result.wall_seconds,
        total_seconds: started.elapsed().as_secs_f64(),
        links: sim.links(),
        link_updates: result.link_updates,
        link_updates_per_second: result.link_updates / result.wall_seconds.max(1e-12),
        files: files.iter().map(|p| p.display().to_string()).collect(),
        mode_occupancy: scenario.markov.as_ref().map(|m| output::ModeOccupancy {
            modes: mode_names.clone(),
            per_step: result.mode_occupancy.clone(),
            stationary: m.stationary(),
        }),
    };
    let text = serde_json::to_string_pretty(&summary).map_err(internal)?;
    std::fs::write(&summary_path, format!("{text}\n")).map_err(io(&summary_path))?;
    if args.json {
        println!("{text}");
    } else if !args.quiet {
        println!("{}", crate::report::simulation(&summary));
    }
    Ok(())
}
