//! `.lsb` bytes → `Asset::from_bytes`; a file that opens must also survive
//! `verify` and a few traced rays.
#![no_main]

use glam::Vec3;
use libfuzzer_sys::fuzz_target;
use linespace::format::Asset;
use linespace::trace::{Accel, Ray, Shadow, Tracer};

fuzz_target!(|data: &[u8]| {
    let Ok(asset) = Asset::from_bytes(data) else {
        return;
    };
    let _ = linespace::verify::verify(&asset);
    let v = asset.view();
    let h = v.header;
    let c = Vec3::from(h.root_min) + Vec3::splat(h.root_size * 0.5);
    for accel in [Accel::LineSpace, Accel::Tree, Accel::Brute] {
        let t = Tracer::new(v, accel);
        for d in [Vec3::X, Vec3::NEG_Y, Vec3::new(0.3, -0.5, 0.8)] {
            let r = Ray::new(c - d * h.root_size, d);
            let _ = t.closest_hit(&r);
            let _ = t.occluded(
                &r,
                Shadow::Shaft {
                    level: 1,
                    near: 0.0,
                },
            );
        }
    }
});
