//! GPU networks and the optimiser, composed from the kernels: the MLP with its two
//! implementations (per-layer and fused) and the AdamW step.

mod adam;
mod mlp;

pub use adam::{Adam, AdamBuffers, AdamConfig, LrTail};
pub use mlp::{Mlp, MlpBuffers, MlpIds, MlpPath, PathChoice, PathMeasurement};
