//! Deep checks of an opened asset, beyond what `open` guarantees: the archive
//! checksum, every line-space bit recomputed, every leaf triangle overlapping
//! its cell and inside the bounds (exact walks are clipped to them), and the
//! tree the bake makes from the file's own triangles, so that no cell lacks a
//! triangle it touches (a missing one would be a missed hit). `lsbake verify`
//! and the tests run them.

use glam::DVec3;
use rayon::prelude::*;

use crate::format::Asset;
use crate::geom::{tri_box_overlap, triangle_is_valid};
use crate::linespace::MaskTable;
use crate::ntree::{self, Grid, CELL_MARGIN};

/// Runs every check; on success says what was checked.
pub fn verify(asset: &Asset) -> Result<String, String> {
    asset.verify_checksum()?;
    let v = asset.view();
    let h = v.header();
    let (n, wo) = (h.n, h.occupancy_words());
    let nn = n as usize;
    // Line spaces: the OR of the filled children's mask rows.
    let table = MaskTable::build(n);
    let expect = table.line_spaces(v.occupancy());
    if let Some(i) = expect.iter().zip(v.shafts()).position(|(a, b)| a != b) {
        return Err(format!(
            "line space of node {} differs from its children's masks (word {i})",
            i / h.shaft_words()
        ));
    }
    // Cell coordinates of every node, level by level, to check the leaves.
    let mut coords: Vec<[u32; 3]> = vec![[0; 3]];
    let mut leaf_coords = Vec::new();
    for (l, lv) in v.levels().iter().enumerate() {
        let mut next = Vec::new();
        for (k, node) in (lv.first..lv.first + lv.count).enumerate() {
            let occ = &v.occupancy()[node as usize * wo..(node as usize + 1) * wo];
            let mut any = false;
            for c in 0..nn * nn * nn {
                if occ[c / 32].bits >> (c % 32) & 1 != 0 {
                    any = true;
                    let p = coords[k];
                    next.push([
                        p[0] * n + (c % nn) as u32,
                        p[1] * n + ((c / nn) % nn) as u32,
                        p[2] * n + (c / (nn * nn)) as u32,
                    ]);
                }
            }
            if !any && l > 0 {
                return Err(format!("inner node {node} has no filled child"));
            }
        }
        if l + 1 == v.levels().len() {
            leaf_coords = next;
        } else {
            coords = next;
        }
    }
    let cell = h.root_size as f64 / (n as f64).powi(h.depth as i32);
    let root_min = DVec3::from(h.root_min.map(f64::from));
    let half = DVec3::splat(cell * 0.5 + h.root_size as f64 * CELL_MARGIN);
    let (lo, hi) = (
        glam::Vec3::from(h.bounds_min),
        glam::Vec3::from(h.bounds_max),
    );
    leaf_coords
        .par_iter()
        .enumerate()
        .try_for_each(|(leaf, c)| {
            let tris = &v.leaf_tris()
                [v.leaf_offsets()[leaf] as usize..v.leaf_offsets()[leaf + 1] as usize];
            if tris.is_empty() {
                return Err(format!("leaf {leaf} is empty"));
            }
            let center =
                root_min + (DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) + 0.5) * cell;
            for &t in tris {
                let tri = &v.triangles()[t as usize];
                let p: [glam::Vec3; 3] =
                    std::array::from_fn(|k| glam::Vec3::from_slice(&tri[3 * k..3 * k + 3]));
                if !triangle_is_valid(p) {
                    return Err(format!(
                        "leaf {leaf} lists triangle {t}, which is degenerate or not finite"
                    ));
                }
                if !p.iter().all(|x| x.cmpge(lo).all() && x.cmple(hi).all()) {
                    return Err(format!(
                        "leaf {leaf} lists triangle {t}, which lies outside the bounds"
                    ));
                }
                if !tri_box_overlap(center, half, p.map(|x| x.as_dvec3())) {
                    return Err(format!(
                        "leaf {leaf} lists triangle {t}, which does not overlap the leaf's cell"
                    ));
                }
            }
            Ok(())
        })?;
    // The root holds the bounds (§2), and the bounds every kept triangle,
    // listed or not: the walks never leave the root, brute force tests all.
    let (bmin, bmax) = (h.bounds_min.map(f64::from), h.bounds_max.map(f64::from));
    let (rmin, rsize) = (h.root_min.map(f64::from), f64::from(h.root_size));
    if !(0..3).all(|k| bmin[k] <= bmax[k] && rmin[k] <= bmin[k] && rmin[k] + rsize >= bmax[k]) {
        return Err("the root cube does not hold the bounds".into());
    }
    // Completeness: the tree is the one the bake builds over the file's valid
    // triangles (the bake stores the ones it drops as zeros, which are not);
    // with the soundness checks above, no other tree is valid.
    let mut kept = Vec::new();
    for (t, tri) in v.triangles().iter().enumerate() {
        let p: [glam::Vec3; 3] =
            std::array::from_fn(|k| glam::Vec3::from_slice(&tri[3 * k..3 * k + 3]));
        if triangle_is_valid(p) {
            if !p.iter().all(|x| x.cmpge(lo).all() && x.cmple(hi).all()) {
                return Err(format!("triangle {t} is kept but lies outside the bounds"));
            }
            kept.push(t as u32);
        }
    }
    let grid = Grid {
        root_min: glam::Vec3::from(h.root_min),
        root_size: h.root_size,
        n,
        depth: h.depth,
    };
    // A level of the rebuilt tree holds about as many references as the
    // file's leaves, never more but for rounding at enlarged faces: twice
    // that and more, it is not built on (the file may be hostile).
    let budget = 2 * h.leaf_refs as usize + 4096;
    let Some(tree) = ntree::build(grid, v.triangles(), &kept, budget, |_| {}) else {
        return Err(format!(
            "the file's triangles overlap more than twice as many cells as its {} leaf \
             references list (a cell lacks a triangle it touches)",
            h.leaf_refs
        ));
    };
    let differs = if tree.levels != v.levels() {
        Some("levels")
    } else if tree.children != v.children() {
        Some("children")
    } else if tree.occupancy != v.occupancy() {
        Some("occupancy")
    } else if tree.leaf_offsets != v.leaf_offsets()
        || !tree.leaf_offsets.windows(2).all(|w| {
            let r = w[0] as usize..w[1] as usize;
            let (mut a, mut b) = (
                tree.leaf_tris[r.clone()].to_vec(),
                v.leaf_tris()[r].to_vec(),
            );
            a.sort_unstable();
            b.sort_unstable();
            a == b
        })
    {
        // The spec leaves the order of a leaf's list open.
        Some("leaf lists")
    } else {
        None
    };
    if let Some(what) = differs {
        return Err(format!(
            "the tree's {what} differ from the tree the bake builds over the file's triangles \
             (a cell may lack a triangle it touches)"
        ));
    }
    Ok(format!(
        "checksum, {} line spaces, {} leaves, {} triangle references, the tree rebuilt",
        h.inner_nodes, h.leaves, h.leaf_refs
    ))
}
