//! Exact traversal against brute force on real meshes, with random and
//! adversarial rays: closest hits and any-hit answers must agree.

mod common;

use common::*;
use glam::Vec3;
use linespace::format::Asset;
use linespace::trace::{Accel, Ray, Tracer};
use rayon::prelude::*;

/// The hit's `t` and barycentrics name the same point, within the ray's
/// interval: `t` is in units of the caller's direction. The tolerance grows
/// as the incidence grazes (by 1/cos, up to 1000x): there `t` is
/// ill-conditioned, e.g. for a ray leaving a surface along its neighbour.
fn on_triangle(
    v: &linespace::format::AssetView,
    r: &Ray,
    h: Option<linespace::trace::Hit>,
) -> bool {
    let Some(h) = h else { return true };
    let tri = &v.triangles()[h.prim as usize];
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
    // A few f32 roundings of the point's coordinates, and a little of the
    // mesh's size for the triangle's own rounding.
    let tol = 8.0
        * f64::from(f32::EPSILON)
        * (r.origin.as_dvec3().length() + (r.dir.as_dvec3() * h.t as f64).length())
        + 1e-5 * v.header().root_size as f64;
    let normal = (p(1) - p(0)).cross(p(2) - p(0)).normalize_or_zero();
    let cos = normal.dot(r.dir.as_dvec3().normalize()).abs().max(1e-3);
    h.t >= r.tmin && h.t <= r.tmax && (on_tri - on_ray).length() <= tol / cos
}

/// Runs the suite and asserts agreement; returns the number of rays.
fn check(name: &str, asset: &Asset, per_kind: usize, seed: u64) -> usize {
    let rays = ray_suite(asset, per_kind, seed);
    let v = asset.view();
    let ls = Tracer::new(v, Accel::LineSpace);
    let tree = Tracer::new(v, Accel::Tree);
    let brute = Tracer::new(v, Accel::Brute);
    // Where the CPU runs x86-64-v3, `ls` and `tree` walk with that code;
    // the build's target code must answer the same, bit for bit.
    let base = [Accel::LineSpace, Accel::Tree].map(|a| Tracer::new(v, a).baseline_isa());
    if linespace::trace::walk_isa() != "x86-64-v3" {
        eprintln!("{name}: walks run the baseline code here: the x86-64-v3 comparison is moot");
    }
    let bits = |h: Option<linespace::trace::Hit>| {
        h.map(|h| (h.t.to_bits(), h.prim, h.u.to_bits(), h.v.to_bits()))
    };
    let results: Vec<(bool, bool, bool)> = rays
        .par_iter()
        .map(|(kind, r)| {
            let reference = brute.closest_hit(r).unwrap();
            let hit = ls.closest_hit(r).unwrap();
            for (t, b) in [&ls, &tree].into_iter().zip(&base) {
                let (x, y) = (t.closest_hit(r).unwrap(), b.closest_hit(r).unwrap());
                assert_eq!(bits(x), bits(y), "{kind}: {r:?}: baseline code");
                assert_eq!(
                    t.any_hit(r).unwrap(),
                    b.any_hit(r).unwrap(),
                    "{kind}: {r:?}"
                );
            }
            // The same triangle is tested with the same ray in every walk and
            // in brute force: its `t` and barycentrics agree bit for bit.
            let differs = |h| !same_hit(h, reference) || bits(h) != bits(reference);
            let a = differs(hit);
            let t = differs(tree.closest_hit(r).unwrap());
            let any = ls.any_hit(r).unwrap() != reference.is_some()
                || tree.any_hit(r).unwrap() != reference.is_some();
            // Grazing hits have ill-conditioned t and barycentrics.
            let placed = *kind == "grazing" || on_triangle(&v, r, reference);
            (a, t || !placed, any)
        })
        .collect();
    let mut failures = Vec::new();
    for ((kind, r), (a, t, any)) in rays.iter().zip(&results) {
        if *a || *t || *any {
            failures.push(format!(
                "{kind}: {r:?}: linespace {:?} tree {:?} brute {:?} any {} (closest differs {a}, tree differs or misplaced {t}, any differs {any}; closest hits must match brute force's bit for bit)",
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
    packets_match_one_by_one(name, asset, &rays);
    rays.len()
}

/// The suite's rays grouped by dominant axis and its sign (so that runs of
/// eight make packets: incoherent ones, which stress the packet walk's
/// bounds), then six camera views (coherent ones), traced eight at a time,
/// answer as one by one (closest hits bit for bit, and any hits), with line
/// spaces and the tree alone.
fn packets_match_one_by_one(name: &str, asset: &Asset, suite: &[(&str, Ray)]) {
    let key = |r: &Ray| {
        let a = r.dir.abs();
        let k = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        (k, r.dir[k] < 0.0)
    };
    let mut rays: Vec<Ray> = suite.iter().map(|(_, r)| *r).collect();
    rays.sort_by_key(key);
    let h = asset.header();
    let (lo, hi) = (Vec3::from(h.bounds_min), Vec3::from(h.bounds_max));
    rays.extend(linespace::probe::six_views(lo, hi, 96, 64));
    let bits = |h: &Option<linespace::trace::Hit>| {
        h.map(|h| (h.t.to_bits(), h.prim, h.u.to_bits(), h.v.to_bits()))
    };
    if linespace::trace::walk_isa() != "x86-64-v3" {
        linespace::test_skipped(&format!(
            "{name}: eight rays together (packets need x86-64-v3; the walks run {})",
            linespace::trace::walk_isa()
        ));
        return;
    }
    for accel in [Accel::LineSpace, Accel::Tree] {
        let t = Tracer::new(asset.view(), accel);
        let chunks: Vec<(usize, usize)> = rays
            .par_chunks(256)
            .enumerate()
            .map(|(c, rs)| {
                let (mut closest, mut any) = (Vec::new(), Vec::new());
                let together = t.closest_hits(rs, &mut closest);
                assert_eq!(t.any_hits(rs, &mut any), together);
                for (i, r) in rs.iter().enumerate() {
                    let want = t.closest_hit(r).unwrap();
                    let at = || format!("{name} {accel:?}: ray {}: {r:?}", c * 256 + i);
                    assert_eq!(
                        bits(closest[i].as_ref().unwrap()),
                        bits(&want),
                        "{}: closest, eight together",
                        at()
                    );
                    assert_eq!(
                        *any[i].as_ref().unwrap(),
                        t.any_hit(r).unwrap(),
                        "{}: any, eight together",
                        at()
                    );
                }
                (together, rs.len())
            })
            .collect();
        let together: usize = chunks.iter().map(|c| c.0).sum();
        eprintln!(
            "{name} {accel:?}: {together} of {} rays traced eight together",
            rays.len()
        );
        assert!(
            together * 2 > rays.len(),
            "{name}: only {together} of {} rays made packets",
            rays.len()
        );
    }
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

/// Leaves test their triangles in batches of four (short batches padded,
/// triangles already tested skipped) and brute force does too; this checks
/// both against testing every triangle one by one. Half the triangles are
/// there three times, so exact ties must go to the lowest index; n and d give leaves from
/// one to dozens of references.
#[test]
fn batched_tests_match_one_by_one() {
    let base = linespace::mesh::generate::torus_knot(2, 3, 60, 8);
    // The first half's triangles three times (two copies side by side, one
    // far apart), the second half's once, at the end.
    let half = &base.triangles[..base.triangles.len() / 2];
    let mut m = base.clone();
    m.triangles = (half.iter())
        .flat_map(|&t| [t, t])
        .chain(base.triangles.iter().copied())
        .collect();
    for (n, d) in [(2, 3), (4, 2), (6, 1)] {
        let asset = bake_mesh(&m, n, d);
        let v = asset.view();
        let tracers = [Accel::Brute, Accel::Tree, Accel::LineSpace].map(|a| Tracer::new(v, a));
        let rays = ray_suite(&asset, 300, 40 + n as u64);
        let mut hits = 0;
        for (kind, r) in &rays {
            let pr = linespace::geom::Prepared::new(r.origin, r.dir).unwrap();
            let (tmin, tmax) = (pr.to_internal_t(r.tmin), pr.to_internal_t(r.tmax));
            let mut one: Option<(f32, u32, f32, f32)> = None;
            for (i, tri) in v.triangles().iter().enumerate() {
                let limit = one.map_or(tmax, |b| b.0);
                if let Some((t, u, w)) = pr.intersect(tri, tmin, limit) {
                    if one.is_none_or(|b| t < b.0) {
                        one = Some((t, i as u32, u, w));
                    }
                }
            }
            let want = one
                .map(|(t, prim, u, w)| (pr.to_user_t(t).to_bits(), prim, u.to_bits(), w.to_bits()));
            hits += want.is_some() as usize;
            for t in &tracers {
                let got = t.closest_hit(r).unwrap();
                let got = got.map(|h| (h.t.to_bits(), h.prim, h.u.to_bits(), h.v.to_bits()));
                assert_eq!(got, want, "n {n} d {d} {kind} {r:?}");
                assert_eq!(
                    t.any_hit(r).unwrap(),
                    want.is_some(),
                    "n {n} d {d} {kind} {r:?}"
                );
            }
        }
        assert!(
            hits * 4 > rays.len(),
            "n {n} d {d}: {hits} of {} rays hit",
            rays.len()
        );
        // Eight together, where ties between copies decide too.
        packets_match_one_by_one(&format!("knot n {n} d {d}"), &asset, &rays);
        // A refused ray among eight: its error in place, the others answered
        // one by one.
        let h = asset.header();
        let (lo, hi) = (Vec3::from(h.bounds_min), Vec3::from(h.bounds_max));
        let mut eight: Vec<Ray> = linespace::probe::camera_rays(lo, hi, 8, 1);
        eight[3].dir = Vec3::new(f32::NAN, 0.0, -1.0);
        let t = &tracers[2];
        let (mut closest, mut any) = (Vec::new(), Vec::new());
        assert_eq!(t.closest_hits(&eight, &mut closest), 0);
        assert_eq!(t.any_hits(&eight, &mut any), 0);
        for (i, r) in eight.iter().enumerate() {
            assert_eq!(closest[i], t.closest_hit(r), "ray {i}");
            assert_eq!(any[i], t.any_hit(r), "ray {i}");
        }
        assert!(closest[3].is_err() && any[3].is_err());
    }
}
