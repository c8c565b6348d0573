//! Behaviour of the whole chain that the thesis measured (issue 3), with charges from the
//! speed-density [`testkit`](super::testkit).

use super::testkit::{Point, ld_base};
use super::*;

fn eval(geo: &EngineGeometry, p: Point) -> (Combustion, Emissions) {
    let (c, lambda) = p.charge(geo);
    let comb = combustion(&c, geo);
    let e = emissions(&c, &comb, lambda);
    (comb, e)
}

fn ld(p: Point) -> (Combustion, Emissions) {
    eval(&EngineGeometry::light_duty(), p)
}

/// Thesis Fig. 6.9: an EGR step from 0 to 10 % with the gas path held roughly halves NOx.
#[test]
fn egr_step_of_ten_percent_roughly_halves_nox() {
    let base = Point {
        egr: 0.0,
        ..ld_base()
    };
    let (c0, e0) = ld(base);
    let (c1, e1) = ld(Point { egr: 0.10, ..base });
    let ratio = e1.ei_nox / e0.ei_nox;
    assert!((0.4..0.65).contains(&ratio), "NOx ratio {ratio}");
    assert!(
        c1.x_o2_mole_pct < c0.x_o2_mole_pct - 0.8,
        "{} -> {}",
        c0.x_o2_mole_pct,
        c1.x_o2_mole_pct
    );
    assert!(e1.fsn > e0.fsn, "EGR raises smoke at held boost");
}

/// Thesis Fig. 5.1/6.7: in the turbo lag of a load step (fuel already up, boost not yet) PM is
/// several times and NOx below the quasi-static value.
#[test]
fn turbo_lag_raises_pm_several_times_and_lowers_nox() {
    let quasi_static = Point {
        n_e: 2250.0,
        fuel_mg: 40.0,
        p2_bar: 2.1,
        temp2: 325.0,
        egr: 0.03,
        rail_bar: 1500.0,
        soi: -3.0,
    };
    let lag = Point {
        p2_bar: 1.3,
        temp2: 315.0,
        egr: 0.0,
        rail_bar: 1400.0,
        ..quasi_static
    };
    let (cq, eq) = ld(quasi_static);
    let (cl, el) = ld(lag);
    let pm_ratio = el.fsn / eq.fsn;
    let nox_ratio = el.ei_nox / eq.ei_nox;
    assert!((3.0..10.0).contains(&pm_ratio), "PM ratio {pm_ratio}");
    assert!(nox_ratio < 0.8, "NOx ratio {nox_ratio}");
    assert!(
        cl.dphi_co > cq.dphi_co + 3.0,
        "slower burn without air (thesis Fig. 6.6)"
    );
}

/// Thesis 5.2: correction factors of the scaled NOx range over about 0.4-2.5 and those of PM
/// (eq. 5.9) over about 0.5-4 across the single-actuator variations.
#[test]
fn correction_factors_span_the_thesis_ranges() {
    let b = Point {
        egr: 0.10,
        ..ld_base()
    };
    let (_, e0) = ld(b);
    // Each actuator to both ends of its range in Table 3.2 (light duty), EGR up to 20 %.
    let variations = [
        Point { p2_bar: 1.2, ..b },
        Point { p2_bar: 2.4, ..b },
        Point { egr: 0.0, ..b },
        Point { egr: 0.20, ..b },
        Point {
            rail_bar: 400.0,
            ..b
        },
        Point {
            rail_bar: 1800.0,
            ..b
        },
        Point { soi: -3.0, ..b },
        Point { soi: 10.0, ..b },
        Point { temp2: 298.0, ..b },
        Point { temp2: 348.0, ..b },
    ];
    let (mut nox, mut pm) = (Vec::new(), Vec::new());
    for v in variations {
        let (_, e) = ld(v);
        nox.push(e.ei_nox / e0.ei_nox);
        pm.push((e.fsn + 1.0) / (e0.fsn + 1.0));
    }
    let span = |r: &[f64]| {
        (
            r.iter().cloned().fold(f64::INFINITY, f64::min),
            r.iter().cloned().fold(0.0, f64::max),
        )
    };
    let (nox_lo, nox_hi) = span(&nox);
    let (pm_lo, pm_hi) = span(&pm);
    assert!(
        (0.25..0.6).contains(&nox_lo) && (1.8..3.2).contains(&nox_hi),
        "NOx {nox_lo}..{nox_hi}: {nox:?}"
    );
    assert!(
        (0.4..0.8).contains(&pm_lo) && (2.5..5.0).contains(&pm_hi),
        "PM {pm_lo}..{pm_hi}: {pm:?}"
    );
}

#[test]
fn later_injection_burns_later_and_makes_less_nox() {
    let mut last: Option<(Combustion, Emissions)> = None;
    for i in 0..=13 {
        let (c, e) = ld(Point {
            soi: -3.0 + i as f64,
            ..ld_base()
        });
        if let Some((pc, pe)) = last {
            assert!(
                c.phi_b50 > pc.phi_b50 + 0.5 && c.phi_b90 > pc.phi_b90,
                "soi {i}"
            );
            assert!(e.ei_nox < pe.ei_nox, "soi {i}");
        }
        last = Some((c, e));
    }
}

#[test]
fn more_rail_pressure_burns_faster_and_makes_less_smoke() {
    let mut last: Option<(Combustion, Emissions)> = None;
    for i in 0..=15 {
        let (c, e) = ld(Point {
            rail_bar: 300.0 + 100.0 * i as f64,
            ..ld_base()
        });
        if let Some((pc, pe)) = last {
            assert!(
                c.dphi_co < pc.dphi_co && c.phi_b50 < pc.phi_b50,
                "rail step {i}"
            );
            assert!(
                e.fsn < pe.fsn && c.t_inj < pc.t_inj && c.l_lo > pc.l_lo,
                "rail step {i}"
            );
        }
        last = Some((c, e));
    }
}

#[test]
fn more_egr_less_nox_more_smoke_and_more_boost_less_smoke() {
    let mut last: Option<Emissions> = None;
    for i in 0..=7 {
        let (_, e) = ld(Point {
            egr: 0.05 * i as f64,
            ..ld_base()
        });
        if let Some(pe) = last {
            assert!(e.ei_nox < pe.ei_nox && e.fsn > pe.fsn, "egr step {i}");
        }
        last = Some(e);
    }
    let mut last: Option<Emissions> = None;
    for i in 0..=6 {
        let (_, e) = ld(Point {
            p2_bar: 1.0 + 0.25 * i as f64,
            ..ld_base()
        });
        if let Some(pe) = last {
            assert!(e.fsn < pe.fsn, "boost step {i}");
        }
        last = Some(e);
    }
}

/// The optimizer differentiates through these functions by finite differences: small input
/// changes give small output changes (no steps from bisection or grid peaks).
#[test]
fn outputs_move_smoothly_with_the_inputs() {
    let geo = EngineGeometry::light_duty();
    let (c, lambda) = ld_base().charge(&geo);
    let f = |c: &Charge| {
        let k = combustion(c, &geo);
        let e = emissions(c, &k, lambda);
        [
            k.phi_b50,
            k.phi_b90,
            k.p_max / 1e5,
            k.phi_pmax,
            k.q_max,
            k.phi_qmax,
            e.ei_nox,
            e.fsn,
        ]
    };
    let base = f(&c);
    for h in [1e-3, 1e-4] {
        let up = f(&Charge {
            u_soi: c.u_soi + h,
            ..c
        });
        let down = f(&Charge {
            u_soi: c.u_soi - h,
            ..c
        });
        for i in 0..base.len() {
            let slope = (up[i] - down[i]) / (2.0 * h);
            let curvature = (up[i] - 2.0 * base[i] + down[i]) / (h * h);
            assert!(
                slope.abs() < 50.0 && curvature.abs() < 1e4,
                "output {i}, h {h}: slope {slope} curv {curvature}"
            );
        }
    }
}

fn grid(levels: usize, lo: f64, hi: f64) -> impl Iterator<Item = f64> + Clone {
    (0..levels).map(move |i| lo + (hi - lo) * i as f64 / (levels - 1) as f64)
}

fn check_finite_and_ordered(p: &Point, c: &Combustion, e: &Emissions) {
    for (k, x) in Combustion::COLUMNS.iter().zip(c.values()) {
        assert!(x.is_finite(), "{k} = {x} at {p:?}");
    }
    let internal = [
        c.phi_soc,
        c.dphi_c,
        c.premixed_fraction,
        c.lambda_o2,
        c.x_o2_mole_pct,
        c.temp_soi,
        c.rho_soi,
    ];
    assert!(
        internal.iter().all(|x| x.is_finite()),
        "{internal:?} at {p:?}"
    );
    let b = [
        c.phi_soc, c.phi_b01, c.phi_b05, c.phi_b10, c.phi_b50, c.phi_b90, c.phi_b95,
    ];
    assert!(b.windows(2).all(|w| w[0] < w[1]), "{b:?} at {p:?}");
    assert!(c.p_max > 20e5 && c.p_max < 600e5, "{} at {p:?}", c.p_max);
    assert!(
        c.q_max > 0.0 && c.l_liq > 0.0 && c.l_lo > 0.0 && c.lambda_co > 0.0 && c.tau_id > 0.0,
        "{p:?}"
    );
    assert!(e.ei_nox.is_finite() && e.ei_nox >= 0.0, "{p:?}");
    assert!(
        (emissions::FSN_MIN..=emissions::FSN_MAX).contains(&e.fsn),
        "{p:?}"
    );
}

/// Every output is finite over the whole operating range of thesis Table 3.2 (and the speed and
/// fuel range of mvem-anchors 3), for both engines.
#[test]
fn finite_over_the_operating_range_of_both_engines() {
    // (engine, speed, fuel mg, boost bar, EGR, rail bar, SOI, intake temperature K)
    let ranges = [
        (
            EngineGeometry::light_duty(),
            (1000.0, 4000.0),
            (5.0, 55.0),
            (1.0, 2.5),
            0.35,
            (300.0, 1800.0),
            (-3.0, 10.0),
            348.0,
        ),
        (
            EngineGeometry::heavy_duty(),
            (800.0, 2600.0),
            (10.0, 160.0),
            (1.0, 3.0),
            0.25,
            (500.0, 1600.0),
            (-20.0, 10.0),
            343.0,
        ),
    ];
    let mut n_points = 0;
    for (geo, n, fuel, boost, egr, rail, soi, t_max) in ranges {
        for n_e in grid(4, n.0, n.1) {
            for fuel_mg in grid(4, fuel.0, fuel.1) {
                for p2_bar in grid(3, boost.0, boost.1) {
                    for egr in grid(3, 0.0, egr) {
                        for rail_bar in grid(3, rail.0, rail.1) {
                            for soi in grid(3, soi.0, soi.1) {
                                for temp2 in grid(2, 298.0, t_max) {
                                    let p = Point {
                                        n_e,
                                        fuel_mg,
                                        p2_bar,
                                        temp2,
                                        egr,
                                        rail_bar,
                                        soi,
                                    };
                                    let (c, e) = eval(&geo, p);
                                    check_finite_and_ordered(&p, &c, &e);
                                    n_points += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    assert_eq!(n_points, 2 * 16 * 81 * 2);
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// Any charge inside the operating range, including rich and heavily diluted ones.
        #[test]
        fn any_charge_in_range_gives_finite_ordered_outputs(
            heavy in any::<bool>(),
            n_e in 800.0..4000.0f64,
            fuel_mg in 2.0..160.0f64,
            p2_bar in 0.9..3.0f64,
            temp2 in 295.0..360.0f64,
            egr in 0.0..0.5f64,
            rail_bar in 250.0..1900.0f64,
            soi in -20.0..10.0f64,
        ) {
            let geo = if heavy { EngineGeometry::heavy_duty() } else { EngineGeometry::light_duty() };
            let p = Point { n_e, fuel_mg, p2_bar, temp2, egr, rail_bar, soi };
            let (c, e) = eval(&geo, p);
            for (k, x) in Combustion::COLUMNS.iter().zip(c.values()) {
                prop_assert!(x.is_finite(), "{} = {} at {:?}", k, x, p);
            }
            prop_assert!(c.phi_soc.is_finite() && c.dphi_c.is_finite() && c.lambda_o2.is_finite());
            let b = [c.phi_b01, c.phi_b05, c.phi_b10, c.phi_b50, c.phi_b90, c.phi_b95];
            prop_assert!(b.windows(2).all(|w| w[0] < w[1]));
            prop_assert!(e.ei_nox.is_finite() && e.ei_nox >= 0.0);
            prop_assert!((emissions::FSN_MIN..=emissions::FSN_MAX).contains(&e.fsn));
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]
    /// Any finite input at all (fuel cut, zero charge, absurd timing) gives finite outputs.
    #[test]
    fn any_finite_input_gives_finite_outputs(
        n_e in 0.0..6000.0f64,
        m_f_cyc in 0.0..300e-6f64,
        p_ivc in 0.0..5e5f64,
        temp_ivc in 0.0..800.0f64,
        m_e in 0.0..5e-3f64,
        x_bg in -0.5..1.5f64,
        p_f in 0.0..2.5e8f64,
        u_soi in -90.0..90.0f64,
        lambda in 0.0..1e4f64,
    ) {
        let c = Charge { n_e, m_f_cyc, p_ivc, temp_ivc, m_e, x_bg, p_f, u_soi };
        for geo in [EngineGeometry::light_duty(), EngineGeometry::heavy_duty()] {
            let k = combustion(&c, &geo);
            let e = emissions(&c, &k, lambda);
            proptest::prop_assert!(k.values().iter().all(|x| x.is_finite()), "{:?}", k);
            proptest::prop_assert!(e.ei_nox.is_finite() && e.fsn.is_finite(), "{:?}", e);
        }
        let e = emissions(&c, &combustion(&c, &EngineGeometry::light_duty()), f64::INFINITY);
        proptest::prop_assert!(e.ei_nox.is_finite());
    }
}

/// The same measured behaviour on the heavy-duty engine (1400 rpm, half load).
#[test]
fn heavy_duty_egr_step_and_turbo_lag() {
    let geo = EngineGeometry::heavy_duty();
    let b = Point {
        n_e: 1400.0,
        fuel_mg: 70.0,
        p2_bar: 1.8,
        temp2: 320.0,
        egr: 0.0,
        rail_bar: 1200.0,
        soi: -4.0,
    };
    let nox = |p: Point| eval(&geo, p).1.ei_nox;
    let ratio = nox(Point { egr: 0.10, ..b }) / nox(b);
    assert!((0.35..0.7).contains(&ratio), "NOx ratio {ratio}");
    let full = Point {
        fuel_mg: 120.0,
        p2_bar: 2.6,
        ..b
    };
    let lag = Point {
        p2_bar: 1.6,
        ..full
    };
    let (eq, el) = (eval(&geo, full).1, eval(&geo, lag).1);
    assert!(
        el.fsn > 3.0 * eq.fsn && el.ei_nox < 0.8 * eq.ei_nox,
        "{eq:?} {el:?}"
    );
}

#[test]
fn heavy_duty_full_load_is_plausible() {
    let geo = EngineGeometry::heavy_duty();
    let p = Point {
        n_e: 1400.0,
        fuel_mg: 130.0,
        p2_bar: 2.8,
        temp2: 320.0,
        egr: 0.05,
        rail_bar: 1600.0,
        soi: -6.0,
    };
    let (c, e) = eval(&geo, p);
    assert!((140e5..230e5).contains(&c.p_max), "{}", c.p_max);
    assert!((0.0..25.0).contains(&c.phi_b50), "{}", c.phi_b50);
    assert!((1.0..30.0).contains(&e.ei_nox) && e.fsn < 3.0, "{e:?}");
}
