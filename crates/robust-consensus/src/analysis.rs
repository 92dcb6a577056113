//! The analysis of a scenario: agent and graph facts, the channels'
//! `σ²_max`, the protocol design and the applicable theorem with its
//! margins. [`Analysis`] serialises to the JSON of `rcons analyze --json`.
//!
//! # JSON fields
//!
//! * `agents`: `states`, `inputs`, `eigenvalues` (`re`, `im`),
//!   `mahler_measure`, `topological_entropy`, `stabilizable`.
//! * `graph`: `agents`, `topology`, `links` (directed links), `edges`
//!   (undirected edges; follower edges for leader-follower), `pinned`
//!   (1-based), `lambda_min`, `lambda_max`, `eigenratio`, `spectrum_method`,
//!   `spectrum_error` (why λ is null), `noise_free` (`lhs`, `rhs`, `holds` of
//!   `(1 − λ_min/λ_max)/(1 + λ_min/λ_max) < 1/M(A)`).
//! * `channels`: `coupling`, `sigma2_max` (the theorem's: `ϱ²` for Theorem 3;
//!   the Theorem 1 form for directed graphs), `link_variance_min`/`_max`, `input_variance_max`
//!   (`ϱ²`), `link_noise`, `input_noise`.
//!   `models` (each: `model` and its parameters, `links`, `mean` μ,
//!   `variance` σ² = Var Δ, `white`, `stationary_bad` for Gilbert–Elliott),
//!   `mean` (the common μ, null when the links differ), `white`.
//! * `design`: `alpha` (as applied by the agents), `effective_alpha` (αμ,
//!   what the theorems see), `alpha_rule`, `delta`, `delta_rule`, `Q`, `P`, `K`
//!   (arrays of rows; `K` the gain the agents use), `gain_rule` (`"mare"`,
//!   `"given"`, `"exact-optimal"`), `mare_K` (the MARE gain, when `K` is
//!   another), `mare_residual`, `mare_iterations` (`P` and these null when a
//!   given gain's MARE has no solution: `mare_note`), `gain_note` (for a gain
//!   that is not the MARE's: the theorems certify nothing).
//! * `optimal_gain` (only with `gain = "exact-optimal"`,
//!   [`crate::design::optimal`]): `objective`, `alpha` (kept), `optimal` and
//!   `mare` (each: `K`, `mean_radius`, `spectral_radius`, `critical_scale`,
//!   `critical_sigma2_max`, `critical_delivery` for dropout channels),
//!   `ratio` (robustness gained), `iterations`, `evaluations`,
//!   `local_check` (`holds`, `step`, `probes`, `best_improvement`),
//!   `unbounded` (why the objective has no optimum; the gain is then the
//!   MARE's).
//! * `sufficient`: `theorem` (1, 2, 3 or null), `reason` (why null),
//!   `lhs`, `rhs`, `holds`, `certified`, `delta_interval` (`[√LHS, 1/M(A)]`,
//!   empty when the first is not below the second), `max_sigma2_max`,
//!   `max_sigma2_max_optimal_alpha` (null when unbounded), `max_sigma2_max_remark2`
//!   (`concons1n`; null for Theorem 3 and when unbounded), `margins_note`
//!   (why either is null),
//!   `certified_sigma2_max`, `optimal_alpha`, `remark2_alpha`, `gain_note`
//!   (a gain that is not the MARE's: `certified` is false and
//!   `certified_sigma2_max` null).
//! * `exact`: the exact mean-square analysis ([`crate::exact`]):
//!   `skipped` (with `reason` and `memory_needed_bytes`), `method`
//!   (`"modal"` or `"markov"`), `spectral_radius`, `spectral_radius_bracket`
//!   (verified at both ends: ρ lies in it), `mean_square_stable` (true or
//!   false only with a verified certificate; null: undecided, ρ too close to
//!   1 to verify either way), `mean_radius` (ρ(T₀)), `certificate` (`kind`:
//!   `"lyapunov"`, `"perron"`, `"mean-unstable"` or `"undecided"`;
//!   `statement`, a fact the numbers satisfy; `margin`; `full_check`: null,
//!   or the check of the full certificate in the state space, `holds`,
//!   `kind`, `statement`, `margin`), `critical_scale`,
//!   `critical_scale_bracket` (stable at the lower end, not at the upper),
//!   `critical_scale_note`, `critical_sigma2_max` (s*·σ²_max),
//!   `critical_delivery` (dropout only), `conservatism`, `best_alpha`
//!   (`alpha_min_radius`, `min_radius`, `alpha_max_scale`, `max_scale` with
//!   `max_scale_note` (null when unbounded: no noise),
//!   `min_radius_at_edge` and `max_scale_at_edge`: the optimum is at an end
//!   of the scanned range `[α/30, 30α]`, so the true one may lie beyond,
//!   `remark2_alpha`, `remark2_radius`, `remark2_scale`, `scale_gain`,
//!   `radius_gain`) or `best_alpha_note`, `seconds`. The certificate file of
//!   `rcons analyze --certificate FILE` is documented in
//!   [`crate::exact::certificate`].
//! * `verdict`: one line: the exact answer first, then the theorem's.
//!
//! **Non-finite values.** No number is written as `inf` or `NaN` (serde
//! would write `null` without saying why): an unbounded quantity or one that
//! does not exist is `null`, and its sibling `*_note` or `reason` field says
//! which (`critical_scale_note`, `best_alpha.max_scale_note`,
//! `sufficient.reason`; the margins documented above as "null when
//! unbounded"). `summary.json` and the CSV files follow the same rule
//! ([`crate::simulation::output`]).

use serde::Serialize;

use crate::agent::AgentFacts;
use crate::channel::{ChannelModel, Channels};
use crate::conditions::{Condition, Theorem, noise_free_lhs, theorem1, theorem2, theorem3};
use crate::design::{self, DesignError, DesignReport};
use crate::exact::{Context, ExactOptions, ExactReport, analyze_exact};
use crate::graph::{Spectrum, Topology};
use crate::scenario::{GainRule, Scenario};

/// Graph facts.
#[derive(Debug, Clone, Serialize)]
pub struct GraphReport {
    /// `N`.
    pub agents: usize,
    /// Topology name.
    pub topology: &'static str,
    /// Number of directed links.
    pub links: usize,
    /// Number of undirected edges (followers' edges for leader-follower).
    pub edges: usize,
    /// Pinned followers, 1-based.
    pub pinned: Vec<usize>,
    /// `λ_min`.
    pub lambda_min: Option<f64>,
    /// `λ_max`.
    pub lambda_max: Option<f64>,
    /// `λ_min/λ_max`.
    pub eigenratio: Option<f64>,
    /// `"dense"`, `"circulant"`, `"lanczos"` or `"lanczos-plain"` ([`Spectrum::method`](crate::graph::Spectrum::method)).
    pub spectrum_method: Option<&'static str>,
    /// Why the spectrum is missing.
    pub spectrum_error: Option<String>,
    /// Noise-free consensusability (Remark 2).
    pub noise_free: Option<NoiseFree>,
}

/// `(1 − λ_min/λ_max)/(1 + λ_min/λ_max) < 1/M(A)`.
#[derive(Debug, Clone, Serialize)]
pub struct NoiseFree {
    /// Left-hand side.
    pub lhs: f64,
    /// `1/M(A)`.
    pub rhs: f64,
    /// Whether it holds.
    pub holds: bool,
}

/// Channel facts.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelReport {
    /// `"independent"` or `"reciprocal"`.
    pub coupling: &'static str,
    /// The links' models with their parameters, `mean` (μ), `variance`
    /// (σ² = Var Δ), `white`, and for Gilbert–Elliott `stationary_bad`.
    pub models: Vec<ModelReport>,
    /// The links' common mean gain μ (null when they differ).
    pub mean: Option<f64>,
    /// Whether every link is white in time (no theorem otherwise).
    pub white: bool,
    /// The theorem's `σ²_max` (Theorem 3: `ϱ²`).
    pub sigma2_max: f64,
    /// Smallest `σ_ij²`.
    pub link_variance_min: f64,
    /// Largest `σ_ij²`.
    pub link_variance_max: f64,
    /// `ϱ² = max σ̃_i²`.
    pub input_variance_max: f64,
    /// Any link noise.
    pub link_noise: bool,
    /// Any input noise.
    pub input_noise: bool,
}

/// One channel model in the report: its physical parameters and the
/// equivalent multiplicative form.
#[derive(Debug, Clone, Serialize)]
pub struct ModelReport {
    /// The model and its parameters.
    #[serde(flatten)]
    pub model: ChannelModel,
    /// Number of links with this model.
    pub links: usize,
    /// `μ`.
    pub mean: f64,
    /// `σ² = Var Δ`.
    pub variance: f64,
    /// White in time.
    pub white: bool,
    /// Gilbert–Elliott: stationary probability of the bad state.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stationary_bad: Option<f64>,
}

impl ModelReport {
    /// The models of a set of channels.
    pub fn of(channels: &Channels) -> Vec<ModelReport> {
        channels
            .models()
            .iter()
            .enumerate()
            .map(|(i, m)| ModelReport {
                model: *m,
                links: channels.link_model().iter().filter(|&&x| x as usize == i).count(),
                mean: m.mean(),
                variance: m.variance(),
                white: m.is_white(),
                stationary_bad: m.stationary_bad(),
            })
            .filter(|r| r.links > 0)
            .collect()
    }
}

/// The theorem's verdict and margins.
#[derive(Debug, Clone, Serialize, Default)]
pub struct SufficientReport {
    /// 1, 2, 3 or null.
    pub theorem: Option<u8>,
    /// Why no theorem applies.
    pub reason: Option<String>,
    /// `max f(α, λ)`.
    pub lhs: Option<f64>,
    /// `1/M(A)²`.
    pub rhs: Option<f64>,
    /// LHS < RHS.
    pub holds: Option<bool>,
    /// `LHS ≤ δ̆² < 1/M(A)²`.
    pub certified: Option<bool>,
    /// `[√LHS, 1/M(A)]`.
    pub delta_interval: Option<[f64; 2]>,
    /// Largest σ²_max with α fixed.
    pub max_sigma2_max: Option<f64>,
    /// Largest σ²_max for some α (null: unbounded or no theorem).
    pub max_sigma2_max_optimal_alpha: Option<f64>,
    /// `concons1n`'s bound.
    pub max_sigma2_max_remark2: Option<f64>,
    /// Why `max_sigma2_max_optimal_alpha` or `max_sigma2_max_remark2` is
    /// null while a theorem applies (unbounded, or no Remark 2 for
    /// Theorem 3).
    pub margins_note: Option<String>,
    /// Largest σ²_max this design is certified for.
    pub certified_sigma2_max: Option<f64>,
    /// The optimal α.
    pub optimal_alpha: Option<f64>,
    /// Remark 2's α.
    pub remark2_alpha: Option<f64>,
    /// For a gain that is not the MARE's: the theorems certify nothing
    /// (`certified` false, `certified_sigma2_max` null).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain_note: Option<&'static str>,
}

/// The whole analysis.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// Agent facts.
    pub agents: AgentFacts,
    /// Graph facts.
    pub graph: GraphReport,
    /// Channel facts.
    pub channels: ChannelReport,
    /// The design.
    pub design: DesignReport,
    /// The theorem.
    pub sufficient: SufficientReport,
    /// The exact mean-square analysis (null when not requested).
    pub exact: Option<ExactReport>,
    /// The exact-optimal gain (`gain = "exact-optimal"` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimal_gain: Option<design::optimal::OptimalGain>,
    /// The exact analysis of a Markov-switching network (`[markov]`
    /// only; `exact` is then null: the base network's analysis is not the
    /// switching network's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub switching: Option<crate::exact::switching::SwitchingReport>,
    /// One-line verdict.
    pub verdict: String,
}

/// What [`analyze_with`] computes beyond the theorems.
#[derive(Debug, Clone, Copy)]
pub struct AnalyzeOptions {
    /// Run the exact analysis.
    pub exact: bool,
    /// Its options.
    pub exact_options: ExactOptions,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        AnalyzeOptions {
            exact: true,
            exact_options: ExactOptions::default(),
        }
    }
}

/// The theorem that covers the scenario, or why none does.
pub fn applicable_theorem(topology: Topology, channels: &Channels) -> Result<Theorem, String> {
    let (link, input) = (channels.has_link_noise(), channels.has_input_noise());
    if !channels.is_white() {
        return Err(
            "Gilbert–Elliott (bursty) channels are correlated in time, not white: the paper's theorems do not cover them"
                .into(),
        );
    }
    if channels.common_mean().is_none() {
        return Err(
            "the links have unequal mean gains, so the mean dynamics use a weighted Laplacian: the theorems assume a_ij ∈ {0, 1} (NOTES.md §9)"
                .into(),
        );
    }
    match topology {
        Topology::Directed => {
            Err("the paper's theorems cover undirected and leader-follower graphs, not directed ones".into())
        }
        _ if link && input => {
            Err("link and input noise together are covered by no theorem (NOTES.md §8)".into())
        }
        Topology::Undirected if input => Ok(Theorem::Three),
        Topology::Undirected => Ok(Theorem::One),
        Topology::LeaderFollower if input => {
            Err("Theorem 3 (input channels) covers undirected graphs only".into())
        }
        Topology::LeaderFollower => Ok(Theorem::Two),
    }
}

/// Analyses a scenario (with the exact analysis).
pub fn analyze(s: &Scenario) -> Result<Analysis, DesignError> {
    analyze_with(s, AnalyzeOptions::default()).map(|(a, _)| a)
}

/// Analyses a scenario and returns the design too (for the simulation).
pub fn analyze_with(s: &Scenario, opts: AnalyzeOptions) -> Result<(Analysis, design::Design), DesignError> {
    let agents = s.agent.facts();
    let mahler = agents.mahler_measure;
    let spectrum: Result<Spectrum, String> = s.graph.spectrum().map_err(|e| e.to_string());
    let sigma2_link = s.channels.sigma2_max(&s.graph);
    let theorem = applicable_theorem(s.graph.topology(), &s.channels);
    let condition: Option<Condition> = match (&theorem, &spectrum) {
        (Ok(t), Ok(sp)) => Some(match t {
            Theorem::One => theorem1::condition(sp.lambda_min, sp.lambda_max, sigma2_link, mahler),
            Theorem::Two => theorem2::condition(sp.lambda_min, sp.lambda_max, sigma2_link, mahler),
            Theorem::Three => theorem3::condition(sp.lambda_min, sp.lambda_max, s.channels.rho2(), mahler),
        }),
        _ => None,
    };
    // For α rules without a theorem: a Theorem 1-shaped surrogate.
    let surrogate = spectrum
        .as_ref()
        .map(|sp| {
            condition
                .unwrap_or_else(|| theorem1::condition(sp.lambda_min, sp.lambda_max, sigma2_link, mahler))
        })
        .map_err(Clone::clone);
    // The theorems see the effective α = αμ (μ the common mean gain; the
    // average mean when the links differ, for the surrogate only).
    let lm = s.channels.link_mean();
    let mu = s.channels.common_mean().unwrap_or_else(|| {
        if lm.is_empty() {
            1.0
        } else {
            lm.iter().sum::<f64>() / lm.len() as f64
        }
    });
    let rule = design::choose_alpha(s.protocol.alpha, surrogate.as_ref().map_err(Clone::clone))?;
    // A given α is physical; a rule's α is the effective one.
    let alpha = if rule.1 == "given" {
        rule
    } else {
        (rule.0 / mu, rule.1)
    };
    let delta = design::choose_delta(s.protocol.delta, condition.as_ref(), alpha.0 * mu, mahler);
    let mut design = design::design(s, alpha, delta, mu)?;
    let sigma2_report = if matches!(theorem, Ok(Theorem::Three)) {
        s.channels.rho2()
    } else {
        sigma2_link
    };
    let optimal_gain = match s.protocol.gain {
        GainRule::ExactOptimal(objective) => {
            let o = design::optimal::optimise(s, &design, objective, sigma2_report);
            if o.unbounded.is_none() {
                design.k = crate::linalg::from_rows(&o.optimal.k);
                design.gain_rule = "exact-optimal";
            }
            Some(o)
        }
        _ => None,
    };

    let graph = GraphReport {
        agents: s.graph.agents(),
        topology: s.graph.topology().name(),
        links: s.graph.links().len(),
        edges: s.graph.edges().len(),
        pinned: s.graph.pinned().iter().map(|p| p + 1).collect(),
        lambda_min: spectrum.as_ref().ok().map(|sp| sp.lambda_min),
        lambda_max: spectrum.as_ref().ok().map(|sp| sp.lambda_max),
        eigenratio: spectrum.as_ref().ok().map(|sp| sp.eigenratio),
        spectrum_method: spectrum.as_ref().ok().map(|sp| sp.method),
        spectrum_error: spectrum.as_ref().err().cloned(),
        noise_free: spectrum.as_ref().ok().map(|sp| {
            let lhs = noise_free_lhs(sp.lambda_min, sp.lambda_max);
            NoiseFree {
                lhs,
                rhs: 1.0 / mahler,
                holds: lhs < 1.0 / mahler,
            }
        }),
    };
    let lv = s.channels.link_variance();
    let channels = ChannelReport {
        coupling: s.channels.coupling().name(),
        models: ModelReport::of(&s.channels),
        mean: s.channels.common_mean(),
        white: s.channels.is_white(),
        sigma2_max: sigma2_report,
        link_variance_min: lv.iter().copied().fold(f64::INFINITY, f64::min).min(f64::MAX),
        link_variance_max: lv.iter().copied().fold(0.0, f64::max),
        input_variance_max: s.channels.rho2(),
        link_noise: s.channels.has_link_noise(),
        input_noise: s.channels.has_input_noise(),
    };
    let (a, d) = (design.effective_alpha, design.delta);
    // The theorems certify the MARE gain only.
    let mare_gain = design.is_mare_gain();
    let sufficient = match (&condition, &theorem) {
        (Some(c), _) => {
            let (any_alpha, remark2) = (c.max_sigma2_any_alpha(), c.remark2_bound());
            SufficientReport {
                gain_note: (!mare_gain).then_some(design::GAIN_NOTE),
                theorem: Some(c.theorem.number()),
                reason: None,
                lhs: Some(c.lhs(a)),
                rhs: Some(c.rhs()),
                holds: Some(c.holds(a)),
                certified: Some(mare_gain && c.certifies(a, d)),
                delta_interval: Some({
                    let (lo, hi) = c.delta_interval(a);
                    [lo, hi]
                }),
                max_sigma2_max: Some(c.max_sigma2(a)),
                max_sigma2_max_optimal_alpha: any_alpha,
                max_sigma2_max_remark2: remark2,
                margins_note: margins_note(c.theorem, any_alpha, remark2),
                certified_sigma2_max: mare_gain.then(|| c.certified_sigma2(a, d)),
                optimal_alpha: Some(c.optimal_alpha()),
                remark2_alpha: Some(c.remark2_alpha()),
            }
        }
        (None, Err(reason)) => SufficientReport {
            reason: Some(reason.clone()),
            ..Default::default()
        },
        (None, Ok(_)) => SufficientReport {
            reason: Some(format!(
                "no spectrum: {}",
                spectrum.as_ref().err().cloned().unwrap_or_default()
            )),
            ..Default::default()
        },
    };
    let switching = (opts.exact && s.markov.is_some())
        .then(|| crate::exact::switching::analyze(s, design.alpha, &design.k));
    let exact = (opts.exact && s.markov.is_none()).then(|| {
        analyze_exact(
            s,
            &design,
            Context {
                sigma2_max: channels.sigma2_max,
                certified_sigma2_max: sufficient
                    .certified
                    .unwrap_or(false)
                    .then_some(sufficient.certified_sigma2_max)
                    .flatten(),
                remark2_alpha: sufficient.remark2_alpha,
                mean: mu,
            },
            opts.exact_options,
        )
    });
    let verdict = match &switching {
        Some(sw) => switching_verdict(&sufficient, d, sw),
        None => verdict(&sufficient, d, exact.as_ref()),
    };
    Ok((
        Analysis {
            agents,
            graph,
            channels,
            design: design.report(),
            sufficient,
            exact,
            optimal_gain,
            switching,
            verdict,
        },
        design,
    ))
}

fn switching_verdict(
    s: &SufficientReport,
    delta: f64,
    sw: &crate::exact::switching::SwitchingReport,
) -> String {
    let theorem = format!(
        "{} (the theorem is about the base [graph] and [channel], without switching)",
        theorem_verdict(s, delta).trim_end_matches('.')
    );
    let modes = sw.modes.len();
    if let Some(why) = &sw.skipped {
        return format!("exact ({modes} modes): not computed: {why}. {theorem}");
    }
    let upper = sw.rho_upper.map_or("∞".to_string(), |u| format!("{u:.9}"));
    match sw.mean_square_stable {
        Some(true) => format!(
            "exact ({modes} modes, Markov switching): mean-square consensus (ρ = {} < 1). {theorem}",
            shown(sw.rho)
        ),
        Some(false) => format!(
            "exact ({modes} modes, Markov switching): NO mean-square consensus (ρ = {} ≥ 1). {theorem}",
            shown(sw.rho)
        ),
        None => format!(
            "exact ({modes} modes, Markov switching): undecided (ρ ∈ [{:.9}, {upper}]). {theorem}",
            sw.rho_lower
        ),
    }
}

fn verdict(s: &SufficientReport, delta: f64, exact: Option<&ExactReport>) -> String {
    let theorem = theorem_verdict(s, delta);
    match exact {
        Some(e) if !e.skipped => match (e.mean_square_stable, e.spectral_radius) {
            (Some(true), Some(r)) => {
                format!("exact: mean-square consensus (ρ = {} < 1). {theorem}", shown(r))
            }
            (Some(false), Some(r)) => format!(
                "exact: NO mean-square consensus (ρ = {} ≥ 1). {theorem}",
                shown(r)
            ),
            (None, Some(_)) => {
                let [lo, hi] = e.spectral_radius_bracket.unwrap_or([f64::NAN; 2]);
                format!(
                    "exact: undecided (ρ ∈ [{lo:.9}, {hi:.9}], too close to 1 to verify either way). {theorem}"
                )
            }
            _ => theorem,
        },
        _ => theorem,
    }
}

/// ρ with 6 decimals, or 12 within 1e-5 of 1 (so the side of 1 shows).
fn shown(r: f64) -> String {
    if (r - 1.0).abs() < 1e-5 {
        format!("{r:.12}")
    } else {
        format!("{r:.6}")
    }
}

/// Why a margin of [`SufficientReport`] is null, from the margins
/// computed for it.
fn margins_note(theorem: Theorem, any_alpha: Option<f64>, remark2: Option<f64>) -> Option<String> {
    let mut why = Vec::new();
    if any_alpha.is_none() {
        why.push("max_sigma2_max_optimal_alpha is unbounded (M(A) = 1: a small enough α tolerates any σ²_max, Remark 4)");
    }
    if remark2.is_none() {
        why.push(if matches!(theorem, Theorem::Three) {
            "max_sigma2_max_remark2 does not exist for Theorem 3 (concons1n is for Theorems 1–2)"
        } else {
            "max_sigma2_max_remark2 is unbounded (M(A) = 1)"
        });
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// A number with 6 decimals in `[1e-3, 1e6)`, else with 6 significant digits.
fn num(x: f64) -> String {
    if x == 0.0 || (1e-3..1e6).contains(&x.abs()) {
        format!("{x:.6}")
    } else {
        format!("{x:.6e}")
    }
}

/// `[lo, hi)` with as many decimals as it takes for the ends to differ.
fn interval(lo: f64, hi: f64) -> String {
    let width = (hi - lo).abs();
    let decimals = if width > 0.0 && width.is_finite() {
        ((-width.log10()).ceil() as i64 + 2).clamp(6, 17) as usize
    } else {
        6
    };
    format!("[{lo:.decimals$}, {hi:.decimals$})")
}

fn theorem_verdict(s: &SufficientReport, delta: f64) -> String {
    if let (Some(t), Some(_)) = (s.theorem, s.gain_note) {
        return format!(
            "Theorem {t} certifies the MARE gain only: for this gain the theorems certify nothing"
        );
    }
    let Some(t) = s.theorem else {
        return format!(
            "no theorem of the paper covers this scenario ({}); K was designed, consensus is not decided here",
            s.reason.as_deref().unwrap_or("")
        );
    };
    let (holds, certified) = (s.holds.unwrap_or(false), s.certified.unwrap_or(false));
    let [lo, hi] = s.delta_interval.unwrap_or([f64::NAN; 2]);
    match (holds, certified) {
        (true, true) => format!(
            "Theorem {t} guarantees mean-square consensus with this design (K certified for σ²_max up to {})",
            num(s.certified_sigma2_max.unwrap_or(f64::NAN))
        ),
        (true, false) => format!(
            "Theorem {t}'s condition holds, but δ̆ = {delta} is outside {}: this K is not certified; choose δ̆ in that interval",
            interval(lo, hi)
        ),
        _ => format!(
            "Theorem {t}'s condition fails (LHS {} ≥ 1/M(A)² = {}): consensus is not guaranteed (the condition is only sufficient)",
            num(s.lhs.unwrap_or(f64::NAN)),
            num(s.rhs.unwrap_or(f64::NAN))
        ),
    }
}
