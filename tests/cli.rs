//! The command-line tools, run as a user runs them.

mod common;

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use linespace::mesh::generate;

const LSBAKE: &str = env!("CARGO_BIN_EXE_lsbake");
const LSRENDER: &str = env!("CARGO_BIN_EXE_lsrender");
const KNOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/meshes/torus-knot.obj");

fn run(cmd: &str, args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(cmd)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
}

/// `cmd args` (no input) run to success, its standard output read as JSON.
fn json_of(cmd: &str, args: &[&str]) -> serde_json::Value {
    let o = run(cmd, args, "");
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The bundled meshes are exactly what the generator makes
/// (`LINESPACE_BLESS=1` rewrites them).
#[test]
fn bundled_meshes_are_generated() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/meshes");
    for (name, mesh) in [
        ("torus-knot.obj", generate::torus_knot(2, 3, 128, 12)),
        ("sphere.obj", generate::icosphere(3)),
        ("plane.obj", generate::plane(8)),
    ] {
        let path = format!("{dir}/{name}");
        let obj = generate::to_obj(&mesh);
        if std::env::var("LINESPACE_BLESS").is_ok_and(|v| v == "1") {
            std::fs::write(&path, &obj).unwrap();
        }
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            obj,
            "scenes/meshes/{name} is stale"
        );
    }
}

#[test]
fn bake_info_verify_and_rays() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("knot.lsb");
    let j = json_of(
        LSBAKE,
        &[
            KNOT,
            "-o",
            out.to_str().unwrap(),
            "-n",
            "5",
            "-d",
            "2",
            "--json",
        ],
    );
    assert_eq!(j["report"]["params"]["n"], 5);
    assert_eq!(j["report"]["kept_triangles"], 3072);
    let o = run(LSBAKE, &["info", out.to_str().unwrap()], "");
    assert!(
        o.status.success() && text(&o.stdout).contains("n, depth      5, 2"),
        "{}",
        text(&o.stdout)
    );
    let o = run(LSBAKE, &["verify", out.to_str().unwrap()], "");
    assert!(
        o.status.success() && text(&o.stdout).contains(": ok"),
        "{}{}",
        text(&o.stdout),
        text(&o.stderr)
    );

    // Rays: every accelerator prints the same answers.
    let rays: String = (0..50)
        .map(|i| {
            format!(
                "{} {} 6 0 0 -1\n# comment\n\n",
                (i as f32 - 25.0) * 0.1,
                (i % 7) as f32 * 0.2 - 0.6
            )
        })
        .collect();
    let answers: Vec<String> = ["linespace", "tree", "brute"]
        .iter()
        .map(|a| {
            let o = run(
                LSRENDER,
                &["rays", out.to_str().unwrap(), "--accel", a],
                &rays,
            );
            assert!(o.status.success(), "{}", text(&o.stderr));
            text(&o.stdout)
        })
        .collect();
    assert_eq!(answers[0], answers[2]);
    assert_eq!(answers[1], answers[2]);
    assert_eq!(answers[0].lines().count(), 50);
    let hits = answers[0].lines().filter(|l| *l != "miss").count();
    assert!(hits > 5 && hits < 50, "{}", answers[0]);
    let o = run(
        LSRENDER,
        &["rays", out.to_str().unwrap(), "--any-hit"],
        &rays,
    );
    let any: Vec<bool> = text(&o.stdout).lines().map(|l| l == "hit").collect();
    let closest: Vec<bool> = answers[0].lines().map(|l| l != "miss").collect();
    assert_eq!(any, closest);
    // The Vulkan backend answers an asset's queries the same way.
    for extra in [&[][..], &["--any-hit"][..]] {
        let mut args = vec!["rays", out.to_str().unwrap(), "--backend", "vulkan"];
        args.extend_from_slice(extra);
        let o = run(LSRENDER, &args, &rays);
        if o.status.code() == Some(3) && std::env::var("CI").as_deref() != Ok("true") {
            linespace::test_skipped(&format!("the Vulkan backend: {}", text(&o.stderr)));
            break;
        }
        assert!(o.status.success(), "{}", text(&o.stderr));
        let want = if extra.is_empty() {
            answers[0].clone()
        } else {
            any.iter()
                .map(|&h| if h { "hit\n" } else { "miss\n" })
                .collect()
        };
        assert_eq!(text(&o.stdout), want, "{extra:?}");
    }
}

/// `lsbake tune` bakes each candidate, times the same rays through each
/// (so they find the same hits), skips what cannot be baked with the reason,
/// ranks the rest and leaves no files behind.
#[test]
fn tune_ranks_candidates_on_the_same_rays() {
    let tmp = tempfile::tempdir().unwrap();
    // A root of 2³ leaves holds hundreds of triangles each: many times
    // slower than n 6, d 2 on every ray, whatever the machine's noise.
    let o = Command::new(LSBAKE)
        .args(["tune", KNOT, "-c", "2,1", "-c", "6,2", "-c", "16,5"])
        .args(["--rounds", "2", "-q", "--json"])
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &v["tuning"];
    assert_eq!(r["probe"]["together"], false, "{r}");
    let trials = r["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2, "{r}");
    let skipped = r["skipped"].as_array().unwrap();
    assert_eq!(skipped.len(), 1, "{r}");
    assert_eq!(skipped[0]["params"]["n"], 16);
    assert!(
        skipped[0]["reason"]
            .as_str()
            .unwrap()
            .contains("needs about"),
        "{r}"
    );
    let cameras = r["probe"]["camera_rays"].as_u64().unwrap();
    assert_eq!(cameras, 6 * 160 * 120);
    let shadow = r["probe"]["shadow_rays"].as_u64().unwrap();
    let (a, b) = (&trials[0], &trials[1]);
    assert_eq!(
        (a["params"]["n"].as_u64(), b["params"]["n"].as_u64()),
        (Some(6), Some(2)),
        "{r}"
    );
    let seconds = |t: &serde_json::Value| t["probe_seconds"].as_f64().unwrap();
    assert!(seconds(b) > 3.0 * seconds(a), "{r}");
    for k in ["camera_hits", "shadow_blocked"] {
        assert_eq!(a[k], b[k], "{k}");
    }
    let hits = a["camera_hits"].as_u64().unwrap();
    assert!(
        hits > 1000 && hits == shadow,
        "{hits} hits, {shadow} shadow rays"
    );
    let blocked = a["shadow_blocked"].as_u64().unwrap();
    assert!(
        blocked > 0 && blocked < shadow,
        "{blocked} of {shadow} blocked"
    );
    for t in trials {
        for k in ["camera_mrays", "shadow_mrays", "open_ms", "bake_seconds"] {
            let x = t[k].as_f64().unwrap();
            assert!(x > 0.0 && x.is_finite(), "{k} = {x}");
        }
        // Each rate and the total are of one candidate's passes.
        let f = |k: &str| t[k].as_f64().unwrap() * 1e6;
        let sum = cameras as f64 / f("camera_mrays") + shadow as f64 / f("shadow_mrays");
        assert!((sum / seconds(t) - 1.0).abs() < 1e-6, "{t}");
    }
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
    // Nothing to measure is an error: no candidate bakes, or no rays.
    let refused = |args: &[&str], needles: &[&str]| {
        let o = run(LSBAKE, args, "");
        let err = text(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        for n in needles {
            assert!(err.contains(n), "{args:?}: {err}");
        }
    };
    refused(
        &["tune", KNOT, "-c", "16,5", "-q"],
        &["no candidate could be baked: n,d 16,5: "],
    );
    let rays = tmp.path().join("rays.txt");
    let r = rays.to_str().unwrap();
    std::fs::write(&rays, "# nothing\n").unwrap();
    refused(
        &["tune", KNOT, "--rays", r, "-c", "4,2", "-q"],
        &["rays.txt: no rays"],
    );
    // The table names the fastest setting; a malformed candidate is refused.
    let o = run(
        LSBAKE,
        &["tune", KNOT, "-c", "4,2", "--rounds", "1", "-q"],
        "",
    );
    assert!(
        o.status.success()
            && text(&o.stdout).contains("fastest: lsbake")
            && text(&o.stdout).contains("-n 4 -d 2"),
        "{}",
        text(&o.stdout)
    );
    // Eight together: the same rays, so the same hits and blocked rays.
    let v = json_of(
        LSBAKE,
        &[
            "tune",
            KNOT,
            "-c",
            "6,2",
            "--rounds",
            "1",
            "-q",
            "--json",
            "--together",
        ],
    );
    let t = &v["tuning"];
    assert_eq!(t["probe"]["together"], true, "{t}");
    // Packets form where the walk runs x86-64-v3 (six views of the knot).
    let packed = t["probe"]["packed"].as_u64().unwrap();
    if t["probe"]["isa"] == "x86-64-v3" {
        assert!(packed > 6 * 160 * 120 / 2, "{t}");
    } else {
        assert_eq!(packed, 0, "{t}");
    }
    for k in ["camera_hits", "shadow_blocked"] {
        assert_eq!(t["trials"][0][k], a[k], "{k}");
    }
    // The user's own rays instead of six views; a bad one is named by line.
    std::fs::write(&rays, "# two rays\n0 0 5 0 0 -1\n3 0 0 -1 0 0 0 10\n").unwrap();
    let v = json_of(
        LSBAKE,
        &["tune", KNOT, "--rays", r, "-c", "4,2", "-q", "--json"],
    );
    assert_eq!(v["tuning"]["probe"]["camera_rays"], 2, "{v}");
    // Rays that all miss still rank, with a warning saying so.
    std::fs::write(&rays, "0 0 50 0 0 1\n0 30 0 1 0 0\n").unwrap();
    let o = run(LSBAKE, &["tune", KNOT, "--rays", r, "-c", "4,2", "-q"], "");
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("warning: none of the 2 camera rays from")
            && text(&o.stderr).contains("rays that miss"),
        "{}",
        text(&o.stderr)
    );
    std::fs::write(&rays, "0 0 5 0 0 -1\n\n0 0 5 0 0 0\n").unwrap();
    refused(
        &["tune", KNOT, "--rays", r, "-c", "4,2", "-q"],
        &["rays.txt:3: ray direction is zero"],
    );
    refused(&["tune", KNOT, "-c", "4;2"], &["expected N,D"]);
    // The same reason for every candidate is given once.
    let degenerate = tmp.path().join("flat.obj");
    std::fs::write(&degenerate, "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").unwrap();
    let o = run(LSBAKE, &["tune", degenerate.to_str().unwrap(), "-q"], "");
    let err = text(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("n,d 4,3 5,3 6,3 7,3 8,2 10,2 12,2: the mesh has no usable triangle")
            && err.matches("no usable triangle").count() == 1,
        "{err}"
    );
}

/// A scene whose source mesh has triangles with NaN coordinates renders
/// without them and says so when it bakes the mesh (not again when the bake
/// is reused).
#[test]
fn scenes_warn_of_non_finite_triangles_they_bake() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("nan.obj");
    std::fs::write(
        &mesh,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 2 3 4\n",
    )
    .unwrap();
    let scene = dir.path().join("nan.ron");
    std::fs::write(
        &scene,
        r#"Scene(camera: (eye: (0.3, 0.3, 3), target: (0.3, 0.3, 0), width: 8, height: 8),
    meshes: { "m": (path: "nan.obj", n: 2, depth: 1) }, instances: [(mesh: "m")])"#,
    )
    .unwrap();
    let args = [scene.to_str().unwrap(), "--no-output", "-q"];
    let o = run(LSRENDER, &args, "");
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains(
            "nan.obj: 2 of 3 triangles have a NaN or infinite coordinate and were left out"
        ),
        "{}",
        text(&o.stderr)
    );
    let o = run(LSRENDER, &args, "");
    assert!(
        o.status.success() && o.stderr.is_empty(),
        "{}",
        text(&o.stderr)
    );
}

/// A mistyped subcommand is called one (usage error, status 2), not a
/// mesh of an unsupported format or a positional argument clashing with a
/// subcommand.
#[test]
fn mistyped_subcommands_are_named() {
    for (tool, args, list) in [
        (LSBAKE, &["verfy"][..], "(info, verify, tune)"),
        (LSBAKE, &["infoo", "x.lsb"][..], "(info, verify, tune)"),
        (LSRENDER, &["rayz", "scene.ron"][..], "(rays)"),
    ] {
        let o = run(tool, args, "");
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let want = format!("`{}` is neither a subcommand {list} nor a file", args[0]);
        assert!(
            text(&o.stderr).contains(&want),
            "{args:?}: {}",
            text(&o.stderr)
        );
    }
}

#[test]
fn bad_input_gives_clear_errors_and_no_output_file() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let out = dir.path().join("bad.lsb");
    let o = run(
        LSBAKE,
        &[bad.to_str().unwrap(), "-o", out.to_str().unwrap()],
        "",
    );
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("bad.obj:4"), "{}", text(&o.stderr));
    assert!(!out.exists());
    // Parameters out of range are refused before any work.
    let o = run(LSBAKE, &[KNOT, "-o", out.to_str().unwrap(), "-n", "1"], "");
    assert!(
        !o.status.success() && text(&o.stderr).contains("n = 1"),
        "{}",
        text(&o.stderr)
    );
    let o = run(
        LSBAKE,
        &[KNOT, "-o", out.to_str().unwrap(), "-n", "16", "-d", "6"],
        "",
    );
    assert!(
        !o.status.success() && text(&o.stderr).contains("exceeds"),
        "{}",
        text(&o.stderr)
    );
    // A setting whose memory estimate exceeds the machine is refused up front.
    let o = run(
        LSBAKE,
        &[KNOT, "-o", out.to_str().unwrap(), "-n", "16", "-d", "5"],
        "",
    );
    let err = text(&o.stderr);
    assert!(
        !o.status.success() && err.contains("needs about") && err.contains("available"),
        "{err}"
    );
    assert!(!out.exists());
    // Only degenerate triangles.
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").unwrap();
    let o = run(
        LSBAKE,
        &[bad.to_str().unwrap(), "-o", out.to_str().unwrap()],
        "",
    );
    assert!(
        !o.status.success() && text(&o.stderr).contains("no usable triangle"),
        "{}",
        text(&o.stderr)
    );
    // A file that is not an asset, and a truncated one.
    let o = run(LSBAKE, &["info", KNOT], "");
    assert!(
        !o.status.success() && text(&o.stderr).contains("not a linespace asset"),
        "{}",
        text(&o.stderr)
    );
    let good = dir.path().join("good.lsb");
    assert!(run(LSBAKE, &[KNOT, "-o", good.to_str().unwrap(), "-q"], "")
        .status
        .success());
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&out, &bytes[..bytes.len() / 2]).unwrap();
    let o = run(LSBAKE, &["verify", out.to_str().unwrap()], "");
    assert!(
        !o.status.success() && text(&o.stderr).contains("truncated"),
        "{}",
        text(&o.stderr)
    );
    // Malformed and invalid rays name their line.
    let o = run(
        LSRENDER,
        &["rays", good.to_str().unwrap()],
        "0 0 5 0 0 -1\n0 0 5 0 0\n",
    );
    assert!(
        !o.status.success() && text(&o.stderr).contains("stdin:2"),
        "{}",
        text(&o.stderr)
    );
    let o = run(
        LSRENDER,
        &["rays", good.to_str().unwrap()],
        "0 0 5 0 0 -1\n\n0 0 5 0 0 0\n",
    );
    assert!(
        !o.status.success() && text(&o.stderr).contains("stdin:3: ray direction is zero"),
        "{}",
        text(&o.stderr)
    );
    let o = run(
        LSRENDER,
        &["rays", good.to_str().unwrap()],
        "nan 0 5 0 0 -1\n",
    );
    assert!(
        !o.status.success()
            && text(&o.stderr).contains("stdin:1: ray origin or direction is not finite"),
        "{}",
        text(&o.stderr)
    );
    assert!(Path::new(&good).exists());
}

/// `lsrender rays SCENE.ron`: world rays against every instance; local and
/// brute force print the same answers, the global baseline nearly the same.
#[test]
fn scene_rays_agree_across_accels() {
    let dir = tempfile::tempdir().unwrap();
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron");
    let cache = dir.path().to_str().unwrap();
    let mut rng = common::Rng(7);
    let mut rays = String::new();
    for _ in 0..400 {
        // From around the camera towards the objects, and some from inside.
        let (x, y) = (rng.range(-6.0, 6.0), rng.range(-1.0, 3.0));
        rays += &format!("{} {} 13 {} {} -13\n", x * 0.3, 5.5, x, y - 5.5);
        let o = [
            rng.range(-4.0, 4.0),
            rng.range(-1.2, 2.0),
            rng.range(-3.0, 4.0),
        ];
        let d = [
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        ];
        rays += &format!("{} {} {} {} {} {}\n", o[0], o[1], o[2], d[0], d[1], d[2]);
    }
    rays += "0 5 13 0 0 0\n";
    let answer = |accel: &str, any: bool| {
        let mut args = vec!["rays", scene, "--accel", accel, "--cache-dir", cache];
        if any {
            args.push("--any-hit");
        }
        let o = run(LSRENDER, &args, &rays);
        let err = text(&o.stderr);
        assert!(!o.status.success(), "the zero direction must be refused");
        assert!(err.contains("stdin:801: ray direction is zero"), "{err}");
        text(&o.stdout)
    };
    let brute = answer("brute", false);
    let lines: Vec<&str> = brute.lines().collect();
    assert_eq!(lines.len(), 800);
    let hits = lines.iter().filter(|l| **l != "miss").count();
    assert!(hits > 300 && hits < 790, "{hits} hits");
    for l in lines.iter().filter(|l| **l != "miss") {
        assert_eq!(l.split(' ').count(), 5, "t instance prim u v: {l}");
    }
    assert_eq!(answer("local", false), brute);
    let global = answer("global", false);
    let same = |l: &str| l.split(' ').skip(1).take(2).collect::<Vec<_>>().join(" ");
    let differ = global
        .lines()
        .zip(brute.lines())
        .filter(|(g, b)| same(g) != same(b))
        .count();
    assert!(
        differ <= 2,
        "global differs from brute on {differ} of 800 rays"
    );
    let any_brute = answer("brute", true);
    assert_eq!(answer("local", true), any_brute);
    let blocked = any_brute.lines().filter(|l| *l == "hit").count();
    assert_eq!(blocked, hits);
    // The Vulkan backend prints the same answers.
    let gpu = |any: bool| {
        let mut args = vec!["rays", scene, "--backend", "vulkan", "--cache-dir", cache];
        if any {
            args.push("--any-hit");
        }
        let o = run(LSRENDER, &args, &rays);
        let err = text(&o.stderr);
        if o.status.code() == Some(3) && std::env::var("CI").as_deref() != Ok("true") {
            linespace::test_skipped(&format!("the Vulkan backend: {err}"));
            return None;
        }
        assert!(err.contains("stdin:801: ray direction is zero"), "{err}");
        Some(text(&o.stdout))
    };
    if let Some(g) = gpu(false) {
        assert_eq!(g, brute);
        assert_eq!(gpu(true).unwrap(), any_brute);
    }
}

/// Options that would change nothing are refused, not ignored: a scene's
/// for an asset, the top level's without `--accel local`, the global line
/// space's without `--accel global`; where they apply they are taken.
#[test]
fn options_that_do_not_apply_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let asset = dir.path().join("knot.lsb");
    let asset = asset.to_str().unwrap();
    assert!(run(LSBAKE, &[KNOT, "-o", asset, "-q"], "").status.success());
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron");
    let cache = dir.path().to_str().unwrap();
    let ray = "0 0.5 9 0 0 -1\n";
    // The target's words, then the options (a scene's bakes go to `cache`).
    let line = |target: &[&str], options: &str| -> Vec<String> {
        let cache = match target.contains(&scene) {
            true => vec!["--cache-dir", cache],
            false => vec![],
        };
        (target.iter().chain(&cache).map(|w| w.to_string()))
            .chain(options.split_whitespace().map(String::from))
            .collect()
    };
    let answer = |args: &[String]| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        run(LSRENDER, &args, ray)
    };
    for (target, options, error) in [
        (
            &["rays", asset][..],
            "--tlas list",
            "--tlas applies to scenes; ",
        ),
        (
            &["rays", asset],
            "--cache-dir .",
            "--cache-dir applies to scenes; ",
        ),
        (
            &["rays", asset],
            "--global-n 4",
            "--global-n applies to scenes; ",
        ),
        (
            &["rays", scene],
            "--global-depth 2",
            "--global-depth applies to --accel global only",
        ),
        (
            &["rays", scene],
            "--accel brute --tlas list",
            "--tlas applies to --accel local only",
        ),
        (
            &[scene],
            "--no-output --global-n 4",
            "--global-n applies to --accel global only",
        ),
    ] {
        let args = line(target, options);
        let o = answer(&args);
        assert!(!o.status.success(), "{args:?} must be refused");
        assert!(
            text(&o.stderr).contains(error),
            "{args:?}: {}",
            text(&o.stderr)
        );
        assert!(
            o.stdout.is_empty(),
            "{args:?} answered: {}",
            text(&o.stdout)
        );
    }
    for options in ["--tlas list", "--accel global --global-n 4"] {
        let args = line(&["rays", scene], options);
        let o = answer(&args);
        assert!(o.status.success(), "{args:?}: {}", text(&o.stderr));
        assert_eq!(text(&o.stdout).lines().count(), 1, "{args:?}");
    }
}

/// `--backend vulkan` without a usable device fails with exit status 3;
/// `--backend auto` says so and renders on the CPU.
#[test]
fn backend_without_a_device() {
    let dir = tempfile::tempdir().unwrap();
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron");
    let cache = dir.path().to_str().unwrap();
    let out = dir.path().join("a.png");
    let args = |backend: &'static str| {
        vec![
            scene.to_string(),
            "--backend".into(),
            backend.into(),
            "--width".into(),
            "32".into(),
            "--height".into(),
            "24".into(),
            "--cache-dir".into(),
            cache.into(),
            "-o".into(),
            out.to_str().unwrap().into(),
        ]
    };
    let o = Command::new(LSRENDER)
        .args(args("vulkan"))
        .env("LINESPACE_VK_DEVICE", "no such device")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("--backend vulkan:"),
        "{}",
        text(&o.stderr)
    );
    assert!(!out.exists(), "no image without a device");
    let o = Command::new(LSRENDER)
        .args(args("auto"))
        .env("LINESPACE_VK_DEVICE", "no such device")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("using the CPU"),
        "{}",
        text(&o.stderr)
    );
    assert!(out.exists());
    // `auto` with the devices this machine has: a GPU, or the CPU (a CPU
    // Vulkan driver such as lavapipe does not count).
    let stats = dir.path().join("s.json");
    let mut a = args("auto");
    a.extend(["--stats-json".into(), stats.to_str().unwrap().into()]);
    let o = Command::new(LSRENDER).args(a).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    match j["backend"].as_str() {
        Some("vulkan") => assert_ne!(j["gpu"]["device_type"], "cpu"),
        Some("cpu") => assert!(j["gpu"].is_null()),
        other => panic!("backend {other:?}"),
    }
}

/// `--backend vulkan --stats-json`: the GPU's device, times and memory, per
/// asset the uploaded file byte for byte.
#[test]
fn vulkan_stats_report_the_device_and_its_memory() {
    let dir = tempfile::tempdir().unwrap();
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron");
    let stats = dir.path().join("s.json");
    let o = run(
        LSRENDER,
        &[
            scene,
            "--backend",
            "vulkan",
            "--width",
            "32",
            "--height",
            "24",
            "--no-output",
            "-q",
            "--cache-dir",
            dir.path().to_str().unwrap(),
            "--stats-json",
            stats.to_str().unwrap(),
        ],
        "",
    );
    if o.status.code() == Some(3) && std::env::var("CI").as_deref() != Ok("true") {
        linespace::test_skipped(&format!("the Vulkan backend: {}", text(&o.stderr)));
        return;
    }
    assert!(o.status.success(), "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(j["backend"], "vulkan");
    let g = &j["gpu"];
    assert!(g["device"].as_str().is_some_and(|d| !d.is_empty()));
    assert!(g["denormals_preserved"].is_boolean(), "{g}");
    assert!(j["frames"][0]["gpu_seconds"]
        .as_f64()
        .is_some_and(|s| s > 0.0));
    let mut sum = 0;
    for a in j["assets"].as_array().unwrap() {
        assert_eq!(a["gpu_bytes"], a["file_bytes"], "{a}");
        sum += a["gpu_bytes"].as_u64().unwrap();
    }
    let m = &g["memory"];
    assert!(m["asset_bytes"].as_u64().unwrap() > sum);
    assert!(m["image_bytes"].as_u64().unwrap() >= 32 * 24 * 16);
    assert!(m["allocated_bytes"].as_u64().unwrap() >= m["asset_bytes"].as_u64().unwrap());
}

/// `lsrender --frames`: frames after the first reuse what nothing moving can
/// reach (all of a static scene), `--no-reuse` traces every pixel, and the
/// images are the same bytes.
#[test]
fn frames_reuse_pixels_unless_told_not_to() {
    let dir = tempfile::tempdir().unwrap();
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron");
    let cache = dir.path().to_str().unwrap().to_string();
    let render = |name: &str, extra: &[&str]| {
        let stats = dir.path().join(format!("{name}.json"));
        let out = dir.path().join(format!("{name}.png"));
        let mut args: Vec<String> = [scene, "--frames", "3", "--width", "32", "--height", "24"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        args.extend(["--cache-dir".into(), cache.clone(), "-q".into()]);
        args.extend(["-o".into(), out.to_str().unwrap().into()]);
        args.extend(["--stats-json".into(), stats.to_str().unwrap().into()]);
        args.extend(extra.iter().map(|s| s.to_string()));
        let o = Command::new(LSRENDER).args(&args).output().unwrap();
        assert!(o.status.success(), "{}", text(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
        let reused: Vec<u64> = (j["frames"].as_array().unwrap().iter())
            .map(|f| f["reused_pixels"].as_u64().unwrap())
            .collect();
        let images: Vec<Vec<u8>> = (0..3)
            .map(|k| std::fs::read(dir.path().join(format!("{name}-{k:04}.png"))).unwrap())
            .collect();
        (j["reuse"].as_bool().unwrap(), reused, images)
    };
    let (on, reused, images) = render("reuse", &[]);
    assert!(on);
    assert_eq!(reused, [0, 32 * 24, 32 * 24], "a static scene: all reused");
    let (off, traced, fresh) = render("fresh", &["--no-reuse"]);
    assert!(!off);
    assert_eq!(traced, [0, 0, 0]);
    assert_eq!(images, fresh);
}

/// Outputs are prepared before the work: a bake never replaces its own
/// mesh, and a destination that cannot be written fails at once, naming
/// what is in the way.
#[test]
fn outputs_are_checked_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("knot.obj");
    std::fs::copy(KNOT, &mesh).unwrap();
    let before = std::fs::read(&mesh).unwrap();
    let m = mesh.to_str().unwrap();
    let o = run(LSBAKE, &[m, "-o", m, "-q"], "");
    assert!(
        !o.status.success() && text(&o.stderr).contains("is the mesh itself"),
        "{}",
        text(&o.stderr)
    );
    assert_eq!(std::fs::read(&mesh).unwrap(), before);
    let file = dir.path().join("afile");
    std::fs::write(&file, b"").unwrap();
    let under = file.join("x.lsb");
    let o = run(LSBAKE, &[m, "-o", under.to_str().unwrap(), "-q"], "");
    assert!(
        !o.status.success() && text(&o.stderr).contains("is a file, not a folder"),
        "{}",
        text(&o.stderr)
    );
    // Missing folders are made.
    let deep = dir.path().join("new/sub/k.lsb");
    let o = run(
        LSBAKE,
        &[m, "-o", deep.to_str().unwrap(), "-q", "-n", "3", "-d", "1"],
        "",
    );
    assert!(o.status.success() && deep.is_file(), "{}", text(&o.stderr));
    assert!(text(&o.stderr).is_empty(), "{}", text(&o.stderr));
    // Another extension is written, with a warning.
    let odd = dir.path().join("k.bin");
    let o = run(
        LSBAKE,
        &[m, "-o", odd.to_str().unwrap(), "-q", "-n", "3", "-d", "1"],
        "",
    );
    assert!(o.status.success() && odd.is_file());
    assert!(
        text(&o.stderr).contains("does not end in .lsb"),
        "{}",
        text(&o.stderr)
    );
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron");
    let cache = dir.path().to_str().unwrap();
    for (flag, path) in [
        ("-o", file.join("x.png")),
        ("--stats-json", file.join("s.json")),
    ] {
        let o = run(
            LSRENDER,
            &[
                scene,
                "--width",
                "16",
                "--height",
                "12",
                "-q",
                "--cache-dir",
                cache,
                flag,
                path.to_str().unwrap(),
            ],
            "",
        );
        assert!(
            !o.status.success() && text(&o.stderr).contains("is a file, not a folder"),
            "{flag}: {}",
            text(&o.stderr)
        );
    }
    // A resolution whose images exceed the memory available is refused.
    // Lights only add to it: with none, lsrender needs at least this.
    let need = linespace::render::frame_memory(32768, 32768, 0, false, false);
    if linespace::bake::available_memory().is_some_and(|m| m < need) {
        let o = run(
            LSRENDER,
            &[
                scene,
                "--width",
                "32768",
                "--height",
                "32768",
                "--no-output",
                "--cache-dir",
                cache,
            ],
            "",
        );
        assert!(
            !o.status.success() && text(&o.stderr).contains("lower the resolution"),
            "{}",
            text(&o.stderr)
        );
    }
}

/// `--stats-json` never replaces what the render reads (the scene, a source
/// mesh, a baked asset) or the images it writes, and a frame whose path is
/// a folder fails before any frame is written.
#[test]
fn stats_never_replace_inputs_and_frame_paths_are_checked_first() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
    let scene = dir.path().join("default.ron");
    std::fs::copy(format!("{scenes}/default.ron"), &scene).unwrap();
    let meshes = dir.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    for e in std::fs::read_dir(format!("{scenes}/meshes")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), meshes.join(e.file_name())).unwrap();
    }
    let files = |p: &Path| -> Vec<Vec<u8>> {
        let mut v: Vec<_> = std::fs::read_dir(p)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v.iter()
            .filter(|p| p.is_file())
            .map(|p| std::fs::read(p).unwrap())
            .collect()
    };
    let s = scene.to_str().unwrap();
    let render = |extra: &[&str]| {
        let mut args = vec![s, "--width", "16", "--height", "12", "-q"];
        args.extend_from_slice(extra);
        run(LSRENDER, &args, "")
    };
    // Bakes the meshes once, beside them.
    assert!(render(&["--no-output"]).status.success());
    let (scene_before, meshes_before) = (std::fs::read(&scene).unwrap(), files(&meshes));
    let lsb = std::fs::read_dir(&meshes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "lsb"))
        .expect("a bake beside its mesh");
    let img = dir.path().join("out/a.png");
    let frame1 = dir.path().join("out/a-0001.png");
    for (stats, extra, what) in [
        (scene.clone(), vec![], "which this render reads"),
        (meshes.join("sphere.obj"), vec![], "which this render reads"),
        (lsb, vec![], "which this render reads"),
        (
            img.clone(),
            vec!["-o", img.to_str().unwrap()],
            "which this render writes",
        ),
        (
            frame1.clone(),
            vec!["-o", img.to_str().unwrap(), "--frames", "2"],
            "which this render writes",
        ),
    ] {
        let mut args = extra.clone();
        args.extend_from_slice(&["--stats-json", stats.to_str().unwrap()]);
        let o = render(&args);
        assert!(
            !o.status.success() && text(&o.stderr).contains(what),
            "{}: {}",
            stats.display(),
            text(&o.stderr)
        );
    }
    assert_eq!(std::fs::read(&scene).unwrap(), scene_before);
    assert_eq!(files(&meshes), meshes_before);
    assert!(!img.exists() && !frame1.exists());
    std::fs::create_dir_all(&frame1).unwrap();
    let o = render(&["-o", img.to_str().unwrap(), "--frames", "3"]);
    assert!(
        !o.status.success() && text(&o.stderr).contains("a-0001.png: is a folder"),
        "{}",
        text(&o.stderr)
    );
    assert!(
        !dir.path().join("out/a-0000.png").exists(),
        "no frame before the failure"
    );
}

/// An animation whose transform turns singular at frame 2 fails before any
/// frame is written.
#[test]
fn a_failing_frame_leaves_no_frames_behind() {
    let dir = tempfile::tempdir().unwrap();
    let sphere = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/meshes/sphere.obj");
    let scene = dir.path().join("kz.ron");
    std::fs::write(
        &scene,
        format!(
            r#"(camera: (eye: (0, 0, 5), target: (0, 0, 0), width: 16, height: 12),
    lights: [Point(position: (2, 3, 4))], frames: 4,
    materials: {{ "m": (color: (1, 1, 1)) }},
    meshes: {{ "s": (path: "{sphere}", n: 3, depth: 1) }},
    instances: [(mesh: "s", material: "m", animation: Keyframes([
        (frame: 0, scale: 1), (frame: 4, scale: -1)]))])"#
        ),
    )
    .unwrap();
    let out = dir.path().join("frames/a.png");
    let o = run(
        LSRENDER,
        &[
            scene.to_str().unwrap(),
            "-q",
            "-o",
            out.to_str().unwrap(),
            "--cache-dir",
            dir.path().to_str().unwrap(),
        ],
        "",
    );
    assert!(
        !o.status.success() && text(&o.stderr).contains("at frame 2: transform is singular"),
        "{}",
        text(&o.stderr)
    );
    // The folder was made when the output was checked; no frame is in it.
    let left: Vec<_> = std::fs::read_dir(out.parent().unwrap()).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}

/// `lsrender rays` answers each ray as it arrives (a coprocess need not
/// close its input to get answers), and refuses options that do not apply.
#[test]
fn rays_answer_before_the_input_ends() {
    let dir = tempfile::tempdir().unwrap();
    let sphere = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/meshes/sphere.obj");
    let lsb = dir.path().join("sphere.lsb");
    let lsb = lsb.to_str().unwrap();
    let o = run(LSBAKE, &[sphere, "-o", lsb, "-q", "-n", "4", "-d", "2"], "");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut child = Command::new(LSRENDER)
        .args(["rays", lsb])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for _ in 0..2 {
            let mut line = String::new();
            stdout.read_line(&mut line).unwrap();
            tx.send(line).unwrap();
        }
    });
    for ray in ["0 0 5 0 0 -1\n", "0 0 5 0 1 -1\n"] {
        stdin.write_all(ray.as_bytes()).unwrap();
        stdin.flush().unwrap();
        let answer = rx.recv_timeout(std::time::Duration::from_secs(20));
        assert!(
            answer.is_ok(),
            "no answer to {ray:?} while the input stays open"
        );
    }
    drop(stdin);
    reader.join().unwrap();
    assert!(child.wait().unwrap().success());
    for (args, want) in [
        (
            &["rays", lsb, "--frame", "2"][..],
            "--frame applies to scenes",
        ),
        (
            &["rays", lsb, "--frame", "nan"][..],
            "a frame must be finite",
        ),
        (&["--threads", "0", "x.ron"][..], "--threads"),
        (&["--threads", "5000", "x.ron"][..], "--threads"),
        // The wrong kind of file, named as such.
        (&[lsb][..], "is a baked asset, not a scene"),
        (&[sphere][..], "is a mesh, not a scene"),
        (&["rays", sphere][..], "is a mesh: `lsbake"),
    ] {
        let o = run(LSRENDER, args, "");
        assert!(
            !o.status.success() && text(&o.stderr).contains(want),
            "{args:?}: {}",
            text(&o.stderr)
        );
    }
}

/// An interrupted bake removes its temporary file (and exits with 130).
#[cfg(unix)]
#[test]
fn an_interrupted_bake_leaves_no_temporary_file() {
    // A generated sphere of 81,920 triangles: a bake long enough to interrupt.
    let src = tempfile::tempdir().unwrap();
    let mesh = src.path().join("sphere.obj");
    std::fs::write(&mesh, generate::to_obj(&generate::icosphere(6))).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sphere.lsb");
    let mut child = Command::new(LSBAKE)
        .args([mesh.to_str().unwrap(), "-n", "8", "-d", "3", "-q", "-o"])
        .arg(&out)
        .spawn()
        .unwrap();
    // The temporary file exists from before the mesh is read.
    let listing = || -> Vec<_> {
        std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect()
    };
    let t = std::time::Instant::now();
    while listing().is_empty() && t.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(listing().len(), 1, "no temporary file appeared");
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let code = child.wait().unwrap().code();
    if code == Some(0) {
        // The bake won the race; its file is whole.
        assert_eq!(listing(), [out]);
        eprintln!("the bake ended before the interrupt; nothing to check");
        return;
    }
    assert_eq!(code, Some(130));
    assert!(listing().is_empty(), "{:?}", listing());
}

/// A reader that goes away (`| head -1`) ends the tools quietly: no panic,
/// no error, status 0.
#[test]
fn closed_output_pipes_end_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let scene = format!("{}/scenes/default.ron", env!("CARGO_MANIFEST_DIR"));
    let image = dir.path().join("x.png");
    let cache = dir.path().join("cache");
    let rays = "0 0 0 0 0 -1\n".repeat(200_000);
    let lsb = dir.path().join("s.lsb");
    let mesh = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/meshes/sphere.obj");
    let o = run(LSBAKE, &[mesh, "-o", lsb.to_str().unwrap(), "-q"], "");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let runs: [(&str, Vec<&str>, &str); 2] = [
        (
            LSRENDER,
            vec![
                &scene,
                "-o",
                image.to_str().unwrap(),
                "--frames",
                "2",
                "--width",
                "16",
                "--height",
                "12",
                "--cache-dir",
                cache.to_str().unwrap(),
            ],
            "",
        ),
        (LSRENDER, vec!["rays", lsb.to_str().unwrap()], &rays),
    ];
    for (cmd, args, input) in runs {
        let mut child = Command::new(cmd)
            .args(&args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let mut stdin = child.stdin.take().unwrap();
        // The writer may find the pipe closed: it has stopped reading.
        let _ = stdin.write_all(input.as_bytes());
        drop(stdin);
        let o = child.wait_with_output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {:?} {}",
            o.status,
            text(&o.stderr)
        );
        assert!(
            !text(&o.stderr).contains("panicked"),
            "{args:?}: {}",
            text(&o.stderr)
        );
    }
}

/// A read-only folder holds no bakes, even for a process that could write
/// it anyway (root): the bake goes to the user cache directory.
#[cfg(unix)]
#[test]
fn read_only_mesh_folders_get_no_bakes() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    let mesh = data.join("sphere.obj");
    std::fs::copy(
        format!("{}/scenes/meshes/sphere.obj", env!("CARGO_MANIFEST_DIR")),
        &mesh,
    )
    .unwrap();
    let scene = dir.path().join("s.ron");
    std::fs::write(
        &scene,
        r#"(camera: (eye: (0, 0, 5), target: (0, 0, 0), width: 8, height: 6),
            meshes: {"s": (path: "data/sphere.obj", n: 4, depth: 1)},
            instances: [(mesh: "s")])"#,
    )
    .unwrap();
    std::fs::set_permissions(&data, std::fs::Permissions::from_mode(0o555)).unwrap();
    let cache = dir.path().join("xdg");
    let o = Command::new(LSRENDER)
        .args([scene.to_str().unwrap(), "--no-output", "-q"])
        .env("XDG_CACHE_HOME", &cache)
        .output()
        .unwrap();
    std::fs::set_permissions(&data, std::fs::Permissions::from_mode(0o755)).unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let beside: Vec<_> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(beside, ["sphere.obj"], "the read-only folder was written");
    let cached = std::fs::read_dir(cache.join("linespace")).unwrap().count();
    assert_eq!(cached, 1, "one bake in the user cache");
}
