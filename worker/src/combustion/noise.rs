//! Seeded measurement noise and analyser dynamics of the virtual test bench
//! (mvem-anchors 9.11).

use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::table::Table;

/// Noise sizes (one standard deviation) and analyser response times. Defaults are
/// mvem-anchors 9.11: pressures 0.5 %, temperatures 2 K, NOx 3 % or 5 ppm, FSN 0.02 or 3 %,
/// analyser t90 NOx 0.2 s (CLD 0.1-0.3 s) and opacimeter-based FSN 0.1 s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseModel {
    /// Relative noise of pressures `p_2`, `p_3`, `p_f`, `p_max` [-].
    pub pressure_rel: f64,
    /// Absolute noise of temperatures `temp_2`, `temp_3` [K].
    pub temperature_abs: f64,
    /// Relative noise of mass flows `m_f`, `m_ia`, `m_egr` [-] [assumed: fuel balance and hot-film].
    pub flow_rel: f64,
    /// Relative noise of NOx [-] and its absolute floor [ppm]; the larger applies.
    pub nox_rel: f64,
    pub nox_abs_ppm: f64,
    /// Relative noise of FSN [-] and its absolute floor [FSN]; the larger applies.
    pub fsn_rel: f64,
    pub fsn_abs: f64,
    /// Absolute noise of early burn angles from the pressure analysis (`phi_b05`, `phi_b10`,
    /// `phi_b50`, `phi_pmax`, `phi_qmax`, `dphi_b10_b50`) [deg CA] [assumed].
    pub angle_abs: f64,
    /// Absolute noise of the start and end of combustion (`phi_b01`, `phi_b90`, `phi_b95`,
    /// `dphi_b50_b90`, `dphi_co`) [deg CA] [assumed: larger, thesis 6.2 "higher measurement and
    /// pressure trace evaluation errors" of the combustion end].
    pub late_angle_abs: f64,
    /// Relative noise of estimated and derived quantities (cylinder charge, `lambda`, `w_tc`,
    /// `t_e`, `tau_id`, `q_max`, spray) [-] [assumed].
    pub estimate_rel: f64,
    /// t90 of the NOx analyser and of the FSN signal in transients [s].
    pub t90_nox: f64,
    pub t90_pm: f64,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel {
            pressure_rel: 0.005,
            temperature_abs: 2.0,
            flow_rel: 0.01,
            nox_rel: 0.03,
            nox_abs_ppm: 5.0,
            fsn_rel: 0.03,
            fsn_abs: 0.02,
            angle_abs: 0.2,
            late_angle_abs: 0.5,
            estimate_rel: 0.01,
            t90_nox: 0.2,
            t90_pm: 0.1,
        }
    }
}

/// How a column of data-format.md is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Channel {
    /// Set points, time, labels, unknown columns: exact.
    Exact,
    Pressure,
    Temperature,
    Flow,
    Nox,
    Fsn,
    Angle,
    LateAngle,
    Estimate,
    /// A mass fraction estimate, kept in [0, 1].
    Fraction,
}

fn channel(column: &str) -> Channel {
    match column {
        "p_2" | "p_3" | "p_f" | "p_max" => Channel::Pressure,
        "temp_2" | "temp_3" => Channel::Temperature,
        "m_f" | "m_ia" | "m_egr" => Channel::Flow,
        "nox" => Channel::Nox,
        "pm" => Channel::Fsn,
        "phi_b05" | "phi_b10" | "phi_b50" | "phi_pmax" | "phi_qmax" | "dphi_b10_b50" => {
            Channel::Angle
        }
        "phi_b01" | "phi_b90" | "phi_b95" | "dphi_b50_b90" | "dphi_co" => Channel::LateAngle,
        "lambda" | "w_tc" | "t_e" | "m_e" | "m_air" | "m_o2" | "m_co2" | "m_bg" | "tau_id"
        | "q_max" | "l_liq" | "l_lo" | "lambda_co" => Channel::Estimate,
        "x_air" | "x_o2" | "x_co2" | "x_bg" => Channel::Fraction,
        _ => Channel::Exact,
    }
}

/// NOx mass flow [kg/s] that corresponds to `ppm` in the exhaust of fuel flow `m_f` [kg/s] at
/// air/fuel ratio `lambda`: ppm 1e-6 (M_NO2/M_exh) m_f (1 + sigma_0 lambda), sigma_0 = 14.5,
/// M_NO2 = 46.0, M_exh = 28.9 g/mol (NOx counted as NO2, as in mvem-anchors 6.4).
pub fn nox_mass_flow_of_ppm(ppm: f64, m_f: f64, lambda: f64) -> f64 {
    ppm * 1e-6 * (46.0 / 28.9) * m_f * (1.0 + 14.5 * lambda)
}

impl NoiseModel {
    /// No noise at all (for tests and noise-free reference sets); analysers keep their lag.
    pub fn none() -> Self {
        NoiseModel {
            pressure_rel: 0.0,
            temperature_abs: 0.0,
            flow_rel: 0.0,
            nox_rel: 0.0,
            nox_abs_ppm: 0.0,
            fsn_rel: 0.0,
            fsn_abs: 0.0,
            angle_abs: 0.0,
            late_angle_abs: 0.0,
            estimate_rel: 0.0,
            ..NoiseModel::default()
        }
    }

    /// One noisy reading of `value` in `column` (data-format.md names). `m_f` [kg/s] and
    /// `lambda` [-] of the same row size the ppm floor of NOx (pass 0 when unknown). Exact
    /// channels return `value` and draw nothing; every other channel draws one normal number.
    pub fn reading(&self, column: &str, value: f64, m_f: f64, lambda: f64, rng: &mut Rng) -> f64 {
        let sigma = match channel(column) {
            Channel::Exact => return value,
            Channel::Pressure => self.pressure_rel * value.abs(),
            Channel::Temperature => self.temperature_abs,
            Channel::Flow => self.flow_rel * value.abs(),
            Channel::Nox => (self.nox_rel * value.abs()).max(nox_mass_flow_of_ppm(
                self.nox_abs_ppm,
                m_f.max(0.0),
                lambda.max(0.0),
            )),
            Channel::Fsn => (self.fsn_rel * value.abs()).max(self.fsn_abs),
            Channel::Angle => self.angle_abs,
            Channel::LateAngle => self.late_angle_abs,
            Channel::Estimate | Channel::Fraction => self.estimate_rel * value.abs(),
        };
        let y = value + sigma * rng.normal();
        match channel(column) {
            Channel::Angle | Channel::LateAngle => y,
            Channel::Fraction => y.clamp(0.0, 1.0),
            _ => y.max(0.0),
        }
    }

    /// Perturbs one row in place (`columns[i]` names `values[i]`), columns in order.
    pub fn perturb_row(&self, columns: &[&str], values: &mut [f64], rng: &mut Rng) {
        let find = |name: &str| {
            columns
                .iter()
                .position(|c| *c == name)
                .map_or(0.0, |i| values[i])
        };
        let (m_f, lambda) = (find("m_f"), find("lambda"));
        for (name, v) in columns.iter().zip(values.iter_mut()) {
            *v = self.reading(name, *v, m_f, lambda, rng);
        }
    }

    /// A static data set as measured. Each column draws from its own stream
    /// `Rng::derive(seed, [hash of its name])`, one number per row, so the noise of a cell depends
    /// only on the seed, the column name and the row index: adding or reordering columns leaves
    /// the other columns' noise unchanged. The ppm floor of NOx uses the row's true `m_f` and
    /// `lambda`.
    pub fn perturb_static(&self, table: &Table, seed: u64) -> Table {
        self.perturb(table, |_, c| c.to_vec(), seed)
    }

    /// A transient data set sampled every `dt` [s] as recorded: the NOx and FSN analysers lag
    /// behind the true signal ([`AnalyserLag`] with `t90_nox`, `t90_pm`), then every sample gets
    /// white noise of the static sizes, drawn as in [`Self::perturb_static`].
    pub fn perturb_transient(&self, table: &Table, dt: f64, seed: u64) -> Table {
        let lagged = |name: &str, c: &[f64]| match channel(name) {
            Channel::Nox => AnalyserLag::new(self.t90_nox, dt).filter(c),
            Channel::Fsn => AnalyserLag::new(self.t90_pm, dt).filter(c),
            _ => c.to_vec(),
        };
        self.perturb(table, lagged, seed)
    }

    fn perturb(
        &self,
        table: &Table,
        prepare: impl Fn(&str, &[f64]) -> Vec<f64>,
        seed: u64,
    ) -> Table {
        let zeros = vec![0.0; table.rows()];
        let m_f = table.column("m_f").unwrap_or(&zeros);
        let lambda = table.column("lambda").unwrap_or(&zeros);
        let mut out = Table::with_rows(table.rows());
        for (name, c) in table.columns() {
            let mut rng = Rng::derive(seed, &[name_key(name)]);
            let noisy = prepare(name, c)
                .iter()
                .enumerate()
                .map(|(r, &v)| self.reading(name, v, m_f[r], lambda[r], &mut rng))
                .collect();
            out.push(name, noisy);
        }
        if let Some(labels) = table.labels() {
            out.set_labels(labels.to_vec());
        }
        out
    }
}

/// FNV-1a hash of a column name: the stream key of its noise.
fn name_key(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// First-order analyser lag y' = (u - y)/tau with tau = t90/ln 10 (the time to 90 % of a step),
/// discretised exactly for a zero-order-hold input: y_k+1 = y_k + (1 - exp(-dt/tau)) (u_k+1 - y_k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalyserLag {
    gain: f64,
}

impl AnalyserLag {
    /// `t90` [s] (0 = no lag), `dt` sample time [s].
    pub fn new(t90: f64, dt: f64) -> Self {
        let gain = if t90 <= 0.0 {
            1.0
        } else {
            1.0 - (-dt * std::f64::consts::LN_10 / t90).exp()
        };
        AnalyserLag { gain }
    }

    /// The analyser's reading of `signal`, starting settled at its first value.
    pub fn filter(&self, signal: &[f64]) -> Vec<f64> {
        let mut y = signal.first().copied().unwrap_or(0.0);
        signal
            .iter()
            .map(|&u| {
                y += self.gain * (u - y);
                y
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_table(rows: usize) -> Table {
        let r = |v: f64| vec![v; rows];
        let mut t = Table::from_columns(vec![
            ("n_e".into(), r(2000.0)),
            ("m_f".into(), r(2e-3)),
            ("lambda".into(), r(1.8)),
            ("p_2".into(), r(1.6e5)),
            ("temp_2".into(), r(320.0)),
            ("phi_b50".into(), r(8.0)),
            ("x_air".into(), r(0.999)),
            ("nox".into(), r(2e-5)),
            ("pm".into(), r(0.1)),
        ]);
        t.set_labels((0..rows).map(|i| format!("p{i}")).collect());
        t
    }

    fn std_dev(c: &[f64]) -> f64 {
        let m = c.iter().sum::<f64>() / c.len() as f64;
        (c.iter().map(|x| (x - m).powi(2)).sum::<f64>() / c.len() as f64).sqrt()
    }

    #[test]
    fn static_noise_is_deterministic_and_of_the_stated_size() {
        let nm = NoiseModel::default();
        let t = sample_table(20_000);
        let a = nm.perturb_static(&t, 11);
        let b = nm.perturb_static(&t, 11);
        assert_eq!(a, b, "same seed, same bits");
        assert_ne!(a, nm.perturb_static(&t, 12));
        assert_eq!(a.column("n_e"), t.column("n_e"), "set points exact");
        assert_eq!(a.labels(), t.labels());
        let rel = |name: &str| std_dev(a.column(name).unwrap()) / t.column(name).unwrap()[0];
        assert!((rel("p_2") - 0.005).abs() < 0.0003, "{}", rel("p_2"));
        assert!((std_dev(a.column("temp_2").unwrap()) - 2.0).abs() < 0.1);
        assert!((std_dev(a.column("phi_b50").unwrap()) - 0.2).abs() < 0.01);
        // NOx 2e-5 kg/s at 2 g/s fuel: 3 % is 6e-7 kg/s, 5 ppm is 1.66e-7: the 3 % applies.
        assert!((rel("nox") - 0.03).abs() < 0.002, "{}", rel("nox"));
        // FSN 0.1: 3 % is 0.003 < 0.02, the floor applies (slightly less after clamping at 0).
        let s = std_dev(a.column("pm").unwrap());
        assert!((0.018..0.0205).contains(&s), "{s}");
        assert!(
            a.column("x_air")
                .unwrap()
                .iter()
                .all(|x| (0.0..=1.0).contains(x))
        );
        assert!(a.column("pm").unwrap().iter().all(|x| *x >= 0.0));
    }

    #[test]
    fn noise_of_a_column_does_not_depend_on_the_other_columns() {
        let nm = NoiseModel::default();
        let t = sample_table(50);
        let fewer = Table::from_columns(vec![
            ("p_2".into(), t.column("p_2").unwrap().to_vec()),
            ("phi_b50".into(), t.column("phi_b50").unwrap().to_vec()),
        ]);
        let a = nm.perturb_static(&t, 4);
        let b = nm.perturb_static(&fewer, 4);
        assert_eq!(a.column("p_2"), b.column("p_2"));
        assert_eq!(a.column("phi_b50"), b.column("phi_b50"));
        assert_ne!(a.column("p_2"), t.column("p_2"));
        // A single row with an explicit stream: deterministic, set points untouched.
        let names = ["n_e", "p_2", "nox", "m_f", "lambda"];
        let mut r1 = [2000.0, 1.6e5, 2e-5, 2e-3, 1.8];
        let mut r2 = r1;
        nm.perturb_row(&names, &mut r1, &mut Rng::new(9));
        nm.perturb_row(&names, &mut r2, &mut Rng::new(9));
        assert_eq!(r1, r2);
        assert_eq!(r1[0], 2000.0);
        assert_ne!(r1[1], 1.6e5);
    }

    #[test]
    fn none_is_exact_and_ppm_conversion_is_consistent() {
        let t = sample_table(10);
        assert_eq!(NoiseModel::none().perturb_static(&t, 1), t);
        // 100 ppm NO2 in 2 g/s fuel at lambda 1.8: exhaust 54.2 g/s -> 8.63 mg/s.
        let m = nox_mass_flow_of_ppm(100.0, 2e-3, 1.8);
        assert!(
            (m - 100e-6 * 46.0 / 28.9 * 2e-3 * 27.1).abs() < 1e-15 && (m - 8.63e-6).abs() < 0.01e-6,
            "{m}"
        );
    }

    #[test]
    fn analyser_reaches_ninety_percent_of_a_step_at_t90() {
        let dt = 0.01;
        let lag = AnalyserLag::new(0.2, dt);
        let mut u = vec![0.0; 10];
        u.extend(vec![1.0; 100]);
        let y = lag.filter(&u);
        // Sample 9 is the last zero; after 20 samples (0.2 s) the reading is 90 %.
        assert!((y[29] - 0.9).abs() < 1e-9, "{}", y[29]);
        assert!(y[19] < 0.9 && y[109] > 0.999);
        assert_eq!(AnalyserLag::new(0.0, dt).filter(&u), u);
    }

    #[test]
    fn transient_noise_lags_the_analysers_and_is_deterministic() {
        let n = 200;
        let step: Vec<f64> = (0..n).map(|i| if i < 50 { 1e-5 } else { 3e-5 }).collect();
        let t = Table::from_columns(vec![
            ("t".into(), (0..n).map(|i| i as f64 * 0.01).collect()),
            ("nox".into(), step),
            ("p_2".into(), vec![1.5e5; n]),
        ]);
        let quiet = NoiseModel::none().perturb_transient(&t, 0.01, 3);
        let nox = quiet.column("nox").unwrap();
        assert!((nox[69] - (1e-5 + 0.9 * 2e-5)).abs() < 1e-12, "{}", nox[69]);
        assert_eq!(quiet.column("p_2"), t.column("p_2"));
        let nm = NoiseModel::default();
        assert_eq!(
            nm.perturb_transient(&t, 0.01, 5),
            nm.perturb_transient(&t, 0.01, 5)
        );
    }
}
