//! Mesh → N-tree → line spaces → `.lsb` bytes, with a report of what it built.

use std::path::Path;
use std::time::Instant;

use glam::{DVec3, Vec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::format::{
    self, occupancy_words, AssetData, AssetView, Header, NodeWords, MAX_DEPTH, MAX_N,
    MAX_RESOLUTION, MIN_N,
};
use crate::geom::triangle_is_valid;
use crate::linespace::{shaft_count, shaft_words, MaskTable};
use crate::mesh::TriMesh;
use crate::ntree::{self, Grid};

/// Subdivision parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Params {
    /// Children per axis of every inner node (2..=16).
    pub n: u32,
    /// Levels of inner nodes (1..=8).
    pub depth: u32,
}

impl Default for Params {
    /// The setting of the thesis experiments.
    fn default() -> Self {
        Params { n: 6, depth: 3 }
    }
}

/// Why a bake was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BakeError {
    #[error("{0}")]
    BadParams(String),
    #[error("the mesh has no usable triangle ({source_triangles} {}, all degenerate or not finite)",
        if *source_triangles == 1 { "triangle" } else { "triangles" })]
    NoTriangles { source_triangles: usize },
    #[error("n = {n}, depth = {depth} needs about {} of memory, more than the {} available; lower n or depth",
        distinct_bytes(*estimate, *available).0, distinct_bytes(*estimate, *available).1)]
    TooMuchMemory {
        n: u32,
        depth: u32,
        estimate: u64,
        available: u64,
    },
    #[error("the asset would need about {} but format 1.x archives hold at most {} (rkyv's 32-bit offsets); lower n or depth, or split the mesh",
        human_bytes(*bytes), human_bytes(format::MAX_ARCHIVE_BYTES))]
    TooLarge { bytes: u64 },
    #[error(
        "more than {} {what}: 32-bit indices address no more; lower n or depth, or split the mesh",
        u32::MAX
    )]
    TooManyIndices { what: &'static str },
    #[error("the mesh spans {extent:e}, more than the {MAX_EXTENT:e} the f32 traversal is checked for; remove far-away vertices or split the mesh")]
    TooWide { extent: f64 },
    #[error("serialising the asset failed: {0}")]
    Serialize(String),
    /// A defect of the baker: its arrays fail the checks a file's pass.
    #[error("the baked arrays are inconsistent: {0}")]
    Inconsistent(String),
}

/// What a bake built, and how long each phase took.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub params: Params,
    pub source_triangles: usize,
    pub kept_triangles: usize,
    pub dropped_degenerate: usize,
    pub dropped_nonfinite: usize,
    /// Inner nodes per level, root first.
    pub nodes_per_level: Vec<u32>,
    /// Fraction of shaft bits set, per level.
    pub filled_shaft_ratio: Vec<f64>,
    pub leaves: usize,
    pub leaf_refs: usize,
    /// Bytes per section (as a file's section table gives them) and of the
    /// whole file (0 for [`bake_in_memory`]).
    pub section_bytes: Vec<(String, u64)>,
    pub file_bytes: u64,
    /// The memory the bake expected to allocate beyond its triangles (see
    /// `estimate_memory`), checked against what was available.
    pub estimated_peak_bytes: u64,
    pub seconds: Timings,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    pub prepare: f64,
    pub tree: f64,
    pub mask_table: f64,
    pub line_spaces: f64,
    pub serialize: f64,
    pub total: f64,
}

pub fn check_params(p: Params) -> Result<(), BakeError> {
    if !(MIN_N..=MAX_N).contains(&p.n) {
        return Err(BakeError::BadParams(format!(
            "n = {} must be in {MIN_N}..={MAX_N}",
            p.n
        )));
    }
    if !(1..=MAX_DEPTH).contains(&p.depth) {
        return Err(BakeError::BadParams(format!(
            "depth = {} must be in 1..={MAX_DEPTH}",
            p.depth
        )));
    }
    if (p.n as u64).pow(p.depth) > MAX_RESOLUTION {
        return Err(BakeError::BadParams(format!(
            "n^depth = {}^{} exceeds the leaf grid limit {MAX_RESOLUTION} per axis",
            p.n, p.depth
        )));
    }
    Ok(())
}

/// An upper-end estimate of the memory a bake still allocates once its
/// triangles and their index list are in place: the tree and line spaces,
/// and the largest level's build (its (child, triangle) pairs beside the
/// lists they come from and go to), or for a file its archive and that
/// archive's copy. A level's references are [`ntree::refs_per_level`]'s
/// expectation plus a quarter (its test finds it within 0.95–1.28× of real
/// builds at every level).
fn estimate_memory(tris: &[[f32; 9]], kept: &[u32], grid: Grid, file: bool) -> u64 {
    let n = grid.n;
    let node_bytes = 4.0 + occupancy_words(n) as f64 * 8.0 + shaft_words(n) as f64 * 4.0;
    let (mut nodes, mut tree, mut build) = (1.0f64, 0.0f64, 0.0f64);
    let mut refs = kept.len() as f64;
    for (level, next) in ntree::refs_per_level(grid, tris, kept)
        .into_iter()
        .enumerate()
    {
        let next = 1.25 * next;
        tree += nodes * node_bytes;
        // Filled children: at most one per reference, and no more than
        // the level's cells.
        let filled = next.min(f64::from(n).powi(3 * (level as i32 + 1)));
        // Pairs 8 B (their vectors' capacity up to twice that, kept until
        // read), a vector per node, the next list 4, and per filled child
        // its offset and coordinates 20.
        build = build.max(refs * 4.0 + nodes * 32.0 + next * (16.0 + 4.0) + filled * 20.0);
        nodes = filled;
        refs = next;
    }
    let tris_bytes = tris.len() as f64 * 36.0;
    let leaves = refs * 8.0;
    let archive = if file {
        2.0 * (tris_bytes + tree + leaves)
    } else {
        0.0
    };
    (MaskTable::bytes(n) as f64 + tree + build.max(leaves + archive)) as u64
}

/// Memory the system reports as available (Linux `MemAvailable`), if known.
pub fn available_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The widest mesh baked (2^40 ≈ 1.1e12 units): the tracer's stepping in f32
/// keeps its error bounds for root sizes up to this (the stress tests cover
/// it); wider meshes are refused rather than traced wrongly.
pub const MAX_EXTENT: f64 = (1u64 << 40) as f64;

/// The source content hash stored in a baked file: XXH3-128 of the file's
/// bytes, streamed through a small buffer (a cache check on every run should
/// not copy the whole source into fresh memory first: that took twice as
/// long as hashing it), followed for glTF by the buffers it keeps in other
/// files (a `.gltf`'s `.bin`), so that editing those makes a bake stale too.
pub fn source_hash(path: &Path) -> std::io::Result<[u8; 16]> {
    use std::io::Read;
    let mut file = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 1 << 18];
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    loop {
        match file.read(&mut buf) {
            Ok(0) => break,
            Ok(k) => h.update(&buf[..k]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    if crate::mesh::is_gltf(path) {
        for data in crate::mesh::gltf::external_buffers(path).map_err(std::io::Error::other)? {
            h.update(&data);
        }
    }
    Ok(h.digest128().to_le_bytes())
}

/// Bakes a mesh into `.lsb` bytes. `on_phase` hears the name of each phase as
/// it starts (for progress display).
pub fn bake(
    mesh: &TriMesh,
    p: Params,
    source_hash: [u8; 16],
    on_phase: &mut dyn FnMut(&str),
) -> Result<(Vec<u8>, Report), BakeError> {
    let t = Instant::now();
    let triangles = mesh.corners();
    let gather = t.elapsed().as_secs_f64();
    let (baked, mut report) = build(triangles, p, source_hash, true, on_phase)?;
    report.seconds.prepare += gather;
    report.seconds.total += gather;
    on_phase("writing");
    let t = Instant::now();
    let bytes = format::write_bytes(baked.header, &baked.data).map_err(BakeError::Serialize)?;
    report.seconds.serialize = t.elapsed().as_secs_f64();
    report.seconds.total += report.seconds.serialize;
    report.file_bytes = bytes.len() as u64;
    Ok((bytes, report))
}

/// Bakes triangles (nine coordinates each; non-finite or degenerate ones
/// are dropped) into a line space that is walked in memory, never written:
/// not bound by the size of a file's archive, only by 32-bit indices. (The
/// global baseline: one line space over a whole flattened scene.)
pub fn bake_in_memory(
    triangles: Vec<[f32; 9]>,
    p: Params,
    on_phase: &mut dyn FnMut(&str),
) -> Result<(Baked, Report), BakeError> {
    build(triangles, p, [0; 16], false, on_phase)
}

/// An asset baked in memory: the arrays of a file and a header with what a
/// walk reads (parameters, root, bounds, frame offset and counts); the
/// fields that describe a file (magic, version, archive, sections,
/// checksums) are left zero.
///
/// Its fields are private, and its index arrays are checked as a file's are
/// when it is made (see [`AssetView`]).
pub struct Baked {
    header: Header,
    data: AssetData,
    words: NodeWords,
}

impl Baked {
    pub fn header(&self) -> &Header {
        &self.header
    }

    pub fn data(&self) -> &AssetData {
        &self.data
    }

    pub fn view(&self) -> AssetView<'_> {
        self.data.view(&self.header, self.words)
    }

    /// The arrays' bytes: what a file of it would hold, less its header,
    /// rkyv's root record and padding.
    pub fn bytes(&self) -> u64 {
        self.data.section_bytes().iter().sum::<u64>()
            + std::mem::size_of_val(self.data.levels.as_slice()) as u64
    }
}

/// The vertices of a triangle's nine coordinates.
fn vertices(t: &[f32; 9]) -> [Vec3; 3] {
    std::array::from_fn(|k| Vec3::new(t[3 * k], t[3 * k + 1], t[3 * k + 2]))
}

/// [`bake`] and [`bake_in_memory`]: `file` says whether the asset must fit a
/// file's archive (the report's `file_bytes` is then the caller's to set).
fn build(
    mut triangles: Vec<[f32; 9]>,
    p: Params,
    source_hash: [u8; 16],
    file: bool,
    on_phase: &mut dyn FnMut(&str),
) -> Result<(Baked, Report), BakeError> {
    check_params(p)?;
    let t_all = Instant::now();
    let mut seconds = Timings::default();
    on_phase("preparing triangles");
    let t = Instant::now();
    let source_count = triangles.len();
    if source_count > u32::MAX as usize {
        return Err(BakeError::TooManyIndices { what: "triangles" });
    }
    let mut dropped_degenerate = 0;
    let mut dropped_nonfinite = 0;
    let mut kept = Vec::with_capacity(source_count);
    for (i, tri) in triangles.iter().enumerate() {
        let v = vertices(tri);
        if triangle_is_valid(v) {
            kept.push(i as u32);
        } else if v.iter().all(|p| p.is_finite()) {
            dropped_degenerate += 1;
        } else {
            dropped_nonfinite += 1;
        }
    }
    if kept.is_empty() {
        return Err(BakeError::NoTriangles {
            source_triangles: source_count,
        });
    }
    // The triangles alone may not fit an archive: refuse before any work.
    let tri_bytes = source_count as u64 * 36;
    if file && tri_bytes > format::MAX_ARCHIVE_BYTES {
        return Err(BakeError::TooLarge { bytes: tri_bytes });
    }
    let (lo, hi) = kept
        .par_iter()
        .map(|&i| {
            let v = vertices(&triangles[i as usize]);
            (v[0].min(v[1]).min(v[2]), v[0].max(v[1]).max(v[2]))
        })
        .reduce(
            || (Vec3::INFINITY, Vec3::NEG_INFINITY),
            |a, b| (a.0.min(b.0), a.1.max(b.1)),
        );
    let offset = frame_offset(lo, hi);
    // In place: kept triangles moved by the offset, dropped ones zero.
    triangles.par_iter_mut().for_each(|t| {
        let v = vertices(t);
        *t = if triangle_is_valid(v) {
            let mut out = [0.0; 9];
            for k in 0..3 {
                out[3 * k..3 * k + 3].copy_from_slice(&(v[k] - offset).to_array());
            }
            out
        } else {
            [0.0; 9]
        };
    });
    let (lo, hi) = (lo - offset, hi - offset);
    let extent = (hi.as_dvec3() - lo.as_dvec3()).max_element();
    if !(extent <= MAX_EXTENT) {
        return Err(BakeError::TooWide { extent });
    }
    let (root_min, root_size) = root_cube(lo, hi);
    let grid = Grid {
        root_min,
        root_size,
        n: p.n,
        depth: p.depth,
    };
    let estimate = estimate_memory(&triangles, &kept, grid, file);
    if let Some(available) = available_memory() {
        if estimate > available {
            return Err(BakeError::TooMuchMemory {
                n: p.n,
                depth: p.depth,
                estimate,
                available,
            });
        }
    }
    seconds.prepare = t.elapsed().as_secs_f64();

    on_phase("building the N-tree");
    let t = Instant::now();
    // More references than an archive can hold (or indices address) are
    // refused as they appear.
    let max_refs = if file {
        (format::MAX_ARCHIVE_BYTES / 4) as usize
    } else {
        u32::MAX as usize
    };
    let Some(tree) = ntree::build(grid, &triangles, &kept, max_refs, |_| {}) else {
        return Err(if file {
            BakeError::TooLarge {
                bytes: 4 * max_refs as u64 + tri_bytes,
            }
        } else {
            BakeError::TooManyIndices {
                what: "leaf references",
            }
        });
    };
    drop(kept);
    // Nodes are numbered in 32 bits too (unreachable within an archive).
    if tree.children.len() > u32::MAX as usize {
        return Err(BakeError::TooManyIndices {
            what: "inner nodes",
        });
    }
    seconds.tree = t.elapsed().as_secs_f64();
    // Every array's size is known now; refuse before the line spaces.
    let nodes = tree.children.len() as u64;
    let archive = 4 * nodes
        + 8 * tree.occupancy.len() as u64
        + 4 * shaft_words(p.n) as u64 * nodes
        + 4 * (tree.leaf_offsets.len() + tree.leaf_tris.len()) as u64
        + tri_bytes
        + 4096;
    if file && archive > format::MAX_ARCHIVE_BYTES {
        return Err(BakeError::TooLarge { bytes: archive });
    }

    on_phase("building the shaft mask table");
    let t = Instant::now();
    let table = MaskTable::build(p.n);
    seconds.mask_table = t.elapsed().as_secs_f64();

    on_phase("building line spaces");
    let t = Instant::now();
    let shafts = table.line_spaces(&tree.occupancy);
    let ws = shaft_words(p.n);
    let filled_shaft_ratio = tree
        .levels
        .iter()
        .map(|lv| {
            let words = &shafts[lv.first as usize * ws..(lv.first + lv.count) as usize * ws];
            let set: u64 = words.par_iter().map(|w| w.count_ones() as u64).sum();
            set as f64 / (lv.count as f64 * shaft_count(p.n) as f64)
        })
        .collect();
    seconds.line_spaces = t.elapsed().as_secs_f64();

    let data = AssetData {
        levels: tree.levels,
        children: tree.children,
        occupancy: tree.occupancy,
        shafts,
        leaf_offsets: tree.leaf_offsets,
        leaf_tris: tree.leaf_tris,
        triangles,
    };
    let mut header: Header = bytemuck::Zeroable::zeroed();
    header.n = p.n;
    header.depth = p.depth;
    header.root_min = root_min.to_array();
    header.root_size = root_size;
    header.bounds_min = lo.to_array();
    header.bounds_max = hi.to_array();
    header.frame_offset = offset.as_dvec3().to_array();
    header.source_hash = source_hash;
    let header = data.counted(header);
    seconds.total = t_all.elapsed().as_secs_f64();
    let report = Report {
        params: p,
        source_triangles: source_count,
        kept_triangles: source_count - dropped_degenerate - dropped_nonfinite,
        dropped_degenerate,
        dropped_nonfinite,
        nodes_per_level: data.levels.iter().map(|l| l.count).collect(),
        filled_shaft_ratio,
        leaves: data.leaf_offsets.len() - 1,
        leaf_refs: data.leaf_tris.len(),
        section_bytes: format::SECTION_NAMES
            .iter()
            .zip(data.section_bytes())
            .map(|(name, len)| (name.to_string(), len))
            .collect(),
        file_bytes: 0,
        estimated_peak_bytes: estimate,
        seconds,
    };
    let words = NodeWords::of(&header);
    let baked = Baked {
        header,
        data,
        words,
    };
    baked
        .view()
        .check_indices()
        .map_err(BakeError::Inconsistent)?;
    Ok((baked, report))
}

/// A translation that brings a mesh far from the origin near it *exactly*:
/// per axis, when all coordinates lie in `[q/2, 2q]` for `q` the one nearest
/// zero, `v − q` is exact (Sterbenz), so the local triangles are the source
/// triangles moved, not rounded. A mesh already near the origin is not moved.
fn frame_offset(lo: Vec3, hi: Vec3) -> Vec3 {
    Vec3::from(std::array::from_fn(|k| {
        let (l, h) = (lo[k], hi[k]);
        if l > 0.0 && h <= 2.0 * l {
            l
        } else if h < 0.0 && l >= 2.0 * h {
            h
        } else {
            0.0
        }
    }))
}

/// The cubic root box: the bounds' centre, the longest extent plus a little,
/// so that no triangle lies on the root's faces after rounding.
fn root_cube(lo: Vec3, hi: Vec3) -> (Vec3, f32) {
    let (lo, hi) = (lo.as_dvec3(), hi.as_dvec3());
    let extent = (hi - lo).max_element();
    let size = extent * (1.0 + 1.0 / 1024.0) + f64::from(f32::MIN_POSITIVE);
    let center = (lo + hi) * 0.5;
    // Rounding to f32 must not shrink the cube below the bounds.
    let mut min = (center - DVec3::splat(size * 0.5)).as_vec3();
    for k in 0..3 {
        while min[k] as f64 > lo[k] {
            min[k] = min[k].next_down();
        }
    }
    let mut s = size as f32;
    while (min.as_dvec3() + DVec3::splat(s as f64)).cmplt(hi).any() {
        s = s.next_up();
    }
    (min, s)
}

pub fn human_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1024.0 * 1024.0 * 1024.0 {
        format!("{:.1} GiB", b / (1024.0 * 1024.0 * 1024.0))
    } else if b >= 1024.0 * 1024.0 {
        format!("{:.1} MiB", b / (1024.0 * 1024.0))
    } else if b >= 1024.0 {
        format!("{:.1} KiB", b / 1024.0)
    } else {
        format!("{b} B")
    }
}

/// [`human_bytes`] of `a` and `b`, or their exact byte counts where the
/// rounded forms would read the same ("more than the 21.9 GiB available"
/// beside a need of 21.9 GiB says nothing).
pub fn distinct_bytes(a: u64, b: u64) -> (String, String) {
    let (x, y) = (human_bytes(a), human_bytes(b));
    if x != y {
        return (x, y);
    }
    (format!("{a} bytes"), format!("{b} bytes"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn distinct_bytes_tell_close_sizes_apart() {
        use super::distinct_bytes;
        assert_eq!(
            distinct_bytes(3 << 30, 1 << 30),
            ("3.0 GiB".into(), "1.0 GiB".into())
        );
        let (a, b) = distinct_bytes((219 << 30) / 10 + 5, (219 << 30) / 10);
        assert_ne!(a, b);
        assert!(a.ends_with(" bytes"), "{a}");
    }

    /// The streamed hash is XXH3-128 of the whole file, across buffer
    /// boundaries and an odd tail.
    #[test]
    fn source_hash_is_xxh3_128_of_the_file() {
        let dir = tempfile::tempdir().unwrap();
        for len in [0usize, 1, 240, 241, 1 << 18, (1 << 18) + 1, 600 * 1024 + 13] {
            let bytes: Vec<u8> = (0..len)
                .map(|i| ((i * 2_654_435_761usize) >> 13) as u8)
                .collect();
            let path = dir.path().join(format!("m{len}.obj"));
            std::fs::write(&path, &bytes).unwrap();
            let want = xxhash_rust::xxh3::xxh3_128(&bytes).to_le_bytes();
            assert_eq!(super::source_hash(&path).unwrap(), want, "{len} bytes");
        }
    }
}
