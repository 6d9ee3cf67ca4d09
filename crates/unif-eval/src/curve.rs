//! The quality-vs-time curve (`unif-eval bench --curve`): train one
//! synthetic subject from dense scans with each training preset (a
//! `unif-train` TOML config) and, every few minutes of training wall time
//! (evaluation not counted), measure GT-CD and GT-F1 at several τ on a fixed
//! set of extrapolation and interpolation frames. Writes `curve.json` after
//! every point and `curve.png` (quality against training minutes, one line
//! per preset and split). A killed run resumes at its last point: each
//! point is taken at an epoch boundary and checkpointed with it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use unif_core::UnifModel;
use unif_data::Sequence;
use unif_data::splits::SplitConfig;
use unif_data::synthetic::{GeneratorConfig, Motion, ScanConfig, ensure_generated};
use unif_mesh::sample::sample_mesh;
use unif_mesh::{Aabb, Mesher};
use unif_train::config::{DataConfig, TrainConfig};
use unif_train::trainer::Trainer;

use crate::EvalError;
use crate::bench::{SubjectSpec, evenly};
use crate::evaluate::{EvalConfig, SCAN_MARGIN_M, open_mesher, part_name};
use crate::metrics::{summarise, two_way_distances};

type Result<T, E = EvalError> = std::result::Result<T, E>;

/// Everything a curve depends on (stored in `curve.json`; a resumed run
/// must have the same).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurveConfig {
    /// `true`: the long-sleeve + trousers subject; `false`: short sleeves +
    /// skirt.
    pub long_sleeves: bool,
    /// Training clips and their frame counts.
    pub train_motions: Vec<Motion>,
    /// Frames of each training clip (the split takes every `stride`-th to
    /// train and the ones between for interpolation).
    pub train_clip_frames: usize,
    /// Extrapolation clips (unseen motions) and their frame counts.
    pub extrapolation_motions: Vec<Motion>,
    /// Frames of each extrapolation clip.
    pub extrapolation_clip_frames: usize,
    /// Cell of the synthetic subject's rest mesh, metres.
    pub mesh_cell_m: f32,
    /// The simulated scanner (`points` ≥ 20 000 keeps precision free of the
    /// point spacing).
    pub scan: ScanConfig,
    /// Train / interpolation / extrapolation split of the clips.
    pub split: SplitConfig,
    /// Meshing resolution, metric points, seed and field of each evaluation.
    pub eval: EvalConfig,
    /// Thresholds of GT-F1, millimetres.
    pub taus_mm: Vec<f64>,
    /// Frames evaluated per split at every point (evenly spaced, fixed).
    pub eval_frames: usize,
    /// Training wall time per preset, minutes.
    pub minutes: f64,
    /// A point every this many training minutes (at the next epoch end).
    pub every_minutes: f64,
    /// Training presets (`unif-train` TOML configs); their `[data]`,
    /// `[split]` and `run.out_dir` are replaced by the curve's subject.
    pub presets: Vec<PathBuf>,
}

impl CurveConfig {
    /// The issue's protocol: the long-sleeve subject, 20 000-point scans,
    /// four training motions, two unseen extreme motions, 60 minutes a
    /// preset with a point every 5 minutes, GT-F1 at 10 and 5 mm on 3 + 3
    /// frames meshed at 128³.
    pub fn standard(presets: Vec<PathBuf>) -> Self {
        Self {
            long_sleeves: true,
            train_motions: vec![
                Motion::Walk,
                Motion::ArmRaise,
                Motion::Squat,
                Motion::TorsoTwist,
            ],
            train_clip_frames: 16,
            extrapolation_motions: vec![Motion::ArmsOverheadExtreme, Motion::HighKickExtreme],
            extrapolation_clip_frames: 8,
            mesh_cell_m: 0.008,
            scan: ScanConfig {
                points: 20_000,
                ..ScanConfig::default()
            },
            split: SplitConfig {
                stride: 2,
                interpolation_offset: 1,
                extrapolation_stride: 1,
                ..SplitConfig::default()
            },
            eval: EvalConfig {
                resolution: 128,
                points: 20_000,
                iou_points: 0,
                ..EvalConfig::default()
            },
            taus_mm: vec![10.0, 5.0],
            eval_frames: 3,
            minutes: 60.0,
            every_minutes: 5.0,
            presets,
        }
    }

    /// The synthetic subject.
    pub fn generator(&self) -> GeneratorConfig {
        SubjectSpec {
            long_sleeves: self.long_sleeves,
            suffix: "curve",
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

    /// Checks the budget and the request before anything is generated or
    /// trained: positive minutes, not more than [`MAX_POINTS`] points, the
    /// thresholds are positive, the dense scans fit in `available_bytes` of
    /// memory.
    pub fn validate(&self, available_bytes: Option<u64>) -> Result<(), String> {
        if !(self.minutes.is_finite() && self.minutes > 0.0) {
            return Err(format!("minutes = {} must be positive", self.minutes));
        }
        if !(self.every_minutes.is_finite() && self.every_minutes > 0.0) {
            return Err(format!(
                "every_minutes = {} must be positive",
                self.every_minutes
            ));
        }
        // `every_minutes` > `minutes` is allowed: a point is always taken at
        // 0 minutes and at the end of the budget (or of the preset's
        // epochs), so such a curve has those two points.
        if self.minutes / self.every_minutes > MAX_POINTS as f64 {
            return Err(format!(
                "{} min every {} min is more than {MAX_POINTS} points",
                self.minutes, self.every_minutes
            ));
        }
        if self.taus_mm.is_empty() || self.taus_mm.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
            return Err(format!(
                "taus_mm = {:?} must be positive thresholds",
                self.taus_mm
            ));
        }
        if self.eval_frames == 0 {
            return Err("eval_frames must be at least 1".into());
        }
        if self.presets.is_empty() {
            return Err("no training preset given (--preset configs/X.toml)".into());
        }
        // A preset is known by its file stem (its run folder, checkpoint and
        // line in the plot): two with one stem would share them.
        for (i, p) in self.presets.iter().enumerate() {
            if let Some(q) = self.presets[..i]
                .iter()
                .find(|q| preset_name(q) == preset_name(p))
            {
                return Err(format!(
                    "presets {} and {} have the same name '{}' (their file stem), which names a \
                     preset's run folder, checkpoint and line in the plot; rename one",
                    q.display(),
                    p.display(),
                    preset_name(p)
                ));
            }
        }
        self.scan.validate().map_err(|e| format!("scan.{e}"))?;
        self.eval.validate()?;
        if let Some(available) = available_bytes {
            let need = self.estimated_bytes();
            if need > available / 2 {
                return Err(format!(
                    "the dense scans need about {:.1} GiB ({} frames × {} points, depth images of \
                     {}² × {} views) but only {:.1} GiB of memory is available; lower scan.points, \
                     the frame counts or scan.resolution",
                    need as f64 / GIB,
                    self.frames(),
                    self.scan.points,
                    self.scan.resolution,
                    self.scan.views,
                    available as f64 / GIB
                ));
            }
        }
        Ok(())
    }

    /// Frames of the generated subject.
    pub fn frames(&self) -> usize {
        self.train_motions.len() * self.train_clip_frames
            + self.extrapolation_motions.len() * self.extrapolation_clip_frames
    }

    /// Memory the loaded scans and ground-truth meshes take, bytes
    /// (estimate: positions and normals of every scan point, a
    /// ground-truth mesh of the rest mesh's size per frame, the depth
    /// images of one frame).
    pub fn estimated_bytes(&self) -> u64 {
        let frames = self.frames() as u64;
        let scan = self.scan.points as u64 * 24;
        // Rest-mesh vertices ≈ body area (≈ 2 m²) / cell²; 12 B a vertex and
        // 2 triangles of 12 B each.
        let mesh = (2.0 / (self.mesh_cell_m as f64).powi(2)) as u64 * 36;
        let depth = (self.scan.resolution as u64).pow(2) * self.scan.views as u64 * 8;
        frames * (scan + mesh) + depth
    }
}

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
/// A preset's checkpoint in its run folder, written with every point.
const CHECKPOINT: &str = "curve.ckpt";
/// Most points of one preset's curve at its `every_minutes` spacing
/// (besides the 0-minute and final points, which every curve has).
pub const MAX_POINTS: usize = 10_000;

/// One split's figures at one point (means over the split's frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveSplit {
    /// `extrapolation` or `interpolation`.
    pub split: String,
    /// Sequence indices of the evaluated frames.
    pub frames: Vec<usize>,
    /// Chamfer distance to the ground-truth meshes, mm (∞ without surface).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub gt_chamfer_mm: f64,
    /// GT-F1 at each of `taus_mm`, percent.
    pub gt_f1_pct: Vec<f64>,
    /// Mean distance from the mesh to the ground truth, mm (high where the
    /// model has surface where the person is not).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub mesh_to_gt_mm: f64,
    /// Mean mesh-to-ground-truth distance of each part's surface, mm,
    /// worst first (`(part name, mm)`; parts without surface left out).
    pub parts_mesh_to_gt_mm: Vec<(String, f64)>,
    /// Open edges where the meshing box cut a surface, summed over frames.
    pub clipped_edges: usize,
}

/// One evaluation of a preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Training wall time so far, minutes (evaluation not counted).
    pub train_minutes: f64,
    /// Epochs and optimisation steps done.
    pub epoch: usize,
    /// Optimisation steps done.
    pub step: u64,
    /// Total loss of the last epoch (NaN before training; `null` in JSON).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub loss: f64,
    /// The extrapolation and the interpolation figures.
    pub splits: Vec<CurveSplit>,
    /// Wall time of this evaluation, seconds.
    pub eval_seconds: f64,
    /// The machine's 1-minute load average when the point was taken (other
    /// work on the machine slows training and so stretches the curve).
    pub load_average: Option<f64>,
}

/// One preset's curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PresetCurve {
    /// The preset's file stem (`paper`, `accelerated`, ...).
    pub name: String,
    /// The preset file as given.
    pub path: PathBuf,
    /// The training config as run (data replaced by the subject).
    pub config: TrainConfig,
    /// The points so far, in training-time order.
    pub points: Vec<CurvePoint>,
    /// The budget is spent or the preset's epochs are done.
    pub finished: bool,
}

/// The whole curve (`curve.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveReport {
    /// The protocol.
    pub config: CurveConfig,
    /// The subject's name.
    pub subject: String,
    /// CPU model and worker threads of the machine that trained.
    pub machine: String,
    /// One entry per preset, in the config's order.
    pub presets: Vec<PresetCurve>,
}

/// The name a preset is known by: its file stem.
pub fn preset_name(path: &Path) -> String {
    path.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("preset")
        .to_string()
}

/// The 1-minute load average from `/proc/loadavg` (None where unknown).
pub fn load_average() -> Option<f64> {
    unif_train::bench::load_average().map(|[one, _, _]| one)
}

pub use unif_train::bench::available_memory;

/// Checks one training preset as the curve runs it, before anything is
/// generated or trained: it trains something (`schedule.epochs` ≥ 1) and,
/// where it trains through the composite of burn ops (`model.fused_mlp =
/// false`; the curve always trains on the CPU), its estimated step fits in
/// `available_bytes` of memory (`unif-train`'s own refusal,
/// [`TrainConfig::composite_exceeds`]). `path` names the preset in the
/// error.
pub fn check_preset(path: &Path, train: &TrainConfig, available_bytes: Option<u64>) -> Result<()> {
    let invalid = |message: String| EvalError::Invalid {
        what: format!("training preset {}", path.display()),
        message,
    };
    if train.schedule.epochs == 0 {
        return Err(invalid(
            "schedule.epochs = 0 trains nothing: the curve would be one point of the untrained \
             model"
                .into(),
        ));
    }
    if !train.model.fused_mlp
        && let Some((need, have)) = train.composite_exceeds(available_bytes)
    {
        let s = &train.sampling;
        return Err(invalid(format!(
            "model.fused_mlp = false trains through the composite of burn ops, which at {} frames \
             a batch × {} points a frame (width {}) needs about {need:.1} GiB, and this machine \
             has {have:.1} GiB available: set model.fused_mlp = true (the fused CPU op), or lower \
             schedule.frames_per_batch or the sampling's point counts",
            train.schedule.frames_per_batch,
            s.surface_points + s.near_points + s.uniform_points,
            train.model.width
        )));
    }
    Ok(())
}

/// The run folder of one preset: `work/runs/<subject>/<preset name>`.
fn preset_run_dir(work: &Path, subject: &str, name: &str) -> PathBuf {
    work.join("runs").join(subject).join(name)
}

/// Runs (or resumes) the curve: data under `work/data`, runs under
/// `work/runs`, `curve.json` and `curve.png` in `out`. `fresh` discards a
/// stored curve and its checkpoints (removed from disk before anything is
/// generated, so a fresh run killed early cannot bring the old curve
/// back). `log` gets one line per stage.
pub fn run_curve(
    cfg: &CurveConfig,
    work: &Path,
    out: &Path,
    fresh: bool,
    mut log: impl FnMut(&str),
) -> Result<CurveReport> {
    let available = available_memory();
    cfg.validate(available)
        .map_err(|message| EvalError::Invalid {
            what: "the curve".into(),
            message,
        })?;
    // Every preset is read and checked before anything is generated.
    let mut presets = Vec::new();
    for path in &cfg.presets {
        let c = TrainConfig::load(path).map_err(|source| EvalError::Config {
            path: path.clone(),
            source: Box::new(source),
        })?;
        check_preset(path, &c, available)?;
        presets.push((path.clone(), c));
    }
    let gen_cfg = cfg.generator();
    std::fs::create_dir_all(out).map_err(|e| EvalError::io(out, e))?;
    let json_path = out.join("curve.json");
    let stored: Option<CurveReport> = if fresh {
        // The curve first, then the checkpoints: killed in between, what is
        // left is checkpoints without a curve, which no run resumes from.
        let mut stale = vec![json_path.clone(), out.join("curve.png")];
        stale.extend(presets.iter().map(|(path, _)| {
            preset_run_dir(work, &gen_cfg.name, &preset_name(path)).join(CHECKPOINT)
        }));
        for p in &stale {
            unif_data::output::remove_file_if_present(p).map_err(|e| EvalError::io(p, e))?;
        }
        None
    } else if !json_path.exists() {
        None
    } else {
        let text = unif_data::input::read_text(
            &json_path,
            unif_data::input::limits::MAX_DOCUMENT_BYTES,
            "curve",
        )
        .map_err(|source| EvalError::Data {
            what: format!("resuming the curve in {}", out.display()),
            source,
        })?;
        let r: CurveReport = serde_json::from_str(&text).map_err(|e| EvalError::Invalid {
            what: json_path.display().to_string(),
            message: format!(
                "not a curve this can resume ({e}); pass --fresh to start over or another --out"
            ),
        })?;
        if r.config != cfg.clone() {
            return Err(EvalError::Invalid {
                what: json_path.display().to_string(),
                message: "holds a curve of another protocol; pass --fresh to start over or \
                          another --out"
                    .into(),
            });
        }
        Some(r)
    };
    let data_dir = work.join("data").join(&gen_cfg.name);
    let t = Instant::now();
    let manifest = ensure_generated(&data_dir, &gen_cfg).map_err(|source| EvalError::Data {
        what: format!("generating {}", data_dir.display()),
        source,
    })?;
    log(&format!(
        "subject {}: {} frames in {} ({:.1} s)",
        gen_cfg.name,
        cfg.frames(),
        data_dir.display(),
        t.elapsed().as_secs_f64()
    ));
    let mut report = CurveReport {
        config: cfg.clone(),
        subject: gen_cfg.name.clone(),
        machine: {
            let (model, cpus) = unif_train::bench::cpu_model();
            format!(
                "{model}, {cpus} logical CPUs, {} threads",
                rayon::current_num_threads()
            )
        },
        presets: Vec::new(),
    };
    for (path, mut train) in presets {
        let name = preset_name(&path);
        let run_dir = preset_run_dir(work, &gen_cfg.name, &name);
        train.data = DataConfig::Sequence {
            manifest: manifest.clone(),
        };
        train.split = None;
        train.run.out_dir = run_dir.clone();
        let stored_preset = stored
            .as_ref()
            .and_then(|r| r.presets.iter().find(|p| p.path == path))
            .filter(|p| {
                let same = p.config == train;
                if !same {
                    log(&format!(
                        "preset {name}: the stored curve's {} points were trained with another \
                         config (has {} or --work changed?); they are dropped, starting over",
                        p.points.len(),
                        path.display()
                    ));
                }
                same
            })
            .cloned();
        let curve = run_preset(
            cfg,
            &name,
            &path,
            train,
            &run_dir,
            stored_preset,
            &report,
            &json_path,
            &mut log,
        )?;
        report.presets.push(curve);
        write_json(&json_path, &report)?;
    }
    let png = out.join("curve.png");
    plot_curve(&report, &png)?;
    log(&format!(
        "curve: {}, plot: {}",
        json_path.display(),
        png.display()
    ));
    Ok(report)
}

fn write_json(path: &Path, report: &CurveReport) -> Result<()> {
    let text = serde_json::to_string_pretty(report)?;
    unif_train::run_dir::atomic_write(path, |w| w.write_all(text.as_bytes()))
        .map_err(|e| EvalError::io(path, e))
}

#[allow(clippy::too_many_arguments)]
fn run_preset(
    cfg: &CurveConfig,
    name: &str,
    path: &Path,
    train: TrainConfig,
    run_dir: &Path,
    stored: Option<PresetCurve>,
    report: &CurveReport,
    json_path: &Path,
    log: &mut impl FnMut(&str),
) -> Result<PresetCurve> {
    if let Some(s) = stored.as_ref().filter(|s| s.finished) {
        log(&format!("preset {name}: finished earlier, kept"));
        return Ok(s.clone());
    }
    let loaded = unif_train::data::load(&train)?;
    let data = loaded.train_data()?;
    let train_frames = data.frames.len();
    let mut trainer = Trainer::new(train.clone(), data, Device::flex().autodiff());
    let ckpt = run_dir.join(CHECKPOINT);
    let mut curve = PresetCurve {
        name: name.to_string(),
        path: path.to_path_buf(),
        config: train.clone(),
        points: Vec::new(),
        finished: false,
    };
    if let Some(s) = stored {
        let n = s.points.len();
        match s.points.last().map(|p| (p.epoch, p.train_minutes)) {
            None => {}
            // Only the point before training: the fresh trainer (initialised
            // from the run seed) is that model, nothing to resume.
            Some((0, _)) => {
                log(&format!(
                    "preset {name}: kept the stored 0-minute point, training starts"
                ));
                curve.points = s.points;
            }
            Some((e, minutes)) if ckpt.exists() => {
                trainer.resume(&ckpt).map_err(|source| EvalError::Train {
                    what: format!("resuming {name} from {}", ckpt.display()),
                    source,
                })?;
                if trainer.epoch == e {
                    log(&format!(
                        "preset {name}: resumed at epoch {e} ({minutes:.1} training minutes)"
                    ));
                    curve.points = s.points;
                } else {
                    log(&format!(
                        "preset {name}: checkpoint at epoch {} but the curve's last point at {e}; \
                         the {n} stored points are dropped, starting over",
                        trainer.epoch
                    ));
                    trainer = Trainer::new(
                        train.clone(),
                        loaded.train_data()?,
                        Device::flex().autodiff(),
                    );
                }
            }
            Some((e, minutes)) => log(&format!(
                "preset {name}: the curve's {n} stored points reach epoch {e} ({minutes:.1} \
                 training minutes) but the checkpoint {} is missing; they are dropped, starting \
                 over",
                ckpt.display()
            )),
        }
    }
    let seq = &loaded.sequence;
    let split = seq.split(None);
    let chosen = [
        (
            "extrapolation",
            evenly(&split.extrapolation, cfg.eval_frames),
        ),
        (
            "interpolation",
            evenly(&split.interpolation, cfg.eval_frames),
        ),
    ];
    if chosen.iter().any(|(_, f)| f.is_empty()) {
        return Err(EvalError::Invalid {
            what: format!("the subject {}", report.subject),
            message: "has no extrapolation or no interpolation frames to evaluate".into(),
        });
    }
    log(&format!(
        "preset {name}: {train_frames} training frames, {} steps an epoch, {} epochs at most",
        trainer.steps_per_epoch(),
        train.schedule.epochs
    ));
    let budget_s = cfg.minutes * 60.0;
    let every_s = cfg.every_minutes * 60.0;
    let mut train_s = curve
        .points
        .last()
        .map(|p| p.train_minutes * 60.0)
        .unwrap_or(0.0);
    if curve.points.is_empty() {
        let p = evaluate_point(cfg, &trainer, seq, &chosen, 0.0)?;
        log(&point_line(name, &p));
        curve.points.push(p);
        // Written like every other point (no checkpoint: a resume starts
        // from the run seed's initialisation, which this point measured).
        let mut partial = report.clone();
        partial.presets.push(curve.clone());
        write_json(json_path, &partial)?;
    }
    let mut next = every_s * ((train_s / every_s).floor() + 1.0);
    while train_s < budget_s && trainer.epoch < train.schedule.epochs {
        let t = Instant::now();
        unif_train::runtime::with_flushed_subnormals(|| trainer.run_epoch(|_, _| {}).map(|_| ()))
            .map_err(|source| EvalError::Train {
            what: format!("training {name} at epoch {}", trainer.epoch),
            source,
        })?;
        train_s += t.elapsed().as_secs_f64();
        let done = train_s >= budget_s || trainer.epoch >= train.schedule.epochs;
        if train_s >= next || done {
            let p = evaluate_point(cfg, &trainer, seq, &chosen, train_s / 60.0)?;
            log(&point_line(name, &p));
            curve.points.push(p);
            // `finished` only once the model is written (below): a run
            // killed between the two resumes from this point's checkpoint
            // and writes it, instead of keeping a curve without its model.
            std::fs::create_dir_all(run_dir).map_err(|e| EvalError::io(run_dir, e))?;
            trainer
                .save_checkpoint(&ckpt)
                .map_err(|source| EvalError::Train {
                    what: format!("checkpointing {name} to {}", ckpt.display()),
                    source,
                })?;
            let mut partial = report.clone();
            partial.presets.push(curve.clone());
            write_json(json_path, &partial)?;
            while next <= train_s {
                next += every_s;
            }
        }
    }
    curve.finished = true;
    let model_path = run_dir.join(format!("{name}.unif"));
    std::fs::create_dir_all(run_dir).map_err(|e| EvalError::io(run_dir, e))?;
    trainer
        .write_model(&model_path)
        .map_err(|e| EvalError::io(&model_path, e))?;
    Ok(curve)
}

fn point_line(name: &str, p: &CurvePoint) -> String {
    let mut s = format!(
        "  {name:<12} {:6.1} min, epoch {:4}, loss {:.4}:",
        p.train_minutes, p.epoch, p.loss
    );
    for sp in &p.splits {
        s += &format!(
            " {} GT-CD {:.2} mm F1 {};",
            &sp.split[..5],
            sp.gt_chamfer_mm,
            sp.gt_f1_pct
                .iter()
                .map(|f| format!("{f:.1}"))
                .collect::<Vec<_>>()
                .join("/")
        );
    }
    s + &format!(" ({:.0} s)", p.eval_seconds)
}

fn evaluate_point(
    cfg: &CurveConfig,
    trainer: &Trainer,
    seq: &Sequence,
    chosen: &[(&str, Vec<usize>)],
    train_minutes: f64,
) -> Result<CurvePoint> {
    let t = Instant::now();
    let model = trainer.export();
    let mut mesher = open_mesher(&model, &cfg.eval)?;
    let splits = chosen
        .iter()
        .map(|(split, frames)| evaluate_split_gt(cfg, &model, seq, split, frames, &mut mesher))
        .collect::<Result<Vec<_>>>()?;
    Ok(CurvePoint {
        train_minutes,
        epoch: trainer.epoch,
        step: trainer.step,
        loss: trainer.log.last().map(|r| r.terms[0]).unwrap_or(f64::NAN),
        splits,
        eval_seconds: t.elapsed().as_secs_f64(),
        load_average: load_average(),
    })
}

/// GT-CD, GT-F1 at every τ and per-part mesh-to-ground-truth distances of
/// `model` on `frames` (means over the frames).
pub fn evaluate_split_gt(
    cfg: &CurveConfig,
    model: &UnifModel,
    seq: &Sequence,
    split: &str,
    frames: &[usize],
    mesher: &mut Mesher<'_>,
) -> Result<CurveSplit> {
    let n = frames.len() as f64;
    let mut chamfer = 0.0;
    let mut mesh_to_gt = 0.0;
    let mut f1 = vec![0.0; cfg.taus_mm.len()];
    let mut clipped = 0;
    let mut parts: Vec<(f64, usize)> = vec![(0.0, 0); model.part_count()];
    for &i in frames {
        let frame = &seq.frames[i];
        let name = &frame.name;
        let gt = seq
            .ground_truth_mesh(i)
            .map_err(|source| {
                EvalError::frame(i, name, "reading the ground-truth mesh")(EvalError::Data {
                    what: "the ground-truth mesh".into(),
                    source,
                })
            })?
            .ok_or_else(|| EvalError::Invalid {
                what: format!("frame {i} ('{name}')"),
                message: "has no ground-truth mesh; the curve measures against it".into(),
            })?;
        let posed = model
            .pose(&frame.pose)
            .map_err(|e| EvalError::frame(i, name, "posing the model")(e.into()))?;
        let bounds = Aabb::body(&posed.joints).union(&Aabb::around(&frame.points, SCAN_MARGIN_M));
        let mesh = mesher
            .mesh_posed(&posed, bounds)
            .map_err(|e| EvalError::frame(i, name, "meshing")(e.into()))?
            .0;
        clipped += mesh.boundary_edge_count();
        let seed = cfg.eval.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mesh_samples = sample_mesh(&mesh, cfg.eval.points, seed);
        if mesh_samples.points.is_empty() {
            // No surface: infinitely far, nothing within any τ.
            chamfer = f64::INFINITY;
            mesh_to_gt = f64::INFINITY;
            continue;
        }
        let gt_samples = sample_mesh(&gt, cfg.eval.points, seed ^ 2);
        let (to_mesh, to_gt) = two_way_distances(&gt_samples, Some(&gt), &mesh, &mesh_samples);
        let to_mesh: Vec<f32> = to_mesh.iter().map(|d| d.0).collect();
        let per_tau: Vec<_> = cfg
            .taus_mm
            .iter()
            .map(|&tau| summarise(&to_mesh, &to_gt, tau))
            .collect();
        for (f, m) in f1.iter_mut().zip(&per_tau) {
            *f += m.f1_pct / n;
        }
        // The distances (CD, mesh → GT) do not depend on τ.
        chamfer += per_tau[0].chamfer_mm / n;
        mesh_to_gt += per_tau[0].s2p_mm / n;
        if let (Some(tris), true) = (&mesh_samples.triangles, mesh.labels.is_some()) {
            for (&t, &d) in tris.iter().zip(&to_gt) {
                if let Some(slot) = mesh
                    .triangle_label(t as usize)
                    .and_then(|l| parts.get_mut(l as usize))
                {
                    slot.0 += d as f64 * 1000.0;
                    slot.1 += 1;
                }
            }
        }
    }
    let mut parts_mm: Vec<(String, f64)> = parts
        .iter()
        .enumerate()
        .filter(|(_, (_, c))| *c > 0)
        .map(|(p, (s, c))| (part_name(model, p as u32), s / *c as f64))
        .collect();
    parts_mm.sort_by(|a, b| b.1.total_cmp(&a.1));
    Ok(CurveSplit {
        split: split.to_string(),
        frames: frames.to_vec(),
        gt_chamfer_mm: chamfer,
        gt_f1_pct: f1,
        mesh_to_gt_mm: mesh_to_gt,
        parts_mesh_to_gt_mm: parts_mm,
        clipped_edges: clipped,
    })
}

/// Draws the curve: one panel per GT-F1 threshold and one of GT-CD, against
/// training minutes; a colour per preset, solid for extrapolation, dashed
/// for interpolation. Written as a PNG at `path`.
pub fn plot_curve(report: &CurveReport, path: &Path) -> Result<()> {
    crate::plot::line_panels(&panels(report), path).map_err(|message| EvalError::Invalid {
        what: format!("drawing {}", path.display()),
        message,
    })
}

fn panels(report: &CurveReport) -> Vec<crate::plot::Panel> {
    use crate::plot::{Panel, Series};
    let taus = &report.config.taus_mm;
    let mut panels: Vec<Panel> = taus
        .iter()
        .map(|t| Panel {
            title: format!("GT-F1 at τ = {t} mm (%)"),
            y_label: "F1 %".into(),
            legend_at_top: false,
            series: Vec::new(),
        })
        .collect();
    panels.push(Panel {
        title: "GT Chamfer distance (mm, lower is better)".into(),
        y_label: "CD mm".into(),
        legend_at_top: true,
        series: Vec::new(),
    });
    for (k, p) in report.presets.iter().enumerate() {
        for (s, split) in ["extrapolation", "interpolation"].iter().enumerate() {
            let pick = |f: &dyn Fn(&CurveSplit) -> f64| -> Vec<(f64, f64)> {
                p.points
                    .iter()
                    .filter_map(|pt| {
                        pt.splits
                            .iter()
                            .find(|x| x.split == *split)
                            .map(|x| (pt.train_minutes, f(x)))
                    })
                    .filter(|(_, y)| y.is_finite())
                    .collect()
            };
            let label = format!("{} {}", p.name, split);
            for (t, panel) in panels.iter_mut().take(taus.len()).enumerate() {
                panel.series.push(Series {
                    label: label.clone(),
                    colour: k,
                    dashed: s == 1,
                    points: pick(&|x| x.gt_f1_pct.get(t).copied().unwrap_or(f64::NAN)),
                });
            }
            if let Some(panel) = panels.last_mut() {
                panel.series.push(Series {
                    label,
                    colour: k,
                    dashed: s == 1,
                    points: pick(&|x| x.gt_chamfer_mm),
                });
            }
        }
    }
    panels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_is_checked_before_anything_runs() {
        let mut c = CurveConfig::standard(vec!["configs/demo.toml".into()]);
        c.validate(None).unwrap();
        // A point every 90 minutes of a 60-minute budget is a curve of two
        // points, at 0 minutes and at the end (always taken): allowed.
        c.every_minutes = 90.0;
        c.validate(None).unwrap();
        c.every_minutes = 0.0;
        assert!(c.validate(None).unwrap_err().contains("every_minutes"));
        c.every_minutes = 5.0;
        c.minutes = 0.0;
        assert!(c.validate(None).unwrap_err().contains("minutes"));
        c.minutes = 60.0;
        c.taus_mm = vec![10.0, -1.0];
        assert!(c.validate(None).unwrap_err().contains("taus_mm"));
        c.taus_mm = vec![10.0];
        c.presets = vec![
            "a/x.toml".into(),
            "configs/demo.toml".into(),
            "b/x.toml".into(),
        ];
        let e = c.validate(None).unwrap_err();
        assert!(
            e.contains("presets a/x.toml and b/x.toml have the same name 'x'"),
            "{e}"
        );
        c.presets.clear();
        assert!(c.validate(None).unwrap_err().contains("preset"));
    }

    /// A fresh folder for one test.
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("unif-curve-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A seconds-long curve in `dir`: the tiny benchmark's subject, one
    /// width-8 preset (`tiny.toml`) of `epochs` epochs, meshed at 32³.
    fn tiny_curve(dir: &Path, epochs: usize, minutes: f64, every_minutes: f64) -> CurveConfig {
        let preset = dir.join("tiny.toml");
        std::fs::write(
            &preset,
            format!(
                "[data]\nkind = \"synthetic_demo\"\n\
                 [sampling]\nsurface_points = 64\nnear_points = 64\nuniform_points = 32\n\
                 [model]\nwidth = 8\n\
                 [schedule]\nepochs = {epochs}\nframes_per_batch = 2\nlr_milestones = []\n\
                 [run]\nname = \"tiny\"\n"
            ),
        )
        .unwrap();
        let b = crate::bench::BenchBudget::tiny();
        CurveConfig {
            long_sleeves: true,
            train_motions: b.train_motions,
            train_clip_frames: b.train_clip_frames,
            extrapolation_motions: b.extrapolation_motions,
            extrapolation_clip_frames: b.extrapolation_clip_frames,
            mesh_cell_m: b.mesh_cell_m,
            scan: b.scan,
            split: b.split,
            eval: EvalConfig {
                iou_points: 0,
                ..b.eval
            },
            taus_mm: vec![10.0],
            eval_frames: 1,
            minutes,
            every_minutes,
            presets: vec![preset],
        }
    }

    fn is_point_line(l: &str) -> bool {
        l.contains(" min, epoch ")
    }

    /// `v` as JSON (compares NaN losses, which are `null` there).
    fn json<T: Serialize>(v: &T) -> String {
        serde_json::to_string(v).unwrap()
    }

    fn read_curve(out: &Path) -> CurveReport {
        serde_json::from_str(&std::fs::read_to_string(out.join("curve.json")).unwrap()).unwrap()
    }

    /// Runs the curve with a log that panics at the `kill_at`-th point
    /// (1: the 0-minute one), before that point is stored: a killed run.
    fn killed_run(cfg: &CurveConfig, work: &Path, out: &Path, fresh: bool, kill_at: usize) {
        let mut points = 0;
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run_curve(cfg, work, out, fresh, |l| {
                if is_point_line(l) {
                    points += 1;
                    assert!(points < kill_at, "killed at point {points}");
                }
            })
        }));
        assert!(r.is_err(), "the run was not killed: {r:?}");
    }

    #[test]
    fn a_fresh_run_killed_early_does_not_bring_the_old_curve_back() {
        let dir = scratch("fresh");
        let (work, out) = (dir.join("work"), dir.join("out"));
        // A point every minute of a half-minute budget: the 0-minute point
        // and the one at the end (here the preset's 2 epochs).
        let cfg = tiny_curve(&dir, 2, 0.5, 1.0);
        let old = run_curve(&cfg, &work, &out, false, |l| eprintln!("{l}")).unwrap();
        let epochs: Vec<usize> = old.presets[0].points.iter().map(|p| p.epoch).collect();
        assert_eq!(epochs, vec![0, 2]);
        assert!(old.presets[0].finished);
        let run_dir = preset_run_dir(&work, &old.subject, "tiny");
        assert!(run_dir.join(CHECKPOINT).exists());
        // --fresh, killed at its first point after training starts: the old
        // curve and checkpoint are gone, the 0-minute point is stored.
        killed_run(&cfg, &work, &out, true, 2);
        assert!(!run_dir.join(CHECKPOINT).exists());
        let stored = read_curve(&out);
        assert_eq!(stored.presets.len(), 1);
        assert!(!stored.presets[0].finished);
        let epochs: Vec<usize> = stored.presets[0].points.iter().map(|p| p.epoch).collect();
        assert_eq!(epochs, vec![0]);
        // The next run without --fresh goes on from there, not from the old
        // finished curve.
        let mut lines = Vec::new();
        let new = run_curve(&cfg, &work, &out, false, |l| lines.push(l.to_string())).unwrap();
        assert!(
            !lines.iter().any(|l| l.contains("finished earlier")),
            "{lines:#?}"
        );
        assert!(
            lines
                .iter()
                .any(|l| l.contains("kept the stored 0-minute point")),
            "{lines:#?}"
        );
        assert_eq!(lines.iter().filter(|l| is_point_line(l)).count(), 1);
        let p = &new.presets[0];
        assert!(p.finished);
        // (As JSON: the 0-minute loss is NaN.)
        assert_eq!(json(&p.points[0]), json(&stored.presets[0].points[0]));
        assert_eq!(p.points.last().unwrap().epoch, 2);
        let back = read_curve(&out);
        assert!(back.presets[0].finished);
        assert_eq!(back.presets[0].points.len(), p.points.len());
        // A curve.json that is not one (garbage, truncated): the error names
        // it and says what to do ("encoding the report" named nothing).
        for text in ["", "{}", "garbage"] {
            std::fs::write(out.join("curve.json"), text).unwrap();
            let e = run_curve(&cfg, &work, &out, false, |_| {}).unwrap_err();
            let e = unif_core::report::error_report(&e);
            assert!(
                e.contains("curve.json")
                    && e.contains("not a curve this can resume")
                    && e.contains("--fresh"),
                "{text:?}: {e}"
            );
            assert_eq!(
                std::fs::read_to_string(out.join("curve.json")).unwrap(),
                text
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn stored_points_without_their_checkpoint_are_dropped_out_loud() {
        let dir = scratch("lost-ckpt");
        let (work, out) = (dir.join("work"), dir.join("out"));
        // A point at every epoch end.
        let cfg = tiny_curve(&dir, 3, 0.4, 0.00005);
        // Killed at the epoch-2 point: points at epochs 0 and 1 stored.
        killed_run(&cfg, &work, &out, false, 3);
        let stored = read_curve(&out);
        let epochs: Vec<usize> = stored.presets[0].points.iter().map(|p| p.epoch).collect();
        assert_eq!(epochs, vec![0, 1]);
        let ckpt = preset_run_dir(&work, &stored.subject, "tiny").join(CHECKPOINT);
        std::fs::remove_file(&ckpt).unwrap();
        let mut lines = Vec::new();
        let r = run_curve(&cfg, &work, &out, false, |l| lines.push(l.to_string())).unwrap();
        assert!(
            lines.iter().any(|l| l.contains(
                "preset tiny: the curve's 2 stored points reach \
                 epoch 1"
            ) && l.contains("is missing; they are dropped, starting over")),
            "{lines:#?}"
        );
        let epochs: Vec<usize> = r.presets[0].points.iter().map(|p| p.epoch).collect();
        assert_eq!(epochs, vec![0, 1, 2, 3]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_composite_preset_larger_than_memory_is_refused_before_anything_is_generated() {
        let path = Path::new("presets/composite.toml");
        // The paper batch through the composite of burn ops: about 28 GiB.
        let mut train: TrainConfig =
            serde_json::from_str(r#"{"data": {"kind": "synthetic_demo"}}"#).unwrap();
        train.model.fused_mlp = false;
        train.model.width = 64;
        train.schedule.frames_per_batch = 4;
        train.sampling.surface_points = 5000;
        train.sampling.near_points = 5000;
        train.sampling.uniform_points = 5000;
        let e = check_preset(path, &train, Some(8 << 30))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("training preset presets/composite.toml")
                && e.contains("model.fused_mlp = false")
                && e.contains("needs about 28.")
                && e.contains("8.0 GiB available"),
            "{e}"
        );
        check_preset(path, &train, Some(64 << 30)).unwrap();
        check_preset(path, &train, None).unwrap();
        train.model.fused_mlp = true;
        check_preset(path, &train, Some(8 << 30)).unwrap();
        train.schedule.epochs = 0;
        let e = check_preset(path, &train, None).unwrap_err().to_string();
        assert!(e.contains("schedule.epochs = 0"), "{e}");
        // Through run_curve, on this machine's memory: a preset no machine
        // holds is refused before the subject is generated.
        let dir = scratch("composite");
        let mut cfg = tiny_curve(&dir, 2, 0.5, 0.1);
        let huge = dir.join("huge.toml");
        std::fs::write(
            &huge,
            "[data]\nkind = \"synthetic_demo\"\n\
             [sampling]\nsurface_points = 1000000\nnear_points = 1000000\n\
             uniform_points = 1000000\n\
             [model]\nwidth = 1024\nfused_mlp = false\n\
             [schedule]\nframes_per_batch = 256\n",
        )
        .unwrap();
        cfg.presets.push(huge.clone());
        let (work, out) = (dir.join("work"), dir.join("out"));
        let e = run_curve(&cfg, &work, &out, false, |l| panic!("got as far as: {l}"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("training preset {}", huge.display())) && e.contains("GiB"),
            "{e}"
        );
        assert!(!work.exists() && !out.exists());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn dense_scans_larger_than_memory_are_refused_before_training() {
        let mut c = CurveConfig::standard(vec!["configs/demo.toml".into()]);
        // 20 000-point scans of 80 frames fit comfortably in 8 GiB.
        c.validate(Some(8 << 30)).unwrap();
        c.scan.points = 5_000_000;
        let e = c.validate(Some(8 << 30)).unwrap_err();
        assert!(e.contains("GiB") && e.contains("scan.points"), "{e}");
        // The estimate grows with the request.
        let small = CurveConfig::standard(vec![]).estimated_bytes();
        assert!(
            c.estimated_bytes() > 50 * small,
            "{} vs {small}",
            c.estimated_bytes()
        );
    }

    #[test]
    fn panels_take_one_series_per_preset_and_split() {
        let c = CurveConfig::standard(vec!["a.toml".into(), "b.toml".into()]);
        let split = |s: &str, cd: f64| CurveSplit {
            split: s.into(),
            frames: vec![0],
            gt_chamfer_mm: cd,
            gt_f1_pct: vec![50.0, 20.0],
            mesh_to_gt_mm: cd,
            parts_mesh_to_gt_mm: vec![],
            clipped_edges: 0,
        };
        let point = |m: f64| CurvePoint {
            train_minutes: m,
            epoch: 0,
            step: 0,
            loss: 1.0,
            splits: vec![
                split("extrapolation", 9.0),
                split("interpolation", f64::INFINITY),
            ],
            eval_seconds: 1.0,
            load_average: None,
        };
        let preset = |n: &str| PresetCurve {
            name: n.into(),
            path: format!("{n}.toml").into(),
            config: serde_json::from_str(r#"{"data": {"kind": "synthetic_demo"}}"#).unwrap(),
            points: vec![point(0.0), point(5.0)],
            finished: true,
        };
        let r = CurveReport {
            config: c,
            subject: "s".into(),
            machine: "m".into(),
            presets: vec![preset("a"), preset("b")],
        };
        // The stored curve reads back (a resume or a replot needs it): NaN
        // losses and infinite distances are JSON nulls.
        let mut nan = r.clone();
        nan.presets[0].points[0].loss = f64::NAN;
        let back: CurveReport =
            serde_json::from_str(&serde_json::to_string(&nan).unwrap()).unwrap();
        assert!(back.presets[0].points[0].loss.is_nan());
        assert!(back.presets[0].points[0].splits[1].gt_chamfer_mm.is_nan());
        assert_eq!(
            back.presets[1].points[1].splits[0],
            r.presets[1].points[1].splits[0]
        );
        let p = panels(&r);
        assert_eq!(p.len(), 3, "two F1 thresholds and the CD");
        assert!(p.iter().all(|x| x.series.len() == 4));
        assert_eq!(p[0].series[0].points, vec![(0.0, 50.0), (5.0, 50.0)]);
        assert_eq!(p[1].series[0].points[0].1, 20.0);
        // An infinite CD (no surface) is left out of the line, not drawn.
        assert!(p[2].series[1].points.is_empty());
        assert!(p[2].series[1].dashed && !p[2].series[0].dashed);
        assert_eq!(p[2].series[2].colour, 1);
        let dir = std::env::temp_dir().join(format!("unif-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("curve.png");
        plot_curve(&r, &png).unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (crate::plot::WIDTH, crate::plot::HEIGHT));
        // Lines and text are drawn: more than the white background.
        let ink = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(ink > 5000, "{ink} non-white pixels");
        std::fs::remove_dir_all(&dir).ok();
    }
}
