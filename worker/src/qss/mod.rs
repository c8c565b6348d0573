//! `qss`: the extended quasi-static preprocessing of a static dataset (thesis 5.1-5.2).
//!
//! Every row's operating point is scaled to mean piston speed c_m (5.1) and fuel mean
//! effective pressure p_mf (5.2). The rows with `base_map = 1` span base maps over (c_m, p_mf)
//! (piecewise linear on a Delaunay triangulation, [`BaseMap`]), one per candidate process
//! variable u and per emission output. Each row then gets u's base-map value u_0 (5.7) and the
//! correction factor gamma_u = u / u_0 (5.6), and the scaled outputs mu_y, mu_y0 and gamma_y
//! (5.8), (5.9). The job writes these as a `derived` dataset for the `ivs` and `sr` jobs and
//! returns the base maps ([`QssResult`]).

mod base_map;
mod operating_point;
mod scaling;
mod triangulation;

use std::cmp::Ordering;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub use base_map::{BaseMap, BaseMapError, BaseMapMesh, merge_duplicates};
pub use operating_point::{
    angular_speed, fuel_mean_effective_pressure, mean_piston_speed, operating_point,
};
pub use scaling::{CRANK_ANGLE_POSITIONS, CRANK_ANGLE_SHIFT, Output, correction_factor, shift_of};
pub use triangulation::{Location, Triangulation, TriangulationError};

use crate::meta::{DatasetKind, EngineMeta};
use crate::method::{self, DatasetInfo, DatasetInput, JobError, Method, NewDataset};
use crate::progress::Ctx;
use crate::spec::{SpecError, in_range};
use crate::table::{POINT_ID, Table};

/// Columns that are never candidates, not even when named: the operating point (`n_e`, `m_f`:
/// the base maps' own coordinates, so gamma would be 1 by construction), the bookkeeping
/// columns (`base_map`, `point_id`) and the emission outputs (`nox`, `pm`), which are modelled,
/// not inputs.
pub const NEVER_CANDIDATES: &[&str] = &["n_e", "m_f", "base_map", POINT_ID, "nox", "pm"];

/// Columns left out of the default candidate list but accepted when named: the time stamp `t`
/// and the brake torque `t_e` (an outcome of the operating point (5.3), not a boundary
/// condition of combustion, and zero at idle, where no ratio exists; thesis Table 5.1 omits it).
pub const NOT_DEFAULT_CANDIDATES: &[&str] = &["t", "t_e"];

/// A base value counts as zero when |u_0| is at most this fraction of the largest |value| at
/// the base-map points (or when all of those are 0).
const ZERO_BASE: f64 = 1e-9;

/// Parameters of a `qss` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct QssParams {
    /// Outputs to scale: any of "nox", "pm" (the raw emission model) and "phi_b50", "phi_b90"
    /// (the combustion model's burn durations from the start of injection, thesis 6.2).
    /// Default "nox" and "pm".
    #[serde(default = "default_outputs")]
    pub outputs: Vec<String>,
    /// Candidate process variables u. Default (`None`): every numeric column except
    /// [`NEVER_CANDIDATES`] and [`NOT_DEFAULT_CANDIDATES`]; then a column whose base value
    /// vanishes at some row is skipped (listed in [`QssResult::skipped`]) instead of refused.
    #[serde(default)]
    pub candidates: Option<Vec<String>>,
    /// Points per axis of the regular grid on which the result evaluates each base map for
    /// plotting, 2..=200. Default 30.
    #[serde(default = "default_grid")]
    #[schemars(range(min = 2, max = 200))]
    pub grid: usize,
}

fn default_outputs() -> Vec<String> {
    vec!["nox".into(), "pm".into()]
}

fn default_grid() -> usize {
    30
}

impl Default for QssParams {
    fn default() -> Self {
        QssParams {
            outputs: default_outputs(),
            candidates: None,
            grid: default_grid(),
        }
    }
}

impl QssParams {
    pub fn validate(&self) -> Result<(), SpecError> {
        for (i, o) in self.outputs.iter().enumerate() {
            let field = format!("params.outputs[{i}]");
            if Output::parse(o).is_none() {
                return Err(SpecError::new(
                    field,
                    format!(
                        "unknown output `{o}`; the outputs are `nox`, `pm`, `phi_b50` and `phi_b90`"
                    ),
                ));
            }
            if self.outputs[..i].contains(o) {
                return Err(SpecError::new(
                    field,
                    format!("output `{o}` is listed twice"),
                ));
            }
        }
        for (i, c) in self.candidates.iter().flatten().enumerate() {
            let field = format!("params.candidates[{i}]");
            if c.trim().is_empty() {
                return Err(SpecError::new(
                    field,
                    "a candidate column name must not be empty",
                ));
            }
            if NEVER_CANDIDATES.contains(&c.as_str()) {
                return Err(SpecError::new(
                    field,
                    format!(
                        "`{c}` cannot be a candidate: the operating point, base_map, point_id and the outputs never are"
                    ),
                ));
            }
            if self.candidates.iter().flatten().take(i).any(|x| x == c) {
                return Err(SpecError::new(
                    field,
                    format!("candidate `{c}` is listed twice"),
                ));
            }
        }
        in_range(self.grid, 2, 200, "params.grid")
    }

    pub fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        let d = datasets
            .first()
            .ok_or_else(|| SpecError::new("datasets", "a qss job takes one dataset"))?;
        self.check_dataset(
            &d.id,
            d.kind,
            |c| d.columns.iter().any(|n| n == c),
            d.meta.is_some(),
        )
    }

    /// The checks that the dataset's kind, metadata and column names allow.
    fn check_dataset(
        &self,
        id: &str,
        kind: DatasetKind,
        has: impl Fn(&str) -> bool,
        has_meta: bool,
    ) -> Result<(), SpecError> {
        if kind != DatasetKind::Static {
            return Err(SpecError::new(
                "datasets[0]",
                format!("qss takes a static dataset; {id} is {}", kind.as_str()),
            ));
        }
        if !has_meta {
            return Err(SpecError::new(
                "datasets[0]",
                format!(
                    "dataset {id} has no engine metadata; qss needs its stroke, displacement and lower heating value"
                ),
            ));
        }
        for c in ["n_e", "m_f", "base_map"] {
            if !has(c) {
                return Err(SpecError::missing_column("datasets[0]", id, c));
            }
        }
        for (i, o) in self.outputs.iter().enumerate() {
            let reference = Output::parse(o).and_then(Output::reference);
            for c in std::iter::once(o.as_str()).chain(reference) {
                if !has(c) {
                    return Err(SpecError::missing_column(
                        format!("params.outputs[{i}]"),
                        id,
                        c,
                    ));
                }
            }
        }
        for (i, c) in self.candidates.iter().flatten().enumerate() {
            if !has(c) {
                return Err(SpecError::missing_column(
                    format!("params.candidates[{i}]"),
                    id,
                    c,
                ));
            }
        }
        Ok(())
    }
}

/// The result of a `qss` job: the base maps (for a dashboard heat map and for rebuilding them
/// with [`QssResult::base_map`]) and the range of every correction factor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct QssResult {
    /// Name of the derived dataset the job wrote.
    pub dataset: String,
    /// Rows of the input (and of the derived dataset).
    pub rows: usize,
    /// Rows with `base_map = 1`.
    pub base_rows: usize,
    /// The distinct base-map operating points (c_m [m/s], p_mf [Pa]); rows at the same point
    /// are averaged into one.
    pub points: Vec<[f64; 2]>,
    /// The triangulation of `points`: index triples.
    pub triangles: Vec<[usize; 3]>,
    /// The candidate columns that got `u0_` and `gamma_` columns, in order.
    pub candidates: Vec<String>,
    /// Default candidates left out, and why.
    pub skipped: Vec<SkippedColumn>,
    /// Axes of the plotting grid over the points' bounding box.
    pub grid: GridAxes,
    /// One base map per candidate, then per output.
    pub maps: Vec<MapSummary>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SkippedColumn {
    pub column: String,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct GridAxes {
    /// [m/s], ascending.
    pub c_m: Vec<f64>,
    /// [Pa], ascending.
    pub p_mf: Vec<f64>,
}

/// One base map and the correction factors formed with it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct MapSummary {
    /// The source column: a candidate, or an output's [`Output::map_name`] (`nox`, `pm`,
    /// `dphi_soi_b50`, `dphi_soi_b90`).
    pub column: String,
    /// The derived column of its base value (`u0_<u>`, `mu_nox0`, `mu_pm0`, `u0_dphi_soi_b50`).
    pub base_column: String,
    /// The derived column of its correction factor (`gamma_<u>`, `gamma_nox`, `gamma_pm`,
    /// `gamma_dphi_soi_b50`).
    pub gamma_column: String,
    /// Added to the source values first (+20 deg for crank-angle positions).
    pub shift: f64,
    /// The map's value at each of [`QssResult::points`]: the shifted candidate, or the scaled
    /// output (mu_nox in kg/kg, mu_pm in FSN, burn durations in deg CA).
    pub values: Vec<f64>,
    pub gamma_min: f64,
    pub gamma_max: f64,
    /// The map on the grid, `grid[j][i]` at (c_m[i], p_mf[j]); `None` outside the points' hull.
    pub grid: Vec<Vec<Option<f64>>>,
}

impl QssResult {
    /// Rebuilds the base map of a source column (a candidate or an output's [`Output::map_name`]).
    pub fn base_map(&self, column: &str) -> Option<Result<BaseMap, BaseMapError>> {
        let m = self.maps.iter().find(|m| m.column == column)?;
        Some(BaseMap::from_stored(
            self.points.clone(),
            &self.triangles,
            m.values.clone(),
        ))
    }
}

/// `row 3` or `row 3 (point_id A7)`, 1-based as a spreadsheet shows data rows.
fn row_name(table: &Table, r: usize) -> String {
    match table.point_id(r) {
        Some(id) => format!("row {} (point_id {id})", r + 1),
        None => format!("row {}", r + 1),
    }
}

fn data_error(message: String) -> JobError {
    JobError::Invalid(SpecError::new("datasets[0]", message))
}

/// One map's source data: name, per-row values (shifted or scaled) and where to blame a zero.
struct MapInput {
    column: String,
    base_column: String,
    gamma_column: String,
    shift: f64,
    values: Vec<f64>,
    /// The field of an explicit request (refuse a zero base value), or `None` (skip it).
    field: Option<String>,
    output: Option<Output>,
}

/// A computed map: base value and correction factor per row.
struct MapOutput {
    summary: MapSummary,
    base: Vec<f64>,
    gamma: Vec<f64>,
}

/// The `qss` kind.
pub struct Qss;

impl Method for Qss {
    const KIND: &'static str = "qss";
    const DATASETS: (usize, usize) = (1, 1);
    const INPUT_KINDS: Option<&'static [DatasetKind]> = Some(&[DatasetKind::Static]);
    type Params = QssParams;
    type Result = QssResult;

    fn validate(p: &QssParams) -> Result<(), SpecError> {
        p.validate()
    }

    fn check_inputs(p: &QssParams, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        p.check_inputs(datasets)
    }

    /// The preprocessing of the one dataset (refusals as listed at the module's `run`); the
    /// seed is unused (the preprocessing draws nothing).
    fn run(
        p: &QssParams,
        inputs: &[DatasetInput],
        _seed: u64,
        ctx: &Ctx,
    ) -> Result<method::Output<QssResult>, JobError> {
        run(p, method::single::<Qss>(inputs)?, ctx)
    }
}

/// Runs the preprocessing on one static dataset with engine metadata.
///
/// Refused (`JobError::Invalid`, field `datasets[0]` unless stated): a dataset that is not
/// `static`, has no metadata, or lacks `n_e`, `m_f` or `base_map` (the base maps need the
/// flag: without it no row can be told to be a base-map point, so the job refuses rather than
/// guess); a missing output or candidate (`params.outputs[i]`, `params.candidates[i]`); a row
/// with n_e <= 0; a row with m_f <= 0 when NOx is an output (`params.outputs[i]`); no
/// `base_map = 1` rows, fewer than 3 distinct base-map points, or collinear ones; a base
/// value that vanishes at some row for an output or a named candidate (the field of that
/// entry; the message names the column and the row with its point_id).
fn run(
    p: &QssParams,
    input: &DatasetInput,
    ctx: &Ctx,
) -> Result<method::Output<QssResult>, JobError> {
    let table = input.table.as_ref();
    p.check_dataset(
        &input.id,
        input.kind,
        |c| table.has(c),
        input.meta.is_some(),
    )?;
    let meta = input.meta.as_ref().expect("checked above");
    ctx.report_now(
        0.0,
        "operating points",
        format!("{} rows", table.rows()),
        &[],
    );
    let points = operating_points(table, meta)?;

    ctx.check()?;
    ctx.report_now(0.05, "base maps", "triangulating the base-map points", &[]);
    let base = BaseRows::of(table, &points, &input.id)?;
    let locations: Vec<Location> = points
        .iter()
        .map(|&[c, pm]| base.mesh.locate(c, pm))
        .collect();
    let axes = grid_axes(&base.mesh, p.grid);
    let grid_locations: Vec<Vec<Option<Location>>> = axes
        .p_mf
        .iter()
        .map(|&pm| {
            axes.c_m
                .iter()
                .map(|&c| base.mesh.locate_inside(c, pm))
                .collect()
        })
        .collect();

    let mut maps: Vec<(MapInput, MapOutput)> = Vec::new();
    let mut skipped = Vec::new();
    let inputs = map_inputs(p, table)?;
    let total = inputs.len().max(1) as f64;
    for (k, m) in inputs.into_iter().enumerate() {
        ctx.check()?;
        ctx.report(
            0.1 + 0.8 * k as f64 / total,
            "correction factors",
            || format!("column {}", m.column),
            &[],
        );
        match compute_map(&m, &base, &locations, &grid_locations, table) {
            Ok(out) => maps.push((m, out)),
            Err(reason) => match &m.field {
                Some(field) => {
                    return Err(JobError::Invalid(SpecError::new(field.clone(), reason)));
                }
                None => skipped.push(SkippedColumn {
                    column: m.column.clone(),
                    reason,
                }),
            },
        }
    }

    ctx.check()?;
    ctx.report_now(0.95, "writing", "building the derived dataset", &[]);
    let derived = derived_table(table, &points, &maps);
    let name = format!("{} qss", input.name);
    let result = QssResult {
        dataset: name.clone(),
        rows: table.rows(),
        base_rows: base.rows,
        points: base.mesh.points().to_vec(),
        triangles: base.mesh.triangles().to_vec(),
        candidates: maps
            .iter()
            .filter(|(m, _)| m.output.is_none())
            .map(|(m, _)| m.column.clone())
            .collect(),
        skipped,
        grid: axes,
        maps: maps.into_iter().map(|(_, o)| o.summary).collect(),
    };
    ctx.report_now(1.0, "done", format!("{} maps", result.maps.len()), &[]);
    Ok(method::Output {
        result,
        datasets: vec![NewDataset {
            name,
            kind: DatasetKind::Derived,
            meta: Some(meta.clone()),
            table: derived,
        }],
    })
}

/// (c_m [m/s], p_mf [Pa]) of every row (5.1), (5.2); refuses a row with n_e <= 0.
fn operating_points(table: &Table, meta: &EngineMeta) -> Result<Vec<[f64; 2]>, JobError> {
    let (n_e, m_f) = (
        table.column("n_e").expect("checked"),
        table.column("m_f").expect("checked"),
    );
    if let Some(r) = n_e.iter().position(|&v| v <= 0.0) {
        return Err(data_error(format!(
            "{}: n_e = {}; the mean piston speed and p_mf (5.1), (5.2) need a positive engine speed",
            row_name(table, r),
            n_e[r]
        )));
    }
    Ok((0..table.rows())
        .map(|r| operating_point(n_e[r], m_f[r], meta))
        .collect())
}

/// The base-map rows: how many, the mesh over their distinct operating points, and per mesh
/// point the rows measured there (averaged into its value).
struct BaseRows {
    rows: usize,
    mesh: Arc<BaseMapMesh>,
    groups: Vec<Vec<usize>>,
}

impl BaseRows {
    fn of(table: &Table, points: &[[f64; 2]], id: &str) -> Result<Self, JobError> {
        let flag = table.column("base_map").expect("checked");
        let rows: Vec<usize> = (0..table.rows()).filter(|&r| flag[r] == 1.0).collect();
        if rows.is_empty() {
            return Err(data_error(format!(
                "dataset {id} has no rows with base_map = 1 to build base maps from"
            )));
        }
        let (distinct, groups) =
            merge_duplicates(&rows.iter().map(|&r| points[r]).collect::<Vec<_>>());
        let groups = groups
            .into_iter()
            .map(|g| g.into_iter().map(|k| rows[k]).collect())
            .collect();
        if distinct.len() < 3 {
            return Err(data_error(format!(
                "the rows with base_map = 1 give {} distinct operating point(s) (c_m, p_mf); base maps need at least 3",
                distinct.len()
            )));
        }
        let mesh = BaseMapMesh::new(distinct).map_err(|e| match e {
            TriangulationError::Collinear => data_error(
                "the base-map operating points (c_m, p_mf) lie on one line; base maps need points that span an area"
                    .into(),
            ),
            other => data_error(format!("the base-map operating points cannot be triangulated: {other}")),
        })?;
        Ok(BaseRows {
            rows: rows.len(),
            mesh: Arc::new(mesh),
            groups,
        })
    }
}

/// What to map: every candidate (shifted), then every output (scaled, [`Output::scale`]);
/// refuses m_f <= 0 for the NOx scaling.
fn map_inputs(p: &QssParams, table: &Table) -> Result<Vec<MapInput>, JobError> {
    let column = |c: &str| table.column(c).expect("checked");
    let m_f = column("m_f");
    let candidates: Vec<String> = match &p.candidates {
        Some(c) => c.clone(),
        None => table
            .names()
            .iter()
            .filter(|n| {
                !NEVER_CANDIDATES.contains(&n.as_str())
                    && !NOT_DEFAULT_CANDIDATES.contains(&n.as_str())
            })
            .cloned()
            .collect(),
    };
    let mut inputs: Vec<MapInput> = candidates
        .iter()
        .enumerate()
        .map(|(i, u)| {
            let shift = shift_of(u);
            MapInput {
                column: u.clone(),
                base_column: format!("u0_{u}"),
                gamma_column: format!("gamma_{u}"),
                shift,
                values: column(u).iter().map(|v| v + shift).collect(),
                field: p
                    .candidates
                    .is_some()
                    .then(|| format!("params.candidates[{i}]")),
                output: None,
            }
        })
        .collect();
    for (i, o) in p.outputs.iter().enumerate() {
        let out = Output::parse(o).expect("validated");
        let field = format!("params.outputs[{i}]");
        if out == Output::Nox
            && let Some(r) = m_f.iter().position(|&v| v <= 0.0)
        {
            let why = format!(
                "{}: m_f = {}; mu_nox = nox / m_f needs a positive fuel mass flow",
                row_name(table, r),
                m_f[r]
            );
            return Err(JobError::Invalid(SpecError::new(field, why)));
        }
        let measured = column(o);
        let reference = out.reference().map(column);
        inputs.push(MapInput {
            column: out.map_name().to_string(),
            base_column: out.base_name(),
            gamma_column: out.gamma_name(),
            shift: 0.0,
            values: (0..table.rows())
                .map(|r| out.scale(measured[r], reference.map_or(0.0, |c| c[r])))
                .collect(),
            field: Some(field),
            output: Some(out),
        });
    }
    Ok(inputs)
}

fn grid_axes(mesh: &BaseMapMesh, n: usize) -> GridAxes {
    let (lo, hi) = mesh.bounds();
    let axis = |k: usize| {
        (0..n)
            .map(|i| lo[k] + (hi[k] - lo[k]) * i as f64 / (n - 1) as f64)
            .collect()
    };
    GridAxes {
        c_m: axis(0),
        p_mf: axis(1),
    }
}

/// Base values (the mean over each point's rows, then interpolated (5.7)) and correction
/// factors ((5.6), or (5.8)/(5.9) for outputs) of one map; `Err` names the row where the base
/// value vanishes.
fn compute_map(
    m: &MapInput,
    base: &BaseRows,
    locations: &[Location],
    grid: &[Vec<Option<Location>>],
    table: &Table,
) -> Result<MapOutput, String> {
    let at_points: Vec<f64> = base
        .groups
        .iter()
        .map(|g| g.iter().map(|&r| m.values[r]).sum::<f64>() / g.len() as f64)
        .collect();
    let map = BaseMap::new(base.mesh.clone(), at_points).expect("one value per point");
    let denominator = |v: f64| m.output.map_or(v, |o| o.denominator(v));
    let scale = map
        .values()
        .iter()
        .map(|&v| denominator(v).abs())
        .fold(0.0, f64::max);
    let u0: Vec<f64> = locations.iter().map(|l| l.apply(map.values())).collect();
    // A NaN base value is not greater than anything, so it counts as vanishing too.
    let vanishes =
        |b: f64| denominator(b).abs().partial_cmp(&(ZERO_BASE * scale)) != Some(Ordering::Greater);
    if let Some(r) = u0.iter().position(|&b| vanishes(b)) {
        let what = if m.shift != 0.0 {
            format!(" (shifted by +{} deg)", m.shift)
        } else {
            String::new()
        };
        return Err(format!(
            "column `{}`{what}: its base-map value at {} is {}, so the correction factor {} has no finite value",
            m.column,
            row_name(table, r),
            u0[r],
            m.gamma_column
        ));
    }
    let gamma: Vec<f64> = (0..u0.len())
        .map(|r| match m.output {
            Some(o) => o.correction(m.values[r], u0[r]),
            None => correction_factor(m.values[r], u0[r]),
        })
        .collect();
    let summary = MapSummary {
        column: m.column.clone(),
        base_column: m.base_column.clone(),
        gamma_column: m.gamma_column.clone(),
        shift: m.shift,
        gamma_min: gamma.iter().copied().fold(f64::INFINITY, f64::min),
        gamma_max: gamma.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        grid: grid
            .iter()
            .map(|row| {
                row.iter()
                    .map(|l| l.map(|l| l.apply(map.values())))
                    .collect()
            })
            .collect(),
        values: map.values().to_vec(),
    };
    Ok(MapOutput {
        summary,
        base: u0,
        gamma,
    })
}

/// The derived dataset (docs/data-format.md, "Columns of a derived dataset"): `point_id` (when the
/// source had one), `c_m` [m/s], `p_mf` [Pa], `u0_<u>` and `gamma_<u>` per candidate, then per
/// output its scaled value, base value and correction factor (`mu_<y>`, `mu_<y>0`, `gamma_<y>`;
/// `dphi_soi_b50`, `u0_dphi_soi_b50`, `gamma_dphi_soi_b50`); then the source's `n_e`, `m_f` and `base_map`, so
/// that later jobs can tell base-map rows and recompute the operating point.
fn derived_table(source: &Table, points: &[[f64; 2]], maps: &[(MapInput, MapOutput)]) -> Table {
    let mut t = Table::with_rows(source.rows());
    if let Some(ids) = source.column(POINT_ID) {
        t.push(POINT_ID, ids.to_vec());
    }
    if let Some(labels) = source.labels() {
        t.set_labels(labels.to_vec());
    }
    t.push("c_m", points.iter().map(|p| p[0]).collect());
    t.push("p_mf", points.iter().map(|p| p[1]).collect());
    for (m, out) in maps {
        if let Some(o) = m.output {
            t.push(o.scaled_name(), m.values.clone());
        }
        t.push(m.base_column.clone(), out.base.clone());
        t.push(m.gamma_column.clone(), out.gamma.clone());
    }
    for c in ["n_e", "m_f", "base_map"] {
        t.push(c, source.column(c).expect("checked").to_vec());
    }
    t
}
