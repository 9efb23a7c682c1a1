//! Every line-space bit against an independent test: a separating-axis test of
//! the shaft's convex hull (eight corner points) against each child box, and a
//! sampled one (segments between points of the two patches against the node's
//! triangles) that a set bit must cover.

mod common;

use common::*;
use glam::DVec3;
use linespace::linespace::{bit, face_axes, shaft_count, shaft_ends, MaskTable, PATCH_SHRINK};
use linespace::mesh::generate;

/// Corners of patch `p` of face `f` in cell units, shrunk like the baker's.
fn patch_corners(n: u32, f: usize, p: usize) -> [DVec3; 4] {
    let (a, (ua, va)) = (f / 2, face_axes(f / 2));
    let (i, j) = ((p % n as usize) as f64, (p / n as usize) as f64);
    let s = PATCH_SHRINK;
    let mut out = [DVec3::ZERO; 4];
    for (k, (du, dv)) in [(s, s), (1.0 - s, s), (s, 1.0 - s), (1.0 - s, 1.0 - s)]
        .into_iter()
        .enumerate()
    {
        out[k][a] = if f.is_multiple_of(2) { 0.0 } else { n as f64 };
        out[k][ua] = i + du;
        out[k][va] = j + dv;
    }
    out
}

/// Separation of a point set from a box along candidate axes: `Some(gap)` with
/// the largest gap found, `None` when no axis separates them (they intersect).
fn sat_gap(points: &[DVec3], lo: DVec3, hi: DVec3) -> Option<f64> {
    let box_pts: Vec<DVec3> = (0..8)
        .map(|k| {
            DVec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect();
    let mut dirs = vec![DVec3::X, DVec3::Y, DVec3::Z];
    for a in points {
        for b in points {
            let d = *b - *a;
            if d.length_squared() > 1e-18 {
                dirs.push(d);
            }
        }
    }
    let mut axes = vec![DVec3::X, DVec3::Y, DVec3::Z];
    for (i, a) in dirs.iter().enumerate() {
        for b in &dirs[i + 1..] {
            let c = a.cross(*b);
            if c.length_squared() > 1e-18 {
                axes.push(c.normalize());
            }
        }
    }
    let mut best: Option<f64> = None;
    for ax in axes {
        let (pmin, pmax) = points.iter().fold((f64::MAX, f64::MIN), |(l, h), p| {
            (l.min(p.dot(ax)), h.max(p.dot(ax)))
        });
        let (bmin, bmax) = box_pts.iter().fold((f64::MAX, f64::MIN), |(l, h), p| {
            (l.min(p.dot(ax)), h.max(p.dot(ax)))
        });
        let gap = (bmin - pmax).max(pmin - bmax);
        if gap > 0.0 {
            best = Some(best.map_or(gap, |b: f64| b.max(gap)));
        }
    }
    best
}

/// Per shaft and cell: `Some(true)` intersecting, `Some(false)` separated by
/// more than 1e-7, `None` touching (either answer is acceptable).
fn sat_matrix(n: u32) -> Vec<Vec<Option<bool>>> {
    let nn = n as usize;
    (0..shaft_count(n))
        .map(|s| {
            let (fa, pa, fb, pb) = shaft_ends(n, s);
            let mut pts = patch_corners(n, fa, pa).to_vec();
            pts.extend(patch_corners(n, fb, pb));
            (0..nn * nn * nn)
                .map(|c| {
                    let lo = DVec3::new(
                        (c % nn) as f64,
                        ((c / nn) % nn) as f64,
                        (c / (nn * nn)) as f64,
                    );
                    match sat_gap(&pts, lo, lo + DVec3::ONE) {
                        None => Some(true),
                        Some(gap) if gap > 1e-7 => Some(false),
                        Some(_) => None,
                    }
                })
                .collect()
        })
        .collect()
}

#[test]
fn line_space_bits_match_separating_axis_test() {
    let knot = generate::torus_knot(2, 3, 64, 8);
    for n in [2u32, 3] {
        let sat = sat_matrix(n);
        let table = MaskTable::build(n);
        let cells = (n * n * n) as usize;
        let mut ambiguous = 0;
        for (s, row) in sat.iter().enumerate() {
            for (c, want) in row.iter().enumerate() {
                let got = bit(table.row(c), s);
                match want {
                    Some(w) => assert_eq!(
                        got,
                        *w,
                        "n={n}: mask of shaft {s} {:?} and cell {c}",
                        shaft_ends(n, s)
                    ),
                    None => ambiguous += 1,
                }
            }
        }
        // Every node of a real bake: bit set iff some filled child meets the shaft.
        let asset = bake_mesh(&knot, n, 3);
        let v = asset.view();
        let (wo, ws) = (v.header().occupancy_words(), v.header().shaft_words());
        for node in 0..v.children().len() {
            let occ = &v.occupancy()[node * wo..(node + 1) * wo];
            let filled: Vec<usize> = (0..cells)
                .filter(|&c| occ[c / 32].bits >> (c % 32) & 1 != 0)
                .collect();
            let ls = &v.shafts()[node * ws..(node + 1) * ws];
            for (s, row) in sat.iter().enumerate() {
                let must = filled.iter().any(|&c| row[c] == Some(true));
                let may = filled.iter().any(|&c| row[c] != Some(false));
                let got = bit(ls, s);
                assert!(got == must || (got && may), "n={n} node {node} shaft {s}: bit {got}, independent test says {must} (may {may})");
            }
        }
        eprintln!("n={n}: table and {} node line spaces agree with the SAT test ({ambiguous} touching pairs)", v.children().len());
    }
}

#[test]
fn sampled_segments_through_geometry_have_their_bit_set() {
    // A small mesh, a coarse tree: every segment between random points of two
    // patches of a node that hits a triangle must find the shaft bit set.
    let m = generate::torus_knot(2, 3, 64, 8);
    for (n, depth) in [(3u32, 2u32), (4, 1)] {
        let asset = bake_mesh(&m, n, depth);
        let v = asset.view();
        let h = v.header();
        let ws = h.shaft_words();
        let tracer_tris: Vec<[f32; 9]> = v.triangles().to_vec();
        let root = DVec3::from(h.root_min.map(f64::from));
        let size = h.root_size as f64;
        let mut rng = Rng(7 + n as u64);
        let mut checked = 0;
        // Root node only (node 0): its box is the root cube.
        for _ in 0..20000 {
            let (fa, fb) = loop {
                let (a, b) = (rng.below(6), rng.below(6));
                if a != b {
                    break (a, b);
                }
            };
            let nn = n as usize;
            let (pa, pb) = (rng.below(nn * nn), rng.below(nn * nn));
            let point = |rng: &mut Rng, f: usize, p: usize| {
                let c = patch_corners(n, f, p);
                let (s, t) = (rng.f32() as f64, rng.f32() as f64);
                let q = c[0] + (c[1] - c[0]) * s + (c[2] - c[0]) * t;
                root + q * (size / n as f64)
            };
            let (a, b) = (point(&mut rng, fa, pa), point(&mut rng, fb, pb));
            let o = a.as_vec3();
            let d = (b - a).as_vec3();
            let Ok(pr) = linespace::geom::Prepared::new(o, d) else {
                continue;
            };
            let hit = tracer_tris
                .iter()
                .any(|t| pr.intersect(t, 0.0, pr.to_internal_t(1.0)).is_some());
            if hit {
                let s = linespace::linespace::shaft_index(n, fa, pa, fb, pb);
                assert!(
                    bit(&v.shafts()[..ws], s),
                    "n={n}: segment {a:?}-{b:?} hits geometry but shaft {s} is empty"
                );
                checked += 1;
            }
        }
        eprintln!("n={n} d={depth}: {checked} geometry-hitting segments, all with their bit set");
        assert!(checked > 100);
    }
}
