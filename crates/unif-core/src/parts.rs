//! The part table: which joints own a part, bone frames, far ends, the
//! neighbour groups of Adjacent Part Seaming, limit points and section normals.
//!
//! Frames: `world_from_part` is (R_n, t_n) with R_n = G_j of the part's joint;
//! a world point maps to part-local coordinates by `x⁽ⁿ⁾ = R_nᵀ (x − t_n)`.

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use crate::limits::{MAX_APS_GROUPS, MAX_PARTS};
use crate::skeleton::{PosedSkeleton, Skeleton, SkeletonError};

/// Joints of SMPL that own no part (feet and hands).
pub const SMPL_DROPPED_JOINTS: [usize; 4] = [10, 11, 22, 23];

/// Number of UNIF parts on SMPL.
pub const SMPL_PART_COUNT: usize = 20;

/// How a neighbour relates to a part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NeighbourKind {
    /// The neighbour is the part of the parent joint; shared joint C = J_j.
    Parent,
    /// The neighbour is the part of a kept child joint c; shared joint C = J_c.
    Child,
}

/// One APS group of part `part`: the neighbour part and the shared joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NeighbourGroup {
    /// The neighbour part index m.
    pub neighbour: usize,
    /// Whether the neighbour is the parent's part or a child's.
    pub kind: NeighbourKind,
    /// Index of the shared joint C in the skeleton.
    pub shared_joint: usize,
    /// Index of this ordered pair (part, neighbour) in the list of all
    /// ordered adjacent pairs (where α_(n,m), β_(n,m) live).
    pub pair: usize,
    /// Index of the reverse ordered pair (neighbour, part).
    pub reverse_pair: usize,
}

/// Which joints own parts, and their neighbour groups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartTable {
    /// Joint of each part.
    pub part_joint: Vec<usize>,
    /// Part of each joint (`None` for dropped joints).
    pub joint_part: Vec<Option<usize>>,
    /// APS groups per part: parent neighbour first, then kept children.
    pub groups: Vec<Vec<NeighbourGroup>>,
    /// All ordered adjacent pairs (n, m), indexed by `NeighbourGroup::pair`.
    pub pairs: Vec<(usize, usize)>,
}

/// Why a part table was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PartError {
    /// A dropped joint index is not a joint of the skeleton.
    #[error("dropped joint {0} is out of range")]
    DroppedOutOfRange(usize),
    /// Joint 0 cannot be dropped.
    #[error("the root joint cannot be dropped")]
    RootDropped,
    /// Only leaf chains can be dropped: `joint` is kept under the dropped `parent`.
    #[error(
        "joint {joint} is kept but its parent {parent} is dropped; only leaf chains may be dropped"
    )]
    KeptUnderDropped {
        /// The kept joint.
        joint: usize,
        /// Its dropped parent.
        parent: usize,
    },
    /// The table's joint count differs from the skeleton's.
    #[error("the part table lists {got} joints, the skeleton has {expected}")]
    JointCount {
        /// Joints of the skeleton.
        expected: usize,
        /// Joints the table lists.
        got: usize,
    },
    /// A stored table differs from the one its skeleton and dropped joints give.
    #[error(
        "the part table does not match the one its skeleton and dropped joints {dropped:?} give"
    )]
    Mismatch {
        /// The dropped joints the table was checked against.
        dropped: Vec<usize>,
    },
    /// More parts than the 32-bit part masks hold.
    #[error("{parts} parts; a model holds at most {max} (part masks are 32-bit)")]
    TooManyParts {
        /// Parts the table would have.
        parts: usize,
        /// The limit ([`crate::limits::MAX_PARTS`]).
        max: usize,
    },

    /// A part has more adjacent parts than APS holds ([`crate::limits`]).
    #[error(
        "part {part} (joint {joint}) has {groups} adjacent parts; APS holds at most {max} per part"
    )]
    TooManyGroups {
        /// The part.
        part: usize,
        /// Its joint in the skeleton.
        joint: usize,
        /// Its adjacent parts.
        groups: usize,
        /// The limit.
        max: usize,
    },
    /// The skeleton was rejected.
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
}

impl PartTable {
    /// Builds the table: one part per joint not in `dropped`, numbered in
    /// joint order. Dropped joints must form leaf chains.
    pub fn new(skeleton: &Skeleton, dropped: &[usize]) -> Result<Self, PartError> {
        let n = skeleton.len();
        for &d in dropped {
            if d >= n {
                return Err(PartError::DroppedOutOfRange(d));
            }
            if d == 0 {
                return Err(PartError::RootDropped);
            }
        }
        let mut joint_part = vec![None; n];
        let mut part_joint = Vec::new();
        for j in 0..n {
            if !dropped.contains(&j) {
                if let Some(p) = skeleton.parent(j)
                    && dropped.contains(&p)
                {
                    return Err(PartError::KeptUnderDropped {
                        joint: j,
                        parent: p,
                    });
                }
                joint_part[j] = Some(part_joint.len());
                part_joint.push(j);
            }
        }
        if part_joint.len() > MAX_PARTS {
            return Err(PartError::TooManyParts {
                parts: part_joint.len(),
                max: MAX_PARTS,
            });
        }
        // Groups without pair indices first.
        let mut groups: Vec<Vec<NeighbourGroup>> = Vec::with_capacity(part_joint.len());
        let mut pairs = Vec::new();
        for (part, &j) in part_joint.iter().enumerate() {
            let mut g = Vec::new();
            if let Some(p) = skeleton.parent(j) {
                let m = joint_part[p].expect("kept joints have kept parents");
                g.push(NeighbourGroup {
                    neighbour: m,
                    kind: NeighbourKind::Parent,
                    shared_joint: j,
                    pair: pairs.len(),
                    reverse_pair: usize::MAX,
                });
                pairs.push((part, m));
            }
            for c in skeleton.children(j) {
                if let Some(m) = joint_part[c] {
                    g.push(NeighbourGroup {
                        neighbour: m,
                        kind: NeighbourKind::Child,
                        shared_joint: c,
                        pair: pairs.len(),
                        reverse_pair: usize::MAX,
                    });
                    pairs.push((part, m));
                }
            }
            if g.len() > MAX_APS_GROUPS {
                return Err(PartError::TooManyGroups {
                    part,
                    joint: j,
                    groups: g.len(),
                    max: MAX_APS_GROUPS,
                });
            }
            groups.push(g);
        }
        for part in 0..groups.len() {
            for gi in 0..groups[part].len() {
                let m = groups[part][gi].neighbour;
                let rev = pairs
                    .iter()
                    .position(|&(a, b)| a == m && b == part)
                    .expect("adjacency is symmetric");
                groups[part][gi].reverse_pair = rev;
            }
        }
        Ok(Self {
            part_joint,
            joint_part,
            groups,
            pairs,
        })
    }

    /// Joints that own no part.
    pub fn dropped_joints(&self) -> Vec<usize> {
        (0..self.joint_part.len())
            .filter(|&j| self.joint_part[j].is_none())
            .collect()
    }

    /// Checks a stored table (e.g. read from a file) against `skeleton`: it
    /// must be exactly what [`PartTable::new`] builds from the skeleton and
    /// the table's dropped joints, so every index in it is in range.
    pub fn check_against(&self, skeleton: &Skeleton) -> Result<(), PartError> {
        if self.joint_part.len() != skeleton.len() {
            return Err(PartError::JointCount {
                expected: skeleton.len(),
                got: self.joint_part.len(),
            });
        }
        let dropped = self.dropped_joints();
        let rebuilt = Self::new(skeleton, &dropped)?;
        if &rebuilt != self {
            return Err(PartError::Mismatch { dropped });
        }
        Ok(())
    }

    /// The SMPL table: 20 parts, joints 10, 11, 22, 23 dropped.
    pub fn smpl(skeleton: &Skeleton) -> Result<Self, PartError> {
        Self::new(skeleton, &SMPL_DROPPED_JOINTS)
    }

    /// Number of parts (20 on SMPL).
    pub fn part_count(&self) -> usize {
        self.part_joint.len()
    }

    /// Number of ordered adjacent pairs (38 on SMPL).
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// The largest number of APS groups of any part (4 on SMPL; at most
    /// [`MAX_APS_GROUPS`]).
    pub fn max_groups(&self) -> usize {
        self.groups.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Total number of limit points per frame (one per group; 38 on SMPL).
    pub fn limit_point_count(&self) -> usize {
        self.groups.iter().map(|g| g.len()).sum()
    }
}

/// Far end e(j) of bone j: its child's position; the mean of its children
/// when it has several; for a leaf, `J_j + G_j G_parentᵀ (J_j − J_parent)`.
pub fn far_end(skeleton: &Skeleton, posed: &PosedSkeleton, joint: usize) -> Vec3 {
    let children = skeleton.children(joint);
    if children.is_empty() {
        let p = skeleton.parent(joint).expect("a leaf other than the root");
        let rel = posed.global_rotations[joint] * posed.global_rotations[p].transpose();
        posed.joints[joint] + rel * (posed.joints[joint] - posed.joints[p])
    } else {
        children.iter().map(|&c| posed.joints[c]).sum::<Vec3>() / children.len() as f32
    }
}

/// Centre t_n of a part's frame: the mean of J_j and all its children
/// (dropped children count); J_0 for the root; (J_j + e(j))/2 for a leaf.
pub fn part_centre(skeleton: &Skeleton, posed: &PosedSkeleton, joint: usize) -> Vec3 {
    if skeleton.parent(joint).is_none() {
        return posed.joints[joint];
    }
    let children = skeleton.children(joint);
    if children.is_empty() {
        return 0.5 * (posed.joints[joint] + far_end(skeleton, posed, joint));
    }
    let sum: Vec3 = posed.joints[joint] + children.iter().map(|&c| posed.joints[c]).sum::<Vec3>();
    sum / (children.len() + 1) as f32
}

/// Posed bone segments with their part, `(start, end, part)` in world
/// coordinates (metres). A part's bone is the set of segments from its
/// joint to each child joint (to [`far_end`] for a leaf); segments of
/// joints without a part (SMPL's hands and feet) belong to the nearest
/// ancestor that has one.
pub fn part_segments(
    skeleton: &Skeleton,
    table: &PartTable,
    pose: &crate::Pose,
) -> Result<Vec<(Vec3, Vec3, usize)>, SkeletonError> {
    let posed = skeleton.forward_kinematics(pose)?;
    let owner = |mut j: usize| -> Option<usize> {
        loop {
            if let Some(p) = table.joint_part.get(j).copied().flatten() {
                return Some(p);
            }
            j = skeleton.parent(j)?;
        }
    };
    let mut out = Vec::new();
    for j in 0..skeleton.len() {
        let Some(part) = owner(j) else { continue };
        let children = skeleton.children(j);
        if children.is_empty() && skeleton.parent(j).is_some() {
            out.push((posed.joints[j], far_end(skeleton, &posed, j), part));
        }
        for c in children {
            out.push((posed.joints[j], posed.joints[c], part));
        }
    }
    Ok(out)
}

/// Distance (metres) from `p` to the segment `a..b` (to `a` when the
/// segment has no length).
pub fn segment_distance(p: Vec3, a: Vec3, b: Vec3) -> f32 {
    let ab = b - a;
    let t = if ab.length_squared() > 0.0 {
        ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + ab * t)
}

/// A rigid frame, world from part: `x_world = rotation * x_part + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartFrame {
    /// R_n: world from part rotation.
    pub rotation: Mat3,
    /// t_n: the part's origin in world coordinates, metres.
    pub translation: Vec3,
}

impl PartFrame {
    /// `x⁽ⁿ⁾ = Rᵀ (x − t)`.
    pub fn point_to_local(&self, point_in_world: Vec3) -> Vec3 {
        self.rotation.transpose() * (point_in_world - self.translation)
    }

    /// `x = R x⁽ⁿ⁾ + t`.
    pub fn point_to_world(&self, point_in_part: Vec3) -> Vec3 {
        self.rotation * point_in_part + self.translation
    }

    /// Directions (normals, gradients) from part to world.
    pub fn vector_to_world(&self, v: Vec3) -> Vec3 {
        self.rotation * v
    }
}

/// Frames (R_n, t_n) of every part for one posed skeleton.
pub fn part_frames(
    skeleton: &Skeleton,
    table: &PartTable,
    posed: &PosedSkeleton,
) -> Vec<PartFrame> {
    table
        .part_joint
        .iter()
        .map(|&j| PartFrame {
            rotation: posed.global_rotations[j],
            translation: part_centre(skeleton, posed, j),
        })
        .collect()
}

/// One APS group in part n's posed local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalGroup {
    /// S: the end of part n away from the shared joint (part-local, metres).
    pub s: Vec3,
    /// C: the shared joint.
    pub c: Vec3,
    /// N: the neighbour's far end.
    pub n: Vec3,
    /// φ: relative rotation at C, axis-angle in part n's frame (radians).
    pub phi: Vec3,
    /// Ordered pair indices for α/β: (n, m) and (m, n).
    pub pair: usize,
    /// Index of the reverse pair (m, n).
    pub reverse_pair: usize,
}

/// APS groups of every part in its posed local frame.
///
/// Parent neighbour (joint j): S = e(j), C = J_j, N = J_parent(j), φ = −θ_j.
/// Child neighbour c: S = J_j, C = J_c, N = e(c), φ = +θ_c.
pub fn local_groups(
    skeleton: &Skeleton,
    table: &PartTable,
    posed: &PosedSkeleton,
    frames: &[PartFrame],
) -> Vec<Vec<LocalGroup>> {
    table
        .groups
        .iter()
        .enumerate()
        .map(|(part, groups)| {
            let j = table.part_joint[part];
            let frame = &frames[part];
            groups
                .iter()
                .map(|g| {
                    let (s, c, n, phi) = match g.kind {
                        NeighbourKind::Parent => {
                            let p = skeleton.parent(j).expect("parent group has a parent");
                            (
                                far_end(skeleton, posed, j),
                                posed.joints[j],
                                posed.joints[p],
                                -posed.local_axis_angles[j],
                            )
                        }
                        NeighbourKind::Child => {
                            let c = g.shared_joint;
                            (
                                posed.joints[j],
                                posed.joints[c],
                                far_end(skeleton, posed, c),
                                posed.local_axis_angles[c],
                            )
                        }
                    };
                    LocalGroup {
                        s: frame.point_to_local(s),
                        c: frame.point_to_local(c),
                        n: frame.point_to_local(n),
                        phi,
                        pair: g.pair,
                        reverse_pair: g.reverse_pair,
                    }
                })
                .collect()
        })
        .collect()
}

/// One limit point: the shared joint of a group, in its part's local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitPoint {
    /// The part whose frame holds the point.
    pub part: usize,
    /// Skeleton index of the joint.
    pub joint: usize,
    /// Position in the part's posed local frame, metres.
    pub point_in_part: Vec3,
}

/// The limit points of one frame: for each part, its adjacent joints (the C
/// of each group) in its own local frame. 38 per frame on SMPL.
pub fn limit_points(
    table: &PartTable,
    posed: &PosedSkeleton,
    frames: &[PartFrame],
) -> Vec<LimitPoint> {
    let mut out = Vec::with_capacity(table.limit_point_count());
    for (part, groups) in table.groups.iter().enumerate() {
        for g in groups {
            out.push(LimitPoint {
                part,
                joint: g.shared_joint,
                point_in_part: frames[part].point_to_local(posed.joints[g.shared_joint]),
            });
        }
    }
    out
}

/// Section normals, one per limit point in [`limit_points`] order, in the
/// part's local frame, from the rest skeleton (constant over poses).
///
/// At a child joint c of part "this": `normalize(mean({J_c − T} ∪ {J_o − J_c :
/// o a child of c}))` with T = J_this, or the mean of J_this and its children
/// for the root and for joints with several children. At the part's own joint
/// (parent group) the normal is the negated normal of the parent part at
/// that joint, so the two sections of a seam face each other.
pub fn section_normals(skeleton: &Skeleton, table: &PartTable) -> Vec<Vec3> {
    let rest = skeleton.rest_joints();
    let child_normal = |this: usize, c: usize| -> Vec3 {
        let children = skeleton.children(this);
        let t = if skeleton.parent(this).is_none() || children.len() > 1 {
            (rest[this] + children.iter().map(|&k| rest[k]).sum::<Vec3>())
                / (children.len() + 1) as f32
        } else {
            rest[this]
        };
        let mut vectors = vec![rest[c] - t];
        for o in skeleton.children(c) {
            vectors.push(rest[o] - rest[c]);
        }
        (vectors.iter().sum::<Vec3>() / vectors.len() as f32).normalize_or_zero()
    };
    // Rest pose: global rotations are the identity, so local = world directions.
    let mut out = Vec::with_capacity(table.limit_point_count());
    for (part, groups) in table.groups.iter().enumerate() {
        let j = table.part_joint[part];
        for g in groups {
            let n = match g.kind {
                NeighbourKind::Child => child_normal(j, g.shared_joint),
                NeighbourKind::Parent => {
                    let p = skeleton.parent(j).expect("parent group has a parent");
                    -child_normal(p, j)
                }
            };
            out.push(n);
        }
    }
    out
}

#[cfg(test)]
mod tests {

    /// A root with `children` leaf children, each with a leaf child of its
    /// own (so no part is a leaf without a bone).
    fn star(children: usize) -> Skeleton {
        let mut names = vec!["root".to_string()];
        let mut parents = vec![None];
        let mut rest = vec![Vec3::ZERO];
        for c in 0..children {
            let a = c as f32 * 0.7;
            names.push(format!("arm{c}"));
            parents.push(Some(0));
            rest.push(Vec3::new(a.cos(), a.sin(), 0.0) * 0.1);
        }
        Skeleton::new(names, parents, rest).unwrap()
    }

    #[test]
    fn tables_beyond_the_limits_are_errors() {
        let ok = PartTable::new(&star(MAX_APS_GROUPS), &[]).unwrap();
        assert_eq!(ok.max_groups(), MAX_APS_GROUPS);
        let e = PartTable::new(&star(MAX_APS_GROUPS + 1), &[]).unwrap_err();
        assert!(
            matches!(e, PartError::TooManyGroups { part: 0, groups, .. } if groups == MAX_APS_GROUPS + 1),
            "{e}"
        );
        // 40 parts: a root with 39 children would also break the group
        // limit, so a chain.
        let n = MAX_PARTS + 1;
        let chain = Skeleton::new(
            (0..n).map(|i| format!("j{i}")).collect(),
            (0..n).map(|i| i.checked_sub(1)).collect(),
            (0..n).map(|i| Vec3::Y * i as f32 * 0.05).collect(),
        )
        .unwrap();
        let e = PartTable::new(&chain, &[]).unwrap_err();
        assert!(
            matches!(e, PartError::TooManyParts { parts, .. } if parts == n),
            "{e}"
        );
        let smpl = Skeleton::smpl_mean();
        assert_eq!(PartTable::smpl(&smpl).unwrap().max_groups(), 4);
    }

    use super::*;
    use crate::skeleton::Pose;
    use crate::skeleton::tests::random_pose;
    use rand::{SeedableRng, rngs::StdRng};

    fn smpl() -> (Skeleton, PartTable) {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        (s, t)
    }

    #[test]
    fn smpl_part_table_counts() {
        let (_, t) = smpl();
        assert_eq!(t.part_count(), 20);
        assert_eq!(t.pair_count(), 38);
        assert_eq!(t.limit_point_count(), 38);
        for (part, g) in t.groups.iter().enumerate() {
            assert!(
                (1..=4).contains(&g.len()),
                "part {part} has {} groups",
                g.len()
            );
        }
        // Part of joint 9 (spine3) has 4 groups; head and ankles 1; pelvis 3.
        let count = |joint: usize| t.groups[t.joint_part[joint].unwrap()].len();
        assert_eq!(count(9), 4);
        assert_eq!(count(15), 1);
        assert_eq!(count(7), 1);
        assert_eq!(count(20), 1);
        assert_eq!(count(0), 3);
        assert_eq!(count(4), 2);
        for &d in &SMPL_DROPPED_JOINTS {
            assert_eq!(t.joint_part[d], None);
        }
        // Pair bookkeeping.
        for (part, groups) in t.groups.iter().enumerate() {
            for g in groups {
                assert_eq!(t.pairs[g.pair], (part, g.neighbour));
                assert_eq!(t.pairs[g.reverse_pair], (g.neighbour, part));
            }
        }
    }

    #[test]
    fn dropping_a_middle_joint_is_rejected() {
        let s = Skeleton::smpl_mean();
        assert!(matches!(
            PartTable::new(&s, &[18]),
            Err(PartError::KeptUnderDropped {
                joint: 20,
                parent: 18
            })
        ));
        assert!(matches!(
            PartTable::new(&s, &[0]),
            Err(PartError::RootDropped)
        ));
        assert!(matches!(
            PartTable::new(&s, &[99]),
            Err(PartError::DroppedOutOfRange(99))
        ));
    }

    #[test]
    fn frames_centres_and_far_ends() {
        let (s, t) = smpl();
        let posed = s.forward_kinematics(&Pose::rest(24)).unwrap();
        let frames = part_frames(&s, &t, &posed);
        let r = s.rest_joints();
        // Ankle part centred between ankle and foot.
        let ankle = t.joint_part[7].unwrap();
        assert!((frames[ankle].translation - 0.5 * (r[7] + r[10])).length() < 1e-6);
        // Root at J_0.
        assert!((frames[0].translation - r[0]).length() < 1e-7);
        // Spine3 far end is the mean of neck and collars.
        assert!((far_end(&s, &posed, 9) - (r[12] + r[13] + r[14]) / 3.0).length() < 1e-6);
        // Head far end continues the neck bone.
        assert!((far_end(&s, &posed, 15) - (2.0 * r[15] - r[12])).length() < 1e-6);
        let head = t.joint_part[15].unwrap();
        assert!((frames[head].translation - (1.5 * r[15] - 0.5 * r[12])).length() < 1e-6);
    }

    #[test]
    fn adjacent_joints_are_fixed_in_part_frames() {
        let (s, t) = smpl();
        let rest = s.forward_kinematics(&Pose::rest(24)).unwrap();
        let rest_frames = part_frames(&s, &t, &rest);
        let rest_limits = limit_points(&t, &rest, &rest_frames);
        assert_eq!(rest_limits.len(), 38);
        let mut rng = StdRng::seed_from_u64(5);
        for _ in 0..50 {
            let pose = random_pose(&mut rng, 24, 1.2);
            let posed = s.forward_kinematics(&pose).unwrap();
            let frames = part_frames(&s, &t, &posed);
            let limits = limit_points(&t, &posed, &frames);
            for (a, b) in rest_limits.iter().zip(&limits) {
                assert_eq!((a.part, a.joint), (b.part, b.joint));
                assert!(
                    (a.point_in_part - b.point_in_part).length() < 1e-5,
                    "part {} joint {}",
                    a.part,
                    a.joint
                );
            }
            // Frames round-trip world points.
            for f in &frames {
                let x = pose.root_translation + Vec3::new(0.3, -0.2, 0.1);
                assert!((f.point_to_world(f.point_to_local(x)) - x).length() < 1e-5);
            }
        }
    }

    #[test]
    fn section_normals_face_each_other_at_the_knee() {
        let (s, t) = smpl();
        let normals = section_normals(&s, &t);
        assert_eq!(normals.len(), 38);
        let thigh = t.joint_part[1].unwrap();
        let shin = t.joint_part[4].unwrap();
        let mut idx = 0;
        let mut thigh_at_knee = None;
        let mut shin_at_knee = None;
        for (part, groups) in t.groups.iter().enumerate() {
            for g in groups {
                if g.shared_joint == 4 && part == thigh {
                    thigh_at_knee = Some(normals[idx]);
                }
                if g.shared_joint == 4 && part == shin {
                    shin_at_knee = Some(normals[idx]);
                }
                assert!((normals[idx].length() - 1.0).abs() < 1e-5);
                idx += 1;
            }
        }
        let (a, b) = (thigh_at_knee.unwrap(), shin_at_knee.unwrap());
        assert!((a + b).length() < 1e-6, "{a:?} vs {b:?}");
        // The thigh's section at the knee points down, out of the thigh.
        assert!(a.y < -0.9);
        // The head's normal points down into the neck.
        let head = t.joint_part[15].unwrap();
        let head_idx: usize = t.groups[..head].iter().map(|g| g.len()).sum();
        assert!(normals[head_idx].y < -0.8, "{:?}", normals[head_idx]);
    }
}
