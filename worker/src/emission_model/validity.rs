//! Where a model was fitted and how well: the operating-point region of its base maps (the
//! triangulated region of the base-map points in the (c_m, p_mf) plane, thesis 5.7, which the
//! linear interpolation covers without clamping), each correction formula input's training
//! range (the `sr` job's validity box over its training and validation rows, 5.5), and the
//! formula's quality figures; and, per predicted sample, whether it lies outside either.

use std::collections::{BTreeMap, HashMap};

use serde::{Deserialize, Serialize};

use crate::qss::BaseMapMesh;
use crate::sr::run::FitStats;

/// The reason name of the base-map region in [`SampleValidity::rows_by_reason`].
pub const REGION: &str = "region";

/// The operating-point region of the base maps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Region {
    /// The boundary of the triangulated region (the convex hull of the base-map points up to
    /// slivers), counter-clockwise, as (c_m [m/s], p_mf [Pa]) vertices; the first vertex is
    /// not repeated.
    pub boundary: Vec<[f64; 2]>,
    /// Ranges [min, max] of the base-map points: c_m [m/s] (5.1) and p_mf [Pa] (5.2).
    pub c_m: [f64; 2],
    pub p_mf: [f64; 2],
    /// Number of base-map points.
    pub points: usize,
}

impl Region {
    /// The region of a mesh: its boundary edges (edges of one triangle only) chained into a
    /// loop. A triangulation of distinct points has one such loop; if the edges do not chain
    /// (not expected), the vertices are those of the chain from the first edge.
    pub fn of(mesh: &BaseMapMesh) -> Self {
        let points = mesh.points();
        let boundary = boundary_loop(mesh.triangles())
            .into_iter()
            .map(|i| points[i])
            .collect();
        let range = |k: usize| {
            points
                .iter()
                .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], p| {
                    [lo.min(p[k]), hi.max(p[k])]
                })
        };
        Region {
            boundary,
            c_m: range(0),
            p_mf: range(1),
            points: points.len(),
        }
    }
}

/// Point indices of the boundary loop of counter-clockwise triangles, in order.
fn boundary_loop(triangles: &[[usize; 3]]) -> Vec<usize> {
    let mut count: HashMap<[usize; 2], usize> = HashMap::new();
    for t in triangles {
        for [a, b] in [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]] {
            *count.entry([a.min(b), a.max(b)]).or_default() += 1;
        }
    }
    // Directed boundary edges a -> b, kept in triangle order so the loop is deterministic.
    let mut next: Vec<(usize, usize)> = Vec::new();
    for t in triangles {
        for [a, b] in [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]] {
            if count[&[a.min(b), a.max(b)]] == 1 {
                next.push((a, b));
            }
        }
    }
    let Some(&(start, _)) = next.first() else {
        return Vec::new();
    };
    let mut chain = vec![start];
    let mut at = start;
    while chain.len() <= next.len() {
        let Some(&(_, b)) = next.iter().find(|(a, _)| *a == at) else {
            break;
        };
        if b == start {
            break;
        }
        chain.push(b);
        at = b;
    }
    chain
}

/// A formula's fit quality on the rows of the `sr` job it comes from, for the dataset (engine)
/// whose parameters the model took. The figures are of the sr target, the output's correction
/// factor gamma_y (5.6), not of the output itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FormulaQuality {
    /// The sr target (`gamma_nox`, `gamma_pm`, ...).
    pub target: String,
    /// The sr job's dataset the parameters were fitted on.
    pub dataset_id: String,
    pub dataset_name: String,
    /// The engine of that dataset (`meta.name`), where the service knows it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<String>,
    /// On the training rows (the rows the parameters were fitted on).
    pub train: FitFigures,
    /// On the validation rows (fitted on neither, used to select the formula), if any.
    #[serde(default)]
    pub validation: Option<FitFigures>,
    /// On the held-out test rows (`test_fraction`: seen by neither search nor fit), if any.
    #[serde(default)]
    pub test: Option<FitFigures>,
}

/// The error measures of [`FitStats`] on one set of rows, each `None` where it is not finite
/// (R^2 of a constant target), so that a spec holding them round-trips through JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FitFigures {
    pub rows: usize,
    /// Coefficient of determination 1 - SSE / SST [-].
    pub r2: Option<f64>,
    /// Root mean square, mean square and mean absolute error, in the target's unit.
    pub rmse: Option<f64>,
    pub mse: Option<f64>,
    pub mae: Option<f64>,
}

impl From<&FitStats> for FitFigures {
    fn from(s: &FitStats) -> Self {
        let f = |x: f64| x.is_finite().then_some(x);
        FitFigures {
            rows: s.rows,
            r2: f(s.r2),
            rmse: f(s.rmse),
            mse: f(s.mse),
            mae: f(s.mae),
        }
    }
}

/// Where one output's formula is valid and how well it fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct OutputValidity {
    /// Training range [min, max] of each variable the formula uses (a `gamma_<u>` is
    /// dimensionless; c_m [m/s], p_mf [Pa]). A variable without a recorded range (a model
    /// stored before ranges were recorded, or a hand-made formula) is absent.
    pub inputs: BTreeMap<String, [f64; 2]>,
    /// The formula's quality figures (absent for a model stored before they were recorded).
    pub quality: Option<FormulaQuality>,
}

/// The validity of a whole model: the base-map region and per output its formula's ranges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ModelValidity {
    pub region: Region,
    /// Output name (`nox`, `pm`, `phi_b50`, `phi_b90`) -> its validity.
    pub outputs: BTreeMap<String, OutputValidity>,
}

/// An input checked per sample: its name, its values and its range (`None`: not checked).
pub type CheckedInput<'a> = (&'a str, &'a [f64], Option<[f64; 2]>);

/// Per sample of a prediction: whether it lies outside the output's validity region (the
/// base-map region or some formula input's training range), and why.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SampleValidity {
    /// One per sample: outside the base-map region or some input's range (or not finite).
    pub outside: Vec<bool>,
    /// Per reason, `region` or an input's name: the 0-based samples outside it. Every reason
    /// checked is present (an empty list when no sample leaves it).
    pub rows_by_reason: BTreeMap<String, Vec<usize>>,
    /// Samples outside, and their share of all samples [-] (0 for no samples).
    pub rows_outside: usize,
    pub share_outside: f64,
}

impl SampleValidity {
    /// Flags from the region test (`inside_region` per sample) and each input's series with
    /// its range (inputs without a range are not checked). A sample is outside a range when
    /// its value is below the minimum, above the maximum or not a number.
    pub fn of(inside_region: &[bool], inputs: &[CheckedInput]) -> Self {
        let n = inside_region.len();
        let mut outside = vec![false; n];
        let mut by = BTreeMap::new();
        let region: Vec<usize> = (0..n).filter(|&r| !inside_region[r]).collect();
        by.insert(REGION.to_string(), region);
        for &(name, values, range) in inputs {
            let Some([lo, hi]) = range else { continue };
            let rows = (0..n)
                .filter(|&r| !(lo..=hi).contains(&values[r]))
                .collect();
            by.insert(name.to_string(), rows);
        }
        for rows in by.values() {
            for &r in rows {
                outside[r] = true;
            }
        }
        let rows_outside = outside.iter().filter(|&&o| o).count();
        SampleValidity {
            outside,
            rows_by_reason: by,
            rows_outside,
            share_outside: if n == 0 {
                0.0
            } else {
                rows_outside as f64 / n as f64
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_region_of_a_hand_made_mesh_is_its_hull_and_point_ranges() {
        // A unit square in (c_m, p_mf) = ([5, 15] m/s, [1e5, 3e5] Pa) with its centre: the
        // boundary is the four corners counter-clockwise, the centre is interior.
        let points = vec![
            [5.0, 1e5],
            [15.0, 1e5],
            [15.0, 3e5],
            [5.0, 3e5],
            [10.0, 2e5],
        ];
        let triangles = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]];
        let mesh = BaseMapMesh::from_stored(points, &triangles).unwrap();
        let r = Region::of(&mesh);
        assert_eq!(
            r.boundary,
            vec![[5.0, 1e5], [15.0, 1e5], [15.0, 3e5], [5.0, 3e5]]
        );
        assert_eq!(r.c_m, [5.0, 15.0]);
        assert_eq!(r.p_mf, [1e5, 3e5]);
        assert_eq!(r.points, 5);
        // Counter-clockwise: positive shoelace area, 10 m/s x 2e5 Pa.
        let b = &r.boundary;
        let area: f64 = (0..b.len())
            .map(|i| {
                let (p, q) = (b[i], b[(i + 1) % b.len()]);
                p[0] * q[1] - q[0] * p[1]
            })
            .sum::<f64>()
            / 2.0;
        assert!((area - 2e6).abs() < 1e-6, "{area}");
    }

    #[test]
    fn quality_figures_that_are_not_finite_are_absent_and_round_trip() {
        let stats = FitStats {
            rows: 4,
            mse: 0.25,
            rmse: 0.5,
            mae: 0.5,
            r2: f64::NAN,
        };
        let f = FitFigures::from(&stats);
        assert_eq!((f.rows, f.r2, f.rmse), (4, None, Some(0.5)));
        let q = FormulaQuality {
            target: "gamma_nox".into(),
            dataset_id: "d".into(),
            dataset_name: "n".into(),
            engine: None,
            train: f.clone(),
            validation: None,
            test: Some(f),
        };
        let json = serde_json::to_string(&q).unwrap();
        assert_eq!(serde_json::from_str::<FormulaQuality>(&json).unwrap(), q);
    }

    #[test]
    fn samples_are_flagged_per_reason_and_counted() {
        let inside = [true, false, true, true, true];
        let a = [0.5, 0.5, 1.5, 0.9, f64::NAN];
        let b = [10.0, 10.0, 10.0, -1.0, 10.0];
        let unchecked = [1e9; 5];
        let v = SampleValidity::of(
            &inside,
            &[
                ("gamma_a", &a, Some([0.0, 1.0])),
                ("gamma_b", &b, Some([0.0, 20.0])),
                ("c_m", &unchecked, None),
            ],
        );
        assert_eq!(v.outside, [false, true, true, true, true]);
        assert_eq!(v.rows_by_reason[REGION], [1]);
        assert_eq!(v.rows_by_reason["gamma_a"], [2, 4]);
        assert_eq!(v.rows_by_reason["gamma_b"], [3]);
        assert!(!v.rows_by_reason.contains_key("c_m"));
        assert_eq!(v.rows_outside, 4);
        assert_eq!(v.share_outside, 0.8);
        // The bounds themselves are inside; no samples: share 0.
        let edge = SampleValidity::of(&[true, true], &[("x", &[0.0, 1.0], Some([0.0, 1.0]))]);
        assert_eq!(edge.rows_outside, 0);
        assert_eq!(SampleValidity::of(&[], &[]).share_outside, 0.0);
    }
}
