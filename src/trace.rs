//! The reference per-ray kernels: exact closest hit and any hit through the
//! N-tree and its line spaces, and brute force over all triangles.
//!
//! One hierarchical 3D-DDA walks the tree front to back. A cell's boundary
//! crossings are `t = base + j·scale` per axis, so a child's frame is derived
//! from its parent's in three multiply-adds, and the chord of the line through
//! a child (entry face, exit face and the two points) falls out of the parent's
//! DDA state. Before a filled inner child is entered its line space is asked
//! whether the shaft holding that chord contains any geometry; an empty shaft
//! proves the ray misses everything in the child. (Not asked for the children
//! that hold the start of a segment starting inside the root: see `walk_with`.)
//! Exact walks start and end where the line crosses the mesh's bounds
//! (widened past the position error): a ray that hits a flat mesh steps
//! straight into the cell it hits, not through the empty cells before it.
//! An exact any hit needs no order: a segment that leaves the root from
//! inside (a shadow ray) is walked from the root's exit back to its start,
//! which meets an occluder's near side before the cells of the surface the
//! ray leaves.
//!
//! [`Tracer::closest_hits`] and [`Tracer::any_hits`] trace runs of eight
//! neighbouring rays as one packet where the CPU runs x86-64-v3 (`packet`),
//! with the same answers bit for bit: the packet's rays share one walk.
//!
//! Robustness: directions are scaled by a power of two (exact) and components
//! below `2^-80` of the largest are replaced by ±`2^-80` for stepping only, so
//! no reciprocal is infinite and no `0·∞` arises; triangle tests always use the
//! caller's ray. Origins farther than a few root sizes away are moved (for
//! stepping only) to the root's entry point, computed in double precision, so
//! stepping error stays a few ulps of the root size. That error is covered by
//! the baker's cell margin (`ntree::CELL_MARGIN`), patch lookups closer than
//! [`LOOKUP_ERROR`] to a patch border are answered "filled", and every `t`
//! bound used to prune or stop is widened by a relative slack.

use std::mem::MaybeUninit;

use glam::Vec3;

use crate::format::{triangle_unchecked, AssetView, MAX_DEPTH};
use crate::geom::{with_axes, AxisOrder, LaneHits, Prepared, RayError};
use crate::lanes::{F4, M4};
use crate::linespace::{bit, patch_of, shaft_index, PATCH_SHRINK};
use crate::solid::SolidShafts;

#[cfg(target_arch = "x86_64")]
mod packet;

/// Rays that [`Tracer::closest_hits`] and [`Tracer::any_hits`] trace
/// together.
pub const PACKET: usize = 8;

/// Bound on the tracer's position error, as a fraction of the root size.
pub const LOOKUP_ERROR: f32 = 1.0 / 262_144.0;

/// Relative slack on `t` comparisons that prune cells or stop the walk.
pub(crate) const T_SLACK: f32 = 1.0 / 262_144.0;

/// A ray in an asset's local frame. `tmin >= 0`, `tmax >= tmin` (may be ∞).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub dir: Vec3,
    pub tmin: f32,
    pub tmax: f32,
}

impl Ray {
    pub fn new(origin: Vec3, dir: Vec3) -> Ray {
        Ray {
            origin,
            dir,
            tmin: 0.0,
            tmax: f32::INFINITY,
        }
    }

    /// The ray over `[tmin, tmax]`.
    pub fn segment(origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Ray {
        Ray {
            origin,
            dir,
            tmin,
            tmax,
        }
    }

    /// Rejects rays no query can answer: a bad interval, a non-finite origin
    /// or direction, a zero direction.
    pub fn check(&self) -> Result<(), RayError> {
        self.check_interval()?;
        if !self.origin.is_finite() || !self.dir.is_finite() {
            return Err(RayError::NotFinite);
        }
        if self.dir == Vec3::ZERO {
            return Err(RayError::ZeroDirection);
        }
        Ok(())
    }

    /// The first of [`Self::check`]'s checks (the others are
    /// [`Prepared::new`]'s too).
    fn check_interval(&self) -> Result<(), RayError> {
        if !(self.tmin.is_finite() && self.tmin >= 0.0)
            || self.tmax.is_nan()
            || self.tmax < self.tmin
        {
            return Err(RayError::BadInterval);
        }
        Ok(())
    }
}

/// A hit: distance along the ray (in units of the ray's direction), the
/// triangle's index in the source mesh, and barycentrics of vertices 1 and 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

/// Which acceleration answers a query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Accel {
    /// N-tree with line-space lookups (the default).
    #[default]
    LineSpace,
    /// The same N-tree walk without line-space lookups.
    Tree,
    /// Every triangle, no structure: the reference.
    Brute,
}

/// How a shadow ray may answer "blocked" before it meets a triangle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Shadow {
    /// Only a triangle hit blocks: the same answer as brute force.
    #[default]
    Exact,
    /// Blocked on reaching a node at depth `level` or deeper (root: 0) whose
    /// shaft for the ray is filled and whose entry lies more than `near`
    /// node sizes of that level from the origin; exact closer in, where the
    /// surface the ray leaves fills every shaft.
    Shaft { level: u32, near: f32 },
    /// Blocked on entering an asset's root, more than `near` root sizes
    /// from the origin, through a shaft that [`SolidShafts`] marks solid
    /// (every sampled line through it hits the asset); exact otherwise.
    Solid { near: f32 },
}

impl std::fmt::Display for Shadow {
    /// The command-line spelling: `exact` or `approx:L,near=X`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Shadow::Exact => write!(f, "exact"),
            Shadow::Shaft { level, near } => write!(f, "approx:{level},near={near}"),
            Shadow::Solid { near } => write!(f, "solid:near={near}"),
        }
    }
}

/// Per-ray setup shared by every query kind.
#[derive(Clone, Copy)]
struct Setup {
    pr: Prepared,
    tmin: f32,
    tmax: f32,
}

fn setup(ray: &Ray) -> Result<Setup, RayError> {
    // Prepared::new refuses what the rest of `check` would.
    ray.check_interval()?;
    let pr = Prepared::new(ray.origin, ray.dir)?;
    Ok(Setup {
        tmin: pr.to_internal_t(ray.tmin),
        // No hit beyond f32::MAX in the caller's units counts: its `t`
        // could not be reported (with a tiny direction, a near hit's `t`
        // is huge). The scaling is by a power of two, exact and monotone,
        // so a hit within the converted bound converts back to a finite `t`.
        tmax: pr.to_internal_t(ray.tmax.min(f32::MAX)),
        pr,
    })
}

/// The line a walk steps along, in the ray's internal units: the caller's
/// ray, or the same segment from its far end (see `walk_with`).
struct Line {
    origin: Vec3,
    dir: Vec3,
    tmin: f32,
    tmax: f32,
}

/// See [`Tracer::start`] (the stepping constants stay in the caller's
/// [`Walk`]: they are a few hundred bytes, and moving them cost two copies a
/// ray).
struct Start {
    inv: Vec3,
    base0: [f32; 3],
    t_near: f32,
    a_in: usize,
    t_far: f32,
    a_out: usize,
    t_shift: f32,
    t_start: f32,
    t_end: f32,
    /// Whether the line's interval starts inside the root, and whether it
    /// ends beyond the root's exit (before any clipping to the mesh bounds).
    from_inside: bool,
    to_exit: bool,
}

/// A tracer over one asset.
#[derive(Clone, Copy)]
pub struct Tracer<'a> {
    view: AssetView<'a>,
    n: u32,
    depth: usize,
    root_min: Vec3,
    root_size: f32,
    accel: Accel,
    solid: Option<&'a [u32]>,
    /// Whether leaves hold [`LARGE_LEAF`] or more references on average.
    large_leaves: bool,
    /// Whether the triangles outgrow [`PREFETCH_FROM`] bytes: only then is a
    /// leaf's triangles' prefetch worth its loop.
    prefetch: bool,
    /// Per level: lookup margin in patch units (the same for every ray).
    margin: [f32; MAX_DEPTH as usize],
    /// The mesh's bounds widened by [`BOUNDS_PAD`] root sizes (rounded
    /// outwards): exact walks start and end where the line crosses them.
    clip_min: Vec3,
    clip_max: Vec3,
    /// Whether walks run their x86-64-v3 code ([`runs_v3`]).
    #[cfg(target_arch = "x86_64")]
    v3: bool,
}

/// The instruction set new tracers walk with, for reports: `x86-64-v3`
/// where the CPU has it (unless `LINESPACE_ISA=baseline`), else the
/// build's target: `x86-64-v2` as `.cargo/config.toml` sets it, else the
/// architecture's name (`x86_64` for older x86-64 targets).
pub fn walk_isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if runs_v3() {
        return "x86-64-v3";
    }
    if cfg!(all(target_feature = "sse4.2", target_feature = "popcnt")) {
        "x86-64-v2"
    } else {
        std::env::consts::ARCH
    }
}

/// Whether walks use their x86-64-v3 code: where the CPU has every
/// feature that the `#[target_feature]`s here enable, unless the
/// environment sets `LINESPACE_ISA=baseline` (the build's target code, to
/// compare the two; `auto`, the default, picks).
#[cfg(target_arch = "x86_64")]
fn runs_v3() -> bool {
    static V3: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *V3.get_or_init(|| {
        let cpu = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
            && std::arch::is_x86_feature_detected!("f16c")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("lzcnt")
            && std::arch::is_x86_feature_detected!("movbe");
        let wanted = match std::env::var("LINESPACE_ISA").as_deref() {
            Err(_) | Ok("auto") => true,
            Ok("baseline") => false,
            Ok(other) => {
                eprintln!("linespace: LINESPACE_ISA={other:?} is neither `auto` nor `baseline`; using auto");
                true
            }
        };
        cpu && wanted
    })
}

/// How far the clipping box lies outside the mesh's bounds, in root sizes:
/// beyond the tracer's position error ([`LOOKUP_ERROR`]) and within the
/// baker's cell margin, so a walk started on it begins before every cell
/// the line meets inside the bounds.
const BOUNDS_PAD: f64 = 1.0 / 131_072.0;

/// Triangle arrays smaller than this stay in cache between rays.
const PREFETCH_FROM: usize = 1 << 18;

/// Early answers a shadow walk may give (see [`Shadow`]): "blocked" at a
/// filled shaft of depth >= `level` entered beyond internal `t`, or at a
/// solid root shaft entered beyond it.
#[derive(Clone, Copy)]
struct Early<'b> {
    level: usize,
    t: f32,
    root_solid: Option<&'b [u32]>,
}

impl Early<'_> {
    const NONE: Early<'static> = Early {
        level: usize::MAX,
        t: f32::INFINITY,
        root_solid: None,
    };
}

/// One level of the walk: the node, its DDA state and the ray interval
/// left. Per axis quantities are lanes 0..3 of an [`F4`] (lane 3 is
/// unused), so that a step updates all three in a few instructions.
#[derive(Clone, Copy)]
struct Frame {
    node: u32,
    /// The current cell, `x + n·(y + n·z)` (meaningless once a step has
    /// left the node: such a frame is never stepped again).
    lin: i32,
    /// `t` at the node's low boundary per axis.
    base: F4,
    /// The current cell per axis (small integers, exact in `f32`).
    idx: F4,
    /// `t` of the next boundary crossing per axis.
    next: F4,
    t_cur: f32,
    t_end: f32,
}

/// Slots of the mailbox (a power of two). Callgrind, against a ring of the
/// last 8: bunny camera hits 5.4% fewer instructions with 128 slots, 5.1%
/// with 64, 3.9% with 16; 256 counted more than 128.
const MAIL_SLOTS: usize = 128;

/// Leaves holding this many triangle references on average are tested out
/// of line, in a loop compiled once per axis order: there a ray tests
/// dozens of triangles.
const LARGE_LEAF: u64 = 8;

/// The triangles a ray tested, one slot per `prim mod MAIL_SLOTS`
/// (`u32::MAX` is empty): a repeat is missed only when another triangle
/// took its slot.
struct Mailbox {
    ids: [u32; MAIL_SLOTS],
}

impl Mailbox {
    #[inline(always)]
    fn new() -> Self {
        Mailbox {
            ids: [u32::MAX; MAIL_SLOTS],
        }
    }
}

/// What a leaf's tests ask of the triangles a ray tested: one ray's
/// [`Mailbox`], or one lane of a packet's.
trait Mail {
    /// Whether `prim` was tested; if not, records it (the caller tests it
    /// before it leaves the leaf, unless an any-hit ends the walk).
    fn seen(&mut self, prim: u32) -> bool;
}

impl Mail for Mailbox {
    #[inline(always)]
    fn seen(&mut self, prim: u32) -> bool {
        let slot = &mut self.ids[prim as usize & (MAIL_SLOTS - 1)];
        if *slot == prim {
            return true;
        }
        *slot = prim;
        false
    }
}

/// The closest hit so far: `(t, prim, u, v)`.
type Best = Option<(f32, u32, f32, f32)>;

/// How a walk tests its leaves, chosen per asset by their mean size.
trait LeafTests {
    /// # Safety
    /// Every entry of `list` must be below `t`'s triangle count (a leaf's
    /// list of `t`'s asset).
    unsafe fn test<const ANY: bool, W: Width>(
        t: &Tracer<'_>,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
        width: W,
    ) -> bool;
}

/// Small leaves: tested in line in the walk.
struct SmallLeaves;

impl LeafTests for SmallLeaves {
    #[inline(always)]
    unsafe fn test<const ANY: bool, W: Width>(
        t: &Tracer<'_>,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
        width: W,
    ) -> bool {
        // SAFETY: the caller's `list`.
        unsafe { t.leaf_loop::<ANY, W>(list, s, best, mail, s.pr.axis_order(), width) }
    }
}

/// Large leaves: a loop compiled once per axis order (constant vertex
/// offsets), out of line so the walk stays small.
struct LargeLeaves;

impl LeafTests for LargeLeaves {
    #[inline(always)]
    unsafe fn test<const ANY: bool, W: Width>(
        t: &Tracer<'_>,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
        _: W,
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        if W::V3 {
            // SAFETY: only `Eight` sets `V3`, and one exists only where the
            // CPU has `runs_v3`'s features; the caller's `list`.
            return unsafe { t.large_leaf_v3::<ANY>(list, s, best, mail) };
        }
        // SAFETY: the caller's `list`.
        unsafe { t.large_leaf_base::<ANY>(list, s, best, mail) }
    }
}

/// The most triangles one batch of a leaf's tests holds.
const MAX_BATCH: usize = 8;

/// How many of a leaf's triangles are tested at once, with which
/// instructions.
trait Width: Copy {
    /// At most [`MAX_BATCH`].
    const N: usize;
    /// Whether this width's code is compiled for x86-64-v3 ([`Eight`]).
    const V3: bool;
    type Array: std::ops::Index<usize, Output = f32>;
    /// The tests of the first [`Self::N`] triangles of `batch` (see
    /// [`Prepared::intersect4`]).
    ///
    /// # Safety
    /// Those entries must be below `tris.len()`.
    unsafe fn intersect(
        self,
        pr: &Prepared,
        tris: &[[f32; 9]],
        batch: &[u32; MAX_BATCH],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> LaneHits<Self::Array>;
}

/// Four lanes ([`F4`]: SSE on x86-64, which every x86-64 CPU runs).
#[derive(Clone, Copy)]
struct Four;

impl Width for Four {
    const N: usize = 4;
    const V3: bool = false;
    type Array = [f32; 4];
    #[inline(always)]
    unsafe fn intersect(
        self,
        pr: &Prepared,
        tris: &[[f32; 9]],
        batch: &[u32; MAX_BATCH],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> LaneHits<[f32; 4]> {
        // Element by element: the batch was just written one element at a
        // time, and a wide load of it would wait for those stores.
        pr.intersect4(
            // SAFETY: the caller's.
            std::array::from_fn(|j| unsafe { triangle_unchecked(tris, batch[j]) }),
            tmin,
            tmax,
            axes,
        )
    }
}

/// Eight lanes (AVX2), in a module of its own so that only its unsafe
/// constructor makes one: a value exists only where [`runs_v3`]'s
/// features run.
#[cfg(target_arch = "x86_64")]
mod eight {
    #[derive(Clone, Copy)]
    pub(super) struct Eight(());

    impl Eight {
        /// # Safety
        /// The CPU must have [`super::runs_v3`]'s features.
        #[inline(always)]
        pub(super) unsafe fn new() -> Eight {
            Eight(())
        }
    }
}
#[cfg(target_arch = "x86_64")]
use eight::Eight;

#[cfg(target_arch = "x86_64")]
impl Width for Eight {
    const N: usize = 8;
    const V3: bool = true;
    type Array = [f32; 8];
    #[inline(always)]
    unsafe fn intersect(
        self,
        pr: &Prepared,
        tris: &[[f32; 9]],
        batch: &[u32; MAX_BATCH],
        tmin: f32,
        tmax: f32,
        axes: impl AxisOrder,
    ) -> LaneHits<[f32; 8]> {
        // Element by element, as `Four` does.
        // SAFETY: the caller's.
        let v = std::array::from_fn(|j| unsafe { triangle_unchecked(tris, batch[j]) });
        // SAFETY: an `Eight` exists only where the CPU runs AVX2.
        unsafe { pr.intersect8(v, tmin, tmax, axes) }
    }
}

/// Per-ray stepping constants (per axis in lanes 0..3, lane 3 ±0).
struct Walk {
    pos: [bool; 3],
    /// `pos` as 1 or 0, and the step per axis, ±1.
    pos_f: F4,
    step_f: F4,
    /// How [`Frame::lin`] changes on a step along each axis.
    lin_step: [i32; 3],
    /// Per level: `t` per cell, and cells per unit `t`.
    scale: [F4; MAX_DEPTH as usize],
    inv_scale: [F4; MAX_DEPTH as usize],
    slack: f32,
}

impl Walk {
    fn new() -> Walk {
        let zero = F4::splat(0.0);
        Walk {
            pos: [false; 3],
            pos_f: zero,
            step_f: zero,
            lin_step: [0; 3],
            scale: [zero; MAX_DEPTH as usize],
            inv_scale: [zero; MAX_DEPTH as usize],
            slack: 0.0,
        }
    }

    /// Sets the direction's signs (`pos`: towards +axis) for a tree of `n`.
    fn set_signs(&mut self, pos: [bool; 3], n: u32) {
        let n = n as i32;
        let step = pos.map(|p| if p { 1 } else { -1 });
        self.pos = pos;
        self.pos_f = F4::new([pos[0] as u8, pos[1] as u8, pos[2] as u8, 0].map(f32::from));
        self.step_f = F4::new([step[0], step[1], step[2], 0].map(|s| s as f32));
        self.lin_step = [step[0], step[1] * n, step[2] * n * n];
    }

    /// Turns these into the constants of the opposite direction: negated,
    /// exactly (`slack` is the entry's).
    fn reverse(&mut self, depth: usize, n: u32) {
        self.set_signs(self.pos.map(|p| !p), n);
        for l in 0..depth {
            self.scale[l] = -self.scale[l];
            self.inv_scale[l] = -self.inv_scale[l];
        }
    }
}

impl<'a> Tracer<'a> {
    pub fn new(view: AssetView<'a>, accel: Accel) -> Tracer<'a> {
        let h = view.header();
        let (nf, root_size) = (h.n as f32, h.root_size);
        let cell0 = root_size / nf;
        let pad = f64::from(root_size) * BOUNDS_PAD;
        let mut margin = [0.0; MAX_DEPTH as usize];
        let mut div = 1.0f32;
        for m in margin.iter_mut().take(h.depth as usize) {
            *m = PATCH_SHRINK as f32 + LOOKUP_ERROR * root_size * div / cell0;
            div *= nf;
        }
        Tracer {
            view,
            n: h.n,
            depth: h.depth as usize,
            root_min: Vec3::from(h.root_min),
            root_size: h.root_size,
            accel,
            solid: None,
            large_leaves: u64::from(h.leaf_refs) >= LARGE_LEAF * u64::from(h.leaves.max(1)),
            prefetch: std::mem::size_of_val(view.triangles()) >= PREFETCH_FROM,
            margin,
            clip_min: Vec3::from(h.bounds_min.map(|b| widened(b, -pad))),
            clip_max: Vec3::from(h.bounds_max.map(|b| widened(b, pad))),
            #[cfg(target_arch = "x86_64")]
            v3: runs_v3(),
        }
    }

    /// Walks with the code compiled for the build's target even where the
    /// CPU runs x86-64-v3, as `LINESPACE_ISA=baseline` does for every
    /// tracer: the answers are the same, bit for bit.
    pub fn baseline_isa(self) -> Self {
        #[cfg(target_arch = "x86_64")]
        return Tracer { v3: false, ..self };
        #[cfg(not(target_arch = "x86_64"))]
        self
    }

    /// Lets [`Shadow::Solid`] queries use `solid` (built for this asset).
    pub fn with_solid(mut self, solid: &'a SolidShafts) -> Self {
        self.solid = Some(&solid.words);
        self
    }

    pub fn n(&self) -> u32 {
        self.n
    }

    /// The asset this tracer walks.
    pub fn view(&self) -> AssetView<'a> {
        self.view
    }

    pub fn closest_hit(&self, ray: &Ray) -> Result<Option<Hit>, RayError> {
        let s = setup(ray)?;
        let best = match self.accel {
            Accel::Brute => self.brute::<false>(&s),
            _ => self.walk::<false>(&s, Early::NONE),
        };
        Ok(best.map(|(t, prim, u, v)| Hit {
            t: s.pr.to_user_t(t),
            prim,
            u,
            v,
        }))
    }

    /// The closest hits of `rays` in order, as [`Self::closest_hit`]
    /// answers each, appended to `out`; returns how many were traced
    /// together. Where the CPU runs x86-64-v3, runs of eight valid rays that
    /// share their dominant axis and its sign (neighbouring camera rays),
    /// with origins within 64 root sizes, are traced as one packet, which
    /// walks the cells once for all of them and tests each triangle against
    /// them in lanes (see `packet`); the others one by one. Packets walk the
    /// tree without line-space lookups.
    pub fn closest_hits(
        &self,
        rays: &[Ray],
        out: &mut Vec<Result<Option<Hit>, RayError>>,
    ) -> usize {
        self.in_packets::<false, _>(rays, out, |r| self.closest_hit(r), Ok)
    }

    /// Exact any hits of `rays` in order, as [`Self::any_hit`] answers
    /// each, appended to `out`, traced eight together as
    /// [`Self::closest_hits`] does (shadow rays from neighbouring pixels to
    /// one light make packets).
    pub fn any_hits(&self, rays: &[Ray], out: &mut Vec<Result<bool, RayError>>) -> usize {
        self.in_packets::<true, _>(rays, out, |r| self.any_hit(r), |h| Ok(h.is_some()))
    }

    /// Runs of eight `rays` as packets where they make one, else `one` by
    /// one; a packet's hits become answers by `answer`.
    fn in_packets<const ANY: bool, A>(
        &self,
        rays: &[Ray],
        out: &mut Vec<A>,
        one: impl Fn(&Ray) -> A,
        answer: impl Fn(Option<Hit>) -> A,
    ) -> usize {
        #[cfg(target_arch = "x86_64")]
        if self.v3 && self.accel != Accel::Brute {
            let mut together = 0;
            let mut chunks = rays.chunks_exact(PACKET);
            for c in &mut chunks {
                let c = c.try_into().expect("chunks of PACKET rays");
                // SAFETY: `v3` is set only where the CPU has `runs_v3`'s features.
                match unsafe { self.packet_v3::<ANY>(c) } {
                    Some(hits) => {
                        out.extend(hits.map(&answer));
                        together += PACKET;
                    }
                    None => out.extend(c.iter().map(&one)),
                }
            }
            out.extend(chunks.remainder().iter().map(&one));
            return together;
        }
        out.extend(rays.iter().map(one));
        let _ = answer;
        0
    }

    pub fn any_hit(&self, ray: &Ray) -> Result<bool, RayError> {
        self.occluded(ray, Shadow::Exact)
    }

    /// Any hit, or blocked early as `shadow` allows (brute force and the
    /// plain tree walk are always exact).
    pub fn occluded(&self, ray: &Ray, shadow: Shadow) -> Result<bool, RayError> {
        let s = setup(ray)?;
        let per_t = 1.0 / s.pr.dir.length();
        Ok(match self.accel {
            Accel::Brute => self.brute::<true>(&s),
            Accel::Tree => self.walk::<true>(&s, Early::NONE),
            Accel::LineSpace => {
                let early = match shadow {
                    Shadow::Exact => Early::NONE,
                    Shadow::Shaft { level, near } => Early {
                        level: level as usize,
                        t: near * self.root_size / (self.n as f32).powi(level as i32) * per_t,
                        root_solid: None,
                    },
                    Shadow::Solid { near } => Early {
                        t: near * self.root_size * per_t,
                        root_solid: self.solid,
                        ..Early::NONE
                    },
                };
                self.walk::<true>(&s, early)
            }
        }
        .is_some())
    }

    fn brute<const ANY: bool>(&self, s: &Setup) -> Option<(f32, u32, f32, f32)> {
        let mut best = None;
        let count = self.view.triangles().len() as u32;
        for first in (0..count).step_by(Four::N) {
            // A short last batch repeats the last triangle.
            let batch = std::array::from_fn(|j| (first + j as u32).min(count - 1));
            // SAFETY: every index is below `count`.
            if unsafe {
                self.test_batch::<ANY, Four>(&batch, s, &mut best, s.pr.axis_order(), Four)
            } {
                break;
            }
        }
        best
    }

    /// Tests a leaf's triangles, keeping the closest hit (ties: lowest index).
    /// Triangles span several leaves; `mail` remembers the last few tested so
    /// that a ray does not test one twice in a row of cells (a repeat test
    /// could not change the answer: `tmax` only shrinks).
    ///
    /// # Safety
    /// `leaf` must be below the asset's leaf count.
    #[inline(always)]
    unsafe fn leaf<const ANY: bool, L: LeafTests, W: Width>(
        &self,
        leaf: usize,
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
        width: W,
    ) -> bool {
        // SAFETY: the caller's `leaf`; a leaf's list holds references below
        // the triangle count (checked).
        unsafe { L::test::<ANY, W>(self, self.leaf_list(leaf), s, best, mail, width) }
    }

    /// The child of `node` in cell `lin` (`x + n·(y + n·z)`), if filled: a
    /// leaf's index at the deepest level, else an inner node's.
    ///
    /// # Safety
    /// `node` must be an inner node (the root or a filled child of the
    /// level above) and `lin` below `n³`.
    #[inline(always)]
    unsafe fn child_at(&self, node: u32, lin: usize) -> Option<u32> {
        // SAFETY: the caller's.
        let word = unsafe { self.view.occupancy_unchecked(node as usize, lin) };
        let b = 1u32 << (lin & 31);
        (word.bits & b != 0).then(|| {
            // SAFETY: the caller's `node`; the view's ranks are checked, so
            // the result is a node of the next level or a leaf.
            let first = unsafe { self.view.first_child_unchecked(node as usize) };
            first + word.rank + (word.bits & (b - 1)).count_ones()
        })
    }

    /// A leaf's triangle references, their triangles' prefetch asked for.
    ///
    /// # Safety
    /// `leaf` must be below the asset's leaf count.
    #[inline(always)]
    unsafe fn leaf_list(&self, leaf: usize) -> &'a [u32] {
        // SAFETY: the caller's.
        let list = unsafe { self.view.leaf_unchecked(leaf) };
        if self.prefetch {
            prefetch_triangles(self.view.triangles(), list);
        }
        list
    }

    /// [`LargeLeaves`]' tests of `list`: compiled once per axis order.
    ///
    /// # Safety
    /// As [`LeafTests::test`]'s.
    #[inline(always)]
    unsafe fn large_leaf<const ANY: bool, W: Width>(
        &self,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
        width: W,
    ) -> bool {
        // SAFETY: the caller's `list`.
        with_axes!(s.pr, |axes| unsafe {
            self.leaf_loop::<ANY, W>(list, s, best, mail, axes, width)
        })
    }

    /// [`Self::large_leaf`] for the build's target, out of line.
    ///
    /// # Safety
    /// As [`LeafTests::test`]'s.
    #[inline(never)]
    unsafe fn large_leaf_base<const ANY: bool>(
        &self,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
    ) -> bool {
        // SAFETY: the caller's `list`.
        unsafe { self.large_leaf::<ANY, Four>(list, s, best, mail, Four) }
    }

    /// [`Self::large_leaf`] compiled for x86-64-v3, out of line.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
    #[inline(never)]
    fn large_leaf_v3<const ANY: bool>(
        &self,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut Mailbox,
    ) -> bool {
        // SAFETY: this function runs only where the CPU has these features.
        let eight = unsafe { Eight::new() };
        // SAFETY: the caller's `list`.
        unsafe { self.large_leaf::<ANY, Eight>(list, s, best, mail, eight) }
    }

    /// The triangle tests of one leaf's `list`, with the ray's axis order,
    /// [`Width::N`] at a time (see [`Prepared::intersect4`]). A short last
    /// batch repeats its last triangle; one of at most four is tested four
    /// wide, which costs less than eight lanes.
    ///
    /// # Safety
    /// As [`LeafTests::test`]'s.
    #[inline(always)]
    unsafe fn leaf_loop<const ANY: bool, W: Width>(
        &self,
        list: &[u32],
        s: &Setup,
        best: &mut Best,
        mail: &mut impl Mail,
        axes: impl AxisOrder,
        width: W,
    ) -> bool {
        let mut batch = [0u32; MAX_BATCH];
        let mut k = 0;
        for &prim in list {
            if mail.seen(prim) {
                continue;
            }
            batch[k] = prim;
            k += 1;
            // SAFETY (the three tests): a batch holds entries of `list`.
            if k == W::N {
                if unsafe { self.test_batch::<ANY, W>(&batch, s, best, axes, width) } {
                    return true;
                }
                k = 0;
            }
        }
        if k == 0 {
            return false;
        }
        let last = batch[k - 1];
        if W::N > Four::N && k <= Four::N {
            batch[k..Four::N].fill(last);
            return unsafe { self.test_batch::<ANY, Four>(&batch, s, best, axes, Four) };
        }
        batch[k..W::N].fill(last);
        unsafe { self.test_batch::<ANY, W>(&batch, s, best, axes, width) }
    }

    /// Tests `batch`'s triangles together, keeping the closest hit (ties:
    /// lowest index); all are tested against the `tmax` of the batch's
    /// start, which picks the same hit as testing them one by one.
    ///
    /// # Safety
    /// The first [`Width::N`] entries of `batch` must be below the
    /// triangle count.
    #[inline(always)]
    unsafe fn test_batch<const ANY: bool, W: Width>(
        &self,
        batch: &[u32; MAX_BATCH],
        s: &Setup,
        best: &mut Best,
        axes: impl AxisOrder,
        width: W,
    ) -> bool {
        let tmax = best.map_or(s.tmax, |b| b.0);
        // SAFETY: the caller's.
        let h = unsafe { width.intersect(&s.pr, self.view.triangles(), batch, s.tmin, tmax, axes) };
        let mut hits = h.hits;
        while hits != 0 {
            let j = hits.trailing_zeros() as usize;
            hits &= hits - 1;
            let (t, prim) = (h.t[j], batch[j]);
            if ANY {
                *best = Some((t, prim, h.b1[j], h.b2[j]));
                return true;
            }
            if best.is_none_or(|b| t < b.0 || (t == b.0 && prim < b.1)) {
                *best = Some((t, prim, h.b1[j], h.b2[j]));
            }
        }
        false
    }

    /// The shaft of `node` holding the chord that enters at `t_near` through
    /// a face of axis `a_in` and leaves at `t_far` through a face of axis
    /// `a_out` (`base`: the node's boundary `t`s), or `None` when a patch
    /// lookup lies too close to a border to be trusted. Moving towards
    /// +axis, a ray enters through the low face and leaves through the high
    /// one; the two faces always differ.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn shaft_at(
        &self,
        w: &Walk,
        level: usize,
        base: &[f32; 3],
        t_near: f32,
        a_in: usize,
        t_far: f32,
        a_out: usize,
    ) -> Option<usize> {
        let n = self.n;
        let inv = w.inv_scale[level].to_array();
        let m = self.margin[level];
        let pa = patch_of(n, a_in, |k| (t_near - base[k]) * inv[k], m)?;
        let pb = patch_of(n, a_out, |k| (t_far - base[k]) * inv[k], m)?;
        let fa = 2 * a_in + (!w.pos[a_in]) as usize;
        let fb = 2 * a_out + w.pos[a_out] as usize;
        Some(shaft_index(n, fa, pa, fb, pb))
    }

    /// Whether `node`'s line space may hold geometry on the chord (see
    /// [`Self::shaft_at`]); an untrusted lookup answers "filled".
    ///
    /// # Safety
    /// `node` must be an inner node.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn shaft_filled(
        &self,
        w: &Walk,
        level: usize,
        node: u32,
        base: &[f32; 3],
        t_near: f32,
        a_in: usize,
        t_far: f32,
        a_out: usize,
    ) -> bool {
        self.shaft_at(w, level, base, t_near, a_in, t_far, a_out)
            .is_none_or(|s| {
                // SAFETY: the caller's `node`; `shaft_index` is below
                // `shaft_count(n)`.
                unsafe { self.view.shaft_unchecked(node as usize, s) }
            })
    }

    /// The tree walk; an `early` answer ends it as a hit with `prim = u32::MAX`.
    fn walk<const ANY: bool>(&self, s: &Setup, early: Early) -> Option<(f32, u32, f32, f32)> {
        if self.large_leaves {
            self.walk_dispatch::<ANY, LargeLeaves>(s, early)
        } else {
            self.walk_dispatch::<ANY, SmallLeaves>(s, early)
        }
    }

    /// [`Self::walk_with`] with the instructions this tracer walks with.
    #[inline(always)]
    fn walk_dispatch<const ANY: bool, L: LeafTests>(
        &self,
        s: &Setup,
        early: Early,
    ) -> Option<(f32, u32, f32, f32)> {
        #[cfg(target_arch = "x86_64")]
        if self.v3 {
            // SAFETY: `v3` is set only where the CPU has `runs_v3`'s features.
            return unsafe { self.walk_v3::<ANY, L>(s, early) };
        }
        self.walk_with::<ANY, L, Four>(s, early, Four)
    }

    /// [`Self::walk_with`] compiled for x86-64-v3 (AVX2, FMA, BMI1/2,
    /// LZCNT, F16C, MOVBE), testing triangles eight at a time.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
    #[inline(never)]
    fn walk_v3<const ANY: bool, L: LeafTests>(
        &self,
        s: &Setup,
        early: Early,
    ) -> Option<(f32, u32, f32, f32)> {
        // SAFETY: this function runs only where the CPU has these features.
        let eight = unsafe { Eight::new() };
        self.walk_with::<ANY, L, Eight>(s, early, eight)
    }

    /// Where a walk along `line` starts: the stepping constants (into `w`),
    /// the root's frame and chord, and the part of the line's interval
    /// inside the root; `None` if that is empty. With `clip`, the interval is cut to the
    /// mesh's (widened) bounds, which only exact walks may do: early
    /// answers hang on filled shafts outside them.
    #[inline(always)]
    fn start(&self, w: &mut Walk, line: &Line, clip: bool) -> Option<Start> {
        let nf = self.n as f32;
        let mut dir = line.dir;
        for k in 0..3 {
            if dir[k].abs() < TINY {
                dir[k] = TINY.copysign(dir[k]);
            }
        }
        let inv = dir.recip();
        w.set_signs([dir.x > 0.0, dir.y > 0.0, dir.z > 0.0], self.n);
        let cell0 = self.root_size / nf;
        let cells_per_t: [f32; 3] = std::array::from_fn(|k| dir[k] / cell0);
        let mut div = 1.0f32;
        for l in 0..self.depth {
            let lanes = |f: &dyn Fn(usize) -> f32| F4::new([f(0), f(1), f(2), 0.0]);
            w.scale[l] = lanes(&|k| cell0 * inv[k] / div);
            w.inv_scale[l] = lanes(&|k| cells_per_t[k] * div);
            div *= nf;
        }
        // Stepping-ray t = line's t - t_shift. Far origins are moved near
        // the root first, exactly and with the true direction: over a long
        // way the stepping direction's tiny substitutes would drift.
        let center = self.root_min + Vec3::splat(self.root_size * 0.5);
        let (origin, t_shift) = if (line.origin - center)
            .abs()
            .cmpgt(Vec3::splat(4.0 * self.root_size))
            .any()
        {
            let (o, t) = rebase(line.origin, line.dir, self.root_min, self.root_size)?;
            (o, t as f32)
        } else {
            (line.origin, 0.0)
        };
        self.enter(w, inv, origin, t_shift, line, clip)
    }

    /// [`Self::start`] from the stepping constants `w` (their `slack` is set
    /// here) and `inv` (the reciprocal of the stepping direction) and an
    /// origin near the root.
    #[inline(always)]
    fn enter(
        &self,
        w: &mut Walk,
        inv: Vec3,
        origin: Vec3,
        t_shift: f32,
        line: &Line,
        clip: bool,
    ) -> Option<Start> {
        let nf = self.n as f32;
        let root_min = self.root_min;
        let lo = (root_min - origin) * inv;
        let hi = (root_min + Vec3::splat(self.root_size) - origin) * inv;
        if !(slab_entry(lo, hi) <= slab_exit(lo, hi)) {
            return None;
        }
        // Root frame.
        let base0: [f32; 3] = lo.into();
        let lo = |k: usize, b: &[f32; 3], sc: f32| if w.pos[k] { b[k] } else { b[k] + nf * sc };
        let hi = |k: usize, b: &[f32; 3], sc: f32| if w.pos[k] { b[k] + nf * sc } else { b[k] };
        let (mut t_near, mut a_in) = (f32::NEG_INFINITY, 0);
        let (mut t_far, mut a_out) = (f32::INFINITY, 0);
        let sc0 = w.scale[0].to_array();
        // An index loop: iterating `sc0` instead made LLVM compile the whole
        // walk into 2.4–4.4% more instructions (callgrind).
        #[allow(clippy::needless_range_loop)]
        for k in 0..3 {
            let (l, h) = (lo(k, &base0, sc0[k]), hi(k, &base0, sc0[k]));
            if l > t_near {
                (t_near, a_in) = (l, k);
            }
            if h < t_far {
                (t_far, a_out) = (h, k);
            }
        }
        w.slack = (t_shift.abs() + max(t_far.abs(), t_near.abs())) * T_SLACK;
        let mut t_start = max(t_near, line.tmin - t_shift - w.slack);
        let mut t_end = min(t_far, line.tmax - t_shift + w.slack);
        let (from_inside, to_exit) = (t_start > t_near, t_end == t_far);
        if clip {
            let lo = (self.clip_min - origin) * inv;
            let hi = (self.clip_max - origin) * inv;
            t_start = max(t_start, slab_entry(lo, hi) - w.slack);
            t_end = min(t_end, slab_exit(lo, hi) + w.slack);
        }
        (t_start <= t_end).then_some(Start {
            inv,
            base0,
            t_near,
            a_in,
            t_far,
            a_out,
            t_shift,
            t_start,
            t_end,
            from_inside,
            to_exit,
        })
    }

    /// [`Self::walk`] with the leaf tests `L`.
    #[inline(always)]
    fn walk_with<const ANY: bool, L: LeafTests, W: Width>(
        &self,
        s: &Setup,
        early: Early,
        width: W,
    ) -> Option<(f32, u32, f32, f32)> {
        let n = self.n;
        let use_ls = self.accel == Accel::LineSpace;
        let line = Line {
            origin: s.pr.origin,
            dir: s.pr.dir,
            tmin: s.tmin,
            tmax: s.tmax,
        };
        let exact =
            early.t == f32::INFINITY && early.root_solid.is_none() && early.level >= self.depth;
        let mut w = Walk::new();
        let mut st = self.start(&mut w, &line, exact)?;
        let mut reversed = false;
        // An exact any hit may visit the cells in either order. A segment
        // that starts inside the root (a shadow ray leaving a surface) and
        // leaves it is walked from the root's exit back to its start: from
        // outside, the first filled shaft usually holds the occluder's near
        // side, while from the start the walk first crosses every cell of
        // the surface it leaves. Triangles are still tested with the
        // caller's ray. The far point is on the caller's line (in double
        // precision; the origin is near the root, so the product and sum
        // carry a few ulps of the root size, like any origin there).
        if ANY && exact && st.t_shift == 0.0 && st.from_inside && st.to_exit {
            let t = st.t_far;
            let back = Line {
                origin: (line.origin.as_dvec3() + line.dir.as_dvec3() * f64::from(t)).as_vec3(),
                dir: -line.dir,
                tmin: t - line.tmax,
                tmax: t - line.tmin,
            };
            w.reverse(self.depth, self.n);
            st = self.enter(&mut w, -st.inv, back.origin, 0.0, &back, exact)?;
            reversed = true;
        }
        let w = &w;
        let (t_shift, t_start, t_end) = (st.t_shift, st.t_start, st.t_end);
        if use_ls {
            let root = self.shaft_at(w, 0, &st.base0, st.t_near, st.a_in, st.t_far, st.a_out);
            // SAFETY: node 0 is the root, an inner node.
            if root.is_some_and(|r| !unsafe { self.view.shaft_unchecked(0, r) }) {
                return None;
            }
            if t_start + t_shift >= early.t
                && (early.level == 0
                    || early
                        .root_solid
                        .is_some_and(|solid| root.is_some_and(|r| bit(solid, r))))
            {
                return Some((t_start + t_shift, u32::MAX, 0.0, 0.0));
            }
        }
        let (stop_level, stop_t) = (early.level, early.t - t_shift);
        // A segment that starts inside the root starts inside one child per
        // level; for a shadow or bounce ray leaving a surface, that child's
        // shaft holds the surface, so its lookup would answer "filled" and is
        // not made. Answering "filled" is always correct (only work changes),
        // but early answers hang on shaft bits, so this holds only where none
        // can come from below the root. It also skips the start children of
        // rays from inside a root box through empty space (a camera inside
        // Sponza), whose lookups may have been empty.
        let skip_start = use_ls && stop_level >= self.depth && st.from_inside;
        // Walked back, the segment ends there instead: the same holds for the
        // children whose exit lies beyond its end.
        let skip_end = use_ls && reversed;
        // The current frame `f` lives in locals (the ancestors in `stack`):
        // updating it in place in the stack array made each step wait on
        // its own partial stores (store-to-load forwarding fails). It is
        // left uninitialised: zeroing its 512 bytes cost a call per ray, and
        // only slots below `sp`, each written by its push, are ever read.
        let mut stack = [const { MaybeUninit::<Frame>::uninit() }; MAX_DEPTH as usize];
        let base0 = F4::new([st.base0[0], st.base0[1], st.base0[2], 0.0]);
        let mut f = self.frame(w, 0, 0, base0, t_start, t_end);
        let mut sp = 0usize;
        let mut best: Option<(f32, u32, f32, f32)> = None;
        let mut best_t = f32::INFINITY; // in stepping units
        let mut mail = Mailbox::new();
        let (zero, nf4) = (F4::splat(0.0), F4::splat(n as f32));
        loop {
            if best_t + w.slack < f.t_cur {
                return best;
            }
            let tn = f.next.to_array();
            let axis = if tn[0] < tn[1] {
                if tn[0] < tn[2] {
                    0
                } else {
                    2
                }
            } else if tn[1] < tn[2] {
                1
            } else {
                2
            };
            let (idx, t_in, lin) = (f.idx, f.t_cur, f.lin as usize);
            // Advance this frame past the cell before visiting it: every
            // axis's next crossing is computed, the one of `axis` kept.
            let on = M4::lane(axis);
            let sc = w.scale[sp];
            let i = idx + w.step_f;
            f.idx = F4::select(on, i, idx);
            f.next = F4::select(on, f.base + (i + w.pos_f) * sc, f.next);
            f.lin += w.lin_step[axis];
            let t_exit = tn[axis];
            f.t_cur = t_exit;
            let mut left = ((i.lt(zero) | i.ge(nf4)) & on).bits() != 0;
            if left && t_exit + w.slack < f.t_end {
                // The node's boundary, rounded apart from its parent's, is
                // crossed before the parent's cell ends: along an axis the
                // direction barely moves on, both `t`s are huge products
                // whose difference is rounding, and leaving here would skip
                // the rest of the parent's cell. The ray runs along the
                // boundary, so it stays in this boundary cell until then.
                f.idx = idx;
                f.next = F4::select(on, F4::splat(f32::INFINITY), f.next);
                f.lin -= w.lin_step[axis];
                left = false;
            }
            let exhausted = left || t_exit > f.t_end;
            let mut pushed = false;
            // SAFETY: `f.node` is the root or a child pushed above the
            // deepest level; `lin` is this frame's cell, whose coordinates
            // `frame` clamped to 0..n and steps move by ±1 (a frame whose
            // cell left the node is never visited again).
            if let Some(child) = unsafe { self.child_at(f.node, lin) } {
                if sp + 1 == self.depth {
                    // SAFETY: a filled child of the deepest inner level is a
                    // leaf (the view's ranks are checked).
                    if unsafe {
                        self.leaf::<ANY, L, W>(child as usize, s, &mut best, &mut mail, width)
                    } {
                        return best;
                    }
                    if let Some(b) = best {
                        best_t = b.0 - t_shift;
                    }
                } else {
                    // The child's chord: it enters where the last per-axis entry
                    // boundary lies and leaves at this cell's exit.
                    let cbase = f.base + idx * sc;
                    let (cb, sc) = (cbase.to_array(), sc.to_array());
                    let cb3 = [cb[0], cb[1], cb[2]];
                    let (mut c_near, mut c_in) = (f32::NEG_INFINITY, 0);
                    for k in 0..3 {
                        let e = if w.pos[k] { cb[k] } else { cb[k] + sc[k] };
                        if e > c_near {
                            (c_near, c_in) = (e, k);
                        }
                    }
                    if !use_ls
                        || (skip_start && t_in == t_start)
                        || (skip_end && t_exit >= t_end)
                        // SAFETY: a filled child above the deepest level is an
                        // inner node.
                        || unsafe {
                            self.shaft_filled(w, sp + 1, child, &cb3, c_near, c_in, t_exit, axis)
                        }
                    {
                        if sp + 1 >= stop_level && t_in >= stop_t {
                            return Some((t_in + t_shift, u32::MAX, 0.0, 0.0));
                        }
                        let t_end = t_exit.min(f.t_end);
                        stack[sp].write(f);
                        sp += 1;
                        f = self.frame(w, sp, child, cbase, t_in, t_end);
                        pushed = true;
                    }
                }
            }
            if !pushed && exhausted {
                // Pop to the nearest ancestor with cells left.
                loop {
                    if sp == 0 {
                        return best;
                    }
                    sp -= 1;
                    // SAFETY: slot `sp` was written when `sp` last passed it.
                    f = unsafe { stack[sp].assume_init() };
                    let i = f.idx.to_array();
                    if i[..3].iter().all(|&i| i >= 0.0 && i < n as f32) && f.t_cur <= f.t_end {
                        break;
                    }
                }
            }
        }
    }

    /// A node's frame with its entry cell at `t_start` (cell coordinates are
    /// truncated, not floored: after clamping to the node the two agree).
    #[inline(always)]
    fn frame(
        &self,
        w: &Walk,
        level: usize,
        node: u32,
        base: F4,
        t_start: f32,
        t_end: f32,
    ) -> Frame {
        let (zero, last) = (F4::splat(0.0), F4::splat((self.n - 1) as f32));
        let x = (F4::splat(t_start) - base) * w.inv_scale[level];
        // NaN fails `>=` and becomes 0.
        let x = F4::select(x.ge(zero), x.min(last), zero);
        let (idx, i) = (x.trunc_small(), x.to_i32_small());
        let nn = self.n as i32;
        Frame {
            node,
            lin: i[0] + nn * (i[1] + nn * i[2]),
            base,
            idx,
            next: base + (idx + w.pos_f) * w.scale[level],
            t_cur: t_start,
            t_end,
        }
    }
}

/// Asks for the cache lines of a leaf's triangles before the first is
/// tested: they lie scattered over the triangle array (in source order), and
/// with the requests in flight together a leaf waits for memory about once
/// instead of once per triangle.
#[inline(always)]
fn prefetch_triangles(triangles: &[[f32; 9]], list: &[u32]) {
    for &prim in list {
        let t = triangles.as_ptr().wrapping_add(prim as usize) as *const u8;
        prefetch(t);
        prefetch(t.wrapping_add(32));
    }
}

/// A hint to load the cache line holding `p` (any address: nothing is read).
#[inline(always)]
fn prefetch(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults and has no visible effect on memory.
    unsafe {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        _mm_prefetch(p.cast::<i8>(), _MM_HINT_T0);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// `b` if it exceeds `a`, else `a`: `f32::max` where `a` is never NaN (a NaN
/// `b` gives `a`, as there), without the NaN handling that costs it several
/// instructions. [`min`] likewise. (Equal zeros of either sign may give
/// either; the walk only compares the results.)
#[inline(always)]
fn max(a: f32, b: f32) -> f32 {
    if b > a {
        b
    } else {
        a
    }
}

#[inline(always)]
fn min(a: f32, b: f32) -> f32 {
    if b < a {
        b
    } else {
        a
    }
}

/// A slab test's entry `t` from the `t`s where the line crosses each axis's
/// low and high planes (never NaN in the walk: finite differences times
/// finite reciprocals), and its [`slab_exit`].
#[inline(always)]
fn slab_entry(lo: Vec3, hi: Vec3) -> f32 {
    let near = |k: usize| min(lo[k], hi[k]);
    max(max(near(0), near(1)), near(2))
}

#[inline(always)]
fn slab_exit(lo: Vec3, hi: Vec3) -> f32 {
    let far = |k: usize| max(lo[k], hi[k]);
    min(min(far(0), far(1)), far(2))
}

/// A point on the ray `origin + t·dir` a few root sizes before the root box
/// (or the origin itself, if it is not before the box), and its `t`;
/// `None` if the ray misses the box. Computed exactly: each step moves by a
/// `t` rounded down to 29 significant bits, so `dir·t` (24 × 29 bits) is
/// exact in f64 and its sum with the nearly opposite origin is exact
/// (Sterbenz); a step closes all but 2^-20 of the distance (or all but the
/// margin of 2 root sizes, and then it is the last), so origins out to f32's
/// range need a handful of steps and nearer ones one.
fn rebase(origin: Vec3, dir: Vec3, root_min: Vec3, root_size: f32) -> Option<(Vec3, f64)> {
    let (d, lo) = (dir.as_dvec3(), root_min.as_dvec3());
    let size = f64::from(root_size);
    let hi = lo + size;
    let (mut o, mut t_total) = (origin.as_dvec3(), 0.0f64);
    let slab = |o: glam::DVec3| {
        let (mut entry, mut exit) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            if d[k] == 0.0 {
                if o[k] < lo[k] || o[k] > hi[k] {
                    return None;
                }
            } else {
                let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
                entry = entry.max(a.min(b));
                exit = exit.min(a.max(b));
            }
        }
        // Widened: the f64 bounds themselves are off by ulps of the distance.
        (entry <= exit * (1.0 + 1e-9) + 1e-300).then_some(entry)
    };
    let margin = 2.0 * size / d.abs().max_element();
    for _ in 0..8 {
        let entry = slab(o)?;
        let t = entry - margin.max(entry / 1048576.0);
        if t <= 0.0 {
            break;
        }
        let t = f64::from_bits(t.to_bits() & !((1u64 << 24) - 1));
        o += d * t;
        t_total += t;
        // A step of all but the margin leaves the margin and the rounding
        // of `t` (2^-29 of it): no further step is worth a slab test.
        if entry <= margin * 1048576.0 {
            break;
        }
    }
    Some((o.as_vec3(), t_total))
}

/// Smallest direction component used for stepping (relative to the largest,
/// 1..2). Its reciprocal times the largest cell a bake allows
/// ([`crate::bake::MAX_EXTENT`], 2^40) and the few root sizes an origin may
/// lie from the root stays below f32's range (2^123 at most): with 2^-100,
/// meshes wider than about 3·10^8 overflowed the stepping constants to
/// infinity and lost hits. The stepping line drifts from the caller's by at
/// most 2^-80 of its length, far inside the cell margin.
pub(crate) const TINY: f32 = 8.271_806e-25; // 2^-80

/// `b` moved by `by` (in f64), rounded away from `b`: a bound that stays
/// outside the box it widens.
fn widened(b: f32, by: f64) -> f32 {
    let want = f64::from(b) + by;
    let mut x = want as f32;
    if by < 0.0 && f64::from(x) > want {
        x = x.next_down();
    }
    if by > 0.0 && f64::from(x) < want {
        x = x.next_up();
    }
    x
}
