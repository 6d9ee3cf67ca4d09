//! Pose-dependent constants of one training frame, computed with unif-core
//! on the CPU and uploaded as tensors: part frames, padded APS groups, pose
//! conditions, limit points and section normals.
//!
//! Shapes use P parts and G = [`padded_groups`] groups per part (the
//! skeleton's most; parts with fewer are padded with identity groups: φ = 0,
//! zero axes, so they contribute nothing).

use burn::tensor::{Device, Int, Tensor, TensorData};
use glam::Vec3;
use unif_core::aps::chord_axes;
use unif_core::condition::pose_conditions;
use unif_core::parts::{limit_points, local_groups, part_frames};
use unif_core::{PartTable, Pose, Skeleton};

/// Groups per part after padding: the part table's most (SMPL's spine3
/// part has 4), at least 1; [`PartTable::new`] keeps it within
/// `unif_core::limits::MAX_APS_GROUPS`.
pub fn padded_groups(table: &PartTable) -> usize {
    table.max_groups().max(1)
}

/// Per-frame constants on the CPU (f32, row-major).
#[derive(Debug, Clone)]
pub struct FrameConstants {
    /// P, the number of parts.
    pub parts: usize,
    /// G, groups per part after padding ([`padded_groups`]).
    pub groups: usize,
    /// R_n row-major `[P][3][3]` (world from part).
    pub rotation: Vec<f32>,
    /// t_n `[P][3]`, metres.
    pub translation: Vec<f32>,
    /// APS groups, part-local: Q, a_s, a_n, C, unit axis of φ `[P][G][3]`.
    pub q: Vec<f32>,
    /// a_s `[P][G][3]`.
    pub a_s: Vec<f32>,
    /// a_n `[P][G][3]`.
    pub a_n: Vec<f32>,
    /// C, the shared joint `[P][G][3]`.
    pub c: Vec<f32>,
    /// Unit axis of φ `[P][G][3]` (x when φ = 0, zero for padding).
    pub axis: Vec<f32>,
    /// |φ| `[P][G]` (0 for padding).
    pub angle: Vec<f32>,
    /// Ordered-pair indices (n, m) and (m, n) `[P][G]` (0 for padding).
    pub pair: Vec<i64>,
    /// Index of the reverse pair (m, n) `[P][G]` (0 for padding).
    pub reverse_pair: Vec<i64>,
    /// Pose condition c_n `[P][12P]`.
    pub condition: Vec<f32>,
    /// Limit points in the part frame `[P][G][3]` (part n's k-th adjacent
    /// joint; padding where the mask is 0).
    pub limit_points: Vec<f32>,
    /// Section normals at the limit points `[P][G][3]`, part frame.
    pub section_normals: Vec<f32>,
    /// 1 where part n has its k-th limit point, 0 for padding `[P][G]`.
    pub limit_mask: Vec<f32>,
}

impl FrameConstants {
    /// Computes everything for one pose. `section_normals` are the rest-pose
    /// normals from [`unif_core::parts::section_normals`] (one per limit point).
    pub fn new(
        skeleton: &Skeleton,
        table: &PartTable,
        pose: &Pose,
        section_normals: &[Vec3],
    ) -> Result<Self, unif_core::skeleton::SkeletonError> {
        let posed = skeleton.forward_kinematics(pose)?;
        let frames = part_frames(skeleton, table, &posed);
        let groups = local_groups(skeleton, table, &posed, &frames);
        let conditions = pose_conditions(table, &posed, &frames);
        let limits = limit_points(table, &posed, &frames);
        let p = table.part_count();
        let g_pad = padded_groups(table);
        let pg3 = p * g_pad * 3;
        let mut out = Self {
            parts: p,
            groups: g_pad,
            rotation: Vec::with_capacity(p * 9),
            translation: Vec::with_capacity(p * 3),
            q: vec![0.0; pg3],
            a_s: vec![0.0; pg3],
            a_n: vec![0.0; pg3],
            c: vec![0.0; pg3],
            axis: vec![0.0; pg3],
            angle: vec![0.0; p * g_pad],
            pair: vec![0; p * g_pad],
            reverse_pair: vec![0; p * g_pad],
            condition: conditions.concat(),
            limit_points: vec![0.0; pg3],
            section_normals: vec![0.0; pg3],
            limit_mask: vec![0.0; p * g_pad],
        };
        for (n, f) in frames.iter().enumerate() {
            for r in 0..3 {
                out.rotation.extend_from_slice(&[
                    f.rotation.x_axis[r],
                    f.rotation.y_axis[r],
                    f.rotation.z_axis[r],
                ]);
            }
            out.translation.extend_from_slice(&f.translation.to_array());
            for (g, lg) in groups[n].iter().enumerate() {
                let (q, a_s, a_n) = chord_axes(lg);
                let i = (n * g_pad + g) * 3;
                out.q[i..i + 3].copy_from_slice(&q.to_array());
                out.a_s[i..i + 3].copy_from_slice(&a_s.to_array());
                out.a_n[i..i + 3].copy_from_slice(&a_n.to_array());
                out.c[i..i + 3].copy_from_slice(&lg.c.to_array());
                let angle = lg.phi.length();
                let axis = if angle > 0.0 { lg.phi / angle } else { Vec3::X };
                out.axis[i..i + 3].copy_from_slice(&axis.to_array());
                out.angle[n * g_pad + g] = angle;
                out.pair[n * g_pad + g] = lg.pair as i64;
                out.reverse_pair[n * g_pad + g] = lg.reverse_pair as i64;
            }
        }
        let mut slot = vec![0usize; p];
        for (l, normal) in limits.iter().zip(section_normals) {
            let k = slot[l.part];
            slot[l.part] += 1;
            let i = (l.part * g_pad + k) * 3;
            out.limit_points[i..i + 3].copy_from_slice(&l.point_in_part.to_array());
            out.section_normals[i..i + 3].copy_from_slice(&normal.to_array());
            out.limit_mask[l.part * g_pad + k] = 1.0;
        }
        Ok(out)
    }

    /// Per part: R (row-major) then t, `[P, 12]` (the fused APS op's pose).
    pub fn packed_pose(&self) -> Vec<f32> {
        (0..self.parts)
            .flat_map(|n| {
                self.rotation[n * 9..n * 9 + 9]
                    .iter()
                    .chain(&self.translation[n * 3..n * 3 + 3])
                    .copied()
            })
            .collect()
    }

    /// Per part and group: q, a_s, a_n, c, axis, θ, `[P, G, 16]` (the fused
    /// APS op's groups).
    pub fn packed_groups(&self) -> Vec<f32> {
        (0..self.parts * self.groups)
            .flat_map(|i| {
                let v = |f: &[f32]| f[3 * i..3 * i + 3].to_vec();
                [
                    v(&self.q),
                    v(&self.a_s),
                    v(&self.a_n),
                    v(&self.c),
                    v(&self.axis),
                    vec![self.angle[i]],
                ]
                .concat()
            })
            .collect()
    }
}

/// Vector quantities as three component tensors of one shape.
#[derive(Debug, Clone)]
pub struct V3<const D: usize> {
    /// x components.
    pub x: Tensor<D>,
    /// y components.
    pub y: Tensor<D>,
    /// z components.
    pub z: Tensor<D>,
}

impl<const D: usize> V3<D> {
    /// Componentwise dot product.
    pub fn dot(&self, o: &V3<D>) -> Tensor<D> {
        self.x.clone() * o.x.clone() + self.y.clone() * o.y.clone() + self.z.clone() * o.z.clone()
    }
    /// Componentwise cross product.
    pub fn cross(&self, o: &V3<D>) -> V3<D> {
        V3 {
            x: self.y.clone() * o.z.clone() - self.z.clone() * o.y.clone(),
            y: self.z.clone() * o.x.clone() - self.x.clone() * o.z.clone(),
            z: self.x.clone() * o.y.clone() - self.y.clone() * o.x.clone(),
        }
    }
    /// Componentwise sum.
    pub fn add(&self, o: &V3<D>) -> V3<D> {
        V3 {
            x: self.x.clone() + o.x.clone(),
            y: self.y.clone() + o.y.clone(),
            z: self.z.clone() + o.z.clone(),
        }
    }
    /// Componentwise difference.
    pub fn sub(&self, o: &V3<D>) -> V3<D> {
        V3 {
            x: self.x.clone() - o.x.clone(),
            y: self.y.clone() - o.y.clone(),
            z: self.z.clone() - o.z.clone(),
        }
    }
    /// Component-wise product with a scalar field (broadcast).
    pub fn scale(&self, s: &Tensor<D>) -> V3<D> {
        V3 {
            x: self.x.clone() * s.clone(),
            y: self.y.clone() * s.clone(),
            z: self.z.clone() * s.clone(),
        }
    }
    /// Each component summed over `dim` (kept as size 1).
    pub fn sum_dim(&self, dim: usize) -> V3<D> {
        V3 {
            x: self.x.clone().sum_dim(dim),
            y: self.y.clone().sum_dim(dim),
            z: self.z.clone().sum_dim(dim),
        }
    }
    /// Squared length, `self · self`.
    pub fn norm_sq(&self) -> Tensor<D> {
        self.dot(self)
    }
}

/// [`FrameConstants`] as tensors, shaped for broadcasting against point
/// fields of shape `[P, G, B]` (groups) or `[P, B]` (parts).
#[derive(Debug, Clone)]
pub struct FrameTensors {
    /// R_n entries `r[i][j]`, each `[P, 1]`.
    pub rotation: [[Tensor<2>; 3]; 3],
    /// t_n components, each `[P, 1]`.
    pub translation: V3<2>,
    /// Group constants, each component `[P, G, 1]`.
    pub q: V3<3>,
    /// a_s, each component `[P, G, 1]`.
    pub a_s: V3<3>,
    /// a_n, each component `[P, G, 1]`.
    pub a_n: V3<3>,
    /// C, each component `[P, G, 1]`.
    pub c: V3<3>,
    /// Unit axis of φ, each component `[P, G, 1]`.
    pub axis: V3<3>,
    /// `[P, G, 1]`
    pub angle: Tensor<3>,
    /// `[P·G]` indices.
    pub pair: Tensor<1, Int>,
    /// `[P·G]` indices of the reverse pairs.
    pub reverse_pair: Tensor<1, Int>,
    /// `[P, 1, 12P]`
    pub condition: Tensor<3>,
    /// Limit points `[P, G, 3]` (part frame).
    pub limit_points: Tensor<3>,
    /// Section normals `[P, G, 3]`, part frame.
    pub section_normals: Tensor<3>,
    /// 1 where part n has its k-th limit point `[P, G]`.
    pub limit_mask: Tensor<2>,
    /// The part frames packed for the fused APS op `[P, 12]`
    /// ([`crate::fused_aps`]: R row-major, then t; world, metres).
    pub pose: Tensor<2>,
    /// The APS groups packed for the fused APS op `[P, G, 16]`
    /// (q, a_s, a_n, c, axis, θ; part-local).
    pub aps_groups: Tensor<3>,
}

fn components(v: &[f32], shape: [usize; 3], device: &Device) -> V3<3> {
    let t = Tensor::<4>::from_data(
        TensorData::new(v.to_vec(), [shape[0], shape[1], shape[2], 3]),
        device,
    );
    let mut c = t.chunk(3, 3).into_iter().map(|c| c.squeeze_dim::<3>(3));
    V3 {
        x: c.next().expect("x"),
        y: c.next().expect("y"),
        z: c.next().expect("z"),
    }
}

impl FrameTensors {
    /// Uploads the constants to `device`.
    pub fn new(c: &FrameConstants, device: &Device) -> Self {
        let p = c.parts;
        let g = c.groups;
        let rot = Tensor::<3>::from_data(TensorData::new(c.rotation.clone(), [p, 3, 3]), device);
        let entry = |i: usize, j: usize| {
            rot.clone()
                .slice([0..p, i..i + 1, j..j + 1])
                .reshape([p, 1])
        };
        let t = components(&c.translation, [p, 1, 1], device);
        Self {
            rotation: [
                [entry(0, 0), entry(0, 1), entry(0, 2)],
                [entry(1, 0), entry(1, 1), entry(1, 2)],
                [entry(2, 0), entry(2, 1), entry(2, 2)],
            ],
            translation: V3 {
                x: t.x.reshape([p, 1]),
                y: t.y.reshape([p, 1]),
                z: t.z.reshape([p, 1]),
            },
            q: components(&c.q, [p, g, 1], device),
            a_s: components(&c.a_s, [p, g, 1], device),
            a_n: components(&c.a_n, [p, g, 1], device),
            c: components(&c.c, [p, g, 1], device),
            axis: components(&c.axis, [p, g, 1], device),
            angle: Tensor::from_data(TensorData::new(c.angle.clone(), [p, g, 1]), device),
            pair: Tensor::from_data(TensorData::new(c.pair.clone(), [p * g]), device),
            reverse_pair: Tensor::from_data(
                TensorData::new(c.reverse_pair.clone(), [p * g]),
                device,
            ),
            condition: Tensor::from_data(
                TensorData::new(c.condition.clone(), [p, 1, c.condition.len() / p]),
                device,
            ),
            limit_points: Tensor::from_data(
                TensorData::new(c.limit_points.clone(), [p, g, 3]),
                device,
            ),
            section_normals: Tensor::from_data(
                TensorData::new(c.section_normals.clone(), [p, g, 3]),
                device,
            ),
            limit_mask: Tensor::from_data(TensorData::new(c.limit_mask.clone(), [p, g]), device),
            pose: Tensor::from_data(
                TensorData::new(c.packed_pose(), [p, crate::fused_aps::POSE_FLOATS]),
                device,
            ),
            aps_groups: Tensor::from_data(
                TensorData::new(c.packed_groups(), [p, g, crate::fused_aps::GROUP_FLOATS]),
                device,
            ),
        }
    }
}
