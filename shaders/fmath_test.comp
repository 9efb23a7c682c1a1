#version 460
// Checks fmath.glsl's ulp corrections: for each input pair (a, b) and each
// offset k in {-1, 0, 1}, the quotient and the square root from estimates k
// ulps off the f64 ones (tests/gpu.rs compares them with the CPU's a / b and
// sqrt(a)).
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
    float q = narrow(double(ab.x) / double(ab.y));
    float s = narrow(sqrt(double(ab.x)));
    for (int k = -1; k <= 1; k++) {
        Results(pc.dst).v[6u * i + uint(k + 1)] = fdiv_from(ab.x, ab.y, off(q, k));
        Results(pc.dst).v[6u * i + 3u + uint(k + 1)] = fsqrt_from(ab.x, off(s, k));
    }
}
