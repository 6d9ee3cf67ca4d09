//! Rewrites a `.unif` model of any readable version in the current version
//! (with its checksum), keeping the weights and metadata:
//! `cargo run --release -p unif-core --example upgrade_model -- in.unif out.unif`.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output] = args.as_slice() else {
        eprintln!("usage: upgrade_model <in.unif> <out.unif>");
        return std::process::ExitCode::from(2);
    };
    let run = || -> Result<(), String> {
        let bytes = std::fs::read(input).map_err(|e| format!("{input}: {e}"))?;
        let d = unif_core::model_file::decode_file(&bytes).map_err(|e| format!("{input}: {e}"))?;
        let out = unif_core::model_file::encode(&d.model, d.metadata);
        let back = unif_core::model_file::decode_file(&out).map_err(|e| format!("re-read: {e}"))?;
        if back.model != d.model {
            return Err("the rewritten model differs from the original".into());
        }
        std::fs::write(output, out).map_err(|e| format!("{output}: {e}"))?;
        eprintln!(
            "{input} (version {}) → {output} (version {})",
            d.version, back.version
        );
        Ok(())
    };
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
