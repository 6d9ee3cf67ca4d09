//! Pose sources, chosen by the file: `*.bvh` (retargeted to SMPL), `*.npz`
//! (CAPE/AMASS arrays), `*.json` holding either a sequence manifest
//! (`"format": "unif-sequence"`: the dataset's own frames) or a unif pose
//! file (`"format": "unif-poses"`).

use std::path::{Path, PathBuf};

use unif_core::{Pose, Skeleton};
use unif_data::DataError;
use unif_data::bvh::read_bvh;
use unif_data::manifest::MANIFEST_FORMAT;
use unif_data::pose_file::{POSE_FORMAT, read_pose_file};
use unif_data::pose_npz::read_npz_poses;
use unif_data::retarget::{
    JointMapFile, RetargetConfig, RetargetSummary, retarget_bvh_with_report,
};

/// Options of the BVH retargeting.
#[derive(Debug, Clone, Default)]
pub struct PoseOptions {
    /// Metres per BVH unit; `None`: inferred from the rest poses.
    pub bvh_metres_per_unit: Option<f32>,
    /// A joint-map override file (JSON, see `docs/pose-format.md`).
    pub joint_map: Option<PathBuf>,
    /// The source is z-up (AMASS): turn every frame to unif's y-up world
    /// ([`unif_core::Z_UP_TO_Y_UP`]).
    pub z_up: bool,
}

/// Poses on the model's skeleton, with a name per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSet {
    /// The poses, in frame order.
    pub poses: Vec<Pose>,
    /// A name per pose: the manifest's frame names, else `<file stem>_<index>` (`walk_0000`).
    pub names: Vec<String>,
    /// Seconds per frame.
    pub frame_seconds: f32,
    /// A sequence manifest's clips: name and global frame range (empty for
    /// other sources).
    pub clips: Vec<(String, std::ops::Range<usize>)>,
    /// What retargeting a BVH did (None for other sources).
    pub retarget: Option<RetargetSummary>,
}

/// One frame of a pose source: a global index (across a manifest's clips)
/// or `clip:index` (the index inside that clip).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameSpec {
    /// A global frame index (across a manifest's clips).
    Global(usize),
    /// A clip's name and the frame index inside that clip.
    InClip(String, usize),
}

impl std::str::FromStr for FrameSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let index = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| format!("'{s}' is neither a frame index nor clip:index"))
        };
        match s.rsplit_once(':') {
            Some((clip, i)) if !clip.is_empty() => Ok(Self::InClip(clip.to_string(), index(i)?)),
            _ => Ok(Self::Global(index(s)?)),
        }
    }
}

impl std::fmt::Display for FrameSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Global(i) => write!(f, "{i}"),
            Self::InClip(c, i) => write!(f, "{c}:{i}"),
        }
    }
}

impl PoseSet {
    /// Keeps every `every`-th frame (≥ 1); the frame time grows to match.
    pub fn every(mut self, every: usize) -> Self {
        let every = every.max(1);
        if every == 1 {
            return self;
        }
        self.poses = self.poses.into_iter().step_by(every).collect();
        self.names = self.names.into_iter().step_by(every).collect();
        self.frame_seconds *= every as f32;
        // Clip ranges are global indices of the unsampled source.
        self.clips.clear();
        self
    }

    /// The global index of `spec`; the error names the source, its length
    /// or its clips.
    pub fn resolve(&self, spec: &FrameSpec, path: &Path) -> Result<usize, DataError> {
        let n = self.poses.len();
        let bad = |message: String| DataError::Invalid {
            path: path.into(),
            message,
        };
        match spec {
            FrameSpec::Global(i) if *i < n => Ok(*i),
            FrameSpec::Global(i) => Err(bad(format!(
                "frame {i} asked for, the source has {n} frames (0..{})",
                n.saturating_sub(1)
            ))),
            FrameSpec::InClip(clip, i) => {
                let names: Vec<&str> = self.clips.iter().map(|(c, _)| c.as_str()).collect();
                let Some((_, range)) = self.clips.iter().find(|(c, _)| c == clip) else {
                    return Err(bad(if names.is_empty() {
                        format!("frame '{spec}': this source has no clips (give a frame index)")
                    } else {
                        format!(
                            "frame '{spec}': no clip '{clip}' (clips: {})",
                            names.join(", ")
                        )
                    }));
                };
                if *i < range.len() {
                    Ok(range.start + i)
                } else {
                    Err(bad(format!(
                        "frame '{spec}': clip '{clip}' has {} frames",
                        range.len()
                    )))
                }
            }
        }
    }

    /// Frame `spec` alone; the error names the source and its length.
    pub fn frame(self, spec: &FrameSpec, path: &Path) -> Result<Self, DataError> {
        let i = self.resolve(spec, path)?;
        Ok(Self {
            poses: vec![self.poses[i].clone()],
            names: vec![self.names[i].clone()],
            frame_seconds: self.frame_seconds,
            clips: Vec::new(),
            retarget: self.retarget,
        })
    }

    /// File-name stems for the frames: the names with every character other
    /// than ASCII letters, digits, `-`, `_` and `.` replaced by `_`, made
    /// unique by appending `_<index>` where two would coincide (ignoring
    /// case, as macOS and Windows file systems do), and `_<k>` after that
    /// where a suffixed stem is another frame's name.
    pub fn file_stems(&self) -> Vec<String> {
        let clean: Vec<String> = self
            .names
            .iter()
            .map(|n| {
                let s: String = n
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect();
                let s = s.trim_start_matches('.').to_string();
                if s.is_empty() { "frame".to_string() } else { s }
            })
            .collect();
        let key = |s: &str| s.to_ascii_lowercase();
        let mut seen = std::collections::HashMap::<String, usize>::new();
        for s in &clean {
            *seen.entry(key(s)).or_default() += 1;
        }
        // Names that are unique keep themselves; the others take what is free.
        let mut taken: std::collections::HashSet<String> = clean
            .iter()
            .filter(|s| seen[&key(s)] == 1)
            .map(|s| key(s))
            .collect();
        clean
            .iter()
            .enumerate()
            .map(|(i, s)| {
                if seen[&key(s)] == 1 {
                    return s.clone();
                }
                let mut stem = format!("{s}_{i:04}");
                let mut k = 1;
                while !taken.insert(key(&stem)) {
                    stem = format!("{s}_{i:04}_{k}");
                    k += 1;
                }
                stem
            })
            .collect()
    }
}

/// Loads every frame of a pose source for `skeleton` (the model's).
pub fn load_poses(
    path: &Path,
    skeleton: &Skeleton,
    opts: &PoseOptions,
) -> Result<PoseSet, DataError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let numbered = |n: usize, stem: &str| -> Vec<String> {
        (0..n).map(|i| format!("{stem}_{i:04}")).collect()
    };
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("frame")
        .trim_end_matches(".poses")
        .to_string();
    let set = match ext.as_deref() {
        Some("bvh") => {
            let bvh = read_bvh(path)?;
            let overrides = opts
                .joint_map
                .as_deref()
                .map(JointMapFile::read)
                .transpose()?;
            let cfg = RetargetConfig {
                metres_per_unit: opts.bvh_metres_per_unit,
                overrides,
            };
            let (seq, report) = retarget_bvh_with_report(&bvh, skeleton, &cfg, path)?;
            PoseSet {
                names: numbered(seq.poses.len(), &stem),
                poses: seq.poses_for(skeleton, path)?,
                frame_seconds: seq.frame_seconds,
                clips: Vec::new(),
                retarget: Some(report),
            }
        }
        Some("npz") => {
            let seq = read_npz_poses(path)?;
            PoseSet {
                names: numbered(seq.poses.len(), &stem),
                poses: seq.poses_for(skeleton, path)?,
                frame_seconds: seq.frame_seconds,
                clips: Vec::new(),
                retarget: None,
            }
        }
        Some("json") => match unif_data::input::json_format(path)?.as_deref() {
            Some(f) if f == MANIFEST_FORMAT => {
                let seq = unif_data::sequence::load_sequence_filtered(path, |_| false)?;
                if let Some(why) = seq.skeleton.pose_mismatch(skeleton) {
                    return Err(DataError::Invalid {
                        path: path.into(),
                        message: format!(
                            "the sequence's skeleton is not the model's: {why} (its poses are \
                             rotations of its own joints)"
                        ),
                    });
                }
                PoseSet {
                    names: seq.frames.iter().map(|f| f.name.clone()).collect(),
                    poses: seq.frames.into_iter().map(|f| f.pose).collect(),
                    frame_seconds: unif_data::pose_npz::DEFAULT_FRAME_SECONDS,
                    clips: seq.clips.into_iter().map(|c| (c.name, c.frames)).collect(),
                    retarget: None,
                }
            }
            Some(f) if f == POSE_FORMAT => {
                let seq = read_pose_file(path)?;
                PoseSet {
                    names: numbered(seq.poses.len(), &stem),
                    poses: seq.poses_for(skeleton, path)?,
                    frame_seconds: seq.frame_seconds,
                    clips: Vec::new(),
                    retarget: None,
                }
            }
            other => {
                return Err(DataError::Malformed {
                    path: path.into(),
                    format: "json",
                    message: format!(
                        "format {other:?} is neither '{MANIFEST_FORMAT}' (a sequence) nor \
                         '{POSE_FORMAT}' (a pose file)"
                    ),
                });
            }
        },
        _ => {
            return Err(DataError::Config(format!(
                "{}: unknown pose source (use .bvh, .npz, a sequence.json or a .poses.json)",
                path.display()
            )));
        }
    };
    if let Some((i, e)) = set
        .poses
        .iter()
        .enumerate()
        .find_map(|(i, p)| p.validate(skeleton.len()).err().map(|e| (i, e)))
    {
        return Err(DataError::Invalid {
            path: path.into(),
            message: format!("frame {i}: {e}"),
        });
    }
    let mut set = set;
    if opts.z_up {
        unif_core::poses_z_up_to_y_up(skeleton, &mut set.poses);
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Mat3, Vec3};
    use unif_data::pose_file::{PoseSequence, write_pose_file};

    fn set_with_clips() -> PoseSet {
        PoseSet {
            poses: vec![Pose::rest(24); 5],
            names: ["walk_0000", "walk_0001", "squat/0", "squat/0", "squat 2"]
                .map(String::from)
                .to_vec(),
            frame_seconds: 0.1,
            clips: vec![("walk".into(), 0..2), ("squat".into(), 2..5)],
            retarget: None,
        }
    }

    #[test]
    fn frames_are_global_indices_or_clip_and_index() {
        let set = set_with_clips();
        let p = Path::new("seq.json");
        let spec = |s: &str| s.parse::<FrameSpec>().unwrap();
        assert_eq!(spec("3"), FrameSpec::Global(3));
        assert_eq!(spec("squat:1"), FrameSpec::InClip("squat".into(), 1));
        assert_eq!(set.resolve(&spec("3"), p).unwrap(), 3);
        assert_eq!(set.resolve(&spec("squat:1"), p).unwrap(), 3);
        assert_eq!(set.resolve(&spec("walk:0"), p).unwrap(), 0);
        let e = set.resolve(&spec("walk:2"), p).unwrap_err().to_string();
        assert!(
            e.contains("seq.json") && e.contains("clip 'walk' has 2 frames"),
            "{e}"
        );
        let e = set.resolve(&spec("run:0"), p).unwrap_err().to_string();
        assert!(e.contains("no clip 'run' (clips: walk, squat)"), "{e}");
        let e = set.resolve(&spec("5"), p).unwrap_err().to_string();
        assert!(
            e.contains("frame 5 asked for, the source has 5 frames"),
            "{e}"
        );
        assert!("x".parse::<FrameSpec>().is_err());
        assert!("walk:-1".parse::<FrameSpec>().is_err());
        let one = set.frame(&spec("squat:2"), p).unwrap();
        assert_eq!(one.names, ["squat 2"]);
    }

    #[test]
    fn file_stems_are_safe_and_unique() {
        let set = set_with_clips();
        assert_eq!(
            set.file_stems(),
            [
                "walk_0000",
                "walk_0001",
                "squat_0_0002",
                "squat_0_0003",
                "squat_2"
            ]
        );
        // A suffixed name that is another frame's own name, and names
        // that differ only in case (one file on macOS): each frame its file.
        let mut other = set_with_clips();
        other.names = ["x", "x", "x_0001", "Walk", "walk"]
            .map(String::from)
            .to_vec();
        assert_eq!(
            other.file_stems(),
            ["x_0000", "x_0001_1", "x_0001", "Walk_0003", "walk_0004"]
        );
        // Sampling keeps names with their frames.
        let every = set.every(2);
        assert_eq!(every.names, ["walk_0000", "squat/0", "squat 2"]);
        assert!(every.clips.is_empty());
    }

    /// `--z-up` turns every frame of a source so that its posed joints are
    /// the z-up ones rotated to y-up; without it the frames are kept.
    #[test]
    fn z_up_sources_are_turned_to_y_up() {
        let skeleton = Skeleton::smpl_mean();
        let mut pose = Pose::rest(skeleton.len());
        pose.local_axis_angles[0] = Vec3::new(0.2, 0.1, 0.0);
        pose.local_axis_angles[18] = Vec3::new(0.0, 0.0, -0.8);
        pose.root_translation = Vec3::new(0.1, 0.3, 0.95);
        let dir = std::env::temp_dir().join(format!("unif-cli-zup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("amass.poses.json");
        let seq = PoseSequence {
            joint_names: skeleton.names().to_vec(),
            joint_parents: Some(skeleton.parents().to_vec()),
            frame_seconds: 1.0 / 60.0,
            poses: vec![pose.clone(), Pose::rest(skeleton.len())],
        };
        write_pose_file(&path, &seq).unwrap();
        let kept = load_poses(&path, &skeleton, &PoseOptions::default()).unwrap();
        assert_eq!(kept.poses[0], pose);
        let opts = PoseOptions {
            z_up: true,
            ..PoseOptions::default()
        };
        let turned = load_poses(&path, &skeleton, &opts).unwrap();
        assert_eq!(turned.poses.len(), 2);
        let r = Mat3::from_quat(unif_core::Z_UP_TO_Y_UP);
        for (a, b) in kept.poses.iter().zip(&turned.poses) {
            let ja = skeleton.forward_kinematics(a).unwrap().joints;
            let jb = skeleton.forward_kinematics(b).unwrap().joints;
            for (p, q) in ja.iter().zip(&jb) {
                assert!((r * *p - *q).length() < 1e-5, "{p} → {q}");
            }
        }
    }
}
