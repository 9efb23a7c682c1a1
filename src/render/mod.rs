//! Primary rays and hard shadows on the CPU (rayon): a pinhole camera, Lambert
//! shading with one shadow ray per light that can light the point, and a
//! linear RGB film written as PNG (sRGB) or EXR.

mod screen;
pub mod stats;
pub mod world;

use std::path::Path;

use anyhow::{Context, Result};
use glam::{DAffine3, Vec3};
use rayon::prelude::*;

use crate::scene::{Camera, Light};
use crate::trace::Shadow;
use world::{SceneHit, World};

/// One rendered frame, with what each pixel saw (for tests and reports).
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Linear RGB, row-major from the top left.
    pub color: Vec<Vec3>,
    /// Instance and triangle of each pixel's primary hit.
    pub hits: Vec<Option<(u32, u32)>>,
    /// Per pixel and light (`pixel * lights + light`): a shadow ray was
    /// traced and found the light blocked.
    pub shadowed: Vec<bool>,
    pub primary_rays: u64,
    pub shadow_rays: u64,
}

/// Camera ray directions (not normalised). The GPU backend makes the same
/// rays from these fields with the same operations: multiplications only,
/// which every Vulkan device rounds as the CPU does.
#[derive(Debug, Clone, Copy)]
pub struct Pinhole {
    pub(crate) eye: Vec3,
    pub(crate) forward: Vec3,
    pub(crate) right: Vec3,
    pub(crate) up: Vec3,
    /// `2 / width` and `2 / height`.
    pub(crate) pixel: [f32; 2],
}

impl Pinhole {
    pub fn new(c: &Camera) -> Pinhole {
        let forward = (c.target - c.eye).normalize();
        let right = forward.cross(c.up).normalize();
        let up = right.cross(forward);
        let tan = (c.fov.to_radians() * 0.5).tan();
        let aspect = c.width as f32 / c.height as f32;
        Pinhole {
            eye: c.eye,
            forward,
            right: right * tan * aspect,
            up: up * tan,
            pixel: [2.0 / c.width as f32, 2.0 / c.height as f32],
        }
    }

    /// The ray through the centre of pixel `(x, y)`.
    pub fn ray(&self, x: u32, y: u32) -> (Vec3, Vec3) {
        let sx = (x as f32 + 0.5) * self.pixel[0] - 1.0;
        let sy = 1.0 - (y as f32 + 0.5) * self.pixel[1];
        (self.eye, self.forward + self.right * sx + self.up * sy)
    }
}

/// The lit point of a hit: position, normal facing the ray's origin, and a
/// bound on the position's rounding error (world units).
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    pub point: Vec3,
    pub normal: Vec3,
    pub error: f32,
}

impl Surface {
    /// Where rays leaving the surface start: moved off the surface along the
    /// normal by the error bound, so they cannot meet the triangle they leave.
    pub fn spawn(&self) -> Vec3 {
        self.point + self.normal * (2.0 * self.error)
    }
}

/// Relative error per rounding step allowed for in [`World::surface`]: 16 ulps.
pub(crate) const ROUNDING: f32 = 16.0 * f32::EPSILON;

impl World<'_> {
    /// The point, facing normal and error bound of `hit` on a ray along `dir`.
    /// The point is interpolated in the asset's frame (where the triangle is
    /// exact) and carried to the world; the bound covers that interpolation
    /// and both transforms, scaled by the instance's stretch.
    pub fn surface(&self, hit: &SceneHit, dir: Vec3) -> Surface {
        self.surface_at(hit, dir, &self.to_world(hit.instance as usize))
    }

    /// [`Self::surface`] with the hit instance's [`World::to_world`] `m`
    /// (the renderer keeps the last one: neighbouring pixels mostly hit the
    /// same instance, and each costs an f64 inverse).
    pub fn surface_at(&self, hit: &SceneHit, dir: Vec3, m: &DAffine3) -> Surface {
        let (local, normal) = self.triangle(hit);
        let pl = local[0] + (local[1] - local[0]) * hit.u + (local[2] - local[0]) * hit.v;
        let point = m.transform_point3(pl.as_dvec3()).as_vec3();
        let m_local = local
            .iter()
            .fold(0.0f32, |m, v| m.max(v.abs().max_element()));
        let m_world = point
            .abs()
            .max_element()
            .max(m.translation.abs().max_element() as f32);
        // Largest stretch of the transform (Frobenius bound).
        let l = m.matrix3;
        let stretch =
            (l.x_axis.length_squared() + l.y_axis.length_squared() + l.z_axis.length_squared())
                .sqrt() as f32;
        let normal = if normal.dot(dir) > 0.0 {
            -normal
        } else {
            normal
        };
        Surface {
            point,
            normal,
            error: ROUNDING * (stretch * m_local + m_world),
        }
    }
}

/// Renders one frame of `world` as seen by `camera`.
pub fn render(world: &World, camera: &Camera, shadow: Shadow) -> Result<Frame> {
    let scene = world.scene();
    let cam = Pinhole::new(camera);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let nl = scene.lights.len();
    let mut color = vec![Vec3::ZERO; w * h];
    let mut hits = vec![None; w * h];
    // One row of shadow decisions per image row; without lights a row of
    // `w` placeholders keeps the rows zipped, and is dropped afterwards.
    let mut shadowed = vec![false; w * h * nl.max(1)];
    // Camera rays go to the few boxes their pixels' rectangles name (local
    // mode with the BVH; the list stays the thesis's method as it was).
    let culling = (world.mode == world::Mode::Local
        && world.tlas.kind() == crate::tlas::TlasKind::Bvh
        && w > 0
        && h > 0)
        .then(|| {
            let boxes = world.tlas.instance_boxes();
            let rects = screen::rects(&cam, &boxes, w as u32, h as u32);
            (boxes, rects)
        });
    let rows = color
        .par_chunks_mut(w)
        .zip(hits.par_chunks_mut(w))
        .zip(shadowed.par_chunks_mut(w * nl.max(1)))
        .enumerate()
        .map(|(y, ((color, hits), shadowed))| {
            let mut shadow_rays = 0u64;
            let mut last: Option<(u32, DAffine3)> = None;
            let row = culling
                .as_ref()
                .and_then(|(boxes, rects)| screen::row(rects, boxes, y as u32));
            let mut among = [bytemuck::Zeroable::zeroed(); screen::PIXEL_MAX];
            for x in 0..w {
                let (o, d) = cam.ray(x as u32, y as u32);
                let found = match row
                    .as_deref()
                    .and_then(|r| screen::at(r, x as u32, &mut among))
                {
                    Some(k) => world.closest_hit_among(o, d, 0.0, f32::INFINITY, &among[..k])?,
                    None => world.closest_hit(o, d, 0.0, f32::INFINITY)?,
                };
                let Some(hit) = found else {
                    color[x] = scene.background;
                    continue;
                };
                hits[x] = Some((hit.instance, hit.prim));
                let m = match last {
                    Some((i, m)) if i == hit.instance => m,
                    _ => world.to_world(hit.instance as usize),
                };
                last = Some((hit.instance, m));
                let s = world.surface_at(&hit, d, &m);
                let inst = &scene.instances[hit.instance as usize];
                let albedo = scene.materials[inst.material as usize];
                let mut c = albedo * scene.ambient;
                let origin = s.spawn();
                for (li, light) in scene.lights.iter().enumerate() {
                    let (to_light, tmax, light_in) = match *light {
                        Light::Point {
                            position,
                            power,
                            range,
                        } => {
                            let l = position - origin;
                            let d2 = l.length_squared();
                            if d2 > range * range {
                                continue;
                            }
                            (l, 1.0, power / d2)
                        }
                        Light::Directional { towards, radiance } => {
                            (towards, f32::INFINITY, radiance)
                        }
                    };
                    let cos = s.normal.dot(to_light.normalize_or_zero());
                    if cos <= 0.0 {
                        continue;
                    }
                    shadow_rays += 1;
                    if world.occluded(origin, to_light, 0.0, tmax, shadow)? {
                        shadowed[x * nl + li] = true;
                    } else {
                        c += albedo * light_in * cos;
                    }
                }
                color[x] = c;
            }
            Ok::<_, anyhow::Error>(shadow_rays)
        })
        .collect::<Result<Vec<u64>>>()
        .context("tracing a frame")?;
    shadowed.truncate(w * h * nl);
    Ok(Frame {
        width: camera.width,
        height: camera.height,
        color,
        hits,
        shadowed,
        primary_rays: (w * h) as u64,
        shadow_rays: rows.iter().sum(),
    })
}

/// Linear → sRGB-encoded 8-bit.
fn srgb8(x: f32) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let s = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Whether `path` names an EXR (else a PNG) image; other extensions are errors.
pub fn image_kind_is_exr(path: &Path) -> Result<bool> {
    match path.extension().map(|e| e.to_ascii_lowercase()) {
        Some(e) if e == "exr" => Ok(true),
        Some(e) if e == "png" => Ok(false),
        _ => anyhow::bail!("{}: images are written as .png or .exr", path.display()),
    }
}

/// How two frames of one scene and camera differ: pixels whose primary
/// hit differs, shadow decisions that differ, pixels whose colour differs
/// in any bit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameDiff {
    pub hits: usize,
    pub shadows: usize,
    pub colours: usize,
}

impl Frame {
    /// Compares with `other` pixel by pixel.
    ///
    /// # Panics
    /// If the frames differ in size or number of lights.
    pub fn diff(&self, other: &Frame) -> FrameDiff {
        assert_eq!(self.hits.len(), other.hits.len(), "frames of one size");
        assert_eq!(
            self.shadowed.len(),
            other.shadowed.len(),
            "frames of one scene"
        );
        let count = |n: usize, same: &dyn Fn(usize) -> bool| (0..n).filter(|&k| !same(k)).count();
        let bits = |c: Vec3| c.to_array().map(f32::to_bits);
        FrameDiff {
            hits: count(self.hits.len(), &|k| self.hits[k] == other.hits[k]),
            shadows: count(self.shadowed.len(), &|k| {
                self.shadowed[k] == other.shadowed[k]
            }),
            colours: count(self.color.len(), &|k| {
                bits(self.color[k]) == bits(other.color[k])
            }),
        }
    }

    /// The frame as 8-bit sRGB (in parallel: three `powf` a pixel are about
    /// 6% of a frame's tracing instructions in the dynamic scenes).
    pub fn to_srgb8(&self) -> Vec<[u8; 3]> {
        self.color
            .par_iter()
            .map(|c| [srgb8(c.x), srgb8(c.y), srgb8(c.z)])
            .collect()
    }

    /// Writes PNG (sRGB) or EXR (linear) by extension, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let exr = image_kind_is_exr(path)?;
        let (w, h) = (self.width, self.height);
        let mut bytes = std::io::Cursor::new(Vec::new());
        if exr {
            let data: Vec<f32> = self.color.iter().flat_map(|c| c.to_array()).collect();
            image::Rgb32FImage::from_raw(w, h, data)
                .expect("sized")
                .write_to(&mut bytes, image::ImageFormat::OpenExr)
        } else {
            let data: Vec<u8> = self.to_srgb8().into_iter().flatten().collect();
            image::RgbImage::from_raw(w, h, data)
                .expect("sized")
                .write_to(&mut bytes, image::ImageFormat::Png)
        }
        .with_context(|| format!("encoding {}", path.display()))?;
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        crate::format::write_atomic(path, bytes.get_ref())
            .with_context(|| format!("writing {}", path.display()))
    }
}
