//! A synthetic clothed human, deterministic from a seed: the body, clothing
//! and skinning of [`body`], the motions of [`motion`], posing with folds in
//! [`animate`], scans from virtual viewpoints in [`scan`]; written as a
//! sequence in the manifest format with ground-truth meshes beside the scans.
//!
//! The embedded default ([`demo_sequence_dir`]) is generated on first use
//! (a few seconds) into a cache folder and reused while its stamp matches.

pub mod animate;
pub mod body;
pub mod mesher;
pub mod motion;
pub mod preview;
pub mod raster;
pub mod scan;
pub mod sdf;

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unif_core::Skeleton;

use crate::error::DataError;
use crate::input::limits::MAX_DOCUMENT_BYTES;
use crate::manifest::{ClipRole, Manifest};
use crate::output::{atomic_write, remove_file_if_present};
use crate::rng::mix_seed;
use crate::sequence::{MANIFEST_FILE, SequenceWriter};
use crate::splits::SplitConfig;
pub use body::{Bottom, Outfit, Top};
pub use motion::Motion;
pub use scan::ScanConfig;

/// Most frames of one synthetic clip.
pub const MAX_CLIP_FRAMES: usize = 100_000;
/// Bytes one frame may take in the manifest (pretty JSON: its name, file
/// names, 24 joint rotations and the root translation, at the widest
/// floats and names the generator writes, in a clip of its own), with
/// margin: the widest comes to about 3.4 KB, a typical one 2.4 KB (checked
/// by a test).
pub const MANIFEST_BYTES_PER_FRAME: u64 = 4096;
/// Most frames of a whole synthetic sequence: as many as its manifest can
/// list within the readers' document limit
/// ([`MAX_DOCUMENT_BYTES`] / [`MANIFEST_BYTES_PER_FRAME`] = 16 384), so
/// every sequence that validates can be loaded.
pub const MAX_SYNTH_FRAMES: usize = (MAX_DOCUMENT_BYTES / MANIFEST_BYTES_PER_FRAME) as usize;

/// Bump when the generator's output changes, so cached demos are rebuilt.
/// 2: quads wound from the sign change (consistently oriented meshes, so
/// other normals, folds and scans); repeated motions get their own clip
/// and file names.
pub const GENERATOR_VERSION: u32 = 2;

/// One clip: a motion sampled at `frames` frames over `cycles` cycles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipSpec {
    /// The motion played.
    pub motion: Motion,
    /// Number of frames sampled over the clip.
    pub frames: usize,
    /// Motion cycles over the clip (default 1).
    #[serde(default = "one")]
    pub cycles: f32,
    /// Scale of the motion's joint angles (1 = nominal range; default 1).
    #[serde(default = "one")]
    pub amplitude: f32,
    /// Train or extrapolation; default: extrapolation for the extreme
    /// motions, train for the others.
    #[serde(default)]
    pub role: Option<ClipRole>,
}

fn one() -> f32 {
    1.0
}

/// Everything that determines a synthetic sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorConfig {
    /// Sequence name (written to the manifest).
    pub name: String,
    /// Seed of the scan simulation (mixed with each frame index).
    pub seed: u64,
    /// The subject's clothing.
    pub outfit: Outfit,
    /// Surface-nets cell of the rest mesh, metres.
    pub mesh_cell_m: f32,
    /// How the scans are simulated.
    pub scan: ScanConfig,
    /// The clips, in order.
    pub clips: Vec<ClipSpec>,
    /// Split written into the manifest.
    #[serde(default)]
    pub split: SplitConfig,
    /// Write ground-truth meshes beside the scans.
    #[serde(default = "yes")]
    pub ground_truth_meshes: bool,
}

fn yes() -> bool {
    true
}

impl GeneratorConfig {
    /// Checks every option: finite, in range, limits of
    /// `docs/limits.md`; the error names the key.
    pub fn validate(&self) -> Result<(), DataError> {
        let bad = |m: String| Err(DataError::Config(m));
        if self.clips.is_empty() {
            return bad("clips: give at least one clip".into());
        }
        let mut total = 0usize;
        for (i, c) in self.clips.iter().enumerate() {
            if c.frames == 0 || c.frames > MAX_CLIP_FRAMES {
                return bad(format!(
                    "clips[{i}].frames = {} must be in 1..={MAX_CLIP_FRAMES}",
                    c.frames
                ));
            }
            total += c.frames;
            for (key, v, lo, hi) in [
                ("cycles", c.cycles, 0.0, 1000.0),
                ("amplitude", c.amplitude, 0.0, 10.0),
            ] {
                if !(v.is_finite() && v > lo && v <= hi) {
                    return bad(format!(
                        "clips[{i}].{key} = {v} must be finite and in ({lo}, {hi}]"
                    ));
                }
            }
        }
        if total > MAX_SYNTH_FRAMES {
            return bad(format!(
                "the clips have {total} frames in all, more than the limit of {MAX_SYNTH_FRAMES} \
                 (the manifest of more would exceed the {} MiB document limit; see docs/limits.md)",
                MAX_DOCUMENT_BYTES >> 20
            ));
        }
        let max = body::MAX_LOOSENESS_M;
        for (key, v) in [
            ("shirt_looseness_m", self.outfit.shirt_looseness_m),
            ("trouser_looseness_m", self.outfit.trouser_looseness_m),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return bad(format!(
                    "outfit.{key} = {v} must be finite and between 0 and {max} metres"
                ));
            }
        }
        if !(self.mesh_cell_m >= 0.003 && self.mesh_cell_m <= 0.05) {
            return bad(format!(
                "mesh_cell_m = {} must be between 0.003 and 0.05 metres",
                self.mesh_cell_m
            ));
        }
        self.scan
            .validate()
            .map_err(|m| DataError::Config(format!("scan.{m}")))?;
        self.split
            .validate()
            .map_err(|m| DataError::Config(format!("split: {m}")))
    }

    /// The small embedded default: long sleeves and trousers, two training
    /// clips (walk, squat) and one extrapolation clip (arms overhead), 32
    /// frames.
    pub fn demo() -> Self {
        Self {
            name: "synthetic-demo".into(),
            seed: 7,
            outfit: Outfit::default(),
            mesh_cell_m: 0.011,
            scan: ScanConfig {
                resolution: 200,
                points: 5000,
                holes: 2,
                ..ScanConfig::default()
            },
            clips: vec![
                ClipSpec {
                    motion: Motion::Walk,
                    frames: 12,
                    cycles: 1.0,
                    amplitude: 1.0,
                    role: None,
                },
                ClipSpec {
                    motion: Motion::Squat,
                    frames: 12,
                    cycles: 1.0,
                    amplitude: 0.8,
                    role: None,
                },
                ClipSpec {
                    motion: Motion::ArmsOverheadExtreme,
                    frames: 8,
                    cycles: 1.0,
                    amplitude: 1.0,
                    role: None,
                },
            ],
            split: SplitConfig {
                stride: 2,
                interpolation_offset: 1,
                ..SplitConfig::default()
            },
            ground_truth_meshes: true,
        }
    }

    /// Full-size benchmark subject: `long` = long sleeves + trousers, else
    /// short sleeves + skirt. Six training clips and three extrapolation
    /// clips; paper split (stride 10).
    pub fn benchmark(long: bool) -> Self {
        let c = |motion, frames, cycles, amplitude| ClipSpec {
            motion,
            frames,
            cycles,
            amplitude,
            role: None,
        };
        Self {
            name: if long {
                "synthetic-long-sleeves-trousers"
            } else {
                "synthetic-short-sleeves-skirt"
            }
            .into(),
            seed: if long { 11 } else { 12 },
            outfit: Outfit {
                top: if long {
                    Top::LongSleeves
                } else {
                    Top::ShortSleeves
                },
                bottom: if long {
                    Bottom::Trousers
                } else {
                    Bottom::Skirt
                },
                ..Outfit::default()
            },
            mesh_cell_m: 0.006,
            scan: ScanConfig::default(),
            clips: vec![
                c(Motion::Walk, 60, 2.0, 1.0),
                c(Motion::ArmRaise, 50, 2.0, 1.0),
                c(Motion::Squat, 50, 2.0, 1.0),
                c(Motion::TorsoTwist, 50, 2.0, 1.0),
                c(Motion::Kick, 40, 2.0, 1.0),
                c(Motion::Wave, 40, 2.0, 1.0),
                c(Motion::ArmsOverheadExtreme, 30, 1.0, 1.0),
                c(Motion::HighKickExtreme, 30, 1.0, 1.0),
                c(Motion::LungeExtreme, 30, 1.0, 1.0),
            ],
            split: SplitConfig {
                extrapolation_stride: 3,
                ..SplitConfig::default()
            },
            ground_truth_meshes: true,
        }
    }
}

/// The clips' names in the manifest, which are also their frames' file
/// names (`<clip>_<frame:04>`): the motion's name; a motion's second and
/// later clips add `_2`, `_3`, … (skipping names already taken), so every
/// clip and every frame file has its own name, and configs whose clips
/// play distinct motions keep the plain motion names.
pub fn clip_names(clips: &[ClipSpec]) -> Vec<String> {
    let mut taken: HashSet<String> = clips.iter().map(|c| c.motion.name().to_string()).collect();
    let mut seen: HashSet<&str> = HashSet::new();
    clips
        .iter()
        .map(|c| {
            let base = c.motion.name();
            if seen.insert(base) {
                return base.to_string();
            }
            (2usize..)
                .map(|k| format!("{base}_{k}"))
                .find(|n| taken.insert(n.clone()))
                .expect("some suffix is free")
        })
        .collect()
}

/// Generates the sequence into `dir` and returns the manifest path.
///
/// `dir` is created if missing; a non-folder there, or a folder that is
/// not empty and was not made by this generator (no `generator.json`: a
/// user's sequence, say), is refused before any work. Before the first frame is written an old `sequence.json` is
/// removed and `generator.json` is replaced by a stamp marked incomplete
/// (the folder stays the generator's, so [`ensure_generated`] may replace
/// it, but no run reads it as valid); the manifest and the complete stamp
/// are written at the end (each to a temporary file, then renamed; the
/// stamp last), so an interrupted run leaves nothing describing its frames.
pub fn generate_sequence(cfg: &GeneratorConfig, dir: &Path) -> Result<PathBuf, DataError> {
    cfg.validate()?;
    // A non-folder, or a user's sequence (or anything else), is left alone.
    check_replaceable(dir)?;
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let manifest_path = dir.join(MANIFEST_FILE);
    let stamp_path = dir.join(STAMP_FILE);
    let write_stamp = |complete: bool| {
        let stamp = Stamp {
            generator_version: GENERATOR_VERSION,
            complete,
            config: cfg.clone(),
        };
        let text = serde_json::to_string_pretty(&stamp)
            .map_err(|e| DataError::invalid(&stamp_path, e.to_string()))?;
        atomic_write(&stamp_path, |w| w.write_all(text.as_bytes()))
            .map_err(|e| DataError::io(&stamp_path, e))
    };
    write_stamp(false)?;
    remove_file_if_present(&manifest_path).map_err(|e| DataError::io(&manifest_path, e))?;
    let skeleton = Skeleton::smpl_mean();
    let avatar = body::build_rest_avatar(&skeleton, cfg.outfit.clone(), cfg.mesh_cell_m);
    let mut writer = SequenceWriter::new(dir, &cfg.name, &skeleton)?;
    writer.set_split(cfg.split.clone());
    let mut frame_index = 0u64;
    for (clip, clip_name) in cfg.clips.iter().zip(clip_names(&cfg.clips)) {
        let role = clip.role.unwrap_or(if clip.motion.is_extreme() {
            ClipRole::Extrapolation
        } else {
            ClipRole::Train
        });
        writer.begin_clip(&clip_name, Some(role));
        for f in 0..clip.frames {
            let t = clip.cycles * f as f32 / clip.frames as f32;
            let pose = motion::pose_at(clip.motion, t, clip.amplitude);
            let gt = animate::pose_avatar(&skeleton, &avatar, &pose);
            let scan = scan::simulate_scan(&gt, &cfg.scan, mix_seed(cfg.seed, frame_index));
            let name = format!("{clip_name}_{f:04}");
            if scan.positions.is_empty() {
                return Err(DataError::invalid(
                    dir,
                    format!(
                        "frame '{name}' (frame {f} of clip '{clip_name}'): the simulated scan \
                         has no points (every surface seen more obliquely than \
                         scan.min_view_cosine = {}, or removed by the holes); lower \
                         scan.min_view_cosine, scan.holes or scan.hole_radius_m",
                        cfg.scan.min_view_cosine
                    ),
                ));
            }
            writer.add_frame(&name, &scan, &pose, cfg.ground_truth_meshes.then_some(&gt))?;
            frame_index += 1;
        }
    }
    // The manifest (written whole or not at all), then the stamp.
    writer.finish()?;
    write_stamp(true)?;
    Ok(manifest_path)
}

const STAMP_FILE: &str = "generator.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Stamp {
    generator_version: u32,
    /// False while a run is writing the folder (or after one failed).
    complete: bool,
    config: GeneratorConfig,
}

/// True when `dir` holds a complete sequence made by this generator version
/// from exactly `cfg` (manifest readable, every referenced file present).
pub fn is_valid_generated(dir: &Path, cfg: &GeneratorConfig) -> bool {
    let Ok(text) = crate::input::read_text(
        &dir.join(STAMP_FILE),
        crate::input::limits::MAX_DOCUMENT_BYTES,
        "generator stamp",
    ) else {
        return false;
    };
    let Ok(stamp) = serde_json::from_str::<Stamp>(&text) else {
        return false;
    };
    if stamp.generator_version != GENERATOR_VERSION || !stamp.complete || &stamp.config != cfg {
        return false;
    }
    let Ok(m) = Manifest::read(&dir.join(MANIFEST_FILE)) else {
        return false;
    };
    m.clips.iter().flat_map(|c| &c.frames).all(|f| {
        dir.join(&f.scan).is_file() && f.mesh.as_ref().is_none_or(|p| dir.join(p).is_file())
    })
}

/// Refuses to let [`ensure_generated`] replace `dir` unless it is missing,
/// an empty folder, or a folder this generator made (it holds a
/// `generator.json` stamp): anything else may be a user's data.
fn check_replaceable(dir: &Path) -> Result<(), DataError> {
    if std::fs::symlink_metadata(dir).is_err() {
        return Ok(()); // nothing there (a dangling link is not a folder, below)
    }
    if !dir.is_dir() {
        return Err(DataError::invalid(
            dir,
            "is not a folder, so no generated sequence can be written there (left as it is)",
        ));
    }
    let mut entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    if entries.next().is_none() || dir.join(STAMP_FILE).is_file() {
        return Ok(());
    }
    Err(DataError::invalid(
        dir,
        format!(
            "the folder is not empty and was not made by the synthetic generator (it has no \
             {STAMP_FILE}), so it is left as it is instead of being replaced by a generated \
             sequence; give an empty or new folder (for the demo: another UNIF_DEMO_DIR)"
        ),
    ))
}

/// Writes the sequence of `cfg` into `dir` unless a valid one is already
/// there; returns the manifest path. Safe against concurrent callers
/// (threads or processes): one at a time generates, holding an exclusive
/// lock on `.<name>.lock` beside `dir` (the file stays; removing a lock
/// file others wait on would let two hold it), into a temporary sibling
/// folder renamed into place; the others wait and find its sequence.
/// Temporary folders that killed runs left beside `dir` are removed under
/// the lock.
///
/// An existing `dir` that does not hold a valid sequence of `cfg` is
/// replaced only when it is empty or this generator made it (it holds a
/// `generator.json`); anything else is an error naming the folder, found
/// before anything is generated.
pub fn ensure_generated(dir: &Path, cfg: &GeneratorConfig) -> Result<PathBuf, DataError> {
    if is_valid_generated(dir, cfg) {
        return Ok(dir.join(MANIFEST_FILE));
    }
    // Checked under the lock only: outside it, another caller may be
    // halfway through removing an old sequence.
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("seq")
        .to_owned();
    let _lock = lock_beside(parent, &name)?;
    // Under the lock: another caller may have finished meanwhile.
    if is_valid_generated(dir, cfg) {
        return Ok(dir.join(MANIFEST_FILE));
    }
    check_replaceable(dir)?;
    remove_stale_temporaries(parent, &name)?;
    let mut tmp = TempFolder(parent.join(format!("{}{}", temp_prefix(&name), std::process::id())));
    generate_sequence(cfg, &tmp.0)?;
    // Files someone put there while this one generated are not replaced.
    check_replaceable(dir)?;
    if std::fs::symlink_metadata(dir).is_ok() {
        std::fs::remove_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::rename(&tmp.0, dir).map_err(|e| DataError::io(dir, e))?;
    tmp.0 = PathBuf::new(); // renamed into place: nothing to remove
    Ok(dir.join(MANIFEST_FILE))
}

/// `.<name>.tmp-`: the start of the temporary folders [`ensure_generated`]
/// generates `name` in (the process id follows).
fn temp_prefix(name: &str) -> String {
    format!(".{name}.tmp-")
}

/// The exclusive lock [`ensure_generated`] holds on `parent/.<name>.lock`
/// while it replaces `parent/name` (released when the file closes; none
/// where the file system has no locks).
fn lock_beside(parent: &Path, name: &str) -> Result<std::fs::File, DataError> {
    let path = parent.join(format!(".{name}.lock"));
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| DataError::io(&path, e))?;
    match file.lock() {
        // A file system without locks: generate unlocked, as before locks.
        Err(e) if e.kind() != std::io::ErrorKind::Unsupported => Err(DataError::io(&path, e)),
        _ => Ok(file),
    }
}

/// Removes `parent`'s `.<name>.tmp-*` folders: with the lock held no other
/// caller is writing one, so they are what interrupted runs left.
fn remove_stale_temporaries(parent: &Path, name: &str) -> Result<(), DataError> {
    let prefix = temp_prefix(name);
    for entry in std::fs::read_dir(parent).map_err(|e| DataError::io(parent, e))? {
        let entry = entry.map_err(|e| DataError::io(parent, e))?;
        if entry
            .file_name()
            .to_str()
            .is_some_and(|n| n.starts_with(&prefix))
        {
            let path = entry.path();
            let removed = if entry.file_type().is_ok_and(|t| t.is_dir()) {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            removed.map_err(|e| DataError::io(&path, e))?;
        }
    }
    Ok(())
}

/// A folder removed when dropped (an error or a panic on the way); an
/// empty path once it has been renamed into place.
struct TempFolder(PathBuf);

impl Drop for TempFolder {
    fn drop(&mut self) {
        if !self.0.as_os_str().is_empty() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Writes (or reuses) the embedded demo sequence in `dir`; returns the
/// manifest path.
pub fn ensure_demo_sequence(dir: &Path) -> Result<PathBuf, DataError> {
    ensure_generated(dir, &GeneratorConfig::demo())
}

/// The demo sequence's folder, generated on first use: `$UNIF_DEMO_DIR` if
/// set, else `$XDG_CACHE_HOME/unif/demo-v<version>` or
/// `~/.cache/unif/demo-v<version>`, else the system temp dir. Returns the
/// folder (its manifest is `sequence.json` inside).
pub fn demo_sequence_dir() -> Result<PathBuf, DataError> {
    let dir = match std::env::var_os("UNIF_DEMO_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let base = std::env::var_os("XDG_CACHE_HOME")
                .map(PathBuf::from)
                .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
                .unwrap_or_else(std::env::temp_dir);
            base.join("unif").join(format!("demo-v{GENERATOR_VERSION}"))
        }
    };
    ensure_demo_sequence(&dir)?;
    Ok(dir)
}

/// The demo sequence's manifest path (see [`demo_sequence_dir`]).
pub fn demo_manifest() -> Result<PathBuf, DataError> {
    Ok(demo_sequence_dir()?.join(MANIFEST_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::{
        ClipEntry, FrameEntry, MANIFEST_FORMAT, MANIFEST_VERSION, SkeletonEntry, Units,
    };
    use crate::{test_dir, test_entries};
    use unif_core::Pose;

    /// A few coarse frames: fast to generate.
    fn tiny(name: &str, clips: Vec<ClipSpec>) -> GeneratorConfig {
        GeneratorConfig {
            name: name.into(),
            seed: 3,
            outfit: Outfit::default(),
            mesh_cell_m: 0.03,
            scan: ScanConfig {
                resolution: 64,
                points: 400,
                holes: 0,
                ..ScanConfig::default()
            },
            clips,
            split: SplitConfig::default(),
            ground_truth_meshes: true,
        }
    }

    fn clip(motion: Motion, frames: usize, amplitude: f32, role: Option<ClipRole>) -> ClipSpec {
        ClipSpec {
            motion,
            frames,
            cycles: 1.0,
            amplitude,
            role,
        }
    }

    #[test]
    fn clip_names_are_the_motions_and_unique() {
        for cfg in [
            GeneratorConfig::demo(),
            GeneratorConfig::benchmark(true),
            GeneratorConfig::benchmark(false),
        ] {
            let plain: Vec<&str> = cfg.clips.iter().map(|c| c.motion.name()).collect();
            assert_eq!(clip_names(&cfg.clips), plain);
        }
        let clips = [
            clip(Motion::Walk, 1, 1.0, None),
            clip(Motion::Squat, 1, 1.0, None),
            clip(Motion::Walk, 1, 0.5, None),
            clip(Motion::Walk, 1, 1.5, None),
            clip(Motion::Squat, 1, 0.5, None),
        ];
        assert_eq!(
            clip_names(&clips),
            ["walk", "squat", "walk_2", "walk_3", "squat_2"]
        );
    }

    /// Two clips of the same motion (a training walk and an extrapolation
    /// walk of another amplitude) used to write the same `walk_<f>` files:
    /// the second clip's scans and meshes replaced the first's, and the
    /// manifest pointed both clips at them.
    #[test]
    fn repeated_motions_get_their_own_files_and_meshes_match_their_poses() {
        let dir = test_dir("synth-repeat").join("seq");
        let cfg = tiny(
            "repeat",
            vec![
                clip(Motion::Walk, 3, 1.0, None),
                clip(Motion::Walk, 3, 0.4, Some(ClipRole::Extrapolation)),
            ],
        );
        let manifest = generate_sequence(&cfg, &dir).unwrap();
        let m = Manifest::read(&manifest).unwrap();
        let frames: Vec<&FrameEntry> = m.clips.iter().flat_map(|c| &c.frames).collect();
        assert_eq!(frames.len(), 6);
        // Each frame's ground truth is its own pose's mesh.
        let skeleton = Skeleton::smpl_mean();
        let avatar = body::build_rest_avatar(&skeleton, cfg.outfit.clone(), cfg.mesh_cell_m);
        for f in &frames {
            let pose = Pose {
                local_axis_angles: f.pose.iter().map(|a| glam::Vec3::from_array(*a)).collect(),
                root_translation: glam::Vec3::from_array(f.root_translation_m),
            };
            let want = animate::pose_avatar(&skeleton, &avatar, &pose);
            let got = crate::ply::read_ply(&dir.join(f.mesh.as_ref().unwrap())).unwrap();
            assert_eq!(got.positions.len(), want.positions.len(), "{}", f.name);
            let worst = got
                .positions
                .iter()
                .zip(&want.positions)
                .map(|(a, b)| (*a - *b).length())
                .fold(0.0f32, f32::max);
            assert!(
                worst < 1e-6,
                "{}: the mesh is {worst} m off its pose",
                f.name
            );
        }
        let clip_names: Vec<&str> = m.clips.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(clip_names, ["walk", "walk_2"]);
        for key in [
            |f: &FrameEntry| f.name.clone(),
            |f: &FrameEntry| f.scan.clone(),
            |f: &FrameEntry| f.mesh.clone().unwrap(),
        ] {
            let distinct: HashSet<String> = frames.iter().map(|f| key(f)).collect();
            assert_eq!(distinct.len(), frames.len());
        }
        assert_eq!(test_entries(&dir.join("scans")).len(), 6);
        assert_eq!(test_entries(&dir.join("meshes")).len(), 6);
        // The two walks really differ (else the test shows nothing).
        let mut differ = 0;
        for (a, b) in m.clips[0].frames.iter().zip(&m.clips[1].frames) {
            differ += usize::from(a.pose != b.pose);
        }
        assert!(differ >= 2, "{differ}");
        crate::load_sequence(&manifest).unwrap();
    }

    /// A generate run into an existing sequence that fails (or is
    /// interrupted) part-way used to leave the old manifest and stamp in
    /// place, describing partly-new scans, and `is_valid_generated` said
    /// it was valid. The stamp stays, marked incomplete, so that the
    /// folder is still the generator's to replace.
    #[test]
    fn a_failed_regeneration_leaves_no_manifest_or_complete_stamp() {
        let dir = test_dir("synth-rerun").join("seq");
        let old = tiny("rerun", vec![clip(Motion::Walk, 2, 1.0, None)]);
        generate_sequence(&old, &dir).unwrap();
        assert!(is_valid_generated(&dir, &old));
        // Written through temporary files: none is left.
        assert_eq!(
            test_entries(&dir),
            ["generator.json", "meshes", "scans", "sequence.json"]
        );
        // The new run rewrites walk_0000 and walk_0001, then cannot write
        // its fourth scan.
        let mut new = old.clone();
        new.seed = 4;
        new.clips.push(clip(Motion::Squat, 2, 1.0, None));
        std::fs::create_dir_all(dir.join("scans/squat_0001.ply")).unwrap();
        let e = generate_sequence(&new, &dir).unwrap_err();
        assert!(e.to_string().contains("squat_0001.ply"), "{e}");
        assert!(!is_valid_generated(&dir, &old));
        assert!(!is_valid_generated(&dir, &new));
        assert!(!dir.join(MANIFEST_FILE).exists());
        let stamp: Stamp =
            serde_json::from_str(&std::fs::read_to_string(dir.join(STAMP_FILE)).unwrap()).unwrap();
        assert!(!stamp.complete);
        // ensure_generated may still replace the half-written folder.
        assert!(check_replaceable(&dir).is_ok());
        // A complete run makes it valid again.
        std::fs::remove_dir(dir.join("scans/squat_0001.ply")).unwrap();
        generate_sequence(&new, &dir).unwrap();
        assert!(is_valid_generated(&dir, &new));
    }

    /// `ensure_generated` used to `remove_dir_all` any folder that was not
    /// a valid demo, such as a user's folder given as UNIF_DEMO_DIR.
    #[test]
    fn ensure_generated_replaces_only_its_own_folders() {
        let root = test_dir("synth-ensure");
        let cfg = tiny("ensure", vec![clip(Motion::Walk, 1, 1.0, None)]);
        // Someone's data.
        let theirs = root.join("theirs");
        std::fs::create_dir_all(theirs.join("scans")).unwrap();
        std::fs::write(theirs.join("notes.txt"), "keep me").unwrap();
        let e = ensure_generated(&theirs, &cfg).unwrap_err().to_string();
        assert!(e.starts_with(&theirs.display().to_string()), "{e}");
        assert!(e.contains("not made by the synthetic generator"), "{e}");
        assert!(e.contains("generator.json"), "{e}");
        assert_eq!(
            std::fs::read_to_string(theirs.join("notes.txt")).unwrap(),
            "keep me"
        );
        assert!(theirs.join("scans").is_dir());
        // A file where the folder should be.
        let file = root.join("file");
        std::fs::write(&file, "x").unwrap();
        let e = ensure_generated(&file, &cfg).unwrap_err().to_string();
        assert!(e.contains("is not a folder"), "{e}");
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
        // An empty folder is filled, a missing one made.
        let empty = root.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        for d in [&empty, &root.join("missing")] {
            ensure_generated(d, &cfg).unwrap();
            assert!(is_valid_generated(d, &cfg));
        }
        // One this generator made for another config is replaced.
        let other = tiny("ensure-other", vec![clip(Motion::Squat, 1, 1.0, None)]);
        let ours = root.join("empty");
        ensure_generated(&ours, &other).unwrap();
        assert!(is_valid_generated(&ours, &other));
        assert!(!ours.join("scans/walk_0000.ply").exists());
        // So is a damaged one (stamp kept, a scan lost).
        std::fs::remove_file(ours.join("scans/squat_0000.ply")).unwrap();
        ensure_generated(&ours, &other).unwrap();
        assert!(is_valid_generated(&ours, &other));
    }

    /// `unif-synth generate --out` into a folder holding someone's own
    /// sequence replaced its manifest and scans.
    #[test]
    fn generation_leaves_a_folder_it_did_not_make() {
        let dir = test_dir("synth-theirs");
        std::fs::create_dir_all(dir.join("scans")).unwrap();
        std::fs::write(dir.join(MANIFEST_FILE), "{\"theirs\": true}").unwrap();
        let cfg = tiny("theirs", vec![clip(Motion::Walk, 1, 1.0, None)]);
        let e = generate_sequence(&cfg, &dir).unwrap_err().to_string();
        assert!(e.contains("not made by the synthetic generator"), "{e}");
        assert_eq!(
            std::fs::read_to_string(dir.join(MANIFEST_FILE)).unwrap(),
            "{\"theirs\": true}"
        );
        assert_eq!(test_entries(&dir), ["scans", MANIFEST_FILE]);
        assert!(test_entries(&dir.join("scans")).is_empty());
    }

    /// Callers racing on one folder that holds another config's sequence
    /// (tests and runs sharing the demo cache): each used to generate into
    /// its own temporary folder, then remove and rename over the others',
    /// so one could find the folder half removed (its stamp gone, not yet
    /// empty) and refuse it as a user's, or remove the one another had
    /// just put there. Now one generates under the lock and the others
    /// find its sequence; nothing temporary is left beside it.
    #[test]
    fn concurrent_callers_all_get_one_sequence() {
        let root = test_dir("synth-race");
        let dir = root.join("seq");
        let old = tiny("race-old", vec![clip(Motion::Squat, 1, 1.0, None)]);
        let cfg = tiny("race", vec![clip(Motion::Walk, 2, 1.0, None)]);
        // What a killed run (of this or the previous naming) left.
        for stale in [".seq.tmp-4000000", ".seq.tmp-4000001-ThreadId(7)"] {
            std::fs::create_dir_all(root.join(stale).join("scans")).unwrap();
        }
        for round in 0..3 {
            ensure_generated(&dir, &old).unwrap();
            let results: Vec<Result<PathBuf, DataError>> = std::thread::scope(|s| {
                let handles: Vec<_> = (0..6)
                    .map(|_| s.spawn(|| ensure_generated(&dir, &cfg)))
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            for r in &results {
                let m = r.as_ref().unwrap_or_else(|e| panic!("round {round}: {e}"));
                assert_eq!(m, &dir.join(MANIFEST_FILE));
            }
            assert!(is_valid_generated(&dir, &cfg), "round {round}");
            assert!(!dir.join("scans/squat_0000.ply").exists(), "round {round}");
            let left: Vec<String> = test_entries(&root)
                .into_iter()
                .filter(|n| n.contains(".tmp-"))
                .collect();
            assert!(left.is_empty(), "round {round}: {left:?}");
        }
        // A generation that fails leaves the sequence there and nothing
        // temporary.
        let mut bad = tiny("race-bad", vec![clip(Motion::Walk, 2, 1.0, None)]);
        bad.scan.min_view_cosine = 1.0;
        let e = ensure_generated(&dir, &bad).unwrap_err().to_string();
        assert!(e.contains("no points"), "{e}");
        assert!(is_valid_generated(&dir, &cfg));
        assert_eq!(test_entries(&root), [".seq.lock", "seq"]);
    }

    /// Validation allowed a million frames, but the loader refuses a
    /// manifest over the 64 MiB document limit (~2.4 KB a frame: over
    /// ~28 000 frames).
    #[test]
    fn frame_totals_whose_manifest_cannot_load_are_refused() {
        let mut cfg = GeneratorConfig::demo();
        cfg.clips = vec![clip(Motion::Walk, 10_000, 1.0, None); 3];
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("30000 frames in all"), "{e}");
        assert!(e.contains("64 MiB"), "{e}");
        let n = MAX_SYNTH_FRAMES;
        cfg.clips = vec![
            clip(Motion::Walk, MAX_CLIP_FRAMES.min(n / 2), 1.0, None),
            clip(Motion::Squat, n - MAX_CLIP_FRAMES.min(n / 2), 1.0, None),
        ];
        cfg.validate().unwrap();
        cfg.clips[1].frames += 1;
        assert!(cfg.validate().is_err());
    }

    /// The worst case of MAX_SYNTH_FRAMES: every frame in a clip of its
    /// own, the longest names, floats at their widest: the manifest still
    /// fits the readers' document limit, and one frame takes at most 85 %
    /// of MANIFEST_BYTES_PER_FRAME (about 3.4 KB).
    #[test]
    fn the_largest_manifest_fits_the_document_limit() {
        let skeleton = Skeleton::smpl_mean();
        // The widest f32 in JSON: negative, nine significant digits, a
        // two-digit negative exponent (15 characters).
        let width = |v: &f32| serde_json::to_string(v).unwrap().len();
        let wide = (0..20_000u32)
            .map(|i| f32::from_bits(0x8100_0000 + i * 7919))
            .max_by_key(width)
            .unwrap();
        assert_eq!(width(&wide), 15, "{wide}");
        let clip_name = format!("{}_{MAX_SYNTH_FRAMES}", Motion::ArmsOverheadExtreme.name());
        let frame_name = format!("{clip_name}_{}", MAX_CLIP_FRAMES - 1);
        let entry = ClipEntry {
            name: clip_name,
            role: Some(ClipRole::Extrapolation),
            frames: vec![FrameEntry {
                name: frame_name.clone(),
                scan: format!("scans/{frame_name}.ply"),
                mesh: Some(format!("meshes/{frame_name}.ply")),
                pose: vec![[wide; 3]; skeleton.len()],
                root_translation_m: [wide; 3],
            }],
        };
        let manifest = |clips: usize| Manifest {
            format: MANIFEST_FORMAT.into(),
            version: MANIFEST_VERSION,
            name: "x".repeat(256),
            units: Units::Metres,
            frame_count: clips,
            skeleton: SkeletonEntry {
                joint_names: skeleton.names().to_vec(),
                parents: skeleton.parents().to_vec(),
                rest_joints_m: vec![[wide; 3]; skeleton.len()],
            },
            split: Some(SplitConfig::default()),
            clips: vec![entry.clone(); clips],
        };
        let len = |n| serde_json::to_string_pretty(&manifest(n)).unwrap().len() as u64 + 1;
        let per_frame = len(2) - len(1);
        let rest = len(1) - per_frame;
        eprintln!("worst case: {per_frame} bytes a frame, {rest} bytes besides");
        assert!(
            per_frame * 20 <= MANIFEST_BYTES_PER_FRAME * 17,
            "{per_frame}"
        );
        assert!(rest + per_frame * MAX_SYNTH_FRAMES as u64 <= MAX_DOCUMENT_BYTES);
        // What the generator writes is well under it.
        let dir = test_dir("synth-manifest-size").join("seq");
        let cfg = tiny("size", vec![clip(Motion::Walk, 4, 1.0, None)]);
        let m = generate_sequence(&cfg, &dir).unwrap();
        let bytes = std::fs::metadata(m).unwrap().len();
        assert!(bytes < rest + 4 * per_frame, "{bytes}");
    }

    /// A scan that came out empty (every surface too oblique, or holes
    /// everywhere) was written, and the loader later failed with "the scan
    /// has no points".
    #[test]
    fn an_empty_scan_fails_generation_naming_the_frame() {
        let dir = test_dir("synth-empty").join("seq");
        let mut cfg = tiny("empty", vec![clip(Motion::Walk, 2, 1.0, None)]);
        cfg.scan.min_view_cosine = 1.0;
        cfg.validate().unwrap();
        let e = generate_sequence(&cfg, &dir).unwrap_err().to_string();
        assert!(e.contains("frame 'walk_0000'"), "{e}");
        assert!(e.contains("no points"), "{e}");
        assert!(e.contains("min_view_cosine"), "{e}");
        assert!(!dir.join(MANIFEST_FILE).exists());
    }

    /// Writing into something that is not a folder fails before the
    /// avatar is built.
    #[test]
    fn a_file_in_place_of_the_folder_is_refused_first() {
        let file = test_dir("synth-notdir").join("afile");
        std::fs::write(&file, "x").unwrap();
        let t = std::time::Instant::now();
        let e = generate_sequence(&GeneratorConfig::benchmark(true), &file)
            .unwrap_err()
            .to_string();
        assert!(e.contains("is not a folder"), "{e}");
        assert!(t.elapsed().as_secs_f32() < 2.0);
    }
}
