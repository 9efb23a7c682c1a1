//! The peer benchmark: our line spaces over an N-tree against Embree 3 and
//! obvhs 0.4 (CWBVH), built from the same triangles and timed on the same rays
//! in the same run; prints Markdown tables.
//!
//! `cargo bench --features peers --bench peers` (needs Debian's
//! `libembree-dev`), `-- --quick` for the bunny only on fewer rays,
//! `-- --params sponza=6,3` to bake a scene at other n, d than its own,
//! `-- --scene sponza` for the scenes named only, `-- --peers-high` to
//! build the peers at their highest quality (Embree's high build quality,
//! obvhs's `very_slow_build`) for every table but the first frame's.
//! Our rows "8 together" trace runs of eight neighbouring rays as one
//! packet (`Tracer::closest_hits`, `any_hits`); the peers answer the same
//! rays one at a time in every row (Embree's own packet calls,
//! `rtcIntersect4/8/16`, are not used). Every ratio compares numbers
//! measured in this run on this machine.
//!
//! Triangles: the baked asset's triangles in its local frame, degenerate ones
//! left out (they never hit); Embree gets them indexed (the mesh's vertices
//! moved to the same local frame, bit for bit), obvhs as a triangle list, and
//! each keeps a map to the source index our tracer reports as `prim`.
//! Embree is driven through the `embree` crate's `sys` bindings: its safe
//! `Device` hides the handle a memory monitor needs.

mod common;

use std::ffi::c_void;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Duration, Instant};

use embree::sys;
use glam::Vec3;
use glam_obvhs::Vec3A;
use linespace::bake::{self, human_bytes, Params};
use linespace::format::Asset;
use linespace::geom::triangle_is_valid;
use linespace::image_error::{flip, DEFAULT_PPD};
use linespace::mesh;
use linespace::solid::SolidShafts;
use linespace::trace::{Accel, Ray, Shadow, Tracer};
use obvhs::cwbvh::{builder::build_cwbvh_from_tris, CwBvh};
use obvhs::ray::RayHit as ORayHit;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use rayon::prelude::*;

use common::data;
use linespace::probe;

/// What framing and secondary rays need of a scene.
#[derive(Clone, Copy)]
struct Frame {
    lo: Vec3,
    hi: Vec3,
    /// View from inside (Sponza: the camera and light of `scenes/sponza.ron`,
    /// as fractions of the bounds), else `lsbench`'s view from outside.
    interior: bool,
    /// Offset of secondary rays' origins along the ray (`root_size · 1e-4`).
    eps: f32,
}

impl Frame {
    fn of(a: &Asset, name: &str) -> Frame {
        Frame {
            lo: Vec3::from(a.header().bounds_min),
            hi: Vec3::from(a.header().bounds_max),
            interior: name == "sponza",
            eps: a.header().root_size * 1e-4,
        }
    }

    /// The point light of `lsbench` (above, left and behind the mesh), or
    /// one inside.
    fn light(&self) -> Vec3 {
        if self.interior {
            return self.lo + (self.hi - self.lo) * Vec3::new(0.5, 0.36, 0.5);
        }
        probe::light(self.lo, self.hi)
    }

    /// Camera rays of `lsbench`, or from head height inside looking along +x
    /// (60° vertical field of view).
    fn camera_rays(&self, w: u32, h: u32) -> Vec<Ray> {
        if !self.interior {
            return probe::camera_rays(self.lo, self.hi, w, h);
        }
        let eye = self.lo + (self.hi - self.lo) * Vec3::new(0.126, 0.158, 0.5);
        probe::pinhole_rays(eye, Vec3::X, Vec3::Z, Vec3::Y, 60.0, w, h)
    }

    /// The shadow ray of `lsbench` from the hit at `t` on `r`: a segment
    /// ending at the light.
    fn shadow_ray(&self, r: &Ray, t: f32) -> Ray {
        probe::shadow_ray(r, t, self.light(), self.eps)
    }
}

/// SplitMix64: a seeded stream for the diffuse directions.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn unit(state: &mut u64) -> f32 {
    (splitmix(state) >> 40) as f32 / (1u64 << 24) as f32
}

/// Rays leaving our closest hits of the camera rays: one shadow ray and one
/// cosine-distributed diffuse ray (its hemisphere faces the camera ray's side)
/// per hit, in the hits' order.
struct Secondary {
    shadow: Vec<Ray>,
    diffuse: Vec<Ray>,
    /// Per hit: the camera ray's index and the cosine between the facing
    /// normal and the light, for shading the hits as an image.
    shading: Vec<(usize, f32)>,
}

fn secondary_rays(a: &Asset, f: &Frame, cam: &[Ray]) -> Secondary {
    let t = Tracer::new(a.view(), Accel::LineSpace);
    let tris = a.view().triangles();
    let hits: Vec<(usize, f32, Vec3)> = cam
        .par_iter()
        .enumerate()
        .filter_map(|(i, r)| {
            let h = t.closest_hit(r).unwrap()?;
            let v = tris[h.prim as usize];
            let (a, b, c) = (
                Vec3::new(v[0], v[1], v[2]),
                Vec3::new(v[3], v[4], v[5]),
                Vec3::new(v[6], v[7], v[8]),
            );
            let n = (b - a).cross(c - a).normalize();
            Some((i, h.t, if n.dot(r.dir) > 0.0 { -n } else { n }))
        })
        .collect();
    let shadow: Vec<Ray> = hits
        .iter()
        .map(|&(i, t, _)| f.shadow_ray(&cam[i], t))
        .collect();
    let shading = hits
        .iter()
        .zip(&shadow)
        .map(|(&(i, _, n), s)| (i, n.dot(s.dir.normalize()).max(0.0)))
        .collect();
    let diffuse = hits
        .iter()
        .map(|&(i, t, n)| {
            let r = &cam[i];
            let (u, w) = n.any_orthonormal_pair();
            let mut s = 0x5eed ^ ((i as u64) << 20);
            let (r1, r2) = (unit(&mut s), unit(&mut s));
            let phi = std::f32::consts::TAU * r1;
            let sr = r2.sqrt();
            let d = (u * phi.cos() * sr + w * phi.sin() * sr + n * (1.0 - r2).max(0.0).sqrt())
                .normalize();
            Ray {
                origin: r.origin + r.dir * t,
                dir: d,
                tmin: f.eps,
                tmax: f32::INFINITY,
            }
        })
        .collect();
    Secondary {
        shadow,
        diffuse,
        shading,
    }
}

/// The hits shaded grey (ambient 0.1 plus a Lambertian point light unless
/// `blocked`), misses black: the image approximate shadows are judged on.
fn shaded(shading: &[(usize, f32)], blocked: &[bool], w: u32, h: u32) -> Vec<[f32; 3]> {
    let mut img = vec![[0.0; 3]; (w * h) as usize];
    for (&(i, cos), &b) in shading.iter().zip(blocked) {
        img[i] = [0.1 + if b { 0.0 } else { 0.9 * cos }; 3];
    }
    img
}

/// The peers' input: the asset's kept triangles in its local frame.
struct PeerInput {
    /// Every mesh vertex, in the asset's local frame.
    positions: Vec<[f32; 3]>,
    /// Vertex indices of the kept triangles.
    indices: Vec<[u32; 3]>,
    /// The kept triangles' vertices (what our tracer tests, bit for bit).
    soup: Vec<[f32; 9]>,
    /// Source index of each kept triangle.
    kept: Vec<u32>,
}

impl PeerInput {
    fn new(m: &mesh::TriMesh, a: &Asset) -> PeerInput {
        let off = Vec3::from(a.header().frame_offset.map(|x| x as f32));
        assert_eq!(
            off.as_dvec3().to_array(),
            a.header().frame_offset,
            "frame offset is not an f32"
        );
        let positions: Vec<[f32; 3]> = m
            .positions
            .iter()
            .map(|p| (Vec3::from(*p) - off).to_array())
            .collect();
        let tris = a.view().triangles();
        let mut out = PeerInput {
            positions,
            indices: vec![],
            soup: vec![],
            kept: vec![],
        };
        for (i, t) in tris.iter().enumerate() {
            let v = [
                Vec3::new(t[0], t[1], t[2]),
                Vec3::new(t[3], t[4], t[5]),
                Vec3::new(t[6], t[7], t[8]),
            ];
            if !triangle_is_valid(v) {
                continue; // dropped by the baker: zero, never hit
            }
            let idx = m.triangles[i];
            for k in 0..3 {
                let p = out.positions[idx[k] as usize];
                assert_eq!(
                    p.map(f32::to_bits),
                    [t[3 * k], t[3 * k + 1], t[3 * k + 2]].map(f32::to_bits),
                    "triangle {i}: indexed vertex differs from the asset's"
                );
            }
            out.indices.push(idx);
            out.soup.push(*t);
            out.kept.push(i as u32);
        }
        out
    }

    /// Little-endian dump for the first-frame child processes.
    fn write(&self, f: &Frame, path: &Path) {
        let mut b: Vec<u8> = vec![];
        for x in f.lo.to_array().into_iter().chain(f.hi.to_array()) {
            b.extend(x.to_le_bytes());
        }
        b.extend(f.eps.to_le_bytes());
        b.extend((self.positions.len() as u64).to_le_bytes());
        b.extend((self.indices.len() as u64).to_le_bytes());
        b.extend(bytemuck::cast_slice(&self.positions));
        b.extend(bytemuck::cast_slice(&self.indices));
        b.extend(bytemuck::cast_slice(&self.soup));
        b.extend(bytemuck::cast_slice(&self.kept));
        std::fs::write(path, b).unwrap();
    }

    fn read(path: &Path) -> (Frame, PeerInput) {
        let b = std::fs::read(path).unwrap();
        let f32_at = |i: usize| f32::from_le_bytes(b[4 * i..4 * i + 4].try_into().unwrap());
        let frame = Frame {
            lo: Vec3::new(f32_at(0), f32_at(1), f32_at(2)),
            hi: Vec3::new(f32_at(3), f32_at(4), f32_at(5)),
            eps: f32_at(6),
            interior: name_of(path) == "sponza",
        };
        let nv = u64::from_le_bytes(b[28..36].try_into().unwrap()) as usize;
        let nt = u64::from_le_bytes(b[36..44].try_into().unwrap()) as usize;
        let mut at = 44;
        let mut take = |out: &mut [u8]| {
            out.copy_from_slice(&b[at..at + out.len()]);
            at += out.len();
        };
        let mut positions = vec![[0f32; 3]; nv];
        let mut indices = vec![[0u32; 3]; nt];
        let mut soup = vec![[0f32; 9]; nt];
        let mut kept = vec![0u32; nt];
        take(bytemuck::cast_slice_mut(&mut positions));
        take(bytemuck::cast_slice_mut(&mut indices));
        take(bytemuck::cast_slice_mut(&mut soup));
        take(bytemuck::cast_slice_mut(&mut kept));
        (
            frame,
            PeerInput {
                positions,
                indices,
                soup,
                kept,
            },
        )
    }
}

// ---------------------------------------------------------------- Embree 3

/// Bytes Embree holds, as its memory monitor reports them.
static EMBREE_BYTES: AtomicI64 = AtomicI64::new(0);

unsafe extern "C" fn embree_monitor(_: *mut c_void, bytes: sys::ssize_t, _post: bool) -> bool {
    EMBREE_BYTES.fetch_add(bytes as i64, Ordering::Relaxed);
    true
}

struct EmbreeDevice(sys::RTCDevice);

impl EmbreeDevice {
    fn new() -> EmbreeDevice {
        // SAFETY: a null configuration is Embree's default; the monitor is a
        // plain function that only touches an atomic.
        unsafe {
            let d = sys::rtcNewDevice(std::ptr::null());
            assert!(!d.is_null(), "rtcNewDevice failed");
            sys::rtcSetDeviceMemoryMonitorFunction(d, Some(embree_monitor), std::ptr::null_mut());
            EmbreeDevice(d)
        }
    }
}

impl Drop for EmbreeDevice {
    fn drop(&mut self) {
        // SAFETY: the handle came from rtcNewDevice; scenes hold their own reference.
        unsafe { sys::rtcReleaseDevice(self.0) }
    }
}

/// A committed Embree scene of one triangle geometry (default flags; the
/// default, medium, build quality or high).
struct Embree {
    scene: sys::RTCScene,
    /// Embree's `primID` → source triangle index.
    map: Vec<u32>,
    /// Memory the device reported for the scene: buffers and BVH.
    bytes: i64,
}

// SAFETY: a committed scene is immutable and Embree's queries are thread-safe.
unsafe impl Sync for Embree {}
unsafe impl Send for Embree {}

impl Embree {
    fn build(dev: &EmbreeDevice, input: &PeerInput, quality: Quality) -> Embree {
        let before = EMBREE_BYTES.load(Ordering::Relaxed);
        // SAFETY: the buffers are allocated by Embree with the counts written
        // here (vertex stride 16, so the last vertex may be read as 16 bytes),
        // and are filled before the geometry is committed.
        unsafe {
            let scene = sys::rtcNewScene(dev.0);
            let geom = sys::rtcNewGeometry(dev.0, embree::GeometryType::TRIANGLE);
            let vb = sys::rtcSetNewGeometryBuffer(
                geom,
                embree::BufferType::VERTEX,
                0,
                embree::Format::FLOAT3,
                16,
                input.positions.len(),
            ) as *mut [f32; 4];
            let vb = std::slice::from_raw_parts_mut(vb, input.positions.len());
            for (d, s) in vb.iter_mut().zip(&input.positions) {
                *d = [s[0], s[1], s[2], 0.0];
            }
            let ib = sys::rtcSetNewGeometryBuffer(
                geom,
                embree::BufferType::INDEX,
                0,
                embree::Format::UINT3,
                12,
                input.indices.len(),
            ) as *mut [u32; 3];
            std::slice::from_raw_parts_mut(ib, input.indices.len()).copy_from_slice(&input.indices);
            sys::rtcCommitGeometry(geom);
            sys::rtcAttachGeometry(scene, geom);
            sys::rtcReleaseGeometry(geom);
            if quality == Quality::High {
                sys::rtcSetSceneBuildQuality(scene, embree::BuildQuality::HIGH);
            }
            sys::rtcCommitScene(scene);
            let err = sys::rtcGetDeviceError(dev.0);
            assert!(err == embree::Error::NONE, "Embree error {err:?}");
            Embree {
                scene,
                map: input.kept.clone(),
                bytes: EMBREE_BYTES.load(Ordering::Relaxed) - before,
            }
        }
    }

    fn ray(r: &Ray) -> sys::RTCRay {
        sys::RTCRay {
            org_x: r.origin.x,
            org_y: r.origin.y,
            org_z: r.origin.z,
            tnear: r.tmin,
            dir_x: r.dir.x,
            dir_y: r.dir.y,
            dir_z: r.dir.z,
            time: 0.0,
            tfar: r.tmax,
            mask: u32::MAX,
            id: 0,
            flags: 0,
        }
    }

    #[inline]
    fn closest(&self, r: &Ray) -> Option<(u32, f32)> {
        let mut rh = sys::RTCRayHit {
            ray: Self::ray(r),
            hit: embree::Hit::new(),
        };
        let mut ctx = embree::IntersectContext::incoherent();
        // SAFETY: a committed scene, a valid context and ray.
        unsafe { sys::rtcIntersect1(self.scene, &mut ctx, &mut rh) };
        (rh.hit.geomID != u32::MAX).then(|| (self.map[rh.hit.primID as usize], rh.ray.tfar))
    }

    #[inline]
    fn any(&self, r: &Ray) -> bool {
        let mut ray = Self::ray(r);
        let mut ctx = embree::IntersectContext::incoherent();
        // SAFETY: as above.
        unsafe { sys::rtcOccluded1(self.scene, &mut ctx, &mut ray) };
        ray.tfar == f32::NEG_INFINITY
    }
}

impl Drop for Embree {
    fn drop(&mut self) {
        // SAFETY: the handle came from rtcNewScene.
        unsafe { sys::rtcReleaseScene(self.scene) }
    }
}

/// Which of the peers' builds the tables time.
#[derive(Clone, Copy, PartialEq)]
enum Quality {
    /// Embree's default, obvhs's `medium_build`: what a first frame pays.
    Medium,
    /// Embree's high quality, obvhs's `very_slow_build`: their fastest rays.
    High,
}

// ---------------------------------------------------------------- obvhs

/// A CWBVH (`BvhBuildParams::medium_build`, or `very_slow_build` for
/// [`Quality::High`]; parallel build) with its triangles stored in leaf
/// order.
struct Obvhs {
    bvh: CwBvh,
    tris: Vec<Triangle>,
    /// Leaf-order index → source triangle index.
    map: Vec<u32>,
}

fn v3a(v: Vec3) -> Vec3A {
    Vec3A::new(v.x, v.y, v.z)
}

impl Obvhs {
    fn build(input: &PeerInput, quality: Quality) -> Obvhs {
        let tris: Vec<Triangle> = input
            .soup
            .iter()
            .map(|t| Triangle {
                v0: Vec3A::new(t[0], t[1], t[2]),
                v1: Vec3A::new(t[3], t[4], t[5]),
                v2: Vec3A::new(t[6], t[7], t[8]),
            })
            .collect();
        let bvh = build_cwbvh_from_tris(
            &tris,
            match quality {
                Quality::Medium => BvhBuildParams::medium_build(),
                Quality::High => BvhBuildParams::very_slow_build(),
            },
            &mut Duration::default(),
        );
        let ordered = bvh
            .primitive_indices
            .iter()
            .map(|&i| tris[i as usize])
            .collect();
        let map = bvh
            .primitive_indices
            .iter()
            .map(|&i| input.kept[i as usize])
            .collect();
        Obvhs {
            bvh,
            tris: ordered,
            map,
        }
    }

    /// Nodes, primitive indices and the triangles the traversal tests.
    fn bytes(&self) -> usize {
        std::mem::size_of_val(&self.bvh.nodes[..])
            + std::mem::size_of_val(&self.bvh.primitive_indices[..])
            + std::mem::size_of_val(&self.tris[..])
    }

    fn ray(r: &Ray) -> obvhs::ray::Ray {
        obvhs::ray::Ray::new(v3a(r.origin), v3a(r.dir), r.tmin, r.tmax)
    }

    #[inline]
    fn closest(&self, r: &Ray) -> Option<(u32, f32)> {
        let mut hit = ORayHit::none();
        self.bvh
            .ray_traverse(Self::ray(r), &mut hit, |ray, id| {
                self.tris[id].intersect(ray)
            })
            .then(|| (self.map[hit.primitive_id as usize], hit.t))
    }

    #[inline]
    fn any(&self, r: &Ray) -> bool {
        !self
            .bvh
            .ray_traverse_miss(Self::ray(r), |ray, id| self.tris[id].intersect(ray))
    }
}

// ---------------------------------------------------------------- timing

/// One timed pass of `f` over the rays.
fn pass(rays: &[Ray], f: &(impl Fn(&[Ray]) -> usize + Sync), threads: bool) -> Duration {
    let t = Instant::now();
    let hits: usize = if threads {
        rays.par_chunks(CHUNK).map(f).sum()
    } else {
        rays.chunks(CHUNK).map(f).sum()
    };
    std::hint::black_box(hits);
    t.elapsed()
}

/// Rays a pass hands out at once (to a thread, or to a tracer that takes
/// several together): a multiple of eight.
const CHUNK: usize = 64;

/// A per-ray query as a pass over chunks: the rays it says yes to.
fn each(f: impl Fn(&Ray) -> bool + Sync) -> impl Fn(&[Ray]) -> usize + Sync {
    move |c: &[Ray]| c.iter().filter(|r| f(r)).count()
}

/// Mrays/s of ours, Embree and obvhs: a warm-up pass each, then `reps`
/// rounds of one pass each (interleaved, so that a burst of other load on
/// the machine falls on all three alike), the best pass of each.
fn rates(
    rays: &[Ray],
    fs: (
        impl Fn(&[Ray]) -> usize + Sync,
        impl Fn(&[Ray]) -> usize + Sync,
        impl Fn(&[Ray]) -> usize + Sync,
    ),
    threads: bool,
    reps: usize,
) -> [f64; 3] {
    pass(rays, &fs.0, threads);
    pass(rays, &fs.1, threads);
    pass(rays, &fs.2, threads);
    let mut best = [Duration::MAX; 3];
    for _ in 0..reps {
        best[0] = best[0].min(pass(rays, &fs.0, threads));
        best[1] = best[1].min(pass(rays, &fs.1, threads));
        best[2] = best[2].min(pass(rays, &fs.2, threads));
    }
    best.map(|d| rays.len() as f64 / d.as_secs_f64() / 1e6)
}

/// `1234567` as `1,234,567`.
fn th(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median wall time of `reps` runs of `f`, and its last result.
fn timed<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut times = vec![];
    let mut out = None;
    for _ in 0..reps {
        drop(out.take());
        let t = Instant::now();
        let r = f();
        times.push(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (median(times), out.unwrap())
}

/// Closest hits of ours against a peer's: (ties, disagreements). A tie is a
/// different triangle at `t` equal within 1e-6 relative.
fn compare_closest(ours: &[Option<(u32, f32)>], theirs: &[Option<(u32, f32)>]) -> (usize, usize) {
    let (mut ties, mut bad) = (0, 0);
    for (a, b) in ours.iter().zip(theirs) {
        match (a, b) {
            (None, None) => {}
            (Some((pa, ta)), Some((pb, tb))) if pa != pb => {
                if (ta - tb).abs() <= 1e-6 * ta.abs().max(tb.abs()) {
                    ties += 1;
                } else {
                    bad += 1;
                }
            }
            (Some(_), Some(_)) => {}
            _ => bad += 1,
        }
    }
    (ties, bad)
}

// ---------------------------------------------------------------- first frame

const FRAME_W: u32 = 640;
const FRAME_H: u32 = 480;

/// One frame: closest hits of the camera rays, one shadow ray per hit, a
/// chunk of rays at a time (ours traces them eight together). Returns
/// (hits, shadowed).
fn frame(
    f: &Frame,
    closest: impl Fn(&[Ray]) -> Vec<Option<f32>> + Sync,
    any: impl Fn(&[Ray]) -> Vec<bool> + Sync,
) -> (usize, usize) {
    let cam = f.camera_rays(FRAME_W, FRAME_H);
    cam.par_chunks(CHUNK)
        .map(|c| {
            let shadow: Vec<Ray> = (c.iter().zip(closest(c)))
                .filter_map(|(r, t)| Some(f.shadow_ray(r, t?)))
                .collect();
            let blocked = any(&shadow).into_iter().filter(|&b| b).count();
            (shadow.len(), blocked)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

/// Our closest hits of `rays` (their `t`), traced eight together.
fn closest8(t: &Tracer, rays: &[Ray]) -> Vec<Option<f32>> {
    let mut out = Vec::with_capacity(rays.len());
    t.closest_hits(rays, &mut out);
    out.into_iter().map(|h| h.unwrap().map(|h| h.t)).collect()
}

/// Our exact any hits of `rays`, traced eight together.
fn any8(t: &Tracer, rays: &[Ray]) -> Vec<bool> {
    let mut out = Vec::with_capacity(rays.len());
    t.any_hits(rays, &mut out);
    out.into_iter().map(|h| h.unwrap()).collect()
}

/// A per-ray query as a query of a chunk.
fn each_of<T>(f: impl Fn(&Ray) -> T + Sync) -> impl Fn(&[Ray]) -> Vec<T> + Sync {
    move |c: &[Ray]| c.iter().map(&f).collect()
}

/// The scene name a bench file is named after (`NAME.lsb`, `NAME.tris`).
fn name_of(path: &Path) -> String {
    path.file_stem()
        .map_or(String::new(), |s| s.to_string_lossy().into_owned())
}

/// The child process: prints `FF <open or build ms> <total ms> <hits> <shadowed>`.
fn first_frame_child(system: &str, path: &Path) {
    let (start, ready, counts);
    match system {
        "ours" => {
            start = Instant::now();
            let a = Asset::open(path).unwrap();
            let t = Tracer::new(a.view(), Accel::LineSpace);
            ready = start.elapsed();
            counts = frame(
                &Frame::of(&a, &name_of(path)),
                |c| closest8(&t, c),
                |c| any8(&t, c),
            );
        }
        "embree" => {
            let (f, input) = PeerInput::read(path);
            start = Instant::now();
            let dev = EmbreeDevice::new();
            let e = Embree::build(&dev, &input, Quality::Medium);
            ready = start.elapsed();
            counts = frame(
                &f,
                each_of(|r| e.closest(r).map(|h| h.1)),
                each_of(|r| e.any(r)),
            );
        }
        "obvhs" => {
            let (f, input) = PeerInput::read(path);
            start = Instant::now();
            let o = Obvhs::build(&input, Quality::Medium);
            ready = start.elapsed();
            counts = frame(
                &f,
                each_of(|r| o.closest(r).map(|h| h.1)),
                each_of(|r| o.any(r)),
            );
        }
        _ => panic!("unknown system {system}"),
    }
    let total = start.elapsed();
    println!(
        "FF {} {} {} {}",
        ready.as_secs_f64() * 1e3,
        total.as_secs_f64() * 1e3,
        counts.0,
        counts.1
    );
}

/// Runs the child once: (ready ms, total ms, hits, shadowed).
fn first_frame(system: &str, path: &Path) -> (f64, f64, usize, usize) {
    let out = Command::new(std::env::current_exe().unwrap())
        .arg("--first-frame")
        .arg(system)
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{system} child failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8(out.stdout).unwrap();
    let line = s.lines().find(|l| l.starts_with("FF ")).unwrap();
    let v: Vec<&str> = line.split_whitespace().collect();
    (
        v[1].parse().unwrap(),
        v[2].parse().unwrap(),
        v[3].parse().unwrap(),
        v[4].parse().unwrap(),
    )
}

/// Medians over `reps` interleaved rounds of the three children: ready
/// (open or build), frame (each run's total less its ready) and total.
fn first_frames(lsb: &Path, raw: &Path, reps: usize) -> [(f64, f64, f64, usize, usize); 3] {
    let runs: Vec<_> = (0..reps)
        .map(|_| {
            [
                first_frame("ours", lsb),
                first_frame("embree", raw),
                first_frame("obvhs", raw),
            ]
        })
        .collect();
    std::array::from_fn(|k| {
        (
            median(runs.iter().map(|r| r[k].0).collect()),
            median(runs.iter().map(|r| r[k].1 - r[k].0).collect()),
            median(runs.iter().map(|r| r[k].1).collect()),
            runs[0][k].2,
            runs[0][k].3,
        )
    })
}

// ---------------------------------------------------------------- main

struct SceneResults {
    build: String,
    rays: Vec<String>,
    shadows: Vec<String>,
    agree: Vec<String>,
    first: String,
}

fn run_scene(name: &str, file: &str, p: Params, quick: bool, quality: Quality) -> SceneResults {
    let (w, h, reps) = if quick { (320, 240, 1) } else { (640, 480, 5) };
    let m = mesh::load(&data(file)).unwrap();
    let (bake_s, (bytes, report)) =
        timed(reps, || bake::bake(&m, p, [0; 16], &mut |_| {}).unwrap());
    let dir = tempfile::tempdir().unwrap();
    let lsb = dir.path().join(format!("{name}.lsb"));
    linespace::output::write(&lsb, &bytes).unwrap();
    drop(bytes);
    let open_ms = median(
        (0..21)
            .map(|_| {
                let t = Instant::now();
                let a = Asset::open(&lsb).unwrap();
                std::hint::black_box(&a);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    );
    let asset = Asset::open(&lsb).unwrap();
    let fr = Frame::of(&asset, name);
    let input = PeerInput::new(&m, &asset);
    drop(m);
    let kept = input.kept.len();
    assert_eq!(kept, report.kept_triangles);

    let dev = EmbreeDevice::new();
    let (embree_s, embree) = timed(reps, || Embree::build(&dev, &input, quality));
    let (obvhs_s, obvhs) = timed(reps, || Obvhs::build(&input, quality));
    let per_tri = |b: f64| b / kept as f64;
    let build = format!(
        "| {name} | {} | {}, {} | {bake_s:.3} | {:.1} ({}) | {open_ms:.3} | {embree_s:.3} | {:.1} | {obvhs_s:.3} | {:.1} |",
        th(kept),
        p.n,
        p.depth,
        per_tri(report.file_bytes as f64),
        human_bytes(report.file_bytes),
        per_tri(embree.bytes as f64),
        per_tri(obvhs.bytes() as f64),
    );

    let ours = Tracer::new(asset.view(), Accel::LineSpace);
    let cam = fr.camera_rays(w, h);
    let Secondary {
        shadow,
        diffuse,
        shading,
    } = secondary_rays(&asset, &fr, &cam);
    let nthreads = rayon::current_num_threads();
    let mut rays = vec![];
    let mut agree = vec![];
    for (kind, rs) in [("camera", &cam), ("shadow", &shadow), ("diffuse", &diffuse)] {
        // Agreement (untimed).
        let oc: Vec<_> = rs
            .par_iter()
            .map(|r| ours.closest_hit(r).unwrap().map(|h| (h.prim, h.t)))
            .collect();
        let ec: Vec<_> = rs.par_iter().map(|r| embree.closest(r)).collect();
        let bc: Vec<_> = rs.par_iter().map(|r| obvhs.closest(r)).collect();
        let oa: Vec<bool> = rs.par_iter().map(|r| ours.any_hit(r).unwrap()).collect();
        let ea: Vec<bool> = rs.par_iter().map(|r| embree.any(r)).collect();
        let ba: Vec<bool> = rs.par_iter().map(|r| obvhs.any(r)).collect();
        let hits = |v: &[Option<(u32, f32)>]| th(v.iter().filter(|h| h.is_some()).count());
        let count = |v: &[bool]| th(v.iter().filter(|&&b| b).count());
        let (et, ed) = compare_closest(&oc, &ec);
        let (bt, bd) = compare_closest(&oc, &bc);
        let diff = |a: &[bool], b: &[bool]| a.iter().zip(b).filter(|(x, y)| x != y).count();
        agree.push(format!(
            "| {name} | {kind} | closest | {} / {} / {} | {et} | **{ed}** | {bt} | **{bd}** |",
            hits(&oc),
            hits(&ec),
            hits(&bc)
        ));
        agree.push(format!(
            "| {name} | {kind} | any | {} / {} / {} | | **{}** | | **{}** |",
            count(&oa),
            count(&ea),
            count(&ba),
            diff(&oa, &ea),
            diff(&oa, &ba)
        ));
        // Rates, one ray at a time and eight together (ours only; the
        // peers answer the same rays one at a time in both rows).
        let one_closest = each(|r: &Ray| ours.closest_hit(r).unwrap().is_some());
        let eight_closest = |c: &[Ray]| closest8(&ours, c).iter().flatten().count();
        let one_any = each(|r: &Ray| ours.any_hit(r).unwrap());
        let eight_any = |c: &[Ray]| any8(&ours, c).into_iter().filter(|&b| b).count();
        type Query<'q> = &'q (dyn Fn(&[Ray]) -> usize + Sync);
        let queries: [(&str, bool, Query); 4] = [
            ("closest", false, &one_closest),
            ("closest, 8 together", false, &eight_closest),
            ("any", true, &one_any),
            ("any, 8 together", true, &eight_any),
        ];
        for (query, any, q) in queries {
            for threads in [false, true] {
                let [a, e, b] = if any {
                    rates(
                        rs,
                        (
                            q,
                            each(|r: &Ray| embree.any(r)),
                            each(|r: &Ray| obvhs.any(r)),
                        ),
                        threads,
                        reps,
                    )
                } else {
                    rates(
                        rs,
                        (
                            q,
                            each(|r: &Ray| embree.closest(r).is_some()),
                            each(|r: &Ray| obvhs.closest(r).is_some()),
                        ),
                        threads,
                        reps,
                    )
                };
                rays.push(format!(
                    "| {name} | {kind} ({}) | {query} | {} | **{a:.2}** | {e:.2} | {b:.2} | {:.2} | {:.2} |",
                    th(rs.len()),
                    if threads { nthreads } else { 1 },
                    a / e,
                    a / b
                ));
            }
        }
    }
    // Approximate shadows against the peers' exact ones, on the shadow rays,
    // with their error: the share of decisions that differ from exact, and
    // mean FLIP of the hits shaded with each mode against them shaded exactly.
    let solid = SolidShafts::build(asset.view());
    let approx = ours.with_solid(&solid);
    let exact: Vec<bool> = shadow
        .par_iter()
        .map(|r| ours.any_hit(r).unwrap())
        .collect();
    let reference = shaded(&shading, &exact, w, h);
    let deepest = p.depth - 1;
    // Shaft answers at the root and at the deepest inner level, and solid
    // root shafts from the origin on (a single asset's shadow rays start
    // inside its root, so a solid `near` of 1 or more would never answer).
    let shaft = |level, near| Shadow::Shaft { level, near };
    let mut modes = vec![Shadow::Exact, shaft(0, 4.0)];
    if deepest > 0 {
        modes.extend([shaft(deepest, 4.0), shaft(deepest, 1.0)]);
    }
    modes.push(Shadow::Solid { near: 0.0 });
    let mut shadows = vec![];
    for mode in modes {
        let got: Vec<bool> = shadow
            .par_iter()
            .map(|r| approx.occluded(r, mode).unwrap())
            .collect();
        let wrong = got.iter().zip(&exact).filter(|(a, b)| a != b).count();
        // Mean over the hit pixels: the misses are black in both images.
        let map = flip(
            &reference,
            &shaded(&shading, &got, w, h),
            w as usize,
            h as usize,
            DEFAULT_PPD,
        )
        .map;
        let err = shading.iter().map(|&(i, _)| f64::from(map[i])).sum::<f64>()
            / shading.len().max(1) as f64;
        for threads in [false, true] {
            let [a, e, b] = rates(
                &shadow,
                (
                    each(|r: &Ray| approx.occluded(r, mode).unwrap()),
                    each(|r: &Ray| embree.any(r)),
                    each(|r: &Ray| obvhs.any(r)),
                ),
                threads,
                reps,
            );
            shadows.push(format!(
                "| {name} | {mode} | {} | **{a:.2}** | {e:.2} | {b:.2} | {:.2} | {:.2} | {} ({:.2}%) | {err:.4} |",
                if threads { nthreads } else { 1 },
                a / e,
                a / b,
                th(wrong),
                100.0 * wrong as f64 / shadow.len().max(1) as f64,
            ));
        }
    }
    drop((embree, obvhs, dev));

    // Time to first frame, each in a fresh process.
    let raw = dir.path().join(format!("{name}.tris"));
    input.write(&fr, &raw);
    let ff_reps = if quick { 1 } else { 5 };
    let [o, e, b] = first_frames(&lsb, &raw, ff_reps);
    let first = format!(
        "| {name} | {:.1} / {:.1} / **{:.1}** | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {} / {} / {} | {} / {} / {} |",
        o.0,
        o.1,
        o.2,
        e.0,
        e.1,
        e.2,
        b.0,
        b.1,
        b.2,
        th(o.3),
        th(e.3),
        th(b.3),
        th(o.4),
        th(e.4),
        th(b.4)
    );
    SceneResults {
        build,
        rays,
        shadows,
        agree,
        first,
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--first-frame") {
        first_frame_child(&args[i + 1], Path::new(&args[i + 2]));
        return;
    }
    let quick = args.iter().any(|a| a == "--quick");
    // `--peers-high`: the peers' slowest, best builds for the build, ray and
    // shadow tables (time to first frame keeps their default builds).
    let quality = if args.iter().any(|a| a == "--peers-high") {
        Quality::High
    } else {
        Quality::Medium
    };
    // Each mesh is baked at the n, d that traced these rays fastest in total among
    // those tried (README); `--params SCENE=N,D` bakes it at n N, depth D
    // instead, e.g. the thesis's 6, 3.
    let p = |n, depth| Params { n, depth };
    let all = [
        ("bunny", "stanford-bunny.obj", p(10, 2)),
        ("dragon", "dragon_vrip.ply.gz", p(6, 3)),
        ("sponza", "sponza.obj", p(5, 3)),
    ];
    let params = |scene: &str, default: Params| {
        args.windows(2)
            .filter(|w| w[0] == "--params")
            .filter_map(|w| w[1].strip_prefix(scene)?.strip_prefix('='))
            .next_back()
            .map_or(default, |nd| {
                let (n, d) = nd.split_once(',').expect("--params SCENE=N,D");
                p(n.parse().expect("n"), d.parse().expect("depth"))
            })
    };
    let scenes = if quick { &all[..1] } else { &all[..] };
    // `--scene NAME` (repeatable) runs only the scenes named.
    let only: Vec<&str> = args
        .windows(2)
        .filter(|w| w[0] == "--scene")
        .map(|w| w[1].as_str())
        .collect();
    let named = |s: &str| scenes.iter().any(|(name, ..)| *name == s);
    for w in args.windows(2) {
        let scene = match w[0].as_str() {
            "--scene" => w[1].as_str(),
            "--params" => w[1].split('=').next().unwrap_or(""),
            _ => continue,
        };
        assert!(named(scene), "{} {}: no such scene here", w[0], w[1]);
    }
    let results: Vec<SceneResults> = scenes
        .iter()
        .filter(|(name, ..)| only.is_empty() || only.contains(name))
        .map(|&(name, file, default)| {
            eprintln!("peers: {name}");
            run_scene(name, file, params(name, default), quick, quality)
        })
        .collect();
    let threads = rayon::current_num_threads();
    let rows = |f: fn(&SceneResults) -> &[String]| -> Vec<&String> {
        results.iter().flat_map(f).collect()
    };
    table(
        &format!(
            "Build ({threads} threads for our bake and obvhs's build; peers' builds: {}; our walks: {})",
            match quality {
                Quality::Medium => "Embree's default (medium) quality, obvhs medium_build",
                Quality::High => "Embree high quality, obvhs very_slow_build",
            },
            linespace::trace::walk_isa()
        ),
        &[
            "scene",
            "triangles",
            "ours n, d",
            "ours bake (s)",
            "ours file (B/tri)",
            "ours open (ms, median of 21)",
            "Embree build (s)",
            "Embree (B/tri)",
            "obvhs build (s)",
            "obvhs (B/tri)",
        ],
        &rows(|r| std::slice::from_ref(&r.build)),
    );
    table(
        "Rays (Mrays/s, best pass of interleaved rounds)",
        &[
            "scene",
            "rays",
            "query",
            "threads",
            "ours",
            "Embree",
            "obvhs",
            "ours / Embree",
            "ours / obvhs",
        ],
        &rows(|r| &r.rays),
    );
    table(
        "Shadow rays, exact and approximate (Mrays/s against the peers' exact any hit; error against our exact answers: decisions that differ, mean FLIP over the shaded hits' pixels)",
        &["scene", "ours", "threads", "ours", "Embree", "obvhs", "ours / Embree", "ours / obvhs", "wrong", "mean FLIP"],
        &rows(|r| &r.shadows),
    );
    table(
        "Agreement with ours (same rays)",
        &[
            "scene",
            "rays",
            "query",
            "hits ours / Embree / obvhs",
            "Embree ties",
            "Embree disagree",
            "obvhs ties",
            "obvhs disagree",
        ],
        &rows(|r| &r.agree),
    );
    table(
        &format!("Time to first frame from a fresh process (ms, medians of each: ready (open or build) / {FRAME_W}×{FRAME_H} primary and shadow rays / total, {threads} threads; the peers' default builds; ours traces rays eight together)"),
        &["scene", "ours (open / frame / total)", "Embree (device and build / frame / total)", "obvhs (build / frame / total)", "hits ours / Embree / obvhs", "shadowed ours / Embree / obvhs"],
        &rows(|r| std::slice::from_ref(&r.first)),
    );
}

/// Prints a Markdown table: a `##` title, the header row, its rule, the rows.
fn table(title: &str, header: &[&str], rows: &[&String]) {
    println!("## {title}\n");
    println!("| {} |", header.join(" | "));
    println!("|{}", "---|".repeat(header.len()));
    for r in rows {
        println!("{r}");
    }
    println!();
}
