#!/usr/bin/env bash
# One prepared check for a machine with a real GPU: build, the GPU == CPU
# tests on that GPU, and the CPU-beside-GPU table of the benchmark scenes at
# full HD. Set CARGO_NET_OFFLINE=true where the registries are unreachable
# (the build then needs a filled cargo cache or a carried target folder).
# WIDTH, HEIGHT and REPEAT override the table's frame size and repeats.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v vulkaninfo >/dev/null; then
    vulkaninfo --summary 2>/dev/null | sed -n '/^Devices:/,$p' | grep -E "deviceName|deviceType|apiVersion|driverInfo" || true
fi
# The layer is found as the loader finds it: its manifest in a system
# folder or in VK_LAYER_PATH / VK_ADD_LAYER_PATH (an SDK's setup sets these).
has_validation() {
    local IFS=: dir
    for dir in ${VK_LAYER_PATH:-} ${VK_ADD_LAYER_PATH:-} /usr/local/share/vulkan/explicit_layer.d \
        /usr/share/vulkan/explicit_layer.d /etc/vulkan/explicit_layer.d; do
        [ -n "$dir" ] && ls "$dir"/*alidation*.json >/dev/null 2>&1 && return 0
    done
    return 1
}
if ! has_validation; then
    echo "the Khronos validation layer is not installed: the GPU tests run without it"
    export LINESPACE_VK_VALIDATION=0
fi
# CI=true: a missing driver or device fails instead of skipping.
export CI=true
# The tests must run on a GPU, not on a CPU driver (LINESPACE_VK_DEVICE picks
# one): asked of lsrender alone, before the tests and benches are built.
cargo run --release --quiet --bin lsrender -- scenes/default.ron --backend vulkan \
    --width 64 --height 48 --no-output -q --stats-json target/gpu-check.json
if grep -q '"device_type": "cpu"' target/gpu-check.json; then
    echo "the Vulkan device is a CPU driver; set LINESPACE_VK_DEVICE to a GPU's name" >&2
    exit 1
fi
cargo build --release --tests --benches
cargo test --release --lib gpu::vk
cargo test --release --test gpu --test cli
cargo bench --bench backends -- --width "${WIDTH:-1920}" --height "${HEIGHT:-1080}" --repeat "${REPEAT:-5}"
