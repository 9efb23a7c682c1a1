//! Geometric primitives shared by the baker and the tracer: the watertight
//! ray/triangle test and the exact triangle/box overlap test.

use glam::{DVec3, Vec3};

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
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Ok(Prepared {
            origin,
            dir,
            t_scale,
            kx,
            ky,
            kz,
            sx: dir[kx] / dir[kz],
            sy: dir[ky] / dir[kz],
            sz: 1.0 / dir[kz],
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
        self.intersect_with(v, tmin, tmax, self.axis_order())
    }

    /// The ray's axis order, read at run time.
    pub(crate) fn axis_order(&self) -> impl AxisOrder {
        RuntimeAxes(self.kx, self.ky, self.kz)
    }

    /// [`Self::intersect`] with the axis order given by `axes`: this ray's
    /// (from [`Self::axis_order`] or [`with_axes`]), so the vertex offsets
    /// can be constants.
    #[inline(always)]
    pub(crate) fn intersect_with(
        &self,
        v: &[f32; 9],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> Option<(f32, f32, f32)> {
        let (kx, ky, kz) = axes.get();
        debug_assert_eq!((kx, ky, kz), (self.kx, self.ky, self.kz));
        let o = self.origin;
        let (ox, oy, oz) = (o[kx], o[ky], o[kz]);
        // Vertex i's coordinates relative to the origin, permuted so the
        // direction's dominant axis is z.
        let vert = |i: usize| {
            // SAFETY: an `AxisOrder` is a permutation of 0..3 (its two
            // implementations are below and private to this module), so
            // 3·i + k < 9 for i < 3.
            unsafe {
                (
                    *v.get_unchecked(3 * i + kx) - ox,
                    *v.get_unchecked(3 * i + ky) - oy,
                    *v.get_unchecked(3 * i + kz) - oz,
                )
            }
        };
        let (a, b, c) = (vert(0), vert(1), vert(2));
        let ax = a.0 - self.sx * a.2;
        let ay = a.1 - self.sy * a.2;
        let bx = b.0 - self.sx * b.2;
        let by = b.1 - self.sy * b.2;
        let cx = c.0 - self.sx * c.2;
        let cy = c.1 - self.sy * c.2;
        let mut u = cx * by - cy * bx;
        let mut vv = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || vv == 0.0 || w == 0.0 {
            // Fall back to double precision on an exact zero so that the edge
            // functions' signs are exact (the paper's recommendation).
            let (axd, ayd, bxd, byd, cxd, cyd) = (
                ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
            );
            u = (cxd * byd - cyd * bxd) as f32;
            vv = (axd * cyd - ayd * cxd) as f32;
            w = (bxd * ayd - byd * axd) as f32;
        }
        if (u < 0.0 || vv < 0.0 || w < 0.0) && (u > 0.0 || vv > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + vv + w;
        if det == 0.0 {
            return None;
        }
        let tt = u * (self.sz * a.2) + vv * (self.sz * b.2) + w * (self.sz * c.2);
        let inv = 1.0 / det;
        let t = tt * inv;
        if !(t >= tmin && t <= tmax) {
            return None;
        }
        Some((t, vv * inv, w * inv))
    }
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

/// Whether a triangle is usable: finite coordinates and non-zero area.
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
