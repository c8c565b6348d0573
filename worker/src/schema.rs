//! JSON Schemas of the parameter fields whose types are too large to describe field by field
//! (a full engine parameter set, a frozen emission model): the params types derive
//! `schemars::JsonSchema` and point these fields here with `#[schemars(schema_with = ...)]`.
//! The server serves the schemas; the worker itself reads no JSON.

use schemars::{Schema, SchemaGenerator, json_schema};

/// The schema keyword that marks a params field as a model reference: the server replaces a
/// stored model's id there by the model's frozen spec at submission.
pub const MODEL_REFERENCE: &str = "x-calib-model-reference";

/// Beside [`MODEL_REFERENCE`]: the strings the field takes that are names, not model ids.
pub const MODEL_NAMES: &str = "x-calib-model-names";

/// `simulate`'s `engine`: a built-in engine name or a full engine parameter object.
pub fn engine(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "description": "A built-in engine (`light_duty`, `heavy_duty`) or a full engine parameter object (the mean-value engine model's parameters, as a built-in engine's).",
        "default": "light_duty",
        "anyOf": [
            {"type": "string", "enum": ["light_duty", "heavy_duty"]},
            {"type": "object"}
        ]
    })
}

/// A raw emission model: a stored model's id (the server inlines its spec at submission) or
/// the frozen spec itself.
pub fn model(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "description": "A model id (`mdl_...`, see /api/v1/models; the server inlines the model's spec at submission) or a frozen model spec object.",
        "anyOf": [{"type": "string", "minLength": 1}, {"type": "object"}],
        MODEL_REFERENCE: true
    })
}

/// An optional [`model`].
pub fn optional_model(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "description": "A model id (`mdl_...`) with `phi_b50` / `phi_b90` outputs or a frozen model spec object; absent: the measured combustion columns are used.",
        "anyOf": [{"type": "string", "minLength": 1}, {"type": "object"}, {"type": "null"}],
        MODEL_REFERENCE: true
    })
}

/// `optimize`'s `emission_model`: `ground_truth`, a model id or a frozen model spec.
pub fn emission_model(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "description": "`ground_truth` (the virtual engine's own NOx and PM), a model id (`mdl_...`) or a frozen model spec object.",
        "default": crate::optimize::params::GROUND_TRUTH,
        "anyOf": [{"type": "string", "minLength": 1}, {"type": "object"}],
        MODEL_REFERENCE: true,
        MODEL_NAMES: [crate::optimize::params::GROUND_TRUTH]
    })
}
