//! Writing poses on a skeleton as a BVH motion (the inverse of
//! [`crate::bvh`] + [`crate::retarget`] for a BVH whose rest pose is the
//! skeleton's): the hierarchy follows the skeleton's parents with the joint
//! names given, offsets are the rest offsets in the chosen unit, the root
//! has `Xposition Yposition Zposition Zrotation Xrotation Yrotation` and
//! every other joint `Zrotation Xrotation Yrotation` (degrees; the local
//! rotation is `Rz·Rx·Ry`). Leaves get an `End Site`. Extra leaf joints
//! (e.g. fingers a retargeter will not map) can be added with zero
//! rotation.

use std::fmt::Write as _;

use glam::{EulerRot, Quat, Vec3};
use unif_core::rotation::rodrigues;
use unif_core::{Pose, Skeleton};

use crate::error::DataError;
use crate::input::limits::{MAX_FRAME_SECONDS, MIN_FRAME_SECONDS, frame_seconds_ok};

/// A joint added under `parent` that never rotates (its name is what a
/// retargeter sees), offset in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtraJoint {
    /// Index of the skeleton joint it hangs under.
    pub parent: usize,
    /// Its BVH name.
    pub name: String,
    /// Offset from the parent joint, metres, parent frame.
    pub offset_m: Vec3,
}

/// How to write the motion.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhWriteConfig {
    /// BVH name per skeleton joint.
    pub names: Vec<String>,
    /// File units per metre (100 for centimetres).
    pub units_per_metre: f32,
    /// Seconds per frame (`Frame Time`), in [`MIN_FRAME_SECONDS`,
    /// `MAX_FRAME_SECONDS`].
    pub frame_seconds: f32,
    /// Joints added under skeleton joints (their rotation channels stay zero).
    pub extra: Vec<ExtraJoint>,
}

/// The BVH text of `poses` on `skeleton`.
pub fn bvh_text(
    skeleton: &Skeleton,
    poses: &[Pose],
    cfg: &BvhWriteConfig,
) -> Result<String, DataError> {
    let n = skeleton.len();
    if cfg.names.len() != n {
        return Err(DataError::Config(format!(
            "BVH export: {} names for {n} joints",
            cfg.names.len()
        )));
    }
    if let Some(bad) = cfg
        .names
        .iter()
        .chain(cfg.extra.iter().map(|e| &e.name))
        .find(|s| s.is_empty() || s.chars().any(char::is_whitespace))
    {
        return Err(DataError::Config(format!(
            "BVH export: joint name '{bad}' is empty or has spaces"
        )));
    }
    if let Some(e) = cfg.extra.iter().find(|e| e.parent >= n) {
        return Err(DataError::Config(format!(
            "BVH export: extra joint '{}' has parent {} of {n}",
            e.name, e.parent
        )));
    }
    if !(cfg.units_per_metre.is_finite() && cfg.units_per_metre > 0.0) {
        return Err(DataError::Config(format!(
            "BVH export: units per metre must be > 0, got {}",
            cfg.units_per_metre
        )));
    }
    if !frame_seconds_ok(cfg.frame_seconds) {
        return Err(DataError::Config(format!(
            "BVH export: frame time {} s must be in [{MIN_FRAME_SECONDS}, {MAX_FRAME_SECONDS}] s",
            cfg.frame_seconds
        )));
    }
    for (f, p) in poses.iter().enumerate() {
        p.validate(n)
            .map_err(|e| DataError::Config(format!("BVH export, frame {f}: {e}")))?;
    }
    let rest = skeleton.rest_joints();
    let s = cfg.units_per_metre;
    let mut text = String::from("HIERARCHY\n");
    // Joints in depth-first order (the order of the channel values).
    let mut order = Vec::new();
    write_joint(skeleton, cfg, 0, 0, &mut text, &mut order);
    let _ = write!(
        text,
        "MOTION\nFrames: {}\nFrame Time: {:.6}\n",
        poses.len(),
        cfg.frame_seconds
    );
    for p in poses {
        let mut row: Vec<String> = Vec::new();
        for &node in &order {
            match node {
                Node::Joint(j) => {
                    if j == 0 {
                        let t = (rest[0] + p.root_translation) * s;
                        row.extend(t.to_array().iter().map(|v| format!("{v:.4}")));
                    }
                    let q = Quat::from_mat3(&rodrigues(p.local_axis_angles[j]));
                    let (z, x, y) = q.to_euler(EulerRot::ZXY);
                    row.extend([z, x, y].iter().map(|a| format!("{:.4}", a.to_degrees())));
                }
                Node::Extra => row.extend(["0.0000".to_string(), "0.0000".into(), "0.0000".into()]),
            }
        }
        text += &row.join(" ");
        text.push('\n');
    }
    Ok(text)
}

#[derive(Clone, Copy)]
enum Node {
    Joint(usize),
    Extra,
}

fn write_joint(
    skeleton: &Skeleton,
    cfg: &BvhWriteConfig,
    j: usize,
    depth: usize,
    text: &mut String,
    order: &mut Vec<Node>,
) {
    let pad = "  ".repeat(depth);
    let rest = skeleton.rest_joints();
    let s = cfg.units_per_metre;
    let offset = match skeleton.parent(j) {
        Some(p) => (rest[j] - rest[p]) * s,
        None => Vec3::ZERO,
    };
    let kind = if j == 0 { "ROOT" } else { "JOINT" };
    let _ = writeln!(text, "{pad}{kind} {}", cfg.names[j]);
    let _ = writeln!(text, "{pad}{{");
    let _ = writeln!(
        text,
        "{pad}  OFFSET {:.4} {:.4} {:.4}",
        offset.x, offset.y, offset.z
    );
    if j == 0 {
        let _ = writeln!(
            text,
            "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
        );
    } else {
        let _ = writeln!(text, "{pad}  CHANNELS 3 Zrotation Xrotation Yrotation");
    }
    order.push(Node::Joint(j));
    let children = skeleton.children(j);
    let extras: Vec<&ExtraJoint> = cfg.extra.iter().filter(|e| e.parent == j).collect();
    for c in &children {
        write_joint(skeleton, cfg, *c, depth + 1, text, order);
    }
    for e in &extras {
        let inner = "  ".repeat(depth + 1);
        let o = e.offset_m * s;
        let _ = writeln!(text, "{inner}JOINT {}", e.name);
        let _ = writeln!(text, "{inner}{{");
        let _ = writeln!(text, "{inner}  OFFSET {:.4} {:.4} {:.4}", o.x, o.y, o.z);
        let _ = writeln!(text, "{inner}  CHANNELS 3 Zrotation Xrotation Yrotation");
        let _ = writeln!(text, "{inner}  End Site");
        let _ = writeln!(text, "{inner}  {{");
        let _ = writeln!(text, "{inner}    OFFSET {:.4} {:.4} {:.4}", o.x, o.y, o.z);
        let _ = writeln!(text, "{inner}  }}");
        let _ = writeln!(text, "{inner}}}");
        order.push(Node::Extra);
    }
    if children.is_empty() && extras.is_empty() {
        // Along the bone from the parent, a third of its length.
        let dir = skeleton
            .parent(j)
            .map_or(Vec3::Y * 0.1, |p| (rest[j] - rest[p]) / 3.0)
            * s;
        let _ = writeln!(text, "{pad}  End Site");
        let _ = writeln!(text, "{pad}  {{");
        let _ = writeln!(
            text,
            "{pad}    OFFSET {:.4} {:.4} {:.4}",
            dir.x, dir.y, dir.z
        );
        let _ = writeln!(text, "{pad}  }}");
    }
    let _ = writeln!(text, "{pad}}}");
}

/// mixamo's names of the 24 SMPL joints (with the `mixamorig:` prefix),
/// which [`crate::retarget::DEFAULT_JOINT_MAP`] maps back.
pub const MIXAMO_NAMES: [&str; 24] = [
    "mixamorig:Hips",
    "mixamorig:LeftUpLeg",
    "mixamorig:RightUpLeg",
    "mixamorig:Spine",
    "mixamorig:LeftLeg",
    "mixamorig:RightLeg",
    "mixamorig:Spine1",
    "mixamorig:LeftFoot",
    "mixamorig:RightFoot",
    "mixamorig:Spine2",
    "mixamorig:LeftToeBase",
    "mixamorig:RightToeBase",
    "mixamorig:Neck",
    "mixamorig:LeftShoulder",
    "mixamorig:RightShoulder",
    "mixamorig:Head",
    "mixamorig:LeftArm",
    "mixamorig:RightArm",
    "mixamorig:LeftForeArm",
    "mixamorig:RightForeArm",
    "mixamorig:LeftHand",
    "mixamorig:RightHand",
    "mixamorig:LeftHandMiddle1",
    "mixamorig:RightHandMiddle1",
];

/// The project's demo BVH (`assets/walk.bvh`): two cycles of the synthetic
/// walk ([`crate::synthetic::motion::Motion::Walk`]) at 30 fps, walking
/// forward (+z) 0.65 m per cycle, on the SMPL mean skeleton with mixamo
/// names, in centimetres, with two thumb joints no SMPL joint maps to.
pub fn demo_walk_bvh() -> String {
    use crate::synthetic::motion::{Motion, pose_at};
    let skeleton = Skeleton::smpl_mean();
    let frames = 60;
    let poses: Vec<Pose> = (0..frames)
        .map(|f| {
            let t = f as f32 / 30.0;
            let mut p = pose_at(Motion::Walk, t, 1.0);
            p.root_translation.z += 0.65 * t;
            p
        })
        .collect();
    let cfg = BvhWriteConfig {
        names: MIXAMO_NAMES.iter().map(|s| s.to_string()).collect(),
        units_per_metre: 100.0,
        frame_seconds: 1.0 / 30.0,
        extra: vec![
            ExtraJoint {
                parent: 20,
                name: "mixamorig:LeftHandThumb1".into(),
                offset_m: Vec3::new(0.03, -0.01, 0.03),
            },
            ExtraJoint {
                parent: 21,
                name: "mixamorig:RightHandThumb1".into(),
                offset_m: Vec3::new(-0.03, -0.01, 0.03),
            },
        ],
    };
    bvh_text(&skeleton, &poses, &cfg).expect("the demo motion is valid")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::parse_bvh;
    use crate::retarget::{RetargetConfig, retarget_bvh_with_report};
    use std::path::Path;

    /// BVH written from SMPL poses and retargeted back gives the same
    /// posed joints (the BVH rest pose is SMPL's, so no rest correction
    /// is needed), the inferred scale is 1 cm per unit and the thumbs are
    /// reported as unmapped.
    #[test]
    fn written_bvh_retargets_back_to_the_same_poses() {
        let text = demo_walk_bvh();
        let path = Path::new("walk.bvh");
        let bvh = parse_bvh(&text, path).unwrap();
        assert_eq!(bvh.joints.len(), 26);
        assert_eq!(bvh.frames.len(), 60);
        let skeleton = Skeleton::smpl_mean();
        let (seq, report) =
            retarget_bvh_with_report(&bvh, &skeleton, &RetargetConfig::default(), path).unwrap();
        assert!(report.scale_inferred);
        assert!(
            (report.metres_per_unit - 0.01).abs() < 1e-5,
            "{}",
            report.metres_per_unit
        );
        assert_eq!(report.mapped.len(), 24);
        assert_eq!(
            report.unmapped_bvh,
            ["mixamorig:LeftHandThumb1", "mixamorig:RightHandThumb1"]
        );
        assert!(report.unmapped_smpl.is_empty());
        let lines = report.lines();
        assert_eq!(
            lines[0],
            "BVH scale: 0.01 m per unit (inferred from the rest poses)"
        );
        use crate::synthetic::motion::{Motion, pose_at};
        let mut worst = 0.0f32;
        for (f, got) in seq.poses.iter().enumerate() {
            let t = f as f32 / 30.0;
            let mut want = pose_at(Motion::Walk, t, 1.0);
            want.root_translation.z += 0.65 * t;
            // Retargeting starts the root at the rest position (frame 0's
            // displacement is removed).
            let first = pose_at(Motion::Walk, 0.0, 1.0).root_translation;
            want.root_translation -= first;
            let a = skeleton.forward_kinematics(got).unwrap().joints;
            let b = skeleton.forward_kinematics(&want).unwrap().joints;
            for (p, q) in a.iter().zip(&b) {
                worst = worst.max((*p - *q).length());
            }
        }
        // 4-decimal degrees and centimetres in the file: sub-millimetre.
        assert!(worst < 1e-3, "posed joints differ by {worst} m");
    }

    #[test]
    fn bad_configs_are_errors() {
        let skeleton = Skeleton::smpl_mean();
        let cfg = BvhWriteConfig {
            names: vec!["a".into(); 3],
            units_per_metre: 100.0,
            frame_seconds: 0.1,
            extra: vec![],
        };
        assert!(bvh_text(&skeleton, &[], &cfg).is_err());
        let cfg = BvhWriteConfig {
            names: MIXAMO_NAMES.iter().map(|s| s.to_string()).collect(),
            units_per_metre: 0.0,
            ..cfg
        };
        assert!(bvh_text(&skeleton, &[], &cfg).is_err());
        // A frame time the reader would refuse (1e-7 is written "0.000000").
        for frame_seconds in [1e-7, 4000.0, f32::NAN] {
            let cfg = BvhWriteConfig {
                units_per_metre: 100.0,
                frame_seconds,
                ..cfg.clone()
            };
            let err = bvh_text(&skeleton, &[], &cfg).unwrap_err().to_string();
            assert!(err.contains("must be in [0.0001, 3600] s"), "{err}");
        }
    }

    /// The shipped `assets/walk.bvh` is exactly what the project writes.
    #[test]
    fn shipped_demo_bvh_is_current() {
        let shipped = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/walk.bvh"),
        )
        .expect("assets/walk.bvh (regenerate: cargo run --release -p unif-data --example write_demo_bvh)");
        assert!(
            shipped == demo_walk_bvh(),
            "assets/walk.bvh is stale: cargo run --release -p unif-data --example write_demo_bvh"
        );
    }
}
