//! Primary rays and hard shadows on the CPU (rayon): a pinhole camera, Lambert
//! shading with one shadow ray per light that can light the point, and a
//! linear RGB film written as PNG (sRGB) or EXR. Rows traced in full send
//! their camera rays eight neighbours together.

mod screen;
pub mod stats;
pub mod world;

use std::path::Path;

use anyhow::{Context, Result};
use glam::{DAffine3, Vec3};
use rayon::prelude::*;

use crate::scene::{Camera, Light};
use crate::tlas::{Aabb, Tlas, TlasKind};
use crate::trace::{Shadow, PACKET};
use world::{Instances, Mode, SceneHit, World};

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
    /// Camera and shadow rays traced (not those of reused pixels).
    pub primary_rays: u64,
    pub shadow_rays: u64,
    /// Pixels whose hit was copied from the frame before (see
    /// [`Sequence`]), and shadow decisions copied with them.
    pub reused_pixels: u64,
    pub reused_shadow_rays: u64,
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
        let stretch = stretch(m);
        let normal = if normal.dot(dir) > 0.0 {
            -normal
        } else {
            normal
        };
        Surface {
            point,
            normal,
            error: point_error(stretch as f32, m_local, m_world),
        }
    }
}

/// The rounding bound of a lit point ([`Surface::error`]) on an instance of
/// largest stretch `stretch` (the Frobenius norm of its asset → world
/// matrix), at asset coordinates of magnitude `m_local` and world ones of
/// `m_world` (the point's or the translation's, the larger).
pub(crate) fn point_error(stretch: f32, m_local: f32, m_world: f32) -> f32 {
    ROUNDING * (stretch * m_local + m_world)
}

/// Frobenius norm of `m`'s linear part: a bound on how far it stretches.
pub(crate) fn stretch(m: &DAffine3) -> f64 {
    let l = m.matrix3;
    (l.x_axis.length_squared() + l.y_axis.length_squared() + l.z_axis.length_squared()).sqrt()
}

/// Renders one frame of `world` as seen by `camera`.
pub fn render(world: &World, camera: &Camera, shadow: Shadow) -> Result<Frame> {
    Ok(trace(world, camera, shadow, false, None, false)?.frame)
}

/// The frames of an animation of one world seen by one camera, each
/// rendered after the last. With `reuse`, a frame takes from the one
/// before what no moving instance can have changed: a pixel's hit where
/// no moving instance's screen rectangle (last frame's or this one's)
/// covers the pixel, else, where that hit was on a static instance, it
/// traces only the moving instances, up to the hit (their top level turns
/// away a ray that misses their boxes now; a box it met only last frame
/// held no nearer hit then); a shadow decision of the same
/// lit point where no moving box is on the shadow ray, else, where the
/// light was reached, it traces only the moving instances. Static
/// instances answer every ray as they did, and ties go to the lower
/// instance either way, so each frame is the one [`render`] makes, bit for
/// bit. Local mode with the BVH only (the mode whose rectangles decide
/// which instances a camera ray visits); the camera and shadow mode must
/// stay the same (a change turns reuse off for that frame), and the lights
/// do, being the world's scene's.
pub struct Sequence {
    reuse: bool,
    /// The last frame. The next is written over it: in place where it
    /// reuses it (a pixel that nothing changed keeps its colour, hit and lit
    /// point where they are; only its shadow decisions are written again,
    /// unchanged), else as a fresh frame in its buffers (new ones, zeroed on one thread
    /// and page-faulted in, cost a reusing frame of the dynamic scenes
    /// 1.3–2.1 ms of its 47–52 on 2 threads, in a slow phase).
    last: Option<Kept>,
}

/// A frame and what the next one needs to reuse its pixels.
struct Kept {
    frame: Frame,
    camera: Camera,
    shadow: Shadow,
    /// Per pixel with a hit: see [`Lit`].
    lit: Vec<Lit>,
    moving: Vec<Moving>,
}

/// A moving instance's box and screen rectangle in one frame.
struct Moving {
    id: u32,
    bounds: Aabb,
    rect: Option<[u32; 4]>,
}

/// What a frame needs to reuse the one before (whose pixels it is written
/// over): what moved can only have changed the rays that meet a moving
/// instance's box, then or now.
struct Reuse {
    /// The moving instances' screen rectangles, then and now.
    rects: Vec<[u32; 4]>,
    /// A top level over their boxes, each the union of then and now, for
    /// shadow rays (a camera ray in a rectangle goes straight to `now`:
    /// the slab tests here would only repeat its top level's).
    blockers: Tlas,
    /// The moving instances now.
    now: Instances,
}

impl Sequence {
    pub fn new(reuse: bool) -> Sequence {
        Sequence { reuse, last: None }
    }

    /// Whether frames of `world` after the first reuse pixels: asked
    /// for, local mode, the BVH.
    pub fn reuses(&self, world: &World) -> bool {
        self.reuse && world.mode == Mode::Local && world.tlas.kind() == TlasKind::Bvh
    }

    /// Renders `world` at its current frame; the frame stays here until
    /// the next call.
    pub fn render(&mut self, world: &World, camera: &Camera, shadow: Shadow) -> Result<&Frame> {
        let reuses = self.reuses(world);
        let last = self.last.take();
        let usable = last.as_ref().is_some_and(|k| {
            reuses && k.lit.len() == k.frame.hits.len() && k.camera == *camera && k.shadow == shadow
        });
        let kept = trace(world, camera, shadow, reuses, last, usable)?;
        Ok(&self.last.insert(kept).frame)
    }
}

/// Where a hit pixel's shadow rays start, the normal that lights it, and
/// the hit's distance along the camera ray.
#[derive(Clone, Copy, Default)]
struct Lit {
    origin: Vec3,
    normal: Vec3,
    t: f32,
}

/// The ray from `origin` towards `light` (direction, `tmax`) and the
/// light arriving there; `None` beyond a point light's range.
fn towards(light: &Light, origin: Vec3) -> Option<(Vec3, f32, Vec3)> {
    match *light {
        Light::Point {
            position,
            power,
            range,
        } => {
            let l = position - origin;
            let d2 = l.length_squared();
            (d2 <= range * range).then(|| (l, 1.0, power / d2))
        }
        Light::Directional { towards, radiance } => Some((towards, f32::INFINITY, radiance)),
    }
}

/// Renders a frame over the buffers of `old` (a frame no longer needed);
/// with `reuse`, `old` is the frame before (same camera, lights and shadow
/// mode), and the new one keeps of it what [`Sequence`] allows, writing
/// only the pixels that change. With `keep`, each pixel's lit point is
/// kept too, which only a next frame that reuses needs (writing it costs a
/// frame about 1%).
fn trace(
    world: &World,
    camera: &Camera,
    shadow: Shadow,
    keep: bool,
    old: Option<Kept>,
    reuse: bool,
) -> Result<Kept> {
    let scene = world.scene();
    let cam = Pinhole::new(camera);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let nl = scene.lights.len();
    let (mut color, mut hits, mut lit, mut shadowed, was_moving) =
        old.map_or_else(Default::default, |o| {
            (
                o.frame.color,
                o.frame.hits,
                o.lit,
                o.frame.shadowed,
                o.moving,
            )
        });
    // A fresh frame writes every pixel's colour, hit and shadow decisions,
    // and its lit point where it has a hit (the only ones read); one that
    // reuses writes what changes.
    sized(&mut color, w * h, Vec3::ZERO);
    sized(&mut hits, w * h, None);
    // Not kept: one placeholder per row keeps the rows zipped.
    let lit_row = if keep { w } else { 1 };
    sized(&mut lit, lit_row * h, Lit::default());
    // One row of shadow decisions per image row; without lights a row of
    // `w` placeholders keeps the rows zipped, and is dropped afterwards.
    sized(&mut shadowed, w * h * nl.max(1), false);
    // Camera rays go to the few boxes their pixels' rectangles name (local
    // mode with the BVH; the list stays the thesis's method as it was).
    let culling =
        (world.mode == Mode::Local && world.tlas.kind() == TlasKind::Bvh && w > 0 && h > 0).then(
            || {
                let boxes = world.tlas.instance_boxes();
                let rects = screen::rects(&cam, &boxes, w as u32, h as u32);
                (boxes, rects)
            },
        );
    let moving: Vec<Moving> = culling
        .as_ref()
        .map(|(boxes, rects)| {
            (scene.instances.iter().enumerate())
                .filter(|(_, inst)| inst.motion.is_some())
                .map(|(i, _)| Moving {
                    id: i as u32,
                    bounds: boxes[i],
                    rect: rects[i],
                })
                .collect()
        })
        .unwrap_or_default();
    // A frame of the same world (the same instances move) with the BVH.
    let reuse = (reuse
        && culling.is_some()
        && (was_moving.iter().map(|m| m.id)).eq(moving.iter().map(|m| m.id)))
    .then(|| {
        // A ray that enters a box then or now enters their union (the
        // slab test is monotone).
        let unions: Vec<Aabb> = (was_moving.iter().zip(&moving))
            .map(|(a, b)| a.bounds.union(b.bounds))
            .collect();
        let now: Vec<Aabb> = moving.iter().map(|m| m.bounds).collect();
        Reuse {
            rects: (was_moving.iter().chain(&moving))
                .filter_map(|m| m.rect)
                .collect(),
            blockers: Tlas::build(TlasKind::Bvh, &unions),
            now: Instances::new(moving.iter().map(|m| m.id).collect(), &now),
        }
    });
    let rows = color
        .par_chunks_mut(w)
        .zip(hits.par_chunks_mut(w))
        .zip(lit.par_chunks_mut(lit_row))
        .zip(shadowed.par_chunks_mut(w * nl.max(1)))
        .enumerate()
        .map(|(y, (((color, hits), lit), shadowed))| {
            let (mut shadow_rays, mut reused, mut reused_shadow) = (0u64, 0u64, 0u64);
            let mut last: Option<(u32, DAffine3)> = None;
            let row = culling
                .as_ref()
                .and_then(|(boxes, rects)| screen::row(rects, boxes, y as u32));
            // The moving rectangles' spans over this row (`None`: too many,
            // nothing here is reused).
            let spans = reuse.as_ref().and_then(|r| {
                let spans: Vec<(u32, u32)> = (r.rects.iter())
                    .filter(|q| (q[2]..=q[3]).contains(&(y as u32)))
                    .map(|q| (q[0], q[1]))
                    .collect();
                (spans.len() <= screen::ROW_MAX).then_some((r, spans))
            });
            let mut among = [bytemuck::Zeroable::zeroed(); screen::PIXEL_MAX];
            let mut cols = [0u32; screen::PIXEL_MAX];
            // A row that reuses nothing traces its camera rays first, eight
            // neighbours together where the boxes their rectangles name are
            // few enough (`None`: the pixel's own ray answers).
            let mut eight: Vec<Option<Option<SceneHit>>> = Vec::new();
            if let (Some(r), None) = (row.as_deref(), &spans) {
                let mut answers = Vec::with_capacity(PACKET);
                eight.resize(w, None);
                for (x, e) in eight.chunks_exact_mut(PACKET).enumerate() {
                    let x = x * PACKET;
                    let last = (x + PACKET - 1) as u32;
                    let Some(n) = screen::covering(r, x as u32, last, &mut among, &mut cols) else {
                        continue;
                    };
                    let rays: [(Vec3, Vec3); PACKET] =
                        std::array::from_fn(|j| cam.ray((x + j) as u32, y as u32));
                    if let Some(hits) = world.closest_hits_among(
                        &rays.map(|r| r.0),
                        &rays.map(|r| r.1),
                        &among[..n],
                        &cols[..n],
                        &mut answers,
                    ) {
                        for (e, h) in e.iter_mut().zip(hits) {
                            *e = Some(h);
                        }
                    }
                }
            }
            for x in 0..w {
                // Made only where it is traced or shades a hit: most pixels
                // of a reusing frame keep theirs.
                let ray = || cam.ray(x as u32, y as u32);
                // The previous frame's hit and lit point where this pixel
                // still sees them (its shadow decisions are then reused per
                // light), or the camera ray's answer where only moving
                // instances needed tracing.
                let (mut kept, mut found, mut before) = (None, None, None);
                if let Some((r, spans)) = &spans {
                    // The frame before's, which this one is written over.
                    let (was, l) = (hits[x], lit[x]);
                    let was_static =
                        was.is_none_or(|(i, _)| scene.instances[i as usize].motion.is_none());
                    if !spans
                        .iter()
                        .any(|&(x0, x1)| (x0..=x1).contains(&(x as u32)))
                    {
                        // No moving box, then or now, is on the camera ray.
                        reused += 1;
                        kept = Some(was.map(|h| (h, l)));
                    } else if was_static {
                        // Only a moving instance can come nearer than the
                        // static hit (ties: the lower instance, as always).
                        let tmax = if was.is_some() { l.t } else { f32::INFINITY };
                        let (o, d) = ray();
                        let h = world.closest_hit_of(&r.now, o, d, 0.0, tmax)?;
                        match (h, was) {
                            (Some(h), Some((i, _)))
                                if h.t < l.t || (h.t == l.t && h.instance < i) =>
                            {
                                found = Some(Some(h))
                            }
                            (h, None) => found = Some(h),
                            (_, Some(was)) => kept = Some(Some((was, l))),
                        }
                    }
                    if matches!(kept, Some(Some(_))) {
                        before = Some(r);
                    }
                }
                let ((instance, prim), l) = match kept {
                    Some(Some(kept)) => kept,
                    // The background, as in the frame before.
                    Some(None) => continue,
                    None => {
                        let (o, d) = ray();
                        let found = match found.or_else(|| eight.get(x).copied().flatten()) {
                            Some(found) => found,
                            None => match row.as_deref().and_then(|r| {
                                screen::covering(r, x as u32, x as u32, &mut among, &mut cols)
                            }) {
                                Some(k) => world.closest_hit_among(
                                    o,
                                    d,
                                    0.0,
                                    f32::INFINITY,
                                    &among[..k],
                                )?,
                                None => world.closest_hit(o, d, 0.0, f32::INFINITY)?,
                            },
                        };
                        let Some(hit) = found else {
                            color[x] = scene.background;
                            hits[x] = None;
                            shadowed[x * nl..(x + 1) * nl].fill(false);
                            continue;
                        };
                        let m = match last {
                            Some((i, m)) if i == hit.instance => m,
                            _ => world.to_world(hit.instance as usize),
                        };
                        last = Some((hit.instance, m));
                        let s = world.surface_at(&hit, d, &m);
                        let l = Lit {
                            origin: s.spawn(),
                            normal: s.normal,
                            t: hit.t,
                        };
                        ((hit.instance, hit.prim), l)
                    }
                };
                // A pixel that keeps its hit and lit point keeps its colour
                // unless a shadow decision is traced anew.
                let mut changed = before.is_none();
                if changed {
                    hits[x] = Some((instance, prim));
                    if keep {
                        lit[x] = l;
                    }
                }
                let albedo = scene.materials[scene.instances[instance as usize].material as usize];
                let mut c = albedo * scene.ambient;
                for (li, light) in scene.lights.iter().enumerate() {
                    let slot = x * nl + li;
                    let Some((to_light, tmax, light_in)) = towards(light, l.origin) else {
                        shadowed[slot] = false;
                        continue;
                    };
                    let cos = l.normal.dot(to_light.normalize_or_zero());
                    if cos <= 0.0 {
                        shadowed[slot] = false;
                        continue;
                    }
                    let q = (l.origin, to_light, 0.0, tmax);
                    // The same lit point traced this ray last frame: its
                    // answer stands where no moving box is on it, and where
                    // it was lit only a moving instance can block it now.
                    let blocked = match before {
                        Some(r) if !r.blockers.any(q.0, q.1, q.2, q.3, |_| true) => {
                            reused_shadow += 1;
                            shadowed[slot]
                        }
                        Some(r) if !shadowed[slot] => {
                            shadow_rays += 1;
                            changed = true;
                            world.occluded_of(&r.now, q.0, q.1, q.2, q.3, shadow)?
                        }
                        _ => {
                            shadow_rays += 1;
                            changed = true;
                            world.occluded(q.0, q.1, q.2, q.3, shadow)?
                        }
                    };
                    shadowed[slot] = blocked;
                    if !blocked {
                        c += albedo * light_in * cos;
                    }
                }
                if changed {
                    color[x] = c;
                }
            }
            Ok::<_, anyhow::Error>([shadow_rays, reused, reused_shadow])
        })
        .collect::<Result<Vec<[u64; 3]>>>()
        .context("tracing a frame")?;
    shadowed.truncate(w * h * nl);
    let sum = |k: usize| rows.iter().map(|r| r[k]).sum::<u64>();
    Ok(Kept {
        frame: Frame {
            width: camera.width,
            height: camera.height,
            color,
            hits,
            shadowed,
            primary_rays: (w * h) as u64 - sum(1),
            shadow_rays: sum(0),
            reused_pixels: sum(1),
            reused_shadow_rays: sum(2),
        },
        camera: *camera,
        shadow,
        lit: if keep { lit } else { Vec::new() },
        moving,
    })
}

/// Resizes `v` to `n` elements (new ones `x`); one that must grow is built
/// anew in parallel: the first write to each page faults it in, which on
/// one thread cost a 640×480 frame's setup 12–15 ms (5.6–11 ms on two).
fn sized<T: Clone + Send + Sync>(v: &mut Vec<T>, n: usize, x: T) {
    if v.capacity() < n {
        *v = Vec::new();
        v.par_extend(rayon::iter::repeat_n(x, n));
    } else {
        v.resize(n, x);
    }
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

/// About the peak memory a `w`×`h` render with `lights` lights needs, by
/// peak RSS at 1024² and 2048²: per pixel 32 bytes for one PNG frame of
/// the default scene (two lights), 50 with EXR, and 59 for PNG frames of
/// `scenes/dynamic-bunnies.ron` (one light) that reuse the one before
/// (written over it); each light holds a shadow decision, a byte, per
/// pixel. Rounded up.
pub fn frame_memory(w: u32, h: u32, lights: usize, reuse: bool, exr: bool) -> u64 {
    let per_pixel = if reuse { 60 } else { 34 } + lights as u64 + if exr { 28 } else { 0 };
    u64::from(w) * u64::from(h) * per_pixel
}

/// Refuses a render whose [`frame_memory`] exceeds `available` (where
/// known), before any work.
pub fn check_frame_memory(
    w: u32,
    h: u32,
    lights: usize,
    reuse: bool,
    exr: bool,
    available: Option<u64>,
) -> Result<()> {
    let need = frame_memory(w, h, lights, reuse, exr);
    match available {
        Some(m) if need > m => {
            let (need, m) = crate::bake::distinct_bytes(need, m);
            anyhow::bail!(
                "{w}x{h} needs about {need} of memory, more than the {m} available; lower the resolution"
            )
        }
        _ => Ok(()),
    }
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
        crate::output::write(path, bytes.get_ref())
            .with_context(|| format!("writing {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::check_frame_memory;

    #[test]
    fn renders_beyond_the_memory_available_are_refused() {
        let gib = 1u64 << 30;
        assert!(check_frame_memory(640, 480, 2, true, true, Some(gib)).is_ok());
        let e = check_frame_memory(32768, 32768, 2, false, false, Some(16 * gib)).unwrap_err();
        assert!(format!("{e}").contains("lower the resolution"), "{e}");
        assert!(check_frame_memory(32768, 32768, 2, false, false, None).is_ok());
        // Frames that reuse the one before need about twice as much.
        assert!(check_frame_memory(8192, 8192, 2, false, false, Some(3 * gib)).is_ok());
        assert!(check_frame_memory(8192, 8192, 2, true, false, Some(3 * gib)).is_err());
        // A byte a pixel per light: 64 lights make 8192² need 4 GiB more.
        assert!(check_frame_memory(8192, 8192, 66, false, false, Some(6 * gib)).is_err());
    }
}
