//! A small analytic body for tests and benchmarks: points with exact
//! normals on capsules around the bones of a posed SMPL skeleton. It is a
//! fixture (cheap, exact, dependency-free), not the synthetic clothed
//! human of `unif-data`.

use glam::Vec3;
use unif_core::init::SplitMix64;
use unif_core::{Pose, Skeleton};
use unif_data::ScanFrame;

/// Capsule radius per bone (metres) by child joint.
fn radius(child: usize) -> f32 {
    match child {
        1 | 2 | 3 | 6 | 9 => 0.09,
        4 | 5 => 0.06,
        7 | 8 | 10 | 11 => 0.045,
        12 | 15 => 0.06,
        13 | 14 => 0.05,
        16..=19 => 0.04,
        _ => 0.03,
    }
}

/// A mild random pose (radians) with a few large joint bends.
pub fn toy_pose(rng: &mut SplitMix64, joints: usize, amplitude: f32) -> Pose {
    let mut pose = Pose::rest(joints);
    for j in 1..joints {
        let a = amplitude
            * if matches!(j, 4 | 5 | 16..=19) {
                2.0
            } else {
                0.5
            };
        pose.local_axis_angles[j] = Vec3::new(
            (rng.uniform() as f32 * 2.0 - 1.0) * a,
            (rng.uniform() as f32 * 2.0 - 1.0) * a,
            (rng.uniform() as f32 * 2.0 - 1.0) * a,
        );
    }
    pose
}

/// Scan frames: `points` samples per frame on the union of bone capsules
/// (points inside another capsule are dropped, so the cloud is the outer
/// surface), outward normals, seeded.
pub fn capsule_frames(
    skeleton: &Skeleton,
    frames: usize,
    points: usize,
    seed: u64,
) -> Vec<ScanFrame> {
    let mut rng = SplitMix64::new(seed);
    (0..frames)
        .map(|f| {
            let pose = toy_pose(&mut rng, skeleton.len(), 0.4);
            let posed = skeleton.forward_kinematics(&pose).expect("valid pose");
            let bones: Vec<(Vec3, Vec3, f32)> = (1..skeleton.len())
                .map(|j| {
                    let p = skeleton.parent(j).expect("non-root");
                    (posed.joints[p], posed.joints[j], radius(j))
                })
                .collect();
            let sdf = |x: Vec3| {
                bones
                    .iter()
                    .map(|&(a, b, r)| {
                        let ab = b - a;
                        let t = ((x - a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
                        (x - (a + ab * t)).length() - r
                    })
                    .fold(f32::INFINITY, f32::min)
            };
            let mut pts = Vec::with_capacity(points);
            let mut nrm = Vec::with_capacity(points);
            while pts.len() < points {
                let (a, b, r) = bones[(rng.next_u64() % bones.len() as u64) as usize];
                let t = rng.uniform() as f32;
                let axis = (b - a).normalize_or_zero();
                let side = axis.any_orthonormal_vector();
                let up = axis.cross(side);
                let phi = rng.uniform() as f32 * std::f32::consts::TAU;
                let n = side * phi.cos() + up * phi.sin();
                let x = a + (b - a) * t + n * r;
                if sdf(x) > -1e-4 {
                    pts.push(x);
                    nrm.push(n);
                }
            }
            ScanFrame {
                points: pts,
                normals: nrm,
                pose,
                name: format!("toy_{f:03}"),
            }
        })
        .collect()
}
