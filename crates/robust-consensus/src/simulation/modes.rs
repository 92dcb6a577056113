//! Markov switching in the lane kernels: the modes' link tables merged
//! into one (their union, each link marked with the modes that have it),
//! and each step's modes of the lanes.
//!
//! The eight runs of a lane block are in eight modes of their own at a
//! step, so the pass cannot switch its link table per step. It runs the
//! union of the modes' links instead, and a link counts for lane `l` only
//! where lane `l`'s mode has it: each union link carries the set of modes
//! that have it (`mask`, one bit per mode), and each step a table maps
//! every such set to the lanes whose mode is in it ([`LaneStep`]). A link
//! absent from a lane's mode adds nothing to that lane's sums (a masked
//! add, the same operation in the AVX-512 and the portable code, so the
//! same bits). Each mode's one link variance, or its dropout threshold,
//! is a per-lane vector of the step; where some mode's links have
//! variances of their own, every union link carries its variance in every
//! mode ([`LaneModes::link_var`]) and the pass reads lane `l`'s from it.
//!
//! Where it applies (else the scalar kernel runs each step's mode, which
//! takes any switching network): at most [`lanes::MAX_INPUTS`] inputs
//! (multi-input agents in the generic pass of [`super::lane_multi`],
//! compiled for every instruction set, with [`aggregated_multi_modes`] for
//! Gaussian links and one masked Bernoulli draw per union link for dropout;
//! single-input agents also in the AVX-512 chunks), at most eight modes, in
//! every mode either independent Gaussian links (aggregated sampling, one
//! variance or a variance per link; a noise-free mode is a variance of 0)
//! or Bernoulli dropout under one delivery probability, and input channels
//! common to the modes or each mode's own ([`LaneModes::input_sd`]).
//!
//! Modes of both kinds (a Gaussian regime and a dropout one: a bad regime
//! that drops packets rather than adding noise) run in the Gaussian pass
//! with one 32-bit draw per union link besides, every step and whatever the
//! lanes' modes ([`aggregated_modes`], [`aggregated_multi_modes`]): each lane adds a
//! link by its own mode's kind, so the other kind's draws go unused in
//! that lane. Mixed kinds and per-mode input channels run in the generic
//! pass (compiled for every instruction set; the single-input AVX-512
//! chunks take one kind and common input channels). The mode chain
//! of a run is drawn exactly as the scalar kernel draws it (its own
//! generator seeded from `(seed, run)`), so a run's modes do not depend on
//! the kernel.

use super::*;

/// The modes' links merged, for the lane kernels (module docs).
#[derive(Debug, Clone)]
pub(super) struct LaneModes {
    /// For each incoming link of the union (aligned with
    /// `Simulator::in_from`), the modes that have it: bit `s` for mode `s`.
    pub(super) mask: Vec<u8>,
    /// Each mode's one link variance `σ_s²` (Gaussian modes; 1 for every
    /// mode when `link_var` is in use).
    pub(super) var: Vec<f64>,
    /// Where some mode gives its links variances of their own: the
    /// variance of every union link in every mode, `link_var[e·S + s]`
    /// (`S` modes; 0 where mode `s` lacks the link). Empty otherwise.
    pub(super) link_var: Vec<f64>,
    /// The number of modes `S`.
    pub(super) mask_modes: usize,
    /// Each mode's dropout threshold (`delivery · 2³²`; dropout modes).
    pub(super) threshold: Vec<u64>,
    /// Where the modes mix the two kinds: bit `s` for each mode `s` of
    /// Bernoulli dropout links (the others Gaussian). 0 otherwise.
    pub(super) dropout_modes: u8,
    /// Where the modes' input channels differ: `σ̃_i` of agent `i` in mode
    /// `s` at `input_sd[s·N + i]` (0 in a mode without input noise).
    /// Empty otherwise (the simulator's own `input_sd` then holds them).
    pub(super) input_sd: Vec<f64>,
}

impl LaneModes {
    /// Whether every mode has links of one kind and the same input
    /// channels (the AVX-512 chunks of one input take these modes; mixed
    /// kinds and per-mode input channels run in the generic pass).
    pub(super) fn uniform(&self) -> bool {
        self.dropout_modes == 0 && self.input_sd.is_empty()
    }
}

/// The modes of a block's lanes at one step, as the pass reads them.
#[derive(Clone, Copy)]
pub(super) struct LaneStep {
    /// For every set of modes (a link's `mask`), the lanes whose mode is
    /// in it: bit `l` for lane `l`.
    pub(super) lanes: [u8; 256],
    /// The link variance of each lane's mode.
    pub(super) var: lanes::V,
    /// The dropout threshold of each lane's mode.
    pub(super) threshold: [u64; lanes::LANES],
    /// Each lane's mode, and the number of modes (the stride of
    /// [`LaneModes::link_var`]).
    pub(super) mode: [usize; lanes::LANES],
    pub(super) modes: usize,
    /// The lanes whose mode has dropout links (mixed kinds: bit `l` for
    /// lane `l`); 0 otherwise.
    pub(super) dropout: u8,
}

impl LaneStep {
    /// The step of lanes in modes `mode`.
    pub(super) fn new(m: &LaneModes, mode: &[usize; lanes::LANES]) -> Self {
        let mut lanes = [0u8; 256];
        for (set, out) in lanes.iter_mut().enumerate() {
            for (l, &s) in mode.iter().enumerate() {
                if set >> s & 1 != 0 {
                    *out |= 1 << l;
                }
            }
        }
        LaneStep {
            lanes,
            var: mode.map(|s| m.var.get(s).copied().unwrap_or(0.0)),
            threshold: mode.map(|s| m.threshold.get(s).copied().unwrap_or(0)),
            mode: *mode,
            modes: m.mask_modes,
            dropout: (0..lanes::LANES).fold(0u8, |acc, l| acc | ((m.dropout_modes >> mode[l] & 1) << l)),
        }
    }
}

impl Simulator {
    /// The union of the modes' links as this simulator's link table, with
    /// the kernel of the modes' kind, when the lane kernels take the modes
    /// (module docs); otherwise the simulator is left as it is.
    pub(super) fn with_lane_modes(mut self, modes: &[Simulator]) -> Self {
        // A mode's one variance; 1 for a mode whose links have their own
        // (then `link_var` holds them all).
        let gaussian = |m: &Simulator| match m.kernel {
            Kernel::AggregatedGaussian => Some(m.uniform_var.unwrap_or(1.0)),
            Kernel::Deterministic if m.in_mean.iter().all(|&mu| mu == 1.0) => Some(0.0),
            _ => None,
        };
        let dropout = |m: &Simulator| match m.kernel {
            Kernel::Dropout => Some(m.dropout_threshold),
            Kernel::Deterministic if m.in_mean.iter().all(|&mu| mu == 1.0) => Some(1u64 << 32),
            _ => None,
        };
        let same_inputs = modes.iter().all(|m| {
            m.input_sd.len() == modes[0].input_sd.len()
                && m.input_sd
                    .iter()
                    .zip(&modes[0].input_sd)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
        });
        if self.m > lanes::MAX_INPUTS || modes.is_empty() || modes.len() > 8 {
            return self;
        }
        let var: Option<Vec<f64>> = modes.iter().map(gaussian).collect();
        let threshold: Option<Vec<u64>> = modes.iter().map(dropout).collect();
        // Noise-free in every mode: the Gaussian kind with variances 0.
        // Mixed kinds: the Gaussian pass with one 32-bit draw per union
        // link besides, each lane adding by its mode's kind (`dropout_modes`;
        // a dropout mode's variance 0, a Gaussian mode's threshold unused).
        let (kernel, var, threshold, dropout_modes) = match (var, threshold) {
            (Some(v), _) => (Kernel::AggregatedGaussian, v, Vec::new(), 0u8),
            (None, Some(t)) => (Kernel::Dropout, Vec::new(), t, 0u8),
            (None, None) => {
                let mut var = Vec::with_capacity(modes.len());
                let mut threshold = Vec::with_capacity(modes.len());
                let mut bits = 0u8;
                for (s, m) in modes.iter().enumerate() {
                    match (gaussian(m), dropout(m)) {
                        (Some(v), _) => {
                            var.push(v);
                            threshold.push(0);
                        }
                        (None, Some(t)) => {
                            var.push(0.0);
                            threshold.push(t);
                            bits |= 1 << s;
                        }
                        (None, None) => return self,
                    }
                }
                (Kernel::AggregatedGaussian, var, threshold, bits)
            }
        };
        let per_link = kernel == Kernel::AggregatedGaussian
            && modes
                .iter()
                .any(|m| m.kernel == Kernel::AggregatedGaussian && m.uniform_var.is_none());
        let var = if per_link {
            // A dropout mode keeps its 0 (its lanes add no variance).
            (0..var.len())
                .map(|s| if dropout_modes >> s & 1 != 0 { 0.0 } else { 1.0 })
                .collect()
        } else {
            var
        };
        let agents = self.agents;
        let mut in_start = Vec::with_capacity(agents + 1);
        let mut in_from = Vec::new();
        let mut mask = Vec::new();
        in_start.push(0);
        let mut links: Vec<(u32, u8)> = Vec::new();
        for i in 0..agents {
            links.clear();
            for (s, m) in modes.iter().enumerate() {
                let from = &m.in_from[m.in_start[i]..m.in_start[i + 1]];
                links.extend(from.iter().map(|&j| (j, 1u8 << s)));
            }
            links.sort_unstable_by_key(|&(j, _)| j);
            for &(j, bit) in links.iter() {
                if in_from.len() > in_start[i] && in_from.last() == Some(&j) {
                    *mask.last_mut().expect("a link") |= bit;
                } else {
                    in_from.push(j);
                    mask.push(bit);
                }
            }
            in_start.push(in_from.len());
        }
        let len = in_from.len();
        // Each union link's variance in each mode (0 where the mode lacks
        // it: its adds are masked anyway).
        let count = modes.len();
        let mut link_var = Vec::new();
        if per_link {
            link_var = vec![0.0; len * count];
            for i in 0..agents {
                for e in in_start[i]..in_start[i + 1] {
                    let j = in_from[e];
                    for (sm, m) in modes.iter().enumerate() {
                        let (a, b) = (m.in_start[i], m.in_start[i + 1]);
                        if let Some(t) = m.in_from[a..b].iter().position(|&f| f == j) {
                            link_var[e * count + sm] = match m.kernel {
                                Kernel::AggregatedGaussian => m.uniform_var.unwrap_or(m.in_var[a + t]),
                                _ => 0.0,
                            };
                        }
                    }
                }
            }
        }
        self.in_start = in_start;
        self.in_from = in_from;
        self.in_slot = vec![0; len];
        self.in_mean = vec![1.0; len];
        self.in_var = vec![1.0; len];
        self.uniform_var = Some(1.0);
        self.band = 0;
        self.banded = Vec::new();
        self.order = Vec::new();
        self.ordered = Default::default();
        self.kernel = kernel;
        // Input channels: the common ones, or each mode's (a mode without
        // input noise: σ̃ = 0, whose gain fma(0, z̃, 1) = 1 is exact).
        let input_sd = if same_inputs {
            self.input_sd = modes[0].input_sd.clone();
            Vec::new()
        } else {
            self.input_sd = vec![0.0; agents];
            let mut all = vec![0.0; count * agents];
            for (s, m) in modes.iter().enumerate() {
                if !m.input_sd.is_empty() {
                    all[s * agents..(s + 1) * agents].copy_from_slice(&m.input_sd);
                }
            }
            all
        };
        self.lane_modes = Some(Box::new(LaneModes {
            mask,
            var,
            link_var,
            mask_modes: count,
            threshold,
            dropout_modes,
            input_sd,
        }));
        self
    }
}

/// [`lanes::aggregated`] on the links of each lane's mode: `c_j = y_i − y_j`
/// added into lane `l`'s sums only where `step.lanes[mask_j]` has bit `l`
/// (`s₁ ← s₁ + c_j`, `s₂ ← fma(c_j, c_j, s₂)` in link order), then
/// `s₂ ← σ_l²·s₂` with lane `l`'s mode's variance and `u = fma(√s₂, z, s₁)`.
/// Where the modes' links have variances of their own (`link_var` this
/// agent's slice of [`LaneModes::link_var`], else empty), `s₂ ← fma(σ_jl²·c_j,
/// c_j, s₂)` with link `j`'s variance in lane `l`'s mode, and `σ_l² = 1`.
/// The exact operations of [`masked_links_avx512`] (the same bits).
///
/// With `rng` (mixed kinds, [`LaneModes::dropout_modes`]): one 32-bit
/// uniform per lane and union link in link order ([`lanes::LaneRng::next_u32`],
/// drawn whatever the lanes' modes); a lane in a dropout mode adds `c_j` to
/// `s₁` only where its draw is below its mode's threshold, and nothing to
/// `s₂`, and its `u = s₁`.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the pieces of one agent's draw
pub(super) fn aggregated_modes(
    y: &[lanes::V],
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    link_var: &[f64],
    z: &lanes::V,
    i: usize,
    mut rng: Option<&mut lanes::LaneRng>,
) -> lanes::V {
    use lanes::LANES;
    let yi = y[i];
    let mut s1 = [0.0; LANES];
    let mut s2 = [0.0; LANES];
    for (t, (&j, &mk)) in from.iter().zip(mask).enumerate() {
        let yj = &y[j as usize];
        let (gaussian, adds) = link_lanes(step, mk, rng.as_deref_mut());
        let v = lane_link_var(step, link_var, t);
        for l in 0..LANES {
            let c = yi[l] - yj[l];
            if adds >> l & 1 != 0 {
                s1[l] += c;
            }
            if gaussian >> l & 1 != 0 {
                s2[l] = match v {
                    Some(v) => (v[l] * c).mul_add(c, s2[l]),
                    None => c.mul_add(c, s2[l]),
                };
            }
        }
    }
    std::array::from_fn(|l| {
        if step.dropout >> l & 1 != 0 {
            s1[l]
        } else {
            (step.var[l] * s2[l]).sqrt().mul_add(z[l], s1[l])
        }
    })
}

/// The lanes that take a union link of modes `mask` at this step:
/// `(gaussian, adds)`, the lanes whose mode has it and is Gaussian (they
/// add to the variance sums), and those that add its difference (those and
/// the dropout lanes whose draw delivered it). Draws one 32-bit uniform
/// per lane from `rng` (mixed kinds); without it every lane is Gaussian.
#[inline(always)]
fn link_lanes(step: &LaneStep, mask: u8, rng: Option<&mut lanes::LaneRng>) -> (u8, u8) {
    let k = step.lanes[mask as usize];
    match rng {
        None => (k, k),
        Some(rng) => {
            let r = rng.next_u32();
            let delivered =
                (0..lanes::LANES).fold(0u8, |acc, l| acc | (u8::from(r[l] < step.threshold[l]) << l));
            let gaussian = k & !step.dropout;
            (gaussian, gaussian | (k & step.dropout & delivered))
        }
    }
}

/// Link `t`'s variance in each lane's mode, from an agent's slice of
/// [`LaneModes::link_var`] (None: the modes' one variances apply).
#[inline(always)]
pub(super) fn lane_link_var(step: &LaneStep, link_var: &[f64], t: usize) -> Option<lanes::V> {
    (!link_var.is_empty()).then(|| std::array::from_fn(|l| link_var[t * step.modes + step.mode[l]]))
}

/// An agent's slice of [`LaneModes::link_var`] (links `s..e`; empty when
/// the modes' one variances apply).
#[inline(always)]
pub(super) fn agent_link_var(lm: Option<&LaneModes>, s: usize, e: usize) -> &[f64] {
    match lm {
        Some(m) if !m.link_var.is_empty() => &m.link_var[s * m.mask_modes..e * m.mask_modes],
        _ => &[],
    }
}

/// [`lanes::aggregated_multi`] on the links of each lane's mode (`m ≥ 2`
/// inputs): per link in link order, for the lanes whose mode has it,
/// `cₚ = yᵢₚ − yⱼₚ`, `s₁ₚ ← s₁ₚ + cₚ` and `Cₚq ← fma(cₚ, c_q, Cₚq)` for
/// `p ≤ q` in packed order (`fma(σ_jl²·cₚ, c_q, Cₚq)` where the links have
/// variances of their own, as in [`aggregated_modes`]); then `C ← σ_l²·C`
/// with lane `l`'s mode's variance, and `u = s₁ + L z` ([`lanes::factor_times`]). The lanes whose
/// mode lacks a link add nothing for it (the same bits in every build:
/// this generic code is the only one for switching multi-input agents).
/// With `rng` (mixed kinds) the draws and the dropout lanes' adds of
/// [`aggregated_modes`]; the dropout lanes keep `C = 0` (their variance 0),
/// so [`lanes::factor_times`] adds nothing to their `u = s₁`.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the pieces of one agent's draw
pub(super) fn aggregated_multi_modes(
    y: &[lanes::V],
    m: usize,
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    link_var: &[f64],
    z: &[lanes::V],
    i: usize,
    rng: Option<&mut lanes::LaneRng>,
    u: &mut [lanes::V],
) {
    use lanes::{MAX_INPUTS, MAX_PAIRS};
    // Room on the stack by `m`, as in `lanes::aggregated_multi`.
    match m {
        2 => aggregated_multi_modes_in::<2, 3>(y, m, from, mask, step, link_var, z, i, rng, u),
        3 => aggregated_multi_modes_in::<3, 6>(y, m, from, mask, step, link_var, z, i, rng, u),
        _ => {
            aggregated_multi_modes_in::<MAX_INPUTS, MAX_PAIRS>(y, m, from, mask, step, link_var, z, i, rng, u)
        }
    }
}

/// [`aggregated_multi_modes`] with room for `M` inputs and `P` pairs.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn aggregated_multi_modes_in<const M: usize, const P: usize>(
    y: &[lanes::V],
    m: usize,
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    link_var: &[f64],
    z: &[lanes::V],
    i: usize,
    mut rng: Option<&mut lanes::LaneRng>,
    u: &mut [lanes::V],
) {
    use lanes::LANES;
    let yi = &y[i * m..(i + 1) * m];
    let mut c = [[0.0; LANES]; P];
    let mut s1 = [[0.0; LANES]; M];
    for (t, (&j, &mk)) in from.iter().zip(mask).enumerate() {
        let yj = &y[j as usize * m..(j as usize + 1) * m];
        let (gaussian, adds) = link_lanes(step, mk, rng.as_deref_mut());
        let v = lane_link_var(step, link_var, t);
        let mut d = [[0.0; LANES]; M];
        for p in 0..m {
            for l in 0..LANES {
                if adds >> l & 1 != 0 {
                    d[p][l] = yi[p][l] - yj[p][l];
                    s1[p][l] += d[p][l];
                }
            }
        }
        let mut pq = 0;
        for p in 0..m {
            for q in p..m {
                for l in 0..LANES {
                    if gaussian >> l & 1 != 0 {
                        let w = match v {
                            Some(v) => v[l] * d[p][l],
                            None => d[p][l],
                        };
                        c[pq][l] = w.mul_add(d[q][l], c[pq][l]);
                    }
                }
                pq += 1;
            }
        }
    }
    for cpq in c[..m * (m + 1) / 2].iter_mut() {
        for (cl, vl) in cpq.iter_mut().zip(&step.var) {
            *cl *= vl;
        }
    }
    u[..m].copy_from_slice(&s1[..m]);
    lanes::factor_times::<M>(m, &mut c, z, u);
}

impl Simulator {
    /// The input channel of agent `i` on its input `u` in every lane pass:
    /// each lane's mode's `σ̃` where the modes' input channels differ
    /// ([`lane_input_gain`]), else the common one ([`input_gain`]), else
    /// nothing. `zi` holds the chunk's input normals (agent `i`'s at
    /// `k`; empty without input noise).
    #[inline(always)]
    pub(super) fn input_channel(
        &self,
        u: &mut [lanes::V],
        i: usize,
        step: Option<&LaneStep>,
        zi: &[lanes::V],
        k: usize,
    ) {
        match (self.lane_modes.as_deref(), step) {
            (Some(lm), Some(step)) if !lm.input_sd.is_empty() => lane_input_gain(u, lm, step, i, &zi[k]),
            _ if !self.input_sd.is_empty() => input_gain(u, self.input_sd[i], &zi[k]),
            _ => {}
        }
    }
}

/// The input channel of agent `i` with each lane's mode's `σ̃`
/// ([`LaneModes::input_sd`]): `uₚ ← uₚ·fma(σ̃_l, z̃_l, 1)`.
#[inline(always)]
pub(super) fn lane_input_gain(u: &mut [lanes::V], lm: &LaneModes, step: &LaneStep, i: usize, z: &lanes::V) {
    let agents = lm.input_sd.len() / lm.mask_modes.max(1);
    let sd: lanes::V = std::array::from_fn(|l| lm.input_sd[step.mode[l] * agents + i]);
    for up in u {
        for l in 0..lanes::LANES {
            up[l] *= sd[l].mul_add(z[l], 1.0);
        }
    }
}

/// `(Σⱼ cⱼ, σ²·Σⱼ cⱼ²)` of [`aggregated_modes`] in AVX-512 registers, each
/// link's adds masked to the lanes whose mode has it, over exactly `D`
/// links (unrolled), or any number with `D = 0`; `PER_LINK`: each link's
/// variance in each lane's mode from `link_var` (then `σ² = 1`).
///
/// # Safety
/// The caller must be compiled for AVX-512F (the intrinsics are inlined
/// into it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn masked_links_avx512<const D: usize, const PER_LINK: bool>(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    link_var: &[f64],
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    let d = if D > 0 { D } else { from.len() };
    let (from, mask) = (&from[..d], &mask[..d]);
    // SAFETY (the whole body): AVX-512F is there (the contract); a `V` is
    // 8 contiguous f64, loaded unaligned.
    unsafe {
        let mut s1 = _mm512_setzero_pd();
        let mut s2 = _mm512_setzero_pd();
        for t in 0..d {
            let c = _mm512_sub_pd(yi, _mm512_loadu_pd(y[from[t] as usize].as_ptr()));
            let k: __mmask8 = step.lanes[mask[t] as usize];
            s1 = _mm512_mask_add_pd(s1, k, s1, c);
            let w = match lane_link_var(step, link_var, t) {
                Some(v) if PER_LINK => _mm512_mul_pd(_mm512_loadu_pd(v.as_ptr()), c),
                _ => c,
            };
            s2 = _mm512_mask3_fmadd_pd(w, c, s2, k);
        }
        let var = _mm512_loadu_pd(step.var.as_ptr());
        (s1, _mm512_mul_pd(var, s2))
    }
}

/// [`aggregated_modes`] with its draws (mixed kinds, one input) in AVX-512
/// registers: the same operations in the same order (a masked add for
/// `s₁`, a masked fused multiply-add for `s₂`, the dropout lanes' `u = s₁`
/// blended in), so the same bits; the uniforms drawn in AVX-512 registers
/// ([`lanes::LaneRng::next_u32_avx512`]: the same draws).
///
/// # Safety
/// The caller must be compiled for AVX-512F (the intrinsics are inlined
/// into it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the pieces of one agent's draw
pub(super) unsafe fn mixed_links_avx512(
    y: &[lanes::V],
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    link_var: &[f64],
    z: &lanes::V,
    i: usize,
    rng: &mut lanes::LaneRng,
) -> lanes::V {
    use std::arch::x86_64::*;
    // SAFETY (the whole body): AVX-512F is there (the contract); a `V` is
    // 8 contiguous f64, and `[u64; 8]` 8 contiguous u64, accessed
    // unaligned. (No closures: they would not be compiled for AVX-512F.)
    unsafe {
        let yi = _mm512_loadu_pd(y[i].as_ptr());
        let threshold = _mm512_loadu_si512(step.threshold.as_ptr().cast());
        let dropout: __mmask8 = step.dropout;
        let mut s1 = _mm512_setzero_pd();
        let mut s2 = _mm512_setzero_pd();
        for (t, (&j, &mk)) in from.iter().zip(mask).enumerate() {
            let c = _mm512_sub_pd(yi, _mm512_loadu_pd(y[j as usize].as_ptr()));
            let delivered = _mm512_cmplt_epu64_mask(rng.next_u32_avx512(), threshold);
            let k: __mmask8 = step.lanes[mk as usize];
            let gaussian = k & !dropout;
            let adds = gaussian | (k & dropout & delivered);
            s1 = _mm512_mask_add_pd(s1, adds, s1, c);
            let w = match lane_link_var(step, link_var, t) {
                Some(v) => _mm512_mul_pd(_mm512_loadu_pd(v.as_ptr()), c),
                None => c,
            };
            s2 = _mm512_mask3_fmadd_pd(w, c, s2, gaussian);
        }
        let var = _mm512_loadu_pd(step.var.as_ptr());
        let g = _mm512_fmadd_pd(
            _mm512_sqrt_pd(_mm512_mul_pd(var, s2)),
            _mm512_loadu_pd(z.as_ptr()),
            s1,
        );
        let mut out = [0.0; lanes::LANES];
        _mm512_storeu_pd(out.as_mut_ptr(), _mm512_mask_blend_pd(dropout, g, s1));
        out
    }
}

/// The dropout links of agent `i` (`M` inputs, `y` of agent `j` at
/// `y[j·M..(j + 1)·M]`) under switching in AVX-512 registers: per union
/// link one 32-bit uniform per lane ([`lanes::LaneRng::next_u32_avx512`]),
/// delivered in lane `l` when lane `l`'s mode has the link and the draw is
/// below that mode's threshold, `uₚ ← uₚ + g·(yᵢₚ − yⱼₚ)` with `g` 1 or 0
/// from `u = 0`: the operations of the generic loops of
/// [`Simulator::lane_pass_impl`] and [`Simulator::lane_pass_multi`] in the
/// same order, so the same bits. Writes `u` (`M` entries).
///
/// # Safety
/// The caller must be compiled for AVX-512F (the intrinsics are inlined
/// into it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the pieces of one agent's draw
pub(super) unsafe fn dropout_modes_links_avx512<const M: usize>(
    y: &[lanes::V],
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    i: usize,
    rng: &mut lanes::LaneRng,
    u: &mut [lanes::V],
) {
    use std::arch::x86_64::*;
    let (own, u) = (&y[i * M..(i + 1) * M], &mut u[..M]);
    // SAFETY (the whole body): as for `mixed_links_avx512`.
    unsafe {
        let threshold = _mm512_loadu_si512(step.threshold.as_ptr().cast());
        let one = _mm512_set1_pd(1.0);
        let mut yi = [_mm512_setzero_pd(); M];
        for (v, o) in yi.iter_mut().zip(own) {
            *v = _mm512_loadu_pd(o.as_ptr());
        }
        let mut acc = [_mm512_setzero_pd(); M];
        for (&j, &mk) in from.iter().zip(mask) {
            let yj = &y[j as usize * M..(j as usize + 1) * M];
            let k: __mmask8 = step.lanes[mk as usize];
            let delivered = _mm512_mask_cmplt_epu64_mask(k, rng.next_u32_avx512(), threshold);
            let g = _mm512_maskz_mov_pd(delivered, one);
            for p in 0..M {
                let c = _mm512_sub_pd(yi[p], _mm512_loadu_pd(yj[p].as_ptr()));
                acc[p] = _mm512_add_pd(acc[p], _mm512_mul_pd(g, c));
            }
        }
        for (o, v) in u.iter_mut().zip(acc) {
            _mm512_storeu_pd(o.as_mut_ptr(), v);
        }
    }
}

/// [`masked_links_avx512`] with the degrees up to 8 unrolled.
///
/// # Safety
/// The caller must be compiled for AVX-512F (the intrinsics are inlined
/// into it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn masked_scaled_links_avx512(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    from: &[u32],
    mask: &[u8],
    step: &LaneStep,
    link_var: &[f64],
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    // SAFETY: the caller is compiled for AVX-512F (the contract).
    if !link_var.is_empty() {
        return unsafe { masked_links_avx512::<0, true>(y, yi, from, mask, step, link_var) };
    }
    // SAFETY: as above.
    unsafe {
        match from.len() {
            1 => masked_links_avx512::<1, false>(y, yi, from, mask, step, &[]),
            2 => masked_links_avx512::<2, false>(y, yi, from, mask, step, &[]),
            3 => masked_links_avx512::<3, false>(y, yi, from, mask, step, &[]),
            4 => masked_links_avx512::<4, false>(y, yi, from, mask, step, &[]),
            5 => masked_links_avx512::<5, false>(y, yi, from, mask, step, &[]),
            6 => masked_links_avx512::<6, false>(y, yi, from, mask, step, &[]),
            7 => masked_links_avx512::<7, false>(y, yi, from, mask, step, &[]),
            8 => masked_links_avx512::<8, false>(y, yi, from, mask, step, &[]),
            _ => masked_links_avx512::<0, false>(y, yi, from, mask, step, &[]),
        }
    }
}
