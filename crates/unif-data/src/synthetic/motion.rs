//! Named motions of the synthetic subject, as poses of the SMPL skeleton
//! over a phase t ∈ [0, 1). Angles in radians, joint-local (parent frame);
//! world axes at rest: x the body's left, y up, z forward.

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};
use std::f32::consts::{PI, TAU};
use unif_core::Pose;
use unif_core::rotation::{axis_angle_from_matrix, rodrigues};

/// A motion; `*Extreme` variants go far outside the training range (for
/// extrapolation tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// A walk cycle.
    Walk,
    /// Lateral arm raises to about horizontal, the arms out of phase.
    ArmRaise,
    /// Squatting down and up, the arms swinging with it.
    Squat,
    /// The torso twisting left and right.
    TorsoTwist,
    /// A forward kick of the right leg.
    Kick,
    /// The right arm raised sideways, waving.
    Wave,
    /// Arms straight overhead, torso bent sideways.
    ArmsOverheadExtreme,
    /// A high straight-leg kick.
    HighKickExtreme,
    /// A deep lunge with a twisted torso.
    LungeExtreme,
}

impl Motion {
    /// Every motion, the ordinary ones first.
    pub const ALL: [Motion; 9] = [
        Motion::Walk,
        Motion::ArmRaise,
        Motion::Squat,
        Motion::TorsoTwist,
        Motion::Kick,
        Motion::Wave,
        Motion::ArmsOverheadExtreme,
        Motion::HighKickExtreme,
        Motion::LungeExtreme,
    ];

    /// The motion's snake_case name (as in configs).
    pub fn name(self) -> &'static str {
        match self {
            Motion::Walk => "walk",
            Motion::ArmRaise => "arm_raise",
            Motion::Squat => "squat",
            Motion::TorsoTwist => "torso_twist",
            Motion::Kick => "kick",
            Motion::Wave => "wave",
            Motion::ArmsOverheadExtreme => "arms_overhead_extreme",
            Motion::HighKickExtreme => "high_kick_extreme",
            Motion::LungeExtreme => "lunge_extreme",
        }
    }

    /// True for the motions meant as far-from-training extrapolation poses.
    pub fn is_extreme(self) -> bool {
        matches!(
            self,
            Motion::ArmsOverheadExtreme | Motion::HighKickExtreme | Motion::LungeExtreme
        )
    }
}

fn rx(a: f32) -> Mat3 {
    Mat3::from_rotation_x(a)
}
fn ry(a: f32) -> Mat3 {
    Mat3::from_rotation_y(a)
}
fn rz(a: f32) -> Mat3 {
    Mat3::from_rotation_z(a)
}

/// Local joint rotations being built, as matrices.
struct Builder {
    r: [Mat3; 24],
    root: Vec3,
}

impl Builder {
    fn new() -> Self {
        Self {
            r: [Mat3::IDENTITY; 24],
            root: Vec3::ZERO,
        }
    }
    /// Post-multiplies a rotation onto joint j (applied in j's local frame).
    fn rot(&mut self, j: usize, m: Mat3) -> &mut Self {
        self.r[j] *= m;
        self
    }
    fn pose(&self) -> Pose {
        Pose {
            local_axis_angles: self.r.iter().map(|m| axis_angle_from_matrix(*m)).collect(),
            root_translation: self.root,
        }
    }
}

// Joint indices.
const L_HIP: usize = 1;
const R_HIP: usize = 2;
const SPINE1: usize = 3;
const L_KNEE: usize = 4;
const R_KNEE: usize = 5;
const SPINE2: usize = 6;
const L_ANKLE: usize = 7;
const R_ANKLE: usize = 8;
const SPINE3: usize = 9;
const NECK: usize = 12;
const L_COLLAR: usize = 13;
const R_COLLAR: usize = 14;
const HEAD: usize = 15;
const L_SHOULDER: usize = 16;
const R_SHOULDER: usize = 17;
const L_ELBOW: usize = 18;
const R_ELBOW: usize = 19;
const L_WRIST: usize = 20;
const R_WRIST: usize = 21;

/// Relaxed stance: arms hanging at the sides, elbows a little bent.
fn relaxed(b: &mut Builder) {
    // Arm abduction about z (left arm points +x at rest: negative lowers it).
    b.rot(L_SHOULDER, rz(-1.2)).rot(R_SHOULDER, rz(1.2));
    b.rot(L_ELBOW, ry(-0.25)).rot(R_ELBOW, ry(0.25));
    b.rot(L_COLLAR, rz(-0.08)).rot(R_COLLAR, rz(0.08));
}

/// Leg flexion at the hip (positive: thigh forward), the knee (positive:
/// shin back) and the ankle, for side `s` (+1 left, −1 right).
fn leg(b: &mut Builder, left: bool, hip: f32, knee: f32, ankle: f32) {
    let (h, k, a) = if left {
        (L_HIP, L_KNEE, L_ANKLE)
    } else {
        (R_HIP, R_KNEE, R_ANKLE)
    };
    b.rot(h, rx(-hip)).rot(k, rx(knee)).rot(a, rx(ankle));
}

/// Shoulder swing forward (positive) for a hanging arm, about world x.
fn arm_swing(b: &mut Builder, left: bool, swing: f32) {
    let j = if left { L_SHOULDER } else { R_SHOULDER };
    b.r[j] = rx(-swing) * b.r[j];
}

/// The pose of `motion` at phase `t` (one cycle per unit), scaled by
/// `amplitude` (1 = the nominal range).
pub fn pose_at(motion: Motion, t: f32, amplitude: f32) -> Pose {
    let mut b = Builder::new();
    let a = amplitude;
    let w = TAU * t;
    match motion {
        Motion::Walk => {
            relaxed(&mut b);
            let s = w.sin();
            for (left, sign) in [(true, 1.0f32), (false, -1.0)] {
                let phase = w + if left { 0.0 } else { PI };
                let hip = 0.42 * a * phase.sin();
                let knee = a * (0.15 + 0.55 * (0.5 + 0.5 * (phase + 1.2).sin()).powi(2));
                leg(&mut b, left, hip, knee, -0.15 * a * phase.cos());
                arm_swing(&mut b, left, -0.35 * a * phase.sin() * sign * sign);
            }
            b.rot(L_ELBOW, ry(-0.2 * a)).rot(R_ELBOW, ry(0.2 * a));
            b.rot(SPINE2, ry(0.08 * a * s));
            b.rot(0, ry(-0.06 * a * s));
            b.root = Vec3::new(0.0, 0.015 * a * (2.0 * w).cos(), 0.0);
        }
        Motion::ArmRaise => {
            relaxed(&mut b);
            // Lateral raise: from hanging to about horizontal, the arms out of phase.
            let l = 0.5 - 0.5 * w.cos();
            let r = 0.5 - 0.5 * (w + 0.8).cos();
            b.rot(L_SHOULDER, rz(1.15 * a * l))
                .rot(R_SHOULDER, rz(-1.15 * a * r));
            b.rot(L_ELBOW, ry(-0.6 * a * l))
                .rot(R_ELBOW, ry(0.6 * a * r));
            b.rot(SPINE3, rz(0.06 * a * (l - r)));
        }
        Motion::Squat => {
            relaxed(&mut b);
            let d = a * (0.5 - 0.5 * w.cos());
            for left in [true, false] {
                leg(&mut b, left, 1.1 * d, 1.9 * d, -0.75 * d);
                arm_swing(&mut b, left, 1.1 * d);
            }
            b.rot(SPINE1, rx(0.35 * d));
            b.rot(L_ELBOW, ry(-0.3 * d)).rot(R_ELBOW, ry(0.3 * d));
            b.root = Vec3::new(0.0, -0.33 * d, -0.04 * d);
        }
        Motion::TorsoTwist => {
            relaxed(&mut b);
            let s = a * w.sin();
            b.rot(SPINE1, ry(0.22 * s))
                .rot(SPINE2, ry(0.22 * s))
                .rot(SPINE3, ry(0.2 * s));
            b.rot(NECK, ry(-0.15 * s));
            b.rot(L_ELBOW, ry(-0.7 * a)).rot(R_ELBOW, ry(0.7 * a));
            arm_swing(&mut b, true, 0.3 * s);
            arm_swing(&mut b, false, -0.3 * s);
            b.rot(SPINE2, rx(0.1 * a * (2.0 * w).sin()));
        }
        Motion::Kick => {
            relaxed(&mut b);
            let k = a * (0.5 - 0.5 * w.cos());
            let knee = a * 0.9 * (w.sin().max(0.0)) + 0.1 * k;
            leg(&mut b, false, 0.95 * k, knee, -0.2 * k);
            leg(&mut b, true, -0.05 * k, 0.1 * k, 0.05 * k);
            arm_swing(&mut b, true, 0.5 * k);
            arm_swing(&mut b, false, -0.4 * k);
            b.rot(SPINE1, rx(-0.08 * k));
        }
        Motion::Wave => {
            relaxed(&mut b);
            // Right arm raised sideways, forearm up, waving.
            b.rot(R_SHOULDER, rz(-1.25 * a));
            b.rot(R_ELBOW, rz(-1.5 * a) * ry(0.2 * w.sin() * a));
            b.rot(R_WRIST, rz(-0.35 * a * w.sin()));
            b.rot(HEAD, ry(-0.25 * a) * rx(0.1 * (2.0 * w).sin()));
            b.rot(SPINE3, rz(0.05 * a));
        }
        Motion::ArmsOverheadExtreme => {
            let u = 0.5 - 0.5 * w.cos();
            b.rot(L_SHOULDER, rz(0.9 + 0.35 * u))
                .rot(R_SHOULDER, rz(-0.9 - 0.35 * u));
            b.rot(L_COLLAR, rz(0.25)).rot(R_COLLAR, rz(-0.25));
            b.rot(L_ELBOW, ry(-0.2)).rot(R_ELBOW, ry(0.2));
            let side = 0.35 * a * w.sin();
            b.rot(SPINE1, rz(side))
                .rot(SPINE2, rz(side))
                .rot(SPINE3, rz(0.7 * side));
            b.rot(L_WRIST, rz(0.3)).rot(R_WRIST, rz(-0.3));
        }
        Motion::HighKickExtreme => {
            relaxed(&mut b);
            let k = a * (0.5 - 0.5 * w.cos());
            leg(&mut b, true, 1.75 * k, 0.05 * k, -0.4 * k);
            leg(&mut b, false, -0.15 * k, 0.15 * k, 0.0);
            b.rot(L_SHOULDER, rz(0.9 * k)).rot(R_SHOULDER, rz(-1.1 * k));
            b.rot(SPINE1, rx(-0.25 * k));
            b.rot(0, rx(-0.15 * k));
        }
        Motion::LungeExtreme => {
            relaxed(&mut b);
            let d = a * (0.5 - 0.5 * w.cos());
            leg(&mut b, true, 1.4 * d, 1.6 * d, -0.3 * d);
            leg(&mut b, false, -0.75 * d, 1.2 * d, 0.3 * d);
            let twist = 0.5 * d;
            b.rot(SPINE1, ry(twist))
                .rot(SPINE2, ry(twist))
                .rot(SPINE3, ry(0.6 * twist));
            b.rot(L_SHOULDER, rz(1.2 * d)).rot(R_SHOULDER, rz(-1.2 * d));
            b.root = Vec3::new(0.0, -0.35 * d, 0.08 * d);
        }
    }
    b.pose()
}

/// Sanity: every generated rotation is a proper rotation of bounded angle.
pub fn max_joint_angle(pose: &Pose) -> f32 {
    pose.local_axis_angles
        .iter()
        .map(|a| {
            let _ = rodrigues(*a);
            a.length()
        })
        .fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::Skeleton;

    #[test]
    fn motions_are_valid_and_extremes_go_further() {
        let skel = Skeleton::smpl_mean();
        for m in Motion::ALL {
            for i in 0..8 {
                let p = pose_at(m, i as f32 / 8.0, 1.0);
                p.validate(24).unwrap();
                assert!(max_joint_angle(&p) < PI, "{m:?}");
                skel.forward_kinematics(&p).unwrap();
            }
        }
        // The extreme arm motion lifts the wrists far above where any
        // training motion takes them.
        let wrist_y = |m: Motion| {
            (0..16)
                .map(|i| {
                    skel.forward_kinematics(&pose_at(m, i as f32 / 16.0, 1.0))
                        .unwrap()
                        .joints[20]
                        .y
                })
                .fold(f32::MIN, f32::max)
        };
        let train_max = [
            Motion::Walk,
            Motion::ArmRaise,
            Motion::Squat,
            Motion::TorsoTwist,
            Motion::Kick,
        ]
        .map(wrist_y)
        .into_iter()
        .fold(f32::MIN, f32::max);
        assert!(wrist_y(Motion::ArmsOverheadExtreme) > train_max + 0.3);
        // Walking hangs the arms down: wrists below the shoulders.
        let p = skel
            .forward_kinematics(&pose_at(Motion::Walk, 0.0, 1.0))
            .unwrap();
        assert!(p.joints[20].y < p.joints[16].y - 0.3 && p.joints[21].y < p.joints[17].y - 0.3);
    }
}
