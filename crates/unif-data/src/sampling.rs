//! Training points per frame and step (paper defaults): surface points drawn
//! from the scan's points with their normals, near points = surface +
//! N(0, σ² I), uniform points in the points' bounding box enlarged about its
//! centre. World frame, metres; seeded and deterministic.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::sequence::ScanFrame;

/// Sampling settings; `Default` is the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingConfig {
    /// Surface points per frame (drawn with replacement from the scan).
    pub surface_points: usize,
    /// Near points per frame (one per drawn surface point, cycling).
    pub near_points: usize,
    /// σ of the near-surface offsets, metres.
    pub near_sigma_m: f32,
    /// Uniform points per frame.
    pub uniform_points: usize,
    /// The bounding box is scaled by this about its centre.
    pub box_scale: f32,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        Self {
            surface_points: 5000,
            near_points: 5000,
            near_sigma_m: 0.1,
            uniform_points: 5000,
            box_scale: 1.5,
        }
    }
}

impl SamplingConfig {
    /// Checks every setting's range; the error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.near_sigma_m.is_finite() && self.near_sigma_m >= 0.0 && self.near_sigma_m <= 10.0)
        {
            return Err(format!(
                "near_sigma_m = {} must be finite and in [0, 10] metres",
                self.near_sigma_m
            ));
        }
        if !(self.box_scale.is_finite() && self.box_scale > 0.0 && self.box_scale <= 100.0) {
            return Err(format!(
                "box_scale = {} must be finite and in (0, 100]",
                self.box_scale
            ));
        }
        Ok(())
    }
}

/// One frame's training points, world frame, metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainingSamples {
    /// Points drawn from the scan.
    pub surface: Vec<Vec3>,
    /// Unit normal of each surface point.
    pub surface_normals: Vec<Vec3>,
    /// Surface points moved by N(0, σ² I) offsets (σ = `near_sigma_m`).
    pub near: Vec<Vec3>,
    /// Points uniform in the enlarged bounding box of the scan.
    pub uniform: Vec<Vec3>,
}

/// Draws the training points of one frame; same frame, config and seed give
/// the same samples. A frame without points gives empty surface and near sets.
pub fn sample_training_points(
    frame: &ScanFrame,
    cfg: &SamplingConfig,
    seed: u64,
) -> TrainingSamples {
    let mut rng = Rng::new(seed);
    let n = frame.points.len();
    let mut out = TrainingSamples::default();
    if n == 0 {
        return out;
    }
    let picks: Vec<usize> = (0..cfg.surface_points).map(|_| rng.below(n)).collect();
    out.surface = picks.iter().map(|&i| frame.points[i]).collect();
    out.surface_normals = picks.iter().map(|&i| frame.normals[i]).collect();
    out.near = (0..cfg.near_points)
        .map(|k| {
            let base = if picks.is_empty() {
                frame.points[rng.below(n)]
            } else {
                out.surface[k % picks.len()]
            };
            base + rng.normal3() * cfg.near_sigma_m
        })
        .collect();
    let (lo, hi) =
        unif_mesh::mesh::bounds(&frame.points).expect("a frame has points (checked on load)");
    let centre = (lo + hi) * 0.5;
    let half = (hi - lo) * 0.5 * cfg.box_scale;
    out.uniform = (0..cfg.uniform_points)
        .map(|_| {
            centre
                + Vec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ) * half
        })
        .collect();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::Pose;

    fn frame() -> ScanFrame {
        let mut rng = Rng::new(9);
        let points: Vec<Vec3> = (0..2000)
            .map(|_| rng.unit3() * Vec3::new(0.3, 0.9, 0.2) + Vec3::new(0.0, 1.0, 0.0))
            .collect();
        let normals = points.iter().map(|p| (*p - Vec3::Y).normalize()).collect();
        ScanFrame {
            points,
            normals,
            pose: Pose::rest(24),
            name: "f".into(),
        }
    }

    #[test]
    fn defaults_are_the_papers_and_sets_have_their_statistics() {
        let cfg = SamplingConfig::default();
        assert_eq!(
            (cfg.surface_points, cfg.near_points, cfg.uniform_points),
            (5000, 5000, 5000)
        );
        let f = frame();
        let s = sample_training_points(&f, &cfg, 1);
        assert_eq!(s.surface.len(), 5000);
        assert_eq!(s.near.len(), 5000);
        assert_eq!(s.uniform.len(), 5000);
        // Surface points are scan points with their own normals.
        for (p, n) in s.surface.iter().zip(&s.surface_normals) {
            let i = f.points.iter().position(|q| q == p).unwrap();
            assert_eq!(f.normals[i], *n);
        }
        // Near offsets: mean ≈ 0, per-axis std ≈ 0.1 m.
        let d: Vec<Vec3> = s
            .near
            .iter()
            .zip(&s.surface)
            .map(|(a, b)| *a - *b)
            .collect();
        let mean = d.iter().copied().sum::<Vec3>() / 5000.0;
        let var = d.iter().map(|v| (*v - mean) * (*v - mean)).sum::<Vec3>() / 5000.0;
        assert!(mean.abs().max_element() < 0.01, "{mean}");
        for s in [var.x, var.y, var.z] {
            assert!((s.sqrt() - 0.1).abs() < 0.005, "std {}", s.sqrt());
        }
        // Uniform points fill the 1.5× box and nothing beyond.
        let (lo, hi) = unif_mesh::mesh::bounds(&f.points).unwrap();
        let (c, h) = ((lo + hi) * 0.5, (hi - lo) * 0.75);
        let (ulo, uhi) = unif_mesh::mesh::bounds(&s.uniform).unwrap();
        assert!(((ulo - (c - h)).abs().max_element()) < 0.02);
        assert!(((uhi - (c + h)).abs().max_element()) < 0.02);
        assert!(
            s.uniform
                .iter()
                .all(|p| (*p - c).abs().cmple(h + 1e-6).all())
        );
    }

    #[test]
    fn seeded_and_deterministic() {
        let f = frame();
        let cfg = SamplingConfig::default();
        assert_eq!(
            sample_training_points(&f, &cfg, 4),
            sample_training_points(&f, &cfg, 4)
        );
        assert_ne!(
            sample_training_points(&f, &cfg, 4),
            sample_training_points(&f, &cfg, 5)
        );
    }

    #[test]
    fn config_is_strict() {
        assert!(toml::from_str::<SamplingConfig>("near_sigma = 0.1").is_err());
        let c: SamplingConfig = toml::from_str("surface_points = 10").unwrap();
        assert_eq!(c.near_points, 5000);
        assert!(
            SamplingConfig {
                near_sigma_m: f32::NAN,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }
}
