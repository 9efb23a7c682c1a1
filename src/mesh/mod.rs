//! Triangle meshes and their loaders (OBJ, PLY, glTF/GLB).
//!
//! A loader returns every triangle of the source in source order (polygons are
//! fanned into triangles); nothing is dropped here. Dropping degenerate and
//! non-finite triangles is the baker's job, so that triangle indices reported by
//! the tracer always mean "index in the loaded source order".

use std::path::{Path, PathBuf};

pub mod generate;
pub mod gltf;
mod obj;
mod ply;

/// An indexed triangle mesh in source order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Each triangle's three corners as nine coordinates (what a bake
    /// reads); not finite where an index is out of range, so that a bake
    /// drops such a triangle as it drops any non-finite one.
    pub fn corners(&self) -> Vec<[f32; 9]> {
        use rayon::prelude::*;
        self.triangles
            .par_iter()
            .map(|t| {
                let mut out = [f32::NAN; 9];
                for (k, &i) in t.iter().enumerate() {
                    if let Some(p) = self.positions.get(i as usize) {
                        out[3 * k..3 * k + 3].copy_from_slice(p);
                    }
                }
                out
            })
            .collect()
    }
}

/// Why a mesh could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    #[error("reading {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A syntax or consistency error; `line` is 1-based where the format has lines.
    #[error("{path}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        path: PathBuf,
        line: Option<usize>,
        message: String,
    },
    #[error("{path}: unsupported mesh format (expected .obj, .ply, .ply.gz, .gltf or .glb)")]
    UnsupportedFormat { path: PathBuf },
}

impl MeshError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        MeshError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    fn parse(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        MeshError::Parse {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}

/// The file name in lower case (extensions are matched case-insensitively).
fn lower_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Whether `path` names a glTF file (`.gltf` or `.glb`).
pub fn is_gltf(path: &Path) -> bool {
    let name = lower_name(path);
    name.ends_with(".gltf") || name.ends_with(".glb")
}

/// Whether `path` names a mesh that only `lsbake` and scenes read (`.obj`,
/// `.ply`, `.ply.gz`; glTF files are scenes too).
pub fn is_mesh_only(path: &Path) -> bool {
    let name = lower_name(path);
    [".obj", ".ply", ".ply.gz"]
        .iter()
        .any(|e| name.ends_with(e))
}

/// Loads a mesh, choosing the loader by file extension (case-insensitive).
pub fn load(path: &Path) -> Result<TriMesh, MeshError> {
    let name = lower_name(path);
    if name.ends_with(".obj") {
        obj::load(path)
    } else if name.ends_with(".ply") {
        ply::load(path, false)
    } else if name.ends_with(".ply.gz") {
        ply::load(path, true)
    } else if is_gltf(path) {
        gltf::load(path)
    } else {
        Err(MeshError::UnsupportedFormat {
            path: path.to_path_buf(),
        })
    }
}

/// Opens `path` for buffered streaming reads.
fn open(path: &Path) -> Result<std::io::BufReader<std::fs::File>, MeshError> {
    let file = std::fs::File::open(path).map_err(|e| MeshError::io(path, e))?;
    Ok(std::io::BufReader::with_capacity(1 << 16, file))
}

/// Appends the fan (0,1,2),(0,2,3),... of a polygon given by its vertex indices.
fn fan(polygon: &[u32], out: &mut Vec<[u32; 3]>) {
    if let Some((&first, rest)) = polygon.split_first() {
        out.extend(rest.windows(2).map(|w| [first, w[0], w[1]]));
    }
}

/// Splits off the next whitespace-separated token of `line` starting at `*pos`.
fn next_token<'a>(line: &'a [u8], pos: &mut usize) -> Option<&'a [u8]> {
    let start = *pos + line[*pos..].iter().position(|b| !b.is_ascii_whitespace())?;
    let len = line[start..]
        .iter()
        .position(|b| b.is_ascii_whitespace())
        .unwrap_or(line.len() - start);
    *pos = start + len;
    Some(&line[start..start + len])
}

/// Parses an ASCII number token without allocating.
fn parse_num<T: std::str::FromStr>(token: &[u8]) -> Option<T> {
    std::str::from_utf8(token).ok()?.parse().ok()
}

/// Shows a token in an error message, lossily and briefly.
fn show(token: &[u8]) -> String {
    let text = String::from_utf8_lossy(&token[..token.len().min(40)]);
    format!("{text:?}")
}
