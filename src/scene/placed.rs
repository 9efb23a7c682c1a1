//! Where an instance stands: the one matrix per instance that tracing,
//! shading, the global bake and the GPU all derive from.

use glam::{DAffine3, DMat3, DVec3, Vec3};

use crate::format::Asset;
use crate::tlas::Aabb;

/// An instance placed at one frame: world → asset frame as an f32 3×4
/// matrix, the one matrix a static instance keeps (48 bytes; scenes hold
/// thousands; a moving one also keeps its source transform). Rays are
/// carried into the asset's frame by exactly this matrix, so its f64 inverse
/// ([`Placed::to_world`]) is the forward transform everywhere else: hit
/// points, normals and the global bake agree with what was traced. The GPU
/// backend uploads it as is (and, for shading, that inverse per instance).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Placed {
    /// World → asset frame, rows of a 3×4 matrix.
    pub to_local: [[f32; 4]; 3],
}

/// Source → world `m` with the asset's frame offset folded in: asset frame →
/// world.
pub fn asset_to_world(asset: &Asset, m: DAffine3) -> DAffine3 {
    m * DAffine3::from_translation(DVec3::from(asset.header().frame_offset))
}

impl Placed {
    /// Places `asset` with the source → world map `m` (invertible; see
    /// [`crate::scene::check_affine`]); an error where the placement or its
    /// inverse leaves f32's range (a scale like 1e-39 or 1e39), which would
    /// make the instance vanish or fill the world.
    pub fn new(asset: &Asset, m: DAffine3) -> Result<Placed, String> {
        let inv = asset_to_world(asset, m).inverse();
        let (l, t) = (inv.matrix3, inv.translation);
        let p = Placed {
            to_local: [0, 1, 2].map(|r| {
                [
                    l.x_axis[r] as f32,
                    l.y_axis[r] as f32,
                    l.z_axis[r] as f32,
                    t[r] as f32,
                ]
            }),
        };
        let world = p.to_world();
        let f32_range = |v: f64| v.abs() <= f64::from(f32::MAX);
        if !(p.to_local.iter().flatten().all(|v| v.is_finite())
            && world.matrix3.to_cols_array().into_iter().all(f32_range)
            && world.translation.to_array().into_iter().all(f32_range))
        {
            return Err(
                "transform leaves single precision's range (its inverse, or the inverse of that, \
                 is not finite in f32)"
                    .into(),
            );
        }
        Ok(p)
    }

    /// Asset frame → world: the f64 inverse of [`Placed::to_local`].
    pub fn to_world(&self) -> DAffine3 {
        let r = self.to_local.map(|row| row.map(f64::from));
        let col = |j: usize| DVec3::new(r[0][j], r[1][j], r[2][j]);
        DAffine3::from_mat3_translation(DMat3::from_cols(col(0), col(1), col(2)), col(3)).inverse()
    }

    /// World box of `asset`'s triangles placed here (for the top level),
    /// widened by the rounding of its corners so it stays conservative.
    pub fn world_box(&self, asset: &Asset) -> Aabb {
        self.world_box_by(asset, &self.to_world())
    }

    /// [`Placed::world_box`] with [`Placed::to_world`] `m` given (an f64
    /// inverse, made once per instance and frame).
    pub(crate) fn world_box_by(&self, asset: &Asset, m: &DAffine3) -> Aabb {
        let h = asset.header();
        let (lo, hi) = (
            DVec3::from(h.bounds_min.map(f64::from)),
            DVec3::from(h.bounds_max.map(f64::from)),
        );
        let mut bounds = Aabb::empty();
        for p in crate::geom::corners(lo, hi) {
            bounds = bounds.grow(m.transform_point3(p).as_vec3());
        }
        let pad = bounds.magnitude() * f32::EPSILON * 4.0;
        bounds.min -= Vec3::splat(pad);
        bounds.max += Vec3::splat(pad);
        bounds
    }

    /// `b` (this instance's [`Placed::world_box`]) widened by how far the
    /// f32 carry ([`Placed::point`], [`Placed::vector`]) can move a ray
    /// whose origin's coordinates are at most `reach` in magnitude, where
    /// it meets the instance. The top level tests the world ray and the
    /// asset is traced with the carried one; without this margin a ray from
    /// far away through a sheared or scaled instance far from the origin
    /// could hit in the asset's frame (as brute force finds) while its
    /// world ray missed the box.
    ///
    /// The bound, in the ∞-norm with `M` = asset → world and `R`, `r` the
    /// carry's matrix and translation, `u` = ε/2 and γₖ = k·u/(1 − k·u): the
    /// origin's row `R₀x + R₁y + R₂z + r` rounds its terms at most four
    /// times, γ₄·(|R||o| + |r|) in the asset's frame, and the direction's
    /// γ₃·|R||d|. The hit lies in the box, so `t·|d| ≤ (|o| + |b|)/(1 − γ₃κ)`,
    /// and the world point moves by at most
    /// γ₄·(κ|o| + τ) + γ₃·κ·(|o| + |b|)/(1 − γ₃κ) ≤ 2ε·(κ·(2|o| + |b|) + τ)
    /// while 2εκ ≤ 1/8, κ = ‖|M||R|‖, τ = ‖|M||r|‖. Rounding `b`'s
    /// corners outwards is `world_box`'s 4ε pad, of which ε covers it; an f64
    /// carry (from beyond `reach`) rounds at the root box's entry, within the
    /// `2·reach` term. An instance carried worse than that (2εκ > 1/8: a
    /// rotation then a scale of more than about 5·10⁵ : 1) gets the whole
    /// f32 range as its box: the top level then always visits it, with the
    /// carried ray brute force traces.
    ///
    /// `m` is [`Placed::to_world`].
    pub fn carry_box(&self, b: Aabb, reach: f64, m: &DAffine3) -> Aabb {
        if self.carries_exactly() {
            return b;
        }
        let m = m.matrix3;
        let r = &self.to_local;
        let (mut kappa, mut tau) = (0f64, 0f64);
        for i in 0..3 {
            let row = DVec3::new(m.x_axis[i], m.y_axis[i], m.z_axis[i]).abs();
            let norm = |k: usize| (0..3).map(|j| f64::from(r[k][j]).abs()).sum::<f64>();
            kappa = kappa.max(row.dot(DVec3::new(norm(0), norm(1), norm(2))));
            tau = tau.max(row.dot(DVec3::from_array(
                [0, 1, 2].map(|k| f64::from(r[k][3]).abs()),
            )));
        }
        if 2.0 * f64::from(f32::EPSILON) * kappa > 0.125 {
            return Aabb {
                min: Vec3::splat(-f32::MAX),
                max: Vec3::splat(f32::MAX),
            };
        }
        let size = f64::from(b.magnitude());
        let pad = (2.0 * f64::from(f32::EPSILON) * (kappa * (2.0 * reach + size) + tau)) as f32;
        Aabb {
            min: b.min - Vec3::splat(pad),
            max: b.max + Vec3::splat(pad),
        }
    }

    /// Whether the f32 carry is exact at any distance: the identity (an
    /// asset placed as it was baked, as `lsrender rays ASSET.lsb` places it).
    pub fn carries_exactly(&self) -> bool {
        self.to_local
            == [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ]
    }

    /// World → asset frame in f32, the carry of ray origins (rows
    /// evaluated left to right, without fused multiply-adds).
    pub fn point(&self, p: Vec3) -> Vec3 {
        let r = &self.to_local;
        Vec3::from_array(std::array::from_fn(|k| {
            r[k][0] * p.x + r[k][1] * p.y + r[k][2] * p.z + r[k][3]
        }))
    }

    /// [`Placed::point`] for directions.
    pub fn vector(&self, d: Vec3) -> Vec3 {
        let r = &self.to_local;
        Vec3::from_array(std::array::from_fn(|k| {
            r[k][0] * d.x + r[k][1] * d.y + r[k][2] * d.z
        }))
    }

    /// Local normals → world normals (the inverse transpose), unnormalised.
    pub(crate) fn normal(&self, n: Vec3) -> Vec3 {
        let r = &self.to_local;
        Vec3::from_array(std::array::from_fn(|k| {
            r[0][k] * n.x + r[1][k] * n.y + r[2][k] * n.z
        }))
    }
}
