//! The `.lsb` file: a fixed 256-byte header followed by an rkyv archive of
//! [`AssetData`]. `format-spec/lsb-v1.md` is the normative description.
//!
//! The records defined here are the only definition of the baked data: the baker
//! fills them, the CPU tracer reads them in place from the mapped file, and a GPU
//! can take the section byte ranges named in the header as storage buffers.

use std::fs::File;
use std::path::{Path, PathBuf};

use bytemuck::{Pod, Zeroable};
use rkyv::{rancor, Archive, Deserialize, Serialize};

use crate::linespace::shaft_words;

#[cfg(not(target_endian = "little"))]
compile_error!("linespace reads .lsb files in place and supports little-endian targets only");

/// File magic: PNG-style, so text-mode transfers and truncation at the first
/// bytes are caught.
pub const MAGIC: [u8; 8] = *b"\x89LSB\r\n\x1a\n";
pub const VERSION_MAJOR: u16 = 1;
pub const VERSION_MINOR: u16 = 0;
pub const BYTE_ORDER: u32 = 0x0A0B_0C0D;
pub const HEADER_SIZE: usize = 256;
/// Deepest tree a file may hold (the tracer's traversal stack is this deep).
pub const MAX_DEPTH: u32 = 8;
pub const MIN_N: u32 = 2;
pub const MAX_N: u32 = 16;
/// Largest leaf grid resolution per axis, `n^depth`.
pub const MAX_RESOLUTION: u64 = 1 << 20;

/// One contiguous array inside the file, in bytes from the start of the file.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Section {
    pub offset: u64,
    pub len: u64,
}

/// Names of the header's sections, in order.
pub const SECTION_NAMES: [&str; 6] = [
    "children",
    "occupancy",
    "shafts",
    "leaf_offsets",
    "leaf_tris",
    "triangles",
];

/// The fixed header. All fields little-endian; see the spec for each one.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Header {
    pub magic: [u8; 8],
    pub version_major: u16,
    pub version_minor: u16,
    pub byte_order: u32,
    pub header_size: u32,
    pub flags: u32,
    pub n: u32,
    pub depth: u32,
    /// Root cube, local frame.
    pub root_min: [f32; 3],
    pub root_size: f32,
    /// Bounds of the kept triangles, local frame.
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    /// Source-frame position of the local origin: `source = local + frame_offset`.
    pub frame_offset: [f64; 3],
    /// xxh3-128 of the source file's bytes, for glTF followed by the buffers
    /// it keeps in other files (little-endian).
    pub source_hash: [u8; 16],
    /// Triangles in the source, dropped ones included.
    pub triangle_count: u32,
    pub inner_nodes: u32,
    pub leaves: u32,
    pub leaf_refs: u32,
    pub archive_offset: u64,
    pub archive_len: u64,
    /// xxh3-64 of the archive bytes; checked by `verify`, not by `open`.
    pub archive_hash: u64,
    pub sections: [Section; 6],
    /// xxh3-64 of header bytes 0..248.
    pub header_hash: u64,
}

const _: () = assert!(std::mem::size_of::<Header>() == HEADER_SIZE);

impl Header {
    pub fn occupancy_words(&self) -> usize {
        occupancy_words(self.n)
    }
    pub fn shaft_words(&self) -> usize {
        shaft_words(self.n)
    }
    fn hash(&self) -> u64 {
        xxhash_rust::xxh3::xxh3_64(&bytemuck::bytes_of(self)[..HEADER_SIZE - 8])
    }
}

/// Occupancy words per inner node: one bit per child.
pub const fn occupancy_words(n: u32) -> usize {
    ((n * n * n) as usize).div_ceil(32)
}

/// 32 children of an inner node: `bits` has bit `c % 32` set when child `c` is
/// filled; `rank` counts the filled children in the node's earlier words, so a
/// filled child's index is `children[node] + rank + popcount(bits & ((1 << b) - 1))`.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub struct OccWord {
    pub bits: u32,
    pub rank: u32,
}

/// The inner nodes of one level: `first .. first + count` (breadth-first order).
#[derive(Archive, Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub struct LevelRange {
    pub first: u32,
    pub count: u32,
}

/// Everything baked for one mesh. Inner nodes are numbered breadth-first; node
/// `i` owns `occupancy[i·W_o ..][..W_o]` and `shafts[i·W_s ..][..W_s]`.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct AssetData {
    pub levels: Vec<LevelRange>,
    /// Per inner node, the index of its first filled child: an inner node of the
    /// next level, or a leaf for nodes of the last level.
    pub children: Vec<u32>,
    pub occupancy: Vec<OccWord>,
    pub shafts: Vec<u32>,
    /// Leaf `k` holds `leaf_tris[leaf_offsets[k] .. leaf_offsets[k + 1]]`.
    pub leaf_offsets: Vec<u32>,
    pub leaf_tris: Vec<u32>,
    /// Per source triangle, its three vertices in the local frame; dropped
    /// (degenerate or non-finite) triangles are zero and never referenced.
    pub triangles: Vec<[f32; 9]>,
}

impl AssetData {
    /// `header` with this data's counts filled in, as a file records them.
    pub fn counted(&self, mut header: Header) -> Header {
        header.triangle_count = self.triangles.len() as u32;
        header.inner_nodes = self.children.len() as u32;
        header.leaves = self.leaf_offsets.len().saturating_sub(1) as u32;
        header.leaf_refs = self.leaf_tris.len() as u32;
        header
    }

    /// Bytes of the six section arrays, in [`SECTION_NAMES`] order (their
    /// lengths in a file's section table).
    pub fn section_bytes(&self) -> [u64; 6] {
        fn len<T>(v: &[T]) -> u64 {
            std::mem::size_of_val(v) as u64
        }
        [
            len(&self.children),
            len(&self.occupancy),
            len(&self.shafts),
            len(&self.leaf_offsets),
            len(&self.leaf_tris),
            len(&self.triangles),
        ]
    }

    /// The arrays where they lie, as [`Asset::view`] reads an archive's: an
    /// asset baked in memory (the global baseline) is walked without being
    /// archived, so without the archive's size limit. Only for the baker's
    /// own arrays (see [`AssetView`]), which it checks.
    pub(crate) fn view<'a>(&'a self, header: &'a Header, words: NodeWords) -> AssetView<'a> {
        AssetView {
            header,
            levels: &self.levels,
            children: &self.children,
            occupancy: &self.occupancy,
            shafts: &self.shafts,
            leaf_offsets: &self.leaf_offsets,
            leaf_tris: &self.leaf_tris,
            triangles: &self.triangles,
            words,
        }
    }
}

/// Why a file could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    #[error("reading {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a linespace asset (bad magic number)")]
    NotLinespace { path: PathBuf },
    #[error("{path}: format version {major}.{minor} is not supported (this build reads {VERSION_MAJOR}.x)")]
    UnsupportedVersion {
        path: PathBuf,
        major: u16,
        minor: u16,
    },
    #[error("{path}: truncated: {what}")]
    Truncated { path: PathBuf, what: String },
    #[error("{path}: corrupt: {what}")]
    Corrupt { path: PathBuf, what: String },
}

/// Bytes an asset lives in: a read-only map of its file, or memory.
enum Backing {
    Mapped(memmap2::Mmap),
    Owned(rkyv::util::AlignedVec<16>),
}

impl Backing {
    fn bytes(&self) -> &[u8] {
        match self {
            Backing::Mapped(m) => m,
            Backing::Owned(v) => v,
        }
    }
}

/// An opened, validated asset.
pub struct Asset {
    backing: Backing,
    /// Private, so that it cannot be changed to disagree with the arrays it
    /// describes (their checks assumed it).
    header: Header,
    words: NodeWords,
}

impl std::fmt::Debug for Asset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Asset")
            .field("bytes", &self.bytes().len())
            .field("header", &self.header)
            .finish()
    }
}

/// Words per inner node of the occupancy and line-space arrays, computed
/// once per asset: a view is made for each query.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NodeWords {
    occupancy: usize,
    shafts: usize,
}

impl NodeWords {
    pub(crate) fn of(h: &Header) -> NodeWords {
        NodeWords {
            occupancy: h.occupancy_words(),
            shafts: h.shaft_words(),
        }
    }
}

/// Typed in-place views of an asset's arrays, made only from arrays whose
/// indices are known to be in range (see [`AssetView::check_indices`]): a
/// file's, checked when it is opened, or the baker's own. The fields are
/// private so that no other code can make one, which lets the tracer read
/// them without bounds checks.
#[derive(Clone, Copy)]
pub struct AssetView<'a> {
    header: &'a Header,
    levels: &'a [LevelRange],
    children: &'a [u32],
    occupancy: &'a [OccWord],
    shafts: &'a [u32],
    leaf_offsets: &'a [u32],
    leaf_tris: &'a [u32],
    triangles: &'a [[f32; 9]],
    words: NodeWords,
}

impl<'a> AssetView<'a> {
    pub fn header(&self) -> &'a Header {
        self.header
    }
    /// Per level, its range of inner nodes.
    pub fn levels(&self) -> &'a [LevelRange] {
        self.levels
    }
    /// Per inner node, the index of its first filled child.
    pub fn children(&self) -> &'a [u32] {
        self.children
    }
    pub fn occupancy(&self) -> &'a [OccWord] {
        self.occupancy
    }
    pub fn shafts(&self) -> &'a [u32] {
        self.shafts
    }
    pub fn leaf_offsets(&self) -> &'a [u32] {
        self.leaf_offsets
    }
    pub fn leaf_tris(&self) -> &'a [u32] {
        self.leaf_tris
    }
    pub fn triangles(&self) -> &'a [[f32; 9]] {
        self.triangles
    }

    // Reads without bounds checks for the walk's innermost steps (about 3%
    // of a reusing dynamic frame's instructions). Each index they take
    // comes from the checked arrays themselves.

    /// `children()[node]`.
    ///
    /// # Safety
    /// `node` must be below the header's inner node count.
    #[inline(always)]
    pub(crate) unsafe fn first_child_unchecked(&self, node: usize) -> u32 {
        debug_assert!(node < self.children.len());
        // SAFETY: `children` has one entry per inner node (checked).
        unsafe { *self.children.get_unchecked(node) }
    }

    /// The occupancy word of inner node `node` holding child `lin`.
    ///
    /// # Safety
    /// `node` must be below the header's inner node count and `lin` below
    /// `n³`.
    #[inline(always)]
    pub(crate) unsafe fn occupancy_unchecked(&self, node: usize, lin: usize) -> OccWord {
        let i = node * self.words.occupancy + (lin >> 5);
        debug_assert!(lin < (self.header.n as usize).pow(3) && i < self.occupancy.len());
        // SAFETY: `occupancy` holds `occupancy_words` words per inner node,
        // enough for `n³` bits (checked).
        unsafe { *self.occupancy.get_unchecked(i) }
    }

    /// Bit `shaft` of inner node `node`'s line space.
    ///
    /// # Safety
    /// `node` must be below the header's inner node count and `shaft` below
    /// [`crate::linespace::shaft_count`] of its `n`.
    #[inline(always)]
    pub(crate) unsafe fn shaft_unchecked(&self, node: usize, shaft: usize) -> bool {
        let i = node * self.words.shafts + (shaft >> 5);
        debug_assert!(i < self.shafts.len());
        // SAFETY: `shafts` holds `shaft_words` words per inner node (checked).
        unsafe { *self.shafts.get_unchecked(i) >> (shaft & 31) & 1 != 0 }
    }

    /// Leaf `leaf`'s triangle references.
    ///
    /// # Safety
    /// `leaf` must be below the header's leaf count.
    #[inline(always)]
    pub(crate) unsafe fn leaf_unchecked(&self, leaf: usize) -> &'a [u32] {
        debug_assert!(leaf + 1 < self.leaf_offsets.len());
        // SAFETY: there are `leaves + 1` offsets, rising from 0 to the
        // reference count (checked).
        unsafe {
            let a = *self.leaf_offsets.get_unchecked(leaf) as usize;
            let b = *self.leaf_offsets.get_unchecked(leaf + 1) as usize;
            self.leaf_tris.get_unchecked(a..b)
        }
    }
}

/// `triangles[prim]`, for the triangle tests' gathers.
///
/// # Safety
/// `prim` must be below `triangles.len()`: a leaf reference of the view
/// `triangles` belongs to (checked below its count) or an index below it.
#[inline(always)]
pub(crate) unsafe fn triangle_unchecked(triangles: &[[f32; 9]], prim: u32) -> &[f32; 9] {
    debug_assert!((prim as usize) < triangles.len());
    // SAFETY: the caller's.
    unsafe { triangles.get_unchecked(prim as usize) }
}

/// Reinterprets an archived slice as its native record type.
///
/// # Safety
/// `A` must be the rkyv-archived form of `T`: both `#[repr(C)]` with the same
/// primitive fields in the same order (rkyv's little-endian primitives have the
/// size, alignment and, on a little-endian target, the bits of the native ones),
/// and every bit pattern must be a valid `T`.
unsafe fn native<A, T>(s: &[A]) -> &[T] {
    const {
        assert!(std::mem::size_of::<A>() == std::mem::size_of::<T>());
        assert!(std::mem::align_of::<A>() == std::mem::align_of::<T>());
    }
    // SAFETY: same size and alignment (asserted above) and layout (the caller).
    unsafe { std::slice::from_raw_parts(s.as_ptr().cast::<T>(), s.len()) }
}

/// Whether `path` names a baked asset by its extension (`.lsb`, any case),
/// as scenes and the tools tell assets from source meshes.
pub fn is_lsb_path(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("lsb"))
}

/// The bytes one read-ahead request of [`Asset::open`] asks for.
#[cfg(target_os = "linux")]
const READ_AHEAD: usize = 128 << 10;

/// Whether every page of `map[start..start + len]` is in the page cache
/// (`mincore`; `false` where it cannot tell).
#[cfg(target_os = "linux")]
fn resident(map: &memmap2::Mmap, start: usize, len: usize) -> bool {
    // SAFETY: `sysconf` has no preconditions.
    let page = match unsafe { libc::sysconf(libc::_SC_PAGESIZE) } {
        p if p > 0 => p as usize,
        _ => return false,
    };
    // The map starts on a page boundary, so the range's pages start at a
    // multiple of `page` from it.
    let first = start / page * page;
    let pages = (start + len - first).div_ceil(page);
    let mut vec = vec![0u8; pages];
    // SAFETY: the range lies within the map (page-aligned start, length up
    // to the map's last page) and `vec` holds one byte per page.
    let r = unsafe {
        libc::mincore(
            map.as_ptr().add(first) as *mut libc::c_void,
            start + len - first,
            vec.as_mut_ptr(),
        )
    };
    r == 0 && vec.iter().all(|&b| b & 1 != 0)
}

impl Asset {
    /// Maps and validates a file. Opening reads the header, rkyv's structural
    /// check, and the index arrays (children, occupancy, leaf offsets and leaf
    /// triangle lists); triangles and line-space bits are not touched.
    pub fn open(path: &Path) -> Result<Asset, FormatError> {
        let io = |source| FormatError::Io {
            path: path.to_owned(),
            source,
        };
        // Checked before opening: a folder opens on Unix (mapping it fails
        // with ENODEV), and opening a pipe waits for a writer.
        let meta = std::fs::metadata(path).map_err(io)?;
        if !meta.is_file() {
            let what = if meta.is_dir() {
                "is a folder, not a file"
            } else {
                "is not a regular file"
            };
            return Err(io(std::io::Error::other(what)));
        }
        let file = File::open(path).map_err(io)?;
        // SAFETY: the map is read-only. linespace itself never writes a file in
        // place (writes go to a temporary file that is renamed over the old one),
        // so the mapped inode does not change under us; a third party truncating
        // or rewriting the file while it is mapped is outside what we can guard.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        // Traversal reads scattered nodes and leaves: no read-ahead, so pages a
        // render never touches are never read (a hint; failure is harmless).
        #[cfg(unix)]
        let _ = map.advise(memmap2::Advice::Random);
        Self::validate(Backing::Mapped(map), path)
    }

    /// Validates an asset held in memory (as written by [`write_bytes`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<Asset, FormatError> {
        let mut v = rkyv::util::AlignedVec::<16>::with_capacity(bytes.len());
        v.extend_from_slice(bytes);
        Self::validate(Backing::Owned(v), Path::new("<memory>"))
    }

    fn validate(backing: Backing, path: &Path) -> Result<Asset, FormatError> {
        let bytes = backing.bytes();
        let truncated = |what: String| FormatError::Truncated {
            path: path.to_owned(),
            what,
        };
        let corrupt = |what: String| FormatError::Corrupt {
            path: path.to_owned(),
            what,
        };
        if bytes.len() < 8 || bytes[..8] != MAGIC {
            return Err(FormatError::NotLinespace {
                path: path.to_owned(),
            });
        }
        if bytes.len() < HEADER_SIZE {
            return Err(truncated(format!(
                "{} bytes, the header alone is {HEADER_SIZE}",
                bytes.len()
            )));
        }
        let header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
        if header.version_major != VERSION_MAJOR {
            return Err(FormatError::UnsupportedVersion {
                path: path.to_owned(),
                major: header.version_major,
                minor: header.version_minor,
            });
        }
        if header.byte_order != BYTE_ORDER {
            return Err(corrupt("byte-order marker is wrong".into()));
        }
        if header.header_hash != header.hash() {
            return Err(corrupt("header checksum mismatch".into()));
        }
        check_params(&header).map_err(corrupt)?;
        let (off, len) = (header.archive_offset, header.archive_len);
        if off != HEADER_SIZE as u64 {
            return Err(corrupt(format!(
                "archive offset {off}, expected {HEADER_SIZE}"
            )));
        }
        let end = off
            .checked_add(len)
            .ok_or_else(|| corrupt("archive length overflows".into()))?;
        if (bytes.len() as u64) < end {
            return Err(truncated(format!(
                "{} bytes, the header promises {end}",
                bytes.len()
            )));
        }
        if (bytes.len() as u64) > end {
            return Err(corrupt(format!(
                "{} bytes after the archive's end",
                bytes.len() as u64 - end
            )));
        }
        // Validation reads the index arrays: read them ahead in large requests
        // (the map's random-access advice would otherwise read a file that is
        // not in the page cache a page at a time: bunny, dragon and Sponza
        // at n 6, d 3 opened in 41-48, 135-324 and 53-694 ms cold, and in
        // about 4-17, 8-25 and 5-20 ms with this), then map their pages in
        // one call each rather than a fault per 64 KiB (hints; failure is
        // harmless, and the line spaces and triangles stay unread).
        #[cfg(target_os = "linux")]
        if let Backing::Mapped(map) = &backing {
            let s = &header.sections;
            for (first, last) in [(0, 1), (3, 4)] {
                let start = s[first].offset.min(end) as usize;
                let stop = (s[last].offset.saturating_add(s[last].len)).min(end) as usize;
                if stop > start {
                    // The kernel reads ahead at most a device's worth (often
                    // 128 KiB) per call, so the range is asked for in pieces;
                    // not where it is in the page cache already (about 80
                    // calls for the dragon that a warm open does not need).
                    if !resident(map, start, stop - start) {
                        for at in (start..stop).step_by(READ_AHEAD) {
                            let len = READ_AHEAD.min(stop - at);
                            let _ = map.advise_range(memmap2::Advice::WillNeed, at, len);
                        }
                    }
                    let _ = map.advise_range(memmap2::Advice::PopulateRead, start, stop - start);
                }
            }
        }
        let words = NodeWords::of(&header);
        let asset = Asset {
            backing,
            header,
            words,
        };
        {
            let archive = &asset.bytes()[off as usize..end as usize];
            let data = rkyv::access::<ArchivedAssetData, rancor::Error>(archive)
                .map_err(|e| corrupt(format!("archive: {e}")))?;
            let view = asset.view_of(data);
            let actual = sections_of(data, asset.bytes().as_ptr());
            for ((name, want), got) in SECTION_NAMES.iter().zip(header.sections).zip(actual) {
                if want != got {
                    return Err(corrupt(format!(
                        "section {name}: header says {}+{}, archive has {}+{}",
                        want.offset, want.len, got.offset, got.len
                    )));
                }
            }
            view.check_indices().map_err(corrupt)?;
        }
        Ok(asset)
    }

    fn view_of<'a>(&'a self, data: &'a ArchivedAssetData) -> AssetView<'a> {
        // SAFETY: each archived record type is the derived archive of the native
        // record named beside it (`u32` → `u32_le`, `[f32; 9]` → `[f32_le; 9]`,
        // `OccWord`/`LevelRange` → their repr(C) archived twins of two `u32_le`),
        // and every bit pattern is valid for these plain-number records.
        unsafe {
            AssetView {
                header: &self.header,
                levels: native(data.levels.as_slice()),
                children: native(data.children.as_slice()),
                occupancy: native(data.occupancy.as_slice()),
                shafts: native(data.shafts.as_slice()),
                leaf_offsets: native(data.leaf_offsets.as_slice()),
                leaf_tris: native(data.leaf_tris.as_slice()),
                triangles: native(data.triangles.as_slice()),
                words: self.words,
            }
        }
    }

    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The asset's arrays, read in place.
    pub fn view(&self) -> AssetView<'_> {
        let b = self.bytes();
        let archive = &b[HEADER_SIZE..];
        // SAFETY: `archive` was validated by `rkyv::access` when this asset was
        // constructed, and the bytes are immutable for the asset's lifetime.
        let data = unsafe { rkyv::access_unchecked::<ArchivedAssetData>(archive) };
        self.view_of(data)
    }

    /// A native copy of the archived arrays (for tools that rewrite assets).
    pub fn to_data(&self) -> AssetData {
        // SAFETY: validated at construction, immutable since (see `view`).
        let data =
            unsafe { rkyv::access_unchecked::<ArchivedAssetData>(&self.bytes()[HEADER_SIZE..]) };
        rkyv::deserialize::<AssetData, rancor::Error>(data).expect("validated archives deserialise")
    }

    /// The whole file's bytes.
    pub fn bytes(&self) -> &[u8] {
        self.backing.bytes()
    }

    /// Recomputes the archive checksum (reads every byte).
    pub fn verify_checksum(&self) -> Result<(), String> {
        let h = xxhash_rust::xxh3::xxh3_64(&self.bytes()[HEADER_SIZE..]);
        if h == self.header.archive_hash {
            Ok(())
        } else {
            Err(format!(
                "archive checksum mismatch: header says {:016x}, contents hash to {h:016x}",
                self.header.archive_hash
            ))
        }
    }
}

/// Byte ranges of the six section arrays, relative to `file_start` (the
/// address the file's first byte has, or would have).
fn sections_of(data: &ArchivedAssetData, file_start: *const u8) -> [Section; 6] {
    fn sec<T>(s: &[T], start: *const u8) -> Section {
        Section {
            offset: (s.as_ptr() as usize).wrapping_sub(start as usize) as u64,
            len: std::mem::size_of_val(s) as u64,
        }
    }
    [
        sec(data.children.as_slice(), file_start),
        sec(data.occupancy.as_slice(), file_start),
        sec(data.shafts.as_slice(), file_start),
        sec(data.leaf_offsets.as_slice(), file_start),
        sec(data.leaf_tris.as_slice(), file_start),
        sec(data.triangles.as_slice(), file_start),
    ]
}

fn check_params(h: &Header) -> Result<(), String> {
    if h.header_size as usize != HEADER_SIZE {
        return Err(format!(
            "header size {}, expected {HEADER_SIZE}",
            h.header_size
        ));
    }
    if !(MIN_N..=MAX_N).contains(&h.n) {
        return Err(format!("n = {} outside {MIN_N}..={MAX_N}", h.n));
    }
    if !(1..=MAX_DEPTH).contains(&h.depth) {
        return Err(format!("depth = {} outside 1..={MAX_DEPTH}", h.depth));
    }
    if (h.n as u64)
        .checked_pow(h.depth)
        .is_none_or(|r| r > MAX_RESOLUTION)
    {
        return Err(format!(
            "n^depth = {}^{} exceeds {MAX_RESOLUTION}",
            h.n, h.depth
        ));
    }
    let finite = h
        .root_min
        .iter()
        .chain(&h.bounds_min)
        .chain(&h.bounds_max)
        .all(|x| x.is_finite())
        && h.frame_offset.iter().all(|x| x.is_finite());
    if !(finite && h.root_size.is_finite() && h.root_size > 0.0) {
        return Err("root box or bounds are not finite".into());
    }
    if h.flags != 0 {
        return Err(format!("unknown flags {:#x}", h.flags));
    }
    Ok(())
}

impl<'a> AssetView<'a> {
    /// Every index in range and every count consistent with the header, so the
    /// tracer can index without further checks.
    pub(crate) fn check_indices(&self) -> Result<(), String> {
        let h = self.header;
        let inner = self.children.len();
        if inner != h.inner_nodes as usize {
            return Err(format!(
                "{inner} inner nodes, header says {}",
                h.inner_nodes
            ));
        }
        if self.levels.len() != h.depth as usize {
            return Err(format!(
                "{} levels, depth is {}",
                self.levels.len(),
                h.depth
            ));
        }
        let mut next = 0u64;
        for (l, lv) in self.levels.iter().enumerate() {
            if lv.first as u64 != next || (l == 0 && lv.count != 1) {
                return Err(format!(
                    "level {l} range {}+{} is not contiguous",
                    lv.first, lv.count
                ));
            }
            next += lv.count as u64;
        }
        if next != inner as u64 {
            return Err(format!("levels cover {next} nodes, there are {inner}"));
        }
        let wo = h.occupancy_words();
        if self.occupancy.len() != inner * wo {
            return Err(format!(
                "occupancy has {} words, expected {}",
                self.occupancy.len(),
                inner * wo
            ));
        }
        if self.shafts.len() != inner * h.shaft_words() {
            return Err(format!(
                "shafts have {} words, expected {}",
                self.shafts.len(),
                inner * h.shaft_words()
            ));
        }
        let leaves = self
            .leaf_offsets
            .len()
            .checked_sub(1)
            .ok_or("leaf offsets are empty")?;
        if leaves != h.leaves as usize {
            return Err(format!("{leaves} leaves, header says {}", h.leaves));
        }
        let cells = (h.n * h.n * h.n) as usize;
        let spare = (wo * 32 - cells) as u32;
        let last_mask = if spare == 0 {
            u32::MAX
        } else {
            u32::MAX >> spare
        };
        for (l, lv) in self.levels.iter().enumerate() {
            // Children of this level: the next level's nodes, or the leaves.
            let (mut expect, end) = match self.levels.get(l + 1) {
                Some(nx) => (nx.first as u64, nx.first as u64 + nx.count as u64),
                None => (0, leaves as u64),
            };
            for node in lv.first as usize..(lv.first + lv.count) as usize {
                if self.children[node] as u64 != expect {
                    return Err(format!(
                        "node {node}: first child {} expected {expect}",
                        self.children[node]
                    ));
                }
                let words = &self.occupancy[node * wo..(node + 1) * wo];
                let mut rank = 0u32;
                for (w, word) in words.iter().enumerate() {
                    if word.rank != rank {
                        return Err(format!(
                            "node {node}: occupancy rank of word {w} is {}, expected {rank}",
                            word.rank
                        ));
                    }
                    if w == wo - 1 && word.bits & !last_mask != 0 {
                        return Err(format!("node {node}: occupancy bits beyond child {cells}"));
                    }
                    rank += word.bits.count_ones();
                }
                expect += rank as u64;
            }
            if expect != end {
                return Err(format!(
                    "level {l}: children end at {expect}, expected {end}"
                ));
            }
        }
        let refs = self.leaf_tris.len();
        if refs != h.leaf_refs as usize {
            return Err(format!(
                "{refs} leaf references, header says {}",
                h.leaf_refs
            ));
        }
        if self.leaf_offsets[0] != 0 || *self.leaf_offsets.last().unwrap_or(&0) as usize != refs {
            return Err("leaf offsets do not span the leaf triangle list".into());
        }
        // Branch-free folds vectorise (opening is bound by these passes).
        let o = self.leaf_offsets;
        if !o[..leaves]
            .iter()
            .zip(&o[1..])
            .fold(true, |ok, (a, b)| ok & (a <= b))
        {
            return Err("leaf offsets decrease".into());
        }
        let tris = self.triangles.len();
        if tris != h.triangle_count as usize {
            return Err(format!(
                "{tris} triangles, header says {}",
                h.triangle_count
            ));
        }
        // `tris` equals the header's u32 count; the error path finds the culprit.
        let n = tris as u32;
        if self.leaf_tris.iter().fold(false, |bad, &t| bad | (t >= n)) {
            let k = self
                .leaf_tris
                .iter()
                .position(|&t| t as usize >= tris)
                .unwrap_or(0);
            return Err(format!(
                "leaf triangle reference {k} is {}, there are {tris} triangles",
                self.leaf_tris[k]
            ));
        }
        Ok(())
    }
}

/// The largest archive format 1.x holds: rkyv's relative pointers are 32-bit
/// signed offsets (the spec's §3).
pub const MAX_ARCHIVE_BYTES: u64 = (1 << 31) - 1;

/// Serialises an asset: header and archive, checksums filled in.
pub fn write_bytes(header: Header, data: &AssetData) -> Result<Vec<u8>, String> {
    let archive = rkyv::to_bytes::<rancor::Error>(data).map_err(|e| e.to_string())?;
    let mut header = data.counted(header);
    header.magic = MAGIC;
    header.version_major = VERSION_MAJOR;
    header.version_minor = VERSION_MINOR;
    header.byte_order = BYTE_ORDER;
    header.header_size = HEADER_SIZE as u32;
    header.archive_offset = HEADER_SIZE as u64;
    header.archive_len = archive.len() as u64;
    header.archive_hash = xxhash_rust::xxh3::xxh3_64(&archive);
    // Section offsets from the archived arrays' positions, computed by the
    // same function `open` checks them with.
    // SAFETY: `archive` was produced by rkyv from `data` just now.
    let archived = unsafe { rkyv::access_unchecked::<ArchivedAssetData>(&archive) };
    let start = archive.as_ptr().wrapping_sub(HEADER_SIZE);
    header.sections = sections_of(archived, start);
    header.header_hash = header.hash();
    let mut out = Vec::with_capacity(HEADER_SIZE + archive.len());
    out.extend_from_slice(bytemuck::bytes_of(&header));
    out.extend_from_slice(&archive);
    Ok(out)
}
