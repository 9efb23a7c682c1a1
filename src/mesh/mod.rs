//! Triangle meshes and their loaders (OBJ, PLY, glTF/GLB).
//!
//! A loader returns every triangle of the source in source order (polygons are
//! fanned into triangles); nothing is dropped here. Dropping degenerate and
//! non-finite triangles is the baker's job, so that triangle indices reported by
//! the tracer always mean "index in the loaded source order".

use std::path::{Path, PathBuf};

/// An indexed triangle mesh in source order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// Why a mesh could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    #[error("{path}: {source}")]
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

/// Loads a mesh, choosing the loader by file extension.
pub fn load(path: &Path) -> Result<TriMesh, MeshError> {
    let _ = path;
    todo!("mesh loaders")
}
