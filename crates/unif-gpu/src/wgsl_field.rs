//! The union SDF evaluated by `shaders/union_sdf.wgsl`: the compute
//! pipeline with one model's weights on the device ([`SdfPipeline`]), that
//! pipeline in one pose as a `unif_mesh::UnionField` ([`GpuField`]), and as
//! a `unif_mesh::ModelField` ([`GpuModelField`]) for `unif_mesh::Mesher`.

use glam::Vec3;
use unif_core::{PosedModel, UnifModel};
use wgpu::util::DeviceExt;

use crate::GpuContext;
use crate::GpuError;
use crate::layout::{
    BLOCK, GpuLayer, GpuParams, GpuPartPose, GpuPointResult, MAX_IN4, MAX_PARTS, MAX_WIDTH,
    NO_POINT, OUT_TILE, TILE_VEC4, WORKGROUP_SIZE, part_poses,
};
use unif_mesh::{
    CpuModelField, FieldChoice, FieldPath, FieldValues, MeshError, ModelField, SKIPPED, UnionField,
    all_parts,
};

/// Most points per dispatch (bounded by the part-value buffer size).
const MAX_CHUNK_POINTS: usize = 1 << 18;

/// Where [`SdfPipeline::evaluate`]'s wall time went, summed over calls
/// (seconds, host clock).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EvalTimings {
    /// Sorting the (point, part) jobs into per-part blocks on the host.
    pub prepare: f64,
    /// Writing the inputs to the device, encoding and submitting (on
    /// lavapipe the passes run inside the submissions, so this holds them).
    pub submit: f64,
    /// Waiting for the device and mapping the results.
    pub device: f64,
    /// Copying the results out and marking the skipped parts.
    pub unpack: f64,
}

/// Where `part_sdf` reads a part's weights from (the shader's
/// `WEIGHTS_FROM_TEXTURE`); both give the same sums in the same order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightSource {
    /// Staged tile by tile in workgroup memory from the weight buffer: the
    /// usual structure on GPUs.
    Workgroup,
    /// Fetched from an Rgba32Float texture of the packed weights: on a CPU
    /// rasteriser (lavapipe in Mesa 22–23), whose workgroup and storage
    /// loads run lane by lane, a texel fetch is a few vector loads.
    Texture,
}

impl WeightSource {
    /// The faster source for this adapter: [`WeightSource::Texture`] on CPU
    /// devices, [`WeightSource::Workgroup`] on everything else.
    pub fn for_adapter(info: &wgpu::AdapterInfo) -> Self {
        if info.device_type == wgpu::DeviceType::Cpu {
            WeightSource::Texture
        } else {
            WeightSource::Workgroup
        }
    }

    /// Both sources.
    pub const ALL: [WeightSource; 2] = [WeightSource::Workgroup, WeightSource::Texture];

    /// Name in reports (`workgroup`, `texture`).
    pub fn name(self) -> &'static str {
        match self {
            WeightSource::Workgroup => "workgroup",
            WeightSource::Texture => "texture",
        }
    }

    /// The source named `s` ([`WeightSource::name`]), if any.
    pub fn parse(s: &str) -> Option<WeightSource> {
        WeightSource::ALL.into_iter().find(|w| w.name() == s)
    }
}

/// The compute pipelines and the weights of one model on the device.
pub struct SdfPipeline {
    ctx: GpuContext,
    part_pipeline: wgpu::ComputePipeline,
    union_pipeline: wgpu::ComputePipeline,
    layers_buf: wgpu::Buffer,
    weights_buf: wgpu::Buffer,
    weights_view: wgpu::TextureView,
    weight_source: WeightSource,
    poses_buf: wgpu::Buffer,
    latents_buf: wgpu::Buffer,
    params: GpuParams,
    parts: usize,
    chunk: Option<ChunkBuffers>,
    posed: bool,
    /// Jobs (point, part) evaluated since creation.
    pub part_evaluations: u64,
    /// Points evaluated since creation.
    pub points_evaluated: u64,
    /// Wall time of the evaluations since creation, by phase.
    pub timings: EvalTimings,
}

struct ChunkBuffers {
    capacity: usize,
    params: wgpu::Buffer,
    points: wgpu::Buffer,
    jobs: wgpu::Buffer,
    blocks: wgpu::Buffer,
    masks: wgpu::Buffer,
    part_values: wgpu::Buffer,
    results: wgpu::Buffer,
    read_values: wgpu::Buffer,
    read_results: wgpu::Buffer,
    part_group: wgpu::BindGroup,
    union_group: wgpu::BindGroup,
}

/// The grouped layers of a model packed for `part_sdf`: (layer table, one
/// flat f32 buffer read as vec4s). Each layer's outputs are padded with zero
/// columns (and zero biases) to a multiple of [`OUT_TILE`]; its rows follow
/// the shader's activation vector: the previous layer's padded outputs (the
/// network input, padded to a multiple of 4, for the first layer) and, for a
/// skip layer, the network input appended at the next multiple of 4, with
/// zero rows at every padding position. Padded activations (Softplus(0) of
/// padding outputs) so meet zero weights, and each sum is the reference's,
/// in its order, plus exact zeros.
pub fn pack_weights(model: &UnifModel) -> Result<(Vec<GpuLayer>, Vec<f32>), GpuError> {
    let mlp = &model.sdf;
    let parts = mlp.parts;
    if parts > MAX_PARTS {
        return Err(GpuError::Model(format!(
            "{parts} parts; the shader holds at most {MAX_PARTS}"
        )));
    }
    if mlp.arch.output_dim != 1 {
        return Err(GpuError::Model(format!(
            "part networks output {} values, not 1",
            mlp.arch.output_dim
        )));
    }
    let input_dim = mlp.arch.input_dim;
    let input4 = input_dim.div_ceil(4);
    let mut table = Vec::with_capacity(mlp.layers.len());
    let mut flat = Vec::new();
    let last = mlp.layers.len() - 1;
    // Row of the packed input vector for each row of the layer's input, as
    // the previous layer left it: (rows in use, rows in the vector).
    let mut prev = (input_dim, input4 * 4);
    for (l, layer) in mlp.layers.iter().enumerate() {
        if layer.out_dim > MAX_WIDTH {
            return Err(GpuError::Model(format!(
                "layer {l} is {}→{}; the shader holds at most {MAX_WIDTH} outputs",
                layer.in_dim, layer.out_dim
            )));
        }
        let skip = mlp.arch.skip_layers.contains(&l);
        // Packed row of each of the layer's input rows.
        let rows: Vec<usize> = if skip {
            if prev.0 + input_dim != layer.in_dim {
                return Err(GpuError::Model(format!(
                    "skip layer {l} takes {} inputs, not {} + {input_dim}",
                    layer.in_dim, prev.0
                )));
            }
            (0..prev.0)
                .chain((0..input_dim).map(|i| prev.1 + i))
                .collect()
        } else {
            if prev.0 != layer.in_dim {
                return Err(GpuError::Model(format!(
                    "layer {l} takes {} inputs, the previous layer gives {}",
                    layer.in_dim, prev.0
                )));
            }
            (0..layer.in_dim).collect()
        };
        let in_rows = if skip { prev.1 + input4 * 4 } else { prev.1 };
        let in4 = in_rows / 4;
        if in4 > MAX_IN4 {
            return Err(GpuError::Model(format!(
                "layer {l} is {}→{}; its input needs {in4} vec4s, the shader holds {MAX_IN4}",
                layer.in_dim, layer.out_dim
            )));
        }
        let (i, o) = (layer.in_dim, layer.out_dim);
        let out_pad = o.div_ceil(OUT_TILE) * OUT_TILE;
        let out4 = out_pad / 4;
        let weight_offset = flat.len() / 4;
        for part in 0..parts {
            let w = &layer.weight[part * i * o..(part + 1) * i * o];
            let mut packed = vec![0.0f32; in_rows * out_pad];
            for (r, &pr) in rows.iter().enumerate() {
                packed[pr * out_pad..pr * out_pad + o].copy_from_slice(&w[r * o..(r + 1) * o]);
            }
            flat.extend_from_slice(&packed);
        }
        let bias_offset = flat.len() / 4;
        for part in 0..parts {
            let mut b = vec![0.0f32; out_pad];
            b[..o].copy_from_slice(&layer.bias[part * o..(part + 1) * o]);
            flat.extend_from_slice(&b);
        }
        let tile4 = (TILE_VEC4 / (4 * out4)).clamp(1, in4);
        table.push(GpuLayer {
            in4: in4 as u32,
            out4: out4 as u32,
            weight_offset: weight_offset as u32,
            bias_offset: bias_offset as u32,
            skip: skip as u32,
            activation: (l < last) as u32,
            tile4: tile4 as u32,
            _pad: 0,
        });
        prev = (o, out_pad);
    }
    if flat.len() / 4 > u32::MAX as usize {
        return Err(GpuError::Model("weights do not fit 32-bit offsets".into()));
    }
    Ok((table, flat))
}

fn storage(ctx: &GpuContext, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    // Zero-length bindings are invalid: keep at least 16 bytes.
    let mut data = bytes.to_vec();
    data.resize(data.len().max(16), 0);
    ctx.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: &data,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        })
}

/// The packed weights (`pack_weights`' vec4s) as an Rgba32Float texture
/// `2^WEIGHT_TEX_SHIFT` texels wide, zero-padded to whole rows: a second
/// copy beside the storage buffer the workgroup source reads, made for
/// either source since the shader binds both.
fn weight_texture(ctx: &GpuContext, flat: &[f32]) -> Result<wgpu::TextureView, GpuError> {
    let width = 1usize << crate::layout::WEIGHT_TEX_SHIFT;
    let texels = flat.len().div_ceil(4).max(1);
    let height = texels.div_ceil(width);
    let limit = ctx.device.limits().max_texture_dimension_2d as usize;
    if width.max(height) > limit {
        return Err(GpuError::Model(format!(
            "the weights need a {width}×{height} texture; {} allows {limit}×{limit}",
            ctx.describe()
        )));
    }
    let mut data = flat.to_vec();
    data.resize(width * height * 4, 0.0);
    let size = wgpu::Extent3d {
        width: width as u32,
        height: height as u32,
        depth_or_array_layers: 1,
    };
    let tex = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("weights texture"),
        size,
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    ctx.queue.write_texture(
        tex.as_image_copy(),
        bytemuck::cast_slice(&data),
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some((width * 16) as u32),
            rows_per_image: Some(height as u32),
        },
        size,
    );
    Ok(tex.create_view(&Default::default()))
}

/// Workgroup counts (x, y) for `blocks` workgroups (at least one).
fn block_grid(blocks: usize) -> (u32, u32) {
    let groups = blocks.max(1) as u32;
    let x = groups.min(65535);
    (x, groups.div_ceil(x))
}

/// Workgroup counts (x, y) and the invocations per row for `n` invocations.
fn dispatch_grid(n: usize) -> (u32, u32, u32) {
    let groups = n.div_ceil(WORKGROUP_SIZE as usize).max(1) as u32;
    let x = groups.min(65535);
    let y = groups.div_ceil(x);
    (x, y, x * WORKGROUP_SIZE)
}

impl SdfPipeline {
    /// Compiles `shaders/union_sdf.wgsl` and uploads the model's weights,
    /// read from the source [`WeightSource::for_adapter`] picks.
    pub fn new(ctx: &GpuContext, model: &UnifModel) -> Result<Self, GpuError> {
        Self::with_weight_source(ctx, model, WeightSource::for_adapter(&ctx.info))
    }

    /// [`SdfPipeline::new`] with the weights read from `source`.
    pub fn with_weight_source(
        ctx: &GpuContext,
        model: &UnifModel,
        source: WeightSource,
    ) -> Result<Self, GpuError> {
        model.validate().map_err(GpuError::InvalidModel)?;
        let (table, flat) = pack_weights(model)?;
        // The largest buffers one binding holds: the packed weights and,
        // at the largest chunk, the part values of every job.
        let limits = ctx.device.limits();
        let max_binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let parts = model.part_count();
        let jobs_bytes = ((MAX_CHUNK_POINTS * parts + parts * BLOCK) * 4) as u64;
        for (what, bytes) in [
            ("the packed weights", (flat.len() * 4) as u64),
            ("a chunk's part values", jobs_bytes),
        ] {
            if bytes > max_binding {
                return Err(GpuError::Model(format!(
                    "{what} take {bytes} bytes; {} binds at most {max_binding} bytes in one \
                     storage buffer (mesh on the CPU field)",
                    ctx.info.name
                )));
            }
        }
        if 3 + model.latent_dim() > MAX_WIDTH {
            return Err(GpuError::Model(format!(
                "latent of {} does not fit",
                model.latent_dim()
            )));
        }
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("union_sdf.wgsl"),
                source: wgpu::ShaderSource::Wgsl(crate::layout::union_sdf_source().into()),
            });
        let from_texture = [(
            "WEIGHTS_FROM_TEXTURE",
            f64::from(source == WeightSource::Texture),
        )];
        let make = |entry: &str, constants: &[(&str, f64)]| {
            ctx.device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: None,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants,
                        ..Default::default()
                    },
                    cache: None,
                })
        };
        let part_pipeline = make("part_sdf", &from_texture);
        let union_pipeline = make("soft_union", &[]);
        let poses = vec![bytemuck::Zeroable::zeroed(); parts];
        let poses: Vec<GpuPartPose> = poses;
        Ok(Self {
            layers_buf: storage(ctx, "layers", bytemuck::cast_slice(&table)),
            weights_buf: storage(ctx, "weights", bytemuck::cast_slice(&flat)),
            weights_view: weight_texture(ctx, &flat)?,
            weight_source: source,
            poses_buf: storage(ctx, "part poses", bytemuck::cast_slice(&poses)),
            latents_buf: storage(
                ctx,
                "latents",
                bytemuck::cast_slice(&vec![0.0f32; parts * model.latent_dim()]),
            ),
            params: GpuParams {
                point_count: 0,
                block_count: 0,
                part_count: parts as u32,
                latent_dim: model.latent_dim() as u32,
                layer_count: table.len() as u32,
                dispatch_row: 0,
                union_k: model.options.union_k,
                softplus_beta: model.sdf.arch.softplus_beta,
            },
            ctx: ctx.clone(),
            part_pipeline,
            union_pipeline,
            parts,
            chunk: None,
            posed: false,
            part_evaluations: 0,
            points_evaluated: 0,
            timings: EvalTimings::default(),
        })
    }

    /// Where `part_sdf` reads the weights from.
    pub fn weight_source(&self) -> WeightSource {
        self.weight_source
    }

    /// Number of parts of the uploaded model.
    pub fn part_count(&self) -> usize {
        self.parts
    }

    /// Uploads the pose-dependent data (frames, APS groups, latents z_n)
    /// computed on the CPU by unif-core.
    pub fn set_pose(&mut self, posed: &PosedModel<'_>) -> Result<(), GpuError> {
        if posed.frames.len() != self.parts {
            return Err(GpuError::Model(format!(
                "posed model has {} parts, the pipeline {}",
                posed.frames.len(),
                self.parts
            )));
        }
        let latent = self.params.latent_dim as usize;
        if let Some(part) = posed.latents.iter().position(|z| z.len() != latent) {
            return Err(GpuError::Model(format!(
                "posed model's part {part} has a latent of {}, the pipeline's model {latent}",
                posed.latents[part].len()
            )));
        }
        let poses = part_poses(posed).map_err(|part| {
            GpuError::Model(format!(
                "part {part} has more than {} APS groups",
                crate::layout::MAX_GROUPS
            ))
        })?;
        let latents: Vec<f32> = posed.latents.iter().flatten().copied().collect();
        self.ctx
            .queue
            .write_buffer(&self.poses_buf, 0, bytemuck::cast_slice(&poses));
        if !latents.is_empty() {
            self.ctx
                .queue
                .write_buffer(&self.latents_buf, 0, bytemuck::cast_slice(&latents));
        }
        self.posed = true;
        Ok(())
    }

    fn chunk_buffers(&mut self, points: usize) -> &ChunkBuffers {
        if self.chunk.as_ref().is_none_or(|c| c.capacity < points) {
            let capacity = points.next_power_of_two().clamp(1024, MAX_CHUNK_POINTS);
            let d = &self.ctx.device;
            let buf = |label: &str, size: usize, usage: wgpu::BufferUsages| {
                d.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: size as u64,
                    usage,
                    mapped_at_creation: false,
                })
            };
            use wgpu::BufferUsages as U;
            // Each part's job list is padded to whole blocks.
            let jobs_len = capacity * self.parts;
            let padded_jobs = jobs_len + self.parts * BLOCK;
            let params = buf("params", 32, U::UNIFORM | U::COPY_DST);
            let points_b = buf("points", capacity * 16, U::STORAGE | U::COPY_DST);
            let jobs = buf("jobs", padded_jobs * 4, U::STORAGE | U::COPY_DST);
            let blocks = buf(
                "block parts",
                (padded_jobs / BLOCK) * 4,
                U::STORAGE | U::COPY_DST,
            );
            let masks = buf("masks", capacity * 4, U::STORAGE | U::COPY_DST);
            let part_values = buf("part values", jobs_len * 4, U::STORAGE | U::COPY_SRC);
            let results = buf("results", capacity * 8, U::STORAGE | U::COPY_SRC);
            let read_values = buf("read values", jobs_len * 4, U::MAP_READ | U::COPY_DST);
            let read_results = buf("read results", capacity * 8, U::MAP_READ | U::COPY_DST);
            fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
                wgpu::BindGroupEntry {
                    binding,
                    resource: buffer.as_entire_binding(),
                }
            }
            let part_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("part_sdf"),
                layout: &self.part_pipeline.get_bind_group_layout(0),
                entries: &[
                    entry(0, &params),
                    entry(1, &self.poses_buf),
                    entry(2, &self.layers_buf),
                    entry(3, &self.weights_buf),
                    entry(4, &self.latents_buf),
                    entry(5, &points_b),
                    entry(6, &jobs),
                    entry(7, &part_values),
                    entry(10, &blocks),
                    wgpu::BindGroupEntry {
                        binding: 11,
                        resource: wgpu::BindingResource::TextureView(&self.weights_view),
                    },
                ],
            });
            let union_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("soft_union"),
                layout: &self.union_pipeline.get_bind_group_layout(0),
                entries: &[
                    entry(0, &params),
                    entry(7, &part_values),
                    entry(8, &masks),
                    entry(9, &results),
                ],
            });
            self.chunk = Some(ChunkBuffers {
                capacity,
                params,
                points: points_b,
                jobs,
                blocks,
                masks,
                part_values,
                results,
                read_values,
                read_results,
                part_group,
                union_group,
            });
        }
        self.chunk.as_ref().expect("just created")
    }

    /// Evaluates up to [`MAX_CHUNK_POINTS`] points in one submission.
    async fn evaluate_chunk(
        &mut self,
        points: &[Vec3],
        masks: &[u32],
        out: &mut FieldValues,
    ) -> Result<(), GpuError> {
        let parts = self.parts;
        let n = points.len();
        let t0 = web_time::Instant::now();
        // Per part, the points whose mask selects it, in blocks of BLOCK
        // (the last one padded with NO_POINT): one workgroup per block.
        let mut jobs = Vec::with_capacity(n * 3);
        let mut block_parts = Vec::with_capacity(n * 3 / BLOCK + parts);
        let mut evaluations = 0u64;
        for part in 0..parts {
            let bit = 1u32 << part;
            let start = jobs.len();
            for (i, &m) in masks.iter().enumerate() {
                if m & bit != 0 {
                    jobs.push(i as u32);
                }
            }
            evaluations += (jobs.len() - start) as u64;
            let blocks = (jobs.len() - start).div_ceil(BLOCK);
            jobs.resize(start + blocks * BLOCK, NO_POINT);
            block_parts.extend(std::iter::repeat_n(part as u32, blocks));
        }
        self.part_evaluations += evaluations;
        self.points_evaluated += n as u64;
        let (jx, jy) = block_grid(block_parts.len());
        let (px, py, prow) = dispatch_grid(n);
        let base = GpuParams {
            point_count: n as u32,
            block_count: block_parts.len() as u32,
            ..self.params
        };
        let t1 = web_time::Instant::now();
        self.timings.prepare += (t1 - t0).as_secs_f64();
        let ctx = self.ctx.clone();
        let part_pipeline = self.part_pipeline.clone();
        let union_pipeline = self.union_pipeline.clone();
        let chunk = self.chunk_buffers(n);
        let q = &ctx.queue;
        let pts: Vec<[f32; 4]> = points.iter().map(|p| [p.x, p.y, p.z, 1.0]).collect();
        q.write_buffer(&chunk.points, 0, bytemuck::cast_slice(&pts));
        if !jobs.is_empty() {
            q.write_buffer(&chunk.jobs, 0, bytemuck::cast_slice(&jobs));
            q.write_buffer(&chunk.blocks, 0, bytemuck::cast_slice(&block_parts));
        }
        q.write_buffer(&chunk.masks, 0, bytemuck::cast_slice(masks));
        let values_bytes = (n * parts * 4) as u64;
        let result_bytes = (n * 8) as u64;
        // The two passes use different dispatch rows: two submissions, each
        // with its own parameters (write_buffer is ordered with submits).
        let p1 = GpuParams {
            dispatch_row: jx,
            ..base
        };
        q.write_buffer(&chunk.params, 0, bytemuck::bytes_of(&p1));
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        if !jobs.is_empty() {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(&part_pipeline);
            pass.set_bind_group(0, &chunk.part_group, &[]);
            pass.dispatch_workgroups(jx, jy, 1);
        }
        q.submit([enc.finish()]);
        let p2 = GpuParams {
            dispatch_row: prow,
            ..base
        };
        q.write_buffer(&chunk.params, 0, bytemuck::bytes_of(&p2));
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(&union_pipeline);
            pass.set_bind_group(0, &chunk.union_group, &[]);
            pass.dispatch_workgroups(px, py, 1);
        }
        enc.copy_buffer_to_buffer(&chunk.part_values, 0, &chunk.read_values, 0, values_bytes);
        enc.copy_buffer_to_buffer(&chunk.results, 0, &chunk.read_results, 0, result_bytes);
        q.submit([enc.finish()]);
        let t2 = web_time::Instant::now();
        let values = ctx.read_buffer(&chunk.read_values, values_bytes).await?;
        let results = ctx.read_buffer(&chunk.read_results, result_bytes).await?;
        let t3 = web_time::Instant::now();
        let start = out.parts.len();
        out.parts
            .extend_from_slice(bytemuck::cast_slice::<u8, f32>(&values));
        // The shader wrote only the masked parts; the rest hold stale data.
        for (i, &m) in masks.iter().enumerate() {
            for (n, v) in out.parts[start + i * parts..start + (i + 1) * parts]
                .iter_mut()
                .enumerate()
            {
                if m & (1 << n) == 0 {
                    *v = SKIPPED;
                }
            }
        }
        for r in bytemuck::cast_slice::<u8, GpuPointResult>(&results) {
            out.sdf.push(r.sdf);
            out.label.push(r.label);
        }
        let timings = &mut self.timings;
        timings.submit += (t2 - t1).as_secs_f64();
        timings.device += (t3 - t2).as_secs_f64();
        timings.unpack += t3.elapsed().as_secs_f64();
        Ok(())
    }

    /// F, labels and part values at world points (metres) for the current
    /// pose; `masks[i]` selects the parts evaluated at point i (at least one).
    /// Blocks until the device is done (native only; see
    /// [`SdfPipeline::evaluate_async`]).
    pub fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, GpuError> {
        crate::context::block_on(self.evaluate_async(points, masks))
    }

    /// [`SdfPipeline::evaluate`] as a future that resolves when the results
    /// are mapped: the form a browser needs, where nothing may block.
    pub async fn evaluate_async(
        &mut self,
        points: &[Vec3],
        masks: &[u32],
    ) -> Result<FieldValues, GpuError> {
        if !self.posed {
            return Err(GpuError::Model("set_pose was not called".into()));
        }
        if points.len() != masks.len() {
            return Err(GpuError::Lengths {
                points: points.len(),
                masks: masks.len(),
            });
        }
        let full = all_parts(self.parts);
        if let Some(i) = masks.iter().position(|&m| m & full == 0) {
            return Err(GpuError::Model(format!("point {i} has an empty part mask")));
        }
        let mut out = FieldValues {
            sdf: Vec::with_capacity(points.len()),
            label: Vec::with_capacity(points.len()),
            parts: Vec::with_capacity(points.len() * self.parts),
        };
        for (p, m) in points
            .chunks(MAX_CHUNK_POINTS)
            .zip(masks.chunks(MAX_CHUNK_POINTS))
        {
            self.evaluate_chunk(p, m, &mut out).await?;
        }
        Ok(out)
    }
}

/// The GPU pipeline posed once, as a [`UnionField`].
pub struct GpuField<'a> {
    /// The pipeline, posed.
    pub pipeline: &'a mut SdfPipeline,
}

impl<'a> GpuField<'a> {
    /// Poses `pipeline` (uploads the part frames and APS groups of `posed`).
    pub fn new(pipeline: &'a mut SdfPipeline, posed: &PosedModel<'_>) -> Result<Self, GpuError> {
        pipeline.set_pose(posed)?;
        Ok(Self { pipeline })
    }
}

impl UnionField for GpuField<'_> {
    fn part_count(&self) -> usize {
        self.pipeline.parts
    }
    fn union_k(&self) -> f32 {
        self.pipeline.params.union_k
    }
    /// The pipeline checks the lengths ([`GpuError::Lengths`] arrives as
    /// `MeshError::Lengths`).
    fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, MeshError> {
        Ok(self.pipeline.evaluate(points, masks)?)
    }
}

/// The WGSL field of one model as a `unif_mesh::ModelField`.
pub struct GpuModelField {
    pipeline: SdfPipeline,
    description: String,
}

impl GpuModelField {
    /// Uploads `model` to a pipeline on `ctx`.
    pub fn new(ctx: &GpuContext, model: &UnifModel) -> Result<Self, GpuError> {
        let pipeline = SdfPipeline::new(ctx, model)?;
        let description = format!(
            "GPU field on {} ({} weights)",
            ctx.describe(),
            pipeline.weight_source().name()
        );
        Ok(Self {
            pipeline,
            description,
        })
    }

    /// The pipeline, e.g. to read its evaluation counters.
    pub fn pipeline_mut(&mut self) -> &mut SdfPipeline {
        &mut self.pipeline
    }
}

impl ModelField for GpuModelField {
    fn describe(&self) -> String {
        self.description.clone()
    }
    fn is_gpu(&self) -> bool {
        true
    }
    fn posed<'a>(
        &'a mut self,
        posed: &'a PosedModel<'_>,
    ) -> Result<Box<dyn UnionField + 'a>, MeshError> {
        Ok(Box::new(GpuField::new(&mut self.pipeline, posed)?))
    }
}

/// A model's field as `choice` asks ([`unif_mesh::FieldChoice`]'s policy:
/// `Auto` takes a hardware adapter, else the CPU field; an explicit `Gpu`
/// without an adapter, or whose pipeline cannot be made, is an error), and
/// the GPU context when the WGSL field is used (to render on the same
/// device).
pub fn open_field<'m>(
    model: &'m UnifModel,
    choice: FieldChoice,
) -> Result<(Box<dyn ModelField + 'm>, Option<GpuContext>), MeshError> {
    let cpu = || -> Box<dyn ModelField + 'm> { Box::new(CpuModelField::new(model)) };
    // `Cpu` never opens an adapter; everything else is `resolve`'s policy.
    if choice == FieldChoice::Cpu {
        return Ok((cpu(), None));
    }
    let ctx = match GpuContext::new() {
        Ok(ctx) => ctx,
        Err(e) => {
            return match choice.resolve(None) {
                Ok(_) => Ok((cpu(), None)),
                Err(choice) => Err(MeshError::Unavailable {
                    choice,
                    source: Box::new(e),
                }),
            };
        }
    };
    let hardware = ctx.info.device_type != wgpu::DeviceType::Cpu;
    // With an adapter open the policy never refuses.
    if choice.resolve(Some(hardware)) != Ok(FieldPath::Gpu) {
        return Ok((cpu(), None));
    }
    match GpuModelField::new(&ctx, model) {
        Ok(f) => Ok((Box::new(f), Some(ctx))),
        // A model this adapter cannot hold (e.g. weights beyond its
        // binding limit): `Auto` falls back like it does without one.
        Err(_) if choice == FieldChoice::Auto => Ok((cpu(), None)),
        Err(e) => Err(MeshError::Unavailable {
            choice: "gpu",
            source: Box::new(e),
        }),
    }
}
