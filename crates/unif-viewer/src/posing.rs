//! The pose being edited: one local rotation per joint (axis-angle,
//! radians, relative to the parent joint's frame, as `unif_core::Pose`)
//! and the root translation (metres, world frame). The sliders show each
//! joint's rotation as Euler angles in **degrees**, intrinsic X then Y then
//! Z (`glam::EulerRot::XYZ`: R = Rx·Ry·Rz).

use glam::{EulerRot, Quat, Vec3};
use unif_core::Pose;

/// Slider range for every Euler angle, degrees.
pub const EULER_LIMIT_DEG: f32 = 180.0;

/// Axis-angle (radians) → Euler XYZ (degrees).
pub fn euler_deg_from_axis_angle(axis_angle: Vec3) -> [f32; 3] {
    let q = if axis_angle.length_squared() > 0.0 {
        Quat::from_scaled_axis(axis_angle)
    } else {
        Quat::IDENTITY
    };
    let (x, y, z) = q.to_euler(EulerRot::XYZ);
    [x.to_degrees(), y.to_degrees(), z.to_degrees()]
}

/// Euler XYZ (degrees) → axis-angle (radians, angle in [0, π]).
pub fn axis_angle_from_euler_deg(euler_deg: [f32; 3]) -> Vec3 {
    let [x, y, z] = euler_deg.map(f32::to_radians);
    let q = Quat::from_euler(EulerRot::XYZ, x, y, z);
    // Take the shortest rotation so the angle stays in [0, π].
    let q = if q.w < 0.0 { -q } else { q };
    q.to_scaled_axis()
}

/// The edited pose, the selected joint and the pose to reset to.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseEditor {
    /// The pose being edited.
    pub pose: Pose,
    /// The pose a reset returns to.
    pub rest: Pose,
    /// The joint the sliders edit.
    pub selected: Option<usize>,
    /// Euler angles shown by the sliders for each joint (degrees); kept so
    /// that a slider does not jump between equivalent angle triples.
    euler_deg: Vec<[f32; 3]>,
}

impl PoseEditor {
    /// Starts at the rest pose of a skeleton with `joints` joints.
    pub fn new(joints: usize) -> Self {
        let rest = Pose::rest(joints);
        Self {
            pose: rest.clone(),
            rest,
            selected: None,
            euler_deg: vec![[0.0; 3]; joints],
        }
    }

    /// Joints of the pose.
    pub fn joint_count(&self) -> usize {
        self.pose.local_axis_angles.len()
    }

    /// Euler angles (degrees) of `joint` as the sliders show them.
    pub fn euler_deg(&self, joint: usize) -> [f32; 3] {
        self.euler_deg[joint]
    }

    /// Sets `joint`'s rotation from Euler angles (degrees).
    pub fn set_euler_deg(&mut self, joint: usize, euler_deg: [f32; 3]) {
        self.euler_deg[joint] = euler_deg;
        self.pose.local_axis_angles[joint] = axis_angle_from_euler_deg(euler_deg);
    }

    /// Replaces the whole pose (a motion frame); its joint count must match.
    pub fn set_pose(&mut self, pose: Pose) {
        assert_eq!(pose.local_axis_angles.len(), self.joint_count());
        self.euler_deg = pose
            .local_axis_angles
            .iter()
            .map(|&a| euler_deg_from_axis_angle(a))
            .collect();
        self.pose = pose;
    }

    /// Back to the rest pose (the selection is kept).
    pub fn reset(&mut self) {
        let rest = self.rest.clone();
        self.set_pose(rest);
    }

    /// Back to rest for one joint only.
    pub fn reset_joint(&mut self, joint: usize) {
        self.set_euler_deg(joint, [0.0; 3]);
    }

    /// Whether the pose equals the reset pose.
    pub fn is_rest(&self) -> bool {
        self.pose == self.rest
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_matches_rotation() {
        for e in [[30.0, 0.0, 0.0], [0.0, -45.0, 10.0], [20.0, 35.0, -70.0]] {
            let aa = axis_angle_from_euler_deg(e);
            let back = euler_deg_from_axis_angle(aa);
            for k in 0..3 {
                assert!((back[k] - e[k]).abs() < 1e-3, "{e:?} → {back:?}");
            }
        }
        // A pure X rotation of 30° is the axis-angle (π/6, 0, 0).
        let aa = axis_angle_from_euler_deg([30.0, 0.0, 0.0]);
        assert!((aa - Vec3::new(30f32.to_radians(), 0.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn editing_and_reset() {
        let mut ed = PoseEditor::new(24);
        assert!(ed.is_rest());
        ed.set_euler_deg(18, [0.0, 0.0, 90.0]);
        assert!((ed.pose.local_axis_angles[18].z - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
        assert!(!ed.is_rest());
        ed.reset();
        assert!(ed.is_rest());
        assert_eq!(ed.euler_deg(18), [0.0; 3]);
    }
}
