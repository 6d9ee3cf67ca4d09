//! CAPE: `raw_scans/<subject>/<clip>/<frame>.ply` (millimetres) with
//! `sequences/<subject>/<clip>/<frame>.npz` (`pose` 72 — the first 66 used,
//! hands zeroed — and `transl` 3, metres), the subject's betas and a
//! user-supplied SMPL model (see [`crate::smpl`]). Scans are cropped to the
//! box of the posed skeleton, padded by [`BODY_PAD_M`] and scaled ×1.5 about
//! its centre, and to above the floor (lowest posed joint − [`FLOOR_MARGIN_M`]);
//! the number of cropped points is logged per clip.

use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::{Deserialize, Serialize};
use unif_core::Pose;

use crate::error::DataError;
use crate::normals::scan_normals;
use crate::npz::read_npz_array;
use crate::sequence::{Clip, FrameInfo, ScanFrame, Sequence, bone_segments, read_mesh};
use crate::smpl::{SmplModel, read_betas};

/// Joints sit inside the body: the body's box is the joints' box padded by this.
pub const BODY_PAD_M: f32 = 0.15;
/// Points lower than the lowest posed joint minus this are floor.
pub const FLOOR_MARGIN_M: f32 = 0.06;

/// Where a CAPE subject lives and which clips to load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapeConfig {
    /// The CAPE root (holding `raw_scans/` and `sequences/`).
    pub root: PathBuf,
    /// Subject folder name (e.g. `00032`).
    pub subject: String,
    /// Clip folder names; empty = every clip of the subject.
    #[serde(default)]
    pub clips: Vec<String>,
    /// SMPL model `.npz`.
    pub smpl_model: PathBuf,
    /// Betas `.npy` (or `.npz` with `betas`).
    pub betas: PathBuf,
    /// Load every n-th frame of each clip (1 = all).
    #[serde(default = "one")]
    pub frame_stride: usize,
}

fn one() -> usize {
    1
}

fn sorted_entries(
    dir: &Path,
    want_dir: bool,
    ext: Option<&str>,
) -> Result<Vec<PathBuf>, DataError> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut v: Vec<PathBuf> = rd
        .map(|e| e.map(|e| e.path()).map_err(|e| DataError::io(dir, e)))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .filter(|p| {
            if want_dir {
                p.is_dir()
            } else {
                p.is_file() && ext.is_none_or(|x| p.extension().is_some_and(|e| e == x))
            }
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Reads one CAPE pose file (`pose` 72 → 24 axis-angles, only the first 22
/// joints kept as the paper does; `transl` 3).
pub fn read_cape_pose(path: &Path) -> Result<Pose, DataError> {
    let pose = read_npz_array(path, "pose")?;
    pose.expect_shape(&[Some(72)], path, "pose")?;
    let transl = read_npz_array(path, "transl")?;
    transl.expect_shape(&[Some(3)], path, "transl")?;
    let mut aa: Vec<Vec3> = pose
        .data
        .chunks_exact(3)
        .map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32))
        .collect();
    for a in &mut aa[22..] {
        *a = Vec3::ZERO;
    }
    Ok(Pose {
        local_axis_angles: aa,
        root_translation: Vec3::new(
            transl.data[0] as f32,
            transl.data[1] as f32,
            transl.data[2] as f32,
        ),
    })
}

/// Crops a scan (metres) to the enlarged body box and above the floor;
/// returns the kept indices.
pub fn crop_indices(points: &[Vec3], joints: &[Vec3]) -> Vec<usize> {
    let (lo, hi) = unif_mesh::mesh::bounds(joints).unwrap_or((Vec3::splat(-1e9), Vec3::splat(1e9)));
    let (lo, hi) = (lo - Vec3::splat(BODY_PAD_M), hi + Vec3::splat(BODY_PAD_M));
    let (c, half) = ((lo + hi) * 0.5, (hi - lo) * 0.75);
    let floor = joints.iter().map(|j| j.y).fold(f32::INFINITY, f32::min) - FLOOR_MARGIN_M;
    (0..points.len())
        .filter(|&i| {
            let p = points[i];
            (p - c).abs().cmple(half).all() && p.y >= floor
        })
        .collect()
}

/// Loads a CAPE subject as a [`Sequence`] (one clip per CAPE clip, no roles:
/// [`Sequence::split`] applies the CAPE shuffle).
pub fn load_cape(cfg: &CapeConfig) -> Result<Sequence, DataError> {
    let smpl = SmplModel::load(&cfg.smpl_model)?;
    let betas = read_betas(&cfg.betas)?;
    let skeleton = smpl.skeleton(&betas, &cfg.smpl_model)?;
    if skeleton.len() != 24 {
        return Err(DataError::invalid(
            &cfg.smpl_model,
            format!(
                "CAPE needs the 24-joint SMPL model, this one has {} joints",
                skeleton.len()
            ),
        ));
    }
    let scans_root = cfg.root.join("raw_scans").join(&cfg.subject);
    let poses_root = cfg.root.join("sequences").join(&cfg.subject);
    let clip_dirs: Vec<PathBuf> = if cfg.clips.is_empty() {
        sorted_entries(&scans_root, true, None)?
    } else {
        cfg.clips.iter().map(|c| scans_root.join(c)).collect()
    };
    if clip_dirs.is_empty() {
        return Err(DataError::invalid(&scans_root, "no clips found"));
    }
    let mut seq = Sequence {
        name: format!("cape-{}", cfg.subject),
        skeleton: skeleton.clone(),
        frames: Vec::new(),
        frame_info: Vec::new(),
        clips: Vec::new(),
        split_config: None,
        manifest_path: cfg.root.clone(),
    };
    for (ci, clip_dir) in clip_dirs.iter().enumerate() {
        let clip = clip_dir
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("clip")
            .to_string();
        let scans = sorted_entries(clip_dir, false, Some("ply"))?;
        if scans.is_empty() {
            return Err(DataError::invalid(clip_dir, "clip has no .ply scans"));
        }
        let start = seq.frames.len();
        let mut cropped = 0usize;
        for (fi, scan_path) in scans.iter().enumerate().step_by(cfg.frame_stride.max(1)) {
            let stem = scan_path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or_default();
            let pose_path = poses_root.join(&clip).join(format!("{stem}.npz"));
            let pose = read_cape_pose(&pose_path)?;
            let posed =
                skeleton
                    .forward_kinematics(&pose)
                    .map_err(|source| DataError::Skeleton {
                        path: pose_path.clone(),
                        source,
                    })?;
            let mesh = read_mesh(scan_path, 0.001)?;
            let (normals, source) = scan_normals(&mesh, &bone_segments(&skeleton, &pose));
            let keep = crop_indices(&mesh.positions, &posed.joints);
            cropped += mesh.positions.len() - keep.len();
            if keep.is_empty() {
                return Err(DataError::invalid(
                    scan_path,
                    "no scan point is inside the body box: wrong units or pose?",
                ));
            }
            seq.frames.push(ScanFrame {
                points: keep.iter().map(|&i| mesh.positions[i]).collect(),
                normals: keep.iter().map(|&i| normals[i]).collect(),
                pose,
                name: format!("{clip}/{stem}"),
            });
            seq.frame_info.push(FrameInfo {
                clip: ci,
                index_in_clip: fi,
                scan_path: scan_path.clone(),
                mesh_path: None,
                normal_source: source,
            });
        }
        tracing::info!(
            "CAPE {}/{clip}: {} frames, {cropped} points cropped (outside the body box or floor)",
            cfg.subject,
            seq.frames.len() - start
        );
        seq.clips.push(Clip {
            name: clip,
            frames: start..seq.frames.len(),
            role: None,
        });
    }
    Ok(seq)
}
