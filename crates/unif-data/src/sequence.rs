//! Scan sequences in memory ([`Sequence`], [`ScanFrame`]), loaded from and
//! written to the manifest format of [`crate::manifest`].

use std::ops::Range;
use std::path::{Path, PathBuf};

use glam::Vec3;
use unif_core::{Pose, Skeleton};

use crate::error::{DataError, check_finite};
use crate::manifest::{
    ClipEntry, ClipRole, FrameEntry, MANIFEST_FORMAT, MANIFEST_VERSION, Manifest, SkeletonEntry,
    Units,
};
use crate::normals::{NormalSource, scan_normals};
use crate::ply::{PlyFormat, read_ply, write_ply};
use crate::splits::{ClipSpan, Split, SplitConfig, clip_split};
use unif_mesh::Mesh;

/// One scan in the world frame, metres: points with one unit normal each,
/// and the fitted skeleton pose.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanFrame {
    /// Scan points, metres, world frame.
    pub points: Vec<Vec3>,
    /// Unit normal per point, outward.
    pub normals: Vec<Vec3>,
    /// The fitted skeleton pose of this frame.
    pub pose: Pose,
    /// Frame name from the manifest.
    pub name: String,
}

/// Book-keeping for one frame: where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInfo {
    /// Index into [`Sequence::clips`].
    pub clip: usize,
    /// Index of the frame inside its clip.
    pub index_in_clip: usize,
    /// The scan file it was read from.
    pub scan_path: PathBuf,
    /// Ground-truth mesh (synthetic data), if the manifest names one.
    pub mesh_path: Option<PathBuf>,
    /// Where its normals came from.
    pub normal_source: NormalSource,
}

/// A clip: a range of global frame indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// Clip name.
    pub name: String,
    /// Global frame indices of the clip.
    pub frames: Range<usize>,
    /// Role in the split, if the manifest gives one.
    pub role: Option<ClipRole>,
}

/// A loaded sequence: skeleton, frames (all clips concatenated) and clips.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Sequence name.
    pub name: String,
    /// The skeleton every frame's pose is on.
    pub skeleton: Skeleton,
    /// Every clip's frames, concatenated in clip order.
    pub frames: Vec<ScanFrame>,
    /// Book-keeping per frame, parallel to `frames`.
    pub frame_info: Vec<FrameInfo>,
    /// The clips, in order.
    pub clips: Vec<Clip>,
    /// The split settings the manifest suggests (`None`: the paper's).
    pub split_config: Option<SplitConfig>,
    /// The manifest this was loaded from.
    pub manifest_path: PathBuf,
}

impl Sequence {
    /// The split: the manifest's settings (or `cfg` when given), clip roles
    /// when every clip has one, else the CAPE shuffle.
    pub fn split(&self, cfg: Option<&SplitConfig>) -> Split {
        let default = SplitConfig::default();
        let cfg = cfg.or(self.split_config.as_ref()).unwrap_or(&default);
        let spans: Vec<ClipSpan> = self
            .clips
            .iter()
            .map(|c| ClipSpan {
                name: c.name.clone(),
                frames: c.frames.clone(),
                role: c.role,
            })
            .collect();
        clip_split(&spans, cfg)
    }

    /// The ground-truth mesh of frame `i` (metres, world frame), if any.
    pub fn ground_truth_mesh(&self, i: usize) -> Result<Option<Mesh>, DataError> {
        match &self.frame_info[i].mesh_path {
            Some(p) => {
                let mesh = read_mesh(p, 1.0)?;
                // A point cloud gave GT-CD ∞ and IoU 0 without a word.
                if mesh.triangles.is_empty() {
                    return Err(DataError::invalid(
                        p,
                        "the ground-truth mesh has no faces (a point cloud?): the ground-truth \
                         metrics and the IoU need a triangle mesh",
                    ));
                }
                Ok(Some(mesh))
            }
            None => Ok(None),
        }
    }
}

/// Reads a PLY or OBJ by extension, scales it to metres and checks that it
/// has points and every coordinate is finite.
pub fn read_mesh(path: &Path, to_metres: f32) -> Result<Mesh, DataError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let mut mesh = match ext.as_str() {
        "ply" => read_ply(path)?,
        "obj" => crate::obj::read_obj(path)?,
        _ => {
            return Err(DataError::invalid(
                path,
                "unknown scan extension (expected .ply or .obj)",
            ));
        }
    };
    if mesh.positions.is_empty() {
        return Err(DataError::EmptyScan {
            path: path.to_path_buf(),
        });
    }
    check_finite(path, "vertex", &mesh.positions)?;
    if to_metres != 1.0 {
        for v in &mut mesh.positions {
            *v *= to_metres;
        }
    }
    let limit = crate::input::limits::MAX_SCAN_COORDINATE_M;
    // The largest coordinate, not the length (1e30's square overflows).
    if let Some((i, v)) = mesh
        .positions
        .iter()
        .enumerate()
        .find(|(_, v)| v.abs().max_element() > limit)
    {
        return Err(DataError::invalid(
            path,
            format!(
                "vertex {i} has a coordinate of {:.3e} m, beyond the limit of {limit} m (the \
                 manifest's units wrong, or a broken file?)",
                v.abs().max_element()
            ),
        ));
    }
    Ok(mesh)
}

/// Posed bone segments (parent joint → joint), world frame: used to orient
/// estimated normals outward.
pub fn bone_segments(skeleton: &Skeleton, pose: &Pose) -> Vec<(Vec3, Vec3)> {
    match skeleton.forward_kinematics(pose) {
        Ok(posed) => (1..skeleton.len())
            .filter_map(|j| {
                skeleton
                    .parent(j)
                    .map(|p| (posed.joints[p], posed.joints[j]))
            })
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// Loads a scan file into a frame: metres, unit normals by the policy of
/// [`crate::normals`].
pub fn load_scan_frame(
    path: &Path,
    units: Units,
    skeleton: &Skeleton,
    pose: Pose,
    name: String,
) -> Result<(ScanFrame, NormalSource), DataError> {
    let mesh = read_mesh(path, units.to_metres())?;
    let (normals, source) = scan_normals(&mesh, &bone_segments(skeleton, &pose));
    check_finite(path, "normal", &normals)?;
    Ok((
        ScanFrame {
            points: mesh.positions,
            normals,
            pose,
            name,
        },
        source,
    ))
}

/// Loads a whole sequence from its manifest (`sequence.json`).
pub fn load_sequence(manifest_path: &Path) -> Result<Sequence, DataError> {
    load_sequence_filtered(manifest_path, |_| true)
}

/// Loads the manifest but only the scans of frames for which `keep(global
/// index)` is true; the other frames keep their pose and an empty point set.
pub fn load_sequence_filtered(
    manifest_path: &Path,
    keep: impl Fn(usize) -> bool + Sync,
) -> Result<Sequence, DataError> {
    use rayon::prelude::*;
    let m = Manifest::read(manifest_path)?;
    let root = manifest_path
        .parent()
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let skeleton = Skeleton::new(
        m.skeleton.joint_names.clone(),
        m.skeleton.parents.clone(),
        m.skeleton
            .rest_joints_m
            .iter()
            .map(|a| Vec3::from_array(*a))
            .collect(),
    )
    .map_err(|source| DataError::Skeleton {
        path: manifest_path.to_path_buf(),
        source,
    })?;
    if let Some(s) = &m.split {
        s.validate()
            .map_err(|e| DataError::invalid(manifest_path, format!("split: {e}")))?;
    }
    let mut jobs = Vec::new();
    let mut clips = Vec::new();
    for (ci, clip) in m.clips.iter().enumerate() {
        let start = jobs.len();
        for (fi, f) in clip.frames.iter().enumerate() {
            jobs.push((ci, fi, f));
        }
        clips.push(Clip {
            name: clip.name.clone(),
            frames: start..jobs.len(),
            role: clip.role,
        });
    }
    let loaded: Result<Vec<(ScanFrame, FrameInfo)>, DataError> = jobs
        .par_iter()
        .enumerate()
        .map(|(g, &(ci, fi, f))| {
            let pose = Pose {
                local_axis_angles: f.pose.iter().map(|a| Vec3::from_array(*a)).collect(),
                root_translation: Vec3::from_array(f.root_translation_m),
            };
            let scan_path = root.join(&f.scan);
            let (frame, source) = if keep(g) {
                let loaded = load_scan_frame(&scan_path, m.units, &skeleton, pose, f.name.clone())?;
                check_scale(&scan_path, &loaded.0, &skeleton, m.units)?;
                loaded
            } else {
                let frame = ScanFrame {
                    points: Vec::new(),
                    normals: Vec::new(),
                    pose,
                    name: f.name.clone(),
                };
                (frame, NormalSource::File)
            };
            Ok((
                frame,
                FrameInfo {
                    clip: ci,
                    index_in_clip: fi,
                    scan_path,
                    mesh_path: f.mesh.as_ref().map(|p| root.join(p)),
                    normal_source: source,
                },
            ))
        })
        .collect();
    let (frames, frame_info) = loaded?.into_iter().unzip();
    Ok(Sequence {
        name: m.name,
        skeleton,
        frames,
        frame_info,
        clips,
        split_config: m.split,
        manifest_path: manifest_path.to_path_buf(),
    })
}

/// Most a frame's scan may differ in size from its posed skeleton (either
/// way), as the ratio of their boxes' diagonals: a scan of part of the body
/// is a few times smaller; one in the wrong `units` is 100 or 1000 times.
pub const MAX_SCAN_SKELETON_RATIO: f32 = 20.0;

/// A scan whose box is [`MAX_SCAN_SKELETON_RATIO`] times smaller or larger
/// than its posed skeleton's: scans in another unit than the manifest says
/// trained with every point far off the surface, without a word.
fn check_scale(
    path: &Path,
    frame: &ScanFrame,
    skeleton: &Skeleton,
    units: Units,
) -> Result<(), DataError> {
    let Ok(posed) = skeleton.forward_kinematics(&frame.pose) else {
        return Ok(()); // the pose's own checks say what is wrong
    };
    let diagonal = |v: &[Vec3]| unif_mesh::Aabb::around(v, 0.0).size().length();
    let (scan, bones) = (diagonal(&frame.points), diagonal(&posed.joints));
    if !(bones > 0.0 && scan > 0.0) {
        return Ok(()); // one point, or one joint: nothing to compare
    }
    let ratio = scan / bones;
    if (1.0 / MAX_SCAN_SKELETON_RATIO..=MAX_SCAN_SKELETON_RATIO).contains(&ratio) {
        return Ok(());
    }
    Err(DataError::invalid(
        path,
        format!(
            "the scan is {:.3} m across (read as {units:?}) and its posed skeleton {:.3} m: {} \
             times {}; are the manifest's units right?",
            scan,
            bones,
            if ratio < 1.0 {
                format!("{:.0}", 1.0 / ratio)
            } else {
                format!("{ratio:.0}")
            },
            if ratio < 1.0 { "smaller" } else { "larger" }
        ),
    ))
}

/// Writes a sequence frame by frame: scans (binary PLY with normals) under
/// `scans/`, ground-truth meshes under `meshes/`, then `sequence.json`.
pub struct SequenceWriter {
    dir: PathBuf,
    manifest: Manifest,
    format: PlyFormat,
}

impl SequenceWriter {
    /// Starts a sequence in `dir` (created if needed); scans in metres.
    pub fn new(dir: &Path, name: &str, skeleton: &Skeleton) -> Result<Self, DataError> {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest: Manifest {
                format: MANIFEST_FORMAT.into(),
                version: MANIFEST_VERSION,
                name: name.into(),
                units: Units::Metres,
                frame_count: 0,
                skeleton: SkeletonEntry {
                    joint_names: skeleton.names().to_vec(),
                    parents: skeleton.parents().to_vec(),
                    rest_joints_m: skeleton
                        .rest_joints()
                        .iter()
                        .map(|v| v.to_array())
                        .collect(),
                },
                split: None,
                clips: Vec::new(),
            },
            format: PlyFormat::BinaryLittleEndian,
        })
    }

    /// Use ASCII PLY instead of binary little-endian.
    pub fn ascii(mut self) -> Self {
        self.format = PlyFormat::Ascii;
        self
    }

    /// Sets the split written into the manifest.
    pub fn set_split(&mut self, split: SplitConfig) {
        self.manifest.split = Some(split);
    }

    /// Starts a new clip; following frames belong to it.
    pub fn begin_clip(&mut self, name: &str, role: Option<ClipRole>) {
        self.manifest.clips.push(ClipEntry {
            name: name.into(),
            role,
            frames: Vec::new(),
        });
    }

    /// Writes one frame's scan (and ground-truth mesh) and records its pose.
    pub fn add_frame(
        &mut self,
        name: &str,
        scan: &Mesh,
        pose: &Pose,
        ground_truth: Option<&Mesh>,
    ) -> Result<(), DataError> {
        if self.manifest.clips.is_empty() {
            self.begin_clip("clip", None);
        }
        let joints = self.manifest.skeleton.joint_names.len();
        if pose.local_axis_angles.len() != joints {
            return Err(DataError::invalid(
                &self.dir,
                format!(
                    "frame '{name}': pose has {} joints, skeleton {joints}",
                    pose.local_axis_angles.len()
                ),
            ));
        }
        // The name is the scan's and the mesh's file name: one that leaves
        // the folder, or that another frame has (ignoring case, as some
        // file systems do), would put a file elsewhere or overwrite one.
        let safe = !name.is_empty()
            && !name.starts_with('.')
            && !name.contains(['/', '\\', ':'])
            && !name.chars().any(char::is_control);
        if !safe {
            return Err(DataError::invalid(
                &self.dir,
                format!(
                    "frame name {name:?} cannot be a file name (empty, starting with '.', or \
                     holding '/', '\\', ':' or a control character)"
                ),
            ));
        }
        let taken = self
            .manifest
            .clips
            .iter()
            .flat_map(|c| &c.frames)
            .any(|f| f.name.eq_ignore_ascii_case(name));
        if taken {
            return Err(DataError::invalid(
                &self.dir,
                format!(
                    "frame name '{name}' is written twice (its scan would replace the other's)"
                ),
            ));
        }
        let scan_rel = format!("scans/{name}.ply");
        write_ply(&self.dir.join(&scan_rel), scan, self.format)?;
        let mesh_rel = match ground_truth {
            Some(gt) => {
                let rel = format!("meshes/{name}.ply");
                write_ply(&self.dir.join(&rel), gt, self.format)?;
                Some(rel)
            }
            None => None,
        };
        self.manifest
            .clips
            .last_mut()
            .expect("a clip was pushed above")
            .frames
            .push(FrameEntry {
                name: name.into(),
                scan: scan_rel,
                mesh: mesh_rel,
                pose: pose
                    .local_axis_angles
                    .iter()
                    .map(|v| v.to_array())
                    .collect(),
                root_translation_m: pose.root_translation.to_array(),
            });
        self.manifest.frame_count += 1;
        Ok(())
    }

    /// Writes `sequence.json` (whole or not at all: a temporary file
    /// renamed over it) and returns its path.
    pub fn finish(self) -> Result<PathBuf, DataError> {
        let path = self.dir.join("sequence.json");
        self.manifest.write(&path)?;
        Ok(path)
    }
}

/// The file name of a sequence's manifest inside its folder.
pub const MANIFEST_FILE: &str = "sequence.json";
