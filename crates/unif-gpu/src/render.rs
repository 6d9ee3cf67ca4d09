//! Headless pictures of meshes with wgpu: shaded, part-coloured or clay
//! grey ([`Look`]), a chosen camera ([`Camera::framing`] for turntables,
//! [`Camera::fitting`] to fill the picture with a box), rendered at 2× and
//! box-filtered (simple anti-aliasing); PNG and animated GIF output.

use std::path::Path;

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3};
use image::{Rgba, RgbaImage};
use serde::{Deserialize, Serialize};
use wgpu::util::DeviceExt;

use crate::{GpuContext, GpuError};
use unif_mesh::Mesh;
use unif_mesh::palette::{part_colour_linear, srgb8_to_linear};

/// A pinhole camera, world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Camera position.
    pub eye: Vec3,
    /// The point looked at.
    pub target: Vec3,
    /// Up direction of the picture, world frame (usually +y).
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f32,
}

impl Camera {
    /// A camera that frames the box `lo..hi`, looking at its centre from
    /// azimuth (degrees about +y, 0 = from +z, the SMPL front) and
    /// elevation (degrees above the horizon).
    pub fn framing(lo: Vec3, hi: Vec3, azimuth_deg: f32, elevation_deg: f32) -> Self {
        let fov_y_deg = 35.0f32;
        let target = 0.5 * (lo + hi);
        let radius = (0.5 * (hi - lo)).length().max(1e-3);
        let distance = radius / (0.5 * fov_y_deg.to_radians()).sin() * 1.02;
        let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        let dir = Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
        Self {
            eye: target + dir * distance,
            target,
            up: Vec3::Y,
            fov_y_deg,
        }
    }

    /// A camera looking at the centre of the box `lo..hi` from azimuth
    /// (degrees about +y, 0 = from +z) and elevation (degrees, clamped to
    /// ±89°), as close as it can be with all eight corners of the box in a
    /// picture of `aspect` (width / height) and `margin` (a fraction of
    /// the picture's width, resp. height, 0..0.45) left free at every side. One such camera
    /// for the union of a motion's boxes keeps every frame in the picture
    /// without the avatar jumping.
    pub fn fitting(
        lo: Vec3,
        hi: Vec3,
        azimuth_deg: f32,
        elevation_deg: f32,
        aspect: f32,
        margin: f32,
    ) -> Self {
        let fov_y_deg = 35.0f32;
        let target = 0.5 * (lo + hi);
        let (az, el) = (
            azimuth_deg.to_radians(),
            elevation_deg.clamp(-89.0, 89.0).to_radians(),
        );
        let dir = Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
        let right = (-dir).cross(Vec3::Y).normalize();
        let up = right.cross(-dir);
        let keep = 1.0 - 2.0 * margin.clamp(0.0, 0.45);
        let tan_y = (0.5 * fov_y_deg.to_radians()).tan() * keep;
        let tan_x = tan_y * aspect.max(1e-3);
        let radius = (0.5 * (hi - lo)).length().max(1e-3);
        let mut distance = 0.0f32;
        for i in 0..8 {
            let corner = Vec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let q = corner - target;
            // Depth of the corner in front of the eye is distance − q·dir.
            let along = q.dot(dir);
            distance = distance
                .max(along + q.dot(right).abs() / tan_x)
                .max(along + q.dot(up).abs() / tan_y)
                // Keep the nearest corner well beyond the near plane.
                .max(along / 0.9 + 0.1 * radius);
        }
        Self {
            eye: target + dir * distance,
            target,
            up: Vec3::Y,
            fov_y_deg,
        }
    }

    /// The camera's view-projection matrix (clip from world) for a picture
    /// of `aspect` (width / height).
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let distance = (self.eye - self.target).length();
        let near = (distance * 0.05).max(1e-3);
        let far = distance * 4.0 + 10.0;
        Mat4::perspective_rh(self.fov_y_deg.to_radians(), aspect, near, far)
            * Mat4::look_at_rh(self.eye, self.target, self.up)
    }
}

/// How a mesh is coloured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Look {
    /// The part palette where the mesh has labels, else its own colours,
    /// else white.
    #[default]
    Parts,
    /// One uniform grey ([`CLAY_SRGB`]), shaded: the shape alone.
    Clay,
}

/// The clay look's colour, sRGB.
pub const CLAY_SRGB: [u8; 3] = [196, 196, 196];

/// Picture settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderConfig {
    /// Picture width, pixels.
    pub width: u32,
    /// Picture height, pixels.
    pub height: u32,
    /// sRGB background.
    pub background: [u8; 3],
    /// Direction towards the key light, world frame.
    pub light: Vec3,
    /// Part colours or clay grey.
    #[serde(default)]
    pub look: Look,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            background: [255, 255, 255],
            light: Vec3::new(0.4, 0.8, 0.6),
            look: Look::Parts,
        }
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct CameraUniform {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<CameraUniform>() == 96);

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
    colour: [f32; 3],
}
const _: () = assert!(std::mem::size_of::<Vertex>() == 36);

const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Supersampling factor per axis.
const SUPERSAMPLE: u32 = 2;

/// The render pipeline of `shaders/render.wgsl`.
pub struct Renderer {
    ctx: GpuContext,
    pipeline: wgpu::RenderPipeline,
}

impl Renderer {
    /// Compiles `shaders/render.wgsl` on `ctx`.
    pub fn new(ctx: &GpuContext) -> Self {
        let d = &ctx.device;
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/render.wgsl").into()),
        });
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3];
        let pipeline = d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("mesh"),
            layout: None,
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attributes,
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(COLOUR_FORMAT.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        Self {
            ctx: ctx.clone(),
            pipeline,
        }
    }

    /// Renders one mesh (an empty mesh gives the background).
    pub fn render(
        &self,
        mesh: &Mesh,
        camera: &Camera,
        cfg: &RenderConfig,
    ) -> Result<RgbaImage, GpuError> {
        if cfg.width == 0 || cfg.height == 0 || cfg.width > 4096 || cfg.height > 4096 {
            return Err(GpuError::Config(format!(
                "picture size {}×{} must be 1..4096",
                cfg.width, cfg.height
            )));
        }
        let d = &self.ctx.device;
        let (w, h) = (cfg.width * SUPERSAMPLE, cfg.height * SUPERSAMPLE);
        let size = wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        };
        let texture = |format, usage| {
            d.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = texture(
            COLOUR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let normals = mesh.vertex_normals();
        // Part colours, else the mesh's own colours, else white; or clay.
        let clay = srgb8_to_linear(CLAY_SRGB);
        let vertex_colour = |i: usize| match (cfg.look, &mesh.labels, &mesh.colors) {
            (Look::Clay, _, _) => clay,
            (Look::Parts, Some(l), _) => part_colour_linear(l[i]),
            (Look::Parts, None, Some(c)) => srgb8_to_linear(c[i]),
            (Look::Parts, None, None) => [1.0; 3],
        };
        let vertices: Vec<Vertex> = (0..mesh.vertex_count())
            .map(|i| Vertex {
                position: mesh.positions[i].to_array(),
                normal: normals[i].to_array(),
                colour: vertex_colour(i),
            })
            .collect();
        let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
        let light = cfg.light.normalize_or(Vec3::Y);
        let uniform = CameraUniform {
            view_proj: camera.view_proj(w as f32 / h as f32).to_cols_array_2d(),
            eye: camera.eye.extend(1.0).to_array(),
            light: light.extend(0.0).to_array(),
        };
        let init = |label: &str, contents: &[u8], usage| {
            d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let ubuf = init(
            "camera",
            bytemuck::bytes_of(&uniform),
            wgpu::BufferUsages::UNIFORM,
        );
        let group = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &self.pipeline.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: ubuf.as_entire_binding(),
            }],
        });
        let row = (w * 4).div_ceil(256) * 256;
        let readback = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("picture"),
            size: (row * h) as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut enc = d.create_command_encoder(&Default::default());
        {
            let bg = cfg.background.map(|c| {
                let c = c as f64 / 255.0;
                if c <= 0.04045 {
                    c / 12.92
                } else {
                    ((c + 0.055) / 1.055).powf(2.4)
                }
            });
            let colour_view = colour.create_view(&Default::default());
            let depth_view = depth.create_view(&Default::default());
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("mesh"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &colour_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: bg[0],
                            g: bg[1],
                            b: bg[2],
                            a: 1.0,
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if !indices.is_empty() {
                let vbuf = init(
                    "vertices",
                    bytemuck::cast_slice(&vertices),
                    wgpu::BufferUsages::VERTEX,
                );
                let ibuf = init(
                    "indices",
                    bytemuck::cast_slice(&indices),
                    wgpu::BufferUsages::INDEX,
                );
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &group, &[]);
                pass.set_vertex_buffer(0, vbuf.slice(..));
                pass.set_index_buffer(ibuf.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..indices.len() as u32, 0, 0..1);
            }
        }
        enc.copy_texture_to_buffer(
            colour.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(h),
                },
            },
            size,
        );
        self.ctx.queue.submit([enc.finish()]);
        let bytes = crate::context::block_on(self.ctx.read_buffer(&readback, (row * h) as u64))?;
        let mut img = RgbaImage::new(cfg.width, cfg.height);
        let s = SUPERSAMPLE;
        for (x, y, px) in img.enumerate_pixels_mut() {
            let mut acc = [0u32; 4];
            for dy in 0..s {
                for dx in 0..s {
                    let o = ((y * s + dy) * row + (x * s + dx) * 4) as usize;
                    for k in 0..4 {
                        acc[k] += bytes[o + k] as u32;
                    }
                }
            }
            *px = Rgba(acc.map(|a| (a / (s * s)) as u8));
        }
        Ok(img)
    }
}

/// Writes a PNG.
pub fn write_png(img: &RgbaImage, path: &Path) -> Result<(), GpuError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| GpuError::Image {
            path: path.into(),
            source,
        })
}

/// Writes an animated, looping GIF (`frame_ms` per frame).
pub fn write_gif(frames: &[RgbaImage], frame_ms: u32, path: &Path) -> Result<(), GpuError> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let file = std::fs::File::create(path).map_err(|e| GpuError::io(path, e))?;
    let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 10);
    let wrap = |source| GpuError::Image {
        path: path.into(),
        source,
    };
    enc.set_repeat(Repeat::Infinite).map_err(wrap)?;
    for f in frames {
        let frame = image::Frame::from_parts(
            f.clone(),
            0,
            0,
            image::Delay::from_numer_denom_ms(frame_ms, 1),
        );
        enc.encode_frame(frame).map_err(wrap)?;
    }
    Ok(())
}

/// Frames of a turntable: `frames` views at equal azimuth steps.
pub fn turntable(
    renderer: &Renderer,
    mesh: &Mesh,
    frames: usize,
    elevation_deg: f32,
    cfg: &RenderConfig,
) -> Result<Vec<RgbaImage>, GpuError> {
    let Some((lo, hi)) = mesh.bounds() else {
        return Err(GpuError::Config("empty mesh".into()));
    };
    (0..frames)
        .map(|i| {
            let az = 360.0 * i as f32 / frames as f32;
            renderer.render(mesh, &Camera::framing(lo, hi, az, elevation_deg), cfg)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Normalised device coordinates of the box's corners seen by `cam`.
    fn corners_ndc(cam: &Camera, lo: Vec3, hi: Vec3, aspect: f32) -> Vec<Vec3> {
        let m = cam.view_proj(aspect);
        (0..8)
            .map(|i| {
                let c = Vec3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                );
                m.project_point3(c)
            })
            .collect()
    }

    #[test]
    fn fitting_holds_every_corner_within_the_margin_and_touches_it() {
        // A standing body, and a walk 3 m long: long flat boxes too.
        let boxes = [
            (Vec3::new(-0.4, -1.0, -0.2), Vec3::new(0.4, 0.8, 0.2)),
            (Vec3::new(-1.9, -1.2, -0.3), Vec3::new(1.9, 0.6, 0.4)),
        ];
        for (lo, hi) in boxes {
            for (az, el, aspect) in [(25.0, 10.0, 1.0), (0.0, 0.0, 0.75), (-120.0, 60.0, 1.6)] {
                let margin = 0.05;
                let cam = Camera::fitting(lo, hi, az, el, aspect, margin);
                let ndc = corners_ndc(&cam, lo, hi, aspect);
                let mut extent = 0.0f32;
                for p in &ndc {
                    assert!(p.z > 0.0 && p.z < 1.0, "corner outside depth range: {p}");
                    assert!(
                        p.x.abs() <= 1.0 - 2.0 * margin + 1e-4
                            && p.y.abs() <= 1.0 - 2.0 * margin + 1e-4,
                        "{az}/{el}/{aspect}: corner at {p}"
                    );
                    extent = extent.max(p.x.abs()).max(p.y.abs());
                }
                // As close as it can be: some corner is at the margin.
                assert!(
                    extent > 1.0 - 2.0 * margin - 0.02,
                    "{az}/{el}: extent {extent}"
                );
            }
        }
        // Looking straight down stays defined (clamped to 89°).
        let cam = Camera::fitting(boxes[0].0, boxes[0].1, 0.0, 90.0, 1.0, 0.05);
        assert!(cam.view_proj(1.0).is_finite());
    }
}
