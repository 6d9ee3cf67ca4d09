//! ClothSeq: `smpl_registration.npz` (`betas` 10, `thetas` N×72, `trans`
//! N×3, metres) plus one scan per frame (metres; sorted by file name, the
//! i-th scan belongs to the i-th registration). The ShrugsPants clip is
//! stored 1000× too large: a scan whose extent is more than
//! [`SCALE_FIX_RATIO`]× that of the posed skeleton is scaled by 1/1000, and
//! the loader logs it.

use std::path::{Path, PathBuf};

use glam::Vec3;
use unif_core::Pose;

use crate::error::DataError;
use crate::normals::scan_normals;
use crate::npz::read_npz_array;
use crate::sequence::{Clip, FrameInfo, ScanFrame, Sequence, bone_segments, read_mesh};
use crate::smpl::SmplModel;
use crate::splits::{Split, SplitConfig, clothseq_split};

/// Above this ratio of scan extent to skeleton extent the scan is in mm.
pub const SCALE_FIX_RATIO: f32 = 50.0;

/// A loaded ClothSeq clip and whether the scale fix was applied.
#[derive(Debug, Clone)]
pub struct ClothSeq {
    /// The clip as a sequence (scans in metres).
    pub sequence: Sequence,
    /// Frames whose scans were scaled by 1/1000.
    pub rescaled_frames: Vec<usize>,
}

impl ClothSeq {
    /// The paper's ClothSeq split (first 80 % train, stride 10; rest extrapolation).
    pub fn split(&self, cfg: &SplitConfig) -> Split {
        clothseq_split(self.sequence.frames.len(), cfg)
    }
}

/// Loads a ClothSeq clip: registration file, scan folder (`.ply`/`.obj`)
/// and the SMPL model for the joints.
pub fn load_clothseq(
    registration: &Path,
    scan_dir: &Path,
    smpl_model: &Path,
) -> Result<ClothSeq, DataError> {
    let smpl = SmplModel::load(smpl_model)?;
    let betas = read_npz_array(registration, "betas")?;
    betas
        .expect_shape(&[None], registration, "betas")
        .or_else(|_| betas.expect_shape(&[Some(1), None], registration, "betas"))?;
    let betas: Vec<f32> = betas.data.iter().map(|&x| x as f32).collect();
    let thetas = read_npz_array(registration, "thetas")?;
    thetas.expect_shape(&[None, Some(72)], registration, "thetas")?;
    let trans = read_npz_array(registration, "trans")?;
    trans.expect_shape(&[None, Some(3)], registration, "trans")?;
    let n = thetas.shape[0];
    if trans.shape[0] != n {
        return Err(DataError::invalid(
            registration,
            format!("{n} thetas but {} trans", trans.shape[0]),
        ));
    }
    let skeleton = smpl.skeleton(&betas, smpl_model)?;
    let rd = std::fs::read_dir(scan_dir).map_err(|e| DataError::io(scan_dir, e))?;
    let mut scans: Vec<PathBuf> = rd
        .map(|e| e.map(|e| e.path()).map_err(|e| DataError::io(scan_dir, e)))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "ply" || e == "obj"))
        .collect();
    scans.sort();
    if scans.len() != n {
        return Err(DataError::invalid(
            scan_dir,
            format!(
                "{} scans for {n} registered frames in {}",
                scans.len(),
                registration.display()
            ),
        ));
    }
    let mut frames = Vec::new();
    let mut info = Vec::new();
    let mut rescaled = Vec::new();
    for (i, path) in scans.iter().enumerate() {
        let aa: Vec<Vec3> = thetas.data[i * 72..(i + 1) * 72]
            .chunks_exact(3)
            .map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32))
            .collect();
        let t = &trans.data[i * 3..i * 3 + 3];
        let pose = Pose {
            local_axis_angles: aa,
            root_translation: Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32),
        };
        let posed = skeleton
            .forward_kinematics(&pose)
            .map_err(|source| DataError::Skeleton {
                path: registration.to_path_buf(),
                source,
            })?;
        let mut mesh = read_mesh(path, 1.0)?;
        let extent =
            |v: &[Vec3]| unif_mesh::mesh::bounds(v).map_or(0.0, |(lo, hi)| (hi - lo).length());
        let ratio = extent(&mesh.positions) / extent(&posed.joints).max(1e-6);
        if ratio > SCALE_FIX_RATIO {
            for v in &mut mesh.positions {
                *v *= 0.001;
            }
            rescaled.push(i);
        }
        let (normals, source) = scan_normals(&mesh, &bone_segments(&skeleton, &pose));
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        frames.push(ScanFrame {
            points: mesh.positions,
            normals,
            pose,
            name,
        });
        info.push(FrameInfo {
            clip: 0,
            index_in_clip: i,
            scan_path: path.clone(),
            mesh_path: None,
            normal_source: source,
        });
    }
    if !rescaled.is_empty() {
        tracing::warn!(
            "ClothSeq {}: {} of {n} scans are 1000× too large (the known ShrugsPants defect); scaled by 1/1000",
            scan_dir.display(),
            rescaled.len()
        );
    }
    let name = scan_dir
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or("clothseq")
        .to_string();
    Ok(ClothSeq {
        sequence: Sequence {
            name: name.clone(),
            skeleton,
            frames,
            frame_info: info,
            clips: vec![Clip {
                name,
                frames: 0..n,
                role: None,
            }],
            split_config: None,
            manifest_path: registration.to_path_buf(),
        },
        rescaled_frames: rescaled,
    })
}
