//! Closest and any hits of eight rays traced together (x86-64-v3 only).
//!
//! Rays that share their dominant axis and its sign walk each node slice by
//! slice along that axis: a slice's cells that any ray's segment may cross
//! (a rectangle, widened past the position error) are visited once for all
//! of them, and a leaf's triangles are tested one at a time against every
//! ray that may cross the leaf, the rays in lanes (a leaf that only one
//! ray may cross, eight triangles at once, as single rays test it). Each
//! ray keeps the closest of the hits it was tested for, with the
//! single-ray test's arithmetic (`geom::sheared_test`) and tie rule, and it
//! is tested against every triangle of every cell its segment crosses, so
//! its answer is the single-ray walk's, bit for bit. A ray stops taking
//! part once its closest hit lies before the slice it would enter, or, for
//! any hits, at its first hit. Packets walk the tree without line-space
//! lookups: for these rays' packets the lookups cost more than they saved
//! (docs/measurements.md).

use crate::geom::{sheared_test, with_axes, AxisOrder};
use crate::lanes::{F8, M8};

use super::{setup, Eight, Hit, Mail, Ray, Setup, Tracer, LOOKUP_ERROR, MAIL_SLOTS, PACKET};

type L8 = [f32; PACKET];

/// Leaves that at most this many of a packet's rays may cross are tested
/// ray by ray, eight triangles at once, as single rays test them: at the
/// deepest level neighbouring rays often cross different cells (callgrind:
/// 1 took the fewest instructions of 0, 1, 2 and 4).
const FEW: u32 = 1;

/// Origins more than this many root sizes from the root's low corner along
/// an axis are traced one by one (the position error grows with the distance).
const FAR: f32 = 64.0;

/// A packet's rays, per lane, in the tracer's internal units, with
/// positions relative to the root's low corner.
struct Packet {
    /// Origins: absolute for the triangle tests, `o` relative to the root.
    org: [L8; 3],
    o: [L8; 3],
    d: [L8; 3],
    inv: [L8; 3],
    shear: [L8; 3],
    /// The axis order shared by every ray (`kz`: the dominant axis).
    axes: (usize, usize, usize),
    /// Along `kz`: whether the rays move towards +axis.
    pos: bool,
    /// Whether slices are walked back to front (any hits only).
    back: bool,
    /// The closest hit so far (`prim == u32::MAX`: none, and `t` is the
    /// ray's `tmax`); for any hits, `t = -∞` once one is found.
    t: L8,
    prim: [u32; PACKET],
    u: L8,
    v: L8,
    tmin: L8,
    /// Position error bound (absolute, relative coordinates).
    eps: f32,
    /// Each ray as single-ray tests take it.
    setups: [Option<Setup>; PACKET],
}

/// Which lanes tested which triangle, one slot per `prim mod MAIL_SLOTS`.
struct PacketMail {
    ids: [u32; MAIL_SLOTS],
    lanes: [u32; MAIL_SLOTS],
}

/// One lane's view of a [`PacketMail`] (`bit`: the lane's).
struct LaneMail<'m> {
    mail: &'m mut PacketMail,
    bit: u32,
}

impl Mail for LaneMail<'_> {
    #[inline(always)]
    fn seen(&mut self, prim: u32) -> bool {
        let slot = prim as usize & (MAIL_SLOTS - 1);
        let m = &mut *self.mail;
        if m.ids[slot] == prim {
            let had = m.lanes[slot] & self.bit != 0;
            m.lanes[slot] |= self.bit;
            return had;
        }
        m.ids[slot] = prim;
        m.lanes[slot] = self.bit;
        false
    }
}

impl Tracer<'_> {
    /// The closest hits of eight rays (with `ANY`, any hits: then a hit's
    /// `t` is -∞ and only its presence counts), as [`Tracer::closest_hit`]
    /// answers each, or `None` where they do not make a packet: a ray is
    /// refused, the rays' axis orders differ (their dominant axis or its
    /// sign), or an origin lies more than [`FAR`] root sizes away.
    ///
    /// # Safety
    /// The CPU must have `runs_v3`'s features.
    #[target_feature(enable = "avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
    #[inline(never)]
    pub(super) unsafe fn packet_v3<const ANY: bool>(
        &self,
        rays: &[Ray; PACKET],
    ) -> Option<[Option<Hit>; PACKET]> {
        let rmin = self.root_min.as_dvec3();
        let mut pk = Packet {
            org: [[0.0; PACKET]; 3],
            o: [[0.0; PACKET]; 3],
            d: [[0.0; PACKET]; 3],
            inv: [[0.0; PACKET]; 3],
            shear: [[0.0; PACKET]; 3],
            axes: (0, 0, 0),
            pos: false,
            back: false,
            t: [0.0; PACKET],
            prim: [u32::MAX; PACKET],
            u: [0.0; PACKET],
            v: [0.0; PACKET],
            tmin: [0.0; PACKET],
            eps: 0.0,
            setups: [None; PACKET],
        };
        let mut t_scale = [0.0f64; PACKET];
        let mut far = 0.0f32;
        for (j, ray) in rays.iter().enumerate() {
            let s = setup(ray).ok()?;
            let (shear, axes) = s.pr.shear();
            if j == 0 {
                pk.axes = axes;
                pk.pos = s.pr.dir[axes.2] > 0.0;
            } else if axes != pk.axes {
                return None;
            }
            pk.t[j] = s.tmax;
            pk.tmin[j] = s.tmin;
            t_scale[j] = s.pr.t_scale;
            pk.setups[j] = Some(s);
            let o = (s.pr.origin.as_dvec3() - rmin).as_vec3();
            for k in 0..3 {
                let dk = s.pr.dir[k];
                pk.o[k][j] = o[k];
                pk.org[k][j] = s.pr.origin[k];
                pk.d[k][j] = dk;
                let dk = if dk.abs() < super::TINY {
                    super::TINY.copysign(dk)
                } else {
                    dk
                };
                pk.inv[k][j] = 1.0 / dk;
                pk.shear[k][j] = shear[k];
                far = far.max(o[k].abs());
            }
        }
        let size = self.root_size;
        if far > FAR * size {
            return None;
        }
        // Positions carry a few ulps of the largest coordinate involved
        // (the walk's own bound on its position error, in root sizes).
        pk.eps = (far + 2.0 * size) * LOOKUP_ERROR;
        // The segments inside the mesh's bounds (widened).
        let (lo, hi) = (
            (self.clip_min.as_dvec3() - rmin).as_vec3() - pk.eps,
            (self.clip_max.as_dvec3() - rmin).as_vec3() + pk.eps,
        );
        let mut entry = [f32::NEG_INFINITY; PACKET];
        let mut exit = [f32::INFINITY; PACKET];
        for k in 0..3 {
            for j in 0..PACKET {
                let a = (lo[k] - pk.o[k][j]) * pk.inv[k][j];
                let b = (hi[k] - pk.o[k][j]) * pk.inv[k][j];
                entry[j] = entry[j].max(a.min(b));
                exit[j] = exit[j].min(a.max(b));
            }
        }
        let t0: L8 = std::array::from_fn(|j| pk.tmin[j].max(entry[j]));
        let t1: L8 = std::array::from_fn(|j| pk.t[j].min(exit[j]));
        let mut lanes = 0u32;
        for j in 0..PACKET {
            if t0[j] <= t1[j] {
                lanes |= 1 << j;
            }
        }
        // Any hits of segments that start inside the bounds and leave them
        // (shadow rays to a light outside) walk back to front, as single
        // ones do: from outside, the first filled cells usually hold the
        // occluder rather than the surface the rays leave.
        pk.back = ANY
            && (0..PACKET)
                .filter(|j| lanes >> j & 1 != 0)
                .all(|j| pk.tmin[j] > entry[j] && pk.t[j] > exit[j]);
        if lanes != 0 {
            let mut mail = PacketMail {
                ids: [u32::MAX; MAIL_SLOTS],
                lanes: [0; MAIL_SLOTS],
            };
            // SAFETY: this function runs only where the CPU runs AVX2.
            let z8 = unsafe { F8::splat(0.0) };
            let lanes = M8::from_bits(z8, lanes);
            let (t0, t1) = (z8.new_as(t0), z8.new_as(t1));
            // SAFETY: as this function's.
            unsafe { self.packet_node::<ANY>(&mut pk, &mut mail, 0, 0, [0.0; 3], t0, t1, lanes) };
        }
        Some(std::array::from_fn(|j| {
            (pk.prim[j] != u32::MAX).then(|| Hit {
                t: (f64::from(pk.t[j]) * t_scale[j]) as f32,
                prim: pk.prim[j],
                u: pk.u[j],
                v: pk.v[j],
            })
        }))
    }

    /// Visits the cells of `node` (level `level`, low corner `lo`) that the
    /// rays of `lanes` may cross within `[t0, t1]`, slice by slice.
    ///
    /// # Safety
    /// The CPU must run AVX2 (as for `packet_v3`).
    #[target_feature(enable = "avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn packet_node<const ANY: bool>(
        &self,
        pk: &mut Packet,
        mail: &mut PacketMail,
        level: usize,
        node: u32,
        lo: [f32; 3],
        t0: F8,
        t1: F8,
        lanes: M8,
    ) {
        let z8 = t0.splat_as(0.0);
        let n = self.n as i32;
        let nf = self.n as f32;
        let last = z8.splat_as(nf - 1.0);
        let cell = self.root_size / nf.powi(level as i32 + 1);
        let inv_cell = z8.splat_as(1.0 / cell);
        let (ka, kb, k) = pk.axes;
        let eps = z8.splat_as(pk.eps);
        let (ok, dk, ik) = (z8.new_as(pk.o[k]), z8.new_as(pk.d[k]), z8.new_as(pk.inv[k]));
        let (oa, da) = (z8.new_as(pk.o[ka]), z8.new_as(pk.d[ka]));
        let (ob, db) = (z8.new_as(pk.o[kb]), z8.new_as(pk.d[kb]));
        let (la, lb) = (z8.splat_as(lo[ka]), z8.splat_as(lo[kb]));
        let cells = |x: F8, l: F8| ((x - l) * inv_cell).floor();
        // How a cell's index `x + n·(y + n·z)` grows along each axis.
        let stride = |axis: usize| [1, n, n * n][axis];
        let (sk, sa, sb) = (stride(k), stride(ka), stride(kb));
        // The slices the segments may touch.
        let (a, b) = (ok + t0 * dk, ok + t1 * dk);
        let lk = z8.splat_as(lo[k]);
        let (big, small) = (z8.splat_as(f32::INFINITY), z8.splat_as(f32::NEG_INFINITY));
        let s0 = F8::select(lanes, cells(a.min(b) - eps, lk), big);
        let s1 = F8::select(lanes, cells(a.max(b) + eps, lk), small);
        let (s_lo, s_hi) = (s0.min_lane(), s1.max_lane());
        let (s_lo, s_hi) = (s_lo.max(0.0), s_hi.min(nf - 1.0));
        if !(s_lo <= s_hi) {
            return;
        }
        let (s_lo, s_hi) = (s_lo as i32, s_hi as i32);
        for step in 0..=(s_hi - s_lo) {
            let best = z8.new_as(pk.t);
            let s = if pk.pos != pk.back {
                s_lo + step
            } else {
                s_hi - step
            };
            // The slice's planes, widened, and each ray's part of it.
            let p0 = z8.splat_as(lo[k] + s as f32 * cell) - eps;
            let p1 = z8.splat_as(lo[k] + (s + 1) as f32 * cell) + eps;
            let (a, b) = ((p0 - ok) * ik, (p1 - ok) * ik);
            let (a, b) = if pk.pos { (a, b) } else { (b, a) };
            let (ta, tb) = (a.max(t0), b.min(t1));
            // A closest hit before the slice ends a ray's part (front to
            // back); an any hit ends it wherever it lies.
            let done = if ANY {
                best.eq(z8.splat_as(f32::NEG_INFINITY))
            } else {
                ta.gt(best)
            };
            if (done & lanes).bits() == lanes.bits() {
                return;
            }
            let (xa, ya) = (oa + ta * da, oa + tb * da);
            let (xb, yb) = (ob + ta * db, ob + tb * db);
            let a0 = cells(xa.min(ya) - eps, la);
            let a1 = cells(xa.max(ya) + eps, la);
            let b0 = cells(xb.min(yb) - eps, lb);
            let b1 = cells(xb.max(yb) + eps, lb);
            let here =
                lanes & ta.le(tb) & ta.le(best) & a1.ge(z8) & a0.le(last) & b1.ge(z8) & b0.le(last);
            if here.bits() == 0 {
                continue;
            }
            let (a0, a1) = (a0.max(z8), a1.min(last));
            let (b0, b1) = (b0.max(z8), b1.min(last));
            let (ra0, ra1) = (
                F8::select(here, a0, big).min_lane(),
                F8::select(here, a1, small).max_lane(),
            );
            let (rb0, rb1) = (
                F8::select(here, b0, big).min_lane(),
                F8::select(here, b1, small).max_lane(),
            );
            for cb in rb0 as i32..=rb1 as i32 {
                let cbf = z8.splat_as(cb as f32);
                let row = here & b0.le(cbf) & cbf.le(b1);
                for ca in ra0 as i32..=ra1 as i32 {
                    let caf = z8.splat_as(ca as f32);
                    let mut cell_lanes = row & a0.le(caf) & caf.le(a1);
                    if ANY {
                        // Not the lanes an earlier cell of the slice ended.
                        cell_lanes =
                            cell_lanes & z8.new_as(pk.t).gt(z8.splat_as(f32::NEG_INFINITY));
                    }
                    if cell_lanes.bits() == 0 {
                        continue;
                    }
                    let lin = (s * sk + ca * sa + cb * sb) as usize;
                    // SAFETY: `node` is the root or a child entered above
                    // the deepest level; the cell's coordinates are clamped
                    // to 0..n above.
                    let Some(child) = (unsafe { self.child_at(node, lin) }) else {
                        continue;
                    };
                    if level + 1 == self.depth {
                        // SAFETY: as this function's; a filled child of the
                        // deepest inner level is a leaf.
                        unsafe {
                            self.packet_leaf::<ANY>(pk, mail, child as usize, cell_lanes.bits())
                        };
                    } else {
                        let mut clo = lo;
                        clo[k] += s as f32 * cell;
                        clo[ka] += ca as f32 * cell;
                        clo[kb] += cb as f32 * cell;
                        // SAFETY: as this function's.
                        unsafe {
                            self.packet_node::<ANY>(
                                pk,
                                mail,
                                level + 1,
                                child,
                                clo,
                                ta,
                                tb,
                                cell_lanes,
                            )
                        };
                    }
                }
            }
        }
    }

    /// Tests a leaf's triangles against the rays of `lanes`.
    ///
    /// # Safety
    /// The CPU must run AVX2 (as for `packet_v3`), and `leaf` be below the
    /// asset's leaf count.
    #[target_feature(enable = "avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
    #[inline(never)]
    unsafe fn packet_leaf<const ANY: bool>(
        &self,
        pk: &mut Packet,
        mail: &mut PacketMail,
        leaf: usize,
        lanes: u32,
    ) {
        let v = &self.view;
        // SAFETY: the caller's `leaf`.
        let list = unsafe { self.leaf_list(leaf) };
        if lanes.count_ones() <= FEW {
            // SAFETY: as this function's; a leaf's list holds references
            // below the triangle count (checked).
            unsafe { self.few_lanes_leaf::<ANY>(pk, mail, list, lanes) };
            return;
        }
        // SAFETY: the caller vouches for AVX2.
        let z8 = unsafe { F8::splat(0.0) };
        let (kx, ky, kz) = pk.axes;
        let o = [
            z8.new_as(pk.org[kx]),
            z8.new_as(pk.org[ky]),
            z8.new_as(pk.org[kz]),
        ];
        let shear = pk.shear.map(|s| z8.new_as(s));
        let tmin = z8.new_as(pk.tmin);
        // The closest hits' `t` stay in a register: stored lane by lane,
        // each test's load of them would wait for the stores.
        let mut best = z8.new_as(pk.t);
        // The lanes still testing (an any hit ends its lane).
        let mut lanes = lanes;
        for &prim in list {
            let slot = prim as usize & (MAIL_SLOTS - 1);
            let test = if mail.ids[slot] == prim {
                let t = lanes & !mail.lanes[slot];
                mail.lanes[slot] |= lanes;
                t
            } else {
                mail.ids[slot] = prim;
                mail.lanes[slot] = lanes;
                lanes
            };
            if test == 0 {
                continue;
            }
            // SAFETY: `prim` is an entry of a leaf's list.
            let tri = unsafe { crate::format::triangle_unchecked(v.triangles(), prim) };
            // Relative to each ray's origin, as in the single-ray test.
            let rel = |i: usize, axis: usize, o: F8| z8.splat_as(tri[3 * i + axis]) - o;
            let h = sheared_test(
                [rel(0, kx, o[0]), rel(1, kx, o[0]), rel(2, kx, o[0])],
                [rel(0, ky, o[1]), rel(1, ky, o[1]), rel(2, ky, o[1])],
                [rel(0, kz, o[2]), rel(1, kz, o[2]), rel(2, kz, o[2])],
                shear,
                tmin,
                best,
            );
            let hits = h.hits & test;
            if hits == 0 {
                continue;
            }
            if ANY {
                // Done: no hit passes a `t` below every interval.
                best = F8::select(
                    M8::from_bits(z8, hits),
                    z8.splat_as(f32::NEG_INFINITY),
                    best,
                );
                lanes &= !hits;
                let mut hits = hits;
                while hits != 0 {
                    pk.prim[hits.trailing_zeros() as usize] = prim;
                    hits &= hits - 1;
                }
                if lanes == 0 {
                    break;
                }
                continue;
            }
            // Nearer hits win, and at equal `t` (a hit is never beyond
            // `best`) the lower index.
            let t = z8.new_as(h.t);
            let mut take = hits & t.lt(best).bits();
            let mut tied = hits & !take;
            while tied != 0 {
                let j = tied.trailing_zeros() as usize;
                tied &= tied - 1;
                if prim < pk.prim[j] {
                    take |= 1 << j;
                }
            }
            best = F8::select(M8::from_bits(z8, take), t, best);
            while take != 0 {
                let j = take.trailing_zeros() as usize;
                take &= take - 1;
                pk.prim[j] = prim;
                pk.u[j] = h.b1[j];
                pk.v[j] = h.b2[j];
            }
        }
        pk.t = best.to_array();
    }

    /// Tests a leaf's triangles against each ray of `lanes` in turn, eight
    /// triangles at once: the single-ray tests, with the packet's mailbox.
    ///
    /// # Safety
    /// The CPU must run AVX2 (as for `packet_v3`), and every entry of `list`
    /// be below the triangle count.
    #[target_feature(enable = "avx2,bmi1,bmi2,f16c,fma,lzcnt,movbe")]
    unsafe fn few_lanes_leaf<const ANY: bool>(
        &self,
        pk: &mut Packet,
        mail: &mut PacketMail,
        list: &[u32],
        lanes: u32,
    ) {
        // SAFETY: the caller vouches for AVX2.
        let eight = unsafe { Eight::new() };
        let mut lanes = lanes;
        while lanes != 0 {
            let j = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            let Some(s) = pk.setups[j] else { continue };
            // Until a hit, `t` is the ray's `tmax`, as `s.tmax` is.
            let mut best =
                (pk.prim[j] != u32::MAX).then(|| (pk.t[j], pk.prim[j], pk.u[j], pk.v[j]));
            let mut mail = LaneMail { mail, bit: 1 << j };
            // SAFETY: the caller's `list`.
            with_axes!(s.pr, |axes| unsafe {
                self.leaf_loop::<ANY, Eight>(list, &s, &mut best, &mut mail, axes, eight)
            });
            if let Some((t, prim, u, v)) = best {
                pk.t[j] = if ANY { f32::NEG_INFINITY } else { t };
                pk.prim[j] = prim;
                pk.u[j] = u;
                pk.v[j] = v;
            }
        }
    }
}
