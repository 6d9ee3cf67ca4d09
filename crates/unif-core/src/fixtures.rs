//! Seeded fixtures for the tests of every crate and for the conformance
//! suite (`crates/unif-conformance`): models with perturbed weights, poses,
//! world points near the joints, one `assert_close` that checks shapes
//! first, and [`unavailable`], how a test that cannot run on this machine
//! says so. Not used by the library itself.

use glam::Vec3;

use crate::aps::alpha_from_raw;
use crate::init::SplitMix64;
use crate::mlp::{GroupedMlp, MlpArchitecture};
use crate::model::zero_model;
use crate::{PartTable, Pose, Skeleton, UnifModel, WeightGradient};

/// What a fixture model looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelCase {
    /// Seed of the weights and pair parameters (SplitMix64).
    pub seed: u64,
    /// Hidden width of the part networks.
    pub width: usize,
    /// The IGR skip connection at layer 4 (off: a plain 8-layer MLP).
    pub skip: bool,
    /// Adjacent Part Seaming on (off: rigid parts).
    pub aps: bool,
    /// Whether APS differentiates through its blending weights w.
    pub weight_gradient: WeightGradient,
    /// Softplus β of the part networks (100 in the paper; smaller values
    /// make the networks smoother and the tolerances meaningful).
    pub softplus_beta: f32,
}

impl Default for ModelCase {
    fn default() -> Self {
        Self {
            seed: 1,
            width: 16,
            skip: true,
            aps: true,
            weight_gradient: WeightGradient::Include,
            softplus_beta: 10.0,
        }
    }
}

impl ModelCase {
    /// A short name for test output (`w16 skip aps`).
    pub fn name(&self) -> String {
        format!(
            "w{} {} {}{}",
            self.width,
            if self.skip { "skip" } else { "noskip" },
            if self.aps { "aps" } else { "rigid" },
            match (self.aps, self.weight_gradient) {
                (true, WeightGradient::Exclude) => "(∂w excluded)",
                _ => "",
            }
        )
    }
}

/// A model on SMPL's mean skeleton with seeded weights (uniform in
/// ±1.2/√in, biases in ±0.1) for the part networks and the projector, and
/// Competing Parts parameters α ∈ (1, 3), β ∈ (−0.5, 0.5).
pub fn model(case: &ModelCase) -> UnifModel {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).expect("SMPL's table");
    let mut m = zero_model(s, t, case.width, 4);
    if !case.skip {
        let mut arch = m.sdf.arch.clone();
        arch.skip_layers.clear();
        m.sdf = GroupedMlp::zeros(arch, m.part_count());
    }
    m.sdf.arch.softplus_beta = case.softplus_beta;
    let mut rng = SplitMix64::new(case.seed);
    let mut uniform = |lo: f32, hi: f32| lo + (hi - lo) * rng.uniform() as f32;
    for mlp in [&mut m.sdf, &mut m.projector] {
        for layer in &mut mlp.layers {
            let sc = 1.2 / (layer.in_dim as f32).sqrt();
            layer.weight.iter_mut().for_each(|w| *w = uniform(-sc, sc));
            layer.bias.iter_mut().for_each(|b| *b = uniform(-0.1, 0.1));
        }
    }
    for p in &mut m.pair_params {
        p.alpha = alpha_from_raw(uniform(1.0, 3.0));
        p.beta = uniform(-0.5, 0.5);
    }
    m.options.aps = case.aps;
    m.options.aps_weight_gradient = case.weight_gradient;
    m.validate().expect("a fixture model is valid");
    m
}

/// The architecture [`model`] gives the part networks.
pub fn sdf_arch(case: &ModelCase) -> MlpArchitecture {
    model(case).sdf.arch
}

/// A seeded pose: every joint's axis-angle uniform in ±`scale` radians per
/// component, the root moved up to 0.2 m.
pub fn pose(seed: u64, scale: f32) -> Pose {
    let mut rng = SplitMix64::new(seed);
    let mut u = |s: f32| s * (2.0 * rng.uniform() as f32 - 1.0);
    let mut p = Pose::rest(24);
    for a in &mut p.local_axis_angles {
        *a = Vec3::new(u(scale), u(scale), u(scale));
    }
    p.root_translation = Vec3::new(u(0.2), u(0.1), u(0.2));
    p
}

/// `count` world points (metres) near the posed joints, where APS blends
/// and parts compete: each a joint plus a Gaussian offset of `spread`
/// metres per axis, joints taken in turn.
pub fn points_near_joints(
    model: &UnifModel,
    pose: &Pose,
    count: usize,
    seed: u64,
    spread: f32,
) -> Vec<Vec3> {
    let joints = model
        .skeleton
        .forward_kinematics(pose)
        .expect("a fixture pose fits the skeleton")
        .joints;
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|i| {
            let j = joints[i % joints.len()];
            j + spread
                * Vec3::new(
                    rng.normal() as f32,
                    rng.normal() as f32,
                    rng.normal() as f32,
                )
        })
        .collect()
}

/// The worst absolute difference of two equally long sequences and where it
/// is: `Err` when the lengths differ (a port that dropped or added values
/// must not pass by zipping).
pub fn worst_difference(got: &[f32], want: &[f32]) -> Result<(f32, usize), String> {
    if got.len() != want.len() {
        return Err(format!("{} values, expected {}", got.len(), want.len()));
    }
    let mut worst = (0.0f32, 0usize);
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        let d = if a.is_nan() || b.is_nan() {
            f32::INFINITY
        } else {
            (a - b).abs()
        };
        if d > worst.0 {
            worst = (d, i);
        }
    }
    Ok(worst)
}

/// Panics unless `got` and `want` have the same length and agree within
/// `tolerance` (absolute) everywhere; returns the worst difference.
#[track_caller]
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tolerance: f32) -> f32 {
    match worst_difference(got, want) {
        Err(e) => panic!("{what}: {e}"),
        Ok((worst, i)) => {
            assert!(
                worst <= tolerance,
                "{what}: |Δ| {worst:e} at {i} ({} vs {}) exceeds {tolerance:e}",
                got[i],
                want[i]
            );
            worst
        }
    }
}

/// [`assert_close`] on two point lists (e.g. mesh vertices, metres),
/// compared coordinate by coordinate (x, y, z of each point in turn): the
/// point counts must match; returns the worst coordinate difference.
#[track_caller]
pub fn assert_points_close(what: &str, got: &[Vec3], want: &[Vec3], tolerance: f32) -> f32 {
    let flat = |p: &[Vec3]| -> Vec<f32> { p.iter().flat_map(|v| v.to_array()).collect() };
    assert_close(what, &flat(got), &flat(want), tolerance)
}

/// Whether this run is CI (`CI=true` or `CI=1`), where every test must run.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// A test that cannot run here (no Vulkan adapter, no Xvfb, no Chromium):
/// under CI it fails with `why`; otherwise it writes `SKIPPED <test>:
/// <why>` straight to the terminal's stderr (past the test harness's
/// capture, so the line shows in `cargo test`'s output) and the caller
/// returns.
#[track_caller]
pub fn unavailable(test: &str, why: &str) {
    if in_ci() {
        panic!("{test} cannot run under CI: {why}");
    }
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixtures_are_seeded_and_differ_by_case() {
        let a = model(&ModelCase::default());
        assert_eq!(a, model(&ModelCase::default()));
        let b = model(&ModelCase {
            skip: false,
            ..Default::default()
        });
        assert!(a.sdf.arch.skip_layers.contains(&4) && b.sdf.arch.skip_layers.is_empty());
        assert_eq!(pose(3, 0.5), pose(3, 0.5));
        assert_ne!(pose(3, 0.5), pose(4, 0.5));
        let p = points_near_joints(&a, &pose(3, 0.5), 50, 1, 0.05);
        assert_eq!(p.len(), 50);
        assert!(p.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn assert_close_checks_lengths_first() {
        assert!(worst_difference(&[1.0, 2.0], &[1.0]).is_err());
        assert_eq!(worst_difference(&[1.0, 2.5], &[1.0, 2.0]), Ok((0.5, 1)));
        assert_eq!(
            worst_difference(&[f32::NAN], &[0.0]).unwrap().0,
            f32::INFINITY
        );
        assert!(std::panic::catch_unwind(|| assert_close("x", &[1.0], &[1.0, 2.0], 1.0)).is_err());
        assert_eq!(assert_close("x", &[1.0], &[1.25], 0.5), 0.25);
        let (a, b) = (Vec3::new(1.0, 2.0, 3.0), Vec3::new(1.0, 2.5, 3.0));
        assert_eq!(assert_points_close("p", &[a, a], &[a, b], 1.0), 0.5);
        assert!(std::panic::catch_unwind(|| assert_points_close("p", &[a], &[a, b], 1.0)).is_err());
        assert!(std::panic::catch_unwind(|| assert_points_close("p", &[a], &[b], 0.1)).is_err());
    }
}
