//! The time derivative of a sampled signal (the intake pressure of (6.3)).
//!
//! Choice: a causal first-order Savitzky-Golay filter, i.e. the slope of the least-squares line
//! through the last `n` samples. Why this one:
//! - it is exact on ramps (a linear signal gives its slope from the `n`-th sample on), so a
//!   steady manifold filling is not biased, unlike a low-pass filter followed by a difference,
//!   which lags a ramp's slope by its time constant forever after;
//! - it is a finite impulse response: a step of the true derivative (an EGR valve step) is fully
//!   in the estimate after exactly `n - 1` samples, so the lag is bounded and known
//!   ([`SlopeFilter::settling_time`]); its group delay is (n - 1) dt / 2;
//! - white noise of standard deviation s on the samples gives a slope error of standard
//!   deviation s / dt * sqrt(12 / (n (n^2 - 1))), a factor of about n^1.5 / 3.5 below the plain
//!   difference; at 100 Hz and n = 11 (0.1 s) that is 0.019 s / dt against 1.41 s / dt.
//! - causal, so the same filter runs in an ECU.
//!
//! The first `n - 1` samples use the samples available so far (the window grows from 2).

/// Least-squares slope over the last `n` samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlopeFilter {
    n: usize,
}

impl SlopeFilter {
    /// A window of `n` >= 2 samples.
    pub fn new(n: usize) -> Self {
        assert!(n >= 2, "a slope needs two samples");
        SlopeFilter { n }
    }

    /// The window covering `window_s` seconds at sample period `dt` (at least 2 samples).
    pub fn of_duration(window_s: f64, dt: f64) -> Self {
        Self::new(((window_s / dt).round() as usize + 1).max(2))
    }

    pub fn samples(&self) -> usize {
        self.n
    }

    /// Time after which a step of the true derivative is fully in the estimate [s]: (n - 1) dt.
    pub fn settling_time(&self, dt: f64) -> f64 {
        (self.n - 1) as f64 * dt
    }

    /// dx/dt per sample [unit of x per s] for samples `x` at period `dt` [s].
    pub fn derivative(&self, x: &[f64], dt: f64) -> Vec<f64> {
        (0..x.len())
            .map(|k| {
                let m = (k + 1).min(self.n);
                if m < 2 {
                    return 0.0;
                }
                // abscissae 0..m-1 (in samples), centred at (m-1)/2
                let c = (m - 1) as f64 / 2.0;
                let window = &x[k + 1 - m..=k];
                let (mut sxy, mut sxx) = (0.0, 0.0);
                for (i, &v) in window.iter().enumerate() {
                    let d = i as f64 - c;
                    sxy += d * v;
                    sxx += d * d;
                }
                sxy / sxx / dt
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn a_pressure_ramp_gives_its_slope() {
        let dt = 0.01;
        // 1.2 bar rising by 0.3 bar/s
        let p: Vec<f64> = (0..300).map(|k| 1.2e5 + 3e4 * k as f64 * dt).collect();
        let d = SlopeFilter::of_duration(0.1, dt).derivative(&p, dt);
        assert!(
            d[1..].iter().all(|v| (v - 3e4).abs() < 1e-6),
            "{:?}",
            &d[..5]
        );
    }

    #[test]
    fn a_slope_step_settles_within_the_window_and_noise_is_reduced() {
        let dt = 0.01;
        let f = SlopeFilter::of_duration(0.1, dt);
        assert_eq!(f.samples(), 11);
        assert!((f.settling_time(dt) - 0.1).abs() < 1e-12);
        // flat until sample 100, then 2e4 Pa/s
        let p: Vec<f64> = (0..300)
            .map(|k| 1.5e5 + 2e4 * ((k as f64 - 100.0).max(0.0)) * dt)
            .collect();
        let d = f.derivative(&p, dt);
        assert!(d[..=100].iter().all(|v| v.abs() < 1e-9));
        assert!(d[101] > 0.0 && d[109] < 2e4);
        assert!(d[110..].iter().all(|v| (v - 2e4).abs() < 1e-6));
        // white noise of 100 Pa: the slope noise is close to the formula of the module doc
        let mut rng = Rng::new(5);
        let noisy: Vec<f64> = (0..20000).map(|_| 100.0 * rng.normal()).collect();
        let d = f.derivative(&noisy, dt);
        let sd = (d[20..].iter().map(|v| v * v).sum::<f64>() / (d.len() - 20) as f64).sqrt();
        let want = 100.0 / dt * (12.0 / (11.0 * 120.0f64)).sqrt();
        assert!((sd / want - 1.0).abs() < 0.05, "{sd} vs {want}");
    }
}
