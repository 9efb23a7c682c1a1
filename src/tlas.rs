//! Top-level acceleration structure over instance boxes: tells the renderer
//! which instances (world AABBs of baked assets' oriented boxes) a world ray
//! must be traced against, near ones first, so most are never touched.
//!
//! Two kinds: a binned-SAH BVH ([`TlasKind::Bvh`]) and the 2017 thesis's
//! sorted list ([`TlasKind::List`]), kept as a measured baseline. Queries
//! allocate nothing (the list's sort buffer is a reused thread-local); a
//! [`Tlas::refit`] per animation frame keeps the topology and is O(n).
//!
//! Layout: one flat `Vec` of 32-byte [`TlasNode`]s, `#[repr(C)]` and
//! `bytemuck::Pod`, so a GPU backend can upload [`Tlas::nodes`] unchanged:
//! the tree (BVH only; root first, the children of an inner node adjacent
//! and after it, leaves of up to [`MAX_LEAF`] instances), then one item per
//! instance (its box and id), each leaf's items consecutive. A leaf tests
//! each of its instances' own boxes, so queries visit exactly the instances
//! a tree of one-instance leaves would; for a 10×10×10 grid the whole is
//! about 43 bytes per instance (items 32, tree 11) instead of 64.
//!
//! Robustness: the slab test is conservative. Reciprocal directions may be
//! ±∞; the `0·∞` NaN of an origin lying on a slab plane of a direction
//! component 0 is dropped from the min/max (the ray lies in the closed slab),
//! so faces count as inside. Each comparison of entry against exit (or
//! `tmax`) is widened by a relative `1 + 2^-21`, which covers the three
//! roundings behind each `t`: a box hit in exact arithmetic is never missed
//! (for `tmin >= 0` and finite, non-tiny direction components), and a box
//! missed by more than that slack is never reported. Because a parent's box
//! is the exact union of its children's and rounding is monotone, the BVH
//! visits exactly the boxes that this same test accepts one by one. A box
//! with a NaN coordinate is treated as empty: never hit. Rays need a finite
//! origin and `tmin >= 0`; others (NaN included) never panic, but what they
//! visit is unspecified.

use std::cell::Cell;

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// World-space axis-aligned box.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

/// Relative slack on entry ≤ exit comparisons: `1 + 2^-21` bounds the error
/// of three roundings (reciprocal, difference, product) plus its own.
pub(crate) const WIDEN: f32 = 1.0 + 4.0 * f32::EPSILON;

impl Aabb {
    /// The identity of [`Aabb::union`]; never hit, area 0.
    pub fn empty() -> Aabb {
        Aabb {
            min: Vec3::splat(f32::INFINITY),
            max: Vec3::splat(f32::NEG_INFINITY),
        }
    }

    pub fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    pub fn grow(self, p: Vec3) -> Aabb {
        Aabb {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    /// The largest coordinate's magnitude: the scale of the box's rounding.
    pub fn magnitude(&self) -> f32 {
        self.min.abs().max(self.max.abs()).max_element()
    }

    /// Midpoint (NaN for an empty box). Halves first, so it cannot overflow.
    pub fn center(&self) -> Vec3 {
        self.min * 0.5 + self.max * 0.5
    }

    /// Surface area, the SAH's probability weight; 0 for an empty box.
    pub fn area(&self) -> f32 {
        let d = self.max - self.min;
        if !(d.x >= 0.0 && d.y >= 0.0 && d.z >= 0.0) {
            return 0.0;
        }
        2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
    }

    /// Slab test: entry/exit `t` of the ray over `[tmin, tmax]`, `None` if
    /// missed. `inv` = 1/dir (may hold ±∞). Closed and conservative (see the
    /// module doc): an origin on a face with that direction component 0 is
    /// inside, and for grazing rays entry may exceed exit by the slack.
    pub fn hit(&self, origin: Vec3, inv: Vec3, tmin: f32, tmax: f32) -> Option<(f32, f32)> {
        if self.min.is_nan() || self.max.is_nan() {
            return None;
        }
        let r = RayK::from_inv(origin, inv);
        let (t0, t1) = r.interval(&self.min.into(), &self.max.into(), tmin, tmax);
        (t0 <= t1 * WIDEN).then_some((t0, t1))
    }

    /// NaN anywhere makes the box empty: it can then neither be hit nor poison
    /// a parent's union or the SAH.
    fn sanitized(self) -> Aabb {
        if self.min.is_nan() || self.max.is_nan() {
            Aabb::empty()
        } else {
            self
        }
    }
}

/// How the top level orders instance tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TlasKind {
    /// Binned-SAH BVH, front-to-back traversal: the renderer's default.
    #[default]
    Bvh,
    /// Test every box, sort hits by entry: the thesis's baseline.
    List,
}

/// One node, 32 bytes, GPU-ready. In the tree: `count == 0`, an inner node
/// whose children are `nodes[a]` and `nodes[a + 1]` (both after it); else a
/// leaf whose `count` instances are the items `nodes[a .. a + count]`, and
/// whose box is their union. An item (after the tree) is instance `a`'s box,
/// with `count == 1`. The List kind has no tree: its items are in id order.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct TlasNode {
    pub min: [f32; 3],
    /// Left child index (inner) or instance id (leaf).
    pub a: u32,
    pub max: [f32; 3],
    /// 0 for inner nodes, else the number of instances in the leaf.
    pub count: u32,
}

impl TlasNode {
    /// An item: instance `id`'s box.
    pub fn leaf(id: u32, b: Aabb) -> TlasNode {
        TlasNode {
            min: b.min.into(),
            a: id,
            max: b.max.into(),
            count: 1,
        }
    }

    fn aabb(&self) -> Aabb {
        Aabb {
            min: self.min.into(),
            max: self.max.into(),
        }
    }
}

/// Traversal stack size; the builder bounds the tree depth to it.
pub(crate) const STACK: usize = 64;
/// Most instances per leaf (the builder makes a leaf of up to this many
/// unless splitting saves a fifth of the box tests).
pub const MAX_LEAF: usize = 8;
/// SAH bins per axis.
const BINS: usize = 16;

/// A ray prepared for slab tests: reciprocal and, per axis, whether the near
/// plane is the box's max (negative direction, including -0).
#[derive(Clone, Copy)]
struct RayK {
    o: [f32; 3],
    inv: [f32; 3],
    neg: [bool; 3],
}

impl RayK {
    fn new(origin: Vec3, dir: Vec3) -> RayK {
        RayK::from_inv(origin, dir.recip())
    }

    fn from_inv(origin: Vec3, inv: Vec3) -> RayK {
        RayK {
            o: origin.into(),
            inv: inv.into(),
            neg: [
                inv.x.is_sign_negative(),
                inv.y.is_sign_negative(),
                inv.z.is_sign_negative(),
            ],
        }
    }

    /// Entry (clipped to `tmin`) and exit (clipped to `tmax`). The near/far
    /// plane is chosen by the direction's sign, not by min/max of the two
    /// `t`s, so the only NaN is `0·∞` (origin on that plane, component 0) and
    /// the `>`/`<` updates skip it: that axis then does not constrain.
    #[inline(always)]
    fn interval(&self, min: &[f32; 3], max: &[f32; 3], tmin: f32, tmax: f32) -> (f32, f32) {
        let mut t0 = tmin;
        let mut tf = f32::INFINITY;
        for k in 0..3 {
            let (n, f) = if self.neg[k] {
                (max[k], min[k])
            } else {
                (min[k], max[k])
            };
            let a = (n - self.o[k]) * self.inv[k];
            let b = (f - self.o[k]) * self.inv[k];
            if a > t0 {
                t0 = a;
            }
            if b < tf {
                tf = b;
            }
        }
        (t0, if tmax < tf { tmax } else { tf })
    }

    /// Entry `t` if the node's box is hit within `[tmin, tmax]`.
    #[inline(always)]
    fn entry(&self, n: &TlasNode, tmin: f32, tmax: f32) -> Option<f32> {
        let (t0, t1) = self.interval(&n.min, &n.max, tmin, tmax);
        (t0 <= t1 * WIDEN).then_some(t0)
    }

    /// Closest-hit visits of the `items` whose boxes the ray enters, nearest
    /// entry first, while the entry is within the shrinking `tmax`. `hits`
    /// is scratch of at least `items.len()`.
    #[inline(always)]
    fn visit_items(
        &self,
        items: &[TlasNode],
        tmin: f32,
        tmax: &mut f32,
        hits: &mut [(f32, u32)],
        shrink: &mut impl FnMut(u32, &mut f32),
    ) {
        let mut k = 0;
        for n in items {
            if let Some(t) = self.entry(n, tmin, *tmax) {
                hits[k] = (t, n.a);
                k += 1;
            }
        }
        // O(k log k) for the List kind's thousands; short leaves sort as
        // fast as by hand.
        let hits = &mut hits[..k];
        hits.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        for &(t, id) in hits.iter() {
            if !(t <= *tmax * WIDEN) {
                break;
            }
            shrink(id, tmax);
        }
    }
}

/// [`Tlas::closest`]'s visits of one leaf: `items` (at most [`MAX_LEAF`])
/// whose boxes the ray enters, nearest first, while within the shrinking
/// `tmax`; a single item is visited without its box test. For callers that
/// know which boxes a ray can meet (the renderer's screen rectangles).
pub fn closest_in(
    items: &[TlasNode],
    origin: Vec3,
    dir: Vec3,
    tmin: f32,
    tmax: f32,
    mut visit: impl FnMut(u32, f32) -> f32,
) {
    assert!(items.len() <= MAX_LEAF, "a leaf's worth of items");
    // One candidate needs no order: its box test would only repeat the
    // root-box test its visit makes (a floor pixel's usual case).
    if let [only] = items {
        visit(only.a, tmax);
        return;
    }
    let mut tmax = tmax;
    let mut hits = [(0f32, 0u32); MAX_LEAF];
    RayK::new(origin, dir).visit_items(items, tmin, &mut tmax, &mut hits, &mut |id, tmax| {
        let t = visit(id, *tmax);
        if t < *tmax {
            *tmax = t;
        }
    });
}

thread_local! {
    /// The List kind's per-thread hit buffer, taken out while in use so a
    /// re-entrant query (from inside `visit`) just gets a fresh one.
    static LIST_HITS: Cell<Vec<(f32, u32)>> = const { Cell::new(Vec::new()) };
}

/// Top-level acceleration structure over instance boxes (index = instance id).
#[derive(Clone, Debug)]
pub struct Tlas {
    kind: TlasKind,
    /// The tree, then the items (see [`TlasNode`]).
    nodes: Vec<TlasNode>,
    /// Tree nodes: the items start here.
    tree: usize,
}

impl Tlas {
    /// Builds over `boxes` (index = instance id): binned SAH (16 bins, all
    /// three axes) down to leaves of at most [`MAX_LEAF`] boxes, depth at
    /// most 64 (median splits take over where SAH would go deeper); empty
    /// input allowed. `O(n log n)`.
    pub fn build(kind: TlasKind, boxes: &[Aabb]) -> Tlas {
        assert!(
            boxes.len() <= u32::MAX as usize,
            "instance ids must fit in u32"
        );
        let len = boxes.len();
        let boxes: Vec<Aabb> = boxes.iter().map(|b| b.sanitized()).collect();
        let mut ids: Vec<u32> = (0..len as u32).collect();
        let mut nodes = Vec::new();
        if kind == TlasKind::Bvh && len > 0 {
            let keys: Vec<[f32; 3]> = boxes.iter().map(centroid_key).collect();
            let mut b = Builder {
                boxes: &boxes,
                keys: &keys,
                nodes: Vec::with_capacity(len),
            };
            b.nodes.push(TlasNode::zeroed());
            b.split(0, &mut ids, 0, 0);
            nodes = b.nodes;
        }
        let tree = nodes.len();
        for n in nodes.iter_mut().filter(|n| n.count != 0) {
            n.a += tree as u32;
        }
        // Exactly sized: the report counts the capacity.
        let mut all = Vec::with_capacity(tree + len);
        all.extend_from_slice(&nodes);
        all.extend(ids.iter().map(|&i| TlasNode::leaf(i, boxes[i as usize])));
        let nodes = all;
        let mut t = Tlas { kind, nodes, tree };
        t.refit_tree();
        t
    }

    /// Updates the boxes (same count, same ids) keeping the topology:
    /// bottom-up refit, O(n), no allocation. For the List kind just stores
    /// the boxes. Panics if the count differs.
    pub fn refit(&mut self, boxes: &[Aabb]) {
        assert_eq!(boxes.len(), self.len(), "refit needs the same instances");
        for n in &mut self.nodes[self.tree..] {
            let b = boxes[n.a as usize].sanitized();
            n.min = b.min.into();
            n.max = b.max.into();
        }
        self.refit_tree();
    }

    /// One reverse sweep over the tree: children come after their parent, so
    /// each child is done before its parent takes the union; a leaf takes
    /// its items'.
    fn refit_tree(&mut self) {
        for i in (0..self.tree).rev() {
            let n = self.nodes[i];
            let (c, k) = match n.count {
                0 => (n.a as usize, 2),
                k => (n.a as usize, k as usize),
            };
            let b = self.nodes[c..c + k]
                .iter()
                .fold(Aabb::empty(), |u, m| u.union(m.aabb()));
            self.nodes[i].min = b.min.into();
            self.nodes[i].max = b.max.into();
        }
    }

    /// Closest-hit traversal: calls `visit(instance, tmax)` with the current
    /// `tmax` for each instance whose box the ray enters at or before it
    /// (every such instance: exact up to the conservative slack), near boxes
    /// first (BVH: children ordered by entry `t`; List: globally by entry).
    /// `visit` returns the new `tmax`: its hit's `t`, else the same value;
    /// larger values and NaN are ignored. The caller keeps the hit.
    pub fn closest(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        mut visit: impl FnMut(u32, f32) -> f32,
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let r = RayK::new(origin, dir);
        let mut tmax = tmax;
        let mut shrink = |id: u32, tmax: &mut f32| {
            let t = visit(id, *tmax);
            if t < *tmax {
                *tmax = t;
            }
        };
        match self.kind {
            TlasKind::List => {
                let items = &self.nodes[self.tree..];
                let mut hits = LIST_HITS.with(Cell::take);
                // Grown once per thread, not cleared: `visit_items` writes
                // before it reads.
                if hits.len() < items.len() {
                    hits.resize(items.len(), (0.0, 0));
                }
                r.visit_items(items, tmin, &mut tmax, &mut hits, &mut shrink);
                LIST_HITS.with(|c| c.set(hits));
            }
            TlasKind::Bvh => {
                let nodes = &self.nodes[..];
                let Some(t) = r.entry(&nodes[0], tmin, tmax) else {
                    return;
                };
                let mut stack = [(0u32, 0f32); STACK];
                let mut hits = [(0f32, 0u32); MAX_LEAF];
                let mut sp = 0;
                let (mut cur, mut cur_t) = (0usize, t);
                loop {
                    // `cur` was accepted with an older tmax: recheck its entry.
                    if cur_t <= tmax * WIDEN {
                        let n = &nodes[cur];
                        if n.count != 0 {
                            let items = &nodes[n.a as usize..][..n.count as usize];
                            r.visit_items(items, tmin, &mut tmax, &mut hits, &mut shrink);
                        } else {
                            let c = n.a as usize;
                            let l = r.entry(&nodes[c], tmin, tmax);
                            let h = r.entry(&nodes[c + 1], tmin, tmax);
                            match (l, h) {
                                (Some(tl), Some(th)) => {
                                    let (near, far) = if tl <= th {
                                        ((c, tl), (c + 1, th))
                                    } else {
                                        ((c + 1, th), (c, tl))
                                    };
                                    stack[sp] = (far.0 as u32, far.1);
                                    sp += 1;
                                    (cur, cur_t) = near;
                                    continue;
                                }
                                (Some(tl), None) => {
                                    (cur, cur_t) = (c, tl);
                                    continue;
                                }
                                (None, Some(th)) => {
                                    (cur, cur_t) = (c + 1, th);
                                    continue;
                                }
                                (None, None) => {}
                            }
                        }
                    }
                    if sp == 0 {
                        return;
                    }
                    sp -= 1;
                    cur = stack[sp].0 as usize;
                    cur_t = stack[sp].1;
                }
            }
        }
    }

    /// Any-hit traversal: `visit(instance)` for instances whose box the ray
    /// hits within `[tmin, tmax]`, until it returns true (occluded). Returns
    /// whether it stopped. No order is promised (the BVH goes near first).
    pub fn any(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        mut visit: impl FnMut(u32) -> bool,
    ) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let r = RayK::new(origin, dir);
        let mut leaf = |items: &[TlasNode]| {
            items
                .iter()
                .any(|n| r.entry(n, tmin, tmax).is_some() && visit(n.a))
        };
        match self.kind {
            TlasKind::List => leaf(&self.nodes[self.tree..]),
            TlasKind::Bvh => {
                let nodes = &self.nodes[..];
                if r.entry(&nodes[0], tmin, tmax).is_none() {
                    return false;
                }
                let mut stack = [0u32; STACK];
                let mut sp = 0;
                let mut cur = 0usize;
                loop {
                    let n = &nodes[cur];
                    if n.count != 0 {
                        if leaf(&nodes[n.a as usize..][..n.count as usize]) {
                            return true;
                        }
                    } else {
                        let c = n.a as usize;
                        let l = r.entry(&nodes[c], tmin, tmax);
                        let h = r.entry(&nodes[c + 1], tmin, tmax);
                        match (l, h) {
                            (Some(tl), Some(th)) => {
                                let (near, far) = if tl <= th { (c, c + 1) } else { (c + 1, c) };
                                stack[sp] = far as u32;
                                sp += 1;
                                cur = near;
                                continue;
                            }
                            (Some(_), None) => {
                                cur = c;
                                continue;
                            }
                            (None, Some(_)) => {
                                cur = c + 1;
                                continue;
                            }
                            (None, None) => {}
                        }
                    }
                    if sp == 0 {
                        return false;
                    }
                    sp -= 1;
                    cur = stack[sp] as usize;
                }
            }
        }
    }

    /// The instances' boxes as stored in the items (index = instance id).
    pub fn instance_boxes(&self) -> Vec<Aabb> {
        let mut out = vec![Aabb::empty(); self.len()];
        for n in &self.nodes[self.tree..] {
            out[n.a as usize] = n.aabb();
        }
        out
    }

    /// Number of instances.
    pub fn len(&self) -> usize {
        self.nodes.len() - self.tree
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn kind(&self) -> TlasKind {
        self.kind
    }

    /// The flat node array (the tree, then one item per instance), for a GPU
    /// backend to upload as is.
    pub fn nodes(&self) -> &[TlasNode] {
        &self.nodes
    }

    /// Tree nodes at the front of [`Tlas::nodes`] (0 for the List kind).
    pub fn tree_nodes(&self) -> usize {
        self.tree
    }

    /// Bytes held (for memory reports).
    pub fn bytes(&self) -> usize {
        std::mem::size_of::<Self>() + self.nodes.capacity() * std::mem::size_of::<TlasNode>()
    }
}

/// Centroid for binning, finite: NaN (empty box, `-∞ + ∞`) becomes 0 and
/// infinities are clamped, so bin indices and extents stay meaningful.
fn centroid_key(b: &Aabb) -> [f32; 3] {
    let c = b.center();
    let f = |v: f32| {
        if v.is_nan() {
            0.0
        } else {
            v.clamp(-f32::MAX, f32::MAX)
        }
    };
    [f(c.x), f(c.y), f(c.z)]
}

/// `ceil(log2(n))` for n >= 1: the depth a median-split subtree of n needs.
fn ceil_log2(n: usize) -> usize {
    (usize::BITS - (n - 1).leading_zeros()) as usize
}

struct Builder<'a> {
    boxes: &'a [Aabb],
    keys: &'a [[f32; 3]],
    nodes: Vec<TlasNode>,
}

impl Builder<'_> {
    /// Fills the topology of node `node` over `ids` (bounds come from the
    /// refit afterwards). Invariant `depth + ceil_log2(ids.len()) <= STACK`
    /// holds at every node, so leaves sit at depth <= STACK and the traversal
    /// stack (one far child per level) cannot overflow. `ids` starts at
    /// item `start` (a leaf's `a`, until [`Tlas::build`] moves it past the
    /// tree).
    fn split(&mut self, node: usize, ids: &mut [u32], start: usize, depth: usize) {
        let n = ids.len();
        let leaf = |b: &mut Self| {
            b.nodes[node].a = start as u32;
            b.nodes[node].count = n as u32;
        };
        if n == 1 {
            return leaf(self);
        }
        let mut cmin = [f32::INFINITY; 3];
        let mut cmax = [f32::NEG_INFINITY; 3];
        for &i in ids.iter() {
            let k = &self.keys[i as usize];
            for a in 0..3 {
                cmin[a] = cmin[a].min(k[a]);
                cmax[a] = cmax[a].max(k[a]);
            }
        }
        let sah = if depth + ceil_log2(n) < STACK {
            self.sah_split(ids, &cmin, &cmax)
        } else {
            None
        };
        if n <= MAX_LEAF {
            // In box tests per ray that reaches the node: a leaf makes n; a
            // split two, then each side's count times the chance (area
            // ratio) of reaching it. A leaf (the smaller tree) unless the
            // split saves a fifth, or where that is unknown (no SAH split,
            // empty or infinite area). Measured (callgrind, 160×120 frames):
            // 0.7–2.3% more instructions than one-instance leaves, for two
            // thirds of the top level's bytes.
            let area = ids
                .iter()
                .fold(Aabb::empty(), |u, &i| u.union(self.boxes[i as usize]))
                .area();
            if !sah.is_some_and(|(_, cost)| 1.25 * (2.0 + cost / area) < n as f32) {
                return leaf(self);
            }
        }
        let mid = sah.map(|(m, _)| m).unwrap_or_else(|| {
            // Median split on the widest centroid axis (halves: depth-safe).
            let ext = |a: usize| cmax[a] - cmin[a];
            let axis = (0..3).fold(0, |b, a| if ext(a) > ext(b) { a } else { b });
            let keys = self.keys;
            ids.select_nth_unstable_by(n / 2, |&x, &y| {
                keys[x as usize][axis].total_cmp(&keys[y as usize][axis])
            });
            n / 2
        });
        let c = self.nodes.len();
        self.nodes[node].a = c as u32;
        self.nodes.push(TlasNode::zeroed());
        self.nodes.push(TlasNode::zeroed());
        let (l, h) = ids.split_at_mut(mid);
        self.split(c, l, start, depth + 1);
        self.split(c + 1, h, start + mid, depth + 1);
    }

    /// Best binned-SAH split over all three axes; partitions `ids` and
    /// returns the split point, or `None` if no bin boundary separates them.
    fn sah_split(&self, ids: &mut [u32], cmin: &[f32; 3], cmax: &[f32; 3]) -> Option<(usize, f32)> {
        let mut best: Option<(f32, usize, usize)> = None; // (cost, axis, bins left)
        for axis in 0..3 {
            let ext = cmax[axis] - cmin[axis];
            if !(ext > 0.0) {
                continue;
            }
            let scale = BINS as f32 / ext;
            let mut cnt = [0usize; BINS];
            let mut bb = [Aabb::empty(); BINS];
            for &i in ids.iter() {
                let b = bin(self.keys[i as usize][axis], cmin[axis], scale);
                cnt[b] += 1;
                bb[b] = bb[b].union(self.boxes[i as usize]);
            }
            // Right-to-left sweep: cost of the right side of each boundary.
            let mut right = [0f32; BINS];
            let (mut acc, mut nr) = (Aabb::empty(), 0usize);
            for s in (1..BINS).rev() {
                acc = acc.union(bb[s]);
                nr += cnt[s];
                right[s] = acc.area() * nr as f32;
            }
            let (mut acc, mut nl) = (Aabb::empty(), 0usize);
            for s in 1..BINS {
                acc = acc.union(bb[s - 1]);
                nl += cnt[s - 1];
                if nl == 0 || nl == ids.len() {
                    continue;
                }
                let cost = acc.area() * nl as f32 + right[s];
                if best.is_none_or(|(bc, _, _)| cost < bc) {
                    best = Some((cost, axis, s));
                }
            }
        }
        let (cost, axis, s) = best?;
        let ext = cmax[axis] - cmin[axis];
        let scale = BINS as f32 / ext;
        let keys = self.keys;
        let mut m = 0;
        for j in 0..ids.len() {
            if bin(keys[ids[j] as usize][axis], cmin[axis], scale) < s {
                ids.swap(j, m);
                m += 1;
            }
        }
        Some((m, cost))
    }
}

/// Bin of a centroid coordinate; saturating casts keep NaN/∞ products in range.
#[inline]
fn bin(c: f32, cmin: f32, scale: f32) -> usize {
    (((c - cmin) * scale) as usize).min(BINS - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
        /// Uniform in [lo, hi).
        fn f(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * ((self.next() >> 40) as f32 / (1u64 << 24) as f32)
        }
        fn int(&mut self, lo: i64, hi: i64) -> f32 {
            (lo + self.below((hi - lo + 1) as u64) as i64) as f32
        }
    }

    #[derive(Clone, Copy, Debug)]
    struct Q {
        o: Vec3,
        d: Vec3,
        tmin: f32,
        tmax: f32,
    }

    /// Exact-ish (f64) closed slab interval; `None` if an axis with direction
    /// 0 excludes the origin. Hit iff `t0 <= t1`.
    fn exact(b: &Aabb, q: &Q) -> Option<(f64, f64)> {
        if b.min.is_nan() || b.max.is_nan() {
            return None;
        }
        let (mut t0, mut t1) = (q.tmin as f64, q.tmax as f64);
        for k in 0..3 {
            let (lo, hi, o, d) = (
                b.min[k] as f64,
                b.max[k] as f64,
                q.o[k] as f64,
                q.d[k] as f64,
            );
            if d == 0.0 {
                if o < lo || o > hi {
                    return None;
                }
            } else {
                let (a, c) = ((lo - o) / d, (hi - o) / d);
                let (a, c) = if d < 0.0 { (c, a) } else { (a, c) };
                t0 = t0.max(a);
                t1 = t1.min(c);
            }
        }
        Some((t0, t1))
    }

    /// The reference the trees must match exactly: `Aabb::hit` on every box.
    fn brute(boxes: &[Aabb], q: &Q) -> Vec<(u32, f32)> {
        let inv = q.d.recip();
        let mut v: Vec<(u32, f32)> = boxes
            .iter()
            .enumerate()
            .filter_map(|(i, b)| b.hit(q.o, inv, q.tmin, q.tmax).map(|h| (i as u32, h.0)))
            .collect();
        v.sort_by_key(|h| h.0);
        v
    }

    fn visited(t: &Tlas, q: &Q) -> Vec<u32> {
        let mut v = Vec::new();
        t.closest(q.o, q.d, q.tmin, q.tmax, |i, tm| {
            assert_eq!(tm, q.tmax, "tmax must not change when visit keeps it");
            v.push(i);
            tm
        });
        let n = v.len();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), n, "an instance was visited twice");
        v
    }

    /// Closest with a visit that shrinks tmax to the box's entry; returns
    /// the final tmax and checks each visit's box entry is within it.
    fn closest_t(t: &Tlas, boxes: &[Aabb], q: &Q) -> f32 {
        let inv = q.d.recip();
        let mut best = q.tmax;
        t.closest(q.o, q.d, q.tmin, q.tmax, |i, tm| {
            assert!(tm <= best);
            let (e, _) = boxes[i as usize]
                .hit(q.o, inv, q.tmin, f32::INFINITY)
                .expect("visited box must be hit");
            assert!(
                e <= tm * WIDEN,
                "visited box {i} entry {e} beyond tmax {tm}"
            );
            best = best.min(e);
            e
        });
        best
    }

    fn random_boxes(rng: &mut Rng, n: usize) -> Vec<Aabb> {
        (0..n)
            .map(|_| {
                let c = Vec3::new(
                    rng.f(-100.0, 100.0),
                    rng.f(-100.0, 100.0),
                    rng.f(-100.0, 100.0),
                );
                let s = match rng.below(4) {
                    0 => 0.01,
                    1 => 1.0,
                    2 => 10.0,
                    _ => 40.0,
                };
                let h = Vec3::new(rng.f(0.0, s), rng.f(0.0, s), rng.f(0.0, s));
                let mut b = Aabb {
                    min: c - h,
                    max: c + h,
                };
                if rng.below(10) == 0 {
                    b.max.y = b.min.y; // flat box
                }
                b
            })
            .collect()
    }

    /// Integer boxes in [-16, 16]: with dyadic rays every `t` is exact in f32.
    fn grid_boxes(rng: &mut Rng, n: usize) -> Vec<Aabb> {
        (0..n)
            .map(|_| {
                let mut b = Aabb::empty();
                for _ in 0..2 {
                    b = b.grow(Vec3::new(
                        rng.int(-16, 16),
                        rng.int(-16, 16),
                        rng.int(-16, 16),
                    ));
                }
                b
            })
            .collect()
    }

    /// Origins: free, or on a face / edge / corner plane of a random box.
    fn pick_origin(rng: &mut Rng, boxes: &[Aabb], free: impl Fn(&mut Rng) -> f32) -> Vec3 {
        let mut o = Vec3::new(free(rng), free(rng), free(rng));
        if !boxes.is_empty() && rng.below(2) == 0 {
            let b = boxes[rng.below(boxes.len() as u64) as usize];
            for k in 0..3 {
                match rng.below(4) {
                    0 if b.min[k].is_finite() => o[k] = b.min[k],
                    1 if b.max[k].is_finite() => o[k] = b.max[k],
                    _ => {}
                }
            }
        }
        o
    }

    fn pick_tmax(rng: &mut Rng, scale: f32) -> f32 {
        match rng.below(4) {
            0 | 1 => f32::INFINITY,
            2 => rng.int(0, 40) * scale,
            _ => 0.0,
        }
    }

    fn grid_ray(rng: &mut Rng, boxes: &[Aabb]) -> Q {
        const D: [f32; 6] = [0.25, 0.5, 1.0, 2.0, 4.0, 0.0];
        let o = pick_origin(rng, boxes, |r| r.int(-40, 40) * 0.5);
        let zeros = rng.below(3); // 0, 1 or 2 zero components
        let mut d = Vec3::ZERO;
        for k in 0..3 {
            let v = D[rng.below(5) as usize];
            d[k] = if rng.below(2) == 0 { v } else { -v };
        }
        for _ in 0..zeros {
            let k = rng.below(3) as usize;
            d[k] = if rng.below(2) == 0 { 0.0 } else { -0.0 };
        }
        if d.abs().max_element() == 0.0 {
            d.x = 1.0;
        }
        let tmin = if rng.below(4) == 0 { 1.0 } else { 0.0 };
        Q {
            o,
            d,
            tmin,
            tmax: pick_tmax(rng, 1.0).max(tmin),
        }
    }

    fn random_ray(rng: &mut Rng, boxes: &[Aabb]) -> Q {
        let o = pick_origin(rng, boxes, |r| r.f(-150.0, 150.0));
        let mut d = Vec3::new(rng.f(-1.0, 1.0), rng.f(-1.0, 1.0), rng.f(-1.0, 1.0));
        match rng.below(4) {
            0 => d[rng.below(3) as usize] = 0.0,
            1 => {
                let k = rng.below(3) as usize;
                d = Vec3::ZERO;
                d[k] = if rng.below(2) == 0 { 1.0 } else { -1.0 };
            }
            _ => {}
        }
        if d.abs().max_element() < 1e-3 {
            d = Vec3::X;
        }
        Q {
            o,
            d,
            tmin: 0.0,
            tmax: pick_tmax(rng, 10.0),
        }
    }

    /// Visited sets of both kinds equal the brute-force `Aabb::hit` set;
    /// the shrinking closest equals its minimum; `any` agrees.
    fn check_query(trees: &[&Tlas], boxes: &[Aabb], q: &Q) -> Vec<u32> {
        let want = brute(boxes, q);
        let ids: Vec<u32> = want.iter().map(|h| h.0).collect();
        let tmin_entry = want.iter().map(|h| h.1).fold(q.tmax, f32::min);
        for t in trees {
            assert_eq!(visited(t, q), ids, "{:?} {q:?}", t.kind());
            assert_eq!(closest_t(t, boxes, q), tmin_entry, "{:?} {q:?}", t.kind());
            let occluder = |i: u32| i % 4 == 1;
            let mut seen = Vec::new();
            let stopped = t.any(q.o, q.d, q.tmin, q.tmax, |i| {
                seen.push(i);
                occluder(i)
            });
            assert_eq!(stopped, ids.iter().any(|&i| occluder(i)), "{q:?}");
            assert!(seen.iter().all(|i| ids.binary_search(i).is_ok()));
            let mut all = Vec::new();
            assert!(!t.any(q.o, q.d, q.tmin, q.tmax, |i| {
                all.push(i);
                false
            }));
            all.sort_unstable();
            assert_eq!(all, ids);
        }
        ids
    }

    fn check_structure(t: &Tlas, boxes: &[Aabb]) {
        let n = boxes.len();
        assert_eq!(t.len(), n);
        let tree = t.tree_nodes();
        let items = &t.nodes()[tree..];
        assert_eq!(items.len(), n);
        // Every instance once among the items, with its own box.
        let mut seen = vec![false; n];
        for it in items {
            assert_eq!(it.count, 1);
            assert!(!std::mem::replace(&mut seen[it.a as usize], true));
            assert_eq!(it.aabb(), boxes[it.a as usize].sanitized());
        }
        if t.kind() == TlasKind::List {
            assert_eq!(tree, 0);
            assert!(items.iter().enumerate().all(|(i, it)| it.a == i as u32));
            return;
        }
        assert_eq!(tree == 0, n == 0);
        // Leaves cover the items once each, in order, at most MAX_LEAF each.
        let mut covered = tree;
        let mut todo = if n == 0 {
            vec![]
        } else {
            vec![(0usize, 0usize)]
        };
        let mut leaves = Vec::new();
        while let Some((i, depth)) = todo.pop() {
            assert!(depth <= STACK);
            assert!(i < tree);
            let nd = t.nodes()[i];
            let (c, k) = if nd.count == 0 {
                let c = nd.a as usize;
                assert!(c > i);
                todo.push((c, depth + 1));
                todo.push((c + 1, depth + 1));
                (c, 2)
            } else {
                assert!(nd.count as usize <= MAX_LEAF);
                leaves.push((nd.a as usize, nd.count as usize));
                (nd.a as usize, nd.count as usize)
            };
            let u = t.nodes()[c..c + k]
                .iter()
                .fold(Aabb::empty(), |u, m| u.union(m.aabb()));
            assert_eq!(u, nd.aabb());
        }
        leaves.sort_unstable();
        for (a, k) in leaves {
            assert_eq!(a, covered);
            covered += k;
        }
        assert_eq!(covered, t.nodes().len());
    }

    #[test]
    fn node_is_32_bytes() {
        assert_eq!(std::mem::size_of::<TlasNode>(), 32);
        assert_eq!(std::mem::align_of::<TlasNode>(), 4);
        let t = Tlas::build(TlasKind::Bvh, &grid_boxes(&mut Rng(7), 40));
        // At least 40 / MAX_LEAF leaves, so at least 9 tree nodes, then
        // items; fewer nodes in all than one-instance leaves would take.
        let tree = t.tree_nodes();
        assert!(tree >= 9, "{tree}");
        assert!(tree + 40 < 2 * 40 - 1, "{tree}");
        assert_eq!(
            bytemuck::cast_slice::<_, u8>(t.nodes()).len(),
            (tree + 40) * 32
        );
        assert!(t.bytes() >= (tree + 40) * 32);
    }

    #[test]
    fn aabb_basics() {
        let e = Aabb::empty();
        let b = Aabb {
            min: Vec3::new(0.0, 0.0, 0.0),
            max: Vec3::new(1.0, 2.0, 3.0),
        };
        assert_eq!(e.union(b), b);
        assert_eq!(e.area(), 0.0);
        assert_eq!(b.area(), 2.0 * (2.0 + 6.0 + 3.0));
        assert_eq!(b.center(), Vec3::new(0.5, 1.0, 1.5));
        assert_eq!(
            e.grow(Vec3::ONE).grow(Vec3::ZERO),
            Aabb {
                min: Vec3::ZERO,
                max: Vec3::ONE
            }
        );
        let inv = |d: Vec3| d.recip();
        // Origin on the min face, moving along it (dir component 0): inside.
        assert!(b.hit(Vec3::new(0.0, 1.0, -1.0), inv(Vec3::Z), 0.0, 9.0) == Some((1.0, 4.0)));
        // Same with -0, and on the max face, and on an edge.
        assert!(b
            .hit(
                Vec3::new(1.0, -0.0, -1.0),
                inv(Vec3::new(-0.0, 0.0, 1.0)),
                0.0,
                9.0
            )
            .is_some());
        assert!(b.hit(Vec3::new(1.0, 2.0, 5.0), inv(-Vec3::Z), 0.0, 9.0) == Some((2.0, 5.0)));
        // Just outside the face, parallel: miss.
        assert!(b
            .hit(Vec3::new(1.0001, 1.0, -1.0), inv(Vec3::Z), 0.0, 9.0)
            .is_none());
        // Flat box, ray in its plane.
        let f = Aabb {
            min: Vec3::ZERO,
            max: Vec3::new(1.0, 0.0, 1.0),
        };
        assert!(f.hit(Vec3::new(-1.0, 0.0, 0.5), inv(Vec3::X), 0.0, 9.0) == Some((1.0, 2.0)));
        // Entry exactly at tmax counts; past it does not.
        assert!(b
            .hit(Vec3::new(0.5, 1.0, -1.0), inv(Vec3::Z), 0.0, 1.0)
            .is_some());
        assert!(b
            .hit(Vec3::new(0.5, 1.0, -1.0), inv(Vec3::Z), 0.0, 0.99)
            .is_none());
        // Behind, and tmin past the exit.
        assert!(b
            .hit(Vec3::new(0.5, 1.0, 4.0), inv(Vec3::Z), 0.0, 9.0)
            .is_none());
        assert!(b
            .hit(Vec3::new(0.5, 1.0, -1.0), inv(Vec3::Z), 4.5, 9.0)
            .is_none());
        // NaN boxes are never hit.
        let mut n = b;
        n.min.y = f32::NAN;
        assert!(n
            .hit(Vec3::new(0.5, 1.0, -1.0), inv(Vec3::Z), 0.0, 9.0)
            .is_none());
    }

    #[test]
    fn empty_and_single() {
        for kind in [TlasKind::Bvh, TlasKind::List] {
            let t = Tlas::build(kind, &[]);
            assert!(t.is_empty());
            assert_eq!(t.len(), 0);
            t.closest(Vec3::ZERO, Vec3::X, 0.0, f32::INFINITY, |_, _| panic!());
            assert!(!t.any(Vec3::ZERO, Vec3::X, 0.0, f32::INFINITY, |_| panic!()));
            let mut t = t;
            t.refit(&[]);

            let b = Aabb {
                min: Vec3::splat(1.0),
                max: Vec3::splat(2.0),
            };
            let mut t = Tlas::build(kind, &[b]);
            assert_eq!(t.len(), 1);
            let q = Q {
                o: Vec3::ZERO,
                d: Vec3::ONE,
                tmin: 0.0,
                tmax: f32::INFINITY,
            };
            assert_eq!(check_query(&[&t], &[b], &q), vec![0]);
            let q = Q { d: -Vec3::ONE, ..q };
            assert_eq!(check_query(&[&t], &[b], &q), Vec::<u32>::new());
            let moved = Aabb {
                min: -b.max,
                max: -b.min,
            };
            t.refit(&[moved]);
            assert_eq!(check_query(&[&t], &[moved], &q), vec![0]);
        }
    }

    /// Dyadic data: the f32 test is exact, so the trees must match the f64
    /// reference exactly, faces and axis-parallel rays included.
    #[test]
    fn grid_exact() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for round in 0..40 {
            let n = [2, 3, 5, 17, 64, 200][round % 6];
            let boxes = grid_boxes(&mut rng, n);
            let bvh = Tlas::build(TlasKind::Bvh, &boxes);
            let list = Tlas::build(TlasKind::List, &boxes);
            check_structure(&bvh, &boxes);
            for _ in 0..200 {
                let q = grid_ray(&mut rng, &boxes);
                let ids = check_query(&[&bvh, &list], &boxes, &q);
                let exact: Vec<u32> = (0..n as u32)
                    .filter(|&i| exact(&boxes[i as usize], &q).is_some_and(|(a, b)| a <= b))
                    .collect();
                assert_eq!(ids, exact, "{q:?}");
            }
        }
    }

    /// Float data: outside a relative band of 1e-5 around entry = exit (or
    /// entry = tmax) the trees agree with f64; inside it either is fine.
    #[test]
    fn random_vs_f64() {
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let (mut queries, mut band) = (0usize, 0usize);
        for round in 0..30 {
            let n = [1, 2, 7, 33, 150, 500][round % 6];
            let boxes = random_boxes(&mut rng, n);
            let bvh = Tlas::build(TlasKind::Bvh, &boxes);
            let list = Tlas::build(TlasKind::List, &boxes);
            check_structure(&bvh, &boxes);
            for _ in 0..150 {
                let q = random_ray(&mut rng, &boxes);
                let ids = check_query(&[&bvh, &list], &boxes, &q);
                for (i, b) in boxes.iter().enumerate() {
                    queries += 1;
                    let got = ids.binary_search(&(i as u32)).is_ok();
                    let Some((t0, t1)) = exact(b, &q) else {
                        assert!(!got, "box {i} {q:?}");
                        continue;
                    };
                    let near = t0.is_finite()
                        && t1.is_finite()
                        && (t0 - t1).abs() <= 1e-5 * (t0.abs() + t1.abs());
                    if near {
                        band += 1;
                    } else {
                        assert_eq!(got, t0 <= t1, "box {i} {b:?} {q:?} {t0} {t1}");
                    }
                }
            }
        }
        assert!(band * 100 < queries, "{band} of {queries} in the band");
    }

    #[test]
    fn refit_matches_fresh_build() {
        let mut rng = Rng(0xdead_beef_cafe_f00d);
        for round in 0..12 {
            let n = [1, 2, 9, 100][round % 4];
            let grid = round % 2 == 0;
            let a = if grid {
                grid_boxes(&mut rng, n)
            } else {
                random_boxes(&mut rng, n)
            };
            let mut bvh = Tlas::build(TlasKind::Bvh, &a);
            let mut list = Tlas::build(TlasKind::List, &a);
            let nodes_before = bvh.nodes().len();
            // Move every box (some far), keep ids.
            let b: Vec<Aabb> = a
                .iter()
                .map(|x| {
                    let off = if grid {
                        Vec3::new(rng.int(-8, 8), rng.int(-8, 8), rng.int(-8, 8))
                    } else {
                        Vec3::new(rng.f(-60.0, 60.0), rng.f(-60.0, 60.0), rng.f(-60.0, 60.0))
                    };
                    Aabb {
                        min: x.min + off,
                        max: x.max + off,
                    }
                })
                .collect();
            let cap = bvh.bytes();
            bvh.refit(&b);
            list.refit(&b);
            assert_eq!(bvh.bytes(), cap);
            assert_eq!(bvh.nodes().len(), nodes_before);
            check_structure(&bvh, &b);
            let fresh = Tlas::build(TlasKind::Bvh, &b);
            for _ in 0..150 {
                let q = if grid {
                    grid_ray(&mut rng, &b)
                } else {
                    random_ray(&mut rng, &b)
                };
                check_query(&[&bvh, &list, &fresh], &b, &q);
            }
        }
    }

    /// NaN boxes are never hit, infinite ones can be; degenerate inputs keep
    /// the depth bound; nothing panics.
    #[test]
    fn degenerate_inputs() {
        let mut rng = Rng(42);
        let unit = Aabb {
            min: Vec3::ZERO,
            max: Vec3::ONE,
        };
        let mut sets: Vec<Vec<Aabb>> = vec![
            vec![unit; 1000],       // identical: no SAH split
            vec![Aabb::empty(); 5], // all empty
            (0..120) // exponential spacing
                .map(|i| {
                    let c = 2f32.powi(i - 60);
                    Aabb {
                        min: Vec3::splat(c),
                        max: Vec3::splat(c * 1.5),
                    }
                })
                .collect(),
        ];
        // Exponentially spaced, growing boxes: SAH peels them off one at a
        // time; without the depth bound these trees reach depth 64 and 65.
        sets.push(
            (0..250)
                .map(|i| Aabb {
                    min: Vec3::ZERO,
                    max: Vec3::splat(2f32.powi(i - 125)),
                })
                .collect(),
        );
        sets.push(
            (0..250)
                .map(|i| {
                    let c = 2f32.powi(i - 125);
                    Aabb {
                        min: Vec3::new(c, 0.0, 0.0),
                        max: Vec3::splat(c),
                    }
                })
                .collect(),
        );
        let mut mixed = random_boxes(&mut rng, 60);
        mixed[3].min.x = f32::NAN;
        mixed[7].max = Vec3::NAN;
        mixed[11] = Aabb {
            min: Vec3::splat(f32::NEG_INFINITY),
            max: Vec3::splat(f32::INFINITY),
        };
        mixed[13].max.z = f32::INFINITY;
        mixed[17] = Aabb::empty();
        mixed[19] = Aabb {
            min: Vec3::splat(f32::MAX),
            max: Vec3::splat(f32::MAX),
        };
        sets.push(mixed);
        for boxes in &sets {
            let bvh = Tlas::build(TlasKind::Bvh, boxes);
            let list = Tlas::build(TlasKind::List, boxes);
            check_structure(&bvh, boxes);
            for _ in 0..300 {
                let q = random_ray(&mut rng, boxes);
                let ids = check_query(&[&bvh, &list], boxes, &q);
                for (i, b) in boxes.iter().enumerate() {
                    if b.min.is_nan() || b.max.is_nan() || *b == Aabb::empty() {
                        assert!(ids.binary_search(&(i as u32)).is_err());
                    }
                }
                if boxes.len() == 60 {
                    assert!(
                        ids.binary_search(&11).is_ok(),
                        "the all-space box is always hit"
                    );
                }
            }
        }
        // A NaN ray must not panic either.
        let bvh = Tlas::build(TlasKind::Bvh, &sets[5]);
        bvh.closest(Vec3::NAN, Vec3::X, 0.0, f32::INFINITY, |_, t| t);
        bvh.any(Vec3::ZERO, Vec3::NAN, f32::NAN, f32::NAN, |_| false);
        bvh.closest(Vec3::ZERO, Vec3::X, 0.0, f32::INFINITY, |_, _| f32::NAN);
    }

    /// Rays aimed at points on box edges and corners graze them: every box the
    /// f64 reference hits (no band) must be reported, by `hit` and the trees.
    #[test]
    fn conservative_at_edges() {
        let mut rng = Rng(0x0bad_5eed);
        let (mut grazing, mut total) = (0, 0);
        for _ in 0..20 {
            let boxes = random_boxes(&mut rng, 50);
            let bvh = Tlas::build(TlasKind::Bvh, &boxes);
            for _ in 0..400 {
                let b = boxes[rng.below(50) as usize];
                let mut p = Vec3::ZERO;
                let free = rng.below(4) as usize; // 3: a corner
                for k in 0..3 {
                    p[k] = if k == free {
                        rng.f(b.min[k], b.max[k])
                    } else if rng.below(2) == 0 {
                        b.min[k]
                    } else {
                        b.max[k]
                    };
                }
                let o = Vec3::new(
                    rng.f(-150.0, 150.0),
                    rng.f(-150.0, 150.0),
                    rng.f(-150.0, 150.0),
                );
                let q = Q {
                    o,
                    d: p - o,
                    tmin: 0.0,
                    tmax: f32::INFINITY,
                };
                let ids = visited(&bvh, &q);
                for (i, b) in boxes.iter().enumerate() {
                    let Some((t0, t1)) = exact(b, &q) else {
                        continue;
                    };
                    if t0 <= t1 {
                        total += 1;
                        let h = b.hit(q.o, q.d.recip(), q.tmin, q.tmax);
                        assert!(h.is_some(), "box {i} {b:?} {q:?} {t0} {t1}");
                        assert!(ids.binary_search(&(i as u32)).is_ok());
                        grazing += usize::from(h.unwrap().0 > h.unwrap().1);
                    }
                }
            }
        }
        // The slack is what keeps these: without it they would be misses.
        assert!(grazing > 0, "no grazing case among {total} hits");
    }

    /// Front to back: the List kind visits in entry order, and in a lattice
    /// of boxes the BVH with a shrinking visit touches few of the boxes hit.
    #[test]
    fn near_first() {
        let mut rng = Rng(99);
        let mut boxes = Vec::new();
        for x in 0..12 {
            for y in 0..12 {
                for z in 0..12 {
                    let c = Vec3::new(x as f32, y as f32, z as f32);
                    boxes.push(Aabb {
                        min: c,
                        max: c + 0.8,
                    });
                }
            }
        }
        let bvh = Tlas::build(TlasKind::Bvh, &boxes);
        let list = Tlas::build(TlasKind::List, &boxes);
        let (mut hits, mut calls, mut list_calls) = (0, 0, 0);
        for _ in 0..300 {
            let o = Vec3::new(rng.f(-30.0, 42.0), rng.f(-30.0, 42.0), -30.0);
            let p = Vec3::new(rng.f(0.0, 12.0), rng.f(0.0, 12.0), rng.f(0.0, 12.0));
            let q = Q {
                o,
                d: p - o,
                tmin: 0.0,
                tmax: f32::INFINITY,
            };
            let inv = q.d.recip();
            let entry = |i: u32| boxes[i as usize].hit(q.o, inv, q.tmin, q.tmax).unwrap().0;
            let mut last = f32::NEG_INFINITY;
            list.closest(q.o, q.d, q.tmin, q.tmax, |i, tm| {
                assert!(entry(i) >= last);
                last = entry(i);
                tm
            });
            hits += brute(&boxes, &q).len();
            bvh.closest(q.o, q.d, q.tmin, q.tmax, |i, tm| {
                calls += 1;
                entry(i).min(tm)
            });
            list.closest(q.o, q.d, q.tmin, q.tmax, |i, tm| {
                list_calls += 1;
                entry(i).min(tm)
            });
        }
        assert!(hits > 2000, "{hits}");
        assert!(list_calls <= 300, "the list stops after its first hit");
        assert!(calls * 4 < hits, "{calls} visits for {hits} box hits");
    }
}
