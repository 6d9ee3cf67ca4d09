//! The union SDF on the CPU: [`CpuField`] (batched per part, blocked
//! matmuls, rayon over blocks) and [`ReferenceField`] (the unif-core
//! per-point reference evaluator, its ground truth).
//!
//! [`CpuField`] gathers, for each part, the points whose mask selects it,
//! in blocks of [`BLOCK`] points; a block goes through APS (unif-core's
//! `canonical_point`) and then the part's MLP as `[points × in] · [in ×
//! out]` products with a register tile of [`TILE_POINTS`] points ×
//! [`TILE_OUTPUTS`] outputs, values only (no tangents). Each output is summed
//! over the inputs in the same order as `GroupedMlp::forward` (no fused
//! multiply-add); Softplus is unif-core's branch-free `fast_math` version
//! ([`softplus_fast`], relative error < 5·10⁻⁷), so F agrees with the
//! reference within 1e-5 m (tested; measured in the benchmark), and a
//! point's value does not depend on the batch it is evaluated in.

use glam::Vec3;
use rayon::prelude::*;
use unif_core::mlp::GroupedMlp;
use unif_core::{PosedModel, UnifModel};

use crate::MeshError;
use crate::field::{FieldValues, SKIPPED, UnionField, check_lengths, masked_soft_union};

/// Points per rayon job (one part).
pub const BLOCK: usize = 64;
/// Points sharing each weight load in the matmul micro-kernel.
pub const TILE_POINTS: usize = 4;
/// Outputs per accumulator tile (two SSE registers per point).
pub const TILE_OUTPUTS: usize = 8;

/// One part's layer with outputs padded to a multiple of [`TILE_OUTPUTS`].
struct PackedLayer {
    in_dim: usize,
    out_dim: usize,
    out_pad: usize,
    skip: bool,
    activation: bool,
    /// `[in][out_pad]`, padding columns zero.
    weight: Vec<f32>,
    /// `[out_pad]`.
    bias: Vec<f32>,
}

fn pack_part(mlp: &GroupedMlp, part: usize) -> Vec<PackedLayer> {
    let last = mlp.layers.len() - 1;
    mlp.layers
        .iter()
        .enumerate()
        .map(|(l, layer)| {
            let (i, o) = (layer.in_dim, layer.out_dim);
            let out_pad = o.div_ceil(TILE_OUTPUTS) * TILE_OUTPUTS;
            let w = &layer.weight[part * i * o..(part + 1) * i * o];
            let mut weight = vec![0.0; i * out_pad];
            for r in 0..i {
                weight[r * out_pad..r * out_pad + o].copy_from_slice(&w[r * o..(r + 1) * o]);
            }
            let mut bias = vec![0.0; out_pad];
            bias[..o].copy_from_slice(&layer.bias[part * o..(part + 1) * o]);
            PackedLayer {
                in_dim: i,
                out_dim: o,
                out_pad,
                skip: mlp.arch.skip_layers.contains(&l),
                activation: l < last,
                weight,
                bias,
            }
        })
        .collect()
}

/// Softplus(β) value, branch-free so that loops over it vectorise:
/// `unif_core::fast_math::softplus` (relative error below
/// `fast_math::SOFTPLUS_REL_ERR` = 5·10⁻⁷, tested there once), the same
/// function the fused training kernel uses.
#[inline]
pub fn softplus_fast(x: f32, beta: f32) -> f32 {
    unif_core::fast_math::softplus(x, beta)
}

/// `y[p] = b + h[p]·W` for a block (rows of `stride` values, the first
/// `layer.in_dim` used); `points` is a multiple of [`TILE_POINTS`]. Kept
/// out of line so that the tile loops vectorise on their own.
#[inline(never)]
fn layer_forward(
    layer: &PackedLayer,
    h: &[f32],
    stride: usize,
    points: usize,
    beta: f32,
) -> Vec<f32> {
    let o_pad = layer.out_pad;
    let i_dim = layer.in_dim;
    let mut y = vec![0.0f32; points * o_pad];
    for p0 in (0..points).step_by(TILE_POINTS) {
        let rows: [&[f32]; TILE_POINTS] =
            std::array::from_fn(|q| &h[(p0 + q) * stride..(p0 + q) * stride + i_dim]);
        for o0 in (0..o_pad).step_by(TILE_OUTPUTS) {
            let acc = tile(&layer.weight, &layer.bias, &rows, i_dim, o_pad, o0);
            for (q, a) in acc.iter().enumerate() {
                y[(p0 + q) * o_pad + o0..(p0 + q) * o_pad + o0 + TILE_OUTPUTS].copy_from_slice(a);
            }
        }
    }
    if layer.activation {
        for v in &mut y {
            *v = softplus_fast(*v, beta);
        }
    }
    y
}

/// One register tile: [`TILE_POINTS`] rows × outputs `o0..o0 +
/// TILE_OUTPUTS`, summed over the inputs in order.
#[inline(always)]
fn tile(
    weight: &[f32],
    bias: &[f32],
    rows: &[&[f32]; TILE_POINTS],
    i_dim: usize,
    o_pad: usize,
    o0: usize,
) -> [[f32; TILE_OUTPUTS]; TILE_POINTS] {
    let b: [f32; TILE_OUTPUTS] = bias[o0..o0 + TILE_OUTPUTS].try_into().expect("padded");
    let mut acc = [b; TILE_POINTS];
    for ii in 0..i_dim {
        let w: &[f32; TILE_OUTPUTS] = weight[ii * o_pad + o0..ii * o_pad + o0 + TILE_OUTPUTS]
            .try_into()
            .expect("padded");
        for q in 0..TILE_POINTS {
            let hv = rows[q][ii];
            for k in 0..TILE_OUTPUTS {
                acc[q][k] += hv * w[k];
            }
        }
    }
    acc
}

/// f_n at a block of world points (at most [`BLOCK`]).
fn part_block(
    posed: &PosedModel<'_>,
    layers: &[PackedLayer],
    part: usize,
    points: &[Vec3],
) -> Vec<f32> {
    let beta = posed.model.sdf.arch.softplus_beta;
    let latent = &posed.latents[part];
    let d_in = 3 + latent.len();
    let n = points.len().div_ceil(TILE_POINTS) * TILE_POINTS;
    // Padding rows repeat the last point (finite, discarded).
    let mut input = vec![0.0f32; n * d_in];
    for p in 0..n {
        let x = points[p.min(points.len() - 1)];
        let c = posed.canonical_point(part, x).0;
        let row = &mut input[p * d_in..(p + 1) * d_in];
        row[..3].copy_from_slice(&c.to_array());
        row[3..].copy_from_slice(latent);
    }
    let inv_sqrt2 = std::f32::consts::FRAC_1_SQRT_2;
    let mut h = input.clone();
    let (mut stride, mut h_dim) = (d_in, d_in);
    for layer in layers {
        if layer.skip {
            let nd = h_dim + d_in;
            let mut cat = vec![0.0f32; n * nd];
            for p in 0..n {
                let dst = &mut cat[p * nd..(p + 1) * nd];
                for (d, s) in dst[..h_dim]
                    .iter_mut()
                    .zip(&h[p * stride..p * stride + h_dim])
                {
                    *d = s * inv_sqrt2;
                }
                for (d, s) in dst[h_dim..]
                    .iter_mut()
                    .zip(&input[p * d_in..(p + 1) * d_in])
                {
                    *d = s * inv_sqrt2;
                }
            }
            h = cat;
            stride = nd;
            h_dim = nd;
        }
        debug_assert_eq!(layer.in_dim, h_dim);
        h = layer_forward(layer, &h, stride, n, beta);
        stride = layer.out_pad;
        h_dim = layer.out_dim;
    }
    (0..points.len()).map(|p| h[p * stride]).collect()
}

/// A model's part networks packed for the CPU field (outputs padded to
/// [`TILE_OUTPUTS`]): made once per model, shared by every pose and batch.
pub struct CpuModel {
    parts: Vec<Vec<PackedLayer>>,
}

impl CpuModel {
    /// Packs the 20 (or however many) part networks of `model`.
    pub fn new(model: &UnifModel) -> Self {
        let parts = (0..model.part_count())
            .into_par_iter()
            .map(|n| pack_part(&model.sdf, n))
            .collect();
        Self { parts }
    }

    /// The field of this model in one pose (`posed` must come from the
    /// model this was packed from).
    pub fn field<'a, 'm>(&'a self, posed: &'a PosedModel<'m>) -> CpuField<'a, 'm> {
        CpuField {
            packed: self,
            posed,
        }
    }
}

/// The union SDF of a posed model on all CPU cores (see the module docs).
pub struct CpuField<'a, 'm> {
    packed: &'a CpuModel,
    posed: &'a PosedModel<'m>,
}

impl UnionField for CpuField<'_, '_> {
    fn part_count(&self) -> usize {
        self.posed.model.part_count()
    }
    fn union_k(&self) -> f32 {
        self.posed.model.options.union_k
    }
    fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, MeshError> {
        check_lengths(points, masks)?;
        let parts = self.part_count();
        let k = self.union_k();
        let posed = self.posed;
        let packed = &self.packed.parts;
        if packed.len() != parts {
            return Err(MeshError::Model(format!(
                "the packed model has {} parts, the posed model {parts}",
                packed.len()
            )));
        }
        // (part, point indices) jobs of at most BLOCK points.
        let mut jobs: Vec<(usize, Vec<u32>)> = Vec::new();
        for n in 0..parts {
            let idx: Vec<u32> = (0..points.len() as u32)
                .filter(|&i| masks[i as usize] & (1 << n) != 0)
                .collect();
            jobs.extend(idx.chunks(BLOCK).map(|c| (n, c.to_vec())));
        }
        let results: Vec<Vec<f32>> = jobs
            .par_iter()
            .map(|(n, idx)| {
                let pts: Vec<Vec3> = idx.iter().map(|&i| points[i as usize]).collect();
                part_block(posed, &packed[*n], *n, &pts)
            })
            .collect();
        let mut values = vec![SKIPPED; points.len() * parts];
        for ((n, idx), r) in jobs.iter().zip(&results) {
            for (&i, &v) in idx.iter().zip(r) {
                values[i as usize * parts + n] = v;
            }
        }
        let (sdf, label): (Vec<f32>, Vec<u32>) = values
            .par_chunks(parts.max(1))
            .zip(masks)
            .map(|(v, &m)| masked_soft_union(v, m, k))
            .unzip();
        Ok(FieldValues {
            sdf,
            label,
            parts: values,
        })
    }
}

/// The unif-core reference evaluator point by point, one thread (the
/// ground truth of the parity tests; slow).
pub struct ReferenceField<'a, 'm> {
    /// The posed model evaluated point by point.
    pub posed: &'a PosedModel<'m>,
}

impl UnionField for ReferenceField<'_, '_> {
    fn part_count(&self) -> usize {
        self.posed.model.part_count()
    }
    fn union_k(&self) -> f32 {
        self.posed.model.options.union_k
    }
    fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, MeshError> {
        check_lengths(points, masks)?;
        let parts = self.part_count();
        let k = self.union_k();
        let mut out = FieldValues::default();
        for (&x, &m) in points.iter().zip(masks) {
            let start = out.parts.len();
            for n in 0..parts {
                out.parts.push(if m & (1 << n) != 0 {
                    self.posed.part_sdf(n, x).sdf
                } else {
                    SKIPPED
                });
            }
            let (f, l) = masked_soft_union(&out.parts[start..], m, k);
            out.sdf.push(f);
            out.label.push(l);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::all_parts;
    use unif_core::Pose;

    /// The shared fixture with the paper's Softplus β = 100, its pose
    /// condition and APS on.
    fn model() -> unif_core::UnifModel {
        unif_core::fixtures::model(&unif_core::fixtures::ModelCase {
            seed: 5,
            width: 64,
            softplus_beta: 100.0,
            ..Default::default()
        })
    }

    #[test]
    fn matches_the_reference_for_any_batch_and_mask() {
        let m = model();
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[16] = Vec3::new(0.0, 0.3, -0.9);
        pose.local_axis_angles[4] = Vec3::new(0.8, 0.0, 0.0);
        pose.root_translation = Vec3::new(0.05, 0.0, -0.1);
        let posed = m.pose(&pose).unwrap();
        assert!(posed.latents.iter().flatten().any(|z| z.abs() > 1e-3));
        let mut rng = unif_core::init::SplitMix64::new(9);
        let pts: Vec<Vec3> = (0..301)
            .map(|_| {
                Vec3::new(
                    rng.uniform() as f32 - 0.5,
                    1.6 * rng.uniform() as f32 - 1.2,
                    0.4 * rng.uniform() as f32 - 0.2,
                )
            })
            .collect();
        let masks: Vec<u32> = (0..pts.len())
            .map(|i| {
                if i % 3 == 0 {
                    all_parts(20)
                } else {
                    (rng.next_u64() as u32 & all_parts(20)) | 1 << (i % 20)
                }
            })
            .collect();
        let packed = CpuModel::new(&m);
        let fast = packed.field(&posed).evaluate(&pts, &masks).unwrap();
        let reference = ReferenceField { posed: &posed }
            .evaluate(&pts, &masks)
            .unwrap();
        assert_eq!(fast.parts.len(), reference.parts.len());
        let worst = fast
            .parts
            .iter()
            .zip(&reference.parts)
            .map(|(a, b)| {
                if *b == SKIPPED {
                    assert_eq!(a, b);
                    0.0
                } else {
                    (a - b).abs()
                }
            })
            .fold(0.0f32, f32::max);
        assert!(worst <= 1e-5, "worst part difference {worst} m");
        unif_core::fixtures::assert_close("CpuField F", &fast.sdf, &reference.sdf, 1e-5);
        // Labels agree except where two parts tie within the tolerance.
        for (i, (a, b)) in fast.label.iter().zip(&reference.label).enumerate() {
            let row = &reference.parts[i * 20..(i + 1) * 20];
            assert!(a == b || (row[*a as usize] - row[*b as usize]).abs() < 2e-5);
        }
        // A different batch (a subset, in another order) gives the same values.
        let sub: Vec<usize> = (0..pts.len()).rev().step_by(7).collect();
        let sp: Vec<Vec3> = sub.iter().map(|&i| pts[i]).collect();
        let sm: Vec<u32> = sub.iter().map(|&i| masks[i]).collect();
        let again = packed.field(&posed).evaluate(&sp, &sm).unwrap();
        for (j, &i) in sub.iter().enumerate() {
            assert_eq!(again.sdf[j], fast.sdf[i]);
        }
        assert!(packed.field(&posed).evaluate(&pts, &masks[1..]).is_err());
    }
}
