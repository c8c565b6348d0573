//! The gRPC door (`calib.v1.Calibration`): the same [`Service`] operations as REST, with
//! proto messages converted here and errors mapped to status codes.

use std::pin::Pin;

use calib_proto as pb;
use calib_proto::calibration_server::Calibration;
use futures_util::{Stream, StreamExt};
use serde_json::{Value, json};
use tonic::{Request, Response, Status, Streaming};

use calib_worker::job::JobResult;
use calib_worker::optimize::cost::TotalsRow;
use calib_worker::vsensor::{ErrorFigures, Signal};

use crate::error::Error;
use crate::events;
use crate::results::{self, StoredResult};
use crate::service::{Service, UploadMeta};
use crate::store::datasets::DatasetRecord;
use crate::store::jobs::JobRecord;

pub struct Grpc {
    pub service: Service,
}

/// A service error as a gRPC status, with the message REST gives (and the field appended).
pub fn status(e: Error) -> Status {
    let mut msg = e.to_string();
    if let Some(f) = e.field() {
        msg = format!("{msg} [field {f}]");
    }
    match e {
        Error::Malformed(_) | Error::Csv(_) => Status::invalid_argument(msg),
        Error::Invalid(e) if e.unknown_id.is_some() => Status::not_found(msg),
        Error::Invalid(_) => Status::invalid_argument(msg),
        Error::NotFound { .. } => Status::not_found(msg),
        Error::Conflict { .. } => Status::failed_precondition(msg),
        Error::TooLarge { .. } | Error::StorageFull => Status::resource_exhausted(msg),
        Error::Busy { .. } => Status::unavailable(msg),
        Error::TimedOut { .. } => Status::deadline_exceeded(msg),
        Error::Internal => Status::internal(msg),
    }
}

/// A refused message of a client stream as the error the upload answers with.
fn stream_error(s: Status) -> Error {
    let message = s.message().to_string();
    match s.code() {
        tonic::Code::ResourceExhausted => Error::TooLarge {
            message,
            details: json!({}),
        },
        tonic::Code::DeadlineExceeded => Error::TimedOut {
            message,
            details: json!({}),
        },
        _ => Error::Malformed(message),
    }
}

/// tonic's own refusals with the codes of docs/api.md: a message that does not decode is
/// INVALID_ARGUMENT (tonic says INTERNAL), one over the size limit RESOURCE_EXHAUSTED
/// (tonic says OUT_OF_RANGE). Every other status is kept.
pub fn normalize(s: Status) -> Status {
    match (s.code(), s.message()) {
        (tonic::Code::Internal, m) if m.starts_with("failed to decode Protobuf message") => {
            Status::invalid_argument(format!("malformed protobuf: {m}"))
        }
        (tonic::Code::OutOfRange, m) if m.contains("message length too large") => {
            Status::resource_exhausted(m.to_string())
        }
        _ => s,
    }
}

fn meta_to_pb(m: &calib_worker::meta::EngineMeta) -> pb::EngineMeta {
    pb::EngineMeta {
        name: m.name.clone(),
        displacement: m.displacement,
        stroke: m.stroke,
        cylinders: m.cylinders,
        compression_ratio: m.compression_ratio,
        lower_heating_value: Some(m.lower_heating_value),
        stoich_afr: Some(m.stoich_afr),
    }
}

fn dataset_to_pb(r: &DatasetRecord, with_stats: bool, existing: bool) -> pb::Dataset {
    pb::Dataset {
        id: r.id.clone(),
        name: r.name.clone(),
        kind: r.kind.as_str().into(),
        rows: r.rows,
        columns: r.columns.clone(),
        sha256: r.sha256.clone(),
        created_at: r.created_at.clone(),
        meta: r.meta.as_ref().map(meta_to_pb),
        stats: if with_stats {
            r.stats
                .iter()
                .filter_map(|(n, s)| {
                    s.map(|s| pb::ColumnStats {
                        name: n.clone(),
                        min: s.min,
                        max: s.max,
                        mean: s.mean,
                        unit: calib_worker::csv::unit_of(n).unwrap_or_default().into(),
                    })
                })
                .collect()
        } else {
            vec![]
        },
        bytes: r.bytes,
        source_job: r.source_job.clone(),
        existing,
    }
}

fn progress_to_pb(v: &Value) -> pb::Progress {
    pb::Progress {
        fraction: v.get("fraction").and_then(Value::as_f64).unwrap_or(0.0),
        phase: v.get("phase").and_then(Value::as_str).unwrap_or("").into(),
        message: v
            .get("message")
            .and_then(Value::as_str)
            .unwrap_or("")
            .into(),
        metrics: v
            .get("metrics")
            .and_then(Value::as_object)
            .map(|m| {
                m.iter()
                    .filter_map(|(k, v)| Some((k.clone(), v.as_f64()?)))
                    .collect()
            })
            .unwrap_or_default(),
    }
}

fn job_to_pb(j: &JobRecord) -> pb::Job {
    pb::Job {
        id: j.id.clone(),
        kind: j.kind.clone(),
        state: j.state.as_str().into(),
        progress: Some(progress_to_pb(&j.progress)),
        attempts: j.attempts,
        created_at: j.created_at.clone(),
        started_at: j.started_at.clone(),
        finished_at: j.finished_at.clone(),
        error: j.error.clone(),
        datasets: j.datasets.clone(),
        claimed_by: j.claimed_by.clone(),
        parent: j.parent.clone(),
    }
}

/// Inserts `value` under `key` when present.
fn put<T: serde::Serialize>(p: &mut Value, key: &str, value: Option<T>) {
    if let Some(v) = value {
        p[key] = json!(v);
    }
}

/// Merges the `extra_json` object of a typed message into its params; typed fields win.
fn merge_extra(p: &mut Value, extra: &str) -> Result<(), Status> {
    if extra.trim().is_empty() {
        return Ok(());
    }
    let extra: Value = serde_json::from_str(extra).map_err(|e| {
        Status::invalid_argument(format!("extra_json is not JSON: {e} [field params]"))
    })?;
    let Value::Object(extra) = extra else {
        return Err(Status::invalid_argument(
            "extra_json must be a JSON object [field params]",
        ));
    };
    for (k, v) in extra {
        if p.get(&k).is_some() {
            return Err(Status::invalid_argument(format!(
                "`{k}` is set both as a field and in extra_json [field params.{k}]"
            )));
        }
        p[k] = v;
    }
    Ok(())
}

/// An object of the fields that are set.
fn set_fields<const N: usize>(fields: [(&str, Option<Value>); N]) -> Value {
    Value::Object(
        fields
            .into_iter()
            .filter_map(|(k, v)| Some((k.to_string(), v?)))
            .collect(),
    )
}

fn signal_json(s: pb::Signal) -> Value {
    match s.value {
        Some(pb::signal::Value::Constant(c)) => json!(c),
        Some(pb::signal::Value::Trajectory(t)) => {
            let mut v = json!({"t": t.t, "v": t.v});
            put(&mut v, "interp", t.interp);
            v
        }
        None => Value::Null, // refused by the params' parser: a signal needs a value
    }
}

fn signals_json(i: pb::InputSignals) -> Value {
    let s = |x: Option<pb::Signal>| x.map(signal_json);
    set_fields([
        ("u_vtg", s(i.u_vtg)),
        ("u_egr", s(i.u_egr)),
        ("u_thr", s(i.u_thr)),
        ("p_f", s(i.p_f)),
        ("u_soi", s(i.u_soi)),
        ("m_f", s(i.m_f)),
        ("torque", s(i.torque)),
    ])
}

fn noise_json(n: pb::NoiseModel) -> Value {
    let f = |x: Option<f64>| x.map(|x| json!(x));
    set_fields([
        ("pressure_rel", f(n.pressure_rel)),
        ("temperature_abs", f(n.temperature_abs)),
        ("flow_rel", f(n.flow_rel)),
        ("nox_rel", f(n.nox_rel)),
        ("nox_abs_ppm", f(n.nox_abs_ppm)),
        ("fsn_rel", f(n.fsn_rel)),
        ("fsn_abs", f(n.fsn_abs)),
        ("angle_abs", f(n.angle_abs)),
        ("late_angle_abs", f(n.late_angle_abs)),
        ("estimate_rel", f(n.estimate_rel)),
        ("t90_nox", f(n.t90_nox)),
        ("t90_pm", f(n.t90_pm)),
    ])
}

fn cost_json(c: pb::CostSpec) -> Value {
    let f = |x: Option<f64>| x.map(|x| json!(x));
    match c.cost {
        Some(pb::cost_spec::Cost::Emissions(e)) => {
            let mut v = set_fields([
                ("w", f(e.w)),
                ("standard", e.standard.map(Value::from)),
                ("vehicle", e.vehicle.map(Value::from)),
            ]);
            v["type"] = json!("emissions");
            v
        }
        Some(pb::cost_spec::Cost::Driveability(d)) => {
            let mut v = set_fields([("w1", f(d.w1)), ("w2", f(d.w2))]);
            v["type"] = json!("driveability");
            v
        }
        None => json!({}), // refused by the params' parser: a cost needs its type
    }
}

fn constraints_json(c: pb::PathConstraints) -> Value {
    let f = |x: Option<f64>| x.map(|x| json!(x));
    set_fields([
        ("lambda_min", f(c.lambda_min)),
        ("p_exh_max", f(c.p_exh_max)),
        ("omega_tc_max", f(c.omega_tc_max)),
        ("surge_margin_min", f(c.surge_margin_min)),
        ("weight", f(c.weight)),
    ])
}

/// A typed gRPC spec as the JSON spec REST takes, so both are validated by one path.
pub fn spec_to_json(spec: pb::JobSpec) -> Result<Value, Status> {
    use pb::job_spec::Params;
    let mut p = json!({});
    let kind = match spec.params {
        Some(Params::Qss(q)) => {
            if !q.outputs.is_empty() {
                p["outputs"] = json!(q.outputs);
            }
            put(&mut p, "candidates", q.candidates.map(|c| c.values));
            put(&mut p, "grid", q.grid);
            "qss"
        }
        Some(Params::Ivs(q)) => {
            p["target"] = json!(q.target);
            put(&mut p, "candidates", q.candidates.map(|c| c.values));
            put(&mut p, "always_in", q.always_in.map(|c| c.values));
            put(&mut p, "n_desired", q.n_desired);
            put(&mut p, "population", q.population);
            put(&mut p, "generations", q.generations);
            put(&mut p, "hidden_neurons", q.hidden_neurons);
            put(&mut p, "restarts", q.restarts);
            put(&mut p, "train_fraction", q.train_fraction);
            put(&mut p, "split_column", q.split_column);
            put(&mut p, "folds", q.folds);
            put(&mut p, "mutation", q.mutation);
            if !q.costs.is_empty() {
                p["costs"] = json!(q.costs);
            }
            put(&mut p, "elite_fraction", q.elite_fraction);
            put(&mut p, "crossover_fraction", q.crossover_fraction);
            put(&mut p, "top_k", q.top_k);
            put(&mut p, "max_epochs", q.max_epochs);
            put(&mut p, "max_fail", q.max_fail);
            merge_extra(&mut p, &q.extra_json)?;
            "ivs"
        }
        Some(Params::Sr(q)) => {
            p["target"] = json!(q.target);
            p["inputs"] = json!(q.inputs);
            if !q.functions.is_empty() {
                p["functions"] = json!(q.functions);
            }
            put(&mut p, "population", q.population);
            put(&mut p, "generations", q.generations);
            put(&mut p, "max_nodes", q.max_nodes);
            put(&mut p, "max_params", q.max_params);
            put(&mut p, "initial_max_depth", q.initial_max_depth);
            put(&mut p, "local_search", q.local_search);
            put(&mut p, "train_fraction", q.train_fraction);
            put(&mut p, "time_limit_s", q.time_limit_s);
            put(&mut p, "target_mse", q.target_mse);
            put(&mut p, "formula", q.formula);
            put(&mut p, "local_search_iterations", q.local_search_iterations);
            put(&mut p, "test_fraction", q.test_fraction);
            put(&mut p, "refuse_invalid", q.refuse_invalid);
            put(&mut p, "validity_margin", q.validity_margin);
            put(&mut p, "folds", q.folds);
            match (q.split, q.split_column) {
                (Some(_), Some(_)) => {
                    return Err(Status::invalid_argument(
                        "give split or split_column, not both [field params.split]",
                    ));
                }
                (split, column) => {
                    put(&mut p, "split", split);
                    put(&mut p, "split", column.map(|c| json!({"column": c})));
                }
            }
            if !q.lags.is_empty() {
                let lags: std::collections::BTreeMap<String, Vec<u32>> =
                    q.lags.into_iter().map(|(k, l)| (k, l.values)).collect();
                p["lags"] = json!(lags);
            }
            if !q.formula_parameters.is_empty() {
                p["formula_parameters"] = json!(q.formula_parameters);
            }
            if !q.train_fractions.is_empty() {
                p["train_fractions"] = json!(q.train_fractions);
            }
            put(&mut p, "tournament_size", q.tournament_size);
            put(&mut p, "elite", q.elite);
            put(&mut p, "crossover_probability", q.crossover_probability);
            put(
                &mut p,
                "point_mutation_probability",
                q.point_mutation_probability,
            );
            put(&mut p, "linear_scaling", q.linear_scaling);
            put(&mut p, "weighted_variables", q.weighted_variables);
            put(&mut p, "search_rows", q.search_rows);
            put(&mut p, "simplify_tolerance", q.simplify_tolerance);
            put(&mut p, "selection_tolerance", q.selection_tolerance);
            put(
                &mut p,
                "selection_standard_errors",
                q.selection_standard_errors,
            );
            merge_extra(&mut p, &q.extra_json)?;
            "sr"
        }
        Some(Params::Simulate(q)) => {
            put(&mut p, "engine", q.engine);
            put(&mut p, "speed", q.speed);
            put(&mut p, "duration", q.duration);
            put(&mut p, "output_rate", q.output_rate);
            put(&mut p, "inputs", q.inputs.map(signals_json));
            put(
                &mut p,
                "ecu",
                q.ecu
                    .map(|e| json!({"load_torque": e.load_torque.map(signal_json)})),
            );
            merge_extra(&mut p, &q.extra_json)?;
            "simulate"
        }
        Some(Params::Vsensor(q)) => {
            p["model"] = json!(q.model);
            put(&mut p, "combustion_model", q.combustion_model);
            put(&mut p, "engine", q.engine);
            put(&mut p, "output_rate_hz", q.output_rate_hz);
            put(&mut p, "allow_engine_mismatch", q.allow_engine_mismatch);
            put(
                &mut p,
                "charge",
                q.charge.map(|c| {
                    json!({"k_lambda": c.k_lambda, "kappa_vol": c.kappa_vol, "intake_volume": c.intake_volume,
                           "r_air": c.r_air, "r_exh": c.r_exh, "delays_deg": c.delays_deg})
                }),
            );
            put(
                &mut p,
                "filter",
                q.filter
                    .map(|f| set_fields([("window_s", f.window_s.map(|w| json!(w)))])),
            );
            merge_extra(&mut p, &q.extra_json)?;
            "vsensor"
        }
        Some(Params::Optimize(q)) => {
            put(&mut p, "engine", q.engine);
            put(&mut p, "case", q.case);
            if !q.inputs.is_empty() {
                p["inputs"] = json!(q.inputs);
            }
            if !q.window.is_empty() {
                p["window"] = json!(q.window);
            }
            put(&mut p, "grid", q.grid);
            put(&mut p, "max_iterations", q.max_iterations);
            put(&mut p, "emission_model", q.emission_model);
            put(
                &mut p,
                "transient",
                q.transient.map(|t| {
                    json!({"speed_rpm": t.speed_rpm, "load_from": t.load_from, "load_to": t.load_to,
                           "t_step": t.t_step, "duration": t.duration})
                }),
            );
            if !q.bounds.is_empty() {
                let bounds: std::collections::BTreeMap<String, [f64; 2]> = q
                    .bounds
                    .into_iter()
                    .map(|(k, b)| (k, [b.lower, b.upper]))
                    .collect();
                p["bounds"] = json!(bounds);
            }
            if !q.grids.is_empty() {
                p["grids"] = json!(q.grids);
            }
            put(&mut p, "cost", q.cost.map(cost_json));
            put(&mut p, "cost_interval", q.cost_interval);
            put(&mut p, "constraints", q.constraints.map(constraints_json));
            put(&mut p, "gradient", q.gradient);
            put(&mut p, "tail", q.tail);
            merge_extra(&mut p, &q.extra_json)?;
            "optimize"
        }
        Some(Params::Testbench(q)) => {
            if !q.engines.is_empty() {
                p["engines"] = json!(q.engines);
            }
            put(&mut p, "static_set", q.static_set);
            put(&mut p, "transients", q.transients);
            put(&mut p, "noise", q.noise.map(noise_json));
            merge_extra(&mut p, &q.extra_json)?;
            "testbench"
        }
        None => {
            return Err(Status::invalid_argument(
                "params: one of the job kinds must be set [field params]",
            ));
        }
    };
    let mut v = json!({"kind": kind, "datasets": spec.datasets, "params": p});
    put(&mut v, "seed", spec.seed);
    if let Some(sw) = spec.sweep {
        let mut s = json!({});
        if !sw.seeds.is_empty() {
            s["seeds"] = json!(sw.seeds);
        }
        if !sw.inputs.is_empty() {
            s["inputs"] = json!(sw.inputs.into_iter().map(|l| l.values).collect::<Vec<_>>());
        }
        if let Some(f) = sw.ivs_front {
            let mut front = json!({"job": f.job});
            put(&mut front, "top", f.top);
            if !f.sizes.is_empty() {
                front["sizes"] = json!(f.sizes);
            }
            s["ivs_front"] = front;
        }
        v["sweep"] = s;
    }
    Ok(v)
}

/// The finite numbers by name (a non-finite one, stored as `null`, is left out).
fn finite<'a>(
    entries: impl IntoIterator<Item = (&'a str, f64)>,
) -> std::collections::HashMap<String, f64> {
    entries
        .into_iter()
        .filter(|(_, x)| x.is_finite())
        .map(|(k, x)| (k.to_string(), x))
        .collect()
}

/// A percentage row of the optimizer's totals (empty if there is none).
fn percents(rows: Option<&[TotalsRow]>) -> std::collections::HashMap<String, f64> {
    rows.and_then(|r| r.get(1))
        .map_or_else(Default::default, |r| {
            let p = &r.percent;
            finite([
                ("m_f", p.m_f),
                ("m_nox", p.m_nox),
                ("m_pm", p.m_pm),
                ("e_mech", p.e_mech),
            ])
        })
}

/// The typed summary of a result, per kind.
fn summary(stored: &StoredResult) -> Option<pb::job_result::Summary> {
    use pb::job_result::Summary;
    let produced = || stored.produced.iter().map(|d| d.id.clone()).collect();
    Some(match &stored.result {
        JobResult::Qss(r) => Summary::Qss(pb::QssSummary {
            derived_datasets: produced(),
            base_map_points: r.points.len() as u32,
            columns: r.maps.iter().map(|m| m.column.clone()).collect(),
        }),
        JobResult::Ivs(r) => Summary::Ivs(pb::IvsSummary {
            best_inputs: r.best.inputs.clone(),
            best_fitness: r.best.fitness,
            networks_trained: r.networks_trained as u64,
            cache_hits: r.cache_hits as u64,
        }),
        JobResult::Sr(r) => Summary::Sr(pb::SrSummary {
            formula: r.formula.text.clone(),
            sympy: r.formula.sympy.clone(),
            latex: r.formula.latex.clone(),
            validation_r2: r
                .datasets
                .iter()
                .map(|d| d.validation.as_ref().map_or(f64::NAN, |v| v.r2))
                .collect(),
        }),
        JobResult::Simulate(r) => Summary::Simulate(pb::SimulateSummary {
            m_f_g: r.totals.m_f,
            m_nox_g: r.totals.m_nox,
            m_pm_mg: r.totals.m_pm,
            e_mech_kj: r.totals.e_mech,
        }),
        JobResult::Vsensor(r) => {
            let per_signal =
                |figures: fn(&Signal) -> Option<&ErrorFigures>| {
                    finite(r.signals.iter().filter_map(|s| {
                        Some((s.name.as_str(), figures(s)?.integral_relative_error))
                    }))
                };
            Summary::Vsensor(pb::VsensorSummary {
                integral_relative_error: per_signal(|s| s.error.as_ref()),
                quasi_static_integral_error: per_signal(|s| s.quasi_static_error.as_ref()),
            })
        }
        JobResult::Optimize(r) => Summary::Optimize(pb::OptimizeSummary {
            reference_cost: r.reference_cost,
            optimized_cost: r.optimized_cost,
            percent_of_reference: percents(Some(&r.totals)),
            ground_truth_percent_of_reference: percents(r.totals_ground_truth.as_deref()),
            iterations: r.iterations as u32,
            evaluations: r.evaluations as u32,
            termination: serde_json::to_value(r.termination)
                .ok()
                .and_then(|t| t.as_str().map(String::from))
                .unwrap_or_default(),
        }),
        JobResult::Testbench(_) => Summary::Testbench(pb::TestbenchSummary {
            datasets: produced(),
        }),
        #[allow(unreachable_patterns)]
        _ => return None,
    })
}

fn model_to_pb(m: &crate::store::models::ModelRecord) -> pb::Model {
    pb::Model {
        id: m.id.clone(),
        name: m.name.clone(),
        created_at: m.created_at.clone(),
        sources_json: m.sources.to_string(),
        spec_json: m.spec_json.clone(),
        validity_json: crate::models::validity_of(m)
            .and_then(|v| serde_json::to_string(&v).ok())
            .unwrap_or_default(),
    }
}

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::JobEvent, Status>> + Send>>;

#[tonic::async_trait]
impl Calibration for Grpc {
    async fn upload_dataset(
        &self,
        request: Request<Streaming<pb::UploadChunk>>,
    ) -> Result<Response<pb::Dataset>, Status> {
        use pb::upload_chunk::Part;
        let mut stream = request.into_inner();
        let first = stream
            .message()
            .await
            .map_err(normalize)?
            .ok_or_else(|| Status::invalid_argument("empty upload stream"))?;
        let Some(Part::Meta(meta)) = first.part else {
            return Err(Status::invalid_argument(
                "the first chunk must carry the metadata",
            ));
        };
        let (engine, meta_json) = match meta.engine_ref {
            Some(pb::upload_meta::EngineRef::Engine(e)) => (Some(e), None),
            Some(pb::upload_meta::EngineRef::Meta(m)) => {
                let mut v = json!({"name": m.name, "displacement": m.displacement, "stroke": m.stroke,
                    "cylinders": m.cylinders, "compression_ratio": m.compression_ratio});
                if let Some(h) = m.lower_heating_value {
                    v["lower_heating_value"] = json!(h);
                }
                if let Some(a) = m.stoich_afr {
                    v["stoich_afr"] = json!(a);
                }
                (None, Some(v))
            }
            None => (None, None),
        };
        let up = UploadMeta {
            name: meta.name,
            kind: meta.kind,
            engine,
            meta: meta_json,
        };
        let chunks: crate::upload::Chunks<'_> = Box::pin(futures_util::stream::unfold(
            stream,
            |mut stream| async move {
                loop {
                    let item = match stream.message().await {
                        Ok(Some(pb::UploadChunk {
                            part: Some(Part::Data(d)),
                        })) => Ok(axum::body::Bytes::from(d)),
                        Ok(Some(pb::UploadChunk {
                            part: Some(Part::Meta(_)),
                        })) => Err(Error::malformed(
                            "metadata may only come in the first chunk",
                        )),
                        Ok(Some(pb::UploadChunk { part: None })) => continue,
                        Ok(None) => return None,
                        Err(e) => Err(stream_error(normalize(e))),
                    };
                    return Some((item, stream));
                }
            },
        ));
        let (rec, existed) = self.service.upload(up, chunks).await.map_err(status)?;
        Ok(Response::new(dataset_to_pb(&rec, true, existed)))
    }

    async fn list_datasets(
        &self,
        _: Request<pb::ListDatasetsRequest>,
    ) -> Result<Response<pb::ListDatasetsResponse>, Status> {
        let all = self.service.datasets().await.map_err(status)?;
        Ok(Response::new(pb::ListDatasetsResponse {
            datasets: all.iter().map(|r| dataset_to_pb(r, false, false)).collect(),
        }))
    }

    async fn get_dataset(
        &self,
        request: Request<pb::DatasetRef>,
    ) -> Result<Response<pb::Dataset>, Status> {
        let rec = self
            .service
            .dataset(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(dataset_to_pb(&rec, true, false)))
    }

    async fn delete_dataset(
        &self,
        request: Request<pb::DatasetRef>,
    ) -> Result<Response<pb::DeleteDatasetResponse>, Status> {
        self.service
            .delete_dataset(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(pb::DeleteDatasetResponse {}))
    }

    async fn submit_job(&self, request: Request<pb::JobSpec>) -> Result<Response<pb::Job>, Status> {
        let spec = spec_to_json(request.into_inner())?;
        let job = self.service.submit(spec).await.map_err(status)?;
        Ok(Response::new(job_to_pb(&job)))
    }

    async fn get_job(&self, request: Request<pb::JobRef>) -> Result<Response<pb::Job>, Status> {
        let job = self
            .service
            .job(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(job_to_pb(&job)))
    }

    async fn list_jobs(
        &self,
        request: Request<pb::ListJobsRequest>,
    ) -> Result<Response<pb::ListJobsResponse>, Status> {
        let q = request.into_inner();
        let jobs = self
            .service
            .jobs_where(q.state.as_deref(), q.kind.as_deref(), q.parent.as_deref())
            .await
            .map_err(status)?;
        Ok(Response::new(pb::ListJobsResponse {
            jobs: jobs.iter().map(job_to_pb).collect(),
        }))
    }

    async fn cancel_job(&self, request: Request<pb::JobRef>) -> Result<Response<pb::Job>, Status> {
        let job = self
            .service
            .cancel(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(job_to_pb(&job)))
    }

    type WatchJobStream = EventStream;

    async fn watch_job(
        &self,
        request: Request<pb::JobRef>,
    ) -> Result<Response<Self::WatchJobStream>, Status> {
        let id = request.into_inner().id;
        self.service.job(&id).await.map_err(status)?;
        let stream = events::watch(&self.service.hub, &id, 0).map(|ev| {
            let data: Value = serde_json::from_str(&ev.data).unwrap_or_default();
            let event = if ev.event == "state" {
                pb::job_event::Event::State(
                    data.get("state")
                        .and_then(Value::as_str)
                        .unwrap_or("")
                        .to_string(),
                )
            } else {
                pb::job_event::Event::Progress(progress_to_pb(&data))
            };
            Ok(pb::JobEvent {
                seq: ev.seq,
                event: Some(event),
            })
        });
        Ok(Response::new(Box::pin(stream)))
    }

    async fn create_model(
        &self,
        request: Request<pb::NewModel>,
    ) -> Result<Response<pb::Model>, Status> {
        let m = request.into_inner();
        let src = |s: Option<pb::FormulaSource>| {
            s.map(|s| json!({"sr_job": s.sr_job, "dataset": s.dataset}))
        };
        let body = json!({"name": m.name, "qss_job": m.qss_job, "nox": src(m.nox), "pm": src(m.pm),
                          "phi_b50": src(m.phi_b50), "phi_b90": src(m.phi_b90)});
        let rec = self.service.create_model(body).await.map_err(status)?;
        Ok(Response::new(model_to_pb(&rec)))
    }

    async fn list_models(
        &self,
        _: Request<pb::ListModelsRequest>,
    ) -> Result<Response<pb::ListModelsResponse>, Status> {
        let all = self.service.models().await.map_err(status)?;
        Ok(Response::new(pb::ListModelsResponse {
            models: all.iter().map(model_to_pb).collect(),
        }))
    }

    async fn get_model(
        &self,
        request: Request<pb::ModelRef>,
    ) -> Result<Response<pb::Model>, Status> {
        let m = self
            .service
            .model(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(model_to_pb(&m)))
    }

    async fn delete_model(
        &self,
        request: Request<pb::ModelRef>,
    ) -> Result<Response<pb::DeleteModelResponse>, Status> {
        self.service
            .delete_model(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(pb::DeleteModelResponse {}))
    }

    async fn predict(
        &self,
        request: Request<pb::PredictRequest>,
    ) -> Result<Response<pb::Prediction>, Status> {
        let r = request.into_inner();
        let csv = match r.format.as_str() {
            "" | "json" => false,
            "csv" => true,
            other => {
                return Err(status(Error::invalid(
                    "format",
                    format!(
                        "format must be json or csv, got `{}`",
                        calib_worker::names::excerpt(other)
                    ),
                )));
            }
        };
        let v = self
            .service
            .predict(&r.model, &r.dataset)
            .await
            .map_err(status)?;
        let csv = if csv {
            self.service
                .predict_csv(&r.model, &r.dataset)
                .await
                .map_err(status)?
        } else {
            vec![]
        };
        let share_outside = calib_worker::qss::Output::ALL
            .iter()
            .filter_map(|o| {
                let share = v[o.column()]["validity"]["share_outside"].as_f64()?;
                Some((o.column().to_string(), share))
            })
            .collect();
        Ok(Response::new(pb::Prediction {
            prediction_json: v.to_string(),
            csv,
            share_outside,
        }))
    }

    async fn export_base_maps(
        &self,
        request: Request<pb::ExportBaseMapsRequest>,
    ) -> Result<Response<pb::ExportedFile>, Status> {
        let r = request.into_inner();
        let axis = |v: Vec<f64>| Some(v).filter(|v| !v.is_empty());
        let req = crate::exports::BaseMapRequest {
            format: Some(r.format).filter(|f| !f.is_empty()),
            axes: Some(r.axes).filter(|a| !a.is_empty()),
            n_e: axis(r.n_e),
            q_inj: axis(r.q_inj),
            c_m: axis(r.c_m),
            p_mf: axis(r.p_mf),
        };
        let f = self
            .service
            .export_base_maps(&r.job, req)
            .await
            .map_err(status)?;
        Ok(Response::new(exported(f)))
    }

    async fn export_model_code(
        &self,
        request: Request<pb::ModelRef>,
    ) -> Result<Response<pb::ExportedFile>, Status> {
        let f = self
            .service
            .export_model_code(&request.into_inner().id)
            .await
            .map_err(status)?;
        Ok(Response::new(exported(f)))
    }

    async fn predict_formula(
        &self,
        request: Request<pb::PredictFormulaRequest>,
    ) -> Result<Response<pb::FormulaPrediction>, Status> {
        let r = request.into_inner();
        let req = crate::predict::FormulaPredictRequest {
            dataset: r.dataset,
            parameters_from: r.parameters_from as usize,
            format: Some(r.format).filter(|f| !f.is_empty()),
        };
        let p = self
            .service
            .predict_formula(&r.job, req)
            .await
            .map_err(status)?;
        let v = &p.json;
        let strings = |key: &str| -> Vec<String> {
            v[key]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|s| Some(s.as_str()?.to_string()))
                        .collect()
                })
                .unwrap_or_default()
        };
        Ok(Response::new(pb::FormulaPrediction {
            formula: v["formula"].as_str().unwrap_or_default().into(),
            variables: strings("variables"),
            parameters: v["parameters"]
                .as_object()
                .map(|m| {
                    m.iter()
                        .filter_map(|(k, x)| Some((k.clone(), x.as_f64()?)))
                        .collect()
                })
                .unwrap_or_default(),
            predicted: v["predicted"]
                .as_array()
                .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
                .unwrap_or_default(),
            outside_validity_box: v["outside_validity_box"]
                .as_array()
                .map(|a| a.iter().map(|x| x.as_bool().unwrap_or(false)).collect())
                .unwrap_or_default(),
            rows_outside: v["rows_outside"].as_u64().unwrap_or(0) as u32,
            validity_box_source: v["validity_box_source"].as_str().unwrap_or_default().into(),
            prediction_json: v.to_string(),
            csv: p.csv.unwrap_or_default(),
        }))
    }

    async fn get_result(
        &self,
        request: Request<pb::JobRef>,
    ) -> Result<Response<pb::JobResult>, Status> {
        let id = request.into_inner().id;
        let (job, result_json) = self.service.result(&id).await.map_err(status)?;
        // A result that does not read back as its type (logged by `load`) still comes as JSON.
        // A sweep's result is gathered, not a kind's typed result: no summary.
        let summary = if job.kind == crate::store::sweeps::SWEEP_KIND {
            None
        } else {
            results::load(&job.kind, result_json.clone())
                .await
                .ok()
                .and_then(|stored| summary(&stored))
        };
        Ok(Response::new(pb::JobResult {
            id: job.id,
            kind: job.kind,
            result_json,
            summary,
        }))
    }
}

fn exported(f: crate::exports::ExportFile) -> pb::ExportedFile {
    pb::ExportedFile {
        filename: f.filename,
        content_type: f.content_type.to_string(),
        content: f.body,
    }
}
