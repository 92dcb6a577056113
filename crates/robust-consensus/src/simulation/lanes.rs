//! Structure-of-arrays arithmetic over [`LANES`] independent runs, for the
//! vectorised kernels.
//!
//! Each lane is one run with its own xoshiro256++ generator (the state
//! words of all lanes side by side, so one update advances every lane), and
//! its own stream of standard normals by the ziggurat method (Marsaglia &
//! Tsang, 2000) with 2048 layers (so that only 0.23 % of draws, 1.8 % of the
//! 8-lane vectors, need the slow path; 1024 layers sent 3.4 % of the vectors
//! there, 256 layers 11 %; the tables take 32 KiB). No
//! crate offers a lane-parallel, bit-deterministic normal sampler
//! (`rand_distr`'s ziggurat draws one value at a time and its tables are
//! private), so it is written here:
//!
//! * A draw is one 64-bit word `b` of the lane: layer `i = b mod 2048`,
//!   `u = 2 + ⌊b/2¹²⌋·2⁻⁵² − 3 ∈ [−1, 1)` and `x = u·X[i]`. If
//!   `|x| < X[i+1]` (99.77 % of draws) `x` is the normal.
//! * Otherwise, in layer 0 the value lies in the tail beyond `R = X[1]`:
//!   `a = −ln(U₁)/R`, `c = −ln(U₂)` until `2c > a²`, giving `±(R + a)`; in a
//!   layer `i ≥ 1` the wedge test accepts `x` when
//!   `f(X[i]) + (f(X[i+1]) − f(X[i]))·U < f(x)`, `f(x) = e^{−x²/2}`, with one
//!   more word `U`; a rejected draw starts again with a new word.
//! * `X[1] = R = 4.216370409511897`, every layer has area
//!   `V = R f(R) + √(π/2) erfc(R/√2) = 0.0006126065176240464`:
//!   `X[0] = V/f(R)` (the base strip with the tail), `f(X[i+1]) = f(X[i]) +
//!   V/X[i]`, `X[2048] = 0`. `R` is the root, found by bisection (as
//!   Marsaglia & Tsang found theirs for 128 and 256 layers; the same search
//!   reproduces their R = 3.654152885361009 for 256), for which the top layer
//!   closes with area `V` (to 1.5e-11 relative; the same search gives
//!   R = 4.038849846109504 for 1024 layers). The tables are computed at first
//!   use with this module's own `ln` and `exp`, so they are the same bits on
//!   every machine.
//! * `ln u = e·ln 2 + ln m` with `u = 2ᵉm`, `m ∈ [√½, √2)`, and
//!   `ln m = 2 atanh s = 2(s + s³/3 + … + s²³/23)`, `s = (m − 1)/(m + 1)`,
//!   `|s| ≤ 0.172` (error below 1e-17 relative); `eᵗ = 2ᵏ eʳ`,
//!   `|r| ≤ ln2/2`, by Taylor to `r¹³` (below 1e-16 relative).
//!
//! The fast path of 8 lanes at once is written with AVX-512 intrinsics
//! ([`LaneRng::fill_normals`] picks it at run time), because the compiler's
//! automatic vectorisation of the table look-ups and of the rare
//! per-lane retries proved fragile; every other machine runs the same
//! algorithm lane by lane. Both give the same bits (a test checks it): only
//! the order in which lanes are served differs, and lanes never interact.
//! The tests compare `ln` and `exp` with the standard library, the tables
//! with their defining recurrence, and the samples' moments and
//! distribution function with the normal law. The sampler uses no fused
//! multiply-add (nor needs one), so its output is a pure function of the
//! lane's seed on every machine and thread count.

use std::sync::LazyLock;

/// Runs per lane group.
pub const LANES: usize = 8;

/// A value per lane.
pub type V = [f64; LANES];

/// The xoshiro256++ state words of every lane.
type State = [[u64; LANES]; 4];

/// xoshiro256++ per lane.
#[derive(Debug, Clone)]
pub struct LaneRng {
    s: State,
    /// A cached upper 32-bit half per lane.
    half: [u64; LANES],
    have_half: bool,
}

/// The xoshiro256++ state of a seed: SplitMix64 expansion (the standard
/// seeding of the xoshiro family).
pub fn xoshiro_state(seed: u64) -> [u64; 4] {
    let mut z = seed;
    let mut next = || {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut r = z;
        r = (r ^ (r >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        r = (r ^ (r >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        r ^ (r >> 31)
    };
    [next(), next(), next(), next()]
}

/// One xoshiro256++ step of one generator: its output, and the state
/// words advanced.
#[inline(always)]
fn xoshiro_step(s0: &mut u64, s1: &mut u64, s2: &mut u64, s3: &mut u64) -> u64 {
    let out = s0.wrapping_add(*s3).rotate_left(23).wrapping_add(*s0);
    let t = *s1 << 17;
    *s2 ^= *s0;
    *s3 ^= *s1;
    *s1 ^= *s2;
    *s0 ^= *s3;
    *s2 ^= t;
    *s3 = s3.rotate_left(45);
    out
}

/// Layers of the ziggurat.
pub const LAYERS: usize = 2048;
/// The layer bits of a draw.
const LAYER_MASK: u64 = LAYERS as u64 - 1;
/// `X[1]`, where the tail begins.
pub const ZIG_R: f64 = 4.216_370_409_511_897;
/// The area of every layer.
pub const ZIG_AREA: f64 = 0.000_612_606_517_624_046_4;

/// Layer edges `X[i]` and `f(X[i])` (module docs).
#[doc(hidden)] // pub for tests/building_blocks.rs
pub struct Ziggurat {
    pub x: [f64; LAYERS + 1],
    pub f: [f64; LAYERS + 1],
}

#[doc(hidden)] // pub for tests/building_blocks.rs
pub static ZIGGURAT: LazyLock<Ziggurat> = LazyLock::new(|| {
    let f = |x: f64| exp(-0.5 * x * x);
    let mut x = [0.0; LAYERS + 1];
    x[0] = ZIG_AREA / f(ZIG_R);
    x[1] = ZIG_R;
    for i in 1..LAYERS - 1 {
        x[i + 1] = (-2.0 * ln(f(x[i]) + ZIG_AREA / x[i])).sqrt();
    }
    x[LAYERS] = 0.0;
    Ziggurat { x, f: x.map(f) }
});

/// One xoshiro256++ step of the eight lanes' generators in AVX-512
/// registers, the state words `s` as four vectors (word `k` of every
/// lane in `s[k]`): the output, and `s` advanced (as `xoshiro_step` lane
/// by lane).
///
/// # Safety
/// The caller must be compiled for AVX-512F (the intrinsics are inlined
/// into it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn xoshiro_avx512(s: &mut [std::arch::x86_64::__m512i; 4]) -> std::arch::x86_64::__m512i {
    use std::arch::x86_64::*;
    let [s0, s1, s2, s3] = *s;
    // SAFETY: AVX-512F is there (the contract).
    unsafe {
        let b = _mm512_add_epi64(_mm512_rol_epi64::<23>(_mm512_add_epi64(s0, s3)), s0);
        let t = _mm512_slli_epi64::<17>(s1);
        let s2 = _mm512_xor_si512(s2, s0);
        let s3 = _mm512_xor_si512(s3, s1);
        let s1 = _mm512_xor_si512(s1, s2);
        let s0 = _mm512_xor_si512(s0, s3);
        let s2 = _mm512_xor_si512(s2, t);
        *s = [s0, s1, s2, _mm512_rol_epi64::<45>(s3)];
        b
    }
}

/// One xoshiro256++ step of four lanes' generators in AVX2 registers (the
/// state words as four vectors, as in [`xoshiro_avx512`]; the rotations
/// by two shifts): the output, and `s` advanced.
///
/// # Safety
/// The caller must be compiled for AVX2 (the intrinsics are inlined into
/// it).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn xoshiro_avx2(s: &mut [std::arch::x86_64::__m256i; 4]) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    let [s0, s1, s2, s3] = *s;
    // SAFETY: AVX2 is there (the contract).
    unsafe {
        let t0 = _mm256_add_epi64(s0, s3);
        let rot = _mm256_or_si256(_mm256_slli_epi64::<23>(t0), _mm256_srli_epi64::<41>(t0));
        let b = _mm256_add_epi64(rot, s0);
        let t = _mm256_slli_epi64::<17>(s1);
        let s2 = _mm256_xor_si256(s2, s0);
        let s3 = _mm256_xor_si256(s3, s1);
        let s1 = _mm256_xor_si256(s1, s2);
        let s0 = _mm256_xor_si256(s0, s3);
        let s2 = _mm256_xor_si256(s2, t);
        let s3 = _mm256_or_si256(_mm256_slli_epi64::<45>(s3), _mm256_srli_epi64::<19>(s3));
        *s = [s0, s1, s2, s3];
        b
    }
}

impl LaneRng {
    /// Whether two generators are in the same state (the cached halves
    /// aside).
    #[doc(hidden)] // pub for tests/building_blocks.rs
    pub fn same_state(&self, other: &LaneRng) -> bool {
        self.s == other.s
    }

    /// One generator per lane from the lanes' seeds.
    pub fn new(seeds: [u64; LANES]) -> Self {
        let mut s = [[0u64; LANES]; 4];
        for (l, &seed) in seeds.iter().enumerate() {
            let st = xoshiro_state(seed);
            for w in 0..4 {
                s[w][l] = st[w];
            }
        }
        LaneRng {
            s,
            half: [0; LANES],
            have_half: false,
        }
    }

    /// The next 64 random bits of every lane.
    #[inline(always)]
    pub fn next_u64(&mut self) -> [u64; LANES] {
        let mut out = [0u64; LANES];
        let [s0, s1, s2, s3] = &mut self.s;
        for l in 0..LANES {
            out[l] = xoshiro_step(&mut s0[l], &mut s1[l], &mut s2[l], &mut s3[l]);
        }
        out
    }

    /// The next 64 random bits of lane `l` alone.
    #[inline]
    fn lane_u64(&mut self, l: usize) -> u64 {
        let [s0, s1, s2, s3] = &mut self.s;
        xoshiro_step(&mut s0[l], &mut s1[l], &mut s2[l], &mut s3[l])
    }

    /// A uniform in `(0, 1)` of lane `l`: `(2k + 1)·2⁻⁵³`, `k` the top 52 bits.
    fn lane_open01(&mut self, l: usize) -> f64 {
        f64::from_bits(ONE | (self.lane_u64(l) >> 12)) - (1.0 - 1.0 / (1u64 << 53) as f64)
    }

    /// 32 random bits per lane (halves of one 64-bit draw, low half first).
    #[inline(always)]
    pub fn next_u32(&mut self) -> [u64; LANES] {
        if self.have_half {
            self.have_half = false;
            self.half
        } else {
            let r = self.next_u64();
            let mut lo = [0u64; LANES];
            for l in 0..LANES {
                lo[l] = r[l] & 0xffff_ffff;
                self.half[l] = r[l] >> 32;
            }
            self.have_half = true;
            lo
        }
    }

    /// [`LaneRng::next_u32`] in an AVX-512 register: the same draws, the
    /// four state words of the eight lanes stepped as four vectors (as in
    /// [`LaneRng::fill_normals_avx512`]). The portable loop over the lanes,
    /// compiled inside the AVX-512 dropout pass of bench-drones-dropout,
    /// came out as some eighty shuffles and moves a draw.
    ///
    /// # Safety
    /// The caller must be compiled for AVX-512F (the intrinsics are inlined
    /// into it).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(super) unsafe fn next_u32_avx512(&mut self) -> std::arch::x86_64::__m512i {
        use std::arch::x86_64::*;
        // SAFETY: AVX-512F is there (the contract); each state word and
        // `half` are 8 contiguous u64, accessed unaligned.
        unsafe {
            if self.have_half {
                self.have_half = false;
                return _mm512_loadu_si512(self.half.as_ptr().cast());
            }
            let mut st = [_mm512_setzero_si512(); 4];
            for (v, w) in st.iter_mut().zip(&self.s) {
                *v = _mm512_loadu_si512(w.as_ptr().cast());
            }
            let b = xoshiro_avx512(&mut st);
            for (w, v) in self.s.iter_mut().zip(st) {
                _mm512_storeu_si512(w.as_mut_ptr().cast(), v);
            }
            _mm512_storeu_si512(self.half.as_mut_ptr().cast(), _mm512_srli_epi64::<32>(b));
            self.have_half = true;
            _mm512_and_si512(b, _mm512_set1_epi64(0xffff_ffff))
        }
    }

    /// [`LaneRng::next_u32`] in two AVX2 registers (lanes 0–3, then 4–7):
    /// the same draws, each half's state words stepped as four vectors
    /// ([`xoshiro_avx2`]). The portable loop over the lanes, compiled for
    /// AVX2, stepped the generators in general registers and built the
    /// comparisons' masks byte by byte.
    ///
    /// # Safety
    /// The caller must be compiled for AVX2 (the intrinsics are inlined
    /// into it).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(super) unsafe fn next_u32_avx2(&mut self) -> [std::arch::x86_64::__m256i; 2] {
        use std::arch::x86_64::*;
        // SAFETY: AVX2 is there (the contract); four of the 8 contiguous
        // u64 of a state word or of `half` from `4h ≤ 4`, accessed
        // unaligned. (Loops, not closures: a closure would not be compiled
        // for AVX2.)
        unsafe {
            let mut out = [_mm256_setzero_si256(); 2];
            if self.have_half {
                self.have_half = false;
                for (h, o) in out.iter_mut().enumerate() {
                    *o = _mm256_loadu_si256(self.half.as_ptr().add(4 * h).cast());
                }
                return out;
            }
            for (h, o) in out.iter_mut().enumerate() {
                let mut st = [_mm256_setzero_si256(); 4];
                for (v, w) in st.iter_mut().zip(&self.s) {
                    *v = _mm256_loadu_si256(w.as_ptr().add(4 * h).cast());
                }
                let b = xoshiro_avx2(&mut st);
                for (w, v) in self.s.iter_mut().zip(st) {
                    _mm256_storeu_si256(w.as_mut_ptr().add(4 * h).cast(), v);
                }
                _mm256_storeu_si256(
                    self.half.as_mut_ptr().add(4 * h).cast(),
                    _mm256_srli_epi64::<32>(b),
                );
                *o = _mm256_and_si256(b, _mm256_set1_epi64x(0xffff_ffff));
            }
            self.have_half = true;
            out
        }
    }

    /// Fills `out` with standard normals, `out[k][l]` the `k`-th normal of
    /// lane `l` (module docs).
    pub fn fill_normals(&mut self, out: &mut [V]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the processor supports AVX-512F (checked just above).
            unsafe { self.fill_normals_avx512(out) };
            return;
        }
        self.fill_normals_by_lane(out);
    }

    /// [`LaneRng::fill_normals`] lane after lane (the reference).
    #[doc(hidden)] // pub for tests/building_blocks.rs
    pub fn fill_normals_by_lane(&mut self, out: &mut [V]) {
        let z = &*ZIGGURAT;
        for l in 0..LANES {
            for o in out.iter_mut() {
                let b = self.lane_u64(l);
                let i = (b & LAYER_MASK) as usize;
                let u = f64::from_bits(TWO | (b >> 12)) - 3.0;
                let x = u * z.x[i];
                o[l] = if x.abs() < z.x[i + 1] {
                    x
                } else {
                    self.lane_normal_slow(l, i, u, x)
                };
            }
        }
    }

    /// The rest of one lane's draw after the fast test failed for layer
    /// `i`, `u` and `x = u·X[i]` (module docs).
    #[cold]
    #[inline(never)]
    fn lane_normal_slow(&mut self, l: usize, mut i: usize, mut u: f64, mut x: f64) -> f64 {
        let z = &*ZIGGURAT;
        loop {
            if i == 0 {
                let tail = loop {
                    let a = -ln(self.lane_open01(l)) / ZIG_R;
                    let c = -ln(self.lane_open01(l));
                    if 2.0 * c > a * a {
                        break ZIG_R + a;
                    }
                };
                return if u < 0.0 { -tail } else { tail };
            }
            let w = f64::from_bits(ONE | (self.lane_u64(l) >> 12)) - 1.0;
            if z.f[i] + (z.f[i + 1] - z.f[i]) * w < exp(-0.5 * x * x) {
                return x;
            }
            let b = self.lane_u64(l);
            i = (b & LAYER_MASK) as usize;
            u = f64::from_bits(TWO | (b >> 12)) - 3.0;
            x = u * z.x[i];
            if x.abs() < z.x[i + 1] {
                return x;
            }
        }
    }

    /// [`LaneRng::fill_normals`] with the eight lanes in one AVX-512
    /// register; the rare rejected lanes go through
    /// [`LaneRng::lane_normal_slow`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[doc(hidden)] // pub for tests/building_blocks.rs
    pub fn fill_normals_avx512(&mut self, out: &mut [V]) {
        use std::arch::x86_64::*;
        const _: () = assert!(LANES == 8);
        let z = &*ZIGGURAT;
        let load = |w: &[u64; LANES]| {
            // SAFETY: 8 u64 are 64 bytes; unaligned load.
            unsafe { _mm512_loadu_si512(w.as_ptr().cast()) }
        };
        let mut s = self.s.each_ref().map(load);
        let byte = _mm512_set1_epi64(LAYER_MASK as i64);
        let two = _mm512_set1_epi64(TWO as i64);
        let three = _mm512_set1_pd(3.0);
        let abs = _mm512_set1_epi64(0x7fff_ffff_ffff_ffff);
        for o in out.iter_mut() {
            // SAFETY: this function is compiled for AVX-512F.
            let b = unsafe { xoshiro_avx512(&mut s) };
            let i = _mm512_and_si512(b, byte);
            // SAFETY: the indices are below LAYERS and the tables have LAYERS + 1 entries.
            let (xi, xi1) = unsafe {
                (
                    _mm512_i64gather_pd::<8>(i, z.x.as_ptr().cast()),
                    _mm512_i64gather_pd::<8>(i, z.x.as_ptr().add(1).cast()),
                )
            };
            let u = _mm512_sub_pd(
                _mm512_castsi512_pd(_mm512_or_si512(_mm512_srli_epi64::<12>(b), two)),
                three,
            );
            let x = _mm512_mul_pd(u, xi);
            let ax = _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(x), abs));
            let ok = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(ax, xi1);
            // SAFETY: `o` is 8 f64; unaligned store.
            unsafe { _mm512_storeu_pd(o.as_mut_ptr(), x) };
            if ok != 0xff {
                let store = |w: &mut [u64; LANES], v: __m512i| {
                    // SAFETY: as for the load.
                    unsafe { _mm512_storeu_si512(w.as_mut_ptr().cast(), v) }
                };
                for (w, v) in self.s.iter_mut().zip(s) {
                    store(w, v);
                }
                let mut bits = [0u64; LANES];
                let mut us = [0.0; LANES];
                store(&mut bits, b);
                // SAFETY: as for `o`.
                unsafe { _mm512_storeu_pd(us.as_mut_ptr(), u) };
                for l in 0..LANES {
                    if ok & (1 << l) == 0 {
                        o[l] = self.lane_normal_slow(l, (bits[l] & LAYER_MASK) as usize, us[l], o[l]);
                    }
                }
                s = self.s.each_ref().map(load);
            }
        }
        for (w, v) in self.s.iter_mut().zip(s) {
            // SAFETY: as for the load.
            unsafe { _mm512_storeu_si512(w.as_mut_ptr().cast(), v) };
        }
    }
}

/// The link variances `σⱼ²` of one receiver's incoming links: one value
/// for all of them (the usual case, one channel model), or one per link.
#[derive(Debug, Clone, Copy)]
pub enum Var<'a> {
    /// The same `σ²` on every link.
    Uniform(f64),
    /// `σⱼ²` link by link.
    PerLink(&'a [f64]),
}

/// The input of agent `i` under aggregated Gaussian links (the simulation
/// module's docs): `u = Σⱼ cⱼ + √(Σⱼ σⱼ² cⱼ²)·z` with `cⱼ = yᵢ − yⱼ` over the
/// incoming links `from`. The exact operations, which every build repeats
/// (fused multiply-adds are single roundings, so they give the same bits
/// everywhere): `s₁ ← s₁ + cⱼ` and `s₂ ← fma(cⱼ, cⱼ, s₂)` (uniform, then
/// `s₂ ← σ²·s₂`) or `s₂ ← fma(σⱼ²·cⱼ, cⱼ, s₂)` (per link), in link order;
/// then `u = fma(√s₂, z, s₁)`.
#[inline(always)]
pub fn aggregated(y: &[V], from: &[u32], var: Var<'_>, z: &V, i: usize) -> V {
    let yi = y[i];
    let mut s1 = [0.0; LANES];
    let mut s2 = [0.0; LANES];
    for (t, &j) in from.iter().enumerate() {
        let yj = &y[j as usize];
        for l in 0..LANES {
            let c = yi[l] - yj[l];
            s1[l] += c;
            s2[l] = match var {
                Var::Uniform(_) => c.mul_add(c, s2[l]),
                Var::PerLink(v) => (v[t] * c).mul_add(c, s2[l]),
            };
        }
    }
    if let Var::Uniform(v) = var {
        s2 = s2.map(|s| v * s);
    }
    std::array::from_fn(|l| s2[l].sqrt().mul_add(z[l], s1[l]))
}

/// The most inputs `m` of an agent that the lane kernels take.
pub const MAX_INPUTS: usize = 8;

/// Entries `(p, q)`, `p ≤ q`, of a symmetric `m × m` matrix
/// ([`MAX_INPUTS`] at most), packed row by row.
pub const MAX_PAIRS: usize = MAX_INPUTS * (MAX_INPUTS + 1) / 2;

/// The packed index of entry `(p, q)`, `p ≤ q < m`, of a symmetric
/// `m × m` matrix stored row by row from the diagonal on.
#[inline(always)]
pub const fn pair(m: usize, p: usize, q: usize) -> usize {
    p * m + q - p * (p + 1) / 2
}

/// A pivot of the factorisation of [`aggregated_multi`] at or below this
/// fraction of its diagonal entry is taken as zero (module docs of
/// [`super`]: the rank-deficient case).
pub const PIVOT_TOLERANCE: f64 = 1e-12;

/// The input `u ∈ ℝᵐ` (`m ≥ 2`, at most [`MAX_INPUTS`]) of agent `i` under
/// aggregated Gaussian links: given the states, `Σⱼ σⱼ zⱼ cⱼ` with
/// `cⱼ = yᵢ − yⱼ ∈ ℝᵐ` (`y = αKx`, agent `j`'s inputs at
/// `y[j·m..(j + 1)·m]`) is a Gaussian vector of covariance
/// `C = Σⱼ σⱼ² cⱼcⱼᵀ`, drawn as `L z` with `L Lᵀ = C` and `m` standard
/// normals `z` ([`factor_times`]); so `u = Σⱼ cⱼ + L z`. The exact
/// operations, which every build repeats: per link in link order, for
/// `p < m` `cₚ = yᵢₚ − yⱼₚ` and `s₁ₚ ← s₁ₚ + cₚ`, then for `p ≤ q` in packed
/// order `Cₚq ← fma(cₚ, c_q, Cₚq)` (uniform variance, then `C ← σ²·C`
/// entry by entry) or `Cₚq ← fma(σⱼ²·cₚ, c_q, Cₚq)` (per link). The result
/// is written into `u[..m]`.
#[inline(always)]
pub fn aggregated_multi(y: &[V], m: usize, from: &[u32], var: Var<'_>, z: &[V], i: usize, u: &mut [V]) {
    match m {
        2 => aggregated_multi_in::<2, 3>(y, m, from, var, z, i, u),
        3 => aggregated_multi_in::<3, 6>(y, m, from, var, z, i, u),
        _ => aggregated_multi_in::<MAX_INPUTS, MAX_PAIRS>(y, m, from, var, z, i, u),
    }
}

/// [`aggregated_multi`] with room for `M ≥ m` inputs and `P ≥ m(m + 1)/2`
/// pairs on the stack: the same operations whatever the room (2 and 3
/// inputs get their own sizes, so that a step does not clear the
/// 2 304 bytes of the largest covariance for every agent: 12 % of the
/// drones' run under AVX2 went to that `memset`).
#[inline(always)]
fn aggregated_multi_in<const M: usize, const P: usize>(
    y: &[V],
    m: usize,
    from: &[u32],
    var: Var<'_>,
    z: &[V],
    i: usize,
    u: &mut [V],
) {
    let yi = &y[i * m..(i + 1) * m];
    let mut c = [[0.0; LANES]; P];
    let mut s1 = [[0.0; LANES]; M];
    for (t, &j) in from.iter().enumerate() {
        let yj = &y[j as usize * m..(j as usize + 1) * m];
        let mut d = [[0.0; LANES]; M];
        for p in 0..m {
            for l in 0..LANES {
                d[p][l] = yi[p][l] - yj[p][l];
                s1[p][l] += d[p][l];
            }
        }
        let mut k = 0;
        for p in 0..m {
            for q in p..m {
                for l in 0..LANES {
                    let w = match var {
                        Var::Uniform(_) => d[p][l],
                        Var::PerLink(v) => v[t] * d[p][l],
                    };
                    c[k][l] = w.mul_add(d[q][l], c[k][l]);
                }
                k += 1;
            }
        }
    }
    draw_from_sums::<M>(m, var, &mut c, &s1, z, u);
}

/// The end of [`aggregated_multi`] from the link sums `s₁` and `C` (before
/// the one variance): `C ← σ²·C` under one variance, then `u = s₁ + L z`.
#[inline(always)]
pub(super) fn draw_from_sums<const M: usize>(
    m: usize,
    var: Var<'_>,
    c: &mut [V],
    s1: &[V],
    z: &[V],
    u: &mut [V],
) {
    if let Var::Uniform(v) = var {
        for ck in c[..m * (m + 1) / 2].iter_mut() {
            *ck = ck.map(|x| v * x);
        }
    }
    u[..m].copy_from_slice(&s1[..m]);
    factor_times::<M>(m, c, z, u);
}

/// `u ← u + L z` for the Cholesky factor `L` of the packed symmetric
/// positive semidefinite `C` (overwritten), column by column: at column
/// `k` the pivot `d = C_kk` of the Schur complement is kept when
/// `d > PIVOT_TOLERANCE·C⁰_kk` (the diagonal before the factorisation),
/// and taken as zero otherwise (with its column: the rank-deficient case,
/// where `d` is zero up to rounding). The exact operations, which every
/// build repeats: for `k < m − 1`, `r = 1/d` (0 for a zero pivot),
/// `s = √r`, `w = s·zₖ`, `uᵢ ← fma(C_ki, w, uᵢ)` for `i ≥ k`, and for
/// `k < i ≤ j` `C_ij ← fma(−(C_ki·r), C_kj, C_ij)`; for the last column
/// `uₖ ← fma(√d, zₖ, uₖ)` (0 for a zero pivot). So `Lᵢₖ = C_ki/√d`, and
/// `L Lᵀ = C` up to the pivots taken as zero.
#[inline(always)]
pub fn factor_times<const M: usize>(m: usize, c: &mut [V], z: &[V], u: &mut [V]) {
    let mut tol = [[0.0; LANES]; M];
    for k in 0..m {
        tol[k] = c[pair(m, k, k)].map(|x| PIVOT_TOLERANCE * x);
    }
    for k in 0..m {
        let dk = c[pair(m, k, k)];
        if k + 1 < m {
            let r: V = std::array::from_fn(|l| if dk[l] > tol[k][l] { 1.0 / dk[l] } else { 0.0 });
            let w: V = std::array::from_fn(|l| r[l].sqrt() * z[k][l]);
            for i in k..m {
                let cki = c[pair(m, k, i)];
                for l in 0..LANES {
                    u[i][l] = cki[l].mul_add(w[l], u[i][l]);
                }
            }
            for i in k + 1..m {
                let cki = c[pair(m, k, i)];
                let f: V = std::array::from_fn(|l| -(cki[l] * r[l]));
                for j in i..m {
                    let ckj = c[pair(m, k, j)];
                    let cij = &mut c[pair(m, i, j)];
                    for l in 0..LANES {
                        cij[l] = f[l].mul_add(ckj[l], cij[l]);
                    }
                }
            }
        } else {
            for l in 0..LANES {
                let s = if dk[l] > tol[k][l] { dk[l].sqrt() } else { 0.0 };
                u[k][l] = s.mul_add(z[k][l], u[k][l]);
            }
        }
    }
}

/// `ln 2` split as in fdlibm: a high part with trailing zero bits and the rest.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `2⁵²` as bits: `from_bits(MAGIC | k) − 2⁵²` is `k` for `k < 2⁵²`.
const MAGIC: u64 = 0x4330_0000_0000_0000;
const TWO52: f64 = 4_503_599_627_370_496.0;
const ONE: u64 = 0x3ff0_0000_0000_0000;
const TWO: u64 = 0x4000_0000_0000_0000;

/// `ln u` for `u > 0` finite and normal (module docs); branch-free.
#[inline(always)]
pub fn ln(u: f64) -> f64 {
    let bits = u.to_bits();
    let m0 = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | ONE);
    let e0 = f64::from_bits(MAGIC | ((bits >> 52) & 0x7ff)) - (TWO52 + 1023.0);
    let big = m0 > std::f64::consts::SQRT_2;
    let m = if big { 0.5 * m0 } else { m0 };
    let ef = e0 + if big { 1.0 } else { 0.0 };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    // 1 + s²/3 + s⁴/5 + … + s²²/23, Horner.
    let mut p = 1.0 / 23.0;
    for k in (0..11).rev() {
        p = p * s2 + 1.0 / (2 * k + 1) as f64;
    }
    ef * LN2_HI + (ef * LN2_LO + 2.0 * s * p)
}

/// `eᵗ` for `−700 ≤ t ≤ 700` (module docs).
pub fn exp(t: f64) -> f64 {
    // 1.5·2⁵²: adding it rounds to an integer held in the low bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let kb = (t * std::f64::consts::LOG2_E + ROUND).to_bits();
    let k = f64::from_bits(kb) - ROUND;
    let r = (t - k * LN2_HI) - k * LN2_LO;
    const INV: [f64; 14] = {
        let mut a = [0.0; 14];
        let mut j = 1;
        while j < 14 {
            a[j] = 1.0 / j as f64;
            j += 1;
        }
        a
    };
    let mut p = 1.0;
    for j in (1..=13).rev() {
        p = 1.0 + p * (r * INV[j]);
    }
    // 2ᵏ from the integer k in the low bits of kb (two's complement).
    p * f64::from_bits((kb.wrapping_add(1023) << 52) & 0x7ff0_0000_0000_0000)
}

/// Where agent `j`'s value starts in a slice of [`V`], counted in `f64`
/// (`j·LANES`), for each `j` of `from`.
pub(crate) fn lines_of(from: &[u32]) -> Vec<u32> {
    // Every agent's offset fits a `u32`.
    const _: () = assert!(crate::limits::MAX_AGENTS * LANES <= u32::MAX as usize);
    from.iter().map(|&j| j * LANES as u32).collect()
}

/// A [`V`] on a cache line of its own (64 bytes, 64-byte aligned).
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Line(V);

/// Lane values from a cache-line boundary on, so that each [`V`] (8 × 8
/// bytes) fills one line; read and written as a slice of `V`. In a
/// `Vec<V>` (8-byte alignment) a value can straddle two lines, and a
/// neighbour's `y` gathered from a block's state then brings in two:
/// aligning the states, the inputs and the draws took 8 to 10 % off
/// bench-regular's run (a Zen 5 processor, medians of 5, alternated),
/// where the allocator had left them 16, 32 or 48 bytes off a line.
#[derive(Debug, Clone)]
pub(crate) struct Lines(Vec<Line>);

impl Lines {
    /// `len` zeros, the memory reserved fallibly (the block-sized buffers).
    ///
    /// # Errors
    ///
    /// Where the memory is not there (`what` names the buffer).
    pub(crate) fn zeros(len: usize, what: &'static str) -> Result<Self, crate::limits::OutOfMemory> {
        crate::limits::filled(len, Line([0.0; LANES]), what).map(Lines)
    }

    /// `len` zeros (the small per-thread buffers).
    pub(crate) fn small(len: usize) -> Self {
        Lines(vec![Line([0.0; LANES]); len])
    }
}

impl std::ops::Deref for Lines {
    type Target = [V];
    fn deref(&self) -> &[V] {
        // SAFETY: a `Line` is a `V` (`repr(C)`, 64 bytes, no padding) with
        // a stricter alignment, so `len` lines are `len` values.
        unsafe { std::slice::from_raw_parts(self.0.as_ptr().cast(), self.0.len()) }
    }
}

impl std::ops::DerefMut for Lines {
    fn deref_mut(&mut self) -> &mut [V] {
        // SAFETY: as for `deref`, borrowed mutably.
        unsafe { std::slice::from_raw_parts_mut(self.0.as_mut_ptr().cast(), self.0.len()) }
    }
}
