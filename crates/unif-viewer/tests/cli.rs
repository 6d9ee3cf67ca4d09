//! The `unif-viewer` command line without a window: `--help` prints the
//! usage and exits 0; a bad option is one line on stderr naming the flag,
//! exit status 2, before anything opens.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn viewer(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unif-viewer"))
        .args(args)
        .env_remove("UNIF_VIEWER_SCREENSHOT")
        .env_remove("UNIF_VIEWER_POSE_BENCH")
        .output()
        .expect("running unif-viewer")
}

#[test]
fn help_prints_the_usage() {
    for flag in ["--help", "-h"] {
        let out = viewer(&[flag]);
        assert!(out.status.success(), "{flag}: {out:?}");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.starts_with("Usage: unif-viewer"), "{text}");
        for word in ["--motion", "--size", "--res", "--refine", "pans", "Home"] {
            assert!(text.contains(word), "--help does not mention {word}");
        }
        assert!(
            out.stderr.is_empty(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn bad_options_are_one_line_naming_the_flag() {
    for (args, flag) in [
        (&["--size", "0x0"][..], "--size 0x0"),
        (&["--size", "1280xinf"][..], "--size 1280xinf"),
        (&["--size", "NaNx720"][..], "--size NaNx720"),
        (&["--size", "100000x720"][..], "--size 100000x720"),
        (&["--size"][..], "--size"),
        (&["--res", "12"][..], "--res 12"),
        (&["--frobnicate"][..], "--frobnicate"),
    ] {
        let out = viewer(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: not one line: {err}");
        assert!(
            lines[0].starts_with("unif-viewer: ") && lines[0].contains(flag),
            "{args:?}: {err}"
        );
        assert_eq!(
            lines[0].matches(flag).count(),
            1,
            "{args:?}: said more than once: {err}"
        );
        assert!(out.stdout.is_empty());
    }
}
