//! The Vulkan backend against the CPU: per pixel on every bundled scene, on
//! adversarial ray queries, and over the frames of an animation. Runs on
//! lavapipe in CI, with the Khronos validation layer on: any validation
//! message fails the test.

mod common;

use std::path::{Path, PathBuf};

use glam::Vec3;
use linespace::gpu::layout::{HitRecord, RayRecord, BAD_RAY, NO_HIT};
use linespace::gpu::vk::{GpuError, Options};
use linespace::gpu::{Device, GpuScene};
use linespace::render::world::{Mode, World};
use linespace::render::{self, Frame, FrameDiff};
use linespace::scene::{LoadOptions, Scene};
use linespace::tlas::TlasKind;
use linespace::trace::Shadow;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn opts() -> LoadOptions {
    LoadOptions {
        cache_dir: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bakes")),
    }
}

fn load_sized(path: &Path, w: u32, h: u32) -> Scene {
    let mut s = Scene::load(path, &opts(), &mut |_| {}).unwrap_or_else(|e| panic!("{e:#}"));
    s.camera.width = w;
    s.camera.height = h;
    s
}

/// A device with validation on (`LINESPACE_VK_VALIDATION=0` turns it off,
/// for GPUs whose machine lacks the layer), or `None` (with the reason
/// printed) where this machine has no Vulkan; in CI that is a failure.
fn device() -> Option<Device> {
    match Device::new(&Options::from_env(true)) {
        Ok(c) => Some(c),
        Err(e @ (GpuError::NoLoader(_) | GpuError::NoDevice(_) | GpuError::NoValidationLayer)) => {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "CI needs Vulkan (mesa-vulkan-drivers, vulkan-validationlayers): {e}"
            );
            linespace::test_skipped(&e.to_string());
            None
        }
        Err(e) => panic!("{e}"),
    }
}

fn assert_no_messages(g: &GpuScene) {
    let m = g.device().context().take_messages();
    assert!(m.is_empty(), "validation messages:\n{}", m.join("\n"));
}

/// Compares a GPU frame with the CPU's: hits, shadow decisions and the
/// linear colours (their f32 bits) must agree exactly.
fn compare(what: &str, cpu: &Frame, gpu: &Frame) {
    assert_eq!(
        cpu.shadow_rays, gpu.shadow_rays,
        "{what}: shadow rays traced"
    );
    let d = cpu.diff(gpu);
    if d != FrameDiff::default() {
        let k = (0..cpu.hits.len()).find(|&k| cpu.hits[k] != gpu.hits[k]);
        panic!(
            "{what}: {} hits, {} shadow decisions, {} colours differ (first hit: pixel {k:?})",
            d.hits, d.shadows, d.colours
        );
    }
}

/// Renders `world`'s frame with exact shadows on both backends, requires
/// them equal and no validation message; returns the device.
fn frame_matches(what: &str, dev: Device, world: &World) -> Device {
    let camera = &world.scene().camera;
    let mut g = GpuScene::new(dev, world).unwrap();
    let cpu = render::render(world, camera, Shadow::Exact).unwrap();
    let gpu = g.render(camera, Shadow::Exact).unwrap();
    compare(what, &cpu, &gpu.frame);
    assert_no_messages(&g);
    g.into_device()
}

#[test]
fn gpu_renders_match_the_cpu_on_every_scene() {
    let Some(dev) = device() else { return };
    let mut dev = Some(dev);
    for f in common::scene_files() {
        if !common::scene_available(&f) {
            continue;
        }
        let scene = load_sized(&f, 40, 30);
        let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        dev = Some(frame_matches(
            &f.display().to_string(),
            dev.take().unwrap(),
            &world,
        ));
    }
}

fn scene(name: &str, w: u32, h: u32) -> Option<Scene> {
    let f = PathBuf::from(ROOT).join("scenes").join(name);
    common::scene_available(&f).then(|| load_sized(&f, w, h))
}

#[test]
fn gpu_shadow_modes_and_top_levels_match_the_cpu() {
    let Some(mut dev) = device() else { return };
    let shadows = [
        Shadow::Exact,
        Shadow::Shaft {
            level: 0,
            near: 0.0,
        },
        Shadow::Shaft {
            level: 1,
            near: 1.0,
        },
        Shadow::Shaft {
            level: 2,
            near: 4.0,
        },
        Shadow::Solid { near: 0.0 },
        Shadow::Solid { near: 1.0 },
    ];
    for name in ["default.ron", "grids/bunny-m4.ron", "sponza.ron"] {
        let Some(scene) = scene(name, 64, 48) else {
            continue;
        };
        for tlas in [TlasKind::Bvh, TlasKind::List] {
            let mut world = World::new(&scene, Mode::Local, tlas, 0.0, None).unwrap();
            world.prepare(Shadow::Solid { near: 0.0 });
            let mut g = GpuScene::new(dev, &world).unwrap();
            for shadow in shadows {
                let cpu = render::render(&world, &scene.camera, shadow).unwrap();
                let gpu = g.render(&scene.camera, shadow).unwrap();
                compare(&format!("{name} {tlas:?} {shadow}"), &cpu, &gpu.frame);
            }
            assert_no_messages(&g);
            dev = g.into_device();
        }
    }
}

#[test]
fn gpu_animation_frames_match_the_cpu() {
    let Some(mut dev) = device() else { return };
    for name in ["dynamic-bunnies.ron", "dynamic-dragons.ron", "default.ron"] {
        let Some(scene) = scene(name, 48, 36) else {
            continue;
        };
        let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        let mut g = GpuScene::new(dev, &world).unwrap();
        for k in 0..4 {
            if k > 0 {
                world.update(k as f64 * 7.0, None).unwrap();
                g.update(&world).unwrap();
            }
            let cpu = render::render(&world, &scene.camera, Shadow::Exact).unwrap();
            let gpu = g.render(&scene.camera, Shadow::Exact).unwrap();
            compare(&format!("{name} frame {k}"), &cpu, &gpu.frame);
        }
        assert_no_messages(&g);
        dev = g.into_device();
    }
}

/// Rays no structure likes: camera and random rays, axis-parallel and nearly
/// parallel directions, origins on and inside instance boxes, tiny and huge
/// directions, far origins, short and empty segments, and invalid rays.
fn adversarial_rays(world: &World, rng: &mut common::Rng) -> Vec<RayRecord> {
    let scene = world.scene();
    let cam = render::Pinhole::new(&scene.camera);
    let (w, h) = (scene.camera.width, scene.camera.height);
    let mut rays = Vec::new();
    let mut push = |o: Vec3, d: Vec3, tmin: f32, tmax: f32| {
        rays.push(RayRecord {
            origin: o.into(),
            tmin,
            dir: d.into(),
            tmax,
        })
    };
    for k in 0..400 {
        let (o, d) = cam.ray(rng.below(w as usize) as u32, rng.below(h as usize) as u32);
        push(o, d, 0.0, f32::INFINITY);
        if k % 4 == 0 {
            push(o, d, rng.range(0.0, 5.0), rng.range(5.0, 20.0));
        }
    }
    let boxes = world.tlas.instance_boxes();
    let axes = [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
    for k in 0..600 {
        let b = boxes[rng.below(boxes.len())];
        let size = b.max - b.min;
        let inside = b.min + size * Vec3::new(rng.f32(), rng.f32(), rng.f32());
        let target = b.min + size * Vec3::new(rng.f32(), rng.f32(), rng.f32());
        let outside = inside + rng.unit() * size.max_element() * 2.0;
        match k % 10 {
            0 => push(inside, rng.unit(), 0.0, f32::INFINITY),
            1 => push(outside, target - outside, 0.0, f32::INFINITY),
            2 => push(outside, axes[rng.below(6)], 0.0, f32::INFINITY),
            3 => {
                // On a box face, moving along it.
                let mut o = inside;
                o.x = b.min.x;
                push(o, axes[1 + rng.below(2)], 0.0, f32::INFINITY)
            }
            4 => {
                let a = axes[rng.below(6)];
                push(inside, a + rng.unit() * 1e-7, 0.0, f32::INFINITY)
            }
            5 => push(outside, (target - outside) * 1e-30, 0.0, f32::INFINITY),
            6 => push(outside, (target - outside) * 1e30, 0.0, f32::INFINITY),
            7 => {
                let far = target + rng.unit() * 1e30;
                push(far, target - far, 0.0, f32::INFINITY)
            }
            8 => push(outside, target - outside, 0.2, 0.9),
            _ => push(inside, rng.unit(), 0.0, 0.0),
        }
    }
    // Directions so short that a hit's `t` would pass f32::MAX (no hit) or
    // nearly (a hit), subnormal ones too.
    for k in 0..10 {
        let b = boxes[k % boxes.len()];
        let target = (b.min + b.max) * 0.5;
        let outside = target + (b.max - b.min).max_element() * 2.0 * Vec3::new(0.3, 0.5, 0.8);
        for s in [1e-36, 1e-38, 1e-41, 1e-45] {
            push(
                outside,
                (target - outside).normalize() * s,
                0.0,
                f32::INFINITY,
            );
        }
    }
    let bad = [
        (Vec3::NAN, Vec3::X, 0.0, 1.0),
        (Vec3::ZERO, Vec3::ZERO, 0.0, 1.0),
        (Vec3::ZERO, Vec3::new(f32::INFINITY, 0.0, 0.0), 0.0, 1.0),
        (Vec3::ZERO, Vec3::X, 2.0, 1.0),
        (Vec3::ZERO, Vec3::X, -1.0, 1.0),
        (Vec3::ZERO, Vec3::X, 0.0, f32::NAN),
    ];
    for (o, d, a, b) in bad {
        push(o, d, a, b);
    }
    rays
}

/// A hit as `(t, instance, prim, u, v)`.
type Answer = (f32, u32, u32, f32, f32);

/// A CPU answer as the GPU's record.
fn record<E>(answer: Result<Option<Answer>, E>) -> HitRecord {
    match answer {
        Err(_) => HitRecord {
            instance: NO_HIT,
            prim: BAD_RAY,
            ..HitRecord::default()
        },
        Ok(None) => HitRecord {
            t: f32::INFINITY,
            instance: NO_HIT,
            prim: NO_HIT,
            u: 0.0,
            v: 0.0,
        },
        Ok(Some((t, instance, prim, u, v))) => HitRecord {
            t,
            instance,
            prim,
            u,
            v,
        },
    }
}

/// The CPU world's closest hit in the GPU's record.
fn cpu_closest(world: &World, r: &RayRecord) -> HitRecord {
    let (o, d) = (Vec3::from(r.origin), Vec3::from(r.dir));
    record(
        world
            .closest_hit(o, d, r.tmin, r.tmax)
            .map(|h| h.map(|s| (s.t, s.instance, s.prim, s.u, s.v))),
    )
}

#[test]
fn gpu_ray_queries_match_the_cpu() {
    let Some(mut dev) = device() else { return };
    let mut rng = common::Rng(7);
    for name in [
        "default.ron",
        "grids/bunny-m10.ron",
        "grids/dragon-m3.ron",
        "sponza.ron",
    ] {
        let Some(scene) = scene(name, 64, 48) else {
            continue;
        };
        let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        world.prepare(Shadow::Solid { near: 0.0 });
        let mut g = GpuScene::new(dev, &world).unwrap();
        let rays = adversarial_rays(&world, &mut rng);
        let (hits, _) = g.trace(&rays, None).unwrap();
        let mut hit_count = 0;
        for (r, h) in rays.iter().zip(&hits) {
            let cpu = cpu_closest(&world, r);
            hit_count += (cpu.instance != NO_HIT) as usize;
            assert_eq!(cpu, *h, "{name}: closest hit of {r:?}");
        }
        assert!(hit_count > rays.len() / 4, "{name}: only {hit_count} hits");
        for shadow in common::shadow_modes() {
            let (occ, _) = g.trace(&rays, Some(shadow)).unwrap();
            for (r, h) in rays.iter().zip(&occ) {
                let (o, d) = (Vec3::from(r.origin), Vec3::from(r.dir));
                match world.occluded(o, d, r.tmin, r.tmax, shadow) {
                    Err(_) => assert_eq!(h.prim, BAD_RAY, "{name}: {r:?} is refused"),
                    Ok(b) => assert_eq!(h.instance, b as u32, "{name} {shadow}: {r:?}"),
                }
            }
        }
        assert_no_messages(&g);
        dev = g.into_device();
    }
}

/// Far, sheared instances (`common::far_sheared_scene`) and rays from up to
/// 10⁷ away, most of them beyond the world's reach (`World::reach`), where
/// the kernel must carry them into an instance's frame in f64 as the CPU
/// does: the same closest hits, bit for bit, and exact any hits.
#[test]
fn gpu_carries_far_rays_into_far_sheared_instances_as_the_cpu_does() {
    let Some(mut dev) = device() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut rng = common::Rng(9);
    let (mut rays_in_all, mut beyond, mut hit_count) = (0, 0, 0);
    for case in 0..12 {
        let (path, corners) = common::far_sheared_scene(dir.path(), &mut rng);
        let scene = load_sized(&path, 8, 8);
        let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        let boxes = world.tlas.instance_boxes();
        let rays: Vec<RayRecord> = (0..200)
            .map(|_| {
                let (o, d) = common::far_ray(&mut rng, &boxes, &corners);
                RayRecord {
                    origin: o.into(),
                    tmin: 0.0,
                    dir: d.into(),
                    tmax: f32::INFINITY,
                }
            })
            .collect();
        rays_in_all += rays.len();
        beyond += (rays.iter())
            .filter(|r| Vec3::from(r.origin).abs().max_element() > world.reach())
            .count();
        let mut g = GpuScene::new(dev, &world).unwrap();
        let (hits, _) = g.trace(&rays, None).unwrap();
        let (any, _) = g.trace(&rays, Some(Shadow::Exact)).unwrap();
        for ((r, h), a) in rays.iter().zip(&hits).zip(&any) {
            let cpu = cpu_closest(&world, r);
            hit_count += (cpu.instance != NO_HIT) as usize;
            assert_eq!(cpu, *h, "scene {case}: closest hit of {r:?}");
            let (o, d) = (Vec3::from(r.origin), Vec3::from(r.dir));
            let b = world.occluded(o, d, r.tmin, r.tmax, Shadow::Exact).unwrap();
            assert_eq!(a.instance, b as u32, "scene {case}: any hit of {r:?}");
        }
        assert_no_messages(&g);
        dev = g.into_device();
    }
    eprintln!("far sheared instances: {rays_in_all} rays, {beyond} beyond reach, {hit_count} hit");
    assert!(
        beyond >= 100,
        "only {beyond} of {rays_in_all} rays beyond reach"
    );
    assert!(
        hit_count > rays_in_all / 5,
        "only {hit_count} of {rays_in_all} rays hit"
    );
}

/// The CPU traversal tests' ray suite (tests/traversal.rs) against single
/// assets, on the GPU: the same closest hits, bit for bit, and any-hit
/// answers, on real meshes at extreme scales and offsets.
#[test]
fn gpu_asset_queries_match_the_cpu_on_the_traversal_suite() {
    let Some(mut dev) = device() else { return };
    let (Some(teapot), Some(bunny)) = (
        common::real_mesh("teapot.obj"),
        common::real_mesh("stanford-bunny.obj"),
    ) else {
        return;
    };
    let cases = [
        ("bunny n6 d3", common::bake_mesh(&bunny, 6, 3), 1),
        ("teapot n2 d6", common::bake_mesh(&teapot, 2, 6), 5),
        (
            "teapot x1e-4",
            common::bake_mesh(&common::scaled(&teapot, 1e-4, Vec3::ZERO), 6, 3),
            6,
        ),
        (
            "teapot x1e5",
            common::bake_mesh(&common::scaled(&teapot, 1e5, Vec3::ZERO), 6, 3),
            7,
        ),
        (
            "teapot +1e4",
            common::bake_mesh(
                &common::scaled(&teapot, 1.0, Vec3::new(1e4, 2e4, -1e4)),
                6,
                3,
            ),
            11,
        ),
    ];
    for (name, asset, seed) in cases {
        let suite = common::ray_suite(&asset, 300, seed);
        let scene = Scene::of_asset(Path::new(name), asset);
        let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        let tracer = linespace::trace::Tracer::new(
            scene.assets[0].asset.view(),
            linespace::trace::Accel::LineSpace,
        );
        let rays: Vec<RayRecord> = suite
            .iter()
            .map(|(_, r)| RayRecord {
                origin: r.origin.into(),
                tmin: r.tmin,
                dir: r.dir.into(),
                tmax: r.tmax,
            })
            .collect();
        let mut g = GpuScene::new(dev, &world).unwrap();
        let (hits, _) = g.trace(&rays, None).unwrap();
        let (any, _) = g.trace(&rays, Some(Shadow::Exact)).unwrap();
        let mut found = 0;
        for (((kind, r), h), a) in suite.iter().zip(&hits).zip(&any) {
            let cpu = record(
                tracer
                    .closest_hit(r)
                    .map(|h| h.map(|x| (x.t, 0, x.prim, x.u, x.v))),
            );
            found += (cpu.instance == 0) as usize;
            assert_eq!(cpu, *h, "{name} {kind}: {r:?}");
            match tracer.any_hit(r) {
                Ok(b) => assert_eq!(a.instance, b as u32, "{name} {kind} any hit: {r:?}"),
                Err(_) => assert_eq!(a.prim, BAD_RAY, "{name} {kind} refused any hit: {r:?}"),
            }
        }
        assert!(found > suite.len() / 4, "{name}: only {found} hits");
        assert_no_messages(&g);
        dev = g.into_device();
    }
}

/// The rays an adversarial search found losing hits on the CPU (see
/// `common::boundary_leak_cases`): the kernel finds the same hits, closest
/// and any.
#[test]
fn gpu_finds_the_hits_of_the_found_boundary_leaks() {
    let Some(mut dev) = device() else { return };
    for (what, asset, r) in common::boundary_leak_cases() {
        let tracer =
            linespace::trace::Tracer::new(asset.view(), linespace::trace::Accel::LineSpace);
        let cpu = record(
            tracer
                .closest_hit(&r)
                .map(|h| h.map(|x| (x.t, 0, x.prim, x.u, x.v))),
        );
        assert_eq!(cpu.instance, 0, "{what}: the CPU hits {r:?}");
        let scene = Scene::of_asset(Path::new(&what), asset);
        let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        let mut g = GpuScene::new(dev, &world).unwrap();
        let rays = [RayRecord {
            origin: r.origin.into(),
            tmin: r.tmin,
            dir: r.dir.into(),
            tmax: r.tmax,
        }];
        let (hits, _) = g.trace(&rays, None).unwrap();
        assert_eq!(hits[0], cpu, "{what}: {r:?}");
        let (any, _) = g.trace(&rays, Some(Shadow::Exact)).unwrap();
        assert_eq!(any[0].instance, 1, "{what}: any hit {r:?}");
        assert_no_messages(&g);
        dev = g.into_device();
    }
}

/// A frame of more than 2^20 pixels is traced in several submissions (each
/// bounded by the timeout) and still equals the CPU's.
#[test]
fn gpu_frames_of_several_submissions_match_the_cpu() {
    let Some(dev) = device() else { return };
    let scene = scene("default.ron", 1100, 960).unwrap();
    let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    frame_matches("default 1100x960", dev, &world);
}

/// A scene without lights: background and ambient only, on both backends.
#[test]
fn gpu_lightless_scene_matches_the_cpu() {
    let Some(dev) = device() else { return };
    let mut scene = scene("default.ron", 40, 30).unwrap();
    scene.lights.clear();
    let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    let cpu = render::render(&world, &scene.camera, Shadow::Exact).unwrap();
    let background = cpu.color.iter().filter(|&&c| c == scene.background).count();
    assert!(
        background > 0 && background < cpu.color.len(),
        "{background} background pixels"
    );
    frame_matches("default without lights", dev, &world);
}

/// A query batch of more than 2^20 rays goes in several submissions; the
/// rays past the first keep their own answers.
#[test]
fn gpu_query_batches_of_several_submissions_match_the_cpu() {
    let Some(dev) = device() else { return };
    let scene = scene("default.ron", 64, 48).unwrap();
    let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    let mut g = GpuScene::new(dev, &world).unwrap();
    let cam = render::Pinhole::new(&scene.camera);
    // Misses (pointing away from everything), then camera rays.
    let away = RayRecord {
        origin: scene.camera.eye.into(),
        tmin: 0.0,
        dir: (scene.camera.eye - scene.camera.target).into(),
        tmax: f32::INFINITY,
    };
    let mut rays = vec![away; (1 << 20) + 7];
    for y in 0..48 {
        for x in 0..64 {
            let (o, d) = cam.ray(x, y);
            rays.push(RayRecord {
                origin: o.into(),
                tmin: 0.0,
                dir: d.into(),
                tmax: f32::INFINITY,
            });
        }
    }
    let (hits, _) = g.trace(&rays, None).unwrap();
    assert_eq!(hits.len(), rays.len());
    let first = cpu_closest(&world, &away);
    assert_eq!(first.instance, NO_HIT);
    assert!(hits[..(1 << 20) + 7].iter().all(|h| *h == first));
    let tail = (1 << 20) + 7;
    let mut found = 0;
    for (r, h) in rays[tail..].iter().zip(&hits[tail..]) {
        let cpu = cpu_closest(&world, r);
        found += (cpu.instance != NO_HIT) as usize;
        assert_eq!(cpu, *h, "{r:?}");
    }
    assert!(found > 500, "{found} hits");
    assert_no_messages(&g);
}

/// A normal f32 with a random 24-bit significand, sign and an exponent in
/// `-e..=e`.
fn random_normal(rng: &mut common::Rng, e: i32) -> f32 {
    let exp = (rng.below((2 * e + 1) as usize) as i32 - e + 127) as u32;
    let bits = (rng.next_u64() as u32 & 0x807f_ffff) | (exp << 23);
    f32::from_bits(bits)
}

/// The kernel's correctly rounded division and square root (shaders/fmath.glsl)
/// correct estimates a few ulps off, as Vulkan's f64 accuracy allows. On
/// devices whose f64 division and square root are exact (lavapipe) the kernel
/// never needs that, so the test hands the correction estimates made wrong on
/// purpose (up to 3 ulps either way from the device's own f64 results, which
/// it takes to be within an ulp), and checks the kernel's `fdiv` and `fsqrt`
/// themselves, special operands included.
#[test]
fn gpu_ulp_corrections_give_correctly_rounded_quotients_and_roots() {
    let Some(dev) = device() else { return };
    let ctx = dev.context();
    let mut rng = common::Rng(0x5eed_f3a7);
    // Operands whose quotients and roots stay far from subnormals (which a
    // device may flush) and from overflow.
    let mut pairs: Vec<[f32; 2]> = (0..100_000)
        .map(|_| [random_normal(&mut rng, 60), random_normal(&mut rng, 60)])
        .collect();
    // Quotients next to powers of two and significands of all ones, where an
    // ulp changes size.
    for k in 0..2000u32 {
        let m = f32::from_bits(0x3f80_0000 + k);
        let n = f32::from_bits(0x3fff_ffff - k);
        pairs.extend([[1.0, m], [m, 1.0], [n, m], [m, n], [2.0, n], [n * n, n]]);
    }
    let ordinary = pairs.len();
    // Zeros, infinities, NaN and overflow: only `fdiv` and `fsqrt` are
    // checked on these (an estimate "ulps off" means nothing there).
    let (inf, nan, max) = (f32::INFINITY, f32::NAN, f32::MAX);
    pairs.extend([
        [1.0, 0.0],
        [-1.0, 0.0],
        [1.0, -0.0],
        [0.0, 0.0],
        [0.0, 5.0],
        [-0.0, 5.0],
        [nan, 1.0],
        [1.0, nan],
        [inf, 2.0],
        [2.0, -inf],
        [inf, inf],
        [max, 0.5],
        [-max, 0.25],
        [max, 2.0],
    ]);
    let bytes: Vec<u8> = pairs
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let src = ctx.upload("fmath test pairs", &bytes).unwrap();
    let dst = ctx
        .storage("fmath test results", pairs.len() as u64 * 64)
        .unwrap();
    let spirv = linespace::gpu::vk::spirv_words(include_bytes!("../shaders/fmath_test.spv"));
    let kernel = ctx.kernel(&spirv, 20).unwrap();
    let count = pairs.len() as u32;
    let mut push = Vec::new();
    push.extend_from_slice(&src.address().to_le_bytes());
    push.extend_from_slice(&dst.address().to_le_bytes());
    push.extend_from_slice(&count.to_le_bytes());
    let dispatch = linespace::gpu::vk::Dispatch {
        push,
        groups: [count.div_ceil(64), 1, 1],
    };
    ctx.run(&kernel, &[dispatch]).unwrap();
    let out: Vec<f32> = ctx
        .read(&dst)
        .unwrap()
        .chunks_exact(4)
        .map(|w| f32::from_le_bytes([w[0], w[1], w[2], w[3]]))
        .collect();
    let m = ctx.take_messages();
    assert!(m.is_empty(), "validation messages:\n{}", m.join("\n"));
    // Bit for bit; a NaN only where the CPU's answer is one too.
    let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
    let (mut wrong, mut checked, mut nans) = (Vec::new(), 0usize, 0usize);
    for (i, &[a, b]) in pairs.iter().enumerate() {
        let (q, r) = (a / b, a.abs().sqrt());
        let slots: &[usize] = if i < ordinary {
            &[0, 1, 2, 3, 4, 5, 6, 7]
        } else {
            &[7]
        };
        for &k in slots {
            let what = if k == 7 {
                "the kernel's own".to_string()
            } else {
                format!("{} ulp off", k as i32 - 3)
            };
            let (gq, gr) = (out[16 * i + k], out[16 * i + 8 + k]);
            checked += 2;
            nans += q.is_nan() as usize + r.is_nan() as usize;
            if !same(gq, q) {
                wrong.push(format!(
                    "{a:e} / {b:e}, estimate {what}: {gq:e}, want {q:e}"
                ));
            }
            if !same(gr, r) {
                wrong.push(format!(
                    "sqrt {:e}, estimate {what}: {gr:e}, want {r:e}",
                    a.abs()
                ));
            }
        }
    }
    // The random operands' roots are real: the only NaN answers are the
    // special operands' 0/0, NaN/1, 1/NaN, ∞/∞ and sqrt(|NaN|).
    assert_eq!(nans, 5, "NaN answers");
    assert!(
        wrong.is_empty(),
        "{} of {checked} results differ from the CPU's, e.g.:\n{}",
        wrong.len(),
        wrong[..wrong.len().min(10)].join("\n")
    );
}
