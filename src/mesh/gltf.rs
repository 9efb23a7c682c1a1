//! glTF 2.0 (`.gltf` with external or embedded buffers, and `.glb`).
//!
//! The default scene (else scene 0; else every mesh at identity) is flattened:
//! each primitive instance gets its own copy of the positions, transformed by the
//! node's world matrix, so triangle counts are instanced counts. Images are never
//! decoded, since only geometry is needed.

use std::path::Path;

use ::gltf::accessor::{DataType, Dimensions};
use ::gltf::mesh::{Mode, Semantic};
use ::gltf::{buffer, Document, Gltf, Mesh, Node, Primitive};
use glam::{DAffine3, DMat4, DQuat, DVec3, Vec3};

use super::{MeshError, TriMesh};

pub(super) fn load(path: &Path) -> Result<TriMesh, MeshError> {
    let (document, buffers) = read(path)?;
    let mut flattener = Flattener::new(path, &buffers);
    flattener.document(&document)?;
    flattener.finish()
}

/// The contents of the buffers that `path` (`.gltf` or `.glb`) keeps in
/// other files (relative or `file:` URIs), in buffer order: the geometry
/// depends on them as much as on the file, so the cache's content hash
/// covers them. Only the JSON is read (of a GLB, its first chunk) unless
/// such a buffer exists.
pub fn external_buffers(path: &Path) -> Result<Vec<Vec<u8>>, MeshError> {
    use std::io::Read;
    let io = |e| MeshError::io(path, e);
    let mut file = std::fs::File::open(path).map_err(io)?;
    // A GLB: a 12-byte header, then the JSON chunk's length, type and bytes.
    let mut head = Vec::with_capacity(20);
    (&mut file).take(20).read_to_end(&mut head).map_err(io)?;
    let json = if head.starts_with(b"glTF") {
        let bad = |what: &str| MeshError::parse(path, None, format!("invalid GLB: {what}"));
        if head.len() < 20 || head[16..20] != *b"JSON" {
            return Err(bad("no JSON chunk after the header"));
        }
        let len = u32::from_le_bytes([head[12], head[13], head[14], head[15]]) as u64;
        let mut json = Vec::new();
        file.take(len).read_to_end(&mut json).map_err(io)?;
        if json.len() as u64 != len {
            return Err(bad("the JSON chunk runs past the end of the file"));
        }
        json
    } else {
        file.read_to_end(&mut head).map_err(io)?;
        head
    };
    let external = |uri: &str| !uri.starts_with("data:");
    let root = ::gltf::json::Root::from_slice(&json)
        .map_err(|e| MeshError::parse(path, None, format!("invalid glTF: {e}")))?;
    if !root
        .buffers
        .iter()
        .any(|b| b.uri.as_deref().is_some_and(external))
    {
        return Ok(Vec::new());
    }
    let (document, buffers) = read(path)?;
    Ok(document
        .buffers()
        .zip(buffers)
        .filter(|(b, _)| matches!(b.source(), buffer::Source::Uri(u) if external(u)))
        .map(|(_, data)| data.0)
        .collect())
}

/// The little-endian word at byte `at` of `bytes`, if all four are there.
fn word(bytes: &[u8], at: usize) -> Option<usize> {
    let b = bytes.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize)
}

/// A binary glTF (`glTF` magic) that the gltf crate must not be given:
/// shorter than its header, or whose header gives a length too short for
/// one chunk (the crate subtracts the header's 12 bytes unchecked).
fn glb_bad_header(bytes: &[u8]) -> Option<String> {
    if !bytes.starts_with(b"glTF") {
        return None;
    }
    match word(bytes, 8) {
        None => Some(format!(
            "truncated GLB: {} bytes, less than its 12-byte header",
            bytes.len()
        )),
        Some(total) if total < 20 => Some(format!(
            "invalid GLB: its header gives a length of {total} bytes, less than a header and \
             one chunk's header (20)"
        )),
        Some(_) => None,
    }
}

/// Why the gltf crate could not read a binary glTF, where its own message
/// ("could not completely read the object") says nothing: a length in the
/// header or a chunk's that runs past the file's end. `None` otherwise.
fn glb_truncation(bytes: &[u8]) -> Option<String> {
    let (len, total) = (bytes.len(), word(bytes, 8)?);
    if !bytes.starts_with(b"glTF") {
        return None;
    }
    if total > len {
        return Some(format!(
            "truncated GLB: its header gives {total} bytes, the file has {len}"
        ));
    }
    let mut at = 12;
    while at < total {
        let (Some(size), Some(_)) = (word(bytes, at), word(bytes, at + 4)) else {
            return Some(format!(
                "truncated GLB: the chunk header at byte {at} is cut off at the file's end ({len})"
            ));
        };
        let end = at.saturating_add(8).saturating_add(size);
        if end > len {
            return Some(format!(
                "truncated GLB: the chunk at byte {at} gives {size} bytes, past the file's end at {len}"
            ));
        }
        at = end;
    }
    None
}

/// Reads and validates a glTF file and its buffers. Every error names `path`.
pub fn read(path: &Path) -> Result<(Document, Vec<buffer::Data>), MeshError> {
    // Read the file here so that every error from the gltf crate is about content.
    let bytes = std::fs::read(path).map_err(|e| MeshError::io(path, e))?;
    let invalid = |e: ::gltf::Error| {
        // The crate's validation errors already say "invalid glTF".
        let e = e.to_string();
        let e = e.strip_prefix("invalid glTF: ").unwrap_or(&e);
        MeshError::parse(path, None, format!("invalid glTF: {e}"))
    };
    if let Some(e) = glb_bad_header(&bytes) {
        return Err(MeshError::parse(path, None, e));
    }
    let Gltf { document, blob } = Gltf::from_slice_without_validation(&bytes).map_err(|e| {
        glb_truncation(&bytes).map_or_else(|| invalid(e), |why| MeshError::parse(path, None, why))
    })?;
    // gltf-json's validation indexes POSITION accessors unchecked (a panic on bad
    // input), so attribute accessor indices are checked before validating.
    let json = document.into_json();
    let accessor_count = json.accessors.len();
    let bad_attribute = json
        .meshes
        .iter()
        .flat_map(|m| &m.primitives)
        .flat_map(|p| p.attributes.values())
        .find(|a| a.value() >= accessor_count);
    if let Some(bad) = bad_attribute {
        return Err(MeshError::parse(
            path,
            None,
            format!("invalid glTF: attribute accessor {bad} does not exist"),
        ));
    }
    let document = Document::from_json(json).map_err(invalid)?;
    // The gltf crate percent-decodes relative URIs with an unwrap (a panic
    // on a bad escape): refuse those here.
    for b in document.buffers() {
        if let buffer::Source::Uri(uri) = b.source() {
            if !uri.contains(':') && urlencoding::decode(uri).is_err() {
                return Err(MeshError::parse(
                    path,
                    None,
                    format!("buffer {}: URI {uri:?} does not decode to UTF-8", b.index()),
                ));
            }
        }
    }
    let base = path.parent().unwrap_or(Path::new(""));
    // The gltf crate's error for a missing buffer file does not name it.
    for b in document.buffers() {
        if let buffer::Source::Uri(uri) = b.source().clone() {
            if let Some(name) = (!uri.contains(':'))
                .then(|| urlencoding::decode(uri).ok())
                .flatten()
            {
                let file = base.join(name.as_ref());
                if !file.is_file() {
                    return Err(MeshError::parse(
                        path,
                        None,
                        format!("buffer {}: {} is missing", b.index(), file.display()),
                    ));
                }
            }
        }
    }
    let buffers = ::gltf::import_buffers(&document, Some(base), blob)
        .map_err(|e| MeshError::parse(path, None, format!("loading buffers: {e}")))?;
    Ok((document, buffers))
}

/// Calls `f` with each mesh the file places and its world matrix: the
/// meshes of the default scene's (else scene 0's) nodes, once per
/// `EXT_mesh_gpu_instancing` instance where a node has them; in a file
/// without scenes, every mesh once at identity. Flattened meshes and scenes
/// place meshes alike.
pub fn walk_meshes(
    path: &Path,
    document: &Document,
    buffers: &[buffer::Data],
    f: &mut dyn FnMut(&Mesh, &DMat4) -> Result<(), MeshError>,
) -> Result<(), MeshError> {
    if document.scenes().next().is_none() {
        return document
            .meshes()
            .try_for_each(|mesh| f(&mesh, &DMat4::IDENTITY));
    }
    walk_nodes(path, document, &mut |node, world| {
        let Some(mesh) = node.mesh() else {
            return Ok(());
        };
        match gpu_instances(document, node, buffers).map_err(|e| MeshError::parse(path, None, e))? {
            Some(locals) => locals
                .into_iter()
                .try_for_each(|l| f(&mesh, &(*world * DMat4::from(l)))),
            None => f(&mesh, world),
        }
    })
}

/// Whether primitives of `mode` are triangles (not points or lines).
pub fn holds_triangles(mode: Mode) -> bool {
    matches!(
        mode,
        Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
    )
}

/// Mesh `index` of a read file on its own, in its own coordinates.
pub fn mesh(
    path: &Path,
    document: &Document,
    buffers: &[buffer::Data],
    index: usize,
) -> Result<TriMesh, MeshError> {
    let mesh = document
        .meshes()
        .nth(index)
        .ok_or_else(|| MeshError::parse(path, None, format!("no mesh {index}")))?;
    let mut flattener = Flattener::new(path, buffers);
    flattener.mesh(&mesh, &DMat4::IDENTITY)?;
    flattener.finish()
}

/// Calls `f` with every node of the default scene (else scene 0) and its
/// world matrix, parents first; a cyclic hierarchy is an error.
pub fn walk_nodes(
    path: &Path,
    document: &Document,
    f: &mut dyn FnMut(&Node, &DMat4) -> Result<(), MeshError>,
) -> Result<(), MeshError> {
    fn visit(
        path: &Path,
        node: &Node,
        parent: &DMat4,
        depth: usize,
        limit: usize,
        f: &mut dyn FnMut(&Node, &DMat4) -> Result<(), MeshError>,
    ) -> Result<(), MeshError> {
        // A path longer than the node count can only come from a cycle.
        if depth > limit {
            return Err(MeshError::parse(
                path,
                None,
                "node hierarchy contains a cycle",
            ));
        }
        let local = match node.transform() {
            ::gltf::scene::Transform::Matrix { matrix } => {
                DMat4::from_cols_array_2d(&matrix.map(|col| col.map(f64::from)))
            }
            ::gltf::scene::Transform::Decomposed {
                translation,
                rotation,
                scale,
            } => DMat4::from_scale_rotation_translation(
                Vec3::from(scale).as_dvec3(),
                unit_rotation(rotation).map_err(|e| {
                    MeshError::parse(path, None, format!("node {}: {e}", node.index()))
                })?,
                Vec3::from(translation).as_dvec3(),
            ),
        };
        let world = *parent * local;
        f(node, &world)?;
        node.children()
            .try_for_each(|c| visit(path, &c, &world, depth + 1, limit, f))
    }
    let limit = document.nodes().len();
    if let Some(scene) = document
        .default_scene()
        .or_else(|| document.scenes().next())
    {
        for node in scene.nodes() {
            visit(path, &node, &DMat4::IDENTITY, 0, limit, f)?;
        }
    }
    Ok(())
}

struct Flattener<'a> {
    path: &'a Path,
    buffers: &'a [buffer::Data],
    mesh: TriMesh,
    /// Primitives of points or lines, which hold no triangles.
    skipped: usize,
}

impl<'a> Flattener<'a> {
    fn new(path: &'a Path, buffers: &'a [buffer::Data]) -> Self {
        Flattener {
            path,
            buffers,
            mesh: TriMesh::default(),
            skipped: 0,
        }
    }

    /// The mesh; with no triangles, an error that says what was skipped.
    fn finish(self) -> Result<TriMesh, MeshError> {
        if self.mesh.triangles.is_empty() && self.skipped > 0 {
            return Err(self.err(format!(
                "no triangles: {} {} of points or lines, which hold none",
                self.skipped,
                if self.skipped == 1 {
                    "primitive"
                } else {
                    "primitives"
                }
            )));
        }
        Ok(self.mesh)
    }

    fn err(&self, message: String) -> MeshError {
        MeshError::parse(self.path, None, message)
    }

    /// Every mesh the file places, flattened ([`walk_meshes`]).
    fn document(&mut self, document: &Document) -> Result<(), MeshError> {
        let (path, buffers) = (self.path, self.buffers);
        walk_meshes(path, document, buffers, &mut |mesh, world| {
            self.mesh(mesh, world)
        })
    }

    fn mesh(&mut self, mesh: &Mesh, world: &DMat4) -> Result<(), MeshError> {
        mesh.primitives()
            .try_for_each(|p| self.primitive(mesh.index(), &p, world))
    }

    fn primitive(
        &mut self,
        mesh: usize,
        primitive: &Primitive,
        world: &DMat4,
    ) -> Result<(), MeshError> {
        let mode = primitive.mode();
        if !holds_triangles(mode) {
            self.skipped += 1;
            return Ok(());
        }
        let what = format!("mesh {mesh} primitive {}", primitive.index());
        let buffers = self.buffers;
        let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let position = primitive
            .get(&Semantic::Positions)
            .ok_or_else(|| self.err(format!("{what}: no POSITION attribute")))?;
        // The gltf crate's readers hit `unreachable!` on other types, and its
        // validation does not rule them out, so they are rejected here.
        if (position.data_type(), position.dimensions()) != (DataType::F32, Dimensions::Vec3) {
            return Err(self.err(format!("{what}: POSITION is not float VEC3")));
        }
        if let Some(indices) = primitive.indices() {
            if !matches!(
                indices.data_type(),
                DataType::U8 | DataType::U16 | DataType::U32
            ) || indices.dimensions() != Dimensions::Scalar
            {
                return Err(self.err(format!("{what}: indices are not unsigned scalars")));
            }
        }
        // The gltf crate's readers panic on a byte stride shorter than one
        // element (they split off `stride` bytes and read a whole element from
        // them), and its validation does not rule that out, so it is refused here.
        if short_stride(&position) || primitive.indices().is_some_and(|i| short_stride(&i)) {
            return Err(self.err(format!("{what}: byteStride shorter than one element")));
        }
        let count = position.count();
        let positions = reader
            .read_positions()
            .ok_or_else(|| self.err(format!("{what}: POSITION data missing")))?;
        let base = self.mesh.positions.len();
        if base + count > u32::MAX as usize {
            return Err(self.err("more than 2^32 vertices".into()));
        }
        self.mesh.positions.extend(positions.map(|p| {
            let p = world.transform_point3(DVec3::from(p.map(f64::from)));
            p.as_vec3().to_array()
        }));
        if self.mesh.positions.len() - base != count {
            return Err(self.err(format!("{what}: POSITION data shorter than its count")));
        }
        let indices: Vec<u32> = match (primitive.indices(), reader.read_indices()) {
            (Some(accessor), Some(read)) => {
                let indices: Vec<u32> = read.into_u32().collect();
                if indices.len() != accessor.count() {
                    return Err(self.err(format!("{what}: index data shorter than its count")));
                }
                if let Some(bad) = indices.iter().find(|&&i| i as usize >= count) {
                    return Err(self.err(format!(
                        "{what}: index {bad} out of range ({count} vertices)"
                    )));
                }
                indices
            }
            (Some(_), None) => return Err(self.err(format!("{what}: index data missing"))),
            (None, _) => (0..count as u32).collect(),
        };
        let n = indices.len();
        let corner = |i: usize| indices[i] + base as u32;
        let triangles: Box<dyn Iterator<Item = [u32; 3]>> = match mode {
            Mode::TriangleStrip => Box::new((0..n.saturating_sub(2)).map(|i| {
                // Odd strip triangles swap two corners to keep the winding.
                let odd = i % 2;
                [corner(i), corner(i + 1 + odd), corner(i + 2 - odd)]
            })),
            Mode::TriangleFan => {
                Box::new((1..n.saturating_sub(1)).map(|i| [corner(0), corner(i), corner(i + 1)]))
            }
            _ => {
                if !n.is_multiple_of(3) {
                    return Err(
                        self.err(format!("{what}: {n} triangle indices, not a multiple of 3"))
                    );
                }
                Box::new((0..n / 3).map(|t| [corner(3 * t), corner(3 * t + 1), corner(3 * t + 2)]))
            }
        };
        // A mirroring transform turns counter-clockwise into clockwise; undo that.
        let mirrored = world.determinant() < 0.0;
        self.mesh
            .triangles
            .extend(triangles.map(|[a, b, c]| if mirrored { [a, c, b] } else { [a, b, c] }));
        Ok(())
    }
}

/// Whether a view `accessor` reads (its own, or a sparse part's) has a byte
/// stride shorter than the element read through it.
fn short_stride(accessor: &::gltf::Accessor) -> bool {
    let short = |view: ::gltf::buffer::View, size: usize| view.stride().is_some_and(|s| s < size);
    accessor.view().is_some_and(|v| short(v, accessor.size()))
        || accessor.sparse().is_some_and(|s| {
            short(s.values().view(), accessor.size())
                || short(s.indices().view(), s.indices().index_type().size())
        })
}

/// The local transforms of `node`'s `EXT_mesh_gpu_instancing` instances
/// (rotations normalised), or `None` where it has none: scenes and
/// flattened meshes place a node's mesh once per transform.
fn gpu_instances(
    doc: &Document,
    node: &Node,
    buffers: &[buffer::Data],
) -> Result<Option<Vec<DAffine3>>, String> {
    let Some(ext) = node.extension_value("EXT_mesh_gpu_instancing") else {
        return Ok(None);
    };
    let data = |b: ::gltf::Buffer| buffers.get(b.index()).map(|d| &d.0[..]);
    let attrs = ext
        .get("attributes")
        .and_then(|a| a.as_object())
        .ok_or("EXT_mesh_gpu_instancing without attributes")?;
    let accessor = |name: &str| -> Result<Option<::gltf::Accessor>, String> {
        let Some(i) = attrs.get(name) else {
            return Ok(None);
        };
        let i = i
            .as_u64()
            .ok_or(format!("EXT_mesh_gpu_instancing {name} is not an index"))?;
        doc.accessors()
            .nth(i as usize)
            .map(Some)
            .ok_or(format!("EXT_mesh_gpu_instancing {name}: no accessor {i}"))
    };
    let vec3 = |name: &str| -> Result<Option<Vec<[f32; 3]>>, String> {
        let Some(a) = accessor(name)? else {
            return Ok(None);
        };
        check_float(&a, Dimensions::Vec3, name)?;
        ::gltf::accessor::Iter::<[f32; 3]>::new(a, data)
            .map(|it| Some(it.collect()))
            .ok_or(format!("EXT_mesh_gpu_instancing {name}: data missing"))
    };
    let t = vec3("TRANSLATION")?;
    let s = vec3("SCALE")?;
    let r: Option<Vec<[f32; 4]>> = match accessor("ROTATION")? {
        None => None,
        Some(a) => {
            check_float(&a, Dimensions::Vec4, "ROTATION")?;
            Some(
                ::gltf::accessor::Iter::<[f32; 4]>::new(a, data)
                    .ok_or("EXT_mesh_gpu_instancing ROTATION: data missing")?
                    .collect(),
            )
        }
    };
    let lens: Vec<usize> = [
        t.as_ref().map(Vec::len),
        s.as_ref().map(Vec::len),
        r.as_ref().map(Vec::len),
    ]
    .into_iter()
    .flatten()
    .collect();
    let count = lens.iter().copied().max().unwrap_or(0);
    if lens.iter().any(|&l| l != count) {
        return Err("EXT_mesh_gpu_instancing attributes differ in count".into());
    }
    Ok(Some(
        (0..count)
            .map(|i| {
                let tr = t
                    .as_ref()
                    .map_or(DVec3::ZERO, |v| Vec3::from(v[i]).as_dvec3());
                let sc = s
                    .as_ref()
                    .map_or(DVec3::ONE, |v| Vec3::from(v[i]).as_dvec3());
                let ro = match &r {
                    Some(v) => unit_rotation(v[i])
                        .map_err(|e| format!("EXT_mesh_gpu_instancing instance {i}: {e}"))?,
                    None => DQuat::IDENTITY,
                };
                Ok(DAffine3::from_scale_rotation_translation(sc, ro, tr))
            })
            .collect::<Result<_, String>>()?,
    ))
}

/// A glTF rotation (x, y, z, w) as a unit quaternion. glTF asks for unit
/// quaternions, but files carry them only to their writer's precision, and
/// a longer one would also scale: normalised, for nodes and GPU instances
/// alike. A zero or non-finite one is an error.
fn unit_rotation(q: [f32; 4]) -> Result<DQuat, String> {
    let d = DQuat::from_array(q.map(f64::from));
    if !(d.is_finite() && d.length() > 0.0) {
        return Err(format!("rotation {q:?} is not a rotation"));
    }
    Ok(d.normalize())
}

fn check_float(a: &::gltf::Accessor, dims: Dimensions, name: &str) -> Result<(), String> {
    if a.data_type() != DataType::F32 || a.dimensions() != dims || a.sparse().is_some() {
        return Err(format!(
            "EXT_mesh_gpu_instancing {name}: only dense float data is supported"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nodes and GPU instances share this: a long quaternion turns as its
    /// unit one does, a zero or non-finite one is refused.
    #[test]
    fn rotations_are_made_unit() {
        let h = std::f32::consts::FRAC_1_SQRT_2 * 2.0;
        let q = unit_rotation([0.0, 0.0, h, h]).unwrap();
        let p = q * DVec3::X;
        assert!((p - DVec3::Y).length() < 1e-6, "{p}");
        assert!((q.length() - 1.0).abs() < 1e-12);
        for bad in [
            [0.0; 4],
            [f32::NAN, 0.0, 0.0, 1.0],
            [f32::INFINITY, 0.0, 0.0, 1.0],
        ] {
            let e = unit_rotation(bad).unwrap_err();
            assert!(e.contains("is not a rotation"), "{e}");
        }
    }
}
