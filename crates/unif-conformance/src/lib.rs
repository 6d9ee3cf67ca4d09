//! The ports of the UNIF model behind one interface, for the conformance
//! suite (`tests/conformance.rs`): each evaluates a model in a pose at world
//! points and returns F, the part values f_n and, where the port computes
//! them, ∇ₓF and ∇ₓf_n (world frame, metres). The suite runs one table of
//! cases against all of them and compares each with the unif-core
//! reference ([`reference`], the ground truth, not itself a port).

use burn::tensor::{Device, Tensor, TensorData};
use glam::Vec3;
use unif_core::{Pose, UnifModel};
use unif_mesh::{CpuModel, UnionField, all_parts};
use unif_train::frame::{FrameConstants, FrameTensors, padded_groups};
use unif_train::net::{FrameInput, NetSpec, UnifNet};

/// What a port returns for B points of a model with P parts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PortValues {
    /// F per point `[B]`.
    pub sdf: Vec<f32>,
    /// f_n, point-major `[B][P]`.
    pub parts: Vec<f32>,
    /// ∇ₓF `[B][3]`, if the port computes it.
    pub grad: Option<Vec<f32>>,
    /// ∇ₓf_n `[B][P][3]`, if the port computes it.
    pub part_grad: Option<Vec<f32>>,
}

/// The ports, in the order the suite reports them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Port {
    /// unif-train's part MLPs as a composite of burn ops (Flex, CPU).
    BurnComposite,
    /// unif-train's fused CPU op (hand-written forward and tangents).
    FusedCpu,
    /// unif-train's fused op on burn's wgpu backend (its CubeCL kernels;
    /// lavapipe in CI).
    FusedGpu,
    /// `unif_mesh::CpuField` (batched, blocked; values only).
    CpuField,
    /// `shaders/union_sdf.wgsl` through wgpu with the weights staged in
    /// workgroup memory, the GPU way (lavapipe in CI; values only).
    WgslWorkgroup,
    /// The same shader with the weights fetched from a texture, the way it
    /// runs on CPU rasterisers such as lavapipe (values only).
    WgslTexture,
}

impl Port {
    /// Every port.
    pub const ALL: [Port; 6] = [
        Port::BurnComposite,
        Port::FusedCpu,
        Port::FusedGpu,
        Port::CpuField,
        Port::WgslWorkgroup,
        Port::WgslTexture,
    ];

    /// The port's name in test output and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Port::BurnComposite => "burn composite",
            Port::FusedCpu => "fused CPU op",
            Port::FusedGpu => "fused GPU op (wgpu)",
            Port::CpuField => "unif-mesh CpuField",
            Port::WgslWorkgroup => "WGSL field, workgroup",
            Port::WgslTexture => "WGSL field, texture",
        }
    }
}

/// The unif-core reference.
pub fn reference(model: &UnifModel, pose: &Pose, points: &[Vec3]) -> PortValues {
    let posed = model.pose(pose).expect("a fixture pose");
    let mut out = PortValues {
        grad: Some(Vec::new()),
        part_grad: Some(Vec::new()),
        ..Default::default()
    };
    for &x in points {
        let e = posed.evaluate(x);
        out.sdf.push(e.sdf);
        out.grad
            .as_mut()
            .expect("set above")
            .extend(e.gradient.to_array());
        for p in &e.parts {
            out.parts.push(p.sdf);
            out.part_grad
                .as_mut()
                .expect("set above")
                .extend(p.gradient.to_array());
        }
    }
    out
}

/// unif-mesh's CPU field, every part at every point.
pub fn cpu_field(model: &UnifModel, pose: &Pose, points: &[Vec3]) -> PortValues {
    let posed = model.pose(pose).expect("a fixture pose");
    let packed = CpuModel::new(model);
    let masks = vec![all_parts(model.part_count()); points.len()];
    let v = packed
        .field(&posed)
        .evaluate(points, &masks)
        .expect("the CPU field evaluates");
    PortValues {
        sdf: v.sdf,
        parts: v.parts,
        ..Default::default()
    }
}

/// The WGSL field on an open pipeline of this model.
pub fn wgsl(
    pipeline: &mut unif_gpu::SdfPipeline,
    model: &UnifModel,
    pose: &Pose,
    points: &[Vec3],
) -> PortValues {
    let posed = model.pose(pose).expect("a fixture pose");
    pipeline.set_pose(&posed).expect("the pose uploads");
    let masks = vec![all_parts(model.part_count()); points.len()];
    let v = pipeline
        .evaluate(points, &masks)
        .expect("the WGSL field evaluates");
    PortValues {
        sdf: v.sdf,
        parts: v.parts,
        ..Default::default()
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data")
}

/// unif-train's forward pass on the CPU (Flex): the composite of burn ops,
/// or the fused CPU ops (part MLPs and APS).
pub fn burn(model: &UnifModel, pose: &Pose, points: &[Vec3], fused: bool) -> PortValues {
    burn_on(&Device::flex(), model, pose, points, fused)
}

/// unif-train's forward pass on `device` (Flex, or wgpu: there the fused
/// MLP op runs its CubeCL kernels and APS is the composite).
pub fn burn_on(
    device: &Device,
    model: &UnifModel,
    pose: &Pose,
    points: &[Vec3],
    fused: bool,
) -> PortValues {
    let device = device.clone();
    let net = UnifNet::from_core(model, true, &device);
    let spec = NetSpec {
        parts: model.part_count(),
        groups: padded_groups(&model.parts),
        sdf_arch: model.sdf.arch.clone(),
        projector_arch: model.projector.arch.clone(),
        options: model.options.clone(),
        weight_norm: true,
        fused,
        // The fused APS op runs on the CPU backend only.
        fused_aps: fused && unif_train::device::is_cpu(&device),
        // Values only here: the losses are not evaluated.
        fused_losses: false,
        fused_negligible_gradient: unif_train::fused_kernel::NEGLIGIBLE_GRADIENT,
    };
    let normals = unif_core::parts::section_normals(&model.skeleton, &model.parts);
    let c = FrameConstants::new(&model.skeleton, &model.parts, pose, &normals)
        .expect("frame constants");
    let flat: Vec<f32> = points.iter().flat_map(|p| p.to_array()).collect();
    let frame = FrameInput {
        constants: FrameTensors::new(&c, &device),
        points: Tensor::from_data(TensorData::new(flat, [points.len(), 3]), &device),
    };
    let o = net
        .forward(&spec, &[frame])
        .into_iter()
        .next()
        .expect("one frame out");
    let (b, p) = (points.len(), model.part_count());
    let f = to_vec(o.part_sdf); // [P, B]
    let g = [
        to_vec(o.part_grad.x),
        to_vec(o.part_grad.y),
        to_vec(o.part_grad.z),
    ];
    let ug = [to_vec(o.grad.x), to_vec(o.grad.y), to_vec(o.grad.z)];
    let mut out = PortValues {
        sdf: to_vec(o.sdf),
        parts: Vec::with_capacity(b * p),
        grad: Some(Vec::with_capacity(b * 3)),
        part_grad: Some(Vec::with_capacity(b * p * 3)),
    };
    for i in 0..b {
        out.grad
            .as_mut()
            .expect("set above")
            .extend(ug.iter().map(|c| c[i]));
        for n in 0..p {
            out.parts.push(f[n * b + i]);
            out.part_grad
                .as_mut()
                .expect("set above")
                .extend(g.iter().map(|c| c[n * b + i]));
        }
    }
    out
}
