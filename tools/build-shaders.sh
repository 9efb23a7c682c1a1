#!/usr/bin/env bash
# Regenerates shaders/layout.glsl from the Rust records and rebuilds every
# shaders/*.spv with glslc (Debian: glslc). Commit the results.
set -euo pipefail
cd "$(dirname "$0")/.."
LINESPACE_BLESS=1 cargo test --release --test gpu_shaders -- --test-threads=1
