//! The project's own pose-sequence file (`*.poses.json`, see
//! `docs/pose-format.md`): joint names, then per frame the local axis-angles
//! (radians, parent frame, SMPL convention) and the root translation (metres,
//! world frame).

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};
use unif_core::Pose;

use crate::error::DataError;
use crate::input::limits::{MAX_FRAME_SECONDS, MIN_FRAME_SECONDS, frame_seconds_ok};

/// The `format` field of a pose file.
pub const POSE_FORMAT: &str = "unif-poses";
/// The version this code reads and writes.
pub const POSE_FORMAT_VERSION: u32 = 1;

/// One frame as stored: one axis-angle per joint name, radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseFrameEntry {
    /// Axis-angle per joint, in `joint_names` order, radians (joint 0: global orientation).
    pub local_axis_angles: Vec<[f32; 3]>,
    /// Root translation, metres, world frame.
    pub root_translation_m: [f32; 3],
}

/// The file as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseFileEntry {
    /// Always [`POSE_FORMAT`].
    pub format: String,
    /// Always [`POSE_FORMAT_VERSION`].
    pub version: u32,
    /// Joint names, in the order of every frame's rotations.
    pub joint_names: Vec<String>,
    /// Duration of one frame, seconds, in [`MIN_FRAME_SECONDS`,
    /// `MAX_FRAME_SECONDS`] (`input::limits`).
    pub frame_seconds: f32,
    /// The frames in time order.
    pub frames: Vec<PoseFrameEntry>,
}

/// A pose sequence in memory: poses in the joint order of `joint_names`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSequence {
    /// Joint names, in the order of every pose's rotations.
    pub joint_names: Vec<String>,
    /// Seconds per frame.
    pub frame_seconds: f32,
    /// One pose per frame, in time order.
    pub poses: Vec<Pose>,
}

impl PoseSequence {
    /// Checks that every pose has one rotation per joint and is finite, and
    /// that the frame duration is within the limits; `path` names the source
    /// (a pose file, or the BVH or npz the poses were read from, which the
    /// error names as such).
    pub fn validate(&self, path: &Path) -> Result<(), DataError> {
        let format = match crate::output::extension(path).as_deref() {
            Some("bvh") => "BVH motion (as retargeted to SMPL)",
            Some("npz") => "npz poses",
            _ => "pose file",
        };
        let bad = |m: String| DataError::malformed(path, format, m);
        if self.joint_names.is_empty() {
            return Err(bad("no joint names".into()));
        }
        if !frame_seconds_ok(self.frame_seconds) {
            return Err(bad(format!(
                "frame_seconds = {} s must be in [{MIN_FRAME_SECONDS}, {MAX_FRAME_SECONDS}] s",
                self.frame_seconds
            )));
        }
        if self.poses.is_empty() {
            return Err(bad("no frames".into()));
        }
        for (f, p) in self.poses.iter().enumerate() {
            if p.local_axis_angles.len() != self.joint_names.len() {
                return Err(bad(format!(
                    "frame {f} has {} joint rotations for {} joint names",
                    p.local_axis_angles.len(),
                    self.joint_names.len()
                )));
            }
            if let Some(j) = p.local_axis_angles.iter().position(|a| !a.is_finite()) {
                return Err(bad(format!(
                    "frame {f}: rotation of joint {j} ({}) is not finite",
                    self.joint_names[j]
                )));
            }
            if !p.root_translation.is_finite() {
                return Err(bad(format!("frame {f}: root translation is not finite")));
            }
            if let Some(j) = p
                .local_axis_angles
                .iter()
                .position(|a| a.length() > crate::input::limits::MAX_ROTATION_RAD)
            {
                return Err(bad(format!(
                    "frame {f}: rotation of joint {j} ({}) is {} rad, more than the limit of {} \
                     (an angle in degrees, or corrupt?)",
                    self.joint_names[j],
                    p.local_axis_angles[j].length(),
                    crate::input::limits::MAX_ROTATION_RAD
                )));
            }
            if p.root_translation.abs().max_element() > crate::input::limits::MAX_TRANSLATION_M {
                return Err(bad(format!(
                    "frame {f}: root translation {:?} is more than {} m from the origin",
                    p.root_translation.to_array(),
                    crate::input::limits::MAX_TRANSLATION_M
                )));
            }
        }
        Ok(())
    }

    /// The poses reordered for a skeleton with joint names `names`: every
    /// skeleton joint must appear in the file (extra file joints are an
    /// error too, so that no data is dropped silently).
    pub fn poses_for(&self, names: &[String], path: &Path) -> Result<Vec<Pose>, DataError> {
        let bad = |m: String| DataError::malformed(path, "pose file", m);
        if self.joint_names.len() != names.len() {
            return Err(bad(format!(
                "{} joints in the file, the model's skeleton has {}",
                self.joint_names.len(),
                names.len()
            )));
        }
        let order: Vec<usize> = names
            .iter()
            .map(|n| {
                self.joint_names
                    .iter()
                    .position(|m| m == n)
                    .ok_or_else(|| bad(format!("the model's joint '{n}' is not in the file")))
            })
            .collect::<Result<_, _>>()?;
        Ok(self
            .poses
            .iter()
            .map(|p| Pose {
                local_axis_angles: order.iter().map(|&i| p.local_axis_angles[i]).collect(),
                root_translation: p.root_translation,
            })
            .collect())
    }
}

/// Parses a pose file's text (`path` only names it in errors).
pub fn parse_pose_file(text: &str, path: &Path) -> Result<PoseSequence, DataError> {
    let e: PoseFileEntry =
        serde_json::from_str(text).map_err(|e| DataError::parse(path, "pose file", e))?;
    if e.format != POSE_FORMAT {
        return Err(DataError::malformed(
            path,
            "pose file",
            format!("format is '{}', expected '{POSE_FORMAT}'", e.format),
        ));
    }
    if e.version != POSE_FORMAT_VERSION {
        return Err(DataError::malformed(
            path,
            "pose file",
            format!(
                "version {} is not supported (this build reads {POSE_FORMAT_VERSION})",
                e.version
            ),
        ));
    }
    let seq = PoseSequence {
        joint_names: e.joint_names,
        frame_seconds: e.frame_seconds,
        poses: e
            .frames
            .iter()
            .map(|f| Pose {
                local_axis_angles: f.local_axis_angles.iter().map(|&a| Vec3::from(a)).collect(),
                root_translation: Vec3::from(f.root_translation_m),
            })
            .collect(),
    };
    seq.validate(path)?;
    Ok(seq)
}

/// Reads a pose file.
pub fn read_pose_file(path: &Path) -> Result<PoseSequence, DataError> {
    let text = crate::input::read_text(
        path,
        crate::input::limits::MAX_MOTION_FILE_BYTES,
        "pose file",
    )?;
    parse_pose_file(&text, path)
}

/// The file text of a pose sequence (pretty JSON).
pub fn encode_pose_file(seq: &PoseSequence, path: &Path) -> Result<String, DataError> {
    seq.validate(path)?;
    let e = PoseFileEntry {
        format: POSE_FORMAT.into(),
        version: POSE_FORMAT_VERSION,
        joint_names: seq.joint_names.clone(),
        frame_seconds: seq.frame_seconds,
        frames: seq
            .poses
            .iter()
            .map(|p| PoseFrameEntry {
                local_axis_angles: p.local_axis_angles.iter().map(|a| a.to_array()).collect(),
                root_translation_m: p.root_translation.to_array(),
            })
            .collect(),
    };
    Ok(serde_json::to_string_pretty(&e).expect("pose entries serialise"))
}

/// Writes a pose file (creates the parent folder).
pub fn write_pose_file(path: &Path, seq: &PoseSequence) -> Result<(), DataError> {
    let text = encode_pose_file(seq, path)?;
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::report::ErrorReport;
    use unif_core::skeleton::SMPL_JOINT_NAMES;

    fn sample() -> PoseSequence {
        let names: Vec<String> = SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect();
        let poses = (0..3)
            .map(|f| Pose {
                local_axis_angles: (0..24)
                    .map(|j| Vec3::new(0.01 * j as f32, -0.3 * f as f32, 0.1234567))
                    .collect(),
                root_translation: Vec3::new(0.1 * f as f32, 0.9, -0.25),
            })
            .collect();
        PoseSequence {
            joint_names: names,
            frame_seconds: 1.0 / 30.0,
            poses,
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = crate::test_dir("pose-file-round-trip");
        let path = dir.join("walk.poses.json");
        let seq = sample();
        write_pose_file(&path, &seq).unwrap();
        let back = read_pose_file(&path).unwrap();
        assert_eq!(back, seq);
    }

    #[test]
    fn reorders_by_name_and_checks_counts() {
        let mut seq = sample();
        seq.joint_names.swap(0, 1);
        for p in &mut seq.poses {
            p.local_axis_angles.swap(0, 1);
        }
        let names: Vec<String> = SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect();
        let p = Path::new("x.poses.json");
        let poses = seq.poses_for(&names, p).unwrap();
        assert_eq!(poses, sample().poses);
        let err = seq.poses_for(&names[..23], p).unwrap_err().report();
        assert!(
            err.contains("x.poses.json") && err.contains("24 joints"),
            "{err}"
        );
    }

    #[test]
    fn bad_files_name_the_file_and_the_problem() {
        let p = Path::new("bad.poses.json");
        let text = encode_pose_file(&sample(), p).unwrap();
        // A frame with one rotation too few.
        let mut e: PoseFileEntry = serde_json::from_str(&text).unwrap();
        e.frames[1].local_axis_angles.pop();
        let err = parse_pose_file(&serde_json::to_string(&e).unwrap(), p)
            .unwrap_err()
            .report();
        assert!(
            err.contains("bad.poses.json") && err.contains("frame 1 has 23 joint rotations"),
            "{err}"
        );
        // NaN is not JSON; a huge number overflows to infinity in f32.
        let inf = text.replacen("0.1234567", "1e60", 1);
        let err = parse_pose_file(&inf, p).unwrap_err().report();
        assert!(err.contains("bad.poses.json"), "{err}");
        let nan = text.replacen("0.1234567", "NaN", 1);
        assert!(parse_pose_file(&nan, p).is_err());
        let wrong = text.replace("unif-poses", "something-else");
        let err = parse_pose_file(&wrong, p).unwrap_err().report();
        assert!(err.contains("expected 'unif-poses'"), "{err}");
        let unknown = text.replacen("\"frame_seconds\"", "\"fps\": 30, \"frame_seconds\"", 1);
        let err = parse_pose_file(&unknown, p).unwrap_err().report();
        assert!(err.contains("unknown field"), "{err}");
        let err = parse_pose_file(&text[..text.len() / 2], p)
            .unwrap_err()
            .report();
        assert!(err.contains("bad.poses.json"), "{err}");
    }

    #[test]
    fn frame_seconds_must_be_a_usable_duration() {
        let p = Path::new("dt.poses.json");
        let text = encode_pose_file(&sample(), p).unwrap();
        let with = |dt: &str| {
            let mut e: serde_json::Value = serde_json::from_str(&text).unwrap();
            e["frame_seconds"] = serde_json::from_str(dt).unwrap();
            serde_json::to_string(&e).unwrap()
        };
        for dt in ["0", "-0.1", "1e-45", "0.00009", "3601", "1e38"] {
            let err = parse_pose_file(&with(dt), p).unwrap_err().report();
            assert!(
                err.contains("dt.poses.json") && err.contains("must be in [0.0001, 3600] s"),
                "{dt}: {err}"
            );
        }
        for dt in ["0.0001", "3600", "0.04"] {
            let seq = parse_pose_file(&with(dt), p).unwrap();
            assert_eq!(seq.frame_seconds, dt.parse::<f32>().unwrap());
        }
    }
}
