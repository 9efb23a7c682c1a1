//! Deep checks of an opened asset, beyond what `open` guarantees: the archive
//! checksum, every line-space bit recomputed, every leaf triangle overlapping
//! its cell and inside the bounds (exact walks are clipped to them). `lsbake verify` and the tests run them.

use glam::DVec3;
use rayon::prelude::*;

use crate::format::Asset;
use crate::geom::{tri_box_overlap, triangle_is_valid};
use crate::linespace::MaskTable;
use crate::ntree::CELL_MARGIN;

/// Runs every check; on success says what was checked.
pub fn verify(asset: &Asset) -> Result<String, String> {
    asset.verify_checksum()?;
    let v = asset.view();
    let h = v.header;
    let (n, wo) = (h.n, h.occupancy_words());
    let nn = n as usize;
    // Line spaces: the OR of the filled children's mask rows.
    let table = MaskTable::build(n);
    let expect = table.line_spaces(v.occupancy);
    if let Some(i) = expect.iter().zip(v.shafts).position(|(a, b)| a != b) {
        return Err(format!(
            "line space of node {} differs from its children's masks (word {i})",
            i / h.shaft_words()
        ));
    }
    // Cell coordinates of every node, level by level, to check the leaves.
    let mut coords: Vec<[u32; 3]> = vec![[0; 3]];
    let mut leaf_coords = Vec::new();
    for (l, lv) in v.levels.iter().enumerate() {
        let mut next = Vec::new();
        for (k, node) in (lv.first..lv.first + lv.count).enumerate() {
            let occ = &v.occupancy[node as usize * wo..(node as usize + 1) * wo];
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
        if l + 1 == v.levels.len() {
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
            let tris =
                &v.leaf_tris[v.leaf_offsets[leaf] as usize..v.leaf_offsets[leaf + 1] as usize];
            if tris.is_empty() {
                return Err(format!("leaf {leaf} is empty"));
            }
            let center =
                root_min + (DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) + 0.5) * cell;
            for &t in tris {
                let tri = &v.triangles[t as usize];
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
    Ok(format!(
        "checksum, {} line spaces, {} leaves, {} triangle references",
        h.inner_nodes, h.leaves, h.leaf_refs
    ))
}
