use super::*;

fn spec(seeds: &[u64], inputs: &[&[&str]]) -> SweepSpec {
    SweepSpec {
        seeds: seeds.to_vec(),
        inputs: inputs
            .iter()
            .map(|s| s.iter().map(|c| c.to_string()).collect())
            .collect(),
        ivs_front: None,
    }
}

fn field(e: Error) -> String {
    match e {
        Error::Invalid(s) => s.field,
        e => panic!("not a field refusal: {e}"),
    }
}

/// Subset-major order: every seed of the first subset, then of the second.
#[test]
fn children_are_subsets_times_seeds() {
    let s = spec(&[7, 9], &[&["a"], &["a", "b"]]);
    let got: Vec<(u64, Vec<String>, String)> = plan("sr", 0, &s, given_subsets(&s).unwrap())
        .unwrap()
        .into_iter()
        .map(|c| {
            let (i, f) = c.inputs.unwrap();
            (c.seed, i, f)
        })
        .collect();
    let v = |x: &[&str]| x.iter().map(|c| c.to_string()).collect::<Vec<_>>();
    assert_eq!(
        got,
        [
            (7, v(&["a"]), "sweep.inputs[0]".to_string()),
            (9, v(&["a"]), "sweep.inputs[0]".to_string()),
            (7, v(&["a", "b"]), "sweep.inputs[1]".to_string()),
            (9, v(&["a", "b"]), "sweep.inputs[1]".to_string()),
        ]
    );
    // Seeds alone (ivs): the children keep the spec's inputs.
    let s = spec(&[1, 2, 3], &[]);
    let seeds_only = plan("ivs", 0, &s, vec![]).unwrap();
    assert_eq!(
        seeds_only.iter().map(|c| c.seed).collect::<Vec<_>>(),
        [1, 2, 3]
    );
    assert!(seeds_only.iter().all(|c| c.inputs.is_none()));
    // Subsets alone: every child has the spec's seed.
    let s = spec(&[], &[&["a"], &["b"]]);
    let subsets_only = plan("sr", 42, &s, given_subsets(&s).unwrap()).unwrap();
    assert!(subsets_only.iter().all(|c| c.seed == 42));
}

#[test]
fn refusals_name_the_sweep_field() {
    let s = spec(&[1, 2, 1], &[]);
    assert_eq!(
        field(plan("sr", 0, &s, vec![]).unwrap_err()),
        "sweep.seeds[2]"
    );
    assert_eq!(
        field(plan("qss", 0, &spec(&[1, 2], &[]), vec![]).unwrap_err()),
        "sweep"
    );
    let s = spec(&[1, 2], &[&["a"]]);
    let subsets = given_subsets(&s).unwrap();
    assert_eq!(
        field(plan("ivs", 0, &s, subsets).unwrap_err()),
        "sweep.inputs"
    );
    assert_eq!(
        field(plan("sr", 0, &spec(&[1], &[]), vec![]).unwrap_err()),
        "sweep"
    );
    let many: Vec<u64> = (0..=MAX_CHILDREN as u64).collect();
    let e = plan("sr", 0, &spec(&many, &[]), vec![]).unwrap_err();
    assert!(e.to_string().contains("257 children"), "{e}");
    assert_eq!(
        field(given_subsets(&spec(&[], &[&["a"], &[]])).unwrap_err()),
        "sweep.inputs[1]"
    );
    assert_eq!(
        field(given_subsets(&spec(&[], &[&["a"], &["a"]])).unwrap_err()),
        "sweep.inputs[1]"
    );
    let mut both = spec(&[], &[&["a"]]);
    both.ivs_front = Some(IvsFront {
        job: "j".into(),
        top: 1,
        sizes: vec![],
    });
    assert_eq!(field(given_subsets(&both).unwrap_err()), "sweep.ivs_front");
}

/// A child's refusal of `params.inputs[j]` names the subset it came from.
#[test]
fn a_child_refusal_names_its_subset() {
    let child = ChildPlan {
        seed: 1,
        inputs: Some((vec!["a".into()], "sweep.inputs[3]".into())),
    };
    let e = child_refusal(Error::invalid("params.inputs[0]", "no column"), &child);
    assert_eq!(field(e), "sweep.inputs[3][0]");
    let e = child_refusal(Error::invalid("params.target", "no column"), &child);
    assert_eq!(field(e), "params.target");
    let front = ChildPlan {
        seed: 1,
        inputs: Some((vec!["a".into()], "sweep.ivs_front".into())),
    };
    assert_eq!(
        field(child_refusal(
            Error::invalid("params.inputs[0]", "x"),
            &front
        )),
        "sweep.ivs_front"
    );
}

fn report(state: JobState, v: Option<f64>) -> ChildReport {
    ChildReport {
        id: String::new(),
        state,
        seed: 0,
        inputs: None,
        validation_error: v,
        train_error: None,
        formula: None,
        error: None,
        best: false,
    }
}

/// The best is the succeeded child of least validation error, the first on a tie.
#[test]
fn the_best_child_has_the_least_validation_error() {
    let r = [
        report(JobState::Succeeded, Some(0.5)),
        report(JobState::Failed, None),
        report(JobState::Succeeded, Some(0.25)),
        report(JobState::Succeeded, None),
        report(JobState::Succeeded, Some(0.25)),
    ];
    assert_eq!(best_index(&r), Some(2));
    assert_eq!(best_index(&r[..2]), Some(0));
    assert_eq!(best_index(&[report(JobState::Cancelled, Some(0.1))]), None);
}
