//! `lsbake`: bake a mesh into a `.lsb` asset; inspect or verify one.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use linespace::bake::{self, human_bytes, Params};
use linespace::format::{self, Asset};
use linespace::{tune, verify};

mod cli;
use cli::{clean_up_on_interrupt, emit, is_broken_pipe, spinner};

/// Bake a triangle mesh (OBJ, PLY, PLY.GZ, glTF, GLB) into a line-space asset.
#[derive(Parser)]
#[command(
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    bake: BakeArgs,
}

#[derive(Args)]
struct BakeArgs {
    /// The mesh to bake.
    #[arg(required = true)]
    mesh: Option<PathBuf>,
    /// Output file [default: the mesh's path with extension .lsb].
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Children per axis of each inner node (2..=16).
    #[arg(short, default_value_t = Params::default().n)]
    n: u32,
    /// Levels of inner nodes (1..=8; n^depth at most 2^20).
    #[arg(short, long, default_value_t = Params::default().depth)]
    depth: u32,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// No progress display.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Print an asset's header and sizes.
    Info {
        /// The baked asset (.lsb).
        file: PathBuf,
        /// Print as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Check an asset completely: checksum, every line-space bit, every leaf,
    /// and the tree rebuilt from the file's triangles (as much time and
    /// memory as the bake's tree phase).
    Verify {
        /// The baked asset (.lsb).
        file: PathBuf,
    },
    /// Bake a mesh at several n, d and trace the same rays through each
    /// (closest hits from six views, shadow rays from their hits; one thread,
    /// interleaved rounds): which setting is fastest for this mesh. The
    /// candidates' files stay in the temporary folder (TMPDIR) while it runs.
    Tune(TuneArgs),
}

#[derive(Args)]
struct TuneArgs {
    /// The mesh to bake.
    mesh: PathBuf,
    /// A setting to try, as N,D; repeatable [default: 4,3 5,3 6,3 7,3 8,2 10,2 12,2].
    #[arg(short, long = "candidate", value_name = "N,D", value_parser = parse_params)]
    candidate: Vec<Params>,
    /// Camera rays to trace instead of six views of the mesh: one per line,
    /// `ox oy oz dx dy dz [tmin tmax]` in the mesh's coordinates, as
    /// `lsrender rays` reads them (for a mesh seen from inside, say).
    #[arg(long, value_name = "FILE")]
    rays: Option<PathBuf>,
    /// Timing rounds; each candidate's best counts.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100))]
    rounds: u32,
    /// Trace the rays eight together, as `lsrender rays` does (and the
    /// renderer, for the camera rays of frames traced in full), and rank by
    /// that.
    #[arg(long)]
    together: bool,
    /// Print the results as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// No progress display.
    #[arg(short, long)]
    quiet: bool,
}

/// `N,D` as bake parameters, checked as a bake checks them.
fn parse_params(s: &str) -> Result<Params, String> {
    let (n, d) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected N,D (for example 6,3)"))?;
    let num = |x: &str, what: &str| {
        x.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{s}`: {what} `{x}` is not a whole number"))
    };
    let p = Params {
        n: num(n, "n")?,
        depth: num(d, "depth")?,
    };
    bake::check_params(p).map_err(|e| format!("`{s}`: {e}"))?;
    Ok(p)
}

fn main() -> ExitCode {
    cli::refuse_unknown_first_word("lsbake", &["info", "verify", "tune"]);
    let cli = Cli::parse();
    clean_up_on_interrupt();
    let result = match cli.command {
        Some(Command::Info { file, json }) => info(&file, json),
        Some(Command::Verify { file }) => verify_file(&file),
        Some(Command::Tune(a)) => run_tune(a),
        None => run_bake(cli.bake),
    };
    match result.and_then(|out| emit(&out)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lsbake: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn default_output(mesh: &Path) -> PathBuf {
    let name = mesh
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let lower = name.to_ascii_lowercase();
    let stem = [".ply.gz", ".obj", ".ply", ".gltf", ".glb"]
        .iter()
        .find(|e| lower.ends_with(*e))
        .map(|e| &name[..name.len() - e.len()])
        .unwrap_or(&name);
    mesh.with_file_name(format!("{stem}.lsb"))
}

fn run_tune(a: TuneArgs) -> Result<String> {
    let candidates = if a.candidate.is_empty() {
        tune::CANDIDATES.to_vec()
    } else {
        a.candidate
    };
    let bar = spinner(a.quiet);
    bar.set_message(format!("reading {}", a.mesh.display()));
    let mesh = linespace::mesh::load(&a.mesh)?;
    let text = match &a.rays {
        Some(f) => {
            Some(std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?)
        }
        None => None,
    };
    let rays = text
        .as_deref()
        .map_or(tune::Rays::SixViews, tune::Rays::Text);
    let dir = std::env::temp_dir();
    let r = tune::tune(
        &mesh,
        &candidates,
        rays,
        a.rounds as usize,
        a.together,
        &dir,
        &mut |step| bar.set_message(step.to_string()),
    )
    .map_err(|e| match (e, &a.rays) {
        (tune::TuneError::Ray { line, what }, Some(f)) => {
            anyhow::anyhow!("{}:{line}: {what}", f.display())
        }
        (tune::TuneError::NoRays, Some(f)) => anyhow::anyhow!("{}: no rays", f.display()),
        (e, _) => anyhow::Error::new(e).context(format!("tuning {}", a.mesh.display())),
    })?;
    bar.finish_and_clear();
    // Every candidate traces exactly, so all have the same hits.
    if r.trials.first().is_some_and(|t| t.camera_hits == 0) {
        eprintln!(
            "lsbake: warning: none of the {} camera rays{} hits {}: the ranking times rays that \
             miss, and there are no shadow rays{}",
            r.probe.camera_rays,
            a.rays
                .as_ref()
                .map_or(String::new(), |f| format!(" from {}", f.display())),
            a.mesh.display(),
            if a.rays.is_some() {
                " (rays are in the mesh's coordinates)"
            } else {
                ""
            }
        );
    }
    if a.json {
        let v = serde_json::json!({ "mesh": a.mesh, "tuning": r });
        return Ok(serde_json::to_string_pretty(&v)? + "\n");
    }
    let mut o = String::new();
    writeln!(
        o,
        "{}: {} camera rays ({}) and {} shadow rays, {}, one thread ({}), each pass the best of {} interleaved rounds",
        a.mesh.display(),
        r.probe.camera_rays,
        a.rays
            .as_ref()
            .map_or("six views".into(), |f| format!("from {}", f.display())),
        r.probe.shadow_rays,
        if r.probe.together {
            format!(
                "eight together ({} of {} in packets)",
                r.probe.packed,
                r.probe.camera_rays + r.probe.shadow_rays
            )
        } else {
            "one by one".to_string()
        },
        r.probe.isa,
        r.probe.rounds
    )?;
    writeln!(
        o,
        "  n, d   bake (s)        file   open (ms)   camera (Mrays/s)   shadow (Mrays/s)   time"
    )?;
    let fastest = r.trials.first().map_or(1.0, |t| t.probe_seconds);
    for t in &r.trials {
        writeln!(
            o,
            "{:>3}, {}   {:>8.3}  {:>10}   {:>9.3}   {:>16.2}   {:>16.2}   {:.2}",
            t.params.n,
            t.params.depth,
            t.bake_seconds,
            human_bytes(t.file_bytes),
            t.open_ms,
            t.camera_mrays,
            t.shadow_mrays,
            t.probe_seconds / fastest
        )?;
    }
    for s in &r.skipped {
        let p = s.params;
        writeln!(o, "  skipped n {}, d {}: {}", p.n, p.depth, s.reason)?;
    }
    if let Some(t) = r.trials.first() {
        writeln!(
            o,
            "fastest: lsbake {} -n {} -d {} (timings differ between runs by a few percent)",
            a.mesh.display(),
            t.params.n,
            t.params.depth
        )?;
    }
    Ok(o)
}

fn run_bake(a: BakeArgs) -> Result<String> {
    let mut o = String::new();
    let mesh_path = a.mesh.expect("clap requires the mesh");
    let params = Params {
        n: a.n,
        depth: a.depth,
    };
    bake::check_params(params)?;
    let out = a.output.unwrap_or_else(|| default_output(&mesh_path));
    if linespace::output::same_file(&mesh_path, &out) {
        bail!(
            "the output {} is the mesh itself; name another with -o",
            out.display()
        );
    }
    if !format::is_lsb_path(&out) && std::fs::metadata(&out).map_or(true, |m| m.is_file()) {
        eprintln!(
            "lsbake: warning: {} does not end in .lsb, and scenes open only .lsb paths as baked assets",
            out.display()
        );
    }
    // The output's temporary file first: a destination that cannot be
    // written fails before the bake.
    let pending = linespace::output::Pending::create(&out)
        .with_context(|| format!("writing {}", out.display()))?;
    let bar = spinner(a.quiet);
    bar.set_message(format!("reading {}", mesh_path.display()));
    let t = Instant::now();
    // Loading first refuses an unknown format before hashing reads it all.
    let mesh = linespace::mesh::load(&mesh_path)?;
    let source_hash = bake::source_hash(&mesh_path)
        .with_context(|| format!("reading {}", mesh_path.display()))?;
    let load_s = t.elapsed().as_secs_f64();
    let (bytes, report) = bake::bake(&mesh, params, source_hash, &mut |phase| {
        bar.set_message(phase.to_string())
    })
    .with_context(|| format!("baking {}", mesh_path.display()))?;
    pending
        .commit(&bytes)
        .with_context(|| format!("writing {}", out.display()))?;
    bar.finish_and_clear();
    if report.dropped_nonfinite > 0 {
        eprintln!(
            "lsbake: warning: {}: {} of {} triangles have a NaN or infinite coordinate and were left out",
            mesh_path.display(),
            report.dropped_nonfinite,
            report.source_triangles
        );
    }
    if a.json {
        let v = serde_json::json!({
            "mesh": mesh_path,
            "output": out,
            "load_seconds": load_s,
            "report": report,
        });
        return Ok(serde_json::to_string_pretty(&v)? + "\n");
    }
    let r = &report;
    writeln!(o, "{} -> {}", mesh_path.display(), out.display())?;
    writeln!(
        o,
        "  triangles   {} ({} kept, {} degenerate and {} non-finite dropped)",
        r.source_triangles, r.kept_triangles, r.dropped_degenerate, r.dropped_nonfinite
    )?;
    writeln!(o, "  n, depth    {}, {}", r.params.n, r.params.depth)?;
    for (l, (c, f)) in r
        .nodes_per_level
        .iter()
        .zip(&r.filled_shaft_ratio)
        .enumerate()
    {
        writeln!(
            o,
            "  level {l}     {c:>8} inner nodes, {:>5.1}% of shafts filled",
            f * 100.0
        )?;
    }
    writeln!(
        o,
        "  leaves      {} ({} triangle references)",
        r.leaves, r.leaf_refs
    )?;
    for (name, b) in &r.section_bytes {
        writeln!(o, "  {name:<12}{:>12}", human_bytes(*b))?;
    }
    writeln!(o, "  file        {:>12}", human_bytes(r.file_bytes))?;
    let s = &r.seconds;
    writeln!(o,
        "  seconds     load {load_s:.3}, prepare {:.3}, tree {:.3}, mask table {:.3}, line spaces {:.3}, serialise {:.3}; bake total {:.3}",
        s.prepare, s.tree, s.mask_table, s.line_spaces, s.serialize, s.total
    )?;
    Ok(o)
}

fn info(file: &Path, json: bool) -> Result<String> {
    let mut o = String::new();
    let t = Instant::now();
    let asset = Asset::open(file)?;
    let open_s = t.elapsed().as_secs_f64();
    let h = asset.header();
    let v = asset.view();
    let levels: Vec<u32> = v.levels().iter().map(|l| l.count).collect();
    let sections: Vec<(&str, u64)> = format::SECTION_NAMES
        .iter()
        .copied()
        .zip(h.sections.iter().map(|s| s.len))
        .collect();
    if json {
        let j = serde_json::json!({
            "file": file,
            "version": format!("{}.{}", h.version_major, h.version_minor),
            "n": h.n, "depth": h.depth,
            "root_min": h.root_min, "root_size": h.root_size,
            "bounds_min": h.bounds_min, "bounds_max": h.bounds_max,
            "frame_offset": h.frame_offset,
            "source_hash": hex(&h.source_hash),
            "triangles": h.triangle_count, "inner_nodes": h.inner_nodes,
            "nodes_per_level": levels, "leaves": h.leaves, "leaf_refs": h.leaf_refs,
            "sections": sections.iter().map(|(n, b)| serde_json::json!({"name": n, "bytes": b})).collect::<Vec<_>>(),
            "file_bytes": asset.bytes().len(),
            "open_seconds": open_s,
        });
        return Ok(serde_json::to_string_pretty(&j)? + "\n");
    }
    writeln!(
        o,
        "{}: linespace asset, format {}.{}",
        file.display(),
        h.version_major,
        h.version_minor
    )?;
    writeln!(o, "  n, depth      {}, {}", h.n, h.depth)?;
    writeln!(
        o,
        "  root          min {:?}, size {}",
        h.root_min, h.root_size
    )?;
    writeln!(
        o,
        "  bounds        {:?} .. {:?}",
        h.bounds_min, h.bounds_max
    )?;
    writeln!(o, "  frame offset  {:?}", h.frame_offset)?;
    writeln!(o, "  source hash   {}", hex(&h.source_hash))?;
    writeln!(o, "  triangles     {}", h.triangle_count)?;
    writeln!(o, "  inner nodes   {} per level {levels:?}", h.inner_nodes)?;
    writeln!(
        o,
        "  leaves        {} ({} triangle references)",
        h.leaves, h.leaf_refs
    )?;
    for (name, b) in sections {
        writeln!(o, "  {name:<14}{:>12}", human_bytes(b))?;
    }
    writeln!(
        o,
        "  file          {:>12}",
        human_bytes(asset.bytes().len() as u64)
    )?;
    writeln!(o, "  opened in     {:.3} ms", open_s * 1e3)?;
    Ok(o)
}

fn verify_file(file: &Path) -> Result<String> {
    let asset = Asset::open(file)?;
    let checks = verify::verify(&asset).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok(format!("{}: ok ({checks})\n", file.display()))
}

/// The source hash as the usual XXH3-128 hex string (it is stored little-endian).
fn hex(b: &[u8; 16]) -> String {
    format!("{:032x}", u128::from_le_bytes(*b))
}
