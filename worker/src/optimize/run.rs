//! The `optimize` job: the reference run of the case, coarse-to-fine direct single shooting
//! (7.3.3) on the engine, and the result with trajectories, the totals table (Tables 7.5-7.7)
//! and the solver statistics.

use serde::{Deserialize, Serialize};

use super::cost::{TotalsRow, totals_table};
use super::engine::{EngineCase, EngineProblem, Series};
use super::params::{Case, Cost, OptimizeParams, OptimizeSpec};
use super::problem::{RefinementStage, TimeGrid, refine};
use super::solver::{SolverOptions, Termination};
use super::validity::OptimizeValidity;
use crate::meta::DatasetKind;
use crate::method::{DatasetInput, JobError, Method, NewDataset, Output};
use crate::mvem::EngineParams;
use crate::progress::Ctx;
use crate::spec::SpecError;
use crate::table::Table;

/// Result of an `optimize` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct OptimizeResult {
    pub engine: String,
    pub case: Case,
    /// The optimised inputs (docs/data-format.md names) in the order of the parameter vector.
    pub inputs: Vec<String>,
    pub cost_function: Cost,
    /// The reference (the ECU's commands replayed, see [`super::engine`]) and the optimised run,
    /// sampled every 10 ms on the same time axis.
    pub reference: Series,
    pub optimized: Series,
    /// Cost of the reference run and of the optimum (the reference is the start of the coarsest
    /// grid only up to its piecewise-constant sampling).
    pub reference_cost: f64,
    pub optimized_cost: f64,
    /// Rows "reference" and the optimised inputs, with percentages of the reference, over the
    /// optimisation window (what the cost integrates; Table 7.5's reference is that of its 2 s
    /// window, see [`super::cost`]).
    pub totals: Vec<TotalsRow>,
    /// The same rows over the whole simulated horizon (the effect of the window's inputs after
    /// it included).
    pub totals_horizon: Vec<TotalsRow>,
    /// With a fitted emission model (whose figures `totals` gives): the window rows by the
    /// virtual engine's own emissions, whether the optimum of the model helps the true engine.
    /// `None` with the ground truth.
    pub totals_ground_truth: Option<Vec<TotalsRow>>,
    /// The grids, coarse to fine, each with its solver statistics and cost history.
    pub stages: Vec<RefinementStage>,
    /// The final grid and the optimal parameters on it (input c, segment k at c * segments + k).
    pub grid: TimeGrid,
    pub q: Vec<f64>,
    pub iterations: usize,
    pub evaluations: usize,
    pub termination: Termination,
    /// With a fitted emission model: the samples of the reference and of the optimum outside
    /// the model's validity region, and the penalty their costs include
    /// ([`super::validity`]). `None` with the ground truth (and in results stored before).
    #[serde(default)]
    pub validity: Option<OptimizeValidity>,
}

/// The `optimize` kind.
pub struct Optimize;

impl Method for Optimize {
    const KIND: &'static str = "optimize";
    const DATASETS: (usize, usize) = (0, 0);
    type Params = OptimizeParams;
    type Result = OptimizeResult;

    fn validate(p: &OptimizeParams) -> Result<(), SpecError> {
        p.validate()
    }

    /// Runs a validated `optimize` job ([`optimize`] of the resolved spec, default solver
    /// settings; no inputs, no random draws).
    fn run(
        params: &OptimizeParams,
        _inputs: &[DatasetInput],
        _seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<OptimizeResult>, JobError> {
        let spec = params.resolve()?;
        let result = optimize(&spec, &SolverOptions::default(), ctx)?;
        let meta = EngineParams::builtin(&spec.engine).map(|p| p.meta());
        let n_e = spec.transient.speed_rpm;
        Ok(Output {
            datasets: vec![
                result.dataset(&result.optimized, "optimized", n_e, meta.clone()),
                result.dataset(&result.reference, "reference", n_e, meta),
            ],
            result,
        })
    }
}

impl OptimizeResult {
    /// One run's series as a `transient` dataset `<engine> optimize <label>` in the names and
    /// units of docs/data-format.md: `t` [s], `n_e` [rpm] (the case's constant speed), `m_f`
    /// [kg/s], `t_e` [N m], the commands `u_vtg`, `u_egr`, `u_thr` [-], `p_f_des` [Pa],
    /// `u_soi` [deg CA aTDC], the load torque `t_l` [N m], `p_2` [Pa], `egr_rate`, `lambda`
    /// [-], `nox` [kg/s], `pm` [FSN], `m_pm` [kg/s]; with a fitted model also its `nox_model`
    /// and `m_pm_model` [kg/s].
    pub fn dataset(
        &self,
        s: &Series,
        label: &str,
        n_e: f64,
        meta: Option<crate::meta::EngineMeta>,
    ) -> NewDataset {
        let scaled = |v: &[f64], f: f64| v.iter().map(|x| x * f).collect::<Vec<f64>>();
        let mut columns = vec![
            ("t", s.t.clone()),
            ("n_e", vec![n_e; s.t.len()]),
            ("m_f", scaled(&s.m_f, 1e-3)),
            ("t_e", s.torque.clone()),
            ("u_vtg", s.u_vtg.clone()),
            ("u_egr", s.u_egr.clone()),
            ("u_thr", s.u_thr.clone()),
            ("p_f_des", s.p_f_des.clone()),
            ("u_soi", s.u_soi.clone()),
            ("t_l", s.t_l.clone()),
            ("p_2", s.p_2.clone()),
            ("egr_rate", s.egr_rate.clone()),
            ("lambda", s.lambda.clone()),
            ("nox", scaled(&s.nox, 1e-3)),
            ("pm", s.fsn.clone()),
            ("m_pm", scaled(&s.pm, 1e-6)),
        ];
        if !s.nox_model.is_empty() {
            columns.push(("nox_model", scaled(&s.nox_model, 1e-3)));
            columns.push(("m_pm_model", scaled(&s.pm_model, 1e-6)));
        }
        NewDataset {
            name: format!("{} optimize {label}", self.engine),
            kind: DatasetKind::Transient,
            meta,
            table: Table::from_columns(
                columns
                    .into_iter()
                    .map(|(n, v)| (n.to_string(), v))
                    .collect(),
            ),
        }
    }
}

/// The optimisation of a resolved spec; `base` gives the solver settings other than
/// `max_iterations` and `differences` (the spec's).
pub fn optimize(
    spec: &OptimizeSpec,
    base: &SolverOptions,
    ctx: &Ctx,
) -> Result<OptimizeResult, JobError> {
    let p = EngineParams::builtin(&spec.engine)
        .ok_or_else(|| JobError::Invalid(SpecError::new("params.engine", "unknown engine")))?;
    ctx.report_now(0.0, "reference", "simulating the baseline ECU run", &[]);
    let case = EngineCase::new(spec, p, ctx)?;
    let names: Vec<_> = spec.inputs.iter().map(|i| i.0).collect();
    let reference = case
        .simulate(&names, None, Some(ctx.cancel_flag()))
        .ok_or(JobError::Cancelled)?;
    let reference_cost =
        case.cost_of(reference.costed()) + reference.validity.as_ref().map_or(0.0, |v| v.penalty);
    let options = SolverOptions {
        max_iterations: spec.max_iterations,
        differences: spec.gradient,
        ..base.clone()
    };
    let refinement = refine(
        &spec.grids,
        names.len(),
        &|c, t| case.reference(names[c], t),
        |par| EngineProblem {
            case: &case,
            inputs: spec.inputs.clone(),
            par: *par,
            cancel: ctx.cancel_flag().clone(),
        },
        &options,
        ctx,
    )?;
    let problem = EngineProblem {
        case: &case,
        inputs: spec.inputs.clone(),
        par: refinement.parametrisation,
        cancel: ctx.cancel_flag().clone(),
    };
    let optimized = problem.run(&refinement.q).ok_or(JobError::Cancelled)?;
    let label = names
        .iter()
        .map(|i| i.name())
        .collect::<Vec<_>>()
        .join(", ");
    let totals = totals_table(reference.totals(), &[(label.clone(), optimized.totals())]);
    let totals_ground_truth = optimized.modelled.is_some().then(|| {
        totals_table(
            reference.totals_ground_truth(),
            &[(label.clone(), optimized.totals_ground_truth())],
        )
    });
    let totals_horizon = totals_table(
        reference.totals_horizon(),
        &[(label, optimized.totals_horizon())],
    );
    let validity = reference
        .validity
        .clone()
        .zip(optimized.validity.clone())
        .map(|(reference, optimized)| OptimizeValidity {
            reference,
            optimized,
        });
    let last = refinement.stages.last().expect("at least one grid");
    Ok(OptimizeResult {
        engine: spec.engine.clone(),
        case: spec.case,
        inputs: names.iter().map(|i| i.name().to_string()).collect(),
        cost_function: spec.cost,
        reference: reference.series,
        optimized: optimized.series,
        reference_cost,
        optimized_cost: refinement.cost,
        totals,
        totals_horizon,
        totals_ground_truth,
        grid: refinement.parametrisation.grid,
        q: refinement.q.clone(),
        iterations: refinement.iterations(),
        evaluations: refinement.evaluations(),
        termination: last.result.termination,
        stages: refinement.stages,
        validity,
    })
}
