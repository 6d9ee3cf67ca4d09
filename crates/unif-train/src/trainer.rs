//! The training loop: per-epoch shuffling, per-frame sampling, one reverse
//! pass per batch, Adam with the step schedule, atomic checkpoints, exact
//! resume, NaN/Inf guard, export to a `.unif` model.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use burn::module::{Module, Param, Parameter};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, ExecutionError, Tensor, TensorData};
use glam::Vec3;
use unif_core::init::{InitConfig, SplitMix64, init_model};
use unif_core::parts::section_normals;
use unif_core::{PartTable, Skeleton, UnifModel};
use unif_data::{SamplingConfig, ScanFrame, sample_training_points};

use crate::assignment::{nearest_bone_parts, part_segments};
use crate::checkpoint::{Checkpoint, NamedTensor};
use crate::config::TrainConfig;
use crate::frame::{FrameConstants, FrameTensors, V3};
use crate::interior::ScanSides;
use crate::log::EpochLog;
use crate::losses::{FrameTargets, LossTerms, ReconParts, TERM_NAMES, TermValues};
use crate::net::{FrameInput, GroupedLayer, NetSpec, UnifNet};
use crate::support::PartSupport;
use unif_mesh::PointIndex;

/// The frames a run trains on, with their pose-dependent constants.
#[derive(Debug, Clone)]
pub struct TrainData {
    /// The skeleton of every frame's pose.
    pub skeleton: Skeleton,
    /// Its part table.
    pub table: PartTable,
    /// The scans, world frame, metres.
    pub frames: Vec<ScanFrame>,
    /// Per-frame constants (frames, APS groups, condition), parallel to `frames`.
    pub constants: Vec<FrameConstants>,
}

/// Why training could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The data holds no frame.
    #[error("no training frames")]
    NoFrames,
    /// A training config built in code that [`TrainConfig::validate`]
    /// refuses (configs read from files are checked when read).
    #[error("invalid training config: {0}")]
    InvalidConfig(String),
    /// A frame that cannot be trained on (no points, counts differ, non-finite values).
    #[error("frame {index} ('{name}'): {message}")]
    Frame {
        /// Index of the frame.
        index: usize,
        /// Its name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A loss term became NaN or infinite.
    #[error(
        "loss became {value} at epoch {epoch}, step {step} (term '{term}'); stopped, the last good checkpoint is kept"
    )]
    NonFinite {
        /// The epoch (0-based).
        epoch: usize,
        /// The optimiser step.
        step: u64,
        /// The first non-finite term ([`TERM_NAMES`]).
        term: &'static str,
        /// Its value.
        value: f64,
    },
    /// The device failed to run the work (out of memory, a buffer over the
    /// adapter's limits, a lost device): reported at the read that waits.
    #[error("device {device} failed while {what}; stopped, the last good checkpoint is kept")]
    Device {
        /// The device as [`Trainer::device_description`] names it.
        device: String,
        /// What was being done.
        what: String,
        /// burn's execution error.
        #[source]
        source: ExecutionError,
    },
    /// Saving or reading a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// A checkpoint that cannot be resumed (mismatch, or burn's optimizer
    /// record, whose error is only `Debug`).
    #[error("resume: {0}")]
    Resume(String),
    /// The config stored in the checkpoint does not parse as a training config.
    #[error("resume: the config stored in the checkpoint cannot be read")]
    ResumeConfig(#[source] serde_json::Error),
}

impl TrainData {
    /// Checks the frames and computes their constants.
    pub fn new(
        skeleton: Skeleton,
        table: PartTable,
        frames: Vec<ScanFrame>,
    ) -> Result<Self, TrainError> {
        if frames.is_empty() {
            return Err(TrainError::NoFrames);
        }
        let normals = section_normals(&skeleton, &table);
        let mut constants = Vec::with_capacity(frames.len());
        for (index, f) in frames.iter().enumerate() {
            let err = |message: String| TrainError::Frame {
                index,
                name: f.name.clone(),
                message,
            };
            if f.points.is_empty() {
                return Err(err("scan has no points".into()));
            }
            if f.points.len() != f.normals.len() {
                return Err(err(format!(
                    "{} points but {} normals",
                    f.points.len(),
                    f.normals.len()
                )));
            }
            if let Some(i) = f.points.iter().position(|p| !p.is_finite()) {
                return Err(err(format!("point {i} is not finite")));
            }
            constants.push(
                FrameConstants::new(&skeleton, &table, &f.pose, &normals)
                    .map_err(|e| err(e.to_string()))?,
            );
        }
        Ok(Self {
            skeleton,
            table,
            frames,
            constants,
        })
    }
}

/// Seed of the samples of `frame` in `epoch` (independent of batching).
pub fn sample_seed(run_seed: u64, epoch: usize, frame: usize) -> u64 {
    let mut r = SplitMix64::new(
        run_seed ^ ((epoch as u64) << 32) ^ (frame as u64).wrapping_mul(0x9E37_79B9),
    );
    r.next_u64()
}

/// The order of the training frames in `epoch` (Fisher–Yates, seeded).
pub fn epoch_order(run_seed: u64, epoch: usize, frames: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..frames).collect();
    let mut r = SplitMix64::new(
        run_seed
            .wrapping_add(0xA5A5_0000)
            .wrapping_add(epoch as u64),
    );
    for i in (1..frames).rev() {
        let j = (r.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    order
}

fn tensor_of(points: &[Vec3], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = points.iter().flat_map(|p| p.to_array()).collect();
    Tensor::from_data(TensorData::new(flat, [points.len(), 3]), device)
}

fn row_components(v: &[Vec3], device: &Device) -> V3<2> {
    let n = v.len();
    let c = |f: fn(&Vec3) -> f32| {
        Tensor::from_data(
            TensorData::new(v.iter().map(f).collect::<Vec<f32>>(), [1, n]),
            device,
        )
    };
    V3 {
        x: c(|p| p.x),
        y: c(|p| p.y),
        z: c(|p| p.z),
    }
}

/// A training run in memory.
pub struct Trainer {
    /// The run's config.
    pub cfg: TrainConfig,
    /// The network's shape, derived from the config and the data.
    pub spec: NetSpec,
    /// The learnable parameters.
    pub net: UnifNet,
    optim: ModuleOptimizer,
    /// The initial model: skeleton, parts and options that exports fill with the trained weights.
    pub template: UnifModel,
    /// The training frames.
    pub data: TrainData,
    /// The burn device the net lives on.
    pub device: Device,
    /// How errors name the device: burn's `Debug` of it unless the caller
    /// sets what [`crate::device::open`] said (e.g. "wgpu: llvmpipe (...)").
    pub device_description: String,
    /// Epochs completed.
    pub epoch: usize,
    /// Optimiser steps taken.
    pub step: u64,
    /// One entry per epoch completed.
    pub log: Vec<EpochLog>,
    /// kd-trees over the training scans for the interior hints, built at
    /// the first batch that needs them (`loss.interior` > 0).
    scan_index: OnceLock<Vec<PointIndex>>,
    /// The parts' support radii (`loss.support` > 0), from the training
    /// scans at the first batch that needs them.
    support: OnceLock<PartSupport>,
}

fn spec_of(cfg: &TrainConfig, m: &UnifModel, device: &Device) -> NetSpec {
    NetSpec {
        parts: m.part_count(),
        groups: crate::frame::padded_groups(&m.parts),
        sdf_arch: m.sdf.arch.clone(),
        projector_arch: m.projector.arch.clone(),
        options: cfg.model.options(),
        weight_norm: cfg.model.weight_norm,
        fused: cfg.model.fused_mlp,
        // The fused APS op has a CPU kernel only.
        fused_aps: cfg.model.fused_aps && crate::device::is_cpu(device),
        // So has the fused union-and-losses op.
        fused_losses: cfg.model.fused_losses && crate::device::is_cpu(device),
        fused_negligible_gradient: cfg.model.fused_negligible_gradient,
    }
}

impl Trainer {
    /// A fresh run: bone-centred initialisation from the run seed.
    pub fn new(cfg: TrainConfig, data: TrainData, device: Device) -> Self {
        let init = InitConfig {
            seed: cfg.run.seed,
            radius: cfg.model.init_radius,
            input_scale: cfg.model.init_input_scale,
            sphere: cfg.model.init,
            width: cfg.model.width,
            latent: cfg.model.latent,
            ..Default::default()
        };
        let mut template = init_model(data.skeleton.clone(), data.table.clone(), &init);
        template.options = cfg.model.options();
        let net = UnifNet::from_core(&template, cfg.model.weight_norm, &device);
        let optim = AdamConfig::new()
            .with_epsilon(cfg.schedule.adam_epsilon)
            .init();
        Self {
            spec: spec_of(&cfg, &template, &device),
            cfg,
            net,
            optim,
            template,
            data,
            device_description: format!("{device:?}"),
            device,
            epoch: 0,
            step: 0,
            log: Vec::new(),
            scan_index: OnceLock::new(),
            support: OnceLock::new(),
        }
    }

    /// The parts' support radii, computed once from the training scans.
    pub fn part_support(&self) -> &PartSupport {
        self.support.get_or_init(|| {
            PartSupport::from_frames(
                &self.data.skeleton,
                &self.data.table,
                &self.data.frames,
                self.cfg.loss.support_margin_m,
            )
            .expect("poses checked by TrainData::new")
        })
    }

    /// The scan of training frame `i`, indexed for interior hints.
    fn sides(&self, i: usize) -> ScanSides<'_> {
        let index = &self.scan_index.get_or_init(|| {
            use rayon::prelude::*;
            self.data
                .frames
                .par_iter()
                .map(|f| PointIndex::new(&f.points))
                .collect()
        })[i];
        let f = &self.data.frames[i];
        ScanSides::new(index, &f.points, &f.normals)
    }

    /// Steps per epoch.
    pub fn steps_per_epoch(&self) -> usize {
        self.data
            .frames
            .len()
            .div_ceil(self.cfg.schedule.frames_per_batch)
    }

    /// The inputs and targets of one batch of frames in an epoch.
    fn batch(&self, epoch: usize, frame_ids: &[usize]) -> (Vec<FrameInput>, Vec<FrameTargets>) {
        let s: &SamplingConfig = &self.cfg.schedule.sampling_at(&self.cfg.sampling, epoch);
        let mut inputs = Vec::with_capacity(frame_ids.len());
        let mut targets = Vec::with_capacity(frame_ids.len());
        for &i in frame_ids {
            let samples = sample_training_points(
                &self.data.frames[i],
                s,
                sample_seed(self.cfg.run.seed, epoch, i),
            );
            let mut pts = samples.surface.clone();
            pts.extend_from_slice(&samples.near);
            pts.extend_from_slice(&samples.uniform);
            let constants = FrameTensors::new(&self.data.constants[i], &self.device);
            let surface_owner = match self.cfg.loss.recon_parts {
                ReconParts::Union => None,
                ReconParts::NearestBone => Some(self.owner_mask(i, &samples.surface)),
            };
            // Near + uniform rows, for the masks of the terms that need them.
            let loss = &self.cfg.loss;
            let free = &pts[samples.surface.len()..];
            let interior_mask = (loss.interior > 0.0).then(|| {
                let (mask, margin) = self.sides(i).interior_rows(free, loss.interior_min_depth_m);
                let row = |v: Vec<f32>| {
                    Tensor::from_data(TensorData::new(v, [1, free.len()]), &self.device)
                };
                (row(mask), row(margin))
            });
            let support_mask = (loss.support > 0.0).then(|| {
                let mask = self
                    .part_support()
                    .mask(
                        &self.data.skeleton,
                        &self.data.table,
                        &self.data.frames[i].pose,
                        free,
                    )
                    .expect("poses checked by TrainData::new");
                let parts = self.data.table.part_count();
                Tensor::from_data(TensorData::new(mask, [parts, free.len()]), &self.device)
            });
            targets.push(FrameTargets {
                interior_mask,
                support_mask,
                normals: row_components(&samples.surface_normals, &self.device),
                surface: samples.surface.len(),
                free: samples.near.len() + samples.uniform.len(),
                limit_mask: constants.limit_mask.clone(),
                section_normals: constants.section_normals.clone(),
                surface_owner,
            });
            inputs.push(FrameInput {
                constants,
                points: tensor_of(&pts, &self.device),
            });
        }
        (inputs, targets)
    }

    /// One-hot `[P, S]` of the nearest-bone part of each surface point.
    fn owner_mask(&self, frame: usize, surface: &[Vec3]) -> Tensor<2> {
        let parts = self.data.table.part_count();
        let segments = part_segments(
            &self.data.skeleton,
            &self.data.table,
            &self.data.frames[frame].pose,
        )
        .expect("pose checked by TrainData::new");
        let owner = nearest_bone_parts(&segments, surface);
        let mut mask = vec![0.0f32; parts * surface.len()];
        for (k, &n) in owner.iter().enumerate() {
            mask[n * surface.len() + k] = 1.0;
        }
        Tensor::from_data(TensorData::new(mask, [parts, surface.len()]), &self.device)
    }

    /// Loss terms of a batch with the current parameters (no update).
    pub fn evaluate_losses(&self, epoch: usize, frame_ids: &[usize]) -> LossTerms {
        let (inputs, targets) = self.batch(epoch, frame_ids);
        self.net
            .forward_losses(&self.spec, &inputs, &self.cfg.loss, &targets)
    }

    /// One optimisation step; returns the loss terms before the update.
    pub fn train_step(
        &mut self,
        epoch: usize,
        frame_ids: &[usize],
    ) -> Result<TermValues, TrainError> {
        let terms = self.evaluate_losses(epoch, frame_ids);
        // One read of all the scalars.
        let all = Tensor::cat(terms.tensors().iter().map(|t| (*t).clone()).collect(), 0);
        let values: Vec<f64> = self
            .read(all, || {
                format!(
                    "reading the loss terms of epoch {epoch}, step {}",
                    self.step
                )
            })?
            .into_iter()
            .map(f64::from)
            .collect();
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite {
                epoch,
                step: self.step,
                term: TERM_NAMES[k],
                value: values[k],
            });
        }
        let grads = GradientsParams::from_grads(terms.total.backward(), &self.net);
        let lr = self.cfg.schedule.lr_at(epoch);
        // The optimiser takes the net by value; what stands in meanwhile has
        // no layers and two empty tensors (no upload, no kernel; it was a
        // whole `from_core` net, ≈ 2.4 MB uploaded each step at width 64).
        let empty = || Param::from_tensor(Tensor::<1>::empty([0], &self.device));
        let placeholder = UnifNet {
            sdf: Vec::new(),
            projector: Vec::new(),
            alpha_raw: empty(),
            beta: empty(),
        };
        let net = std::mem::replace(&mut self.net, placeholder);
        self.net = self.optim.step(lr, net, grads);
        self.step += 1;
        Ok(values.try_into().expect("one value per term"))
    }

    /// Runs one epoch (all training frames once) and appends its log row.
    pub fn run_epoch(
        &mut self,
        mut on_step: impl FnMut(usize, &TermValues),
    ) -> Result<&EpochLog, TrainError> {
        let start = Instant::now();
        let epoch = self.epoch;
        let order = epoch_order(self.cfg.run.seed, epoch, self.data.frames.len());
        let mut sums: TermValues = [0.0; crate::losses::TERM_COUNT];
        let mut steps = 0;
        for (k, chunk) in order.chunks(self.cfg.schedule.frames_per_batch).enumerate() {
            let v = self.train_step(epoch, chunk)?;
            for (s, x) in sums.iter_mut().zip(v) {
                *s += x;
            }
            steps += 1;
            on_step(k, &v);
        }
        self.epoch += 1;
        self.log.push(EpochLog {
            epoch,
            lr: self.cfg.schedule.lr_at(epoch),
            terms: sums.iter().map(|s| s / steps as f64).collect(),
            seconds: start.elapsed().as_secs_f64(),
        });
        Ok(self.log.last().expect("just pushed"))
    }

    /// Current parameters as named tensors (stable order).
    pub fn named_params(&self) -> Result<Vec<NamedTensor>, TrainError> {
        let mut out = Vec::new();
        let mut push = |name: String, t: Tensor<3>| -> Result<(), TrainError> {
            out.push(NamedTensor {
                shape: t.dims().to_vec(),
                data: self.read(t, || format!("reading parameter {name}"))?,
                name,
            });
            Ok(())
        };
        for (prefix, layers) in [("sdf", &self.net.sdf), ("projector", &self.net.projector)] {
            for (l, layer) in layers.iter().enumerate() {
                push(format!("{prefix}.{l}.v"), layer.v.val())?;
                if let Some(g) = &layer.g {
                    push(format!("{prefix}.{l}.g"), g.val())?;
                }
                push(format!("{prefix}.{l}.b"), layer.b.val())?;
            }
        }
        for (name, t) in [
            ("alpha_raw", self.net.alpha_raw.val()),
            ("beta", self.net.beta.val()),
        ] {
            out.push(NamedTensor {
                name: name.into(),
                shape: t.dims().to_vec(),
                data: self.read(t, || format!("reading parameter {name}"))?,
            });
        }
        Ok(out)
    }

    /// The values of `t` on the host; a device failure becomes
    /// [`TrainError::Device`] with `what` (called only then).
    fn read<const D: usize>(
        &self,
        t: Tensor<D>,
        what: impl FnOnce() -> String,
    ) -> Result<Vec<f32>, TrainError> {
        t.try_into_data()
            .map(|d| d.convert::<f32>().try_to_vec::<f32>().expect("f32 tensor"))
            .map_err(|source| TrainError::Device {
                device: self.device_description.clone(),
                what: what(),
                source,
            })
    }

    /// Writes a checkpoint atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        // The parameters first: reading them reports a device fault of the
        // last step's backward or update as an error (burn's optimizer
        // record would panic on it), and nothing is written then.
        let params = self.named_params()?;
        let optimizer = self
            .optim
            .into_bytes()
            .map_err(|e| TrainError::Resume(format!("optimizer state: {e}")))?
            .to_vec();
        Checkpoint {
            epoch: self.epoch,
            step: self.step,
            config: serde_json::to_value(&self.cfg).expect("config serialises"),
            log: self.log.clone(),
            params,
            optimizer,
            warnings: Vec::new(),
        }
        .save(path)?;
        Ok(())
    }

    /// Restores parameters, optimiser state, epoch, step and log; refuses
    /// a checkpoint written with another training config (see
    /// [`Trainer::resume_with`]).
    pub fn resume(&mut self, path: &Path) -> Result<ResumeReport, TrainError> {
        self.resume_with(path, false)
    }

    /// Like [`Trainer::resume`]; the whole config must match the
    /// checkpoint's except `schedule.epochs` under the step schedule (a run
    /// may be extended; under `cosine` the epochs set every learning rate,
    /// so another count is a changed option),
    /// `run.out_dir`, `run.device`, `run.checkpoint_every` and
    /// `model.fused_mlp`, `model.fused_aps`, `model.fused_losses` (same
    /// function) and `model.fused_negligible_gradient` (the same gradients
    /// to f32 rounding). With
    /// `allow_config_change`, other differences (learning rate, losses,
    /// data, ...) are accepted and listed in the report; a different model
    /// or seed never is.
    pub fn resume_with(
        &mut self,
        path: &Path,
        allow_config_change: bool,
    ) -> Result<ResumeReport, TrainError> {
        let c = Checkpoint::load(path)?;
        let saved: crate::config::TrainConfig =
            serde_json::from_value(c.config.clone()).map_err(TrainError::ResumeConfig)?;
        let changed = config_changes(&saved, &self.cfg);
        let fatal: Vec<&String> = changed
            .iter()
            .filter(|k| k.starts_with("model.") || k.starts_with("run.seed"))
            .collect();
        if !fatal.is_empty() {
            return Err(TrainError::Resume(format!(
                "{} was written by a run with another model or seed ({}); use --fresh or \
                 another out_dir",
                path.display(),
                fatal
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        if !changed.is_empty() && !allow_config_change {
            return Err(TrainError::Resume(format!(
                "{} was written with another training config: {}; use --fresh to start over, \
                 --allow-config-change to resume with the new values, or another out_dir",
                path.display(),
                changed.join(", ")
            )));
        }
        let mine = self.named_params()?;
        if mine.len() != c.params.len() {
            return Err(TrainError::Resume(format!(
                "{} parameters, checkpoint has {}",
                mine.len(),
                c.params.len()
            )));
        }
        for (a, b) in mine.iter().zip(&c.params) {
            if a.name != b.name || a.shape != b.shape {
                return Err(TrainError::Resume(format!(
                    "parameter {} {:?} vs {} {:?}",
                    a.name, a.shape, b.name, b.shape
                )));
            }
        }
        let mut it = c.params.into_iter();
        let device = self.device.clone();
        let mut next = |p: &Param<Tensor<3>>| -> Param<Tensor<3>> {
            let t = it.next().expect("checked count");
            let value = Tensor::<3>::from_data(
                TensorData::new(t.data, [t.shape[0], t.shape[1], t.shape[2]]),
                &device,
            );
            Param::initialized(p.id, Parameter::set_require_grad(value, true))
        };
        let mut relayer = |layers: &[GroupedLayer]| -> Vec<GroupedLayer> {
            layers
                .iter()
                .map(|l| {
                    let v = next(&l.v);
                    let g = l.g.as_ref().map(&mut next);
                    let b = next(&l.b);
                    GroupedLayer { v, g, b }
                })
                .collect()
        };
        let sdf = relayer(&self.net.sdf);
        let projector = relayer(&self.net.projector);
        let mut one = |p: &Param<Tensor<1>>| -> Param<Tensor<1>> {
            let t = it.next().expect("checked count");
            let n = t.data.len();
            Param::initialized(
                p.id,
                Parameter::set_require_grad(
                    Tensor::<1>::from_data(TensorData::new(t.data, [n]), &device),
                    true,
                ),
            )
        };
        let alpha_raw = one(&self.net.alpha_raw);
        let beta = one(&self.net.beta);
        self.net = UnifNet {
            sdf,
            projector,
            alpha_raw,
            beta,
        };
        let optim = AdamConfig::new()
            .with_epsilon(self.cfg.schedule.adam_epsilon)
            .init();
        self.optim = optim
            .from_bytes(Bytes::from_bytes_vec(c.optimizer))
            .map_err(|e| TrainError::Resume(format!("optimizer state: {e}")))?;
        self.epoch = c.epoch;
        self.step = c.step;
        self.log = c.log;
        Ok(ResumeReport {
            changed,
            warnings: c.warnings,
        })
    }

    /// The current model as a unif-core model (effective weights).
    pub fn export(&self) -> UnifModel {
        self.net.to_core(&self.template)
    }

    /// Writes the exported `.unif` file atomically (a failed write leaves
    /// the old file and no temporary), with the config as metadata.
    pub fn write_model(&self, path: &Path) -> std::io::Result<()> {
        let meta = serde_json::json!({
            "config": self.cfg,
            "epochs": self.epoch,
            "steps": self.step,
            "units": "metres",
            "frames": self.data.frames.iter().map(|f| f.name.clone()).collect::<Vec<_>>(),
            "producer": concat!("unif-train ", env!("CARGO_PKG_VERSION")),
        });
        let bytes = unif_core::model_file::encode(&self.export(), meta);
        crate::run_dir::atomic_write(path, |w| w.write_all(&bytes))
    }

    /// Paths inside the run folder.
    pub fn checkpoint_path(out_dir: &Path) -> PathBuf {
        out_dir.join("checkpoint.ckpt")
    }
}

/// What a resume found: config keys that differ from the checkpoint's
/// (accepted with `allow_config_change`) and checkpoint warnings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResumeReport {
    /// Config keys that differ (`section.key: old → new`).
    pub changed: Vec<String>,
    /// What the checkpoint reader said (e.g. an old version without a checksum).
    pub warnings: Vec<String>,
}

/// Keys (`section.key: old → new`) whose values differ between two configs,
/// ignoring those that may change between a run and its resume; data paths
/// are compared as the files they name.
pub fn config_changes(
    saved: &crate::config::TrainConfig,
    now: &crate::config::TrainConfig,
) -> Vec<String> {
    let norm = |c: &crate::config::TrainConfig| {
        let mut c = c.clone().with_canonical_data_paths();
        // A step schedule's learning rates do not depend on the epoch count;
        // a cosine's are spread over it, so extending one changes them.
        if c.schedule.lr_schedule != crate::config::LrSchedule::Cosine {
            c.schedule.epochs = 0;
        }
        c.run.out_dir = PathBuf::new();
        c.run.device = crate::config::DeviceChoice::Cpu;
        c.run.checkpoint_every = 1;
        c.model.fused_mlp = true;
        c.model.fused_aps = true;
        c.model.fused_losses = true;
        c.model.fused_negligible_gradient = 0.0;
        serde_json::to_value(c).expect("config serialises")
    };
    let mut out = Vec::new();
    diff_values("", &norm(saved), &norm(now), &mut out);
    out
}

fn diff_values(prefix: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                let null = Value::Null;
                diff_values(
                    &key,
                    x.get(k).unwrap_or(&null),
                    y.get(k).unwrap_or(&null),
                    out,
                );
            }
        }
        _ if a != b => out.push(format!("{prefix}: {a} → {b}")),
        _ => {}
    }
}

/// Number of learnable scalars.
pub fn parameter_count(net: &UnifNet) -> usize {
    net.num_params()
}
