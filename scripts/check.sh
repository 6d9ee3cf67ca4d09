#!/usr/bin/env bash
# The checks, cheapest first: fmt, clippy, cargo-deny, the web page, then
# the README's test command. .ci/run calls this after installing what the
# tests need; on a developer machine run it as it is. Same target dir as
# .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.." || exit 1
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/unif-target}"
rustup target add wasm32-unknown-unknown

echo "== cargo fmt --check"
cargo fmt --all --check
echo "== cargo clippy -D warnings"
# The workspace build has unif-train's `wgpu` feature (unif-conformance
# turns it on), so this lints the GPU path.
cargo clippy --release --workspace --all-targets -- -D warnings
# unif-train alone, as `cargo run -p unif-train` builds it (CPU only).
cargo clippy --release -p unif-train --all-targets -- -D warnings
cargo clippy --release --target wasm32-unknown-unknown -p unif-web --lib -- -D warnings
echo "== cargo deny check bans licenses sources (deny.toml; advisories need GitHub)"
if ! command -v cargo-deny >/dev/null 2>&1; then
  cargo install cargo-deny --locked
fi
cargo deny check bans licenses sources
echo "== web page (scripts/build-web.sh: wasm32 build, wasm-bindgen → target/web)"
scripts/build-web.sh
echo "== tests (the README's command)"
cargo test --release --workspace
