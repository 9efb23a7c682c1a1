#!/usr/bin/env bash
# Reproduces the experiments: the thesis tables (initialisation time and
# memory, local against global line spaces, bunny and dragon grids m = 1..10),
# run time against image error of the approximate shadows (tables and PNG
# plots, local and global), top-level scaling and dynamic-scene FPS.
#   tools/study.sh [thesis|tradeoff|scaling|dynamic|all] [--quick]
# Writes Markdown tables (and plots) to out/study/; needs ../shared/data.
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
shift || true
cargo bench --bench study -- "$what" "$@"
echo "tables and plots: out/study/"
