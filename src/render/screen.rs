//! Which instances a camera ray can meet, from the pixel rectangles their
//! world boxes cover in the image. In a scene of separate objects most
//! camera rays pass between them: those are answered without a top-level
//! walk, and a row of pixels crossed by a few rectangles tests just those
//! boxes. Exact: a rectangle covers every pixel whose ray can enter the box
//! (the box's corners projected in f64, widened by a pixel and a relative
//! margin far beyond the rounding of the f32 rays), and the boxes are then
//! tested by the same slab test as the top level's; rows crossed by many
//! rectangles, and boxes reaching behind the eye, fall back to the top level.

use super::Pinhole;
use crate::tlas::{Aabb, TlasNode, MAX_LEAF};

/// Rectangles a row may hold before its pixels go to the top level.
pub(crate) const ROW_MAX: usize = 16;
/// Candidates a pixel may hold before it goes to the top level: a
/// top-level leaf's worth, visited as the top level visits a leaf.
pub(crate) const PIXEL_MAX: usize = MAX_LEAF;

/// Per instance, the inclusive pixel rectangle `[x0, x1, y0, y1]` its box
/// may cover; `None` where no camera ray can enter it (empty, off-screen).
pub(crate) fn rects(cam: &Pinhole, boxes: &[Aabb], w: u32, h: u32) -> Vec<Option<[u32; 4]>> {
    let full = Some([0, w - 1, 0, h - 1]);
    let f = cam.forward.as_dvec3();
    let (r, u) = (cam.right.as_dvec3(), cam.up.as_dvec3());
    let (kx, ky) = (r.length(), u.length());
    let (r, u) = (r / kx, u / ky);
    let eye = cam.eye.as_dvec3();
    boxes
        .iter()
        .map(|b| {
            if !(b.min.cmple(b.max).all()) {
                return None;
            }
            let (lo, hi) = (b.min.as_dvec3(), b.max.as_dvec3());
            let (mut s0, mut s1) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for p in crate::geom::corners(lo, hi) {
                let v = p - eye;
                let a = v.dot(f);
                // Reaching to or behind the eye's plane: any ray may enter.
                if !(a > 1e-6 * v.length()) || !v.is_finite() {
                    return full;
                }
                let s = [v.dot(r) / (a * kx), v.dot(u) / (a * ky)];
                if !(s[0].is_finite() && s[1].is_finite()) {
                    return full;
                }
                for k in 0..2 {
                    s0[k] = s0[k].min(s[k]);
                    s1[k] = s1[k].max(s[k]);
                }
            }
            // Screen coordinate → pixel (`Pinhole::ray` inverted), widened.
            let px = |s: f64, n: u32, down: bool| {
                let m = 1e-5 * s.abs().max(1.0);
                let s = if down { s - m } else { s + m };
                (s + 1.0) * f64::from(n) * 0.5 - 0.5
            };
            let x0 = (px(s0[0], w, true).floor() - 1.0).max(0.0);
            let x1 = (px(s1[0], w, false).ceil() + 1.0).min(f64::from(w - 1));
            // Image y grows downwards: sy = 1 - (y + 0.5) * 2 / h.
            let y0 = (px(-s1[1], h, true).floor() - 1.0).max(0.0);
            let y1 = (px(-s0[1], h, false).ceil() + 1.0).min(f64::from(h - 1));
            (x0 <= x1 && y0 <= y1).then_some([x0 as u32, x1 as u32, y0 as u32, y1 as u32])
        })
        .collect()
}

/// The rectangles crossing row `y` as `(x0, x1, item)` (the instance's
/// box and id, from `boxes`), or `None` if more than [`ROW_MAX`] do.
pub(crate) fn row(
    rects: &[Option<[u32; 4]>],
    boxes: &[Aabb],
    y: u32,
) -> Option<Vec<(u32, u32, TlasNode)>> {
    let mut out = Vec::new();
    for (i, r) in rects.iter().enumerate() {
        if let Some([x0, x1, y0, y1]) = *r {
            if (y0..=y1).contains(&y) {
                if out.len() == ROW_MAX {
                    return None;
                }
                out.push((x0, x1, TlasNode::leaf(i as u32, boxes[i])));
            }
        }
    }
    Some(out)
}

/// The items of `row` whose rectangles cover any of the columns `x0..=x1`
/// (at most 32), into `out`, with the columns each covers as bits of
/// `cols` (bit `j`: column `x0 + j`), or `None` if more than [`PIXEL_MAX`]
/// do.
pub(crate) fn covering(
    row: &[(u32, u32, TlasNode)],
    x0: u32,
    x1: u32,
    out: &mut [TlasNode; PIXEL_MAX],
    cols: &mut [u32; PIXEL_MAX],
) -> Option<usize> {
    debug_assert!(x0 <= x1 && x1 - x0 < 32);
    let mut k = 0;
    for &(a, b, item) in row {
        if a <= x1 && x0 <= b {
            if k == PIXEL_MAX {
                return None;
            }
            out[k] = item;
            // Columns a.max(x0) ..= b.min(x1), as bits from x0.
            let (lo, hi) = (a.max(x0) - x0, b.min(x1) - x0);
            cols[k] = (u32::MAX >> (31 - hi)) & (u32::MAX << lo);
            k += 1;
        }
    }
    Some(k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Camera;
    use glam::Vec3;

    /// Every pixel whose camera ray enters a box lies in its rectangle.
    #[test]
    fn rectangles_cover_every_ray_that_enters_the_box() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let (w, h) = (64u32, 48u32);
        let (mut checked, mut culled) = (0, 0);
        for _ in 0..200 {
            let eye = Vec3::new(rnd() * 8.0 - 4.0, rnd() * 8.0 - 4.0, rnd() * 8.0 - 4.0);
            let cam = Pinhole::new(&Camera {
                eye,
                target: Vec3::ZERO,
                up: Vec3::Y,
                fov: 20.0 + rnd() * 100.0,
                width: w,
                height: h,
            });
            let c = Vec3::new(rnd() * 4.0 - 2.0, rnd() * 4.0 - 2.0, rnd() * 4.0 - 2.0);
            let e = Vec3::new(rnd(), rnd(), rnd()) * 1.5 + 0.01;
            let b = Aabb {
                min: c - e,
                max: c + e,
            };
            let rect = rects(&cam, &[b], w, h)[0];
            if rect != Some([0, w - 1, 0, h - 1]) {
                culled += 1;
            }
            for y in 0..h {
                for x in 0..w {
                    let (o, d) = cam.ray(x, y);
                    if b.hit(o, d.recip(), 0.0, f32::INFINITY).is_some() {
                        checked += 1;
                        let [x0, x1, y0, y1] = rect.expect("a hit box has a rectangle");
                        assert!(
                            (x0..=x1).contains(&x) && (y0..=y1).contains(&y),
                            "{x},{y} outside {rect:?}"
                        );
                    }
                }
            }
        }
        assert!(checked > 10_000, "{checked}");
        assert!(culled > 100, "{culled} of 200 boxes culled anything");
    }
}
