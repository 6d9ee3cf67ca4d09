//! Kinematic trees, poses and forward kinematics.
//!
//! Positions are in metres in the world frame (y up, +x the body's left for
//! SMPL). A [`Pose`] holds one local axis-angle per joint (joint 0's is the
//! global orientation) and a root translation.

use glam::{Mat3, Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::rotation::{axis_angle_from_matrix, rodrigues};

/// Number of joints of the SMPL skeleton.
pub const SMPL_JOINT_COUNT: usize = 24;

/// Most joints of a skeleton (the part table is quadratic in them).
pub const MAX_JOINTS: usize = 1024;

/// Shortest bone (a joint's distance from its parent in the rest pose,
/// metres): a zero-length bone has no direction, and the part frames and
/// APS seams divide by its length.
pub const MIN_BONE_M: f32 = 1e-3;

/// Largest rest-joint coordinate, metres (squares of larger ones lose the
/// precision, then the finiteness, the part frames need).
pub const MAX_REST_COORD_M: f32 = 1e4;

/// SMPL joint names, in index order.
pub const SMPL_JOINT_NAMES: [&str; SMPL_JOINT_COUNT] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL parents (`None` for the root).
pub const SMPL_PARENTS: [Option<usize>; SMPL_JOINT_COUNT] = [
    None,
    Some(0),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(9),
    Some(9),
    Some(12),
    Some(13),
    Some(14),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
    Some(20),
    Some(21),
];

/// Approximate rest (T-pose) joints of the mean SMPL body, metres.
pub const SMPL_MEAN_REST_JOINTS: [[f32; 3]; SMPL_JOINT_COUNT] = [
    [0.00, -0.22, 0.03],
    [0.07, -0.31, 0.02],
    [-0.07, -0.31, 0.02],
    [0.00, -0.11, 0.00],
    [0.105, -0.68, 0.02],
    [-0.105, -0.68, 0.02],
    [0.005, 0.03, 0.00],
    [0.09, -1.08, -0.03],
    [-0.09, -1.08, -0.03],
    [0.00, 0.08, 0.03],
    [0.12, -1.14, 0.095],
    [-0.12, -1.14, 0.095],
    [0.00, 0.29, -0.015],
    [0.077, 0.195, -0.01],
    [-0.077, 0.195, -0.01],
    [0.005, 0.39, 0.04],
    [0.195, 0.238, -0.019],
    [-0.195, 0.238, -0.019],
    [0.45, 0.222, -0.04],
    [-0.45, 0.222, -0.04],
    [0.716, 0.233, -0.04],
    [-0.716, 0.233, -0.04],
    [0.805, 0.224, -0.05],
    [-0.805, 0.224, -0.05],
];

/// Why a skeleton or pose was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SkeletonError {
    /// No joints at all.
    #[error("skeleton has no joints")]
    Empty,
    /// More joints than [`MAX_JOINTS`].
    #[error("skeleton has {0} joints, more than the limit of {MAX_JOINTS}")]
    TooManyJoints(usize),
    /// The names, parents and rest joints have different lengths.
    #[error(
        "skeleton lists {names} names, {parents} parents and {rest} rest joints; they must agree"
    )]
    LengthMismatch {
        /// Joint names given.
        names: usize,
        /// Parents given.
        parents: usize,
        /// Rest joints given.
        rest: usize,
    },
    /// A parent that is not an earlier joint (parents must come before children).
    #[error("joint {joint} ('{name}') has parent {parent}, which is not an earlier joint")]
    BadParent {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The parent index given.
        parent: usize,
    },
    /// A joint other than 0 without a parent.
    #[error("joint {joint} ('{name}') has no parent, but only joint 0 may be the root")]
    ExtraRoot {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
    },
    /// Joint 0 (named here) has a parent.
    #[error("joint 0 ('{0}') must be the root (no parent)")]
    RootHasParent(String),
    /// A rest joint position is NaN or infinite.
    #[error("rest joint {joint} ('{name}') is not finite: {value:?}")]
    NonFinite {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The position given, metres.
        value: [f32; 3],
    },
    /// A joint name that is empty or used by an earlier joint (poses and
    /// joint maps find joints by name).
    #[error("joint {joint} has the name '{name}', {why}")]
    BadName {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// `empty` or which joint has it already.
        why: String,
    },
    /// A rest joint coordinate beyond [`MAX_REST_COORD_M`].
    #[error(
        "rest joint {joint} ('{name}') is at {value:?} m, beyond ±{MAX_REST_COORD_M} m on an axis"
    )]
    TooFar {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The position given, metres.
        value: [f32; 3],
    },
    /// A joint closer to its parent than [`MIN_BONE_M`] in the rest pose.
    #[error(
        "rest joint {joint} ('{name}') is {length_mm:.4} mm from its parent '{parent}': bones must \
         be at least {} mm long",
        MIN_BONE_M * 1000.0
    )]
    ShortBone {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// Its parent's name.
        parent: String,
        /// The bone's length, millimetres.
        length_mm: f32,
    },
    /// A pose whose joint count differs from the skeleton's.
    #[error("pose has {got} joint rotations, the skeleton has {expected} joints")]
    PoseJointCount {
        /// Joints of the skeleton.
        expected: usize,
        /// Rotations in the pose.
        got: usize,
    },
    /// A pose rotation is NaN or infinite.
    #[error("pose value is not finite at joint {joint}: {value:?}")]
    PoseNonFinite {
        /// The joint.
        joint: usize,
        /// The value given.
        value: [f32; 3],
    },
    /// A pose's root translation is NaN or infinite.
    #[error("pose root translation is not finite: {0:?}")]
    PoseTranslationNonFinite([f32; 3]),
}

/// A kinematic tree: joint names, parents (each before its children) and
/// rest-pose joint positions in metres. Deserialising goes through
/// [`Skeleton::new`], so a stored skeleton is checked like a built one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SkeletonFields")]
pub struct Skeleton {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    rest_joints: Vec<Vec3>,
}

/// The serialised fields of a [`Skeleton`], before validation.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SkeletonFields {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    rest_joints: Vec<Vec3>,
}

impl TryFrom<SkeletonFields> for Skeleton {
    type Error = SkeletonError;

    fn try_from(f: SkeletonFields) -> Result<Self, SkeletonError> {
        Skeleton::new(f.names, f.parents, f.rest_joints)
    }
}

impl Skeleton {
    /// Builds and validates a skeleton: joint 0 is the only root and every
    /// parent index is smaller than its child's.
    pub fn new(
        names: Vec<String>,
        parents: Vec<Option<usize>>,
        rest_joints: Vec<Vec3>,
    ) -> Result<Self, SkeletonError> {
        if names.is_empty() {
            return Err(SkeletonError::Empty);
        }
        if names.len() > MAX_JOINTS {
            return Err(SkeletonError::TooManyJoints(names.len()));
        }
        if names.len() != parents.len() || names.len() != rest_joints.len() {
            return Err(SkeletonError::LengthMismatch {
                names: names.len(),
                parents: parents.len(),
                rest: rest_joints.len(),
            });
        }
        if parents[0].is_some() {
            return Err(SkeletonError::RootHasParent(names[0].clone()));
        }
        for (j, p) in parents.iter().enumerate().skip(1) {
            match *p {
                None => {
                    return Err(SkeletonError::ExtraRoot {
                        joint: j,
                        name: names[j].clone(),
                    });
                }
                Some(p) if p >= j => {
                    return Err(SkeletonError::BadParent {
                        joint: j,
                        name: names[j].clone(),
                        parent: p,
                    });
                }
                _ => {}
            }
        }
        let mut seen = std::collections::HashMap::with_capacity(names.len());
        for (j, name) in names.iter().enumerate() {
            let why = if name.is_empty() {
                Some("empty".to_string())
            } else {
                seen.insert(name.as_str(), j)
                    .map(|first| format!("which joint {first} has already"))
            };
            if let Some(why) = why {
                return Err(SkeletonError::BadName {
                    joint: j,
                    name: name.clone(),
                    why,
                });
            }
        }
        for (j, r) in rest_joints.iter().enumerate() {
            if !r.is_finite() {
                return Err(SkeletonError::NonFinite {
                    joint: j,
                    name: names[j].clone(),
                    value: r.to_array(),
                });
            }
            if r.abs().max_element() > MAX_REST_COORD_M {
                return Err(SkeletonError::TooFar {
                    joint: j,
                    name: names[j].clone(),
                    value: r.to_array(),
                });
            }
        }
        for (j, p) in parents.iter().enumerate() {
            if let &Some(p) = p {
                let length = (rest_joints[j] - rest_joints[p]).length();
                if length < MIN_BONE_M {
                    return Err(SkeletonError::ShortBone {
                        joint: j,
                        name: names[j].clone(),
                        parent: names[p].clone(),
                        length_mm: length * 1000.0,
                    });
                }
            }
        }
        Ok(Self {
            names,
            parents,
            rest_joints,
        })
    }

    /// The SMPL tree with the given rest joints (metres).
    pub fn smpl_with_rest(rest_joints: Vec<Vec3>) -> Result<Self, SkeletonError> {
        Self::new(
            SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            SMPL_PARENTS.to_vec(),
            rest_joints,
        )
    }

    /// The SMPL tree with the approximate mean-body rest joints.
    pub fn smpl_mean() -> Self {
        Self::smpl_with_rest(
            SMPL_MEAN_REST_JOINTS
                .iter()
                .map(|a| Vec3::from_array(*a))
                .collect(),
        )
        .expect("the built-in SMPL table is valid")
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no joints (never true for a validated skeleton).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Joint names, in joint order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Each joint's parent (`None` for the root), in joint order.
    pub fn parents(&self) -> &[Option<usize>] {
        &self.parents
    }

    /// The parent of `joint` (`None` for the root); panics if `joint` is out of range.
    pub fn parent(&self, joint: usize) -> Option<usize> {
        self.parents[joint]
    }

    /// Why poses on this skeleton cannot drive `model`'s: another joint
    /// count, joint names or hierarchy (`None` when they agree). The rest
    /// joints may differ, as another subject's do: a pose is local
    /// rotations of the joints and a root translation.
    pub fn pose_mismatch(&self, model: &Skeleton) -> Option<String> {
        if self.len() != model.len() {
            return Some(format!(
                "{} joints, the model has {}",
                self.len(),
                model.len()
            ));
        }
        if let Some(j) = (0..self.len()).find(|&j| self.names[j] != model.names[j]) {
            return Some(format!(
                "joint {j} is '{}', the model's '{}'",
                self.names[j], model.names[j]
            ));
        }
        let name = |k: Option<usize>| k.map_or("none".to_string(), |k| model.names[k].clone());
        (0..self.len())
            .find(|&j| self.parents[j] != model.parents[j])
            .map(|j| {
                format!(
                    "the parent of '{}' is '{}', the model's '{}'",
                    model.names[j],
                    name(self.parents[j]),
                    name(model.parents[j])
                )
            })
    }

    /// Rest-pose joint positions, metres, world frame.
    pub fn rest_joints(&self) -> &[Vec3] {
        &self.rest_joints
    }

    /// Children of `joint`, in index order.
    pub fn children(&self, joint: usize) -> Vec<usize> {
        (0..self.len())
            .filter(|&c| self.parents[c] == Some(joint))
            .collect()
    }

    /// Index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// True when this tree has SMPL's 24 joints and parents.
    pub fn is_smpl_tree(&self) -> bool {
        self.len() == SMPL_JOINT_COUNT && self.parents == SMPL_PARENTS
    }

    /// Forward kinematics: global rotations and posed joint positions.
    pub fn forward_kinematics(&self, pose: &Pose) -> Result<PosedSkeleton, SkeletonError> {
        pose.validate(self.len())?;
        Ok(forward_kinematics(
            &self.parents,
            &self.rest_joints,
            &pose.local_axis_angles,
            pose.root_translation,
        ))
    }
}

/// One pose: local axis-angle per joint (radians; joint 0's is the global
/// orientation) and the root translation (metres, world frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Per joint, the rotation relative to the parent as axis-angle (radians); joint 0's is the global orientation.
    pub local_axis_angles: Vec<Vec3>,
    /// World translation of the root joint, metres.
    pub root_translation: Vec3,
}

impl Pose {
    /// The rest pose (all rotations zero, no translation).
    pub fn rest(joint_count: usize) -> Self {
        Self {
            local_axis_angles: vec![Vec3::ZERO; joint_count],
            root_translation: Vec3::ZERO,
        }
    }

    /// Checks joint count and finiteness.
    pub fn validate(&self, joint_count: usize) -> Result<(), SkeletonError> {
        if self.local_axis_angles.len() != joint_count {
            return Err(SkeletonError::PoseJointCount {
                expected: joint_count,
                got: self.local_axis_angles.len(),
            });
        }
        for (j, a) in self.local_axis_angles.iter().enumerate() {
            if !a.is_finite() {
                return Err(SkeletonError::PoseNonFinite {
                    joint: j,
                    value: a.to_array(),
                });
            }
        }
        if !self.root_translation.is_finite() {
            return Err(SkeletonError::PoseTranslationNonFinite(
                self.root_translation.to_array(),
            ));
        }
        Ok(())
    }
}

/// Rotation taking a z-up world (AMASS, many mocap tools) to unif's y-up
/// one: −90° about x, so +z becomes +y and +y becomes −z.
pub const Z_UP_TO_Y_UP: Quat = Quat::from_xyzw(
    -std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
);

/// `pose` with the whole body turned by `rotation` about the world origin:
/// every posed joint moves to `rotation · J` and every joint frame to
/// `rotation · G`. Only the root changes: its orientation becomes
/// `rotation · R_root` and its translation `rotation · (rest_root + t) −
/// rest_root` (`root_rest`: the root's rest position, metres).
pub fn rotate_pose_in_world(pose: &Pose, root_rest: Vec3, rotation: Quat) -> Pose {
    let r = Mat3::from_quat(rotation.normalize());
    let mut out = pose.clone();
    if let Some(root) = out.local_axis_angles.first_mut() {
        *root = axis_angle_from_matrix(r * rodrigues(*root));
    }
    out.root_translation = r * (root_rest + pose.root_translation) - root_rest;
    out
}

/// Turns poses from a z-up world (AMASS) to unif's y-up one in place:
/// [`rotate_pose_in_world`] by [`Z_UP_TO_Y_UP`] about `skeleton`'s root.
pub fn poses_z_up_to_y_up(skeleton: &Skeleton, poses: &mut [Pose]) {
    let root_rest = skeleton.rest_joints()[0];
    for p in poses {
        *p = rotate_pose_in_world(p, root_rest, Z_UP_TO_Y_UP);
    }
}

/// Result of forward kinematics, world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PosedSkeleton {
    /// G_j: rotation of joint j's frame, world from joint.
    pub global_rotations: Vec<Mat3>,
    /// J_j: posed joint positions, metres.
    pub joints: Vec<Vec3>,
    /// θ_j: the local axis-angles the pose was made from (radians), as
    /// [`crate::rotation::canonical_axis_angle`]s: the same rotations with
    /// angles in [0, π], so that APS, which blends them, sees a rotation
    /// and not how the pose wrote it.
    pub local_axis_angles: Vec<Vec3>,
}

/// Forward kinematics as a free function (the smplx `lbs` way):
/// `G_j = G_parent · Rot(θ_j)`, `J_j = J_parent + G_parent (rest_j − rest_parent)`,
/// `J_0 = rest_0 + translation`. Parents must precede children.
pub fn forward_kinematics(
    parents: &[Option<usize>],
    rest_joints: &[Vec3],
    local_axis_angles: &[Vec3],
    root_translation: Vec3,
) -> PosedSkeleton {
    let n = parents.len();
    let mut g = Vec::with_capacity(n);
    let mut joints = Vec::with_capacity(n);
    for j in 0..n {
        let local = rodrigues(local_axis_angles[j]);
        match parents[j] {
            None => {
                g.push(local);
                joints.push(rest_joints[j] + root_translation);
            }
            Some(p) => {
                let gp: Mat3 = g[p];
                joints.push(joints[p] + gp * (rest_joints[j] - rest_joints[p]));
                g.push(gp * local);
            }
        }
    }
    PosedSkeleton {
        global_rotations: g,
        joints,
        local_axis_angles: local_axis_angles
            .iter()
            .map(|&a| crate::rotation::canonical_axis_angle(a))
            .collect(),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    /// Poses drive a model only on the model's skeleton: the same
    /// joints, names and hierarchy; other rest joints (another subject)
    /// are fine.
    #[test]
    fn a_pose_source_on_another_skeleton_is_named_as_such() {
        let model = Skeleton::smpl_mean();
        let parts = || {
            (
                model.names().to_vec(),
                model.parents().to_vec(),
                model.rest_joints().to_vec(),
            )
        };
        assert_eq!(model.pose_mismatch(&model), None);
        let (n, p, r) = parts();
        let taller = Skeleton::new(n, p, r.iter().map(|j| *j * 1.1).collect()).unwrap();
        assert_eq!(taller.pose_mismatch(&model), None);
        let (mut n, p, r) = parts();
        n[15] = "skull".into();
        let why = Skeleton::new(n, p, r)
            .unwrap()
            .pose_mismatch(&model)
            .unwrap();
        assert!(why.contains("joint 15 is 'skull'"), "{why}");
        let (n, mut p, r) = parts();
        p[16] = Some(9);
        let why = Skeleton::new(n, p, r)
            .unwrap()
            .pose_mismatch(&model)
            .unwrap();
        assert!(why.contains("the parent of"), "{why}");
        let (mut n, mut p, mut r) = parts();
        n.pop();
        p.pop();
        r.pop();
        let why = Skeleton::new(n, p, r)
            .unwrap()
            .pose_mismatch(&model)
            .unwrap();
        assert!(why.contains("23 joints"), "{why}");
    }

    pub(crate) fn random_pose(rng: &mut StdRng, joints: usize, max_angle: f32) -> Pose {
        Pose {
            local_axis_angles: (0..joints)
                .map(|_| {
                    Vec3::new(
                        rng.random_range(-max_angle..max_angle),
                        rng.random_range(-max_angle..max_angle),
                        rng.random_range(-max_angle..max_angle),
                    )
                })
                .collect(),
            root_translation: Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ),
        }
    }

    #[test]
    fn smpl_tables_are_consistent() {
        let s = Skeleton::smpl_mean();
        assert_eq!(s.len(), 24);
        assert!(s.is_smpl_tree());
        assert_eq!(s.children(9), vec![12, 13, 14]);
        assert_eq!(s.children(0), vec![1, 2, 3]);
        assert!(s.children(15).is_empty());
        assert_eq!(s.joint_index("left_elbow"), Some(18));
        // Left joints have x > 0.
        for (i, name) in SMPL_JOINT_NAMES.iter().enumerate() {
            if name.starts_with("left_") {
                assert!(s.rest_joints()[i].x > 0.0, "{name}");
            }
        }
    }

    #[test]
    fn bad_skeletons_are_rejected() {
        let names = vec!["a".to_string(), "b".to_string()];
        assert!(matches!(
            Skeleton::new(names.clone(), vec![None, Some(1)], vec![Vec3::ZERO; 2]),
            Err(SkeletonError::BadParent { joint: 1, .. })
        ));
        assert!(matches!(
            Skeleton::new(names.clone(), vec![None, None], vec![Vec3::ZERO; 2]),
            Err(SkeletonError::ExtraRoot { joint: 1, .. })
        ));
        assert!(matches!(
            Skeleton::new(names.clone(), vec![None], vec![Vec3::ZERO; 2]),
            Err(SkeletonError::LengthMismatch { .. })
        ));
        assert!(matches!(
            Skeleton::new(
                names,
                vec![None, Some(0)],
                vec![Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 0.0)]
            ),
            Err(SkeletonError::NonFinite { joint: 1, .. })
        ));
        // Joints are found by name: no empty or repeated names.
        let smpl = Skeleton::smpl_mean();
        let (mut n, p, mut r) = (
            smpl.names().to_vec(),
            smpl.parents().to_vec(),
            smpl.rest_joints().to_vec(),
        );
        n[18] = "left_shoulder".into();
        let e = Skeleton::new(n.clone(), p.clone(), r.clone()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "joint 18 has the name 'left_shoulder', which joint 16 has already"
        );
        n[18] = String::new();
        assert!(matches!(
            Skeleton::new(n, p.clone(), r.clone()),
            Err(SkeletonError::BadName { joint: 18, .. })
        ));
        // A zero-length bone has no direction (its parts' frames and seams
        // were NaN everywhere); a far joint's squares overflow.
        let n = smpl.names().to_vec();
        r[15] = r[12];
        let e = Skeleton::new(n.clone(), p.clone(), r.clone()).unwrap_err();
        assert!(
            matches!(e, SkeletonError::ShortBone { joint: 15, .. })
                && e.to_string().contains("from its parent 'neck'"),
            "{e}"
        );
        r[15] = Vec3::new(0.0, 1e37, 0.0);
        assert!(matches!(
            Skeleton::new(n, p, r),
            Err(SkeletonError::TooFar { joint: 15, .. })
        ));
        let mut pose = Pose::rest(24);
        pose.root_translation.x = f32::NAN;
        let e = smpl.forward_kinematics(&pose).unwrap_err().to_string();
        assert_eq!(e, "pose root translation is not finite: [NaN, 0.0, 0.0]");
        let s = Skeleton::smpl_mean();
        let err = s.forward_kinematics(&Pose::rest(23)).unwrap_err();
        assert_eq!(
            err,
            SkeletonError::PoseJointCount {
                expected: 24,
                got: 23
            }
        );
        let mut p = Pose::rest(24);
        p.local_axis_angles[5].y = f32::INFINITY;
        assert!(matches!(
            s.forward_kinematics(&p),
            Err(SkeletonError::PoseNonFinite { joint: 5, .. })
        ));
    }

    #[test]
    fn rest_pose_reproduces_rest_joints() {
        let s = Skeleton::smpl_mean();
        let posed = s.forward_kinematics(&Pose::rest(24)).unwrap();
        for j in 0..24 {
            assert!((posed.joints[j] - s.rest_joints()[j]).length() < 1e-6);
            assert!(posed.global_rotations[j].abs_diff_eq(Mat3::IDENTITY, 1e-7));
        }
    }

    #[test]
    fn random_poses_keep_bone_lengths_and_frames() {
        let s = Skeleton::smpl_mean();
        let mut rng = StdRng::seed_from_u64(11);
        for _ in 0..100 {
            let pose = random_pose(&mut rng, 24, 1.5);
            let posed = s.forward_kinematics(&pose).unwrap();
            assert!((posed.joints[0] - s.rest_joints()[0] - pose.root_translation).length() < 1e-6);
            for j in 1..24 {
                let p = s.parent(j).unwrap();
                let rest_len = (s.rest_joints()[j] - s.rest_joints()[p]).length();
                let len = (posed.joints[j] - posed.joints[p]).length();
                assert!(
                    (rest_len - len).abs() < 1e-5,
                    "bone {j}: {rest_len} vs {len}"
                );
                // Round trip: the local rotation is recovered from the globals.
                let local = posed.global_rotations[p].transpose() * posed.global_rotations[j];
                assert!(local.abs_diff_eq(rodrigues(pose.local_axis_angles[j]), 1e-5));
            }
        }
    }

    #[test]
    fn rotating_one_joint_moves_only_its_subtree() {
        let s = Skeleton::smpl_mean();
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[18] = Vec3::new(0.0, 0.0, 1.0); // left elbow
        let posed = s.forward_kinematics(&pose).unwrap();
        for j in 0..24 {
            let moved = (posed.joints[j] - s.rest_joints()[j]).length() > 1e-6;
            assert_eq!(moved, j == 20 || j == 22, "joint {j}");
        }
        // The forearm (elbow→wrist along +x) turned by +1 rad about +z: wrist goes up.
        assert!(posed.joints[20].y > s.rest_joints()[20].y + 0.1);
    }

    #[test]
    fn rotating_a_pose_in_the_world_rotates_every_joint_and_frame() {
        let s = Skeleton::smpl_mean();
        let mut pose = Pose::rest(s.len());
        for (j, a) in pose.local_axis_angles.iter_mut().enumerate() {
            let f = j as f32;
            *a = Vec3::new(
                0.3 * (f * 1.3).sin(),
                0.4 * (f * 0.7).cos(),
                0.2 * (f * 2.1).sin(),
            );
        }
        pose.root_translation = Vec3::new(0.2, -0.1, 0.9);
        let before = s.forward_kinematics(&pose).unwrap();
        let turned = rotate_pose_in_world(&pose, s.rest_joints()[0], Z_UP_TO_Y_UP);
        let after = s.forward_kinematics(&turned).unwrap();
        let r = Mat3::from_quat(Z_UP_TO_Y_UP);
        for j in 0..s.len() {
            assert!(
                (after.joints[j] - r * before.joints[j]).length() < 1e-5,
                "joint {j}"
            );
            let g = r * before.global_rotations[j];
            for c in 0..3 {
                assert!((after.global_rotations[j].col(c) - g.col(c)).length() < 1e-5);
            }
        }
        assert_eq!(&turned.local_axis_angles[1..], &pose.local_axis_angles[1..]);
        // z-up → y-up: +z goes to +y, +y to −z.
        assert!((r * Vec3::Z - Vec3::Y).length() < 1e-6);
        assert!((r * Vec3::Y + Vec3::Z).length() < 1e-6);
    }
}
