//! Finds the baked asset of a scene's mesh: a `.lsb` named in the scene, or
//! one baked from a source mesh and kept so the next run only maps it.
//!
//! A cached bake is valid when its header's source hash (XXH3-128 of the
//! source file's bytes), `n` and `depth` match. It lives beside the source as
//! `NAME.nNdD.lsb` (`NAME`: the source's file name), or, where that folder
//! cannot be written, in the user cache directory (`$XDG_CACHE_HOME/linespace`
//! or `~/.cache/linespace`) under a name that also carries a hash of the
//! source path.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};

use crate::bake::{self, Params};
use crate::format::Asset;

/// How an asset was obtained, for reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Origin {
    /// The file the scene names: a source mesh, or the `.lsb` itself.
    pub source: PathBuf,
    /// The `.lsb` file mapped.
    pub path: PathBuf,
    /// Seconds spent baking (0 when a valid file existed).
    pub bake_seconds: f64,
    /// Seconds spent hashing the source to check a cached bake.
    pub check_seconds: f64,
    /// Seconds to map and validate the file.
    pub open_seconds: f64,
    /// Source triangles with a NaN or infinite coordinate, left out of a
    /// bake made now (0 where a valid bake existed: that bake said so).
    pub dropped_nonfinite: usize,
}

/// The user cache directory, if the environment names one.
pub fn user_cache_dir() -> Option<PathBuf> {
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME").filter(|x| !x.is_empty()) {
        return Some(PathBuf::from(x).join("linespace"));
    }
    std::env::var_os("HOME")
        .filter(|h| !h.is_empty())
        .map(|h| PathBuf::from(h).join(".cache").join("linespace"))
}

/// The source hash of part `k` of a source whose hash is `hash`: XXH3-128
/// of `hash` followed by `k` as 8 little-endian bytes.
pub fn part_hash(hash: [u8; 16], k: usize) -> [u8; 16] {
    let mut bytes = [0u8; 24];
    bytes[..16].copy_from_slice(&hash);
    bytes[16..].copy_from_slice(&(k as u64).to_le_bytes());
    xxhash_rust::xxh3::xxh3_128(&bytes).to_le_bytes()
}

/// Opens `path` (a `.lsb`) or the cached bake of the source mesh `path` with
/// `params`, baking it first when no valid bake exists. `cache_dir` replaces
/// both default places. `on_bake` hears progress messages while baking.
pub fn resolve(
    path: &Path,
    params: Option<Params>,
    cache_dir: Option<&Path>,
    on_bake: &mut dyn FnMut(&str),
) -> Result<(Asset, Origin)> {
    resolve_part(
        path,
        None,
        params,
        cache_dir,
        &mut || Ok(crate::mesh::load(path)?),
        on_bake,
    )
}

/// As [`resolve`], for part `part` of a source holding several meshes (a
/// glTF mesh index), which `load` reads; cached as `STEM.meshK.nNdD.lsb`.
/// A part comes with the source's content hash ([`bake::source_hash`]),
/// which the caller computes once for all its parts; its bake carries
/// [`part_hash`], so one part's bake never stands in for another's.
pub fn resolve_part(
    path: &Path,
    part: Option<(usize, [u8; 16])>,
    params: Option<Params>,
    cache_dir: Option<&Path>,
    load: &mut dyn FnMut() -> Result<crate::mesh::TriMesh>,
    on_bake: &mut dyn FnMut(&str),
) -> Result<(Asset, Origin)> {
    if part.is_none() && crate::format::is_lsb_path(path) {
        let t = Instant::now();
        let asset = Asset::open(path)?;
        return Ok((
            asset,
            Origin {
                source: path.to_owned(),
                path: path.to_owned(),
                bake_seconds: 0.0,
                check_seconds: 0.0,
                open_seconds: t.elapsed().as_secs_f64(),
                dropped_nonfinite: 0,
            },
        ));
    }
    let params = params.unwrap_or_default();
    bake::check_params(params)?;
    let t = Instant::now();
    let hash = match part {
        Some((k, hash)) => part_hash(hash, k),
        None => bake::source_hash(path).with_context(|| format!("reading {}", path.display()))?,
    };
    let check_seconds = t.elapsed().as_secs_f64();
    let part = part.map(|(k, _)| k);
    let candidates = candidates(path, part, params, cache_dir);
    for c in &candidates {
        let t = Instant::now();
        // Anything but a valid regular file (a pipe too) is no bake.
        if let Ok(asset) = Asset::open(c) {
            let h = asset.header();
            if h.source_hash == hash && h.n == params.n && h.depth == params.depth {
                return Ok((
                    asset,
                    Origin {
                        source: path.to_owned(),
                        path: c.clone(),
                        bake_seconds: 0.0,
                        check_seconds,
                        open_seconds: t.elapsed().as_secs_f64(),
                        dropped_nonfinite: 0,
                    },
                ));
            }
        }
    }
    // The first place that can be written is found before the bake, so an
    // unwritable cache fails before the work. A place holding something
    // other than a regular file (a pipe, a device) is passed over.
    let mut errors = Vec::new();
    let mut place = None;
    for c in &candidates {
        if std::fs::metadata(c).is_ok_and(|m| !m.is_file()) {
            errors.push(format!("{}: not a regular file", c.display()));
            continue;
        }
        if read_only_folder(c) {
            errors.push(format!("{}: its folder is read-only", c.display()));
            continue;
        }
        match crate::output::Pending::create(c) {
            Ok(p) => {
                place = Some((c, p));
                break;
            }
            Err(e) => errors.push(format!("{}: {e}", c.display())),
        }
    }
    let Some((c, pending)) = place else {
        anyhow::bail!(
            "cannot cache a bake of {} anywhere ({}); pass a writable --cache-dir",
            path.display(),
            errors.join("; ")
        );
    };
    let t = Instant::now();
    let mesh = load()?;
    let what = match part {
        Some(k) => format!("{} mesh {k}", path.display()),
        None => path.display().to_string(),
    };
    on_bake(&format!(
        "baking {what} (n {}, depth {})",
        params.n, params.depth
    ));
    let (bytes, report) =
        bake::bake(&mesh, params, hash, on_bake).with_context(|| format!("baking {what}"))?;
    let bake_seconds = t.elapsed().as_secs_f64();
    pending
        .commit(&bytes)
        .with_context(|| format!("writing {}", c.display()))?;
    let t = Instant::now();
    let asset = Asset::open(c)?;
    Ok((
        asset,
        Origin {
            source: path.to_owned(),
            path: c.clone(),
            bake_seconds,
            check_seconds,
            open_seconds: t.elapsed().as_secs_f64(),
            dropped_nonfinite: report.dropped_nonfinite,
        },
    ))
}

/// Whether `path`'s folder exists and grants no one write permission: a
/// read-only folder (a shared data set) holds no bakes, even where the
/// process could write it anyway (as root).
fn read_only_folder(path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        let dir = dir.unwrap_or(Path::new("."));
        std::fs::metadata(dir).is_ok_and(|m| m.permissions().mode() & 0o222 == 0)
    }
    // Elsewhere a folder's read-only mark does not mean that (Windows
    // ignores it for folders): the write is tried.
    #[cfg(not(unix))]
    {
        let _ = path;
        false
    }
}

/// Where a bake of `source` with `params` may be cached, in the order tried.
fn candidates(
    source: &Path,
    part: Option<usize>,
    params: Params,
    cache_dir: Option<&Path>,
) -> Vec<PathBuf> {
    // The whole file name, so `bunny.obj` and `bunny.ply` never share a bake.
    let stem = source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
        + &part.map(|k| format!(".mesh{k}")).unwrap_or_default();
    let suffix = format!("n{}d{}.lsb", params.n, params.depth);
    let canonical = std::fs::canonicalize(source).unwrap_or_else(|_| source.to_owned());
    let path_hash = xxhash_rust::xxh3::xxh3_64(canonical.as_os_str().as_encoded_bytes());
    let in_cache = |dir: &Path| dir.join(format!("{stem}-{path_hash:016x}.{suffix}"));
    match cache_dir {
        Some(d) => vec![in_cache(d)],
        None => {
            let mut v = vec![source.with_file_name(format!("{stem}.{suffix}"))];
            v.extend(user_cache_dir().map(|d| in_cache(&d)));
            v
        }
    }
}
