//! Evaluating a model on the frames of a split: mesh each test pose, compare
//! the mesh with the raw scan ([`crate::metrics`]), and, where the sequence
//! has ground-truth meshes, occupancy IoU and normal consistency.

use std::time::Instant;

use glam::Vec3;
use serde::{Deserialize, Serialize};
use unif_core::UnifModel;
use unif_data::Sequence;
use unif_mesh::sample::{SurfaceSamples, resample_cloud, sample_mesh};
use unif_mesh::{Aabb, CpuModel, FieldChoice, Mesh, MeshConfig, Mesher};

use crate::EvalError;

use crate::metrics::{
    PartMetrics, SurfaceMetrics, compare_mesh_to_mesh, compare_scan_to_mesh, normal_consistency,
};
use crate::occupancy::{box_points, iou, mesh_occupancy};

/// Evaluation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Threshold of recall, precision and F1, millimetres.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub tau_mm: f64,
    /// Finest marching-cubes cells along the body box's longest axis.
    pub resolution: u32,
    /// Points sampled on the mesh and on a scan with faces (a point-cloud
    /// scan gives at most its own points).
    pub points: usize,
    /// Points in the body box for IoU (0: no IoU).
    pub iou_points: usize,
    /// Seed of the surface and IoU samples (mixed with each frame index).
    pub seed: u64,
    /// Which field meshes (`unif_mesh::FieldChoice`; the CPU field by
    /// default, so that reports do not depend on the machine's GPU).
    pub field: FieldChoice,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            tau_mm: 10.0,
            resolution: 128,
            points: 100_000,
            iou_points: 20_000,
            seed: 0,
            field: FieldChoice::Cpu,
        }
    }
}

/// What a model's metadata says it was trained on (unif-train writes its
/// config and the names of its training frames into the `.unif`), so that an
/// evaluation uses the same split and can tell held-out frames from seen ones.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainedOn {
    /// The training config's `[split]` (`None`: it had none, or the
    /// metadata does not say; the manifest's split applies).
    pub split: Option<unif_data::SplitConfig>,
    /// Names of the frames it trained on (empty where the metadata does not
    /// list them).
    pub frames: Vec<String>,
    /// Why part of the metadata could not be read, for the user.
    pub warning: Option<String>,
    /// The protocol that split its training data (its config's
    /// `data.kind`: ClothSeq splits frames, everything else splits clips).
    pub protocol: SplitProtocol,
}

/// How a training run split its sequence into train / test frames
/// (`unif_data::splits`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum SplitProtocol {
    /// CAPE protocol over clips, or the clips' roles (sequence manifests,
    /// CAPE, the synthetic data).
    #[default]
    Clips,
    /// ClothSeq protocol over frames: the first `train_fraction` of them
    /// train (every `stride`-th), the rest are extrapolation.
    ClothSeq,
}

impl TrainedOn {
    /// Reads `config.split` and `frames` of a `.unif`'s metadata; a model
    /// from another producer (no such keys) gives the empty default.
    pub fn from_metadata(meta: &serde_json::Value) -> Self {
        let mut out = Self::default();
        match meta.pointer("/config/split") {
            None | Some(serde_json::Value::Null) => {}
            Some(v) => match serde_json::from_value(v.clone()) {
                Ok(s) => out.split = Some(s),
                Err(e) => {
                    out.warning = Some(format!(
                        "its training split (metadata config.split) does not parse ({e}); \
                         the manifest's split is used"
                    ))
                }
            },
        }
        if meta.pointer("/config/data/kind").and_then(|k| k.as_str()) == Some("clothseq") {
            out.protocol = SplitProtocol::ClothSeq;
        }
        if let Some(names) = meta.get("frames").and_then(|f| f.as_array()) {
            out.frames = names
                .iter()
                .filter_map(|n| n.as_str().map(str::to_string))
                .collect();
        }
        out
    }

    /// The split of `seq`'s frames that the training run used: its
    /// `[split]` (else the manifest's, else the paper's) under its protocol.
    /// A ClothSeq-trained model measured through a manifest of its scans
    /// gets the ClothSeq protocol over the manifest's frames in order (and
    /// its `[split]` or the paper's), as its training split them.
    pub fn split_of(&self, seq: &Sequence) -> unif_data::Split {
        match self.protocol {
            SplitProtocol::Clips => seq.split(self.split.as_ref()),
            SplitProtocol::ClothSeq => {
                let cfg = self.split.clone().unwrap_or_default();
                unif_data::splits::clothseq_split(seq.frames.len(), &cfg)
            }
        }
    }
}

/// Most points `EvalConfig::points` and `iou_points` may ask for (each
/// costs tens of bytes on each side of the metrics; 10 million is 100× the
/// default).
pub const MAX_EVAL_POINTS: usize = 10_000_000;

impl EvalConfig {
    /// Checks every setting before anything is meshed; the error names the
    /// command-line flag (`--tau-mm`, `--points`, `--iou-points`,
    /// `--resolution`).
    pub fn validate(&self) -> Result<(), String> {
        let tau = self.tau_mm;
        if !(tau.is_finite() && tau > 0.0) {
            return Err(format!(
                "--tau-mm {tau}: the threshold must be a finite number of millimetres > 0"
            ));
        }
        if !(1..=MAX_EVAL_POINTS).contains(&self.points) {
            return Err(format!(
                "--points {}: sample 1 to {MAX_EVAL_POINTS} points",
                self.points
            ));
        }
        if self.iou_points > MAX_EVAL_POINTS {
            return Err(format!(
                "--iou-points {}: at most {MAX_EVAL_POINTS} (0: no IoU)",
                self.iou_points
            ));
        }
        if self.resolution < 2 {
            return Err(format!(
                "--resolution {}: at least 2 cells (2 to 32, or 32 × a power of two up to {})",
                self.resolution,
                unif_mesh::extract::MAX_RESOLUTION
            ));
        }
        self.mesh_config()
            .refinements()
            .map_err(|e| format!("--resolution {}: {e}", self.resolution))?;
        Ok(())
    }

    /// The extraction settings: `resolution` cells, refined from a coarse grid of at most 32 per axis.
    pub fn mesh_config(&self) -> MeshConfig {
        MeshConfig {
            resolution: self.resolution,
            coarse_resolution: self.resolution.min(32),
            ..MeshConfig::default()
        }
    }
}

/// Figures of one test frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameReport {
    /// Global frame index in the sequence.
    pub frame: usize,
    /// Frame name.
    pub name: String,
    /// Name of its clip.
    pub clip: String,
    /// Scan-to-mesh surface metrics.
    pub metrics: SurfaceMetrics,
    /// The same figures per part label.
    pub parts: Vec<PartMetrics>,
    /// Occupancy IoU against the ground-truth mesh (None without one).
    pub iou: Option<f64>,
    /// Normal consistency against the ground-truth mesh (None without one).
    pub normal_consistency: Option<f64>,
    /// The same surface metrics against the ground-truth mesh's surface
    /// (None without one): free of the scan's holes, noise and point spacing.
    pub ground_truth: Option<SurfaceMetrics>,
    /// Vertices of the extracted mesh.
    pub mesh_vertices: usize,
    /// Triangles of the extracted mesh.
    pub mesh_triangles: usize,
    /// Open edges of the extracted mesh: a closed surface inside the
    /// meshing box has none, so each is where the box cut a surface off
    /// (e.g. a floater reaching past the body) — surface the metrics do not
    /// see.
    #[serde(default)]
    pub clipped_edges: usize,
    /// Wall time of meshing the frame, seconds.
    pub seconds_meshing: f64,
    /// Wall time of sampling and metrics, seconds.
    pub seconds_metrics: f64,
    /// Median distance from a scan point to its nearest other scan point,
    /// mm, when the scan is a bare point cloud (None for scans with faces,
    /// whose surface is sampled instead).
    #[serde(default)]
    pub scan_spacing_mm: Option<f64>,
    /// What makes a figure of this frame less meaningful (e.g. IoU against
    /// a ground-truth mesh that is not closed).
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// One part's figures over the frames of a split (means over the frames
/// where the part has points; mm and %).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartSummary {
    /// Part index.
    pub part: u32,
    /// The part's name (the skeleton joint that owns it).
    pub name: String,
    /// Frames in which the part had scan or mesh points.
    pub frames: usize,
    /// Mean scan → mesh distance, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub p2s_mm: f64,
    /// Mean mesh → scan distance, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub s2p_mm: f64,
    /// (p2s + s2p) / 2, the order of [`part_summary`] (worst first).
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub chamfer_mm: f64,
    /// Share of the part's scan points within τ of the mesh, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub recall_pct: f64,
    /// Share of the part's mesh samples within τ of the scan, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub precision_pct: f64,
}

/// Per-part means over `frames`, worst Chamfer first (parts whose Chamfer
/// is NaN — no points on one side — last).
pub fn part_summary(frames: &[FrameReport]) -> Vec<PartSummary> {
    let mut by_part: std::collections::BTreeMap<u32, Vec<&PartMetrics>> = Default::default();
    for f in frames {
        for p in &f.parts {
            by_part.entry(p.part).or_default().push(p);
        }
    }
    let finite_mean = |v: &[&PartMetrics], get: fn(&PartMetrics) -> f64| {
        mean(v.iter().map(|p| get(p)).filter(|x| x.is_finite()))
    };
    let mut out: Vec<PartSummary> = by_part
        .into_iter()
        .map(|(part, v)| {
            let p2s_mm = finite_mean(&v, |p| p.p2s_mm);
            let s2p_mm = finite_mean(&v, |p| p.s2p_mm);
            PartSummary {
                part,
                name: v[0].name.clone(),
                frames: v.len(),
                p2s_mm,
                s2p_mm,
                chamfer_mm: 0.5 * (p2s_mm + s2p_mm),
                recall_pct: finite_mean(&v, |p| p.recall_pct),
                precision_pct: finite_mean(&v, |p| p.precision_pct),
            }
        })
        .collect();
    out.sort_by(
        |a, b| match (a.chamfer_mm.is_nan(), b.chamfer_mm.is_nan()) {
            (false, false) => b.chamfer_mm.total_cmp(&a.chamfer_mm),
            (x, y) => x.cmp(&y),
        },
    );
    out
}

/// The per-part table (worst first), for the screen.
pub fn format_part_table(parts: &[PartSummary]) -> String {
    let mut t = format!(
        "{:<4} {:<16} {:>6} {:>9} {:>9} {:>9} {:>8} {:>8}\n",
        "part", "name", "frames", "CD mm", "p2s mm", "s2p mm", "rec %", "prec %"
    );
    for p in parts {
        t += &format!(
            "{:<4} {:<16} {:>6} {:>9.2} {:>9.2} {:>9.2} {:>8.2} {:>8.2}\n",
            p.part,
            p.name,
            p.frames,
            p.chamfer_mm,
            p.p2s_mm,
            p.s2p_mm,
            p.recall_pct,
            p.precision_pct
        );
    }
    t
}

/// The caveat to print when precision is low because the scans are sparse
/// point clouds: a mesh sample on the true surface lies up to about half the
/// point spacing from the nearest scan point, so with a spacing that is not
/// small against τ, precision drops although the surface is right. `None`
/// when it does not apply (scans with faces, dense scans, or precision not
/// below recall).
pub fn sparse_scan_caveat(r: &SplitReport) -> Option<String> {
    let spacings: Vec<f64> = r.frames.iter().filter_map(|f| f.scan_spacing_mm).collect();
    if spacings.is_empty() {
        return None;
    }
    let spacing = mean(spacings.iter().copied());
    let s = &r.summary;
    let low = s.precision_pct < s.recall_pct - 5.0 && s.precision_pct < 95.0;
    (low && spacing >= 0.25 * s.tau_mm).then(|| {
        let gt = if s.gt_f1_pct.is_some() {
            " The GT columns compare with the ground-truth meshes and are free of this."
        } else {
            ""
        };
        format!(
            "note: precision ({:.1} %) is below recall ({:.1} %) partly because the scans are sparse point \
             clouds: their median point spacing is {spacing:.1} mm against τ = {} mm, so a mesh sample on \
             the true surface can lie ~{:.1} mm from the nearest scan point.{gt} See docs/benchmark.md.",
            s.precision_pct,
            s.recall_pct,
            s.tau_mm,
            0.5 * spacing
        )
    })
}

/// Mean figures over the frames of a split: plain means over every frame,
/// so a frame without surface (infinite distances) makes the split's
/// distance infinite instead of being hidden; IoU, normal consistency and
/// the ground-truth figures over the frames that have them. `frames` counts
/// all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitSummary {
    /// Frames evaluated.
    pub frames: usize,
    /// Chamfer distance (p2s + s2p) / 2, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub chamfer_mm: f64,
    /// Mean scan → mesh distance, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub p2s_mm: f64,
    /// Mean mesh → scan distance, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub s2p_mm: f64,
    /// Recall at τ, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub recall_pct: f64,
    /// Precision at τ, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub precision_pct: f64,
    /// F1 at τ, %.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub f1_pct: f64,
    /// Mean occupancy IoU against the ground-truth meshes, where present.
    pub iou: Option<f64>,
    /// Mean normal consistency against the ground-truth meshes, where present.
    pub normal_consistency: Option<f64>,
    /// Chamfer and F1 against the ground-truth meshes, where present.
    pub gt_chamfer_mm: Option<f64>,
    /// F1 at τ against the ground-truth meshes, %, where present.
    pub gt_f1_pct: Option<f64>,
    /// τ of recall, precision and F1, mm.
    #[serde(deserialize_with = "crate::metrics::null_as_nan")]
    pub tau_mm: f64,
}

/// One split's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitReport {
    /// Split name (`interpolation`, `extrapolation`).
    pub split: String,
    /// Means over the frames.
    pub summary: SplitSummary,
    /// Per-part means over the frames, worst first ([`part_summary`]).
    #[serde(default)]
    pub parts: Vec<PartSummary>,
    /// Every frame's figures.
    pub frames: Vec<FrameReport>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x;
        n += 1;
    }
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Means over frames (an empty mesh's infinite distances propagate, so a
/// failed frame is never hidden).
pub fn summarise_frames(frames: &[FrameReport], tau_mm: f64) -> SplitSummary {
    let m = |f: fn(&SurfaceMetrics) -> f64| mean(frames.iter().map(|r| f(&r.metrics)));
    let opt = |f: fn(&FrameReport) -> Option<f64>| {
        let v: Vec<f64> = frames.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| mean(v.into_iter()))
    };
    SplitSummary {
        frames: frames.len(),
        chamfer_mm: m(|x| x.chamfer_mm),
        p2s_mm: m(|x| x.p2s_mm),
        s2p_mm: m(|x| x.s2p_mm),
        recall_pct: m(|x| x.recall_pct),
        precision_pct: m(|x| x.precision_pct),
        f1_pct: m(|x| x.f1_pct),
        iou: opt(|r| r.iou),
        normal_consistency: opt(|r| r.normal_consistency),
        gt_chamfer_mm: opt(|r| r.ground_truth.as_ref().map(|m| m.chamfer_mm)),
        gt_f1_pct: opt(|r| r.ground_truth.as_ref().map(|m| m.f1_pct)),
        tau_mm,
    }
}

/// The mesher eval uses: `cfg.field` through unif-gpu's one policy.
pub fn open_mesher<'m>(
    model: &'m UnifModel,
    cfg: &EvalConfig,
) -> Result<Mesher<'m>, unif_mesh::MeshError> {
    let (field, _) = unif_gpu::open_field(model, cfg.field)?;
    tracing::info!("meshing on the {}", field.describe());
    Mesher::new(model, field, cfg.mesh_config())
}

/// Inside flags of the posed model at `points` (F < 0, every part
/// evaluated, unif-mesh's CPU field); `packed` is the model `posed` was
/// posed from, packed once (per split, [`evaluate_split`]).
pub fn model_occupancy(
    packed: &CpuModel,
    posed: &unif_core::PosedModel<'_>,
    points: &[Vec3],
) -> Result<Vec<bool>, EvalError> {
    use unif_mesh::UnionField;
    let mask = unif_mesh::all_parts(posed.model.part_count());
    let values = packed
        .field(posed)
        .evaluate(points, &vec![mask; points.len()])?;
    Ok(values.sdf.iter().map(|&f| f < 0.0).collect())
}

/// Median nearest-neighbour spacing of a point cloud, mm, from up to 2000
/// evenly chosen points (NaN for fewer than two points).
pub fn point_spacing_mm(points: &[Vec3]) -> f64 {
    use rayon::prelude::*;
    if points.len() < 2 {
        return f64::NAN;
    }
    let index = unif_mesh::PointIndex::new(points);
    let step = (points.len() / 2000).max(1);
    let mut d: Vec<f64> = (0..points.len())
        .step_by(step)
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&i| {
            let near = index.nearest_k(points[i], 2);
            near.iter()
                .filter(|&&j| j != i)
                .map(|&j| 1000.0 * (points[j] - points[i]).length() as f64)
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// The faces of frame `i`'s scan file, when it has them for its loaded
/// points.
fn scan_faces(seq: &Sequence, i: usize) -> Option<Vec<[u32; 3]>> {
    let frame = &seq.frames[i];
    unif_data::sequence::read_mesh(&seq.frame_info[i].scan_path, 1.0)
        .ok()
        .filter(|m| !m.triangles.is_empty() && m.positions.len() == frame.points.len())
        .map(|m| m.triangles)
}

/// Samples of frame `i`'s raw scan: its surface when the scan file has
/// faces (over the loaded, metre-scaled points), else its points.
pub fn scan_samples(seq: &Sequence, i: usize, count: usize, seed: u64) -> SurfaceSamples {
    scan_samples_from(&seq.frames[i], scan_faces(seq, i), count, seed)
}

/// [`scan_samples`] of a loaded frame and the scan file's faces, if any.
fn scan_samples_from(
    frame: &unif_data::ScanFrame,
    faces: Option<Vec<[u32; 3]>>,
    count: usize,
    seed: u64,
) -> SurfaceSamples {
    match faces {
        Some(triangles) => sample_mesh(&Mesh::new(frame.points.clone(), triangles), count, seed),
        None => resample_cloud(&frame.points, &frame.normals, count, seed),
    }
}

/// Evaluates `model` on frame `i` of `seq`; `packed` is `model` packed for
/// the CPU field (the IoU's inside test).
pub fn evaluate_frame(
    model: &UnifModel,
    packed: &CpuModel,
    seq: &Sequence,
    i: usize,
    cfg: &EvalConfig,
    mesher: &mut Mesher<'_>,
) -> Result<FrameReport, EvalError> {
    let frame = &seq.frames[i];
    let posed = model
        .pose(&frame.pose)
        .map_err(|e| EvalError::frame(i, &frame.name, "posing the model")(e.into()))?;
    // The body box, grown to hold the scan (plus a margin) where the scan
    // reaches beyond it, so that the box clips no surface the scan has.
    let bounds = Aabb::body(&posed.joints).union(&Aabb::around(&frame.points, SCAN_MARGIN_M));
    let t0 = Instant::now();
    let mesh = mesher
        .mesh_posed(&posed, bounds)
        .map_err(|e| EvalError::frame(i, &frame.name, "meshing")(e.into()))?
        .0;
    let seconds_meshing = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let seed = cfg.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let surface = &mesh;
    let mesh_samples = sample_mesh(surface, cfg.points, seed);
    let faces = scan_faces(seq, i);
    let scan_spacing_mm = faces.is_none().then(|| point_spacing_mm(&frame.points));
    let scan = scan_samples_from(frame, faces, cfg.points, seed ^ 1);
    let cmp = compare_scan_to_mesh(&scan, surface, &mesh_samples, cfg.tau_mm);
    let gt = seq.ground_truth_mesh(i).map_err(|source| {
        EvalError::frame(i, &frame.name, "reading the ground-truth mesh")(EvalError::Data {
            what: "the ground-truth mesh".into(),
            source,
        })
    })?;
    let mut warnings = Vec::new();
    if mesh.triangles.is_empty() {
        warnings.push(format!(
            "frame {i} ({}): the model meshed to nothing (no surface crosses the meshing box), \
             so its distances are infinite and its normal consistency undefined",
            frame.name
        ));
    }
    let clipped_edges = mesh.boundary_edge_count();
    warnings.extend(clipping_warning(i, clipped_edges));
    let (iou_value, nc, gt_metrics) = match gt {
        Some(gt) => {
            let open_edges = gt.boundary_edge_count();
            if open_edges > 0 && cfg.iou_points > 0 {
                warnings.push(format!(
                    "IoU: the ground-truth mesh of frame {i} is not closed ({open_edges} edges not shared \
                     by exactly two triangles), so its inside, found by ray parity, is unreliable"
                ));
            }
            let gt_samples = sample_mesh(&gt, cfg.points, seed ^ 2);
            let nc = normal_consistency(&mesh_samples, &gt_samples);
            let gt_metrics =
                compare_mesh_to_mesh(&gt, &gt_samples, surface, &mesh_samples, cfg.tau_mm).metrics;
            let iou_value = if cfg.iou_points == 0 {
                None
            } else {
                let pts: Vec<Vec3> = box_points(bounds.min, bounds.max, cfg.iou_points, seed ^ 3);
                let inside_gt = mesh_occupancy(&gt, &pts);
                let inside_model = model_occupancy(packed, &posed, &pts)?;
                Some(iou(&inside_gt, &inside_model))
            };
            (iou_value, Some(nc), Some(gt_metrics))
        }
        None => (None, None, None),
    };
    let clip = seq
        .clips
        .get(seq.frame_info[i].clip)
        .map(|c| c.name.clone())
        .unwrap_or_default();
    Ok(FrameReport {
        frame: i,
        name: frame.name.clone(),
        clip,
        metrics: cmp.metrics,
        parts: cmp
            .parts
            .into_iter()
            .map(|mut p| {
                p.name = part_name(model, p.part);
                p
            })
            .collect(),
        iou: iou_value,
        normal_consistency: nc,
        ground_truth: gt_metrics,
        mesh_vertices: mesh.vertex_count(),
        mesh_triangles: mesh.triangles.len(),
        clipped_edges,
        seconds_meshing,
        seconds_metrics: t1.elapsed().as_secs_f64(),
        scan_spacing_mm,
        warnings,
    })
}

/// Margin around the scan's points of the meshing box, metres.
pub const SCAN_MARGIN_M: f32 = 0.05;

/// The warning for a mesh the meshing box cut open (`clipped_edges` open
/// edges), if any.
pub fn clipping_warning(frame: usize, clipped_edges: usize) -> Option<String> {
    (clipped_edges > 0).then(|| {
        format!(
            "frame {frame}: the surface reaches the meshing box (the body box and the scan's extent + \
             {:.0} mm) in {clipped_edges} open edges; what lies beyond was cut off and is not in the metrics",
            1000.0 * SCAN_MARGIN_M
        )
    })
}

/// The name of part `part`: its joint's name (or `part_<n>`).
pub fn part_name(model: &UnifModel, part: u32) -> String {
    model
        .parts
        .part_joint
        .get(part as usize)
        .and_then(|&j| model.skeleton.names().get(j))
        .cloned()
        .unwrap_or_else(|| format!("part_{part}"))
}

/// Evaluates `model` on `frames` of `seq` (a named split).
pub fn evaluate_split(
    model: &UnifModel,
    seq: &Sequence,
    split: &str,
    frames: &[usize],
    cfg: &EvalConfig,
    mesher: &mut Mesher<'_>,
    mut on_frame: impl FnMut(&FrameReport),
) -> Result<SplitReport, EvalError> {
    let mut out = Vec::with_capacity(frames.len());
    // Packed once for every frame's IoU (the mesher's field may be the GPU).
    let packed = CpuModel::new(model);
    for &i in frames {
        let r = evaluate_frame(model, &packed, seq, i, cfg, mesher)?;
        on_frame(&r);
        out.push(r);
    }
    Ok(SplitReport {
        split: split.to_string(),
        summary: summarise_frames(&out, cfg.tau_mm),
        parts: part_summary(&out),
        frames: out,
    })
}

/// A plain-text table of a split's frames and mean (mm, %, τ stated).
pub fn format_split_table(r: &SplitReport) -> String {
    let s = &r.summary;
    let mut t = format!(
        "split {} ({} frames), τ = {} mm\n{:<28} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>6} {:>6} {:>9} {:>8}\n",
        r.split,
        s.frames,
        s.tau_mm,
        "frame",
        "CD mm",
        "p2s mm",
        "s2p mm",
        "rec %",
        "prec %",
        "F1 %",
        "IoU",
        "NC",
        "GT CD mm",
        "GT F1 %"
    );
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into());
    let opt2 = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    for f in &r.frames {
        let m = &f.metrics;
        t += &format!(
            "{:<28} {:>9.2} {:>9.2} {:>9.2} {:>8.2} {:>8.2} {:>8.2} {:>6} {:>6} {:>9} {:>8}\n",
            f.name,
            m.chamfer_mm,
            m.p2s_mm,
            m.s2p_mm,
            m.recall_pct,
            m.precision_pct,
            m.f1_pct,
            opt(f.iou),
            opt(f.normal_consistency),
            opt2(f.ground_truth.as_ref().map(|g| g.chamfer_mm)),
            opt2(f.ground_truth.as_ref().map(|g| g.f1_pct))
        );
    }
    t += &format!(
        "{:<28} {:>9.2} {:>9.2} {:>9.2} {:>8.2} {:>8.2} {:>8.2} {:>6} {:>6} {:>9} {:>8}\n",
        "mean",
        s.chamfer_mm,
        s.p2s_mm,
        s.s2p_mm,
        s.recall_pct,
        s.precision_pct,
        s.f1_pct,
        opt(s.iou),
        opt(s.normal_consistency),
        opt2(s.gt_chamfer_mm),
        opt2(s.gt_f1_pct)
    );
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The split and frames unif-train writes are read back; a model from
    /// elsewhere gives the default (the manifest's split), and a split that
    /// does not parse is said, not silently replaced.
    #[test]
    fn a_models_training_split_and_frames_are_read_from_its_metadata() {
        let meta = serde_json::json!({
            "config": {"split": {"stride": 1, "seed": 7}},
            "frames": ["walk_0000", "walk_0001"],
        });
        let t = TrainedOn::from_metadata(&meta);
        let split = t.split.expect("a split");
        assert_eq!(split.stride, 1);
        assert_eq!(t.frames, ["walk_0000", "walk_0001"]);
        assert_eq!(t.warning, None);
        let none = TrainedOn::from_metadata(&serde_json::json!({"config": {"split": null}}));
        assert_eq!(none, TrainedOn::default());
        assert_eq!(
            TrainedOn::from_metadata(&serde_json::json!({})),
            TrainedOn::default()
        );
        let bad = TrainedOn::from_metadata(&serde_json::json!({"config": {"split": 3}}));
        assert!(bad.split.is_none() && bad.warning.is_some_and(|w| w.contains("config.split")));
        assert_eq!(t.protocol, SplitProtocol::Clips);
        for (kind, protocol) in [
            ("clothseq", SplitProtocol::ClothSeq),
            ("sequence", SplitProtocol::Clips),
            ("cape", SplitProtocol::Clips),
        ] {
            let meta = serde_json::json!({"config": {"data": {"kind": kind}}});
            assert_eq!(TrainedOn::from_metadata(&meta).protocol, protocol, "{kind}");
        }
    }

    #[test]
    fn eval_settings_are_checked_naming_the_flag() {
        for (cfg, flag) in [
            (
                EvalConfig {
                    tau_mm: f64::NAN,
                    ..Default::default()
                },
                "--tau-mm",
            ),
            (
                EvalConfig {
                    points: 0,
                    ..Default::default()
                },
                "--points",
            ),
            (
                EvalConfig {
                    points: MAX_EVAL_POINTS + 1,
                    ..Default::default()
                },
                "--points",
            ),
            (
                EvalConfig {
                    iou_points: usize::MAX,
                    ..Default::default()
                },
                "--iou-points",
            ),
            (
                EvalConfig {
                    resolution: 48,
                    ..Default::default()
                },
                "--resolution 48",
            ),
        ] {
            let e = cfg.validate().unwrap_err();
            assert!(e.starts_with(flag), "{e}");
        }
        EvalConfig::default().validate().unwrap();
        EvalConfig {
            resolution: 16,
            ..Default::default()
        }
        .validate()
        .unwrap();
    }
    use glam::Vec3;
    use unif_mesh::{AnalyticField, extract_mesh};

    /// One packed model serves every pose's IoU: its inside flags are the
    /// sign of unif-core's reference field (away from the zero level) in
    /// each pose, and a split's frames see both sides.
    #[test]
    fn one_packed_model_gives_each_poses_occupancy() {
        use unif_core::fixtures::{points_near_joints, pose};
        use unif_core::init::{InitConfig, init_model};
        let s = unif_core::Skeleton::smpl_mean();
        let t = unif_core::PartTable::smpl(&s).unwrap();
        let model = init_model(
            s,
            t,
            &InitConfig {
                radius: 0.07,
                ..Default::default()
            },
        );
        let packed = CpuModel::new(&model);
        for seed in [1, 2] {
            let p = pose(seed, 0.4);
            let posed = model.pose(&p).unwrap();
            let pts = points_near_joints(&model, &p, 400, seed, 0.08);
            let inside = model_occupancy(&packed, &posed, &pts).unwrap();
            let mut sides = [0usize; 2];
            for (x, &got) in pts.iter().zip(&inside) {
                let f = posed.evaluate(*x).sdf;
                if f.abs() > 1e-3 {
                    assert_eq!(got, f < 0.0, "pose {seed}, point {x}: F = {f}");
                    sides[usize::from(got)] += 1;
                }
            }
            assert!(sides[0] > 20 && sides[1] > 20, "{sides:?}");
        }
    }

    /// A sphere meshed in a box that holds it is closed; in a box that cuts
    /// it, its open edges count what was cut off, and eval warns.
    #[test]
    fn a_box_that_cuts_the_surface_is_reported() {
        let mut field = AnalyticField {
            parts: vec![Box::new(|p: Vec3| p.length() - 0.3)],
            union_k: 200.0,
        };
        let cfg = MeshConfig {
            resolution: 32,
            coarse_resolution: 8,
            ..Default::default()
        };
        let holds = Aabb::around(&[Vec3::ZERO], 0.4);
        let (closed, _) = extract_mesh(&mut field, holds, &cfg).unwrap();
        assert_eq!(closed.boundary_edge_count(), 0);
        assert!(clipping_warning(0, 0).is_none());
        // The body box of a point off-centre, grown to a "scan" beyond it.
        let cuts = Aabb::around(&[Vec3::new(0.0, 0.25, 0.0)], 0.2);
        let (open, _) = extract_mesh(&mut field, cuts, &cfg).unwrap();
        let clipped = open.boundary_edge_count();
        assert!(clipped > 10, "{clipped}");
        let w = clipping_warning(7, clipped).unwrap();
        assert!(
            w.contains("frame 7") && w.contains(&clipped.to_string()),
            "{w}"
        );
        let grown = cuts.union(&Aabb::around(&[Vec3::ZERO], 0.3 + SCAN_MARGIN_M));
        assert!(grown.min.y < cuts.min.y && grown.max.y >= cuts.max.y);
        let (whole, _) = extract_mesh(&mut field, grown, &cfg).unwrap();
        assert_eq!(
            whole.boundary_edge_count(),
            0,
            "the grown box holds the sphere"
        );
    }
}
