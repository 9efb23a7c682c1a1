//! linespace: ray tracing with precomputed line spaces over N-trees.
pub mod mesh;
