//! Protocol design: α, δ̆, the MARE solution `P` and the gain
//! `K = −(BᵀPB)⁻¹BᵀPA` (Theorem 1's design clause).
//!
//! The MARE `ric` is solved with `Q` from the scenario, `R = 0` and
//! `γ = 1 − δ̆²`. `K` is certified by a theorem only when
//! `LHS(α) ≤ δ̆² < 1/M(A)²` ([`crate::conditions::Condition::certifies`]).

pub mod optimal;

use serde::Serialize;

use crate::conditions::Condition;
use crate::linalg::{Matrix, to_rows};
use crate::riccati::{Mare, RiccatiError};
use crate::scenario::{AlphaRule, DeltaRule, GainRule, Scenario};

/// A designed protocol.
#[derive(Debug, Clone)]
pub struct Design {
    /// α, as the agents apply it.
    pub alpha: f64,
    /// `αμ`: α times the links' common mean gain `μ`, what the theorems see
    /// (Remark 1; equal to α for unit-mean channels).
    pub effective_alpha: f64,
    /// How α was chosen: `"given"`, `"optimal"`, `"remark2"`, `"variance-free"`.
    pub alpha_rule: &'static str,
    /// δ̆.
    pub delta: f64,
    /// `"given"` or `"auto"`.
    pub delta_rule: &'static str,
    /// `Q`.
    pub q: Matrix,
    /// The MARE solution `P` (None: not solved, for a given gain whose
    /// MARE has no solution: `mare_note`).
    pub p: Option<Matrix>,
    /// The gain `K` the agents use.
    pub k: Matrix,
    /// Where `K` comes from: `"mare"`, `"given"` or `"exact-optimal"`.
    pub gain_rule: &'static str,
    /// The MARE gain `−(BᵀPB)⁻¹BᵀPA` (None when not solved).
    pub mare_k: Option<Matrix>,
    /// Relative residual of the MARE.
    pub mare_residual: Option<f64>,
    /// MARE iterations.
    pub mare_iterations: Option<usize>,
    /// Why the MARE was not solved (a given gain only).
    pub mare_note: Option<String>,
}

/// What the theorems say of a gain that is not the MARE's.
pub const GAIN_NOTE: &str = "the theorems certify the MARE gain K = −(BᵀPB)⁻¹BᵀPA only; for this gain they certify nothing (the exact analysis decides)";

/// Why no design could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DesignError {
    /// α is a rule but there is no spectrum to apply it to.
    #[error(
        "protocol.alpha = \"{rule}\" needs λ_min and λ_max, which are not available for this graph ({why}); give a number"
    )]
    NoSpectrumForAlpha {
        /// The rule.
        rule: &'static str,
        /// Why the spectrum is missing.
        why: String,
    },
    /// The MARE has no solution at this δ̆.
    #[error("protocol.delta = {delta}: {source}")]
    Mare {
        /// δ̆.
        delta: f64,
        /// The solver's error.
        source: RiccatiError,
    },
}

/// The serialisable form of a [`Design`].
#[derive(Debug, Clone, Serialize)]
pub struct DesignReport {
    /// α.
    pub alpha: f64,
    /// `αμ`.
    pub effective_alpha: f64,
    /// How α was chosen.
    pub alpha_rule: &'static str,
    /// δ̆.
    pub delta: f64,
    /// How δ̆ was chosen.
    pub delta_rule: &'static str,
    /// `Q` as rows.
    #[serde(rename = "Q")]
    pub q: Vec<Vec<f64>>,
    /// `P` as rows (null: not solved, `mare_note` says why).
    #[serde(rename = "P")]
    pub p: Option<Vec<Vec<f64>>>,
    /// `K` as rows: the gain the agents use.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// `"mare"`, `"given"` or `"exact-optimal"`.
    pub gain_rule: &'static str,
    /// The MARE gain as rows, when `K` is another (null otherwise, and when
    /// the MARE was not solved).
    #[serde(rename = "mare_K", skip_serializing_if = "Option::is_none")]
    pub mare_k: Option<Vec<Vec<f64>>>,
    /// Relative MARE residual (null: not solved).
    pub mare_residual: Option<f64>,
    /// MARE iterations (null: not solved).
    pub mare_iterations: Option<usize>,
    /// Why the MARE was not solved.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mare_note: Option<String>,
    /// For a gain that is not the MARE's: the theorems certify nothing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain_note: Option<&'static str>,
}

impl Design {
    /// The report form.
    pub fn report(&self) -> DesignReport {
        DesignReport {
            alpha: self.alpha,
            effective_alpha: self.effective_alpha,
            alpha_rule: self.alpha_rule,
            delta: self.delta,
            delta_rule: self.delta_rule,
            q: to_rows(self.q.as_ref()),
            p: self.p.as_ref().map(|p| to_rows(p.as_ref())),
            k: to_rows(self.k.as_ref()),
            gain_rule: self.gain_rule,
            mare_k: self
                .mare_k
                .as_ref()
                .filter(|_| self.gain_rule != "mare")
                .map(|k| to_rows(k.as_ref())),
            mare_residual: self.mare_residual,
            mare_iterations: self.mare_iterations,
            mare_note: self.mare_note.clone(),
            gain_note: (self.gain_rule != "mare").then_some(GAIN_NOTE),
        }
    }

    /// Whether `K` is the MARE gain (the one the theorems can certify).
    pub fn is_mare_gain(&self) -> bool {
        self.gain_rule == "mare"
    }
}

/// Chooses α by the scenario's rule. `shape` is the theorem's condition, or
/// (no theorem) a Theorem 1-shaped surrogate on the available spectrum.
pub fn choose_alpha(
    rule: AlphaRule,
    shape: Result<&Condition, String>,
) -> Result<(f64, &'static str), DesignError> {
    let name = match rule {
        AlphaRule::Fixed(a) => return Ok((a, "given")),
        AlphaRule::Optimal => "optimal",
        AlphaRule::Remark2 => "remark2",
        AlphaRule::VarianceFree => "variance-free",
    };
    let c = shape.map_err(|why| DesignError::NoSpectrumForAlpha { rule: name, why })?;
    let a = match rule {
        AlphaRule::Optimal => c.optimal_alpha(),
        AlphaRule::Remark2 => c.remark2_alpha(),
        _ => c.variance_free_alpha(),
    };
    Ok((a, name))
}

/// Chooses δ̆: given, or the module rule of [`crate::scenario`] ("auto").
pub fn choose_delta(
    rule: DeltaRule,
    condition: Option<&Condition>,
    alpha: f64,
    mahler: f64,
) -> (f64, &'static str) {
    match rule {
        DeltaRule::Fixed(d) => (d, "given"),
        DeltaRule::Auto => {
            let top = 1.0 / mahler;
            match condition {
                Some(c) if c.holds(alpha) => {
                    let (lo, hi) = c.delta_interval(alpha);
                    (0.5 * (lo + hi), "auto")
                }
                _ => (0.9 * top, "auto"),
            }
        }
    }
}

/// Solves the MARE for the chosen α and δ̆; `mean` is the links' common
/// mean gain μ (the effective α is `αμ`).
pub fn design(
    scenario: &Scenario,
    alpha: (f64, &'static str),
    delta: (f64, &'static str),
    mean: f64,
) -> Result<Design, DesignError> {
    let agent = &scenario.agent;
    let solved = Mare::paper(
        agent.a.clone(),
        agent.b.clone(),
        scenario.protocol.q.clone(),
        delta.0,
    )
    .and_then(|mare| mare.solve())
    .map_err(|source| DesignError::Mare {
        delta: delta.0,
        source,
    });
    // A given gain needs no MARE: its failure is a note, not an error.
    let (sol, mare_note) = match (&scenario.protocol.gain, solved) {
        (GainRule::Given(_), Err(e)) => (None, Some(format!("the MARE was not solved: {e}"))),
        (_, Err(e)) => return Err(e),
        (_, Ok(sol)) => (Some(sol), None),
    };
    let (k, gain_rule) = match &scenario.protocol.gain {
        GainRule::Given(k) => (k.clone(), "given"),
        // The optimiser replaces it (`optimal::optimise`); until then the MARE's.
        _ => (sol.as_ref().map(|s| s.k.clone()).expect("solved above"), "mare"),
    };
    Ok(Design {
        alpha: alpha.0,
        effective_alpha: alpha.0 * mean,
        alpha_rule: alpha.1,
        delta: delta.0,
        delta_rule: delta.1,
        q: scenario.protocol.q.clone(),
        p: sol.as_ref().map(|s| s.p.clone()),
        k,
        gain_rule,
        mare_k: sol.as_ref().map(|s| s.k.clone()),
        mare_residual: sol.as_ref().map(|s| s.residual),
        mare_iterations: sol.as_ref().map(|s| s.iterations),
        mare_note,
    })
}

/// The MARE design beside the exact-optimal one (`rcons design`, the
/// Python `design`): the optimiser's result, the theorem that applies to
/// the MARE gain and the `σ²_max` it certifies, and the scenario's `σ²_max`.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The exact-optimal gain with the MARE gain's figures beside it.
    pub optimal_gain: optimal::OptimalGain,
    /// The theorem that covers the scenario (1, 2, 3 or null).
    pub theorem: Option<u8>,
    /// The largest `σ²_max` the theorem certifies for the MARE gain (null
    /// when it certifies nothing).
    pub mare_certified_sigma2_max: Option<f64>,
    /// The scenario's `σ²_max` (the theorem's channel figure).
    pub sigma2_max: f64,
    /// The analysis of the MARE design (theorems only).
    #[serde(skip)]
    pub mare: crate::analysis::Analysis,
}

/// Designs the exact-optimal gain for `objective`, whatever the scenario's
/// `protocol.gain` says, beside the MARE gain.
///
/// # Errors
///
/// The design's error (no MARE solution, no spectrum for an α rule).
pub fn compare(s: &Scenario, objective: crate::scenario::Objective) -> Result<Comparison, DesignError> {
    use crate::analysis::{AnalyzeOptions, analyze_with};
    let no_exact = AnalyzeOptions {
        exact: false,
        ..AnalyzeOptions::default()
    };
    let mut s = s.clone();
    // The MARE design, for the theorem's certified σ²_max.
    s.protocol.gain = GainRule::Mare;
    let mare = analyze_with(&s, no_exact)?.0;
    s.protocol.gain = GainRule::ExactOptimal(objective);
    let optimised = analyze_with(&s, no_exact)?.0;
    let optimal_gain = optimised
        .optimal_gain
        .expect("an exact-optimal gain rule gives an optimisation result");
    let certified = mare
        .sufficient
        .certified_sigma2_max
        .filter(|_| mare.sufficient.certified == Some(true));
    Ok(Comparison {
        optimal_gain,
        theorem: mare.sufficient.theorem,
        mare_certified_sigma2_max: certified,
        sigma2_max: mare.channels.sigma2_max,
        mare,
    })
}
