//! The lane pass of multi-input agents (`2 ≤ m ≤ MAX_INPUTS`): what
//! [`Simulator::lane_pass_impl`] does for one input, with `y = αK x ∈ ℝᵐ`
//! per agent (agent `i`'s at `y[i·m..(i + 1)·m]`), the aggregated Gaussian
//! draw of an `m`-vector ([`lanes::aggregated_multi`]: `m` normals per
//! agent and step), and `x ← A x + B u` with `B` of `m` columns. Under
//! dropout each link draws one 32-bit uniform per step, as for one input:
//! the link's one channel carries the whole vector `K(xᵢ − xⱼ)`
//! (the exact analysis's channel, [`crate::exact`]). Input noise is one
//! normal per agent on the whole input.
//!
//! The generic pass (any `n`, `m`, compiled for every instruction set) fixes
//! the operations; for the aggregated Gaussian kernel with `n ≤ 8` and
//! `m ≤ 3` an AVX-512 version of the chunk ([`Simulator::gaussian_multi_avx512`])
//! repeats them in registers, with the rows of `A`, `B` and `αK` reduced to
//! their nonzero entries in both (the zeros of the decoupled axes of a
//! drone: 9 of the 36 entries of `A` are nonzero, 6 of the 18 of `B`).
//! Under AVX2 (16 registers of four lanes, too few for eight lanes of
//! three inputs) the link sums of two and three inputs run in
//! [`isa::aggregated_multi_avx2`] (two halves of four lanes, each over all
//! the links) and [`isa::dropout_multi_avx2`], the rest of the agent's
//! step in the generic code with the dimensions fixed at compile time.
//! The instruction-set test (`tests/building_blocks.rs`) checks the bits for
//! `m = 2, 3`.

use super::*;

/// How many agents ahead the multi-input passes prefetch the neighbours'
/// inputs (measured in the AVX-512 chunks: on bench-drones' randomly numbered graph, whose `y` of 1.9 MB per
/// block does not stay in a core's L2 beside the streamed states: 5.6 s
/// against 7.1 s without, 5.5 s four agents ahead; under AVX2 about 3 %).
const PREFETCH_AHEAD: usize = 2;

/// A matrix row by row with its zero entries left out: row `r`'s nonzero
/// entries are `cols[start[r]..start[r + 1]]` with values `vals[..]`, in
/// column order. With `first_term`, a row with no nonzero entry keeps its
/// first column (with value 0), so that every row has a first product.
#[derive(Debug, Clone, Default)]
pub(super) struct SparseRows {
    start: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

impl SparseRows {
    /// The rows of a row-major `rows × cols` matrix.
    pub(super) fn of(a: &[f64], rows: usize, cols: usize, first_term: bool) -> Self {
        let mut out = SparseRows {
            start: vec![0],
            ..Self::default()
        };
        for r in 0..rows {
            let row = &a[r * cols..(r + 1) * cols];
            let before = out.cols.len();
            for (c, &v) in row.iter().enumerate() {
                if v != 0.0 {
                    out.cols.push(c);
                    out.vals.push(v);
                }
            }
            if first_term && out.cols.len() == before && cols > 0 {
                out.cols.push(0);
                out.vals.push(0.0);
            }
            out.start.push(out.cols.len());
        }
        out
    }

    /// Row `r`: its columns and values.
    #[inline(always)]
    pub(super) fn row(&self, r: usize) -> (&[usize], &[f64]) {
        let (s, e) = (self.start[r], self.start[r + 1]);
        (&self.cols[s..e], &self.vals[s..e])
    }
}

/// `Σₜ rowₜ xₜ` over the nonzero entries of a row ([`SparseRows`]), in
/// column order: the first product, then fused multiply-adds.
#[inline(always)]
fn sparse_gain(cols: &[usize], vals: &[f64], x: &[lanes::V]) -> lanes::V {
    let mut acc = x[cols[0]].map(|v| vals[0] * v);
    for (&c, &k) in cols.iter().zip(vals).skip(1) {
        for l in 0..lanes::LANES {
            acc[l] = k.mul_add(x[c][l], acc[l]);
        }
    }
    acc
}

impl SparseRows {
    /// The rows as dense masks, row-major over `rows × cols` entries: `0xff`
    /// (all eight lanes) where the row has the entry, 0 elsewhere: the
    /// masks of the masked multiply-adds of [`Simulator::step_agent_avx512`].
    fn masks(&self, cols: usize) -> Vec<u8> {
        let rows = self.start.len() - 1;
        let mut out = vec![0; rows * cols];
        for r in 0..rows {
            for &c in self.row(r).0 {
                out[r * cols + c] = 0xff;
            }
        }
        out
    }
}

/// The rows of `A`, `B` and `αK` of a multi-input agent, zeros left out,
/// and the same entries as dense masks.
#[derive(Debug, Clone, Default)]
pub(super) struct MultiRows {
    pub(super) a: SparseRows,
    pub(super) b: SparseRows,
    pub(super) ak: SparseRows,
    /// [`SparseRows::masks`] of `a` (`n × n`), `b` (`n × m`), `ak` (`m × n`).
    pub(super) masks: [Vec<u8>; 3],
}

impl MultiRows {
    pub(super) fn new(a: &[f64], b: &[f64], ak: &[f64], n: usize, m: usize) -> Self {
        let (a, b, ak) = (
            SparseRows::of(a, n, n, true),
            SparseRows::of(b, n, m, false),
            SparseRows::of(ak, m, n, true),
        );
        let masks = [a.masks(n), b.masks(m), ak.masks(n)];
        MultiRows { a, b, ak, masks }
    }
}

impl Simulator {
    /// One instantiation of the multi-input pass (`NS`, `MS`) in a function
    /// of its own, compiled for the instruction set (`WIDE`: AVX-512F,
    /// `AVX2`: AVX2 with FMA, set only by the passes compiled for them).
    /// Inlined all into one pass, as before, the 19 instantiations gave an
    /// unoptimised build's pass a frame of 1.1 MB, and a worker thread's
    /// stack overflowed.
    fn multi_at<const WIDE: bool, const AVX2: bool, const NS: usize, const MS: usize>(
        &self,
        p: Part<'_>,
    ) -> lanes::V {
        #[cfg(target_arch = "x86_64")]
        {
            if WIDE {
                // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                return unsafe { self.multi_avx512::<NS, MS>(p) };
            }
            if AVX2 {
                // SAFETY: `AVX2` is set only by `lane_pass_avx2`.
                return unsafe { self.multi_avx2::<NS, MS>(p) };
            }
        }
        self.lane_pass_multi::<false, false, NS, MS>(p)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn multi_avx512<const NS: usize, const MS: usize>(&self, p: Part<'_>) -> lanes::V {
        self.lane_pass_multi::<true, false, NS, MS>(p)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn multi_avx2<const NS: usize, const MS: usize>(&self, p: Part<'_>) -> lanes::V {
        self.lane_pass_multi::<false, true, NS, MS>(p)
    }

    /// The multi-input pass: the AVX-512 chunks for state dimensions 1 to 8
    /// and two or three inputs, the generic code otherwise.
    #[inline(always)]
    pub(super) fn lane_multi_dims<const WIDE: bool, const AVX2: bool>(&self, p: Part<'_>) -> lanes::V {
        macro_rules! by_states {
            ($ms:literal) => {
                match self.n {
                    1 => self.multi_at::<WIDE, AVX2, 1, $ms>(p),
                    2 => self.multi_at::<WIDE, AVX2, 2, $ms>(p),
                    3 => self.multi_at::<WIDE, AVX2, 3, $ms>(p),
                    4 => self.multi_at::<WIDE, AVX2, 4, $ms>(p),
                    5 => self.multi_at::<WIDE, AVX2, 5, $ms>(p),
                    6 => self.multi_at::<WIDE, AVX2, 6, $ms>(p),
                    7 => self.multi_at::<WIDE, AVX2, 7, $ms>(p),
                    8 => self.multi_at::<WIDE, AVX2, 8, $ms>(p),
                    _ => self.multi_at::<WIDE, AVX2, 0, 0>(p),
                }
            };
        }
        match self.m {
            2 => by_states!(2),
            3 => by_states!(3),
            _ => self.multi_at::<WIDE, AVX2, 0, 0>(p),
        }
    }

    /// One step of every lane for the agents of one tile (multi-input
    /// agents), in place, as [`Simulator::lane_pass_impl`] for one input:
    /// returns the tile's share of `D(k)`, overwrites the states with
    /// `x(k + 1)`, writes `y = αK x(k + 1)` (`m` per agent) and the tile's
    /// column sums. `NS`, `MS` are the dimensions when fixed at compile
    /// time (then `WIDE` runs the AVX-512 chunks of the Gaussian kernel),
    /// or 0.
    #[inline(always)]
    pub(super) fn lane_pass_multi<const WIDE: bool, const AVX2: bool, const NS: usize, const MS: usize>(
        &self,
        p: Part<'_>,
    ) -> lanes::V {
        use lanes::{LANES, MAX_INPUTS};
        let n = if NS > 0 { NS } else { self.n };
        let m = if MS > 0 { MS } else { self.m };
        let rows = &self.multi;
        let Part {
            x,
            first,
            centre: c,
            y,
            y_next,
            scratch,
            sums: sums_next,
            rng,
            modes,
            link_sums: _,
        } = p;
        let Scratch { by_tile, z, zi, xi } = scratch;
        let by_tile = *by_tile;
        // Markov switching in the lanes: each union link's modes (the
        // generic loop below; the AVX-512 chunks do not take modes).
        let mask: &[u8] = self.lane_modes.as_ref().map_or(&[], |m| &m.mask);
        let lane_modes = self.lane_modes.as_deref();
        let mixed = lane_modes.is_some_and(|m| m.dropout_modes != 0);
        let wide = WIDE && modes.is_none();
        sums_next.iter_mut().for_each(|v| *v = [0.0; LANES]);
        let mut d = [0.0; LANES];
        let threshold = self.dropout_threshold;
        let end = first + y_next.len() / m;
        // The tile's normals at once, as for one input
        // ([`Simulator::lane_pass_impl`]).
        let chunk = if by_tile {
            CHUNK
        } else {
            (z.len() / m).max(zi.len()).max(1)
        };
        if by_tile {
            rng.fill_normals(&mut z[..(end - first) * m]);
        }
        for c0 in (first..end).step_by(chunk) {
            let c1 = (c0 + chunk).min(end);
            if self.kernel == Kernel::AggregatedGaussian && !by_tile {
                rng.fill_normals(&mut z[..(c1 - c0) * m]);
            }
            let z: &[lanes::V] = if by_tile {
                &z[(c0 - first) * m..(c1 - first) * m]
            } else {
                &z[..((c1 - c0) * m).min(z.len())]
            };
            if !self.input_sd.is_empty() {
                rng.fill_normals(&mut zi[..c1 - c0]);
            }
            #[cfg(target_arch = "x86_64")]
            if wide && NS > 0 && MS > 0 && self.kernel == Kernel::AggregatedGaussian {
                let chunk = GaussianChunk {
                    x: &mut x[(c0 - first) * n..(c1 - first) * n],
                    y,
                    y_next: &mut y_next[(c0 - first) * m..(c1 - first) * m],
                    z,
                    zi: &zi[..if zi.is_empty() { 0 } else { c1 - c0 }],
                    first: c0,
                    centre: c,
                    modes: None,
                    link_sums: &[],
                };
                // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                unsafe {
                    match self.uniform_var {
                        Some(_) => self.gaussian_multi_avx512::<NS, MS, false>(chunk, &mut d, sums_next),
                        None => self.gaussian_multi_avx512::<NS, MS, true>(chunk, &mut d, sums_next),
                    }
                }
                continue;
            }
            #[cfg(target_arch = "x86_64")]
            if wide && NS > 0 && MS > 0 && self.kernel == Kernel::Dropout {
                let chunk = GaussianChunk {
                    x: &mut x[(c0 - first) * n..(c1 - first) * n],
                    y,
                    y_next: &mut y_next[(c0 - first) * m..(c1 - first) * m],
                    z: &[],
                    zi: &zi[..if zi.is_empty() { 0 } else { c1 - c0 }],
                    first: c0,
                    centre: c,
                    modes: None,
                    link_sums: &[],
                };
                // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                unsafe { self.dropout_multi_avx512::<NS, MS>(chunk, rng, &mut d, sums_next) };
                continue;
            }
            for i in c0..c1 {
                let q = i - first;
                #[cfg(target_arch = "x86_64")]
                if MS > 0 {
                    self.prefetch_inputs::<MS>(y, i + PREFETCH_AHEAD);
                }
                let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                let yi = &y[i * m..(i + 1) * m];
                let mut u = [[0.0; LANES]; MAX_INPUTS];
                match (self.kernel, modes) {
                    (Kernel::AggregatedGaussian, Some(step)) => {
                        let zq = &z[(i - c0) * m..(i - c0 + 1) * m];
                        let (from, mk) = (&self.in_from[s..e], &mask[s..e]);
                        let lv = modes::agent_link_var(lane_modes, s, e);
                        // Mixed kinds: the dropout lanes' draws too.
                        let draws = if mixed { Some(&mut *rng) } else { None };
                        modes::aggregated_multi_modes(y, m, from, mk, step, lv, zq, i, draws, &mut u[..m]);
                    }
                    (Kernel::AggregatedGaussian, None) => {
                        let zq = &z[(i - c0) * m..(i - c0 + 1) * m];
                        let (from, var) = (&self.in_from[s..e], self.link_var(s, e));
                        match MS {
                            // SAFETY: `AVX2` is set only by `lane_pass_avx2`.
                            #[cfg(target_arch = "x86_64")]
                            2 if AVX2 => unsafe {
                                isa::aggregated_multi_avx2::<2, 3>(y, from, var, zq, i, &mut u[..m])
                            },
                            #[cfg(target_arch = "x86_64")]
                            3 if AVX2 => unsafe {
                                isa::aggregated_multi_avx2::<3, 6>(y, from, var, zq, i, &mut u[..m])
                            },
                            _ => lanes::aggregated_multi(y, m, from, var, zq, i, &mut u[..m]),
                        }
                    }
                    #[cfg(target_arch = "x86_64")]
                    (Kernel::Dropout, Some(step)) if WIDE && MS > 0 => {
                        let (from, mk) = (&self.in_from[s..e], &mask[s..e]);
                        // SAFETY: `WIDE` is set only by `lane_pass_avx512`,
                        // which this pass is inlined into.
                        unsafe {
                            modes::dropout_modes_links_avx512::<MS>(y, from, mk, step, i, rng, &mut u[..m])
                        };
                    }
                    (Kernel::Dropout, Some(step)) => {
                        // One draw per union link; delivered in lane `l` when
                        // lane `l`'s mode has the link and the draw is below
                        // that mode's threshold (as for one input).
                        for (&j, &mk) in self.in_from[s..e].iter().zip(&mask[s..e]) {
                            let yj = &y[j as usize * m..(j as usize + 1) * m];
                            let r = rng.next_u32();
                            let k = step.lanes[mk as usize];
                            let g: lanes::V = std::array::from_fn(|l| {
                                if r[l] < step.threshold[l] && k >> l & 1 != 0 {
                                    1.0
                                } else {
                                    0.0
                                }
                            });
                            for p in 0..m {
                                for l in 0..LANES {
                                    u[p][l] += g[l] * (yi[p][l] - yj[p][l]);
                                }
                            }
                        }
                    }
                    #[cfg(target_arch = "x86_64")]
                    (Kernel::Dropout, None) if AVX2 && MS > 0 => {
                        // SAFETY: `AVX2` is set only by `lane_pass_avx2`.
                        unsafe {
                            isa::dropout_multi_avx2::<MS>(
                                y,
                                &self.in_from[s..e],
                                i,
                                threshold,
                                rng,
                                &mut u[..m],
                            )
                        }
                    }
                    (Kernel::Dropout, None) => {
                        for &j in &self.in_from[s..e] {
                            let yj = &y[j as usize * m..(j as usize + 1) * m];
                            let r = rng.next_u32();
                            let g: lanes::V =
                                std::array::from_fn(|l| if r[l] < threshold { 1.0 } else { 0.0 });
                            for p in 0..m {
                                for l in 0..LANES {
                                    u[p][l] += g[l] * (yi[p][l] - yj[p][l]);
                                }
                            }
                        }
                    }
                    _ => {
                        for (&j, &mu) in self.in_from[s..e].iter().zip(&self.in_mean[s..e]) {
                            let yj = &y[j as usize * m..(j as usize + 1) * m];
                            for p in 0..m {
                                for l in 0..LANES {
                                    u[p][l] += mu * (yi[p][l] - yj[p][l]);
                                }
                            }
                        }
                    }
                }
                self.input_channel(&mut u[..m], i, modes, zi, i - c0);
                let state = &mut x[q * n..(q + 1) * n];
                add_disagreement(&mut d, state, c);
                // x(k + 1) into a copy, then over the state with the sums
                // (copying the state first instead was a `memcpy` call
                // per agent: 11 % of bench-drones-dropout under AVX2).
                let mut next_small = [[0.0; LANES]; 8];
                let next: &mut [lanes::V] = if n <= 8 { &mut next_small[..n] } else { &mut xi[..] };
                for (r, out) in next.iter_mut().enumerate() {
                    let (ac, av) = rows.a.row(r);
                    let mut v = sparse_gain(ac, av, state);
                    let (bc, bv) = rows.b.row(r);
                    for (&col, &b) in bc.iter().zip(bv) {
                        for l in 0..LANES {
                            v[l] = b.mul_add(u[col][l], v[l]);
                        }
                    }
                    *out = v;
                }
                for ((out, sr), v) in state.iter_mut().zip(sums_next.iter_mut()).zip(next.iter()) {
                    for l in 0..LANES {
                        sr[l] += v[l];
                    }
                    *out = *v;
                }
                for (pi, out) in y_next[q * m..(q + 1) * m].iter_mut().enumerate() {
                    let (kc, kv) = rows.ak.row(pi);
                    *out = sparse_gain(kc, kv, state);
                }
            }
        }
        d
    }

    /// The agents of one chunk of multi-input agents under aggregated
    /// Gaussian links, in AVX-512 registers: the operations of the generic
    /// loop of [`Simulator::lane_pass_multi`] in the same order (so the
    /// same bits). `NS ≤ 8` states, `MS ≤ 3` inputs; `PER_LINK` when the
    /// links have their own variances.
    ///
    /// # Safety
    /// The processor must support AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::needless_range_loop)] // the packed pairs (p, q) index two arrays
    pub(super) unsafe fn gaussian_multi_avx512<const NS: usize, const MS: usize, const PER_LINK: bool>(
        &self,
        p: GaussianChunk<'_>,
        d: &mut lanes::V,
        sums: &mut [lanes::V],
    ) {
        use lanes::pair;
        use std::arch::x86_64::*;
        const PAIRS: usize = 6;
        // SAFETY (every load and store below): a `V` is 8 contiguous f64,
        // accessed unaligned.
        let load = |v: &lanes::V| unsafe { _mm512_loadu_pd(v.as_ptr()) };
        let store = |v: &mut lanes::V, r: __m512d| unsafe { _mm512_storeu_pd(v.as_mut_ptr(), r) };
        let zero = _mm512_setzero_pd();
        let one = _mm512_set1_pd(1.0);
        let tolerance = _mm512_set1_pd(lanes::PIVOT_TOLERANCE);
        let sign = _mm512_set1_epi64(i64::MIN);
        let uniform = _mm512_set1_pd(self.uniform_var.unwrap_or(0.0));
        let c: [__m512d; NS] = std::array::from_fn(|t| load(&p.centre[t]));
        let mut acc_sums: [__m512d; NS] = std::array::from_fn(|r| load(&sums[r]));
        let mut acc_d = load(d);
        for (q, (xq, yq)) in
            p.x.chunks_exact_mut(NS)
                .zip(p.y_next.chunks_exact_mut(MS))
                .enumerate()
        {
            let i = p.first + q;
            let yi: [__m512d; MS] = std::array::from_fn(|r| load(&p.y[i * MS + r]));
            let (s, e) = (self.in_start[i], self.in_start[i + 1]);
            self.prefetch_inputs::<MS>(p.y, i + PREFETCH_AHEAD);
            let mut s1 = [zero; MS];
            let mut cov = [zero; PAIRS];
            for (t, &j) in self.in_from[s..e].iter().enumerate() {
                let yj = &p.y[j as usize * MS..(j as usize + 1) * MS];
                let dv: [__m512d; MS] = std::array::from_fn(|r| _mm512_sub_pd(yi[r], load(&yj[r])));
                for r in 0..MS {
                    s1[r] = _mm512_add_pd(s1[r], dv[r]);
                }
                let v = if PER_LINK {
                    _mm512_set1_pd(self.in_var[s + t])
                } else {
                    one
                };
                for a in 0..MS {
                    let w = if PER_LINK { _mm512_mul_pd(v, dv[a]) } else { dv[a] };
                    for b in a..MS {
                        let k = pair(MS, a, b);
                        cov[k] = _mm512_fmadd_pd(w, dv[b], cov[k]);
                    }
                }
            }
            if !PER_LINK {
                for ck in cov.iter_mut().take(MS * (MS + 1) / 2) {
                    *ck = _mm512_mul_pd(uniform, *ck);
                }
            }
            // u = s₁ + L z ([`lanes::factor_times`]).
            let mut u = s1;
            let tol: [__m512d; MS] = std::array::from_fn(|k| _mm512_mul_pd(tolerance, cov[pair(MS, k, k)]));
            for k in 0..MS {
                let dk = cov[pair(MS, k, k)];
                let keep = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(dk, tol[k]);
                let zk = load(&p.z[q * MS + k]);
                if k + 1 < MS {
                    let r = _mm512_maskz_div_pd(keep, one, dk);
                    let w = _mm512_mul_pd(_mm512_sqrt_pd(r), zk);
                    for a in k..MS {
                        u[a] = _mm512_fmadd_pd(cov[pair(MS, k, a)], w, u[a]);
                    }
                    for a in k + 1..MS {
                        // `−(C_ka·r)`: the sign bit flipped (exactly the
                        // generic code's negation, signed zeros included).
                        let f = _mm512_castsi512_pd(_mm512_xor_epi64(
                            _mm512_castpd_si512(_mm512_mul_pd(cov[pair(MS, k, a)], r)),
                            sign,
                        ));
                        for b in a..MS {
                            let ab = pair(MS, a, b);
                            cov[ab] = _mm512_fmadd_pd(f, cov[pair(MS, k, b)], cov[ab]);
                        }
                    }
                } else {
                    let sq = _mm512_maskz_sqrt_pd(keep, dk);
                    u[k] = _mm512_fmadd_pd(sq, zk, u[k]);
                }
            }
            let zi = p.zi.get(q);
            // SAFETY: this chunk is compiled for AVX-512F.
            unsafe { self.step_agent_avx512::<NS, MS>(i, u, zi, xq, yq, &c, &mut acc_d, &mut acc_sums) };
        }
        store(d, acc_d);
        for r in 0..NS {
            store(&mut sums[r], acc_sums[r]);
        }
    }

    /// The common end of an agent's step in the AVX-512 chunks: the input
    /// `u` times the input channel's `fma(σ̃ᵢ, z̃ᵢ, 1)` (with `zi`), the
    /// agent's share of `D`, `x ← A x + B u` with the column sums, and
    /// `y = αK x`: the operations of [`Simulator::lane_pass_multi`], the
    /// rows' zeros skipped in the same way ([`SparseRows`]), without a
    /// branch: every entry is a multiply-add masked by whether the sparse
    /// row has it ([`MultiRows::masks`]; a masked-off one leaves the sum
    /// as it is), and each row's sum starts from `−0`, so that its first
    /// multiply-add rounds as the sparse row's first product does
    /// (`fma(a, x, −0) = a·x` for every `a·x`, `±0` included). The loops
    /// are unrolled by the dimensions, so the states stay in registers.
    /// Tests on the entries instead (skipping the zeros by branches) took
    /// 1.16 × the time of bench-drones' pass (one thread, median of 11,
    /// alternated): some seventy compares and branches per agent.
    ///
    /// # Safety
    /// The processor must support AVX-512F (the function is inlined into
    /// the chunks compiled for it).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn step_agent_avx512<const NS: usize, const MS: usize>(
        &self,
        i: usize,
        mut u: [std::arch::x86_64::__m512d; MS],
        zi: Option<&lanes::V>,
        xq: &mut [lanes::V],
        yq: &mut [lanes::V],
        c: &[std::arch::x86_64::__m512d; NS],
        acc_d: &mut std::arch::x86_64::__m512d,
        acc_sums: &mut [std::arch::x86_64::__m512d; NS],
    ) {
        use std::arch::x86_64::*;
        // SAFETY (the whole body): AVX-512F is there (the contract); a `V`
        // is 8 contiguous f64, accessed unaligned.
        unsafe {
            // `Σₜ rowₜ xₜ` over the row's entries in column order (a row
            // of zeros: `0·x₀`), as `sparse_gain`; a macro, so that the
            // intrinsics stay in the caller compiled for AVX-512.
            macro_rules! row_gain {
                ($row:expr, $mask:expr, $x:expr, $len:expr) => {{
                    let mut v = _mm512_set1_pd(-0.0);
                    for t in 0..$len {
                        v = _mm512_mask3_fmadd_pd(_mm512_set1_pd($row[t]), $x[t], v, $mask[t]);
                    }
                    v
                }};
            }
            let [mask_a, mask_b, mask_ak] = &self.multi.masks;
            if let Some(zi) = zi {
                let sd = _mm512_set1_pd(self.input_sd[i]);
                let g = _mm512_fmadd_pd(sd, _mm512_loadu_pd(zi.as_ptr()), _mm512_set1_pd(1.0));
                for ur in u.iter_mut() {
                    *ur = _mm512_mul_pd(*ur, g);
                }
            }
            let mut xi = [_mm512_setzero_pd(); NS];
            for t in 0..NS {
                xi[t] = _mm512_loadu_pd(xq[t].as_ptr());
            }
            for t in 0..NS {
                let ev = _mm512_sub_pd(xi[t], c[t]);
                *acc_d = _mm512_fmadd_pd(ev, ev, *acc_d);
            }
            let mut xn = [_mm512_setzero_pd(); NS];
            for r in 0..NS {
                let mut v = row_gain!(
                    &self.a[r * NS..(r + 1) * NS],
                    &mask_a[r * NS..(r + 1) * NS],
                    xi,
                    NS
                );
                let mb = &mask_b[r * MS..(r + 1) * MS];
                for (p, &b) in self.b[r * MS..(r + 1) * MS].iter().enumerate() {
                    v = _mm512_mask3_fmadd_pd(_mm512_set1_pd(b), u[p], v, mb[p]);
                }
                acc_sums[r] = _mm512_add_pd(acc_sums[r], v);
                xn[r] = v;
                _mm512_storeu_pd(xq[r].as_mut_ptr(), v);
            }
            for (p, out) in yq.iter_mut().enumerate() {
                let g = row_gain!(
                    &self.ak[p * NS..(p + 1) * NS],
                    &mask_ak[p * NS..(p + 1) * NS],
                    xn,
                    NS
                );
                _mm512_storeu_pd(out.as_mut_ptr(), g);
            }
        }
    }

    /// The agents of one chunk of multi-input agents under dropout links,
    /// in AVX-512 registers: per link one 32-bit uniform per lane
    /// ([`lanes::LaneRng::next_u32`]), the gain `g = 1` below the
    /// threshold and 0 otherwise, and `uₚ ← uₚ + g·(yᵢₚ − yⱼₚ)`: the
    /// operations of [`Simulator::lane_pass_multi`] in the same order.
    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn dropout_multi_avx512<const NS: usize, const MS: usize>(
        &self,
        p: GaussianChunk<'_>,
        rng: &mut lanes::LaneRng,
        d: &mut lanes::V,
        sums: &mut [lanes::V],
    ) {
        use std::arch::x86_64::*;
        // SAFETY (every load and store below): a `V` is 8 contiguous f64,
        // accessed unaligned; `[u64; 8]` likewise.
        let load = |v: &lanes::V| unsafe { _mm512_loadu_pd(v.as_ptr()) };
        let store = |v: &mut lanes::V, r: __m512d| unsafe { _mm512_storeu_pd(v.as_mut_ptr(), r) };
        let zero = _mm512_setzero_pd();
        let one = _mm512_set1_pd(1.0);
        let threshold = _mm512_set1_epi64(self.dropout_threshold as i64);
        let c: [__m512d; NS] = std::array::from_fn(|t| load(&p.centre[t]));
        let mut acc_sums: [__m512d; NS] = std::array::from_fn(|r| load(&sums[r]));
        let mut acc_d = load(d);
        for (q, (xq, yq)) in
            p.x.chunks_exact_mut(NS)
                .zip(p.y_next.chunks_exact_mut(MS))
                .enumerate()
        {
            let i = p.first + q;
            let yi: [__m512d; MS] = std::array::from_fn(|r| load(&p.y[i * MS + r]));
            let mut u = [zero; MS];
            self.prefetch_inputs::<MS>(p.y, i + PREFETCH_AHEAD);
            for &j in &self.in_from[self.in_start[i]..self.in_start[i + 1]] {
                let yj = &p.y[j as usize * MS..(j as usize + 1) * MS];
                // SAFETY: this chunk is compiled for AVX-512F.
                let r = unsafe { rng.next_u32_avx512() };
                let g = _mm512_maskz_mov_pd(_mm512_cmplt_epu64_mask(r, threshold), one);
                for (ur, (yir, yjr)) in u.iter_mut().zip(yi.iter().zip(yj)) {
                    *ur = _mm512_add_pd(*ur, _mm512_mul_pd(g, _mm512_sub_pd(*yir, load(yjr))));
                }
            }
            let zi = p.zi.get(q);
            // SAFETY: this chunk is compiled for AVX-512F.
            unsafe { self.step_agent_avx512::<NS, MS>(i, u, zi, xq, yq, &c, &mut acc_d, &mut acc_sums) };
        }
        store(d, acc_d);
        for r in 0..NS {
            store(&mut sums[r], acc_sums[r]);
        }
    }

    /// Prefetches the inputs `y` (`MS` per agent) of agent `i`'s
    /// neighbours into L1, if there is an agent `i`.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(super) fn prefetch_inputs<const MS: usize>(&self, y: &[lanes::V], i: usize) {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        if i >= self.agents {
            return;
        }
        for &j in &self.in_from[self.in_start[i]..self.in_start[i + 1]] {
            let yj = &y[j as usize * MS..(j as usize + 1) * MS];
            for v in yj {
                // SAFETY: a hint, for an address within `y`.
                unsafe { _mm_prefetch::<_MM_HINT_T0>(v.as_ptr().cast()) };
            }
        }
    }
}
