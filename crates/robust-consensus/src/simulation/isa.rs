//! Instruction-set variants: detection at run time, the AVX-512 routines
//! of the link sums that the lane pass calls, and the AVX2 ones of
//! multi-input agents (otherwise the AVX2 and baseline builds use the
//! portable code of [`super::lanes`]); every variant gives the same bits,
//! tested in `tests/building_blocks.rs`.

use super::*;

/// The instruction set a lane pass is compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// The baseline build (SSE2 on x86-64).
    Plain,
    /// AVX2 with FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The widest the processor has.
    pub(super) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Plain
    }
}

/// `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` of [`lanes::aggregated`] in AVX-512 registers, with
/// the same operations in the same order (so the same bits), over exactly
/// `D` links (unrolled), or over any number with `D = 0`. `var` holds the
/// link variances (`PER_LINK`), or is not read: then the second sum is
/// `Σⱼ cⱼ²`, which the caller multiplies by the one variance
/// ([`scaled_links_avx512`]).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(super) fn links_avx512<const D: usize, const PER_LINK: bool>(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    from: &[u32],
    var: &[f64],
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    let d = if D > 0 { D } else { from.len() };
    let (from, var) = (&from[..d], &var[..if PER_LINK { d } else { 0 }]);
    let mut s1 = _mm512_setzero_pd();
    let mut s2 = _mm512_setzero_pd();
    for t in 0..d {
        // SAFETY: a `V` is 8 contiguous f64, loaded unaligned.
        let c = _mm512_sub_pd(yi, unsafe { _mm512_loadu_pd(y[from[t] as usize].as_ptr()) });
        s1 = _mm512_add_pd(s1, c);
        let w = if PER_LINK {
            _mm512_mul_pd(_mm512_set1_pd(var[t]), c)
        } else {
            c
        };
        s2 = _mm512_fmadd_pd(w, c, s2);
    }
    (s1, s2)
}

/// [`links_avx512`] for `G` agents side by side, for the chunks of a
/// graph without a band: agent `a`'s links are `from[start[a]..][..deg[a]]`
/// (and `var` alike), each entry where the neighbour's `y` starts, counted
/// in `f64` (`in_lines`: the agent times 8, which the load's address takes
/// without the shift an index into `y` needs; 3 to 8 % off bench-regular,
/// medians of 11, alternated). Returns `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` of each agent,
/// or `Σⱼ cⱼ²` for the second without `PER_LINK`.
///
/// With `MASKED` the loop runs over the largest of the `G` degrees for all
/// of them, each agent's adds past its own degree masked off (a masked add
/// or fused multiply-add leaves its accumulator as it was, so each agent's
/// links get the same operations in the same order: the same bits); its
/// `y` there is not loaded (masked loads), and `from` and `var` must hold
/// `start[a]` plus that largest degree entries (asserted). Without
/// `MASKED` the `G` degrees must be equal (every group of a regular graph;
/// asserted): the same operations without the masks, which with `G = 8`
/// took about 15 % off bench-regular against four masked (a Zen 5
/// processor, medians of 7, alternated).
///
/// Why: one agent's sums are a chain of dependent adds (four cycles a
/// link for the fused multiply-add), which the processor overlapped with
/// the next agent's only in part; four or eight chains side by side keep
/// the vector units busy. And one loop for the group instead of a jump by
/// each agent's degree: on the random geometric graph of bench-geometric
/// (degrees 2 to 27) that jump and the exit of the loop were mispredicted
/// nearly every agent, a fifth of the time of the link sums.
///
/// Always inlined, and so not compiled for AVX-512 itself (the two do not
/// go together): left a function of its own, as `#[inline]` left it at
/// some of its call sites (two out-of-line copies in the build), the eight
/// agents' `y` and sums went through memory at every group; inlined
/// everywhere, bench-regular's loop took 0.89 of the time (median of 11,
/// alternated; bench-ring run through this path instead of its band's
/// had taken 1.18 times the time).
///
/// # Safety
/// The caller must be compiled for AVX-512F (the intrinsics are inlined
/// into it), and every entry of `from` that the loop reads must be where
/// an agent's `y` starts in `y` (a table of offsets like `in_lines`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn grouped_links_avx512<const G: usize, const PER_LINK: bool, const MASKED: bool>(
    y: &[lanes::V],
    yi: [std::arch::x86_64::__m512d; G],
    from: &[u32],
    var: &[f64],
    start: [usize; G],
    deg: [usize; G],
) -> [(std::arch::x86_64::__m512d, std::arch::x86_64::__m512d); G] {
    use std::arch::x86_64::*;
    let max = deg.iter().copied().max().unwrap_or(0);
    assert!(MASKED || deg.iter().all(|&d| d == max));
    for &st in &start {
        assert!(st + max <= from.len() && (!PER_LINK || st + max <= var.len()));
    }
    // SAFETY (the intrinsics): the processor has AVX-512F (the contract).
    unsafe {
        let mut s1 = [_mm512_setzero_pd(); G];
        let mut s2 = [_mm512_setzero_pd(); G];
        for t in 0..max {
            for a in 0..G {
                // SAFETY: `start[a] + t < from.len()` (asserted above).
                let j = *from.get_unchecked(start[a] + t) as usize;
                debug_assert!(j < y.len() * lanes::LANES);
                // SAFETY: `j` is where an agent's `y` starts (every entry
                // of `in_lines` is), 8 contiguous f64, loaded unaligned
                // (masked: only where `k` is set).
                let at = y.as_ptr().cast::<f64>().add(j);
                let k: __mmask8 = if t < deg[a] { 0xff } else { 0 };
                let yj = if MASKED {
                    _mm512_maskz_loadu_pd(k, at)
                } else {
                    _mm512_loadu_pd(at)
                };
                let c = _mm512_sub_pd(yi[a], yj);
                s1[a] = if MASKED {
                    _mm512_mask_add_pd(s1[a], k, s1[a], c)
                } else {
                    _mm512_add_pd(s1[a], c)
                };
                let w = if PER_LINK {
                    // SAFETY: `start[a] + t < var.len()` (asserted above).
                    _mm512_mul_pd(_mm512_set1_pd(*var.get_unchecked(start[a] + t)), c)
                } else {
                    c
                };
                s2[a] = if MASKED {
                    _mm512_mask3_fmadd_pd(w, c, s2[a], k)
                } else {
                    _mm512_fmadd_pd(w, c, s2[a])
                };
            }
        }
        let mut out = [(_mm512_setzero_pd(), _mm512_setzero_pd()); G];
        for a in 0..G {
            out[a] = (s1[a], s2[a]);
        }
        out
    }
}

/// [`links_avx512`] under one variance for an agent `i` whose links are
/// the band `i − K, …, i − 1, i + 1, …, i + K` ([`band_of`]), in that
/// order (the link order): the same operations, with the neighbours at
/// fixed distances, so that the loads need no index (10 % off the bench
/// ring's run).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(super) fn band_links_avx512<const K: usize>(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    i: usize,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    assert!(i >= K && i + K < y.len());
    // SAFETY: `i ± d` for `d ≤ K` is within `y` (just checked).
    let at = |d: isize| unsafe { y.as_ptr().add(i).offset(d) };
    let mut s1 = _mm512_setzero_pd();
    let mut s2 = _mm512_setzero_pd();
    for t in 0..2 * K {
        let d = if t < K {
            t as isize - K as isize
        } else {
            (t - K + 1) as isize
        };
        // SAFETY: a `V` is 8 contiguous f64, loaded unaligned.
        let c = _mm512_sub_pd(yi, unsafe { _mm512_loadu_pd((*at(d)).as_ptr()) });
        s1 = _mm512_add_pd(s1, c);
        s2 = _mm512_fmadd_pd(c, c, s2);
    }
    (s1, s2)
}

/// `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` of [`links_avx512`] for any number of links and
/// either kind of variance: degrees up to 8 with the links unrolled (the
/// exit of a loop over them was mispredicted at nearly every agent), and
/// under one variance `σ²·Σⱼ cⱼ²`, as under per-link variances.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(super) fn scaled_links_avx512(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    from: &[u32],
    var: lanes::Var<'_>,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    macro_rules! by_degree {
        ($per_link:literal, $v:expr) => {
            match from.len() {
                1 => links_avx512::<1, $per_link>(y, yi, from, $v),
                2 => links_avx512::<2, $per_link>(y, yi, from, $v),
                3 => links_avx512::<3, $per_link>(y, yi, from, $v),
                4 => links_avx512::<4, $per_link>(y, yi, from, $v),
                5 => links_avx512::<5, $per_link>(y, yi, from, $v),
                6 => links_avx512::<6, $per_link>(y, yi, from, $v),
                7 => links_avx512::<7, $per_link>(y, yi, from, $v),
                8 => links_avx512::<8, $per_link>(y, yi, from, $v),
                _ => links_avx512::<0, $per_link>(y, yi, from, $v),
            }
        };
    }
    match var {
        lanes::Var::Uniform(v) => {
            let (s1, s2) = by_degree!(false, &[]);
            (s1, _mm512_mul_pd(_mm512_set1_pd(v), s2))
        }
        lanes::Var::PerLink(v) => by_degree!(true, v),
    }
}

/// [`lanes::aggregated`] in AVX-512 registers (the same operations in the same
/// order, so the same bits).
///
/// # Safety
/// The processor must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn aggregated_avx512(
    y: &[lanes::V],
    from: &[u32],
    var: lanes::Var<'_>,
    z: &lanes::V,
    i: usize,
) -> lanes::V {
    use std::arch::x86_64::*;
    // SAFETY (all loads and stores): a `V` is 8 contiguous f64; unaligned.
    let yi = unsafe { _mm512_loadu_pd(y[i].as_ptr()) };
    let (s1, s2) = scaled_links_avx512(y, yi, from, var);
    let zv = unsafe { _mm512_loadu_pd(z.as_ptr()) };
    let u = _mm512_fmadd_pd(_mm512_sqrt_pd(s2), zv, s1);
    let mut out = [0.0; lanes::LANES];
    unsafe { _mm512_storeu_pd(out.as_mut_ptr(), u) };
    out
}

/// The dropout links of a one-input agent `i` in AVX-512 registers: per
/// link one 32-bit uniform per lane ([`lanes::LaneRng::next_u32_avx512`]),
/// `g = 1` below the threshold and 0 otherwise, and `u ← u + g·(yᵢ − yⱼ)`
/// (a product, then a sum, from `u = 0`): the operations of the generic
/// loop of [`Simulator::lane_pass_impl`] in the same order, so the same
/// bits.
///
/// # Safety
/// The processor must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn dropout_links_avx512(
    y: &[lanes::V],
    from: &[u32],
    i: usize,
    threshold: u64,
    rng: &mut lanes::LaneRng,
) -> lanes::V {
    use std::arch::x86_64::*;
    // The draws are below 2³², the threshold at most 2³² (as unsigned).
    let threshold = _mm512_set1_epi64(threshold as i64);
    let one = _mm512_set1_pd(1.0);
    // SAFETY (every load and store): a `V` is 8 contiguous f64, unaligned.
    let load = |v: &lanes::V| unsafe { _mm512_loadu_pd(v.as_ptr()) };
    let yi = load(&y[i]);
    let mut u = _mm512_setzero_pd();
    for &j in from {
        // SAFETY: this function is compiled for AVX-512F.
        let r = unsafe { rng.next_u32_avx512() };
        let g = _mm512_maskz_mov_pd(_mm512_cmplt_epu64_mask(r, threshold), one);
        u = _mm512_add_pd(u, _mm512_mul_pd(g, _mm512_sub_pd(yi, load(&y[j as usize]))));
    }
    let mut out = [0.0; lanes::LANES];
    // SAFETY: as above.
    unsafe { _mm512_storeu_pd(out.as_mut_ptr(), u) };
    out
}

/// [`lanes::aggregated_multi`] for `M` inputs (`P = M(M + 1)/2` pairs)
/// under AVX2: the lanes in two halves of four, each over all the links, so
/// that a half's differences, sums and products stay in the 16 registers
/// (the portable code, eight lanes of three inputs at once, spilled them to
/// the stack: 9.9 s against 8.4–8.9 s for bench-drones on an AVX2
/// processor).
/// The same operations in the same order in every lane, so the same bits.
///
/// # Safety
/// The processor must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn aggregated_multi_avx2<const M: usize, const P: usize>(
    y: &[lanes::V],
    from: &[u32],
    var: lanes::Var<'_>,
    z: &[lanes::V],
    i: usize,
    u: &mut [lanes::V],
) {
    use lanes::{LANES, Var};
    use std::arch::x86_64::*;
    let mut c = [[0.0; LANES]; P];
    let mut s1 = [[0.0; LANES]; M];
    let own = &y[i * M..(i + 1) * M];
    for off in [0, LANES / 2] {
        // SAFETY (every load and store): four of a `V`'s 8 contiguous f64
        // from `off ≤ 4`, unaligned.
        let load = |v: &lanes::V| unsafe { _mm256_loadu_pd(v.as_ptr().add(off)) };
        let yi: [__m256d; M] = std::array::from_fn(|p| load(&own[p]));
        let mut s = [_mm256_setzero_pd(); M];
        let mut cc = [_mm256_setzero_pd(); P];
        for (t, &j) in from.iter().enumerate() {
            let yj = &y[j as usize * M..(j as usize + 1) * M];
            let d: [__m256d; M] = std::array::from_fn(|p| _mm256_sub_pd(yi[p], load(&yj[p])));
            for p in 0..M {
                s[p] = _mm256_add_pd(s[p], d[p]);
            }
            let mut k = 0;
            for p in 0..M {
                let w = match var {
                    Var::Uniform(_) => d[p],
                    Var::PerLink(v) => _mm256_mul_pd(_mm256_set1_pd(v[t]), d[p]),
                };
                for dq in &d[p..] {
                    cc[k] = _mm256_fmadd_pd(w, *dq, cc[k]);
                    k += 1;
                }
            }
        }
        for (out, v) in s1.iter_mut().zip(s) {
            unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(off), v) };
        }
        for (out, v) in c.iter_mut().zip(cc) {
            unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(off), v) };
        }
    }
    lanes::draw_from_sums::<M>(M, var, &mut c, &s1, z, u);
}

/// The dropout links of a multi-input agent `i` under AVX2: per link one
/// 32-bit uniform per lane ([`lanes::LaneRng::next_u32`]), `g = 1` below
/// the threshold and 0 otherwise, and `uₚ ← uₚ + g·(yᵢₚ − yⱼₚ)` (a product,
/// then a sum), the operations of the generic loop of
/// [`Simulator::lane_pass_multi`] in the same order, so the same bits
/// (that loop compiled to scalar code: 17.4 s for bench-drones-dropout).
///
/// # Safety
/// The processor must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn dropout_multi_avx2<const M: usize>(
    y: &[lanes::V],
    from: &[u32],
    i: usize,
    threshold: u64,
    rng: &mut lanes::LaneRng,
    u: &mut [lanes::V],
) {
    use std::arch::x86_64::*;
    // The draws are below 2³², the threshold at most 2³²: a signed
    // comparison of 64-bit lanes is the unsigned one.
    let threshold = _mm256_set1_epi64x(threshold as i64);
    let one = _mm256_set1_pd(1.0);
    // SAFETY (every load and store): four of a `V`'s 8 contiguous f64 (or
    // of 8 contiguous u64) from `off ≤ 4`, unaligned.
    let load = |v: &lanes::V, off: usize| unsafe { _mm256_loadu_pd(v.as_ptr().add(off)) };
    let own = &y[i * M..(i + 1) * M];
    let yi: [[__m256d; 2]; M] = std::array::from_fn(|p| [load(&own[p], 0), load(&own[p], 4)]);
    let mut acc: [[__m256d; 2]; M] = std::array::from_fn(|_| [_mm256_setzero_pd(); 2]);
    for &j in from {
        let yj = &y[j as usize * M..(j as usize + 1) * M];
        // SAFETY: this function is compiled for AVX2.
        let r = unsafe { rng.next_u32_avx2() };
        let g: [__m256d; 2] = std::array::from_fn(|h| {
            _mm256_and_pd(_mm256_castsi256_pd(_mm256_cmpgt_epi64(threshold, r[h])), one)
        });
        for p in 0..M {
            for h in 0..2 {
                let d = _mm256_sub_pd(yi[p][h], load(&yj[p], 4 * h));
                acc[p][h] = _mm256_add_pd(acc[p][h], _mm256_mul_pd(g[h], d));
            }
        }
    }
    for (out, a) in u.iter_mut().zip(acc) {
        for (h, v) in a.into_iter().enumerate() {
            unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(4 * h), v) };
        }
    }
}

/// One chunk of agents for [`Simulator::gaussian_chunk_avx512`]: their
/// states (agent `first` on) and next `y`, every agent's `y`, the chunk's
/// link and input normals (`zi` empty without input noise), the centre.
#[cfg(target_arch = "x86_64")]
pub(super) struct GaussianChunk<'a> {
    pub(super) x: &'a mut [lanes::V],
    pub(super) y: &'a [lanes::V],
    pub(super) y_next: &'a mut [lanes::V],
    pub(super) z: &'a [lanes::V],
    pub(super) zi: &'a [lanes::V],
    pub(super) first: usize,
    pub(super) centre: &'a [lanes::V],
    /// The lanes' modes at this step (Markov switching in the lanes).
    pub(super) modes: Option<&'a LaneStep>,
    /// Every agent's link sums, computed beforehand (or empty).
    pub(super) link_sums: &'a [[lanes::V; 2]],
}
