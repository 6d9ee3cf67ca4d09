//! The 3-D view drawn with egui's painter: an orbit camera, the mesh as an
//! `egui::Mesh` shaded per vertex on the CPU (back faces culled, triangles
//! sorted far to near), and the skeleton drawn over it; picking a joint
//! by its projected position.

use egui::{Color32, Pos2, Rect, Stroke, epaint};
use glam::{Mat4, Vec3, Vec4Swizzles};

/// A camera orbiting `target` (world, metres): azimuth about +y (0 = from
/// +z, the SMPL front), elevation above the horizon, both degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    pub target: Vec3,
    pub azimuth_deg: f32,
    pub elevation_deg: f32,
    pub distance_m: f32,
    pub fov_y_deg: f32,
}

impl OrbitCamera {
    /// Frames the box `lo..hi` from the front, slightly above.
    pub fn framing(lo: Vec3, hi: Vec3) -> Self {
        let fov_y_deg = 35.0f32;
        let radius = (0.5 * (hi - lo)).length().max(0.05);
        Self {
            target: 0.5 * (lo + hi),
            azimuth_deg: 20.0,
            elevation_deg: 10.0,
            distance_m: radius / (0.5 * fov_y_deg.to_radians()).sin() * 0.9,
            fov_y_deg,
        }
    }

    pub fn eye(&self) -> Vec3 {
        let (az, el) = (
            self.azimuth_deg.to_radians(),
            self.elevation_deg.to_radians(),
        );
        self.target
            + self.distance_m * Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos())
    }

    /// Clip from world for a viewport of `aspect` = width / height.
    pub fn clip_from_world(&self, aspect: f32) -> Mat4 {
        let near = (self.distance_m * 0.05).max(1e-3);
        let far = self.distance_m * 4.0 + 10.0;
        Mat4::perspective_rh(self.fov_y_deg.to_radians(), aspect, near, far)
            * Mat4::look_at_rh(self.eye(), self.target, Vec3::Y)
    }

    /// Orbits by a pointer drag (pixels).
    pub fn orbit(&mut self, drag: egui::Vec2) {
        self.azimuth_deg = (self.azimuth_deg - 0.4 * drag.x).rem_euclid(360.0);
        self.elevation_deg = (self.elevation_deg + 0.4 * drag.y).clamp(-89.0, 89.0);
    }

    /// Zooms by a scroll amount (pixels; positive: closer).
    pub fn zoom(&mut self, scroll: f32) {
        self.distance_m = (self.distance_m * (-0.002 * scroll).exp()).clamp(0.2, 50.0);
    }
}

/// The view's background colour.
pub const BACKGROUND: Color32 = Color32::from_rgb(238, 240, 244);

/// Takes the whole free space of `ui` as the view: paints the background,
/// orbits `camera` on a drag and zooms it on scroll. Returns the view's
/// rectangle, its response and a painter clipped to it.
pub fn view_area(
    ui: &mut egui::Ui,
    camera: &mut OrbitCamera,
) -> (Rect, egui::Response, egui::Painter) {
    let (rect, response) =
        ui.allocate_exact_size(ui.available_size(), egui::Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, BACKGROUND);
    if response.dragged() {
        camera.orbit(response.drag_delta());
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            camera.zoom(scroll);
        }
    }
    (rect, response, painter)
}

/// World → screen for one frame of the view.
pub struct Projector {
    clip_from_world: Mat4,
    rect: Rect,
}

impl Projector {
    pub fn new(camera: &OrbitCamera, rect: Rect) -> Self {
        Self {
            clip_from_world: camera.clip_from_world(rect.width() / rect.height().max(1.0)),
            rect,
        }
    }

    /// Screen position (points) and depth in [0, 1] (larger is farther), or
    /// None behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(Pos2, f32)> {
        let c = self.clip_from_world * p.extend(1.0);
        if c.w <= 1e-6 {
            return None;
        }
        let ndc = c.xyz() / c.w;
        let x = self.rect.left() + (ndc.x + 1.0) * 0.5 * self.rect.width();
        let y = self.rect.top() + (1.0 - ndc.y) * 0.5 * self.rect.height();
        Some((Pos2::new(x, y), ndc.z))
    }
}

/// How the surface is coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shading {
    /// One clay colour.
    Clay,
    /// The part palette (`unif_gpu::palette`).
    Parts,
}

const CLAY: [u8; 3] = [200, 190, 175];

/// The mesh as an egui mesh in screen space: each vertex lit with a key
/// light over the camera's right shoulder and an ambient term; only
/// triangles facing the camera, far to near.
pub fn shaded_mesh(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    labels: &[u32],
    shading: Shading,
    camera: &OrbitCamera,
    proj: &Projector,
) -> epaint::Mesh {
    let eye = camera.eye();
    let forward = (camera.target - eye).normalize_or(Vec3::NEG_Z);
    let right = forward.cross(Vec3::Y).normalize_or(Vec3::X);
    let up = right.cross(forward);
    let light = (-forward + 0.6 * right + 0.8 * up).normalize();
    let normals = vertex_normals(positions, triangles);
    let mut mesh = epaint::Mesh::default();
    let mut depth = Vec::with_capacity(positions.len());
    for (i, &p) in positions.iter().enumerate() {
        let (pos, z) = proj
            .project(p)
            .unwrap_or((Pos2::new(f32::NAN, f32::NAN), f32::NAN));
        depth.push(z);
        let n = normals[i];
        let key = n.dot(light).max(0.0);
        let half = (light - forward).normalize();
        let spec = 0.15 * n.dot(half).max(0.0).powf(30.0);
        let lit = 0.25 + 0.75 * key;
        let base = match shading {
            Shading::Clay => CLAY,
            Shading::Parts => unif_gpu::palette::part_colour(labels.get(i).copied().unwrap_or(0)),
        };
        let c = base.map(|b| ((b as f32 * lit + 255.0 * spec).min(255.0)) as u8);
        mesh.vertices.push(epaint::Vertex {
            pos,
            uv: epaint::WHITE_UV,
            color: Color32::from_rgb(c[0], c[1], c[2]),
        });
    }
    let mut visible: Vec<(f32, [u32; 3])> = triangles
        .iter()
        .filter_map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize].pos);
            let z = t.iter().map(|&i| depth[i as usize]).sum::<f32>() / 3.0;
            if !z.is_finite() || t.iter().any(|&i| !(0.0..=1.0).contains(&depth[i as usize])) {
                return None;
            }
            // Screen y points down: counter-clockwise in the world is
            // clockwise on screen, a negative cross product.
            let cross = (b - a).x * (c - a).y - (b - a).y * (c - a).x;
            (cross < 0.0).then_some((z, *t))
        })
        .collect();
    visible.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
    mesh.indices = visible.into_iter().flat_map(|(_, t)| t).collect();
    mesh
}

/// Area-weighted unit vertex normals.
pub fn vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let f = (b - a).cross(c - a);
        for &i in t {
            n[i as usize] += f;
        }
    }
    n.into_iter().map(|v| v.normalize_or(Vec3::Y)).collect()
}

/// Bones (parent → child) and joint dots over the mesh; the selected joint
/// larger and highlighted.
pub fn skeleton_shapes(
    joints: &[Vec3],
    parents: &[Option<usize>],
    selected: Option<usize>,
    proj: &Projector,
) -> Vec<egui::Shape> {
    let screen: Vec<Option<Pos2>> = joints
        .iter()
        .map(|&p| proj.project(p).map(|s| s.0))
        .collect();
    let mut shapes = Vec::new();
    for (j, parent) in parents.iter().enumerate() {
        if let (Some(p), Some(a), Some(b)) = (parent, screen[j], parent.and_then(|p| screen[p])) {
            let _ = p;
            shapes.push(egui::Shape::line_segment(
                [a, b],
                Stroke::new(2.0, Color32::from_rgb(40, 90, 200)),
            ));
        }
    }
    for (j, s) in screen.iter().enumerate() {
        if let Some(s) = s {
            let (r, c) = if Some(j) == selected {
                (6.0, Color32::from_rgb(255, 140, 0))
            } else {
                (3.5, Color32::from_rgb(20, 60, 160))
            };
            shapes.push(egui::Shape::circle_filled(*s, r, c));
        }
    }
    shapes
}

/// The joint whose projection is nearest `pointer`, if within `radius`
/// points.
pub fn pick_joint(joints: &[Vec3], proj: &Projector, pointer: Pos2, radius: f32) -> Option<usize> {
    joints
        .iter()
        .enumerate()
        .filter_map(|(j, &p)| proj.project(p).map(|(s, _)| (j, s.distance(pointer))))
        .filter(|&(_, d)| d <= radius)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(j, _)| j)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> (OrbitCamera, Projector) {
        let cam = OrbitCamera {
            target: Vec3::ZERO,
            azimuth_deg: 0.0,
            elevation_deg: 0.0,
            distance_m: 3.0,
            fov_y_deg: 40.0,
        };
        let rect = Rect::from_min_size(Pos2::new(100.0, 50.0), egui::vec2(400.0, 300.0));
        (cam, Projector::new(&cam, rect))
    }

    #[test]
    fn projection_centre_and_axes() {
        let (_, proj) = view();
        let (c, z) = proj.project(Vec3::ZERO).unwrap();
        assert!((c - Pos2::new(300.0, 200.0)).length() < 1e-3);
        assert!((0.0..1.0).contains(&z));
        let (up, _) = proj.project(Vec3::Y * 0.5).unwrap();
        assert!(up.y < c.y, "+y is up on screen");
        // Seen from +z, +x is to the right.
        let (right, _) = proj.project(Vec3::X * 0.5).unwrap();
        assert!(right.x > c.x);
        assert!(
            proj.project(Vec3::new(0.0, 0.0, 5.0)).is_none(),
            "behind the eye"
        );
    }

    #[test]
    fn picking_takes_the_nearest_joint_within_the_radius() {
        let (_, proj) = view();
        let joints = [
            Vec3::ZERO,
            Vec3::new(0.3, 0.0, 0.0),
            Vec3::new(0.0, 0.5, 0.0),
        ];
        let (s1, _) = proj.project(joints[1]).unwrap();
        assert_eq!(
            pick_joint(&joints, &proj, s1 + egui::vec2(3.0, 2.0), 10.0),
            Some(1)
        );
        assert_eq!(
            pick_joint(&joints, &proj, Pos2::new(110.0, 60.0), 10.0),
            None
        );
    }

    #[test]
    fn back_faces_are_culled_and_order_is_far_to_near() {
        let (cam, proj) = view();
        // Two triangles facing +z (towards the eye) at z = 0 and z = 0.5,
        // and one facing away.
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.2, 0.0, 0.0),
            Vec3::new(0.0, 0.2, 0.0),
            Vec3::new(0.0, 0.0, 0.5),
            Vec3::new(0.2, 0.0, 0.5),
            Vec3::new(0.0, 0.2, 0.5),
        ];
        let tris = vec![[3, 4, 5], [0, 1, 2], [0, 2, 1]];
        let m = shaded_mesh(&positions, &tris, &[0; 6], Shading::Parts, &cam, &proj);
        assert_eq!(m.indices, vec![0, 1, 2, 3, 4, 5]);
    }
}
