//! Job requests from JSON into the worker's typed [`JobSpec`], with the field path of every
//! refusal. gRPC requests are turned into the same JSON first, so both doors refuse alike.

use calib_worker::job::{JobKind, JobParams, JobSpec};
use calib_worker::spec::SpecError;
use serde::Deserialize;

/// The request envelope (api.md: `{"kind", "datasets", "params", "seed"}`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Envelope {
    kind: String,
    #[serde(default)]
    datasets: Vec<String>,
    #[serde(default)]
    params: Option<serde_json::Value>,
    #[serde(default)]
    seed: Option<u64>,
}

/// Why a request body is not a job spec: malformed JSON (400) or invalid content (422).
pub enum SpecRefusal {
    Malformed(String),
    Invalid(SpecError),
}

fn join_path(prefix: &str, path: &str) -> String {
    match (prefix, path) {
        ("", p) => p.to_string(),
        (pre, ".") => pre.to_string(),
        (pre, p) if p.starts_with('[') => format!("{pre}{p}"),
        (pre, p) => format!("{pre}.{p}"),
    }
}

/// Parses and range-checks a job request.
pub fn parse(body: &[u8]) -> Result<JobSpec, SpecRefusal> {
    let value: serde_json::Value = serde_json::from_slice(body)
        .map_err(|e| SpecRefusal::Malformed(format!("the body is not JSON: {e}")))?;
    from_value(value)
}

/// Range-checks a job request already in JSON form.
pub fn from_value(value: serde_json::Value) -> Result<JobSpec, SpecRefusal> {
    if !value.is_object() {
        return Err(SpecRefusal::Invalid(SpecError::new(
            ".",
            "a job spec must be a JSON object",
        )));
    }
    let env: Envelope = serde_path_to_error::deserialize(value).map_err(|e| {
        SpecRefusal::Invalid(SpecError::new(
            join_path("", &e.path().to_string()),
            e.into_inner().to_string(),
        ))
    })?;
    let kind = JobKind::parse(&env.kind).ok_or_else(|| {
        let known: Vec<&str> = JobKind::ALL.iter().map(|k| k.as_str()).collect();
        SpecRefusal::Invalid(SpecError::new(
            "kind",
            format!(
                "unknown job kind `{}`; known: {}",
                env.kind,
                known.join(", ")
            ),
        ))
    })?;
    let params = env.params.unwrap_or_else(|| serde_json::json!({}));
    if !params.is_object() {
        return Err(SpecRefusal::Invalid(SpecError::new(
            "params",
            "must be a JSON object",
        )));
    }
    let mut track = serde_path_to_error::Track::new();
    let params = JobParams::deserialize_for(
        kind,
        serde_path_to_error::Deserializer::new(params, &mut track),
    )
    .map_err(|e| {
        SpecRefusal::Invalid(SpecError::new(
            join_path("params", &track.path().to_string()),
            e.to_string(),
        ))
    })?;
    let spec = JobSpec {
        kind,
        datasets: env.datasets,
        params,
        seed: env.seed.unwrap_or(0),
    };
    spec.validate().map_err(SpecRefusal::Invalid)?;
    Ok(spec)
}

/// The normalised JSON form that is stored with the job (defaults filled in).
pub fn to_json(spec: &JobSpec) -> String {
    serde_json::to_string(spec).expect("job specs serialise")
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use serde_json::{Value, json};

    use super::{SpecRefusal, from_value, parse, to_json};

    /// Arbitrary JSON, biased towards the shapes of real specs.
    fn json_value() -> impl Strategy<Value = Value> {
        let leaf = prop_oneof![
            Just(Value::Null),
            any::<bool>().prop_map(Value::from),
            any::<i64>().prop_map(Value::from),
            any::<f64>()
                .prop_filter("finite", |f| f.is_finite())
                .prop_map(Value::from),
            "[a-z_]{0,12}".prop_map(Value::from),
            prop::sample::select(vec![
                "qss",
                "ivs",
                "sr",
                "simulate",
                "testbench",
                "nox",
                "gamma_nox",
                "light_duty",
                "vsensor",
                "optimize",
                "load_step",
                "ground_truth"
            ])
            .prop_map(Value::from),
        ];
        leaf.prop_recursive(4, 48, 6, |inner| {
            prop_oneof![
                prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
                prop::collection::btree_map(
                    prop::sample::select(vec![
                        "kind",
                        "datasets",
                        "params",
                        "seed",
                        "target",
                        "inputs",
                        "outputs",
                        "candidates",
                        "population",
                        "generations",
                        "engine",
                        "speed",
                        "duration",
                        "ecu",
                        "load_torque",
                        "t",
                        "v",
                        "interp",
                        "lags",
                        "split",
                        "column",
                        "grid",
                        "costs",
                        "mutation",
                        "engines",
                        "static_set",
                        "case",
                        "max_iterations",
                        "model",
                        "seconds",
                        "x",
                    ])
                    .prop_map(String::from),
                    inner,
                    0..6,
                )
                .prop_map(|m| Value::Object(m.into_iter().collect())),
            ]
        })
    }

    /// Every job kind of this build.
    fn kinds() -> Vec<&'static str> {
        calib_worker::job::JobKind::ALL
            .iter()
            .map(|k| k.as_str())
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// Hostile specs never panic the parser and validator. A spec it accepts is of the kind
        /// asked for and its stored form (defaults filled in) is accepted again as the same spec;
        /// a refusal names a field of the envelope (`kind`, `datasets`, `params...`, `seed`), an
        /// unknown key of the body, or the whole body (`.`).
        #[test]
        fn any_json_is_parsed_or_refused_with_a_field(v in json_value(), kind in prop::sample::select(kinds())) {
            let mut spec = v.clone();
            if let Value::Object(m) = &mut spec {
                m.insert("kind".into(), json!(kind));
            }
            for candidate in [v, spec] {
                let asked = candidate.get("kind").cloned();
                let keys: Vec<String> = candidate.as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
                match from_value(candidate) {
                    Ok(s) => {
                        prop_assert_eq!(Some(json!(s.kind.as_str())), asked);
                        let stored: Value = serde_json::from_str(&to_json(&s)).unwrap();
                        match from_value(stored) {
                            Ok(again) => prop_assert_eq!(again, s),
                            Err(SpecRefusal::Invalid(e)) => prop_assert!(false, "stored form refused: {e}"),
                            Err(SpecRefusal::Malformed(m)) => prop_assert!(false, "stored form malformed: {m}"),
                        }
                    }
                    Err(SpecRefusal::Invalid(e)) => {
                        let head = e.field.split(['.', '[']).next().unwrap_or("");
                        prop_assert!(
                            e.field == "."
                                || ["kind", "datasets", "params", "seed"].contains(&head)
                                || keys.iter().any(|k| k == head),
                            "refusal names no field of the spec: {:?}", e.field
                        );
                    }
                    Err(SpecRefusal::Malformed(m)) => prop_assert!(!m.is_empty()),
                }
            }
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            let _ = parse(&bytes);
        }
    }
}
