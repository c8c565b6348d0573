//! The contract of every job kind, derived from the worker's types: each kind's parameter
//! schema (JSON Schema 2020-12, OpenAPI 3.1's dialect, by `schemars` from the params structs
//! with their doc strings, defaults and ranges) and its dataset needs. Served at
//! `GET /api/v1/kinds` and `GET /api/v1/kinds/{kind}`, merged into the OpenAPI document's
//! `components.schemas`, and read by the dashboard to build its forms.

use calib_worker::job::JobKind;
use schemars::SchemaGenerator;
use serde_json::{Map, Value, json};

/// The name of a kind's params schema in the OpenAPI components (`QssParams`, ...).
pub fn params_name(kind: JobKind) -> String {
    let k = kind.as_str();
    format!("{}{}Params", k[..1].to_ascii_uppercase(), &k[1..])
}

/// The dataset kinds a job kind takes as input (`None`: any kind with the needed columns;
/// the method's [`INPUT_KINDS`](calib_worker::method::Method::INPUT_KINDS)). The worker's
/// `check_inputs` refuses the others with the field path.
pub fn dataset_kinds(kind: JobKind) -> Option<Vec<&'static str>> {
    kind.input_kinds()
        .map(|ks| ks.iter().map(|k| k.as_str()).collect())
}

/// The name of a kind's result schema in the OpenAPI components (`QssResult`, ...).
pub fn result_ref(kind: JobKind) -> Value {
    let mut g = SchemaGenerator::default();
    let mut r = kind.result_schema(&mut g).to_value();
    rewrite_refs(&mut r);
    r
}

/// The self-contained params schema of one kind (its nested types under `$defs`).
pub fn params_schema(kind: JobKind) -> Value {
    let mut g = SchemaGenerator::default();
    let root = kind.params_schema(&mut g);
    let defs = g.take_definitions(true);
    // The kind's own struct is the root; the types it uses stay under `$defs`.
    let name = root
        .get("$ref")
        .and_then(Value::as_str)
        .and_then(|r| r.strip_prefix("#/$defs/"))
        .map(String::from);
    let mut defs: Map<String, Value> = defs.into_iter().collect();
    let mut schema = match name.as_deref().and_then(|n| defs.remove(n)) {
        Some(s) => s,
        None => root.to_value(),
    };
    if let Value::Object(o) = &mut schema {
        let mut out = Map::new();
        out.insert(
            "$schema".into(),
            json!("https://json-schema.org/draft/2020-12/schema"),
        );
        out.insert("title".into(), json!(params_name(kind)));
        out.append(o);
        if !defs.is_empty() {
            out.insert("$defs".into(), Value::Object(defs));
        }
        schema = Value::Object(out);
    }
    schema
}

/// A params field of a kind that names a stored model (its schema carries
/// [`MODEL_REFERENCE`](calib_worker::schema::MODEL_REFERENCE)).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelField {
    /// The field under `params`.
    pub name: String,
    /// Strings the field takes that are names, not model ids (`ground_truth`).
    pub names: Vec<String>,
}

/// The params fields of `kind` that take a model id, read off its schema once per process.
pub fn model_fields(kind: JobKind) -> &'static [ModelField] {
    use std::collections::HashMap;
    use std::sync::OnceLock;
    static FIELDS: OnceLock<HashMap<JobKind, Vec<ModelField>>> = OnceLock::new();
    let all = FIELDS.get_or_init(|| {
        JobKind::ALL
            .iter()
            .map(|&k| (k, model_fields_of(&params_schema(k))))
            .collect()
    });
    all.get(&kind).map(Vec::as_slice).unwrap_or(&[])
}

fn model_fields_of(schema: &Value) -> Vec<ModelField> {
    use calib_worker::schema::{MODEL_NAMES, MODEL_REFERENCE};
    let Some(props) = schema.get("properties").and_then(Value::as_object) else {
        return vec![];
    };
    props
        .iter()
        .filter(|(_, p)| p.get(MODEL_REFERENCE) == Some(&Value::Bool(true)))
        .map(|(name, p)| ModelField {
            name: name.clone(),
            names: p
                .get(MODEL_NAMES)
                .and_then(Value::as_array)
                .map(|a| {
                    a.iter()
                        .filter_map(|n| n.as_str().map(String::from))
                        .collect()
                })
                .unwrap_or_default(),
        })
        .collect()
}

/// What `GET /api/v1/kinds/{kind}` answers: the params schema and the dataset needs.
pub fn kind_contract(kind: JobKind) -> Value {
    let (min, max) = kind.dataset_count();
    json!({
        "kind": kind.as_str(),
        "datasets": {"min": min, "max": max, "kinds": dataset_kinds(kind)},
        "params": params_schema(kind),
    })
}

/// Every kind's params and result schemas and the types they use, by name, with `$ref`s pointing at
/// `#/components/schemas/` (the OpenAPI document's place for them).
pub fn components() -> Map<String, Value> {
    let mut g = SchemaGenerator::default();
    for &k in JobKind::ALL {
        k.params_schema(&mut g);
        k.result_schema(&mut g);
    }
    let mut out = Map::new();
    for (name, mut s) in g.take_definitions(true) {
        rewrite_refs(&mut s);
        out.insert(name, s);
    }
    out
}

/// `#/$defs/X` -> `#/components/schemas/X`, everywhere in `v`.
pub fn rewrite_refs(v: &mut Value) {
    match v {
        Value::Object(o) => {
            for (k, x) in o.iter_mut() {
                match x {
                    Value::String(s) if k == "$ref" => {
                        if let Some(name) = s.strip_prefix("#/$defs/") {
                            *s = format!("#/components/schemas/{name}");
                        }
                    }
                    _ => rewrite_refs(x),
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(rewrite_refs),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{SpecRefusal, from_value};

    #[test]
    fn the_model_reference_fields_are_read_off_the_params_types() {
        let fields = |k: JobKind| -> Vec<(String, Vec<String>)> {
            model_fields(k)
                .iter()
                .map(|f| (f.name.clone(), f.names.clone()))
                .collect()
        };
        assert_eq!(
            fields(JobKind::Vsensor),
            [
                ("combustion_model".into(), vec![]),
                ("model".into(), vec![])
            ]
        );
        assert_eq!(
            fields(JobKind::Optimize),
            [("emission_model".into(), vec!["ground_truth".into()])]
        );
        for &k in JobKind::ALL {
            if !matches!(k, JobKind::Vsensor | JobKind::Optimize) {
                assert_eq!(fields(k), [], "{k:?}");
            }
        }
    }

    /// A frozen model that compiles: NOx and PM, constant corrections.
    fn model() -> Value {
        let output = json!({"base_values": [1.0, 1.0, 1.0],
                            "correction": {"formula": "k1", "inputs": [], "parameters": {"k1": 1.0}}});
        json!({"points": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], "triangles": [[0, 1, 2]],
               "nox": output, "pm": output})
    }

    /// Params every kind accepts (each kind's required fields, the rest left to the defaults).
    fn valid_params(kind: JobKind) -> Value {
        match kind {
            JobKind::Ivs => json!({"target": "y"}),
            JobKind::Sr => json!({"target": "y", "inputs": ["x"]}),
            JobKind::Simulate => {
                json!({"speed": 2000.0, "duration": 1.0, "ecu": {"load_torque": 100.0}})
            }
            JobKind::Vsensor => json!({"model": model(), "engine": "light_duty"}),
            #[cfg(feature = "test-jobs")]
            JobKind::Spin => json!({"seconds": 1.0}),
            _ => json!({}),
        }
    }

    fn spec(kind: JobKind, params: Value) -> Value {
        let (min, _) = kind.dataset_count();
        json!({"kind": kind.as_str(), "datasets": vec!["ds_1"; min], "params": params})
    }

    /// Other fields a bound needs to be admissible, where the worker checks fields together
    /// (e.g. elite + crossover fractions at most 1).
    fn companions(kind: JobKind, path: &str) -> Value {
        match (kind.as_str(), path) {
            ("ivs", "crossover_fraction") | ("ivs", "elite_fraction") => {
                json!({"elite_fraction": 0.0, "crossover_fraction": 0.0})
            }
            ("sr", "population") => json!({"tournament_size": 1}),
            ("sr", "crossover_probability") | ("sr", "point_mutation_probability") => {
                json!({"crossover_probability": 0.0, "point_mutation_probability": 0.0})
            }
            ("optimize", "grid") => json!({"inputs": ["u_vtg"]}),
            _ => json!({}),
        }
    }

    /// Follows `$ref`s into the schema's `$defs` and through `anyOf [T, null]`.
    fn resolve<'a>(root: &'a Value, mut s: &'a Value) -> &'a Value {
        loop {
            if let Some(name) = s["$ref"].as_str().and_then(|r| r.strip_prefix("#/$defs/")) {
                s = &root["$defs"][name];
            } else if let Some(a) = s["anyOf"].as_array()
                && a.len() == 2
                && a[1]["type"] == "null"
            {
                s = &a[0];
            } else {
                return s;
            }
        }
    }

    /// Every numeric property under `s` (through nested objects), with its JSON path.
    fn numeric_fields(root: &Value, s: &Value, path: &str, out: &mut Vec<(String, Value)>) {
        let s = resolve(root, s);
        let Some(props) = s["properties"].as_object() else {
            return;
        };
        for (name, p) in props {
            let at = if path.is_empty() {
                name.clone()
            } else {
                format!("{path}.{name}")
            };
            let q = resolve(root, p);
            let types: Vec<&str> = match &q["type"] {
                Value::String(t) => vec![t.as_str()],
                Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
                _ => vec![],
            };
            if types.contains(&"number") || types.contains(&"integer") {
                out.push((at, q.clone()));
            } else if types.contains(&"object") {
                numeric_fields(root, q, &at, out);
            }
        }
    }

    fn set(params: &mut Value, path: &str, v: Value) -> bool {
        let mut at = params;
        let parts: Vec<&str> = path.split('.').collect();
        for p in &parts[..parts.len() - 1] {
            match at.get_mut(*p) {
                Some(x) if x.is_object() => at = x,
                _ => return false, // an optional parent that is absent by default
            }
        }
        at[parts[parts.len() - 1]] = v;
        true
    }

    /// What `from_value` says about `kind`'s valid params with `path` set to `v`.
    fn verdict(kind: JobKind, full: &Value, path: &str, v: Value) -> Option<Result<(), String>> {
        let mut p = full.clone();
        if let Value::Object(c) = companions(kind, path) {
            for (k, x) in c {
                p[k] = x;
            }
        }
        if !set(&mut p, path, v) {
            return None;
        }
        Some(match from_value(spec(kind, p)) {
            Ok(_) => Ok(()),
            Err(SpecRefusal::Invalid(e)) => Err(e.field),
            Err(SpecRefusal::Malformed(m)) => Err(format!("malformed: {m}")),
        })
    }

    /// The schema's ranges are the worker's: for every numeric field with a bound in the
    /// served schema, the bound itself is accepted and the nearest value beyond it is refused
    /// by the same validation a submission goes through, at that field's path.
    #[test]
    fn schema_ranges_agree_with_validation() {
        let mut checked = 0;
        for &kind in JobKind::ALL {
            let schema = params_schema(kind);
            let typed = match from_value(spec(kind, valid_params(kind))) {
                Ok(s) => s,
                Err(SpecRefusal::Invalid(e)) => {
                    panic!("{}: base params refused: {e}", kind.as_str())
                }
                Err(SpecRefusal::Malformed(m)) => panic!("{m}"),
            };
            // The typed params with every default filled in.
            let full = serde_json::to_value(&typed.params).unwrap();
            let mut fields = vec![];
            numeric_fields(&schema, &schema, "", &mut fields);
            for (path, s) in fields {
                let int = s["type"] == "integer"
                    || s["type"]
                        .as_array()
                        .is_some_and(|a| a.contains(&json!("integer")));
                let field = format!("params.{path}");
                let num = |x: f64| if int { json!(x as i64) } else { json!(x) };
                let beyond = |x: f64, up: bool| match (int, up) {
                    (true, true) => json!(x as i64 + 1),
                    (true, false) => json!(x as i64 - 1),
                    (false, true) => json!(x.next_up()),
                    (false, false) => json!(x.next_down()),
                };
                let mut cases: Vec<(Value, bool)> = vec![];
                if let Some(m) = s["minimum"].as_f64() {
                    cases.push((num(m), true));
                    cases.push((beyond(m, false), false));
                }
                if let Some(m) = s["maximum"].as_f64() {
                    cases.push((num(m), true));
                    cases.push((beyond(m, true), false));
                }
                if let Some(m) = s["exclusiveMinimum"].as_f64() {
                    cases.push((num(m), false));
                    cases.push((beyond(m, true), true));
                }
                if let Some(m) = s["exclusiveMaximum"].as_f64() {
                    cases.push((num(m), false));
                    cases.push((beyond(m, false), true));
                }
                for (v, ok) in cases {
                    let Some(got) = verdict(kind, &full, &path, v.clone()) else {
                        continue;
                    };
                    let k = kind.as_str();
                    if ok {
                        assert_eq!(
                            got,
                            Ok(()),
                            "{k}: {field} = {v} is inside the schema's range"
                        );
                    } else {
                        assert_eq!(
                            got,
                            Err(field.clone()),
                            "{k}: {field} = {v} is outside the schema's range"
                        );
                    }
                    checked += 1;
                }
            }
        }
        // qss 4, ivs 22, sr 40, simulate 4, vsensor 6, optimize 14, spin 4 (at least).
        assert!(checked >= 90, "only {checked} bounds checked");
    }

    /// Every kind's schema describes every field of its params: the typed params with all
    /// defaults, serialised, have exactly the schema's properties, and each default the schema
    /// states is the one the worker fills in.
    #[test]
    fn schema_properties_and_defaults_are_the_types() {
        for &kind in JobKind::ALL {
            let schema = params_schema(kind);
            let Ok(typed) = from_value(spec(kind, valid_params(kind))) else {
                panic!("{}: base params refused", kind.as_str());
            };
            let full = serde_json::to_value(&typed.params).unwrap();
            let props = schema["properties"].as_object().unwrap();
            let mut in_schema: Vec<&String> = props.keys().collect();
            let mut in_params: Vec<&String> = full.as_object().unwrap().keys().collect();
            in_schema.sort();
            in_params.sort();
            // `skip_serializing_if` fields (absent optional outputs) are the only ones missing.
            for k in &in_params {
                assert!(
                    in_schema.contains(k),
                    "{}: `{k}` missing from the schema",
                    kind.as_str()
                );
            }
            assert_eq!(
                schema["additionalProperties"],
                json!(false),
                "{}",
                kind.as_str()
            );
            let required: Vec<&str> = schema["required"]
                .as_array()
                .map(|a| a.iter().filter_map(Value::as_str).collect())
                .unwrap_or_default();
            for (name, p) in props {
                assert!(
                    p.get("description").is_some(),
                    "{}: `{name}` has no doc string (the dashboard shows it as the field's help)",
                    kind.as_str()
                );
            }
            let given = valid_params(kind);
            for (name, p) in props {
                if let Some(d) = p.get("default") {
                    if given.get(name).is_some() {
                        continue; // set by the test, not defaulted
                    }
                    assert_eq!(&full[name], d, "{}: default of `{name}`", kind.as_str());
                    assert!(
                        !required.contains(&name.as_str()),
                        "{}: `{name}`",
                        kind.as_str()
                    );
                } else {
                    assert!(
                        required.contains(&name.as_str()),
                        "{}: `{name}` has neither a default nor is it required",
                        kind.as_str()
                    );
                }
            }
        }
    }

    /// The field names of a message of `calib.proto`.
    fn proto_fields(message: &str) -> Vec<String> {
        let proto = include_str!("../../proto/calib/v1/calib.proto");
        let start = proto
            .find(&format!("\nmessage {message} {{"))
            .unwrap_or_else(|| panic!("no message {message}"));
        let body = &proto[start..];
        let body = &body[..body.find("\n}").unwrap()];
        body.lines()
            .skip(1)
            .filter_map(|l| {
                let l = l.split("//").next()?.trim();
                let (decl, _) = l.split_once(" = ")?;
                decl.split_whitespace().last().map(String::from)
            })
            .collect()
    }

    /// A frozen model with a `phi_b50` output (a combustion model).
    fn combustion_model() -> Value {
        let mut m = model();
        let nox = m["nox"].take();
        let o = m.as_object_mut().unwrap();
        o.remove("nox");
        o.remove("pm");
        m["phi_b50"] = nox;
        m
    }

    fn signal(v: f64) -> Option<calib_proto::Signal> {
        Some(calib_proto::Signal {
            value: Some(calib_proto::signal::Value::Constant(v)),
        })
    }

    /// Per kind, proto params with every typed field set to a value other than its default
    /// (more than one where fields exclude each other), all admissible.
    fn full_proto(kind: JobKind) -> Vec<calib_proto::job_spec::Params> {
        use calib_proto as pb;
        use pb::job_spec::Params;
        let strings = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let list = |v: &[&str]| Some(pb::StringList { values: strings(v) });
        match kind {
            JobKind::Qss => vec![Params::Qss(pb::QssParams {
                outputs: strings(&["nox"]),
                candidates: list(&["p_2"]),
                grid: Some(40),
            })],
            JobKind::Ivs => {
                let ivs = pb::IvsParams {
                    target: "y".into(),
                    candidates: list(&["a", "b"]),
                    always_in: list(&["c"]),
                    n_desired: Some(2),
                    population: Some(40),
                    generations: Some(5),
                    hidden_neurons: Some(4),
                    restarts: Some(2),
                    train_fraction: Some(0.6),
                    split_column: Some("year".into()),
                    mutation: Some("per_bit".into()),
                    costs: [("a".to_string(), 1.0)].into(),
                    elite_fraction: Some(0.2),
                    crossover_fraction: Some(0.3),
                    extra_json: String::new(),
                    top_k: Some(4),
                    max_epochs: Some(50),
                    max_fail: Some(5),
                    folds: None,
                };
                let folded = pb::IvsParams {
                    split_column: None,
                    folds: Some(5),
                    ..ivs.clone()
                };
                vec![Params::Ivs(ivs), Params::Ivs(folded)]
            }
            JobKind::Sr => {
                let sr = pb::SrParams {
                    target: "y".into(),
                    inputs: strings(&["x1", "x2"]),
                    functions: strings(&["add", "mul"]),
                    population: Some(50),
                    generations: Some(5),
                    max_nodes: Some(20),
                    max_params: Some(4),
                    initial_max_depth: Some(4),
                    local_search: Some("nelder_mead".into()),
                    train_fraction: Some(0.6),
                    time_limit_s: Some(10.0),
                    target_mse: Some(1e-6),
                    formula: Some("k1 * x1 + k2".into()),
                    extra_json: String::new(),
                    local_search_iterations: Some(50),
                    test_fraction: Some(0.1),
                    refuse_invalid: Some(false),
                    split: Some("ordered".into()),
                    split_column: None,
                    lags: [("x1".to_string(), pb::UintList { values: vec![1, 2] })].into(),
                    formula_parameters: [("k1".to_string(), 2.0)].into(),
                    train_fractions: vec![0.5],
                    tournament_size: Some(3),
                    elite: Some(2),
                    crossover_probability: Some(0.5),
                    point_mutation_probability: Some(0.3),
                    linear_scaling: Some(true),
                    search_rows: Some(100),
                    simplify_tolerance: Some(0.01),
                    selection_tolerance: Some(0.05),
                    selection_standard_errors: Some(2.0),
                    validity_margin: Some(0.2),
                    folds: None,
                    weighted_variables: Some(0.5),
                };
                let by_column = pb::SrParams {
                    split: None,
                    split_column: Some("year".into()),
                    ..sr.clone()
                };
                let folded = pb::SrParams {
                    folds: Some(5),
                    lags: Default::default(),
                    ..sr.clone()
                };
                vec![Params::Sr(sr), Params::Sr(by_column), Params::Sr(folded)]
            }
            JobKind::Simulate => {
                let ecu = pb::SimulateParams {
                    engine: Some("heavy_duty".into()),
                    speed: Some(1500.0),
                    duration: Some(2.0),
                    output_rate: Some(50.0),
                    extra_json: String::new(),
                    inputs: None,
                    ecu: Some(pb::EcuSignals {
                        load_torque: Some(pb::Signal {
                            value: Some(pb::signal::Value::Trajectory(pb::Trajectory {
                                t: vec![0.0, 1.0],
                                v: vec![100.0, 300.0],
                                interp: Some("hold".into()),
                            })),
                        }),
                    }),
                };
                let open_loop = pb::SimulateParams {
                    ecu: None,
                    inputs: Some(pb::InputSignals {
                        u_vtg: signal(0.5),
                        u_egr: signal(0.2),
                        u_thr: signal(0.9),
                        p_f: signal(8e7),
                        u_soi: signal(-4.0),
                        m_f: signal(2e-3),
                        torque: None,
                    }),
                    ..ecu.clone()
                };
                vec![Params::Simulate(ecu), Params::Simulate(open_loop)]
            }
            JobKind::Testbench => {
                let noise = pb::NoiseModel {
                    pressure_rel: Some(0.01),
                    t90_pm: Some(0.3),
                    ..Default::default()
                };
                vec![
                    Params::Testbench(pb::TestbenchParams {
                        engines: strings(&["light_duty"]),
                        static_set: Some(false),
                        transients: None,
                        extra_json: String::new(),
                        noise: Some(noise),
                    }),
                    Params::Testbench(pb::TestbenchParams {
                        engines: strings(&["heavy_duty"]),
                        static_set: None,
                        transients: Some(false),
                        extra_json: String::new(),
                        noise: None,
                    }),
                ]
            }
            JobKind::Vsensor => {
                let v = pb::VsensorParams {
                    model: "mdl_test".into(),
                    engine: Some("heavy_duty".into()),
                    output_rate_hz: Some(20.0),
                    combustion_model: Some("mdl_burn".into()),
                    allow_engine_mismatch: Some(true),
                    extra_json: String::new(),
                    charge: None,
                    filter: Some(pb::FilterParams {
                        window_s: Some(0.2),
                    }),
                };
                let inline = pb::VsensorParams {
                    engine: None,
                    charge: Some(pb::ChargeParams {
                        k_lambda: vec![0.9, 0.0, 0.0],
                        kappa_vol: 1.3,
                        intake_volume: 0.01,
                        r_air: 287.0,
                        r_exh: 288.0,
                        delays_deg: vec![200.0, 250.0],
                    }),
                    ..v.clone()
                };
                vec![Params::Vsensor(v), Params::Vsensor(inline)]
            }
            JobKind::Optimize => vec![Params::Optimize(pb::OptimizeParams {
                engine: Some("heavy_duty".into()),
                case: Some("custom".into()),
                inputs: strings(&["u_vtg"]),
                window: vec![0.3, 1.9],
                grid: Some(0.2),
                max_iterations: Some(10),
                emission_model: Some("mdl_test".into()),
                extra_json: String::new(),
                transient: Some(pb::LoadTransient {
                    speed_rpm: 1500.0,
                    load_from: 20.0,
                    load_to: 60.0,
                    t_step: 0.5,
                    duration: 3.0,
                }),
                bounds: [(
                    "u_vtg".to_string(),
                    pb::Bounds {
                        lower: 0.1,
                        upper: 0.9,
                    },
                )]
                .into(),
                grids: vec![0.4, 0.2],
                cost: Some(pb::CostSpec {
                    cost: Some(pb::cost_spec::Cost::Emissions(pb::EmissionsCost {
                        w: Some(5.0),
                        standard: None,
                        vehicle: None,
                    })),
                }),
                cost_interval: Some("horizon".into()),
                constraints: Some(pb::PathConstraints {
                    lambda_min: Some(1.2),
                    weight: Some(100.0),
                    ..Default::default()
                }),
                gradient: Some("central".into()),
                tail: Some(0.3),
            })],
            #[cfg(feature = "test-jobs")]
            JobKind::Spin => vec![],
        }
    }

    /// `a` has every key and value of `b` (objects: recursively; the rest: equal).
    fn covers(a: &Value, b: &Value) -> bool {
        match (a, b) {
            (Value::Object(a), Value::Object(b)) => b
                .iter()
                .all(|(k, v)| a.get(k).is_some_and(|x| covers(x, v))),
            (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
            _ => a == b,
        }
    }

    /// gRPC stays typed and complete: each kind's proto message has a field for every param of
    /// the schema and no other (besides `extra_json`); and a message with every field set to a
    /// value other than its default goes proto -> JSON (the gRPC door) -> typed params (the REST
    /// path) and back to JSON with every value intact, so a field the conversion forgets fails.
    #[test]
    fn proto_params_round_trip_every_field() {
        for &kind in JobKind::ALL {
            let variants = full_proto(kind);
            if variants.is_empty() {
                continue; // test-only kinds have no proto message
            }
            let schema = params_schema(kind);
            let k = kind.as_str();
            let props: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
            // In JSON terms: sr's split_column is the `split` {"column": ...}.
            let json_name = |f: &str| {
                if k == "sr" && f == "split_column" {
                    "split".to_string()
                } else {
                    f.to_string()
                }
            };
            let fields: Vec<String> = proto_fields(&params_name(kind))
                .into_iter()
                .filter(|f| f != "extra_json")
                .collect();
            for p in &props {
                assert!(
                    fields.contains(p),
                    "{k}: the schema's `{p}` has no field in calib.proto"
                );
            }
            for f in &fields {
                assert!(
                    props.contains(&&json_name(f)),
                    "{k}: calib.proto's `{f}` is no param of the schema"
                );
            }
            let mut forwarded: Vec<String> = vec![];
            for params in variants {
                let grpc = crate::grpc::spec_to_json(calib_proto::JobSpec {
                    datasets: vec!["ds_1".into(); kind.dataset_count().0],
                    seed: Some(7),
                    params: Some(params),
                    sweep: None,
                })
                .unwrap_or_else(|e| panic!("{k}: {e}"));
                let mut rest = grpc.clone();
                // What the service does with model ids before the params are parsed.
                for (field, m) in [
                    ("model", model()),
                    ("combustion_model", combustion_model()),
                    ("emission_model", model()),
                ] {
                    if rest["params"].get(field).is_some_and(Value::is_string) {
                        rest["params"][field] = m;
                    }
                }
                let typed = match from_value(rest) {
                    Ok(s) => s,
                    Err(SpecRefusal::Invalid(e)) => panic!("{k}: {grpc} refused: {e}"),
                    Err(SpecRefusal::Malformed(m)) => panic!("{m}"),
                };
                let back = serde_json::to_value(&typed.params).unwrap();
                for (key, v) in grpc["params"].as_object().unwrap() {
                    forwarded.push(key.clone());
                    if ["model", "combustion_model", "emission_model"].contains(&key.as_str())
                        && v.is_string()
                    {
                        continue; // replaced by the model's spec, as the service does
                    }
                    assert!(
                        covers(&back[key], v),
                        "{k}.{key}: sent {v}, the job has {}",
                        back[key]
                    );
                    let default = &schema["properties"][key]["default"];
                    assert!(
                        !covers(default, v) || default.is_null() && !v.is_null(),
                        "{k}.{key}: {v} is the default, so the test proves nothing"
                    );
                }
            }
            for f in &fields {
                assert!(
                    forwarded.contains(&json_name(f)),
                    "{k}: calib.proto's `{f}` is not converted to the params"
                );
            }
        }
    }
}
