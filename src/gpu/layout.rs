//! The records the GPU reads and writes, and the GLSL that declares them.
//!
//! Every record crossing to the shader is a `#[repr(C)]` Rust struct; the
//! shader's declarations in `shaders/layout.glsl` are generated from these
//! definitions (field offsets taken with `offset_of!`, constants from the
//! CPU code's own), and a test fails when the committed file differs from
//! [`glsl`]'s output. Buffers use std430, where arrays of scalars are tightly
//! packed, so a struct of scalars and scalar arrays has its C layout.

use std::fmt::Write;
use std::mem::{offset_of, size_of};

use bytemuck::{Pod, Zeroable};

use crate::format::{OccWord, MAX_DEPTH};
use crate::scene::Placed;
use crate::tlas::TlasNode;

/// What the shader needs of one asset: the device address of each section
/// of its `.lsb` file (uploaded byte for byte, so the sections are the
/// file's own records) and the header's tree parameters.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct AssetRecord {
    /// `u32` per inner node.
    pub children: u64,
    /// [`OccWord`]s, `occupancy_words` per inner node.
    pub occupancy: u64,
    /// `u32` words, `shaft_words` per inner node.
    pub shafts: u64,
    pub leaf_offsets: u64,
    pub leaf_tris: u64,
    /// `[f32; 9]` per source triangle (the shader's `Triangle`).
    pub triangles: u64,
    /// The asset's solid root shafts, or 0.
    pub solid: u64,
    pub n: u32,
    pub depth: u32,
    pub occupancy_words: u32,
    pub shaft_words: u32,
    pub root_min: [f32; 3],
    pub root_size: f32,
}

/// An instance's fixed data.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct InstanceRecord {
    pub asset: u32,
    pub material: u32,
}

pub const LIGHT_POINT: u32 = 0;
pub const LIGHT_DIRECTIONAL: u32 = 1;

/// A light: point (`v` = position, `color` = power, `range`) or directional
/// (`v` = towards the light, `color` = radiance).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct LightRecord {
    pub kind: u32,
    pub v: [f32; 3],
    pub color: [f32; 3],
    pub range: f32,
}

/// A ray query: `origin + t·dir`, `t` in `[tmin, tmax]`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct RayRecord {
    pub origin: [f32; 3],
    pub tmin: f32,
    pub dir: [f32; 3],
    pub tmax: f32,
}

/// A query's answer. Closest hit: `instance` and `prim` are [`NO_HIT`] on a
/// miss. Occlusion: `instance` is 1 when blocked, else 0. A ray the CPU
/// would refuse (see [`crate::trace::Ray::check`]) gets `prim` = [`BAD_RAY`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct HitRecord {
    pub t: f32,
    pub instance: u32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

pub const NO_HIT: u32 = u32::MAX;
pub const BAD_RAY: u32 = u32::MAX - 1;

pub const MODE_RENDER: u32 = 0;
pub const MODE_CLOSEST: u32 = 1;
pub const MODE_OCCLUDED: u32 = 2;

pub const SHADOW_EXACT: u32 = 0;
pub const SHADOW_SHAFT: u32 = 1;
pub const SHADOW_SOLID: u32 = 2;

pub const TLAS_BVH: u32 = 0;
pub const TLAS_LIST: u32 = 1;

/// Per pixel and light in the render's shadow output: no ray traced, a ray
/// found the light blocked, a ray found it visible.
pub const SHADOW_NONE: u32 = 0;
pub const SHADOW_BLOCKED: u32 = 1;
pub const SHADOW_LIT: u32 = 2;

/// Threads per workgroup side (8 × 8).
pub const GROUP: u32 = 8;

/// The shader's ring of the last triangles a ray tested (a power of two):
/// an invocation's private array, kept small (the CPU's 128 direct-mapped
/// slots would take 512 bytes of each invocation's memory; not tried).
pub const MAILBOX: u32 = 8;

/// One job's parameters: every buffer's device address and the frame's
/// camera, lights and shadow mode.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct Params {
    pub assets: u64,
    pub placed: u64,
    /// Per instance, asset frame → world as 12 doubles (glam's column order).
    pub to_world: u64,
    pub instances: u64,
    pub tlas: u64,
    /// Three floats per material.
    pub materials: u64,
    pub lights: u64,
    pub rays: u64,
    /// Render: linear RGBA per pixel. Queries: one [`HitRecord`] per ray.
    pub out: u64,
    /// Render: instance and triangle per pixel ([`NO_HIT`] on a miss).
    pub hits: u64,
    /// Render: one `SHADOW_*` word per pixel and light.
    pub shadowed: u64,
    pub tlas_kind: u32,
    /// All of `Tlas::nodes`: the tree, then the items.
    pub tlas_nodes: u32,
    pub light_count: u32,
    pub width: u32,
    pub height: u32,
    pub shadow_kind: u32,
    pub shadow_level: u32,
    pub shadow_near: f32,
    pub ambient: f32,
    pub eye: [f32; 3],
    pub forward: [f32; 3],
    pub right: [f32; 3],
    pub up: [f32; 3],
    pub background: [f32; 3],
    pub pixel: [f32; 2],
    /// [`crate::render::world::World::reach`]: rays from farther are
    /// carried into an instance's frame in f64.
    pub reach: f32,
    pub _pad: u32,
}

/// The push constants of each dispatch.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct Push {
    pub params: u64,
    pub mode: u32,
    /// First ray (queries) or first row (render) of this dispatch.
    pub base: u32,
    pub count: u32,
    pub _pad: u32,
}

struct Field {
    name: &'static str,
    ty: &'static str,
    count: usize,
    offset: usize,
}

struct Record {
    name: &'static str,
    size: usize,
    fields: Vec<Field>,
}

fn field(name: &'static str, ty: &'static str, count: usize, offset: usize) -> Field {
    Field {
        name,
        ty,
        count,
        offset,
    }
}

fn scalar_bytes(ty: &str) -> usize {
    match ty {
        "float" | "uint" | "int" => 4,
        "uint64_t" | "double" => 8,
        _ => unreachable!("no GLSL scalar {ty}"),
    }
}

fn records() -> Vec<Record> {
    macro_rules! rec {
        ($t:ty, [$(($name:literal, $ty:literal, $count:literal, $($path:tt)+)),* $(,)?]) => {
            Record {
                name: stringify!($t),
                size: size_of::<$t>(),
                fields: vec![$(field($name, $ty, $count, offset_of!($t, $($path)+))),*],
            }
        };
    }
    vec![
        rec!(
            OccWord,
            [("bits", "uint", 1, bits), ("rank", "uint", 1, rank)]
        ),
        // The `.lsb` triangle record, `[f32; 9]`: vertex i's axis k at 3i + k.
        Record {
            name: "Triangle",
            size: size_of::<[f32; 9]>(),
            fields: vec![field("v", "float", 9, 0)],
        },
        rec!(
            TlasNode,
            [
                ("bmin", "float", 3, min),
                ("a", "uint", 1, a),
                ("bmax", "float", 3, max),
                ("count", "uint", 1, count),
            ]
        ),
        rec!(Placed, [("to_local", "float", 12, to_local)]),
        rec!(
            AssetRecord,
            [
                ("children", "uint64_t", 1, children),
                ("occupancy", "uint64_t", 1, occupancy),
                ("shafts", "uint64_t", 1, shafts),
                ("leaf_offsets", "uint64_t", 1, leaf_offsets),
                ("leaf_tris", "uint64_t", 1, leaf_tris),
                ("triangles", "uint64_t", 1, triangles),
                ("solid", "uint64_t", 1, solid),
                ("n", "uint", 1, n),
                ("depth", "uint", 1, depth),
                ("occupancy_words", "uint", 1, occupancy_words),
                ("shaft_words", "uint", 1, shaft_words),
                ("root_min", "float", 3, root_min),
                ("root_size", "float", 1, root_size),
            ]
        ),
        rec!(
            InstanceRecord,
            [
                ("asset", "uint", 1, asset),
                ("material", "uint", 1, material)
            ]
        ),
        rec!(
            LightRecord,
            [
                ("kind", "uint", 1, kind),
                ("v", "float", 3, v),
                ("color", "float", 3, color),
                ("range", "float", 1, range),
            ]
        ),
        rec!(
            RayRecord,
            [
                ("origin", "float", 3, origin),
                ("tmin", "float", 1, tmin),
                ("dir", "float", 3, dir),
                ("tmax", "float", 1, tmax),
            ]
        ),
        rec!(
            HitRecord,
            [
                ("t", "float", 1, t),
                ("instance", "uint", 1, instance),
                ("prim", "uint", 1, prim),
                ("u", "float", 1, u),
                ("v", "float", 1, v),
            ]
        ),
        rec!(
            Params,
            [
                ("assets", "uint64_t", 1, assets),
                ("placed", "uint64_t", 1, placed),
                ("to_world", "uint64_t", 1, to_world),
                ("instances", "uint64_t", 1, instances),
                ("tlas", "uint64_t", 1, tlas),
                ("materials", "uint64_t", 1, materials),
                ("lights", "uint64_t", 1, lights),
                ("rays", "uint64_t", 1, rays),
                ("out_", "uint64_t", 1, out),
                ("hits", "uint64_t", 1, hits),
                ("shadowed", "uint64_t", 1, shadowed),
                ("tlas_kind", "uint", 1, tlas_kind),
                ("tlas_nodes", "uint", 1, tlas_nodes),
                ("light_count", "uint", 1, light_count),
                ("width", "uint", 1, width),
                ("height", "uint", 1, height),
                ("shadow_kind", "uint", 1, shadow_kind),
                ("shadow_level", "uint", 1, shadow_level),
                ("shadow_near", "float", 1, shadow_near),
                ("ambient", "float", 1, ambient),
                ("eye", "float", 3, eye),
                ("forward", "float", 3, forward),
                ("right", "float", 3, right),
                ("up", "float", 3, up),
                ("background", "float", 3, background),
                ("pixel", "float", 2, pixel),
                ("reach", "float", 1, reach),
                ("pad_", "uint", 1, _pad),
            ]
        ),
        rec!(
            Push,
            [
                ("params", "uint64_t", 1, params),
                ("mode", "uint", 1, mode),
                ("base", "uint", 1, base),
                ("count", "uint", 1, count),
                ("pad_", "uint", 1, _pad),
            ]
        ),
    ]
}

/// The shader's view of the records and constants: the text of
/// `shaders/layout.glsl`. Panics if a record has padding the list does not
/// name (the declarations would then not match the Rust layout).
pub fn glsl() -> String {
    let mut s = String::from(
        "// Generated from src/gpu/layout.rs; do not edit. `tools/build-shaders.sh`\n\
         // rewrites it, and a test fails when it differs from the Rust records.\n\n",
    );
    let uints: [(&str, u32); 19] = [
        ("MAX_DEPTH", MAX_DEPTH),
        ("TLAS_STACK", crate::tlas::STACK as u32),
        ("GROUP", GROUP),
        ("NO_HIT", NO_HIT),
        ("BAD_RAY", BAD_RAY),
        ("MODE_RENDER", MODE_RENDER),
        ("MODE_CLOSEST", MODE_CLOSEST),
        ("MODE_OCCLUDED", MODE_OCCLUDED),
        ("SHADOW_EXACT", SHADOW_EXACT),
        ("SHADOW_SHAFT", SHADOW_SHAFT),
        ("SHADOW_SOLID", SHADOW_SOLID),
        ("TLAS_BVH", TLAS_BVH),
        ("TLAS_LIST", TLAS_LIST),
        ("LIGHT_POINT", LIGHT_POINT),
        ("LIGHT_DIRECTIONAL", LIGHT_DIRECTIONAL),
        ("SHADOW_NONE", SHADOW_NONE),
        ("SHADOW_BLOCKED", SHADOW_BLOCKED),
        ("SHADOW_LIT", SHADOW_LIT),
        ("MAILBOX", MAILBOX),
    ];
    for (name, v) in uints {
        writeln!(s, "const uint {name} = {v}u;").unwrap();
    }
    let floats: [(&str, f32); 6] = [
        ("LOOKUP_ERROR", crate::trace::LOOKUP_ERROR),
        ("T_SLACK", crate::trace::T_SLACK),
        ("TINY", crate::trace::TINY),
        ("PATCH_SHRINK", crate::linespace::PATCH_SHRINK as f32),
        ("WIDEN", crate::tlas::WIDEN),
        ("ROUNDING", crate::render::ROUNDING),
    ];
    for (name, v) in floats {
        // `{:?}` prints the shortest decimal that reads back as `v`.
        writeln!(s, "const float {name} = {v:?};").unwrap();
    }
    for r in records() {
        writeln!(s, "\nstruct {} {{", r.name).unwrap();
        let mut at = 0;
        for f in &r.fields {
            assert_eq!(f.offset, at, "{}.{}: unlisted padding", r.name, f.name);
            let array = if f.count > 1 {
                format!("[{}]", f.count)
            } else {
                String::new()
            };
            writeln!(s, "    {} {}{};", f.ty, f.name, array).unwrap();
            at += scalar_bytes(f.ty) * f.count;
        }
        assert_eq!(at, r.size, "{}: unlisted tail padding", r.name);
        writeln!(s, "}}; // {} bytes", r.size).unwrap();
    }
    s
}
