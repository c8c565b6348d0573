//! Tests of the assembled engine: balances, rated torque, stability over the input box,
//! integrator accuracy, determinism and smoothness, and the ECU's load step.

use super::ecu::Ecu;
use super::engine::{Command, Engine, Fuel, Method, Sample, Settings};
use super::exhaust::cp_mix;
use super::params::EngineParams;
use crate::rng::Rng;

fn flow_cmd(n: f64, mf_cyc: f64, u_vtg: f64, u_egr: f64) -> Command {
    Command {
        n,
        dn_dt: 0.0,
        u_vtg,
        u_egr,
        u_thr: 1.0,
        p_f_des: 1.2e8,
        u_soi: -4.0,
        fuel: Fuel::Flow(mf_cyc * 6.0 * n / 120.0),
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-12)
}

#[test]
fn steady_state_conserves_mass_and_energy() {
    let p = EngineParams::light_duty();
    let g = p.gas.clone();
    let (cpa, cpe) = (g.cp_air, g.cp_exh());
    let cpa = g.kappa_air * g.r_air / (g.kappa_air - 1.0) + 0.0 * cpa;
    for (n, mf, vtg, egr) in [
        (2250.0, 20e-6, 0.5, 0.5),
        (3000.0, 45e-6, 0.8, 0.1),
        (1500.0, 10e-6, 0.4, 0.8),
    ] {
        let c = flow_cmd(n, mf, vtg, egr);
        let mut e = Engine::new(p.clone(), Settings::default(), &c);
        e.settle(&c, 25.0);
        let f = e.current_flows(n);
        let s = e.step(&c);
        // mass: every receiver passes what it takes in (0.1 %)
        assert!(
            rel(f.m_thr, f.m_c) < 1e-3,
            "boost receiver {} {}",
            f.m_thr,
            f.m_c
        );
        assert!(rel(f.m_thr + f.m_egr, f.m_ei) < 1e-3, "intake receiver");
        assert!(
            rel(f.m_t + f.m_egr, f.m_ei + s.m_f) < 1e-3,
            "exhaust receiver"
        );
        assert!(rel(f.m_tail, f.m_t) < 1e-3, "after-turbine receiver");
        assert!(
            rel(f.m_tail, f.m_c + s.m_f) < 1e-3,
            "engine: air + fuel in = exhaust out"
        );
        // burnt gas: exhaust carries the intake's plus the combustion products
        let want = (s.x_2 * f.m_ei + (1.0 + p.fuel.sigma0) * s.m_f) / (f.m_ei + s.m_f);
        assert!((s.x_3 - want).abs() < 1e-3, "burnt gas {} vs {want}", s.x_3);
        // energy: enthalpy in = enthalpy out (+ heat) for every receiver, and the shaft (0.1 %)
        assert!(rel(f.m_thr * cpa * s.temp_21, f.m_c * cpa * f.t_ic) < 1e-3);
        let h2_in = f.m_thr * cpa * s.temp_21 + f.m_egr * cpa * f.t_egr;
        assert!(rel(f.m_ei * cpa * s.temp_2, h2_in) < 1e-3, "intake energy");
        let h3_in = (f.m_ei + s.m_f) * cpe * s.temp_eo + f.q_manifold;
        assert!(
            rel((f.m_t + f.m_egr) * cpe * s.temp_3, h3_in) < 1e-3,
            "exhaust energy"
        );
        assert!(rel(f.m_tail * cpe * s.temp_4, f.m_t * cpe * f.t_t) < 1e-3);
        assert!(
            rel(f.power_t, f.power_c) < 1e-3,
            "turbocharger {} {}",
            f.power_t,
            f.power_c
        );
        // the cylinder's enthalpy balance (7.41) with c_p linear in T
        let lhs = cp_mix(s.x_3, s.temp_eo) * (f.m_ei + s.m_f) * s.temp_eo;
        let k = p.exhaust.k_theta[0] + p.exhaust.k_theta[1] / s.lambda;
        let e_tot = (s.torque * 4.0 * std::f64::consts::PI / p.cylinder.displacement
            + p.torque.p_m0(
                n * std::f64::consts::PI / 30.0,
                0.0,
                s.p_2,
                s.p_3,
                s.m_f,
                s.p_f,
                p.rail.rho_f,
                p.cylinder.displacement,
            ))
            / super::torque::p_mf(
                p.fuel.h_l,
                s.m_f,
                p.cylinder.displacement,
                n * std::f64::consts::PI / 30.0,
            );
        let e_comb = p.torque.e_combustion(s.lambda);
        let rhs = cp_mix(s.x_2, s.temp_2) * (f.m_ei + s.m_f) * s.temp_2
            + k * (e_comb - e_tot) * p.fuel.h_l * s.m_f;
        assert!(rel(lhs, rhs) < 1e-3, "cylinder energy {lhs} {rhs}");
    }
}

#[test]
fn heavy_duty_full_load_matches_its_rated_curve_and_stays_physical() {
    // 950 N m between 1200 and 1600 rpm, 194 kW (842 N m) at 2200 rpm (thesis Table 3.1)
    let p = EngineParams::heavy_duty();
    for (n, rated) in [
        (1000.0, 820.0),
        (1200.0, 950.0),
        (1600.0, 950.0),
        (2000.0, 900.0),
        (2200.0, 842.0),
    ] {
        let (_, _, s) = Ecu::steady(&p, Settings::default(), n, 2000.0);
        check_physical(&s, "heavy duty");
        assert!(
            rel(s.torque, rated) < 0.05,
            "{n} rpm: {} N m vs {rated}",
            s.torque
        );
        assert!(s.lambda > 1.2 && s.p_2 < 3.05e5, "{n}: {s:?}");
    }
    let (_, _, s) = Ecu::steady(&p, Settings::default(), 2200.0, 2000.0);
    let power = s.torque * 2200.0 * std::f64::consts::PI / 30.0;
    assert!(rel(power, 194e3) < 0.05, "rated power {power}");
}

#[test]
fn full_load_torque_is_within_five_percent_of_the_rated_curve() {
    let p = EngineParams::light_duty();
    for (n, rated) in [
        (1000.0, 250.0),
        (1500.0, 400.0),
        (2250.0, 440.0),
        (3000.0, 420.0),
        (4000.0, 334.0),
    ] {
        let (_, _, s) = Ecu::steady(&p, Settings::default(), n, 1000.0);
        assert!(
            rel(s.torque, rated) < 0.05,
            "{n} rpm: {} N m vs {rated}",
            s.torque
        );
        assert!(
            s.lambda > 1.2 && s.p_2 < 2.55e5 && s.temp_3 < 1050.0,
            "{n}: {s:?}"
        );
        let bsfc = s.m_f * 3.6e9 / (s.torque * n * std::f64::consts::PI / 30.0);
        assert!((195.0..250.0).contains(&bsfc), "{n}: bsfc {bsfc}");
    }
}

fn check_physical(s: &Sample, what: &str) {
    let all = [
        s.torque, s.p_21, s.p_2, s.p_3, s.p_4, s.temp_2, s.temp_3, s.temp_eo, s.x_2, s.x_3,
        s.lambda, s.w_tc, s.m_air, s.m_egr, s.m_t, s.p_f, s.m_f,
    ];
    assert!(
        all.iter().all(|v| v.is_finite()),
        "{what}: not finite {s:?}"
    );
    for p in [s.p_21, s.p_2, s.p_3, s.p_4] {
        assert!(p > 0.05e5 && p < 8e5, "{what}: pressure {p} {s:?}");
    }
    for t in [s.temp_21, s.temp_2, s.temp_3, s.temp_4, s.temp_eo] {
        assert!(t > 250.0 && t < 1600.0, "{what}: temperature {t} {s:?}");
    }
    assert!(
        (0.0..=1.0).contains(&s.x_2) && (0.0..=1.0).contains(&s.x_3),
        "{what}: {s:?}"
    );
    assert!(
        s.m_air >= 0.0 && s.m_egr >= 0.0 && s.m_t >= 0.0 && s.m_ei >= 0.0,
        "{what}: {s:?}"
    );
    assert!(
        s.w_tc >= 0.0 && s.w_tc < 3.0e4 && s.p_f > 1e6 && s.p_f < 2.5e8,
        "{what}: {s:?}"
    );
}

#[test]
fn stable_for_random_input_trajectories_over_the_actuator_box() {
    // Table 7.3 box (u_thr, u_egr, u_vtg in [0, 1], SOI -10..10 deg aTDC, rail up to 1600 bar)
    // and Table 3.2 ranges (speed 1000-4000 rpm light duty, 800-2400 rpm heavy duty, fuel up to
    // full load, torque requests up to 110 % of rated), both engines.
    let h = Settings::default().step;
    let cases = [
        (EngineParams::light_duty(), 1000.0, 4000.0, 30u64),
        (EngineParams::heavy_duty(), 800.0, 2400.0, 12),
    ];
    for (p, n_lo, n_hi, count) in cases {
        for k in 0..count {
            let mut rng = Rng::derive(7, &[k, count]);
            let n0 = n_lo + (n_hi - n_lo) * rng.uniform();
            let n1 = n_lo + (n_hi - n_lo) * rng.uniform();
            let random_cmd = |rng: &mut Rng, n: f64, dn_dt: f64| {
                let m_fl = p.ecu.full_load.eval(n) * 6.0 * n / 120.0;
                let fuel = if rng.uniform() < 0.5 {
                    Fuel::Flow(m_fl * rng.uniform())
                } else {
                    Fuel::Torque {
                        torque: p.rated_torque * (1.1 * rng.uniform() - 0.1),
                        max_flow: m_fl,
                    }
                };
                Command {
                    n,
                    dn_dt,
                    u_vtg: rng.uniform(),
                    u_egr: rng.uniform(),
                    u_thr: if rng.uniform() < 0.3 {
                        rng.uniform() * 0.2
                    } else {
                        rng.uniform()
                    },
                    p_f_des: 3e7 + 1.3e8 * rng.uniform(),
                    u_soi: -10.0 + 20.0 * rng.uniform(),
                    fuel,
                }
            };
            let c0 = random_cmd(&mut rng, n0, 0.0);
            let mut e = Engine::new(p.clone(), Settings::default(), &c0);
            e.settle(&c0, 3.0);
            let duration = 2.0;
            let dn_dt = (n1 - n0) / duration;
            let mut t = 0.0;
            while t < duration {
                let hold = 0.05 + 0.35 * rng.uniform();
                let c = random_cmd(&mut rng, n0 + dn_dt * t, dn_dt);
                let steps = (hold / h) as usize;
                for _ in 0..steps {
                    let mut ci = c;
                    ci.n = n0 + dn_dt * t;
                    let s = e.step(&ci);
                    check_physical(&s, &format!("{}: trajectory {k} at {t:.3} s", p.name));
                    t += h;
                }
            }
        }
    }
}

#[test]
fn closing_the_throttle_at_full_boost_surges_the_compressor_safely() {
    let p = EngineParams::light_duty();
    let c0 = flow_cmd(2250.0, 50e-6, 0.6, 0.0);
    let mut e = Engine::new(p, Settings::default(), &c0);
    e.settle(&c0, 8.0);
    let c1 = Command {
        u_thr: 0.0,
        fuel: Fuel::Flow(1e-4),
        ..c0
    };
    let m0 = e.current_flows(2250.0).m_c;
    let trace: Vec<Sample> = (0..1500).map(|_| e.step(&c1)).collect();
    for s in &trace {
        check_physical(s, "throttle snap");
    }
    // The boost receiver fills until the compressor reaches its zero-flow (surge) line, where
    // (B.20) gives no flow; it then hangs at the line instead of delivering reverse flow.
    let worst = trace.iter().map(|s| s.surge_ratio).fold(0.0, f64::max);
    let least = trace.iter().map(|s| s.m_air).fold(f64::INFINITY, f64::min);
    assert!(worst > 0.97, "never reached the surge line: {worst}");
    assert!(
        least < 0.05 * m0,
        "compressor flow did not collapse: {least} of {m0}"
    );
}

fn load_step(settings: Settings) -> Vec<Sample> {
    let p = EngineParams::light_duty();
    let c0 = flow_cmd(2250.0, 12e-6, 0.6, 0.6);
    let c1 = flow_cmd(2250.0, 42e-6, 0.35, 0.15);
    let mut e = Engine::new(p, settings, &c0);
    e.settle(&c0, 10.0);
    let steps = (2.0 / settings.step).round() as usize;
    (0..steps)
        .map(|i| {
            e.step(if (i as f64) * settings.step < 0.2 {
                &c0
            } else {
                &c1
            })
        })
        .collect()
}

#[test]
fn linearly_implicit_euler_agrees_with_fine_rk4_on_a_load_step() {
    let fast = load_step(Settings::default());
    let fine = load_step(Settings {
        step: 2.5e-4,
        method: Method::Rk4,
        ..Settings::default()
    });
    let ratio = (Settings::default().step / 2.5e-4).round() as usize;
    let mut worst: f64 = 0.0;
    for (i, a) in fast.iter().enumerate().step_by(25) {
        let b = &fine[i * ratio];
        assert!((a.t - b.t).abs() < 1e-9);
        for (x, y) in [
            (a.p_2, b.p_2),
            (a.p_3, b.p_3),
            (a.w_tc, b.w_tc),
            (a.temp_3, b.temp_3),
        ] {
            worst = worst.max(rel(x, y));
        }
        // the torque has a sharp dip for some 50 ms after the fuel step (lambda < 1 until the
        // delayed charge catches up); compare it once the delays have passed
        if a.t > 0.35 {
            worst = worst.max(rel(a.torque, b.torque));
        }
    }
    assert!(worst < 0.03, "largest relative deviation {worst}");
}

#[test]
fn deterministic_and_smooth_in_the_inputs() {
    let a = load_step(Settings::default());
    let b = load_step(Settings::default());
    assert!(a.iter().zip(&b).all(|(x, y)| x == y), "two runs differ");
    // a cost through the torque controller, the delays and the gas path, as a function of the VTG
    // position after the step: central differences at two step sizes must agree
    let p = EngineParams::light_duty();
    let cost = |du: f64| {
        let c0 = flow_cmd(2250.0, 12e-6, 0.6, 0.6);
        let mut e = Engine::new(p.clone(), Settings::default(), &c0);
        e.settle(&c0, 6.0);
        let mut c1 = flow_cmd(2250.0, 0.0, 0.35 + du, 0.15);
        c1.fuel = Fuel::Torque {
            torque: 300.0,
            max_flow: 6e-3,
        };
        (0..500)
            .map(|_| e.step(&c1))
            .map(|s| s.m_f * 2e-3 + 1e-7 * s.p_3)
            .sum::<f64>()
    };
    let d1 = (cost(1e-4) - cost(-1e-4)) / 2e-4;
    let d2 = (cost(2e-4) - cost(-2e-4)) / 4e-4;
    assert!(d1.abs() > 0.0);
    assert!(
        rel(d1, d2) < 0.01,
        "finite differences disagree: {d1} vs {d2}"
    );
}

#[test]
fn ecu_load_step_shows_turbo_lag_under_the_smoke_limiter() {
    let p = EngineParams::light_duty();
    let (mut e, mut ecu, mut s) = Ecu::steady(&p, Settings::default(), 2250.0, 88.0);
    let h = e.settings.step;
    let mut trace = vec![];
    for k in 0..2000 {
        let tq = if (k as f64) * h < 0.5 { 88.0 } else { 352.0 };
        let c = ecu.command(&e.p, &s, 2250.0, 0.0, tq, h);
        s = e.step(&c);
        ecu.observe(&e.p, &s);
        trace.push(s);
    }
    let at = |t: f64| trace[(t / h) as usize];
    assert!((at(0.4).torque - 88.0).abs() < 1.0);
    assert!(at(0.8).torque < 0.9 * 352.0, "no turbo lag: {:?}", at(0.8));
    assert!(
        trace.iter().all(|s| s.lambda > p.ecu.lambda_min - 0.05),
        "smoke limiter let lambda drop"
    );
    assert!(
        (at(2.0).torque - 352.0).abs() < 2.0,
        "torque not reached: {:?}",
        at(2.0)
    );
    assert!(at(3.9).p_2 > 1.9e5 && at(3.9).egr_rate < 0.05);
}

#[test]
fn the_built_in_engine_metadata_is_the_model_geometry() {
    use crate::meta::EngineMeta;
    // The values the metadata had as literals before it was derived from the model (H_l then
    // 42.8 MJ/kg, the data format's default; now the model's fuel).
    let ld = EngineMeta::light_duty();
    assert_eq!(
        (
            ld.displacement,
            ld.stroke,
            ld.cylinders,
            ld.compression_ratio
        ),
        (2.987e-3, 0.092, 6, 17.0)
    );
    assert_eq!(
        (ld.name.as_str(), ld.lower_heating_value, ld.stoich_afr),
        ("light-duty 3.0 l V6 (VTG, EGR)", 42.9e6, 14.5)
    );
    let hd = EngineMeta::heavy_duty();
    assert_eq!(
        (
            hd.displacement,
            hd.stroke,
            hd.cylinders,
            hd.compression_ratio
        ),
        (6.44e-3, 0.124, 6, 17.2)
    );
    assert_eq!(
        (hd.name.as_str(), hd.lower_heating_value, hd.stoich_afr),
        (
            "heavy-duty 6.5 l six-cylinder (EGR, twin-scroll turbine)",
            42.9e6,
            14.5
        )
    );
    assert_eq!(EngineMeta::BUILTIN, EngineParams::BUILTIN);
    for name in EngineMeta::BUILTIN {
        let (meta, model) = (
            EngineMeta::builtin(name).unwrap(),
            EngineParams::builtin(name).unwrap().meta(),
        );
        // One source: an upload naming the engine and the bench's data get the same p_mf (5.2).
        assert_eq!(meta, model);
    }
}

#[test]
fn feedforward_tables_are_the_steady_pi_outputs() {
    // The literals of both built-in engines are what the ECU's PI controllers settle to with
    // those very tables (`--example feedforward_tables` regenerates them): within 0.002, the
    // three-decimal rounding plus what 12 s of settling leaves.
    for name in EngineParams::BUILTIN {
        let p = EngineParams::builtin(name).unwrap();
        assert_eq!(
            (&p.ecu.vtg.speeds, &p.ecu.vtg.loads),
            (&p.ecu.egr.speeds, &p.ecu.egr.loads)
        );
        let (vtg, egr) = Ecu::feedforward_tables(&p);
        assert_eq!(
            (vtg.values.len(), egr.values[0].len()),
            (p.ecu.vtg.values.len(), 6)
        );
        let (dv, de) = (
            vtg.max_difference(&p.ecu.vtg),
            egr.max_difference(&p.ecu.egr),
        );
        assert!(dv <= 0.002 && de <= 0.002, "{name}: vtg {dv}, egr {de}");
    }
}
