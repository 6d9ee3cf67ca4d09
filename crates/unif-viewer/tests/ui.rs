//! The viewer's UI logic driven through egui_kittest (no window, no GPU:
//! the CPU mesher at tiny resolutions): the joint list and sliders pose
//! the model, reset restores the rest pose, clicking a joint in the view
//! selects it, the timeline plays a motion, the mesh follows and exports.

use std::path::PathBuf;
use std::time::Duration;

use egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use glam::Vec3;
use unif_viewer::view3d::Projector;
use unif_viewer::{MesherBackend, ViewerApp, ViewerOptions};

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
        backend: MesherBackend::Cpu,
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
        back.vertices.len(),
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
    h.state_mut().motion_path_text = npz.display().to_string();
    h.run_steps(1);
    h.get_by_label("Load motion").click();
    h.run_steps(1);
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

#[test]
fn bad_files_are_reported_and_change_nothing() {
    let dir = scratch("badmotion");
    let mut h = harness(app(&dir));
    h.run_steps(1);
    let missing = dir.join("nope.npz");
    h.state_mut().motion_path_text = missing.display().to_string();
    h.run_steps(1);
    h.get_by_label("Load motion").click();
    h.run_steps(1);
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
    h.state_mut().model_path_text = bad.display().to_string();
    h.run_steps(1);
    h.get_by_label("Open model").click();
    h.run_steps(1);
    let last = h.state().log.last().unwrap();
    assert!(
        last.starts_with("error") && last.contains("cut.unif"),
        "{last}"
    );
    assert_eq!(h.state().source, before);
}
