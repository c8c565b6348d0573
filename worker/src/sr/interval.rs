//! Interval arithmetic of a tree over a box of inputs (each input between its observed minimum
//! and maximum): where a formula could have a pole, a sign change of a log/pow/sqrt base, an
//! overflow or values of insane magnitude anywhere in the box, not only on the rows. The
//! search refuses such trees (thesis 4.2 protects division (4.5) and power (4.6) so that no tree
//! fails on the rows; a protected pole inside the data's range still predicts nonsense between
//! the rows), and the result reports the box as the formula's validity range.
//!
//! The bounds are conservative (a variable that occurs twice is treated as two independent
//! ones), so a tree may be refused that would be fine; never the other way round.

use serde::{Deserialize, Serialize};

use super::expr::{Expr, Func, Node};

/// A closed interval [lo, hi].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    pub fn point(v: f64) -> Self {
        Interval { lo: v, hi: v }
    }

    pub fn new(lo: f64, hi: f64) -> Self {
        Interval { lo, hi }
    }

    /// 0 inside or on the boundary.
    fn touches_zero(self) -> bool {
        self.lo <= 0.0 && self.hi >= 0.0
    }

    fn mag(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }
}

/// Why a tree is not valid over the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Invalid {
    /// A denominator can be zero (a pole of the protected division (4.5)).
    Pole,
    /// A log, sqrt or pow base changes sign or reaches zero where that is a pole.
    BaseSign,
    /// exp or pow overflows, or a value exceeds the magnitude limit.
    Magnitude,
    /// Not a number (e.g. 0 * inf).
    NotANumber,
}

fn mul(a: Interval, b: Interval) -> Interval {
    let p = [a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi];
    Interval {
        lo: p.iter().copied().fold(f64::INFINITY, f64::min),
        hi: p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// |a| as an interval.
fn abs(a: Interval) -> Interval {
    if a.touches_zero() {
        Interval::new(0.0, a.mag())
    } else {
        Interval::new(a.lo.abs().min(a.hi.abs()), a.mag())
    }
}

/// ln of a non-negative interval (ln 0 = -inf).
fn ln(a: Interval) -> Interval {
    Interval::new(a.lo.ln(), a.hi.ln())
}

fn exp(a: Interval) -> Interval {
    Interval::new(a.lo.exp(), a.hi.exp())
}

/// The interval of the tree's values over the box `vars` (one interval per input) with the
/// given parameters, or why it is not valid there. `limit` bounds the magnitude of every node's
/// values (pass `f64::INFINITY` for none).
pub fn bounds(
    e: &Expr,
    vars: &[Interval],
    params: &[f64],
    limit: f64,
) -> Result<Interval, Invalid> {
    let mut stack: Vec<Interval> = Vec::with_capacity(e.len());
    for n in &e.nodes {
        let v = match *n {
            Node::Var(i) => vars[i as usize],
            Node::Const(c) => Interval::point(c),
            Node::Param(p) => Interval::point(params[p as usize]),
            Node::Func(f) => {
                let b = if f.arity() == 2 {
                    stack.pop().expect("well formed")
                } else {
                    Interval::point(0.0)
                };
                let a = stack.pop().expect("well formed");
                apply(f, a, b)?
            }
        };
        if v.lo.is_nan() || v.hi.is_nan() {
            return Err(Invalid::NotANumber);
        }
        if v.mag() > limit {
            return Err(Invalid::Magnitude);
        }
        stack.push(v);
    }
    Ok(stack.pop().expect("well formed"))
}

fn apply(f: Func, a: Interval, b: Interval) -> Result<Interval, Invalid> {
    Ok(match f {
        Func::Add => Interval::new(a.lo + b.lo, a.hi + b.hi),
        Func::Sub => Interval::new(a.lo - b.hi, a.hi - b.lo),
        Func::Mul => mul(a, b),
        // (4.5): a pole wherever the denominator can be zero (also a literal 0: the protected
        // value a is not what the formula says).
        Func::Div => {
            if b.touches_zero() {
                return Err(Invalid::Pole);
            }
            mul(a, Interval::new(1.0 / b.hi, 1.0 / b.lo))
        }
        // (4.6): |a|^b = exp(b ln|a|). A base that changes sign has a cusp at 0 for b < 1
        // (infinite slope, or a pole for b < 0) where the formula's |.| is not what the data
        // meant; for b >= 1 |a|^b is smooth enough (|a|^2 = a^2). A base that reaches 0 is a
        // pole for b < 0.
        Func::Pow => {
            if a.lo < 0.0 && a.hi > 0.0 && b.lo < 1.0 {
                return Err(Invalid::BaseSign);
            }
            let m = abs(a);
            if m.lo == 0.0 && b.lo < 0.0 {
                return Err(Invalid::Pole);
            }
            let r = exp(mul(b, ln(m)));
            if r.hi == f64::INFINITY {
                return Err(Invalid::Magnitude);
            }
            r
        }
        Func::Exp => {
            let r = exp(a);
            if r.hi == f64::INFINITY {
                return Err(Invalid::Magnitude);
            }
            r
        }
        Func::Neg => Interval::new(-a.hi, -a.lo),
        Func::Log => {
            if a.touches_zero() {
                return Err(Invalid::BaseSign);
            }
            ln(abs(a))
        }
        Func::Sqrt => {
            if a.lo < 0.0 && a.hi > 0.0 {
                return Err(Invalid::BaseSign);
            }
            let m = abs(a);
            Interval::new(m.lo.sqrt(), m.hi.sqrt())
        }
        Func::Square => {
            let m = abs(a);
            Interval::new(m.lo * m.lo, m.hi * m.hi)
        }
    })
}

/// The boxes a search checks its trees on: per dataset, each variable's observed range, and the
/// magnitude limit of every node's values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Validity {
    pub boxes: Vec<Vec<Interval>>,
    pub limit: f64,
}

/// How far beyond the data's own scale (the largest |input| or |target|) a node's values may go.
pub const MAGNITUDE: f64 = 1e9;

impl Validity {
    /// Boxes of the given datasets' input columns; the limit is [`MAGNITUDE`] times the largest
    /// absolute input or target value (at least 1).
    pub fn new(datasets: &[(Vec<&[f64]>, &[f64])]) -> Self {
        let mut scale: f64 = 1.0;
        let boxes = datasets
            .iter()
            .map(|(cols, y)| {
                let b = observed_box(cols);
                for i in &b {
                    scale = scale.max(i.mag());
                }
                for v in y.iter().filter(|v| v.is_finite()) {
                    scale = scale.max(v.abs());
                }
                b
            })
            .collect();
        Validity {
            boxes,
            limit: MAGNITUDE * scale,
        }
    }

    /// The boxes widened by `margin` times each input's range on both sides (a point range by
    /// `margin` times its magnitude), the limit unchanged: where a formula should stay valid
    /// beyond the rows it was fitted on. A range that ends exactly at 0 keeps that end (zero
    /// torque, a closed valve: a physical bound the data reach); one that ends near 0 does not.
    pub fn widened(&self, margin: f64) -> Validity {
        let widen = |i: &Interval| {
            let w = margin * if i.hi > i.lo { i.hi - i.lo } else { i.mag() };
            let lo = if i.lo == 0.0 { 0.0 } else { i.lo - w };
            let hi = if i.hi == 0.0 { 0.0 } else { i.hi + w };
            Interval::new(lo, hi)
        };
        Validity {
            boxes: self
                .boxes
                .iter()
                .map(|b| b.iter().map(widen).collect())
                .collect(),
            limit: self.limit,
        }
    }

    /// The first reason `e` with each dataset's parameters is not valid over that dataset's box.
    pub fn check(&self, e: &Expr, params: &[Vec<f64>]) -> Result<(), Invalid> {
        for (b, p) in self.boxes.iter().zip(params) {
            bounds(e, b, p, self.limit)?;
        }
        Ok(())
    }
}

/// Each input's observed range over the rows (inputs as columns). Non-finite values are skipped.
pub fn observed_box(cols: &[&[f64]]) -> Vec<Interval> {
    cols.iter()
        .map(|c| {
            let (lo, hi) = c
                .iter()
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            Interval::new(lo, hi)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sr::format::parse;

    fn check(text: &str, vars: &[(f64, f64)], params: &[f64]) -> Result<Interval, Invalid> {
        let names: Vec<String> = (1..=vars.len()).map(|i| format!("x{i}")).collect();
        let e = parse(text, &names, 8).unwrap();
        let b: Vec<Interval> = vars.iter().map(|&(l, h)| Interval::new(l, h)).collect();
        bounds(&e, &b, params, 1e12)
    }

    #[test]
    fn a_widened_box_reaches_a_zero_the_rows_nearly_touch_not_one_they_start_at() {
        // The gas turbine's ambient temperature, 0.29..37 degC in training: |AT|^0.5 is valid
        // on the rows' box, not on the box widened by 10 % of the range (-3.38..40.67).
        let v = Validity {
            boxes: vec![vec![Interval::new(0.29, 37.0), Interval::new(2.0, 2.0)]],
            limit: 1e12,
        };
        let w = v.widened(0.1);
        let (a, b) = (w.boxes[0][0], w.boxes[0][1]);
        assert!(
            (a.lo + 3.381).abs() < 1e-9 && (a.hi - 40.671).abs() < 1e-9,
            "{a:?}"
        );
        assert!(
            (b.lo - 1.8).abs() < 1e-12 && (b.hi - 2.2).abs() < 1e-12,
            "{b:?}"
        );
        let names = ["x1".to_string(), "x2".to_string()];
        let e = parse("x1 ^ 0.5 * x2", &names, 8).unwrap();
        assert_eq!(v.check(&e, &[vec![]]), Ok(()));
        assert_eq!(w.check(&e, &[vec![]]), Err(Invalid::BaseSign));
        // A range from exactly 0 (torque) keeps its bound: x^0.8 stays valid there.
        let t = Validity {
            boxes: vec![vec![Interval::new(0.0, 165.0), Interval::new(-3.0, 0.0)]],
            limit: 1e12,
        }
        .widened(0.1);
        let (a, b) = (t.boxes[0][0], t.boxes[0][1]);
        assert!(a.lo == 0.0 && (a.hi - 181.5).abs() < 1e-9, "{a:?}");
        assert!((b.lo + 3.3).abs() < 1e-9 && b.hi == 0.0, "{b:?}");
        let e = parse("x1 ^ 0.8", &names, 8).unwrap();
        assert_eq!(t.check(&e, &[vec![]]), Ok(()));
        // x1 in [0.5, 2] (the planted suite's inputs) stays positive: 1 / x1 remains valid.
        let e = parse("1 / x1", &names, 8).unwrap();
        let s = Validity {
            boxes: vec![vec![Interval::new(0.5, 2.0), Interval::new(1.0, 1.0)]],
            limit: 1e12,
        };
        assert_eq!(s.widened(0.1).check(&e, &[vec![]]), Ok(()));
    }

    #[test]
    fn hand_computed_bounds() {
        // x1 in [1, 2], x2 in [-1, 3]: x1 * x2 in [-2, 6], x1 / x1 in [0.5, 2] (dependency).
        assert_eq!(
            check("x1 * x2", &[(1.0, 2.0), (-1.0, 3.0)], &[]),
            Ok(Interval::new(-2.0, 6.0))
        );
        assert_eq!(
            check("x1 / x1", &[(1.0, 2.0)], &[]),
            Ok(Interval::new(0.5, 2.0))
        );
        // |x1|^k1 with k1 = 2 over [1, 3] is [1, 9] (up to rounding of exp(2 ln 3)).
        let r = check("x1 ^ k1", &[(1.0, 3.0)], &[2.0]).unwrap();
        assert!(
            (r.lo - 1.0).abs() < 1e-12 && (r.hi - 9.0).abs() < 1e-12,
            "{r:?}"
        );
        let r = check("exp(x1)", &[(0.0, 1.0)], &[]).unwrap();
        assert!((r.hi - std::f64::consts::E).abs() < 1e-15 && r.lo == 1.0);
    }

    #[test]
    fn poles_sign_changes_and_overflow_are_found_in_the_box_between_the_rows() {
        // The k1 / crank_angle with crank_angle in [-5.97, 6.43]: no row need be 0.
        assert_eq!(
            check("k1 / x1", &[(-5.97, 6.43)], &[2.0]),
            Err(Invalid::Pole)
        );
        let r = check("k1 / (x1 + k2)", &[(-5.97, 6.43)], &[2.0, 7.0]).unwrap();
        assert!((r.lo - 2.0 / 13.43).abs() < 1e-12 && (r.hi - 2.0 / 1.03).abs() < 1e-12);
        // A literal / 0 is refused too.
        assert_eq!(check("x1 / 0", &[(1.0, 2.0)], &[]), Err(Invalid::Pole));
        assert_eq!(
            check("x1 ^ 0.5", &[(-1.0, 2.0)], &[]),
            Err(Invalid::BaseSign)
        );
        let r = check("x1 ^ 2", &[(-1.0, 2.0)], &[]).unwrap();
        assert!(r.lo == 0.0 && (r.hi - 4.0).abs() < 1e-12, "{r:?}");
        // torque from 0: x^0.8 is fine, x^-0.8 a pole at 0.
        assert!(check("x1 ^ 0.8", &[(0.0, 165.0)], &[]).is_ok());
        assert_eq!(check("x1 ^ -0.8", &[(0.0, 165.0)], &[]), Err(Invalid::Pole));
        assert_eq!(
            check("log(x1)", &[(-1.0, 2.0)], &[]),
            Err(Invalid::BaseSign)
        );
        assert_eq!(
            check("sqrt(x1)", &[(-1.0, 2.0)], &[]),
            Err(Invalid::BaseSign)
        );
        assert_eq!(
            check("exp(x1)", &[(1000.0, 1100.0)], &[]),
            Err(Invalid::Magnitude)
        );
        // Constants of insane magnitude: 1.6e14 * x^k beyond the limit 1e12.
        assert_eq!(
            check("k1 * x1 ^ k2", &[(1.0, 2.0)], &[1.6e14, -0.1]),
            Err(Invalid::Magnitude)
        );
    }
}
