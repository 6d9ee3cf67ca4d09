//! The union SDF on the CPU, values only, over all cores (rayon): the
//! unif-core reference evaluator without its tangents, as a
//! [`unif_gpu::UnionField`] for extraction and as an inside test for IoU.

use glam::Vec3;
use rayon::prelude::*;
use unif_core::PosedModel;
use unif_gpu::evaluator::{SKIPPED, masked_soft_union};
use unif_gpu::{FieldValues, GpuError, UnionField};

/// f_n at a world point (metres), without gradients.
pub fn part_value(posed: &PosedModel<'_>, part: usize, point_in_world: Vec3) -> f32 {
    let (x, _) = posed.canonical_point(part, point_in_world);
    let latent = &posed.latents[part];
    let mut input = Vec::with_capacity(3 + latent.len());
    input.extend_from_slice(&x.to_array());
    input.extend_from_slice(latent);
    posed.model.sdf.forward(part, &input, &[]).0[0]
}

/// F at a world point (metres): the soft union of every part.
pub fn union_value(posed: &PosedModel<'_>, point_in_world: Vec3) -> f32 {
    let parts = posed.model.part_count();
    let values: Vec<f32> = (0..parts)
        .map(|n| part_value(posed, n, point_in_world))
        .collect();
    masked_soft_union(
        &values,
        unif_gpu::evaluator::all_parts(parts),
        posed.model.options.union_k,
    )
    .0
}

/// Parallel CPU field (same values as `unif_gpu::CpuField`).
pub struct ParallelCpuField<'a, 'm> {
    pub posed: &'a PosedModel<'m>,
}

impl UnionField for ParallelCpuField<'_, '_> {
    fn part_count(&self) -> usize {
        self.posed.model.part_count()
    }

    fn union_k(&self) -> f32 {
        self.posed.model.options.union_k
    }

    fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, GpuError> {
        let parts = self.part_count();
        let k = self.union_k();
        let posed = self.posed;
        let rows: Vec<(Vec<f32>, f32, u32)> = points
            .par_iter()
            .zip(masks)
            .map(|(&x, &m)| {
                let values: Vec<f32> = (0..parts)
                    .map(|n| {
                        if m & (1 << n) != 0 {
                            part_value(posed, n, x)
                        } else {
                            SKIPPED
                        }
                    })
                    .collect();
                let (f, l) = masked_soft_union(&values, m, k);
                (values, f, l)
            })
            .collect();
        let mut out = FieldValues {
            sdf: Vec::with_capacity(points.len()),
            label: Vec::with_capacity(points.len()),
            parts: Vec::with_capacity(points.len() * parts),
        };
        for (v, f, l) in rows {
            out.parts.extend(v);
            out.sdf.push(f);
            out.label.push(l);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::init::{InitConfig, init_model};
    use unif_core::{PartTable, Pose, Skeleton};

    #[test]
    fn matches_the_reference_cpu_field() {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        let model = init_model(s, t, &InitConfig::default());
        let mut pose = Pose::rest(24);
        pose.local_axis_angles[16] = Vec3::new(0.0, 0.0, -0.8);
        let posed = model.pose(&pose).unwrap();
        let pts: Vec<Vec3> = (0..40)
            .map(|i| Vec3::new(0.03 * i as f32 - 0.6, 0.2 + 0.01 * i as f32, 0.05))
            .collect();
        let masks = vec![unif_gpu::evaluator::all_parts(20); pts.len()];
        let a = ParallelCpuField { posed: &posed }
            .evaluate(&pts, &masks)
            .unwrap();
        let b = unif_gpu::CpuField { posed: &posed }
            .evaluate(&pts, &masks)
            .unwrap();
        for (x, y) in a.sdf.iter().zip(&b.sdf) {
            assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        }
        assert_eq!(a.label, b.label);
        for (i, &p) in pts.iter().enumerate() {
            assert!((union_value(&posed, p) - posed.sdf(p).0).abs() < 1e-6);
            assert!((a.sdf[i] - union_value(&posed, p)).abs() < 1e-6);
        }
    }
}
