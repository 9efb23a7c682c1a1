//! GPU backend: the CPU's traversal as one Vulkan compute kernel
//! (`shaders/trace.comp`), fed the same baked bytes.
//!
//! Each asset's `.lsb` file is uploaded byte for byte and the kernel reads its
//! sections in place, as the CPU reads the mapped file; instances, their
//! placements and the top-level BVH are the CPU world's own arrays, uploaded
//! per frame after [`World::update`]. The kernel answers primary and shadow
//! rays of a whole frame, or batches of ray queries.

pub mod layout;
pub mod vk;

use std::time::Instant;

use anyhow::{bail, Context as _, Result};
use glam::Vec3;

use crate::render::world::{Mode, World};
use crate::render::{Frame, Pinhole};
use crate::scene::{Camera, Light};
use crate::tlas::TlasKind;
use crate::trace::Shadow;
use layout::*;
use vk::{Buffer, Context, Dispatch, GpuError, Kernel};

/// The kernel's SPIR-V, built from `shaders/trace.comp` by
/// `tools/build-shaders.sh` (a test fails when it is stale).
const TRACE_SPV: &[u8] = include_bytes!("../../shaders/trace.spv");

/// Pixels or rays per submission: small enough that a slow device finishes
/// each well within the context's timeout, large enough to fill a big GPU.
pub const SUBMIT_ITEMS: u32 = 1 << 20;

/// Device memory held, by what it holds.
#[derive(Debug, Clone, Default)]
pub struct GpuMemory {
    /// Per asset (the scene's order): its uploaded file and solid shafts.
    pub per_asset: Vec<u64>,
    /// All assets, and the asset table.
    pub assets: u64,
    /// Instance records, placements, transforms and the top level.
    pub instances: u64,
    /// Render outputs (colour, hits, shadow decisions) or query results.
    pub image: u64,
}

/// Per-frame arrays of the instances.
struct Frames {
    placed: Buffer,
    to_world: Buffer,
    tlas: Buffer,
}

/// A Vulkan device with the trace kernel built (once: building it is the
/// slow part of setting up, seconds on a CPU driver).
pub struct Device {
    ctx: Context,
    kernel: Kernel,
}

impl Device {
    pub fn new(opts: &vk::Options) -> Result<Device, GpuError> {
        Device::from_context(Context::new(opts)?)
    }

    /// Builds the kernel on a context already chosen (and inspected).
    pub fn from_context(ctx: Context) -> Result<Device, GpuError> {
        let kernel = ctx.kernel(
            &vk::spirv_words(TRACE_SPV),
            std::mem::size_of::<Push>() as u32,
        )?;
        Ok(Device { ctx, kernel })
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }
}

/// A scene resident on the GPU.
pub struct GpuScene {
    device: Device,
    /// Per asset: the file, and its solid root shafts once prepared.
    files: Vec<Buffer>,
    solid: Vec<Buffer>,
    records: Vec<AssetRecord>,
    asset_table: Buffer,
    instances: Buffer,
    materials: Buffer,
    lights: Buffer,
    light_count: u32,
    background: Vec3,
    ambient: f32,
    frames: Frames,
    tlas_kind: u32,
    tlas_nodes: u32,
    reach: f32,
    params: Buffer,
    outputs: Vec<Buffer>,
    /// Seconds spent uploading, since creation.
    pub upload_seconds: f64,
}

/// A rendered frame and the GPU time it took (timestamp queries).
pub struct GpuFrame {
    pub frame: Frame,
    pub gpu_seconds: f64,
}

fn bytes_of<T: bytemuck::Pod>(v: &[T]) -> &[u8] {
    bytemuck::cast_slice(v)
}

impl GpuScene {
    /// Uploads `world`'s assets, instances and lights. Only the local mode
    /// (per-asset line spaces under the top level) runs on the GPU.
    pub fn new(device: Device, world: &World) -> Result<GpuScene> {
        if world.mode != Mode::Local {
            bail!("the Vulkan backend traces the local line spaces only (--accel local)");
        }
        let t = Instant::now();
        let scene = world.scene();
        let ctx = &device.ctx;
        let mut files = Vec::with_capacity(scene.assets.len());
        let mut records = Vec::with_capacity(scene.assets.len());
        for sa in &scene.assets {
            let bytes = sa.asset.bytes();
            let file = ctx
                .upload(&sa.name, bytes)
                .with_context(|| format!("uploading asset {}", sa.name))?;
            let h = sa.asset.header();
            // Device address of section `k`; the shader reads 4-byte records.
            let at = |k: usize| -> Result<u64> {
                let off = h.sections[k].offset;
                if off % 4 != 0 {
                    bail!(
                        "asset {}: section {k} at byte {off} is not 4-byte aligned",
                        sa.name
                    );
                }
                Ok(file.address() + off)
            };
            records.push(AssetRecord {
                children: at(0)?,
                occupancy: at(1)?,
                shafts: at(2)?,
                leaf_offsets: at(3)?,
                leaf_tris: at(4)?,
                triangles: at(5)?,
                solid: 0,
                n: h.n,
                depth: h.depth,
                occupancy_words: h.occupancy_words() as u32,
                shaft_words: h.shaft_words() as u32,
                root_min: h.root_min,
                root_size: h.root_size,
            });
            files.push(file);
        }
        let asset_table = ctx.upload("asset table", bytes_of(&records))?;
        let inst: Vec<InstanceRecord> = scene
            .instances
            .iter()
            .map(|i| InstanceRecord {
                asset: i.asset,
                material: i.material,
            })
            .collect();
        let instances = ctx.upload("instances", bytes_of(&inst))?;
        let mats: Vec<[f32; 3]> = scene.materials.iter().map(|m| m.to_array()).collect();
        let materials = ctx.upload("materials", bytes_of(&mats))?;
        let lights: Vec<LightRecord> = scene
            .lights
            .iter()
            .map(|l| match *l {
                Light::Point {
                    position,
                    power,
                    range,
                } => LightRecord {
                    kind: LIGHT_POINT,
                    v: position.into(),
                    color: power.into(),
                    range,
                },
                Light::Directional { towards, radiance } => LightRecord {
                    kind: LIGHT_DIRECTIONAL,
                    v: towards.into(),
                    color: radiance.into(),
                    range: f32::INFINITY,
                },
            })
            .collect();
        let light_count = lights.len() as u32;
        let lights = ctx.upload("lights", bytes_of(&lights))?;
        let frames = Self::frame_buffers(ctx, world)?;
        let params = ctx.storage("parameters", std::mem::size_of::<Params>() as u64)?;
        let mut g = GpuScene {
            device,
            files,
            solid: Vec::new(),
            records,
            asset_table,
            instances,
            materials,
            lights,
            light_count,
            background: scene.background,
            ambient: scene.ambient,
            frames,
            tlas_kind: 0,
            tlas_nodes: 0,
            reach: 0.0,
            params,
            outputs: Vec::new(),
            upload_seconds: 0.0,
        };
        g.set_tlas(world);
        g.prepare(world)?;
        g.upload_seconds = t.elapsed().as_secs_f64();
        Ok(g)
    }

    /// The per-frame arrays of `world` as device buffers.
    fn frame_buffers(ctx: &Context, world: &World) -> Result<Frames> {
        Ok(Frames {
            placed: ctx.upload("placements", bytes_of(&world.placed))?,
            to_world: ctx.upload("instance transforms", bytes_of(&to_world(world)))?,
            tlas: ctx.upload("top level", bytes_of(world.tlas.nodes()))?,
        })
    }

    fn set_tlas(&mut self, world: &World) {
        self.tlas_kind = match world.tlas.kind() {
            TlasKind::Bvh => TLAS_BVH,
            TlasKind::List => TLAS_LIST,
        };
        self.tlas_nodes = world.tlas.nodes().len() as u32;
        self.reach = world.reach();
    }

    /// Uploads the solid root shafts `world` has built (for
    /// [`Shadow::Solid`]), once.
    fn prepare(&mut self, world: &World) -> Result<()> {
        let Some(solid) = world.solid() else {
            return Ok(());
        };
        if !self.solid.is_empty() {
            return Ok(());
        }
        for (k, s) in solid.iter().enumerate() {
            let b = self.device.ctx.upload("solid shafts", bytes_of(&s.words))?;
            self.records[k].solid = b.address();
            self.solid.push(b);
        }
        self.device
            .ctx
            .write(&self.asset_table, 0, bytes_of(&self.records))?;
        Ok(())
    }

    /// Moves the instances to `world`'s frame: placements, transforms and
    /// the refitted top level (same sizes, so written in place).
    pub fn update(&mut self, world: &World) -> Result<()> {
        let t = Instant::now();
        self.prepare(world)?;
        let f = &self.frames;
        self.device
            .ctx
            .write(&f.placed, 0, bytes_of(&world.placed))?;
        self.device
            .ctx
            .write(&f.to_world, 0, bytes_of(&to_world(world)))?;
        self.device
            .ctx
            .write(&f.tlas, 0, bytes_of(world.tlas.nodes()))?;
        self.set_tlas(world);
        self.upload_seconds += t.elapsed().as_secs_f64();
        Ok(())
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Frees the scene's buffers and returns the device, for another scene.
    pub fn into_device(self) -> Device {
        self.device
    }

    pub fn memory(&self) -> GpuMemory {
        let sum = |b: &[&Buffer]| b.iter().map(|b| b.size()).sum::<u64>();
        let f = &self.frames;
        let per_asset: Vec<u64> = (0..self.files.len())
            .map(|k| self.files[k].size() + self.solid.get(k).map_or(0, Buffer::size))
            .collect();
        GpuMemory {
            assets: per_asset.iter().sum::<u64>() + self.asset_table.size(),
            per_asset,
            instances: sum(&[&self.instances, &f.placed, &f.to_world, &f.tlas]),
            image: self.outputs.iter().map(Buffer::size).sum(),
        }
    }

    /// The job parameters every dispatch reads.
    fn params(&self, shadow: Shadow, outputs: [u64; 3]) -> Params {
        let (shadow_kind, shadow_level, shadow_near) = match shadow {
            Shadow::Exact => (SHADOW_EXACT, 0, 0.0),
            Shadow::Shaft { level, near } => (SHADOW_SHAFT, level, near),
            Shadow::Solid { near } => (SHADOW_SOLID, 0, near),
        };
        Params {
            assets: self.asset_table.address(),
            placed: self.frames.placed.address(),
            to_world: self.frames.to_world.address(),
            instances: self.instances.address(),
            tlas: self.frames.tlas.address(),
            materials: self.materials.address(),
            lights: self.lights.address(),
            out: outputs[0],
            hits: outputs[1],
            shadowed: outputs[2],
            tlas_kind: self.tlas_kind,
            tlas_nodes: self.tlas_nodes,
            reach: self.reach,
            light_count: self.light_count,
            shadow_kind,
            shadow_level,
            shadow_near,
            ..Params::default()
        }
    }

    /// Output buffers of these sizes, reused while the sizes stay.
    fn outputs(&mut self, sizes: &[u64]) -> Result<()> {
        if self.outputs.len() != sizes.len()
            || self
                .outputs
                .iter()
                .zip(sizes)
                .any(|(b, &s)| b.size() != s.max(16))
        {
            self.outputs.clear();
            for &s in sizes {
                self.outputs.push(self.device.ctx.storage("output", s)?);
            }
        }
        Ok(())
    }

    /// Runs each dispatch as its own submission, so the timeout bounds one
    /// chunk of work rather than a whole frame; returns the summed GPU time.
    fn run(&self, dispatches: &[Dispatch]) -> Result<f64> {
        let mut seconds = 0.0;
        for d in dispatches {
            seconds += self
                .device
                .ctx
                .run(&self.device.kernel, std::slice::from_ref(d))?;
        }
        Ok(seconds)
    }

    /// Dispatches covering items (rays, or rows of pixels) `0..total` in
    /// chunks of at most `chunk`, each with `groups(items)` workgroups.
    fn dispatches(
        &self,
        mode: u32,
        total: u32,
        chunk: u32,
        groups: impl Fn(u32) -> [u32; 3],
    ) -> Vec<Dispatch> {
        (0..total)
            .step_by(chunk as usize)
            .map(|base| {
                let n = chunk.min(total - base);
                Dispatch {
                    push: self.push(mode, base, n),
                    groups: groups(n),
                }
            })
            .collect()
    }

    fn push(&self, mode: u32, base: u32, count: u32) -> Vec<u8> {
        bytemuck::bytes_of(&Push {
            params: self.params.address(),
            mode,
            base,
            count,
            _pad: 0,
        })
        .to_vec()
    }

    /// Renders one frame of the world last uploaded, as [`crate::render::render`] does.
    pub fn render(&mut self, camera: &Camera, shadow: Shadow) -> Result<GpuFrame> {
        let (w, h) = (camera.width, camera.height);
        if w == 0 || h == 0 {
            bail!("a {w}x{h} image has no pixels");
        }
        let px = u64::from(w) * u64::from(h);
        let nl = u64::from(self.light_count);
        // The kernel indexes its outputs in 32-bit words.
        if 4 * px.max(px * nl) > i32::MAX as u64 {
            bail!("{w}x{h} pixels with {nl} lights is beyond the GPU backend's 2^31 output words");
        }
        self.outputs(&[px * 16, px * 8, px * nl * 4])?;
        let cam = Pinhole::new(camera);
        let p = Params {
            width: w,
            height: h,
            ambient: self.ambient,
            eye: cam.eye.into(),
            forward: cam.forward.into(),
            right: cam.right.into(),
            up: cam.up.into(),
            background: self.background.into(),
            pixel: cam.pixel,
            ..self.params(
                shadow,
                [
                    self.outputs[0].address(),
                    self.outputs[1].address(),
                    self.outputs[2].address(),
                ],
            )
        };
        self.device
            .ctx
            .write(&self.params, 0, bytemuck::bytes_of(&p))?;
        let max = self.device.ctx.max_workgroups();
        let gx = w.div_ceil(GROUP);
        if gx > max[0] {
            bail!(
                "{w} pixels per row need {gx} workgroups; the device allows {}",
                max[0]
            );
        }
        let rows = (max[1].min(1 << 16) * GROUP)
            .min((SUBMIT_ITEMS / w).max(1))
            .min(h);
        let dispatches = self.dispatches(MODE_RENDER, h, rows, |n| [gx, n.div_ceil(GROUP), 1]);
        let gpu_seconds = self.run(&dispatches)?;
        let color: Vec<[f32; 4]> = read_vec(&self.device.ctx, &self.outputs[0], px as usize)?;
        let hits: Vec<[u32; 2]> = read_vec(&self.device.ctx, &self.outputs[1], px as usize)?;
        let shadow_words: Vec<u32> =
            read_vec(&self.device.ctx, &self.outputs[2], (px * nl) as usize)?;
        Ok(GpuFrame {
            frame: Frame {
                width: w,
                height: h,
                color: color.iter().map(|c| Vec3::new(c[0], c[1], c[2])).collect(),
                hits: hits
                    .iter()
                    .map(|&[i, p]| (i != NO_HIT).then_some((i, p)))
                    .collect(),
                shadowed: shadow_words.iter().map(|&s| s == SHADOW_BLOCKED).collect(),
                primary_rays: px,
                shadow_rays: shadow_words.iter().filter(|&&s| s != SHADOW_NONE).count() as u64,
                reused_pixels: 0,
                reused_shadow_rays: 0,
            },
            gpu_seconds,
        })
    }

    /// Answers world-space ray queries: closest hits, or (with `shadow`)
    /// occlusion. Returns one record per ray and the GPU seconds.
    pub fn trace(
        &mut self,
        rays: &[RayRecord],
        occlusion: Option<Shadow>,
    ) -> Result<(Vec<HitRecord>, f64)> {
        if rays.is_empty() {
            return Ok((Vec::new(), 0.0));
        }
        let count = u32::try_from(rays.len()).context("at most 2^32 - 1 rays per batch")?;
        let input = self.device.ctx.upload("rays", bytes_of(rays))?;
        self.outputs(&[rays.len() as u64 * std::mem::size_of::<HitRecord>() as u64])?;
        let p = Params {
            rays: input.address(),
            ..self.params(
                occlusion.unwrap_or_default(),
                [self.outputs[0].address(), 0, 0],
            )
        };
        self.device
            .ctx
            .write(&self.params, 0, bytemuck::bytes_of(&p))?;
        let per_group = GROUP * GROUP;
        let chunk =
            (self.device.ctx.max_workgroups()[0].min(1 << 16) * per_group).min(SUBMIT_ITEMS);
        let mode = if occlusion.is_some() {
            MODE_OCCLUDED
        } else {
            MODE_CLOSEST
        };
        let dispatches = self.dispatches(mode, count, chunk, |n| [n.div_ceil(per_group), 1, 1]);
        let gpu_seconds = self.run(&dispatches)?;
        let hits = read_vec(&self.device.ctx, &self.outputs[0], rays.len())?;
        Ok((hits, gpu_seconds))
    }
}

/// Per instance, asset frame → world as 12 doubles (glam's column order).
fn to_world(world: &World) -> Vec<[f64; 12]> {
    (0..world.placed.len())
        .map(|i| world.to_world(i).to_cols_array())
        .collect()
}

/// The first `len` records of a buffer.
fn read_vec<T: bytemuck::Pod>(ctx: &Context, buf: &Buffer, len: usize) -> Result<Vec<T>> {
    let bytes = ctx.read(buf)?;
    let need = len * std::mem::size_of::<T>();
    Ok(bytemuck::pod_collect_to_vec(&bytes[..need]))
}
