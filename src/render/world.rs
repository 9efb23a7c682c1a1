//! Ray queries against a whole scene at one frame.
//!
//! `Local` (the product): every instance is an oriented bounding box over its
//! shared baked asset; a world ray that the top level sends to an instance is
//! carried into the asset's frame by the inverse affine transform and traced
//! there. Affine maps keep the ray parameter, so `t` compares across
//! instances unchanged. `Global` (the baseline): every instance's triangles
//! are flattened into world space and baked into one N-tree over the scene.
//! `Brute`: every triangle of every instance, no structure.

use std::borrow::Cow;
use std::time::Instant;

use anyhow::{Context, Result};
use glam::{DAffine3, DVec3, Vec3};
use rayon::prelude::*;

use crate::bake::{self, Baked, Params};
use crate::format::Asset;
use crate::geom::RayError;
use crate::scene::{Placed, Scene};
use crate::solid::SolidShafts;
use crate::tlas::{Aabb, Tlas, TlasKind, TlasNode, MAX_LEAF, WIDEN};
use crate::trace::{Accel, Hit, Ray, Shadow, Tracer, PACKET};

/// Which structure answers scene queries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    #[default]
    Local,
    Global,
    Brute,
}

/// A closest hit in the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneHit {
    pub t: f32,
    pub instance: u32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

/// The flattened scene of the global baseline.
pub struct GlobalBake {
    pub baked: Baked,
    /// First global triangle of each instance (and the total at the end).
    pub first: Vec<u32>,
    pub seconds: f64,
}

/// Everything a frame's queries need, rebuilt or refitted per frame.
pub struct World<'a> {
    pub mode: Mode,
    scene: &'a Scene,
    /// Per instance; a scene where nothing moves lends its own.
    pub placed: Cow<'a, [Placed]>,
    pub tlas: Tlas,
    /// Rays whose origin's coordinates are at most this in magnitude are
    /// carried into an instance's frame in f32: the top level's boxes are
    /// padded for them.
    reach: f32,
    frame: f64,
    global: Option<GlobalBake>,
    /// Solid root shafts per asset (global mode: of the global asset), built
    /// only for [`Shadow::Solid`].
    solid: Option<Vec<SolidShafts>>,
    /// A line-space tracer per asset, made once: making it from the file's
    /// header per (ray, instance) visit cost 1.6% of a frame's instructions.
    tracers: Vec<Tracer<'a>>,
}

/// Places every instance of `scene` at `frame`; an instance whose motion
/// makes its transform singular or not finite there is an error.
pub fn place(scene: &Scene, frame: f64) -> Result<Vec<Placed>> {
    // Exactly sized (collecting a `Result` cannot know the length).
    let mut placed = Vec::with_capacity(scene.instances.len());
    for k in 0..scene.instances.len() {
        placed.push(placed_at(scene, k, frame)?);
    }
    Ok(placed)
}

/// Instance `k` placed at `frame`; an error names the scene, instance and
/// frame.
fn placed_at(scene: &Scene, k: usize, frame: f64) -> Result<Placed> {
    scene.placed_at(k, frame).map_err(|e| {
        anyhow::anyhow!(
            "{}: instance {k} at frame {frame}: {e}",
            scene.path.display()
        )
    })
}

/// Checks that every moving instance can be placed at frames `1..frames`
/// (frame 0 is the scene's own placement), so that a render fails before
/// its first frame rather than at the one that cannot be placed.
pub fn check_frames(scene: &Scene, frames: u32) -> Result<()> {
    for k in (0..scene.instances.len()).filter(|&k| scene.instances[k].motion.is_some()) {
        for f in 1..frames {
            placed_at(scene, k, f64::from(f))?;
        }
    }
    Ok(())
}

/// The top level's box of each of `placed` (index = instance) and the
/// reach they are padded for (see [`Placed::carry_box`]): the largest
/// coordinate of the eye or of any point a shadow ray leaves from (a
/// surface point in an instance's box, moved off it by
/// [`crate::render::Surface::spawn`]), so every camera and shadow ray is
/// carried in f32; a ray from farther is carried in f64 (`World::local_ray`).
fn boxes(scene: &Scene, placed: &[Placed]) -> (Vec<Aabb>, f32) {
    let mut reach = scene.camera.eye.abs().max_element();
    let exact: Vec<(Aabb, DAffine3)> = (scene.instances.iter().zip(placed))
        .map(|(i, p)| {
            let asset = &scene.assets[i.asset as usize].asset;
            let m = p.to_world();
            let b = p.world_box_by(asset, &m);
            let h = asset.header();
            let m_local = Vec3::from(h.bounds_min)
                .abs()
                .max(Vec3::from(h.bounds_max).abs());
            let m_world = b.magnitude().max(m.translation.abs().max_element() as f32);
            let error = crate::render::point_error(
                crate::render::stretch(&m) as f32,
                m_local.max_element(),
                m_world,
            );
            // The spawn's own rounding: 2⁻²⁰ relative, far above f32's.
            reach = reach.max((b.magnitude() + 2.0 * error) * (1.0 + 1.0 / 1048576.0));
            (b, m)
        })
        .collect();
    let padded = (exact.iter().zip(placed))
        .map(|((b, m), p)| p.carry_box(*b, f64::from(reach), m))
        .collect();
    (padded, reach)
}

/// Bakes every placed instance's triangles, in world space, into one line
/// space in memory (not bound by a file's size). `on_phase` hears each
/// phase's name as it starts (for progress display).
pub fn bake_global(
    scene: &Scene,
    frame: f64,
    params: Params,
    on_phase: &mut dyn FnMut(&str),
) -> Result<GlobalBake> {
    let t = Instant::now();
    let placed = place(scene, frame)?;
    let mut first = Vec::with_capacity(scene.instances.len() + 1);
    let mut total = 0u64;
    for inst in &scene.instances {
        first.push(u32::try_from(total).ok());
        total += scene.assets[inst.asset as usize]
            .asset
            .view()
            .triangles()
            .len() as u64;
    }
    let (Some(first), Ok(count)) = (
        first
            .into_iter()
            .chain([u32::try_from(total).ok()])
            .collect::<Option<Vec<u32>>>(),
        usize::try_from(total),
    ) else {
        anyhow::bail!(
            "the flattened scene has {total} triangles, more than the {} that 32-bit indices address",
            u32::MAX
        );
    };
    on_phase(&format!(
        "global line space: flattening {} instances ({total} triangles)",
        scene.instances.len()
    ));
    // Each instance's triangles transformed where they go, in parallel.
    // Dropped triangles are stored as zeros: they stay degenerate here, so
    // global indices line up with each asset's.
    let mut triangles = vec![[0.0f32; 9]; count];
    let mut rest = triangles.as_mut_slice();
    let mut parts = Vec::with_capacity(scene.instances.len());
    for (inst, p) in scene.instances.iter().zip(&placed) {
        let v = scene.assets[inst.asset as usize].asset.view();
        let (part, tail) = rest.split_at_mut(v.triangles().len());
        parts.push((part, v.triangles(), p.to_world()));
        rest = tail;
    }
    parts.into_par_iter().for_each(|(part, src, m)| {
        part.par_iter_mut().zip(src).for_each(|(out, t)| {
            for k in 0..3 {
                let p = DVec3::new(t[3 * k].into(), t[3 * k + 1].into(), t[3 * k + 2].into());
                out[3 * k..3 * k + 3].copy_from_slice(&m.transform_point3(p).as_vec3().to_array());
            }
        });
    });
    let (baked, _) = bake::bake_in_memory(triangles, params, &mut |phase| {
        on_phase(&format!("global line space: {phase}"))
    })
    .context("baking the global line space")?;
    Ok(GlobalBake {
        baked,
        first,
        seconds: t.elapsed().as_secs_f64(),
    })
}

impl<'a> World<'a> {
    /// A world for `scene` at `frame`. `global` is the flattened bake, needed
    /// (only) for [`Mode::Global`].
    pub fn new(
        scene: &'a Scene,
        mode: Mode,
        tlas: TlasKind,
        frame: f64,
        global: Option<GlobalBake>,
    ) -> Result<World<'a>> {
        let placed = if scene.is_static() {
            Cow::Borrowed(&scene.placed[..])
        } else {
            Cow::Owned(place(scene, frame)?)
        };
        let (boxes, reach) = boxes(scene, &placed);
        Ok(World {
            mode,
            scene,
            tlas: Tlas::build(tlas, &boxes),
            reach,
            placed,
            frame,
            global,
            solid: None,
            tracers: scene
                .assets
                .iter()
                .map(|a| Tracer::new(a.asset.view(), Accel::LineSpace))
                .collect(),
        })
    }

    /// Builds what `shadow` needs beyond the baked files (only
    /// [`Shadow::Solid`] needs anything); returns the seconds it took.
    pub fn prepare(&mut self, shadow: Shadow) -> f64 {
        if !matches!(shadow, Shadow::Solid { .. }) || self.solid.is_some() {
            return 0.0;
        }
        let t = Instant::now();
        self.solid = Some(match (&self.global, self.mode) {
            (Some(g), Mode::Global) => vec![SolidShafts::build(g.baked.view())],
            _ => self
                .scene
                .assets
                .iter()
                .map(|a| SolidShafts::build(a.asset.view()))
                .collect(),
        });
        t.elapsed().as_secs_f64()
    }

    /// Heap bytes that grow with the instance count: the scene's instance
    /// records, motions and frame-0 placements, this world's own placements
    /// (only where something moves) and the top level.
    pub fn instance_bytes(&self) -> usize {
        use std::mem::size_of;
        let sc = self.scene;
        let motion: usize = sc
            .instances
            .iter()
            .filter_map(|i| i.motion.as_deref())
            .map(|m| size_of::<crate::scene::Motion>() + m.animation.heap_bytes())
            .sum();
        let owned = match &self.placed {
            Cow::Owned(p) => p.capacity() * size_of::<Placed>(),
            Cow::Borrowed(_) => 0,
        };
        sc.instances.capacity() * size_of::<crate::scene::Instance>()
            + sc.placed.capacity() * size_of::<Placed>()
            + motion
            + owned
            + self.tlas.bytes()
    }

    /// Bytes of the solid-shaft bits, if built.
    pub fn solid_bytes(&self) -> usize {
        self.solid.iter().flatten().map(|s| s.bytes()).sum()
    }

    /// Moves every instance to `frame`: transforms, boxes and a top-level
    /// refit; nothing is re-baked (the global mode passes its new bake).
    pub fn update(&mut self, frame: f64, global: Option<GlobalBake>) -> Result<()> {
        if !self.scene.is_static() {
            let placed = place(self.scene, frame)?;
            let (boxes, reach) = boxes(self.scene, &placed);
            self.tlas.refit(&boxes);
            self.reach = reach;
            self.placed = Cow::Owned(placed);
        }
        self.frame = frame;
        if global.is_some() {
            self.global = global;
            if self.solid.take().is_some() {
                self.prepare(Shadow::Solid { near: 0.0 });
            }
        }
        Ok(())
    }

    pub fn scene(&self) -> &'a Scene {
        self.scene
    }

    /// Rays whose origin's coordinates are at most this in magnitude are
    /// carried into an instance's frame in f32 (the top level's boxes are
    /// padded for them, see [`Placed::carry_box`]); others in f64.
    pub fn reach(&self) -> f32 {
        self.reach
    }

    /// Whether rays from `origin` are within [`World::reach`] (asked once
    /// per ray, not per instance it visits).
    fn near(&self, origin: Vec3) -> bool {
        origin.abs().max_element() <= self.reach
    }

    /// The animation frame the world is placed at.
    pub fn frame(&self) -> f64 {
        self.frame
    }

    /// Solid root shafts per asset, if [`World::prepare`] built them.
    pub fn solid(&self) -> Option<&[SolidShafts]> {
        self.solid.as_deref()
    }

    pub fn global(&self) -> Option<&GlobalBake> {
        self.global.as_ref()
    }

    /// Instance `instance`'s tracer: the stored one, borrowed (it is a few
    /// hundred bytes, and this runs per instance a ray visits), unless
    /// solid shafts or another `accel` need a modified copy.
    #[inline(always)]
    fn tracer(&self, instance: usize, accel: Accel) -> Cow<'_, Tracer<'_>> {
        let asset = self.scene.instances[instance].asset as usize;
        match (accel, &self.solid) {
            (Accel::LineSpace, None) => Cow::Borrowed(&self.tracers[asset]),
            (Accel::LineSpace, Some(s)) => Cow::Owned(self.tracers[asset].with_solid(&s[asset])),
            _ => Cow::Owned(Tracer::new(self.scene.assets[asset].asset.view(), accel)),
        }
    }

    /// The world ray in instance `i`'s asset frame, or `None` when it cannot
    /// reach the asset's root box. Affine maps keep `t`, so the f32 transform
    /// serves as it is; only where it over- or underflows (a far origin, a
    /// subnormal direction) or the origin lies beyond the reach the top
    /// level's boxes are padded for (`near` is false: see [`World::near`];
    /// and the carry is not exact) is the ray carried over in f64, its
    /// direction scaled by a power of two and its origin moved to the root
    /// box's entry.
    fn local_ray(
        &self,
        i: usize,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        near: bool,
    ) -> Option<LocalRay> {
        let p = &self.placed[i];
        let ray = Ray::segment(p.point(origin), p.vector(dir), tmin, tmax);
        if ray.origin.is_finite()
            && ray.dir.is_finite()
            && ray.dir != Vec3::ZERO
            && (near || p.carries_exactly())
        {
            return Some(LocalRay {
                ray,
                shift: 0.0,
                scale: 1.0,
            });
        }
        let r = p.to_local.map(|row| row.map(f64::from));
        let (o, d) = (origin.as_dvec3(), dir.as_dvec3());
        let o = DVec3::from_array(std::array::from_fn(|k| {
            r[k][0] * o.x + r[k][1] * o.y + r[k][2] * o.z + r[k][3]
        }));
        let d = DVec3::from_array(std::array::from_fn(|k| {
            r[k][0] * d.x + r[k][1] * d.y + r[k][2] * d.z
        }));
        let m = d.abs().max_element();
        if !(m > 0.0 && m.is_finite() && o.is_finite()) {
            return None;
        }
        // t along `d / scale` is t along `d` times `scale` (exact: a power of two).
        let scale = 2f64.powi(m.log2().floor() as i32);
        let d = d / scale;
        let h = self.asset_of(i).header();
        let lo = Vec3::from(h.root_min).as_dvec3();
        let hi = lo + f64::from(h.root_size);
        // Hits must have a world `t` that f32 can hold.
        let tmax = tmax.min(f32::MAX);
        let (mut t0, mut t1) = (f64::from(tmin) * scale, f64::from(tmax) * scale);
        for k in 0..3 {
            let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
            if a.is_nan() || b.is_nan() {
                // Parallel to this slab: inside it or never.
                if o[k] < lo[k] || o[k] > hi[k] {
                    return None;
                }
                continue;
            }
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if !(t0 <= t1) {
            return None;
        }
        // Start a little before the entry, so rounding keeps it outside.
        let shift = (t0 - (hi - lo).max_element() / (d.abs().max_element() * 64.0)).max(0.0);
        let start = o + d * shift;
        Some(LocalRay {
            ray: Ray {
                origin: start.as_vec3(),
                dir: d.as_vec3(),
                tmin: ((f64::from(tmin) * scale - shift).max(0.0)) as f32,
                tmax: (f64::from(tmax) * scale - shift) as f32,
            },
            shift,
            scale,
        })
    }

    /// The global bake, its tracer and the world ray in its frame.
    fn global_query(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
    ) -> (&GlobalBake, Tracer<'_>, Ray) {
        let g = self.global.as_ref().expect("global mode has a bake");
        let v = g.baked.view();
        let tracer = Tracer::new(v, Accel::LineSpace);
        let tracer = match &self.solid {
            Some(s) => tracer.with_solid(&s[0]),
            None => tracer,
        };
        let ray = Ray::segment(
            (origin.as_dvec3() - DVec3::from(v.header().frame_offset)).as_vec3(),
            dir,
            tmin,
            tmax,
        );
        (g, tracer, ray)
    }

    fn asset_of(&self, instance: usize) -> &Asset {
        &self.scene.assets[self.scene.instances[instance].asset as usize].asset
    }

    /// The closest hit along `origin + t·dir`, `t` in `[tmin, tmax]`.
    pub fn closest_hit(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
    ) -> Result<Option<SceneHit>, RayError> {
        // Validates the ray once, for every mode.
        Ray::segment(origin, dir, tmin, tmax).check()?;
        match self.mode {
            Mode::Global => {
                let (g, tracer, ray) = self.global_query(origin, dir, tmin, tmax);
                let hit = tracer.closest_hit(&ray)?;
                Ok(hit.map(|h| {
                    let inst = g.first.partition_point(|&f| f <= h.prim) - 1;
                    SceneHit {
                        t: h.t,
                        instance: inst as u32,
                        prim: h.prim - g.first[inst],
                        u: h.u,
                        v: h.v,
                    }
                }))
            }
            Mode::Local => self.closest_local(origin, dir, tmin, |visit| {
                self.tlas.closest(origin, dir, tmin, tmax, visit)
            }),
            Mode::Brute => {
                let mut best: Option<SceneHit> = None;
                let near = self.near(origin);
                for i in 0..self.placed.len() {
                    let tmax = best.map_or(tmax, |b| b.t);
                    let Some(l) = self.local_ray(i, origin, dir, tmin, tmax, near) else {
                        continue;
                    };
                    if let Some(h) = self.tracer(i, Accel::Brute).closest_hit(&l.ray)? {
                        take(&mut best, i, l.world(h));
                    }
                }
                Ok(best)
            }
        }
    }

    /// Local mode's closest hit over the instances `walk` offers (calling
    /// its visitor with each and the current `tmax`, as the top level does);
    /// ties go to the lower instance.
    fn closest_local(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        walk: impl FnOnce(&mut dyn FnMut(u32, f32) -> f32),
    ) -> Result<Option<SceneHit>, RayError> {
        let mut best: Option<SceneHit> = None;
        let mut err = None;
        let near = self.near(origin);
        walk(&mut |i, tmax| {
            let i = i as usize;
            if let Some(l) = self.local_ray(i, origin, dir, tmin, tmax, near) {
                match self.tracer(i, Accel::LineSpace).closest_hit(&l.ray) {
                    Ok(Some(h)) => take(&mut best, i, l.world(h)),
                    Ok(None) => {}
                    Err(e) => err = Some(e),
                }
            }
            best.map_or(tmax, |b| b.t)
        });
        err.map_or(Ok(best), Err)
    }

    /// [`World::closest_hit`] in local mode over the top-level `items` only
    /// (instance boxes and ids, at most [`crate::tlas::MAX_LEAF`]): the same
    /// answer wherever they hold every instance whose box the ray enters
    /// (the renderer's screen rectangles promise that for camera rays).
    pub fn closest_hit_among(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        items: &[TlasNode],
    ) -> Result<Option<SceneHit>, RayError> {
        debug_assert_eq!(self.mode, Mode::Local);
        Ray::segment(origin, dir, tmin, tmax).check()?;
        if items.is_empty() {
            return Ok(None);
        }
        self.closest_local(origin, dir, tmin, |visit| {
            crate::tlas::closest_in(items, origin, dir, tmin, tmax, visit)
        })
    }

    /// [`World::closest_hit_among`] of eight rays from `origins` along
    /// `dirs` (`t` from 0 on), each over the `items` whose bit `j` of
    /// `cols` is set (its pixel's own items), together: each item is traced
    /// for all eight as one packet in its frame where they make one (see
    /// [`Tracer::closest_hits`]), and a ray takes an item's hit only where
    /// one by one would have visited the item (its box entered, or the
    /// pixel's only item), so the answers are those of one by one. `None`
    /// where one by one must answer: a ray is refused, a ray cannot be
    /// carried into an item's frame in f32 (see `local_ray`), or a frame's
    /// tracer refuses a ray.
    pub fn closest_hits_among(
        &self,
        origins: &[Vec3; PACKET],
        dirs: &[Vec3; PACKET],
        items: &[TlasNode],
        cols: &[u32],
        out: &mut Vec<Result<Option<Hit>, RayError>>,
    ) -> Option<[Option<SceneHit>; PACKET]> {
        debug_assert_eq!(self.mode, Mode::Local);
        debug_assert_eq!(items.len(), cols.len());
        if items.len() > MAX_LEAF {
            return None;
        }
        for (&o, &d) in origins.iter().zip(dirs) {
            Ray::segment(o, d, 0.0, f32::INFINITY).check().ok()?;
            if !self.near(o) {
                return None;
            }
        }
        // A pixel with one item visits it untested (entry −∞), as
        // `tlas::closest_in` does; the others visit the boxes they enter,
        // nearest first (the packets in the order of their nearest ray).
        let alone = (0..PACKET)
            .filter(|&j| cols.iter().filter(|&&c| c >> j & 1 != 0).count() == 1)
            .fold(0u32, |m, j| m | 1 << j);
        let inv = dirs.map(Vec3::recip);
        let mut entries = [[f32::NEG_INFINITY; PACKET]; MAX_LEAF];
        let mut visits = [0u32; MAX_LEAF];
        let mut order = [(0f32, 0usize); MAX_LEAF];
        let mut k = 0;
        for (n, item) in items.iter().enumerate() {
            let b = Aabb {
                min: item.min.into(),
                max: item.max.into(),
            };
            for j in (0..PACKET).filter(|&j| cols[n] >> j & 1 != 0) {
                if alone >> j & 1 != 0 {
                    visits[n] |= 1 << j;
                } else if let Some((t, _)) = b.hit(origins[j], inv[j], 0.0, f32::INFINITY) {
                    entries[n][j] = t;
                    visits[n] |= 1 << j;
                }
            }
            if visits[n] != 0 {
                let first = (0..PACKET)
                    .filter(|&j| visits[n] >> j & 1 != 0)
                    .fold(f32::INFINITY, |a, j| a.min(entries[n][j]));
                order[k] = (first, n);
                k += 1;
            }
        }
        let order = &mut order[..k];
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = [None; PACKET];
        let tmax = |b: &Option<SceneHit>| b.map_or(f32::INFINITY, |b| b.t);
        for &(_, n) in order.iter() {
            // Not past a ray's closest hit so far (ties may still count).
            let live = (0..PACKET)
                .filter(|&j| visits[n] >> j & 1 != 0 && entries[n][j] <= tmax(&best[j]) * WIDEN)
                .fold(0u32, |m, j| m | 1 << j);
            if live == 0 {
                continue;
            }
            let i = items[n].a as usize;
            let mut rays = [Ray::new(Vec3::ZERO, Vec3::X); PACKET];
            for j in 0..PACKET {
                let l = self.local_ray(i, origins[j], dirs[j], 0.0, tmax(&best[j]), true)?;
                if l.shift != 0.0 || l.scale != 1.0 {
                    return None;
                }
                rays[j] = l.ray;
            }
            out.clear();
            self.tracer(i, Accel::LineSpace).closest_hits(&rays, out);
            for (j, h) in out.drain(..).enumerate() {
                if let (Some(h), true) = (h.ok()?, live >> j & 1 != 0) {
                    take(&mut best[j], i, h);
                }
            }
        }
        Some(best)
    }

    /// [`World::closest_hit`] in local mode over the instances of `some`
    /// only.
    pub fn closest_hit_of(
        &self,
        some: &Instances,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
    ) -> Result<Option<SceneHit>, RayError> {
        debug_assert_eq!(self.mode, Mode::Local);
        Ray::segment(origin, dir, tmin, tmax).check()?;
        self.closest_local(origin, dir, tmin, |visit| {
            (some.tlas).closest(origin, dir, tmin, tmax, |j, t| {
                visit(some.ids[j as usize], t)
            })
        })
    }

    /// [`World::occluded`] in local mode over the instances of `some` only.
    pub fn occluded_of(
        &self,
        some: &Instances,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        shadow: Shadow,
    ) -> Result<bool, RayError> {
        debug_assert_eq!(self.mode, Mode::Local);
        Ray::segment(origin, dir, tmin, tmax).check()?;
        self.occluded_local(&some.tlas, Some(&some.ids), origin, dir, tmin, tmax, shadow)
    }

    /// Local mode's any-hit over the instances of `tlas` (item `j` is
    /// instance `ids[j]`, or `j` itself without `ids`). Always inlined: left
    /// to the compiler, an unrelated change elsewhere put it out of line, and
    /// a reusing frame of the dynamic dragons took 330.2 M instructions
    /// against 326.9 M inlined (callgrind).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn occluded_local(
        &self,
        tlas: &Tlas,
        ids: Option<&[u32]>,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        shadow: Shadow,
    ) -> Result<bool, RayError> {
        let mut err = None;
        let near = self.near(origin);
        let hit = tlas.any(origin, dir, tmin, tmax, |j| {
            let i = ids.map_or(j, |ids| ids[j as usize]) as usize;
            let Some(l) = self.local_ray(i, origin, dir, tmin, tmax, near) else {
                return false;
            };
            match self.tracer(i, Accel::LineSpace).occluded(&l.ray, shadow) {
                Ok(b) => b,
                Err(e) => {
                    err = Some(e);
                    false
                }
            }
        });
        err.map_or(Ok(hit), Err)
    }

    /// Whether anything lies on `origin + t·dir`, `t` in `[tmin, tmax]`, or
    /// is taken to lie there by an approximate `shadow`.
    pub fn occluded(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        shadow: Shadow,
    ) -> Result<bool, RayError> {
        Ray::segment(origin, dir, tmin, tmax).check()?;
        match self.mode {
            Mode::Global => {
                let (_, tracer, ray) = self.global_query(origin, dir, tmin, tmax);
                tracer.occluded(&ray, shadow)
            }
            Mode::Local => self.occluded_local(&self.tlas, None, origin, dir, tmin, tmax, shadow),
            Mode::Brute => {
                let near = self.near(origin);
                for i in 0..self.placed.len() {
                    let Some(l) = self.local_ray(i, origin, dir, tmin, tmax, near) else {
                        continue;
                    };
                    if self.tracer(i, Accel::Brute).any_hit(&l.ray)? {
                        return Ok(true);
                    }
                }
                Ok(false)
            }
        }
    }

    /// The hit triangle's corners in its asset's frame and its unit
    /// geometric normal in the world.
    pub fn triangle(&self, hit: &SceneHit) -> ([Vec3; 3], Vec3) {
        let i = hit.instance as usize;
        let asset = self.scene.instances[i].asset as usize;
        let t = &self.tracers[asset].view().triangles()[hit.prim as usize];
        let local = [
            Vec3::new(t[0], t[1], t[2]),
            Vec3::new(t[3], t[4], t[5]),
            Vec3::new(t[6], t[7], t[8]),
        ];
        let n = self.placed[i].normal((local[1] - local[0]).cross(local[2] - local[0]));
        (local, n.normalize_or_zero())
    }

    /// Instance `i`'s asset frame → world transform at this frame.
    pub fn to_world(&self, i: usize) -> DAffine3 {
        self.placed[i].to_world()
    }
}

/// Some of a world's instances under a top level of their own (the
/// renderer's moving ones), for [`World::closest_hit_of`] and
/// [`World::occluded_of`].
pub struct Instances {
    /// Item `j` is instance `ids[j]`.
    tlas: Tlas,
    ids: Vec<u32>,
}

impl Instances {
    /// The instances `ids` with their world boxes `boxes` (as the world's
    /// top level holds them).
    pub fn new(ids: Vec<u32>, boxes: &[Aabb]) -> Instances {
        assert_eq!(ids.len(), boxes.len(), "one box per instance");
        Instances {
            tlas: Tlas::build(TlasKind::Bvh, boxes),
            ids,
        }
    }
}

/// A world ray carried into an asset's frame: world `t` = (local `t` +
/// `shift`) / `scale` (an identity on the usual path).
struct LocalRay {
    ray: Ray,
    shift: f64,
    scale: f64,
}

impl LocalRay {
    fn world(&self, mut h: Hit) -> Hit {
        if self.scale != 1.0 || self.shift != 0.0 {
            h.t = ((f64::from(h.t) + self.shift) / self.scale) as f32;
        }
        h
    }
}

/// Keeps `h` (instance `i`) if nearer than `best`; equal `t`: lower instance.
fn take(best: &mut Option<SceneHit>, i: usize, h: Hit) {
    let i = i as u32;
    if best.is_none_or(|b| h.t < b.t || (h.t == b.t && i < b.instance)) {
        *best = Some(SceneHit {
            t: h.t,
            instance: i,
            prim: h.prim,
            u: h.u,
            v: h.v,
        });
    }
}
