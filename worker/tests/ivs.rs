//! The `ivs` job end to end: planted-input recovery, determinism across thread counts, cancellation.

mod support {
    pub mod planted;
}

use calib_worker::ivs::{Ivs, IvsParams, IvsResult, Mutation};
use calib_worker::method::{DatasetInput, JobError, Method};
use calib_worker::progress::{CancelFlag, Ctx, Recorder, Silent};
use support::planted::{DRIVERS, planted_input};

/// A budget far below the thesis's 500 x 100 that still finds the planted subset.
fn small(mutation: Mutation) -> IvsParams {
    IvsParams {
        population: 150,
        generations: 25,
        restarts: 2,
        mutation,
        ..IvsParams::new("y")
    }
}

fn ivs(p: &IvsParams, seed: u64, inputs: &[DatasetInput]) -> IvsResult {
    Ivs::run(p, inputs, seed, &Ctx::new(&Silent, CancelFlag::new()))
        .unwrap()
        .result
}

fn best_of_size(r: &IvsResult, size: usize) -> Vec<String> {
    let mut v = r.of_size(size).expect("evaluated")[0].inputs.clone();
    v.sort();
    v
}

#[test]
fn the_planted_subset_is_the_best_of_size_three() {
    let mut found = 0;
    let seeds = [1, 2, 3, 4];
    for seed in seeds {
        let r = ivs(
            &small(Mutation::Point),
            seed,
            &[planted_input("d", 300, seed)],
        );
        assert_eq!(r.always_in, ["c_m", "p_mf"]);
        assert_eq!(r.candidates.len(), 40);
        let best = best_of_size(&r, 3);
        if best == DRIVERS {
            found += 1;
        }
        let entry = &r.of_size(3).expect("evaluated")[0];
        eprintln!(
            "seed {seed}: {best:?} J {:.5} R2 {:.4} ({} subsets)",
            entry.fitness, entry.datasets[0].score.r2, r.unique_subsets
        );
        // The front in target units is the normalised MSE times the target's variance.
        let std = r.datasets[0].target_std;
        let s = entry.datasets[0].score;
        assert!((s.validation_mse_units - s.validation_mse * std * std).abs() < 1e-12);
        assert!(r.history.len() == 25 && r.networks_trained == r.unique_subsets * 2);
    }
    assert_eq!(
        found,
        seeds.len(),
        "planted subset recovered in {found} of {} seeds",
        seeds.len()
    );
}

#[test]
fn two_engines_sum_their_errors_and_still_find_the_drivers() {
    let inputs = [
        planted_input("light", 300, 11),
        planted_input("heavy", 300, 12),
    ];
    let r = ivs(&small(Mutation::Point), 5, &inputs);
    assert_eq!(best_of_size(&r, 3), DRIVERS);
    let e = &r.of_size(3).expect("evaluated")[0];
    assert_eq!(e.datasets.len(), 2);
    assert_eq!(e.datasets[1].dataset, "heavy");
    assert_eq!(
        e.mse_sum,
        e.datasets[0].score.validation_mse + e.datasets[1].score.validation_mse
    );
}

#[test]
fn same_seed_same_bits_on_one_and_two_threads() {
    let p = IvsParams {
        population: 30,
        generations: 4,
        ..small(Mutation::PerBit)
    };
    let inputs = [planted_input("d", 150, 3)];
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| ivs(&p, 9, &inputs))
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one, two);
    let bits = |r: &IvsResult| {
        r.history
            .iter()
            .map(|h| (h.best.to_bits(), h.mean.to_bits()))
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&one), bits(&two));
    assert_ne!(
        bits(&one),
        bits(&ivs(&p, 10, &inputs)),
        "another seed gives another search"
    );
}

#[test]
fn progress_every_generation_and_cancel_stops_the_job() {
    let rec = Recorder::default();
    let p = IvsParams {
        population: 20,
        generations: 3,
        ..small(Mutation::Point)
    };
    Ivs::run(
        &p,
        &[planted_input("d", 120, 1)],
        1,
        &Ctx::new(&rec, CancelFlag::new()),
    )
    .unwrap();
    let got = rec.0.lock().unwrap();
    let last = got.last().unwrap();
    assert_eq!(last.fraction, 1.0);
    assert!(
        got.iter()
            .any(|g| g.phase == "evaluate" && g.metrics.contains_key("evaluated"))
    );
    let search = got.iter().find(|g| g.phase == "search").unwrap();
    for m in [
        "best",
        "mean",
        "distinct",
        "networks",
        "cache_hits",
        "generation",
    ] {
        assert!(search.metrics.contains_key(m), "{m}");
    }
    let flag = CancelFlag::new();
    flag.cancel();
    let err = Ivs::run(
        &p,
        &[planted_input("d", 120, 1)],
        1,
        &Ctx::new(&Silent, flag),
    )
    .unwrap_err();
    assert_eq!(err, JobError::Cancelled);
}

#[test]
fn a_split_column_chooses_the_validation_rows_and_costs_give_a_cost_front() {
    let mut input = planted_input("d", 200, 4);
    let mut t = (*input.table).clone();
    t.push(
        "is_val",
        (0..200).map(|k| if k >= 150 { 1.0 } else { 0.0 }).collect(),
    );
    input.table = std::sync::Arc::new(t);
    let mut costs = std::collections::BTreeMap::new();
    costs.insert("drv_a".to_string(), 5.0);
    costs.insert("drv_a_copy0".to_string(), 1.0);
    let p = IvsParams {
        split_column: Some("is_val".into()),
        costs: Some(costs),
        population: 20,
        generations: 3,
        ..small(Mutation::Point)
    };
    let r = ivs(&p, 2, &[input]);
    assert_eq!(
        (r.datasets[0].train_rows, r.datasets[0].validation_rows),
        (150, 50)
    );
    assert!(!r.candidates.contains(&"is_val".to_string()));
    let front = r.cost_front.unwrap();
    assert!(
        front
            .windows(2)
            .all(|w| w[0].cost < w[1].cost && w[0].mse_sum > w[1].mse_sum)
    );
    assert_eq!(front[0].cost, Some(0.0));
}

#[test]
fn constant_columns_and_row_counters_are_not_default_candidates() {
    let mut input = planted_input("d", 120, 5);
    let mut t = (*input.table).clone();
    t.push("bench_id", vec![7.0; 120]);
    t.push(
        "measurement_no",
        (0..120).map(|r| 101.0 + r as f64).collect(),
    );
    input.table = std::sync::Arc::new(t);
    let p = IvsParams {
        population: 20,
        generations: 2,
        restarts: 1,
        ..IvsParams::new("y")
    };
    let r = ivs(&p, 1, &[input]);
    let left_out: Vec<&str> = r.excluded.iter().map(|e| e.column.as_str()).collect();
    assert_eq!(left_out, ["bench_id", "measurement_no"]);
    assert!(
        r.excluded[0].reason.contains("constant (7)"),
        "{:?}",
        r.excluded
    );
    assert!(
        r.excluded[1].reason.contains("row counter"),
        "{:?}",
        r.excluded
    );
    assert_eq!(r.candidates.len(), 40);
    assert!(
        !r.candidates
            .iter()
            .any(|c| c == "bench_id" || c == "measurement_no")
    );
    // A short search over 40 candidates evaluates only small subsets: the front lists the
    // sizes it has subsets of, in increasing order, each with entries, and looks them up by size.
    let sizes: Vec<usize> = r.front.iter().map(|f| f.size).collect();
    assert!(sizes.windows(2).all(|w| w[0] < w[1]), "{sizes:?}");
    assert!(r.front.iter().all(|f| !f.entries.is_empty()), "{sizes:?}");
    let largest = sizes[sizes.len() - 1];
    assert!(largest < 40, "{sizes:?}");
    assert_eq!(r.of_size(largest).unwrap()[0].inputs.len(), largest);
    assert!(r.of_size(largest + 1).is_none());
}

/// k-fold cross-validation on a small set: on 60 rows one random split of 42 training and 18
/// validation rows misleads the selection on some seeds (a near-copy or pure noise beats a
/// driver on those 18 rows); with 5 folds every row validates once and the planted subset is
/// the best of size three on every seed tried.
#[test]
fn five_folds_find_the_planted_subset_on_small_data_where_one_split_does_not() {
    let hits = |folds: usize| {
        (1..=4u64)
            .filter(|&seed| {
                let p = IvsParams {
                    folds,
                    ..small(Mutation::Point)
                };
                let r = ivs(&p, seed, &[planted_input("d", 60, seed)]);
                assert_eq!(r.settings.folds, folds);
                assert_eq!(
                    r.networks_trained,
                    r.unique_subsets * 2 * folds,
                    "restarts x folds networks per subset"
                );
                let best = best_of_size(&r, 3);
                eprintln!("folds {folds}, seed {seed}: {best:?}");
                best == DRIVERS
            })
            .count()
    };
    let (one, five) = (hits(1), hits(5));
    assert_eq!(five, 4, "five folds: {five} of 4 seeds");
    assert!(one < five, "one split: {one} of 4 seeds");
}
