//! GPU backend.
pub mod layout;
