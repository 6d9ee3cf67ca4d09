//! The Table-1 benchmark: for synthetic subjects (two clothing types),
//! train the full model, the four ablations and a NASA-like baseline with
//! unif-train's library, evaluate the extrapolation and interpolation
//! splits, and write a markdown table shaped like the paper's Table 1 plus
//! JSON. Also the speed benchmark (training step time and peak memory at
//! the paper's batch, meshing time per pose).

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use unif_data::SamplingConfig;
use unif_data::splits::SplitConfig;
use unif_data::synthetic::{ClipSpec, GeneratorConfig, Motion, ScanConfig, ensure_generated};
use unif_train::config::{DataConfig, ModelConfig, RunConfig, ScheduleConfig, TrainConfig};
use unif_train::losses::{LossConfig, ReconParts};
use unif_train::trainer::Trainer;

use crate::EvalError;
use crate::evaluate::{EvalConfig, SplitReport, evaluate_split, open_mesher};

type Result<T, E = EvalError> = std::result::Result<T, E>;

/// A trained configuration of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// Pose-conditioned rigid parts: no APS, each surface point supervises
    /// only the part of its nearest bone.
    NasaLike,
    /// UNIF without Adjacent Part Seaming (rigid parts, union supervision).
    NoAps,
    /// UNIF without the bone limit loss.
    NoLimit,
    /// UNIF without the section normal loss.
    NoSection,
    /// UNIF without the minimal perimeter loss.
    NoPerimeter,
    /// The full UNIF model and losses.
    Full,
}

impl Variant {
    /// Every variant, in table order.
    pub const ALL: [Variant; 6] = [
        Variant::NasaLike,
        Variant::NoAps,
        Variant::NoLimit,
        Variant::NoSection,
        Variant::NoPerimeter,
        Variant::Full,
    ];

    /// Row label in the table.
    pub fn label(self) -> &'static str {
        match self {
            Variant::NasaLike => "NASA-like (rigid parts, nearest bone)",
            Variant::NoAps => "UNIF w/o APS",
            Variant::NoLimit => "UNIF w/o bone limit loss",
            Variant::NoSection => "UNIF w/o section normal loss",
            Variant::NoPerimeter => "UNIF w/o minimal perimeter loss",
            Variant::Full => "UNIF (full)",
        }
    }

    /// snake_case key (run folder and model file names, configs).
    pub fn key(self) -> &'static str {
        match self {
            Variant::NasaLike => "nasa_like",
            Variant::NoAps => "no_aps",
            Variant::NoLimit => "no_limit",
            Variant::NoSection => "no_section",
            Variant::NoPerimeter => "no_perimeter",
            Variant::Full => "full",
        }
    }

    /// Applies the variant's switches to a full-model config.
    pub fn apply(self, model: &mut ModelConfig, loss: &mut LossConfig) {
        match self {
            Variant::NasaLike => {
                model.aps = false;
                loss.recon_parts = ReconParts::NearestBone;
            }
            Variant::NoAps => model.aps = false,
            Variant::NoLimit => loss.limit = 0.0,
            Variant::NoSection => loss.section = 0.0,
            Variant::NoPerimeter => loss.perimeter = 0.0,
            Variant::Full => {}
        }
    }
}

/// Everything a benchmark run depends on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchBudget {
    /// Budget name (appended to the subjects' names and their data folders).
    pub name: String,
    /// Subjects: `true` = long sleeves + trousers, `false` = short sleeves + skirt.
    pub subjects: Vec<bool>,
    /// Training clips (frames each) and extrapolation clips (frames each).
    pub train_motions: Vec<Motion>,
    /// Frames of each training clip.
    pub train_clip_frames: usize,
    /// Motions of the extrapolation clips.
    pub extrapolation_motions: Vec<Motion>,
    /// Frames of each extrapolation clip.
    pub extrapolation_clip_frames: usize,
    /// Synthetic subject: rest-mesh cell (metres) and scanner.
    pub mesh_cell_m: f32,
    /// The simulated scanner.
    pub scan: ScanConfig,
    /// Train/test split of the generated sequences.
    pub split: SplitConfig,
    /// Training points per frame.
    pub sampling: SamplingConfig,
    /// Hidden width of the part networks.
    pub width: usize,
    /// Training epochs per variant.
    pub epochs: usize,
    /// Frames per optimiser step.
    pub frames_per_batch: usize,
    /// Adam's initial learning rate.
    pub lr: f64,
    /// Epochs after which the learning rate decays.
    pub lr_milestones: Vec<usize>,
    /// How meshes are extracted and compared.
    pub eval: EvalConfig,
    /// Test frames evaluated per split (evenly spaced; 0: all).
    pub max_eval_frames: usize,
    /// The variants trained on each subject.
    pub variants: Vec<Variant>,
    /// Seed of every run's sampling, batching and initial weights.
    pub seed: u64,
}

impl BenchBudget {
    /// Sized for 2 CPU cores in under an hour (see `docs/benchmark.md`):
    /// 3 training clips × 12 frames, 2 extrapolation clips × 6 frames, 4k
    /// scan points, width 32, 80 epochs (≈ 2.5 s each here), meshing at 64³,
    /// 20k metric points, 3 frames per split: ≈ 4 min per (subject, variant).
    pub fn quick() -> Self {
        Self {
            name: "quick".into(),
            subjects: vec![true, false],
            train_motions: vec![Motion::Walk, Motion::ArmRaise, Motion::Squat],
            train_clip_frames: 12,
            extrapolation_motions: vec![Motion::ArmsOverheadExtreme, Motion::HighKickExtreme],
            extrapolation_clip_frames: 6,
            mesh_cell_m: 0.012,
            scan: ScanConfig {
                resolution: 160,
                points: 4000,
                ..ScanConfig::default()
            },
            split: SplitConfig {
                stride: 2,
                interpolation_offset: 1,
                extrapolation_stride: 2,
                ..SplitConfig::default()
            },
            sampling: SamplingConfig {
                surface_points: 500,
                near_points: 500,
                uniform_points: 250,
                ..SamplingConfig::default()
            },
            width: 32,
            epochs: 80,
            frames_per_batch: 4,
            lr: 2e-3,
            lr_milestones: vec![60],
            eval: EvalConfig {
                resolution: 64,
                points: 20_000,
                iou_points: 5_000,
                ..EvalConfig::default()
            },
            max_eval_frames: 3,
            variants: Variant::ALL.to_vec(),
            seed: 0,
        }
    }

    /// The paper's protocol for a GPU: the full benchmark subjects
    /// (`GeneratorConfig::benchmark`), paper sampling (5k + 5k + 5k),
    /// width 64, 5000 epochs, meshing at 256³, 100k metric points.
    pub fn paper() -> Self {
        let b = GeneratorConfig::benchmark(true);
        Self {
            name: "paper".into(),
            subjects: vec![true, false],
            train_motions: b
                .clips
                .iter()
                .filter(|c| !c.motion.is_extreme())
                .map(|c| c.motion)
                .collect(),
            train_clip_frames: 50,
            extrapolation_motions: b
                .clips
                .iter()
                .filter(|c| c.motion.is_extreme())
                .map(|c| c.motion)
                .collect(),
            extrapolation_clip_frames: 30,
            mesh_cell_m: b.mesh_cell_m,
            scan: b.scan,
            split: b.split,
            sampling: SamplingConfig::default(),
            width: 64,
            epochs: ScheduleConfig::default().epochs,
            frames_per_batch: 4,
            lr: 1e-3,
            lr_milestones: ScheduleConfig::default().lr_milestones,
            eval: EvalConfig {
                resolution: 256,
                points: 100_000,
                iou_points: 100_000,
                ..EvalConfig::default()
            },
            max_eval_frames: 0,
            variants: Variant::ALL.to_vec(),
            seed: 0,
        }
    }

    /// A seconds-long budget for tests: one subject, 2 variants, 32³.
    pub fn tiny() -> Self {
        Self {
            name: "tiny".into(),
            subjects: vec![true],
            train_motions: vec![Motion::Walk],
            train_clip_frames: 4,
            extrapolation_motions: vec![Motion::ArmsOverheadExtreme],
            extrapolation_clip_frames: 2,
            mesh_cell_m: 0.02,
            scan: ScanConfig {
                views: 3,
                resolution: 64,
                points: 800,
                holes: 0,
                ..ScanConfig::default()
            },
            split: SplitConfig {
                stride: 2,
                interpolation_offset: 1,
                ..SplitConfig::default()
            },
            sampling: SamplingConfig {
                surface_points: 64,
                near_points: 64,
                uniform_points: 32,
                ..SamplingConfig::default()
            },
            width: 8,
            epochs: 1,
            frames_per_batch: 2,
            lr: 1e-3,
            lr_milestones: vec![],
            eval: EvalConfig {
                resolution: 32,
                points: 500,
                iou_points: 200,
                ..EvalConfig::default()
            },
            max_eval_frames: 1,
            variants: vec![Variant::NasaLike, Variant::Full],
            seed: 0,
        }
    }

    /// Checks the budget before anything is generated or trained: at least
    /// one epoch (0 would tabulate untrained models), a subject and a
    /// variant, the scanner, the evaluation, and every variant's training
    /// config as `unif-train` validates a config file
    /// ([`TrainConfig::validate`], e.g. `schedule.epochs` ≤
    /// [`unif_train::config::MAX_EPOCHS`]).
    pub fn validate(&self) -> Result<(), String> {
        if self.epochs == 0 {
            return Err(
                "epochs = 0 trains nothing: the table would be of untrained models (at least 1)"
                    .into(),
            );
        }
        if self.subjects.is_empty() {
            return Err("no subject to train (long, short)".into());
        }
        if self.variants.is_empty() {
            return Err("no variant to train".into());
        }
        self.scan.validate().map_err(|e| format!("scan.{e}"))?;
        self.eval.validate()?;
        for &v in &self.variants {
            // The data paths are not checked: the manifest is generated later.
            let c = self.train_config(v, Path::new("sequence.json"), Path::new("run"));
            c.validate()
                .map_err(|e| format!("the training config of {}: {e}", v.key()))?;
        }
        Ok(())
    }

    /// The synthetic subject of this budget.
    pub fn generator(&self, long: bool) -> GeneratorConfig {
        SubjectSpec {
            long_sleeves: long,
            suffix: &self.name,
            train_motions: &self.train_motions,
            train_clip_frames: self.train_clip_frames,
            extrapolation_motions: &self.extrapolation_motions,
            extrapolation_clip_frames: self.extrapolation_clip_frames,
            mesh_cell_m: self.mesh_cell_m,
            scan: &self.scan,
            split: &self.split,
        }
        .generator()
    }

    /// The training config of one variant on one manifest.
    pub fn train_config(&self, variant: Variant, manifest: &Path, out_dir: &Path) -> TrainConfig {
        let mut model = ModelConfig {
            width: self.width,
            ..ModelConfig::default()
        };
        let mut loss = LossConfig::default();
        variant.apply(&mut model, &mut loss);
        TrainConfig {
            data: DataConfig::Sequence {
                manifest: manifest.to_path_buf(),
            },
            split: None,
            sampling: self.sampling.clone(),
            model,
            loss,
            schedule: ScheduleConfig {
                epochs: self.epochs,
                frames_per_batch: self.frames_per_batch,
                lr: self.lr,
                lr_milestones: self.lr_milestones.clone(),
                ..ScheduleConfig::default()
            },
            run: RunConfig {
                name: variant.key().into(),
                out_dir: out_dir.to_path_buf(),
                seed: self.seed,
                ..RunConfig::default()
            },
        }
    }
}

/// A benchmark subject: one of the generator's two outfits, with its own
/// clips (one cycle each, full amplitude), mesh cell and scanner. The
/// Table-1 benchmark and the curve describe their subjects with it.
#[derive(Debug, Clone, Copy)]
pub struct SubjectSpec<'a> {
    /// Long sleeves + trousers (`true`) or short sleeves + skirt.
    pub long_sleeves: bool,
    /// Appended to the generator's subject name (`<name>-<suffix>`).
    pub suffix: &'a str,
    /// Training clips, `train_clip_frames` frames each.
    pub train_motions: &'a [Motion],
    /// Frames of each training clip.
    pub train_clip_frames: usize,
    /// Extrapolation clips, `extrapolation_clip_frames` frames each.
    pub extrapolation_motions: &'a [Motion],
    /// Frames of each extrapolation clip.
    pub extrapolation_clip_frames: usize,
    /// Rest-mesh cell, metres.
    pub mesh_cell_m: f32,
    /// The simulated scanner.
    pub scan: &'a ScanConfig,
    /// The split of the clips.
    pub split: &'a SplitConfig,
}

impl SubjectSpec<'_> {
    /// The generator config of this subject.
    pub fn generator(&self) -> GeneratorConfig {
        let mut g = GeneratorConfig::benchmark(self.long_sleeves);
        g.name = format!("{}-{}", g.name, self.suffix);
        g.mesh_cell_m = self.mesh_cell_m;
        g.scan = self.scan.clone();
        g.split = self.split.clone();
        let clip = |motion: Motion, frames| ClipSpec {
            motion,
            frames,
            cycles: 1.0,
            amplitude: 1.0,
            role: None,
        };
        g.clips = self
            .train_motions
            .iter()
            .map(|&m| clip(m, self.train_clip_frames))
            .chain(
                self.extrapolation_motions
                    .iter()
                    .map(|&m| clip(m, self.extrapolation_clip_frames)),
            )
            .collect();
        g
    }
}

/// One (subject, variant) cell of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchEntry {
    /// Subject (generated sequence) name.
    pub subject: String,
    /// The variant trained.
    pub variant: Variant,
    /// Training frames.
    pub train_frames: usize,
    /// Optimiser steps taken.
    pub train_steps: u64,
    /// Training wall time, seconds.
    pub train_seconds: f64,
    /// Total loss of the last epoch (NaN without epochs; `null` in JSON).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub final_loss: f64,
    /// Metrics on the extrapolation test frames.
    pub extrapolation: SplitReport,
    /// Metrics on the interpolation test frames.
    pub interpolation: SplitReport,
    /// Meshing and evaluation wall time of both splits, seconds.
    pub eval_seconds: f64,
}

/// The whole benchmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// The settings the benchmark ran with.
    pub budget: BenchBudget,
    /// Subject names, in table order.
    pub subjects: Vec<String>,
    /// One entry per (subject, variant).
    pub entries: Vec<BenchEntry>,
    /// Wall time of the whole benchmark, seconds.
    pub seconds: f64,
    /// rayon worker threads.
    pub threads: usize,
}

/// `count` evenly spaced items of `v` (all when `count` is 0 or ≥ len).
pub fn evenly(v: &[usize], count: usize) -> Vec<usize> {
    if count == 0 || count >= v.len() {
        return v.to_vec();
    }
    (0..count).map(|i| v[i * v.len() / count]).collect()
}

/// Runs the benchmark; `work` receives the generated `data/` and the
/// trained `runs/`, `out` the `table.md` and `benchmark.json`. `log` gets one
/// line per stage. The budget is checked first ([`BenchBudget::validate`]):
/// a refused one writes nothing.
pub fn run_benchmark(
    budget: &BenchBudget,
    work: &Path,
    out: &Path,
    mut log: impl FnMut(&str),
) -> Result<BenchReport> {
    let start = Instant::now();
    budget.validate().map_err(|message| EvalError::Invalid {
        what: format!("the {} budget", budget.name),
        message,
    })?;
    // A subject twice trained every variant twice into one run folder.
    if let Some(long) = budget
        .subjects
        .iter()
        .enumerate()
        .find_map(|(i, s)| budget.subjects[..i].contains(s).then_some(s))
    {
        return Err(EvalError::Invalid {
            what: "the subjects".into(),
            message: format!(
                "the {} subject is asked for twice; give each once",
                if *long { "long-sleeve" } else { "short-sleeve" }
            ),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| EvalError::io(out, e))?;
    // Where the results go must take them: found now, not after the runs.
    for name in ["table.md", "benchmark.json"] {
        unif_data::output::check_output_file(&out.join(name), "--out", &["md", "json"]).map_err(
            |e| EvalError::Invalid {
                what: out.join(name).display().to_string(),
                message: e.to_string(),
            },
        )?;
    }
    let mut entries = Vec::new();
    let mut subjects = Vec::new();
    for &long in &budget.subjects {
        let gen_cfg = budget.generator(long);
        let data_dir = work.join("data").join(&gen_cfg.name);
        let t = Instant::now();
        let manifest = ensure_generated(&data_dir, &gen_cfg).map_err(|source| EvalError::Data {
            what: format!("generating {}", data_dir.display()),
            source,
        })?;
        log(&format!(
            "subject {}: data in {} ({:.1} s)",
            gen_cfg.name,
            data_dir.display(),
            t.elapsed().as_secs_f64()
        ));
        subjects.push(gen_cfg.name.clone());
        for &variant in &budget.variants {
            let run_dir = work.join("runs").join(&gen_cfg.name).join(variant.key());
            let cfg = budget.train_config(variant, &manifest, &run_dir);
            let loaded = unif_train::data::load(&cfg)?;
            let data = loaded.train_data()?;
            let train_frames = data.frames.len();
            let t = Instant::now();
            let mut trainer = Trainer::new(cfg.clone(), data, Device::flex().autodiff());
            // FTZ/DAZ for the training only (the training binary's setting);
            // the evaluation below runs without it, as its parity tests do.
            unif_train::runtime::with_flushed_subnormals(|| {
                while trainer.epoch < cfg.schedule.epochs {
                    trainer.run_epoch(|_, _| {})?;
                }
                Ok::<_, unif_train::trainer::TrainError>(())
            })
            .map_err(|source| EvalError::Train {
                what: format!("training {} on {}", variant.key(), gen_cfg.name),
                source,
            })?;
            let train_seconds = t.elapsed().as_secs_f64();
            let final_loss = trainer.log.last().map(|r| r.terms[0]).unwrap_or(f64::NAN);
            std::fs::create_dir_all(&run_dir).map_err(|e| EvalError::io(&run_dir, e))?;
            let model_path = run_dir.join(format!("{}.unif", variant.key()));
            trainer
                .write_model(&model_path)
                .map_err(|e| EvalError::io(&model_path, e))?;
            let model = trainer.export();
            log(&format!(
                "  {:<14} trained {} frames × {} epochs in {:.1} s (loss {:.4})",
                variant.key(),
                train_frames,
                cfg.schedule.epochs,
                train_seconds,
                final_loss
            ));
            let seq = &loaded.sequence;
            let split = seq.split(None);
            let t = Instant::now();
            let mut mesher = open_mesher(&model, &budget.eval)?;
            let ex = evaluate_split(
                &model,
                seq,
                "extrapolation",
                &evenly(&split.extrapolation, budget.max_eval_frames),
                &budget.eval,
                &mut mesher,
                |_| {},
            )?;
            let ip = evaluate_split(
                &model,
                seq,
                "interpolation",
                &evenly(&split.interpolation, budget.max_eval_frames),
                &budget.eval,
                &mut mesher,
                |_| {},
            )?;
            let eval_seconds = t.elapsed().as_secs_f64();
            log(&format!(
                "  {:<14} extrapolation CD {:.1} mm F1 {:.1} %; interpolation CD {:.1} mm F1 {:.1} % ({:.1} s)",
                variant.key(),
                ex.summary.chamfer_mm,
                ex.summary.f1_pct,
                ip.summary.chamfer_mm,
                ip.summary.f1_pct,
                eval_seconds
            ));
            entries.push(BenchEntry {
                subject: gen_cfg.name.clone(),
                variant,
                train_frames,
                train_steps: trainer.step,
                train_seconds,
                final_loss,
                extrapolation: ex,
                interpolation: ip,
                eval_seconds,
            });
        }
    }
    let report = BenchReport {
        budget: budget.clone(),
        subjects,
        entries,
        seconds: start.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
    };
    let table = out.join("table.md");
    std::fs::write(&table, markdown_table(&report)).map_err(|e| EvalError::io(&table, e))?;
    let json = out.join("benchmark.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)
        .map_err(|e| EvalError::io(&json, e))?;
    Ok(report)
}

/// Table-1-shaped markdown: one table per split half (extrapolation, then
/// interpolation); rows are methods, columns CD / F1 / p2s / recall per
/// subject.
pub fn markdown_table(r: &BenchReport) -> String {
    let tau = r.budget.eval.tau_mm;
    let mut s = format!(
        "Budget `{}`; CD, p2s in mm (lower is better), F1 and recall in % within τ = {} mm (higher is better).\n\n",
        r.budget.name, tau
    );
    for half in ["extrapolation", "interpolation"] {
        s += &format!("### {half}\n\n| method |");
        for subj in &r.subjects {
            s += &format!(" {subj} CD | F1 | p2s | recall |");
        }
        s += "\n|---|";
        for _ in &r.subjects {
            s += "---:|---:|---:|---:|";
        }
        s += "\n";
        for &v in &r.budget.variants {
            s += &format!("| {} |", v.label());
            for subj in &r.subjects {
                match r
                    .entries
                    .iter()
                    .find(|e| &e.subject == subj && e.variant == v)
                {
                    Some(e) => {
                        let m = if half == "extrapolation" {
                            &e.extrapolation.summary
                        } else {
                            &e.interpolation.summary
                        };
                        s += &format!(
                            " {:.2} | {:.2} | {:.2} | {:.2} |",
                            m.chamfer_mm, m.f1_pct, m.p2s_mm, m.recall_pct
                        );
                    }
                    None => s += " - | - | - | - |",
                }
            }
            s += "\n";
        }
        s += "\n";
    }
    s
}

/// Where the benchmark writes by default.
pub fn default_out() -> PathBuf {
    PathBuf::from("docs/benchmark")
}

/// Speed benchmark settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedConfig {
    /// Frames per batch and surface points per frame (near and uniform use
    /// the same count): the paper's batch is 4 × (5k + 5k + 5k).
    pub frames: usize,
    /// Surface points per frame.
    pub points: usize,
    /// Hidden width of the part networks.
    pub width: usize,
    /// Timed steps after one warm-up step.
    pub steps: usize,
    /// Meshing resolutions and poses timed at each.
    pub resolutions: Vec<u32>,
    /// Poses meshed at each resolution.
    pub poses: usize,
    /// Which field meshes (Auto, CPU or GPU).
    pub field: unif_mesh::FieldChoice,
    /// Mesh this trained model (`.unif`) instead of an initialised one.
    #[serde(default)]
    pub model: Option<PathBuf>,
}

impl Default for SpeedConfig {
    fn default() -> Self {
        Self {
            frames: 4,
            points: 5000,
            width: 64,
            steps: 3,
            resolutions: vec![64, 128],
            poses: 2,
            field: unif_mesh::FieldChoice::Cpu,
            model: None,
        }
    }
}

/// Speed figures (seconds, MiB).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedReport {
    /// The settings measured.
    pub config: SpeedConfig,
    /// Seconds of the warm-up step.
    pub warmup_step_seconds: f64,
    /// Seconds of each timed step.
    pub step_seconds: Vec<f64>,
    /// Median of `step_seconds`.
    pub median_step_seconds: f64,
    /// Peak resident set of the process after training (VmHWM), MiB.
    pub peak_rss_mib: f64,
    /// Meshing time at each resolution.
    pub meshing: Vec<MeshingTime>,
    /// rayon worker threads.
    pub threads: usize,
}

/// Meshing figures at one resolution, averaged over the poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeshingTime {
    /// Grid resolution per axis.
    pub resolution: u32,
    /// Wall time per pose, seconds.
    pub seconds_per_pose: f64,
    /// Points the field evaluated per pose, all refinement levels.
    pub points_evaluated_per_pose: f64,
    /// Triangles of the last pose's mesh.
    pub triangles: usize,
}

pub use unif_train::bench::peak_rss_mib;

/// Times training steps (the setup of `unif-train-bench`: capsule scans of
/// the mean SMPL skeleton; none when `steps` is 0) and meshing of an
/// initialised model or of `cfg.model`.
pub fn run_speed(cfg: &SpeedConfig, mut log: impl FnMut(&str) + Send) -> Result<SpeedReport> {
    use glam::Vec3;
    use unif_core::{PartTable, Pose, Skeleton};
    let skeleton = Skeleton::smpl_mean();
    let table = PartTable::smpl(&skeleton)?;
    let mut times = Vec::new();
    let mut warmup = f64::NAN;
    if cfg.steps > 0 {
        let b = unif_train::bench::StepBench {
            frames: cfg.frames,
            points: cfg.points,
            width: cfg.width,
            steps: cfg.steps,
            ..Default::default()
        };
        let t = unif_train::runtime::with_flushed_subnormals(|| {
            unif_train::bench::run_step_bench(&b, |k, s| log(&format!("step {k}: {s:.2} s")))
        })
        .map_err(|source| EvalError::Train {
            what: "the training-step benchmark".into(),
            source,
        })?;
        warmup = t.warmup;
        log(&format!("warm-up step {warmup:.2} s"));
        times = t.steps;
    }
    let peak = peak_rss_mib();
    let median = unif_train::bench::median(&times);
    let model = match &cfg.model {
        Some(path) => {
            let bytes = std::fs::read(path).map_err(|e| EvalError::io(path, e))?;
            unif_core::model_file::decode(&bytes)
                .map_err(|source| EvalError::ModelFile {
                    path: path.clone(),
                    source,
                })?
                .0
        }
        None => unif_core::init::init_model(
            skeleton,
            table,
            &unif_core::init::InitConfig {
                radius: 0.07,
                width: cfg.width,
                ..Default::default()
            },
        ),
    };
    let (field, _) = unif_gpu::open_field(&model, cfg.field)?;
    let mut mesher = unif_mesh::Mesher::new(&model, field, unif_mesh::MeshConfig::default())?;
    let mut meshing = Vec::new();
    for &res in &cfg.resolutions {
        mesher.config = unif_mesh::MeshConfig {
            resolution: res,
            coarse_resolution: res.min(32),
            ..Default::default()
        };
        let (mut secs, mut pts, mut tris) = (0.0, 0.0, 0);
        for p in 0..cfg.poses.max(1) {
            let mut pose = Pose::rest(24);
            pose.local_axis_angles[16] = Vec3::new(0.0, 0.0, -0.9 + 0.3 * p as f32);
            pose.local_axis_angles[4] = Vec3::new(0.7, 0.0, 0.0);
            let posed = model.pose(&pose)?;
            let bounds = unif_mesh::Aabb::body(&posed.joints);
            let s = Instant::now();
            let (mesh, st) = mesher.mesh_posed(&posed, bounds)?;
            secs += s.elapsed().as_secs_f64();
            pts += st.points_evaluated as f64;
            tris = mesh.triangles.len();
        }
        let n = cfg.poses.max(1) as f64;
        log(&format!("meshing {res}³: {:.2} s per pose", secs / n));
        meshing.push(MeshingTime {
            resolution: res,
            seconds_per_pose: secs / n,
            points_evaluated_per_pose: pts / n,
            triangles: tris,
        });
    }
    Ok(SpeedReport {
        config: cfg.clone(),
        warmup_step_seconds: warmup,
        step_seconds: times,
        median_step_seconds: median,
        peak_rss_mib: peak,
        meshing,
        threads: rayon::current_num_threads(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_switch_what_they_name() {
        for v in Variant::ALL {
            let (mut m, mut l) = (ModelConfig::default(), LossConfig::default());
            v.apply(&mut m, &mut l);
            let d = (ModelConfig::default(), LossConfig::default());
            match v {
                Variant::Full => assert_eq!((m, l), d),
                Variant::NoAps => assert!(!m.aps && l == d.1),
                Variant::NoLimit => assert!(m.aps && l.limit == 0.0 && l.section > 0.0),
                Variant::NoSection => assert!(l.section == 0.0 && l.limit > 0.0),
                Variant::NoPerimeter => assert!(l.perimeter == 0.0 && l.limit > 0.0),
                Variant::NasaLike => {
                    assert!(!m.aps && l.recon_parts == ReconParts::NearestBone)
                }
            }
        }
    }

    #[test]
    fn budgets_make_valid_generators_and_splits() {
        for b in [
            BenchBudget::tiny(),
            BenchBudget::quick(),
            BenchBudget::paper(),
        ] {
            for &long in &b.subjects {
                b.generator(long).validate().unwrap();
            }
            assert!(b.eval.validate().is_ok(), "{}", b.name);
        }
        assert_eq!(evenly(&[1, 2, 3, 4], 2), vec![1, 3]);
        assert_eq!(evenly(&[1, 2], 0), vec![1, 2]);
    }

    #[test]
    fn a_budget_that_would_not_train_is_refused_before_anything_is_written() {
        for b in [
            BenchBudget::tiny(),
            BenchBudget::quick(),
            BenchBudget::paper(),
        ] {
            b.validate().unwrap();
        }
        let mut b = BenchBudget::tiny();
        // What unif-train refuses in a config file (`--epochs 999999999`).
        b.epochs = 999_999_999;
        let e = b.validate().unwrap_err();
        assert!(
            e.contains("of nasa_like: schedule.epochs = 999999999 must be in 0..=10000000"),
            "{e}"
        );
        // A table of untrained models (`--epochs 0`).
        b.epochs = 0;
        assert!(
            b.validate()
                .unwrap_err()
                .contains("epochs = 0 trains nothing")
        );
        let dir = std::env::temp_dir().join(format!("unif-bench-refused-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        for epochs in [0, 999_999_999] {
            b.epochs = epochs;
            // The first log line comes after the data is generated.
            let e = run_benchmark(&b, &dir.join("work"), &dir.join("out"), |l| {
                panic!("got as far as: {l}")
            })
            .unwrap_err()
            .to_string();
            assert!(e.starts_with("the tiny budget: "), "{e}");
            assert!(!dir.exists(), "{epochs} epochs: wrote {}", dir.display());
        }
    }
}
