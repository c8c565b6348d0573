//! A `qss` job's base maps resampled onto a rectangular grid, and the grid as a table (the
//! CSV export).

use crate::csv;
use crate::meta::EngineMeta;
use crate::qss::{
    BaseMapMesh, Output, QssResult, angular_speed, fuel_mean_effective_pressure, mean_piston_speed,
};
use crate::spec::SpecError;
use crate::table::Table;

/// Most points on one axis of an export grid.
pub const MAX_AXIS_POINTS: usize = 200;

/// Points per axis of a default engine grid, at most.
const DEFAULT_POINTS: usize = 16;

/// Which axes the grid spans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axes {
    /// Engine speed n_e [rpm] x injected fuel q_inj [mg per cylinder and stroke].
    Engine,
    /// Mean piston speed c_m [m/s] x fuel mean effective pressure p_mf [Pa] (5.1), (5.2): the
    /// axes the base maps are defined on.
    Scaled,
}

impl Axes {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "engine" => Some(Axes::Engine),
            "scaled" => Some(Axes::Scaled),
            _ => None,
        }
    }

    /// The names of the x and y axis (also the query parameters that choose them).
    pub fn names(self) -> [&'static str; 2] {
        match self {
            Axes::Engine => ["n_e", "q_inj"],
            Axes::Scaled => ["c_m", "p_mf"],
        }
    }

    pub fn units(self) -> [&'static str; 2] {
        match self {
            Axes::Engine => ["rpm", "mg/stroke"],
            Axes::Scaled => ["m/s", "Pa"],
        }
    }
}

/// One axis of the grid: its name, unit and ascending values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub name: &'static str,
    pub unit: &'static str,
    pub values: Vec<f64>,
}

/// One base map on the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct ResampledMap {
    /// The qss map's source column (`u_soi`, `nox`, `dphi_soi_b50`, ...).
    pub column: String,
    /// The name the export gives it: `<u>_0` for a process variable u (its base value u_0 in
    /// the column's own unit: the +20 deg shift of crank-angle positions taken off again,
    /// unlike the `u0_<u>` columns of the derived dataset), the base column (`mu_nox0`,
    /// `mu_pm0`, `u0_dphi_soi_b50`) for an output.
    pub name: String,
    pub unit: String,
    /// `values[j][i]` at (x[i], y[j]).
    pub values: Vec<Vec<f64>>,
}

/// The base maps of a qss job on one grid.
#[derive(Debug, Clone, PartialEq)]
pub struct MapGrid {
    pub x: Axis,
    pub y: Axis,
    /// `inside[j][i]`: the grid point lies in the triangulated hull (else its values are
    /// those of the nearest point of the hull's boundary).
    pub inside: Vec<Vec<bool>>,
    /// `c_m[j][i]` [m/s] and `p_mf[j][i]` [Pa] of each grid point.
    pub c_m: Vec<Vec<f64>>,
    pub p_mf: Vec<Vec<f64>>,
    pub maps: Vec<ResampledMap>,
}

/// Fuel mass flow m_f [kg/s] of an injected quantity q_inj [mg per cylinder and stroke] at
/// n_e [rpm]: every cylinder injects once per cycle, and a cycle lasts 4 pi / w_e (5.2).
pub fn fuel_flow(q_inj_mg: f64, n_e: f64, meta: &EngineMeta) -> f64 {
    q_inj_mg * 1e-6 * f64::from(meta.cylinders) * angular_speed(n_e) / (4.0 * std::f64::consts::PI)
}

/// The injected quantity q_inj [mg per cylinder and stroke] of a fuel mean effective pressure
/// p_mf [Pa]: the fuel energy per cycle p_mf V_d (5.2) over H_l and the cylinders.
fn injected(p_mf: f64, meta: &EngineMeta) -> f64 {
    p_mf * meta.displacement / (meta.lower_heating_value * f64::from(meta.cylinders)) * 1e6
}

/// A round step (1, 2, 2.5 or 5 times a power of ten) of at least `span / (points - 1)`.
fn nice_step(span: f64, points: usize) -> f64 {
    let raw = span / (points - 1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw * (1.0 - 1e-12))
        .unwrap_or(10.0 * mag)
}

/// At most [`DEFAULT_POINTS`] round values covering [lo, hi].
fn nice_axis(lo: f64, hi: f64) -> Vec<f64> {
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return vec![lo, lo + 1.0];
    }
    let step = nice_step(hi - lo, DEFAULT_POINTS - 1);
    let start = (lo / step).floor();
    let end = (hi / step).ceil();
    (0..=((end - start) as usize))
        .map(|k| (start + k as f64) * step)
        .collect()
}

/// The default axes: for the engine grid round values over the base-map points' range of n_e
/// and q_inj; for the scaled grid the qss result's own plotting grid.
fn default_axes(
    qss: &QssResult,
    mesh: &BaseMapMesh,
    axes: Axes,
    meta: &EngineMeta,
) -> [Vec<f64>; 2] {
    match axes {
        Axes::Scaled => [qss.grid.c_m.clone(), qss.grid.p_mf.clone()],
        Axes::Engine => {
            let (lo, hi) = mesh.bounds();
            // c_m = S n_e / 30 (5.1)
            let n = |c: f64| 30.0 * c / meta.stroke;
            [
                nice_axis(n(lo[0]), n(hi[0])),
                nice_axis(injected(lo[1], meta), injected(hi[1], meta)),
            ]
        }
    }
}

/// Refuses an axis that is not 2..=[`MAX_AXIS_POINTS`] finite, strictly increasing values
/// within its physical range (field: the axis name).
fn check_axis(name: &str, values: &[f64], positive: bool) -> Result<(), SpecError> {
    if values.len() < 2 || values.len() > MAX_AXIS_POINTS {
        return Err(SpecError::new(
            name,
            format!(
                "an axis takes 2 to {MAX_AXIS_POINTS} values, got {}",
                values.len()
            ),
        ));
    }
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(SpecError::new(
            name,
            format!("value {} is not a finite number", k + 1),
        ));
    }
    if let Some(k) = values
        .iter()
        .position(|&v| if positive { v <= 0.0 } else { v < 0.0 })
    {
        let rule = if positive { "positive" } else { "non-negative" };
        return Err(SpecError::new(
            name,
            format!("value {} ({}) must be {rule}", k + 1, values[k]),
        ));
    }
    if let Some(k) = values.windows(2).position(|w| w[1] <= w[0]) {
        return Err(SpecError::new(
            name,
            format!("values must increase strictly; value {} does not", k + 2),
        ));
    }
    Ok(())
}

/// Name and unit of a map in the export (see [`ResampledMap::name`]).
fn name_and_unit(qss_map: &crate::qss::MapSummary) -> (String, String) {
    match Output::ALL
        .into_iter()
        .find(|o| o.map_name() == qss_map.column)
    {
        Some(o) => {
            let unit = match o {
                Output::Nox => "kg/kg",
                Output::Pm => "FSN",
                Output::PhiB50 | Output::PhiB90 => "degCA",
            };
            (qss_map.base_column.clone(), unit.to_string())
        }
        None => (
            format!("{}_0", qss_map.column),
            csv::unit_of(&qss_map.column).unwrap_or("").to_string(),
        ),
    }
}

/// Resamples every base map of `qss` (engine `meta`: the qss job's dataset's) onto a grid:
/// `x`, `y` as given (checked, field `n_e`/`q_inj` or `c_m`/`p_mf`) or the defaults.
pub fn resample(
    qss: &QssResult,
    meta: &EngineMeta,
    axes: Axes,
    x: Option<Vec<f64>>,
    y: Option<Vec<f64>>,
) -> Result<MapGrid, SpecError> {
    let mesh = BaseMapMesh::from_stored(qss.points.clone(), &qss.triangles)
        .map_err(|e| SpecError::new("job", format!("the qss result's triangulation: {e}")))?;
    let [dx, dy] = default_axes(qss, &mesh, axes, meta);
    let [nx, ny] = axes.names();
    let (x, y) = (x.unwrap_or(dx), y.unwrap_or(dy));
    check_axis(nx, &x, true)?;
    check_axis(ny, &y, false)?;
    let op = |xi: f64, yj: f64| -> [f64; 2] {
        match axes {
            Axes::Scaled => [xi, yj],
            Axes::Engine => [
                mean_piston_speed(xi, meta.stroke),
                fuel_mean_effective_pressure(fuel_flow(yj, xi, meta), xi, meta),
            ],
        }
    };
    let points: Vec<Vec<[f64; 2]>> = y
        .iter()
        .map(|&yj| x.iter().map(|&xi| op(xi, yj)).collect())
        .collect();
    let locations: Vec<Vec<_>> = points
        .iter()
        .map(|row| row.iter().map(|&[c, p]| mesh.locate(c, p)).collect())
        .collect();
    let maps = qss
        .maps
        .iter()
        .map(|m| {
            let (name, unit) = name_and_unit(m);
            ResampledMap {
                column: m.column.clone(),
                name,
                unit,
                values: locations
                    .iter()
                    .map(|row| row.iter().map(|l| l.apply(&m.values) - m.shift).collect())
                    .collect(),
            }
        })
        .collect();
    let [ux, uy] = axes.units();
    Ok(MapGrid {
        inside: locations
            .iter()
            .map(|row| row.iter().map(|l| l.inside).collect())
            .collect(),
        c_m: points
            .iter()
            .map(|r| r.iter().map(|p| p[0]).collect())
            .collect(),
        p_mf: points
            .iter()
            .map(|r| r.iter().map(|p| p[1]).collect())
            .collect(),
        x: Axis {
            name: nx,
            unit: ux,
            values: x,
        },
        y: Axis {
            name: ny,
            unit: uy,
            values: y,
        },
        maps,
    })
}

impl MapGrid {
    /// The grid as a table in long form, one row per grid point (x fastest): the two axes, for
    /// the engine grid also `c_m` and `p_mf`, `inside` (1 or 0), then one column per map
    /// ([`ResampledMap::name`]; a name taken twice gets `_2`).
    pub fn table(&self) -> Table {
        let flat = |g: &Vec<Vec<f64>>| g.iter().flatten().copied().collect::<Vec<f64>>();
        let (nx, ny) = (self.x.values.len(), self.y.values.len());
        let mut cols: Vec<(String, Vec<f64>)> = vec![
            (
                self.x.name.to_string(),
                (0..nx * ny).map(|k| self.x.values[k % nx]).collect(),
            ),
            (
                self.y.name.to_string(),
                (0..nx * ny).map(|k| self.y.values[k / nx]).collect(),
            ),
        ];
        if self.x.name != "c_m" {
            cols.push(("c_m".into(), flat(&self.c_m)));
            cols.push(("p_mf".into(), flat(&self.p_mf)));
        }
        cols.push((
            "inside".into(),
            self.inside
                .iter()
                .flatten()
                .map(|&b| if b { 1.0 } else { 0.0 })
                .collect(),
        ));
        for m in &self.maps {
            let mut name = m.name.clone();
            let mut k = 2;
            while cols.iter().any(|(n, _)| *n == name) {
                name = format!("{}_{k}", m.name);
                k += 1;
            }
            cols.push((name, flat(&m.values)));
        }
        Table::from_columns(cols)
    }
}
