//! The on-disk sequence manifest (`sequence.json`, format version 1). See
//! `docs/data-format.md` for the full description and an example.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::DataError;
use crate::splits::SplitConfig;

/// Value of the manifest's `format` field.
pub const MANIFEST_FORMAT: &str = "unif-sequence";
/// The manifest version this crate reads and writes.
pub const MANIFEST_VERSION: u32 = 1;

/// Length unit of the scan files (poses and skeleton are always metres).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Units {
    /// Metres (`"m"`).
    #[default]
    #[serde(rename = "m")]
    Metres,
    /// Centimetres (`"cm"`).
    #[serde(rename = "cm")]
    Centimetres,
    /// Millimetres (`"mm"`).
    #[serde(rename = "mm")]
    Millimetres,
}

impl Units {
    /// Factor that turns a length in these units into metres.
    pub fn to_metres(self) -> f32 {
        match self {
            Self::Metres => 1.0,
            Self::Centimetres => 0.01,
            Self::Millimetres => 0.001,
        }
    }
}

/// Whether a clip is used for training or held out for extrapolation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipRole {
    /// Trains (its in-between frames are the interpolation test).
    Train,
    /// Held out whole, to test pose extrapolation.
    Extrapolation,
}

/// The skeleton as stored: names, parents (`null` for the root), rest
/// joints in metres, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkeletonEntry {
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Parent per joint (`null` for the root; parents before children).
    pub parents: Vec<Option<usize>>,
    /// Rest-pose joint positions, metres, world frame.
    pub rest_joints_m: Vec<[f32; 3]>,
}

/// One frame: its scan (path relative to the manifest), optional
/// ground-truth mesh, the pose (one local axis-angle per joint, radians) and
/// the root translation (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameEntry {
    /// Frame name (shown in logs and reports).
    pub name: String,
    /// The scan's path, relative to the manifest.
    pub scan: String,
    /// Ground-truth mesh path, relative to the manifest, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<String>,
    /// Local axis-angle per joint, radians (joint 0: global orientation).
    pub pose: Vec<[f32; 3]>,
    /// Root translation, metres, world frame.
    pub root_translation_m: [f32; 3],
}

/// A clip: consecutive frames of one motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipEntry {
    /// Clip name.
    pub name: String,
    /// Role in the split; when every clip has one, the roles replace the shuffle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<ClipRole>,
    /// The clip's frames in time order.
    pub frames: Vec<FrameEntry>,
}

/// The whole manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Always [`MANIFEST_VERSION`].
    pub version: u32,
    /// Sequence name.
    pub name: String,
    /// Length unit of the scan files.
    pub units: Units,
    /// Total number of frames over all clips (checked on load).
    pub frame_count: usize,
    /// The skeleton every pose is on.
    pub skeleton: SkeletonEntry,
    /// The split this sequence suggests (stride etc.); see [`crate::splits`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<SplitConfig>,
    /// The clips, in order.
    pub clips: Vec<ClipEntry>,
}

impl Manifest {
    /// Reads and checks a manifest (format, version, counts, finiteness).
    pub fn read(path: &Path) -> Result<Self, DataError> {
        let text =
            crate::input::read_text(path, crate::input::limits::MAX_DOCUMENT_BYTES, "manifest")?;
        Self::parse(&text, path)
    }

    /// Parses and checks manifest text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, DataError> {
        let m: Manifest =
            serde_json::from_str(text).map_err(|e| DataError::parse(path, "manifest JSON", e))?;
        m.check(path)?;
        Ok(m)
    }

    /// Writes the manifest as pretty JSON.
    /// The file is replaced whole (a temporary file renamed over it), so a
    /// failed write leaves an old manifest as it was.
    pub fn write(&self, path: &Path) -> Result<(), DataError> {
        self.check(path)?;
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| DataError::invalid(path, e.to_string()))?;
        crate::output::atomic_write(path, |w| {
            w.write_all(text.as_bytes())?;
            w.write_all(b"\n")
        })
        .map_err(|e| DataError::io(path, e))
    }

    fn check(&self, path: &Path) -> Result<(), DataError> {
        let bad = |m: String| DataError::invalid(path, m);
        if self.format != MANIFEST_FORMAT {
            return Err(bad(format!(
                "format is '{}', expected '{MANIFEST_FORMAT}'",
                self.format
            )));
        }
        if self.version != MANIFEST_VERSION {
            return Err(bad(format!(
                "manifest version {} is not supported (this build reads version {MANIFEST_VERSION})",
                self.version
            )));
        }
        let joints = self.skeleton.joint_names.len();
        let total: usize = self.clips.iter().map(|c| c.frames.len()).sum();
        if total != self.frame_count {
            return Err(bad(format!(
                "frame_count says {} frames, the clips list {total}",
                self.frame_count
            )));
        }
        if total == 0 {
            return Err(bad("the sequence has no frames".into()));
        }
        if total > crate::input::limits::MAX_SEQUENCE_FRAMES {
            return Err(bad(format!(
                "{total} frames, more than the limit of {} (see docs/limits.md)",
                crate::input::limits::MAX_SEQUENCE_FRAMES
            )));
        }
        unif_core::Skeleton::new(
            self.skeleton.joint_names.clone(),
            self.skeleton.parents.clone(),
            self.skeleton
                .rest_joints_m
                .iter()
                .map(|&r| glam::Vec3::from(r))
                .collect(),
        )
        .map_err(|e| DataError::Skeleton {
            path: path.to_path_buf(),
            source: e,
        })?;
        for (j, r) in self.skeleton.rest_joints_m.iter().enumerate() {
            if !r.iter().all(|x| x.is_finite()) {
                return Err(bad(format!("rest joint {j} is not finite")));
            }
        }
        // `--frame clip:i` and the clip splits find a clip by its name.
        let mut clip_names = std::collections::HashSet::new();
        for clip in &self.clips {
            if !clip_names.insert(clip.name.as_str()) {
                return Err(bad(format!(
                    "two clips are named '{}' (clips are picked by name: give each its own)",
                    clip.name
                )));
            }
        }
        for clip in &self.clips {
            for f in &clip.frames {
                if f.pose.len() != joints {
                    return Err(bad(format!(
                        "frame '{}' of clip '{}' has {} joint rotations, the skeleton has {joints} joints",
                        f.name,
                        clip.name,
                        f.pose.len()
                    )));
                }
                if !f
                    .pose
                    .iter()
                    .flatten()
                    .chain(&f.root_translation_m)
                    .all(|x| x.is_finite())
                {
                    return Err(bad(format!(
                        "frame '{}' of clip '{}' has a non-finite pose",
                        f.name, clip.name
                    )));
                }
                let too_big = f.pose.iter().any(|a| {
                    glam::Vec3::from(*a).length() > crate::input::limits::MAX_ROTATION_RAD
                }) || f
                    .root_translation_m
                    .iter()
                    .any(|t| t.abs() > crate::input::limits::MAX_TRANSLATION_M);
                if too_big {
                    return Err(bad(format!(
                        "frame '{}' of clip '{}' has a rotation over {} rad or a translation \
                         over {} m",
                        f.name,
                        clip.name,
                        crate::input::limits::MAX_ROTATION_RAD,
                        crate::input::limits::MAX_TRANSLATION_M
                    )));
                }
            }
        }
        Ok(())
    }
}
