//! Solid root shafts: richer per-shaft data for approximate shadows.
//!
//! A line-space bit says only that *some* geometry lies in a shaft; a shadow
//! ray through a filled shaft still misses most of the time near silhouettes.
//! A shaft is marked *solid* here when every one of a fixed set of sample
//! lines between its two patches (a 3×3 grid of points on each, paired in
//! reverse order so the lines cross the shaft) hits the asset. A shadow ray
//! entering an instance through a solid root shaft is taken as blocked
//! without a walk ([`crate::trace::Shadow::Solid`]); the error this makes is
//! measured (`cargo bench --bench study -- tradeoff`), not assumed.
//!
//! Built once per asset, at the root only: 15·n⁴ shafts × 9 segment queries
//! (n = 6: ≤ 175,000 queries, a fraction of a second).

use glam::Vec3;
use rayon::prelude::*;

use crate::format::AssetView;
use crate::linespace::{bit, face_axes, shaft_count, shaft_ends, shaft_words};
use crate::trace::{Accel, Ray, Tracer};

/// One bit per root shaft, in the line space's order.
pub struct SolidShafts {
    pub words: Vec<u32>,
    /// Shafts marked solid, and root shafts filled.
    pub solid: usize,
    pub filled: usize,
}

/// In-patch sample positions per axis (fractions of a patch side).
const SAMPLES: [f32; 3] = [0.1, 0.5, 0.9];

impl SolidShafts {
    pub fn build(view: AssetView<'_>) -> SolidShafts {
        let h = view.header();
        let n = h.n;
        let ws = shaft_words(n);
        let count = shaft_count(n);
        let tracer = Tracer::new(view, Accel::LineSpace);
        let cell = h.root_size / n as f32;
        let root_min = Vec3::from(h.root_min);
        // A point on patch `p` of face `f` at in-patch fractions (s, t).
        let point = |f: usize, p: usize, s: f32, t: f32| {
            let a = f / 2;
            let (ua, va) = face_axes(a);
            let mut c = [0.0f32; 3];
            c[a] = if f.is_multiple_of(2) { 0.0 } else { n as f32 };
            c[ua] = (p % n as usize) as f32 + s;
            c[va] = (p / n as usize) as f32 + t;
            root_min + Vec3::from(c) * cell
        };
        let words: Vec<u32> = (0..ws)
            .into_par_iter()
            .map(|w| {
                let mut word = 0u32;
                for b in 0..32 {
                    let s = w * 32 + b;
                    if s >= count || !bit(&view.shafts()[..ws], s) {
                        continue;
                    }
                    let (fa, pa, fb, pb) = shaft_ends(n, s);
                    let all_hit = (0..9).all(|i| {
                        let j = 8 - i;
                        let a = point(fa, pa, SAMPLES[i % 3], SAMPLES[i / 3]);
                        let e = point(fb, pb, SAMPLES[j % 3], SAMPLES[j / 3]);
                        let ray = Ray {
                            origin: a,
                            dir: e - a,
                            tmin: 0.0,
                            tmax: 1.0,
                        };
                        tracer.any_hit(&ray).unwrap_or(false)
                    });
                    if all_hit {
                        word |= 1 << b;
                    }
                }
                word
            })
            .collect();
        SolidShafts {
            solid: words.iter().map(|w| w.count_ones() as usize).sum(),
            filled: view.shafts()[..ws]
                .iter()
                .map(|w| w.count_ones() as usize)
                .sum(),
            words,
        }
    }

    pub fn bytes(&self) -> usize {
        self.words.len() * 4
    }
}
