//! The embedded demo sequence: generated on first use, reused, loadable,
//! with a usable split and ground-truth meshes.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use unif_data::synthetic::{GeneratorConfig, ensure_demo_sequence, is_valid_generated};
use unif_data::{load_sequence, test_dir};

#[test]
fn demo_sequence_is_generated_once_and_loads() {
    let dir = test_dir("demo").join("seq");
    let t = std::time::Instant::now();
    let manifest = ensure_demo_sequence(&dir).unwrap();
    let first = t.elapsed();
    assert!(is_valid_generated(&dir, &GeneratorConfig::demo()));
    let stamp = std::fs::metadata(&manifest).unwrap().modified().unwrap();
    ensure_demo_sequence(&dir).unwrap();
    assert_eq!(
        std::fs::metadata(&manifest).unwrap().modified().unwrap(),
        stamp,
        "reused, not rewritten"
    );
    eprintln!("demo generated in {first:?}");

    let seq = load_sequence(&manifest).unwrap();
    assert_eq!(seq.frames.len(), 32);
    assert_eq!(seq.clips.len(), 3);
    let split = seq.split(None);
    assert_eq!(split.train.len(), 12);
    assert_eq!(split.interpolation.len(), 12);
    assert_eq!(split.extrapolation.len(), 8);
    for f in &seq.frames {
        assert!(f.points.len() >= 5000, "{}", f.points.len());
        assert_eq!(f.points.len(), f.normals.len());
        assert!(f.normals.iter().all(|n| (n.length() - 1.0).abs() < 1e-3));
    }
    for f in &seq.frames[..12] {
        // A walking person: 1.5–1.9 m between the 0.5 % and 99.5 % height
        // quantiles of the scan (robust to the simulated outliers).
        let mut y: Vec<f32> = f.points.iter().map(|p| p.y).collect();
        y.sort_by(f32::total_cmp);
        let h = y[y.len() * 995 / 1000] - y[y.len() * 5 / 1000];
        assert!(h > 1.5 && h < 1.9, "{h}");
    }
    let gt = seq.ground_truth_mesh(0).unwrap().unwrap();
    assert!(gt.triangles.len() > 10_000);
    // A damaged cache is detected and regenerated.
    std::fs::remove_file(dir.join("scans/walk_0003.ply")).unwrap();
    assert!(!is_valid_generated(&dir, &GeneratorConfig::demo()));
    ensure_demo_sequence(&dir).unwrap();
    assert!(dir.join("scans/walk_0003.ply").is_file());
}
