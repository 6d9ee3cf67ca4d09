//! The viewer app: a side panel (model, joints, rotation sliders, motion
//! timeline, meshing, export) and the 3-D view. While the pose changes
//! (a slider is dragged, a motion plays) the mesher is asked for the
//! interactive resolution and the last mesh is carried rigidly with its
//! parts meanwhile; when the pose has been still for [`SETTLE_S`] the
//! refined resolution is requested.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use egui::{Color32, RichText};
use glam::Vec3;
use unif_core::{PartFrame, Pose, UnifModel};

use crate::export::{export_mesh, write_screenshot};
use crate::mesher::{MeshResult, Mesher, MesherEvent};
use crate::model_source::{LoadedModel, ModelSource, choose_model};
use crate::motion::{Motion, Playback, load_motion};
use crate::posing::{EULER_LIMIT_DEG, PoseEditor};
use crate::preview::frames_for;
use crate::view3d::{
    CONTROLS_HINT, OrbitCamera, Projector, RootFollower, Shading, ViewAction, bounds, pick_joint,
    raycast, shaded_mesh, skeleton_shapes, view_area,
};
use unif_mesh::FieldChoice;

/// Seconds without a pose change before the refined mesh is requested.
pub const SETTLE_S: f64 = 0.3;
/// Pixels around a joint's projection that pick it.
pub const PICK_RADIUS: f32 = 12.0;

/// Scripted runs of the app (CI screenshots, measurements).
#[derive(Debug, Clone, PartialEq)]
pub enum Automation {
    /// Apply a sample pose, wait for its refined mesh, save a screenshot of
    /// the window as PNG, close.
    Screenshot(PathBuf),
    /// Swing the left shoulder every frame for `seconds` as a slider drag
    /// would, print frames per second and mesh updates, close.
    PoseBench {
        /// How long to swing, seconds.
        seconds: f32,
    },
}

/// Start-up settings (the binary fills them from its arguments).
#[derive(Debug, Clone)]
pub struct ViewerOptions {
    /// `.unif` model to open (`None`: the demo avatar, else an initialised model).
    pub model_path: Option<PathBuf>,
    /// Motion file to open at start (JSON, NPZ or BVH).
    pub motion_path: Option<PathBuf>,
    /// Motions are z-up (AMASS): turn them to unif's y-up world.
    pub z_up: bool,
    /// Which field meshes (Auto, CPU or GPU).
    pub backend: FieldChoice,
    /// Finest cells along the body box while posing (power of two).
    pub interactive_resolution: u32,
    /// Finest cells once the pose is still (power of two).
    pub refined_resolution: u32,
    /// A scripted run instead of an interactive session.
    pub automation: Option<Automation>,
}

impl Default for ViewerOptions {
    fn default() -> Self {
        Self {
            model_path: None,
            motion_path: None,
            z_up: false,
            backend: FieldChoice::Auto,
            interactive_resolution: 32,
            refined_resolution: 64,
            automation: None,
        }
    }
}

/// What a scripted run ended with (read by the binary after the window
/// closes): `None` while running.
pub type Outcome = Arc<Mutex<Option<Result<String, String>>>>;

/// An extracted mesh and the pose it was extracted in.
pub struct ShownMesh {
    /// The extracted mesh, world frame, metres.
    pub mesh: unif_mesh::Mesh,
    /// The pose it was extracted in.
    pub pose: Pose,
    /// Finest cells along the body box it was extracted with.
    pub resolution: u32,
    /// World-from-part frames of that pose (to carry the mesh rigidly while posing).
    pub frames: Vec<PartFrame>,
    /// Wall time of the extraction, seconds.
    pub seconds: f32,
}

/// Figures shown in the panel and printed by [`Automation::PoseBench`].
#[derive(Debug, Clone, Default)]
pub struct Stats {
    /// Frames drawn.
    pub frames: u64,
    /// Meshes received from the mesher.
    pub meshes_received: u64,
    /// Extraction seconds of those meshes, summed.
    pub mesh_seconds_total: f64,
    /// Seconds spent in [`ViewerApp::show`] (building the UI and the view).
    pub ui_seconds_total: f64,
    /// Recent frame durations, seconds (for the fps readout).
    pub recent_dt: Vec<f32>,
}

impl Stats {
    /// Frames per second over `recent_dt` (0 before any frame).
    pub fn fps(&self) -> f32 {
        let total: f32 = self.recent_dt.iter().sum();
        if total > 0.0 {
            self.recent_dt.len() as f32 / total
        } else {
            0.0
        }
    }
}

/// The viewer: the model, its pose and motion, the mesher and the UI state.
pub struct ViewerApp {
    /// The model shown.
    pub model: Arc<UnifModel>,
    /// Where it came from.
    pub source: ModelSource,
    /// The pose being edited and the selected joint.
    pub editor: PoseEditor,
    /// The motion opened, if any.
    pub motion: Option<Motion>,
    /// Playback clock of the motion.
    pub playback: Playback,
    /// The last mesh received, if any.
    pub shown: Option<ShownMesh>,
    /// How the surface is coloured.
    pub shading: Shading,
    /// Draw the skeleton over the mesh.
    pub show_skeleton: bool,
    /// Draw the mesh.
    pub show_mesh: bool,
    /// The 3-D view's camera.
    pub camera: OrbitCamera,
    /// The camera follows the root across the floor (a walker stays in
    /// view) while this is on.
    pub follow_root: bool,
    follower: RootFollower,
    /// A frame-all or reset asked for by a button, applied in the view.
    pending_view: Option<ViewAction>,
    /// Finest cells along the body box while posing (power of two).
    pub interactive_resolution: u32,
    /// Finest cells once the pose is still (power of two).
    pub refined_resolution: u32,
    /// Which field the mesher was asked for.
    pub backend: FieldChoice,
    /// What the mesher reports about its field (shown in the panel).
    pub backend_name: String,
    /// Messages for the user (newest last): errors, exports, warnings.
    pub log: Vec<String>,
    /// Figures shown in the panel.
    pub stats: Stats,
    /// Text of the model path box.
    pub model_path_text: String,
    /// Text of the motion path box.
    pub motion_path_text: String,
    /// Motions opened from now on are z-up (AMASS) and are turned to y-up.
    pub z_up: bool,
    /// Whether the loaded motion was turned from z-up (kept for reloading
    /// it on another model).
    motion_z_up: bool,
    /// Text of the export path box (`.ply` or `.glb`).
    pub export_path_text: String,
    /// GLB exports stand on the floor (origin under the pelvis).
    pub export_on_floor: bool,
    /// Text of the screenshot path box (`.png`).
    pub screenshot_path_text: String,
    /// Screen rectangle of the 3-D view in the last frame (points).
    pub last_view_rect: egui::Rect,
    mesher: Mesher,
    requested: Option<(Pose, u32)>,
    last_change_s: f64,
    last_frame_s: Option<f64>,
    repaint: Arc<Mutex<Option<egui::Context>>>,
    automation: Option<Automation>,
    automation_start: Option<Instant>,
    outcome: Outcome,
    screenshot_pending: bool,
    /// Messages from callbacks on other threads (screenshots).
    async_log: Arc<Mutex<Vec<String>>>,
}

impl ViewerApp {
    /// Opens the model (or the demo avatar) and starts the mesher. A bad
    /// model path is an error; a bad motion path is logged in the panel.
    pub fn new(opts: ViewerOptions) -> Result<Self, crate::ViewerError> {
        let (loaded, warnings) = choose_model(opts.model_path.as_deref())?;
        let repaint: Arc<Mutex<Option<egui::Context>>> = Arc::new(Mutex::new(None));
        let LoadedModel { model, source, .. } = loaded;
        let model = Arc::new(model);
        let mesher = spawn_mesher(&model, opts.backend, &repaint);
        let joints = model.skeleton.len();
        let rest_joints = model.skeleton.rest_joints().to_vec();
        let (lo, hi) = bounds(&rest_joints).unwrap_or((Vec3::ZERO, Vec3::ZERO));
        let mut app = Self {
            editor: PoseEditor::new(joints),
            motion: None,
            playback: Playback::default(),
            shown: None,
            shading: Shading::Parts,
            show_skeleton: true,
            show_mesh: true,
            camera: OrbitCamera::framing(lo - Vec3::splat(0.25), hi + Vec3::splat(0.25)),
            follow_root: true,
            follower: RootFollower::default(),
            pending_view: None,
            interactive_resolution: opts.interactive_resolution,
            refined_resolution: opts.refined_resolution,
            backend: opts.backend,
            backend_name: "starting…".into(),
            log: warnings,
            stats: Stats::default(),
            model_path_text: match &source {
                ModelSource::File(p) | ModelSource::Demo(p) => p.display().to_string(),
                ModelSource::Initialised => String::new(),
            },
            motion_path_text: opts
                .motion_path
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            z_up: opts.z_up,
            motion_z_up: opts.z_up,
            export_path_text: "unif-mesh.ply".into(),
            export_on_floor: true,
            screenshot_path_text: "unif-screenshot.png".into(),
            last_view_rect: egui::Rect::NOTHING,
            model,
            source,
            mesher,
            requested: None,
            last_change_s: f64::NEG_INFINITY,
            last_frame_s: None,
            repaint,
            automation: opts.automation,
            automation_start: None,
            outcome: Arc::new(Mutex::new(None)),
            screenshot_pending: false,
            async_log: Arc::new(Mutex::new(Vec::new())),
        };
        if let Some(p) = opts.motion_path {
            app.open_motion(&p);
        }
        if matches!(app.automation, Some(Automation::Screenshot(_))) {
            app.apply_sample_pose();
        }
        Ok(app)
    }

    /// The result of a scripted run, filled when it ends.
    pub fn outcome(&self) -> Outcome {
        self.outcome.clone()
    }

    /// Replaces the model (from the path field); keeps the pose when the
    /// joint counts agree, and the motion with its playback when it fits
    /// the new skeleton. A motion is read again, keeping its frame, loop,
    /// rate and z-up turn, when the hierarchy differs (a manifest on
    /// another hierarchy is then refused; pose files and npz are matched by
    /// joint name) or when a BVH meets other rest joints (it is retargeted
    /// to them).
    pub fn open_model(&mut self, path: &Path) {
        match choose_model(Some(path)) {
            Ok((loaded, warnings)) => {
                self.log.extend(warnings);
                let model = Arc::new(loaded.model);
                if model.skeleton.len() != self.editor.joint_count() {
                    self.editor = PoseEditor::new(model.skeleton.len());
                }
                let (old, new) = (&self.model.skeleton, &model.skeleton);
                let reload = self.motion.take_if(|m| {
                    new.pose_mismatch(old).is_some()
                        || (m.retarget.is_some() && new.rest_joints() != old.rest_joints())
                });
                self.mesher = spawn_mesher(&model, self.backend, &self.repaint);
                self.backend_name = "starting…".into();
                self.model = model;
                self.source = loaded.source;
                self.shown = None;
                self.requested = None;
                self.follower.forget();
                self.pending_view = Some(ViewAction::Reset);
                self.log.push(format!("opened {}", path.display()));
                if let Some(old) = reload {
                    self.reload_motion(&old);
                }
            }
            Err(e) => self
                .log
                .push(format!("error: {}", unif_core::report::error_report(&e))),
        }
    }

    /// `old` read again for the current model, as it was loaded (z-up
    /// turn) and played (rate, loop, frame); errors go to the log.
    fn reload_motion(&mut self, old: &Motion) {
        match self.read_motion(&old.path, self.motion_z_up) {
            Ok(mut m) => {
                m.fps = old.fps;
                let frame = self.playback.frame(old).min(m.len() - 1);
                self.playback.seek(&m, frame);
                self.log.push(format!(
                    "motion {} read again for the new skeleton",
                    old.path.display()
                ));
                self.show_motion(m, frame);
            }
            Err(e) => self.log.push(format!(
                "error: the motion no longer fits: {}",
                unif_core::report::error_report(&e)
            )),
        }
    }

    /// Puts `m` on the timeline with the pose of `frame`, logging its
    /// retargeting.
    fn show_motion(&mut self, m: Motion, frame: usize) {
        if let Some(r) = &m.retarget {
            self.log.extend(r.lines());
        }
        self.editor.set_pose(m.poses[frame].clone());
        self.motion = Some(m);
    }

    /// A motion for the current model, turned from z-up when `z_up`.
    fn read_motion(&self, path: &Path, z_up: bool) -> Result<Motion, crate::ViewerError> {
        let mut m = load_motion(path, &self.model.skeleton)?;
        if z_up {
            unif_core::poses_z_up_to_y_up(&self.model.skeleton, &mut m.poses);
        }
        Ok(m)
    }

    /// Loads a motion for the timeline (errors go to the log).
    pub fn open_motion(&mut self, path: &Path) {
        match self.read_motion(path, self.z_up) {
            Ok(m) => {
                self.motion_z_up = self.z_up;
                self.log.push(format!(
                    "motion {}: {} frames at {} fps",
                    path.display(),
                    m.len(),
                    m.fps
                ));
                self.playback = Playback::default();
                self.show_motion(m, 0);
            }
            Err(e) => self
                .log
                .push(format!("error: {}", unif_core::report::error_report(&e))),
        }
    }

    /// Shoulders down 60°, left elbow bent 45°, left elbow selected (the
    /// screenshot's pose).
    pub fn apply_sample_pose(&mut self) {
        let s = &self.model.skeleton;
        let set = |ed: &mut PoseEditor, name: &str, e: [f32; 3]| {
            if let Some(j) = s.joint_index(name) {
                ed.set_euler_deg(j, e);
            }
        };
        set(&mut self.editor, "left_shoulder", [0.0, 0.0, -60.0]);
        set(&mut self.editor, "right_shoulder", [0.0, 0.0, 60.0]);
        set(&mut self.editor, "left_elbow", [0.0, -45.0, 0.0]);
        set(&mut self.editor, "left_knee", [30.0, 0.0, 0.0]);
        self.editor.selected = s.joint_index("left_elbow");
    }

    /// Whether a mesher request is queued or running.
    pub fn meshing(&self) -> bool {
        self.mesher.is_busy()
    }

    /// Takes the mesher's events; returns how many meshes arrived.
    pub fn receive_meshes(&mut self) -> usize {
        let mut n = 0;
        for ev in self.mesher.poll() {
            match ev {
                MesherEvent::Ready(name) => self.backend_name = name,
                MesherEvent::Failed(message) => {
                    self.backend_name = format!("no field: {message}");
                    self.log.push(format!("error: meshing: {message}"));
                    // A scripted run cannot get its mesh: end it with the reason.
                    if self.automation.is_some() {
                        let mut outcome = self.outcome.lock().expect("outcome lock");
                        if outcome.is_none() {
                            *outcome = Some(Err(format!("meshing: {message}")));
                        }
                    }
                }
                MesherEvent::Mesh(r) => {
                    n += 1;
                    self.accept(r);
                }
            }
        }
        n
    }

    /// Blocks until the mesher has answered the last request (tests).
    pub fn wait_for_mesh(&mut self, timeout: std::time::Duration) -> bool {
        let t0 = Instant::now();
        loop {
            self.receive_meshes();
            let done = match (&self.shown, &self.requested) {
                (Some(s), Some((p, r))) => s.pose == *p && s.resolution == *r,
                _ => false,
            };
            if done {
                return true;
            }
            if t0.elapsed() > timeout {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }

    fn accept(&mut self, r: MeshResult) {
        self.stats.meshes_received += 1;
        self.stats.mesh_seconds_total += r.seconds as f64;
        match r.mesh {
            Ok(mesh) => {
                let frames = frames_for(&self.model, &r.pose).unwrap_or_default();
                self.shown = Some(ShownMesh {
                    mesh,
                    pose: r.pose,
                    resolution: r.resolution,
                    frames,
                    seconds: r.seconds,
                });
            }
            Err(e) => self.log.push(format!("meshing failed: {e}")),
        }
    }

    /// Asks for the mesh the current state needs, unless already asked.
    fn request_mesh(&mut self, now_s: f64) {
        let settled = now_s - self.last_change_s >= SETTLE_S && !self.playback.playing;
        let res = if settled {
            self.refined_resolution
        } else {
            self.interactive_resolution
        };
        let want = (self.editor.pose.clone(), res);
        if self.requested.as_ref() != Some(&want) {
            // A still pose already meshed at the refined resolution needs
            // nothing more.
            if let Some(s) = &self.shown
                && s.pose == want.0
                && s.resolution == self.refined_resolution
            {
                return;
            }
            self.mesher.request(want.0.clone(), want.1);
            self.requested = Some(want);
        }
    }

    /// Current mesh positions: the extracted mesh, carried to the edited
    /// pose when it differs.
    fn display_positions(&self) -> Option<(Vec<Vec3>, bool)> {
        let s = self.shown.as_ref()?;
        crate::preview::display_positions(
            &self.model,
            &s.mesh.positions,
            s.mesh.labels.as_deref().unwrap_or_default(),
            &s.pose,
            &s.frames,
            &self.editor.pose,
        )
    }

    /// One frame of the whole UI (called by [`eframe::App::ui`] and by tests).
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let t0 = Instant::now();
        self.show_inner(ui);
        self.stats.ui_seconds_total += t0.elapsed().as_secs_f64();
    }

    fn show_inner(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        if let Ok(mut r) = self.repaint.lock()
            && r.is_none()
        {
            *r = Some(ctx.clone());
        }
        let now_s = ui.input(|i| i.time);
        let dt = self.last_frame_s.map_or(0.0, |t| (now_s - t) as f32);
        self.last_frame_s = Some(now_s);
        self.stats.frames += 1;
        if dt > 0.0 {
            self.stats.recent_dt.push(dt);
            let n = self.stats.recent_dt.len();
            if n > 60 {
                self.stats.recent_dt.drain(..n - 60);
            }
        }
        self.receive_meshes();
        if let Ok(mut l) = self.async_log.lock() {
            self.log.append(&mut l);
        }
        let before = self.editor.pose.clone();
        self.run_automation(&ctx, now_s);
        if let Some(m) = &self.motion {
            let f0 = self.playback.frame(m);
            self.playback.advance(m, dt);
            let f1 = self.playback.frame(m);
            if f1 != f0 || (self.playback.playing && self.editor.pose != m.poses[f1]) {
                self.editor.set_pose(m.poses[f1].clone());
            }
        }
        if self.follow_root {
            let root = self
                .model
                .skeleton
                .rest_joints()
                .first()
                .copied()
                .unwrap_or(Vec3::ZERO)
                + self.editor.pose.root_translation;
            self.follower.follow(&mut self.camera, root);
        } else {
            self.follower.forget();
        }
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                // A solid, always-visible bar: the panel can be taller than
                // the window (720 points with a motion loaded), and egui's
                // default floating bar is invisible until hovered, which
                // hides that Export is below.
                ui.style_mut().spacing.scroll = egui::style::ScrollStyle::solid();
                egui::ScrollArea::vertical()
                    .id_salt("controls_scroll")
                    .auto_shrink([false, false])
                    .scroll_bar_visibility(egui::scroll_area::ScrollBarVisibility::AlwaysVisible)
                    .show(ui, |ui| self.controls(ui));
            });
        egui::CentralPanel::default().show(ui, |ui| self.view(ui));
        if self.editor.pose != before {
            self.last_change_s = now_s;
        }
        self.request_mesh(now_s);
        if self.playback.playing || self.automation.is_some() {
            ctx.request_repaint();
        } else if now_s - self.last_change_s < SETTLE_S {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(SETTLE_S));
        }
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.heading("unif viewer");
        ui.label(RichText::new(self.source.describe()).small());
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.model_path_text)
                    .hint_text("path/to/model.unif")
                    .desired_width(190.0),
            );
            if ui.button("Open model").clicked() {
                let p = PathBuf::from(self.model_path_text.trim());
                self.open_model(&p);
            }
        });
        ui.separator();
        ui.horizontal(|ui| {
            ui.checkbox(&mut self.show_mesh, "Mesh");
            ui.checkbox(&mut self.show_skeleton, "Skeleton");
            let mut parts = self.shading == Shading::Parts;
            if ui.checkbox(&mut parts, "Part colours").changed() {
                self.shading = if parts { Shading::Parts } else { Shading::Clay };
            }
        });
        crate::view3d::view_controls(ui, &mut self.pending_view, &mut self.follow_root);
        ui.separator();
        ui.label(RichText::new("Joints").strong());
        egui::ScrollArea::vertical()
            .id_salt("joints")
            .max_height(150.0)
            .show(ui, |ui| {
                for (j, name) in self.model.skeleton.names().iter().enumerate() {
                    let sel = self.editor.selected == Some(j);
                    if ui.selectable_label(sel, name).clicked() {
                        self.editor.selected = Some(j);
                    }
                }
            });
        if let Some(j) = self.editor.selected {
            let name = self.model.skeleton.names()[j].clone();
            ui.label(format!(
                "{name}: rotation relative to its parent, Euler X, Y, Z (intrinsic), degrees"
            ));
            let mut e = self.editor.euler_deg(j);
            let mut changed = false;
            for (k, axis) in ["X (deg)", "Y (deg)", "Z (deg)"].iter().enumerate() {
                let r = ui.add(
                    egui::Slider::new(&mut e[k], -EULER_LIMIT_DEG..=EULER_LIMIT_DEG)
                        .text(*axis)
                        .fixed_decimals(1),
                );
                changed |= r.changed();
            }
            if changed {
                self.editor.set_euler_deg(j, e);
            }
            if ui.button("Reset joint").clicked() {
                self.editor.reset_joint(j);
            }
        } else {
            ui.label("Pick a joint in the list or click one in the view.");
        }
        if ui.button("Reset pose").clicked() {
            self.editor.reset();
            self.playback.playing = false;
        }
        ui.separator();
        ui.label(RichText::new("Motion").strong());
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.motion_path_text)
                    .hint_text("sequence.json, pose .json, .npz or .bvh")
                    .desired_width(190.0),
            );
            if ui.button("Load motion").clicked() {
                let p = PathBuf::from(self.motion_path_text.trim());
                self.open_motion(&p);
            }
        });
        ui.checkbox(&mut self.z_up, "z-up source (AMASS): turn to y-up")
            .on_hover_text("applies to motions loaded from now on");
        let mut seek = None;
        if let Some(m) = &mut self.motion {
            ui.horizontal(|ui| {
                let label = if self.playback.playing {
                    "Pause"
                } else {
                    "Play"
                };
                if ui.button(label).clicked() {
                    self.playback.toggle(m);
                }
                ui.checkbox(&mut self.playback.looping, "Loop");
                // The readers take 1e-4 to 3600 s a frame: a file's rate
                // outside the field's range stays as read until edited.
                ui.add(
                    egui::DragValue::new(&mut m.fps)
                        .range(1.0..=240.0)
                        .clamp_existing_to_range(false)
                        .suffix(" fps"),
                );
            });
            if let Some(r) = &m.retarget {
                egui::CollapsingHeader::new("BVH retargeting: scale and joints")
                    .id_salt("bvh_summary")
                    .show(ui, |ui| {
                        for line in r.lines() {
                            ui.label(RichText::new(line).small());
                        }
                    });
            }
            let mut f = self.playback.frame(m);
            let last = m.len() - 1;
            if ui
                .add(egui::Slider::new(&mut f, 0..=last).text("frame"))
                .changed()
            {
                seek = Some(f);
            }
        } else {
            ui.label("No motion loaded.");
        }
        if let (Some(f), Some(m)) = (seek, &self.motion) {
            self.playback.seek(m, f);
            self.editor.set_pose(m.poses[f].clone());
        }
        ui.separator();
        ui.label(RichText::new("Meshing").strong());
        ui.label(RichText::new(&self.backend_name).small());
        let pow2 = [8u32, 16, 32, 64, 128, 256];
        res_combo(ui, "while posing", &mut self.interactive_resolution, &pow2);
        res_combo(ui, "when still", &mut self.refined_resolution, &pow2);
        match &self.shown {
            Some(s) => ui.label(format!(
                "shown: {}³, {} triangles, meshed in {:.2} s{}",
                s.resolution,
                s.mesh.triangles.len(),
                s.seconds,
                if s.pose == self.editor.pose {
                    ""
                } else {
                    " (moved rigidly until the new mesh is ready)"
                }
            )),
            None => ui.label("meshing…"),
        };
        ui.label(format!("{:.0} frames/s", self.stats.fps()));
        ui.separator();
        ui.label(RichText::new("Export").strong());
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.export_path_text)
                    .hint_text("mesh path (.ply or .glb)")
                    .desired_width(190.0),
            );
            let ready = self
                .shown
                .as_ref()
                .is_some_and(|s| s.pose == self.editor.pose);
            if ui
                .add_enabled(ready, egui::Button::new("Export mesh"))
                .on_disabled_hover_text("wait for the mesh of this pose")
                .clicked()
                && let Some(s) = &self.shown
            {
                let p = PathBuf::from(self.export_path_text.trim());
                let pelvis = self
                    .model
                    .skeleton
                    .forward_kinematics(&s.pose)
                    .ok()
                    .map(|k| k.joints[0]);
                match export_mesh(&s.mesh, &p, pelvis.filter(|_| self.export_on_floor)) {
                    Ok(()) => self.log.push(format!(
                        "wrote {} ({}³, {} triangles)",
                        p.display(),
                        s.resolution,
                        s.mesh.triangles.len()
                    )),
                    Err(e) => self
                        .log
                        .push(format!("error: {}", unif_core::report::error_report(&e))),
                }
            }
        });
        ui.checkbox(
            &mut self.export_on_floor,
            "GLB on the floor (origin under the pelvis)",
        );
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut self.screenshot_path_text)
                    .hint_text("screenshot path (.png)")
                    .desired_width(190.0),
            );
            if ui.button("Screenshot").clicked() {
                let p = PathBuf::from(self.screenshot_path_text.trim());
                self.request_screenshot(ui.ctx(), p, false);
            }
        });
        ui.separator();
        for line in self.log.iter().rev().take(6) {
            let c = if line.starts_with("error") || line.contains("failed") {
                Color32::from_rgb(200, 60, 60)
            } else {
                ui.visuals().weak_text_color()
            };
            ui.label(RichText::new(line).small().color(c));
        }
    }

    /// The box the camera fits: the shown mesh (as displayed), else the
    /// posed joints padded by 0.25 m (a body around its skeleton).
    pub fn view_bounds(&self, positions: Option<&[Vec3]>, joints: &[Vec3]) -> Option<(Vec3, Vec3)> {
        positions.and_then(bounds).or_else(|| {
            bounds(joints).map(|(lo, hi)| (lo - Vec3::splat(0.25), hi + Vec3::splat(0.25)))
        })
    }

    /// Applies a frame-all or reset to the camera for a view of `rect`.
    fn apply_view_action(&mut self, action: ViewAction, rect: egui::Rect, lo: Vec3, hi: Vec3) {
        let aspect = rect.width() / rect.height().max(1.0);
        match action {
            ViewAction::Frame => self.camera.frame_box(lo, hi, aspect),
            ViewAction::Reset => self.camera.reset(lo, hi, aspect),
        }
    }

    fn view(&mut self, ui: &mut egui::Ui) {
        let displayed = if self.show_mesh {
            self.display_positions().map(|(p, _)| p)
        } else {
            None
        };
        let triangles: &[[u32; 3]] = match (&displayed, &self.shown) {
            (Some(_), Some(s)) => &s.mesh.triangles,
            _ => &[],
        };
        let positions = displayed.as_deref().unwrap_or(&[]);
        let surface = |ray| raycast(ray, positions, triangles);
        let (rect, response, painter, key_action) = view_area(ui, &mut self.camera, &surface);
        self.last_view_rect = rect;
        let joints = self
            .model
            .skeleton
            .forward_kinematics(&self.editor.pose)
            .map(|p| p.joints)
            .unwrap_or_default();
        if let Some(action) = self.pending_view.take().or(key_action)
            && let Some((lo, hi)) = self.view_bounds(displayed.as_deref(), &joints)
        {
            self.apply_view_action(action, rect, lo, hi);
        }
        let proj = Projector::new(&self.camera, rect);
        if response.clicked()
            && let Some(pos) = response.interact_pointer_pos()
            && let Some(j) = pick_joint(&joints, &proj, pos, PICK_RADIUS)
        {
            self.editor.selected = Some(j);
        }
        if let Some(positions) = &displayed
            && let Some(s) = &self.shown
        {
            let mesh = shaded_mesh(
                positions,
                &s.mesh.triangles,
                s.mesh.labels.as_deref().unwrap_or_default(),
                self.shading,
                &self.camera,
                &proj,
            );
            painter.add(egui::Shape::mesh(mesh));
        }
        if self.show_skeleton {
            painter.extend(skeleton_shapes(
                &joints,
                self.model.skeleton.parents(),
                self.editor.selected,
                &proj,
            ));
        }
        let hint = format!("{CONTROLS_HINT} · click a joint: select");
        painter.text(
            rect.left_bottom() + egui::vec2(8.0, -8.0),
            egui::Align2::LEFT_BOTTOM,
            hint,
            egui::FontId::proportional(12.0),
            Color32::from_gray(110),
        );
    }

    fn request_screenshot(&mut self, ctx: &egui::Context, path: PathBuf, finish: bool) {
        let outcome = self.outcome.clone();
        let log = self.async_log.clone();
        self.screenshot_pending = finish;
        let c = ctx.clone();
        ctx.request_screenshot(move |image| {
            let r = write_screenshot(&image, &path)
                .map(|()| {
                    format!(
                        "wrote {} ({}×{})",
                        path.display(),
                        image.size[0],
                        image.size[1]
                    )
                })
                .map_err(|e| e.to_string());
            tracing::info!("{r:?}");
            if finish {
                *outcome.lock().expect("outcome lock") = Some(r);
            } else {
                log.lock().expect("log lock").push(match r {
                    Ok(m) => m,
                    Err(e) => format!("error: {e}"),
                });
            }
            c.request_repaint();
        });
        if !finish {
            self.log.push(format!(
                "screenshot requested: {}",
                self.screenshot_path_text.trim()
            ));
        }
    }

    fn run_automation(&mut self, ctx: &egui::Context, now_s: f64) {
        let Some(auto) = self.automation.clone() else {
            return;
        };
        let start = *self.automation_start.get_or_insert_with(Instant::now);
        let elapsed = start.elapsed().as_secs_f32();
        let finished = self.outcome.lock().expect("outcome lock").is_some();
        if finished {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        }
        match auto {
            Automation::Screenshot(path) => {
                let ready = self.shown.as_ref().is_some_and(|s| {
                    s.pose == self.editor.pose && s.resolution == self.refined_resolution
                });
                if ready && !self.screenshot_pending {
                    self.request_screenshot(ctx, path, true);
                } else if elapsed > 600.0 {
                    *self.outcome.lock().expect("outcome lock") =
                        Some(Err("no refined mesh within 600 s".into()));
                }
            }
            Automation::PoseBench { seconds } => {
                let j = self
                    .model
                    .skeleton
                    .joint_index("left_shoulder")
                    .unwrap_or(0);
                self.editor.selected = Some(j);
                let angle = 60.0 * (now_s as f32 * std::f32::consts::TAU / 2.0).sin();
                self.editor.set_euler_deg(j, [0.0, 0.0, -30.0 + angle]);
                if elapsed >= seconds {
                    let s = &self.stats;
                    let msg = format!(
                        "posing for {elapsed:.1} s: {} frames ({:.1} frames/s, {:.1} ms of UI code \
                         per frame); {} meshes at {}³ ({:.2} meshes/s, mean {:.2} s each); backend {}",
                        s.frames,
                        s.frames as f32 / elapsed,
                        1000.0 * s.ui_seconds_total / s.frames.max(1) as f64,
                        s.meshes_received,
                        self.interactive_resolution,
                        s.meshes_received as f32 / elapsed,
                        s.mesh_seconds_total / s.meshes_received.max(1) as f64,
                        self.backend_name
                    );
                    *self.outcome.lock().expect("outcome lock") = Some(Ok(msg));
                }
            }
        }
    }
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

fn spawn_mesher(
    model: &Arc<UnifModel>,
    backend: FieldChoice,
    repaint: &Arc<Mutex<Option<egui::Context>>>,
) -> Mesher {
    let r = repaint.clone();
    Mesher::spawn(model.clone(), backend, move || {
        if let Ok(g) = r.lock()
            && let Some(c) = g.as_ref()
        {
            c.request_repaint();
        }
    })
}

fn res_combo(ui: &mut egui::Ui, label: &str, value: &mut u32, choices: &[u32]) {
    egui::ComboBox::from_label(label)
        .selected_text(format!("{value}³"))
        .show_ui(ui, |ui| {
            for &c in choices {
                ui.selectable_value(value, c, format!("{c}³"));
            }
        });
}
