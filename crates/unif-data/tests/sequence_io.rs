//! Sequence format: write → load round trips, and every kind of bad input
//! gives an error naming the file and the problem.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::Path;
use unif_core::report::ErrorReport;

use glam::Vec3;
use unif_core::{Pose, Skeleton};
use unif_data::manifest::{ClipRole, Manifest};
use unif_data::normals::NormalSource;
use unif_data::ply::{PlyFormat, write_ply};
use unif_data::{SequenceWriter, load_sequence, test_dir};
use unif_mesh::Mesh;

fn sphere_scan(n: usize, centre: Vec3, seed: u64) -> Mesh {
    let mut rng = unif_data::rng::Rng::new(seed);
    let v: Vec<Vec3> = (0..n).map(|_| centre + rng.unit3() * 0.2).collect();
    let normals = v.iter().map(|p| (*p - centre).normalize()).collect();
    Mesh {
        positions: v,
        triangles: vec![],
        normals: Some(normals),
        colors: None,
        labels: None,
    }
}

fn pose(k: f32) -> Pose {
    let mut p = Pose::rest(24);
    p.local_axis_angles[18] = Vec3::new(0.0, -0.3 * k, 0.0);
    p.root_translation = Vec3::new(0.01 * k, 0.0, -0.02 * k);
    p
}

fn write_small(dir: &Path, ascii: bool) -> std::path::PathBuf {
    let skel = Skeleton::smpl_mean();
    let mut w = SequenceWriter::new(dir, "small", &skel).unwrap();
    if ascii {
        w = w.ascii();
    }
    w.begin_clip("a", Some(ClipRole::Train));
    for i in 0..3 {
        let gt = unif_mesh::Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        w.add_frame(
            &format!("a_{i}"),
            &sphere_scan(300, Vec3::new(0.0, i as f32, 0.0), i),
            &pose(i as f32),
            Some(&gt),
        )
        .unwrap();
    }
    w.begin_clip("b", Some(ClipRole::Extrapolation));
    w.add_frame("b_0", &sphere_scan(200, Vec3::ZERO, 9), &pose(5.0), None)
        .unwrap();
    w.finish().unwrap()
}

#[test]
fn written_sequences_load_back_exactly() {
    for ascii in [false, true] {
        let dir = test_dir(&format!("seq_round_trip_{ascii}"));
        let manifest = write_small(&dir, ascii);
        let seq = load_sequence(&manifest).unwrap();
        assert_eq!(seq.frames.len(), 4);
        assert_eq!(seq.clips.len(), 2);
        assert_eq!(seq.clips[1].frames, 3..4);
        assert_eq!(seq.skeleton, Skeleton::smpl_mean());
        for i in 0..3 {
            let want = sphere_scan(300, Vec3::new(0.0, i as f32, 0.0), i as u64);
            assert_eq!(seq.frames[i].points, want.positions);
            assert_eq!(seq.frames[i].pose, pose(i as f32));
            assert_eq!(seq.frame_info[i].normal_source, NormalSource::File);
            for (a, b) in seq.frames[i]
                .normals
                .iter()
                .zip(want.normals.as_ref().unwrap())
            {
                assert!((*a - *b).length() < 1e-6);
            }
            assert_eq!(
                seq.ground_truth_mesh(i).unwrap().unwrap().triangles,
                vec![[0, 1, 2]]
            );
        }
        assert!(seq.ground_truth_mesh(3).unwrap().is_none());
        // A ground-truth "mesh" without faces is refused, naming it.
        std::fs::copy(
            seq.frame_info[0].scan_path.clone(),
            seq.frame_info[0].mesh_path.clone().unwrap(),
        )
        .unwrap();
        let e = seq.ground_truth_mesh(0).unwrap_err().to_string();
        assert!(e.contains("a_0.ply") && e.contains("has no faces"), "{e}");
        let split = seq.split(None);
        assert_eq!(split.train, vec![0]);
        assert_eq!(split.interpolation, Vec::<usize>::new());
        assert_eq!(split.extrapolation, vec![3]);
    }
}

#[test]
fn millimetre_scans_without_normals_are_scaled_and_get_estimated_outward_normals() {
    let dir = test_dir("seq_mm");
    let manifest = write_small(&dir, false);
    let mut m = Manifest::read(&manifest).unwrap();
    m.units = unif_data::manifest::Units::Millimetres;
    m.write(&manifest).unwrap();
    // The other frames' scans in millimetres too (in metres, labelled mm,
    // they are 1000 times smaller than the skeleton: refused).
    for name in ["a_1", "a_2", "b_0"] {
        let path = dir.join(format!("scans/{name}.ply"));
        let mut scan = unif_data::ply::read_ply(&path).unwrap();
        for p in &mut scan.positions {
            *p *= 1000.0;
        }
        write_ply(&path, &scan, PlyFormat::BinaryLittleEndian).unwrap();
    }
    // Replace frame 0's scan by a sleeve around the left forearm (rest
    // pose), in millimetres, without normals.
    let skel = Skeleton::smpl_mean();
    let (elbow, wrist) = (skel.rest_joints()[18], skel.rest_joints()[20]);
    let mut rng = unif_data::rng::Rng::new(3);
    let axis = (wrist - elbow).normalize();
    let side = axis.cross(Vec3::Z).normalize();
    let up = axis.cross(side);
    let pts: Vec<Vec3> = (0..1500)
        .map(|_| {
            let a = rng.range(0.0, std::f32::consts::TAU);
            elbow + axis * rng.range(0.05, 0.2) + (side * a.cos() + up * a.sin()) * 0.04
        })
        .collect();
    let s = Mesh::new(pts.iter().map(|p| *p * 1000.0).collect(), vec![]);
    write_ply(
        &dir.join("scans/a_0.ply"),
        &s,
        PlyFormat::BinaryLittleEndian,
    )
    .unwrap();
    let seq = load_sequence(&manifest).unwrap();
    assert_eq!(seq.frame_info[0].normal_source, NormalSource::Estimated);
    let f = &seq.frames[0];
    for ((p, n), want) in f.points.iter().zip(&f.normals).zip(&pts) {
        assert!((*p - *want).length() < 1e-5, "scaled to metres");
        let radial = (*p - elbow - axis * (*p - elbow).dot(axis)).normalize();
        assert!(n.dot(radial) > 0.8, "outward");
    }
}

fn expect_err(manifest: &Path, needles: &[&str]) {
    let err = load_sequence(manifest).unwrap_err().report();
    for n in needles {
        assert!(err.contains(n), "error '{err}' lacks '{n}'");
    }
}

#[test]
fn bad_manifests_and_scans_are_clear_errors() {
    let dir = test_dir("seq_bad");
    let manifest = write_small(&dir, false);
    let text = std::fs::read_to_string(&manifest).unwrap();
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        f(&mut v);
        std::fs::write(&manifest, serde_json::to_string(&v).unwrap()).unwrap();
    };
    edit(&|v| {
        v["clips"][0]["frames"][1]["pose"]
            .as_array_mut()
            .unwrap()
            .truncate(23)
    });
    expect_err(
        &manifest,
        &["sequence.json", "a_1", "23 joint rotations", "24 joints"],
    );
    edit(&|v| v["frame_count"] = 7.into());
    expect_err(
        &manifest,
        &["sequence.json", "frame_count says 7", "list 4"],
    );
    edit(&|v| v["skeleton"]["parents"][3] = 5.into());
    expect_err(&manifest, &["sequence.json", "bad skeleton"]);
    edit(&|v| v["colour"] = "red".into());
    expect_err(&manifest, &["sequence.json", "unknown field"]);
    edit(&|v| v["version"] = 2.into());
    expect_err(&manifest, &["version 2"]);
    edit(&|v| v["clips"][0]["frames"][0]["root_translation_m"][1] = serde_json::Value::Null);
    expect_err(&manifest, &["sequence.json"]);
    std::fs::write(&manifest, &text[..text.len() / 2]).unwrap();
    expect_err(&manifest, &["sequence.json", "malformed"]);
    // Scan problems.
    std::fs::write(&manifest, &text).unwrap();
    std::fs::remove_file(dir.join("scans/a_2.ply")).unwrap();
    expect_err(&manifest, &["a_2.ply"]);
    write_ply(
        &dir.join("scans/a_2.ply"),
        &Mesh::default(),
        PlyFormat::Ascii,
    )
    .unwrap();
    expect_err(&manifest, &["a_2.ply", "no points"]);
    let mut nan = sphere_scan(10, Vec3::ZERO, 1);
    nan.positions[4].y = f32::NAN;
    std::fs::write(dir.join("scans/a_2.ply"), unif_data::ply::encode_ply(&Mesh { normals: None, ..nan.clone() }, PlyFormat::BinaryLittleEndian).unwrap_or_else(|_| {
        // The writer refuses NaN; craft the file by hand.
        let mut b = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 nan 0\n".to_vec();
        b.shrink_to_fit();
        b
    }))
    .unwrap();
    expect_err(&manifest, &["a_2.ply", "not finite"]);
    let mut inf = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 inf 0\n".to_vec();
    inf.shrink_to_fit();
    std::fs::write(dir.join("scans/a_2.ply"), inf).unwrap();
    expect_err(&manifest, &["a_2.ply", "not finite"]);
    // A coordinate no person has (it reached the losses as 5e26).
    std::fs::write(
        dir.join("scans/a_2.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1e30 0 0\n",
    )
    .unwrap();
    expect_err(
        &manifest,
        &["a_2.ply", "vertex 1", "beyond the limit of 1000000 m"],
    );
    expect_err(&dir.join("nope.json"), &["nope.json"]);
    // Scans in metres labelled millimetres: 1000 times smaller than the
    // skeleton (it trained with every point off the surface, silently).
    write_ply(
        &dir.join("scans/a_2.ply"),
        &sphere_scan(300, Vec3::new(0.0, 2.0, 0.0), 2),
        PlyFormat::BinaryLittleEndian,
    )
    .unwrap();
    edit(&|v| v["units"] = "mm".into());
    expect_err(
        &manifest,
        &[
            "seq_bad",
            ".ply",
            "times smaller",
            "are the manifest's units right",
        ],
    );
    // Two clips of one name (`--frame walk:i` could reach only the first).
    edit(&|v| v["clips"][1]["name"] = "a".into());
    expect_err(&manifest, &["sequence.json", "two clips are named 'a'"]);
}

/// The writer names scan files after frames: a name that leaves the folder
/// or repeats another (which would replace its scan) is refused.
#[test]
fn frame_names_that_are_not_file_names_or_repeat_are_refused() {
    let dir = test_dir("seq_names");
    let mut w = SequenceWriter::new(&dir, "names", &Skeleton::smpl_mean()).unwrap();
    w.begin_clip("a", None);
    let scan = sphere_scan(50, Vec3::ZERO, 1);
    w.add_frame("a_0", &scan, &pose(0.0), None).unwrap();
    for (name, want) in [
        ("A_0", "written twice"),
        ("../escape", "cannot be a file name"),
        ("", "cannot be a file name"),
        (".hidden", "cannot be a file name"),
    ] {
        let e = w
            .add_frame(name, &scan, &pose(0.0), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{name:?}: {e}");
    }
    assert!(!dir.join("escape.ply").exists());
    w.finish().unwrap();
}
