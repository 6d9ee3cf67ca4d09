//! The web demo's egui app: the path banner (in the page header), motion and pose controls, and
//! the 3-D view (unif-viewer's camera and CPU-shaded mesh). While a mesh is
//! on its way, the last one is carried rigidly with its parts.

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;

use egui::{Color32, RichText};
use unif_core::{Pose, UnifModel};
use unif_data::synthetic::motion::{Motion as BuiltinMotion, pose_at};
use unif_gpu::GpuContext;
use unif_mesh::Aabb;
use unif_viewer::motion::{Motion, Playback};
use unif_viewer::posing::{EULER_LIMIT_DEG, PoseEditor};
use unif_viewer::preview::display_positions;
use unif_viewer::view3d::{
    CONTROLS_HINT, OrbitCamera, Projector, RootFollower, Shading, ViewAction, bounds, raycast,
    shaded_mesh, skeleton_shapes, view_area,
};

use crate::meshing::{MeshedPose, WebMesher, describe};
use crate::status::{Status, page_time_ms, write_element};
use unif_mesh::FieldPath;

/// Frames per built-in motion cycle, and their rate (a 2 s loop).
pub const MOTION_FRAMES: usize = 60;
/// Frame rate of the built-in motions, frames per second.
pub const MOTION_FPS: f32 = 30.0;

/// The joint whose sliders show first.
pub const FIRST_JOINT: &str = "left_shoulder";

/// One cycle of a built-in (synthetic) motion as a playable motion.
pub fn builtin_motion(kind: BuiltinMotion) -> Motion {
    Motion {
        poses: (0..MOTION_FRAMES)
            .map(|i| pose_at(kind, i as f32 / MOTION_FRAMES as f32, 1.0))
            .collect(),
        fps: MOTION_FPS,
        path: PathBuf::from(format!("builtin:{}", kind.name())),
        retarget: None,
    }
}

/// What the page's URL asks for: `?resolution=N` (a power of two from 16
/// to 256) and `?cpu` (the CPU field even where WebGPU works).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PageOptions {
    /// `?resolution=N`: finest meshing resolution (`None`: the field's default).
    pub resolution: Option<u32>,
    /// `?cpu`: use the CPU field even where WebGPU works.
    pub force_cpu: bool,
}

impl PageOptions {
    /// Parses a URL query (`?a=1&b`); unknown keys and bad values are
    /// reported, not ignored.
    pub fn parse(query: &str) -> (Self, Vec<String>) {
        let mut out = Self::default();
        let mut notes = Vec::new();
        for pair in query
            .trim_start_matches('?')
            .split('&')
            .filter(|p| !p.is_empty())
        {
            let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
            match key {
                "resolution" => match value.parse::<u32>() {
                    Ok(r) if r.is_power_of_two() && (16..=256).contains(&r) => {
                        out.resolution = Some(r)
                    }
                    _ => notes.push(format!(
                        "ignored resolution={value}: a power of two from 16 to 256"
                    )),
                },
                "cpu" => out.force_cpu = true,
                _ => notes.push(format!("ignored unknown URL option {key:?}")),
            }
        }
        (out, notes)
    }
}

/// The app state.
pub struct WebApp {
    model: Rc<UnifModel>,
    mesher: WebMesher,
    editor: PoseEditor,
    camera: OrbitCamera,
    /// The camera follows the root across the floor while on.
    follow_root: bool,
    follower: RootFollower,
    /// A frame-all or reset asked for by a button, applied in the view.
    pending_view: Option<ViewAction>,
    shown: Option<MeshedPose>,
    builtin: BuiltinMotion,
    motion: Motion,
    playback: Playback,
    joint: usize,
    shading: Shading,
    show_skeleton: bool,
    status: Status,
    written: String,
    last_time_s: Option<f64>,
    /// The WebGPU device, to build a pipeline for a newly opened model.
    gpu: Option<GpuContext>,
    /// A dropped file being read (the browser reads files asynchronously).
    dropped: DroppedInbox,
}

/// A dropped file's name and its bytes (or why they could not be read).
type DroppedInbox = Rc<RefCell<Option<(String, Result<Vec<u8>, String>)>>>;

/// The name shown for the embedded demo avatar.
pub const DEMO_NAME: &str = "assets/demo.unif (embedded)";

/// The camera framing the rest pose of `model`'s skeleton.
fn framing(model: &UnifModel) -> OrbitCamera {
    let rest = Pose::rest(model.skeleton.len());
    let joints = model
        .skeleton
        .forward_kinematics(&rest)
        .map(|p| p.joints)
        .unwrap_or_default();
    let body = Aabb::body(&joints);
    let mut camera = OrbitCamera::framing(body.min, body.max);
    camera.azimuth_deg = 25.0;
    camera
}

impl WebApp {
    /// The app on `mesher`'s path; `renderer` and `adapter` describe how
    /// egui draws, `notes` go to the status.
    pub fn new(
        model: Rc<UnifModel>,
        mesher: WebMesher,
        renderer: &str,
        adapter: &str,
        notes: Vec<String>,
    ) -> Self {
        let camera = framing(&model);
        let joint = model.skeleton.joint_index(FIRST_JOINT).unwrap_or(0);
        let builtin = BuiltinMotion::Walk;
        let mut editor = PoseEditor::new(model.skeleton.len());
        editor.selected = Some(joint);
        let status = Status {
            phase: "starting".into(),
            path: Some(mesher.path()),
            renderer: renderer.into(),
            adapter: adapter.into(),
            resolution: mesher.resolution(),
            model: DEMO_NAME.into(),
            notes,
            ..Status::default()
        };
        let mut app = Self {
            model,
            mesher,
            editor,
            camera,
            follow_root: true,
            follower: RootFollower::default(),
            pending_view: None,
            shown: None,
            builtin,
            motion: builtin_motion(builtin),
            playback: Playback::default(),
            joint,
            shading: Shading::Parts,
            show_skeleton: false,
            status,
            written: String::new(),
            last_time_s: None,
            gpu: None,
            dropped: Rc::new(RefCell::new(None)),
        };
        app.mesher.request(app.editor.pose.clone());
        app.write_banner();
        app
    }

    /// Picks the path from what eframe opened: WebGPU compute on egui's own
    /// device when the adapter is WebGPU, else the CPU field.
    pub fn from_creation_context(
        cc: &eframe::CreationContext<'_>,
        options: PageOptions,
        mut notes: Vec<String>,
    ) -> Result<Self, String> {
        let model = Rc::new(crate::demo_model().map_err(|e| format!("assets/demo.unif: {e}"))?);
        let finish = |mut mesher: WebMesher, gpu, renderer: &str, adapter: &str, notes| {
            if let Some(r) = options.resolution {
                mesher.set_resolution(r);
            }
            let mut app = Self::new(model.clone(), mesher, renderer, adapter, notes);
            app.gpu = gpu;
            #[cfg(target_arch = "wasm32")]
            crate::web::set_repaint(cc.egui_ctx.clone());
            app
        };
        let Some(rs) = cc.wgpu_render_state.as_ref() else {
            return Ok(finish(
                WebMesher::cpu(model.clone()),
                None,
                "none",
                "none",
                notes,
            ));
        };
        let info = rs.adapter.get_info();
        let renderer = match info.backend {
            wgpu::Backend::BrowserWebGpu => "WebGPU".to_string(),
            wgpu::Backend::Gl if cfg!(target_arch = "wasm32") => "WebGL2".to_string(),
            other => format!("{other:?}"),
        };
        let ctx = GpuContext {
            device: rs.device.clone(),
            queue: rs.queue.clone(),
            info: info.clone(),
        };
        let adapter = ctx.describe();
        let mut gpu = None;
        let mesher = if options.force_cpu {
            notes.push("?cpu: the CPU field meshes".into());
            WebMesher::cpu(model.clone())
        } else if info.backend == wgpu::Backend::BrowserWebGpu {
            match WebMesher::gpu(model.clone(), &ctx) {
                Ok(m) => {
                    gpu = Some(ctx);
                    m
                }
                Err(e) => {
                    notes.push(format!("WebGPU compute failed ({e}); using the CPU field"));
                    WebMesher::cpu(model.clone())
                }
            }
        } else {
            notes.push("no WebGPU adapter: the CPU field meshes, egui draws with WebGL2".into());
            WebMesher::cpu(model.clone())
        };
        Ok(finish(mesher, gpu, &renderer, &adapter, notes))
    }

    /// Opens a `.unif` model (the bytes of the file `name`) in place of the
    /// current one, meshed on the same path; the pose starts at rest.
    pub fn open_model_bytes(&mut self, name: &str, bytes: &[u8]) -> Result<(), String> {
        let (model, _) =
            unif_core::model_file::decode(bytes).map_err(|e| format!("{name}: {e}"))?;
        if !model.skeleton.is_smpl_tree() {
            return Err(format!(
                "{name}: a {}-joint skeleton; the sliders and motions here need SMPL's 24 joints",
                model.skeleton.len()
            ));
        }
        let model = Rc::new(model);
        let resolution = self.mesher.resolution();
        let mut mesher = match (&self.gpu, self.mesher.path()) {
            (Some(ctx), FieldPath::Gpu) => {
                WebMesher::gpu(model.clone(), ctx).map_err(|e| format!("{name}: {e}"))?
            }
            _ => WebMesher::cpu(model.clone()),
        };
        mesher.set_resolution(resolution);
        self.camera = framing(&model);
        self.follower.forget();
        self.editor = PoseEditor::new(model.skeleton.len());
        self.editor.selected = Some(self.joint);
        self.playback.playing = false;
        self.shown = None;
        mesher.request(self.editor.pose.clone());
        self.mesher = mesher;
        self.model = model;
        self.status.model = name.to_string();
        self.status.error = None;
        Ok(())
    }

    /// Starts reading files dropped on the page (or picked in its file
    /// input); opens one once read.
    fn take_dropped_files(&mut self, ctx: &egui::Context) {
        #[cfg(target_arch = "wasm32")]
        if let Some(picked) = crate::web::take_picked() {
            *self.dropped.borrow_mut() = Some(picked);
        }
        let files = ctx.input(|i| i.raw.dropped_files.clone());
        if let Some(file) = files.last() {
            let name = file.path().display().to_string();
            let inbox = self.dropped.clone();
            #[cfg(target_arch = "wasm32")]
            {
                let file = file.clone();
                let ctx = ctx.clone();
                wasm_bindgen_futures::spawn_local(async move {
                    let bytes = file.bytes_async().await;
                    *inbox.borrow_mut() = Some((name, bytes));
                    ctx.request_repaint();
                });
            }
            #[cfg(not(target_arch = "wasm32"))]
            {
                *inbox.borrow_mut() = Some((name, file.bytes()));
            }
        }
        let read = self.dropped.borrow_mut().take();
        if let Some((name, bytes)) = read {
            let opened = bytes
                .map_err(|e| format!("{name}: {e}"))
                .and_then(|b| self.open_model_bytes(&name, &b));
            if let Err(e) = opened {
                log::error!("{e}");
                self.status.error = Some(e);
            }
        }
    }

    /// The page's state (what the page writes into its `status` element).
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// The human-readable line of the page's header.
    pub fn banner(&self) -> String {
        let path = self.mesher.path();
        format!(
            "Meshing: {} at {}³ · drawing: {} · {}",
            describe(path),
            self.mesher.resolution(),
            self.status.renderer,
            self.status.adapter
        )
    }

    fn write_banner(&self) {
        write_element("path", &self.banner());
    }

    /// One frame: advance the motion, run the mesher, draw.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        let now_s = ui.input(|i| i.time);
        let dt = self.last_time_s.map_or(0.0, |t| (now_s - t) as f32);
        self.last_time_s = Some(now_s);

        if self.playback.playing {
            self.playback.advance(&self.motion, dt.min(0.1));
            let f = self.playback.frame(&self.motion);
            if self.editor.pose != self.motion.poses[f] {
                self.editor.set_pose(self.motion.poses[f].clone());
                self.status.motion_frames += 1;
            }
        }
        self.take_dropped_files(&ctx);
        let waker = ctx.clone();
        if let Some(result) = self.mesher.step(move || waker.request_repaint()) {
            self.receive(result);
        }

        if self.follow_root {
            let root = self
                .model
                .skeleton
                .rest_joints()
                .first()
                .copied()
                .unwrap_or_default()
                + self.editor.pose.root_translation;
            self.follower.follow(&mut self.camera, root);
        } else {
            self.follower.forget();
        }
        let before = self.editor.pose.clone();
        egui::Panel::left("controls")
            .resizable(false)
            .default_size(280.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.controls(ui));
            });
        egui::CentralPanel::default().show(ui, |ui| self.view(ui));

        if self.editor.pose != before && !self.playback.playing {
            self.status.slider_edits += 1;
        }
        if self.editor.pose != before || self.playback.playing {
            self.mesher.request(self.editor.pose.clone());
        }
        self.status.playing = self.playback.playing;
        self.status.phase = if self.status.error.is_some() {
            "error"
        } else if self.mesher.is_busy() {
            "meshing"
        } else {
            "ready"
        }
        .into();
        let json = self.status.to_json();
        if json != self.written {
            write_element("status", &json);
            self.written = json;
        }
        if self.playback.playing || self.mesher.wants_frames() {
            ctx.request_repaint();
        }
    }

    fn receive(&mut self, result: Result<MeshedPose, String>) {
        match result {
            Ok(m) => {
                self.status.meshes += 1;
                self.status.triangles = m.mesh.triangles.len();
                self.status.last_mesh_ms = 1000.0 * m.seconds;
                if self.status.first_mesh_at_ms.is_none() {
                    self.status.first_mesh_at_ms = Some(page_time_ms());
                }
                self.status.error = None;
                self.shown = Some(m);
            }
            Err(e) => {
                log::error!("meshing failed: {e}");
                self.status.error = Some(e);
            }
        }
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.heading("UNIF avatar");
        let colour = match self.mesher.path() {
            FieldPath::Gpu => Color32::from_rgb(20, 120, 60),
            FieldPath::Cpu => Color32::from_rgb(160, 90, 0),
        };
        ui.label(
            RichText::new(format!(
                "{} · {}³ · drawn with {}",
                describe(self.mesher.path()),
                self.mesher.resolution(),
                self.status.renderer
            ))
            .color(colour),
        );
        ui.label(RichText::new(format!("Model: {}", self.status.model)).small());
        ui.label(
            RichText::new("Open another .unif with the header's file button, or drop one here.")
                .small()
                .weak(),
        );
        ui.separator();
        ui.label(RichText::new("Motion").strong());
        ui.horizontal(|ui| {
            let label = if self.playback.playing {
                "Pause"
            } else {
                "▶ Play"
            };
            let r = ui.button(label);
            let b = r.rect;
            self.status.play_rect = Some([b.left(), b.top(), b.width(), b.height()]);
            if r.clicked() {
                self.playback.playing = !self.playback.playing;
            }
            egui::ComboBox::from_id_salt("motion")
                .selected_text(self.builtin.name())
                .show_ui(ui, |ui| {
                    for kind in BuiltinMotion::ALL {
                        if ui
                            .selectable_value(&mut self.builtin, kind, kind.name())
                            .clicked()
                        {
                            self.motion = builtin_motion(kind);
                            self.playback.time_s = 0.0;
                        }
                    }
                });
        });
        let mut frame = self.playback.frame(&self.motion);
        let r = ui.add(egui::Slider::new(&mut frame, 0..=MOTION_FRAMES - 1).text("frame"));
        if r.changed() {
            self.playback.seek(&self.motion, frame);
            self.editor.set_pose(self.motion.poses[frame].clone());
        }
        ui.separator();

        ui.label(RichText::new("Pose").strong());
        let names = self.model.skeleton.names().to_vec();
        egui::ComboBox::from_id_salt("joint")
            .selected_text(names[self.joint].as_str())
            .show_ui(ui, |ui| {
                for (j, name) in names.iter().enumerate() {
                    ui.selectable_value(&mut self.joint, j, name);
                }
            });
        self.editor.selected = Some(self.joint);
        ui.label(
            RichText::new("rotation relative to the parent joint, Euler X, Y, Z, degrees").small(),
        );
        let mut e = self.editor.euler_deg(self.joint);
        let mut changed = false;
        for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
            ui.horizontal(|ui| {
                ui.label(*axis);
                let r = ui.add(
                    egui::Slider::new(&mut e[k], -EULER_LIMIT_DEG..=EULER_LIMIT_DEG)
                        .show_value(false),
                );
                ui.label(format!("{:6.1}°", e[k]));
                let b = r.rect;
                self.status.slider_rects[k] = Some([b.left(), b.top(), b.width(), b.height()]);
                changed |= r.changed();
            });
        }
        if changed {
            self.playback.playing = false;
            self.editor.set_euler_deg(self.joint, e);
        }
        ui.horizontal(|ui| {
            if ui.button("Reset joint").clicked() {
                self.editor.reset_joint(self.joint);
            }
            if ui.button("Reset pose").clicked() {
                self.playback.playing = false;
                self.editor.reset();
            }
        });
        ui.separator();

        ui.label(RichText::new("View").strong());
        ui.horizontal(|ui| {
            ui.checkbox(&mut self.show_skeleton, "Skeleton");
            let mut parts = self.shading == Shading::Parts;
            if ui.checkbox(&mut parts, "Part colours").changed() {
                self.shading = if parts { Shading::Parts } else { Shading::Clay };
            }
        });
        unif_viewer::view3d::view_controls(ui, &mut self.pending_view, &mut self.follow_root);
        ui.separator();
        ui.label(RichText::new("Mesh").strong());
        let s = &self.status;
        ui.label(format!(
            "{} triangles · {} meshes · last {:.0} ms",
            s.triangles, s.meshes, s.last_mesh_ms
        ));
        if let Some((done, all)) = self.mesher.progress() {
            ui.label(format!("meshing: level {done} of {all}"));
        }
        for n in &s.notes {
            ui.label(RichText::new(n).small().weak());
        }
        if let Some(e) = &s.error {
            ui.colored_label(Color32::RED, e);
        }
    }

    fn view(&mut self, ui: &mut egui::Ui) {
        let displayed = self.shown.as_ref().map(|s| {
            display_positions(
                &self.model,
                &s.mesh.positions,
                s.mesh.labels.as_deref().unwrap_or_default(),
                &s.pose,
                &s.frames,
                &self.editor.pose,
            )
            .map_or_else(|| s.mesh.positions.clone(), |(p, _)| p)
        });
        let triangles: &[[u32; 3]] = self.shown.as_ref().map_or(&[], |s| &s.mesh.triangles);
        let positions = displayed.as_deref().unwrap_or(&[]);
        let surface = |ray| raycast(ray, positions, triangles);
        let (rect, _response, painter, key_action) = view_area(ui, &mut self.camera, &surface);
        self.status.view_rect = Some([rect.left(), rect.top(), rect.width(), rect.height()]);
        if let Some(action) = self.pending_view.take().or(key_action) {
            let joints = self
                .model
                .skeleton
                .forward_kinematics(&self.editor.pose)
                .map(|p| p.joints)
                .unwrap_or_default();
            let fit = displayed.as_deref().and_then(bounds).unwrap_or_else(|| {
                let b = Aabb::body(&joints);
                (b.min, b.max)
            });
            let aspect = rect.width() / rect.height().max(1.0);
            match action {
                ViewAction::Frame => self.camera.frame_box(fit.0, fit.1, aspect),
                ViewAction::Reset => self.camera.reset(fit.0, fit.1, aspect),
            }
        }
        let proj = Projector::new(&self.camera, rect);
        if let (Some(s), Some(positions)) = (&self.shown, &displayed) {
            let mesh = shaded_mesh(
                positions,
                &s.mesh.triangles,
                s.mesh.labels.as_deref().unwrap_or_default(),
                self.shading,
                &self.camera,
                &proj,
            );
            painter.add(egui::Shape::mesh(mesh));
        } else {
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "meshing the avatar…",
                egui::FontId::proportional(18.0),
                Color32::from_gray(90),
            );
        }
        if self.show_skeleton {
            let joints = self
                .model
                .skeleton
                .forward_kinematics(&self.editor.pose)
                .map(|p| p.joints)
                .unwrap_or_default();
            painter.extend(skeleton_shapes(
                &joints,
                self.model.skeleton.parents(),
                self.editor.selected,
                &proj,
            ));
        }
        painter.text(
            rect.left_bottom() + egui::vec2(8.0, -8.0),
            egui::Align2::LEFT_BOTTOM,
            CONTROLS_HINT,
            egui::FontId::proportional(12.0),
            Color32::from_gray(110),
        );
    }
}

impl eframe::App for WebApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn url_options_parse_and_bad_ones_are_reported() {
        let (o, notes) = PageOptions::parse("?resolution=64&cpu");
        assert_eq!(
            o,
            PageOptions {
                resolution: Some(64),
                force_cpu: true
            }
        );
        assert!(notes.is_empty());
        let (o, notes) = PageOptions::parse("?resolution=100&zoom=2");
        assert_eq!(o, PageOptions::default());
        assert_eq!(notes.len(), 2, "{notes:?}");
        assert_eq!(PageOptions::parse("").0, PageOptions::default());
    }

    #[test]
    fn builtin_motions_fit_the_demo_skeleton_and_move() {
        let model = crate::demo_model().unwrap();
        for kind in BuiltinMotion::ALL {
            let m = builtin_motion(kind);
            assert_eq!(m.len(), MOTION_FRAMES);
            for p in &m.poses {
                p.validate(model.skeleton.len()).unwrap();
            }
            assert_ne!(
                m.poses[0],
                m.poses[MOTION_FRAMES / 4],
                "{} is still",
                kind.name()
            );
        }
    }

    #[test]
    fn a_dropped_model_replaces_the_demo_and_bad_files_are_errors() {
        let model = Rc::new(crate::demo_model().unwrap());
        let mut app = WebApp::new(model.clone(), WebMesher::cpu(model), "test", "test", vec![]);
        assert_eq!(app.status().model, DEMO_NAME);

        let err = app
            .open_model_bytes("junk.unif", b"not a model")
            .unwrap_err();
        assert!(err.starts_with("junk.unif: "), "{err}");
        let truncated = &crate::DEMO_MODEL[..crate::DEMO_MODEL.len() / 2];
        let err = app.open_model_bytes("half.unif", truncated).unwrap_err();
        assert!(err.starts_with("half.unif: "), "{err}");
        assert_eq!(
            app.status().model,
            DEMO_NAME,
            "a failed open keeps the model"
        );

        app.editor.set_euler_deg(app.joint, [0.0, 0.0, -60.0]);
        app.open_model_bytes("copy.unif", crate::DEMO_MODEL)
            .unwrap();
        assert_eq!(app.status().model, "copy.unif");
        assert!(app.editor.is_rest(), "a new model starts at rest");
        assert!(app.mesher.is_busy(), "and is being meshed");
    }
}
