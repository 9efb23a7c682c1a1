//! Deterministic procedural meshes for tests and benchmarks.
//!
//! Every generator returns a closed 2-manifold with shared vertices and
//! counter-clockwise (outward-facing) triangles, so tests can check watertight
//! traversal and inside/outside queries without external data.

use std::collections::HashMap;
use std::f32::consts::TAU;
use std::fmt::Write;

use glam::Vec3;

use super::TriMesh;

/// A unit sphere made by subdividing an icosahedron `subdivisions` times
/// (20·4^s triangles), with vertices shared between neighbouring triangles.
pub fn icosphere(subdivisions: u32) -> TriMesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut positions: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .map(|p| Vec3::from(p).normalize())
    .to_vec();
    let mut triangles = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        // Each edge's midpoint is made once, so neighbours share it.
        let mut midpoints = HashMap::new();
        let mut midpoint = |a: u32, b: u32| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let p = (positions[a as usize] + positions[b as usize]).normalize();
                positions.push(p);
                positions.len() as u32 - 1
            })
        };
        triangles = triangles
            .iter()
            .flat_map(|&[a, b, c]| {
                let (ab, bc, ca) = (midpoint(a, b), midpoint(b, c), midpoint(c, a));
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    TriMesh {
        positions: positions.iter().map(|p| p.to_array()).collect(),
        triangles,
    }
}

/// A torus around the z axis with tube centre radius `major` and tube radius
/// `minor`; segment counts below 3 are raised to 3.
pub fn torus(major: f32, minor: f32, seg_major: u32, seg_minor: u32) -> TriMesh {
    sweep(seg_major, seg_minor, |u, v| {
        let (su, cu) = (TAU * u).sin_cos();
        let (sv, cv) = (TAU * v).sin_cos();
        let ring = major + minor * cv;
        Vec3::new(ring * cu, ring * su, minor * sv)
    })
}

/// A tube of radius 0.3 around the (p, q) torus knot
/// ((2 + cos qφ) cos pφ, (2 + cos qφ) sin pφ, −sin qφ). With p and q coprime it
/// is one knotted tube; otherwise the curve repeats and the tube overlaps itself
/// (still a closed manifold). `p` and `q` below 1 are raised to 1, segment
/// counts below 3 to 3.
pub fn torus_knot(p: u32, q: u32, seg: u32, seg_tube: u32) -> TriMesh {
    const TUBE: f32 = 0.3;
    let (p, q) = (p.max(1) as f32, q.max(1) as f32);
    sweep(seg, seg_tube, |u, v| {
        let phi = TAU * u;
        let (sp, cp) = (p * phi).sin_cos();
        let (sq, cq) = (q * phi).sin_cos();
        let r = 2.0 + cq;
        let centre = Vec3::new(r * cp, r * sp, -sq);
        let dr = -q * sq;
        let tangent = Vec3::new(dr * cp - p * r * sp, dr * sp + p * r * cp, -q * cq).normalize();
        // The centre is never parallel to the tangent (which always has an
        // azimuthal part), so this frame is defined everywhere and periodic.
        let binormal = tangent.cross(centre).normalize();
        let normal = binormal.cross(tangent);
        let (st, ct) = (TAU * v).sin_cos();
        centre + TUBE * (ct * normal - st * binormal)
    })
}

/// A square of side 2 in the plane y = 0, centred on the origin and facing +y,
/// cut into `cells × cells` quads (at least 1).
pub fn plane(cells: u32) -> TriMesh {
    let c = cells.max(1);
    let positions = (0..=c)
        .flat_map(|i| (0..=c).map(move |j| (i, j)))
        .map(|(i, j)| {
            [
                2.0 * i as f32 / c as f32 - 1.0,
                0.0,
                2.0 * j as f32 / c as f32 - 1.0,
            ]
        })
        .collect();
    let index = |i: u32, j: u32| i * (c + 1) + j;
    let triangles = (0..c)
        .flat_map(|i| (0..c).map(move |j| (i, j)))
        .flat_map(|(i, j)| {
            let (a, b) = (index(i, j), index(i + 1, j));
            let (d, e) = (index(i + 1, j + 1), index(i, j + 1));
            [[a, e, d], [a, d, b]]
        })
        .collect();
    TriMesh {
        positions,
        triangles,
    }
}

/// Builds a closed grid over the doubly periodic parameter square [0,1)²; the
/// surface must face along ∂P/∂u × ∂P/∂v for the triangles to face outward.
fn sweep(seg_u: u32, seg_v: u32, point: impl Fn(f32, f32) -> Vec3) -> TriMesh {
    let (nu, nv) = (seg_u.max(3), seg_v.max(3));
    let positions = (0..nu)
        .flat_map(|i| (0..nv).map(move |j| (i, j)))
        .map(|(i, j)| point(i as f32 / nu as f32, j as f32 / nv as f32).to_array())
        .collect();
    let index = |i: u32, j: u32| (i % nu) * nv + j % nv;
    let triangles = (0..nu)
        .flat_map(|i| (0..nv).map(move |j| (i, j)))
        .flat_map(|(i, j)| {
            let (a, b) = (index(i, j), index(i + 1, j));
            let (c, d) = (index(i + 1, j + 1), index(i, j + 1));
            [[a, b, c], [a, c, d]]
        })
        .collect();
    TriMesh {
        positions,
        triangles,
    }
}

/// Writes a mesh as OBJ `v`/`f` lines. `{}` prints the shortest decimal that
/// parses back to the same f32, so loading the text gives the mesh back exactly.
pub fn to_obj(mesh: &TriMesh) -> String {
    let mut out = String::new();
    for [x, y, z] in &mesh.positions {
        let _ = writeln!(out, "v {x} {y} {z}");
    }
    for [a, b, c] in &mesh.triangles {
        let _ = writeln!(
            out,
            "f {} {} {}",
            u64::from(*a) + 1,
            u64::from(*b) + 1,
            u64::from(*c) + 1
        );
    }
    out
}
