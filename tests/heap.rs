//! The heap a scene and its world take per instance, counted by the
//! allocator `lsrender` reports with. Its own test binary: no other test
//! allocates while it counts.

mod common;

use std::path::{Path, PathBuf};

use linespace::render::stats::{heap, CountingAlloc};
use linespace::render::world::{Mode, World};
use linespace::scene::{LoadOptions, Scene};
use linespace::tlas::TlasKind;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Heap bytes that a loaded scene and its world hold, and what the world
/// reports for its instances.
fn held(path: &Path) -> (i64, i64) {
    let opts = LoadOptions {
        cache_dir: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bakes")),
    };
    let before = heap().0 as i64;
    let scene = Scene::load(path, &opts, &mut |_| {}).unwrap();
    let world = World::new(&scene, Mode::Local, TlasKind::Bvh, 0.0, None).unwrap();
    let used = heap().0 as i64 - before;
    (used, world.instance_bytes() as i64)
}

/// From 10 to 1000 instances the heap grows by what `instance_bytes`
/// reports, which stays near 100 bytes per static instance: nothing per
/// instance escapes the report.
#[test]
fn heap_per_instance_is_what_the_world_reports() {
    let dir = tempfile::tempdir().unwrap();
    // Bake (and cache) the sphere first, so that no bake is counted, and let
    // every worker thread of the bake's pool make its own state now.
    held(&common::sphere_grid(dir.path(), 1, 0));
    rayon::broadcast(|_| ());
    for movers in [0, 1000] {
        let (small, small_reported) = held(&common::sphere_grid(dir.path(), 10, movers.min(10)));
        let (large, large_reported) = held(&common::sphere_grid(dir.path(), 1000, movers));
        let per = (large - small) as f64 / 990.0;
        let reported = (large_reported - small_reported) as f64 / 990.0;
        eprintln!("{movers} movers: {per:.1} heap bytes per instance, {reported:.1} reported");
        assert!(
            (per - reported).abs() <= 8.0,
            "{movers} movers: the heap grows by {per:.1} bytes per instance, the world reports {reported:.1}"
        );
        if movers == 0 {
            assert!(
                common::PER_INSTANCE_BYTES.contains(&per),
                "{per} bytes per instance"
            );
        }
    }
}
