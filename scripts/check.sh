#!/usr/bin/env bash
# Mirrors CI, cheapest first: fmt, clippy, the web page, tests. Same target dir as .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/unif-target}"
cargo fmt --all --check
cargo clippy --release --workspace --all-targets -- -D warnings   # with unif-train's default wgpu
cargo clippy --release -p unif-train --no-default-features --all-targets -- -D warnings
cargo clippy --release --target wasm32-unknown-unknown -p unif-web --lib -- -D warnings
scripts/build-web.sh
cargo test --release --workspace
