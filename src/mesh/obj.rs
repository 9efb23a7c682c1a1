//! Wavefront OBJ: a small streaming parser.
//!
//! Written here rather than taken from `tobj` because errors must name the
//! 1-based line, and only positions and faces are needed. All groups and objects
//! are concatenated; texture coordinates, normals and materials are ignored (a
//! missing `.mtl` file is never opened, so never an error).

use std::io::BufRead;
use std::path::Path;

use super::{fan, next_token, parse_num, show, MeshError, TriMesh};

/// Statements of the OBJ specification that carry nothing a triangle mesh needs.
const IGNORED: &[&[u8]] = &[
    b"vt",
    b"vn",
    b"vp",
    b"l",
    b"p",
    b"g",
    b"o",
    b"s",
    b"mg",
    b"usemtl",
    b"mtllib",
    b"maplib",
    b"usemap",
    b"cstype",
    b"deg",
    b"bmat",
    b"step",
    b"curv",
    b"curv2",
    b"surf",
    b"parm",
    b"trim",
    b"hole",
    b"scrv",
    b"sp",
    b"end",
    b"con",
    b"bevel",
    b"c_interp",
    b"d_interp",
    b"lod",
    b"shadow_obj",
    b"trace_obj",
    b"ctech",
    b"stech",
    b"call",
    b"csh",
];

pub(super) fn load(path: &Path) -> Result<TriMesh, MeshError> {
    parse(super::open(path)?, path)
}

fn parse(mut reader: impl BufRead, path: &Path) -> Result<TriMesh, MeshError> {
    let mut mesh = TriMesh::default();
    let mut line = Vec::new();
    let mut polygon = Vec::new();
    let mut line_no = 0;
    loop {
        line.clear();
        let start_line = line_no + 1;
        // Join lines continued with a trailing backslash; errors name the first.
        loop {
            let n = reader
                .read_until(b'\n', &mut line)
                .map_err(|e| MeshError::io(path, e))?;
            if n == 0 {
                break;
            }
            line_no += 1;
            while line.last().is_some_and(|b| b.is_ascii_whitespace()) {
                line.pop();
            }
            if line.last() != Some(&b'\\') {
                break;
            }
            line.pop();
            line.push(b' ');
        }
        if line_no < start_line {
            return Ok(mesh);
        }
        let content = match line.iter().position(|&b| b == b'#') {
            Some(hash) => &line[..hash],
            None => &line[..],
        };
        let err = |message: String| MeshError::parse(path, Some(start_line), message);
        let mut pos = 0;
        let Some(keyword) = next_token(content, &mut pos) else {
            continue;
        };
        match keyword {
            b"v" => {
                let mut xyz = [0.0f32; 3];
                for c in &mut xyz {
                    let token = next_token(content, &mut pos)
                        .ok_or_else(|| err("vertex with fewer than 3 coordinates".into()))?;
                    *c = parse_num(token)
                        .ok_or_else(|| err(format!("bad vertex coordinate {}", show(token))))?;
                }
                mesh.positions.push(xyz);
            }
            b"f" | b"fo" => {
                let count = mesh.positions.len();
                if count > u32::MAX as usize {
                    return Err(err("more than 2^32 vertices".into()));
                }
                polygon.clear();
                while let Some(token) = next_token(content, &mut pos) {
                    polygon.push(resolve_index(token, count).map_err(err)?);
                }
                if polygon.len() < 3 {
                    return Err(err(format!(
                        "face with {} vertices (at least 3 needed)",
                        polygon.len()
                    )));
                }
                fan(&polygon, &mut mesh.triangles);
            }
            k if IGNORED.contains(&k) => {}
            k => return Err(err(format!("unknown statement {}", show(k)))),
        }
    }
}

/// Turns one face vertex (`v`, `v/vt`, `v//vn` or `v/vt/vn`; negative means
/// relative to the end) into a 0-based position index checked against the
/// `count` vertices defined so far.
fn resolve_index(token: &[u8], count: usize) -> Result<u32, String> {
    let v = token.split(|&b| b == b'/').next().unwrap_or(token);
    let index: i64 = parse_num(v).ok_or_else(|| format!("bad face vertex {}", show(token)))?;
    let resolved = if index > 0 {
        index - 1
    } else if index < 0 {
        count as i64 + index
    } else {
        return Err("face index 0 is invalid (OBJ indices start at 1)".into());
    };
    if (0..count as i64).contains(&resolved) {
        Ok(resolved as u32)
    } else {
        Err(format!(
            "face index {index} out of range ({count} vertices so far)"
        ))
    }
}
