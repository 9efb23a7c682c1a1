//! The numerical stress suite: property tests of the exact tracer against a
//! double-precision reference under hostile numbers, and bounded in-test
//! fuzzing of every parser (`.lsb`, scene RON, OBJ/PLY/glTF).
//!
//! Budget: every test runs a fixed number of cases and finishes in seconds
//! under `cargo test --release`; `--nocapture` shows the counts each test
//! printed (rays tried, leaks, mismatches, inputs fuzzed).
//!
//! Determinism: every property runs with a fixed seed (`RngSeed::Fixed`) and
//! `failure_persistence: None`, so a run never writes a
//! `proptest-regressions/` file and never depends on one: the source alone
//! decides which cases run. A failure prints proptest's minimal case; a real
//! bug found that way is kept as its own test (marked `#[ignore = "bug: …"]`
//! until fixed) rather than as a regression file. The fuzz loops draw input
//! `i` from `Rng(seed + i)`, and a panic reports that `i` and seed.

mod common;

use std::collections::HashSet;
use std::fmt::Debug;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Mutex, OnceLock};

use common::*;
use glam::{DAffine3, DMat3, DQuat, DVec3, Vec3};
use linespace::bake::{self, BakeError, Params};
use linespace::format::{self, Asset, Header, HEADER_SIZE};
use linespace::geom::{triangle_is_valid, RayError};
use linespace::mesh::{self, generate, TriMesh};
use linespace::render::world::{Mode, SceneHit, World};
use linespace::scene::desc::SceneDesc;
use linespace::scene::{LoadOptions, Scene};
use linespace::solid::SolidShafts;
use linespace::tlas::TlasKind;
use linespace::trace::{Accel, Hit, Ray, Shadow, Tracer};
use proptest::prelude::{any, prop, Just, Strategy};
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use proptest::{prop_assert, prop_assert_eq, prop_oneof};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

// ---------------------------------------------------------------------------
// Harness

/// A fixed seed and no regression files (see the module docs).
fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        max_shrink_iters: 128,
        ..Config::default()
    }
}

/// Runs a property; a failure (or a panic inside `test`) fails the test with
/// proptest's minimal input.
fn check_property<S>(
    name: &str,
    cases: u32,
    seed: u64,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S: Strategy,
    S::Value: Debug,
{
    let mut runner = TestRunner::new(config(cases, seed));
    if let Err(e) = runner.run(&strategy, test) {
        panic!("{name} (proptest seed {seed}): {e}");
    }
}

/// A counter shared by a property's cases.
#[derive(Default)]
struct Count(AtomicU64);

impl Count {
    fn add(&self, k: u64) {
        self.0.fetch_add(k, Relaxed);
    }
    fn get(&self) -> u64 {
        self.0.load(Relaxed)
    }
}

/// Runs `one` on `inputs` inputs, input `i` drawing from `Rng(seed + i)`.
/// A panic is caught and reported with the input's index; `one` answers
/// whether the parser accepted the input.
fn fuzz(name: &str, inputs: u64, seed: u64, one: impl Fn(&mut Rng) -> bool) -> (u64, u64) {
    let (mut ok, mut panics) = (0u64, Vec::new());
    for i in 0..inputs {
        let mut rng = Rng(seed.wrapping_add(i));
        match catch_unwind(AssertUnwindSafe(|| one(&mut rng))) {
            Ok(true) => ok += 1,
            Ok(false) => {}
            Err(e) => {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                panics.push(format!("input {i} (Rng({})): {msg}", seed.wrapping_add(i)));
            }
        }
    }
    eprintln!(
        "{name}: {inputs} inputs fuzzed, {ok} accepted, {} rejected, {} panics",
        inputs - ok - panics.len() as u64,
        panics.len()
    );
    assert!(
        panics.is_empty(),
        "{name}: {} inputs panicked:\n{}",
        panics.len(),
        panics[..panics.len().min(10)].join("\n")
    );
    (inputs, ok)
}

// ---------------------------------------------------------------------------
// The double-precision reference

/// Möller–Trumbore in f64 without range checks: `(t, u, v)`, or `None` when
/// the ray is parallel to the triangle's plane or the triangle is degenerate.
/// Inputs are f32, so exact in f64; the result is correctly rounded to ~1e-15.
fn mt64(tri: &[f32; 9], o: DVec3, d: DVec3) -> Option<(f64, f64, f64)> {
    let p = |k: usize| {
        DVec3::new(
            tri[3 * k] as f64,
            tri[3 * k + 1] as f64,
            tri[3 * k + 2] as f64,
        )
    };
    let (v0, v1, v2) = (p(0), p(1), p(2));
    let (e1, e2) = (v1 - v0, v2 - v0);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - v0;
    let u = s.dot(pv) * inv;
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    let t = e2.dot(q) * inv;
    t.is_finite().then_some((t, u, v))
}

/// Relative `t` within which two different triangles count as tied: the only
/// case in which the tracer may name another triangle than the reference.
const TIE_T: f64 = 1e-6;
/// Barycentric slack of the reference: closed triangles, slightly enlarged,
/// so that the f64 reference is itself watertight at shared edges and
/// vertices (plain Möller–Trumbore is not); 1e-9 moves `t` far less than
/// [`TIE_T`].
const REF_UV: f64 = 1e-9;
/// Slack of the tolerant tests: whether the tracer's triangle is hit at all
/// and whether a hit lies near an edge. Relative to the magnitude of the
/// coordinates involved (origin and hit point), like f32 rounding, and
/// converted to barycentrics with the triangle's size: 1e-5 is ~100 ulps.
const TIE_REL: f64 = 1e-5;

/// Barycentric slack of a hit test: absolute, or [`TIE_REL`]-style relative.
#[derive(Clone, Copy)]
enum Slack {
    Bary(f64),
    Rel(f64),
}

/// One f64 hit: `t`, triangle, whether the ray leaves through the
/// triangle's front (`sign > 0`: along the normal), and whether the point is
/// within [`TIE_REL`] of an edge.
#[derive(Debug, Clone, Copy)]
struct RefHit {
    t: f64,
    prim: u32,
    sign: f64,
    near_edge: bool,
}

/// `t_slack`: how far outside `[tmin, tmax]` the hit may lie.
fn hit64(tri: &[f32; 9], r: &Ray, slack: Slack, t_slack: f64) -> Option<RefHit> {
    let (o, d) = (r.origin.as_dvec3(), r.dir.as_dvec3());
    let (t, u, v) = mt64(tri, o, d)?;
    let p = |k: usize| {
        DVec3::new(
            tri[3 * k] as f64,
            tri[3 * k + 1] as f64,
            tri[3 * k + 2] as f64,
        )
    };
    let size = (p(1) - p(0))
        .length()
        .max((p(2) - p(1)).length())
        .max((p(0) - p(2)).length());
    // Rounding scale: coordinates of the origin and of the hit point.
    let mag = o.abs().max_element() + (d * t).length() + (o + d * t).abs().max_element();
    let rel = |x: f64| x * mag / size;
    let slack = match slack {
        Slack::Bary(x) => x,
        Slack::Rel(x) => rel(x),
    };
    let inside = u >= -slack && v >= -slack && u + v <= 1.0 + slack;
    let in_range = t >= r.tmin as f64 - t_slack && t <= r.tmax as f64 + t_slack;
    (inside && in_range).then(|| {
        let n = (p(1) - p(0)).cross(p(2) - p(0));
        RefHit {
            t,
            prim: 0,
            sign: d.dot(n).signum(),
            near_edge: u.min(v).min(1.0 - u - v).abs() < rel(TIE_REL),
        }
    })
}

/// Every reference hit of `r` (slack [`REF_UV`], the ray's own interval).
fn hits64(tris: &[[f32; 9]], r: &Ray) -> Vec<RefHit> {
    tris.iter()
        .enumerate()
        .filter_map(|(i, tri)| {
            hit64(tri, r, Slack::Bary(REF_UV), 0.0).map(|h| RefHit {
                prim: i as u32,
                ..h
            })
        })
        .collect()
}

/// Winding number of a closed, outward-facing mesh around `p` (1 inside,
/// 0 outside): exits minus entries of a ray from `p`, along random
/// directions until one passes no edge closely.
fn winding(tris: &[[f32; 9]], p: Vec3) -> i64 {
    let mut rng = Rng(0x3141_5926);
    let mut net = 0;
    for _ in 0..10 {
        let r = Ray::new(p, rng.unit());
        let hits: Vec<RefHit> = tris
            .iter()
            .filter_map(|t| hit64(t, &r, Slack::Bary(0.0), 0.0))
            .collect();
        net = hits.iter().map(|h| h.sign as i64).sum();
        if hits.iter().all(|h| !h.near_edge) {
            break;
        }
    }
    net
}

/// How a tracer's closest hit relates to the f64 reference.
#[derive(Debug)]
enum Verdict {
    Same,
    /// Another triangle within [`TIE_T`] of the reference `t` (through a
    /// shared edge or vertex), or a hit at the very start of the interval.
    Tie,
    /// A *touching contact* one side sees and the other does not: every
    /// reference hit the tracer passed lies within [`TIE_REL`] of an edge and
    /// the winding number does not change across them (the ray only touches
    /// the surface there, at a reflex edge or saddle vertex, and f32 rounding
    /// may keep it on either side); or the tracer's own hit is such a contact,
    /// near an edge, that f64 misses.
    Touch,
    Mismatch(String),
}

/// Compares a tracer's closest hit with the f64 reference. `scale` bounds the
/// coordinates involved, for the absolute part of the `t` tolerances (`t`
/// is in units of the ray's direction, so these divide by its length).
/// `closed`: the mesh is closed and outward-facing, so winding numbers
/// decide touching contacts (on open meshes no hit may be passed).
/// Counts a verdict of [`judge`] as a tie, a touch or a mismatch; a mismatch
/// is also a failure, described by `what`.
fn tally(
    v: Verdict,
    [ties, touches, mismatches]: [&Count; 3],
    what: impl FnOnce() -> String,
    failures: &mut Vec<String>,
) {
    match v {
        Verdict::Same => {}
        Verdict::Tie => ties.add(1),
        Verdict::Touch => touches.add(1),
        Verdict::Mismatch(m) => {
            mismatches.add(1);
            failures.push(format!("{}: {m}", what()));
        }
    }
}

/// Fails the case if anything failed, showing the first five.
fn no_failures(failures: &[String]) -> Result<(), TestCaseError> {
    if failures.is_empty() {
        return Ok(());
    }
    Err(TestCaseError::fail(format!(
        "{} failures, first: {}",
        failures.len(),
        failures[..failures.len().min(5)].join("\n")
    )))
}

fn judge(tris: &[[f32; 9]], r: &Ray, got: Option<Hit>, scale: f64, closed: bool) -> Verdict {
    let all = hits64(tris, r);
    let want = all
        .iter()
        .copied()
        .min_by(|a, b| a.t.total_cmp(&b.t).then(a.prim.cmp(&b.prim)));
    let d = r.dir.as_dvec3();
    let tie_abs = 1e-6 * scale / d.length();
    let close = |a: f64, b: f64| (a - b).abs() <= TIE_T * b.abs() + tie_abs;
    let th = match got {
        None => None,
        Some(h) => match hit64(&tris[h.prim as usize], r, Slack::Rel(TIE_REL), tie_abs) {
            Some(x) => Some(x),
            None => {
                return Verdict::Mismatch(format!("tracer: {h:?}, not hit in f64; f64: {want:?}"))
            }
        },
    };
    if let (Some(h), Some(w), Some(x)) = (got, want, th) {
        if h.prim == w.prim {
            let tol = 1e-4 * w.t.abs() + 1e-5 * scale / d.length();
            return if (h.t as f64 - w.t).abs() <= tol {
                Verdict::Same
            } else {
                Verdict::Mismatch(format!("same triangle, t {} vs f64 {}", h.t, w.t))
            };
        }
        if close(x.t, w.t) {
            return Verdict::Tie;
        }
    }
    // Reference hits the tracer passed, beyond the start of the interval
    // (an origin on the surface may see its hit at t = 0 or not).
    let stop = th.map_or(f64::INFINITY, |x| x.t - TIE_T * x.t.abs() - tie_abs);
    let start = r.tmin as f64 + tie_abs;
    let passed: Vec<RefHit> = all
        .iter()
        .copied()
        .filter(|x| x.t < stop && x.t > start)
        .collect();
    let own_is_event = th.is_none_or(|x| all.iter().any(|y| close(y.t, x.t)));
    let own_ok = own_is_event || th.is_some_and(|x| x.near_edge);
    let fail = || {
        Verdict::Mismatch(format!(
            "tracer: {got:?} (f64 of it: {th:?}), f64: {want:?}"
        ))
    };
    if !own_ok {
        return fail();
    }
    if passed.is_empty() {
        return if own_is_event {
            Verdict::Tie
        } else {
            Verdict::Touch
        };
    }
    if !closed || !passed.iter().all(|x| x.near_edge) {
        return fail();
    }
    let last = passed.iter().map(|x| x.t).fold(f64::NEG_INFINITY, f64::max);
    let o = r.origin.as_dvec3();
    let q_t = th.map_or(2.0 * last + 1.0, |x| 0.5 * (last + x.t));
    let before = winding(
        tris,
        (o + d * (r.tmin as f64).max(start.min(0.5 * passed[0].t))).as_vec3(),
    );
    let after = winding(tris, (o + d * q_t).as_vec3());
    if before == after {
        Verdict::Touch
    } else {
        fail()
    }
}

// ---------------------------------------------------------------------------
// Meshes

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Sphere,
    Torus,
    Knot,
    /// `spot.obj` from the data folder (closed, genus 0), when present.
    Spot,
    /// An open 8×8 plane (not closed: boundary tests only).
    Plane,
}

/// A mesh and points strictly inside it (none for open meshes).
struct Solid {
    mesh: TriMesh,
    inside: Vec<Vec3>,
}

fn solid(shape: Shape) -> Option<&'static Solid> {
    static CELLS: [OnceLock<Option<Solid>>; 5] = [const { OnceLock::new() }; 5];
    CELLS[shape as usize]
        .get_or_init(|| make_solid(shape))
        .as_ref()
}

fn make_solid(shape: Shape) -> Option<Solid> {
    use std::f32::consts::TAU;
    let mut rng = Rng(0x51de + shape as u64);
    let mut inside = Vec::new();
    let mesh = match shape {
        Shape::Sphere => {
            // Triangle planes of icosphere(3) are ~0.99 from the centre.
            inside.extend([Vec3::ZERO, Vec3::X * 0.5, Vec3::Y * -0.5, Vec3::Z * 0.5]);
            for _ in 0..60 {
                inside.push(rng.unit() * 0.85 * rng.f32().cbrt());
            }
            generate::icosphere(3)
        }
        Shape::Torus => {
            // Tube radius 0.3, polygon inradius 0.3·cos(π/16) ≈ 0.294.
            for _ in 0..64 {
                let (th, ph, rho) = (TAU * rng.f32(), TAU * rng.f32(), 0.2 * rng.f32());
                let ring = 1.0 + rho * ph.cos();
                inside.push(Vec3::new(ring * th.cos(), ring * th.sin(), rho * ph.sin()));
            }
            generate::torus(1.0, 0.3, 48, 16)
        }
        Shape::Knot => {
            // Within 0.1 of the (2, 3) knot's centre curve; tube inradius ≈ 0.29.
            for _ in 0..64 {
                let phi = TAU * rng.f32();
                let r = 2.0 + (3.0 * phi).cos();
                let c = Vec3::new(
                    r * (2.0 * phi).cos(),
                    r * (2.0 * phi).sin(),
                    -(3.0 * phi).sin(),
                );
                inside.push(c + rng.unit() * 0.1 * rng.f32());
            }
            generate::torus_knot(2, 3, 128, 12)
        }
        Shape::Spot => {
            let m = real_mesh("spot.obj")?;
            // Inside: odd crossing parity along five random directions, all agreeing.
            let tris = m.corners();
            let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            for p in &m.positions {
                lo = lo.min(Vec3::from(*p));
                hi = hi.max(Vec3::from(*p));
            }
            let mut tries = 0;
            while inside.len() < 32 && tries < 4000 {
                tries += 1;
                let p = lo + (hi - lo) * Vec3::new(rng.f32(), rng.f32(), rng.f32());
                let parity: Vec<usize> = (0..5)
                    .map(|_| {
                        let r = Ray::new(p, rng.unit());
                        tris.iter()
                            .filter(|t| hit64(t, &r, Slack::Bary(0.0), 0.0).is_some())
                            .count()
                            % 2
                    })
                    .collect();
                if parity.iter().all(|&x| x == 1) {
                    inside.push(p);
                }
            }
            m
        }
        Shape::Plane => generate::plane(8),
    };
    Some(Solid { mesh, inside })
}

fn edges(m: &TriMesh) -> Vec<(u32, u32)> {
    let mut e = HashSet::new();
    for t in &m.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            e.insert((a.min(b), a.max(b)));
        }
    }
    let mut e: Vec<_> = e.into_iter().collect();
    e.sort_unstable();
    e
}

/// What a bake case varies: mesh, subdivision, scale, placement, and the
/// magnitude of ray directions.
#[derive(Debug, Clone)]
struct BakeCase {
    shape: Shape,
    n: u32,
    depth: u32,
    /// Scale `10^scale_exp`.
    scale_exp: f64,
    /// Translated to about 1e6 from the origin.
    far: bool,
    /// Ray directions have magnitude about `10^dir_exp`.
    dir_exp: i32,
    seed: u64,
}

fn bake_case(shapes: Vec<Shape>) -> impl Strategy<Value = BakeCase> {
    (
        prop::sample::select(shapes),
        2u32..=6,
        1u32..=3,
        prop_oneof![
            2 => (-6.0..=6.0f64).prop_map(|e| (e, false)),
            1 => prop::sample::select(vec![-6.0, 0.0, 6.0]).prop_map(|e| (e, false)),
            // 1e6 away: smaller meshes would round to nothing in f32.
            1 => (2.0..=5.0f64).prop_map(|e| (e, true)),
        ],
        prop_oneof![Just(0), Just(-30), Just(30), -30i32..=30],
        any::<u64>(),
    )
        .prop_map(
            |(shape, n, depth, (scale_exp, far), dir_exp, seed)| BakeCase {
                shape,
                n,
                depth,
                scale_exp,
                far,
                dir_exp,
                seed,
            },
        )
}

/// A baked, placed mesh of a case; everything in the asset's local frame.
struct Baked {
    asset: Asset,
    /// Vertices and inside points, local frame (exactly the baked ones).
    positions: Vec<Vec3>,
    inside: Vec<Vec3>,
    edges: Vec<(u32, u32)>,
    /// Centre of the mesh's bounds in the local frame.
    center: Vec3,
    /// The mesh's size.
    size: f32,
    dir_scale: f32,
}

fn bake_placed(c: &BakeCase) -> Option<Baked> {
    let sol = solid(c.shape)?;
    let s = 10f64.powf(c.scale_exp) as f32;
    let off = if c.far {
        Vec3::new(1e6, -1e6, 1e6)
    } else {
        Vec3::ZERO
    };
    let m = scaled(&sol.mesh, s, off);
    let asset = bake_mesh(&m, c.n, c.depth);
    let h = asset.header();
    let fo = Vec3::from(h.frame_offset.map(|x| x as f32));
    let local = |p: Vec3| p - fo;
    let positions = m.positions.iter().map(|p| local(Vec3::from(*p))).collect();
    let inside = sol.inside.iter().map(|p| local(*p * s + off)).collect();
    let (lo, hi) = (Vec3::from(h.bounds_min), Vec3::from(h.bounds_max));
    Some(Baked {
        positions,
        inside,
        edges: edges(&sol.mesh),
        center: (lo + hi) * 0.5,
        size: (hi - lo).max_element(),
        dir_scale: 10f32.powi(c.dir_exp),
        asset,
    })
}

/// A uniform point on a segment or triangle given by corners.
fn on_edge(rng: &mut Rng, a: Vec3, b: Vec3) -> Vec3 {
    match rng.below(3) {
        0 => (a + b) * 0.5,
        1 => a + (b - a) * (1.0 / 3.0),
        _ => a + (b - a) * rng.f32(),
    }
}

fn axis(k: usize, sign: f32) -> Vec3 {
    let mut d = Vec3::ZERO;
    d[k] = sign;
    d
}

// ---------------------------------------------------------------------------
// 1. Rays from inside closed meshes

const INSIDE_RAYS: usize = 160;

fn inside_rays(name: &str, shapes: Vec<Shape>, cases: u32, seed: u64) {
    let (rays, leaks, mismatches, ties, touches, structure) = (
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
    );
    let (cases_run, outside) = (Count::default(), Count::default());
    check_property(name, cases, seed, bake_case(shapes), |c| {
        let Some(b) = bake_placed(&c) else {
            return Ok(());
        };
        cases_run.add(1);
        let v = b.asset.view();
        let ls = Tracer::new(v, Accel::LineSpace);
        let tree = Tracer::new(v, Accel::Tree);
        let brute = Tracer::new(v, Accel::Brute);
        let mut rng = Rng(c.seed);
        let mut failures = Vec::new();
        let scale = (b.center.abs().max_element() + b.size) as f64;
        let closed = true;
        for k in 0..INSIDE_RAYS {
            let o = b.inside[rng.below(b.inside.len())];
            let (kind, dir, origin) = match k % 6 {
                0 => ("random", rng.unit(), o),
                1 => {
                    let p = b.positions[rng.below(b.positions.len())];
                    ("vertex", p - o, o)
                }
                2 | 3 => {
                    let (i, j) = b.edges[rng.below(b.edges.len())];
                    let p = on_edge(&mut rng, b.positions[i as usize], b.positions[j as usize]);
                    ("shared edge", p - o, o)
                }
                4 => {
                    let s = if rng.below(2) == 0 { 1.0 } else { -1.0 };
                    ("axis", axis(rng.below(3), s), o)
                }
                _ if c.shape == Shape::Sphere => {
                    // Exactly through a vertex: the origin differs from the
                    // vertex in one coordinate only, moved halfway to the
                    // centre plane (inside: the sphere is convex and
                    // symmetric in each axis plane).
                    let p = b.positions[rng.below(b.positions.len())];
                    let w = (p - b.center).abs();
                    let a = if w.x >= w.y && w.x >= w.z {
                        0
                    } else if w.y >= w.z {
                        1
                    } else {
                        2
                    };
                    let mut q = p;
                    q[a] = b.center[a] + (p[a] - b.center[a]) * 0.5;
                    ("exactly through vertex", axis(a, (p[a] - q[a]).signum()), q)
                }
                _ => ("random", rng.unit(), o),
            };
            let r = Ray::new(origin, dir * b.dir_scale);
            if r.check().is_err() {
                continue;
            }
            rays.add(1);
            let a = ls.closest_hit(&r).unwrap();
            let t = tree.closest_hit(&r).unwrap();
            let any = ls.any_hit(&r).unwrap();
            if a.is_none() || t.is_none() || !any {
                // Rounding the placed mesh may leave a point near the
                // surface outside: only a point inside the f32 mesh counts.
                if winding(v.triangles(), origin) == 0 {
                    outside.add(1);
                    continue;
                }
                leaks.add(1);
                failures.push(format!(
                    "LEAK {kind}: {r:?}: linespace {a:?} tree {t:?} any {any}"
                ));
                continue;
            }
            let want = brute.closest_hit(&r).unwrap();
            if !same_hit(a, want) || !same_hit(t, want) {
                structure.add(1);
                failures.push(format!(
                    "{kind}: {r:?}: linespace {a:?} tree {t:?} f32 brute force {want:?}"
                ));
            }
            tally(
                judge(v.triangles(), &r, a, scale, closed),
                [&ties, &touches, &mismatches],
                || format!("{kind}: {r:?}"),
                &mut failures,
            );
        }
        no_failures(&failures)
    });
    eprintln!(
        "{name}: {} cases, {} rays from inside, {} leaks, {} mismatches vs f64, {} ties, \
         {} touching contacts, {} differences from f32 brute force \
         ({} origins outside after rounding, skipped)",
        cases_run.get(),
        rays.get(),
        leaks.get(),
        mismatches.get(),
        ties.get(),
        touches.get(),
        structure.get(),
        outside.get()
    );
    // Every case and ray ran, and the skipped origins stay rare: a leak
    // cannot hide among them.
    assert_eq!(cases_run.get(), u64::from(cases), "{name}: cases skipped");
    assert_eq!(
        rays.get(),
        cases_run.get() * INSIDE_RAYS as u64,
        "{name}: rays refused"
    );
    assert!(
        100 * outside.get() <= rays.get(),
        "{name}: {} origins outside",
        outside.get()
    );
}

#[test]
fn inside_rays_never_leak_and_match_f64() {
    inside_rays(
        "inside generated meshes",
        vec![Shape::Sphere, Shape::Torus, Shape::Knot],
        48,
        0x1_0001,
    );
}

#[test]
fn inside_rays_real_mesh() {
    if solid(Shape::Spot).is_none() {
        return;
    }
    inside_rays("inside spot.obj", vec![Shape::Spot], 12, 0x1_0002);
}

// ---------------------------------------------------------------------------
// 2. Boundary planes, axis-parallel rays, extreme magnitudes

const BOUNDARY_RAYS: usize = 160;

#[test]
fn boundary_plane_and_axis_rays_match_brute_force_and_f64() {
    let (rays, structural, mismatches, ties, touches) = (
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
    );
    let shapes = vec![Shape::Sphere, Shape::Torus, Shape::Knot, Shape::Plane];
    check_property("boundary rays", 48, 0x2_0001, bake_case(shapes), |c| {
        let Some(b) = bake_placed(&c) else {
            return Ok(());
        };
        let v = b.asset.view();
        let h = v.header();
        let (rmin, size) = (Vec3::from(h.root_min), h.root_size);
        let ls = Tracer::new(v, Accel::LineSpace);
        let tree = Tracer::new(v, Accel::Tree);
        let brute = Tracer::new(v, Accel::Brute);
        let mut rng = Rng(c.seed);
        // A plane coordinate of the node or patch grid at some level, as the
        // tracer computes it; patches line up with child cells, so the
        // deepest level gives the patch borders of the last inner nodes.
        let grid = |rng: &mut Rng, a: usize| {
            let level = rng.below(h.depth as usize + 1) as i32;
            let cells = (h.n as f32).powi(level + 1);
            rmin[a] + rng.below(cells as usize + 1) as f32 * (size / cells)
        };
        let c0 = rmin + Vec3::splat(size * 0.5);
        let in_box = |rng: &mut Rng| {
            c0 + Vec3::new(
                rng.range(-0.6, 0.6),
                rng.range(-0.6, 0.6),
                rng.range(-0.6, 0.6),
            ) * size
        };
        let far = |rng: &mut Rng| c0 + rng.unit() * size * rng.range(1.0, 3.0);
        let scale = (c0.abs().max_element() + size) as f64;
        let closed = c.shape != Shape::Plane;
        let mut failures = Vec::new();
        for k in 0..BOUNDARY_RAYS {
            let (kind, o, d, degenerate) = match k % 8 {
                0 => {
                    let a = rng.below(3);
                    let mut o = in_box(&mut rng);
                    o[a] = grid(&mut rng, a);
                    let mut d = rng.unit();
                    d[a] = 0.0;
                    ("in a grid plane", o, d, false)
                }
                1 => {
                    let a = rng.below(3);
                    let bb = (a + 1 + rng.below(2)) % 3;
                    let mut o = in_box(&mut rng);
                    o[a] = grid(&mut rng, a);
                    o[bb] = grid(&mut rng, bb);
                    let s = if rng.below(2) == 0 { 1.0 } else { -1.0 };
                    ("along a grid line", o, axis(3 - a - bb, s), false)
                }
                2 => {
                    let corner = Vec3::new(grid(&mut rng, 0), grid(&mut rng, 1), grid(&mut rng, 2));
                    let o = far(&mut rng);
                    ("through a grid corner", o, corner - o, false)
                }
                3 => {
                    // Axis-parallel, exactly through a vertex.
                    let p = b.positions[rng.below(b.positions.len())];
                    let a = rng.below(3);
                    let s = if rng.below(2) == 0 { 1.0 } else { -1.0 };
                    let mut o = p;
                    o[a] = p[a] - s * size * rng.range(0.0, 1.5);
                    ("axis-parallel through a vertex", o, axis(a, s), false)
                }
                4 => {
                    // One ulp beside a grid plane, parallel to it or nearly so.
                    let a = rng.below(3);
                    let mut o = in_box(&mut rng);
                    let g = grid(&mut rng, a);
                    o[a] = if rng.below(2) == 0 {
                        g.next_up()
                    } else {
                        g.next_down()
                    };
                    let mut d = rng.unit();
                    d[a] = [0.0, 1e-7, -1e-7, 1e-30][rng.below(4)];
                    ("beside a grid plane", o, d, false)
                }
                5 => {
                    // Through a point on a patch border of a node face.
                    let a = rng.below(3);
                    let mut p = in_box(&mut rng);
                    p[a] = grid(&mut rng, a);
                    let bb = (a + 1) % 3;
                    p[bb] = grid(&mut rng, bb);
                    let o = far(&mut rng);
                    ("through a patch border", o, p - o, false)
                }
                6 => {
                    // Along a shared edge: in both triangles' planes, so the
                    // f64 answer is ill-conditioned; f32 brute force decides.
                    let (i, j) = b.edges[rng.below(b.edges.len())];
                    let (pa, pb) = (b.positions[i as usize], b.positions[j as usize]);
                    let o = pa + (pa - pb) * rng.range(0.0, 2.0);
                    ("along a shared edge", o, pb - pa, true)
                }
                _ => {
                    let s = if rng.below(2) == 0 { 1.0 } else { -1.0 };
                    (
                        "axis-parallel",
                        in_box(&mut rng),
                        axis(rng.below(3), s),
                        false,
                    )
                }
            };
            let r = Ray::new(o, d * b.dir_scale);
            if r.check().is_err() {
                continue;
            }
            rays.add(1);
            let want = brute.closest_hit(&r).unwrap();
            let a = ls.closest_hit(&r).unwrap();
            let t = tree.closest_hit(&r).unwrap();
            let any = ls.any_hit(&r).unwrap();
            if !same_hit(a, want) || !same_hit(t, want) || any != want.is_some() {
                structural.add(1);
                failures.push(format!(
                    "{kind}: {r:?}: linespace {a:?} tree {t:?} brute {want:?} any {any}"
                ));
            }
            if degenerate {
                continue;
            }
            tally(
                judge(v.triangles(), &r, a, scale, closed),
                [&ties, &touches, &mismatches],
                || format!("{kind}: {r:?}"),
                &mut failures,
            );
        }
        no_failures(&failures)
    });
    eprintln!(
        "boundary rays: {} rays, {} differences from f32 brute force, {} mismatches vs f64, \
         {} ties, {} touching contacts",
        rays.get(),
        structural.get(),
        mismatches.get(),
        ties.get(),
        touches.get()
    );
}

/// Rays found by an adversarial search that lost hits (see
/// [`common::boundary_leak_cases`]) give brute force's hit, one by one and
/// eight together; and axis-parallel rays over meshes up to the extent
/// limit (whose stepping constants once overflowed f32) do too.
#[test]
fn rays_along_boundaries_with_vanishing_direction_components_keep_their_hits() {
    let cases = boundary_leak_cases();
    let mut hits = 0;
    for (what, asset, r) in &cases {
        let (view, r) = (asset.view(), *r);
        let want = Tracer::new(view, Accel::Brute).closest_hit(&r).unwrap();
        hits += want.is_some() as usize;
        for a in [Accel::LineSpace, Accel::Tree] {
            let t = Tracer::new(view, a);
            assert_like_brute(&t, &r, want, &format!("{what}, {a:?}"));
            let (mut eight, mut any) = (Vec::new(), Vec::new());
            t.closest_hits(&[r; 8], &mut eight);
            t.any_hits(&[r; 8], &mut any);
            for (h, a) in eight.into_iter().zip(any) {
                assert!(same_hit(h.unwrap(), want), "{what}: eight together {r:?}");
                assert_eq!(
                    a.unwrap(),
                    want.is_some(),
                    "{what}: eight together, any hit {r:?}"
                );
            }
        }
    }
    assert_eq!(hits, cases.len(), "every case hits");
    // Axis-parallel rays over meshes up to the extent limit.
    let mut rng = Rng(0x2_0002);
    let mut compared = 0;
    let ball = generate::icosphere(2);
    for s in [1e9f32, 1e11, (bake::MAX_EXTENT * 0.45) as f32] {
        let asset = bake_mesh(&scaled(&ball, s, Vec3::ZERO), 3, 2);
        let view = asset.view();
        let (ls, brute) = (
            Tracer::new(view, Accel::LineSpace),
            Tracer::new(view, Accel::Brute),
        );
        for _ in 0..300 {
            let a = rng.below(3);
            let sign = if rng.below(2) == 0 { 1.0 } else { -1.0 };
            let mut o = Vec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ) * s;
            o[a] = -2.0 * sign * s;
            let r = Ray::new(o, axis(a, sign));
            let want = brute.closest_hit(&r).unwrap();
            let got = ls.closest_hit(&r).unwrap();
            assert!(
                same_hit(got, want),
                "scale {s}: {r:?}: {got:?}, brute force {want:?}"
            );
            compared += want.is_some() as usize;
        }
    }
    assert!(compared > 400, "{compared} hits compared");
}

// ---------------------------------------------------------------------------
// 3. NaN and infinity: rays, mesh vertices, scene files

/// Floats a hostile caller might pass.
fn wild_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => -4.0f32..4.0,
        3 => prop::sample::select(vec![
            f32::NAN,
            -f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            1e-45,
            1e-30,
            -1e-30,
            1e30,
            -1e30,
            1.0,
        ]),
        1 => proptest::num::f32::ANY,
    ]
}

fn wild_ray() -> impl Strategy<Value = Ray> {
    let t = prop_oneof![2 => Just(0.0f32), 2 => Just(f32::INFINITY), 3 => wild_f32()];
    (
        proptest::array::uniform3(wild_f32()),
        proptest::array::uniform3(wild_f32()),
        t.clone(),
        t,
    )
        .prop_map(|(o, d, tmin, tmax)| Ray {
            origin: Vec3::from(o),
            dir: Vec3::from(d),
            tmin,
            tmax,
        })
}

/// A small scene of the bundled meshes, written to `dir`; bakes are cached
/// under the target folder.
fn small_scene(dir: &Path, instances: &str) -> PathBuf {
    let meshes = format!("{ROOT}/scenes/meshes");
    let text = format!(
        r#"Scene(
    camera: (eye: (0, 2, 9), target: (0, 0, 0), width: 8, height: 8),
    lights: [Point(position: (3, 6, 5), intensity: 60), Directional(direction: (0.3, -1, -0.2))],
    meshes: {{
        "knot": (path: "{meshes}/torus-knot.obj", n: 4, depth: 2),
        "sphere": (path: "{meshes}/sphere.obj", n: 4, depth: 2),
        "plane": (path: "{meshes}/plane.obj", n: 3, depth: 2),
    }},
    instances: [{instances}],
)"#
    );
    let p = dir.join("stress.ron");
    std::fs::write(&p, text).unwrap();
    p
}

fn load_opts() -> LoadOptions {
    LoadOptions {
        cache_dir: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("stress-bakes")),
    }
}

/// Why the rules for rays (`Ray`'s doc and the scene spec) refuse `r`, written
/// out apart from [`Ray::check`] so that the two can be compared: first the
/// interval (`tmin` finite and ≥ 0, `tmax` not NaN and ≥ `tmin`), then a
/// non-finite origin or direction, then a zero direction.
fn refusal(r: &Ray) -> Option<RayError> {
    let (tmin, tmax) = (r.tmin, r.tmax);
    let finite = |v: Vec3| v.to_array().iter().all(|x| x.is_finite());
    if tmin.is_nan() || tmin.is_infinite() || tmin < 0.0 || tmax.is_nan() || tmax < tmin {
        Some(RayError::BadInterval)
    } else if !finite(r.origin) || !finite(r.dir) {
        Some(RayError::NotFinite)
    } else if r.dir.to_array() == [0.0; 3] {
        Some(RayError::ZeroDirection)
    } else {
        None
    }
}

/// A ray whose direction is so short that its hit lies beyond f32::MAX in
/// its own units has no hit to report: every accel and the world answer a
/// miss, any hit included, where a slightly longer direction hits.
#[test]
fn a_hit_beyond_f32_max_is_no_hit() {
    let sphere = bake_mesh(&generate::icosphere(2), 4, 2);
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::load(
        &small_scene(dir.path(), r#"(mesh: "sphere")"#),
        &load_opts(),
        &mut |_| {},
    )
    .unwrap();
    let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    let origin = Vec3::new(0.01, 0.02, 5.0);
    // The sphere's near side is about 4 away: t about 4 / |d|.
    for (len, hits) in [
        (1e-37f32, true),
        (1e-38, false),
        (1e-40, false),
        (1e-45, false),
    ] {
        let ray = Ray::new(origin, Vec3::new(0.0, 0.0, -len));
        for accel in [Accel::LineSpace, Accel::Tree, Accel::Brute] {
            let t = Tracer::new(sphere.view(), accel);
            let hit = t.closest_hit(&ray).unwrap();
            assert_eq!(hit.is_some(), hits, "{accel:?} |d| {len:e}: {hit:?}");
            assert!(hit.is_none_or(|h| h.t.is_finite() && h.t > 1e37));
            assert_eq!(t.any_hit(&ray).unwrap(), hits, "{accel:?} |d| {len:e}");
        }
        let w = world
            .closest_hit(origin, ray.dir, 0.0, f32::INFINITY)
            .unwrap();
        assert_eq!(w.is_some(), hits, "world |d| {len:e}: {w:?}");
        let o = world.occluded(origin, ray.dir, 0.0, f32::INFINITY, Shadow::Exact);
        assert_eq!(o.unwrap(), hits, "world |d| {len:e}");
    }
}

/// Instances 10⁶ from the world's origin under scales of 10³–10⁵ with
/// shears up to 100 times the scale, and rays from beside them to 10⁷ away
/// (one in eight to 10⁹, beyond the scene's reach, where the world carries
/// rays in f64), most aimed within 30 of a corner: local mode (the top
/// level, then each line space) gives brute force's hits, closest and any.
/// The f32 carry into an instance's frame can move such a ray by more than
/// its box's rounding: without the top level's boxes padded for it
/// (`Placed::carry_box`) 3 of these rays lose a hit that an f64 test of the
/// carried ray confirms, and 4 without the f64 carry beyond reach. Where
/// the two differ, brute force's hit must be
/// its own triangle test's rounding (its origin lies 10⁶ root sizes away):
/// an f64 test of the ray as the world carries it (in f32 from within
/// reach, else in f64) misses that triangle or meets it within 10⁻⁶ of an
/// edge.
#[test]
fn far_sheared_instances_keep_the_hits_of_brute_force() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(5);
    let (mut rays, mut hits, mut differ) = (0, 0, 0);
    let mut failures = Vec::new();
    for case in 0..300 {
        let (path, corners) = far_sheared_scene(dir.path(), &mut rng);
        let scene = Scene::load(&path, &load_opts(), &mut |_| {}).unwrap();
        let local = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        let brute = World::new(&scene, Mode::Brute, TlasKind::Bvh, 0.0, None).unwrap();
        let boxes = local.tlas.instance_boxes();
        for _ in 0..300 {
            let (o, d) = far_ray(&mut rng, &boxes, &corners);
            rays += 1;
            let want = brute.closest_hit(o, d, 0.0, f32::INFINITY).unwrap();
            let got = local.closest_hit(o, d, 0.0, f32::INFINITY).unwrap();
            hits += u64::from(want.is_some());
            let same = match (got, want) {
                (None, None) => true,
                (Some(a), Some(b)) => (a.instance, a.prim) == (b.instance, b.prim) || a.t == b.t,
                _ => false,
            };
            let blocked = |w: &World| w.occluded(o, d, 0.0, f32::INFINITY, Shadow::Exact).unwrap();
            let (local_blocked, brute_blocked) = (blocked(&local), blocked(&brute));
            if same && local_blocked == brute_blocked {
                continue;
            }
            differ += 1;
            // Brute force's triangle, tested in f64 along the ray as the
            // world carries it: in f32 from within reach, else in f64.
            let supported = |b: &SceneHit| {
                let i = b.instance as usize;
                let p = &local.placed[i];
                let (lo, ld) = if o.abs().max_element() <= local.reach() {
                    (p.point(o).as_dvec3(), p.vector(d).as_dvec3())
                } else {
                    let m = p.to_world().inverse();
                    (
                        m.transform_point3(o.as_dvec3()),
                        m.transform_vector3(d.as_dvec3()),
                    )
                };
                let asset = &scene.assets[scene.instances[i].asset as usize].asset;
                let tri = &asset.view().triangles()[b.prim as usize];
                mt64(tri, lo, ld).filter(|&(_, u, v)| u > 1e-6 && v > 1e-6 && u + v < 1.0 - 1e-6)
            };
            let lost = want.and_then(|b| supported(&b)).is_some_and(|(t, _, _)| {
                got.is_none_or(|g| f64::from(g.t) > t * (1.0 + 1e-6)) || !local_blocked
            });
            if lost {
                failures.push(format!(
                    "scene {case}: o {o:?} d {d:?}: local {got:?}, brute force {want:?}"
                ));
            }
        }
    }
    eprintln!(
        "far sheared instances: {rays} rays, {hits} hit, {differ} answered unlike brute force, \
         {} of them with a hit an f64 test confirms",
        failures.len()
    );
    assert!(hits > rays / 5, "only {hits} of {rays} rays hit");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// An instance whose f32 carry is too coarse for `Placed::carry_box`'s
/// bound (a rotation, then a scale of 10⁷ : 10 : 1) has the whole f32 range
/// as its top-level box, so the top level always visits it; renders of a
/// scene holding it give brute force's hits and shadows pixel for pixel,
/// and an ordinary instance beside it keeps its own padded box.
#[test]
fn coarsely_carried_instances_are_always_visited() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("cube.obj"), generate::to_obj(&unit_cube())).unwrap();
    let c = std::f64::consts::FRAC_1_SQRT_2;
    let p = dir.path().join("coarse.ron");
    std::fs::write(
        &p,
        format!(
            r#"Scene(camera: (eye: (5e6, 0, 60), target: (5e6, 2, 0), width: 48, height: 48),
    lights: [Directional(direction: (0.3, -1, -0.2))],
    meshes: {{ "cube": (path: "cube.obj", n: 3, depth: 2) }},
    instances: [
        (mesh: "cube", transform: (matrix: (({a}, {b}, 0, 5), ({c}, {c}, 0, 1), (0, 0, 1, -2), (0, 0, 0, 1)))),
        (mesh: "cube", transform: (translation: (5e6, -30, 0), scale: 20)),
    ])"#,
            a = 1e7 * c,
            b = -1e7 * c,
            c = 10.0 * c,
        ),
    )
    .unwrap();
    let scene = Scene::load(&p, &load_opts(), &mut |_| {}).unwrap();
    let local = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    let brute = World::new(&scene, Mode::Brute, TlasKind::Bvh, 0.0, None).unwrap();
    let boxes = local.tlas.instance_boxes();
    assert_eq!(boxes[0].min, Vec3::splat(-f32::MAX), "{boxes:?}");
    assert_eq!(boxes[0].max, Vec3::splat(f32::MAX), "{boxes:?}");
    assert!(boxes[1].max.y < 0.0 && boxes[1].min.x > 4.9e6, "{boxes:?}");
    let a = linespace::render::render(&local, &scene.camera, Shadow::Exact).unwrap();
    let b = linespace::render::render(&brute, &scene.camera, Shadow::Exact).unwrap();
    let hit = a.hits.iter().filter(|h| h.is_some()).count();
    assert!(hit > 100, "only {hit} pixels hit");
    assert!(a.hits.iter().any(|h| h.is_some_and(|(i, _)| i == 0)));
    assert_eq!(a.hits, b.hits);
    assert_eq!(a.shadowed, b.shadowed);
}

#[test]
fn non_finite_rays_are_errors_never_panics() {
    let sphere = bake_mesh(&generate::icosphere(2), 4, 2);
    let far = bake_mesh(
        &scaled(&generate::icosphere(2), 1e3, Vec3::new(1e6, 2e6, -1e6)),
        3,
        2,
    );
    let solids: Vec<SolidShafts> = [&sphere, &far]
        .iter()
        .map(|a| SolidShafts::build(a.view()))
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::load(
        &small_scene(
            dir.path(),
            r#"(mesh: "sphere"), (mesh: "plane", transform: (translation: (0, -1, 0), scale: 4)),
               (mesh: "knot", transform: (translation: (1e4, 0, 0), scale: (-0.5, 2, 0.01)))"#,
        ),
        &load_opts(),
        &mut |_| {},
    )
    .unwrap();
    let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    world.prepare(Shadow::Solid { near: 1.0 });
    let brute_world = World::new(&scene, Mode::Brute, TlasKind::Bvh, 0.0, None).unwrap();
    let (rays, errors, disagree, overflow) = (
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
    );
    let shadows = [
        Shadow::Exact,
        Shadow::Shaft {
            level: 1,
            near: 0.5,
        },
        Shadow::Shaft {
            level: u32::MAX,
            near: f32::NAN,
        },
        Shadow::Shaft {
            level: 0,
            near: f32::NEG_INFINITY,
        },
        Shadow::Solid { near: 0.0 },
        Shadow::Solid { near: f32::NAN },
    ];
    check_property("non-finite rays", 10000, 0x3_0001, wild_ray(), |r| {
        rays.add(1);
        let want = r.check();
        prop_assert!(
            want.as_ref().err().cloned() == refusal(&r),
            "{r:?}: check says {want:?}, the ray's rules {:?}",
            refusal(&r)
        );
        if want.is_err() {
            errors.add(1);
        }
        for (asset, solid) in [&sphere, &far].into_iter().zip(&solids) {
            let v = asset.view();
            let brute = Tracer::new(v, Accel::Brute).closest_hit(&r);
            prop_assert!(
                brute.as_ref().err() == want.as_ref().err(),
                "{r:?}: {brute:?}"
            );
            for accel in [Accel::LineSpace, Accel::Tree] {
                let t = Tracer::new(v, accel).with_solid(solid);
                let got = t.closest_hit(&r);
                prop_assert!(
                    got.as_ref().err() == want.as_ref().err(),
                    "{accel:?} {r:?}: {got:?}"
                );
                let any = t.any_hit(&r);
                prop_assert!(
                    any.as_ref().err() == want.as_ref().err(),
                    "{accel:?} {r:?}: {any:?}"
                );
                for s in shadows {
                    let o = t.occluded(&r, s);
                    prop_assert!(
                        o.as_ref().err() == want.as_ref().err(),
                        "{accel:?} {s:?} {r:?}: {o:?}"
                    );
                }
                // A hit reports a finite `t` (one beyond f32::MAX, as a
                // tiny direction gives, is no hit).
                if let Ok(Some(h)) = got {
                    prop_assert!(h.t.is_finite(), "{accel:?} {r:?}: {h:?}");
                }
                // Finite rays, however extreme: the structure agrees with brute force.
                if let (Ok(a), Ok(b), Ok(any)) = (got, &brute, any) {
                    if !same_hit(a, *b) || any != b.is_some() {
                        disagree.add(1);
                        prop_assert!(false, "{accel:?} {r:?}: {a:?} any {any}, brute {b:?}");
                    }
                }
            }
        }
        // A valid world ray is answered in every world, however extreme
        // (far origins and tiny directions are carried over in f64), and the
        // instanced world agrees with brute force over the instances.
        if want.is_ok()
            && (r.origin.abs().max(r.dir.abs()).max_element() > 1e36
                || r.dir.abs().max_element() < 1e-36)
        {
            overflow.add(1);
        }
        let w = world.closest_hit(r.origin, r.dir, r.tmin, r.tmax);
        let wb = brute_world.closest_hit(r.origin, r.dir, r.tmin, r.tmax);
        prop_assert!(
            w.as_ref().err() == want.as_ref().err(),
            "world {r:?}: {w:?}"
        );
        prop_assert!(
            wb.as_ref().err() == want.as_ref().err(),
            "brute world {r:?}: {wb:?}"
        );
        if let (Ok(a), Ok(b)) = (&w, &wb) {
            prop_assert!(a.is_none_or(|h| h.t.is_finite()), "world {r:?}: {a:?}");
            prop_assert!(
                a.map(|h| (h.instance, h.prim)) == b.map(|h| (h.instance, h.prim)),
                "world {r:?}: {a:?} vs brute {b:?}"
            );
        }
        for s in shadows {
            let o = world.occluded(r.origin, r.dir, r.tmin, r.tmax, s);
            prop_assert!(
                o.as_ref().err() == want.as_ref().err(),
                "world {s:?} {r:?}: {o:?}"
            );
        }
        Ok(())
    });
    eprintln!(
        "non-finite rays: {} rays (x2 assets, 3 accels, 6 shadow modes, 2 worlds), {} refused, \
         {} finite rays disagreeing with brute force, {} valid world rays beyond 1e36 \
         or with directions below 1e-36 (answered, checked against brute force)",
        rays.get(),
        errors.get(),
        disagree.get(),
        overflow.get()
    );
}

/// Vertex values that must be dropped (not finite) or survive (finite).
///
/// `f32::MAX` is left out: a finite vertex that far makes the bake write a
/// file that does not open (see `bug_vertex_near_f32_max_bakes_unopenable_file`).
fn wild_vertex_value() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => prop::sample::select(vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY]),
        1 => prop::sample::select(vec![1e38, -1e38]),
        4 => prop::sample::select(vec![-1e30, 1e20, 1e-38, 1e-45, 0.0, -0.0]),
    ]
}

#[derive(Debug, Clone)]
struct MeshCase {
    torus: bool,
    /// (vertex, coordinate, value)
    edits: Vec<(usize, usize, f32)>,
    /// Triangles given an out-of-range index.
    bad_index: Vec<usize>,
    n: u32,
    depth: u32,
}

#[test]
fn non_finite_vertices_are_dropped_and_counted() {
    let strategy = (
        any::<bool>(),
        proptest::collection::vec((0usize..1000, 0usize..3, wild_vertex_value()), 0..12),
        proptest::collection::vec(0usize..1000, 0..3),
        2u32..=6,
        1u32..=3,
    )
        .prop_map(|(torus, edits, bad_index, n, depth)| MeshCase {
            torus,
            edits,
            bad_index,
            n,
            depth,
        });
    let (cases, baked, refused, dropped) = (
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
    );
    check_property("non-finite vertices", 160, 0x3_0002, strategy, |c| {
        cases.add(1);
        let mut m = if c.torus {
            generate::torus(1.0, 0.3, 12, 8)
        } else {
            generate::icosphere(1)
        };
        for &(i, k, x) in &c.edits {
            let nv = m.positions.len();
            m.positions[i % nv][k] = x;
        }
        for &t in &c.bad_index {
            let nt = m.triangles.len();
            m.triangles[t % nt][t % 3] = u32::MAX - t as u32;
        }
        // The expected counts, from the definition.
        let (mut nonfinite, mut degenerate) = (0, 0);
        for t in &m.triangles {
            let v: Option<Vec<Vec3>> = t
                .iter()
                .map(|&i| m.positions.get(i as usize).map(|p| Vec3::from(*p)))
                .collect();
            match v {
                Some(v) if v.iter().all(|p| p.is_finite()) => {
                    if !triangle_is_valid([v[0], v[1], v[2]]) {
                        degenerate += 1;
                    }
                }
                _ => nonfinite += 1,
            }
        }
        let kept = m.triangles.len() - nonfinite - degenerate;
        match bake::bake(
            &m,
            Params {
                n: c.n,
                depth: c.depth,
            },
            [0; 16],
            &mut |_| {},
        ) {
            Ok((bytes, report)) => {
                baked.add(1);
                dropped.add(report.dropped_nonfinite as u64);
                prop_assert_eq!(report.dropped_nonfinite, nonfinite);
                prop_assert_eq!(report.dropped_degenerate, degenerate);
                prop_assert_eq!(report.kept_triangles, kept);
                // What the baker wrote must open, verify and trace.
                let asset = Asset::from_bytes(&bytes);
                prop_assert!(asset.is_ok(), "baked file does not open: {:?}", asset.err());
                let asset = asset.unwrap();
                let ok = linespace::verify::verify(&asset);
                prop_assert!(ok.is_ok(), "baked file does not verify: {:?}", ok);
                let v = asset.view();
                let (ls, brute) = (
                    Tracer::new(v, Accel::LineSpace),
                    Tracer::new(v, Accel::Brute),
                );
                let mut rng = Rng(7);
                for _ in 0..32 {
                    let r = Ray::new(rng.unit() * 3.0, rng.unit());
                    let (a, b) = (ls.closest_hit(&r).unwrap(), brute.closest_hit(&r).unwrap());
                    prop_assert!(same_hit(a, b), "{r:?}: {a:?} vs brute {b:?}");
                }
            }
            Err(BakeError::NoTriangles { source_triangles }) => {
                refused.add(1);
                prop_assert_eq!(kept, 0);
                prop_assert_eq!(source_triangles, m.triangles.len());
            }
            Err(e @ BakeError::TooMuchMemory { .. }) => {
                // A clear refusal; only huge finite coordinates make the
                // estimate explode.
                refused.add(1);
                prop_assert!(m.positions.iter().flatten().any(|x| x.abs() > 1e29), "{e}");
            }
            Err(e @ BakeError::TooWide { .. }) => {
                // Huge finite coordinates widen the mesh beyond the limit.
                refused.add(1);
                prop_assert!(
                    m.positions
                        .iter()
                        .flatten()
                        .any(|x| x.abs() as f64 > bake::MAX_EXTENT / 2.0),
                    "{e}"
                );
            }
            Err(e) => prop_assert!(false, "unexpected bake error: {e}"),
        }
        Ok(())
    });
    eprintln!(
        "non-finite vertices: {} meshes, {} baked ({} triangles dropped as non-finite), {} refused",
        cases.get(),
        baked.get(),
        dropped.get(),
        refused.get()
    );
}

/// Where a bad value in a scene file must be caught: by `SceneDesc::parse`,
/// or (transforms, per `format-spec/scene-ron.md`) by `Scene::load`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    Parse,
    Load,
}

#[test]
fn non_finite_and_singular_scene_values_are_errors() {
    let plane = format!("{ROOT}/scenes/meshes/plane.obj");
    // Every field, as a template: `@` is where the bad number goes.
    let scene = |camera: &str, top: &str, light: &str, material: &str, inst: &str| {
        format!(
            r#"Scene(
    camera: ({camera}),
    {top}
    lights: [{light}],
    materials: {{ "m": (color: {material}) }},
    meshes: {{ "p": (path: {plane:?}, n: 2, depth: 1) }},
    instances: [(mesh: "p", material: "m", {inst})],
)"#
        )
    };
    let cam = "eye: (0, 1, 5), target: (0, 0, 0)";
    let light = "Point(position: (1, 2, 3))";
    let col = "(0.5, 0.5, 0.5)";
    let mut cases: Vec<(String, Stage)> = Vec::new();
    let p = Stage::Parse;
    let l = Stage::Load;
    for c in [
        "eye: (@, 1, 5), target: (0, 0, 0)",
        "eye: (0, 1, 5), target: (0, @, 0)",
        "eye: (0, 1, 5), target: (0, 0, 0), up: (0, 1, @)",
        "eye: (0, 1, 5), target: (0, 0, 0), fov: @",
    ] {
        cases.push((scene(c, "", light, col, ""), p));
    }
    for t in ["background: (@, 0, 0),", "ambient: @,"] {
        cases.push((scene(cam, t, light, col, ""), p));
    }
    for li in [
        "Point(position: (1, @, 3))",
        "Point(position: (1, 2, 3), color: (1, @, 1))",
        "Point(position: (1, 2, 3), intensity: @)",
        "Point(position: (1, 2, 3), range: @)",
        "Directional(direction: (0, @, -1))",
        "Directional(direction: (0, -1, 0), color: (@, 1, 1))",
        "Directional(direction: (0, -1, 0), intensity: @)",
    ] {
        cases.push((scene(cam, "", li, col, ""), p));
    }
    cases.push((scene(cam, "", light, "(0.5, @, 0.5)", ""), p));
    for i in [
        "transform: (translation: (0, @, 0))",
        "transform: (scale: @)",
        "transform: (scale: (1, @, 1))",
        "transform: (rotation: Quat((0, @, 0, 1)))",
        "transform: (rotation: Euler((0, 0, @)))",
        "transform: (rotation: AxisAngle(axis: (0, @, 1), degrees: 30))",
        "transform: (rotation: AxisAngle(axis: (0, 1, 0), degrees: @))",
        "transform: (matrix: ((1, 0, 0, 0), (0, 1, @, 0), (0, 0, 1, 0), (0, 0, 0, 1)))",
        "transform: (matrix: ((1, 0, 0, @), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1)))",
        "animation: Velocity(linear: (@, 0, 0))",
        "animation: Velocity(axis: (0, @, 0), degrees: 10)",
        "animation: Velocity(degrees: @)",
        "animation: Keyframes([(frame: @, translation: (0, 0, 0))])",
        "animation: Keyframes([(frame: 0, translation: (0, @, 0))])",
        "animation: Keyframes([(frame: 0, scale: @)])",
        "animation: Keyframes([(frame: 0, rotation: Euler((@, 0, 0)))])",
    ] {
        cases.push((scene(cam, "", light, col, i), l));
    }
    let mut texts = Vec::new();
    for (template, stage) in &cases {
        for bad in ["NaN", "inf", "-inf", "1e39", "-1e39", "1e309"] {
            // 1e39 overflows f32 (inf) but is a finite f64; 1e309 overflows both.
            let f64_field = *stage == Stage::Load;
            if f64_field && bad.trim_start_matches('-') == "1e39" {
                continue;
            }
            texts.push((template.replace('@', bad), *stage));
        }
    }
    // Singular (or numerically singular) transforms, and animations that
    // reach one: errors when the scene loads, or where a frame is placed.
    for i in [
        "transform: (scale: 0)",
        "transform: (scale: (1, 0, 1))",
        "transform: (scale: 1e-300)",
        "transform: (scale: (1e200, 1e200, 1e-200))",
        "transform: (matrix: ((1, 0, 0, 0), (0, 1, 0, 0), (1, 1, 0, 0), (0, 0, 0, 1)))",
        "transform: (matrix: ((0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 1)))",
        "transform: (matrix: ((1, 2, 3, 0), (2, 4, 6, 0), (0, 0, 1, 0), (0, 0, 0, 1)))",
        "transform: (rotation: AxisAngle(axis: (0, 0, 0), degrees: 30))",
        "transform: (rotation: Quat((0, 0, 0, 0)))",
        "animation: Velocity(axis: (0, 0, 0), degrees: 10)",
        "animation: Keyframes([(frame: 0, scale: 0)])",
        "animation: Keyframes([(frame: 0, scale: 1), (frame: 1, scale: -1)])",
        "animation: Keyframes([(frame: 0, scale: (1, 1, 1)), (frame: 1, scale: (1, -1, 1))])",
    ] {
        texts.push((scene(cam, "", light, col, i), l));
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.ron");
    let good = scene(cam, "", light, col, "");
    std::fs::write(&path, &good).unwrap();
    Scene::load(&path, &load_opts(), &mut |_| {}).expect("the unaltered scene loads");
    let (mut at_parse, mut at_load, mut at_place) = (0, 0, 0);
    let mut failures = Vec::new();
    for (text, stage) in &texts {
        let parsed = catch_unwind(|| SceneDesc::parse(text, &path).is_err());
        match parsed {
            Err(_) => failures.push(format!("parse panicked:\n{text}")),
            Ok(true) => at_parse += 1,
            Ok(false) if *stage == Stage::Parse => {
                failures.push(format!("parsed, expected a parse error:\n{text}"))
            }
            Ok(false) => {
                std::fs::write(&path, text).unwrap();
                let loaded = catch_unwind(|| Scene::load(&path, &load_opts(), &mut |_| {}));
                match loaded {
                    Err(_) => failures.push(format!("load panicked:\n{text}")),
                    Ok(Err(_)) => at_load += 1,
                    Ok(Ok(s)) => {
                        // Animations: the frame that is singular must fail to place.
                        let placed = [0.0, 0.5, 1.0]
                            .iter()
                            .any(|&f| World::new(&s, Mode::Local, TlasKind::Bvh, f, None).is_err());
                        if placed {
                            at_place += 1;
                        } else {
                            failures.push(format!("accepted:\n{text}"));
                        }
                    }
                }
            }
        }
    }
    eprintln!(
        "bad scene values: {} scene files, {at_parse} refused by SceneDesc::parse, {at_load} by Scene::load, \
         {at_place} when a frame is placed, {} accepted or panicked",
        texts.len(),
        failures.len()
    );
    assert!(
        failures.is_empty(),
        "{} bad scene files were not refused:\n{}",
        failures.len(),
        failures[..failures.len().min(8)].join("\n---\n")
    );
}

// ---------------------------------------------------------------------------
// Bugs found by this suite, kept as failing tests until fixed

/// Found by `non_finite_vertices_are_dropped_and_counted` (proptest seed
/// 0x3_0002, minimal case: torus(1, 0.3, 12, 8), vertex 93 y = f32::MAX,
/// n = 2, depth = 1): the root cube's side rounded to +inf and the bake wrote
/// a file `Asset::from_bytes` refused. Now such meshes are refused by the
/// bake with their extent ([`bake::MAX_EXTENT`]).
#[test]
fn vertex_near_f32_max_is_refused_by_the_bake() {
    let mut m = generate::torus(1.0, 0.3, 12, 8);
    m.positions[93][1] = f32::MAX;
    let err = bake::bake(&m, Params { n: 2, depth: 1 }, [0; 16], &mut |_| {})
        .expect_err("a mesh spanning 3.4e38 must be refused");
    assert!(err.to_string().contains("the mesh spans 3.4"), "{err}");
}

/// Found by `non_finite_rays_are_errors_never_panics` (proptest seed
/// 0x3_0001; minimal rays: origin (0, 0, f32::MAX), dir (0, 0.597, 0), and
/// origin 0, dir (0, 0, 1e-45), both in Mode::Brute). `World::closest_hit` and
/// `occluded` accept the ray (finite, non-zero direction), carry it into each
/// instance's frame in f32, where a scale below 1 makes the origin overflow
/// to infinity or a scale above 1 makes a tiny direction underflow to zero,
/// and passed on the tracer's `Err(NotFinite)` / `Err(ZeroDirection)`: a valid
/// ray was answered with an error. Such rays are now carried over in f64.
#[test]
fn finite_world_rays_overflowing_in_an_instance_frame_are_answered() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::load(
        &small_scene(
            dir.path(),
            r#"(mesh: "knot", transform: (translation: (1e4, 0, 0), scale: (1, 1, 0.01))),
               (mesh: "plane", transform: (scale: 4))"#,
        ),
        &load_opts(),
        &mut |_| {},
    )
    .unwrap();
    let rays = [
        (Vec3::new(1e4, 0.0, f32::MAX), Vec3::new(0.0, 0.0, -1.0)),
        (Vec3::new(0.0, 5.0, 0.0), Vec3::new(0.0, -1e-45, 0.0)),
    ];
    let mut failures = Vec::new();
    let mut answers = Vec::new();
    for mode in [Mode::Local, Mode::Brute] {
        let world = World::new(&scene, mode, TlasKind::Bvh, 0.0, None).unwrap();
        for (origin, dir) in rays {
            let hit = world.closest_hit(origin, dir, 0.0, f32::INFINITY);
            let occ = world.occluded(origin, dir, 0.0, f32::INFINITY, Shadow::Exact);
            match (&hit, &occ) {
                (Ok(h), Ok(o)) => {
                    assert_eq!(
                        h.is_some(),
                        *o,
                        "{mode:?} {origin:?} {dir:?}: {h:?} vs occluded {o}"
                    );
                    answers.push(h.map(|h| (h.instance, h.prim)));
                }
                _ => failures.push(format!(
                    "{mode:?} {origin:?} {dir:?}: closest {hit:?}, occluded {occ:?}"
                )),
            }
        }
    }
    assert!(
        failures.is_empty(),
        "valid rays were refused: {failures:#?}"
    );
    // Local and brute force agree; the second ray's hit lies at t = 5e45,
    // beyond f32, so it is a miss in both.
    assert_eq!(answers[..2], answers[2..]);
    assert_eq!(answers[1], None);
}

/// Found by `non_finite_vertices_are_dropped_and_counted` (proptest seed
/// 0x3_0002: torus(1, 0.3, 12, 8) with vertex 0 x = -1e38 and vertex 93
/// y = 1e38, n = 2, depth = 2): the file opened and verified, but traversal
/// missed hits brute force found. Such meshes are now refused; a mesh just
/// inside the limit bakes and traces exactly.
#[test]
fn vertices_beyond_the_extent_limit_are_refused_and_inside_it_traced_exactly() {
    let mut m = generate::torus(1.0, 0.3, 12, 8);
    m.positions[0][0] = -1e38;
    m.positions[93][1] = 1e38;
    let err = bake::bake(&m, Params { n: 2, depth: 2 }, [0; 16], &mut |_| {})
        .expect_err("a mesh spanning 2e38 must be refused");
    assert!(err.to_string().contains("the mesh spans"), "{err}");
    // Two far vertices just inside the limit: the small triangles near the
    // origin must still be found exactly.
    let mut m = generate::torus(1.0, 0.3, 12, 8);
    let far = (bake::MAX_EXTENT * 0.45) as f32;
    m.positions[0][0] = -far;
    m.positions[93][1] = far;
    let asset = bake_mesh(&m, 2, 2);
    let v = asset.view();
    let off = Vec3::from(v.header().frame_offset.map(|x| x as f32));
    let mut rng = Rng(0x3_0002);
    let mut compared = 0;
    for _ in 0..2000 {
        let o = Vec3::new(
            rng.range(-3.0, 3.0),
            rng.range(-3.0, 3.0),
            rng.range(-3.0, 3.0),
        ) - off;
        let r = Ray::new(o, rng.unit());
        let want = Tracer::new(v, Accel::Brute).closest_hit(&r).unwrap();
        for a in [Accel::LineSpace, Accel::Tree] {
            let got = Tracer::new(v, a).closest_hit(&r).unwrap();
            assert!(
                same_hit(got, want),
                "{a:?} {r:?}: {got:?}, brute force {want:?}"
            );
        }
        compared += want.is_some() as usize;
    }
    assert!(compared > 100, "{compared} hits compared");
}

// ---------------------------------------------------------------------------
// 4. Shadow rays never hit the triangle they leave

/// A random affine map: rotation, per-axis scales 1e-3..1e3 with random
/// mirrors and up to 10x anisotropy, sometimes a shear, and a translation
/// near the origin or up to 1e4 away.
fn random_affine(rng: &mut Rng) -> DAffine3 {
    let mag = 10f64.powf(rng.range(-3.0, 3.0) as f64);
    let scale = DVec3::from_array(std::array::from_fn(|_| {
        let sign = if rng.below(3) == 0 { -1.0 } else { 1.0 };
        sign * mag * 10f64.powf(rng.range(-0.5, 0.5) as f64)
    }));
    let axis = rng.unit().as_dvec3();
    let rot = DQuat::from_axis_angle(axis, rng.range(0.0, 6.3) as f64);
    let shear = if rng.below(3) == 0 {
        DMat3::from_cols(
            DVec3::X,
            DVec3::new(rng.range(-1.0, 1.0) as f64, 1.0, 0.0),
            DVec3::Z,
        )
    } else {
        DMat3::IDENTITY
    };
    let far = rng.below(2) == 0;
    let t = rng.unit().as_dvec3()
        * if far {
            10f64.powf(rng.range(3.0, 4.0) as f64)
        } else {
            5.0 * mag
        };
    DAffine3::from_scale_rotation_translation(scale, rot, t) * DAffine3::from_mat3(shear)
}

/// RON for a transform matrix: rows, last one `(0, 0, 0, 1)`; `{:?}` writes
/// the shortest decimal that reads back to the same f64.
fn ron_matrix(m: &DAffine3) -> String {
    let c = m.matrix3;
    let t = m.translation;
    let row = |i: usize| {
        format!(
            "({:?}, {:?}, {:?}, {:?})",
            c.x_axis[i], c.y_axis[i], c.z_axis[i], t[i]
        )
    };
    format!("matrix: ({}, {}, {}, (0, 0, 0, 1))", row(0), row(1), row(2))
}

#[test]
fn shadow_rays_from_spawn_points_never_self_intersect() {
    let (tried, self_hits, primaries, scenes) = (
        Count::default(),
        Count::default(),
        Count::default(),
        Count::default(),
    );
    let dir = tempfile::tempdir().unwrap();
    let file_lock = Mutex::new(());
    check_property(
        "spawn",
        64,
        0x4_0001,
        (any::<u64>(), 2usize..=6),
        |(seed, count)| {
            let mut rng = Rng(seed);
            let names = ["knot", "sphere", "plane"];
            let mut text = String::new();
            for _ in 0..count {
                let m = random_affine(&mut rng);
                text += &format!(
                    "(mesh: {:?}, transform: ({})),\n",
                    names[rng.below(3)],
                    ron_matrix(&m)
                );
            }
            let scene = {
                let _g = file_lock.lock().unwrap();
                Scene::load(&small_scene(dir.path(), &text), &load_opts(), &mut |_| {})
            };
            let scene = match scene {
                Ok(s) => s,
                // A random map may be too singular for the scene's check.
                Err(e) if format!("{e:#}").contains("singular") => return Ok(()),
                Err(e) => return Err(TestCaseError::fail(format!("{e:#}\n{text}"))),
            };
            scenes.add(1);
            let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
            let mut failures = Vec::new();
            let boxes = world.tlas.instance_boxes();
            for (k, inst) in scene.instances.iter().enumerate() {
                let tris = scene.assets[inst.asset as usize].asset.view().triangles();
                let size = (boxes[k].max - boxes[k].min).max_element();
                for _ in 0..24 {
                    let t = &tris[rng.below(tris.len())];
                    let (mut a, mut b) = (rng.f32(), rng.f32());
                    if a + b > 1.0 {
                        (a, b) = (1.0 - a, 1.0 - b);
                    }
                    let corner = |i: usize| Vec3::new(t[3 * i], t[3 * i + 1], t[3 * i + 2]);
                    let local =
                        corner(0) + (corner(1) - corner(0)) * a + (corner(2) - corner(0)) * b;
                    let m = world.to_world(k);
                    let target = m.transform_point3(local.as_dvec3()).as_vec3();
                    let o = target + rng.unit() * size * 10f32.powf(rng.range(0.0, 1.5));
                    let d = target - o;
                    let Ok(Some(hit)) = world.closest_hit(o, d, 0.0, f32::INFINITY) else {
                        continue;
                    };
                    primaries.add(1);
                    let s = world.surface(&hit, d);
                    let from = s.spawn();
                    // Moved by its error bound: 1.5e-5 of the scale at most
                    // measured, about 130 f32 ulps; a bound grown more than
                    // 13-fold would let light through thin walls.
                    let off = (from - s.point).length() / (s.point.abs().max_element() + size);
                    if off > 2e-4 {
                        failures.push(format!("spawn {from:?} is {off} of the scale off {s:?}"));
                    }
                    for j in 0..10 {
                        let mut w = rng.unit();
                        if j >= 6 {
                            // Grazing: nearly in the tangent plane.
                            let tangent = s.normal.cross(w).normalize_or_zero();
                            w = tangent + s.normal * [1e-1, 1e-3, 1e-5, 1e-7][j - 6];
                        }
                        if w.dot(s.normal) <= 0.0 {
                            w -= 2.0 * w.dot(s.normal) * s.normal;
                        }
                        // Towards a point at a random distance (a point light), or
                        // a direction (a directional light).
                        let (dir, tmax) = if j % 2 == 0 {
                            (w * size * 10f32.powf(rng.range(-2.0, 1.0)), 1.0)
                        } else {
                            (w, f32::INFINITY)
                        };
                        tried.add(1);
                        match world.closest_hit(from, dir, 0.0, tmax) {
                            Ok(Some(h)) if (h.instance, h.prim) == (hit.instance, hit.prim) => {
                                self_hits.add(1);
                                failures.push(format!(
                                "instance {} prim {}: spawn {from:?} (surface {s:?}) dir {dir:?} \
                                 hit again at t {}",
                                hit.instance, hit.prim, h.t
                            ));
                            }
                            Ok(_) => {}
                            Err(e) => failures.push(format!("{e}: {from:?} {dir:?}")),
                        }
                    }
                }
            }
            prop_assert!(
                failures.is_empty(),
                "{} self-intersections, e.g.\n{}\nscene instances:\n{text}",
                failures.len(),
                failures[..failures.len().min(4)].join("\n")
            );
            Ok(())
        },
    );
    eprintln!(
        "spawn: {} scenes, {} primary hits, {} shadow rays tried, {} self-intersections",
        scenes.get(),
        primaries.get(),
        tried.get(),
        self_hits.get()
    );
    assert!(
        scenes.get() >= 48 && primaries.get() >= 4000 && tried.get() >= 40_000,
        "too few scenes or rays ran"
    );
}

// ---------------------------------------------------------------------------
// 5. Bounded fuzzing of the parsers

fn interesting_u32(rng: &mut Rng) -> u32 {
    [
        0,
        1,
        2,
        3,
        7,
        8,
        16,
        17,
        255,
        256,
        0x7fff_ffff,
        0x8000_0000,
        u32::MAX,
        u32::MAX - 1,
        rng.next_u64() as u32,
        rng.below(1 << 16) as u32,
    ][rng.below(16)]
}

fn interesting_u64(rng: &mut Rng, len: usize) -> u64 {
    [
        0,
        1,
        HEADER_SIZE as u64,
        len as u64,
        len as u64 + 1,
        len as u64 - 1,
        len as u64 * 2,
        u32::MAX as u64,
        i64::MAX as u64,
        u64::MAX,
        u64::MAX - HEADER_SIZE as u64 + 1,
        rng.next_u64(),
        rng.below(len) as u64,
    ][rng.below(13)]
}

fn interesting_f32(rng: &mut Rng) -> f32 {
    [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
        -1.0,
        1e-38,
        1e-45,
        1e38,
        f32::MAX,
        rng.range(-10.0, 10.0),
    ][rng.below(11)]
}

fn put<const N: usize>(b: &mut [u8], at: usize, bytes: [u8; N]) {
    if at + N <= b.len() {
        b[at..at + N].copy_from_slice(&bytes);
    }
}

/// Byte-level damage of an `.lsb`: flips, overwrites, truncations, splices,
/// header fields and section offsets set to edge values, rkyv length fields
/// made huge; then, often, the checksums (and section table) recomputed so
/// the damage reaches the structural checks behind them.
fn mutate_lsb(rng: &mut Rng, base: &[u8], other: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(3) {
        if b.is_empty() {
            break;
        }
        let len = b.len();
        match rng.below(11) {
            0 => b[rng.below(len)] ^= 1 << rng.below(8),
            1 => b[rng.below(len)] = rng.next_u64() as u8,
            2 => b.truncate(rng.below(len + 1)),
            3 => {
                let src = if rng.below(2) == 0 { other } else { base };
                let n = (1 + rng.below(256)).min(src.len());
                let from = rng.below(src.len() - n + 1);
                let to = rng.below(len);
                let end = (to + n).min(len);
                b[to..end].copy_from_slice(&src[from..from + end - to]);
            }
            4 => {
                let at = rng.below(len);
                if rng.below(2) == 0 {
                    let n = (1 + rng.below(64)).min(len - at);
                    b.drain(at..at + n);
                } else {
                    let junk: Vec<u8> = (0..1 + rng.below(64))
                        .map(|_| rng.next_u64() as u8)
                        .collect();
                    b.splice(at..at, junk);
                }
            }
            // u32 header fields: header_size, flags, n, depth, the four counts.
            5 => {
                let at = [16, 20, 24, 28, 112, 116, 120, 124][rng.below(8)];
                let v = interesting_u32(rng);
                put(&mut b, at, v.to_le_bytes());
            }
            // f32 header fields: root box and bounds.
            6 => {
                let at = 32 + 4 * rng.below(10);
                let v = interesting_f32(rng);
                put(&mut b, at, v.to_le_bytes());
            }
            // u64 fields: archive offset and length, section offsets and lengths.
            7 => {
                let at = [128, 136]
                    .into_iter()
                    .chain((152..248).step_by(8))
                    .nth(rng.below(14))
                    .unwrap();
                let v = interesting_u64(rng, len);
                put(&mut b, at, v.to_le_bytes());
            }
            // rkyv's root object is at the archive's end: (offset, len) per Vec.
            8 => {
                let at = len.saturating_sub(4 * (1 + rng.below(14))) & !3;
                let v = interesting_u32(rng);
                put(&mut b, at, v.to_le_bytes());
            }
            _ => {
                let at = (HEADER_SIZE + rng.below(len.saturating_sub(HEADER_SIZE).max(1))) & !3;
                let v = interesting_u32(rng);
                put(&mut b, at, v.to_le_bytes());
            }
        }
    }
    if b.len() >= HEADER_SIZE {
        let fix = rng.below(4);
        if fix == 3 {
            fix_sections(&mut b);
        }
        if fix >= 2 {
            let h = xxhash_rust::xxh3::xxh3_64(&b[HEADER_SIZE..]);
            put(&mut b, 144, h.to_le_bytes());
        }
        if fix >= 1 {
            let h = xxhash_rust::xxh3::xxh3_64(&b[..HEADER_SIZE - 8]);
            put(&mut b, HEADER_SIZE - 8, h.to_le_bytes());
        }
    }
    b
}

/// Rewrites the header's section table and counts from the archive, where
/// rkyv accepts it, so that the index checks see the damage.
fn fix_sections(b: &mut [u8]) {
    let mut v = rkyv::util::AlignedVec::<16>::new();
    v.extend_from_slice(&b[HEADER_SIZE..]);
    let Ok(d) = rkyv::access::<format::ArchivedAssetData, rkyv::rancor::Error>(&v) else {
        return;
    };
    let base = v.as_ptr() as usize - HEADER_SIZE;
    fn sec<T>(s: &[T], base: usize) -> format::Section {
        format::Section {
            offset: (s.as_ptr() as usize - base) as u64,
            len: std::mem::size_of_val(s) as u64,
        }
    }
    let mut h: Header = bytemuck::pod_read_unaligned(&b[..HEADER_SIZE]);
    h.sections = [
        sec(d.children.as_slice(), base),
        sec(d.occupancy.as_slice(), base),
        sec(d.shafts.as_slice(), base),
        sec(d.leaf_offsets.as_slice(), base),
        sec(d.leaf_tris.as_slice(), base),
        sec(d.triangles.as_slice(), base),
    ];
    h.triangle_count = d.triangles.len() as u32;
    h.inner_nodes = d.children.len() as u32;
    h.leaves = d.leaf_offsets.len().saturating_sub(1) as u32;
    h.leaf_refs = d.leaf_tris.len() as u32;
    b[..HEADER_SIZE].copy_from_slice(bytemuck::bytes_of(&h));
}

/// Damage that keeps the file well formed: the archived arrays and header
/// values themselves, written back with `write_bytes`.
fn mutate_asset_data(rng: &mut Rng, asset: &Asset) -> Vec<u8> {
    let mut d = asset.to_data();
    let mut h = *asset.header();
    for _ in 0..1 + rng.below(3) {
        match rng.below(8) {
            0 => {
                for _ in 0..1 + rng.below(32) {
                    let i = rng.below(d.shafts.len());
                    d.shafts[i] ^= 1 << rng.below(32);
                }
            }
            1 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(d.triangles.len());
                    d.triangles[i][rng.below(9)] = interesting_f32(rng);
                }
            }
            2 => {
                let i = rng.below(d.leaf_tris.len());
                d.leaf_tris[i] = rng.below(d.triangles.len() + 2) as u32;
            }
            3 => {
                let i = rng.below(d.leaf_offsets.len());
                d.leaf_offsets[i] = d.leaf_offsets[i].wrapping_add([1, u32::MAX][rng.below(2)]);
            }
            4 => {
                let i = rng.below(d.children.len());
                d.children[i] = interesting_u32(rng);
            }
            5 => {
                let i = rng.below(d.occupancy.len());
                d.occupancy[i].bits ^= 1 << rng.below(32);
            }
            6 => match rng.below(4) {
                0 => h.root_size = [1e-38, 1e38, 1e-3, 1e3, f32::MAX][rng.below(5)],
                1 => h.root_min[rng.below(3)] = [1e38, -1e38, 1e6, -0.5][rng.below(4)],
                2 => h.frame_offset[rng.below(3)] = [1e300, -1e30, 1e7][rng.below(3)],
                _ => h.bounds_max[rng.below(3)] = [1e38, -1e38, 0.0][rng.below(3)],
            },
            _ => {
                h.n = 2 + rng.below(15) as u32;
                h.depth = 1 + rng.below(8) as u32;
            }
        }
    }
    format::write_bytes(h, &d).expect("write_bytes")
}

/// What a file that opened must survive: deep verification, a deserialise
/// round trip, rays of every kind and, sometimes, solid shafts.
fn exercise(asset: &Asset, rng: &mut Rng) {
    // A file that passes every check answers like brute force over its own
    // triangles; any other may answer anything, but must not panic.
    let verified = linespace::verify::verify(asset).is_ok();
    let _ = format::write_bytes(*asset.header(), &asset.to_data());
    let v = asset.view();
    let h = v.header();
    let c = Vec3::from(h.root_min) + Vec3::splat(h.root_size * 0.5);
    let tracers = [Accel::LineSpace, Accel::Tree, Accel::Brute].map(|a| Tracer::new(v, a));
    for _ in 0..12 {
        let o = c + rng.unit() * h.root_size * rng.range(0.0, 2.0);
        let r = Ray::new(o, rng.unit());
        if verified {
            let want = tracers[2].closest_hit(&r).unwrap();
            for t in &tracers[..2] {
                assert_like_brute(t, &r, want, "a verified file");
            }
        }
        for t in &tracers {
            let _ = t.closest_hit(&r);
            let _ = t.any_hit(&r);
            let _ = t.occluded(
                &r,
                Shadow::Shaft {
                    level: 1,
                    near: 0.0,
                },
            );
        }
    }
    if rng.below(16) == 0 && h.n <= 4 {
        let solid = SolidShafts::build(v);
        let t = Tracer::new(v, Accel::LineSpace).with_solid(&solid);
        let _ = t.occluded(
            &Ray::new(c + Vec3::splat(h.root_size), -Vec3::ONE),
            Shadow::Solid { near: 0.0 },
        );
    }
}

#[test]
fn fuzz_lsb_loader() {
    let golden = std::fs::read(format!("{ROOT}/tests/data/golden-v1.lsb")).unwrap();
    let fresh = bake_bytes(&generate::torus(1.0, 0.4, 16, 8), 3, 2);
    let mut total = 0;
    for (name, base, other, seed) in [
        ("golden-v1.lsb", &golden, &fresh, 0x5_0000_0000u64),
        ("fresh bake", &fresh, &golden, 0x5_1000_0000),
    ] {
        let (n, _) = fuzz(&format!("lsb bytes ({name})"), 2500, seed, |rng| {
            let b = mutate_lsb(rng, base, other);
            match Asset::from_bytes(&b) {
                Ok(a) => {
                    exercise(&a, rng);
                    true
                }
                Err(e) => {
                    let _ = e.to_string();
                    false
                }
            }
        });
        total += n;
    }
    let assets = [
        Asset::from_bytes(&golden).unwrap(),
        Asset::from_bytes(&fresh).unwrap(),
    ];
    let (n, _) = fuzz("lsb arrays and header values", 1500, 0x5_2000_0000, |rng| {
        let which = rng.below(2);
        let b = mutate_asset_data(rng, &assets[which]);
        match Asset::from_bytes(&b) {
            Ok(a) => {
                exercise(&a, rng);
                true
            }
            Err(_) => false,
        }
    });
    total += n;
    eprintln!("lsb loader: {total} inputs fuzzed in all");
}

/// Number-like replacements RON may or may not accept.
const WILD_NUMBERS: &[&str] = &[
    "NaN",
    "inf",
    "-inf",
    "1e39",
    "-1e39",
    "1e309",
    "-0",
    "0",
    "-1",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999999",
    "1e-45",
    "0x10",
    "1_000",
    "+5",
    ".5",
    "5.",
    "-0.0",
    "1e",
    "--1",
    "nan",
    "infinity",
];

fn mutate_text(rng: &mut Rng, base: &str, alphabet: &[u8]) -> String {
    let mut t: Vec<u8> = base.as_bytes().to_vec();
    for _ in 0..1 + rng.below(4) {
        if t.is_empty() {
            break;
        }
        let len = t.len();
        match rng.below(7) {
            0 => {
                let c = alphabet[rng.below(alphabet.len())];
                t.insert(rng.below(len + 1), c);
            }
            1 => {
                t.remove(rng.below(len));
            }
            2 if len > 1 => {
                let i = rng.below(len - 1);
                t.swap(i, i + 1);
            }
            3 => {
                let a = rng.below(len);
                let n = (1 + rng.below(40)).min(len - a);
                let chunk = t[a..a + n].to_vec();
                let at = rng.below(len + 1);
                t.splice(at..at, chunk);
            }
            4 => {
                // Truncate, or drop a line.
                if rng.below(2) == 0 {
                    t.truncate(rng.below(len + 1));
                } else {
                    let a = rng.below(len);
                    let e = t[a..]
                        .iter()
                        .position(|&c| c == b'\n')
                        .map_or(len, |p| a + p + 1);
                    t.drain(a..e);
                }
            }
            _ => {
                // Replace a number.
                let starts: Vec<usize> = (0..len)
                    .filter(|&i| {
                        t[i].is_ascii_digit() && (i == 0 || !t[i - 1].is_ascii_alphanumeric())
                    })
                    .collect();
                if let Some(&a) = starts.get(rng.below(starts.len().max(1))) {
                    let e = a + t[a..]
                        .iter()
                        .position(|c| {
                            !(c.is_ascii_digit() || *c == b'.' || *c == b'e' || *c == b'-')
                        })
                        .unwrap_or(len - a);
                    let w = WILD_NUMBERS[rng.below(WILD_NUMBERS.len())];
                    t.splice(a..e, w.bytes());
                }
            }
        }
    }
    String::from_utf8_lossy(&t).into_owned()
}

#[test]
fn fuzz_scene_parser() {
    let text = std::fs::read_to_string(format!("{ROOT}/scenes/default.ron")).unwrap();
    let path = Path::new("default.ron");
    let alphabet = b"(){}[],:\"'#/\\ \n0123456789.-+eE_xabcdefNaNinfScenecameraPointDirectionalQuatEulerAxisAngleSomeNone";
    fuzz("scene parser (default.ron)", 20000, 0x6_0000_0000, |rng| {
        let t = mutate_text(rng, &text, alphabet);
        match SceneDesc::parse(&t, path) {
            Ok(d) => {
                // Whatever parses passed the scene checks.
                let c = &d.camera;
                assert!(c
                    .eye
                    .iter()
                    .chain(&c.target)
                    .chain(&c.up)
                    .all(|x| x.is_finite()));
                assert!(c.fov > 0.0 && c.fov < 180.0 && c.width > 0 && c.height > 0);
                assert!(d.ambient.is_finite() && d.frames > 0);
                true
            }
            Err(e) => {
                let _ = e.to_string();
                false
            }
        }
    });
}

/// JSON-level damage of a glTF document: a value replaced, a member
/// removed, an element duplicated, or a sparse accessor added.
fn mutate_json(rng: &mut Rng, doc: &mut serde_json::Value) {
    fn paths(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
        out.push(at.clone());
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    paths(x, format!("{at}/{k}"), out);
                }
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    paths(x, format!("{at}/{i}"), out);
                }
            }
            _ => {}
        }
    }
    let mut all = Vec::new();
    paths(doc, String::new(), &mut all);
    all.remove(0); // never the document itself
    let n = |rng: &mut Rng| -> serde_json::Value {
        match rng.below(6) {
            0 => (rng.below(8) as i64).into(),
            1 => (interesting_u32(rng) as i64).into(),
            2 => (-(rng.below(3) as i64) - 1).into(),
            3 => serde_json::json!(rng.range(-2.0, 2.0)),
            4 => serde_json::json!(1e300),
            _ => serde_json::Value::Null,
        }
    };
    match rng.below(6) {
        0 | 1 => {
            let p = &all[rng.below(all.len())];
            if let Some(v) = doc.pointer_mut(p) {
                *v = n(rng);
            }
        }
        5 => {
            // A byte stride on some buffer view (glTF allows 4..=252).
            let i = rng.below(4);
            let stride = [1, 2, 3, 4, 6, 8, 12, 252, 256][rng.below(9)];
            if let Some(v) = doc
                .pointer_mut(&format!("/bufferViews/{i}"))
                .and_then(|v| v.as_object_mut())
            {
                v.insert("byteStride".into(), stride.into());
            }
        }
        2 => {
            let p = &all[rng.below(all.len())];
            if let Some((parent, key)) = p.rsplit_once('/') {
                match doc.pointer_mut(parent) {
                    Some(serde_json::Value::Object(m)) => {
                        m.remove(key);
                    }
                    Some(serde_json::Value::Array(a)) if !a.is_empty() => {
                        let x = a[rng.below(a.len())].clone();
                        a.push(x);
                    }
                    _ => {}
                }
            }
        }
        _ => {
            // A sparse accessor with random counts, views and offsets.
            let len = |p: &str| {
                doc.pointer(p)
                    .and_then(|a| a.as_array())
                    .map_or(0, |a| a.len())
            };
            let views = len("/bufferViews").max(1);
            let accessors = len("/accessors");
            if accessors > 0 {
                let i = rng.below(accessors);
                let mut r = |k: usize| rng.below(k) as u64;
                let component = [5121, 5123, 5125][r(3) as usize];
                let sparse = serde_json::json!({
                    "count": r(6),
                    "indices": {
                        "bufferView": r(views),
                        "componentType": component,
                        "byteOffset": r(3) * 2,
                    },
                    "values": { "bufferView": r(views), "byteOffset": r(3) * 4 },
                });
                let drop_view = r(2) == 0;
                if let Some(a) = doc
                    .pointer_mut(&format!("/accessors/{i}"))
                    .and_then(|a| a.as_object_mut())
                {
                    a.insert("sparse".into(), sparse);
                    if drop_view {
                        a.remove("bufferView");
                    }
                }
            }
        }
    }
}

/// A GLB container of a JSON document and a binary chunk.
fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while !b.len().is_multiple_of(4) {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b);
    out
}

fn mutate_bytes(rng: &mut Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            break;
        }
        let len = b.len();
        match rng.below(5) {
            0 => b[rng.below(len)] ^= 1 << rng.below(8),
            1 => b[rng.below(len)] = rng.next_u64() as u8,
            2 => b.truncate(rng.below(len + 1)),
            3 => {
                let at = rng.below(len) & !3;
                put(&mut b, at, interesting_u32(rng).to_le_bytes());
            }
            _ => {
                let at = rng.below(len);
                let n = (1 + rng.below(16)).min(len - at);
                b.drain(at..at + n);
            }
        }
    }
    b
}

#[test]
fn fuzz_mesh_loaders() {
    let data = |name: &str| std::fs::read(format!("{ROOT}/tests/data/meshes/{name}")).unwrap();
    let text = |name: &str| String::from_utf8(data(name)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let alphabet = b" \n\t/\\#-+.0123456789eEvfnaNinfelementvertexfacepropertylistucharintfloat";
    let obj_bases = [
        text("polygons.obj"),
        text("bad_index.obj"),
        generate::to_obj(&generate::icosphere(0)),
    ];
    let ply_text = [text("pyramid_ascii.ply"), text("bad_index.ply")];
    let ply_bin = [
        data("pyramid_le.ply"),
        data("pyramid_be.ply"),
        data("truncated.ply"),
    ];
    let gltf: serde_json::Value = serde_json::from_slice(&data("transforms.gltf")).unwrap();
    let bin = data("transforms.bin");
    let glb_file = data("transforms.glb");
    let gz = {
        use std::io::Write;
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(&ply_bin[0]).unwrap();
        e.finish().unwrap()
    };
    let counter = AtomicU64::new(0);
    let load = |name: &str, bytes: &[u8], extra: Option<(&str, &[u8])>| -> bool {
        // A fresh folder name per input, so a panic never leaves a stale file behind.
        let k = counter.fetch_add(1, Relaxed);
        let sub = dir.path().join(k.to_string());
        std::fs::create_dir(&sub).unwrap();
        let p = sub.join(name);
        std::fs::write(&p, bytes).unwrap();
        if let Some((n, b)) = extra {
            std::fs::write(sub.join(n), b).unwrap();
        }
        let r = mesh::load(&p);
        let ok = match r {
            Ok(m) => {
                // Whatever loads, bakes or is refused cleanly.
                if m.triangles.len() < 10_000 {
                    let _ = bake::bake(&m, Params { n: 2, depth: 1 }, [0; 16], &mut |_| {});
                }
                true
            }
            Err(e) => {
                let _ = e.to_string();
                false
            }
        };
        let _ = std::fs::remove_dir_all(&sub);
        ok
    };
    let mut total = 0;
    total += fuzz("OBJ loader", 1500, 0x7_0000_0000, |rng| {
        let base = &obj_bases[rng.below(obj_bases.len())];
        load("m.obj", mutate_text(rng, base, alphabet).as_bytes(), None)
    })
    .0;
    total += fuzz(
        "PLY loader (ASCII, binary, gzip)",
        1500,
        0x7_1000_0000,
        |rng| {
            match rng.below(4) {
                0 => {
                    let base = &ply_text[rng.below(ply_text.len())];
                    load("m.ply", mutate_text(rng, base, alphabet).as_bytes(), None)
                }
                1 => load("m.ply.gz", &mutate_bytes(rng, &gz), None),
                _ => {
                    let base = &ply_bin[rng.below(ply_bin.len())];
                    // Damage the header as text or the body as bytes.
                    let b = if rng.below(2) == 0 {
                        let end = base
                            .windows(10)
                            .position(|w| w == b"end_header")
                            .unwrap_or(0)
                            + 10;
                        let head = String::from_utf8_lossy(&base[..end]).into_owned();
                        let mut out = mutate_text(rng, &head, alphabet).into_bytes();
                        out.extend_from_slice(&base[end..]);
                        out
                    } else {
                        mutate_bytes(rng, base)
                    };
                    load("m.ply", &b, None)
                }
            }
        },
    )
    .0;
    total += fuzz("glTF/GLB loader", 1500, 0x7_2000_0000, |rng| {
        let mut doc = gltf.clone();
        for _ in 0..1 + rng.below(3) {
            mutate_json(rng, &mut doc);
        }
        match rng.below(4) {
            0 => {
                let b = if rng.below(4) == 0 {
                    mutate_bytes(rng, &bin)
                } else {
                    bin.clone()
                };
                load(
                    "m.gltf",
                    doc.to_string().as_bytes(),
                    Some(("transforms.bin", &b)),
                )
            }
            1 => load("m.glb", &mutate_bytes(rng, &glb_file), None),
            _ => {
                if let Some(b) = doc
                    .pointer_mut("/buffers/0")
                    .and_then(|b| b.as_object_mut())
                {
                    b.remove("uri");
                }
                load("m.glb", &glb(&doc.to_string(), &bin), None)
            }
        }
    })
    .0;
    eprintln!("mesh loaders: {total} inputs fuzzed in all");
}

/// Found by `fuzz_mesh_loaders` (glTF inputs 28, 62, 279, … of seed
/// 0x7_2000_0000 before the guard): a buffer view whose `byteStride` is
/// shorter than the element read through it made the gltf crate panic
/// (`assertion failed: slice.len() >= 3 * mem::size_of::<T>()` in
/// gltf-1.4.1 `accessor/util.rs`). `src/mesh/gltf.rs` now refuses such
/// files before reading them.
#[test]
fn gltf_byte_stride_shorter_than_an_element_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let src = format!("{ROOT}/tests/data/meshes");
    std::fs::copy(
        format!("{src}/transforms.bin"),
        dir.path().join("transforms.bin"),
    )
    .unwrap();
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(format!("{src}/transforms.gltf")).unwrap()).unwrap();
    for (view, stride) in [(0, 4), (0, 8), (2, 1), (1, 1)] {
        let mut d = doc.clone();
        d["bufferViews"][view]["byteStride"] = stride.into();
        let p = dir.path().join("m.gltf");
        std::fs::write(&p, d.to_string()).unwrap();
        let r = catch_unwind(|| mesh::load(&p).map(|m| m.triangles.len()));
        match r {
            Err(_) => panic!("bufferViews[{view}].byteStride = {stride}: the loader panicked"),
            Ok(Ok(n)) => assert!(
                stride >= 12 || view % 2 == 1,
                "{view} {stride}: loaded {n} triangles"
            ),
            Ok(Err(e)) => eprintln!("bufferViews[{view}].byteStride = {stride}: {e}"),
        }
    }
}
