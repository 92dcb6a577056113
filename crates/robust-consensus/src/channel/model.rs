//! Physical channel models and their multiplicative form (Remark 1).
//!
//! Every model produces a random link gain `g ≥ 0` (or real, for the
//! Gaussian model) that multiplies the transmitted relative state. It is
//! written `g = μ(1 + Δ)` with `μ = E g` and `Var Δ = Var g / μ²`
//! (NOTES.md, last section), so the analysis (which sees `μ` and `σ² = Var Δ`)
//! and the simulation (which samples `g`) use the same numbers.
//!
//! | model | parameters | `μ` | `σ² = Var Δ` | white |
//! |---|---|---|---|---|
//! | `gaussian` | `variance` v ≥ 0 | 1 | v | yes |
//! | `dropout` | `delivery` q ∈ (0, 1] | q | (1 − q)/q | yes |
//! | `uniform` | `half_width` a ≥ 0 | 1 | a²/3 | yes |
//! | `rice` | `k_factor` K ≥ 0, `omega` Ω > 0 | `E R` (below) | Ω/μ² − 1 | yes |
//! | `gilbert-elliott` | `p_good_to_bad`, `p_bad_to_good`, `loss_good`, `loss_bad` | 1 − stationary loss | (1 − μ)/μ | **no** |
//!
//! **Rice fading.** The amplitude `R = |ν + s(z₁ + i z₂)|` (z standard
//! normal) with `K = ν²/(2s²)` and `Ω = E R² = ν² + 2s²`. Its mean is
//! `E R = s√(π/2) L_{1/2}(−K)` with the Laguerre function
//! `L_{1/2}(−K) = e^{−K/2}[(1 + K) I₀(K/2) + K I₁(K/2)]`; we evaluate the
//! exponentially scaled Bessel functions `e^{−z}I_ν(z)` by their power series
//! for `z ≤ 50` and by the asymptotic (Hankel) expansion beyond, because no
//! well-kept crate offers them. `K = 0` is Rayleigh fading
//! (`σ² = 4/π − 1`); `K → ∞` tends to a fixed gain `√Ω`.
//!
//! **Gilbert–Elliott** bursty loss: a two-state Markov chain per link (good,
//! bad) switching with `p_good_to_bad` and `p_bad_to_good` at every step; a
//! packet is lost with probability `loss_good` (default 0) in the good state
//! and `loss_bad` (default 1) in the bad state. The stationary probability of
//! the bad state is `π_b = p_gb/(p_gb + p_bg)`, the stationary loss
//! `π_g ℓ_g + π_b ℓ_b`. Its gains are correlated in time, so the paper's
//! white-noise theorems and the exact mean-square analysis do not cover it;
//! it is simulated only, and its stationary `μ` and `σ²` are reported for
//! comparison.

use serde::Serialize;

/// A channel model with validated parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "model", rename_all = "kebab-case")]
pub enum ChannelModel {
    /// `g = 1 + Δ`, `Δ ~ N(0, variance)` (the paper's model).
    Gaussian {
        /// `Var Δ`.
        variance: f64,
    },
    /// Bernoulli packet loss: `g = 1` with probability `delivery`, else 0.
    Dropout {
        /// Delivery probability `q ∈ (0, 1]`.
        delivery: f64,
    },
    /// Random quantisation error: `g = 1 + Δ`, `Δ ~ U(−a, a)`.
    Uniform {
        /// `a ≥ 0`.
        half_width: f64,
    },
    /// Rice fading amplitude.
    Rice {
        /// `K = ν²/(2s²) ≥ 0`.
        k_factor: f64,
        /// Mean power `Ω = E R² > 0`.
        omega: f64,
    },
    /// Bursty two-state Markov loss.
    GilbertElliott {
        /// Good → bad switching probability per step.
        p_good_to_bad: f64,
        /// Bad → good switching probability per step.
        p_bad_to_good: f64,
        /// Loss probability in the good state.
        loss_good: f64,
        /// Loss probability in the bad state.
        loss_bad: f64,
    },
}

/// Why a model's parameters are invalid: the parameter and the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{parameter}: {problem}")]
pub struct ModelError {
    /// The parameter's name in scenario files.
    pub parameter: &'static str,
    /// What is wrong.
    pub problem: String,
}

use crate::limits::{MAX_K_FACTOR, MAX_MAGNITUDE, MAX_VARIANCE, MIN_MAGNITUDE};

fn check(parameter: &'static str, ok: bool, problem: impl FnOnce() -> String) -> Result<(), ModelError> {
    if ok {
        Ok(())
    } else {
        Err(ModelError {
            parameter,
            problem: problem(),
        })
    }
}

fn probability(parameter: &'static str, p: f64) -> Result<(), ModelError> {
    check(parameter, p.is_finite() && (0.0..=1.0).contains(&p), || {
        format!("must be a probability in [0, 1], found {p}")
    })
}

impl ChannelModel {
    /// The names accepted in scenario files.
    pub const NAMES: [&'static str; 5] = ["gaussian", "dropout", "uniform", "rice", "gilbert-elliott"];

    /// The model's name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            ChannelModel::Gaussian { .. } => "gaussian",
            ChannelModel::Dropout { .. } => "dropout",
            ChannelModel::Uniform { .. } => "uniform",
            ChannelModel::Rice { .. } => "rice",
            ChannelModel::GilbertElliott { .. } => "gilbert-elliott",
        }
    }

    /// The parameters each model takes, by name.
    pub fn parameters(name: &str) -> &'static [&'static str] {
        match name {
            "gaussian" => &["variance"],
            "dropout" => &["delivery"],
            "uniform" => &["half_width"],
            "rice" => &["k_factor", "omega"],
            "gilbert-elliott" => &["p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"],
            _ => &[],
        }
    }

    /// Checks the parameters.
    pub fn validate(self) -> Result<Self, ModelError> {
        match self {
            ChannelModel::Gaussian { variance } => check(
                "variance",
                variance.is_finite() && (0.0..=MAX_VARIANCE).contains(&variance),
                || {
                    format!(
                        "a variance must be a finite number ≥ 0 and at most {MAX_VARIANCE:e}, found {variance}"
                    )
                },
            )?,
            ChannelModel::Dropout { delivery } => check(
                "delivery",
                delivery.is_finite() && delivery > 0.0 && delivery <= 1.0,
                || format!("the delivery probability q must be in (0, 1], found {delivery}"),
            )?,
            ChannelModel::Uniform { half_width } => {
                let top = (3.0 * MAX_VARIANCE).sqrt();
                check(
                    "half_width",
                    half_width.is_finite() && (0.0..=top).contains(&half_width),
                    || {
                        format!(
                            "must be a finite number ≥ 0 and at most {top:.4e} (σ² = a²/3 at most {MAX_VARIANCE:e}), found {half_width}"
                        )
                    },
                )?
            }
            ChannelModel::Rice { k_factor, omega } => {
                check(
                    "k_factor",
                    k_factor.is_finite() && (0.0..=MAX_K_FACTOR).contains(&k_factor),
                    || format!("must be a finite number ≥ 0 and at most {MAX_K_FACTOR:e}, found {k_factor}"),
                )?;
                check(
                    "omega",
                    omega.is_finite() && (MIN_MAGNITUDE..=MAX_MAGNITUDE).contains(&omega),
                    || {
                        format!(
                            "the mean power must be a number in [{MIN_MAGNITUDE:e}, {MAX_MAGNITUDE:e}], found {omega}"
                        )
                    },
                )?;
                let (mu, v) = (self.mean(), self.variance());
                check(
                    "k_factor",
                    mu.is_finite() && mu > 0.0 && v.is_finite() && v <= MAX_VARIANCE,
                    || format!("gives the mean gain μ = {mu:.6e} and σ² = {v:.6e}: not representable"),
                )?;
            }
            ChannelModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => {
                probability("p_good_to_bad", p_good_to_bad)?;
                probability("p_bad_to_good", p_bad_to_good)?;
                probability("loss_good", loss_good)?;
                probability("loss_bad", loss_bad)?;
                check("p_bad_to_good", p_good_to_bad + p_bad_to_good > 0.0, || {
                    "p_good_to_bad and p_bad_to_good cannot both be 0 (no stationary state)".into()
                })?;
                check("loss_bad", self.mean() > 0.0, || {
                    "every packet is lost in the stationary state (mean gain 0)".into()
                })?;
            }
        }
        Ok(self)
    }

    /// `μ = E g`.
    pub fn mean(&self) -> f64 {
        match *self {
            ChannelModel::Gaussian { .. } | ChannelModel::Uniform { .. } => 1.0,
            ChannelModel::Dropout { delivery } => delivery,
            ChannelModel::Rice { k_factor, omega } => rice_mean(k_factor, omega),
            ChannelModel::GilbertElliott { .. } => 1.0 - self.stationary_loss(),
        }
    }

    /// `σ² = Var Δ = Var g / μ²`.
    pub fn variance(&self) -> f64 {
        match *self {
            ChannelModel::Gaussian { variance } => variance,
            ChannelModel::Dropout { delivery } => (1.0 - delivery) / delivery,
            ChannelModel::Uniform { half_width } => half_width * half_width / 3.0,
            ChannelModel::Rice { omega, .. } => {
                let mu = self.mean();
                (omega / (mu * mu) - 1.0).max(0.0)
            }
            ChannelModel::GilbertElliott { .. } => {
                let mu = self.mean();
                (1.0 - mu) / mu
            }
        }
    }

    /// Whether the gains are independent in time (white).
    pub fn is_white(&self) -> bool {
        !matches!(self, ChannelModel::GilbertElliott { .. })
    }

    /// Gilbert–Elliott: the stationary probability of the bad state.
    pub fn stationary_bad(&self) -> Option<f64> {
        match *self {
            ChannelModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                ..
            } => Some(p_good_to_bad / (p_good_to_bad + p_bad_to_good)),
            _ => None,
        }
    }

    fn stationary_loss(&self) -> f64 {
        match *self {
            ChannelModel::GilbertElliott {
                loss_good, loss_bad, ..
            } => {
                let pb = self.stationary_bad().unwrap_or(0.0);
                (1.0 - pb) * loss_good + pb * loss_bad
            }
            _ => 0.0,
        }
    }
}

/// `E R` of the Rice amplitude (module docs).
pub fn rice_mean(k: f64, omega: f64) -> f64 {
    let s = (omega / (2.0 * (k + 1.0))).sqrt();
    let z = 0.5 * k;
    s * (std::f64::consts::PI / 2.0).sqrt() * ((1.0 + k) * bessel_ie(0, z) + k * bessel_ie(1, z))
}

/// `e^{−z} I_ν(z)` for `ν ∈ {0, 1}`, `z ≥ 0`.
pub fn bessel_ie(nu: u32, z: f64) -> f64 {
    if z <= 50.0 {
        // Power series Σ (z/2)^{2k+ν} / (k! (k+ν)!), all terms positive.
        let h = 0.5 * z;
        let mut term = if nu == 0 { 1.0 } else { h };
        let mut sum = term;
        let mut k = 0.0f64;
        loop {
            k += 1.0;
            term *= h * h / (k * (k + f64::from(nu)));
            sum += term;
            if term <= 1e-17 * sum {
                break;
            }
        }
        sum * (-z).exp()
    } else {
        // Hankel: e^{−z}I_ν(z) ≈ (2πz)^{−1/2} Σ_k (−1)^k a_k(ν)/z^k.
        let mu = 4.0 * f64::from(nu * nu);
        let mut term = 1.0;
        let mut sum = 1.0;
        for k in 1..200 {
            let kf = f64::from(k);
            let odd = 2.0 * kf - 1.0;
            let next = -term * (mu - odd * odd) / (kf * 8.0 * z);
            if next.abs() > term.abs() {
                break;
            }
            term = next;
            sum += term;
            if term.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        sum / (2.0 * std::f64::consts::PI * z).sqrt()
    }
}
