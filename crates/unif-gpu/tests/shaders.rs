//! Every WGSL file in `shaders/` parses and validates with naga (with the
//! Rust-side constants prepended where the pipeline prepends them), and the
//! crate embeds each of them.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use wgpu::naga;

#[test]
fn every_shader_validates() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no .wgsl files in {}", dir.display());
    for path in &files {
        let file = std::fs::read_to_string(path).unwrap();
        let name = path.file_name().unwrap().to_str().unwrap();
        let source = if name == "union_sdf.wgsl" {
            assert_eq!(
                unif_gpu::layout::union_sdf_source(),
                unif_gpu::layout::wgsl_prelude() + &file
            );
            unif_gpu::layout::union_sdf_source()
        } else {
            file.clone()
        };
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
        let embedded = unif_gpu::SHADERS
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("{name} is not in unif_gpu::SHADERS"));
        assert_eq!(embedded.1, file, "{name}: embedded copy differs");
    }
    assert_eq!(files.len(), unif_gpu::SHADERS.len());
}

/// The limits reach the shader from Rust: the prelude states the model
/// limits of unif-core, and the file itself defines none of them.
#[test]
fn the_shader_takes_its_limits_from_rust() {
    let prelude = unif_gpu::layout::wgsl_prelude();
    assert!(prelude.contains(&format!(
        "const MAX_GROUPS: u32 = {}u;",
        unif_core::limits::MAX_APS_GROUPS
    )));
    let file = include_str!("../../../shaders/union_sdf.wgsl");
    for name in [
        "MAX_GROUPS",
        "BLOCK",
        "MAX_IN4",
        "MAX_OUT4",
        "TILE_VEC4",
        "SKIPPED",
        "NO_POINT",
    ] {
        assert!(
            prelude.contains(&format!("const {name}:")),
            "{name} not in the prelude"
        );
        assert!(
            !file.contains(&format!("const {name}:")),
            "union_sdf.wgsl defines {name} again"
        );
    }
}
