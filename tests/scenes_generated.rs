//! The ready scenes: the generated grid scenes match their generator
//! (`tools/gen-grid-scenes.sh`), and every committed scene parses.

mod common;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

use linespace::scene::desc::SceneDesc;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn ron_files(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".ron"))
        .collect()
}

/// Running the generator again gives exactly the committed files, so they
/// cannot go stale (after editing the script, run it and commit the result).
#[test]
fn grid_scenes_match_their_generator() {
    // Two levels below the root, as scenes/grids is (the scenes' paths are
    // relative to their folder), and not in out/, where their images go.
    let out = Path::new(ROOT).join(format!("target/grids-check-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new("bash")
        .arg(Path::new(ROOT).join("tools/gen-grid-scenes.sh"))
        .arg(&out)
        .output()
        .expect("running bash");
    assert!(
        run.status.success(),
        "tools/gen-grid-scenes.sh failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let committed = Path::new(ROOT).join("scenes/grids");
    let want: BTreeSet<String> = ["bunny", "dragon"]
        .iter()
        .flat_map(|m| (1..=10).map(move |k| format!("{m}-m{k}.ron")))
        .collect();
    assert_eq!(ron_files(&out), want, "files the script writes");
    assert_eq!(ron_files(&committed), want, "files in scenes/grids");
    for name in &want {
        let fresh = std::fs::read(out.join(name)).unwrap();
        let old = std::fs::read(committed.join(name)).unwrap();
        assert!(
            fresh == old,
            "scenes/grids/{name} differs from what tools/gen-grid-scenes.sh writes; \
             rerun the script and commit the result"
        );
    }
    // Idempotent: a second run into the same folder changes nothing.
    let again = Command::new("bash")
        .arg(Path::new(ROOT).join("tools/gen-grid-scenes.sh"))
        .arg(&out)
        .output()
        .unwrap();
    assert!(again.status.success());
    for name in &want {
        assert!(
            std::fs::read(out.join(name)).unwrap() == std::fs::read(committed.join(name)).unwrap()
        );
    }
    std::fs::remove_dir_all(&out).unwrap();
    let _ = std::fs::remove_dir_all(&out);
}

/// Every committed scene parses and passes the checks; the grids hold m³
/// instances of one mesh, and every mesh a scene names exists where the
/// shared data is present.
#[test]
fn committed_scenes_parse() {
    for dir in ["scenes", "scenes/grids"] {
        let dir = Path::new(ROOT).join(dir);
        for name in ron_files(&dir) {
            let path = dir.join(&name);
            let text = std::fs::read_to_string(&path).unwrap();
            let desc = SceneDesc::parse(&text, &path).unwrap_or_else(|e| panic!("{e}"));
            if let Some(m) = name
                .strip_suffix(".ron")
                .and_then(|s| s.split_once("-m"))
                .and_then(|(_, m)| m.parse::<usize>().ok())
            {
                assert_eq!(desc.instances.len(), m * m * m, "{name}");
                assert_eq!(desc.meshes.len(), 1, "{name}");
            }
            for (mesh, m) in &desc.meshes {
                let p = dir.join(&m.path);
                let needs_shared =
                    m.path.starts_with("../../shared") || m.path.starts_with("../../../shared");
                if name == "default.ron" && mesh == "unused" {
                    continue; // deliberately missing
                }
                // A shared mesh missing here: a failure under CI, a note
                // elsewhere (`common::data_file`).
                if needs_shared {
                    let file = p.file_name().unwrap().to_str().unwrap();
                    if let Some(found) = common::data_file(file) {
                        assert_eq!(
                            found.canonicalize().unwrap(),
                            p.canonicalize().unwrap(),
                            "{name}: mesh {mesh:?}"
                        );
                    }
                } else {
                    assert!(
                        p.is_file(),
                        "{name}: mesh {mesh:?} at {} is missing",
                        p.display()
                    );
                }
            }
        }
    }
}
