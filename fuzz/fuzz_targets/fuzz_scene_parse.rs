//! Scene RON text → `SceneDesc::parse`: never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use linespace::scene::desc::SceneDesc;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = SceneDesc::parse(text, std::path::Path::new("fuzz.ron"));
    }
});
