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

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unif_core::Skeleton;

use crate::error::DataError;
use crate::manifest::{ClipRole, Manifest};
use crate::rng::mix_seed;
use crate::sequence::{MANIFEST_FILE, SequenceWriter};
use crate::splits::SplitConfig;
pub use body::{Bottom, Outfit, Top};
pub use motion::Motion;
pub use scan::ScanConfig;

/// Most frames of one synthetic clip.
pub const MAX_CLIP_FRAMES: usize = 100_000;
/// Most frames of a whole synthetic sequence.
pub const MAX_SYNTH_FRAMES: usize = 1_000_000;

/// Bump when the generator's output changes, so cached demos are rebuilt.
pub const GENERATOR_VERSION: u32 = 1;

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
                "the clips have {total} frames in all, more than the limit of {MAX_SYNTH_FRAMES}"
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
    /// clips (walk, arm raise + squat) and one extrapolation clip, 32 frames.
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

/// Generates the sequence into `dir` and returns the manifest path.
pub fn generate_sequence(cfg: &GeneratorConfig, dir: &Path) -> Result<PathBuf, DataError> {
    cfg.validate()?;
    let skeleton = Skeleton::smpl_mean();
    let avatar = body::build_rest_avatar(&skeleton, cfg.outfit.clone(), cfg.mesh_cell_m);
    let mut writer = SequenceWriter::new(dir, &cfg.name, &skeleton)?;
    writer.set_split(cfg.split.clone());
    let mut frame_index = 0u64;
    for clip in &cfg.clips {
        let role = clip.role.unwrap_or(if clip.motion.is_extreme() {
            ClipRole::Extrapolation
        } else {
            ClipRole::Train
        });
        writer.begin_clip(clip.motion.name(), Some(role));
        for f in 0..clip.frames {
            let t = clip.cycles * f as f32 / clip.frames as f32;
            let pose = motion::pose_at(clip.motion, t, clip.amplitude);
            let gt = animate::pose_avatar(&skeleton, &avatar, &pose);
            let scan = scan::simulate_scan(&gt, &cfg.scan, mix_seed(cfg.seed, frame_index));
            let name = format!("{}_{f:04}", clip.motion.name());
            writer.add_frame(&name, &scan, &pose, cfg.ground_truth_meshes.then_some(&gt))?;
            frame_index += 1;
        }
    }
    let manifest = writer.finish()?;
    let stamp = Stamp {
        generator_version: GENERATOR_VERSION,
        config: cfg.clone(),
    };
    let stamp_path = dir.join(STAMP_FILE);
    let text = serde_json::to_string_pretty(&stamp)
        .map_err(|e| DataError::invalid(&stamp_path, e.to_string()))?;
    std::fs::write(&stamp_path, text).map_err(|e| DataError::io(&stamp_path, e))?;
    Ok(manifest)
}

const STAMP_FILE: &str = "generator.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Stamp {
    generator_version: u32,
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
    if stamp.generator_version != GENERATOR_VERSION || &stamp.config != cfg {
        return false;
    }
    let Ok(m) = Manifest::read(&dir.join(MANIFEST_FILE)) else {
        return false;
    };
    m.clips.iter().flat_map(|c| &c.frames).all(|f| {
        dir.join(&f.scan).is_file() && f.mesh.as_ref().is_none_or(|p| dir.join(p).is_file())
    })
}

/// Writes the sequence of `cfg` into `dir` unless a valid one is already
/// there; returns the manifest path. Safe against concurrent callers: the
/// sequence is generated in a temporary sibling folder and renamed.
pub fn ensure_generated(dir: &Path, cfg: &GeneratorConfig) -> Result<PathBuf, DataError> {
    if is_valid_generated(dir, cfg) {
        return Ok(dir.join(MANIFEST_FILE));
    }
    let parent = dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
    let tmp = parent.join(format!(
        ".{}.tmp-{}-{:?}",
        dir.file_name().and_then(|n| n.to_str()).unwrap_or("seq"),
        std::process::id(),
        std::thread::current().id()
    ));
    let _ = std::fs::remove_dir_all(&tmp);
    generate_sequence(cfg, &tmp)?;
    if dir.exists() {
        if is_valid_generated(dir, cfg) {
            // Another process finished first.
            let _ = std::fs::remove_dir_all(&tmp);
            return Ok(dir.join(MANIFEST_FILE));
        }
        std::fs::remove_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    match std::fs::rename(&tmp, dir) {
        Ok(()) => {}
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            if !is_valid_generated(dir, cfg) {
                return Err(DataError::io(dir, e));
            }
        }
    }
    Ok(dir.join(MANIFEST_FILE))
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
