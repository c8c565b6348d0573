//! Branch-free `exp` and `ln` for the interpreter's row loops. Written with selects and bit
//! operations only so that the compiler vectorises them over a chunk of rows (libm's scalar
//! calls do not vectorise). Accuracy: a few ulp (relative error < 1e-15, tested against std).

const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // ln 2, upper bits (fdlibm split)
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // ln 2 - LN2_HI

/// e^x. Overflows to +inf above 709, flushes to 0 below -708 (the subnormal range), keeps NaN.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.clamp(-708.0, 709.0);
    let t = xc * std::f64::consts::LOG2_E + MAGIC;
    let n = t - MAGIC;
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    // Taylor series to degree 12 on |r| <= ln2/2 (truncation error < 2e-16), evaluated by
    // Estrin's scheme: short dependency chains, so the pipelined units stay busy.
    const C: [f64; 13] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
    ];
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = C[0] + C[1] * r;
    let p23 = C[2] + C[3] * r;
    let p45 = C[4] + C[5] * r;
    let p67 = C[6] + C[7] * r;
    let p89 = C[8] + C[9] * r;
    let p1011 = C[10] + C[11] * r;
    let p0_3 = p01 + r2 * p23;
    let p4_7 = p45 + r2 * p67;
    let p8_12 = p89 + r2 * p1011 + r4 * C[12];
    let p = p0_3 + r4 * p4_7 + r8 * p8_12;
    // 2^n from the low bits of t (which hold n + 2^51 as an integer).
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    let y = p * scale;
    let y = if x > 709.0 { f64::INFINITY } else { y };
    if x < -708.0 { 0.0 } else { y }
}

/// Natural logarithm for x >= 0: ln 0 = -inf, ln inf = inf, NaN for x < 0 or NaN. Subnormal
/// inputs (0 < x < 2.2e-308) give ln(2.2e-308) = -708.4: a floor that keeps the loop branch-free
/// and vectorised; no formula distinguishes such values.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let bits = x.max(f64::MIN_POSITIVE).to_bits();
    // Biased exponent as a float without an int->float conversion: (2^52 + e) - 2^52.
    let ebits = f64::from_bits(0x4330_0000_0000_0000 | (bits >> 52)) - TWO52;
    let m0 = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m0 > std::f64::consts::SQRT_2;
    let m = if big { m0 * 0.5 } else { m0 };
    let e = ebits - if big { 1022.0 } else { 1023.0 };
    // ln m = 2 atanh(s), s = (m - 1) / (m + 1), |s| <= 0.1716.
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    // q(s2) = sum_{j=0..9} s2^j / (2j + 3), by Estrin's scheme.
    let t2 = s2 * s2;
    let t4 = t2 * t2;
    let t8 = t4 * t4;
    let q01 = 1.0 / 3.0 + s2 * (1.0 / 5.0);
    let q23 = 1.0 / 7.0 + s2 * (1.0 / 9.0);
    let q45 = 1.0 / 11.0 + s2 * (1.0 / 13.0);
    let q67 = 1.0 / 15.0 + s2 * (1.0 / 17.0);
    let q89 = 1.0 / 19.0 + s2 * (1.0 / 21.0);
    let q = (q01 + t2 * q23) + t4 * (q45 + t2 * q67) + t8 * q89;
    let lnm = 2.0 * s + 2.0 * s * s2 * q;
    let y = e * LN2_HI + (lnm + e * LN2_LO);
    let y = if x == 0.0 { f64::NEG_INFINITY } else { y };
    let y = if x == f64::INFINITY { f64::INFINITY } else { y };
    if x >= 0.0 { y } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn exp_matches_std() {
        let mut r = Rng::new(3);
        for _ in 0..100_000 {
            let x = r.range(-700.0, 700.0);
            let (a, b) = (exp(x), x.exp());
            assert!(((a - b) / b).abs() < 1e-15, "exp({x}) = {a} vs {b}");
            let x = r.range(-3.0, 3.0);
            let (a, b) = (exp(x), x.exp());
            assert!(((a - b) / b).abs() < 1e-15, "exp({x}) = {a} vs {b}");
        }
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(800.0), f64::INFINITY);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(-800.0), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert!(exp(f64::NAN).is_nan());
    }

    #[test]
    fn ln_matches_std() {
        let mut r = Rng::new(4);
        for _ in 0..100_000 {
            let x = exp(r.range(-700.0, 700.0));
            let (a, b) = (ln(x), x.ln());
            assert!(
                (a - b).abs() <= 1e-15 * b.abs().max(1.0),
                "ln({x}) = {a} vs {b}"
            );
            let x = r.range(0.5, 2.0);
            let (a, b) = (ln(x), x.ln());
            assert!((a - b).abs() <= 1e-15 * b.abs(), "ln({x}) = {a} vs {b}");
        }
        assert_eq!(ln(1.0), 0.0);
        assert_eq!(ln(0.0), f64::NEG_INFINITY);
        assert_eq!(ln(f64::INFINITY), f64::INFINITY);
        assert_eq!(ln(5e-324), f64::MIN_POSITIVE.ln());
        assert!(ln(-1.0).is_nan());
        assert!(ln(f64::NAN).is_nan());
    }
}
