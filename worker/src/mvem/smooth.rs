//! Smooth replacements for hard clamps (mvem-anchors 9.5): the optimizer takes finite-difference
//! gradients, so every saturation that gradients pass through is C1 (quadratic blend of width `w`).
//! Generic over the scalar ([`Real`]) so that exact gradients pass through them too.

use super::ad::Real;

/// C1 ramp `max(x, 0)`: exactly 0 for `x <= -w`, exactly `x` for `x >= w`, `(x + w)^2 / (4 w)` between.
#[inline]
pub fn ramp<T: Real>(x: T, w: impl Into<T>) -> T {
    let w = w.into();
    if x.val() <= -w.val() {
        T::cst(0.0)
    } else if x.val() >= w.val() {
        x
    } else {
        (x + w) * (x + w) / (w * 4.0)
    }
}

/// C1 `max(a, b)`.
#[inline]
pub fn smax<T: Real>(a: T, b: impl Into<T>, w: impl Into<T>) -> T {
    let b = b.into();
    b + ramp(a - b, w)
}

/// C1 `min(a, b)`.
#[inline]
pub fn smin<T: Real>(a: T, b: impl Into<T>, w: impl Into<T>) -> T {
    a - ramp(a - b.into(), w)
}

/// C1 clamp into `[lo, hi]`.
#[inline]
pub fn sclamp<T: Real>(x: T, lo: f64, hi: f64, w: f64) -> T {
    smin(smax(x, lo, w), hi, w)
}

/// C1 step from 0 (x <= 0) to 1 (x >= 1): the cubic smoothstep `3x^2 - 2x^3`.
#[inline]
pub fn smoothstep<T: Real>(x: T) -> T {
    let x = x.clamp(0.0, 1.0);
    x * x * (x * 2.0).rsub(3.0)
}

/// `sqrt(x)` for `x >= x0`, below it the C1 quadratic `x (3 x0 - x) / (2 x0^1.5)` that has a finite
/// slope at 0 (the linearisation of (B.2), made C1), and 0 for `x <= 0`.
#[inline]
pub fn sqrt_lin<T: Real>(x: T, x0: f64) -> T {
    if x.val() <= 0.0 {
        T::cst(0.0)
    } else if x.val() >= x0 {
        x.sqrt()
    } else {
        x * x.rsub(3.0 * x0) / (2.0 * x0 * x0.sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_c1_and_exact_outside_the_band() {
        let w = 0.1;
        assert_eq!(ramp(-0.2, w), 0.0);
        assert_eq!(ramp(0.3, w), 0.3);
        for x in [-w, w] {
            let d = 1e-7;
            let left = (ramp(x, w) - ramp(x - d, w)) / d;
            let right = (ramp(x + d, w) - ramp(x, w)) / d;
            assert!((left - right).abs() < 1e-5, "slope jump at {x}");
        }
        assert!((smin(1.0, 3.0, 0.1) - 1.0).abs() < 1e-15);
        assert!((smax(1.0, 3.0, 0.1) - 3.0).abs() < 1e-15);
    }

    #[test]
    fn sqrt_lin_matches_value_and_slope_at_the_threshold() {
        let x0 = 0.01;
        assert!((sqrt_lin(x0, x0) - 0.1).abs() < 1e-15);
        let d = 1e-8;
        let left = (sqrt_lin(x0, x0) - sqrt_lin(x0 - d, x0)) / d;
        assert!((left - 0.5 / x0.sqrt()).abs() < 1e-4);
        assert_eq!(sqrt_lin(-1.0, x0), 0.0);
        assert!((sqrt_lin(0.25, x0) - 0.5).abs() < 1e-15);
    }
}
