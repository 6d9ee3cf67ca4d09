//! Posing the rest avatar: linear blend skinning with the smooth weights of
//! [`super::body`], then pose-dependent cloth folds (displacement along the
//! posed normal that grows with the bend of nearby joints), so the clothed
//! shape is not a rigid function of the bones. Metres, world frame.

use glam::{Mat3, Vec3};
use rayon::prelude::*;
use unif_core::{Pose, Skeleton};

use super::body::{Material, RestAvatar};
use unif_mesh::Mesh;

/// Joints whose bend makes folds, with the fold amplitude (metres) at full
/// bend and the radius (metres) of the region around the joint they affect.
const FOLD_JOINTS: [(usize, f32, f32); 12] = [
    (18, 0.009, 0.13), // elbows
    (19, 0.009, 0.13),
    (16, 0.008, 0.12), // shoulders (armpit and sleeve top)
    (17, 0.008, 0.12),
    (4, 0.010, 0.14), // knees
    (5, 0.010, 0.14),
    (1, 0.009, 0.15), // hips (groin, seat)
    (2, 0.009, 0.15),
    (3, 0.008, 0.16), // spine bends and twists: belly and back
    (6, 0.008, 0.16),
    (9, 0.006, 0.16),
    (0, 0.004, 0.14),
];

/// The posed clothed mesh (vertex normals and colours included).
pub fn pose_avatar(skeleton: &Skeleton, avatar: &RestAvatar, pose: &Pose) -> Mesh {
    let posed = skeleton
        .forward_kinematics(pose)
        .expect("synthetic poses are valid");
    let rest = skeleton.rest_joints();
    let g: &[Mat3] = &posed.global_rotations;
    let j: &[Vec3] = &posed.joints;
    let m = &avatar.mesh;
    let mut vertices: Vec<Vec3> = m
        .positions
        .par_iter()
        .zip(&avatar.weights)
        .map(|(&v, w)| {
            let mut out = Vec3::ZERO;
            for &(b, wt) in w {
                if wt > 0.0 {
                    let b = b as usize;
                    out += (g[b] * (v - rest[b]) + j[b]) * wt;
                }
            }
            out
        })
        .collect();
    let mut mesh = Mesh {
        positions: vertices.clone(),
        triangles: m.triangles.clone(),
        normals: None,
        colors: m.colors.clone(),
        labels: None,
    };
    let normals = mesh.vertex_normals();
    // Bend of each joint: its local rotation angle (radians).
    let bend: Vec<f32> = pose.local_axis_angles.iter().map(|a| a.length()).collect();
    vertices
        .par_iter_mut()
        .zip(&m.positions)
        .zip(&avatar.materials)
        .zip(&normals)
        .for_each(|(((v, &rest_v), mat), n)| {
            if !mat.is_cloth() {
                return;
            }
            let mut d = 0.0;
            for &(jt, amp, radius) in &FOLD_JOINTS {
                let r = (rest_v - rest[jt]).length();
                if r > 2.0 * radius {
                    continue;
                }
                let near = (-(r / radius).powi(2)).exp();
                let strength = (bend[jt] / 1.2).min(1.3);
                // Ripples around the joint: rings along the bone axis broken
                // up around the limb, phase shifting with the bend direction.
                let axis = pose.local_axis_angles[jt].normalize_or_zero();
                let q = rest_v - rest[jt];
                let ring =
                    (q.length() * TAU_OVER_FOLD + 3.0 * axis.dot(q.normalize_or_zero())).sin();
                let cross = (q.x * 37.0 + q.z * 23.0 - q.y * 11.0).sin();
                d += amp * strength * near * (0.7 * ring + 0.3 * cross);
            }
            // Loose hem: the shirt bottom and skirt flare out with motion.
            if *mat == Material::Lower || *mat == Material::Shirt {
                d += 0.002 * (bend[0] + bend[3]).min(1.0);
            }
            *v += *n * d;
        });
    mesh.positions = vertices;
    mesh.normals = Some(mesh.vertex_normals());
    mesh
}

/// 2π over the fold wavelength (5 cm).
const TAU_OVER_FOLD: f32 = std::f32::consts::TAU / 0.05;
