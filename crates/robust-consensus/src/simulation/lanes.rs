//! Structure-of-arrays arithmetic over [`LANES`] independent runs, for the
//! vectorised kernels.
//!
//! Each lane is one run with its own xoshiro256++ generator (the state
//! words of all lanes side by side, so one update advances every lane), and
//! its own stream of standard normals by the Box–Muller transform. No crate
//! offers a lane-parallel, bit-deterministic normal sampler, so the
//! transform is written here with its own `ln` and `sin`/`cos`:
//!
//! * `u₁ = (⌊a/2¹¹⌋ + ½)·2⁻⁵³ ∈ (0, 1)`, `u₂` from the top 53 bits of `b`;
//!   `z₁ = √(−2 ln u₁) cos 2πu₂`, `z₂ = √(−2 ln u₁) sin 2πu₂`.
//! * `ln u = e·ln 2 + ln m` with `u = 2ᵉm`, `m ∈ [√½, √2)`, and
//!   `ln m = 2 atanh s = 2(s + s³/3 + … + s²³/23)`, `s = (m − 1)/(m + 1)`,
//!   `|s| ≤ 0.172` (error below 1e-17 relative).
//! * `2πu₂`: the top two bits of `u₂` give the quadrant, the rest an angle
//!   `θ ∈ [0, π/2)`; `sin` and `cos` of `t = θ − π/4 ∈ [−π/4, π/4)` by their
//!   Taylor series to `t¹⁹` and `t¹⁸` (error below 1e-17), rotated back.
//!
//! The tests compare `ln`, `sin`, `cos` with the standard library and the
//! samples' moments and distribution function with the normal law. The
//! output is a pure function of the lane's seed: bit-identical on every
//! machine and thread count (no fused multiply-add is used).

/// Runs per lane group.
pub const LANES: usize = 8;

/// A value per lane.
pub type V = [f64; LANES];

/// xoshiro256++ per lane.
#[derive(Debug, Clone)]
pub struct LaneRng {
    s: [[u64; LANES]; 4],
    /// A cached second Box–Muller normal per lane.
    spare: V,
    have_spare: bool,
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

impl LaneRng {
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
            spare: [0.0; LANES],
            have_spare: false,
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
            out[l] = s0[l].wrapping_add(s3[l]).rotate_left(23).wrapping_add(s0[l]);
            let t = s1[l] << 17;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(45);
        }
        out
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

    /// Fills `out` with standard normals per lane (pairs in order; a
    /// pending spare from [`LaneRng::normal`] is used first).
    #[inline(always)]
    pub fn fill_normals(&mut self, out: &mut [V]) {
        let mut rest = out;
        if self.have_spare && !rest.is_empty() {
            rest[0] = self.spare;
            self.have_spare = false;
            rest = &mut rest[1..];
        }
        let mut pairs = rest.chunks_exact_mut(2);
        for p in &mut pairs {
            let a = self.next_u64();
            let b = self.next_u64();
            let (z1, z2) = box_muller(a, b);
            p[0] = z1;
            p[1] = z2;
        }
        if let [last] = pairs.into_remainder() {
            *last = self.normal();
        }
    }

    /// A standard normal per lane.
    #[inline(always)]
    pub fn normal(&mut self) -> V {
        if self.have_spare {
            self.have_spare = false;
            return self.spare;
        }
        let a = self.next_u64();
        let b = self.next_u64();
        let (z1, z2) = box_muller(a, b);
        self.spare = z2;
        self.have_spare = true;
        z1
    }
}

/// `ln 2` split as in fdlibm: a high part with trailing zero bits and the rest.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `2⁵²` as bits: `from_bits(MAGIC | k) − 2⁵²` is `k` for `k < 2⁵²`.
const MAGIC: u64 = 0x4330_0000_0000_0000;
const TWO52: f64 = 4_503_599_627_370_496.0;
const ONE: u64 = 0x3ff0_0000_0000_0000;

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

/// `(sin t, cos t)` for `|t| ≤ π/4`.
#[inline(always)]
fn sincos_small(t: f64) -> (f64, f64) {
    let t2 = t * t;
    // sin t = t(1 − t²/3! + … − t¹⁸/19!), cos t = 1 − t²/2! + … + t¹⁸/18!.
    let mut s = 0.0;
    let mut c = 0.0;
    for k in (1..10).rev() {
        let sk = 1.0 / ((2 * k) as f64 * (2 * k + 1) as f64);
        let ck = 1.0 / ((2 * k - 1) as f64 * (2 * k) as f64);
        s = sk * (1.0 - t2 * s);
        c = ck * (1.0 - t2 * c);
    }
    (t * (1.0 - t2 * s), 1.0 - t2 * c)
}

/// `(cos 2πv, sin 2πv)` with the quadrant in the top two bits of `b` and
/// the angle within it in the next 52 bits; branch-free.
#[inline(always)]
fn cis(b: u64) -> (f64, f64) {
    let frac = f64::from_bits(ONE | ((b << 2) >> 12)) - 1.0;
    let t = (frac - 0.5) * std::f64::consts::FRAC_PI_2;
    let (st, ct) = sincos_small(t);
    // θ = t + π/4.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let (s, c) = (h * (st + ct), h * (ct - st));
    // Quadrant q: (cos, sin) of θ + qπ/2 = rotate by q quarter turns.
    let odd = (b >> 62) & 1 == 1;
    let neg = (b >> 63) << 63;
    let (c1, s1) = if odd { (-s, c) } else { (c, s) };
    (
        f64::from_bits(c1.to_bits() ^ neg),
        f64::from_bits(s1.to_bits() ^ neg),
    )
}

/// Box–Muller on one pair of 64-bit draws per lane.
#[inline(always)]
fn box_muller(a: [u64; LANES], b: [u64; LANES]) -> (V, V) {
    let mut z1 = [0.0; LANES];
    let mut z2 = [0.0; LANES];
    for l in 0..LANES {
        // (2k + 1)·2⁻⁵³ ∈ (0, 1), k the top 52 bits (an exact subtraction).
        let u1 = f64::from_bits(ONE | (a[l] >> 12)) - (1.0 - 1.0 / (1u64 << 53) as f64);
        let r = (-2.0 * ln(u1)).sqrt();
        let (c, s) = cis(b[l]);
        z1[l] = r * c;
        z2[l] = r * s;
    }
    (z1, z2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_and_trigonometry_match_std() {
        let mut worst: f64 = 0.0;
        for i in 1..20000 {
            let u = i as f64 / 20000.0;
            let want = u.ln();
            worst = worst.max((ln(u) - want).abs() / want.abs().max(1e-300));
        }
        assert!(worst < 4e-16, "ln: {worst}");
        for u in [1e-300, 2.0f64.powi(-53), 0.5, 0.9999999] {
            assert!((ln(u) - u.ln()).abs() <= 4e-16 * u.ln().abs().max(1.0), "{u}");
        }
        let mut worst: f64 = 0.0;
        for i in 0..4096u64 {
            let bits = i << 52;
            let v = i as f64 / 4096.0;
            let (c, s) = cis(bits);
            let a = 2.0 * std::f64::consts::PI * v;
            worst = worst.max((c - a.cos()).abs()).max((s - a.sin()).abs());
        }
        assert!(worst < 1e-15, "cis: {worst}");
    }

    #[test]
    fn lane_generator_matches_the_reference_xoshiro() {
        use rand::{RngCore, SeedableRng};
        let seeds: [u64; LANES] = std::array::from_fn(|l| [1u64, 2, 3, 99][l % 4] + 1000 * (l as u64 / 4));
        let mut lanes = LaneRng::new(seeds);
        for (l, &seed) in seeds.iter().enumerate() {
            let st = xoshiro_state(seed);
            let mut bytes = [0u8; 32];
            for w in 0..4 {
                bytes[8 * w..8 * w + 8].copy_from_slice(&st[w].to_le_bytes());
            }
            let mut reference = rand_xoshiro::Xoshiro256PlusPlus::from_seed(bytes);
            let mut copy = lanes.clone();
            for _ in 0..100 {
                assert_eq!(copy.next_u64()[l], reference.next_u64());
            }
        }
        let _ = lanes.next_u64();
    }

    #[test]
    fn normals_have_the_normal_law() {
        let mut g = LaneRng::new(std::array::from_fn(|l| 7 + l as u64));
        let n = 400_000;
        let mut xs = Vec::with_capacity(n);
        while xs.len() < n {
            xs.extend_from_slice(&g.normal());
        }
        let m = xs.iter().sum::<f64>() / n as f64;
        let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64;
        let k4 = xs.iter().map(|x| (x - m).powi(4)).sum::<f64>() / n as f64;
        // Standard errors: 1/√n, √2/√n, √96/√n.
        let se = 1.0 / (n as f64).sqrt();
        assert!(m.abs() < 5.0 * se, "mean {m}");
        assert!((v - 1.0).abs() < 5.0 * 2f64.sqrt() * se, "variance {v}");
        assert!((k4 - 3.0).abs() < 5.0 * 96f64.sqrt() * se, "fourth moment {k4}");
        // Kolmogorov–Smirnov against Φ (erf from the series; 1.63/√n is the 1 % level).
        xs.sort_by(f64::total_cmp);
        let phi = |x: f64| 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
        let d = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let f = phi(x);
                (f - i as f64 / n as f64)
                    .abs()
                    .max(((i + 1) as f64 / n as f64 - f).abs())
            })
            .fold(0.0, f64::max);
        assert!(d < 1.63 / (n as f64).sqrt(), "KS distance {d}");
    }

    /// erf by its Taylor series (|x| ≤ 3) or the continued fraction of erfc.
    fn erf(x: f64) -> f64 {
        let a = x.abs();
        let r = if a < 3.0 {
            let mut term = a;
            let mut sum = a;
            let mut k = 0.0;
            while term.abs() > 1e-17 * sum.abs() {
                k += 1.0;
                term *= -a * a / k;
                sum += term / (2.0 * k + 1.0);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            let mut f = 0.0;
            for k in (1..60).rev() {
                f = k as f64 / 2.0 / (a + f);
            }
            1.0 - (-a * a).exp() / std::f64::consts::PI.sqrt() / (a + f)
        };
        r.copysign(x)
    }
}
