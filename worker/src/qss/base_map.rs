//! Base maps u_0 = f(c_m, p_mf) (5.3), (5.4), (5.7): piecewise-linear interpolation on a
//! Delaunay triangulation of the base-map operating points.
//!
//! c_m [m/s] and p_mf [Pa] differ by six orders of magnitude, so the points are first mapped
//! to the unit square by their bounding box (each axis on its own); the triangulation, point
//! location and the outside-hull rule all work in those normalised coordinates.

use std::sync::Arc;

use super::triangulation::{Location, SAME_POINT, Triangulation, TriangulationError};

/// Maps (c_m, p_mf) to the unit square spanned by the base-map points' bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Normalisation {
    lo: [f64; 2],
    span: [f64; 2],
}

impl Normalisation {
    fn of(points: &[[f64; 2]]) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        // A zero span (all points at one c_m or one p_mf) is collinear; 1.0 keeps the
        // arithmetic finite so that the triangulation can say so.
        let span = [0, 1].map(|k| if hi[k] > lo[k] { hi[k] - lo[k] } else { 1.0 });
        Normalisation { lo, span }
    }

    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] - self.lo[0]) / self.span[0],
            (p[1] - self.lo[1]) / self.span[1],
        ]
    }
}

/// The operating points of the base maps and their triangulation, shared by every column.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseMapMesh {
    /// (c_m [m/s], p_mf [Pa]) of each base-map point.
    points: Vec<[f64; 2]>,
    norm: Normalisation,
    triangulation: Triangulation,
}

impl BaseMapMesh {
    /// Triangulates distinct base-map points (c_m [m/s], p_mf [Pa]); see [`merge_duplicates`].
    pub fn new(points: Vec<[f64; 2]>) -> Result<Self, TriangulationError> {
        let norm = Normalisation::of(&points);
        let unit: Vec<[f64; 2]> = points.iter().map(|&p| norm.apply(p)).collect();
        let triangulation = Triangulation::delaunay(&unit)?;
        Ok(BaseMapMesh {
            points,
            norm,
            triangulation,
        })
    }

    /// Rebuilds a mesh from stored points and triangles (a `qss` result).
    pub fn from_stored(
        points: Vec<[f64; 2]>,
        triangles: &[[usize; 3]],
    ) -> Result<Self, TriangulationError> {
        let norm = Normalisation::of(&points);
        let unit = points.iter().map(|&p| norm.apply(p)).collect();
        let triangulation = Triangulation::from_stored(unit, triangles)?;
        Ok(BaseMapMesh {
            points,
            norm,
            triangulation,
        })
    }

    /// (c_m [m/s], p_mf [Pa]) of the base-map points.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Counter-clockwise (in normalised coordinates) index triples into [`Self::points`].
    pub fn triangles(&self) -> &[[usize; 3]] {
        self.triangulation.triangles()
    }

    /// Interpolation weights at an operating point (linear interpolation (5.7)). Outside the
    /// triangulated region (the convex hull of the base-map points) the value is that of the
    /// nearest point of the hull boundary, nearest in normalised coordinates: continuous, and
    /// never beyond the range of the base-map values.
    pub fn locate(&self, c_m: f64, p_mf: f64) -> Location {
        self.triangulation.locate(self.norm.apply([c_m, p_mf]))
    }

    /// The weights at an operating point inside the triangulated region, `None` outside.
    pub fn locate_inside(&self, c_m: f64, p_mf: f64) -> Option<Location> {
        self.triangulation
            .locate_inside(self.norm.apply([c_m, p_mf]))
    }

    /// The bounding box of the base-map points: ([c_m lo, p_mf lo], [c_m hi, p_mf hi]).
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let n = self.norm;
        (n.lo, [n.lo[0] + n.span[0], n.lo[1] + n.span[1]])
    }

    /// The normalisation to the unit square: (lower corner, span) per axis; a point (c_m,
    /// p_mf) maps to ((c_m - lo[0]) / span[0], (p_mf - lo[1]) / span[1]).
    pub fn normalisation(&self) -> ([f64; 2], [f64; 2]) {
        (self.norm.lo, self.norm.span)
    }

    /// The base-map points in the normalised coordinates [`Self::locate`] works in.
    pub fn unit_points(&self) -> &[[f64; 2]] {
        self.triangulation.points()
    }

    /// The boundary edges of the triangulated region, counter-clockwise, in the order
    /// [`Self::locate`] searches them.
    pub fn boundary(&self) -> &[[usize; 2]] {
        self.triangulation.boundary()
    }
}

/// One base map: a value per base-map point, interpolated over the shared mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseMap {
    mesh: Arc<BaseMapMesh>,
    values: Vec<f64>,
}

/// A base map cannot be built from the given parts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaseMapError {
    #[error(transparent)]
    Mesh(#[from] TriangulationError),
    #[error("{values} values for {points} base-map points")]
    ValueCount { values: usize, points: usize },
}

impl BaseMap {
    /// A base map on `mesh` with one value per base-map point.
    pub fn new(mesh: Arc<BaseMapMesh>, values: Vec<f64>) -> Result<Self, BaseMapError> {
        if values.len() != mesh.points.len() {
            return Err(BaseMapError::ValueCount {
                values: values.len(),
                points: mesh.points.len(),
            });
        }
        Ok(BaseMap { mesh, values })
    }

    /// Rebuilds a base map from stored data (the points, triangles and one column's values of
    /// a `qss` result), for the jobs that evaluate base maps later.
    pub fn from_stored(
        points: Vec<[f64; 2]>,
        triangles: &[[usize; 3]],
        values: Vec<f64>,
    ) -> Result<Self, BaseMapError> {
        BaseMap::new(
            Arc::new(BaseMapMesh::from_stored(points, triangles)?),
            values,
        )
    }

    /// The base-map value u_0 = f(c_m, p_mf) (5.7); c_m in m/s, p_mf in Pa.
    pub fn eval(&self, c_m: f64, p_mf: f64) -> f64 {
        self.mesh.locate(c_m, p_mf).apply(&self.values)
    }

    pub fn values(&self) -> &[f64] {
        &self.values
    }

    pub fn mesh(&self) -> &BaseMapMesh {
        &self.mesh
    }
}

/// Groups base-map rows by operating point: rows whose (c_m, p_mf) agree within 1e-9 of the
/// bounding box (the same n_e and m_f measured twice) form one base-map point, at the first
/// row's coordinates; the caller averages their values. Returns the distinct points and, per
/// point, its rows, both in first-seen order.
pub fn merge_duplicates(points: &[[f64; 2]]) -> (Vec<[f64; 2]>, Vec<Vec<usize>>) {
    let norm = Normalisation::of(points);
    let mut distinct: Vec<[f64; 2]> = Vec::new();
    let mut unit: Vec<[f64; 2]> = Vec::new();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (row, &p) in points.iter().enumerate() {
        let u = norm.apply(p);
        match unit
            .iter()
            .position(|q| (q[0] - u[0]).hypot(q[1] - u[1]) < SAME_POINT)
        {
            Some(k) => groups[k].push(row),
            None => {
                distinct.push(p);
                unit.push(u);
                groups.push(vec![row]);
            }
        }
    }
    (distinct, groups)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four base points on a realistic scale: c_m 5..10 m/s, p_mf 0.5..1.5 MPa.
    fn mesh() -> Arc<BaseMapMesh> {
        Arc::new(
            BaseMapMesh::new(vec![
                [5.0, 0.5e6],
                [10.0, 0.5e6],
                [10.0, 1.5e6],
                [5.0, 1.5e6],
            ])
            .unwrap(),
        )
    }

    #[test]
    fn exact_at_points_and_barycentric_inside() {
        let map = BaseMap::new(mesh(), vec![1.0, 2.0, 4.0, 8.0]).unwrap();
        for (p, v) in map.mesh().points().iter().zip(map.values()) {
            assert_eq!(map.eval(p[0], p[1]), *v);
        }
        // The centre lies on the diagonal both triangles share, so either gives the mean of
        // the diagonal's ends; the diagonal is one of (0,2) -> 2.5 or (1,3) -> 5.
        let centre = map.eval(7.5, 1.0e6);
        let diagonal = if map
            .mesh()
            .triangles()
            .iter()
            .all(|t| t.contains(&0) && t.contains(&2))
        {
            2.5
        } else {
            5.0
        };
        assert!((centre - diagonal).abs() < 1e-12, "{centre}");
    }

    #[test]
    fn normalisation_makes_the_scales_comparable() {
        // Unnormalised, p_mf would dominate every distance; normalised, the nearest boundary
        // point of (12 m/s, 1.0 MPa) is on the edge c_m = 10 at p_mf = 1.0 MPa.
        let map = BaseMap::new(mesh(), vec![1.0, 2.0, 4.0, 8.0]).unwrap();
        assert!(map.mesh().locate_inside(12.0, 1.0e6).is_none());
        assert!((map.eval(12.0, 1.0e6) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn merges_duplicate_operating_points_in_first_seen_order() {
        let (d, g) = merge_duplicates(&[[5.0, 1e6], [6.0, 1e6], [5.0, 1e6], [6.0, 2e6]]);
        assert_eq!(d, [[5.0, 1e6], [6.0, 1e6], [6.0, 2e6]]);
        assert_eq!(g, [vec![0, 2], vec![1], vec![3]]);
    }

    #[test]
    fn rebuilds_from_stored_parts_and_checks_them() {
        let map = BaseMap::new(mesh(), vec![1.0, 2.0, 4.0, 8.0]).unwrap();
        let m = map.mesh();
        let back = BaseMap::from_stored(m.points().to_vec(), m.triangles(), map.values().to_vec())
            .unwrap();
        assert_eq!(
            back.eval(6.1, 0.7e6).to_bits(),
            map.eval(6.1, 0.7e6).to_bits()
        );
        let short = BaseMap::from_stored(m.points().to_vec(), m.triangles(), vec![1.0]);
        assert_eq!(
            short,
            Err(BaseMapError::ValueCount {
                values: 1,
                points: 4
            })
        );
    }
}
