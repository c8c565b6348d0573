//! Look-up curves and maps of the ECU calibration (linear interpolation, clamped at the edges).

use serde::{Deserialize, Serialize};

use crate::spec::SpecError;

/// y(x) by linear interpolation over increasing breakpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Curve {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

fn locate(xs: &[f64], x: f64) -> (usize, f64) {
    if xs.len() == 1 || x <= xs[0] {
        return (0, 0.0);
    }
    let last = xs.len() - 1;
    if x >= xs[last] {
        return (last - 1, 1.0);
    }
    let i = xs.partition_point(|&v| v <= x) - 1;
    (i, (x - xs[i]) / (xs[i + 1] - xs[i]))
}

fn check_axis(xs: &[f64], field: &str) -> Result<(), SpecError> {
    if xs.is_empty() {
        return Err(SpecError::new(field, "must not be empty"));
    }
    for (i, w) in xs.windows(2).enumerate() {
        if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
            return Err(SpecError::new(
                format!("{field}[{}]", i + 1),
                "breakpoints must increase strictly",
            ));
        }
    }
    if let Some(i) = xs.iter().position(|v| !v.is_finite()) {
        return Err(SpecError::new(format!("{field}[{i}]"), "must be finite"));
    }
    Ok(())
}

impl Curve {
    pub fn eval(&self, x: f64) -> f64 {
        let (i, f) = locate(&self.x, x);
        if self.y.len() == 1 {
            return self.y[0];
        }
        self.y[i] + f * (self.y[i + 1] - self.y[i])
    }

    pub fn validate(&self, field: &str) -> Result<(), SpecError> {
        check_axis(&self.x, &format!("{field}.x"))?;
        if self.y.len() != self.x.len() {
            return Err(SpecError::new(
                format!("{field}.y"),
                "must have as many values as x",
            ));
        }
        if let Some(i) = self.y.iter().position(|v| !v.is_finite()) {
            return Err(SpecError::new(format!("{field}.y[{i}]"), "must be finite"));
        }
        Ok(())
    }
}

/// z(speed, load) by bilinear interpolation; `values[i][j]` belongs to `speeds[i]`, `loads[j]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Map2 {
    /// Engine speeds [rpm].
    pub speeds: Vec<f64>,
    /// Load fractions m_f / m_f,full-load [-].
    pub loads: Vec<f64>,
    pub values: Vec<Vec<f64>>,
}

impl Map2 {
    /// The largest |difference| between the values of two maps over the same grid [-].
    pub fn max_difference(&self, other: &Map2) -> f64 {
        self.values
            .iter()
            .flatten()
            .zip(other.values.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    pub fn eval(&self, n: f64, load: f64) -> f64 {
        let (i, fi) = locate(&self.speeds, n);
        let (j, fj) = locate(&self.loads, load);
        let row = |i: usize| {
            let r = &self.values[i];
            if r.len() == 1 {
                r[0]
            } else {
                r[j] + fj * (r[j + 1] - r[j])
            }
        };
        if self.speeds.len() == 1 {
            row(0)
        } else {
            row(i) + fi * (row(i + 1) - row(i))
        }
    }

    pub fn validate(&self, field: &str) -> Result<(), SpecError> {
        check_axis(&self.speeds, &format!("{field}.speeds"))?;
        check_axis(&self.loads, &format!("{field}.loads"))?;
        if self.values.len() != self.speeds.len() {
            return Err(SpecError::new(
                format!("{field}.values"),
                "needs one row per speed",
            ));
        }
        for (i, r) in self.values.iter().enumerate() {
            if r.len() != self.loads.len() {
                return Err(SpecError::new(
                    format!("{field}.values[{i}]"),
                    "needs one value per load",
                ));
            }
            if let Some(j) = r.iter().position(|v| !v.is_finite()) {
                return Err(SpecError::new(
                    format!("{field}.values[{i}][{j}]"),
                    "must be finite",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_by_hand() {
        let c = Curve {
            x: vec![1.0, 2.0, 4.0],
            y: vec![10.0, 20.0, 0.0],
        };
        assert_eq!(c.eval(0.0), 10.0);
        assert_eq!(c.eval(3.0), 10.0);
        assert_eq!(c.eval(9.0), 0.0);
        let m = Map2 {
            speeds: vec![1000.0, 2000.0],
            loads: vec![0.0, 1.0],
            values: vec![vec![0.0, 1.0], vec![2.0, 3.0]],
        };
        assert!((m.eval(1500.0, 0.5) - 1.5).abs() < 1e-12);
        assert!(
            Curve {
                x: vec![1.0, 1.0],
                y: vec![0.0, 0.0]
            }
            .validate("c")
            .is_err()
        );
    }
}
