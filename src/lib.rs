//! linespace: ray tracing with precomputed line spaces over N-trees.
//!
//! Data flow: [`mesh`] loads a triangle mesh; [`bake`] builds the [`ntree`] and
//! every inner node's [`linespace`] and serialises them in the [`format`](mod@format) of a
//! `.lsb` file; [`format::Asset`] maps a file back and validates it; [`trace`]
//! answers ray queries against it exactly; [`verify`] re-checks a file deeply.
//! [`geom`] holds the triangle tests all of them share.

// `!(a <= b)` is how this crate says "not ordered, or NaN": deliberate.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bake;
pub mod format;
pub mod geom;
pub mod gpu;
pub mod image_error;
mod lanes;
pub mod linespace;
pub mod mesh;
pub mod ntree;
pub mod output;
pub mod plot;
pub mod probe;
pub mod rays;
pub mod render;
pub mod scene;
pub mod solid;
pub mod tlas;
pub mod trace;
pub mod tune;
pub mod verify;

/// Says that a test skipped something, on standard error itself: a passing
/// test's `eprintln!` is captured and never shown, so a skip would look
/// like a pass. For this crate's tests, unit and integration.
#[doc(hidden)]
pub fn test_skipped(what: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {what}");
}
