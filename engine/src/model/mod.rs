//! Network shapes and parameter layouts: pure CPU data, unit-tested without a device.

pub mod mlp_layout;

pub use mlp_layout::{Activation, LayerLayout, MlpLayout, MlpShape};
