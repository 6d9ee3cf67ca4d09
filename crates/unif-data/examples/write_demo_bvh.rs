//! Writes the project's demo BVH to `assets/walk.bvh` (or the path given):
//! `cargo run --release -p unif-data --example write_demo_bvh`.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

fn main() -> std::process::ExitCode {
    let path = std::env::args().nth(1).unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/walk.bvh").to_string()
    });
    match std::fs::write(&path, unif_data::bvh_writer::demo_walk_bvh()) {
        Ok(()) => {
            eprintln!("wrote {path}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {path}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
