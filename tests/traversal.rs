//! Exact traversal against brute force on real meshes, with random and
//! adversarial rays: closest hits and any-hit answers must agree.

mod common;

use common::*;
use glam::Vec3;
use linespace::format::Asset;
use linespace::trace::{Accel, Ray, Tracer};
use rayon::prelude::*;

/// Ray families, each aimed at a way floating point or the structure can go wrong.
fn ray_suite(asset: &Asset, per_kind: usize, seed: u64) -> Vec<(&'static str, Ray)> {
    let v = asset.view();
    let h = v.header;
    let rmin = Vec3::from(h.root_min);
    let size = h.root_size;
    let c = rmin + Vec3::splat(size * 0.5);
    let tris: Vec<[Vec3; 3]> = v
        .leaf_tris
        .iter()
        .step_by(3)
        .map(|&t| {
            let x = &v.triangles[t as usize];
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
    }
    out
}

/// The hit's `t` and barycentrics name the same point, within the ray's
/// interval: `t` is in units of the caller's direction.
fn on_triangle(
    v: &linespace::format::AssetView,
    r: &Ray,
    h: Option<linespace::trace::Hit>,
) -> bool {
    let Some(h) = h else { return true };
    let tri = &v.triangles[h.prim as usize];
    let p = |k: usize| {
        glam::DVec3::new(
            tri[3 * k] as f64,
            tri[3 * k + 1] as f64,
            tri[3 * k + 2] as f64,
        )
    };
    let (u, w) = (h.u as f64, h.v as f64);
    let on_tri = p(0) * (1.0 - u - w) + p(1) * u + p(2) * w;
    let on_ray = r.origin.as_dvec3() + r.dir.as_dvec3() * h.t as f64;
    let scale = r.origin.as_dvec3().length()
        + (r.dir.as_dvec3() * h.t as f64).length()
        + v.header.root_size as f64;
    h.t >= r.tmin && h.t <= r.tmax && (on_tri - on_ray).length() <= 1e-4 * scale
}

/// Runs the suite and asserts agreement; returns the number of rays.
fn check(name: &str, asset: &Asset, per_kind: usize, seed: u64) -> usize {
    let rays = ray_suite(asset, per_kind, seed);
    let v = asset.view();
    let ls = Tracer::new(v, Accel::LineSpace);
    let tree = Tracer::new(v, Accel::Tree);
    let brute = Tracer::new(v, Accel::Brute);
    let results: Vec<(bool, bool, bool)> = rays
        .par_iter()
        .map(|(kind, r)| {
            let reference = brute.closest_hit(r).unwrap();
            let a = !same_hit(ls.closest_hit(r).unwrap(), reference);
            let t = !same_hit(tree.closest_hit(r).unwrap(), reference);
            let any = ls.any_hit(r).unwrap() != reference.is_some();
            // Grazing hits have ill-conditioned t and barycentrics.
            let placed = *kind == "grazing" || on_triangle(&v, r, reference);
            (a, t || !placed, any)
        })
        .collect();
    let mut failures = Vec::new();
    for ((kind, r), (a, t, any)) in rays.iter().zip(&results) {
        if *a || *t || *any {
            failures.push(format!(
                "{kind}: {r:?}: linespace {:?} tree {:?} brute {:?} any {}",
                ls.closest_hit(r).unwrap(),
                tree.closest_hit(r).unwrap(),
                brute.closest_hit(r).unwrap(),
                ls.any_hit(r).unwrap()
            ));
        }
    }
    let hits = results.len();
    eprintln!("{name}: {} rays, {} failures", rays.len(), failures.len());
    assert!(
        failures.is_empty(),
        "{name}: {} of {} rays disagree with brute force:\n{}",
        failures.len(),
        hits,
        failures[..failures.len().min(10)].join("\n")
    );
    rays.len()
}

#[test]
fn bunny_matches_brute_force() {
    let Some(m) = real_mesh("stanford-bunny.obj") else {
        return;
    };
    check("bunny n6 d3", &bake_mesh(&m, 6, 3), 6000, 1);
    check("bunny n4 d2", &bake_mesh(&m, 4, 2), 2000, 2);
}

#[test]
fn teapot_matches_brute_force() {
    let Some(m) = real_mesh("teapot.obj") else {
        return;
    };
    check("teapot n6 d3", &bake_mesh(&m, 6, 3), 20000, 3);
    check("teapot n8 d2", &bake_mesh(&m, 8, 2), 8000, 4);
    check("teapot n2 d6", &bake_mesh(&m, 2, 6), 8000, 5);
    check(
        "teapot x1e-4",
        &bake_mesh(&scaled(&m, 1e-4, Vec3::ZERO), 6, 3),
        5000,
        6,
    );
    check(
        "teapot x1e5",
        &bake_mesh(&scaled(&m, 1e5, Vec3::ZERO), 6, 3),
        5000,
        7,
    );
    let far = scaled(&m, 1.0, Vec3::new(1e4, 2e4, -1e4));
    check("teapot +1e4", &bake_mesh(&far, 6, 3), 5000, 11);
}

#[test]
fn sponza_matches_brute_force() {
    let Some(m) = real_mesh("sponza.obj") else {
        return;
    };
    check("sponza n6 d3", &bake_mesh(&m, 6, 3), 6000, 8);
}

#[test]
fn dragon_matches_brute_force() {
    let Some(m) = real_mesh("dragon_vrip_res4.ply.gz") else {
        return;
    };
    check("dragon res4 n6 d3", &bake_mesh(&m, 6, 3), 20000, 9);
    check("dragon res4 n5 d4", &bake_mesh(&m, 5, 4), 8000, 10);
}
