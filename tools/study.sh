#!/usr/bin/env bash
# Reproduces the experiments: the thesis tables (initialisation time and
# memory, local against global line spaces, bunny and dragon grids m = 1..10),
# run time against image error of the approximate shadows (tables and PNG
# plots, local and global), top-level scaling and dynamic-scene FPS.
#   tools/study.sh [thesis|tradeoff|scaling|dynamic|all]... [--quick]
# Writes Markdown tables (and plots) to out/study/; needs ../shared/data.
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: tools/study.sh [thesis|tradeoff|scaling|dynamic|all]... [--quick]"
what=()
quick=()
for a in "$@"; do
    case $a in
        thesis | tradeoff | scaling | dynamic | all) what+=("$a") ;;
        --quick) quick=(--quick) ;;
        -h | --help) echo "$usage"; exit 0 ;;
        *) echo "tools/study.sh: unknown argument '$a'" >&2; echo "$usage" >&2; exit 2 ;;
    esac
done
[ ${#what[@]} -gt 0 ] || what=(all)
cargo bench --bench study -- "${what[@]}" "${quick[@]}"
echo "tables and plots: out/study/"
