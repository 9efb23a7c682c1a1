//! CPU and Vulkan backends side by side: the same frames of the bundled
//! scenes, rays per second of each, measured in this run on this machine;
//! prints a Markdown table. The GPU frames are checked against the CPU's.
//!
//! `cargo bench --bench backends [-- --width W --height H --repeat R
//! --shadows S SCENE.ron ...]` (default: 320×240, 3 repeats, exact shadows,
//! the benchmark scenes that this machine has the meshes for).
//! `tools/gpu-check.sh` runs it on a real GPU.

use std::path::PathBuf;
use std::time::Instant;

use linespace::bake::human_bytes;
use linespace::gpu::vk::Options;
use linespace::gpu::{Device, GpuScene};
use linespace::render::world::{Mode, World};
use linespace::render::{self, Frame};
use linespace::scene::{LoadOptions, Scene};
use linespace::tlas::TlasKind;
use linespace::trace::Shadow;

const SCENES: [&str; 6] = [
    "default.ron",
    "dynamic-bunnies.ron",
    "grids/bunny-m10.ron",
    "grids/dragon-m10.ron",
    "sponza.ron",
    "dynamic-dragons.ron",
];

struct Args {
    width: u32,
    height: u32,
    repeat: usize,
    shadow: Shadow,
    scenes: Vec<PathBuf>,
}

fn args() -> Args {
    let mut a = Args {
        width: 320,
        height: 240,
        repeat: 3,
        shadow: Shadow::Exact,
        scenes: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        let mut value = |name: &str| it.next().unwrap_or_else(|| panic!("{name} needs a value"));
        match s.as_str() {
            "--width" => a.width = value("--width").parse().expect("--width W"),
            "--height" => a.height = value("--height").parse().expect("--height H"),
            "--repeat" => a.repeat = value("--repeat").parse().expect("--repeat R"),
            "--shadows" => {
                a.shadow = match value("--shadows").as_str() {
                    "exact" => Shadow::Exact,
                    "solid" => Shadow::Solid { near: 1.0 },
                    other => panic!("--shadows exact|solid, not {other}"),
                }
            }
            "--bench" => {}
            other if other.ends_with(".ron") => a.scenes.push(PathBuf::from(other)),
            other => panic!("unknown argument {other}"),
        }
    }
    if a.scenes.is_empty() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes");
        let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
        for s in SCENES {
            let p = root.join(s);
            let text = std::fs::read_to_string(&p).unwrap();
            if text.contains("shared/data/") && !data.exists() {
                eprintln!("skipped {s}: ../shared/data is missing");
                continue;
            }
            a.scenes.push(p);
        }
    }
    a
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn rays(f: &Frame) -> f64 {
    (f.primary_rays + f.shadow_rays) as f64
}

fn main() {
    let a = args();
    let mut device = match Device::new(&Options::default()) {
        Ok(d) => Some(d),
        Err(e) => {
            eprintln!("no GPU column: {e}");
            None
        }
    };
    let threads = rayon::current_num_threads();
    let gpu_name = device.as_ref().map_or("none".to_string(), |d| {
        d.context().device_name().to_string()
    });
    println!(
        "\n{}×{}, shadows {}, median of {} frames; CPU: {threads} threads; GPU: {gpu_name}\n",
        a.width, a.height, a.shadow, a.repeat
    );
    println!("| scene | instances | rays/frame | CPU Mrays/s | GPU Mrays/s (kernel) | GPU Mrays/s (with readback) | GPU ÷ CPU | GPU upload | GPU memory | hits / shadows / colours differing |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let opts = LoadOptions::default();
    for path in &a.scenes {
        let mut scene = Scene::load(path, &opts, &mut |_| {})
            .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        scene.camera.width = a.width;
        scene.camera.height = a.height;
        let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        world.prepare(a.shadow);
        // One frame to warm up (page faults of the assets, the thread
        // pool), as the GPU gets, then the measured ones.
        let mut cpu_frame = render::render(&world, &scene.camera, a.shadow).unwrap();
        let mut cpu_s = Vec::new();
        for _ in 0..a.repeat {
            let t = Instant::now();
            let f = render::render(&world, &scene.camera, a.shadow).unwrap();
            cpu_s.push(t.elapsed().as_secs_f64());
            cpu_frame = f;
        }
        let n = rays(&cpu_frame);
        let cpu_rate = n / median(cpu_s) / 1e6;
        let name = path
            .strip_prefix(env!("CARGO_MANIFEST_DIR"))
            .unwrap_or(path)
            .display()
            .to_string();
        let Some(dev) = device.take() else {
            println!(
                "| {name} | {} | {n} | {cpu_rate:.2} | – | – | – | – | – | – |",
                scene.instances.len()
            );
            continue;
        };
        let mut g = GpuScene::new(dev, &world).unwrap();
        // One frame to warm up (first-dispatch costs), then the measured ones.
        let warm = g.render(&scene.camera, a.shadow).unwrap();
        let mut d = cpu_frame.diff(&warm.frame);
        let (mut kernel_s, mut wall_s) = (Vec::new(), Vec::new());
        for _ in 0..a.repeat {
            let t = Instant::now();
            let f = g.render(&scene.camera, a.shadow).unwrap();
            wall_s.push(t.elapsed().as_secs_f64());
            kernel_s.push(f.gpu_seconds);
            // Every frame is compared (the most differing pixels shown).
            let e = cpu_frame.diff(&f.frame);
            d.hits = d.hits.max(e.hits);
            d.shadows = d.shadows.max(e.shadows);
            d.colours = d.colours.max(e.colours);
        }
        let kernel = n / median(kernel_s) / 1e6;
        let wall = n / median(wall_s) / 1e6;
        let m = g.memory();
        println!(
            "| {name} | {} | {n} | {cpu_rate:.2} | {kernel:.2} | {wall:.2} | {:.2}× | {:.1} ms | {} | {} / {} / {} |",
            scene.instances.len(),
            kernel / cpu_rate,
            g.upload_seconds * 1e3,
            human_bytes(m.assets + m.instances + m.image),
            d.hits,
            d.shadows,
            d.colours,
        );
        device = Some(g.into_device());
    }
}
