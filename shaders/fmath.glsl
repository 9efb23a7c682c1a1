// Correctly rounded f32 arithmetic from f64 (shared by the kernels; the
// including kernel sets INF in main before any call). Vulkan promises f64
// instructions no more than single precision's accuracy, so each f64 result,
// rounded to f32, may be a few ulps off: it is moved an ulp at a time while a
// neighbour is closer (at most MAX_STEPS times, enough for an estimate 3 ulps
// off). The `_from` forms take the estimate, so fmath_test.comp can check the
// correction with estimates made wrong on purpose on devices whose f64 is
// exact.

const int MAX_STEPS = 4;

float INF;

// f64 → f32 with IEEE round-to-nearest overflow (to ±∞ from 2^128 − 2^103).
float narrow(double q) {
    if (abs(q) >= 3.4028235677973366e38lf) {
        return q > 0.0lf ? INF : -INF;
    }
    return float(q);
}

vec3 narrow3(dvec3 v) { return vec3(narrow(v.x), narrow(v.y), narrow(v.z)); }

// a / b (b != 0) from an estimate q: the f32 with the smallest residual
// |a - q·b| (exact in f64 near the quotient: the product has 48 bits and the
// difference cancels; no quotient of two f32 is a midpoint, so there are no
// ties). The residual shrinks towards the quotient, so walking to the closer
// neighbour ends there.
float fdiv_from(float a, float b, float q) {
    for (int i = 0; i < MAX_STEPS; i++) {
        if (q == 0.0 || isinf(q) || isnan(q)) return q;
        uint u = floatBitsToUint(q);
        float down = uintBitsToFloat(u - 1u), up = uintBitsToFloat(u + 1u);
        precise double r = abs(double(a) - double(q) * double(b));
        precise double rd = abs(double(a) - double(down) * double(b));
        precise double ru = abs(double(a) - double(up) * double(b));
        if (rd < r) {
            q = down;
        } else if (ru < r && !isinf(up)) {
            q = up;
        } else {
            return q;
        }
    }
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

// sqrt(x) from an estimate s: moved an ulp while x lies beyond the square of
// the midpoint to a neighbour (midpoints have 25 bits, their squares 50:
// exact in f64).
float fsqrt_from(float x, float s) {
    for (int i = 0; i < MAX_STEPS; i++) {
        if (!(s > 0.0) || isinf(s)) return s;
        uint u = floatBitsToUint(s);
        float down = uintBitsToFloat(u - 1u), up = uintBitsToFloat(u + 1u);
        precise double lo = (double(s) + double(down)) * 0.5lf;
        precise double hi = (double(s) + double(up)) * 0.5lf;
        if (double(x) < lo * lo) {
            s = down;
        } else if (double(x) > hi * hi && !isinf(up)) {
            s = up;
        } else {
            return s;
        }
    }
    return s;
}

// sqrt(x), correctly rounded.
float fsqrt(float x) { return fsqrt_from(x, narrow(sqrt(double(x)))); }
