#!/usr/bin/env bash
# Mirrors CI, cheapest first: fmt, clippy, the web page, tests. Same target dir as .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.." || exit 1
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/unif-target}"
cargo fmt --all --check
cargo clippy --release --workspace --all-targets -- -D warnings   # with wgpu (via unif-conformance)
cargo clippy --release -p unif-train --all-targets -- -D warnings   # unif-train alone, CPU only
command -v cargo-deny >/dev/null 2>&1 || cargo install cargo-deny --locked
cargo deny check bans licenses sources
rustup target add wasm32-unknown-unknown
cargo clippy --release --target wasm32-unknown-unknown -p unif-web --lib -- -D warnings
scripts/build-web.sh
cargo test --release --workspace
