//! The plain-Rust f64 reference: the executable specification of every kernel. Small named
//! steps, each with its analytic backward; GPU tests compare against these, and these are
//! checked against central finite differences.

// The reference mirrors the formulas index by index (c for channels, i/j for samples); iterator
// rewrites would hide the correspondence with METHOD.md.
#![allow(clippy::needless_range_loop)]

pub mod adam;
pub mod field;
pub mod mlp;
pub mod render;
