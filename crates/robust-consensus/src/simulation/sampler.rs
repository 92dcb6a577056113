//! The samplers of the channel models: one link gain per draw, for the
//! scalar reference kernel ([`super::scalar`]) and the moment tests.

use super::*;

/// How a link gain is drawn (the general kernel's sampler of a
/// [`ChannelModel`]; public for tests of the models' moments).
#[derive(Debug, Clone, Copy)]
#[allow(missing_docs)] // The fields are the model's parameters in sampling form.
pub enum Sampler {
    /// `1 + sd·z`.
    Gaussian { sd: f64 },
    /// 1 if the 32-bit uniform is below the threshold, else 0.
    Dropout { threshold: u64, always: bool },
    /// `1 + a(2u − 1)`.
    Uniform { a: f64 },
    /// `|ν + s(z₁ + i z₂)|`.
    Rice { nu: f64, s: f64 },
    /// Markov state switching, then loss.
    GilbertElliott {
        p_gb: f64,
        p_bg: f64,
        loss_good: f64,
        loss_bad: f64,
    },
}

impl Sampler {
    /// The sampler of a model.
    pub fn of(m: &ChannelModel) -> Self {
        match *m {
            ChannelModel::Gaussian { variance } => Sampler::Gaussian { sd: variance.sqrt() },
            ChannelModel::Dropout { delivery } => Sampler::Dropout {
                threshold: (delivery * 4294967296.0) as u64,
                always: delivery >= 1.0,
            },
            ChannelModel::Uniform { half_width } => Sampler::Uniform { a: half_width },
            ChannelModel::Rice { k_factor, omega } => {
                let s2 = omega / (2.0 * (k_factor + 1.0));
                Sampler::Rice {
                    nu: (k_factor * omega / (k_factor + 1.0)).sqrt(),
                    s: s2.sqrt(),
                }
            }
            ChannelModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => Sampler::GilbertElliott {
                p_gb: p_good_to_bad,
                p_bg: p_bad_to_good,
                loss_good,
                loss_bad,
            },
        }
    }

    /// Draws one gain; `bad` is the Gilbert–Elliott state of this channel.
    #[inline]
    pub fn draw<R: RngCore>(&self, rng: &mut R, bad: &mut bool) -> f64 {
        match *self {
            Sampler::Gaussian { sd } => {
                let z: f64 = rng.sample(StandardNormal);
                1.0 + sd * z
            }
            Sampler::Dropout { threshold, always } => {
                if always || (rng.next_u32() as u64) < threshold {
                    1.0
                } else {
                    0.0
                }
            }
            Sampler::Uniform { a } => 1.0 + a * (2.0 * rng.random::<f64>() - 1.0),
            Sampler::Rice { nu, s } => {
                let z1: f64 = rng.sample(StandardNormal);
                let z2: f64 = rng.sample(StandardNormal);
                (nu + s * z1).hypot(s * z2)
            }
            Sampler::GilbertElliott {
                p_gb,
                p_bg,
                loss_good,
                loss_bad,
            } => {
                let u: f64 = rng.random();
                *bad = if *bad { u >= p_bg } else { u < p_gb };
                let loss = if *bad { loss_bad } else { loss_good };
                if rng.random::<f64>() < loss { 0.0 } else { 1.0 }
            }
        }
    }
}
