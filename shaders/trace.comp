// The GPU backend's one kernel: the CPU's exact traversal (src/trace.rs,
// src/tlas.rs, src/render/world.rs, src/render/mod.rs) ported operation for
// operation, so that both backends give the same hits from the same bytes.
// Two differences: the CPU cuts an exact walk to the mesh's (widened)
// bounds, and walks an exact any hit that leaves the root from inside from
// the root's exit back; this kernel walks the root's whole chord forwards.
// The answer is the same (no triangle reaches outside the bounds, and the
// triangle tests are the same), only the work differs.
//
// Parity rules: every float expression whose rounding matters is `precise`
// (no fused multiply-add the CPU does not do); divisions and square roots,
// which Vulkan does not require to be correctly rounded, are done in double
// precision, rounded once and corrected an ulp at a time from an exact
// residual (fmath.glsl), so they are correctly rounded with the f64 accuracy
// Vulkan promises (single precision's, a few f32 ulps). Only
// multiplication, addition and comparisons are left in float, which Vulkan
// rounds as IEEE.
//
// Buffers are reached through device addresses (no descriptor sets); the
// records come from layout.glsl, generated from the Rust definitions.
#version 460
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_GOOGLE_include_directive : require

#include "layout.glsl"

layout(local_size_x = GROUP, local_size_y = GROUP, local_size_z = 1) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer OccList { OccWord o[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer TriList { Triangle t[]; };
layout(buffer_reference, std430, buffer_reference_align = 8) readonly buffer AssetList { AssetRecord a[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer PlacedList { Placed p[]; };
layout(buffer_reference, std430, buffer_reference_align = 8) readonly buffer Doubles { double d[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer InstanceList { InstanceRecord i[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer TlasList { TlasNode n[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Floats { float f[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer LightList { LightRecord l[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer RayList { RayRecord r[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer HitOut { HitRecord h[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer FloatOut { float f[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer WordOut { uint w[]; };
layout(buffer_reference, std430, buffer_reference_align = 8) readonly buffer ParamsRef { Params p; };

layout(push_constant, std430) uniform PushBlock { Push push; };

Params P;
const float FLT_MAX = 3.40282347e38;

// ---- Arithmetic the CPU does with correct rounding: fmath.glsl -------------

#include "fmath.glsl"

bool sign_bit(float x) { return (floatBitsToUint(x) >> 31) != 0u; }

vec3 recip3(vec3 v) { return vec3(fdiv(1.0, v.x), fdiv(1.0, v.y), fdiv(1.0, v.z)); }

// a + b·c, rounded twice as on the CPU (no fused multiply-add). Loops call
// this rather than declaring `precise` variables, which glslang's precise
// propagation handles in exponential time inside large loops.
float madd(float a, float b, float c) {
    precise float r = a + b * c;
    return r;
}

// a + b, one rounding, never reassociated (as madd, for loops).
float addp(float a, float b) {
    precise float r = a + b;
    return r;
}

float max3(vec3 v) { return max(v.x, max(v.y, v.z)); }
float min3(vec3 v) { return min(v.x, min(v.y, v.z)); }
double max3d(dvec3 v) { return max(v.x, max(v.y, v.z)); }

float dot3(vec3 a, vec3 b) {
    precise float d = a.x * b.x + a.y * b.y + a.z * b.z;
    return d;
}

vec3 cross3(vec3 a, vec3 b) {
    precise vec3 c = vec3(a.y * b.z - b.y * a.z, a.z * b.x - b.z * a.x, a.x * b.y - b.x * a.y);
    return c;
}

// glam's normalize_or_zero.
vec3 normalize_or_zero(vec3 v) {
    float rcp = fdiv(1.0, fsqrt(dot3(v, v)));
    if (!isinf(rcp) && !isnan(rcp) && rcp > 0.0) {
        precise vec3 r = v * rcp;
        return r;
    }
    return vec3(0.0);
}

// ---- The watertight triangle test (src/geom.rs) -----------------------------

int exponent(float m) {
    uint b = floatBitsToUint(m);
    int e = int((b >> 23) & 0xffu);
    if (e == 0) return findMSB(b & 0x7fffffu) - 149;
    return e - 127;
}

float pow2f(int e) { return uintBitsToFloat(uint(e + 127) << 23); }
double pow2d(int e) { return packDouble2x32(uvec2(0u, uint(1023 + e) << 20)); }

struct Prep {
    vec3 o;
    vec3 d;
    int e; // t_scale = 2^-e
    int kx, ky, kz;
    float sx, sy, sz;
};

Prep prepare(vec3 origin, vec3 dir) {
    Prep p;
    float m = max3(abs(dir));
    int e = exponent(m);
    int h = (-e) / 2;
    // precise: two exact scalings, in this order (reassociated, the
    // product of the factors could overflow).
    precise vec3 d = dir * pow2f(clamp(h, -126, 127)) * pow2f(clamp(-e - h, -126, 127));
    p.d = d;
    p.o = origin;
    p.e = e;
    vec3 a = abs(p.d);
    int kz = (a.x >= a.y && a.x >= a.z) ? 0 : (a.y >= a.z ? 1 : 2);
    int kx = (kz + 1) % 3;
    int ky = (kx + 1) % 3;
    if (p.d[kz] < 0.0) {
        int t = kx;
        kx = ky;
        ky = t;
    }
    p.kx = kx;
    p.ky = ky;
    p.kz = kz;
    p.sx = fdiv(p.d[kx], p.d[kz]);
    p.sy = fdiv(p.d[ky], p.d[kz]);
    p.sz = fdiv(1.0, p.d[kz]);
    return p;
}

float to_internal_t(Prep p, float t) { return narrow(double(t) * pow2d(p.e)); }
float to_user_t(Prep p, float t) { return narrow(double(t) * pow2d(-p.e)); }

float vtx(TriList tl, uint prim, uint i, int k) { return tl.t[prim].v[3u * i + uint(k)]; }

bool intersect(Prep p, TriList tris, uint prim, float tmin, float tmax,
               out float t, out float bu, out float bv) {
    vec3 o = p.o;
    float ox = o[p.kx], oy = o[p.ky], oz = o[p.kz];
    precise vec3 A = vec3(vtx(tris, prim, 0u, p.kx) - ox, vtx(tris, prim, 0u, p.ky) - oy, vtx(tris, prim, 0u, p.kz) - oz);
    precise vec3 B = vec3(vtx(tris, prim, 1u, p.kx) - ox, vtx(tris, prim, 1u, p.ky) - oy, vtx(tris, prim, 1u, p.kz) - oz);
    precise vec3 C = vec3(vtx(tris, prim, 2u, p.kx) - ox, vtx(tris, prim, 2u, p.ky) - oy, vtx(tris, prim, 2u, p.kz) - oz);
    precise float ax = A.x - p.sx * A.z;
    precise float ay = A.y - p.sy * A.z;
    precise float bx = B.x - p.sx * B.z;
    precise float by = B.y - p.sy * B.z;
    precise float cx = C.x - p.sx * C.z;
    precise float cy = C.y - p.sy * C.z;
    precise float u = cx * by - cy * bx;
    precise float vv = ax * cy - ay * cx;
    precise float w = bx * ay - by * ax;
    if (u == 0.0 || vv == 0.0 || w == 0.0) {
        precise double ud = double(cx) * double(by) - double(cy) * double(bx);
        precise double vd = double(ax) * double(cy) - double(ay) * double(cx);
        precise double wd2 = double(bx) * double(ay) - double(by) * double(ax);
        u = narrow(ud);
        vv = narrow(vd);
        w = narrow(wd2);
    }
    if ((u < 0.0 || vv < 0.0 || w < 0.0) && (u > 0.0 || vv > 0.0 || w > 0.0)) return false;
    precise float det = u + vv + w;
    if (det == 0.0) return false;
    precise float tt = u * (p.sz * A.z) + vv * (p.sz * B.z) + w * (p.sz * C.z);
    float inv = fdiv(1.0, det);
    precise float tv = tt * inv;
    if (!(tv >= tmin && tv <= tmax)) return false;
    t = tv;
    precise float u2 = vv * inv;
    precise float v2 = w * inv;
    bu = u2;
    bv = v2;
    return true;
}

// ---- Line-space lookups (src/linespace.rs) -----------------------------------

int cell_coord(uint n, float x, float margin) {
    if (!(x >= 0.0) || !(x < float(n))) return -1;
    uint i = uint(x);
    precise float f = x - float(i);
    precise float hi = 1.0 - margin;
    return (f >= margin && f <= hi) ? int(i) : -1;
}

uint pair_index(int fa, int fb) {
    int a = min(fa, fb), b = max(fa, fb);
    return uint(a * (11 - a) / 2 + (b - a - 1));
}

uint shaft_index(uint n, int fa, int pa, int fb, int pb) {
    uint n2 = n * n;
    if (fa >= fb) {
        int t = pa;
        pa = pb;
        pb = t;
    }
    return (pair_index(fa, fb) * n2 + uint(pa)) * n2 + uint(pb);
}

bool bit_at(Words wd, uint first, uint i) { return ((wd.w[first + (i >> 5)] >> (i & 31u)) & 1u) != 0u; }

// ---- The tree walk (src/trace.rs) --------------------------------------------

struct Frame {
    uint node;
    vec3 base;
    ivec3 idx;
    vec3 next;
    float t_cur;
    float t_end;
};

Frame stack_[MAX_DEPTH];
vec3 w_scale[MAX_DEPTH];
vec3 w_inv[MAX_DEPTH];
float w_margin[MAX_DEPTH];
bvec3 w_pos;
uint mail[MAILBOX];
uint mail_next;

// Early answers of an approximate shadow walk (see trace::Early).
struct Early {
    uint level;
    float t;
    uint64_t root_solid;
};

int patch_of(uint n, int a, vec3 base, float t, float m, uint level) {
    int ua = (a + 1) % 3, va = (a + 2) % 3;
    precise float cu = (t - base[ua]) * w_inv[level][ua];
    precise float cv = (t - base[va]) * w_inv[level][va];
    int i = cell_coord(n, cu, m);
    if (i < 0) return -1;
    int j = cell_coord(n, cv, m);
    if (j < 0) return -1;
    return i + int(n) * j;
}

// The shaft holding the chord, or -1 when a lookup is too close to a border.
int shaft_at(AssetRecord A, uint level, vec3 base, float t_near, int a_in, float t_far, int a_out) {
    float m = w_margin[level];
    int pa = patch_of(A.n, a_in, base, t_near, m, level);
    if (pa < 0) return -1;
    int pb = patch_of(A.n, a_out, base, t_far, m, level);
    if (pb < 0) return -1;
    int fa = 2 * a_in + (w_pos[a_in] ? 0 : 1);
    int fb = 2 * a_out + (w_pos[a_out] ? 1 : 0);
    return int(shaft_index(A.n, fa, pa, fb, pb));
}

Frame make_frame(uint level, uint node, vec3 base, float t_start, float t_end, uint n) {
    Frame f;
    f.node = node;
    f.base = base;
    float last = float(n - 1u);
    for (int k = 0; k < 3; k++) {
        precise float x = (t_start - base[k]) * w_inv[level][k];
        f.idx[k] = x >= 0.0 ? int(min(x, last)) : 0;
        precise float nx = base[k] + float(f.idx[k] + (w_pos[k] ? 1 : 0)) * w_scale[level][k];
        f.next[k] = nx;
    }
    f.t_cur = t_start;
    f.t_end = t_end;
    return f;
}

bool slab(dvec3 o, dvec3 d, dvec3 lo, dvec3 hi, out double entry) {
    entry = 0.0lf;
    double exit_ = double(INF);
    for (int k = 0; k < 3; k++) {
        if (d[k] == 0.0lf) {
            if (o[k] < lo[k] || o[k] > hi[k]) return false;
        } else {
            double a = (lo[k] - o[k]) / d[k];
            double b = (hi[k] - o[k]) / d[k];
            entry = max(entry, min(a, b));
            exit_ = min(exit_, max(a, b));
        }
    }
    precise double bound = exit_ * (1.0lf + 1e-9lf) + 1e-300lf;
    return entry <= bound;
}

// trace::rebase: the origin moved exactly to a few root sizes before the box.
bool rebase(vec3 origin, vec3 dir, vec3 root_min, float root_size, out vec3 o_out, out double t_out) {
    dvec3 d = dvec3(dir), lo = dvec3(root_min);
    double size = double(root_size);
    dvec3 hi = lo + size;
    dvec3 o = dvec3(origin);
    double t_total = 0.0lf;
    precise double margin = 2.0lf * size / max3d(abs(d));
    for (int it = 0; it < 8; it++) {
        double entry;
        if (!slab(o, d, lo, hi, entry)) return false;
        precise double t = entry - max(margin, entry / 1048576.0lf);
        if (t <= 0.0lf) break;
        uvec2 b = unpackDouble2x32(t);
        b.x &= ~0xffffffu;
        double tr = packDouble2x32(b);
        precise dvec3 o2 = o + d * tr;
        o = o2;
        t_total += tr;
        if (entry <= margin * 1048576.0lf) break;
    }
    o_out = narrow3(o);
    t_out = t_total;
    return true;
}

// Tests a leaf's triangles (closest; ties: lowest index); true ends an any-hit walk.
bool leaf(AssetRecord A, uint lf, Prep p, float tmin, float tmax, bool any,
          inout bool have, inout float bt, inout uint bprim, inout float bu, inout float bv) {
    Words offsets = Words(A.leaf_offsets), refs = Words(A.leaf_tris);
    TriList tris = TriList(A.triangles);
    uint a = offsets.w[lf], b = offsets.w[lf + 1u];
    for (uint k = a; k < b; k++) {
        uint prim = refs.w[k];
        bool seen = false;
        for (uint m = 0u; m < MAILBOX; m++) {
            if (mail[m] == prim) seen = true;
        }
        if (seen) continue;
        mail[mail_next & (MAILBOX - 1u)] = prim;
        mail_next++;
        float tm = have ? bt : tmax;
        float t, u, v;
        if (intersect(p, tris, prim, tmin, tm, t, u, v)) {
            if (any) {
                have = true;
                bt = t;
                bprim = prim;
                return true;
            }
            if (!have || t < bt || (t == bt && prim < bprim)) {
                have = true;
                bt = t;
                bprim = prim;
                bu = u;
                bv = v;
            }
        }
    }
    return false;
}

// The tree walk over one asset; `tmin`, `tmax` and the result in the prepared
// ray's internal units. An early answer is a hit with prim NO_HIT.
bool walk(AssetRecord A, Prep p, float tmin, float tmax, bool any, Early early,
          out float bt, out uint bprim, out float bu, out float bv) {
    bool have = false;
    bt = INF;
    bprim = NO_HIT;
    bu = 0.0;
    bv = 0.0;
    Words children = Words(A.children), shafts = Words(A.shafts);
    OccList occupancy = OccList(A.occupancy);
    uint n = A.n;
    float nf = float(n);
    vec3 dir = p.d;
    for (int k = 0; k < 3; k++) {
        if (abs(dir[k]) < TINY) dir[k] = sign_bit(dir[k]) ? -TINY : TINY;
    }
    vec3 inv = recip3(dir);
    w_pos = greaterThan(dir, vec3(0.0));
    ivec3 step_ = ivec3(w_pos.x ? 1 : -1, w_pos.y ? 1 : -1, w_pos.z ? 1 : -1);
    vec3 root_min = vec3(A.root_min[0], A.root_min[1], A.root_min[2]);
    float rs = A.root_size;
    float cell0 = fdiv(rs, nf);
    vec3 origin = p.o;
    float t_shift = 0.0;
    precise vec3 center = root_min + vec3(rs * 0.5);
    if (max3(abs(origin - center)) > 4.0 * rs) {
        vec3 o2;
        double ts;
        if (!rebase(p.o, p.d, root_min, rs, o2, ts)) return false;
        origin = o2;
        t_shift = float(ts);
    }
    precise vec3 lo = (root_min - origin) * inv;
    precise vec3 hi = (root_min + vec3(rs) - origin) * inv;
    float t_near0 = max3(min(lo, hi)), t_far0 = min3(max(lo, hi));
    if (!(t_near0 <= t_far0)) return false;
    vec3 cells_per_t = vec3(fdiv(dir.x, cell0), fdiv(dir.y, cell0), fdiv(dir.z, cell0));
    float div = 1.0;
    for (uint l = 0u; l < A.depth; l++) {
        for (int k = 0; k < 3; k++) {
            w_scale[l][k] = fdiv(cell0 * inv[k], div);
            w_inv[l][k] = cells_per_t[k] * div;
        }
        w_margin[l] = PATCH_SHRINK + fdiv(LOOKUP_ERROR * rs * div, cell0);
        div *= nf;
    }
    precise vec3 base0 = (root_min - origin) * inv;
    float t_near = -INF, t_far = INF;
    int a_in = 0, a_out = 0;
    for (int k = 0; k < 3; k++) {
        precise float far_k = base0[k] + nf * w_scale[0][k];
        float l = w_pos[k] ? base0[k] : far_k;
        float h = w_pos[k] ? far_k : base0[k];
        if (l > t_near) {
            t_near = l;
            a_in = k;
        }
        if (h < t_far) {
            t_far = h;
            a_out = k;
        }
    }
    precise float slack = (abs(t_shift) + max(abs(t_far), abs(t_near))) * T_SLACK;
    precise float tmin_s = tmin - t_shift;
    precise float tmax_s = tmax - t_shift;
    precise float t_start = max(t_near, tmin_s - slack);
    precise float t_end = min(t_far, tmax_s + slack);
    if (!(t_start <= t_end)) return false;
    int root = shaft_at(A, 0u, base0, t_near, a_in, t_far, a_out);
    if (root >= 0 && !bit_at(shafts, 0u, uint(root))) return false;
    precise float t_start_user = t_start + t_shift;
    if (t_start_user >= early.t
        && (early.level == 0u
            || (early.root_solid != 0ul && root >= 0 && bit_at(Words(early.root_solid), 0u, uint(root))))) {
        bt = t_start_user;
        return true;
    }
    precise float stop_t = early.t - t_shift;
    // Segments starting inside the root skip the lookups of the children
    // that hold their start: "filled" is always a correct answer, and no
    // early answer can come from below the root here (see the CPU's walk).
    bool skip_start = early.level >= A.depth && t_start > t_near;
    stack_[0] = make_frame(0u, 0u, base0, t_start, t_end, n);
    uint sp = 0u;
    float best_t = INF;
    for (uint m = 0u; m < MAILBOX; m++) mail[m] = NO_HIT;
    mail_next = 0u;
    int nn = int(n);
    for (;;) {
        if (addp(best_t, slack) < stack_[sp].t_cur) return have;
        vec3 tn = stack_[sp].next;
        int axis = tn.x < tn.y ? (tn.x < tn.z ? 0 : 2) : (tn.y < tn.z ? 1 : 2);
        float t_exit = tn[axis];
        ivec3 idx = stack_[sp].idx;
        float t_in = stack_[sp].t_cur;
        uint node = stack_[sp].node;
        float f_end = stack_[sp].t_end;
        vec3 sc = w_scale[sp];
        int ni = stack_[sp].idx[axis] + step_[axis];
        stack_[sp].idx[axis] = ni;
        stack_[sp].next[axis] = madd(stack_[sp].base[axis], float(ni + (w_pos[axis] ? 1 : 0)), sc[axis]);
        stack_[sp].t_cur = t_exit;
        bool left = uint(ni) >= n;
        if (left && addp(t_exit, slack) < f_end) {
            // As on the CPU: this node's boundary, rounded apart from its
            // parent's, is crossed before the parent's cell ends (along an
            // axis the direction barely moves on); the ray runs along the
            // boundary, so it stays in this boundary cell until then.
            stack_[sp].idx[axis] = ni - step_[axis];
            stack_[sp].next[axis] = INF;
            left = false;
        }
        bool exhausted = left || t_exit > f_end;
        uint lin = uint(idx.x + nn * (idx.y + nn * idx.z));
        OccWord word = occupancy.o[node * A.occupancy_words + (lin >> 5)];
        uint bits = word.bits;
        uint b = 1u << (lin & 31u);
        bool pushed = false;
        if ((bits & b) != 0u) {
            uint child = children.w[node] + word.rank + uint(bitCount(bits & (b - 1u)));
            if (sp + 1u == A.depth) {
                if (leaf(A, child, p, tmin, tmax, any, have, bt, bprim, bu, bv)) return true;
                if (have) best_t = addp(bt, -t_shift);
            } else {
                vec3 base = stack_[sp].base;
                vec3 cbase = vec3(madd(base.x, float(idx.x), sc.x), madd(base.y, float(idx.y), sc.y),
                                  madd(base.z, float(idx.z), sc.z));
                float c_near = -INF;
                int c_in = 0;
                for (int k = 0; k < 3; k++) {
                    float e = w_pos[k] ? cbase[k] : addp(cbase[k], sc[k]);
                    if (e > c_near) {
                        c_near = e;
                        c_in = k;
                    }
                }
                bool filled = skip_start && t_in == t_start;
                if (!filled) {
                    int s = shaft_at(A, sp + 1u, cbase, c_near, c_in, t_exit, axis);
                    filled = s < 0 || bit_at(shafts, child * A.shaft_words, uint(s));
                }
                if (filled) {
                    if (sp + 1u >= early.level && t_in >= stop_t) {
                        bt = t_in + t_shift;
                        bprim = NO_HIT;
                        return true;
                    }
                    sp += 1u;
                    stack_[sp] = make_frame(sp, child, cbase, t_in, min(t_exit, f_end), n);
                    pushed = true;
                }
            }
        }
        if (!pushed && exhausted) {
            for (;;) {
                if (sp == 0u) return have;
                sp -= 1u;
                ivec3 i3 = stack_[sp].idx;
                if (uint(i3.x) < n && uint(i3.y) < n && uint(i3.z) < n && stack_[sp].t_cur <= stack_[sp].t_end) break;
            }
        }
    }
    return have;
}

// ---- Instances (src/render/world.rs) -----------------------------------------

struct LocalRay {
    vec3 o;
    vec3 d;
    float tmin, tmax;
    double shift, scale;
};

vec3 to_local_point(Placed pl, vec3 p) {
    precise vec3 r;
    for (int k = 0; k < 3; k++) {
        r[k] = pl.to_local[4 * k] * p.x + pl.to_local[4 * k + 1] * p.y + pl.to_local[4 * k + 2] * p.z + pl.to_local[4 * k + 3];
    }
    return r;
}

vec3 to_local_vector(Placed pl, vec3 d) {
    precise vec3 r;
    for (int k = 0; k < 3; k++) {
        r[k] = pl.to_local[4 * k] * d.x + pl.to_local[4 * k + 1] * d.y + pl.to_local[4 * k + 2] * d.z;
    }
    return r;
}

// Placed::carries_exactly: the identity.
bool carries_exactly(Placed pl) {
    for (int k = 0; k < 12; k++) {
        if (pl.to_local[k] != ((k % 5 == 0) ? 1.0 : 0.0)) return false;
    }
    return true;
}

bool finite3(vec3 v) { return !any(isinf(v)) && !any(isnan(v)); }
bool finite3d(dvec3 v) { return !any(isinf(v)) && !any(isnan(v)); }

// World::local_ray: the world ray in instance i's asset frame.
bool local_ray(uint i, AssetRecord A, vec3 origin, vec3 dir, float tmin, float tmax, out LocalRay lr) {
    Placed pl = PlacedList(P.placed).p[i];
    lr.o = to_local_point(pl, origin);
    lr.d = to_local_vector(pl, dir);
    lr.tmin = tmin;
    lr.tmax = tmax;
    lr.shift = 0.0lf;
    lr.scale = 1.0lf;
    if (finite3(lr.o) && finite3(lr.d) && lr.d != vec3(0.0) && (max3(abs(origin)) <= P.reach || carries_exactly(pl))) return true;
    dvec3 o = dvec3(origin), d = dvec3(dir), od, dd;
    for (int k = 0; k < 3; k++) {
        precise double ok = double(pl.to_local[4 * k]) * o.x + double(pl.to_local[4 * k + 1]) * o.y
            + double(pl.to_local[4 * k + 2]) * o.z + double(pl.to_local[4 * k + 3]);
        precise double dk = double(pl.to_local[4 * k]) * d.x + double(pl.to_local[4 * k + 1]) * d.y
            + double(pl.to_local[4 * k + 2]) * d.z;
        od[k] = ok;
        dd[k] = dk;
    }
    double m = max3d(abs(dd));
    if (!(m > 0.0lf && !isinf(m) && finite3d(od))) return false;
    int ex;
    frexp(m, ex);
    double scale = ldexp(1.0lf, ex - 1);
    dd = dd * ldexp(1.0lf, 1 - ex);
    dvec3 lo = dvec3(A.root_min[0], A.root_min[1], A.root_min[2]);
    dvec3 hi = lo + double(A.root_size);
    float tmax2 = min(tmax, FLT_MAX);
    double t0 = double(tmin) * scale, t1 = double(tmax2) * scale;
    for (int k = 0; k < 3; k++) {
        double a = (lo[k] - od[k]) / dd[k], b = (hi[k] - od[k]) / dd[k];
        if (isnan(a) || isnan(b)) {
            if (od[k] < lo[k] || od[k] > hi[k]) return false;
            continue;
        }
        t0 = max(t0, min(a, b));
        t1 = min(t1, max(a, b));
    }
    if (!(t0 <= t1)) return false;
    precise double shift = max(t0 - max3d(hi - lo) / (max3d(abs(dd)) * 64.0lf), 0.0lf);
    precise dvec3 start = od + dd * shift;
    lr.o = narrow3(start);
    lr.d = narrow3(dd);
    precise double lmin = max(double(tmin) * scale - shift, 0.0lf);
    precise double lmax = double(tmax2) * scale - shift;
    lr.tmin = narrow(lmin);
    lr.tmax = narrow(lmax);
    lr.shift = shift;
    lr.scale = scale;
    return true;
}

float world_t(LocalRay lr, float t) {
    if (lr.scale == 1.0lf && lr.shift == 0.0lf) return t;
    int ex;
    frexp(lr.scale, ex);
    precise double w = (double(t) + lr.shift) * ldexp(1.0lf, 1 - ex);
    return narrow(w);
}

bool ray_ok(vec3 o, vec3 d, float tmin, float tmax) {
    if (!(!isinf(tmin) && !isnan(tmin) && tmin >= 0.0) || isnan(tmax) || tmax < tmin) return false;
    return finite3(o) && finite3(d) && d != vec3(0.0);
}

// ---- The top level (src/tlas.rs) ---------------------------------------------

struct RayK {
    vec3 o;
    vec3 inv;
};

RayK ray_k(vec3 o, vec3 d) {
    RayK r;
    r.o = o;
    r.inv = recip3(d);
    return r;
}

// Entry t of node `ni` within [tmin, tmax], or NaN when missed.
bool tlas_entry(RayK r, TlasNode nd, float tmin, float tmax, out float entry) {
    float t0 = tmin, tf = INF;
    for (int k = 0; k < 3; k++) {
        bool neg = sign_bit(r.inv[k]);
        float nk = neg ? nd.bmax[k] : nd.bmin[k];
        float fk = neg ? nd.bmin[k] : nd.bmax[k];
        precise float a = (nk - r.o[k]) * r.inv[k];
        precise float b = (fk - r.o[k]) * r.inv[k];
        if (a > t0) t0 = a;
        if (b < tf) tf = b;
    }
    float t1 = tmax < tf ? tmax : tf;
    entry = t0;
    precise float w = t1 * WIDEN;
    return t0 <= w;
}

// One instance's closest hit, kept when nearer than `best` (ties: lower instance).
void visit_closest(uint i, vec3 origin, vec3 dir, float tmin, float tmax,
                   inout bool have, inout float bt, inout uint binst, inout uint bprim, inout float bu, inout float bv) {
    InstanceRecord ir = InstanceList(P.instances).i[i];
    AssetRecord A = AssetList(P.assets).a[ir.asset];
    LocalRay lr;
    if (!local_ray(i, A, origin, dir, tmin, tmax, lr)) return;
    if (!ray_ok(lr.o, lr.d, lr.tmin, lr.tmax)) return;
    Prep p = prepare(lr.o, lr.d);
    float t, u, v;
    uint prim;
    Early none = Early(0xffffffffu, INF, 0ul);
    if (!walk(A, p, to_internal_t(p, lr.tmin), to_internal_t(p, min(lr.tmax, FLT_MAX)), false, none, t, prim, u, v)) return;
    float tw = world_t(lr, to_user_t(p, t));
    if (!have || tw < bt || (tw == bt && i < binst)) {
        have = true;
        bt = tw;
        binst = i;
        bprim = prim;
        bu = u;
        bv = v;
    }
}

bool closest_hit(vec3 origin, vec3 dir, float tmin, float tmax,
                 out float bt, out uint binst, out uint bprim, out float bu, out float bv) {
    bool have = false;
    bt = INF;
    binst = NO_HIT;
    bprim = NO_HIT;
    bu = 0.0;
    bv = 0.0;
    if (P.tlas_nodes == 0u) return false;
    RayK r = ray_k(origin, dir);
    TlasList nodes = TlasList(P.tlas);
    float tm = tmax;
    float e;
    if (P.tlas_kind == TLAS_LIST) {
        // No tree, only the items. In any order: each instance's hit is
        // exact within the current tmax, and ties keep the lower instance,
        // so the answer is the CPU's.
        for (uint k = 0u; k < P.tlas_nodes; k++) {
            TlasNode nd = nodes.n[k];
            if (tlas_entry(r, nd, tmin, tm, e)) {
                visit_closest(nd.a, origin, dir, tmin, tm, have, bt, binst, bprim, bu, bv);
                if (have && bt < tm) tm = bt;
            }
        }
        return have;
    }
    if (!tlas_entry(r, nodes.n[0], tmin, tm, e)) return false;
    uint st_node[TLAS_STACK];
    float st_t[TLAS_STACK];
    uint sp = 0u;
    uint cur = 0u;
    float cur_t = e;
    for (;;) {
        precise float wt = tm * WIDEN;
        if (cur_t <= wt) {
            TlasNode nd = nodes.n[cur];
            if (nd.count != 0u) {
                // The leaf's items, in storage order: ties keep the lower
                // instance, so the order changes work, not the answer.
                for (uint j = nd.a; j < nd.a + nd.count; j++) {
                    TlasNode it = nodes.n[j];
                    float ei;
                    if (tlas_entry(r, it, tmin, tm, ei)) {
                        visit_closest(it.a, origin, dir, tmin, tm, have, bt, binst, bprim, bu, bv);
                        if (have && bt < tm) tm = bt;
                    }
                }
            } else {
                uint c = nd.a;
                float tl, th;
                bool hl = tlas_entry(r, nodes.n[c], tmin, tm, tl);
                bool hh = tlas_entry(r, nodes.n[c + 1u], tmin, tm, th);
                if (hl && hh) {
                    uint near_ = tl <= th ? c : c + 1u;
                    uint far_ = tl <= th ? c + 1u : c;
                    st_node[sp] = far_;
                    st_t[sp] = tl <= th ? th : tl;
                    sp++;
                    cur = near_;
                    cur_t = tl <= th ? tl : th;
                    continue;
                } else if (hl) {
                    cur = c;
                    cur_t = tl;
                    continue;
                } else if (hh) {
                    cur = c + 1u;
                    cur_t = th;
                    continue;
                }
            }
        }
        if (sp == 0u) return have;
        sp--;
        cur = st_node[sp];
        cur_t = st_t[sp];
    }
    return have;
}

// trace::Tracer::occluded for one instance, with the frame's shadow mode.
bool visit_any(uint i, vec3 origin, vec3 dir, float tmin, float tmax) {
    InstanceRecord ir = InstanceList(P.instances).i[i];
    AssetRecord A = AssetList(P.assets).a[ir.asset];
    LocalRay lr;
    if (!local_ray(i, A, origin, dir, tmin, tmax, lr)) return false;
    if (!ray_ok(lr.o, lr.d, lr.tmin, lr.tmax)) return false;
    Prep p = prepare(lr.o, lr.d);
    float per_t = fdiv(1.0, fsqrt(dot3(p.d, p.d)));
    Early early = Early(0xffffffffu, INF, 0ul);
    if (P.shadow_kind == SHADOW_SHAFT) {
        float pw = 1.0;
        // n^level, exact for the levels that can stop a walk (<= MAX_DEPTH);
        // deeper levels never stop one, so their value does not matter.
        for (uint l = 0u; l < min(P.shadow_level, MAX_DEPTH); l++) pw *= float(A.n);
        precise float et = fdiv(P.shadow_near * A.root_size, pw) * per_t;
        early = Early(P.shadow_level, et, 0ul);
    } else if (P.shadow_kind == SHADOW_SOLID) {
        precise float et = P.shadow_near * A.root_size * per_t;
        early = Early(0xffffffffu, et, A.solid);
    }
    float t, u, v;
    uint prim;
    return walk(A, p, to_internal_t(p, lr.tmin), to_internal_t(p, min(lr.tmax, FLT_MAX)), true, early, t, prim, u, v);
}

bool occluded(vec3 origin, vec3 dir, float tmin, float tmax) {
    if (P.tlas_nodes == 0u) return false;
    RayK r = ray_k(origin, dir);
    TlasList nodes = TlasList(P.tlas);
    float e;
    if (P.tlas_kind == TLAS_LIST) {
        for (uint k = 0u; k < P.tlas_nodes; k++) {
            TlasNode nd = nodes.n[k];
            if (tlas_entry(r, nd, tmin, tmax, e) && visit_any(nd.a, origin, dir, tmin, tmax)) return true;
        }
        return false;
    }
    if (!tlas_entry(r, nodes.n[0], tmin, tmax, e)) return false;
    uint st[TLAS_STACK];
    uint sp = 0u;
    uint cur = 0u;
    for (;;) {
        TlasNode nd = nodes.n[cur];
        if (nd.count != 0u) {
            for (uint j = nd.a; j < nd.a + nd.count; j++) {
                TlasNode it = nodes.n[j];
                if (tlas_entry(r, it, tmin, tmax, e) && visit_any(it.a, origin, dir, tmin, tmax)) return true;
            }
        } else {
            uint c = nd.a;
            float tl, th;
            bool hl = tlas_entry(r, nodes.n[c], tmin, tmax, tl);
            bool hh = tlas_entry(r, nodes.n[c + 1u], tmin, tmax, th);
            if (hl && hh) {
                st[sp] = tl <= th ? c + 1u : c;
                sp++;
                cur = tl <= th ? c : c + 1u;
                continue;
            } else if (hl) {
                cur = c;
                continue;
            } else if (hh) {
                cur = c + 1u;
                continue;
            }
        }
        if (sp == 0u) return false;
        sp--;
        cur = st[sp];
    }
    return false;
}

// ---- Shading (src/render/mod.rs) ---------------------------------------------

vec3 vec3_of(float a[3]) { return vec3(a[0], a[1], a[2]); }

void shade_pixel(uint x, uint y) {
    uint px = y * P.width + x;
    precise float sx = (float(x) + 0.5) * P.pixel[0] - 1.0;
    precise float sy = 1.0 - (float(y) + 0.5) * P.pixel[1];
    precise vec3 d = vec3_of(P.forward) + vec3_of(P.right) * sx + vec3_of(P.up) * sy;
    vec3 o = vec3_of(P.eye);
    float t, u, v;
    uint inst, prim;
    FloatOut color = FloatOut(P.out_);
    WordOut hits = WordOut(P.hits);
    WordOut shadowed = WordOut(P.shadowed);
    for (uint li = 0u; li < P.light_count; li++) shadowed.w[px * P.light_count + li] = SHADOW_NONE;
    if (!closest_hit(o, d, 0.0, INF, t, inst, prim, u, v)) {
        for (int k = 0; k < 3; k++) color.f[4u * px + uint(k)] = P.background[k];
        color.f[4u * px + 3u] = 1.0;
        hits.w[2u * px] = NO_HIT;
        hits.w[2u * px + 1u] = NO_HIT;
        return;
    }
    hits.w[2u * px] = inst;
    hits.w[2u * px + 1u] = prim;
    // World::triangle and World::surface.
    InstanceRecord ir = InstanceList(P.instances).i[inst];
    AssetRecord A = AssetList(P.assets).a[ir.asset];
    TriList tris = TriList(A.triangles);

    vec3 l0 = vec3(vtx(tris, prim, 0u, 0), vtx(tris, prim, 0u, 1), vtx(tris, prim, 0u, 2));
    vec3 l1 = vec3(vtx(tris, prim, 1u, 0), vtx(tris, prim, 1u, 1), vtx(tris, prim, 1u, 2));
    vec3 l2 = vec3(vtx(tris, prim, 2u, 0), vtx(tris, prim, 2u, 1), vtx(tris, prim, 2u, 2));
    precise vec3 e1 = l1 - l0;
    precise vec3 e2 = l2 - l0;
    vec3 gn = cross3(e1, e2);
    Placed pl = PlacedList(P.placed).p[inst];
    precise vec3 wn;
    for (int k = 0; k < 3; k++) {
        wn[k] = pl.to_local[k] * gn.x + pl.to_local[4 + k] * gn.y + pl.to_local[8 + k] * gn.z;
    }
    vec3 normal = normalize_or_zero(wn);
    precise vec3 pl3 = l0 + e1 * u + e2 * v;
    Doubles m = Doubles(P.to_world);
    uint mb = 12u * inst;
    dvec3 mx = dvec3(m.d[mb], m.d[mb + 1u], m.d[mb + 2u]);
    dvec3 my = dvec3(m.d[mb + 3u], m.d[mb + 4u], m.d[mb + 5u]);
    dvec3 mz = dvec3(m.d[mb + 6u], m.d[mb + 7u], m.d[mb + 8u]);
    dvec3 mt = dvec3(m.d[mb + 9u], m.d[mb + 10u], m.d[mb + 11u]);
    precise dvec3 pw = mx * double(pl3.x) + my * double(pl3.y) + mz * double(pl3.z) + mt;
    vec3 point = narrow3(pw);
    float m_local = max(max3(abs(l0)), max(max3(abs(l1)), max3(abs(l2))));
    float m_world = max(max3(abs(point)), narrow(max3d(abs(mt))));
    precise double s2 = (mx.x * mx.x + mx.y * mx.y + mx.z * mx.z) + (my.x * my.x + my.y * my.y + my.z * my.z)
        + (mz.x * mz.x + mz.y * mz.y + mz.z * mz.z);
    float stretch = narrow(sqrt(s2));
    if (dot3(normal, d) > 0.0) normal = -normal;
    precise float err = ROUNDING * (stretch * m_local + m_world);
    precise vec3 origin = point + normal * (2.0 * err);
    Floats mats = Floats(P.materials);
    vec3 albedo = vec3(mats.f[3u * ir.material], mats.f[3u * ir.material + 1u], mats.f[3u * ir.material + 2u]);
    precise vec3 c = albedo * P.ambient;
    LightList lights = LightList(P.lights);
    for (uint li = 0u; li < P.light_count; li++) {
        LightRecord L = lights.l[li];
        vec3 to_light, light_in;
        float tmax;
        if (L.kind == LIGHT_POINT) {
            precise vec3 l = vec3_of(L.v) - origin;
            float d2 = dot3(l, l);
            precise float r2 = L.range * L.range;
            if (d2 > r2) continue;
            to_light = l;
            tmax = 1.0;
            light_in = vec3(fdiv(L.color[0], d2), fdiv(L.color[1], d2), fdiv(L.color[2], d2));
        } else {
            to_light = vec3_of(L.v);
            tmax = INF;
            light_in = vec3_of(L.color);
        }
        float cosine = dot3(normal, normalize_or_zero(to_light));
        if (cosine <= 0.0) continue;
        if (occluded(origin, to_light, 0.0, tmax)) {
            shadowed.w[px * P.light_count + li] = SHADOW_BLOCKED;
        } else {
            shadowed.w[px * P.light_count + li] = SHADOW_LIT;
            precise vec3 add = albedo * light_in * cosine;
            c = c + add;
        }
    }
    for (int k = 0; k < 3; k++) color.f[4u * px + uint(k)] = c[k];
    color.f[4u * px + 3u] = 1.0;
}

void main() {
    INF = uintBitsToFloat(0x7f800000u);
    P = ParamsRef(push.params).p;
    if (push.mode == MODE_RENDER) {
        uint x = gl_GlobalInvocationID.x;
        uint y = push.base + gl_GlobalInvocationID.y;
        if (x < P.width && y < push.base + push.count && y < P.height) shade_pixel(x, y);
        return;
    }
    uint i = push.base + gl_WorkGroupID.x * GROUP * GROUP + gl_LocalInvocationIndex;
    if (i >= push.base + push.count) return;
    RayRecord r = RayList(P.rays).r[i];
    vec3 o = vec3_of(r.origin), d = vec3_of(r.dir);
    HitOut out_ = HitOut(P.out_);
    if (!ray_ok(o, d, r.tmin, r.tmax)) {
        out_.h[i] = HitRecord(0.0, NO_HIT, BAD_RAY, 0.0, 0.0);
        return;
    }
    if (push.mode == MODE_CLOSEST) {
        float t, u, v;
        uint inst, prim;
        closest_hit(o, d, r.tmin, r.tmax, t, inst, prim, u, v);
        out_.h[i] = HitRecord(t, inst, prim, u, v);
    } else {
        out_.h[i] = HitRecord(0.0, occluded(o, d, r.tmin, r.tmax) ? 1u : 0u, NO_HIT, 0.0, 0.0);
    }
}
