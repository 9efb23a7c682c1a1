//! Choosing `n` and `d` for a mesh by measurement (`lsbake tune`): the best
//! setting depends on the mesh and the rays (the Stanford bunny traces 1.4×
//! faster at n 8, d 2 than at the thesis's 6, 3 from outside, the dragon
//! about alike at several), so each candidate is baked, opened from a file
//! and timed on the same probe rays, in interleaved rounds so that a slow
//! phase of the machine hits all alike.

use std::path::Path;
use std::time::{Duration, Instant};

use glam::Vec3;

use crate::bake::{self, Params};
use crate::format::Asset;
use crate::mesh::TriMesh;
use crate::probe;
use crate::rays::{parse_ray, RayLine};
use crate::trace::{Accel, Ray, Tracer};

/// The settings tried when none are given: resolutions `n^d` from 64 to 343.
pub const CANDIDATES: [Params; 7] = [
    Params { n: 4, depth: 3 },
    Params { n: 5, depth: 3 },
    Params { n: 6, depth: 3 },
    Params { n: 7, depth: 3 },
    Params { n: 8, depth: 2 },
    Params { n: 10, depth: 2 },
    Params { n: 12, depth: 2 },
];

/// Pixels of each of the six views of [`Rays::SixViews`].
const VIEW: (u32, u32) = (160, 120);

/// Opens timed per candidate (the median is reported).
const OPENS: usize = 11;

/// One candidate's measurements.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Trial {
    pub params: Params,
    pub bake_seconds: f64,
    pub file_bytes: u64,
    /// Median time to open the baked file (map and validate).
    pub open_ms: f64,
    /// Closest hits of the camera rays, one thread, best round.
    pub camera_mrays: f64,
    /// Any hits of the shadow rays, one thread, best round.
    pub shadow_mrays: f64,
    /// The best camera pass and the best shadow pass together (each the
    /// fastest of its rounds).
    pub probe_seconds: f64,
    /// Camera rays that hit (the same for every candidate: exact tracing).
    pub camera_hits: usize,
    /// Shadow rays that are blocked (the same for every candidate).
    pub shadow_blocked: usize,
}

/// The camera rays a tuning run traces.
pub enum Rays<'a> {
    /// Six views of the mesh from outside, 160×120 each.
    SixViews,
    /// Rays as `lsrender rays` reads them, one per line, in the mesh's
    /// coordinates (for meshes seen from inside, or a renderer's own rays).
    Text(&'a str),
}

#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("line {line}: {what}")]
    Ray { line: usize, what: String },
    #[error("no rays to trace")]
    NoRays,
    #[error("no candidate could be baked: {0}")]
    NothingBaked(String),
}

/// A candidate that could not be baked, and why.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Skipped {
    pub params: Params,
    pub reason: String,
}

/// The probe rays of a tuning run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Probe {
    pub camera_rays: usize,
    pub shadow_rays: usize,
    pub rounds: usize,
    /// [`crate::trace::walk_isa`].
    pub isa: &'static str,
    /// Whether the rays were traced eight together
    /// ([`Tracer::closest_hits`], [`Tracer::any_hits`]) rather than one by one.
    pub together: bool,
    /// Of the camera and shadow rays, how many went in packets (the rest,
    /// and all where the CPU lacks x86-64-v3, one by one).
    pub packed: usize,
}

/// What `lsbake tune` reports: the trials, fastest first, and the settings
/// that could not be baked, with the reason.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Tuning {
    pub probe: Probe,
    pub trials: Vec<Trial>,
    pub skipped: Vec<Skipped>,
}

/// Bakes `mesh` at each of `candidates` into files in `dir` (removed
/// afterwards) and measures them on camera `rays` (closest hits) and a
/// shadow ray from every hit to a light above the mesh (any hits), one by
/// one or, with `together`, eight together (the best setting may differ:
/// packets share the upper levels' walk).
pub fn tune(
    mesh: &TriMesh,
    candidates: &[Params],
    rays: Rays<'_>,
    rounds: usize,
    together: bool,
    dir: &Path,
    on_step: &mut dyn FnMut(&str),
) -> Result<Tuning, TuneError> {
    // A malformed ray file is refused before anything is baked.
    if let Rays::Text(text) = rays {
        parse_rays(text, [0.0; 3], None)?;
    }
    let rounds = rounds.max(1);
    let tmp = crate::output::TempDir::new_in(dir)?;
    let mut baked: Vec<Asset> = vec![];
    let mut trials: Vec<Trial> = vec![];
    let mut skipped = vec![];
    for &p in candidates {
        on_step(&format!("baking n {}, d {}", p.n, p.depth));
        let t = Instant::now();
        let bytes = match bake::bake(mesh, p, [0; 16], &mut |_| {}) {
            Ok((bytes, _)) => bytes,
            Err(e) => {
                skipped.push(Skipped {
                    params: p,
                    reason: e.to_string(),
                });
                continue;
            }
        };
        let bake_seconds = t.elapsed().as_secs_f64();
        let path = tmp.path().join(format!("n{}d{}.lsb", p.n, p.depth));
        crate::output::write(&path, &bytes)?;
        drop(bytes);
        let mut opens = vec![];
        let mut asset = None;
        for _ in 0..OPENS {
            let t = Instant::now();
            asset = Some(Asset::open(&path).map_err(std::io::Error::other)?);
            opens.push(t.elapsed().as_secs_f64() * 1e3);
        }
        opens.sort_by(f64::total_cmp);
        let asset = asset.expect("opened at least once");
        trials.push(Trial {
            params: p,
            bake_seconds,
            file_bytes: asset.bytes().len() as u64,
            open_ms: opens[OPENS / 2],
            camera_mrays: 0.0,
            shadow_mrays: 0.0,
            probe_seconds: 0.0,
            camera_hits: 0,
            shadow_blocked: 0,
        });
        baked.push(asset);
    }
    let Some(first) = baked.first() else {
        // Candidates refused for the same reason (most often the mesh's
        // own) are named together, the reason once.
        let mut why: Vec<(String, Vec<String>)> = Vec::new();
        for s in &skipped {
            let name = format!("{},{}", s.params.n, s.params.depth);
            match why.iter_mut().find(|(r, _)| *r == s.reason) {
                Some((_, names)) => names.push(name),
                None => why.push((s.reason.clone(), vec![name])),
            }
        }
        let why: Vec<String> = (why.iter())
            .map(|(reason, names)| format!("n,d {}: {reason}", names.join(" ")))
            .collect();
        return Err(TuneError::NothingBaked(why.join("; ")));
    };
    // Every bake of one mesh has the same bounds and frame, so one ray set
    // serves them all; the shadow rays leave the first one's exact hits.
    let h = first.header();
    let (lo, hi) = (Vec3::from(h.bounds_min), Vec3::from(h.bounds_max));
    let tracer = Tracer::new(first.view(), Accel::LineSpace);
    let camera = match rays {
        Rays::SixViews => probe::six_views(lo, hi, VIEW.0, VIEW.1),
        Rays::Text(text) => parse_rays(text, h.frame_offset, Some(&tracer))?,
    };
    let light = probe::light(lo, hi);
    let eps = h.root_size * 1e-4;
    let shadow: Vec<Ray> = camera
        .iter()
        .filter_map(|r| {
            let hit = tracer.closest_hit(r).ok()??;
            Some(probe::shadow_ray(r, hit.t, light, eps))
        })
        .collect();

    let mut best = vec![(Duration::MAX, Duration::MAX); baked.len()];
    // Sized before the timing, so that no round pays for their growth.
    let mut hits_out = Vec::with_capacity(camera.len());
    let mut blocked_out = Vec::with_capacity(shadow.len());
    let mut packed = 0;
    for round in 0..rounds {
        on_step(&format!("tracing, round {} of {rounds}", round + 1));
        for (k, a) in baked.iter().enumerate() {
            let t = Tracer::new(a.view(), Accel::LineSpace);
            hits_out.clear();
            blocked_out.clear();
            let start = Instant::now();
            let hits = if together {
                packed = t.closest_hits(&camera, &mut hits_out);
                hits_out.iter().filter(|h| matches!(h, Ok(Some(_)))).count()
            } else {
                (camera.iter())
                    .filter(|r| matches!(t.closest_hit(r), Ok(Some(_))))
                    .count()
            };
            let mid = Instant::now();
            let blocked = if together {
                packed += t.any_hits(&shadow, &mut blocked_out);
                blocked_out.iter().filter(|b| matches!(b, Ok(true))).count()
            } else {
                (shadow.iter())
                    .filter(|r| matches!(t.any_hit(r), Ok(true)))
                    .count()
            };
            let end = Instant::now();
            best[k].0 = best[k].0.min(mid - start);
            best[k].1 = best[k].1.min(end - mid);
            trials[k].camera_hits = hits;
            trials[k].shadow_blocked = blocked;
        }
    }
    let rate = |rays: usize, d: Duration| rays as f64 / d.as_secs_f64().max(1e-12) / 1e6;
    for (t, (c, s)) in trials.iter_mut().zip(&best) {
        t.camera_mrays = rate(camera.len(), *c);
        t.shadow_mrays = rate(shadow.len(), *s);
        t.probe_seconds = (*c + *s).as_secs_f64();
    }
    trials.sort_by(|a, b| a.probe_seconds.total_cmp(&b.probe_seconds));
    Ok(Tuning {
        probe: Probe {
            camera_rays: camera.len(),
            shadow_rays: shadow.len(),
            rounds,
            isa: crate::trace::walk_isa(),
            together,
            packed,
        },
        trials,
        skipped,
    })
}

/// The rays of `text` in the asset frame given by `offset`, each checked by
/// `tracer` if one is given (a ray it would refuse is an error here).
fn parse_rays(
    text: &str,
    offset: [f64; 3],
    tracer: Option<&Tracer<'_>>,
) -> Result<Vec<Ray>, TuneError> {
    let mut out = vec![];
    for (i, line) in text.lines().enumerate() {
        let bad = |what: String| TuneError::Ray { line: i + 1, what };
        if let RayLine::Ray(r) = parse_ray(line, offset).map_err(bad)? {
            if let Some(t) = tracer {
                t.closest_hit(&r).map_err(|e| bad(e.to_string()))?;
            }
            out.push(r);
        }
    }
    if out.is_empty() {
        return Err(TuneError::NoRays);
    }
    Ok(out)
}
