//! Completes the OpenAPI document utoipa generates from the handlers with the bodies: every
//! job kind's params schema (derived from the worker's types by `schemars`, see
//! [`crate::schema`]) and the job spec as a union discriminated by `kind` in
//! `components.schemas`, a request body on every POST, and the error envelope on every error
//! response. The handlers read their bodies themselves (with their own limits and refusals), so
//! utoipa cannot see them; this module says what they take.

use calib_worker::job::JobKind;
use schemars::{JsonSchema, SchemaGenerator};
use serde_json::{Map, Value, json};

use crate::schema;

fn component(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

/// Adds `T`'s schema (under its type name) and the types it uses to `defs`, refs pointing
/// into the components.
fn add_schema<T: JsonSchema>(defs: &mut Map<String, Value>) {
    let mut g = SchemaGenerator::default();
    let root = g.subschema_for::<T>().to_value();
    let mut found = g.take_definitions(true);
    if !found.contains_key(&*T::schema_name()) {
        found.insert(T::schema_name().into_owned(), root);
    }
    for (name, mut d) in found {
        schema::rewrite_refs(&mut d);
        defs.insert(name, d);
    }
}

/// The schemas of the components section (params of every kind and the types they use, the job
/// spec union, the other bodies, the error envelope).
fn components() -> Map<String, Value> {
    let mut c = schema::components();
    let mut mapping = Map::new();
    let mut variants = vec![];
    for &k in JobKind::ALL {
        let (min, max) = k.dataset_count();
        let name = format!("JobSpec_{}", k.as_str());
        c.insert(
            name.clone(),
            json!({
                "type": "object",
                "description": format!("A `{}` job.", k.as_str()),
                "required": ["kind"],
                "additionalProperties": false,
                "properties": {
                    "kind": {"type": "string", "const": k.as_str()},
                    "datasets": {"type": "array", "items": {"type": "string"}, "minItems": min, "maxItems": max,
                                 "description": "Input dataset ids, in order."},
                    "params": component(&schema::params_name(k)),
                    "seed": {"type": "integer", "minimum": 0, "default": 0,
                             "description": "Seed of every random choice: same seed and parameters, same result."},
                },
            }),
        );
        if matches!(k, JobKind::Sr | JobKind::Ivs) {
            // api.md, "Sweeps": the spec as the children's template, `sweep` what varies.
            c[&name]["properties"]["sweep"] = component("SweepSpec");
        }
        mapping.insert(
            k.as_str().into(),
            json!(format!("#/components/schemas/{name}")),
        );
        variants.push(component(&name));
    }
    c.insert(
        "JobSpec".into(),
        json!({
            "description": "A job request (api.md: `{\"kind\", \"datasets\", \"params\", \"seed\"}`); `params` by kind.",
            "oneOf": variants,
            "discriminator": {"propertyName": "kind", "mapping": mapping},
        }),
    );
    c.insert(
        "Error".into(),
        json!({
            "type": "object",
            "description": "Every error, whatever route or layer refuses (api.md, \"Errors (REST)\").",
            "required": ["error"],
            "properties": {"error": {
                "type": "object",
                "required": ["code", "message"],
                "properties": {
                    "code": {"type": "string", "description": "e.g. `bad_csv`, `invalid_spec`, `not_found`"},
                    "message": {"type": "string"},
                    "details": {"type": "object", "description": "`line`/`column` for data errors, `field` (a JSON path such as `params.population`) for spec errors, the limit for 413"},
                },
            }},
        }),
    );
    c.insert(
        "KindContract".into(),
        json!({
            "type": "object",
            "required": ["kind", "datasets", "params"],
            "properties": {
                "kind": {"type": "string"},
                "datasets": {"type": "object", "properties": {
                    "min": {"type": "integer"}, "max": {"type": "integer"},
                    "kinds": {"type": ["array", "null"], "items": {"type": "string"},
                              "description": "the dataset kinds taken; null: any with the needed columns"}}},
                "params": {"type": "object", "description": "the kind's params schema (JSON Schema 2020-12)"},
            },
        }),
    );
    add_schema::<crate::sweep::SweepSpec>(&mut c);
    add_schema::<crate::sweep::SweepResult>(&mut c);
    add_schema::<super::views::Job>(&mut c);
    add_schema::<super::views::Dataset>(&mut c);
    add_schema::<super::views::Model>(&mut c);
    add_schema::<crate::models::NewModel>(&mut c);
    add_schema::<crate::predict::FormulaPredictRequest>(&mut c);
    c
}

fn json_body(schema: Value) -> Value {
    json!({"required": true, "content": {"application/json": {"schema": schema}}})
}

/// The request body of every POST, by path.
fn request_body(path: &str) -> Option<Value> {
    Some(match path {
        "/api/v1/jobs" => json_body(component("JobSpec")),
        "/api/v1/datasets" => json!({
            "required": true,
            "description": "The CSV of data-format.md, raw (metadata in the query) or multipart with the metadata first.",
            "content": {
                "text/csv": {"schema": {"type": "string"}},
                "application/octet-stream": {"schema": {"type": "string", "contentMediaType": "application/octet-stream"}},
                "multipart/form-data": {"schema": {
                    "type": "object",
                    "required": ["meta", "csv"],
                    "properties": {
                        "meta": {"type": "string", "description": "JSON: name, kind, and engine (a built-in name) or meta (engine metadata)"},
                        "csv": {"type": "string", "contentMediaType": "text/csv"},
                    },
                }},
            },
        }),
        "/api/v1/jobs/{id}/cancel" => json!({
            "required": false,
            "description": "None needed; a body is ignored.",
            "content": {"application/json": {"schema": {"type": "object"}}},
        }),
        "/api/v1/jobs/{id}/predict" => json_body(component("FormulaPredictRequest")),
        "/api/v1/models" => json_body(component("NewModel")),
        "/api/v1/models/{id}/predict" => json_body(json!({
            "type": "object", "required": ["dataset"], "additionalProperties": false,
            "properties": {"dataset": {"type": "string", "description": "the dataset id to predict for"},
                           "format": {"type": "string", "enum": ["json", "csv"], "default": "json",
                                      "description": "csv: the predictions as CSV (also with Accept: text/csv)"}},
        })),
        _ => return None,
    })
}

/// The content of a success response that is not JSON, by path.
fn success_content(path: &str) -> Option<Value> {
    let text = |t: &str| json!({ t: {"schema": {"type": "string"}} });
    Some(match path {
        "/api/v1/datasets/{id}/csv" => text("text/csv"),
        "/api/v1/jobs/{id}/events" => text("text/event-stream"),
        "/api/v1/jobs/{id}/predict" => json!({
            "application/json": {"schema": {"type": "object", "description": "formula, variables, parameters, predicted, outside_validity_box, rows_outside, validity_box"}},
            "text/csv": {"schema": {"type": "string", "description": "with format csv: point_id, the inputs, predicted, outside_validity_box"}},
        }),
        "/api/v1/models/{id}/predict" => json!({
            "application/json": {"schema": {"type": "object", "description": "per-row predictions of every output, with the quasi-static estimate beside"}},
            "text/csv": {"schema": {"type": "string", "description": "with format csv or Accept: text/csv: point_id, t, c_m, p_mf, then per output <output>_est, <output>_qs, gamma_<output>"}},
        }),
        "/api/v1/jobs/{id}/base_maps" => json!({
            "text/csv": {"schema": {"type": "string", "description": "one row per grid point: the two axes, c_m, p_mf, inside, one column per base map"}},
            "application/x-dcm": {"schema": {"type": "string", "description": "ASAM DCM 2.0, one KENNFELD per base map"}},
        }),
        "/api/v1/models/{id}/code" => text("text/x-csrc"),
        _ => return None,
    })
}

/// The schema of a success response, by path and method (absent: left as utoipa wrote it).
fn success_schema(path: &str, method: &str) -> Option<Value> {
    Some(match (path, method) {
        ("/api/v1/models", "post") | ("/api/v1/models/{id}", "get") => component("Model"),
        ("/api/v1/models", "get") => {
            json!({"type": "object", "properties": {"models": {"type": "array", "items": component("Model")}}})
        }
        ("/api/v1/models/{id}/predict", "post") => json!({
            "type": "object",
            "description": "per-row predictions of every output, with the quasi-static estimate beside; each output's `validity` flags the rows outside the model's validity region (`outside`, `rows_by_reason`: `region` or a formula input, `rows_outside`, `share_outside`)",
        }),
        ("/api/v1/engines", "get") => {
            json!({"type": "object", "properties": {"engines": {"type": "array", "items": {
            "type": "object", "properties": {"name": {"type": "string"}, "meta": {"type": "object", "description": "engine metadata (data-format.md)"}}}}}})
        }
        ("/healthz", "get") => {
            json!({"type": "object", "properties": {"status": {"type": "string", "const": "ok"}}})
        }
        ("/api/v1/openapi.json", "get") => {
            json!({"type": "object", "description": "this document"})
        }
        ("/api/v1/jobs", "post")
        | ("/api/v1/jobs/{id}", "get")
        | ("/api/v1/jobs/{id}/cancel", "post") => component("Job"),
        ("/api/v1/jobs", "get") => {
            json!({"type": "object", "properties": {"jobs": {"type": "array", "items": component("Job")}}})
        }
        ("/api/v1/datasets", "post") | ("/api/v1/datasets/{id}", "get") => component("Dataset"),
        ("/api/v1/datasets", "get") => {
            json!({"type": "object", "properties": {"datasets": {"type": "array", "items": component("Dataset")}}})
        }
        ("/api/v1/kinds", "get") => {
            json!({"type": "object", "properties": {"kinds": {"type": "array", "items": component("KindContract")}}})
        }
        ("/api/v1/kinds/{kind}", "get") => component("KindContract"),
        ("/api/v1/jobs/{id}/result", "get") => json!({
            "description": "The result of the job's kind (`<Kind>Result`), with `produced_datasets` naming the datasets it stored. A number that is not finite (NaN, e.g. an R² without validation rows) is sent as null.",
            "anyOf": JobKind::ALL.iter().map(|&k| schema::result_ref(k))
                .chain([component("SweepResult")]).collect::<Vec<_>>(),
        }),
        _ => return None,
    })
}

/// Adds the components, request bodies and response schemas to utoipa's document.
pub fn complete(doc: &mut Value) {
    let schemas = components();
    let c = doc
        .as_object_mut()
        .expect("an OpenAPI document is an object")
        .entry("components")
        .or_insert_with(|| json!({}));
    let existing = c
        .as_object_mut()
        .expect("components is an object")
        .entry("schemas")
        .or_insert_with(|| json!({}));
    if let Value::Object(m) = existing {
        m.extend(schemas);
    }
    let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) else {
        return;
    };
    for (path, ops) in paths.iter_mut() {
        let Some(ops) = ops.as_object_mut() else {
            continue;
        };
        for (method, op) in ops.iter_mut() {
            if method == "post"
                && let Some(body) = request_body(path)
            {
                op["requestBody"] = body;
            }
            let success = success_schema(path, method);
            let content = success_content(path);
            let Some(responses) = op.get_mut("responses").and_then(Value::as_object_mut) else {
                continue;
            };
            for (status, r) in responses.iter_mut() {
                let code: u16 = status.parse().unwrap_or(0);
                if let Some(c) = &content
                    && (200..=299).contains(&code)
                {
                    r["content"] = c.clone();
                    continue;
                }
                let schema = match code {
                    400.. => Some(component("Error")),
                    200..=299 if code != 204 => success.clone(),
                    _ => None,
                };
                if let Some(schema) = schema {
                    r["content"] = json!({"application/json": {"schema": schema}});
                }
            }
        }
    }
}
