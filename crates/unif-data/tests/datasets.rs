//! CAPE and ClothSeq loaders on a fake SMPL model and fake dataset trees
//! written here (the real data sets and SMPL cannot ship).

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::Path;

use glam::Vec3;
use unif_core::skeleton::{SMPL_MEAN_REST_JOINTS, SMPL_PARENTS};
use unif_data::cape::{CapeConfig, load_cape};
use unif_data::clothseq::load_clothseq;
use unif_data::ply::{PlyFormat, write_ply};
use unif_data::test_dir;
use unif_mesh::Mesh;

fn write_npz(path: &std::path::Path, arrays: &[unif_data::npz::NpzArray<'_>]) {
    unif_data::npz::write_npz(path, arrays).unwrap();
}

/// A fake SMPL model: 4 vertices around each mean rest joint, the regressor
/// averages them, beta 0 moves every vertex up by 1 cm per unit.
fn fake_smpl(path: &Path) {
    let mut vt = Vec::new();
    for j in SMPL_MEAN_REST_JOINTS {
        for d in [
            [0.01, 0.0, 0.0],
            [-0.01, 0.0, 0.0],
            [0.0, 0.02, 0.0],
            [0.0, -0.02, 0.0],
        ] {
            vt.extend([j[0] as f64 + d[0], j[1] as f64 + d[1], j[2] as f64 + d[2]]);
        }
    }
    let v = 96;
    let mut sd = vec![0.0; v * 3 * 10];
    for i in 0..v {
        sd[(i * 3 + 1) * 10] = 0.01;
    }
    let mut jr = vec![0.0; 24 * v];
    for j in 0..24 {
        for k in 0..4 {
            jr[j * v + j * 4 + k] = 0.25;
        }
    }
    let mut kt = vec![0.0; 48];
    for j in 0..24 {
        kt[j] = SMPL_PARENTS[j].map_or(4294967295.0, |p| p as f64);
        kt[24 + j] = j as f64;
    }
    write_npz(
        path,
        &[
            ("v_template", vec![v as u64, 3], vt),
            ("shapedirs", vec![v as u64, 3, 10], sd),
            ("J_regressor", vec![24, v as u64], jr),
            ("kintree_table", vec![2, 24], kt),
        ],
    );
}

/// A blob around the pelvis at `centre` (metres) plus floor and far points.
fn fake_scan(centre: Vec3, scale: f32) -> Mesh {
    let mut rng = unif_data::rng::Rng::new(1);
    let mut v: Vec<Vec3> = (0..400)
        .map(|_| centre + rng.unit3() * Vec3::new(0.2, 0.6, 0.15))
        .collect();
    v.extend((0..50).map(|i| centre + Vec3::new(i as f32 * 0.01 - 0.25, -1.5, 0.1))); // floor
    v.extend((0..10).map(|i| centre + Vec3::new(5.0 + i as f32, 0.0, 0.0))); // far away
    Mesh::new(v.into_iter().map(|p| p * scale).collect(), vec![])
}

#[test]
fn cape_tree_loads_with_regressed_joints_crop_and_split() {
    let root = test_dir("cape");
    fake_smpl(&root.join("smpl.npz"));
    write_npz(
        &root.join("minimal/00032/betas.npz"),
        &[("betas", vec![10], {
            let mut b = vec![0.0; 10];
            b[0] = 2.0;
            b
        })],
    );
    let clips = [
        "longshort_hips",
        "longshort_squats",
        "longshort_tilt",
        "longshort_punch",
        "longshort_flying",
    ];
    for (c, clip) in clips.iter().enumerate() {
        for f in 0..12 {
            let name = format!("{clip}.{f:06}");
            let mut pose = vec![0.0; 72];
            pose[18 * 3 + 1] = -0.1 * f as f64;
            pose[22 * 3] = 1.0; // a hand rotation: must be dropped
            let transl = vec![0.1 * c as f64, 0.0, 0.0];
            write_npz(
                &root.join(format!("sequences/00032/{clip}/{name}.npz")),
                &[("pose", vec![72], pose), ("transl", vec![3], transl)],
            );
            let centre = Vec3::new(0.1 * c as f32, -0.2, 0.0);
            write_ply(
                &root.join(format!("raw_scans/00032/{clip}/{name}.ply")),
                &fake_scan(centre, 1000.0),
                PlyFormat::BinaryLittleEndian,
            )
            .unwrap();
        }
    }
    let cfg = CapeConfig {
        root: root.clone(),
        subject: "00032".into(),
        clips: vec![],
        smpl_model: root.join("smpl.npz"),
        betas: root.join("minimal/00032/betas.npz"),
        frame_stride: 1,
    };
    let seq = load_cape(&cfg).unwrap();
    assert_eq!(seq.clips.len(), 5);
    assert_eq!(seq.frames.len(), 60);
    // Rest joints regressed from the fake model: the mean joints, 2 cm up.
    for (j, r) in seq.skeleton.rest_joints().iter().enumerate() {
        let want = Vec3::from_array(SMPL_MEAN_REST_JOINTS[j]) + Vec3::new(0.0, 0.02, 0.0);
        assert!((*r - want).length() < 1e-5, "joint {j}: {r} vs {want}");
    }
    let f = &seq.frames[3];
    assert_eq!(
        f.pose.local_axis_angles[22],
        Vec3::ZERO,
        "hand pose dropped"
    );
    assert!((f.pose.local_axis_angles[18].y + 0.3).abs() < 1e-6);
    // Millimetres → metres, floor and far points cropped, body kept.
    assert_eq!(f.points.len(), 400);
    assert!(f.points.iter().all(|p| p.length() < 1.5));
    // The CAPE split: 4 of 5 clips train (frames 0, 10), 1 extrapolation.
    let split = seq.split(None);
    assert_eq!(split.train.len(), 8);
    assert_eq!(split.interpolation.len(), 4);
    assert_eq!(split.extrapolation.len(), 12);

    // Bad input: a truncated pose file, a wrong pose length, a missing scan dir.
    let pose_path = root.join("sequences/00032/longshort_hips/longshort_hips.000004.npz");
    let bytes = std::fs::read(&pose_path).unwrap();
    std::fs::write(&pose_path, &bytes[..bytes.len() / 2]).unwrap();
    let err = load_cape(&cfg).unwrap_err().to_string();
    assert!(err.contains("longshort_hips.000004.npz"), "{err}");
    write_npz(
        &pose_path,
        &[
            ("pose", vec![71], vec![0.0; 71]),
            ("transl", vec![3], vec![0.0; 3]),
        ],
    );
    let err = load_cape(&cfg).unwrap_err().to_string();
    assert!(
        err.contains("longshort_hips.000004.npz") && err.contains("[71]"),
        "{err}"
    );
    write_npz(&pose_path, &[("pose", vec![72], vec![0.0; 72])]);
    let err = load_cape(&cfg).unwrap_err().to_string();
    assert!(err.contains("no array 'transl'"), "{err}");
    let err = load_cape(&CapeConfig {
        subject: "00096".into(),
        ..cfg.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("00096"), "{err}");
    std::fs::write(root.join("smpl.npz"), b"not a zip").unwrap();
    let err = load_cape(&cfg).unwrap_err().to_string();
    assert!(err.contains("smpl.npz"), "{err}");
}

#[test]
fn clothseq_loads_and_fixes_the_shrugs_pants_scale() {
    let root = test_dir("clothseq");
    fake_smpl(&root.join("smpl.npz"));
    let n = 10;
    let thetas: Vec<f64> = (0..n * 72)
        .map(|i| if i % 72 == 55 { 0.2 } else { 0.0 })
        .collect();
    let trans: Vec<f64> = (0..n * 3)
        .map(|i| if i % 3 == 2 { 0.05 } else { 0.0 })
        .collect();
    write_npz(
        &root.join("ShrugsPants/smpl_registration.npz"),
        &[
            ("betas", vec![10], vec![0.0; 10]),
            ("thetas", vec![n as u64, 72], thetas),
            ("trans", vec![n as u64, 3], trans),
        ],
    );
    for i in 0..n {
        // Frames 3 and 7 are stored in millimetres, like ShrugsPants.
        let scale = if i == 3 || i == 7 { 1000.0 } else { 1.0 };
        write_ply(
            &root.join(format!("ShrugsPants/scans/{i:05}.ply")),
            &fake_scan(Vec3::new(0.0, -0.2, 0.05), scale),
            PlyFormat::Ascii,
        )
        .unwrap();
    }
    let cs = load_clothseq(
        &root.join("ShrugsPants/smpl_registration.npz"),
        &root.join("ShrugsPants/scans"),
        &root.join("smpl.npz"),
    )
    .unwrap();
    assert_eq!(cs.rescaled_frames, vec![3, 7]);
    assert_eq!(cs.sequence.frames.len(), 10);
    let a = &cs.sequence.frames[2].points;
    let b = &cs.sequence.frames[3].points;
    for (p, q) in a.iter().zip(b) {
        assert!((*p - *q).length() < 1e-4);
    }
    assert!((cs.sequence.frames[0].pose.root_translation.z - 0.05).abs() < 1e-6);
    let split = cs.split(&Default::default());
    assert_eq!(split.train, vec![0]);
    assert_eq!(split.extrapolation, vec![8, 9]);
    // Mismatched frame counts are an error naming both sides.
    std::fs::remove_file(root.join("ShrugsPants/scans/00009.ply")).unwrap();
    let err = load_clothseq(
        &root.join("ShrugsPants/smpl_registration.npz"),
        &root.join("ShrugsPants/scans"),
        &root.join("smpl.npz"),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("9 scans for 10 registered frames"), "{err}");
}
