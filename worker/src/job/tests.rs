//! The registry: each kind is known by name, takes its number of datasets, parses its params
//! and runs through [`run`] (the methods' own tests call their typed `run`).

use super::*;
use crate::ivs::Mutation;
use crate::meta::DatasetKind;
use crate::progress::{CancelFlag, Recorder, Silent};
use crate::simulate::{EcuSignals, EngineSpec, Interp, Signal, Trajectory};

fn ctx() -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new())
}

#[test]
fn every_kind_is_named_on_the_wire_as_its_method_says() {
    for &k in JobKind::ALL {
        let serde_name = serde_json::to_value(k).unwrap();
        assert_eq!(serde_name.as_str(), Some(k.as_str()));
        assert_eq!(JobKind::parse(k.as_str()), Some(k));
    }
}

/// The ECU load step of the `simulate` tests (88 -> 352 Nm at 0.5 s, 2250 rpm, 3 s).
fn simulate_step() -> SimulateParams {
    SimulateParams {
        engine: EngineSpec::default(),
        inputs: None,
        ecu: Some(EcuSignals {
            load_torque: Signal::Trajectory(Trajectory {
                t: vec![0.0, 0.5],
                v: vec![88.0, 352.0],
                interp: Interp::Hold,
            }),
        }),
        speed: Signal::Constant(2250.0),
        duration: 3.0,
        output_rate: 50.0,
    }
}

#[test]
fn the_job_registry_knows_ivs() {
    let spec = JobSpec {
        kind: JobKind::Ivs,
        datasets: vec![],
        params: JobParams::Ivs(IvsParams::new("y")),
        seed: 1,
    };
    assert_eq!(JobKind::parse("ivs"), Some(JobKind::Ivs));
    assert_eq!(spec.validate().unwrap_err().field, "datasets");
    let nine = JobSpec {
        datasets: vec!["d".into(); 9],
        ..spec.clone()
    };
    assert_eq!(nine.validate().unwrap_err().field, "datasets");
    JobSpec {
        datasets: vec!["d".into(); 2],
        ..spec
    }
    .validate()
    .unwrap();
}

#[test]
fn params_parse_from_json_with_defaults_and_refuse_unknown_fields() {
    let parse = |text: &str| {
        JobParams::deserialize_for(JobKind::Ivs, &mut serde_json::Deserializer::from_str(text))
    };
    let JobParams::Ivs(p) =
        parse(r#"{"target": "gamma_nox", "mutation": "per_bit", "costs": {"x_air": 0.5}}"#)
            .unwrap()
    else {
        panic!("not ivs")
    };
    assert_eq!(p.mutation, Mutation::PerBit);
    assert_eq!(p.costs.unwrap()["x_air"], 0.5);
    assert_eq!(
        (p.population, p.restarts, p.top_k, p.max_fail),
        (500, 3, 5, 6)
    );
    let unknown = parse(r#"{"target": "y", "populaton": 5}"#)
        .unwrap_err()
        .to_string();
    assert!(unknown.contains("populaton"), "{unknown}");
    assert!(parse(r#"{"target": "y", "mutation": "uniform"}"#).is_err());
    assert!(parse(r#"{"population": 5}"#).is_err(), "target is required");
}

#[test]
fn job_registry_knows_simulate() {
    assert_eq!(JobKind::parse("simulate"), Some(JobKind::Simulate));
    assert_eq!(JobKind::Simulate.dataset_count(), (0, 0));
    let spec = JobSpec {
        kind: JobKind::Simulate,
        datasets: vec!["x".into()],
        params: JobParams::Simulate(Box::new(simulate_step())),
        seed: 1,
    };
    assert_eq!(spec.validate().unwrap_err().field, "datasets");
    let spec = JobSpec {
        datasets: vec![],
        ..spec
    };
    spec.validate().unwrap();
    let out = run(&spec, &[], &ctx()).unwrap();
    // the series come back as one transient dataset
    assert!(matches!(out.result, JobResult::Simulate(_)));
    assert_eq!(out.datasets.len(), 1);
    assert_eq!(out.datasets[0].kind, DatasetKind::Transient);
}

#[test]
fn testbench_job_produces_named_transient_datasets_for_the_heavy_duty_engine() {
    let params = TestbenchParams {
        engines: vec!["heavy_duty".into()],
        static_set: false,
        ..TestbenchParams::default()
    };
    let spec = JobSpec {
        kind: JobKind::Testbench,
        datasets: vec![],
        params: JobParams::Testbench(params),
        seed: 5,
    };
    spec.validate().unwrap();
    let out = run(&spec, &[], &ctx()).unwrap();
    assert_eq!(out.datasets.len(), 7);
    assert!(
        out.datasets[0]
            .name
            .starts_with("heavy_duty load step 40-80 %"),
        "{}",
        out.datasets[0].name
    );
    for d in &out.datasets {
        assert_eq!(d.kind, DatasetKind::Transient);
        assert_eq!(d.table.rows(), 600);
        assert_eq!(d.meta.as_ref().unwrap().displacement, 6.44e-3);
        crate::csv::parse(&crate::csv::write(&d.table), DatasetKind::Transient).unwrap();
    }
    let JobResult::Testbench(r) = out.result else {
        panic!("wrong result kind")
    };
    assert_eq!(r.datasets.len(), 7);
    assert_eq!(r.datasets[0].columns, 46);
}

#[test]
fn the_job_runs_with_overall_progress_and_stops_on_cancel() {
    let params = OptimizeParams {
        inputs: Some(vec!["u_egr".into()]),
        grid: 0.5,
        grids: Some(vec![1.0, 0.5]),
        max_iterations: 2,
        ..OptimizeParams::default()
    };
    let job = JobSpec {
        kind: JobKind::Optimize,
        datasets: vec![],
        params: JobParams::Optimize(Box::new(params)),
        seed: 1,
    };
    job.validate().unwrap();
    let rec = Recorder(Default::default());
    let ctx = Ctx::new(&rec, CancelFlag::new());
    let out = run(&job, &[], &ctx).unwrap();
    let JobResult::Optimize(r) = out.result else {
        panic!("wrong result kind")
    };
    assert_eq!(r.stages.len(), 2);
    assert_eq!((r.grid.segments, r.q.len()), (4, 4));
    assert_eq!(r.totals[0].label, "reference");
    assert_eq!(r.totals[1].label, "u_egr");
    assert_eq!(r.reference.t, r.optimized.t);
    assert_eq!(
        r.evaluations,
        r.stages.iter().map(|s| s.result.evaluations).sum::<usize>()
    );
    let fractions: Vec<f64> = rec.0.lock().unwrap().iter().map(|p| p.fraction).collect();
    assert!(
        fractions.windows(2).all(|w| w[1] >= w[0] - 1e-12),
        "{fractions:?}"
    );
    assert_eq!(*fractions.last().unwrap(), 1.0);
    let cancel = CancelFlag::new();
    cancel.cancel();
    let ctx = Ctx::new(&Silent, cancel);
    assert!(matches!(
        run(
            &JobSpec {
                params: JobParams::Optimize(Box::default()),
                ..job
            },
            &[],
            &ctx
        ),
        Err(JobError::Cancelled)
    ));
}
