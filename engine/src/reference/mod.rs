//! The plain-Rust f64 reference: the executable specification of every kernel. Small named
//! steps, each with its analytic backward; GPU tests compare against these, and these are
//! checked against central finite differences.

pub mod adam;
pub mod field;
pub mod fusion;
pub mod height_fog;
pub mod mlp;
pub mod render;
pub mod sampling;
pub mod skipping;
