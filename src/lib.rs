//! linespace: ray tracing with precomputed line spaces over N-trees.
//!
//! Data flow: [`mesh`] loads a triangle mesh; [`bake`] builds the [`ntree`] and
//! every inner node's [`linespace`] and serialises them in the [`format`] of a
//! `.lsb` file; [`format::Asset`] maps a file back and validates it; [`trace`]
//! answers ray queries against it exactly; [`verify`] re-checks a file deeply.
//! [`geom`] holds the triangle tests all of them share.

pub mod bake;
pub mod format;
pub mod geom;
pub mod linespace;
pub mod mesh;
pub mod ntree;
pub mod rays;
pub mod trace;
pub mod verify;
