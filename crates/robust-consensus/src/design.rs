//! Protocol design: α, δ̆, the MARE solution `P` and the gain
//! `K = −(BᵀPB)⁻¹BᵀPA` (Theorem 1's design clause).
//!
//! The MARE `ric` is solved with `Q` from the scenario, `R = 0` and
//! `γ = 1 − δ̆²`. `K` is certified by a theorem only when
//! `LHS(α) ≤ δ̆² < 1/M(A)²` ([`crate::conditions::Condition::certifies`]).

use serde::Serialize;

use crate::conditions::Condition;
use crate::linalg::{Matrix, to_rows};
use crate::riccati::{Mare, RiccatiError};
use crate::scenario::{AlphaRule, DeltaRule, Scenario};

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
    /// The MARE solution `P`.
    pub p: Matrix,
    /// The gain `K`.
    pub k: Matrix,
    /// Relative residual of the MARE.
    pub mare_residual: f64,
    /// MARE iterations.
    pub mare_iterations: usize,
}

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
    /// `P` as rows.
    #[serde(rename = "P")]
    pub p: Vec<Vec<f64>>,
    /// `K` as rows.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// Relative MARE residual.
    pub mare_residual: f64,
    /// MARE iterations.
    pub mare_iterations: usize,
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
            p: to_rows(self.p.as_ref()),
            k: to_rows(self.k.as_ref()),
            mare_residual: self.mare_residual,
            mare_iterations: self.mare_iterations,
        }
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
    let mare = Mare::paper(
        agent.a.clone(),
        agent.b.clone(),
        scenario.protocol.q.clone(),
        delta.0,
    )
    .map_err(|source| DesignError::Mare {
        delta: delta.0,
        source,
    })?;
    let sol = mare.solve().map_err(|source| DesignError::Mare {
        delta: delta.0,
        source,
    })?;
    Ok(Design {
        alpha: alpha.0,
        effective_alpha: alpha.0 * mean,
        alpha_rule: alpha.1,
        delta: delta.0,
        delta_rule: delta.1,
        q: scenario.protocol.q.clone(),
        p: sol.p,
        k: sol.k,
        mare_residual: sol.residual,
        mare_iterations: sol.iterations,
    })
}
