//! GPU backend: the CPU's traversal as a Vulkan compute kernel.
pub mod layout;
pub mod vk;
