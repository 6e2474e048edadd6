//! scatternerf: a Vulkan compute engine for ScatterNeRF (ICCV 2023).
//!
//! This crate holds the GPU layer ([`gpu`]), one Rust module per SPIR-V kernel ([`kernels`]),
//! the parameter layouts ([`model`]), the GPU networks and optimiser built from the kernels
//! ([`network`]) and the f64 reference that specifies every kernel ([`reference`]).

#[cfg(feature = "io")]
pub mod bench;
pub mod data;
pub mod dehaze;
pub mod error;
pub mod fit;
pub mod gpu;
pub mod kernels;
pub mod metrics;
pub mod model;
pub mod network;
#[cfg(feature = "io")]
pub mod plot;
pub mod reference;
pub mod render;
#[cfg(feature = "io")]
pub mod report;
pub mod rng;
pub mod stats;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use error::{Error, Result};
