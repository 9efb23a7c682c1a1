//! The N-tree: a cubic root cut into `n³` children per node, `depth` levels of
//! inner nodes, leaves holding triangle lists. A child exists only when a
//! triangle truly overlaps it (exact triangle/box test), so empty space costs
//! nothing.

use std::sync::atomic::{AtomicUsize, Ordering};

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::format::{occupancy_words, LevelRange, OccWord};
use crate::geom::tri_box_overlap;

/// How much every cell is enlarged, as a fraction of the root size, when
/// triangles are assigned to it. The tracer's cell and patch arithmetic in f32
/// is off by a few ulps of the root size; a triangle within this distance of a
/// cell is listed in it, so a ray that the tracer's rounding steps into a
/// neighbouring cell still meets it (see the spec's "Robustness").
pub const CELL_MARGIN: f64 = 1.0 / 65536.0;

/// Triangles of one node that one thread tests; a node holding more is
/// split among the threads.
const SPLIT: usize = 1 << 16;

/// The tree's topology and leaf lists, in the file's record layout.
#[derive(Debug, Default)]
pub struct NTree {
    pub n: u32,
    pub depth: u32,
    pub levels: Vec<LevelRange>,
    pub children: Vec<u32>,
    pub occupancy: Vec<OccWord>,
    pub leaf_offsets: Vec<u32>,
    pub leaf_tris: Vec<u32>,
}

/// Root cube and subdivision parameters.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    pub root_min: Vec3,
    pub root_size: f32,
    pub n: u32,
    pub depth: u32,
}

impl Grid {
    /// Edge length of a cell at `level` (level 0 = the root's children).
    pub fn cell_size(&self, level: u32) -> f64 {
        self.root_size as f64 / (self.n as f64).powi(level as i32 + 1)
    }
}

/// Builds the tree over `tris` (vertices per triangle); `kept` lists the
/// triangles to insert. `on_level` is called after each level is done.
/// `None` once a level holds more than `max_refs` (node, triangle) overlaps,
/// so that the work stays bounded whatever the triangles span. The
/// children's enlarged cells cover their parent's, so a level holds no more
/// overlaps than the next, up to the `f64` test's rounding where a triangle
/// only touches an enlarged face.
pub fn build(
    grid: Grid,
    tris: &[[f32; 9]],
    kept: &[u32],
    max_refs: usize,
    mut on_level: impl FnMut(u32),
) -> Option<NTree> {
    let n = grid.n;
    let wo = occupancy_words(n);
    let mut tree = NTree {
        n,
        depth: grid.depth,
        ..Default::default()
    };
    // Current level's nodes: integer coordinates (in the level's node grid) and
    // triangle lists (CSR).
    let mut coords: Vec<[u32; 3]> = vec![[0, 0, 0]];
    let mut offsets: Vec<usize> = vec![0, kept.len()];
    let mut list: Vec<u32> = kept.to_vec();
    let root_min = grid.root_min.as_dvec3();
    for level in 0..grid.depth {
        let first = tree.children.len() as u32;
        tree.levels.push(LevelRange {
            first,
            count: coords.len() as u32,
        });
        let cs = grid.cell_size(level);
        let margin = grid.root_size as f64 * CELL_MARGIN;
        // Per node, the (child, triangle) pairs of its overlaps, sorted (each
        // node's own: the nodes are in order already, and 8 bytes a pair
        // with no concatenation keep the largest level's build small); past
        // the budget, the remaining nodes are not expanded.
        let made = AtomicUsize::new(0);
        let pairs: Vec<Vec<(u32, u32)>> = (0..coords.len())
            .into_par_iter()
            .map(|node| {
                let base = coords[node].map(|c| c * n);
                let pairs_of = |ts: &[u32]| {
                    let mut keys = Vec::new();
                    for &t in ts {
                        if made.load(Ordering::Relaxed) + keys.len() > max_refs {
                            break;
                        }
                        keys.extend(
                            overlaps(root_min, cs, margin, n, base, &tris[t as usize])
                                .map(|child| (child as u32, t)),
                        );
                    }
                    made.fetch_add(keys.len(), Ordering::Relaxed);
                    keys
                };
                let ts = &list[offsets[node]..offsets[node + 1]];
                if ts.len() <= SPLIT {
                    let mut keys = pairs_of(ts);
                    keys.sort_unstable();
                    return keys;
                }
                // A node of many triangles (the root above all) is shared
                // among the threads; each part is freed as it is copied.
                let parts: Vec<Vec<(u32, u32)>> = ts.par_chunks(SPLIT).map(pairs_of).collect();
                let mut keys = Vec::with_capacity(parts.iter().map(Vec::len).sum());
                for part in parts {
                    keys.extend_from_slice(&part);
                }
                keys.par_sort_unstable();
                keys
            })
            .collect();
        let made = made.load(Ordering::Relaxed);
        if made > max_refs {
            return None;
        }
        // Walk runs of equal children: each is a filled child and its
        // triangles.
        let last = level + 1 == grid.depth;
        let mut next_coords = Vec::new();
        let mut next_offsets = vec![0usize];
        let mut next_list = Vec::with_capacity(made);
        let mut occ = vec![OccWord::default(); coords.len() * wo];
        let mut filled = vec![0u32; coords.len()];
        for (node, keys) in pairs.into_iter().enumerate() {
            let mut i = 0;
            while i < keys.len() {
                let child = keys[i].0 as usize;
                while i < keys.len() && keys[i].0 as usize == child {
                    next_list.push(keys[i].1);
                    i += 1;
                }
                next_offsets.push(next_list.len());
                occ[node * wo + child / 32].bits |= 1 << (child % 32);
                filled[node] += 1;
                let c = coords[node];
                let nn = n as usize;
                next_coords.push([
                    c[0] * n + (child % nn) as u32,
                    c[1] * n + ((child / nn) % nn) as u32,
                    c[2] * n + (child / (nn * nn)) as u32,
                ]);
            }
        }
        // First-child indices and ranks.
        let mut child_base = if last { 0 } else { first + coords.len() as u32 };
        for node in 0..coords.len() {
            tree.children.push(child_base);
            child_base += filled[node];
            let mut rank = 0;
            for w in &mut occ[node * wo..(node + 1) * wo] {
                w.rank = rank;
                rank += w.bits.count_ones();
            }
        }
        tree.occupancy.extend_from_slice(&occ);
        if last {
            tree.leaf_offsets = next_offsets.iter().map(|&o| o as u32).collect();
            tree.leaf_tris = next_list;
        } else {
            coords = next_coords;
            offsets = next_offsets;
            list = next_list;
        }
        on_level(level);
    }
    Some(tree)
}

/// Per level, about how many (cell, triangle) references a build of `kept`
/// makes, from each triangle's shape: the columns of cells along the axis
/// `w` its normal points most along that its projection touches (the
/// projection widened by a cell: area, extents and a cell), times the cells
/// of a column it crosses (its plane's rise across a widened cell, or its
/// own extent along `w`, plus one). An expectation over where the grid
/// falls, quadratic in a triangle's size as its references are.
pub fn refs_per_level(grid: Grid, tris: &[[f32; 9]], kept: &[u32]) -> Vec<f64> {
    let margin = grid.root_size as f64 * CELL_MARGIN;
    (0..grid.depth)
        .map(|level| {
            let cs = grid.cell_size(level);
            let s = cs + 2.0 * margin;
            let cells = f64::from(grid.n).powi(level as i32 + 1);
            kept.par_iter()
                .map(|&t| {
                    let v = &tris[t as usize];
                    let v: [DVec3; 3] = std::array::from_fn(|k| {
                        DVec3::new(v[3 * k].into(), v[3 * k + 1].into(), v[3 * k + 2].into())
                    });
                    let a = (v[1] - v[0]).cross(v[2] - v[0]).abs();
                    let ext = v[0].max(v[1]).max(v[2]) - v[0].min(v[1]).min(v[2]);
                    let w = if a.x >= a.y && a.x >= a.z {
                        0
                    } else if a.y >= a.z {
                        1
                    } else {
                        2
                    };
                    let (p, q) = ((w + 1) % 3, (w + 2) % 3);
                    let columns = (0.5 * a[w] + s * (ext[p] + ext[q]) + s * s) / (cs * cs);
                    let along = ((a[p] + a[q]) / a[w] * s).min(ext[w]) + 2.0 * margin;
                    columns.min(cells * cells) * (along / cs + 1.0).min(cells)
                })
                .sum()
        })
        .collect()
}

/// The children of the node at `base` (child-grid coordinates of its first
/// child) that a triangle overlaps.
fn overlaps(
    root_min: DVec3,
    cs: f64,
    margin: f64,
    n: u32,
    base: [u32; 3],
    tri: &[f32; 9],
) -> impl Iterator<Item = usize> {
    let v: [DVec3; 3] = std::array::from_fn(|k| {
        DVec3::new(
            tri[3 * k] as f64,
            tri[3 * k + 1] as f64,
            tri[3 * k + 2] as f64,
        )
    });
    let lo = v[0].min(v[1]).min(v[2]);
    let hi = v[0].max(v[1]).max(v[2]);
    // Candidate child range from the triangle's bounds, clamped to the node.
    let range = |k: usize| {
        let a = ((lo[k] - margin - root_min[k]) / cs).floor() as i64 - base[k] as i64;
        let b = ((hi[k] + margin - root_min[k]) / cs).floor() as i64 - base[k] as i64;
        (a.max(0) as u32, b.min(n as i64 - 1))
    };
    let (x0, x1) = range(0);
    let (y0, y1) = range(1);
    let (z0, z1) = range(2);
    let half = DVec3::splat(cs * 0.5 + margin);
    let mut out = Vec::new();
    for z in z0 as i64..=z1 {
        for y in y0 as i64..=y1 {
            for x in x0 as i64..=x1 {
                let g = DVec3::new(
                    (base[0] as i64 + x) as f64,
                    (base[1] as i64 + y) as f64,
                    (base[2] as i64 + z) as f64,
                );
                let center = root_min + (g + 0.5) * cs;
                if tri_box_overlap(center, half, v) {
                    out.push(x as usize + n as usize * (y as usize + n as usize * z as usize));
                }
            }
        }
    }
    out.into_iter()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One triangle across the root of a 2^20-cell-per-axis grid overlaps
    /// about 2^41 leaf cells; a budget stops the build within it.
    #[test]
    fn a_budget_bounds_the_build_whatever_a_triangle_spans() {
        let grid = Grid {
            root_min: Vec3::splat(-1.0),
            root_size: 2.0,
            n: 16,
            depth: 5,
        };
        let across = [[-1.0, -1.0, 0.1, 1.0, -1.0, 0.1, 0.0, 1.0, 0.1]];
        // Unbounded, this would not end: the level past the budget is not
        // expanded.
        assert!(build(grid, &across, &[0], 100_000, |_| {}).is_none());
        // A tree within the budget is built whole.
        let small = Grid { depth: 2, ..grid };
        let tree = build(small, &across, &[0], 100_000, |_| {}).unwrap();
        assert_eq!(tree.leaf_offsets.len() - 1, tree.leaf_tris.len());
        assert!(build(small, &across, &[0], tree.leaf_tris.len() - 1, |_| {}).is_none());
    }

    /// The estimate that sizes a bake's memory follows real builds at every
    /// level, from triangles far smaller than a cell to ones across the
    /// root, tilted and along the axes.
    #[test]
    fn reference_estimates_follow_real_builds() {
        let big = [
            [-0.9, -0.8, -0.7, 0.9, -0.2, 0.1, -0.3, 0.8, 0.6],
            [-0.9, -0.9, 0.2, 0.9, -0.9, 0.2, 0.0, 0.9, 0.2],
        ];
        let sphere = |subdivisions| {
            let tris = crate::mesh::generate::icosphere(subdivisions).corners();
            tris.into_iter()
                .map(|t| t.map(|c| 0.9 * c))
                .collect::<Vec<_>>()
        };
        let (coarse, fine) = (sphere(3), sphere(6));
        let shapes = [
            ("two big", &big[..], &[(4, 2), (6, 3), (8, 3), (16, 2)][..]),
            (
                "a coarse sphere's",
                &coarse,
                &[(4, 2), (6, 3), (8, 3), (16, 2)],
            ),
            ("a fine sphere's", &fine, &[(2, 2), (4, 2), (6, 2)]),
        ];
        for (what, tris, grids) in shapes {
            let kept: Vec<u32> = (0..tris.len() as u32).collect();
            for &(n, depth) in grids {
                let grid = Grid {
                    root_min: Vec3::splat(-1.0),
                    root_size: 2.0,
                    n,
                    depth,
                };
                let estimates = refs_per_level(grid, tris, &kept);
                // Level l's references are the leaves' of a tree l + 1 deep.
                for (l, est) in estimates.into_iter().enumerate() {
                    let d = Grid {
                        depth: l as u32 + 1,
                        ..grid
                    };
                    let real = build(d, tris, &kept, usize::MAX, |_| {}).unwrap();
                    let real = real.leaf_tris.len() as f64;
                    assert!(
                        est >= 0.9 * real && est <= 1.4 * real,
                        "{what} triangles at {n}, level {l} of {depth}: {est:.0} estimated, {real} built"
                    );
                }
            }
        }
    }
}
