//! Delaunay triangulation of scattered points in the plane (Bowyer-Watson) and point location
//! with the weights of the piecewise-linear interpolant.
//!
//! Points are expected in comparable, O(1) coordinates (the base maps normalise c_m and p_mf
//! to the unit square first, [`super::base_map`]); tolerances are absolute in those units.

use std::collections::HashMap;

/// Two points closer than this (normalised units) are one point to the triangulation. The
/// caller merges such points first ([`super::base_map::merge_duplicates`] uses the same value).
pub const SAME_POINT: f64 = 1e-9;

/// Barycentric weights down to this are taken as "on the triangle" (points on an edge).
pub const ON_EDGE: f64 = 1e-12;

/// Half-size of the Bowyer-Watson super triangle, relative to the unit square. Large, so that
/// the triangulation covers the convex hull up to slivers thinner than ~1/(8 SUPER) (here
/// ~1e-6); small enough that in-circle tests with its vertices keep their precision.
const SUPER: f64 = 1e5;

/// Why points cannot be triangulated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TriangulationError {
    #[error("{0} distinct points; a triangulation needs at least 3")]
    TooFewPoints(usize),
    #[error("all points lie on one line")]
    Collinear,
    #[error("points {0} and {1} coincide")]
    Duplicate(usize, usize),
    #[error("numerically degenerate configuration at point {0}")]
    Degenerate(usize),
    #[error("triangle {0} refers to point {1}, but there are only {2} points")]
    BadIndex(usize, usize, usize),
}

/// Where a query point lies and how the linear interpolant weighs the vertices there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    /// Point indices; the weights sum to 1.
    pub vertices: [usize; 3],
    pub weights: [f64; 3],
    /// False when the point lies outside the triangulated region: then the weights are those
    /// of the nearest point on the region's boundary (two vertices of a boundary edge).
    pub inside: bool,
}

impl Location {
    /// The interpolated value of `values` (one per point).
    pub fn apply(&self, values: &[f64]) -> f64 {
        (0..3)
            .map(|k| self.weights[k] * values[self.vertices[k]])
            .sum()
    }
}

/// A triangulation: the points, counter-clockwise triangles over them, and the boundary edges.
#[derive(Debug, Clone, PartialEq)]
pub struct Triangulation {
    points: Vec<[f64; 2]>,
    triangles: Vec<[usize; 3]>,
    /// Edges that belong to exactly one triangle, directed counter-clockwise.
    boundary: Vec<[usize; 2]>,
}

/// Twice the signed area of (a, b, c): positive when counter-clockwise.
pub fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Positive when `d` lies strictly inside the circumcircle of the counter-clockwise (a, b, c).
fn in_circle(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> f64 {
    let (adx, ady) = (a[0] - d[0], a[1] - d[1]);
    let (bdx, bdy) = (b[0] - d[0], b[1] - d[1]);
    let (cdx, cdy) = (c[0] - d[0], c[1] - d[1]);
    let (ad, bd, cd) = (
        adx * adx + ady * ady,
        bdx * bdx + bdy * bdy,
        cdx * cdx + cdy * cdy,
    );
    adx * (bdy * cd - bd * cdy) - ady * (bdx * cd - bd * cdx) + ad * (bdx * cdy - bdy * cdx)
}

fn edges(t: [usize; 3]) -> [[usize; 2]; 3] {
    [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]]
}

impl Triangulation {
    /// The Delaunay triangulation of `points` (Bowyer-Watson, points inserted in the given
    /// order, so the result is deterministic; for co-circular points, e.g. a regular grid,
    /// that order decides which diagonal is taken). Refuses fewer than 3 points, points that
    /// coincide (closer than [`SAME_POINT`]) and collinear sets.
    pub fn delaunay(points: &[[f64; 2]]) -> Result<Self, TriangulationError> {
        let n = points.len();
        if n < 3 {
            return Err(TriangulationError::TooFewPoints(n));
        }
        check_not_collinear(points)?;
        for i in 0..n {
            for j in 0..i {
                if dist2(points[i], points[j]) < SAME_POINT * SAME_POINT {
                    return Err(TriangulationError::Duplicate(j, i));
                }
            }
        }
        let (cx, cy) = centre(points);
        let mut all = points.to_vec();
        for k in 0..3 {
            let angle = std::f64::consts::FRAC_PI_2 + k as f64 * 2.0 * std::f64::consts::FRAC_PI_3;
            all.push([
                cx + 2.0 * SUPER * angle.cos(),
                cy + 2.0 * SUPER * angle.sin(),
            ]);
        }
        let mut mesh = Mesh::new(&all, [n, n + 1, n + 2]);
        for p in 0..n {
            mesh.insert(p)?;
        }
        let triangles: Vec<[usize; 3]> =
            mesh.alive().filter(|t| t.iter().all(|&v| v < n)).collect();
        Ok(Self::from_parts(points.to_vec(), triangles))
    }

    /// Rebuilds a triangulation from stored points and triangles (e.g. a job result). The
    /// triangles are re-oriented counter-clockwise; indices are checked.
    pub fn from_stored(
        points: Vec<[f64; 2]>,
        triangles: &[[usize; 3]],
    ) -> Result<Self, TriangulationError> {
        for (i, t) in triangles.iter().enumerate() {
            if let Some(&v) = t.iter().find(|&&v| v >= points.len()) {
                return Err(TriangulationError::BadIndex(i, v, points.len()));
            }
        }
        let ccw = triangles
            .iter()
            .map(|&t| {
                if orient(points[t[0]], points[t[1]], points[t[2]]) < 0.0 {
                    [t[0], t[2], t[1]]
                } else {
                    t
                }
            })
            .collect();
        Ok(Self::from_parts(points, ccw))
    }

    fn from_parts(points: Vec<[f64; 2]>, triangles: Vec<[usize; 3]>) -> Self {
        let mut count: HashMap<[usize; 2], usize> = HashMap::new();
        for t in &triangles {
            for [a, b] in edges(*t) {
                *count.entry([a.min(b), a.max(b)]).or_default() += 1;
            }
        }
        let boundary = triangles
            .iter()
            .flat_map(|t| edges(*t))
            .filter(|[a, b]| count[&[*a.min(b), *a.max(b)]] == 1)
            .collect();
        Triangulation {
            points,
            triangles,
            boundary,
        }
    }

    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Counter-clockwise index triples.
    pub fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }

    /// Boundary edges, counter-clockwise.
    pub fn boundary(&self) -> &[[usize; 2]] {
        &self.boundary
    }

    /// The triangle containing `p` and its barycentric weights, if any.
    pub fn locate_inside(&self, p: [f64; 2]) -> Option<Location> {
        self.triangles.iter().find_map(|&t| {
            let [a, b, c] = t.map(|v| self.points[v]);
            let area = orient(a, b, c);
            let w = [
                orient(p, b, c) / area,
                orient(a, p, c) / area,
                orient(a, b, p) / area,
            ];
            w.iter().all(|&x| x >= -ON_EDGE).then_some(Location {
                vertices: t,
                weights: w,
                inside: true,
            })
        })
    }

    /// The weights of the linear interpolant at `p`: barycentric inside a triangle; outside
    /// the triangulated region (the convex hull of the points, up to slivers), those of the
    /// nearest point of the region's boundary, interpolated linearly along that boundary edge.
    /// That rule is continuous across the boundary and never extrapolates beyond the values
    /// at the points. Ties between equally near edges go to the first in [`Self::boundary`].
    pub fn locate(&self, p: [f64; 2]) -> Location {
        if let Some(l) = self.locate_inside(p) {
            return l;
        }
        let mut best = (f64::INFINITY, [0, 0], 0.0);
        for &[a, b] in &self.boundary {
            let (pa, pb) = (self.points[a], self.points[b]);
            let (ex, ey) = (pb[0] - pa[0], pb[1] - pa[1]);
            let t =
                (((p[0] - pa[0]) * ex + (p[1] - pa[1]) * ey) / (ex * ex + ey * ey)).clamp(0.0, 1.0);
            let d = dist2(p, [pa[0] + t * ex, pa[1] + t * ey]);
            if d < best.0 {
                best = (d, [a, b], t);
            }
        }
        let (_, [a, b], t) = best;
        Location {
            vertices: [a, b, a],
            weights: [1.0 - t, t, 0.0],
            inside: false,
        }
    }
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn centre(points: &[[f64; 2]]) -> (f64, f64) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0)
}

/// Refuses point sets whose every point lies within [`SAME_POINT`] of one line.
fn check_not_collinear(points: &[[f64; 2]]) -> Result<(), TriangulationError> {
    let p0 = points[0];
    let far = points
        .iter()
        .copied()
        .max_by(|a, b| dist2(p0, *a).total_cmp(&dist2(p0, *b)))
        .expect("n >= 3");
    let len = dist2(p0, far).sqrt();
    if len < SAME_POINT {
        return Err(TriangulationError::Collinear);
    }
    let off_line = points
        .iter()
        .map(|&q| orient(p0, far, q).abs() / len)
        .fold(0.0, f64::max);
    if off_line < SAME_POINT {
        Err(TriangulationError::Collinear)
    } else {
        Ok(())
    }
}

/// The triangles while Bowyer-Watson runs: a list with tombstones and a map from each
/// directed edge to its triangle (lookups only, so the map's order never matters).
struct Mesh<'a> {
    points: &'a [[f64; 2]],
    triangles: Vec<[usize; 3]>,
    alive: Vec<bool>,
    by_edge: HashMap<[usize; 2], usize>,
}

impl<'a> Mesh<'a> {
    fn new(points: &'a [[f64; 2]], first: [usize; 3]) -> Self {
        let mut m = Mesh {
            points,
            triangles: Vec::new(),
            alive: Vec::new(),
            by_edge: HashMap::new(),
        };
        m.add(first);
        m
    }

    fn alive(&self) -> impl Iterator<Item = [usize; 3]> + '_ {
        self.triangles
            .iter()
            .zip(&self.alive)
            .filter(|(_, a)| **a)
            .map(|(t, _)| *t)
    }

    fn add(&mut self, t: [usize; 3]) {
        let id = self.triangles.len();
        self.triangles.push(t);
        self.alive.push(true);
        for e in edges(t) {
            self.by_edge.insert(e, id);
        }
    }

    fn remove(&mut self, id: usize) {
        self.alive[id] = false;
        for e in edges(self.triangles[id]) {
            if self.by_edge.get(&e) == Some(&id) {
                self.by_edge.remove(&e);
            }
        }
    }

    fn at(&self, t: [usize; 3]) -> [[f64; 2]; 3] {
        t.map(|v| self.points[v])
    }

    /// Inserts point `p`: the cavity is grown from the triangle containing `p` across edges
    /// into neighbours whose circumcircle contains `p`, but only while `p` stays strictly
    /// inside the cavity's new edges (star-shaped cavity, so the new fan is valid even when
    /// rounding blurs co-circular cases); then the cavity is replaced by the fan around `p`.
    fn insert(&mut self, p: usize) -> Result<(), TriangulationError> {
        let q = self.points[p];
        let start = (0..self.triangles.len())
            .filter(|&i| self.alive[i])
            .find(|&i| {
                let [a, b, c] = self.at(self.triangles[i]);
                orient(a, b, q) >= 0.0 && orient(b, c, q) >= 0.0 && orient(c, a, q) >= 0.0
            })
            .ok_or(TriangulationError::Degenerate(p))?;
        let mut cavity = vec![start];
        let mut k = 0;
        while k < cavity.len() {
            let t = self.triangles[cavity[k]];
            k += 1;
            for [a, b] in edges(t) {
                let Some(&nb) = self.by_edge.get(&[b, a]) else {
                    continue;
                };
                if cavity.contains(&nb) {
                    continue;
                }
                let u = self.triangles[nb];
                let [ua, ub, uc] = self.at(u);
                let c = u
                    .iter()
                    .copied()
                    .find(|&v| v != a && v != b)
                    .expect("a triangle has 3 vertices");
                let pc = self.points[c];
                let p_on_edge = orient(self.points[a], self.points[b], q) <= 0.0;
                // `u` is (b, a, c) counter-clockwise; its other edges a->c and c->b join the rim.
                let keeps_star =
                    orient(self.points[a], pc, q) > 0.0 && orient(pc, self.points[b], q) > 0.0;
                if p_on_edge || (in_circle(ua, ub, uc, q) > 0.0 && keeps_star) {
                    cavity.push(nb);
                }
            }
        }
        // The cavity boundary: directed edges of cavity triangles whose twin is not in it.
        let mut rim = Vec::new();
        for &id in &cavity {
            for [a, b] in edges(self.triangles[id]) {
                let twin_inside = self
                    .by_edge
                    .get(&[b, a])
                    .is_some_and(|nb| cavity.contains(nb));
                if !twin_inside {
                    rim.push([a, b]);
                }
            }
        }
        if rim
            .iter()
            .any(|&[a, b]| orient(self.points[a], self.points[b], q) <= 0.0)
        {
            return Err(TriangulationError::Degenerate(p));
        }
        for id in cavity {
            self.remove(id);
        }
        for [a, b] in rim {
            self.add([a, b, p]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Andrew's monotone chain; the area of the convex hull.
    fn hull_area(points: &[[f64; 2]]) -> f64 {
        let mut p = points.to_vec();
        p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let mut hull: Vec<[f64; 2]> = Vec::new();
        for pass in 0..2 {
            let start = hull.len();
            for &q in &p {
                while hull.len() >= start + 2
                    && orient(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
                {
                    hull.pop();
                }
                hull.push(q);
            }
            hull.pop();
            if pass == 0 {
                p.reverse();
            }
        }
        (0..hull.len())
            .map(|i| orient([0.0, 0.0], hull[i], hull[(i + 1) % hull.len()]))
            .sum::<f64>()
            / 2.0
    }

    fn area(t: &Triangulation) -> f64 {
        t.triangles()
            .iter()
            .map(|tr| orient(t.points[tr[0]], t.points[tr[1]], t.points[tr[2]]) / 2.0)
            .sum()
    }

    fn random_points(seed: u64, n: usize) -> Vec<[f64; 2]> {
        let mut rng = Rng::new(seed);
        (0..n).map(|_| [rng.uniform(), rng.uniform()]).collect()
    }

    #[test]
    fn a_square_gives_two_triangles_covering_it() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let t = Triangulation::delaunay(&pts).unwrap();
        assert_eq!(t.triangles().len(), 2);
        assert!((area(&t) - 1.0).abs() < 1e-12);
        assert_eq!(t.boundary().len(), 4);
        assert!(
            t.triangles()
                .iter()
                .all(|tr| orient(pts[tr[0]], pts[tr[1]], pts[tr[2]]) > 0.0)
        );
    }

    #[test]
    fn random_points_give_a_delaunay_triangulation_of_the_hull() {
        for seed in 0..20 {
            let pts = random_points(seed, 60);
            let t = Triangulation::delaunay(&pts).unwrap();
            assert!(
                (area(&t) - hull_area(&pts)).abs() < 1e-9,
                "seed {seed}: covers the hull"
            );
            for tr in t.triangles() {
                let [a, b, c] = tr.map(|v| pts[v]);
                assert!(orient(a, b, c) > 0.0);
                for (i, &d) in pts.iter().enumerate() {
                    if !tr.contains(&i) {
                        assert!(
                            in_circle(a, b, c, d) <= 1e-12,
                            "seed {seed}: empty circumcircle"
                        );
                    }
                }
            }
            // Euler: T = 2n - 2 - h for n points with h on the hull boundary.
            let on_hull = t.boundary().len();
            assert_eq!(t.triangles().len(), 2 * pts.len() - 2 - on_hull);
        }
    }

    #[test]
    fn a_regular_grid_with_cocircular_points_is_covered_exactly() {
        let pts: Vec<[f64; 2]> = (0..10)
            .flat_map(|i| (0..10).map(move |j| [i as f64 / 9.0, j as f64 / 9.0]))
            .collect();
        let t = Triangulation::delaunay(&pts).unwrap();
        assert_eq!(t.triangles().len(), 162);
        assert!((area(&t) - 1.0).abs() < 1e-12);
        assert_eq!(t.boundary().len(), 36);
    }

    #[test]
    fn random_lattice_subsets_full_of_collinear_and_cocircular_points_are_covered() {
        for seed in 0..300 {
            let mut rng = Rng::new(seed);
            let mut pts: Vec<[f64; 2]> = (0..7)
                .flat_map(|i| (0..7).map(move |j| [i as f64 / 6.0, j as f64 / 6.0]))
                .filter(|_| rng.uniform() < 0.4)
                .collect();
            rng.shuffle(&mut pts);
            match Triangulation::delaunay(&pts) {
                Ok(t) => {
                    assert!((area(&t) - hull_area(&pts)).abs() < 1e-12, "seed {seed}");
                    for tr in t.triangles() {
                        assert!(
                            orient(pts[tr[0]], pts[tr[1]], pts[tr[2]]) > 1e-9,
                            "seed {seed}: no sliver"
                        );
                    }
                }
                Err(e) => assert!(
                    pts.len() < 3 || e == TriangulationError::Collinear,
                    "seed {seed}: {e}"
                ),
            }
        }
    }

    #[test]
    fn near_duplicates_just_above_the_merge_tolerance_still_triangulate() {
        for seed in 0..20 {
            let mut pts = random_points(seed, 30);
            let mut rng = Rng::new(seed + 100);
            let twins: Vec<[f64; 2]> = pts
                .iter()
                .map(|p| {
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    [p[0] + 1e-8 * a.cos(), p[1] + 1e-8 * a.sin()]
                })
                .collect();
            pts.extend(twins);
            let t = Triangulation::delaunay(&pts).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            assert!((area(&t) - hull_area(&pts)).abs() < 1e-9, "seed {seed}");
            for (i, &p) in pts.iter().enumerate() {
                let l = t.locate(p);
                assert!(l.inside, "seed {seed}: point {i} lies in the triangulation");
                let at_vertex =
                    (0..3).any(|k| l.vertices[k] == i && (l.weights[k] - 1.0).abs() < 1e-6);
                assert!(
                    at_vertex,
                    "seed {seed}: point {i} is a vertex of its triangle: {l:?}"
                );
            }
        }
    }

    #[test]
    fn refuses_too_few_collinear_and_coincident_points() {
        assert_eq!(
            Triangulation::delaunay(&[[0.0, 0.0], [1.0, 1.0]]),
            Err(TriangulationError::TooFewPoints(2))
        );
        let line = [[0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.25, 0.25]];
        assert_eq!(
            Triangulation::delaunay(&line),
            Err(TriangulationError::Collinear)
        );
        let dup = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0]];
        assert_eq!(
            Triangulation::delaunay(&dup),
            Err(TriangulationError::Duplicate(1, 3))
        );
    }

    #[test]
    fn locate_gives_barycentric_weights_inside_and_the_nearest_boundary_point_outside() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        let t = Triangulation::delaunay(&pts).unwrap();
        let values = [1.0, 3.0, 7.0];
        // Inside at (0.25, 0.5): weights (0.25, 0.25, 0.5) -> 0.25 + 0.75 + 3.5 = 4.5.
        let l = t.locate([0.25, 0.5]);
        assert!(l.inside);
        assert!((l.apply(&values) - 4.5).abs() < 1e-12);
        // Outside below the edge (0,0)-(1,0) at (0.25, -2): nearest point (0.25, 0) -> 1.5.
        let l = t.locate([0.25, -2.0]);
        assert!(!l.inside);
        assert!((l.apply(&values) - 1.5).abs() < 1e-12);
        // Beyond a corner: the corner's value.
        assert!((t.locate([-1.0, -1.0]).apply(&values) - 1.0).abs() < 1e-12);
        // Beyond the hypotenuse at (1, 1): nearest point (0.5, 0.5) -> 5.
        assert!((t.locate([1.0, 1.0]).apply(&values) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn stored_triangles_rebuild_the_same_interpolant() {
        let pts = random_points(7, 30);
        let t = Triangulation::delaunay(&pts).unwrap();
        let flipped: Vec<[usize; 3]> = t
            .triangles()
            .iter()
            .map(|tr| [tr[0], tr[2], tr[1]])
            .collect();
        let back = Triangulation::from_stored(pts.clone(), &flipped).unwrap();
        assert_eq!(back, t);
        assert_eq!(
            Triangulation::from_stored(pts, &[[0, 1, 30]]),
            Err(TriangulationError::BadIndex(0, 30, 30))
        );
    }
}
