//! `exp` and `ln` from IEEE operations alone, without a branch: the same bits on every
//! machine, and vector code wherever they sit in a loop.
//!
//! The internal energy of a weakly-compressible liquid,
//! `e = c0^2 (ln(rho/rho0) + rho0/rho - 1) + c_v T0 exp((s - s0)/c_v)` (Colagrossi et al.
//! 2017, II.7 with the liquid's equation of state), is summed over every particle every step
//! by the diagnostics, and `T = T0 exp((s - s0)/c_v)` is the EOS system's temperature. The
//! system libm's `log` and `exp` are calls the compiler cannot vectorise, and which value they
//! return to the last bit depends on the libm (and, in glibc, on whether the CPU has
//! fused multiply-add). The functions here follow the algorithms of fdlibm's `e_exp.c` and
//! `e_log.c` (Sun Microsystems, 1993): reduction of the argument by multiples of `ln 2`
//! split into a 32-bit head and a tail, a minimax polynomial in the reduced argument, error
//! below one ulp. They are written from correctly rounded add, sub, mul, div and integer bit
//! operations only, never a fused multiply-add, and without a branch (the special cases are
//! selected, not jumped to): both paths of [`exp_in_place`] / [`ln_in_place`] (4-lane AVX2,
//! detected at run time as for the pair loops, see [`crate::simd`], and the portable one) and
//! every machine give the same result, and a loop that calls [`exp`] or [`ln`] can still be
//! vectorised by the compiler.
//!
//! Special values are IEEE's: `exp` overflows to `+inf` beyond 709.78, rounds into the
//! subnormals and to zero below -708.4, `exp(-inf) = 0`; `ln(0) = -inf`, `ln(+inf) = +inf`,
//! `ln` of a negative number is NaN, a subnormal argument is scaled exactly into the normal
//! range first; NaN gives NaN.

// fdlibm's split of ln 2: the head has 32 significant bits, so `k * LN2_HI` is exact for
// |k| < 2^21 and `x - k * LN2_HI` is exact (Sterbenz) in exp's reduction.
use crate::dim::Vector;

const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // 6.93147180369123816490e-01
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // 1.90821492927058770002e-10
const INV_LN2: f64 = std::f64::consts::LOG2_E; // 1 / ln 2
/// `1.5 * 2^52`: adding it rounds a value of magnitude below 2^51 to an integer (to nearest,
/// ties to even), which then sits in the low bits of the sum's bit pattern.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// The reduced exp's minimax coefficients (fdlibm `e_exp.c`, `P1..P5`): on
/// `|r| <= ln2 / 2`, `r (e^r + 1) / (e^r - 1) = 2 + P1 r^2 + ... + P5 r^10` to 2^-59.
#[allow(clippy::excessive_precision)] // fdlibm's published digits
const EXP_P: [f64; 5] = [
    1.666_666_666_666_660_190_37e-01,
    -2.777_777_777_701_559_338_42e-03,
    6.613_756_321_437_934_361_17e-05,
    -1.653_390_220_546_525_153_90e-06,
    4.138_136_797_057_238_460_39e-08,
];

/// exp's argument is clamped to `[-746, 710]`: beyond, the result is 0 or `+inf` already,
/// and `|round(x / ln 2)| <= 1077` keeps both halves of the scale factor normal.
const EXP_CLAMP: (f64, f64) = (-746.0, 710.0);

/// ln's minimax coefficients (fdlibm `e_log.c`, `Lg1..Lg7`): with `s = f / (2 + f)`,
/// `ln(1 + f) = 2 s + s R(s^2)`, `R(z) = Lg1 z + ... + Lg7 z^7` to 2^-58.45 on
/// `sqrt(2)/2 <= 1 + f < sqrt(2)`.
#[allow(clippy::excessive_precision)] // fdlibm's published digits
const LG: [f64; 7] = [
    6.666_666_666_666_735_130e-01,
    3.999_999_999_940_941_908e-01,
    2.857_142_874_366_239_149e-01,
    2.222_219_843_214_978_396e-01,
    1.818_357_216_161_805_012e-01,
    1.531_383_769_920_937_332e-01,
    1.479_819_860_511_658_591e-01,
];

/// `2^k` for `-1022 <= k <= 1023`.
#[inline(always)]
fn pow2(k: i64) -> f64 {
    f64::from_bits((k.wrapping_add(1023) as u64) << 52)
}

/// `e^x`, within one ulp of the exact value (fdlibm's bound) where the result is normal;
/// the same bits on every machine. No branch: a loop calling it vectorises.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    // NaN passes through the clamp and every operation below.
    let x = x.clamp(EXP_CLAMP.0, EXP_CLAMP.1);
    // x = k ln2 + r, |r| <= ln2/2 (to rounding of x / ln2).
    let t = x * INV_LN2 + ROUND;
    let kf = t - ROUND;
    let k = t.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
    let hi = x - kf * LN2_HI;
    let lo = kf * LN2_LO;
    let r = hi - lo;
    // e^r = 1 + r + r c / (2 - c), c = r - r^2 P(r^2): fdlibm's form, which keeps the
    // leading terms exact.
    let z = r * r;
    let c = r - z * (EXP_P[0] + z * (EXP_P[1] + z * (EXP_P[2] + z * (EXP_P[3] + z * EXP_P[4]))));
    let y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi);
    // 2^k in two normal halves: each product is exact while the result is normal, and
    // the second rounds once into the subnormals or overflows to infinity.
    let k1 = k >> 1;
    y * pow2(k1) * pow2(k.wrapping_sub(k1))
}

/// `ln x`, within one ulp of the exact value (fdlibm's bound); the same bits on every
/// machine. No branch: a loop calling it vectorises.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    // A subnormal is scaled into the normal range by 2^54 (exactly).
    let subnormal = x < f64::MIN_POSITIVE;
    let xs = if subnormal {
        x * 18_014_398_509_481_984.0
    } else {
        x
    };
    // xs = 2^k (1 + f), sqrt(2)/2 <= 1 + f < sqrt(2).
    let bits = xs.to_bits();
    let high = bits >> 32; // sign, exponent and the top 20 bits of the mantissa
    let m = high & 0x000f_ffff;
    // 1 << 20 where the mantissa is >= sqrt(2): then 1 + f = mantissa / 2 and k is one more.
    let i = (m + 0x95f64) & 0x0010_0000;
    let k =
        ((high >> 20) & 0x7ff) as i64 - 1023 + (i >> 20) as i64 - if subnormal { 54 } else { 0 };
    let f = f64::from_bits(((m | (i ^ 0x3ff0_0000)) << 32) | (bits & 0xffff_ffff)) - 1.0;
    // k as f64 exactly, without a 64-bit integer conversion (AVX2 has none): 2^52 + k + 1100
    // is exactly a double whose low bits are k + 1100 (-1077 <= k <= 1024).
    let dk = f64::from_bits(0x4330_0000_0000_0000 | (k + 1100) as u64)
        - (4_503_599_627_370_496.0 + 1100.0);
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG[1] + w * (LG[3] + w * LG[5]));
    let t2 = z * (LG[0] + w * (LG[2] + w * (LG[4] + w * LG[6])));
    let r = t2 + t1;
    // Near |f| = sqrt(2) - 1 fdlibm subtracts f^2 / 2 first, for accuracy; elsewhere the
    // shorter form. Both are evaluated and one selected.
    let hfsq = 0.5 * f * f;
    let near = (0x6147a..=0x6b851).contains(&m);
    let a = dk * LN2_HI - ((hfsq - (s * (hfsq + r) + dk * LN2_LO)) - f);
    let b = dk * LN2_HI - ((s * (f - r) - dk * LN2_LO) - f);
    let y = if near { a } else { b };
    // The special values, selected: +inf, zero, negative (NaN), NaN (itself).
    let y = if x == f64::INFINITY { x } else { y };
    let y = if x == 0.0 { f64::NEG_INFINITY } else { y };
    let y = if x < 0.0 { f64::NAN } else { y };
    if x.is_nan() { x } else { y }
}

#[inline(never)]
fn exp_portable(x: &mut [f64]) {
    x.iter_mut().for_each(|v| *v = exp(*v));
}

#[inline(never)]
fn ln_portable(x: &mut [f64]) {
    x.iter_mut().for_each(|v| *v = ln(*v));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn exp_avx2(x: &mut [f64]) {
    x.iter_mut().for_each(|v| *v = exp(*v));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn ln_avx2(x: &mut [f64]) {
    x.iter_mut().for_each(|v| *v = ln(*v));
}

/// `x[k] = exp(x[k])` for every `k`: [`exp`] over a slice, the same values bit for bit,
/// four lanes at a time where the CPU has AVX2.
pub fn exp_in_place(x: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU supports AVX2 (`avx2()` detected it).
        return unsafe { exp_avx2(x) };
    }
    exp_portable(x)
}

/// `x[k] = ln(x[k])` for every `k`: [`ln`] over a slice, the same values bit for bit, four
/// lanes at a time where the CPU has AVX2.
pub fn ln_in_place(x: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU supports AVX2 (`avx2()` detected it).
        return unsafe { ln_avx2(x) };
    }
    ln_portable(x)
}

/// SplitMix64 (Steele, Lea & Flood 2014): a tiny, fast, seedable generator for test data
/// and initial perturbations; not for statistics that need a long period.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// The SplitMix64 finaliser (Stafford's mix 13): a bijection of `u64` whose output bits each
/// depend on every input bit; a hash of an id.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitMix64 {
    /// A generator with seed `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        mix64(self.0)
    }
    /// Skips `n` draws of [`next_u64`](Self::next_u64) at once (the generator is a counter):
    /// what a rank that builds only its share of a seeded scene does to draw the same values
    /// for its points as one rank drawing them all.
    pub fn skip(&mut self, n: u64) {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA.wrapping_mul(n));
    }
    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform in `[-1, 1)` per component.
    pub fn vector<V: Vector>(&mut self) -> V {
        let mut v = V::ZERO;
        for k in 0..V::DIM {
            v.set(k, 2.0 * self.uniform() - 1.0);
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::SplitMix64;
    use super::*;

    /// Distance in ulps between two finite doubles of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{a} {b}");
        a.to_bits().abs_diff(b.to_bits())
    }

    /// Arguments over the fast paths' whole ranges, dense near the values the EOS sees.
    fn samples(rng: &mut SplitMix64, lo: f64, hi: f64, n: usize) -> Vec<f64> {
        (0..n).map(|_| lo + (hi - lo) * rng.uniform()).collect()
    }

    /// Both this exp and libm's are within one ulp of e^x (fdlibm's and glibc's documented
    /// bounds), so each is one of the two doubles that bracket it: they differ by at most
    /// one ulp. The same for ln. In exp's subnormal range both round a result that is
    /// accurate to far below the subnormals' spacing, so the same bound holds there.
    #[test]
    fn within_one_ulp_of_libm() {
        let mut rng = SplitMix64::new(11);
        let mut worst = [0u64; 2];
        let mut exps = samples(&mut rng, -745.0, 709.78, 200_000);
        exps.extend(samples(&mut rng, -1e-3, 1e-3, 100_000));
        exps.extend(samples(&mut rng, -745.1, -708.0, 20_000)); // subnormal results
        exps.extend([
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5 * std::f64::consts::LN_2,
            709.78,
            -708.4,
        ]);
        for &x in &exps {
            worst[0] = worst[0].max(ulps(exp(x), x.exp()));
        }
        let mut lns: Vec<f64> = samples(&mut rng, -1020.0, 1020.0, 200_000)
            .into_iter()
            .map(f64::exp2)
            .collect();
        lns.extend(samples(&mut rng, 0.9, 1.1, 100_000));
        lns.extend(samples(&mut rng, 0.69, 0.72, 20_000)); // both of ln's forms meet here
        lns.extend(samples(&mut rng, 1.37, 1.43, 20_000));
        lns.extend(samples(&mut rng, 1e-320, 2e-308, 20_000)); // subnormal arguments
        lns.extend([
            1.0,
            2.0,
            0.5,
            f64::MIN_POSITIVE,
            f64::MAX,
            1.0 + f64::EPSILON,
            5e-324,
        ]);
        for &x in &lns {
            let (a, b) = (ln(x), x.ln());
            if a != b {
                worst[1] = worst[1].max(ulps(a, b));
            }
        }
        assert!(
            worst[0] <= 1 && worst[1] <= 1,
            "worst ulps exp {} ln {}",
            worst[0],
            worst[1]
        );
        assert_eq!(ln(1.0).to_bits(), 0.0f64.to_bits(), "ln 1 = +0");
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn special_values_are_ieees() {
        for (x, want) in [
            (709.8, f64::INFINITY),
            (1e6, f64::INFINITY),
            (f64::INFINITY, f64::INFINITY),
            (-745.2, 0.0),
            (-1e6, 0.0),
            (f64::NEG_INFINITY, 0.0),
        ] {
            assert_eq!(exp(x).to_bits(), want.to_bits(), "exp {x}");
        }
        for (x, want) in [
            (0.0, f64::NEG_INFINITY),
            (-0.0, f64::NEG_INFINITY),
            (f64::INFINITY, f64::INFINITY),
        ] {
            assert_eq!(ln(x).to_bits(), want.to_bits(), "ln {x}");
        }
        for x in [-1.0, -1e-310, f64::NEG_INFINITY, f64::NAN, -f64::NAN] {
            assert!(ln(x).is_nan(), "ln {x}");
        }
        assert!(exp(f64::NAN).is_nan() && exp(-f64::NAN).is_nan());
    }

    /// The slice forms give the scalar functions' bits on both the AVX2 and the portable
    /// path, special values included, for lengths that are not a multiple of four.
    #[test]
    fn slices_equal_the_scalar_functions_on_every_path() {
        let mut rng = SplitMix64::new(3);
        for len in [0, 1, 3, 4, 7, 64, 257] {
            for special in [None, Some(f64::NAN), Some(-1.0), Some(800.0), Some(1e-310)] {
                let mut x = samples(&mut rng, -5.0, 5.0, len);
                if let (Some(v), Some(first)) = (special, x.first_mut()) {
                    *first = v;
                }
                let want_exp: Vec<u64> = x.iter().map(|&v| exp(v).to_bits()).collect();
                let want_ln: Vec<u64> = x.iter().map(|&v| ln(v).to_bits()).collect();
                let paths: [(fn(&mut [f64]), fn(&mut [f64])); 2] =
                    [(exp_in_place, ln_in_place), (exp_portable, ln_portable)];
                for (e, l) in paths {
                    let (mut a, mut b) = (x.clone(), x.clone());
                    e(&mut a);
                    l(&mut b);
                    assert_eq!(a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want_exp);
                    assert_eq!(b.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want_ln);
                }
            }
        }
    }

    #[test]
    fn ln_inverts_exp() {
        // exp(ln x) = x (1 + O(|ln x| eps)): within a few ulps where |ln x| is of order one.
        let mut rng = SplitMix64::new(5);
        for x in samples(&mut rng, 0.05, 20.0, 10_000) {
            assert!(ulps(exp(ln(x)), x) <= 4, "{x}");
        }
    }
}
