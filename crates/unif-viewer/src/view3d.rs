//! The 3-D view drawn with egui's painter: an orbit camera (orbit, pan,
//! zoom toward the cursor, frame-all), the mesh as an `egui::Mesh` shaded
//! per vertex on the CPU (back faces culled, triangles sorted far to near),
//! and the skeleton drawn over it; picking a joint by its projected
//! position.
//!
//! Controls of [`view_area`] (the desktop viewer and the web demo):
//!
//! | input | action |
//! |---|---|
//! | left drag | orbit about the target |
//! | middle drag, or shift + left drag | pan (the grabbed point follows the pointer) |
//! | scroll, pinch or ctrl + scroll | zoom toward the point under the pointer |
//! | `F` | frame all: fit the model, same view direction |
//! | `Home` | reset: the front view, framed |

use egui::{Color32, Pos2, Rect, Stroke, epaint};
use glam::{Mat4, Vec3, Vec4Swizzles};

/// Default view direction of [`OrbitCamera::framing`] and of a reset:
/// azimuth and elevation, degrees.
pub const HOME_AZIMUTH_DEG: f32 = 20.0;
/// Default elevation above the horizon, degrees.
pub const HOME_ELEVATION_DEG: f32 = 10.0;
/// Vertical field of view, degrees.
pub const FOV_Y_DEG: f32 = 35.0;
/// Frame-all leaves this fraction of the view's smaller half-extent free
/// around the model's bounding sphere (0.1: the sphere spans at most 90 %).
pub const FRAME_MARGIN: f32 = 0.1;
/// Camera distance limits, metres.
pub const MIN_DISTANCE_M: f32 = 0.05;
/// Farthest camera distance, metres.
pub const MAX_DISTANCE_M: f32 = 50.0;

/// A ray from the eye through a pixel (world, metres; `dir` unit length).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Start point, world frame, metres.
    pub origin: Vec3,
    /// Unit direction.
    pub dir: Vec3,
}

impl Ray {
    /// The point `origin + t · dir`.
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + t * self.dir
    }
}

/// A camera orbiting `target` (world, metres): azimuth about +y (0 = from
/// +z, the SMPL front), elevation above the horizon, both degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point orbited and looked at.
    pub target: Vec3,
    /// Azimuth about +y, degrees (0: from +z).
    pub azimuth_deg: f32,
    /// Elevation above the horizon, degrees.
    pub elevation_deg: f32,
    /// Distance from the target, metres.
    pub distance_m: f32,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f32,
}

impl OrbitCamera {
    /// Frames the box `lo..hi` from the front, slightly above.
    pub fn framing(lo: Vec3, hi: Vec3) -> Self {
        let fov_y_deg = FOV_Y_DEG;
        let radius = (0.5 * (hi - lo)).length().max(0.05);
        Self {
            target: 0.5 * (lo + hi),
            azimuth_deg: HOME_AZIMUTH_DEG,
            elevation_deg: HOME_ELEVATION_DEG,
            distance_m: radius / (0.5 * fov_y_deg.to_radians()).sin() * 0.9,
            fov_y_deg,
        }
    }

    /// Eye position, world frame, metres.
    pub fn eye(&self) -> Vec3 {
        self.target - self.distance_m * self.basis().0
    }

    /// The view's unit axes in the world: forward (eye → target), right
    /// and up (screen +x and screen −y), as `look_at_rh` with +y up builds
    /// them.
    pub fn basis(&self) -> (Vec3, Vec3, Vec3) {
        let (az, el) = (
            self.azimuth_deg.to_radians(),
            self.elevation_deg.to_radians(),
        );
        let back = Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
        let forward = -back;
        let right = forward.cross(Vec3::Y).normalize_or(Vec3::X);
        let up = right.cross(forward);
        (forward, right, up)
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

    /// Metres per screen point at the target's depth in a view `height`
    /// points high.
    pub fn metres_per_point(&self, height: f32) -> f32 {
        2.0 * self.distance_m * (0.5 * self.fov_y_deg.to_radians()).tan() / height.max(1.0)
    }

    /// Pans by a pointer drag (points) in a view `height` points high: the
    /// point at the target's depth under the pointer moves with it.
    pub fn pan(&mut self, drag: egui::Vec2, height: f32) {
        let (_, right, up) = self.basis();
        let m = self.metres_per_point(height);
        self.target += m * (-drag.x * right + drag.y * up);
    }

    /// The ray from the eye through screen point `pos` of the view `rect`.
    pub fn ray(&self, rect: Rect, pos: Pos2) -> Ray {
        let (forward, right, up) = self.basis();
        let ndc_x = 2.0 * (pos.x - rect.left()) / rect.width().max(1.0) - 1.0;
        let ndc_y = 1.0 - 2.0 * (pos.y - rect.top()) / rect.height().max(1.0);
        let tan = (0.5 * self.fov_y_deg.to_radians()).tan();
        let aspect = rect.width() / rect.height().max(1.0);
        let dir = forward + (ndc_x * tan * aspect) * right + (ndc_y * tan) * up;
        Ray {
            origin: self.eye(),
            dir: dir.normalize(),
        }
    }

    /// The point under `pos` on the plane through the target facing the
    /// camera.
    pub fn point_on_target_plane(&self, rect: Rect, pos: Pos2) -> Vec3 {
        let ray = self.ray(rect, pos);
        let (forward, _, _) = self.basis();
        // The ray leaves the eye at distance_m before the plane along
        // forward; dir·forward > 0 inside any field of view below 180°.
        let t = self.distance_m / ray.dir.dot(forward).max(1e-6);
        ray.at(t)
    }

    /// Multiplies the distance by `factor` (< 1: closer) keeping `pivot`
    /// (a world point in front of the eye) where it is on screen: eye and
    /// target are scaled about `pivot`, the view direction is unchanged,
    /// so the picture of everything is scaled about `pivot`'s projection.
    /// The factor is clamped so the distance stays in
    /// [`MIN_DISTANCE_M`, `MAX_DISTANCE_M`].
    pub fn zoom_about(&mut self, factor: f32, pivot: Vec3) {
        if !(factor.is_finite() && factor > 0.0) {
            return;
        }
        let d = (self.distance_m * factor).clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
        let k = d / self.distance_m;
        self.target = pivot + k * (self.target - pivot);
        self.distance_m = d;
    }

    /// Zooms by a scroll amount (points; positive: closer) toward the
    /// screen centre.
    pub fn zoom(&mut self, scroll: f32) {
        let target = self.target;
        self.zoom_about(scroll_factor(scroll), target);
    }

    /// Zooms by a scroll amount (points; positive: closer) toward screen
    /// point `pos` of `rect`: toward `pivot` when given (the surface hit
    /// under the pointer), else toward the point under the pointer on the
    /// target's plane.
    pub fn zoom_at(&mut self, scroll: f32, rect: Rect, pos: Pos2, pivot: Option<Vec3>) {
        let p = pivot.unwrap_or_else(|| self.point_on_target_plane(rect, pos));
        self.zoom_about(scroll_factor(scroll), p);
    }

    /// Fits the bounding sphere of `lo..hi` in a view of `aspect` = width /
    /// height with [`FRAME_MARGIN`], keeping the view direction: the target
    /// is the box centre and the distance puts the sphere's silhouette at
    /// `1 − FRAME_MARGIN` of the narrower half field of view.
    pub fn frame_box(&mut self, lo: Vec3, hi: Vec3, aspect: f32) {
        let radius = (0.5 * (hi - lo)).length().max(0.05);
        let half_y = 0.5 * self.fov_y_deg.to_radians();
        let half_x = (half_y.tan() * aspect.max(1e-3)).atan();
        // The silhouette of a sphere at distance d has half-angle asin(r/d);
        // its tangent is what the projection scales.
        let half = half_y.min(half_x);
        let tan_fit = (1.0 - FRAME_MARGIN) * half.tan();
        let angle = tan_fit.atan();
        self.target = 0.5 * (lo + hi);
        self.distance_m = (radius / angle.sin()).clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
    }

    /// The home view (front, slightly above) fitted to `lo..hi`.
    pub fn reset(&mut self, lo: Vec3, hi: Vec3, aspect: f32) {
        self.azimuth_deg = HOME_AZIMUTH_DEG;
        self.elevation_deg = HOME_ELEVATION_DEG;
        self.frame_box(lo, hi, aspect);
    }
}

/// The distance factor of a scroll of `scroll` points (positive: closer);
/// at most e¹⁰ either way per call, so it stays finite and positive.
pub fn scroll_factor(scroll: f32) -> f32 {
    (-0.002 * scroll).clamp(-10.0, 10.0).exp()
}

/// The nearest hit of `ray` on the triangles (Möller–Trumbore, both
/// faces), as a distance along the ray.
pub fn raycast(ray: Ray, positions: &[Vec3], triangles: &[[u32; 3]]) -> Option<f32> {
    let mut best: Option<f32> = None;
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let (e1, e2) = (b - a, c - a);
        let p = ray.dir.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-12 {
            continue;
        }
        let inv = 1.0 / det;
        let s = ray.origin - a;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            continue;
        }
        let q = s.cross(e1);
        let v = ray.dir.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            continue;
        }
        let d = e2.dot(q) * inv;
        if d > 1e-6 && best.is_none_or(|b| d < b) {
            best = Some(d);
        }
    }
    best
}

/// What the camera should fit on [`ViewAction::Frame`] / [`ViewAction::Reset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewAction {
    /// Fit the model, keep the view direction (key `F`).
    Frame,
    /// The home view, fitted (key `Home`).
    Reset,
}

/// The row of view controls both apps show: "Frame all" and "Reset view"
/// (setting `pending`, carried out by the next frame's view) and the
/// follow-root checkbox.
pub fn view_controls(ui: &mut egui::Ui, pending: &mut Option<ViewAction>, follow_root: &mut bool) {
    ui.horizontal(|ui| {
        if ui
            .button("Frame all")
            .on_hover_text("fit the model in the view (key F)")
            .clicked()
        {
            *pending = Some(ViewAction::Frame);
        }
        if ui
            .button("Reset view")
            .on_hover_text("front view, framed (key Home)")
            .clicked()
        {
            *pending = Some(ViewAction::Reset);
        }
        ui.checkbox(follow_root, "Follow root")
            .on_hover_text("the camera moves with the root across the floor");
    });
}

/// The view's background colour.
pub const BACKGROUND: Color32 = Color32::from_rgb(238, 240, 244);

/// The bottom-left hint of the view: its controls in one line.
pub const CONTROLS_HINT: &str =
    "drag: orbit · shift/middle drag: pan · scroll: zoom to pointer · F: frame · Home: reset";

/// Takes the whole free space of `ui` as the view and paints its
/// background. Input: a left drag orbits, a middle or shift + left drag
/// pans, scroll (or pinch) zooms toward the point under the pointer —
/// `surface(ray)` gives the hit distance on the shown surface (e.g.
/// [`raycast`] on the mesh); without a hit the point on the target's
/// plane is used. `F` and `Home` (when no text field has the keyboard)
/// are returned as a [`ViewAction`] for the caller, who knows the model's
/// bounds. Returns the view's rectangle, its response, a painter clipped
/// to it, and the requested action.
pub fn view_area(
    ui: &mut egui::Ui,
    camera: &mut OrbitCamera,
    surface: &dyn Fn(Ray) -> Option<f32>,
) -> (Rect, egui::Response, egui::Painter, Option<ViewAction>) {
    let (rect, response) =
        ui.allocate_exact_size(ui.available_size(), egui::Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, BACKGROUND);
    let shift = ui.input(|i| i.modifiers.shift);
    if response.dragged_by(egui::PointerButton::Middle)
        || (response.dragged_by(egui::PointerButton::Primary) && shift)
    {
        camera.pan(response.drag_delta(), rect.height());
    } else if response.dragged_by(egui::PointerButton::Primary) {
        camera.orbit(response.drag_delta());
    }
    if let Some(pos) = response.hover_pos() {
        let (scroll, pinch) = ui.input(|i| (i.smooth_scroll_delta, i.zoom_delta()));
        // Shift turns the wheel into a horizontal scroll: count both axes.
        let amount = scroll.x + scroll.y;
        let factor = scroll_factor(amount) / pinch;
        if factor != 1.0 && factor.is_finite() {
            let ray = camera.ray(rect, pos);
            let pivot = surface(ray).map(|t| ray.at(t));
            let p = pivot.unwrap_or_else(|| camera.point_on_target_plane(rect, pos));
            camera.zoom_about(factor, p);
        }
    }
    let action = if ui.ctx().text_edit_focused() {
        None
    } else {
        ui.input(|i| {
            if i.key_pressed(egui::Key::Home) {
                Some(ViewAction::Reset)
            } else if i.key_pressed(egui::Key::F) && i.modifiers.is_none() {
                Some(ViewAction::Frame)
            } else {
                None
            }
        })
    };
    (rect, response, painter, action)
}

/// Follow-root: keeps the root in view while a motion moves it. The
/// camera's target is shifted by the root's move across the floor (x and
/// z, world metres) since the last call; height changes are not followed
/// so the floor does not bob with the pelvis. The first call only records
/// the root.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RootFollower {
    last: Option<Vec3>,
}

impl RootFollower {
    /// Moves `camera` with `root` (world position of the skeleton's root).
    pub fn follow(&mut self, camera: &mut OrbitCamera, root: Vec3) {
        if let Some(last) = self.last {
            let d = root - last;
            if d.is_finite() {
                camera.target += Vec3::new(d.x, 0.0, d.z);
            }
        }
        self.last = Some(root);
    }

    /// Forgets the recorded root (the next call only records it): after
    /// a jump the user did not ask to follow, e.g. a new model.
    pub fn forget(&mut self) {
        self.last = None;
    }
}

/// The box of `points` (`None` when empty or not finite).
pub fn bounds(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    let mut it = points.iter().copied().filter(|p| p.is_finite());
    let first = it.next()?;
    Some(it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
}

/// World → screen for one frame of the view.
pub struct Projector {
    clip_from_world: Mat4,
    rect: Rect,
}

impl Projector {
    /// The projection of `camera` into the screen rectangle `rect` (points).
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
    /// The part palette (`unif_mesh::palette`).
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
            Shading::Parts => unif_mesh::palette::part_colour(labels.get(i).copied().unwrap_or(0)),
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
    fn rect() -> Rect {
        Rect::from_min_size(Pos2::new(100.0, 50.0), egui::vec2(400.0, 300.0))
    }

    fn oblique() -> OrbitCamera {
        OrbitCamera {
            target: Vec3::new(0.1, 0.9, -0.2),
            azimuth_deg: 37.0,
            elevation_deg: 22.0,
            distance_m: 2.5,
            fov_y_deg: FOV_Y_DEG,
        }
    }

    #[test]
    fn eye_and_basis_agree_with_the_projection() {
        let cam = oblique();
        let (f, r, u) = cam.basis();
        assert!((f.length() - 1.0).abs() < 1e-5 && (r.length() - 1.0).abs() < 1e-5);
        assert!(f.dot(r).abs() < 1e-5 && f.dot(u).abs() < 1e-5 && r.dot(u).abs() < 1e-5);
        assert!((cam.eye() - cam.target + cam.distance_m * f).length() < 1e-5);
        let proj = Projector::new(&cam, rect());
        let (c, _) = proj.project(cam.target).unwrap();
        let (pr, _) = proj.project(cam.target + 0.1 * r).unwrap();
        let (pu, _) = proj.project(cam.target + 0.1 * u).unwrap();
        assert!((c - rect().center()).length() < 1e-3);
        assert!(
            pr.x > c.x + 1.0 && (pr.y - c.y).abs() < 1e-2,
            "right is screen +x"
        );
        assert!(
            pu.y < c.y - 1.0 && (pu.x - c.x).abs() < 1e-2,
            "up is screen -y"
        );
    }

    #[test]
    fn a_pixel_ray_passes_through_what_projects_there() {
        let cam = oblique();
        let proj = Projector::new(&cam, rect());
        for p in [
            Vec3::new(0.3, 1.2, 0.1),
            Vec3::new(-0.4, 0.2, -0.5),
            Vec3::new(0.0, 1.7, 0.3),
        ] {
            let (s, _) = proj.project(p).unwrap();
            let ray = cam.ray(rect(), s);
            assert!((ray.origin - cam.eye()).length() < 1e-6);
            let along = (p - ray.origin).dot(ray.dir);
            let miss = (ray.at(along) - p).length();
            assert!(miss < 1e-4, "the ray misses {p} by {miss} m");
        }
    }

    #[test]
    fn pan_moves_a_point_on_the_target_plane_with_the_pointer() {
        let mut cam = oblique();
        let start = Pos2::new(180.0, 120.0);
        let p = cam.point_on_target_plane(rect(), start);
        let (f, _, _) = cam.basis();
        let drag = egui::vec2(37.0, -21.0);
        let before = cam;
        cam.pan(drag, rect().height());
        let (s, _) = Projector::new(&cam, rect()).project(p).unwrap();
        assert!(
            (s - (start + drag)).length() < 0.01,
            "{s:?} vs {:?}",
            start + drag
        );
        // Only the target moves, across the view.
        assert_eq!(
            (cam.azimuth_deg, cam.distance_m),
            (before.azimuth_deg, before.distance_m)
        );
        assert!((cam.target - before.target).dot(f).abs() < 1e-6);
    }

    #[test]
    fn zoom_keeps_the_pivot_under_the_pointer() {
        for pivot_on_surface in [false, true] {
            let mut cam = oblique();
            let pointer = Pos2::new(430.0, 90.0);
            let p = if pivot_on_surface {
                // A point nearer than the target plane, on the pointer's ray.
                cam.ray(rect(), pointer).at(1.7)
            } else {
                cam.point_on_target_plane(rect(), pointer)
            };
            let pivot = pivot_on_surface.then_some(p);
            let d0 = cam.distance_m;
            cam.zoom_at(300.0, rect(), pointer, pivot);
            assert!((cam.distance_m - d0 * scroll_factor(300.0)).abs() < 1e-5);
            assert!(cam.distance_m < d0, "a positive scroll comes closer");
            let (s, _) = Projector::new(&cam, rect()).project(p).unwrap();
            assert!(
                (s - pointer).length() < 0.01,
                "{s:?} drifted from {pointer:?}"
            );
            cam.zoom_at(-500.0, rect(), pointer, pivot);
            let (s, _) = Projector::new(&cam, rect()).project(p).unwrap();
            assert!(
                (s - pointer).length() < 0.01,
                "{s:?} drifted from {pointer:?}"
            );
        }
        // The limits hold.
        let mut cam = oblique();
        cam.zoom(1e6);
        assert_eq!(cam.distance_m, MIN_DISTANCE_M);
        cam.zoom(-1e6);
        assert_eq!(cam.distance_m, MAX_DISTANCE_M);
        cam.zoom_about(f32::NAN, Vec3::ZERO);
        assert_eq!(cam.distance_m, MAX_DISTANCE_M);
    }

    #[test]
    fn frame_box_fits_every_corner_with_the_margin() {
        let (lo, hi) = (Vec3::new(-0.9, -1.2, -0.3), Vec3::new(0.9, 0.6, 0.4));
        for (w, h) in [(400.0, 300.0), (300.0, 700.0), (1200.0, 300.0)] {
            let r = Rect::from_min_size(Pos2::new(10.0, 20.0), egui::vec2(w, h));
            for (az, el) in [(0.0, 0.0), (37.0, 22.0), (200.0, -60.0)] {
                let mut cam = oblique();
                cam.azimuth_deg = az;
                cam.elevation_deg = el;
                cam.target = Vec3::new(5.0, 5.0, 5.0);
                cam.frame_box(lo, hi, w / h);
                assert_eq!((cam.azimuth_deg, cam.elevation_deg), (az, el));
                let proj = Projector::new(&cam, r);
                let inner = r.shrink2(egui::vec2(
                    0.5 * FRAME_MARGIN * w - 0.5,
                    0.5 * FRAME_MARGIN * h - 0.5,
                ));
                let mut reach = 0.0f32;
                for i in 0..8 {
                    let c = Vec3::new(
                        if i & 1 == 0 { lo.x } else { hi.x },
                        if i & 2 == 0 { lo.y } else { hi.y },
                        if i & 4 == 0 { lo.z } else { hi.z },
                    );
                    let (s, _) = proj.project(c).unwrap();
                    assert!(
                        inner.contains(s),
                        "{w}x{h} az {az} el {el}: corner {c} at {s:?}"
                    );
                    let d = s - r.center();
                    reach = reach
                        .max((d.x / (0.5 * w)).abs())
                        .max((d.y / (0.5 * h)).abs());
                }
                // Not lost in the distance either: the box spans at least
                // half of the narrower half-extent.
                assert!(reach > 0.5, "{w}x{h}: the box reaches only {reach}");
            }
        }
        let mut cam = oblique();
        cam.reset(lo, hi, 4.0 / 3.0);
        assert_eq!(
            (cam.azimuth_deg, cam.elevation_deg),
            (HOME_AZIMUTH_DEG, HOME_ELEVATION_DEG)
        );
        assert!((cam.target - 0.5 * (lo + hi)).length() < 1e-6);
    }

    #[test]
    fn raycast_finds_the_nearest_face() {
        let positions = vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(-1.0, -1.0, -1.0),
            Vec3::new(1.0, -1.0, -1.0),
            Vec3::new(0.0, 1.0, -1.0),
        ];
        let tris = [[3, 4, 5], [0, 2, 1]];
        let ray = Ray {
            origin: Vec3::new(0.0, 0.0, 3.0),
            dir: Vec3::NEG_Z,
        };
        assert!((raycast(ray, &positions, &tris).unwrap() - 3.0).abs() < 1e-6);
        let miss = Ray {
            origin: Vec3::new(2.0, 0.0, 3.0),
            dir: Vec3::NEG_Z,
        };
        assert_eq!(raycast(miss, &positions, &tris), None);
        let away = Ray {
            origin: Vec3::new(0.0, 0.0, 3.0),
            dir: Vec3::Z,
        };
        assert_eq!(raycast(away, &positions, &tris), None, "behind the origin");
    }

    #[test]
    fn the_follower_moves_the_target_across_the_floor_only() {
        let mut cam = oblique();
        let t0 = cam.target;
        let mut f = RootFollower::default();
        f.follow(&mut cam, Vec3::new(1.0, 1.0, 1.0));
        assert_eq!(cam.target, t0, "the first call only records");
        f.follow(&mut cam, Vec3::new(1.5, 1.1, 0.8));
        assert!((cam.target - (t0 + Vec3::new(0.5, 0.0, -0.2))).length() < 1e-6);
        f.forget();
        f.follow(&mut cam, Vec3::new(9.0, 0.0, 9.0));
        assert!((cam.target - (t0 + Vec3::new(0.5, 0.0, -0.2))).length() < 1e-6);
        assert_eq!(bounds(&[]), None);
        assert_eq!(
            bounds(&[Vec3::ONE, Vec3::new(-1.0, 2.0, 0.0), Vec3::NAN]),
            Some((Vec3::new(-1.0, 1.0, 0.0), Vec3::new(1.0, 2.0, 1.0)))
        );
    }
}
