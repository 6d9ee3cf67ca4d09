#!/usr/bin/env bash
# Builds the web demo (crates/unif-web) into a static folder:
#   scripts/build-web.sh [OUT_DIR]        (default: target/web)
# Then serve it: cargo run --release -p unif-web --bin unif-web-serve
#
# Needs the wasm32-unknown-unknown target (added here through rustup) and
# wasm-bindgen-cli at exactly the version in Cargo.lock (built from
# crates.io here when missing; no prebuilt binaries are downloaded).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/web}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/unif-target}"

if ! rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown; then
  echo "== rustup target add wasm32-unknown-unknown"
  rustup target add wasm32-unknown-unknown
fi

version="$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)"
if [ -z "$version" ]; then
  echo "error: Cargo.lock has no wasm-bindgen entry" >&2
  exit 1
fi
if ! command -v wasm-bindgen >/dev/null 2>&1 || [ "$(wasm-bindgen --version | awk '{print $2}')" != "$version" ]; then
  echo "== cargo install wasm-bindgen-cli $version (the lock file's wasm-bindgen)"
  cargo install wasm-bindgen-cli --version "$version"
fi

# WebAssembly SIMD (every current browser has it) makes the CPU path's
# evaluator about 1.7x faster.
export CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUSTFLAGS="${CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUSTFLAGS:--C target-feature=+simd128}"
echo "== cargo build --profile web --target wasm32-unknown-unknown -p unif-web ($CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUSTFLAGS)"
cargo build --profile web --target wasm32-unknown-unknown -p unif-web --lib

echo "== wasm-bindgen --target web → $out"
rm -rf "$out"
mkdir -p "$out"
# Without the name and producers sections the .wasm is ~1 MB smaller;
# panics still print their message (console_error_panic_hook).
wasm-bindgen --target web --no-typescript --remove-name-section --remove-producers-section \
  --out-dir "$out" \
  "$CARGO_TARGET_DIR/wasm32-unknown-unknown/web/unif_web.wasm"
cp crates/unif-web/static/index.html "$out/"

echo "== page size"
total=0
for f in "$out"/*; do
  size=$(stat -c %s "$f")
  total=$((total + size))
  printf '%10d  %s\n' "$size" "$(basename "$f")"
done
printf '%10d  total bytes (%s MiB)\n' "$total" "$(awk -v b="$total" 'BEGIN { printf "%.2f", b / 1048576 }')"
