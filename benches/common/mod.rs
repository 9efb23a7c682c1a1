//! Ray sets shared by the benchmarks, so every bench traces the same rays.
#![allow(dead_code)]

use glam::Vec3;
use linespace::trace::Ray;

/// Camera rays over a `w × h` image looking at the bounds `lo..hi` from the
/// front (−z view, 40° vertical field of view, the bounds' sphere a little
/// taller than the frame).
pub fn camera_rays(lo: Vec3, hi: Vec3, w: u32, h: u32) -> Vec<Ray> {
    let c = (lo + hi) * 0.5;
    let r = (hi - lo).length() * 0.5;
    let fov = 40f32.to_radians();
    let eye = c + Vec3::new(0.0, 0.0, r / (fov * 0.5).tan() * 0.8);
    let th = (fov * 0.5).tan();
    let aspect = w as f32 / h as f32;
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let sx = ((x as f32 + 0.5) / w as f32 * 2.0 - 1.0) * th * aspect;
            let sy = (1.0 - (y as f32 + 0.5) / h as f32 * 2.0) * th;
            out.push(Ray::new(eye, Vec3::new(sx, sy, -1.0).normalize()));
        }
    }
    out
}

/// The point light of the shadow rays: above, left and behind the bounds, so
/// that many shadow rays are blocked.
pub fn light(lo: Vec3, hi: Vec3) -> Vec3 {
    (lo + hi) * 0.5 + Vec3::new(-1.0, 2.0, -0.5) * (hi - lo).length()
}
