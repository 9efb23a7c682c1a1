//! Ray sets that measure a tracer on one asset: pinhole views of its bounds
//! and shadow rays from their hits to a light. The benchmarks and
//! `lsbake tune` trace these, so their numbers are of the same rays.

use glam::Vec3;

use crate::trace::Ray;

/// Rays through the centres of a `w × h` image from `eye` along
/// `forward + right·x + up·y` (`x`, `y` in ±tan(fov/2), times the aspect
/// for `x`; `fov` vertical, in degrees).
pub fn pinhole_rays(
    eye: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    fov: f32,
    w: u32,
    h: u32,
) -> Vec<Ray> {
    let th = (fov.to_radians() * 0.5).tan();
    let aspect = w as f32 / h as f32;
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let sx = ((x as f32 + 0.5) / w as f32 * 2.0 - 1.0) * th * aspect;
            let sy = (1.0 - (y as f32 + 0.5) / h as f32 * 2.0) * th;
            out.push(Ray::new(eye, (forward + right * sx + up * sy).normalize()));
        }
    }
    out
}

/// Rays over a `w × h` image looking at the bounds `lo..hi` along the unit
/// vector `towards` (40° vertical field of view, the bounds' sphere a little
/// taller than the frame; up is +y, or +z when looking along ±y).
pub fn view_rays(lo: Vec3, hi: Vec3, towards: Vec3, w: u32, h: u32) -> Vec<Ray> {
    let c = (lo + hi) * 0.5;
    let r = (hi - lo).length() * 0.5;
    let eye = c - towards * (r / 20f32.to_radians().tan() * 0.8);
    let up = if towards.y.abs() > 0.9 {
        Vec3::Z
    } else {
        Vec3::Y
    };
    let right = towards.cross(up).normalize();
    pinhole_rays(eye, towards, right, right.cross(towards), 40.0, w, h)
}

/// The front view of the benchmarks: [`view_rays`] along −z.
pub fn camera_rays(lo: Vec3, hi: Vec3, w: u32, h: u32) -> Vec<Ray> {
    view_rays(lo, hi, Vec3::NEG_Z, w, h)
}

/// The six axis views of [`view_rays`], one after another.
pub fn six_views(lo: Vec3, hi: Vec3, w: u32, h: u32) -> Vec<Ray> {
    [
        Vec3::NEG_Z,
        Vec3::Z,
        Vec3::NEG_X,
        Vec3::X,
        Vec3::NEG_Y,
        Vec3::Y,
    ]
    .into_iter()
    .flat_map(|d| view_rays(lo, hi, d, w, h))
    .collect()
}

/// The point light of the shadow rays: above, left and behind the bounds, so
/// that many shadow rays are blocked.
pub fn light(lo: Vec3, hi: Vec3) -> Vec3 {
    (lo + hi) * 0.5 + Vec3::new(-1.0, 2.0, -0.5) * (hi - lo).length()
}

/// The shadow ray from the hit at `t` on `r` to `light`: a segment that
/// starts `eps` (a length) off the surface and ends at the light.
pub fn shadow_ray(r: &Ray, t: f32, light: Vec3, eps: f32) -> Ray {
    let p = r.origin + r.dir * t;
    let d = light - p;
    Ray {
        origin: p,
        dir: d,
        tmin: eps / d.length(),
        tmax: 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_views_look_at_the_bounds_from_six_sides() {
        let (lo, hi) = (Vec3::new(-1.0, 0.0, 2.0), Vec3::new(3.0, 1.0, 2.5));
        let c = (lo + hi) * 0.5;
        let (w, h) = (8, 6);
        let rays = six_views(lo, hi, w, h);
        assert_eq!(rays.len(), 6 * 48);
        let mut sides = vec![];
        for view in rays.chunks(48) {
            let eye = view[0].origin;
            assert!(view.iter().all(|r| r.origin == eye));
            // The four central pixels' rays surround the direction to the centre.
            let mid: Vec3 = [(3, 2), (4, 2), (3, 3), (4, 3)]
                .map(|(x, y)| view[y * 8 + x].dir)
                .into_iter()
                .sum();
            assert!(mid.normalize().dot((c - eye).normalize()) > 0.9999);
            sides.push((eye - c).normalize());
        }
        for (i, a) in sides.iter().enumerate() {
            for b in &sides[i + 1..] {
                assert!(a.dot(*b) < 0.5, "two views from one side");
            }
        }
        // The benchmarks' front view, bit for bit: from +z, right +x, up +y.
        let r = (hi - lo).length() * 0.5;
        let eye = c + Vec3::new(0.0, 0.0, r / 20f32.to_radians().tan() * 0.8);
        let front = pinhole_rays(eye, Vec3::NEG_Z, Vec3::X, Vec3::Y, 40.0, w, h);
        assert_eq!(camera_rays(lo, hi, w, h), front);
        assert_eq!(&rays[..48], &front[..]);
    }
}
