//! Motions to play: a list of poses with a frame duration, read from the
//! project's sequence manifest (`sequence.json`: its frames' poses, no
//! scans are read) or from an npz file with `poses` `[N, 72]` (24 SMPL
//! joints, axis-angle radians) and optional `trans` `[N, 3]` (metres) and
//! `mocap_framerate` (frames per second); and the playback clock.

use std::path::{Path, PathBuf};

use glam::Vec3;
use unif_core::Pose;
use unif_data::npz::{open_npz, read_npz_array};

use crate::ViewerError;

/// Frame rate assumed when a file does not state one.
pub const DEFAULT_FPS: f32 = 30.0;

/// Poses over time.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    pub poses: Vec<Pose>,
    /// Frames per second.
    pub fps: f32,
    pub path: PathBuf,
}

impl Motion {
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Duration, seconds (frame count / fps).
    pub fn duration_s(&self) -> f32 {
        self.poses.len() as f32 / self.fps
    }
}

/// Reads a motion by extension (`.json` manifest, `.npz`) and checks that
/// every pose has `joints` finite rotations.
pub fn load_motion(path: &Path, joints: usize) -> Result<Motion, ViewerError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let motion = match ext.as_deref() {
        Some("json") => load_manifest_motion(path)?,
        Some("npz") => load_npz_motion(path)?,
        Some("bvh") => {
            return Err(ViewerError::motion(
                path,
                "BVH is not readable yet; convert it to a sequence manifest or npz",
            ));
        }
        _ => {
            return Err(ViewerError::motion(
                path,
                "unknown motion format (expected a sequence manifest .json or an .npz)",
            ));
        }
    };
    check_motion(&motion, joints)?;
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

/// The poses of every frame of a sequence manifest, in clip order.
fn load_manifest_motion(path: &Path) -> Result<Motion, ViewerError> {
    let seq = unif_data::sequence::load_sequence_filtered(path, |_| false)?;
    Ok(Motion {
        poses: seq.frames.into_iter().map(|f| f.pose).collect(),
        fps: DEFAULT_FPS,
        path: path.to_path_buf(),
    })
}

/// `poses` `[N, 72]` or `[72]`; `trans` `[N, 3]` or `[3]` (zero if absent);
/// `mocap_framerate` (30 if absent).
fn load_npz_motion(path: &Path) -> Result<Motion, ViewerError> {
    let names: Vec<String> = open_npz(path)?.array_names().map(str::to_string).collect();
    let has = |n: &str| names.iter().any(|m| m == n);
    let pose_name = ["poses", "pose"]
        .into_iter()
        .find(|n| has(n))
        .ok_or_else(|| {
            ViewerError::motion(path, format!("has no 'poses' array (it holds {names:?})"))
        })?;
    let poses = read_npz_array(path, pose_name)?;
    let (frames, width) = match poses.shape[..] {
        [w] => (1, w),
        [n, w] => (n, w),
        _ => {
            return Err(ViewerError::motion(
                path,
                format!("'{pose_name}' has shape {:?}", poses.shape),
            ));
        }
    };
    if width != 72 {
        return Err(ViewerError::motion(
            path,
            format!("'{pose_name}' has {width} values per frame, expected 72 (24 SMPL joints)"),
        ));
    }
    let trans_name = ["trans", "transl"].into_iter().find(|n| has(n));
    let trans = match trans_name {
        Some(n) => {
            let t = read_npz_array(path, n)?;
            if t.data.len() != 3 * frames {
                return Err(ViewerError::motion(
                    path,
                    format!(
                        "'{n}' has shape {:?} for {frames} frames of '{pose_name}'",
                        t.shape
                    ),
                ));
            }
            t.data
        }
        None => vec![0.0; 3 * frames],
    };
    let fps = if has("mocap_framerate") {
        let f = read_npz_array(path, "mocap_framerate")?;
        *f.data
            .first()
            .ok_or_else(|| ViewerError::motion(path, "'mocap_framerate' is empty".to_string()))?
            as f32
    } else {
        DEFAULT_FPS
    };
    let v3 = |d: &[f64]| Vec3::new(d[0] as f32, d[1] as f32, d[2] as f32);
    let poses = (0..frames)
        .map(|i| Pose {
            local_axis_angles: poses.data[i * 72..(i + 1) * 72]
                .chunks_exact(3)
                .map(v3)
                .collect(),
            root_translation: v3(&trans[3 * i..3 * i + 3]),
        })
        .collect();
    Ok(Motion {
        poses,
        fps,
        path: path.to_path_buf(),
    })
}

/// The playback clock: a time in seconds mapped to a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Playback {
    pub playing: bool,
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

    /// Jumps to `frame`.
    pub fn seek(&mut self, motion: &Motion, frame: usize) {
        self.time_s = frame.min(motion.len() - 1) as f32 / motion.fps;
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
                self.time_s = (motion.len() - 1) as f32 / motion.fps;
                self.playing = false;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn manifest_motion_reads_every_frame_pose_in_order() {
        let dir = std::env::temp_dir().join("unif-viewer-manifest-test");
        let _ = std::fs::remove_dir_all(&dir);
        let skeleton = unif_core::Skeleton::smpl_mean();
        let mut w = unif_data::SequenceWriter::new(&dir, "t", &skeleton).unwrap();
        let scan = unif_data::Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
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
        let m = load_motion(&path, 24).unwrap();
        let ys: Vec<f32> = m.poses.iter().map(|p| p.local_axis_angles[5].y).collect();
        assert_eq!(ys, vec![0.1, 0.2, 0.2, 0.4]);
        assert_eq!(m.poses[1].root_translation.y, 0.01);
        assert_eq!(m.fps, DEFAULT_FPS);
        let e = load_motion(&path, 22).unwrap_err().to_string();
        assert!(e.contains("sequence.json") && e.contains("frame 0"), "{e}");
    }

    fn write_npz(path: &Path, arrays: &[(&str, Vec<u64>, Vec<f64>)]) {
        use npyz::WriterBuilder;
        let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
        for (name, shape, data) in arrays {
            let mut w = npz
                .array::<f64>(name, zip::write::FileOptions::default())
                .unwrap()
                .default_dtype()
                .shape(shape)
                .begin_nd()
                .unwrap();
            w.extend(data.iter().copied()).unwrap();
            w.finish().unwrap();
        }
    }

    #[test]
    fn npz_motion_round_trip_and_errors() {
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
        let m = load_motion(&good, 24).unwrap();
        assert_eq!(m.len(), 3);
        assert_eq!(m.fps, 60.0);
        assert_eq!(m.poses[1].local_axis_angles[18], Vec3::new(0.0, 0.0, 0.5));
        assert_eq!(m.poses[2].root_translation, Vec3::new(6.0, 7.0, 8.0));
        let bad = dir.join("short.npz");
        write_npz(&bad, &[("poses", vec![2, 66], vec![0.0; 132])]);
        let e = load_motion(&bad, 24).unwrap_err().to_string();
        assert!(e.contains("short.npz") && e.contains("66"), "{e}");
        let nan = dir.join("nan.npz");
        let mut p = vec![0.0; 72];
        p[5] = f64::NAN;
        write_npz(&nan, &[("poses", vec![1, 72], p)]);
        let e = load_motion(&nan, 24).unwrap_err().to_string();
        assert!(e.contains("nan.npz") && e.contains("frame 0"), "{e}");
        let e = load_motion(&dir.join("x.bvh"), 24).unwrap_err().to_string();
        assert!(e.contains("x.bvh"), "{e}");
    }
}
