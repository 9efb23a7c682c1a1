//! OBJ bytes → `mesh::load` (the loaders read files, so each input is written
//! to a temporary file); a mesh that loads is baked small.
#![no_main]

use libfuzzer_sys::fuzz_target;
use linespace::bake::{self, Params};

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("temporary folder");
    let path = dir.path().join("fuzz.obj");
    std::fs::write(&path, data).expect("write input");
    if let Ok(m) = linespace::mesh::load(&path) {
        if m.triangles.len() <= 4096 {
            let _ = bake::bake(&m, Params { n: 2, depth: 1 }, [0; 16], &mut |_| {});
        }
    }
});
