//! Shared helpers of the integration tests: real-mesh lookup, baking in
//! memory, a small deterministic RNG and the hit comparison.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use glam::{DAffine3, DVec3, Vec3};
use linespace::bake::{self, Params};
use linespace::format::Asset;
use linespace::mesh::{self, TriMesh};
use linespace::tlas::Aabb;
use linespace::trace::{Hit, Ray, Shadow, Tracer};

/// Whether a missing requirement may be skipped: not under CI, where it is
/// a failure naming `what`.
pub fn may_skip(what: &str) -> bool {
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "CI must have {what}"
    );
    linespace::test_skipped(&format!("{what}: not found here"));
    true
}

/// `../shared/data` beside the checkout. Missing: a failure under CI, a
/// note (and `None`) elsewhere.
pub fn data_dir(what: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if dir.is_dir() {
        return Some(dir);
    }
    may_skip(&format!("{} ({what})", dir.display()));
    None
}

/// The file `name` in `../shared/data`. Missing (the folder, or just the
/// file: `tools/fetch-dragon.sh` fetches only the dragon): a failure under
/// CI, a note (and `None`) elsewhere.
pub fn data_file(name: &str) -> Option<PathBuf> {
    let path = data_dir(name)?.join(name);
    if path.is_file() {
        return Some(path);
    }
    may_skip(&path.display().to_string());
    None
}

/// Loads a real mesh from the data folder.
pub fn real_mesh(name: &str) -> Option<TriMesh> {
    let path = data_file(name)?;
    Some(mesh::load(&path).unwrap_or_else(|e| panic!("{e}")))
}

pub fn bake_bytes(m: &TriMesh, n: u32, depth: u32) -> Vec<u8> {
    bake::bake(m, Params { n, depth }, [0; 16], &mut |_| {})
        .expect("bake")
        .0
}

pub fn bake_mesh(m: &TriMesh, n: u32, depth: u32) -> Asset {
    Asset::from_bytes(&bake_bytes(m, n, depth)).expect("open baked bytes")
}

pub fn scaled(m: &TriMesh, s: f32, offset: Vec3) -> TriMesh {
    TriMesh {
        positions: m
            .positions
            .iter()
            .map(|p| (Vec3::from(*p) * s + offset).to_array())
            .collect(),
        triangles: m.triangles.clone(),
    }
}

/// SplitMix64: small, fast and deterministic.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn unit(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l = v.length_squared();
            if l > 1e-6 && l <= 1.0 {
                return v / l.sqrt();
            }
        }
    }
}

/// Relative tolerance on `t` between two answers for the same ray.
pub const T_TOL: f32 = 1e-6;

/// Same closest hit: equal `t` within [`T_TOL`] and the same triangle. Both
/// sides break ties by the lowest triangle index, so even tied hits must name
/// the same triangle.
pub fn same_hit(a: Option<Hit>, b: Option<Hit>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => a.prim == b.prim && (a.t - b.t).abs() <= T_TOL * a.t.abs().max(1.0),
        _ => false,
    }
}

/// Asserts that `t` answers `r` as brute force did (`want`): the same
/// closest hit ([`same_hit`]) and an any hit exactly where there is one.
pub fn assert_like_brute(t: &Tracer, r: &Ray, want: Option<Hit>, what: &str) {
    let got = t.closest_hit(r).unwrap();
    assert!(
        same_hit(got, want),
        "{what}: {r:?}: {got:?}, brute force {want:?}"
    );
    assert_eq!(
        t.any_hit(r).unwrap(),
        want.is_some(),
        "{what}: any hit of {r:?}"
    );
}

/// Ray families, each aimed at a way floating point or the structure can go wrong.
pub fn ray_suite(asset: &Asset, per_kind: usize, seed: u64) -> Vec<(&'static str, Ray)> {
    let v = asset.view();
    let h = v.header();
    let rmin = Vec3::from(h.root_min);
    let size = h.root_size;
    let c = rmin + Vec3::splat(size * 0.5);
    let tris: Vec<[Vec3; 3]> = v
        .leaf_tris()
        .iter()
        .step_by(3)
        .map(|&t| {
            let x = &v.triangles()[t as usize];
            [
                Vec3::from_slice(&x[0..3]),
                Vec3::from_slice(&x[3..6]),
                Vec3::from_slice(&x[6..9]),
            ]
        })
        .collect();
    let mut rng = Rng(seed);
    let mut out = Vec::new();
    let point_on = |rng: &mut Rng, t: &[Vec3; 3]| {
        let (mut a, mut b) = (rng.f32(), rng.f32());
        if a + b > 1.0 {
            (a, b) = (1.0 - a, 1.0 - b);
        }
        t[0] + (t[1] - t[0]) * a + (t[2] - t[0]) * b
    };
    let far = |rng: &mut Rng| c + rng.unit() * size * 1.5;
    let in_box = |rng: &mut Rng, k: f32| {
        c + Vec3::new(rng.range(-k, k), rng.range(-k, k), rng.range(-k, k)) * size
    };
    // A plane coordinate of the node/cell grid at some level, exactly as the
    // tracer computes it (root_min + i * cell).
    let grid = |rng: &mut Rng, axis: usize| {
        let level = rng.below(h.depth as usize + 1) as i32;
        let cells = (h.n as f32).powi(level + 1);
        let i = rng.below(cells as usize + 1) as f32;
        rmin[axis] + i * (size / cells)
    };
    for _ in 0..per_kind {
        out.push(("random", Ray::new(in_box(&mut rng, 1.5), rng.unit())));
        let t = &tris[rng.below(tris.len())];
        let o = far(&mut rng);
        out.push(("toward surface", Ray::new(o, point_on(&mut rng, t) - o)));
        // Axis-aligned, half of them through a vertex exactly.
        let axis = rng.below(3);
        let mut d = Vec3::ZERO;
        d[axis] = if rng.below(2) == 0 { 1.0 } else { -1.0 };
        let mut o = in_box(&mut rng, 1.5);
        if rng.below(2) == 0 {
            let vtx = tris[rng.below(tris.len())][rng.below(3)];
            o = vtx - d * size * rng.range(0.0, 1.5);
            o[axis] = vtx[axis] - d[axis] * size;
        }
        out.push(("axis-aligned", Ray::new(o, d)));
        // Through a vertex, an edge midpoint, a point on an edge.
        let t = &tris[rng.below(tris.len())];
        let k = rng.below(3);
        let target = match rng.below(3) {
            0 => t[k],
            1 => (t[k] + t[(k + 1) % 3]) * 0.5,
            _ => t[k] + (t[(k + 1) % 3] - t[k]) * rng.f32(),
        };
        let o = far(&mut rng);
        out.push(("vertex/edge", Ray::new(o, target - o)));
        // In a node/patch boundary plane, or along a grid line.
        let a = rng.below(3);
        let mut o = in_box(&mut rng, 0.75);
        o[a] = grid(&mut rng, a);
        let mut d = rng.unit();
        d[a] = 0.0;
        if rng.below(2) == 0 {
            let b = (a + 1 + rng.below(2)) % 3;
            o[b] = grid(&mut rng, b);
            d = Vec3::ZERO;
            d[3 - a - b] = if rng.below(2) == 0 { 1.0 } else { -1.0 };
        }
        if d == Vec3::ZERO {
            d[(a + 1) % 3] = 1.0;
        }
        out.push(("grid plane/line", Ray::new(o, d)));
        // Through a grid corner.
        let corner = Vec3::new(grid(&mut rng, 0), grid(&mut rng, 1), grid(&mut rng, 2));
        let o = far(&mut rng);
        out.push(("grid corner", Ray::new(o, corner - o)));
        // Origins inside the root (inside nodes, often inside the mesh).
        out.push(("inside", Ray::new(in_box(&mut rng, 0.5), rng.unit())));
        // From a surface point, as shadow and bounce rays start.
        let t = &tris[rng.below(tris.len())];
        let p = point_on(&mut rng, t);
        out.push(("from surface", Ray::new(p, rng.unit())));
        // Grazing: nearly in a triangle's plane, through the triangle.
        let t = &tris[rng.below(tris.len())];
        let p = point_on(&mut rng, t);
        let nrm = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
        let tan = (t[1] - t[0]).normalize_or_zero();
        let eps = [0.0, 1e-7, 1e-4, 1e-2][rng.below(4)];
        let d = tan + nrm * eps;
        if d.length_squared() > 0.0 {
            out.push(("grazing", Ray::new(p - d * size * rng.range(0.01, 1.0), d)));
        }
        // Far origins (10 to 10,000 root sizes away), aimed at the surface.
        let t = &tris[rng.below(tris.len())];
        let o = c + rng.unit() * size * 10f32.powf(rng.range(1.0, 4.0));
        out.push(("far origin", Ray::new(o, point_on(&mut rng, t) - o)));
        // Finite segments towards the surface (shadow-ray style).
        let t = &tris[rng.below(tris.len())];
        let o = far(&mut rng);
        let mut r = Ray::new(o, point_on(&mut rng, t) - o);
        r.tmax = rng.range(0.0, 1.2);
        r.tmin = rng.range(0.0, 0.2) * r.tmax;
        out.push(("segment", r));
        // Shadow rays: from a surface point to a light outside the root
        // (walked from the root's exit back) or inside it, the interval
        // starting a little off the surface.
        let t = &tris[rng.below(tris.len())];
        let p = point_on(&mut rng, t);
        let light = if rng.below(2) == 0 {
            far(&mut rng)
        } else {
            in_box(&mut rng, 0.5)
        };
        let mut r = Ray::new(p, light - p);
        r.tmax = 1.0;
        r.tmin = [0.0, 1e-6, 1e-4][rng.below(3)];
        out.push(("to light", r));
    }
    out
}

/// Every scene file under `scenes/`, sorted.
pub fn scene_files() -> Vec<PathBuf> {
    let mut v = Vec::new();
    let mut dirs = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|e| e == "ron") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

/// Whether the scene file `path` can be loaded here: every real mesh it
/// reads from `../shared/data` is there (missing: see [`data_file`]).
pub fn scene_available(path: &std::path::Path) -> bool {
    let text = std::fs::read_to_string(path).unwrap();
    text.split("shared/data/")
        .skip(1)
        .all(|rest| data_file(rest.split('"').next().unwrap()).is_some())
}

/// One shadow mode of each kind: exact, stopped at a filled shaft, stopped
/// at a solid root shaft.
pub fn shadow_modes() -> [Shadow; 3] {
    [
        Shadow::Exact,
        Shadow::Shaft {
            level: 1,
            near: 1.0,
        },
        Shadow::Solid { near: 0.5 },
    ]
}

/// Bytes a static instance may take (the world's report in `render.rs`,
/// the heap counted in `heap.rs`): the target is about 100.
pub const PER_INSTANCE_BYTES: std::ops::RangeInclusive<f64> = 64.0..=110.0;

/// Writes a scene of `count` spheres on a 10 × 10 grid of layers, scaled 0.4,
/// of which the first `movers` spin, and returns its path.
pub fn sphere_grid(dir: &std::path::Path, count: usize, movers: usize) -> PathBuf {
    let mut inst = String::new();
    for i in 0..count {
        let (x, y, z) = (i % 10, i / 10 % 10, i / 100);
        let anim = if i < movers {
            ", animation: Velocity(axis: (1, 0, 0), degrees: 3)"
        } else {
            ""
        };
        inst += &format!(
            "(mesh: \"s\", transform: (translation: ({x}, {y}, {z}), scale: 0.4){anim}),\n"
        );
    }
    let root = env!("CARGO_MANIFEST_DIR");
    let p = dir.join(format!("grid-{count}-{movers}.ron"));
    std::fs::write(
        &p,
        format!(
            r#"Scene(camera: (eye: (5, 5, 30), target: (5, 5, 5), width: 8, height: 8),
    meshes: {{ "s": (path: "{root}/scenes/meshes/sphere.obj", n: 4, depth: 2) }},
    instances: [{inst}])"#
        ),
    )
    .unwrap();
    p
}

/// Rays an adversarial search found losing hits, with the assets they lost
/// them in (rays in the asset's frame): each runs along a cell boundary
/// with a direction component of zero or nearly, where crossings along that
/// axis are huge products whose differences are rounding (a child node's
/// exit came out before its parent cell's end), or, for a mesh wider than
/// about 3·10^8, has a zero component whose stepping constants overflowed
/// f32. Each hits.
pub fn boundary_leak_cases() -> Vec<(String, Asset, Ray)> {
    let f = f32::from_bits;
    let v = |b: [u32; 3]| Vec3::new(f(b[0]), f(b[1]), f(b[2]));
    let cube = unit_cube();
    let cross = TriMesh {
        positions: vec![
            [0.5, 0., 0.],
            [0.5, 1., 0.],
            [0.5, 1., 1.],
            [0.5, 0., 1.],
            [0., 0.5, 0.],
            [1., 0.5, 0.],
            [1., 0.5, 1.],
            [0., 0.5, 1.],
            [0., 0., 0.5],
            [1., 0., 0.5],
            [1., 1., 0.5],
            [0., 1., 0.5],
        ],
        triangles: vec![
            [0, 1, 2],
            [0, 2, 3],
            [4, 5, 6],
            [4, 6, 7],
            [8, 9, 10],
            [8, 10, 11],
        ],
    };
    // (mesh, scale, offset, n, depth, origin and direction in the asset's
    // frame)
    let ico = mesh::generate::icosphere(1);
    let cases: [(&TriMesh, f32, Vec3, u32, u32, Vec3, Vec3); 5] = [
        (
            &cube,
            1e6,
            Vec3::ZERO,
            5,
            3,
            v([0x481c387a, 0x46c07d40, 0x49128219]),
            v([0xbda4c0cb, 0x3f7ab187, 0x33d6bf95]),
        ),
        (
            &cube,
            1e-6,
            Vec3::ZERO,
            5,
            2,
            v([0x34566f0d, 0x357925a4, 0x34566f0c]),
            v([0x8da24260, 0x3f800000, 0x000116c2]),
        ),
        (
            &cross,
            1e3,
            Vec3::new(-1e6, -5e5, 1e6),
            11,
            2,
            v([0xc4635f63, 0xc42d99e5, 0x43c7d0da]),
            Vec3::Z,
        ),
        (
            &ico,
            1e6,
            Vec3::ZERO,
            3,
            4,
            v([0xc8a2eb5b, 0xc93c0fac, 0x496c4c22]),
            v([0x33d6bf95, 0x33d6bf95, 0xbf800000]),
        ),
        (
            &cube,
            1e9,
            Vec3::ZERO,
            2,
            2,
            Vec3::new(2e8, 2e9, 3e8),
            Vec3::NEG_Y,
        ),
    ];
    cases
        .into_iter()
        .map(|(m, s, off, n, depth, o, d)| {
            let what = format!(
                "{} triangles x{s} +{off} at n {n}, depth {depth}",
                m.triangles.len()
            );
            (
                what,
                bake_mesh(&scaled(m, s, off), n, depth),
                Ray::new(o, d),
            )
        })
        .collect()
}

/// The unit cube's twelve triangles.
pub fn unit_cube() -> TriMesh {
    let p = [
        [0., 0., 0.],
        [1., 0., 0.],
        [1., 1., 0.],
        [0., 1., 0.],
        [0., 0., 1.],
        [1., 0., 1.],
        [1., 1., 1.],
        [0., 1., 1.],
    ];
    let t = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [2, 3, 7],
        [2, 7, 6],
        [1, 2, 6],
        [1, 6, 5],
        [0, 4, 7],
        [0, 7, 3],
    ];
    TriMesh {
        positions: p.to_vec(),
        triangles: t.to_vec(),
    }
}

/// A scene of one to three unit cubes and tetrahedra (meshes written to
/// `dir` too) placed 10⁶ from the world's origin under scales of 10³–10⁵
/// with shears up to 100 times the scale, and the world positions of the
/// unit cube's corners under each placement: where the f32 carry into an
/// instance's frame is coarsest against its box.
pub fn far_sheared_scene(dir: &Path, rng: &mut Rng) -> (PathBuf, Vec<DVec3>) {
    let tet = TriMesh {
        positions: vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
        triangles: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
    };
    for (name, m) in [("cube", unit_cube()), ("tet", tet)] {
        let path = dir.join(format!("{name}.obj"));
        if !path.exists() {
            std::fs::write(path, linespace::mesh::generate::to_obj(&m)).unwrap();
        }
    }
    let mut r = |lo: f64, hi: f64| lo + (hi - lo) * f64::from(rng.f32());
    let mut corners = Vec::new();
    let mut instances = String::new();
    for _ in 0..1 + (r(0.0, 3.0) as usize) {
        let s = 10f64.powf(r(3.0, 5.0));
        let m: [[f64; 4]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| match j {
                3 => 1e6 * r(-1.0, 1.0),
                _ if i == j => s * r(0.5, 2.0),
                _ => s * r(-1.0, 1.0) * 10f64.powf(r(0.0, 2.0)),
            })
        });
        let mesh = ["cube", "tet"][(r(0.0, 2.0) as usize).min(1)];
        let row = |i: usize| format!("({}, {}, {}, {})", m[i][0], m[i][1], m[i][2], m[i][3]);
        instances += &format!(
            "(mesh: \"{mesh}\", transform: (matrix: ({}, {}, {}, (0, 0, 0, 1)))),",
            row(0),
            row(1),
            row(2)
        );
        let a = DAffine3::from_cols_array_2d(&std::array::from_fn(|j| {
            std::array::from_fn(|i| m[i][j])
        }));
        corners.extend((0..8).map(|k| {
            a.transform_point3(DVec3::new(
                (k & 1) as f64,
                (k >> 1 & 1) as f64,
                (k >> 2) as f64,
            ))
        }));
    }
    let path = dir.join("far.ron");
    std::fs::write(
        &path,
        format!(
            r#"Scene(
    camera: (eye: (0, 2, 9), target: (0, 0, 0), width: 8, height: 8),
    meshes: {{ "cube": (path: "cube.obj", n: 4, depth: 2), "tet": (path: "tet.obj", n: 3, depth: 2) }},
    instances: [{instances}],
)"#
        ),
    )
    .unwrap();
    (path, corners)
}

/// A world ray (origin, direction) for [`far_sheared_scene`]: from beside
/// the target to 10⁷ away (one in eight to 10⁹, far beyond the scene's
/// reach), with a length of 10⁻³..10³, aimed at a point of one of `boxes`
/// or, three times in four, within 30 of one of `corners`.
pub fn far_ray(rng: &mut Rng, boxes: &[Aabb], corners: &[DVec3]) -> (Vec3, Vec3) {
    let mut r = |lo: f64, hi: f64| lo + (hi - lo) * f64::from(rng.f32());
    let target = if r(0.0, 4.0) < 1.0 {
        let b = boxes[(r(0.0, boxes.len() as f64) as usize).min(boxes.len() - 1)];
        let (lo, hi) = (b.min.as_dvec3(), b.max.as_dvec3());
        lo + (hi - lo) * DVec3::new(r(0.0, 1.0), r(0.0, 1.0), r(0.0, 1.0))
    } else {
        let c = corners[(r(0.0, corners.len() as f64) as usize).min(corners.len() - 1)];
        c + DVec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0)) * 10f64.powf(r(-3.0, 1.5))
    };
    let away = DVec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0)).normalize_or(DVec3::X);
    let farthest = if r(0.0, 8.0) < 1.0 { 9.0 } else { 7.0 };
    let o = target + away * 10f64.powf(r(0.0, farthest));
    let d = (target - o).normalize() * 10f64.powf(r(-3.0, 3.0));
    (o.as_vec3(), d.as_vec3())
}
