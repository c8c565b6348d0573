//! The `sr` selection suite (calib alone; `benches/sr_operon.rs -- suite` runs it against
//! Operon): eight planted formulas over x1..x5 with distractor columns at 0 %, 1 % and 5 %
//! noise, a small budget. The reported formula, constants rounded to 3 significant digits,
//! must match the truth on fresh points for at least a fixed number of cases per noise level,
//! and no reported formula may read a distractor.

#[path = "support/sr_suite.rs"]
mod suite;
use suite::{CASES, calib_verdict, round3, run_calib, split};

#[test]
fn rounding_to_three_significant_digits() {
    assert_eq!(round3(2.4996), 2.5);
    assert_eq!(round3(-0.0012345), -0.00123);
    assert_eq!(round3(12345.0), 12300.0);
    assert_eq!(round3(0.0), 0.0);
}

/// The verdict recovers a known truth: the truth itself (with its constants) is exact, a
/// constant off by 2 % is not at 1 % noise, and a formula reading x4 uses a distractor.
#[test]
fn the_exactness_check_knows_the_truth() {
    let case = &CASES[1]; // 2.5 x1 x2
    let s = split(case, 0.01, 1);
    let params = std::collections::BTreeMap::from([("k1".to_string(), 2.5004)]);
    let v = calib_verdict(case, 0.01, "k1 * x1 * x2", &params, &s.fresh);
    assert!(v.exact && !v.distractor && v.error < 1e-12, "{v:?}");
    let params = std::collections::BTreeMap::from([("k1".to_string(), 2.55)]);
    let v = calib_verdict(case, 0.01, "k1 * x1 * x2", &params, &s.fresh);
    assert!(!v.exact && (v.error - 0.02).abs() < 1e-9, "{v:?}");
    let v = calib_verdict(
        case,
        0.01,
        "2.5 * x1 * x2 * x4^0.0001",
        &Default::default(),
        &s.fresh,
    );
    assert!(v.distractor && !v.exact, "{v:?}");
}

#[test]
fn planted_formulas_come_back_exactly_without_distractors() {
    let (population, generations) = (300, 30);
    let mut failures = Vec::new();
    // Measured 8, 8, 7 of 8 (seed 1; 8, 7, 7 before the Schwarz rule for prunings); the floors
    // leave room for another machine's rounding.
    for (noise, floor) in [(0.0, 7), (0.01, 7), (0.05, 6)] {
        let mut exact = 0;
        for case in &CASES {
            let s = split(case, noise, 1);
            let t = std::time::Instant::now();
            let r = run_calib(&s, population, generations, 1);
            let v = calib_verdict(
                case,
                noise,
                &r.formula.text,
                &r.datasets[0].parameters,
                &s.fresh,
            );
            eprintln!(
                "noise {noise}: {:<14} exact {} distractor {} error {:.2e} {:.1}s  {}  {:?}",
                case.name,
                v.exact,
                v.distractor,
                v.error,
                t.elapsed().as_secs_f64(),
                r.formula.text,
                r.datasets[0].parameters
            );
            exact += v.exact as usize;
            if v.distractor {
                failures.push(format!(
                    "noise {noise}, {}: distractor in {}",
                    case.name, r.formula.text
                ));
            }
        }
        eprintln!("noise {noise}: {exact} of {} exact", CASES.len());
        if exact < floor {
            failures.push(format!(
                "noise {noise}: {exact} exact, at least {floor} expected"
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
