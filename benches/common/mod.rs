//! What the benchmarks share: the real meshes' paths (their rays come from
//! `linespace::probe`, which `lsbake tune` traces too).

use std::path::PathBuf;

/// The real mesh `name` in `../shared/data` (the benchmarks need it).
pub fn data(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(name);
    assert!(
        p.exists(),
        "{} is missing (the benchmarks need ../shared/data)",
        p.display()
    );
    p
}
