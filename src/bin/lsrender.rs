//! `lsrender`: render scenes of instanced baked assets, or trace rays against
//! one asset or a whole scene.

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use linespace::bake::{human_bytes, Params};
use linespace::format::Asset;
use linespace::geom::RayError;
use linespace::gpu::layout::RayRecord;
use linespace::gpu::{vk, Device, GpuScene};
use linespace::rays::{parse_ray, RayLine};
use linespace::render::stats::{self, CountingAlloc};
use linespace::render::world::{bake_global, Mode, World};
use linespace::render::{self, Frame};
use linespace::scene::{LoadOptions, Scene};
use linespace::tlas::TlasKind;
use linespace::trace::{Accel, Ray, Shadow, Tracer};
use serde_json::json;

mod cli;
use cli::{clean_up_on_interrupt, emit, is_broken_pipe, spinner};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[derive(Parser)]
#[command(
    version,
    about = "Render scenes of instanced line-space assets, or trace rays against them",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    render: RenderArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Answer ray queries from stdin, one per line: `ox oy oz dx dy dz [tmin tmax]`
    /// (tmin, tmax default to 0 and infinity). For an asset (.lsb) the rays are in
    /// the mesh's coordinates and each answer is `t prim u v`; for a scene (.ron)
    /// they are in world coordinates and each answer is `t instance prim u v`.
    /// `miss` when nothing is hit; `hit` or `miss` with --any-hit. Blank lines
    /// and `#` comments are skipped and get no answer line.
    Rays {
        /// A baked asset (.lsb) or a scene (.ron, .gltf, .glb).
        target: PathBuf,
        /// Report whether anything is hit, not the closest hit.
        #[arg(long)]
        any_hit: bool,
        /// What answers the queries.
        #[arg(long, value_enum, default_value_t = AccelArg::Local)]
        accel: AccelArg,
        /// Scene animation frame to answer at (scenes only; may be negative).
        #[arg(long, default_value_t = 0.0, value_parser = parse_frame, allow_negative_numbers = true)]
        frame: f64,
        #[command(flatten)]
        scene: SceneArgs,
    },
}

#[derive(Args)]
struct RenderArgs {
    /// The scene to render: a .ron file (format-spec/scene-ron.md), or a glTF/GLB
    /// file whose nodes become instances.
    scene: Option<PathBuf>,
    /// Image path (.png or .exr); default: the scene's `output`. With several
    /// frames, a frame number is inserted before the extension.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Which structure answers rays.
    #[arg(long, value_enum, default_value_t = AccelArg::Local)]
    accel: AccelArg,
    /// Shadow rays: `exact`; `approx:L[,near=X]`: blocked at the first filled
    /// shaft of a node at depth >= L entered more than X node sizes (of depth L,
    /// default 1) from the surface; `solid[:near=X]`: blocked on entering an
    /// asset more than X root sizes (default 1) away through a root shaft all of
    /// whose sampled lines hit it.
    #[arg(long, default_value = "exact", value_parser = parse_shadow)]
    shadows: Shadow,
    /// Frames to render (default: the scene's `frames`).
    #[arg(long)]
    frames: Option<u32>,
    /// Override the camera's image width.
    #[arg(long)]
    width: Option<u32>,
    /// Override the camera's image height.
    #[arg(long)]
    height: Option<u32>,
    /// Worker threads, 1 to 1024 (default: one per core).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    threads: Option<u16>,
    /// Write the statistics as JSON to this file.
    #[arg(long)]
    stats_json: Option<PathBuf>,
    /// Render without writing images (for benchmarks).
    #[arg(long)]
    no_output: bool,
    /// Trace every pixel of every frame. By default a frame after the first
    /// copies from the one before the pixels whose camera and shadow rays no
    /// moving instance can meet (the same image, bit for bit; CPU, --accel
    /// local with the BVH).
    #[arg(long)]
    no_reuse: bool,
    /// No progress display and no summary.
    #[arg(short, long)]
    quiet: bool,
    #[command(flatten)]
    scene_args: SceneArgs,
}

#[derive(Args)]
struct SceneArgs {
    /// Where bakes of source meshes are cached (default: beside each source, or
    /// the user cache directory where that folder is read-only).
    #[arg(long)]
    cache_dir: Option<PathBuf>,
    /// Top-level structure over the instances (--accel local): a BVH refitted
    /// per frame (the default), or the thesis's list of boxes sorted by
    /// distance.
    #[arg(long, value_enum)]
    tlas: Option<TlasArg>,
    /// Where rays are traced: the CPU, the Vulkan compute backend (exit status
    /// 3 when no Vulkan device can run it), or a Vulkan GPU where there is
    /// one, else the CPU (saying why; a CPU Vulkan driver such as lavapipe
    /// counts as none). The GPU traces `--accel local` only.
    /// `LINESPACE_VK_VALIDATION=1` turns the Khronos validation layer on;
    /// `LINESPACE_VK_DEVICE=NAME` picks a device by name.
    #[arg(long, value_enum, default_value_t = BackendArg::Cpu)]
    backend: BackendArg,
    /// n of the global line space (--accel global; default 6).
    #[arg(long)]
    global_n: Option<u32>,
    /// Depth of the global line space (--accel global; default 3).
    #[arg(long)]
    global_depth: Option<u32>,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
enum AccelArg {
    /// Line spaces: per asset, instanced through oriented boxes.
    #[value(alias = "linespace")]
    Local,
    /// One line space over the flattened scene (scenes only).
    Global,
    /// The N-tree without line-space lookups (assets only).
    Tree,
    /// Every triangle, no structure: the reference.
    Brute,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
enum BackendArg {
    Cpu,
    Vulkan,
    Auto,
}

/// `--backend vulkan` found no device that can run it (exit status 3).
#[derive(Debug, thiserror::Error)]
#[error("--backend vulkan: {0}")]
struct NoGpu(String);

/// Exit status when `--backend vulkan` cannot run.
const EXIT_NO_GPU: u8 = 3;

/// The GPU device `backend` asks for, or `None` for the CPU.
fn gpu_device(backend: BackendArg, mode: Mode) -> Result<Option<Device>> {
    if backend == BackendArg::Cpu {
        return Ok(None);
    }
    if mode != Mode::Local {
        if backend == BackendArg::Vulkan {
            bail!("--backend vulkan traces --accel local only");
        }
        eprintln!("lsrender: --backend auto: the GPU traces --accel local only; using the CPU");
        return Ok(None);
    }
    let opts = vk::Options::from_env(false);
    // The device is inspected before the kernel is built (seconds on a CPU
    // driver), so `auto` declines a CPU driver at once.
    let device = vk::Context::new(&opts).and_then(|ctx| {
        if backend == BackendArg::Auto && ctx.device_type() == "cpu" {
            eprintln!(
                "lsrender: --backend auto: the Vulkan device {} is a CPU driver, slower than \
                 the CPU backend; using the CPU",
                ctx.device_name()
            );
            return Ok(None);
        }
        Device::from_context(ctx).map(Some)
    });
    match device {
        Ok(d) => Ok(d),
        Err(e) if backend == BackendArg::Auto => {
            eprintln!("lsrender: --backend auto: {e}; using the CPU");
            Ok(None)
        }
        Err(e) => Err(NoGpu(e.to_string()).into()),
    }
}

/// Prints the validation layer's messages, if it is on and said anything.
fn report_validation(g: &GpuScene) {
    for m in g.device().context().take_messages() {
        eprintln!("lsrender: Vulkan validation: {m}");
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum TlasArg {
    Bvh,
    List,
}

fn parse_frame(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(f) if f.is_finite() => Ok(f),
        Ok(_) => Err("a frame must be finite".into()),
        Err(e) => Err(e.to_string()),
    }
}

fn parse_shadow(s: &str) -> Result<Shadow, String> {
    if s == "exact" {
        return Ok(Shadow::Exact);
    }
    if let Some(rest) = s.strip_prefix("solid") {
        let near = match rest {
            "" => 1.0,
            r => r
                .strip_prefix(":near=")
                .and_then(|v| v.parse().ok())
                .filter(|x: &f32| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| format!("{s:?}: expected `solid` or `solid:near=X`, X >= 0"))?,
        };
        return Ok(Shadow::Solid { near });
    }
    let Some(rest) = s.strip_prefix("approx:") else {
        return Err(format!(
            "{s:?}: expected `exact`, `approx:L[,near=X]` or `solid[:near=X]`"
        ));
    };
    let mut parts = rest.split(',');
    let level = parts
        .next()
        .and_then(|l| l.parse::<u32>().ok())
        .ok_or_else(|| format!("{s:?}: `approx:L` needs a level L (0 = root)"))?;
    let mut near = 1.0f32;
    for p in parts {
        match p.split_once('=') {
            Some(("near", v)) => {
                near = v
                    .parse()
                    .ok()
                    .filter(|x: &f32| x.is_finite() && *x >= 0.0)
                    .ok_or_else(|| format!("{s:?}: near must be a number >= 0"))?
            }
            _ => return Err(format!("{s:?}: unknown option {p:?} (expected near=X)")),
        }
    }
    Ok(Shadow::Shaft { level, near })
}

fn main() -> ExitCode {
    cli::refuse_unknown_first_word("lsrender", &["rays"]);
    let cli = Cli::parse();
    clean_up_on_interrupt();
    let result = match cli.command {
        Some(Command::Rays {
            target,
            any_hit,
            accel,
            frame,
            scene,
        }) => rays(&target, any_hit, accel, frame, &scene),
        None => match cli.render.scene.clone() {
            Some(scene) => render_scene(&scene, &cli.render),
            None => Err(anyhow::anyhow!(
                "no scene given; try `lsrender scenes/default.ron` or `lsrender --help`"
            )),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lsrender: error: {e:#}");
            if e.downcast_ref::<NoGpu>().is_some() {
                ExitCode::from(EXIT_NO_GPU)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn mode(accel: AccelArg) -> Result<Mode> {
    Ok(match accel {
        AccelArg::Local => Mode::Local,
        AccelArg::Global => Mode::Global,
        AccelArg::Brute => Mode::Brute,
        AccelArg::Tree => bail!("--accel tree applies to a single asset, not a scene"),
    })
}

fn tlas_kind(t: TlasArg) -> TlasKind {
    match t {
        TlasArg::Bvh => TlasKind::Bvh,
        TlasArg::List => TlasKind::List,
    }
}

fn load_scene(path: &Path, args: &SceneArgs, quiet: bool) -> Result<Scene> {
    let bar = spinner(quiet);
    let scene = Scene::load(
        path,
        &LoadOptions {
            cache_dir: args.cache_dir.clone(),
        },
        &mut |msg| bar.set_message(msg.to_string()),
    )?;
    bar.finish_and_clear();
    for a in scene
        .assets
        .iter()
        .filter(|a| a.origin.dropped_nonfinite > 0)
    {
        eprintln!(
            "lsrender: warning: {}: {} of {} triangles have a NaN or infinite coordinate and were \
             left out of its bake",
            a.origin.source.display(),
            a.origin.dropped_nonfinite,
            a.asset.view().triangles().len()
        );
    }
    Ok(scene)
}

fn global_params(a: &SceneArgs) -> Params {
    Params {
        n: a.global_n.unwrap_or(6),
        depth: a.global_depth.unwrap_or(3),
    }
}

/// Refuses a `--stats-json` path that names the scene, a file it reads (a
/// source mesh or a baked asset) or an image it writes: the statistics
/// would replace it.
fn check_stats_path(stats: &Path, scene: &Scene, images: &[PathBuf]) -> Result<()> {
    let inputs = std::iter::once(&scene.path)
        .chain((scene.assets.iter()).flat_map(|a| [&a.origin.source, &a.origin.path]));
    for p in inputs {
        if linespace::output::same_file(stats, p) {
            bail!(
                "--stats-json {}: that is {}, which this render reads",
                stats.display(),
                p.display()
            );
        }
    }
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_owned());
    let s = absolute(stats);
    if let Some(img) = images
        .iter()
        .find(|i| absolute(i) == s || linespace::output::same_file(stats, i))
    {
        bail!(
            "--stats-json {}: that is the image {}, which this render writes",
            stats.display(),
            img.display()
        );
    }
    Ok(())
}

/// The image path of frame `k` of `frames`.
fn frame_path(base: &Path, k: u32, frames: u32) -> PathBuf {
    if frames == 1 {
        return base.to_owned();
    }
    let stem = base.file_stem().unwrap_or_default().to_string_lossy();
    // `image_kind_is_exr` has checked it: `.png` or `.exr`.
    let ext = base.extension().unwrap_or_default().to_string_lossy();
    base.with_file_name(format!("{stem}-{k:04}.{ext}"))
}

fn render_scene(path: &Path, a: &RenderArgs) -> Result<()> {
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t.into())
            .build_global()
            .context("setting up worker threads")?;
    }
    let t_init = Instant::now();
    let mode = mode(a.accel)?;
    a.scene_args.check_applies(a.accel, None)?;
    // Destinations given on the command line that cannot be written fail
    // before the scene's meshes are baked; the scene's own output once it
    // is known. The frames' images are written later, so only probed (the
    // first frame's folder is every frame's).
    let probe =
        |p: &Path| linespace::output::probe(p).with_context(|| format!("writing {}", p.display()));
    if let Some(o) = a.output.as_deref().filter(|_| !a.no_output) {
        render::image_kind_is_exr(o)?;
        probe(o)?;
    }
    let stats_file = a
        .stats_json
        .as_deref()
        .map(|p| {
            linespace::output::Pending::create(p)
                .with_context(|| format!("writing {}", p.display()))
        })
        .transpose()?;
    let mut scene = load_scene(path, &a.scene_args, a.quiet)?;
    if let Some(w) = a.width {
        scene.camera.width = w;
    }
    if let Some(h) = a.height {
        scene.camera.height = h;
    }
    let (w, h) = (scene.camera.width, scene.camera.height);
    if w == 0 || h == 0 || w > 1 << 15 || h > 1 << 15 {
        bail!("resolution {w}x{h} must be between 1 and 32768 per side");
    }
    let frames = a.frames.unwrap_or(scene.frames);
    if frames == 0 {
        bail!("--frames must be at least 1");
    }
    let output = a.output.clone().unwrap_or_else(|| scene.output.clone());
    let exr = !a.no_output && render::image_kind_is_exr(&output)?;
    let reuse = !a.no_reuse && frames > 1;
    // Only the CPU keeps the frame before (the GPU renders every pixel).
    let cpu_reuse = reuse && a.scene_args.backend != BackendArg::Vulkan;
    let lights = scene.lights.len();
    let available = linespace::bake::available_memory();
    render::check_frame_memory(w, h, lights, cpu_reuse, exr, available)?;
    // Every frame's placements are checked before any is rendered, so that
    // a transform that fails at frame k leaves no frames before it behind.
    linespace::render::world::check_frames(&scene, frames)?;
    if !a.no_output && a.output.is_none() {
        probe(&output)?;
    }
    // The first frame's probe stands for every frame's folder; a frame's own
    // path may still be taken by a folder.
    let images: Vec<PathBuf> = if a.no_output {
        Vec::new()
    } else {
        (0..frames)
            .map(|k| frame_path(&output, k, frames))
            .collect()
    };
    if let Some(p) = images.iter().find(|p| p.is_dir()) {
        bail!("writing {}: is a folder", p.display());
    }
    if let Some(stats) = &a.stats_json {
        check_stats_path(stats, &scene, &images)?;
    }
    let gp = global_params(&a.scene_args);
    let global = (mode == Mode::Global)
        .then(|| {
            let bar = spinner(a.quiet);
            let g = bake_global(&scene, 0.0, gp, &mut |msg| bar.set_message(msg.to_string()));
            bar.finish_and_clear();
            g
        })
        .transpose()?;
    let global_bake_s = global.as_ref().map_or(0.0, |g| g.seconds);
    // Shadow rays walk the global bake in global mode, the assets in local.
    if let (Shadow::Shaft { level, .. }, false) = (a.shadows, mode == Mode::Brute) {
        let depth = match &global {
            Some(g) => Some(g.baked.header().depth),
            None => scene.assets.iter().map(|s| s.asset.header().depth).max(),
        };
        if let Some(d) = depth.filter(|&d| level >= d) {
            eprintln!(
                "lsrender: --shadows {}: no tree here has inner nodes at depth {level} (the \
                 deepest are at {}), so every shadow ray is exact",
                a.shadows,
                d - 1
            );
        }
    }
    let t = Instant::now();
    let mut world = World::new(&scene, mode, a.scene_args.tlas_kind(), 0.0, global)?;
    let tlas_s = t.elapsed().as_secs_f64();
    let solid_s = world.prepare(a.shadows);
    let t = Instant::now();
    let device = gpu_device(a.scene_args.backend, mode)?;
    let gpu_setup_s = if device.is_some() {
        t.elapsed().as_secs_f64()
    } else {
        0.0
    };
    let mut gpu = match device.map(|d| GpuScene::new(d, &world)).transpose() {
        Err(e) if a.scene_args.backend == BackendArg::Auto => {
            eprintln!("lsrender: --backend auto: {e:#}; using the CPU");
            None
        }
        other => other?,
    };
    let gpu_upload_s = gpu.as_ref().map_or(0.0, |g| g.upload_seconds);
    let init_s = t_init.elapsed().as_secs_f64();
    let init_heap = stats::heap().0;

    let bar = if a.quiet || frames == 1 {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(frames as u64)
    };
    let mut per_frame = Vec::new();
    let (mut render_total, mut rays_total, mut gpu_total) = (0.0, 0u64, 0.0);
    let mut reused_total = 0u64;
    // One frame has nothing to reuse, nor any use for what reuse keeps.
    let mut sequence = render::Sequence::new(reuse);
    for k in 0..frames {
        let t = Instant::now();
        let mut rebake_s = 0.0;
        if k > 0 {
            let global = (mode == Mode::Global)
                .then(|| bake_global(&scene, k as f64, gp, &mut |_| {}))
                .transpose()?;
            rebake_s = global.as_ref().map_or(0.0, |g| g.seconds);
            world.update(k as f64, global)?;
            if let Some(g) = &mut gpu {
                g.update(&world)?;
            }
        }
        let update_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let gpu_frame;
        let (frame, gpu_s) = match &mut gpu {
            Some(g) => {
                let f = g.render(&scene.camera, a.shadows)?;
                gpu_frame = f.frame;
                (&gpu_frame, Some(f.gpu_seconds))
            }
            None => (sequence.render(&world, &scene.camera, a.shadows)?, None),
        };
        let render_s = t.elapsed().as_secs_f64();
        gpu_total += gpu_s.unwrap_or(0.0);
        let rays = frame.primary_rays + frame.shadow_rays;
        render_total += render_s;
        rays_total += rays;
        reused_total += frame.reused_pixels;
        if !a.no_output {
            frame.save(&frame_path(&output, k, frames))?;
        }
        per_frame.push(json!({
            "frame": k,
            "update_seconds": update_s,
            "global_bake_seconds": rebake_s,
            "render_seconds": render_s,
            "gpu_seconds": gpu_s,
            "primary_rays": frame.primary_rays,
            "shadow_rays": frame.shadow_rays,
            "reused_pixels": frame.reused_pixels,
            "mrays_per_second": rays as f64 / render_s / 1e6,
            "shadowed_fraction": shadowed_fraction(frame),
        }));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let frame_s: f64 = per_frame
        .iter()
        .map(|f| {
            f["update_seconds"].as_f64().unwrap_or(0.0)
                + f["render_seconds"].as_f64().unwrap_or(0.0)
        })
        .sum();
    let gpu_memory = gpu.as_ref().map(GpuScene::memory);
    let assets: Vec<_> = scene
        .assets
        .iter()
        .enumerate()
        .map(|(k, sa)| {
            let h = sa.asset.header();
            json!({
                "gpu_bytes": gpu_memory.as_ref().map(|m| m.per_asset[k]),
                "name": sa.name,
                "path": sa.origin.path,
                "triangles": h.triangle_count,
                "n": h.n,
                "depth": h.depth,
                "file_bytes": sa.asset.bytes().len(),
                "resident_bytes": stats::mapped_resident(&sa.origin.path),
                "bake_seconds": sa.origin.bake_seconds,
                "open_seconds": sa.origin.open_seconds,
                "instances": scene.instances.iter().filter(|i| i.asset as usize == k).count(),
            })
        })
        .collect();
    let asset_bytes: usize = scene.assets.iter().map(|a| a.asset.bytes().len()).sum();
    // Instance records, motions, placements and the top level, per instance.
    let per_instance = world
        .instance_bytes()
        .checked_div(scene.instances.len())
        .unwrap_or(0);
    let (heap_now, heap_peak) = stats::heap();
    let stats = json!({
        "scene": path,
        "backend": if gpu.is_some() { "vulkan" } else { "cpu" },
        "accel": format!("{:?}", mode).to_lowercase(),
        "tlas": format!("{:?}", a.scene_args.tlas_kind()).to_lowercase(),
        "shadows": a.shadows.to_string(),
        "threads": rayon::current_num_threads(),
        "isa": linespace::trace::walk_isa(),
        "width": w,
        "height": h,
        "instances": scene.instances.len(),
        "lights": scene.lights.len(),
        "init_seconds": {
            "parse": scene.times.parse,
            "check_cache": scene.times.check,
            "bake": scene.times.bake,
            "open": scene.times.open,
            "global_bake": global_bake_s,
            "top_level": tlas_s,
            "solid_shafts": solid_s,
            "gpu_setup": gpu_setup_s,
            "gpu_upload": gpu_upload_s,
            "total": init_s,
        },
        "gpu": gpu.as_ref().zip(gpu_memory.as_ref()).map(|(g, m)| {
            json!({
                "device": g.device().context().device_name(),
                "device_type": g.device().context().device_type(),
                "denormals_preserved": g.device().context().preserves_denormals(),
                "upload_seconds": g.upload_seconds,
                "render_gpu_seconds": gpu_total,
                "mrays_per_gpu_second": rays_total as f64 / gpu_total / 1e6,
                "memory": {
                    "asset_bytes": m.assets,
                    "instance_bytes": m.instances,
                    "bytes_per_instance": m.instances as f64 / scene.instances.len().max(1) as f64,
                    "image_bytes": m.image,
                    "allocated_bytes": g.device().context().allocated_bytes(),
                },
            })
        }),
        "frames": per_frame,
        "render_seconds": render_total,
        "reuse": gpu.is_none() && sequence.reuses(&world),
        "reused_fraction": reused_total as f64 / (u64::from(w) * u64::from(h) * u64::from(frames)).max(1) as f64,
        "frames_per_second": frames as f64 / frame_s,
        "mrays_per_second": rays_total as f64 / render_total / 1e6,
        "memory": {
            "peak_rss_bytes": stats::peak_rss(),
            "heap_bytes_after_init": init_heap,
            "heap_bytes": heap_now,
            "heap_peak_bytes": heap_peak,
            "asset_file_bytes": asset_bytes,
            "global_bytes": world.global().map(|g| g.baked.bytes()),
            "top_level_bytes": world.tlas.bytes(),
            "solid_shaft_bytes": world.solid_bytes(),
            "bytes_per_instance": per_instance,
        },
        "assets": assets,
    });
    if let (Some(p), Some(file)) = (&a.stats_json, stats_file) {
        file.commit((serde_json::to_string_pretty(&stats)? + "\n").as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(g) = &gpu {
        report_validation(g);
    }
    if !a.quiet {
        emit(&summary(&stats, &output, frames, a.no_output))?;
    }
    Ok(())
}

/// Blocked shadow rays over all shadow rays, reused pixels' included.
fn shadowed_fraction(f: &Frame) -> f64 {
    let rays = f.shadow_rays + f.reused_shadow_rays;
    f.shadowed.iter().filter(|&&s| s).count() as f64 / rays.max(1) as f64
}

/// The written file `path` as briefly as it can be named exactly: from the
/// current folder where it lies under it (`scenes/../out/x.png` is shown
/// `out/x.png`), else absolute; as given where it cannot be resolved.
fn tidy(path: &Path) -> PathBuf {
    let Ok(full) = std::fs::canonicalize(path) else {
        return path.to_owned();
    };
    let here = std::env::current_dir().and_then(std::fs::canonicalize);
    match here.as_ref().map(|h| full.strip_prefix(h)) {
        Ok(Ok(rel)) => rel.to_owned(),
        _ => full,
    }
}

/// The summary lines of a render (`s`: its statistics).
fn summary(s: &serde_json::Value, output: &Path, frames: u32, no_output: bool) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(0.0);
    let b = |v: &serde_json::Value| human_bytes(v.as_u64().unwrap_or(0));
    let i = &s["init_seconds"];
    let m = &s["memory"];
    if !no_output {
        let shown = tidy(&frame_path(output, 0, frames));
        let _ = writeln!(
            out,
            "{}{}",
            shown.display(),
            if frames > 1 {
                format!(" .. ({frames} frames)")
            } else {
                String::new()
            }
        );
    }
    let _ = writeln!(
        out,
        "  scene       {} instances, {} assets, {} lights, {}x{}, accel {}, top level {}, shadows {}",
        s["instances"], s["assets"].as_array().map_or(0, |a| a.len()), s["lights"],
        s["width"], s["height"], s["accel"].as_str().unwrap_or(""),
        s["tlas"].as_str().unwrap_or(""), s["shadows"].as_str().unwrap_or("")
    );
    let _ = writeln!(
        out,
        "  init        {:.2} ms: parse {:.2}, cache check {:.2}, bake {:.2}, open {:.2}, global bake {:.2}, top level {:.2}, solid shafts {:.2}{}",
        f(&i["total"]) * 1e3, f(&i["parse"]) * 1e3, f(&i["check_cache"]) * 1e3, f(&i["bake"]) * 1e3,
        f(&i["open"]) * 1e3, f(&i["global_bake"]) * 1e3, f(&i["top_level"]) * 1e3, f(&i["solid_shafts"]) * 1e3,
        if s["gpu"].is_null() { String::new() } else { format!(", gpu setup {:.2}", f(&i["gpu_setup"]) * 1e3) }
    );
    let _ = writeln!(
        out,
        "  render      {:.1} ms total, {:.2} frames/s, {:.2} Mrays/s on {}{}",
        f(&s["render_seconds"]) * 1e3,
        f(&s["frames_per_second"]),
        f(&s["mrays_per_second"]),
        match s["gpu"]["device"].as_str() {
            Some(device) => format!("the GPU ({device})"),
            None => format!(
                "{} threads ({})",
                s["threads"],
                s["isa"].as_str().unwrap_or("")
            ),
        },
        if s["reuse"].as_bool() == Some(true) && frames > 1 {
            format!(
                ", {:.1}% of pixels reused from the frame before",
                f(&s["reused_fraction"]) * 100.0
            )
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        out,
        "  memory      peak RSS {}, heap after init {}, heap peak {}, asset files {}, top level {}, {} B per instance",
        b(&m["peak_rss_bytes"]), b(&m["heap_bytes_after_init"]), b(&m["heap_peak_bytes"]),
        b(&m["asset_file_bytes"]), b(&m["top_level_bytes"]), m["bytes_per_instance"]
    );
    let g = &s["gpu"];
    if !g.is_null() {
        let gm = &g["memory"];
        let _ = writeln!(
            out,
            "  gpu         {} ({}, denormals {}): setup {:.1} ms, upload {:.1} ms, kernel {:.1} ms ({:.2} Mrays/s), memory: assets {}, instances {}, image {}",
            g["device"].as_str().unwrap_or(""), g["device_type"].as_str().unwrap_or(""),
            if g["denormals_preserved"].as_bool() == Some(true) { "preserved" } else { "may flush" },
            f(&i["gpu_setup"]) * 1e3, f(&g["upload_seconds"]) * 1e3, f(&g["render_gpu_seconds"]) * 1e3,
            f(&g["mrays_per_gpu_second"]), b(&gm["asset_bytes"]), b(&gm["instance_bytes"]), b(&gm["image_bytes"])
        );
    }
    for a in s["assets"].as_array().into_iter().flatten() {
        let _ = writeln!(
            out,
            "  asset       {} ({} triangles, n {}, depth {}): file {}, resident {}, {} instances, bake {:.1} ms, open {:.2} ms",
            a["name"].as_str().unwrap_or(""), a["triangles"], a["n"], a["depth"], b(&a["file_bytes"]),
            b(&a["resident_bytes"]), a["instances"], f(&a["bake_seconds"]) * 1e3, f(&a["open_seconds"]) * 1e3
        );
    }
    out
}

impl SceneArgs {
    fn tlas_kind(&self) -> TlasKind {
        tlas_kind(self.tlas.unwrap_or(TlasArg::Bvh))
    }

    /// Refuses the options given that would change nothing: those of scenes
    /// for a single asset (`asset` names it), the top level's for another
    /// accel than `local`, the global line space's for another than
    /// `global`.
    fn check_applies(&self, accel: AccelArg, asset: Option<&Path>) -> Result<()> {
        let given = [
            ("--cache-dir", self.cache_dir.is_some(), None),
            ("--tlas", self.tlas.is_some(), Some(AccelArg::Local)),
            (
                "--global-n",
                self.global_n.is_some(),
                Some(AccelArg::Global),
            ),
            (
                "--global-depth",
                self.global_depth.is_some(),
                Some(AccelArg::Global),
            ),
        ];
        for (name, _, only) in given.into_iter().filter(|g| g.1) {
            if let Some(asset) = asset {
                bail!("{name} applies to scenes; {} is an asset", asset.display());
            }
            if let Some(only) = only.filter(|&o| o != accel) {
                let only = only.to_possible_value().expect("no variant is skipped");
                bail!("{name} applies to --accel {} only", only.get_name());
            }
        }
        Ok(())
    }
}

fn rays(target: &Path, any_hit: bool, accel: AccelArg, frame: f64, args: &SceneArgs) -> Result<()> {
    let is_scene = target
        .extension()
        .map(|e| e.to_ascii_lowercase())
        .is_some_and(|e| e == "ron" || e == "gltf" || e == "glb");
    let stdin = std::io::stdin().lock();
    let mut out = BufWriter::new(cli::stdout());
    if !is_scene && linespace::mesh::is_mesh_only(target) {
        bail!(
            "{} is a mesh: `lsbake {0}` bakes it into the asset that `lsrender rays` reads",
            target.display()
        );
    }
    args.check_applies(accel, (!is_scene).then_some(target))?;
    if !is_scene && frame != 0.0 {
        bail!(
            "--frame applies to scenes; {} is an asset",
            target.display()
        );
    }
    if is_scene {
        let mode = mode(accel)?;
        let scene = load_scene(target, args, true)?;
        let global = (mode == Mode::Global)
            .then(|| bake_global(&scene, frame, global_params(args), &mut |_| {}))
            .transpose()?;
        let world = World::new(&scene, mode, args.tlas_kind(), frame, global)?;
        if let Some(device) = gpu_device(args.backend, mode)? {
            return gpu_rays(device, &world, stdin, &mut out, any_hit, [0.0; 3], true);
        }
        cpu_rays(stdin, &mut out, [0.0; 3], |rays, answers| {
            answers.extend(rays.iter().map(|ray| {
                Ok(if any_hit {
                    Answer::Any(world.occluded(
                        ray.origin,
                        ray.dir,
                        ray.tmin,
                        ray.tmax,
                        Shadow::Exact,
                    )?)
                } else {
                    let hit = world.closest_hit(ray.origin, ray.dir, ray.tmin, ray.tmax)?;
                    Answer::Closest(hit.map(|h| (h.t, Some(h.instance), h.prim, h.u, h.v)))
                })
            }))
        })?;
    } else {
        let asset = Asset::open(target)?;
        let offset = asset.header().frame_offset;
        // `tree` and `brute` are CPU-only walks; gpu_device says so.
        let walk = if accel == AccelArg::Local {
            Mode::Local
        } else {
            Mode::Brute
        };
        let device = gpu_device(args.backend, walk)?;
        if let Some(device) = device {
            let scene = Scene::of_asset(target, asset);
            let world = World::new(&scene, Mode::Local, args.tlas_kind(), 0.0, None)?;
            return gpu_rays(device, &world, stdin, &mut out, any_hit, offset, false);
        }
        let view = asset.view();
        let accel = match accel {
            AccelArg::Local => Accel::LineSpace,
            AccelArg::Tree => Accel::Tree,
            AccelArg::Brute => Accel::Brute,
            AccelArg::Global => bail!("--accel global applies to scenes, not a single asset"),
        };
        let tracer = Tracer::new(view, accel);
        // Neighbouring rays (a camera's, or shadow rays to one light) are
        // traced eight together where they allow it.
        let (mut closest, mut any) = (Vec::new(), Vec::new());
        cpu_rays(stdin, &mut out, offset, |rays, answers| {
            if any_hit {
                any.clear();
                tracer.any_hits(rays, &mut any);
                answers.extend(any.drain(..).map(|a| a.map(Answer::Any)));
            } else {
                closest.clear();
                tracer.closest_hits(rays, &mut closest);
                answers.extend(
                    closest.drain(..).map(|h| {
                        h.map(|h| Answer::Closest(h.map(|h| (h.t, None, h.prim, h.u, h.v))))
                    }),
                );
            }
        })?;
    }
    out.flush()?;
    Ok(())
}

/// One query's answer: any hit, or the closest as [`write_closest`] takes it.
enum Answer {
    Any(bool),
    Closest(Option<(f32, Option<u32>, u32, f32, f32)>),
}

/// Rays the CPU answers together: enough for packets of eight, and few
/// enough that answers follow their input closely.
const CPU_BATCH: usize = 64;

/// Ray queries on the CPU, answered in batches of at most [`CPU_BATCH`] as
/// they are read (and whatever is read whenever the input has nothing more
/// ready, the answers then flushed), up to the first bad line, then that
/// line's error. `answer` appends one answer per ray of its batch. `offset`
/// is subtracted from origins.
fn cpu_rays<W: Write>(
    stdin: impl BufRead,
    out: &mut W,
    offset: [f64; 3],
    mut answer: impl FnMut(&[Ray], &mut Vec<Result<Answer, RayError>>),
) -> Result<()> {
    let (mut lines, mut rays, mut answers) = (Vec::new(), Vec::new(), Vec::new());
    let mut flush = |lines: &mut Vec<usize>, rays: &mut Vec<Ray>, out: &mut W| -> Result<()> {
        answers.clear();
        answer(rays, &mut answers);
        rays.clear();
        debug_assert_eq!(answers.len(), lines.len(), "one answer per ray");
        for (lineno, a) in lines.drain(..).zip(answers.drain(..)) {
            match a.map_err(|e| anyhow::anyhow!("stdin:{lineno}: {e}"))? {
                Answer::Any(hit) => write_any(out, hit)?,
                Answer::Closest(hit) => write_closest(out, hit)?,
            }
        }
        Ok(())
    };
    let read = for_each_ray(stdin, offset, |input| {
        match input {
            Input::Idle => {
                flush(&mut lines, &mut rays, out)?;
                out.flush()?;
            }
            Input::Ray(lineno, ray) => {
                lines.push(lineno);
                rays.push(ray);
                if rays.len() == CPU_BATCH {
                    flush(&mut lines, &mut rays, out)?;
                }
            }
        }
        Ok(())
    });
    // The rays before a bad line are answered first (or fail first).
    flush(&mut lines, &mut rays, out)?;
    read
}

/// An any-hit answer line: `hit` or `miss`.
fn write_any(out: &mut impl Write, hit: bool) -> std::io::Result<()> {
    writeln!(out, "{}", if hit { "hit" } else { "miss" })
}

/// A closest-hit answer line: `t [instance] prim u v` (the instance for
/// scenes only), or `miss`. A -0 is written 0.
fn write_closest(
    out: &mut impl Write,
    hit: Option<(f32, Option<u32>, u32, f32, f32)>,
) -> std::io::Result<()> {
    let hit = hit.map(|(t, i, p, u, v)| (t + 0.0, i, p, u + 0.0, v + 0.0));
    match hit {
        None => writeln!(out, "miss"),
        Some((t, Some(i), p, u, v)) => writeln!(out, "{t} {i} {p} {u} {v}"),
        Some((t, None, p, u, v)) => writeln!(out, "{t} {p} {u} {v}"),
    }
}

/// Ray queries on the GPU, answered as the CPU answers them: batches of at
/// most one submission's rays as they are read, and whatever is read
/// whenever the input has nothing more buffered (so memory stays bounded
/// and answers start before the input ends), up to the first bad line, then
/// that line's error. `offset` is subtracted from origins (an asset's frame
/// offset); answers name the instance only `for_scene`.
fn gpu_rays<W: Write>(
    device: Device,
    world: &World,
    stdin: impl BufRead,
    out: &mut W,
    any_hit: bool,
    offset: [f64; 3],
    for_scene: bool,
) -> Result<()> {
    let mut g = GpuScene::new(device, world)?;
    let mut answer = |batch: &mut Vec<RayRecord>, out: &mut W| -> Result<()> {
        let rays = std::mem::take(batch);
        let (hits, _) = g.trace(&rays, any_hit.then_some(Shadow::Exact))?;
        for h in hits {
            if any_hit {
                write_any(out, h.instance == 1)?;
            } else {
                let hit = (h.instance != linespace::gpu::layout::NO_HIT)
                    .then(|| (h.t, for_scene.then_some(h.instance), h.prim, h.u, h.v));
                write_closest(out, hit)?;
            }
        }
        Ok(())
    };
    let mut batch = Vec::new();
    let bad = for_each_ray(stdin, offset, |input| {
        let (lineno, ray) = match input {
            Input::Idle => {
                answer(&mut batch, out)?;
                return Ok(out.flush()?);
            }
            Input::Ray(lineno, ray) => (lineno, ray),
        };
        ray.check()
            .map_err(|e| anyhow::anyhow!("stdin:{lineno}: {e}"))?;
        batch.push(RayRecord {
            origin: ray.origin.into(),
            tmin: ray.tmin,
            dir: ray.dir.into(),
            tmax: ray.tmax,
        });
        if batch.len() == linespace::gpu::SUBMIT_ITEMS as usize {
            answer(&mut batch, out)?;
        }
        Ok(())
    });
    answer(&mut batch, out)?;
    report_validation(&g);
    out.flush()?;
    bad
}

/// Whether standard input has data ready to read now (or its end).
#[cfg(unix)]
fn stdin_ready() -> bool {
    let mut fd = libc::pollfd {
        fd: 0,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, no wait.
    unsafe { libc::poll(&mut fd, 1, 0) > 0 }
}

#[cfg(not(unix))]
fn stdin_ready() -> bool {
    false
}

/// What [`for_each_ray`] hands on: a ray and its line number, or word that
/// the input holds nothing more read ahead (the next read may wait, so the
/// answers so far should reach the reader: `rays` can run as a coprocess).
enum Input {
    Ray(usize, Ray),
    Idle,
}

/// Parses each input line as a ray (origins shifted by `offset`) and hands
/// it on, with [`Input::Idle`] before each read that may wait: when the
/// buffer is empty and, on Unix, standard input has nothing ready. (Reads
/// of a whole buffer bypass `input`'s own smaller buffer, so what is ready
/// is what the descriptor has.)
fn for_each_ray(
    input: impl std::io::Read,
    offset: [f64; 3],
    mut f: impl FnMut(Input) -> Result<()>,
) -> Result<()> {
    let mut r = std::io::BufReader::with_capacity(1 << 20, input);
    let mut line = String::new();
    for lineno in 1.. {
        if r.buffer().is_empty() && !stdin_ready() {
            f(Input::Idle)?;
        }
        line.clear();
        if r.read_line(&mut line)
            .with_context(|| format!("stdin:{lineno}: reading"))?
            == 0
        {
            break;
        }
        let text = line.strip_suffix('\n').unwrap_or(&line);
        let text = text.strip_suffix('\r').unwrap_or(text);
        match parse_ray(text, offset) {
            Ok(RayLine::Blank) => {}
            Ok(RayLine::Ray(r)) => f(Input::Ray(lineno, r))?,
            Err(e) => bail!("stdin:{lineno}: {e}"),
        }
    }
    Ok(())
}
