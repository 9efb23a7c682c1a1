//! Studies that reproduce the 2017 thesis's experiments and test its claims.
//!
//! `cargo bench --bench study -- <cmd> [--quick]`, `<cmd>` one of `thesis`,
//! `tradeoff`, `scaling`, `dynamic` (or `all`). Each prints Markdown tables to
//! stdout, writes them to `out/study/<cmd>.md` (plots as PNG beside them) and
//! reports progress on stderr. Scene files are generated into a temporary
//! folder with absolute mesh paths; per-mesh bakes are cached in
//! `out/study/cache`, and the time of one bake is measured in every run (in a
//! fresh folder when the cache already holds it).
//!
//! `thesis` runs `lsrender` (the release binary of this package, which
//! `cargo bench` builds before the bench; its path comes from
//! `CARGO_BIN_EXE_lsrender`) once per configuration as a child process, so
//! that peak RSS is per configuration. The other studies use the library
//! in-process. Every number printed is measured in the run that prints it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use glam::DVec3;
use linespace::bake::{self, human_bytes, Params};
use linespace::image_error::{flip, rmse, DEFAULT_PPD};
use linespace::plot::{scatter_png, Series};
use linespace::render::world::{bake_global, Mode, World};
use linespace::render::{self, Frame};
use linespace::scene::{cache, LoadOptions, Scene};
use linespace::tlas::TlasKind;
use linespace::trace::Shadow;
use serde_json::Value;

// ---------------------------------------------------------------------------
// Output: every line goes to stdout and into the subcommand's Markdown file.

struct Report {
    name: String,
    text: String,
    started: Instant,
}

impl Report {
    fn new(name: &str, quick: bool) -> Report {
        let mut r = Report {
            name: name.to_string(),
            text: String::new(),
            started: Instant::now(),
        };
        let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
        let load = load
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ");
        r.line(format!(
            "# study {name}{} ({} worker threads; load average at start: {load})\n",
            if quick { " --quick" } else { "" },
            rayon::current_num_threads()
        ));
        r
    }

    fn line(&mut self, s: impl AsRef<str>) {
        println!("{}", s.as_ref());
        self.text.push_str(s.as_ref());
        self.text.push('\n');
    }

    fn finish(mut self) {
        let s = self.started.elapsed().as_secs_f64();
        self.line(format!("\n_This study took {s:.1} s of wall time._"));
        let path = out_dir().join(format!("{}.md", self.name));
        std::fs::write(&path, &self.text).expect("writing the report");
        eprintln!("[study] wrote {}", path.display());
    }
}

fn progress(s: impl AsRef<str>) {
    eprintln!("[study] {}", s.as_ref());
}

// ---------------------------------------------------------------------------
// Places and meshes.

fn out_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("out/study");
    std::fs::create_dir_all(&d).expect("creating out/study");
    d
}

fn cache_dir() -> PathBuf {
    out_dir().join("cache")
}

fn data(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(name);
    let p = std::fs::canonicalize(&p).unwrap_or(p);
    assert!(
        p.exists(),
        "{} is missing (the studies need ../shared/data)",
        p.display()
    );
    p
}

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A mesh baked (and cached) with one setting, with its source-space bounds.
struct MeshInfo {
    lsb: PathBuf,
    center: DVec3,
    extent: DVec3,
    triangles: u32,
    file_bytes: u64,
    /// Load + bake of the source, measured in this run.
    bake_seconds: f64,
}

/// Bakes `src` with `p` into the study cache (or finds it there); when it was
/// cached, bakes it once more into a fresh folder to time the bake.
fn prepare(src: &Path, p: Params) -> MeshInfo {
    let cd = cache_dir();
    let (asset, origin) = cache::resolve(src, Some(p), Some(&cd), &mut |_| {})
        .unwrap_or_else(|e| panic!("baking {}: {e:#}", src.display()));
    let mut bake_seconds = origin.bake_seconds;
    if bake_seconds == 0.0 {
        let tmp = tempfile::tempdir().expect("temp dir");
        let (_, o) = cache::resolve(src, Some(p), Some(tmp.path()), &mut |_| {})
            .unwrap_or_else(|e| panic!("baking {}: {e:#}", src.display()));
        bake_seconds = o.bake_seconds;
    }
    let h = asset.header();
    let off = DVec3::from(h.frame_offset);
    let lo = DVec3::from(h.bounds_min.map(f64::from)) + off;
    let hi = DVec3::from(h.bounds_max.map(f64::from)) + off;
    MeshInfo {
        lsb: origin.path.clone(),
        center: (lo + hi) * 0.5,
        extent: hi - lo,
        triangles: h.triangle_count,
        file_bytes: asset.bytes().len() as u64,
        bake_seconds,
    }
}

// ---------------------------------------------------------------------------
// Scene text.

fn v3(v: DVec3) -> String {
    format!("({}, {}, {})", v.x, v.y, v.z)
}

fn quoted(p: &Path) -> String {
    format!("{:?}", p.to_str().expect("UTF-8 path"))
}

/// A camera at `dir` from the box's centre, far enough that the bounding
/// sphere fits the vertical field of view.
fn camera_ron(lo: DVec3, hi: DVec3, dir: DVec3, fov: f64, w: u32, h: u32) -> String {
    let c = (lo + hi) * 0.5;
    let r = (hi - lo).length() * 0.5;
    let dist = r / (fov.to_radians() * 0.5).sin();
    let eye = c + dir.normalize() * dist;
    format!(
        "camera: (eye: {}, target: {}, fov: {fov}, width: {w}, height: {h}),",
        v3(eye),
        v3(c)
    )
}

/// Translations of an `m × m × m` grid of `info`'s mesh, centre to centre
/// 1.5 × the mesh's largest extent, and the grid's bounds.
fn grid(info: &MeshInfo, m: u32) -> (Vec<DVec3>, DVec3, DVec3) {
    let s = 1.5 * info.extent.max_element();
    let mut t = Vec::with_capacity((m * m * m) as usize);
    for i in 0..m {
        for j in 0..m {
            for k in 0..m {
                t.push(DVec3::new(i as f64, j as f64, k as f64) * s - info.center);
            }
        }
    }
    let lo = -info.extent * 0.5;
    let hi = DVec3::splat((m - 1) as f64 * s) + info.extent * 0.5;
    (t, lo, hi)
}

const GRID_VIEW: DVec3 = DVec3::new(0.9, 0.7, 1.6);

/// A grid scene of one mesh (`mesh_path` a baked `.lsb`, or a source with
/// `nd`), one material, one directional light; optionally a floor below.
fn grid_ron(
    mesh_path: &Path,
    nd: Option<(u32, u32)>,
    info: &MeshInfo,
    m: u32,
    (w, h): (u32, u32),
    floor: Option<(u32, u32)>,
) -> String {
    let (ts, lo, hi) = grid(info, m);
    let mut s = String::from("Scene(\n");
    writeln!(s, "  {}", camera_ron(lo, hi, GRID_VIEW, 40.0, w, h)).unwrap();
    s += "  background: (0.02, 0.03, 0.05),\n";
    s += "  lights: [Directional(direction: (-0.4, -1, -0.3), intensity: 1)],\n";
    s += "  materials: {\"white\": (color: (0.8, 0.8, 0.8))},\n";
    s += "  meshes: {\n";
    let nd_text =
        |nd: Option<(u32, u32)>| nd.map_or(String::new(), |(n, d)| format!(", n: {n}, depth: {d}"));
    writeln!(
        s,
        "    \"mesh\": (path: {}{}),",
        quoted(mesh_path),
        nd_text(nd)
    )
    .unwrap();
    if let Some(f) = floor {
        let plane = repo("scenes/meshes/plane.obj");
        writeln!(
            s,
            "    \"floor\": (path: {}{}),",
            quoted(&plane),
            nd_text(Some(f))
        )
        .unwrap();
    }
    s += "  },\n  instances: [\n";
    for t in &ts {
        writeln!(
            s,
            "    (mesh: \"mesh\", material: \"white\", transform: (translation: {})),",
            v3(*t)
        )
        .unwrap();
    }
    if floor.is_some() {
        let c = (lo + hi) * 0.5;
        let half = (hi - lo).max_element() * 0.9;
        writeln!(
            s,
            "    (mesh: \"floor\", material: \"white\", transform: (translation: {}, scale: ({half}, 1, {half}))),",
            v3(DVec3::new(c.x, lo.y - 0.01 * half, c.z))
        )
        .unwrap();
    }
    s += "  ],\n)\n";
    s
}

fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("writing a scene");
    p
}

fn load(path: &Path) -> Scene {
    Scene::load(
        path,
        &LoadOptions {
            cache_dir: Some(cache_dir()),
        },
        &mut |m| progress(m),
    )
    .unwrap_or_else(|e| panic!("loading {}: {e:#}", path.display()))
}

fn bytes(v: &Value) -> String {
    v.as_u64().map_or("–".into(), human_bytes)
}

fn secs(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

// ---------------------------------------------------------------------------
// thesis: initialisation time and memory, local vs global.

enum Outcome {
    Done { stats: Value, wall: f64 },
    Refused(String),
    OverTime(f64),
    Failed(String),
    Skipped(String),
}

impl Outcome {
    fn describe(&self) -> String {
        match self {
            Outcome::Done { .. } => "ran".into(),
            Outcome::Refused(r) => format!("refused: {r}"),
            Outcome::OverTime(s) => format!("over time limit ({s:.0} s)"),
            Outcome::Failed(e) => format!("failed: {e}"),
            Outcome::Skipped(r) => format!("not run: {r}"),
        }
    }
}

/// Runs `lsrender` on `scene` with a wall-clock limit and reads its stats.
fn lsrender(scene: &Path, extra: &[&str], limit: Duration, tmp: &Path) -> Outcome {
    let json = tmp.join("stats.json");
    let err_path = tmp.join("stderr.txt");
    let _ = std::fs::remove_file(&json);
    let err_file = std::fs::File::create(&err_path).expect("stderr file");
    let t = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_lsrender"))
        .arg(scene)
        .args(["--no-output", "-q", "--frames", "1", "--width", "64"])
        .args(["--height", "48", "--stats-json"])
        .arg(&json)
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err_file)
        .spawn()
        .expect("starting lsrender (built by `cargo bench`)");
    let status = loop {
        if let Some(s) = child.try_wait().expect("waiting for lsrender") {
            break s;
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return Outcome::OverTime(limit.as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let wall = t.elapsed().as_secs_f64();
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    if !status.success() {
        let lines: Vec<&str> = stderr.lines().collect();
        // A panic prints "thread '…' panicked at FILE:LINE:COL:" and then its
        // message; an error, one "lsrender: error: …" line.
        let msg = if let Some(i) = lines.iter().position(|l| l.contains("panicked at")) {
            let at = lines[i].split("panicked at").nth(1).unwrap_or("").trim();
            let what = lines.get(i + 1).copied().unwrap_or("").trim();
            format!("panic at {} {what}", at.trim_end_matches(':'))
        } else {
            lines
                .iter()
                .rev()
                .find(|l| !l.trim().is_empty())
                .copied()
                .unwrap_or("(no message)")
                .trim_start_matches("lsrender: error: ")
                .to_string()
        };
        return if msg.contains("needs about") {
            // The baker's up-front memory estimate: keep its own words.
            Outcome::Refused(msg.rsplit(": ").next().unwrap_or(&msg).to_string())
        } else {
            Outcome::Failed(format!("{status}: {msg}"))
        };
    }
    let text = std::fs::read_to_string(&json).expect("reading the stats JSON");
    Outcome::Done {
        stats: serde_json::from_str(&text).expect("parsing the stats JSON"),
        wall,
    }
}

fn thesis(quick: bool) {
    let mut r = Report::new("thesis", quick);
    let m_max = if quick { 4 } else { 10 };
    let limit = Duration::from_secs(if quick { 20 } else { 120 });
    // A global bake of hundreds of dragons takes minutes.
    let global_limit = Duration::from_secs(if quick { 20 } else { 900 });
    let tmp = tempfile::tempdir().expect("temp dir");
    let p = Params::default();
    r.line(format!(
        "Grids of m×m×m instances of one mesh, n = {}, d = {}, centre to centre 1.5 × the mesh's \
         largest extent, one material, one directional light. Each configuration is one \
         `lsrender SCENE --no-output -q --frames 1 --width 64 --height 48 --stats-json F` child \
         process (`--accel global --global-n {} --global-depth {}` for GLOBAL), so peak RSS is \
         per configuration. LOCAL scenes name the prebaked `.lsb` in out/study/cache directly \
         (no bake, no source hashing); GLOBAL flattens every instance's triangles into world \
         space and bakes one line space over them. Time limit per configuration: {} s ({} s for \
         GLOBAL); m up to {m_max}.\n",
        p.n,
        p.depth,
        p.n,
        p.depth,
        limit.as_secs(),
        global_limit.as_secs()
    ));
    let avail = bake::available_memory();
    for (label, file) in [
        ("bunny", "stanford-bunny.obj"),
        ("dragon", "dragon_vrip.ply.gz"),
    ] {
        let src = data(file);
        progress(format!("thesis: baking {label} once"));
        let info = prepare(&src, p);
        r.line(format!(
            "## {label} ({} triangles)\n\nBake once (load + bake, n = {}, d = {}): **{:.3} s**, \
             file {}.\n",
            info.triangles,
            p.n,
            p.depth,
            info.bake_seconds,
            human_bytes(info.file_bytes)
        ));
        // What a source-mesh scene costs on top: hashing the source to check the cache.
        let src_scene = write_scene(
            tmp.path(),
            &format!("{label}-src-1.ron"),
            &grid_ron(&src, Some((p.n, p.depth)), &info, 1, (64, 48), None),
        );
        let cd = cache_dir();
        let cd_s = cd.to_str().expect("UTF-8 path");
        let src_run = lsrender(&src_scene, &["--cache-dir", cd_s], limit, tmp.path());
        r.line(
            "| m | instances | local init ms (parse+open+top level) | local init total ms | \
                local peak RSS | local heap after init | asset file | B/instance | \
                global init s (flatten+bake) | global init total s | global peak RSS | \
                global line space | init global/local | peak RSS global/local | global wall s |",
        );
        r.line("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        let mut global_stop: Option<(u32, String)> = None;
        let mut last_both: Option<(u32, f64, f64, f64, f64)> = None;
        let mut local_1000: Option<f64> = None;
        let mut last_global: Option<(u32, f64)> = None;
        for m in 1..=m_max {
            let inst = m * m * m;
            let scene = write_scene(
                tmp.path(),
                &format!("{label}-{m}.ron"),
                &grid_ron(&info.lsb, None, &info, m, (64, 48), None),
            );
            progress(format!("thesis: {label} m={m} local"));
            let local = lsrender(&scene, &[], limit, tmp.path());
            let (lcols, linit, lrss) = match &local {
                Outcome::Done { stats, .. } => {
                    let i = &stats["init_seconds"];
                    let mm = &stats["memory"];
                    assert_eq!(secs(&i["bake"]), 0.0, "a local run baked");
                    let init = secs(&i["parse"]) + secs(&i["open"]) + secs(&i["top_level"]);
                    let total = secs(&i["total"]);
                    if inst == 1000 {
                        local_1000 = Some(total);
                    }
                    (
                        format!(
                            "{:.2} | {:.2} | {} | {} | {} | {}",
                            init * 1e3,
                            total * 1e3,
                            bytes(&mm["peak_rss_bytes"]),
                            bytes(&mm["heap_bytes_after_init"]),
                            bytes(&mm["asset_file_bytes"]),
                            mm["bytes_per_instance"]
                        ),
                        total,
                        mm["peak_rss_bytes"].as_f64().unwrap_or(f64::NAN),
                    )
                }
                o => (format!("{} | | | | | ", o.describe()), f64::NAN, f64::NAN),
            };
            let global = if let Some((sm, why)) = &global_stop {
                Outcome::Skipped(format!("stopped at m = {sm} ({why})"))
            } else if let Some((pi, prss)) = last_global.filter(|&(pi, prss)| {
                bake::available_memory()
                    .is_some_and(|a| prss * inst as f64 / pi as f64 > 0.85 * a as f64)
            }) {
                Outcome::Skipped(format!(
                    "peak RSS predicted from the last run ({} × {inst}/{pi} instances) exceeds \
                     85% of the memory available",
                    human_bytes(prss as u64)
                ))
            } else {
                // Flattening and the bake's index list keep 40 B per triangle
                // before the baker's estimate is asked: do not let that
                // exhaust the machine.
                let flat = inst as f64 * info.triangles as f64 * 40.0;
                match avail {
                    Some(a) if flat > 0.6 * a as f64 => Outcome::Skipped(format!(
                        "flattening {} triangles needs up to {} before the bake, {} available",
                        inst as u64 * info.triangles as u64,
                        human_bytes(flat as u64),
                        human_bytes(a)
                    )),
                    _ => {
                        progress(format!("thesis: {label} m={m} global"));
                        lsrender(
                            &scene,
                            &[
                                "--accel",
                                "global",
                                "--global-n",
                                &p.n.to_string(),
                                "--global-depth",
                                &p.depth.to_string(),
                            ],
                            global_limit,
                            tmp.path(),
                        )
                    }
                }
            };
            let gcols = match &global {
                Outcome::Done { stats, wall } => {
                    let i = &stats["init_seconds"];
                    let mm = &stats["memory"];
                    let total = secs(&i["total"]);
                    let rss = mm["peak_rss_bytes"].as_f64().unwrap_or(f64::NAN);
                    last_both = Some((m, linit, total, lrss, rss));
                    last_global = Some((inst, rss));
                    format!(
                        "{:.3} | {:.3} | {} | {} | {:.1}× | {:.1}× | {wall:.1}",
                        secs(&i["global_bake"]),
                        total,
                        bytes(&mm["peak_rss_bytes"]),
                        bytes(&mm["global_bytes"]),
                        total / linit,
                        rss / lrss
                    )
                }
                o => {
                    if global_stop.is_none() {
                        global_stop = Some((m, o.describe()));
                    }
                    format!("{} | | | | | | ", o.describe())
                }
            };
            r.line(format!("| {m} | {inst} | {lcols} | {gcols} |"));
        }
        r.line("");
        match &global_stop {
            Some((m, why)) => r.line(format!(
                "**GLOBAL stops at m = {m} ({} instances): {why}.** Larger m were not tried.",
                m * m * m
            )),
            None => r.line(format!("GLOBAL ran for every m up to {m_max}.")),
        }
        if let Some((m, li, gi, lr, gr)) = last_both {
            r.line(format!(
                "\nAt the largest grid both ran (m = {m}, {} instances): LOCAL needs {:.3}% less \
                 initialisation time ({:.2} ms vs {:.3} s) and {:.1}% less peak RSS ({} vs {}).",
                m * m * m,
                (1.0 - li / gi) * 100.0,
                li * 1e3,
                gi,
                (1.0 - lr / gr) * 100.0,
                human_bytes(lr as u64),
                human_bytes(gr as u64)
            ));
        }
        if let Some(t) = local_1000 {
            r.line(format!(
                "\nLOCAL initialisation of the 1000-instance {label} grid: {:.2} ms in total.",
                t * 1e3
            ));
        }
        match &src_run {
            Outcome::Done { stats, .. } => {
                let i = &stats["init_seconds"];
                r.line(format!(
                    "\nWith the source mesh named instead of the `.lsb` (m = 1, `--cache-dir`), \
                     lsrender also hashes the source to validate the cache: {:.2} ms (bake {:.3} s, \
                     init total {:.2} ms), peak RSS {} (the source file is read whole to hash it).\n",
                    secs(&i["check_cache"]) * 1e3,
                    secs(&i["bake"]),
                    secs(&i["total"]) * 1e3,
                    bytes(&stats["memory"]["peak_rss_bytes"])
                ));
            }
            o => r.line(format!("\nSource-mesh scene (m = 1): {}\n", o.describe())),
        }
    }
    r.line(
        "_Thesis (2017), for reference, not measured here: memory down 97% and initialisation \
         time down 94% with local line spaces for 1000 bunnies/dragons; 8.61 s initialisation \
         for the 1000-instance bunny grid._",
    );
    r.finish();
}

// ---------------------------------------------------------------------------
// tradeoff: render time against image error for approximate shadows.

/// The approximations studied, as data: add a new `Shadow` variant here in
/// one line (e.g. `v.push(Shadow::Foo { .. });`); labels come from `Display`.
fn approximations(depth: u32, quick: bool) -> Vec<Shadow> {
    let nears: &[f32] = if quick {
        &[0.0, 1.0, 4.0]
    } else {
        &[0.0, 0.5, 1.0, 2.0, 4.0]
    };
    let mut v = Vec::new();
    for level in 0..depth {
        for &near in nears {
            v.push(Shadow::Shaft { level, near });
        }
    }
    for &near in nears {
        v.push(Shadow::Solid { near });
    }
    v
}

/// Renders once untimed, then `k` times; the best time (seconds) and the last frame.
fn best_of(k: usize, world: &World, scene: &Scene, shadow: Shadow) -> (f64, Frame) {
    render::render(world, &scene.camera, shadow).expect("rendering");
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..k {
        let t = Instant::now();
        let f = render::render(world, &scene.camera, shadow).expect("rendering");
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(f);
    }
    (best, last.expect("k >= 1"))
}

fn rgb(f: &Frame) -> Vec<[f32; 3]> {
    f.color.iter().map(|c| c.to_array()).collect()
}

struct Row {
    mode: &'static str,
    n: u32,
    d: u32,
    shadow: Shadow,
    ms: f64,
    speedup: f64,
    rmse: f64,
    flip: f64,
    wrong: f64,
    /// Shadow decisions that said "lit" where exact said "blocked".
    missed: usize,
    /// Relative gap between two timings of exact in this row's world.
    noise: f64,
}

/// The exact frame and each approximation's row, for one world. Exact is
/// timed before and after the approximations; their gap is the noise.
fn study_world(
    world: &World,
    scene: &Scene,
    mode: &'static str,
    (n, d): (u32, u32),
    approx: &[Shadow],
    reps: usize,
) -> (Frame, Vec<Row>) {
    let (w, h) = (scene.camera.width as usize, scene.camera.height as usize);
    let (t_first, exact) = best_of(reps, world, scene, Shadow::Exact);
    let ref_rgb = rgb(&exact);
    let mut rows = Vec::new();
    for &s in approx {
        let (t, f) = best_of(reps, world, scene, s);
        assert_eq!(
            f.hits, exact.hits,
            "approximate shadows changed primary hits"
        );
        assert_eq!(f.shadow_rays, exact.shadow_rays, "shadow ray count changed");
        let test = rgb(&f);
        let differ = f.diff(&exact).shadows;
        let missed = f
            .shadowed
            .iter()
            .zip(&exact.shadowed)
            .filter(|(a, b)| !**a && **b)
            .count();
        rows.push(Row {
            mode,
            n,
            d,
            shadow: s,
            ms: t * 1e3,
            speedup: 0.0,
            rmse: rmse(&ref_rgb, &test),
            flip: flip(&ref_rgb, &test, w, h, DEFAULT_PPD).mean,
            wrong: differ as f64 / exact.shadow_rays.max(1) as f64 * 100.0,
            missed,
            noise: 0.0,
        });
    }
    let (t_again, _) = best_of(reps, world, scene, Shadow::Exact);
    let t_exact = t_first.min(t_again);
    let noise = (t_first - t_again).abs() / t_exact;
    rows.insert(
        0,
        Row {
            mode,
            n,
            d,
            shadow: Shadow::Exact,
            ms: t_exact * 1e3,
            speedup: 1.0,
            rmse: 0.0,
            flip: 0.0,
            wrong: 0.0,
            missed: 0,
            noise,
        },
    );
    for r in &mut rows {
        r.speedup = t_exact * 1e3 / r.ms;
        r.noise = noise;
    }
    (exact, rows)
}

/// A copy of `scenes/default.ron` with every mesh baked at `n`, `d`, mesh
/// paths made absolute.
fn default_variant(n: u32, d: u32) -> String {
    let text = std::fs::read_to_string(repo("scenes/default.ron")).expect("default scene");
    let dir = repo("scenes");
    let mut out = String::new();
    for line in text.lines() {
        let mut l = line.to_string();
        if let Some(a) = l.find("(path: \"") {
            let start = a + "(path: \"".len();
            let end = start + l[start..].find('"').expect("closing quote");
            let abs = dir.join(&l[start..end]);
            l = format!("{}{}{}", &l[..start], abs.display(), &l[end..]);
            if let Some(b) = l.find(", n: ") {
                let e = b + l[b..].find(')').expect("closing paren");
                l = format!("{}, n: {n}, depth: {d}{}", &l[..b], &l[e..]);
            }
        }
        out += &l;
        out.push('\n');
    }
    out
}

fn sponza_ron(n: u32, d: u32, (w, h): (u32, u32)) -> String {
    format!(
        "Scene(
  camera: (eye: (-13, 2.2, -0.5), target: (6, 4.5, 0.8), fov: 60, width: {w}, height: {h}),
  background: (0.35, 0.45, 0.6),
  ambient: 0.08,
  lights: [
    Point(position: (1, 10, 0.5), intensity: 60),
    Directional(direction: (-0.35, -1, 0.25), color: (1, 0.95, 0.85), intensity: 0.9),
  ],
  materials: {{\"stone\": (color: (0.75, 0.7, 0.6))}},
  meshes: {{\"sponza\": (path: {}, n: {n}, depth: {d})}},
  instances: [(mesh: \"sponza\", material: \"stone\")],
)
",
        quoted(&data("sponza.obj"))
    )
}

/// Writes a scene's text for a mesh setting `(n, d)`.
type SceneMaker<'a> = Box<dyn Fn(u32, u32) -> String + 'a>;

fn tradeoff(quick: bool) {
    let mut r = Report::new("tradeoff", quick);
    let res = if quick { (160, 120) } else { (320, 240) };
    let reps = if quick { 3 } else { 5 };
    let nds = [(6u32, 3u32), (4, 3), (8, 2)];
    let tmp = tempfile::tempdir().expect("temp dir");
    r.line(format!(
        "Render time (one warm-up, then best of {reps}, {}×{}, {} threads) against image error of approximate shadows \
         (`Shadow::Shaft {{ level, near }}`, spelled `approx:L,near=X`, and `Shadow::Solid {{ near }}`, spelled `solid:near=X`), for LOCAL line spaces \
         (one per mesh, instanced) and one GLOBAL line space over the flattened scene \
         (`bake_global`), at equal n and d. Error against the same mode's exact image: RMSE \
         (linear RGB), mean LDR-FLIP (default {:.1} pixels per degree), and the share of shadow \
         decisions that differ from exact. Primary rays are exact in every row. Exact is timed \
         before and after the approximations of each world; \"noise\" is the gap between the \
         two (machine shared with other jobs: treat speed-ups inside it as no speed-up).\n",
        res.0,
        res.1,
        rayon::current_num_threads(),
        DEFAULT_PPD
    ));
    let bunny_src = data("stanford-bunny.obj");
    let bunny = prepare(&bunny_src, Params::default());
    let scenes: Vec<(&str, &str, SceneMaker)> = vec![
        (
            "bunny-grid",
            "3×3×3 bunnies on a floor (floor: scenes/meshes/plane.obj, same n, d), directional light",
            Box::new(|n, d| grid_ron(&bunny_src, Some((n, d)), &bunny, 3, res, Some((n, d)))),
        ),
        (
            "sponza",
            "Sponza, camera inside the atrium, a point light and a directional light",
            Box::new(|n, d| sponza_ron(n, d, res)),
        ),
        (
            "default",
            "scenes/default.ron at frame 0, every mesh re-baked at n, d",
            Box::new(default_variant),
        ),
    ];
    for (name, what, make) in &scenes {
        let mut rows: Vec<Row> = Vec::new();
        let mut notes = Vec::new();
        for &(n, d) in &nds {
            let path = write_scene(tmp.path(), &format!("{name}-n{n}d{d}.ron"), &make(n, d));
            let mut scene = load(&path);
            for a in &scene.assets {
                let h = a.asset.header();
                assert_eq!((h.n, h.depth), (n, d), "scene variant not rewritten");
            }
            scene.camera.width = res.0;
            scene.camera.height = res.1;
            let approx = approximations(d, quick);
            progress(format!(
                "tradeoff: {name} n{n} d{d} local ({} approximations)",
                approx.len()
            ));
            let mut world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None)
                .expect("placing the instances");
            let solid_s = world.prepare(Shadow::Solid { near: 0.0 });
            notes.push(format!(
                "LOCAL n {n}, d {d}: solid root shafts of every asset built in {:.1} ms ({}; init, not render time).",
                solid_s * 1e3,
                human_bytes(world.solid_bytes() as u64)
            ));
            let (local_exact, lr) = study_world(&world, &scene, "local", (n, d), &approx, reps);
            rows.extend(lr);
            progress(format!("tradeoff: {name} n{n} d{d} global bake"));
            let g = match bake_global(&scene, 0.0, Params { n, depth: d }, &mut |_| {}) {
                Ok(g) => g,
                Err(e) => {
                    notes.push(format!("GLOBAL n {n}, d {d}: not baked: {e:#}"));
                    continue;
                }
            };
            let tris = g.first.last().copied().unwrap_or(0);
            notes.push(format!(
                "GLOBAL n {n}, d {d}: {tris} triangles flattened and baked in {:.2} s ({}).",
                g.seconds,
                human_bytes(g.baked.bytes())
            ));
            let mut gworld = World::new(&scene, Mode::Global, TlasKind::Bvh, 0.0, Some(g))
                .expect("placing the instances");
            let solid_s = gworld.prepare(Shadow::Solid { near: 0.0 });
            notes.push(format!(
                "GLOBAL n {n}, d {d}: solid root shafts built in {:.1} ms.",
                solid_s * 1e3
            ));
            progress(format!("tradeoff: {name} n{n} d{d} global"));
            let (global_exact, gr) = study_world(&gworld, &scene, "global", (n, d), &approx, reps);
            let diff = local_exact.diff(&global_exact);
            let (hits, shadows) = (diff.hits, diff.shadows);
            let maxdiff = local_exact
                .color
                .iter()
                .zip(&global_exact.color)
                .map(|(a, b)| (*a - *b).abs().max_element())
                .fold(0.0f32, f32::max);
            notes.push(format!(
                "n {n}, d {d}: exact LOCAL vs exact GLOBAL: {hits} pixels with another primary hit, \
                 {shadows} shadow decisions differ, largest colour difference {maxdiff:.2e}."
            ));
            rows.extend(gr);
        }
        r.line(format!("## {name}: {what}\n"));
        r.line("| mode | n | d | shadows | render ms | speed-up vs exact | RMSE | mean FLIP | wrong shadow % |");
        r.line("|---|---|---|---|---|---|---|---|---|");
        for x in &rows {
            let sp = if x.shadow == Shadow::Exact {
                format!("1.00× (noise {:.0}%)", x.noise * 100.0)
            } else {
                format!("{:.2}×", x.speedup)
            };
            r.line(format!(
                "| {} | {} | {} | {} | {:.2} | {sp} | {:.5} | {:.5} | {:.3} |",
                x.mode, x.n, x.d, x.shadow, x.ms, x.rmse, x.flip, x.wrong
            ));
        }
        r.line("");
        for s in &notes {
            r.line(format!("- {s}"));
        }
        let missed: usize = rows.iter().map(|x| x.missed).sum();
        r.line(format!(
            "- Shadow decisions an approximation answered \"lit\" where exact said \"blocked\": {missed} (all rows)."
        ));
        // The verdict, per mode: never hide a loss.
        for mode in ["local", "global"] {
            let good: Vec<&Row> = rows
                .iter()
                .filter(|x| x.mode == mode && x.shadow != Shadow::Exact && x.flip <= 0.01)
                .collect();
            let best = good.iter().max_by(|a, b| a.speedup.total_cmp(&b.speedup));
            let faster = good.iter().filter(|x| x.speedup > 1.0).count();
            let line = match best {
                Some(b) if b.speedup > 1.0 + b.noise.max(0.05) => format!(
                    "**{mode}: yes**: {} at n {}, d {} is {:.2}× as fast as exact at mean FLIP {:.5} \
                     (timing noise of exact there: {:.0}%; {faster} of {} approximations with \
                     mean FLIP <= 0.01 measured faster than exact)",
                    b.shadow,
                    b.n,
                    b.d,
                    b.speedup,
                    b.flip,
                    b.noise * 100.0,
                    good.len()
                ),
                Some(b) if b.speedup > 1.0 => format!(
                    "**{mode}: not clearly**: the best, {} at n {}, d {}, is {:.2}× as fast as \
                     exact at mean FLIP {:.5}, inside the timing noise (the larger of 5% and the gap \
                     between two timings of exact, {:.0}%)",
                    b.shadow,
                    b.n,
                    b.d,
                    b.speedup,
                    b.flip,
                    b.noise * 100.0
                ),
                Some(b) => format!(
                    "**{mode}: no** approximation with mean FLIP <= 0.01 is faster than exact; \
                     the best of the {} with small error is {} at n {}, d {}: {:.2}× (slower)",
                    good.len(),
                    b.shadow,
                    b.n,
                    b.d,
                    b.speedup
                ),
                None => format!("**{mode}: no** approximation reaches mean FLIP <= 0.01"),
            };
            r.line(format!(
                "- Faster than exact at small error (mean FLIP <= 0.01)? {line}."
            ));
        }
        // Local vs global at equal n, d and approximation.
        r.line(format!(
            "\n### {name}: LOCAL vs GLOBAL at equal n, d (thesis: local gives visibly better approximate shadows)\n"
        ));
        r.line("| n | d | shadows | FLIP local | FLIP global | wrong % local | wrong % global | ms local | ms global | better |");
        r.line("|---|---|---|---|---|---|---|---|---|---|");
        let (mut wins, mut losses, mut ties) = (0, 0, 0);
        for l in rows.iter().filter(|x| x.mode == "local") {
            let Some(g) = rows
                .iter()
                .find(|x| x.mode == "global" && x.n == l.n && x.d == l.d && x.shadow == l.shadow)
            else {
                continue;
            };
            let better = if l.shadow == Shadow::Exact {
                "–"
            } else if (l.flip - g.flip).abs() <= 1e-4 {
                ties += 1;
                "tie (≤1e-4)"
            } else if l.flip < g.flip {
                wins += 1;
                "local"
            } else {
                losses += 1;
                "global"
            };
            r.line(format!(
                "| {} | {} | {} | {:.5} | {:.5} | {:.3} | {:.3} | {:.2} | {:.2} | {better} |",
                l.n, l.d, l.shadow, l.flip, g.flip, l.wrong, g.wrong, l.ms, g.ms
            ));
        }
        let global_exactish = rows
            .iter()
            .filter(|x| x.mode == "global" && x.shadow != Shadow::Exact && x.wrong == 0.0)
            .count();
        r.line(format!(
            "\nLocal has the lower mean FLIP in {wins}, global in {losses}, tied in {ties} of {} pairs. \
             `near` counts node sizes of level L of each line space: a LOCAL level-0 node is one \
             instance's box, a GLOBAL one the whole scene, so equal (L, near) are not equal \
             distances; {global_exactish} GLOBAL approximations here changed no shadow decision \
             at all.\n",
            wins + losses + ties
        ));
        // The plot: one series per (mode, n, d), exact as the zero-error point.
        let colors = [
            [31, 119, 180],
            [44, 160, 44],
            [23, 190, 207],
            [214, 39, 40],
            [255, 127, 14],
            [148, 103, 189],
        ];
        let mut series = Vec::new();
        for (mi, mode) in ["local", "global"].iter().enumerate() {
            for (ni, &(n, d)) in nds.iter().enumerate() {
                let mut pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|x| x.mode == *mode && x.n == n && x.d == d)
                    .map(|x| (x.ms, x.flip))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                series.push(Series {
                    label: format!("{mode} n{n} d{d}"),
                    points: pts,
                    color: colors[mi * 3 + ni],
                });
            }
        }
        let png = out_dir().join(format!("tradeoff-{name}.png"));
        scatter_png(
            &png,
            &format!("{name}: render time vs mean FLIP ({}x{})", res.0, res.1),
            "render time (ms)",
            "mean FLIP vs exact",
            &series,
        )
        .expect("writing the plot");
        r.line(format!("Plot: `out/study/tradeoff-{name}.png`.\n"));
    }
    r.finish();
}

// ---------------------------------------------------------------------------
// scaling: top-level cost against the number of instances.

fn scaling(quick: bool) {
    let mut r = Report::new("scaling", quick);
    let (w, h) = if quick { (160, 120) } else { (320, 240) };
    let ms_list = [1u32, 2, 4, 6, 8, 10];
    let tmp = tempfile::tempdir().expect("temp dir");
    let info = prepare(&data("stanford-bunny.obj"), Params::default());
    r.line(format!(
        "m×m×m bunny grids (n 6, d 3; spacing 1.5 × extent), camera framing the whole grid, \
         {w}×{h}, one directional light (exact shadows), one warm-up then best of 5 renders on {} threads. \
         BVH: the binned-SAH top level; list: every instance box tested and sorted (the thesis's \
         baseline). Time per ray counts primary and shadow rays.\n",
        rayon::current_num_threads()
    ));
    r.line("| m | instances | rays | BVH ms | BVH ns/ray | BVH per-ray ×m=1 | list ms | list ns/ray | list per-ray ×m=1 | list/BVH | images agree |");
    r.line("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut base: Option<(f64, f64)> = None;
    let mut last = None;
    for &m in &ms_list {
        progress(format!("scaling: m={m}"));
        let path = write_scene(
            tmp.path(),
            &format!("grid-{m}.ron"),
            &grid_ron(&info.lsb, None, &info, m, (w, h), None),
        );
        let scene = load(&path);
        let mut res = Vec::new();
        for kind in [TlasKind::Bvh, TlasKind::List] {
            let world =
                World::new(&scene, Mode::Local, kind, 0.0, None).expect("placing the instances");
            let (t, f) = best_of(5, &world, &scene, Shadow::Exact);
            let rays = f.primary_rays + f.shadow_rays;
            res.push((t, rays, f));
        }
        let agree = res[0].2.hits == res[1].2.hits && res[0].2.shadowed == res[1].2.shadowed;
        let rays = res[0].1;
        let bvh = res[0].0 / rays as f64 * 1e9;
        let list = res[1].0 / rays as f64 * 1e9;
        let (b0, l0) = *base.get_or_insert((bvh, list));
        r.line(format!(
            "| {m} | {} | {rays} | {:.2} | {bvh:.1} | {:.2}× | {:.2} | {list:.1} | {:.2}× | {:.2}× | {} |",
            m * m * m,
            res[0].0 * 1e3,
            bvh / b0,
            res[1].0 * 1e3,
            list / l0,
            res[1].0 / res[0].0,
            if agree { "yes" } else { "**no**" }
        ));
        last = Some((m, bvh / b0, list / l0));
    }
    if let Some((m, b, l)) = last {
        r.line(format!(
            "\nFrom 1 to {} instances ({}×), time per ray grows {b:.2}× with the BVH and {l:.2}× \
             with the list.",
            m * m * m,
            m * m * m
        ));
    }
    r.finish();
}

// ---------------------------------------------------------------------------
// dynamic: frame rate of animated scenes, update cost against frame time.

fn dynamic_ron(info: &MeshInfo, mesh: &Path) -> String {
    let s = 1.5 * info.extent.max_element();
    let mut inst = Vec::new();
    // 4 × 2 white bunnies spinning about x, a red one moving along x in front,
    // a blue one standing still beside.
    for i in 0..4 {
        for j in 0..2 {
            let t = DVec3::new(i as f64 * s, j as f64 * s, 0.0) - info.center;
            inst.push(format!(
                "    (mesh: \"m\", material: \"white\", transform: (translation: {}), animation: Velocity(axis: (1, 0, 0), degrees: 3)),",
                v3(t)
            ));
        }
    }
    let red = DVec3::new(0.0, 0.0, s) - info.center;
    inst.push(format!(
        "    (mesh: \"m\", material: \"red\", transform: (translation: {}), animation: Velocity(linear: ({}, 0, 0))),",
        v3(red),
        3.0 * s / 30.0
    ));
    let blue = DVec3::new(4.0 * s, 0.0, 0.0) - info.center;
    inst.push(format!(
        "    (mesh: \"m\", material: \"blue\", transform: (translation: {})),",
        v3(blue)
    ));
    let lo = DVec3::new(0.0, 0.0, 0.0) - info.extent * 0.5;
    let hi = DVec3::new(4.0 * s, s, s) + info.extent * 0.5;
    format!(
        "Scene(
  {}
  background: (0.02, 0.03, 0.05),
  frames: 30,
  lights: [Directional(direction: (-0.4, -1, -0.3), intensity: 1), Point(position: {}, intensity: {})],
  materials: {{\"white\": (color: (0.85, 0.85, 0.85)), \"red\": (color: (0.8, 0.15, 0.1)), \"blue\": (color: (0.15, 0.3, 0.85))}},
  meshes: {{\"m\": (path: {})}},
  instances: [
{}
  ],
)
",
        camera_ron(lo, hi, DVec3::new(0.2, 0.4, 1.0), 40.0, 640, 480),
        v3(DVec3::new(2.0 * s, 3.0 * s, 3.0 * s)),
        (3.0 * s) * (3.0 * s) * 2.0,
        quoted(mesh),
        inst.join("\n")
    )
}

/// Seconds spent updating and rendering every frame of `scene`, rays
/// traced and pixels reused, rendered as a [`render::Sequence`].
fn dynamic_run(scene: &Scene, reuse: bool) -> (f64, f64, u64, u64) {
    let mut world =
        World::new(scene, Mode::Local, TlasKind::Bvh, 0.0, None).expect("placing the instances");
    let mut seq = render::Sequence::new(reuse);
    let (mut update, mut rend, mut rays, mut reused) = (0.0, 0.0, 0u64, 0u64);
    for k in 0..scene.frames.max(1) {
        let t = Instant::now();
        if k > 0 {
            world.update(k as f64, None).expect("moving the instances");
        }
        update += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let f = seq
            .render(&world, &scene.camera, Shadow::Exact)
            .expect("rendering");
        rend += t.elapsed().as_secs_f64();
        rays += f.primary_rays + f.shadow_rays;
        reused += f.reused_pixels;
    }
    (update, rend, rays, reused)
}

/// Renders every frame of `scene` (update, then render) tracing every
/// pixel, then reusing what the frame before saw, and gives its row of the
/// dynamic table.
fn dynamic_row(label: &str, triangles: String, scene: &Scene) -> String {
    let frames = scene.frames.max(1);
    progress(format!("dynamic: {label}, {frames} frames"));
    // Two alternating runs of each; the faster of the two counts.
    let best = |a: (f64, f64, u64, u64), b: (f64, f64, u64, u64)| {
        if a.0 + a.1 <= b.0 + b.1 {
            a
        } else {
            b
        }
    };
    let runs: Vec<_> = [false, true, false, true]
        .into_iter()
        .map(|reuse| dynamic_run(scene, reuse))
        .collect();
    let (update, rend, rays, _) = best(runs[0], runs[2]);
    let (update_r, rend_r, _, reused) = best(runs[1], runs[3]);
    let (total, total_r) = (update + rend, update_r + rend_r);
    let share = update / total;
    let share_r = update_r / total_r;
    let pixels = u64::from(scene.camera.width * scene.camera.height) * u64::from(frames);
    format!(
        "| {label} | {triangles} | {} | {} | {frames} | **{:.2}** | **{:.2}** | {:.1}% | {:.1} / {:.1} | {:.4} | {:.3}% / {:.3}% | {} | {:.2} |",
        scene.instances.len(),
        scene.lights.len(),
        frames as f64 / total,
        frames as f64 / total_r,
        reused as f64 / pixels as f64 * 100.0,
        total / frames as f64 * 1e3,
        total_r / frames as f64 * 1e3,
        update / (frames - 1).max(1) as f64 * 1e3,
        share * 100.0,
        share_r * 100.0,
        if share_r.max(share) < 0.01 { "yes" } else { "**no**" },
        rays as f64 / rend / 1e6
    )
}

fn dynamic(quick: bool) {
    let mut r = Report::new("dynamic", quick);
    let tmp = tempfile::tempdir().expect("temp dir");
    r.line(format!(
        "Animated scenes at 640×480 on all cores ({} threads), LOCAL line spaces (n 6, d 3), \
         BVH top level, exact shadows. Per frame after the first: update = new transforms + \
         instance boxes + top-level refit (`World::update`), then the render. The bundled \
         `scenes/dynamic-*.ron`: a floor (6 × 6, filling most of the frame), five white \
         instances rotating about x, a red one translating along x, a blue one static, one \
         point light, 60 frames. The generated ones (no floor, 30 frames, two lights): 8 white \
         instances rotating about x (Velocity(axis: (1,0,0), degrees: 3)), one red translating \
         along x, one blue static. Each scene runs four times, alternating: every pixel traced \
         (`lsrender --no-reuse`), then reusing from the frame before every pixel whose camera \
         and shadow rays no moving instance's box can meet (`lsrender`'s default; the same \
         images, bit for bit); the faster run of each kind counts. Mrays/s: of the run that \
         traces every pixel.{}\n",
        rayon::current_num_threads(),
        if quick {
            " (`--quick` changes nothing here.)"
        } else {
            ""
        }
    ));
    r.line("| scene | triangles per instance | instances | lights | frames | FPS, every pixel traced | FPS, reuse | pixels reused | mean frame ms (traced / reuse) | mean update ms | update / frame (traced / reuse) | < 1%? | Mrays/s |");
    r.line("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for file in ["scenes/dynamic-bunnies.ron", "scenes/dynamic-dragons.ron"] {
        let scene = load(&repo(file));
        let triangles = scene
            .assets
            .iter()
            .map(|a| format!("{} {}", a.name, a.asset.header().triangle_count))
            .collect::<Vec<_>>()
            .join(" + ");
        r.line(dynamic_row(&format!("`{file}`"), triangles, &scene));
    }
    for (label, file) in [
        ("bunny", "stanford-bunny.obj"),
        ("dragon res2", "dragon_vrip_res2.ply.gz"),
    ] {
        let info = prepare(&data(file), Params::default());
        let path = write_scene(
            tmp.path(),
            &format!("dynamic-{}.ron", label.replace(' ', "-")),
            &dynamic_ron(&info, &info.lsb),
        );
        let scene = load(&path);
        r.line(dynamic_row(
            &format!("generated, {label}"),
            info.triangles.to_string(),
            &scene,
        ));
    }
    r.line(
        "\n_Thesis (2017), for reference, not measured here: 6.18 and 3.64 FPS on 4 cores for its \
         two dynamic scenes._",
    );
    r.finish();
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    // `cargo bench` passes `--bench`; any other flag is ignored too.
    let cmds: Vec<&str> = args
        .iter()
        .filter(|a| !a.starts_with("--"))
        .map(|s| s.as_str())
        .collect();
    let all = ["thesis", "tradeoff", "scaling", "dynamic"];
    let cmds: Vec<&str> = match cmds.as_slice() {
        [] => {
            eprintln!(
                "usage: cargo bench --bench study -- <thesis|tradeoff|scaling|dynamic|all> [--quick]"
            );
            std::process::exit(2);
        }
        ["all"] => all.to_vec(),
        c => c.to_vec(),
    };
    for c in cmds {
        match c {
            "thesis" => thesis(quick),
            "tradeoff" => tradeoff(quick),
            "scaling" => scaling(quick),
            "dynamic" => dynamic(quick),
            other => {
                eprintln!("unknown study {other:?}; expected one of {all:?} or all");
                std::process::exit(2);
            }
        }
    }
}
