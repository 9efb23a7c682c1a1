//! Bake, open and trace benchmarks on real meshes; prints Markdown tables.
//!
//! `cargo bench --bench lsbench` (all), `-- --quick` (bunny only, fewer settings).
//! Every ratio compares numbers measured in this run on this machine.

mod common;

use std::time::{Duration, Instant};

use glam::Vec3;
use linespace::bake::{self, human_bytes, Params};
use linespace::format::Asset;
use linespace::mesh;
use linespace::trace::{Accel, Ray, Tracer};
use rayon::prelude::*;

use common::data;
use linespace::probe;

/// Camera rays over a `w × h` image looking at the asset from the front.
fn camera_rays(a: &Asset, w: u32, h: u32) -> Vec<Ray> {
    let hd = a.header();
    probe::camera_rays(Vec3::from(hd.bounds_min), Vec3::from(hd.bounds_max), w, h)
}

/// Shadow rays from the camera rays' hit points towards a point light above,
/// left and behind the mesh, so that many are blocked (segments ending at the
/// light).
fn shadow_rays(a: &Asset, cam: &[Ray]) -> Vec<Ray> {
    let t = Tracer::new(a.view(), Accel::LineSpace);
    let hd = a.header();
    let lo = Vec3::from(hd.bounds_min);
    let hi = Vec3::from(hd.bounds_max);
    let light = probe::light(lo, hi);
    let eps = hd.root_size * 1e-4;
    cam.iter()
        .filter_map(|r| {
            Some(probe::shadow_ray(
                r,
                t.closest_hit(r).unwrap()?.t,
                light,
                eps,
            ))
        })
        .collect()
}

struct Rate {
    mrays: f64,
    hits: usize,
}

/// A query of one ray: hit or not.
type Query<'q> = &'q (dyn Fn(&Ray) -> bool + Sync);

/// Each query's best of five passes over `rays`, after a warm-up pass
/// each; the passes of the queries alternate, so that a burst of other
/// load on the machine slows them alike.
fn rates<const N: usize>(rays: &[Ray], queries: [Query; N], threads: bool) -> [Rate; N] {
    let run = |f: Query| -> (Duration, usize) {
        let t = Instant::now();
        let hits = if threads {
            rays.par_iter().filter(|r| f(r)).count()
        } else {
            rays.iter().filter(|r| f(r)).count()
        };
        (t.elapsed(), hits)
    };
    let mut best = [Duration::MAX; N];
    let mut hits = [0; N];
    for round in 0..6 {
        for (j, f) in queries.iter().enumerate() {
            let (d, h) = run(*f);
            if round > 0 {
                best[j] = best[j].min(d);
            }
            hits[j] = h;
        }
    }
    std::array::from_fn(|j| Rate {
        mrays: rays.len() as f64 / best[j].as_secs_f64() / 1e6,
        hits: hits[j],
    })
}

/// Mrays/s of the same number of closest-hit queries drawn three ways from
/// `rays`: in order (a camera's coherent stream), shuffled, and cycling
/// through 256 of them spread over the stream, whose data stay in the
/// caches. The gap between the
/// first and the last is time spent waiting on data that a small working
/// set keeps close. One thread; best of five interleaved passes.
fn cache_rates(t: &Tracer, rays: &[Ray]) -> [f64; 3] {
    let n = rays.len();
    let mut shuffled = rays.to_vec();
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    for i in (1..n).rev() {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        shuffled.swap(i, (s >> 33) as usize % (i + 1));
    }
    // 256 rays spread evenly over the stream, so that the cycle's rays do
    // the stream's work on average (a run of consecutive ones is a strip
    // of the image, whose rays may do more or less).
    let cycle: Vec<Ray> = (0..n).map(|i| rays[(i % 256) * n / 256]).collect();
    let sets = [rays, &shuffled[..], &cycle[..]];
    let mut best = [Duration::MAX; 3];
    for round in 0..6 {
        for (k, set) in sets.iter().enumerate() {
            let start = Instant::now();
            let hits = set
                .iter()
                .filter(|r| t.closest_hit(r).unwrap().is_some())
                .count();
            std::hint::black_box(hits);
            if round > 0 {
                best[k] = best[k].min(start.elapsed());
            }
        }
    }
    best.map(|d| n as f64 / d.as_secs_f64() / 1e6)
}

fn bake_row(name: &str, m: &mesh::TriMesh, p: Params, load_s: f64) -> Asset {
    let (bytes, r) = bake::bake(m, p, [0; 16], &mut |_| {}).unwrap();
    let s = &r.seconds;
    println!(
        "| {name} | {} | {}, {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | **{:.3}** | {} | {:?} |",
        r.kept_triangles,
        p.n,
        p.depth,
        load_s,
        s.tree,
        s.mask_table,
        s.line_spaces,
        s.serialize,
        s.total,
        human_bytes(r.file_bytes),
        r.nodes_per_level
    );
    Asset::from_bytes(&bytes).unwrap()
}

/// Open times in ms: the median and the largest of 21 with the file in the
/// page cache, and, where the system can drop a file's pages (Linux), the
/// median of 7 opens each after its pages were dropped (from the disk; the
/// file lies under the target folder, not in a temporary folder that may be
/// a RAM disk, but a hypervisor's cache may still make it fast).
fn open_time(a: &Asset) -> (f64, f64, Option<f64>) {
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let path = dir.path().join("bench.lsb");
    linespace::output::write(&path, a.bytes()).unwrap();
    let open = || {
        let t = Instant::now();
        let a = Asset::open(&path).unwrap();
        std::hint::black_box(&a);
        t.elapsed().as_secs_f64() * 1e3
    };
    let mut times: Vec<f64> = (0..21).map(|_| open()).collect();
    times.sort_by(f64::total_cmp);
    #[cfg(target_os = "linux")]
    let cold = {
        use std::os::fd::AsRawFd;
        let f = std::fs::File::open(&path).unwrap();
        f.sync_all().unwrap();
        let mut cold: Vec<f64> = Vec::new();
        for _ in 0..7 {
            // SAFETY: a valid descriptor; advice changes no memory of ours.
            let r = unsafe { libc::posix_fadvise(f.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
            if r != 0 {
                break;
            }
            cold.push(open());
        }
        cold.sort_by(f64::total_cmp);
        (cold.len() == 7).then(|| cold[3])
    };
    #[cfg(not(target_os = "linux"))]
    let cold = None;
    (times[10], times[20], cold)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    println!(
        "## Bake (seconds; {} threads)\n",
        rayon::current_num_threads()
    );
    println!("| mesh | triangles | n, d | load | tree | mask table | line spaces | serialise | bake total | file | inner nodes per level |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let t = Instant::now();
    let bunny = mesh::load(&data("stanford-bunny.obj")).unwrap();
    let bunny_load = t.elapsed().as_secs_f64();
    let mut assets = vec![];
    let settings: &[Params] = if quick {
        &[Params { n: 6, depth: 3 }]
    } else {
        &[
            Params { n: 6, depth: 3 },
            Params { n: 4, depth: 3 },
            Params { n: 8, depth: 2 },
            Params { n: 10, depth: 2 },
        ]
    };
    for &p in settings {
        assets.push((
            format!("bunny n{} d{}", p.n, p.depth),
            bake_row("bunny", &bunny, p, bunny_load),
        ));
    }
    if !quick {
        let t = Instant::now();
        let dragon = mesh::load(&data("dragon_vrip.ply.gz")).unwrap();
        let load = t.elapsed().as_secs_f64();
        for p in [
            Params { n: 6, depth: 3 },
            Params { n: 4, depth: 3 },
            Params { n: 8, depth: 2 },
        ] {
            let a = bake_row("dragon", &dragon, p, load);
            if p.n == 6 {
                assets.push(("dragon n6 d3".into(), a));
            }
        }
    }
    println!("\n## Open (mmap + validation), milliseconds\n");
    println!("| asset | file | median | max of 21 | pages dropped first (median of 7) |");
    println!("|---|---|---|---|---|");
    for (name, a) in &assets {
        let (med, max, cold) = open_time(a);
        println!(
            "| {name} | {} | {med:.3} | {max:.3} | {} |",
            human_bytes(a.bytes().len() as u64),
            cold.map_or("n/a".into(), |c| format!("{c:.3}"))
        );
    }
    println!("\n## Rays (Mrays/s; camera 640×480 closest hit, shadow rays any hit)\n");
    println!(
        "Line space: walks {}. Baseline: the same walk compiled for the build's target only, as on a CPU without AVX2 (where this one lacks it, the same code).\n",
        linespace::trace::walk_isa()
    );
    println!(
        "| asset | rays | threads | line space | tree only | brute force | line space / tree | line space, baseline | line space / baseline |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, a) in &assets {
        let cam = camera_rays(a, 640, 480);
        let shadow = shadow_rays(a, &cam);
        let v = a.view();
        let ls = Tracer::new(v, Accel::LineSpace);
        let tree = Tracer::new(v, Accel::Tree);
        let brute = Tracer::new(v, Accel::Brute);
        let base = Tracer::new(v, Accel::LineSpace).baseline_isa();
        for (kind, rays, any) in [("camera", &cam, false), ("shadow", &shadow, true)] {
            let q = |t: &Tracer, r: &Ray| {
                if any {
                    t.any_hit(r).unwrap()
                } else {
                    t.closest_hit(r).unwrap().is_some()
                }
            };
            for threads in [false, true] {
                let [a, b, c] = rates(
                    rays,
                    [&|r| q(&ls, r), &|r| q(&tree, r), &|r| q(&base, r)],
                    threads,
                );
                assert_eq!(a.hits, b.hits, "line space and tree disagree");
                assert_eq!(a.hits, c.hits, "the two instruction sets disagree");
                let brute_s = if threads {
                    "".to_string()
                } else {
                    // Brute force on a sample of the same rays.
                    let sample: Vec<Ray> = rays
                        .iter()
                        .step_by((rays.len() / 300).max(1))
                        .copied()
                        .collect();
                    let [b] = rates(&sample, [&|r| q(&brute, r)], false);
                    let l = sample.iter().filter(|r| q(&ls, r)).count();
                    assert_eq!(
                        l, b.hits,
                        "line space and brute force disagree on the sample"
                    );
                    format!("{:.4}", b.mrays)
                };
                println!(
                    "| {name} | {kind} ({}, {} hit) | {} | **{:.2}** | {:.2} | {brute_s} | {:.2} | {:.2} | {:.2} |",
                    rays.len(),
                    a.hits,
                    if threads {
                        rayon::current_num_threads()
                    } else {
                        1
                    },
                    a.mrays,
                    b.mrays,
                    a.mrays / b.mrays,
                    c.mrays,
                    a.mrays / c.mrays
                );
            }
        }
    }

    println!(
        "\n## Where the data come from (Mrays/s; camera rays that hit, closest hit, one thread)\n"
    );
    println!(
        "The same queries in order, shuffled, and cycling through 256 rays whose data stay in the caches; the last column is the share of the stream's time that the cycle does not spend.\n"
    );
    println!(
        "| asset | rays | in order | shuffled | 256-ray cycle | cycle / in order | time waiting |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, a) in &assets {
        let t = Tracer::new(a.view(), Accel::LineSpace);
        let hits: Vec<Ray> = camera_rays(a, 640, 480)
            .into_iter()
            .filter(|r| t.closest_hit(r).unwrap().is_some())
            .collect();
        let [ord, shuf, cyc] = cache_rates(&t, &hits);
        println!(
            "| {name} | {} | {ord:.2} | {shuf:.2} | {cyc:.2} | {:.2} | {:.0}% |",
            hits.len(),
            cyc / ord,
            100.0 * (1.0 - ord / cyc)
        );
    }
}
