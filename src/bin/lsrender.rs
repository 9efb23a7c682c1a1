//! `lsrender`: trace rays against baked assets.

use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use linespace::format::Asset;
use linespace::rays::{parse_ray, RayLine};
use linespace::trace::{Accel, Tracer};

#[derive(Parser)]
#[command(version, about = "Trace rays against line-space assets")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Answer ray queries from stdin, one per line: `ox oy oz dx dy dz [tmin tmax]`
    /// (in the mesh's coordinates; tmin, tmax default to 0 and infinity). Prints
    /// `t prim u v` or `miss` per ray (`hit` or `miss` with --any-hit).
    Rays {
        /// A baked asset (.lsb).
        asset: PathBuf,
        /// Report whether anything is hit, not the closest hit.
        #[arg(long)]
        any_hit: bool,
        /// What answers the queries.
        #[arg(long, value_enum, default_value_t = AccelArg::Linespace)]
        accel: AccelArg,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum AccelArg {
    /// N-tree with line-space lookups.
    Linespace,
    /// The same N-tree without line-space lookups.
    Tree,
    /// Every triangle, no structure: the reference.
    Brute,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Rays {
            asset,
            any_hit,
            accel,
        } => rays(asset, any_hit, accel),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lsrender: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn rays(path: PathBuf, any_hit: bool, accel: AccelArg) -> Result<()> {
    let asset = Asset::open(&path)?;
    let view = asset.view();
    let accel = match accel {
        AccelArg::Linespace => Accel::LineSpace,
        AccelArg::Tree => Accel::Tree,
        AccelArg::Brute => Accel::Brute,
    };
    let tracer = Tracer::new(view, accel);
    let offset = view.header.frame_offset;
    let stdin = std::io::stdin().lock();
    let mut out = BufWriter::new(std::io::stdout().lock());
    for (i, line) in stdin.lines().enumerate() {
        let lineno = i + 1;
        let line = line.with_context(|| format!("stdin:{lineno}: reading"))?;
        let ray = match parse_ray(&line, offset) {
            Ok(RayLine::Blank) => continue,
            Ok(RayLine::Ray(r)) => r,
            Err(e) => bail!("stdin:{lineno}: {e}"),
        };
        if any_hit {
            let hit = tracer
                .any_hit(&ray)
                .map_err(|e| anyhow::anyhow!("stdin:{lineno}: {e}"))?;
            writeln!(out, "{}", if hit { "hit" } else { "miss" })?;
        } else {
            match tracer
                .closest_hit(&ray)
                .map_err(|e| anyhow::anyhow!("stdin:{lineno}: {e}"))?
            {
                Some(h) => writeln!(out, "{} {} {} {}", h.t, h.prim, h.u, h.v)?,
                None => writeln!(out, "miss")?,
            }
        }
    }
    out.flush()?;
    Ok(())
}
