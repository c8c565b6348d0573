//! Engine parameters as data: a user can supply a third engine as JSON (serde, unknown fields
//! refused). The two built-in engines are the thesis's Table 3.1 engines; the light-duty set is
//! docs/research/mvem-anchors.md 4.1 (prototype-checked there), the heavy-duty set its scaled variant.

use serde::{Deserialize, Serialize};

use super::actuator::ActuatorParams;
use super::ad::Real;
use super::compressor::CompressorParams;
use super::cylinder::CylinderParams;
use super::exhaust::ExhaustParams;
use super::heat_exchanger::HeatExchanger;
use super::maps::{Curve, Map2};
use super::rail::RailParams;
use super::receiver::{GasProps, ReceiverParams};
use super::restriction::Incompressible;
use super::torque::TorqueParams;
use super::turbine::TurbineParams;
use crate::spec::SpecError;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GasParams {
    /// Ambient pressure [Pa] and temperature [K].
    pub p_amb: f64,
    pub t_amb: f64,
    /// Air: gas constant [J/kg/K], c_p [J/kg/K], kappa [-] (also used for the intake mixture).
    pub r_air: f64,
    pub cp_air: f64,
    pub kappa_air: f64,
    /// Exhaust: gas constant [J/kg/K], kappa [-]; c_p = kappa R / (kappa - 1).
    pub r_exh: f64,
    pub kappa_exh: f64,
}

impl GasParams {
    pub fn cp_exh(&self) -> f64 {
        self.kappa_exh * self.r_exh / (self.kappa_exh - 1.0)
    }
    pub fn air(&self) -> GasProps {
        GasProps {
            kappa: self.kappa_air,
            r: self.r_air,
        }
    }
    pub fn exhaust(&self) -> GasProps {
        GasProps {
            kappa: self.kappa_exh,
            r: self.r_exh,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuelParams {
    /// Lower heating value H_l [J/kg] and stoichiometric air/fuel ratio sigma_0 [-].
    pub h_l: f64,
    pub sigma0: f64,
}

/// Throttle and EGR valve: compressible restrictions (B.4-B.7) with A_eff(u) (B.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveParams {
    /// Effective area when fully open c_d A_max [m^2].
    pub cd_area: f64,
    /// Share of the area left when closed (leakage) [-].
    pub leak: f64,
    /// Threshold pressure ratio Pi_tr of (B.7) [-].
    pub pi_tr: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Receivers {
    /// Compressor outlet to throttle (charge-air pipes and intercooler).
    pub boost: ReceiverParams,
    /// Intake manifold (after throttle, EGR mixing point).
    pub intake: ReceiverParams,
    /// Exhaust manifold.
    pub exhaust: ReceiverParams,
    /// After the turbine (oxidation catalyst, particulate filter).
    pub after_turbine: ReceiverParams,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurboParams {
    /// Inertia Theta [kg m^2], damping k_Theta [N m s/rad] (B.42).
    pub inertia: f64,
    pub damping: f64,
    /// Speed below which the power balance divides by this floor instead [rad/s].
    pub w_floor: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuators {
    pub egr: ActuatorParams,
    pub vtg: ActuatorParams,
    pub throttle: ActuatorParams,
    /// Delivery control valve and pressure control valve of the rail.
    pub dcv: ActuatorParams,
    pub pcv: ActuatorParams,
}

/// The estimate of the 50 % burn point used when no combustion model is attached:
/// phi_b50 = u_soi + 6 n tau_id + share_50 dphi_c, with the combustion duration
/// dphi_c = dphi_ref (m_f/m_ref)^0.5 (p_ref/p_f)^0.25 (n/n_ref)^0.3 (mvem-anchors 6.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BurnEstimate {
    /// Ignition delay [s].
    pub tau_id: f64,
    /// Reference duration [deg CA] at m_ref [kg/cyl], p_ref [Pa], n_ref [rpm].
    pub dphi_ref: f64,
    pub m_ref: f64,
    pub p_ref: f64,
    pub n_ref: f64,
    /// Fraction of the duration from start of combustion to the 50 % point [-].
    pub share_50: f64,
}

impl BurnEstimate {
    /// phi_b50 [deg CA aTDC].
    pub fn phi_b50<T: Real>(&self, u_soi: T, n: f64, m_f_cyc: T, p_f: T) -> T {
        let d = (m_f_cyc.max(1e-7) / self.m_ref).sqrt()
            * self.dphi_ref
            * p_f.max(1e7).rdiv(self.p_ref).powf(0.25)
            * (n.max(100.0) / self.n_ref).powf(0.3);
        u_soi + 6.0 * n * self.tau_id + d * self.share_50
    }
}

/// The series ECU's calibration: maps over speed [rpm] and load = m_f / m_f,full(n) [-].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EcuParams {
    /// Full-load fuel per cylinder and cycle [kg] over speed [rpm].
    pub full_load: Curve,
    /// Smoke limiter: minimum air/fuel ratio [-] (fuel <= fresh air / (sigma_0 lambda_min)).
    pub lambda_min: f64,
    /// Boost pressure set point [Pa] and EGR rate set point [-].
    pub boost: Map2,
    pub egr_rate: Map2,
    /// Feed-forward actuator positions [-].
    pub vtg: Map2,
    pub egr: Map2,
    /// Start of injection [deg CA aTDC] and rail pressure set point [Pa].
    pub soi: Map2,
    pub rail: Map2,
    /// PI gains on boost through the VTG [1/Pa, 1/(Pa s)] and on EGR rate through the valve [-, 1/s].
    pub boost_pi: [f64; 2],
    pub egr_pi: [f64; 2],
}

/// Everything that defines one engine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineParams {
    pub name: String,
    /// Rated torque [N m] and power [W] (for reporting and load scaling).
    pub rated_torque: f64,
    pub rated_power: f64,
    /// Speed range of the engine [rpm].
    pub n_min: f64,
    pub n_max: f64,
    /// Moment of inertia of the drivetrain Theta of (7.52) [kg m^2].
    pub inertia: f64,
    pub gas: GasParams,
    pub fuel: FuelParams,
    pub cylinder: CylinderParams,
    pub torque: TorqueParams,
    pub exhaust: ExhaustParams,
    pub compressor: CompressorParams,
    pub turbine: TurbineParams,
    pub turbo: TurboParams,
    pub intercooler: HeatExchanger,
    pub egr_cooler: HeatExchanger,
    pub throttle: ValveParams,
    pub egr_valve: ValveParams,
    pub tailpipe: Incompressible,
    pub receivers: Receivers,
    pub actuators: Actuators,
    pub rail: RailParams,
    pub burn: BurnEstimate,
    pub ecu: EcuParams,
}

fn grid(speeds: &[f64], loads: &[f64], f: impl Fn(f64, f64) -> f64) -> Map2 {
    Map2 {
        speeds: speeds.to_vec(),
        loads: loads.to_vec(),
        values: speeds
            .iter()
            .map(|&n| loads.iter().map(|&l| f(n, l)).collect())
            .collect(),
    }
}

impl EngineParams {
    /// The light-duty 3.0 l V6 with VTG and EGR (440 N m, 140 kW): docs/research/mvem-anchors.md 4.1.
    pub fn light_duty() -> Self {
        let stroke = 0.092;
        let s_pi = stroke / std::f64::consts::PI; // c_m = w_e S / pi
        let speeds = [1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0];
        let loads = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
        let full_boost = Curve {
            x: vec![1000.0, 1500.0, 2250.0, 3000.0, 4000.0],
            y: vec![1.55e5, 2.1e5, 2.35e5, 2.4e5, 2.35e5],
        };
        EngineParams {
            name: "light-duty 3.0 l V6 (VTG, EGR)".into(),
            rated_torque: 440.0,
            rated_power: 140e3,
            n_min: 800.0,
            n_max: 4200.0,
            inertia: 0.25,
            gas: GasParams {
                p_amb: 1.0e5,
                t_amb: 298.0,
                r_air: 287.0,
                cp_air: 1011.0,
                kappa_air: 1.396,
                r_exh: 286.0,
                kappa_exh: 1.33,
            },
            fuel: FuelParams {
                h_l: 42.9e6,
                sigma0: 14.5,
            },
            cylinder: CylinderParams {
                displacement: 2.987e-3,
                cylinders: 6,
                stroke,
                compression_ratio: 17.0,
                k_lambda: [0.90, 0.010, -8.0e-4],
                kappa_vol: 1.35,
                delays_deg: [213.0, 255.0, 251.0],
            },
            torque: TorqueParams {
                e_opt: 0.446,
                k_omega: 3.0e-4 * s_pi * s_pi,
                w_opt: 0.0,
                k_lambda: [0.15, 5.5],
                k_xi: 8e-4,
                phi_b50_opt: 9.0,
                k_fp: 0.02,
                p_fp: [6e7, 22.0],
                k_bg: [0.05, 1e-3],
                k_fr: [0.0025e5 * s_pi * s_pi, 0.02e5 * s_pi, 0.45e5, 0.0],
                k_g: 0.0,
                eta_hpp: 0.85,
            },
            exhaust: ExhaustParams {
                k_theta: [0.655, 0.138],
                lag: [2.0, 0.05],
                manifold_ha: 20.0,
                manifold_t_wall: 360.0,
            },
            compressor: CompressorParams {
                r_head: 0.020,
                r_flow: 0.028,
                k: [[0.1829, 0.4879], [-1.5264, -0.921], [0.1773, 0.1978]],
                mu_max: 0.30,
                eta_opt: 0.74,
                mu_opt: 0.1349,
                pi_opt: 2.18,
                k_eta: [12.878, -2.64, -2.64, 0.582],
                eta_min: 0.3,
                w_min: 3000.0,
                w_tol: 750.0,
                p_ref: 1.0e5,
                t_ref: 298.0,
            },
            turbine: TurbineParams {
                r_t: 0.0235,
                ct: [1.2e-4, 3.4e-4],
                kt: [1.6, 0.4],
                eta_max: [0.62, 0.15, 0.55],
                bsr_opt: 0.65,
                eta_min: 0.05,
                x_lin: 0.02,
            },
            turbo: TurboParams {
                inertia: 2.5e-5,
                damping: 0.0,
                w_floor: 500.0,
            },
            intercooler: HeatExchanger {
                k1: -1.35,
                k2: -0.2,
                t_wall: 318.0,
            },
            egr_cooler: HeatExchanger {
                k1: -0.89,
                k2: -0.2,
                t_wall: 363.0,
            },
            throttle: ValveParams {
                cd_area: 1.3e-3,
                leak: 0.01,
                pi_tr: 0.98,
            },
            egr_valve: ValveParams {
                cd_area: 2.0e-4,
                leak: 0.0,
                pi_tr: 0.95,
            },
            tailpipe: Incompressible {
                cd_area: 1.6e-3,
                dp_lin: 200.0,
            },
            receivers: Receivers {
                boost: ReceiverParams {
                    volume: 4.0e-3,
                    pipe_fraction: 0.0,
                },
                intake: ReceiverParams {
                    volume: 2.5e-3,
                    pipe_fraction: 0.5,
                },
                exhaust: ReceiverParams {
                    volume: 1.5e-3,
                    pipe_fraction: 0.3,
                },
                after_turbine: ReceiverParams {
                    volume: 6.0e-3,
                    pipe_fraction: 0.0,
                },
            },
            actuators: Actuators {
                egr: ActuatorParams {
                    tau: 0.15,
                    delay: 0.05,
                },
                vtg: ActuatorParams {
                    tau: 0.08,
                    delay: 0.05,
                },
                throttle: ActuatorParams {
                    tau: 0.15,
                    delay: 0.05,
                },
                dcv: ActuatorParams {
                    tau: 0.05,
                    delay: 0.04,
                },
                pcv: ActuatorParams {
                    tau: 0.01,
                    delay: 0.01,
                },
            },
            rail: RailParams {
                volume: 2.5e-5,
                rho_f: 830.0,
                v_hpp: 1.6e-6,
                eta_hpp: 0.85,
                pcv_area: 5e-8,
                c_leak: 1e-14,
                kp: 3e-9,
                ki: 6e-9,
                kp_pcv: 5e-9,
            },
            burn: BurnEstimate {
                tau_id: 4.5e-4,
                dphi_ref: 45.0,
                m_ref: 30e-6,
                p_ref: 1.2e8,
                n_ref: 2000.0,
                share_50: 0.22,
            },
            ecu: EcuParams {
                full_load: Curve {
                    x: vec![800.0, 1000.0, 1500.0, 2250.0, 3000.0, 4000.0, 4200.0],
                    y: vec![24e-6, 29.8e-6, 47.2e-6, 52.9e-6, 52.7e-6, 46.3e-6, 44e-6],
                },
                lambda_min: 1.25,
                boost: grid(&speeds, &loads, |n, l| {
                    1.0e5 + (full_boost.eval(n) - 1.0e5) * l.powf(1.5)
                }),
                egr_rate: grid(&speeds, &loads, |n, l| {
                    0.32 * (1.0 - l).max(0.0).powf(1.7) * ((4000.0 - n) / 1500.0).clamp(0.0, 1.0)
                }),
                // Feed-forward positions: the steady PI outputs over this grid with these very
                // tables ([`Ecu::feedforward_tables`](super::ecu::Ecu::feedforward_tables);
                // `cargo run -p calib-worker --example feedforward_tables` regenerates them, a
                // test keeps them within 0.002 of the current model).
                vtg: Map2 {
                    speeds: speeds.to_vec(),
                    loads: loads.to_vec(),
                    values: vec![
                        vec![0.983, 0.228, 0.098, 0.091, 0.092, 0.084],
                        vec![0.974, 0.323, 0.298, 0.317, 0.339, 0.297],
                        vec![0.976, 0.514, 0.513, 0.586, 0.576, 0.532],
                        vec![0.981, 0.686, 0.705, 0.762, 0.771, 0.726],
                        vec![0.989, 0.896, 0.898, 0.919, 0.909, 0.866],
                        vec![0.998, 1.0, 1.0, 1.0, 0.996, 0.938],
                        vec![0.965, 1.0, 1.0, 1.0, 1.0, 0.97],
                    ],
                },
                egr: Map2 {
                    speeds: speeds.to_vec(),
                    loads: loads.to_vec(),
                    values: vec![
                        vec![1.0, 0.369, 0.181, 0.098, 0.034, 0.0],
                        vec![1.0, 0.481, 0.411, 0.889, 0.819, 0.0],
                        vec![1.0, 0.638, 0.724, 1.0, 0.867, 0.0],
                        vec![1.0, 0.756, 0.798, 1.0, 0.886, 0.0],
                        vec![0.605, 0.509, 0.418, 0.294, 0.104, 0.0],
                        vec![0.275, 0.236, 0.175, 0.1, 0.032, 0.0],
                        vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    ],
                },
                soi: grid(&speeds, &loads, |n, l| {
                    2.0 - 5.0 * l - 12.0 * (n - 1000.0) / 3000.0
                }),
                rail: grid(&speeds, &loads, |n, l| {
                    (4.0e7 + 1.1e8 * l + 3.0e7 * (n - 1000.0) / 3000.0).min(1.6e8)
                }),
                boost_pi: [2.0e-6, 6.0e-6],
                egr_pi: [0.8, 4.0],
            },
        }
    }

    /// The heavy-duty 6.5 l six-cylinder (950 N m, 194 kW; thesis Table 3.1), after the note of
    /// mvem-anchors 4.1: the light-duty gas path scaled by the displacement ratio s = 2.16 (volumes,
    /// valve and turbine areas, flows), wheels by sqrt(s) at equal tip speeds (so the
    /// non-dimensional maps stay), turbocharger inertia by sqrt(s)^5, the mean-piston-speed laws
    /// (volumetric efficiency, friction, e_omega) re-expressed for the 124 mm stroke, and its own
    /// full-load curve, boost and EGR set points (Table 3.2: boost to 3 bar, EGR 0-25 %, rail
    /// 500-1600 bar, SOI down to -20 deg CA aTDC). The thesis engine has a twin-scroll turbine;
    /// its geometry is represented by the same VTG law (an assumption; no twin-scroll data).
    pub fn heavy_duty() -> Self {
        let ld = Self::light_duty();
        let s = 6.44e-3 / ld.cylinder.displacement;
        let r = s.sqrt();
        let stroke = 0.124;
        let s_pi = stroke / std::f64::consts::PI;
        let mut p = ld.clone();
        p.name = "heavy-duty 6.5 l six-cylinder (EGR, twin-scroll turbine)".into();
        p.rated_torque = 950.0;
        p.rated_power = 194e3;
        p.n_min = 600.0;
        p.n_max = 2500.0;
        p.inertia = 1.5;
        p.cylinder.displacement = 6.44e-3;
        p.cylinder.stroke = stroke;
        p.cylinder.compression_ratio = 17.2;
        p.torque.e_opt = 0.455;
        p.torque.k_omega = 3.0e-4 * s_pi * s_pi;
        p.torque.k_fr = [0.0025e5 * s_pi * s_pi, 0.02e5 * s_pi, 0.45e5, 0.0];
        p.exhaust.manifold_ha *= s.powf(2.0 / 3.0);
        let c = &mut p.compressor;
        c.r_head *= r;
        c.r_flow *= r;
        c.mu_max *= s;
        c.mu_opt *= s;
        c.k_eta = [
            c.k_eta[0] / (s * s),
            c.k_eta[1] / s,
            c.k_eta[2] / s,
            c.k_eta[3],
        ];
        c.w_min /= r;
        c.w_tol /= r;
        p.turbine.r_t *= r;
        p.turbine.ct = [p.turbine.ct[0] * s, p.turbine.ct[1] * s];
        p.turbo.inertia *= r.powi(5);
        p.turbo.w_floor /= r;
        p.intercooler.k1 *= s.powf(0.2);
        p.egr_cooler.k1 *= s.powf(0.2);
        p.throttle.cd_area *= s;
        p.egr_valve.cd_area *= s;
        p.tailpipe.cd_area *= s;
        for rc in [
            &mut p.receivers.boost,
            &mut p.receivers.intake,
            &mut p.receivers.exhaust,
            &mut p.receivers.after_turbine,
        ] {
            rc.volume *= s;
        }
        p.rail.volume *= 1.5;
        p.rail.v_hpp *= s;
        p.rail.pcv_area *= s;
        p.burn.m_ref *= s;
        p.burn.n_ref *= 0.092 / stroke;
        let speeds = [600.0, 800.0, 1000.0, 1200.0, 1500.0, 1800.0, 2100.0, 2500.0];
        let loads = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
        let full_boost = Curve {
            x: vec![600.0, 800.0, 1000.0, 1200.0, 1600.0, 2000.0, 2500.0],
            y: vec![1.3e5, 1.6e5, 2.1e5, 2.5e5, 2.7e5, 2.7e5, 2.6e5],
        };
        p.ecu = EcuParams {
            full_load: Curve {
                x: vec![600.0, 800.0, 1000.0, 1200.0, 1600.0, 2000.0, 2200.0, 2500.0],
                y: vec![60e-6, 78e-6, 97e-6, 113e-6, 115e-6, 110e-6, 104e-6, 93e-6],
            },
            lambda_min: 1.25,
            boost: grid(&speeds, &loads, |n, l| {
                1.0e5 + (full_boost.eval(n) - 1.0e5) * l.powf(1.5)
            }),
            egr_rate: grid(&speeds, &loads, |n, l| {
                0.25 * (1.0 - l).max(0.0).powf(1.7) * ((2400.0 - n) / 900.0).clamp(0.0, 1.0)
            }),
            // Feed-forward positions: the steady PI outputs over this grid with these very
            // tables (as the light-duty engine's; regenerated by `--example feedforward_tables`).
            vtg: Map2 {
                speeds: speeds.to_vec(),
                loads: loads.to_vec(),
                values: vec![
                    vec![0.998, 0.922, 0.714, 0.0, 0.0, 0.0],
                    vec![0.993, 0.757, 0.003, 0.031, 0.037, 0.024],
                    vec![0.988, 0.164, 0.076, 0.066, 0.048, 0.001],
                    vec![0.984, 0.164, 0.154, 0.128, 0.086, 0.0],
                    vec![0.978, 0.282, 0.265, 0.248, 0.201, 0.1],
                    vec![0.977, 0.445, 0.4, 0.38, 0.33, 0.234],
                    vec![0.977, 0.598, 0.53, 0.501, 0.45, 0.364],
                    vec![0.984, 0.739, 0.647, 0.603, 0.547, 0.467],
                ],
            },
            egr: Map2 {
                speeds: speeds.to_vec(),
                loads: loads.to_vec(),
                values: vec![
                    vec![1.0, 0.714, 0.312, 0.044, 0.019, 0.0],
                    vec![1.0, 0.508, 0.095, 0.078, 0.04, 0.0],
                    vec![1.0, 0.234, 0.171, 0.091, 0.024, 0.0],
                    vec![0.929, 0.256, 0.262, 0.115, 0.024, 0.0],
                    vec![0.806, 0.339, 0.33, 0.176, 0.033, 0.0],
                    vec![0.437, 0.271, 0.238, 0.163, 0.031, 0.0],
                    vec![0.196, 0.145, 0.118, 0.079, 0.019, 0.0],
                    vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                ],
            },
            soi: grid(&speeds, &loads, |n, l| {
                1.0 - 6.0 * l - 8.0 * (n - 600.0) / 1900.0
            }),
            rail: grid(&speeds, &loads, |n, l| {
                (5.0e7 + 0.9e8 * l + 2.0e7 * (n - 600.0) / 1900.0).min(1.6e8)
            }),
            boost_pi: ld.ecu.boost_pi,
            egr_pi: ld.ecu.egr_pi,
        };
        p
    }

    /// Range checks; `prefix` is the field path of the object (e.g. `params.engine`).
    pub fn validate(&self, prefix: &str) -> Result<(), SpecError> {
        let at = |f: &str| format!("{prefix}.{f}");
        let pos = |v: f64, f: &str| -> Result<(), SpecError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SpecError::new(at(f), format!("must be positive, got {v}")))
            }
        };
        let unit = |v: f64, f: &str| -> Result<(), SpecError> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(SpecError::new(at(f), format!("must be in [0, 1], got {v}")))
            }
        };
        pos(self.gas.p_amb, "gas.p_amb")?;
        pos(self.gas.t_amb, "gas.t_amb")?;
        pos(self.gas.r_air, "gas.r_air")?;
        pos(self.gas.cp_air, "gas.cp_air")?;
        pos(self.gas.r_exh, "gas.r_exh")?;
        for (k, f) in [
            (self.gas.kappa_air, "gas.kappa_air"),
            (self.gas.kappa_exh, "gas.kappa_exh"),
        ] {
            if !(k > 1.0 && k < 2.0) {
                return Err(SpecError::new(
                    at(f),
                    format!("must be between 1 and 2, got {k}"),
                ));
            }
        }
        pos(self.fuel.h_l, "fuel.h_l")?;
        pos(self.fuel.sigma0, "fuel.sigma0")?;
        let c = &self.cylinder;
        pos(c.displacement, "cylinder.displacement")?;
        pos(c.stroke, "cylinder.stroke")?;
        if c.cylinders == 0 || c.cylinders > 32 {
            return Err(SpecError::new(at("cylinder.cylinders"), "must be 1..=32"));
        }
        if !(c.compression_ratio > 2.0 && c.compression_ratio < 40.0) {
            return Err(SpecError::new(
                at("cylinder.compression_ratio"),
                "must be between 2 and 40",
            ));
        }
        for (i, d) in c.delays_deg.iter().enumerate() {
            if !(*d >= 0.0 && *d <= 1440.0) {
                return Err(SpecError::new(
                    at(&format!("cylinder.delays_deg[{i}]")),
                    "must be in [0, 1440] deg CA",
                ));
            }
        }
        if !(self.n_min > 0.0 && self.n_max > self.n_min) {
            return Err(SpecError::new(at("n_max"), "need 0 < n_min < n_max"));
        }
        for (r, f) in [
            (&self.receivers.boost, "receivers.boost"),
            (&self.receivers.intake, "receivers.intake"),
            (&self.receivers.exhaust, "receivers.exhaust"),
            (&self.receivers.after_turbine, "receivers.after_turbine"),
        ] {
            pos(r.volume, &format!("{f}.volume"))?;
            if !(0.0..0.95).contains(&r.pipe_fraction) {
                return Err(SpecError::new(
                    at(&format!("{f}.pipe_fraction")),
                    "must be in [0, 0.95)",
                ));
            }
        }
        pos(self.compressor.r_head, "compressor.r_head")?;
        pos(self.compressor.r_flow, "compressor.r_flow")?;
        pos(self.compressor.mu_max, "compressor.mu_max")?;
        pos(self.compressor.t_ref, "compressor.t_ref")?;
        pos(self.compressor.p_ref, "compressor.p_ref")?;
        pos(self.compressor.w_tol, "compressor.w_tol")?;
        unit(self.compressor.eta_opt, "compressor.eta_opt")?;
        pos(self.compressor.eta_min, "compressor.eta_min")?;
        pos(self.turbine.r_t, "turbine.r_t")?;
        pos(self.turbine.bsr_opt, "turbine.bsr_opt")?;
        pos(self.turbine.eta_min, "turbine.eta_min")?;
        pos(self.turbine.x_lin, "turbine.x_lin")?;
        pos(self.turbine.ct[0], "turbine.ct[0]")?;
        pos(self.turbo.inertia, "turbo.inertia")?;
        pos(self.turbo.w_floor, "turbo.w_floor")?;
        for (v, f) in [(&self.throttle, "throttle"), (&self.egr_valve, "egr_valve")] {
            pos(v.cd_area, &format!("{f}.cd_area"))?;
            unit(v.leak, &format!("{f}.leak"))?;
            if !(v.pi_tr > 0.5 && v.pi_tr < 1.0) {
                return Err(SpecError::new(
                    at(&format!("{f}.pi_tr")),
                    "must be between 0.5 and 1",
                ));
            }
        }
        pos(self.tailpipe.cd_area, "tailpipe.cd_area")?;
        pos(self.tailpipe.dp_lin, "tailpipe.dp_lin")?;
        for (a, f) in [
            (&self.actuators.egr, "egr"),
            (&self.actuators.vtg, "vtg"),
            (&self.actuators.throttle, "throttle"),
            (&self.actuators.dcv, "dcv"),
            (&self.actuators.pcv, "pcv"),
        ] {
            if !(a.tau > 0.0 && a.tau < 10.0 && a.delay >= 0.0 && a.delay < 1.0) {
                return Err(SpecError::new(
                    at(&format!("actuators.{f}")),
                    "needs 0 < tau < 10 s and 0 <= delay < 1 s",
                ));
            }
        }
        pos(self.rail.volume, "rail.volume")?;
        pos(self.rail.rho_f, "rail.rho_f")?;
        pos(self.rail.v_hpp, "rail.v_hpp")?;
        pos(self.rail.eta_hpp, "rail.eta_hpp")?;
        pos(self.torque.eta_hpp, "torque.eta_hpp")?;
        unit(self.torque.e_opt, "torque.e_opt")?;
        if !(self.exhaust.lag[0] >= 0.0 && self.exhaust.lag[1] >= 0.0) {
            return Err(SpecError::new(at("exhaust.lag"), "must be non-negative"));
        }
        let e = &self.ecu;
        e.full_load.validate(&at("ecu.full_load"))?;
        if let Some(i) = e.full_load.y.iter().position(|v| v.is_nan() || *v <= 0.0) {
            return Err(SpecError::new(
                at(&format!("ecu.full_load.y[{i}]")),
                "must be positive",
            ));
        }
        if !(e.lambda_min >= 1.0 && e.lambda_min < 5.0) {
            return Err(SpecError::new(
                at("ecu.lambda_min"),
                "must be between 1 and 5",
            ));
        }
        for (m, f) in [
            (&e.boost, "boost"),
            (&e.egr_rate, "egr_rate"),
            (&e.vtg, "vtg"),
            (&e.egr, "egr"),
            (&e.soi, "soi"),
            (&e.rail, "rail"),
        ] {
            m.validate(&at(&format!("ecu.{f}")))?;
        }
        Ok(())
    }

    /// The engine metadata (docs/data-format.md) of these parameters.
    pub fn meta(&self) -> crate::meta::EngineMeta {
        crate::meta::EngineMeta {
            name: self.name.clone(),
            displacement: self.cylinder.displacement,
            stroke: self.cylinder.stroke,
            cylinders: self.cylinder.cylinders,
            compression_ratio: self.cylinder.compression_ratio,
            lower_heating_value: self.fuel.h_l,
            stoich_afr: self.fuel.sigma0,
        }
    }

    /// A built-in engine by its API name.
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "light_duty" => Some(Self::light_duty()),
            "heavy_duty" => Some(Self::heavy_duty()),
            _ => None,
        }
    }

    /// Names accepted by [`EngineParams::builtin`].
    pub const BUILTIN: &'static [&'static str] = &["light_duty", "heavy_duty"];
}

/// The built-in engines' metadata (what an upload naming `engine=light_duty` gets): the model
/// parameters' own ([`EngineParams::meta`]), one source for the name, the geometry and the fuel
/// (H_l 42.9 MJ/kg, against the data format's default of 42.8 for an engine it does not know),
/// so uploaded and bench data of one engine get the same p_mf (5.2) and a model fitted on one
/// is accepted on the other.
impl crate::meta::EngineMeta {
    /// The light-duty 3.0 l six-cylinder of thesis Table 3.1 (bore x stroke 83.0 x 92.0 mm
    /// as the Mercedes OM642 it matches, docs/research/mvem-anchors.md 1; r_c 17 assumed there, 4.1).
    pub fn light_duty() -> Self {
        EngineParams::light_duty().meta()
    }

    /// The heavy-duty 6.5 l six-cylinder of thesis Table 3.1 (stroke 124 mm assumed: a
    /// 105 x 124 mm six gives 6.44 l; r_c 17.2 as the 6.7 l genset of docs/research/mvem-anchors.md 4.3).
    pub fn heavy_duty() -> Self {
        EngineParams::heavy_duty().meta()
    }

    /// A built-in engine by its API name ([`Self::BUILTIN`]).
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "light_duty" => Some(Self::light_duty()),
            "heavy_duty" => Some(Self::heavy_duty()),
            _ => None,
        }
    }

    /// Names accepted by [`crate::meta::EngineMeta::builtin`]: the model's built-in engines.
    pub const BUILTIN: &'static [&'static str] = EngineParams::BUILTIN;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_engines_validate() {
        for n in EngineParams::BUILTIN {
            EngineParams::builtin(n)
                .unwrap()
                .validate("params.engine")
                .unwrap();
        }
    }

    #[test]
    fn bad_parameters_are_refused_with_their_path() {
        let mut e = EngineParams::light_duty();
        e.receivers.intake.volume = -1.0;
        assert_eq!(
            e.validate("params.engine").unwrap_err().field,
            "params.engine.receivers.intake.volume"
        );
        let mut e = EngineParams::light_duty();
        e.gas.kappa_exh = 0.9;
        assert_eq!(e.validate("p").unwrap_err().field, "p.gas.kappa_exh");
        let mut e = EngineParams::light_duty();
        e.ecu.full_load.x[2] = 0.0;
        assert_eq!(e.validate("p").unwrap_err().field, "p.ecu.full_load.x[2]");
        let mut e = EngineParams::light_duty();
        e.actuators.vtg.tau = 0.0;
        assert_eq!(e.validate("p").unwrap_err().field, "p.actuators.vtg");
    }
}
