//! Host mirrors of the structs in `shaders/union_sdf.wgsl`: `#[repr(C)]`,
//! Pod, explicit padding, sizes checked at compile time against WGSL's
//! storage layout rules (vec4 aligned to 16 bytes).

use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use unif_core::PosedModel;

/// APS groups per part the shader holds (`MAX_GROUPS` in WGSL): the
/// model limit, `unif_core::limits::MAX_APS_GROUPS`.
pub const MAX_GROUPS: usize = unif_core::limits::MAX_APS_GROUPS;
/// Widest layer output a model may have (outputs are padded to a multiple
/// of [`OUT_TILE`]; `MAX_OUT4` vec4s in WGSL).
pub const MAX_WIDTH: usize = 128;
/// vec4 chunks of the widest activation vector, skip concatenation included
/// (`MAX_IN4` in WGSL).
pub const MAX_IN4: usize = 64;
/// Outputs per register tile of `part_sdf`: layer outputs are padded to a
/// multiple of this.
pub const OUT_TILE: usize = 16;
/// vec4s of weights staged in workgroup memory per tile (`TILE_VEC4`).
pub const TILE_VEC4: usize = 512;
/// Parts per model: a point's part mask has 32 bits
/// (`unif_core::limits::MAX_PARTS`).
pub const MAX_PARTS: usize = unif_core::limits::MAX_PARTS;
/// Invocations per workgroup of both entry points.
pub const WORKGROUP_SIZE: u32 = 64;
/// Points per block (workgroup) of `part_sdf`: four per invocation
/// (`BLOCK` in WGSL).
pub const BLOCK: usize = 4 * WORKGROUP_SIZE as usize;
/// log2 of the weight texture's width in texels (`WEIGHT_TEX_SHIFT`): 2048
/// texels, within WebGPU's downlevel 2-D texture limit.
pub const WEIGHT_TEX_SHIFT: u32 = 11;
/// Job value padding a part's last block (`NO_POINT` in WGSL).
pub const NO_POINT: u32 = u32::MAX;

const _: () = assert!(
    MAX_WIDTH.is_multiple_of(4),
    "MAX_WIDTH is a whole number of vec4s"
);

/// The constants `shaders/union_sdf.wgsl` is written against, as WGSL
/// declarations prepended to the file: each limit is defined once, here in
/// Rust (and in `unif_core::limits`), never again in the shader.
pub fn wgsl_prelude() -> String {
    format!(
        "// Prepended by unif_gpu::layout::wgsl_prelude (the Rust side's limits).\n\
         const MAX_GROUPS: u32 = {MAX_GROUPS}u;\n\
         const BLOCK: u32 = {BLOCK}u;\n\
         const MAX_IN4: u32 = {MAX_IN4}u;\n\
         const MAX_OUT4: u32 = {}u;\n\
         const TILE_VEC4: u32 = {TILE_VEC4}u;\n\
         const SKIPPED: f32 = {:e};\n\
         const NO_POINT: u32 = {NO_POINT}u;\n\
         const WEIGHT_TEX_SHIFT: u32 = {WEIGHT_TEX_SHIFT}u;\n",
        MAX_WIDTH / 4,
        unif_mesh::SKIPPED,
    )
}

/// `shaders/union_sdf.wgsl` with [`wgsl_prelude`] in front: what the
/// pipeline compiles.
pub fn union_sdf_source() -> String {
    wgsl_prelude() + include_str!("../../../shaders/union_sdf.wgsl")
}

/// `Params` (uniform).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuParams {
    /// Points in the current dispatch.
    pub point_count: u32,
    /// Blocks (workgroups with work) of `part_sdf`.
    pub block_count: u32,
    /// Parts of the model.
    pub part_count: u32,
    /// Length of the latent code z.
    pub latent_dim: u32,
    /// Layers per part network.
    pub layer_count: u32,
    /// Row of the 2-D dispatch grid: workgroups (`part_sdf`) or invocations
    /// (`soft_union`).
    pub dispatch_row: u32,
    /// Soft-union k, per metre.
    pub union_k: f32,
    /// Softplus β of the part networks.
    pub softplus_beta: f32,
}

/// `Group`: one APS group in part-local coordinates (metres); the `w`
/// lanes hold α_nm, β_nm, α_mn, β_mn.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuGroup {
    /// S (part-local, metres); `w`: α_nm.
    pub s: [f32; 4],
    /// C, the shared joint (part-local, metres); `w`: β_nm.
    pub c: [f32; 4],
    /// N, the neighbour's far end (part-local, metres); `w`: α_mn.
    pub n: [f32; 4],
    /// φ, relative rotation at C as axis-angle (radians); `w`: β_mn.
    pub phi: [f32; 4],
}

/// `PartPose`: world-from-part rotation columns, translation (metres) and
/// the part's APS groups.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuPartPose {
    /// First column of R_n; `w` = 0.
    pub rot_x: [f32; 4],
    /// Second column of R_n; `w` = 0.
    pub rot_y: [f32; 4],
    /// Third column of R_n; `w` = 0.
    pub rot_z: [f32; 4],
    /// t_n, metres; `w` = 1.
    pub translation: [f32; 4],
    /// APS groups in use (0 with APS off).
    pub group_count: u32,
    /// Padding to 16 bytes.
    pub _pad: [u32; 3],
    /// The groups; entries past `group_count` are zero.
    pub groups: [GpuGroup; MAX_GROUPS],
}

/// `Layer`: a packed grouped layer inside the weight buffer (offsets and
/// sizes in vec4s; see `evaluator::pack_weights`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuLayer {
    /// Input chunks (4 rows each).
    pub in4: u32,
    /// Output vec4s (a multiple of `OUT_TILE / 4`).
    pub out4: u32,
    /// Index (in vec4s) of the layer's weights in the weight buffer.
    pub weight_offset: u32,
    /// Index (in vec4s) of the layer's biases in the weight buffer.
    pub bias_offset: u32,
    /// 1 at the skip layer (input `cat(h, x)/√2`), else 0.
    pub skip: u32,
    /// 1 when Softplus follows the layer (every layer but the last), else 0.
    pub activation: u32,
    /// Input chunks staged per tile.
    pub tile4: u32,
    /// Padding to 32 bytes.
    pub _pad: u32,
}

/// `PointResult`: F (metres) and the argmin part.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuPointResult {
    /// F, metres.
    pub sdf: f32,
    /// The argmin part.
    pub label: u32,
}

const _: () = assert!(std::mem::size_of::<GpuParams>() == 32);
const _: () = assert!(std::mem::size_of::<GpuGroup>() == 64);
const _: () = assert!(std::mem::size_of::<GpuPartPose>() == 80 + 64 * MAX_GROUPS);
const _: () = assert!(std::mem::size_of::<GpuLayer>() == 32);
const _: () = assert!(std::mem::size_of::<GpuPointResult>() == 8);

fn v4(v: Vec3, w: f32) -> [f32; 4] {
    [v.x, v.y, v.z, w]
}

/// The pose-dependent part data of a posed model, or the first part whose
/// APS group count exceeds [`MAX_GROUPS`].
pub fn part_poses(posed: &PosedModel<'_>) -> Result<Vec<GpuPartPose>, usize> {
    let model = posed.model;
    let mut out = Vec::with_capacity(posed.frames.len());
    for (part, frame) in posed.frames.iter().enumerate() {
        let mut pose = GpuPartPose::zeroed();
        pose.rot_x = v4(frame.rotation.x_axis, 0.0);
        pose.rot_y = v4(frame.rotation.y_axis, 0.0);
        pose.rot_z = v4(frame.rotation.z_axis, 0.0);
        pose.translation = v4(frame.translation, 1.0);
        if model.options.aps {
            let groups = &posed.groups[part];
            if groups.len() > MAX_GROUPS {
                return Err(part);
            }
            pose.group_count = groups.len() as u32;
            for (slot, g) in pose.groups.iter_mut().zip(groups) {
                let own = model.pair_params[g.pair];
                let other = model.pair_params[g.reverse_pair];
                *slot = GpuGroup {
                    s: v4(g.s, own.alpha),
                    c: v4(g.c, own.beta),
                    n: v4(g.n, other.alpha),
                    phi: v4(g.phi, other.beta),
                };
            }
        }
        out.push(pose);
    }
    Ok(out)
}
