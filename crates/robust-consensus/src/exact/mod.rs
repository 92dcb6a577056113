//! Exact mean-square analysis: the second-moment operator of the
//! disagreement, its spectral radius, the critical channel variance, the
//! critical delivery probability and the exact `D(k)`.
//!
//! # The operator
//!
//! With white channels the closed loop is
//! `x(k+1) = (Ā + Σ_c w_c(k) A_c) x(k)` with `Ā = I ⊗ A + α L_μ ⊗ BK`
//! (`L_μ` the Laplacian weighted by the mean gains `μ_ij`; leader-follower:
//! `L₁`, in the coordinates `e = x_followers − 1 ⊗ x_leader`) and
//! zero-mean, unit-variance, uncorrelated `w_c`. Every noise term has the
//! form `A_c = √w_c · u_c v_cᵀ ⊗ BK`:
//!
//! | noise | `u` | `v` | `w` |
//! |---|---|---|---|
//! | link `i ← j`, independent | `e_i` | `e_i − e_j` (`e_i` if j is the leader) | `α²μ_ij²σ_ij²` |
//! | edge `{i, j}`, reciprocal | `e_i − e_j` | `e_i − e_j` | `α²μ²σ²` |
//! | input channel of agent i | `e_i` | row i of `L_μ` | `α²σ̃_i²` |
//! | input × link (NOTES.md §8) | `e_i` | `e_i − e_j` | `α²μ_ij²σ_ij²σ̃_i²` |
//!
//! **Channels of multi-input agents** (`B ∈ ℝⁿˣᵐ`, `m > 1`): as in the
//! paper's model, a link's channel is one scalar `1 + Δ_ij` multiplying the
//! whole relayed vector `K(x_i − x_j)`, and an agent's input channel one
//! scalar `1 + Δ̃_i` multiplying its whole input `u_i` (one radio link
//! carries the message, one actuator bus the command). Independent
//! channels per actuator are not modelled; they would turn each `w_c` into
//! `m` terms with `BK` split by rows of `K`.
//!
//! The second moment `X = E ξξᵀ` of the disagreement obeys
//! `X(k+1) = T(X(k))` with the quotient operator
//! `T(X) = Π Ā X Āᵀ Π + Σ_c w_c Π A_c X A_cᵀ Π = T₀(X) + T₁(X)` (the
//! consensus subspace is invariant, so ξ is closed; the projection at every
//! step keeps the consensus modes out of ρ for directed graphs and unequal
//! means). `E‖ξ(k)‖² = tr X(k)` decays like `ρ(T)ᵏ`.
//!
//! The disagreement is written in one of three coordinates
//! ([`model::Coordinates`]), all representing the quotient of the state
//! space by the consensus subspace, hence the same spectrum:
//!
//! * `ξ = Πx`, `Π = (I − 11ᵀ/N) ⊗ I`, when `L_μ` is symmetric (the modal
//!   path needs the orthogonal projection);
//! * `e = x_followers − 1 ⊗ x_leader` for leader-follower graphs;
//! * `e_i = x_i − x_r` (`i ≠ r`) for directed graphs and unequal means,
//!   `r` an agent that hears nobody (the root of a directed tree or chain)
//!   when there is one, else agent 1. Then `Ā_e = SĀE` with
//!   `L_e[i, j] = L[i, j] − L[r, j]`, the noise enters through `Su`
//!   (`(Su)_l = u_l − u_r`) and reads `v` without agent `r` (`v·1 = 0`).
//!   A directed tree's closed loop is block triangular here *with exact
//!   zeros*, and so is `M(θ)`; under `Π` every entry would carry rounding
//!   noise of 1e-17, which the defective Perron root of a chain (a Jordan
//!   block of size N − 1) turns into errors of `ε^(1/(N−1))` in ρ: the
//!   wrong verdicts of the previous version.
//!
//! # Verified verdicts
//!
//! Every bracket and verdict the analysis returns follows from checked
//! inequalities ([`perron`](mod@perron): Collatz–Wielandt bounds with the rounding of
//! `Mx` bounded; reducible `M` by the blocks of its Frobenius normal form,
//! [`frobenius`]). A θ is classified *above* (`ρ(M(θ)) ≥ 1`, so `ρ(T) ≥ θ`)
//! or *below* (`ρ(M(θ)) < 1`, so `ρ(T) < θ`) only when the verified Perron
//! bracket of the computed `M(θ)`, widened by the relative accuracy
//! [`MODEL_ACCURACY`] = 1e-12 assumed of its entries (the Perron root of a
//! nonnegative matrix moves by at most the relative change of its entries),
//! excludes 1. The ρ bracket is `[max θ above (and ρ(T₀)), min θ below]`,
//! probed at `est·(1 ± η)` after the search until it is 1e-11 wide or the
//! probes stop deciding; `s*` likewise. `mean_square_stable` is the class
//! of θ = 1: `null` (undecided, with the bracket) when it is neither.
//!
//! Where `(N − 1)·n ≤` [`certificate::FULL_CHECK_DIMENSION`] (and at any
//! size with `rcons analyze --certificate`), the verdict is also certified
//! in the state space by [`certificate`]: a Lyapunov `X ≻ 0` with
//! `X − T(X) ≻ 0`, or Perron weights whose partial sums show `T(Z) ⪰ Z`,
//! checked by a separate builder of `T` with the rounding bounded. Where
//! that cannot be formed in double precision (a near-marginal directed
//! chain makes `(I − T)⁻¹(I)` ill-conditioned beyond 1e16), the verdict
//! rests on the reduced certificate and the report says so.
//!
//! # Reduction to the noise coordinates
//!
//! `T₁` maps into `{Σ_g Π(u_g u_gᵀ ⊗ B W_g Bᵀ)Π}` with one symmetric
//! `m × m` matrix `W_g` per group (per agent, plus per edge under
//! reciprocal coupling): about `N·m(m+1)/2` numbers instead of `(Nn)²`
//! (`N` for single-input agents, where `W_g` is a number). For
//! `θ > ρ(T₀)` define `M(θ) = T₁(θ − T₀)⁻¹` on these coordinates:
//! `M(θ)(W)_h = Σ_{c ∈ h} w_c (v_c ⊗ K) (θ − T₀)⁻¹[Σ_g Π(u_g u_gᵀ ⊗ B W_g Bᵀ)Π] (v_c ⊗ K)ᵀ`
//! (for `m = 1`, `M(θ)[h, g] = Σ_{c ∈ h} w_c (v_c ⊗ k)ᵀ (θ − T₀)⁻¹[Π(u_g u_gᵀ ⊗ bbᵀ)Π] (v_c ⊗ k)`).
//! `T`, `T₀`, `T₁` preserve the PSD cone, so (Krein–Rutman)
//! `ρ(T) > θ ⟺ ρ(M(θ)) > 1` for `θ > ρ(T₀)`; for `m = 1` `M(θ)` is a
//! nonnegative matrix whose Perron root has Collatz–Wielandt bounds
//! ([`perron`](mod@perron)), for `m > 1` a map preserving the cone of PSD
//! blocks, with the same bounds in the cone order ([`cone`]). Hence:
//!
//! * **ρ(T)** is the root of `ρ(M(θ)) = 1` (regula falsi on `ln ρ(M)`
//!   against `ln θ`), or `ρ(T₀)` when the noise does not reach the slowest
//!   mean mode;
//! * **mean-square stability**: `ρ(T₀) < 1` and `ρ(M(1)) < 1`;
//! * **critical scale** `s*`: with every variance times `s`, `M(1)` becomes
//!   `s M₁ + s² M₂` (`M₂` the cross terms), so `s*` solves
//!   `ρ(s M₁ + s² M₂) = 1` — `1/ρ(M₁)` without input × link terms;
//! * **certificate**: `ρ(M(1)) < 1` verified (a positive `w` with
//!   `M(1)w < w` for an irreducible `M(1)`, or the same for every diagonal
//!   block of its Frobenius normal form) and `ρ(T₀) < 1` give
//!   `X = (I − T₀)⁻¹(Y(w) + εI) ≻ 0` with `T(X) ≺ X` for small ε > 0:
//!   `X − T(X) = Y(w − M(1)w − εW(X₀)) + εI`; the full certificate in the
//!   state space is [`certificate`].
//!
//! # Computing `M(θ)`
//!
//! * **Modal path** (symmetric `L_μ`: undirected or leader-follower graphs
//!   with symmetric means). With `L_μ = U Λ Uᵀ` on the disagreement space,
//!   `Ā` is block diagonal with `F_k = A + αλ_k b kᵀ`, and the Stein equation
//!   `(θ − T₀)X = Y` splits into `X_kl − F_k X_kl F_lᵀ/θ = Y_kl/θ` per pair of
//!   modes. For `Y = Π(u uᵀ ⊗ bbᵀ)Π`, `X_kl = û_k û_l Z_kl` with one kernel
//!   `z(k, l) = kᵀ Z_kl k` (`Z − F_k Z F_lᵀ/θ = bbᵀ/θ`). The kernel matrix is
//!   positive semidefinite (a Gram matrix of the Markov parameters
//!   `kᵀF_kᵗb`) and numerically of low rank (about 20 at 1e-16 for the
//!   benchmark graphs), so a pivoted Cholesky factor `z ≈ Σ_r g_r g_rᵀ`
//!   gives `M(θ)[h, g] = Σ_{c∈h} w_c Σ_r (v_cᵀ H_r u_g)²`,
//!   `H_r = U diag(g_r) Uᵀ`: one dense product per rank. Cost
//!   `O(r N³)` per θ, memory `O(N²)`. Multi-input agents: the same
//!   kernel on the index `(mode, r, p)` with `m²` right-hand sides per
//!   Stein equation, compressed to a few functions of the mode
//!   ([`multi_input`]).
//! * **Markov path** (directed graphs, unequal means). The time-domain
//!   sums first (they keep every exact zero of a block-triangular closed
//!   loop, and each partial sum is a lower bound of `M`), within a work
//!   budget of the cost of doubling (at most 4e8 operations); where they
//!   converge too slowly (θ near ρ(T₀)) and `(N·n)³·groups·60 ≤ 3e9`, the
//!   Stein equations `X_g − ĀX_gĀᵀ/θ = q_g q_gᵀ/θ` by Smith doubling (exact
//!   at any θ above ρ(T₀)). The sums:
//!   `(θ − T₀)⁻¹Y = Σ_t θ^{−(t+1)} (ΠĀ)ᵗ Y ((ΠĀ)ᵗ)ᵀ`, so
//!   `M(θ)[h, g] = Σ_{c∈h} w_c Σ_t θ^{−(t+1)} ((v_c ⊗ k)ᵀ(ΠĀ)ᵗΠ(u_g ⊗ b))²`
//!   (multi-input: `a W_g aᵀ` with the `m × m` matrix `a = (v_c ⊗ K)(ΠĀ)ᵗΠ(u_g ⊗ B)`),
//!   summed until the terms are below 1e-18 of the total for 30 steps. Cost
//!   `O(steps · N · nnz(Ā))` per θ: fine to a few hundred agents when the
//!   mean dynamics converge reasonably fast (it slows as `ρ(T₀)/θ → 1`).
//!
//! # Closed forms (tests)
//!
//! Single integrators (`A = 1`, `b = 1`; the MARE gives `K = −1` for any
//! δ̆) on the complete graph `K_N`, every link variance `σ²`, any α: on
//! `1⊥`, `L = N·I`, so `T₀(Π) = (1 − αN)²Π`; by permutation symmetry the
//! Perron eigenvector is `Π`, and
//!
//! * independent links: `Σ_{i≠j} A_c Π A_cᵀ = 2α²(N − 1) I`, so
//!   `ρ = (1 − αN)² + 2α²σ²(N − 1)`; at `α = 1/N` stability needs
//!   `σ² < N²/(2(N − 1))` (2, 9/4, 8/3 for N = 2, 3, 4);
//! * reciprocal edges: `Σ_{i<j} 2α²(e_i − e_j)(e_i − e_j)ᵀ = 2α²L`, so
//!   `ρ = (1 − αN)² + 2α²σ²N`; at `α = 1/N`: `σ² < N/2` (1, 3/2, 2);
//! * input channels of variance `σ̃²` (no link noise): `‖ℓ_i‖² = N(N − 1)`,
//!   `ρ = (1 − αN)² + α²σ̃²N(N − 1)`.
//!
//! Remark 4's thresholds (1, 1.5, 16/7) match neither coupling at N = 4
//! (NOTES.md erratum 4).
//!
//! Directed out-trees (every agent but the root hears its parent; the
//! directed path is one), independent links: in `e_i = x_i − x_root`,
//! `e_i(k+1) = (A + α(1+Δ_i) b kᵀ) e_i − α(1+Δ_i) b kᵀ e_parent`, so the
//! second-moment operator is block triangular on the pairs `(i, j)`
//! (ordered by the sum of their depths), with diagonal blocks
//! `X ↦ FXFᵀ + α²σ_i² (kᵀXk) bbᵀ` for `i = j` and `X ↦ FXFᵀ` for `i ≠ j`
//! (`F = A + αbkᵀ`). For every tree shape and `N ≥ 2`:
//!
//! * `ρ(T₀) = ρ(F)²`, `ρ(T) = ρ(F ⊗ F + α²σ²_max (b ⊗ b)(k ⊗ k)ᵀ)`,
//!   `s* = 1/(α²σ²_max kᵀZk)` with `Z − FZFᵀ = bbᵀ`;
//! * single integrators (`K = −1`): `ρ = (1 − α)² + α²σ²`,
//!   `s* = (1 − (1 − α)²)/(α²σ²)`, least ρ over α `σ²/(1 + σ²)` at
//!   `α = 1/(1 + σ²)`, and `s*(α) = (2/α − 1)/σ²` unbounded as α → 0;
//! * single integrators with dropout of delivery `q_i` into agent i:
//!   `ρ = max_i (1 − αq_i)² + α²q_i(1 − q_i)`.
//!
//! The mean dynamics have a Jordan block of size `N − 1` and `M(θ)` a
//! defective Perron root: these are the tests' hard cases.

pub mod arnoldi;
pub mod certificate;
pub mod cone;
pub mod frobenius;
pub mod model;
pub mod multi_input;
pub mod operator;
pub mod perron;
pub mod switching;

use serde::Serialize;

use crate::channel::{ChannelModel, Channels};
use crate::design::Design;
use crate::linalg::Matrix;
use crate::scenario::{InitialState, Scenario};
pub use model::{MomentModel, NotCovered};
use operator::{Reduced, Structure};
use perron::{Perron, perron_of};

/// Relative width of Perron brackets.
const PERRON_TOL: f64 = 1e-14;
/// The relative accuracy assumed of the computed entries of `M(θ)`: the
/// Perron root of a nonnegative matrix moves by at most this factor when
/// every entry does, so a verified bracket of the computed `M(θ)` widened by
/// it brackets the true one.
pub const MODEL_ACCURACY: f64 = 1e-12;
/// Relative width to which ρ(T) is bracketed (verified at both ends).
const RADIUS_TOL: f64 = 1e-11;

/// Whether `ρ(M(θ)) ≥ 1` (Some(true): ρ(T) ≥ θ), `< 1` (Some(false):
/// ρ(T) < θ), or undecided within [`MODEL_ACCURACY`].
pub fn classify(p: &Perron) -> Option<bool> {
    if p.lower * (1.0 - MODEL_ACCURACY) >= 1.0 {
        Some(true)
    } else if p.upper * (1.0 + MODEL_ACCURACY) < 1.0 {
        Some(false)
    } else {
        None
    }
}
/// Iteration cap of the Perron power iteration.
const PERRON_ITER: usize = 5_000;

/// A compiled exact analysis of one model.
#[derive(Debug, Clone)]
pub struct Exact {
    /// The model.
    pub model: MomentModel,
    /// Modes or Markov sums.
    pub structure: Structure,
    /// `ρ(T₀)`.
    pub mean_radius: f64,
    /// The mode attaining it (its eigenvalue of `L_μ`).
    pub slowest_mode: (f64, f64),
}

/// The spectral radius with its bracket.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Radius {
    /// ρ(T).
    pub value: f64,
    /// `[lower, upper]`.
    pub bracket: [f64; 2],
}

impl Exact {
    /// Compiles a model.
    pub fn new(model: MomentModel) -> Exact {
        let structure = Structure::of(&model);
        let modes = structure.mode_eigenvalues(&model);
        let (mean_radius, idx) = operator::mean_radius(&model, &modes);
        Exact {
            slowest_mode: modes.get(idx).copied().unwrap_or((0.0, 0.0)),
            model,
            structure,
            mean_radius,
        }
    }

    /// The same graph and channels with another α (modes reused).
    pub fn with_alpha(&self, alpha: f64) -> Exact {
        let mut model = self.model.clone();
        let f = alpha / model.alpha;
        for t in &mut model.terms {
            t.w *= f * f;
        }
        model.alpha = alpha;
        let modes = self.structure.mode_eigenvalues(&model);
        let (mean_radius, idx) = operator::mean_radius(&model, &modes);
        let structure = self.structure.for_model(&model);
        Exact {
            slowest_mode: modes.get(idx).copied().unwrap_or((0.0, 0.0)),
            model,
            structure,
            mean_radius,
        }
    }

    /// `M(θ)` and its Perron bracket (None: θ not above `ρ(T₀)`).
    pub fn phi(&self, theta: f64, warm: Option<&[f64]>) -> Option<(Reduced, Perron)> {
        self.phi_with_matrix(theta, warm).map(|(red, _, p)| (red, p))
    }

    /// [`Exact::phi`] with the matrix `M(θ)` itself.
    fn phi_with_matrix(&self, theta: f64, warm: Option<&[f64]>) -> Option<(Reduced, Matrix, Perron)> {
        let red = operator::reduced(&self.model, &self.structure, theta)?;
        let m = red.combined(1.0);
        let p = perron_of(self.model.m, &m, warm, PERRON_TOL, PERRON_ITER);
        Some((red, m, p))
    }

    /// ρ(T) (module docs): the root of `ρ(M(θ)) = 1`, found by a safeguarded
    /// secant on `ln ρ(M)` against `ln(θ − ρ(T₀))` — nearly linear when the
    /// noise excites the slowest mean mode, which has a pole at ρ(T₀) —
    /// steered, where the pole is of rank one (one input, modal path, a
    /// simple slowest eigenvalue), by the secular step of
    /// [`operator::Pole`]: on regular6-1000, where ρ(T) − ρ(T₀) = 6.5e-9,
    /// four evaluations of `M(θ)` (θ = 1, the step from it, the step that
    /// lands on the root, one verification probe) instead of eight.
    /// Also returns `M(1)` with its Perron bracket when it was evaluated.
    pub fn spectral_radius_and_unit(&self) -> (Radius, Option<(Reduced, Perron)>) {
        let r0 = self.mean_radius;
        if !self.model.has_noise() {
            return (
                Radius {
                    value: r0,
                    bracket: [r0, r0],
                },
                None,
            );
        }
        let mut warm: Option<Vec<f64>> = None;
        let mut unit = None;
        // Verified ends: ρ(T) ≥ ρ(T₀) always; a θ classified Above raises
        // the lower end, one classified Below lowers the upper end.
        let mut ver = [r0, f64::INFINITY];
        // g(θ) = ln ρ(M(θ)) with its bracket; None: θ not above ρ(T₀).
        let pole = operator::Pole::of(&self.model, &self.structure, self.slowest_mode.0, r0);
        let proposal: std::cell::Cell<Option<f64>> = std::cell::Cell::new(None);
        let mut eval = |theta: f64,
                        warm: &mut Option<Vec<f64>>,
                        ver: &mut [f64; 2],
                        steer: bool|
         -> Option<(f64, f64, f64)> {
            let (red, m, p) = self.phi_with_matrix(theta, warm.as_deref())?;
            // The pole's proposal only steers the search (not the
            // verification probes, whose θ are fixed).
            if steer {
                proposal.set(
                    pole.as_ref()
                        .and_then(|pl| pl.step(&self.model, theta, p.value(), &m)),
                );
            }
            *warm = Some(p.vector.clone());
            match classify(&p) {
                Some(true) => ver[0] = ver[0].max(theta),
                Some(false) => ver[1] = ver[1].min(theta),
                None => {}
            }
            let out = (p.value().ln(), p.lower, p.upper);
            if theta == 1.0 {
                unit = Some((red, p));
            }
            Some(out)
        };
        let x_of = |theta: f64| (theta - r0).ln();
        let x_min = (1e-12 * r0.max(1e-300)).ln();
        // Known points: lo (ρ(M) > 1, g > 0) and hi (g < 0), in x = ln(θ − r0).
        let mut lo: Option<(f64, f64)> = None;
        let mut hi: Option<(f64, f64)> = None;
        let mut side = 0i32;
        let mut step = 0.0f64;
        let mut seen: Vec<(f64, f64)> = Vec::new();
        let mut theta = if r0 < 1.0 { 1.0 } else { 1.5 * r0 + 1e-300 };
        // The steering estimate handed to the verification below.
        let mut estimate = None;
        for _ in 0..300 {
            let x = x_of(theta);
            match eval(theta, &mut warm, &mut ver, true) {
                Some((g, l, u)) => {
                    seen.push((x, g));
                    // A bracket containing 1 ends the search only when it
                    // is tight (a multi-input Perron bracket near the pole
                    // of M can be open: [0, ∞]).
                    if (l <= 1.0 && 1.0 <= u && u - l <= 1e-9 * u) || g.abs() <= 1e-14 {
                        estimate = Some(theta);
                        break;
                    }
                    if g > 0.0 {
                        if side == 1
                            && let Some(h) = hi.as_mut()
                        {
                            h.1 *= 0.5;
                        }
                        lo = Some((x, g));
                        side = 1;
                    } else {
                        if side == -1
                            && let Some(l) = lo.as_mut()
                        {
                            l.1 *= 0.5;
                        }
                        hi = Some((x, g));
                        side = -1;
                    }
                }
                None => {
                    lo = Some((x, 50.0));
                    side = 1;
                }
            }
            if ver[1] - ver[0] <= RADIUS_TOL * ver[1] && ver[1].is_finite() {
                break;
            }
            // The secular step of the pole model (operator::Pole), where it
            // applies and stays within the bracket (before one: on the open
            // side, within 40 e-folds). Otherwise, before a bracket, the pole
            // model ρ(M) ∝ 1/(θ − ρ(T₀)) (slope −1 in x), at most 8 e-folds a
            // step; then a pole-plus-background model or Illinois regula falsi.
            let secular = proposal
                .take()
                .map(|t| (t - r0).ln())
                .filter(|&t| match (lo, hi) {
                    (Some((xl, _)), Some((xh, _))) => t > xl.min(xh) && t < xl.max(xh),
                    (None, Some((xh, _))) => t < xh && t > xh - 40.0,
                    (Some((xl, _)), None) => t > xl && t < xl + 40.0,
                    (None, None) => false,
                });
            let next = match secular {
                Some(t) => t,
                None => match (lo, hi) {
                    (Some((xl, gl)), Some((xh, gh))) => {
                        let inside = |t: f64| t > xl.min(xh) && t < xl.max(xh);
                        // The pole-plus-background model ρ(M) ≈ a + c/(θ − ρ(T₀))
                        // through the last two evaluations, else Illinois.
                        let model = match seen.as_slice() {
                            [.., (x1, g1), (x2, g2)] => {
                                let (d1, d2) = (x1.exp(), x2.exp());
                                let (p1, p2) = (g1.exp(), g2.exp());
                                let c = (p1 - p2) / (1.0 / d1 - 1.0 / d2);
                                let a = p1 - c / d1;
                                (c > 0.0 && a < 1.0).then(|| (c / (1.0 - a)).ln())
                            }
                            _ => None,
                        };
                        match model {
                            Some(t) if inside(t) => t,
                            _ => {
                                let t = xh - gh * (xh - xl) / (gh - gl);
                                if inside(t) { t } else { 0.5 * (xl + xh) }
                            }
                        }
                    }
                    // The pole step, growing at least geometrically.
                    (None, Some((xh, gh))) => {
                        let s = (-gh).max(2.0 * step).clamp(1e-3, 8.0);
                        step = s;
                        xh - s
                    }
                    (Some((xl, gl)), None) => {
                        let s = gl.max(2.0 * step).clamp(1e-3, 8.0);
                        step = s;
                        xl + s
                    }
                    (None, None) => x - 1.0,
                },
            };
            if next < x_min {
                // The noise does not raise ρ above ρ(T₀) measurably.
                estimate = Some(r0);
                break;
            }
            if let (Some((xl, _)), Some((xh, _))) = (lo, hi) {
                let (a, b) = (r0 + xl.min(xh).exp(), r0 + xl.max(xh).exp());
                if b - a <= 1e-14 * b {
                    estimate = Some(0.5 * (a + b));
                    break;
                }
            }
            let new_theta = r0 + next.exp();
            if new_theta > 1e300 {
                break;
            }
            if let (Some((xl, _)), Some((xh, _))) = (lo, hi)
                && (new_theta - theta).abs() <= 1e-13 * theta
            {
                // The step is below the accuracy asked for.
                let (a, b) = (r0 + xl.min(xh).exp(), r0 + xl.max(xh).exp());
                estimate = Some(new_theta.clamp(a, b));
                break;
            }
            theta = new_theta;
        }
        let estimate = estimate.unwrap_or(match (lo, hi) {
            (Some((xl, _)), Some((xh, _))) => r0 + 0.5 * (xl.exp() + xh.exp()),
            _ => theta,
        });
        // Verify both ends around the estimate: probes at est·(1 ± η),
        // η growing while they come back undecided (M(θ) near 1 within its
        // accuracy) or on the wrong side (the estimate was off).
        let mut eta = 4.0 * MODEL_ACCURACY;
        for _ in 0..14 {
            if ver[1] - ver[0] <= RADIUS_TOL * ver[1] && ver[1].is_finite() {
                break;
            }
            let below = estimate * (1.0 - eta);
            if below > ver[0] && below > r0 {
                eval(below, &mut warm, &mut ver, false);
            }
            let above = (estimate * (1.0 + eta)).max(r0 * (1.0 + eta));
            if above < ver[1] {
                eval(above, &mut warm, &mut ver, false);
            }
            eta *= 8.0;
        }
        (
            Radius {
                value: estimate.clamp(ver[0], ver[1]),
                bracket: ver,
            },
            unit,
        )
    }

    /// ρ(T) ([`Exact::spectral_radius_and_unit`]).
    pub fn spectral_radius(&self) -> Radius {
        self.spectral_radius_and_unit().0
    }

    /// The critical scale `s*` (None: unbounded), from `M(1)`; requires
    /// `ρ(T₀) < 1` ([`Exact::critical_scale_bracket`]).
    pub fn critical_scale(&self, red: &Reduced) -> Option<f64> {
        self.critical_scale_bracket(red).map(|(v, _)| v)
    }

    /// `s*` with a verified bracket `[s₋, s₊]`: mean-square stable with
    /// every variance times `s₋`, not with `s₊` (None: unbounded).
    /// Without input × link terms `s* = 1/ρ(M₁)`, bracketed by the Perron
    /// bracket of `M₁` widened by [`MODEL_ACCURACY`]; with them, bisection
    /// on `ρ(s M₁ + s² M₂) = 1`.
    pub fn critical_scale_bracket(&self, red: &Reduced) -> Option<(f64, [f64; 2])> {
        let p1 = perron_of(self.model.m, &red.m1, None, PERRON_TOL, PERRON_ITER);
        if !red.has_m2 {
            if p1.upper <= 0.0 {
                return None;
            }
            let lo = 1.0 / (p1.upper * (1.0 + MODEL_ACCURACY));
            let hi = if p1.lower > 0.0 {
                1.0 / (p1.lower * (1.0 - MODEL_ACCURACY))
            } else {
                f64::INFINITY
            };
            return Some(((1.0 / p1.value()).clamp(lo, hi), [lo, hi]));
        }
        // Multi-input: each evaluation starts from the last Perron vector
        // (single-input: from ones, as before).
        let warm: std::cell::RefCell<Option<Vec<f64>>> = std::cell::RefCell::new(None);
        let at = |s: f64| {
            let start = if self.model.m > 1 {
                warm.borrow().clone()
            } else {
                None
            };
            let p = perron_of(
                self.model.m,
                &red.combined(s),
                start.as_deref(),
                PERRON_TOL,
                PERRON_ITER,
            );
            *warm.borrow_mut() = Some(p.vector.clone());
            p
        };
        if at(1.0).upper == 0.0 {
            return None;
        }
        // Verified ends (stable at ver[0], not at ver[1]).
        let mut ver = [0.0f64, f64::INFINITY];
        let record = |s: f64, p: &Perron, ver: &mut [f64; 2]| match classify(p) {
            Some(false) => ver[0] = ver[0].max(s),
            Some(true) => ver[1] = ver[1].min(s),
            None => {}
        };
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        loop {
            let p = at(hi);
            record(hi, &p, &mut ver);
            if p.value() >= 1.0 {
                break;
            }
            lo = hi;
            hi *= 2.0;
            if hi > 1e300 {
                return None;
            }
        }
        for _ in 0..200 {
            let mid = if lo == 0.0 { 0.5 * hi } else { (lo * hi).sqrt() };
            let p = at(mid);
            record(mid, &p, &mut ver);
            if p.value() < 1.0 {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo <= 1e-15 * hi {
                break;
            }
        }
        let est = 0.5 * (lo + hi);
        let mut eta = 4.0 * MODEL_ACCURACY;
        for _ in 0..14 {
            if ver[1] - ver[0] <= RADIUS_TOL * ver[1] && ver[1].is_finite() {
                break;
            }
            for s in [est * (1.0 - eta), est * (1.0 + eta)] {
                if s > ver[0] && s < ver[1] {
                    let p = at(s);
                    record(s, &p, &mut ver);
                }
            }
            eta *= 8.0;
        }
        Some((est.clamp(ver[0], ver[1]), ver))
    }

    /// Whether mean-square stable, verified (false also when undecided:
    /// [`Exact::decide`]).
    pub fn stable(&self) -> bool {
        self.decide() == Some(true)
    }

    /// Mean-square stability from `ρ(T₀)` and the Perron bracket of `M(1)`:
    /// None when the bracket contains 1 within [`MODEL_ACCURACY`].
    pub fn decide(&self) -> Option<bool> {
        if self.mean_radius >= 1.0 {
            return Some(false);
        }
        if !self.model.has_noise() {
            return Some(true);
        }
        match self.phi(1.0, None) {
            Some((_, p)) => classify(&p).map(|above| !above),
            None => None,
        }
    }

    /// The exact `D(k) = tr X(k)`, `k = 0..=steps`, from `X(0) = x0cov`
    /// (`N·n` square in reduced coordinates, already projected).
    pub fn mean_square_trajectory(&self, x0cov: &Matrix, steps: usize) -> Vec<f64> {
        let m = &self.model;
        let (na, n) = (m.agents, m.n);
        let dim = na * n;
        let mut x = x0cov.clone();
        // D = E‖Πx‖²: tr X, or from e = x − 1 ⊗ x_r (directed graphs)
        // Σ‖e_i‖² − ‖Σ_i e_i‖²/N.
        let full = (na + 1) as f64;
        let centred = matches!(m.coordinates, model::Coordinates::Reference(_));
        let trace = |x: &Matrix| {
            let t = (0..dim).map(|i| x[(i, i)]).sum::<f64>();
            if !centred {
                return t;
            }
            let mut s = 0.0;
            for i in 0..dim {
                for j in (i % n..dim).step_by(n) {
                    s += x[(i, j)];
                }
            }
            t - s / full
        };
        let mut out = Vec::with_capacity(steps + 1);
        out.push(trace(&x));
        for _ in 0..steps {
            // Noise: W_g = Σ_{c∈g} w_c (v ⊗ K) X (v ⊗ K)ᵀ (m × m, row-major).
            let mi = m.m;
            let mut wg = vec![0.0; m.groups.len() * mi * mi];
            for t in &m.terms {
                for p in 0..mi {
                    for pp in 0..mi {
                        let mut s = 0.0;
                        for &(a, va) in &t.v {
                            for &(b2, vb) in &t.v {
                                let mut q = 0.0;
                                for r in 0..n {
                                    for c in 0..n {
                                        q += m.k[p * n + r] * x[(a * n + r, b2 * n + c)] * m.k[pp * n + c];
                                    }
                                }
                                s += va * vb * q;
                            }
                        }
                        wg[(t.group * mi + p) * mi + pp] += t.w * s;
                    }
                }
            }
            // Π(Ā X Āᵀ + Σ_g (u_g u_gᵀ ⊗ B W_g Bᵀ))Π.
            let y = operator::apply_abar(m, &x, false);
            let yt = y.transpose().to_owned();
            let mut next = operator::apply_abar(m, &yt, false);
            for (g, wblock) in wg.chunks_exact(mi * mi).enumerate() {
                if wblock.iter().all(|&w| w == 0.0) {
                    continue;
                }
                // B W_g Bᵀ (for m = 1 applied as w·b_r·b_c below).
                let bwb = Matrix::from_fn(n, n, |r, c| {
                    let mut v = 0.0;
                    for p in 0..mi {
                        for pp in 0..mi {
                            v += m.b[p * n + r] * wblock[p * mi + pp] * m.b[pp * n + c];
                        }
                    }
                    v
                });
                let u = &m.groups[g];
                for &(a, ua) in u {
                    for &(b2, ub) in u {
                        for r in 0..n {
                            for c in 0..n {
                                next[(a * n + r, b2 * n + c)] += if mi == 1 {
                                    wblock[0] * ua * ub * m.b[r] * m.b[c]
                                } else {
                                    ua * ub * bwb[(r, c)]
                                };
                            }
                        }
                    }
                }
            }
            if m.projected {
                for c in 0..dim {
                    operator::project(&mut next, c, na, n);
                }
                let mut t = next.transpose().to_owned();
                for c in 0..dim {
                    operator::project(&mut t, c, na, n);
                }
                next = t;
            }
            x = crate::linalg::symmetrize(next.as_ref());
            out.push(trace(&x));
        }
        out
    }
}

/// `X(0) = E ξ(0)ξ(0)ᵀ` in reduced coordinates for a scenario's initial
/// states: `Πx₀x₀ᵀΠ` for given states; for random ones (`N(0, s²)` entries)
/// `s²Π`, or `s²(I + 11ᵀ) ⊗ I` for the differences to the leader or the
/// reference agent.
pub fn initial_covariance(s: &Scenario, model: &MomentModel) -> Matrix {
    let (na, n) = (model.agents, model.n);
    let dim = na * n;
    let reference = model.reference();
    let lf = reference.is_some();
    match &s.simulation.x0 {
        InitialState::Given(v) => {
            let mut xi = vec![0.0; dim];
            for i in 0..na {
                for c in 0..n {
                    xi[i * n + c] = match reference {
                        Some(r) => v[model.agent_of(i)][c] - v[r][c],
                        None => v[i][c],
                    };
                }
            }
            if !lf {
                for c in 0..n {
                    let mean = (0..na).map(|i| xi[i * n + c]).sum::<f64>() / na as f64;
                    for i in 0..na {
                        xi[i * n + c] -= mean;
                    }
                }
            }
            Matrix::from_fn(dim, dim, |i, j| xi[i] * xi[j])
        }
        InitialState::Random { scale } => {
            let s2 = scale * scale;
            Matrix::from_fn(dim, dim, |i, j| {
                if i % n != j % n {
                    0.0
                } else if lf {
                    s2 * (if i == j { 2.0 } else { 1.0 })
                } else {
                    s2 * (if i / n == j / n { 1.0 } else { 0.0 } - 1.0 / na as f64)
                }
            })
        }
    }
}

/// The largest `N·n` for which `rcons simulate` computes the exact `D(k)`
/// (each step costs about `20 (N·n)²` operations).
pub const TRAJECTORY_DIMENSION_LIMIT: usize = 200;

/// Options of the exact analysis.
#[derive(Debug, Clone, Copy)]
pub struct ExactOptions {
    /// When to compute `best_alpha`.
    pub best_alpha: BestAlphaPolicy,
    /// Compute `critical_delivery` for dropout channels (a bisection of
    /// about 30 stability tests).
    pub critical_delivery: bool,
    /// Form and check the full certificate ([`certificate`]) at any size;
    /// by default only up to `(N − 1)·n ≤` [`certificate::FULL_CHECK_DIMENSION`].
    pub certificate: bool,
}

impl Default for ExactOptions {
    fn default() -> Self {
        ExactOptions {
            best_alpha: BestAlphaPolicy::Auto,
            critical_delivery: true,
            certificate: false,
        }
    }
}

/// When `best_alpha` (about 100 exact analyses) is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BestAlphaPolicy {
    /// Up to [`BEST_ALPHA_DEFAULT_AGENTS`] agents.
    #[default]
    Auto,
    /// Always (`rcons analyze --best-alpha`).
    Always,
    /// Never (sweeps).
    Never,
}

/// The most reduced agents for which `best_alpha` is computed by default.
pub const BEST_ALPHA_DEFAULT_AGENTS: usize = 12;
/// Memory budget of the exact analysis, bytes.
pub const MEMORY_LIMIT: f64 = 2.0 * 1024.0 * 1024.0 * 1024.0;

/// The certificate of the verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Certificate {
    /// `"lyapunov"` (stable), `"mean-unstable"` or `"perron"` (unstable),
    /// `"undecided"`.
    pub kind: &'static str,
    /// What was checked.
    pub statement: String,
    /// Stable: `1 − max_i (M(1)w)_i/w_i`; unstable (perron): `min_i (M(1)w)_i/w_i − 1`.
    pub margin: Option<f64>,
    /// The check of the full certificate in the state space (null: not
    /// formed, above [`certificate::FULL_CHECK_DIMENSION`] without
    /// `--certificate`).
    pub full_check: Option<certificate::Verification>,
}

/// `best_alpha`: the α minimising ρ and the α maximising `s*`, K fixed.
#[derive(Debug, Clone, Serialize)]
pub struct BestAlpha {
    /// α minimising ρ.
    pub alpha_min_radius: f64,
    /// That ρ.
    pub min_radius: f64,
    /// α maximising `s*`.
    pub alpha_max_scale: f64,
    /// That `s*` (null: unbounded, `max_scale_note`).
    pub max_scale: Option<f64>,
    /// Why `max_scale` is null.
    pub max_scale_note: Option<String>,
    /// Whether `alpha_min_radius` is at an end of the scanned range
    /// `[α/30, 30α]` (ρ may fall further outside it).
    pub min_radius_at_edge: bool,
    /// Whether `alpha_max_scale` is at an end of the scanned range (for
    /// `M(A) = 1` on directed trees, `s*` grows without bound as α → 0).
    pub max_scale_at_edge: bool,
    /// Remark 2's α (as applied, i.e. divided by μ), when a theorem gives one.
    pub remark2_alpha: Option<f64>,
    /// ρ at Remark 2's α.
    pub remark2_radius: Option<f64>,
    /// `s*` at Remark 2's α (null also when unbounded).
    pub remark2_scale: Option<f64>,
    /// `max s* / s*(Remark 2)`.
    pub scale_gain: Option<f64>,
    /// `ρ(Remark 2) − min ρ`.
    pub radius_gain: Option<f64>,
    /// Why the `remark2_*` and `*_gain` fields are null: no theorem gives
    /// Remark 2's α here, or `s*` is unbounded or zero there.
    pub remark2_note: Option<String>,
}

/// The `exact` object of `rcons analyze --json`.
#[derive(Debug, Clone, Serialize, Default)]
pub struct ExactReport {
    /// Whether it was skipped.
    pub skipped: bool,
    /// Why it was skipped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Memory it would need, bytes (when skipped for size).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_needed_bytes: Option<f64>,
    /// `"modal"` or `"markov"`.
    pub method: Option<&'static str>,
    /// ρ(T).
    pub spectral_radius: Option<f64>,
    /// Bracket of ρ(T).
    pub spectral_radius_bracket: Option<[f64; 2]>,
    /// ρ < 1, verified by a certificate; null: undecided (the bracket
    /// contains 1 within the accuracy of the computation).
    pub mean_square_stable: Option<bool>,
    /// ρ(T₀) of the mean dynamics.
    pub mean_radius: Option<f64>,
    /// The certificate.
    pub certificate: Option<Certificate>,
    /// `s*` (null: unbounded or not computed; see `critical_scale_note`).
    pub critical_scale: Option<f64>,
    /// Verified bracket of `s*`: stable at the lower end, not at the upper.
    pub critical_scale_bracket: Option<[f64; 2]>,
    /// Why `s*` is what it is.
    pub critical_scale_note: Option<String>,
    /// `s*·σ²_max`.
    pub critical_sigma2_max: Option<f64>,
    /// Dropout: the smallest delivery probability keeping stability.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critical_delivery: Option<Option<f64>>,
    /// `critical_sigma2_max / certified_sigma2_max`.
    pub conservatism: Option<f64>,
    /// See [`BestAlpha`]; null when not computed (`best_alpha_note`).
    pub best_alpha: Option<BestAlpha>,
    /// Why `best_alpha` is null.
    pub best_alpha_note: Option<String>,
    /// Wall time, seconds.
    pub seconds: Option<f64>,
    /// The full certificate file (`rcons analyze --certificate FILE`), when
    /// formed and checked.
    #[serde(skip)]
    pub certificate_file: Option<certificate::CertificateFile>,
}

/// What the analysis of a scenario passes in.
#[derive(Debug, Clone, Copy)]
pub struct Context {
    /// The theorem's `σ²_max` (Theorem 3: ϱ²).
    pub sigma2_max: f64,
    /// The theorem's certified `σ²_max` for this design, if certified.
    pub certified_sigma2_max: Option<f64>,
    /// Remark 2's α (effective), if a theorem gives one.
    pub remark2_alpha: Option<f64>,
    /// The links' common mean (α effective = α·μ).
    pub mean: f64,
}

/// Estimated bytes of the exact analysis.
pub fn memory_estimate(s: &Scenario) -> f64 {
    let n = s.agent.states() as f64;
    let na = s.graph.agents() as f64;
    let groups = na
        + if s.channels.coupling() == crate::channel::Coupling::Reciprocal {
            s.graph.edges().len() as f64
        } else {
            0.0
        };
    // Multi-input: M(θ) on groups·m(m+1)/2 coordinates (M₁, M₂, a
    // row-major copy and an LU of the cone Perron fallback), and the modal
    // path's inputs β (agents × groups × about 64 mode functions).
    let m = s.agent.inputs() as f64;
    if m > 1.0 {
        let gq = groups * m * (m + 1.0) / 2.0;
        return 8.0 * (4.0 * na * na + 4.0 * gq * gq + 3.0 * na * n * groups * m + 64.0 * na * groups);
    }
    8.0 * (4.0 * na * na + 2.0 * groups * groups + 3.0 * na * n * groups)
}

/// The model of a scenario with a design.
pub fn model_of(s: &Scenario, channels: &Channels, d: &Design) -> Result<MomentModel, NotCovered> {
    MomentModel::new(&s.graph, channels, &s.agent.a, &s.agent.b, &d.k, d.alpha)
}

fn skipped(reason: String, memory: Option<f64>) -> ExactReport {
    ExactReport {
        skipped: true,
        reason: Some(reason),
        memory_needed_bytes: memory,
        ..Default::default()
    }
}

/// The whole exact analysis of a scenario and its design.
pub fn analyze_exact(s: &Scenario, d: &Design, ctx: Context, opts: ExactOptions) -> ExactReport {
    let start = std::time::Instant::now();
    let mem = memory_estimate(s);
    if mem > MEMORY_LIMIT {
        return skipped(
            format!(
                "{} agents: the exact analysis would need about {:.1} GiB (limit {:.0} GiB)",
                s.graph.agents(),
                mem / 1073741824.0,
                MEMORY_LIMIT / 1073741824.0
            ),
            Some(mem),
        );
    }
    let model = match model_of(s, &s.channels, d) {
        Ok(m) => m,
        Err(e) => return skipped(e.to_string(), None),
    };
    let ex = Exact::new(model);
    let mut rep = ExactReport {
        method: Some(match ex.structure {
            Structure::Modal { .. } => "modal",
            Structure::Markov => "markov",
        }),
        mean_radius: Some(ex.mean_radius),
        ..Default::default()
    };
    let (radius, unit) = ex.spectral_radius_and_unit();
    rep.spectral_radius = Some(radius.value);
    rep.spectral_radius_bracket = Some(radius.bracket);
    if ex.mean_radius >= 1.0 {
        rep.mean_square_stable = Some(false);
        let (re, im) = ex.slowest_mode;
        rep.certificate = Some(Certificate {
            kind: "mean-unstable",
            statement: format!(
                "ρ(T₀) = {:.6} ≥ 1: the mean dynamics A + αλ b kᵀ are not Schur at the Laplacian eigenvalue λ = {re:.6}{}; no PD X with T(X) ≺ X exists",
                ex.mean_radius,
                if im != 0.0 {
                    format!(" {im:+.6}i")
                } else {
                    String::new()
                }
            ),
            margin: None,
            full_check: None,
        });
        if opts.certificate || ex.model.agents * ex.model.n <= certificate::FULL_CHECK_DIMENSION {
            let kmat = ex.model.k_matrix();
            let mut file = certificate::CertificateFile {
                format: certificate::FORMAT.into(),
                kind: "mean-unstable".into(),
                statement: "the mean dynamics have an eigenvalue of modulus ≥ 1: ρ(T) ≥ ρ(T₀) ≥ 1".into(),
                operator: certificate::operator_of(s, &ex.model, ex.model.alpha, &kmat),
                x: None,
                weights: None,
                margin: ex.mean_radius - 1.0,
            };
            if let Ok(v) = certificate::verify(&file) {
                file.margin = v.margin.unwrap_or(file.margin);
                if let Some(c) = rep.certificate.as_mut() {
                    c.full_check = Some(v.clone());
                }
                if v.holds {
                    rep.certificate_file = Some(file);
                }
            }
        }
        rep.critical_scale = Some(0.0);
        rep.critical_scale_bracket = Some([0.0, 0.0]);
        rep.critical_scale_note = Some("the mean dynamics are already unstable (ρ(T₀) ≥ 1)".into());
        rep.critical_sigma2_max = Some(0.0);
    } else if !ex.model.has_noise() {
        rep.mean_square_stable = Some(true);
        rep.certificate = Some(Certificate {
            kind: "lyapunov",
            statement: format!(
                "no noise: T = T₀ with ρ(T₀) = {:.6} < 1; X = Σ T₀ᵏ(I) ≻ 0",
                ex.mean_radius
            ),
            margin: Some(1.0 - ex.mean_radius),
            full_check: None,
        });
        rep.critical_scale_note = Some("no channel has a variance to scale".into());
    } else if let Some((red, p)) = unit.or_else(|| ex.phi(1.0, None)) {
        // Noise coordinates: one number per group (m = 1) or a symmetric
        // m × m block W_g (m > 1; the cone of PSD blocks, [`cone`]).
        let q = ex.model.block();
        let support = p
            .lower_vector
            .chunks(q.max(1))
            .filter(|b| b.iter().any(|&v| v != 0.0))
            .count();
        let coords = p.vector.len() / q.max(1);
        let (pos, neg, le, ge, what) = if ex.model.m == 1 {
            (
                "a positive w",
                "a nonnegative w ≠ 0",
                "≤",
                "≥",
                "noise coordinates",
            )
        } else {
            (
                "positive definite blocks W_g",
                "PSD blocks W_g, not all 0,",
                "⪯",
                "⪰",
                "groups (symmetric m × m blocks)",
            )
        };
        let decided = classify(&p);
        rep.mean_square_stable = decided.map(|above| !above);
        rep.certificate = Some(match decided {
            Some(false) => Certificate {
                kind: "lyapunov",
                statement: format!(
                    "ρ(T₀) = {:.6} < 1 and {pos} on the {coords} {what} with M(1)w {le} {:.9}·w (Collatz–Wielandt, rounding bounded), so X = (I − T₀)⁻¹(Y(w) + εI) ≻ 0 has T(X) ≺ X",
                    ex.mean_radius, p.upper
                ),
                margin: Some(1.0 - p.upper),
                full_check: None,
            },
            Some(true) => Certificate {
                kind: "perron",
                statement: if support == 0 {
                    // The bound came from the adjoint map (module docs of `cone`).
                    format!(
                        "{neg} on the {coords} {what} with M(1)*w {ge} {:.9}·w {ge} w for the adjoint map (Collatz–Wielandt, rounding bounded): ρ(M(1)) = ρ(M(1)*) ≥ 1, so no PD X with T(X) ≺ X exists",
                        p.lower
                    )
                } else {
                    format!(
                        "{neg} (on {support} of the {coords} {what}) with M(1)w {ge} {:.9}·w {ge} w (Collatz–Wielandt, rounding bounded): ρ(M(1)) ≥ 1, so no PD X with T(X) ≺ X exists",
                        p.lower
                    )
                },
                margin: Some(p.lower - 1.0),
                full_check: None,
            },
            None => Certificate {
                kind: "undecided",
                statement: format!(
                    "ρ(M(1)) ∈ [{:.12}, {:.12}]: within the accuracy {MODEL_ACCURACY:e} of M(1) of 1, neither a Lyapunov nor a Perron certificate verifies",
                    p.lower, p.upper
                ),
                margin: None,
                full_check: None,
            },
        });
        let dim = ex.model.agents * ex.model.n;
        if let Some(stable) = rep.mean_square_stable
            && (opts.certificate || dim <= certificate::FULL_CHECK_DIMENSION)
        {
            let lower = (!stable).then_some(p.lower_vector.as_slice());
            let checked = certificate::full_certificate(s, &ex.model, &red, stable, lower);
            let cert = rep.certificate.as_mut().expect("set above");
            match checked {
                Some((file, v)) if v.holds => {
                    cert.full_check = Some(v);
                    rep.certificate_file = Some(file);
                }
                other => {
                    // Not formed in double precision (near-marginal
                    // defective chains make X − T(X) = I ill-conditioned
                    // beyond 1e16): the verdict rests on the reduced
                    // certificate; say so.
                    cert.statement = format!(
                        "{}; the full certificate in the state space {}",
                        cert.statement,
                        match &other {
                            Some((_, v)) => format!("was not confirmed in double precision: {}", v.statement),
                            None => "could not be formed".into(),
                        }
                    );
                    cert.full_check = other.map(|(_, v)| v);
                }
            }
        }
        let sstar = ex.critical_scale_bracket(&red);
        rep.critical_scale = sstar.map(|(v, _)| v);
        rep.critical_scale_bracket = sstar.map(|(_, b)| b);
        rep.critical_scale_note = Some(match sstar {
            Some(_) => {
                "every link and input variance multiplied by s stays mean-square stable for s < s*".into()
            }
            None => "unbounded: no noise term reaches the disagreement".into(),
        });
        rep.critical_sigma2_max = sstar.map(|(v, _)| v * ctx.sigma2_max);
    }
    rep.conservatism = match (rep.critical_sigma2_max, ctx.certified_sigma2_max) {
        (Some(c), Some(cert)) if cert > 0.0 => Some(c / cert),
        _ => None,
    };
    // Dropout: critical delivery.
    if opts.critical_delivery && s.channels.is_dropout() {
        rep.critical_delivery = Some(critical_delivery(s, d));
    }
    let agents = ex.model.agents;
    let wanted = match opts.best_alpha {
        BestAlphaPolicy::Always => true,
        BestAlphaPolicy::Auto => agents <= BEST_ALPHA_DEFAULT_AGENTS,
        BestAlphaPolicy::Never => false,
    };
    if wanted {
        rep.best_alpha = Some(best_alpha(&ex, ctx));
    } else if opts.best_alpha == BestAlphaPolicy::Never {
        rep.best_alpha_note = Some("not requested".into());
    } else {
        rep.best_alpha_note = Some(format!(
            "not computed by default above {BEST_ALPHA_DEFAULT_AGENTS} agents (it costs about 100 exact analyses); use --best-alpha"
        ));
    }
    rep.seconds = Some(start.elapsed().as_secs_f64());
    rep
}

/// The smallest common delivery probability q keeping mean-square
/// stability, α and K kept (bisection to 1e-9 on the stable interval ending
/// at q = 1; None when q = 1 itself is unstable).
pub fn critical_delivery(s: &Scenario, d: &Design) -> Option<f64> {
    let stable_at = |q: f64| -> bool {
        let ch = s
            .channels
            .with_uniform_model(ChannelModel::Dropout { delivery: q });
        match model_of(s, &ch, d) {
            Ok(m) => Exact::new(m).stable(),
            Err(_) => false,
        }
    };
    if !stable_at(1.0) {
        return None;
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while hi - lo > 1e-9 {
        let mid = 0.5 * (lo + hi);
        if mid <= 0.0 {
            break;
        }
        if stable_at(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// `best_alpha` by a log-spaced scan over `[α/30, 30α]` refined by golden
/// sections around the best grid points.
pub fn best_alpha(ex: &Exact, ctx: Context) -> BestAlpha {
    let a0 = ex.model.alpha;
    let radius = |a: f64| ex.with_alpha(a).spectral_radius().value;
    let scale = |a: f64| -> f64 {
        let e = ex.with_alpha(a);
        if e.mean_radius >= 1.0 {
            return 0.0;
        }
        match e.phi(1.0, None) {
            Some((red, _)) => e.critical_scale(&red).unwrap_or(f64::INFINITY),
            None => 0.0,
        }
    };
    let grid: Vec<f64> = (0..=40)
        .map(|i| a0 / 30.0 * 900f64.powf(i as f64 / 40.0))
        .collect();
    let refine = |f: &dyn Fn(f64) -> f64, sign: f64| -> (f64, f64, bool) {
        let vals: Vec<f64> = grid.iter().map(|&a| sign * f(a)).collect();
        let (bi, _) = vals.iter().enumerate().fold(
            (0, f64::INFINITY),
            |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc },
        );
        let (mut l, mut h) = (
            grid[bi.saturating_sub(1)].ln(),
            grid[(bi + 1).min(grid.len() - 1)].ln(),
        );
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut c, mut dd) = (h - g * (h - l), l + g * (h - l));
        let (mut fc, mut fd) = (sign * f(c.exp()), sign * f(dd.exp()));
        for _ in 0..40 {
            if fc < fd {
                h = dd;
                dd = c;
                fd = fc;
                c = h - g * (h - l);
                fc = sign * f(c.exp());
            } else {
                l = c;
                c = dd;
                fc = fd;
                dd = l + g * (h - l);
                fd = sign * f(dd.exp());
            }
            if h - l < 1e-9 {
                break;
            }
        }
        let (a, v) = if fc < fd { (c.exp(), fc) } else { (dd.exp(), fd) };
        let (a, v) = if vals[bi] < v {
            (grid[bi], sign * vals[bi])
        } else {
            (a, sign * v)
        };
        let edge = a <= grid[0] * (1.0 + 1e-6) || a >= grid[grid.len() - 1] * (1.0 - 1e-6);
        (a, v, edge)
    };
    let (alpha_min_radius, min_radius, min_radius_at_edge) = refine(&radius, 1.0);
    let (alpha_max_scale, max_scale, max_scale_at_edge) = refine(&scale, -1.0);
    let r2 = ctx.remark2_alpha.map(|a| a / ctx.mean);
    let remark2_radius = r2.map(radius);
    let remark2_scale_raw = r2.map(scale);
    let remark2_scale = remark2_scale_raw.filter(|s| s.is_finite());
    BestAlpha {
        alpha_min_radius,
        min_radius,
        alpha_max_scale,
        max_scale: max_scale.is_finite().then_some(max_scale),
        max_scale_note: (!max_scale.is_finite())
            .then(|| "unbounded: no channel has a variance to scale (s* = ∞ at every α)".to_string()),
        min_radius_at_edge,
        max_scale_at_edge,
        remark2_alpha: r2,
        remark2_radius,
        remark2_scale,
        scale_gain: remark2_scale
            .filter(|&s| s > 0.0 && s.is_finite() && max_scale.is_finite())
            .map(|s| max_scale / s),
        radius_gain: remark2_radius.map(|r| r - min_radius),
        remark2_note: match remark2_scale_raw {
            None => Some(
                "no theorem gives Remark 2's α for this scenario: remark2_* and the gains are null".into(),
            ),
            Some(s) if !s.is_finite() => Some(
                "s* at Remark 2's α is unbounded (no noise): remark2_scale and scale_gain are null".into(),
            ),
            Some(s) if s <= 0.0 => {
                Some("s* at Remark 2's α is 0 (unstable even without noise): scale_gain is null".into())
            }
            Some(_) => None,
        },
    }
}
