//! Interior hints: which free training points (near and uniform samples)
//! lie clearly inside a scan, judged from the scan's own points and outward
//! normals, for the interior loss (`loss.interior`).
//!
//! The losses of the paper give the union F no sign away from the scan:
//! F = 0 and ∇F = n on the surface, ‖∇F‖ = 1 elsewhere. A closed pocket
//! with F > 0 inside the body (where two parts' interiors fail to meet)
//! satisfies all of them, and trained models have such cavities at the
//! seams between torso parts (`docs/check.md`). A point x whose
//! [`NEIGHBOURS`] nearest scan points q all have x on their back side,
//! (x − q)·n_q ≤ −[`MIN_COS`]·‖x − q‖, is inside the scanned surface at a
//! depth of about d = ‖x − q₁‖ (the nearest); the interior term then asks
//! F(x) ≤ −(d − `min_depth_m`)/2: at least half the depth an exact SDF
//! would have, so that F does not settle at 0⁻ inside (where marching
//! cubes would still find specks of cavity).
//! Points near holes (the nearest normals disagree), points closer to the
//! scan than `min_depth_m` (the reconstruction term's job) and points with
//! any nearest normal facing them get no hint, so a missing or noisy patch
//! of scan can only withhold hints, not invert them.

use glam::Vec3;
use rayon::prelude::*;
use unif_mesh::PointIndex;

/// Nearest scan points that must agree.
pub const NEIGHBOURS: usize = 8;
/// Minimum |cos| between x − q and −n_q at each of them.
pub const MIN_COS: f32 = 0.5;

/// One scan's points (world frame, metres), unit outward normals and a
/// [`PointIndex`] over the points, all borrowed (the trainer keeps one
/// index per training scan).
#[derive(Debug, Clone, Copy)]
pub struct ScanSides<'a> {
    index: &'a PointIndex,
    points: &'a [Vec3],
    normals: &'a [Vec3],
}

impl<'a> ScanSides<'a> {
    /// A scan and its index; `points` and `normals` are parallel and not
    /// empty (checked by `TrainData::new`), `index` is over `points`.
    pub fn new(index: &'a PointIndex, points: &'a [Vec3], normals: &'a [Vec3]) -> Self {
        assert_eq!(index.len(), points.len(), "the index is over these points");
        assert_eq!(points.len(), normals.len(), "a normal per point");
        Self {
            index,
            points,
            normals,
        }
    }

    /// `Some(d)`, the distance to the nearest scan point (metres), when `x`
    /// (world, metres) is at least `min_depth_m` from the scan and behind
    /// all of its [`NEIGHBOURS`] nearest points' normals; `None` otherwise.
    pub fn inside_depth(&self, x: Vec3, min_depth_m: f32) -> Option<f32> {
        let near = self.index.nearest_k(x, NEIGHBOURS);
        let depth = x.distance(self.points[*near.first()?]);
        if depth < min_depth_m {
            return None;
        }
        near.iter()
            .all(|&i| {
                let v = x - self.points[i];
                v.dot(self.normals[i]) <= -MIN_COS * v.length()
            })
            .then_some(depth)
    }

    /// True when [`Self::inside_depth`] gives a depth.
    pub fn inside(&self, x: Vec3, min_depth_m: f32) -> bool {
        self.inside_depth(x, min_depth_m).is_some()
    }

    /// The interior term's rows for `points`: a mask (1.0 where inside,
    /// else 0.0) and the margin (d − `min_depth_m`)/2 F must stay below
    /// zero by there (0 where not inside), metres.
    pub fn interior_rows(&self, points: &[Vec3], min_depth_m: f32) -> (Vec<f32>, Vec<f32>) {
        points
            .par_iter()
            .map(|&x| match self.inside_depth(x, min_depth_m) {
                Some(d) => (1.0, 0.5 * (d - min_depth_m)),
                None => (0.0, 0.0),
            })
            .unzip()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sphere of radius 0.3 m at `c` sampled by a Fibonacci spiral, with
    /// the cap z > `hole_z` removed (a scan hole).
    fn sphere(c: Vec3, n: usize, hole_z: f32) -> (Vec<Vec3>, Vec<Vec3>) {
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        let (mut p, mut nr) = (Vec::new(), Vec::new());
        for i in 0..n {
            let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - y * y).sqrt();
            let a = golden * i as f32;
            let d = Vec3::new(r * a.cos(), y, r * a.sin());
            if d.z > hole_z {
                continue;
            }
            p.push(c + d * 0.3);
            nr.push(d);
        }
        (p, nr)
    }

    #[test]
    fn inside_a_sphere_only_behind_its_normals_and_away_from_the_scan() {
        let c = Vec3::new(0.1, 1.0, -0.2);
        let (p, n) = sphere(c, 4000, 2.0);
        let index = PointIndex::new(&p);
        let s = ScanSides::new(&index, &p, &n);
        // Deep inside, anywhere: a hint.
        for d in [Vec3::ZERO, Vec3::X * 0.2, Vec3::new(0.1, -0.15, 0.1)] {
            assert!(s.inside(c + d, 0.005), "{d}");
        }
        // Outside, or within 5 mm of the surface: none.
        for d in [Vec3::X * 0.35, Vec3::Y * 0.5, Vec3::new(0.0, 0.0, 0.298)] {
            assert!(!s.inside(c + d, 0.005), "{d}");
        }
        // The same 2 cm-deep point is a hint at 5 mm, not at 3 cm minimum depth.
        assert!(s.inside(c + Vec3::Y * 0.28, 0.005));
        assert!(!s.inside(c + Vec3::Y * 0.28, 0.03));
        // Rows: the centre is 0.3 m deep (less the spiral's spacing), its
        // margin half of that less the minimum; outside: 0 and 0.
        let (mask, margin) = s.interior_rows(&[c, c + Vec3::X], 0.005);
        assert_eq!(mask, vec![1.0, 0.0]);
        assert!((margin[0] - 0.5 * (0.3 - 0.005)).abs() < 1e-3, "{margin:?}");
        assert_eq!(margin[1], 0.0);
    }

    #[test]
    fn a_hole_withholds_hints_but_never_inverts_them() {
        let c = Vec3::ZERO;
        // The cap beyond z = 0.2 (of 0.3) is not scanned.
        let (p, n) = sphere(c, 4000, 0.2 / 0.3);
        let index = PointIndex::new(&p);
        let s = ScanSides::new(&index, &p, &n);
        // Outside, in front of the hole: never called inside.
        for z in [0.31, 0.35, 0.45, 0.6] {
            assert!(!s.inside(Vec3::new(0.0, 0.0, z), 0.005), "z = {z}");
        }
        // Inside, deep and on the far side: still a hint.
        assert!(s.inside(Vec3::new(0.0, 0.0, -0.1), 0.005));
        // On a grid over the box, no outside point gets a hint.
        let mut hints = 0;
        for i in 0..20 {
            for j in 0..20 {
                for k in 0..20 {
                    let x = (Vec3::new(i as f32, j as f32, k as f32) / 19.0 - 0.5) * 0.8;
                    if s.inside(x, 0.005) {
                        hints += 1;
                        assert!(x.length() < 0.3, "outside point {x} called inside");
                    }
                }
            }
        }
        assert!(hints > 500, "{hints} hints: the interior is mostly hinted");
    }
}
