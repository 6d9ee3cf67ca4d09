//! End to end: an initial model in a temp `.unif` file, then `unif mesh` and
//! `unif animate` (CPU field, small grids) on a tiny BVH and a unif pose
//! file; the outputs must exist and parse (PLY/OBJ through unif-data, GLB
//! through the `gltf` crate) and the motion must show in the meshes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use glam::Vec3;
use unif_core::init::{InitConfig, init_model};
use unif_core::skeleton::{SMPL_JOINT_NAMES, SMPL_MEAN_REST_JOINTS};
use unif_core::{PartTable, Pose, Skeleton};
use unif_data::pose_file::{PoseSequence, write_pose_file};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join(format!("unif-cli-e2e-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small initial model (hidden width 16, 7 cm bone-centred spheres).
fn write_model(dir: &Path) -> PathBuf {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let m = init_model(
        s,
        t,
        &InitConfig {
            radius: 0.07,
            width: 16,
            ..Default::default()
        },
    );
    let path = dir.join("init.unif");
    std::fs::write(
        &path,
        unif_core::model_file::encode(&m, serde_json::json!({"test": "e2e"})),
    )
    .unwrap();
    path
}

/// A mixamo-named chain pelvis → spine → left arm in SMPL's rest pose
/// (centimetres); frame 1 lowers the left arm by 80° about z.
fn write_bvh(dir: &Path) -> PathBuf {
    let chain: &[(&str, usize)] = &[
        ("Hips", 0),
        ("Spine", 3),
        ("Spine1", 6),
        ("Spine2", 9),
        ("LeftShoulder", 13),
        ("LeftArm", 16),
        ("LeftForeArm", 18),
        ("LeftHand", 20),
    ];
    let rest = |j: usize| Vec3::from(SMPL_MEAN_REST_JOINTS[j]) * 100.0;
    let mut s = String::from("HIERARCHY\n");
    for (d, &(name, j)) in chain.iter().enumerate() {
        let off = if d == 0 {
            rest(j)
        } else {
            rest(j) - rest(chain[d - 1].1)
        };
        let kind = if d == 0 { "ROOT" } else { "JOINT" };
        let _ = writeln!(
            s,
            "{kind} mixamorig:{name}\n{{\nOFFSET {} {} {}",
            off.x, off.y, off.z
        );
        if d == 0 {
            s.push_str("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
        } else {
            s.push_str("CHANNELS 3 Zrotation Xrotation Yrotation\n");
        }
    }
    s.push_str("End Site\n{\nOFFSET 10 0 0\n}\n");
    s.push_str(&"}\n".repeat(chain.len()));
    let values = 6 + 3 * (chain.len() - 1);
    let zero = vec!["0"; values].join(" ");
    let mut lowered = vec!["0".to_string(); values];
    lowered[6 + 3 * 4] = "-80".into(); // LeftArm's Zrotation
    let _ = write!(
        s,
        "MOTION\nFrames: 2\nFrame Time: 0.1\n{zero}\n{}\n",
        lowered.join(" ")
    );
    let path = dir.join("tiny.bvh");
    std::fs::write(&path, s).unwrap();
    path
}

fn write_poses(dir: &Path) -> PathBuf {
    let mut bent = Pose::rest(24);
    bent.local_axis_angles[4] = Vec3::new(1.2, 0.0, 0.0); // left knee
    let seq = PoseSequence {
        joint_names: SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        frame_seconds: 0.2,
        poses: vec![Pose::rest(24), bent],
    };
    let path = dir.join("two.poses.json");
    write_pose_file(&path, &seq).unwrap();
    path
}

fn unif(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_unif"))
        .args(args)
        .output()
        .expect("run unif");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    (out.status.success(), stderr)
}

fn ok(args: &[&str]) -> String {
    let (success, stderr) = unif(args);
    assert!(success, "unif {args:?} failed:\n{stderr}");
    stderr
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn has_adapter() -> bool {
    match unif_gpu::GpuContext::new() {
        Ok(_) => true,
        Err(e) => {
            eprintln!("SKIPPING the pictures: no GPU adapter ({e})");
            false
        }
    }
}

#[test]
fn mesh_and_animate_end_to_end() {
    let dir = scratch("run");
    let model = write_model(&dir);
    let bvh = write_bvh(&dir);
    let poses = write_poses(&dir);
    let common = ["--resolution", "32", "--field", "cpu"];

    // One pose, rest: a closed-ish part-coloured body of the right size.
    let rest_ply = dir.join("rest.ply");
    let mut args = vec!["mesh", s(&model), "--out", s(&rest_ply)];
    args.extend(common);
    ok(&args);
    let m = unif_data::ply::read_ply(&rest_ply).unwrap();
    assert!(m.faces.len() > 500, "{} faces", m.faces.len());
    let colours = m.colors.as_ref().expect("per-vertex part colours");
    let distinct: std::collections::BTreeSet<[u8; 3]> = colours.iter().copied().collect();
    assert!(distinct.len() >= 15, "{} part colours", distinct.len());
    let (lo, hi) = m.bounds().unwrap();
    let height = hi.y - lo.y;
    assert!((1.3..2.2).contains(&height), "height {height} m");

    // A frame of the pose file as GLB (one scene, one mesh).
    let glb = dir.join("bent.glb");
    let mut args = vec![
        "mesh",
        s(&model),
        "--pose",
        s(&poses),
        "--frame",
        "1",
        "--out",
        s(&glb),
    ];
    args.extend(common);
    ok(&args);
    let doc = gltf::Gltf::from_slice(&std::fs::read(&glb).unwrap()).unwrap();
    assert_eq!(doc.meshes().count(), 1);
    assert_eq!(doc.animations().count(), 0);
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let blob = doc.blob.as_deref();
    let reader = prim.reader(|_| blob);
    assert!(reader.read_positions().unwrap().count() > 100);
    assert!(prim.get(&gltf::Semantic::Colors(0)).is_some());

    // The BVH as an animation: two PLY frames, one animated GLB; the
    // lowered arm pulls the mesh's +x extent in.
    let out = dir.join("bvh-frames");
    let anim = dir.join("anim.glb");
    let mut args = vec![
        "animate",
        s(&model),
        "--poses",
        s(&bvh),
        "--out-dir",
        s(&out),
        "--glb",
        s(&anim),
    ];
    args.extend(common);
    ok(&args);
    let f0 = unif_data::ply::read_ply(&out.join("frame_0000.ply")).unwrap();
    let f1 = unif_data::ply::read_ply(&out.join("frame_0001.ply")).unwrap();
    assert!(!out.join("frame_0002.ply").exists());
    let x0 = f0.bounds().unwrap().1.x;
    let x1 = f1.bounds().unwrap().1.x;
    assert!(
        x0 > 0.75 && x1 < x0 - 0.2,
        "max x {x0} m at rest, {x1} m with the arm down"
    );
    let doc = gltf::Gltf::from_slice(&std::fs::read(&anim).unwrap()).unwrap();
    assert_eq!(doc.meshes().count(), 2);
    assert_eq!(doc.animations().count(), 1);

    // The pose file as OBJ frames, every frame.
    let out = dir.join("json-frames");
    let mut args = vec![
        "animate",
        s(&model),
        "--poses",
        s(&poses),
        "--out-dir",
        s(&out),
        "--format",
        "obj",
    ];
    args.extend(common);
    ok(&args);
    for f in ["frame_0000.obj", "frame_0001.obj"] {
        let m = unif_data::obj::read_obj(&out.join(f)).unwrap();
        assert!(m.faces.len() > 500, "{f}: {} faces", m.faces.len());
    }

    // Pictures where wgpu has an adapter (lavapipe in CI).
    if has_adapter() {
        let png = dir.join("rest.png");
        let gif = dir.join("anim.gif");
        let gif_frames = dir.join("g");
        let mut args = vec![
            "mesh",
            s(&model),
            "--out",
            s(&rest_ply),
            "--png",
            s(&png),
            "--size",
            "96",
        ];
        args.extend(common);
        ok(&args);
        let img = image::open(&png).unwrap().to_rgba8();
        assert_eq!(img.dimensions(), (96, 96));
        let background = img.pixels().filter(|p| p.0 == [255, 255, 255, 255]).count();
        assert!(
            background > 96 * 96 / 4 && background < 96 * 96 * 19 / 20,
            "{background}"
        );
        let mut args = vec![
            "animate",
            s(&model),
            "--poses",
            s(&bvh),
            "--out-dir",
            s(&gif_frames),
            "--gif",
            s(&gif),
            "--size",
            "64",
        ];
        args.extend(common);
        ok(&args);
        assert!(std::fs::read(&gif).unwrap().starts_with(b"GIF89a"));
    }
}

#[test]
fn bad_inputs_fail_with_the_file_and_the_problem() {
    let dir = scratch("bad");
    let model = write_model(&dir);
    let bvh = write_bvh(&dir);
    let text = std::fs::read_to_string(&bvh).unwrap();
    let cut = dir.join("cut.bvh");
    std::fs::write(&cut, &text[..text.len() - 20]).unwrap();
    let out = dir.join("o");
    let (success, err) = unif(&[
        "animate",
        s(&model),
        "--poses",
        s(&cut),
        "--out-dir",
        s(&out),
        "--field",
        "cpu",
    ]);
    assert!(!success);
    assert!(
        err.contains("cut.bvh") && err.contains("frame 1 has"),
        "{err}"
    );

    // A pose file with 23 joints.
    let seq = PoseSequence {
        joint_names: SMPL_JOINT_NAMES[..23]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        frame_seconds: 0.1,
        poses: vec![Pose::rest(23)],
    };
    let short = dir.join("short.poses.json");
    write_pose_file(&short, &seq).unwrap();
    let (success, err) = unif(&[
        "mesh",
        s(&model),
        "--pose",
        s(&short),
        "--out",
        s(&dir.join("x.ply")),
        "--field",
        "cpu",
    ]);
    assert!(!success);
    assert!(
        err.contains("short.poses.json") && err.contains("23 joints"),
        "{err}"
    );

    let (success, err) = unif(&[
        "mesh",
        s(&model),
        "--pose",
        s(&bvh),
        "--frame",
        "7",
        "--out",
        s(&dir.join("x.ply")),
    ]);
    assert!(!success);
    assert!(err.contains("frame 7") && err.contains("2 frames"), "{err}");

    let (success, err) = unif(&["mesh", s(&dir.join("missing.unif")), "--out", "x.ply"]);
    assert!(!success);
    assert!(err.contains("missing.unif"), "{err}");
}
