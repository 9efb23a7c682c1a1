//! Geometric primitives shared by the baker and the tracer: the watertight
//! ray/triangle test and the exact triangle/box overlap test.

use glam::{DVec3, Vec3};

#[cfg(target_arch = "x86_64")]
use crate::lanes::F8;
use crate::lanes::{Lanes, Mask, F4, LANES};

/// A ray prepared for the watertight triangle test (Woop, Benthin, Wald 2013).
///
/// The direction is scaled by a power of two so that its largest component lies
/// in [1, 2): the scaling is exact, so hit decisions are those of the original
/// ray, while the tracer's reciprocals and `t` values stay far from overflow for
/// tiny or huge input directions. `t` values here are in units of the scaled
/// direction; [`Prepared::to_user_t`] converts back.
#[derive(Debug, Clone, Copy)]
pub struct Prepared {
    pub origin: Vec3,
    pub dir: Vec3,
    /// `dir = user dir * t_scale` and `user t = t * t_scale` (a power of two;
    /// f64 because it can exceed f32's range for subnormal directions).
    pub t_scale: f64,
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f32,
    sy: f32,
    sz: f32,
}

/// Why a ray was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RayError {
    #[error("ray origin or direction is not finite")]
    NotFinite,
    #[error("ray direction is zero")]
    ZeroDirection,
    #[error("ray interval is invalid (tmin must be finite and >= 0, tmax >= tmin, neither NaN)")]
    BadInterval,
}

impl Prepared {
    pub fn new(origin: Vec3, dir: Vec3) -> Result<Self, RayError> {
        if !origin.is_finite() || !dir.is_finite() {
            return Err(RayError::NotFinite);
        }
        let m = dir.abs().max_element();
        if m == 0.0 {
            return Err(RayError::ZeroDirection);
        }
        // Exponent of m: scale so that max |dir| is in [1, 2).
        let e = exponent(m);
        // Two exact steps: 2^-e alone can overflow (subnormal m) or be subnormal.
        let dir = dir
            * pow2_normal((-e / 2).clamp(-126, 127))
            * pow2_normal((-e - (-e / 2)).clamp(-126, 127));
        let t_scale = f64::from_bits(((1023 - e) as u64) << 52); // 2^-e, exact
        let a = dir.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // An array, not `Vec3`, for the run-time indices: `Vec3`'s index is a match.
        let d = dir.to_array();
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Ok(Prepared {
            origin,
            dir,
            t_scale,
            kx,
            ky,
            kz,
            sx: d[kx] / d[kz],
            sy: d[ky] / d[kz],
            sz: 1.0 / d[kz],
        })
    }

    /// Converts a `t` in user units (of the unscaled direction) to internal units.
    pub fn to_internal_t(&self, t: f32) -> f32 {
        (t as f64 / self.t_scale) as f32
    }

    pub fn to_user_t(&self, t: f32) -> f32 {
        (t as f64 * self.t_scale) as f32
    }

    /// Watertight ray/triangle test. Returns `(t, b1, b2)` for a hit with
    /// `tmin <= t <= tmax` (internal units), where the hit point is
    /// `(1 - b1 - b2) v0 + b1 v1 + b2 v2`. Edges and vertices shared by two
    /// triangles are never both missed.
    #[inline(always)]
    pub fn intersect(&self, v: &[f32; 9], tmin: f32, tmax: f32) -> Option<(f32, f32, f32)> {
        let h = self.intersect4([v; LANES], tmin, tmax, self.axis_order());
        (h.hits & 1 != 0).then_some((h.t[0], h.b1[0], h.b2[0]))
    }

    /// The ray's axis order, read at run time.
    pub(crate) fn axis_order(&self) -> impl AxisOrder {
        RuntimeAxes(self.kx, self.ky, self.kz)
    }

    /// [`Self::intersect`] for four triangles at once, one per lane, with
    /// the axis order given by `axes`: this ray's (from
    /// [`Self::axis_order`] or [`with_axes`]), so the vertex offsets can be
    /// constants. Every lane is computed to the end and the lanes' decisions
    /// are combined into one mask (only an exact zero edge function, rare,
    /// branches to its double-precision fallback), so a leaf's misses cost
    /// no mispredicted jumps, and the lanes share vector instructions.
    #[inline(always)]
    pub(crate) fn intersect4(
        &self,
        v: [&[f32; 9]; 4],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> LaneHits<[f32; 4]> {
        // Four floats holding vertex i of every lane, one load per lane
        // (vertex 2 one lane on, within the triangle's nine), transposed:
        // column `k + shift[i]` holds coordinate k of vertex i.
        let cols = |first: usize| {
            F4::transpose(v.map(|t| F4::load(t[first..first + 4].try_into().unwrap())))
        };
        self.intersect_columns([cols(0), cols(3), cols(5)], tmin, tmax, axes)
    }

    /// [`Self::intersect4`] for eight triangles.
    ///
    /// # Safety
    /// The CPU must run AVX2.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn intersect8(
        &self,
        v: [&[f32; 9]; 8],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> LaneHits<[f32; 8]> {
        #[inline(always)]
        unsafe fn cols(v: &[&[f32; 9]; 8], first: usize) -> [F8; 4] {
            let row = |j: usize| -> &[f32; 4] { v[j][first..first + 4].try_into().unwrap() };
            // SAFETY: the caller vouches for AVX2.
            unsafe {
                F8::transposed([
                    row(0),
                    row(1),
                    row(2),
                    row(3),
                    row(4),
                    row(5),
                    row(6),
                    row(7),
                ])
            }
        }
        // SAFETY: the caller vouches for AVX2.
        let cols = unsafe { [cols(&v, 0), cols(&v, 3), cols(&v, 5)] };
        self.intersect_columns(cols, tmin, tmax, axes)
    }

    /// The lanes' tests from `cols[i]`, the transposed loads of four floats
    /// from offset 0, 3 and 5 of every lane's triangle.
    #[inline(always)]
    fn intersect_columns<V: Lanes>(
        &self,
        cols: [[V; 4]; 3],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> LaneHits<V::Array> {
        let (kx, ky, kz) = axes.get();
        debug_assert_eq!((kx, ky, kz), (self.kx, self.ky, self.kz));
        let zero = cols[0][0].splat_as(0.0);
        // No closures or array maps make or take lanes here: each is a
        // function of its own until inlined, and an [`F8`]'s intrinsics only
        // inline into code compiled for AVX.
        let o = self.origin;
        let o = [zero.splat_as(o.x), zero.splat_as(o.y), zero.splat_as(o.z)];
        let shift = [0, 0, 1];
        macro_rules! coord {
            ($i:expr, $k:expr) => {
                cols[$i][$k + shift[$i]] - o[$k]
            };
        }
        sheared_test(
            [coord!(0, kx), coord!(1, kx), coord!(2, kx)],
            [coord!(0, ky), coord!(1, ky), coord!(2, ky)],
            [coord!(0, kz), coord!(1, kz), coord!(2, kz)],
            [
                zero.splat_as(self.sx),
                zero.splat_as(self.sy),
                zero.splat_as(self.sz),
            ],
            zero.splat_as(tmin),
            zero.splat_as(tmax),
        )
    }

    /// The ray's shear constants `sx`, `sy`, `sz` and axis order
    /// `(kx, ky, kz)`, for tests that put rays in lanes.
    pub(crate) fn shear(&self) -> ([f32; 3], (usize, usize, usize)) {
        ([self.sx, self.sy, self.sz], (self.kx, self.ky, self.kz))
    }
}

/// The watertight test's core on lanes: `x`, `y`, `z` hold the three
/// vertices' coordinates along the ray's axes `kx`, `ky`, `kz`, relative to
/// its origin, and `s` its shear constants. Rays in lanes (one triangle
/// against several rays) and triangles in lanes (one ray against several
/// triangles) compute each lane with the same operations, so both give the
/// same answers bit for bit.
#[inline(always)]
pub(crate) fn sheared_test<V: Lanes>(
    x: [V; 3],
    y: [V; 3],
    z: [V; 3],
    s: [V; 3],
    tmin: V,
    tmax: V,
) -> LaneHits<V::Array> {
    let zero = tmin.splat_as(0.0);
    // Vertices permuted so the direction's dominant axis is z, then
    // sheared along it onto the ray's xy plane.
    let [sx, sy, sz] = s;
    let [az, bz, cz] = z;
    let ax = x[0] - sx * az;
    let ay = y[0] - sy * az;
    let bx = x[1] - sx * bz;
    let by = y[1] - sy * bz;
    let cx = x[2] - sx * cz;
    let cy = y[2] - sy * cz;
    let mut u = cx * by - cy * bx;
    let mut vv = ax * cy - ay * cx;
    let mut w = bx * ay - by * ax;
    let on_edge = (u.eq(zero) | vv.eq(zero) | w.eq(zero)).bits();
    if on_edge != 0 {
        // Fall back to double precision on an exact zero so that the edge
        // functions' signs are exact (the paper's recommendation).
        let (ax, ay, bx, by, cx, cy) = (
            ax.to_array(),
            ay.to_array(),
            bx.to_array(),
            by.to_array(),
            cx.to_array(),
            cy.to_array(),
        );
        let (mut uu, mut vvv, mut ww) = (u.to_array(), vv.to_array(), w.to_array());
        let mut lanes = on_edge;
        while lanes != 0 {
            let j = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            let d = |x: V::Array| x[j] as f64;
            let (axd, ayd, bxd, byd, cxd, cyd) = (d(ax), d(ay), d(bx), d(by), d(cx), d(cy));
            uu[j] = (cxd * byd - cyd * bxd) as f32;
            vvv[j] = (axd * cyd - ayd * cxd) as f32;
            ww[j] = (bxd * ayd - byd * axd) as f32;
        }
        (u, vv, w) = (zero.new_as(uu), zero.new_as(vvv), zero.new_as(ww));
    }
    let mixed = (u.lt(zero) | vv.lt(zero) | w.lt(zero)) & (u.gt(zero) | vv.gt(zero) | w.gt(zero));
    let det = u + vv + w;
    let tt = u * (sz * az) + vv * (sz * bz) + w * (sz * cz);
    let inv = zero.splat_as(1.0) / det;
    let t = tt * inv;
    let hit = (det.ne(zero) & t.ge(tmin) & t.le(tmax)).and_not(mixed);
    LaneHits {
        hits: hit.bits(),
        t: t.to_array(),
        b1: (vv * inv).to_array(),
        b2: (w * inv).to_array(),
    }
}

/// What a lane test finds: bit `j` of `hits` is set when lane `j`'s
/// triangle is hit, at `t[j]` with barycentrics `b1[j]`, `b2[j]` (the other
/// lanes' values are meaningless).
pub(crate) struct LaneHits<A> {
    pub hits: u32,
    pub t: A,
    pub b1: A,
    pub b2: A,
}

/// The permutation `(kx, ky, kz)` of the watertight test: z is the ray's
/// dominant axis, and x, y are swapped for a negative one.
pub(crate) trait AxisOrder: Copy + private::Sealed {
    fn get(self) -> (usize, usize, usize);
}

mod private {
    pub trait Sealed {}
}

/// The order as a ray's fields (set only by [`Prepared::new`]).
#[derive(Clone, Copy)]
struct RuntimeAxes(usize, usize, usize);

impl private::Sealed for RuntimeAxes {}
impl AxisOrder for RuntimeAxes {
    #[inline(always)]
    fn get(self) -> (usize, usize, usize) {
        (self.0, self.1, self.2)
    }
}

/// The order as constants (made only by [`with_axes`], from a ray's).
#[derive(Clone, Copy)]
pub(crate) struct Axes<const X: usize, const Y: usize, const Z: usize>;

impl<const X: usize, const Y: usize, const Z: usize> private::Sealed for Axes<X, Y, Z> {}
impl<const X: usize, const Y: usize, const Z: usize> AxisOrder for Axes<X, Y, Z> {
    #[inline(always)]
    fn get(self) -> (usize, usize, usize) {
        const { assert!(X < 3 && Y < 3 && Z < 3) };
        (X, Y, Z)
    }
}

/// Runs `$body` with `$axes` bound to ray `$pr`'s axis order as an [`Axes`]
/// of constants: one specialised copy of `$body` per order.
macro_rules! with_axes {
    ($pr:expr, |$axes:ident| $body:expr) => {
        // The last order, (1, 0, 2), also takes the match's remainder:
        // `Prepared::new` makes no other.
        $crate::geom::with_axes!(@arms $pr, $axes, $body;
            (1, 2, 0), (2, 1, 0), (2, 0, 1), (0, 2, 1), (0, 1, 2); (1, 0, 2))
    };
    (@arms $pr:expr, $axes:ident, $body:expr;
        $(($x:literal, $y:literal, $z:literal)),*; ($lx:literal, $ly:literal, $lz:literal)) => {
        match $pr.axis_order().get() {
            $(($x, $y, $z) => {
                let $axes = $crate::geom::Axes::<$x, $y, $z>;
                $body
            })*
            _ => {
                let $axes = $crate::geom::Axes::<$lx, $ly, $lz>;
                $body
            }
        }
    };
}
pub(crate) use with_axes;

/// `floor(log2(m))` for a positive finite `m` (subnormals included).
fn exponent(m: f32) -> i32 {
    let bits = m.to_bits();
    let e = ((bits >> 23) & 0xff) as i32;
    if e == 0 {
        // Subnormal: value = mantissa * 2^-149.
        let mant = bits & 0x7f_ffff;
        31 - mant.leading_zeros() as i32 - 149
    } else {
        e - 127
    }
}

fn pow2_normal(e: i32) -> f32 {
    debug_assert!((-126..=127).contains(&e));
    f32::from_bits(((e + 127) as u32) << 23)
}

/// Closed triangle/box overlap by the separating axis theorem
/// (Akenine-Möller 2001), in double precision. The box is given by centre and
/// half extents; callers enlarge the half extents by their safety margin.
pub fn tri_box_overlap(center: DVec3, half: DVec3, tri: [DVec3; 3]) -> bool {
    let v0 = tri[0] - center;
    let v1 = tri[1] - center;
    let v2 = tri[2] - center;
    // Box normals: the triangle's bounding box against the box.
    for k in 0..3 {
        let lo = v0[k].min(v1[k]).min(v2[k]);
        let hi = v0[k].max(v1[k]).max(v2[k]);
        if lo > half[k] || hi < -half[k] {
            return false;
        }
    }
    let e = [v1 - v0, v2 - v1, v0 - v2];
    // Triangle normal.
    let n = e[0].cross(e[1]);
    let d = n.dot(v0);
    let r = half.x * n.x.abs() + half.y * n.y.abs() + half.z * n.z.abs();
    if d > r || d < -r {
        return false;
    }
    // The nine cross products of box axes and triangle edges.
    let axes = [DVec3::X, DVec3::Y, DVec3::Z];
    for edge in e {
        for axis in axes {
            let a = axis.cross(edge);
            let p0 = a.dot(v0);
            let p1 = a.dot(v1);
            let p2 = a.dot(v2);
            let r = half.x * a.x.abs() + half.y * a.y.abs() + half.z * a.z.abs();
            if p0.min(p1).min(p2) > r || p0.max(p1).max(p2) < -r {
                return false;
            }
        }
    }
    true
}

/// The eight corners of the box `[lo, hi]`.
pub(crate) fn corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|c| {
        DVec3::new(
            if c & 1 == 0 { lo.x } else { hi.x },
            if c & 2 == 0 { lo.y } else { hi.y },
            if c & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// Whether a triangle is usable: finite coordinates and non-zero area.
pub fn triangle_is_valid(v: [Vec3; 3]) -> bool {
    if !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite()) {
        return false;
    }
    let a = v[0].as_dvec3();
    let n = (v[1].as_dvec3() - a).cross(v[2].as_dvec3() - a);
    n != DVec3::ZERO
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_scaling_is_exact() {
        for &m in &[
            1.0f32,
            1.5,
            2.0,
            3.99,
            1e-30,
            1e30,
            f32::MIN_POSITIVE,
            1e-45,
            f32::MAX,
        ] {
            let e = exponent(m);
            assert!(
                2f64.powi(e) <= m as f64 && (m as f64) < 2f64.powi(e + 1),
                "{m} {e}"
            );
            let r = Prepared::new(Vec3::ZERO, Vec3::new(0.0, -m, m * 0.25)).unwrap();
            assert!((1.0..2.0).contains(&-r.dir.y), "{m} {:?}", r.dir);
            assert_eq!(r.dir.y as f64 / r.t_scale, -m as f64);
            // A point along the ray is the same in both parameterisations.
            assert_eq!(r.dir.y * r.to_internal_t(8.0), -m * 8.0);
        }
    }

    #[test]
    fn watertight_hits_shared_edge_once_or_twice_never_zero() {
        // Two triangles sharing the diagonal of the unit square in z = 0.
        let t0 = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0];
        let t1 = [0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
        for i in 0..=64 {
            let s = i as f32 / 64.0;
            let r = Prepared::new(Vec3::new(s, s, 1.0), Vec3::new(0.0, 0.0, -1.0)).unwrap();
            let h = r.intersect(&t0, 0.0, f32::INFINITY).is_some()
                || r.intersect(&t1, 0.0, f32::INFINITY).is_some();
            assert!(h, "ray through the shared edge at {s} leaked");
        }
    }

    /// The watertight test as plain scalar code, one triangle, returning
    /// early: the reference the lanes are checked against.
    fn scalar_reference(
        r: &Prepared,
        v: &[f32; 9],
        tmin: f32,
        tmax: f32,
    ) -> Option<(f32, f32, f32)> {
        let (kx, ky, kz) = (r.kx, r.ky, r.kz);
        let o = r.origin;
        let vert = |i: usize| {
            (
                v[3 * i + kx] - o[kx],
                v[3 * i + ky] - o[ky],
                v[3 * i + kz] - o[kz],
            )
        };
        let (a, b, c) = (vert(0), vert(1), vert(2));
        let (ax, ay) = (a.0 - r.sx * a.2, a.1 - r.sy * a.2);
        let (bx, by) = (b.0 - r.sx * b.2, b.1 - r.sy * b.2);
        let (cx, cy) = (c.0 - r.sx * c.2, c.1 - r.sy * c.2);
        let mut u = cx * by - cy * bx;
        let mut vv = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || vv == 0.0 || w == 0.0 {
            let d = |x: f32| x as f64;
            u = (d(cx) * d(by) - d(cy) * d(bx)) as f32;
            vv = (d(ax) * d(cy) - d(ay) * d(cx)) as f32;
            w = (d(bx) * d(ay) - d(by) * d(ax)) as f32;
        }
        if (u < 0.0 || vv < 0.0 || w < 0.0) && (u > 0.0 || vv > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + vv + w;
        if det == 0.0 {
            return None;
        }
        let t = (u * (r.sz * a.2) + vv * (r.sz * b.2) + w * (r.sz * c.2)) * (1.0 / det);
        if !(t >= tmin && t <= tmax) {
            return None;
        }
        Some((t, vv * (1.0 / det), w * (1.0 / det)))
    }

    #[test]
    fn lanes_answer_bit_for_bit_as_scalar_code() {
        // Rays aimed at a point of an edge of one lane's triangle (so that
        // lane's edge function is often exactly 0 in single precision and
        // takes the double-precision fallback while the others do not), and
        // small-integer triangles and rays (degenerate triangles, ties, hits
        // on vertices); intervals open, closed at a hit, or cut short.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut below = |m: u64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state % m
        };
        // Eight triangles: two batches of four, and one of eight where the
        // CPU runs AVX2.
        const N: usize = 8;
        #[cfg(target_arch = "x86_64")]
        let eight = std::arch::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let eight = false;
        if !eight {
            crate::test_skipped("eight-lane tests: no AVX2 here");
        }
        let (mut hits, mut on_edge, mut lanes_aimed) = (0, 0, [0; N]);
        for i in 0..40_000 {
            let fine = i % 2 == 0;
            let mut coord = || {
                if fine {
                    (below(2001) as f32 - 1000.0) / 997.0
                } else {
                    below(5) as f32 - 2.0
                }
            };
            let tris: [[f32; 9]; N] = std::array::from_fn(|_| std::array::from_fn(|_| coord()));
            let o = Vec3::new(coord(), coord(), coord()) * 2.0;
            let d = if fine {
                let lane = below(N as u64) as usize;
                lanes_aimed[lane] += 1;
                let t = &tris[lane];
                let e = below(3) as usize;
                let (p, q) = (3 * e, 3 * ((e + 1) % 3));
                let s = below(1001) as f32 / 1000.0;
                let at = |k: usize| t[p + k] + s * (t[q + k] - t[p + k]);
                Vec3::new(at(0), at(1), at(2)) - o
            } else {
                Vec3::new(coord(), coord(), coord())
            };
            let Ok(r) = Prepared::new(o, d) else { continue };
            let first = scalar_reference(&r, &tris[0], 0.0, f32::INFINITY).map_or(1.0, |h| h.0);
            let (tmin, tmax) = match below(4) {
                0 => (0.0, f32::INFINITY),
                1 => (first, first),
                2 => (0.0, first * 0.75),
                _ => (first * 1.25, 1e3),
            };
            let t = tris.each_ref();
            let four = |h: [usize; 4]| r.intersect4(h.map(|j| t[j]), tmin, tmax, r.axis_order());
            let (lo, hi) = (four([0, 1, 2, 3]), four([4, 5, 6, 7]));
            #[cfg(target_arch = "x86_64")]
            // SAFETY: only where the CPU runs AVX2.
            let wide = eight.then(|| unsafe { r.intersect8(t, tmin, tmax, r.axis_order()) });
            #[cfg(not(target_arch = "x86_64"))]
            let wide: Option<LaneHits<[f32; 8]>> = None;
            let bits = |x: (f32, f32, f32)| [x.0.to_bits(), x.1.to_bits(), x.2.to_bits()];
            for (j, tri) in tris.iter().enumerate() {
                let one = scalar_reference(&r, tri, tmin, tmax);
                let h = if j < 4 { &lo } else { &hi };
                let l = j % 4;
                let lane = (h.hits >> l & 1 == 1).then_some((h.t[l], h.b1[l], h.b2[l]));
                let msg = || format!("lane {j} of {tris:?}, ray {o} {d} [{tmin}, {tmax}]");
                assert_eq!(one.map(bits), lane.map(bits), "four: {}", msg());
                if let Some(h) = &wide {
                    let lane = (h.hits >> j & 1 == 1).then_some((h.t[j], h.b1[j], h.b2[j]));
                    assert_eq!(one.map(bits), lane.map(bits), "eight: {}", msg());
                }
                assert_eq!(r.intersect(tri, tmin, tmax).map(bits), one.map(bits));
                hits += one.is_some() as usize;
                // A hit with b1 or b2 = 0: an edge function was exactly 0.
                on_edge += one.is_some_and(|x| x.1 == 0.0 || x.2 == 0.0) as usize;
            }
        }
        assert!(
            hits > 5_000 && on_edge > 500,
            "{hits} hits, {on_edge} on edges"
        );
        assert!(lanes_aimed.iter().all(|&n| n > 2_000), "{lanes_aimed:?}");
    }

    #[test]
    fn prepared_rejects_bad_rays() {
        assert_eq!(
            Prepared::new(Vec3::ZERO, Vec3::ZERO).unwrap_err(),
            RayError::ZeroDirection
        );
        assert_eq!(
            Prepared::new(Vec3::new(f32::NAN, 0.0, 0.0), Vec3::X).unwrap_err(),
            RayError::NotFinite
        );
        let r = Prepared::new(Vec3::ZERO, Vec3::new(1e-40, 0.0, 0.0)).unwrap();
        assert!((1.0..2.0).contains(&r.dir.x));
        assert_eq!(r.to_user_t(r.to_internal_t(3.0)), 3.0);
    }

    #[test]
    fn tri_box_overlap_cases() {
        let c = DVec3::ZERO;
        let h = DVec3::splat(0.5);
        let tri = |a: [f64; 3], b: [f64; 3], cc: [f64; 3]| [a.into(), b.into(), cc.into()];
        // Triangle through the box.
        assert!(tri_box_overlap(
            c,
            h,
            tri([-1., -1., 0.], [1., -1., 0.], [0., 1., 0.])
        ));
        // Triangle touching a face exactly (closed test).
        assert!(tri_box_overlap(
            c,
            h,
            tri([0.5, -1., -1.], [0.5, 1., -1.], [0.5, 0., 1.])
        ));
        // Triangle whose AABB overlaps the box but which passes beside a corner.
        assert!(!tri_box_overlap(
            c,
            h,
            tri([1.2, 0.0, -2.0], [0.0, 1.2, -2.0], [0.6, 0.6, 2.0])
        ));
    }
}
