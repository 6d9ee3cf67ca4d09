//! Motions to play: a list of poses with a frame duration, read with
//! unif-data's pose readers (see `docs/pose-format.md`): a sequence
//! manifest (`format: "unif-sequence"`, its frames' poses; no scans are
//! read), the unif pose file (`format: "unif-poses"`), CAPE/AMASS-style npz
//! and BVH retargeted to SMPL; and the playback clock.

use std::path::{Path, PathBuf};

use unif_core::{Pose, Skeleton};
use unif_data::manifest::MANIFEST_FORMAT;
use unif_data::pose_file::{POSE_FORMAT, PoseSequence, read_pose_file};
use unif_data::pose_npz::read_npz_poses;
use unif_data::retarget::{RetargetConfig, RetargetSummary, retarget_bvh, retarget_summary};

use crate::ViewerError;

/// Frame rate assumed when a file does not state one.
pub const DEFAULT_FPS: f32 = 30.0;

/// Poses over time.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// One pose per frame, on the model's skeleton.
    pub poses: Vec<Pose>,
    /// Frames per second.
    pub fps: f32,
    /// The file it was read from.
    pub path: PathBuf,
    /// For a BVH: the scale and the joint mapping of its retargeting.
    pub retarget: Option<RetargetSummary>,
}

impl Motion {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Duration, seconds (frame count / fps).
    pub fn duration_s(&self) -> f32 {
        self.poses.len() as f32 / self.fps
    }
}

/// Reads a motion for `skeleton` (the model's) by extension and, for JSON,
/// by its `format` field; checks that every pose has one finite rotation
/// per joint. BVH is retargeted with the file's own scale (no joint-map
/// overrides).
pub fn load_motion(path: &Path, skeleton: &Skeleton) -> Result<Motion, ViewerError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let from_seq = |seq: PoseSequence| -> Result<Motion, ViewerError> {
        Ok(Motion {
            poses: seq.poses_for(skeleton, path)?,
            fps: 1.0 / seq.frame_seconds,
            path: path.to_path_buf(),
            retarget: None,
        })
    };
    let motion = match ext.as_deref() {
        Some("npz") => from_seq(read_npz_poses(path)?)?,
        Some("bvh") => {
            let bvh = unif_data::bvh::read_bvh(path)?;
            let cfg = RetargetConfig {
                metres_per_unit: None,
                overrides: None,
            };
            let summary = retarget_summary(&bvh, skeleton, &cfg, path)?;
            let mut m = from_seq(retarget_bvh(&bvh, skeleton, &cfg, path)?)?;
            m.retarget = Some(summary);
            m
        }
        Some("json") => match unif_data::input::json_format(path)?.as_deref() {
            Some(f) if f == MANIFEST_FORMAT => load_manifest_motion(path, skeleton)?,
            Some(f) if f == POSE_FORMAT => from_seq(read_pose_file(path)?)?,
            other => {
                return Err(ViewerError::motion(
                    path,
                    format!(
                        "format {other:?} is neither '{MANIFEST_FORMAT}' (a sequence) nor \
                         '{POSE_FORMAT}' (a pose file)"
                    ),
                ));
            }
        },
        _ => {
            return Err(ViewerError::motion(
                path,
                "unknown motion format (expected .json, .npz or .bvh)",
            ));
        }
    };
    check_motion(&motion, skeleton.len())?;
    Ok(motion)
}

fn check_motion(m: &Motion, joints: usize) -> Result<(), ViewerError> {
    if m.poses.is_empty() {
        return Err(ViewerError::motion(&m.path, "holds no frames"));
    }
    if !(m.fps.is_finite() && m.fps > 0.0) {
        return Err(ViewerError::motion(
            &m.path,
            format!("frame rate {} is not positive", m.fps),
        ));
    }
    for (i, p) in m.poses.iter().enumerate() {
        p.validate(joints)
            .map_err(|e| ViewerError::motion(&m.path, format!("frame {i}: {e}")))?;
    }
    Ok(())
}

/// The poses of every frame of a sequence manifest, in clip order; its
/// skeleton must be the model's (joint count, names, parents).
fn load_manifest_motion(path: &Path, skeleton: &Skeleton) -> Result<Motion, ViewerError> {
    let seq = unif_data::sequence::load_sequence_filtered(path, |_| false)?;
    if let Some(why) = seq.skeleton.pose_mismatch(skeleton) {
        return Err(ViewerError::motion(
            path,
            format!("the sequence's skeleton is not the model's: {why}"),
        ));
    }
    Ok(Motion {
        poses: seq.frames.into_iter().map(|f| f.pose).collect(),
        fps: DEFAULT_FPS,
        path: path.to_path_buf(),
        retarget: None,
    })
}

/// The playback clock: a time in seconds mapped to a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Playback {
    /// The clock advances.
    pub playing: bool,
    /// Wrap around at the end instead of stopping.
    pub looping: bool,
    /// Seconds since the first frame.
    pub time_s: f32,
}

impl Default for Playback {
    fn default() -> Self {
        Self {
            playing: false,
            looping: true,
            time_s: 0.0,
        }
    }
}

impl Playback {
    /// The frame shown at the current time.
    pub fn frame(&self, motion: &Motion) -> usize {
        ((self.time_s * motion.fps).floor().max(0.0) as usize).min(motion.len() - 1)
    }

    /// Jumps to `frame` (the middle of its interval, so that f32 rounding
    /// of `frame / fps · fps` cannot land on the frame before).
    pub fn seek(&mut self, motion: &Motion, frame: usize) {
        self.time_s = (frame.min(motion.len() - 1) as f32 + 0.5) / motion.fps;
    }

    /// Starts or pauses; starting on the last frame of a motion that does
    /// not loop starts it over.
    pub fn toggle(&mut self, motion: &Motion) {
        if !self.playing && !self.looping && self.frame(motion) + 1 >= motion.len() {
            self.time_s = 0.0;
        }
        self.playing = !self.playing;
    }

    /// Advances by `dt_s` seconds while playing; loops or stops at the end.
    pub fn advance(&mut self, motion: &Motion, dt_s: f32) {
        if !self.playing {
            return;
        }
        self.time_s += dt_s.max(0.0);
        let d = motion.duration_s();
        if self.time_s >= d {
            if self.looping && d > 0.0 {
                self.time_s %= d;
            } else {
                self.seek(motion, motion.len() - 1);
                self.playing = false;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn motion(n: usize, fps: f32) -> Motion {
        Motion {
            poses: (0..n)
                .map(|i| {
                    let mut p = Pose::rest(24);
                    p.local_axis_angles[1].x = i as f32 * 0.1;
                    p
                })
                .collect(),
            fps,
            path: "test".into(),
            retarget: None,
        }
    }

    #[test]
    fn playback_advances_and_loops() {
        let m = motion(4, 10.0);
        let mut pb = Playback::default();
        pb.advance(&m, 1.0);
        assert_eq!(pb.frame(&m), 0, "paused playback does not move");
        pb.playing = true;
        pb.advance(&m, 0.15);
        assert_eq!(pb.frame(&m), 1);
        pb.advance(&m, 0.3);
        assert_eq!(pb.frame(&m), 0, "0.45 s of a 0.4 s loop is frame 0");
        pb.looping = false;
        pb.advance(&m, 1.0);
        assert_eq!(pb.frame(&m), 3);
        assert!(!pb.playing, "a non-looping playback stops at the end");
    }

    /// A seek shows the frame sought (f32's `f / fps · fps` is just below
    /// f for some f: at 30 fps seek(63) showed 62), a playback that does
    /// not loop ends on the last frame (a 64-frame one stopped on 62), and
    /// Play at the end starts over.
    #[test]
    fn seeks_land_on_their_frame_and_playback_ends_on_the_last() {
        for fps in [24.0, 25.0, 30.0, 60.0, 0.5, 250.0] {
            let m = motion(200, fps);
            let mut pb = Playback::default();
            for f in 0..200 {
                pb.seek(&m, f);
                assert_eq!(pb.frame(&m), f, "{fps} fps");
            }
        }
        let m = motion(64, 30.0);
        let mut pb = Playback {
            playing: true,
            looping: false,
            time_s: 0.0,
        };
        for _ in 0..200 {
            pb.advance(&m, 1.0 / 60.0);
        }
        assert!(!pb.playing);
        assert_eq!(pb.frame(&m), 63);
        pb.toggle(&m);
        assert!(
            pb.playing && pb.frame(&m) == 0,
            "Play at the end starts over"
        );
        pb.advance(&m, 0.5);
        assert_eq!(pb.frame(&m), 15);
        pb.toggle(&m);
        pb.toggle(&m);
        assert_eq!(pb.frame(&m), 15, "Play mid-motion resumes where it paused");
    }

    #[test]
    fn manifest_motion_reads_every_frame_pose_in_order() {
        let dir = std::env::temp_dir().join("unif-viewer-manifest-test");
        let _ = std::fs::remove_dir_all(&dir);
        let skeleton = unif_core::Skeleton::smpl_mean();
        let mut w = unif_data::SequenceWriter::new(&dir, "t", &skeleton).unwrap();
        let scan = unif_mesh::Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        for clip in ["a", "b"] {
            w.begin_clip(clip, None);
            for i in 0..2 {
                let mut p = Pose::rest(24);
                p.local_axis_angles[5].y = if clip == "a" { 0.1 } else { 0.2 } * (i + 1) as f32;
                p.root_translation = Vec3::new(0.0, 0.01 * i as f32, 0.0);
                w.add_frame(&format!("{clip}{i}"), &scan, &p, None).unwrap();
            }
        }
        let path = w.finish().unwrap();
        let smpl = Skeleton::smpl_mean();
        let m = load_motion(&path, &smpl).unwrap();
        let ys: Vec<f32> = m.poses.iter().map(|p| p.local_axis_angles[5].y).collect();
        assert_eq!(ys, vec![0.1, 0.2, 0.2, 0.4]);
        assert_eq!(m.poses[1].root_translation.y, 0.01);
        assert_eq!(m.fps, DEFAULT_FPS);
        let fewer = Skeleton::new(
            smpl.names()[..22].to_vec(),
            smpl.parents()[..22].to_vec(),
            smpl.rest_joints()[..22].to_vec(),
        )
        .unwrap();
        let e = load_motion(&path, &fewer).unwrap_err().to_string();
        assert!(
            e.contains("sequence.json") && e.contains("24 joints, the model has 22"),
            "{e}"
        );
        // Same count, another hierarchy: refused too.
        let mut parents = smpl.parents().to_vec();
        parents[16] = Some(9);
        let other =
            Skeleton::new(smpl.names().to_vec(), parents, smpl.rest_joints().to_vec()).unwrap();
        let e = load_motion(&path, &other).unwrap_err().to_string();
        assert!(e.contains("the parent of"), "{e}");
    }

    #[test]
    fn pose_file_motion_is_read_at_its_frame_rate() {
        let dir = std::env::temp_dir().join("unif-viewer-posefile-test");
        std::fs::create_dir_all(&dir).unwrap();
        let smpl = Skeleton::smpl_mean();
        let mut p = Pose::rest(24);
        p.local_axis_angles[16] = Vec3::new(0.0, 0.0, -1.0);
        let seq = PoseSequence {
            joint_names: smpl.names().to_vec(),
            joint_parents: Some(smpl.parents().to_vec()),
            frame_seconds: 0.1,
            poses: vec![Pose::rest(24), p.clone()],
        };
        let path = dir.join("wave.json");
        unif_data::pose_file::write_pose_file(&path, &seq).unwrap();
        let m = load_motion(&path, &smpl).unwrap();
        assert_eq!(m.poses, vec![Pose::rest(24), p]);
        assert!((m.fps - 10.0).abs() < 1e-4);
        let other = dir.join("other.json");
        std::fs::write(&other, r#"{"format": "something-else"}"#).unwrap();
        let e = load_motion(&other, &smpl).unwrap_err().to_string();
        assert!(
            e.contains("other.json") && e.contains("something-else"),
            "{e}"
        );
    }

    fn write_npz(path: &std::path::Path, arrays: &[unif_data::npz::NpzArray<'_>]) {
        unif_data::npz::write_npz(path, arrays).unwrap();
    }

    #[test]
    fn npz_and_bvh_motions_and_errors() {
        let smpl = Skeleton::smpl_mean();
        let dir = std::env::temp_dir().join("unif-viewer-motion-test");
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("walk.npz");
        let mut poses = vec![0.0; 3 * 72];
        poses[72 + 3 * 18 + 2] = 0.5; // frame 1, joint 18, z
        write_npz(
            &good,
            &[
                ("poses", vec![3, 72], poses),
                ("trans", vec![3, 3], (0..9).map(f64::from).collect()),
                ("mocap_framerate", vec![], vec![60.0]),
            ],
        );
        let m = load_motion(&good, &smpl).unwrap();
        assert_eq!(m.len(), 3);
        assert!((m.fps - 60.0).abs() < 1e-3, "{}", m.fps);
        assert_eq!(m.poses[1].local_axis_angles[18], Vec3::new(0.0, 0.0, 0.5));
        assert_eq!(m.poses[2].root_translation, Vec3::new(6.0, 7.0, 8.0));
        let bad = dir.join("short.npz");
        write_npz(
            &bad,
            &[
                ("poses", vec![2, 65], vec![0.0; 130]),
                ("trans", vec![2, 3], vec![0.0; 6]),
            ],
        );
        let e = load_motion(&bad, &smpl).unwrap_err().to_string();
        assert!(e.contains("short.npz") && e.contains("65"), "{e}");
        let nan = dir.join("nan.npz");
        let mut p = vec![0.0; 72];
        p[5] = f64::NAN;
        write_npz(
            &nan,
            &[
                ("poses", vec![1, 72], p),
                ("trans", vec![1, 3], vec![0.0; 3]),
            ],
        );
        assert!(
            load_motion(&nan, &smpl)
                .unwrap_err()
                .to_string()
                .contains("nan.npz")
        );
        let e = load_motion(&dir.join("x.obj"), &smpl)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.obj"), "{e}");

        // A BVH with a hip and a spine joint: two frames at 25 fps; the
        // second turns the hips 90° about z.
        let bvh = dir.join("tiny.bvh");
        std::fs::write(
            &bvh,
            "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 90 0\n  CHANNELS 6 Xposition Yposition Zposition \
             Zrotation Xrotation Yrotation\n  JOINT Spine\n  {\n    OFFSET 0 20 0\n    CHANNELS 3 \
             Xrotation Yrotation Zrotation\n    End Site\n    {\n      OFFSET 0 30 0\n    }\n  }\n}\n\
             MOTION\nFrames: 2\nFrame Time: 0.04\n0 90 0 0 0 0 0 0 0\n0 90 0 90 0 0 0 0 0\n",
        )
        .unwrap();
        match load_motion(&bvh, &smpl) {
            Ok(m) => {
                assert_eq!(m.len(), 2);
                assert!((m.fps - 25.0).abs() < 1e-3, "{}", m.fps);
                // The retargeted root turns by 90° between the frames
                // (whatever rest correction both frames share).
                let rot = |a: Vec3| glam::Quat::from_scaled_axis(a);
                let r0 = rot(m.poses[0].local_axis_angles[0]);
                let r1 = rot(m.poses[1].local_axis_angles[0]);
                let turn = (r1 * r0.inverse()).to_axis_angle().1;
                assert!((turn - std::f32::consts::FRAC_PI_2).abs() < 1e-4, "{turn}");
                // Hips → pelvis and Spine → spine1 mapped; the scale is
                // inferred (SMPL's pelvis-to-spine1 rest distance over 20
                // BVH units).
                let sum = m.retarget.as_ref().expect("a BVH motion has a summary");
                assert!(sum.scale_inferred);
                let want = (smpl.rest_joints()[3] - smpl.rest_joints()[0]).length() / 20.0;
                assert!(
                    (sum.metres_per_unit - want).abs() < 1e-6,
                    "{}",
                    sum.metres_per_unit
                );
                assert_eq!(sum.mapped.len(), 2);
                assert!(sum.unmapped_bvh.is_empty());
                assert_eq!(sum.unmapped_smpl.len(), 22);
            }
            Err(e) => panic!("tiny.bvh: {e}"),
        }
    }
}
