//! The contract of every job kind, derived from the worker's types: each kind's parameter
//! schema (JSON Schema 2020-12, OpenAPI 3.1's dialect, by `schemars` from the params structs
//! with their doc strings, defaults and ranges) and its dataset needs. Served at
//! `GET /api/v1/kinds` and `GET /api/v1/kinds/{kind}`, merged into the OpenAPI document's
//! `components.schemas`, and read by the dashboard to build its forms.

use calib_worker::job::JobKind;
use schemars::{Schema, SchemaGenerator};
use serde_json::{Map, Value, json};

/// The name of a kind's params schema in the OpenAPI components (`QssParams`, ...).
pub fn params_name(kind: JobKind) -> String {
    let k = kind.as_str();
    format!("{}{}Params", k[..1].to_ascii_uppercase(), &k[1..])
}

/// The dataset kinds a job kind takes as input (`None`: any kind with the needed columns).
/// The worker's `check_inputs` refuses the others with the field path.
pub fn dataset_kinds(kind: JobKind) -> Option<&'static [&'static str]> {
    match kind {
        JobKind::Qss => Some(&["static"]),
        JobKind::Vsensor => Some(&["transient"]),
        JobKind::Simulate | JobKind::Testbench | JobKind::Optimize => Some(&[]),
        _ => None,
    }
}

/// The params schema of `kind` in `generator`: a `$ref` into its definitions.
fn subschema(kind: JobKind, g: &mut SchemaGenerator) -> Schema {
    use calib_worker::{ivs, optimize, qss, simulate, sr, testbench, vsensor};
    match kind {
        JobKind::Qss => g.subschema_for::<qss::QssParams>(),
        JobKind::Ivs => g.subschema_for::<ivs::IvsParams>(),
        JobKind::Sr => g.subschema_for::<sr::SrParams>(),
        JobKind::Simulate => g.subschema_for::<simulate::SimulateParams>(),
        JobKind::Testbench => g.subschema_for::<testbench::TestbenchParams>(),
        JobKind::Vsensor => g.subschema_for::<vsensor::VsensorParams>(),
        JobKind::Optimize => g.subschema_for::<optimize::params::OptimizeParams>(),
        #[cfg(feature = "test-jobs")]
        JobKind::Spin => g.subschema_for::<calib_worker::job::SpinParams>(),
    }
}

/// The self-contained params schema of one kind (its nested types under `$defs`).
pub fn params_schema(kind: JobKind) -> Value {
    let mut g = SchemaGenerator::default();
    let root = subschema(kind, &mut g);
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

/// What `GET /api/v1/kinds/{kind}` answers: the params schema and the dataset needs.
pub fn kind_contract(kind: JobKind) -> Value {
    let (min, max) = kind.dataset_count();
    json!({
        "kind": kind.as_str(),
        "datasets": {"min": min, "max": max, "kinds": dataset_kinds(kind)},
        "params": params_schema(kind),
    })
}

/// Every kind's params schema and the types they use, by name, with `$ref`s pointing at
/// `#/components/schemas/` (the OpenAPI document's place for them).
pub fn components() -> Map<String, Value> {
    let mut g = SchemaGenerator::default();
    for &k in JobKind::ALL {
        subschema(k, &mut g);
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

    /// A frozen model that compiles: one output, a constant correction.
    fn model() -> Value {
        json!({"points": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], "triangles": [[0, 1, 2]],
               "nox": {"base_values": [1.0, 1.0, 1.0],
                       "correction": {"formula": "k1", "inputs": [], "parameters": {"k1": 1.0}}}})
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
}
