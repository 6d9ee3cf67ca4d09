#!/usr/bin/env bash
# Builds the web demo (crates/unif-web) into a static folder:
#   scripts/build-web.sh [OUT_DIR]        (default: the repository's target/web;
#                                          a relative OUT_DIR is the caller's)
# Then serve it: cargo run --release -p unif-web --bin unif-web-serve
#
# Needs the wasm32-unknown-unknown target (added here through rustup) and
# wasm-bindgen-cli at exactly the version in Cargo.lock (built from
# crates.io here when missing; no prebuilt binaries are downloaded).
set -euo pipefail
# CDPATH unset: with it, cd prints the folder and root would hold two lines.
root=$(CDPATH='' cd -- "$(dirname -- "$0")/.." && pwd)
if [ $# -ge 1 ]; then out=$(realpath -m -- "$1"); else out="$root/target/web"; fi
# The page's files; OUT_DIR must hold nothing else (it is never emptied
# wholesale: only these are replaced).
page_files=(index.html unif_web.js unif_web_bg.wasm snippets)
if [ -e "$out" ]; then
  [ -d "$out" ] || { echo "error: $out is not a folder" >&2; exit 2; }
  shopt -s nullglob dotglob
  for entry in "$out"/*; do
    name=$(basename -- "$entry")
    ours=0
    for f in "${page_files[@]}"; do [ "$name" = "$f" ] && ours=1; done
    [ "$ours" = 1 ] ||
      { echo "error: $out holds '$name', which this script does not make; give the web page an empty or new folder" >&2; exit 2; }
  done
  shopt -u nullglob dotglob
fi
cd "$root"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/unif-target}"

if ! rustup target list --installed 2>/dev/null | grep -x wasm32-unknown-unknown >/dev/null; then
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
for f in "${page_files[@]}"; do rm -rf "${out:?}/$f"; done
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
