//! Scenes end to end: every bundled scene renders; local, global and brute
//! force agree per pixel; animation equals the static scene of its frame;
//! shadow rays never hit the surface they leave; bad scene files fail clearly;
//! bakes are cached and re-baked when stale.

mod common;

use std::path::{Path, PathBuf};

use glam::DAffine3;
use linespace::bake::Params;
use linespace::render::world::{bake_global, Mode, World};
use linespace::render::{self, Frame, FrameDiff};
use linespace::scene::{LoadOptions, Scene};
use linespace::tlas::TlasKind;
use linespace::trace::Shadow;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Bakes of test scenes are cached here, never in `../shared/data`.
fn opts() -> LoadOptions {
    LoadOptions {
        cache_dir: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bakes")),
    }
}

fn load(path: &Path) -> Scene {
    Scene::load(path, &opts(), &mut |_| {}).unwrap_or_else(|e| panic!("{e:#}"))
}

fn load_sized(path: &Path, w: u32, h: u32) -> Scene {
    let mut s = load(path);
    s.camera.width = w;
    s.camera.height = h;
    s
}

fn global_params() -> Params {
    Params { n: 6, depth: 3 }
}

fn render_at(scene: &Scene, mode: Mode, tlas: TlasKind, frame: f64, shadow: Shadow) -> Frame {
    let global = (mode == Mode::Global)
        .then(|| bake_global(scene, frame, global_params(), &mut |_| {}).unwrap());
    let world = World::new(scene, mode, tlas, frame, global).unwrap();
    render::render(&world, &scene.camera, shadow).unwrap()
}

#[test]
fn every_scene_renders() {
    let files = common::scene_files();
    assert!(files.iter().any(|f| f.ends_with("default.ron")));
    for f in files {
        if !common::scene_available(&f) {
            continue;
        }
        let scene = load_sized(&f, 40, 30);
        let last = (scene.frames - 1) as f64;
        for frame in [0.0, last] {
            let img = render_at(&scene, Mode::Local, TlasKind::Bvh, frame, Shadow::Exact);
            let hits = img.hits.iter().filter(|h| h.is_some()).count();
            assert!(hits > 0, "{}: frame {frame}: nothing visible", f.display());
            assert!(
                img.color
                    .iter()
                    .all(|c| c.is_finite() && c.min_element() >= 0.0),
                "{}: bad colour",
                f.display()
            );
        }
    }
}

/// A scene of mirrored, rotated, non-uniformly scaled, tiny, huge and far
/// instances of the bundled meshes.
fn transforms_scene(dir: &Path) -> PathBuf {
    let meshes = format!("{ROOT}/scenes/meshes");
    let text = format!(
        r#"Scene(
    camera: (eye: (0, 2, 9), target: (0, 0, 0), fov: 50, width: 64, height: 48),
    lights: [
        Point(position: (3, 6, 5), intensity: 60),
        Directional(direction: (0.3, -1, -0.2)),
    ],
    meshes: {{
        "knot": (path: "{meshes}/torus-knot.obj", n: 4, depth: 3),
        "sphere": (path: "{meshes}/sphere.obj", n: 5, depth: 2),
        "plane": (path: "{meshes}/plane.obj", n: 3, depth: 2),
    }},
    instances: [
        (mesh: "plane", transform: (translation: (0, -1.5, 0), scale: (6, 1, 6))),
        (mesh: "knot", transform: (scale: (0.4, 0.7, 0.3), rotation: AxisAngle(axis: (1, 1, 0), degrees: 37))),
        (mesh: "knot", transform: (translation: (-2.5, 0, 1), scale: (-0.3, 0.3, 0.3))),
        (mesh: "knot", transform: (translation: (2.5, 0, 1), rotation: Quat((0.2, 0.1, 0.3, 0.9)), scale: 0.35)),
        (mesh: "sphere", transform: (translation: (0, 1.6, 2), scale: (1.5, 0.2, 0.6))),
        (mesh: "sphere", transform: (translation: (1.2, -1, 3), scale: 0.00002)),
        (mesh: "sphere", transform: (translation: (0, 0, -4000), scale: 3000)),
        (mesh: "sphere", transform: (matrix: ((0.4, 0.3, 0, -1), (0, 0.5, 0, -1), (0.1, 0, 0.6, 3), (0, 0, 0, 1)))),
    ],
)"#
    );
    let p = dir.join("transforms.ron");
    std::fs::write(&p, text).unwrap();
    p
}

/// 125 instances in a 5 × 5 × 5 grid, each scaled, turned or mirrored its
/// own way: enough that the top level is a tree of several levels.
fn grid_scene(dir: &Path) -> PathBuf {
    let mut instances = String::new();
    for i in 0..125 {
        let (x, y, z) = (i % 5, (i / 5) % 5, i / 25);
        let at = |c: i32| f64::from(c - 2) * 1.1;
        let mesh = if i % 9 == 0 { "knot" } else { "sphere" };
        let s = 0.25 + 0.05 * f64::from(i % 4);
        let mirror = if i % 7 == 0 { -1.0 } else { 1.0 };
        instances += &format!(
            "(mesh: {mesh:?}, transform: (translation: ({}, {}, {}), scale: ({}, {s}, {}), rotation: AxisAngle(axis: (1, {}, 0.5), degrees: {}))),\n",
            at(x),
            at(y),
            at(z),
            mirror * s,
            s * 0.8,
            i % 5,
            17 * i
        );
    }
    knots_and_spheres(
        &dir.join("grid.ron"),
        "eye: (1.5, 2.5, 8), target: (0, 0, 0), fov: 45, width: 64, height: 48",
        "(4, 6, 5)",
        [(4, 2), (4, 2)],
        &instances,
    )
}

/// Writes a scene of the bundled knot and sphere (`params`: their n, d)
/// at `path`, lit by one point light.
fn knots_and_spheres(
    path: &Path,
    camera: &str,
    light: &str,
    params: [(u32, u32); 2],
    instances: &str,
) -> PathBuf {
    let meshes = format!("{ROOT}/scenes/meshes");
    let [(kn, kd), (sn, sd)] = params;
    let text = format!(
        r#"Scene(
    camera: ({camera}),
    lights: [Point(position: {light}, intensity: 60)],
    meshes: {{
        "knot": (path: "{meshes}/torus-knot.obj", n: {kn}, depth: {kd}),
        "sphere": (path: "{meshes}/sphere.obj", n: {sn}, depth: {sd}),
    }},
    instances: [
{instances}    ],
)"#
    );
    std::fs::write(path, text).unwrap();
    path.to_path_buf()
}

fn default_scene() -> PathBuf {
    PathBuf::from(ROOT).join("scenes/default.ron")
}

/// Per pixel: the same instance and triangle, shadow decisions and colour.
fn assert_same(a: &Frame, b: &Frame, what: &str) {
    let d = a.diff(b);
    assert_eq!(d, FrameDiff::default(), "{what}: pixels differ");
}

/// The crowd's lights: one of them reaches only part of it.
const CROWD_LIGHTS: &str = "Point(position: (2, 6, 4), intensity: 50), \
    Directional(direction: (-0.4, -1, -0.3), intensity: 1), \
    Point(position: (-3, 2, 0), intensity: 20, range: 4)";

/// A crowd of 20 moving instances over a static floor with three static
/// ones and `lights` (more moving rectangles than a row may hold).
fn crowd_scene(dir: &Path, lights: &str) -> PathBuf {
    let meshes = format!("{ROOT}/scenes/meshes");
    let mut instances = vec![r#"(mesh: "plane", transform: (scale: (8, 1, 8)))"#.to_string()];
    for i in 0..20 {
        let (x, z) = ((i % 5) as f32 * 1.6 - 3.2, (i / 5) as f32 * -1.2);
        instances.push(if i % 2 == 0 {
            format!(r#"(mesh: "knot", transform: (translation: ({x}, 0.8, {z}), scale: 0.35), animation: Velocity(axis: (1, 0, 0), degrees: 9))"#)
        } else {
            format!(r#"(mesh: "sphere", transform: (translation: ({x}, 0.4, {z}), scale: 0.3), animation: Velocity(linear: (0.15, 0, 0)))"#)
        });
    }
    for x in [-2.5, 0.0, 2.5] {
        instances.push(format!(
            r#"(mesh: "sphere", transform: (translation: ({x}, 0.5, 2), scale: 0.5))"#
        ));
    }
    let text = format!(
        r#"Scene(
    camera: (eye: (0, 4, 9), target: (0, 0.5, -1), width: 64, height: 48),
    frames: 8,
    lights: [{lights}],
    meshes: {{ "knot": (path: "{meshes}/torus-knot.obj", n: 4, depth: 2), "sphere": (path: "{meshes}/sphere.obj", n: 4, depth: 2), "plane": (path: "{meshes}/plane.obj", n: 5, depth: 1) }},
    instances: [{}],
)"#,
        instances.join(",\n")
    );
    let p = dir.join(format!("crowd-{}.ron", lights.len()));
    std::fs::write(&p, text).unwrap();
    p
}

/// Frames a sequence cannot reuse (the camera or the shadow mode changed,
/// or reuse is off) are written over the last one's buffers, of another
/// size too: they equal a fresh render as well, with lights and without,
/// and so do the frames that reuse them.
#[test]
fn frames_written_over_other_frames_equal_fresh_renders() {
    let dir = tempfile::tempdir().unwrap();
    let modes = common::shadow_modes();
    for lights in [CROWD_LIGHTS, ""] {
        let scene = load_sized(&crowd_scene(dir.path(), lights), 64, 48);
        let mut small = scene.camera;
        (small.width, small.height) = (40, 30);
        for reuse in [true, false] {
            let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
            // Solid shafts serve that mode and leave the others as they are.
            world.prepare(modes[2]);
            let mut seq = render::Sequence::new(reuse);
            let mut reused = 0;
            for k in 0..scene.frames {
                if k > 0 {
                    world.update(k as f64, None).unwrap();
                }
                // Small at frames 1 and 5; the mode changes at 3 and 6.
                let cam = if k % 4 == 1 { small } else { scene.camera };
                let shadow = modes[(k as usize / 3) % 3];
                let fresh = render::render(&world, &cam, shadow).unwrap();
                let got = seq.render(&world, &cam, shadow).unwrap();
                assert_same(
                    got,
                    &fresh,
                    &format!("lights [{lights}], reuse {reuse}, frame {k}"),
                );
                reused += got.reused_pixels;
            }
            assert_eq!(
                reused > 0,
                reuse,
                "lights [{lights}]: {reused} pixels reused"
            );
        }
    }
}

/// A sequence that copies the pixels no moving instance can reach renders
/// every frame of both dynamic scenes and of a crowd exactly as a fresh
/// render does (in every shadow mode), and copies a good part of each
/// frame after the first.
#[test]
fn reused_pixels_equal_a_fresh_render_in_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut files: Vec<PathBuf> = ["dynamic-bunnies.ron", "dynamic-dragons.ron"]
        .iter()
        .map(|f| Path::new(ROOT).join("scenes").join(f))
        .collect();
    files.push(crowd_scene(dir.path(), CROWD_LIGHTS));
    for f in files {
        if !common::scene_available(&f) {
            continue;
        }
        let scene = load_sized(&f, 64, 48);
        for shadow in common::shadow_modes() {
            let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
            world.prepare(shadow);
            let mut seq = render::Sequence::new(true);
            let (mut reused, mut pixels) = (0, 0);
            for k in 0..scene.frames {
                if k > 0 {
                    world.update(k as f64, None).unwrap();
                }
                let fresh = render::render(&world, &scene.camera, shadow).unwrap();
                let got = seq.render(&world, &scene.camera, shadow).unwrap();
                let what = format!("{} frame {k} {shadow}", f.display());
                assert_same(got, &fresh, &what);
                let px = u64::from(got.width * got.height);
                if k == 0 {
                    assert_eq!(got.reused_pixels, 0, "{what}");
                } else {
                    assert!(got.reused_pixels < px, "{what}: something moves");
                    reused += got.reused_pixels;
                    pixels += px;
                }
                assert_eq!(got.primary_rays + got.reused_pixels, px, "{what}");
                assert_eq!(
                    got.shadow_rays + got.reused_shadow_rays,
                    fresh.shadow_rays,
                    "{what}"
                );
            }
            assert!(
                reused * 3 > pixels,
                "{}: {reused} of {pixels} pixels reused",
                f.display()
            );
        }
    }
}

#[test]
fn local_and_brute_agree_per_pixel_and_global_nearly() {
    let dir = tempfile::tempdir().unwrap();
    // 99 columns: rows end in a run of fewer than eight pixels.
    for (path, (w, h)) in [
        (default_scene(), (96, 72)),
        (transforms_scene(dir.path()), (96, 72)),
        (transforms_scene(dir.path()), (99, 37)),
        (grid_scene(dir.path()), (96, 72)),
    ] {
        let scene = load_sized(&path, w, h);
        let brute = render_at(&scene, Mode::Brute, TlasKind::Bvh, 0.0, Shadow::Exact);
        assert!(brute.hits.iter().filter(|h| h.is_some()).count() > (w * h / 4) as usize);
        assert!(brute.shadowed.iter().any(|&s| s));
        for tlas in [TlasKind::Bvh, TlasKind::List] {
            let local = render_at(&scene, Mode::Local, tlas, 0.0, Shadow::Exact);
            assert_same(
                &local,
                &brute,
                &format!("{}: local {tlas:?} vs brute", path.display()),
            );
        }
        // The global baseline traces world-space copies of the triangles,
        // rounded once more: it may differ from the instanced scene only
        // where a ray passes within rounding of an edge.
        let global = render_at(&scene, Mode::Global, TlasKind::Bvh, 0.0, Shadow::Exact);
        let FrameDiff { hits, shadows, .. } = global.diff(&brute);
        let n = global.hits.len();
        assert!(
            hits * 500 <= n && shadows * 500 <= n,
            "{}: global differs from brute in {hits} hits and {shadows} shadow decisions of {n} pixels",
            path.display()
        );
    }
}

/// Instances that coincide (one mesh, one transform) tie on every ray: the
/// lower instance takes the hit, one by one and eight rays together alike.
#[test]
fn coinciding_instances_give_their_hits_to_the_lower_one() {
    let dir = tempfile::tempdir().unwrap();
    let sphere = r#"(mesh: "sphere", transform: (translation: (1, 0, 0), scale: 1.5))"#;
    let knot = r#"(mesh: "knot", transform: (translation: (-1, 0, 0), scale: 0.5))"#;
    let path = knots_and_spheres(
        &dir.path().join("twins.ron"),
        "eye: (0, 1, 7), target: (0, 0, 0), fov: 50, width: 83, height: 40",
        "(3, 6, 5)",
        [(4, 3), (5, 2)],
        &format!("{sphere},\n{knot},\n{knot},\n{sphere},\n{knot},\n"),
    );
    let scene = load(&path);
    let brute = render_at(&scene, Mode::Brute, TlasKind::Bvh, 0.0, Shadow::Exact);
    let local = render_at(&scene, Mode::Local, TlasKind::Bvh, 0.0, Shadow::Exact);
    assert_same(&local, &brute, "coinciding instances: local vs brute");
    let seen: std::collections::BTreeSet<u32> =
        local.hits.iter().flatten().map(|&(i, _)| i).collect();
    assert_eq!(seen, [0, 1].into(), "instances hit");
}

/// Writes an instance transform as an exact RON matrix.
fn ron_matrix(m: &DAffine3) -> String {
    let c = m.matrix3;
    let t = m.translation;
    format!(
        "matrix: (({:?}, {:?}, {:?}, {:?}), ({:?}, {:?}, {:?}, {:?}), ({:?}, {:?}, {:?}, {:?}), (0, 0, 0, 1))",
        c.x_axis.x, c.y_axis.x, c.z_axis.x, t.x,
        c.x_axis.y, c.y_axis.y, c.z_axis.y, t.y,
        c.x_axis.z, c.y_axis.z, c.z_axis.z, t.z,
    )
}

/// The three motions of `animated_frame_equals_static_scene`'s scene at
/// frame 7, worked out by hand from the scene spec (§5): points are mapped
/// and compared, so that the check does not repeat the code's composition.
fn motions_at_frame_7_follow_the_spec(scene: &Scene) {
    use glam::DVec3;
    let at = |i: usize, p: DVec3| {
        scene.instances[i]
            .motion
            .as_ref()
            .unwrap()
            .at(7.0)
            .transform_point3(p)
    };
    let close = |a: DVec3, b: DVec3, what: &str| {
        assert!((a - b).length() < 1e-12, "{what}: {a} against {b}")
    };
    // The knot: scale 0.5, then 7 · 9 = 63 degrees about the world x axis
    // through its bounds centre p = 0.5 · c, which stays put.
    let h = scene.assets[scene.instances[0].asset as usize]
        .asset
        .header();
    let c = (DVec3::from(h.bounds_min.map(f64::from)) + DVec3::from(h.bounds_max.map(f64::from)))
        / 2.0
        + DVec3::from(h.frame_offset);
    let p = 0.5 * c;
    let (s, co) = 63f64.to_radians().sin_cos();
    close(at(0, c), p, "knot centre");
    close(
        at(0, c + DVec3::X),
        p + DVec3::new(0.5, 0.0, 0.0),
        "knot along x",
    );
    close(
        at(0, c + DVec3::Y),
        p + 0.5 * DVec3::new(0.0, co, s),
        "knot along y",
    );
    close(
        at(0, c + DVec3::Z),
        p + 0.5 * DVec3::new(0.0, -s, co),
        "knot along z",
    );
    // The first sphere: 7 · 0.4 along x from x = −3, not turned.
    for q in [DVec3::ZERO, DVec3::ONE, DVec3::new(-2.0, 5.0, 1.0)] {
        close(at(1, q), q + DVec3::new(-0.2, 0.0, 0.0), "sliding sphere");
    }
    // The keyed sphere: 3/16 of the way from the frame-4 key to the frame-20
    // one (whose rotation is the identity and scale 1), applied after its
    // transform, a translation by (0, −2, 0).
    let w = 3.0 / 16.0;
    let (s, co) = (30f64 * (1.0 - w)).to_radians().sin_cos();
    let keyed = |q: DVec3| {
        let m = q + DVec3::new(0.0, -2.0, 0.0);
        let m = DVec3::new(m.x * (2.0 - w), m.y, m.z);
        DVec3::new(co * m.x - s * m.y, s * m.x + co * m.y, m.z) + DVec3::new(w, 1.0, 0.0)
    };
    for q in [DVec3::ZERO, DVec3::X, DVec3::new(0.5, 3.0, -1.0)] {
        close(at(2, q), keyed(q), "keyed sphere");
    }
}

#[test]
fn animated_frame_equals_static_scene() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = format!("{ROOT}/scenes/meshes");
    let head = format!(
        r#"camera: (eye: (0, 3, 10), target: (0, 0, 0), width: 64, height: 48),
    lights: [Point(position: (2, 6, 4), intensity: 50)],
    meshes: {{ "knot": (path: "{meshes}/torus-knot.obj", n: 4, depth: 2), "sphere": (path: "{meshes}/sphere.obj", n: 4, depth: 2) }},"#
    );
    let animated = format!(
        r#"Scene({head}
    frames: 10,
    instances: [
        (mesh: "knot", transform: (scale: 0.5), animation: Velocity(axis: (1, 0, 0), degrees: 9)),
        (mesh: "sphere", transform: (translation: (-3, 0, 0)), animation: Velocity(linear: (0.4, 0, 0))),
        (mesh: "sphere", transform: (translation: (0, -2, 0)), animation: Keyframes([
            (frame: 0, scale: 1),
            (frame: 4, translation: (0, 1, 0), rotation: Euler((0, 0, 30)), scale: (2, 1, 1)),
            (frame: 20, translation: (1, 1, 0)),
        ])),
    ],
)"#
    );
    let ap = dir.path().join("animated.ron");
    std::fs::write(&ap, animated).unwrap();
    let scene = load(&ap);
    let k = 7.0;
    motions_at_frame_7_follow_the_spec(&scene);
    let instances: Vec<String> = scene
        .instances
        .iter()
        .map(|i| {
            let mesh = &scene.assets[i.asset as usize].name;
            format!(
                "(mesh: {mesh:?}, transform: ({})),",
                ron_matrix(&i.motion.as_ref().unwrap().at(k))
            )
        })
        .collect();
    let sp = dir.path().join("static.ron");
    std::fs::write(
        &sp,
        format!("Scene({head}\n instances: [{}])", instances.join("\n")),
    )
    .unwrap();
    let still = load(&sp);
    // The animated world is built at frame 0 and moved frame by frame.
    let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    for f in 1..=7 {
        world.update(f as f64, None).unwrap();
    }
    let moved = render::render(&world, &scene.camera, Shadow::Exact).unwrap();
    let fixed = render_at(&still, Mode::Local, TlasKind::Bvh, 0.0, Shadow::Exact);
    assert!(moved.hits.iter().filter(|h| h.is_some()).count() > 100);
    assert_same(&moved, &fixed, "frame 7 vs static");
    // And the frame really moved things.
    let first = render_at(&scene, Mode::Local, TlasKind::Bvh, 0.0, Shadow::Exact);
    assert_ne!(first.hits, moved.hits);
    // Keys that are fine alone may interpolate to a singular transform.
    let flip = format!(
        r#"Scene({head} instances: [(mesh: "knot", animation: Keyframes([(frame: 0, scale: 1), (frame: 2, scale: (1, -1, 1))]))])"#
    );
    let fp = dir.path().join("flip.ron");
    std::fs::write(&fp, flip).unwrap();
    let flip = load(&fp);
    assert!(World::new(&flip, Mode::Local, TlasKind::Bvh, 0.0, None).is_ok());
    let err = World::new(&flip, Mode::Local, TlasKind::Bvh, 1.0, None)
        .err()
        .unwrap();
    assert!(
        format!("{err:#}").contains("instance 0 at frame 1: transform is singular"),
        "{err:#}"
    );
}

#[test]
fn shadow_rays_never_hit_the_triangle_they_leave() {
    let dir = tempfile::tempdir().unwrap();
    for path in [default_scene(), transforms_scene(dir.path())] {
        let scene = load_sized(&path, 160, 120);
        let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        let cam = render::Pinhole::new(&scene.camera);
        let (mut tried, mut acne) = (0, 0);
        for y in 0..scene.camera.height {
            for x in 0..scene.camera.width {
                let (o, d) = cam.ray(x, y);
                let Some(hit) = world.closest_hit(o, d, 0.0, f32::INFINITY).unwrap() else {
                    continue;
                };
                let s = world.surface(&hit, d);
                for l in &scene.lights {
                    let to = match *l {
                        linespace::scene::Light::Point { position, .. } => position - s.spawn(),
                        linespace::scene::Light::Directional { towards, .. } => towards,
                    };
                    if s.normal.dot(to) <= 0.0 {
                        continue;
                    }
                    tried += 1;
                    if let Some(h) = world
                        .closest_hit(s.spawn(), to, 0.0, f32::INFINITY)
                        .unwrap()
                    {
                        if (h.instance, h.prim) == (hit.instance, hit.prim) {
                            acne += 1;
                        }
                    }
                }
            }
        }
        assert!(tried > 10_000, "{tried}");
        assert_eq!(
            acne,
            0,
            "{}: {acne} of {tried} shadow rays hit their own triangle",
            path.display()
        );
    }
}

#[test]
fn bad_scene_files_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let knot = format!("{ROOT}/scenes/meshes/torus-knot.obj");
    let scene = |camera: &str, mesh: &str, transform: &str| {
        format!(
            r#"Scene(
    camera: ({camera}),
    meshes: {{ "m": ({mesh}) }},
    instances: [ (mesh: "m", transform: ({transform})) ],
)"#
        )
    };
    let cam = "eye: (0, 0, 5), target: (0, 0, 0)";
    let ok_mesh = format!("path: {knot:?}, n: 3, depth: 1");
    let cases = [
        (scene(cam, &ok_mesh, "scael: 2"), "bad.ron:4:47: Unexpected field named `scael`"),
        (scene(cam, "path: \"nowhere.obj\"", ""), "nowhere.obj"),
        (scene(cam, &ok_mesh, "scale: NaN"), "transform is not finite"),
        (scene(cam, &ok_mesh, "scale: (1, 0, 1)"), "transform is singular"),
        (scene(cam, &ok_mesh, "scale: 1e-39"), "leaves single precision's range"),
        (scene(cam, &ok_mesh, "scale: 1e39"), "leaves single precision's range"),
        (scene(cam, &ok_mesh, "scale: 1e200"), "leaves single precision's range (its scale overflows"),
        (scene("eye: (0, 0, 1e20), target: (0, 0, 0)", &ok_mesh, ""), "at most 1e18 keeps camera rays finite"),
        (scene(&format!("{cam}, width: 0"), &ok_mesh, ""), "camera resolution 0x480"),
        (scene("eye: (0, 0, 5), target: (0, 0, 5)", &ok_mesh, ""), "camera.eye and camera.target coincide"),
        (scene(cam, &format!("path: {knot:?}, n: 1"), ""), "n = 1"),
        (scene(cam, "path: \"x.lsb\", n: 4", ""), "n and depth are fixed in the baked file"),
        (
            scene(cam, &ok_mesh, "matrix: ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 1, 1))"),
            "must be [0, 0, 0, 1]",
        ),
        ("Scene(camera: (eye: (0, 0, 1), target: (0, 0, 0)), meshes: {}, instances: [(mesh: \"x\")])".into(), "no mesh named \"x\""),
        (scene(cam, &ok_mesh, "rotation: AxisAngle(axis: (0, 1, 0), degrees: 9, deg: 2)"), "Unexpected field named `deg`"),
        (
            format!("Scene(camera: ({cam}), meshes: {{ \"m\": ({ok_mesh}), \"m\": ({ok_mesh}) }}, instances: [])"),
            "\"m\" is defined twice",
        ),
    ];
    // A byte-order mark is no error.
    let p = dir.path().join("bom.ron");
    std::fs::write(&p, format!("\u{feff}{}", scene(cam, &ok_mesh, ""))).unwrap();
    Scene::load(&p, &opts(), &mut |_| {}).unwrap();
    for (text, want) in cases {
        let p = dir.path().join("bad.ron");
        std::fs::write(&p, &text).unwrap();
        let err = match Scene::load(&p, &opts(), &mut |_| {}) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => format!("{e:#}"),
        };
        assert!(
            err.contains(want),
            "error {err:?} does not say {want:?} for\n{text}"
        );
        assert!(
            err.contains("bad.ron"),
            "error {err:?} does not name the file"
        );
    }
}

#[test]
fn bakes_are_cached_and_rebaked_when_stale() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("knot.obj");
    std::fs::copy(format!("{ROOT}/scenes/meshes/torus-knot.obj"), &src).unwrap();
    let write = |n: u32| {
        let p = dir.path().join("s.ron");
        std::fs::write(
            &p,
            format!(
                r#"Scene(camera: (eye: (0, 0, 9), target: (0, 0, 0)),
                meshes: {{ "k": (path: "knot.obj", n: {n}, depth: 2), "unused": (path: "missing.obj") }},
                instances: [(mesh: "k")])"#
            ),
        )
        .unwrap();
        p
    };
    let local = LoadOptions::default();
    let p = write(3);
    let s = Scene::load(&p, &local, &mut |_| {}).unwrap();
    assert!(s.times.bake > 0.0);
    assert_eq!(s.assets.len(), 1, "the unused mesh must not be opened");
    assert_eq!(
        s.assets[0].origin.path,
        dir.path().join("knot.obj.n3d2.lsb")
    );
    drop(s);
    let s = Scene::load(&p, &local, &mut |_| {}).unwrap();
    assert_eq!(s.times.bake, 0.0, "a valid cached bake is reused");
    drop(s);
    // Another n is another file; an edited source is stale.
    let s = Scene::load(&write(4), &local, &mut |_| {}).unwrap();
    assert!(s.times.bake > 0.0);
    assert_eq!(
        s.assets[0].origin.path,
        dir.path().join("knot.obj.n4d2.lsb")
    );
    drop(s);
    let mut text = std::fs::read_to_string(&src).unwrap();
    text.push_str("# edited\n");
    std::fs::write(&src, text).unwrap();
    let s = Scene::load(&write(4), &local, &mut |_| {}).unwrap();
    assert!(s.times.bake > 0.0, "an edited source must be re-baked");
    drop(s);
    // --cache-dir puts bakes there instead.
    let cache = dir.path().join("cache");
    let s = Scene::load(
        &write(4),
        &LoadOptions {
            cache_dir: Some(cache.clone()),
        },
        &mut |_| {},
    )
    .unwrap();
    assert!(s.assets[0].origin.path.starts_with(&cache));
}

/// A `.gltf` keeps its geometry in a `.bin` beside it: editing only that
/// makes the cached bake stale as well.
#[test]
fn editing_a_gltf_buffer_makes_its_bake_stale() {
    let dir = tempfile::tempdir().unwrap();
    for f in ["transforms.gltf", "transforms.bin"] {
        std::fs::copy(format!("{ROOT}/tests/data/meshes/{f}"), dir.path().join(f)).unwrap();
    }
    let p = dir.path().join("s.ron");
    std::fs::write(
        &p,
        r#"Scene(camera: (eye: (0, 0, 9), target: (0, 0, 0)),
        meshes: { "t": (path: "transforms.gltf", n: 2, depth: 2) }, instances: [(mesh: "t")])"#,
    )
    .unwrap();
    let local = LoadOptions::default();
    let bounds = |s: &Scene| s.assets[0].asset.header().bounds_max;
    let s = Scene::load(&p, &local, &mut |_| {}).unwrap();
    assert!(s.times.bake > 0.0);
    let before = bounds(&s);
    drop(s);
    let s = Scene::load(&p, &local, &mut |_| {}).unwrap();
    assert_eq!(s.times.bake, 0.0, "a valid cached bake is reused");
    drop(s);
    // Vertex 1 of the first mesh, (1, 0, 0), moves to x = 1.5.
    let bin = dir.path().join("transforms.bin");
    let mut bytes = std::fs::read(&bin).unwrap();
    bytes[12..16].copy_from_slice(&1.5f32.to_le_bytes());
    std::fs::write(&bin, bytes).unwrap();
    let s = Scene::load(&p, &local, &mut |_| {}).unwrap();
    assert!(s.times.bake > 0.0, "an edited .bin must be re-baked");
    assert_ne!(bounds(&s), before, "the new bake sees the edited buffer");
}

/// Approximate shadows only ever add "blocked" answers: every shadow ray that
/// exact tracing finds blocked stays blocked, and the primary hits do not
/// change. With `near` beyond the scene they are exact.
#[test]
fn approximate_shadows_only_add_blockers() {
    let dir = tempfile::tempdir().unwrap();
    for path in [default_scene(), transforms_scene(dir.path())] {
        let scene = load_sized(&path, 80, 60);
        let exact = render_at(&scene, Mode::Local, TlasKind::Bvh, 0.0, Shadow::Exact);
        for shadow in [
            Shadow::Shaft {
                level: 0,
                near: 0.0,
            },
            Shadow::Shaft {
                level: 2,
                near: 1.0,
            },
            Shadow::Solid { near: 0.0 },
            Shadow::Solid { near: 1.0 },
            Shadow::Shaft {
                level: 1,
                near: 1e9,
            },
            Shadow::Solid { near: 1e9 },
        ] {
            let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
            world.prepare(shadow);
            let approx = render::render(&world, &scene.camera, shadow).unwrap();
            assert_eq!(approx.hits, exact.hits);
            let lost = exact
                .shadowed
                .iter()
                .zip(&approx.shadowed)
                .filter(|(e, a)| **e && !**a)
                .count();
            assert_eq!(
                lost,
                0,
                "{}: {shadow}: {lost} blocked rays came out lit",
                path.display()
            );
            let added = exact
                .shadowed
                .iter()
                .zip(&approx.shadowed)
                .filter(|(e, a)| !**e && **a)
                .count();
            let far =
                matches!(shadow, Shadow::Shaft { near, .. } | Shadow::Solid { near } if near > 1e8);
            if far {
                assert_eq!(added, 0, "{shadow}");
            }
            if shadow
                == (Shadow::Shaft {
                    level: 0,
                    near: 0.0,
                })
            {
                // The naive rule shadows lit points wrongly (its own surface).
                assert!(added > 100, "{added}");
            }
        }
    }
}

/// A glTF file as a scene: one asset per glTF mesh, one instance per node.
#[test]
fn gltf_scene_instances_its_nodes() {
    let Some(truck) = common::data_file("CesiumMilkTruck.glb") else {
        return;
    };
    let scene = load_sized(&truck, 96, 72);
    assert_eq!(scene.assets.len(), 2, "truck body and wheels");
    assert_eq!(scene.instances.len(), 3, "one body, two wheel instances");
    let brute = render_at(&scene, Mode::Brute, TlasKind::Bvh, 0.0, Shadow::Exact);
    let local = render_at(&scene, Mode::Local, TlasKind::Bvh, 0.0, Shadow::Exact);
    let seen: std::collections::BTreeSet<u32> = local.hits.iter().flatten().map(|h| h.0).collect();
    assert_eq!(seen.len(), 3, "the framing camera sees every instance");
    assert_same(&local, &brute, "truck: local vs brute");
}

/// `EXT_mesh_gpu_instancing`: one instance per listed transform, on top of
/// the node's own.
#[test]
fn gltf_gpu_instancing_makes_instances() {
    let dir = tempfile::tempdir().unwrap();
    let mut bin: Vec<u8> = Vec::new();
    let tetra: [[f32; 3]; 4] = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    tetra
        .iter()
        .flatten()
        .for_each(|f| bin.extend(f.to_le_bytes()));
    [0u16, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]
        .iter()
        .for_each(|i| bin.extend(i.to_le_bytes()));
    let shifts: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0]];
    shifts
        .iter()
        .flatten()
        .for_each(|f| bin.extend(f.to_le_bytes()));
    std::fs::write(dir.path().join("t.bin"), &bin).unwrap();
    let json = format!(
        r#"{{"asset": {{"version": "2.0"}}, "scene": 0, "scenes": [{{"nodes": [0]}}],
  "extensionsUsed": ["EXT_mesh_gpu_instancing"],
  "nodes": [{{"mesh": 0, "translation": [0, 0, -2],
    "extensions": {{"EXT_mesh_gpu_instancing": {{"attributes": {{"TRANSLATION": 2}}}}}}}}],
  "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}, "indices": 1}}]}}],
  "buffers": [{{"uri": "t.bin", "byteLength": {}}}],
  "bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 48}},
                  {{"buffer": 0, "byteOffset": 48, "byteLength": 24}},
                  {{"buffer": 0, "byteOffset": 72, "byteLength": 36}}],
  "accessors": [
    {{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]}},
    {{"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}},
    {{"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC3"}}]}}"#,
        bin.len()
    );
    let path = dir.path().join("t.gltf");
    std::fs::write(&path, json).unwrap();
    let scene = load(&path);
    assert_eq!(scene.assets.len(), 1);
    // Flattened as a mesh, the file holds the tetrahedron three times.
    let flat = linespace::mesh::load(&path).unwrap();
    assert_eq!(flat.triangles.len(), 3 * 4);
    // Where each instance puts the source origin (its placement is f32).
    let off = glam::DVec3::from(scene.assets[0].asset.header().frame_offset);
    let at: Vec<glam::DVec3> = scene
        .placed
        .iter()
        .map(|p| p.to_world().transform_point3(-off))
        .collect();
    let want = [[0.0, 0.0, -2.0], [3.0, 0.0, -2.0], [0.0, 3.0, -2.0]];
    assert_eq!(at.len(), want.len());
    for (a, w) in at.iter().zip(want) {
        assert!(a.distance(glam::DVec3::from(w)) < 1e-6, "{a} != {w:?}");
    }
    let img = render_at(&scene, Mode::Local, TlasKind::Bvh, 0.0, Shadow::Exact);
    let seen: std::collections::BTreeSet<u32> = img.hits.iter().flatten().map(|h| h.0).collect();
    assert_eq!(seen.len(), 3);
}

/// What grows with the instance count stays near 100 bytes per instance for
/// a static grid (the placements are the scene's own, not copied); where
/// anything moves, the world adds its own placements, and each mover its
/// motion.
#[test]
fn instances_cost_about_100_bytes_each() {
    let dir = tempfile::tempdir().unwrap();
    // `movers` of the 1000 instances move.
    let grid = |movers: usize| load(&common::sphere_grid(dir.path(), 1000, movers));
    let still = grid(0);
    let mut world = World::new(&still, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    world.update(5.0, None).unwrap();
    assert!(matches!(world.placed, std::borrow::Cow::Borrowed(_)));
    // The top level aside: frame 0 of a motion may round its boxes apart.
    let still_bytes = world.instance_bytes() - world.tlas.bytes();
    let per = world.instance_bytes() as f64 / 1000.0;
    assert!(
        common::PER_INSTANCE_BYTES.contains(&per),
        "{per} bytes per instance"
    );
    // Where anything moves the world keeps its own placements, all of them;
    // each mover adds its motion.
    let motion = std::mem::size_of::<linespace::scene::Motion>();
    for movers in [1, 1000] {
        let moving = grid(movers);
        let world = World::new(&moving, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
        assert!(matches!(world.placed, std::borrow::Cow::Owned(_)));
        assert_eq!(
            world.instance_bytes() - world.tlas.bytes() - still_bytes,
            movers * motion + 1000 * 48,
            "{movers} movers"
        );
    }
}

/// A glTF scene's meshes are cached apart: one mesh's bake copied over
/// another's is baked again, not used. A mesh of lines only places nothing.
#[test]
fn gltf_mesh_bakes_never_stand_in_for_each_other() {
    let dir = tempfile::tempdir().unwrap();
    for f in ["transforms.gltf", "transforms.bin", "lines.gltf"] {
        std::fs::copy(format!("{ROOT}/tests/data/meshes/{f}"), dir.path().join(f)).unwrap();
    }
    let beside = LoadOptions::default();
    let path = dir.path().join("transforms.gltf");
    let scene = Scene::load(&path, &beside, &mut |_| {}).unwrap();
    assert_eq!(scene.assets.len(), 2);
    let counts: Vec<u32> = scene
        .assets
        .iter()
        .map(|a| a.asset.header().triangle_count)
        .collect();
    let files: Vec<PathBuf> = scene.assets.iter().map(|a| a.origin.path.clone()).collect();
    drop(scene);
    std::fs::copy(&files[0], &files[1]).unwrap();
    let again = Scene::load(&path, &beside, &mut |_| {}).unwrap();
    assert!(again.times.bake > 0.0, "the copied bake was used");
    let now: Vec<u32> = again
        .assets
        .iter()
        .map(|a| a.asset.header().triangle_count)
        .collect();
    assert_eq!(now, counts);
    let lines = Scene::load(&dir.path().join("lines.gltf"), &beside, &mut |_| {}).unwrap();
    assert!(lines.instances.is_empty() && lines.assets.is_empty());
}

/// A cache that cannot be written is an error before any bake.
#[test]
fn an_unwritable_cache_fails_before_the_bake() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("afile");
    std::fs::write(&file, b"").unwrap();
    let scene = dir.path().join("s.ron");
    std::fs::write(
        &scene,
        format!(
            r#"Scene(camera: (eye: (0, 0, 9), target: (0, 0, 0)),
            meshes: {{ "k": (path: "{ROOT}/scenes/meshes/torus-knot.obj", n: 3, depth: 2) }},
            instances: [(mesh: "k")])"#
        ),
    )
    .unwrap();
    let opts = LoadOptions {
        cache_dir: Some(file.join("cache")),
    };
    let mut baked = false;
    let err = match Scene::load(&scene, &opts, &mut |m| baked |= m.starts_with("baking")) {
        Ok(_) => panic!("cached under a file"),
        Err(e) => format!("{e:#}"),
    };
    assert!(
        err.contains("cannot cache a bake") && err.contains("afile is a file"),
        "{err}"
    );
    assert!(!baked, "baked before finding no place to keep it");
}

/// glTF lights and cameras get the checks a RON scene's get: a negative
/// light or a field of view of pi or more is an error; a light on a node
/// scaled to zero places nothing.
#[test]
fn gltf_lights_and_cameras_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        format!("{ROOT}/tests/data/meshes/transforms.bin"),
        dir.path().join("transforms.bin"),
    )
    .unwrap();
    let base: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{ROOT}/tests/data/meshes/transforms.gltf")).unwrap(),
    )
    .unwrap();
    let with = |intensity: f64, yfov: f64, light_scale: f64| {
        let mut g = base.clone();
        g["extensionsUsed"] = serde_json::json!(["KHR_lights_punctual"]);
        g["extensions"] = serde_json::json!({"KHR_lights_punctual": {"lights": [
            {"type": "point", "intensity": intensity}]}});
        g["cameras"] = serde_json::json!([{"type": "perspective", "perspective": {"yfov": yfov, "znear": 0.1}}]);
        let nodes = g["nodes"].as_array_mut().unwrap();
        let n = nodes.len();
        nodes.push(
            serde_json::json!({"extensions": {"KHR_lights_punctual": {"light": 0}},
            "translation": [0, 5, 5], "scale": [light_scale, light_scale, light_scale]}),
        );
        nodes.push(serde_json::json!({"camera": 0, "translation": [0, 0, 9]}));
        g["scenes"][0]["nodes"]
            .as_array_mut()
            .unwrap()
            .extend([n.into(), (n + 1).into()]);
        let p = dir.path().join("l.gltf");
        std::fs::write(&p, g.to_string()).unwrap();
        Scene::load(&p, &opts(), &mut |_| {}).map_err(|e| format!("{e:#}"))
    };
    let ok = with(30.0, 0.8, 1.0).unwrap();
    assert_eq!(ok.lights.len(), 1);
    assert!((ok.camera.fov - 0.8f32.to_degrees()).abs() < 1e-4);
    let e = with(-30.0, 0.8, 1.0).err().unwrap();
    assert!(e.contains("light 0") && e.contains(">= 0"), "{e}");
    let e = with(30.0, 4.0, 1.0).err().unwrap();
    assert!(e.contains("camera 0: yfov 4"), "{e}");
    // The hidden light is no light: the default one from above stands in.
    let hidden = with(30.0, 0.8, 0.0).unwrap();
    assert!(matches!(
        hidden.lights[..],
        [linespace::scene::Light::Directional { .. }]
    ));
}
