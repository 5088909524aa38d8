//! Small numeric kernels shared by the MDP code, written so that the compiler vectorises them
//! (the kernels that use them are compiled per CPU with [`crate::simd::simd_dispatch!`]).

/// `max` for finite values, as one instruction (no NaN handling, unlike `f64::max`).
#[inline(always)]
pub fn fmax(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// `Σ c[k] xᵏ` by Estrin's scheme: pairs `c[2j] + c[2j+1]·x`, then pairs of those with `x²`,
/// and so on. Its dependency chains are `log₂` of the degree long instead of Horner's degree,
/// so the vector units are not left waiting on one long chain per value.
#[inline(always)]
fn estrin(x: f64, c: &[f64]) -> f64 {
    let mut level: [f64; 16] = [0.0; 16];
    let mut n = c.len().div_ceil(2);
    for (j, l) in level.iter_mut().enumerate().take(n) {
        *l = if 2 * j + 1 < c.len() { c[2 * j] + c[2 * j + 1] * x } else { c[2 * j] };
    }
    let mut xp = x * x;
    while n > 1 {
        for j in 0..n.div_ceil(2) {
            level[j] = if 2 * j + 1 < n { level[2 * j] + level[2 * j + 1] * xp } else { level[2 * j] };
        }
        n = n.div_ceil(2);
        xp = xp * xp;
    }
    level[0]
}

/// `eˣ` for `x ≤ 0` (and moderately positive `x`), branch-free so that loops over it
/// vectorise: `x = k ln 2 + r` with `|r| ≤ ln 2 / 2`, a degree-11 Taylor polynomial for `eʳ`
/// (relative error below 1e-14), and `2ᵏ` assembled from its exponent bits. Arguments below
/// −708 are clamped there (`e^−708 ≈ 3e−308`).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // ln 2 split into a head with trailing zero bits and a tail (fdlibm's ln2_hi, ln2_lo).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5 · 2⁵²: adding it rounds to an integer held in the low mantissa bits.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let x = x.clamp(-708.0, 709.0);
    let t = x * LOG2E + SHIFT;
    let kf = t - SHIFT;
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    let p = estrin(
        r,
        &[
            1.0,
            1.0,
            0.5,
            1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 120.0,
            1.0 / 720.0,
            1.0 / 5_040.0,
            1.0 / 40_320.0,
            1.0 / 362_880.0,
            1.0 / 3_628_800.0,
            1.0 / 39_916_800.0,
        ],
    );
    // `t`'s low mantissa bits hold k (the shift's own low bits are zero), so adding the
    // exponent bias and shifting into the exponent field gives 2ᵏ without a float-to-integer
    // conversion (which has no vector instruction before AVX-512).
    p * f64::from_bits(t.to_bits().wrapping_add(1023) << 52)
}

/// `ln x` for positive, finite, normal `x`, branch-free so that loops over it vectorise:
/// `x = 2ᵉ · m` with `m ∈ [√½, √2)` (exponent and mantissa taken from the bits, the exponent
/// converted to a float by the same magic-number trick as in [`exp`]), then
/// `ln m = 2 atanh z = 2 (z + z³/3 + …)` with `z = (m − 1)/(m + 1)`, `|z| ≤ 0.172`, to `z¹⁹`
/// (relative error below 1e-15). Zero, negative, subnormal and non-finite `x` give garbage:
/// callers guarantee the range (the policy's normaliser lies in [1, 4]).
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let bits = x.to_bits();
    // The biased exponent as a float: 2⁵² + e, minus 2⁵².
    let e = f64::from_bits(0x4330_0000_0000_0000 | (bits >> 52)) - TWO52 - 1023.0;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    let (m, e) = if big { (m * 0.5, e + 1.0) } else { (m, e) };
    let z = (m - 1.0) / (m + 1.0);
    let p = estrin(
        z * z,
        &[1.0, 1.0 / 3.0, 1.0 / 5.0, 1.0 / 7.0, 1.0 / 9.0, 1.0 / 11.0, 1.0 / 13.0, 1.0 / 15.0, 1.0 / 17.0, 1.0 / 19.0],
    );
    e * LN2_HI + (2.0 * z * p + e * LN2_LO)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -700.0 + i as f64 * 0.0036;
            let rel = (exp(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 2e-14, "worst relative error {worst:e}");
        assert!(exp(-1000.0) < 1e-307);
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn fast_ln_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..300_000 {
            // The policy's range [1, 4] densely, and normal numbers across the exponent range.
            for x in [1.0 + i as f64 * 1e-5, 10f64.powf(-300.0 + i as f64 * 0.002)] {
                let err = (ln(x) - x.ln()).abs() / x.ln().abs().max(1.0);
                worst = worst.max(err);
            }
        }
        assert!(worst < 1e-15, "worst error {worst:e}");
        assert_eq!(ln(1.0), 0.0);
    }
}
