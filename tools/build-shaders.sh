#!/usr/bin/env bash
# Regenerates shaders/layout.glsl from the Rust records and rebuilds every
# shaders/*.spv with glslc (Debian: glslc). Commit the results.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v glslc > /dev/null; then
    echo "tools/build-shaders.sh: glslc not found (Debian: apt-get install glslc); nothing changed" >&2
    exit 1
fi
LINESPACE_BLESS=1 cargo test --release --test gpu_shaders -- --test-threads=1
