//! The `.lsb` format: round trips, truncation, bit flips, and a golden file
//! that must keep loading until the major version changes.

mod common;

use common::*;
use glam::Vec3;
use linespace::format::{self, Asset, FormatError};
use linespace::mesh::generate;
use linespace::rays::{parse_ray, RayLine};
use linespace::trace::{Accel, Ray, Tracer};

fn small_asset_bytes() -> Vec<u8> {
    bake_bytes(&generate::icosphere(1), 2, 2)
}

/// Traces a few rays; a file that opened must never make the tracer panic.
fn smoke(asset: &Asset) {
    let v = asset.view();
    let t = Tracer::new(v, Accel::LineSpace);
    let mut rng = Rng(3);
    for _ in 0..20 {
        let r = Ray::new(rng.unit() * 3.0, rng.unit());
        let _ = t.closest_hit(&r);
        let _ = t.any_hit(&r);
    }
}

#[test]
fn round_trip_is_byte_identical() {
    let bytes = small_asset_bytes();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.lsb");
    linespace::output::write(&path, &bytes).unwrap();
    let asset = Asset::open(&path).unwrap();
    assert_eq!(asset.bytes(), &bytes[..]);
    let again = format::write_bytes(*asset.header(), &asset.to_data()).unwrap();
    assert_eq!(
        again, bytes,
        "deserialise + serialise must reproduce the file"
    );
    linespace::verify::verify(&asset).unwrap();
    // Nothing but the target is left in the folder.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec!["a.lsb"]);
}

/// Exact walks are clipped to the header's bounds, so `verify` checks that
/// every listed triangle lies inside them.
#[test]
fn bounds_that_cut_off_a_triangle_fail_verify() {
    let asset = Asset::from_bytes(&small_asset_bytes()).unwrap();
    let mut header = *asset.header();
    header.bounds_max[0] = header.bounds_max[0].next_down();
    let cut = Asset::from_bytes(&format::write_bytes(header, &asset.to_data()).unwrap()).unwrap();
    let e = linespace::verify::verify(&cut).unwrap_err();
    assert!(e.contains("outside the bounds"), "{e}");
}

/// A leaf that lost one of its triangles is still sound (what it lists
/// overlaps it), but a ray through it may miss that triangle: `verify`
/// rebuilds the tree from the file's triangles and finds the difference.
#[test]
fn a_leaf_missing_a_triangle_fails_verify() {
    let asset = Asset::from_bytes(&small_asset_bytes()).unwrap();
    let mut d = asset.to_data();
    let leaf = (0..d.leaf_offsets.len() - 1)
        .find(|&l| d.leaf_offsets[l + 1] - d.leaf_offsets[l] >= 2)
        .expect("a leaf with two triangles");
    d.leaf_tris.remove(d.leaf_offsets[leaf] as usize);
    for o in &mut d.leaf_offsets[leaf + 1..] {
        *o -= 1;
    }
    let lacking = Asset::from_bytes(&format::write_bytes(*asset.header(), &d).unwrap()).unwrap();
    let e = linespace::verify::verify(&lacking).unwrap_err();
    assert!(
        e.contains("lack") && e.contains("triangle it touches"),
        "{e}"
    );
}

#[test]
fn every_truncation_is_an_error() {
    let bytes = small_asset_bytes();
    for len in 0..bytes.len() {
        match Asset::from_bytes(&bytes[..len]) {
            Ok(_) => panic!("a file truncated to {len} of {} bytes opened", bytes.len()),
            Err(
                FormatError::NotLinespace { .. }
                | FormatError::Truncated { .. }
                | FormatError::Corrupt { .. },
            ) => {}
            Err(e) => panic!("unexpected error kind at {len}: {e}"),
        }
    }
}

#[test]
fn bit_flips_give_an_error_or_a_valid_file() {
    let bytes = small_asset_bytes();
    let (mut errors, mut valid, mut caught_by_verify) = (0, 0, 0);
    for byte in 0..bytes.len() {
        for b in 0..8 {
            let mut f = bytes.clone();
            f[byte] ^= 1 << b;
            match Asset::from_bytes(&f) {
                Err(_) => errors += 1,
                Ok(a) => {
                    valid += 1;
                    smoke(&a);
                    assert!(
                        byte >= format::HEADER_SIZE,
                        "a flip of header bit {byte}.{b} opened"
                    );
                    // What opens is caught by the archive checksum.
                    assert!(
                        linespace::verify::verify(&a).is_err(),
                        "verify missed a flip of bit {byte}.{b}"
                    );
                    caught_by_verify += 1;
                }
            }
        }
    }
    eprintln!(
        "{} bit flips: {errors} rejected at open, {valid} opened, all {caught_by_verify} of those rejected by verify",
        bytes.len() * 8
    );
    assert!(errors > 0 && valid > 0);
}

#[test]
fn foreign_and_future_files_are_refused_clearly() {
    let bytes = small_asset_bytes();
    let e = Asset::from_bytes(b"v 0 0 0\nv 1 0 0\n").unwrap_err();
    assert!(matches!(e, FormatError::NotLinespace { .. }), "{e}");
    let mut future = bytes.clone();
    future[8] = 2; // version_major
    let e = Asset::from_bytes(&future).unwrap_err();
    assert!(e.to_string().contains("version 2.0"), "{e}");
    let e = Asset::open(std::path::Path::new("/nonexistent/x.lsb"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("/nonexistent/x.lsb"), "{e}");
}

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/golden-v1.lsb");
const GOLDEN_RAYS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/golden-v1.rays");

/// The golden file: written by format 1.0 from `icosphere(2)`, n = 3, depth = 2.
/// `LINESPACE_BLESS=1` rewrites it (only ever for a new major version).
#[test]
fn golden_file_keeps_loading() {
    if std::env::var("LINESPACE_BLESS").is_ok_and(|v| v == "1") {
        let bytes = bake_bytes(&generate::icosphere(2), 3, 2);
        linespace::output::write(std::path::Path::new(GOLDEN), &bytes).unwrap();
        let a = Asset::from_bytes(&bytes).unwrap();
        let t = Tracer::new(a.view(), Accel::Brute);
        let mut rng = Rng(11);
        let mut out = String::new();
        for _ in 0..64 {
            let o = rng.unit() * 2.0;
            let d = rng.unit() * 0.7 - o;
            let answer = match t.closest_hit(&Ray::new(o, d)).unwrap() {
                Some(h) => format!("{} {} {} {}", h.t, h.prim, h.u, h.v),
                None => "miss".into(),
            };
            out += &format!(
                "{} {} {} {} {} {} = {answer}\n",
                o.x, o.y, o.z, d.x, d.y, d.z
            );
        }
        std::fs::write(GOLDEN_RAYS, out).unwrap();
    }
    let asset = Asset::open(std::path::Path::new(GOLDEN)).unwrap();
    let h = asset.header();
    assert_eq!(
        (h.version_major, h.n, h.depth, h.triangle_count),
        (1, 3, 2, 320)
    );
    linespace::verify::verify(&asset).unwrap();
    let t = Tracer::new(asset.view(), Accel::LineSpace);
    let text = std::fs::read_to_string(GOLDEN_RAYS).unwrap();
    let mut hits = 0;
    for line in text.lines() {
        let (ray, want) = line.split_once(" = ").unwrap();
        let RayLine::Ray(r) = parse_ray(ray, h.frame_offset).unwrap() else {
            panic!()
        };
        let got = match t.closest_hit(&r).unwrap() {
            Some(h) => {
                hits += 1;
                format!("{} {} {} {}", h.t, h.prim, h.u, h.v)
            }
            None => "miss".into(),
        };
        assert_eq!(got, want, "golden ray {ray}");
    }
    assert!(hits > 10);
}

/// Each index check at open rejects its own kind of damage, wherever in the
/// array it lies, with the error that names it.
#[test]
fn index_damage_is_named_at_open() {
    let asset = Asset::from_bytes(&small_asset_bytes()).unwrap();
    let tris = asset.view().triangles().len() as u32;
    let refs = asset.view().leaf_tris().len();
    let leaves = asset.view().leaf_offsets().len() - 1;
    let refused = |d: &format::AssetData, what: &str| {
        let bytes = format::write_bytes(*asset.header(), d).unwrap();
        match Asset::from_bytes(&bytes) {
            Err(FormatError::Corrupt { what: w, .. }) => {
                assert!(w.contains(what), "expected {what:?}, got {w:?}")
            }
            Err(e) => panic!("expected {what:?}, got {e}"),
            Ok(_) => panic!("opened with {what:?}"),
        }
    };
    for k in [0, refs / 2, refs - 1] {
        for bad in [tris, tris + 7, u32::MAX] {
            let mut d = asset.to_data();
            d.leaf_tris[k] = bad;
            refused(&d, &format!("leaf triangle reference {k} is {bad}"));
        }
    }
    for k in [1, leaves / 2, leaves - 1] {
        let mut d = asset.to_data();
        // Larger than the next offset (and the list's end stays where it is).
        d.leaf_offsets[k] = d.leaf_offsets[k + 1] + 1;
        refused(&d, "leaf offsets decrease");
    }
}

/// A line space baked in memory (the global baseline's) holds the arrays and
/// counts of the file baked from the same triangles: dropped triangles, a
/// frame moved near the origin and all.
#[test]
fn in_memory_bakes_hold_what_files_hold() {
    let mut mesh = scaled(&generate::icosphere(2), 3.0, Vec3::new(1.0e4, 0.0, -2.5e4));
    let (a, b) = (mesh.triangles[0][0], mesh.triangles[0][1]);
    mesh.triangles.push([a, a, b]); // degenerate
    mesh.positions.push([f32::NAN, 0.0, 0.0]);
    let nan = mesh.positions.len() as u32 - 1;
    mesh.triangles.push([a, b, nan]); // not finite
    let p = linespace::bake::Params { n: 4, depth: 2 };
    let (bytes, file) = linespace::bake::bake(&mesh, p, [0; 16], &mut |_| {}).unwrap();
    let asset = Asset::from_bytes(&bytes).unwrap();
    let (baked, mem) = linespace::bake::bake_in_memory(mesh.corners(), p, &mut |_| {}).unwrap();
    assert_eq!((mem.dropped_degenerate, mem.dropped_nonfinite), (1, 1));
    assert_ne!(asset.header().frame_offset, [0.0; 3]);
    assert!(*baked.data() == asset.to_data(), "the arrays differ");
    let (f, m) = (asset.header(), baked.header());
    assert_eq!(
        (
            f.n,
            f.depth,
            f.root_min,
            f.root_size,
            f.bounds_min,
            f.bounds_max
        ),
        (
            m.n,
            m.depth,
            m.root_min,
            m.root_size,
            m.bounds_min,
            m.bounds_max
        )
    );
    assert_eq!(
        (
            f.frame_offset,
            f.triangle_count,
            f.inner_nodes,
            f.leaves,
            f.leaf_refs
        ),
        (
            m.frame_offset,
            m.triangle_count,
            m.inner_nodes,
            m.leaves,
            m.leaf_refs
        )
    );
    assert_eq!(file.section_bytes, mem.section_bytes);
    let lens: Vec<u64> = asset.header().sections.iter().map(|s| s.len).collect();
    let reported: Vec<u64> = file.section_bytes.iter().map(|s| s.1).collect();
    assert_eq!(lens, reported, "the file's section table");
    let arrays: u64 = file.section_bytes.iter().map(|s| s.1).sum();
    assert_eq!(baked.bytes(), arrays + 8 * u64::from(p.depth));
    assert!(file.file_bytes > baked.bytes() && mem.file_bytes == 0);
}
