//! The training configuration (TOML). Unknown keys are rejected with the
//! key's name; relative paths are relative to the config file's folder.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unif_core::ModelOptions;
use unif_core::aps::WeightGradient;
use unif_core::init::SphereInit;
use unif_data::{SamplingConfig, SplitConfig};

use crate::losses::LossConfig;

/// Where the training scans come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DataConfig {
    /// The embedded synthetic default, generated deterministically on first
    /// use into `dir` (relative to the config file) or, without `dir`, into
    /// the user cache (`$UNIF_DEMO_DIR`, else `~/.cache/unif/demo-v<N>`).
    SyntheticDemo {
        /// Where to generate it (relative to the config file); `None`: the user cache.
        #[serde(default)]
        dir: Option<PathBuf>,
    },
    /// A sequence in the project's manifest format (`docs/data-format.md`).
    Sequence {
        /// The manifest JSON (relative to the config file).
        manifest: PathBuf,
    },
    /// CAPE raw scans of one subject (one clothing type: name its clips).
    Cape {
        /// The CAPE root (holding `raw_scans/` and `sequences/`).
        root: PathBuf,
        /// Subject folder name (e.g. `00032`).
        subject: String,
        /// Clip folder names of one clothing type; empty = every clip.
        #[serde(default)]
        clips: Vec<String>,
        /// User-converted SMPL model (`.npz`: v_template, shapedirs,
        /// J_regressor, kintree_table).
        smpl_model: PathBuf,
        /// The subject's betas (`.npy`, or `.npz` with `betas`).
        betas: PathBuf,
        /// Load every n-th frame of each clip (1 = all; the split strides too).
        #[serde(default = "one")]
        frame_stride: usize,
    },
    /// One ClothSeq sequence: registration file, scan folder, SMPL model.
    Clothseq {
        /// `smpl_registration.npz`: betas, per-frame thetas and translations.
        registration: PathBuf,
        /// Folder of the per-frame scans (`.ply`/`.obj`, sorted by name).
        scans: PathBuf,
        /// SMPL model `.npz`, for the rest joints.
        smpl_model: PathBuf,
    },
}

fn one() -> usize {
    1
}

impl DataConfig {
    /// Every path of the data source (files and folders it reads).
    fn paths_mut(&mut self) -> Vec<&mut PathBuf> {
        match self {
            DataConfig::SyntheticDemo { dir } => dir.iter_mut().collect(),
            DataConfig::Sequence { manifest } => vec![manifest],
            DataConfig::Cape {
                root,
                smpl_model,
                betas,
                ..
            } => vec![root, smpl_model, betas],
            DataConfig::Clothseq {
                registration,
                scans,
                smpl_model,
            } => vec![registration, scans, smpl_model],
        }
    }
}

/// Model shape and the options that change the function.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Hidden width of each part MLP (64 in the paper).
    pub width: usize,
    /// Length of the pose code z (4).
    pub latent: usize,
    /// Apply Adjacent Part Seaming (false: rigid parts). This and the next
    /// three keys are the model's own options ([`ModelOptions`], written
    /// into the exported `.unif`; [`ModelConfig::options`]), plain keys of
    /// `[model]` so that a bad value's error points at its line.
    pub aps: bool,
    /// Feed the pose condition z to the part networks.
    pub pose_condition: bool,
    /// Soft-union sharpness k, per metre.
    pub union_k: f32,
    /// Whether ∇ₓF includes ∂w/∂x inside APS (`exclude` = the authors' code).
    pub aps_weight_gradient: WeightGradient,
    /// One weight-normalisation gain per part per layer (authors' code).
    pub weight_norm: bool,
    /// `exact_radius` (default) or `authors` (bias −r, no surface at init).
    pub init: SphereInit,
    /// Radius of the initial spheres, metres.
    pub init_radius: f32,
    /// Each part network starts as g(s·x)/s with g the geometric init
    /// (`unif_core::init::geometric_init`): 1 is the paper's, whose zero sets
    /// start as blobs (radii spread over 0.2 m) under Softplus(100); 10
    /// brings them to ≈ 1–7 cm round shapes around the bone centres.
    pub init_input_scale: f32,
    /// Evaluate the part MLPs with the fused op (default; its CPU kernel on
    /// `cpu`, its CubeCL kernels on `wgpu`/`cuda`) instead of the composite
    /// of burn ops (the reference, any device).
    pub fused_mlp: bool,
    /// On `cpu`, evaluate APS (canonical points and their Jacobian) with the
    /// fused op (default; `crate::fused_aps`) instead of the composite of
    /// burn ops (the reference; always used on `wgpu`/`cuda`).
    pub fused_aps: bool,
    /// On `cpu` with `fused_mlp`, evaluate the soft union and the losses
    /// with the fused op (default; `crate::fused_losses`) instead of the
    /// composite of burn ops (the reference; always used on `wgpu`/`cuda`).
    pub fused_losses: bool,
    /// On `cpu` with `fused_mlp`, the fused kernel's backward skips a
    /// part's row whose output gradient is, in each of its four components,
    /// at most this fraction of that component's largest magnitude over
    /// the part's rows: a contribution below f32's rounding of the largest
    /// row's. The same fraction ε sets the forward's: at surface rows, whose
    /// ∂f/∂x̄ only the soft union reads (`recon_parts = union`), a part
    /// whose share of ∇F is at most ε of the nearest part's gets no reverse
    /// sweep (`fused_losses::UnionRows::negligible_share`). 0 skips exactly
    /// zero rows and exactly zero union weights only. Default 2⁻²⁴
    /// (`fused_kernel::NEGLIGIBLE_GRADIENT`); in [0, 1).
    pub fused_negligible_gradient: f32,
}

impl ModelConfig {
    /// The model's own options (`aps`, `pose_condition`, `union_k`,
    /// `aps_weight_gradient`), as the `.unif` file stores them.
    pub fn options(&self) -> ModelOptions {
        ModelOptions {
            aps: self.aps,
            pose_condition: self.pose_condition,
            union_k: self.union_k,
            aps_weight_gradient: self.aps_weight_gradient,
        }
    }
}

impl Default for ModelConfig {
    fn default() -> Self {
        let options = ModelOptions::default();
        Self {
            width: 64,
            latent: 4,
            aps: options.aps,
            pose_condition: options.pose_condition,
            union_k: options.union_k,
            aps_weight_gradient: options.aps_weight_gradient,
            weight_norm: true,
            init: SphereInit::ExactRadius,
            init_radius: 0.01,
            init_input_scale: 1.0,
            fused_mlp: true,
            fused_aps: true,
            fused_losses: true,
            fused_negligible_gradient: crate::fused_kernel::NEGLIGIBLE_GRADIENT,
        }
    }
}

/// How the learning rate falls after the warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// ×`lr_decay` at each of `lr_milestones` (the paper's).
    #[default]
    Step,
    /// Half a cosine from `lr` after the warm-up down to `lr_min` at the
    /// last epoch (`lr_milestones` and `lr_decay` unused).
    Cosine,
}

/// Optimisation schedule; `Default` is the paper's (no warm-up, no point
/// ramp, step decay).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleConfig {
    /// An epoch is one pass over the training frames.
    pub epochs: usize,
    /// Frames in one optimisation step (4 in the paper).
    pub frames_per_batch: usize,
    /// Peak learning rate of Adam.
    pub lr: f64,
    /// The learning rate is multiplied by this after each milestone epoch.
    pub lr_decay: f64,
    /// Epochs after which the step schedule multiplies by `lr_decay`.
    pub lr_milestones: Vec<usize>,
    /// `step` (the paper's) or `cosine`.
    pub lr_schedule: LrSchedule,
    /// Final learning rate of the cosine schedule.
    pub lr_min: f64,
    /// Epochs of linear warm-up from `lr / (warmup_epochs + 1)` to `lr`
    /// (0: none, the paper's).
    pub warmup_epochs: usize,
    /// Epochs over which the sampled point counts grow linearly from
    /// `point_ramp_start` × to 1 × the `[sampling]` counts (0: no ramp, the
    /// paper's): early steps are cheaper while the shape is coarse.
    pub point_ramp_epochs: usize,
    /// Share of the `[sampling]` counts at epoch 0 of the ramp, in (0, 1].
    pub point_ramp_start: f64,
    /// Adam's ε (PyTorch's 1e-8).
    pub adam_epsilon: f32,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            epochs: 5000,
            frames_per_batch: 4,
            lr: 1e-3,
            lr_decay: 0.3,
            lr_milestones: vec![1000, 2000, 3000],
            lr_schedule: LrSchedule::Step,
            lr_min: 1e-5,
            warmup_epochs: 0,
            point_ramp_epochs: 0,
            point_ramp_start: 1.0,
            adam_epsilon: 1e-8,
        }
    }
}

impl ScheduleConfig {
    /// Learning rate during `epoch` (0-based).
    pub fn lr_at(&self, epoch: usize) -> f64 {
        if epoch < self.warmup_epochs {
            return self.lr * (epoch + 1) as f64 / (self.warmup_epochs + 1) as f64;
        }
        match self.lr_schedule {
            LrSchedule::Step => {
                let passed = self.lr_milestones.iter().filter(|&&m| epoch >= m).count();
                self.lr * self.lr_decay.powi(passed as i32)
            }
            LrSchedule::Cosine => {
                let span = self.epochs.saturating_sub(self.warmup_epochs + 1).max(1);
                let t = ((epoch - self.warmup_epochs) as f64 / span as f64).min(1.0);
                self.lr_min
                    + 0.5 * (self.lr - self.lr_min) * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }

    /// The point counts sampled per frame during `epoch`: `base` scaled by
    /// the ramp (each count at least 1 where `base` has any).
    pub fn sampling_at(&self, base: &SamplingConfig, epoch: usize) -> SamplingConfig {
        if self.point_ramp_epochs == 0 || epoch >= self.point_ramp_epochs {
            return base.clone();
        }
        let t = epoch as f64 / self.point_ramp_epochs as f64;
        let share = self.point_ramp_start + (1.0 - self.point_ramp_start) * t;
        let scale = |n: usize| {
            if n == 0 {
                0
            } else {
                ((n as f64 * share).round() as usize).clamp(1, n)
            }
        };
        SamplingConfig {
            surface_points: scale(base.surface_points),
            near_points: scale(base.near_points),
            uniform_points: scale(base.uniform_points),
            ..base.clone()
        }
    }
}

/// Compute device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// burn's pure-Rust CPU backend (Flex).
    #[default]
    Cpu,
    /// wgpu (needs the `wgpu` cargo feature).
    Wgpu,
    /// CUDA (needs the `cuda` cargo feature).
    Cuda,
}

/// Output, seeds and checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Run name: names the model file in the run folder (a plain file name).
    pub name: String,
    /// Run folder (relative to the config file).
    pub out_dir: PathBuf,
    /// Seed of the point sampling, batching and initial weights.
    pub seed: u64,
    /// Write a checkpoint every this many epochs (and at the end).
    pub checkpoint_every: usize,
    /// Where the model trains.
    pub device: DeviceChoice,
    /// Use at most this many training frames (0: all), evenly spaced.
    pub max_train_frames: usize,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            name: "unif".into(),
            out_dir: PathBuf::from("../runs/unif"),
            seed: 0,
            checkpoint_every: 100,
            device: DeviceChoice::Cpu,
            max_train_frames: 0,
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Which frames to train on.
    pub data: DataConfig,
    /// Train/test split; `None`: the one the data suggests, else the paper's.
    #[serde(default)]
    pub split: Option<SplitConfig>,
    /// Training points per frame.
    #[serde(default)]
    pub sampling: SamplingConfig,
    /// The network and the model contract.
    #[serde(default)]
    pub model: ModelConfig,
    /// Loss weights.
    #[serde(default)]
    pub loss: LossConfig,
    /// Optimisation schedule.
    #[serde(default)]
    pub schedule: ScheduleConfig,
    /// Output, seeds and checkpoints.
    #[serde(default)]
    pub run: RunConfig,
}

/// Why a training config could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be opened or read.
    #[error("cannot read config {path}: {source}")]
    Io {
        /// The config file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file was rejected before parsing (too large, not UTF-8).
    #[error("config {path} cannot be read")]
    Read {
        /// The config file.
        path: PathBuf,
        /// The reader's error.
        #[source]
        source: unif_data::DataError,
    },
    /// The TOML does not parse into a config (unknown key, wrong type).
    #[error("config {path} is not valid")]
    Parse {
        /// The config file.
        path: PathBuf,
        /// The TOML error.
        #[source]
        source: toml::de::Error,
    },
    /// A setting out of range (names it).
    #[error("config {path}: {message}")]
    Invalid {
        /// The config file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The absolute folder of the config file `path` (symlinks resolved where
/// it exists), so that one config named by different paths (`a.toml`,
/// `./a.toml`, `../x/a.toml`) gives the same data paths, and a checkpoint
/// resumes whichever way the command names it.
fn config_folder(path: &Path) -> PathBuf {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    parent
        .canonicalize()
        .or_else(|_| std::path::absolute(parent))
        .unwrap_or_else(|_| parent.to_path_buf())
}

impl TrainConfig {
    /// Reads, parses and validates a config; relative paths become absolute
    /// (from the config file's folder).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = unif_data::input::read_text(
            path,
            unif_data::input::limits::MAX_DOCUMENT_BYTES,
            "training config",
        )
        .map_err(|e| match e {
            unif_data::DataError::Io { path, source } => ConfigError::Io { path, source },
            other => ConfigError::Read {
                path: path.to_path_buf(),
                source: other,
            },
        })?;
        let mut cfg: TrainConfig = toml::from_str(&text).map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        cfg.resolve_paths(&config_folder(path));
        cfg.validate().map_err(|message| ConfigError::Invalid {
            path: path.to_path_buf(),
            message,
        })?;
        Ok(cfg)
    }

    /// Makes every relative path relative to `base` (absolute).
    fn resolve_paths(&mut self, base: &Path) {
        for p in self.data.paths_mut() {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        if self.run.out_dir.is_relative() {
            self.run.out_dir = base.join(&self.run.out_dir);
        }
    }

    /// The data paths with symlinks, `.` and `..` resolved where they exist
    /// (relative ones from the working folder), so that two configs naming
    /// one file differently compare equal: a checkpoint written by an older
    /// version, which stored the paths as given, resumes under this one.
    pub fn with_canonical_data_paths(mut self) -> Self {
        for p in self.data.paths_mut() {
            if let Ok(c) = p.canonicalize() {
                *p = c;
            }
        }
        self
    }

    /// Estimated peak resident memory of a training step through the
    /// composite of burn ops on the CPU (`model.fused_mlp = false`), MiB:
    /// burn's autodiff keeps every part's values and tangents, about 0.48
    /// MiB a point (every kind, every frame of the batch) at width 64 and
    /// in proportion to the width, plus 100 MiB. Fitted to peaks measured
    /// 2026-12-24 (2 Zen 5 cores: 838 to 7135 MiB over 1–2 frames ×
    /// 3000–15 000 points at widths 32–128, within 3 % of it above 1 GiB;
    /// `docs/benchmark/train-step-composite-memory-2026-12-24-zen5.txt`):
    /// about 28 GiB at the paper batch.
    pub fn composite_peak_mib_estimate(&self) -> f64 {
        let s = &self.sampling;
        let per_frame = s.surface_points + s.near_points + s.uniform_points;
        let points = (self.schedule.frames_per_batch * per_frame) as f64;
        100.0 + points * 0.48 * self.model.width as f64 / 64.0
    }

    /// Where [`Self::composite_peak_mib_estimate`] passes
    /// [`COMPOSITE_MEMORY_SHARE`] of `available` bytes (the machine's
    /// available memory): (the estimate, the available memory), GiB; None
    /// where it fits or `available` is unknown.
    pub fn composite_exceeds(&self, available: Option<u64>) -> Option<(f64, f64)> {
        let need = self.composite_peak_mib_estimate() / 1024.0;
        let have = available? as f64 / (1u64 << 30) as f64;
        (need > COMPOSITE_MEMORY_SHARE * have).then_some((need, have))
    }

    /// Checks every option: finite, in range, within the limits of
    /// `docs/limits.md`; the error names the key. Call it again after
    /// changing options (command-line overrides).
    pub fn validate(&self) -> Result<(), String> {
        self.loss.validate()?;
        self.sampling
            .validate()
            .map_err(|e| format!("sampling.{e}"))?;
        if let Some(s) = &self.split {
            s.validate().map_err(|e| format!("split: {e}"))?;
        }
        let int = |key: &str, v: usize, lo: usize, hi: usize| -> Result<(), String> {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{key} = {v} must be in {lo}..={hi}"))
            }
        };
        let real = |key: &str, v: f64, lo: f64, hi: f64| -> Result<(), String> {
            if v.is_finite() && v > lo && v <= hi {
                Ok(())
            } else {
                Err(format!("{key} = {v} must be finite and in ({lo}, {hi}]"))
            }
        };
        let s = &self.schedule;
        int("schedule.epochs", s.epochs, 0, MAX_EPOCHS)?;
        int(
            "schedule.frames_per_batch",
            s.frames_per_batch,
            1,
            MAX_FRAMES_PER_BATCH,
        )?;
        real("schedule.lr", s.lr, 0.0, 1.0)?;
        real("schedule.lr_decay", s.lr_decay, 0.0, 1.0)?;
        real("schedule.adam_epsilon", s.adam_epsilon as f64, 0.0, 1.0)?;
        real("schedule.lr_min", s.lr_min, 0.0, 1.0)?;
        real("schedule.point_ramp_start", s.point_ramp_start, 0.0, 1.0)?;
        int("schedule.warmup_epochs", s.warmup_epochs, 0, MAX_EPOCHS)?;
        int(
            "schedule.point_ramp_epochs",
            s.point_ramp_epochs,
            0,
            MAX_EPOCHS,
        )?;
        if s.lr_schedule == LrSchedule::Cosine && s.lr_min > s.lr {
            return Err(format!(
                "schedule.lr_min = {} must not exceed schedule.lr = {} (the cosine falls from lr to lr_min)",
                s.lr_min, s.lr
            ));
        }
        int(
            "schedule.lr_milestones (count)",
            s.lr_milestones.len(),
            0,
            MAX_MILESTONES,
        )?;
        // Each milestone decays once: a repeated one decays twice at one
        // epoch, and epoch 0 decays before any training.
        if s.lr_milestones.first().is_some_and(|&m| m == 0)
            || s.lr_milestones.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(format!(
                "schedule.lr_milestones = {:?}: epochs ≥ 1 in increasing order, each once",
                s.lr_milestones
            ));
        }
        let m = &self.model;
        int("model.width", m.width, 8, MAX_WIDTH)?;
        int("model.latent", m.latent, 1, MAX_LATENT)?;
        real(
            "model.union_k",
            m.union_k as f64,
            0.0,
            unif_core::model::MAX_UNION_K as f64,
        )?;
        real("model.init_radius", m.init_radius as f64, 0.0, 1.0)?;
        real(
            "model.init_input_scale",
            m.init_input_scale as f64,
            0.0,
            1000.0,
        )?;
        let n = m.fused_negligible_gradient;
        if !(n.is_finite() && (0.0..1.0).contains(&n)) {
            return Err(format!(
                "model.fused_negligible_gradient = {n} must be finite and in [0, 1) (a fraction: of a part's largest output gradient in the backward, of the nearest part's union share in the forward; 0 skips exactly zero rows and weights only)"
            ));
        }
        let p = &self.sampling;
        int("sampling.surface_points", p.surface_points, 1, MAX_POINTS)?;
        int("sampling.near_points", p.near_points, 0, MAX_POINTS)?;
        int("sampling.uniform_points", p.uniform_points, 0, MAX_POINTS)?;
        if p.near_points + p.uniform_points == 0 {
            return Err(
                "sampling needs near or uniform points for the unit and perimeter terms".into(),
            );
        }
        if let DataConfig::Cape { frame_stride, .. } = &self.data {
            int("data.frame_stride", *frame_stride, 1, usize::MAX)?;
        }
        check_run_name(&self.run.name)?;
        int(
            "run.checkpoint_every",
            self.run.checkpoint_every,
            1,
            usize::MAX,
        )?;
        Ok(())
    }
}

/// Most epochs of a run.
pub const MAX_EPOCHS: usize = 10_000_000;
/// Most frames per batch.
pub const MAX_FRAMES_PER_BATCH: usize = 256;
/// Most learning-rate milestones.
pub const MAX_MILESTONES: usize = 10_000;
/// Widest part MLP.
pub const MAX_WIDTH: usize = 1024;
/// Longest pose code z.
pub const MAX_LATENT: usize = 64;
/// Most points of each kind per frame.
pub const MAX_POINTS: usize = 1_000_000;
/// Share of the available memory a composite CPU step's estimated peak
/// may take ([`TrainConfig::composite_exceeds`]).
pub const COMPOSITE_MEMORY_SHARE: f64 = 0.9;
/// Longest run name, bytes.
pub const MAX_RUN_NAME: usize = 100;

/// `run.name` names the model file in the run folder, so it must be a
/// plain file name: 1 to 100 of `A-Z a-z 0-9 . _ -`, not starting with `.`
/// (no `/`, `..`, hidden files or empty names).
pub fn check_run_name(name: &str) -> Result<(), String> {
    let plain = !name.is_empty()
        && name.len() <= MAX_RUN_NAME
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if plain {
        Ok(())
    } else {
        Err(format!(
            "run.name = {name:?} must be a plain name: 1 to {MAX_RUN_NAME} of A-Z a-z 0-9 . _ -, \
             not starting with '.' (it names <out_dir>/<name>.unif)"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::report::ErrorReport;

    fn parse(text: &str) -> Result<TrainConfig, String> {
        toml::from_str::<TrainConfig>(text)
            .map_err(|e| e.to_string())
            .and_then(|c| c.validate().map(|_| c))
    }

    #[test]
    fn minimal_config_gets_the_paper_defaults() {
        let c = parse("[data]\nkind = \"synthetic_demo\"\n").unwrap();
        assert_eq!(c.schedule.epochs, 5000);
        assert_eq!(c.schedule.frames_per_batch, 4);
        assert_eq!(c.loss.unit, 0.1);
        assert_eq!(c.loss.perimeter, 0.001);
        assert_eq!(c.sampling.surface_points, 5000);
        assert_eq!(c.schedule.lr_at(0), 1e-3);
        assert!((c.schedule.lr_at(1000) - 3e-4).abs() < 1e-12);
        assert!((c.schedule.lr_at(3500) - 1e-3 * 0.027).abs() < 1e-12);
    }

    /// The composite's estimate at the paper batch (4 frames × 15 000
    /// points, width 64: 100 + 60 000 × 0.48 MiB = 28.2 GiB) fits in 32 GiB
    /// (90 %: 28.8) and not in 31 (27.9); it grows with the width; an
    /// unknown amount of memory refuses nothing.
    #[test]
    fn the_composite_memory_estimate_and_its_share_of_memory() {
        let mut c = parse("[data]\nkind = \"synthetic_demo\"\n").unwrap();
        let gib = 1u64 << 30;
        assert!((c.composite_peak_mib_estimate() - 28_900.0).abs() < 1e-6);
        assert_eq!(c.composite_exceeds(Some(32 * gib)), None);
        let (need, have) = c.composite_exceeds(Some(31 * gib)).unwrap();
        assert!((need - 28_900.0 / 1024.0).abs() < 1e-9 && have == 31.0);
        assert_eq!(c.composite_exceeds(None), None);
        c.model.width = 128;
        assert!((c.composite_peak_mib_estimate() - 57_700.0).abs() < 1e-6);
        assert!(c.composite_exceeds(Some(32 * gib)).is_some());
    }

    #[test]
    fn warm_up_cosine_and_point_ramp() {
        let c = parse(
            "[data]\nkind = \"synthetic_demo\"\n[schedule]\nepochs = 101\nlr = 4e-3\nlr_min = 1e-4\n\
             lr_schedule = \"cosine\"\nwarmup_epochs = 4\npoint_ramp_epochs = 10\npoint_ramp_start = 0.2\n",
        )
        .unwrap();
        let s = &c.schedule;
        // Linear warm-up to the peak, then a monotone cosine down to lr_min.
        assert!((s.lr_at(0) - 4e-3 / 5.0).abs() < 1e-12);
        assert!((s.lr_at(3) - 4e-3 * 4.0 / 5.0).abs() < 1e-12);
        assert!((s.lr_at(4) - 4e-3).abs() < 1e-12);
        assert!((s.lr_at(100) - 1e-4).abs() < 1e-12);
        assert!((1..100).all(|e| s.lr_at(e + 1) <= s.lr_at(e) || e < 4));
        let mid = s.lr_at(4 + 48);
        assert!((mid - (1e-4 + 0.5 * (4e-3 - 1e-4))).abs() < 1e-9, "{mid}");
        // The ramp starts at 20 % of the counts and reaches them at epoch 10.
        let r0 = s.sampling_at(&c.sampling, 0);
        assert_eq!(r0.surface_points, 1000);
        assert_eq!(r0.uniform_points, 1000);
        let r5 = s.sampling_at(&c.sampling, 5);
        assert_eq!(r5.surface_points, 3000);
        assert_eq!(s.sampling_at(&c.sampling, 10), c.sampling);
        assert_eq!(s.sampling_at(&c.sampling, 1000), c.sampling);
        // The paper's schedule has neither.
        let p = ScheduleConfig::default();
        assert_eq!(p.sampling_at(&c.sampling, 0), c.sampling);
        assert_eq!(p.lr_at(0), p.lr);
        let e = parse(
            "[data]\nkind = \"synthetic_demo\"\n[schedule]\nlr = 1e-3\nlr_min = 1e-2\nlr_schedule = \"cosine\"\n",
        )
        .unwrap_err();
        assert!(e.contains("schedule.lr_min"), "{e}");
        let e = parse("[data]\nkind = \"synthetic_demo\"\n[schedule]\npoint_ramp_start = 0\n")
            .unwrap_err();
        assert!(e.contains("schedule.point_ramp_start"), "{e}");
    }

    #[test]
    fn unknown_keys_are_named() {
        let e =
            parse("[data]\nkind = \"synthetic_demo\"\n[loss]\nunit_weight = 0.1\n").unwrap_err();
        assert!(e.contains("unit_weight"), "{e}");
        let e =
            parse("[data]\nkind = \"sequence\"\nmanifest = \"a.json\"\nextra = 1\n").unwrap_err();
        assert!(e.contains("extra"), "{e}");
        let e = parse("[data]\nkind = \"nope\"\n").unwrap_err();
        assert!(e.contains("nope"), "{e}");
        let e = parse("[data]\nkind = \"synthetic_demo\"\n[schedule]\nframes_per_batch = 0\n")
            .unwrap_err();
        assert!(e.contains("frames_per_batch"), "{e}");
    }

    #[test]
    fn every_numeric_option_is_checked_naming_the_key() {
        let base = "[data]\nkind = \"synthetic_demo\"\n";
        for (section, line, key) in [
            ("schedule", "lr_decay = -0.3", "schedule.lr_decay"),
            (
                "schedule",
                "lr_milestones = [5, 2, 2]",
                "schedule.lr_milestones = [5, 2, 2]",
            ),
            (
                "schedule",
                "lr_milestones = [0, 3]",
                "epochs ≥ 1 in increasing order",
            ),
            ("schedule", "lr_decay = nan", "schedule.lr_decay"),
            ("schedule", "lr = inf", "schedule.lr"),
            ("schedule", "adam_epsilon = -1e-8", "schedule.adam_epsilon"),
            (
                "schedule",
                "frames_per_batch = 100000",
                "schedule.frames_per_batch",
            ),
            ("model", "init_radius = -0.01", "model.init_radius"),
            ("model", "union_k = nan", "model.union_k"),
            ("model", "union_k = 0.0", "model.union_k"),
            ("model", "union_k = -200.0", "model.union_k"),
            ("model", "width = 100000", "model.width"),
            ("model", "latent = 0", "model.latent"),
            (
                "model",
                "fused_negligible_gradient = 1.0",
                "model.fused_negligible_gradient",
            ),
            (
                "model",
                "fused_negligible_gradient = -1e-8",
                "model.fused_negligible_gradient",
            ),
            (
                "model",
                "fused_negligible_gradient = nan",
                "model.fused_negligible_gradient",
            ),
            (
                "sampling",
                "surface_points = 1000000000000",
                "sampling.surface_points",
            ),
            (
                "sampling",
                "uniform_points = 10000000",
                "sampling.uniform_points",
            ),
            ("sampling", "box_scale = 0.0", "sampling.box_scale"),
            ("loss", "unit = -1.0", "loss.unit"),
            ("loss", "perimeter_beta = nan", "loss.perimeter_beta"),
            ("run", "name = \"../../escaped\"", "run.name"),
            ("run", "name = \"sub/dir/x\"", "run.name"),
            ("run", "name = \"\"", "run.name"),
            ("run", "name = \".hidden\"", "run.name"),
            ("run", "checkpoint_every = 0", "run.checkpoint_every"),
        ] {
            let e = parse(&format!("{base}[{section}]\n{line}\n")).unwrap_err();
            assert!(e.contains(key), "{line}: '{e}' does not name {key}");
        }
        parse(&format!("{base}[run]\nname = \"my-run_2.b\"\n")).unwrap();
    }

    /// A model option with a bad value is named by its line, like any other
    /// key of `[model]` (they were flattened in, and the error pointed at
    /// the table's header).
    #[test]
    fn a_bad_model_option_is_named_by_its_line() {
        for (line, key) in [
            ("union_k = \"abc\"", "union_k"),
            ("aps = 3", "aps"),
            ("pose_condition = \"yes\"", "pose_condition"),
            ("aps_weight_gradient = \"sometimes\"", "aps_weight_gradient"),
        ] {
            let e = parse(&format!(
                "[data]\nkind = \"synthetic_demo\"\n[model]\nwidth = 64\n{line}\n"
            ))
            .unwrap_err();
            assert!(e.contains("line 5") && e.contains(key), "{line}: {e}");
        }
        let c = parse("[data]\nkind = \"synthetic_demo\"\n[model]\nunion_k = 150.0\naps = false\n")
            .unwrap();
        let o = c.model.options();
        assert!(o.union_k == 150.0 && !o.aps && o.pose_condition);
    }

    /// One config named by different paths resolves its data to the same
    /// absolute paths, so a checkpoint resumes whichever way it is named.
    #[test]
    fn one_config_by_different_paths_gives_the_same_data_paths() {
        let dir = std::env::temp_dir().join(format!("unif-config-paths-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(
            dir.join("a.toml"),
            "[data]\nkind = \"sequence\"\nmanifest = \"data/sequence.json\"\n",
        )
        .unwrap();
        let names = [
            dir.join("a.toml"),
            dir.join(".").join("a.toml"),
            dir.join("sub").join("..").join("a.toml"),
        ];
        let loaded: Vec<TrainConfig> = names
            .iter()
            .map(|n| TrainConfig::load(n).unwrap())
            .collect();
        let DataConfig::Sequence { manifest } = &loaded[0].data else {
            panic!("a sequence config")
        };
        assert!(manifest.is_absolute(), "{}", manifest.display());
        assert!(manifest.ends_with("data/sequence.json"));
        for (n, c) in names.iter().zip(&loaded) {
            assert_eq!(c.data, loaded[0].data, "{}", n.display());
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn special_files_are_refused() {
        let e = TrainConfig::load(Path::new("/dev/zero"))
            .unwrap_err()
            .report();
        assert!(
            e.contains("/dev/zero") && e.contains("not a regular file"),
            "{e}"
        );
    }

    #[test]
    fn shipped_configs_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for name in [
            "demo.toml",
            "synthetic.toml",
            "accelerated.toml",
            "avatar.toml",
            "cape.toml",
            "clothseq.toml",
            "sequence.toml",
        ] {
            TrainConfig::load(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        }
        // The accelerated preset keeps the paper's method and final sampling.
        let paper = TrainConfig::load(&dir.join("synthetic.toml")).unwrap();
        let fast = TrainConfig::load(&dir.join("accelerated.toml")).unwrap();
        assert_eq!(fast.loss, paper.loss);
        assert_eq!(fast.sampling, paper.sampling);
        assert_eq!(fast.model.options(), paper.model.options());
        assert_eq!(fast.model.width, paper.model.width);
        // The avatar preset is the accelerated one plus the interior and
        // support terms (off in the paper's).
        let mut avatar = TrainConfig::load(&dir.join("avatar.toml")).unwrap();
        assert!(avatar.loss.interior > 0.0 && avatar.loss.support > 0.0);
        assert!(paper.loss.interior == 0.0 && paper.loss.support == 0.0);
        (avatar.loss.interior, avatar.loss.support) = (0.0, 0.0);
        avatar.run = fast.run.clone();
        assert_eq!(avatar, fast);
    }

    /// Each ablation of the accelerated preset (configs/ablation/, the
    /// curve's per-lever lines) puts exactly its one lever back to the
    /// paper's value and keeps everything else.
    #[test]
    fn ablation_configs_change_one_lever_each() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let fast = TrainConfig::load(&dir.join("accelerated.toml")).unwrap();
        let paper = TrainConfig::load(&dir.join("synthetic.toml")).unwrap();
        let load = |name: &str| {
            let mut c = TrainConfig::load(&dir.join("ablation").join(name))
                .unwrap_or_else(|e| panic!("{e}"));
            c.run = fast.run.clone();
            c
        };
        let mut frames = load("accelerated-4-frames.toml");
        assert_eq!(
            frames.schedule.frames_per_batch,
            paper.schedule.frames_per_batch
        );
        frames.schedule.frames_per_batch = fast.schedule.frames_per_batch;
        assert_eq!(frames, fast);

        let mut ramp = load("accelerated-no-ramp.toml");
        assert_eq!(ramp.schedule.point_ramp_epochs, 0);
        ramp.schedule.point_ramp_epochs = fast.schedule.point_ramp_epochs;
        ramp.schedule.point_ramp_start = fast.schedule.point_ramp_start;
        assert_eq!(ramp, fast);

        let mut lr = load("accelerated-paper-lr.toml");
        let s = &lr.schedule;
        assert_eq!(
            (s.lr, s.lr_schedule, s.warmup_epochs),
            (paper.schedule.lr, paper.schedule.lr_schedule, 0)
        );
        lr.schedule.lr = fast.schedule.lr;
        lr.schedule.lr_schedule = fast.schedule.lr_schedule;
        lr.schedule.lr_min = fast.schedule.lr_min;
        lr.schedule.warmup_epochs = fast.schedule.warmup_epochs;
        assert_eq!(lr, fast);

        let mut init = load("accelerated-paper-init.toml");
        assert_eq!(init.model.init_input_scale, paper.model.init_input_scale);
        init.model.init_input_scale = fast.model.init_input_scale;
        assert_eq!(init, fast);
    }
}
