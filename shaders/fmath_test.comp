#version 460
// Checks fmath.glsl: for each operand pair (a, b), the quotient a / b and the
// root sqrt(|a|) from estimates k ulps off the f64 ones (k = -3..3), then
// from the kernel's own fdiv and fsqrt (tests/gpu.rs compares all sixteen
// with the CPU's correctly rounded results).
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_GOOGLE_include_directive : require

#include "fmath.glsl"

layout(local_size_x = 64) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Pairs {
    vec2 v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer Results {
    float v[];
};

layout(push_constant) uniform Push {
    uint64_t src;
    uint64_t dst;
    uint count;
} pc;

float off(float x, int k) { return uintBitsToFloat(uint(int(floatBitsToUint(x)) + k)); }

void main() {
    INF = uintBitsToFloat(0x7f800000u);
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) {
        return;
    }
    vec2 ab = Pairs(pc.src).v[i];
    float x = abs(ab.x);
    float q = narrow(double(ab.x) / double(ab.y));
    float s = narrow(sqrt(double(x)));
    uint o = 16u * i;
    for (int k = -3; k <= 3; k++) {
        Results(pc.dst).v[o + uint(k + 3)] = fdiv_from(ab.x, ab.y, off(q, k));
        Results(pc.dst).v[o + 8u + uint(k + 3)] = fsqrt_from(x, off(s, k));
    }
    Results(pc.dst).v[o + 7u] = fdiv(ab.x, ab.y);
    Results(pc.dst).v[o + 15u] = fsqrt(x);
}
