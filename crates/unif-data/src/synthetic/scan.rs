//! Scan simulation: depth images of the posed mesh from several virtual
//! viewpoints (so occluded regions such as under the arms come out sparse or
//! missing), back-projected to points with the surface normal, depth noise
//! along the view ray, optional holes and outliers. Metres, world frame.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::raster::{Camera, rasterise};
use crate::rng::Rng;
use unif_mesh::Mesh;

/// Scanner settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanConfig {
    /// Number of cameras on a ring around the subject.
    pub views: usize,
    /// Camera heights, cycled over the ring: metres relative to the posed
    /// mesh's bounding-box centre, offset by −0.3 m (an eye at
    /// `centre.y + h − 0.3`; the cameras look at the centre).
    pub view_heights_m: Vec<f32>,
    /// Camera distance from the subject, metres.
    pub distance_m: f32,
    /// Depth image size (square), pixels.
    pub resolution: usize,
    /// Points kept per frame after merging views (0: keep all, allowed
    /// only while `views` × `resolution`² is at most [`MAX_SCAN_POINTS`]).
    pub points: usize,
    /// σ of the depth noise along the view ray, millimetres.
    pub noise_mm: f32,
    /// Surfaces seen more obliquely than this (cosine) are not captured.
    pub min_view_cosine: f32,
    /// Holes per frame (discs of missing data).
    pub holes: usize,
    /// Hole radius, metres.
    pub hole_radius_m: f32,
    /// Outlier points per kept surface point (uniform in the enlarged box):
    /// they make up `outlier_fraction / (1 + outlier_fraction)` of the scan.
    pub outlier_fraction: f32,
}

impl Default for ScanConfig {
    fn default() -> Self {
        Self {
            views: 6,
            view_heights_m: vec![0.6, 0.0, 1.3],
            distance_m: 2.6,
            resolution: 320,
            points: 20000,
            noise_mm: 2.0,
            min_view_cosine: 0.12,
            holes: 3,
            hole_radius_m: 0.04,
            outlier_fraction: 0.002,
        }
    }
}

/// Largest depth image side, pixels (a 4096² image of f32 depths is 64 MiB).
pub const MAX_SCAN_RESOLUTION: usize = 4096;
/// Most cameras on the ring.
pub const MAX_SCAN_VIEWS: usize = 64;
/// Most points kept per frame.
pub const MAX_SCAN_POINTS: usize = 10_000_000;
/// Most holes per frame.
pub const MAX_SCAN_HOLES: usize = 10_000;

impl ScanConfig {
    /// Checks every option (finite, in range, the limits above); the error
    /// names the key (without the `scan.` prefix).
    pub fn validate(&self) -> Result<(), String> {
        if self.views == 0 || self.views > MAX_SCAN_VIEWS {
            return Err(format!(
                "views = {} must be in 1..={MAX_SCAN_VIEWS}",
                self.views
            ));
        }
        if !(16..=MAX_SCAN_RESOLUTION).contains(&self.resolution) {
            return Err(format!(
                "resolution = {} must be in 16..={MAX_SCAN_RESOLUTION} pixels",
                self.resolution
            ));
        }
        if self.points > MAX_SCAN_POINTS {
            return Err(format!(
                "points = {} must be at most {MAX_SCAN_POINTS}",
                self.points
            ));
        }
        // One point at most per pixel of each view.
        let raster = self
            .views
            .saturating_mul(self.resolution.saturating_mul(self.resolution));
        if self.points == 0 && raster > MAX_SCAN_POINTS {
            return Err(format!(
                "points = 0 (keep all) could keep up to {raster} points a frame ({} views × \
                 {}² pixels), more than the limit of {MAX_SCAN_POINTS}: give a number of \
                 points, or fewer views or a lower resolution",
                self.views, self.resolution
            ));
        }
        if self.holes > MAX_SCAN_HOLES {
            return Err(format!(
                "holes = {} must be at most {MAX_SCAN_HOLES}",
                self.holes
            ));
        }
        if self.view_heights_m.is_empty() || self.view_heights_m.len() > MAX_SCAN_VIEWS {
            return Err(format!(
                "view_heights_m must list 1..={MAX_SCAN_VIEWS} heights, it lists {}",
                self.view_heights_m.len()
            ));
        }
        if let Some(h) = self
            .view_heights_m
            .iter()
            .find(|h| !(h.is_finite() && h.abs() <= 10.0))
        {
            return Err(format!(
                "view_heights_m: {h} must be finite and within ±10 m"
            ));
        }
        for (key, v, lo, hi, lo_open) in [
            ("distance_m", self.distance_m, 0.0, 100.0, true),
            ("noise_mm", self.noise_mm, 0.0, 1000.0, false),
            ("min_view_cosine", self.min_view_cosine, 0.0, 1.0, false),
            ("hole_radius_m", self.hole_radius_m, 0.0, 10.0, false),
            ("outlier_fraction", self.outlier_fraction, 0.0, 1.0, false),
        ] {
            let above = if lo_open { v > lo } else { v >= lo };
            if !(v.is_finite() && above && v <= hi) {
                let open = if lo_open { "(" } else { "[" };
                return Err(format!(
                    "{key} = {v} must be finite and in {open}{lo}, {hi}]"
                ));
            }
        }
        Ok(())
    }
}

/// A simulated scan: a point cloud (no faces) with unit normals.
pub fn simulate_scan(mesh: &Mesh, cfg: &ScanConfig, seed: u64) -> Mesh {
    let mut rng = Rng::new(seed);
    let normals = mesh
        .normals
        .clone()
        .unwrap_or_else(|| mesh.vertex_normals());
    let (lo, hi) = mesh.bounds().unwrap_or((Vec3::ZERO, Vec3::ZERO));
    let centre = (lo + hi) * 0.5;
    let height = hi.y - lo.y;
    let fov = 2.0 * ((0.62 * height.max(1.0)) / cfg.distance_m).atan();
    let mut pts = Vec::new();
    let mut nrm = Vec::new();
    let turn = rng.range(0.0, std::f32::consts::TAU);
    for v in 0..cfg.views {
        let a = turn + std::f32::consts::TAU * v as f32 / cfg.views as f32;
        let h = cfg
            .view_heights_m
            .get(v % cfg.view_heights_m.len().max(1))
            .copied()
            .unwrap_or(0.0);
        let eye = centre + Vec3::new(a.sin() * cfg.distance_m, h - 0.3, a.cos() * cfg.distance_m);
        let cam = Camera {
            eye,
            target: centre,
            fov_y: fov,
            width: cfg.resolution,
            height: cfg.resolution,
        };
        let fr = rasterise(mesh, &cam);
        for k in 0..fr.face.len() {
            let fi = fr.face[k];
            if fi == u32::MAX {
                continue;
            }
            let f = mesh.triangles[fi as usize];
            let b = fr.bary[k];
            let p = mesh.positions[f[0] as usize] * b[0]
                + mesh.positions[f[1] as usize] * b[1]
                + mesh.positions[f[2] as usize] * b[2];
            let n = (normals[f[0] as usize] * b[0]
                + normals[f[1] as usize] * b[1]
                + normals[f[2] as usize] * b[2])
                .normalize_or_zero();
            let ray = (p - eye).normalize();
            if -n.dot(ray) < cfg.min_view_cosine {
                continue; // back-facing or grazing: the scanner misses it
            }
            let noisy = p + ray * (rng.normal() * cfg.noise_mm * 1e-3);
            pts.push(noisy);
            nrm.push(n);
        }
    }
    // Holes: remove discs around random captured points.
    for _ in 0..cfg.holes {
        if pts.is_empty() {
            break;
        }
        let c = pts[rng.below(pts.len())];
        let r2 = cfg.hole_radius_m * cfg.hole_radius_m;
        let keep: Vec<bool> = pts.iter().map(|p| (*p - c).length_squared() > r2).collect();
        let mut k = keep.iter();
        pts.retain(|_| *k.next().expect("one flag per point"));
        let mut k = keep.iter();
        nrm.retain(|_| *k.next().expect("one flag per normal"));
    }
    // Subsample to the target count (uniformly, seeded); with the outliers
    // added below never more than MAX_SCAN_POINTS in all, even for "keep
    // all" (which validation allows only where the views cannot give more).
    let room = (MAX_SCAN_POINTS as f64 / (1.0 + f64::from(cfg.outlier_fraction))).floor() as usize;
    let keep = match cfg.points {
        0 => room,
        n => n.min(room),
    };
    if pts.len() > keep {
        let n = pts.len();
        for i in 0..keep {
            let j = i + rng.below(n - i);
            pts.swap(i, j);
            nrm.swap(i, j);
        }
        pts.truncate(keep);
        nrm.truncate(keep);
    }
    let outliers = (cfg.outlier_fraction * pts.len() as f32).round() as usize;
    let half = (hi - lo) * 0.55;
    for _ in 0..outliers {
        pts.push(
            centre
                + Vec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ) * half,
        );
        nrm.push(rng.unit3());
    }
    Mesh {
        positions: pts,
        triangles: Vec::new(),
        normals: Some(nrm),
        colors: None,
        labels: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `points = 0` ("keep all") let a frame keep up to views ×
    /// resolution² points (64 × 4096² ≈ 1.1 billion), past MAX_SCAN_POINTS.
    #[test]
    fn keep_all_is_refused_where_the_views_could_give_too_many_points() {
        let keep_all = |views, resolution| ScanConfig {
            views,
            resolution,
            points: 0,
            ..ScanConfig::default()
        };
        keep_all(6, 320).validate().unwrap();
        // 6 × 1290² = 9 984 600 points at most.
        keep_all(6, 1290).validate().unwrap();
        let e = keep_all(6, 1291).validate().unwrap_err();
        assert!(
            e.starts_with("points = 0 (keep all) could keep up to 10000086 points"),
            "{e}"
        );
        let e = keep_all(MAX_SCAN_VIEWS, MAX_SCAN_RESOLUTION)
            .validate()
            .unwrap_err();
        assert!(e.contains("more than the limit of 10000000"), "{e}");
        // A number of points is fine at any raster size.
        ScanConfig {
            points: 5000,
            ..keep_all(MAX_SCAN_VIEWS, MAX_SCAN_RESOLUTION)
        }
        .validate()
        .unwrap();
    }
}
