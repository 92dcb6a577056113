//! Exact mean-square analysis of Markov-switching networks
//! ([`crate::scenario::MarkovSwitching`]).
//!
//! # The coupled operator
//!
//! With the network's mode `θ(k)` a Markov chain (`p_st`) independent of
//! the channels, and white multiplicative link noise inside each mode, the
//! second moments of the disagreement per mode,
//! `X_t(k) = E[e(k)e(k)ᵀ 1{θ(k) = t}]`, obey
//!
//! ```text
//! X_t(k+1) = Σ_s p_st T_s(X_s(k))                       (𝒯)
//! ```
//!
//! where `T_s` is the second-moment operator of mode `s` alone (module docs
//! of [`super`]: its mean closed loop and its noise terms). Mean-square
//! consensus holds, for every initial state and mode distribution, exactly
//! when `ρ(𝒯) < 1` (Costa, Fragoso & Marques, *Discrete-Time Markov Jump
//! Linear Systems*, Thm 3.9). `E‖e(k)‖² = Σ_t tr X_t(k)` decays like `ρ(𝒯)ᵏ`.
//!
//! The modes' Laplacians do not commute in general, so the modal path does
//! not apply across modes. The disagreement is written in the reference
//! coordinates `e_i = x_i − x_1` of every mode (the quotient by the
//! consensus subspace, common to all modes; the leader's for
//! leader-follower networks), and each `T_s` is formed densely as the
//! certificate checker forms it ([`super::certificate`]): `(N − 1)·n` up to
//! [`DENSE_LIMIT`].
//!
//! # Verified answers
//!
//! `𝒯` maps the product of `S` positive semidefinite cones into itself.
//! The estimate `ρ̂` comes from thick-restart Arnoldi on `𝒯` ([`super::arnoldi`],
//! the tuple packed into one vector with the Frobenius inner product),
//! confirmed by the power method from its vector ([`Coupled::perron`]). The bracket follows from two checked inequalities:
//!
//! * **below θ**: `X_t ≻ 0` and `θX_t − 𝒯(X)_t ≻ 0` for every mode `t`
//!   prove `ρ(𝒯) < θ` (an interior `X` with `𝒯(X) ≺ θX`);
//! * **at least θ**: `X_t ⪰ 0`, not all zero, with `𝒯(X)_t − θX_t ⪰ 0` for
//!   every `t` prove `ρ(𝒯) ≥ θ` (the cone version of Collatz–Wielandt).
//!
//! Each definiteness is shown by a Cholesky factorisation with its rounding
//! bounded, and `𝒯(X)` with the entrywise rounding bound of its products
//! ([`super::certificate`]'s `verified_min_eigenvalue`), so a verdict
//! follows from numbers this module checked. The bound's factor `γ_k`
//! counts the nonzero products of each sum (`Dense::rounding_depth`: the
//! degree of the graph, not its size), and the error's spectral norm is
//! bounded by the smaller of its Frobenius norm and its largest row sum:
//! on the jammed ring of 200 agents the Perron tuple, whose correlation
//! matrix has eigenvalues from `1.8·10⁻⁶` to `10²`, proves `ρ < 1` at
//! `ρ̂ = 0.99948` (with `γ_{2d + …}` it left the verdict undecided). `X` is the power method's iterate (plus a small multiple of the identity for the first check). At
//! θ = 1 the first is a Lyapunov certificate of the switching network, the
//! second one of its instability: the tuple that shows the verdict is
//! written into a file anyone can check ([`certificate`]: `rcons analyze
//! --certificate`, `rcons verify`).
//! Where neither holds at θ = 1 the verdict is undecided, with the bracket.
//!
//! `s*` scales every channel variance of every mode by `s` (input-channel
//! variances too; the cross terms of link and input noise by `s²`) and is
//! bracketed the same way: below, a checked `ρ < 1`; above, a checked
//! `ρ ≥ 1`. `ŝ*` itself is the root of `ln ρ̂(s)`, bracketed by doubling
//! and found by inverse Möbius interpolation, safeguarded by the bracket
//! (ρ̂(s) has a pole-like rise past the flat stretch where the mean
//! dynamics hold it, so `s(ρ̂)` is nearly a Möbius function); the
//! estimates that only steer the search (far from the root) are rough
//! (relative residual `10⁻⁴·|ln ρ̂|` of the bracket's ends, at most
//! `1e-6`), redone loose where they come out within a thousand times that
//! of `ρ̂ = 1`. None of them enters a bracket: the bracket's ends are
//! estimates to `10⁻⁵` of their width, checked. Every estimate of the
//! search (and of the critical transition's root search) starts Arnoldi from
//! the parabola through the Perron tuples of the nearest points found
//! (`WarmStarts`), not from the nearest tuple: an end check near `ŝ*`
//! then takes one basis of applications instead of seven.
//!
//! # Modes whose Laplacians commute
//!
//! Where the modes' Laplacians share one orthonormal eigenbasis (one graph
//! whose variances and deliveries change by mode: a jammer, interference
//! regimes, a bursty loss; or circulant graphs of different reach:
//! [`shared`] says exactly when), `𝒯 = 𝒯₀ + ℰ𝒞` with a mean part that
//! splits over pairs of Laplacian modes, and everything above is found
//! through the noise coordinates instead of Arnoldi on the whole tuple:
//! `ρ̂` as the root of `ρ(M(θ)) = 1`, the Perron tuple `(ρ̂ − 𝒯₀)⁻¹ℰγ`,
//! `ŝ*` from `ρ(M_s(1)) = 1` (`1/ρ(M(1))` without input × link terms), and
//! for the checks below θ the tuple `(θ − 𝒯)⁻¹(I)`, whose margin
//! `θZ − 𝒯(Z) = I` does not shrink with `θ − ρ`. The checks themselves
//! are the same, on the same dense operators; the report says which path
//! ran ([`SwitchingReport::method`]; [`analyze_coupled`] forces the
//! general one). So does the critical transition probability
//! ([`critical_transition`]: the side of 1 from `ρ(M(1))`).
//!
//! # How far it scales
//!
//! An application of `𝒯` costs `O(d²·nnz)` per mode (`nnz` the entries
//! of a row of `Â`: the Laplacian's pattern times `n`), the Arnoldi basis
//! `(arnoldi::BASIS + 1)·S·d(d+1)/2` numbers, streamed from memory two or
//! three times per application. Where the modes' slow dynamics nearly
//! tie, thousands of applications are needed. Measured (README,
//! performance, on a Zen 5 machine): double integrators, four modes with
//! different graphs, 100 agents (`d = 198`) 6–9 s; 300 agents, four
//! modes on random regular graphs (`d = 598`) 70 s, two modes on a
//! ring and its rewiring 41 s. On the shared-graph path an application of
//! `M(θ)` costs four products of side `N − 1` and a kernel `(N − 1)²/2`
//! systems of side `S·n²`: the jammed ring of 300 agents in 23–33 s (375 s
//! by Arnoldi), the jammer on a random 6-regular graph of 300 in 20 s
//! (80–120 s by Arnoldi).
//!
use std::time::Instant;

use serde::Serialize;

pub mod certificate;
pub mod shared;

use super::arnoldi;
use super::certificate::{Dense, Operator, Scratch, gamma, operator_from, verified_min_eigenvalue};
use crate::channel::Channels;
use crate::graph::Graph;
use crate::linalg::Matrix;
use crate::scenario::{MarkovSwitching, Scenario};

/// The largest `(N − 1)·n` analysed (dense `d × d` moments per mode).
pub const DENSE_LIMIT: usize = 800;

/// Applications of `𝒯` at most, per estimate of ρ.
pub const MAX_ITERATIONS: usize = 20_000;

/// The most terms of the Lyapunov tuple of [`Coupled::below`].
pub const NEUMANN_TERMS: usize = 3000;

/// The most terms of the transient modes' Lyapunov sum
/// (`Coupled::lyapunov_sum`) in [`Coupled::below`] (it is tried at every width of a bracket: a mode
/// that decays too slowly for this many terms only leaves the check
/// failing, at the cost of this many applications).
pub const RESTRICTED_TERMS: usize = 300;

/// From this `(N − 1)·n` on, the modes' operators are applied in parallel.
pub const PARALLEL_DIMENSION: usize = 100;

/// Variance scales beyond this count as "no finite s*".
pub const S_STAR_LIMIT: f64 = 1e6;

/// The exact analysis of a Markov-switching network.
#[derive(Debug, Clone, Serialize)]
pub struct SwitchingReport {
    /// Why nothing was computed, if so.
    pub skipped: Option<String>,
    /// The modes' names.
    pub modes: Vec<String>,
    /// The chain's stationary distribution.
    pub stationary: Vec<f64>,
    /// Warnings about the chain ([`MarkovSwitching::warnings`]: reducible,
    /// transient modes).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// `(N − 1)·n`, the side of each mode's second moment.
    pub dimension: usize,
    /// `ρ̂(𝒯)`, the power method's estimate.
    pub rho: f64,
    /// A verified lower bound of `ρ(𝒯)` (0 when nothing better was shown).
    pub rho_lower: f64,
    /// A verified upper bound of `ρ(𝒯)`, if one was shown.
    pub rho_upper: Option<f64>,
    /// Mean-square consensus: `Some(true)` when `ρ < 1` is verified,
    /// `Some(false)` when `ρ ≥ 1` is, `None` undecided.
    pub mean_square_stable: Option<bool>,
    /// `ŝ*`: the variance scale at which `ρ̂ = 1`; 0 where even the
    /// noise-free switching network has `ρ̂ ≥ 1` (with the bracket `[0, 0]`
    /// where that is checked). None: not found below [`S_STAR_LIMIT`].
    pub s_star: Option<f64>,
    /// A verified bracket of `s*`: at the first scale `ρ < 1` is checked,
    /// at the second `ρ ≥ 1`.
    pub s_star_bracket: Option<[f64; 2]>,
    /// Whether `ρ < 1` was checked at [`S_STAR_LIMIT`] (no finite s*).
    pub s_star_unbounded: bool,
    /// Applications of `𝒯` in all (on the shared-mean path, of `M(θ)`
    /// too: [`shared`]).
    pub iterations: usize,
    /// How `ρ̂` and the tuples were found: `"noise coordinates"` (the
    /// modes share their mean closed loop: [`shared`]) or `"coupled
    /// operator"` (Arnoldi on the whole tuple).
    pub method: String,
    /// The check of the verdict's certificate ([`certificate`]: what the
    /// checker found in the file written by `--certificate`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub certificate: Option<crate::exact::certificate::Verification>,
    /// The certificate file itself (written on request, not in the
    /// report: `S·d²` numbers).
    #[serde(skip)]
    pub certificate_file: Option<certificate::SwitchingCertificateFile>,
    /// The critical value of one transition probability, on request
    /// ([`critical_transition`]; `rcons analyze --critical-transition i,j`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critical_transition: Option<CriticalTransition>,
    /// Wall time.
    pub seconds: f64,
}

/// The operator `𝒯` of a switching network at one variance scale.
pub struct Coupled {
    p: Vec<Vec<f64>>,
    modes: Vec<Dense>,
    d: usize,
    /// Applications spent on amplified tuples (`Coupled::amplified`),
    /// for the report's count.
    amplified_applications: std::cell::Cell<usize>,
}

/// The certificate-checker form of one mode's `T_s`, every variance times
/// `scale`, in the coordinates `e_i = x_i − x_1`.
pub fn mode_operator(
    s: &Scenario,
    graph: &Graph,
    ch: &Channels,
    alpha: f64,
    k: &Matrix,
    scale: f64,
) -> Operator {
    operator_from(s, graph, ch, 0, alpha, k, scale)
}

impl Coupled {
    /// `𝒯` of the scenario's modes with the gain `αK`, every variance
    /// times `scale`.
    ///
    /// # Errors
    /// A mode whose operator cannot be formed (the message says why).
    pub fn of(
        s: &Scenario,
        sw: &MarkovSwitching,
        alpha: f64,
        k: &Matrix,
        scale: f64,
    ) -> Result<Coupled, String> {
        let modes = sw
            .modes
            .iter()
            .map(|m| {
                Dense::of(&mode_operator(s, &m.graph, &m.channels, alpha, k, scale))
                    .map_err(|e| format!("mode \"{}\": {e}", m.name))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let d = modes.first().map_or(0, |m| m.d);
        Ok(Coupled {
            p: sw.transition.clone(),
            modes,
            d,
            amplified_applications: std::cell::Cell::new(0),
        })
    }

    /// `𝒯(X)_t = Σ_s p_st T_s(X_s)`.
    pub fn apply(&self, x: &[Matrix]) -> Vec<Matrix> {
        self.combine(&self.mode_values(x))
    }

    /// `T_s(X_s)` of every mode `s`.
    fn mode_values(&self, x: &[Matrix]) -> Vec<Matrix> {
        let mut work = Work::new(self, false);
        self.mode_values_into(x, &mut work, true);
        work.values
    }

    /// `T_s(X_s)` of every mode `s` into `work.values` (only the upper
    /// triangles right unless `full`: [`Dense::apply_value_into`]).
    fn mode_values_into(&self, x: &[Matrix], work: &mut Work, full: bool) {
        use rayon::prelude::*;
        let Work { scratch, values, .. } = work;
        // Side by side only where a mode's product outweighs waking a thread.
        if self.d >= PARALLEL_DIMENSION {
            self.modes
                .par_iter()
                .zip(x.par_iter())
                .zip(scratch.par_iter_mut().zip(values.par_iter_mut()))
                .for_each(|((m, xs), (sc, t))| m.apply_value_into(xs, sc, t, full));
        } else {
            for ((m, xs), (sc, t)) in self
                .modes
                .iter()
                .zip(x)
                .zip(scratch.iter_mut().zip(values.iter_mut()))
            {
                m.apply_value_into(xs, sc, t, full);
            }
        }
    }

    fn combine(&self, ts: &[Matrix]) -> Vec<Matrix> {
        let (d, sn) = (self.d, self.modes.len());
        (0..sn)
            .map(|t| {
                let mut y = Matrix::zeros(d, d);
                for (s, ts) in ts.iter().enumerate() {
                    let p = self.p[s][t];
                    if p != 0.0 {
                        y += ts * faer::Scale(p);
                    }
                }
                y
            })
            .collect()
    }

    /// `𝒯(X)` and an entrywise bound of its rounding error.
    fn apply_checked(&self, x: &[Matrix]) -> (Vec<Matrix>, Vec<Matrix>) {
        let (vals, bounds): (Vec<Matrix>, Vec<Matrix>) =
            self.modes.iter().zip(x).map(|(m, xs)| m.apply(xs)).unzip();
        let y = self.combine(&vals);
        let b = self.combine(&bounds);
        // Each mode's depth ([`Dense::rounding_depth`]), then the
        // combination: one product by `p_st` and at most `S` additions;
        // doubled for the rounding of the bound itself (a sum of
        // nonnegative terms of the same depth).
        let worst = self.modes.iter().map(Dense::rounding_depth).max().unwrap_or(0);
        let g = gamma(2 * (worst + self.modes.len() + 1));
        let err = b
            .iter()
            .map(|bt| Matrix::from_fn(self.d, self.d, |i, j| g * bt[(i, j)] + f64::MIN_POSITIVE))
            .collect();
        (y, err)
    }

    /// The Perron pair of `𝒯` from `start` (or `X_t = π_t I`):
    /// `(ρ̂, X, applications of 𝒯)`, `X` symmetric with total trace 1.
    /// Thick-restart Arnoldi ([`super::arnoldi::rightmost`], relative
    /// residual `1e-13`, or `1e-12` with `loose`) finds the rightmost Ritz
    /// pair; the power method from its vector then confirms it (a few
    /// steps where it is the Perron pair) or, where Arnoldi did not
    /// converge or found another pair, finds the pair itself — except
    /// where Arnoldi stalled short of its tolerance with a pair whose
    /// explicit residual is within [`arnoldi::FALLBACK`]
    /// ([`arnoldi::Unconverged::best`]): that pair is the estimate (the
    /// power method from the start would spend its 20 000 applications
    /// in vain on the cluster below ρ of a large ring). The power
    /// method stops when `ρ̂` and `X` have settled to rounding or after
    /// [`MAX_ITERATIONS`]; with `loose`, at `1e-11` relative change of `ρ̂`
    /// and `1e-8` of `X` (the steps of the s* search, which verify
    /// nothing). On the jammed ring of 20 agents: 1 000 applications in all
    /// (ρ, its bracket and s*) against 29 416 by the power method alone;
    /// of 100 agents 3 559 against 141 490. (Arnoldi restarted explicitly
    /// from one Ritz vector, tried before, oscillated: its Ritz values of
    /// largest real part on these non-normal operators wander outside the
    /// spectrum until the basis holds the cluster below ρ.)
    pub fn perron(&self, start: Option<Vec<Matrix>>, pi: &[f64], loose: bool) -> (f64, Vec<Matrix>, usize) {
        self.perron_within(start, pi, loose.then_some(LOOSE))
    }

    /// [`Coupled::perron`] to the relative residual `tol` (None: strict);
    /// `tol` = [`LOOSE`] is `loose`. The power method's tolerances follow
    /// (`ρ̂` to `10·tol`, `X` to `max(1e-8, 10⁴·tol)`).
    pub fn perron_within(
        &self,
        start: Option<Vec<Matrix>>,
        pi: &[f64],
        tol: Option<f64>,
    ) -> (f64, Vec<Matrix>, usize) {
        let (rho_tol, x_tol) = match tol {
            Some(t) => (10.0 * t, (1e4 * t).max(1e-8)),
            None => (1e-14, 1e-11),
        };
        let d = self.d;
        let start = start.unwrap_or_else(|| {
            pi.iter()
                .map(|&p| Matrix::from_fn(d, d, |i, j| if i == j { p.max(1e-3) } else { 0.0 }))
                .collect()
        });
        // Thick-restart Arnoldi first ([`super::arnoldi`]); its vector
        // then starts the power method, which confirms it in a few steps
        // (or, where Arnoldi did not converge, finds the pair itself).
        let mut work = Work::new(self, true);
        let mut apply = |v: &[f64], out: &mut [f64]| self.apply_packed(v, &mut work, out);
        let mut packed = vec![0.0; self.packed_len()];
        self.pack(&start, &mut packed);
        let tol = tol.unwrap_or(1e-13);
        // A Ritz vector as a tuple of positive total trace.
        let oriented = |v: &[f64]| {
            let mut x = self.unpack(v);
            if x.iter().map(trace).sum::<f64>() < 0.0 {
                x.iter_mut().for_each(|m| *m *= faer::Scale(-1.0));
            }
            x
        };
        let (start, spent, converged) = match arnoldi::rightmost(&mut apply, &packed, tol, MAX_ITERATIONS / 2)
        {
            Ok(pair) => (oriented(&pair.x), pair.applications, true),
            // Stalled short of `tol` with a pair within
            // `arnoldi::FALLBACK`, on a long tuple: that pair, as it is.
            // The power method would not improve it (the cluster below ρ that stalled
            // Arnoldi holds it back far more), and the checks verify
            // whatever tuple they are given.
            Err(arnoldi::Unconverged {
                applications,
                best: Some(pair),
            }) if self.packed_len() >= FALLBACK_LENGTH => {
                return (pair.theta, oriented(&pair.x), applications);
            }
            // Not converged: the power method from the start, the
            // applications spent counted.
            Err(arnoldi::Unconverged { applications, .. }) => (start, applications, false),
        };
        // From a converged pair two steps confirm it (it settles in the
        // second); from anything else at least ten.
        let (rho, x, its) = self.power(start, rho_tol, x_tol, if converged { 2 } else { 10 });
        (rho, x, its + spent)
    }

    /// The packed length of a tuple: `S·d(d+1)/2`.
    fn packed_len(&self) -> usize {
        self.modes.len() * self.d * (self.d + 1) / 2
    }

    /// A tuple of symmetric matrices as one vector whose Euclidean inner
    /// product is the tuple's Frobenius one: each upper triangle, the
    /// off-diagonal entries times √2.
    fn pack(&self, x: &[Matrix], out: &mut [f64]) {
        let d = self.d;
        let mut p = 0;
        for xt in x {
            for j in 0..d {
                for i in 0..j {
                    out[p] = std::f64::consts::SQRT_2 * 0.5 * (xt[(i, j)] + xt[(j, i)]);
                    p += 1;
                }
                out[p] = xt[(j, j)];
                p += 1;
            }
        }
    }

    /// `𝒯` on packed tuples ([`Coupled::pack`]): `out = pack(𝒯(unpack(v)))`,
    /// the modes' `T_s(X_s)` combined straight into `out` (no tuple of
    /// sums in between), every buffer in `work` reused.
    fn apply_packed(&self, v: &[f64], work: &mut Work, out: &mut [f64]) {
        let (d, per) = (self.d, self.d * (self.d + 1) / 2);
        let mut xs = std::mem::take(&mut work.tuple);
        for (c, m) in v.chunks_exact(per).zip(xs.iter_mut()) {
            unpack_into(c, m);
        }
        // Only the upper triangles are packed.
        self.mode_values_into(&xs, work, false);
        work.tuple = xs;
        let ts = &work.values;
        out.iter_mut().for_each(|o| *o = 0.0);
        for (t, ot) in out.chunks_exact_mut(per).enumerate() {
            for (s, ts) in ts.iter().enumerate() {
                let w = self.p[s][t];
                if w == 0.0 {
                    continue;
                }
                let mut p = 0;
                for j in 0..d {
                    let col = ts.col(j).try_as_col_major().expect("contiguous").as_slice();
                    for &tij in &col[..j] {
                        ot[p] += w * std::f64::consts::SQRT_2 * tij;
                        p += 1;
                    }
                    ot[p] += w * col[j];
                    p += 1;
                }
            }
        }
    }

    /// The tuple of a packed vector ([`Coupled::pack`]).
    fn unpack(&self, v: &[f64]) -> Vec<Matrix> {
        let d = self.d;
        let per = d * (d + 1) / 2;
        v.chunks_exact(per)
            .map(|c| {
                let mut m = Matrix::zeros(d, d);
                unpack_into(c, &mut m);
                m
            })
            .collect()
    }

    /// The power method of [`Coupled::perron`] from `start`.
    fn power(&self, start: Vec<Matrix>, rho_tol: f64, x_tol: f64, least: usize) -> (f64, Vec<Matrix>, usize) {
        // Measured on the jammed ring: 0.5 needs 29 416 applications in all,
        // 1.0 33 000, no shift 49 000.
        let shift = 0.5;
        let mut x = start;
        normalise(&mut x);
        let mut rho = 0.0;
        for it in 1..=MAX_ITERATIONS {
            let mut y = self.apply(&x);
            let r: f64 = y.iter().map(trace).sum();
            if !(r.is_finite() && r > 0.0) {
                return (r.max(0.0), x, it);
            }
            // The shifted operator 𝒯 + cI (c = the last estimate) has the
            // same Perron vector, and its other eigenvalues λ + c shrink
            // relative to ρ + c when λ is complex: the slow rotating
            // components of oscillating mean dynamics die out faster.
            let c = if it > 1 { shift * rho } else { 0.0 };
            for (yt, xt) in y.iter_mut().zip(&x) {
                *yt = crate::linalg::symmetrize((&*yt + xt * faer::Scale(c)).as_ref())
                    * faer::Scale(1.0 / (r + c));
            }
            let change = x
                .iter()
                .zip(&y)
                .map(|(a, b)| crate::linalg::max_abs((a - b).as_ref()))
                .fold(0.0, f64::max);
            let size = y
                .iter()
                .map(|b| crate::linalg::max_abs(b.as_ref()))
                .fold(0.0, f64::max);
            let settled = (r - rho).abs() <= rho_tol * r && change <= x_tol * size;
            rho = r;
            x = y;
            if it >= least && settled {
                return (rho, x, it);
            }
        }
        (rho, x, MAX_ITERATIONS)
    }

    /// The amplified sums `Z_X = Σ_{k<K} (𝒯/θ)ᵏ(X)` and `Z_I = Σ_{k<K}
    /// (𝒯/θ)ᵏ(I)` of an estimate `X`, `K` the number of terms for `(ρ̂/θ)ᴷ`
    /// to reach 1/2 (or 2, above ρ̂), at most `terms`; None where more
    /// would be needed or a term is not finite. For `Z = Z_X + εZ_I`,
    /// `θZ − 𝒯(Z) = θ(X₀ − (𝒯/θ)ᴷ(X₀))` with `X₀ = X + εI`: near the
    /// Perron tuple `(𝒯/θ)ᴷ(X₀) ≈ (ρ/θ)ᴷX₀`, so the check's margin grows
    /// from `|1 − ρ/θ|` to about 1/2, and the components of `X` along the
    /// cluster of eigenvalues just below ρ (which an estimate of a large
    /// ring keeps, and which make `X − 𝒯(X)/θ` indefinite) are damped
    /// with it instead of having to be smaller than `|1 − ρ/θ|`; `εI`
    /// lifts the directions in which the Perron tuple is nearly singular
    /// (its eigenvalues span 5e-10 of its norm on the jammed ring of 300
    /// agents), so that the margin stands above the rounding bound.
    #[allow(clippy::type_complexity)]
    fn amplified(
        &self,
        x: &[Matrix],
        rho: f64,
        theta: f64,
        terms: usize,
    ) -> Option<(Vec<Matrix>, Vec<Matrix>)> {
        let q = (rho / theta).ln().abs();
        if !(q.is_finite() && q > 0.0) {
            return None;
        }
        let k = (std::f64::consts::LN_2 / q).ceil() as usize;
        if k > terms {
            return None;
        }
        let d = self.d;
        let sum_of = |x0: &[Matrix]| -> Option<Vec<Matrix>> {
            let mut work = Work::new(self, true);
            let mut term = vec![0.0; self.packed_len()];
            self.pack(x0, &mut term);
            let mut sum = term.clone();
            let mut next = vec![0.0; term.len()];
            for _ in 1..k {
                self.apply_packed(&term, &mut work, &mut next);
                self.amplified_applications
                    .set(self.amplified_applications.get() + 1);
                for ((t, n), s) in term.iter_mut().zip(&next).zip(sum.iter_mut()) {
                    *t = n / theta;
                    *s += *t;
                }
                if !term.iter().all(|v| v.is_finite()) {
                    return None;
                }
            }
            Some(self.unpack(&sum))
        };
        let eye: Vec<Matrix> = x.iter().map(|_| Matrix::identity(d, d)).collect();
        let zx = sum_of(x)?;
        let zi = sum_of(&eye)?;
        Some((zx, zi))
    }

    /// The first `Z = Z_X + ε·max|X|·Z_I` (`Coupled::amplified`, ε of
    /// [`AMPLIFIED_SHIFTS`]) that `check` verifies.
    fn amplified_tuple(
        &self,
        x: &[Matrix],
        rho: f64,
        theta: f64,
        check: &dyn Fn(&[Matrix]) -> bool,
    ) -> Option<Vec<Matrix>> {
        let (zx, zi) = self.amplified(x, rho, theta, AMPLIFIED_TERMS)?;
        let big = x
            .iter()
            .map(|m| crate::linalg::max_abs(m.as_ref()))
            .fold(0.0, f64::max);
        AMPLIFIED_SHIFTS.iter().find_map(|&eps| {
            let z: Vec<Matrix> = zx
                .iter()
                .zip(&zi)
                .map(|(a, b)| a + b * faer::Scale(eps * big))
                .collect();
            check(&z).then_some(z)
        })
    }

    /// [`Coupled::below_tuple`], or with an amplified tuple
    /// (`Coupled::amplified`) where that fails and `ρ̂ = rho` is far
    /// enough below θ (within [`AMPLIFIED_TERMS`]).
    pub fn below_or_amplified_tuple(&self, x: &[Matrix], rho: f64, theta: f64) -> Option<Vec<Matrix>> {
        self.below_tuple(x, theta)
            .or_else(|| self.amplified_below(x, rho, theta))
    }

    /// The amplified tuple that shows `ρ(𝒯) < θ`, where `ρ̂ = rho` is
    /// below θ and one verifies.
    fn amplified_below(&self, x: &[Matrix], rho: f64, theta: f64) -> Option<Vec<Matrix>> {
        (rho < theta)
            .then(|| self.amplified_tuple(x, rho, theta, &|z| self.margins_below(z, theta).is_some()))
            .flatten()
    }

    /// [`Coupled::at_least_tuple`], or with an amplified tuple where that
    /// fails and `ρ̂ = rho` is far enough above θ.
    pub fn at_least_or_amplified_tuple(&self, x: &[Matrix], rho: f64, theta: f64) -> Option<Vec<Matrix>> {
        self.at_least_tuple(x, theta).or_else(|| {
            (rho > theta)
                .then(|| self.amplified_tuple(x, rho, theta, &|z| self.margins_at_least(z, theta).is_some()))
                .flatten()
        })
    }

    /// [`Coupled::below`], or, where that fails (a singular `X`: a
    /// noise-free mode, a transient one), with the Lyapunov tuple
    /// `X = Σ_{k<K} 𝒯ᵏ(I)/θᵏ`, for which `θX − 𝒯(X) = θI − 𝒯ᴷ(I)/θᴷ⁻¹`
    /// (at most [`NEUMANN_TERMS`] terms: for θ well above ρ, the verdicts
    /// at θ = 1). The series is tried only where the estimate `rho` of
    /// ρ(𝒯) is far enough below θ for it to settle within those terms
    /// (`rho ≤ θ(1 − 15/K)`); closer to θ it would run all of them in vain.
    pub fn below_or_lyapunov(&self, x: &[Matrix], rho: f64, theta: f64) -> bool {
        self.below_or_lyapunov_tuple(x, rho, theta).is_some()
    }

    /// [`Coupled::below_or_lyapunov`] with the tuple that passed.
    pub fn below_or_lyapunov_tuple(&self, x: &[Matrix], rho: f64, theta: f64) -> Option<Vec<Matrix>> {
        if let Some(t) = self.below_tuple(x, theta) {
            return Some(t);
        }
        let settles = rho <= theta * (1.0 - 15.0 / NEUMANN_TERMS as f64);
        let every = vec![true; self.modes.len()];
        settles
            .then(|| self.lyapunov_sum(&every, theta, NEUMANN_TERMS))
            .flatten()
            .and_then(|sum| self.below_tuple(&sum, theta))
            .or_else(|| self.amplified_below(x, rho, theta))
    }

    /// Whether `ρ(𝒯) < θ` is verified with `X + εI` (module docs).
    ///
    /// Where some modes' parts of `X` are negligible (below 1e-13 of the
    /// total trace: transient modes, which the Perron vector leaves, with
    /// rounding-level parts of either sign), those parts are also replaced
    /// by small multiples of `Σ_k (𝒯_N/θ)ᵏ(I)`, `𝒯_N` the flows among
    /// those modes alone (`Coupled::lyapunov_sum`), which satisfy
    /// their own inequality whenever those modes decay faster than θ.
    pub fn below(&self, x: &[Matrix], theta: f64) -> bool {
        self.below_tuple(x, theta).is_some()
    }

    /// [`Coupled::below`] with the tuple that passed (`X + εI`, or with
    /// the transient modes' parts replaced).
    pub fn below_tuple(&self, x: &[Matrix], theta: f64) -> Option<Vec<Matrix>> {
        let d = self.d;
        let mean_diag = x.iter().map(trace).sum::<f64>() / (d * x.len()) as f64;
        let check = |xe: &[Matrix]| self.margins_below(xe, theta).is_some();
        for eps in [0.0, 1e-6, 1e-3] {
            let xe: Vec<Matrix> = x
                .iter()
                .map(|xt| {
                    Matrix::from_fn(d, d, |i, j| {
                        xt[(i, j)] + if i == j { eps * mean_diag } else { 0.0 }
                    })
                })
                .collect();
            if check(&xe) {
                return Some(xe);
            }
        }
        let total: f64 = x.iter().map(trace).sum();
        let negligible: Vec<bool> = x.iter().map(|xt| trace(xt) <= 1e-13 * total).collect();
        if !negligible.iter().any(|&n| n) || negligible.iter().all(|&n| n) {
            return None;
        }
        let z = self.lyapunov_sum(&negligible, theta, RESTRICTED_TERMS)?;
        let z_diag = z.iter().map(trace).sum::<f64>() / (d * x.len()) as f64;
        for eta in [1e-6, 1e-10, 1e-14] {
            let scale = eta * mean_diag / z_diag;
            let xe: Vec<Matrix> = x
                .iter()
                .zip(&z)
                .zip(&negligible)
                .map(|((xt, zt), &n)| if n { zt * faer::Scale(scale) } else { xt.clone() })
                .collect();
            if check(&xe) {
                return Some(xe);
            }
        }
        None
    }

    /// `Z = Σ_{k<K} (𝒯_N/θ)ᵏ(I)` on the modes `within` (zero on the
    /// others), `𝒯_N` the part of `𝒯` that maps those modes into
    /// themselves (all of `𝒯` when every mode is within), so that
    /// `θZ − 𝒯_N(Z) = θI − 𝒯_Nᴷ(I)/θᴷ⁻¹`; None when the terms do not fall
    /// below 1e-6 within `terms` (or overflow).
    fn lyapunov_sum(&self, within: &[bool], theta: f64, terms: usize) -> Option<Vec<Matrix>> {
        let d = self.d;
        let masked = |v: Vec<Matrix>| -> Vec<Matrix> {
            v.into_iter()
                .zip(within)
                .map(|(m, &w)| {
                    if w {
                        m * faer::Scale(1.0 / theta)
                    } else {
                        Matrix::zeros(d, d)
                    }
                })
                .collect()
        };
        let mut term: Vec<Matrix> = within
            .iter()
            .map(|&w| {
                if w {
                    Matrix::identity(d, d)
                } else {
                    Matrix::zeros(d, d)
                }
            })
            .collect();
        let mut sum = term.clone();
        for _ in 0..terms {
            term = masked(self.apply(&term));
            let big = term
                .iter()
                .map(|t| crate::linalg::max_abs(t.as_ref()))
                .fold(0.0, f64::max);
            if !big.is_finite() {
                return None;
            }
            for (sm, t) in sum.iter_mut().zip(&term) {
                *sm += t;
            }
            if big <= 1e-6 {
                return Some(sum);
            }
        }
        None
    }

    /// Whether `ρ(𝒯) ≥ θ` is verified with `X` (module docs).
    /// Modes whose part of `X` is negligible (below 1e-13 of the total
    /// trace: transient modes, which the Perron vector leaves) are set to
    /// exactly zero first, which any `X ⪰ 0` allows.
    pub fn at_least(&self, x: &[Matrix], theta: f64) -> bool {
        self.at_least_tuple(x, theta).is_some()
    }

    /// [`Coupled::at_least`] with the tuple that passed (the negligible
    /// parts zeroed).
    pub fn at_least_tuple(&self, x: &[Matrix], theta: f64) -> Option<Vec<Matrix>> {
        let d = self.d;
        let total: f64 = x.iter().map(trace).sum();
        let x: Vec<Matrix> = x
            .iter()
            .map(|xt| {
                if trace(xt) <= 1e-13 * total {
                    Matrix::zeros(d, d)
                } else {
                    xt.clone()
                }
            })
            .collect();
        self.margins_at_least(&x, theta).map(|_| x)
    }

    /// The verified margins `(a, b)` of `X_t ≻ 0` and `θX_t − 𝒯(X)_t ≻ 0`
    /// for every mode `t` (the smallest over the modes of the lower bounds
    /// of `verified_min_eigenvalue`: the diagonally scaled matrices), None
    /// where one of them is not shown.
    pub(crate) fn margins_below(&self, x: &[Matrix], theta: f64) -> Option<(f64, f64)> {
        let d = self.d;
        let (y, err) = self.apply_checked(x);
        let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
        for (xt, (yt, et)) in x.iter().zip(y.iter().zip(&err)) {
            a = a.min(verified_min_eigenvalue(xt, &Matrix::zeros(d, d))?);
            b = b.min(difference_margin(xt, yt, et, theta, -1.0)?);
        }
        Some((a, b))
    }

    /// The verified margins `(a, b)` of `X ⪰ 0` (every `X_t` exactly zero
    /// or `≻ 0`, not all zero) and `𝒯(X)_t − θX_t ≻ 0` for every mode `t`
    /// (where `X_t` and `𝒯(X)_t` are both exactly zero, `0 ⪰ 0` holds
    /// as it is); None where one of them is not shown. `a` is over the
    /// modes with `X_t ≠ 0`.
    pub(crate) fn margins_at_least(&self, x: &[Matrix], theta: f64) -> Option<(f64, f64)> {
        let d = self.d;
        let zero = |m: &Matrix| (0..d).all(|j| (0..d).all(|i| m[(i, j)] == 0.0));
        if x.iter().all(zero) {
            return None;
        }
        let (y, err) = self.apply_checked(x);
        let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
        for (xt, (yt, et)) in x.iter().zip(y.iter().zip(&err)) {
            if zero(xt) && zero(yt) {
                continue;
            }
            if !zero(xt) {
                a = a.min(verified_min_eigenvalue(xt, &Matrix::zeros(d, d))?);
            }
            b = b.min(difference_margin(xt, yt, et, theta, 1.0)?);
        }
        Some((a, b))
    }
}

/// The buffers of one application of `𝒯` ([`Coupled::apply_packed`]):
/// the unpacked tuple, each mode's products and values.
struct Work {
    tuple: Vec<Matrix>,
    scratch: Vec<Scratch>,
    values: Vec<Matrix>,
}

impl Work {
    /// The buffers for `op`, the unpacked tuple's only `with_tuple`.
    fn new(op: &Coupled, with_tuple: bool) -> Work {
        let (d, sn) = (op.d, op.modes.len());
        Work {
            tuple: if with_tuple {
                vec![Matrix::zeros(d, d); sn]
            } else {
                Vec::new()
            },
            scratch: (0..sn).map(|_| Scratch::new(d)).collect(),
            values: vec![Matrix::zeros(d, d); sn],
        }
    }
}

/// One packed symmetric matrix ([`Coupled::pack`]) into `m`.
fn unpack_into(c: &[f64], m: &mut Matrix) {
    let mut p = 0;
    for j in 0..m.ncols() {
        for i in 0..j {
            let val = c[p] * std::f64::consts::FRAC_1_SQRT_2;
            m[(i, j)] = val;
            m[(j, i)] = val;
            p += 1;
        }
        m[(j, j)] = c[p];
        p += 1;
    }
}

/// A verified margin of `sign·(Y − θX) ≻ 0` (None: not shown), `Y = 𝒯(X)_t` formed with the
/// entrywise error `err` (the subtraction's rounding added): `sign = −1`
/// for `θX − 𝒯(X) ≻ 0` ([`Coupled::below`]), `+1` for `𝒯(X) − θX`
/// ([`Coupled::at_least`]).
fn difference_margin(x: &Matrix, y: &Matrix, err: &Matrix, theta: f64, sign: f64) -> Option<f64> {
    let d = x.nrows();
    let s = Matrix::from_fn(d, d, |i, j| sign * (y[(i, j)] - theta * x[(i, j)]));
    let e = Matrix::from_fn(d, d, |i, j| {
        err[(i, j)] + 2.0 * f64::EPSILON * ((theta * x[(i, j)]).abs() + y[(i, j)].abs())
    });
    verified_min_eigenvalue(&s, &e)
}

fn trace(m: &Matrix) -> f64 {
    (0..m.nrows()).map(|i| m[(i, i)]).sum()
}

fn normalise(x: &mut [Matrix]) {
    let t: f64 = x.iter().map(trace).sum();
    if t > 0.0 && t.is_finite() {
        for xt in x.iter_mut() {
            *xt *= faer::Scale(1.0 / t);
        }
    }
}

/// The relative residual of a loose estimate ([`Coupled::perron`]).
pub const LOOSE: f64 = 1e-12;

/// The most terms of an amplified tuple (`Coupled::amplified`): its
/// two sums cost twice as many applications (on the jammed ring of 300
/// agents the verdict at θ = 1 needs 3 224, 25 s).
pub const AMPLIFIED_TERMS: usize = 4000;

/// The shifts `ε` tried in an amplified tuple, largest first (relative
/// to `max|X|`). On the jammed ring of 300 agents 1e-1 to 1e-3 leave
/// `Z − 𝒯(Z)` indefinite (the identity's share of the Perron direction
/// is large), 1e-4 gives it the least eigenvalue 8e-7 of a largest 0.39.
const AMPLIFIED_SHIFTS: [f64; 6] = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 0.0];

/// The packed length from which a stalled Arnoldi run's best pair is the
/// estimate ([`Coupled::perron_within`]): from there an application takes
/// a millisecond or more and the power method's [`MAX_ITERATIONS`] many
/// seconds to minutes. Below it the power method from the start finishes
/// instead; it is the surer of the two at a defective root (a mode whose
/// graph splits for good leaves a Jordan block at 1, where the stalled
/// pair of a 4-agent network was 0.9999933, the power method within 1e-6 of 1:
/// `tests/markov.rs::a_rarely_visited_disconnected_mode_keeps_consensus`).
const FALLBACK_LENGTH: usize = 1 << 17;

/// Relative widths tried for the verified brackets, narrowest first (the
/// 3's: on a ring of 200 agents the s* bracket's checks hold only from a
/// few percent, where the step from 1e-2 to 1e-1 lost most of it).
const WIDTHS: [f64; 9] = [1e-11, 1e-9, 1e-7, 1e-5, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1];

/// How [`s_star`] estimates ρ: the operator, a warm start, a counter.
type EstimateFn<'a> = dyn Fn(&Coupled, Option<Vec<Matrix>>, Option<f64>, &mut usize) -> Estimate + 'a;

/// One analysis at a variance scale: `ρ̂` and its `X`.
struct Estimate {
    rho: f64,
    x: Vec<Matrix>,
}

/// The exact analysis of the scenario's switching network with the gain
/// `αK` (module docs).
pub fn analyze(s: &Scenario, alpha: f64, k: &Matrix) -> SwitchingReport {
    analyze_on(s, alpha, k, true)
}

/// [`analyze`] on the general path only (Arnoldi on the coupled operator)
/// even where the modes share their graph: the second algorithm the
/// shared-mean path is compared with.
pub fn analyze_coupled(s: &Scenario, alpha: f64, k: &Matrix) -> SwitchingReport {
    analyze_on(s, alpha, k, false)
}

fn analyze_on(s: &Scenario, alpha: f64, k: &Matrix, shared_path: bool) -> SwitchingReport {
    let start = Instant::now();
    let sw = s.markov.as_ref().expect("a switching scenario");
    let d = (s.graph.agents() - 1) * s.agent.states();
    let mut report = SwitchingReport {
        skipped: None,
        modes: sw.modes.iter().map(|m| m.name.clone()).collect(),
        stationary: sw.stationary(),
        warnings: sw.warnings(),
        dimension: d,
        rho: f64::NAN,
        rho_lower: 0.0,
        rho_upper: None,
        mean_square_stable: None,
        s_star: None,
        s_star_bracket: None,
        s_star_unbounded: false,
        iterations: 0,
        method: "coupled operator".into(),
        critical_transition: None,
        seconds: 0.0,
        certificate: None,
        certificate_file: None,
    };
    if d > DENSE_LIMIT {
        report.skipped = Some(format!(
            "(N − 1)·n = {d} exceeds {DENSE_LIMIT}: the coupled operator of a switching network is formed densely, mode by mode"
        ));
        return report;
    }
    let pi = report.stationary.clone();
    let at = |scale: f64| Coupled::of(s, sw, alpha, k, scale);
    let op = match at(1.0) {
        Ok(op) => op,
        Err(e) => {
            report.skipped = Some(e);
            return report;
        }
    };
    let operators: Vec<Operator> = sw
        .modes
        .iter()
        .map(|m| mode_operator(s, &m.graph, &m.channels, alpha, k, 1.0))
        .collect();
    if shared_path
        && let Some(sh) = shared::SharedMean::of(&operators, &sw.transition)
        && analyze_shared(&mut report, s, sw, alpha, k, &sh, &op, &at)
    {
        report.seconds = start.elapsed().as_secs_f64();
        return report;
    }
    let est = |op: &Coupled, warm: Option<Vec<Matrix>>, tol: Option<f64>, its: &mut usize| {
        let (rho, x, n) = op.perron_within(warm, &pi, tol);
        *its += n;
        Estimate { rho, x }
    };
    let mut its = 0;
    let e = est(&op, None, None, &mut its);
    report.rho = e.rho;
    for w in WIDTHS {
        if report.rho_upper.is_none()
            && op
                .below_or_amplified_tuple(&e.x, e.rho, e.rho * (1.0 + w))
                .is_some()
        {
            report.rho_upper = Some(e.rho * (1.0 + w));
        }
        if report.rho_lower == 0.0
            && op
                .at_least_or_amplified_tuple(&e.x, e.rho, e.rho * (1.0 - w))
                .is_some()
        {
            report.rho_lower = e.rho * (1.0 - w);
        }
        if report.rho_upper.is_some() && report.rho_lower > 0.0 {
            break;
        }
    }
    // The verdict at θ = 1 with the tuple that shows it, the likelier
    // side first; then the certificate file, checked as `rcons verify`
    // checks it.
    let below = |op: &Coupled| {
        op.below_or_lyapunov_tuple(&e.x, e.rho, 1.0)
            .map(|x| ("lyapunov", x))
    };
    let above = |op: &Coupled| {
        op.at_least_or_amplified_tuple(&e.x, e.rho, 1.0)
            .map(|x| ("unstable", x))
    };
    let shown = if e.rho < 1.0 {
        below(&op).or_else(|| above(&op))
    } else {
        above(&op).or_else(|| below(&op))
    };
    certify(&mut report, s, sw, alpha, k, &shown);
    its += op.amplified_applications.get();
    s_star(&mut report, &at, &est, Estimate { rho: e.rho, x: e.x }, &mut its);
    report.iterations = its;
    report.seconds = start.elapsed().as_secs_f64();
    report
}

/// The verdict from the tuple that shows it, its certificate file
/// checked as `rcons verify` checks it (the file kept when it holds).
fn certify(
    report: &mut SwitchingReport,
    s: &Scenario,
    sw: &MarkovSwitching,
    alpha: f64,
    k: &Matrix,
    shown: &Option<(&str, Vec<Matrix>)>,
) {
    report.mean_square_stable = match shown {
        Some((kind, _)) => Some(*kind == "lyapunov"),
        None if report.rho_upper.is_some_and(|u| u <= 1.0) => Some(true),
        None if report.rho_lower >= 1.0 => Some(false),
        None => None,
    };
    if let Some((kind, x)) = shown {
        let operators = sw
            .modes
            .iter()
            .map(|m| mode_operator(s, &m.graph, &m.channels, alpha, k, 1.0))
            .collect();
        let mut file = certificate::file_of(kind, &report.modes, operators, &sw.transition, x);
        if let Ok(v) = certificate::verify(&file) {
            if let Some(m) = v.margin {
                file.margin = m;
            }
            if v.holds {
                report.certificate_file = Some(file);
            }
            report.certificate = Some(v);
        }
    }
}

/// The narrowest of [`WIDTHS`] at which `check` holds (a check that
/// holds at a width holds, as a rule, at the wider ones), the first probe
/// at 1e-5, where most networks' checks first hold: where it holds,
/// narrower one width at a time while they hold (two probes where 1e-7
/// fails, the common case: the s* bracket's ends of
/// `examples/markov/four-modes-100.toml`, where a bisection over the
/// narrower widths took three); where it fails, by bisection over the
/// wider ones (a failing check can be dear: the amplified sums of
/// [`Coupled::amplified`]; one at a time outwards took
/// `examples/markov/bursty-loss-300.toml`, whose ρ and s* brackets are
/// 1e-2 and 1e-1 wide, from 1 954 applications to 3 648).
fn narrowest(check: &mut dyn FnMut(f64) -> bool) -> Option<f64> {
    let first = WIDTHS.iter().position(|&w| w == 1e-5).expect("1e-5 is a width");
    if check(WIDTHS[first]) {
        let mut pass = WIDTHS[first];
        for &w in WIDTHS[..first].iter().rev() {
            if !check(w) {
                break;
            }
            pass = w;
        }
        return Some(pass);
    }
    let mut pass = None;
    let (mut a, mut b) = (first + 1, WIDTHS.len());
    while a < b {
        let m = (a + b) / 2;
        if check(WIDTHS[m]) {
            pass = Some(WIDTHS[m]);
            b = m;
        } else {
            a = m + 1;
        }
    }
    pass
}

/// [`analyze`] where the modes share their mean closed loop
/// ([`shared`]): the estimates and tuples through the noise coordinates,
/// every bracket and verdict checked on `op` as on the general path
/// (upper ends and Lyapunov verdicts from `(θ − 𝒯)⁻¹(I)`, lower ends and
/// instability from the Perron tuple). False (the report untouched)
/// where the mean dynamics are not stable or the first estimate fails
/// (the noise does not reach the slowest mean mode): the general path
/// then runs.
#[allow(clippy::too_many_arguments)]
fn analyze_shared(
    report: &mut SwitchingReport,
    s: &Scenario,
    sw: &MarkovSwitching,
    alpha: f64,
    k: &Matrix,
    sh: &shared::SharedMean,
    op: &Coupled,
    at: &dyn Fn(f64) -> Result<Coupled, String>,
) -> bool {
    let mut its = 0;
    if sh.mean_radius >= 1.0 {
        return false;
    }
    let Some((rho, x)) = sh.perron_tuple(1.0, &mut its) else {
        return false;
    };
    report.method = "noise coordinates".into();
    report.rho = rho;
    let below_at = |op: &Coupled, theta: f64, scale: f64, its: &mut usize| {
        let z = sh.lyapunov_tuple(theta, scale, its);
        z.and_then(|z| op.below_tuple(&z, theta))
    };
    let upper = narrowest(&mut |w| below_at(op, rho * (1.0 + w), 1.0, &mut its).is_some());
    report.rho_upper = upper.map(|w| rho * (1.0 + w));
    let lower = narrowest(&mut |w| op.at_least_or_amplified_tuple(&x, rho, rho * (1.0 - w)).is_some());
    report.rho_lower = lower.map_or(0.0, |w| rho * (1.0 - w));
    let shown = if rho < 1.0 {
        below_at(op, 1.0, 1.0, &mut its)
            .or_else(|| op.below_or_lyapunov_tuple(&x, rho, 1.0))
            .map(|t| ("lyapunov", t))
    } else {
        op.at_least_or_amplified_tuple(&x, rho, 1.0)
            .map(|t| ("unstable", t))
    };
    certify(report, s, sw, alpha, k, &shown);
    its += op.amplified_applications.get();
    // s*: ρ(M_s(1)) = 1 (the mean dynamics stable); its bracket's ends
    // checked: below from (I − 𝒯_s)⁻¹(I), above from the Perron tuple.
    if let Some(s_hat) = sh.s_star(&mut its) {
        if s_hat > S_STAR_LIMIT {
            report.s_star_unbounded =
                at(S_STAR_LIMIT).is_ok_and(|o| below_at(&o, 1.0, S_STAR_LIMIT, &mut its).is_some());
        } else {
            report.s_star = Some(s_hat);
            let low = narrowest(&mut |w| {
                let sl = s_hat * (1.0 - w);
                at(sl).is_ok_and(|o| below_at(&o, 1.0, sl, &mut its).is_some())
            });
            let high = narrowest(&mut |w| {
                let shi = s_hat * (1.0 + w);
                let Some((r, xh)) = sh.perron_tuple(shi, &mut its) else {
                    return false;
                };
                at(shi).is_ok_and(|o| {
                    let holds = o.at_least_or_amplified_tuple(&xh, r, 1.0).is_some();
                    its += o.amplified_applications.get();
                    holds
                })
            });
            if let (Some(a), Some(b)) = (low, high) {
                report.s_star_bracket = Some([s_hat * (1.0 - a), s_hat * (1.0 + b)]);
            }
        }
    }
    report.iterations = its;
    true
}

/// The tolerance of a steering estimate in the s* search between ends
/// with `ln ρ̂ = f_lo, f_hi`: `10⁻⁴·min(|f_lo|, |f_hi|)`, within
/// `[LOOSE, 1e-6]`. With the extrapolated warm starts ([`WarmStarts`])
/// this took `examples/markov/four-modes-100.toml` from 3 506
/// applications to 3 208, variants of 60 and 80 agents from 2 363 to
/// 2 030 and 2 820 to 2 679, the same brackets (`10⁻⁵`, at most 1e-7,
/// before; `10⁻³`, at most 1e-6: 3 355, 2 198, 2 798).
fn rough(f_lo: f64, f_hi: f64) -> f64 {
    (1e-4 * f_lo.abs().min(f_hi.abs())).clamp(LOOSE, 1e-6)
}

/// The Perron tuples of the last few points of a one-parameter search (s*,
/// a critical transition probability), for warm starts extrapolated in
/// the parameter: away from a crossing of eigenvalues the Perron tuple is
/// a smooth function of it, so the parabola through the tuples of three
/// nearby points (Lagrange), or the line through two, starts Arnoldi
/// nearer the new Perron tuple than the nearest point's own tuple does.
/// On `examples/markov/four-modes-100.toml` the s* bracket's end checks
/// took 25 to 42 applications each instead of 176 to 209 (each from the
/// tuple of the nearest end before), the search 3 536 in all instead of
/// 4 651, the same brackets. Points closer to the nearest one than a
/// quarter of the distance to the new point are passed over: their
/// difference, divided by that spacing, would magnify the estimates'
/// errors.
struct WarmStarts(Vec<(f64, Vec<Matrix>)>);

impl WarmStarts {
    /// Points kept (each a tuple of `S` matrices `d × d`).
    const KEPT: usize = 4;

    fn new(p: f64, x: &[Matrix]) -> WarmStarts {
        WarmStarts(vec![(p, x.to_vec())])
    }

    fn push(&mut self, p: f64, x: &[Matrix]) {
        if self.0.len() >= Self::KEPT {
            self.0.remove(0);
        }
        self.0.push((p, x.to_vec()));
    }

    /// The start at `p`.
    fn at(&self, p: f64) -> Vec<Matrix> {
        let mut by: Vec<&(f64, Vec<Matrix>)> = self.0.iter().collect();
        by.sort_by(|a, b| (a.0 - p).abs().total_cmp(&(b.0 - p).abs()));
        let (pa, xa) = (by[0].0, &by[0].1);
        let far = 0.25 * (p - pa).abs();
        let spaced = |q: f64, from: &[f64]| from.iter().all(|&r| (q - r).abs() >= far && q != r);
        let Some(&&(pb, ref xb)) = by[1..].iter().find(|e| spaced(e.0, &[pa])) else {
            return xa.clone();
        };
        let combine = |w: &[(f64, &Vec<Matrix>)]| -> Vec<Matrix> {
            (0..xa.len())
                .map(|t| {
                    let mut m = w[0].1[t].clone() * faer::Scale(w[0].0);
                    for (wi, xi) in &w[1..] {
                        m += xi[t].clone() * faer::Scale(*wi);
                    }
                    m
                })
                .collect()
        };
        if let Some(&&(pc, ref xc)) = by[1..].iter().find(|e| spaced(e.0, &[pa, pb])) {
            let l = |u: f64, v: f64, w: f64| (p - v) * (p - w) / ((u - v) * (u - w));
            return combine(&[(l(pa, pb, pc), xa), (l(pb, pa, pc), xb), (l(pc, pa, pb), xc)]);
        }
        let t = (p - pa) / (pb - pa);
        combine(&[(1.0 - t, xa), (t, xb)])
    }
}

/// A steering estimate of a one-parameter search: rough to `tol`, which
/// tells the side of 1 and steers as well as a loose one in fewer
/// applications; where its value comes out within a thousand times `tol`
/// of ρ̂ = 1 it is redone loose from its own vector.
fn steer(est: &EstimateFn<'_>, op: &Coupled, start: Vec<Matrix>, tol: f64, its: &mut usize) -> Estimate {
    let e = est(op, Some(start), Some(tol), its);
    if tol > LOOSE && e.rho.max(1e-300).ln().abs() <= 1e3 * tol {
        est(op, Some(e.x), Some(LOOSE), its)
    } else {
        e
    }
}

/// Fills `ŝ*` and its verified bracket: `ρ̂(s)` is increasing in `s`;
/// bracketed by doubling, then inverse Möbius interpolation on `ln ρ̂`
/// inside the bracket, each estimate started from the tuples of the
/// points nearby ([`WarmStarts`]).
fn s_star(
    report: &mut SwitchingReport,
    at: &dyn Fn(f64) -> Result<Coupled, String>,
    est: &EstimateFn<'_>,
    at_one: Estimate,
    its: &mut usize,
) {
    let f_of = |r: f64| r.max(1e-300).ln();
    let steer = |op: &Coupled, start: Vec<Matrix>, tol: f64, its: &mut usize| steer(est, op, start, tol, its);
    // Bracket [lo, hi] with ρ̂(lo) < 1 ≤ ρ̂(hi), f = ln ρ̂, by doubling
    // from s = 1 (whose strict estimate is at hand). s = 0 is estimated
    // only where ρ̂(1) ≥ 1: otherwise ρ(0) ≤ ρ(1) < 1 (the noise terms are
    // positive), and s = 1 is the first end.
    let (mut lo, mut hi, mut f_lo, x_lo, mut known) = if at_one.rho < 1.0 {
        (1.0f64, 2.0f64, f_of(at_one.rho), at_one.x, None)
    } else {
        let Ok(zero) = at(0.0) else { return };
        // Only the side of 1 matters here (and ln ρ̂(0) as the first end).
        let e0 = steer(
            &zero,
            at_one.x.clone(),
            rough(f_of(at_one.rho), f_of(at_one.rho)),
            its,
        );
        if e0.rho >= 1.0 {
            // Even the noise-free switching network does not reach
            // consensus (switching between modes whose mean dynamics are
            // each stable can do that): s* = 0, verified where ρ(𝒯₀) ≥ 1
            // checks, an estimate otherwise (a four-mode ring of 300
            // agents: ρ̂(0) = 1.0001, beyond the amplified sums' reach).
            report.s_star = Some(0.0);
            let e0 = est(&zero, Some(e0.x), Some(LOOSE), its);
            if zero.at_least_or_amplified_tuple(&e0.x, e0.rho, 1.0).is_some() {
                report.s_star_bracket = Some([0.0, 0.0]);
            }
            *its += zero.amplified_applications.get();
            return;
        }
        (0.0, 1.0, f_of(e0.rho), e0.x, Some(at_one))
    };
    // Every (s, ln ρ̂(s)) estimated, in order: the interpolation's points.
    let mut points = vec![(lo, f_lo)];
    // Every estimate starts from the tuples of the points nearby.
    let mut starts = WarmStarts::new(lo, &x_lo);
    let f_hi;
    loop {
        let Ok(op) = at(hi) else { return };
        let e = match known.take() {
            Some(e) => e,
            None => steer(&op, starts.at(hi), rough(f_lo, f_lo), its),
        };
        let rho = e.rho;
        starts.push(hi, &e.x);
        points.push((hi, f_of(rho)));
        if rho >= 1.0 {
            f_hi = f_of(rho);
            break;
        }
        lo = hi;
        f_lo = f_of(rho);
        if hi >= S_STAR_LIMIT {
            report.s_star_unbounded = op.below_or_lyapunov(&e.x, rho, 1.0);
            *its += op.amplified_applications.get();
            return;
        }
        hi *= 2.0;
    }
    // The root of ln ρ̂(s) in [lo, hi] ([`root`]), each estimate started
    // from the tuples of the points nearby.
    let Some((lo, hi)) = root(&mut points, (lo, f_lo), (hi, f_hi), &mut |m, tol| {
        let op = at(m).ok()?;
        let e = steer(&op, starts.at(m), tol, its);
        starts.push(m, &e.x);
        Some(f_of(e.rho))
    }) else {
        return;
    };
    let s_hat = 0.5 * (lo + hi);
    report.s_star = Some(s_hat);
    // Verified ends: ρ < 1 below, ρ ≥ 1 above, each from an estimate to
    // the relative residual `end_tol(w)` (the checks verify the tuple,
    // whatever its accuracy: on the jammed rings of 100 and 200 agents
    // and four-modes-100 strict estimates gave the same brackets as
    // loose ones in 3 745, 11 107 and 5 864 applications against 3 317,
    // 8 902 and 5 560; `10⁻⁵·w` instead of `LOOSE` at width w the same
    // brackets again on four-modes-100 and three smaller variants, 5 447
    // applications instead of 5 789; `10⁻³·w` widened four-modes-100's
    // bracket from 1e-5 to 1e-3), at the narrowest width of WIDTHS
    // ([`narrowest`]).
    let low = narrowest(&mut |w| {
        let sl = s_hat * (1.0 - w);
        at(sl).is_ok_and(|op| {
            let e = est(&op, Some(starts.at(sl)), Some(end_tol(w)), its);
            let holds = op.below_or_lyapunov(&e.x, e.rho, 1.0);
            *its += op.amplified_applications.get();
            holds
        })
    })
    .map(|w| s_hat * (1.0 - w));
    let high = narrowest(&mut |w| {
        let sh = s_hat * (1.0 + w);
        at(sh).is_ok_and(|op| {
            let e = est(&op, Some(starts.at(sh)), Some(end_tol(w)), its);
            let holds = op.at_least_or_amplified_tuple(&e.x, e.rho, 1.0).is_some();
            *its += op.amplified_applications.get();
            holds
        })
    })
    .map(|w| s_hat * (1.0 + w));
    if let (Some(a), Some(b)) = (low, high) {
        report.s_star_bracket = Some([a, b]);
    }
}

/// The root of an increasing `g` (ln ρ̂ along a parameter, or its
/// negative) in `[lo, hi]`, `g(lo) < 0 ≤ g(hi)`, by inverse Möbius
/// interpolation through the last three of `points` (every `(p, g(p))`
/// estimated so far, in order: [`inverse_mobius`]), kept inside the
/// bracket, a bisection where two steps in a row have not halved `|g|`,
/// and a least step of `tol1` (so that the bracket closes from both
/// sides). `eval(p, tol)` estimates `g(p)` to the relative residual `tol`
/// ([`rough`] of the bracket's ends), None where it cannot. Returns the
/// final bracket, one point where `|g| ≤ 1e-11`.
///
/// In the s* search the doubling's last step multiplies `|g|` (across
/// the flat stretch where the mean dynamics hold ρ̂ near ρ₀, then steeply
/// past s*), so the first step is as a rule a bisection. Brent's method
/// (zeroin, with the same Möbius interpolation in place of its
/// quadratic), used before, took nine steps on
/// examples/markov/four-modes-100.toml where this takes seven (4 651
/// applications in all instead of 5 164; 3 052 instead of 3 471 and
/// 3 546 instead of 4 070 on two smaller variants, 1 227 instead of 1 193
/// on a 30-agent one): its first step had only the bracket's ends, a
/// secant across the flat stretch.
fn root(
    points: &mut Vec<(f64, f64)>,
    (mut lo, mut f_lo): (f64, f64),
    (mut hi, mut f_hi): (f64, f64),
    eval: &mut dyn FnMut(f64, f64) -> Option<f64>,
) -> Option<(f64, f64)> {
    for _ in 0..100 {
        // ρ̂ is known to a few 1e-12: closer than 1e-9 in s is noise.
        let tol1 = 0.5e-9 * hi.abs();
        let width = hi - lo;
        if width <= 2.0 * tol1 {
            break;
        }
        let inside = |m: f64| m > lo && m < hi;
        let secant = lo - f_lo * width / (f_hi - f_lo);
        // Two steps in a row that did not halve |g|: bisect.
        let stuck = points.len() >= 3 && {
            let n = points.len();
            let a = |k: usize| points[k].1.abs();
            a(n - 1) > 0.5 * a(n - 2) && a(n - 2) > 0.5 * a(n - 3)
        };
        let mut m = if stuck {
            0.5 * (lo + hi)
        } else {
            match points.len() {
                n if n >= 3 => inverse_mobius([
                    (points[n - 3].1, points[n - 3].0),
                    (points[n - 2].1, points[n - 2].0),
                    (points[n - 1].1, points[n - 1].0),
                ]),
                _ => None,
            }
            .filter(|&m| inside(m))
            .unwrap_or(if inside(secant) { secant } else { 0.5 * (lo + hi) })
        };
        // A least step from the last point, toward the far end.
        let last = points.last().map_or(m, |p| p.0);
        if (m - last).abs() < tol1 {
            m = if (last - lo) < (hi - last) {
                last + tol1
            } else {
                last - tol1
            };
        }
        m = m.clamp(lo + 0.5 * tol1, hi - 0.5 * tol1);
        let f = eval(m, rough(f_lo, f_hi))?;
        points.push((m, f));
        // The loose estimates carry errors up to about 1e-11 (Ritz values
        // of a non-normal operator): closer than that to ρ̂ = 1, the sign
        // of ln ρ̂ means nothing.
        if f.abs() <= 1e-11 {
            return Some((m, m));
        }
        if f < 0.0 {
            (lo, f_lo) = (m, f);
        } else {
            (hi, f_hi) = (m, f);
        }
    }
    Some((lo, hi))
}

/// The relative residual of the estimates at the ends of a bracket of
/// relative width `w` (s*, a critical transition probability).
fn end_tol(w: f64) -> f64 {
    (1e-5 * w).clamp(LOOSE, 1e-8)
}

/// The value at `f = 0` of the Möbius function `s(f) = (g₀ + g₁f)/(1 + hf)`
/// through three points `(f, s)`: `g₀`, from `g₀ + g₁fᵢ − h·fᵢsᵢ = sᵢ`
/// (Cramer's rule). None where the points do not determine it (to
/// rounding).
///
/// Why a Möbius function: `ρ(𝒯₀ + s𝒩) = θ` (θ above the mean part's
/// radius ρ₀) exactly where `s·μ(θ) = 1`, `μ(θ) = ρ(𝒩(θ − 𝒯₀)⁻¹)`, which
/// has a pole at ρ₀: `μ(θ) ≈ a/(θ − ρ₀) + b`, so `s ≈ (θ − ρ₀)/(a + b(θ − ρ₀))`,
/// a Möbius function of θ (and, near θ = 1, of `f = ln θ`). A quadratic
/// in f (Brent's inverse interpolation) fits that pole badly.
fn inverse_mobius(points: [(f64, f64); 3]) -> Option<f64> {
    let rows = points.map(|(f, s)| [1.0, f, -f * s]);
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(rows);
    let mut m0 = rows;
    for (row, (_, s)) in m0.iter_mut().zip(points) {
        row[0] = s;
    }
    let g0 = det(m0) / d;
    // Points that (nearly) repeat leave the system singular to rounding.
    let scale: f64 = rows
        .iter()
        .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
        .product();
    (d.abs() > 1e-12 * scale && g0.is_finite()).then_some(g0)
}

/// [`critical_transition`] where the modes share their mean closed loop
/// at every probability ([`shared`]): the side of 1 from `ρ(M(1))`
/// (`ρ(𝒯) < 1 ⟺ ρ(M(1)) < 1`), its root found by [`root`]; the
/// bracket's ends checked on the dense operator, the stable side from
/// `(I − 𝒯)⁻¹(I)`, the other from the Perron tuple. None where the path
/// does not apply (the general one then runs).
fn critical_transition_shared(
    operators: &[Operator],
    from: usize,
    to: usize,
    top: f64,
    transition: &dyn Fn(f64) -> Vec<Vec<f64>>,
    at: &dyn Fn(f64) -> Result<Coupled, String>,
) -> Option<CriticalTransition> {
    // The eigenbasis and the terms once; each probability only changes
    // the chain.
    let base = shared::SharedMean::of(operators, &transition(0.0))?;
    let shared_at = |p: f64| Some(base.with_transition(&transition(p))).filter(|sh| sh.mean_radius < 1.0);
    let mut its = 0;
    // ln ρ(M(1)) at p: negative where consensus holds.
    let side = |p: f64, its: &mut usize| -> Option<f64> {
        let sh = shared_at(p)?;
        let ker = sh.kernel(1.0)?;
        let (mu, _) = sh.perron(&ker, 1.0, None, its)?;
        Some(mu.max(1e-300).ln())
    };
    let (f_lo, f_hi) = (side(0.0, &mut its)?, side(top, &mut its)?);
    let stable_at = |p: f64, its: &mut usize| -> Option<bool> {
        let sh = shared_at(p)?;
        let op = at(p).ok()?;
        if sh
            .lyapunov_tuple(1.0, 1.0, its)
            .and_then(|z| op.below_tuple(&z, 1.0))
            .is_some()
        {
            return Some(true);
        }
        let (rho, x) = sh.perron_tuple(1.0, its)?;
        op.at_least_tuple(&x, 1.0).filter(|_| rho >= 1.0).map(|_| false)
    };
    let mut out = CriticalTransition {
        from,
        to,
        range: [0.0, top],
        value: None,
        bracket: None,
        stable_at_ends: [stable_at(0.0, &mut its), stable_at(top, &mut its)],
    };
    if (f_lo < 0.0) == (f_hi < 0.0) {
        return Some(out);
    }
    // The root of ±ln ρ(M(1)), negative on the side of p = 0 ([`root`]).
    let sign = if f_lo < 0.0 { 1.0 } else { -1.0 };
    let mut points = vec![(0.0, sign * f_lo), (top, sign * f_hi)];
    let (a, b) = root(
        &mut points,
        (0.0, sign * f_lo),
        (top, sign * f_hi),
        &mut |m, _| side(m, &mut its).map(|f| sign * f),
    )?;
    let p_hat = 0.5 * (a + b);
    out.value = Some(p_hat);
    let stable_low = f_lo < 0.0;
    let ends = |w: f64| [(p_hat - w * top).max(0.0), (p_hat + w * top).min(top)];
    out.bracket = narrowest(&mut |w| {
        let [pa, pb] = ends(w);
        stable_at(pa, &mut its) == Some(stable_low) && stable_at(pb, &mut its) == Some(!stable_low)
    })
    .map(ends);
    Some(out)
}

/// The exact `D(k)`, `k = 0..=steps`, of a switching network from the
/// initial states `x0` (a random start: its covariance) and the scenario's
/// initial mode distribution: `X_t(0) = P(θ(0) = t)·E[e(0)e(0)ᵀ]`,
/// `X(k+1) = 𝒯(X(k))`, and `D(k) = Σ_t (tr X_t − ‖Σ_i e_i‖²-part/N)`
/// (`tr X_t` alone for leader-follower networks, whose `D` is measured
/// from the leader), in the coordinates `e_i = x_i − x_1`.
///
/// # Errors
/// A mode whose operator cannot be formed, or `(N − 1)·n` beyond
/// [`DENSE_LIMIT`].
pub fn mean_square_trajectory(
    s: &Scenario,
    alpha: f64,
    k: &Matrix,
    x0: &crate::scenario::InitialState,
    steps: usize,
) -> Result<Vec<f64>, String> {
    let sw = s.markov.as_ref().ok_or("not a switching network")?;
    let (na, n) = (s.graph.agents(), s.agent.states());
    let d = (na - 1) * n;
    if d > DENSE_LIMIT {
        return Err(format!("(N − 1)·n = {d} exceeds {DENSE_LIMIT}"));
    }
    let op = Coupled::of(s, sw, alpha, k, 1.0)?;
    let c = match x0 {
        crate::scenario::InitialState::Given(v) => {
            let e: Vec<f64> = (1..na)
                .flat_map(|i| (0..n).map(move |r| v[i][r] - v[0][r]))
                .collect();
            Matrix::from_fn(d, d, |i, j| e[i] * e[j])
        }
        crate::scenario::InitialState::Random { scale } => {
            // e_i = x_i − x_1 with independent N(0, scale²) components:
            // Cov(e_i, e_j) = scale²(δ_ij + 1) per component.
            let v = scale * scale;
            Matrix::from_fn(d, d, |i, j| {
                if i % n != j % n {
                    0.0
                } else if i == j {
                    2.0 * v
                } else {
                    v
                }
            })
        }
    };
    let leader = s.graph.topology() == crate::graph::Topology::LeaderFollower;
    let disagreement = |x: &[Matrix]| -> f64 {
        x.iter()
            .map(|xt| {
                let tr = trace(xt);
                if leader {
                    return tr;
                }
                let mut sum = 0.0;
                for i in 0..na - 1 {
                    for j in 0..na - 1 {
                        for r in 0..n {
                            sum += xt[(i * n + r, j * n + r)];
                        }
                    }
                }
                tr - sum / na as f64
            })
            .sum()
    };
    let mut x: Vec<Matrix> = sw.initial.iter().map(|&p| &c * faer::Scale(p)).collect();
    let mut out = Vec::with_capacity(steps + 1);
    out.push(disagreement(&x));
    for _ in 0..steps {
        x = op.apply(&x);
        out.push(disagreement(&x));
    }
    Ok(out)
}

/// The critical value of one transition probability ([`critical_transition`]).
#[derive(Debug, Clone, Serialize)]
pub struct CriticalTransition {
    /// The modes `i → j` (1-based, as in `markov.transition[i][j]`).
    pub from: usize,
    /// The mode entered.
    pub to: usize,
    /// The range searched: `p_ij` from 0 to `p_ij + p_ii` (the row kept
    /// stochastic by its diagonal).
    pub range: [f64; 2],
    /// The boundary found, where `ρ̂ = 1` (None: no change of verdict in
    /// the range).
    pub value: Option<f64>,
    /// A verified bracket `[a, b]`, `a < b`: the verdict is checked at both
    /// ends, consensus on one side and none on the other.
    pub bracket: Option<[f64; 2]>,
    /// The verdicts at the ends of the range (`None`: undecided).
    pub stable_at_ends: [Option<bool>; 2],
}

/// The value of `p_ij` (`i ≠ j`, 1-based) at which mean-square consensus
/// of the switching network is lost or gained, the row kept stochastic by
/// `p_ii`: the root of `ln ρ̂(p)` between the ends of the range (which
/// must have different verdicts; one crossing assumed), by inverse Möbius
/// steps safeguarded by bisection, as the s* search finds `ŝ*`; then a
/// verified bracket. `rcons analyze --critical-transition i,j`.
///
/// # Errors
/// Indices out of range or equal, or a mode that cannot be formed.
pub fn critical_transition(
    s: &Scenario,
    alpha: f64,
    k: &Matrix,
    from: usize,
    to: usize,
) -> Result<CriticalTransition, String> {
    let sw = s.markov.as_ref().ok_or("the scenario has no [markov] section")?;
    let sn = sw.len();
    if !(1..=sn).contains(&from) || !(1..=sn).contains(&to) || from == to {
        return Err(format!(
            "markov.transition[{from}][{to}]: modes are 1 to {sn}, and the entry must be off the diagonal"
        ));
    }
    let (i, j) = (from - 1, to - 1);
    let top = sw.transition[i][i] + sw.transition[i][j];
    let at = |p: f64| -> Result<Coupled, String> {
        let mut m = sw.clone();
        m.transition[i][j] = p;
        m.transition[i][i] = top - p;
        Coupled::of(s, &m, alpha, k, 1.0)
    };
    let operators: Vec<Operator> = sw
        .modes
        .iter()
        .map(|m| mode_operator(s, &m.graph, &m.channels, alpha, k, 1.0))
        .collect();
    let transition = |p: f64| {
        let mut t = sw.transition.clone();
        t[i][j] = p;
        t[i][i] = top - p;
        t
    };
    if let Some(out) = critical_transition_shared(&operators, from, to, top, &transition, &at) {
        return Ok(out);
    }
    let pi = sw.stationary();
    let verdict = |op: &Coupled, x: &[Matrix], rho: f64| -> Option<bool> {
        if op.below_or_lyapunov(x, rho, 1.0) {
            Some(true)
        } else if op.at_least(x, 1.0) {
            Some(false)
        } else {
            None
        }
    };
    let (lo_op, hi_op) = (at(0.0)?, at(top)?);
    let (r_lo, x_lo, _) = lo_op.perron(None, &pi, false);
    let (r_hi, x_hi, _) = hi_op.perron(None, &pi, false);
    let ends = [verdict(&lo_op, &x_lo, r_lo), verdict(&hi_op, &x_hi, r_hi)];
    let mut out = CriticalTransition {
        from,
        to,
        range: [0.0, top],
        value: None,
        bracket: None,
        stable_at_ends: ends,
    };
    if (r_lo < 1.0) == (r_hi < 1.0) {
        return Ok(out);
    }
    // g = ±ln ρ̂, negative on the side of p = 0, its root by [`root`];
    // every estimate started from the tuples of the points nearby.
    let sign = if r_lo < 1.0 { 1.0 } else { -1.0 };
    let g = |r: f64| sign * r.max(1e-300).ln();
    let mut starts = WarmStarts::new(0.0, &x_lo);
    starts.push(top, &x_hi);
    let est = |op: &Coupled, start: Option<Vec<Matrix>>, tol: Option<f64>, _: &mut usize| {
        let (rho, x, _) = op.perron_within(start, &pi, tol);
        Estimate { rho, x }
    };
    // (The applications are not reported here.)
    let mut its = 0;
    let mut points = vec![(0.0, g(r_lo)), (top, g(r_hi))];
    let (a, b) = root(&mut points, (0.0, g(r_lo)), (top, g(r_hi)), &mut |m, tol| {
        let op = at(m).ok()?;
        let e = steer(&est, &op, starts.at(m), tol, &mut its);
        starts.push(m, &e.x);
        Some(g(e.rho))
    })
    .ok_or_else(|| {
        format!("markov.transition[{from}][{to}]: an operator of the search could not be formed")
    })?;
    let p_hat = 0.5 * (a + b);
    out.value = Some(p_hat);
    // Verified ends around p̂: the stable side and the unstable side.
    let stable_low = r_lo < 1.0;
    let ends = |w: f64| [(p_hat - w * top).max(0.0), (p_hat + w * top).min(top)];
    out.bracket = narrowest(&mut |w| {
        let [pa, pb] = ends(w);
        let (Ok(oa), Ok(ob)) = (at(pa), at(pb)) else {
            return false;
        };
        let (ra, ya, _) = oa.perron_within(Some(starts.at(pa)), &pi, Some(end_tol(w)));
        let (rb, yb, _) = ob.perron_within(Some(starts.at(pb)), &pi, Some(end_tol(w)));
        if stable_low {
            oa.below_or_lyapunov(&ya, ra, 1.0) && ob.at_least(&yb, 1.0)
        } else {
            oa.at_least(&ya, 1.0) && ob.below_or_lyapunov(&yb, rb, 1.0)
        }
    })
    .map(ends);
    Ok(out)
}

/// Hooks of the s* search's tests (tests/building_blocks.rs): not part of
/// the API.
#[doc(hidden)]
pub mod testing {
    /// The widths `narrowest` chooses from.
    pub const WIDTHS: [f64; 9] = super::WIDTHS;

    /// The s* search's inverse Möbius step (`inverse_mobius`).
    pub fn inverse_mobius(points: [(f64, f64); 3]) -> Option<f64> {
        super::inverse_mobius(points)
    }

    /// The narrowest width at which a check holds (`narrowest`).
    pub fn narrowest(check: &mut dyn FnMut(f64) -> bool) -> Option<f64> {
        super::narrowest(check)
    }

    /// The warm start at `p` from the tuples at `points`, pushed in
    /// order (`WarmStarts`).
    pub fn warm_start(points: &[(f64, Vec<crate::linalg::Matrix>)], p: f64) -> Vec<crate::linalg::Matrix> {
        let mut w = super::WarmStarts::new(points[0].0, &points[0].1);
        for (q, x) in &points[1..] {
            w.push(*q, x);
        }
        w.at(p)
    }
}
