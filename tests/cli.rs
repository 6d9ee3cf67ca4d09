//! End to end: an initial model in a temp `.unif` file, then `unif mesh` and
//! `unif animate` (CPU field, small grids) on a tiny BVH and a unif pose
//! file; the outputs must exist and parse (PLY/OBJ through unif-data, GLB
//! through the `gltf` crate) and the motion must show in the meshes.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use glam::Vec3;
use unif_core::init::{InitConfig, init_model};
use unif_core::skeleton::{SMPL_JOINT_NAMES, SMPL_MEAN_REST_JOINTS, SMPL_PARENTS};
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
        joint_parents: Some(SMPL_PARENTS.to_vec()),
        frame_seconds: 0.2,
        poses: vec![Pose::rest(24), bent],
    };
    let path = dir.join("two.poses.json");
    write_pose_file(&path, &seq).unwrap();
    path
}

/// A pose file on 23 of SMPL's joints (a skeleton the model does not have).
fn write_short_poses(dir: &Path) -> PathBuf {
    let seq = PoseSequence {
        joint_names: SMPL_JOINT_NAMES[..23]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        joint_parents: None,
        frame_seconds: 0.1,
        poses: vec![Pose::rest(23)],
    };
    let short = dir.join("short.poses.json");
    write_pose_file(&short, &seq).unwrap();
    short
}

fn unif(args: &[&str]) -> (bool, String) {
    let (success, _, stderr) = unif_out(args);
    (success, stderr)
}

/// Runs `unif` and returns success, stdout and stderr.
fn unif_out(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_unif"))
        .args(args)
        .output()
        .expect("run unif");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    (out.status.success(), stdout, stderr)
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
            unif_core::fixtures::unavailable(
                "the pictures of unif mesh/animate",
                &format!("no GPU adapter ({e})"),
            );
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
    assert!(m.triangles.len() > 500, "{} faces", m.triangles.len());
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
    // Frame files are named after the source's frames.
    let f0 = unif_data::ply::read_ply(&out.join("tiny_0000.ply")).unwrap();
    let f1 = unif_data::ply::read_ply(&out.join("tiny_0001.ply")).unwrap();
    assert!(!out.join("tiny_0002.ply").exists());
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
    for f in ["two_0000.obj", "two_0001.obj"] {
        let m = unif_data::obj::read_obj(&out.join(f)).unwrap();
        assert!(m.triangles.len() > 500, "{f}: {} faces", m.triangles.len());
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
    let short = write_short_poses(&dir);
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

    // A `.json` pose source goes through the same input checks as every
    // other file (it was read whole before them: /dev/zero filled the
    // memory, a FIFO hung): a folder or a device is refused by kind.
    let folder = dir.join("poses.json");
    std::fs::create_dir_all(&folder).unwrap();
    let zero = dir.join("zero.json");
    #[cfg(unix)]
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    for (source, kind) in [(&folder, "is a directory"), (&zero, "character device")] {
        if !source.exists() {
            continue;
        }
        let (success, err) = unif(&["joints", s(&model), "--pose", s(source)]);
        assert!(!success);
        assert!(
            err.contains(source.file_name().unwrap().to_str().unwrap())
                && err.contains(kind)
                && err.contains("not a regular file"),
            "{err}"
        );
    }
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Column-major 4×4 product.
fn mat_mul(a: &[[f32; 4]; 4], b: &[[f32; 4]; 4]) -> [[f32; 4]; 4] {
    let mut c = [[0.0; 4]; 4];
    for col in 0..4 {
        for row in 0..4 {
            c[col][row] = (0..4).map(|k| a[k][row] * b[col][k]).sum();
        }
    }
    c
}

/// Node transform from translation and unit quaternion (x, y, z, w).
fn trs(t: [f32; 3], q: [f32; 4]) -> [[f32; 4]; 4] {
    let m = glam::Mat4::from_rotation_translation(glam::Quat::from_array(q), Vec3::from_array(t));
    m.to_cols_array_2d()
}

/// `unif export-rig` on the shipped demo avatar with the shipped BVH: a
/// glTF skin of the 24 SMPL joints with their names, hierarchy and inverse
/// bind matrices, weights that sum to 1 over at most 4 joints, and one
/// animation of 24 rotations and the root translation at the motion's
/// frame rate. Posing the file's mesh with our own LBS from the file's own
/// data (node transforms, animation outputs, IBMs) puts it close to the
/// model's surface in the same pose: |F| at the skinned vertices is small.
#[test]
fn export_rig_skins_the_demo_avatar() {
    let dir = scratch("rig");
    let model_path = repo_root().join("assets/demo.unif");
    let bvh = repo_root().join("assets/walk.bvh");
    let glb = dir.join("avatar.glb");
    let err = ok(&[
        "export-rig",
        s(&model_path),
        "--motion",
        s(&bvh),
        "--every",
        "10",
        "--resolution",
        "64",
        "--field",
        "cpu",
        "--origin",
        "model",
        "--out",
        s(&glb),
    ]);
    assert!(
        err.contains("BVH scale: 0.01 m per unit (inferred"),
        "{err}"
    );
    assert!(err.contains("mapped joints (24)"), "{err}");
    assert!(
        err.contains("unmapped BVH joints (2, they still move their children): mixamorig:LeftHandThumb1, mixamorig:RightHandThumb1"),
        "{err}"
    );
    assert!(err.contains("skinning vs the model's surface"), "{err}");
    let bytes = std::fs::read(&glb).unwrap();
    let doc = gltf::Gltf::from_slice(&bytes).expect("valid GLB");
    let blob = doc.blob.as_deref().expect("BIN chunk");
    let skeleton = Skeleton::smpl_mean();

    // The skin: joints are the skeleton, in order, with names and children.
    assert_eq!(doc.skins().count(), 1);
    let skin = doc.skins().next().unwrap();
    let joints: Vec<gltf::Node> = skin.joints().collect();
    assert_eq!(joints.len(), 24);
    let mut parent_of = vec![None; doc.nodes().count()];
    for n in doc.nodes() {
        for c in n.children() {
            parent_of[c.index()] = Some(n.index());
        }
    }
    for (j, node) in joints.iter().enumerate() {
        assert_eq!(node.index(), j);
        assert_eq!(node.name(), Some(SMPL_JOINT_NAMES[j]));
        assert_eq!(
            parent_of[j],
            skeleton.parent(j),
            "parent of {}",
            SMPL_JOINT_NAMES[j]
        );
    }
    let ibms: Vec<[[f32; 4]; 4]> = skin
        .reader(|_| Some(blob))
        .read_inverse_bind_matrices()
        .expect("inverse bind matrices")
        .collect();
    assert_eq!(ibms.len(), 24);
    // Bind pose: each joint's global rest transform times its IBM is the
    // identity.
    let rest_globals: Vec<[[f32; 4]; 4]> = {
        let mut g: Vec<[[f32; 4]; 4]> = Vec::new();
        for (j, node) in joints.iter().enumerate() {
            let (t, r, _) = node.transform().decomposed();
            let local = trs(t, r);
            g.push(match parent_of[j] {
                Some(p) => mat_mul(&g[p], &local),
                None => local,
            });
        }
        g
    };
    for j in 0..24 {
        let id = mat_mul(&rest_globals[j], &ibms[j]);
        let e = glam::Mat4::from_cols_array_2d(&id) - glam::Mat4::IDENTITY;
        assert!(
            e.abs().to_cols_array().iter().all(|&x| x < 1e-5),
            "joint {j}"
        );
    }

    // The mesh: one primitive with skin attributes; weights sum to 1.
    let mesh_node = doc.nodes().find(|n| n.mesh().is_some()).unwrap();
    assert_eq!(mesh_node.skin().map(|s| s.index()), Some(0));
    let prim = mesh_node.mesh().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|_| Some(blob));
    let positions: Vec<Vec3> = reader
        .read_positions()
        .unwrap()
        .map(Vec3::from_array)
        .collect();
    let joint_idx: Vec<[u16; 4]> = reader.read_joints(0).unwrap().into_u16().collect();
    let weights: Vec<[f32; 4]> = reader.read_weights(0).unwrap().into_f32().collect();
    assert!(positions.len() > 2000, "{} vertices", positions.len());
    assert_eq!(joint_idx.len(), positions.len());
    assert_eq!(weights.len(), positions.len());
    for (j, w) in joint_idx.iter().zip(&weights) {
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{w:?}");
        assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
        assert!(j.iter().all(|&i| i < 24));
    }
    // Vertices near each of the 20 part bones carry weight: hands and feet
    // (no part) carry none.
    let mut used = [0.0f32; 24];
    for (j, w) in joint_idx.iter().zip(&weights) {
        for k in 0..4 {
            used[j[k] as usize] += w[k];
        }
    }
    for (j, u) in used.iter().enumerate() {
        let has_part = ![10, 11, 22, 23].contains(&j);
        assert_eq!(
            *u > 1.0,
            has_part,
            "joint {} has weight {u}",
            SMPL_JOINT_NAMES[j]
        );
    }
    let acc = prim.get(&gltf::Semantic::Positions).unwrap();
    assert!(acc.min().is_some() && acc.max().is_some());

    // The animation: 24 rotations + the root translation, 6 keyframes
    // (60 frames, every 10th) 1/3 s apart.
    assert_eq!(doc.animations().count(), 1);
    let anim = doc.animations().next().unwrap();
    assert_eq!(anim.channels().count(), 25);
    let frames = 6;
    let mut rotations = vec![vec![[0.0, 0.0, 0.0, 1.0]; 24]; frames];
    let mut root_t = vec![[0.0f32; 3]; frames];
    for ch in anim.channels() {
        let node = ch.target().node().index();
        let r = ch.reader(|_| Some(blob));
        let times: Vec<f32> = r.read_inputs().unwrap().collect();
        assert_eq!(times.len(), frames);
        assert!((times[frames - 1] - 5.0 / 3.0).abs() < 1e-4, "{times:?}");
        match r.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::Rotations(q) => {
                for (f, q) in q.into_f32().enumerate() {
                    rotations[f][node] = q;
                }
            }
            gltf::animation::util::ReadOutputs::Translations(t) => {
                assert_eq!(node, 0);
                for (f, t) in t.enumerate() {
                    root_t[f] = t;
                }
            }
            _ => panic!("unexpected channel"),
        }
    }

    // Our own LBS of the file at each keyframe against the model's surface.
    let model = unif_core::model_file::decode(&std::fs::read(&model_path).unwrap())
        .unwrap()
        .0;
    let motion = unif_cli::load_poses(&bvh, &model.skeleton, &Default::default()).unwrap();
    let mut report = Vec::new();
    for f in 0..frames {
        let mut g: Vec<[[f32; 4]; 4]> = Vec::new();
        for (j, node) in joints.iter().enumerate() {
            let (t, _, _) = node.transform().decomposed();
            let t = if j == 0 { root_t[f] } else { t };
            let local = trs(t, rotations[f][j]);
            g.push(match parent_of[j] {
                Some(p) => mat_mul(&g[p], &local),
                None => local,
            });
        }
        let m: Vec<glam::Mat4> = (0..24)
            .map(|j| glam::Mat4::from_cols_array_2d(&mat_mul(&g[j], &ibms[j])))
            .collect();
        let skinned: Vec<Vec3> = positions
            .iter()
            .zip(joint_idx.iter().zip(&weights))
            .map(|(&v, (j, w))| {
                (0..4)
                    .map(|k| w[k] * m[j[k] as usize].transform_point3(v))
                    .sum()
            })
            .collect();
        let posed = model.pose(&motion.poses[10 * f]).unwrap();
        use unif_mesh::UnionField;
        let mask = unif_mesh::all_parts(20);
        let packed = unif_mesh::CpuModel::new(&model);
        let values = packed
            .field(&posed)
            .evaluate(&skinned, &vec![mask; skinned.len()])
            .unwrap();
        let mut d: Vec<f32> = values.sdf.iter().map(|x| 1000.0 * x.abs()).collect();
        d.sort_by(f32::total_cmp);
        let mean = d.iter().sum::<f32>() / d.len() as f32;
        let p95 = d[d.len() * 95 / 100];
        report.push(format!(
            "frame {}: mean {mean:.2} mm, p95 {p95:.2} mm",
            10 * f
        ));
        assert!(mean < 6.0 && p95 < 20.0, "{report:?}");
    }
    eprintln!("LBS of the rig vs the model's surface (|F|): {report:?}");
}

/// Bad outputs are refused before any meshing, with the flag, the path and
/// the problem, printed once.
#[test]
fn outputs_are_checked_before_meshing() {
    let dir = scratch("outputs");
    let model = write_model(&dir);
    let cases: &[(&[&str], &str)] = &[
        (
            &["mesh", "--out", "x.stl"],
            "--out x.stl: unknown extension (use .ply, .obj, .glb)",
        ),
        (
            &["mesh", "--out", "/no/such/folder/x.glb"],
            "the folder /no/such/folder does not exist",
        ),
        (
            &["mesh", "--out", "x.ply", "--png", "x.jpg"],
            "--png x.jpg: unknown extension (use .png)",
        ),
        (
            &["export-rig", "--out", "x.ply"],
            "--out x.ply: unknown extension (use .glb)",
        ),
        (
            &["mesh", "--out", "x.ply", "--resolution", "1048576"],
            "--resolution 1048576: at most 1024",
        ),
        (
            &["mesh", "--out", "x.ply", "--resolution", "100"],
            "--resolution 100",
        ),
        (
            &["mesh", "--out", "x.ply", "--size", "200000"],
            "--size 200000",
        ),
        (
            &["mesh", "--out", "x.ply", "--bvh-scale", "-1"],
            "--bvh-scale -1",
        ),
        (
            &["export-rig", "--out", "x.glb", "--skin-sharpness", "0"],
            "--skin-sharpness 0",
        ),
        (
            &["mesh", "--out", "x.ply", "--frame", "walk:x"],
            "neither a frame index nor clip:index",
        ),
        (
            &[
                "mesh", "--out", "x.ply", "--png", "x.png", "--look", "plastic",
            ],
            "invalid value 'plastic' for '--look <LOOK>'",
        ),
        (
            &["check", "--json", "report.txt"],
            "--json report.txt: unknown extension (use .json)",
        ),
        (&["check", "--resolution", "100"], "--resolution 100"),
        (
            &["check", "--json", "/no/such/folder/r.json"],
            "the folder /no/such/folder does not exist",
        ),
        // Options nothing would read (they used to be ignored).
        (
            &["mesh", "--out", "x.ply", "--frame", "3"],
            "--frame picks a frame of a pose source, and no --pose is given",
        ),
        (
            &["mesh", "--out", "x.ply", "--z-up"],
            "--z-up applies to a pose source, and no --pose is given",
        ),
        (
            &["export-rig", "--out", "x.glb", "--bvh-scale", "0.01"],
            "--bvh-scale applies to a pose source, and no --motion is given",
        ),
        (
            &["export-rig", "--out", "x.glb", "--every", "3"],
            "--every applies only with --motion, and it is not given",
        ),
        (
            &["check", "--size", "64"],
            "--size applies only with --out-dir (the pictures go there)",
        ),
    ];
    for (args, want) in cases {
        let mut full: Vec<&str> = vec![args[0], s(&model)];
        // (`--look`'s values are listed in the error: clay and parts.)
        full.extend(&args[1..]);
        full.extend(["--field", "cpu"]);
        let (success, err) = unif(&full);
        assert!(!success, "{full:?} succeeded");
        assert!(err.contains(want), "{full:?}: {err}");
        assert_eq!(err.matches(want).count(), 1, "printed once: {err}");
        assert!(!err.contains("meshing at"), "{full:?} meshed first: {err}");
    }
    // A motion whose skeleton is not the model's: refused before meshing.
    let short = write_short_poses(&dir);
    let (success, err) = unif(&[
        "export-rig",
        s(&model),
        "--motion",
        s(&short),
        "--out",
        s(&dir.join("r.glb")),
        "--field",
        "cpu",
    ]);
    assert!(!success);
    assert!(
        err.contains("short.poses.json") && err.contains("23 joints"),
        "{err}"
    );
    assert!(!err.contains("meshing at"), "{err}");
    // BVH options on a pose file, and an output that is the input.
    let poses = write_poses(&dir);
    let before = std::fs::read(&poses).unwrap();
    let (success, err) = unif(&[
        "joints",
        s(&model),
        "--pose",
        s(&poses),
        "--joint-map",
        "map.json",
    ]);
    assert!(!success);
    assert!(
        err.contains("--joint-map applies to BVH files only, and --pose")
            && err.contains("two.poses.json is not a .bvh"),
        "{err}"
    );
    let (success, err) = unif(&["joints", s(&model), "--pose", s(&poses), "--out", s(&poses)]);
    assert!(!success);
    assert!(err.contains("is the same file as --pose"), "{err}");
    assert_eq!(
        std::fs::read(&poses).unwrap(),
        before,
        "the pose file was overwritten"
    );
    // A FIFO as output: refused at once (writing it used to block for good).
    let fifo = dir.join("fo.ply");
    if std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|st| st.success())
    {
        let (success, err) = unif(&["mesh", s(&model), "--out", s(&fifo), "--field", "cpu"]);
        assert!(!success);
        assert!(err.contains("is not a regular file (a FIFO"), "{err}");
        assert!(!err.contains("meshing at"), "{err}");
    } else {
        unif_core::fixtures::unavailable(
            "outputs_are_checked_before_meshing (the FIFO case)",
            "mkfifo failed",
        );
    }
}

/// `unif joints` prints the posed joints: the rest pose gives the rest
/// joints; a frame of a pose file moves the left knee's children.
#[test]
fn joints_prints_the_posed_skeleton() {
    let dir = scratch("joints");
    let model = write_model(&dir);
    let poses = write_poses(&dir);
    let (success, out, err) = unif_out(&["joints", s(&model)]);
    assert!(success, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let joints = v["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 24);
    for (j, e) in joints.iter().enumerate() {
        assert_eq!(e["name"], SMPL_JOINT_NAMES[j]);
        let p: Vec<f32> = e["position_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        assert!((Vec3::from_slice(&p) - Vec3::from(SMPL_MEAN_REST_JOINTS[j])).length() < 1e-6);
    }
    let json = dir.join("bent.json");
    ok(&[
        "joints",
        s(&model),
        "--pose",
        s(&poses),
        "--frame",
        "1",
        "--out",
        s(&json),
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["frame"], "two_0001");
    let ankle = &v["joints"][7]["position_m"];
    let rest_ankle = SMPL_MEAN_REST_JOINTS[7];
    assert!(
        (ankle[2].as_f64().unwrap() as f32 - rest_ankle[2]).abs() > 0.1,
        "{ankle}"
    );
}

/// A successful run prints no `error:` line, also without XDG_RUNTIME_DIR
/// (Mesa's Vulkan layer would print one while wgpu looks for adapters).
#[test]
fn successful_runs_print_no_false_errors() {
    let dir = scratch("quiet");
    let model = write_model(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_unif"))
        .args([
            "mesh",
            s(&model),
            "--out",
            s(&dir.join("q.ply")),
            "--resolution",
            "32",
            "--field",
            "auto",
        ])
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(!err.lines().any(|l| l.contains("error")), "{err}");
}

/// A missing model is reported once: the path and the OS's reason, no
/// repeated cause.
#[test]
fn a_missing_file_is_reported_once() {
    let dir = scratch("missing");
    let missing = dir.join("nope.unif");
    let (success, err) = unif(&[
        "mesh",
        s(&missing),
        "--out",
        s(&dir.join("x.ply")),
        "--field",
        "cpu",
    ]);
    assert!(!success);
    let line = err
        .lines()
        .find(|l| l.starts_with("error:"))
        .expect("an error line");
    assert!(line.contains("nope.unif"), "{line}");
    assert_eq!(
        line.matches("No such file or directory").count(),
        1,
        "{line}"
    );
}

/// Pixels that are not the white background (GIF quantisation and
/// anti-aliasing leave the background at ≥ 250).
fn is_body(p: &image::Rgba<u8>) -> bool {
    p.0[..3].iter().any(|&c| c < 250)
}

/// A walk 3 m across (root translation −1.5 → +1.5 m along x) with the
/// left knee bending: six frames.
fn write_far_walk(dir: &Path) -> PathBuf {
    let poses = (0..6)
        .map(|i| {
            let mut p = Pose::rest(24);
            p.root_translation = Vec3::new(-1.5 + 0.6 * i as f32, 0.0, 0.0);
            p.local_axis_angles[4] = Vec3::new(0.2 * i as f32, 0.0, 0.0);
            p
        })
        .collect();
    let seq = PoseSequence {
        joint_names: SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        joint_parents: Some(SMPL_PARENTS.to_vec()),
        frame_seconds: 0.1,
        poses,
    };
    let path = dir.join("far.poses.json");
    write_pose_file(&path, &seq).unwrap();
    path
}

/// `--look clay` paints the body one shaded grey (the part colours are
/// gone), and the GIF's one camera holds a walk 3 m across in every frame:
/// no body pixel on the border, the body in every frame, moving across the
/// picture rather than re-centred.
#[test]
fn clay_pictures_and_a_gif_that_frames_the_whole_motion() {
    if !has_adapter() {
        return;
    }
    let dir = scratch("clay");
    let model = write_model(&dir);
    let common = ["--resolution", "32", "--field", "cpu", "--size", "96"];
    let ply = dir.join("m.ply");
    let picture = |look: &str| {
        let png = dir.join(format!("{look}.png"));
        let mut args = vec![
            "mesh",
            s(&model),
            "--out",
            s(&ply),
            "--png",
            s(&png),
            "--look",
            look,
        ];
        args.extend(common);
        ok(&args);
        image::open(&png).unwrap().to_rgba8()
    };
    let spread = |p: &image::Rgba<u8>| {
        let [r, g, b, _] = p.0;
        r.max(g).max(b) - r.min(g).min(b)
    };
    let clay = picture("clay");
    let parts = picture("parts");
    let body: Vec<_> = clay.pixels().filter(|p| is_body(p)).collect();
    assert!(body.len() > 96 * 96 / 20, "{} body pixels", body.len());
    let worst = body.iter().map(|p| spread(p)).max().unwrap();
    assert!(worst <= 3, "a clay pixel {worst} levels from grey");
    // Shaded: more than a few grey levels on the body.
    let levels: std::collections::BTreeSet<u8> = body.iter().map(|p| p.0[0] / 8).collect();
    assert!(levels.len() >= 4, "{} grey levels", levels.len());
    let coloured = parts
        .pixels()
        .filter(|p| is_body(p) && spread(p) > 40)
        .count();
    assert!(coloured > body.len() / 4, "{coloured} coloured part pixels");
    assert_ne!(clay, parts);
    // The same camera: the two pictures cover the same pixels.
    let mask = |img: &image::RgbaImage| img.pixels().map(is_body).collect::<Vec<_>>();
    let (a, b) = (mask(&clay), mask(&parts));
    let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert!(differ < 96 * 96 / 100, "{differ} pixels differ in coverage");

    let walk = write_far_walk(&dir);
    let gif = dir.join("far.gif");
    let far_frames = dir.join("far");
    let mut args = vec![
        "animate",
        s(&model),
        "--poses",
        s(&walk),
        "--out-dir",
        s(&far_frames),
        "--gif",
        s(&gif),
        "--look",
        "clay",
    ];
    args.extend(common);
    ok(&args);
    use image::AnimationDecoder;
    let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(&gif).unwrap(),
    ))
    .unwrap();
    let frames: Vec<image::RgbaImage> = decoder
        .into_frames()
        .map(|f| f.unwrap().into_buffer())
        .collect();
    assert_eq!(frames.len(), 6);
    let mut centres = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.dimensions(), (96, 96));
        let (w, h) = f.dimensions();
        let border = f
            .enumerate_pixels()
            .filter(|(x, y, p)| (*x == 0 || *y == 0 || *x == w - 1 || *y == h - 1) && is_body(p))
            .count();
        assert_eq!(border, 0, "frame {i}: {border} body pixels on the border");
        let xs: Vec<u32> = f
            .enumerate_pixels()
            .filter(|(_, _, p)| is_body(p))
            .map(|(x, _, _)| x)
            .collect();
        assert!(xs.len() > 50, "frame {i}: {} body pixels", xs.len());
        centres.push(xs.iter().sum::<u32>() as f32 / xs.len() as f32);
    }
    // Seen from azimuth 25° the walk along +x runs left to right across
    // the picture: the camera stays put.
    assert!(
        centres.windows(2).all(|c| c[1] > c[0] + 3.0),
        "body centres {centres:?}"
    );
    assert!(centres[5] - centres[0] > 40.0, "body centres {centres:?}");
}

/// A model whose surface does not cross the body box fails `unif check`
/// (its shell, cavity and reach checks would pass over an empty mesh).
#[test]
fn check_refuses_a_model_with_no_surface() {
    let dir = scratch("check-empty");
    let s0 = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s0).unwrap();
    let mut m = init_model(
        s0,
        t,
        &InitConfig {
            width: 16,
            ..Default::default()
        },
    );
    // Every part's SDF raised by 10 m: positive everywhere in the box.
    for b in &mut m.sdf.layers.last_mut().unwrap().bias {
        *b += 10.0;
    }
    let model = dir.join("nothing.unif");
    std::fs::write(
        &model,
        unif_core::model_file::encode(&m, serde_json::json!({})),
    )
    .unwrap();
    let json = dir.join("check.json");
    let args = ["check", s(&model), "--resolution", "32", "--field", "cpu"];
    let (success, _, err) = unif_out(&[&args[..], &["--json", s(&json)]].concat());
    assert!(!success, "an empty avatar passed the check: {err}");
    assert!(err.contains("rest: empty mesh"), "{err}");
    assert!(!json.exists());
}

/// `unif check` meshes the model in the rest pose and the walk, squat and
/// arms-overhead frames, prints a line per frame and writes the report:
/// its shell count agrees with the rest-pose mesh `unif mesh` writes,
/// measured here with unif-mesh's topology functions.
#[test]
fn check_reports_shells_cavities_and_reach() {
    let dir = scratch("check");
    let model = write_model(&dir);
    let json = dir.join("check.json");
    let frames_dir = dir.join("frames");
    let (success, out, err) = unif_out(&[
        "check",
        s(&model),
        "--resolution",
        "32",
        "--field",
        "cpu",
        "--json",
        s(&json),
        "--out-dir",
        s(&frames_dir),
        "--size",
        "64",
    ]);
    assert!(success, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = &v["report"];
    assert_eq!(r["resolution"], 32);
    let frames = r["frames"].as_array().unwrap();
    let names: Vec<&str> = frames
        .iter()
        .map(|f| f["frame"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "rest",
            "walk t=0.00",
            "walk t=0.25",
            "walk t=0.50",
            "walk t=0.75",
            "squat t=0.50",
            "arms_overhead_extreme t=0.25",
            "arms_overhead_extreme t=0.50"
        ]
    );
    for (f, name) in frames.iter().zip(&names) {
        assert!(
            out.contains(&format!("{name}: ")),
            "no line for {name}:\n{out}"
        );
        let shells = f["shells"].as_u64().unwrap();
        let outer = f["outer_shells"].as_u64().unwrap();
        let cavities = f["cavities"].as_u64().unwrap();
        assert!(outer >= 1);
        // Every shell is a piece or the wall of a cavity.
        assert_eq!(shells, outer + cavities);
        assert_eq!(
            f["detached"].as_array().unwrap().len() as u64,
            (outer - 1).min(8)
        );
        assert!(f["triangles"].as_u64().unwrap() > 500);
        assert_eq!(
            f["cavity_list"].as_array().unwrap().len() as u64,
            cavities.min(8)
        );
        // Sums over nothing are +0 (an empty f64 sum is −0).
        for key in ["cavity_volume_cm3", "detached_area_cm2"] {
            let v = f[key].as_f64().unwrap();
            assert!(v >= 0.0 && v.is_sign_positive(), "{name}: {key} {v}");
        }
        let reach = f["part_reach"].as_array().unwrap();
        assert!(reach.len() >= 15, "{name}: {} parts", reach.len());
        for p in reach {
            assert!(SMPL_JOINT_NAMES.contains(&p["name"].as_str().unwrap()));
            let cm = p["reach_cm"].as_f64().unwrap();
            // Inside the meshing box (posed joints + 0.25 m).
            assert!(cm > 0.5 && cm < 250.0, "{name}: {p}");
            assert!(p["excess_cm"].as_f64().unwrap() <= cm + 1e-3);
            // Growth over the rest pose: for the parts the rest mesh has.
            let in_rest = frames[0]["part_reach"]
                .as_array()
                .unwrap()
                .iter()
                .any(|q| q["part"] == p["part"]);
            assert_eq!(
                p["growth_over_rest_cm"].is_null(),
                *name == "rest" || !in_rest,
                "{name}: {p}"
            );
        }
        let worst = f["worst_reach"]["reach_cm"].as_f64().unwrap();
        let max = reach
            .iter()
            .map(|p| p["reach_cm"].as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(worst, max);
    }
    let all_one = frames.iter().all(|f| f["shells"] == 1);
    assert_eq!(r["one_shell_everywhere"], all_one);
    let max_shells = frames.iter().map(|f| f["shells"].as_u64().unwrap()).max();
    assert_eq!(r["max_shells"].as_u64(), max_shells);

    // The rest pose's shells, counted on the mesh `unif mesh` writes.
    let ply = dir.join("rest.ply");
    ok(&[
        "mesh",
        s(&model),
        "--out",
        s(&ply),
        "--resolution",
        "32",
        "--field",
        "cpu",
    ]);
    let mesh = unif_data::ply::read_ply(&ply).unwrap();
    // `--out-dir` wrote each frame's mesh (and a picture where there is an adapter).
    let written = unif_data::ply::read_ply(&frames_dir.join("rest.ply")).unwrap();
    assert_eq!(written.positions, mesh.positions);
    for stem in ["walk_025", "squat_050", "arms_overhead_extreme_050"] {
        assert!(frames_dir.join(format!("{stem}.ply")).is_file(), "{stem}");
        if unif_gpu::GpuContext::new().is_ok() {
            let img = image::open(frames_dir.join(format!("{stem}.png")))
                .unwrap()
                .to_rgba8();
            assert_eq!(img.dimensions(), (64, 64));
        }
    }
    let shells = unif_mesh::topology::shells(&mesh, unif_mesh::topology::WELD_TOLERANCE_M).unwrap();
    assert_eq!(
        frames[0]["shells"].as_u64(),
        Some(shells.shells.len() as u64)
    );
    assert_eq!(
        frames[0]["triangles"].as_u64(),
        Some(mesh.triangles.len() as u64)
    );
}
