//! Rays from inside closed meshes, aimed exactly at vertices and edges, must
//! never escape: the triangle test is watertight and the traversal never
//! skips the cell a shared edge or vertex lies in.

mod common;

use std::collections::HashSet;

use common::*;
use glam::Vec3;
use linespace::mesh::{generate, TriMesh};
use linespace::trace::{Accel, Ray, Tracer};

fn check_closed(name: &str, m: &TriMesh, inside: &[Vec3], n: u32, depth: u32) -> usize {
    let asset = bake_mesh(m, n, depth);
    let v = asset.view();
    let off = Vec3::from(v.header().frame_offset.map(|x| x as f32));
    let tracer = Tracer::new(v, Accel::LineSpace);
    let mut targets: Vec<Vec3> = m.positions.iter().map(|p| Vec3::from(*p)).collect();
    let mut edges = HashSet::new();
    for t in &m.triangles {
        for k in 0..3 {
            let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
            edges.insert((a, b));
        }
    }
    for &(a, b) in &edges {
        let (pa, pb) = (
            Vec3::from(m.positions[a as usize]),
            Vec3::from(m.positions[b as usize]),
        );
        targets.push((pa + pb) * 0.5);
        targets.push(pa + (pb - pa) * (1.0 / 3.0));
    }
    let mut rays = 0;
    let mut leaks = Vec::new();
    for &o in inside {
        for &t in &targets {
            let r = Ray::new(o - off, t - o);
            rays += 1;
            let hit = tracer.closest_hit(&r).unwrap();
            if hit.is_none() || !tracer.any_hit(&r).unwrap() {
                leaks.push(format!("{r:?}"));
            }
        }
    }
    eprintln!(
        "{name} n{n} d{depth}: {rays} rays through vertices and edges, {} leaks",
        leaks.len()
    );
    assert!(
        leaks.is_empty(),
        "{name}: {} rays escaped, e.g. {}",
        leaks.len(),
        leaks[0]
    );
    rays
}

#[test]
fn rays_from_inside_never_escape() {
    let sphere = generate::icosphere(4);
    let inside = [
        Vec3::ZERO,
        Vec3::new(0.3, -0.2, 0.1),
        Vec3::new(-0.5, 0.5, 0.5),
    ];
    for (n, d) in [(6, 3), (2, 5), (7, 2)] {
        check_closed("icosphere", &sphere, &inside, n, d);
    }
    let torus = generate::torus(1.0, 0.3, 96, 32);
    let inside = [
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, -1.0, 0.05),
        Vec3::new(-0.8, 0.5, -0.1),
    ];
    check_closed("torus", &torus, &inside, 6, 3);
    // Huge and tiny scales, and far from the origin.
    for (s, off) in [
        (1e-4f32, Vec3::ZERO),
        (1e5, Vec3::ZERO),
        (1.0, Vec3::new(1e4, -2e4, 3e4)),
    ] {
        let m = scaled(&sphere, s, off);
        let inside: Vec<Vec3> = [Vec3::ZERO, Vec3::new(0.3, -0.2, 0.1)]
            .iter()
            .map(|p| *p * s + off)
            .collect();
        check_closed(&format!("icosphere x{s} +{off}"), &m, &inside, 6, 3);
    }
}
