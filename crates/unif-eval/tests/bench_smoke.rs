//! The benchmark's code path end to end at a seconds-long budget: data
//! generation, training every listed variant, evaluation of both splits,
//! and the Table-1 markdown and JSON with the right columns.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use unif_eval::bench::{BenchBudget, BenchReport, Variant, run_benchmark};

#[test]
fn tiny_benchmark_writes_the_table_and_json() {
    let out = std::env::temp_dir().join(format!("unif-eval-bench-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let budget = BenchBudget::tiny();
    let report = run_benchmark(&budget, &out.join("work"), &out, |l| eprintln!("{l}")).unwrap();
    assert_eq!(
        report.entries.len(),
        budget.subjects.len() * budget.variants.len()
    );
    for e in &report.entries {
        assert!(e.extrapolation.summary.frames >= 1 && e.interpolation.summary.frames >= 1);
        assert!(e.final_loss.is_finite());
        for m in [&e.extrapolation.summary, &e.interpolation.summary] {
            assert_eq!(m.tau_mm, 10.0);
            assert!(m.f1_pct >= 0.0 && m.f1_pct <= 100.0, "{m:?}");
            assert!(!m.chamfer_mm.is_nan());
        }
        // Synthetic data has ground-truth meshes: IoU and NC are reported.
        assert!(e.extrapolation.frames[0].iou.is_some());
        assert!(e.extrapolation.frames[0].normal_consistency.is_some());
    }
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains("### extrapolation") && table.contains("### interpolation"));
    let header = table
        .lines()
        .find(|l| l.starts_with("| method |"))
        .expect("a header row");
    assert!(header.contains("CD | F1 | p2s | recall |"), "{header}");
    for v in &budget.variants {
        assert_eq!(table.matches(v.label()).count(), 2, "{table}");
    }
    assert!(table.contains("τ = 10 mm"));
    assert!(out.join("work/data").is_dir() && out.join("work/runs").is_dir());
    let json: BenchReport =
        serde_json::from_str(&std::fs::read_to_string(out.join("benchmark.json")).unwrap())
            .unwrap();
    assert_eq!(json.entries.len(), report.entries.len());
    assert!(json.entries.iter().any(|e| e.variant == Variant::NasaLike));
    let _ = std::fs::remove_dir_all(&out);
}
