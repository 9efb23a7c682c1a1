//! GPU backend.
pub mod vk;
