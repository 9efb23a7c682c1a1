//! The committed shader sources and SPIR-V are current: `shaders/layout.glsl`
//! is what the Rust records generate, every `shaders/*.spv` was built from
//! today's sources and includes (digests in `shaders/build.txt`), and where the installed
//! glslc is the one recorded there, rebuilding (glslc, then the float-controls
//! patch) gives the committed bytes.
//! `LINESPACE_BLESS=1` rewrites all of it instead (`tools/build-shaders.sh`).

use std::path::{Path, PathBuf};
use std::process::Command;

fn shaders() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders")
}

fn bless() -> bool {
    std::env::var_os("LINESPACE_BLESS").is_some_and(|v| v == "1")
}

#[test]
fn layout_glsl_matches_the_rust_records() {
    let path = shaders().join("layout.glsl");
    let want = linespace::gpu::layout::glsl();
    if bless() {
        linespace::output::write(&path, want.as_bytes()).unwrap();
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is stale: run tools/build-shaders.sh",
        path.display()
    );
}

/// The shader sources, sorted, and a digest of each with the shared includes
/// (every `*.glsl`, sorted).
fn sources() -> Vec<(PathBuf, String)> {
    let dir = shaders();
    let mut includes: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "glsl"))
        .collect();
    includes.sort();
    // Each include's name and length, then its bytes.
    let mut layout = Vec::new();
    for p in &includes {
        let bytes = std::fs::read(p).unwrap();
        layout.extend_from_slice(p.file_name().unwrap().as_encoded_bytes());
        layout.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
        layout.extend_from_slice(&bytes);
    }
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "comp"))
        .map(|p| {
            let mut bytes = std::fs::read(&p).unwrap();
            bytes.extend_from_slice(&layout);
            let digest = format!("{:016x}", xxhash_rust::xxh3::xxh3_64(&bytes));
            (p, digest)
        })
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no shaders found in {}", dir.display());
    v
}

fn glslc_version() -> Option<String> {
    let out = Command::new("glslc").arg("--version").output().ok()?;
    Some(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .next()?
            .trim()
            .to_string(),
    )
}

fn compile(src: &Path, out: &Path) -> Vec<u8> {
    let status = Command::new("glslc")
        .args(["--target-env=vulkan1.2", "-O", "-Werror"])
        .arg(src)
        .arg("-o")
        .arg(out)
        .status()
        .unwrap();
    assert!(status.success(), "glslc failed on {}", src.display());
    // Then the float controls glslang cannot declare for both widths.
    let words = linespace::gpu::vk::spirv_words(&std::fs::read(out).unwrap());
    linespace::gpu::vk::with_float_controls(&words)
        .iter()
        .flat_map(|w| w.to_le_bytes())
        .collect()
}

/// `shaders/build.txt`: the glslc that built the SPIR-V, then one line per
/// shader, `NAME.spv DIGEST`.
fn record(version: &str, sources: &[(PathBuf, String)]) -> String {
    let mut s = format!("glslc {version}\n");
    for (p, d) in sources {
        let spv = p.with_extension("spv");
        s += &format!("{} {d}\n", spv.file_name().unwrap().to_string_lossy());
    }
    s
}

#[test]
fn spirv_is_built_from_the_sources() {
    let sources = sources();
    let build = shaders().join("build.txt");
    let version = glslc_version();
    if bless() {
        let version = version.expect("blessing needs glslc (Debian: glslc)");
        // Every shader compiled before any file is replaced, each replaced
        // whole: a failing shader leaves the committed set as it was.
        let out = tempfile::tempdir().unwrap();
        let built: Vec<(PathBuf, Vec<u8>)> = (sources.iter())
            .map(|(src, _)| {
                let spv = src.with_extension("spv");
                let bytes = compile(src, &out.path().join(spv.file_name().unwrap()));
                (spv, bytes)
            })
            .collect();
        for (spv, bytes) in built {
            linespace::output::write(&spv, &bytes).unwrap();
        }
        linespace::output::write(&build, record(&version, &sources).as_bytes()).unwrap();
        return;
    }
    let recorded = std::fs::read_to_string(&build).unwrap_or_default();
    let recorded_version = recorded
        .lines()
        .next()
        .and_then(|l| l.strip_prefix("glslc "))
        .unwrap_or_default()
        .to_string();
    // The sources the SPIR-V was built from are today's.
    assert!(
        record(&recorded_version, &sources) == recorded,
        "{} is stale (a shader or an include changed): run tools/build-shaders.sh",
        build.display()
    );
    match version {
        None => {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "glslc is missing (Debian: glslc); CI must rebuild the committed SPIR-V"
            );
            linespace::test_skipped("rebuilding the committed SPIR-V: glslc not found");
        }
        Some(v) if v != recorded_version => {
            linespace::test_skipped(&format!(
                "comparing the SPIR-V bytes: glslc {v} is not the recorded {recorded_version} \
                 (source digests checked)"
            ));
        }
        Some(_) => {
            let out = tempfile::tempdir().unwrap();
            for (src, _) in &sources {
                let spv = src.with_extension("spv");
                let new = compile(src, &out.path().join(spv.file_name().unwrap()));
                assert!(
                    std::fs::read(&spv).unwrap_or_default() == new,
                    "{} differs from what glslc builds: run tools/build-shaders.sh",
                    spv.display()
                );
            }
        }
    }
}
