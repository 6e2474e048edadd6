//! C ABI of the scatternerf engine: the functions and structs of `include/scatternerf.h`.
//!
//! Every entry point runs its body inside [`status::guard`]: errors become an `snf_status`
//! with a thread-local message, panics become `SNF_ERROR_INTERNAL`, and nothing unwinds into C.
//! Structs are checked by their leading `struct_size` before they are read.

pub mod engine;
pub mod pixels;
pub mod scene;
pub mod status;
pub mod types;
