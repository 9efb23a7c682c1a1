//! Line spaces: shaft indexing, the per-`n` child/shaft mask table, and the
//! conservative lookup of the shaft a chord through a node lies in.
//!
//! Coordinates here are *cell units* of one node: the node is `[0, n]³`, its
//! children are the unit cubes, and every face is cut into `n × n` unit patches,
//! so patches line up with child cells. Face `f` lies on axis `f / 2`, on the
//! low side (`f` even, coordinate 0) or the high side (`f` odd, coordinate n).
//! A patch on a face of axis `a` is `(i, j)` with `i` along axis `(a + 1) % 3`
//! and `j` along `(a + 2) % 3`; its index is `i + n·j`.
//!
//! A shaft is an unordered pair of patches on two different faces. Its index is
//! `pair(fa, fb)·n⁴ + pa·n² + pb` with `fa < fb`, where `pair` numbers the 15
//! face pairs lexicographically ((0,1) = 0, (0,2) = 1, …, (4,5) = 14).

use rayon::prelude::*;

use crate::format::{occupancy_words, OccWord};

/// Number of faces of a node.
pub const FACES: usize = 6;

/// How far patches are shrunk (in patch units) when the mask table is built.
/// Without it a shaft whose hull only *touches* a child (measure zero) would
/// mark it, roughly doubling the set bits; lookups within this distance of a
/// patch border are answered "filled" instead (see [`patch_of`]).
pub const PATCH_SHRINK: f64 = 1.0 / 8192.0;

/// Number of shafts of a node with `n × n` patches per face.
pub const fn shaft_count(n: u32) -> usize {
    let n2 = (n * n) as usize;
    15 * n2 * n2
}

/// Words (u32) of one node's line space.
pub const fn shaft_words(n: u32) -> usize {
    shaft_count(n).div_ceil(32)
}

/// Index of the unordered face pair `{fa, fb}`, `fa != fb`.
#[inline(always)]
pub fn pair_index(fa: usize, fb: usize) -> usize {
    let (a, b) = if fa < fb { (fa, fb) } else { (fb, fa) };
    // Pairs before row a: 5 + 4 + ... ; then the offset within row a.
    a * (11 - a) / 2 + (b - a - 1)
}

/// Shaft index of the patch pair `(fa, pa)`–`(fb, pb)`; symmetric in its two ends.
#[inline(always)]
pub fn shaft_index(n: u32, fa: usize, pa: usize, fb: usize, pb: usize) -> usize {
    let n2 = (n * n) as usize;
    let (pa, pb) = if fa < fb { (pa, pb) } else { (pb, pa) };
    (pair_index(fa, fb) * n2 + pa) * n2 + pb
}

/// Inverse of [`shaft_index`]: `(fa, pa, fb, pb)` with `fa < fb`.
pub fn shaft_ends(n: u32, s: usize) -> (usize, usize, usize, usize) {
    let n2 = (n * n) as usize;
    let pb = s % n2;
    let pa = (s / n2) % n2;
    let p = s / (n2 * n2);
    let (mut fa, mut rem) = (0, p);
    while rem >= 5 - fa {
        rem -= 5 - fa;
        fa += 1;
    }
    (fa, pa, fa + 1 + rem, pb)
}

/// The two in-face axes of a face on axis `a`.
#[inline(always)]
pub const fn face_axes(a: usize) -> (usize, usize) {
    // A table, not `% 3`: this is on the tracer's per-cell path.
    const AXES: [(usize, usize); 3] = [(1, 2), (2, 0), (0, 1)];
    AXES[a]
}

/// Patch index of a point on a face of axis `a`, given by its coordinates in
/// cell units (`coord(k)` for axis `k`), or `None` when the point is within
/// `margin` (patch units) of a patch border or outside the face: such a lookup
/// cannot be trusted and the caller treats the shaft as filled, which is
/// always correct.
#[inline(always)]
pub fn patch_of(n: u32, a: usize, coord: impl Fn(usize) -> f32, margin: f32) -> Option<usize> {
    let (ua, va) = face_axes(a);
    let i = cell_coord(n, coord(ua), margin)?;
    let j = cell_coord(n, coord(va), margin)?;
    Some(i + n as usize * j)
}

#[inline(always)]
fn cell_coord(n: u32, x: f32, margin: f32) -> Option<usize> {
    // Negative, NaN and out-of-face coordinates fail here, so truncation
    // below is floor.
    if !(x >= 0.0 && x < n as f32) {
        return None;
    }
    // SAFETY: 0 <= x < n <= 16, so the truncation fits a u32.
    let i = unsafe { x.to_int_unchecked::<u32>() };
    let f = x - i as f32;
    if f >= margin && f <= 1.0 - margin {
        Some(i as usize)
    } else {
        None
    }
}

/// Reads one bit of a bit array of u32 words.
#[inline(always)]
pub fn bit(words: &[u32], i: usize) -> bool {
    words[i >> 5] >> (i & 31) & 1 != 0
}

/// For one `n`: which children (unit cells) intersect which shafts. Row `c`
/// (child `x + n·(y + n·z)`) holds one bit per shaft. It depends only on `n`:
/// overlap is preserved under per-axis scaling, so one table serves every node.
pub struct MaskTable {
    pub n: u32,
    words_per_row: usize,
    rows: Vec<u32>,
}

impl MaskTable {
    /// Bytes a table for `n` takes.
    pub fn bytes(n: u32) -> usize {
        (n as usize).pow(3) * shaft_words(n) * 4
    }

    /// Builds the table with an exact, conservative hull/box test in double
    /// precision (parallel over children).
    pub fn build(n: u32) -> Self {
        let w = shaft_words(n);
        let cells = (n as usize).pow(3);
        let mut rows = vec![0u32; cells * w];
        let axis_tables = AxisIntervals::new(n);
        rows.par_chunks_mut(w).enumerate().for_each(|(c, row)| {
            let nn = n as usize;
            let cell = [c % nn, (c / nn) % nn, c / (nn * nn)];
            fill_row(n, &axis_tables, cell, row);
        });
        MaskTable {
            n,
            words_per_row: w,
            rows,
        }
    }

    pub fn row(&self, child: usize) -> &[u32] {
        &self.rows[child * self.words_per_row..(child + 1) * self.words_per_row]
    }

    /// Every inner node's line space: the OR of its filled children's rows.
    pub fn line_spaces(&self, occupancy: &[OccWord]) -> Vec<u32> {
        let wo = occupancy_words(self.n);
        let w = self.words_per_row;
        let nodes = occupancy.len() / wo;
        let mut out = vec![0u32; nodes * w];
        out.par_chunks_mut(w)
            .zip(occupancy.par_chunks(wo))
            .for_each(|(ls, occ)| {
                for (wi, word) in occ.iter().enumerate() {
                    let mut bits = word.bits;
                    while bits != 0 {
                        let c = wi * 32 + bits.trailing_zeros() as usize;
                        bits &= bits - 1;
                        for (a, b) in ls.iter_mut().zip(self.row(c)) {
                            *a |= b;
                        }
                    }
                }
            });
        out
    }
}

/// One end of a shaft along one axis: either a face plane (the face's own axis)
/// or a patch's extent, `[i + shrink, i + 1 - shrink]`.
#[derive(Clone, Copy)]
enum End {
    Plane(f64),
    Patch(usize),
}

impl End {
    fn range(self) -> (f64, f64) {
        match self {
            End::Plane(x) => (x, x),
            End::Patch(i) => (i as f64 + PATCH_SHRINK, i as f64 + 1.0 - PATCH_SHRINK),
        }
    }
}

/// The parameter interval of the hull sweep along one axis. The hull of two
/// axis-aligned rectangles A, B is the union over t ∈ [0, 1] of the boxes
/// (1 − t)A + tB, whose bounds are linear in t; a cell meets the hull iff some
/// t satisfies all six bound inequalities, and each axis contributes one
/// interval of t.
fn axis_interval(a: End, b: End, cell: usize) -> (f64, f64) {
    const TOL: f64 = 1e-9;
    let (alo, ahi) = a.range();
    let (blo, bhi) = b.range();
    let (clo, chi) = (cell as f64 - TOL, cell as f64 + 1.0 + TOL);
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    // (1 - t) alo + t blo <= chi
    half_line(alo, blo - alo, chi, true, &mut lo, &mut hi);
    // (1 - t) ahi + t bhi >= clo
    half_line(ahi, bhi - ahi, clo, false, &mut lo, &mut hi);
    (lo, hi)
}

/// Restricts `[lo, hi]` to the t with `x0 + t·slope <= bound` (`le`) or `>= bound`.
fn half_line(x0: f64, slope: f64, bound: f64, le: bool, lo: &mut f64, hi: &mut f64) {
    let (x0, slope, bound) = if le {
        (x0, slope, bound)
    } else {
        (-x0, -slope, -bound)
    };
    // x0 + t slope <= bound
    if slope == 0.0 {
        if x0 > bound {
            *lo = 1.0;
            *hi = 0.0;
        }
    } else {
        let t = (bound - x0) / slope;
        if slope > 0.0 {
            *hi = hi.min(t);
        } else {
            *lo = lo.max(t);
        }
    }
}

/// Precomputed per-axis t intervals: for every face pair and axis, indexed by
/// the two ends' patch coordinates along that axis and the cell coordinate.
struct AxisIntervals {
    n: usize,
    /// `[pair][axis]` → table of `(ia, ib, c)` → (lo, hi); a plane end has index 0.
    tables: Vec<[Vec<(f64, f64)>; 3]>,
}

impl AxisIntervals {
    fn new(n: u32) -> Self {
        let n = n as usize;
        let mut tables = Vec::with_capacity(15);
        for fa in 0..FACES {
            for fb in fa + 1..FACES {
                tables.push(std::array::from_fn(|k| {
                    let mut t = vec![(1.0, 0.0); n * n * n];
                    for ia in 0..n {
                        for ib in 0..n {
                            for c in 0..n {
                                let ea = end_of(n, fa, k, ia);
                                let eb = end_of(n, fb, k, ib);
                                t[(ia * n + ib) * n + c] = axis_interval(ea, eb, c);
                            }
                        }
                    }
                    t
                }));
            }
        }
        AxisIntervals { n, tables }
    }

    #[inline(always)]
    fn get(&self, pair: usize, axis: usize, ia: usize, ib: usize, c: usize) -> (f64, f64) {
        self.tables[pair][axis][(ia * self.n + ib) * self.n + c]
    }
}

/// The end of face `f` along axis `k`, for patch coordinate `i` along `k`.
fn end_of(n: usize, f: usize, k: usize, i: usize) -> End {
    if f / 2 == k {
        End::Plane(if f.is_multiple_of(2) { 0.0 } else { n as f64 })
    } else {
        End::Patch(i)
    }
}

/// Patch coordinate of patch `p` of face `f` along axis `k` (0 on the face's own axis).
fn patch_coord_along(n: usize, f: usize, p: usize, k: usize) -> usize {
    let (ua, _) = face_axes(f / 2);
    if f / 2 == k {
        0
    } else if k == ua {
        p % n
    } else {
        p / n
    }
}

/// Marks the shafts whose hull meets `cell`: those with one `t` inside all
/// three axes' intervals. A shaft `(pa, pb)` of face pair `(fa, fb)` has, on
/// `fb`'s own axis, an interval fixed by `pa`, and on `fb`'s patch axes `u`
/// and `v` one each from `pb = iu + n·iv`; so the intersection is built
/// axis by axis, and a `pa` or an `iv` whose partial intersection is already
/// empty skips its whole row of shafts (most of them: a hull crosses few cells).
fn fill_row(n: u32, ax: &AxisIntervals, cell: [usize; 3], row: &mut [u32]) {
    let nn = n as usize;
    let n2 = nn * nn;
    let mut pair = 0;
    for fa in 0..FACES {
        for fb in fa + 1..FACES {
            let kb = fb / 2;
            let (u, v) = face_axes(kb);
            for pa in 0..n2 {
                let ia: [usize; 3] = std::array::from_fn(|k| patch_coord_along(nn, fa, pa, k));
                let (l0, h0) = ax.get(pair, kb, ia[kb], 0, cell[kb]);
                if l0 > h0 {
                    continue;
                }
                for iv in 0..nn {
                    let (l, h) = ax.get(pair, v, ia[v], iv, cell[v]);
                    let (lo, hi) = (l0.max(l), h0.min(h));
                    if lo > hi {
                        continue;
                    }
                    let first = (pair * n2 + pa) * n2 + iv * nn;
                    for iu in 0..nn {
                        let (l, h) = ax.get(pair, u, ia[u], iu, cell[u]);
                        if lo.max(l) <= hi.min(h) {
                            let s = first + iu;
                            row[s >> 5] |= 1 << (s & 31);
                        }
                    }
                }
            }
            pair += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_index_enumerates_15_pairs() {
        let mut seen = vec![];
        for a in 0..6 {
            for b in a + 1..6 {
                seen.push(pair_index(a, b));
                assert_eq!(pair_index(a, b), pair_index(b, a));
            }
        }
        assert_eq!(seen, (0..15).collect::<Vec<_>>());
    }

    #[test]
    fn shaft_index_round_trips_and_is_symmetric() {
        let n = 3;
        for s in 0..shaft_count(n) {
            let (fa, pa, fb, pb) = shaft_ends(n, s);
            assert!(fa < fb);
            assert_eq!(shaft_index(n, fa, pa, fb, pb), s);
            assert_eq!(shaft_index(n, fb, pb, fa, pa), s);
        }
    }

    /// The mask table's first formulation: every shaft's three intervals
    /// intersected in full.
    fn fill_row_reference(n: u32, ax: &AxisIntervals, cell: [usize; 3], row: &mut [u32]) {
        let nn = n as usize;
        let n2 = nn * nn;
        let mut pair = 0;
        for fa in 0..FACES {
            for fb in fa + 1..FACES {
                let base = pair * n2 * n2;
                for pa in 0..n2 {
                    let ia: [usize; 3] = std::array::from_fn(|k| patch_coord_along(nn, fa, pa, k));
                    for pb in 0..n2 {
                        let (mut lo, mut hi) = (0.0f64, 1.0f64);
                        for k in 0..3 {
                            let ib = patch_coord_along(nn, fb, pb, k);
                            let (l, h) = ax.get(pair, k, ia[k], ib, cell[k]);
                            lo = lo.max(l);
                            hi = hi.min(h);
                        }
                        if lo <= hi {
                            let s = base + pa * n2 + pb;
                            row[s >> 5] |= 1 << (s & 31);
                        }
                    }
                }
                pair += 1;
            }
        }
    }

    #[test]
    fn pruned_rows_equal_full_intersections() {
        for n in 2..=8 {
            let t = MaskTable::build(n);
            let ax = AxisIntervals::new(n);
            let nn = n as usize;
            for c in 0..nn.pow(3) {
                let mut row = vec![0u32; shaft_words(n)];
                fill_row_reference(n, &ax, [c % nn, (c / nn) % nn, c / (nn * nn)], &mut row);
                assert_eq!(t.row(c), row, "n {n}, cell {c}");
            }
        }
    }

    #[test]
    fn straight_shaft_marks_only_its_column() {
        // Opposite faces 0 (-x) and 1 (+x), patch (i, j) = (1, 2) on both: the
        // shaft is the prism y ∈ [1, 2], z ∈ [2, 3] and crosses exactly the
        // cells (x, 1, 2).
        let n = 4;
        let t = MaskTable::build(n);
        let p = 1 + 4 * 2;
        let s = shaft_index(n, 0, p, 1, p);
        for c in 0..64usize {
            let (x, y, z) = (c % 4, (c / 4) % 4, c / 16);
            assert_eq!(bit(t.row(c), s), y == 1 && z == 2, "cell {x} {y} {z}");
            let _ = x;
        }
    }
}
