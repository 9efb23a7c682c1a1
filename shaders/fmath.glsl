// Correctly rounded f32 arithmetic from f64 (shared by the kernels; the
// including kernel sets INF in main before any call). Vulkan does not require
// f64 division or square roots to be correctly rounded, so each first
// estimate is corrected by an ulp where a neighbour is closer; the `_from`
// forms take the estimate, so fmath_test.comp can check the correction with
// estimates an ulp off on devices whose f64 arithmetic is exact.

float INF;

// f64 → f32 with IEEE round-to-nearest overflow (to ±∞ from 2^128 − 2^103).
float narrow(double q) {
    if (abs(q) >= 3.4028235677973366e38lf) {
        return q > 0.0lf ? INF : -INF;
    }
    return float(q);
}

vec3 narrow3(dvec3 v) { return vec3(narrow(v.x), narrow(v.y), narrow(v.z)); }

// a / b (b != 0) from an estimate q within an ulp: q or the neighbour that
// leaves the smallest residual |a - q·b| (exact in f64: the product has 48
// bits and the difference cancels; no quotient of two f32 is a midpoint).
float fdiv_from(float a, float b, float q) {
    if (q == 0.0 || isinf(q) || isnan(q)) return q;
    uint u = floatBitsToUint(q);
    float down = uintBitsToFloat(u - 1u), up = uintBitsToFloat(u + 1u);
    precise double r = abs(double(a) - double(q) * double(b));
    precise double rd = abs(double(a) - double(down) * double(b));
    precise double ru = abs(double(a) - double(up) * double(b));
    if (rd < r) return down;
    if (ru < r && !isinf(up)) return up;
    return q;
}

// a / b, correctly rounded.
float fdiv(float a, float b) {
    if (b == 0.0) {
        if (a == 0.0 || isnan(a)) return uintBitsToFloat(0x7fc00000u);
        bool neg = ((floatBitsToUint(a) ^ floatBitsToUint(b)) >> 31) != 0u;
        return neg ? -INF : INF;
    }
    return fdiv_from(a, b, narrow(double(a) / double(b)));
}

// sqrt(x) from an estimate s within an ulp: moved by an ulp if x lies beyond
// the square of a midpoint to a neighbour (midpoints have 25 bits, their
// squares 50: exact in f64).
float fsqrt_from(float x, float s) {
    if (!(s > 0.0) || isinf(s)) return s;
    uint u = floatBitsToUint(s);
    float down = uintBitsToFloat(u - 1u), up = uintBitsToFloat(u + 1u);
    precise double lo = (double(s) + double(down)) * 0.5lf;
    precise double hi = (double(s) + double(up)) * 0.5lf;
    if (double(x) < lo * lo) return down;
    if (double(x) > hi * hi && !isinf(up)) return up;
    return s;
}

// sqrt(x), correctly rounded.
float fsqrt(float x) { return fsqrt_from(x, narrow(sqrt(double(x)))); }
