//! Shared helpers of the integration tests: real-mesh lookup, baking in
//! memory, a small deterministic RNG and the hit comparison.
#![allow(dead_code)]

use std::path::PathBuf;

use glam::Vec3;
use linespace::bake::{self, Params};
use linespace::format::Asset;
use linespace::mesh::{self, TriMesh};
use linespace::trace::Hit;

/// `../shared/data` beside the checkout. Missing: a failure under CI, a plain
/// note (and `None`) elsewhere.
pub fn data_dir(what: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!(
            "{} is missing; CI must have the real meshes ({what})",
            dir.display()
        );
    }
    eprintln!("SKIPPED {what}: {} not found", dir.display());
    None
}

/// Loads a real mesh from the data folder.
pub fn real_mesh(name: &str) -> Option<TriMesh> {
    let dir = data_dir(name)?;
    Some(mesh::load(&dir.join(name)).unwrap_or_else(|e| panic!("{e}")))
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
