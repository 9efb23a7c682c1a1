//! Ray sets shared by the benchmarks, so every bench traces the same rays.
#![allow(dead_code)]

use std::path::PathBuf;

use glam::Vec3;
use linespace::trace::Ray;

/// The real mesh `name` in `../shared/data` (the benchmarks need it).
pub fn data(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(name);
    assert!(
        p.exists(),
        "{} is missing (the benchmarks need ../shared/data)",
        p.display()
    );
    p
}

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

/// Camera rays over a `w × h` image looking at the bounds `lo..hi` from the
/// front (−z view, 40° vertical field of view, the bounds' sphere a little
/// taller than the frame).
pub fn camera_rays(lo: Vec3, hi: Vec3, w: u32, h: u32) -> Vec<Ray> {
    let c = (lo + hi) * 0.5;
    let r = (hi - lo).length() * 0.5;
    let eye = c + Vec3::new(0.0, 0.0, r / 20f32.to_radians().tan() * 0.8);
    pinhole_rays(eye, Vec3::NEG_Z, Vec3::X, Vec3::Y, 40.0, w, h)
}

/// The point light of the shadow rays: above, left and behind the bounds, so
/// that many shadow rays are blocked.
pub fn light(lo: Vec3, hi: Vec3) -> Vec3 {
    (lo + hi) * 0.5 + Vec3::new(-1.0, 2.0, -0.5) * (hi - lo).length()
}
