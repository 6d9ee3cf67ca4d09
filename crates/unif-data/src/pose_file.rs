//! The project's own pose-sequence file (`*.poses.json`, see
//! `docs/pose-format.md`): joint names, then per frame the local axis-angles
//! (radians, parent frame, SMPL convention) and the root translation (metres,
//! world frame).

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};
use unif_core::{Pose, Skeleton};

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
    #[serde(deserialize_with = "triples")]
    pub local_axis_angles: Vec<[f32; 3]>,
    /// Root translation, metres, world frame.
    #[serde(deserialize_with = "triple")]
    pub root_translation_m: [f32; 3],
}

/// Three numbers, or an error that says three were expected and how many
/// came (serde's own for four was "trailing characters").
fn triple<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f32; 3], D::Error> {
    let v = Vec::<f32>::deserialize(d)?;
    <[f32; 3]>::try_from(v.as_slice()).map_err(|_| {
        serde::de::Error::custom(format!(
            "expected 3 numbers (x, y, z), found {}: {v:?}",
            v.len()
        ))
    })
}

/// A list of [`triple`]s; the error names the joint's position in it.
fn triples<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<[f32; 3]>, D::Error> {
    let v = Vec::<Vec<f32>>::deserialize(d)?;
    v.iter()
        .enumerate()
        .map(|(j, a)| {
            <[f32; 3]>::try_from(a.as_slice()).map_err(|_| {
                serde::de::Error::custom(format!(
                    "rotation {j}: expected 3 numbers (an axis-angle, radians), found {}: {a:?}",
                    a.len()
                ))
            })
        })
        .collect()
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
    /// Each joint's parent, an index into `joint_names` (`null` for the
    /// root), when the file says: rotations are relative to their parents,
    /// so a model whose tree differs is refused. Files without it are
    /// matched by name alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_parents: Option<Vec<Option<usize>>>,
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
    /// Each joint's parent (an index into `joint_names`, `None` for the
    /// root) when the source says (npz and BVH: SMPL's; a pose file: its
    /// `joint_parents`, if any); `None` when only the names are known.
    pub joint_parents: Option<Vec<Option<usize>>>,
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
        let bad = |m: String| DataError::malformed(path, source_format(path), m);
        if self.joint_names.is_empty() {
            return Err(bad("no joint names".into()));
        }
        if let Some(parents) = &self.joint_parents {
            if parents.len() != self.joint_names.len() {
                return Err(bad(format!(
                    "{} joint parents for {} joint names",
                    parents.len(),
                    self.joint_names.len()
                )));
            }
            if let Some(j) = (0..parents.len())
                .find(|&j| parents[j].is_some_and(|p| p >= parents.len() || p == j))
            {
                return Err(bad(format!(
                    "the parent of joint {j} ({}) is {}, not another joint's index (0 to {})",
                    self.joint_names[j],
                    parents[j].unwrap_or_default(),
                    parents.len() - 1
                )));
            }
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

    /// The poses reordered for `skeleton`'s joints, matched by name: every
    /// skeleton joint must appear in the source (extra source joints are an
    /// error too, so that no data is dropped silently), and where the
    /// source knows its parents, each joint's parent must be the skeleton's
    /// (a local rotation means nothing under another parent).
    pub fn poses_for(&self, skeleton: &Skeleton, path: &Path) -> Result<Vec<Pose>, DataError> {
        // The fields are public: a sequence built in code is checked too
        // (the indexing below relies on it).
        self.validate(path)?;
        let format = source_format(path);
        let bad = |m: String| DataError::malformed(path, format, m);
        let names = skeleton.names();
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
        if let Some(parents) = &self.joint_parents {
            let file_name = |p: Option<usize>| p.map_or("none", |p| self.joint_names[p].as_str());
            let model_name = |p: Option<usize>| p.map_or("none", |p| names[p].as_str());
            if let Some(j) = (0..names.len())
                .find(|&j| file_name(parents[order[j]]) != model_name(skeleton.parent(j)))
            {
                return Err(bad(format!(
                    "the parent of '{}' is '{}' in the file, the model's is '{}' (its rotations \
                     are relative to other joints)",
                    names[j],
                    file_name(parents[order[j]]),
                    model_name(skeleton.parent(j))
                )));
            }
        }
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

/// What a pose source is called in errors, from its file name's extension.
fn source_format(path: &Path) -> &'static str {
    match crate::output::extension(path).as_deref() {
        Some("bvh") => "BVH motion (as retargeted to SMPL)",
        Some("npz") => "npz poses",
        _ => "pose file",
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
        joint_parents: e.joint_parents,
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
        joint_parents: seq.joint_parents.clone(),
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
    use unif_core::skeleton::{SMPL_JOINT_NAMES, SMPL_PARENTS};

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
            joint_parents: Some(SMPL_PARENTS.to_vec()),
            frame_seconds: 1.0 / 30.0,
            poses,
        }
    }

    /// `seq` with joints `a` and `b` swapped in the file's order (names,
    /// parents and every frame's rotations): the same motion.
    fn swapped(mut seq: PoseSequence, a: usize, b: usize) -> PoseSequence {
        seq.joint_names.swap(a, b);
        if let Some(parents) = &mut seq.joint_parents {
            parents.swap(a, b);
            for p in parents.iter_mut().flatten() {
                *p = if *p == a {
                    b
                } else if *p == b {
                    a
                } else {
                    *p
                };
            }
        }
        for p in &mut seq.poses {
            p.local_axis_angles.swap(a, b);
        }
        seq
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = crate::test_dir("pose-file-round-trip");
        let path = dir.join("walk.poses.json");
        let seq = sample();
        write_pose_file(&path, &seq).unwrap();
        let back = read_pose_file(&path).unwrap();
        assert_eq!(back, seq);
        // A file without parents (as written before they were stored).
        let names_only = PoseSequence {
            joint_parents: None,
            ..sample()
        };
        write_pose_file(&path, &names_only).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.contains("joint_parents"), "{text}");
        assert_eq!(read_pose_file(&path).unwrap(), names_only);
    }

    #[test]
    fn reorders_by_name_and_checks_counts() {
        let smpl = Skeleton::smpl_mean();
        let p = Path::new("x.poses.json");
        for parents in [Some(SMPL_PARENTS.to_vec()), None] {
            let seq = PoseSequence {
                joint_parents: parents,
                ..sample()
            };
            let moved = swapped(swapped(seq, 0, 1), 4, 20);
            assert_ne!(moved.joint_names, sample().joint_names);
            assert_eq!(moved.poses_for(&smpl, p).unwrap(), sample().poses);
        }
        let fewer = Skeleton::new(
            smpl.names()[..23].to_vec(),
            smpl.parents()[..23].to_vec(),
            smpl.rest_joints()[..23].to_vec(),
        )
        .unwrap();
        let err = sample().poses_for(&fewer, p).unwrap_err().report();
        assert!(
            err.contains("x.poses.json") && err.contains("24 joints"),
            "{err}"
        );
    }

    /// A file that says its parents is refused for a model whose tree
    /// differs under the same names; one that does not is matched by name.
    #[test]
    fn a_file_on_another_tree_is_refused() {
        let smpl = Skeleton::smpl_mean();
        let mut parents = smpl.parents().to_vec();
        parents[18] = Some(9); // left_elbow under spine3 instead of left_shoulder
        let other =
            Skeleton::new(smpl.names().to_vec(), parents, smpl.rest_joints().to_vec()).unwrap();
        let p = Path::new("tree.poses.json");
        let err = swapped(sample(), 3, 18)
            .poses_for(&other, p)
            .unwrap_err()
            .report();
        assert!(
            err.contains("tree.poses.json")
                && err.contains(
                    "the parent of 'left_elbow' is 'left_shoulder' in the file, the model's is \
                     'spine3'"
                ),
            "{err}"
        );
        let names_only = PoseSequence {
            joint_parents: None,
            ..sample()
        };
        assert_eq!(names_only.poses_for(&other, p).unwrap(), sample().poses);
    }

    #[test]
    fn bad_parents_name_the_joint() {
        let p = Path::new("parents.poses.json");
        let text = encode_pose_file(&sample(), p).unwrap();
        let with = |parents: &str| {
            let mut e: serde_json::Value = serde_json::from_str(&text).unwrap();
            e["joint_parents"] = serde_json::from_str(parents).unwrap();
            parse_pose_file(&serde_json::to_string(&e).unwrap(), p)
        };
        let mut short = SMPL_PARENTS.to_vec();
        short.pop();
        let err = with(&serde_json::to_string(&short).unwrap())
            .unwrap_err()
            .report();
        assert!(
            err.contains("parents.poses.json") && err.contains("23 joint parents for 24"),
            "{err}"
        );
        for (j, bad) in [(5usize, 24usize), (7, 7)] {
            let mut parents = SMPL_PARENTS.to_vec();
            parents[j] = Some(bad);
            let err = with(&serde_json::to_string(&parents).unwrap())
                .unwrap_err()
                .report();
            assert!(
                err.contains(&format!(
                    "the parent of joint {j} ({}) is {bad}, not another joint's index (0 to 23)",
                    SMPL_JOINT_NAMES[j]
                )),
                "{err}"
            );
        }
        assert!(with("[-1]").is_err());
        assert_eq!(with("null").unwrap().joint_parents, None);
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
        // Four numbers for a rotation, two for a translation.
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["frames"][1]["local_axis_angles"][5] = serde_json::json!([0.0, 0.0, 0.0, 0.0]);
        let err = parse_pose_file(&v.to_string(), p).unwrap_err().report();
        assert!(
            err.contains("bad.poses.json")
                && err.contains("rotation 5: expected 3 numbers (an axis-angle, radians), found 4"),
            "{err}"
        );
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["frames"][0]["root_translation_m"] = serde_json::json!([0.0, 1.0]);
        let err = parse_pose_file(&v.to_string(), p).unwrap_err().report();
        assert!(
            err.contains("expected 3 numbers (x, y, z), found 2"),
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
