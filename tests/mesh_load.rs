//! Loader tests: small hand-written files for every format and error path,
//! generator invariants, and triangle counts of the real meshes in `../shared/data`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use linespace::mesh::{generate, load, MeshError, TriMesh};

mod common;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/meshes")
        .join(name)
}

fn load_ok(path: &Path) -> TriMesh {
    load(path).unwrap_or_else(|e| panic!("{e}"))
}

fn error_text(path: &Path) -> String {
    match load(path) {
        Ok(mesh) => panic!(
            "{} loaded ({} triangles)",
            path.display(),
            mesh.triangles.len()
        ),
        Err(e) => e.to_string(),
    }
}

fn assert_contains(text: &str, parts: &[&str]) {
    for part in parts {
        assert!(text.contains(part), "{text:?} lacks {part:?}");
    }
}

const PYRAMID: [[f32; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.5, 0.5, 1.0],
];
const PYRAMID_TRIANGLES: [[u32; 3]; 6] = [
    [0, 3, 2],
    [0, 2, 1],
    [0, 1, 4],
    [1, 2, 4],
    [2, 3, 4],
    [3, 0, 4],
];

#[test]
fn obj_polygons_negative_indices_and_vertex_forms() {
    let mesh = load_ok(&fixture("polygons.obj"));
    assert_eq!(&mesh.positions[..5], &PYRAMID);
    assert_eq!(mesh.positions.len(), 11);
    let hexagon = [[5, 6, 7], [5, 7, 8], [5, 8, 9], [5, 9, 10]];
    assert_eq!(&mesh.triangles[..6], &PYRAMID_TRIANGLES);
    assert_eq!(&mesh.triangles[6..], &hexagon);
}

#[test]
fn ply_ascii_and_binary_agree() {
    for name in ["pyramid_ascii.ply", "pyramid_le.ply", "pyramid_be.ply"] {
        let mesh = load_ok(&fixture(name));
        assert_eq!(mesh.positions, PYRAMID, "{name}");
        assert_eq!(mesh.triangles, PYRAMID_TRIANGLES, "{name}");
    }
}

#[test]
fn ply_gzip_with_uppercase_extension() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pyramid.PLY.GZ");
    let mut gz = flate2::write::GzEncoder::new(
        std::fs::File::create(&path).unwrap(),
        flate2::Compression::default(),
    );
    gz.write_all(&std::fs::read(fixture("pyramid_le.ply")).unwrap())
        .unwrap();
    gz.finish().unwrap();
    let mesh = load_ok(&path);
    assert_eq!(mesh.positions, PYRAMID);
    assert_eq!(mesh.triangles, PYRAMID_TRIANGLES);
}

#[test]
fn gltf_and_glb_flatten_the_default_scene() {
    // Node 0 (translate x+10) > node 1 (scale 2); node 2 mirrors x; node 3 lifts
    // z+5 and holds a strip, a points primitive (ignored) and a fan. Node 4 is
    // only in scene 1, which is not the default.
    let positions = [
        [10.0, 0.0, 0.0],
        [12.0, 0.0, 0.0],
        [10.0, 2.0, 0.0],
        [0.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 5.0],
        [1.0, 0.0, 5.0],
        [0.0, 1.0, 5.0],
        [1.0, 1.0, 5.0],
        [0.0, 0.0, 5.0],
        [1.0, 0.0, 5.0],
        [0.0, 1.0, 5.0],
        [1.0, 1.0, 5.0],
    ];
    let triangles = [
        [0, 1, 2],
        [3, 5, 4],
        [6, 7, 8],
        [7, 9, 8],
        [10, 11, 13],
        [10, 13, 12],
    ];
    for name in ["transforms.gltf", "transforms.glb"] {
        let mesh = load_ok(&fixture(name));
        assert_eq!(mesh.positions, positions, "{name}");
        assert_eq!(mesh.triangles, triangles, "{name}");
        // Every triangle of this file faces +z, the mirrored one included.
        for t in &mesh.triangles {
            assert!(normal(&mesh, t)[2] > 0.0, "{name}: {t:?} faces away");
        }
    }
}

#[test]
fn gltf_node_rotations_are_normalised() {
    // Node 0 of transforms.gltf turned a quarter about +z by a quaternion
    // of length 2: its triangle (scaled by 2 in node 1) lands where the
    // unit quaternion puts it; a zero quaternion is an error.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(fixture("transforms.bin"), dir.path().join("transforms.bin")).unwrap();
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fixture("transforms.gltf")).unwrap()).unwrap();
    let p = dir.path().join("m.gltf");
    let h = std::f64::consts::SQRT_2;
    let mut d = doc.clone();
    d["nodes"][0]["rotation"] = serde_json::json!([0.0, 0.0, h, h]);
    std::fs::write(&p, d.to_string()).unwrap();
    let mesh = load_ok(&p);
    let got: Vec<[f32; 3]> = mesh.triangles[0]
        .iter()
        .map(|&i| mesh.positions[i as usize])
        .collect();
    let want = [[10.0, 0.0, 0.0], [10.0, 2.0, 0.0], [8.0, 0.0, 0.0]];
    for (g, w) in got.iter().zip(want) {
        assert!(
            (0..3).all(|k| (g[k] - w[k]).abs() < 1e-5),
            "{got:?} against {want:?}"
        );
    }
    d["nodes"][0]["rotation"] = serde_json::json!([0.0, 0.0, 0.0, 0.0]);
    std::fs::write(&p, d.to_string()).unwrap();
    assert_contains(
        &error_text(&p),
        &["m.gltf", "node 0: rotation", "is not a rotation"],
    );
}

#[test]
fn errors_name_file_and_line() {
    let obj = error_text(&fixture("bad_index.obj"));
    assert_contains(
        &obj,
        &[
            "bad_index.obj:17:",
            "face index 40 out of range (4 vertices so far)",
        ],
    );
    let ply = error_text(&fixture("bad_index.ply"));
    assert_contains(&ply, &["bad_index.ply:25:", "face 2: index 7 out of range"]);
    let truncated = error_text(&fixture("truncated.ply"));
    assert_contains(
        &truncated,
        &["truncated.ply:", "face 3 (byte offset 541)", "end of file"],
    );
    assert_contains(
        &error_text(&fixture("garbage.obj")),
        &["garbage.obj:1:", "unknown statement"],
    );
    assert_contains(
        &error_text(&fixture("garbage.ply")),
        &["garbage.ply:1:", "not a PLY file"],
    );
    assert_contains(&error_text(&fixture("garbage.glb")), &["garbage.glb:"]);
    let missing = fixture("no_such_file.obj");
    assert!(matches!(load(&missing), Err(MeshError::Io { .. })));
    assert_contains(&error_text(&missing), &["no_such_file.obj"]);
    let dir = tempfile::tempdir().unwrap();
    let lonely = dir.path().join("transforms.gltf");
    std::fs::copy(fixture("transforms.gltf"), &lonely).unwrap();
    assert_contains(
        &error_text(&lonely),
        &["transforms.gltf:", "buffer 0:", "transforms.bin is missing"],
    );
    // ASCII PLY: one element per line. Values that run over or fall short
    // of their line, and data after the last element, are errors there.
    let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    for (body, want) in [
        (
            "0 0 0 9\n1 0 0\n0 1 0\n3 0 1 2\n",
            "10: vertex 0: more values on the line",
        ),
        (
            "0 0 0\n1 0\n0 1 0\n3 0 1 2\n",
            "11: vertex 1: the line ends before",
        ),
        (
            "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n5\n",
            "14: data after the last element",
        ),
    ] {
        let p = dir.path().join("lines.ply");
        std::fs::write(&p, format!("{head}{body}")).unwrap();
        assert_contains(&error_text(&p), &[&format!("lines.ply:{want}")]);
    }
    let p = dir.path().join("blank-lines.ply");
    std::fs::write(&p, format!("{head}0 0 0\n\n1 0 0\n0 1 0 \r\n3 0 1 2\n\n")).unwrap();
    assert_eq!(load_ok(&p).triangles.len(), 1);
    // NUL padding and a DOS end-of-file mark after the data are no data.
    let p = dir.path().join("padded.ply");
    std::fs::write(
        &p,
        format!("{head}0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n\0\0\u{1a}"),
    )
    .unwrap();
    assert_eq!(load_ok(&p).triangles.len(), 1);
    // A buffer URI whose percent escapes are not UTF-8 (the gltf crate
    // would panic decoding it), as a mesh and in the cache's content hash.
    let bad_uri = dir.path().join("bad-uri.gltf");
    let text = std::fs::read_to_string(fixture("transforms.gltf")).unwrap();
    std::fs::write(&bad_uri, text.replace("transforms.bin", "%FF.bin")).unwrap();
    assert_contains(
        &error_text(&bad_uri),
        &["bad-uri.gltf:", "%FF.bin", "UTF-8"],
    );
    let hash = linespace::bake::source_hash(&bad_uri)
        .unwrap_err()
        .to_string();
    assert_contains(&hash, &["bad-uri.gltf:", "%FF.bin"]);
    // A GLB cut inside its JSON chunk.
    let cut = dir.path().join("cut.glb");
    let glb = std::fs::read(fixture("transforms.glb")).unwrap();
    std::fs::write(&cut, &glb[..40]).unwrap();
    let hash = linespace::bake::source_hash(&cut).unwrap_err().to_string();
    assert_contains(&hash, &["cut.glb:", "JSON chunk runs past the end"]);
    // Loading it says what is cut off, wherever the cut is.
    for (end, why) in [
        (10, "truncated GLB: 10 bytes, less than its 12-byte header"),
        (40, "truncated GLB: its header gives"),
        (glb.len() - 4, "truncated GLB: its header gives"),
    ] {
        std::fs::write(&cut, &glb[..end]).unwrap();
        assert_contains(&error_text(&cut), &["cut.glb:", why]);
    }
    let edit = |at: usize, value: u32| {
        let mut b = glb.clone();
        b[at..at + 4].copy_from_slice(&value.to_le_bytes());
        std::fs::write(&cut, &b).unwrap();
        error_text(&cut)
    };
    let bin_at = 12 + 8 + u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    assert_contains(
        &edit(bin_at, u32::MAX),
        &[
            "cut.glb:",
            &format!("the chunk at byte {bin_at} gives 4294967295 bytes, past"),
        ],
    );
    // A header length too short for a chunk (the gltf crate would
    // underflow on it) is refused before the crate reads it.
    for total in [0, 11, 19] {
        assert_contains(
            &edit(8, total),
            &[
                "cut.glb:",
                &format!("its header gives a length of {total} bytes"),
            ],
        );
    }
    // A header length that stops short of the BIN chunk's padding still
    // reads, as the gltf crate reads it.
    let mut short = glb.clone();
    short[8..12].copy_from_slice(&(glb.len() as u32 - 4).to_le_bytes());
    std::fs::write(&cut, &short).unwrap();
    assert_eq!(load_ok(&cut).triangles.len(), 6);
    // Only a primitive of lines: no triangles, and it says why.
    assert_contains(
        &error_text(&fixture("lines.gltf")),
        &[
            "lines.gltf:",
            "no triangles: 1 primitive of points or lines",
        ],
    );
    let unknown = fixture("mesh.stl");
    assert!(matches!(
        load(&unknown),
        Err(MeshError::UnsupportedFormat { .. })
    ));
    assert_contains(&error_text(&unknown), &["mesh.stl", "unsupported"]);
}

fn normal(mesh: &TriMesh, t: &[u32; 3]) -> [f64; 3] {
    let p = t.map(|i| mesh.positions[i as usize].map(f64::from));
    let (u, v) = (
        [0, 1, 2].map(|k| p[1][k] - p[0][k]),
        [0, 1, 2].map(|k| p[2][k] - p[0][k]),
    );
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Every undirected edge in exactly two triangles, every directed edge once.
fn assert_closed_oriented(mesh: &TriMesh) {
    let mut directed = HashMap::new();
    for t in &mesh.triangles {
        assert!(t.iter().all(|&i| (i as usize) < mesh.positions.len()));
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
        assert!(directed.contains_key(&(b, a)), "edge {a}-{b} is a boundary");
    }
}

fn signed_volume(mesh: &TriMesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize].map(f64::from));
            let cross = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            (a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2]) / 6.0
        })
        .sum()
}

#[test]
fn generators_are_closed_outward_manifolds() {
    use std::f64::consts::PI;
    let sphere = generate::icosphere(3);
    assert_eq!(sphere.triangles.len(), 20 * 64);
    assert_eq!(sphere.positions.len(), 10 * 64 + 2);
    let torus = generate::torus(2.0, 0.5, 48, 24);
    let knot = generate::torus_knot(2, 3, 256, 16);
    for (name, mesh, volume) in [
        ("icosphere", &sphere, 4.0 / 3.0 * PI),
        ("torus", &torus, 2.0 * PI * PI * 2.0 * 0.25),
        ("torus_knot", &knot, f64::NAN),
    ] {
        assert_closed_oriented(mesh);
        let v = signed_volume(mesh);
        assert!(v > 0.0, "{name}: signed volume {v}");
        if volume.is_finite() {
            assert!(
                (v / volume - 1.0).abs() < 0.03,
                "{name}: volume {v}, expected {volume}"
            );
        }
    }
    assert_eq!(
        generate::icosphere(2),
        generate::icosphere(2),
        "deterministic"
    );
}

#[test]
fn to_obj_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    for (name, mesh) in [
        ("sphere.obj", generate::icosphere(2)),
        ("knot.obj", generate::torus_knot(3, 5, 64, 8)),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, generate::to_obj(&mesh)).unwrap();
        assert_eq!(load_ok(&path), mesh, "{name}");
    }
}

/// Loads `name` from `../shared/data` (skipped where it is missing, see
/// [`common::data_file`]) and checks its triangle count.
fn check_count(name: &str, triangles: usize) {
    let Some(path) = common::data_file(name) else {
        return;
    };
    let start = Instant::now();
    let mesh = load_ok(&path);
    let elapsed = start.elapsed();
    println!(
        "{name}: {} triangles, {} vertices in {:.1} ms",
        mesh.triangles.len(),
        mesh.positions.len(),
        elapsed.as_secs_f64() * 1e3
    );
    assert_eq!(mesh.triangles.len(), triangles, "{name}");
    assert!(mesh
        .triangles
        .iter()
        .flatten()
        .all(|&i| (i as usize) < mesh.positions.len()));
}

#[test]
fn real_meshes_have_the_documented_triangle_counts() {
    for (name, triangles) in [
        ("stanford-bunny.obj", 69_451),
        ("teapot.obj", 6_320),
        ("spot.obj", 5_856),
        ("cow.obj", 5_804),
        ("sponza.obj", 66_454),
        ("dragon_vrip_res4.ply.gz", 11_102),
        ("Duck.glb", 4_212),
        // Instanced count: the truck's two meshes appear in three nodes.
        ("CesiumMilkTruck.glb", 3_624),
    ] {
        check_count(name, triangles);
    }
}

/// The full dragon (871K triangles) takes a fraction of a second in release,
/// too long for unoptimised builds, so it runs only in release.
#[test]
#[cfg_attr(debug_assertions, ignore = "slow unoptimised; runs with --release")]
fn full_dragon() {
    check_count("dragon_vrip.ply.gz", 871_414);
}

/// Prefixes and single-byte corruptions of every fixture (about 120 of each,
/// evenly spread) must load or fail with an error, never panic or hang.
#[test]
fn damaged_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let names = [
        "polygons.obj",
        "pyramid_ascii.ply",
        "pyramid_le.ply",
        "pyramid_be.ply",
        "transforms.glb",
    ];
    for name in names {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let path = dir.path().join(name);
        let step = bytes.len().div_ceil(120);
        for len in (0..bytes.len()).step_by(step) {
            std::fs::write(&path, &bytes[..len]).unwrap();
            let _ = load(&path);
        }
        let flips = [0x01u8, 0x80, 0xff, 0x20].iter().cycle();
        for (i, flip) in (0..bytes.len()).step_by(step).zip(flips) {
            let mut damaged = bytes.clone();
            damaged[i] ^= flip;
            std::fs::write(&path, &damaged).unwrap();
            let _ = load(&path);
        }
    }
}
