#version 460
// Self-test for the Vulkan context: reads u32s through one buffer device
// address and writes 2*x+1 through another, starting at `base`.
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x = 64) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Src {
    uint v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer Dst {
    uint v[];
};

layout(push_constant) uniform Push {
    uint64_t src;
    uint64_t dst;
    uint base;
    uint count;
} pc;

void main() {
    uint i = pc.base + gl_GlobalInvocationID.x;
    if (i >= pc.count) {
        return;
    }
    Dst(pc.dst).v[i] = 2u * Src(pc.src).v[i] + 1u;
}
