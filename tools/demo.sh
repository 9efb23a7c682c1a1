#!/usr/bin/env bash
# Renders the bundled default scene (meshes the project generates itself, in
# scenes/meshes/; baked on first use and cached beside them) to
# out/default.png and prints the initialisation, render and memory report;
# then traces a row of rays against one baked asset, as a script would.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "building (a few minutes the first time) ..."
cargo build --release --quiet --bins
# Where cargo put them (CARGO_TARGET_DIR or the configured target folder).
bin="$(cargo metadata --format-version 1 --no-deps | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')/release"
"$bin/lsrender" scenes/default.ron
echo
"$bin/lsbake" scenes/meshes/torus-knot.obj -o out/torus-knot.lsb -q > /dev/null
rays=$(awk 'BEGIN { for (i = -10; i <= 10; i += 4) printf "%g 0.1 6 0 0 -1\n", i / 5 }')
echo "lsrender rays out/torus-knot.lsb: ray (ox oy oz dx dy dz) -> t prim u v"
paste -d'>' <(echo "$rays") <(echo "$rays" | "$bin/lsrender" rays out/torus-knot.lsb) | sed 's/>/  ->  /'
