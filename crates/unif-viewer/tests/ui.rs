//! The viewer's UI logic driven through egui_kittest (no window, no GPU:
//! the CPU mesher at tiny resolutions): the joint list and sliders pose
//! the model, reset restores the rest pose, clicking a joint in the view
//! selects it, the timeline plays a motion, the mesh follows and exports.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::time::Duration;

use egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use glam::Vec3;
use unif_mesh::FieldChoice;
use unif_viewer::view3d::Projector;
use unif_viewer::{ViewerApp, ViewerOptions};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join("unif-viewer-ui-tests").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The app on a freshly initialised model written to `dir` (so that the
/// test does not depend on which demo model exists).
fn app(dir: &std::path::Path) -> ViewerApp {
    let model = unif_viewer::model_source::initialised_model();
    let path = dir.join("init.unif");
    std::fs::write(
        &path,
        unif_core::model_file::encode(&model, serde_json::Value::Null),
    )
    .unwrap();
    ViewerApp::new(ViewerOptions {
        model_path: Some(path),
        backend: FieldChoice::Cpu,
        interactive_resolution: 8,
        refined_resolution: 16,
        ..Default::default()
    })
    .unwrap()
}

fn harness<'a>(app: ViewerApp) -> Harness<'a, ViewerApp> {
    Harness::builder()
        .with_size([1100.0, 720.0])
        .build_ui_state(|ui, app: &mut ViewerApp| app.show(ui), app)
}

#[test]
fn list_and_slider_pose_a_joint_reset_restores_rest_and_the_mesh_follows() {
    let dir = scratch("pose");
    let mut h = harness(app(&dir));
    h.run_steps(2);
    let elbow = h.state().model.skeleton.joint_index("left_elbow").unwrap();
    // The entry is scrolled out of the list's view: click it through
    // accesskit (as a screen reader would) rather than at a position.
    h.get_by_label("left_elbow").click_accesskit();
    h.run_steps(1);
    assert_eq!(h.state().editor.selected, Some(elbow));

    h.get_by_role_and_label(Role::Slider, "Z (deg)")
        .set_value_accesskit(40.0);
    h.run_steps(1);
    let aa = h.state().editor.pose.local_axis_angles[elbow];
    assert!(
        (aa - Vec3::new(0.0, 0.0, 40f32.to_radians())).length() < 1e-5,
        "{aa}"
    );
    for (j, a) in h.state().editor.pose.local_axis_angles.iter().enumerate() {
        if j != elbow {
            assert_eq!(*a, Vec3::ZERO, "joint {j} moved");
        }
    }

    // After the settle time the refined mesh of this pose arrives.
    h.run_steps(3);
    assert!(h.state_mut().wait_for_mesh(Duration::from_secs(60)));
    h.run_steps(1);
    {
        let s = h.state().shown.as_ref().expect("a mesh is shown");
        assert_eq!(s.pose, h.state().editor.pose);
        assert_eq!(s.resolution, 16);
        assert!(s.mesh.triangles.len() > 100);
    }

    // Export it as PLY.
    let ply = dir.join("posed.ply");
    h.state_mut().export_path_text = ply.display().to_string();
    h.run_steps(1);
    h.get_by_label("Export mesh").click();
    h.run_steps(1);
    let back = unif_data::ply::read_ply(&ply).unwrap();
    assert_eq!(
        back.positions.len(),
        h.state().shown.as_ref().unwrap().mesh.vertex_count()
    );

    h.get_by_label("Reset pose").click();
    h.run_steps(1);
    assert!(h.state().editor.is_rest());
    assert_eq!(h.state().editor.euler_deg(elbow), [0.0; 3]);
}

#[test]
fn clicking_near_a_joint_in_the_view_selects_it() {
    let dir = scratch("pick");
    let mut h = harness(app(&dir));
    h.run_steps(2);
    // A visible list entry, clicked with the pointer.
    h.get_by_label("spine1").click();
    h.run_steps(1);
    let spine1 = h.state().model.skeleton.joint_index("spine1");
    assert_eq!(h.state().editor.selected, spine1);
    let app = h.state();
    let knee = app.model.skeleton.joint_index("right_knee").unwrap();
    let joints = app
        .model
        .skeleton
        .forward_kinematics(&app.editor.pose)
        .unwrap()
        .joints;
    let proj = Projector::new(&app.camera, app.last_view_rect);
    let (pos, _) = proj.project(joints[knee]).unwrap();
    assert!(app.last_view_rect.contains(pos));
    let pos = pos + egui::vec2(3.0, -2.0);
    h.event(egui::Event::PointerMoved(pos));
    h.run_steps(1);
    for pressed in [true, false] {
        h.event(egui::Event::PointerButton {
            pos,
            button: egui::PointerButton::Primary,
            pressed,
            modifiers: Default::default(),
        });
        h.run_steps(1);
    }
    assert_eq!(h.state().editor.selected, Some(knee));
}

/// Types `path` in the motion box and clicks "Load motion", a frame each.
fn load_motion(h: &mut Harness<'_, ViewerApp>, path: &std::path::Path) {
    h.state_mut().motion_path_text = path.display().to_string();
    h.run_steps(1);
    h.get_by_label("Load motion").click();
    h.run_steps(1);
}

/// Types `path` in the model box and clicks "Open model", a frame each.
fn open_model(h: &mut Harness<'_, ViewerApp>, path: &std::path::Path) {
    h.state_mut().model_path_text = path.display().to_string();
    h.run_steps(1);
    h.get_by_label("Open model").click();
    h.run_steps(1);
}

fn write_npz(path: &std::path::Path, arrays: &[unif_data::npz::NpzArray<'_>]) {
    unif_data::npz::write_npz(path, arrays).unwrap();
}

#[test]
fn the_timeline_plays_and_seeks_a_motion() {
    let dir = scratch("motion");
    // 6 frames at 4 fps (one frame per 0.25 s harness step); frame i bends
    // joint 18 by 0.1·i rad about z.
    let mut poses = vec![0.0; 6 * 72];
    for i in 0..6 {
        poses[i * 72 + 3 * 18 + 2] = 0.1 * i as f64;
    }
    let npz = dir.join("bend.npz");
    write_npz(
        &npz,
        &[
            ("poses", vec![6, 72], poses),
            ("trans", vec![6, 3], vec![0.0; 18]),
            ("mocap_framerate", vec![], vec![4.0]),
        ],
    );
    let mut h = harness(app(&dir));
    h.run_steps(1);
    load_motion(&mut h, &npz);
    assert_eq!(h.state().motion.as_ref().map(|m| m.len()), Some(6));
    assert_eq!(
        h.state().playback.frame(h.state().motion.as_ref().unwrap()),
        0
    );

    h.get_by_label("Play").click();
    h.run_steps(3);
    let app = h.state();
    let m = app.motion.as_ref().unwrap();
    let f = app.playback.frame(m);
    assert!(app.playback.playing);
    assert!((2..=4).contains(&f), "frame {f} after three 0.25 s steps");
    assert_eq!(app.editor.pose, m.poses[f], "the pose follows the timeline");

    h.get_by_label("Pause").click();
    h.run_steps(1);
    h.get_by_role_and_label(Role::Slider, "frame")
        .set_value_accesskit(5.0);
    h.run_steps(1);
    let app = h.state();
    let m = app.motion.as_ref().unwrap();
    assert!(!app.playback.playing);
    assert_eq!(app.playback.frame(m), 5);
    assert!((app.editor.pose.local_axis_angles[18].z - 0.5).abs() < 1e-6);
}

/// A motion's frame rate stays as the file gives it, outside the fps
/// field's 1–240 range too (the field used to clamp 250 fps to 240 and
/// 0.5 fps to 1 on the first frame); opening a model on another skeleton
/// loads the motion again for it, and a manifest on the old hierarchy is
/// then refused instead of playing on the new one.
#[test]
fn a_motion_keeps_its_rate_and_follows_the_model_it_plays_on() {
    use unif_core::{PartTable, Pose, Skeleton};
    let dir = scratch("rate");
    let smpl = Skeleton::smpl_mean();
    for (name, dt) in [("fast.json", 1.0f32 / 250.0), ("slow.json", 2.0)] {
        let seq = unif_data::pose_file::PoseSequence {
            joint_names: smpl.names().to_vec(),
            joint_parents: Some(smpl.parents().to_vec()),
            frame_seconds: dt,
            poses: vec![Pose::rest(24); 4],
        };
        let path = dir.join(name);
        unif_data::pose_file::write_pose_file(&path, &seq).unwrap();
        let mut h = harness(app(&dir));
        h.run_steps(1);
        load_motion(&mut h, &path);
        h.run_steps(1);
        let fps = h.state().motion.as_ref().unwrap().fps;
        assert!((fps - 1.0 / dt).abs() < 1e-2 * fps, "{name}: {fps} fps");
    }
    // A manifest on SMPL, then a model on another hierarchy.
    let mut w = unif_data::SequenceWriter::new(&dir.join("seq"), "t", &smpl).unwrap();
    let scan = unif_mesh::Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
    w.begin_clip("a", None);
    for i in 0..3 {
        w.add_frame(&format!("f{i}"), &scan, &Pose::rest(24), None)
            .unwrap();
    }
    let manifest = w.finish().unwrap();
    let mut parents = smpl.parents().to_vec();
    parents[16] = Some(9);
    let other = Skeleton::new(smpl.names().to_vec(), parents, smpl.rest_joints().to_vec()).unwrap();
    let table = PartTable::smpl(&other).unwrap();
    let init = unif_core::init::InitConfig {
        radius: 0.07,
        ..Default::default()
    };
    let b = unif_core::init::init_model(other, table, &init);
    let b_path = dir.join("b.unif");
    std::fs::write(
        &b_path,
        unif_core::model_file::encode(&b, serde_json::Value::Null),
    )
    .unwrap();
    let mut h = harness(app(&dir));
    h.run_steps(1);
    load_motion(&mut h, &manifest);
    assert!(h.state().motion.is_some());
    // The same model again keeps the motion.
    open_model(&mut h, &dir.join("init.unif"));
    assert!(
        h.state().motion.is_some(),
        "the same skeleton dropped the motion"
    );
    open_model(&mut h, &b_path);
    let app = h.state();
    assert!(
        app.motion.is_none(),
        "a motion on another hierarchy still plays"
    );
    assert!(
        app.log
            .iter()
            .any(|l| l.contains("error") && l.contains("the parent of")),
        "{:?}",
        app.log
    );
}

#[test]
fn bad_files_are_reported_and_change_nothing() {
    let dir = scratch("badmotion");
    let mut h = harness(app(&dir));
    h.run_steps(1);
    let missing = dir.join("nope.npz");
    load_motion(&mut h, &missing);
    assert!(h.state().motion.is_none());
    let last = h.state().log.last().unwrap();
    assert!(
        last.starts_with("error") && last.contains("nope.npz"),
        "{last}"
    );

    // A truncated model file: an error naming it; the shown model stays.
    let before = h.state().source.clone();
    let bad = dir.join("cut.unif");
    let bytes = unif_core::model_file::encode(
        &unif_viewer::model_source::initialised_model(),
        serde_json::Value::Null,
    );
    std::fs::write(&bad, &bytes[..100]).unwrap();
    open_model(&mut h, &bad);
    let last = h.state().log.last().unwrap();
    assert!(
        last.starts_with("error") && last.contains("cut.unif"),
        "{last}"
    );
    assert_eq!(h.state().source, before);
}

// ---- The camera: pan, zoom toward the cursor, frame-all, follow-root and
// the scrolling side panel, at the 1280×720 a laptop window has.

/// Screen-space tolerance of the camera tests, points: the point grabbed
/// or zoomed about must stay within this of the pointer.
const PIXEL_TOLERANCE: f32 = 1.0;

fn harness_1280<'a>(app: ViewerApp) -> Harness<'a, ViewerApp> {
    Harness::builder()
        .with_size([1280.0, 720.0])
        .build_ui_state(|ui, app: &mut ViewerApp| app.show(ui), app)
}

/// The harness after the refined rest-pose mesh has arrived and is shown.
fn meshed<'a>(dir: &std::path::Path) -> Harness<'a, ViewerApp> {
    let mut h = harness_1280(app(dir));
    h.run_steps(3);
    assert!(h.state_mut().wait_for_mesh(Duration::from_secs(60)));
    h.run_steps(1);
    h
}

fn project(app: &ViewerApp, p: Vec3) -> egui::Pos2 {
    Projector::new(&app.camera, app.last_view_rect)
        .project(p)
        .expect("in front of the camera")
        .0
}

/// A drag with `button` from `from` by `by` in `steps` pointer moves,
/// holding `modifiers`.
fn drag(
    h: &mut Harness<'_, ViewerApp>,
    button: egui::PointerButton,
    modifiers: egui::Modifiers,
    from: egui::Pos2,
    by: egui::Vec2,
    steps: usize,
) {
    h.event(egui::Event::ModifiersChanged(modifiers));
    h.event(egui::Event::PointerMoved(from));
    h.run_steps(1);
    h.event(egui::Event::PointerButton {
        pos: from,
        button,
        pressed: true,
        modifiers,
    });
    h.run_steps(1);
    for i in 1..=steps {
        h.event(egui::Event::PointerMoved(
            from + by * (i as f32 / steps as f32),
        ));
        h.run_steps(1);
    }
    h.event(egui::Event::PointerButton {
        pos: from + by,
        button,
        pressed: false,
        modifiers,
    });
    h.event(egui::Event::ModifiersChanged(egui::Modifiers::NONE));
    h.run_steps(1);
}

#[test]
fn middle_and_shift_drag_pan_the_grabbed_point_with_the_pointer() {
    let dir = scratch("pan");
    let mut h = meshed(&dir);
    for (button, modifiers) in [
        (egui::PointerButton::Middle, egui::Modifiers::NONE),
        (egui::PointerButton::Primary, egui::Modifiers::SHIFT),
    ] {
        let app = h.state();
        let rect = app.last_view_rect;
        let start = rect.center() + egui::vec2(-60.0, 40.0);
        // The point under the pointer at the target's depth.
        let grabbed = app.camera.point_on_target_plane(rect, start);
        let before = app.camera;
        let by = egui::vec2(120.0, -70.0);
        drag(&mut h, button, modifiers, start, by, 6);
        let app = h.state();
        let now = project(app, grabbed);
        let err = (now - (start + by)).length();
        assert!(
            err <= PIXEL_TOLERANCE,
            "{button:?}+{modifiers:?}: the grabbed point is {err:.2} points from the pointer"
        );
        assert_eq!(
            (
                app.camera.azimuth_deg,
                app.camera.elevation_deg,
                app.camera.distance_m
            ),
            (before.azimuth_deg, before.elevation_deg, before.distance_m),
            "{button:?}: a pan neither orbits nor zooms"
        );
        assert_ne!(app.camera.target, before.target);
    }
    // A plain left drag still orbits about a fixed target.
    let before = h.state().camera;
    let c = h.state().last_view_rect.center();
    drag(
        &mut h,
        egui::PointerButton::Primary,
        egui::Modifiers::NONE,
        c,
        egui::vec2(80.0, 0.0),
        4,
    );
    let after = h.state().camera;
    assert_eq!(after.target, before.target);
    assert!((after.azimuth_deg - before.azimuth_deg).abs() > 10.0);
}

#[test]
fn scrolling_zooms_toward_the_surface_point_under_the_pointer() {
    let dir = scratch("zoom");
    let mut h = meshed(&dir);
    let app = h.state();
    let rect = app.last_view_rect;
    let s = app.shown.as_ref().unwrap();
    assert_eq!(
        s.pose, app.editor.pose,
        "the rest-pose mesh is shown as meshed"
    );
    // A pointer off the view's centre, over the body (the left hip).
    let skel = &app.model.skeleton;
    let hip = skel.forward_kinematics(&app.editor.pose).unwrap().joints
        [skel.joint_index("left_hip").unwrap()];
    let pointer = project(app, hip);
    assert!(
        (pointer - rect.center()).length() > 20.0,
        "the test needs a pointer away from the centre"
    );
    let ray = app.camera.ray(rect, pointer);
    let t = unif_viewer::view3d::raycast(ray, &s.mesh.positions, &s.mesh.triangles)
        .expect("the pointer is over the body");
    let under = ray.at(t);
    let d0 = app.camera.distance_m;
    let target0 = app.camera.target;
    h.event(egui::Event::PointerMoved(pointer));
    h.run_steps(1);
    h.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Point,
        delta: egui::vec2(0.0, 150.0),
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Unknown,
        modifiers: egui::Modifiers::NONE,
    });
    // egui smooths the wheel over a few frames.
    h.run_steps(12);
    let app = h.state();
    let ratio = app.camera.distance_m / d0;
    assert!(
        ratio < 0.85,
        "a scroll up came only to {ratio:.3} of the distance"
    );
    let err = (project(app, under) - pointer).length();
    assert!(
        err <= PIXEL_TOLERANCE,
        "the surface point under the pointer moved {err:.2} points"
    );
    // The same pixel still sees the same surface point.
    let ray = app.camera.ray(app.last_view_rect, pointer);
    let s = app.shown.as_ref().unwrap();
    let t = unif_viewer::view3d::raycast(ray, &s.mesh.positions, &s.mesh.triangles).unwrap();
    assert!(
        (ray.at(t) - under).length() < 2e-3,
        "{} m",
        (ray.at(t) - under).length()
    );
    // Zooming toward the screen centre (the old behaviour) keeps the
    // target; this zoom moved it toward the point under the pointer.
    let moved = app.camera.target - target0;
    assert!(
        moved.dot(under - target0) > 0.0 && moved.length() > 1e-3,
        "the target moved by {moved}"
    );
}

/// The view-space box of the shown mesh's projection.
fn projected_bounds(app: &ViewerApp) -> egui::Rect {
    let s = app.shown.as_ref().unwrap();
    let mut r = egui::Rect::NOTHING;
    for &p in &s.mesh.positions {
        r.extend_with(project(app, p));
    }
    r
}

#[test]
fn frame_all_fits_the_model_inside_the_view_with_a_margin() {
    let dir = scratch("frame");
    let mut h = meshed(&dir);
    // Lose the model: pan it off the view and zoom far out.
    {
        let cam = &mut h.state_mut().camera;
        cam.target += Vec3::new(3.0, -2.0, 1.0);
        cam.distance_m = 30.0;
        cam.azimuth_deg = 250.0;
    }
    h.run_steps(1);
    let rect = h.state().last_view_rect;
    assert!(
        !rect.contains_rect(projected_bounds(h.state())) || {
            let b = projected_bounds(h.state());
            b.width() < 0.1 * rect.width()
        }
    );
    // 5 % of the view's size on each side: FRAME_MARGIN of the half-extent.
    let margin = 0.5 * unif_viewer::view3d::FRAME_MARGIN;
    let check = |h: &Harness<'_, ViewerApp>, how: &str| {
        let app = h.state();
        let view = app.last_view_rect;
        let inner = view.shrink2(view.size() * margin);
        let b = projected_bounds(app);
        assert!(
            inner.contains_rect(b),
            "{how}: the model's projection {b:?} is not inside {inner:?}"
        );
        assert!(
            b.height() > 0.5 * view.height() || b.width() > 0.5 * view.width(),
            "{how}: the model is framed too small: {b:?} in {view:?}"
        );
    };
    h.key_press(egui::Key::F);
    h.run_steps(1);
    check(&h, "key F");
    assert_eq!(
        h.state().camera.azimuth_deg,
        250.0,
        "F keeps the view direction"
    );

    h.state_mut().camera.distance_m = 0.3;
    h.run_steps(1);
    h.get_by_label("Reset view").click();
    h.run_steps(2);
    check(&h, "Reset view");
    let cam = h.state().camera;
    assert_eq!(
        (cam.azimuth_deg, cam.elevation_deg),
        (
            unif_viewer::view3d::HOME_AZIMUTH_DEG,
            unif_viewer::view3d::HOME_ELEVATION_DEG
        )
    );
    h.state_mut().camera.target.x += 2.0;
    h.run_steps(1);
    h.get_by_label("Frame all").click();
    h.run_steps(2);
    check(&h, "Frame all button");
    h.state_mut().camera.azimuth_deg = 90.0;
    h.run_steps(1);
    h.key_press(egui::Key::Home);
    h.run_steps(1);
    check(&h, "key Home");
}

#[test]
fn follow_root_keeps_a_walker_in_view() {
    let dir = scratch("follow");
    // 8 frames at 4 fps walking 0.5 m per frame along +x (4 m in all).
    let n: usize = 8;
    let trans: Vec<f64> = (0..n).flat_map(|i| [0.5 * i as f64, 0.0, 0.0]).collect();
    let npz = dir.join("walk.npz");
    write_npz(
        &npz,
        &[
            ("poses", vec![n as u64, 72], vec![0.0; n * 72]),
            ("trans", vec![n as u64, 3], trans),
            ("mocap_framerate", vec![], vec![4.0]),
        ],
    );
    for follow in [true, false] {
        let mut h = harness_1280(app(&dir));
        h.state_mut().follow_root = follow;
        h.run_steps(1);
        load_motion(&mut h, &npz);
        let pelvis = |app: &ViewerApp| {
            app.model.skeleton.rest_joints()[0] + app.editor.pose.root_translation
        };
        let s0 = project(h.state(), pelvis(h.state()));
        h.get_by_label("Play").click();
        let (mut drift, mut moved) = (0.0f32, 0.0f32);
        for _ in 0..(n + 2) {
            h.run_steps(1);
            let app = h.state();
            let s = project(app, pelvis(app));
            drift = drift.max((s - s0).length());
            moved = moved.max(app.editor.pose.root_translation.x);
            if follow {
                assert!(app.last_view_rect.contains(s));
            }
        }
        assert!(moved > 0.9, "the walker did not walk ({moved} m)");
        if follow {
            assert!(
                drift <= PIXEL_TOLERANCE,
                "following, the pelvis drifted {drift:.2} points on screen"
            );
        } else {
            assert!(
                drift > 50.0,
                "not following, the pelvis stayed put ({drift})"
            );
        }
    }
}

#[test]
fn the_side_panel_scrolls_so_export_is_reachable_at_720_points() {
    let dir = scratch("scroll");
    // A BVH motion loaded (play controls, timeline) with its retargeting
    // summary open makes the panel taller than the window.
    let bvh = dir.join("two.bvh");
    std::fs::write(
        &bvh,
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 90 0\n  CHANNELS 6 Xposition Yposition Zposition \
         Zrotation Xrotation Yrotation\n  JOINT Spine\n  {\n    OFFSET 0 20 0\n    CHANNELS 3 \
         Xrotation Yrotation Zrotation\n    End Site\n    {\n      OFFSET 0 30 0\n    }\n  }\n}\n\
         MOTION\nFrames: 2\nFrame Time: 0.04\n0 90 0 0 0 0 0 0 0\n0 90 0 0 0 0 0 0 0\n",
    )
    .unwrap();
    let mut h = meshed(&dir);
    h.state_mut().open_motion(&bvh);
    assert!(
        h.state()
            .motion
            .as_ref()
            .is_some_and(|m| m.retarget.is_some())
    );
    h.run_steps(1);
    h.get_by_label("BVH retargeting: scale and joints")
        .click_accesskit();
    assert!(h.state_mut().wait_for_mesh(Duration::from_secs(60)));
    h.run_steps(2);
    let screen = egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1280.0, 720.0));
    let r = h.get_by_label("Export mesh").rect();
    assert!(
        !screen.contains_rect(r),
        "the test needs Export below the window's bottom at first: {r:?}"
    );
    let panel_x = 100.0;
    let mut visible = false;
    for _ in 0..40 {
        let r = h.get_by_label("Export mesh").rect();
        if screen.contains_rect(r) {
            visible = true;
            break;
        }
        // Scroll the panel's content up with the wheel over the panel.
        h.event(egui::Event::PointerMoved(egui::pos2(panel_x, 690.0)));
        h.event(egui::Event::MouseWheel {
            unit: egui::MouseWheelUnit::Point,
            delta: egui::vec2(0.0, -120.0),
            phase: egui::TouchPhase::Move,
            source: egui::MouseWheelSource::Unknown,
            modifiers: egui::Modifiers::NONE,
        });
        h.run_steps(3);
    }
    assert!(visible, "Export mesh never came into the 720-point window");
    // Clicked with the pointer where it is drawn, it exports.
    let ply = dir.join("scrolled.ply");
    h.state_mut().export_path_text = ply.display().to_string();
    h.run_steps(1);
    let r = h.get_by_label("Export mesh").rect();
    assert!(screen.contains_rect(r));
    for pressed in [true, false] {
        h.event(egui::Event::PointerMoved(r.center()));
        h.event(egui::Event::PointerButton {
            pos: r.center(),
            button: egui::PointerButton::Primary,
            pressed,
            modifiers: Default::default(),
        });
        h.run_steps(1);
    }
    assert!(ply.is_file(), "the export did not run: {:?}", h.state().log);
}
