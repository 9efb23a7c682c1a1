//! The committed shader sources and SPIR-V are current: `shaders/layout.glsl`
//! is what the Rust records generate, and every `shaders/*.spv` is what glslc
//! makes of its `.comp` today. `LINESPACE_BLESS=1` rewrites both instead
//! (`tools/build-shaders.sh`).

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
        std::fs::write(&path, &want).unwrap();
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is stale: run tools/build-shaders.sh",
        path.display()
    );
}

#[test]
fn spirv_is_what_glslc_makes_of_the_sources() {
    if Command::new("glslc").arg("--version").output().is_err() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "glslc is missing (Debian: glslc); CI must check the committed SPIR-V"
        );
        eprintln!("skipped: glslc not found, the committed SPIR-V was not rebuilt");
        return;
    }
    let dir = shaders();
    let out = tempfile::tempdir().unwrap();
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let src = entry.unwrap().path();
        if src.extension().is_none_or(|e| e != "comp") {
            continue;
        }
        let spv = src.with_extension("spv");
        let built = out.path().join(spv.file_name().unwrap());
        let status = Command::new("glslc")
            .args(["--target-env=vulkan1.2", "-O", "-Werror"])
            .arg(&src)
            .arg("-o")
            .arg(&built)
            .status()
            .unwrap();
        assert!(status.success(), "glslc failed on {}", src.display());
        let new = std::fs::read(&built).unwrap();
        if bless() {
            std::fs::write(&spv, &new).unwrap();
        } else {
            let old = std::fs::read(&spv).unwrap_or_default();
            assert!(
                old == new,
                "{} is stale: run tools/build-shaders.sh",
                spv.display()
            );
        }
        checked += 1;
    }
    assert!(checked > 0, "no shaders found in {}", dir.display());
}
